//! Unit tests of scenario loading: the control period, the general model's presets and
//! overrides, and refusals naming their field.

use super::*;
use std::path::Path;

fn triangle_with(extra: &str) -> Result<Scenario, ScenarioError> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/triangle.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text.replace("dt_s = 0.01\n", &format!("dt_s = 0.01\n{extra}\n"));
    Scenario::from_toml_str(&text, &path)
}

#[test]
fn the_control_period_defaults_to_dt_and_counts_whole_steps() {
    let sc = triangle_with("").unwrap();
    assert_eq!(sc.control_steps, 1);
    assert_eq!(sc.control_period_s(), sc.dt_s);
    assert_eq!(sc.last_control_step(), sc.steps);
    let sc = triangle_with("control_period_s = 0.07").unwrap();
    assert_eq!(sc.control_steps, 7);
    assert!(sc.is_control_step(0) && sc.is_control_step(14) && !sc.is_control_step(15));
    assert_eq!(sc.next_control_step(15), 21);
    assert_eq!(sc.next_control_step(21), 21);
    // 30000 steps: the last control step is 29995.
    assert_eq!(sc.last_control_step(), 29995);
    assert!(sc.ends_at(29995, 1) && sc.ends_at(29999, 1) && !sc.ends_at(29990, 1));
    assert!(sc.ends_at(29998, 2) && !sc.ends_at(29994, 2));
}

#[test]
fn a_control_period_that_is_not_a_whole_number_of_steps_is_refused_naming_it() {
    for bad in ["0.015", "0.0", "-0.1", "nan", "400.0"] {
        let e = triangle_with(&format!("control_period_s = {bad}")).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("control_period_s"), "{bad}: {msg}");
        assert!(!msg.contains('\n'), "{bad}: {msg}");
    }
}

#[test]
fn a_remus100_fleet_gets_the_presets_model_and_limits_and_overrides_win() {
    let sc = triangle_with("").unwrap();
    assert!(sc.vehicles.iter().all(|v| v.params.is_paper_form()));
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/triangle.toml");
    let text = std::fs::read_to_string(&path).unwrap().replace(
        "preset = \"odin\"",
        "preset = \"remus100\"\nrudder = { x_m = -0.6, lift_kg_per_m = 4.0, max_angle_rad = 0.2 }",
    );
    let text = text.replacen(
        "[[vehicles]]\nid = 2\n",
        "[[vehicles]]\nid = 2\nmodel = { max_surge_force_n = 5.0 }\nautopilot = { heading_compensation = \"model\", heading_reference = { rate_limit_radps = 0.2, accel_limit_radps2 = 0.1, bandwidth_radps = 2.0 } }\n",
        1,
    );
    let sc = Scenario::from_toml_str(&text, &path).unwrap();
    let (a, b) = (&sc.vehicles[0], &sc.vehicles[1]);
    assert_eq!(
        a.params,
        VehicleParams {
            rudder: Some(crate::model::Rudder {
                x_m: -0.6,
                lift_kg_per_m: 4.0,
                max_angle_rad: 0.2
            }),
            ..VehicleParams::remus100()
        }
    );
    assert_eq!(b.params.max_surge_force_n, Some(5.0));
    assert_eq!(
        b.params.rudder, a.params.rudder,
        "the rest from the fleet's model"
    );
    // A fin limit beside the preset's rudder is one source of authority too many.
    let text = std::fs::read_to_string(&path).unwrap().replace(
        "preset = \"odin\"",
        "preset = \"remus100\"\nfin_yaw_kg = 1.46",
    );
    let e = Scenario::from_toml_str(&text, &path)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("vehicle_model.fin_yaw_kg") && e.contains("rudder"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
    assert_eq!(a.orientation.compensation, HeadingCompensation::Munk);
    assert_eq!(a.orientation.reference, None);
    assert_eq!(b.orientation.compensation, HeadingCompensation::Model);
    assert_eq!(
        b.orientation.reference.map(|r| r.rate_limit_radps),
        Some(0.2)
    );
    assert!(
        sc.formation.coupling.is_empty(),
        "compensation is off unless asked for"
    );
}

#[test]
fn bad_torpedo_settings_are_refused_naming_the_field() {
    for (extra, field) in [
        (
            "[control]\nheading_reference = { rate_limit_radps = 0.0, accel_limit_radps2 = 0.1, bandwidth_radps = 1.0 }",
            "control.heading_reference.rate_limit_radps",
        ),
        (
            "[control]\nheading_reference = { rate_limit_radps = 0.1, accel_limit_radps2 = 0.1 }",
            "bandwidth_radps",
        ),
        ("[control]\nheading_compensation = \"full\"", "heading_compensation"),
        ("[control]\nsafe_inputs = \"surface\"", "safe_inputs"),
    ] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/triangle.toml");
        let text = std::fs::read_to_string(&path)
            .unwrap()
            .replace("[control]\n", "[gains]\n")
            .replace("[gains]\n", &format!("{extra}\n"));
        let e = Scenario::from_toml_str(&text, &path).unwrap_err().to_string();
        assert!(e.contains(field), "{extra}: {e}");
        assert!(!e.contains('\n'), "{e}");
    }
}

