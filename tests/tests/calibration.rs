//! Calibrated confidence, end to end: a temperature in a model's sidecar changes the
//! probabilities the classifier publishes live exactly as the offline report computes them
//! (`softmax(ln p / T)`), and the online report measures the model with and without it.

use evgest_tests::*;
use serde_json::Value;

const T: f64 = 2.5;

/// The default model copied with `temperature` in its sidecar (and another name).
fn calibrated_copy(temperature: f64) -> std::path::PathBuf {
    let dir = temp_dir("calibrated-model");
    let from = repo().join("models/evgest-default");
    for f in std::fs::read_dir(&from).unwrap() {
        let f = f.unwrap().path();
        if f.extension().is_some_and(|e| e == "onnx") {
            std::fs::copy(&f, dir.join(f.file_name().unwrap())).unwrap();
        }
    }
    let mut card: Value =
        serde_json::from_str(&std::fs::read_to_string(from.join("evgest-default.json")).unwrap())
            .unwrap();
    card["name"] = "calibrated".into();
    card["calibration"] = serde_json::json!({"temperature": temperature, "fitted_on": "a test"});
    std::fs::write(dir.join("evgest-default.json"), card.to_string()).unwrap();
    dir.join("evgest-default.onnx")
}

/// `p` at temperature `t`, as the classifier applies it.
fn at_temperature(p: &[f64], t: f64) -> Vec<f64> {
    let logs: Vec<f64> = p.iter().map(|x| x.max(1e-12).ln() / t).collect();
    let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sum: f64 = logs.iter().map(|l| (l - max).exp()).sum();
    logs.iter().map(|l| (l - max).exp() / sum).collect()
}

fn offline(model: &str, out: &std::path::Path) -> String {
    let recordings = recording_args();
    let mut args: Vec<&str> = vec!["offline"];
    args.extend(recordings.iter().map(String::as_str));
    args.extend([
        "--model",
        model,
        "--stride",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    run("evgest-classifier", &args);
    std::fs::read_to_string(out.join("windows.csv")).unwrap()
}

#[test]
fn a_calibrated_sidecar_changes_the_published_probabilities_as_the_offline_report_says() {
    let model = calibrated_copy(T);
    let model = model.to_str().unwrap();
    let raw = window_probabilities(&offline(
        "models/evgest-default/evgest-default.onnx",
        &temp_dir("calibration-raw"),
    ));
    let calibrated = window_probabilities(&offline(model, &temp_dir("calibration-t")));
    assert_eq!(raw.len(), calibrated.len());
    // The CSV holds 6 decimals: a window whose smallest probability is below 1e-4 cannot be
    // recomputed from it to 1e-3 (its logarithm is off), so those are left out.
    let (mut softened, mut checked) = (0, 0);
    for (first, want) in &raw {
        let p: Vec<f64> = want.iter().map(|(_, p)| *p).collect();
        let got: Vec<f64> = calibrated[first].iter().map(|(_, p)| *p).collect();
        let top = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        softened += (top(&got) < top(&p) - 1e-3) as usize;
        if p.iter().any(|&x| x < 1e-4) {
            continue;
        }
        let expect = at_temperature(&p, T);
        for (g, e) in got.iter().zip(&expect) {
            assert!(
                (g - e).abs() < 1e-3,
                "window {first}: {got:?} vs {expect:?}"
            );
        }
        checked += 1;
    }
    assert!(checked >= 5, "only {checked} windows recomputed");
    assert!(softened > 0, "T = {T} softened no window");

    // Live: the classifier publishes the calibrated probabilities.
    let front = Front::start("calibration", &[], &[]);
    let common = ["--ipc-prefix", front.prefix.as_str()];
    let monitor = Stage::start("evgest-monitor", &[&["--json"][..], &common].concat());
    let classifier = Stage::start(
        "evgest-classifier",
        &[&["--model", model][..], &common].concat(),
    );
    let recordings = recording_args();
    let mut replay: Vec<&str> = vec!["replay"];
    replay.extend(recordings.iter().map(String::as_str));
    replay.extend(["--to", &front.to, "--speed", "1"]);
    run("evgest-acquire", &replay);
    std::thread::sleep(std::time::Duration::from_millis(800));
    classifier.stop();
    front.stop();
    let mut compared = 0;
    for line in monitor.stop() {
        let c: Value = serde_json::from_str(&line).unwrap();
        if c["type"] != "classification" {
            continue;
        }
        assert_eq!(c["model"], "calibrated");
        let Some(want) = calibrated.get(&c["first_frame"].as_u64().unwrap()) else {
            continue;
        };
        for (class, p) in want {
            let got = c["probabilities"][class].as_f64().unwrap();
            assert!(
                (got - p).abs() <= 1e-4,
                "live {c} vs offline calibrated {want:?}"
            );
        }
        compared += 1;
    }
    assert!(compared >= 5, "only {compared} windows compared");
}

/// `evgest-classifier online` on the bundled recordings: 3 streams of 4 actions.
fn online_report(model: &std::path::Path, out: &std::path::Path, extra: &[&str]) {
    let mut args = vec![
        "online",
        "data/edat24",
        "--model",
        model.to_str().unwrap(),
        "--streams",
        "3",
        "--episodes",
        "4",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run("evgest-classifier", &args);
}

#[test]
fn the_online_report_measures_a_model_with_and_without_its_temperature() {
    let model = calibrated_copy(T);
    let out = temp_dir("online-report");
    online_report(&model, &out, &["--calibrate"]);
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("online.json")).unwrap()).unwrap();
    let rows = report["results"].as_array().unwrap();
    let how: Vec<&str> = rows
        .iter()
        .map(|r| r["calibration"].as_str().unwrap())
        .collect();
    assert_eq!(how, ["none", "sidecar", "fitted"]);
    assert_eq!(rows[1]["temperature"].as_f64().unwrap(), T);
    // The temperature never changes the top class: the raw accuracy is the same.
    let acc = |r: &Value| r["summary"]["raw_accuracy"].as_f64().unwrap();
    assert_eq!(acc(&rows[0]), acc(&rows[1]));
    assert_ne!(rows[0]["ece"], rows[1]["ece"]);
    for r in rows {
        let s = &r["summary"];
        assert_eq!(
            s["episodes"].as_u64().unwrap(),
            3 * 3,
            "every episode but each stream's first"
        );
        assert!(s["minutes"].as_f64().unwrap() > 0.0);
    }
    // What it streamed can be replayed: events and labels per stream, the pieces and seeds.
    for k in 0..3 {
        assert!(out.join(format!("stream-{k}_events.npy")).is_file());
        let labels = std::fs::read_to_string(out.join(format!("stream-{k}.labels.csv"))).unwrap();
        assert!(
            labels.lines().filter(|l| !l.starts_with('#')).count() >= 4,
            "{labels}"
        );
    }
    let streams: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("streams.json")).unwrap()).unwrap();
    assert_eq!(streams["streams"].as_array().unwrap().len(), 3);
    assert!(out.join("reliability.png").is_file() && out.join("stream-0-calibrated.png").is_file());
    // The same seed makes the same streams.
    let again = temp_dir("online-report-again");
    online_report(&model, &again, &[]);
    for k in 0..3 {
        let f = format!("stream-{k}_events.npy");
        assert_eq!(
            std::fs::read(out.join(&f)).unwrap(),
            std::fs::read(again.join(&f)).unwrap()
        );
    }
}
