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
use std::time::{Duration, Instant};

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

/// Which process of a realtime fleet a schedule is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Periodic {
    /// The coordinator.
    Coordinator,
    /// Vehicle `index` (0-based) of a fleet of `n`.
    Vehicle {
        /// 0-based index (vehicle id - 1).
        index: usize,
        /// Fleet size.
        n: usize,
    },
}

/// When step `k` of a realtime process is due, CLOCK_MONOTONIC ns, for a fleet started at
/// `t0_ns` with control period `period_ns`. Vehicles are staggered over the first 40 % of the
/// period: N vehicles sharing two CPUs that all woke at one instant queued behind each other
/// (N = 32 at 100 Hz: median wake-up 400 us late, 50 us staggered). The coordinator ticks half a
/// period in: every vehicle's state of step k is in, and its command reaches every vehicle
/// before the vehicle's step k + 1 (one fresh command per step).
pub fn due_ns(who: Periodic, t0_ns: u64, period_ns: f64, k: u64) -> u64 {
    let phase = match who {
        Periodic::Coordinator => 0.5,
        Periodic::Vehicle { index, n } => 0.4 * index as f64 / n.max(1) as f64,
    };
    t0_ns + ((k as f64 + phase) * period_ns) as u64
}

/// How long before its first period a fleet of `n` vehicles is told to start, ns: time for every
/// process to read `start`, map its peers' segments (the coordinator maps N of them) and fall
/// asleep: 20 ms + 1 ms per vehicle.
pub fn start_lead_ns(n: usize) -> u64 {
    20_000_000 + 1_000_000 * n as u64
}

/// Pins thread `tid` (0: the calling thread) to CPU `cpu`. Only a system call on stack data,
/// so it may run between `fork` and `exec`.
pub fn pin_thread(tid: i32, cpu: usize) -> std::io::Result<()> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; the call only reads it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// How late a realtime process woke for its steps: the worst case, when it was, and the missed
/// deadlines. Serialised flat into the processes' stats (`missed_deadlines`,
/// `max_lateness_us`, `max_lateness_t_s`).
#[derive(Debug, Default, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WakeUps {
    /// Wake-ups later than one period after their due time.
    pub missed_deadlines: u64,
    /// Worst lateness of a wake-up, us.
    pub max_lateness_us: f64,
    /// Simulated time of the step with the worst lateness, s.
    pub max_lateness_t_s: f64,
}

