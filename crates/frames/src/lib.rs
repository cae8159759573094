//! Events to model frames, the paper's way: Temporal Binary Representation (TBR) bins,
//! OpenCV's Jet colour map, `INTER_LINEAR` resize to 64×64×3, divided by the image maximum.
//! No processes and no shared memory: the live framer, `evgest-framer offline` and the
//! dataset builder all call [`FramePipeline`], so a training frame equals a live frame bit
//! for bit.
//!
//! How the parts connect: [`fit`] first crops and bins a camera's events to the model's
//! geometry (the identity for a camera of the model's own size); [`tbr`] packs N binary bins per pixel into a grey byte image,
//! with bins ending by time, event count or area ([`accumulate`]); [`model_input`] turns
//! that image into the model's frame with [`colormap`] and [`resize`] (checked against
//! OpenCV's own output in `tests/opencv_parity.rs`); [`FramePipeline`] chains the two, and
//! [`OfflineFrames`] frames a whole recording.
//!
//! ```
//! use evgest_formats::event::Event;
//! use evgest_frames::FramePipeline;
//! use evgest_frames::accumulate::Accumulation;
//! use evgest_frames::colormap::ChannelOrder;
//! use evgest_frames::model_input::FRAME_VALUES;
//! use evgest_frames::tbr::TbrParams;
//!
//! // T = 100 ms, N = 8 bins, on a DAVIS240C.
//! let mut frames = FramePipeline::with_accumulation(
//!     TbrParams::default(), Accumulation::Time, 240, 180, ChannelOrder::Bgr,
//! );
//! let events = [Event::new(1_000, 5, 5, true), Event::new(150_000, 6, 5, false)];
//! let mut made = Vec::new();
//! frames.push(&events, &mut |grey, values, _took| {
//!     assert_eq!(values.len(), FRAME_VALUES);
//!     made.push(grey.index);
//! });
//! // The first frame closed when an event of the second arrived; finish closes the last.
//! frames.finish(&mut |grey, _, _| made.push(grey.index));
//! assert_eq!(made, [0, 1]);
//! ```

#![deny(missing_docs)]

pub mod accumulate;
pub mod colormap;
pub mod fit;
pub mod model_input;
mod pipeline;
pub mod resize;
pub mod tbr;

pub use pipeline::*;
