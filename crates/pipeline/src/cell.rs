//! The cell file: one TOML file holds the settings of every stage of one robot cell, and
//! each stage reads its part with `--config FILE`.
//!
//! A setting of the file *is* the stage's command-line option of the same name (`bins` is
//! `--bins`, `allow_sender = [...]` is `--allow-sender` given once per element): the flags
//! a stage declares with clap are the only declaration, so the flag, the file key, the help
//! text and the default cannot drift apart. The file's values become the option's defaults,
//! so a flag given on the command line overrides the file, and the file overrides the
//! built-in default. Each value goes through the option's own parser before anything
//! starts; an unknown section or key, a wrong type or an impossible value is refused with
//! the file, the line and what is allowed. Relative paths are taken relative to the file.
//!
//! ```toml
//! [cell]            # what every stage of the cell shares: ipc_prefix, stats_interval_ms
//! ipc_prefix = "evgest-cell1"
//! [acquire]         # evgest-acquire's options
//! bind = "127.0.0.1:8991"
//! [framer]          # evgest-framer's, and so on for [classifier], [monitor], [bridge]
//! bins = 8
//! plan = "plan.toml"  # (top level, with [validation] and [plan]: the robot side, read
//! [validation]        #  by evgest-bridge and `evgest-classifier offline --config`)
//! ```
//!
//! Only a stage's service mode reads the file (`evgest-framer --config F`, not
//! `evgest-framer offline`). `--check-config` prints the settings a stage would run with,
//! and where each came from, and exits.

use clap::builder::OsStr;
use clap::parser::ValueSource;
use clap::{ArgAction, ArgMatches, Command, Parser};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use toml::de::{DeTable, DeValue};

use evgest_wire::{COMMON_SECTION, StageName};

// The options a stage's service mode adds for the cell file (a plain comment: clap would
// take a doc comment of a flattened struct for the stage's own description).
#[derive(clap::Args, Clone, Debug, Default)]
// Its field docs are --help text for a terminal ("[section]"), not rustdoc links.
#[allow(missing_docs, rustdoc::broken_intra_doc_links)]
pub struct CellArgs {
    /// The cell file (TOML): this stage's [section] and [cell]; flags given here override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Check the cell file, print the settings this stage would run with (and where each
    /// comes from) and exit.
    #[arg(long, requires = "config")]
    pub check_config: bool,
}

