//! The benchmark's outputs: `bench.json` (machine, run and one record per case), `bench.md`
//! (the tables) and latency CDF plots in `plots/`, all written atomically.

use crate::options::BenchOptions;
use crate::plan::LOCKSTEP_STEPS;
use crate::records::{median_index, CaseRecord, Machine, Transport};
use anyhow::{Context, Result};
use serde::Serialize;
use shoal_base::choice::Choice as _;
use std::fmt::Write as _;

#[derive(Serialize)]
struct BenchJson<'a> {
    machine: &'a Machine,
    command: &'a str,
    full: bool,
    quick: bool,
    pin: &'a str,
    wall_time_s: f64,
    unix_time_s: u64,
    cases: &'a [CaseRecord],
    /// The sweep case (or why it failed).
    sweep: Result<&'a crate::sweep_case::SweepBench, String>,
    /// The MCAP export case (or why it failed).
    export: Result<&'a crate::export_case::ExportBench, String>,
    /// The cross-host cases (or why they failed).
    hosts: Result<&'a crate::hosts_case::HostsBench, String>,
}

/// The cases beside the plan's: the sweep and the MCAP export (each, or why it failed).
pub struct Extra<'a> {
    /// The sweep case.
    pub sweep: &'a Result<crate::sweep_case::SweepBench, String>,
    /// The MCAP export case.
    pub export: &'a Result<crate::export_case::ExportBench, String>,
    /// The cross-host cases.
    pub hosts: &'a Result<crate::hosts_case::HostsBench, String>,
}

/// Writes bench.json, bench.md and the plots.
pub fn write_all(
    out: &shoal_base::output::OutputDir,
    machine: &Machine,
    records: &[CaseRecord],
    args: &BenchOptions,
    command: &str,
    wall_time_s: f64,
    extra: &Extra,
) -> Result<()> {
    let doc = BenchJson {
        sweep: extra.sweep.as_ref().map_err(Clone::clone),
        export: extra.export.as_ref().map_err(Clone::clone),
        hosts: extra.hosts.as_ref().map_err(Clone::clone),
        machine,
        command,
        full: args.full,
        quick: args.quick,
        pin: args.pin.name(),
        wall_time_s,
        unix_time_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        cases: records,
    };
    let json = serde_json::to_string_pretty(&doc).context("encoding bench.json")?;
    out.write("bench.json", json.as_bytes())?;
    let mut md = markdown(machine, records, args, command, wall_time_s);
    match extra.sweep {
        Ok(s) => md.push_str(&s.markdown()),
        Err(e) => md.push_str(&format!("\n## Sweep\n\nFAILED: {e}\n")),
    }
    match extra.export {
        Ok(x) => md.push_str(&x.markdown()),
        Err(e) => md.push_str(&format!("\n## MCAP export\n\nFAILED: {e}\n")),
    }
    match extra.hosts {
        Ok(h) => md.push_str(&h.markdown()),
        Err(e) => md.push_str(&format!("\n## Across hosts (Zenoh)\n\nFAILED: {e}\n")),
    }
    out.write("bench.md", md.as_bytes())?;
    if let Err(e) = plots(out, records) {
        tracing::warn!("latency plots not drawn: {e:#}");
    }
    Ok(())
}

fn find<'a>(
    records: &'a [CaseRecord],
    mode: &str,
    t: Transport,
    n: usize,
) -> Option<&'a CaseRecord> {
    records
        .iter()
        .find(|r| r.mode == mode && r.transport == t.name() && r.n == n)
}

fn ok(r: Option<&CaseRecord>) -> Option<&CaseRecord> {
    r.filter(|r| r.error.is_none())
}

fn rate(r: Option<&CaseRecord>) -> String {
    match r {
        Some(r) if r.error.is_none() => format!("{:.0}", r.ticks_per_s),
        Some(_) => "failed".into(),
        None => "-".into(),
    }
}

/// A case's lockstep rate: its median round's ticks/s and every round's (empty without
/// rounds), or a rate derived from cases (see [`floor_plus_work`]).
#[derive(Debug, Clone, PartialEq)]
struct Rates {
    median: f64,
    rounds: Vec<f64>,
}

