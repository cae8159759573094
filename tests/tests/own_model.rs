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

const CLASSES: [&str; 4] = ["idle", "pick", "place", "screw"];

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
        let takes = Stage::start(
            "evgest-acquire",
            &[
                "takes",
                data.to_str().unwrap(),
                "--class",
                class,
                "--countdown-s",
                "0",
                "--control",
                &control,
                "--ipc-prefix",
                p,
            ],
        );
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
        let expected = Recording::open(&recording(class), Sensor::Davis240c)
            .unwrap()
            .events;
        for n in 1..=2 {
            let take = data.join(class).join(format!("take_{n}_events.npy"));
            let got = Recording::open(&take, Sensor::Davis240c).unwrap().events;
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
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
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
