//! `shoal bench`: lockstep and realtime benchmarks of Shoal's exchange against baselines,
//! measured side by side in one run (issue "Latency and timing benchmarks").
//!
//! Lockstep, for each N: Shoal's real iceoryx2 path (`shoal run --mode lockstep`), a
//! Unix-domain-socket baseline of the same exchange (`uds`), the futex floor (`floor`) pinned
//! to one CPU and unpinned, and in-process (`sim::run_in_process`, no IPC). The N = 1 cases are
//! the 1:1 round trip. Realtime: wake-up lateness (jitter) and missed deadlines of
//! `shoal run --mode realtime` at 100 Hz and 1 kHz, beside the timer floor (`timer`: the same
//! schedules with no work and no IPC). Results: `bench.json`, `bench.md` and CDF
//! plots in `--out` (`report`).
//!
//! The baselines' processes are `shoal bench-child ROLE ...` of the running executable
//! ([`child_main`]); every process is killed and reaped on every path (`procs::ChildSet`).

mod cdf;
mod floor;
mod iox;
mod procs;
mod report;
mod timer;
mod uds;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use shoal_core::scenario::Scenario;
use shoal_ipc::percentiles::{histogram, Percentiles};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// Arguments of `shoal bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Results directory for bench.json, bench.md and plots (a previous bench directory there
    /// is replaced; any other non-empty directory is refused).
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// Longer runs (10^5 realtime cycles per case) and N = 256.
    #[arg(long)]
    pub full: bool,
    /// Tiny durations (a smoke test of the harness; the figures mean little).
    #[arg(long, conflicts_with = "full")]
    pub quick: bool,
    /// Fleet sizes of the lockstep cases, comma separated (default 1,3,6,16,64; +256 with --full).
    #[arg(long, value_delimiter = ',')]
    pub n: Option<Vec<usize>>,
    /// CPU placement of the iceoryx2 and UDS processes, as `shoal run --pin` (auto: one-cpu
    /// for lockstep, none for realtime; the futex floor is always measured both pinned to one
    /// CPU and unpinned).
    #[arg(long, value_enum, default_value_t = crate::supervise::Pin::Auto)]
    pub pin: crate::supervise::Pin,
    /// Rounds of the lockstep cases: every lockstep case runs once per round, round after
    /// round, and reports its median round; ratios are the median of the ratios within a
    /// round (cases of one round ran seconds apart), with their range. Default 3, 1 with
    /// --quick.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=99))]
    pub rounds: Option<u32>,
}

impl BenchArgs {
    /// Rounds of the lockstep cases (see `--rounds`).
    pub fn rounds(&self) -> u32 {
        self.rounds.unwrap_or(if self.quick { 1 } else { 3 })
    }
}

/// Arguments of the hidden `shoal bench-child` (processes of the baselines).
#[derive(Debug, Clone, clap::Args)]
pub struct ChildArgs {
    /// Which child: uds-coordinator, uds-vehicle, floor-coordinator, floor-vehicle.
    pub role: String,
    /// Scenario (UDS children).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Fleet size (floor children).
    #[arg(long, default_value_t = 1)]
    pub n: usize,
    /// Steps: ticks 0..=steps (floor children).
    #[arg(long, default_value_t = 0)]
    pub steps: u64,
    /// Vehicle id, 1..N.
    #[arg(long, default_value_t = 0)]
    pub id: u32,
    /// Base of the abstract socket names (UDS children).
    #[arg(long)]
    pub socket: Option<String>,
    /// Row file to write (UDS children).
    #[arg(long)]
    pub rows: Option<PathBuf>,
    /// Inherited memfd of the shared page (floor children).
    #[arg(long)]
    pub shm_fd: Option<i32>,
    /// Pin this process to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Control rate, Hz (timer floor).
    #[arg(long)]
    pub rate_hz: Option<f64>,
}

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
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CaseRecord {
    /// `iceoryx2`, `uds`, `futex-floor-pinned`, `futex-floor-unpinned`, `in-process`.
    pub transport: String,
    /// `lockstep`, `round-trip` (the N = 1 lockstep case), `slow-loop` (lockstep with the
    /// formation loop every [`SLOW_LOOP_STEPS`] steps) or `realtime`.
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

    /// A realtime record from each process's wake-up lateness (pooled with `pool_max`) and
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

    fn failed(t: Transport, mode: &str, n: usize, steps: u64, e: &anyhow::Error) -> Self {
        let mut r = Self::lockstep(t, n, steps, &Percentiles::default());
        r.mode = mode.into();
        r.error = Some(format!("{e:#}"));
        r
    }
}

