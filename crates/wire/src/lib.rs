//! The types that cross process boundaries, each defined once.
//!
//! All are `#[repr(C)]`, fixed-size and [`ZeroCopySend`], so iceoryx2 moves them through
//! shared memory without serialising: a receiver reads the sample where the sender wrote
//! it. (The stages still copy into and out of samples; docs/ARCHITECTURE.md lists where.) Times: `*_ns` are wall-clock UNIX-epoch
//! nanoseconds (comparable across processes); `t_*` are sensor µs.
//!
//! Beside the types, the names every process of a cell agrees on: its stages
//! ([`StageName`]) and the cell file's sections ([`cell_sections`]).

#![deny(missing_docs)]

#[cfg(feature = "zero-copy")]
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

mod stage_names;
pub use stage_names::{COMMON_SECTION, ROBOT_SECTIONS, StageName, cell_sections};

/// The model frame's geometry (64×64×3, HWC), defined where frames are made.
pub use evgest_frames::model_input::{FRAME_CHANNELS, FRAME_SIDE, FRAME_VALUES};
/// The largest TBR grid a frame carries the image of: a 1280×720 sensor (Sony IMX636)
/// unbinned. A camera is usually fitted to its model first (`--roi`, `--downscale`), so
/// most frames use a small part of it; see docs/ARCHITECTURE.md, "Any geometry".
pub const MAX_TBR_PIXELS: usize = 1280 * 720;
/// The most classes a classification carries.
pub const MAX_CLASSES: usize = 16;
/// Bytes of a short fixed-size name (class, model, counter).
pub const NAME_LEN: usize = 32;

/// A short UTF-8 name in a fixed buffer, zero-padded.
#[derive(Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct Name(pub [u8; NAME_LEN]);

impl Name {
    /// Truncates at a character boundary to fit.
    pub fn new(s: &str) -> Name {
        let mut buf = [0u8; NAME_LEN];
        let mut n = s.len().min(NAME_LEN);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        buf[..n].copy_from_slice(&s.as_bytes()[..n]);
        Name(buf)
    }

    /// The text up to the first zero byte; `"?"` if those bytes are not UTF-8.
    pub fn as_str(&self) -> &str {
        let n = self.0.iter().position(|&b| b == 0).unwrap_or(NAME_LEN);
        std::str::from_utf8(&self.0[..n]).unwrap_or("?")
    }
}

impl Default for Name {
    fn default() -> Self {
        Name([0; NAME_LEN])
    }
}

impl std::fmt::Debug for Name {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

/// One DVS event in image coordinates; defined with the decoders that make it
/// ([`evgest_formats::event`]) and carried as the payload of an event batch.
pub use evgest_formats::event::Event;

/// Header of an event batch (`evgest/events`); the payload is a slice of [`Event`].
#[derive(Clone, Copy, Debug, Default)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct BatchHeader {
    /// Batches published since acquire started.
    pub batch_seq: u64,
    /// jAER sequence number of the first datagram in the batch (0 when off).
    pub first_udp_seq: u32,
    /// jAER sequence number of the last datagram in the batch (0 when off).
    pub last_udp_seq: u32,
    /// Datagrams lost (sequence gaps) just before this batch.
    pub datagrams_lost_before: u64,
    /// When the datagram arrived (wall clock, ns).
    pub recv_ns: u64,
    /// Width of the sensor the events come from, pixels.
    pub sensor_width: u16,
    /// Height of the sensor the events come from, pixels.
    pub sensor_height: u16,
    /// Time epoch: grows by one when the camera is reset (time jumps back).
    pub epoch: u32,
    /// Names one acquire run: a new value means a new stream (a restarted acquire, whose
    /// time and epochs start anew), so the framer re-anchors.
    pub stream_id: u64,
}

