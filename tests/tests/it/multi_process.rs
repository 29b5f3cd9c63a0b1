//! Issue "every vehicle its own process": lockstep and realtime runs of the real binaries,
//! concurrency, interruption, and children that cannot start.

use shoal_tests::*;
use std::process::Command;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(180);

fn run(name: &str, out: &std::path::Path, extra: &[&str]) -> Finished {
    run_file(&scenario(name), out, extra)
}

/// `shoal run FILE --out OUT --quiet --no-plots --force EXTRA..`.
fn run_file(file: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Finished {
    let mut args = vec![
        "run",
        file.to_str().unwrap().to_owned().leak() as &str,
        "--out",
        out.to_str().unwrap().to_owned().leak(),
        "--quiet",
        "--no-plots",
        "--force",
    ];
    args.extend_from_slice(extra);
    shoal(&args, DEADLINE)
}

fn launcher_pid(out: &std::path::Path) -> i32 {
    // Every child's log is created by the launcher; the run's prefix names the launcher pid,
    // which summary.json records per process ("pid" of the children) - so read it from there.
    let s = summary(out);
    s["launcher_pid"]
        .as_i64()
        .expect("launcher_pid in summary.json") as i32
}

fn assert_identical(a: &std::path::Path, b: &std::path::Path) {
    for f in ["trajectory.csv", "formation.csv"] {
        let fa = std::fs::read(a.join(f)).unwrap();
        let fb = std::fs::read(b.join(f)).unwrap();
        assert!(
            fa == fb,
            "{f}: {} and {} differ ({} vs {} bytes)",
            a.display(),
            b.display(),
            fa.len(),
            fb.len()
        );
    }
}

fn lockstep_matches_in_process(name: &str) {
    let _heavy = heavy();
    let dir = TempDir::new("ls");
    let (ls, ip) = (dir.join("lockstep"), dir.join("in_process"));
    run(name, &ls, &["--mode", "lockstep"]).assert_success();
    run(name, &ip, &["--mode", "in-process"]).assert_success();
    assert_identical(&ls, &ip);
    let s = summary(&ls);
    assert_eq!(s["mode"], "lockstep");
    assert_eq!(
        s["processes"].as_array().unwrap().len(),
        s["n_vehicles"].as_u64().unwrap() as usize + 1
    );
    // The tick span (what the benchmark's rate counts) is the whole loop less its ends: the
    // wait for the first states and the vehicles' exit after the last command.
    let stats = &s["processes"][0]["stats"];
    assert_eq!(s["processes"][0]["process"], "coordinator");
    let (span_s, loop_s) = (
        stats["tick_span_s"].as_f64().unwrap(),
        stats["loop_wall_s"].as_f64().unwrap(),
    );
    assert!(span_s > 0.0 && span_s < loop_s, "{stats}");
    assert_eq!(
        stats["ticks"].as_u64(),
        Some(s["steps"].as_u64().unwrap() + 1)
    );
    let pid = launcher_pid(&ls);
    assert!(
        ipc_leftovers_of(pid).is_empty(),
        "{:?}",
        ipc_leftovers_of(pid)
    );
    assert!(processes_mentioning(ls.to_str().unwrap()).is_empty());
    assert!(!ls.join(".parts").exists());
}

#[test]
fn lockstep_triangle_is_byte_identical_to_in_process() {
    lockstep_matches_in_process("triangle.toml");
}

#[test]
fn lockstep_hexagon_is_byte_identical_to_in_process() {
    lockstep_matches_in_process("hexagon.toml");
}

#[test]
fn lockstep_hexagon_of_remus100_is_byte_identical_to_in_process() {
    lockstep_matches_in_process("hexagon-remus100.toml");
}

#[test]
fn lockstep_uncompensated_remus100_is_byte_identical_to_in_process() {
    lockstep_matches_in_process("hexagon-remus100-uncompensated.toml");
}

#[test]
fn lockstep_mixed_hexagon_is_byte_identical_to_in_process() {
    lockstep_matches_in_process("hexagon-mixed.toml");
}

#[test]
fn lockstep_triangle_of_remus100_is_byte_identical_to_in_process() {
    lockstep_matches_in_process("triangle-remus100.toml");
}

#[test]
fn realtime_hexagon_at_time_scale_20_converges() {
    let _heavy = heavy();
    let dir = TempDir::new("rt");
    let out = dir.join("out");
    let f = run(
        "hexagon.toml",
        &out,
        &["--mode", "realtime", "--time-scale", "20"],
    );
    f.assert_success();
    // 200 s simulated at 20x: about 10 s of wall time.
    assert!(
        f.elapsed > Duration::from_secs(9),
        "realtime ran too fast: {:?}",
        f.elapsed
    );
    let rows = formation_rows(&out.join("formation.csv"));
    let t_end = rows.last().unwrap().t_s;
    assert!(t_end > 199.0, "formation rows end at {t_end}");
    // The last 10 s must be converged. A process descheduled for a few ms on a shared 2-core
    // VM (20 ticks at this scale) kicks the shape by tenths of a metre for a second: measured
    // medians 0.002-0.02 m, means 0.01-0.05 m idle and 0.1 m in CI. The median says whether
    // it converged; the mean, five times looser, that the kicks stay kicks.
    let mut tail: Vec<f64> = rows
        .iter()
        .filter(|r| r.t_s > t_end - 10.0)
        .map(|r| r.shape_error_m)
        .collect();
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    tail.sort_by(f64::total_cmp);
    let median = tail[tail.len() / 2];
    assert!(
        median < 0.05,
        "median shape error over the last 10 s: {median} m"
    );
    assert!(mean < 0.25, "mean shape error over the last 10 s: {mean} m");
    let s = summary(&out);
    assert_eq!(s["mode"], "realtime");
    assert_eq!(s["time_scale"], 20.0);
    for v in s["vehicles"].as_array().unwrap() {
        assert_eq!(v["rows"], 20001, "{v}");
    }
    // Late and stale data is counted, per process.
    for p in s["processes"].as_array().unwrap() {
        assert!(p["stats"]["missed_deadlines"].is_u64(), "{p}");
    }
    assert!(ipc_leftovers_of(launcher_pid(&out)).is_empty());
}

#[test]
fn two_runs_at_the_same_time_do_not_interfere() {
    let _heavy = heavy();
    let dir = TempDir::new("two");
    let (a, b, reference) = (dir.join("a"), dir.join("b"), dir.join("ref"));
    let spawn = |out: &std::path::Path| {
        let mut cmd = Command::new(bin("shoal"));
        cmd.args([
            "run",
            scenario("triangle.toml").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--no-plots",
        ])
        .current_dir(repo_root());
        ChildGuard::spawn(&mut cmd)
    };
    let (ga, gb) = (spawn(&a), spawn(&b));
    ga.wait_with_deadline(DEADLINE).assert_success();
    gb.wait_with_deadline(DEADLINE).assert_success();
    run("triangle.toml", &reference, &["--mode", "in-process"]).assert_success();
    assert_identical(&a, &reference);
    assert_identical(&b, &reference);
}

#[test]
fn sigint_stops_every_process_within_2_s_and_leaves_nothing() {
    let _heavy = heavy();
    let dir = TempDir::new("int");
    let out = dir.join("out");
    let mut cmd = Command::new(bin("shoal"));
    // Realtime at 1x: the run would take 300 s.
    cmd.args([
        "run",
        scenario("triangle.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--no-plots",
        "--mode",
        "realtime",
    ])
    .current_dir(repo_root());
    let guard = ChildGuard::spawn(&mut cmd);
    let pid = guard.pid();
    let part = out.join(".parts/formation-0.rows");
    wait_until(
        "the coordinator to write rows",
        Duration::from_secs(30),
        || formation_records(&part, 3) > 5,
    );
    let children: Vec<i32> = processes_mentioning(out.to_str().unwrap())
        .into_iter()
        .filter(|p| *p != pid)
        .collect();
    assert_eq!(children.len(), 4, "coordinator + 3 vehicles: {children:?}");
    guard.signal(Signal::INT);
    let f = guard.wait_with_deadline(Duration::from_secs(10));
    assert!(
        f.elapsed < Duration::from_secs(2),
        "took {:?} to stop",
        f.elapsed
    );
    assert_eq!(f.code(), Some(130), "{}", f.stderr);
    assert!(f.stderr.contains("interrupted"), "{}", f.stderr);
    let left = processes_mentioning(out.to_str().unwrap());
    assert!(left.is_empty(), "processes left: {left:?}");
    assert!(
        ipc_leftovers_of(pid).is_empty(),
        "{:?}",
        ipc_leftovers_of(pid)
    );
    // What was produced up to the interruption is kept, and said to be interrupted.
    let s = summary(&out);
    assert_eq!(s["status"], "interrupted");
    let rows = trajectory_rows(&out.join("trajectory.csv"));
    assert!(!rows.is_empty());
}

#[test]
fn a_missing_child_program_is_a_clear_error_not_a_hang() {
    let dir = TempDir::new("nobin");
    let out = dir.join("out");
    let f = run(
        "triangle.toml",
        &out,
        &["--child-program", "coordinator=/no/such/dir/shoal"],
    );
    assert_eq!(f.code(), Some(1), "{}", f.stderr);
    assert!(
        f.stderr.contains("shoal-coordinator: /no/such/dir/shoal")
            && f.stderr.contains("not found"),
        "{}",
        f.stderr
    );
    assert!(f.elapsed < Duration::from_secs(10));
}

#[test]
fn a_vehicle_that_dies_before_connecting_is_named() {
    let dir = TempDir::new("die");
    let fake = dir.join("fake-vehicle");
    std::fs::write(
        &fake,
        "#!/bin/sh\necho 'error: cannot open the sonar' >&2\nexit 3\n",
    )
    .unwrap();
    std::fs::set_permissions(&fake, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let out = dir.join("out");
    let stand_in = format!("vehicle={}", fake.display());
    let f = run("triangle.toml", &out, &["--child-program", &stand_in]);
    assert_eq!(f.code(), Some(1), "{}", f.stderr);
    assert!(
        f.stderr.contains("vehicle")
            && f.stderr.contains("exit code 3")
            && f.stderr.contains("cannot open the sonar"),
        "{}",
        f.stderr
    );
    assert!(f.elapsed < Duration::from_secs(15), "{:?}", f.elapsed);
    assert!(processes_mentioning(out.to_str().unwrap()).is_empty());
    assert!(
        !out.join("trajectory.csv").exists(),
        "a run that never started must not look like a result"
    );
}

/// The arguments of a child of the triangle that no run started (nothing else listens).
fn lone_child_args(scenario: std::path::PathBuf) -> shoal_ipc::control::ChildArgs {
    shoal_ipc::control::ChildArgs {
        scenario,
        prefix: "shltestx0_".into(),
        root: "/tmp/shoal/unused/".into(),
        rows: "/dev/null".into(),
        timing: shoal_ipc::control::Timing::Lockstep,
        time_scale: 1.0,
        incarnation: 0,
        log_json: false,
        no_replay_record: false,
    }
}

/// Starts `shoal` as `which` with `args` (its JSON), stdin closed, within 20 s.
fn lone_child(which: Program, args: Vec<std::ffi::OsString>) -> Finished {
    ChildGuard::spawn(program(which).command().args(args))
        .wait_with_deadline(Duration::from_secs(20))
}

#[test]
fn a_vehicle_started_with_a_bad_id_exits_2_naming_it() {
    let args = shoal_ipc::control::VehicleArgs {
        run: lone_child_args(scenario("triangle.toml")),
        id: 9,
        coordinator_deadline_ms: None,
        misbehave: None,
    };
    let f = lone_child(Program::Vehicle, args.to_args());
    assert_eq!(f.code(), Some(2), "{}", f.stderr);
    assert!(
        f.stderr.contains("--id 9") && f.stderr.contains("1..=3"),
        "{}",
        f.stderr
    );
}

#[test]
fn a_vehicle_started_with_a_missing_scenario_exits_2_naming_the_file() {
    let args = shoal_ipc::control::VehicleArgs {
        run: lone_child_args("/no/such.toml".into()),
        id: 1,
        coordinator_deadline_ms: None,
        misbehave: None,
    };
    let f = lone_child(Program::Vehicle, args.to_args());
    assert_eq!(f.code(), Some(2), "{}", f.stderr);
    assert!(f.stderr.contains("/no/such.toml"), "{}", f.stderr);
}

#[test]
fn a_coordinator_started_with_a_time_scale_of_0_exits_2_naming_it() {
    let mut run = lone_child_args(scenario("triangle.toml"));
    run.time_scale = 0.0;
    let args = shoal_ipc::control::CoordinatorArgs {
        run,
        hang_deadline_ms: None,
        report_at: Vec::new(),
        rejoin_at: Vec::new(),
        pause: Vec::new(),
        rendezvous_at: None,
        misbehave: None,
    };
    let f = lone_child(Program::Coordinator, args.to_args());
    assert_eq!(f.code(), Some(2), "{}", f.stderr);
    assert!(f.stderr.contains("--time-scale"), "{}", f.stderr);
}

#[test]
fn a_child_started_with_arguments_that_are_not_its_json_exits_2_saying_so() {
    let f = lone_child(Program::Vehicle, vec!["--id".into(), "3".into()]);
    assert_eq!(f.code(), Some(2), "{}", f.stderr);
    assert!(
        f.stderr.contains("shoal-vehicle: expected one argument"),
        "{}",
        f.stderr
    );
}

/// The triangle with the formation loop at `control_period_s` (every `m` steps of 0.01 s).
fn triangle_with_control_period(dir: &TempDir, m: u64, duration_s: f64) -> std::path::PathBuf {
    let text = std::fs::read_to_string(scenario("triangle.toml")).unwrap();
    let text = text
        .replace(
            "dt_s = 0.01\n",
            &format!("dt_s = 0.01\ncontrol_period_s = {:?}\n", m as f64 * 0.01),
        )
        .replace(
            "duration_s = 300.0\n",
            &format!("duration_s = {duration_s:?}\n"),
        );
    assert!(
        text.contains("control_period_s"),
        "triangle.toml changed shape"
    );
    let path = dir.join("triangle-slow-loop.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_formation_loop_5_steps_long_is_byte_identical_in_lockstep_and_holds_each_command() {
    let _heavy = heavy();
    let dir = TempDir::new("cp");
    let sc = triangle_with_control_period(&dir, 5, 60.0);
    let (ls, ip) = (dir.join("lockstep"), dir.join("in_process"));
    for (out, mode) in [(&ls, "lockstep"), (&ip, "in-process")] {
        run_file(&sc, out, &["--mode", mode]).assert_success();
    }
    assert_identical(&ls, &ip);
    // The coordinator ran at steps 0, 5, ..., 6000: 1201 formation rows.
    let formation = formation_rows(&ls.join("formation.csv"));
    assert_eq!(formation.len(), 1201);
    assert!(
        (formation[1].t_s - 0.05).abs() < 1e-12,
        "{:?}",
        formation[1].t_s
    );
    // Every vehicle logged every step, holding u = (u1, u2) over each control period.
    let rows = trajectory_rows(&ls.join("trajectory.csv"));
    let v1: Vec<&TrajectoryRow> = rows.iter().filter(|r| r.vehicle_id == 1).collect();
    assert_eq!(v1.len(), 6001);
    let mut changes = 0;
    for (k, pair) in v1.windows(2).enumerate() {
        let same = pair[0].u1_mps2 == pair[1].u1_mps2 && pair[0].u2_mps2 == pair[1].u2_mps2;
        if (k + 1) % 5 != 0 {
            assert!(
                same,
                "command changed inside a control period at t = {}",
                pair[1].t_s
            );
        } else if !same {
            changes += 1;
        }
    }
    assert!(
        changes > 1000,
        "the command changed at only {changes} control steps"
    );
    // And the formation still converges.
    let s = summary(&ls);
    assert!(s["final_shape_error_m"].as_f64().unwrap() < 0.05, "{s}");
}

#[test]
fn realtime_with_a_formation_loop_10_steps_long_converges() {
    let _heavy = heavy();
    let dir = TempDir::new("cprt");
    let sc = triangle_with_control_period(&dir, 10, 100.0);
    let out = dir.join("rt");
    run_file(&sc, &out, &["--mode", "realtime", "--time-scale", "20"]).assert_success();
    let s = summary(&out);
    assert_eq!(s["control_period_s"].as_f64(), Some(0.1));
    let coordinator = s["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["process"] == "coordinator")
        .unwrap();
    // One tick per control period: 1001 of them (a few may be skipped by a stalled host).
    let ticks = coordinator["stats"]["ticks"].as_u64().unwrap();
    assert!((950..=1001).contains(&ticks), "{ticks} coordinator ticks");
    assert!(s["final_shape_error_m"].as_f64().unwrap() < 0.5, "{s}");
}

#[test]
fn a_killed_launchers_parts_are_recovered_into_results_and_a_run_into_them_says_so() {
    let _heavy = heavy();
    let dir = TempDir::new("recover");
    let out = dir.join("out");
    let out_arg = out.to_str().unwrap().to_owned();
    let mut cmd = Command::new(bin("shoal"));
    cmd.args(["run", "scenarios/hexagon.toml", "--out", &out_arg])
        .args([
            "--mode",
            "realtime",
            "--time-scale",
            "10",
            "--quiet",
            "--no-plots",
        ])
        .current_dir(repo_root())
        .env("RUST_LOG", "warn");
    let guard = ChildGuard::spawn(&mut cmd);
    let launcher = guard.pid();
    let part = out.join(".parts/formation-0.rows");
    wait_until("300 formation records", Duration::from_secs(60), || {
        formation_records(&part, 6) > 300
    });
    guard.signal(Signal::KILL);
    wait_until("the children gone with it", Duration::from_secs(20), || {
        processes_mentioning(&out_arg).is_empty()
    });
    drop(guard);
    assert!(!out.join("trajectory.csv").exists(), "nothing merged them");
    // A run into that directory says what is there instead of discarding it.
    let f = shoal(
        &["run", "scenarios/triangle.toml", "--out", &out_arg],
        Duration::from_secs(60),
    );
    assert_eq!(f.code(), Some(2), "{}", f.stderr);
    assert!(f.stderr.contains("shoal recover"), "{}", f.stderr);
    // Recovered: CSV files, a summary saying so, plots, and nothing left behind.
    shoal(&["recover", &out_arg], Duration::from_secs(60)).assert_success();
    let s = summary(&out);
    assert_eq!(s["status"], "recovered");
    let formation = formation_rows(&out.join("formation.csv"));
    assert!(formation.len() > 300, "{} formation rows", formation.len());
    let rows = trajectory_rows(&out.join("trajectory.csv"));
    for id in 1..=6 {
        let n = rows.iter().filter(|r| r.vehicle_id == id).count();
        assert!(n > 300, "vehicle {id}: {n} rows");
    }
    assert!(out.join("plots/trajectories.png").exists());
    assert!(!out.join(".parts").exists());
    assert!(
        ipc_leftovers_of(launcher).is_empty(),
        "{:?}",
        ipc_leftovers_of(launcher)
    );
    // Nothing more to recover.
    let f = shoal(&["recover", &out_arg], Duration::from_secs(60));
    assert_eq!(f.code(), Some(2));
    assert!(f.stderr.contains("nothing to recover"), "{}", f.stderr);
}

#[test]
fn logs_written_to_a_pipe_or_a_file_carry_no_colour_codes() {
    let _heavy = heavy();
    let dir = TempDir::new("nocolour");
    let out = dir.join("out");
    // At info, with a fault: the coordinator and the launcher have something to say.
    let mut cmd = Command::new(bin("shoal"));
    cmd.args([
        "run",
        scenario("triangle.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--no-plots",
        "--fault",
        "kill:2@5",
    ])
    .env("RUST_LOG", "info");
    let f = ChildGuard::spawn(&mut cmd).wait_with_deadline(Duration::from_secs(120));
    f.assert_success();
    let mut said = f.stderr.clone();
    for e in std::fs::read_dir(out.join("logs")).unwrap().flatten() {
        said.push_str(&std::fs::read_to_string(e.path()).unwrap());
    }
    assert!(
        said.contains("INFO") && said.contains("WARN"),
        "the logs say something at info and warn level:\n{said}"
    );
    assert!(
        !said.contains('\u{1b}'),
        "an escape code in a log that is not a terminal:\n{said}"
    );
}
