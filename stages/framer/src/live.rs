//! The live framer: wakes on event batches, frames them in sensor time, and keeps the
//! 100 ms beat on the wall clock when no events come (time accumulation; count and area
//! frames follow the events only, so a still scene gets no new frames).

use crate::FrameArgs;
use anyhow::Result;
use evgest_frames::FramePipeline;
use evgest_frames::accumulate::Accumulation;
use evgest_frames::colormap::ChannelOrder;
use evgest_frames::tbr::{GreyFrame, TbrParams};
use evgest_pipeline::gaps::SequenceGaps;
use evgest_pipeline::ipc;
use evgest_pipeline::late_grace::{GraceMode, LateGrace};
use evgest_pipeline::runtime::{Cycle, IpcArgs, Stage, StageRuntime, lag_us};
use evgest_pipeline::stats::StatsRecorder;
use evgest_wire::{BatchHeader, Event, Frame, FrameHeader, MAX_TBR_PIXELS, StageId, now_ns};
use std::time::{Duration, Instant};

#[derive(clap::Args, Clone, Debug)]
pub struct LiveArgs {
    #[command(flatten)]
    pub frame: FrameArgs,
    /// The longest the framer waits past a frame's end (sensor time estimated at the
    /// stream's own pace after the last event) for late events before it closes the frame
    /// anyway, ms: `--late-grace fixed` always waits this long, `auto` at most this long.
    #[arg(long, default_value_t = 50, value_name = "MS")]
    pub late_grace_ms: u64,
    /// `auto`: wait the largest lateness of the stream's batches in the last 10–20 s, times
    /// 1.25, plus 1 ms (at least 2 ms, at most `--late-grace-ms`, which it also waits for a
    /// stream's first 10 s); `fixed`: `--late-grace-ms`.
    #[arg(long, value_enum, default_value_t = GraceMode::Auto)]
    pub late_grace: GraceMode,
    #[command(flatten)]
    pub ipc: IpcArgs,
}

evgest_pipeline::declare_stats! {
    /// The framer's counters, in wire order.
    enum Count {
        Batches = "batches",
        Events = "events",
        Frames = "frames",
        Empty = "empty_frames",
        Late = "drop_late_events",
        Outside = "drop_outside_sensor",
        BatchGaps = "drop_ipc_batches_lost",
        Undelivered = "drop_ipc_undelivered",
        NoSubscriber = "drop_no_subscriber",
        LoanFailed = "drop_loan_failed",
        Epochs = "epochs",
        Resizes = "sensor_changes",
        Unfinished = "unfinished_frames",
        Streams = "stream_changes",
        SkippedGap = "skipped_gap_frames",
        Cropped = "cropped_outside_roi",
        Unfittable = "drop_unfittable_sensor",
    }
}

evgest_pipeline::declare_stats! {
    /// The framer's timed steps (and `cycle`).
    enum Step {
        Read = "read_queue",
        Create = "create_frame",
        Process = "frame_processing",
        Publish = "publish",
        Lateness = "batch_lateness",
        Grace = "late_grace",
    }
}

/// How every frame of the current stream is made and labelled: what a frame's header
/// says besides the frame's own times and counts.
#[derive(Clone, Copy, Debug)]
struct FrameMaking {
    epoch: u32,
    /// When the newest batch's data arrived at acquire (wall clock, ns).
    input_recv_ns: u64,
    /// The newest event's sensor time (that batch's last), `i64::MIN` before the stream's
    /// first: where the idle clock starts and how a frame's end maps to the wall clock.
    last_event_t: i64,
    /// Sensor time per wall-clock time (1 at real time, 0.1 for a replay at `--speed 0.1`),
    /// measured over about a second; `None` until measured.
    sensor_rate: Option<f64>,
    tbr: TbrParams,
    accumulation: Accumulation,
    channel_order: ChannelOrder,
}

impl FrameMaking {
    /// When sensor time `t` happened on the wall clock (ns): the newest batch's arrival,
    /// moved by the sensor time between its last event and `t` at the stream's pace.
    fn end_wall_ns(&self, t: i64) -> u64 {
        if self.input_recv_ns == 0 || self.last_event_t == i64::MIN {
            return 0;
        }
        let rate = self.sensor_rate.unwrap_or(1.0).max(MIN_SENSOR_RATE);
        let wall_us = (t - self.last_event_t) as f64 / rate;
        (self.input_recv_ns as i64 + (wall_us * 1e3) as i64).max(0) as u64
    }
}

/// The frame path of one sensor size: `frames` is `None` when the size cannot be fitted
/// to the model with the options given (its events are dropped and counted).
struct SensorPipeline {
    width: u16,
    height: u16,
    frames: Option<FramePipeline>,
}

