//! Issue "torpedo-shaped vehicles": REMUS 100 fleets under the general model, the paper's
//! controller failing on them, the compensated controller holding the formation, a mixed fleet,
//! and the results keeping every vehicle's model.

use shoal_tests::{
    formation_rows, reintegration_error, run_quiet, scenario, shoal, summary, trajectory_rows,
    TempDir,
};
use std::path::{Path, PathBuf};
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(120);

fn run_in_process(name: &str, dir: &TempDir) -> PathBuf {
    let out = dir.join("out");
    run_quiet(&scenario(name), &out, "in-process");
    out
}

/// The largest shape and center errors over the second half of the run, m.
fn second_half_errors(out: &Path) -> (f64, f64) {
    let rows = formation_rows(&out.join("formation.csv"));
    let half = rows.last().unwrap().t_s / 2.0;
    rows.iter()
        .filter(|r| r.t_s >= half)
        .fold((0.0f64, 0.0f64), |(s, c), r| {
            (s.max(r.shape_error_m), c.max(r.center_error_m))
        })
}

/// Peaks of |r| (rad/s) and |tau_psi| (N m) over the rows with `t` in `[from, to)`.
fn peaks(out: &Path, from: f64, to: f64) -> (f64, f64) {
    trajectory_rows(&out.join("trajectory.csv"))
        .iter()
        .filter(|r| r.t_s >= from && r.t_s < to)
        .fold((0.0f64, 0.0f64), |(r, t), row| {
            (r.max(row.r_radps.abs()), t.max(row.yaw_moment_nm.abs()))
        })
}

#[test]
fn six_remus100_hold_the_hexagon_within_5_cm_without_spinning_up() {
    let dir = TempDir::new("remus_hex");
    let out = run_in_process("hexagon-remus100.toml", &dir);
    let (shape, center) = second_half_errors(&out);
    assert!(shape < 0.05, "shape error {shape} m over the second half");
    assert!(
        center < 0.05,
        "center error {center} m over the second half"
    );
    // The start (the first 30 s, the vehicles converging from a distorted hexagon) turns no
    // harder than 5x the cruise along the sinusoid: no spin-up.
    let (start_r, start_tau) = peaks(&out, 0.0, 30.0);
    let (cruise_r, cruise_tau) = peaks(&out, 150.0, f64::INFINITY);
    assert!(
        cruise_r > 0.01 && cruise_tau > 0.1,
        "the cruise turns ({cruise_r}, {cruise_tau})"
    );
    assert!(
        start_r <= 5.0 * cruise_r,
        "|r| {start_r} at the start vs {cruise_r} cruising"
    );
    assert!(
        start_tau <= 5.0 * cruise_tau,
        "|tau_psi| {start_tau} N m at the start vs {cruise_tau} N m cruising"
    );
    // The general model's rows re-integrate from the logged inputs and summary.json's models.
    let (worst, pairs) = reintegration_error(&out);
    assert!(
        pairs > 6 * 29_000 && worst < 1e-9,
        "{worst} over {pairs} pairs"
    );
}

#[test]
fn the_papers_odin_controller_forms_the_shape_but_lags_the_center_on_six_remus100() {
    let dir = TempDir::new("remus_unc");
    let out = run_in_process("hexagon-remus100-uncompensated.toml", &dir);
    let (shape, center) = second_half_errors(&out);
    // A REMUS runs straight on its own, so the shape forms; the law's a X_u is not its drag.
    assert!(shape < 0.05, "shape error {shape} m");
    assert!(
        center > 1.0,
        "center error {center} m: the uncompensated drag should leave a lag"
    );
    let s = summary(&out);
    assert_eq!(
        s["status"], "ok",
        "a lagging controller is a result, not an error"
    );
}

