//! The plan of a `shoal bench` run: which cases run ([`plan`]: the lockstep transports per
//! fleet size, the slow formation loop, the realtime rates), each with how many steps
//! ([`lockstep_steps`], [`realtime_steps`]), and how a case names itself in the progress
//! output and in a failed record ([`Case`]).

use super::args::BenchArgs;
use super::records::{slow_loop, CaseRecord, Transport};
use anyhow::{bail, Result};

/// Steps per coordinator tick of the `slow-loop` cases: the formation loop at a tenth of the
/// vehicles' rate (each vehicle integrates and runs its orientation loop every step, holding
/// its command in between), the lever for a control period longer than dt.
pub const SLOW_LOOP_STEPS: u64 = 10;

/// Lockstep steps per case: (numerator over N, least, most), see [`lockstep_steps`].
pub const LOCKSTEP_STEPS: (u64, u64, u64) = (60_000, 600, 30_000);

/// Lockstep steps of every case with --quick.
const QUICK_LOCKSTEP_STEPS: u64 = 100;

/// Realtime steps of every case with --quick.
const QUICK_REALTIME_STEPS: u64 = 50;

/// Fleet sizes of the lockstep cases without `--n` (and with `--full`, +256).
const DEFAULT_NS: [usize; 5] = [1, 3, 6, 16, 64];

/// Fleet sizes of the slow-loop cases, of those asked for (else the largest asked for).
const SLOW_LOOP_NS: [usize; 2] = [6, 64];

/// Control rates of the realtime cases, Hz.
const REALTIME_RATES_HZ: [f64; 2] = [100.0, 1000.0];

/// Fleet sizes of the realtime cases.
const REALTIME_NS: [usize; 2] = [6, 32];

/// One planned case.
#[derive(Debug, Clone, PartialEq)]
pub enum Case {
    /// A lockstep case: ticks as fast as the transport goes.
    Lockstep {
        /// Transport.
        t: Transport,
        /// Vehicles.
        n: usize,
        /// Scenario steps.
        steps: u64,
        /// Steps per coordinator tick (1, or [`SLOW_LOOP_STEPS`]).
        control_steps: u64,
    },
    /// A realtime case: every process on its own timer.
    Realtime {
        /// Transport (iceoryx2 or the timer floor).
        t: Transport,
        /// Vehicles.
        n: usize,
        /// Control rate, Hz.
        rate_hz: f64,
        /// Scenario steps.
        steps: u64,
    },
}

impl Case {
    /// The record of this case when it failed with `e`.
    pub fn failed(&self, e: &anyhow::Error) -> CaseRecord {
        match *self {
            Case::Lockstep {
                t,
                n,
                steps,
                control_steps,
            } => slow_loop(
                CaseRecord::failed(t, "lockstep", n, steps, e),
                control_steps,
            ),
            Case::Realtime {
                t,
                n,
                steps,
                rate_hz,
            } => {
                let mut r = CaseRecord::failed(t, "realtime", n, steps, e);
                r.rate_hz = Some(rate_hz);
                r
            }
        }
    }

    /// How the progress output names this case.
    pub fn label(&self) -> String {
        match self {
            Case::Lockstep {
                t,
                n,
                steps,
                control_steps: 1,
            } => format!("lockstep {} N={n} ({steps} steps)", t.name()),
            Case::Lockstep {
                t,
                n,
                steps,
                control_steps,
            } => format!(
                "lockstep {} N={n} ({steps} steps, coordinator every {control_steps})",
                t.name()
            ),
            Case::Realtime {
                t,
                n,
                rate_hz,
                steps,
            } => {
                format!("realtime {} {rate_hz} Hz N={n} ({steps} steps)", t.name())
            }
        }
    }

    /// Wall time its timers take, s (realtime; 0 for lockstep, which runs as fast as it goes).
    pub fn timer_s(&self) -> f64 {
        match *self {
            Case::Realtime { rate_hz, steps, .. } => steps as f64 / rate_hz,
            Case::Lockstep { .. } => 0.0,
        }
    }
}

