//! Process plumbing shared by the vehicle and coordinator shells (no math here): the
//! launcher's control channel and the clock.
//!
//! The launcher talks to each child over its stdin, one line at a time: `start <t0_ns>` (the
//! CLOCK_MONOTONIC instant at which simulated time 0 begins, shared by every process on the
//! machine) and `stop`. End of file on stdin means the launcher is gone, which is treated as
//! `stop`, so a killed launcher never leaves orphans. SIGTERM and SIGINT also request a stop.
//! The child answers on stdout: `ready` once its ports are open, `stats {json}` at the end.

use std::io::{BufRead, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::Duration;

static STOP: AtomicBool = AtomicBool::new(false);

/// Timing mode of a run (see `shoal run --help`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Timing {
    /// Tick by tick: vehicles and coordinator exchange every step; deterministic.
    Lockstep,
    /// Every process on its own wall-clock timer, using the latest samples.
    Realtime,
}

/// The arguments every child process (vehicle or coordinator) takes from `shoal run`.
#[derive(Debug, Clone, clap::Args)]
pub struct ChildArgs {
    /// Scenario file.
    #[arg(long)]
    pub scenario: std::path::PathBuf,
    /// iceoryx2 prefix of the run.
    #[arg(long)]
    pub prefix: String,
    /// iceoryx2 root directory of the run.
    #[arg(long)]
    pub root: String,
    /// File for this process's rows (trajectory or formation).
    #[arg(long)]
    pub rows: std::path::PathBuf,
    /// Timing mode.
    #[arg(long, value_enum, default_value_t = Timing::Lockstep)]
    pub timing: Timing,
    /// Realtime: simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub time_scale: f64,
    /// Restart count of this process (0 for the first start).
    #[arg(long, default_value_t = 0)]
    pub incarnation: u32,
    /// Log JSON lines on stderr.
    #[arg(long)]
    pub log_json: bool,
}

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// The launcher's control channel as seen by a child process.
pub struct Control {
    start: Receiver<u64>,
    go: Receiver<()>,
}

/// Why waiting for `start` ended without one.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// A stop arrived (or the launcher went away) first.
    #[error("stopped before the run started")]
    Stopped,
    /// No start within the deadline.
    #[error("no start from the launcher within {0:?}")]
    Timeout(Duration),
}

impl Control {
    /// Installs the SIGTERM/SIGINT handlers and starts reading stdin.
    pub fn from_stdin() -> Self {
        unsafe {
            libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
            libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        }
        let (tx, rx) = std::sync::mpsc::channel();
        let (go_tx, go_rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let stdin = std::io::stdin();
            for line in stdin.lock().lines() {
                let Ok(line) = line else { break };
                let mut words = line.split_whitespace();
                match (
                    words.next(),
                    words.next().and_then(|w| w.parse::<u64>().ok()),
                ) {
                    (Some("start"), Some(t0)) => {
                        let _ = tx.send(t0);
                    }
                    (Some("stop"), _) => break,
                    (Some("go"), _) => {
                        let _ = go_tx.send(());
                    }
                    _ => tracing::warn!(line, "unknown control line"),
                }
            }
            STOP.store(true, Ordering::SeqCst);
        });
        Self {
            start: rx,
            go: go_rx,
        }
    }

    /// Blocks until the launcher answers `go` (after acting on an `at` report), a stop, or
    /// the timeout. True if `go` came.
    pub fn wait_go(&self, timeout: Duration) -> bool {
        let deadline = std::time::Instant::now() + timeout;
        while !self.stop_requested() {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return false;
            }
            if self
                .go
                .recv_timeout(left.min(Duration::from_millis(20)))
                .is_ok()
            {
                return true;
            }
        }
        false
    }

    /// True once a stop was requested (stop line, EOF on stdin, SIGTERM or SIGINT).
    pub fn stop_requested(&self) -> bool {
        STOP.load(Ordering::SeqCst)
    }

    /// Blocks until `start <t0_ns>` arrives.
    pub fn wait_start(&self, timeout: Duration) -> Result<u64, StartError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if self.stop_requested() {
                return Err(StartError::Stopped);
            }
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Err(StartError::Timeout(timeout));
            }
            match self.start.recv_timeout(left.min(Duration::from_millis(50))) {
                Ok(t0) => return Ok(t0),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return Err(StartError::Stopped),
            }
        }
    }
}

