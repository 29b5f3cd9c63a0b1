//! What the benchmark records: one [`CaseRecord`] per case (a record of bench.json), the
//! [`Machine`] it ran on, the [`Transport`]s compared and a baseline coordinator's
//! [`CoordinatorResult`]; and the pure derivations between them: pooling per-process
//! percentiles ([`pool_max`]), a lockstep case's median round ([`median_round`]), the
//! `slow-loop` and `round-trip` records ([`slow_loop`], [`round_trips`]).

use serde::{Deserialize, Serialize};
use shoal_ipc::percentiles::Percentiles;

/// The transports compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// Shoal's real path.
    Iceoryx2,
    /// Unix datagram sockets.
    Uds,
    /// Futexes, all processes on one CPU.
    FloorPinned,
    /// Futexes, placement left to the scheduler.
    FloorUnpinned,
    /// Futexes, the fleet split over the CPUs (`--pin spread`: the coordinator on CPU 0, each
    /// CPU its share of the vehicles): one cross-CPU wake-up per CPU and tick, not per vehicle.
    FloorSplit,
    /// One process, no IPC.
    InProcess,
    /// Realtime only: the same timer schedules with no work and no IPC.
    TimerFloor,
    /// Realtime only: Shoal's real path without the replay record (`--no-replay-record`):
    /// beside `iceoryx2`, what recording for `shoal replay` costs.
    Iceoryx2Unrecorded,
}

impl Transport {
    /// Every lockstep transport, in table order.
    pub const ALL: [Transport; 6] = [
        Transport::Iceoryx2,
        Transport::Uds,
        Transport::FloorPinned,
        Transport::FloorUnpinned,
        Transport::FloorSplit,
        Transport::InProcess,
    ];

    /// Its name in bench.json.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Uds => "uds",
            Transport::FloorPinned => "futex-floor-pinned",
            Transport::FloorUnpinned => "futex-floor-unpinned",
            Transport::FloorSplit => "futex-floor-split",
            Transport::InProcess => "in-process",
            Transport::TimerFloor => "timer-floor",
            Transport::Iceoryx2Unrecorded => "iceoryx2-unrecorded",
        }
    }
}

/// One measured case (one record of bench.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseRecord {
    /// `iceoryx2`, `uds`, `futex-floor-pinned`, `futex-floor-unpinned`, `in-process`.
    pub transport: String,
    /// `lockstep`, `round-trip` (the N = 1 lockstep case), `slow-loop` (lockstep with the
    /// formation loop every [`SLOW_LOOP_STEPS`](crate::plan::SLOW_LOOP_STEPS) steps) or
    /// `realtime`.
    pub mode: String,
    /// Steps per coordinator tick (`control_period_s / dt_s`); 1 but for `slow-loop`.
    #[serde(default = "one")]
    pub control_steps: u64,
    /// Vehicles.
    pub n: usize,
    /// Scenario steps (ticks 0..=steps).
    pub steps: u64,
    /// Ticks counted by the coordinator.
    pub ticks: u64,
    /// Lockstep: ticks per wall second; realtime: achieved tick rate of the coordinator.
    pub ticks_per_s: f64,
    /// Lockstep: tick-to-tick wall time; realtime: wake-up lateness, pooled. Median, us.
    pub p50_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// 99.9th percentile, us.
    pub p999_us: f64,
    /// Largest, us.
    pub max_us: f64,
    /// Latency samples behind the percentiles.
    pub samples: u64,
    /// User + system CPU time of all the case's processes per tick, us.
    pub cpu_us_per_tick: f64,
    /// CPU placement (`none`, `one-cpu`, `spread`).
    pub pin: String,
    /// Realtime: control rate, Hz.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub rate_hz: Option<f64>,
    /// Realtime: `--time-scale`.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub time_scale: Option<f64>,
    /// Realtime: timer cycles counted over all processes.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub cycles: Option<u64>,
    /// Realtime: wake-ups later than one period, summed over all processes.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub missed_deadlines: Option<u64>,
    /// Lockstep: ticks per wall second of each round, in run order; the record's other figures
    /// are those of the median round.
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub round_ticks_per_s: Vec<f64>,
    /// Shoal's lockstep cases: spawn of the first process to every process connected, s.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub startup_s: Option<f64>,
    /// Shoal's lockstep cases: the processes' resident memory once all had connected.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub memory: Option<shoal_records::summary::FleetMemory>,
    /// Why the case failed (its numbers are then 0).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub error: Option<String>,
    /// (us, quantile) points for the CDF plots.
    #[serde(skip)]
    pub cdf: Vec<(f64, f64)>,
}