/// The rates of a case that did not fail.
fn rates(r: Option<&CaseRecord>) -> Option<Rates> {
    ok(r).map(|r| Rates {
        median: r.ticks_per_s,
        rounds: r.round_ticks_per_s.clone(),
    })
}

/// `a`'s rate over `b`'s. With rounds (`--rounds`), the median of the ratios within each
/// round, with their range: cases of one round ran seconds apart, so a slow stretch of the
/// machine weighs on both sides of a ratio.
fn ratio(a: Option<Rates>, b: Option<Rates>) -> String {
    let (Some(a), Some(b)) = (a, b) else {
        return "-".into();
    };
    let per_round: Vec<f64> = a
        .rounds
        .iter()
        .zip(&b.rounds)
        .filter(|(_, &y)| y > 0.0)
        .map(|(x, y)| x / y)
        .collect();
    match spread(&per_round) {
        Some((lo, median, hi)) if per_round.len() > 1 => {
            format!("{median:.2} ({lo:.2}-{hi:.2})")
        }
        _ if b.median > 0.0 => format!("{:.2}", a.median / b.median),
        _ => "-".into(),
    }
}

/// The lockstep rate bound of a multi-process run of the work: the floor's wake-up chain,
/// then the work itself (in-process), one after the other: 1 / (1/floor + 1/in-process), for
/// the medians and for each round.
/// The better of the two floors (pinned to one CPU, left to the scheduler), round by round:
/// the fastest wake-up chain any placement gives this machine.
/// The best of the floor's placements measured, round by round (a placement not measured
/// is left out; none measured: none).
fn best_floor(placements: &[Option<Rates>]) -> Option<Rates> {
    let mut measured = placements.iter().flatten();
    let first = measured.next()?.clone();
    Some(measured.fold(first, |best, r| {
        Rates {
            median: best.median.max(r.median),
            rounds: best
                .rounds
                .iter()
                .zip(&r.rounds)
                .map(|(&a, &b)| a.max(b))
                .collect(),
        }
    }))
}

fn floor_plus_work(floor: Option<Rates>, work: Option<Rates>) -> Option<Rates> {
    let (f, w) = (floor?, work?);
    let both = |a: f64, b: f64| {
        if a > 0.0 && b > 0.0 {
            1.0 / (1.0 / a + 1.0 / b)
        } else {
            0.0
        }
    };
    Some(Rates {
        median: both(f.median, w.median),
        rounds: f
            .rounds
            .iter()
            .zip(&w.rounds)
            .map(|(&a, &b)| both(a, b))
            .collect(),
    })
}

/// (smallest, median, largest) of `xs` (the lower middle for an even count); None if empty.
fn spread(xs: &[f64]) -> Option<(f64, f64, f64)> {
    let median = xs[median_index(xs)?];
    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some((lo, median, hi))
}

/// Physics steps per wall second of a lockstep record (a tick covers `control_steps` steps).
fn steps_per_s(r: Option<&CaseRecord>) -> Option<f64> {
    ok(r).map(|r| r.ticks_per_s * r.control_steps as f64)
}

fn per_s(x: Option<f64>) -> String {
    x.map_or_else(|| "-".into(), |x| format!("{x:.0}"))
}

fn over(a: Option<f64>, b: Option<f64>) -> String {
    match (a, b) {
        (Some(a), Some(b)) if b > 0.0 => format!("{:.2}", a / b),
        _ => "-".into(),
    }
}