impl WakeUps {
    /// The wake-up for the step at simulated time `t_s` came `late_ns` after its due time,
    /// in a schedule of period `period_ns`.
    pub fn record(&mut self, late_ns: u64, t_s: f64, period_ns: f64) {
        let late_us = late_ns as f64 / 1e3;
        if late_us > self.max_lateness_us {
            self.max_lateness_us = late_us;
            self.max_lateness_t_s = t_s;
        }
        if late_ns as f64 > period_ns {
            self.missed_deadlines += 1;
        }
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

/// How long a lockstep process waits for its peer before it checks liveness itself (a pidfd
/// poll and the message deadlines): at least [`IDLE_TIMEOUT_MIN`], and
/// [`IDLE_TIMEOUT_PER_VEHICLE`] per vehicle for large fleets, whose idle checks would otherwise
/// swamp the CPU (N = 256 on one CPU with a 2 ms timeout: 256 checks of ~15 us every 2 ms, and a
/// tick took 250 ms instead of ~5 ms).
///
/// This is the fallback, not the detector: the launcher rings the gate the instant a child
/// exits (`protocol::GateBell`), which wakes every waiting process to check at once. The timeout
/// is long on purpose: a wait whose timer is due before the kernel's next scheduler tick (4 ms
/// at HZ = 250) reprograms the timer hardware on every wait and again on every early wake-up,
/// and on these VMs each reprogramming is a trap to the hypervisor: a futex ping-pong between
/// two processes on one CPU took 6.5 us per round trip with a 1 ms timeout, 2.6 us with 10 ms.
pub fn idle_timeout(n_vehicles: usize) -> Duration {
    IDLE_TIMEOUT_MIN.max(IDLE_TIMEOUT_PER_VEHICLE * n_vehicles as u32)
}

/// Shortest [`idle_timeout`]: longer than a scheduler tick at any HZ >= 50.
pub const IDLE_TIMEOUT_MIN: Duration = Duration::from_millis(20);
/// [`idle_timeout`] per vehicle of large fleets.
pub const IDLE_TIMEOUT_PER_VEHICLE: Duration = Duration::from_micros(60);

/// A wall-clock mark that reads the clock only when first asked for. The lockstep wait loops
/// time their liveness checks with these: a tick whose message arrives on the first wake-up
/// reads no clock at all (after a context switch a clock read costs a cache and TLB miss on
/// the vDSO data page; 7 processes read ~3 clocks each per tick at N = 6), only waits without
/// news do.
#[derive(Debug, Clone, Copy, Default)]
pub struct LazyInstant(Option<Instant>);

impl LazyInstant {
    /// Unset: the next [`LazyInstant::elapsed`] starts the mark.
    pub fn reset(&mut self) {
        self.0 = None;
    }

    /// Sets the mark to now.
    pub fn mark_now(&mut self) {
        self.0 = Some(Instant::now());
    }

    /// Time since the mark; an unset mark is set to now (and zero returned).
    pub fn elapsed(&mut self) -> Duration {
        match self.0 {
            Some(t) => t.elapsed(),
            None => {
                self.0 = Some(Instant::now());
                Duration::ZERO
            }
        }
    }

    /// The mark, setting an unset one to now.
    pub fn get(&mut self) -> Instant {
        *self.0.get_or_insert_with(Instant::now)
    }
}

/// Appends rows to a file through a shared memory mapping of it, so every row a process has
/// produced is in the file (the kernel's page cache) even if the process is killed the next
/// instant, without a `write` system call per row: at N = 64 the per-row `write` was one of the
/// costs the lockstep tick paid per vehicle (see `shoal bench`).
///
/// Rows are binary records whose commit word is written last: vehicles append
/// [`crate::record::TrajectoryRecord`]s ([`RowFile::append_record`]), the coordinator
/// [`crate::record::FormationRecord`]s ([`RowFile::append_committed`]); the launcher formats
/// them when it merges the parts. The file grows in reserved chunks (`fallocate`, so a full
/// disk is an error here and not a SIGBUS later); dropping the `RowFile` cuts it to the rows
/// written. A killed process leaves its last chunk's unwritten tail as zeros and perhaps a
/// record without its commit word: readers take the committed records only, and a restarted
/// process's reopen cuts the rest.
pub struct RowFile {
    file: std::fs::File,
    /// The file's reserved chunks, mapped (None after `finish`).
    map: Option<SharedMap>,
    len: usize,
}

/// Growth step of a [`RowFile`]: about 9,000 trajectory rows.
const ROW_CHUNK_BYTES: usize = 1 << 20;

/// How far a [`RowFile`] faults its pages in ahead of its rows when it grows, bytes (~37,000
/// trajectory rows).
const ROW_POPULATE_AHEAD_BYTES: usize = 4 << 20;

const PAGE_BYTES: usize = 4096;

/// Most a [`RowFile::reserve`] reserves ahead, bytes (a long run grows past it a chunk at a
/// time rather than taking its whole disk space at the start).
pub const ROW_RESERVE_MAX_BYTES: usize = 256 << 20;

impl RowFile {
    /// Creates (truncates) `path` for binary trajectory records
    /// ([`crate::record::TrajectoryRecord`]; no header).
    pub fn create_records(path: &std::path::Path) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)?;
        Self::over(file, 0)
    }

