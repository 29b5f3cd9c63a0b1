//! The futex floor: N + 1 processes doing the lockstep pattern with nothing but futexes in
//! shared memory, no payload and no work, which is the physical limit of the pattern on this
//! machine. `--pin auto` measures it to place a fleet ([`crate::probe`]); `shoal bench` sets
//! Shoal's exchange beside it. This file holds the processes ([`FloorArgs`], [`child_main`]);
//! [`crate::floor_run`] starts and measures them.
//!
//! The shared page is a `memfd` (inherited by the children, so nothing is left in `/dev/shm`
//! whatever happens) holding two 32-bit words on separate cache lines: `arrived`, a running
//! count of vehicle arrivals, and `tick`, the last tick the coordinator released. Tick k: each
//! vehicle increments `arrived`; the one that brings it to N (k + 1) wakes the coordinator
//! (one `FUTEX_WAKE`); the coordinator then stores `tick = k + 1` and wakes every vehicle with
//! one `FUTEX_WAKE`. That is the fewest wake-ups a lockstep tick can have. Every `FUTEX_WAIT`
//! has a timeout.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use shoal_ipc::futex::{futex_wait, futex_wake};
use shoal_ipc::percentiles::{histogram, Percentiles};
use shoal_ipc::shm::SharedMap;
use std::os::fd::OwnedFd;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// Bytes of the shared page.
const PAGE_BYTES: usize = 4096;
/// Offset of the `tick` word.
const TICK_OFFSET: usize = 0;
/// Offset of the `arrived` word (its own cache line).
const ARRIVED_OFFSET: usize = 128;
/// Time allowed for the first tick (the vehicles are still being spawned).
const FIRST_TICK_TIMEOUT: Duration = Duration::from_secs(60);
/// Time allowed for any later tick.
const TICK_TIMEOUT: Duration = Duration::from_secs(5);

/// Which process of the floor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FloorRole {
    /// Releases the ticks and times them.
    Coordinator,
    /// Arrives at each tick.
    Vehicle,
}

/// What one floor process is started with (its one argument, as JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorArgs {
    /// Coordinator or vehicle.
    pub role: FloorRole,
    /// Vehicles of the floor.
    pub n: usize,
    /// Ticks 0..=steps.
    pub steps: u64,
    /// Vehicle id, 1..=n (0: the coordinator).
    pub id: usize,
    /// Number of the inherited memfd of the shared page.
    pub shm_fd: i32,
    /// Pin this process to this CPU.
    pub cpu: Option<usize>,
}

/// What the floor's coordinator reports on stdout (`result {json}`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TickLoop {
    /// Measured ticks (intervals between consecutive releases).
    pub ticks: u64,
    /// Wall time from the first to the last release, s.
    pub loop_wall_s: f64,
    /// Tick-to-tick wall time.
    pub tick_us: Percentiles,
}

/// A zeroed shared page as an anonymous memory file, inheritable by children.
pub fn create_page() -> Result<OwnedFd> {
    shoal_ipc::process::inheritable_memfd("shoal-floor", PAGE_BYTES as u64)
        .context("creating the floor's shared page (memfd)")
}

/// The shared page mapped into this process.
struct Page {
    map: SharedMap,
}

impl Page {
    fn map(fd: i32) -> Result<Self> {
        let map = SharedMap::of_inherited_fd(fd, PAGE_BYTES)
            .with_context(|| format!("mapping the floor's page (fd {fd})"))?;
        Ok(Self { map })
    }

    fn word(&self, offset: usize) -> Result<&AtomicU32> {
        self.map
            .atomic_u32(offset)
            .with_context(|| format!("no word at {offset} of the floor's page"))
    }
}

/// Blocks until `word >= target` or `timeout` passes; false on timeout.
fn wait_at_least(word: &AtomicU32, target: u32, timeout: Duration) -> bool {
    let deadline = Instant::now() + timeout;
    loop {
        let seen = word.load(Ordering::Acquire);
        if seen >= target {
            return true;
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return false;
        }
        futex_wait(word, seen, left.min(Duration::from_millis(100)));
    }
}

