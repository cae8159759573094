//! `--record trace.csv`: every processing cycle of every stage, one row per step, in long
//! form (`wall_s, stage, instance, pid, cycle, backlog, lag_us, step, us`) so stages with
//! different steps share one file. `evgest-monitor plot` reads it back.

use anyhow::{Context, Result};
use evgest_wire::TraceRecord;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One row of the trace file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Row {
    pub wall_s: f64,
    pub stage: String,
    pub instance: String,
    pub pid: u32,
    pub cycle: u64,
    pub backlog: u32,
    pub lag_us: i64,
    pub step: String,
    pub us: f32,
}

pub struct Recorder {
    out: csv::Writer<std::fs::File>,
    pub rows: u64,
}

impl Recorder {
    pub fn create(path: &Path) -> Result<Recorder> {
        let out =
            csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Recorder { out, rows: 0 })
    }

    pub fn record(&mut self, r: &TraceRecord) -> Result<()> {
        for (step, us) in r.steps() {
            self.out.serialize(Row {
                wall_s: r.wall_ns as f64 / 1e9,
                stage: r.stage.name().to_string(),
                instance: r.instance.as_str().to_string(),
                pid: r.pid,
                cycle: r.cycle,
                backlog: r.backlog,
                lag_us: r.lag_us,
                step: step.to_string(),
                us,
            })?;
            self.rows += 1;
        }
        Ok(())
    }

    pub fn flush(&mut self) -> Result<()> {
        Ok(self.out.flush()?)
    }
}

/// Reads a trace file written by [`Recorder`].
pub fn read(path: &Path) -> Result<Vec<Row>> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("opening {}", path.display()))?;
    r.deserialize()
        .enumerate()
        .map(|(i, row)| {
            row.with_context(|| {
                format!("{}: row {}: not an evgest trace row", path.display(), i + 2)
            })
        })
        .collect()
}
