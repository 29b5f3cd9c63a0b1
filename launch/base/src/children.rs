//! [`ChildSet`]: the launcher's one way to run child processes, for a run's fleet and for the
//! benchmark's helpers alike. Every child's stderr goes to its log file; its stdout lines
//! (when captured) and its exit arrive as [`News`] on one channel; it is signalled through a
//! pidfd opened at spawn (never a recycled pid); it dies with the launcher
//! (`PR_SET_PDEATHSIG`); and dropping the set stops every child still running — a soft
//! signal first where one is given, SIGKILL after a grace period — and reaps it, whatever path
//! the caller took.

use anyhow::{bail, Context, Result};
use shoal_ipc::pidfd::Pidfd;
use shoal_ipc::process::Signal;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long a child given a soft signal on drop has to exit before SIGKILL.
const SOFT_STOP_GRACE: Duration = Duration::from_secs(5);
/// How long dropping a set waits for its killed children to be reaped.
const REAP_GRACE: Duration = Duration::from_secs(5);

/// How to start one child.
#[derive(Debug, Clone)]
pub struct Spawn {
    /// Its name in messages ("vehicle 3", "coordinator", "shoal run").
    pub name: String,
    /// Where its stderr goes.
    pub log: PathBuf,
    /// Give it a stdin pipe (else /dev/null).
    pub stdin: bool,
    /// Deliver its stdout lines as [`News::Line`] (else /dev/null).
    pub stdout_lines: bool,
    /// Signal for a cooperative stop when the set is dropped (SIGTERM for `shoal run`, which
    /// then removes its iceoryx2 resources); `None`: SIGKILL at once.
    pub soft_stop: Option<Signal>,
    /// In a process group of its own (a terminal's Ctrl-C then reaches only the launcher).
    pub own_group: bool,
    /// Pin it to this CPU from its start.
    pub cpu: Option<usize>,
    /// The signal it gets when the launcher dies (`PR_SET_PDEATHSIG`): SIGKILL, or SIGTERM for
    /// a child that cleans up after itself (`shoal run` removes its namespace).
    pub death_signal: Signal,
}

impl Spawn {
    /// A child named `name` logging to `log`: no stdin, no captured stdout, SIGKILL on drop,
    /// in the launcher's process group, unpinned, killed if the launcher dies.
    pub fn new(name: impl Into<String>, log: impl Into<PathBuf>) -> Self {
        Self {
            name: name.into(),
            log: log.into(),
            stdin: false,
            stdout_lines: false,
            soft_stop: None,
            own_group: false,
            cpu: None,
            death_signal: Signal::KILL,
        }
    }
}

/// What the children's reader and waiter threads report.
#[derive(Debug)]
pub enum News {
    /// Child `idx` printed a line.
    Line(usize, String),
    /// Child `idx`'s stdout closed (every line it printed has been delivered).
    Eof(usize),
    /// Child `idx` exited (its status is in the set).
    Exited(usize),
}

/// The channel's raw messages (an exit carries its status and instant).
enum Raw {
    Line(usize, String),
    Eof(usize),
    Exited(usize, std::io::Result<ExitStatus>, u64),
}

struct Member {
    name: String,
    log: PathBuf,
    pid: i32,
    pidfd: Option<Pidfd>,
    stdin: Option<ChildStdin>,
    soft_stop: Option<Signal>,
    exit: Option<ExitStatus>,
    exit_ns: u64,
    stdout_open: bool,
}

/// Stack of a child's reader and waiter threads: they read lines and wait, and two per child
/// at N = 4096 made 8192 threads (2 MiB each by default, virtual but each its own mapping).
const WATCH_STACK_BYTES: usize = 64 << 10;

fn spawn_small(f: impl FnOnce() + Send + 'static) -> std::io::Result<()> {
    std::thread::Builder::new()
        .stack_size(WATCH_STACK_BYTES)
        .spawn(f)
        .map(drop)
}

