//! What the benchmark records: one [`CaseRecord`] per case (a record of bench.json), the
//! [`Machine`] it ran on, the [`Transport`]s compared and a baseline coordinator's
//! [`CoordinatorResult`]; and the pure derivations between them: pooling per-process
//! percentiles ([`pool_max`]), a lockstep case's median round ([`median_round`]), the
//! `slow-loop` and `round-trip` records ([`slow_loop`], [`round_trips`]).

use serde::{Deserialize, Serialize};
use shoal_ipc::percentiles::Percentiles;

/// What a baseline coordinator reports on stdout (`result {json}`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CoordinatorResult {
    /// Measured ticks (intervals between consecutive command sends).
    pub ticks: u64,
    /// Wall time from the first to the last command send, s.
    pub loop_wall_s: f64,
    /// Tick-to-tick wall time.
    pub tick_us: Percentiles,
}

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
    /// One process, no IPC.
    InProcess,
    /// Realtime only: the same timer schedules with no work and no IPC.
    TimerFloor,
}

impl Transport {
    /// Every lockstep transport, in table order.
    pub const ALL: [Transport; 5] = [
        Transport::Iceoryx2,
        Transport::Uds,
        Transport::FloorPinned,
        Transport::FloorUnpinned,
        Transport::InProcess,
    ];

    /// Its name in bench.json.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Uds => "uds",
            Transport::FloorPinned => "futex-floor-pinned",
            Transport::FloorUnpinned => "futex-floor-unpinned",
            Transport::InProcess => "in-process",
            Transport::TimerFloor => "timer-floor",
        }
    }
}

/// One measured case (one record of bench.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseRecord {
    /// `iceoryx2`, `uds`, `futex-floor-pinned`, `futex-floor-unpinned`, `in-process`.
    pub transport: String,
    /// `lockstep`, `round-trip` (the N = 1 lockstep case), `slow-loop` (lockstep with the
    /// formation loop every [`SLOW_LOOP_STEPS`](super::plan::SLOW_LOOP_STEPS) steps) or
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
        let mut u: libc::utsname = unsafe { std::mem::zeroed() };
        let kernel = if unsafe { libc::uname(&mut u) } == 0 {
            // SAFETY: uname NUL-terminates its fields.
            unsafe { std::ffi::CStr::from_ptr(u.release.as_ptr()) }
                .to_string_lossy()
                .into_owned()
        } else {
            "unknown".into()
        };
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
            nproc: super::procs::cpus(),
            kernel,
            cpu_model,
            loadavg_start: loadavg_1min(),
            loadavg_end: 0.0,
        }
    }
}
