//! Crash tolerance: while a replay streams (its clock crossing the int32 sign), `kill -9`
//! one stage; the others keep running, a restarted stage resumes, and the shared memory
//! the dead process left is cleaned.

use evgest_pipeline::ipc;
use evgest_tests::*;
use evgest_wire::{Classification, Frame};
use std::process::Child;
use std::time::{Duration, Instant};

struct Pipeline {
    prefix: String,
    addr: String,
    acquire: Option<Stage>,
    framer: Option<Stage>,
    classifier: Option<Stage>,
    monitor: Option<Stage>,
    replay: Option<Child>,
}

impl Pipeline {
    fn start(test: &str) -> Pipeline {
        let prefix = unique_prefix(test);
        let addr = format!("127.0.0.1:{}", free_port());
        let mut p = Pipeline {
            prefix,
            addr,
            acquire: None,
            framer: None,
            classifier: None,
            monitor: None,
            replay: None,
        };
        for s in ["acquire", "framer", "classifier", "monitor"] {
            p.restart(s);
        }
        // The camera has run for 35.8 minutes: its int32 clock crosses the sign one second
        // into the replay, while stages are killed and restarted.
        let t0 = evgest_formats::recording::Recording::open(
            &recording("idle"),
            evgest_formats::sensor::Sensor::DAVIS240C,
        )
        .unwrap()
        .events[0]
            .t;
        let offset = (i32::MAX as i64 - 1_000_000 - t0).to_string();
        p.replay = Some(loop_replay_with(
            &p.addr,
            "1",
            &["--time-offset-us", &offset],
        ));
        p
    }

    fn restart(&mut self, stage: &str) {
        let pfx = [
            "--ipc-prefix",
            self.prefix.as_str(),
            "--stats-interval-ms",
            "100",
        ];
        match stage {
            "acquire" => {
                self.acquire = Some(Stage::start(
                    "evgest-acquire",
                    &[&["--bind", self.addr.as_str()][..], &pfx].concat(),
                ))
            }
            "framer" => self.framer = Some(Stage::start("evgest-framer", &pfx)),
            "classifier" => self.classifier = Some(Stage::start("evgest-classifier", &pfx)),
            _ => {
                self.monitor = Some(Stage::start(
                    "evgest-monitor",
                    &[&["--plain"][..], &pfx].concat(),
                ))
            }
        }
    }

    fn slot(&mut self, stage: &str) -> &mut Option<Stage> {
        match stage {
            "acquire" => &mut self.acquire,
            "framer" => &mut self.framer,
            "classifier" => &mut self.classifier,
            _ => &mut self.monitor,
        }
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        if let Some(r) = self.replay.as_mut() {
            let _ = r.kill();
            let _ = r.wait();
        }
    }
}

/// Frames with events, classifications and stats seen under `prefix` while `f` runs.
struct Watch {
    frames: ipc::Receiver<Frame, ()>,
    classes: ipc::Receiver<Classification, ()>,
    stats: ipc::Receiver<evgest_wire::StageStats, ()>,
    _node: iceoryx2::node::Node<ipc::Service>,
}

#[derive(Default, Debug)]
struct Seen {
    frames: u64,
    event_frames: u64,
    classifications: u64,
}

impl Watch {
    fn new(prefix: &str) -> Watch {
        let names = ipc::Names::new(prefix);
        let node = ipc::node("evgest-test").unwrap();
        Watch {
            frames: ipc::frames_receiver(&node, &names).unwrap(),
            classes: ipc::classifications_receiver(&node, &names).unwrap(),
            stats: ipc::stats_receiver(&node, &names).unwrap(),
            _node: node,
        }
    }

    /// Polls for `d` or until `done` holds; returns what was seen and how long it took.
    fn watch(&self, d: Duration, mut done: impl FnMut(&Seen) -> bool) -> (Seen, Duration) {
        let start = Instant::now();
        let mut seen = Seen::default();
        while start.elapsed() < d && !done(&seen) {
            while let Some(f) = self.frames.subscriber.receive().unwrap() {
                seen.frames += 1;
                seen.event_frames += (f.payload().header.event_count > 0) as u64;
            }
            while self.classes.subscriber.receive().unwrap().is_some() {
                seen.classifications += 1;
            }
            while self.stats.subscriber.receive().unwrap().is_some() {}
            std::thread::sleep(Duration::from_millis(2));
        }
        (seen, start.elapsed())
    }
}

fn kill_and_restart(stage: &str) {
    let mut p = Pipeline::start(&format!("crash-{stage}"));
    let w = Watch::new(&p.prefix);
    let (seen, _) = w.watch(Duration::from_secs(20), |s| s.classifications >= 3);
    assert!(
        seen.classifications >= 3,
        "the pipeline runs before the crash: {seen:?}"
    );

    let killed = p.slot(stage).take().unwrap();
    let killed_pid = killed.pid();
    killed.kill9();
    // The others keep running and keep producing what they can without the dead stage.
    let (during, _) = w.watch(Duration::from_millis(1500), |_| false);
    for other in ["acquire", "framer", "classifier", "monitor"]
        .into_iter()
        .filter(|s| *s != stage)
    {
        let s = p.slot(other).as_mut().unwrap();
        assert!(
            s.alive(),
            "{other} died when {stage} was killed:\n{}",
            s.log()
        );
    }
    match stage {
        "acquire" => assert!(
            during.frames >= 10,
            "the framer keeps its beat without acquire: {during:?}"
        ),
        "framer" => assert_eq!(during.frames, 0),
        "classifier" => assert!(during.event_frames >= 10, "frames keep flowing: {during:?}"),
        _ => assert!(
            during.classifications >= 5,
            "classifications keep flowing: {during:?}"
        ),
    }

    let restart_at = Instant::now();
    p.restart(stage);
    let restarted = p.slot(stage).as_ref().unwrap();
    let (after, took) = w.watch(Duration::from_secs(10), |s| match stage {
        "acquire" => s.event_frames >= 1,
        "framer" => s.frames >= 1,
        "classifier" => s.classifications >= 1,
        // The monitor resumes when it shows a classification again.
        _ => restarted
            .stdout_lines()
            .iter()
            .any(|l| l.contains("latest: ")),
    });
    eprintln!(
        "{stage}: output again {:.0} ms after the restart command ({:.0} ms after its ready line)",
        restart_at.elapsed().as_secs_f64() * 1e3,
        took.as_secs_f64() * 1e3
    );
    assert!(
        took < Duration::from_secs(3),
        "{stage} did not resume: {after:?}; stdout {:?}; stderr:\n{}",
        restarted.stdout_lines().first(),
        restarted.log()
    );
    // Only the killed process's node: other tests of this binary kill stages of their own.
    assert!(
        !ipc::dead_node_pids().contains(&killed_pid),
        "the restarted {stage} cleaned the dead node's resources"
    );
    if stage == "monitor" {
        return;
    }
    let (later, _) = w.watch(Duration::from_secs(5), |s| s.classifications >= 2);
    assert!(
        later.classifications >= 2,
        "classifications flow again after {stage} restarted: {later:?}"
    );
}

#[test]
fn kill_9_acquire() {
    kill_and_restart("acquire");
}

#[test]
fn kill_9_framer() {
    kill_and_restart("framer");
}

#[test]
fn kill_9_classifier() {
    kill_and_restart("classifier");
}

#[test]
fn kill_9_monitor() {
    kill_and_restart("monitor");
}
