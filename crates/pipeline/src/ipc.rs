//! Service names, QoS and the publisher/subscriber pairs every stage uses.
//!
//! Each data stream is an iceoryx2 publish-subscribe service paired with an event service of
//! the same name: the sender notifies after each send so receivers sleep in a WaitSet instead
//! of polling. Every service is opened with the same settings from here, so processes agree:
//! no safe overflow and `DiscardData`, so a full or dead subscriber never blocks a publisher;
//! what was not delivered is counted by the sender (iceoryx2 keeps no drop counters).

use evgest_wire::{
    BatchHeader, Classification, Event, Frame, RobotHeader, StageStats, TraceRecord,
};
use iceoryx2::port::listener::Listener as IceoryxListener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::error::Error;
use std::fmt::Debug;

/// The iceoryx2 service variant evgest uses: inter-process shared memory.
pub type Service = ipc::Service;
/// What a WaitSet waits on: the event half of a stream.
pub type Listener = IceoryxListener<ipc::Service>;

/// A WaitSet that leaves signals to the process (see [`crate::runtime::Shutdown`]).
pub fn waitset() -> Result<WaitSet<ipc::Service>, IpcError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(IpcError::WaitSet)
}

/// Consumes a listener's pending wake-ups (the samples themselves are read with
/// [`Receiver::receive`]).
pub fn clear_wakeups(listener: &Listener) {
    let _ = listener.try_wait(|_| {});
}

/// The default prefix of every service name ("evgest/events", ...).
pub const DEFAULT_PREFIX: &str = "evgest";
/// Frames kept as history so a newly started classifier has a full window at once.
pub const FRAME_HISTORY: usize = 15;

