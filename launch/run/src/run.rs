//! One run of a scenario, end to end ([`run`]): its options checked against the scenario
//! before anything is written ([`crate::checked::Checked`]), the results directory prepared, the mode
//! executed (in this process, or as a fleet of processes: [`crate::multi`]), then
//! `summary.json` (from the CSV files as written), `run.mcap`, the plots and `report.html`.

use crate::checked::Checked;
use crate::finish::{write_summary, write_views, ExecutionEnd, RunOutcome};
use crate::options::{How, RunOptions};
use crate::progress::RunProgress;
use anyhow::{Context, Result};
use shoal_base::error::BadInput;
use shoal_base::mode::Mode;
use shoal_base::output::OutputDir;
use shoal_core::scenario::Scenario;
use std::time::Instant;

/// Runs `sc` as `opts` says and writes its results (see the module doc). A run that fails
/// after it started keeps what it logged (its summary says `failed`) and returns the error.
pub fn run(sc: &Scenario, opts: &RunOptions) -> Result<RunOutcome> {
    let checked = Checked::new(sc, opts)?;
    let out = OutputDir::prepare(&opts.out, opts.force).map_err(|e| BadInput(format!("{e:#}")))?;
    // After every check: the placement probe starts processes.
    let how = How::choose(opts.mode, opts.time_scale, opts.pin, sc.n());
    // The run's own copy: the children read it (editing the source mid-run changes nothing),
    // and the results say what they are of.
    let source =
        std::fs::read(&sc.source).with_context(|| format!("reading {}", sc.source.display()))?;
    out.write("scenario.toml", &source)?;
    let progress = RunProgress::new(sc, opts.quiet);
    let started = Instant::now();
    let end = match opts.mode {
        Mode::InProcess => {
            ExecutionEnd::without_processes(crate::in_process::run_in_process(sc, &out, &progress))
        }
        Mode::Lockstep | Mode::Realtime => {
            crate::multi::run_multi(sc, &out, (opts, &checked, &how), &progress)?
        }
    };
    let wall = started.elapsed();
    progress.finish();
    let summary = write_summary(sc, &out, &how, wall, &end)?;
    write_views(out.path(), end.outcome, opts.plots)?;
    Ok(RunOutcome {
        out: out.path().to_owned(),
        summary,
    })
}
