//! `shoal model`: a vehicle model's own figures, as text and JSON, against Fossen's REMUS 100
//! (the figures the issue that asked for the command gave: thrust 13.79 N at 1.5 m/s, turning
//! radii 81, 46 and 26 m under 0.25, 0.5 and 1 N m), for a preset and for a scenario's custom
//! vehicles; and bad input refused in one line.

use serde_json::Value;
use shoal_tests::{shoal, TempDir};
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(60);

fn within(got: f64, want: f64, tol: f64) -> bool {
    ((got - want) / want).abs() <= tol
}

#[test]
fn the_remus100_preset_reports_fossens_thrust_and_turning_radii_within_10_percent() {
    let f = shoal(&["model", "remus100", "--json"], DEADLINE);
    f.assert_success();
    let v: Value = serde_json::from_str(&f.stdout).expect("JSON");
    let eig: Vec<f64> = v["eigenvalues_per_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(eig.len(), 3);
    for (got, want) in eig.iter().zip([-1.0, -0.57, -0.0006]) {
        assert!(
            within(*got, want, 0.10),
            "eigenvalue {got} vs Fossen's {want}"
        );
    }
    let thrust = v["thrust_n"]["1.5"].as_f64().unwrap();
    assert!(within(thrust, 13.79, 0.10), "thrust {thrust} N");
    assert!(v["thrust_n"]["1.0"].as_f64().unwrap() < thrust);
    assert!(v["thrust_n"]["2.0"].as_f64().unwrap() > thrust);
    let turns = v["turning"].as_array().unwrap();
    for (t, (moment, radius)) in turns.iter().zip([(0.25, 81.0), (0.5, 46.0), (1.0, 26.0)]) {
        assert_eq!(t["yaw_moment_nm"], moment);
        let r = t["radius_m"].as_f64().unwrap();
        assert!(
            within(r, radius, 0.10),
            "{moment} N m: radius {r} m vs Fossen's {radius}"
        );
        let rate = t["rate_radps"].as_f64().unwrap();
        assert!(
            rate > 0.0 && within(rate * r, 1.5, 0.02),
            "U = r R: {rate} rad/s"
        );
    }
    // The text says the same in words.
    let text = shoal(&["model", "remus100"], DEADLINE);
    text.assert_success();
    assert!(
        text.stdout.contains("runs straight on its own"),
        "{}",
        text.stdout
    );
    assert!(text.stdout.contains("1.5 m/s: 13.77 N"), "{}", text.stdout);
}

#[test]
fn a_custom_vehicle_that_cannot_run_straight_is_told_so() {
    let dir = TempDir::new("model_custom");
    let path = dir.join("spinner.toml");
    // Prestero's table with the Munk moment kept and the fins' lift left out.
    let text = std::fs::read_to_string(shoal_tests::scenario("triangle.toml"))
        .unwrap()
        .replace(
            "preset = \"odin\"",
            "preset = \"odin\"\nmass_kg = 30.48\nx_udot_kg = -0.93\ny_vdot_kg = -35.5\nx_u_kg_per_s = 0.0\n\
             y_v_kg_per_s = -42.9\nn_r_kg_m2_per_s = -3.0\ni_z_kg_m2 = 3.45\nn_rdot_kg_m2 = -4.88\n\
             y_rdot_kg_m = 1.93\nn_vdot_kg_m = 1.93\nx_uu_kg_per_m = -1.62\ny_vv_kg_per_m = -131.0\n\
             n_rr_kg_m2 = -9.4",
        );
    std::fs::write(&path, text).unwrap();
    let f = shoal(&["model", path.to_str().unwrap()], DEADLINE);
    f.assert_success();
    assert!(
        f.stdout.contains("vehicles 1, 2, 3") && f.stdout.contains("CANNOT run straight"),
        "{}",
        f.stdout
    );
    let j = shoal(&["model", path.to_str().unwrap(), "--json"], DEADLINE);
    let v: Value = serde_json::from_str(&j.stdout).expect("JSON");
    assert_eq!(v["models"][0]["stable"], false);
    assert_eq!(v["models"][0]["vehicles"], serde_json::json!([1, 2, 3]));
    let largest = v["models"][0]["eigenvalues_per_s"][2].as_f64().unwrap();
    assert!((largest - 1.67).abs() < 0.05, "{largest}");
}

#[test]
fn a_model_that_is_neither_a_preset_nor_a_scenario_or_a_bad_reference_is_a_one_line_error() {
    let f = shoal(&["model", "torpedo9000"], DEADLINE);
    assert_eq!(f.status.code(), Some(2), "{}", f.stderr);
    let last = f.stderr.trim().lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: ") && last.contains("torpedo9000") && last.contains("remus100"),
        "{}",
        f.stderr
    );
    let dir = TempDir::new("model_bad_ref");
    let csv = dir.join("ref.csv");
    std::fs::write(&csv, "yaw_moment_nm,t_s,x_m,y_m\n0.25,0.0,0.0,zero\n").unwrap();
    let out = dir.join("plot");
    let f = shoal(
        &[
            "model",
            "remus100",
            "--plot",
            out.to_str().unwrap(),
            "--compare",
            csv.to_str().unwrap(),
        ],
        DEADLINE,
    );
    assert_eq!(f.status.code(), Some(2), "{}", f.stderr);
    assert!(f.stderr.contains("ref.csv:2"), "{}", f.stderr);
    assert!(
        !out.join("turning.png").exists(),
        "no figure from a bad reference"
    );
    let f = shoal(&["model", "remus100", "--cruise-mps", "-1"], DEADLINE);
    assert_eq!(f.status.code(), Some(2), "{}", f.stderr);
}

#[test]
fn the_turning_figure_draws_shoals_turns_over_a_references() {
    let dir = TempDir::new("model_plot");
    let out = dir.join("plot");
    let f = shoal(
        &[
            "model",
            "remus100",
            "--plot",
            out.to_str().unwrap(),
            "--compare",
            "docs/models/fossen-remus100-turning.csv",
            "--compare-name",
            "Fossen",
        ],
        DEADLINE,
    );
    f.assert_success();
    let svg = std::fs::read_to_string(out.join("turning.svg")).unwrap();
    for label in [
        "Shoal, 1 N m: 26.5 m",
        "Fossen, 1 N m: 26.4 m",
        "Fossen, 0.25 N m",
    ] {
        assert!(svg.contains(label), "{label} missing from the legend");
    }
    assert!(std::fs::metadata(out.join("turning.png")).unwrap().len() > 10_000);
}
