//! The bridge's loop: classifications from iceoryx2 → JSON samples on Zenoh, a status
//! sample once a second, stats like every stage; with `--ros2-events`, the camera's event
//! batches as ROS 2 event packets.

use crate::keys::Keys;
use crate::ros2::{self, Ros, RosArgs};
use crate::session::{self, ZenohArgs, zenoh_error};
use anyhow::{Context, Result};
use evgest_pipeline::cell::CellArgs;
use evgest_pipeline::gaps::SequenceGaps;
use evgest_pipeline::ipc;
use evgest_pipeline::runtime::{Cycle, IpcArgs, Stage, StageRuntime, lag_us};
use evgest_pipeline::stats::StatsRecorder;
use evgest_robot::derive::{Derive, RawOnly, Validating};
use evgest_robot::payload::{
    ClassificationMsg, Drops, LastSeen, Published, STATUS_SCHEMA, StatusMsg, ValidationCounts,
};
use evgest_wire::{BatchHeader, Classification, Event, RobotHeader, RobotKind, StageId, now_ns};
use serde::Serialize;
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

#[derive(clap::Parser, Clone, Debug)]
#[command(name = "evgest-bridge", version, about)]
// A plain comment: clap would show a doc comment as the stage's --help text. The field
// docs are --help text for a terminal ("[validation]", "<cell>"), not rustdoc markup.
#[allow(
    missing_docs,
    rustdoc::broken_intra_doc_links,
    rustdoc::invalid_html_tags
)]
pub struct Args {
    /// The work cell this pipeline watches: one Zenoh key chunk (no / * $ ? #).
    #[arg(long, default_value = "cell1", value_name = "NAME")]
    pub cell: String,
    /// The first chunks of every key: <prefix>/<cell>/{classification,action,next,status}.
    #[arg(long, default_value = "evgest", value_name = "PREFIX")]
    pub key_prefix: String,
    /// Publish validated actions on `action`; without a [validation] section in --config,
    /// with the defaults (smoothing 3, min_confidence 0.6, min_dwell_ms 100).
    #[arg(long)]
    pub validate: bool,
    /// An assembly plan file (.toml or .json) whose next step is published on `next`;
    /// needs validation (--validate or the config's [validation]).
    #[arg(long, value_name = "FILE")]
    pub plan: Option<PathBuf>,
    /// How often the status sample goes out, in ms.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub status_interval_ms: u64,
    #[command(flatten)]
    pub(crate) zenoh: ZenohArgs,
    #[command(flatten)]
    pub(crate) ros: RosArgs,
    #[command(flatten)]
    pub(crate) ipc: IpcArgs,
    /// The cell file: its [bridge] and [cell] sections, and the robot side (a [validation]
    /// section publishes validated actions on `action`, a plan the expected next step on
    /// `next`).
    #[command(flatten)]
    pub cell_file: CellArgs,
}

evgest_pipeline::declare_stats! {
    /// The bridge's counters, in wire order.
    enum Count {
        Received = "classifications",
        Published = "published",
        PubClassification = "published_classification",
        PubAction = "published_action",
        PubNext = "published_next",
        PubStatus = "published_status",
        DropPut = "drop_zenoh_put",
        /// ROS 2 samples put (`--ros2`), all topics.
        PubRos2 = "published_ros2",
        /// Event batches put as EventPacket (`--ros2-events`).
        PubRos2Events = "published_ros2_events",
        DropRos2 = "drop_ros2_put",
        /// ROS 2 topics whose last subscriber went away (not a loss: no one listens).
        Ros2Lost = "ros2_subscribers_lost",
        /// Samples another Zenoh participant put on this cell's keys that reached the
        /// bridge: none while access control is on (it drops them where they enter).
        RemotePuts = "remote_puts",
        /// Derived samples a recorder (the monitor's `--record`/`--foxglove`) did not get.
        DropRecorder = "drop_recorder_queue",
        DropGaps = "drop_ipc_gaps",
        /// Published raw but not validated: another model than the one followed (A/B).
        OtherModel = "not_validated_other_model",
        /// Validated with parameters tuned for another stride (validation.stride).
        OtherStride = "validated_at_other_stride",
        /// The stream started over (time went back, a new segment): validation and plan too.
        Restarts = "validation_restarts",
    }
}