/// A set of running children (see the module doc).
pub struct ChildSet {
    members: Vec<Member>,
    rx: Receiver<Raw>,
    tx: Sender<Raw>,
    /// Called by a child's waiter thread the instant it has exited, before anything else.
    on_exit: Option<Arc<dyn Fn() + Send + Sync>>,
}

impl Default for ChildSet {
    fn default() -> Self {
        Self::new()
    }
}

impl ChildSet {
    /// An empty set.
    pub fn new() -> Self {
        let (tx, rx) = std::sync::mpsc::channel();
        Self {
            members: Vec::new(),
            rx,
            tx,
            on_exit: None,
        }
    }

    /// An empty set whose children's exits call `hook` at once (from their waiter threads).
    pub fn with_exit_hook(hook: Arc<dyn Fn() + Send + Sync>) -> Self {
        let mut set = Self::new();
        set.on_exit = Some(hook);
        set
    }

    /// Spawns `cmd` as `how` says; returns its index.
    pub fn spawn(&mut self, mut cmd: Command, how: Spawn) -> Result<usize> {
        let err = std::fs::File::create(&how.log)
            .with_context(|| format!("creating the log {}", how.log.display()))?;
        let piped = |yes| if yes { Stdio::piped() } else { Stdio::null() };
        cmd.stdin(piped(how.stdin))
            .stdout(piped(how.stdout_lines))
            .stderr(err);
        if how.own_group {
            cmd.process_group(0);
        }
        // No `pre_exec`: with one the standard library forks this process (copying its page
        // tables, O(children already started)); without, it uses `posix_spawn`. The child asks
        // for its death signal itself (`shoal_ipc::parent`), and is placed from here.
        cmd.env(
            shoal_ipc::parent::PARENT_DEATH_ENV,
            shoal_ipc::parent::parent_death_value(how.death_signal),
        );
        let mut child = cmd
            .spawn()
            .with_context(|| format!("{}: cannot start {:?}", how.name, cmd.get_program()))?;
        if let Some(cpu) = how.cpu {
            // Before it has done anything that placement matters for (exec, start-up); a
            // refused pin costs speed only, as a refused pin of the fleet does.
            if let Err(e) = shoal_ipc::sched::pin_thread(child.id() as i32, cpu) {
                tracing::warn!(child = %how.name, cpu, error = %e, "could not pin the child");
            }
        }
        let idx = self.members.len();
        let pid = child.id() as i32;
        // Opened before the waiter thread can reap it: the pidfd names this child for good.
        let pidfd = Pidfd::open(child.id()).ok();
        let stdout = child.stdout.take();
        let stdin = child.stdin.take();
        // A child this set cannot watch is killed, not left running unseen.
        let unwatched = |e: std::io::Error, what: &str| {
            let _ = shoal_ipc::process::signal(pid, Signal::KILL);
            anyhow::Error::new(e).context(format!("{}: starting its {what} thread", how.name))
        };
        if let Some(out) = stdout {
            let tx = self.tx.clone();
            spawn_small(move || {
                for line in BufReader::new(out).lines() {
                    let Ok(line) = line else { break };
                    if tx.send(Raw::Line(idx, line)).is_err() {
                        break;
                    }
                }
                let _ = tx.send(Raw::Eof(idx));
            })
            .map_err(|e| unwatched(e, "output"))?;
        }
        let tx = self.tx.clone();
        let hook = self.on_exit.clone();
        spawn_small(move || {
            let status = child.wait();
            if let Some(hook) = hook {
                hook();
            }
            let _ = tx.send(Raw::Exited(idx, status, shoal_ipc::clock::monotonic_ns()));
        })
        .map_err(|e| unwatched(e, "waiter"))?;
        self.members.push(Member {
            name: how.name,
            log: how.log,
            pid,
            pidfd,
            stdin,
            soft_stop: how.soft_stop,
            exit: None,
            exit_ns: 0,
            stdout_open: how.stdout_lines,
        });
        Ok(idx)
    }

