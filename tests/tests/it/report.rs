//! Issue "records a user can open": `report.html` is one self-contained page (no network, no
//! script) that headless Chromium renders with no console error, every figure drawn; a
//! screenshot of each is kept under the tests' output (`target/tmp/report/`). `shoal report`
//! writes it again; a sweep has one over its runs.

use shoal_tests::browser::Browser;
use shoal_tests::*;
use std::path::{Path, PathBuf};
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(120);

/// What the page says about itself once loaded: its images (all loaded?), its inline SVG
/// figures and their rendered sizes, its tables, and whether it has any script.
const CHECK: &str = "JSON.stringify({
  images: Array.from(document.images).map(i => i.complete && i.naturalWidth > 0),
  svgs: Array.from(document.querySelectorAll('figure svg')).map(s => {
    const r = s.getBoundingClientRect(); return [r.width, r.height]; }),
  tables: document.querySelectorAll('table').length,
  scripts: document.scripts.length,
  external: Array.from(document.querySelectorAll('[src],link[href]')).length,
  text: document.body.innerText.length
})";

/// Where a test's screenshot is kept after the run.
fn keep(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn visit(page: &Path, shot: &str) -> serde_json::Value {
    let mut browser = Browser::start();
    let visit = browser.visit(page, 1200, CHECK);
    assert!(
        visit.errors.is_empty(),
        "console errors: {:?}",
        visit.errors
    );
    assert!(
        visit.screenshot_png.starts_with(b"\x89PNG") && visit.screenshot_png.len() > 50_000,
        "a screenshot of {} bytes",
        visit.screenshot_png.len()
    );
    std::fs::write(keep(shot), &visit.screenshot_png).unwrap();
    serde_json::from_str(visit.value.as_str().expect("the check's JSON")).unwrap()
}

#[test]
fn a_fault_runs_report_renders_in_chromium_with_every_figure_and_its_events() {
    let _heavy = heavy();
    let dir = TempDir::new("report-run");
    let out = dir.join("out");
    triangle_with_a_kill(&out, true);
    let page = out.join("report.html");
    let html = std::fs::read_to_string(&page).expect("shoal run writes report.html");
    // Nothing fetched from a network (the SVG namespace is a name, not a fetch).
    for fetch in ["src=\"http", "href=\"http", "url(http", "@import"] {
        assert!(!html.contains(fetch), "the page fetches `{fetch}`");
    }
    for link in [
        "trajectory.csv",
        "formation.csv",
        "run.mcap",
        "events.jsonl",
        "logs",
    ] {
        assert!(
            html.contains(&format!("href=\"{link}\"")),
            "no link to {link}"
        );
    }
    assert!(html.contains("process_exited") && html.contains("fault_injected"));
    assert!(
        html.contains("1 injected, 1 detected (0 quarantined; worst detection ")
            && !html.contains("NaN"),
        "the page counts the events as the summary does"
    );

    let seen = visit(&page, "run-report.png");
    assert_eq!(seen["scripts"], 0, "no script");
    assert_eq!(seen["external"], 0, "nothing loaded from elsewhere");
    let images = seen["images"].as_array().unwrap();
    assert!(
        images.iter().all(|i| i == true),
        "an image did not load: {images:?}"
    );
    // Six plots and the events timeline, each drawn at a real size.
    let svgs = seen["svgs"].as_array().unwrap();
    assert_eq!(svgs.len(), 7, "{svgs:?}");
    for s in svgs {
        let (w, h) = (s[0].as_f64().unwrap(), s[1].as_f64().unwrap());
        assert!(w > 300.0 && h > 50.0, "a figure drawn at {w} x {h}");
    }
    assert!(
        seen["tables"].as_u64().unwrap() >= 3,
        "summary, vehicles, events"
    );

    // `shoal report` writes it again, the same page.
    std::fs::remove_file(&page).unwrap();
    let f = shoal(&["report", out.to_str().unwrap()], DEADLINE);
    f.assert_success();
    assert_eq!(std::fs::read_to_string(&page).unwrap(), html);
}

#[test]
fn a_sweeps_report_shows_its_plots_and_links_its_kept_runs() {
    let _heavy = heavy();
    let dir = TempDir::new("report-sweep");
    let out = dir.join("sweep");
    // A short sweep of the triangle: two gains, the second run kept.
    let base = scenario("triangle.toml");
    let sweep = dir.join("sweep.toml");
    std::fs::write(
        &sweep,
        format!(
            "base = \"{}\"\n[[parameters]]\nfield = \"duration_s\"\nvalues = [20.0, 40.0]\n",
            base.display()
        ),
    )
    .unwrap();
    shoal(
        &[
            "sweep",
            sweep.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--keep-runs",
            "1",
        ],
        DEADLINE,
    )
    .assert_success();
    let page = out.join("report.html");
    let html = std::fs::read_to_string(&page).expect("shoal sweep writes report.html");
    assert!(
        html.contains("href=\"runs/run-0001/report.html\""),
        "the kept run is linked"
    );
    assert!(out.join("runs/run-0001/report.html").exists());
    assert!(out.join("runs/run-0001/run.mcap").exists());
    let seen = visit(&page, "sweep-report.png");
    assert_eq!(seen["scripts"], 0);
    let svgs = seen["svgs"].as_array().unwrap();
    assert!(svgs.len() >= 3, "one plot per metric: {svgs:?}");
    assert_eq!(seen["tables"], 1);
}
