//! Next-action prediction: where the operator is in an assembly plan, and what comes next.
//!
//! A plan is an ordered list of primitives (`steps = ["pick", "place", "screw"]`) in a small
//! TOML or JSON file. The [`PlanTracker`] is fed the *validated* actions (never the raw
//! stream: one flicker would move it) and keeps the step in progress. It expects the next
//! step, but real operators skip a step, do one twice or redo an earlier one; the tracker
//! follows those within `max_skip` steps ahead and `max_back` steps behind, and anything
//! else is counted as off-plan without moving, so one odd action never loses the place.
//! Actions that are not assembly steps (by default `idle`) and `uncertain` are ignored.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// An assembly plan, as written in its file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// Shown in messages and published with each prediction.
    #[serde(default = "default_name")]
    pub name: String,
    /// The primitives in order; names are the model's class names.
    pub steps: Vec<String>,
    /// The assembly repeats: after the last step the first is expected again.
    #[serde(default)]
    pub cyclic: bool,
    /// How many steps ahead a skipped-to step may lie.
    #[serde(default = "default_max_skip")]
    pub max_skip: usize,
    /// How many steps back a redone step may lie.
    #[serde(default = "default_max_back")]
    pub max_back: usize,
    /// Actions that are never plan steps (a pause between steps).
    #[serde(default = "default_ignore")]
    pub ignore: Vec<String>,
}

fn default_name() -> String {
    "plan".into()
}
fn default_max_skip() -> usize {
    2
}
fn default_max_back() -> usize {
    1
}
fn default_ignore() -> Vec<String> {
    vec!["idle".into()]
}

/// A plan the steps cannot be followed from: a step that makes no sense, or one the model
/// does not know; the message names it.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidPlan(pub String);

/// Why a plan file could not be used; each variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The file could not be read.
    #[error("{}: cannot read the plan", path.display())]
    Read {
        /// The plan file.
        path: PathBuf,
        /// Why it could not be read.
        source: std::io::Error,
    },
    /// A `.toml` file that is not a plan: bad TOML, or a field missing, unknown or of the
    /// wrong type.
    #[error("{}: not a plan in TOML", path.display())]
    Toml {
        /// The plan file.
        path: PathBuf,
        /// What the parser found wrong, with the line.
        source: toml::de::Error,
    },
    /// A `.json` file that is not a plan: bad JSON, or a field missing, unknown or of the
    /// wrong type.
    #[error("{}: not a plan in JSON", path.display())]
    Json {
        /// The plan file.
        path: PathBuf,
        /// What the parser found wrong, with the line.
        source: serde_json::Error,
    },
    /// The file's name ends in neither `.toml` nor `.json` (in any case).
    #[error("{}: a plan is a .toml or .json file with `steps = [\"pick\", ...]`", path.display())]
    Extension {
        /// The plan file.
        path: PathBuf,
    },
    /// The plan parsed but cannot be followed ([`Plan::validate`]).
    #[error("{}: {reason}", path.display())]
    Invalid {
        /// The plan file.
        path: PathBuf,
        /// What is wrong with the plan.
        reason: InvalidPlan,
    },
}

impl Plan {
    /// Reads a `.toml` or `.json` plan file.
    pub fn from_path(path: &Path) -> Result<Plan, PlanError> {
        let at = || path.to_path_buf();
        let text = std::fs::read_to_string(path)
            .map_err(|source| PlanError::Read { path: at(), source })?;
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        let plan: Plan = match ext.to_ascii_lowercase().as_str() {
            "toml" => {
                toml::from_str(&text).map_err(|source| PlanError::Toml { path: at(), source })?
            }
            "json" => serde_json::from_str(&text)
                .map_err(|source| PlanError::Json { path: at(), source })?,
            _ => return Err(PlanError::Extension { path: at() }),
        };
        plan.validate()
            .map_err(|reason| PlanError::Invalid { path: at(), reason })?;
        Ok(plan)
    }

    /// Refuses an empty plan or one that names an ignored action as a step.
    pub fn validate(&self) -> Result<(), InvalidPlan> {
        if self.steps.is_empty() {
            return Err(InvalidPlan(
                "the plan has no steps: list them as steps = [\"pick\", \"place\"]".into(),
            ));
        }
        if let Some(s) = self.steps.iter().find(|s| self.is_ignored(s)) {
            return Err(InvalidPlan(format!(
                "step '{s}' is also in `ignore`; remove it from one of the two"
            )));
        }
        Ok(())
    }

    /// Checks every step is a class the model knows.
    pub fn check_classes(&self, classes: &[String]) -> Result<(), InvalidPlan> {
        match self
            .steps
            .iter()
            .find(|s| !classes.iter().any(|c| c.eq_ignore_ascii_case(s)))
        {
            Some(s) => Err(InvalidPlan(format!(
                "plan '{}': step '{s}' is not one of the model's classes {classes:?}",
                self.name
            ))),
            None => Ok(()),
        }
    }