evgest_pipeline::declare_stats! {
    /// The bridge's timed steps (and `cycle`).
    enum Step {
        Read = "read_queue",
        Encode = "encode",
        Put = "put",
    }
}

/// One Zenoh publisher per key, counting what it puts and what fails.
struct Out<'a> {
    classification: Publisher<'a>,
    action: Publisher<'a>,
    next: Publisher<'a>,
    status: Publisher<'a>,
}

/// Serialises and puts one payload; counts it as published or as a drop. Returns the
/// JSON (shared with the put, for the ROS 2 and recorder copies), `None` when it could not
/// be encoded.
fn put(
    publisher: &Publisher<'_>,
    payload: &impl Serialize,
    stats: &mut StatsRecorder,
    counter: Count,
) -> Option<ZBytes> {
    let t0 = Instant::now();
    let json = match serde_json::to_vec(payload) {
        Ok(j) => ZBytes::from(j),
        Err(e) => {
            // Cannot happen for these types (no maps with non-string keys); counted anyway.
            eprintln!("evgest-bridge: encoding a payload failed: {e}");
            stats.add(Count::DropPut, 1);
            return None;
        }
    };
    stats.time(Step::Encode, t0.elapsed());
    let t0 = Instant::now();
    // A ZBytes clone shares the buffer.
    match publisher.put(json.clone()).wait() {
        Ok(()) => {
            stats.add(counter, 1);
            stats.add(Count::Published, 1);
        }
        Err(e) => {
            if stats.get(Count::DropPut) == 0 {
                eprintln!(
                    "evgest-bridge: Zenoh put on '{}' failed (counted as drop_zenoh_put): {e}",
                    publisher.key_expr()
                );
            }
            stats.add(Count::DropPut, 1);
        }
    }
    stats.time(Step::Put, t0.elapsed());
    Some(json)
}

/// Counts classifications missing from each classifier's sequence (per model).
#[derive(Default)]
struct Gaps {
    models: HashMap<String, SequenceGaps>,
}

impl Gaps {
    /// Returns how many are missing before `c`; a sequence that starts over (a restarted
    /// classifier) is no loss.
    fn push(&mut self, c: &Classification) -> u64 {
        let model = c.model.as_str();
        match self.models.get_mut(model) {
            Some(g) => g.push(c.seq),
            None => self
                .models
                .entry(model.to_string())
                .or_default()
                .push(c.seq),
        }
    }
}

/// The counter a ROS 2 put goes to.
fn ros_count(ok: bool) -> Count {
    if ok { Count::PubRos2 } else { Count::DropRos2 }
}

/// Validation and plan from `--config`, `--validate` and `--plan` (the flags add to the file).
fn derive(args: &Args, keys: &Keys) -> Result<Box<dyn Derive>> {
    let file = match &args.cell_file.config {
        Some(path) => evgest_robot::config::Config::from_path(path)?,
        None => evgest_robot::config::Config::default(),
    };
    let plan = match &args.plan {
        Some(path) => Some(evgest_robot::plan::Plan::from_path(path)?),
        None => None,
    };
    let config = file.with_flags(args.validate, plan)?;
    Ok(match config.validation {
        None => Box::new(RawOnly),
        Some(v) => Box::new(Validating::new(&keys.cell, v, config.plan)),
    })
}

/// What the robot side sees of this bridge, besides its samples.
struct Identity {
    cell: String,
    zid: String,
    mode: String,
    started: Instant,
    action_on: bool,
    next_on: bool,
}

