//! Running a scenario as N vehicle processes plus a coordinator: spawn the real binaries (found
//! next to `shoal`), wait until every one is connected (deadline, naming who did not come up),
//! start them together, supervise them, stop them (one cooperative path: a `stop` line, then
//! SIGTERM, then SIGKILL), reap every child, and remove the run's iceoryx2 resources.
//!
//! Each child is in its own process group (a terminal's Ctrl-C reaches only `shoal`, which
//! stops the children in order) and dies with the launcher (`PR_SET_PDEATHSIG`, and end of
//! file on its stdin).

use crate::namespace;
use anyhow::{bail, Context, Result};
use shoal_ipc::protocol::{GateBell, IpcNamespace};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{ChildStdin, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

static SIGNALS: AtomicUsize = AtomicUsize::new(0);

extern "C" fn on_signal(_: libc::c_int) {
    SIGNALS.fetch_add(1, Ordering::SeqCst);
}

/// Counts SIGINT/SIGTERM from now on (first: stop cooperatively; second: abort at once).
pub fn install_signal_handlers() {
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

/// Signals received so far.
pub fn signals_received() -> usize {
    SIGNALS.load(Ordering::SeqCst)
}

/// Grace after the `stop` line before SIGTERM.
pub const STOP_GRACE: Duration = Duration::from_millis(700);
/// Grace after SIGTERM before SIGKILL.
pub const TERM_GRACE: Duration = Duration::from_millis(500);

/// What a child process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The coordinator.
    Coordinator,
    /// Vehicle with this id.
    Vehicle(u32),
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Role::Coordinator => write!(f, "coordinator"),
            Role::Vehicle(id) => write!(f, "vehicle {id}"),
        }
    }
}

/// How to start one child.
#[derive(Debug, Clone)]
pub struct ChildSpec {
    /// Its role.
    pub role: Role,
    /// Program.
    pub program: PathBuf,
    /// Arguments.
    pub args: Vec<String>,
    /// Where its stderr goes.
    pub log: PathBuf,
    /// CPU to pin it to (None: the scheduler decides).
    pub cpu: Option<usize>,
    /// Environment variables for it.
    pub env: Vec<(String, String)>,
}

enum Event {
    Line(usize, String),
    /// The child's stdout closed (every line it printed has been delivered).
    Eof(usize),
    Exited(usize, std::io::Result<ExitStatus>, u64),
}

/// One supervised child.
pub struct Proc {
    /// Its spec.
    pub spec: ChildSpec,
    /// Its pid.
    pub pid: i32,
    stdin: Option<ChildStdin>,
    /// Set once it printed `ready`.
    pub ready: bool,
    /// Set once reaped.
    pub exit: Option<ExitStatus>,
    /// The JSON of its `stats` line.
    pub stats: Option<serde_json::Value>,
    /// Its stdout has closed.
    stdout_closed: bool,
    /// It was sent `start`.
    started: bool,
    /// CLOCK_MONOTONIC when it was reaped, ns.
    exit_ns: u64,
    /// Lines it printed that the supervisor acts on (`at T`, `event {json}`).
    inbox: Vec<String>,
}

/// A set of running children and the run's namespace. Dropping it kills and reaps whatever is
/// still running and removes the namespace's files: no child and no `/dev/shm` entry outlives
/// a run, whatever path it took.
pub struct Fleet {
    /// The children, in spawn order.
    pub procs: Vec<Proc>,
    events: Receiver<Event>,
    tx: Sender<Event>,
    /// The run's iceoryx2 namespace.
    pub ns: IpcNamespace,
    /// The `start` line, for children started later (restarts).
    t0_line: Option<String>,
    /// Rung the instant any child exits: lockstep waiters check liveness at once.
    bell: std::sync::Arc<GateBell>,
}

impl Fleet {
    /// An empty fleet in a fresh namespace (stale leftovers of dead runs are removed first).
    pub fn new() -> Result<Self> {
        namespace::clean_stale();
        let ns = namespace::new_run()?;
        let bell = GateBell::open(&ns).context("mapping the run's lockstep gate")?;
        let (tx, events) = std::sync::mpsc::channel();
        Ok(Self {
            procs: Vec::new(),
            events,
            tx,
            ns,
            t0_line: None,
            bell: std::sync::Arc::new(bell),
        })
    }

