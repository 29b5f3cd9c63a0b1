//! Issue "the sea between the vehicles" (second part): acoustic links in the exchange, the
//! coordinator's prediction, imperfect navigation, and their determinism across modes.

use shoal_tests::{
    assert_replays_exactly, formation_rows, heavy, reintegration_error, run_quiet, scenario, shoal,
    summary, trajectory_rows, TempDir,
};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// `scenarios/hexagon-link.toml` with each `key = value` line replaced (the first line of the
/// key; `table.key` for the first after `[table]`) and `extra` appended.
fn link_hexagon(dir: &TempDir, name: &str, set: &[(&str, &str)], extra: &str) -> PathBuf {
    let mut text = std::fs::read_to_string(scenario("hexagon-link.toml")).unwrap();
    for (key, value) in set {
        let (table, name) = key.split_once('.').unwrap_or(("", key));
        let from = text
            .lines()
            .position(|l| table.is_empty() || l == format!("[{table}]"))
            .unwrap_or_else(|| panic!("no [{table}] in hexagon-link.toml"));
        let at = from
            + text
                .lines()
                .skip(from)
                .position(|l| l.starts_with(&format!("{name} = ")))
                .unwrap_or_else(|| panic!("no `{key}` in hexagon-link.toml"));
        let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
        lines[at] = format!("{name} = {value}");
        text = lines.join("\n") + "\n";
    }
    text.push_str(extra);
    let path = dir.join(&format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn true_worst_shape_m(out: &Path) -> f64 {
    summary(out)["true_formation"]["worst_shape_error_m"]
        .as_f64()
        .expect("true_formation in summary.json")
}

/// A slowly varying current, for a run with every impairment on.
const CURRENT: &str = "\n[current]\nkind = \"gauss_markov\"\nmean_speed_mps = 0.1\nmean_direction_rad = 1.0\nspeed_sigma_mps = 0.05\ndirection_sigma_rad = 0.3\ntime_constant_s = 30.0\n";

#[test]
fn with_every_impairment_on_lockstep_is_byte_identical_to_in_process_and_rows_reintegrate() {
    let _heavy = heavy();
    let dir = TempDir::new("ls-link");
    // The link, the navigation errors and a Gauss-Markov current.
    let all = link_hexagon(&dir, "all", &[], CURRENT);
    let (ls, ip) = (dir.join("lockstep"), dir.join("in_process"));
    run_quiet(&all, &ls, "lockstep");
    run_quiet(&all, &ip, "in-process");
    for f in ["trajectory.csv", "formation.csv"] {
        let (a, b) = (
            std::fs::read(ls.join(f)).unwrap(),
            std::fs::read(ip.join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs ({} vs {} bytes)", a.len(), b.len());
    }
    let header = std::fs::read_to_string(ls.join("formation.csv")).unwrap();
    assert!(header
        .lines()
        .next()
        .unwrap()
        .ends_with(",n_active,age_1,age_2,age_3,age_4,age_5,age_6"));
    // The coordinator's view and the truth are both reported, and differ.
    let s = summary(&ls);
    let seen = s["final_shape_error_m"].as_f64().unwrap();
    let truth = s["true_formation"]["final_shape_error_m"].as_f64().unwrap();
    assert!(
        truth.is_finite() && seen.is_finite() && truth != seen,
        "{truth} vs {seen}"
    );
    // And it still holds a formation: metres, not the 30 m it started from.
    assert!(true_worst_shape_m(&ls) < 8.0, "{}", true_worst_shape_m(&ls));
    // Every row re-integrates from its logged inputs and current (the truth is logged, not
    // the estimate).
    let (worst, pairs) = reintegration_error(&ls);
    assert!(pairs > 100_000 && worst < 1e-9, "{worst} over {pairs}");
    let header = std::fs::read_to_string(ls.join("trajectory.csv")).unwrap();
    assert!(header
        .lines()
        .next()
        .unwrap()
        .ends_with(",current_x,current_y,est_x,est_y,est_psi"));
}

#[test]
fn one_seed_gives_one_run_and_another_seed_another() {
    let dir = TempDir::new("seed-link");
    let again = link_hexagon(&dir, "again", &[], "");
    let other = link_hexagon(&dir, "other", &[("seed", "2")], "");
    let (a, b, c) = (dir.join("a"), dir.join("b"), dir.join("c"));
    run_quiet(&scenario("hexagon-link.toml"), &a, "in-process");
    run_quiet(&again, &b, "in-process");
    run_quiet(&other, &c, "in-process");
    let read = |d: &Path| std::fs::read(d.join("trajectory.csv")).unwrap();
    assert!(read(&a) == read(&b), "one seed, two different runs");
    assert!(read(&a) != read(&c), "another seed, the same run");
}

#[test]
fn prediction_holds_the_formation_that_holding_the_stale_sample_loses() {
    // 0.3 s slots: a state every 2.1 s. Measured (5 seeds): worst true shape error 5.1 m
    // predicted, 15 m held.
    let dir = TempDir::new("predict");
    let slow = [("slot_s", "0.3")];
    let predicted = link_hexagon(&dir, "predicted", &slow, "");
    let held = link_hexagon(
        &dir,
        "held",
        &[("slot_s", "0.3"), ("predict_states", "false")],
        "",
    );
    let (p, h) = (dir.join("p"), dir.join("h"));
    run_quiet(&predicted, &p, "in-process");
    run_quiet(&held, &h, "in-process");
    let (wp, wh) = (true_worst_shape_m(&p), true_worst_shape_m(&h));
    assert!(wp < 8.0, "predicted: {wp} m");
    assert!(wh > 2.0 * wp, "held {wh} m against predicted {wp} m");
}

#[test]
fn information_ages_run_from_a_packets_travel_to_a_frame_and_more() {
    let dir = TempDir::new("ages");
    let out = dir.join("out");
    run_quiet(&scenario("hexagon-link.toml"), &out, "in-process");
    let text = std::fs::read_to_string(out.join("formation.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "age_3").unwrap();
    let ages: Vec<(f64, f64)> = lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (v[0], v[col])
        })
        .collect();
    // Before the first report arrives the plan stands in: its age is the time itself.
    // (Vehicle 3 reports in slot 3, at 0.6 s.)
    assert_eq!(ages[20], (0.2, 0.2));
    let mut late: Vec<f64> = ages.iter().filter(|a| a.0 > 5.0).map(|a| a.1).collect();
    late.sort_by(f64::total_cmp);
    // Frame 1.4 s (7 slots of 0.2 s), packet 0.05 s, ranges up to ~110 m (0.07 s): ages
    // from one packet's travel to a frame and a travel, longer after a loss.
    let (min, median) = (late[0], late[late.len() / 2]);
    assert!(min >= 0.05 - 1e-9, "{min}");
    assert!((0.6..1.0).contains(&median), "median age {median} s");
    assert!(late.last().unwrap() > &1.5, "no loss over 200 s at 5 %?");
}

#[test]
fn estimates_are_logged_beside_the_truth_and_drift_with_the_distance_made_good() {
    let dir = TempDir::new("drift");
    // Dead reckoning alone (no noise, no fix): the error grows as sqrt(b^2 + s^2) times the
    // displacement since the start, the same ratio at every step (to the difference between
    // the navigator's sum of sampled velocities and the integrated path, 1e-4 of it).
    let zero = [
        ("position_noise_m", "0.0"),
        ("heading_noise_rad", "0.0"),
        ("speed_noise_mps", "0.0"),
        ("fix_period_s", "0.0"),
        ("fix_noise_m", "0.0"),
        ("compass_bias_rad", "0.04"),
    ];
    let dr = link_hexagon(&dir, "dr", &zero, "");
    let out = dir.join("dr-out");
    run_quiet(&dr, &out, "in-process");
    let rows = trajectory_rows(&out.join("trajectory.csv"));
    let v2: Vec<_> = rows.iter().filter(|r| r.vehicle_id == 2).collect();
    let (x0, y0) = (v2[0].x_m, v2[0].y_m);
    let ratio = |r: &shoal_core::record::TrajectoryRow| {
        let e = (r.est_x_m.unwrap() - r.x_m).hypot(r.est_y_m.unwrap() - r.y_m);
        e / (r.x_m - x0).hypot(r.y_m - y0)
    };
    let (mid, end) = (ratio(v2[10_000]), ratio(v2[20_000]));
    assert!(
        mid > 1e-4 && (mid - end).abs() < 1e-3 * mid,
        "{mid} vs {end}"
    );
    let end_error = (v2[20_000].est_x_m.unwrap() - v2[20_000].x_m)
        .hypot(v2[20_000].est_y_m.unwrap() - v2[20_000].y_m);
    // With fixes every 20 s (0.1 m) the error starts afresh at each: at a fix it is the fix's,
    // far below the drift of 200 s.
    let fixed = link_hexagon(
        &dir,
        "fixed",
        &[
            ("position_noise_m", "0.0"),
            ("heading_noise_rad", "0.0"),
            ("speed_noise_mps", "0.0"),
            ("fix_period_s", "20.0"),
            ("fix_noise_m", "0.1"),
            ("compass_bias_rad", "0.04"),
        ],
        "",
    );
    let out = dir.join("fixed-out");
    run_quiet(&fixed, &out, "in-process");
    let rows = trajectory_rows(&out.join("trajectory.csv"));
    let at_fix: Vec<f64> = rows
        .iter()
        .filter(|r| {
            r.vehicle_id == 2 && r.t_s > 1.0 && (r.t_s / 20.0 - (r.t_s / 20.0).round()).abs() < 1e-9
        })
        .map(|r| (r.est_x_m.unwrap() - r.x_m).hypot(r.est_y_m.unwrap() - r.y_m))
        .collect();
    assert_eq!(at_fix.len(), 10);
    let worst_at_fix = at_fix.iter().copied().fold(0.0, f64::max);
    assert!(worst_at_fix < 0.5, "{at_fix:?}");
    assert!(end_error > 3.0 * worst_at_fix, "{end_error} vs {at_fix:?}");
}

#[test]
fn realtime_over_an_acoustic_link_holds_the_formation_as_in_process() {
    let _heavy = heavy();
    let dir = TempDir::new("rt-link");
    let out = dir.join("rt");
    let f = shoal(
        &[
            "run",
            scenario("hexagon-link.toml").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--mode",
            "realtime",
            "--time-scale",
            "20",
            "--quiet",
            "--no-plots",
        ],
        Duration::from_secs(120),
    );
    f.assert_success();
    // In-process: 4.6 m worst (the fixes' 0.5 m and the link's age); realtime adds the
    // scheduler's lateness to the link's.
    let w = true_worst_shape_m(&out);
    assert!(w < 8.0, "realtime worst true shape error {w} m");
    let rows = formation_rows(&out.join("formation.csv"));
    assert!(rows.last().unwrap().t_s > 199.0);
    // What the link delivered when is the scheduler's too: the replay reproduces it.
    assert_replays_exactly(&out);
}

#[test]
fn a_bad_link_or_sensing_value_is_refused_naming_its_field() {
    let dir = TempDir::new("bad-link");
    let usbl = |period_s: f64, noise_per_m: f64, more: &str| {
        format!(
            "\n[sensing.usbl]\ntransceiver_m = [100.0, 0.0]\nperiod_s = {period_s:?}\nnoise_m = 0.1\nnoise_per_m = {noise_per_m:?}\n{more}"
        )
    };
    for (set, extra, field) in [
        (vec![("slot_s", "0.013")], "", "link.slot_s"),
        (vec![("packet_s", "0.5")], "", "link.packet_s"),
        // Shorter than the preamble (0.02 s) and a report's 224 bits at 32 kbit/s.
        (vec![("packet_s", "0.021")], "", "link.packet_s"),
        (
            vec![],
            "\n[link.burst]\ngood_to_bad = 0.1\nbad_to_good = 0.0\nloss_in_bad = 1.0\n",
            "link.burst.bad_to_good",
        ),
        (vec![("loss_model", "\"lossy\"")], "", "link.loss_model"),
        (
            vec![("loss_within_range", "1.5")],
            "",
            "link.loss_within_range",
        ),
        (
            vec![("coordinator", "{ vehicle = 9 }")],
            "",
            "link.coordinator",
        ),
        (vec![("fix_noise_m", "-1.0")], "", "sensing.fix_noise_m"),
        (vec![("fix_period_s", "0.005")], "", "sensing.fix_period_s"),
        (vec![("link.preset", "\"ideal\"")], "", "link.slot_s"),
        // USBL fixes ride the broadcast: their period must be whole frames (1.4 s here).
        (
            vec![],
            usbl(1.0, 0.002, "").as_str(),
            "sensing.usbl.period_s",
        ),
        (
            vec![],
            usbl(7.0, -0.002, "").as_str(),
            "sensing.usbl.noise_per_m",
        ),
        (
            vec![],
            usbl(7.0, 0.002, "range_m = 3.0\n").as_str(),
            "sensing.usbl",
        ),
        (vec![], "\n[link.extra]\n", "link"),
    ] {
        let path = link_hexagon(&dir, "bad", &set, extra);
        let f = shoal(&["check", path.to_str().unwrap()], Duration::from_secs(30));
        assert_ne!(f.status.code(), Some(0), "{field}: accepted");
        let first = f
            .stderr
            .lines()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("");
        assert!(first.contains(field), "{field}: {}", f.stderr);
    }
}

/// The largest and the second half's rms distance between each vehicle's estimate and its true
/// position, m.
fn navigation_errors_m(out: &Path) -> (f64, f64) {
    let rows = trajectory_rows(&out.join("trajectory.csv"));
    let error = |r: &shoal_core::record::TrajectoryRow| {
        (r.est_x_m.unwrap() - r.x_m).hypot(r.est_y_m.unwrap() - r.y_m)
    };
    let worst = rows.iter().map(error).fold(0.0, f64::max);
    let late: Vec<f64> = rows.iter().filter(|r| r.t_s >= 100.0).map(error).collect();
    let rms = (late.iter().map(|e| e * e).sum::<f64>() / late.len() as f64).sqrt();
    (worst, rms)
}

#[test]
fn usbl_fixes_over_an_snr_link_bound_a_water_tracking_drift_and_lockstep_matches_in_process() {
    let _heavy = heavy();
    let dir = TempDir::new("usbl");
    let (ls, ip) = (dir.join("lockstep"), dir.join("in_process"));
    run_quiet(&scenario("hexagon-usbl.toml"), &ls, "lockstep");
    run_quiet(&scenario("hexagon-usbl.toml"), &ip, "in-process");
    for f in ["trajectory.csv", "formation.csv"] {
        let (a, b) = (
            std::fs::read(ls.join(f)).unwrap(),
            std::fs::read(ip.join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs ({} vs {} bytes)", a.len(), b.len());
    }
    // Measured: 1.7 m at worst, 0.54 m rms over the second half, with fixes every 7 s; 16 m
    // at the end without them (the water-tracking DVL misses 0.1 m/s of set for 200 s).
    let (worst, rms) = navigation_errors_m(&ip);
    assert!(
        worst < 4.0 && rms < 1.5,
        "aided: worst {worst} m, rms {rms} m"
    );
    let text = std::fs::read_to_string(scenario("hexagon-usbl.toml")).unwrap();
    let at = text.find("[sensing.usbl]").expect("a [sensing.usbl] table");
    let end = at + text[at..].find("\n\n").expect("a blank line after it");
    let unaided = dir.join("unaided.toml");
    std::fs::write(&unaided, format!("{}{}", &text[..at], &text[end..])).unwrap();
    let out = dir.join("unaided");
    run_quiet(&unaided, &out, "in-process");
    let (unaided_worst, _) = navigation_errors_m(&out);
    assert!(
        unaided_worst > 8.0 && unaided_worst > 4.0 * worst,
        "unaided: worst {unaided_worst} m against {worst} m aided"
    );
}