    /// The next news within `timeout` (None: none came), applied to the set first.
    pub fn next_news(&mut self, timeout: Duration) -> Option<News> {
        let raw = match self.rx.recv_timeout(timeout) {
            Ok(raw) => raw,
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => return None,
        };
        Some(self.apply(raw))
    }

    /// News already there, without waiting.
    pub fn try_news(&mut self) -> Option<News> {
        let raw = self.rx.try_recv().ok()?;
        Some(self.apply(raw))
    }

    fn apply(&mut self, raw: Raw) -> News {
        match raw {
            Raw::Line(i, line) => News::Line(i, line),
            Raw::Eof(i) => {
                self.members[i].stdout_open = false;
                News::Eof(i)
            }
            Raw::Exited(i, status, ns) => {
                let m = &mut self.members[i];
                m.exit_ns = ns;
                m.exit =
                    Some(status.unwrap_or_else(|_| {
                        std::os::unix::process::ExitStatusExt::from_raw(255 << 8)
                    }));
                m.stdin = None;
                m.pidfd = None;
                News::Exited(i)
            }
        }
    }

    /// Number of children spawned.
    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// True if none was spawned.
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// Child `idx`'s pid.
    pub fn pid(&self, idx: usize) -> i32 {
        self.members[idx].pid
    }

    /// Child `idx`'s exit status, once reaped.
    pub fn exit(&self, idx: usize) -> Option<ExitStatus> {
        self.members[idx].exit
    }

    /// CLOCK_MONOTONIC when child `idx` was reaped, ns (0 before).
    pub fn exit_ns(&self, idx: usize) -> u64 {
        self.members[idx].exit_ns
    }

    /// Child `idx`'s log file.
    pub fn log(&self, idx: usize) -> &Path {
        &self.members[idx].log
    }

    /// True once child `idx` was reaped and all it printed was delivered.
    pub fn done(&self, idx: usize) -> bool {
        let m = &self.members[idx];
        m.exit.is_some() && !m.stdout_open
    }

    /// True once every child is [`ChildSet::done`].
    pub fn all_done(&self) -> bool {
        (0..self.members.len()).all(|i| self.done(i))
    }

    /// Writes `line` to child `idx`'s stdin; false if it has none (or it is gone).
    pub fn send_line(&mut self, idx: usize, line: &dyn std::fmt::Display) -> bool {
        let m = &mut self.members[idx];
        let Some(stdin) = m.stdin.as_mut() else {
            return false;
        };
        if writeln!(stdin, "{line}")
            .and_then(|_| stdin.flush())
            .is_err()
        {
            m.stdin = None;
            return false;
        }
        true
    }

    /// Sends `sig` to child `idx` if it has not been reaped.
    pub fn signal(&self, idx: usize, sig: Signal) {
        if let Some(fd) = &self.members[idx].pidfd {
            let _ = fd.signal(sig);
        }
    }

    /// Sends `sig` to every child not yet reaped.
    pub fn signal_all(&self, sig: Signal) {
        for i in 0..self.members.len() {
            self.signal(i, sig);
        }
    }

    /// The last line of child `idx`'s log (for error messages).
    pub fn log_tail(&self, idx: usize) -> String {
        last_line(&self.members[idx].log)
    }

    /// `e` with the last line of child `idx`'s log as context (what it said before failing).
    pub fn with_log_tail(&self, idx: usize, e: anyhow::Error) -> anyhow::Error {
        e.context(format!(
            "{}: {}",
            self.members[idx].name,
            self.log_tail(idx)
        ))
    }

