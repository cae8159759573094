//! jAER datagram sequence numbers: losses, duplicates, reordering, restarts, and numbers no
//! single datagram may make the tracker believe.
//!
//! jAER numbers datagrams 1, 2, 3, … as an `int32` and wraps from 2³¹−1 to 0, so the
//! numbers live in a 31-bit circle: a number with bit 31 set is never sent ([`Verdict::Invalid`]).
//! A small step forward is ordinary (the numbers skipped are lost); a number a little behind
//! the highest is a late arrival (delivered; it fills its gap) or a duplicate. Anything else
//! is either a poisoned datagram or a genuine discontinuity, and one datagram is not enough
//! to tell: a jump forward beyond [`WINDOW`] is held until the next datagram confirms it
//! ([`Verdict::Jump`], [`Verdict::JumpConfirmed`]); numbers far behind are dropped as stale
//! until [`RESYNC_AFTER`] of them in a row, each following the one before, show a new
//! numbering ([`Verdict::Resync`]). A `1` below the highest is jAER restarting its output.
//! So one hostile datagram costs at most itself, a burst of them at most
//! `RESYNC_AFTER − 1` genuine datagrams, and no number counts more than [`WINDOW`] lost
//! datagrams (a confirmed jump counts none).

/// How far (in datagrams) a number may move from the highest before it needs confirming;
/// also how far back late arrivals are recognised.
pub const WINDOW: u32 = 1024;
/// Consecutive stale datagrams, numbered one after the other, that start a new numbering.
pub const RESYNC_AFTER: u32 = 3;
/// jAER's numbers are a non-negative `int32`: they wrap modulo 2³¹.
const MODULUS_MASK: u32 = (1 << 31) - 1;
const HALF: u32 = 1 << 30;

/// What to do with a datagram, by its sequence number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Newer than anything before; `lost` datagrams were skipped over.
    InOrder {
        /// Numbers between the previous highest and this one (0..[`WINDOW`]).
        lost: u64,
    },
    /// Older than the newest, not seen before: deliver it; it fills one gap.
    Reordered,
    /// Seen before: drop it.
    Duplicate,
    /// Far older than the window: drop it (it may be one of a new numbering, see
    /// [`Verdict::Resync`]).
    Stale,
    /// The sender started over at 1: deliver it.
    Restart,
    /// The last [`RESYNC_AFTER`] datagrams were stale and numbered in a row: the sender's
    /// numbering changed (a restart whose datagram 1 was lost). Deliver this one.
    Resync,
    /// Too far ahead to believe from one datagram: hold it (the caller may keep a copy)
    /// until the next datagram says whether it is genuine.
    Jump,
    /// This datagram follows the held jump: the jump was genuine. Deliver the held datagram
    /// first, then this one. `skipped` numbers lie between the old highest and them; they
    /// are not counted as lost, since a renumbering (a restarted sender) and a long outage
    /// look the same.
    JumpConfirmed {
        /// Numbers strictly between the old highest and this one, the held one left out.
        skipped: u64,
    },
    /// Bit 31 set: jAER never sends such a number. Drop it.
    Invalid,
}

/// Tracks the sequence numbers of one sender.
#[derive(Clone, Debug, Default)]
pub struct SequenceTracker {
    highest: Option<u32>,
    /// Bit i set: `highest - i` was seen.
    seen: [u64; (WINDOW / 64) as usize],
    /// A forward jump waiting for its confirmation.
    held: Option<u32>,
    /// The last stale number and how many stale numbers in a row led to it.
    stale_run: Option<(u32, u32)>,
    /// The numbers went from 2³¹−1 to 0 since the tracker started: a late 1 is not a restart.
    wrapped: bool,
}

/// `to - from` on jAER's 31-bit circle, in `0..2³¹`.
fn forward(from: u32, to: u32) -> u32 {
    to.wrapping_sub(from) & MODULUS_MASK
}

impl SequenceTracker {
    /// The number of the held, unconfirmed jump, if any.
    pub fn held_jump(&self) -> Option<u32> {
        self.held
    }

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

    /// Starts over with `seq` as the only number seen.
    fn start_at(&mut self, seq: u32) {
        *self = SequenceTracker::default();
        self.highest = Some(seq);
        self.mark(0);
    }

    /// Moves the highest number `step` forward to `seq`.
    fn step_to(&mut self, seq: u32, step: u32) {
        self.advance(step);
        self.highest = Some(seq);
        self.mark(0);
    }

