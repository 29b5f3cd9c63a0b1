//! Running the cases: every case of a plan, the lockstep ones round after round
//! ([`run_plan`], [`run_rounds`]); one case of each kind ([`run_case`]): Shoal's real path
//! (`iox`), the multi-process baselines (UDS: `uds`; the futex floor: `floor`), the timer floor
//! ([`timer_floor`]) and in-process ([`in_process`]).

use crate::case_progress::CaseProgress;
use crate::options::{BenchChildArgs, BenchChildRole, BenchOptions};
use crate::plan::{Case, Plan};
use crate::records::{median_round, slow_loop, CaseRecord, Transport};
use crate::{iox, timer};
use anyhow::{bail, Context, Result};
use shoal_base::children::{ChildSet, Spawn};
use shoal_base::choice::Choice as _;
use shoal_base::output::OutputDir;
use shoal_base::placement::Pin;
use shoal_core::scenario::Scenario;
use shoal_ipc::percentiles::{histogram, Percentiles};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Where a bench run's cases put their files.
pub struct CaseDirs<'a> {
    /// The bench directory (its `.scratch-*` directories hold the baselines' row files and logs).
    pub out: &'a OutputDir,
    /// Generated scenarios, one per (N, steps) shape.
    pub scenarios: PathBuf,
    /// Results directories of the `shoal run` cases.
    pub case_root: PathBuf,
    /// `--pin auto`: the lockstep placement probed for each fleet size (as `shoal run`
    /// probes it), used by the iceoryx2 and UDS cases alike.
    pub lockstep_pins: std::collections::BTreeMap<usize, shoal_base::placement::Pin>,
}

impl<'a> CaseDirs<'a> {
    /// The placement of a lockstep case of `n` vehicles: the probed one for `--pin auto`.
    pub fn lockstep_pin(&self, args: &BenchOptions, n: usize) -> shoal_base::placement::Pin {
        self.lockstep_pins
            .get(&n)
            .copied()
            .unwrap_or(args.pin.resolve(false))
    }

