//! The UDP receiver: decode, check, unwrap time, publish without ever blocking.
//! Two wire formats: jAER's (the default) and AEStream's SPIF (`--format spif`).

use anyhow::{Context, Result, bail};
use evgest_formats::decode::{decode_events, decode_spif};
use evgest_formats::jaer::DatagramFormat;
use evgest_formats::sensor::Sensor;
use evgest_formats::sequence::{SequenceTracker, Verdict};
use evgest_formats::time::StreamClock;
use evgest_pipeline::camera::SensorArgs;
use evgest_pipeline::ipc;
use evgest_pipeline::runtime::{Cycle, IpcArgs, StageRuntime};
use evgest_pipeline::stats::StatsRecorder;
use evgest_wire::{BatchHeader, Event, StageId, now_ns};
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// Which sender's datagrams arrive.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum WireFormat {
    /// jAER's AEUnicastOutput (sequence number, address + timestamp pairs); port 8991.
    Jaer,
    /// AEStream's `output udp` (SPIF words, optional timestamps, no header); port 3333.
    Spif,
    /// A TCP client of DV's event output or dv-processing's NetworkWriter (AEDAT 4.0
    /// framing); the sensor comes from the stream's description; port 7777.
    Dv,
    /// A ROS 2 subscription (rmw_zenoh) to `event_camera_msgs/msg/EventPacket` messages
    /// (libcaer_driver, metavision_driver); the sensor comes from each packet.
    Ros2,
}

/// jAER datagram layout options, as in jAER's AEUnicastOutput dialog.
#[derive(clap::Args, Clone, Debug)]
pub struct FormatArgs {
    /// Datagrams carry no 4-byte sequence number (jAER: "Use sequence number" off).
    #[arg(long)]
    pub no_sequence_number: bool,
    /// Timestamp before address in each event (jAER: "Address first" off).
    #[arg(long)]
    pub timestamp_first: bool,
    /// Little-endian words (jAER: "Swap bytes" on).
    #[arg(long)]
    pub swap_bytes: bool,
}

impl FormatArgs {
    pub fn format(&self) -> DatagramFormat {
        DatagramFormat {
            sequence_number: !self.no_sequence_number,
            address_first: !self.timestamp_first,
            swap_bytes: self.swap_bytes,
        }
    }
}

#[derive(clap::Args, Clone, Debug)]
pub struct ListenArgs {
    /// The datagram format: jaer, or spif for AEStream.
    #[arg(long, value_enum, default_value = "jaer")]
    pub format: WireFormat,
    /// Address to receive datagrams on [default: 127.0.0.1:8991 for jaer, 127.0.0.1:3333
    /// for spif]. Loopback by default; binding another interface (e.g. 0.0.0.0:8991)
    /// exposes the port to the network: add --allow-sender.
    #[arg(long, value_name = "ADDR:PORT")]
    pub bind: Option<SocketAddr>,
    /// `--format dv`: where DV's TCP output (or a NetworkWriter) listens [default:
    /// 127.0.0.1:7777]. acquire connects, and reconnects whenever the server goes away.
    #[arg(long, value_name = "ADDR:PORT")]
    pub connect: Option<SocketAddr>,
    /// Accept datagrams only from these IP addresses (repeatable); others are dropped and
    /// counted. A --bind beyond loopback needs it (or --allow-any-sender).
    #[arg(long = "allow-sender", value_name = "IP")]
    pub allow_sender: Vec<IpAddr>,
    /// Accept datagrams from anyone on a --bind beyond loopback (a camera network of its
    /// own): jAER and SPIF have no authentication, so any host that reaches the port
    /// feeds the classifier.
    #[arg(long, conflicts_with = "allow_sender")]
    pub allow_any_sender: bool,
    #[command(flatten)]
    pub camera: SensorArgs,
    /// Kernel receive buffer to ask for, bytes (absorbs bursts while a batch is published).
    #[arg(long, default_value_t = 8 << 20, value_name = "BYTES")]
    pub recv_buffer: usize,
    #[command(flatten)]
    pub jaer: FormatArgs,
    #[command(flatten)]
    pub ros: crate::ros2_in::RosInArgs,
    #[command(flatten)]
    pub ipc: IpcArgs,
}