    fn is_ignored(&self, action: &str) -> bool {
        self.ignore.iter().any(|i| i.eq_ignore_ascii_case(action))
    }
}

/// What one validated action did to the tracker.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Progress {
    /// The first step seen of a run through the plan.
    Started,
    /// The expected next step.
    Advanced,
    /// The step in progress again (a re-grasp, a second screw).
    Repeated,
    /// A later step: `steps` were left out.
    Skipped {
        /// Steps left out, at least 1.
        steps: usize,
    },
    /// An earlier step redone: the tracker went back `steps`.
    WentBack {
        /// Steps gone back, at least 1.
        steps: usize,
    },
    /// Not where the plan could be: counted, position kept.
    OffPlan,
    /// The first step again after the last one of a cyclic plan.
    NewCycle,
    /// Not a plan step (`idle`, `uncertain`): nothing changes.
    Ignored,
}

impl std::fmt::Display for Progress {
    /// `advanced`, `skipped:2`, …: the serde names, for CSV files and logs.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Progress::Started => f.write_str("started"),
            Progress::Advanced => f.write_str("advanced"),
            Progress::Repeated => f.write_str("repeated"),
            Progress::Skipped { steps } => write!(f, "skipped:{steps}"),
            Progress::WentBack { steps } => write!(f, "went_back:{steps}"),
            Progress::OffPlan => f.write_str("off_plan"),
            Progress::NewCycle => f.write_str("new_cycle"),
            Progress::Ignored => f.write_str("ignored"),
        }
    }
}

/// The tracker's view after an action.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Position {
    /// Index of the step in progress (`None` before the first step).
    pub step_index: Option<usize>,
    /// The step in progress.
    pub step: Option<String>,
    /// The action to prepare for (`None` when a non-cyclic plan is at its last step).
    pub expected_next: Option<String>,
    /// Steps done of the plan, counting the one in progress.
    pub done: usize,
    /// Steps in the plan.
    pub total: usize,
    /// Completed runs through a cyclic plan.
    pub cycles: u64,
    /// Steps left out so far.
    pub skipped_total: u64,
    /// Actions that fitted nowhere in the plan so far.
    pub off_plan_total: u64,
}

/// Follows the operator through a [`Plan`].
#[derive(Clone, Debug)]
pub struct PlanTracker {
    plan: Plan,
    current: Option<usize>,
    cycles: u64,
    skipped: u64,
    off_plan: u64,
}

impl PlanTracker {
    /// A tracker before the first step of `plan`.
    pub fn new(plan: Plan) -> Self {
        PlanTracker {
            plan,
            current: None,
            cycles: 0,
            skipped: 0,
            off_plan: 0,
        }
    }

    /// The plan followed.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// One newly validated action (call it when the validated state changes).
    pub fn observe(&mut self, action: &str) -> Progress {
        if action == crate::validate::UNCERTAIN || self.plan.is_ignored(action) {
            return Progress::Ignored;
        }
        let n = self.plan.steps.len();
        let is = |i: usize| self.plan.steps[i].eq_ignore_ascii_case(action);
        let Some(cur) = self.current else {
            // Before the first step: the start, or a start a few steps in.
            return match (0..n.min(self.plan.max_skip + 1)).find(|&i| is(i)) {
                Some(i) => {
                    self.current = Some(i);
                    self.skipped += i as u64;
                    if i == 0 {
                        Progress::Started
                    } else {
                        Progress::Skipped { steps: i }
                    }
                }
                None => {
                    self.off_plan += 1;
                    Progress::OffPlan
                }
            };
        };
        if is(cur) {
            return Progress::Repeated;
        }
        // Forward: the next step, or one up to max_skip further (wrapping if cyclic).
        for ahead in 1..=self.plan.max_skip + 1 {
            let raw = cur + ahead;
            if raw >= n && !self.plan.cyclic {
                break;
            }
            let i = raw % n;
            if is(i) {
                self.current = Some(i);
                let wrapped = raw >= n;
                if wrapped {
                    self.cycles += 1;
                }
                self.skipped += ahead as u64 - 1;
                return match (ahead, wrapped) {
                    (1, false) => Progress::Advanced,
                    (1, true) => Progress::NewCycle,
                    _ => Progress::Skipped { steps: ahead - 1 },
                };
            }
        }
        // Backward: an earlier step redone.
        for back in 1..=self.plan.max_back.min(cur) {
            if is(cur - back) {
                self.current = Some(cur - back);
                return Progress::WentBack { steps: back };
            }
        }
        self.off_plan += 1;
        Progress::OffPlan
    }

    /// Where the operator is and what comes next.
    pub fn position(&self) -> Position {
        let n = self.plan.steps.len();
        let next_index = match self.current {
            None => Some(0),
            Some(c) if c + 1 < n => Some(c + 1),
            Some(_) if self.plan.cyclic => Some(0),
            Some(_) => None,
        };
        Position {
            step_index: self.current,
            step: self.current.map(|c| self.plan.steps[c].clone()),
            expected_next: next_index.map(|i| self.plan.steps[i].clone()),
            done: self.current.map_or(0, |c| c + 1),
            total: n,
            cycles: self.cycles,
            skipped_total: self.skipped,
            off_plan_total: self.off_plan,
        }
    }