/// The `slow-loop` cases beside the loop-every-step ones, in physics steps per second.
fn slow_loop_table(s: &mut String, records: &[CaseRecord]) -> std::fmt::Result {
    let slow: Vec<&CaseRecord> = records.iter().filter(|r| r.mode == "slow-loop").collect();
    let Some(m) = slow.first().map(|r| r.control_steps) else {
        return Ok(());
    };
    writeln!(
        s,
        "\n## Formation loop every {m} steps\n\nLockstep with `control_period_s = {m} dt`: the coordinator and the exchange run every {m} steps, each vehicle integrates and runs its orientation loop every step on its held command. Physics steps (of the whole fleet) per wall second.\n"
    )?;
    writeln!(
        s,
        "| N | iceoryx2, loop every step | iceoryx2, loop every {m} | gain | in-process, loop every {m} | iceoryx2/in-process |"
    )?;
    writeln!(s, "|---:|---:|---:|---:|---:|---:|")?;
    let mut ns: Vec<usize> = slow.iter().map(|r| r.n).collect();
    ns.dedup();
    for n in ns {
        let every = steps_per_s(find(records, "lockstep", Transport::Iceoryx2, n));
        let iox = steps_per_s(find(records, "slow-loop", Transport::Iceoryx2, n));
        let ip = steps_per_s(find(records, "slow-loop", Transport::InProcess, n));
        writeln!(
            s,
            "| {n} | {} | {} | {} | {} | {} |",
            per_s(every),
            per_s(iox),
            over(iox, every),
            per_s(ip),
            over(iox, ip)
        )?;
    }
    Ok(())
}

fn us(x: f64) -> String {
    if x >= 100.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.1}")
    }
}

fn markdown(
    machine: &Machine,
    records: &[CaseRecord],
    args: &BenchOptions,
    command: &str,
    wall_time_s: f64,
) -> String {
    let mut ns: Vec<usize> = records
        .iter()
        .filter(|r| r.mode == "lockstep")
        .map(|r| r.n)
        .collect();
    ns.dedup();
    shoal_base::text::text(|s| {
        header(s, machine, args, command, wall_time_s)?;
        lockstep_tables(s, records, args, &ns)?;
        round_trip_table(s, records)?;
        slow_loop_table(s, records)?;
        realtime_table(s, records)?;
        realtime_against_floor_table(s, records)?;
        replay_record_table(s, records)?;
        scaling_table(s, records)?;
        method_and_failures(s, records)
    })
}

/// The page's title and what ran where.
fn header(
    s: &mut String,
    machine: &Machine,
    args: &BenchOptions,
    command: &str,
    wall_time_s: f64,
) -> std::fmt::Result {
    writeln!(s, "# Shoal exchange benchmark\n")?;
    writeln!(
        s,
        "Machine: {} x {}, Linux {}. Command: `{command}` ({:.0} s{}{}). Placement of the iceoryx2 and UDS processes: `--pin {}`. 1-minute load average {:.2} at the start, {:.2} at the end (above ~0.5, other work on the machine skews the figures).\n",
        machine.nproc,
        machine.cpu_model,
        machine.kernel,
        wall_time_s,
        if args.full { ", --full" } else { "" },
        if args.quick {
            ", --quick: tiny durations, figures not meaningful"
        } else {
            ""
        },
        args.pin.name(),
        machine.loadavg_start,
        machine.loadavg_end,
    )?;
    Ok(())
}

