//! Prophesee `.raw` files: written by faery (PyPI, an encoder no one here wrote) from the
//! bundled recordings, they frame exactly as the recordings do; evgest decodes EVT 3.0 as
//! the `evt3` package (PyPI) does, event for event; and a 1280×720 (IMX636) stream runs the
//! live pipeline, acquire → framer, with the frames of `evgest-framer offline` and the
//! framer's memory bounded.

use evgest_formats::prophesee::{RawWriter, parse_file};
use evgest_formats::recording::Recording;
use evgest_formats::sensor::Sensor;
use evgest_model::training::resample::to_geometry;
use evgest_tests::*;
use std::path::Path;
use std::process::Command;

fn tool(python: &Path, args: &[&str]) -> String {
    let out = Command::new(python)
        .arg(repo().join("tests/tools/prophesee_files.py"))
        .args(args)
        .output()
        .unwrap();
    let text = output_text(&out);
    assert!(out.status.success(), "prophesee_files.py {args:?}:\n{text}");
    text
}

#[test]
fn faery_files_frame_exactly_as_the_recordings() {
    let Some(python) = events_python("faery and evt3") else {
        return;
    };
    let dir = temp_dir("prophesee-faery");
    for class in ["idle", "pick", "place", "screw"] {
        let npy = recording(class);
        let want = offline_frames(&[&npy], &[]);
        for version in ["evt2", "evt3"] {
            let raw = dir.join(format!("{class}-{version}.raw"));
            tool(
                &python,
                &[
                    "write",
                    npy.to_str().unwrap(),
                    raw.to_str().unwrap(),
                    version,
                ],
            );
            let got = offline_frames(&[&raw], &[]);
            assert_eq!(got.tbr, want.tbr, "{class} {version}: TBR images");
            assert_eq!(got.values, want.values, "{class} {version}: model frames");
            assert_eq!(
                got.meta["frames"], want.meta["frames"],
                "{class} {version}: spans"
            );
            // Every event is there, at its own time.
            let a = Recording::open(&raw, Sensor::DAVIS240C).unwrap();
            let b = Recording::open(&npy, Sensor::DAVIS240C).unwrap();
            assert_eq!(a.events, b.events, "{class} {version}: events");
            assert_eq!(a.skipped_words, 0);
        }
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn evgest_decodes_evt3_as_the_evt3_package_does() {
    let Some(python) = events_python("faery and evt3") else {
        return;
    };
    let dir = temp_dir("prophesee-evt3");
    for class in ["pick", "screw"] {
        let raw = dir.join(format!("{class}.raw"));
        let theirs = dir.join(format!("{class}-evt3.npy"));
        tool(
            &python,
            &[
                "write",
                recording(class).to_str().unwrap(),
                raw.to_str().unwrap(),
                "evt3",
            ],
        );
        let said = tool(
            &python,
            &["decode", raw.to_str().unwrap(), theirs.to_str().unwrap()],
        );
        assert!(said.starts_with("240x180 "), "{said}");
        let theirs: ndarray::Array2<i64> = ndarray_npy::read_npy(&theirs).unwrap();
        let ours = parse_file(&std::fs::read(&raw).unwrap(), Sensor::DAVIS240C).unwrap();
        assert_eq!(theirs.shape()[1], ours.events.len(), "{class}: event count");
        for (i, e) in ours.events.iter().enumerate() {
            let col = theirs.column(i);
            assert_eq!(
                [e.x as i64, e.y as i64, e.t, e.on as i64],
                [col[0], col[1], col[2], col[3]],
                "{class}: event {i}"
            );
        }
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// Resident memory of a process, kB.
fn rss_kb(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

#[test]
fn an_hd_stream_runs_the_live_pipeline_with_the_offline_frames() {
    // The pick recording as an IMX636 would see the scene (16 events per DAVIS event),
    // written as EVT 3.0 by evgest's own writer.
    let dir = temp_dir("prophesee-hd");
    let rec = Recording::open(&recording("pick"), Sensor::DAVIS240C).unwrap();
    let hd = to_geometry(&rec.events, Sensor::DAVIS240C, Sensor::IMX636, 7);
    assert_eq!(hd.len(), rec.events.len() * 16);
    let raw = dir.join("pick-hd.raw");
    let mut w = RawWriter::new(std::fs::File::create(&raw).unwrap(), Sensor::IMX636, &[]).unwrap();
    w.events(&hd).unwrap();
    w.finish().unwrap();

    let offline = offline_frames(&[&raw], &["--sensor", "imx636"]);
    assert_eq!(
        offline.tbr.shape()[1..],
        [180, 240],
        "fitted to the default model's grid"
    );
    let fit = &offline.meta["fit"];
    assert_eq!(fit["roi"], "160,0,960,720");
    assert_eq!(fit["scale"], "÷ 4");

    // jAER's words cannot hold 720 rows: acquire says so and names the way that can.
    let (code, text) = run_status("evgest-acquire", &["--sensor", "imx636"]);
    assert_ne!(code, 0);
    assert!(text.contains("--format spif"), "{text}");

    let p = Front::start("hd", &["--format", "spif", "--sensor", "imx636"], &[]);
    let n = offline.values.shape()[0];
    let sender = std::thread::spawn({
        let (raw, to) = (raw.clone(), p.to.clone());
        move || {
            run(
                "evgest-acquire",
                &[
                    "replay",
                    raw.to_str().unwrap(),
                    "--sensor",
                    "imx636",
                    "--as",
                    "spif",
                    "--to",
                    &to,
                ],
            )
        }
    });
    let live = collect(&p.prefix, |r| r.headers.len() >= n + 3);
    sender.join().unwrap();
    assert_same_frames(&live, &offline, true);
    for h in &live.headers {
        assert_eq!((h.tbr_width, h.tbr_height), (240, 180));
    }
    assert_eq!(counter(&live, 1, "drop_outside_sensor"), 0);
    assert_eq!(counter(&live, 1, "events"), hd.len() as u64);
    // The ROI leaves out nothing here: the recording's image fills it.
    assert_eq!(counter(&live, 2, "cropped_outside_roi"), 0);
    assert_eq!(counter(&live, 2, "drop_late_events"), 0);
    // The framer's memory: bounded by the frames service and one HD event batch, not by
    // the stream (docs/ARCHITECTURE.md, "Any geometry", states the bound).
    let rss = rss_kb(p.framer.pid());
    assert!(rss < 256 * 1024, "framer resident memory {rss} kB");
    eprintln!("framer resident memory after an HD stream: {rss} kB");
    p.stop();
    std::fs::remove_dir_all(dir).unwrap();
}
