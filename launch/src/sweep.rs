//! `shoal sweep`: a base scenario run over a grid (or a Monte Carlo draw) of any of its fields
//! and over seeds, in-process on every core, keeping only each run's figures
//! ([`shoal_core::metrics::RunMetrics`]: no rows written) in one `sweep.csv`; `--shard K/M`
//! to split a sweep over machines and `shoal sweep merge` to join the shards into the file the
//! whole sweep would have written.
//!
//! A sweep file:
//! ```toml
//! base = "../scenarios/hexagon.toml"   # relative to the sweep file
//! seeds = 20                           # seeds 0..20 for each point (default 1)
//! samples = 50                         # Monte Carlo draws, with `uniform` parameters
//! [[parameters]]
//! field = "current.speed_mps"          # a dotted path into the scenario (`vehicles[2].x_m`)
//! values = [0.0, 0.1, 0.2]             # a grid ...
//! [[parameters]]
//! field = "control.center_ki_per_s3"
//! uniform = [0.0, 0.1]                 # ... or a uniform draw per sample
//! ```

use anyhow::{bail, Context, Result};
use serde::Deserialize;
use shoal_core::metrics::{RunFigures, RunMetrics};
use shoal_core::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The sweep file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// The base scenario, relative to the sweep file. Required.
    pub base: PathBuf,
    /// Seeds per point: the scenario's `seed` takes 0..seeds. Default 1 (the base's seed).
    #[serde(default)]
    pub seeds: Option<u64>,
    /// Monte Carlo draws per grid point (required with `uniform` parameters). Default 1.
    #[serde(default)]
    pub samples: Option<u64>,
    /// The seed of the Monte Carlo draws. Default 0.
    #[serde(default)]
    pub draw_seed: u64,
    /// The swept fields, in column order.
    pub parameters: Vec<Parameter>,
}

/// One swept field.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameter {
    /// A dotted path into the scenario: `current.speed_mps`, `vehicles[2].x_m`.
    pub field: String,
    /// Grid values.
    pub values: Option<Vec<f64>>,
    /// A uniform draw [low, high) per Monte Carlo sample.
    pub uniform: Option<[f64; 2]>,
}

/// One run of a sweep: its index, the values of the swept fields, its seed.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Index in the whole sweep (0-based): the `run` column.
    pub index: usize,
    /// The value of each parameter.
    pub values: Vec<f64>,
    /// The scenario seed (`None`: the base's).
    pub seed: Option<u64>,
}

/// A loaded sweep: the base scenario's text and its runs.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The sweep file.
    pub path: PathBuf,
    /// The base scenario file.
    pub base_path: PathBuf,
    /// Its text.
    pub base: toml::Table,
    /// The configuration.
    pub config: SweepConfig,
    /// Every run, in index order.
    pub runs: Vec<RunSpec>,
}