/// The lockstep rates, ratios, latencies and CPU time, for each fleet size `ns`.
fn lockstep_tables(
    s: &mut String,
    records: &[CaseRecord],
    args: &BenchOptions,
    ns: &[usize],
) -> std::fmt::Result {
    writeln!(s, "## Lockstep ticks per second\n")?;
    let rounds = args.rounds();
    if rounds > 1 {
        writeln!(
            s,
            "Each lockstep case ran {rounds} times, round after round; a rate (and every other lockstep figure below) is the case's median round, a ratio the median of the ratios within a round, with their range in brackets.\n"
        )?;
    }
    writeln!(
        s,
        "| N | iceoryx2 | uds | floor (pinned) | floor (unpinned) | floor (split) | in-process | iceoryx2/uds | iceoryx2/floor (pinned) | iceoryx2/best floor | iceoryx2/in-process | iceoryx2/(floor+work) |"
    )?;
    writeln!(
        s,
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    )?;
    for &n in ns {
        let get = |t| find(records, "lockstep", t, n);
        let iox = get(Transport::Iceoryx2);
        let bound = floor_plus_work(
            rates(get(Transport::FloorPinned)),
            rates(get(Transport::InProcess)),
        );
        let best = best_floor(&[
            rates(get(Transport::FloorPinned)),
            rates(get(Transport::FloorUnpinned)),
            rates(get(Transport::FloorSplit)),
        ]);
        writeln!(
            s,
            "| {n} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            rate(iox),
            rate(get(Transport::Uds)),
            rate(get(Transport::FloorPinned)),
            rate(get(Transport::FloorUnpinned)),
            rate(get(Transport::FloorSplit)),
            rate(get(Transport::InProcess)),
            ratio(rates(iox), rates(get(Transport::Uds))),
            ratio(rates(iox), rates(get(Transport::FloorPinned))),
            ratio(rates(iox), best),
            ratio(rates(iox), rates(get(Transport::InProcess))),
            ratio(rates(iox), bound),
        )?;
    }
    writeln!(
        s,
        "\n`floor+work`: the pinned floor's wake-up chain and the in-process work done one after the other, 1 / (1/floor + 1/in-process): about the rate of an exchange that cost nothing beyond them (about: in-process formats its rows as text, the processes log binary records that are formatted after the run, see Method). The rest of a tick is what running in N + 1 processes costs beyond the floor's (their code and data cold after each switch), and the exchange itself."
    )?;
    writeln!(
        s,
        "\n## Lockstep tick latency and CPU time\n\nTick-to-tick wall time at the coordinator (commands of tick k-1 ready to those of tick k ready, each read before the wake-up), us; CPU = user + sys of all the case's processes per tick.\n"
    )?;
    writeln!(
        s,
        "| transport | N | steps | p50 | p99 | p99.9 | max | CPU us/tick |"
    )?;
    writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|")?;
    for t in Transport::ALL {
        for &n in ns {
            if let Some(r) = find(records, "lockstep", t, n) {
                latency_row(s, r, true)?;
            }
        }
    }
    Ok(())
}

/// The 1:1 round trip (the N = 1 lockstep tick) of each transport.
fn round_trip_table(s: &mut String, records: &[CaseRecord]) -> std::fmt::Result {
    writeln!(
        s,
        "\n## 1:1 round trip (one vehicle: state -> coordinator -> command back)\n\nThe N = 1 lockstep tick, us.\n"
    )?;
    writeln!(s, "| transport | p50 | p99 | p99.9 | max | CPU us/trip |")?;
    writeln!(s, "|---|---:|---:|---:|---:|---:|")?;
    let trips: Vec<&CaseRecord> = records.iter().filter(|r| r.mode == "round-trip").collect();
    if trips.is_empty() {
        writeln!(s, "| (N = 1 not measured: add 1 to --n) | | | | | |")?;
    }
    for r in trips {
        match &r.error {
            Some(e) => {
                writeln!(s, "| {} | failed: {} | | | | |", r.transport, one_line(e))?;
            }
            None => {
                writeln!(
                    s,
                    "| {} | {} | {} | {} | {} | {:.1} |",
                    r.transport,
                    us(r.p50_us),
                    us(r.p99_us),
                    us(r.p999_us),
                    us(r.max_us),
                    r.cpu_us_per_tick
                )?;
            }
        }
    }
    Ok(())
}

/// Realtime wake-up lateness and missed deadlines.
fn realtime_table(s: &mut String, records: &[CaseRecord]) -> std::fmt::Result {
    writeln!(
        s,
        "\n## Realtime jitter (`shoal run --mode realtime`, dt = 0.01 s)\n\nWake-up lateness after each due time, us, over every process of the fleet (iceoryx2: the coordinator's `tick_us` and each vehicle's `lateness_us`; timer floor: the same N + 1 schedules with no work and no IPC, the machine's own timer noise). Pooled conservatively: each percentile is the MAX over the processes of that process's percentile. Missed deadline: a wake-up later than one period, summed over the processes.\n"
    )?;
    writeln!(
        s,
        "| rate | N | transport | time scale | cycles | p50 | p99 | p99.9 | max | missed deadlines | CPU us/tick |"
    )?;
    writeln!(s, "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|")?;
    for r in records.iter().filter(|r| r.mode == "realtime") {
        let hz = r.rate_hz.unwrap_or(0.0);
        match &r.error {
            Some(e) => {
                writeln!(
                    s,
                    "| {hz} Hz | {} | {} | failed: {} | | | | | | | |",
                    r.n,
                    r.transport,
                    one_line(e)
                )?;
            }
            None => {
                let scale = r.time_scale.map_or("-".to_owned(), |k| k.to_string());
                writeln!(
                    s,
                    "| {hz} Hz | {} | {} | {scale} | {} | {} | {} | {} | {} | {} | {:.1} |",
                    r.n,
                    r.transport,
                    r.cycles.unwrap_or(0),
                    us(r.p50_us),
                    us(r.p99_us),
                    us(r.p999_us),
                    us(r.max_us),
                    r.missed_deadlines.unwrap_or(0),
                    r.cpu_us_per_tick
                )?;
            }
        }
    }
    Ok(())
}