impl ListenArgs {
    /// The address to bind: the one given, or the format's usual loopback port.
    pub fn bind(&self) -> SocketAddr {
        self.bind.unwrap_or_else(|| {
            let port = match self.format {
                WireFormat::Jaer | WireFormat::Dv | WireFormat::Ros2 => {
                    evgest_formats::jaer::DEFAULT_PORT
                }
                WireFormat::Spif => evgest_formats::spif::DEFAULT_PORT,
            };
            SocketAddr::from(([127, 0, 0, 1], port))
        })
    }

    /// Where `--format dv` connects.
    pub fn connect(&self) -> SocketAddr {
        self.connect.unwrap_or_else(|| {
            SocketAddr::from(([127, 0, 0, 1], evgest_formats::dv_network::DEFAULT_PORT))
        })
    }

    /// jAER's layout options mean nothing to a SPIF or DV stream: refuse them by name; a
    /// sensor larger than jAER's address words hold cannot come in them; DV connects, the
    /// others bind.
    pub fn check(&self) -> Result<()> {
        match (self.format, self.bind.is_some(), self.connect.is_some()) {
            (WireFormat::Dv, true, _) => {
                bail!("--format dv connects to DV's output: give --connect ADDR:PORT, not --bind")
            }
            (WireFormat::Jaer | WireFormat::Spif, _, true) => {
                bail!("--connect is for --format dv; jAER and SPIF datagrams come to --bind")
            }
            _ => {}
        }
        if matches!(self.format, WireFormat::Jaer | WireFormat::Spif) {
            let bind = self.bind();
            if !bind.ip().is_loopback() && self.allow_sender.is_empty() && !self.allow_any_sender {
                bail!(
                    "--bind {bind}: beyond loopback any host that reaches the port would feed \
                     the classifier (jAER and SPIF datagrams carry no authentication): name \
                     the camera's host with --allow-sender IP, or --allow-any-sender on a \
                     camera network of its own"
                );
            }
        }
        let sensor = self.camera.sensor();
        if self.format == WireFormat::Jaer && !sensor.fits_jaer_words() {
            let (w, h) = sensor.layout().max_size();
            bail!(
                "a {sensor} ({}×{}) does not fit jAER's address words (at most {w}×{h}): its \
                 events come as SPIF (--format spif, AEStream or `evgest-acquire replay --as \
                 spif`), DV, ROS 2 or .raw files",
                sensor.width(),
                sensor.height()
            );
        }
        let j = &self.jaer;
        if self.format != WireFormat::Jaer
            && (j.no_sequence_number || j.timestamp_first || j.swap_bytes)
        {
            let (name, flag) = match self.format {
                WireFormat::Spif => ("SPIF", "spif"),
                WireFormat::Dv => ("DV's stream", "dv"),
                _ => ("A ROS 2 event packet", "ros2"),
            };
            bail!(
                "--no-sequence-number, --timestamp-first and --swap-bytes describe jAER \
                 datagrams; {name} (--format {flag}) has no such options: remove them"
            );
        }
        Ok(())
    }
}

