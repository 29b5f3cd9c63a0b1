//! Process plumbing of the benchmark: spawning `shoal bench-child` and `shoal run` processes
//! that are always killed and reaped ([`ChildSet`] is an RAII guard), reading a child's stdout
//! lines with a deadline, CPU pinning and CPU-time counters, and scratch directories that are
//! removed when the case ends.

use anyhow::{bail, Context, Result};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// One spawned process and where its stderr goes.
struct Member {
    name: String,
    child: Child,
    log: PathBuf,
    /// Signal for a cooperative stop before SIGKILL (SIGTERM for `shoal run`, which then
    /// removes its iceoryx2 resources); `None`: SIGKILL at once.
    soft_signal: Option<i32>,
    reaped: bool,
}

/// Processes of one benchmark case. Dropping the set kills every process that is still
/// running (a soft signal first where one is configured, SIGKILL after a grace period) and
/// reaps all of them, whatever path the case took.
#[derive(Default)]
pub struct ChildSet {
    members: Vec<Member>,
}

/// Lines a child printed on stdout, read by a thread.
pub struct Lines {
    rx: Receiver<String>,
}

impl Lines {
    /// The next line starting with `prefix` (others are skipped), within `timeout`.
    pub fn expect(&self, prefix: &str, timeout: Duration, what: &str) -> Result<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(line) => {
                    if let Some(rest) = line.strip_prefix(prefix) {
                        return Ok(rest.trim().to_owned());
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    bail!("{what}: no `{prefix}` line within {timeout:?}")
                }
                Err(RecvTimeoutError::Disconnected) => {
                    bail!("{what}: exited before printing `{prefix}`")
                }
            }
        }
    }
}

impl ChildSet {
    /// Spawns `cmd` with stdin null, stderr into `log` and stdout either discarded or, with
    /// `capture`, returned as [`Lines`].
    pub fn spawn(
        &mut self,
        name: &str,
        mut cmd: Command,
        log: &Path,
        capture: bool,
        soft_signal: Option<i32>,
    ) -> Result<Option<Lines>> {
        let err = std::fs::File::create(log)
            .with_context(|| format!("creating the log {}", log.display()))?;
        cmd.stdin(Stdio::null()).stderr(err).stdout(if capture {
            Stdio::piped()
        } else {
            Stdio::null()
        });
        let mut child = cmd.spawn().with_context(|| format!("spawning {name}"))?;
        let lines = match child.stdout.take() {
            Some(out) => {
                let (tx, rx) = std::sync::mpsc::channel();
                std::thread::spawn(move || {
                    for line in std::io::BufReader::new(out).lines() {
                        let Ok(line) = line else { break };
                        if tx.send(line).is_err() {
                            break;
                        }
                    }
                });
                Some(Lines { rx })
            }
            None => None,
        };
        self.members.push(Member {
            name: name.to_owned(),
            child,
            log: log.to_owned(),
            soft_signal,
            reaped: false,
        });
        Ok(lines)
    }

    /// Waits until every process has exited, within `timeout`; fails (naming the process and
    /// the last line of its log) if one exits with an error or the deadline passes.
    pub fn wait_all(&mut self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            let mut running = false;
            for m in &mut self.members {
                if m.reaped {
                    continue;
                }
                match m
                    .child
                    .try_wait()
                    .with_context(|| format!("waiting for {}", m.name))?
                {
                    Some(status) => {
                        m.reaped = true;
                        if !status.success() {
                            bail!(
                                "{} failed ({status}): {}",
                                m.name,
                                crate::supervise::last_line(&m.log)
                            );
                        }
                    }
                    None => running = true,
                }
            }
            if !running {
                return Ok(());
            }
            if Instant::now() > deadline {
                bail!("processes still running after {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// The last log line of a member (for error messages).
    pub fn log_tail(&self, name: &str) -> String {
        self.members
            .iter()
            .find(|m| m.name == name)
            .map(|m| crate::supervise::last_line(&m.log))
            .unwrap_or_default()
    }

    /// `e` with the last line of member `name`'s log as context (what it said before failing).
    pub fn with_log_tail(&self, name: &str, e: anyhow::Error) -> anyhow::Error {
        match self.log_tail(name) {
            tail if tail.is_empty() => e,
            tail => e.context(format!("{name}: {tail}")),
        }
    }

    fn signal_running(&self, soft: bool) {
        for m in self.members.iter().filter(|m| !m.reaped) {
            let sig = match (soft, m.soft_signal) {
                (true, Some(s)) => s,
                (true, None) => continue,
                (false, _) => libc::SIGKILL,
            };
            unsafe {
                libc::kill(m.child.id() as i32, sig);
            }
        }
    }

    fn poll_reap(&mut self) -> bool {
        let mut all = true;
        for m in self.members.iter_mut().filter(|m| !m.reaped) {
            match m.child.try_wait() {
                Ok(Some(_)) | Err(_) => m.reaped = true,
                Ok(None) => all = false,
            }
        }
        all
    }
}

impl Drop for ChildSet {
    fn drop(&mut self) {
        if self.poll_reap() {
            return;
        }
        // Processes that can clean up after themselves get a grace period.
        if self
            .members
            .iter()
            .any(|m| !m.reaped && m.soft_signal.is_some())
        {
            self.signal_running(true);
            let deadline = Instant::now() + Duration::from_secs(5);
            while !self.poll_reap() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        self.signal_running(false);
        for m in self.members.iter_mut().filter(|m| !m.reaped) {
            let _ = m.child.wait();
            m.reaped = true;
        }
    }
}

/// A command that runs the current `shoal` executable and dies with this process
/// (`PR_SET_PDEATHSIG` with `death_signal`).
pub fn self_command(death_signal: i32) -> Result<Command> {
    use std::os::unix::process::CommandExt;
    let exe = std::env::current_exe().context("locating the running shoal executable")?;
    let mut cmd = Command::new(exe);
    unsafe {
        // prctl is async-signal-safe, as pre_exec requires.
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, death_signal as libc::c_ulong);
            Ok(())
        });
    }
    Ok(cmd)
}

/// A directory removed (with its content) when dropped.
pub struct ScratchDir {
    path: PathBuf,
}

impl ScratchDir {
    /// Creates `path` afresh (removing a leftover of an interrupted run).
    pub fn new(path: PathBuf) -> Result<Self> {
        if path.exists() {
            std::fs::remove_dir_all(&path)
                .with_context(|| format!("removing the leftover {}", path.display()))?;
        }
        std::fs::create_dir_all(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self { path })
    }

    /// `DIR/name`.
    pub fn join(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// Pins the calling process (all its future threads) to one CPU.
pub fn pin_to_cpu(cpu: usize) -> Result<()> {
    shoal_ipc::sched::pin_thread(0, cpu).with_context(|| format!("sched_setaffinity to CPU {cpu}"))
}

/// User + system CPU seconds of the calling thread.
pub fn thread_cpu_s() -> f64 {
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe {
        libc::getrusage(libc::RUSAGE_THREAD, &mut ru);
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// Number of CPUs available to this process.
pub fn cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