    /// `scenarios/` and `cases/` of `out`, created.
    pub fn create(out: &'a OutputDir) -> Result<Self> {
        let dirs = Self {
            out,
            scenarios: out.join("scenarios"),
            case_root: out.join("cases"),
            lockstep_pins: std::collections::BTreeMap::new(),
        };
        for d in [&dirs.scenarios, &dirs.case_root] {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        Ok(dirs)
    }
}

/// Runs every case of `plan`: the lockstep ones in `args.rounds()` rounds ([`run_rounds`]),
/// then the realtime ones once each. A case that fails is recorded as failed
/// ([`Case::failed`]) and the run goes on.
pub fn run_plan(plan: &Plan, args: &BenchOptions, dirs: &mut CaseDirs) -> Vec<CaseRecord> {
    let rounds = args.rounds();
    let (lockstep, realtime) = plan.split();
    if args.pin == shoal_base::placement::Pin::Auto {
        for case in &lockstep {
            if let Case::Lockstep { n, .. } = **case {
                dirs.lockstep_pins
                    .entry(n)
                    .or_insert_with(|| shoal_supervise::probe::probe_lockstep(n).pin);
            }
        }
        eprintln!(
            "shoal bench: --pin auto chose, by N: {:?}",
            dirs.lockstep_pins
        );
    }
    let dirs = &*dirs;
    let mut progress = CaseProgress::new(lockstep.len() * rounds as usize + realtime.len());
    let mut measure = |case: &Case, label: &str| {
        progress.start(label);
        let t0 = Instant::now();
        let record = run_case(case, args, dirs);
        let record = record.unwrap_or_else(|e| case.failed(&e));
        progress.finish(&record, t0.elapsed().as_secs_f64());
        record
    };
    let mut records = run_rounds(&lockstep, rounds, &mut measure);
    for case in realtime {
        records.push(measure(case, &case.label()));
    }
    progress.end();
    records
}

/// Runs `cases` `rounds` times with `measure(case, label)` and returns one record per case,
/// in plan order: its median round ([`median_round`]). Round after round, so that a stretch
/// of heavy load on the machine hits one round of every case rather than every round of a
/// few.
pub fn run_rounds(
    cases: &[&Case],
    rounds: u32,
    measure: &mut dyn FnMut(&Case, &str) -> CaseRecord,
) -> Vec<CaseRecord> {
    let mut by_case: Vec<Vec<CaseRecord>> = vec![Vec::new(); cases.len()];
    for round in 1..=rounds {
        for (case, runs) in cases.iter().zip(&mut by_case) {
            let label = if rounds > 1 {
                format!("{} round {round}/{rounds}", case.label())
            } else {
                case.label()
            };
            runs.push(measure(case, &label));
        }
    }
    by_case.into_iter().filter_map(median_round).collect()
}

/// Runs one case and measures it.
pub fn run_case(case: &Case, args: &BenchOptions, dirs: &CaseDirs) -> Result<CaseRecord> {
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
            let scenario = dirs.scenarios.join(format!("lockstep-{tag}.toml"));
            if !scenario.exists() {
                iox::write_scenario(&scenario, n, steps, control_steps)?;
            }
            // Generous: the slowest transport at N = 256 does a few hundred ticks/s.
            let timeout = Duration::from_secs(120);
            match t {
                Transport::Iceoryx2 => {
                    let dir = dirs.case_root.join(format!("iceoryx2-lockstep-{tag}"));
                    let spec = iox::RunSpec {
                        scenario: &scenario,
                        case_dir: &dir,
                        pin: dirs.lockstep_pin(args, n),
                        realtime_time_scale: None,
                        timeout,
                        replay_record: false,
                    };
                    iox::lockstep(&spec, n, steps).map(|r| slow_loop(r, control_steps))
                }
                Transport::Uds => {
                    let scratch = scratch_dir(dirs.out.path())?;
                    let pin = dirs.lockstep_pin(args, n);
                    uds(n, steps, &scenario, scratch.path(), pin, timeout)
                }
                Transport::FloorPinned | Transport::FloorUnpinned | Transport::FloorSplit => {
                    let scratch = scratch_dir(dirs.out.path())?;
                    floor(t, n, steps, scratch.path(), timeout)
                }
                Transport::InProcess => {
                    in_process(n, steps, &scenario).map(|r| slow_loop(r, control_steps))
                }
                Transport::TimerFloor | Transport::Iceoryx2Unrecorded => {
                    bail!("{} is a realtime case", t.name())
                }
            }
        }
        Case::Realtime {
            t: Transport::TimerFloor,
            n,
            rate_hz,
            steps,
        } => {
            let scratch = scratch_dir(dirs.out.path())?;
            timer_floor(n, steps, rate_hz, scratch.path())
        }
        Case::Realtime {
            t,
            n,
            rate_hz,
            steps,
        } => {
            let scenario = dirs
                .scenarios
                .join(format!("realtime-n{n}-{rate_hz}hz.toml"));
            iox::write_scenario(&scenario, n, steps, 1)?;
            let dir = dirs
                .case_root
                .join(format!("{}-realtime-n{n}-{rate_hz}hz", t.name()));
            let time_scale = rate_hz * iox::DT_S;
            let spec = iox::RunSpec {
                scenario: &scenario,
                case_dir: &dir,
                pin: args.pin.resolve(true),
                realtime_time_scale: Some(time_scale),
                timeout: Duration::from_secs_f64(steps as f64 / rate_hz + 60.0),
                replay_record: t != Transport::Iceoryx2Unrecorded,
            };
            let mut r = iox::realtime(&spec, n, steps, rate_hz)?;
            r.transport = t.name().into();
            Ok(r)
        }
    }
}

/// The futex floor of a lockstep case, placed as its transport says (one CPU, unpinned, or
/// split over the CPUs), measured by `shoal_supervise::floor_run` as `--pin auto`'s probe
/// measures it.
fn floor(
    t: Transport,
    n: usize,
    steps: u64,
    scratch: &Path,
    timeout: Duration,
) -> Result<CaseRecord> {
    let pin = match t {
        Transport::FloorPinned => Pin::OneCpu,
        Transport::FloorSplit => Pin::Spread,
        _ => Pin::None,
    };
    let run = shoal_supervise::floor_run::measure(n, steps, pin, scratch, timeout)?;
    let mut r = CaseRecord::lockstep(t, n, steps, &run.tick_us);
    r.ticks = run.ticks;
    r.ticks_per_s = run.ticks_per_s;
    r.cpu_us_per_tick = run.cpu_s * 1e6 / (steps + 1) as f64;
    r.pin = pin.name().into();
    Ok(r)
}