/// A TBR frame as the model sees it, plus the grey TBR image it came from (`evgest/frames`).
#[derive(Clone, Copy, Debug)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct FrameHeader {
    /// The frame's number: 0 for the first, one more per frame (a skipped gap skips
    /// numbers); it goes on across epochs and streams, and starts again at 0 only when the
    /// sensor size changes (or the framer restarts).
    pub index: u64,
    /// Sensor time covered, `[t_start, t_end)` µs.
    pub t_start: i64,
    /// End of the sensor time covered (exclusive), µs.
    pub t_end: i64,
    /// Events that fell into the frame.
    pub event_count: u32,
    /// The epoch ([`BatchHeader::epoch`]) of the batches it was made from.
    pub epoch: u32,
    /// When the latest batch feeding this frame arrived at acquire (wall ns; 0 for none).
    pub input_recv_ns: u64,
    /// When the framer published it (wall ns).
    pub produced_ns: u64,
    /// When its end (`t_end`, sensor time) happened on the wall clock (ns), as the framer
    /// maps the stream's sensor time: the arrival of the newest batch, moved by the sensor
    /// time between that batch's last event and `t_end` at the stream's pace; 0 = unknown.
    /// A classification's latency counts from it, so an idle frame (no events near its end)
    /// is measured from its end, not from its last event.
    pub end_wall_ns: u64,
    /// TBR parameters it was made with, so a classifier can refuse a mismatch: the frame
    /// period T, µs (and `tbr_bins`).
    pub tbr_period_us: i64,
    /// Bins per frame (N, 1..=8).
    pub tbr_bins: u32,
    /// 0 = RGB, 1 = BGR.
    pub channel_order: u8,
    /// How the TBR bins were cut: 0 = time, 1 = count, 2 = area; with its parameters in
    /// `accumulation_area_px` (area) and `accumulation_events` (count: events per frame;
    /// area: events per block that end a bin). See [`FrameHeader::accumulation`].
    pub accumulation: u8,
    /// Area: the side of the square block whose events end a bin, pixels; 0 otherwise.
    pub accumulation_area_px: u16,
    /// Width of the TBR grid (and of the image in [`Frame::tbr`]), pixels.
    pub tbr_width: u16,
    /// Height of the TBR grid (and of the image in [`Frame::tbr`]), pixels.
    pub tbr_height: u16,
    /// Count: events per frame; area: events in one block that end a bin; 0 for time.
    pub accumulation_events: u32,
    /// The framer's segment: frames of one segment follow each other in one time base;
    /// a new stream, epoch or skipped gap starts the next ([`evgest_frames::tbr`]).
    pub segment: u32,
    /// Unused, always 0: keeps the header free of padding.
    pub _reserved: u32,
}

impl FrameHeader {
    /// The accumulation the frame was made with (`None`: a tag this build does not know).
    pub fn accumulation(&self) -> Option<evgest_frames::accumulate::Accumulation> {
        evgest_frames::accumulate::Accumulation::from_wire(
            self.accumulation,
            self.accumulation_area_px,
            self.accumulation_events,
        )
    }
}

/// One frame sample: header, 64×64×3 f32 HWC in [0, 1], and the grey TBR image.
#[derive(Clone, Copy, Debug)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct Frame {
    /// What the frame covers and how it was made.
    pub header: FrameHeader,
    /// The model's input: 64×64×3 f32, HWC, in [0, 1], channels in the order
    /// `header.channel_order` names.
    pub values: [f32; FRAME_VALUES],
    /// Row-major grey TBR image, `tbr_width × tbr_height` bytes used.
    pub tbr: [u8; MAX_TBR_PIXELS],
}

impl Frame {
    /// The used part of the TBR image.
    pub fn tbr_pixels(&self) -> &[u8] {
        let n = self.header.tbr_width as usize * self.header.tbr_height as usize;
        &self.tbr[..n.min(MAX_TBR_PIXELS)]
    }
}

/// A classification of one window (`evgest/classifications`).
#[derive(Clone, Copy, Debug)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct Classification {
    /// Index ([`FrameHeader::index`]) of the window's first frame.
    pub first_frame: u64,
    /// Index of the window's last (newest) frame, inclusive.
    pub last_frame: u64,
    /// Sensor time spanned by the window, µs: its first frame's `t_start`.
    pub t_start: i64,
    /// End of the window's sensor time, µs: its last frame's `t_end` (exclusive).
    pub t_end: i64,
    /// The model's classes: how many entries of `probabilities` and `class_names` are used.
    pub n_classes: u32,
    /// Index of the most probable class.
    pub label: u32,
    /// Each class's probability, in the model's class order (a model's logits are put
    /// through softmax first); entries past `n_classes` are 0.
    pub probabilities: [f32; MAX_CLASSES],
    /// The model's class names, in its class order; entries past `n_classes` are empty.
    pub class_names: [Name; MAX_CLASSES],
    /// The name of the model that classified the window (its sidecar's `name`).
    pub model: Name,
    /// Time spent in the network, µs.
    pub inference_us: u32,
    /// New frames per classification at the classifier (its window stride); 0 = not said.
    pub stride: u32,
    /// The framer's segment of the window's frames (a window never spans two).
    pub segment: u32,
    /// Unused, always 0: keeps the type free of padding.
    pub _reserved: u32,
    /// From the window's end (its newest frame's `end_wall_ns`: sensor time mapped to the
    /// wall clock; else the arrival of its newest data at acquire) to publication, µs.
    pub latency_us: u64,
    /// When the classifier published it (wall ns).
    pub produced_ns: u64,
    /// Classifications this classifier published before this one.
    pub seq: u64,
}