struct Bridge<'s> {
    identity: Identity,
    session: &'s zenoh::Session,
    out: Out<'s>,
    ros: Option<Ros<'s>>,
    recorder: ipc::Sender<[u8], RobotHeader>,
    derive: Box<dyn Derive>,
    status_every: Duration,
    last_status: Instant,
    status_seq: u64,
    gaps: Gaps,
    last_seen: Option<Classification>,
    stats: StatsRecorder,
    /// Puts on the cell's keys from other participants (see [`Count::RemotePuts`]).
    remote_puts:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    remote_puts_said: bool,
    /// In client mode: the routers it connects to, and whether one was up at the last look.
    routers: Option<(Vec<String>, bool)>,
}

impl Bridge<'_> {
    /// Counts the remote puts that reached the bridge, saying the first; says when the
    /// router comes and goes.
    fn watch_session(&mut self) {
        while let Ok(Some(s)) = self.remote_puts.try_recv() {
            self.stats.add(Count::RemotePuts, 1);
            if !std::mem::replace(&mut self.remote_puts_said, true) {
                eprintln!(
                    "evgest-bridge: warning: another participant put on '{}' (counted as \
                     remote_puts): robots subscribed here may take it for the bridge's; turn \
                     access control on (leave out --no-access-control)",
                    s.key_expr()
                );
            }
        }
        if let Some((endpoints, up)) = &mut self.routers {
            let now_up = self.session.info().routers_zid().wait().count() > 0;
            if now_up != *up {
                *up = now_up;
                eprintln!(
                    "evgest-bridge: {} the Zenoh router at {}",
                    if now_up {
                        "connected to"
                    } else {
                        "no longer connected to; trying again,"
                    },
                    endpoints.join(", ")
                );
            }
        }
    }

    fn status(&self, state: &'static str) -> StatusMsg {
        let (id, stats, now) = (&self.identity, &self.stats, now_ns());
        StatusMsg {
            schema: STATUS_SCHEMA,
            cell: id.cell.clone(),
            state,
            seq: self.status_seq,
            pid: std::process::id(),
            zid: id.zid.clone(),
            mode: id.mode.clone(),
            uptime_ms: id.started.elapsed().as_millis() as u64,
            peers: self.session.info().peers_zid().wait().count(),
            routers: self.session.info().routers_zid().wait().count(),
            received: stats.get(Count::Received),
            published: Published {
                classification: stats.get(Count::PubClassification),
                action: stats.get(Count::PubAction),
                next: stats.get(Count::PubNext),
                status: stats.get(Count::PubStatus),
            },
            drops: Drops {
                zenoh_put: stats.get(Count::DropPut),
                ipc_gaps: stats.get(Count::DropGaps),
            },
            action_enabled: id.action_on,
            next_enabled: id.next_on,
            validation: id.action_on.then(|| ValidationCounts {
                not_validated_other_model: stats.get(Count::OtherModel),
                validated_at_other_stride: stats.get(Count::OtherStride),
            }),
            last_classification: self.last_seen.as_ref().map(|c| LastSeen {
                seq: c.seq,
                model: c.model.as_str().to_string(),
                label: c.label_name().to_string(),
                age_ms: now.saturating_sub(c.produced_ns) / 1_000_000,
            }),
            published_ns: now,
        }
    }

    fn put_status(&mut self, state: &'static str) {
        let s = self.status(state);
        self.status_seq += 1;
        let json = put(&self.out.status, &s, &mut self.stats, Count::PubStatus);
        self.copies(RobotKind::STATUS, 0, json);
    }

    /// The ROS 2 and recorder copies of a derived payload (action, next, status).
    fn copies(&mut self, kind: RobotKind, t_us: i64, json: Option<ZBytes>) {
        let Some(json) = json else { return };
        let json = json.to_bytes();
        let now = now_ns();
        if let Some(ros) = &mut self.ros {
            self.stats.add(ros_count(ros.json(kind, &json, now)), 1);
        }
        let header = RobotHeader {
            kind,
            _reserved: 0,
            cell: evgest_wire::Name::new(&self.identity.cell),
            t_us,
            published_ns: now,
        };
        let missed = self.recorder.send_bytes(header, &json);
        self.stats.add(Count::DropRecorder, missed as u64);
    }

    fn classification(&mut self, c: Classification) {
        self.stats.add(Count::Received, 1);
        self.stats.add(Count::DropGaps, self.gaps.push(&c));
        let msg = ClassificationMsg::new(&self.identity.cell, &c, now_ns());
        put(
            &self.out.classification,
            &msg,
            &mut self.stats,
            Count::PubClassification,
        );
        if let Some(ros) = &mut self.ros {
            self.stats
                .add(ros_count(ros.classification(&c, now_ns())), 1);
        }
        let derived = self.derive.push(&c, now_ns());
        for notice in &derived.notices {
            eprintln!("evgest-bridge: {notice}");
        }
        self.stats
            .add(Count::OtherModel, derived.other_model as u64);
        self.stats
            .add(Count::OtherStride, derived.other_stride as u64);
        self.stats.add(Count::Restarts, derived.restarted as u64);
        if let Some(a) = derived.action {
            let json = put(&self.out.action, &a, &mut self.stats, Count::PubAction);
            self.copies(RobotKind::ACTION, c.t_end, json);
        }
        if let Some(n) = derived.next {
            let json = put(&self.out.next, &n, &mut self.stats, Count::PubNext);
            self.copies(RobotKind::NEXT, c.t_end, json);
        }
        self.last_seen = Some(c);
    }
}

