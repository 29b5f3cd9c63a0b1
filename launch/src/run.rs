//! `shoal run`: load and validate the scenario, prepare the results directory, execute the
//! chosen mode, then summarise (from the written CSVs), write `run.mcap` and plot.

use crate::cli::Mode;
use crate::output::{AtomicFile, OutputDir};
use crate::summary::{self, FormationSpec, Limits, ProcessEntry, Status, Summary};
use crate::BadInput;
use anyhow::{Context, Result};
use shoal_core::event::Event;
use shoal_core::faults::{Fault, Target};
use shoal_core::formation::FormationStep;
use shoal_core::scenario::Scenario;
use shoal_core::sim::{self, RowSink};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// What `shoal run` was asked to do.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Results directory (default `out/<name>`).
    pub out: Option<PathBuf>,
    /// Execution mode.
    pub mode: Mode,
    /// Realtime: simulated seconds per wall second.
    pub time_scale: f64,
    /// CPU placement of the processes.
    pub pin: crate::supervise::Pin,
    /// Where the child binaries are (default: next to shoal).
    pub bin_dir: Option<PathBuf>,
    /// Faults to inject (scenario and command line), in time order.
    pub faults: Vec<Fault>,
    /// Fault specifications from the command line (parsed against the scenario in `run`).
    pub fault_specs: Vec<String>,
    /// Test fixtures: `WHO:KIND@T` (a vehicle id or `coordinator`, see `--misbehave`).
    pub misbehave: Vec<String>,
    /// Vehicles' restart settings.
    pub restart_vehicles: crate::supervise::Restart,
    /// The coordinator's restart settings.
    pub restart_coordinator: crate::supervise::Restart,
    /// Coordinator: a vehicle silent this long (ms) is lost.
    pub hang_deadline_ms: Option<f64>,
    /// Vehicles: a coordinator silent this long (ms) is lost.
    pub coordinator_deadline_ms: Option<f64>,
    /// Children log JSON.
    pub log_json: bool,
    /// Realtime: SCHED_FIFO priority asked for (0: normal scheduling).
    pub rt_priority: u32,
    /// Overwrite a non-empty results directory.
    pub force: bool,
    /// No progress bar, no summary table.
    pub quiet: bool,
    /// Draw plots after the run.
    pub plots: bool,
    /// Realtime: keep the replay record (`DIR/replay/`).
    pub replay_record: bool,
    /// Where the processes go and why (set by `run` from `pin`).
    pub placement: Option<crate::supervise::Placement>,
    /// A fleet across hosts: the vehicles elsewhere and where they join (`--zenoh-listen`).
    pub remote: Option<crate::bridge::RemoteOptions>,
}