/// Where the measurement of the stream's pace started: a batch's arrival and the sensor
/// time of its newest event.
#[derive(Clone, Copy, Debug)]
struct RateFrom {
    since: Instant,
    t: i64,
}

/// What the TBR framer had counted when the stats last took it in.
#[derive(Default)]
struct Reported {
    late: u64,
    skipped: u64,
    outside: u64,
    unfinished: u64,
    cropped: u64,
}

struct Framer {
    /// How each sensor size that comes is fitted to the model.
    frame: FrameArgs,
    making: FrameMaking,
    pipeline: Option<SensorPipeline>,
    /// The acquire run whose batches are being framed.
    stream_id: Option<u64>,
    batches: SequenceGaps,
    last_batch_at: Instant,
    /// Where the measurement of the stream's pace (`making.sensor_rate`) started.
    rate_from: Option<RateFrom>,
    /// How long past a frame's end the idle beat waits for late events.
    grace: LateGrace,
    reported: Reported,
    stats: StatsRecorder,
    frames: ipc::Sender<Frame, ()>,
}

impl Framer {
    fn publish(
        frames: &ipc::Sender<Frame, ()>,
        stats: &mut StatsRecorder,
        g: &GreyFrame,
        values: &[f32],
        making: &FrameMaking,
    ) {
        let (acc_tag, acc_area_px, acc_events) = making.accumulation.to_wire();
        let t0 = Instant::now();
        stats.add(Count::Frames, 1);
        if g.event_count == 0 {
            stats.add(Count::Empty, 1);
        }
        if frames.subscribers() == 0 {
            stats.add(Count::NoSubscriber, 1);
            // Still publish: the history keeps the last window for a classifier that starts later.
        }
        let Ok(mut sample) = frames.publisher.loan_uninit() else {
            stats.add(Count::LoanFailed, 1);
            return;
        };
        let p = sample.payload_mut().as_mut_ptr();
        let n_tbr = g.pixels.len().min(MAX_TBR_PIXELS);
        // SAFETY: every field of the Frame is written below before `assume_init`.
        unsafe {
            std::ptr::addr_of_mut!((*p).header).write(FrameHeader {
                index: g.index,
                t_start: g.t_start,
                t_end: g.t_end,
                event_count: g.event_count,
                epoch: making.epoch,
                input_recv_ns: making.input_recv_ns,
                produced_ns: now_ns(),
                end_wall_ns: making.end_wall_ns(g.t_end),
                tbr_period_us: making.tbr.period_us,
                tbr_bins: making.tbr.bins,
                channel_order: making.channel_order.tag(),
                accumulation: acc_tag,
                accumulation_area_px: acc_area_px,
                tbr_width: g.width,
                tbr_height: g.height,
                accumulation_events: acc_events,
                segment: g.segment,
                _reserved: 0,
            });
            let v = std::ptr::addr_of_mut!((*p).values).cast::<f32>();
            std::ptr::copy_nonoverlapping(values.as_ptr(), v, values.len());
            let t = std::ptr::addr_of_mut!((*p).tbr).cast::<u8>();
            std::ptr::copy_nonoverlapping(g.pixels.as_ptr(), t, n_tbr);
            std::ptr::write_bytes(t.add(n_tbr), 0, MAX_TBR_PIXELS - n_tbr);
        }
        let sample = unsafe { sample.assume_init() };
        match sample.send() {
            Ok(delivered) => stats.add(Count::Undelivered, frames.undelivered(delivered) as u64),
            Err(_) => stats.add(Count::Undelivered, 1),
        }
        frames.notify();
        stats.time(Step::Publish, t0.elapsed());
    }

    /// Runs one pipeline step and publishes what it emits.
    fn step(
        &mut self,
        f: impl FnOnce(&mut FramePipeline, &mut dyn FnMut(&GreyFrame, &[f32], Duration)),
    ) {
        let Some(pipe) = self.pipeline.as_mut().and_then(|p| p.frames.as_mut()) else {
            return;
        };
        let (frames, stats, making) = (&self.frames, &mut self.stats, &self.making);
        f(pipe, &mut |g, values, processing| {
            stats.time(Step::Process, processing);
            Framer::publish(frames, stats, g, values, making);
        });
        let tbr = pipe.tbr();
        let now = Reported {
            late: tbr.late_events(),
            skipped: tbr.skipped_frames(),
            outside: tbr.outside_events(),
            unfinished: tbr.unfinished_frames(),
            cropped: pipe.cropped_events(),
        };
        let was = std::mem::replace(&mut self.reported, now);
        let now = &self.reported;
        self.stats.add(Count::SkippedGap, now.skipped - was.skipped);
        self.stats.add(Count::Late, now.late - was.late);
        self.stats.add(Count::Outside, now.outside - was.outside);
        self.stats
            .add(Count::Unfinished, now.unfinished - was.unfinished);
        self.stats.add(Count::Cropped, now.cropped - was.cropped);
    }

