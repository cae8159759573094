//! The bridge's loop: classifications from iceoryx2 → JSON samples on Zenoh, a status
//! sample once a second, stats like every stage.

use crate::derive::{Derive, RawOnly, Validating};
use crate::keys::Keys;
use crate::payload::{
    ClassificationMsg, Drops, LastSeen, Published, STATUS_SCHEMA, StatusMsg, ValidationCounts,
};
use crate::session::{self, ZenohArgs};
use anyhow::{Result, anyhow};
use evgest_pipeline::ipc;
use evgest_pipeline::process::{IpcArgs, Shutdown, Watchdog, announce_ready, announce_stopping};
use evgest_pipeline::stats::StatsRecorder;
use evgest_pipeline::wire::{Classification, StageId, now_ns};
use iceoryx2::prelude::CallbackProgression;
use serde::Serialize;
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};

#[derive(clap::Parser, Clone, Debug)]
#[command(name = "evgest-bridge", version, about)]
pub struct Args {
    /// The work cell this pipeline watches: one Zenoh key chunk (no / * $ ? #).
    #[arg(long, default_value = "cell1", value_name = "NAME")]
    pub cell: String,
    /// The first chunks of every key: <prefix>/<cell>/{classification,action,next,status}.
    #[arg(long, default_value = "evgest", value_name = "PREFIX")]
    pub key_prefix: String,
    /// The robot-side config (TOML): a [validation] section publishes validated actions on
    /// `action`, a plan publishes the expected next step on `next`.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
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
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub ipc: IpcArgs,
}

const RECEIVED: usize = 0;
const PUBLISHED: usize = 1;
const PUB_CLASSIFICATION: usize = 2;
const PUB_ACTION: usize = 3;
const PUB_NEXT: usize = 4;
const PUB_STATUS: usize = 5;
const DROP_PUT: usize = 6;
const DROP_GAPS: usize = 7;
const OTHER_MODEL: usize = 8;
const OTHER_STRIDE: usize = 9;
const RESTARTS: usize = 10;
const COUNTERS: [&str; 11] = [
    "classifications",
    "published",
    "published_classification",
    "published_action",
    "published_next",
    "published_status",
    "drop_zenoh_put",
    "drop_ipc_gaps",
    // Published raw but not validated: another model than the one followed (A/B).
    "not_validated_other_model",
    // Validated with parameters tuned for another stride (validation.stride).
    "validated_at_other_stride",
    // The stream started over (time went back, a new segment): validation and plan too.
    "validation_restarts",
];
const T_READ: usize = 0;
const T_ENCODE: usize = 1;
const T_PUT: usize = 2;
const T_CYCLE: usize = 3;
const TIMINGS: [&str; 4] = ["read_queue", "encode", "put", "cycle"];

/// One Zenoh publisher per key, counting what it puts and what fails.
struct Out<'a> {
    classification: Publisher<'a>,
    action: Publisher<'a>,
    next: Publisher<'a>,
    status: Publisher<'a>,
}

/// Serialises and puts one payload; counts it as published or as a drop.
fn put(
    publisher: &Publisher<'_>,
    payload: &impl Serialize,
    stats: &mut StatsRecorder,
    counter: usize,
) {
    let t0 = Instant::now();
    let json = match serde_json::to_vec(payload) {
        Ok(j) => j,
        Err(e) => {
            // Cannot happen for these types (no maps with non-string keys); counted anyway.
            eprintln!("evgest-bridge: encoding a payload failed: {e}");
            stats.add(DROP_PUT, 1);
            return;
        }
    };
    stats.time(T_ENCODE, t0.elapsed());
    let t0 = Instant::now();
    match publisher.put(json).wait() {
        Ok(()) => {
            stats.add(counter, 1);
            stats.add(PUBLISHED, 1);
        }
        Err(e) => {
            if stats.get(DROP_PUT) == 0 {
                eprintln!(
                    "evgest-bridge: Zenoh put on '{}' failed (counted as drop_zenoh_put): {e}",
                    publisher.key_expr()
                );
            }
            stats.add(DROP_PUT, 1);
        }
    }
    stats.time(T_PUT, t0.elapsed());
}

/// Counts classifications missing from each classifier's sequence (per model).
#[derive(Default)]
struct Gaps {
    last: HashMap<String, u64>,
}

impl Gaps {
    /// Returns how many are missing before `c`; a sequence that starts over (a restarted
    /// classifier) is no loss.
    fn push(&mut self, c: &Classification) -> u64 {
        let model = c.model.as_str();
        let missing = match self.last.get(model) {
            Some(&last) if c.seq > last => c.seq - last - 1,
            _ => 0,
        };
        self.last.insert(model.to_string(), c.seq);
        missing
    }
}

