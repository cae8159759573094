//! Events → TBR frames → model frames: the one path the live framer, `evgest-framer offline`
//! and the dataset builder share, so a training frame equals a live frame bit for bit.

use crate::accumulate::Accumulation;
use crate::colormap::ChannelOrder;
use crate::fit::{Fit, FitMap};
use crate::model_input::FRAME_VALUES;
use crate::model_input::FrameProcessor;
use crate::tbr::{GreyFrame, TbrFramer, TbrParams};
use evgest_formats::event::Event;
use evgest_formats::recording::RawEvent;
use evgest_formats::sensor::Sensor;
use std::time::{Duration, Instant};

/// A DVS event from raw fields to image coordinates (`None` outside the sensor).
pub fn image_event(sensor: Sensor, e: &RawEvent) -> Option<Event> {
    sensor
        .to_image(e.raw_x, e.raw_y)
        .map(|(x, y)| Event::new(e.t, x, y, e.on))
}

/// The camera fit, TBR framing and frame processing.
#[derive(Debug)]
pub struct FramePipeline {
    fit: Fit,
    map: FitMap,
    fitted: Vec<Event>,
    cropped: u64,
    tbr: TbrFramer,
    processor: FrameProcessor,
    values: Vec<f32>,
}

impl FramePipeline {
    /// Time accumulation (the default).
    pub fn new(params: TbrParams, width: u16, height: u16, order: ChannelOrder) -> Self {
        Self::with_accumulation(params, Accumulation::Time, width, height, order)
    }

    /// TBR bins cut as `accumulation` says; the processing after TBR is the same.
    pub fn with_accumulation(
        params: TbrParams,
        accumulation: Accumulation,
        width: u16,
        height: u16,
        order: ChannelOrder,
    ) -> Self {
        Self::fitted(params, accumulation, Fit::identity(width, height), order)
    }

    /// Events fitted to a model first ([`crate::fit`]); TBR runs on the fit's grid.
    pub fn fitted(
        params: TbrParams,
        accumulation: Accumulation,
        fit: Fit,
        order: ChannelOrder,
    ) -> Self {
        let (width, height) = fit.output_size();
        FramePipeline {
            fit,
            map: FitMap::new(&fit),
            fitted: Vec::new(),
            cropped: 0,
            tbr: TbrFramer::with_accumulation(params, accumulation, width, height),
            processor: FrameProcessor::new(width, height, order),
            values: vec![0.0; FRAME_VALUES],
        }
    }

    /// The fit events go through before TBR; the identity unless made by
    /// [`FramePipeline::fitted`].
    pub fn fit(&self) -> &Fit {
        &self.fit
    }

    /// Events outside the fit's region of interest so far (cropped on purpose, not lost).
    pub fn cropped_events(&self) -> u64 {
        self.cropped
    }

    /// The TBR framer the fitted events go to.
    pub fn tbr(&self) -> &TbrFramer {
        &self.tbr
    }

    /// The channel order of the model frames.
    pub fn channel_order(&self) -> ChannelOrder {
        self.processor.channel_order()
    }

    /// Adds events; each completed frame goes to `emit` as (TBR image, model values, time
    /// spent on Jet + resize + normalise).
    pub fn push(&mut self, events: &[Event], emit: &mut dyn FnMut(&GreyFrame, &[f32], Duration)) {
        let mut fitted = std::mem::take(&mut self.fitted);
        let (events, cropped) = self.map.apply(events, &mut fitted);
        self.cropped += cropped;
        self.run(|tbr, e| tbr.push(events, e), emit);
        self.fitted = fitted;
    }

    /// Closes the frames that sensor time `t` has passed (see [`TbrFramer::close_until`]).
    pub fn close_until(&mut self, t: i64, emit: &mut dyn FnMut(&GreyFrame, &[f32], Duration)) {
        self.run(|tbr, e| tbr.close_until(t, e), emit)
    }

    /// Emits the last partial frame and forgets the anchor (see [`TbrFramer::finish`]).
    pub fn finish(&mut self, emit: &mut dyn FnMut(&GreyFrame, &[f32], Duration)) {
        self.run(|tbr, e| tbr.finish(e), emit)
    }

