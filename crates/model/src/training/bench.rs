//! Recording labelled data at the bench: the commands an operator gives (by key, or by a
//! UDP datagram from a pedal or a script), the live label track of a session, and where
//! the next take goes.
//!
//! `evgest-acquire takes` records one gesture per take into `DIR/<class>/<name>_<n>_…`;
//! `evgest-acquire session` records continuously while a key per class marks what the
//! operator does now. Both take their commands from here, so a key and a datagram can never
//! mean different things.

use std::path::{Path, PathBuf};

/// What the operator asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// Start a take (after the countdown), or stop the one running.
    Toggle,
    /// Start a take (after the countdown) when none is running or counting down; a session
    /// ignores it.
    Start,
    /// Stop the take running; in a session, stop and exit (as [`Command::Quit`]).
    Stop,
    /// From now on the operator does this class (`None`: nothing, or a transition).
    Label(Option<usize>),
    /// Stop, write what was recorded and exit.
    Quit,
}

/// Reads a UDP command: `toggle`, `start`, `stop`, `quit`, `none`, a class name, or
/// `label NAME` (case and surrounding white space ignored).
pub fn parse_command(text: &str, classes: &[String]) -> Result<Command, String> {
    let t = text.trim().to_ascii_lowercase();
    let word = t.strip_prefix("label").map(str::trim).unwrap_or(&t);
    Ok(match word {
        "toggle" | "pedal" => Command::Toggle,
        "start" => Command::Start,
        "stop" => Command::Stop,
        "quit" | "exit" => Command::Quit,
        "none" | "transition" => Command::Label(None),
        _ => match classes.iter().position(|c| c.eq_ignore_ascii_case(word)) {
            Some(k) => Command::Label(Some(k)),
            None => {
                return Err(format!(
                    "'{}': send toggle, start, stop, quit, none or a class ({})",
                    text.trim(),
                    classes.join(", ")
                ));
            }
        },
    })
}

/// The key of a command: space or Enter toggles, 1–9 picks a class, 0 or n means none, q
/// (or Esc) quits.
pub fn key_command(key: char, classes: &[String]) -> Option<Command> {
    match key {
        ' ' | '\n' | '\r' => Some(Command::Toggle),
        'q' | '\u{1b}' => Some(Command::Quit),
        '0' | 'n' => Some(Command::Label(None)),
        '1'..='9' => {
            let k = key as usize - '1' as usize;
            (k < classes.len()).then_some(Command::Label(Some(k)))
        }
        _ => None,
    }
}

/// The keys, as a line to show the operator.
pub fn key_help(classes: &[String]) -> String {
    let keys: Vec<String> = classes
        .iter()
        .take(9)
        .enumerate()
        .map(|(i, c)| format!("{} {c}", i + 1))
        .collect();
    format!("keys: {}, 0 none, q quit", keys.join(", "))
}

/// A labelled stretch of a session: class, `[t_start, t_end)` µs.
pub type Stretch = (usize, i64, i64);

/// The label being given and the stretches already closed.
#[derive(Clone, Debug, Default)]
pub struct LabelTrack {
    current: Option<(usize, i64)>,
    closed: Vec<Stretch>,
}

impl LabelTrack {
    /// From sensor time `t` on the operator does `class` (or nothing).
    pub fn set(&mut self, class: Option<usize>, t: i64) {
        if let Some((c, start)) = self.current.take()
            && t > start
        {
            self.closed.push((c, start, t));
        }
        self.current = class.map(|c| (c, t));
    }

    /// The class being labelled now.
    pub fn current(&self) -> Option<usize> {
        self.current.map(|(c, _)| c)
    }

    /// Closes the running stretch at `t_end` and returns every stretch.
    pub fn finish(mut self, t_end: i64) -> Vec<Stretch> {
        self.set(None, t_end);
        self.closed
    }
}

/// The paths of take `n`: `<name>_<n>_events.npy` and `<name>_<n>_labels.csv`.
pub fn take_paths(dir: &Path, name: &str, n: u32) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("{name}_{n}_events.npy")),
        dir.join(format!("{name}_{n}_labels.csv")),
    )
}

/// The first take number from 1 whose events file does not exist yet: takes are never
/// overwritten, and a second run goes on numbering where the first stopped.
pub fn next_take(dir: &Path, name: &str) -> u32 {
    (1..)
        .find(|&n| !take_paths(dir, name, n).0.exists())
        .expect("a free number")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn classes() -> Vec<String> {
        ["idle", "pick", "place", "screw"]
            .map(String::from)
            .to_vec()
    }

    #[test]
    fn keys_and_datagrams_mean_the_same() {
        let c = classes();
        assert_eq!(key_command(' ', &c), Some(Command::Toggle));
        assert_eq!(key_command('2', &c), Some(Command::Label(Some(1))));
        assert_eq!(key_command('5', &c), None);
        assert_eq!(key_command('0', &c), Some(Command::Label(None)));
        assert_eq!(key_command('q', &c), Some(Command::Quit));
        assert_eq!(parse_command(" Toggle\n", &c), Ok(Command::Toggle));
        assert_eq!(parse_command("label PICK", &c), Ok(Command::Label(Some(1))));
        assert_eq!(parse_command("screw", &c), Ok(Command::Label(Some(3))));
        assert_eq!(parse_command("none", &c), Ok(Command::Label(None)));
        let e = parse_command("jump", &c).unwrap_err();
        assert!(
            e.contains("'jump'") && e.contains("idle, pick, place, screw"),
            "{e}"
        );
        assert_eq!(
            key_help(&c),
            "keys: 1 idle, 2 pick, 3 place, 4 screw, 0 none, q quit"
        );
    }

    #[test]
    fn a_track_closes_stretches_at_each_change() {
        let mut t = LabelTrack::default();
        t.set(Some(1), 100);
        t.set(Some(1), 100); // the same instant twice: no empty stretch
        t.set(None, 900);
        t.set(Some(3), 1000);
        assert_eq!(t.current(), Some(3));
        assert_eq!(t.finish(2500), vec![(1, 100, 900), (3, 1000, 2500)]);
    }

    #[test]
    fn takes_are_numbered_after_the_existing_ones() {
        let dir = std::env::temp_dir().join(format!("evgest-takes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(next_take(&dir, "t"), 1);
        std::fs::write(take_paths(&dir, "t", 1).0, b"").unwrap();
        std::fs::write(take_paths(&dir, "t", 2).0, b"").unwrap();
        assert_eq!(next_take(&dir, "t"), 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
