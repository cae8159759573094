//! The UDP receiver: decode, check, unwrap time, publish without ever blocking.
//! Two wire formats: jAER's (the default) and AEStream's SPIF (`--format spif`).

use anyhow::{Context, Result, bail};
use evgest_formats::decode::{decode_events, decode_spif};
use evgest_formats::jaer::DatagramFormat;
use evgest_formats::sensor::Sensor;
use evgest_formats::sequence::{SequenceTracker, Verdict};
use evgest_formats::time::StreamClock;
use evgest_pipeline::ipc;
use evgest_pipeline::process::{IpcArgs, Shutdown, Watchdog, announce_ready, announce_stopping};
use evgest_pipeline::stats::StatsRecorder;
use evgest_pipeline::wire::{BatchHeader, Event, StageId, now_ns};
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// Which sender's datagrams arrive.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum WireFormat {
    /// jAER's AEUnicastOutput (sequence number, address + timestamp pairs); port 8991.
    Jaer,
    /// AEStream's `output udp` (SPIF words, optional timestamps, no header); port 3333.
    Spif,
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
    /// Accept datagrams only from these IP addresses (repeatable); others are dropped and counted.
    #[arg(long = "allow-sender", value_name = "IP")]
    pub allow_sender: Vec<IpAddr>,
    /// The camera: sets the address layout and the image size.
    #[arg(long, default_value = "davis240c")]
    pub sensor: Sensor,
    /// Kernel receive buffer to ask for, bytes (absorbs bursts while a batch is published).
    #[arg(long, default_value_t = 8 << 20, value_name = "BYTES")]
    pub recv_buffer: usize,
    #[command(flatten)]
    pub jaer: FormatArgs,
    #[command(flatten)]
    pub ipc: IpcArgs,
}

impl ListenArgs {
    /// The address to bind: the one given, or the format's usual loopback port.
    pub fn bind(&self) -> SocketAddr {
        self.bind.unwrap_or_else(|| {
            let port = match self.format {
                WireFormat::Jaer => evgest_formats::jaer::DEFAULT_PORT,
                WireFormat::Spif => evgest_formats::spif::DEFAULT_PORT,
            };
            SocketAddr::from(([127, 0, 0, 1], port))
        })
    }

    /// jAER's layout options mean nothing to a SPIF stream: refuse them by name.
    fn check(&self) -> Result<()> {
        let j = &self.jaer;
        if self.format == WireFormat::Spif
            && (j.no_sequence_number || j.timestamp_first || j.swap_bytes)
        {
            bail!(
                "--no-sequence-number, --timestamp-first and --swap-bytes describe jAER                  datagrams; SPIF (--format spif) has no such options: remove them"
            );
        }
        Ok(())
    }
}

// Counter indices (names: drop_* are data lost, skipped_* are words that carry no DVS event).
const DATAGRAMS: usize = 0;
const EVENTS: usize = 1;
const BATCHES: usize = 2;
const LOST: usize = 3;
const MALFORMED: usize = 4;
const FOREIGN: usize = 5;
const DUPLICATE: usize = 6;
const OUTSIDE: usize = 7;
const UNDELIVERED: usize = 8;
const NO_SUBSCRIBER: usize = 9;
const LOAN_FAILED: usize = 10;
const APS_IMU: usize = 11;
const EXTERNAL: usize = 12;
const EPOCHS: usize = 13;
const STREAM_RESTARTS: usize = 14;
const REORDERED: usize = 15;
const STALE: usize = 16;
const RECEIVE_TIMED: usize = 17;
const SOCKET_OVERFLOW: usize = 18;
const BAD_SEQUENCE: usize = 19;
const UNCONFIRMED_JUMP: usize = 20;
const SEQUENCE_JUMPS: usize = 21;
const RESYNCS: usize = 22;
const TIME_OUTLIERS: usize = 23;
const MIXED_BASE: usize = 24;
const TIME_JUMPS: usize = 25;
const COUNTERS: [&str; 26] = [
    "datagrams",
    "events",
    "batches",
    "drop_udp_lost",
    "drop_malformed",
    "drop_foreign_sender",
    "drop_duplicate",
    "drop_outside_sensor",
    "drop_ipc_undelivered",
    "drop_no_subscriber",
    "drop_loan_failed",
    "skipped_aps_imu",
    "skipped_external",
    "epochs",
    "stream_restarts",
    "reordered",
    "drop_stale",
    "events_receive_timed",
    "drop_socket_overflow",
    "drop_bad_sequence",
    "drop_unconfirmed_jump",
    "sequence_jumps_confirmed",
    "sequence_resyncs",
    "drop_time_outliers",
    "drop_mixed_time_base",
    "time_jumps_confirmed",
];
/// A SPIF batch closes at this many events (a full jAER datagram's worth)...
const SPIF_BATCH_EVENTS: usize = evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM;
/// ...or this long after its first datagram arrived: AEStream sends 32–128 events per
/// datagram, and a batch each would flood the framer's queue when a file streams in a burst.
const SPIF_LINGER: Duration = Duration::from_millis(1);
/// How long a receive waits before the loop checks for a signal and its stats.
const RECV_TIMEOUT: Duration = Duration::from_millis(20);