    /// The rest of the next line child `idx` prints that starts with `prefix` (others are
    /// skipped), within `timeout`.
    pub fn expect_line(&mut self, idx: usize, prefix: &str, timeout: Duration) -> Result<String> {
        let deadline = Instant::now() + timeout;
        let name = self.members[idx].name.clone();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next_news(left) {
                Some(News::Line(i, line)) if i == idx => {
                    if let Some(rest) = line.strip_prefix(prefix) {
                        return Ok(rest.trim().to_owned());
                    }
                }
                Some(News::Eof(i)) if i == idx => {
                    bail!("{name}: exited before printing `{prefix}`")
                }
                Some(_) => {}
                None => bail!("{name}: no `{prefix}` line within {timeout:?}"),
            }
        }
    }

    /// Waits until every child has exited, within `timeout`; fails (naming the child and the
    /// last line of its log) if one exits unsuccessfully or the deadline passes.
    pub fn wait_all(&mut self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(i) = (0..self.members.len())
                .find(|&i| self.members[i].exit.is_some_and(|s| !s.success()))
            {
                let m = &self.members[i];
                bail!(
                    "{} failed ({}): {}",
                    m.name,
                    describe(m.exit),
                    self.log_tail(i)
                );
            }
            if self.members.iter().all(|m| m.exit.is_some()) {
                return Ok(());
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                bail!("processes still running after {timeout:?}");
            }
            self.next_news(left);
        }
    }

    /// Kills whatever runs and reaps everything, waiting at most `grace`.
    pub fn reap_all(&mut self, grace: Duration) {
        self.signal_all(Signal::KILL);
        let deadline = Instant::now() + grace;
        while self.members.iter().any(|m| m.exit.is_none()) && Instant::now() < deadline {
            self.next_news(Duration::from_millis(50));
        }
    }
}

