//! `evgest-monitor plot TRACE.csv… --out DIR`: the paper's figures from recorded traces.
//!
//! - `steps.png` (Fig. 8): mean time per step and cycle, for every stage, of the first trace;
//! - `queue.png` (Fig. 9, left): the classifier's input backlog over time, one line per trace
//!   (record one trace at stride 1 and one at stride 2 to compare overlaps);
//! - `cycle.png` (Fig. 9, right): the classifier's cycle time against the frame period.

use crate::trace_csv::{Row, read};
use anyhow::{Result, bail};
use evgest_plot::{bar_chart_png, line_chart_png};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct PlotArgs {
    /// Trace files written with `evgest-monitor --record`.
    #[arg(required = true, value_name = "TRACE.csv")]
    pub traces: Vec<PathBuf>,
    /// Names of the traces in the legends (default: the file names).
    #[arg(long, value_delimiter = ',')]
    pub labels: Vec<String>,
    /// The frame period drawn as the real-time limit, ms.
    #[arg(long, default_value_t = 100.0)]
    pub frame_period_ms: f64,
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Per cycle of one stage: (seconds since the trace start, backlog, µs of `step`).
fn series(rows: &[Row], stage: &str, step: &str) -> Vec<(f64, f64, f64)> {
    let t0 = rows.first().map(|r| r.wall_s).unwrap_or(0.0);
    rows.iter()
        .filter(|r| r.stage == stage && r.step == step)
        .map(|r| (r.wall_s - t0, r.backlog as f64, r.us as f64))
        .collect()
}

/// (seconds since the start, cycle time in ms) of the classifier cycles that ran the network.
fn classification_cycles(rows: &[Row]) -> Vec<(f64, f64)> {
    let t0 = rows.first().map(|r| r.wall_s).unwrap_or(0.0);
    let ran: std::collections::BTreeSet<(u32, u64)> = rows
        .iter()
        .filter(|r| r.stage == "classifier" && r.step == "classification" && r.us > 0.0)
        .map(|r| (r.pid, r.cycle))
        .collect();
    rows.iter()
        .filter(|r| r.stage == "classifier" && r.step == "cycle" && ran.contains(&(r.pid, r.cycle)))
        .map(|r| (r.wall_s - t0, r.us as f64 / 1e3))
        .collect()
}

pub fn run(args: PlotArgs) -> Result<()> {
    let traces: Vec<Vec<Row>> = args.traces.iter().map(|p| read(p)).collect::<Result<_>>()?;
    if traces.iter().all(|t| t.is_empty()) {
        bail!(
            "the traces hold no rows; record one with `evgest-monitor --record trace.csv` while the pipeline runs"
        );
    }
    let labels: Vec<String> = (0..traces.len())
        .map(|i| {
            args.labels.get(i).cloned().unwrap_or_else(|| {
                args.traces[i]
                    .file_stem()
                    .unwrap()
                    .to_string_lossy()
                    .into_owned()
            })
        })
        .collect();
    std::fs::create_dir_all(&args.out)?;

    // Fig. 8: the mean of each step over the cycles in which it ran (a frame is processed
    // only in the cycles that complete one), in µs.
    let mut means: BTreeMap<(usize, String, String), (f64, u64)> = BTreeMap::new();
    let order = |s: &str| {
        ["acquire", "framer", "classifier"]
            .iter()
            .position(|x| *x == s)
            .unwrap_or(9)
    };
    for r in traces[0].iter().filter(|r| r.us > 0.0) {
        let e = means
            .entry((order(&r.stage), r.stage.clone(), r.step.clone()))
            .or_default();
        e.0 += r.us as f64;
        e.1 += 1;
    }
    let bars: Vec<(String, f64)> = means
        .iter()
        .map(|((_, stage, step), (sum, n))| (format!("{stage} {step}"), sum / *n as f64))
        .collect();
    let bars: Vec<(&str, f64)> = bars.iter().map(|(n, v)| (n.as_str(), *v)).collect();
    bar_chart_png(
        &args.out.join("steps.png"),
        &format!("Time per step, mean per cycle that runs it ({})", labels[0]),
        "µs",
        &bars,
    )?;

    let queue: Vec<(&str, Vec<(f64, f64)>)> = traces
        .iter()
        .zip(&labels)
        .map(|(t, l)| {
            (
                l.as_str(),
                series(t, "classifier", "cycle")
                    .into_iter()
                    .map(|(x, b, _)| (x, b))
                    .collect(),
            )
        })
        .collect();
    line_chart_png(
        &args.out.join("queue.png"),
        "Classifier input queue",
        "time (s)",
        "frames waiting",
        &queue,
        &[],
    )?;

    // Fig. 9 (right): the cycles that classified a window, against the frame period.
    let cycle: Vec<(&str, Vec<(f64, f64)>)> = traces
        .iter()
        .zip(&labels)
        .map(|(t, l)| (l.as_str(), classification_cycles(t)))
        .collect();
    line_chart_png(
        &args.out.join("cycle.png"),
        "Classifier cycle time against the frame period",
        "time (s)",
        "cycle time (ms)",
        &cycle,
        &[("frame period", args.frame_period_ms)],
    )?;
    eprintln!(
        "evgest-monitor plot: wrote steps.png, queue.png and cycle.png to {}",
        args.out.display()
    );
    Ok(())
}
