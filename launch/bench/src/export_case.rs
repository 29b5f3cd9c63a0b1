//! The export case of `shoal bench`: `run.mcap` made from the results of the paper's triangle
//! (300 s, in-process), timed, beside the size of the CSV files it is made from: the issue's
//! targets are an export under 1 s and a file no more than twice the CSVs'. Three exports, the
//! median reported. `--quick`: a 30 s cut.

use anyhow::{Context, Result};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// What the export case measured.
#[derive(Debug, Clone, Serialize)]
pub struct ExportBench {
    /// Simulated seconds of the run exported.
    pub duration_s: f64,
    /// Messages in `run.mcap`.
    pub messages: u64,
    /// Wall time of each export, s, in run order.
    pub export_s: Vec<f64>,
    /// Their median, s.
    pub median_export_s: f64,
    /// Size of `run.mcap`, bytes.
    pub mcap_bytes: u64,
    /// Size of `trajectory.csv` and `formation.csv` together, bytes.
    pub csv_bytes: u64,
    /// `mcap_bytes / csv_bytes`.
    pub size_ratio: f64,
}

/// Runs the export case in `dir` (its scenario and the run's results go there).
pub fn measure(dir: &Path, quick: bool) -> Result<ExportBench> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let duration_s = if quick { 30.0 } else { 300.0 };
    let text = include_str!("../../../scenarios/triangle.toml").replace(
        "duration_s = 300.0",
        &format!("duration_s = {duration_s:?}"),
    );
    let scenario = dir.join("triangle.toml");
    std::fs::write(&scenario, &text).context("writing the bench scenario")?;
    let sc = shoal_core::scenario::Scenario::load(&scenario)?;
    let run_dir = dir.join("run");
    shoal_run::in_process::in_process_into(
        &sc,
        &run_dir,
        shoal_run::in_process::InProcessWrites::RowsAndSummary,
    )?;
    // What the export attaches beside the rows.
    std::fs::write(run_dir.join("scenario.toml"), &text).context("writing the run's scenario")?;
    let mut export_s = Vec::new();
    let mut stats = None;
    for _ in 0..3 {
        let started = Instant::now();
        stats = Some(shoal_records::export::write_run_mcap(&run_dir)?);
        export_s.push(started.elapsed().as_secs_f64());
    }
    let stats = stats.context("no export ran")?;
    let mut sorted = export_s.clone();
    sorted.sort_by(f64::total_cmp);
    let size = |name: &str| std::fs::metadata(run_dir.join(name)).map_or(0, |m| m.len());
    let csv_bytes = size("trajectory.csv") + size("formation.csv");
    let out = ExportBench {
        duration_s,
        messages: stats.messages,
        median_export_s: sorted[sorted.len() / 2],
        export_s,
        mcap_bytes: stats.bytes,
        csv_bytes,
        size_ratio: stats.bytes as f64 / csv_bytes.max(1) as f64,
    };
    // The results are large and not needed once measured.
    let _ = std::fs::remove_dir_all(&run_dir);
    Ok(out)
}

impl ExportBench {
    /// Its section of bench.md.
    pub fn markdown(&self) -> String {
        let runs: Vec<String> = self.export_s.iter().map(|s| format!("{s:.3}")).collect();
        format!(
            "\n## MCAP export\n\n\
             `run.mcap` (`shoal export DIR --mcap`) of the triangle, {} s simulated, in-process: \
             {} messages. Three exports, the median (targets: under 1 s, at most 2x the CSVs).\n\n\
             | export s (median) | each, s | run.mcap MB | CSV MB | run.mcap / CSV |\n|---:|---|---:|---:|---:|\n\
             | {:.3} | {} | {:.1} | {:.1} | {:.2} |\n",
            self.duration_s,
            self.messages,
            self.median_export_s,
            runs.join(", "),
            self.mcap_bytes as f64 / 1e6,
            self.csv_bytes as f64 / 1e6,
            self.size_ratio,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quick_export_case_times_three_exports_and_compares_the_sizes() {
        let dir = tempfile::tempdir().unwrap();
        let b = measure(dir.path(), true).unwrap();
        assert_eq!(b.export_s.len(), 3);
        assert!(b.export_s.contains(&b.median_export_s));
        // 3 vehicles x 3001 steps of pose and control, at least.
        assert!(b.messages > 3 * 3001 * 2, "{b:?}");
        assert!(b.mcap_bytes > 0 && b.csv_bytes > b.mcap_bytes / 10, "{b:?}");
        assert!((b.size_ratio - b.mcap_bytes as f64 / b.csv_bytes as f64).abs() < 1e-12);
        assert!(b.markdown().contains("| run.mcap / CSV |"));
        assert!(!dir.path().join("run").exists(), "the results are removed");
    }
}