    /// Spawns a child; returns its index.
    pub fn spawn(&mut self, spec: ChildSpec) -> Result<usize> {
        let log = std::fs::File::create(&spec.log)
            .with_context(|| format!("creating {}", spec.log.display()))?;
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args)
            .envs(spec.env.iter().map(|(k, v)| (k.as_str(), v.as_str())))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log))
            .process_group(0);
        // The fleet starts unpinned and is placed at `start` (`broadcast`): start-up is CPU
        // work (exec, scenario, iceoryx2 node and ports) that one CPU did at half the pace
        // (N = 256: 257 processes took 8 s pinned, 4 s unpinned). Later starts (restarts)
        // are placed at once.
        let cpu = if self.t0_line.is_some() {
            spec.cpu
        } else {
            None
        };
        unsafe {
            cmd.pre_exec(move || {
                // Die with the launcher even if it is SIGKILLed.
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                if let Some(cpu) = cpu {
                    let _ = shoal_ipc::sched::pin_thread(0, cpu);
                }
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("{}: cannot start {}", spec.role, spec.program.display()))?;
        let idx = self.procs.len();
        let stdout = child.stdout.take().context("child stdout")?;
        let stdin = child.stdin.take();
        let pid = child.id() as i32;
        let tx = self.tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(Event::Line(idx, line)).is_err() {
                    break;
                }
            }
            let _ = tx.send(Event::Eof(idx));
        });
        let tx = self.tx.clone();
        let bell = self.bell.clone();
        std::thread::spawn(move || {
            let status = child.wait();
            // First, before anything else: the peers waiting for this child learn of it now.
            bell.ring();
            let _ = tx.send(Event::Exited(idx, status, shoal_ipc::clock::monotonic_ns()));
        });
        self.procs.push(Proc {
            spec,
            pid,
            stdin,
            ready: false,
            exit: None,
            stats: None,
            stdout_closed: false,
            started: false,
            exit_ns: 0,
            inbox: Vec::new(),
        });
        Ok(idx)
    }

    fn handle(&mut self, ev: Event) {
        match ev {
            Event::Line(i, line) => {
                let p = &mut self.procs[i];
                if line == "ready" {
                    p.ready = true;
                } else if let Some(json) = line.strip_prefix("stats ") {
                    p.stats = serde_json::from_str(json).ok();
                } else if line.starts_with("at ") || line.starts_with("event ") {
                    p.inbox.push(line);
                } else {
                    tracing::debug!(child = %p.spec.role, line, "child said");
                }
            }
            Event::Eof(i) => self.procs[i].stdout_closed = true,
            Event::Exited(i, status, ns) => {
                let p = &mut self.procs[i];
                p.exit_ns = ns;
                p.exit =
                    Some(status.unwrap_or_else(|_| {
                        std::os::unix::process::ExitStatusExt::from_raw(255 << 8)
                    }));
                p.stdin = None;
            }
        }
    }

    /// Waits for the next event (or `timeout`) and applies it; true if one arrived.
    fn pump(&mut self, timeout: Duration) -> bool {
        match self.events.recv_timeout(timeout) {
            Ok(ev) => {
                self.handle(ev);
                true
            }
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => false,
        }
    }

    /// Waits until every child printed `ready`, failing with the names of those that did not
    /// (and why, when one exited).
    pub fn wait_ready(&mut self, deadline: Duration) -> Result<()> {
        let start = Instant::now();
        loop {
            if let Some(p) = self.procs.iter().find(|p| p.exit.is_some() && !p.ready) {
                bail!(
                    "{} exited ({}) before connecting: {}",
                    p.spec.role,
                    describe(p.exit),
                    last_line(&p.spec.log)
                );
            }
            if self.procs.iter().all(|p| p.ready) {
                return Ok(());
            }
            if signals_received() > 0 {
                bail!(crate::Interrupted);
            }
            if start.elapsed() > deadline {
                let missing: Vec<String> = self
                    .procs
                    .iter()
                    .filter(|p| !p.ready)
                    .map(|p| p.spec.role.to_string())
                    .collect();
                bail!("not connected within {deadline:?}: {}", missing.join(", "));
            }
            self.pump(Duration::from_millis(50));
        }
    }

    /// Sends a control line to every running child.
    pub fn broadcast(&mut self, line: &str) {
        if let Some(t0) = line.strip_prefix("start ") {
            for p in self.procs.iter_mut() {
                p.started = true;
                if let (Some(cpu), None) = (p.spec.cpu, p.exit) {
                    pin_process(p.pid, cpu);
                }
            }
            self.t0_line = Some(format!("start {t0}"));
        }
        for p in self.procs.iter_mut().filter(|p| p.exit.is_none()) {
            if let Some(stdin) = p.stdin.as_mut() {
                if writeln!(stdin, "{line}")
                    .and_then(|_| stdin.flush())
                    .is_err()
                {
                    p.stdin = None;
                }
            }
        }
    }

    /// Sends `line` to one child.
    pub fn send(&mut self, idx: usize, line: &str) {
        if let Some(stdin) = self.procs[idx].stdin.as_mut() {
            let _ = writeln!(stdin, "{line}").and_then(|_| stdin.flush());
        }
    }

    /// True once every child has been reaped and all it printed has been read.
    pub fn all_exited(&self) -> bool {
        self.procs
            .iter()
            .all(|p| p.exit.is_some() && p.stdout_closed)
    }

    /// Supervises until every child exits and no restart is pending. Faults are injected when
    /// the coordinator reports their simulated time; children that die are restarted as the
    /// policy says; every fault, detection, reconfiguration, rejoin, restart and safe-mode
    /// change is recorded in `log`. A signal to `shoal` stops everything (one cooperative path:
    /// `stop`, then SIGTERM, then SIGKILL); a second signal kills at once.
    pub fn supervise(
        &mut self,
        plan: &mut Plan,
        log: &mut EventLog,
        mut on_tick: impl FnMut(),
    ) -> Outcome {
        let mut outcome = Outcome::Completed;
        let mut stopping: Option<(Instant, u8)> = None;
        let mut last_tick = Instant::now();
        let mut seen_exit = vec![false; self.procs.len()];
        loop {
            let restarts_pending = stopping.is_none() && !plan.pending.is_empty();
            if self.all_exited() && !restarts_pending {
                break;
            }
            self.pump(Duration::from_millis(20));
            while let Ok(ev) = self.events.try_recv() {
                self.handle(ev);
            }
            if last_tick.elapsed() > Duration::from_millis(200) {
                on_tick();
                last_tick = Instant::now();
            }
            // Late starters (restarted children) get the run's start line once connected.
            if let Some(start) = self.t0_line.clone() {
                let late: Vec<usize> = (0..self.procs.len())
                    .filter(|&i| self.procs[i].ready && !self.procs[i].started)
                    .collect();
                for i in late {
                    self.procs[i].started = true;
                    self.send(i, &start);
                }
            }
            // What the children said.
            for i in 0..self.procs.len() {
                let lines = std::mem::take(&mut self.procs[i].inbox);
                for line in lines {
                    if let Some(t) = line
                        .strip_prefix("at ")
                        .and_then(|t| t.trim().parse::<f64>().ok())
                    {
                        log.t_sim_s = log.t_sim_s.max(t);
                        if stopping.is_none() {
                            self.inject_due(t, plan, log);
                        }
                        self.send(i, "go");
                    } else if let Some(json) = line.strip_prefix("event ") {
                        if let Ok(v) = serde_json::from_str::<serde_json::Value>(json) {
                            log.record_child(v, &self.procs[i].spec.role);
                        }
                    }
                }
            }
            // Exits: recorded, and restarted as the policy says.
            seen_exit.resize(self.procs.len(), false);
            for (i, seen) in seen_exit.iter_mut().enumerate() {
                if *seen || self.procs[i].exit.is_none() {
                    continue;
                }
                *seen = true;
                let p = &self.procs[i];
                let failed = !p.exit.is_some_and(|s| s.success());
                if !failed {
                    continue;
                }
                log.record_at(
                    "process_exited",
                    Some(&p.spec.role),
                    serde_json::json!({ "status": describe(p.exit), "pid": p.pid }),
                    p.exit_ns,
                );
                if failed && stopping.is_none() {
                    plan.on_failure(p.spec.role, log);
                }
            }
            // Restarts that are due.
            if stopping.is_none() {
                let due: Vec<Role> = plan.take_due();
                for role in due {
                    self.restart(role, plan, log);
                }
            }
            if outcome == Outcome::Completed && signals_received() > 0 {
                outcome = Outcome::Interrupted;
            }
            let sigs = signals_received();
            if sigs >= 2 {
                self.kill_all(libc::SIGKILL);
                continue;
            }
            if outcome != Outcome::Completed && stopping.is_none() {
                tracing::info!("interrupted: stopping every process");
                // A stopped (SIGSTOP) child cannot read its `stop` line.
                self.kill_all(libc::SIGCONT);
                self.broadcast("stop");
                stopping = Some((Instant::now(), 0));
            }
            if let Some((since, stage)) = stopping {
                if stage == 0 && since.elapsed() > STOP_GRACE {
                    self.kill_all(libc::SIGTERM);
                    stopping = Some((Instant::now(), 1));
                } else if stage == 1 && since.elapsed() > TERM_GRACE {
                    self.kill_all(libc::SIGKILL);
                    stopping = Some((Instant::now(), 2));
                }
            }
        }
        outcome
    }

    /// The running process of a role, if any.
    pub fn current(&self, role: Role) -> Option<usize> {
        (0..self.procs.len())
            .rev()
            .find(|&i| self.procs[i].spec.role == role && self.procs[i].exit.is_none())
    }

    fn inject_due(&mut self, t: f64, plan: &mut Plan, log: &mut EventLog) {
        use shoal_core::faults::{Action, Target};
        while plan.faults.first().is_some_and(|f| f.t_s <= t + 1e-9) {
            let f = plan.faults.remove(0);
            let role = match f.target {
                Target::Coordinator => Role::Coordinator,
                Target::Vehicle(id) => Role::Vehicle(id),
            };
            let (what, sig) = match f.action {
                Action::Kill => ("kill", Some(libc::SIGKILL)),
                Action::Stop => ("stop", Some(libc::SIGSTOP)),
                Action::Continue => ("continue", Some(libc::SIGCONT)),
                Action::Restart => ("restart", None),
            };
            log.t_sim_s = log.t_sim_s.max(f.t_s);
            match (sig, self.current(role)) {
                (Some(sig), Some(i)) => {
                    log.record("fault_injected", Some(&role), serde_json::json!({ "action": what, "t_s": f.t_s, "pid": self.procs[i].pid }));
                    self.kill(i, sig);
                }
                (None, None) => {
                    log.record("fault_injected", Some(&role), serde_json::json!({ "action": what, "t_s": f.t_s }));
                    self.restart(role, plan, log);
                }
                (None, Some(_)) => log.record("fault_skipped", Some(&role), serde_json::json!({ "action": what, "t_s": f.t_s, "detail": "already running" })),
                (Some(_), None) => log.record("fault_skipped", Some(&role), serde_json::json!({ "action": what, "t_s": f.t_s, "detail": "not running" })),
            }
        }
    }

    fn restart(&mut self, role: Role, plan: &mut Plan, log: &mut EventLog) {
        let incarnation = plan.next_incarnation(role);
        let remaining: Vec<f64> = plan.faults.iter().map(|f| f.t_s).collect();
        let spec = (plan.make_spec)(role, incarnation, &remaining);
        match self.spawn(spec) {
            Ok(i) => log.record(
                "restarted",
                Some(&role),
                serde_json::json!({ "incarnation": incarnation, "pid": self.procs[i].pid }),
            ),
            Err(e) => log.record(
                "restart_failed",
                Some(&role),
                serde_json::json!({ "detail": format!("{e:#}") }),
            ),
        }
    }

    /// Sends `sig` to every child not yet reaped.
    pub fn kill_all(&self, sig: i32) {
        for p in self.procs.iter().filter(|p| p.exit.is_none()) {
            unsafe {
                libc::kill(p.pid, sig);
            }
        }
    }

    /// Sends `sig` to child `idx` if it is still running.
    pub fn kill(&self, idx: usize, sig: i32) {
        if self.procs[idx].exit.is_none() {
            unsafe {
                libc::kill(self.procs[idx].pid, sig);
            }
        }
    }

    /// Kills whatever runs, reaps everything (bounded wait).
    pub fn reap_all(&mut self) {
        if self.all_exited() {
            return;
        }
        self.kill_all(libc::SIGKILL);
        let deadline = Instant::now() + Duration::from_secs(5);
        while !self.all_exited() && Instant::now() < deadline {
            self.pump(Duration::from_millis(50));
        }
    }
}

