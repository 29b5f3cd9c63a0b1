//! `shoal recover DIR`: the results of a run whose launcher died, made from the parts its
//! processes left in `DIR/.parts`.

use crate::child_specs::RUN_RECORD;
use crate::finish::{write_summary, write_views, ExecutionEnd, RunOutcome};
use crate::options::How;
use anyhow::{Context, Result};
use shoal_base::error::BadInput;
use shoal_base::mode::Mode;
use shoal_base::output::OutputDir;
use shoal_core::scenario::Scenario;
use std::path::Path;
use std::time::Duration;

/// `shoal recover DIR`: turns the parts a run left when its launcher died (killed) into its
/// results: the CSV files, `summary.json` (status `recovered`), an empty `events.jsonl` (the
/// launcher's log died with it) and plots; a realtime run's parts stay as its replay record.
pub fn recover(dir: &Path) -> Result<RunOutcome> {
    let parts = dir.join(".parts");
    let record = parts.join(RUN_RECORD);
    let how: How = match std::fs::read(&record) {
        Ok(bytes) => serde_json::from_slice(&bytes).map_err(|e| {
            BadInput(format!("{}: not a Shoal run record: {e}", record.display()))
        })?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(BadInput(format!(
                "{}: nothing to recover (no .parts/run.json: not the parts of a run whose launcher died)",
                dir.display()
            ))
            .into())
        }
        Err(e) => return Err(e).with_context(|| format!("reading {}", record.display())),
    };
    let sc = Scenario::load(&dir.join("scenario.toml"))?;
    // The dead launcher's iceoryx2 leftovers go too (as at any run's start).
    shoal_base::namespace::clean_stale();
    let out = OutputDir::existing(dir);
    shoal_records::merge::merge_parts(&out, &parts, &sc)?;
    out.write("events.jsonl", b"")?;
    let end = ExecutionEnd {
        recovered: true,
        ..ExecutionEnd::without_processes(Ok(()))
    };
    let summary = write_summary(&sc, &out, &how, Duration::ZERO, &end)?;
    let recorded = shoal_records::merge::formation_part(&parts, 0);
    if how.mode == Mode::Realtime && shoal_ipc::rowfile::ticks_path(&recorded).exists() {
        crate::replay::keep_record(&sc, dir, &parts)?;
    } else {
        std::fs::remove_dir_all(&parts).context("removing the parts directory")?;
    }
    write_views(dir, end.outcome, true)?;
    Ok(RunOutcome {
        out: dir.to_owned(),
        summary,
    })
}
