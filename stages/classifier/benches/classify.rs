//! One classification of one window by the default model, single thread (tract's default).
//!
//! `cargo bench -p evgest-classifier --bench classify`; `EVGEST_BENCH_QUICK=1` for a short
//! run (CI). Results: docs/PERFORMANCE.md.

use criterion::{Criterion, criterion_group, criterion_main};
use evgest_classifier::{Inference, Network, WindowKey};
use ndarray::{Array2, Array5};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

fn quick() -> bool {
    std::env::var_os("EVGEST_BENCH_QUICK").is_some_and(|v| v == "1")
}

/// `EVGEST_BENCH_QUICK=1`: 10 samples in 1 s, for CI; otherwise 30 samples in 10 s (a
/// classification takes milliseconds, so criterion's 100 samples would take minutes).
fn config() -> Criterion {
    let c = Criterion::default();
    if quick() {
        c.sample_size(10)
            .measurement_time(Duration::from_secs(1))
            .warm_up_time(Duration::from_millis(300))
            .nresamples(10_000)
    } else {
        c.sample_size(30).measurement_time(Duration::from_secs(10))
    }
}

fn model_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/evgest-default")
}

fn classify(c: &mut Criterion) {
    let dir = model_dir();
    let mut net = Network::load(&dir.join("evgest-default.onnx")).expect("the default model");
    let windows: Array5<f32> =
        ndarray_npy::read_npy(dir.join("parity_windows.npy")).expect("parity windows");
    let keras: Array2<f32> =
        ndarray_npy::read_npy(dir.join("parity_keras_outputs.npy")).expect("parity outputs");
    let frames: Vec<Vec<f32>> = windows
        .outer_iter()
        .next()
        .expect("one stored window")
        .outer_iter()
        .map(|f| f.iter().copied().collect())
        .collect();
    // The bench runs the real thing: the first window gives what Keras gave.
    let got = net
        .classify(frames.iter().map(|f| f.as_slice()), false)
        .unwrap();
    for (g, k) in got.iter().zip(keras.row(0)) {
        assert!(
            (g - k).abs() <= 1e-4,
            "tract {got:?} vs Keras {:?}",
            keras.row(0)
        );
    }

    c.bench_function("classify/evgest-default", |b| {
        b.iter(|| {
            net.classify(black_box(&frames).iter().map(|f| f.as_slice()), false)
                .unwrap()
        })
    });

    // Incremental inference in its steady state: an endless run of frames (the stored
    // windows back to back, repeated), a window every `stride` frames, each reusing what the
    // previous ones computed.
    assert!(
        matches!(net.inference, Inference::Incremental { .. }),
        "the default model streams: {}",
        net.inference
    );
    let sequence: Vec<Vec<f32>> = windows
        .outer_iter()
        .flat_map(|w| {
            w.outer_iter()
                .map(|f| f.iter().copied().collect::<Vec<f32>>())
                .collect::<Vec<_>>()
        })
        .collect();
    for stride in [2usize, 1] {
        let sequence = &sequence;
        let mut first = 0u64;
        let mut worker = net.worker();
        c.bench_function(
            &format!("classify/evgest-default/incremental-stride{stride}"),
            |b| {
                b.iter(|| {
                    let picked: Vec<&[f32]> = (first..first + 15)
                        .map(|i| sequence[i as usize % sequence.len()].as_slice())
                        .collect();
                    let key = WindowKey { run: 0, first };
                    first += stride as u64;
                    worker
                        .classify_window(Some(key), black_box(&picked), false)
                        .unwrap()
                })
            },
        );
    }
}

criterion_group! {
    name = benches;
    config = config();
    targets = classify
}
criterion_main!(benches);
