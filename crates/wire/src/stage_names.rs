//! The names every process of a cell agrees on: its stages (each stage's section of the
//! cell file and its executable) and the cell file's other sections. Here rather than with
//! the cell file's parser (`evgest_pipeline::cell`) so the robot side, which reads the same
//! file, needs nothing of the IPC.

/// The stages of a cell, in the order they start (each waits for the one before to be
/// ready); the monitor comes last because it is what the operator sees.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StageName {
    /// `evgest-acquire`: the camera's events in, event batches out.
    Acquire,
    /// `evgest-framer`: event batches to frames.
    Framer,
    /// `evgest-classifier`: windows of frames to classifications.
    Classifier,
    /// `evgest-bridge`: classifications out to robots (Zenoh, ROS 2).
    Bridge,
    /// `evgest-monitor`: watches the other stages.
    Monitor,
}

impl StageName {
    /// Every stage, in start order.
    pub const ALL: [StageName; 5] = [
        StageName::Acquire,
        StageName::Framer,
        StageName::Classifier,
        StageName::Bridge,
        StageName::Monitor,
    ];

    /// Its section of the cell file.
    pub fn section(self) -> &'static str {
        match self {
            StageName::Acquire => "acquire",
            StageName::Framer => "framer",
            StageName::Classifier => "classifier",
            StageName::Bridge => "bridge",
            StageName::Monitor => "monitor",
        }
    }

    /// Its executable's name.
    pub fn binary(self) -> &'static str {
        match self {
            StageName::Acquire => "evgest-acquire",
            StageName::Framer => "evgest-framer",
            StageName::Classifier => "evgest-classifier",
            StageName::Bridge => "evgest-bridge",
            StageName::Monitor => "evgest-monitor",
        }
    }
}

/// The section every stage reads besides its own: the options every stage shares
/// (`evgest_pipeline::runtime::IpcArgs`).
pub const COMMON_SECTION: &str = "cell";

/// The robot side of the file, read by `evgest-robot`'s config (the bridge and
/// `evgest-classifier offline`): a top-level `plan` and the `[validation]` and `[plan]`
/// sections. Stages other than the bridge leave them alone.
pub const ROBOT_SECTIONS: [&str; 2] = ["validation", "plan"];

/// Every section a cell file may have.
pub fn cell_sections() -> Vec<&'static str> {
    let mut all = vec![COMMON_SECTION];
    all.extend(StageName::ALL.iter().map(|s| s.section()));
    all.extend(ROBOT_SECTIONS);
    all
}