fn fleet(args: &FloorArgs) -> Result<u32> {
    u32::try_from(args.n)
        .ok()
        .filter(|&n| n > 0)
        .with_context(|| format!("n = {} is not a fleet size", args.n))
}

/// Runs the floor process that `args_json` (a [`FloorArgs`] as JSON) describes; the
/// coordinator prints its [`TickLoop`] as `result {json}` on stdout.
pub fn child_main(args_json: &str) -> Result<()> {
    let args: FloorArgs =
        serde_json::from_str(args_json).context("shoal-floor: its argument is not FloorArgs")?;
    // Dies with the one that started it (also asked for by the parent, for any child).
    shoal_ipc::process::set_death_signal(shoal_ipc::process::Signal::KILL)
        .context("PR_SET_PDEATHSIG")?;
    if let Some(cpu) = args.cpu {
        shoal_ipc::sched::pin_thread(0, cpu)
            .with_context(|| format!("sched_setaffinity to CPU {cpu}"))?;
    }
    match args.role {
        FloorRole::Vehicle => vehicle(&args),
        FloorRole::Coordinator => {
            let result = coordinator(&args)?;
            let json = serde_json::to_string(&result).context("encoding the result")?;
            use std::io::Write;
            let mut out = std::io::stdout().lock();
            writeln!(out, "result {json}").context("writing the result")?;
            out.flush().context("writing the result")
        }
    }
}

/// The coordinator process of the futex floor.
fn coordinator(args: &FloorArgs) -> Result<TickLoop> {
    let page = Page::map(args.shm_fd)?;
    let n = fleet(args)?;
    let tick = page.word(TICK_OFFSET)?;
    let arrived = page.word(ARRIVED_OFFSET)?;
    shoal_ipc::control::announce(&shoal_ipc::control::FromChild::Ready);
    let mut hist = histogram().context("creating a latency histogram")?;
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    for k in 0..=args.steps {
        let k32 = u32::try_from(k + 1).context("too many steps")?;
        let timeout = if k == 0 {
            FIRST_TICK_TIMEOUT
        } else {
            TICK_TIMEOUT
        };
        let target = n.checked_mul(k32).context("too many steps for the fleet")?;
        if !wait_at_least(arrived, target, timeout) {
            bail!("tick {k}: the vehicles did not all arrive within {timeout:?}");
        }
        // A tick ends when it is released, read before the wake-up: on one CPU the woken
        // vehicles run inside the wake-up call (after the last tick, their exit), as in
        // Shoal's coordinator.
        let now = Instant::now();
        tick.store(k32, Ordering::Release);
        futex_wake(tick, shoal_ipc::futex::WAKE_ALL);
        match first {
            None => first = Some(now),
            Some(_) => {
                let _ = hist.record((now - last).as_nanos().max(1) as u64);
            }
        }
        last = now;
    }
    Ok(TickLoop {
        ticks: args.steps,
        loop_wall_s: first.map_or(0.0, |f| (last - f).as_secs_f64()),
        tick_us: Percentiles::from_ns(&hist),
    })
}

/// A vehicle process of the futex floor.
fn vehicle(args: &FloorArgs) -> Result<()> {
    let page = Page::map(args.shm_fd)?;
    let n = fleet(args)?;
    let tick = page.word(TICK_OFFSET)?;
    let arrived = page.word(ARRIVED_OFFSET)?;
    for k in 0..=args.steps {
        let k32 = u32::try_from(k + 1).context("too many steps")?;
        let target = n.checked_mul(k32).context("too many steps for the fleet")?;
        if arrived.fetch_add(1, Ordering::AcqRel) + 1 == target {
            futex_wake(arrived, 1);
        }
        let timeout = if k == 0 {
            FIRST_TICK_TIMEOUT
        } else {
            TICK_TIMEOUT
        };
        if !wait_at_least(tick, k32, timeout) {
            bail!(
                "vehicle {}: tick {k} not released within {timeout:?}",
                args.id
            );
        }
    }
    Ok(())
}