/// An iceoryx2 error with what evgest was doing and the service it concerns; the error
/// of iceoryx2 is kept as the source.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// iceoryx2 refused a node or service name.
    #[error("'{name}' is not a valid iceoryx2 name (check --ipc-prefix)")]
    Name {
        /// The name refused.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: Box<dyn Error + Send + Sync>,
    },
    /// The iceoryx2 folder named for this process is not a path iceoryx2 takes.
    #[error(
        "the iceoryx2 folder '{root}' (--ipc-root, the cell file's ipc_root or \
         {IPC_ROOT_ENV}) is not a path iceoryx2 takes ({why}): name a folder of at most 255 \
         bytes, the same for every stage of the pipeline"
    )]
    Root {
        /// The folder as given.
        root: String,
        /// iceoryx2's reason.
        why: String,
    },
    /// The process's iceoryx2 node could not be created.
    #[error("creating the iceoryx2 node (is /dev/shm writable and not full?)")]
    Node(#[source] iceoryx2::node::NodeCreationFailure),
    /// A stream's service (pub-sub or event) could neither be opened nor created.
    #[error(
        "opening the shared-memory service '{service}' (another evgest of a different \
         version may hold it: stop that one, or use another --ipc-prefix)"
    )]
    Open {
        /// The service's name (`NAME (event)` for the event service).
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Box<dyn Error + Send + Sync>,
    },
    /// A port of a service could not be created.
    #[error(
        "creating the {port} on '{service}' (every port of the service may be taken: \
         stop a stage or tool that uses it, or use another --ipc-prefix)"
    )]
    Port {
        /// Which port: `publisher`, `subscriber`, `notifier` or `listener`.
        port: &'static str,
        /// The service's name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Box<dyn Error + Send + Sync>,
    },
    /// The WaitSet could not be created.
    #[error("creating the WaitSet")]
    WaitSet(#[source] iceoryx2::waitset::WaitSetCreateError),
    /// An input's listener could not be attached to the WaitSet.
    #[error("attaching an input to the WaitSet")]
    Attach(#[source] iceoryx2::waitset::WaitSetAttachmentError),
    /// Waiting in the WaitSet failed.
    #[error("waiting for input")]
    Wait(#[source] iceoryx2::waitset::WaitSetRunError),
    /// A subscriber could not take its next sample.
    #[error("receiving from '{service}'")]
    Receive {
        /// The stream's service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: iceoryx2::port::ReceiveError,
    },
}

fn port_error(
    port: &'static str,
    service: &str,
    source: impl Error + Send + Sync + 'static,
) -> IpcError {
    IpcError::Port {
        port,
        service: service.to_string(),
        source: Box::new(source),
    }
}

/// The names of the six streams under one prefix; a prefix separates pipelines on one host.
#[derive(Clone, Debug)]
pub struct Names {
    prefix: String,
}

impl Names {
    /// The names under `prefix` (trailing `/`s dropped).
    pub fn new(prefix: &str) -> Names {
        Names {
            prefix: prefix.trim_end_matches('/').to_string(),
        }
    }
    /// `PREFIX/events`: event batches, a [`BatchHeader`] and its [`Event`]s.
    pub fn events(&self) -> String {
        format!("{}/events", self.prefix)
    }
    /// `PREFIX/frames`: [`Frame`]s.
    pub fn frames(&self) -> String {
        format!("{}/frames", self.prefix)
    }
    /// `PREFIX/classifications`: [`Classification`]s.
    pub fn classifications(&self) -> String {
        format!("{}/classifications", self.prefix)
    }
    /// `PREFIX/stats`: every stage's [`StageStats`].
    pub fn stats(&self) -> String {
        format!("{}/stats", self.prefix)
    }
    /// `PREFIX/trace`: every stage's [`TraceRecord`]s.
    pub fn trace(&self) -> String {
        format!("{}/trace", self.prefix)
    }
    /// `PREFIX/robot`: what bridges told robots, a [`RobotHeader`] and its JSON bytes.
    pub fn robot(&self) -> String {
        format!("{}/robot", self.prefix)
    }
}

/// Queue sizes of one stream.
#[derive(Clone, Copy, Debug)]
pub struct Qos {
    /// The latest samples a subscriber that connects later is given (0: none).
    pub history: usize,
    /// Samples a subscriber's queue holds unread (at least `history`); a sample that
    /// finds the queue full is not delivered to that subscriber.
    pub buffer: usize,
    /// Most publishers the service admits.
    pub max_publishers: usize,
    /// Most subscribers the service admits.
    pub max_subscribers: usize,
}

/// Events: deep buffers, since acquire must never wait; no history (old events are useless).
/// 256 batches is 40 ms at 50 M events/s in full 7874-event datagrams: enough for a framer
/// descheduled on a busy 2-core host (64 lost 77 batches in 10 s there); chunks are
/// allocated as they are needed, so a slow stream never holds the worst case.
pub const EVENTS_QOS: Qos = Qos {
    history: 0,
    buffer: 256,
    max_publishers: 2,
    max_subscribers: 4,
};
/// Frames: a window of history for late classifiers, room for a classifier that falls behind.
pub const FRAMES_QOS: Qos = Qos {
    history: FRAME_HISTORY,
    buffer: 32,
    max_publishers: 2,
    max_subscribers: 8,
};
/// Classifications: small samples, several classifiers (A/B) and many listeners.
pub const CLASSIFICATIONS_QOS: Qos = Qos {
    history: 1,
    buffer: 64,
    max_publishers: 4,
    max_subscribers: 8,
};
/// Trace: a record per processing cycle of every stage; only sent while someone listens.
pub const TRACE_QOS: Qos = Qos {
    history: 0,
    buffer: 4096,
    max_publishers: 16,
    max_subscribers: 4,
};
/// Robot messages: what bridges told robots (validated actions, next steps, status), for
/// recorders; a few bridges (one per cell), few listeners.
pub const ROBOT_QOS: Qos = Qos {
    history: 0,
    buffer: 64,
    max_publishers: 8,
    max_subscribers: 4,
};
/// Stats: every stage publishes.
pub const STATS_QOS: Qos = Qos {
    history: 0,
    buffer: 64,
    max_publishers: 16,
    max_subscribers: 8,
};

/// The environment variable naming the folder where iceoryx2 keeps its node and service
/// files (default `/tmp/iceoryx2/`, shared by every user of the host). The units and
/// `evgest up` set it to a folder the cell's user owns, so a cell never depends on who
/// created `/tmp/iceoryx2` first.
pub const IPC_ROOT_ENV: &str = "EVGEST_IPC_ROOT";

static ROOT: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();

/// Names iceoryx2's folder for this process (a stage's `--ipc-root`, or `ipc_root` in its
/// cell file), before its first node; without it, [`IPC_ROOT_ENV`] or iceoryx2's default.
/// The first call wins.
pub fn set_root(root: &std::path::Path) {
    let _ = ROOT.set(root.to_path_buf());
}

/// iceoryx2's configuration for this process: the global one, with the root folder of
/// [`set_root`] or, else, [`IPC_ROOT_ENV`] when either is set. A folder iceoryx2 cannot
/// take is an error, not a fallback to its default: stages on different folders never see
/// each other.
pub fn config() -> Result<&'static Config, IpcError> {
    // The folder refused and why, as the error is made again for every caller.
    static CONFIG: std::sync::OnceLock<Result<Config, (String, String)>> =
        std::sync::OnceLock::new();
    let made = CONFIG.get_or_init(|| {
        let mut config = Config::global_config().clone();
        let root = ROOT
            .get()
            .map(|r| r.as_os_str().to_os_string())
            .or_else(|| std::env::var_os(IPC_ROOT_ENV));
        if let Some(root) = root.filter(|r| !r.is_empty()) {
            let mut root = root.to_string_lossy().into_owned();
            if !root.ends_with('/') {
                root.push('/');
            }
            match iceoryx2::prelude::Path::new(root.as_bytes()) {
                Ok(path) => config.global.set_root_path(&path),
                Err(e) => return Err((root, format!("{e:?}"))),
            }
        }
        Ok(config)
    });
    made.as_ref().map_err(|(root, why)| IpcError::Root {
        root: root.clone(),
        why: why.clone(),
    })
}

/// A node for this process. Dead nodes (from a crashed stage) are cleaned first, so their
/// stale shared memory never blocks this one.
pub fn node(name: &str) -> Result<Node<ipc::Service>, IpcError> {
    // iceoryx2 warns that it runs on its default config; only errors matter to an operator
    // (IOX2_LOG_LEVEL overrides).
    set_log_level_from_env_or(LogLevel::Error);
    let node_name = NodeName::new(name).map_err(|e| IpcError::Name {
        name: name.to_string(),
        source: Box::new(e),
    })?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(config()?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(IpcError::Node)?;
    node.try_cleanup_dead_nodes();
    Ok(node)
}

/// Removes the resources of nodes whose process died (a `kill -9`ed monitor or recorder):
/// their subscriber ports leave the services, so senders stop counting them as missing
/// every sample. Every stage calls it at each stats interval; returns the nodes removed.
pub fn sweep_dead_nodes() -> usize {
    let mut removed = 0;
    // Without a configuration there is no node of this process, and nothing to sweep.
    let Ok(config) = config() else { return 0 };
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state
            && view.try_remove_stale_resources().is_ok()
        {
            removed += 1;
        }
        CallbackProgression::Continue
    });
    removed
}

