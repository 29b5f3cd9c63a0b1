//! `shoal run`: load and validate the scenario, prepare the results directory, execute the
//! chosen mode, then summarise (from the written CSVs) and plot.

use crate::cli::Mode;
use crate::output::{AtomicFile, OutputDir};
use crate::summary::{self, FormationSummary, VehicleSummary};
use crate::BadInput;
use anyhow::{Context, Result};
use serde::Serialize;
use shoal_shared::formation::FormationStep;
use shoal_shared::scenario::Scenario;
use shoal_shared::sim::{self, RowSink};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// What `shoal run` was asked to do.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Results directory (default out/<name>).
    pub out: Option<PathBuf>,
    /// Execution mode.
    pub mode: Mode,
    /// Realtime: simulated seconds per wall second.
    pub time_scale: f64,
    /// CPU placement of the processes.
    pub pin: crate::supervise::Pin,
    /// Where the child binaries are (default: next to shoal).
    pub bin_dir: Option<PathBuf>,
    /// Overwrite a non-empty results directory.
    pub force: bool,
    /// No progress bar, no summary table.
    pub quiet: bool,
    /// Draw plots after the run.
    pub plots: bool,
}

/// The desired formation, for `summary.json` (and the shape plot).
#[derive(Debug, Serialize)]
pub struct FormationSpec {
    /// Transform name.
    pub jacobi: String,
    /// Phi, N rows of N (the last the centroid).
    pub phi: Vec<Vec<f64>>,
    /// rho_d, m.
    pub rho_d_m: Vec<[f64; 2]>,
    /// Slots relative to the center, m.
    pub slots_m: Vec<[f64; 2]>,
}

/// Fleet actuator limits.
#[derive(Debug, Serialize)]
pub struct Limits {
    /// |tau_x| limit, N.
    pub max_surge_force_n: Option<f64>,
    /// |tau_psi| limit, N m.
    pub max_yaw_moment_nm: Option<f64>,
}