/// Runs a scenario end to end.
pub fn run(opts: &RunOptions) -> Result<()> {
    let sc = Scenario::load(&opts.scenario)?;
    if !(opts.time_scale.is_finite() && opts.time_scale > 0.0) {
        return Err(BadInput(format!(
            "--time-scale {}: must be a number > 0",
            opts.time_scale
        ))
        .into());
    }
    let mut opts = opts.clone();
    opts.faults = sc.faults.clone();
    for spec in &opts.fault_specs {
        opts.faults.extend(
            shoal_core::faults::parse(spec, sc.n(), sc.duration_s)
                .map_err(|e| BadInput(format!("--fault: {e}")))?,
        );
    }
    opts.faults.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    crate::check::refuse_for_mode(&sc, opts.mode, !opts.faults.is_empty())?;
    parse_misbehave(&opts.misbehave, sc.n())?;
    if let Some(remote) = &mut opts.remote {
        if opts.mode == Mode::InProcess {
            return Err(BadInput(
                "--zenoh-listen: a fleet across hosts runs in --mode lockstep or realtime".into(),
            )
            .into());
        }
        crate::bridge::prepare_remote(remote, sc.n(), &opts.faults, &opts.misbehave)?;
    }
    if opts.mode != Mode::InProcess {
        // Before anything is written: a refused run root leaves no results directory.
        crate::namespace::check_private_dir(&crate::namespace::roots_dir())?;
        // The fleet's open files (the coordinator's 6 per vehicle), for every child.
        shoal_ipc::capacity::plan(sc.n())
            .map_err(|e| BadInput(format!("{}: `vehicles`: {e}", sc.source.display())))?;
    }
    if !opts.misbehave.is_empty() && opts.mode == Mode::InProcess {
        return Err(BadInput("--misbehave needs separate processes".into()).into());
    }
    // After every check: the probe starts processes.
    let out_path = opts
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&sc.name));
    let out = OutputDir::prepare(&out_path, opts.force).map_err(|e| BadInput(format!("{e:#}")))?;
    let placement = match opts.mode {
        Mode::InProcess => None,
        mode => Some(crate::supervise::Placement::choose(
            opts.pin,
            mode == Mode::Realtime,
            sc.n(),
        )),
    };
    opts.pin = placement
        .as_ref()
        .map_or(opts.pin.resolve(opts.mode == Mode::Realtime), |p| p.pin);
    if let Some(p) = &placement {
        tracing::debug!(pin = p.pin.name(), why = p.why, "placement");
    }
    opts.placement = placement;
    let opts = &opts;
    // The run's own copy: the children read it (editing the source mid-run changes nothing),
    // and the results say what they are of.
    let source =
        std::fs::read(&sc.source).with_context(|| format!("reading {}", sc.source.display()))?;
    out.write("scenario.toml", &source)?;
    let progress = Progress::new(&sc, opts.quiet);
    let started = Instant::now();
    let end = match opts.mode {
        Mode::InProcess => MultiEnd::without_processes(run_in_process(&sc, &out, &progress)),
        Mode::Lockstep | Mode::Realtime => run_multi(&sc, &out, opts, &progress)?,
    };
    let wall = started.elapsed();
    progress.finish();
    let summary = write_summary(&sc, &out, &opts.how(), wall, &end)?;
    write_views(out.path(), end.outcome, opts.plots)?;
    if !opts.quiet {
        print!("{}", summary.table(out.path()));
    }
    Ok(())
}

/// What [`in_process_into`] writes beside a run's CSV files and `summary.json`.
#[derive(Debug, Clone, Copy)]
pub enum InProcessWrites<'a> {
    /// Nothing more: the measurement's own runs (`shoal bench`).
    RowsAndSummary,
    /// What `shoal run --mode in-process --quiet` writes: `scenario.toml` (this text),
    /// `run.mcap`, the plots and `report.html` (a sweep keeps the runs asked for this way).
    AsRun {
        /// The scenario's text.
        scenario_text: &'a str,
    },
}

/// One in-process run of `sc` into `out_path` (replaced if it exists): the CSV files,
/// `summary.json` and what `writes` says.
pub fn in_process_into(
    sc: &Scenario,
    out_path: &std::path::Path,
    writes: InProcessWrites,
) -> Result<()> {
    let out = OutputDir::prepare(out_path, true)?;
    if let InProcessWrites::AsRun { scenario_text } = writes {
        out.write("scenario.toml", scenario_text.as_bytes())?;
    }
    let progress = Progress::new(sc, true);
    let started = Instant::now();
    let end = MultiEnd::without_processes(run_in_process(sc, &out, &progress));
    let how = How {
        mode: Mode::InProcess,
        time_scale: 1.0,
        pin: crate::supervise::Pin::None,
        placement: None,
    };
    write_summary(sc, &out, &how, started.elapsed(), &end)?;
    match writes {
        InProcessWrites::AsRun { .. } => write_views(out.path(), end.outcome, true)?,
        InProcessWrites::RowsAndSummary => end.outcome?,
    }
    Ok(())
}

struct FileSink {
    trajectory: AtomicFile,
    formation: AtomicFile,
}

impl RowSink for FileSink {
    fn trajectory(&mut self, text: &str) -> std::io::Result<()> {
        self.trajectory
            .write_all(text.as_bytes())
            .map_err(std::io::Error::other)
    }
    fn formation(&mut self, text: &str) -> std::io::Result<()> {
        self.formation
            .write_all(text.as_bytes())
            .map_err(std::io::Error::other)
    }
}

