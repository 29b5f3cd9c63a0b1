//! The safety filter through the real executable: from a random start where the paper's law
//! drives vehicles into each other, the filtered fleet keeps its separation, forms, and flies
//! the same bytes in lockstep as in one process, every row re-integrating.

use shoal_tests::*;
use std::path::{Path, PathBuf};
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(240);

/// `scenarios/hexagon-random-start.toml` at seed 1 (a draw where the raw law collides twice),
/// with the filter on or off.
fn random_start(dir: &TempDir, filter: bool) -> PathBuf {
    let text = std::fs::read_to_string(scenario("hexagon-random-start.toml")).unwrap();
    let path = dir.join(&format!("hexagon-seed1-{filter}.toml"));
    let text = text.replace(
        "[safety]\nfilter = true\n",
        &format!("[safety]\nfilter = {filter}\n"),
    );
    assert!(
        text.contains(&format!("filter = {filter}")),
        "the scenario writes [safety]"
    );
    std::fs::write(&path, format!("seed = 1\n{text}")).unwrap();
    path
}

fn run(file: &Path, out: &Path, mode: &str) {
    run_scenario(
        file,
        out,
        &["--mode", mode, "--no-plots", "--force"],
        DEADLINE,
    );
}

#[test]
fn from_a_start_where_the_raw_law_collides_the_filtered_fleet_keeps_apart_in_every_mode_alike() {
    let _heavy = heavy();
    let dir = TempDir::new("safety");
    let (raw, ip, ls) = (dir.join("raw"), dir.join("ip"), dir.join("ls"));
    run(&random_start(&dir, false), &raw, "in-process");
    let filtered = random_start(&dir, true);
    run(&filtered, &ip, "in-process");
    run(&filtered, &ls, "lockstep");
    let r = summary(&raw);
    assert!(r["collisions"].as_u64().unwrap() >= 1, "the raw law: {r}");
    let s = summary(&ip);
    assert_eq!(s["collisions"], 0);
    let closest = s["min_distance_m"].as_f64().unwrap();
    assert!(closest >= 1.5 - 0.01, "closest approach {closest} m");
    // It still forms: the filter gives way, then lets the law finish.
    assert!(s["final_shape_error_m"].as_f64().unwrap() < 1e-6, "{s}");
    for f in ["trajectory.csv", "formation.csv"] {
        let (a, b) = (
            std::fs::read(ls.join(f)).unwrap(),
            std::fs::read(ip.join(f)).unwrap(),
        );
        assert!(a == b, "{f}: lockstep and in-process differ");
    }
    let (worst, pairs) = reintegration_error(&ls);
    assert!(pairs > 6 * 19_000, "{pairs}");
    assert!(
        worst < 1e-9,
        "a logged input is not the one applied: {worst}"
    );
}
