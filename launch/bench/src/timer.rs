//! The timer floor of the realtime cases: what this machine's timers and scheduler give with no
//! work and no IPC. N + 1 threads of one `shoal-bench-child` process (timer-floor), at the scheduling
//! Shoal's realtime processes get (`sched::prepare_periodic`: 1 us timer slack, SCHED_FIFO at
//! `SHOAL_RT_PRIORITY` when permitted), each sleeps to the due instants of one of Shoal's
//! processes (`sched::due_ns`: the coordinator and N staggered vehicles) and only records how late
//! it woke. Threads, not processes: a timer wake-up schedules a thread the same way either way,
//! and one process keeps the floor's own start-up out of the measurement.

use crate::options::BenchChildArgs;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use shoal_ipc::clock::{monotonic_ns, sleep_until_ns};
use shoal_ipc::percentiles::{histogram, Percentiles};
use shoal_ipc::sched::{self, Periodic};

/// What the timer floor reports on stdout (`result {json}`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TimerResult {
    /// Wake-up lateness of each thread (the coordinator's schedule first).
    pub lateness_us: Vec<Percentiles>,
    /// Wake-ups later than one period, summed over the threads.
    pub missed_deadlines: u64,
}

/// Runs the N + 1 schedules for steps 0..=steps at `--rate-hz`.
pub fn run(args: &BenchChildArgs) -> Result<TimerResult> {
    let rate_hz = args.rate_hz.context("timer-floor needs --rate-hz")?;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        bail!(shoal_base::error::BadInput(format!(
            "--rate-hz {rate_hz}: must be a number > 0"
        )));
    }
    let (n, steps) = (args.n, args.steps);
    let period_ns = 1e9 / rate_hz;
    // The same lead as `shoal run`: every thread is asleep before the first period.
    let t0_ns = monotonic_ns() + sched::start_lead_ns(n);
    let threads: Vec<_> = (0..=n)
        .map(|i| {
            let who = match i {
                0 => Periodic::Coordinator,
                _ => Periodic::Vehicle { index: i - 1, n },
            };
            std::thread::spawn(move || -> Result<(Percentiles, u64)> {
                sched::prepare_periodic();
                let mut hist = histogram().context("creating a latency histogram")?;
                let mut wake_ups = sched::WakeUps::default();
                for k in 0..=steps {
                    let due = sched::due_ns(who, t0_ns, period_ns, k);
                    sleep_until_ns(due);
                    let late_ns = monotonic_ns().saturating_sub(due);
                    let _ = hist.record(late_ns.max(1));
                    wake_ups.record(late_ns, k as f64 / rate_hz, period_ns);
                }
                Ok((Percentiles::from_ns(&hist), wake_ups.missed_deadlines))
            })
        })
        .collect();
    let mut result = TimerResult {
        lateness_us: Vec::with_capacity(n + 1),
        missed_deadlines: 0,
    };
    for t in threads {
        let (lateness, missed) = match t.join() {
            Ok(r) => r?,
            Err(_) => bail!("a timer-floor thread panicked"),
        };
        result.lateness_us.push(lateness);
        result.missed_deadlines += missed;
    }
    Ok(result)
}