/// `summary.json`.
#[derive(Debug, Serialize)]
pub struct RunSummary {
    /// "ok" or "failed".
    pub status: &'static str,
    /// Why it failed.
    pub error: Option<String>,
    /// Scenario name.
    pub scenario: String,
    /// Scenario file.
    pub scenario_file: String,
    /// N.
    pub n_vehicles: usize,
    /// Mode.
    pub mode: Mode,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Step, s.
    pub dt_s: f64,
    /// Steps.
    pub steps: u64,
    /// Formation figures (flattened: final_shape_error_m, ...).
    #[serde(flatten)]
    pub formation_result: FormationSummary,
    /// Desired formation.
    pub formation: FormationSpec,
    /// Actuator limits.
    pub limits: Limits,
    /// Per vehicle.
    pub vehicles: Vec<VehicleSummary>,
    /// Fault and reconfiguration events.
    pub events: Vec<serde_json::Value>,
    /// Realtime: simulated seconds per wall second.
    pub time_scale: Option<f64>,
    /// Each process's final counters (multi-process modes).
    pub processes: Vec<serde_json::Value>,
    /// User + system CPU time of all child processes, s (multi-process modes).
    pub children_cpu_s: Option<f64>,
    /// CPU placement.
    pub pin: crate::supervise::Pin,
    /// Pid of this `shoal` (it names the run's iceoryx2 prefix `shl<pid>x<n>_`).
    pub launcher_pid: u32,
    /// Wall time of the simulation itself, s.
    pub wall_time_s: f64,
    /// Steps per wall second.
    pub ticks_per_s: f64,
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
    let out_path = opts
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&sc.name));
    let out = OutputDir::prepare(&out_path, opts.force).map_err(|e| BadInput(format!("{e:#}")))?;
    let progress = Progress::new(&sc, opts.quiet);
    let started = Instant::now();
    let end = match opts.mode {
        Mode::InProcess => MultiEnd {
            outcome: run_in_process(&sc, &out, &progress),
            processes: Vec::new(),
            children_cpu_s: None,
        },
        Mode::Lockstep | Mode::Realtime => run_multi(&sc, &out, opts, &progress)?,
    };
    let wall = started.elapsed();
    progress.finish();
    let summary = write_summary(&sc, &out, opts, wall, &end)?;
    end.outcome?;
    if opts.plots {
        crate::plot::render_run(out.path())
            .context("drawing plots (redraw with `shoal plot DIR`)")?;
    }
    if !opts.quiet {
        print!("{}", summary_table(&summary, &out));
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
    processes: Vec<serde_json::Value>,
    children_cpu_s: Option<f64>,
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
    use crate::supervise::{self, ChildSpec, Fleet, Outcome, Role};
    supervise::install_signal_handlers();
    let timing = if opts.mode == Mode::Realtime {
        "realtime"
    } else {
        "lockstep"
    };
    let parts = out.join(".parts");
    let logs = out.join("logs");
    std::fs::create_dir_all(&parts).context("creating the parts directory")?;
    std::fs::create_dir_all(&logs).context("creating the logs directory")?;
    // The children read the run's own copy, so editing the source mid-run changes nothing.
    let source =
        std::fs::read(&sc.source).with_context(|| format!("reading {}", sc.source.display()))?;
    out.write("scenario.toml", &source)?;
    let scenario_copy = out.join("scenario.toml").display().to_string();
    let coordinator_bin = supervise::binary(opts.bin_dir.as_deref(), "shoal-coordinator")?;
    let vehicle_bin = supervise::binary(opts.bin_dir.as_deref(), "shoal-vehicle")?;
    let cpu_before = supervise::children_cpu_s();
    let mut fleet = Fleet::new()?;
    let (prefix, root) = (fleet.ns.prefix.clone(), fleet.ns.root.clone());
    let common = |rows: &std::path::Path| {
        vec![
            "--scenario".to_owned(),
            scenario_copy.clone(),
            "--prefix".into(),
            prefix.clone(),
            "--root".into(),
            root.clone(),
            "--rows".into(),
            rows.display().to_string(),
            "--timing".into(),
            timing.into(),
            "--time-scale".into(),
            opts.time_scale.to_string(),
        ]
    };
    let formation_part = parts.join("formation.csv");
    let mut specs = vec![ChildSpec {
        role: Role::Coordinator,
        program: coordinator_bin,
        args: common(&formation_part),
        log: logs.join("coordinator.log"),
        cpu: opts.pin.cpu_for(0),
    }];
    let vehicle_parts: Vec<PathBuf> = sc
        .vehicles
        .iter()
        .map(|v| parts.join(format!("vehicle-{}.csv", v.vehicle_id)))
        .collect();
    for (v, part) in sc.vehicles.iter().zip(&vehicle_parts) {
        let mut args = common(part);
        args.extend(["--id".to_owned(), v.vehicle_id.to_string()]);
        specs.push(ChildSpec {
            role: Role::Vehicle(v.vehicle_id),
            program: vehicle_bin.clone(),
            args,
            log: logs.join(format!("vehicle-{}.log", v.vehicle_id)),
            cpu: opts.pin.cpu_for(v.vehicle_id as usize),
        });
    }
    for spec in specs {
        fleet.spawn(spec)?;
    }
    let connect_deadline = Duration::from_secs(10) + Duration::from_millis(50 * sc.n() as u64);
    fleet.wait_ready(connect_deadline)?;
    let t0_ns = shoal_shared::child::monotonic_ns() + 20_000_000;
    fleet.broadcast(&format!("start {t0_ns}"));
    let outcome = fleet.supervise(|| progress.follow_rows_file(&formation_part));
    let processes = fleet
        .procs
        .iter()
        .map(|p| serde_json::json!({ "process": p.spec.role.to_string(), "pid": p.pid, "stats": p.stats }))
        .collect();
    drop(fleet);
    let children_cpu_s = Some(supervise::children_cpu_s() - cpu_before);
    crate::merge::merge_trajectory(
        out,
        "trajectory.csv",
        shoal_shared::record::TRAJECTORY_HEADER,
        &vehicle_parts,
    )?;
    crate::merge::merge_formation(
        out,
        "formation.csv",
        &shoal_shared::record::formation_header(sc.n()),
        &[&formation_part],
    )?;
    std::fs::remove_dir_all(&parts).context("removing the parts directory")?;
    let outcome = match outcome {
        Outcome::Completed => Ok(()),
        Outcome::Failed(msg) => Err(anyhow::anyhow!(msg)),
        Outcome::Interrupted => Err(crate::Interrupted.into()),
    };
    Ok(MultiEnd {
        outcome,
        processes,
        children_cpu_s,
    })
}

