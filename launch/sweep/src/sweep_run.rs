//! Running a sweep ([`sweep`]): its runs (or one shard's) on every core, each a
//! simulation that keeps only its figures ([`run_one`]; the runs asked for also leave their
//! directories), then `sweep.csv`, the sweep's plots and its `report.html`.

use crate::selection::{KeepRuns, Shard};
use crate::sweep_csv::{write_sweep, SweepRow};
use crate::sweep_file::{RunSpec, Sweep};
use anyhow::{Context, Result};
use shoal_core::metrics::{RunFigures, RunMetrics};
use shoal_core::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Runs one run: its figures, or its error (never a panic of the sweep). With `keep`, the run
/// also leaves its directory `keep/run-NNNN` (its `scenario.toml`, which reproduces it with
/// `shoal run`, and everything `shoal run --mode in-process` writes, plots included).
pub fn run_one(sweep: &Sweep, run: &RunSpec, keep: Option<&Path>) -> SweepRow {
    // A panic in one run (a bug, not bad input: that is an error) is that run's failed row,
    // not the sweep's end.
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_figures(sweep, run, keep)
    }))
    .unwrap_or_else(|p| {
        let what = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| (*s).to_owned()))
            .unwrap_or_default();
        Err(format!("the run panicked: {what}"))
    });
    SweepRow {
        run: run.clone(),
        outcome,
    }
}

fn run_figures(sweep: &Sweep, run: &RunSpec, keep: Option<&Path>) -> Result<RunFigures, String> {
    sweep.text_of(run).and_then(|text| {
        let sc = Scenario::from_toml_str(&text, &sweep.base_path).map_err(|e| e.to_string())?;
        let mut laws = shoal_run::laws::laws_for(&sc).map_err(|e| e.to_string())?;
        let mut m = RunMetrics::new(&sc);
        shoal_core::sim::simulate(&sc, &mut laws, &mut m).map_err(|e| e.to_string())?;
        if let Some(dir) = keep {
            let dir = dir.join(format!("run-{:04}", run.index));
            shoal_run::in_process::in_process_into(
                &sc,
                &dir,
                shoal_run::in_process::InProcessWrites::AsRun {
                    scenario_text: text.as_str(),
                },
            )
            .map_err(|e| format!("keeping the run in {}: {e:#}", dir.display()))?;
        }
        Ok(m.figures())
    })
}

/// What a sweep is asked to do besides its sweep file.
#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// The output directory (created): `sweep.csv`, `sweep.json`, plots, `report.html`.
    pub out: PathBuf,
    /// Run only this shard's runs (None: every run).
    pub shard: Option<Shard>,
    /// Threads (None: every CPU).
    pub jobs: Option<usize>,
    /// Runs that also write their directories under `out/runs/` (None: none).
    pub keep: Option<KeepRuns>,
    /// No progress bar.
    pub quiet: bool,
}

impl SweepOptions {
    /// The whole sweep into `out` on every CPU, keeping no run's directory.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            shard: None,
            jobs: None,
            keep: None,
            quiet: false,
        }
    }
}

/// What a sweep did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepOutcome {
    /// Its `sweep.csv`.
    pub csv: PathBuf,
    /// Runs made.
    pub runs: usize,
    /// Runs that failed (each a row with its error).
    pub failed: usize,
    /// Threads used.
    pub jobs: usize,
}

impl std::fmt::Display for SweepOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} runs ({} failed) on {} threads into {}",
            self.runs,
            self.failed,
            self.jobs,
            self.csv.display()
        )
    }
}

