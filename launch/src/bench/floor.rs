//! The futex floor: N + 1 processes doing the lockstep pattern with nothing but futexes in
//! shared memory, no payload and no work, which is the physical limit of the pattern on this
//! machine.
//!
//! The shared page is a `memfd` (inherited by the children, so nothing is left in `/dev/shm`
//! whatever happens) holding two 32-bit words on separate cache lines: `arrived`, a running
//! count of vehicle arrivals, and `tick`, the last tick the coordinator released. Tick k: each
//! vehicle increments `arrived`; the one that brings it to N (k + 1) wakes the coordinator
//! (one `FUTEX_WAKE`); the coordinator then stores `tick = k + 1` and wakes every vehicle with
//! one `FUTEX_WAKE`. That is the fewest wake-ups a lockstep tick can have. Every `FUTEX_WAIT`
//! has a timeout.

use super::records::CoordinatorResult;
use super::ChildArgs;
use anyhow::{bail, Context, Result};
use shoal_ipc::percentiles::{histogram, Percentiles};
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

/// A zeroed shared page as an anonymous memory file, inheritable by children.
pub fn create_page() -> Result<OwnedFd> {
    // Not close-on-exec: the children inherit it (its number travels as `--shm-fd`).
    let fd = rustix::fs::memfd_create("shoal-bench-floor", rustix::fs::MemfdFlags::empty())
        .context("memfd_create")?;
    rustix::fs::ftruncate(&fd, PAGE_BYTES as u64).context("ftruncate memfd")?;
    Ok(fd)
}

/// The shared page mapped into this process.
struct Page {
    map: shoal_ipc::shm::SharedMap,
}

impl Page {
    fn map(fd: i32) -> Result<Self> {
        // SAFETY: `fd` is the page's memfd, inherited from the launcher and open for this
        // process's whole life (nothing here closes it); it is only borrowed for the mapping.
        let borrowed = unsafe { std::os::fd::BorrowedFd::borrow_raw(fd) };
        let map = shoal_ipc::shm::SharedMap::new(borrowed, PAGE_BYTES)
            .with_context(|| format!("mmap of fd {fd}"))?;
        Ok(Self { map })
    }

    fn word(&self, offset: usize) -> &AtomicU32 {
        // SAFETY: the mapping is PAGE_BYTES long, page aligned, lives as long as self, and is
        // only ever accessed atomically by every process.
        unsafe { &*self.map.as_ptr().add(offset).cast::<AtomicU32>() }
    }
}

use shoal_ipc::futex::{futex_wait, futex_wake};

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

fn page(args: &ChildArgs) -> Result<Page> {
    Page::map(args.shm_fd.context("--shm-fd is required")?)
}

fn fleet(args: &ChildArgs) -> Result<u32> {
    u32::try_from(args.n)
        .ok()
        .filter(|&n| n > 0)
        .with_context(|| format!("--n {} is not a fleet size", args.n))
}

/// The coordinator process of the futex floor.
pub fn coordinator(args: &ChildArgs) -> Result<CoordinatorResult> {
    let page = page(args)?;
    let n = fleet(args)?;
    let tick = page.word(TICK_OFFSET);
    let arrived = page.word(ARRIVED_OFFSET);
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
    Ok(CoordinatorResult {
        ticks: args.steps,
        loop_wall_s: first.map_or(0.0, |f| (last - f).as_secs_f64()),
        tick_us: Percentiles::from_ns(&hist),
    })
}

/// A vehicle process of the futex floor.
pub fn vehicle(args: &ChildArgs) -> Result<()> {
    let page = page(args)?;
    let n = fleet(args)?;
    let tick = page.word(TICK_OFFSET);
    let arrived = page.word(ARRIVED_OFFSET);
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