/// What is wrong with a cell file; the message names the file, the line and what is allowed.
#[derive(Debug, thiserror::Error)]
pub enum CellError {
    /// The file could not be read.
    #[error("{}: cannot read the cell file", path.display())]
    Read {
        /// The cell file.
        path: PathBuf,
        /// Why reading failed.
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{}: not valid TOML: {message}", path.display())]
    Toml {
        /// The cell file.
        path: PathBuf,
        /// The TOML parser's message, on one line.
        message: String,
    },
    /// A line of the file is refused: an unknown section or key, a key in the wrong
    /// section or outside any, a value of the wrong type or one the option does not take.
    #[error("{}:{line}: {message}", path.display())]
    At {
        /// The cell file.
        path: PathBuf,
        /// The line, from 1.
        line: usize,
        /// What is wrong, and what is allowed.
        message: String,
    },
}

/// One `key = value` of the file, with its line.
#[derive(Clone, Debug)]
struct Setting {
    key: String,
    line: usize,
    value: Value,
}

/// A value as the options take it: text, a switch, or several texts.
#[derive(Clone, Debug)]
enum Value {
    Text(String),
    Switch(bool),
    List(Vec<String>),
    /// A table or an array of tables: never an option's value.
    Table,
}

#[derive(Clone, Debug)]
struct Section {
    name: String,
    settings: Vec<Setting>,
}

/// A parsed cell file.
#[derive(Clone, Debug)]
pub struct CellFile {
    path: PathBuf,
    /// The top-level keys (section name ""), then each section.
    sections: Vec<Section>,
}

impl CellFile {
    /// Reads the file at `path` and checks its shape ([`CellFile::parse`]).
    pub fn read(path: &Path) -> Result<CellFile, CellError> {
        let text = std::fs::read_to_string(path).map_err(|source| CellError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        CellFile::parse(&text, path)
    }

    /// Parses the text of the file at `path` and checks its shape: known sections only,
    /// and at the top level only the robot side's `plan`.
    pub fn parse(text: &str, path: &Path) -> Result<CellFile, CellError> {
        let table = DeTable::parse(text).map_err(|e| CellError::Toml {
            path: path.to_path_buf(),
            message: e.to_string().trim_end().replace('\n', " "),
        })?;
        let line_of = |offset: usize| text[..offset.min(text.len())].matches('\n').count() + 1;
        let at = |line: usize, message: String| CellError::At {
            path: path.to_path_buf(),
            line,
            message,
        };
        let known = evgest_wire::cell_sections();
        let mut top = Section {
            name: String::new(),
            settings: Vec::new(),
        };
        let mut sections = Vec::new();
        for (key, value) in table.get_ref() {
            let name = key.get_ref().to_string();
            let line = line_of(key.span().start);
            match value.get_ref() {
                DeValue::Table(entries) if known.contains(&name.as_str()) => {
                    let settings = entries
                        .iter()
                        .map(|(k, v)| Setting {
                            key: k.get_ref().to_string(),
                            line: line_of(k.span().start),
                            value: Value::from_toml(v.get_ref()),
                        })
                        .collect();
                    sections.push(Section { name, settings });
                }
                DeValue::Table(_) => {
                    return Err(at(
                        line,
                        format!(
                            "unknown section [{name}]{}; a cell file has [{}]",
                            did_you_mean(&name, known.iter().copied()),
                            known.join("], [")
                        ),
                    ));
                }
                _ if name == "plan" => top.settings.push(Setting {
                    key: name,
                    line,
                    value: Value::from_toml(value.get_ref()),
                }),
                _ => {
                    return Err(at(
                        line,
                        format!(
                            "`{name}` outside a section: a stage's settings go in its section \
                             ([{}]); only the robot side's `plan` may come before the first section",
                            known.join("], [")
                        ),
                    ));
                }
            }
        }
        sections.insert(0, top);
        Ok(CellFile {
            path: path.to_path_buf(),
            sections,
        })
    }

    /// The file it was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the file has this section (the launcher runs the bridge only when it has).
    pub fn has_section(&self, name: &str) -> bool {
        self.sections.iter().any(|s| s.name == name)
    }

    /// A text setting of a section (`None` when absent or not text); a relative path is
    /// taken relative to the file, as the stages take it.
    pub fn path_setting(&self, section: &str, key: &str) -> Option<PathBuf> {
        let setting = self
            .section(section)?
            .settings
            .iter()
            .find(|s| s.key == key)?;
        let Value::Text(text) = &setting.value else {
            return None;
        };
        let dir = self.path.parent().unwrap_or(Path::new("."));
        Some(dir.join(text))
    }

    fn section(&self, name: &str) -> Option<&Section> {
        self.sections.iter().find(|s| s.name == name)
    }

    fn error(&self, line: usize, message: String) -> CellError {
        CellError::At {
            path: self.path.clone(),
            line,
            message,
        }
    }

    /// The stage's command with the file's `[cell]` and stage section as its options'
    /// defaults. `common` holds the ids of the options `[cell]` sets (and only it).
    pub fn apply(
        &self,
        mut command: Command,
        stage: StageName,
        common: &[String],
    ) -> Result<(Command, Sources), CellError> {
        let mut sources = Sources::default();
        let dir = self.path.parent().unwrap_or(Path::new("."));
        for (name, in_common) in [(COMMON_SECTION, true), (stage.section(), false)] {
            let Some(section) = self.section(name) else {
                continue;
            };
            let settable: Vec<&clap::Arg> = command
                .get_arguments()
                .filter(|a| is_setting(a) && common.contains(&a.get_id().to_string()) == in_common)
                .collect();
            let mut updates = Vec::new();
            for setting in &section.settings {
                let Some(arg) = settable
                    .iter()
                    .find(|a| key_of(a) == setting.key.replace('-', "_"))
                else {
                    let elsewhere = command
                        .get_arguments()
                        .any(|a| is_setting(a) && key_of(a) == setting.key.replace('-', "_"));
                    let message = if elsewhere && in_common {
                        format!(
                            "`{}` is not shared by every stage: put it in the stage's own section",
                            setting.key
                        )
                    } else if elsewhere {
                        format!(
                            "`{}` belongs in [{COMMON_SECTION}]: every stage of a cell shares it",
                            setting.key
                        )
                    } else {
                        let keys: Vec<String> = settable.iter().map(|a| key_of(a)).collect();
                        format!(
                            "unknown key `{}` in [{name}]{}; the keys of [{name}] ({}) are: {}",
                            setting.key,
                            did_you_mean(&setting.key, keys.iter().map(String::as_str)),
                            stage_of(name, stage),
                            keys.join(", ")
                        )
                    };
                    return Err(self.error(setting.line, message));
                };
                let values = self.values_for(arg, setting, name, dir)?;
                for v in &values {
                    if let Err(e) = check_value(arg, v) {
                        return Err(self.error(
                            setting.line,
                            format!("{} in [{name}]: {}", setting.key, clap_message(&e)),
                        ));
                    }
                }
                sources.0.push((arg.get_id().to_string(), setting.line));
                updates.push((arg.get_id().clone(), values));
            }
            // The file beats an option's environment variable (it is the more specific of
            // the two); the command line beats both.
            for (id, values) in updates {
                command = command.mut_arg(id, |a| {
                    a.default_values(
                        values
                            .iter()
                            .map(|v| OsStr::from(v.to_string_lossy().into_owned())),
                    )
                    .env(None)
                });
            }
        }
        Ok((command, sources))
    }

    /// The option's values for one setting, checked against what the option takes.
    fn values_for(
        &self,
        arg: &clap::Arg,
        setting: &Setting,
        section: &str,
        dir: &Path,
    ) -> Result<Vec<OsString>, CellError> {
        let switch = !arg.get_action().takes_values();
        let many = matches!(arg.get_action(), ArgAction::Append);
        let key = &setting.key;
        let wrong = |what: &str| self.error(setting.line, format!("{key} in [{section}]: {what}"));
        let texts = match (&setting.value, switch) {
            (Value::Switch(on), true) => vec![on.to_string()],
            (_, true) => {
                return Err(wrong(&format!(
                    "a switch: write {key} = true or {key} = false"
                )));
            }
            (Value::Switch(on), false) => vec![on.to_string()],
            (Value::Text(t), false) => vec![t.clone()],
            (Value::List(items), false) if many => items.clone(),
            (Value::List(_), false) => {
                return Err(wrong("takes one value, not a list"));
            }
            (Value::Table, false) => return Err(wrong("a table is not a value of an option")),
        };
        let path = arg.get_value_parser().type_id() == std::any::TypeId::of::<PathBuf>();
        Ok(texts
            .into_iter()
            .map(|t| {
                if path && Path::new(&t).is_relative() {
                    dir.join(t).into_os_string()
                } else {
                    OsString::from(t)
                }
            })
            .collect())
    }
}

impl Value {
    fn from_toml(value: &DeValue<'_>) -> Value {
        let scalar = |v: &DeValue<'_>| -> Option<String> {
            Some(match v {
                DeValue::String(s) => s.to_string(),
                DeValue::Integer(i) => {
                    let digits = i.as_str().replace('_', "");
                    i128::from_str_radix(&digits, i.radix()).map_or(digits, |n| n.to_string())
                }
                DeValue::Float(f) => {
                    let raw = f.as_str().replace('_', "");
                    raw.parse::<f64>().map_or(raw, |x| x.to_string())
                }
                DeValue::Boolean(b) => b.to_string(),
                DeValue::Datetime(d) => d.to_string(),
                DeValue::Array(_) | DeValue::Table(_) => return None,
            })
        };
        match value {
            DeValue::Boolean(b) => Value::Switch(*b),
            DeValue::Array(items) => {
                let texts: Option<Vec<String>> =
                    items.iter().map(|v| scalar(v.get_ref())).collect();
                texts.map_or(Value::Table, Value::List)
            }
            DeValue::Table(_) => Value::Table,
            other => Value::Text(scalar(other).unwrap_or_default()),
        }
    }
}

/// Which lines of the file set which options (by id), for `--check-config`.
#[derive(Clone, Debug, Default)]
pub struct Sources(Vec<(String, usize)>);

impl Sources {
    fn line(&self, id: &str) -> Option<usize> {
        self.0.iter().find(|(i, _)| i == id).map(|(_, l)| *l)
    }
}

/// Runs one value through the option's own parser (the same checks, ranges and possible
/// values as on the command line), alone: the file's line is then the one to blame.
fn check_value(arg: &clap::Arg, value: &OsString) -> Result<(), clap::Error> {
    let long = arg.get_long().unwrap_or("value");
    let mut probe = clap::Arg::new(arg.get_id().clone())
        .long(long.to_string())
        .value_parser(arg.get_value_parser().clone())
        .action(ArgAction::Set);
    if let Some(names) = arg.get_value_names() {
        probe = probe.value_names(names.iter().map(|n| n.to_string()));
    }
    let mut given = OsString::from(format!("--{long}="));
    given.push(value);
    Command::new("cell")
        .no_binary_name(true)
        .arg(probe)
        .try_get_matches_from([given])
        .map(|_| ())
}

/// A stage's option that a cell file may set: not help, version or the cell options.
fn is_setting(arg: &clap::Arg) -> bool {
    arg.get_long().is_some()
        && !matches!(
            arg.get_action(),
            ArgAction::Help | ArgAction::HelpShort | ArgAction::HelpLong | ArgAction::Version
        )
        && !["config", "check_config"].contains(&arg.get_id().as_str())
}

/// The file key of an option: its long name with `_` for `-`.
fn key_of(arg: &clap::Arg) -> String {
    arg.get_long().unwrap_or_default().replace('-', "_")
}

fn stage_of(section: &str, stage: StageName) -> String {
    if section == COMMON_SECTION {
        "shared by every stage".into()
    } else {
        format!("the options of {}", stage.binary())
    }
}

/// ", did you mean `x`?" when a known name is one or two edits away.
fn did_you_mean<'a>(name: &str, known: impl Iterator<Item = &'a str>) -> String {
    known
        .map(|k| (strsim::levenshtein(name, k), k))
        .filter(|(d, _)| *d <= 2)
        .min()
        .map_or_else(String::new, |(_, k)| format!(" (did you mean `{k}`?)"))
}

