//! Support for Shoal's integration tests, which start the real `shoal` executable (as the
//! command a user types, or as one of a run's processes, `shoal-vehicle` and
//! `shoal-coordinator`): locating it, private temp directories, per-test iceoryx2
//! prefixes, waits with deadlines (never sleeps as synchronisation), and an RAII guard that
//! kills a child's whole process group if a test panics.

pub use shoal_base::programs::{Program, ProgramPath};
pub use shoal_core::record::{FormationRow, TrajectoryRow};
pub use shoal_ipc::process::Signal;
pub mod browser;
pub mod wan;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A scenario shipped in `scenarios/`.
pub fn scenario(name: &str) -> PathBuf {
    repo_root().join("scenarios").join(name)
}

/// A workspace binary, built next to the test executable (`target/<profile>/NAME`).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built (run the tests with `cargo test --workspace`)",
        path.display()
    );
    path
}

/// The `shoal` executable started as `program` (a vehicle, the coordinator, or `shoal`).
pub fn program(program: Program) -> ProgramPath {
    ProgramPath {
        program,
        path: bin("shoal"),
    }
}

/// A name unique to this test process and call, for directories and iceoryx2 prefixes.
pub fn unique(tag: &str) -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    format!(
        "{tag}{}x{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

/// A directory under the system temp dir, removed on drop (a `tempfile::TempDir` named after
/// its test, so a leftover says whose it is).
pub struct TempDir(tempfile::TempDir);

impl TempDir {
    /// Creates a fresh directory.
    pub fn new(tag: &str) -> Self {
        let dir = tempfile::Builder::new()
            .prefix(&format!("shoal-test-{tag}-"))
            .tempdir()
            .expect("create temp dir");
        Self(dir)
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        self.0.path()
    }

    /// A path inside it.
    pub fn join(&self, p: &str) -> PathBuf {
        self.0.path().join(p)
    }
}

/// A child started in its own process group; dropping the guard SIGKILLs the whole group
/// (the launcher and everything it spawned) unless it was already reaped.
pub struct ChildGuard {
    child: Option<Child>,
    pgid: i32,
}

impl ChildGuard {
    /// Spawns `cmd` in a new process group with piped stdout/stderr.
    pub fn spawn(cmd: &mut Command) -> Self {
        use std::os::unix::process::CommandExt;
        let child = cmd
            .process_group(0)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("spawning {cmd:?}: {e}"));
        let pgid = child.id() as i32;
        Self {
            child: Some(child),
            pgid,
        }
    }

    /// The child's stderr, to read while it runs (its output is then not in [`Finished`]).
    pub fn take_stderr(&mut self) -> std::process::ChildStderr {
        self.child
            .as_mut()
            .and_then(|c| c.stderr.take())
            .expect("stderr piped and not taken yet")
    }

    /// The child's pid (also its process group id).
    pub fn pid(&self) -> i32 {
        self.pgid
    }

    /// Sends a signal to the child process only.
    pub fn signal(&self, sig: Signal) {
        let _ = shoal_ipc::process::signal(self.pgid, sig);
    }

    /// Waits until the child exits or the deadline passes; panics (killing the group) on timeout.
    pub fn wait_with_deadline(mut self, deadline: Duration) -> Finished {
        let mut child = self.child.take().expect("child present");
        let mut out = child.stdout.take().expect("stdout piped");
        let mut err = child.stderr.take().expect("stderr piped");
        let t_out = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out.read_to_string(&mut s);
            s
        });
        let t_err = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = err.read_to_string(&mut s);
            s
        });
        let start = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().expect("try_wait") {
                break status;
            }
            if start.elapsed() > deadline {
                kill_group(self.pgid);
                let _ = child.wait();
                panic!("child did not finish within {deadline:?}");
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        Finished {
            status,
            stdout: t_out.join().unwrap_or_default(),
            stderr: t_err.join().unwrap_or_default(),
            elapsed: start.elapsed(),
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            kill_group(self.pgid);
            let _ = c.wait();
        }
    }
}

fn kill_group(pgid: i32) {
    let _ = shoal_ipc::process::signal_group(pgid, Signal::KILL);
}

/// A finished child.
#[derive(Debug)]
pub struct Finished {
    /// Exit status.
    pub status: ExitStatus,
    /// Everything it printed on stdout.
    pub stdout: String,
    /// Everything it printed on stderr.
    pub stderr: String,
    /// Time from the wait's start to exit.
    pub elapsed: Duration,
}

impl Finished {
    /// Panics with the child's output unless it exited 0.
    pub fn assert_success(&self) -> &Self {
        assert!(
            self.status.success(),
            "exit {:?}\nstdout:\n{}\nstderr:\n{}",
            self.status,
            self.stdout,
            self.stderr
        );
        self
    }

