//! How a recording is cut into datagrams and paced, as jAER would stream it.
//!
//! A datagram carries up to `events_per_datagram` events (the paper's buffer: 1000) and is
//! cut early when its events span more than `max_span_us`, so a quiet scene is not held back
//! for seconds. Each datagram is due when its last event happened, scaled by the speed.

use crate::recording::RawEvent;
use std::ops::Range;

/// Datagram cutting options.
#[derive(Clone, Copy, Debug)]
pub struct Packing {
    /// The most events in one datagram (default 1000, the paper's buffer), taken as
    /// 1..=[`crate::jaer::MAX_EVENTS_PER_DATAGRAM`].
    pub events_per_datagram: usize,
    /// A datagram ends before an event more than this many µs after its first one (default
    /// 10 000).
    pub max_span_us: i64,
}

impl Default for Packing {
    fn default() -> Self {
        Packing {
            events_per_datagram: 1000,
            max_span_us: 10_000,
        }
    }
}

/// The ranges of `events` that form consecutive datagrams.
pub fn datagrams(events: &[RawEvent], packing: Packing) -> Vec<Range<usize>> {
    let per = packing
        .events_per_datagram
        .clamp(1, crate::jaer::MAX_EVENTS_PER_DATAGRAM);
    let mut out = Vec::with_capacity(events.len() / per + 1);
    let mut start = 0;
    for i in 0..events.len() {
        let full = i - start == per;
        let spread = events[i].t - events[start].t > packing.max_span_us;
        if full || spread {
            out.push(start..i);
            start = i;
        }
    }
    if start < events.len() {
        out.push(start..events.len());
    }
    out
}

/// Seconds after the start at which a datagram whose last event is at `t` is due.
pub fn due_after(t: i64, t0: i64, speed: f64) -> f64 {
    (t - t0) as f64 / 1e6 / speed
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(ts: &[i64]) -> Vec<RawEvent> {
        ts.iter()
            .map(|&t| RawEvent {
                t,
                raw_x: 0,
                raw_y: 0,
                on: true,
            })
            .collect()
    }

    #[test]
    fn cuts_by_count_and_by_span() {
        let p = Packing {
            events_per_datagram: 2,
            max_span_us: 10,
        };
        assert_eq!(datagrams(&at(&[0, 1, 2, 3, 4]), p), vec![0..2, 2..4, 4..5]);
        assert_eq!(datagrams(&at(&[0, 5, 100, 101]), p), vec![0..2, 2..4]);
        assert_eq!(
            datagrams(
                &at(&[0, 5, 100]),
                Packing {
                    events_per_datagram: 10,
                    max_span_us: 10
                }
            ),
            vec![0..2, 2..3]
        );
        assert!(datagrams(&[], p).is_empty());
    }

    #[test]
    fn pacing_scales_with_speed() {
        assert_eq!(due_after(2_000_000, 0, 1.0), 2.0);
        assert_eq!(due_after(2_000_000, 0, 4.0), 0.5);
    }
}