impl Drop for ChildSet {
    fn drop(&mut self) {
        while self.try_news().is_some() {}
        let running = |s: &Self| s.members.iter().any(|m| m.exit.is_none());
        if !running(self) {
            return;
        }
        // Children that can clean up after themselves get a grace period.
        let soft: Vec<usize> = (0..self.members.len())
            .filter(|&i| self.members[i].exit.is_none() && self.members[i].soft_stop.is_some())
            .collect();
        if !soft.is_empty() {
            for &i in &soft {
                if let Some(sig) = self.members[i].soft_stop {
                    self.signal(i, sig);
                }
            }
            let deadline = Instant::now() + SOFT_STOP_GRACE;
            while soft.iter().any(|&i| self.members[i].exit.is_none()) && Instant::now() < deadline
            {
                self.next_news(Duration::from_millis(20));
            }
        }
        self.reap_all(REAP_GRACE);
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> Command {
        let mut c = Command::new("sh");
        c.args(["-c", script]);
        c
    }

    #[test]
    fn lines_and_exits_arrive_as_news_and_a_failure_is_named_with_its_log() {
        let dir = tempfile::tempdir().unwrap();
        let mut set = ChildSet::new();
        let mut how = Spawn::new("talker", dir.path().join("talker.log"));
        how.stdout_lines = true;
        let t = set
            .spawn(sh("echo noise; echo 'result 42'; echo oops >&2"), how)
            .unwrap();
        assert_eq!(
            set.expect_line(t, "result", Duration::from_secs(10))
                .unwrap(),
            "42"
        );
        let f = set
            .spawn(
                sh("echo 'it broke' >&2; exit 3"),
                Spawn::new("breaker", dir.path().join("breaker.log")),
            )
            .unwrap();
        let e = set
            .wait_all(Duration::from_secs(10))
            .unwrap_err()
            .to_string();
        assert!(e.contains("breaker failed (exit code 3): it broke"), "{e}");
        // The failure ends the wait at once: the talker's own exit may still be on its way.
        let until = std::time::Instant::now() + Duration::from_secs(10);
        while !set.done(t) && std::time::Instant::now() < until {
            set.next_news(Duration::from_millis(50));
        }
        assert!(set.done(t) && set.exit(f).is_some());
        assert!(set.exit_ns(f) > 0);
        let e = set
            .expect_line(t, "more", Duration::from_millis(100))
            .unwrap_err();
        assert!(e.to_string().contains("no `more` line"), "{e}");
    }

    #[test]
    fn a_child_that_exits_before_its_line_is_an_error_not_a_wait() {
        let dir = tempfile::tempdir().unwrap();
        let mut set = ChildSet::new();
        let mut how = Spawn::new("quitter", dir.path().join("q.log"));
        how.stdout_lines = true;
        let q = set.spawn(sh("echo hello"), how).unwrap();
        let t = Instant::now();
        let e = set
            .expect_line(q, "ready", Duration::from_secs(30))
            .unwrap_err();
        assert!(
            e.to_string().contains("exited before printing `ready`"),
            "{e}"
        );
        assert!(t.elapsed() < Duration::from_secs(10));
    }

    #[test]
    fn dropping_a_set_stops_every_child_softly_first_then_by_force_and_reaps_it() {
        let dir = tempfile::tempdir().unwrap();
        let marker = dir.path().join("cleaned");
        let mut set = ChildSet::new();
        let mut soft = Spawn::new("polite", dir.path().join("p.log"));
        soft.soft_stop = Some(Signal::TERM);
        soft.stdout_lines = true;
        let script = format!(
            "trap 'touch {}; exit 0' TERM; echo up; while :; do sleep 0.05; done",
            marker.display()
        );
        let p = set.spawn(sh(&script), soft).unwrap();
        let stubborn = set
            .spawn(
                sh("trap '' TERM; sleep 300"),
                Spawn::new("stubborn", dir.path().join("s.log")),
            )
            .unwrap();
        set.expect_line(p, "up", Duration::from_secs(10)).unwrap();
        let pids = [set.pid(p), set.pid(stubborn)];
        let hook_runs = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        drop(set);
        assert!(marker.exists(), "the soft signal came first");
        for pid in pids {
            assert!(
                !shoal_ipc::process::is_alive(pid),
                "{pid} still exists (not reaped)"
            );
        }
        // The exit hook runs once per child, from its waiter thread.
        let runs = hook_runs.clone();
        let mut set = ChildSet::with_exit_hook(Arc::new(move || {
            runs.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        }));
        set.spawn(sh("exit 0"), Spawn::new("quick", dir.path().join("k.log")))
            .unwrap();
        set.wait_all(Duration::from_secs(10)).unwrap();
        assert_eq!(hook_runs.load(std::sync::atomic::Ordering::SeqCst), 1);
    }

    #[test]
    fn a_line_sent_reaches_the_childs_stdin_and_a_reaped_child_is_never_signalled() {
        let dir = tempfile::tempdir().unwrap();
        let mut set = ChildSet::new();
        let mut how = Spawn::new("echo", dir.path().join("e.log"));
        how.stdin = true;
        how.stdout_lines = true;
        let e = set.spawn(sh("read x; echo \"got $x\""), how).unwrap();
        assert!(set.send_line(e, &"start 7"));
        assert_eq!(
            set.expect_line(e, "got", Duration::from_secs(10)).unwrap(),
            "start 7"
        );
        set.wait_all(Duration::from_secs(10)).unwrap();
        assert!(!set.send_line(e, &"late"), "no stdin after its exit");
        // Its pidfd is closed once reaped: a signal now goes nowhere (no recycled pid).
        set.signal(e, Signal::KILL);
    }

    #[test]
    fn an_exit_status_is_said_in_words_and_a_log_by_its_last_line() {
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(describe(None), "running");
        assert_eq!(describe(Some(ExitStatus::from_raw(2 << 8))), "exit code 2");
        assert_eq!(
            describe(Some(ExitStatus::from_raw(9))),
            "killed by signal 9"
        );
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("x.log");
        std::fs::write(&log, "first\nerror: the last one\n\n  \n").unwrap();
        assert_eq!(last_line(&log), "error: the last one");
        assert!(last_line(&dir.path().join("none.log")).contains("nothing in"));
    }
}