impl Sweep {
    /// Reads and expands a sweep file (every run's scenario is built and checked when it
    /// runs: a bad value is that run's error, not the sweep's).
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let config: SweepConfig = toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.message()))?;
        if config.parameters.is_empty() && config.seeds.unwrap_or(1) <= 1 {
            bail!("{}: `parameters`: nothing to sweep", path.display());
        }
        let base_path = path.parent().unwrap_or(Path::new(".")).join(&config.base);
        let base_text = std::fs::read_to_string(&base_path).with_context(|| {
            format!(
                "{}: `base`: reading {}",
                path.display(),
                base_path.display()
            )
        })?;
        let base: toml::Table = toml::from_str(&base_text)
            .map_err(|e| anyhow::anyhow!("{}: {}", base_path.display(), e.message()))?;
        let mut grid: Vec<Vec<f64>> = vec![Vec::new()];
        let mut any_uniform = false;
        for (i, p) in config.parameters.iter().enumerate() {
            let at = format!("{}: `parameters[{i}]` ({})", path.display(), p.field);
            match (&p.values, &p.uniform) {
                (Some(values), None) => {
                    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
                        bail!("{at}: `values` must be finite numbers, at least one");
                    }
                    grid = grid
                        .into_iter()
                        .flat_map(|g| {
                            values.iter().map(move |&v| {
                                let mut g = g.clone();
                                g.push(v);
                                g
                            })
                        })
                        .collect();
                }
                (None, Some([lo, hi])) => {
                    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                        bail!("{at}: `uniform` must be [low, high] with low < high");
                    }
                    any_uniform = true;
                    for g in &mut grid {
                        g.push(f64::NAN); // drawn per sample below
                    }
                }
                _ => bail!("{at}: give exactly one of `values` and `uniform`"),
            }
        }
        if any_uniform != config.samples.is_some() {
            bail!(
                "{}: `samples`: required exactly when a parameter is `uniform`",
                path.display()
            );
        }
        let samples = config.samples.unwrap_or(1);
        let seeds: Vec<Option<u64>> = match config.seeds {
            None => vec![None],
            Some(0) => bail!("{}: `seeds`: must be at least 1", path.display()),
            Some(n) => (0..n).map(Some).collect(),
        };
        let mut runs = Vec::new();
        for g in &grid {
            for sample in 0..samples {
                let values: Vec<f64> = g
                    .iter()
                    .zip(&config.parameters)
                    .enumerate()
                    .map(|(i, (&v, p))| match p.uniform {
                        Some([lo, hi]) => {
                            let u =
                                shoal_core::current::uniform(config.draw_seed, i as u64, sample);
                            lo + (hi - lo) * u
                        }
                        None => v,
                    })
                    .collect();
                for &seed in &seeds {
                    runs.push(RunSpec {
                        index: runs.len(),
                        values: values.clone(),
                        seed,
                    });
                }
            }
        }
        Ok(Self {
            path: path.to_owned(),
            base_path,
            base,
            config,
            runs,
        })
    }

    /// The scenario of `run`: the base with the run's values set.
    pub fn scenario_of(&self, run: &RunSpec) -> Result<Scenario, String> {
        let text = self.text_of(run)?;
        Scenario::from_toml_str(&text, &self.base_path).map_err(|e| e.to_string())
    }

    /// The scenario text of a run: the base with its values and seed set.
    pub fn text_of(&self, run: &RunSpec) -> Result<String, String> {
        let mut t = self.base.clone();
        for (p, &v) in self.config.parameters.iter().zip(&run.values) {
            set_field(&mut t, &p.field, v).map_err(|e| format!("`{}`: {e}", p.field))?;
        }
        if let Some(seed) = run.seed {
            t.insert("seed".into(), toml::Value::Integer(seed as i64));
        }
        // A kept run's scenario.toml names the base, not itself.
        if !t.contains_key("name") {
            let stem = self.base_path.file_stem().map(|s| s.to_string_lossy());
            let name = stem.map_or_else(|| "sweep".to_owned(), |s| s.into_owned());
            t.insert("name".into(), toml::Value::String(name));
        }
        toml::to_string(&t).map_err(|e| e.to_string())
    }
}