/// How each figure is measured, and the cases that failed.
fn method_and_failures(s: &mut String, records: &[CaseRecord]) -> std::fmt::Result {
    writeln!(s, "\n## Method\n")?;
    writeln!(
        s,
        "- **iceoryx2**: Shoal's real binaries, `shoal run SCENARIO --mode lockstep --quiet --no-plots --force --pin P` on a generated scenario (N ODINs, Helmert transform, slots on a circle of radius max(10, 2N) m, straight line, dt = 0.01 s, steps = clamp({}/N, {}, {})); figures from its `summary.json` (coordinator `(ticks - 1) / tick_span_s`, `tick_us`; CPU from `children_cpu_s`). Vehicles and coordinator write their CSV rows as in any run (the merged CSVs are deleted afterwards; `cases/*/summary.json` stay).\n\
         - **uds**: the same exchange over Unix datagram sockets (abstract names): N vehicle processes and a coordinator, lockstep; 104-byte `VehicleStateMsg` up, 16-byte command down per vehicle; the same `FormationController::step`, `VehicleCore::control` + `advance`; like the real path, the coordinator appends its binary formation record and each vehicle its binary trajectory record per tick, to mapped row files (`shoal_ipc::rowfile::RowFile`). Blocking `recv` with timeouts. Same scenario and steps. Placement as `--pin`.\n\
         - **futex floor**: N + 1 processes, no payload, no work: the last vehicle to arrive wakes the coordinator (one FUTEX_WAKE), the coordinator releases the tick and wakes all vehicles (one FUTEX_WAKE), shared page in a memfd. Pinned: every process on CPU {}; unpinned: left to the scheduler; split: the coordinator on CPU 0, vehicles round-robin over the CPUs.\n\
         - **timer floor** (realtime): N + 1 threads of one process at the realtime processes' scheduling (1 us timer slack, SCHED_FIFO when permitted), each sleeping to the due instants of one of Shoal's processes (vehicles staggered over the first 40 % of the period, coordinator at 50 %) and doing nothing else.\n\
         - **in-process**: `sim::run_in_process` with a sink that discards the (formatted) rows; CPU of the thread. It formats every row as text where the processes log binary records formatted after the run, so `floor+work` is an estimate, not a strict bound (small fleets can beat it).\n\
         - **rounds** (`--rounds`, default 3): every lockstep case once per round, round after round; a case's figures are those of its median round (by ticks/s), `round_ticks_per_s` in bench.json lists every round.\n\
         - Ticks/s, every transport: whole ticks / wall time from the first tick's commands to the last's, each read when the commands are ready, before the wake-up (on one CPU the woken vehicles run inside it, and after the last tick that is their exit, not a tick); tick latency: the same instants, tick to tick; CPU per tick = RUSAGE_CHILDREN delta around the case / (steps + 1).\n\
         - Plots: `plots/scaling.png` (vehicle-steps per second against N, one line per transport and placement, log-log), `plots/lockstep-n*.png` (latency, transports side by side per N), `plots/lockstep-<transport>.png` (one curve per N), `plots/realtime.png`; CDFs resampled from each case's quantile points (0, 1 %, 5 %, ..., 99.99 %, 100 %).",
        LOCKSTEP_STEPS.0,
        LOCKSTEP_STEPS.1,
        LOCKSTEP_STEPS.2,
        shoal_ipc::sched::cpus() - 1
    )?;
    let failed: Vec<&CaseRecord> = records
        .iter()
        .filter(|r| r.error.is_some() && r.mode != "round-trip")
        .collect();
    if !failed.is_empty() {
        writeln!(s, "\n## Failed cases\n")?;
        for r in failed {
            writeln!(
                s,
                "- {} {} N = {}: {}",
                r.mode,
                r.transport,
                r.n,
                one_line(r.error.as_deref().unwrap_or(""))
            )?;
        }
    }
    Ok(())
}