fn run_in_process(sc: &Scenario, out: &OutputDir, progress: &Progress) -> Result<()> {
    let mut sink = FileSink {
        trajectory: out.create("trajectory.csv")?,
        formation: out.create("formation.csv")?,
    };
    let result = sim::run_in_process(sc, &mut sink, &mut |k, step| progress.step(k, step));
    // Rows up to a failure are kept (summary.json then says "failed"): they are what the user
    // needs to see why it failed.
    sink.trajectory.commit()?;
    sink.formation.commit()?;
    result.context("in-process run")
}

/// How the execution part of a run ended, and what the processes reported.
struct MultiEnd {
    outcome: Result<()>,
    processes: Vec<ProcessEntry>,
    children_cpu_s: Option<f64>,
    events: Vec<Event>,
    /// Spawn of the first process to every process ready, s (None: never all ready).
    startup_s: Option<f64>,
    /// The processes' memory once all were ready.
    memory: Option<crate::summary::FleetMemory>,
    /// Recovered from a dead launcher's parts (`shoal recover`): no wall time, no counters.
    recovered: bool,
}

impl MultiEnd {
    /// The end of a run that had no child processes (in-process, or recovered from parts).
    fn without_processes(outcome: Result<()>) -> Self {
        Self {
            outcome,
            processes: Vec::new(),
            children_cpu_s: None,
            events: Vec::new(),
            startup_s: None,
            memory: None,
            recovered: false,
        }
    }
}

/// The file in `.parts/` that says how a run was started.
const RUN_RECORD: &str = "run.json";

/// The file in `.parts/` the vehicle processes read the scenario from (its JSON form).
const VEHICLE_SCENARIO: &str = "scenario.json";

/// How a multi-process run was started: what its summary needs that its parts do not say.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct How {
    /// Its mode.
    pub mode: Mode,
    /// Its time scale.
    pub time_scale: f64,
    /// Its placement.
    pub pin: crate::supervise::Pin,
    /// Why that placement (multi-process runs).
    #[serde(default)]
    pub placement: Option<crate::supervise::Placement>,
}

impl RunOptions {
    /// How this run is started.
    fn how(&self) -> How {
        How {
            mode: self.mode,
            time_scale: self.time_scale,
            pin: self.pin,
            placement: self.placement.clone(),
        }
    }
}

/// What a user opens, from the results just written: `run.mcap`, the plots (with `plots`,
/// when the run did not fail) and `report.html`. A failed run gets its MCAP file and page too
/// (its rows up to the failure are what the user looks at), and then its own error.
fn write_views(dir: &std::path::Path, outcome: Result<()>, plots: bool) -> Result<()> {
    let mcap = crate::export::write_run_mcap(dir)
        .context("writing run.mcap (write it again with `shoal export DIR --mcap`)");
    let drawn = match (&outcome, plots) {
        (Ok(()), true) => {
            crate::plot::render_run(dir).context("drawing plots (redraw with `shoal plot DIR`)")
        }
        _ => Ok(Vec::new()),
    };
    let report = crate::report::write_run_report(dir)
        .context("writing report.html (write it again with `shoal report DIR`)");
    outcome?;
    mcap?;
    drawn?;
    report?;
    Ok(())
}

