//! Issue "fault tolerance": kill -9, SIGSTOP/SIGCONT, coordinator loss with restart, vehicle
//! restart, an outside `kill -9`, and a long run with many kills, in lockstep and realtime.
//! Each checks the detection latency bound, that the run finishes, the survivors' geometry,
//! rejoin, that every produced row is in trajectory.csv, and that nothing is left behind; and
//! each realtime run is replayed (`shoal replay`) to its exact bytes.

use serde_json::Value;
use shoal_tests::*;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(240);
/// The hexagon's control period (dt), s.
const DT_S: f64 = 0.01;
/// Realtime runs' `--time-scale` (simulated seconds per wall second).
const TIME_SCALE: f64 = 10.0;

fn of_kind<'a>(ev: &'a [Value], kind: &str) -> Vec<&'a Value> {
    ev.iter().filter(|e| e["kind"] == kind).collect()
}

fn run_faulted(out: &Path, mode: &str, extra: &[&str]) -> Finished {
    let mut args = vec![
        "run".to_owned(),
        scenario("hexagon.toml").display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--quiet".into(),
        "--no-plots".into(),
        "--mode".into(),
        mode.into(),
    ];
    if mode == "realtime" && !extra.contains(&"--time-scale") {
        args.extend(["--time-scale".into(), TIME_SCALE.to_string()]);
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    shoal(&refs, DEADLINE)
}

/// Last row of each vehicle in trajectory.csv: (t, x, y), and the row count per vehicle.
fn last_positions(out: &Path) -> (Vec<(f64, f64, f64)>, Vec<usize>) {
    let mut last = vec![(f64::NAN, f64::NAN, f64::NAN); 6];
    let mut count = vec![0; 6];
    for r in trajectory_rows(&out.join("trajectory.csv")) {
        let i = r.vehicle_id as usize - 1;
        last[i] = (r.t_s, r.x_m, r.y_m);
        count[i] += 1;
    }
    (last, count)
}

fn slots(out: &Path) -> Vec<(f64, f64)> {
    summary(out)["formation"]["slots_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s[0].as_f64().unwrap(), s[1].as_f64().unwrap()))
        .collect()
}

/// The survivors' pairwise distances equal their slots' pairwise distances.
fn assert_geometry(out: &Path, who: &[usize], tol_m: f64) {
    let (last, _) = last_positions(out);
    let d = slots(out);
    for (a, &i) in who.iter().enumerate() {
        for &j in &who[a + 1..] {
            let got = ((last[i].1 - last[j].1).powi(2) + (last[i].2 - last[j].2).powi(2)).sqrt();
            let want = ((d[i].0 - d[j].0).powi(2) + (d[i].1 - d[j].1).powi(2)).sqrt();
            assert!(
                (got - want).abs() < tol_m,
                "vehicles {} and {}: {got} m apart, slots {want} m",
                i + 1,
                j + 1
            );
        }
    }
}

fn assert_clean(out: &Path) {
    let pid = summary(out)["launcher_pid"].as_i64().unwrap() as i32;
    assert!(
        ipc_leftovers_of(pid).is_empty(),
        "{:?}",
        ipc_leftovers_of(pid)
    );
    assert!(processes_mentioning(out.to_str().unwrap()).is_empty());
}

fn assert_exit_detected_fast(ev: &[Value], vehicle: u64, t_fault: f64, realtime: bool) {
    let d = of_kind(ev, "fault_detected");
    let det = d
        .iter()
        .find(|e| e["vehicle_id"] == vehicle)
        .unwrap_or_else(|| panic!("no detection of vehicle {vehicle}: {ev:?}"));
    assert_eq!(det["cause"], "exited", "{det}");
    let latency = det["detection_latency_ms"].as_f64().expect("latency");
    assert!(latency < 5.0, "detected after {latency} ms");
    // Noticed within 3 steps of the process being gone. In realtime the fleet's clock runs on
    // wall time: the launcher's kill may itself come a few ms after its nominal time (it is a
    // normally scheduled process beside a SCHED_FIFO fleet), and the kernel then takes 1-6 ms
    // to tear the process down, so there the steps count from when the exit became visible.
    let t = det["t_sim_s"].as_f64().unwrap();
    let gone_at = if realtime {
        let kill = of_kind(ev, "fault_injected")
            .into_iter()
            .find(|e| e["vehicle_id"] == vehicle && e["action"] == "kill")
            .unwrap_or_else(|| panic!("no kill of vehicle {vehicle}: {ev:?}"));
        let killed_at = kill["wall_s"].as_f64().expect("wall_s") * TIME_SCALE;
        let since_fault_ms = det["since_fault_ms"].as_f64().expect("since_fault_ms");
        killed_at.max(t_fault) + (since_fault_ms - latency) / 1e3 * TIME_SCALE
    } else {
        t_fault
    };
    assert!(
        t - gone_at <= 3.0 * DT_S + 1e-9,
        "detected at t = {t}, fault at {t_fault}, process gone at t = {gone_at}: {det}"
    );
}

/// `summary.json`'s `faults` of `out` (checked against its events), with these counts.
fn assert_fault_counts(out: &Path, expected: &[(&str, u64)]) -> Value {
    let faults = fault_counts(out);
    for &(field, n) in expected {
        assert_eq!(faults[field], n, "{field}: {faults}");
    }
    faults
}

fn kill_a_vehicle(mode: &str) {
    let _heavy = heavy();
    let dir = TempDir::new("kill");
    let out = dir.join("out");
    run_faulted(&out, mode, &["--fault", "kill:3@60"]).assert_success();
    let ev = events(&out);
    assert_eq!(of_kind(&ev, "fault_injected").len(), 1);
    assert_exit_detected_fast(&ev, 3, 60.0, mode == "realtime");
    let last = of_kind(&ev, "reconfigured")
        .last()
        .copied()
        .cloned()
        .unwrap();
    assert_eq!(last["n_active"], 5);
    // One kill, one detection, one reconfiguration; nobody else had to hold.
    let faults = assert_fault_counts(
        &out,
        &[
            ("injected", 1),
            ("detected", 1),
            ("quarantined", 0),
            ("reconfigured", 1),
            ("rejoined", 0),
        ],
    );
    if mode == "lockstep" {
        // (Realtime: a host stall may put a vehicle in safe mode by deadline.)
        assert_eq!(faults["safe_mode_entries"], 0, "{faults}");
    }
    assert!(
        faults["worst_detection_ms"].as_f64().unwrap() < 5.0,
        "{faults}"
    );
    let tol = if mode == "lockstep" { 1e-3 } else { 0.1 };
    assert_geometry(&out, &[0, 1, 3, 4, 5], tol);
    // Every row: the killed vehicle's up to its death, the others' to the end.
    let (last_rows, count) = last_positions(&out);
    assert!(
        (59.9..60.05).contains(&last_rows[2].0),
        "vehicle 3's last row at {}",
        last_rows[2].0
    );
    assert!(count[2] >= 5990, "vehicle 3 has {} rows", count[2]);
    for i in [0, 1, 3, 4, 5] {
        assert_eq!(count[i], 20001, "vehicle {}", i + 1);
    }
    assert_eq!(summary(&out)["status"], "ok");
    assert_clean(&out);
    if mode == "realtime" {
        assert_replays_exactly(&out);
    }
}

#[test]
fn lockstep_kill_9_of_a_vehicle_is_detected_within_5_ms_and_survivors_keep_their_slots() {
    kill_a_vehicle("lockstep");
}

#[test]
fn realtime_kill_9_of_a_vehicle_is_detected_within_5_ms_and_survivors_keep_their_slots() {
    kill_a_vehicle("realtime");
}

fn stop_and_continue(mode: &str) {
    let _heavy = heavy();
    let dir = TempDir::new("stop");
    let out = dir.join("out");
    run_faulted(&out, mode, &["--fault", "stop:2@40-45"]).assert_success();
    let ev = events(&out);
    let det: Vec<_> = of_kind(&ev, "fault_detected")
        .into_iter()
        .filter(|e| e["vehicle_id"] == 2)
        .collect();
    assert_eq!(det.len(), 1, "{det:?}");
    assert_eq!(det[0]["cause"], "deadline");
    // Default deadline: lockstep 250 ms; realtime 3 control periods at 10x = 3 ms, floored at 50 ms.
    let deadline_ms = if mode == "lockstep" { 250.0 } else { 50.0 };
    let latency = det[0]["detection_latency_ms"].as_f64().unwrap();
    assert!(
        // The deadline runs from the vehicle's last message, sent up to a control period before
        // the SIGSTOP landed.
        latency >= deadline_ms - 5.0 && latency < deadline_ms + 200.0,
        "detected after {latency} ms"
    );
    let rejoined = of_kind(&ev, "rejoined");
    assert!(
        rejoined
            .iter()
            .any(|e| e["vehicle_id"] == 2 && e["t_sim_s"].as_f64().unwrap() >= 45.0),
        "{ev:?}"
    );
    assert_eq!(of_kind(&ev, "reconfigured").last().unwrap()["n_active"], 6);
    // The frozen vehicle holds once, from its freeze until it is back in the formation
    // (realtime: a host stall may put others in safe mode by deadline, as in
    // `coordinator_loss`; vehicle 2's first entry is still its freeze's).
    let safe: Vec<_> = of_kind(&ev, "safe_mode");
    let own: Vec<_> = safe.iter().filter(|e| e["vehicle_id"] == 2).collect();
    assert_eq!(
        own.first().map(|e| &e["on"]),
        Some(&Value::Bool(true)),
        "{own:?}"
    );
    assert!(own
        .iter()
        .any(|e| e["on"] == false && e["t_s"].as_f64().unwrap() >= 45.0));
    let faults = assert_fault_counts(
        &out,
        &[
            ("injected", 2),
            ("detected", 1),
            ("reconfigured", 2),
            ("rejoined", 1),
        ],
    );
    if mode == "lockstep" {
        assert_eq!(safe.len(), 2, "{safe:?}");
        assert_eq!(faults["safe_mode_entries"], 1, "{faults}");
    }
    let tol = if mode == "lockstep" { 1e-3 } else { 0.1 };
    assert_geometry(&out, &[0, 1, 2, 3, 4, 5], tol);
    assert_clean(&out);
    if mode == "realtime" {
        assert_replays_exactly(&out);
    }
}

#[test]
fn lockstep_sigstop_is_detected_by_deadline_and_sigcont_rejoins() {
    stop_and_continue("lockstep");
}

#[test]
fn realtime_sigstop_is_detected_by_deadline_and_sigcont_rejoins() {
    stop_and_continue("realtime");
}

fn coordinator_loss(mode: &str) {
    let _heavy = heavy();
    let dir = TempDir::new("coord");
    let out = dir.join("out");
    run_faulted(
        &out,
        mode,
        &[
            "--fault",
            "kill:coordinator@80",
            "--restart-coordinator",
            "on-failure",
        ],
    )
    .assert_success();
    let ev = events(&out);
    // Every vehicle notices the death (pidfd) and enters safe mode; its first entry from the
    // kill on is the detection (a second, brief one while the new coordinator takes over is
    // allowed; so is an earlier one by deadline, when a host stall of this VM held the
    // coordinator's commands back past the vehicles' 50 ms realtime deadline).
    for id in 1..=6u64 {
        let first = of_kind(&ev, "safe_mode")
            .into_iter()
            .find(|e| {
                e["on"] == true && e["vehicle_id"] == id && e["t_s"].as_f64().unwrap() >= 79.99
            })
            .unwrap_or_else(|| panic!("vehicle {id} never entered safe mode"));
        assert_eq!(first["detail"], "coordinator process exited", "{first}");
        let latency = first["detection_latency_ms"].as_f64().unwrap();
        assert!(latency < 5.0, "safe mode after {latency} ms: {first}");
    }
    assert_eq!(of_kind(&ev, "restarted").len(), 1);
    // Each vehicle holds once from the kill until the new coordinator steers it (realtime: a
    // host stall may add one by deadline, as above).
    let faults = fault_counts(&out);
    let entries = faults["safe_mode_entries"].as_u64().unwrap();
    if mode == "lockstep" {
        assert_eq!(entries, 6, "{faults}");
    } else {
        assert!((6..=12).contains(&entries), "{faults}");
    }
    assert_eq!(
        (&faults["detected"], &faults["rejoined"]),
        (&Value::from(0), &Value::from(6))
    );
    assert!(
        faults["worst_detection_ms"].as_f64().unwrap() < 5.0,
        "{faults}"
    );
    assert!(
        of_kind(&ev, "safe_mode")
            .iter()
            .filter(|e| e["on"] == false)
            .count()
            >= 6,
        "control resumed for all"
    );
    assert_eq!(of_kind(&ev, "reconfigured").last().unwrap()["n_active"], 6);
    let (_, count) = last_positions(&out);
    assert!(
        count.iter().all(|&c| c == 20001),
        "vehicles keep integrating and logging: {count:?}"
    );
    let tol = if mode == "lockstep" { 1e-3 } else { 0.1 };
    assert_geometry(&out, &[0, 1, 2, 3, 4, 5], tol);
    assert_eq!(summary(&out)["status"], "ok");
    assert_clean(&out);
    if mode == "realtime" {
        assert_replays_exactly(&out);
    }
}

#[test]
fn lockstep_coordinator_loss_enters_safe_mode_and_a_restarted_coordinator_takes_over() {
    coordinator_loss("lockstep");
}

#[test]
fn realtime_coordinator_loss_enters_safe_mode_and_a_restarted_coordinator_takes_over() {
    coordinator_loss("realtime");
}

fn vehicle_restart(mode: &str) {
    let _heavy = heavy();
    let dir = TempDir::new("restart");
    let out = dir.join("out");
    run_faulted(
        &out,
        mode,
        &["--fault", "kill:3@60", "--fault", "restart:3@90"],
    )
    .assert_success();
    let ev = events(&out);
    assert_exit_detected_fast(&ev, 3, 60.0, mode == "realtime");
    assert_eq!(of_kind(&ev, "restarted").len(), 1);
    let rejoin = of_kind(&ev, "rejoined")
        .into_iter()
        .find(|e| e["vehicle_id"] == 3)
        .expect("vehicle 3 rejoined");
    assert_eq!(rejoin["incarnation"], 1);
    assert_eq!(of_kind(&ev, "reconfigured").last().unwrap()["n_active"], 6);
    let (last, count) = last_positions(&out);
    assert_eq!(last[2].0, 200.0, "the restarted vehicle logs to the end");
    if mode == "lockstep" {
        // Its missed time is replayed in safe mode: every step has its row.
        assert_eq!(count[2], 20001, "vehicle 3: {} rows", count[2]);
        assert_eq!(rejoin["t_s"], 90.0, "back at the restart's tick");
    } else {
        assert!(
            count[2] > 15000 && count[2] < 20001,
            "vehicle 3: {} rows (none while it was dead)",
            count[2]
        );
    }
    let tol = if mode == "lockstep" { 1e-3 } else { 0.25 };
    assert_geometry(&out, &[0, 1, 2, 3, 4, 5], tol);
    assert_clean(&out);
    if mode == "realtime" {
        assert_replays_exactly(&out);
    }
}

#[test]
fn lockstep_a_killed_vehicle_restarted_rejoins_and_restores_n() {
    vehicle_restart("lockstep");
}

#[test]
fn realtime_a_killed_vehicle_restarted_rejoins_and_restores_n() {
    vehicle_restart("realtime");
}

#[test]
fn a_kill_9_from_outside_is_handled_like_an_injected_one() {
    let _heavy = heavy();
    let dir = TempDir::new("outside");
    let out = dir.join("out");
    let mut cmd = Command::new(bin("shoal"));
    cmd.args([
        "run",
        scenario("hexagon.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--no-plots",
        "--mode",
        "realtime",
        "--time-scale",
        "10",
    ])
    .current_dir(repo_root());
    let guard = ChildGuard::spawn(&mut cmd);
    let part = out.join(".parts/formation-0.rows");
    wait_until("the run to be under way", Duration::from_secs(30), || {
        formation_records(&part, 6) > 200
    });
    let victim = vehicle_process(&out, 4).expect("vehicle 4's process");
    shoal_ipc::process::signal(victim, Signal::KILL).expect("kill -9 of vehicle 4");
    guard.wait_with_deadline(DEADLINE).assert_success();
    let ev = events(&out);
    let exited = of_kind(&ev, "process_exited");
    assert!(
        exited
            .iter()
            .any(|e| e["vehicle_id"] == 4 && e["status"] == "killed by signal 9"),
        "{ev:?}"
    );
    let det = of_kind(&ev, "fault_detected")
        .into_iter()
        .find(|e| e["vehicle_id"] == 4)
        .expect("detected");
    assert_eq!(det["cause"], "exited");
    assert!(det["detection_latency_ms"].as_f64().unwrap() < 5.0, "{det}");
    assert_geometry(&out, &[0, 1, 2, 4, 5], 0.1);
    assert_clean(&out);
    assert_replays_exactly(&out);
}

#[test]
fn a_long_realtime_run_with_20_kills_and_restarts_finishes_with_the_full_formation() {
    let _heavy = heavy();
    let dir = TempDir::new("many");
    let out = dir.join("out");
    // 20 kills between 20 s and 96 s of a 200 s run, vehicles drawn by a fixed LCG: a
    // restarted vehicle is led back by the rejoin glide at 0.75 m/s, so one back 50 m behind
    // takes a minute to reach its slot, and the formation is whole well before the end.
    let mut seed: u64 = 0x5eed;
    let mut specs = Vec::new();
    for i in 0..20 {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let id = (seed >> 33) % 6 + 1;
        specs.push(format!("kill:{id}@{}", 20 + 4 * i));
    }
    let mut args: Vec<&str> = vec![
        "--restart-vehicles",
        "on-failure",
        "--max-restarts",
        "10",
        "--restart-backoff-ms",
        "50",
    ];
    for s in &specs {
        args.extend(["--fault", s.as_str()]);
    }
    let mut full = vec!["--time-scale", "20"];
    full.extend(args);
    let f = run_faulted(&out, "realtime", &full);
    f.assert_success();
    let ev = events(&out);
    let injected = of_kind(&ev, "fault_injected").len();
    let skipped = of_kind(&ev, "fault_skipped").len();
    assert_eq!(injected + skipped, 20);
    assert!(
        injected >= 15,
        "{injected} kills injected, {skipped} skipped (vehicle not yet back)"
    );
    let detections: Vec<_> = of_kind(&ev, "fault_detected")
        .into_iter()
        .filter(|e| e["cause"] == "exited")
        .collect();
    assert_eq!(detections.len(), injected, "every kill detected");
    for d in &detections {
        assert!(d["detection_latency_ms"].as_f64().unwrap() < 5.0, "{d}");
    }
    assert_eq!(of_kind(&ev, "restarted").len(), injected);
    assert_eq!(of_kind(&ev, "reconfigured").last().unwrap()["n_active"], 6);
    // The full formation is back: over the last 20 s, with all 6 active, the shape error's
    // median is under 0.1 m. Not the last instant alone: at time scale 20 a host stall of this
    // VM (tens of ms, seen in `shoal bench`'s timer floor) is seconds of simulated time in safe
    // mode, and one near the end left a 0.37 m transient in CI.
    let rows = formation_rows(&out.join("formation.csv"));
    let mut tail: Vec<f64> = rows
        .iter()
        .filter(|r| r.t_s >= 180.0 && r.n_active == 6)
        .map(|r| r.shape_error_m)
        .collect();
    assert!(
        tail.len() > 1000,
        "{} rows with 6 active in the last 20 s",
        tail.len()
    );
    tail.sort_by(f64::total_cmp);
    let median = tail[tail.len() / 2];
    assert!(
        median < 0.1,
        "median shape error {median} m over the last 20 s"
    );
    assert_geometry(&out, &[0, 1, 2, 3, 4, 5], 0.5);
    assert_clean(&out);
    assert_replays_exactly(&out);
}

/// Peak |u| and |v| of the rows `pick` selects.
fn peak_speeds(out: &Path, pick: impl Fn(&TrajectoryRow) -> bool) -> (f64, f64) {
    trajectory_rows(&out.join("trajectory.csv"))
        .iter()
        .filter(|r| pick(r))
        .fold((0.0f64, 0.0f64), |(u, v), r| {
            (u.max(r.u_mps.abs()), v.max(r.v_mps.abs()))
        })
}

#[test]
fn realtime_a_frozen_vehicle_replays_its_missed_time_in_safe_mode_and_every_row_reintegrates() {
    let _heavy = heavy();
    let dir = TempDir::new("thaw");
    let out = dir.join("out");
    // 20 s of simulated time frozen: 2 s of wall time at the tests' time scale (10).
    run_faulted(&out, "realtime", &["--fault", "stop:3@40-60"]).assert_success();
    let ev = events(&out);
    let safe: Vec<&Value> = of_kind(&ev, "safe_mode")
        .into_iter()
        .filter(|e| e["vehicle_id"] == 3)
        .collect();
    assert!(safe.len() >= 2, "{safe:?}");
    assert_eq!(safe[0]["on"], true);
    assert!(safe[0]["detail"].as_str().unwrap().contains("deadline"));
    let on_at = safe[0]["t_s"].as_f64().unwrap();
    assert!((40.0..41.0).contains(&on_at), "safe from {on_at}");
    let rejoin = of_kind(&ev, "rejoined")
        .into_iter()
        .find(|e| e["vehicle_id"] == 3)
        .expect("vehicle 3 rejoined");
    assert!(rejoin["t_s"].as_f64().unwrap() >= 59.0, "{rejoin}");
    // It logged every step (the frozen time replayed, held), and the log tells the truth.
    let (_, count) = last_positions(&out);
    assert_eq!(count[2], 20001, "vehicle 3's rows");
    let (worst, pairs) = reintegration_error(&out);
    assert!(pairs > 6 * 19_000, "{pairs} consecutive rows");
    assert!(
        worst < 1e-9,
        "a logged input is not the one applied: off by {worst}"
    );
    // No runaway: the fleet's own start-up transient (fault-free, in one process) sets the
    // scale; before, the thawed vehicle reached 35 m/s surge and 30 m/s sway.
    let (u0, v0) = peak_speeds(&fault_free_hexagon(dir.path()), |_| true);
    let (u3, v3) = peak_speeds(&out, |r| r.t_s > 40.0);
    // Measured 4.47 and 0.79 m/s against 4.56 and 1.66 (before the rejoin glide: 7.9 and
    // 1.9); the rejoin tick moves with the machine's timing, hence 3 % of room.
    assert!(
        u3 < 1.03 * u0 && v3 < 1.03 * v0,
        "after the thaw: {u3}, {v3} m/s; start-up: {u0}, {v0}"
    );
    assert_replays_exactly(&out);
}

/// The rows of a run's files, byte for byte.
fn bytes(out: &Path, file: &str) -> Vec<u8> {
    std::fs::read(out.join(file)).unwrap_or_else(|e| panic!("{}: {e}", out.join(file).display()))
}

/// Runs the lockstep hexagon twice in `dir` with `faults` and asserts that both runs wrote
/// the same `trajectory.csv` and `formation.csv`; returns the two results directories.
fn twice_the_same(dir: &TempDir, faults: &[&str]) -> Vec<std::path::PathBuf> {
    let outs: Vec<_> = (0..2).map(|i| dir.join(&format!("run{i}"))).collect();
    for out in &outs {
        run_faulted(out, "lockstep", faults).assert_success();
    }
    for file in ["trajectory.csv", "formation.csv"] {
        assert!(
            bytes(&outs[0], file) == bytes(&outs[1], file),
            "{file} differs between two runs with the same faults"
        );
    }
    outs
}

#[test]
fn lockstep_runs_with_the_same_freezes_kills_and_restarts_are_byte_identical() {
    let _heavy = heavy();
    let dir = TempDir::new("reproducible");
    let faults = [
        "--fault",
        "stop:2@40-45",
        "--fault",
        "kill:3@60",
        "--fault",
        "restart:3@90",
    ];
    let outs = twice_the_same(&dir, &faults);
    let ev = events(&outs[0]);
    let rejoined: Vec<(u64, f64)> = of_kind(&ev, "rejoined")
        .iter()
        .map(|e| {
            (
                e["vehicle_id"].as_u64().unwrap(),
                e["t_s"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(rejoined, [(2, 45.0), (3, 90.0)], "at the faults' ticks");
    // The thawed and the restarted vehicle replayed their missed time in safe mode: every
    // vehicle has every step's row, and every row re-integrates from the one before.
    let (_, count) = last_positions(&outs[0]);
    assert_eq!(count, [20001; 6]);
    let (worst, pairs) = reintegration_error(&outs[0]);
    assert_eq!(pairs, 6 * 20000);
    assert!(worst < 1e-9, "a row misses the next by {worst:e}");
    // Led back by the rejoin glide, no vehicle moves faster after a fault than the fleet's
    // own start-up made it.
    let (u0, v0) = peak_speeds(&fault_free_hexagon(dir.path()), |_| true);
    let (u, v) = peak_speeds(&outs[0], |r| r.t_s > 40.0);
    assert!(
        u <= u0 && v <= v0,
        "after the faults: {u}, {v} m/s; start-up: {u0}, {v0}"
    );
    for run in &outs {
        assert_clean(run);
    }
}

#[test]
fn lockstep_coordinator_kills_restarts_and_freezes_are_byte_identical_and_meet_at_their_ticks() {
    let _heavy = heavy();
    let dir = TempDir::new("reproducible-coordinator");
    let faults = [
        "--fault",
        "kill:coordinator@60",
        "--fault",
        "restart:coordinator@70",
        "--fault",
        "stop:coordinator@100-105",
    ];
    let outs = twice_the_same(&dir, &faults);
    // The vehicles held at the tick they lost the coordinator and replayed, in safe mode, to
    // the tick it came back at: every vehicle has every row, and every row re-integrates.
    let (_, count) = last_positions(&outs[0]);
    assert_eq!(count, [20001; 6]);
    let (worst, pairs) = reintegration_error(&outs[0]);
    assert_eq!(pairs, 6 * 20000);
    assert!(worst < 1e-9, "a row misses the next by {worst:e}");
    // The coordinator's own rows stop while it is away: 60 to 70 s and 100 to 105 s.
    let t: Vec<f64> = formation_rows(&outs[0].join("formation.csv"))
        .iter()
        .map(|r| r.t_s)
        .collect();
    let gaps: Vec<(f64, f64)> = t
        .windows(2)
        .filter(|w| w[1] - w[0] > 1.5 * DT_S)
        .map(|w| (w[0], w[1]))
        .collect();
    assert_eq!(gaps.len(), 2, "{gaps:?}");
    assert!(
        (gaps[0].1 - 70.0).abs() < 1e-9 && (gaps[1].1 - 105.0).abs() < 1e-9,
        "{gaps:?}"
    );
    let ev = events(&outs[0]);
    let on: Vec<_> = of_kind(&ev, "safe_mode")
        .into_iter()
        .filter(|e| e["on"] == true)
        .collect();
    assert!(
        on.len() >= 12,
        "each vehicle noticed each absence: {}",
        on.len()
    );
    for run in &outs {
        assert_clean(run);
    }
}

#[test]
fn lockstep_a_coordinator_gone_for_good_lets_the_vehicles_finish_alone_at_once() {
    let _heavy = heavy();
    let dir = TempDir::new("alone");
    let out = dir.join("out");
    let started = std::time::Instant::now();
    let done = run_faulted(&out, "lockstep", &["--fault", "kill:coordinator@60"]);
    assert!(
        !done.status.success(),
        "the run lost its coordinator: {}",
        done.stderr
    );
    // Told by the launcher that none is coming back, they do not pace 140 s of wall time.
    assert!(
        started.elapsed() < Duration::from_secs(60),
        "{:?}",
        started.elapsed()
    );
    let (last, count) = last_positions(&out);
    assert_eq!(count, [20001; 6], "every vehicle logged to the end");
    assert!(last.iter().all(|l| l.0 == 200.0));
}