evgest_pipeline::declare_stats! {
    /// acquire's counters, in wire order: `drop_*` are data lost, `skipped_*` are words
    /// that carry no DVS event.
    pub(crate) enum Count {
        Datagrams = "datagrams",
        Events = "events",
        Batches = "batches",
        Lost = "drop_udp_lost",
        Malformed = "drop_malformed",
        Foreign = "drop_foreign_sender",
        Duplicate = "drop_duplicate",
        Outside = "drop_outside_sensor",
        Undelivered = "drop_ipc_undelivered",
        NoSubscriber = "drop_no_subscriber",
        LoanFailed = "drop_loan_failed",
        ApsImu = "skipped_aps_imu",
        External = "skipped_external",
        Epochs = "epochs",
        StreamRestarts = "stream_restarts",
        Reordered = "reordered",
        Stale = "drop_stale",
        ReceiveTimed = "events_receive_timed",
        SocketOverflow = "drop_socket_overflow",
        BadSequence = "drop_bad_sequence",
        UnconfirmedJump = "drop_unconfirmed_jump",
        SequenceJumps = "sequence_jumps_confirmed",
        Resyncs = "sequence_resyncs",
        TimeOutliers = "drop_time_outliers",
        MixedBase = "drop_mixed_time_base",
        TimeJumps = "time_jumps_confirmed",
        Connections = "connections",
        ConnectionsLost = "connections_lost",
        SkippedPackets = "skipped_other_packets",
    }
}

/// A SPIF batch closes at this many events (a full jAER datagram's worth)...
const SPIF_BATCH_EVENTS: usize = evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM;
/// ...or this long after its first datagram arrived: AEStream sends 32–128 events per
/// datagram, and a batch each would flood the framer's queue when a file streams in a burst.
const SPIF_LINGER: Duration = Duration::from_millis(1);
/// How long a receive waits before the loop checks for a signal and its stats.
const RECV_TIMEOUT: Duration = Duration::from_millis(20);

evgest_pipeline::declare_stats! {
    /// acquire's timed steps (and `cycle`).
    pub(crate) enum Step {
        Decode = "decode",
        Publish = "publish",
    }
}

pub(crate) struct Acquire {
    pub(crate) sensor: Sensor,
    wire: WireFormat,
    format: DatagramFormat,
    allow: Vec<IpAddr>,
    sequence: SequenceTracker,
    /// The datagram of a sequence jump held until the next datagram confirms it.
    held: Vec<u8>,
    held_recv_ns: u64,
    time: StreamClock,
    /// This run's stream identity (see [`BatchHeader::stream_id`]).
    stream_id: u64,
    batch_seq: u64,
    lost_pending: u64,
    /// Epoch and arrival of the first datagram of the SPIF batch being gathered.
    batch_epoch: u32,
    batch_recv_ns: u64,
    pub(crate) events: Vec<Event>,
    epoch_starts: Vec<usize>,
    pub(crate) stats: StatsRecorder,
    sender: ipc::Sender<[Event], BatchHeader>,
}

impl Acquire {
    pub(crate) fn new(args: &ListenArgs, sender: ipc::Sender<[Event], BatchHeader>) -> Acquire {
        Acquire {
            sensor: args.camera.sensor(),
            wire: args.format,
            format: args.jaer.format(),
            allow: args.allow_sender.clone(),
            sequence: SequenceTracker::default(),
            held: Vec::new(),
            held_recv_ns: 0,
            time: StreamClock::default(),
            stream_id: evgest_wire::new_stream_id(),
            batch_seq: 0,
            lost_pending: 0,
            batch_epoch: 0,
            batch_recv_ns: 0,
            events: Vec::with_capacity(evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM),
            epoch_starts: Vec::new(),
            stats: StatsRecorder::new::<Count, Step>(
                StageId::ACQUIRE,
                "acquire",
                (Count::Events, Count::Batches),
                args.ipc.stats_interval(),
            ),
            sender,
        }
    }

    /// The line the stage stops with: what came in (`unit`: datagrams, packets), the events
    /// it held, and what was lost or malformed.
    pub(crate) fn summary(&self, unit: &str) -> String {
        format!(
            "{} {unit}, {} events, {} lost, {} malformed",
            self.stats.get(Count::Datagrams),
            self.stats.get(Count::Events),
            self.stats.get(Count::Lost),
            self.stats.get(Count::Malformed)
        )
    }