impl Drop for Fleet {
    fn drop(&mut self) {
        self.reap_all();
        namespace::remove(&self.ns);
    }
}

/// How a supervised run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Every child exited on its own (crashes and kills are faults, handled and recorded;
    /// whether the coordinator finished is for the caller to judge).
    Completed,
    /// SIGINT/SIGTERM to `shoal`.
    Interrupted,
}

/// A child's exit status in words.
pub fn describe(s: Option<ExitStatus>) -> String {
    use std::os::unix::process::ExitStatusExt;
    match s {
        None => "running".into(),
        Some(s) => match (s.code(), s.signal()) {
            (Some(c), _) => format!("exit code {c}"),
            (None, Some(sig)) => format!("killed by signal {sig}"),
            _ => "unknown status".into(),
        },
    }
}

/// The last non-empty line of a log file (for error messages).
pub fn last_line(path: &Path) -> String {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_owned)
        })
        .unwrap_or_else(|| format!("(nothing in {})", path.display()))
}

/// Where the child binaries are: `dir` if given, else next to the running `shoal`.
pub fn binary(dir: Option<&Path>, name: &str) -> Result<PathBuf> {
    let dir = match dir {
        Some(d) => d.to_owned(),
        None => std::env::current_exe()
            .context("locating shoal")?
            .parent()
            .context("shoal's directory")?
            .to_owned(),
    };
    let p = dir.join(name);
    if !p.is_file() {
        bail!(
            "{} not found (built with `cargo build --release --workspace`?)",
            p.display()
        );
    }
    Ok(p)
}

