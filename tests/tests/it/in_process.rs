//! Issue "pure core and the paper's two scenarios": the in-process mode of `shoal run`, the
//! paper's two simulations, determinism, and bad input.

use shoal_tests::{
    formation_rows, header, ring_scenario, scenario, shoal, shoal_with_files_limit, summary,
    trajectory_rows, TempDir,
};
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(120);

fn run_in_process(name: &str, dir: &TempDir) -> serde_json::Value {
    let out = dir.join("out");
    shoal(
        &[
            "run",
            scenario(name).to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--mode",
            "in-process",
            "--quiet",
            "--no-plots",
        ],
        DEADLINE,
    )
    .assert_success();
    summary(&out)
}

#[test]
fn triangle_converges_and_settles_within_10_to_25_s() {
    let dir = TempDir::new("tri");
    let s = run_in_process("triangle.toml", &dir);
    assert_eq!(s["status"], "ok");
    assert_eq!(s["n_vehicles"], 3);
    let final_shape = s["final_shape_error_m"].as_f64().unwrap();
    assert!(final_shape < 1e-6, "final shape error {final_shape}");
    let settle = s["shape_error_1pct_time_s"].as_f64().unwrap();
    assert!((10.0..=25.0).contains(&settle), "1 % time {settle}");
    // Fig. 3/4: surge -> 1 m/s, sway and yaw rate -> 0 (ERRATA item 18).
    for v in s["vehicles"].as_array().unwrap() {
        assert!(
            (v["final_u_mps"].as_f64().unwrap() - 1.0).abs() < 1e-6,
            "{v}"
        );
        assert!(v["final_v_mps"].as_f64().unwrap().abs() < 1e-6, "{v}");
        assert!(v["final_r_radps"].as_f64().unwrap().abs() < 1e-6, "{v}");
        assert_eq!(v["rows"], 30001);
    }
    // Steady surge force 100 N (ERRATA item 18), read back from the exact CSV.
    let path = dir.join("out/trajectory.csv");
    assert!(header(&path).starts_with("t,id,x,y,psi,u,v,r,tau_x,tau_psi"));
    let rows = trajectory_rows(&path);
    assert_eq!(rows.len(), 3 * 30001);
    let last = rows.last().unwrap();
    assert_eq!(last.t_s, 300.0);
    assert!(
        (last.surge_force_n - 100.0).abs() < 1e-6,
        "steady tau_x {}",
        last.surge_force_n
    );
}

#[test]
fn hexagon_converges_within_200_s_and_tracks_the_sinusoid() {
    let dir = TempDir::new("hex");
    let s = run_in_process("hexagon.toml", &dir);
    let final_shape = s["final_shape_error_m"].as_f64().unwrap();
    let final_center = s["final_center_error_m"].as_f64().unwrap();
    assert!(final_shape < 1e-6, "final shape error {final_shape}");
    assert!(final_center < 0.01, "final center error {final_center}");
    let rows = formation_rows(&dir.join("out/formation.csv"));
    assert_eq!(rows.len(), 20001);
    // The desired center really is the sinusoid (t, 30 sin(0.1 t)).
    let r = &rows[12345];
    let [qcd_x, qcd_y] = r.desired_center_m;
    assert!((qcd_x - r.t_s).abs() < 1e-9 && (qcd_y - 30.0 * (0.1 * r.t_s).sin()).abs() < 1e-9);
}

#[test]
fn two_runs_of_a_scenario_give_byte_identical_files() {
    let (a, b) = (TempDir::new("det_a"), TempDir::new("det_b"));
    run_in_process("hexagon.toml", &a);
    run_in_process("hexagon.toml", &b);
    for f in ["trajectory.csv", "formation.csv"] {
        let fa = std::fs::read(a.join("out").join(f)).unwrap();
        let fb = std::fs::read(b.join("out").join(f)).unwrap();
        assert!(fa == fb, "{f} differs between two runs");
    }
}