impl CaseRecord {
    /// A lockstep record from tick latency percentiles (rates filled by the caller).
    pub fn lockstep(t: Transport, n: usize, steps: u64, p: &Percentiles) -> Self {
        Self {
            transport: t.name().into(),
            mode: "lockstep".into(),
            n,
            steps,
            ticks: p.count,
            ticks_per_s: 0.0,
            p50_us: p.p50,
            p99_us: p.p99,
            p999_us: p.p999,
            max_us: p.max,
            samples: p.count,
            cpu_us_per_tick: 0.0,
            control_steps: 1,
            pin: "none".into(),
            rate_hz: None,
            time_scale: None,
            cycles: None,
            missed_deadlines: None,
            round_ticks_per_s: Vec::new(),
            startup_s: None,
            memory: None,
            error: None,
            cdf: p.cdf.clone(),
        }
    }

    /// A realtime record from each process's wake-up lateness (pooled with [`pool_max`]) and
    /// the missed deadlines summed over them (rates and placement filled by the caller).
    pub fn realtime(
        t: Transport,
        n: usize,
        steps: u64,
        rate_hz: f64,
        per_process: &[&Percentiles],
        missed_deadlines: u64,
    ) -> Self {
        let mut r = Self::lockstep(t, n, steps, &pool_max(per_process));
        r.mode = "realtime".into();
        r.rate_hz = Some(rate_hz);
        r.cycles = Some(per_process.iter().map(|p| p.count).sum());
        r.missed_deadlines = Some(missed_deadlines);
        r
    }

    /// The record of a case of `mode` that failed with `e`: zero figures and the error's chain.
    pub fn failed(t: Transport, mode: &str, n: usize, steps: u64, e: &anyhow::Error) -> Self {
        let mut r = Self::lockstep(t, n, steps, &Percentiles::default());
        r.mode = mode.into();
        r.error = Some(format!("{e:#}"));
        r
    }
}

/// `control_steps` of records written before the slow loop existed.
fn one() -> u64 {
    1
}

/// Marks a lockstep record as a `slow-loop` one when the coordinator ran every
/// `control_steps` steps.
pub fn slow_loop(mut r: CaseRecord, control_steps: u64) -> CaseRecord {
    if control_steps > 1 {
        r.mode = "slow-loop".into();
        r.control_steps = control_steps;
    }
    r
}

/// The 1:1 round trip is the N = 1 lockstep tick: a `round-trip` copy of every N = 1
/// `lockstep` record (failed ones too, so that the table shows the failure).
pub fn round_trips(records: &[CaseRecord]) -> Vec<CaseRecord> {
    records
        .iter()
        .filter(|r| r.mode == "lockstep" && r.n == 1)
        .map(|r| CaseRecord {
            mode: "round-trip".into(),
            ..r.clone()
        })
        .collect()
}