/// CPU placement of a run's processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pin {
    /// The measured best for the mode: `one-cpu` for lockstep (a tick is a chain of wake-ups,
    /// and a same-CPU wake-up costs a few us against ~50 us across vCPUs on these guests),
    /// `none` for realtime (vehicles due at the same instant run on both CPUs at once).
    Auto,
    /// Leave placement to the scheduler.
    None,
    /// Every child on the last CPU: wake-ups stay on one core (cheap on these VMs), the other
    /// core is left to the launcher and the rest of the machine.
    OneCpu,
    /// The coordinator on CPU 0, vehicles round-robin over all CPUs.
    Spread,
}

impl Pin {
    /// The `--pin` spelling.
    pub fn name(self) -> &'static str {
        match self {
            Pin::Auto => "auto",
            Pin::None => "none",
            Pin::OneCpu => "one-cpu",
            Pin::Spread => "spread",
        }
    }

    /// `Auto` made concrete for a run in `realtime` (true) or lockstep (false) timing.
    pub fn resolve(self, realtime: bool) -> Pin {
        match (self, realtime) {
            (Pin::Auto, false) => Pin::OneCpu,
            (Pin::Auto, true) => Pin::None,
            (pin, _) => pin,
        }
    }

    /// The CPU for child number `index` (0 = coordinator); `Auto` is placed as for lockstep
    /// (resolve it first).
    pub fn cpu_for(self, index: usize) -> Option<usize> {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        match self.resolve(false) {
            Pin::Auto | Pin::None => None,
            Pin::OneCpu => Some(cpus - 1),
            Pin::Spread => Some(index % cpus),
        }
    }
}

