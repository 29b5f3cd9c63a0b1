//! The plan of a `shoal bench` run: which cases run ([`plan`]: the lockstep transports per
//! fleet size, the slow formation loop, the realtime rates), each with how many steps
//! ([`lockstep_steps`], [`realtime_steps`]), and how a case names itself in the progress
//! output and in a failed record ([`Case`]).

use crate::options::BenchOptions;
use crate::records::{slow_loop, CaseRecord, Transport};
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

/// `--full`: the large realtime fleet, at 100 Hz, for just its cycles (10^5 wake-ups over its
/// N + 1 processes: 390 steps), not the budget the small fleets fill.
const REALTIME_BIG_N: usize = 256;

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
    /// Its fleet size.
    pub fn n(&self) -> usize {
        match *self {
            Case::Lockstep { n, .. } | Case::Realtime { n, .. } => n,
        }
    }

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
    /// The realtime cases' rates and fleets, e.g. `100 Hz N = 6, 32; 1000 Hz N = 6, 32`.
    pub fn realtime_label(&self) -> String {
        let mut by_rate: Vec<(f64, Vec<usize>)> = Vec::new();
        for c in &self.cases {
            if let Case::Realtime { n, rate_hz, .. } = *c {
                match by_rate.iter_mut().find(|(r, _)| *r == rate_hz) {
                    Some((_, ns)) if ns.contains(&n) => {}
                    Some((_, ns)) => ns.push(n),
                    None => by_rate.push((rate_hz, vec![n])),
                }
            }
        }
        if by_rate.is_empty() {
            return "none".into();
        }
        by_rate
            .iter()
            .map(|(r, ns)| {
                let ns: Vec<String> = ns.iter().map(usize::to_string).collect();
                format!("{r} Hz N = {}", ns.join(", "))
            })
            .collect::<Vec<_>>()
            .join("; ")
    }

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
pub fn plan(args: &BenchOptions) -> Result<Plan> {
    let ns = match &args.n {
        Some(ns) => ns.clone(),
        None if args.full => DEFAULT_NS.iter().copied().chain([256]).collect(),
        None => DEFAULT_NS.to_vec(),
    };
    if ns.is_empty() {
        bail!(shoal_base::error::BadInput(
            "--n: give at least one fleet size".into()
        ));
    }
    if let Some(bad) = ns
        .iter()
        .find(|&&n| n == 0 || n > shoal_ipc::protocol::MAX_VEHICLES)
    {
        return Err(shoal_base::error::BadInput(format!(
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
    let realtime_ns = args.realtime_n.clone().unwrap_or(REALTIME_NS.to_vec());
    let max = shoal_ipc::protocol::MAX_VEHICLES;
    if let Some(bad) = realtime_ns.iter().find(|&&n| n == 0 || n > max) {
        return Err(shoal_base::error::BadInput(format!(
            "--realtime-n {bad}: fleet sizes are 1..={max}"
        ))
        .into());
    }
    for rate_hz in REALTIME_RATES_HZ {
        for &n in &realtime_ns {
            let steps = if args.quick {
                QUICK_REALTIME_STEPS
            } else {
                realtime_steps(n, rate_hz, cycles, budget_s)
            };
            for t in [
                Transport::Iceoryx2,
                Transport::Iceoryx2Unrecorded,
                Transport::TimerFloor,
            ] {
                cases.push(Case::Realtime {
                    t,
                    n,
                    rate_hz,
                    steps,
                });
            }
        }
    }
    if args.full && args.realtime_n.is_none() {
        let (n, rate_hz) = (REALTIME_BIG_N, REALTIME_RATES_HZ[0]);
        let steps = realtime_steps(n, rate_hz, cycles, 0.0);
        for t in [Transport::Iceoryx2, Transport::TimerFloor] {
            cases.push(Case::Realtime {
                t,
                n,
                rate_hz,
                steps,
            });
        }
    }
    Ok(Plan { ns, cases })
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_ipc::protocol::MAX_VEHICLES;

    /// The plan of `shoal bench ARGS`, for the flags these tests use (the command line's own
    /// parsing is the CLI's, tested there).
    fn plan_of(args: &[&str]) -> Result<Plan> {
        let mut o = BenchOptions::new(BenchOptions::DEFAULT_OUT);
        let list = |v: &str| Some(v.split(',').map(|x| x.parse().unwrap()).collect());
        let mut words = args.iter();
        while let Some(&word) = words.next() {
            match word {
                "--quick" => o.quick = true,
                "--full" => o.full = true,
                "--n" => o.n = list(words.next().unwrap()),
                "--realtime-n" => o.realtime_n = list(words.next().unwrap()),
                other => panic!("plan_of: no flag {other}"),
            }
        }
        plan(&o)
    }

    /// (transport, n, steps, control_steps) of the lockstep cases, in plan order.
    fn lockstep(p: &Plan) -> Vec<(Transport, usize, u64, u64)> {
        p.cases
            .iter()
            .filter_map(|c| match *c {
                Case::Lockstep {
                    t,
                    n,
                    steps,
                    control_steps,
                } => Some((t, n, steps, control_steps)),
                Case::Realtime { .. } => None,
            })
            .collect()
    }

    /// (transport, n, rate_hz, steps) of the realtime cases, in plan order.
    fn realtime(p: &Plan) -> Vec<(Transport, usize, f64, u64)> {
        p.cases
            .iter()
            .filter_map(|c| match *c {
                Case::Realtime {
                    t,
                    n,
                    rate_hz,
                    steps,
                } => Some((t, n, rate_hz, steps)),
                Case::Lockstep { .. } => None,
            })
            .collect()
    }

    /// Every lockstep transport at each of `ns` with `steps(n)`, N by N.
    fn every_transport(
        ns: &[usize],
        steps: impl Fn(usize) -> u64,
    ) -> Vec<(Transport, usize, u64, u64)> {
        ns.iter()
            .flat_map(|&n| Transport::ALL.map(|t| (t, n, steps(n), 1)))
            .collect()
    }

    fn slow(ns: &[usize], quick: bool) -> Vec<(Transport, usize, u64, u64)> {
        ns.iter()
            .flat_map(|&n| {
                [Transport::Iceoryx2, Transport::InProcess].map(|t| {
                    (
                        t,
                        n,
                        lockstep_steps(n, quick) * SLOW_LOOP_STEPS,
                        SLOW_LOOP_STEPS,
                    )
                })
            })
            .collect()
    }

    /// The realtime cases: iceoryx2 and the timer floor at 100 Hz and 1 kHz, N = 6 and 32,
    /// with `steps[(rate, n)]` steps.
    fn realtime_cases(steps: [[u64; 2]; 2]) -> Vec<(Transport, usize, f64, u64)> {
        let mut out = Vec::new();
        for (i, rate_hz) in [100.0, 1000.0].into_iter().enumerate() {
            for (j, n) in [6, 32].into_iter().enumerate() {
                for t in [
                    Transport::Iceoryx2,
                    Transport::Iceoryx2Unrecorded,
                    Transport::TimerFloor,
                ] {
                    out.push((t, n, rate_hz, steps[i][j]));
                }
            }
        }
        out
    }

    #[test]
    fn the_default_plan_runs_every_transport_at_1_3_6_16_64_then_the_slow_loop_at_6_and_64_then_realtime(
    ) {
        let p = plan_of(&[]).unwrap();
        assert_eq!(p.ns, vec![1, 3, 6, 16, 64]);
        let mut want = every_transport(&p.ns, |n| lockstep_steps(n, false));
        want.extend(slow(&[6, 64], false));
        assert_eq!(lockstep(&p), want);
        assert_eq!(
            realtime(&p),
            realtime_cases([[1429, 1200], [10_000, 10_000]])
        );
        assert_eq!(p.cases.len(), 30 + 4 + 12);
        // Lockstep first: the rounds run before the realtime cases.
        let (l, r) = p.split();
        assert_eq!((l.len(), r.len()), (34, 12));
        assert_eq!(p.cases[..34].iter().collect::<Vec<_>>(), l);
        // (1429 + 1200) / 100 Hz + 2 x 10 000 / 1 kHz, for iceoryx2 with and without the
        // replay record and the timer floor.
        assert!(
            (p.timers_s() - 3.0 * (26.29 + 20.0)).abs() < 1e-9,
            "{}",
            p.timers_s()
        );
    }

    #[test]
    fn the_full_plan_adds_n_256_ten_times_the_realtime_cycles_and_a_256_vehicle_realtime_fleet() {
        let p = plan_of(&["--full"]).unwrap();
        assert_eq!(p.ns, vec![1, 3, 6, 16, 64, 256]);
        let mut want = every_transport(&p.ns, |n| lockstep_steps(n, false));
        want.extend(slow(&[6, 64], false));
        assert_eq!(lockstep(&p), want);
        let mut want = realtime_cases([[20_000, 20_000], [100_000, 100_000]]);
        // 10^5 wake-ups over 257 processes: 390 steps at 100 Hz, with its timer floor.
        want.push((Transport::Iceoryx2, 256, 100.0, 390));
        want.push((Transport::TimerFloor, 256, 100.0, 390));
        assert_eq!(realtime(&p), want);
        assert!((p.timers_s() - 3.0 * (400.0 + 200.0) - 2.0 * 3.9).abs() < 1e-9);
        assert_eq!(
            p.realtime_label(),
            "100 Hz N = 6, 32, 256; 1000 Hz N = 6, 32"
        );
        assert_eq!(
            plan_of(&[]).unwrap().realtime_label(),
            "100 Hz N = 6, 32; 1000 Hz N = 6, 32"
        );
    }

    #[test]
    fn the_quick_plan_runs_every_transport_once_per_n() {
        let p = plan_of(&["--quick"]).unwrap();
        assert_eq!(p.ns, vec![1, 3, 6, 16, 64]);
        let cases = lockstep(&p);
        for n in [1, 3, 6, 16, 64] {
            for t in Transport::ALL {
                let found: Vec<_> = cases
                    .iter()
                    .filter(|c| c.0 == t && c.1 == n && c.3 == 1)
                    .collect();
                assert_eq!(found, vec![&(t, n, 100, 1)], "{t:?} N = {n}");
            }
        }
        assert_eq!(cases[30..], slow(&[6, 64], true)[..]);
        assert_eq!(cases[30].2, 1000, "quick slow loop: 100 ticks of 10 steps");
        assert_eq!(realtime(&p), realtime_cases([[50, 50], [50, 50]]));
    }

    #[test]
    fn a_list_of_n_replaces_the_default_fleets_in_its_order() {
        let p = plan_of(&["--n", "16,3"]).unwrap();
        assert_eq!(p.ns, vec![16, 3]);
        let mut want = every_transport(&[16, 3], |n| lockstep_steps(n, false));
        // Neither 6 nor 64 asked for: the slow loop at the largest N.
        want.extend(slow(&[16], false));
        assert_eq!(lockstep(&p), want);
        // The realtime cases do not depend on --n.
        assert_eq!(realtime(&p), realtime(&plan_of(&[]).unwrap()));
    }

    #[test]
    fn realtime_n_replaces_the_realtime_fleets_and_is_checked() {
        let p = plan_of(&["--realtime-n", "256"]).unwrap();
        let rt = realtime(&p);
        assert_eq!(rt.len(), 6, "{rt:?}");
        assert!(rt.iter().all(|c| c.1 == 256));
        // 100 Hz for 12 s: 1200 steps (more than 10^4 cycles need over 257 processes).
        assert_eq!(rt[0], (Transport::Iceoryx2, 256, 100.0, 1200));
        // --full with its own list: no extra 256-vehicle fleet.
        let full = plan_of(&["--full", "--realtime-n", "6"]).unwrap();
        assert!(realtime(&full).iter().all(|c| c.1 == 6));
        for bad in ["0", "70000"] {
            let e = plan_of(&["--realtime-n", bad]).unwrap_err();
            assert_eq!(shoal_base::error::exit_code_for(&e), 2, "{e:#}");
            assert!(
                format!("{e}").starts_with(&format!("--realtime-n {bad}:")),
                "{e}"
            );
        }
    }

    #[test]
    fn the_slow_loop_runs_at_each_of_6_and_64_asked_for_in_the_lists_order() {
        let p = plan_of(&["--n", "64,1,6", "--full"]).unwrap();
        assert_eq!(p.ns, vec![64, 1, 6], "--n wins over --full's fleets");
        let slow_ns: Vec<usize> = lockstep(&p)
            .iter()
            .filter(|c| c.3 == SLOW_LOOP_STEPS)
            .map(|c| c.1)
            .collect();
        assert_eq!(slow_ns, vec![64, 64, 6, 6]);
        let p = plan_of(&["--n", "1"]).unwrap();
        assert_eq!(lockstep(&p)[6..], slow(&[1], false)[..]);
    }

    #[test]
    fn fleet_sizes_of_0_or_above_max_vehicles_or_none_are_bad_input() {
        let too_many = (MAX_VEHICLES + 1).to_string();
        let too_many_said = format!("--n {too_many}:");
        for (n, said) in [
            ("0", "--n 0:"),
            ("3,0", "--n 0:"),
            (too_many.as_str(), too_many_said.as_str()),
        ] {
            let e = plan_of(&["--n", n]).unwrap_err();
            assert_eq!(shoal_base::error::exit_code_for(&e), 2, "{e:#}");
            assert!(format!("{e}").starts_with(said), "{e}");
        }
        let mut args = BenchOptions::new(BenchOptions::DEFAULT_OUT);
        args.n = Some(Vec::new());
        let e = plan(&args).unwrap_err();
        assert_eq!(shoal_base::error::exit_code_for(&e), 2);
        assert_eq!(format!("{e}"), "--n: give at least one fleet size");
        let top = plan_of(&["--n", &MAX_VEHICLES.to_string()]).unwrap();
        assert_eq!(top.ns, vec![MAX_VEHICLES]);
    }

    #[test]
    fn lockstep_steps_fall_with_n_within_their_bounds_and_are_100_with_quick() {
        let (_, least, most) = LOCKSTEP_STEPS;
        let mut previous = u64::MAX;
        for n in 0..=MAX_VEHICLES {
            let steps = lockstep_steps(n, false);
            assert!((least..=most).contains(&steps), "N = {n}: {steps}");
            assert!(steps <= previous, "N = {n}: {steps} > {previous}");
            previous = steps;
            assert_eq!(lockstep_steps(n, true), 100);
        }
        let at = |n| lockstep_steps(n, false);
        assert_eq!(
            [at(1), at(2), at(3), at(64), at(100), at(256)],
            [30_000, 30_000, 20_000, 937, 600, 600]
        );
    }

    #[test]
    fn realtime_steps_fill_the_budget_but_count_the_cycles_over_the_whole_fleet() {
        // 100 Hz, 12 s: 1200 steps fit; 7 processes need 1429 steps for 10 000 wake-ups.
        assert_eq!(realtime_steps(6, 100.0, 10_000, 12.0), 1429);
        // 33 processes need only 304: the budget decides.
        assert_eq!(realtime_steps(32, 100.0, 10_000, 12.0), 1200);
        // 1 kHz: 12 000 would fit, capped at the cycles asked for.
        assert_eq!(realtime_steps(6, 1000.0, 10_000, 12.0), 10_000);
        // Never zero steps.
        assert_eq!(realtime_steps(6, 100.0, 0, 0.0), 1);
        assert_eq!(realtime_steps(6, 0.5, 1, 1.0), 1);
    }

    #[test]
    fn a_failed_case_keeps_what_it_was_with_zero_figures_and_the_whole_error() {
        let e = anyhow::anyhow!("no ready line").context("coordinator");
        let slow = Case::Lockstep {
            t: Transport::Iceoryx2,
            n: 6,
            steps: 6000,
            control_steps: SLOW_LOOP_STEPS,
        };
        let r = slow.failed(&e);
        assert_eq!(
            (r.transport.as_str(), r.mode.as_str()),
            ("iceoryx2", "slow-loop")
        );
        assert_eq!((r.n, r.steps, r.control_steps), (6, 6000, SLOW_LOOP_STEPS));
        assert_eq!(r.error.as_deref(), Some("coordinator: no ready line"));
        assert_eq!(
            (r.ticks, r.ticks_per_s, r.p50_us, r.samples),
            (0, 0.0, 0.0, 0)
        );
        let plain = Case::Lockstep {
            t: Transport::Uds,
            n: 1,
            steps: 100,
            control_steps: 1,
        };
        assert_eq!(plain.failed(&e).mode, "lockstep");
        let rt = Case::Realtime {
            t: Transport::TimerFloor,
            n: 32,
            rate_hz: 1000.0,
            steps: 50,
        };
        let r = rt.failed(&e);
        assert_eq!(
            (r.transport.as_str(), r.mode.as_str()),
            ("timer-floor", "realtime")
        );
        assert_eq!((r.n, r.steps, r.rate_hz), (32, 50, Some(1000.0)));
        assert_eq!((r.cycles, r.missed_deadlines), (None, None));
    }

    #[test]
    fn labels_name_the_kind_transport_fleet_and_steps() {
        let p = plan_of(&["--quick", "--n", "6"]).unwrap();
        let labels: Vec<String> = p.cases.iter().map(Case::label).collect();
        assert_eq!(labels[0], "lockstep iceoryx2 N=6 (100 steps)");
        assert_eq!(labels[4], "lockstep futex-floor-split N=6 (100 steps)");
        assert_eq!(labels[5], "lockstep in-process N=6 (100 steps)");
        assert_eq!(
            labels[6],
            "lockstep iceoryx2 N=6 (1000 steps, coordinator every 10)"
        );
        assert_eq!(labels[8], "realtime iceoryx2 100 Hz N=6 (50 steps)");
        assert_eq!(
            labels.last().map(String::as_str),
            Some("realtime timer-floor 1000 Hz N=32 (50 steps)")
        );
    }
}