/// `shoal recover DIR`: turns the parts a run left when its launcher died (killed) into its
/// results: the CSV files, `summary.json` (status `recovered`), an empty `events.jsonl` (the
/// launcher's log died with it) and plots; a realtime run's parts stay as its replay record.
pub fn recover(dir: &std::path::Path) -> Result<()> {
    let parts = dir.join(".parts");
    let record = parts.join(RUN_RECORD);
    let how: How = match std::fs::read(&record) {
        Ok(bytes) => serde_json::from_slice(&bytes).map_err(|e| {
            BadInput(format!("{}: not a Shoal run record: {e}", record.display()))
        })?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(BadInput(format!(
                "{}: nothing to recover (no .parts/run.json: not the parts of a run whose launcher died)",
                dir.display()
            ))
            .into())
        }
        Err(e) => return Err(e).with_context(|| format!("reading {}", record.display())),
    };
    let sc = Scenario::load(&dir.join("scenario.toml"))?;
    // The dead launcher's iceoryx2 leftovers go too (as at any run's start).
    crate::namespace::clean_stale();
    let out = OutputDir::existing(dir);
    crate::merge::merge_parts(&out, &parts, &sc)?;
    out.write("events.jsonl", b"")?;
    let end = MultiEnd {
        recovered: true,
        ..MultiEnd::without_processes(Ok(()))
    };
    let summary = write_summary(&sc, &out, &how, Duration::ZERO, &end)?;
    let recorded = crate::merge::formation_part(&parts, 0);
    if how.mode == Mode::Realtime && shoal_ipc::rowfile::ticks_path(&recorded).exists() {
        crate::replay::keep_record(&sc, dir, &parts)?;
    } else {
        std::fs::remove_dir_all(&parts).context("removing the parts directory")?;
    }
    write_views(dir, end.outcome, true)?;
    print!("{}", summary.table(dir));
    Ok(())
}

/// The `--misbehave WHO:KIND@T` test fixtures of a fleet of `n`.
fn parse_misbehave(
    specs: &[String],
    n: usize,
) -> Result<Vec<(Target, shoal_ipc::control::Misbehave)>, BadInput> {
    specs
        .iter()
        .map(|spec| {
            let bad = |why: String| BadInput(format!("--misbehave {spec}: {why}"));
            let (who, what) = spec
                .split_once(':')
                .ok_or_else(|| bad("expected WHO:KIND@T".into()))?;
            let who = match who {
                "coordinator" => Target::Coordinator,
                id => match id.parse::<u32>() {
                    Ok(id) if (1..=n as u32).contains(&id) => Target::Vehicle(id),
                    _ => return Err(bad(format!("`{id}` is neither `coordinator` nor 1..={n}"))),
                },
            };
            Ok((who, what.parse().map_err(bad)?))
        })
        .collect()
}