/// Pins every thread of process `pid` to `cpu` (best effort: a thread that has just exited is
/// skipped, and a refused placement only costs speed).
fn pin_process(pid: i32, cpu: usize) {
    let tids: Vec<i32> = std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|dir| {
            dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
                .collect()
        })
        .unwrap_or_else(|_| vec![pid]);
    for tid in tids {
        if let Err(e) = shoal_ipc::sched::pin_thread(tid, cpu) {
            tracing::debug!(pid, tid, cpu, "sched_setaffinity refused: {e}");
        }
    }
}

/// User + system CPU seconds of all reaped children of this process so far.
pub fn children_cpu_s() -> f64 {
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe {
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut ru);
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// When to restart a role's process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never.
    Never,
    /// When it exits unsuccessfully (crash, signal), up to `--max-restarts` times with
    /// exponential backoff.
    OnFailure,
}

/// Restart settings of one role.
#[derive(Debug, Clone, Copy)]
pub struct Restart {
    /// The policy.
    pub policy: RestartPolicy,
    /// At most this many restarts per process (vehicle id, or the coordinator).
    pub max: u32,
    /// First backoff; doubled at each restart of the same process.
    pub backoff: Duration,
}

/// Builds the spec of a role's process: (role, incarnation, remaining fault times).
pub type SpecFactory<'a> = Box<dyn Fn(Role, u32, &[f64]) -> ChildSpec + 'a>;