/// The processes whose nodes died without cleaning up (their shared memory is still
/// there). Every stage removes such nodes when it starts and at each sweep; this tells
/// whether any are left. A node without details (a process killed while its node was being
/// created or removed) holds no ports and cannot be cleaned by iceoryx2: it is not listed.
pub fn dead_node_pids() -> Vec<u32> {
    use iceoryx2::node::NodeView;
    let mut dead = Vec::new();
    let Ok(config) = config() else { return dead };
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state
            && view.details().is_some()
        {
            let pid = view.id().pid::<ipc::Service>();
            dead.push(pid.map_or(0, |p| p.value() as u32));
        }
        CallbackProgression::Continue
    });
    dead
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::Name {
        name: name.to_string(),
        source: Box::new(e),
    })
}

fn open_event(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<EventFactory<ipc::Service>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(32)
        .max_listeners(32)
        .open_or_create()
        .map_err(|e| IpcError::Open {
            service: format!("{name} (event)"),
            source: Box::new(e),
        })
}

/// The sending half of a stream: publisher, its service (to count subscribers) and notifier.
pub struct Sender<P: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend + 'static> {
    /// The iceoryx2 publisher, to loan and send samples with.
    pub publisher: Publisher<ipc::Service, P, H>,
    service: PubSubFactory<ipc::Service, P, H>,
    notifier: Notifier<ipc::Service>,
}

impl<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend> Sender<P, H> {
    /// Subscribers connected now.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Wakes the receivers after one or more sends.
    pub fn notify(&self) {
        let _ = self.notifier.notify();
    }

    /// How many subscribers a sample that reached `delivered` of them missed.
    pub fn undelivered(&self, delivered: usize) -> usize {
        self.subscribers().saturating_sub(delivered)
    }
}

