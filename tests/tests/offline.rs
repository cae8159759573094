//! `evgest-classifier offline` on the bundled recordings back to back, with the default
//! trained model: per-window CSV, summary, confusion matrix and the timeline picture.

use evgest_tests::*;

#[test]
fn offline_evaluation_writes_windows_summary_and_timeline() {
    let out = temp_dir("offline-eval");
    let recs = recording_args();
    let mut args: Vec<&str> = vec!["offline"];
    args.extend(recs.iter().map(|s| s.as_str()));
    args.extend(["--out", out.to_str().unwrap()]);
    let text = run("evgest-classifier", &args);
    assert!(
        text.contains("accuracy") && text.contains("truth\\pred"),
        "{text}"
    );

    let offline = offline_frames(
        &recs.iter().map(std::path::Path::new).collect::<Vec<_>>(),
        &[],
    );
    let n_frames = offline.values.shape()[0];
    let csv = std::fs::read_to_string(out.join("windows.csv")).unwrap();
    // The windows are classified on every core; one thread gives the same file, byte for byte.
    let one = temp_dir("offline-eval-1-thread");
    let mut args1: Vec<&str> = vec!["offline", "--threads", "1"];
    args1.extend(recs.iter().map(|s| s.as_str()));
    args1.extend(["--out", one.to_str().unwrap()]);
    assert!(run("evgest-classifier", &args1).contains("on each of 1 threads"));
    assert_eq!(
        std::fs::read_to_string(one.join("windows.csv")).unwrap(),
        csv
    );
    // Incremental inference (the default model has streaming parts) against the full
    // window, the reference: every window of the four recordings within 1e-4, at stride 1
    // and at stride 2 (where windows reuse other steps).
    let full_dir = temp_dir("offline-eval-full");
    let mut full_args: Vec<&str> = vec!["offline", "--inference", "full"];
    full_args.extend(recs.iter().map(|s| s.as_str()));
    full_args.extend(["--out", full_dir.to_str().unwrap()]);
    assert!(run("evgest-classifier", &full_args).contains("--inference full"));
    let full = std::fs::read_to_string(full_dir.join("windows.csv")).unwrap();
    let stride2_dir = temp_dir("offline-eval-stride2");
    let mut stride2_args: Vec<&str> = vec![
        "offline",
        "--stride",
        "2",
        "--inference",
        "incremental",
        "--audit-every",
        "5",
    ];
    stride2_args.extend(recs.iter().map(|s| s.as_str()));
    stride2_args.extend(["--out", stride2_dir.to_str().unwrap()]);
    run("evgest-classifier", &stride2_args);
    let stride2 = std::fs::read_to_string(stride2_dir.join("windows.csv")).unwrap();
    // Every fifth incremental window was computed whole as well: none differed.
    let audited: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(stride2_dir.join("summary.json")).unwrap())
            .unwrap();
    let audits = &audited["stream_audits"];
    assert!(audits["done"].as_u64().unwrap() >= 6, "{audits}");
    assert_eq!(audits["mismatches"], 0, "{audits}");
    let reference = window_probabilities(&full);
    let (mut compared, mut worst) = (0, 0.0f64);
    for (first, got) in window_probabilities(&csv)
        .into_iter()
        .chain(window_probabilities(&stride2))
    {
        for ((_, g), (_, w)) in got.iter().zip(&reference[&first]) {
            worst = worst.max((g - w).abs());
        }
        compared += 1;
    }
    assert!(
        worst <= 1e-4,
        "incremental vs full window: max abs diff {worst}"
    );
    assert!(
        compared + 4 >= reference.len() + reference.len() / 2,
        "{compared} windows"
    );
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    // Stride 1: one window per frame from the 15th on.
    assert_eq!(rows.len(), n_frames - 14);
    assert!(csv.starts_with("window_start_us,window_end_us,first_frame,last_frame,predicted,truth,p_idle,p_pick,p_place,p_screw"));
    let truths: std::collections::BTreeSet<&str> =
        rows.iter().map(|r| r.split(',').nth(5).unwrap()).collect();
    for c in ["idle", "pick", "place", "screw"] {
        assert!(
            truths.contains(c),
            "ground truth from the folder names covers {c}"
        );
    }

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["model"], "evgest-default");
    assert_eq!(summary["trained"], true);
    assert!(
        summary["inference"]
            .as_str()
            .unwrap()
            .starts_with("incremental"),
        "{}",
        summary["inference"]
    );
    let confusion = summary["confusion"].as_array().unwrap();
    let total: u64 = confusion
        .iter()
        .flat_map(|r| r.as_array().unwrap())
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(total as usize, rows.len());
    assert!(
        summary["realtime_factor"].as_f64().unwrap() > 1.0,
        "offline runs faster than real time"
    );

    let png = std::fs::read(out.join("timeline.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn offline_evaluation_reads_a_continuous_labels_file() {
    let dir = temp_dir("labels");
    let labels = dir.join("labels.csv");
    // The screw recording labelled as idle for its first second, screw after
    // (its timestamps start at 0).
    std::fs::write(&labels, "idle, 0, 1000000\nscrew, 1000000, 3400000\n").unwrap();
    let out = dir.join("out");
    run(
        "evgest-classifier",
        &[
            "offline",
            recording("screw").to_str().unwrap(),
            "--labels",
            labels.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let csv = std::fs::read_to_string(out.join("windows.csv")).unwrap();
    let truth: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|r| r.split(',').nth(5).unwrap())
        .collect();
    // A 1.5 s window starting at s overlaps idle by 1 − s and screw by 0.5 + s seconds:
    // the windows starting at 0, 0.1 and 0.2 s are idle, the rest screw.
    assert_eq!(
        truth.iter().filter(|&&t| t == "idle").count(),
        3,
        "{truth:?}"
    );
    assert!(truth[3..].iter().all(|&t| t == "screw"), "{truth:?}");
    let (code, text) = run_status(
        "evgest-classifier",
        &[
            "offline",
            recording("screw").to_str().unwrap(),
            "--labels",
            "/nonexistent.csv",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_eq!(code, 2);
    assert!(text.contains("/nonexistent.csv"), "{text}");
}

#[test]
fn robustness_compares_models_on_the_same_perturbed_held_out_windows() {
    let out = temp_dir("robustness");
    let root = repo().join("data/edat24");
    let text = run(
        "evgest-classifier",
        &[
            "robustness",
            root.to_str().unwrap(),
            "--model",
            "models/evgest-default/evgest-default.onnx",
            "--model",
            "models/test/untrained-ndhwc.onnx",
            "--perturb",
            "clean",
            "--perturb",
            "mirror+speed=1.4",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(text.contains("| `mirror+speed=1.4` |"), "{text}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("robustness.json")).unwrap())
            .unwrap();
    let rows = json["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let windows =
        |row: usize, model: usize| rows[row]["models"][model]["windows"].as_u64().unwrap();
    // Both models see the same windows; a faster gesture fits more padded windows.
    assert_eq!(windows(0, 0), windows(0, 1));
    assert_eq!(windows(1, 0), windows(1, 1));
    assert!(windows(1, 0) > windows(0, 0));
    // The clean row is the held-out parts: the last 30 % of each recording, step 1.
    let confusion = &rows[0]["models"][0]["confusion"];
    let per_class: Vec<u64> = (0..4)
        .map(|c| {
            confusion[c]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .sum()
        })
        .collect();
    assert_eq!(per_class.iter().sum::<u64>(), windows(0, 0));
    assert!(per_class.iter().all(|&n| n > 0), "{per_class:?}");
    let (code, text) = run_status(
        "evgest-classifier",
        &[
            "robustness",
            root.to_str().unwrap(),
            "--perturb",
            "mirrors",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(
        code != 0 && text.contains("unknown term 'mirrors'"),
        "{text}"
    );
}