    /// The exit code (None if killed by a signal).
    pub fn code(&self) -> Option<i32> {
        self.status.code()
    }
}

/// Runs `shoal ARGS` to completion within `deadline`.
pub fn shoal(args: &[&str], deadline: Duration) -> Finished {
    let mut cmd = Command::new(bin("shoal"));
    cmd.args(args)
        .current_dir(repo_root())
        .env("RUST_LOG", "warn");
    ChildGuard::spawn(&mut cmd).wait_with_deadline(deadline)
}

/// `shoal run SCENARIO --out OUT --quiet EXTRA..` within `deadline`, asserted to succeed.
pub fn run_scenario(scenario: &Path, out: &Path, extra: &[&str], deadline: Duration) {
    let mut args = vec![
        "run",
        scenario.to_str().expect("a UTF-8 path"),
        "--out",
        out.to_str().expect("a UTF-8 path"),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    shoal(&args, deadline).assert_success();
}

/// [`shoal`] with its open-files limit (soft and hard) set to `files`, and without the
/// privilege to raise it (CAP_SYS_RESOURCE dropped from the bounding set, so the exec'd
/// `shoal` lacks it even when the tests run as root): a machine that holds fewer processes
/// than the fleet asks for.
pub fn shoal_with_files_limit(args: &[&str], files: u64, deadline: Duration) -> Finished {
    let mut cmd = Command::new(bin("shoal"));
    cmd.args(args)
        .current_dir(repo_root())
        .env("RUST_LOG", "warn");
    shoal_ipc::process::limit_open_files(&mut cmd, files);
    ChildGuard::spawn(&mut cmd).wait_with_deadline(deadline)
}

/// Replays the realtime run in `out` (`shoal replay`) into a fresh `OUT-replay` beside it and
/// asserts that its `trajectory.csv` and `formation.csv` are the run's, byte for byte; returns
/// the replay's directory.
pub fn assert_replays_exactly(out: &Path) -> PathBuf {
    let replay = out.with_file_name(format!(
        "{}-replay",
        out.file_name().and_then(|n| n.to_str()).unwrap_or("out")
    ));
    let f = shoal(
        &[
            "replay",
            out.to_str().unwrap(),
            "--out",
            replay.to_str().unwrap(),
            "--force",
        ],
        Duration::from_secs(120),
    );
    f.assert_success();
    assert!(f.stdout.contains("byte for byte"), "{}", f.stdout);
    for file in ["trajectory.csv", "formation.csv"] {
        let a = std::fs::read(out.join(file)).unwrap();
        let b = std::fs::read(replay.join(file)).unwrap();
        assert!(a == b, "the replay's {file} differs from the run's");
        assert!(!a.is_empty());
    }
    replay
}

/// The lines of a results directory's `events.jsonl`, parsed.
pub fn events(dir: &Path) -> Vec<serde_json::Value> {
    let path = dir.join("events.jsonl");
    std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
        .collect()
}

/// `summary.json`'s `faults` of a results directory, checked against `events.jsonl` counted
/// here on its own (the summary and the events say the same; a latency is a number or null,
/// never NaN).
pub fn fault_counts(dir: &Path) -> serde_json::Value {
    let ev = events(dir);
    let count = |kind: &str| ev.iter().filter(|e| e["kind"] == kind).count() as u64;
    let faults = summary(dir)["faults"].clone();
    let expected = [
        ("injected", count("fault_injected")),
        ("detected", count("fault_detected")),
        (
            "quarantined",
            ev.iter()
                .filter(|e| e["kind"] == "fault_detected" && e["cause"] == "invalid")
                .count() as u64,
        ),
        ("reconfigured", count("reconfigured")),
        ("rejoined", count("rejoined")),
        ("restarted", count("restarted")),
        (
            "safe_mode_entries",
            ev.iter()
                .filter(|e| e["kind"] == "safe_mode" && e["on"] == true)
                .count() as u64,
        ),
    ];
    for (field, n) in expected {
        assert_eq!(faults[field].as_u64(), Some(n), "faults.{field}: {faults}");
    }
    let worst = &faults["worst_detection_ms"];
    assert!(
        worst.is_null() || worst.as_f64().is_some_and(f64::is_finite),
        "{faults}"
    );
    faults
}

/// The parsed `summary.json` of a results directory.
pub fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// Complete formation records in a coordinator's part file (`.parts/formation-I.rows`) of a
/// fleet of `n` being written; 0 if there is no such file yet.
pub fn formation_records(part: &Path, n: usize) -> usize {
    let layout = shoal_core::record::FormationRecord::new(n);
    std::fs::read(part).map_or(0, |b| layout.read_all(&b).count())
}

/// The rows of a results directory's `trajectory.csv`, read as the project reads them.
pub fn trajectory_rows(path: &Path) -> Vec<TrajectoryRow> {
    TrajectoryRow::read(path)
        .and_then(|rows| rows.collect())
        .unwrap_or_else(|e| panic!("{e}"))
}

/// The rows of a results directory's `formation.csv`, read as the project reads them.
pub fn formation_rows(path: &Path) -> Vec<FormationRow> {
    FormationRow::read(path)
        .and_then(|rows| rows.collect())
        .unwrap_or_else(|e| panic!("{e}"))
}

/// `shoal run SCENARIO --out OUT --mode MODE --quiet --no-plots --force` within `deadline`,
/// its outcome for the caller to judge.
pub fn run_in_mode(scenario: &Path, out: &Path, mode: &str, deadline: Duration) -> Finished {
    shoal(
        &[
            "run",
            scenario.to_str().expect("a UTF-8 path"),
            "--out",
            out.to_str().expect("a UTF-8 path"),
            "--mode",
            mode,
            "--quiet",
            "--no-plots",
            "--force",
        ],
        deadline,
    )
}

/// `shoal run SCENARIO --out OUT --mode MODE --quiet --no-plots`, which must succeed within
/// two minutes.
pub fn run_quiet(scenario: &Path, out: &Path, mode: &str) {
    shoal(
        &[
            "run",
            scenario.to_str().expect("a UTF-8 path"),
            "--out",
            out.to_str().expect("a UTF-8 path"),
            "--mode",
            mode,
            "--quiet",
            "--no-plots",
        ],
        Duration::from_secs(120),
    )
    .assert_success();
}

/// The paper's first scenario in lockstep with vehicle 2 killed at 100 s (`--fault
/// kill:2@100`), into `out` (with its plots if `plots`), which must succeed within two
/// minutes: a run with every kind of record (rows, a reconfigured formation, events).
pub fn triangle_with_a_kill(out: &Path, plots: bool) {
    let mut args = vec!["--mode", "lockstep", "--fault", "kill:2@100"];
    if !plots {
        args.push("--no-plots");
    }
    run_scenario(
        &scenario("triangle.toml"),
        out,
        &args,
        Duration::from_secs(120),
    );
}

/// Re-integrates every row of a results directory's `trajectory.csv` over one step with its
/// logged inputs and compares with the vehicle's next row when that is the next step: the
/// largest difference of any state value, and the number of consecutive pairs compared. The
/// model and step are the results directory's own (`summary.json`: each vehicle's `params`
/// and `dt_s`), and the current the one its `scenario.toml` describes (with its seed: the
/// field each step integrates through, whose value at the vehicle each row logs), so the
/// check needs nothing but the results. Exact f64 in the CSV, so a log that tells the truth
/// agrees to rounding (1e-9).
pub fn reintegration_error(dir: &Path) -> (f64, usize) {
    use shoal_core::current::CurrentProcess;
    use shoal_core::model::{step_in_field, Inputs, VehicleParams};
    let s = summary(dir);
    let params: Vec<VehicleParams> = s["vehicles"]
        .as_array()
        .expect("summary.json has vehicles")
        .iter()
        .map(|v| serde_json::from_value(v["params"].clone()).expect("each vehicle's params"))
        .collect();
    let dt_s = s["dt_s"].as_f64().expect("summary.json has dt_s");
    let sc = shoal_core::scenario::Scenario::load(&dir.join("scenario.toml"))
        .expect("the results' scenario.toml");
    let mut water =
        vec![CurrentProcess::new(sc.config.current, sc.config.seed, dt_s); params.len()];
    let mut last: Vec<Option<TrajectoryRow>> = vec![None; params.len()];
    let (mut worst, mut pairs) = (0.0f64, 0);
    for row in trajectory_rows(&dir.join("trajectory.csv")) {
        let i = row.vehicle_id as usize - 1;
        if let Some(prev) = last[i] {
            if ((row.t_s - prev.t_s) - dt_s).abs() < 1e-9 {
                let inputs = Inputs {
                    surge_force_n: prev.surge_force_n,
                    yaw_moment_nm: prev.yaw_moment_nm,
                };
                let k = (prev.t_s / dt_s).round() as u64;
                let logged = water[i].at(k, prev.vehicle_state().position_m());
                assert!(
                    (logged - prev.current_mps()).norm() < 1e-12,
                    "vehicle {} at {} s logged the current {} where the scenario has {logged}",
                    row.vehicle_id,
                    prev.t_s,
                    prev.current_mps()
                );
                let field = water[i].field(k);
                let next = step_in_field(&params[i], &prev.vehicle_state(), &inputs, &field, dt_s);
                let got = row.vehicle_state();
                for (a, b) in [
                    (next.x_m, got.x_m),
                    (next.y_m, got.y_m),
                    (next.psi_rad, got.psi_rad),
                    (next.u_mps, got.u_mps),
                    (next.v_mps, got.v_mps),
                    (next.r_radps, got.r_radps),
                ] {
                    worst = worst.max((a - b).abs());
                }
                pairs += 1;
            }
        }
        last[i] = Some(row);
    }
    (worst, pairs)
}

/// Runs the hexagon fault-free in one process into `dir/free` and returns that directory:
/// its start-up transient is the scale a faulted run's speeds are judged by.
pub fn fault_free_hexagon(dir: &Path) -> PathBuf {
    let free = dir.join("free");
    shoal(
        &[
            "run",
            "scenarios/hexagon.toml",
            "--out",
            free.to_str().unwrap(),
            "--mode",
            "in-process",
            "--quiet",
            "--no-plots",
        ],
        Duration::from_secs(120),
    )
    .assert_success();
    free
}

/// The header line of a CSV file.
pub fn header(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines().next().unwrap_or_default().to_owned()
}

/// The pid of vehicle `id`'s process of the run whose results directory is `out` (a
/// `shoal-vehicle` whose arguments name `out`), if one runs.
pub fn vehicle_process(out: &Path, id: u32) -> Option<i32> {
    let this_vehicle = format!("}},\"id\":{id},");
    processes_mentioning(out.to_str()?).into_iter().find(|&p| {
        std::fs::read(format!("/proc/{p}/cmdline")).is_ok_and(|c| {
            let c = String::from_utf8_lossy(&c);
            c.starts_with("shoal-vehicle\0") && c.contains(&this_vehicle)
        })
    })
}

/// Pids of live processes whose command line contains `needle` (e.g. a run's results path).
pub fn processes_mentioning(needle: &str) -> Vec<i32> {
    let mut pids = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return pids;
    };
    for e in entries.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        if pid == std::process::id() as i32 {
            continue;
        }
        let Ok(cmdline) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        let zombie = stat
            .rsplit(')')
            .next()
            .is_some_and(|s| s.trim_start().starts_with('Z'));
        if !zombie && String::from_utf8_lossy(&cmdline).contains(needle) {
            pids.push(pid);
        }
    }
    pids
}

