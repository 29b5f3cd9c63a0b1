//! Issue "a thousand vehicles": a 1024-vehicle fleet (past the 256 the protocol once carried)
//! starts and runs to the end in lockstep, byte-identical to one process, and in realtime, with
//! every vehicle's rows; `summary.json` reports the fleet's memory. No assertion is about a
//! time: the bench reports start-up and tick rate against N.

use shoal_tests::*;
use std::path::Path;
use std::time::Duration;

const N: usize = 1024;
const DEADLINE: Duration = Duration::from_secs(300);

fn run(scenario: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["--no-plots"];
    args.extend_from_slice(extra);
    run_scenario(scenario, out, &args, DEADLINE);
    summary(out)
}

#[test]
fn a_1024_vehicle_fleet_runs_in_lockstep_byte_identical_to_one_process_and_in_realtime() {
    let _heavy = heavy();
    let dir = TempDir::new("scale");
    let ring = dir.join("ring.toml");
    ring_scenario(&ring, N, "");

    let lockstep = run(&ring, &dir.join("lockstep"), &["--mode", "lockstep"]);
    assert_eq!(lockstep["status"], "ok", "{lockstep}");
    assert_eq!(lockstep["n_vehicles"], N);
    let memory = &lockstep["memory"];
    assert_eq!(memory["vehicles"], N, "{memory}");
    let per_vehicle = memory["vehicle_pss_bytes"].as_u64().unwrap();
    let total = memory["total_pss_bytes"].as_u64().unwrap();
    assert!(
        per_vehicle > 0 && total >= per_vehicle * N as u64,
        "{memory}"
    );
    // The summary names the transform instead of writing its N^2 entries.
    assert_eq!(lockstep["formation"]["jacobi"], "helmert");
    assert_eq!(lockstep["formation"]["phi"], serde_json::json!([]));

    let one = run(&ring, &dir.join("in-process"), &["--mode", "in-process"]);
    assert_eq!(one["status"], "ok");
    for file in ["trajectory.csv", "formation.csv"] {
        let a = std::fs::read(dir.join("lockstep").join(file)).unwrap();
        let b = std::fs::read(dir.join("in-process").join(file)).unwrap();
        assert!(
            a == b,
            "{file}: lockstep differs from in-process at N = {N}"
        );
    }
    let rows = trajectory_rows(&dir.join("lockstep").join("trajectory.csv"));
    assert_eq!(rows.len(), N * 101, "every vehicle's 101 rows");

    // Realtime at a quarter of real time: 1024 processes waking at 25 Hz on two CPUs.
    let realtime = run(
        &ring,
        &dir.join("realtime"),
        &["--mode", "realtime", "--time-scale", "0.25"],
    );
    assert_eq!(realtime["status"], "ok", "{realtime}");
    let rows = trajectory_rows(&dir.join("realtime").join("trajectory.csv"));
    for id in [1, N as u32 / 2, N as u32] {
        let mine = rows.iter().filter(|r| r.vehicle_id == id).count();
        assert_eq!(mine, 101, "vehicle {id}'s rows in realtime");
    }
}
