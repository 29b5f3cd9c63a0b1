//! Issue "a thousand vehicles, placed by measurement" (first part): `--pin auto` chooses a
//! lockstep fleet's placement by running its futex floor three ways (one CPU, unpinned, split
//! over the CPUs) on this machine at the start of the run, and `summary.json` says what it chose and why; an explicit `--pin` is
//! kept and said to be asked for.

use shoal_tests::*;
use std::time::Duration;

fn run(out: &std::path::Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["--no-plots"];
    args.extend_from_slice(extra);
    let triangle = scenario("triangle.toml");
    run_scenario(&triangle, out, &args, Duration::from_secs(120));
    summary(out)
}

#[test]
fn auto_places_a_lockstep_fleet_by_its_measured_floor_and_says_why() {
    let _heavy = heavy();
    let dir = TempDir::new("placement");
    let s = run(&dir.join("auto"), &["--mode", "lockstep"]);
    let p = &s["placement"];
    let probe = &p["probe"];
    assert_eq!(probe["n"], 3, "{p}");
    let one_cpu = probe["one_cpu_ticks_per_s"].as_f64().unwrap();
    let unpinned = probe["unpinned_ticks_per_s"].as_f64().unwrap();
    let split = probe["split_ticks_per_s"].as_f64().unwrap();
    assert!(
        one_cpu > 1000.0 && unpinned > 1000.0 && split > 1000.0,
        "{p}"
    );
    // Its cost is the bench's to report (in its figures here), not a test's to time.
    assert!(probe["probe_s"].as_f64().unwrap() > 0.0, "{p}");
    // The fastest placement, another than one CPU only when clearly faster.
    let (other, other_rate) = if split > unpinned {
        ("spread", split)
    } else {
        ("none", unpinned)
    };
    let want = if other_rate >= 1.05 * one_cpu {
        other
    } else {
        "one-cpu"
    };
    assert_eq!(p["pin"], want, "{p}");
    assert_eq!(s["pin"], want, "the processes got what was chosen");
    assert!(p["why"].as_str().unwrap().starts_with("measured: "), "{p}");

    let s = run(
        &dir.join("asked"),
        &["--mode", "lockstep", "--pin", "one-cpu"],
    );
    assert_eq!(s["pin"], "one-cpu");
    assert_eq!(s["placement"]["why"], "--pin one-cpu");
    assert!(s["placement"].get("probe").is_none());

    let s = run(&dir.join("in-process"), &["--mode", "in-process"]);
    assert!(s.get("placement").is_none(), "one process has no placement");
}