/// clap's message without its "error: " and its "For more information" tail.
fn clap_message(e: &clap::Error) -> String {
    let text = e.to_string();
    let text = text.strip_prefix("error: ").unwrap_or(&text);
    let text = text.split("\n\n").next().unwrap_or(text);
    text.trim().replace('\n', " ")
}

/// The ids of the options every stage shares ([`crate::runtime::IpcArgs`]), which the cell
/// file holds in [`COMMON_SECTION`].
pub fn common_options() -> Vec<String> {
    <crate::runtime::IpcArgs as clap::Args>::augment_args(Command::new("ids"))
        .get_arguments()
        .map(|a| a.get_id().to_string())
        .collect()
}

/// What a parse gave: arguments to run with, or (`--check-config`) those and the report.
pub enum Parsed<C> {
    /// Run with these arguments.
    Run(C),
    /// `--check-config`: the arguments, and the report to print: every setting as TOML
    /// with where it came from.
    Check(C, String),
}

/// Why a stage's command line and cell file gave no arguments to run with.
#[derive(Debug, thiserror::Error)]
pub enum ParseError {
    /// clap refused the command line, or it asked for `--help` or `--version` (clap's
    /// error prints the text and gives the exit code).
    #[error(transparent)]
    Clap(#[from] clap::Error),
    /// The cell file is wrong.
    #[error(transparent)]
    Cell(#[from] CellError),
}

/// Parses a stage's command line `argv` (program name first) with its cell file: clap's
/// parse first (help, version, flag errors), then, in the service mode with `--config`,
/// again with the file's values as defaults. `common` names the options of [`COMMON_SECTION`]
/// ([`common_options`]). The stage's `main` ([`crate::runtime::stage_main`]) reports the
/// error or runs the result.
pub fn try_parse_from<C: Parser>(
    stage: StageName,
    argv: Vec<OsString>,
    common: &[String],
) -> Result<Parsed<C>, ParseError> {
    let matches = C::command().try_get_matches_from(&argv)?;
    let config = matches
        .try_get_one::<PathBuf>("config")
        .ok()
        .flatten()
        .cloned();
    let (None, Some(path)) = (matches.subcommand_name(), config) else {
        return Ok(Parsed::Run(C::from_arg_matches(&matches)?));
    };
    let file = CellFile::read(&path)?;
    let (command, sources) = file.apply(C::command(), stage, common)?;
    let matches = command.clone().try_get_matches_from(&argv)?;
    let cli = C::from_arg_matches(&matches)?;
    if matches.get_flag("check_config") {
        let declared: Vec<String> = C::command()
            .get_arguments()
            .map(|a| a.get_id().to_string())
            .collect();
        let report = report(
            &declared, &command, &matches, &sources, &file, stage, common,
        );
        return Ok(Parsed::Check(cli, report));
    }
    Ok(Parsed::Run(cli))
}

/// The settings a stage runs with, as TOML, each with where it came from.
fn report(
    declared: &[String],
    command: &Command,
    matches: &ArgMatches,
    sources: &Sources,
    file: &CellFile,
    stage: StageName,
    common: &[String],
) -> String {
    let mut out = format!(
        "# {} with {}: every setting and where it comes from\n",
        stage.binary(),
        file.path().display()
    );
    for (title, in_common) in [(COMMON_SECTION, true), (stage.section(), false)] {
        out.push_str(&format!("[{title}]\n"));
        // In the order the stage declares them (setting a default moves an option last).
        let mut args: Vec<&clap::Arg> = command.get_arguments().filter(|a| is_setting(a)).collect();
        args.sort_by_key(|a| declared.iter().position(|d| d == a.get_id().as_str()));
        for arg in args {
            let id = arg.get_id().as_str();
            if common.iter().any(|c| c == id) != in_common {
                continue;
            }
            let raw: Vec<String> = matches
                .get_raw(id)
                .map(|v| v.map(|s| s.to_string_lossy().into_owned()).collect())
                .unwrap_or_default();
            let value = match raw.as_slice() {
                [] => String::new(),
                [one] if !matches!(arg.get_action(), ArgAction::Append) => toml_text(one),
                many => format!(
                    "[{}]",
                    many.iter()
                        .map(|v| toml_text(v))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            };
            let from = match matches.value_source(id) {
                Some(ValueSource::CommandLine) => "command line".to_string(),
                Some(ValueSource::EnvVariable) => "environment".to_string(),
                _ => sources.line(id).map_or("default".to_string(), |l| {
                    format!("{}:{l}", file.path().display())
                }),
            };
            if raw.is_empty() {
                out.push_str(&format!("# {}  (not set)\n", key_of(arg)));
            } else {
                out.push_str(&format!("{} = {value}  # {from}\n", key_of(arg)));
            }
        }
    }
    out
}

/// A value as TOML: numbers and switches bare, everything else quoted.
fn toml_text(v: &str) -> String {
    if v == "true"
        || v == "false"
        || v.parse::<i64>().is_ok()
        || v.parse::<f64>().is_ok_and(f64::is_finite)
    {
        v.to_string()
    } else {
        format!("{v:?}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser, Debug)]
    #[command(name = "evgest-framer", args_conflicts_with_subcommands = true)]
    struct Cli {
        #[command(subcommand)]
        sub: Option<Sub>,
        /// Bins.
        #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u8).range(1..=8))]
        bins: u8,
        #[arg(long, value_enum, default_value = "time")]
        accumulate: Mode,
        #[arg(long)]
        plain: bool,
        #[arg(long = "allow-sender")]
        allow_sender: Vec<std::net::IpAddr>,
        #[arg(long)]
        model: Option<PathBuf>,
        #[command(flatten)]
        ipc: crate::runtime::IpcArgs,
        #[command(flatten)]
        cell: CellArgs,
    }

    #[derive(clap::Subcommand, Debug)]
    enum Sub {
        Offline {
            #[arg(long)]
            config: Option<PathBuf>,
        },
    }

    #[derive(clap::ValueEnum, Clone, Debug, PartialEq)]
    enum Mode {
        Time,
        Count,
    }

    fn common() -> Vec<String> {
        vec!["ipc_prefix".into(), "stats_interval_ms".into()]
    }

    fn parse(text: &str, args: &[&str]) -> Result<Parsed<Cli>, ParseError> {
        let dir =
            std::env::temp_dir().join(format!("evgest-cell-{}-{}", std::process::id(), text.len()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cell1.toml");
        std::fs::write(&path, text).unwrap();
        let mut argv: Vec<OsString> = vec!["evgest-framer".into()];
        argv.extend(
            args.iter()
                .map(|a| OsString::from(a.replace("FILE", &path.display().to_string()))),
        );
        try_parse_from::<Cli>(StageName::Framer, argv, &common())
    }

    fn run(text: &str, args: &[&str]) -> Cli {
        match parse(text, args).unwrap() {
            Parsed::Run(c) | Parsed::Check(c, _) => c,
        }
    }

    fn error(text: &str) -> String {
        match parse(text, &["--config", "FILE"]) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("accepted: {text}"),
        }
    }

    #[test]
    fn the_file_sets_defaults_and_the_command_line_wins() {
        let text = "[cell]\nipc_prefix = \"cell2\"\n[framer]\nbins = 4\naccumulate = \"count\"\nplain = true\nallow_sender = [\"10.0.0.1\", \"10.0.0.2\"]\nmodel = \"m/x.onnx\"\n";
        let c = run(text, &["--config", "FILE"]);
        assert_eq!(
            (c.bins, c.accumulate.clone(), c.plain),
            (4, Mode::Count, true)
        );
        assert_eq!(c.ipc.ipc_prefix, "cell2");
        assert_eq!(c.allow_sender.len(), 2);
        let model = c.model.unwrap();
        assert!(
            model.is_absolute() && model.ends_with("m/x.onnx"),
            "relative to the file: {model:?}"
        );
        let c = run(
            text,
            &[
                "--config",
                "FILE",
                "--bins",
                "2",
                "--allow-sender",
                "10.0.0.9",
            ],
        );
        assert_eq!(c.bins, 2);
        assert_eq!(
            c.allow_sender,
            vec!["10.0.0.9".parse::<std::net::IpAddr>().unwrap()]
        );
        // Without --config, or in another mode, the file plays no part.
        assert_eq!(run(text, &[]).bins, 8);
        assert!(run(text, &["offline", "--config", "FILE"]).sub.is_some());
    }

    #[test]
    fn mistakes_name_the_line_and_what_is_allowed() {
        let e = error("[framer]\nbins = 4\nbinz = 3\n");
        assert!(
            e.contains("cell1.toml:3: unknown key `binz` in [framer] (did you mean `bins`?)"),
            "{e}"
        );
        assert!(
            e.contains("are: bins, accumulate, plain, allow_sender, model"),
            "{e}"
        );
        for (text, expected) in [
            (
                "[framer]\nbins = 9\n",
                vec![":2: bins in [framer]", "1..=8"],
            ),
            (
                "[framer]\naccumulate = \"area\"\n",
                vec![":2:", "time, count"],
            ),
            (
                "[framer]\nbins = \"four\"\n",
                vec![":2: bins in [framer]: invalid value 'four'"],
            ),
            (
                "[framer]\nplain = \"yes\"\n",
                vec![":2: plain in [framer]: a switch: write plain = true"],
            ),
            (
                "[framer]\nbins = [1, 2]\n",
                vec!["takes one value, not a list"],
            ),
            (
                "\n[framr]\nbins = 1\n",
                vec![":2: unknown section [framr] (did you mean `framer`?)"],
            ),
            ("bins = 1\n", vec![":1: `bins` outside a section"]),
            (
                "[framer]\nipc_prefix = \"x\"\n",
                vec![":2: `ipc_prefix` belongs in [cell]"],
            ),
            (
                "[cell]\nbins = 3\n",
                vec![":2: `bins` is not shared by every stage"],
            ),
            (
                "[framer\nbins = 1\n",
                vec!["cell1.toml: not valid TOML", "line 1"],
            ),
        ] {
            let e = error(text);
            for want in expected {
                assert!(e.contains(want), "{text:?}: {want:?} not in {e}");
            }
        }
        // Other stages' sections and the robot side are theirs to check.
        let c = run(
            "plan = \"p.toml\"\n[acquire]\nwhatever = 1\n[validation]\n",
            &["--config", "FILE"],
        );
        assert_eq!(c.bins, 8);
    }

    #[test]
    fn check_config_reports_every_setting_and_its_source() {
        let Parsed::Check(_, report) = parse(
            "[framer]\nbins = 4\nallow_sender = [\"10.0.0.1\"]\n",
            &["--config", "FILE", "--check-config", "--plain"],
        )
        .unwrap() else {
            panic!("--check-config")
        };
        assert!(
            report.contains("[cell]\nipc_prefix = \"evgest\"  # default\n"),
            "{report}"
        );
        assert!(
            report.contains("bins = 4  # ") && report.contains("cell1.toml:2"),
            "{report}"
        );
        assert!(report.contains("plain = true  # command line"), "{report}");
        assert!(report.contains("allow_sender = [\"10.0.0.1\"]"), "{report}");
        assert!(report.contains("# model  (not set)"), "{report}");
        let bins = report.find("bins =").unwrap();
        assert!(
            bins < report.find("plain =").unwrap(),
            "declared order: {report}"
        );
    }
}