fn one_line(e: &str) -> String {
    e.replace(['\n', '|'], " ")
}

fn latency_row(s: &mut String, r: &CaseRecord, with_steps: bool) -> std::fmt::Result {
    match &r.error {
        Some(e) => {
            writeln!(
                s,
                "| {} | {} | {} | failed: {} | | | | |",
                r.transport,
                r.n,
                r.steps,
                one_line(e)
            )?;
        }
        None => {
            writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {:.1} |",
                r.transport,
                r.n,
                if with_steps {
                    r.steps.to_string()
                } else {
                    String::new()
                },
                us(r.p50_us),
                us(r.p99_us),
                us(r.p999_us),
                us(r.max_us),
                r.cpu_us_per_tick
            )?;
        }
    }
    Ok(())
}

/// Pseudo-samples with the distribution given by (us, quantile) points: the inverse CDF,
/// linearly interpolated, at `count` evenly spaced quantiles.
fn resample(cdf: &[(f64, f64)], count: usize) -> Vec<f64> {
    if cdf.len() < 2 {
        return cdf.iter().map(|&(us, _)| us).collect();
    }
    (0..count)
        .map(|j| {
            let q = (j as f64 + 0.5) / count as f64;
            let i = cdf
                .windows(2)
                .position(|w| q <= w[1].1)
                .unwrap_or(cdf.len() - 2);
            let (x0, q0) = cdf[i];
            let (x1, q1) = cdf[i + 1];
            if q1 > q0 {
                x0 + (x1 - x0) * (q - q0) / (q1 - q0)
            } else {
                x1
            }
        })
        .collect()
}

fn plots(out: &shoal_base::output::OutputDir, records: &[CaseRecord]) -> Result<()> {
    const SAMPLES: usize = 10_000;
    let dir = out.join("plots");
    let usable = |r: &&CaseRecord| r.error.is_none() && r.cdf.len() >= 2;
    let mut ns: Vec<usize> = records
        .iter()
        .filter(|r| r.mode == "lockstep")
        .map(|r| r.n)
        .collect();
    ns.dedup();
    for &n in &ns {
        let series: Vec<(String, Vec<f64>)> = records
            .iter()
            .filter(|r| r.mode == "lockstep" && r.n == n)
            .filter(usable)
            .map(|r| (r.transport.clone(), resample(&r.cdf, SAMPLES)))
            .collect();
        if !series.is_empty() {
            shoal_plots::latency_cdf::render_latency_cdfs(
                &dir,
                &format!("lockstep-n{n}"),
                &series,
            )?;
        }
    }
    for t in Transport::ALL {
        let series: Vec<(String, Vec<f64>)> = records
            .iter()
            .filter(|r| r.mode == "lockstep" && r.transport == t.name())
            .filter(usable)
            .map(|r| (format!("N = {}", r.n), resample(&r.cdf, SAMPLES)))
            .collect();
        if !series.is_empty() {
            shoal_plots::latency_cdf::render_latency_cdfs(
                &dir,
                &format!("lockstep-{}", t.name()),
                &series,
            )?;
        }
    }
    let lines = crate::scaling::series_of(records);
    if !lines.is_empty() {
        shoal_plots::scaling::render_scaling(&dir, &lines)?;
    }
    let series: Vec<(String, Vec<f64>)> = records
        .iter()
        .filter(|r| r.mode == "realtime")
        .filter(usable)
        .map(|r| {
            (
                format!(
                    "{} {} Hz, N = {}",
                    r.transport,
                    r.rate_hz.unwrap_or(0.0),
                    r.n
                ),
                resample(&r.cdf, SAMPLES),
            )
        })
        .collect();
    if !series.is_empty() {
        shoal_plots::latency_cdf::render_latency_cdfs(&dir, "realtime", &series)?;
    }
    Ok(())
}

