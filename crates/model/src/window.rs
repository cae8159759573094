//! The sliding window of frames a classifier sees: `length` frames, a new window every
//! `stride` frames. Windows are aligned to frame indices (a window starts at a multiple of
//! the stride), so two classifiers, or a restarted one, classify the same windows. A window
//! holds frames of one segment only ([`evgest_frames::tbr`]): a new segment starts it over, so no
//! window mixes two streams, epochs or the two sides of a skipped gap.

use std::collections::VecDeque;

/// A window length or stride that cannot be used; the message says which.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidWindow(pub String);

/// A window length and stride; stride 1 = 93 % overlap at length 15, stride 2 = 87 %.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowSpec {
    /// Frames per window; at least 1.
    pub length: usize,
    /// Frames from one window to the next; 1..=`length`.
    pub stride: usize,
}

impl WindowSpec {
    /// Refuses a length of 0 or a stride outside 1..=`length`; the message says which.
    pub fn validate(&self) -> Result<(), InvalidWindow> {
        if self.length == 0 {
            return Err(InvalidWindow("window length must be at least 1".into()));
        }
        if self.stride == 0 || self.stride > self.length {
            return Err(InvalidWindow(format!(
                "stride {} must be 1..={} (the window length)",
                self.stride, self.length
            )));
        }
        Ok(())
    }

    /// Share of frames two consecutive windows have in common.
    pub fn overlap(&self) -> f64 {
        (self.length - self.stride) as f64 / self.length as f64
    }

    /// Does a window end at frame `index`?
    pub fn ends_at(&self, index: u64) -> bool {
        index + 1 >= self.length as u64
            && (index + 1 - self.length as u64).is_multiple_of(self.stride as u64)
    }
}

/// The last `length` frames with their indices; frames must come in index order.
#[derive(Debug)]
pub struct SlidingWindow<T> {
    spec: WindowSpec,
    frames: VecDeque<(u64, T)>,
    segment: u32,
    gaps: u64,
    segments: u64,
    run: u64,
}

impl<T> SlidingWindow<T> {
    /// An empty window of `spec`'s length and stride.
    pub fn new(spec: WindowSpec) -> Self {
        SlidingWindow {
            spec,
            frames: VecDeque::with_capacity(spec.length + 1),
            segment: 0,
            gaps: 0,
            segments: 0,
            run: 0,
        }
    }

    /// Its length and stride.
    pub fn spec(&self) -> WindowSpec {
        self.spec
    }

    /// Times the frame sequence broke (missing or repeated index) and the window restarted.
    pub fn gaps(&self) -> u64 {
        self.gaps
    }

    /// Times a new segment started the window over (not counted as gaps).
    pub fn segments(&self) -> u64 {
        self.segments
    }

    /// Adds a frame of segment 0 (see [`SlidingWindow::push_in`]).
    pub fn push(&mut self, index: u64, frame: T) -> (bool, Option<T>) {
        self.push_in(0, index, frame)
    }

    /// Adds a frame; returns true when a window is complete and due.
    ///
    /// A frame of another segment, or one that does not follow the previous one, starts
    /// the window over. A frame evicted from the window is handed back for reuse.
    pub fn push_in(&mut self, segment: u32, index: u64, frame: T) -> (bool, Option<T>) {
        let mut recycled = None;
        if let Some(&(last, _)) = self.frames.back() {
            if segment != self.segment {
                self.segments += 1;
                self.clear();
            } else if index != last + 1 {
                self.gaps += 1;
                self.clear();
            }
        }
        self.segment = segment;
        self.frames.push_back((index, frame));
        if self.frames.len() > self.spec.length {
            recycled = self.frames.pop_front().map(|(_, f)| f);
        }
        let due = self.frames.len() == self.spec.length && self.spec.ends_at(index);
        (due, recycled)
    }

    /// Which of the coming frames `(segment, index)`, pushed in order, is the last to
    /// complete a due window (full, not merely at a due index): what `--when-behind skip`
    /// classifies.
    pub fn last_due_of(&self, coming: impl Iterator<Item = (u32, u64)>) -> Option<usize> {
        let (mut segment, mut last, mut len) = (
            self.segment,
            self.frames.back().map(|&(i, _)| i),
            self.frames.len(),
        );
        let mut found = None;
        for (k, (s, index)) in coming.enumerate() {
            len = match last {
                Some(l) if s == segment && index == l + 1 => (len + 1).min(self.spec.length),
                _ => 1,
            };
            (segment, last) = (s, Some(index));
            if len == self.spec.length && self.spec.ends_at(index) {
                found = Some(k);
            }
        }
        found
    }

    /// Is the window full (whether or not it is due)?
    pub fn is_full(&self) -> bool {
        self.frames.len() == self.spec.length
    }

