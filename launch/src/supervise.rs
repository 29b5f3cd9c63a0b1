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
use shoal_shared::protocol::IpcNamespace;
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
}

enum Event {
    Line(usize, String),
    /// The child's stdout closed (every line it printed has been delivered).
    Eof(usize),
    Exited(usize, std::io::Result<ExitStatus>),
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
}

impl Fleet {
    /// An empty fleet in a fresh namespace (stale leftovers of dead runs are removed first).
    pub fn new() -> Result<Self> {
        namespace::clean_stale();
        let ns = namespace::new_run()?;
        let (tx, events) = std::sync::mpsc::channel();
        Ok(Self {
            procs: Vec::new(),
            events,
            tx,
            ns,
        })
    }

    /// Spawns a child; returns its index.
    pub fn spawn(&mut self, spec: ChildSpec) -> Result<usize> {
        let log = std::fs::File::create(&spec.log)
            .with_context(|| format!("creating {}", spec.log.display()))?;
        let mut cmd = Command::new(&spec.program);
        cmd.args(&spec.args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log))
            .process_group(0);
        let cpu = spec.cpu;
        unsafe {
            cmd.pre_exec(move || {
                // Die with the launcher even if it is SIGKILLed.
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                if let Some(cpu) = cpu {
                    let mut set: libc::cpu_set_t = std::mem::zeroed();
                    libc::CPU_SET(cpu, &mut set);
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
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
        std::thread::spawn(move || {
            let status = child.wait();
            let _ = tx.send(Event::Exited(idx, status));
        });
        self.procs.push(Proc {
            spec,
            pid,
            stdin,
            ready: false,
            exit: None,
            stats: None,
            stdout_closed: false,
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
                } else {
                    tracing::debug!(child = %p.spec.role, line, "child said");
                }
            }
            Event::Eof(i) => self.procs[i].stdout_closed = true,
            Event::Exited(i, status) => {
                let p = &mut self.procs[i];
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

    /// Supervises until every child exits. `on_tick` runs between events (progress). A child
    /// failing, or a signal to `shoal`, stops the others; a second signal kills at once.
    pub fn supervise(&mut self, mut on_tick: impl FnMut()) -> Outcome {
        let mut outcome = Outcome::Completed;
        let mut stopping: Option<(Instant, u8)> = None;
        let mut last_tick = Instant::now();
        while !self.all_exited() {
            self.pump(Duration::from_millis(50));
            if last_tick.elapsed() > Duration::from_millis(200) {
                on_tick();
                last_tick = Instant::now();
            }
            if outcome == Outcome::Completed {
                if let Some(p) = self
                    .procs
                    .iter()
                    .find(|p| p.exit.is_some_and(|s| !s.success()))
                {
                    outcome = Outcome::Failed(format!(
                        "{} failed ({}): {}",
                        p.spec.role,
                        describe(p.exit),
                        last_line(&p.spec.log)
                    ));
                } else if signals_received() > 0 {
                    outcome = Outcome::Interrupted;
                }
            }
            let sigs = signals_received();
            if sigs >= 2 {
                self.kill_all(libc::SIGKILL);
                continue;
            }
            if outcome != Outcome::Completed && stopping.is_none() {
                tracing::info!("stopping every process ({})", outcome.describe());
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
    /// Every child exited 0.
    Completed,
    /// A child failed; the others were stopped.
    Failed(String),
    /// SIGINT/SIGTERM to `shoal`.
    Interrupted,
}

impl Outcome {
    fn describe(&self) -> String {
        match self {
            Outcome::Completed => "completed".into(),
            Outcome::Failed(m) => m.clone(),
            Outcome::Interrupted => "interrupted".into(),
        }
    }
}

fn describe(s: Option<ExitStatus>) -> String {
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
    /// Leave placement to the scheduler.
    None,
    /// Every child on the last CPU: wake-ups stay on one core (cheap on these VMs), the other
    /// core is left to the launcher and the rest of the machine.
    OneCpu,
    /// The coordinator on CPU 0, vehicles round-robin over all CPUs.
    Spread,
}

impl Pin {
    /// The CPU for child number `index` (0 = coordinator).
    pub fn cpu_for(self, index: usize) -> Option<usize> {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        match self {
            Pin::None => None,
            Pin::OneCpu => Some(cpus - 1),
            Pin::Spread => Some(index % cpus),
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
