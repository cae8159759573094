//! From an empty folder to a swapped-in model of one's own, by the README's commands: takes
//! recorded at the bench (started and stopped by UDP commands, as a pedal would), a model
//! fine-tuned from the default by `train/make-model.sh` with leave-one-recording-out (one
//! epoch: the path, not the accuracy, is under test), installed with its sidecar and card,
//! and a running classifier swapped to it by SIGHUP while acquisition goes on.

use evgest_formats::recording::Recording;
use evgest_formats::sensor::Sensor;
use evgest_pipeline::ipc;
use evgest_tests::*;
use std::net::UdpSocket;
use std::process::Command;
use std::time::{Duration, Instant};

/// Sends a command to the recorder's control port and returns its answer.
fn command(control: &str, text: &str) -> String {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.send_to(text.as_bytes(), control).unwrap();
    let mut buf = [0u8; 512];
    let n = s
        .recv(&mut buf)
        .expect("the recorder answers every command");
    String::from_utf8_lossy(&buf[..n]).trim().to_string()
}

/// `evgest-acquire takes` into `data` for `class`, no countdown, commanded on `control`.
fn start_takes(data: &std::path::Path, class: &str, control: &str, prefix: &str) -> Stage {
    Stage::start(
        "evgest-acquire",
        &[
            "takes",
            data.to_str().unwrap(),
            "--class",
            class,
            "--countdown-s",
            "0",
            "--control",
            control,
            "--ipc-prefix",
            prefix,
        ],
    )
}