    /// Judges the next datagram's number `seq` and remembers it; the first number a tracker
    /// sees is `InOrder { lost: 0 }`.
    pub fn check(&mut self, seq: u32) -> Verdict {
        if seq > MODULUS_MASK {
            return Verdict::Invalid;
        }
        let Some(highest) = self.highest else {
            self.start_at(seq);
            return Verdict::InOrder { lost: 0 };
        };
        let ahead = forward(highest, seq);
        if ahead != 0 && ahead < HALF {
            self.stale_run = None;
            if ahead <= WINDOW {
                self.held = None;
                self.wrapped |= seq < highest;
                self.step_to(seq, ahead);
                return Verdict::InOrder {
                    lost: (ahead - 1) as u64,
                };
            }
            if let Some(held) = self.held.take() {
                let after_held = forward(held, seq);
                if after_held != 0 && after_held <= WINDOW {
                    self.step_to(seq, ahead);
                    if after_held < WINDOW {
                        self.mark(after_held);
                    }
                    // Every number between the old highest and seq but the held one.
                    return Verdict::JumpConfirmed {
                        skipped: (ahead - 2) as u64,
                    };
                }
            }
            self.held = Some(seq);
            return Verdict::Jump;
        }
        let behind = forward(seq, highest);
        let late_after_wrap = self.wrapped && behind < WINDOW && !self.was_seen(behind);
        if seq == 1 && highest != 1 && !late_after_wrap {
            self.start_at(1);
            return Verdict::Restart;
        }
        if behind < WINDOW {
            self.stale_run = None;
            return if self.was_seen(behind) {
                Verdict::Duplicate
            } else {
                self.mark(behind);
                Verdict::Reordered
            };
        }
        let run = match self.stale_run {
            Some((last, n)) if forward(last, seq) == 1 => n + 1,
            _ => 1,
        };
        if run >= RESYNC_AFTER {
            self.start_at(seq);
            return Verdict::Resync;
        }
        self.stale_run = Some((seq, run));
        Verdict::Stale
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
        assert_eq!(s.check(3 + WINDOW), Verdict::InOrder { lost: 1023 });
        assert_eq!(s.check(2), Verdict::Stale);
        // Across word boundaries: 70 behind was seen, 69 not.
        let mut s = SequenceTracker::default();
        s.check(100);
        s.check(170);
        assert_eq!(s.check(100), Verdict::Duplicate);
        assert_eq!(s.check(101), Verdict::Reordered);
        assert_eq!(s.check(101), Verdict::Duplicate);
    }

    #[test]
    fn jaer_wraps_from_int32_max_to_zero() {
        let mut s = SequenceTracker::default();
        s.check(i32::MAX as u32 - 1);
        assert_eq!(s.check(i32::MAX as u32), Verdict::InOrder { lost: 0 });
        assert_eq!(s.check(0), Verdict::InOrder { lost: 0 });
        assert_eq!(s.check(2), Verdict::InOrder { lost: 1 });
        assert_eq!(
            s.check(1),
            Verdict::Reordered,
            "1 after the wrap is late, not a restart"
        );
        assert_eq!(s.check(i32::MAX as u32), Verdict::Duplicate);
    }

    #[test]
    fn a_poisoned_number_never_blinds_the_stream() {
        // The fault of issue 08: 0xFFFFFFF0 in the middle of a stream.
        let mut s = SequenceTracker::default();
        for n in 1..=10 {
            s.check(n);
        }
        assert_eq!(s.check(0xFFFF_FFF0), Verdict::Invalid);
        // A forward poison within 31 bits: held, never believed, no loss counted.
        assert_eq!(s.check(0x3000_0000), Verdict::Jump);
        assert_eq!(s.check(11), Verdict::InOrder { lost: 0 });
        assert_eq!(s.held_jump(), None);
        assert_eq!(s.check(12), Verdict::InOrder { lost: 0 });
        // A poison far behind: stale, and one alone never resynchronises.
        assert_eq!(s.check(0x5000_0000), Verdict::Stale);
        assert_eq!(s.check(13), Verdict::InOrder { lost: 0 });
        for n in 14..100 {
            assert_eq!(s.check(n), Verdict::InOrder { lost: 0 });
        }
    }

    #[test]
    fn a_genuine_jump_is_confirmed_by_the_next_datagram() {
        let mut s = SequenceTracker::default();
        s.check(10);
        assert_eq!(s.check(10 + 5000), Verdict::Jump);
        assert_eq!(s.check(10 + 5001), Verdict::JumpConfirmed { skipped: 4999 });
        assert_eq!(
            s.check(10 + 5000),
            Verdict::Duplicate,
            "the held one is seen"
        );
        assert_eq!(s.check(10 + 5002), Verdict::InOrder { lost: 0 });
        // A second jump replaces an unconfirmed one.
        assert_eq!(s.check(900_000), Verdict::Jump);
        assert_eq!(s.check(2_000_000), Verdict::Jump);
        assert_eq!(
            s.check(2_000_003),
            Verdict::JumpConfirmed { skipped: 1_994_989 }
        );
    }

    #[test]
    fn a_restart_whose_datagram_one_was_lost_resynchronises() {
        let mut s = SequenceTracker::default();
        for n in 100_000..100_010 {
            s.check(n);
        }
        // jAER restarted; its 1 was lost: 2, 3 are stale, 4 starts the new numbering.
        assert_eq!(s.check(2), Verdict::Stale);
        assert_eq!(s.check(3), Verdict::Stale);
        assert_eq!(s.check(4), Verdict::Resync);
        assert_eq!(s.check(5), Verdict::InOrder { lost: 0 });
        // Stale numbers that do not follow each other never resynchronise.
        for n in [70_000, 80_000, 60_000, 50_000, 40_000] {
            let _ = s.check(n);
        }
        assert_eq!(s.check(6), Verdict::InOrder { lost: 0 });
    }

    #[test]
    fn no_number_counts_more_than_a_window_of_losses() {
        // Whatever the numbers, lost per datagram stays below WINDOW until confirmed.
        let mut s = SequenceTracker::default();
        let mut state = 7u64;
        for _ in 0..100_000 {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            let n = (state >> 32) as u32;
            if let Verdict::InOrder { lost } = s.check(n) {
                assert!(lost < WINDOW as u64);
            }
        }
    }
}
