//! A sweep's `report.html`: its plots inline (each metric against the first parameter), the
//! table of its runs from `sweep.csv` (failed runs marked), and links to `sweep.csv` and to
//! the page of every run it kept (`runs/run-NNNN/report.html`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::html::{self, escape};
use shoal_base::output::AtomicFile;

/// Rows of `sweep.csv` shown on the page (the file has them all).
const MAX_ROWS: usize = 1000;

/// Writes `DIR/report.html` for the sweep in `dir`; returns its path.
pub fn write_sweep_report(dir: &Path) -> Result<PathBuf> {
    let csv_path = dir.join("sweep.csv");
    let mut reader = csv::Reader::from_path(&csv_path)
        .with_context(|| format!("reading {}", csv_path.display()))?;
    let header: Vec<String> = reader
        .headers()
        .with_context(|| format!("reading {}", csv_path.display()))?
        .iter()
        .map(str::to_owned)
        .collect();
    let status_col = header.iter().position(|h| h == "status");
    let run_col = header.iter().position(|h| h == "run");
    let mut rows = Vec::new();
    let mut total = 0usize;
    let mut failed = 0usize;
    for record in reader.records() {
        let record = record.with_context(|| format!("reading {}", csv_path.display()))?;
        total += 1;
        let bad = status_col.is_some_and(|c| record.get(c).is_some_and(|s| s != "ok"));
        failed += usize::from(bad);
        if rows.len() < MAX_ROWS {
            let cells: Vec<String> = record
                .iter()
                .enumerate()
                .map(|(i, v)| match run_col {
                    Some(c) if c == i => run_link(dir, v),
                    _ => escape(v),
                })
                .collect();
            rows.push((cells, if bad { "error" } else { "" }));
        }
    }
    let name = dir
        .file_name()
        .map_or_else(|| "sweep".into(), |n| n.to_string_lossy().into_owned());
    let mut body = String::new();
    writeln!(body, "<h1>Sweep {}</h1>", escape(&name))?;
    writeln!(
        body,
        "<p>{total} runs, {failed} failed. <nav><a href=\"sweep.csv\">sweep.csv</a></nav></p>"
    )?;
    body.push_str("<h2>Figures</h2>\n");
    let mut svgs: Vec<PathBuf> = std::fs::read_dir(dir.join("plots"))
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "svg"))
                .collect()
        })
        .unwrap_or_default();
    svgs.sort();
    for svg in &svgs {
        let caption = svg
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        let figure = html::inline_svg(svg, &caption)
            .with_context(|| format!("reading {}", svg.display()))?;
        body.push_str(&figure.unwrap_or_default());
    }
    if svgs.is_empty() {
        body.push_str("<p>No plots.</p>\n");
    }
    body.push_str("<h2>Runs</h2>\n");
    if total > MAX_ROWS {
        writeln!(
            body,
            "<p>The first {MAX_ROWS} of {total} runs; sweep.csv has them all.</p>"
        )?;
    }
    let head: Vec<&str> = header.iter().map(String::as_str).collect();
    body.push_str(&html::table_with_classes(&head, rows));
    let page = html::page(&format!("Shoal sweep: {name}"), &body);
    let dest = dir.join(crate::run_page::FILE_NAME);
    let mut f = AtomicFile::create(&dest)?;
    f.write_all(page.as_bytes())?;
    f.commit()?;
    Ok(dest)
}

/// The run number, linked to its kept run's page when there is one.
fn run_link(dir: &Path, run: &str) -> String {
    let Ok(n) = run.parse::<usize>() else {
        return escape(run);
    };
    let rel = format!("runs/run-{n:04}");
    if dir.join(&rel).join(crate::run_page::FILE_NAME).exists() {
        format!("<a href=\"{rel}/{}\">{n}</a>", crate::run_page::FILE_NAME)
    } else if dir.join(&rel).exists() {
        format!("<a href=\"{rel}/\">{n}</a>")
    } else {
        n.to_string()
    }
}