/// Faults still to inject, restart policies, and how to build a child of a role.
pub struct Plan<'a> {
    /// Faults, in time order.
    pub faults: Vec<shoal_core::faults::Fault>,
    /// Vehicles' restart settings.
    pub vehicles: Restart,
    /// The coordinator's restart settings.
    pub coordinator: Restart,
    /// Builds the spec of a role's process: (role, incarnation, remaining fault times).
    pub make_spec: SpecFactory<'a>,
    incarnations: std::collections::HashMap<String, u32>,
    restarts: std::collections::HashMap<String, u32>,
    pending: Vec<(Instant, Role)>,
}

impl<'a> Plan<'a> {
    /// A plan.
    pub fn new(
        faults: Vec<shoal_core::faults::Fault>,
        vehicles: Restart,
        coordinator: Restart,
        make_spec: SpecFactory<'a>,
    ) -> Self {
        Self {
            faults,
            vehicles,
            coordinator,
            make_spec,
            incarnations: Default::default(),
            restarts: Default::default(),
            pending: Vec::new(),
        }
    }

    fn next_incarnation(&mut self, role: Role) -> u32 {
        let n = self.incarnations.entry(role.to_string()).or_insert(0);
        *n += 1;
        *n
    }

    fn on_failure(&mut self, role: Role, log: &mut EventLog) {
        let r = if role == Role::Coordinator {
            self.coordinator
        } else {
            self.vehicles
        };
        if r.policy == RestartPolicy::Never || self.pending.iter().any(|(_, p)| *p == role) {
            return;
        }
        let done = self.restarts.entry(role.to_string()).or_insert(0);
        if *done >= r.max {
            log.record(
                "restart_limit",
                Some(&role),
                serde_json::json!({ "restarts": *done }),
            );
            return;
        }
        let backoff = r.backoff * 2u32.saturating_pow(*done);
        *done += 1;
        self.pending.push((Instant::now() + backoff, role));
    }

    fn take_due(&mut self) -> Vec<Role> {
        let now = Instant::now();
        let (due, later): (Vec<_>, Vec<_>) = self.pending.drain(..).partition(|(t, _)| *t <= now);
        self.pending = later;
        due.into_iter().map(|(_, r)| r).collect()
    }
}

/// The run's event log (`events.jsonl`): every entry has `kind`, `t_sim_s`, `wall_s` (since the
/// start of the run), and where it applies `process`/`vehicle_id`; detections carry
/// `detection_latency_ms` from the matching injection (or the exit the launcher saw, for a
/// process killed from outside).
pub struct EventLog {
    /// Entries in order.
    pub entries: Vec<serde_json::Value>,
    /// CLOCK_MONOTONIC of the run's start, ns.
    pub t0_ns: u64,
    /// Latest simulated time known to the launcher, s.
    pub t_sim_s: f64,
}

impl EventLog {
    /// An empty log for a run started at `t0_ns`.
    pub fn new(t0_ns: u64) -> Self {
        Self {
            entries: Vec::new(),
            t0_ns,
            t_sim_s: 0.0,
        }
    }

    fn push(&mut self, mut v: serde_json::Value, wall_ns: u64) {
        if let Some(o) = v.as_object_mut() {
            o.insert("wall_ns".into(), wall_ns.into());
            o.insert(
                "wall_s".into(),
                ((wall_ns.saturating_sub(self.t0_ns)) as f64 / 1e9).into(),
            );
            if !o.contains_key("t_sim_s") {
                let t = o
                    .get("t_s")
                    .and_then(serde_json::Value::as_f64)
                    .unwrap_or(self.t_sim_s);
                o.insert("t_sim_s".into(), t.into());
            }
            if !o.contains_key("t_s") {
                let t = o["t_sim_s"].clone();
                o.insert("t_s".into(), t);
            }
        }
        tracing::debug!(event = %v, "event");
        self.entries.push(v);
    }

