//! How each process of a multi-process run is started ([`ChildSpecs`]): its program, its
//! arguments (a [`VehicleArgs`] or [`CoordinatorArgs`]), its log file, its CPU and its
//! environment, for its first start and for every restart.

use crate::options::{How, RunOptions};
use anyhow::Result;
use shoal_base::mode::{LogFormat, Mode};
use shoal_base::programs::{Program, ProgramPath};
use shoal_core::faults::{Fault, Target};
use shoal_ipc::control::{
    ChildArgs, CoordinatorArgs, Misbehave, Pause, Rejoin, Timing, VehicleArgs,
};
use shoal_ipc::protocol::IpcNamespace;
use shoal_supervise::fleet::ChildSpec;
use std::path::{Path, PathBuf};

/// The file in `.parts/` that says how a run was started (what `shoal recover` reads).
pub const RUN_RECORD: &str = "run.json";

/// Where a multi-process run keeps what its processes write: `.parts/` (their rows, the run
/// record, the vehicles' scenario) and `logs/`.
pub struct PartsLayout {
    /// `DIR/.parts`.
    pub parts: PathBuf,
    /// `DIR/logs`.
    pub logs: PathBuf,
    /// `DIR/scenario.toml`: the coordinator reads the run's own copy.
    pub scenario_copy: PathBuf,
    /// `DIR/.parts/scenario.json`: the vehicles read the scenario in its exact JSON form
    /// (see `Scenario::config_json`).
    pub vehicle_scenario: PathBuf,
}

impl PartsLayout {
    /// A vehicle's part file.
    pub fn vehicle_part(&self, id: u32) -> PathBuf {
        shoal_records::merge::vehicle_part(&self.parts, id)
    }

    /// A coordinator incarnation's part file.
    pub fn formation_part(&self, incarnation: u32) -> PathBuf {
        shoal_records::merge::formation_part(&self.parts, incarnation)
    }

    /// The log of a process called `base` in its incarnation `inc`.
    fn log(&self, base: &str, inc: u32) -> PathBuf {
        if inc == 0 {
            self.logs.join(format!("{base}.log"))
        } else {
            self.logs.join(format!("{base}-{inc}.log"))
        }
    }
}

/// Everything the specs of a run's processes are made from.
pub struct ChildSpecs<'a> {
    layout: &'a PartsLayout,
    opts: &'a RunOptions,
    how: &'a How,
    ns: &'a IpcNamespace,
    coordinator: ProgramPath,
    vehicle: ProgramPath,
}

impl<'a> ChildSpecs<'a> {
    /// The specs of a run laid out as `layout` in namespace `ns`; fails naming a program that
    /// is not there.
    pub fn new(
        layout: &'a PartsLayout,
        opts: &'a RunOptions,
        how: &'a How,
        ns: &'a IpcNamespace,
    ) -> Result<Self> {
        Ok(Self {
            layout,
            opts,
            how,
            ns,
            coordinator: opts.programs.path(Program::Coordinator)?,
            vehicle: opts.programs.path(Program::Vehicle)?,
        })
    }

    fn misbehave_of(&self, role: Target) -> Option<Misbehave> {
        self.opts
            .misbehave
            .iter()
            .find(|(who, _)| *who == role)
            .map(|(_, m)| *m)
    }

    /// The spec of `role`'s process in its `incarnation`, with the faults still to come and,
    /// for a coordinator restarted by a fault in lockstep, the simulated time it meets the
    /// fleet at.
    pub fn spec(
        &self,
        role: Target,
        incarnation: u32,
        faults: &[Fault],
        rendezvous_at: Option<f64>,
    ) -> ChildSpec {
        let run = ChildArgs {
            scenario: match role {
                Target::Vehicle(_) => self.layout.vehicle_scenario.clone(),
                Target::Coordinator => self.layout.scenario_copy.clone(),
            },
            prefix: self.ns.prefix.clone(),
            root: self.ns.root.clone(),
            rows: match role {
                Target::Coordinator => self.layout.formation_part(incarnation),
                Target::Vehicle(id) => self.layout.vehicle_part(id),
            },
            timing: match self.how.mode {
                Mode::Realtime => Timing::Realtime,
                _ => Timing::Lockstep,
            },
            time_scale: self.how.time_scale,
            incarnation,
            log_json: self.opts.log_format == LogFormat::Json,
            no_replay_record: !self.opts.replay_record,
        };
        let (program, args, log, cpu) = match role {
            Target::Coordinator => (
                self.coordinator.clone(),
                CoordinatorArgs {
                    run,
                    hang_deadline_ms: self.opts.hang_deadline_ms,
                    report_at: faults.iter().map(|f| f.t_s).collect(),
                    rejoin_at: Rejoin::of_faults(faults),
                    pause: Pause::of_faults(faults),
                    rendezvous_at,
                    misbehave: self.misbehave_of(role),
                }
                .to_args(),
                self.layout.log("coordinator", incarnation),
                self.how.pin.cpu_for(0),
            ),
            Target::Vehicle(id) => (
                self.vehicle.clone(),
                VehicleArgs {
                    run,
                    id,
                    coordinator_deadline_ms: self.opts.coordinator_deadline_ms,
                    misbehave: self.misbehave_of(role),
                }
                .to_args(),
                self.layout.log(&format!("vehicle-{id}"), incarnation),
                self.how.pin.cpu_for(id as usize),
            ),
        };
        ChildSpec {
            role,
            program,
            args,
            log,
            cpu,
            env: self.env(),
        }
    }

    /// Realtime processes ask for SCHED_FIFO (granted to root; ignored otherwise) unless the
    /// user chose otherwise: scheduling noise is what realtime runs measure.
    fn env(&self) -> Vec<(String, String)> {
        match (self.how.mode, std::env::var("SHOAL_RT_PRIORITY")) {
            (Mode::Realtime, Err(_)) => {
                vec![(
                    "SHOAL_RT_PRIORITY".to_owned(),
                    self.opts.rt_priority.to_string(),
                )]
            }
            _ => Vec::new(),
        }
    }
}

/// Makes `DIR/.parts` and `DIR/logs`, and writes into `.parts` how the run was started (for
/// `shoal recover` if this launcher dies) and the vehicles' scenario.
pub fn lay_out_parts(
    out: &Path,
    how: &How,
    sc: &shoal_core::scenario::Scenario,
) -> Result<PartsLayout> {
    use anyhow::Context;
    let layout = PartsLayout {
        parts: out.join(".parts"),
        logs: out.join("logs"),
        scenario_copy: out.join("scenario.toml"),
        vehicle_scenario: out.join(".parts").join("scenario.json"),
    };
    std::fs::create_dir_all(&layout.parts).context("creating the parts directory")?;
    std::fs::create_dir_all(&layout.logs).context("creating the logs directory")?;
    let record = serde_json::to_vec_pretty(how).context("serialising run.json")?;
    std::fs::write(layout.parts.join(RUN_RECORD), record).context("writing .parts/run.json")?;
    std::fs::write(&layout.vehicle_scenario, sc.config_json())
        .with_context(|| format!("writing {}", layout.vehicle_scenario.display()))?;
    Ok(layout)
}
