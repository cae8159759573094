//! `evgest-framer offline`: recordings → `tbr.npy` (u8 [n, H, W]) and `frames.npy`
//! (f32 [n, 64, 64, 3]) through the same pipeline as the live framer.

use crate::FrameArgs;
use anyhow::{Context, Result};
use evgest_formats::files::open_all;
use evgest_formats::recording::concatenate;
use evgest_frames::frame_events_fitted;
use evgest_pipeline::camera::SensorArgs;
use evgest_wire::FRAME_SIDE;
use ndarray::{Array3, Array4};
use ndarray_npy::write_npy;
use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct OfflineArgs {
    /// Recordings (.npy, .aedat, .aedat4 or .mcap with events), joined back to back as the replayer joins them.
    #[arg(required = true, value_name = "RECORDING")]
    pub recordings: Vec<PathBuf>,
    /// Output folder for tbr.npy, frames.npy and frames.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub camera: SensorArgs,
    /// Sensor time between recordings, µs (as the replayer's --gap-us).
    #[arg(long, default_value_t = 0, value_name = "US")]
    pub gap_us: i64,
    #[command(flatten)]
    pub frame: FrameArgs,
}

pub fn run(args: OfflineArgs) -> Result<()> {
    let tbr = args.frame.tbr()?;
    let accumulation = args.frame.accumulation()?;
    let sensor = args.camera.sensor();
    let fit = args.frame.fit(sensor)?;
    let recordings = open_all(&args.recordings, sensor)?;
    let (events, segments) = concatenate(&recordings, args.gap_us);
    let frames = frame_events_fitted(
        &events,
        sensor,
        fit,
        tbr,
        accumulation,
        args.frame.channel_order,
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let n = frames.len();
    let (h, w) = (frames.height as usize, frames.width as usize);
    let grey = Array3::from_shape_vec((n, h, w), frames.tbr.clone())?;
    let values = Array4::from_shape_vec((n, FRAME_SIDE, FRAME_SIDE, 3), frames.values.clone())?;
    write_npy(args.out.join("tbr.npy"), &grey).context("writing tbr.npy")?;
    write_npy(args.out.join("frames.npy"), &values).context("writing frames.npy")?;
    let meta = serde_json::json!({
        "sensor": sensor.name(),
        "fit": {"roi": fit.roi().to_string(), "scale": fit.describe_scale(), "grid": [w, h]},
        "tbr": tbr,
        "accumulation": accumulation,
        "channel_order": args.frame.channel_order,
        "frames": frames.spans.iter().map(|(s, e, c)| serde_json::json!({"t_start": s, "t_end": e, "events": c})).collect::<Vec<_>>(),
        "segments": segments.iter().map(|s| serde_json::json!({"source": s.source, "t_start": s.t_start, "t_end": s.t_end})).collect::<Vec<_>>(),
    });
    std::fs::write(
        args.out.join("frames.json"),
        serde_json::to_string_pretty(&meta)?,
    )?;
    eprintln!(
        "evgest-framer offline: {} events → {n} frames ({}×{} TBR, 64×64×3 model frames, accumulation: {}) in {}",
        events.len(),
        w,
        h,
        accumulation.describe(),
        args.out.display()
    );
    Ok(())
}
