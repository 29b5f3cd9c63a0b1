//! A run in this process ([`shoal_core::sim::run_in_process`]) writing its rows straight into
//! the results directory; and [`in_process_into`], one such run with its summary, what a
//! sweep and the benchmark run many of.

use crate::finish::{write_summary, write_views, ExecutionEnd};
use crate::options::How;
use crate::progress::RunProgress;
use anyhow::{Context, Result};
use shoal_base::output::{AtomicFile, OutputDir};
use shoal_core::scenario::Scenario;
use shoal_core::sim::{self, RowSink};
use std::time::Instant;

/// What [`in_process_into`] writes beside a run's CSV files and `summary.json`.
#[derive(Debug, Clone, Copy)]
pub enum InProcessWrites<'a> {
    /// Nothing more: the measurement's own runs (`shoal bench`).
    RowsAndSummary,
    /// What `shoal run --mode in-process --quiet` writes: `scenario.toml` (this text),
    /// `run.mcap`, the plots and `report.html` (a sweep keeps the runs asked for this way).
    AsRun {
        /// The scenario's text.
        scenario_text: &'a str,
    },
}

/// One in-process run of `sc` into `out_path` (replaced if it exists): the CSV files,
/// `summary.json` and what `writes` says.
pub fn in_process_into(
    sc: &Scenario,
    out_path: &std::path::Path,
    writes: InProcessWrites,
) -> Result<()> {
    let out = OutputDir::prepare(out_path, true)?;
    if let InProcessWrites::AsRun { scenario_text } = writes {
        out.write("scenario.toml", scenario_text.as_bytes())?;
    }
    let progress = RunProgress::new(sc, true);
    let started = Instant::now();
    let end = ExecutionEnd::without_processes(run_in_process(sc, &out, &progress));
    write_summary(sc, &out, &How::in_process(), started.elapsed(), &end)?;
    match writes {
        InProcessWrites::AsRun { .. } => write_views(out.path(), end.outcome, true)?,
        InProcessWrites::RowsAndSummary => end.outcome?,
    }
    Ok(())
}

struct FileSink {
    trajectory: AtomicFile,
    formation: AtomicFile,
}

impl RowSink for FileSink {
    fn trajectory(&mut self, text: &str) -> std::io::Result<()> {
        self.trajectory
            .write_all(text.as_bytes())
            .map_err(std::io::Error::other)
    }
    fn formation(&mut self, text: &str) -> std::io::Result<()> {
        self.formation
            .write_all(text.as_bytes())
            .map_err(std::io::Error::other)
    }
}

/// Runs `sc` in this process into `out`'s `trajectory.csv` and `formation.csv`. Rows up to a
/// failure are kept (`summary.json` then says "failed"): they are what the user needs to see
/// why it failed.
pub fn run_in_process(sc: &Scenario, out: &OutputDir, progress: &RunProgress) -> Result<()> {
    let mut sink = FileSink {
        trajectory: out.create("trajectory.csv")?,
        formation: out.create("formation.csv")?,
    };
    let mut laws = crate::laws::laws_for(sc)?;
    let result = sim::run_in_process(sc, &mut laws, &mut sink, &mut |k, step| {
        progress.step(k, step)
    });
    sink.trajectory.commit()?;
    sink.formation.commit()?;
    result.context("in-process run")
}