/// Lockstep or realtime: N vehicle processes and a coordinator. Errors before the start (a
/// child that cannot start or connect) leave no CSV; after the start, whatever the processes
/// wrote is merged into the results, even when the run failed or was interrupted.
fn run_multi(
    sc: &Scenario,
    out: &OutputDir,
    opts: &RunOptions,
    progress: &Progress,
) -> Result<MultiEnd> {
    use crate::supervise::{self, ChildSpec, EventLog, Fleet, Outcome, Plan};
    use shoal_ipc::control::{
        ChildArgs, CoordinatorArgs, Pause, Rejoin, Timing, ToChild, VehicleArgs,
    };
    supervise::install_signal_handlers()?;
    let timing = if opts.mode == Mode::Realtime {
        shoal_ipc::control::Timing::Realtime
    } else {
        shoal_ipc::control::Timing::Lockstep
    };
    let parts = out.join(".parts");
    let logs = out.join("logs");
    std::fs::create_dir_all(&parts).context("creating the parts directory")?;
    std::fs::create_dir_all(&logs).context("creating the logs directory")?;
    let scenario_copy = out.join("scenario.toml");
    let coordinator_bin = supervise::binary(opts.bin_dir.as_deref(), "shoal-coordinator")?;
    let vehicle_bin = supervise::binary(opts.bin_dir.as_deref(), "shoal-vehicle")?;
    let cpu_before = supervise::children_cpu_s();
    let mut fleet = Fleet::new()?;
    let (prefix, root) = (fleet.ns.prefix.clone(), fleet.ns.root.clone());
    let vehicle_part = |id: u32| crate::merge::vehicle_part(&parts, id);
    let formation_part = |inc: u32| crate::merge::formation_part(&parts, inc);
    // How the run was started, for `shoal recover` if this launcher dies.
    let record = serde_json::to_vec_pretty(&opts.how()).context("serialising run.json")?;
    std::fs::write(parts.join(RUN_RECORD), record).context("writing .parts/run.json")?;
    // The vehicles read the scenario in its exact JSON form (see `Scenario::config_json`).
    let vehicle_scenario = parts.join(VEHICLE_SCENARIO);
    std::fs::write(&vehicle_scenario, sc.config_json())
        .with_context(|| format!("writing {}", vehicle_scenario.display()))?;
    let log_name = |base: String, inc: u32| {
        if inc == 0 {
            logs.join(format!("{base}.log"))
        } else {
            logs.join(format!("{base}-{inc}.log"))
        }
    };
    let fixtures = parse_misbehave(&opts.misbehave, sc.n())?;
    let misbehave_of = |role: Target| {
        fixtures
            .iter()
            .find(|(who, _)| *who == role)
            .map(|(_, m)| *m)
    };
    let make_spec = |role: Target,
                     incarnation: u32,
                     faults: &[Fault],
                     rendezvous_at: Option<f64>|
     -> ChildSpec {
        let run = ChildArgs {
            scenario: match role {
                Target::Vehicle(_) => vehicle_scenario.clone(),
                Target::Coordinator => scenario_copy.clone(),
            },
            prefix: prefix.clone(),
            root: root.clone(),
            rows: match role {
                Target::Coordinator => formation_part(incarnation),
                Target::Vehicle(id) => vehicle_part(id),
            },
            timing,
            time_scale: opts.time_scale,
            incarnation,
            log_json: opts.log_json,
            no_replay_record: !opts.replay_record,
        };
        let (program, args, log, cpu) = match role {
            Target::Coordinator => (
                coordinator_bin.clone(),
                CoordinatorArgs {
                    run,
                    hang_deadline_ms: opts.hang_deadline_ms,
                    report_at: faults.iter().map(|f| f.t_s).collect(),
                    rejoin_at: Rejoin::of_faults(faults),
                    pause: Pause::of_faults(faults),
                    rendezvous_at,
                    misbehave: misbehave_of(role),
                }
                .to_args(),
                log_name("coordinator".into(), incarnation),
                opts.pin.cpu_for(0),
            ),
            Target::Vehicle(id) => (
                vehicle_bin.clone(),
                VehicleArgs {
                    run,
                    id,
                    coordinator_deadline_ms: opts.coordinator_deadline_ms,
                    misbehave: misbehave_of(role),
                }
                .to_args(),
                log_name(format!("vehicle-{id}"), incarnation),
                opts.pin.cpu_for(id as usize),
            ),
        };
        // Realtime processes ask for SCHED_FIFO (granted to root; ignored otherwise) unless the
        // user chose otherwise: scheduling noise is what realtime runs measure.
        let env = match (opts.mode, std::env::var("SHOAL_RT_PRIORITY")) {
            (Mode::Realtime, Err(_)) => {
                vec![("SHOAL_RT_PRIORITY".to_owned(), opts.rt_priority.to_string())]
            }
            _ => Vec::new(),
        };
        ChildSpec {
            role,
            program,
            args,
            log,
            cpu,
            env,
        }
    };
    let spawn_started = Instant::now();
    let connect_deadline = Duration::from_secs(10) + Duration::from_millis(50 * sc.n() as u64);
    let remote_ids = opts.remote.as_ref().map_or(&[][..], |r| &r.remote[..]);
    // A fleet across hosts: the bridge stands in for the remote vehicles from the start.
    let mut bridge = match &opts.remote {
        Some(r) => Some(crate::bridge::CoordinatorHost::start(
            r,
            sc,
            &fleet.ns,
            &crate::bridge::RunInfo {
                mode: opts.mode,
                time_scale: opts.time_scale,
                coordinator_deadline_ms: opts.coordinator_deadline_ms,
                replay_record: opts.replay_record,
                t0_coordinator_ns: None,
            },
        )?),
        None => None,
    };
    let bridge_pin = bridge
        .as_ref()
        .and_then(|_| crate::supervise::pin_bridge_with_fleet(std::process::id() as i32, opts.pin));
    let connected = (|| -> Result<()> {
        fleet.spawn(make_spec(Target::Coordinator, 0, &opts.faults, None))?;
        for v in sc
            .vehicles
            .iter()
            .filter(|v| !remote_ids.contains(&v.vehicle_id))
        {
            fleet.spawn(make_spec(Target::Vehicle(v.vehicle_id), 0, &[], None))?;
        }
        fleet.wait_ready(connect_deadline)?;
        if let Some(b) = &bridge {
            b.wait_joined(&opts.scenario)?;
        }
        Ok(())
    })();
    if let Err(e) = connected {
        // Nothing ran: no part holds a row (a full disk, a full /dev/shm, a missing binary),
        // so none is left to look like a run to recover.
        drop(fleet);
        let _ = std::fs::remove_dir_all(&parts);
        return Err(e);
    }
    let startup_s = spawn_started.elapsed().as_secs_f64();
    tracing::debug!(startup_s, n = sc.n(), "every process connected");
    // Before the first tick, so that reading N processes' maps (~0.1 s at N = 1024) lands in
    // no tick; start-up is over and the run's rows are already reserved.
    let pids_of = |coordinator: bool| -> Vec<i32> {
        fleet
            .procs
            .iter()
            .filter(|p| (p.spec.role == Target::Coordinator) == coordinator)
            .map(|p| p.pid)
            .collect()
    };
    let memory = crate::summary::FleetMemory::measure(&pids_of(false), &pids_of(true));
    let t0_ns = shoal_ipc::clock::monotonic_ns() + shoal_ipc::sched::start_lead_ns(sc.n());
    if let Some(b) = &bridge {
        b.start_fleet(t0_ns)?;
    }
    fleet.broadcast(ToChild::Start { t0_ns });
    let mut log = EventLog::new(t0_ns);
    let mut plan = Plan::new(
        opts.faults.clone(),
        opts.restart_vehicles,
        opts.restart_coordinator,
    );
    if timing == Timing::Lockstep {
        // Frozen long enough for the vehicles to notice (twice their deadline, 750 ms).
        let deadline_s = opts.coordinator_deadline_ms.map_or(0.75, |ms| ms / 1e3);
        plan = plan.lockstep(Duration::from_secs_f64(2.0 * deadline_s));
    } else {
        let ahead = Duration::from_nanos(t0_ns.saturating_sub(shoal_ipc::clock::monotonic_ns()));
        plan = plan.realtime(Instant::now() + ahead, opts.time_scale);
    }
    let follow = formation_part(0);
    let outcome = fleet.supervise(&mut plan, &mut log, &make_spec, || {
        progress.follow_rows_file(&follow)
    });
    let processes = fleet
        .procs
        .iter()
        .map(|p| ProcessEntry {
            process: p.spec.role,
            pid: p.pid,
            stats: p.stats.clone(),
        })
        .collect();
    // The coordinator's last incarnation decides whether the run completed.
    let coordinator_failed = fleet
        .procs
        .iter()
        .rev()
        .find(|p| p.spec.role == Target::Coordinator)
        .filter(|p| !p.exit.is_some_and(|s| s.success()))
        .map(|p| {
            format!(
                "the coordinator did not finish ({}): {}",
                crate::supervise::describe(p.exit),
                supervise::last_line(&p.spec.log)
            )
        });
    drop(plan);
    if let Some(b) = bridge.as_mut() {
        b.stop_relay();
    }
    drop(fleet);
    let children_cpu_s = Some(supervise::children_cpu_s() - cpu_before);
    // The remote vehicles' rows and events, from their hosts.
    let fetched = match bridge.as_mut() {
        Some(b) => b.collect(&parts, t0_ns),
        None => Ok(Vec::new()),
    };
    if let Some(b) = bridge.take() {
        b.close();
    }
    drop(bridge_pin);
    let fetched = match fetched {
        Ok(events) => {
            log.entries.extend(events);
            Ok(())
        }
        Err(e) => Err(e),
    };
    crate::merge::merge_parts(out, &parts, sc).with_context(|| {
        format!(
            "making the results (every row is kept in {}: once there is room, `shoal recover {}` makes them)",
            parts.display(),
            out.path().display()
        )
    })?;
    log.finish();
    let jsonl = log.jsonl().context("serialising events.jsonl")?;
    out.write("events.jsonl", jsonl.as_bytes())?;
    // A realtime run keeps what its processes consumed: `shoal replay` re-runs it from there.
    if timing == Timing::Realtime && opts.replay_record {
        crate::replay::keep_record(sc, out.path(), &parts)?;
    } else {
        std::fs::remove_dir_all(&parts).context("removing the parts directory")?;
    }
    let outcome = match (outcome, coordinator_failed) {
        (Outcome::Interrupted, _) => Err(crate::Interrupted.into()),
        (Outcome::Completed, Some(msg)) => Err(anyhow::anyhow!(msg)),
        (Outcome::Completed, None) => fetched,
    };
    Ok(MultiEnd {
        outcome,
        processes,
        children_cpu_s,
        events: log.entries,
        startup_s: Some(startup_s),
        memory: Some(memory),
        recovered: false,
    })
}

