//! Validation and next-action prediction, evaluated with `evgest-classifier offline
//! --config` on the bundled real recordings back to back.
//!
//! The validator and plan tracker are tested against the stream of a frozen model, the
//! first default (`models/test/evgest-v1`), so that retraining the default does not move
//! these tests; the last test checks the shipped default's own stream.

use evgest_tests::*;
use std::path::PathBuf;

fn config(name: &str) -> String {
    repo().join("deploy/robot").join(name).display().to_string()
}

/// Runs the offline evaluation with the stride-1 robot config (offline's default stride)
/// and returns (summary, validated.csv).
fn evaluate(test: &str, classes: &[&str], extra: &[&str]) -> (serde_json::Value, String) {
    evaluate_with("evgest.toml", test, classes, extra)
}

fn evaluate_with(
    config_file: &str,
    test: &str,
    classes: &[&str],
    extra: &[&str],
) -> (serde_json::Value, String) {
    let out = temp_dir(test);
    let recs: Vec<String> = classes
        .iter()
        .map(|c| recording(c).display().to_string())
        .collect();
    let config = config(config_file);
    let mut args: Vec<&str> = vec!["offline"];
    args.extend(recs.iter().map(|s| s.as_str()));
    args.extend(["--config", &config, "--out", out.to_str().unwrap()]);
    if !extra.contains(&"--model") {
        args.extend(["--model", FROZEN_MODEL]);
    }
    args.extend(extra);
    let text = run("evgest-classifier", &args);
    assert!(text.contains("judged at each window's end"), "{text}");
    let summary =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let csv = std::fs::read_to_string(out.join("validated.csv")).unwrap();
    (summary, csv)
}

/// The plan-progress column of validated.csv, without the `ignored` rows.
fn progress(csv: &str) -> Vec<String> {
    csv.lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap().to_string())
        .filter(|p| !p.is_empty() && p != "ignored")
        .collect()
}

/// The first default model, kept as a fixture.
const FROZEN_MODEL: &str = "models/test/evgest-v1/evgest-v1.onnx";

const SEQUENCE: [&str; 10] = [
    "idle", "pick", "place", "screw", "idle", "pick", "place", "screw", "screw", "place",
];

#[test]
fn validation_removes_flicker_and_never_adds_a_wrong_action() {
    // 70 % of the events dropped (a less sensitive bias): the raw stream flickers.
    let (summary, csv) = evaluate(
        "validation-degraded",
        &SEQUENCE,
        &["--degrade-dropout", "0.7", "--degrade-seed", "1"],
    );
    let v = &summary["validation"];
    let (raw, val) = (&v["raw"], &v["validated"]);
    let get = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap();
    assert!(
        get(raw, "wrong_episodes") >= 2.0,
        "the degraded raw stream flickers: {raw}"
    );
    assert_eq!(get(val, "wrong_episodes"), 0.0, "{val}");
    let wrong = |s| get(s, "decided") - get(s, "correct");
    assert!(wrong(val) <= wrong(raw), "raw {raw} validated {val}");
    assert_eq!(
        get(val, "transitions_followed"),
        get(raw, "transitions_followed"),
        "every change the raw stream follows, the validated one follows too"
    );
    let added = v["added_delay_ms_mean"].as_f64().unwrap();
    assert!(
        (0.0..=400.0).contains(&added),
        "validation adds a bounded delay: {added} ms"
    );
    // The published names: class names and `uncertain`.
    let states: std::collections::BTreeSet<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(4).unwrap())
        .collect();
    assert!(
        states.contains("uncertain") && states.contains("screw"),
        "{states:?}"
    );
}

#[test]
fn the_stride_2_config_removes_flicker_at_stride_2() {
    let (summary, _) = evaluate_with(
        "evgest-stride2.toml",
        "validation-stride2",
        &SEQUENCE,
        &[
            "--stride",
            "2",
            "--degrade-dropout",
            "0.7",
            "--degrade-seed",
            "1",
        ],
    );
    let v = &summary["validation"];
    assert_eq!(summary["stride"], 2);
    assert_eq!(v["config"]["smoothing"], 2);
    assert!(v["raw"]["wrong_episodes"].as_u64().unwrap() >= 2, "{v}");
    assert_eq!(v["validated"]["wrong_episodes"], 0, "{v}");
    let added = v["added_delay_ms_mean"].as_f64().unwrap();
    assert!((0.0..=300.0).contains(&added), "{added} ms");
    assert!(v["stride_mismatch"].is_null(), "tuned for stride 2: {v}");
}

