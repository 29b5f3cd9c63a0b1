//! Issue "the sea between the vehicles" (first part): ocean currents in the vehicle model, the
//! center loop's integral action against them, and the safety figures.

use shoal_tests::{
    formation_rows, heavy, reintegration_error, run_quiet, scenario, summary, TempDir,
};
use std::path::{Path, PathBuf};

/// The paper's hexagon with `extra_top` (top-level keys and tables) and `control` lines added.
fn hexagon_with(dir: &TempDir, name: &str, extra_top: &str, control: &str) -> PathBuf {
    let text = std::fs::read_to_string(scenario("hexagon.toml"))
        .unwrap()
        .replace(
            "dt_s = 0.01\n",
            &format!("dt_s = 0.01\n{extra_top}\n\n[control]\n{control}\n"),
        );
    let path = dir.join(&format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// The largest center error over the last quarter of the run, m.
fn late_center_error(out: &Path) -> f64 {
    let rows = formation_rows(&out.join("formation.csv"));
    let from = 0.75 * rows.last().unwrap().t_s;
    rows.iter()
        .filter(|r| r.t_s >= from)
        .map(|r| r.center_error_m)
        .fold(0.0, f64::max)
}

const CROSS_CURRENT: &str =
    "seed = 1\n\n[current]\nkind = \"constant\"\nspeed_mps = 0.2\ndirection_rad = 1.5707963267948966";

#[test]
fn a_cross_current_pushes_the_paper_loop_off_its_path_and_integral_action_brings_it_back() {
    let dir = TempDir::new("cross");
    let plain = hexagon_with(&dir, "plain", CROSS_CURRENT, "");
    let integral = hexagon_with(&dir, "integral", CROSS_CURRENT, "center_ki_per_s3 = 0.05");
    let (a, b) = (dir.join("plain"), dir.join("integral"));
    run_quiet(&plain, &a, "in-process");
    run_quiet(&integral, &b, "in-process");
    // The steady offset of the paper's loop: the drag on the water's velocity, a X_u V_c,
    // balanced by k1 e: e = 0.5333 * 0.2 / 0.25 = 0.427 m.
    let offset = late_center_error(&a);
    assert!((offset - 0.4267).abs() < 0.01, "steady offset {offset} m");
    let with_integral = late_center_error(&b);
    assert!(
        with_integral < 0.01,
        "with integral action {with_integral} m"
    );
    // A uniform current moves every ODIN alike: the shape is untouched.
    let shape = summary(&a)["final_shape_error_m"].as_f64().unwrap();
    assert!(shape < 1e-6, "{shape}");
    // The current is logged and every row re-integrates in it.
    let header = shoal_tests::header(&a.join("trajectory.csv"));
    assert!(header.ends_with(",current_x,current_y"), "{header}");
    let (worst, pairs) = reintegration_error(&a);
    assert!(pairs > 100_000 && worst < 1e-9, "{worst} over {pairs}");
}

#[test]
fn lockstep_is_byte_identical_to_in_process_in_a_varying_current_and_a_vortex() {
    let _heavy = heavy();
    let dir = TempDir::new("sea_ls");
    for (name, current) in [
        (
            "gauss_markov",
            "seed = 42\n\n[current]\nkind = \"gauss_markov\"\nmean_speed_mps = 0.2\nmean_direction_rad = 1.0\nspeed_sigma_mps = 0.05\ndirection_sigma_rad = 0.3\ntime_constant_s = 30.0",
        ),
        (
            "vortex",
            "[current]\nkind = \"vortex\"\ncenter_m = [100.0, 40.0]\ncirculation_m2ps = 200.0\ncore_radius_m = 20.0",
        ),
    ] {
        let path = hexagon_with(&dir, name, current, "center_ki_per_s3 = 0.05");
        let (ls, ip) = (dir.join(&format!("{name}_ls")), dir.join(&format!("{name}_ip")));
        run_quiet(&path, &ls, "lockstep");
        run_quiet(&path, &ip, "in-process");
        for f in ["trajectory.csv", "formation.csv"] {
            let (x, y) = (
                std::fs::read(ls.join(f)).unwrap(),
                std::fs::read(ip.join(f)).unwrap(),
            );
            assert!(x == y, "{name}: {f} differs between lockstep and in-process");
        }
        let (worst, _) = reintegration_error(&ls);
        assert!(worst < 1e-9, "{name}: {worst}");
    }
    // The vortex's vehicles feel different currents: it bends the shape, which a uniform
    // current does not.
    let shape = summary(&dir.join("vortex_ip"))["final_shape_error_m"]
        .as_f64()
        .unwrap();
    assert!(shape > 0.05, "vortex shape error {shape}");
}

#[test]
fn two_runs_with_one_seed_are_identical_and_another_seed_differs() {
    let dir = TempDir::new("seeds");
    let gm = |seed: u64| {
        format!("seed = {seed}\n\n[current]\nkind = \"gauss_markov\"\nmean_speed_mps = 0.3\nmean_direction_rad = 0.0\nspeed_sigma_mps = 0.1\ndirection_sigma_rad = 0.5\ntime_constant_s = 10.0")
    };
    let (a, b, c) = (dir.join("a"), dir.join("b"), dir.join("c"));
    run_quiet(&hexagon_with(&dir, "s7", &gm(7), ""), &a, "in-process");
    run_quiet(&hexagon_with(&dir, "s7b", &gm(7), ""), &b, "in-process");
    run_quiet(&hexagon_with(&dir, "s8", &gm(8), ""), &c, "in-process");
    let read = |d: &Path| std::fs::read(d.join("trajectory.csv")).unwrap();
    assert!(read(&a) == read(&b), "one seed, one log");
    assert!(read(&a) != read(&c), "another seed, another current");
}

#[test]
fn the_summary_reports_the_closest_approach_and_counts_collisions() {
    let dir = TempDir::new("safety");
    // Vehicles of radius 4 m in the hexagon: vehicles 2 and 3 start 7.2 m apart, so they start
    // in contact (one collision) and part as the formation forms.
    let path = hexagon_with(&dir, "fat", "safety_radius_m = 4.0", "");
    let out = dir.join("out");
    run_quiet(&path, &out, "in-process");
    let s = summary(&out);
    let d = s["min_distance_m"].as_f64().unwrap();
    assert!((d - 7.2111).abs() < 1e-3, "closest approach {d}");
    assert_eq!(s["min_distance_ids"], serde_json::json!([2, 3]));
    assert!(s["collisions"].as_u64().unwrap() >= 1, "{s}");
    let thin = hexagon_with(&dir, "thin", "safety_radius_m = 0.1", "");
    let out = dir.join("thin_out");
    run_quiet(&thin, &out, "in-process");
    assert_eq!(summary(&out)["collisions"], 0);
}
