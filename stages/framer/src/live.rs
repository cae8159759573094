//! The live framer: wakes on event batches, frames them in sensor time, and keeps the
//! 100 ms beat on the wall clock when no events come (time accumulation; count and area
//! frames follow the events only, so a still scene gets no new frames).

use crate::FrameArgs;
use anyhow::Result;
use evgest_frames::FramePipeline;
use evgest_frames::accumulate::Accumulation;
use evgest_frames::tbr::{GreyFrame, TbrParams};
use evgest_pipeline::ipc;
use evgest_pipeline::process::{IpcArgs, Shutdown, Watchdog, announce_ready, announce_stopping};
use evgest_pipeline::stats::StatsRecorder;
use evgest_pipeline::wire::{Frame, FrameHeader, MAX_SENSOR_PIXELS, StageId, now_ns};
use iceoryx2::prelude::CallbackProgression;
use std::time::{Duration, Instant};

#[derive(clap::Args, Clone, Debug)]
pub struct LiveArgs {
    #[command(flatten)]
    pub frame: FrameArgs,
    /// How long past a frame's end, in sensor time estimated at the stream's own pace
    /// after the last event, the framer waits for late events before it closes the frame
    /// anyway, ms.
    #[arg(long, default_value_t = 50, value_name = "MS")]
    pub late_grace_ms: u64,
    #[command(flatten)]
    pub ipc: IpcArgs,
}

const BATCHES: usize = 0;
const EVENTS: usize = 1;
const FRAMES: usize = 2;
const EMPTY: usize = 3;
const LATE: usize = 4;
const OUTSIDE: usize = 5;
const BATCH_GAPS: usize = 6;
const UNDELIVERED: usize = 7;
const NO_SUBSCRIBER: usize = 8;
const LOAN_FAILED: usize = 9;
const EPOCHS: usize = 10;
const RESIZES: usize = 11;
const UNFINISHED: usize = 12;
const STREAMS: usize = 13;
const SKIPPED_GAP: usize = 14;
const COUNTERS: [&str; 15] = [
    "batches",
    "events",
    "frames",
    "empty_frames",
    "drop_late_events",
    "drop_outside_sensor",
    "drop_ipc_batches_lost",
    "drop_ipc_undelivered",
    "drop_no_subscriber",
    "drop_loan_failed",
    "epochs",
    "sensor_changes",
    "unfinished_frames",
    "stream_changes",
    "skipped_gap_frames",
];
const T_READ: usize = 0;
const T_CREATE: usize = 1;
const T_PROCESS: usize = 2;
const T_PUBLISH: usize = 3;
const T_CYCLE: usize = 4;
const TIMINGS: [&str; 5] = [
    "read_queue",
    "create_frame",
    "frame_processing",
    "publish",
    "cycle",
];

struct Framer {
    tbr: TbrParams,
    accumulation: Accumulation,
    order: evgest_frames::colormap::ChannelOrder,
    pipeline: Option<(u16, u16, FramePipeline)>,
    epoch: u32,
    /// The acquire run whose batches are being framed.
    stream_id: Option<u64>,
    next_batch: Option<u64>,
    last_recv_ns: u64,
    last_batch_at: Instant,
    last_event_t: i64,
    /// Sensor time per wall-clock time of the stream (1 at real time, 0.1 for a replay at
    /// `--speed 0.1`), measured over about a second, and where that measurement started.
    sensor_rate: Option<f64>,
    rate_from: Option<(Instant, i64)>,
    reported_late: u64,
    reported_skipped: u64,
    reported_outside: u64,
    reported_unfinished: u64,
    stats: StatsRecorder,
    frames: ipc::Sender<Frame, ()>,
}

