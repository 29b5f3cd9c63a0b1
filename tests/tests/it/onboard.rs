//! The formation law on the vehicles (`placement = "vehicle"`, the default over a `peer` or
//! `relay` link): over an acoustic modem each vehicle process holds the hexagon from its own
//! picture of the fleet, in lockstep exactly as in one process, with rows that re-integrate;
//! the coordinator's law over the same modem loses it; and what is not simulated yet is
//! refused in one line.

use shoal_tests::*;
use std::path::{Path, PathBuf};
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(240);

/// `scenarios/hexagon-modem.toml` with `topology` and `duration_s`, written into `dir`.
fn modem(dir: &TempDir, topology: &str, duration_s: f64) -> PathBuf {
    let text = std::fs::read_to_string(scenario("hexagon-modem.toml"))
        .unwrap()
        .replace("duration_s = 600.0", &format!("duration_s = {duration_s}"))
        .replace("topology = \"peer\"", &format!("topology = \"{topology}\""));
    let path = dir.join(&format!("modem-{topology}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn run(file: &Path, out: &Path, mode: &str) -> Finished {
    run_in_mode(file, out, mode, DEADLINE)
}

/// The worst true shape error over the second half (`summary.json`'s `true_formation`).
fn worst_true_shape_error_m(out: &Path) -> f64 {
    summary(out)["true_formation"]["worst_shape_error_m"]
        .as_f64()
        .expect("a link's run has true figures")
}

/// The largest `age_*` of a `formation.csv`, s.
fn oldest_age_s(path: &Path) -> f64 {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let ages: Vec<usize> = (0..header.len())
        .filter(|&c| header[c].starts_with("age_"))
        .collect();
    assert!(!ages.is_empty(), "no age columns in {}", path.display());
    lines
        .flat_map(|l| {
            let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            ages.iter().map(move |&c| f[c]).collect::<Vec<_>>()
        })
        .fold(0.0, f64::max)
}

#[test]
fn over_the_modem_every_vehicle_process_holds_the_hexagon_in_lockstep_exactly_as_in_one_process() {
    let _heavy = heavy();
    let dir = TempDir::new("onboard");
    for topology in ["peer", "relay"] {
        let file = modem(&dir, topology, 200.0);
        let (ls, ip) = (
            dir.join(&format!("{topology}-ls")),
            dir.join(&format!("{topology}-ip")),
        );
        run(&file, &ls, "lockstep").assert_success();
        run(&file, &ip, "in-process").assert_success();
        for f in ["trajectory.csv", "formation.csv"] {
            let (a, b) = (
                std::fs::read(ls.join(f)).unwrap(),
                std::fs::read(ip.join(f)).unwrap(),
            );
            assert!(a == b, "{topology}: {f}: lockstep and in-process differ");
        }
        let worst = worst_true_shape_error_m(&ls);
        assert!(
            worst < 0.01,
            "{topology}: worst true shape error {worst} m over the second half"
        );
        // Each vehicle logs the command its own law gave it: the rows re-integrate.
        let (err, pairs) = reintegration_error(&ls);
        assert!(
            pairs > 100_000 && err < 1e-9,
            "{topology}: {err} over {pairs} pairs"
        );
        // The packets are the modem's: what each vehicle knows of the others is a frame old.
        let age = oldest_age_s(&ls.join("formation.csv"));
        assert!(
            age > 28.0,
            "{topology}: the oldest picture is only {age} s old"
        );
        // Every vehicle's packets are counted: what reached it and what was lost on the way.
        let packets = summary(&ls)["packets"].as_array().unwrap().clone();
        assert_eq!(packets.len(), 6);
        let total = |what: &str| {
            packets
                .iter()
                .map(|p| p[what].as_u64().unwrap())
                .sum::<u64>()
        };
        let (sent, heard, missed) = (total("sent"), total("heard"), total("missed"));
        // A frame of 28 s: each vehicle reports about 200 / 28 times.
        assert!((36..=48).contains(&sent), "{topology}: {sent} reports sent");
        assert!(
            heard > 0 && missed > 0,
            "{topology}: {heard} heard, {missed} missed"
        );
        if topology == "peer" {
            assert!(
                heard + missed <= 5 * sent,
                "{topology}: {heard} + {missed} of {sent} x 5"
            );
        }
    }
}

#[test]
fn a_killed_vehicle_is_noticed_by_its_silence_and_the_others_re_form_without_it_alike_in_every_run()
{
    let _heavy = heavy();
    let dir = TempDir::new("onboard-kill");
    let file = modem(&dir, "peer", 300.0);
    let (a, b) = (dir.join("a"), dir.join("b"));
    for out in [&a, &b] {
        run_scenario(
            &file,
            out,
            &["--mode", "lockstep", "--no-plots", "--fault", "kill:3@100"],
            DEADLINE,
        );
    }
    for f in ["trajectory.csv", "formation.csv"] {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(x == y, "{f}: two runs with the same kill differ");
    }
    // Every survivor says once that it re-formed over the five it still hears, after 4 frames
    // (112 s) of silence from vehicle 3 -- and not before.
    let re_formed: Vec<serde_json::Value> = events(&a)
        .into_iter()
        .filter(|e| e["kind"] == "reconfigured" && e["source"] == "vehicle")
        .collect();
    let mut who: Vec<u64> = re_formed
        .iter()
        .map(|e| e["vehicle_id"].as_u64().unwrap())
        .collect();
    who.sort_unstable();
    assert_eq!(who, [1, 2, 4, 5, 6], "{re_formed:?}");
    for e in &re_formed {
        assert_eq!(e["active"], serde_json::json!([1, 2, 4, 5, 6]), "{e}");
        let t = e["t_s"].as_f64().unwrap();
        assert!(
            (100.0 + 28.0..=100.0 + 112.0 + 28.0).contains(&t),
            "re-formed at {t} s"
        );
    }
    // The five keep their slots: the survivors' formation (the coordinator's record) holds.
    let rows = formation_rows(&a.join("formation.csv"));
    let after: Vec<_> = rows.iter().filter(|r| r.t_s > 100.5).collect();
    assert!(after.iter().all(|r| r.n_active == 5));
    let worst = after.iter().map(|r| r.shape_error_m).fold(0.0, f64::max);
    assert!(worst < 0.01, "the five's worst shape error {worst} m");
}

#[test]
fn the_coordinators_law_over_the_same_modem_loses_the_formation() {
    let dir = TempDir::new("onboard-star");
    let file = modem(&dir, "star", 600.0);
    let out = dir.join("star");
    run(&file, &out, "in-process").assert_success();
    let worst = worst_true_shape_error_m(&out);
    assert!(
        worst > 100.0,
        "the centralized law held the hexagon to {worst} m"
    );
}

#[test]
fn what_the_law_on_the_vehicles_does_not_simulate_yet_is_refused_in_one_line() {
    let dir = TempDir::new("onboard-refused");
    let file = modem(&dir, "peer", 20.0);
    let f = file.to_str().unwrap();
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    for (args, said) in [
        (
            vec!["run", f, "--out", o, "--mode", "realtime"],
            "not in --mode realtime",
        ),
        (
            vec!["check", f, "--mode", "realtime"],
            "not in --mode realtime",
        ),
        (
            vec!["run", f, "--out", o, "--fault", "stop:2@5-6"],
            "a fault is a vehicle's kill so far",
        ),
        (
            vec!["run", f, "--out", o, "--fault", "kill:coordinator@5"],
            "a fault is a vehicle's kill so far",
        ),
    ] {
        let r = shoal(&args, DEADLINE);
        assert_eq!(r.code(), Some(2), "{args:?}: {}", r.stderr);
        assert!(
            r.stderr.contains(said) && r.stderr.trim().lines().count() == 1,
            "{}",
            r.stderr
        );
    }
    assert!(!out.join("summary.json").exists());
    // Where the law runs must match what the link carries.
    let text = std::fs::read_to_string(&file).unwrap();
    for (edit, said) in [
        (
            text.replace("[link]", "[control]\nplacement = \"coordinator\"\n\n[link]"),
            "`link.topology`: peer and relay carry the vehicles' states to each other",
        ),
        (
            text.replace("topology = \"peer\"", "topology = \"star\"")
                .replace("[link]", "[control]\nplacement = \"vehicle\"\n\n[link]"),
            "`control.placement`: a law on the vehicles hears the others over [link] topology",
        ),
    ] {
        std::fs::write(&file, edit).unwrap();
        let r = shoal(&["check", f], DEADLINE);
        assert_eq!(r.code(), Some(2), "{}", r.stderr);
        assert!(r.stderr.contains(said), "{}", r.stderr);
    }
}