/// Validation and plan from `--config`, `--validate` and `--plan` (the flags add to the file).
fn derive(args: &Args, keys: &Keys) -> Result<Box<dyn Derive>> {
    let file = match &args.config {
        Some(path) => evgest_robot::config::Config::from_path(path).map_err(anyhow::Error::msg)?,
        None => evgest_robot::config::Config::default(),
    };
    let plan = match &args.plan {
        Some(path) => Some(evgest_robot::plan::Plan::from_path(path).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let config = file
        .with_flags(args.validate, plan)
        .map_err(anyhow::Error::msg)?;
    Ok(match config.validation {
        None => Box::new(RawOnly),
        Some(v) => Box::new(Validating::new(&keys.cell, v, config.plan)),
    })
}

pub fn run(args: Args) -> Result<()> {
    // Everything that can be refused is checked before anything is opened.
    let keys = Keys::new(&args.key_prefix, &args.cell)?;
    let built = session::build(&args.zenoh)?;
    let mut derive = derive(&args, &keys)?;
    let shutdown = Shutdown::install()?;
    let names = args.ipc.names();
    let node = ipc::node("evgest-bridge").map_err(anyhow::Error::msg)?;
    let input = ipc::classifications_receiver(&node, &names).map_err(anyhow::Error::msg)?;
    let outputs = ipc::StageOutputs::open(&node, &names).map_err(anyhow::Error::msg)?;
    for ep in &built.exposed {
        eprintln!(
            "evgest-bridge: warning: listening on {ep}, not only loopback: anyone who reaches \
             this host can subscribe to (and publish on) this Zenoh session; on an untrusted \
             network restrict it with access control in a --zenoh-config, or listen on a \
             private interface only"
        );
    }
    let session = zenoh::open(built.config)
        .wait()
        .map_err(|e| anyhow!("opening the Zenoh session (listen {:?}): {e}", built.listen))?;
    let declare = |key: &str, priority: Priority| {
        session
            .declare_publisher(key.to_string())
            .encoding(Encoding::APPLICATION_JSON)
            // Never block the loop on a slow or vanished subscriber.
            .congestion_control(CongestionControl::Drop)
            .priority(priority)
            .express(true)
            .wait()
            .map_err(|e| anyhow!("declaring the Zenoh publisher on '{key}': {e}"))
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
        .map_err(|e| anyhow!("declaring the liveliness token '{}': {e}", keys.alive))?;
    let zid = session.zid().to_string();
    let mut stats = StatsRecorder::new(
        StageId::BRIDGE,
        &keys.cell,
        &COUNTERS,
        &TIMINGS,
        (RECEIVED, PUB_CLASSIFICATION),
        args.ipc.stats_interval(),
    );
    let waitset = ipc::waitset().map_err(anyhow::Error::msg)?;
    let on_input = waitset
        .attach_notification(&input.listener)
        .map_err(|e| anyhow!("{e:?}"))?;
    let (action_on, next_on) = derive.publishes();
    let status_every = Duration::from_millis(args.status_interval_ms.max(10));
    let started = Instant::now();
    let mut last_status = Instant::now() - status_every;
    let mut status_seq = 0u64;
    let mut gaps = Gaps::default();
    let mut last_seen: Option<Classification> = None;
    announce_ready(
        "evgest-bridge",
        &format!(
            "{} → zenoh {}/{}/{{classification,action,next,status}}, {} mode, listen {:?}, \
             connect {:?}, multicast scouting {}, action {}, next {}, zid {zid}",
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
            if action_on { "on" } else { "off" },
            if next_on { "on" } else { "off" },
        ),
    );
    let mut watchdog = Watchdog::from_env();
    let status =
        |state: &'static str, seq: u64, stats: &StatsRecorder, last: &Option<Classification>| {
            let now = now_ns();
            StatusMsg {
                schema: STATUS_SCHEMA,
                cell: keys.cell.clone(),
                state,
                seq,
                pid: std::process::id(),
                zid: zid.clone(),
                mode: built.mode.clone(),
                uptime_ms: started.elapsed().as_millis() as u64,
                peers: session.info().peers_zid().wait().count(),
                routers: session.info().routers_zid().wait().count(),
                received: stats.get(RECEIVED),
                published: Published {
                    classification: stats.get(PUB_CLASSIFICATION),
                    action: stats.get(PUB_ACTION),
                    next: stats.get(PUB_NEXT),
                    status: stats.get(PUB_STATUS),
                },
                drops: Drops {
                    zenoh_put: stats.get(DROP_PUT),
                    ipc_gaps: stats.get(DROP_GAPS),
                },
                action_enabled: action_on,
                next_enabled: next_on,
                validation: action_on.then(|| ValidationCounts {
                    not_validated_other_model: stats.get(OTHER_MODEL),
                    validated_at_other_stride: stats.get(OTHER_STRIDE),
                }),
                last_classification: last.as_ref().map(|c| LastSeen {
                    seq: c.seq,
                    model: c.model.as_str().to_string(),
                    label: c.label_name().to_string(),
                    age_ms: now.saturating_sub(c.produced_ns) / 1_000_000,
                }),
                published_ns: now,
            }
        };
    while !shutdown.requested() {
        watchdog.tick();
        let mut woke = false;
        waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    woke |= id.has_event_from(&on_input);
                    CallbackProgression::Continue
                },
                watchdog.max_wait(Duration::from_millis(100)),
            )
            .map_err(|e| anyhow!("waiting for classifications: {e:?}"))?;
        if woke {
            input.clear_wakeups();
        }
        let cycle = Instant::now();
        let mut backlog = 0u32;
        loop {
            let t0 = Instant::now();
            let Some(sample) = input
                .subscriber
                .receive()
                .map_err(|e| anyhow!("receiving classifications: {e:?}"))?
            else {
                break;
            };
            let c: Classification = *sample.payload();
            drop(sample);
            stats.time(T_READ, t0.elapsed());
            backlog += 1;
            stats.add(RECEIVED, 1);
            stats.add(DROP_GAPS, gaps.push(&c));
            let msg = ClassificationMsg::new(&keys.cell, &c, now_ns());
            put(&out.classification, &msg, &mut stats, PUB_CLASSIFICATION);
            let derived = derive.push(&c, now_ns());
            stats.add(OTHER_MODEL, derived.other_model as u64);
            stats.add(OTHER_STRIDE, derived.other_stride as u64);
            stats.add(RESTARTS, derived.restarted as u64);
            if let Some(a) = derived.action {
                put(&out.action, &a, &mut stats, PUB_ACTION);
            }
            if let Some(n) = derived.next {
                put(&out.next, &n, &mut stats, PUB_NEXT);
            }
            last_seen = Some(c);
        }
        if last_status.elapsed() >= status_every {
            last_status = Instant::now();
            let s = status("running", status_seq, &stats, &last_seen);
            status_seq += 1;
            put(&out.status, &s, &mut stats, PUB_STATUS);
        }
        let lag = last_seen
            .as_ref()
            .map_or(0, |c| now_ns().saturating_sub(c.produced_ns) as i64 / 1000);
        if backlog > 0 {
            stats.time(T_CYCLE, cycle.elapsed());
            outputs.cycle(&mut stats, backlog, lag);
        } else {
            outputs.stats_if_due(&mut stats, backlog, lag);
        }
    }
    announce_stopping();
    let s = status("stopping", status_seq, &stats, &last_seen);
    put(&out.status, &s, &mut stats, PUB_STATUS);
    // One last stats sample with the final counts.
    outputs.stats.send_value(stats.snapshot(0, 0));
    eprintln!(
        "evgest-bridge: stopping: {} classifications received, {} samples published, {} put \
         failures, {} missing from the sequence",
        stats.get(RECEIVED),
        stats.get(PUBLISHED),
        stats.get(DROP_PUT),
        stats.get(DROP_GAPS)
    );
    drop(out);
    session
        .close()
        .wait()
        .map_err(|e| anyhow!("closing the Zenoh session: {e}"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::payload::tests::classification;

    #[test]
    fn gaps_are_counted_per_model_and_restarts_are_no_loss() {
        let mut g = Gaps::default();
        assert_eq!(g.push(&classification(0, 0, 0.9)), 0);
        assert_eq!(g.push(&classification(1, 0, 0.9)), 0);
        assert_eq!(g.push(&classification(4, 0, 0.9)), 2);
        // The classifier restarted: its sequence starts over.
        assert_eq!(g.push(&classification(0, 0, 0.9)), 0);
        let mut other = classification(9, 0, 0.9);
        other.model = evgest_pipeline::wire::Name::new("other-model");
        assert_eq!(g.push(&other), 0);
        assert_eq!(g.push(&classification(1, 0, 0.9)), 0);
    }
}