#[test]
fn from_an_empty_folder_to_a_swapped_in_model_of_ones_own() {
    let python = repo().join("train/.venv/bin/python");
    if !python.exists() {
        skip_or_fail_without("the trainer (train/.venv)", "bash train/setup.sh");
        return;
    }
    let front = Front::start("own-model", &[], &[]);
    let p = front.prefix.as_str();
    let data = temp_dir("own-model-data");
    let models = temp_dir("own-model-models");
    let mine = models.join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    for ext in ["onnx", "json"] {
        std::fs::copy(
            repo().join(format!("models/evgest-default/evgest-default.{ext}")),
            mine.join(format!("mine.{ext}")),
        )
        .unwrap();
    }
    let model = mine.join("mine.onnx");
    let classifier = Stage::start(
        "evgest-classifier",
        &["--ipc-prefix", p, "--model", model.to_str().unwrap()],
    );

    // Two takes of every class, each one bundled recording replayed while the take runs.
    for class in CLASSES {
        let control = format!("127.0.0.1:{}", free_port());
        let takes = start_takes(&data, class, &control, p);
        for _ in 0..2 {
            assert_eq!(command(&control, "start"), "ok");
            std::thread::sleep(Duration::from_millis(150));
            replay(&front.to, "2", &[class]);
            std::thread::sleep(Duration::from_millis(300));
            assert_eq!(command(&control, "stop"), "ok");
        }
        assert!(command(&control, "jump").starts_with("error: 'jump': send toggle"));
        assert_eq!(command(&control, "quit"), "ok");
        let log = takes.wait_exit(Duration::from_secs(10));
        let expected = Recording::open(&recording(class), Sensor::DAVIS240C)
            .unwrap()
            .events;
        for n in 1..=2 {
            let take = data.join(class).join(format!("take_{n}_events.npy"));
            let got = Recording::open(&take, Sensor::DAVIS240C).unwrap().events;
            // Every event of the replay, times from 0 as EDAT24's files have them.
            assert_eq!(got.len(), expected.len(), "{}:\n{log}", take.display());
            assert_eq!(got[0].t, 0);
            assert_eq!(
                (got[got.len() - 1].raw_x, got[got.len() - 1].raw_y),
                (
                    expected[expected.len() - 1].raw_x,
                    expected[expected.len() - 1].raw_y
                )
            );
            assert!(
                data.join(class)
                    .join(format!("take_{n}_labels.csv"))
                    .exists()
            );
            assert!(
                log.contains(&format!("take_{n}_events.npy ({} events", expected.len())),
                "{log}"
            );
        }
    }

    // Train: fine-tune the default on the takes, LORO first; install into models/mine.
    let out = Command::new("bash")
        .arg(repo().join("train/make-model.sh"))
        .args([data.to_str().unwrap(), "mine", "--augment", "1"])
        .env("EVGEST_BIN", bin("evgest-framer").parent().unwrap())
        .env("MODELS_DIR", &models)
        .env(
            "INIT_FROM",
            repo().join("models/evgest-default/evgest-default.onnx"),
        )
        .env("EPOCHS", "1")
        .env("LORO", "1")
        .output()
        .unwrap();
    let text = output_text(&out);
    assert!(out.status.success(), "make-model.sh failed:\n{text}");
    assert_eq!(text.matches("LORO fold").count(), 8, "{text}");
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(mine.join("mine.json")).unwrap()).unwrap();
    assert_eq!(sidecar["name"], "mine");
    let loro: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(mine.join("loro.json")).unwrap()).unwrap();
    assert_eq!(loro["folds"].as_array().unwrap().len(), 8);
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(mine.join("metrics.json")).unwrap()).unwrap();
    assert!(
        metrics["hyperparameters"]["init_from"]["model"]
            .as_str()
            .unwrap()
            .ends_with("evgest-default.onnx")
    );
    let card = std::fs::read_to_string(mine.join("MODEL_CARD.md")).unwrap();
    assert!(
        card.contains("Leave-one-recording-out") && card.contains("fine-tuned"),
        "{card}"
    );
    // The online report on the takes' held-out parts, in the card; its temperature in the
    // sidecar, which the classifier applies.
    assert!(
        card.contains("Online: continuous held-out streams") && card.contains("(fitted)"),
        "{card}"
    );
    let t = sidecar["calibration"]["temperature"].as_f64().unwrap();
    assert!((0.05..=20.0).contains(&t), "{sidecar}");
    assert!(mine.join("online.json").is_file() && mine.join("reliability.png").is_file());

    // Swap: SIGHUP while the camera streams; acquisition never stops.
    let names = ipc::Names::new(p);
    let node = ipc::node("evgest-test").unwrap();
    let rx = ipc::classifications_receiver(&node, &names).unwrap();
    let mut replaying = loop_replay(&front.to, "1");
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut models_seen = Vec::new();
    let mut hup_sent = false;
    while !models_seen.iter().any(|m: &String| m == "mine") {
        assert!(
            Instant::now() < deadline,
            "no classification by the new model; saw {models_seen:?}:\n{}",
            classifier.log()
        );
        while let Some(c) = rx.subscriber.receive().unwrap() {
            models_seen.push(c.payload().model.as_str().to_string());
        }
        if !hup_sent && !models_seen.is_empty() {
            classifier.signal("HUP");
            hup_sent = true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(models_seen[0], "evgest-default");
    assert!(
        classifier.log().contains("reloaded model 'mine'"),
        "{}",
        classifier.log()
    );
    replaying.kill().unwrap();
    let _ = replaying.wait();
    classifier.stop();
    front.stop();
}

#[test]
fn a_session_labelled_live_writes_events_labels_and_clips_that_offline_reads() {
    let front = Front::start("session", &[], &[]);
    let data = temp_dir("session-data");
    let control = format!("127.0.0.1:{}", free_port());
    let session = Stage::start(
        "evgest-acquire",
        &[
            "session",
            data.to_str().unwrap(),
            "--name",
            "s1",
            "--control",
            &control,
            "--ipc-prefix",
            &front.prefix,
        ],
    );
    // Label each recording as it is replayed, from another thread, as an operator would.
    let to = front.to.clone();
    let replaying = std::thread::spawn(move || replay(&to, "1", &CLASSES));
    for (class, secs) in [("idle", 2.5), ("none", 0.3), ("pick", 1.2), ("place", 2.0)] {
        assert_eq!(command(&control, class), "ok");
        std::thread::sleep(Duration::from_secs_f64(secs));
    }
    assert_eq!(command(&control, "label screw"), "ok");
    replaying.join().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(command(&control, "quit"), "ok");
    let log = session.wait_exit(Duration::from_secs(10));
    let total: usize = CLASSES
        .iter()
        .map(|c| {
            Recording::open(&recording(c), Sensor::DAVIS240C)
                .unwrap()
                .events
                .len()
        })
        .sum();
    let events = data.join("s1_events.npy");
    let got = Recording::open(&events, Sensor::DAVIS240C).unwrap().events;
    assert_eq!(got.len(), total, "{log}");
    let labels_path = data.join("s1.labels.csv");
    let labelled =
        evgest_formats::labels::parse(&std::fs::read_to_string(&labels_path).unwrap()).unwrap();
    let order: Vec<&str> = labelled.iter().map(|l| l.label.as_str()).collect();
    assert_eq!(order, CLASSES, "the 'none' stretch is left out");
    assert!(
        labelled[0].t_end < labelled[1].t_start,
        "a gap where 'none' was given"
    );
    assert!(labelled.windows(2).all(|w| w[0].t_end <= w[1].t_start));
    let mut clip_events = 0;
    for class in CLASSES {
        let clip = data.join(class).join("s1_1_events.npy");
        clip_events += Recording::open(&clip, Sensor::DAVIS240C)
            .unwrap()
            .events
            .len();
        assert!(data.join(class).join("s1_1_labels.csv").exists());
    }
    assert!(
        clip_events > total / 2 && clip_events < total,
        "{clip_events} of {total}"
    );

    // Checked by eye and by a model, then cut again after a correction.
    let png = data.join("s1.png");
    run(
        "evgest-acquire",
        &[
            "labels",
            events.to_str().unwrap(),
            "--plot",
            png.to_str().unwrap(),
        ],
    );
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let out = run(
        "evgest-classifier",
        &[
            "offline",
            events.to_str().unwrap(),
            "--labels",
            labels_path.to_str().unwrap(),
            "--out",
            data.join("eval").to_str().unwrap(),
        ],
    );
    assert!(
        out.contains("inside one action:") && out.contains("across a boundary:"),
        "{out}"
    );
    let corrected = evgest_formats::labels::write(&labelled[..2], "corrected by hand");
    std::fs::write(&labels_path, corrected).unwrap();
    let again = temp_dir("session-again");
    run(
        "evgest-acquire",
        &[
            "labels",
            events.to_str().unwrap(),
            "--split-into",
            again.to_str().unwrap(),
        ],
    );
    assert!(again.join("pick/s1_1_events.npy").exists());
    assert!(!again.join("place").exists());
    front.stop();
}

#[test]
fn a_recording_that_outgrows_its_bound_is_written_and_ended_and_an_empty_take_is_not_written() {
    let front = Front::start("bench-bounds", &[], &[]);
    let data = temp_dir("bench-bounds");
    let control = format!("127.0.0.1:{}", free_port());
    let takes = start_takes(&data, "pick", &control, &front.prefix);
    // Nothing streams: the take is refused, said, and the recorder goes on.
    assert_eq!(command(&control, "toggle"), "ok");
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(command(&control, "toggle"), "ok");
    assert_eq!(command(&control, "quit"), "ok");
    let log = takes.wait_exit(Duration::from_secs(10));
    assert!(log.contains("take had no events"), "{log}");
    assert!(!data.join("pick").exists());

    let session = Stage::start(
        "evgest-acquire",
        &[
            "session",
            data.to_str().unwrap(),
            "--name",
            "big",
            "--max-events",
            "20000",
            "--ipc-prefix",
            &front.prefix,
        ],
    );
    replay(&front.to, "4", &["place"]);
    let log = session.wait_exit(Duration::from_secs(20));
    assert!(log.contains("(--max-events): writing and ending"), "{log}");
    let got = Recording::open(&data.join("big_events.npy"), Sensor::DAVIS240C)
        .unwrap()
        .events;
    assert!((20_000..30_000).contains(&got.len()), "{}", got.len());
    front.stop();
}

#[test]
fn takes_are_started_and_stopped_by_keys_in_a_terminal() {
    let front = Front::start("bench-keys", &[], &[]);
    let data = temp_dir("bench-keys");
    let acquire = bin("evgest-acquire");
    let out = Command::new("python3")
        .arg(repo().join("tests/data/keys_in_a_terminal.py"))
        .arg(&acquire)
        .args([
            "takes",
            data.to_str().unwrap(),
            "--class",
            "idle",
            "--countdown-s",
            "0.2",
        ])
        .args([
            "--ipc-prefix",
            &front.prefix,
            "--",
            acquire.to_str().unwrap(),
        ])
        .args(["replay", "--speed", "4", "--to", &front.to])
        .arg(recording("screw"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("starting in"),
        "the countdown is shown:\n{text}"
    );
    let expected = Recording::open(&recording("screw"), Sensor::DAVIS240C)
        .unwrap()
        .events
        .len();
    for class in ["idle", "pick"] {
        let take = data.join(class).join("take_1_events.npy");
        let got = Recording::open(&take, Sensor::DAVIS240C)
            .unwrap()
            .events
            .len();
        assert_eq!(got, expected, "{}:\n{text}", take.display());
    }
    front.stop();
}