const T_DECODE: usize = 0;
const T_PUBLISH: usize = 1;
const T_CYCLE: usize = 2;
const TIMINGS: [&str; 3] = ["decode", "publish", "cycle"];

struct Acquire {
    sensor: Sensor,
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
    events: Vec<Event>,
    epoch_starts: Vec<usize>,
    stats: StatsRecorder,
    sender: ipc::Sender<[Event], BatchHeader>,
}

impl Acquire {
    fn datagram(&mut self, buf: &[u8], from: SocketAddr, recv_ns: u64) {
        self.stats.add(DATAGRAMS, 1);
        if !self.allow.is_empty() && !self.allow.contains(&from.ip()) {
            self.stats.add(FOREIGN, 1);
            return;
        }
        let t0 = Instant::now();
        if self.wire == WireFormat::Spif {
            return self.spif_datagram(buf, recv_ns, t0);
        }
        let datagram = match self.format.decode(buf) {
            Ok(d) => d,
            Err(_) => {
                self.stats.add(MALFORMED, 1);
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
            self.stats.add(UNCONFIRMED_JUMP, 1);
        }
        match verdict {
            Verdict::InOrder { lost } => {
                self.stats.add(LOST, lost);
                self.lost_pending += lost;
            }
            Verdict::Reordered => {
                // It was counted lost when the gap appeared; it arrived after all.
                self.stats.sub(LOST, 1);
                self.stats.add(REORDERED, 1);
            }
            Verdict::Restart => self.stats.add(STREAM_RESTARTS, 1),
            Verdict::Resync => self.stats.add(RESYNCS, 1),
            Verdict::Duplicate => return self.stats.add(DUPLICATE, 1),
            Verdict::Stale => return self.stats.add(STALE, 1),
            Verdict::Invalid => return self.stats.add(BAD_SEQUENCE, 1),
            Verdict::Jump => {
                self.held.clear();
                self.held.extend_from_slice(buf);
                self.held_recv_ns = recv_ns;
                return;
            }
            Verdict::JumpConfirmed { .. } => {
                self.stats.add(SEQUENCE_JUMPS, 1);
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
        self.stats.add(OUTSIDE, skipped.outside);
        self.stats.add(APS_IMU, skipped.aps_imu);
        self.stats.add(EXTERNAL, skipped.external);
        self.stats.add(EPOCHS, self.epoch_starts.len() as u64);
        self.count_clock();
        self.stats.time(T_DECODE, t0.elapsed());
        self.publish_epochs(seq, recv_ns, epoch_before);
    }

    /// Brings the clock's own counts (outliers, mixed time bases, confirmed jumps) into
    /// the stats.
    fn count_clock(&mut self) {
        for (counter, value) in [
            (TIME_OUTLIERS, self.time.outliers()),
            (MIXED_BASE, self.time.mixed_base()),
            (TIME_JUMPS, self.time.confirmed_jumps()),
        ] {
            let counted = self.stats.get(counter);
            self.stats.add(counter, value.saturating_sub(counted));
        }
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
                self.stats.add(MALFORMED, 1);
                return;
            }
        };
        self.stats.add(OUTSIDE, decoded.outside);
        self.stats.add(RECEIVE_TIMED, decoded.receive_timed);
        self.count_clock();
        self.stats.time(T_DECODE, t0.elapsed());
    }

    /// Publishes the SPIF events gathered so far.
    fn flush_spif(&mut self) {
        self.stats.add(EPOCHS, self.epoch_starts.len() as u64);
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
            self.stats.add(NO_SUBSCRIBER, n);
            return;
        }
        let mut sample = match self.sender.publisher.loan_slice_uninit(range.len()) {
            Ok(s) => s,
            Err(_) => {
                self.stats.add(LOAN_FAILED, n);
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
                self.stats.add(UNDELIVERED, missed * n);
            }
            Err(_) => self.stats.add(UNDELIVERED, n),
        }
        self.sender.notify();
        self.batch_seq += 1;
        self.stats.add(BATCHES, 1);
        self.stats.add(EVENTS, n);
        self.stats.time(T_PUBLISH, t0.elapsed());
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

pub fn run(args: ListenArgs) -> Result<()> {
    args.check()?;
    let bind = args.bind();
    if !bind.ip().is_loopback() && args.allow_sender.is_empty() {
        eprintln!(
            "evgest-acquire: warning: listening on {bind} accepts datagrams from the network; \
             restrict senders with --allow-sender"
        );
    }
    let shutdown = Shutdown::install()?;
    let socket = open_socket(&args)?;
    let names = args.ipc.names();
    let node = ipc::node("evgest-acquire").map_err(anyhow::Error::msg)?;
    let sender = ipc::events_sender(&node, &names).map_err(anyhow::Error::msg)?;
    let outputs = ipc::StageOutputs::open(&node, &names).map_err(anyhow::Error::msg)?;
    let mut acq = Acquire {
        sensor: args.sensor,
        wire: args.format,
        format: args.jaer.format(),
        allow: args.allow_sender.clone(),
        sequence: SequenceTracker::default(),
        held: Vec::new(),
        held_recv_ns: 0,
        time: StreamClock::default(),
        stream_id: evgest_pipeline::wire::new_stream_id(),
        batch_seq: 0,
        lost_pending: 0,
        batch_epoch: 0,
        batch_recv_ns: 0,
        events: Vec::with_capacity(evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM),
        epoch_starts: Vec::new(),
        stats: StatsRecorder::new(
            StageId::ACQUIRE,
            "acquire",
            &COUNTERS,
            &TIMINGS,
            (EVENTS, BATCHES),
            args.ipc.stats_interval(),
        ),
        sender,
    };
    announce_ready(
        "evgest-acquire",
        &format!(
            "udp {} ({:?}) → {}, sensor {}",
            socket.local_addr()?,
            args.format,
            names.events(),
            args.sensor
        ),
    );
    let mut buf = vec![0u8; 65_536];
    let mut watchdog = Watchdog::from_env();
    let kernel_drops = crate::kernel_drops::KernelDrops::new(&socket);
    let mut kernel_drops_due = Instant::now();
    while !shutdown.requested() {
        watchdog.tick();
        if kernel_drops_due.elapsed() >= args.ipc.stats_interval() {
            kernel_drops_due = Instant::now();
            if let Some(n) = kernel_drops.read() {
                let counted = acq.stats.get(SOCKET_OVERFLOW);
                acq.stats.add(SOCKET_OVERFLOW, n.saturating_sub(counted));
            }
        }
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => {
                let t0 = Instant::now();
                acq.datagram(&buf[..n], from, now_ns());
                if acq.wire == WireFormat::Spif {
                    // Datagrams arriving within SPIF_LINGER of the first join its batch.
                    while acq.events.len() < SPIF_BATCH_EVENTS {
                        let Some(left) = SPIF_LINGER
                            .checked_sub(t0.elapsed())
                            .filter(|d| !d.is_zero())
                        else {
                            break;
                        };
                        socket.set_read_timeout(Some(left))?;
                        let Ok((n, from)) = socket.recv_from(&mut buf) else {
                            break;
                        };
                        acq.datagram(&buf[..n], from, now_ns());
                    }
                    socket.set_read_timeout(Some(RECV_TIMEOUT))?;
                    acq.flush_spif();
                }
                acq.stats.time(T_CYCLE, t0.elapsed());
                // acquire's lag is its own processing time: data is "now" when it arrives.
                outputs.cycle(&mut acq.stats, 0, t0.elapsed().as_micros() as i64);
                continue;
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => bail!("receiving from UDP {bind}: {e}"),
        }
        outputs.stats_if_due(&mut acq.stats, 0, 0);
    }
    announce_stopping();
    eprintln!(
        "evgest-acquire: stopping: {} datagrams, {} events, {} lost, {} malformed",
        acq.stats.get(DATAGRAMS),
        acq.stats.get(EVENTS),
        acq.stats.get(LOST),
        acq.stats.get(MALFORMED)
    );
    Ok(())
}
