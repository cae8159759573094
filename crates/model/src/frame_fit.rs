//! Whether a frame suits a model: [`Sidecar::misfit`] says whether it was made as the
//! model's training frames were (the accumulation, the TBR bins and, for time frames, the
//! period), and [`Sidecar::geometry_note`] whether its TBR grid is far from the one the model
//! was trained on. A misfit cannot be classified; a frame of another geometry can, less well.
//! Each answer says what to set on the framer.

use crate::sidecar::Sidecar;
use evgest_wire::FrameHeader;

/// What about a frame differs from the model's training frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MisfitKind {
    /// Its bins end by another rule (time, count, area) or with other parameters.
    Accumulation,
    /// Its TBR bins, or (time frames) its period, differ.
    Tbr,
}

/// Why a frame does not fit a model, with what to do about it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Misfit {
    /// Which property differs.
    pub kind: MisfitKind,
    /// The frame's value, the model's, and the framer options that make them agree.
    pub why: String,
}

impl Sidecar {
    /// `None` when the frame was made as the model's training frames were.
    pub fn misfit(&self, h: &FrameHeader) -> Option<Misfit> {
        let want = self.accumulation;
        let got = h.accumulation();
        if got != Some(want) {
            let got = got.map_or_else(
                || format!("an unknown accumulation (tag {})", h.accumulation),
                |a| a.describe(),
            );
            return Some(Misfit {
                kind: MisfitKind::Accumulation,
                why: format!(
                    "the frames are accumulated by {got}, but model '{}' was trained on frames \
                     accumulated by {}; start the framer with {} (or load a model trained on \
                     these frames)",
                    self.name,
                    want.describe(),
                    want.cli_args()
                ),
            });
        }
        let tbr = self.tbr;
        let period_differs = want.is_time() && h.tbr_period_us != tbr.period_us;
        if period_differs || h.tbr_bins != tbr.bins {
            return Some(Misfit {
                kind: MisfitKind::Tbr,
                why: format!(
                    "the frames are TBR T = {} µs, N = {}, but model '{}' was trained on T = {} \
                     µs, N = {}; start the framer with --period-us {} --bins {} (or load a model \
                     trained on these frames)",
                    h.tbr_period_us,
                    h.tbr_bins,
                    self.name,
                    tbr.period_us,
                    tbr.bins,
                    tbr.period_us,
                    tbr.bins
                ),
            });
        }
        None
    }

    /// `None` when the frame's TBR grid suits the one the model was trained on; otherwise
    /// what to set on the framer so they fit.
    pub fn geometry_note(&self, h: &FrameHeader) -> Option<String> {
        let want = self.geometry();
        if want.suits(h.tbr_width, h.tbr_height) {
            return None;
        }
        let fewer = (h.tbr_width as u32) * (h.tbr_height as u32)
            < (want.width as u32) * (want.height as u32);
        Some(format!(
            "the frames are made on a {}×{} TBR grid, but model '{}' was trained on {want}; \
             start the framer with --model-geometry {}x{} (and --roi auto --downscale auto, the \
             defaults, to fit the camera to it){}",
            h.tbr_width,
            h.tbr_height,
            self.name,
            want.width,
            want.height,
            if fewer {
                "; a camera with fewer pixels than that cannot be fitted up: expect lower accuracy"
            } else {
                ""
            }
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use evgest_frames::accumulate::Accumulation;

    fn card() -> Sidecar {
        serde_json::from_str(
            r#"{"schema":"evgest-model/1","name":"m","trained":true,
            "classes":["idle","pick"],"channel_order":"BGR","output":"probabilities",
            "window":15,"stride":2,"tbr":{"period_us":100000,"bins":8}}"#,
        )
        .unwrap()
    }

    /// A frame as the framer makes it with these settings, on a 240×180 grid.
    fn frame(a: Accumulation, period_us: i64, bins: u32) -> FrameHeader {
        let (tag, area_px, events) = a.to_wire();
        FrameHeader {
            index: 0,
            t_start: 0,
            t_end: period_us,
            event_count: 0,
            epoch: 0,
            input_recv_ns: 0,
            produced_ns: 0,
            end_wall_ns: 0,
            tbr_period_us: period_us,
            tbr_bins: bins,
            channel_order: 1,
            accumulation: tag,
            accumulation_area_px: area_px,
            tbr_width: 240,
            tbr_height: 180,
            accumulation_events: events,
            segment: 0,
            _reserved: 0,
        }
    }

    #[test]
    fn the_training_frames_fit() {
        let f = frame(Accumulation::Time, 100_000, 8);
        assert_eq!(card().misfit(&f), None);
        assert_eq!(card().geometry_note(&f), None);
    }

    #[test]
    fn other_bins_or_period_are_a_tbr_misfit_that_names_the_options() {
        for f in [
            frame(Accumulation::Time, 100_000, 4),
            frame(Accumulation::Time, 50_000, 8),
        ] {
            let m = card().misfit(&f).expect("a misfit");
            assert_eq!(m.kind, MisfitKind::Tbr);
            assert!(m.why.contains("--period-us 100000 --bins 8"), "{}", m.why);
        }
    }

    #[test]
    fn the_period_of_frames_cut_by_count_is_not_compared() {
        let mut c = card();
        c.accumulation = Accumulation::Count {
            events_per_frame: 5000,
        };
        assert_eq!(c.misfit(&frame(c.accumulation, 1, 8)), None);
        let m = c.misfit(&frame(Accumulation::Time, 100_000, 8)).unwrap();
        assert_eq!(m.kind, MisfitKind::Accumulation);
        assert!(m.why.contains(&c.accumulation.cli_args()), "{}", m.why);
    }

    #[test]
    fn an_unknown_accumulation_tag_is_a_misfit() {
        let mut f = frame(Accumulation::Time, 100_000, 8);
        f.accumulation = 200;
        let m = card().misfit(&f).unwrap();
        assert_eq!(m.kind, MisfitKind::Accumulation);
        assert!(m.why.contains("tag 200"), "{}", m.why);
    }

    #[test]
    fn a_far_geometry_is_noted_with_the_model_geometry_option() {
        let mut f = frame(Accumulation::Time, 100_000, 8);
        (f.tbr_width, f.tbr_height) = (1280, 720);
        let note = card().geometry_note(&f).unwrap();
        assert!(note.contains("--model-geometry 240x180"), "{note}");
        assert!(!note.contains("fewer pixels"), "{note}");
        (f.tbr_width, f.tbr_height) = (64, 48);
        assert!(card().geometry_note(&f).unwrap().contains("fewer pixels"));
    }
}
