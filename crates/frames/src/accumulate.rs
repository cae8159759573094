//! Where TBR bins end: by time (the default), by event count, or by area event count.
//!
//! A TBR frame is N binary bins packed into one byte per pixel (see [`crate::tbr`]). This
//! module decides where the bins end; everything after the TBR image (Jet, resize,
//! normalise, windows, classifier) is the same for every variant.
//!
//! - [`Accumulation::Time`]: bins of T/N µs, frames of T, anchored at the first event of an
//!   epoch. Empty frames keep the beat in a still scene.
//! - [`Accumulation::Count`]: a frame is the next E events; bin i holds the frame's events
//!   with index j where `⌊j·N/E⌋ = i`, i.e. `[⌈i·E/N⌉, ⌈(i+1)·E/N⌉)` (constant event count
//!   slicing).
//! - [`Accumulation::Area`]: the sensor is cut into square blocks of `area_px × area_px`
//!   pixels (the last row and column of blocks may be smaller); a bin ends with the event
//!   that makes any one block reach `area_events` events in that bin (Liu & Delbruck's area
//!   event count), and N bins make a frame.
//!
//! Count and area frames follow activity: no frame ever comes without events, so a still
//! scene produces no new frames (and no new classifications). Their span is
//! `[first event, last event + 1)`, half-open like time frames. A stream that ends with an
//! unfinished count or area frame drops it (it would hold fewer bins than a full frame and
//! look like nothing the model was trained on).

use serde::{Deserialize, Serialize};

/// An accumulation that cannot make frames, or a parameter given to the wrong one; the
/// message names it.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidAccumulation(pub String);

/// Default events per frame in count mode. The bundled EDAT24 recordings carry 16 k (idle),
/// 41 k (screw), 85 k (pick) and 107 k (place) events/s, 55 k/s over the four; 5 000 events
/// per frame give the time mode's 10 frames/s at that mean (3 frames/s idle, 21 placing).
pub const DEFAULT_EVENTS_PER_FRAME: u32 = 5_000;
/// Default block side in area mode, pixels (12 × 9 blocks on a DAVIS240C).
pub const DEFAULT_AREA_PX: u16 = 20;
/// Default events one block must receive to end a bin in area mode; the bundled recordings
/// then give 11 frames/s over the four, like the time mode's 10 (1 frame/s idle, 22 placing).
pub const DEFAULT_AREA_EVENTS: u32 = 100;

/// The largest block side accepted (larger than any supported sensor).
const MAX_AREA_PX: u16 = 1024;

/// How the bins of a TBR frame are cut.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "lowercase", deny_unknown_fields)]
pub enum Accumulation {
    /// Bins of T/N µs (T and N from [`crate::tbr::TbrParams`]).
    #[default]
    Time,
    /// Frames of `events_per_frame` events, N bins of equal event counts.
    Count {
        /// Events per frame; [`Accumulation::validate`] wants at least one per bin.
        events_per_frame: u32,
    },
    /// A bin ends when any `area_px × area_px` block received `area_events` events.
    Area {
        /// The side of a square block, pixels (1..=1024).
        area_px: u16,
        /// The events one block must receive in a bin to end it (at least 1).
        area_events: u32,
    },
}

/// The variant alone, as the command line names it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Bins of equal time: [`Accumulation::Time`].
    #[default]
    Time,
    /// Frames of a fixed event count: [`Accumulation::Count`].
    Count,
    /// Bins that end on one block's event count: [`Accumulation::Area`].
    Area,
}

