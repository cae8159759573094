//! The dataset builder frames recordings through the live framer's code: a training window
//! equals the frames `evgest-framer offline` makes of the same recording, bit for bit.

use evgest_tests::*;
use ndarray::{Array1, Array5, Axis, s};
use ndarray_npy::read_npy;
use std::path::Path;

/// What `evgest-framer dataset ROOT --out OUT ARGS` wrote: training windows and labels,
/// and the manifest.
fn build(root: &Path, out: &Path, args: &[&str]) -> (Array5<f32>, Array1<i64>, serde_json::Value) {
    let mut all = vec![
        "dataset",
        root.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    all.extend(args);
    run("evgest-framer", &all);
    let x = read_npy(out.join("train_x.npy")).unwrap();
    let y = read_npy(out.join("train_y.npy")).unwrap();
    let manifest =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    (x, y, manifest)
}

#[test]
fn training_windows_are_live_frames_and_the_split_is_in_time() {
    let out = temp_dir("dataset");
    let root = repo().join("data/edat24");
    let (x, y, manifest) = build(
        &root,
        &out,
        &[
            "--classes",
            "screw,idle",
            "--balance",
            "false",
            "--test-fraction",
            "0.3",
        ],
    );
    let tx: Array5<f32> = read_npy(out.join("test_x.npy")).unwrap();
    assert_eq!(manifest["classes"], serde_json::json!(["screw", "idle"]));
    assert_eq!(&x.shape()[1..], &[15, 64, 64, 3]);
    assert_eq!(x.shape()[0], y.len());
    assert!(
        tx.shape()[0] > 0,
        "the last 30 % of each recording gives test windows"
    );
    // Screw (class 0): 3.38 s → the first 70 % is 24 frames → 10 windows at step 1.
    let screw_windows = y.iter().filter(|&&c| c == 0).count();
    assert_eq!(screw_windows, 10);
    assert_eq!(manifest["counts"]["screw"]["train"], 10);

    let offline = offline_frames(&[&recording("screw")], &[]);
    // The cut at 70 % (2.37 s) falls inside frame 23, so windows 0..=8 lie wholly before it.
    for w in [0usize, 8] {
        let window = x.index_axis(Axis(0), w);
        let want = offline.values.slice(s![w..w + 15, .., .., ..]);
        assert!(
            window == want,
            "training window {w} differs from the offline frames {w}..{}",
            w + 15
        );
    }
}

#[test]
fn dv_recordings_in_class_folders_make_windows_too() {
    // A DAVIS346 recording from iniVation DV (AEDAT 4.0), as a user's own class folders.
    let root = temp_dir("dataset-dv");
    let dv = repo().join("crates/formats/tests/fixtures/aedat4/test_data.aedat4");
    for class in ["pick", "place"] {
        std::fs::create_dir_all(root.join(class)).unwrap();
        std::fs::copy(&dv, root.join(class).join("take-01.aedat4")).unwrap();
    }
    let out = temp_dir("dataset-dv-out");
    let (x, y, manifest) = build(&root, &out, &["--sensor", "davis346", "--balance", "false"]);
    assert_eq!(manifest["classes"], serde_json::json!(["pick", "place"]));
    assert!(
        y.iter().any(|&c| c == 0) && y.iter().any(|&c| c == 1),
        "{y}"
    );
    // The first training window is the offline frames of the same file.
    let offline = offline_frames(&[&dv], &["--sensor", "davis346"]);
    let want = offline.values.slice(s![0..15, .., .., ..]);
    assert!(
        x.index_axis(Axis(0), 0) == want,
        "window 0 differs from offline frames 0..15"
    );
    let _ = std::fs::remove_dir_all(root);
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn a_synthetic_corpus_says_so_and_holds_out_whole_recordings_and_transitions() {
    let dir = temp_dir("synthetic");
    let corpus = dir.join("corpus");
    run(
        "evgest-framer",
        &[
            "synthesize",
            repo().join("data/edat24").to_str().unwrap(),
            "--out",
            corpus.to_str().unwrap(),
            "--per-class",
            "2",
            "--base",
            "mirror",
            "--vary",
            "none",
            "--train-part-only",
        ],
    );
    let note = std::fs::read_to_string(corpus.join("SYNTHETIC.md")).unwrap();
    assert!(
        note.contains("SYNTHETIC: not data") && note.contains("first 70 %"),
        "{note}"
    );
    assert!(
        std::fs::read_to_string(corpus.join("SOURCE-README.md"))
            .unwrap()
            .contains("CC BY-SA")
    );
    // A copy of the training part only: shorter than the recording, EDAT24's layout.
    let real = evgest_formats::recording::Recording::open(
        &recording("screw"),
        evgest_formats::sensor::Sensor::DAVIS240C,
    )
    .unwrap();
    let copy = evgest_formats::recording::Recording::open(
        &corpus.join("screw/synthetic_1_events.npy"),
        evgest_formats::sensor::Sensor::DAVIS240C,
    )
    .unwrap();
    let span =
        |r: &evgest_formats::recording::Recording| r.events.last().unwrap().t - r.events[0].t;
    assert!(
        span(&copy) < span(&real) * 8 / 10,
        "{} vs {}",
        span(&copy),
        span(&real)
    );
    assert!(corpus.join("screw/synthetic_2_labels.csv").exists());

    // --list names every recording; one is held out whole.
    let list = run(
        "evgest-framer",
        &["dataset", corpus.to_str().unwrap(), "--list"],
    );
    assert_eq!(
        list.lines().filter(|l| l.contains("synthetic_")).count(),
        8,
        "{list}"
    );
    let out = dir.join("fold");
    let held = corpus.join("pick/synthetic_2_events.npy");
    let (x, y, manifest) = build(
        &corpus,
        &out,
        &[
            "--split",
            "recording",
            "--hold-out",
            held.to_str().unwrap(),
            "--transitions",
            "10",
        ],
    );
    let test_y: Array1<i64> = read_npy(out.join("test_y.npy")).unwrap();
    assert!(
        !test_y.is_empty() && test_y.iter().all(|&c| c == 1),
        "only the held-out pick is test"
    );
    let sources = manifest["sources"].as_array().unwrap();
    let test_sources: Vec<&str> = sources
        .iter()
        .filter(|s| s["test"] == true)
        .map(|s| s["source"].as_str().unwrap())
        .collect();
    assert_eq!(test_sources, vec![held.to_str().unwrap()]);
    // Transition windows: soft targets that sum to one, two classes each.
    let p: ndarray::Array2<f32> = read_npy(out.join("train_p.npy")).unwrap();
    assert_eq!(p.nrows(), x.len_of(Axis(0)));
    assert_eq!(p.nrows(), y.len());
    let mixed: Vec<_> = p
        .rows()
        .into_iter()
        .filter(|r| r.iter().all(|&v| v < 1.0))
        .collect();
    assert_eq!(mixed.len(), 10);
    for r in mixed {
        assert!((r.sum() - 1.0).abs() < 1e-6 && r.iter().filter(|&&v| v > 0.0).count() == 2);
    }
    // A fold without its held-out recording, or naming one that is not there: refused.
    let fold = |extra: &[&str]| {
        let mut args = vec![
            "dataset",
            corpus.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(["--split", "recording"]);
        args.extend(extra);
        run_status("evgest-framer", &args)
    };
    let (code, text) = fold(&[]);
    assert!(code != 0 && text.contains("needs --hold-out"), "{text}");
    let (code, text) = fold(&["--hold-out", "nothing-like-this"]);
    assert!(code != 0 && text.contains("no recording under"), "{text}");
}