    fn batch(&mut self, h: &BatchHeader, events: &[Event]) {
        self.stats.add(Count::Batches, 1);
        self.stats.add(Count::Events, events.len() as u64);
        let new_stream = self.stream_id != Some(h.stream_id);
        if new_stream {
            // Another acquire run: its batch numbers, time and epochs start anew.
            self.batches.reset();
        }
        self.stats
            .add(Count::BatchGaps, self.batches.push(h.batch_seq));
        let size_changed = self
            .pipeline
            .as_ref()
            .is_some_and(|p| (p.width, p.height) != (h.sensor_width, h.sensor_height));
        if size_changed || new_stream || h.epoch != self.making.epoch {
            // A new camera, a restarted acquire or a camera reset: finish the old stream,
            // start anew (the first batch of all finds nothing to finish).
            self.step(|p, e| p.finish(&mut |g, v, d| e(g, v, d)));
            if size_changed {
                self.stats.add(Count::Resizes, 1);
                self.pipeline = None;
            } else if new_stream {
                if self.stream_id.is_some() {
                    self.stats.add(Count::Streams, 1);
                }
            } else {
                self.stats.add(Count::Epochs, 1);
            }
            self.making.epoch = h.epoch;
            self.stream_id = Some(h.stream_id);
            // Sensor time starts over: the idle clock must follow the new stream.
            self.making.last_event_t = i64::MIN;
            (self.rate_from, self.making.sensor_rate) = (None, None);
            self.grace.reset();
        }
        if self.pipeline.is_none() {
            self.pipeline = Some(self.sensor_pipeline(h.sensor_width, h.sensor_height));
            self.reported = Reported::default();
        }
        if self.pipeline.as_ref().is_some_and(|p| p.frames.is_none()) {
            self.stats.add(Count::Unfittable, events.len() as u64);
            return;
        }
        self.making.input_recv_ns = h.recv_ns;
        self.last_batch_at = Instant::now();
        if let (Some(first), Some(last)) = (events.first(), events.last()) {
            let newest = self.making.last_event_t.max(last.t);
            let rate = self.making.sensor_rate;
            if let Some(late) = self
                .grace
                .observe(self.last_batch_at, first.t, newest, rate)
            {
                self.stats.time(Step::Lateness, late);
                self.stats.time(Step::Grace, self.grace.grace());
            }
            self.making.last_event_t = newest;
            self.measure_rate();
        }
        let t0 = Instant::now();
        let mut processing = Duration::ZERO;
        self.step(|p, e| {
            p.push(events, &mut |g, v, d| {
                processing += d;
                e(g, v, d)
            })
        });
        self.stats
            .time(Step::Create, t0.elapsed().saturating_sub(processing));
    }

    /// The frame path for a sensor of this size, fitted to the model; says how, once per
    /// size, or why it cannot be.
    fn sensor_pipeline(&self, width: u16, height: u16) -> SensorPipeline {
        let m = &self.making;
        let fitted = evgest_formats::sensor::Sensor::of_size(width, height)
            .map_err(anyhow::Error::from)
            .and_then(|sensor| self.frame.fit(sensor));
        let frames = match fitted {
            Ok(fit) => {
                eprintln!(
                    "evgest-framer: a {width}×{height} camera: TBR on {}",
                    fit.describe()
                );
                Some(FramePipeline::fitted(
                    m.tbr,
                    m.accumulation,
                    fit,
                    m.channel_order,
                ))
            }
            Err(e) => {
                eprintln!(
                    "evgest-framer: a {width}×{height} camera's events are dropped \
                     (drop_unfittable_sensor): {e:#}"
                );
                None
            }
        };
        SensorPipeline {
            width,
            height,
            frames,
        }
    }

    /// Follows how fast sensor time passes on the wall clock: from the stream's first batch
    /// at first, then over the last one to two seconds.
    fn measure_rate(&mut self) {
        let Some(RateFrom { since, t }) = self.rate_from else {
            self.rate_from = Some(RateFrom {
                since: self.last_batch_at,
                t: self.making.last_event_t,
            });
            return;
        };
        let wall_us = since.elapsed().as_micros() as f64;
        if wall_us >= 20_000.0 {
            let rate = (self.making.last_event_t - t) as f64 / wall_us;
            self.making.sensor_rate = Some(rate.clamp(MIN_SENSOR_RATE, 1.0));
        }
        if wall_us >= 2e6 {
            self.rate_from = Some(RateFrom {
                since: self.last_batch_at,
                t: self.making.last_event_t,
            });
        }
    }