    fn run(
        &mut self,
        step: impl FnOnce(&mut TbrFramer, &mut dyn FnMut(&GreyFrame)),
        emit: &mut dyn FnMut(&GreyFrame, &[f32], Duration),
    ) {
        let (tbr, processor, values) = (&mut self.tbr, &mut self.processor, &mut self.values);
        step(tbr, &mut |g: &GreyFrame| {
            let t0 = Instant::now();
            processor.process(g.pixels, values);
            emit(g, values, t0.elapsed());
        });
    }
}

/// Frames of a whole recording (or concatenation), as the live pipeline would make them.
pub struct OfflineFrames {
    /// Grey TBR images, `n × height × width`.
    pub tbr: Vec<u8>,
    /// Model frames, `n × 64 × 64 × 3`.
    pub values: Vec<f32>,
    /// `(t_start, t_end, event_count)` per frame.
    pub spans: Vec<(i64, i64, u32)>,
    /// `(segment, index)` per frame, as a live framer numbers them: a skipped gap
    /// ([`crate::tbr::MAX_GAP_FRAMES`]) starts a new segment and passes over indices.
    pub positions: Vec<(u32, u64)>,
    /// Columns of each TBR image (the fit's grid), pixels.
    pub width: u16,
    /// Rows of each TBR image (the fit's grid), pixels.
    pub height: u16,
}

impl OfflineFrames {
    /// The number of frames.
    pub fn len(&self) -> usize {
        self.spans.len()
    }
    /// Whether there is no frame.
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }
    /// Model values of frame `i`.
    pub fn frame(&self, i: usize) -> &[f32] {
        &self.values[i * FRAME_VALUES..(i + 1) * FRAME_VALUES]
    }
}

/// Frames a stream of raw events exactly as acquire → framer would (time accumulation).
pub fn frame_events(
    events: &[RawEvent],
    sensor: Sensor,
    params: TbrParams,
    order: ChannelOrder,
) -> OfflineFrames {
    frame_events_with(events, sensor, params, Accumulation::Time, order)
}

/// Frames a stream of raw events exactly as acquire → a framer started with `accumulation`
/// would. Count and area drop the unfinished last frame, as a live framer never emits it.
pub fn frame_events_with(
    events: &[RawEvent],
    sensor: Sensor,
    params: TbrParams,
    accumulation: Accumulation,
    order: ChannelOrder,
) -> OfflineFrames {
    let fit = Fit::identity(sensor.width(), sensor.height());
    frame_events_fitted(events, sensor, fit, params, accumulation, order)
}

/// Frames a stream of raw events exactly as acquire → a framer with this fit would.
pub fn frame_events_fitted(
    events: &[RawEvent],
    sensor: Sensor,
    fit: Fit,
    params: TbrParams,
    accumulation: Accumulation,
    order: ChannelOrder,
) -> OfflineFrames {
    let mut pipe = FramePipeline::fitted(params, accumulation, fit, order);
    let (w, h) = fit.output_size();
    let mut out = OfflineFrames {
        tbr: vec![],
        values: vec![],
        spans: vec![],
        positions: vec![],
        width: w,
        height: h,
    };
    let mut emit = |g: &GreyFrame, v: &[f32], _: Duration| {
        out.tbr.extend_from_slice(g.pixels);
        out.values.extend_from_slice(v);
        out.spans.push((g.t_start, g.t_end, g.event_count));
        out.positions.push((g.segment, g.index));
    };
    let mut batch = Vec::with_capacity(4096);
    for chunk in events.chunks(4096) {
        batch.clear();
        batch.extend(chunk.iter().filter_map(|e| image_event(sensor, e)));
        pipe.push(&batch, &mut emit);
    }
    pipe.finish(&mut emit);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offline_frames_flip_coordinates_once() {
        // One event at raw (0, 0) is the bottom-right pixel of the image after the flips.
        let ev = [RawEvent {
            t: 0,
            raw_x: 0,
            raw_y: 0,
            on: true,
        }];
        let f = frame_events(
            &ev,
            Sensor::DAVIS240C,
            TbrParams::default(),
            ChannelOrder::Bgr,
        );
        assert_eq!(f.len(), 1);
        let last = 179 * 240 + 239;
        assert_eq!(f.tbr[last], 1);
        assert_eq!(f.tbr.iter().filter(|&&v| v != 0).count(), 1);
    }
}