#[test]
fn check_prints_the_derived_slots_and_distances() {
    let f = shoal(
        &["check", scenario("triangle.toml").to_str().unwrap()],
        DEADLINE,
    );
    f.assert_success();
    // ERRATA item 15: slots (-10, -7.071), (-10, 7.071), (20, 0); 1-2 are 14.142 m apart.
    assert!(f.stdout.contains("(  -10.000,    -7.071)"), "{}", f.stdout);
    assert!(f.stdout.contains("(   20.000,     0.000)"), "{}", f.stdout);
    assert!(f.stdout.contains("1-2      14.142"), "{}", f.stdout);
    assert!(f.stdout.contains("1-3      30.822"), "{}", f.stdout);
}

#[test]
fn a_non_empty_out_dir_is_refused_unless_forced() {
    let dir = TempDir::new("force");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("precious.txt"), "x").unwrap();
    let args = |force: bool| {
        let mut a = vec![
            "run",
            scenario("triangle.toml")
                .to_str()
                .unwrap()
                .to_owned()
                .leak() as &str,
            "--out",
            out.to_str().unwrap(),
            "--mode",
            "in-process",
            "--quiet",
            "--no-plots",
        ];
        if force {
            a.push("--force");
        }
        a
    };
    let refused = shoal(&args(false), DEADLINE);
    assert_eq!(refused.code(), Some(2), "{}", refused.stderr);
    assert!(refused.stderr.contains("not empty"), "{}", refused.stderr);
    assert!(out.join("precious.txt").exists());
    shoal(&args(true), DEADLINE).assert_success();
    assert!(!out.join("precious.txt").exists());
    assert!(out.join("summary.json").exists());
}