    /// Publishes `self.events` (already decoded, in one time epoch) as one batch.
    pub(crate) fn publish_decoded(&mut self, recv_ns: u64, epoch: u32) {
        let n = self.events.len();
        self.publish(0, recv_ns, epoch, 0..n);
        self.events.clear();
    }

    fn datagram(&mut self, buf: &[u8], from: SocketAddr, recv_ns: u64) {
        self.stats.add(Count::Datagrams, 1);
        if !self.allow.is_empty() && !self.allow.contains(&from.ip()) {
            self.stats.add(Count::Foreign, 1);
            return;
        }
        let t0 = Instant::now();
        if self.wire == WireFormat::Spif {
            return self.spif_datagram(buf, recv_ns, t0);
        }
        let datagram = match self.format.decode(buf) {
            Ok(d) => d,
            Err(_) => {
                self.stats.add(Count::Malformed, 1);
                return;
            }
        };
        let Some(seq) = datagram.sequence else {
            return self.jaer_events(&datagram, 0, recv_ns, t0);
        };
        let held_before = self.sequence.held_jump();
        let verdict = self.sequence.check(seq);
        if held_before.is_some()
            && self.sequence.held_jump() != held_before
            && !matches!(verdict, Verdict::JumpConfirmed { .. })
        {
            // The held jump was not confirmed (or another replaced it): it was poison.
            self.stats.add(Count::UnconfirmedJump, 1);
        }
        match verdict {
            Verdict::InOrder { lost } => {
                self.stats.add(Count::Lost, lost);
                self.lost_pending += lost;
            }
            Verdict::Reordered => {
                // It was counted lost when the gap appeared; it arrived after all.
                self.stats.sub(Count::Lost, 1);
                self.stats.add(Count::Reordered, 1);
            }
            Verdict::Restart => self.stats.add(Count::StreamRestarts, 1),
            Verdict::Resync => self.stats.add(Count::Resyncs, 1),
            Verdict::Duplicate => return self.stats.add(Count::Duplicate, 1),
            Verdict::Stale => return self.stats.add(Count::Stale, 1),
            Verdict::Invalid => return self.stats.add(Count::BadSequence, 1),
            Verdict::Jump => {
                self.held.clear();
                self.held.extend_from_slice(buf);
                self.held_recv_ns = recv_ns;
                return;
            }
            Verdict::JumpConfirmed { .. } => {
                self.stats.add(Count::SequenceJumps, 1);
                let held = std::mem::take(&mut self.held);
                if let Ok(d) = self.format.decode(&held) {
                    let held_seq = d.sequence.unwrap_or(0);
                    self.jaer_events(&d, held_seq, self.held_recv_ns, Instant::now());
                }
                self.held = held;
            }
        }
        self.jaer_events(&datagram, seq, recv_ns, t0)
    }

    /// Decodes a jAER datagram that passed the sequence check and publishes its events.
    fn jaer_events(
        &mut self,
        datagram: &evgest_formats::jaer::Datagram,
        seq: u32,
        recv_ns: u64,
        t0: Instant,
    ) {
        self.events.clear();
        self.epoch_starts.clear();
        let epoch_before = self.time.epoch();
        let skipped = decode_events(
            datagram,
            self.sensor,
            &mut self.time,
            &mut self.events,
            &mut self.epoch_starts,
        );
        self.stats.add(Count::Outside, skipped.outside);
        self.stats.add(Count::ApsImu, skipped.aps_imu);
        self.stats.add(Count::External, skipped.external);
        self.stats
            .add(Count::Epochs, self.epoch_starts.len() as u64);
        self.count_clock();
        self.stats.time(Step::Decode, t0.elapsed());
        self.publish_epochs(seq, recv_ns, epoch_before);
    }