impl Framer {
    fn publish(
        frames: &ipc::Sender<Frame, ()>,
        stats: &mut StatsRecorder,
        g: &GreyFrame,
        values: &[f32],
        meta: (u32, u64, TbrParams, Accumulation, u8),
    ) {
        let (epoch, recv_ns, tbr, accumulation, order) = meta;
        let (acc_tag, acc_area_px, acc_events) = accumulation.to_wire();
        let t0 = Instant::now();
        stats.add(FRAMES, 1);
        if g.event_count == 0 {
            stats.add(EMPTY, 1);
        }
        if frames.subscribers() == 0 {
            stats.add(NO_SUBSCRIBER, 1);
            // Still publish: the history keeps the last window for a classifier that starts later.
        }
        let Ok(mut sample) = frames.publisher.loan_uninit() else {
            stats.add(LOAN_FAILED, 1);
            return;
        };
        let p = sample.payload_mut().as_mut_ptr();
        let n_tbr = g.pixels.len().min(MAX_SENSOR_PIXELS);
        // SAFETY: every field of the Frame is written below before `assume_init`.
        unsafe {
            std::ptr::addr_of_mut!((*p).header).write(FrameHeader {
                index: g.index,
                t_start: g.t_start,
                t_end: g.t_end,
                event_count: g.event_count,
                epoch,
                input_recv_ns: recv_ns,
                produced_ns: now_ns(),
                tbr_period_us: tbr.period_us,
                tbr_bins: tbr.bins,
                channel_order: order,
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
            std::ptr::write_bytes(t.add(n_tbr), 0, MAX_SENSOR_PIXELS - n_tbr);
        }
        let sample = unsafe { sample.assume_init() };
        match sample.send() {
            Ok(delivered) => stats.add(UNDELIVERED, frames.undelivered(delivered) as u64),
            Err(_) => stats.add(UNDELIVERED, 1),
        }
        frames.notify();
        stats.time(T_PUBLISH, t0.elapsed());
    }

    /// Runs one pipeline step and publishes what it emits.
    fn step(
        &mut self,
        f: impl FnOnce(&mut FramePipeline, &mut dyn FnMut(&GreyFrame, &[f32], Duration)),
    ) {
        let Some((_, _, pipe)) = self.pipeline.as_mut() else {
            return;
        };
        let (frames, stats) = (&self.frames, &mut self.stats);
        let meta = (
            self.epoch,
            self.last_recv_ns,
            self.tbr,
            self.accumulation,
            self.order.tag(),
        );
        f(pipe, &mut |g, values, processing| {
            stats.time(T_PROCESS, processing);
            Framer::publish(frames, stats, g, values, meta);
        });
        let (late, outside) = (pipe.tbr().late_events(), pipe.tbr().outside_events());
        let unfinished = pipe.tbr().unfinished_frames();
        let skipped = pipe.tbr().skipped_frames();
        self.stats.add(SKIPPED_GAP, skipped - self.reported_skipped);
        self.reported_skipped = skipped;
        self.stats.add(LATE, late - self.reported_late);
        self.stats.add(OUTSIDE, outside - self.reported_outside);
        self.stats
            .add(UNFINISHED, unfinished - self.reported_unfinished);
        (self.reported_late, self.reported_outside) = (late, outside);
        self.reported_unfinished = unfinished;
    }

    fn batch(
        &mut self,
        h: &evgest_pipeline::wire::BatchHeader,
        events: &[evgest_pipeline::wire::Event],
    ) {
        self.stats.add(BATCHES, 1);
        self.stats.add(EVENTS, events.len() as u64);
        let new_stream = self.stream_id != Some(h.stream_id);
        if new_stream {
            // Another acquire run: its batch numbers, time and epochs start anew.
            self.next_batch = None;
        }
        if let Some(next) = self.next_batch
            && h.batch_seq > next
        {
            self.stats.add(BATCH_GAPS, h.batch_seq - next);
        }
        self.next_batch = Some(h.batch_seq + 1);
        let size_changed = self
            .pipeline
            .as_ref()
            .is_some_and(|(w, hh, _)| (*w, *hh) != (h.sensor_width, h.sensor_height));
        if size_changed || new_stream || h.epoch != self.epoch {
            // A new camera, a restarted acquire or a camera reset: finish the old stream,
            // start anew (the first batch of all finds nothing to finish).
            self.step(|p, e| p.finish(&mut |g, v, d| e(g, v, d)));
            if size_changed {
                self.stats.add(RESIZES, 1);
                self.pipeline = None;
            } else if new_stream {
                if self.stream_id.is_some() {
                    self.stats.add(STREAMS, 1);
                }
            } else {
                self.stats.add(EPOCHS, 1);
            }
            self.epoch = h.epoch;
            self.stream_id = Some(h.stream_id);
            // Sensor time starts over: the idle clock must follow the new stream.
            self.last_event_t = i64::MIN;
            (self.rate_from, self.sensor_rate) = (None, None);
        }
        if self.pipeline.is_none() {
            let pipe = FramePipeline::with_accumulation(
                self.tbr,
                self.accumulation,
                h.sensor_width,
                h.sensor_height,
                self.order,
            );
            self.pipeline = Some((h.sensor_width, h.sensor_height, pipe));
            (self.reported_late, self.reported_outside) = (0, 0);
            (self.reported_unfinished, self.reported_skipped) = (0, 0);
        }
        self.last_recv_ns = h.recv_ns;
        self.last_batch_at = Instant::now();
        if let Some(last) = events.last() {
            self.last_event_t = self.last_event_t.max(last.t);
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
            .time(T_CREATE, t0.elapsed().saturating_sub(processing));
    }

    /// Follows how fast sensor time passes on the wall clock: from the stream's first batch
    /// at first, then over the last one to two seconds.
    fn measure_rate(&mut self) {
        let Some((since, t)) = self.rate_from else {
            self.rate_from = Some((self.last_batch_at, self.last_event_t));
            return;
        };
        let wall_us = since.elapsed().as_micros() as f64;
        if wall_us >= 20_000.0 {
            let rate = (self.last_event_t - t) as f64 / wall_us;
            self.sensor_rate = Some(rate.clamp(MIN_SENSOR_RATE, 1.0));
        }
        if wall_us >= 2e6 {
            self.rate_from = Some((self.last_batch_at, self.last_event_t));
        }
    }

    /// No events for a while: close the frames the wall clock says are over. The sensor
    /// time now is estimated from the last event at the stream's own pace (a replay at a
    /// tenth of real time closes frames ten times later), less the grace for late events.
    /// Count and area frames have no end in time (`current_end` is `None`): none is closed
    /// or invented.
    fn idle(&mut self, grace: Duration) {
        let Some((_, _, pipe)) = self.pipeline.as_ref() else {
            return;
        };
        let Some(end) = pipe.tbr().current_end() else {
            return;
        };
        let waited_us = self.last_batch_at.elapsed().as_micros() as f64;
        // Before the pace is known (one batch so far), real time is assumed after a second.
        let rate = match self.sensor_rate {
            Some(rate) => rate,
            None if waited_us >= 1e6 => 1.0,
            None => return,
        };
        let passed = (waited_us * rate) as i64 - grace.as_micros() as i64;
        let sensor_now = self.last_event_t.saturating_add(passed);
        if passed > 0 && sensor_now >= end {
            self.step(|p, e| p.close_until(sensor_now, e));
        }
    }
}

/// The slowest stream pace the idle beat follows (a thousandth of real time).
const MIN_SENSOR_RATE: f64 = 1e-3;

pub fn run(args: LiveArgs) -> Result<()> {
    let tbr = args.frame.tbr()?;
    let accumulation = args.frame.accumulation()?;
    let shutdown = Shutdown::install()?;
    let names = args.ipc.names();
    let node = ipc::node("evgest-framer").map_err(anyhow::Error::msg)?;
    let events = ipc::events_receiver(&node, &names).map_err(anyhow::Error::msg)?;
    let frames = ipc::frames_sender(&node, &names).map_err(anyhow::Error::msg)?;
    let outputs = ipc::StageOutputs::open(&node, &names).map_err(anyhow::Error::msg)?;
    let mut framer = Framer {
        tbr,
        accumulation,
        order: args.frame.channel_order,
        pipeline: None,
        epoch: 0,
        stream_id: None,
        next_batch: None,
        last_recv_ns: 0,
        last_batch_at: Instant::now(),
        last_event_t: i64::MIN,
        sensor_rate: None,
        rate_from: None,
        reported_late: 0,
        reported_skipped: 0,
        reported_outside: 0,
        reported_unfinished: 0,
        stats: StatsRecorder::new(
            StageId::FRAMER,
            "framer",
            &COUNTERS,
            &TIMINGS,
            (EVENTS, FRAMES),
            args.ipc.stats_interval(),
        ),
        frames,
    };
    let waitset = ipc::waitset().map_err(anyhow::Error::msg)?;
    let on_events = waitset
        .attach_notification(&events.listener)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let _tick = waitset
        .attach_interval(Duration::from_millis(10))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let grace = Duration::from_millis(args.late_grace_ms);
    announce_ready(
        "evgest-framer",
        &format!(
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
        ),
    );
    let mut watchdog = Watchdog::from_env();
    while !shutdown.requested() {
        watchdog.tick();
        let mut woke_for_events = false;
        let r = waitset.wait_and_process_once_with_timeout(
            |id| {
                woke_for_events |= id.has_event_from(&on_events);
                CallbackProgression::Continue
            },
            watchdog.max_wait(Duration::from_millis(50)),
        );
        if let Err(e) = r {
            anyhow::bail!("waiting for events: {e:?}");
        }
        let cycle = Instant::now();
        if woke_for_events {
            events.clear_wakeups();
        }
        let mut backlog = 0u32;
        loop {
            let t0 = Instant::now();
            let sample = match events.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => anyhow::bail!("receiving event batches: {e:?}"),
            };
            framer.stats.time(T_READ, t0.elapsed());
            backlog += 1;
            let header = *sample.user_header();
            framer.batch(&header, sample.payload());
        }
        framer.idle(grace);
        let lag = if framer.last_recv_ns == 0 {
            0
        } else {
            now_ns().saturating_sub(framer.last_recv_ns) as i64 / 1000
        };
        if backlog > 0 {
            framer.stats.time(T_CYCLE, cycle.elapsed());
            outputs.cycle(&mut framer.stats, backlog, lag);
        } else {
            outputs.stats_if_due(&mut framer.stats, backlog, lag);
        }
    }
    announce_stopping();
    eprintln!(
        "evgest-framer: stopping: {} batches, {} events, {} frames",
        framer.stats.get(BATCHES),
        framer.stats.get(EVENTS),
        framer.stats.get(FRAMES)
    );
    Ok(())
}