#[test]
fn a_mixed_fleet_of_odins_and_remus100_converges_below_5_cm() {
    let dir = TempDir::new("mixed");
    let out = run_in_process("hexagon-mixed.toml", &dir);
    let (shape, center) = second_half_errors(&out);
    assert!(
        shape < 0.05 && center < 0.05,
        "shape {shape} m, center {center} m"
    );
    // summary.json keeps each vehicle's model: ODINs at odd ids, REMUS at even ones.
    let s = summary(&out);
    for v in s["vehicles"].as_array().unwrap() {
        let id = v["id"].as_u64().unwrap();
        let mass = v["params"]["mass_kg"].as_f64().unwrap();
        let want = if id % 2 == 1 { 125.0 } else { 31.029 };
        assert!((mass - want).abs() < 1e-3, "vehicle {id}: {}", v["params"]);
    }
    assert_eq!(s["vehicles"][1]["params"]["added_mass_coriolis"], "dropped");
    assert_eq!(s["vehicles"][1]["params"]["max_surge_force_n"], 39.8);
    assert_eq!(s["vehicles"][1]["params"]["rudder"]["x_m"], -0.8);
    assert!(s["vehicles"][0]["params"]["max_surge_force_n"].is_null());
    let (worst, _) = reintegration_error(&out);
    assert!(worst < 1e-9, "{worst}");
    // `shoal check` says which model and heading law each vehicle runs.
    let f = shoal(
        &["check", scenario("hexagon-mixed.toml").to_str().unwrap()],
        DEADLINE,
    );
    f.assert_success();
    assert!(
        f.stdout.contains("vehicle   1: the paper's form")
            && f.stdout.contains("vehicle   2: general model")
            && f.stdout.contains("keeps 1 m/s through the water")
            && f.stdout.contains("compensates each vehicle's coupling"),
        "{}",
        f.stdout
    );
}

#[test]
fn three_remus100_on_the_line_converge_inside_their_rudders_authority() {
    let dir = TempDir::new("remus_tri");
    let out = run_in_process("triangle-remus100.toml", &dir);
    let (shape, center) = second_half_errors(&out);
    assert!(
        shape < 1e-3 && center < 1e-3,
        "shape {shape} m, center {center} m"
    );
    // The rudder can give 0.714 U^2 N m: every row's moment is within it at the row's speed
    // through the water (still water here: the row's speed), and the start uses it.
    let rows = trajectory_rows(&out.join("trajectory.csv"));
    let (start_r, start_tau) = peaks(&out, 0.0, 30.0);
    for r in &rows {
        let authority = 0.7145 * (r.u_mps * r.u_mps + r.v_mps * r.v_mps);
        assert!(
            r.yaw_moment_nm.abs() <= authority + 1e-9,
            "t {} vehicle {}: {} N m beyond {authority}",
            r.t_s,
            r.vehicle_id,
            r.yaw_moment_nm
        );
    }
    assert!(
        start_r < 0.3 && start_tau > 1.0,
        "start peaks |r| {start_r} rad/s, |tau_psi| {start_tau} N m"
    );
}

#[test]
fn a_remus100_scenario_with_an_asymmetric_mass_matrix_is_refused_naming_the_field() {
    let dir = TempDir::new("remus_bad");
    let text = std::fs::read_to_string(scenario("hexagon-remus100.toml"))
        .unwrap()
        .replace(
            "[vehicle_model]\npreset = \"remus100\"",
            "[vehicle_model]\npreset = \"remus100\"\nn_vdot_kg_m = 0.5",
        );
    let path = dir.join("bad.toml");
    std::fs::write(&path, text).unwrap();
    let out = dir.join("o");
    let check: &[&str] = &["check", path.to_str().unwrap()];
    let run: &[&str] = &[
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    for (cmd, args) in [("check", check), ("run", run)] {
        let f = shoal(args, DEADLINE);
        assert_eq!(f.code(), Some(2), "{cmd}: {}", f.stderr);
        let line = f.stderr.trim();
        assert!(
            line.contains("vehicle_model.n_vdot_kg_m") && line.contains("symmetric"),
            "{cmd}: {line}"
        );
        assert_eq!(line.lines().count(), 1, "{cmd}: {line}");
    }
    assert!(
        !out.join("summary.json").exists(),
        "no results for a refused scenario"
    );
}