    /// Opens a record file for appending (a restarted process continues its own file): a
    /// record cut by the previous incarnation's death, and the zeroed tail of its last chunk,
    /// are dropped.
    pub fn append_records_to(path: &std::path::Path) -> std::io::Result<Self> {
        use crate::record::TrajectoryRecord;
        Self::reopen(path, |bytes| {
            TrajectoryRecord::read_all(bytes).count() * TrajectoryRecord::BYTES
        })
    }

    /// Opens (or creates) a coordinator's formation record file for appending (a restarted
    /// process continues its own file): a record cut by the previous incarnation's death,
    /// and the zeroed tail of its last chunk, are dropped.
    pub fn append_formation_records_to(
        path: &std::path::Path,
        layout: crate::record::FormationRecord,
    ) -> std::io::Result<Self> {
        Self::reopen(path, |bytes| {
            layout.read_all(bytes).count() * layout.bytes()
        })
    }

    /// Opens (or creates) `path` and cuts it to the first `keep(contents)` bytes, to append
    /// after them.
    fn reopen(path: &std::path::Path, keep: impl Fn(&[u8]) -> usize) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)?;
        let keep = keep(&std::fs::read(path)?);
        file.set_len(keep as u64)?;
        Self::over(file, keep)
    }

    /// Reserves room for `bytes` more now (at most [`ROW_RESERVE_MAX_BYTES`] ahead; beyond,
    /// the file grows a chunk at a time): a process that knows how much it will write reserves
    /// it before its run, so no row in the run pays for growing the file (an allocation and a
    /// first write fault: ~1 ms here, once per process per chunk, and in lockstep on one CPU
    /// all processes cross a chunk in the same tick).
    pub fn reserve(&mut self, bytes: usize) -> std::io::Result<()> {
        let bytes = bytes.min(ROW_RESERVE_MAX_BYTES);
        if self.len + bytes > self.cap() {
            self.grow(bytes)?;
        }
        Ok(())
    }

    /// Appends one record: its bytes, then its commit word, so that a reader (after this
    /// process's death, even mid-append) sees either the whole record or none of it.
    pub fn append_record(&mut self, r: &crate::record::TrajectoryRecord) -> std::io::Result<()> {
        use crate::record::TrajectoryRecord;
        let n = TrajectoryRecord::BYTES;
        if self.len + n > self.cap() {
            self.grow(n)?;
        }
        if let Some(map) = &self.map {
            let mut body = *r;
            body.commit = 0;
            // SAFETY: `len + n <= cap`, the mapped length; the source is a distinct value.
            // Records start at multiples of 112 bytes in a page-aligned mapping, so the commit
            // word (offset 108) is 4-byte aligned for the atomic store.
            unsafe {
                let at = map.as_ptr().add(self.len);
                std::ptr::copy_nonoverlapping(body.as_bytes().as_ptr(), at, n);
                let commit = &*at
                    .add(TrajectoryRecord::COMMIT_OFFSET)
                    .cast::<std::sync::atomic::AtomicU32>();
                commit.store(r.commit, Ordering::Release);
            }
            self.len += n;
        }
        Ok(())
    }

    /// A row file over `file` whose first `len` bytes are kept, with its first chunk already
    /// reserved and mapped: reserving one (`posix_fallocate` of a fresh file on ext4) took
    /// ~0.5 ms here, which, left to the first row, lands in a lockstep run's first tick once
    /// per process (32 ms at N = 64 on one CPU) instead of in its start-up.
    /// Appends one record whose last 4 bytes are its commit word, 4-byte aligned in the file
    /// (records of a size that is a multiple of 8, from the file's start): its other bytes
    /// first, then the commit word, so that a reader (after this process's death, even
    /// mid-append) sees either the whole record or none of it.
    pub fn append_committed(&mut self, rec: &[u8]) -> std::io::Result<()> {
        let n = rec.len();
        if n < 4 || !n.is_multiple_of(4) || !self.len.is_multiple_of(4) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "a committed record must be 4-byte aligned and hold its commit word",
            ));
        }
        if self.len + n > self.cap() {
            self.grow(n)?;
        }
        if let Some(map) = &self.map {
            let mut commit = [0u8; 4];
            commit.copy_from_slice(&rec[n - 4..]);
            // SAFETY: `len + n <= cap`, the mapped length; the source is a distinct buffer.
            // The commit word's offset, `len + n - 4`, is a multiple of 4 (both checked) in a
            // page-aligned mapping, aligned for the atomic store.
            unsafe {
                let at = map.as_ptr().add(self.len);
                std::ptr::copy_nonoverlapping(rec.as_ptr(), at, n - 4);
                let word = &*at.add(n - 4).cast::<std::sync::atomic::AtomicU32>();
                word.store(u32::from_le_bytes(commit), Ordering::Release);
            }
            self.len += n;
        }
        Ok(())
    }

    fn over(file: std::fs::File, len: usize) -> std::io::Result<Self> {
        let mut rows = Self {
            file,
            map: None,
            len,
        };
        rows.grow(0)?;
        Ok(rows)
    }

    fn cap(&self) -> usize {
        self.map.as_ref().map_or(0, SharedMap::len)
    }

    /// Maps the file again with room for at least `extra` more bytes.
    fn grow(&mut self, extra: usize) -> std::io::Result<()> {
        use std::os::fd::AsRawFd;
        let old = self.cap();
        let want = (self.len + extra).max(old + ROW_CHUNK_BYTES);
        let cap = want.div_ceil(ROW_CHUNK_BYTES) * ROW_CHUNK_BYTES;
        let fd = self.file.as_raw_fd();
        // SAFETY: a plain libc call on a file we own.
        let rc = unsafe { libc::posix_fallocate(fd, old as libc::off_t, (cap - old) as _) };
        if rc != 0 {
            return Err(std::io::Error::from_raw_os_error(rc));
        }
        self.map = None;
        let map = SharedMap::new(fd, cap)?;
        // Fault in the pages the next rows go to now, up to ROW_POPULATE_AHEAD_BYTES, and turn
        // off read-ahead for the rest. Measured here (ext4, N = 6 lockstep on one CPU): the
        // first write fault on a freshly reserved file took 0.35-0.6 ms, and crossing a
        // file's first MiB cost every process another ~0.5 ms in one tick (fault-time
        // read-ahead of the zero pages); faulted in at start, neither lands in a tick, and the
        // run's rows take no page fault at all (+6 % ticks/s at N = 6).
        let from = self.len & !(PAGE_BYTES - 1);
        let ahead = (cap - from).min(ROW_POPULATE_AHEAD_BYTES);
        // SAFETY: advice over the mapping just made: [0, cap) and [from, from + ahead), within
        // it (from <= len < cap). Both are hints; failing them (populate: Linux < 5.14) costs speed
        // only. The byte at `len`, past every row written, is zero and written with zero.
        unsafe {
            libc::madvise(map.as_ptr().cast(), cap, libc::MADV_RANDOM);
            if libc::madvise(
                map.as_ptr().add(from).cast(),
                ahead,
                libc::MADV_POPULATE_WRITE,
            ) != 0
                && self.len < cap
            {
                std::ptr::write_volatile(map.as_ptr().add(self.len), 0u8);
            }
        }
        self.map = Some(map);
        Ok(())
    }

    /// Unmaps and cuts the file to the rows written (also done on drop; this reports errors).
    pub fn finish(mut self) -> std::io::Result<()> {
        self.close()
    }

    fn close(&mut self) -> std::io::Result<()> {
        if self.map.take().is_some() {
            self.file.set_len(self.len as u64)?;
        }
        Ok(())
    }
}

