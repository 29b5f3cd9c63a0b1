//! The end of every run: `summary.json` ([`write_summary`], from the CSV files as written)
//! and what a user opens ([`write_views`]: `run.mcap`, the plots, `report.html`), from how its
//! execution ended ([`ExecutionEnd`]).

use crate::options::How;
use anyhow::{Context, Result};
use shoal_base::error::Interrupted;
use shoal_base::mode::Mode;
use shoal_base::output::OutputDir;
use shoal_core::event::Event;
use shoal_core::scenario::Scenario;
use shoal_records::fault_counts::FaultCounts;
use shoal_records::summary::{
    self, FleetMemory, FormationSpec, Limits, ProcessEntry, Status, Summary,
};
use std::path::PathBuf;
use std::time::Duration;

/// What a finished run left: its results directory and its summary.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The results directory.
    pub out: PathBuf,
    /// Its `summary.json`.
    pub summary: Summary,
}

/// How the execution part of a run ended, and what the processes reported.
pub struct ExecutionEnd {
    /// Whether it completed (an error: why not).
    pub outcome: Result<()>,
    /// Each process with its final counters (multi-process modes).
    pub processes: Vec<ProcessEntry>,
    /// CPU time of the children, s.
    pub children_cpu_s: Option<f64>,
    /// The run's events.
    pub events: Vec<Event>,
    /// Spawn of the first process to every process ready, s (None: never all ready).
    pub startup_s: Option<f64>,
    /// The processes' memory once all were ready.
    pub memory: Option<FleetMemory>,
    /// Recovered from a dead launcher's parts (`shoal recover`): no wall time, no counters.
    pub recovered: bool,
}

impl ExecutionEnd {
    /// The end of a run that had no child processes (in-process, or recovered from parts).
    pub fn without_processes(outcome: Result<()>) -> Self {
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

/// What a user opens, from the results just written: `run.mcap`, the plots (with `plots`,
/// when the run did not fail) and `report.html`. A failed run gets its MCAP file and page too
/// (its rows up to the failure are what the user looks at), and then its own error.
pub fn write_views(dir: &std::path::Path, outcome: Result<()>, plots: bool) -> Result<()> {
    let mcap = shoal_records::export::write_run_mcap(dir)
        .context("writing run.mcap (write it again with `shoal export DIR --mcap`)");
    let drawn = match (&outcome, plots) {
        (Ok(()), true) => {
            shoal_plots::render_run(dir).context("drawing plots (redraw with `shoal plot DIR`)")
        }
        _ => Ok(Vec::new()),
    };
    let report = shoal_records::run_page::write_run_report(dir)
        .context("writing report.html (write it again with `shoal report DIR`)");
    outcome?;
    mcap?;
    drawn?;
    report?;
    Ok(())
}

/// Writes `summary.json` of the run of `sc` in `out`, from its CSV files as written, how it
/// was started and how its execution ended (`wall`: how long it took).
pub fn write_summary(
    sc: &Scenario,
    out: &OutputDir,
    how: &How,
    wall: Duration,
    end: &ExecutionEnd,
) -> Result<Summary> {
    let (mode, error) = (how.mode, end.outcome.as_ref().err());
    let trajectory = sc.formation.trajectory.clone();
    let center_at = move |t: f64| {
        let p = trajectory.at(t).position_m;
        [p.x, p.y]
    };
    let (vehicles, safety, truth) =
        summary::vehicles_from_csv(&out.join("trajectory.csv"), sc, &center_at)?;
    let exact = sc.link.is_none() && sc.config.sensing.is_exact();
    let formation_result = summary::formation_from_csv(&out.join("formation.csv"), sc.n())?;
    let packets = summary::packets_from_csv(&out.join("formation.csv"), sc.n())?;
    let wall_time_s = wall.as_secs_f64();
    let summary = Summary {
        status: match error {
            None if end.recovered => Status::Recovered,
            None => Status::Ok,
            Some(e) if e.is::<Interrupted>() => Status::Interrupted,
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
            phi: if sc.n() <= summary::PHI_MAX_VEHICLES {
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
        faults: FaultCounts::of(&end.events),
        packets,
        time_scale: (mode == Mode::Realtime).then_some(how.time_scale),
        processes: end.processes.clone(),
        children_cpu_s: end.children_cpu_s,
        pin: how.pin,
        placement: how.placement.clone(),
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