/// The Unix-socket baseline of a lockstep case: the same exchange over Unix datagram sockets.
fn uds(
    n: usize,
    steps: u64,
    scenario: &Path,
    scratch: &Path,
    pin: Pin,
    timeout: Duration,
) -> Result<CaseRecord> {
    let socket = format!("shoal-bench-{}-n{n}", std::process::id());
    let command = |index: usize| -> Result<std::process::Command> {
        let role = if index == 0 {
            BenchChildRole::UdsCoordinator
        } else {
            BenchChildRole::UdsVehicle
        };
        let mut a = BenchChildArgs::new(role, n, steps);
        a.id = index as u32;
        a.cpu = pin.cpu_for(index);
        a.scenario = Some(scenario.to_owned());
        a.socket = Some(socket.clone());
        a.rows = Some(if index == 0 {
            scratch.join("formation.csv")
        } else {
            scratch.join(format!("trajectory-{index}.csv"))
        });
        a.command()
    };
    let (result, cpu_s) =
        shoal_supervise::floor_run::run_tick_loop(n, (scratch, "uds"), timeout, &command)?;
    let mut r = CaseRecord::lockstep(Transport::Uds, n, steps, &result.tick_us);
    r.ticks = result.ticks;
    r.ticks_per_s = result.ticks as f64 / result.loop_wall_s;
    r.cpu_us_per_tick = cpu_s * 1e6 / (steps + 1) as f64;
    r.pin = pin.name().into();
    Ok(r)
}