    /// Brings the clock's own counts (outliers, mixed time bases, confirmed jumps) into
    /// the stats.
    fn count_clock(&mut self) {
        self.stats
            .catch_up(Count::TimeOutliers, self.time.outliers());
        self.stats
            .catch_up(Count::MixedBase, self.time.mixed_base());
        self.stats
            .catch_up(Count::TimeJumps, self.time.confirmed_jumps());
    }

    /// AEStream's SPIF: no sequence number to check; events without a timestamp word take
    /// the arrival time (wall-clock µs, so a restarted acquire keeps time going forward).
    /// The events are gathered until [`Acquire::flush_spif`] (see [`SPIF_LINGER`]).
    fn spif_datagram(&mut self, buf: &[u8], recv_ns: u64, t0: Instant) {
        if self.events.is_empty() {
            self.epoch_starts.clear();
            self.batch_epoch = self.time.epoch();
            self.batch_recv_ns = recv_ns;
        }
        let decoded = match decode_spif(
            buf,
            self.sensor,
            (recv_ns / 1000) as i64,
            &mut self.time,
            &mut self.events,
            &mut self.epoch_starts,
        ) {
            Ok(d) => d,
            Err(_) => {
                self.stats.add(Count::Malformed, 1);
                return;
            }
        };
        self.stats.add(Count::Outside, decoded.outside);
        self.stats.add(Count::ReceiveTimed, decoded.receive_timed);
        self.count_clock();
        self.stats.time(Step::Decode, t0.elapsed());
    }

    /// Publishes the SPIF events gathered so far.
    fn flush_spif(&mut self) {
        self.stats
            .add(Count::Epochs, self.epoch_starts.len() as u64);
        self.publish_epochs(0, self.batch_recv_ns, self.batch_epoch);
        self.events.clear();
        self.epoch_starts.clear();
    }

    /// Publishes the decoded events, one batch per epoch (a camera reset inside a datagram).
    fn publish_epochs(&mut self, seq: u32, recv_ns: u64, epoch_before: u32) {
        let mut start = 0;
        for k in 0..=self.epoch_starts.len() {
            let end = self
                .epoch_starts
                .get(k)
                .copied()
                .unwrap_or(self.events.len());
            self.publish(seq, recv_ns, epoch_before + k as u32, start..end);
            start = end;
        }
    }

    /// Publishes the decoded events; never waits for a subscriber.
    fn publish(&mut self, seq: u32, recv_ns: u64, epoch: u32, range: std::ops::Range<usize>) {
        if range.is_empty() {
            return;
        }
        let t0 = Instant::now();
        let n = range.len() as u64;
        if self.sender.subscribers() == 0 {
            self.stats.add(Count::NoSubscriber, n);
            return;
        }
        let mut sample = match self.sender.publisher.loan_slice_uninit(range.len()) {
            Ok(s) => s,
            Err(_) => {
                self.stats.add(Count::LoanFailed, n);
                return;
            }
        };
        *sample.user_header_mut() = BatchHeader {
            batch_seq: self.batch_seq,
            first_udp_seq: seq,
            last_udp_seq: seq,
            datagrams_lost_before: std::mem::take(&mut self.lost_pending),
            recv_ns,
            sensor_width: self.sensor.width(),
            sensor_height: self.sensor.height(),
            epoch,
            stream_id: self.stream_id,
        };
        let sample = sample.write_from_slice(&self.events[range]);
        match sample.send() {
            Ok(delivered) => {
                let missed = self.sender.undelivered(delivered) as u64;
                self.stats.add(Count::Undelivered, missed * n);
            }
            Err(_) => self.stats.add(Count::Undelivered, n),
        }
        self.sender.notify();
        self.batch_seq += 1;
        self.stats.add(Count::Batches, 1);
        self.stats.add(Count::Events, n);
        self.stats.time(Step::Publish, t0.elapsed());
    }
}