/// Each realtime iceoryx2 case that did not fail beside the `other` transport's case of the
/// same fleet and rate in this run, where that one did not fail either.
fn realtime_pairs<'a>(
    records: &'a [CaseRecord],
    other: &str,
) -> Vec<(&'a CaseRecord, &'a CaseRecord)> {
    let ok =
        |t: &str, r: &&CaseRecord| r.mode == "realtime" && r.transport == t && r.error.is_none();
    records
        .iter()
        .filter(|r| ok("iceoryx2", r))
        .filter_map(|iox| {
            records
                .iter()
                .filter(|r| ok(other, r))
                .find(|o| o.n == iox.n && o.rate_hz == iox.rate_hz)
                .map(|o| (iox, o))
        })
        .collect()
}

/// Each realtime iceoryx2 case beside the timer floor of the same schedules in this run: its
/// p99.9 lateness as a multiple of the floor's, and both missed-deadline counts.
fn realtime_against_floor_table(s: &mut String, records: &[CaseRecord]) -> std::fmt::Result {
    let pairs = realtime_pairs(records, "timer-floor");
    if pairs.is_empty() {
        return Ok(());
    }
    writeln!(
        s,
        "\n### Realtime against the timer floor\n\n| rate | N | cycles | p99.9 iceoryx2 / floor | missed: iceoryx2 | missed: floor |\n|---:|---:|---:|---:|---:|---:|"
    )?;
    for (iox, floor) in pairs {
        let ratio = if floor.p999_us > 0.0 {
            format!("{:.2}", iox.p999_us / floor.p999_us)
        } else {
            "-".into()
        };
        writeln!(
            s,
            "| {} Hz | {} | {} | {ratio} | {} | {} |",
            iox.rate_hz.unwrap_or(0.0),
            iox.n,
            iox.cycles.unwrap_or(0),
            iox.missed_deadlines.unwrap_or(0),
            floor.missed_deadlines.unwrap_or(0)
        )?;
    }
    Ok(())
}

/// How Shoal's lockstep fleet grows: start-up, tick rate and resident memory against N, from
/// the iceoryx2 lockstep cases (one row per N, its median round).
fn scaling_table(s: &mut String, records: &[CaseRecord]) -> std::fmt::Result {
    let rows: Vec<&CaseRecord> = records
        .iter()
        .filter(|r| {
            r.transport == "iceoryx2" && r.mode == "lockstep" && r.error.is_none() && r.n > 1
        })
        .filter(|r| r.memory.is_some() && r.startup_s.is_some())
        .collect();
    if rows.is_empty() {
        return Ok(());
    }
    writeln!(
        s,
        "\n## Scaling with the fleet (Shoal, lockstep)\n\nStart-up: spawn of the first process to every process connected. Memory: PSS (shared pages split among the processes mapping them: what the fleet costs the machine) of every process and the launcher, once all had connected; per vehicle, its mean PSS and RSS.\n"
    )?;
    writeln!(
        s,
        "| N | placement | start-up, s | ticks/s | vehicle-steps/s | memory, MiB | per vehicle PSS, KiB | per vehicle RSS, KiB |"
    )?;
    writeln!(s, "|---:|---|---:|---:|---:|---:|---:|---:|")?;
    for r in rows {
        let m = r.memory.unwrap_or_default();
        writeln!(
            s,
            "| {} | {} | {:.2} | {:.0} | {:.0} | {:.0} | {:.0} | {:.0} |",
            r.n,
            r.pin,
            r.startup_s.unwrap_or(0.0),
            r.ticks_per_s,
            r.ticks_per_s * r.n as f64,
            m.total_pss_bytes as f64 / (1 << 20) as f64,
            m.vehicle_pss_bytes as f64 / 1024.0,
            m.vehicle_rss_bytes as f64 / 1024.0
        )?;
    }
    Ok(())
}