impl Classification {
    /// The name of the most probable class (`label`).
    pub fn label_name(&self) -> &str {
        self.class_names[self.label as usize % MAX_CLASSES].as_str()
    }
    /// The probabilities of the model's classes: the first `n_classes` entries.
    pub fn probabilities(&self) -> &[f32] {
        &self.probabilities[..(self.n_classes as usize).min(MAX_CLASSES)]
    }
}

/// What a robot message is (`RobotHeader::kind`): the bridge's Zenoh key it went out on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct RobotKind(pub u32);

impl RobotKind {
    /// The validated action (`evgest/<cell>/action`).
    pub const ACTION: RobotKind = RobotKind(1);
    /// Where the assembly plan is and the action expected next (`evgest/<cell>/next`).
    pub const NEXT: RobotKind = RobotKind(2);
    /// The bridge's own state: alive, counters, drops (`evgest/<cell>/status`).
    pub const STATUS: RobotKind = RobotKind(3);

    /// The key's last chunk and the payload's schema file (`action`, `next`, `status`).
    pub fn name(self) -> &'static str {
        match self {
            RobotKind::ACTION => "action",
            RobotKind::NEXT => "next",
            RobotKind::STATUS => "status",
            _ => "unknown",
        }
    }
}

/// Header of a robot message (`evgest/robot`): a bridge's derived JSON sample exactly as it
/// went out on Zenoh, so a recorder keeps what robots were told. The payload is the JSON.
#[derive(Clone, Copy, Debug, Default)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct RobotHeader {
    /// Which of the bridge's outputs the payload went out on.
    pub kind: RobotKind,
    /// Unused, always 0: keeps the header free of padding.
    pub _reserved: u32,
    /// The bridge's cell.
    pub cell: Name,
    /// Sensor time (µs) of the classification it was derived from; 0 for status.
    pub t_us: i64,
    /// When the bridge published it (wall ns).
    pub published_ns: u64,
}

/// Which stage a stats sample comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct StageId(pub u32);

impl StageId {
    /// `evgest-acquire`: the camera's events in, event batches out.
    pub const ACQUIRE: StageId = StageId(1);
    /// `evgest-framer`: event batches to frames.
    pub const FRAMER: StageId = StageId(2);
    /// `evgest-classifier`: windows of frames to classifications.
    pub const CLASSIFIER: StageId = StageId(3);
    /// `evgest-acquire replay`, which plays a recording over UDP (no stage sends stats
    /// under this id at present).
    pub const REPLAY: StageId = StageId(4);
    /// `evgest-monitor`: watches the other stages.
    pub const MONITOR: StageId = StageId(5);
    /// `evgest-bridge`: classifications out to robots (Zenoh, ROS 2).
    pub const BRIDGE: StageId = StageId(6);
    /// The recorders: `evgest-acquire record` and the labelled recording at the bench.
    pub const RECORD: StageId = StageId(7);

    /// The stage's lower-case name (`acquire`, `framer`, ...); `unknown` for an id this
    /// build does not know.
    pub fn name(self) -> &'static str {
        match self {
            StageId::ACQUIRE => "acquire",
            StageId::FRAMER => "framer",
            StageId::CLASSIFIER => "classifier",
            StageId::REPLAY => "replay",
            StageId::MONITOR => "monitor",
            StageId::BRIDGE => "bridge",
            StageId::RECORD => "record",
            _ => "unknown",
        }
    }
}

/// Most named counters one stats sample carries.
pub const MAX_COUNTERS: usize = 32;
/// Most named timings one stats sample carries.
pub const MAX_TIMINGS: usize = 8;