/// What the bridge reads: classifications, and the camera's events with `--ros2-events`.
pub struct Inputs {
    classifications: ipc::Receiver<Classification, ()>,
    events: Option<ipc::Receiver<[Event], BatchHeader>>,
}

impl Stage for Bridge<'_> {
    type Inputs = Inputs;
    type Error = anyhow::Error;

    fn wake_on(input: &Self::Inputs) -> Vec<&ipc::Listener> {
        std::iter::once(&input.classifications.listener)
            .chain(input.events.as_ref().map(|e| &e.listener))
            .collect()
    }

    fn cycle(&mut self, input: &Self::Inputs) -> Result<Cycle> {
        let mut backlog = 0u32;
        loop {
            let t0 = Instant::now();
            let Some(sample) = input.classifications.receive()? else {
                break;
            };
            let c: Classification = *sample.payload();
            drop(sample);
            self.stats.time(Step::Read, t0.elapsed());
            backlog += 1;
            self.classification(c);
        }
        // Events after every waiting classification: they never delay one.
        if let (Some(events), Some(ros)) = (&input.events, &mut self.ros) {
            while let Some(sample) = events.receive()? {
                if ros.events(sample.user_header(), sample.payload(), now_ns()) {
                    self.stats.add(Count::PubRos2Events, 1);
                } else {
                    self.stats.add(Count::DropRos2, 1);
                }
            }
        }
        if self.last_status.elapsed() >= self.status_every {
            self.last_status = Instant::now();
            self.watch_session();
            self.put_status("running");
            if let Some(ros) = &mut self.ros {
                self.stats.add(Count::Ros2Lost, ros.lost_subscribers());
            }
        }
        let lag = self.last_seen.as_ref().map_or(0, |c| lag_us(c.produced_ns));
        Ok(Cycle {
            backlog,
            lag_us: lag,
        })
    }

    fn stats(&mut self) -> Option<&mut StatsRecorder> {
        Some(&mut self.stats)
    }

    fn stop(&mut self) -> Result<String> {
        self.put_status("stopping");
        Ok(format!(
            "{} classifications received, {} samples published, {} put failures, {} missing \
             from the sequence",
            self.stats.get(Count::Received),
            self.stats.get(Count::Published),
            self.stats.get(Count::DropPut),
            self.stats.get(Count::DropGaps)
        ))
    }
}

