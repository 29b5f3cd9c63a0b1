//! The machine's clock as Shoal's processes share it: CLOCK_MONOTONIC in nanoseconds (the
//! launcher's `start <t0_ns>` and every event's `wall_ns` are on it), absolute sleeps for
//! periodic loops, the [`Clock`] the processes' loops are given (the system's, or a test's
//! fake), and [`LazyInstant`], a mark that reads that clock only when first asked.

use std::time::{Duration, Instant};

/// CLOCK_MONOTONIC now, ns (the same clock in every process of the machine).
pub fn monotonic_ns() -> u64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// `t_ns` (CLOCK_MONOTONIC, ns) as a timespec.
pub(crate) fn timespec_ns(t_ns: u64) -> rustix::time::Timespec {
    rustix::time::Timespec {
        tv_sec: (t_ns / 1_000_000_000) as _,
        tv_nsec: (t_ns % 1_000_000_000) as _,
    }
}

/// A duration as a (relative) timespec.
pub(crate) fn timespec(d: Duration) -> rustix::time::Timespec {
    rustix::time::Timespec {
        tv_sec: d.as_secs() as _,
        tv_nsec: d.subsec_nanos() as _,
    }
}

/// Sleeps until the CLOCK_MONOTONIC instant `t_ns` (absolute, so periodic loops do not drift).
pub fn sleep_until_ns(t_ns: u64) {
    let ts = timespec_ns(t_ns);
    while rustix::thread::clock_nanosleep_absolute(rustix::thread::ClockId::Monotonic, &ts)
        == Err(rustix::io::Errno::INTR)
    {}
}

/// Where a loop reads the time: [`SystemClock`] in the processes, a fake in unit tests that
/// drive a loop through hours of waiting in microseconds.
pub trait Clock {
    /// Now.
    fn now(&self) -> Instant;
}

/// The system's monotonic clock.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now(&self) -> Instant {
        Instant::now()
    }
}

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
    pub fn mark_now(&mut self, clock: &impl Clock) {
        self.0 = Some(clock.now());
    }

    /// Time since the mark; an unset mark is set to now (and zero returned).
    pub fn elapsed(&mut self, clock: &impl Clock) -> Duration {
        match self.0 {
            Some(t) => clock.now().saturating_duration_since(t),
            None => {
                self.0 = Some(clock.now());
                Duration::ZERO
            }
        }
    }

    /// The mark, setting an unset one to now.
    pub fn get(&mut self, clock: &impl Clock) -> Instant {
        *self.0.get_or_insert_with(|| clock.now())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lazy_instant_starts_at_its_first_use_and_again_after_a_reset() {
        let c = SystemClock;
        let mut mark = LazyInstant::default();
        assert_eq!(mark.elapsed(&c), Duration::ZERO, "an unset mark starts now");
        let first = mark.get(&c);
        let spin = Instant::now();
        while spin.elapsed() < Duration::from_millis(2) {}
        assert_eq!(mark.get(&c), first, "a set mark stays");
        assert!(mark.elapsed(&c) >= Duration::from_millis(2));
        mark.reset();
        assert_eq!(
            mark.elapsed(&c),
            Duration::ZERO,
            "a reset mark starts again"
        );
        assert!(mark.get(&c) > first);
        mark.mark_now(&c);
        assert!(mark.elapsed(&c) < Duration::from_secs(1));
    }

    #[test]
    fn monotonic_ns_moves_forward_and_an_absolute_sleep_reaches_its_instant() {
        let a = monotonic_ns();
        sleep_until_ns(a + 2_000_000);
        let b = monotonic_ns();
        assert!(b >= a + 2_000_000, "{a} -> {b}");
        // An instant in the past returns at once.
        sleep_until_ns(a);
    }
}