/// A named, monotonically growing count (events in, drops of one kind, ...).
#[derive(Clone, Copy, Debug, Default)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct Counter {
    /// What it counts; a `drop_` prefix marks data lost (`evgest_pipeline::stats::is_drop`).
    pub name: Name,
    /// The total so far.
    pub value: u64,
}

/// The distribution of one step's duration over the last interval, µs.
#[derive(Clone, Copy, Debug, Default)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct Timing {
    /// The step timed (`cycle`: a whole processing cycle).
    pub name: Name,
    /// Durations recorded over the interval; the durations below are 0 when none was.
    pub count: u64,
    /// Median duration, µs (of at most the interval's first 65 536 durations).
    pub p50_us: f32,
    /// 99th-percentile duration, µs (of the same durations as `p50_us`).
    pub p99_us: f32,
    /// Longest duration, µs (of every duration of the interval).
    pub max_us: f32,
    /// Mean duration, µs (of the same durations as `p50_us`).
    pub mean_us: f32,
}

/// What a stage reports about itself about once a second (`evgest/stats`).
#[derive(Clone, Copy, Debug)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct StageStats {
    /// The stage that reports.
    pub stage: StageId,
    /// Its process id.
    pub pid: u32,
    /// A name that tells instances apart (the model for a classifier).
    pub instance: Name,
    /// Stats samples the stage has taken, this one included (1 for the first).
    pub seq: u64,
    /// When the sample was taken (wall ns).
    pub produced_ns: u64,
    /// Length of the interval the rates and timings cover, ms.
    pub interval_ms: u32,
    /// Samples waiting at the stage's input when the stats were taken.
    pub backlog: u32,
    /// Wall clock now minus the wall-clock arrival of the newest data processed, µs.
    pub lag_us: i64,
    /// Items in per second over the interval.
    pub rate_in: f32,
    /// Items out per second over the interval.
    pub rate_out: f32,
    /// How many entries of `counters` are used.
    pub n_counters: u32,
    /// How many entries of `timings` are used.
    pub n_timings: u32,
    /// The stage's counters; the first `n_counters` are used.
    pub counters: [Counter; MAX_COUNTERS],
    /// The stage's step timings over the interval; the first `n_timings` are used.
    pub timings: [Timing; MAX_TIMINGS],
}

impl StageStats {
    /// The counters in use.
    pub fn counters(&self) -> &[Counter] {
        &self.counters[..(self.n_counters as usize).min(MAX_COUNTERS)]
    }
    /// The timings in use.
    pub fn timings(&self) -> &[Timing] {
        &self.timings[..(self.n_timings as usize).min(MAX_TIMINGS)]
    }
    /// The value of the counter called `name`; `None` if the stage has none of that name.
    pub fn counter(&self, name: &str) -> Option<u64> {
        self.counters()
            .iter()
            .find(|c| c.name.as_str() == name)
            .map(|c| c.value)
    }
}

/// One processing cycle of one stage (`evgest/trace`): what the paper's per-step timing
/// plots are made of. Step `k` has the name of the stage's timing `k`.
#[derive(Clone, Copy, Debug)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[repr(C)]
pub struct TraceRecord {
    /// The stage that ran the cycle.
    pub stage: StageId,
    /// Its process id.
    pub pid: u32,
    /// A name that tells instances apart, as in [`StageStats::instance`].
    pub instance: Name,
    /// The cycle's number since the stage started (1 for the first), untraced cycles
    /// counted too.
    pub cycle: u64,
    /// When the cycle ended (wall ns).
    pub wall_ns: u64,
    /// Samples waiting at the input when the cycle began.
    pub backlog: u32,
    /// How many entries of `steps_us` and `step_names` are used.
    pub n_steps: u32,
    /// Wall clock now minus the wall-clock arrival of the newest data processed, µs.
    pub lag_us: i64,
    /// Time spent in each step during the cycle, µs.
    pub steps_us: [f32; MAX_TIMINGS],
    /// The steps' names: the stage's timing names, in the same order.
    pub step_names: [Name; MAX_TIMINGS],
}

impl TraceRecord {
    /// Each step in use with its time in the cycle, µs.
    pub fn steps(&self) -> impl Iterator<Item = (&str, f32)> {
        let n = (self.n_steps as usize).min(MAX_TIMINGS);
        self.step_names[..n]
            .iter()
            .map(Name::as_str)
            .zip(self.steps_us[..n].iter().copied())
    }
}