/// Runs the sweep in `path` (or one shard of it) as `opts` says: its rows into
/// `out/sweep.csv`, its plots and its `report.html`; the runs `keep` names also leave their
/// directories under `out/runs/`.
pub fn sweep(path: &Path, opts: &SweepOptions) -> Result<SweepOutcome> {
    let (out, shard, jobs, keep) = (&opts.out, opts.shard, opts.jobs, opts.keep.as_ref());
    let sweep = Sweep::load(path)?;
    if let Some(KeepRuns::Some(ranges)) = keep {
        if let Some(&(_, b)) = ranges.iter().find(|&&(_, b)| b >= sweep.runs.len()) {
            return Err(shoal_base::error::BadInput(format!(
                "--keep-runs: run {b}: the sweep has runs 0..{}",
                sweep.runs.len()
            ))
            .into());
        }
    }
    let runs_dir = out.join("runs");
    let mine: Vec<&RunSpec> = sweep
        .runs
        .iter()
        .filter(|r| shard.is_none_or(|s| r.index % s.count == s.index))
        .collect();
    let jobs = jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let bar = if opts.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(mine.len() as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs  {elapsed} (ETA {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let keep = keep.map(|k| (k, runs_dir.as_path()));
    let rows = run_runs(&sweep, &mine, jobs, keep, &bar)?;
    bar.finish_and_clear();
    write_sweep(out, &sweep.config, &rows, sweep.runs.len(), shard)?;
    if let Some(p) = sweep.config.parameters.first() {
        // A second grid parameter splits the curves (with and without prediction, ...).
        let group = sweep
            .config
            .parameters
            .get(1)
            .filter(|g| g.values.is_some() || g.choices.is_some());
        let labels = group.and_then(|g| g.choices.as_deref());
        let group = group.map(|g| g.field.as_str());
        let of = |f: fn(&RunFigures) -> Option<f64>| -> Vec<(f64, f64, f64)> {
            rows.iter()
                .filter_map(|r| {
                    let g = if group.is_some() {
                        r.run.values[1]
                    } else {
                        0.0
                    };
                    Some((r.run.values[0], g, f(r.outcome.as_ref().ok()?)?))
                })
                .collect()
        };
        let metrics = [
            (
                "worst_shape_error_m",
                "m",
                of(|f| Some(f.worst_shape_error_m)),
            ),
            (
                "worst_center_error_m",
                "m",
                of(|f| Some(f.worst_center_error_m)),
            ),
            ("min_distance_m", "m", of(|f| f.safety.min_distance_m)),
        ];
        let group = group.map(|field| shoal_plots::sweep_plots::Group { field, labels });
        shoal_plots::sweep_plots::render_sweep(out, &p.field, group, &metrics)
            .context("drawing the sweep's plots")?;
    }
    shoal_records::sweep_page::write_sweep_report(out)
        .context("writing the sweep's report.html (again: `shoal report DIR`)")?;
    Ok(SweepOutcome {
        csv: out.join("sweep.csv"),
        runs: rows.len(),
        failed: rows.iter().filter(|r| r.outcome.is_err()).count(),
        jobs,
    })
}

/// Runs `runs` of `sweep` on `jobs` threads (each takes the next run when it is done), in run
/// order; `keep` names the runs to keep and where.
pub fn run_runs(
    sweep: &Sweep,
    runs: &[&RunSpec],
    jobs: usize,
    keep: Option<(&KeepRuns, &Path)>,
    bar: &indicatif::ProgressBar,
) -> Result<Vec<SweepRow>> {
    let mine = runs;
    let next = AtomicUsize::new(0);
    let rows: Mutex<Vec<Option<SweepRow>>> = Mutex::new(vec![None; mine.len()]);
    std::thread::scope(|s| {
        for _ in 0..jobs.min(mine.len().max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(run) = mine.get(i) else { break };
                let dir = keep.and_then(|(k, dir)| k.keeps(run.index).then_some(dir));
                let row = run_one(sweep, run, dir);
                if let Ok(mut rows) = rows.lock() {
                    rows[i] = Some(row);
                }
                bar.inc(1);
            });
        }
    });
    Ok(rows
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a sweep worker panicked"))?
        .into_iter()
        .flatten()
        .collect())
}
