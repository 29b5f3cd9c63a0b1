//! Broken and hostile peers, through the real processes: the child binaries' `--misbehave`
//! fixture (passed on by `shoal run --misbehave WHO:KIND@T`) makes one send garbage, and the
//! others must refuse it, quarantine or hold, and finish.

use serde_json::Value;
use shoal_tests::*;
use std::path::Path;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(180);

fn run(name: &str, out: &Path, extra: &[&str]) -> Finished {
    let _heavy = heavy();
    let mut args = vec![
        "run",
        name,
        "--out",
        out.to_str().unwrap(),
        "--force",
        "--quiet",
        "--no-plots",
    ];
    args.extend_from_slice(extra);
    shoal(&args, DEADLINE)
}

fn every_row_is_finite(out: &Path) {
    for r in trajectory_rows(&out.join("trajectory.csv")) {
        let values = [
            r.t_s,
            r.x_m,
            r.y_m,
            r.psi_rad,
            r.u_mps,
            r.v_mps,
            r.r_radps,
            r.surge_force_n,
            r.yaw_moment_nm,
            r.psi_d_rad,
            r.u1_mps2,
            r.u2_mps2,
        ];
        assert!(values.iter().all(|v| v.is_finite()), "{r:?}");
    }
}

#[test]
fn a_vehicle_sending_nan_is_quarantined_and_the_other_five_finish_in_formation() {
    let dir = TempDir::new("nan");
    let out = dir.join("out");
    run("scenarios/hexagon.toml", &out, &["--misbehave", "3:nan@50"]).assert_success();
    let ev = events(&out);
    let lost: Vec<&Value> = ev
        .iter()
        .filter(|e| e["kind"] == "fault_detected")
        .collect();
    assert_eq!(lost.len(), 1, "{lost:?}");
    assert_eq!(lost[0]["vehicle_id"], 3);
    assert_eq!(lost[0]["cause"], "invalid");
    assert!(lost[0]["detail"]
        .as_str()
        .unwrap()
        .contains("vehicle 3 sent `x_m` = NaN is not finite"));
    assert_eq!(lost[0]["t_s"], 50.0);
    // One quarantine, one answer: the five re-form, and vehicle 3 says once that it holds
    // (not a safe-mode switch per tick the fleet no longer waits for it).
    let safe: Vec<&Value> = ev.iter().filter(|e| e["kind"] == "safe_mode").collect();
    assert_eq!(safe.len(), 1, "{safe:?}");
    assert_eq!(
        (safe[0]["vehicle_id"].as_u64(), safe[0]["on"].as_bool()),
        (Some(3), Some(true))
    );
    assert!(safe[0]["detail"]
        .as_str()
        .unwrap()
        .starts_with("excluded from the formation"));
    let faults = fault_counts(&out);
    assert_eq!(
        (faults["detected"].as_u64(), faults["quarantined"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(faults["reconfigured"], 1);
    assert!(
        faults["worst_detection_ms"].is_null(),
        "a message has no moment of death: {faults}"
    );
    every_row_is_finite(&out);
    // The five others fly on in formation: at the end, the shape of the five is held.
    let rows = formation_rows(&out.join("formation.csv"));
    let last = rows.last().unwrap();
    assert_eq!((last.t_s, last.n_active), (200.0, 5));
    assert!(
        last.shape_error_m < 0.05,
        "shape error {}",
        last.shape_error_m
    );
    let s = summary(&out);
    assert_eq!(s["status"], "ok");
    // The safety filter keeps the five off the quarantined hull (1.5 m: two radii and the
    // margin, plus what its age adds); the raw law passes through it.
    assert_eq!(s["collisions"], 0, "{}", s["min_distance_m"]);
    assert!(
        s["min_distance_m"].as_f64().unwrap() >= 1.5,
        "{}",
        s["min_distance_m"]
    );
    let c = s["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["process"] == "coordinator")
        .unwrap();
    assert!(c["stats"]["rejected_samples"].as_u64().unwrap() > 1000);
}

#[test]
fn without_the_safety_filter_the_paper_law_drives_a_vehicle_into_the_quarantined_one() {
    let dir = TempDir::new("nan-raw");
    let raw = dir.join("hexagon-raw.toml");
    let text = std::fs::read_to_string(scenario("hexagon.toml")).unwrap();
    std::fs::write(&raw, format!("{text}\n[safety]\nfilter = false\n")).unwrap();
    let out = dir.join("out");
    run(raw.to_str().unwrap(), &out, &["--misbehave", "3:nan@50"]).assert_success();
    let s = summary(&out);
    assert!(s["collisions"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(s["min_distance_ids"], serde_json::json!([1, 3]));
    assert!(
        s["min_distance_m"].as_f64().unwrap() < 1.0,
        "{}",
        s["min_distance_m"]
    );
}

#[test]
fn each_kind_of_garbage_from_a_vehicle_is_refused_naming_why() {
    for (kind, why) in [
        ("inf", "vehicle 2 sent `u_mps` = inf is not finite"),
        ("wrong-id", "vehicle 2 sent a state naming vehicle 3"),
        ("stale-seq", "its sequence went back"),
    ] {
        let dir = TempDir::new(kind);
        let out = dir.join("out");
        let fixture = format!("2:{kind}@20");
        run("scenarios/triangle.toml", &out, &["--misbehave", &fixture]).assert_success();
        let ev = events(&out);
        let lost = ev
            .iter()
            .find(|e| e["kind"] == "fault_detected")
            .unwrap_or_else(|| panic!("{kind}: no detection in {ev:?}"));
        assert_eq!(
            (lost["vehicle_id"].as_u64(), lost["cause"].as_str()),
            (Some(2), Some("invalid"))
        );
        let detail = lost["detail"].as_str().unwrap();
        assert!(detail.contains(why), "{kind}: {detail}");
        assert!(lost["t_s"].as_f64().unwrap() >= 20.0);
        every_row_is_finite(&out);
        let last = formation_rows(&out.join("formation.csv")).pop().unwrap();
        assert_eq!(last.n_active, 2, "{kind}: the other two fly on");
    }
}

#[test]
fn a_coordinator_sending_nan_commands_puts_every_vehicle_in_safe_mode_and_no_row_is_nan() {
    let dir = TempDir::new("cnan");
    let out = dir.join("out");
    // The time scale only sets the pace of vehicles on their own (safe mode) in lockstep.
    let f = run(
        "scenarios/triangle.toml",
        &out,
        &["--misbehave", "coordinator:nan@290", "--time-scale", "50"],
    );
    f.assert_success();
    let ev = events(&out);
    for id in 1..=3 {
        let safe = ev
            .iter()
            .find(|e| e["kind"] == "safe_mode" && e["vehicle_id"] == id && e["on"] == true)
            .unwrap_or_else(|| panic!("vehicle {id} never in safe mode: {ev:?}"));
        let detail = safe["detail"].as_str().unwrap();
        assert!(
            detail.contains("invalid command") && detail.contains("NaN"),
            "{detail}"
        );
        assert_eq!(safe["t_s"], 290.0);
    }
    every_row_is_finite(&out);
    let rows = trajectory_rows(&out.join("trajectory.csv"));
    assert!(rows
        .iter()
        .filter(|r| r.t_s >= 290.0)
        .all(|r| r.u1_mps2 == 0.0 && r.surge_force_n == 0.0));
}

#[test]
fn a_lockstep_run_whose_every_vehicle_died_ends_with_its_error_instead_of_hanging() {
    let dir = TempDir::new("alone");
    let out = dir.join("out");
    let f = run(
        "scenarios/triangle.toml",
        &out,
        &[
            "--fault", "kill:1@5", "--fault", "kill:2@5", "--fault", "kill:3@5",
        ],
    );
    assert_eq!(f.code(), Some(1), "{}", f.stderr);
    assert!(
        f.stderr.contains("no vehicle left in the formation"),
        "{}",
        f.stderr
    );
    assert!(f.elapsed < Duration::from_secs(60), "{:?}", f.elapsed);
    let s = summary(&out);
    assert_eq!(s["status"], "failed");
    assert!(s["error"].as_str().unwrap().contains("no vehicle left"));
    assert!(ipc_leftovers_of(s["launcher_pid"].as_i64().unwrap() as i32).is_empty());
}