    /// Records a launcher-side event happening now.
    pub fn record(&mut self, kind: &str, role: Option<&Role>, detail: serde_json::Value) {
        self.record_at(kind, role, detail, shoal_ipc::clock::monotonic_ns());
    }

    /// Records a launcher-side event that happened at CLOCK_MONOTONIC `now` ns.
    pub fn record_at(
        &mut self,
        kind: &str,
        role: Option<&Role>,
        detail: serde_json::Value,
        now: u64,
    ) {
        let mut v = serde_json::json!({ "kind": kind, "source": "launcher" });
        if let (Some(o), Some(d)) = (v.as_object_mut(), detail.as_object()) {
            o.extend(d.clone());
        }
        if let (Some(r), Some(o)) = (role, v.as_object_mut()) {
            o.insert("process".into(), r.to_string().into());
            if let Role::Vehicle(id) = r {
                o.insert("vehicle_id".into(), (*id).into());
            }
        }
        self.push(v, now);
    }

    /// Records an event a child reported (it carries its own `wall_ns`).
    pub fn record_child(&mut self, mut v: serde_json::Value, from: &Role) {
        let wall_ns = v
            .get("wall_ns")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or_else(shoal_ipc::clock::monotonic_ns);
        if let Some(o) = v.as_object_mut() {
            o.insert("reported_by".into(), from.to_string().into());
        }
        self.push(v, wall_ns);
    }

    /// The process an entry is about: a detection names the lost process (a vehicle's
    /// safe-mode switch-on is about the coordinator).
    fn subject(e: &serde_json::Value) -> Option<String> {
        if e["kind"] == "safe_mode" {
            return Some(Role::Coordinator.to_string());
        }
        if let Some(p) = e.get("process").and_then(serde_json::Value::as_str) {
            return Some(p.to_owned());
        }
        e["vehicle_id"]
            .as_u64()
            .map(|id| Role::Vehicle(id as u32).to_string())
    }

    /// Orders the log by time and adds detection latencies. Each `fault_detected` and each
    /// `safe_mode` switch-on gets `detection_latency_ms`: for a death, from the process's exit
    /// as the launcher's `wait` saw it (up to 5 ms after the detection is accepted: both wake
    /// on the same kernel event); for a hang, from the SIGSTOP. `since_fault_ms` is measured
    /// from the injection itself (the kill or stop) when the launcher injected it.
    pub fn finish(&mut self) {
        let ns = |e: &serde_json::Value| e["wall_ns"].as_u64().unwrap_or(0);
        self.entries.sort_by_key(ns);
        let mut injected: std::collections::HashMap<String, u64> = Default::default();
        let mut latencies: Vec<(usize, Option<u64>, Option<u64>)> = Vec::new();
        for (i, e) in self.entries.iter().enumerate() {
            let (Some(who), t) = (Self::subject(e), ns(e)) else {
                continue;
            };
            let kind = e["kind"].as_str().unwrap_or("");
            if kind == "fault_injected" && (e["action"] == "kill" || e["action"] == "stop") {
                injected.insert(who, t);
            } else if kind == "fault_detected" || (kind == "safe_mode" && e["on"] == true) {
                let exit = self
                    .entries
                    .iter()
                    .filter(|x| {
                        x["kind"] == "process_exited"
                            && Self::subject(x).as_deref() == Some(who.as_str())
                    })
                    .map(ns)
                    .filter(|&x| {
                        x <= t + 5_000_000 && injected.get(&who).is_none_or(|&inj| x >= inj)
                    })
                    .max();
                let inj = injected.get(&who).copied();
                let death = e["cause"] == "exited" || kind == "safe_mode";
                let reference = if death { exit.or(inj) } else { inj };
                latencies.push((i, reference, inj));
                if kind == "fault_detected" {
                    injected.remove(&who);
                }
            }
        }
        for (i, reference, inj) in latencies {
            let t = ns(&self.entries[i]);
            if let Some(o) = self.entries[i].as_object_mut() {
                if let Some(r) = reference {
                    o.insert(
                        "detection_latency_ms".into(),
                        (t.saturating_sub(r) as f64 / 1e6).into(),
                    );
                }
                if let Some(r) = inj {
                    o.insert(
                        "since_fault_ms".into(),
                        (t.saturating_sub(r) as f64 / 1e6).into(),
                    );
                }
            }
        }
    }
}