    /// Back to before the first step (a new workpiece).
    pub fn restart(&mut self) {
        self.current = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(steps: &[&str], cyclic: bool) -> Plan {
        Plan {
            name: "test".into(),
            steps: steps.iter().map(|s| s.to_string()).collect(),
            cyclic,
            max_skip: default_max_skip(),
            max_back: default_max_back(),
            ignore: default_ignore(),
        }
    }

    fn feed(t: &mut PlanTracker, actions: &[&str]) -> Vec<Progress> {
        actions.iter().map(|a| t.observe(a)).collect()
    }

    #[test]
    fn follows_a_plan_and_predicts_the_next_step() {
        let mut t = PlanTracker::new(plan(&["pick", "place", "screw"], false));
        assert_eq!(t.position().expected_next.as_deref(), Some("pick"));
        use Progress::*;
        assert_eq!(
            feed(&mut t, &["pick", "idle", "place", "uncertain", "screw"]),
            vec![Started, Ignored, Advanced, Ignored, Advanced]
        );
        let p = t.position();
        assert_eq!((p.done, p.total, p.expected_next), (3, 3, None));
        assert_eq!((p.skipped_total, p.off_plan_total), (0, 0));
    }

    #[test]
    fn skipped_repeated_and_redone_steps_keep_the_place() {
        use Progress::*;
        let mut t = PlanTracker::new(plan(&["pick", "place", "screw", "pick", "place"], false));
        assert_eq!(
            feed(&mut t, &["pick", "pick", "screw"]),
            vec![Started, Repeated, Skipped { steps: 1 }]
        );
        assert_eq!(t.position().expected_next.as_deref(), Some("pick"));
        // place after screw: pick is next, place one further: a skip of one.
        assert_eq!(t.observe("place"), Skipped { steps: 1 });
        assert_eq!(t.position().step_index, Some(4));
        // pick redone (one back).
        assert_eq!(t.observe("pick"), WentBack { steps: 1 });
        assert_eq!(t.position().expected_next.as_deref(), Some("place"));
        assert_eq!(t.position().skipped_total, 2);
    }

    #[test]
    fn an_off_plan_action_is_counted_and_does_not_move() {
        let mut t = PlanTracker::new(Plan {
            max_skip: 0,
            max_back: 0,
            ..plan(&["pick", "place", "screw"], false)
        });
        t.observe("pick");
        assert_eq!(t.observe("screw"), Progress::OffPlan);
        assert_eq!(t.position().step_index, Some(0));
        assert_eq!(t.observe("place"), Progress::Advanced);
        assert_eq!(t.position().off_plan_total, 1);
    }

    #[test]
    fn a_cyclic_plan_starts_over() {
        use Progress::*;
        let mut t = PlanTracker::new(plan(&["pick", "place"], true));
        assert_eq!(
            feed(&mut t, &["pick", "place", "pick", "place"]),
            vec![Started, Advanced, NewCycle, Advanced]
        );
        assert_eq!(t.position().cycles, 1);
        assert_eq!(t.position().expected_next.as_deref(), Some("pick"));
        assert_eq!(Progress::Skipped { steps: 2 }.to_string(), "skipped:2");
        assert_eq!(
            serde_json::to_string(&Progress::WentBack { steps: 1 }).unwrap(),
            r#"{"kind":"went_back","steps":1}"#
        );
    }

    #[test]
    fn plan_files_parse_and_bad_ones_say_why() {
        let dir = std::env::temp_dir().join(format!("evgest-plan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let toml = dir.join("p.toml");
        std::fs::write(&toml, "name = \"gearbox\"\nsteps = [\"pick\", \"screw\"]\n").unwrap();
        let p = Plan::from_path(&toml).unwrap();
        assert_eq!(
            (p.name.as_str(), p.steps.len(), p.cyclic),
            ("gearbox", 2, false)
        );
        let json = dir.join("p.json");
        std::fs::write(&json, r#"{"steps": ["pick"], "cyclic": true}"#).unwrap();
        assert!(Plan::from_path(&json).unwrap().cyclic);
        std::fs::write(&json, r#"{"steps": []}"#).unwrap();
        assert!(crate::chain(&Plan::from_path(&json).unwrap_err()).contains("no steps"));
        std::fs::write(&json, r#"{"steps": ["idle"]}"#).unwrap();
        assert!(crate::chain(&Plan::from_path(&json).unwrap_err()).contains("ignore"));
        std::fs::write(&json, r#"{"steps": ["pick"], "stpes": 1}"#).unwrap();
        assert!(crate::chain(&Plan::from_path(&json).unwrap_err()).contains("unknown field"));
        let classes: Vec<String> = ["idle", "pick"].iter().map(|s| s.to_string()).collect();
        assert!(
            p.check_classes(&classes)
                .unwrap_err()
                .0
                .contains("'screw' is not one")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