impl Mode {
    /// The name the command line and configuration use: `time`, `count` or `area`.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Time => "time",
            Mode::Count => "count",
            Mode::Area => "area",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Mode {
    type Err = InvalidAccumulation;
    fn from_str(s: &str) -> Result<Mode, InvalidAccumulation> {
        match s.to_ascii_lowercase().as_str() {
            "time" => Ok(Mode::Time),
            "count" => Ok(Mode::Count),
            "area" => Ok(Mode::Area),
            _ => Err(InvalidAccumulation(format!(
                "accumulation '{s}': expected time, count or area"
            ))),
        }
    }
}

/// Wire tags of `evgest_wire::FrameHeader::accumulation`.
const TAG_TIME: u8 = 0;
const TAG_COUNT: u8 = 1;
const TAG_AREA: u8 = 2;

impl Accumulation {
    /// The variant with its parameters; `None` parameters take the defaults. A parameter
    /// that the variant does not use is an error, so a mistyped command line is not
    /// silently framed another way.
    pub fn from_parts(
        mode: Mode,
        events_per_frame: Option<u32>,
        area_px: Option<u16>,
        area_events: Option<u32>,
    ) -> Result<Accumulation, InvalidAccumulation> {
        let stray = |what: &str, used_by: &str| {
            Err(InvalidAccumulation(format!(
                "{what} applies to --accumulate {used_by} only, not --accumulate {}",
                mode.name()
            )))
        };
        if mode != Mode::Count && events_per_frame.is_some() {
            return stray("--events-per-frame", "count");
        }
        if mode != Mode::Area && area_px.is_some() {
            return stray("--area-px", "area");
        }
        if mode != Mode::Area && area_events.is_some() {
            return stray("--area-events", "area");
        }
        Ok(match mode {
            Mode::Time => Accumulation::Time,
            Mode::Count => Accumulation::Count {
                events_per_frame: events_per_frame.unwrap_or(DEFAULT_EVENTS_PER_FRAME),
            },
            Mode::Area => Accumulation::Area {
                area_px: area_px.unwrap_or(DEFAULT_AREA_PX),
                area_events: area_events.unwrap_or(DEFAULT_AREA_EVENTS),
            },
        })
    }

    /// The variant without its parameters.
    pub fn mode(&self) -> Mode {
        match self {
            Accumulation::Time => Mode::Time,
            Accumulation::Count { .. } => Mode::Count,
            Accumulation::Area { .. } => Mode::Area,
        }
    }

    /// Whether bins end by time (the default).
    pub fn is_time(&self) -> bool {
        *self == Accumulation::Time
    }

    /// Refuses impossible parameters for frames of `bins` bins, naming the wrong one.
    pub fn validate(&self, bins: u32) -> Result<(), InvalidAccumulation> {
        match *self {
            Accumulation::Time => Ok(()),
            Accumulation::Count { events_per_frame } => {
                if events_per_frame < bins.max(1) {
                    return Err(InvalidAccumulation(format!(
                        "events per frame = {events_per_frame}: must be at least the number of \
                         bins ({bins}), so that every bin holds an event"
                    )));
                }
                Ok(())
            }
            Accumulation::Area {
                area_px,
                area_events,
            } => {
                if !(1..=MAX_AREA_PX).contains(&area_px) {
                    return Err(InvalidAccumulation(format!(
                        "area block = {area_px} px: must be 1..={MAX_AREA_PX} (the side of a \
                         square block of pixels)"
                    )));
                }
                if area_events == 0 {
                    return Err(InvalidAccumulation(
                        "area events = 0: a bin ends when a block has received this many events, \
                         so it must be at least 1"
                            .into(),
                    ));
                }
                Ok(())
            }
        }
    }

    /// One line for logs: `time`, `count (5000 events/frame)`, `area (20 px blocks, 100 events)`.
    pub fn describe(&self) -> String {
        match *self {
            Accumulation::Time => "time".into(),
            Accumulation::Count { events_per_frame } => {
                format!("count ({events_per_frame} events/frame)")
            }
            Accumulation::Area {
                area_px,
                area_events,
            } => format!("area ({area_px} px blocks, {area_events} events/block ends a bin)"),
        }
    }

    /// The framer options that make these frames, e.g. `--accumulate count --events-per-frame 5000`.
    pub fn cli_args(&self) -> String {
        match *self {
            Accumulation::Time => "--accumulate time".into(),
            Accumulation::Count { events_per_frame } => {
                format!("--accumulate count --events-per-frame {events_per_frame}")
            }
            Accumulation::Area {
                area_px,
                area_events,
            } => format!("--accumulate area --area-px {area_px} --area-events {area_events}"),
        }
    }

    /// The three frame-header fields: (tag, area block side, events parameter).
    pub fn to_wire(&self) -> (u8, u16, u32) {
        match *self {
            Accumulation::Time => (TAG_TIME, 0, 0),
            Accumulation::Count { events_per_frame } => (TAG_COUNT, 0, events_per_frame),
            Accumulation::Area {
                area_px,
                area_events,
            } => (TAG_AREA, area_px, area_events),
        }
    }