/// Tells the launcher this process is connected.
pub fn announce_ready() {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "ready");
    let _ = out.flush();
}

/// Reports final counters to the launcher as one JSON line.
pub fn announce_stats(json: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "stats {json}");
    let _ = out.flush();
}

/// CLOCK_MONOTONIC now, ns (the same clock in every process of the machine).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Prepares a periodic (realtime-mode) process: 1 us timer slack instead of 50 us, and, when
/// `SHOAL_RT_PRIORITY` is set to 1..=99 and the process may, SCHED_FIFO at that priority.
/// Returns the priority obtained (0: normal scheduling).
pub fn prepare_periodic() -> i32 {
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
    let wanted: i32 = std::env::var("SHOAL_RT_PRIORITY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    if !(1..=99).contains(&wanted) {
        return 0;
    }
    let param = libc::sched_param {
        sched_priority: wanted,
    };
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        wanted
    } else {
        tracing::warn!(wanted, "SCHED_FIFO not permitted; normal scheduling");
        0
    }
}

/// Sleeps until the CLOCK_MONOTONIC instant `t_ns` (absolute, so periodic loops do not drift).
pub fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    unsafe {
        while libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        ) == libc::EINTR
        {}
    }
}

/// Appends rows to a file with one `write` per call, so every row a process has produced is in
/// the file even if the process is killed the next instant (nothing waits in a user buffer).
pub struct RowFile {
    file: std::fs::File,
}

impl RowFile {
    /// Creates (truncates) `path` and writes `header`.
    pub fn create(path: &std::path::Path, header: &str) -> std::io::Result<Self> {
        let mut file = std::fs::File::create(path)?;
        file.write_all(header.as_bytes())?;
        Ok(Self { file })
    }

    /// Opens `path` for appending (a restarted process continues its own file); writes
    /// `header` if the file is new or empty.
    pub fn append_to(path: &std::path::Path, header: &str) -> std::io::Result<Self> {
        // A row cut by the previous incarnation's death is dropped, so appended rows start on
        // a line of their own.
        if let Ok(text) = std::fs::read(path) {
            let keep = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            if keep < text.len() {
                std::fs::OpenOptions::new()
                    .write(true)
                    .open(path)?
                    .set_len(keep as u64)?;
            }
        }
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        if file.metadata()?.len() == 0 {
            file.write_all(header.as_bytes())?;
        }
        Ok(Self { file })
    }

    /// Appends `text` (whole rows).
    pub fn append(&mut self, text: &str) -> std::io::Result<()> {
        self.file.write_all(text.as_bytes())
    }
}

/// Latency percentiles in microseconds, with a coarse CDF for plots.
#[derive(Debug, Default, Clone, serde::Serialize, serde::Deserialize)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// (latency us, fraction of samples <= it) at fixed quantiles, for CDF plots.
    pub cdf: Vec<(f64, f64)>,
}

impl Percentiles {
    /// From a histogram of nanoseconds.
    pub fn from_ns(h: &hdrhistogram::Histogram<u64>) -> Self {
        let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
        let cdf = [
            0.0, 0.01, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 0.995, 0.999,
            0.9999, 1.0,
        ]
        .iter()
        .map(|&q| (us(q), q))
        .collect();
        Self {
            count: h.len(),
            p50: us(0.5),
            p99: us(0.99),
            p999: us(0.999),
            max: h.max() as f64 / 1e3,
            cdf,
        }
    }
}

/// A latency histogram of nanoseconds, 1 ns .. 100 s at 3 significant digits.
pub fn histogram() -> Result<hdrhistogram::Histogram<u64>, hdrhistogram::CreationError> {
    hdrhistogram::Histogram::new_with_bounds(1, 100_000_000_000, 3)
}