/// Sets `path` (dotted, with `[i]` for array elements) in a TOML table to `v`, creating
/// missing tables; a whole `v` replaces an integer as an integer, and 0 or 1 a boolean.
fn set_field(t: &mut toml::Table, path: &str, v: f64) -> Result<(), String> {
    let mut parts = path.split('.').peekable();
    let mut here: &mut toml::Table = t;
    while let Some(part) = parts.next() {
        let (name, index) = match part.split_once('[') {
            Some((n, rest)) => {
                let i: usize = rest
                    .strip_suffix(']')
                    .and_then(|i| i.parse().ok())
                    .ok_or_else(|| format!("bad index in `{part}`"))?;
                (n, Some(i))
            }
            None => (part, None),
        };
        let last = parts.peek().is_none();
        if last && index.is_none() {
            let value = match here.get(name) {
                Some(toml::Value::Integer(_)) if v.fract() == 0.0 => toml::Value::Integer(v as i64),
                // A switch swept as 0 and 1 (`control.predict_states`).
                Some(toml::Value::Boolean(_)) if v == 0.0 || v == 1.0 => {
                    toml::Value::Boolean(v == 1.0)
                }
                Some(toml::Value::Boolean(_)) => {
                    return Err(format!(
                        "`{name}` is a switch: sweep it over 0 and 1, got {v}"
                    ))
                }
                _ => toml::Value::Float(v),
            };
            here.insert(name.to_owned(), value);
            return Ok(());
        }
        let entry = here
            .entry(name.to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let entry = match index {
            None => entry,
            Some(i) => entry
                .as_array_mut()
                .and_then(|a| a.get_mut(i))
                .ok_or_else(|| format!("`{name}` has no element {i}"))?,
        };
        here = entry
            .as_table_mut()
            .ok_or_else(|| format!("`{part}` is not a table"))?;
    }
    Err("empty field path".into())
}

/// One row of `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    /// The run.
    pub run: RunSpec,
    /// Its figures, or why it failed.
    pub outcome: Result<RunFigures, String>,
}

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
        let mut m = RunMetrics::new(&sc);
        shoal_core::sim::simulate(&sc, &mut m).map_err(|e| e.to_string())?;
        if let Some(dir) = keep {
            let dir = dir.join(format!("run-{:04}", run.index));
            crate::run::in_process_into(
                &sc,
                &dir,
                crate::run::InProcessWrites::AsRun {
                    scenario_text: text.as_str(),
                },
            )
            .map_err(|e| format!("keeping the run in {}: {e:#}", dir.display()))?;
        }
        Ok(m.figures())
    })
}

/// The header of `sweep.csv` for these parameters.
pub fn header(config: &SweepConfig) -> Vec<String> {
    let mut h = vec!["run".to_owned()];
    h.extend(config.parameters.iter().map(|p| p.field.clone()));
    h.extend(
        [
            "seed",
            "status",
            "final_shape_error_m",
            "worst_shape_error_m",
            "final_center_error_m",
            "worst_center_error_m",
            "shape_error_1pct_time_s",
            "min_distance_m",
            "collisions",
            "error",
        ]
        .map(str::to_owned),
    );
    h
}

/// Shortest round-trip text of a float, as every CSV of a run has it.
fn num(x: f64) -> String {
    ryu::Buffer::new().format(x).to_owned()
}

fn opt(x: Option<f64>) -> String {
    x.map_or_else(String::new, num)
}

/// The text fields of a row (floats in shortest round-trip form).
pub fn record(row: &SweepRow) -> Vec<String> {
    let mut r = vec![row.run.index.to_string()];
    r.extend(row.run.values.iter().map(|&v| num(v)));
    r.push(row.run.seed.map_or_else(String::new, |s| s.to_string()));
    match &row.outcome {
        Ok(f) => r.extend([
            "ok".to_owned(),
            num(f.final_shape_error_m),
            num(f.worst_shape_error_m),
            num(f.final_center_error_m),
            num(f.worst_center_error_m),
            opt(f.shape_error_1pct_time_s),
            opt(f.safety.min_distance_m),
            f.safety.collisions.to_string(),
            String::new(),
        ]),
        Err(e) => {
            r.push("failed".to_owned());
            r.extend(std::iter::repeat_n(String::new(), 7));
            r.push(e.clone());
        }
    }
    r
}

/// Which runs a shard takes: `K/M` runs K, K + M, K + 2M, ...
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shard {
    /// K, 0-based.
    pub index: usize,
    /// M.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, m) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: expected K/M, e.g. 0/4"))?;
        let (index, count): (usize, usize) = (
            k.parse().map_err(|_| format!("`{s}`: K is not a number"))?,
            m.parse().map_err(|_| format!("`{s}`: M is not a number"))?,
        );
        if count == 0 || index >= count {
            return Err(format!("`{s}`: need 0 <= K < M"));
        }
        Ok(Self { index, count })
    }
}

