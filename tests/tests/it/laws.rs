//! Formation laws as plug-ins: a law from its own crate, chosen by name in a scenario, flies
//! the fleet in every mode exactly as in one process, and a law the program does not fly, or
//! parameters its law refuses, are refused alike by `shoal check` and `shoal run`.

use shoal_tests::*;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(240);

fn run(file: &std::path::Path, out: &std::path::Path, mode: &str) -> Finished {
    run_in_mode(file, out, mode, DEADLINE)
}

#[test]
fn the_consensus_law_from_its_own_crate_forms_the_hexagon_and_lockstep_matches_in_process() {
    let _heavy = heavy();
    let dir = TempDir::new("law");
    let (ls, ip, paper) = (dir.join("ls"), dir.join("ip"), dir.join("paper"));
    let file = scenario("hexagon-consensus.toml");
    run(&file, &ls, "lockstep").assert_success();
    run(&file, &ip, "in-process").assert_success();
    run(&scenario("hexagon.toml"), &paper, "in-process").assert_success();
    for f in ["trajectory.csv", "formation.csv"] {
        let (a, b) = (
            std::fs::read(ls.join(f)).unwrap(),
            std::fs::read(ip.join(f)).unwrap(),
        );
        assert!(a == b, "{f}: lockstep and in-process differ");
    }
    // Another law, not the paper's under another name: the same fleet moves otherwise ...
    let (ours, theirs) = (
        formation_rows(&ip.join("formation.csv")),
        formation_rows(&paper.join("formation.csv")),
    );
    assert_eq!(ours.len(), theirs.len());
    let t10 = 1000;
    let gap = (ours[t10].shape_error_m - theirs[t10].shape_error_m).abs();
    assert!(gap > 0.1, "shape errors at 10 s differ by only {gap} m");
    // ... and forms the same hexagon on the same path.
    let s = summary(&ip);
    assert_eq!(s["status"], "ok");
    let (shape, center) = (
        s["final_shape_error_m"].as_f64().unwrap(),
        s["final_center_error_m"].as_f64().unwrap(),
    );
    assert!(
        shape < 0.05 && center < 0.05,
        "shape {shape} m, center {center} m"
    );
    let check = shoal(&["check", file.to_str().unwrap()], DEADLINE);
    check.assert_success();
    assert!(
        check.stdout.contains("formation law: consensus"),
        "{}",
        check.stdout
    );
}

#[test]
fn an_unknown_law_or_parameters_its_law_refuses_are_refused_alike_by_check_and_run() {
    let dir = TempDir::new("badlaw");
    let base = std::fs::read_to_string(scenario("hexagon-consensus.toml")).unwrap();
    for (i, (from, to, said)) in [
        (
            "law = \"consensus\"",
            "law = \"lqr\"",
            "`control.law`: no formation law named \"lqr\" (this program flies: paper, consensus)",
        ),
        (
            "k_0_per_s2 = 0.25",
            "k_0_per_s2 = -0.25",
            "`control.law_params`: consensus: `k_0_per_s2` = -0.25: must be finite and > 0",
        ),
        (
            "graph = \"complete\"",
            "graph = \"complete\", hops = 2",
            "`control.law_params`: consensus: unknown field `hops`",
        ),
        (
            "graph = \"complete\"",
            "graph = \"star\"",
            "`control.law_params`: consensus: `graph`: unknown variant `star`, expected `complete` or `ring`",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let file = dir.join(&format!("bad-{i}.toml"));
        std::fs::write(&file, base.replace(from, to)).unwrap();
        let check = shoal(&["check", file.to_str().unwrap()], DEADLINE);
        assert_eq!(check.code(), Some(2), "{}", check.stderr);
        let line = check.stderr.trim();
        assert!(!line.contains('\n'), "{line}");
        assert!(line.contains(file.to_str().unwrap()) && line.contains(said), "{line}");
        for mode in ["in-process", "lockstep"] {
            let out = dir.join(&format!("out-{i}-{mode}"));
            let r = run(&file, &out, mode);
            assert_eq!(r.code(), Some(2), "{mode}: {}", r.stderr);
            assert_eq!(r.stderr.trim(), line, "{mode}");
            assert!(!out.join("summary.json").exists(), "{mode}");
        }
    }
}