/// Each bad input: the exact edit to the triangle scenario and what the message must name.
#[test]
fn each_bad_input_exits_2_with_a_one_line_message_and_no_results() {
    let base = std::fs::read_to_string(scenario("triangle.toml")).unwrap();
    let cases: Vec<(&str, String, &[&str])> = vec![
        ("empty", String::new(), &["empty"]),
        (
            "syntax",
            "duration_s = 10\nformation = [\n".into(),
            &["syntax.toml:2:"],
        ),
        (
            "unknown",
            base.replace("dt_s = 0.01", "dt_s = 0.01\nfoo = 1"),
            &["unknown.toml:", "unknown field `foo`"],
        ),
        (
            "nan",
            base.replace("x_m = 10.0", "x_m = nan"),
            &["vehicles[0].x_m", "finite"],
        ),
        (
            "inf",
            base.replace("y_m = 5.0", "y_m = inf"),
            &["vehicles[2].y_m", "finite"],
        ),
        (
            "string",
            base.replace("y_m = 8.0", "y_m = \"eight\""),
            &["string.toml:", "vehicles[0].y_m", "string"],
        ),
        (
            "huge",
            base.replace(
                "rho_d_m = [[0.0, 10.0]",
                "rho_d_m = [[0.0, 7.07367571591834e170]",
            ),
            &["formation.rho_d_m", "beyond any physical size"],
        ),
        (
            "singular",
            base.replace(
                "jacobi = \"paper3\"",
                "jacobi = \"custom\"\nrows = [[-1.0, 1.0, 0.0], [-2.0, 2.0, 0.0]]",
            ),
            &["formation.rows", "singular"],
        ),
        (
            "translation",
            base.replace(
                "jacobi = \"paper3\"",
                "jacobi = \"custom\"\nrows = [[1.0, 1.0, 0.0], [-0.5, -0.5, 1.0]]",
            ),
            &["formation.rows", "translation invariant"],
        ),
        (
            "phi_count",
            base.replace("jacobi = \"paper3\"", "jacobi = \"paper6\""),
            &["formation.jacobi", "N = 6"],
        ),
        (
            "rho_count",
            base.replace(
                "rho_d_m = [[0.0, 10.0], [30.0, 0.0]]",
                "rho_d_m = [[0.0, 10.0]]",
            ),
            &["formation.rho_d_m", "need 2"],
        ),
        (
            "duplicate",
            base.replace("id = 3", "id = 2"),
            &["vehicles[2].id", "duplicate"],
        ),
        (
            "dt",
            base.replace("dt_s = 0.01", "dt_s = 0.0"),
            &["dt_s", "> 0"],
        ),
        (
            "negative_dt",
            base.replace("dt_s = 0.01", "dt_s = -0.01"),
            &["dt_s", "> 0"],
        ),
        (
            "physics",
            base.replace("preset = \"odin\"", "preset = \"odin\"\nx_udot_kg = 300.0"),
            &["vehicle_model.x_udot_kg", "m - X_udot"],
        ),
        (
            "damping",
            base.replace(
                "preset = \"odin\"",
                "preset = \"odin\"\nn_r_kg_m2_per_s = 5.0",
            ),
            &["vehicle_model.n_r_kg_m2_per_s", "<= 0"],
        ),
    ];
    let dir = TempDir::new("bad");
    for (name, text, needles) in cases {
        let file = dir.join(&format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = dir.join(&format!("out_{name}"));
        let f = shoal(
            &[
                "run",
                file.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--quiet",
            ],
            DEADLINE,
        );
        assert_eq!(f.code(), Some(2), "{name}: {}", f.stderr);
        let msg = f.stderr.trim();
        assert_eq!(msg.lines().count(), 1, "{name}: not one line: {msg}");
        assert!(!msg.contains("panicked"), "{name}: {msg}");
        for n in needles {
            assert!(msg.contains(n), "{name}: `{msg}` does not name `{n}`");
        }
        assert!(!out.exists(), "{name}: an output directory was left behind");
    }
    let missing = shoal(&["check", "no/such/file.toml"], DEADLINE);
    assert_eq!(missing.code(), Some(2));
    assert!(
        missing.stderr.contains("no/such/file.toml"),
        "{}",
        missing.stderr
    );
}

#[test]
fn check_refuses_exactly_what_run_refuses_naming_the_machines_limit() {
    let dir = TempDir::new("limit");
    let big = dir.join("big.toml");
    ring_scenario(&big, 300, "");
    let big_arg = big.to_str().unwrap();
    // 300 vehicles need 64 + 6 * 300 open files in the coordinator; allow 500.
    for args in [
        vec!["check", big_arg],
        vec!["check", big_arg, "--mode", "realtime"],
        vec!["run", big_arg, "--out", dir.join("out").to_str().unwrap()],
    ] {
        let f = shoal_with_files_limit(&args, 500, DEADLINE);
        assert_eq!(f.code(), Some(2), "{args:?}: {}", f.stderr);
        assert_eq!(f.stderr.trim().lines().count(), 1, "one line: {}", f.stderr);
        assert!(
            f.stderr.contains(
                "300 vehicles need 1864 open files in the coordinator, and the hard RLIMIT_NOFILE allows 500"
            ),
            "{args:?}: {}",
            f.stderr
        );
    }
    assert!(!dir.join("out").exists(), "no results directory");
    // Under the machine's own limits, the same fleet passes.
    shoal(&["check", big_arg], DEADLINE).assert_success();
    // One process carries any fleet.
    shoal(&["check", big_arg, "--mode", "in-process"], DEADLINE).assert_success();
    // Faults need processes: check refuses them in-process as run does.
    let faulty = dir.join("faulty.toml");
    ring_scenario(&faulty, 3, "faults = [\"kill:2@0.5\"]\n");
    let faulty_arg = faulty.to_str().unwrap();
    shoal(&["check", faulty_arg], DEADLINE).assert_success();
    let o2 = dir.join("o2");
    for args in [
        vec!["check", faulty_arg, "--mode", "in-process"],
        vec![
            "run",
            faulty_arg,
            "--mode",
            "in-process",
            "--out",
            o2.to_str().unwrap(),
        ],
    ] {
        let f = shoal(&args, DEADLINE);
        assert_eq!(f.code(), Some(2), "{args:?}: {}", f.stderr);
        assert!(
            f.stderr.contains("faults need separate processes"),
            "{args:?}: {}",
            f.stderr
        );
    }
    assert!(!o2.exists());
}