    /// Back from the frame-header fields; `None` for a tag this build does not know.
    pub fn from_wire(tag: u8, area_px: u16, events: u32) -> Option<Accumulation> {
        match tag {
            TAG_TIME => Some(Accumulation::Time),
            TAG_COUNT => Some(Accumulation::Count {
                events_per_frame: events,
            }),
            TAG_AREA => Some(Accumulation::Area {
                area_px,
                area_events: events,
            }),
            _ => None,
        }
    }
}

/// Decides the bin of each event of a count or area frame, in arrival order.
#[derive(Clone, Debug)]
pub(crate) enum Slicer {
    Count {
        per_frame: u32,
        bins: u32,
        /// Events of the frame being built.
        seen: u32,
    },
    Area {
        side: u16,
        cols: usize,
        threshold: u32,
        bins: u32,
        /// The bin being filled.
        bin: u32,
        /// Events per block in the current bin.
        blocks: Vec<u32>,
    },
}

impl Slicer {
    /// `None` for time accumulation (the framer's own clock does it).
    pub(crate) fn new(acc: Accumulation, bins: u32, width: u16, height: u16) -> Option<Slicer> {
        match acc {
            Accumulation::Time => None,
            Accumulation::Count { events_per_frame } => Some(Slicer::Count {
                per_frame: events_per_frame,
                bins,
                seen: 0,
            }),
            Accumulation::Area {
                area_px,
                area_events,
            } => {
                let side = area_px.max(1);
                let cols = (width as usize).div_ceil(side as usize);
                let rows = (height as usize).div_ceil(side as usize);
                Some(Slicer::Area {
                    side,
                    cols,
                    threshold: area_events,
                    bins,
                    bin: 0,
                    blocks: vec![0; cols * rows],
                })
            }
        }
    }

    /// The bin of the next event (at pixel `x`, `y`) and whether it completes the frame.
    #[inline]
    pub(crate) fn next(&mut self, x: u16, y: u16) -> (u32, bool) {
        match self {
            Slicer::Count {
                per_frame,
                bins,
                seen,
            } => {
                let bin = (*seen as u64 * *bins as u64 / *per_frame as u64) as u32;
                *seen += 1;
                let done = *seen >= *per_frame;
                if done {
                    *seen = 0;
                }
                (bin, done)
            }
            Slicer::Area {
                side,
                cols,
                threshold,
                bins,
                bin,
                blocks,
            } => {
                let b = (y / *side) as usize * *cols + (x / *side) as usize;
                let this = *bin;
                blocks[b] += 1;
                let mut done = false;
                if blocks[b] >= *threshold {
                    blocks.fill(0);
                    *bin += 1;
                    if *bin >= *bins {
                        *bin = 0;
                        done = true;
                    }
                }
                (this, done)
            }
        }
    }