fn write_summary(
    sc: &Scenario,
    out: &OutputDir,
    opts: &How,
    wall: Duration,
    end: &MultiEnd,
) -> Result<Summary> {
    let (mode, error) = (opts.mode, end.outcome.as_ref().err());
    let trajectory = sc.formation.trajectory.clone();
    let center_at = move |t: f64| {
        let p = trajectory.at(t).position_m;
        [p.x, p.y]
    };
    let (vehicles, safety, truth) =
        summary::vehicles_from_csv(&out.join("trajectory.csv"), sc, &center_at)?;
    let exact = sc.link.is_none() && sc.config.sensing.is_exact();
    let formation_result = summary::formation_from_csv(&out.join("formation.csv"), sc.n())?;
    let wall_time_s = wall.as_secs_f64();
    let summary = Summary {
        status: match error {
            None if end.recovered => Status::Recovered,
            None => Status::Ok,
            Some(e) if e.is::<crate::Interrupted>() => Status::Interrupted,
            Some(_) => Status::Failed,
        },
        error: error.map(|e| format!("{e:#}")),
        scenario: sc.name.clone(),
        scenario_file: sc.source.display().to_string(),
        n_vehicles: sc.n(),
        mode,
        duration_s: sc.duration_s,
        dt_s: sc.dt_s,
        control_period_s: sc.control_period_s(),
        steps: sc.steps,
        // A recovered run's wall time died with its launcher.
        ticks_per_s: if end.recovered {
            0.0
        } else {
            formation_result.rows as f64 / wall_time_s.max(1e-9)
        },
        formation_result,
        safety,
        true_formation: (!exact).then_some(truth),
        formation: FormationSpec {
            jacobi: format!("{:?}", sc.config.formation.jacobi).to_lowercase(),
            phi: if sc.n() <= crate::summary::PHI_MAX_VEHICLES {
                sc.formation.jacobi.rows()
            } else {
                Vec::new()
            },
            rho_d_m: sc.formation.rho_d_m.iter().map(|r| [r.x, r.y]).collect(),
            slots_m: sc.slots_m.iter().map(|d| [d.x, d.y]).collect(),
        },
        limits: Limits::of(sc),
        vehicles,
        events: end.events.clone(),
        time_scale: (mode == Mode::Realtime).then_some(opts.time_scale),
        processes: end.processes.clone(),
        children_cpu_s: end.children_cpu_s,
        pin: opts.pin,
        placement: opts.placement.clone(),
        launcher_pid: std::process::id(),
        wall_time_s,
        startup_s: end.startup_s,
        memory: end.memory,
    };
    let mut json = serde_json::to_string_pretty(&summary).context("serialising summary.json")?;
    json.push('\n');
    out.write("summary.json", json.as_bytes())?;
    Ok(summary)
}

