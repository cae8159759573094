//! `evgest-bridge`: the classifier's classifications (iceoryx2) → JSON samples on Zenoh,
//! for robot controllers (directly, or ROS 2 through rmw_zenoh).

#![deny(missing_docs)]

mod access;
mod keys;
mod live;
mod ros2;
mod session;

use evgest_pipeline::cell::CellFile;
use evgest_pipeline::runtime::StageMain;
use evgest_wire::StageName;

pub use live::Args as Cli;

impl StageMain for Cli {
    const STAGE: StageName = StageName::Bridge;

    fn check(&self) -> anyhow::Result<()> {
        live::check(self)
    }

    fn run(self) -> anyhow::Result<()> {
        // A cell without a robot: its file has the other stages' sections but no [bridge].
        // Nothing to publish, and nothing failed (its unit stays inactive; `evgest up` does
        // not start it). A file of the robot side alone ([validation], plan) is the bridge's.
        if let Some(path) = &self.cell_file.config
            && let Ok(file) = CellFile::read(path)
            && !file.has_section(StageName::Bridge.section())
            && StageName::ALL.iter().any(|s| file.has_section(s.section()))
        {
            eprintln!(
                "evgest-bridge: {} has no [bridge] section: this cell publishes to no robot; \
                 exiting",
                path.display()
            );
            return Ok(());
        }
        live::run(self)
    }
}