/// Everything the bridge can refuse in its settings, checked before anything is opened
/// (and by `--check-config`).
pub fn check(args: &Args) -> Result<()> {
    let keys = Keys::new(&args.key_prefix, &args.cell)?;
    session::build(&args.zenoh, &scope(args, &keys)?)?;
    derive(args, &keys)?;
    Ok(())
}

/// How often a client looks for its router again.
const ROUTER_RETRY: Duration = Duration::from_millis(500);

/// Opens the session. A client cannot open without its router: it waits for one, saying
/// so once, and says it is ready meanwhile (so a cell's other stages start); `None` when
/// a stop was asked for first.
fn open_session(rt: &mut StageRuntime, built: &session::Built) -> Result<Option<zenoh::Session>> {
    let mut said = false;
    loop {
        match zenoh::open(built.config.clone()).wait() {
            Ok(s) => {
                if said {
                    eprintln!(
                        "evgest-bridge: connected to the Zenoh router at {}",
                        built.connect.join(", ")
                    );
                }
                return Ok(Some(s));
            }
            Err(e) if built.mode == "client" => {
                if !std::mem::replace(&mut said, true) {
                    eprintln!(
                        "evgest-bridge: no Zenoh router at {} yet ({e}); trying again every \
                         {} ms (start it: `ros2 run rmw_zenoh_cpp rmw_zenohd`, or name \
                         another with --connect)",
                        built.connect.join(", "),
                        ROUTER_RETRY.as_millis()
                    );
                    rt.ready(&format!(
                        "waiting for the Zenoh router at {}",
                        built.connect.join(", ")
                    ));
                }
                if !rt.running() {
                    return Ok(None);
                }
                std::thread::sleep(ROUTER_RETRY);
            }
            Err(e) => {
                return Err(zenoh_error(e)).with_context(|| {
                    format!("opening the Zenoh session (listen {:?})", built.listen)
                });
            }
        }
    }
}

/// The bridge's keys and ROS 2 domain, as the session's security needs them.
fn scope(args: &Args, keys: &Keys) -> Result<session::Scope> {
    let ros_domain = args
        .ros
        .ros2
        .then(|| {
            ros2::domain_id(
                args.ros.ros_domain_id,
                std::env::var("ROS_DOMAIN_ID").ok().as_deref(),
            )
        })
        .transpose()?;
    Ok(session::Scope {
        cell_keys: format!("{}/{}", args.key_prefix, keys.cell),
        ros_domain,
    })
}