fn one() -> u64 {
    1
}

/// Steps per coordinator tick of the `slow-loop` cases: the formation loop at a tenth of the
/// vehicles' rate (each vehicle integrates and runs its orientation loop every step, holding
/// its command in between), the lever for a control period longer than dt.
pub const SLOW_LOOP_STEPS: u64 = 10;

/// Pools per-process percentiles conservatively: each pooled percentile (and each CDF point)
/// is the maximum of the processes' values at that quantile, an upper bound of the pooled
/// distribution's quantile.
fn pool_max(parts: &[&Percentiles]) -> Percentiles {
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
fn loadavg_1min() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|w| w.parse().ok()))
        .unwrap_or(0.0)
}

impl Machine {
    fn probe() -> Self {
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
            nproc: procs::cpus(),
            kernel,
            cpu_model,
            loadavg_start: loadavg_1min(),
            loadavg_end: 0.0,
        }
    }
}

/// One planned case.
#[derive(Debug, Clone)]
enum Case {
    Lockstep {
        t: Transport,
        n: usize,
        steps: u64,
        /// Steps per coordinator tick (1, or [`SLOW_LOOP_STEPS`]).
        control_steps: u64,
    },
    Realtime {
        t: Transport,
        n: usize,
        rate_hz: f64,
        steps: u64,
    },
}