/// The receiving half of a stream: subscriber and the listener a WaitSet waits on.
pub struct Receiver<P: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend + 'static> {
    /// The iceoryx2 subscriber the samples come from.
    pub subscriber: Subscriber<ipc::Service, P, H>,
    /// The listener the sender notifies after sending; what a WaitSet waits on.
    pub listener: Listener,
    /// The stream's service name, for errors.
    name: String,
}

impl<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend> Receiver<P, H> {
    /// Consumes pending wake-ups (the samples themselves are read with `receive`).
    pub fn clear_wakeups(&self) {
        clear_wakeups(&self.listener);
    }

    fn receive_error(&self, source: iceoryx2::port::ReceiveError) -> IpcError {
        IpcError::Receive {
            service: self.name.clone(),
            source,
        }
    }
}

impl<P: Debug + IceoryxSend, H: Debug + ZeroCopySend> Receiver<P, H> {
    /// The next queued sample, if any.
    pub fn receive(&self) -> Result<Option<Sample<ipc::Service, P, H>>, IpcError> {
        self.subscriber.receive().map_err(|e| self.receive_error(e))
    }
}

impl<P: Debug + ZeroCopySend, H: Debug + ZeroCopySend> Receiver<[P], H> {
    /// The next queued sample, if any.
    pub fn receive(&self) -> Result<Option<Sample<ipc::Service, [P], H>>, IpcError> {
        self.subscriber.receive().map_err(|e| self.receive_error(e))
    }
}

/// Opens one stream's pub-sub service with its QoS (the same in every process).
macro_rules! open_pubsub {
    ($node:expr, $name:expr, $payload:ty, $header:ty, $qos:expr) => {
        $node
            .service_builder(&service_name($name)?)
            .publish_subscribe::<$payload>()
            .user_header::<$header>()
            .enable_safe_overflow(false)
            .history_size($qos.history)
            .subscriber_max_buffer_size($qos.buffer.max($qos.history))
            .max_publishers($qos.max_publishers)
            .max_subscribers($qos.max_subscribers)
            .open_or_create()
            .map_err(|e| IpcError::Open {
                service: $name.to_string(),
                source: Box::new(e),
            })?
    };
}

/// Defines the two constructors of one stream, `pub fn $send(node, names) -> Sender` and
/// `pub fn $recv(node, names) -> Receiver`, opened with the stream's QoS. The invocations
/// below name both functions first, so `grep -n "events_sender"` finds where it is made.
macro_rules! stream {
    ($send:ident, $recv:ident, $names:ident, $payload:ty, $header:ty, $qos:expr, |$b:ident| $publisher:expr) => {
        #[doc = concat!("Opens the sending half of the `", stringify!($names), "` stream (publisher and notifier).")]
        pub fn $send(
            node: &Node<ipc::Service>,
            names: &Names,
        ) -> Result<Sender<$payload, $header>, IpcError> {
            let name = names.$names();
            let service = open_pubsub!(node, &name, $payload, $header, $qos);
            let $b = service
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::DiscardData);
            let publisher = $publisher
                .map_err(|e| port_error("publisher", &name, e))?;
            let notifier = open_event(node, &name)?
                .notifier_builder()
                .create()
                .map_err(|e| port_error("notifier", &name, e))?;
            Ok(Sender {
                publisher,
                service,
                notifier,
            })
        }

        #[doc = concat!("Opens the receiving half of the `", stringify!($names), "` stream (subscriber and listener).")]
        pub fn $recv(
            node: &Node<ipc::Service>,
            names: &Names,
        ) -> Result<Receiver<$payload, $header>, IpcError> {
            let name = names.$names();
            let service = open_pubsub!(node, &name, $payload, $header, $qos);
            let subscriber = service
                .subscriber_builder()
                .buffer_size($qos.buffer.max($qos.history))
                .create()
                .map_err(|e| port_error("subscriber", &name, e))?;
            let listener = open_event(node, &name)?
                .listener_builder()
                .create()
                .map_err(|e| port_error("listener", &name, e))?;
            Ok(Receiver {
                subscriber,
                listener,
                name,
            })
        }
    };
}

