//! Scheduling of Shoal's processes: CPU placement, realtime (SCHED_FIFO) set-up and timer slack,
//! the staggered schedule of a realtime fleet ([`due_ns`]), the wake-up statistics it reports
//! ([`WakeUps`]), and how long a lockstep wait sleeps before it checks liveness itself
//! ([`idle_timeout`]).

use std::time::Duration;

/// A set of CPUs (what [`affinity`] returns and [`set_affinity`] takes).
pub use rustix::thread::CpuSet;

/// Prepares a periodic (realtime-mode) process: 1 us timer slack instead of 50 us, and, when
/// `SHOAL_RT_PRIORITY` is set to 1..=99 and the process may, SCHED_FIFO at that priority.
/// Returns the priority obtained (0: normal scheduling).
pub fn prepare_periodic() -> i32 {
    // A hint: refused, it costs precision only.
    let _ = rustix::thread::set_current_timer_slack(std::num::NonZeroU64::new(1));
    let wanted: i32 = std::env::var("SHOAL_RT_PRIORITY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    if !(1..=99).contains(&wanted) {
        return 0;
    }
    if set_fifo(wanted) {
        wanted
    } else {
        tracing::warn!(wanted, "SCHED_FIFO not permitted; normal scheduling");
        0
    }
}

/// SCHED_FIFO at `priority` for the calling process; false if refused. Through libc: rustix
/// has no `sched_setscheduler`.
fn set_fifo(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: the kernel only reads `param`, a live value on the stack.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
}

/// Pins thread `tid` (0: the calling thread) to CPU `cpu`. Only a system call on stack data,
/// so it may run between `fork` and `exec`.
pub fn pin_thread(tid: i32, cpu: usize) -> std::io::Result<()> {
    set_affinity(tid, &only(cpu)?)
}

/// The set of CPU `cpu` alone (refused past what a set can hold).
pub fn only(cpu: usize) -> std::io::Result<rustix::thread::CpuSet> {
    if cpu >= rustix::thread::CpuSet::MAX_CPU {
        return Err(rustix::io::Errno::INVAL.into());
    }
    let mut set = rustix::thread::CpuSet::new();
    set.set(cpu);
    Ok(set)
}

/// Number of CPUs available to this process when it first asked: a launcher that later pins
/// its own threads (a host bridge joining its fleet's CPU) still places the children it
/// restarts as it placed the first ones.
pub fn cpus() -> usize {
    static CPUS: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *CPUS.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// The CPUs thread `tid` (0: the calling thread) may run on.
pub fn affinity(tid: i32) -> std::io::Result<rustix::thread::CpuSet> {
    Ok(rustix::thread::sched_getaffinity(
        rustix::thread::Pid::from_raw(tid),
    )?)
}

/// Lets thread `tid` (0: the calling thread) run on `cpus`.
pub fn set_affinity(tid: i32, cpus: &rustix::thread::CpuSet) -> std::io::Result<()> {
    rustix::thread::sched_setaffinity(rustix::thread::Pid::from_raw(tid), cpus)?;
    Ok(())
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

/// How late a realtime process woke for its steps: the worst case, when it was, and the missed
/// deadlines. Serialised flat into the processes' stats (`missed_deadlines`,
/// `max_lateness_us`, `max_lateness_t_s`).
#[derive(Debug, Default, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// How long a lockstep process waits for its peer before it checks liveness itself (a pidfd
/// poll and the message deadlines): at least [`IDLE_TIMEOUT_MIN`], and
/// [`IDLE_TIMEOUT_PER_VEHICLE`] per vehicle for large fleets, whose idle checks would otherwise
/// swamp the CPU (N = 256 on one CPU with a 2 ms timeout: 256 checks of ~15 us every 2 ms, and a
/// tick took 250 ms instead of ~5 ms).
///
/// This is the fallback, not the detector: the launcher rings the gate the instant a child
/// exits ([`crate::protocol::GateBell`]), which wakes every waiting process to check at once.
/// The timeout is long on purpose: a wait whose timer is due before the kernel's next scheduler
/// tick (4 ms at HZ = 250) reprograms the timer hardware on every wait and again on every early
/// wake-up, and on these VMs each reprogramming is a trap to the hypervisor: a futex ping-pong
/// between two processes on one CPU took 6.5 us per round trip with a 1 ms timeout, 2.6 us with
/// 10 ms.
pub fn idle_timeout(n_vehicles: usize) -> Duration {
    IDLE_TIMEOUT_MIN.max(IDLE_TIMEOUT_PER_VEHICLE * n_vehicles as u32)
}

/// Shortest [`idle_timeout`]: longer than a scheduler tick at any HZ >= 50.
pub const IDLE_TIMEOUT_MIN: Duration = Duration::from_millis(20);
/// [`idle_timeout`] per vehicle of large fleets.
pub const IDLE_TIMEOUT_PER_VEHICLE: Duration = Duration::from_micros(60);

#[cfg(test)]
mod tests {
    use super::*;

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
    fn a_thread_pinned_to_a_cpu_runs_there() {
        let cpu = cpus() - 1;
        std::thread::spawn(move || {
            pin_thread(0, cpu).unwrap();
            assert_eq!(rustix::thread::sched_getcpu(), cpu);
        })
        .join()
        .unwrap();
        assert!(pin_thread(0, 100_000).is_err(), "no such CPU");
        assert!(pin_thread(0, rustix::thread::CpuSet::MAX_CPU - 1).is_err());
    }
}