    /// Forgets an unfinished frame.
    pub(crate) fn reset(&mut self) {
        match self {
            Slicer::Count { seen, .. } => *seen = 0,
            Slicer::Area { bin, blocks, .. } => {
                *bin = 0;
                blocks.fill(0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bins_of(s: &mut Slicer, px: &[(u16, u16)]) -> Vec<(u32, bool)> {
        px.iter().map(|&(x, y)| s.next(x, y)).collect()
    }

    #[test]
    fn count_bins_by_hand() {
        // E = 10, N = 4: bins hold events [0,3) [3,5) [5,8) [8,10) (⌊j·4/10⌋).
        let acc = Accumulation::Count {
            events_per_frame: 10,
        };
        let mut s = Slicer::new(acc, 4, 8, 8).unwrap();
        let got = bins_of(&mut s, &[(0, 0); 12]);
        let bins: Vec<u32> = got.iter().map(|g| g.0).collect();
        assert_eq!(bins, vec![0, 0, 0, 1, 1, 2, 2, 2, 3, 3, 0, 0]);
        let done: Vec<usize> = (0..12).filter(|&i| got[i].1).collect();
        assert_eq!(done, vec![9], "the 10th event ends the frame");
    }

    #[test]
    fn area_bin_closes_on_the_first_block_to_reach_k() {
        // 8×4 sensor, 4 px blocks → two blocks (left x 0..4, right x 4..8); K = 3, N = 2.
        let acc = Accumulation::Area {
            area_px: 4,
            area_events: 3,
        };
        let mut s = Slicer::new(acc, 2, 8, 4).unwrap();
        let ev = [
            (0, 0), // left 1
            (5, 1), // right 1
            (1, 3), // left 2
            (7, 3), // right 2
            (6, 0), // right 3 → bin 0 ends here (the right block got there first)
            (0, 0), // bin 1: left 1 (the counts started over)
            (0, 1), // left 2
            (4, 0), // right 1
            (3, 2), // left 3 → bin 1 ends, and with it the frame
            (4, 0), // the next frame's bin 0
        ];
        let got = bins_of(&mut s, &ev);
        assert_eq!(
            got,
            vec![
                (0, false),
                (0, false),
                (0, false),
                (0, false),
                (0, false),
                (1, false),
                (1, false),
                (1, false),
                (1, true),
                (0, false),
            ]
        );
    }

    #[test]
    fn area_block_boundaries() {
        // 10×5 sensor with 4 px blocks: columns 0..4, 4..8, 8..10 (a narrow last column) and
        // rows 0..4, 4..5. Pixels on either side of a boundary count in different blocks.
        let acc = Accumulation::Area {
            area_px: 4,
            area_events: 2,
        };
        let mut s = Slicer::new(acc, 8, 10, 5).unwrap();
        let Slicer::Area { cols, blocks, .. } = &s else {
            unreachable!()
        };
        assert_eq!((*cols, blocks.len()), (3, 6));
        // x = 3 and x = 4 are different blocks, y = 3 and y = 4 too: no bin ends.
        let got = bins_of(&mut s, &[(3, 3), (4, 3), (3, 4), (9, 4), (7, 4)]);
        assert!(got.iter().all(|&(b, d)| b == 0 && !d), "{got:?}");
        // A second event in the narrow corner block (8..10, 4..5) ends bin 0.
        assert_eq!(s.next(8, 4), (0, false));
        assert_eq!(s.next(3, 3), (1, false), "bin 1 starts from zero counts");
    }

    #[test]
    fn validation_names_the_wrong_parameter() {
        let e = Accumulation::Count {
            events_per_frame: 7,
        }
        .validate(8)
        .unwrap_err()
        .to_string();
        assert!(e.contains("events per frame = 7") && e.contains("8"), "{e}");
        let e = Accumulation::Area {
            area_px: 0,
            area_events: 10,
        }
        .validate(8)
        .unwrap_err()
        .to_string();
        assert!(e.contains("area block = 0"), "{e}");
        let e = Accumulation::Area {
            area_px: 20,
            area_events: 0,
        }
        .validate(8)
        .unwrap_err()
        .to_string();
        assert!(e.contains("area events = 0"), "{e}");
        for ok in [
            Accumulation::Time,
            Accumulation::from_parts(Mode::Count, None, None, None).unwrap(),
            Accumulation::from_parts(Mode::Area, None, None, None).unwrap(),
        ] {
            ok.validate(8).unwrap();
        }
        let e = Accumulation::from_parts(Mode::Time, Some(100), None, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--events-per-frame") && e.contains("count"),
            "{e}"
        );
        let e = Accumulation::from_parts(Mode::Count, None, None, Some(5))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--area-events"), "{e}");
        assert!(
            "sometimes"
                .parse::<Mode>()
                .unwrap_err()
                .0
                .contains("time, count or area")
        );
    }

    #[test]
    fn serde_and_wire_round_trip() {
        let all = [
            Accumulation::Time,
            Accumulation::Count {
                events_per_frame: 5000,
            },
            Accumulation::Area {
                area_px: 16,
                area_events: 40,
            },
        ];
        for a in all {
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(serde_json::from_str::<Accumulation>(&json).unwrap(), a);
            let (t, px, n) = a.to_wire();
            assert_eq!(Accumulation::from_wire(t, px, n), Some(a));
        }
        assert_eq!(
            serde_json::to_string(&all[1]).unwrap(),
            r#"{"mode":"count","events_per_frame":5000}"#
        );
        assert!(Accumulation::from_wire(9, 0, 0).is_none());
        let e = serde_json::from_str::<Accumulation>(r#"{"mode":"count","events":5}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("events"), "{e}");
    }
}