#[test]
fn the_safety_filter_is_on_by_default_off_when_asked_and_its_bad_figures_are_refused_naming_them() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/triangle.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let with =
        |extra: &str| Scenario::from_toml_str(&format!("{text}\n[safety]\n{extra}\n"), &path);
    let on = triangle_with("").unwrap().barrier.expect("on by default");
    // Two radii of 0.5 m and the margin; the drag rate is the formation's.
    assert_eq!(on.min_separation_m, 1.5);
    assert_eq!(
        on.drag_rate_per_s,
        triangle_with("").unwrap().formation.drag_rate_per_s
    );
    assert_eq!(with("filter = false").unwrap().barrier, None);
    assert_eq!(
        with("min_separation_m = 3.0")
            .unwrap()
            .barrier
            .unwrap()
            .min_separation_m,
        3.0
    );
    for (extra, field) in [
        ("max_accel_mps2 = 0.0", "safety.max_accel_mps2"),
        ("barrier_gain = -1.0", "safety.barrier_gain"),
        (
            "uncertainty_growth_mps = nan",
            "safety.uncertainty_growth_mps",
        ),
        ("min_separation_m = 0.0", "safety.min_separation_m"),
        ("filters = false", "filters"),
    ] {
        let e = with(extra).unwrap_err().to_string();
        assert!(e.contains(field), "{extra}: {e}");
        assert!(!e.contains('\n'), "{e}");
    }
}

#[test]
fn safe_inputs_hold_the_heading_unless_the_scenario_says_drift_for_every_vehicle() {
    let held = triangle_with("").unwrap();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/triangle.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("[control]\n", "[control]\nsafe_inputs = \"drift\"\n");
    let drift = Scenario::from_toml_str(&text, &path).unwrap();
    for (h, d) in held.vehicles.iter().zip(&drift.vehicles) {
        assert_eq!(
            h.orientation.safe_inputs,
            crate::orientation::SafeInputs::HoldHeading
        );
        assert_eq!(
            d.orientation.safe_inputs,
            crate::orientation::SafeInputs::Drift
        );
    }
}

#[test]
fn every_steps_time_maps_back_to_its_step_and_no_other_time_does() {
    let sc = Scenario::triangle_cut(2_000, 1).unwrap();
    for k in 0..=sc.steps {
        assert_eq!(sc.step_of(sc.time_s(k)), Some(k));
    }
    assert_eq!(sc.step_of(sc.time_s(7) + 1e-12), None, "between steps");
    assert_eq!(sc.step_of(sc.time_s(sc.steps + 1)), None, "past the end");
    assert_eq!(sc.step_of(-sc.dt_s), None, "before the start");
}

