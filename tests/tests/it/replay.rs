//! Issue "records a user can open and replay": `shoal replay DIR --out OUT` re-runs a realtime
//! run from the record its processes kept (`DIR/replay/`) and reproduces `trajectory.csv` and
//! `formation.csv` byte for byte, faults included; a record that does not hold is named by
//! process and step or tick; runs without a record are refused saying why.

use shoal_core::record::{TickLayout, TrajectoryRecord};
use shoal_tests::*;
use std::path::Path;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(240);

/// The hexagon in realtime at `time_scale` into `out`, with `extra` arguments.
fn realtime_hexagon(out: &Path, time_scale: &str, extra: &[&str]) {
    let mut args = vec![
        "run",
        "scenarios/hexagon.toml",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--no-plots",
        "--mode",
        "realtime",
        "--time-scale",
        time_scale,
    ];
    args.extend_from_slice(extra);
    shoal(&args, DEADLINE).assert_success();
}

/// `shoal replay DIR --out OUT`, finished.
fn replay_of(dir: &Path, out: &Path) -> Finished {
    shoal(
        &[
            "replay",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        DEADLINE,
    )
}

fn kinds(out: &Path, kind: &str) -> usize {
    events(out).iter().filter(|e| e["kind"] == kind).count()
}

#[test]
fn a_realtime_run_with_kills_freezes_and_a_coordinator_restart_replays_byte_for_byte() {
    let _heavy = heavy();
    let dir = TempDir::new("replay");
    let out = dir.join("out");
    realtime_hexagon(
        &out,
        "10",
        &[
            "--fault",
            "kill:3@20",
            "--fault",
            "stop:2@40-50",
            "--fault",
            "stop:coordinator@60-61",
            "--fault",
            "kill:coordinator@80",
            "--fault",
            "kill:5@120",
            "--restart-vehicles",
            "on-failure",
            "--restart-coordinator",
            "on-failure",
        ],
    );
    // Every fault took effect: two vehicle losses by exit, one by deadline, a coordinator
    // restarted; the record holds both coordinator incarnations.
    assert_eq!(kinds(&out, "fault_injected"), 7);
    assert_eq!(kinds(&out, "restarted"), 3);
    assert!(out.join("replay/formation-1.ticks").is_file());
    assert!(!out.join(".parts").exists());
    let replay = assert_replays_exactly(&out);
    // The replay is a results directory of its own: its scenario, no record of its own.
    assert!(replay.join("scenario.toml").is_file());
    assert!(!replay.join(".parts").exists());
}

#[test]
fn a_record_that_does_not_hold_is_named_by_process_and_step_and_writes_no_results() {
    let _heavy = heavy();
    let dir = TempDir::new("diverge");
    let out = dir.join("out");
    realtime_hexagon(&out, "20", &["--fault", "kill:4@30"]);
    let pristine = std::fs::read(out.join("replay/vehicle-2.rows")).unwrap();
    // Vehicle 2's x at step 500, moved by a micrometre.
    let mut bytes = pristine.clone();
    let at = 500 * TrajectoryRecord::BYTES + 8;
    let x = f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) + 1e-6;
    bytes[at..at + 8].copy_from_slice(&x.to_le_bytes());
    std::fs::write(out.join("replay/vehicle-2.rows"), &bytes).unwrap();
    let replay = dir.join("replay");
    let f = replay_of(&out, &replay);
    assert_eq!(f.code(), Some(1), "{}", f.stderr);
    let line = f.stderr.trim();
    assert_eq!(line.lines().count(), 1, "{line}");
    assert!(
        line.contains("vehicle 2 (incarnation 0) at step 500 (t = 5 s)")
            && line.contains("x: recorded"),
        "{line}"
    );
    assert!(
        !replay.join("trajectory.csv").exists(),
        "no result from a diverged replay"
    );
    std::fs::write(out.join("replay/vehicle-2.rows"), &pristine).unwrap();
    // The coordinator's record says it used vehicle 1's state of the step before at tick 1000.
    let ticks = out.join("replay/formation-0.ticks");
    let mut t = std::fs::read(&ticks).unwrap();
    let layout = TickLayout { n: 6 };
    let rec = 1000 * layout.bytes();
    let k = u64::from_le_bytes(t[rec..rec + 8].try_into().unwrap());
    assert_eq!(k, 1000);
    let seq_at = rec + 16;
    let seq = u64::from_le_bytes(t[seq_at..seq_at + 8].try_into().unwrap());
    t[seq_at..seq_at + 8].copy_from_slice(&(seq - 1).to_le_bytes());
    std::fs::write(&ticks, &t).unwrap();
    let f = replay_of(&out, &replay);
    assert_eq!(f.code(), Some(1), "{}", f.stderr);
    assert!(
        f.stderr.contains(
            "the coordinator (incarnation 0) at tick 1000 (t = 10 s): its formation record differs"
        ),
        "{}",
        f.stderr
    );
}

#[test]
fn runs_without_a_record_are_refused_saying_how_to_reproduce_them() {
    let _heavy = heavy();
    let dir = TempDir::new("norecord");
    let lockstep = dir.join("lockstep");
    run_quiet(&scenario("triangle.toml"), &lockstep, "lockstep");
    let f = shoal(
        &[
            "replay",
            lockstep.to_str().unwrap(),
            "--out",
            dir.join("r").to_str().unwrap(),
        ],
        DEADLINE,
    );
    assert_eq!(f.code(), Some(2), "{}", f.stderr);
    assert!(f.stderr.contains("no replay record"), "{}", f.stderr);
    assert!(
        f.stderr.contains("running its scenario.toml again"),
        "{}",
        f.stderr
    );
    let unrecorded = dir.join("unrecorded");
    realtime_hexagon(&unrecorded, "40", &["--no-replay-record"]);
    assert!(!unrecorded.join("replay").exists());
    assert!(unrecorded.join("trajectory.csv").is_file());
}