impl Case {
    /// The record of this case when it failed with `e`.
    fn failed(&self, e: &anyhow::Error) -> CaseRecord {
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

    fn label(&self) -> String {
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
}

/// Lockstep steps for N: about 0.3-1 s per round for the iceoryx2 case on this machine (the
/// faster baselines run the same steps); 100 with --quick.
fn lockstep_steps(n: usize, quick: bool) -> u64 {
    if quick {
        100
    } else {
        (LOCKSTEP_STEPS.0 / n.max(1) as u64).clamp(LOCKSTEP_STEPS.1, LOCKSTEP_STEPS.2)
    }
}

/// Lockstep steps per case: (numerator over N, least, most), see `lockstep_steps`.
pub const LOCKSTEP_STEPS: (u64, u64, u64) = (60_000, 600, 30_000);

/// Realtime steps of a case: `cycles` control periods for every process when that fits in
/// `budget_s` of wall time (1 kHz), otherwise as many as fit (100 Hz: 2000 periods in 20 s),
/// but never fewer than make the fleet's N + 1 processes count `cycles` wake-ups together.
fn realtime_steps(n: usize, rate_hz: f64, cycles: u64, budget_s: f64) -> u64 {
    let pooled = cycles.div_ceil(n as u64 + 1);
    let in_budget = ((rate_hz * budget_s) as u64).min(cycles);
    pooled.max(in_budget).max(1)
}

fn plan(args: &BenchArgs) -> Result<(Vec<usize>, Vec<Case>)> {
    let ns = match &args.n {
        Some(ns) => ns.clone(),
        None if args.full => vec![1, 3, 6, 16, 64, 256],
        None => vec![1, 3, 6, 16, 64],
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
    let mut slow: Vec<usize> = ns.iter().copied().filter(|n| [6, 64].contains(n)).collect();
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
    for rate_hz in [100.0, 1000.0] {
        for n in [6, 32] {
            let steps = if args.quick {
                50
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
    Ok((ns, cases))
}

/// Progress on stderr: a bar on a terminal, plain lines otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: usize,
    done: usize,
}

impl Progress {
    fn new(total: usize) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new(total as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} {msg}",
            ) {
                b.set_style(style.progress_chars("=> "));
            }
            b.enable_steady_tick(Duration::from_millis(200));
            b
        });
        Self {
            bar,
            total,
            done: 0,
        }
    }

    fn start(&self, label: &str) {
        match &self.bar {
            Some(b) => b.set_message(label.to_owned()),
            None => eprintln!("[{}/{}] {label} ...", self.done + 1, self.total),
        }
    }

    fn finish(&mut self, r: &CaseRecord, wall_s: f64) {
        self.done += 1;
        let line = match &r.error {
            Some(e) => format!("{} N={} FAILED: {e}", r.transport, r.n),
            None => format!(
                "{} {} N={}: {:.0} ticks/s, p50 {:.1} us, p99 {:.1} us ({wall_s:.1} s)",
                r.mode, r.transport, r.n, r.ticks_per_s, r.p50_us, r.p99_us
            ),
        };
        match &self.bar {
            Some(b) => {
                b.println(line);
                b.inc(1);
            }
            None => eprintln!("[{}/{}] {line}", self.done, self.total),
        }
    }

    fn end(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// Marks a directory as written by `shoal bench` (also an interrupted one).
const MARKER: &str = ".shoal-bench";

/// Prepares `--out`: created if missing, replaced if it holds a previous (possibly
/// interrupted) bench run or is empty, refused otherwise.
fn prepare_out(path: &Path) -> Result<crate::output::OutputDir> {
    let non_empty = std::fs::read_dir(path).is_ok_and(|mut d| d.next().is_some());
    if non_empty && !path.join("bench.json").exists() && !path.join(MARKER).exists() {
        return Err(crate::BadInput(format!(
            "--out {}: not empty and not a previous bench directory",
            path.display()
        ))
        .into());
    }
    let out = crate::output::OutputDir::prepare(path, true)?;
    out.write(MARKER, b"shoal bench results\n")?;
    Ok(out)
}

/// Runs `shoal bench`.
pub fn bench_main(args: &BenchArgs) -> Result<()> {
    let started = Instant::now();
    let (ns, cases) = plan(args)?;
    let out = prepare_out(&args.out)?;
    let scenarios = out.join("scenarios");
    let case_root = out.join("cases");
    for d in [&scenarios, &case_root] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let mut machine = Machine::probe();
    let rt_s: f64 = cases
        .iter()
        .map(|c| match c {
            Case::Realtime { rate_hz, steps, .. } => *steps as f64 / rate_hz,
            Case::Lockstep { .. } => 0.0,
        })
        .sum();
    eprintln!(
        "shoal bench: {} cases on {} CPU(s) ({}); lockstep N = {:?}, steps {}, {} round(s); realtime 100 Hz and 1 kHz, N = 6 and 32, {:.0} s of timers; results in {}",
        cases.len(),
        machine.nproc,
        machine.cpu_model,
        ns,
        ns.iter()
            .map(|&n| format!("{n}:{}", lockstep_steps(n, args.quick)))
            .collect::<Vec<_>>()
            .join(" "),
        args.rounds(),
        rt_s,
        out.path().display()
    );
    let rounds = args.rounds();
    let (lockstep, realtime): (Vec<&Case>, Vec<&Case>) = cases
        .iter()
        .partition(|c| matches!(c, Case::Lockstep { .. }));
    let mut progress = Progress::new(lockstep.len() * rounds as usize + realtime.len());
    let mut measure = |case: &Case, label: &str| {
        progress.start(label);
        let t0 = Instant::now();
        let record = run_case(case, args, &scenarios, &case_root, &out);
        let record = record.unwrap_or_else(|e| case.failed(&e));
        progress.finish(&record, t0.elapsed().as_secs_f64());
        record
    };
    // Round after round, so that a stretch of heavy load on the machine hits one round of
    // every case rather than every round of a few.
    let mut by_case: Vec<Vec<CaseRecord>> = vec![Vec::new(); lockstep.len()];
    for round in 1..=rounds {
        for (case, runs) in lockstep.iter().zip(&mut by_case) {
            let label = if rounds > 1 {
                format!("{} round {round}/{rounds}", case.label())
            } else {
                case.label()
            };
            runs.push(measure(case, &label));
        }
    }
    let mut records: Vec<CaseRecord> = by_case.into_iter().filter_map(median_round).collect();
    for case in realtime {
        records.push(measure(case, &case.label()));
    }
    progress.end();
    // The 1:1 round trip is the N = 1 lockstep tick.
    let round_trips: Vec<CaseRecord> = records
        .iter()
        .filter(|r| r.mode == "lockstep" && r.n == 1)
        .map(|r| CaseRecord {
            mode: "round-trip".into(),
            ..r.clone()
        })
        .collect();
    records.extend(round_trips);
    let wall_s = started.elapsed().as_secs_f64();
    machine.loadavg_end = loadavg_1min();
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    report::write_all(&out, &machine, &records, args, &command, wall_s)?;
    let failed = records.iter().filter(|r| r.error.is_some()).count();
    eprintln!(
        "shoal bench: done in {wall_s:.0} s; {} written{}",
        out.join("bench.md").display(),
        if failed > 0 {
            format!(" ({failed} case(s) FAILED, see bench.md)")
        } else {
            String::new()
        }
    );
    Ok(())
}

/// One record of a lockstep case from its rounds (in run order): the round with the median
/// rate (the lower middle one of an even count), carrying every round's rate. A failed round
/// fails the case.
fn median_round(mut runs: Vec<CaseRecord>) -> Option<CaseRecord> {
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
fn median_index(xs: &[f64]) -> Option<usize> {
    let mut order: Vec<usize> = (0..xs.len()).collect();
    order.sort_by(|&a, &b| xs[a].total_cmp(&xs[b]));
    order.get(xs.len().checked_sub(1)? / 2).copied()
}

fn run_case(
    case: &Case,
    args: &BenchArgs,
    scenarios: &Path,
    case_root: &Path,
    out: &crate::output::OutputDir,
) -> Result<CaseRecord> {
    match *case {
        Case::Lockstep {
            t,
            n,
            steps,
            control_steps,
        } => {
            let tag = if control_steps > 1 {
                format!("n{n}-c{control_steps}")
            } else {
                format!("n{n}")
            };
            let scenario = scenarios.join(format!("lockstep-{tag}.toml"));
            if !scenario.exists() {
                iox::write_scenario(&scenario, n, steps, control_steps)?;
            }
            // Generous: the slowest transport at N = 256 does a few hundred ticks/s.
            let timeout = Duration::from_secs(120);
            match t {
                Transport::Iceoryx2 => {
                    let dir = case_root.join(format!("iceoryx2-lockstep-{tag}"));
                    let spec = iox::RunSpec {
                        scenario: &scenario,
                        case_dir: &dir,
                        pin: args.pin.resolve(false),
                        realtime_time_scale: None,
                        timeout,
                    };
                    iox::lockstep(&spec, n, steps).map(|r| slow_loop(r, control_steps))
                }
                Transport::Uds => {
                    let scratch = procs::ScratchDir::new(out.join(".scratch"))?;
                    let pin = args.pin.resolve(false);
                    let mut r = baseline(t, n, steps, &scenario, &scratch, pin, timeout)?;
                    r.pin = pin.name().into();
                    Ok(r)
                }
                Transport::FloorPinned | Transport::FloorUnpinned => {
                    let scratch = procs::ScratchDir::new(out.join(".scratch"))?;
                    baseline(t, n, steps, &scenario, &scratch, args.pin, timeout)
                }
                Transport::InProcess => {
                    in_process(n, steps, &scenario).map(|r| slow_loop(r, control_steps))
                }
                Transport::TimerFloor => bail!("the timer floor is a realtime case"),
            }
        }
        Case::Realtime {
            t: Transport::TimerFloor,
            n,
            rate_hz,
            steps,
        } => {
            let scratch = procs::ScratchDir::new(out.join(".scratch"))?;
            timer_floor(n, steps, rate_hz, &scratch)
        }
        Case::Realtime {
            n, rate_hz, steps, ..
        } => {
            let scenario = scenarios.join(format!("realtime-n{n}-{rate_hz}hz.toml"));
            iox::write_scenario(&scenario, n, steps, 1)?;
            let dir = case_root.join(format!("iceoryx2-realtime-n{n}-{rate_hz}hz"));
            let time_scale = rate_hz * iox::DT_S;
            let spec = iox::RunSpec {
                scenario: &scenario,
                case_dir: &dir,
                pin: args.pin.resolve(true),
                realtime_time_scale: Some(time_scale),
                timeout: Duration::from_secs_f64(steps as f64 / rate_hz + 60.0),
            };
            iox::realtime(&spec, n, steps, rate_hz)
        }
    }
}

/// Runs a multi-process baseline (UDS or futex floor) and measures it.
fn baseline(
    t: Transport,
    n: usize,
    steps: u64,
    scenario: &Path,
    scratch: &procs::ScratchDir,
    pin: crate::supervise::Pin,
    timeout: Duration,
) -> Result<CaseRecord> {
    let page = match t {
        Transport::FloorPinned | Transport::FloorUnpinned => Some(floor::create_page()?),
        _ => None,
    };
    let one_cpu = procs::cpus() - 1;
    let cpu_for = |index: usize| match t {
        Transport::FloorPinned => Some(one_cpu),
        Transport::FloorUnpinned => None,
        _ => pin.cpu_for(index),
    };
    let socket = format!("shoal-bench-{}-n{n}", std::process::id());
    let (coord_role, vehicle_role) = match t {
        Transport::Uds => ("uds-coordinator", "uds-vehicle"),
        _ => ("floor-coordinator", "floor-vehicle"),
    };
    let command = |role: &str, index: usize| -> Result<Command> {
        let mut cmd = procs::self_command(libc::SIGKILL)?;
        cmd.env("RUST_LOG", "warn").args([
            "bench-child",
            role,
            "--n",
            &n.to_string(),
            "--steps",
            &steps.to_string(),
            "--id",
            &index.to_string(),
        ]);
        if let Some(cpu) = cpu_for(index) {
            cmd.args(["--cpu", &cpu.to_string()]);
        }
        match &page {
            Some(fd) => {
                use std::os::fd::AsRawFd;
                cmd.args(["--shm-fd", &fd.as_raw_fd().to_string()]);
            }
            None => {
                let rows = if index == 0 {
                    scratch.join("formation.csv")
                } else {
                    scratch.join(&format!("trajectory-{index}.csv"))
                };
                cmd.arg("--scenario")
                    .arg(scenario)
                    .args(["--socket", &socket])
                    .arg("--rows")
                    .arg(rows);
            }
        }
        Ok(cmd)
    };
    let cpu_before_s = crate::supervise::children_cpu_s();
    let mut set = procs::ChildSet::default();
    let lines = set
        .spawn(
            "coordinator",
            command(coord_role, 0)?,
            &scratch.join("coordinator.log"),
            true,
            None,
        )?
        .context("coordinator stdout not captured")?;
    lines
        .expect("ready", Duration::from_secs(30), "coordinator")
        .map_err(|e| set.with_log_tail("coordinator", e))?;
    for id in 1..=n {
        set.spawn(
            &format!("vehicle {id}"),
            command(vehicle_role, id)?,
            &scratch.join(&format!("vehicle-{id}.log")),
            false,
            None,
        )?;
    }
    let result = lines
        .expect("result", timeout, "coordinator")
        .map_err(|e| set.with_log_tail("coordinator", e))?;
    set.wait_all(Duration::from_secs(30))?;
    drop(set);
    drop(page);
    let cpu_s = crate::supervise::children_cpu_s() - cpu_before_s;
    let result: CoordinatorResult =
        serde_json::from_str(&result).context("parsing the coordinator's result")?;
    if result.ticks == 0 || result.loop_wall_s <= 0.0 {
        bail!("the coordinator measured no ticks");
    }
    let mut r = CaseRecord::lockstep(t, n, steps, &result.tick_us);
    r.ticks = result.ticks;
    r.ticks_per_s = result.ticks as f64 / result.loop_wall_s;
    r.cpu_us_per_tick = cpu_s * 1e6 / (steps + 1) as f64;
    r.pin = match t {
        Transport::FloorPinned => "one-cpu".into(),
        _ => "none".into(),
    };
    Ok(r)
}

/// The timer floor of a realtime case (`timer`), at the priority `shoal run` asks for.
fn timer_floor(
    n: usize,
    steps: u64,
    rate_hz: f64,
    scratch: &procs::ScratchDir,
) -> Result<CaseRecord> {
    let mut cmd = procs::self_command(libc::SIGKILL)?;
    cmd.env("RUST_LOG", "warn").args([
        "bench-child",
        "timer-floor",
        "--n",
        &n.to_string(),
        "--steps",
        &steps.to_string(),
        "--rate-hz",
        &rate_hz.to_string(),
    ]);
    if std::env::var_os("SHOAL_RT_PRIORITY").is_none() {
        cmd.env(
            "SHOAL_RT_PRIORITY",
            crate::cli::DEFAULT_RT_PRIORITY.to_string(),
        );
    }
    let cpu_before_s = crate::supervise::children_cpu_s();
    let mut set = procs::ChildSet::default();
    let lines = set
        .spawn(
            "timer-floor",
            cmd,
            &scratch.join("timer-floor.log"),
            true,
            None,
        )?
        .context("timer-floor stdout not captured")?;
    let timeout = Duration::from_secs_f64(steps as f64 / rate_hz + 60.0);
    let result = lines
        .expect("result", timeout, "timer-floor")
        .map_err(|e| set.with_log_tail("timer-floor", e))?;
    set.wait_all(Duration::from_secs(30))?;
    drop(set);
    let cpu_s = crate::supervise::children_cpu_s() - cpu_before_s;
    let result: timer::TimerResult =
        serde_json::from_str(&result).context("parsing the timer floor's result")?;
    if result.lateness_us.len() != n + 1 {
        bail!(
            "the timer floor reported {} schedules, expected {}",
            result.lateness_us.len(),
            n + 1
        );
    }
    let parts: Vec<&Percentiles> = result.lateness_us.iter().collect();
    let mut r = CaseRecord::realtime(
        Transport::TimerFloor,
        n,
        steps,
        rate_hz,
        &parts,
        result.missed_deadlines,
    );
    r.ticks = result.lateness_us[0].count;
    r.ticks_per_s = rate_hz;
    r.cpu_us_per_tick = cpu_s * 1e6 / (steps + 1) as f64;
    Ok(r)
}

/// Discards rows.
struct Discard;

impl shoal_core::sim::RowSink for Discard {
    fn trajectory(&mut self, _: &str) -> std::io::Result<()> {
        Ok(())
    }
    fn formation(&mut self, _: &str) -> std::io::Result<()> {
        Ok(())
    }
}

/// In-process: the same work with no IPC (rows formatted, then discarded).
/// Marks a lockstep record as a `slow-loop` one when the coordinator ran every
/// `control_steps` steps.
fn slow_loop(mut r: CaseRecord, control_steps: u64) -> CaseRecord {
    if control_steps > 1 {
        r.mode = "slow-loop".into();
        r.control_steps = control_steps;
    }
    r
}

fn in_process(n: usize, steps: u64, scenario: &Path) -> Result<CaseRecord> {
    let sc = Scenario::load(scenario).with_context(|| format!("loading {}", scenario.display()))?;
    let mut hist = histogram().context("creating a latency histogram")?;
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    let cpu_before_s = procs::thread_cpu_s();
    shoal_core::sim::run_in_process(&sc, &mut Discard, &mut |_, _| {
        let now = Instant::now();
        match first {
            None => first = Some(now),
            Some(_) => {
                let _ = hist.record((now - last).as_nanos().max(1) as u64);
            }
        }
        last = now;
    })
    .context("running in-process")?;
    let cpu_s = procs::thread_cpu_s() - cpu_before_s;
    let wall_s = first.map_or(0.0, |f| (last - f).as_secs_f64());
    if wall_s <= 0.0 {
        bail!("no ticks measured");
    }
    // Tick intervals between the first and the last coordinator step.
    let ticks = sc.last_control_step() / sc.control_steps;
    let mut r = CaseRecord::lockstep(Transport::InProcess, n, steps, &Percentiles::from_ns(&hist));
    r.ticks = ticks;
    r.ticks_per_s = ticks as f64 / wall_s;
    r.cpu_us_per_tick = cpu_s * 1e6 / (ticks + 1) as f64;
    Ok(r)
}

fn to_json(r: impl Serialize) -> Result<serde_json::Value> {
    serde_json::to_value(r).context("encoding the result")
}

/// Runs one baseline child process.
pub fn child_main(args: &ChildArgs) -> Result<()> {
    unsafe {
        // Die with the bench (also set by the parent before exec; kept for direct starts).
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong);
    }
    if let Some(cpu) = args.cpu {
        procs::pin_to_cpu(cpu)?;
    }
    let result = match args.role.as_str() {
        "uds-coordinator" => Some(to_json(uds::coordinator(args)?)?),
        "uds-vehicle" => {
            uds::vehicle(args)?;
            None
        }
        "floor-coordinator" => Some(to_json(floor::coordinator(args)?)?),
        "floor-vehicle" => {
            floor::vehicle(args)?;
            None
        }
        "timer-floor" => Some(to_json(timer::run(args)?)?),
        other => bail!(crate::BadInput(format!(
            "bench-child: unknown role `{other}` (uds-coordinator, uds-vehicle, floor-coordinator, floor-vehicle, timer-floor)"
        ))),
    };
    if let Some(r) = result {
        let json = serde_json::to_string(&r).context("encoding the result")?;
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        writeln!(out, "result {json}").context("writing the result")?;
        out.flush().context("writing the result")?;
    }
    Ok(())
}
