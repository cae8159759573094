//! Turning framed recordings into training windows: where windows start, how short
//! recordings are padded, how train and test are split and classes balanced.
//!
//! Pure index arithmetic; `evgest-framer dataset` does the I/O. [`augment`] varies the
//! events of a recording before they are framed, [`resample`] maps them to another
//! camera's geometry; [`corpus`] finds a folder's recordings.

pub mod augment;
pub mod bench;
pub mod corpus;
pub mod resample;

use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// How train and test are separated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Each recording is cut in time: its last `test_fraction` is test. Windows are built
    /// inside each part, so no test window shares a frame with a training window.
    Time,
    /// The paper's split: all windows of all recordings, balanced, then a seeded random
    /// `test_fraction` of each class is test (windows of one recording can land on both sides).
    Windows,
    /// Whole recordings: those named by `--hold-out` are test, every other one is training
    /// (one fold of leave-one-recording-out).
    Recording,
}

/// What to do with a sequence shorter than one window.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Short {
    /// Fill the window with empty frames (a still scene, what surrounds a short action live)
    /// and slide the action through it as the live window slides over it: a sequence of `n`
    /// frames gives `length − n + 1` windows at step 1, the action at every position.
    Pad,
    /// Leave the sequence out (and say so).
    Skip,
}

/// One window of a sequence: `lead` empty frames, then frames from `start` on, then empty
/// frames up to the window length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowAt {
    /// Empty frames before the sequence's first frame in the window.
    pub lead: usize,
    /// Index in the sequence of the first frame after the lead.
    pub start: usize,
}

/// The windows of a sequence of `n` frames, `step` frames apart.
pub fn windows(n: usize, length: usize, step: usize, short: Short) -> Vec<WindowAt> {
    let step = step.max(1);
    if n == 0 {
        return vec![];
    }
    if n < length {
        return match short {
            Short::Skip => vec![],
            Short::Pad => (0..=length - n)
                .step_by(step)
                .map(|lead| WindowAt { lead, start: 0 })
                .collect(),
        };
    }
    (0..=n - length)
        .step_by(step)
        .map(|start| WindowAt { lead: 0, start })
        .collect()
}

/// Frame indices of a window (`None` = an empty frame), for a sequence of `n` frames.
pub fn window_frames(w: WindowAt, n: usize, length: usize) -> impl Iterator<Item = Option<usize>> {
    (0..length).map(move |i| {
        let f = (i >= w.lead).then(|| w.start + i - w.lead);
        f.filter(|&f| f < n)
    })
}

/// The time where a recording from `t0` to `t1` is cut: the last `test_fraction` is test.
pub fn time_cut(t0: i64, t1: i64, test_fraction: f64) -> i64 {
    t0 + ((t1 - t0) as f64 * (1.0 - test_fraction.clamp(0.0, 1.0))).round() as i64
}

/// Test windows per class for the `Windows` split: `round(n · fraction)`
/// (606 windows per class at 0.1 → 61 test, 545 train, the paper's split).
pub fn test_count(n: usize, test_fraction: f64) -> usize {
    ((n as f64) * test_fraction.clamp(0.0, 1.0)).round() as usize
}

/// A seeded random subset of `k` of the indices `0..n`, in ascending order.
pub fn subset(n: usize, k: usize, rng: &mut impl Rng) -> Vec<usize> {
    let mut all: Vec<usize> = (0..n).collect();
    all.shuffle(rng);
    all.truncate(k.min(n));
    all.sort_unstable();
    all
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn window_starts_with_step_one_and_padding() {
        let starts = |v: Vec<WindowAt>| v.iter().map(|w| (w.lead, w.start)).collect::<Vec<_>>();
        assert_eq!(
            starts(windows(17, 15, 1, Short::Pad)),
            vec![(0, 0), (0, 1), (0, 2)]
        );
        assert_eq!(
            starts(windows(20, 15, 2, Short::Pad)),
            vec![(0, 0), (0, 2), (0, 4)]
        );
        // A 1.3 s pick gives 13 frames: three windows, the action sliding through.
        assert_eq!(
            starts(windows(13, 15, 1, Short::Pad)),
            vec![(0, 0), (1, 0), (2, 0)]
        );
        assert!(windows(13, 15, 1, Short::Skip).is_empty());
        assert!(windows(0, 15, 1, Short::Pad).is_empty());
    }

    #[test]
    fn window_frames_by_hand() {
        let f: Vec<Option<usize>> = window_frames(WindowAt { lead: 1, start: 0 }, 2, 4).collect();
        assert_eq!(f, vec![None, Some(0), Some(1), None]);
        let f: Vec<Option<usize>> = window_frames(WindowAt { lead: 0, start: 3 }, 10, 3).collect();
        assert_eq!(f, vec![Some(3), Some(4), Some(5)]);
    }

    #[test]
    fn the_papers_split_is_545_and_61() {
        assert_eq!(test_count(606, 0.1), 61);
        assert_eq!(606 - test_count(606, 0.1), 545);
        assert_eq!(time_cut(0, 1000, 0.3), 700);
    }

    #[test]
    fn subsets_are_seeded_sorted_and_bounded() {
        let a = subset(100, 10, &mut ChaCha8Rng::seed_from_u64(7));
        assert_eq!(a, subset(100, 10, &mut ChaCha8Rng::seed_from_u64(7)));
        assert_eq!(a.len(), 10);
        assert!(a.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(
            subset(3, 10, &mut ChaCha8Rng::seed_from_u64(7)),
            vec![0, 1, 2]
        );
    }
}
