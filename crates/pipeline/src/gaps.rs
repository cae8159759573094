//! What a numbered stream lost, as its receiver counts it: samples numbered one by one
//! (event batches, frames, classifications) whose missing numbers are the samples that
//! never arrived. A number at or below the last one is a sender that started over (a
//! restarted stage numbers anew) and loses nothing.

/// The last number seen of one stream.
#[derive(Clone, Copy, Debug, Default)]
pub struct SequenceGaps {
    last: Option<u64>,
}

impl SequenceGaps {
    /// Numbers missing just before `seq`; remembers `seq`.
    pub fn push(&mut self, seq: u64) -> u64 {
        let missing = match self.last {
            Some(last) if seq > last => seq - last - 1,
            _ => 0,
        };
        self.last = Some(seq);
        missing
    }

    /// Forgets the last number (the receiver knows the stream started over).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_numbers_are_counted_and_a_restart_loses_nothing() {
        let mut g = SequenceGaps::default();
        assert_eq!(g.push(5), 0, "the first number says nothing");
        assert_eq!(g.push(6), 0);
        assert_eq!(g.push(9), 2);
        assert_eq!(g.push(0), 0, "a sender that started over");
        assert_eq!(g.push(1), 0);
        assert_eq!(g.push(1), 0, "a repeat");
        g.reset();
        assert_eq!(g.push(100), 0);
    }
}
