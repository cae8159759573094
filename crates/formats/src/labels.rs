//! Label files of recordings: which action happens when.
//!
//! Two formats. The *labels file* `evgest-classifier offline --labels` reads: one
//! `label, start_us, end_us` line per labelled stretch, in the recording's timestamps, `#`
//! comments and blank lines allowed; stretches not listed are unlabelled (a transition, or
//! nothing of interest). And EDAT24's `<name>_labels.csv`: one line `start_us, end_us`, the
//! span of the recording's one action in the sensor's absolute µs (its `_events.npy`
//! timestamps start at 0), so that takes recorded here mix with the published dataset.

use std::fmt::Write as _;

/// A labelled stretch `[t_start, t_end)`, µs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Labelled {
    /// The action's name, as the file writes it.
    pub label: String,
    /// The first µs of the stretch, in the recording's timestamps.
    pub t_start: i64,
    /// The µs just after the stretch; [`parse`] refuses an end not after `t_start`.
    pub t_end: i64,
}

/// A line of a labels file that cannot be read; `line` counts from 1.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {why}")]
pub struct LabelsError {
    /// The line of the file, from 1.
    pub line: usize,
    /// What is wrong with it.
    pub why: String,
}

/// Reads a labels file (`label, start_us, end_us` lines).
pub fn parse(text: &str) -> Result<Vec<Labelled>, LabelsError> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |why: String| LabelsError { line: n + 1, why };
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != 3 || f[0].is_empty() {
            return Err(err(format!(
                "expected 'label, start_us, end_us', got '{line}'"
            )));
        }
        let num = |s: &str| {
            s.parse::<i64>()
                .map_err(|_| err(format!("'{s}' is not a time in µs")))
        };
        let (t_start, t_end) = (num(f[1])?, num(f[2])?);
        if t_end <= t_start {
            return Err(err(format!(
                "the end {t_end} is not after the start {t_start}"
            )));
        }
        out.push(Labelled {
            label: f[0].to_string(),
            t_start,
            t_end,
        });
    }
    Ok(out)
}

/// Writes a labels file that [`parse`] reads back, with a comment saying what it is.
pub fn write(labelled: &[Labelled], comment: &str) -> String {
    let mut s = String::new();
    for line in comment.lines() {
        let _ = writeln!(s, "# {line}");
    }
    s.push_str("# label, start_us, end_us (stretches not listed are unlabelled)\n");
    for l in labelled {
        let _ = writeln!(s, "{}, {}, {}", l.label, l.t_start, l.t_end);
    }
    s
}

/// EDAT24's `<name>_labels.csv`: the action's span in absolute sensor µs.
pub fn edat24_line(t_start: i64, t_end: i64) -> String {
    format!("{t_start}, {t_end}\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_round_trip_and_bad_lines_say_where() {
        let l = vec![
            Labelled {
                label: "pick".into(),
                t_start: 0,
                t_end: 1_500_000,
            },
            Labelled {
                label: "screw".into(),
                t_start: 1_800_000,
                t_end: 4_000_000,
            },
        ];
        let text = write(&l, "session s1\nrecorded by hand");
        assert!(text.starts_with("# session s1\n# recorded by hand\n"));
        assert_eq!(parse(&text).unwrap(), l);
        assert_eq!(
            parse("# c\n\nidle, 5, 1\n").unwrap_err().to_string(),
            "line 3: the end 1 is not after the start 5"
        );
        assert!(
            parse("idle, x, 1")
                .unwrap_err()
                .why
                .contains("'x' is not a time")
        );
        assert!(
            parse("idle, 1")
                .unwrap_err()
                .why
                .contains("expected 'label")
        );
        assert_eq!(edat24_line(474027766, 476737769), "474027766, 476737769\n");
    }
}