/// Which runs a sweep keeps on disk (`--keep-runs`): `all`, or indices and ranges (`0,3,10-19`).
#[derive(Debug, Clone, PartialEq)]
pub enum KeepRuns {
    /// Every run.
    All,
    /// These (inclusive ranges of run indices).
    Some(Vec<(usize, usize)>),
}

impl KeepRuns {
    /// True if run `index` is kept.
    pub fn keeps(&self, index: usize) -> bool {
        match self {
            Self::All => true,
            Self::Some(ranges) => ranges.iter().any(|&(a, b)| (a..=b).contains(&index)),
        }
    }
}

impl std::str::FromStr for KeepRuns {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "all" {
            return Ok(Self::All);
        }
        let index = |x: &str| {
            x.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{s}`: `{x}` is not a run index (all, or e.g. 0,3,10-19)"))
        };
        s.split(',')
            .map(|part| match part.split_once('-') {
                Some((a, b)) => {
                    let (a, b) = (index(a)?, index(b)?);
                    if a > b {
                        return Err(format!("`{s}`: the range {a}-{b} is empty"));
                    }
                    Ok((a, b))
                }
                None => index(part).map(|i| (i, i)),
            })
            .collect::<Result<_, _>>()
            .map(Self::Some)
    }
}

/// Runs the sweep (or one shard of it) on `jobs` threads into `out/sweep.csv`; the runs
/// `keep` names also leave their directories under `out/runs/`.
pub fn sweep_main(
    path: &Path,
    out: &Path,
    shard: Option<Shard>,
    jobs: Option<usize>,
    keep: Option<&KeepRuns>,
) -> Result<()> {
    let sweep = Sweep::load(path)?;
    if let Some(KeepRuns::Some(ranges)) = keep {
        if let Some(&(_, b)) = ranges.iter().find(|&&(_, b)| b >= sweep.runs.len()) {
            return Err(crate::BadInput(format!(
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
    let bar = indicatif::ProgressBar::new(mine.len() as u64);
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
            .filter(|g| g.values.is_some())
            .map(|g| g.field.as_str());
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
        crate::plot::sweep::render_sweep(out, &p.field, group, &metrics)
            .context("drawing the sweep's plots")?;
    }
    crate::report::sweep::write_sweep_report(out)
        .context("writing the sweep's report.html (again: `shoal report DIR`)")?;
    let failed = rows.iter().filter(|r| r.outcome.is_err()).count();
    eprintln!(
        "{} runs ({} failed) on {jobs} threads into {}",
        rows.len(),
        failed,
        out.join("sweep.csv").display()
    );
    Ok(())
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

/// What a sweep directory says of itself (`sweep.json`), for `merge`'s checks.
#[derive(Debug, Clone, PartialEq, serde::Serialize, Deserialize)]
struct SweepMeta {
    total_runs: usize,
    shard: Option<[usize; 2]>,
    header: Vec<String>,
}

fn write_sweep(
    out: &Path,
    config: &SweepConfig,
    rows: &[SweepRow],
    total_runs: usize,
    shard: Option<Shard>,
) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let header = header(config);
    let records: Vec<Vec<String>> = rows.iter().map(record).collect();
    write_csv(&out.join("sweep.csv"), &header, &records)?;
    let meta = SweepMeta {
        total_runs,
        shard: shard.map(|s| [s.index, s.count]),
        header,
    };
    std::fs::write(out.join("sweep.json"), serde_json::to_vec_pretty(&meta)?)
        .context("writing sweep.json")?;
    Ok(())
}

fn write_csv(path: &Path, header: &[String], records: &[Vec<String>]) -> Result<()> {
    // Written beside and renamed: a sweep.csv is whole or absent.
    let tmp = path.with_extension("csv.part");
    let mut w =
        csv::Writer::from_path(&tmp).with_context(|| format!("writing {}", tmp.display()))?;
    w.write_record(header)?;
    for r in records {
        w.write_record(r)?;
    }
    w.flush()?;
    drop(w);
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// `shoal sweep merge DIR... --out OUT`: the shards' rows in run order, checked to be one
/// sweep's every run exactly once.
pub fn merge_main(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let mut meta: Option<SweepMeta> = None;
    let mut records: Vec<(usize, Vec<String>)> = Vec::new();
    for d in dirs {
        let m: SweepMeta = serde_json::from_slice(
            &std::fs::read(d.join("sweep.json"))
                .with_context(|| format!("reading {}/sweep.json", d.display()))?,
        )
        .with_context(|| format!("{}/sweep.json", d.display()))?;
        if let Some(first) = &meta {
            if first.header != m.header || first.total_runs != m.total_runs {
                bail!(
                    "{}: a shard of another sweep (its header or run count differ)",
                    d.display()
                );
            }
        }
        let mut r = csv::Reader::from_path(d.join("sweep.csv"))
            .with_context(|| format!("reading {}/sweep.csv", d.display()))?;
        for rec in r.records() {
            let rec = rec.with_context(|| format!("{}/sweep.csv", d.display()))?;
            let index: usize = rec
                .get(0)
                .and_then(|x| x.parse().ok())
                .with_context(|| format!("{}/sweep.csv: a row without a run index", d.display()))?;
            records.push((index, rec.iter().map(str::to_owned).collect()));
        }
        meta.get_or_insert(m);
    }
    let Some(meta) = meta else {
        bail!("no shard directories given");
    };
    records.sort_by_key(|r| r.0);
    for (want, (got, _)) in records.iter().enumerate() {
        if *got != want {
            bail!(
                "the shards do not hold every run once: run {want} is {} (runs {} of {})",
                if *got > want { "missing" } else { "twice" },
                records.len(),
                meta.total_runs
            );
        }
    }
    if records.len() != meta.total_runs {
        bail!(
            "the shards hold {} runs of {}: a shard is missing",
            records.len(),
            meta.total_runs
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let rows: Vec<Vec<String>> = records.into_iter().map(|r| r.1).collect();
    write_csv(&out.join("sweep.csv"), &meta.header, &rows)?;
    let merged = SweepMeta {
        shard: None,
        ..meta
    };
    std::fs::write(out.join("sweep.json"), serde_json::to_vec_pretty(&merged)?)
        .context("writing sweep.json")?;
    crate::report::sweep::write_sweep_report(out)
        .context("writing the sweep's report.html (again: `shoal report DIR`)")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_field_path_sets_nested_tables_and_array_elements() {
        let mut t: toml::Table =
            toml::from_str("a = 1\n[[vehicles]]\nx_m = 0.0\n[[vehicles]]\nx_m = 1.0\n").unwrap();
        set_field(&mut t, "a", 3.0).unwrap();
        set_field(&mut t, "current.speed_mps", 0.25).unwrap();
        set_field(&mut t, "vehicles[1].x_m", 7.5).unwrap();
        assert_eq!(t["a"], toml::Value::Integer(3));
        assert_eq!(t["current"]["speed_mps"], toml::Value::Float(0.25));
        assert_eq!(t["vehicles"][1]["x_m"], toml::Value::Float(7.5));
        assert!(set_field(&mut t, "vehicles[5].x_m", 1.0).is_err());
        assert!(set_field(&mut t, "a.b", 1.0).is_err());
    }

    #[test]
    fn shards_are_parsed_and_checked() {
        assert_eq!("1/4".parse::<Shard>(), Ok(Shard { index: 1, count: 4 }));
        assert!("4/4".parse::<Shard>().is_err());
        assert!("1-4".parse::<Shard>().is_err());
    }
}