/// Pools per-process percentiles conservatively: each pooled percentile (and each CDF point)
/// is the maximum of the processes' values at that quantile, an upper bound of the pooled
/// distribution's quantile.
pub fn pool_max(parts: &[&Percentiles]) -> Percentiles {
    let max_of =
        |f: &dyn Fn(&Percentiles) -> f64| parts.iter().map(|p| f(p)).fold(0.0_f64, f64::max);
    let mut cdf: Vec<(f64, f64)> = Vec::new();
    if let Some(first) = parts.iter().find(|p| !p.cdf.is_empty()) {
        for (i, &(_, q)) in first.cdf.iter().enumerate() {
            let us = parts
                .iter()
                .filter_map(|p| p.cdf.get(i))
                .map(|&(us, _)| us)
                .fold(0.0_f64, f64::max);
            cdf.push((us, q));
        }
    }
    Percentiles {
        count: parts.iter().map(|p| p.count).sum(),
        p50: max_of(&|p| p.p50),
        p99: max_of(&|p| p.p99),
        p999: max_of(&|p| p.p999),
        max: max_of(&|p| p.max),
        cdf,
    }
}

/// One record of a lockstep case from its rounds (in run order): the round with the median
/// rate (the lower middle one of an even count), carrying every round's rate. A failed round
/// fails the case.
pub fn median_round(mut runs: Vec<CaseRecord>) -> Option<CaseRecord> {
    let total = runs.len();
    if let Some(i) = runs.iter().position(|r| r.error.is_some()) {
        let mut r = runs.swap_remove(i);
        if total > 1 {
            r.error = r.error.map(|e| format!("round {} of {total}: {e}", i + 1));
        }
        return Some(r);
    }
    let rates: Vec<f64> = runs.iter().map(|r| r.ticks_per_s).collect();
    let mut r = runs.swap_remove(median_index(&rates)?);
    r.round_ticks_per_s = rates;
    Some(r)
}

/// Index of the median of `xs` (the lower middle one of an even count); None if empty.
pub fn median_index(xs: &[f64]) -> Option<usize> {
    let mut order: Vec<usize> = (0..xs.len()).collect();
    order.sort_by(|&a, &b| xs[a].total_cmp(&xs[b]));
    order.get(xs.len().checked_sub(1)? / 2).copied()
}

/// Machine facts recorded with the results.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Machine {
    /// CPUs available.
    pub nproc: usize,
    /// `uname -r`.
    pub kernel: String,
    /// `model name` of /proc/cpuinfo.
    pub cpu_model: String,
    /// 1-minute load average when the bench started (other work on the machine skews
    /// every figure).
    pub loadavg_start: f64,
    /// 1-minute load average when the bench ended.
    pub loadavg_end: f64,
}

/// The 1-minute load average (0 if unreadable).
pub fn loadavg_1min() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|w| w.parse().ok()))
        .unwrap_or(0.0)
}