/// What the replay record costs: each realtime case's CPU per tick with the record
/// (`iceoryx2`) beside the same case without it (`iceoryx2-unrecorded`), in this run.
fn replay_record_table(s: &mut String, records: &[CaseRecord]) -> std::fmt::Result {
    let pairs = realtime_pairs(records, "iceoryx2-unrecorded");
    if pairs.is_empty() {
        return Ok(());
    }
    writeln!(
        s,
        "\n## Recording for replay (`shoal replay`)\n\nCPU time of all the fleet's processes per coordinator tick, us, with the replay record (every realtime run keeps one) and without it (`--no-replay-record`), same run. The vehicles' rows carry what they followed in either case; the record adds the coordinator's tick record ({} + 16 N bytes per tick) and keeps the parts.\n",
        24
    )?;
    writeln!(
        s,
        "| rate | N | recorded | unrecorded | recorded / unrecorded |"
    )?;
    writeln!(s, "|---:|---:|---:|---:|---:|")?;
    for (rec, un) in pairs {
        let ratio = if un.cpu_us_per_tick > 0.0 {
            format!("{:.3}", rec.cpu_us_per_tick / un.cpu_us_per_tick)
        } else {
            "-".into()
        };
        writeln!(
            s,
            "| {} Hz | {} | {:.1} | {:.1} | {ratio} |",
            rec.rate_hz.unwrap_or(0.0),
            rec.n,
            rec.cpu_us_per_tick,
            un.cpu_us_per_tick
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_follows_the_quantile_points() {
        let cdf = [(10.0, 0.0), (20.0, 0.5), (100.0, 1.0)];
        let s = resample(&cdf, 1000);
        let below_20 = s.iter().filter(|&&x| x <= 20.0).count();
        assert!((495..=505).contains(&below_20), "{below_20}");
        assert!(s.iter().all(|&x| (10.0..=100.0).contains(&x)));
    }

    fn case(rounds: &[f64]) -> Option<Rates> {
        let mut r = CaseRecord::lockstep(
            Transport::Iceoryx2,
            6,
            100,
            &shoal_ipc::percentiles::Percentiles::default(),
        );
        r.round_ticks_per_s = rounds.to_vec();
        let mut sorted = rounds.to_vec();
        sorted.sort_by(f64::total_cmp);
        r.ticks_per_s = sorted[(sorted.len() - 1) / 2];
        rates(Some(&r))
    }

    #[test]
    fn ratios_are_the_median_of_the_per_round_ratios_with_their_range() {
        // Per round: 0.5, 0.8, 0.6 -> median 0.6; the ratio of the medians would be 0.6 too
        // here, but a slow round on one side only must not decide it.
        let a = case(&[50.0, 80.0, 60.0]);
        let b = case(&[100.0, 100.0, 100.0]);
        assert_eq!(ratio(a.clone(), b), "0.60 (0.50-0.80)");
        assert_eq!(ratio(case(&[50.0]), case(&[200.0])), "0.25");
        assert_eq!(ratio(a, None), "-");
    }

    #[test]
    fn the_best_floor_is_the_fastest_placement_measured_in_each_round() {
        let best = best_floor(&[
            case(&[100.0, 300.0]),
            case(&[200.0, 150.0]),
            case(&[150.0, 350.0]),
        ])
        .unwrap();
        assert_eq!(best.rounds, vec![200.0, 350.0]);
        // A placement that failed leaves the others; none measured, no best.
        let two = best_floor(&[case(&[100.0]), None, case(&[120.0])]).unwrap();
        assert_eq!(two.rounds, vec![120.0]);
        assert!(best_floor(&[None, None]).is_none());
    }

    #[test]
    fn floor_plus_work_adds_the_two_tick_times() {
        // Round 1: 1/100 s + 1/300 s per tick = 1/75 s; round 2: 1/200 + 1/200 = 1/100.
        let floor = case(&[100.0, 200.0]);
        let work = case(&[300.0, 200.0]);
        let bound = floor_plus_work(floor, work).expect("both cases ok");
        assert_eq!(bound.rounds.len(), 2);
        assert!((bound.rounds[0] - 75.0).abs() < 1e-9);
        assert!((bound.rounds[1] - 100.0).abs() < 1e-9);
        // The medians (lower middles: 100 and 200) give 1/(1/100 + 1/200).
        assert!(
            (bound.median - 200.0 / 3.0).abs() < 1e-9,
            "{}",
            bound.median
        );
    }
}