#[test]
fn every_shipped_scenario_reads_back_from_its_json_form_as_the_same_scenario() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        // Sweep files (`sweep-*.toml`) describe runs of a base scenario, not a scenario.
        if path.extension().is_none_or(|e| e != "toml") || name.starts_with("sweep-") {
            continue;
        }
        let sc = Scenario::load(&path).unwrap();
        let json = sc.config_json();
        let back = Scenario::from_json_str(&json, &path).unwrap();
        // Equal to the bit: every number, the derived formation, the vehicles' processes.
        let mut expected = sc.clone();
        expected.config.name = Some(sc.name.clone());
        assert_eq!(back, expected, "{}", path.display());
        seen += 1;
    }
    assert!(seen >= 8, "only {seen} scenarios in {}", dir.display());
}

#[test]
fn a_json_scenario_file_is_read_as_json_and_its_errors_name_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/triangle.toml");
    let sc = Scenario::load(&path).unwrap();
    let json_path = dir.path().join("tri.json");
    std::fs::write(&json_path, sc.config_json()).unwrap();
    assert_eq!(Scenario::load(&json_path).unwrap().steps, sc.steps);
    let bad = sc
        .config_json()
        .replace("\"dt_s\":0.01", "\"dt_s\":\"fast\"");
    let e = Scenario::from_json_str(&bad, &json_path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`dt_s`: invalid type"), "{e}");
    assert!(!e.contains(" at line "), "one position only: {e}");
}

proptest::proptest! {
    #[test]
    fn any_numbers_read_back_from_the_json_form_to_the_bit(
        xs in proptest::collection::vec(-1e6..1e6f64, 3),
        psi in -3.0..3.0f64,
        dt_exp in 1u32..4,
    ) {
        let dt_s = 10f64.powi(-(dt_exp as i32)) * 3.0;
        let mut text = format!(
            "duration_s = {:?}\ndt_s = {dt_s:?}\n[formation]\njacobi = \"paper3\"\nslots_m = [[{:?}, 0.0], [0.0, {:?}], [1.5, 2.5]]\n[trajectory]\nkind = \"line\"\nstart_m = [0.0, 0.0]\nvelocity_mps = [1.0, 0.0]\n",
            dt_s * 7.0, xs[0] / 1e3, xs[1] / 1e3
        );
        for (i, x) in xs.iter().enumerate() {
            text.push_str(&format!("[[vehicles]]\nid = {}\nx_m = {x:?}\ny_m = {:?}\npsi_rad = {psi:?}\n", i + 1, x / 7.0));
        }
        let path = Path::new("p.toml");
        let sc = Scenario::from_toml_str(&text, path).unwrap();
        let back = Scenario::from_json_str(&sc.config_json(), path).unwrap();
        let mut expected = sc.clone();
        expected.config.name = Some(sc.name.clone());
        proptest::prop_assert_eq!(back, expected);
    }
}

#[test]
fn random_starts_are_drawn_in_their_box_from_the_seed_and_clear_of_each_other() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/hexagon-random-start.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let with_seed =
        |seed: u64| Scenario::from_toml_str(&format!("seed = {seed}\n{text}"), &path).unwrap();
    let starts = |sc: &Scenario| -> Vec<(f64, f64)> {
        sc.vehicles
            .iter()
            .map(|v| (v.initial.x_m, v.initial.y_m))
            .collect()
    };
    let a = with_seed(1);
    assert_eq!(starts(&a), starts(&with_seed(1)), "one seed, one draw");
    assert_ne!(starts(&a), starts(&with_seed(2)));
    for seed in 0..50 {
        let p = starts(&with_seed(seed));
        for (i, &(x, y)) in p.iter().enumerate() {
            // Written at (0, 0), in a 40 m box about it.
            assert!(x.abs() <= 20.0 && y.abs() <= 20.0, "{seed}: {x}, {y}");
            for &(u, v) in &p[i + 1..] {
                assert!((x - u).hypot(y - v) >= 1.5, "seed {seed}: too close");
            }
        }
    }
    let crowded = text.replace("start_box_m = [40.0, 40.0]", "start_box_m = [0.5, 0.5]");
    let e = Scenario::from_toml_str(&crowded, &path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("start_box_m") && e.contains("too small"), "{e}");
}
