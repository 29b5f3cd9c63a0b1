//! The sweep case of `shoal bench`: a 100-run sweep of the paper's hexagon (200 s each) on one
//! thread and on every CPU, beside the in-process run of the same scenario alone
//! (`shoal run --mode in-process --no-plots`: rows and summary written), measured in one run
//! so that the ratios are of one machine at one time: three rounds of the three, the round of
//! the median speedup reported.
//! `--quick`: 8 runs of a 20 s cut, once.

use anyhow::{Context, Result};
use serde::Serialize;
use shoal_sweep::sweep_file::{RunSpec, Sweep};
use shoal_sweep::sweep_run::run_runs;
use std::path::Path;
use std::time::Instant;

/// What the sweep case measured.
#[derive(Debug, Clone, Serialize)]
pub struct SweepBench {
    /// Runs in the sweep.
    pub runs: usize,
    /// Simulated seconds per run.
    pub duration_s: f64,
    /// Threads of the parallel sweep (every CPU).
    pub threads: usize,
    /// Wall time of the sweep on one thread, s.
    pub one_thread_s: f64,
    /// Wall time of the sweep on every CPU, s.
    pub all_threads_s: f64,
    /// `one_thread_s / all_threads_s`.
    pub speedup: f64,
    /// Wall time of the in-process run alone (rows and summary written, no plots), s.
    pub in_process_run_s: f64,
    /// One run inside the sweep (one thread), s: `one_thread_s / runs`.
    pub sweep_run_s: f64,
    /// `in_process_run_s / sweep_run_s`: how much cheaper a run is inside a sweep.
    pub in_sweep_advantage: f64,
    /// Runs per second of the parallel sweep, and of the in-process run alone.
    pub sweep_runs_per_s: f64,
    /// `1 / in_process_run_s`.
    pub in_process_runs_per_s: f64,
}

/// Runs the sweep case in `dir` (its scenario and sweep files, and the in-process run's
/// results, go there).
pub fn measure(dir: &Path, quick: bool) -> Result<SweepBench> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let (runs, duration_s) = if quick { (8, 20.0) } else { (100, 200.0) };
    let base = include_str!("../../../scenarios/hexagon.toml").replace(
        "duration_s = 200.0",
        &format!("duration_s = {duration_s:?}"),
    );
    std::fs::write(dir.join("hexagon.toml"), &base).context("writing the bench scenario")?;
    // The same work per run, each run its own start (vehicle 1's x moved by up to 1 m).
    let values: Vec<String> = (0..runs)
        .map(|i| format!("{:?}", -3.0 + i as f64 / runs as f64))
        .collect();
    let sweep_file = dir.join("sweep.toml");
    std::fs::write(
        &sweep_file,
        format!(
            "base = \"hexagon.toml\"\n[[parameters]]\nfield = \"vehicles[0].x_m\"\nvalues = [{}]\n",
            values.join(", ")
        ),
    )
    .context("writing the bench sweep")?;
    let sweep = Sweep::load(&sweep_file)?;
    let specs: Vec<&RunSpec> = sweep.runs.iter().collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let hidden = indicatif::ProgressBar::hidden();
    // Each case its best of `repeats`, taken in turns (a shared machine's noise only slows).
    let repeats = if quick { 1 } else { 3 };
    let sc = shoal_core::scenario::Scenario::load(&dir.join("hexagon.toml"))?;
    // (1 thread, every CPU, the run alone) per round.
    let mut rounds: Vec<[f64; 3]> = Vec::new();
    for _ in 0..repeats {
        let mut round = [0.0; 3];
        for (jobs, at) in [(1, 0), (threads, 1)] {
            let t = Instant::now();
            let rows = run_runs(&sweep, &specs, jobs, None, &hidden)?;
            round[at] = t.elapsed().as_secs_f64();
            if let Some(bad) = rows.iter().find(|r| r.outcome.is_err()) {
                anyhow::bail!("sweep run {} failed: {:?}", bad.run.index, bad.outcome);
            }
        }
        let t = Instant::now();
        shoal_run::in_process::in_process_into(
            &sc,
            &dir.join("in-process"),
            shoal_run::in_process::InProcessWrites::RowsAndSummary,
        )?;
        round[2] = t.elapsed().as_secs_f64();
        rounds.push(round);
    }
    // The round whose speedup is the median: its three figures were measured together.
    rounds.sort_by(|a, b| (a[0] / a[1]).total_cmp(&(b[0] / b[1])));
    let [one_thread_s, all_threads_s, in_process_run_s] = rounds[rounds.len() / 2];
    let sweep_run_s = one_thread_s / runs as f64;
    Ok(SweepBench {
        runs,
        duration_s,
        threads,
        one_thread_s,
        all_threads_s,
        speedup: one_thread_s / all_threads_s,
        in_process_run_s,
        sweep_run_s,
        in_sweep_advantage: in_process_run_s / sweep_run_s,
        sweep_runs_per_s: runs as f64 / all_threads_s,
        in_process_runs_per_s: 1.0 / in_process_run_s,
    })
}

impl SweepBench {
    /// The section of `bench.md`.
    pub fn markdown(&self) -> String {
        format!(
            "\n## Sweep\n\n\
             A sweep of {} runs of the hexagon ({} s simulated each; `shoal sweep` in-process, \
             no rows written) on one thread and on {} threads, beside `shoal run --mode \
             in-process --no-plots` of the same scenario alone; of three rounds of the three, \
             the round of the median speedup.\n\n\
             | | wall s | runs/s | ratio |\n|---|---|---|---|\n\
             | sweep, 1 thread | {:.3} | {:.2} | 1 |\n\
             | sweep, {} threads | {:.3} | {:.2} | speedup {:.2}x |\n\
             | one run inside the sweep (1 thread) | {:.4} | | |\n\
             | the in-process run alone | {:.4} | {:.2} | a run in a sweep is {:.2}x cheaper |\n",
            self.runs,
            self.duration_s,
            self.threads,
            self.one_thread_s,
            self.runs as f64 / self.one_thread_s,
            self.threads,
            self.all_threads_s,
            self.sweep_runs_per_s,
            self.speedup,
            self.sweep_run_s,
            self.in_process_run_s,
            self.in_process_runs_per_s,
            self.in_sweep_advantage,
        )
    }
}
