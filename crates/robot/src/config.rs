//! The robot-side configuration: validation parameters and the assembly plan.
//!
//! Part of the cell file (`evgest_pipeline::cell` parses it), read by `evgest-bridge --config` and
//! `evgest-classifier offline --config`, so what was evaluated offline is what runs beside
//! the robot; the stages' sections of the file are left to the stages:
//!
//! ```toml
//! plan = "gearbox.toml" # an assembly plan file (relative to this file), or an inline
//!                       # [plan] table with steps = ["pick", "place", "screw"]
//!
//! [validation]          # omit the section to publish raw classifications only
//! smoothing = 3         # classifications averaged
//! min_confidence = 0.6  # smoothed probability needed, else `uncertain`
//! min_dwell_ms = 100    # how long a new state must hold before it is reported
//! ```

use crate::plan::{InvalidPlan, Plan, PlanError};
use crate::validate::{InvalidValidation, ValidationConfig};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The parsed configuration.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Config {
    /// Validation parameters; `None` = publish raw classifications only.
    pub validation: Option<ValidationConfig>,
    /// The assembly plan; `None` = no next-action prediction.
    pub plan: Option<Plan>,
}

#[derive(Deserialize)]
struct File {
    validation: Option<ValidationConfig>,
    /// A path string or an inline table; told apart by hand for clear errors.
    plan: Option<toml::Value>,
    /// The rest: the stages' sections of a cell file, nothing else.
    #[serde(flatten)]
    stages: toml::Table,
}