impl Acquire {
    /// Waits up to [`RECV_TIMEOUT`] for a datagram and handles it (for SPIF, with those
    /// that arrive within [`SPIF_LINGER`] of it); returns when it arrived, `None` when none
    /// came.
    fn receive(&mut self, socket: &UdpSocket, buf: &mut [u8]) -> std::io::Result<Option<Instant>> {
        let (n, from) = match socket.recv_from(buf) {
            Ok(got) => got,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                return Ok(None);
            }
            Err(e) => return Err(e),
        };
        let t0 = Instant::now();
        self.datagram(&buf[..n], from, now_ns());
        if self.wire == WireFormat::Spif {
            // Datagrams arriving within SPIF_LINGER of the first join its batch.
            while self.events.len() < SPIF_BATCH_EVENTS {
                let Some(left) = SPIF_LINGER
                    .checked_sub(t0.elapsed())
                    .filter(|d| !d.is_zero())
                else {
                    break;
                };
                socket.set_read_timeout(Some(left))?;
                let Ok((n, from)) = socket.recv_from(buf) else {
                    break;
                };
                self.datagram(&buf[..n], from, now_ns());
            }
            socket.set_read_timeout(Some(RECV_TIMEOUT))?;
            self.flush_spif();
        }
        Ok(Some(t0))
    }
}

fn open_socket(args: &ListenArgs) -> Result<UdpSocket> {
    use socket2::{Domain, Protocol, Socket, Type};
    let domain = if args.bind().is_ipv4() {
        Domain::IPV4
    } else {
        Domain::IPV6
    };
    let bind = args.bind();
    let socket = Socket::new(domain, Type::DGRAM, Some(Protocol::UDP))?;
    let _ = socket.set_recv_buffer_size(args.recv_buffer);
    socket.bind(&bind.into()).with_context(|| {
        format!("cannot bind UDP {bind}: is another acquire (or jAER) using the port? pass --bind")
    })?;
    let socket: UdpSocket = socket.into();
    socket.set_read_timeout(Some(RECV_TIMEOUT))?;
    Ok(socket)
}

/// Receives UDP datagrams (jAER or SPIF) and publishes their events, until stopped. DV's
/// TCP stream and ROS 2 event packets have their own loops ([`crate::Cli`] picks one).
pub fn run(args: ListenArgs) -> Result<()> {
    let bind = args.bind();
    if !bind.ip().is_loopback() && args.allow_any_sender {
        eprintln!(
            "evgest-acquire: warning: listening on {bind} accepts datagrams from any host \
             (--allow-any-sender)"
        );
    }
    let mut rt = StageRuntime::open("evgest-acquire", &args.ipc)?;
    let socket = open_socket(&args)?;
    let names = rt.names().clone();
    let sender = ipc::events_sender(rt.node(), &names)?;
    let mut acq = Acquire::new(&args, sender);
    rt.ready(&format!(
        "udp {} ({:?}) → {}, sensor {}",
        socket.local_addr()?,
        args.format,
        names.events(),
        args.camera.sensor()
    ));
    let mut buf = vec![0u8; 65_536];
    let kernel_drops = crate::kernel_drops::KernelDrops::new(&socket);
    let mut kernel_drops_due = Instant::now();
    while rt.running() {
        if kernel_drops_due.elapsed() >= args.ipc.stats_interval() {
            kernel_drops_due = Instant::now();
            if let Some(n) = kernel_drops.read() {
                acq.stats.catch_up(Count::SocketOverflow, n);
            }
        }
        let arrived = acq
            .receive(&socket, &mut buf)
            .with_context(|| format!("receiving from UDP {bind}"))?;
        if let Some(t0) = arrived {
            // acquire's lag is its own processing time: data is "now" when it arrives.
            let lag_us = t0.elapsed().as_micros() as i64;
            rt.end_cycle(&mut acq.stats, Cycle { backlog: 0, lag_us }, t0);
        } else {
            rt.stats_if_due(&mut acq.stats, 0);
        }
    }
    let summary = acq.summary("datagrams");
    rt.stop(Some(&mut acq.stats), &summary);
    Ok(())
}