    /// The frames of the window, oldest first.
    pub fn frames(&self) -> impl Iterator<Item = &T> {
        self.frames.iter().map(|(_, f)| f)
    }

    /// Index of the oldest and newest frame.
    pub fn span(&self) -> Option<(u64, u64)> {
        Some((self.frames.front()?.0, self.frames.back()?.0))
    }

    /// Starts the window over: the next frame begins a new run.
    pub fn clear(&mut self) {
        self.frames.clear();
        self.run += 1;
    }

    /// Which unbroken run of frames the window holds: it changes whenever the window starts
    /// over (a gap, a repeated index, a new segment, [`SlidingWindow::clear`]), so within one
    /// run an index names one frame, which is what lets a classifier reuse work across
    /// windows of a run.
    pub fn run(&self) -> u64 {
        self.run
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn due_indices(spec: WindowSpec, n: u64) -> Vec<u64> {
        let mut w = SlidingWindow::new(spec);
        (0..n).filter(|&i| w.push(i, ()).0).collect()
    }

    #[test]
    fn stride_two_classifies_every_other_frame() {
        let spec = WindowSpec {
            length: 15,
            stride: 2,
        };
        assert_eq!(due_indices(spec, 21), vec![14, 16, 18, 20]);
        assert!((spec.overlap() - 13.0 / 15.0).abs() < 1e-12);
    }

    #[test]
    fn stride_one_classifies_every_frame() {
        let spec = WindowSpec {
            length: 15,
            stride: 1,
        };
        assert_eq!(due_indices(spec, 17), vec![14, 15, 16]);
        assert!((spec.overlap() - 14.0 / 15.0).abs() < 1e-12);
    }

    #[test]
    fn alignment_holds_for_a_late_start() {
        // A classifier that joins at frame 5 (history) still ends windows on 14, 16, ...
        let mut w = SlidingWindow::new(WindowSpec {
            length: 15,
            stride: 2,
        });
        let due: Vec<u64> = (5..25).filter(|&i| w.push(i, ()).0).collect();
        assert_eq!(due, vec![20, 22, 24]);
        assert_eq!(w.span(), Some((10, 24)));
    }

    #[test]
    fn a_gap_restarts_the_window() {
        let mut w = SlidingWindow::new(WindowSpec {
            length: 3,
            stride: 1,
        });
        for i in 0..3 {
            w.push(i, i);
        }
        assert!(w.is_full());
        let (due, _) = w.push(7, 7);
        assert!(!due);
        assert_eq!(w.gaps(), 1);
        assert_eq!(w.frames().copied().collect::<Vec<_>>(), vec![7]);
        // A new run: work kept for the old one must not be reused.
        assert_eq!(w.run(), 1);
        w.push(8, 8);
        assert_eq!(w.run(), 1);
        // A repeated index is a gap too.
        w.push(8, 8);
        assert_eq!((w.gaps(), w.run()), (2, 2));
        w.clear();
        assert_eq!(w.run(), 3);
    }

    #[test]
    fn bad_specs_are_refused() {
        assert!(
            WindowSpec {
                length: 15,
                stride: 0
            }
            .validate()
            .is_err()
        );
        assert!(
            WindowSpec {
                length: 15,
                stride: 16
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn a_new_segment_starts_the_window_over() {
        let mut w = SlidingWindow::new(WindowSpec {
            length: 3,
            stride: 1,
        });
        for i in 0..3 {
            w.push_in(0, i, i);
        }
        // Index 3 follows, but in a new segment: not due, not a gap.
        assert!(!w.push_in(1, 3, 3).0);
        assert_eq!((w.gaps(), w.segments(), w.run()), (0, 1, 1));
        assert_eq!(w.frames().copied().collect::<Vec<_>>(), vec![3]);
    }

    #[test]
    fn skip_finds_the_last_full_window_not_the_last_due_index() {
        let spec = WindowSpec {
            length: 3,
            stride: 1,
        };
        let mut w = SlidingWindow::new(spec);
        w.push_in(0, 0, ());
        // 1, 2, 3 complete windows at 2 and 3; 9 is a due index after a gap, but alone.
        let coming = [(0, 1), (0, 2), (0, 3), (0, 9)];
        assert_eq!(w.last_due_of(coming.into_iter()), Some(2));
        // And the simulation agrees with pushing them.
        let due: Vec<usize> = coming
            .iter()
            .enumerate()
            .filter(|(_, (s, i))| w.push_in(*s, *i, ()).0)
            .map(|(k, _)| k)
            .collect();
        assert_eq!(due, vec![1, 2]);
        // A segment change breaks the run like a gap does.
        let mut w = SlidingWindow::new(spec);
        let coming = [(0, 0), (0, 1), (1, 2), (1, 3)];
        assert_eq!(w.last_due_of(coming.into_iter()), None);
        assert!(!w.push_in(0, 0, ()).0);
    }
}