impl Config {
    /// Reads and checks a config file; every error names the file and the setting.
    pub fn from_path(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Config::parse(&text, path.parent().unwrap_or(Path::new("."))).map_err(|e| ConfigError::In {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
    }

    /// Parses config text; a plan path is taken relative to `dir`.
    pub fn parse(text: &str, dir: &Path) -> Result<Config, ConfigError> {
        let file: File = toml::from_str(text).map_err(ConfigError::Toml)?;
        // A cell file holds the stages' sections too: theirs to check, not this config's.
        let sections = evgest_wire::cell_sections();
        if let Some(key) = file.stages.keys().find(|k| !sections.contains(&k.as_str())) {
            return Err(ConfigError::Unknown(key.clone(), sections.join("], [")));
        }
        if let Some(v) = &file.validation {
            v.validate()?;
        }
        let plan = match file.plan {
            None => None,
            Some(toml::Value::String(p)) => Some(Plan::from_path(&dir.join(p))?),
            Some(table @ toml::Value::Table(_)) => {
                let p = Plan::deserialize(table).map_err(ConfigError::InlinePlan)?;
                p.validate().map_err(ConfigError::InlinePlanInvalid)?;
                Some(p)
            }
            Some(other) => return Err(ConfigError::PlanValue(other.to_string())),
        };
        Config {
            validation: file.validation,
            plan,
        }
        .checked()
    }

    /// Adds what command-line flags ask for (`validate`: validation with its defaults when
    /// the file has none; `plan`: this plan instead of the file's), checked like a file.
    pub fn with_flags(mut self, validate: bool, plan: Option<Plan>) -> Result<Config, ConfigError> {
        if validate && self.validation.is_none() {
            self.validation = Some(ValidationConfig::default());
        }
        if plan.is_some() {
            self.plan = plan;
        }
        self.checked()
    }

    /// The plan follows validated actions, so it needs validation.
    fn checked(self) -> Result<Config, ConfigError> {
        if self.plan.is_some() && self.validation.is_none() {
            return Err(ConfigError::PlanWithoutValidation);
        }
        Ok(self)
    }
}

/// Why a config could not be used; the message names the setting, the chain the cause.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file could not be read.
    #[error("{}: cannot read the config", path.display())]
    Read {
        /// The config file.
        path: PathBuf,
        /// Why it could not be read.
        source: std::io::Error,
    },
    /// What was wrong in a config file ([`Config::from_path`]).
    #[error("{}", path.display())]
    In {
        /// The config file.
        path: PathBuf,
        /// What was wrong in it.
        source: Box<ConfigError>,
    },
    /// A top-level key or section that is neither `plan` nor a section of a cell file: the
    /// key, then the cell file's section names joined by `], [`.
    #[error(
        "unknown key or section `{0}`: a config has `plan`, [validation] and the cell file's [{1}]"
    )]
    Unknown(String, String),
    /// Not TOML, or a `[validation]` setting that is unknown or of the wrong type.
    #[error("not a valid config")]
    Toml(#[source] toml::de::Error),
    /// A `[validation]` value that cannot work.
    #[error(transparent)]
    Validation(#[from] InvalidValidation),
    /// The plan file that `plan` names could not be used.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// An inline `[plan]` table that is not a plan: a field missing, unknown or of the
    /// wrong type.
    #[error("[plan]")]
    InlinePlan(#[source] toml::de::Error),
    /// An inline `[plan]` that cannot be followed ([`Plan::validate`]).
    #[error("[plan]: {0}")]
    InlinePlanInvalid(InvalidPlan),
    /// `plan` is neither a path string nor a table: the value as written.
    #[error("plan = {0}: give a plan file's path or a [plan] table with steps")]
    PlanValue(String),
    /// A plan without validation, from the file or the flags: a plan follows validated
    /// actions only.
    #[error(
        "a plan needs validated actions: add a [validation] section (the defaults are fine: \
         an empty [validation] line) or, for the bridge, --validate"
    )]
    PlanWithoutValidation,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inline_plan_and_defaults() {
        let c = Config::parse(
            "[validation]\nmin_dwell_ms = 300\n[plan]\nsteps = [\"pick\", \"place\"]\n",
            Path::new("."),
        )
        .unwrap();
        let v = c.validation.unwrap();
        assert_eq!((v.min_dwell_ms, v.smoothing), (300, 3));
        assert_eq!(c.plan.unwrap().steps, vec!["pick", "place"]);
        assert_eq!(
            Config::parse("", Path::new(".")).unwrap(),
            Config::default()
        );
    }

    #[test]
    fn plan_file_is_relative_to_the_config() {
        let dir = std::env::temp_dir().join(format!("evgest-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("a.json"), r#"{"name": "a", "steps": ["screw"]}"#).unwrap();
        let cfg = dir.join("evgest.toml");
        std::fs::write(&cfg, "plan = \"a.json\"\n[validation]\n").unwrap();
        assert_eq!(Config::from_path(&cfg).unwrap().plan.unwrap().name, "a");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn mistakes_are_named() {
        let e = |t: &str| crate::chain(&Config::parse(t, Path::new(".")).unwrap_err());
        let typo = e("[validation]\nsmoothin = 3\n");
        assert!(
            typo.contains("unknown field") && typo.contains("line 2"),
            "{typo}"
        );
        assert!(e("[validation]\nmin_confidence = 2.0\n").contains("min_confidence"));
        assert!(e("[plan]\nsteps = [\"pick\"]\n").contains("[validation]"));
        let plan = Config::parse("[validation]\n[plan]\nsteps = [\"pick\"]\n", Path::new("."))
            .unwrap()
            .plan;
        let flags = Config::default().with_flags(false, plan.clone());
        assert!(flags.unwrap_err().to_string().contains("--validate"));
        let flags = Config::default().with_flags(true, plan).unwrap();
        assert_eq!(flags.validation, Some(ValidationConfig::default()));
        assert!(e("[validation]\n[plan]\nstep = [\"pick\"]\n").contains("[plan]: unknown field"));
        assert!(e("plan = 3\n[validation]\n").contains("path"));
        assert!(e("plan = \"missing.toml\"\n[validation]\n").contains("missing.toml"));
        // A cell file's stage sections are the stages' to check.
        let cell = Config::parse("[framer]\nbins = 3\n[validation]\n", Path::new(".")).unwrap();
        assert!(cell.validation.is_some());
        assert!(e("[framr]\n").contains("unknown key or section `framr`"));
        assert!(e("smoothing = 3\n").contains("`smoothing`"));
    }
}
