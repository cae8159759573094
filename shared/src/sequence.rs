//! jAER datagram sequence numbers: losses, duplicates, reordering, stream restarts.
//!
//! The sender numbers datagrams 1, 2, 3, …; a gap means datagrams were lost on the way, a
//! number seen before is a duplicate, and a number below the highest not yet seen arrived
//! out of order: it is delivered (TBR does not care about order within a frame) and no longer
//! counts as lost. A `1` after higher numbers is a new stream (jAER restarted its output).

/// How far back (in datagrams) late arrivals are still recognised.
pub const WINDOW: u32 = 1024;

/// What to do with a datagram, by its sequence number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Newer than anything before; `lost` datagrams were skipped over.
    InOrder { lost: u64 },
    /// Older than the newest, not seen before: deliver it; it fills one gap.
    Reordered,
    /// Seen before: drop it.
    Duplicate,
    /// Older than the window: cannot tell, drop it.
    Stale,
    /// The sender started over at 1.
    Restart,
}

/// Tracks the sequence numbers of one sender.
#[derive(Clone, Debug, Default)]
pub struct SequenceTracker {
    highest: Option<u32>,
    /// Bit i set: `highest - i` was seen.
    seen: [u64; (WINDOW / 64) as usize],
}

impl SequenceTracker {
    fn mark(&mut self, behind: u32) {
        self.seen[(behind / 64) as usize] |= 1 << (behind % 64);
    }

    fn was_seen(&self, behind: u32) -> bool {
        self.seen[(behind / 64) as usize] & (1 << (behind % 64)) != 0
    }

    /// Shifts the window forward by `n` numbers.
    fn advance(&mut self, n: u32) {
        if n >= WINDOW {
            self.seen = Default::default();
            return;
        }
        let (words, bits) = ((n / 64) as usize, n % 64);
        let len = self.seen.len();
        for i in (0..len).rev() {
            let src = i as isize - words as isize;
            let mut v = if src >= 0 {
                self.seen[src as usize] << bits
            } else {
                0
            };
            if bits > 0 && src > 0 {
                v |= self.seen[src as usize - 1] >> (64 - bits);
            }
            self.seen[i] = v;
        }
    }

    pub fn check(&mut self, seq: u32) -> Verdict {
        let Some(highest) = self.highest else {
            self.highest = Some(seq);
            self.mark(0);
            return Verdict::InOrder { lost: 0 };
        };
        if seq > highest {
            self.advance(seq - highest);
            self.highest = Some(seq);
            self.mark(0);
            return Verdict::InOrder {
                lost: (seq - highest - 1) as u64,
            };
        }
        if seq == 1 && highest > 1 {
            *self = SequenceTracker::default();
            self.highest = Some(1);
            self.mark(0);
            return Verdict::Restart;
        }
        let behind = highest - seq;
        if behind >= WINDOW {
            Verdict::Stale
        } else if self.was_seen(behind) {
            Verdict::Duplicate
        } else {
            self.mark(behind);
            Verdict::Reordered
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_duplicates_reordering_restarts() {
        let mut s = SequenceTracker::default();
        assert_eq!(s.check(5), Verdict::InOrder { lost: 0 });
        assert_eq!(s.check(6), Verdict::InOrder { lost: 0 });
        assert_eq!(s.check(9), Verdict::InOrder { lost: 2 });
        assert_eq!(s.check(9), Verdict::Duplicate);
        assert_eq!(s.check(7), Verdict::Reordered);
        assert_eq!(s.check(7), Verdict::Duplicate);
        assert_eq!(s.check(6), Verdict::Duplicate);
        assert_eq!(s.check(8), Verdict::Reordered);
        assert_eq!(s.check(1), Verdict::Restart);
        assert_eq!(s.check(2), Verdict::InOrder { lost: 0 });
    }

    #[test]
    fn the_window_forgets_old_numbers() {
        let mut s = SequenceTracker::default();
        s.check(1);
        s.check(3);
        assert_eq!(
            s.check(3 + WINDOW),
            Verdict::InOrder {
                lost: WINDOW as u64 - 1
            }
        );
        assert_eq!(s.check(2), Verdict::Stale);
        // Across word boundaries: 70 behind was seen, 69 not.
        let mut s = SequenceTracker::default();
        s.check(100);
        s.check(170);
        assert_eq!(s.check(100), Verdict::Duplicate);
        assert_eq!(s.check(101), Verdict::Reordered);
        assert_eq!(s.check(101), Verdict::Duplicate);
    }
}