/// The cases of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Fleet sizes of the lockstep cases, as asked for.
    pub ns: Vec<usize>,
    /// Every case, in run order within its kind: lockstep (every transport per N, then the
    /// slow loop), then realtime.
    pub cases: Vec<Case>,
}

impl Plan {
    /// The lockstep cases (run once per round) and the realtime ones (run once), each in plan
    /// order.
    pub fn split(&self) -> (Vec<&Case>, Vec<&Case>) {
        self.cases
            .iter()
            .partition(|c| matches!(c, Case::Lockstep { .. }))
    }

    /// Wall time of the realtime cases' timers, s.
    pub fn timers_s(&self) -> f64 {
        self.cases.iter().map(Case::timer_s).sum()
    }
}

/// Lockstep steps for N: about 0.3-1 s per round for the iceoryx2 case on this machine (the
/// faster baselines run the same steps); 100 with --quick.
pub fn lockstep_steps(n: usize, quick: bool) -> u64 {
    if quick {
        QUICK_LOCKSTEP_STEPS
    } else {
        (LOCKSTEP_STEPS.0 / n.max(1) as u64).clamp(LOCKSTEP_STEPS.1, LOCKSTEP_STEPS.2)
    }
}

/// Realtime steps of a case: `cycles` control periods for every process when that fits in
/// `budget_s` of wall time (1 kHz), otherwise as many as fit (100 Hz: 2000 periods in 20 s),
/// but never fewer than make the fleet's N + 1 processes count `cycles` wake-ups together.
pub fn realtime_steps(n: usize, rate_hz: f64, cycles: u64, budget_s: f64) -> u64 {
    let pooled = cycles.div_ceil(n as u64 + 1);
    let in_budget = ((rate_hz * budget_s) as u64).min(cycles);
    pooled.max(in_budget).max(1)
}

/// The cases `args` ask for; fleet sizes outside 1..=MAX_VEHICLES (or none) are bad input.
pub fn plan(args: &BenchArgs) -> Result<Plan> {
    let ns = match &args.n {
        Some(ns) => ns.clone(),
        None if args.full => DEFAULT_NS.iter().copied().chain([256]).collect(),
        None => DEFAULT_NS.to_vec(),
    };
    if ns.is_empty() {
        bail!(crate::BadInput("--n: give at least one fleet size".into()));
    }
    if let Some(bad) = ns
        .iter()
        .find(|&&n| n == 0 || n > shoal_ipc::protocol::MAX_VEHICLES)
    {
        return Err(crate::BadInput(format!(
            "--n {bad}: fleet sizes are 1..={}",
            shoal_ipc::protocol::MAX_VEHICLES
        ))
        .into());
    }
    let mut cases = Vec::new();
    for &n in &ns {
        let steps = lockstep_steps(n, args.quick);
        for t in Transport::ALL {
            cases.push(Case::Lockstep {
                t,
                n,
                steps,
                control_steps: 1,
            });
        }
    }
    // The slow formation loop, at N = 6 and 64 (or the largest N asked for).
    let mut slow: Vec<usize> = ns
        .iter()
        .copied()
        .filter(|n| SLOW_LOOP_NS.contains(n))
        .collect();
    if slow.is_empty() {
        slow.extend(ns.iter().copied().max());
    }
    for n in slow {
        let steps = lockstep_steps(n, args.quick) * SLOW_LOOP_STEPS;
        for t in [Transport::Iceoryx2, Transport::InProcess] {
            cases.push(Case::Lockstep {
                t,
                n,
                steps,
                control_steps: SLOW_LOOP_STEPS,
            });
        }
    }
    let (cycles, budget_s) = if args.full {
        (100_000, 200.0)
    } else {
        (10_000, 12.0)
    };
    for rate_hz in REALTIME_RATES_HZ {
        for n in REALTIME_NS {
            let steps = if args.quick {
                QUICK_REALTIME_STEPS
            } else {
                realtime_steps(n, rate_hz, cycles, budget_s)
            };
            for t in [Transport::Iceoryx2, Transport::TimerFloor] {
                cases.push(Case::Realtime {
                    t,
                    n,
                    rate_hz,
                    steps,
                });
            }
        }
    }
    Ok(Plan { ns, cases })
}