/// Tells the launcher something happened (one JSON object per line, `event {json}`).
pub fn announce_event(json: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "event {json}");
    let _ = out.flush();
}

/// Tells the launcher that simulated time reached a requested report point.
pub fn announce_at(t_s: f64) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "at {t_s}");
    let _ = out.flush();
}

/// A process watched through a pidfd: it becomes readable the instant the process exits (any
/// process, not only a child), which is how a `kill -9` is noticed within a millisecond.
#[derive(Debug)]
pub struct Pidfd {
    fd: std::os::fd::OwnedFd,
    /// The watched pid.
    pub pid: u32,
}

impl Pidfd {
    /// Opens a pidfd for `pid` (fails if it no longer exists).
    pub fn open(pid: u32) -> std::io::Result<Self> {
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let fd =
            unsafe { <std::os::fd::OwnedFd as std::os::fd::FromRawFd>::from_raw_fd(fd as i32) };
        Ok(Self { fd, pid })
    }
}

/// Waits until one of `watched` exits or the CLOCK_MONOTONIC instant `until_ns` (None: return
/// at once). Returns the keys of those that exited.
pub fn wait_exits<K: Copy>(watched: &[(K, &Pidfd)], until_ns: Option<u64>) -> Vec<K> {
    use std::os::fd::AsRawFd;
    let mut fds: Vec<libc::pollfd> = watched
        .iter()
        .map(|(_, p)| libc::pollfd {
            fd: p.fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    loop {
        let left = until_ns.map_or(0, |t| t.saturating_sub(monotonic_ns()));
        let ts = libc::timespec {
            tv_sec: (left / 1_000_000_000) as libc::time_t,
            tv_nsec: (left % 1_000_000_000) as libc::c_long,
        };
        let rc = unsafe {
            libc::ppoll(
                fds.as_mut_ptr(),
                fds.len() as libc::nfds_t,
                &ts,
                std::ptr::null(),
            )
        };
        if rc < 0 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
            if until_ns.is_some_and(|t| monotonic_ns() < t) {
                continue;
            }
            return Vec::new();
        }
        if rc <= 0 {
            return Vec::new();
        }
        return fds
            .iter()
            .zip(watched)
            .filter(|(f, _)| f.revents != 0)
            .map(|(_, (k, _))| *k)
            .collect();
    }
}

/// The last complete row of a trajectory part file: (t, state). A restarted vehicle resumes
/// from it: its body stayed where it was while its process was down.
pub fn last_trajectory_row(path: &std::path::Path) -> Option<(f64, crate::model::VehicleState)> {
    let text = std::fs::read_to_string(path).ok()?;
    let complete = &text[..text.rfind('\n')?];
    let line = complete.rsplit('\n').next()?;
    let f: Vec<f64> = line
        .split(',')
        .take(8)
        .map(|x| x.parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()?;
    if f.len() < 8 {
        return None;
    }
    Some((
        f[0],
        crate::model::VehicleState {
            x_m: f[2],
            y_m: f[3],
            psi_rad: f[4],
            u_mps: f[5],
            v_mps: f[6],
            r_radps: f[7],
        },
    ))
}

/// FUTEX_WAIT on a word in memory shared between processes (not FUTEX_PRIVATE): sleeps while
/// `word` still holds `expected`, at most `timeout`. Spurious returns are possible; callers
/// re-check their condition.
pub fn futex_wait(word: &std::sync::atomic::AtomicU32, expected: u32, timeout: Duration) {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: the word is a live AtomicU32; the timeout is relative; the kernel only reads it.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            expected,
            &ts as *const libc::timespec,
            std::ptr::null::<u32>(),
            0u32,
        );
    }
}

/// FUTEX_WAKE: wakes up to `count` waiters on `word` (shared between processes).
pub fn futex_wake(word: &std::sync::atomic::AtomicU32, count: i32) {
    // SAFETY: as in `futex_wait`.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE,
            count,
            std::ptr::null::<libc::timespec>(),
            std::ptr::null::<u32>(),
            0u32,
        );
    }
}