impl Machine {
    /// This machine, now (`loadavg_end` is filled at the end of the run).
    pub fn probe() -> Self {
        let kernel = shoal_ipc::process::kernel_release();
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_owned())
            })
            .unwrap_or_else(|| "unknown".into());
        Self {
            nproc: shoal_ipc::sched::cpus(),
            kernel,
            cpu_model,
            loadavg_start: loadavg_1min(),
            loadavg_end: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_ipc::percentiles::histogram;

    /// A lockstep record of `rate` ticks/s (p50 = the rate, to tell records apart).
    fn run(rate: f64) -> CaseRecord {
        let mut r = CaseRecord::lockstep(Transport::Uds, 3, 100, &Percentiles::default());
        r.ticks_per_s = rate;
        r.p50_us = rate;
        r
    }

    fn failed(why: &str) -> CaseRecord {
        CaseRecord::failed(
            Transport::Uds,
            "lockstep",
            3,
            100,
            &anyhow::anyhow!("{why}"),
        )
    }

    /// Percentiles of `ns` samples, from a real histogram.
    fn percentiles_of(ns: impl IntoIterator<Item = u64>) -> Percentiles {
        let mut h = histogram().unwrap();
        for x in ns {
            h.record(x).unwrap();
        }
        Percentiles::from_ns(&h)
    }

    #[test]
    fn the_median_of_an_odd_count_is_its_middle_and_of_an_even_count_its_lower_middle() {
        assert_eq!(median_index(&[30.0, 10.0, 20.0]), Some(2));
        assert_eq!(median_index(&[40.0, 10.0, 30.0, 20.0]), Some(3));
        assert_eq!(median_index(&[5.0]), Some(0));
        assert_eq!(median_index(&[]), None);
    }

    #[test]
    fn a_lockstep_case_reports_its_median_round_with_every_rounds_rate_in_run_order() {
        let r = median_round(vec![run(300.0), run(100.0), run(200.0)]).unwrap();
        assert_eq!(r.ticks_per_s, 200.0);
        assert_eq!(
            r.p50_us, 200.0,
            "the median round's other figures come with it"
        );
        assert_eq!(r.round_ticks_per_s, vec![300.0, 100.0, 200.0]);
        let r = median_round(vec![run(400.0), run(100.0), run(300.0), run(200.0)]).unwrap();
        assert_eq!(r.ticks_per_s, 200.0, "lower middle of 100, 200, 300, 400");
        assert_eq!(r.round_ticks_per_s, vec![400.0, 100.0, 300.0, 200.0]);
        assert!(median_round(Vec::new()).is_none());
    }

    #[test]
    fn a_failed_round_fails_the_case_and_says_which_round() {
        let r = median_round(vec![run(300.0), failed("timed out"), run(200.0)]).unwrap();
        assert_eq!(r.error.as_deref(), Some("round 2 of 3: timed out"));
        assert_eq!(r.ticks_per_s, 0.0);
        assert!(r.round_ticks_per_s.is_empty());
        let r = median_round(vec![failed("timed out")]).unwrap();
        assert_eq!(
            r.error.as_deref(),
            Some("timed out"),
            "one round: no round number"
        );
    }

    #[test]
    fn pool_max_is_an_upper_bound_of_the_pooled_distributions_percentiles() {
        // Two processes: a fast one (1-1000 us) and a slow one (0.5-5 ms), fewer samples.
        let fast: Vec<u64> = (1..=10_000).map(|i| i * 100).collect();
        let slow: Vec<u64> = (1..=1_000).map(|i| 500_000 + i * 4_500).collect();
        let a = percentiles_of(fast.iter().copied());
        let b = percentiles_of(slow.iter().copied());
        let pooled = percentiles_of(fast.iter().chain(&slow).copied());
        let bound = pool_max(&[&a, &b]);
        assert_eq!(bound.count, 11_000);
        assert_eq!(bound.count, pooled.count);
        for (name, got, truth) in [
            ("p50", bound.p50, pooled.p50),
            ("p99", bound.p99, pooled.p99),
            ("p999", bound.p999, pooled.p999),
            ("max", bound.max, pooled.max),
        ] {
            assert!(got >= truth, "{name}: {got} < {truth}");
        }
        // The bound is the worse process's value, not a sum or a mean.
        assert_eq!(bound.p50, b.p50);
        assert_eq!(bound.max, b.max);
        assert_eq!(bound.cdf.len(), a.cdf.len());
        for ((us, q), (truth_us, truth_q)) in bound.cdf.iter().zip(&pooled.cdf) {
            assert_eq!(q, truth_q);
            assert!(us >= truth_us, "at q = {q}: {us} < {truth_us}");
        }
    }

    #[test]
    fn pooling_nothing_gives_zeros_and_one_process_gives_itself() {
        assert_eq!(pool_max(&[]), Percentiles::default());
        let a = percentiles_of([1_000, 2_000, 3_000]);
        assert_eq!(pool_max(&[&a]), a);
    }

    #[test]
    fn a_realtime_record_pools_the_processes_and_counts_their_cycles_and_misses() {
        let a = percentiles_of([10_000; 100]);
        let b = percentiles_of([30_000; 50]);
        let r = CaseRecord::realtime(Transport::TimerFloor, 1, 100, 1000.0, &[&a, &b], 7);
        assert_eq!(r.mode, "realtime");
        assert_eq!(r.transport, "timer-floor");
        assert_eq!(
            (r.cycles, r.missed_deadlines, r.rate_hz),
            (Some(150), Some(7), Some(1000.0))
        );
        assert_eq!((r.samples, r.p50_us), (150, b.p50));
        assert_eq!(r.cdf, pool_max(&[&a, &b]).cdf);
    }

    #[test]
    fn only_a_coordinator_every_few_steps_makes_a_slow_loop_record() {
        let r = slow_loop(run(100.0), 1);
        assert_eq!((r.mode.as_str(), r.control_steps), ("lockstep", 1));
        let r = slow_loop(run(100.0), 10);
        assert_eq!((r.mode.as_str(), r.control_steps), ("slow-loop", 10));
        assert_eq!(r.ticks_per_s, 100.0);
    }

    #[test]
    fn the_round_trip_is_a_copy_of_each_n_1_lockstep_record_failed_ones_too() {
        let mut one = run(5000.0);
        one.n = 1;
        let mut one_failed = failed("boom");
        one_failed.n = 1;
        let mut one_slow = slow_loop(run(10.0), 10);
        one_slow.n = 1;
        let records = [one.clone(), run(100.0), one_failed.clone(), one_slow];
        let trips = round_trips(&records);
        assert_eq!(trips.len(), 2);
        assert_eq!(
            trips[0],
            CaseRecord {
                mode: "round-trip".into(),
                ..one
            }
        );
        assert_eq!(trips[1].error.as_deref(), Some("boom"));
        assert!(trips.iter().all(|t| t.mode == "round-trip"));
    }

    #[test]
    fn a_case_record_survives_bench_json_but_its_cdf_points_do_not() {
        let mut r = CaseRecord::realtime(
            Transport::Iceoryx2,
            6,
            1429,
            100.0,
            &[&percentiles_of(1..=1000)],
            2,
        );
        r.time_scale = Some(1.0);
        r.round_ticks_per_s = vec![99.5];
        r.error = Some("x".into());
        assert!(!r.cdf.is_empty());
        let json = serde_json::to_string(&r).unwrap();
        assert!(!json.contains("cdf"), "{json}");
        let back: CaseRecord = serde_json::from_str(&json).unwrap();
        assert_eq!(
            back,
            CaseRecord {
                cdf: Vec::new(),
                ..r
            }
        );
    }

    #[test]
    fn a_lockstep_record_in_bench_json_has_no_realtime_fields_and_reads_back_without_control_steps()
    {
        let json = serde_json::to_value(run(100.0)).unwrap();
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        let mut want = [
            "transport",
            "mode",
            "control_steps",
            "n",
            "steps",
            "ticks",
            "ticks_per_s",
            "p50_us",
            "p99_us",
            "p999_us",
            "max_us",
            "samples",
            "cpu_us_per_tick",
            "pin",
        ];
        let mut keys = keys;
        keys.sort_unstable();
        want.sort_unstable();
        assert_eq!(keys, want);
        // A record of a bench.json from before the slow loop.
        let mut old = json;
        old.as_object_mut().unwrap().remove("control_steps");
        let back: CaseRecord = serde_json::from_value(old).unwrap();
        assert_eq!(back.control_steps, 1);
    }

    #[test]
    fn transports_have_the_names_bench_json_uses_and_all_lists_the_lockstep_ones_in_table_order() {
        let names: Vec<&str> = Transport::ALL.iter().map(|t| t.name()).collect();
        assert_eq!(
            names,
            [
                "iceoryx2",
                "uds",
                "futex-floor-pinned",
                "futex-floor-unpinned",
                "futex-floor-split",
                "in-process"
            ]
        );
        assert_eq!(Transport::TimerFloor.name(), "timer-floor");
    }

    #[test]
    fn the_machine_probe_finds_at_least_one_cpu_and_a_kernel() {
        let m = Machine::probe();
        assert!(m.nproc >= 1);
        assert!(!m.kernel.is_empty());
        assert!(m.loadavg_start >= 0.0);
        assert_eq!(m.loadavg_end, 0.0);
    }
}
