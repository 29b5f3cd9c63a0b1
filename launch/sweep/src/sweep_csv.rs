//! `sweep.csv` (a row per run: its parameters, seed, status and figures) and `sweep.json`
//! (what the directory says of itself), as a sweep or a shard writes them; and the merge of
//! shards into the file the whole sweep writes ([`merge`]).

use crate::selection::Shard;
use crate::sweep_file::RunSpec;
use crate::sweep_file::{Parameter, SweepConfig};
use anyhow::{bail, Context, Result};
use serde::Deserialize;
use shoal_core::metrics::RunFigures;
use std::path::{Path, PathBuf};

/// One row of `sweep.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    /// The run.
    pub run: RunSpec,
    /// Its figures, or why it failed.
    pub outcome: Result<RunFigures, String>,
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

/// The text fields of a row of a sweep over `parameters` (floats in shortest round-trip form,
/// a choice by its name).
pub fn record(row: &SweepRow, parameters: &[Parameter]) -> Vec<String> {
    let mut r = vec![row.run.index.to_string()];
    r.extend(
        row.run
            .values
            .iter()
            .zip(parameters)
            .map(|(&v, p)| p.label(v).map_or_else(|| num(v), str::to_owned)),
    );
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

/// What a sweep directory says of itself (`sweep.json`), for `merge`'s checks.
#[derive(Debug, Clone, PartialEq, serde::Serialize, Deserialize)]
struct SweepMeta {
    total_runs: usize,
    shard: Option<[usize; 2]>,
    header: Vec<String>,
}

pub(crate) fn write_sweep(
    out: &Path,
    config: &SweepConfig,
    rows: &[SweepRow],
    total_runs: usize,
    shard: Option<Shard>,
) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let header = header(config);
    let records: Vec<Vec<String>> = rows.iter().map(|r| record(r, &config.parameters)).collect();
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
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<()> {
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
    shoal_records::sweep_page::write_sweep_report(out)
        .context("writing the sweep's report.html (again: `shoal report DIR`)")?;
    Ok(())
}