fn write_summary(
    sc: &Scenario,
    out: &OutputDir,
    opts: &RunOptions,
    wall: Duration,
    end: &MultiEnd,
) -> Result<RunSummary> {
    let (mode, error) = (opts.mode, end.outcome.as_ref().err());
    let trajectory = sc.formation.trajectory.clone();
    let center_at = move |t: f64| {
        let p = trajectory.at(t).position_m;
        [p.x, p.y]
    };
    let vehicles = summary::vehicles_from_csv(&out.join("trajectory.csv"), sc, &center_at)?;
    let formation_result = summary::formation_from_csv(&out.join("formation.csv"), sc.n())?;
    let wall_time_s = wall.as_secs_f64();
    let summary = RunSummary {
        status: match error {
            None => "ok",
            Some(e) if e.is::<crate::Interrupted>() => "interrupted",
            Some(_) => "failed",
        },
        error: error.map(|e| format!("{e:#}")),
        scenario: sc.name.clone(),
        scenario_file: sc.source.display().to_string(),
        n_vehicles: sc.n(),
        mode,
        duration_s: sc.duration_s,
        dt_s: sc.dt_s,
        steps: sc.steps,
        ticks_per_s: formation_result.rows as f64 / wall_time_s.max(1e-9),
        formation_result,
        formation: FormationSpec {
            jacobi: format!("{:?}", sc.config.formation.jacobi).to_lowercase(),
            phi: sc.formation.jacobi.rows(),
            rho_d_m: sc.formation.rho_d_m.iter().map(|r| [r.x, r.y]).collect(),
            slots_m: sc.slots_m.iter().map(|d| [d.x, d.y]).collect(),
        },
        limits: Limits {
            max_surge_force_n: sc.config.vehicle_model.max_surge_force_n,
            max_yaw_moment_nm: sc.config.vehicle_model.max_yaw_moment_nm,
        },
        vehicles,
        events: Vec::new(),
        time_scale: (mode == Mode::Realtime).then_some(opts.time_scale),
        processes: end.processes.clone(),
        children_cpu_s: end.children_cpu_s,
        pin: opts.pin,
        launcher_pid: std::process::id(),
        wall_time_s,
    };
    let mut json = serde_json::to_string_pretty(&summary).context("serialising summary.json")?;
    json.push('\n');
    out.write("summary.json", json.as_bytes())?;
    Ok(summary)
}

/// The compact table printed after a run.
pub fn summary_table(s: &RunSummary, out: &OutputDir) -> String {
    use std::fmt::Write as _;
    let mut t = String::new();
    let f = &s.formation_result;
    let mode = serde_json::to_value(s.mode)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default();
    let _ = writeln!(
        t,
        "scenario {} ({} vehicles, {mode}, {} s simulated in {:.3} s wall, {:.0} ticks/s)",
        s.scenario, s.n_vehicles, s.duration_s, s.wall_time_s, s.ticks_per_s
    );
    let _ = writeln!(
        t,
        "  {:>3}  {:>14}  {:>12}  {:>14}  {:>10}",
        "id", "slot error (m)", "peak |tau_x|", "peak |tau_psi|", "saturated"
    );
    for v in &s.vehicles {
        let _ = writeln!(
            t,
            "  {:>3}  {:>14.3e}  {:>10.2} N  {:>10.3} N m  {:>10}",
            v.id,
            v.final_slot_error_m,
            v.peak_abs_tau_x_n,
            v.peak_abs_tau_psi_nm,
            v.saturation_count_tau_x + v.saturation_count_tau_psi
        );
    }
    let settle = f
        .shape_error_1pct_time_s
        .map_or_else(|| "never".to_owned(), |t| format!("{t:.2} s"));
    let _ = writeln!(t, "  formation: final shape error {:.3e} m, final center error {:.3e} m, shape error < 1 % after {settle}",
        f.final_shape_error_m, f.final_center_error_m);
    let _ = writeln!(t, "  results in {}", out.path().display());
    t
}

/// Progress on stderr (indicatif), only when stderr is a terminal and not --quiet.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    every: u64,
    dt_s: f64,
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
            every: (sc.steps / 200).max(1),
            dt_s: sc.dt_s,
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

    /// Progress from the last complete row of a formation.csv being written by another process.
    fn follow_rows_file(&self, path: &std::path::Path) {
        let Some(bar) = &self.bar else { return };
        let Some((t_s, shape)) = last_formation_row(path) else {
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

/// (t, shape_error) of the last complete row of a formation CSV, reading only its tail.
fn last_formation_row(path: &std::path::Path) -> Option<(f64, f64)> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).ok()?;
    let len = f.metadata().ok()?.len();
    f.seek(SeekFrom::Start(len.saturating_sub(4096))).ok()?;
    let mut tail = String::new();
    f.read_to_string(&mut tail).ok()?;
    let complete = &tail[..tail.rfind('\n')?];
    let line = complete.rsplit('\n').next()?;
    let fields: Vec<&str> = line.split(',').collect();
    let t = fields.first()?.parse().ok()?;
    let shape = fields.get(fields.len().checked_sub(2)?)?.parse().ok()?;
    Some((t, shape))
}