pub fn run(args: Args) -> Result<()> {
    // Everything that can be refused is checked before anything is opened.
    let keys = Keys::new(&args.key_prefix, &args.cell)?;
    let cx = scope(&args, &keys)?;
    let built = session::build(&args.zenoh, &cx)?;
    let derive = derive(&args, &keys)?;
    let ros_node = args
        .ros
        .ros2
        .then(|| ros2::node(&args.ros, &args.key_prefix, &keys.cell))
        .transpose()?;
    let mut rt = StageRuntime::open("evgest-bridge", &args.ipc)?;
    let names = rt.names().clone();
    let input = Inputs {
        classifications: ipc::classifications_receiver(rt.node(), &names)?,
        events: args
            .ros
            .ros2_events
            .then(|| ipc::events_receiver(rt.node(), &names))
            .transpose()?,
    };
    let recorder = ipc::robot_sender(rt.node(), &names)?;
    for w in &built.warnings {
        eprintln!("evgest-bridge: warning: {w}");
    }
    let Some(session) = open_session(&mut rt, &built)? else {
        return Ok(());
    };
    let declare = |key: &str, priority: Priority| {
        session
            .declare_publisher(key.to_string())
            .encoding(Encoding::APPLICATION_JSON)
            // Never block the loop on a slow or vanished subscriber.
            .congestion_control(CongestionControl::Drop)
            .priority(priority)
            .express(true)
            .wait()
            .map_err(zenoh_error)
            .with_context(|| format!("declaring the Zenoh publisher on '{key}'"))
    };
    let out = Out {
        classification: declare(&keys.classification, Priority::Data)?,
        action: declare(&keys.action, Priority::InteractiveHigh)?,
        next: declare(&keys.next, Priority::InteractiveHigh)?,
        status: declare(&keys.status, Priority::DataLow)?,
    };
    // Present while the bridge runs: a robot sees it vanish when the bridge dies.
    let _alive = session
        .liveliness()
        .declare_token(keys.alive.clone())
        .wait()
        .map_err(zenoh_error)
        .with_context(|| format!("declaring the liveliness token '{}'", keys.alive))?;
    let ros = ros_node
        .map(|node| {
            let events = args.ros.ros2_events.then_some(args.ros.ros_events_encoding);
            Ros::declare(&session, node, &args.ros.ros_frame_id, events)
        })
        .transpose()?;
    let zid = session.zid().to_string();
    let remote_puts = session
        .declare_subscriber(format!("{}/**", cx.cell_keys))
        .allowed_origin(zenoh::sample::Locality::Remote)
        .with(zenoh::handlers::FifoChannel::new(64))
        .wait()
        .map_err(zenoh_error)
        .context("subscribing to the cell's keys (to count remote puts)")?;
    let routers = (built.mode == "client").then(|| (built.connect.clone(), true));
    let (action_on, next_on) = derive.publishes();
    let status_every = Duration::from_millis(args.status_interval_ms.max(10));
    let ready = format!(
        "{} → zenoh {}/{}/{{classification,action,next,status}}, {} mode, listen {:?}, \
         connect {:?}, multicast scouting {}, {}, action {}, next {}, zid {zid}{}",
        names.classifications(),
        args.key_prefix,
        keys.cell,
        built.mode,
        built.listen,
        built.connect,
        if built.multicast_scouting {
            "on"
        } else {
            "off"
        },
        built.security,
        if action_on { "on" } else { "off" },
        if next_on { "on" } else { "off" },
        ros.as_ref()
            .map_or(String::new(), |r| format!("; {}", r.describe())),
    );
    let mut bridge = Bridge {
        identity: Identity {
            cell: keys.cell.clone(),
            zid,
            mode: built.mode.clone(),
            started: Instant::now(),
            action_on,
            next_on,
        },
        session: &session,
        out,
        ros,
        recorder,
        derive,
        status_every,
        last_status: Instant::now() - status_every,
        status_seq: 0,
        gaps: Gaps::default(),
        last_seen: None,
        remote_puts,
        remote_puts_said: false,
        routers,
        stats: StatsRecorder::new::<Count, Step>(
            StageId::BRIDGE,
            &keys.cell,
            (Count::Received, Count::PubClassification),
            args.ipc.stats_interval(),
        ),
    };
    rt.run(&mut bridge, &input, &ready)?;
    drop(bridge);
    session
        .close()
        .wait()
        .map_err(zenoh_error)
        .context("closing the Zenoh session")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use evgest_robot::payload::fixture::classification;

    #[test]
    fn gaps_are_counted_per_model_and_restarts_are_no_loss() {
        let mut g = Gaps::default();
        assert_eq!(g.push(&classification(0, 0, 0.9)), 0);
        assert_eq!(g.push(&classification(1, 0, 0.9)), 0);
        assert_eq!(g.push(&classification(4, 0, 0.9)), 2);
        // The classifier restarted: its sequence starts over.
        assert_eq!(g.push(&classification(0, 0, 0.9)), 0);
        let mut other = classification(9, 0, 0.9);
        other.model = evgest_wire::Name::new("other-model");
        assert_eq!(g.push(&other), 0);
        assert_eq!(g.push(&classification(1, 0, 0.9)), 0);
    }
}