/// Progress on stderr (indicatif), only when stderr is a terminal and not --quiet.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    every: u64,
    dt_s: f64,
    /// Layout of the coordinator's formation records.
    layout: shoal_core::record::FormationRecord,
}

impl Progress {
    fn new(sc: &Scenario, quiet: bool) -> Self {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(sc.steps + 1);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:30} t = {msg} {per_sec} ETA {eta}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        Self {
            bar,
            // A multiple of the control period: only control steps report.
            every: sc.next_control_step((sc.steps / 200).max(1)),
            dt_s: sc.dt_s,
            layout: sc.formation_layout(),
        }
    }

    fn step(&self, k: u64, step: &FormationStep) {
        if let Some(bar) = &self.bar {
            if k.is_multiple_of(self.every) {
                bar.set_position(k);
                bar.set_message(format!(
                    "{:.1} s, shape error {:.2e} m",
                    k as f64 * self.dt_s,
                    step.shape_error_m
                ));
            }
        }
    }

    /// Progress from the last complete record of a formation part being written by another
    /// process.
    fn follow_rows_file(&self, path: &std::path::Path) {
        let Some(bar) = &self.bar else { return };
        let Some((t_s, shape)) = last_formation_row(path, self.layout) else {
            return;
        };
        bar.set_position((t_s / self.dt_s).round() as u64);
        bar.set_message(format!("{t_s:.1} s, shape error {shape:.2e} m"));
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// (t, shape_error) of the last complete record of a coordinator's formation part being
/// written, reading a few records only: committed records are a prefix of the file (the rest,
/// up to the writer's reservation, is zeros), so the last one is found by bisection.
fn last_formation_row(
    path: &std::path::Path,
    layout: shoal_core::record::FormationRecord,
) -> Option<(f64, f64)> {
    use std::os::unix::fs::FileExt;
    let f = std::fs::File::open(path).ok()?;
    let size = layout.bytes() as u64;
    let mut rec = vec![0u8; layout.bytes()];
    let committed = |k: u64, rec: &mut Vec<u8>| -> bool {
        f.read_exact_at(rec, k * size).is_ok() && layout.is_committed(rec)
    };
    // Records [0, lo) are committed, [hi, ..) are not.
    let (mut lo, mut hi) = (0u64, f.metadata().ok()?.len() / size);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if committed(mid, &mut rec) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    let last = lo.checked_sub(1)?;
    f.read_exact_at(&mut rec, last * size).ok()?;
    layout.time_and_shape_error(&rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_progress_follows_the_last_complete_record_of_a_file_still_being_written() {
        use shoal_core::formation::FormationStep;
        use shoal_core::record::FormationRecord;
        let dir = std::env::temp_dir().join(format!(
            "shoal-run-test-follow-{}-{:?}",
            std::process::id(),
            std::time::SystemTime::now()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("formation-0.rows");
        let layout = FormationRecord::new(3);
        let mut rows = shoal_ipc::rowfile::RowFile::create_records(&path).unwrap();
        assert_eq!(last_formation_row(&path, layout), None, "no record yet");
        let step = |shape_error_m: f64| FormationStep {
            commands_mps2: vec![nalgebra::Vector2::zeros(); 3],
            center_m: nalgebra::Vector2::new(1.0, 2.0),
            reference: shoal_core::trajectory::CenterReference {
                position_m: nalgebra::Vector2::new(3.0, 4.0),
                velocity_mps: nalgebra::Vector2::zeros(),
                acceleration_mps2: nalgebra::Vector2::zeros(),
            },
            rho_error_m: vec![nalgebra::Vector2::new(5.0, 6.0); 2],
            shape_error_m,
            ages_s: Vec::new(),
            center_error_m: 0.125,
        };
        // Enough records for the bisection to take several steps.
        let mut rec = Vec::new();
        for k in 0..1000 {
            rec.clear();
            layout.push(&mut rec, k as f64 * 0.01, &step(1.0 / (k + 1) as f64));
            rows.append_committed(&rec).unwrap();
        }
        // A record cut mid-write (no commit word yet) is not read.
        rec.clear();
        layout.push(&mut rec, 10.0, &step(9.0));
        let cut = rec.len() - 4;
        let mut raw = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        std::io::Seek::seek(
            &mut raw,
            std::io::SeekFrom::Start((1000 * rec.len()) as u64),
        )
        .unwrap();
        std::io::Write::write_all(&mut raw, &rec[..cut]).unwrap();
        assert!(
            std::fs::metadata(&path).unwrap().len() > 100_000,
            "the writer's file is padded to its chunk"
        );
        assert_eq!(
            last_formation_row(&path, layout),
            Some((9.99, 1.0 / 1000.0))
        );
        drop(rows);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