/// A stream identity for one acquire run: the start time and the process id, never 0.
pub fn new_stream_id() -> u64 {
    (now_ns() ^ ((std::process::id() as u64) << 44)) | 1
}

/// Wall clock now, UNIX-epoch ns.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_truncate_on_char_boundaries() {
        assert_eq!(Name::new("screw").as_str(), "screw");
        let long = "é".repeat(40);
        let n = Name::new(&long);
        assert_eq!(n.as_str().len(), 32);
        assert!(n.as_str().chars().all(|c| c == 'é'));
    }

    /// The sum of the fields' sizes equals the type's size: no hidden padding, so every
    /// byte that crosses shared memory is a named field (and initialised).
    macro_rules! no_padding {
        ($t:ty, $size:expr, [$($field:tt : $ft:ty),* $(,)?]) => {{
            let fields = 0 $(+ std::mem::size_of::<$ft>())*;
            assert_eq!(std::mem::size_of::<$t>(), $size, stringify!($t));
            assert_eq!(fields, $size, concat!(stringify!($t), ": padding or a field left out"));
            $(let _ = std::mem::offset_of!($t, $field);)*
        }};
    }

    #[test]
    fn every_shared_memory_type_has_its_size_and_no_hidden_padding() {
        no_padding!(Name, 32, [0: [u8; NAME_LEN]]);
        no_padding!(Event, 16, [t: i64, x: u16, y: u16, on: u8, _pad: [u8; 3]]);
        no_padding!(BatchHeader, 48, [
            batch_seq: u64, first_udp_seq: u32, last_udp_seq: u32, datagrams_lost_before: u64,
            recv_ns: u64, sensor_width: u16, sensor_height: u16, epoch: u32, stream_id: u64,
        ]);
        no_padding!(FrameHeader, 88, [
            index: u64, t_start: i64, t_end: i64, event_count: u32, epoch: u32,
            input_recv_ns: u64, produced_ns: u64, end_wall_ns: u64, tbr_period_us: i64, tbr_bins: u32,
            channel_order: u8, accumulation: u8, accumulation_area_px: u16, tbr_width: u16,
            tbr_height: u16, accumulation_events: u32, segment: u32, _reserved: u32,
        ]);
        no_padding!(Frame, 88 + FRAME_VALUES * 4 + MAX_TBR_PIXELS, [
            header: FrameHeader, values: [f32; FRAME_VALUES], tbr: [u8; MAX_TBR_PIXELS],
        ]);
        no_padding!(Classification, 4 * 8 + 2 * 4 + MAX_CLASSES * 36 + 32 + 4 * 4 + 3 * 8, [
            first_frame: u64, last_frame: u64, t_start: i64, t_end: i64, n_classes: u32,
            label: u32, probabilities: [f32; MAX_CLASSES], class_names: [Name; MAX_CLASSES],
            model: Name, inference_us: u32, stride: u32, segment: u32, _reserved: u32,
            latency_us: u64, produced_ns: u64, seq: u64,
        ]);
        no_padding!(StageId, 4, [0: u32]);
        no_padding!(Counter, 40, [name: Name, value: u64]);
        no_padding!(Timing, 56, [
            name: Name, count: u64, p50_us: f32, p99_us: f32, max_us: f32, mean_us: f32,
        ]);
        no_padding!(StageStats, 4 + 4 + 32 + 8 + 8 + 4 + 4 + 8 + 4 + 4 + 4 + 4
            + MAX_COUNTERS * 40 + MAX_TIMINGS * 56, [
            stage: StageId, pid: u32, instance: Name, seq: u64, produced_ns: u64,
            interval_ms: u32, backlog: u32, lag_us: i64, rate_in: f32, rate_out: f32,
            n_counters: u32, n_timings: u32, counters: [Counter; MAX_COUNTERS],
            timings: [Timing; MAX_TIMINGS],
        ]);
        no_padding!(TraceRecord, 4 + 4 + 32 + 8 + 8 + 4 + 4 + 8 + MAX_TIMINGS * 4
            + MAX_TIMINGS * 32, [
            stage: StageId, pid: u32, instance: Name, cycle: u64, wall_ns: u64, backlog: u32,
            n_steps: u32, lag_us: i64, steps_us: [f32; MAX_TIMINGS],
            step_names: [Name; MAX_TIMINGS],
        ]);
    }
}
