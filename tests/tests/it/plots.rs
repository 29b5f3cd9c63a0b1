//! Issue "results a user can look at": every plot is written (valid, non-trivial PNG and SVG)
//! for a short run of each scenario and for a fault run; `shoal plot` redraws them; a
//! truncated CSV is a clear error.

use shoal_tests::*;
use std::path::{Path, PathBuf};
use std::time::Duration;

const PLOTS: [&str; 6] = [
    "trajectories",
    "velocities",
    "heading",
    "shape",
    "errors",
    "inputs",
];
const DEADLINE: Duration = Duration::from_secs(120);

/// A copy of a shipped scenario, shortened to `duration_s`.
fn short(dir: &TempDir, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(scenario(name)).unwrap();
    assert!(text.contains(from));
    let p = dir.join(name);
    std::fs::write(&p, text.replace(from, to)).unwrap();
    p
}

fn assert_plots(out: &Path) {
    for name in PLOTS {
        let png = std::fs::read(out.join("plots").join(format!("{name}.png")))
            .unwrap_or_else(|e| panic!("{name}.png: {e}"));
        assert!(
            png.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{name}.png is not a PNG"
        );
        assert!(png.len() > 10_000, "{name}.png is only {} bytes", png.len());
        let svg = std::fs::read_to_string(out.join("plots").join(format!("{name}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.matches("<text").count() >= 5,
            "{name}.svg has no labels"
        );
        assert!(
            svg.contains("<polyline") || svg.contains("<path") || svg.contains("<line"),
            "{name}.svg draws nothing"
        );
    }
}

fn run(scenario: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec!["--force"];
    args.extend_from_slice(extra);
    run_scenario(scenario, out, &args, DEADLINE);
}

#[test]
fn every_plot_is_written_for_a_short_run_of_each_scenario() {
    let dir = TempDir::new("plots");
    for (name, from, to) in [
        ("triangle.toml", "duration_s = 300.0", "duration_s = 60.0"),
        ("hexagon.toml", "duration_s = 200.0", "duration_s = 60.0"),
    ] {
        let sc = short(&dir, name, from, to);
        let out = dir.join(&format!("out-{name}"));
        run(&sc, &out, &["--mode", "in-process"]);
        assert_plots(&out);
    }
}

#[test]
fn a_fault_run_is_plotted_with_its_events_and_shoal_plot_redraws_it() {
    let _heavy = heavy();
    let dir = TempDir::new("faultplots");
    let sc = short(
        &dir,
        "hexagon.toml",
        "duration_s = 200.0",
        "duration_s = 60.0",
    );
    let out = dir.join("out");
    run(
        &sc,
        &out,
        &[
            "--mode",
            "lockstep",
            "--fault",
            "kill:3@20",
            "--fault",
            "restart:3@35",
        ],
    );
    assert_plots(&out);
    let svg = std::fs::read_to_string(out.join("plots/errors.svg")).unwrap();
    assert!(
        svg.contains("fault"),
        "the errors plot shows no fault markers"
    );
    // shoal plot redraws everything from the CSVs.
    std::fs::remove_dir_all(out.join("plots")).unwrap();
    shoal(&["plot", out.to_str().unwrap()], DEADLINE).assert_success();
    assert_plots(&out);
}

#[test]
fn a_truncated_csv_is_a_clear_error_not_a_panic() {
    let dir = TempDir::new("trunc");
    let sc = short(
        &dir,
        "triangle.toml",
        "duration_s = 300.0",
        "duration_s = 20.0",
    );
    let out = dir.join("out");
    run(&sc, &out, &["--mode", "in-process", "--no-plots"]);
    let path = out.join("trajectory.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, &text[..text.len() - 17]).unwrap();
    let f = shoal(&["plot", out.to_str().unwrap()], DEADLINE);
    assert_eq!(f.code(), Some(1), "{}", f.stderr);
    assert!(
        f.stderr.contains("trajectory.csv") && !f.stderr.contains("panicked"),
        "{}",
        f.stderr
    );
    assert_eq!(f.stderr.trim().lines().count(), 1, "{}", f.stderr);
}