/// `/dev/shm` entries and `/dev/shm/shoal-<uid>` roots belonging to the launcher with this pid
/// (run by this user).
pub fn ipc_leftovers_of(launcher_pid: i32) -> Vec<String> {
    let uid = shoal_ipc::process::euid();
    let tag = format!("shl{uid}u{launcher_pid}x");
    let mut found = Vec::new();
    let roots = format!("/dev/shm/shoal-{uid}");
    for dir in ["/dev/shm", roots.as_str()] {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(&tag) {
                    found.push(format!("{dir}/{name}"));
                }
            }
        }
    }
    found
}

/// Waits until `cond` holds or panics after `deadline`, polling every few ms.
pub fn wait_until(what: &str, deadline: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(
            start.elapsed() < deadline,
            "timed out after {deadline:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Serialises the CPU-heavy multi-process tests of one test binary: on two cores, realtime
/// runs and lockstep throughput both suffer when several fleets share the machine.
pub fn heavy() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A ring of `n` ODINs (Helmert transform, slots on a circle), 1 s long.
pub fn ring_scenario(path: &std::path::Path, n: usize, extra: &str) {
    let r = 2.0 * n as f64;
    let angle = |i: usize| 2.0 * std::f64::consts::PI * i as f64 / n as f64;
    let slots: Vec<String> = (0..n)
        .map(|i| format!("[{:?}, {:?}]", r * angle(i).cos(), r * angle(i).sin()))
        .collect();
    let mut s = format!(
        "name = \"ring\"\nduration_s = 1.0\ndt_s = 0.01\n{extra}\n[vehicle_model]\npreset = \"odin\"\n\n\
         [formation]\njacobi = \"helmert\"\nslots_m = [{}]\n\n\
         [trajectory]\nkind = \"line\"\nstart_m = [0.0, 0.0]\nvelocity_mps = [1.0, 0.0]\n",
        slots.join(", ")
    );
    for i in 0..n {
        s.push_str(&format!(
            "\n[[vehicles]]\nid = {}\nx_m = {:?}\ny_m = {:?}\n",
            i + 1,
            r * angle(i).cos() + 0.5,
            r * angle(i).sin()
        ));
    }
    std::fs::write(path, s).unwrap();
}