impl Drop for RowFile {
    fn drop(&mut self) {
        if let Err(e) = self.close() {
            tracing::warn!("cutting a row file to its rows: {e}");
        }
    }
}

/// A read-write `MAP_SHARED` mapping of the first `len` bytes of a file, unmapped on drop: the
/// one place Shoal calls `mmap` (row files, the lockstep gate page, the bench's futex floor).
pub struct SharedMap {
    ptr: std::ptr::NonNull<u8>,
    len: usize,
}

impl SharedMap {
    /// Maps `len` bytes of the open file `fd` (which may be closed afterwards).
    pub fn new(fd: std::os::fd::RawFd, len: usize) -> std::io::Result<Self> {
        // SAFETY: a fresh mapping chosen by the kernel; nothing else refers to it yet.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        let ptr = std::ptr::NonNull::new(p.cast()).ok_or_else(std::io::Error::last_os_error)?;
        Ok(Self { ptr, len })
    }

    /// Start of the mapping (page aligned).
    pub fn as_ptr(&self) -> *mut u8 {
        self.ptr.as_ptr()
    }

    /// Mapped bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True for a zero-length mapping (never made: `mmap` refuses it).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl Drop for SharedMap {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `new`, not used after this.
        unsafe {
            libc::munmap(self.ptr.as_ptr().cast(), self.len);
        }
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

/// The last complete record of a vehicle's part file: (t, state). A restarted vehicle resumes
/// from it: its body stayed where it was while its process was down.
pub fn last_trajectory_row(path: &std::path::Path) -> Option<(f64, crate::model::VehicleState)> {
    let bytes = std::fs::read(path).ok()?;
    let last = crate::record::TrajectoryRecord::read_all(&bytes).last()?;
    Some((last.t_s, last.vehicle_state()))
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

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("shoal-rowfile-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("rows.csv")
    }

    /// A 24-byte committed record holding `i`.
    fn committed(i: u64) -> [u8; 24] {
        let mut r = [0u8; 24];
        r[..8].copy_from_slice(&i.to_le_bytes());
        r[20..].copy_from_slice(&crate::record::TrajectoryRecord::COMMITTED.to_le_bytes());
        r
    }

    #[test]
    fn committed_records_are_cut_to_their_count_across_chunk_growth() {
        let path = scratch("grow");
        let mut rows = RowFile::create_records(&path).unwrap();
        let n = 3 * ROW_CHUNK_BYTES / 24;
        for i in 0..n {
            rows.append_committed(&committed(i as u64)).unwrap();
        }
        // A record that would leave the commit word unaligned is refused, not written.
        rows.append_committed(&[0u8; 6]).unwrap_err();
        rows.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), n * 24);
        for (i, r) in bytes.chunks(24).enumerate() {
            assert_eq!(r, committed(i as u64));
        }
    }

    #[test]
    fn a_row_file_reserved_for_its_run_takes_every_row_without_growing() {
        use crate::record::{trajectory_bytes, TrajectoryRecord};
        let path = scratch("reserve");
        let mut rows = RowFile::create_records(&path).unwrap();
        // Three chunks' worth: without the reservation the file grows twice on the way.
        let n = 3 * ROW_CHUNK_BYTES / TrajectoryRecord::BYTES;
        rows.reserve(trajectory_bytes(n as u64)).unwrap();
        let reserved = rows.cap();
        assert!(reserved >= n * TrajectoryRecord::BYTES);
        let mapped_at = rows.map.as_ref().unwrap().as_ptr();
        for i in 0..n {
            rows.append_record(&record(i as f64)).unwrap();
        }
        assert_eq!(rows.cap(), reserved, "the file grew after its reservation");
        assert_eq!(rows.map.as_ref().unwrap().as_ptr(), mapped_at);
        // A reservation never shrinks or moves what is there.
        rows.reserve(0).unwrap();
        assert_eq!(rows.cap(), reserved);
        rows.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), n * TrajectoryRecord::BYTES);
        let read: Vec<_> = TrajectoryRecord::read_all(&bytes).collect();
        assert_eq!(read.len(), n);
        assert_eq!(read[n - 1], record((n - 1) as f64));
    }

    #[test]
    fn formation_records_of_a_killed_writer_survive_a_cut_one_is_dropped_and_a_restart_resumes() {
        use crate::record::FormationRecord;
        let layout = FormationRecord::new(1);
        let rec = |t_s: f64| {
            let step = crate::formation::FormationStep {
                commands_mps2: vec![nalgebra::Vector2::zeros()],
                center_m: nalgebra::Vector2::zeros(),
                reference: crate::trajectory::CenterReference {
                    position_m: nalgebra::Vector2::zeros(),
                    velocity_mps: nalgebra::Vector2::zeros(),
                    acceleration_mps2: nalgebra::Vector2::zeros(),
                },
                rho_error_m: Vec::new(),
                shape_error_m: t_s,
                center_error_m: 0.0,
            };
            let mut b = Vec::new();
            layout.push(&mut b, t_s, &step);
            b
        };
        let path = scratch("killed");
        let mut rows = RowFile::append_formation_records_to(&path, layout).unwrap();
        rows.append_committed(&rec(0.0)).unwrap();
        rows.append_committed(&rec(0.01)).unwrap();
        // Killed mid-append: the next record's bytes are there, its commit word is not.
        let mut cut = rec(0.02);
        let at = cut.len() - 4;
        cut[at..].fill(0);
        rows.append_committed(&cut).unwrap();
        // A killed process runs no destructor: the file keeps its reserved, unwritten tail.
        std::mem::forget(rows);
        let raw = std::fs::read(&path).unwrap();
        assert_eq!(raw.len(), ROW_CHUNK_BYTES);
        assert_eq!(layout.read_all(&raw).count(), 2);
        let mut again = RowFile::append_formation_records_to(&path, layout).unwrap();
        again.append_committed(&rec(0.03)).unwrap();
        again.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 3 * layout.bytes());
        let times: Vec<_> = layout
            .read_all(&bytes)
            .map(|r| layout.time_and_shape_error(r).unwrap().0)
            .collect();
        assert_eq!(times, [0.0, 0.01, 0.03]);
    }

    fn record(t_s: f64) -> crate::record::TrajectoryRecord {
        let mut r = crate::record::TrajectoryRecord::new(
            t_s,
            3,
            &crate::model::VehicleState {
                x_m: t_s,
                ..Default::default()
            },
            &crate::orientation::OrientationOutput {
                inputs: crate::model::Inputs::default(),
                psi_d_rad: 0.0,
                psi_d_dot_radps: 0.0,
                psi_d_ddot_radps2: 0.0,
                surge_saturated: false,
                yaw_saturated: false,
            },
            nalgebra::Vector2::new(0.5, -0.5),
        );
        r.saturated = 2;
        r
    }

    #[test]
    fn records_of_a_killed_writer_survive_a_cut_one_is_dropped_and_a_restart_resumes() {
        use crate::record::TrajectoryRecord;
        let path = scratch("records");
        let mut rows = RowFile::create_records(&path).unwrap();
        for k in 0..3 {
            rows.append_record(&record(f64::from(k))).unwrap();
        }
        // Killed mid-append: the body of a fourth record is there, its commit word is not.
        let mut cut = record(3.0);
        cut.commit = 0;
        rows.append_record(&cut).unwrap();
        std::mem::forget(rows);
        let raw = std::fs::read(&path).unwrap();
        assert_eq!(
            raw.len(),
            ROW_CHUNK_BYTES,
            "the reserved tail is still there"
        );
        let got: Vec<TrajectoryRecord> = TrajectoryRecord::read_all(&raw).collect();
        assert_eq!(got, [record(0.0), record(1.0), record(2.0)]);
        let (t, state) = last_trajectory_row(&path).unwrap();
        assert_eq!((t, state.x_m), (2.0, 2.0));
        let mut again = RowFile::append_records_to(&path).unwrap();
        again.append_record(&record(9.0)).unwrap();
        again.finish().unwrap();
        let raw = std::fs::read(&path).unwrap();
        assert_eq!(raw.len(), 4 * TrajectoryRecord::BYTES);
        let t: Vec<f64> = TrajectoryRecord::read_all(&raw).map(|r| r.t_s).collect();
        assert_eq!(t, [0.0, 1.0, 2.0, 9.0]);
    }

    #[test]
    fn a_record_formats_as_the_row_it_was_made_from() {
        let mut s = String::new();
        crate::record::push_trajectory_row(&mut s, &record(0.25));
        assert_eq!(
            s,
            "0.25,3,0.25,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.5,-0.5,0,1\n"
        );
    }

    #[test]
    fn vehicles_are_due_in_the_first_40_percent_and_the_coordinator_after_them() {
        let (t0, period) = (1_000_000_000u64, 10_000_000.0);
        let n = 32;
        let vehicles: Vec<u64> = (0..n)
            .map(|index| due_ns(Periodic::Vehicle { index, n }, t0, period, 7))
            .collect();
        let coordinator = due_ns(Periodic::Coordinator, t0, period, 7);
        assert_eq!(vehicles[0], t0 + 70_000_000);
        assert!(vehicles.windows(2).all(|w| w[0] < w[1]), "{vehicles:?}");
        assert!(*vehicles.last().unwrap() < t0 + 74_000_000);
        assert_eq!(coordinator, t0 + 75_000_000);
        // The next step of every vehicle comes after this step's command.
        assert!(due_ns(Periodic::Vehicle { index: 0, n }, t0, period, 8) > coordinator);
    }

    #[test]
    fn wake_ups_keep_the_worst_and_count_the_late_ones_flat_in_json() {
        let mut w = WakeUps::default();
        let period_ns = 10_000_000.0;
        w.record(50_000, 0.01, period_ns);
        w.record(12_000_000, 0.02, period_ns);
        w.record(900_000, 0.03, period_ns);
        w.record(10_000_001, 0.04, period_ns);
        assert_eq!(w.missed_deadlines, 2);
        assert_eq!(w.max_lateness_us, 12_000.0);
        assert_eq!(w.max_lateness_t_s, 0.02);
        let json = serde_json::to_value(w).unwrap();
        assert_eq!(json["missed_deadlines"], 2);
        assert_eq!(json["max_lateness_us"], 12_000.0);
    }

    #[test]
    fn idle_timeout_outlasts_a_scheduler_tick_and_grows_with_large_fleets() {
        assert_eq!(idle_timeout(1), IDLE_TIMEOUT_MIN);
        assert_eq!(idle_timeout(6), IDLE_TIMEOUT_MIN);
        assert!(
            IDLE_TIMEOUT_MIN > Duration::from_millis(10),
            "HZ = 100 ticks every 10 ms"
        );
        assert_eq!(idle_timeout(1000), IDLE_TIMEOUT_PER_VEHICLE * 1000);
        assert!(idle_timeout(256) <= Duration::from_millis(20));
    }

    #[test]
    fn a_lazy_instant_starts_at_its_first_use_and_again_after_a_reset() {
        let mut mark = LazyInstant::default();
        assert_eq!(mark.elapsed(), Duration::ZERO, "an unset mark starts now");
        let first = mark.get();
        let spin = Instant::now();
        while spin.elapsed() < Duration::from_millis(2) {}
        assert_eq!(mark.get(), first, "a set mark stays");
        assert!(mark.elapsed() >= Duration::from_millis(2));
        mark.reset();
        assert_eq!(mark.elapsed(), Duration::ZERO, "a reset mark starts again");
        assert!(mark.get() > first);
        mark.mark_now();
        assert!(mark.elapsed() < Duration::from_secs(1));
    }
}