/// The timer floor of a realtime case (`timer`), at the priority `shoal run` asks for.
fn timer_floor(n: usize, steps: u64, rate_hz: f64, scratch: &Path) -> Result<CaseRecord> {
    let mut args = BenchChildArgs::new(BenchChildRole::TimerFloor, n, steps);
    args.rate_hz = Some(rate_hz);
    let mut cmd = args.command()?;
    if std::env::var_os("SHOAL_RT_PRIORITY").is_none() {
        cmd.env(
            "SHOAL_RT_PRIORITY",
            shoal_base::placement::DEFAULT_RT_PRIORITY.to_string(),
        );
    }
    let cpu_before_s = shoal_ipc::process::children_cpu_s();
    let mut set = ChildSet::new();
    let mut how = Spawn::new("timer-floor", scratch.join("timer-floor.log"));
    how.stdout_lines = true;
    let floor = set.spawn(cmd, how)?;
    let timeout = Duration::from_secs_f64(steps as f64 / rate_hz + 60.0);
    let result = set
        .expect_line(floor, "result", timeout)
        .map_err(|e| set.with_log_tail(floor, e))?;
    set.wait_all(Duration::from_secs(30))?;
    drop(set);
    let cpu_s = shoal_ipc::process::children_cpu_s() - cpu_before_s;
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
fn in_process(n: usize, steps: u64, scenario: &Path) -> Result<CaseRecord> {
    let sc = Scenario::load(scenario).with_context(|| format!("loading {}", scenario.display()))?;
    let mut hist = histogram().context("creating a latency histogram")?;
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    let cpu_before_s = shoal_ipc::process::thread_cpu_s();
    let mut laws = shoal_run::laws::laws_for(&sc)?;
    shoal_core::sim::run_in_process(&sc, &mut laws, &mut Discard, &mut |_, _| {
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
    let cpu_s = shoal_ipc::process::thread_cpu_s() - cpu_before_s;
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

/// A case's scratch directory in the bench directory (the baselines' row files and logs),
/// removed with the returned guard.
fn scratch_dir(out: &Path) -> Result<tempfile::TempDir> {
    tempfile::Builder::new()
        .prefix(".scratch-")
        .tempdir_in(out)
        .with_context(|| format!("creating a scratch directory in {}", out.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lockstep(t: Transport, n: usize, steps: u64, control_steps: u64) -> Case {
        Case::Lockstep {
            t,
            n,
            steps,
            control_steps,
        }
    }

    #[test]
    fn lockstep_cases_run_round_after_round_and_each_reports_its_median_round() {
        let a = lockstep(Transport::Uds, 1, 100, 1);
        let b = lockstep(Transport::Iceoryx2, 3, 100, 1);
        // Rates by call: a, b, a, b, a, b.
        let mut rates = [10.0, 5.0, 30.0, 1.0, 20.0, 3.0].into_iter();
        let mut labels = Vec::new();
        let mut measure = |case: &Case, label: &str| {
            labels.push(label.to_owned());
            let mut r = case.failed(&anyhow::anyhow!("unused"));
            r.error = None;
            r.ticks_per_s = rates.next().unwrap();
            r
        };
        let records = run_rounds(&[&a, &b], 3, &mut measure);
        assert_eq!(
            labels,
            [
                "lockstep uds N=1 (100 steps) round 1/3",
                "lockstep iceoryx2 N=3 (100 steps) round 1/3",
                "lockstep uds N=1 (100 steps) round 2/3",
                "lockstep iceoryx2 N=3 (100 steps) round 2/3",
                "lockstep uds N=1 (100 steps) round 3/3",
                "lockstep iceoryx2 N=3 (100 steps) round 3/3",
            ]
        );
        assert_eq!(records.len(), 2);
        assert_eq!(
            (records[0].transport.as_str(), records[0].ticks_per_s),
            ("uds", 20.0)
        );
        assert_eq!(records[0].round_ticks_per_s, [10.0, 30.0, 20.0]);
        assert_eq!(
            (records[1].transport.as_str(), records[1].ticks_per_s),
            ("iceoryx2", 3.0)
        );
        assert_eq!(records[1].round_ticks_per_s, [5.0, 1.0, 3.0]);
    }

    #[test]
    fn a_single_round_labels_its_cases_without_a_round_number() {
        let a = lockstep(Transport::InProcess, 6, 100, 1);
        let mut labels = Vec::new();
        let mut measure = |case: &Case, label: &str| {
            labels.push(label.to_owned());
            case.failed(&anyhow::anyhow!("x"))
        };
        let records = run_rounds(&[&a], 1, &mut measure);
        assert_eq!(labels, ["lockstep in-process N=6 (100 steps)"]);
        assert_eq!(records[0].error.as_deref(), Some("x"));
    }

    #[test]
    fn in_process_measures_one_interval_per_coordinator_tick() {
        let dir = tempfile::tempdir().unwrap();
        for (steps, control_steps, ticks) in [(50, 1, 50), (100, 10, 10)] {
            let scenario = dir.path().join(format!("s{control_steps}.toml"));
            iox::write_scenario(&scenario, 3, steps, control_steps).unwrap();
            let r = in_process(3, steps, &scenario).unwrap();
            assert_eq!(
                (r.transport.as_str(), r.mode.as_str()),
                ("in-process", "lockstep")
            );
            assert_eq!((r.n, r.steps, r.ticks, r.samples), (3, steps, ticks, ticks));
            assert!(r.ticks_per_s > 0.0 && r.cpu_us_per_tick >= 0.0, "{r:?}");
            assert!(r.p50_us <= r.p99_us && r.p99_us <= r.max_us, "{r:?}");
        }
    }

    #[test]
    fn an_in_process_slow_loop_case_writes_its_scenario_and_is_recorded_as_slow_loop() {
        let dir = tempfile::tempdir().unwrap();
        let out = OutputDir::prepare(&dir.path().join("bench"), true).unwrap();
        let dirs = CaseDirs::create(&out).unwrap();
        let args = BenchOptions::quick(dir.path().join("unused"));
        let case = lockstep(Transport::InProcess, 3, 100, 10);
        let r = run_case(&case, &args, &dirs).unwrap();
        assert_eq!(
            (r.mode.as_str(), r.control_steps, r.ticks),
            ("slow-loop", 10, 10)
        );
        let scenario = dirs.scenarios.join("lockstep-n3-c10.toml");
        let sc = Scenario::load(&scenario).unwrap();
        assert_eq!((sc.n(), sc.steps, sc.control_steps), (3, 100, 10));
    }

    #[test]
    fn the_timer_floor_is_refused_as_a_lockstep_case() {
        let dir = tempfile::tempdir().unwrap();
        let out = OutputDir::prepare(dir.path(), true).unwrap();
        let dirs = CaseDirs::create(&out).unwrap();
        let args = BenchOptions::quick(dir.path().join("unused"));
        let e = run_case(&lockstep(Transport::TimerFloor, 1, 100, 1), &args, &dirs).unwrap_err();
        assert_eq!(format!("{e}"), "timer-floor is a realtime case");
    }
}