stream!(
    events_sender,
    events_receiver,
    events,
    [Event],
    BatchHeader,
    EVENTS_QOS,
    |b| b
        .initial_max_slice_len(evgest_formats::jaer::MAX_EVENTS_PER_DATAGRAM)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
);
stream!(
    frames_sender,
    frames_receiver,
    frames,
    Frame,
    (),
    FRAMES_QOS,
    |b| b.create()
);
stream!(
    classifications_sender,
    classifications_receiver,
    classifications,
    Classification,
    (),
    CLASSIFICATIONS_QOS,
    |b| b.create()
);
stream!(
    stats_sender,
    stats_receiver,
    stats,
    StageStats,
    (),
    STATS_QOS,
    |b| b.create()
);
stream!(
    trace_sender,
    trace_receiver,
    trace,
    TraceRecord,
    (),
    TRACE_QOS,
    |b| b.create()
);

stream!(
    robot_sender,
    robot_receiver,
    robot,
    [u8],
    RobotHeader,
    ROBOT_QOS,
    |b| b
        .initial_max_slice_len(4096)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
);

impl Sender<[u8], RobotHeader> {
    /// Sends one robot message when someone listens; returns the subscribers that missed it
    /// (full queue, or no shared memory for it) so the caller can count them.
    pub fn send_bytes(&self, header: RobotHeader, bytes: &[u8]) -> usize {
        let subscribers = self.subscribers();
        if subscribers == 0 {
            return 0;
        }
        let Ok(sample) = self.publisher.loan_slice_uninit(bytes.len()) else {
            return subscribers;
        };
        let mut sample = sample;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(bytes);
        let missed = match sample.send() {
            Ok(delivered) => self.undelivered(delivered),
            Err(_) => subscribers,
        };
        self.notify();
        missed
    }
}

/// How often a stage looks for dead nodes to remove.
pub const SWEEP_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// The statistics and trace outputs every stage has.
pub struct StageOutputs {
    /// The stage's [`StageStats`], one per stats interval.
    pub stats: Sender<StageStats, ()>,
    /// The stage's [`TraceRecord`]s, one per cycle while a recorder listens.
    pub trace: Sender<TraceRecord, ()>,
    swept: std::cell::Cell<std::time::Instant>,
}

impl StageOutputs {
    /// Opens both senders on `node`, under `names`.
    pub fn open(node: &Node<ipc::Service>, names: &Names) -> Result<StageOutputs, IpcError> {
        Ok(StageOutputs {
            stats: stats_sender(node, names)?,
            trace: trace_sender(node, names)?,
            swept: std::cell::Cell::new(std::time::Instant::now()),
        })
    }

    /// Ends a cycle: its trace record goes out when a recorder listens (otherwise this costs
    /// one look at the subscriber count), and the interval's stats when they are due;
    /// returns the dead nodes swept ([`StageOutputs::stats_if_due`]).
    pub fn cycle(
        &self,
        stats: &mut crate::stats::StatsRecorder,
        backlog: u32,
        lag_us: i64,
    ) -> usize {
        if self.trace.subscribers() > 0 {
            self.trace.send_value(stats.end_cycle(backlog, lag_us));
        } else {
            stats.reset_cycle();
        }
        self.stats_if_due(stats, backlog, lag_us)
    }

    /// Sends the interval's stats when they are due (also when no cycle ran), and then,
    /// at most once every [`SWEEP_EVERY`], sweeps away dead nodes ([`sweep_dead_nodes`]);
    /// returns how many it removed, for the stage to say.
    pub fn stats_if_due(
        &self,
        stats: &mut crate::stats::StatsRecorder,
        backlog: u32,
        lag_us: i64,
    ) -> usize {
        if !stats.due() {
            return 0;
        }
        self.stats.send_value(stats.snapshot(backlog, lag_us));
        if self.swept.get().elapsed() < SWEEP_EVERY {
            return 0;
        }
        self.swept.set(std::time::Instant::now());
        sweep_dead_nodes()
    }
}

impl<P: Debug + ZeroCopySend + IceoryxSend + Copy + 'static> Sender<P, ()> {
    /// Sends a copy of a small value and wakes the receivers; returns the subscribers that
    /// missed it (full queue) so the caller can count them.
    pub fn send_value(&self, value: P) -> usize {
        let missed = match self.publisher.send_copy(value) {
            Ok(delivered) => self.undelivered(delivered),
            Err(_) => self.subscribers().max(1),
        };
        self.notify();
        missed
    }
}