#[test]
fn a_config_evaluated_at_another_stride_than_tuned_for_says_so() {
    let (summary, _) = evaluate(
        "validation-other-stride",
        &["pick", "place"],
        &["--stride", "2"],
    );
    let why = summary["validation"]["stride_mismatch"].as_str().unwrap();
    assert!(why.contains("tuned for classifier stride 1"), "{why}");
    assert!(why.contains("evgest-stride2.toml"), "{why}");
    // Evaluated all the same: that is how one compares.
    assert!(
        summary["validation"]["validated"]["decided"]
            .as_u64()
            .unwrap()
            > 0
    );
}

#[test]
fn clean_recordings_validate_to_the_same_changes() {
    let (summary, _) = evaluate("validation-clean", &SEQUENCE, &[]);
    let v = &summary["validation"];
    assert_eq!(v["validated"]["wrong_episodes"], 0);
    assert_eq!(
        v["validated"]["transitions_followed"],
        v["raw"]["transitions_followed"]
    );
    assert_eq!(v["config"]["smoothing"], 3);
    assert_eq!(v["config"]["stride"], 1);
    assert!(v["stride_mismatch"].is_null(), "tuned for stride 1: {v}");
}

#[test]
fn plan_followed_twice_predicts_each_next_step() {
    let (summary, csv) = evaluate(
        "plan-follow",
        &["pick", "place", "screw", "pick", "place", "screw"],
        &[],
    );
    assert_eq!(
        progress(&csv),
        [
            "started",
            "advanced",
            "advanced",
            "new_cycle",
            "advanced",
            "advanced"
        ]
    );
    // While each step is in progress the next one is expected.
    for row in csv.lines().skip(1) {
        let f: Vec<&str> = row.split(',').collect();
        let expected = match f[6] {
            "" => "pick",
            "pick" => "place",
            "place" => "screw",
            "screw" => "pick",
            other => panic!("unexpected plan step {other}"),
        };
        assert_eq!(f[7], expected, "{row}");
    }
    let end = &summary["validation"]["plan"]["final"];
    assert_eq!(end["cycles"], 1);
    assert_eq!(end["skipped_total"], 0);
    assert_eq!(end["off_plan_total"], 0);
    assert_eq!(end["expected_next"], "pick");
}

#[test]
fn plan_with_a_skipped_and_a_repeated_step_keeps_its_place() {
    // place left out, then a pause and a second pick before place.
    let (summary, csv) = evaluate(
        "plan-deviate",
        &["pick", "screw", "idle", "pick", "idle", "pick", "place"],
        &[],
    );
    assert_eq!(
        progress(&csv),
        ["started", "skipped:1", "new_cycle", "repeated", "advanced"]
    );
    let end = &summary["validation"]["plan"]["final"];
    assert_eq!(end["skipped_total"], 1);
    assert_eq!(end["step"], "place");
    assert_eq!(end["expected_next"], "screw");
}

#[test]
fn a_plan_naming_an_unknown_class_is_refused() {
    let dir = temp_dir("plan-bad");
    let cfg: PathBuf = dir.join("evgest.toml");
    std::fs::write(&cfg, "[validation]\n[plan]\nsteps = [\"pick\", \"weld\"]\n").unwrap();
    let rec = recording("pick").display().to_string();
    let (code, text) = run_status(
        "evgest-classifier",
        &[
            "offline",
            &rec,
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    assert_ne!(code, 0);
    assert!(
        text.contains("'weld' is not one of the model's classes"),
        "{text}"
    );
}

#[test]
fn the_shipped_default_is_validated_with_most_flicker_removed_and_no_wrong_decision_added() {
    // 70 % of the events dropped: the default's raw stream flickers (11 wrong episodes when
    // measured); the validator removes at least four in five of them (to 1), turns wrong
    // decisions into `uncertain` and follows every change the raw stream follows.
    let (summary, _) = evaluate(
        "validation-default",
        &SEQUENCE,
        &[
            "--model",
            "models/evgest-default/evgest-default.onnx",
            "--degrade-dropout",
            "0.7",
            "--degrade-seed",
            "1",
        ],
    );
    let v = &summary["validation"];
    let (raw, val) = (&v["raw"], &v["validated"]);
    let get = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap();
    assert_eq!(summary["model"], "evgest-default");
    assert!(get(raw, "wrong_episodes") >= 4.0, "{raw}");
    assert!(
        get(val, "wrong_episodes") * 5.0 <= get(raw, "wrong_episodes"),
        "raw {raw} validated {val}"
    );
    let wrong = |s| get(s, "decided") - get(s, "correct");
    assert!(wrong(val) < wrong(raw), "raw {raw} validated {val}");
    assert_eq!(
        get(val, "transitions_followed"),
        get(raw, "transitions_followed")
    );
    let added = v["added_delay_ms_mean"].as_f64().unwrap();
    assert!((0.0..=500.0).contains(&added), "{added} ms (measured 350)");
}