    /// No events for a while: close the frames the wall clock says are over. The sensor
    /// time now is estimated from the last event at the stream's own pace (a replay at a
    /// tenth of real time closes frames ten times later), less the grace for late events.
    /// Count and area frames have no end in time (`current_end` is `None`): none is closed
    /// or invented.
    fn idle(&mut self) {
        let Some(pipe) = self.pipeline.as_ref().and_then(|p| p.frames.as_ref()) else {
            return;
        };
        let Some(end) = pipe.tbr().current_end() else {
            return;
        };
        let waited_us = self.last_batch_at.elapsed().as_micros() as f64;
        // Before the pace is known (one batch so far), real time is assumed after a second.
        let rate = match self.making.sensor_rate {
            Some(rate) => rate,
            None if waited_us >= 1e6 => 1.0,
            None => return,
        };
        let passed = (waited_us * rate) as i64 - self.grace.grace().as_micros() as i64;
        let sensor_now = self.making.last_event_t.saturating_add(passed);
        if passed > 0 && sensor_now >= end {
            self.step(|p, e| p.close_until(sensor_now, e));
        }
    }
}

/// The slowest stream pace the idle beat follows (a thousandth of real time).
const MIN_SENSOR_RATE: f64 = 1e-3;

impl Stage for Framer {
    type Inputs = ipc::Receiver<[Event], BatchHeader>;
    type Error = anyhow::Error;
    // The idle beat (frames close on the wall clock when no events come) needs no interval:
    // the wait for input ends when the open frame is due (`max_wait`).

    fn wake_on(events: &Self::Inputs) -> Vec<&ipc::Listener> {
        vec![&events.listener]
    }

    fn cycle(&mut self, events: &Self::Inputs) -> Result<Cycle> {
        let mut backlog = 0u32;
        loop {
            let t0 = Instant::now();
            let Some(sample) = events.receive()? else {
                break;
            };
            self.stats.time(Step::Read, t0.elapsed());
            backlog += 1;
            let header = *sample.user_header();
            self.batch(&header, sample.payload());
        }
        self.idle();
        Ok(Cycle {
            backlog,
            lag_us: lag_us(self.making.input_recv_ns),
        })
    }

    fn stats(&mut self) -> Option<&mut StatsRecorder> {
        Some(&mut self.stats)
    }

    /// Until the open frame is due to be closed by the idle beat (its end plus the grace,
    /// at the stream's pace after the newest event), 1 to 50 ms.
    fn max_wait(&self) -> Duration {
        let longest = Duration::from_millis(50);
        let end = self
            .pipeline
            .as_ref()
            .and_then(|p| p.frames.as_ref())
            .and_then(|p| p.tbr().current_end());
        let (Some(end), Some(rate)) = (end, self.making.sensor_rate) else {
            return longest;
        };
        let ahead_us = end.saturating_sub(self.making.last_event_t) as f64
            + self.grace.grace().as_micros() as f64;
        let due = Duration::from_secs_f64((ahead_us / rate).max(0.0) / 1e6);
        due.saturating_sub(self.last_batch_at.elapsed())
            .clamp(Duration::from_millis(1), longest)
    }

    fn stop(&mut self) -> Result<String> {
        Ok(format!(
            "{} batches, {} events, {} frames",
            self.stats.get(Count::Batches),
            self.stats.get(Count::Events),
            self.stats.get(Count::Frames)
        ))
    }
}

pub fn run(args: LiveArgs) -> Result<()> {
    let tbr = args.frame.tbr()?;
    let accumulation = args.frame.accumulation()?;
    let mut rt = StageRuntime::open("evgest-framer", &args.ipc)?;
    let names = rt.names().clone();
    let events = ipc::events_receiver(rt.node(), &names)?;
    let frames = ipc::frames_sender(rt.node(), &names)?;
    let mut framer = Framer {
        frame: args.frame.clone(),
        making: FrameMaking {
            epoch: 0,
            input_recv_ns: 0,
            last_event_t: i64::MIN,
            sensor_rate: None,
            tbr,
            accumulation,
            channel_order: args.frame.channel_order,
        },
        pipeline: None,
        stream_id: None,
        batches: SequenceGaps::default(),
        last_batch_at: Instant::now(),
        rate_from: None,
        grace: LateGrace::new(args.late_grace, Duration::from_millis(args.late_grace_ms)),
        reported: Reported::default(),
        stats: StatsRecorder::new::<Count, Step>(
            StageId::FRAMER,
            "framer",
            (Count::Events, Count::Frames),
            args.ipc.stats_interval(),
        ),
        frames,
    };
    let ready = format!(
        "{} → {}, {}",
        names.events(),
        names.frames(),
        match accumulation {
            Accumulation::Time => format!("T = {} µs, N = {}", tbr.period_us, tbr.bins),
            a => format!(
                "accumulation {}, N = {} (no idle beat)",
                a.describe(),
                tbr.bins
            ),
        }
    );
    rt.run(&mut framer, &events, &ready)
}
