//! `shoal sweep`: a grid over a scenario field and seeds in one sweep.csv, failed runs as
//! rows, and shards merged into the unsharded file.

use shoal_tests::{heavy, repo_root, shoal, TempDir};
use std::path::{Path, PathBuf};
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(300);

/// A sweep over the current of a 60 s cut of `hexagon-current.toml`: 4 speeds (the last one
/// invalid) x 2 seeds.
fn sweep_file(dir: &TempDir) -> PathBuf {
    let base = std::fs::read_to_string(repo_root().join("scenarios/hexagon-current.toml"))
        .unwrap()
        .replace("duration_s = 200.0", "duration_s = 60.0");
    std::fs::write(dir.join("base.toml"), base).unwrap();
    let path = dir.join("sweep.toml");
    std::fs::write(
        &path,
        "base = \"base.toml\"\nseeds = 2\n[[parameters]]\nfield = \"current.mean_speed_mps\"\nvalues = [0.0, 0.2, 0.4, -1.0]\n",
    )
    .unwrap();
    path
}

fn sweep(path: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![
        "sweep",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    shoal(&args, DEADLINE).assert_success();
}

fn rows(out: &Path) -> Vec<csv::StringRecord> {
    csv::Reader::from_path(out.join("sweep.csv"))
        .unwrap()
        .records()
        .map(Result::unwrap)
        .collect()
}

#[test]
fn a_sweep_writes_one_row_per_run_and_a_bad_value_is_a_failed_row() {
    // Sweeps work on every core.
    let _heavy = heavy();
    let dir = TempDir::new("sweep");
    let path = sweep_file(&dir);
    let out = dir.join("out");
    sweep(&path, &out, &[]);
    let header = csv::Reader::from_path(out.join("sweep.csv"))
        .unwrap()
        .headers()
        .unwrap()
        .clone();
    assert_eq!(&header[1], "current.mean_speed_mps");
    assert_eq!(&header[3], "status");
    let rows = rows(&out);
    assert_eq!(rows.len(), 8);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0], i.to_string());
        assert_eq!(r[2], (i % 2).to_string(), "seeds 0 and 1 at each value");
    }
    // The invalid speed fails its two runs, naming the field; the sweep goes on.
    for r in &rows[6..] {
        assert_eq!(&r[3], "failed");
        assert!(r[11].contains("current.mean_speed_mps"), "{:?}", r);
    }
    // A stronger current pushes the center further (median over seeds: seed 0 and 1 agree in
    // order here).
    let worst = |i: usize| rows[i][7].parse::<f64>().unwrap();
    assert!(
        worst(0) < worst(2) && worst(2) < worst(4),
        "{} {} {}",
        worst(0),
        worst(2),
        worst(4)
    );
    assert!(worst(1) < worst(3) && worst(3) < worst(5));
    for r in &rows[..6] {
        assert_eq!(&r[3], "ok");
        assert_eq!(&r[10], "0", "no collisions");
    }
    // Each metric against the swept field, as PNG and SVG.
    for metric in [
        "worst_shape_error_m",
        "worst_center_error_m",
        "min_distance_m",
    ] {
        for ext in ["png", "svg"] {
            let f = out.join(format!("plots/sweep-{metric}.{ext}"));
            let len = std::fs::metadata(&f).map(|m| m.len()).unwrap_or(0);
            assert!(len > 1000, "{} ({len} bytes)", f.display());
        }
    }
    let svg = std::fs::read_to_string(out.join("plots/sweep-worst_center_error_m.svg")).unwrap();
    assert!(
        svg.contains("current.mean_speed_mps"),
        "the axis names the swept field"
    );
}

#[test]
fn two_shards_merged_are_the_unsharded_sweep_byte_for_byte() {
    // Sweeps work on every core.
    let _heavy = heavy();
    let dir = TempDir::new("shards");
    let path = sweep_file(&dir);
    let (whole, s0, s1, merged) = (
        dir.join("whole"),
        dir.join("s0"),
        dir.join("s1"),
        dir.join("merged"),
    );
    sweep(&path, &whole, &["--jobs", "1"]);
    sweep(&path, &s0, &["--shard", "0/2"]);
    sweep(&path, &s1, &["--shard", "1/2"]);
    assert_eq!(rows(&s0).len(), 4);
    let m = [
        "sweep",
        "merge",
        s1.to_str().unwrap(),
        s0.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ];
    shoal(&m, DEADLINE).assert_success();
    let read = |d: &Path| std::fs::read(d.join("sweep.csv")).unwrap();
    assert!(
        read(&whole) == read(&merged),
        "merged shards differ from the whole sweep"
    );
    // A missing shard is refused, naming the run.
    let bad = dir.join("bad");
    let only = [
        "sweep",
        "merge",
        s0.to_str().unwrap(),
        "--out",
        bad.to_str().unwrap(),
    ];
    let f = shoal(&only, DEADLINE);
    assert_ne!(f.code(), Some(0));
    assert!(f.stderr.contains("run 1 is missing"), "{}", f.stderr);
}

#[test]
fn kept_runs_leave_their_directories_and_their_scenario_reproduces_them() {
    // Sweeps work on every core.
    let _heavy = heavy();
    let dir = TempDir::new("keep");
    let path = sweep_file(&dir);
    let out = dir.join("out");
    sweep(&path, &out, &["--keep-runs", "1,4-5"]);
    let runs = out.join("runs");
    let mut kept: Vec<String> = std::fs::read_dir(&runs)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    kept.sort();
    assert_eq!(kept, ["run-0001", "run-0004", "run-0005"]);
    let one = runs.join("run-0001");
    for f in [
        "trajectory.csv",
        "formation.csv",
        "summary.json",
        "scenario.toml",
    ] {
        assert!(one.join(f).is_file(), "{f} missing in {}", one.display());
    }
    assert!(one.join("plots/trajectories.png").is_file());
    // Its summary says what its sweep row says (the current run is exactly known: the same
    // figures), and its scenario.toml, run again, gives its rows byte for byte.
    let row = &rows(&out)[1];
    let s = shoal_tests::summary(&one);
    let final_shape: f64 = row[4].parse().unwrap();
    assert_eq!(s["final_shape_error_m"].as_f64().unwrap(), final_shape);
    let again = dir.join("again");
    shoal_tests::run_quiet(&one.join("scenario.toml"), &again, "in-process");
    assert!(
        std::fs::read(again.join("trajectory.csv")).unwrap()
            == std::fs::read(one.join("trajectory.csv")).unwrap()
    );
    // Runs 6 and 7 have an invalid value: kept or not, failed rows, not a crashed sweep.
    let out = dir.join("bad");
    sweep(&path, &out, &["--keep-runs", "all"]);
    assert_eq!(&rows(&out)[7][3], "failed");
    assert!(!out.join("runs/run-0007").exists());
    assert!(out.join("runs/run-0005/summary.json").is_file());
}

#[test]
fn keep_runs_outside_the_sweep_is_refused_naming_the_run() {
    let dir = TempDir::new("keep-bad");
    let path = sweep_file(&dir);
    let out = dir.join("out");
    let f = shoal(
        &[
            "sweep",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--keep-runs",
            "2,9",
        ],
        DEADLINE,
    );
    assert_ne!(f.status.code(), Some(0));
    assert!(f.stderr.contains("run 9"), "{}", f.stderr);
    assert!(!out.exists());
}
