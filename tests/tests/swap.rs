//! Putting a new model live without stopping acquisition: a second classifier fills its
//! window from the frames history at once, the first one stops, and the classification
//! stream has no gap; SIGHUP reloads a model in place and a bad model keeps the old one.

use evgest_pipeline::ipc;
use evgest_tests::*;
use evgest_wire::Classification;
use std::time::{Duration, Instant};

struct Classifications {
    rx: ipc::Receiver<Classification, ()>,
    frames: ipc::Receiver<evgest_wire::Frame, ()>,
    _node: iceoryx2::node::Node<ipc::Service>,
    seen: Vec<Classification>,
    frame_indices: Vec<u64>,
}

impl Classifications {
    fn new(prefix: &str) -> Self {
        let names = ipc::Names::new(prefix);
        let node = ipc::node("evgest-test").unwrap();
        let rx = ipc::classifications_receiver(&node, &names).unwrap();
        let frames = ipc::frames_receiver(&node, &names).unwrap();
        Classifications {
            rx,
            frames,
            _node: node,
            seen: vec![],
            frame_indices: vec![],
        }
    }

    /// Collects until `until` holds (panics after 30 s).
    fn until(&mut self, mut until: impl FnMut(&[Classification]) -> bool) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while !until(&self.seen) {
            assert!(
                Instant::now() < deadline,
                "timed out; saw {} classifications",
                self.seen.len()
            );
            while let Some(c) = self.rx.subscriber.receive().unwrap() {
                self.seen.push(*c.payload());
            }
            while let Some(f) = self.frames.subscriber.receive().unwrap() {
                self.frame_indices.push(f.payload().header.index);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn of(&self, model: &str) -> Vec<&Classification> {
        self.seen
            .iter()
            .filter(|c| c.model.as_str() == model)
            .collect()
    }
}

fn pipeline(prefix: &str) -> (Stage, Stage, std::process::Child) {
    let addr = format!("127.0.0.1:{}", free_port());
    let acquire = Stage::start("evgest-acquire", &["--bind", &addr, "--ipc-prefix", prefix]);
    let framer = Stage::start(
        "evgest-framer",
        &["--ipc-prefix", prefix, "--stats-interval-ms", "200"],
    );
    let replay = loop_replay(&addr, "1");
    (acquire, framer, replay)
}

#[test]
fn a_second_classifier_takes_over_without_a_gap() {
    let prefix = unique_prefix("swap");
    let (acquire, framer, mut replay) = pipeline(&prefix);
    let mut seen = Classifications::new(&prefix);
    let a = Stage::start("evgest-classifier", &["--ipc-prefix", &prefix]);
    seen.until(|c| c.len() >= 4);
    let newest_frame = seen.frame_indices.last().copied().unwrap();
    // B starts with another model and, from the frames history, classifies at once.
    let b = Stage::start(
        "evgest-classifier",
        &[
            "--ipc-prefix",
            &prefix,
            "--model",
            "models/test/untrained-ncdhw.onnx",
        ],
    );
    seen.until(|c| c.iter().any(|c| c.model.as_str() == "untrained-ncdhw"));
    let b_first = seen.of("untrained-ncdhw")[0].last_frame;
    assert!(
        b_first <= newest_frame + 3,
        "B's first window ends at frame {b_first}: it did not wait for 15 new frames (newest was {newest_frame})"
    );
    a.stop();
    let stop_at = seen.seen.len();
    seen.until(|c| c.len() >= stop_at + 6);
    b.stop();
    replay.kill().unwrap();
    let _ = replay.wait();

    // Every stride-aligned window from A's first to B's last was classified by A or B.
    let mut ends: Vec<u64> = seen.seen.iter().map(|c| c.last_frame).collect();
    ends.sort_unstable();
    ends.dedup();
    for w in ends.windows(2) {
        assert_eq!(
            w[1] - w[0],
            2,
            "a gap in the classification stream: {ends:?}"
        );
    }
    assert!(seen.of("evgest-default").len() >= 4 && seen.of("untrained-ncdhw").len() >= 6);
    // The framer lost no frame throughout.
    for w in seen.frame_indices.windows(2) {
        assert_eq!(w[1], w[0] + 1, "the framer's frames are consecutive");
    }
    acquire.stop();
    framer.stop();
}

#[test]
fn sighup_reloads_a_good_model_and_keeps_the_old_one_when_the_new_one_is_bad() {
    let prefix = unique_prefix("reload");
    let (acquire, framer, mut replay) = pipeline(&prefix);
    let dir = temp_dir("reload-model");
    let (model, card) = (dir.join("m.onnx"), dir.join("m.json"));
    let copy = |from: &str| {
        std::fs::copy(repo().join(format!("{from}.onnx")), &model).unwrap();
        std::fs::copy(repo().join(format!("{from}.json")), &card).unwrap();
    };
    copy("models/evgest-default/evgest-default");
    let c = Stage::start(
        "evgest-classifier",
        &["--ipc-prefix", &prefix, "--model", model.to_str().unwrap()],
    );
    let mut seen = Classifications::new(&prefix);
    seen.until(|c| c.len() >= 2);

    // A broken file: the classifier says why and goes on with the model it has.
    std::fs::write(&model, b"this is not an ONNX model").unwrap();
    c.signal("HUP");
    let deadline = Instant::now() + Duration::from_secs(10);
    while !c
        .log()
        .contains("reload failed, keeping model 'evgest-default'")
    {
        assert!(
            Instant::now() < deadline,
            "no reload failure reported:\n{}",
            c.log()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let n = seen.seen.len();
    seen.until(|c| c.len() >= n + 3);
    assert!(
        seen.seen[n..]
            .iter()
            .all(|c| c.model.as_str() == "evgest-default")
    );

    // A good one: classifications name the new model from then on.
    copy("models/test/untrained-ndhwc");
    c.signal("HUP");
    seen.until(|c| {
        c.last()
            .is_some_and(|c| c.model.as_str() == "untrained-ndhwc")
    });
    assert!(
        c.log().contains("reloaded model 'untrained-ndhwc'"),
        "{}",
        c.log()
    );
    c.stop();
    replay.kill().unwrap();
    let _ = replay.wait();
    acquire.stop();
    framer.stop();
}
