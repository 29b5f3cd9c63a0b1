//! Scenario files: one serde tree in TOML (`deny_unknown_fields` everywhere), parsed once into
//! a validated [`Scenario`] ("parse, don't validate"). Every field documents its unit and
//! default. Errors are one line naming the file, the field and, for TOML syntax and type
//! errors, the line and column. Reading the files (TOML, or the exact JSON form the vehicle
//! processes get) is in `read`; the validation of a parsed configuration in `validate`; the
//! tree and the validated scenario here.

use crate::formation::{FormationController, FormationGains};
use crate::model::{VehicleParams, VehicleState};
use crate::orientation::{
    HeadingCompensation, HeadingGains, HeadingReference, OrientationConfig, SafeInputs,
};
use crate::trajectory::Trajectory;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

mod read;
mod scatter;
mod validate;
mod vehicle_config;

pub use vehicle_config::{AutopilotConfig, ModelConfig, Preset};

/// Largest magnitude of any number of a scenario, in its own unit (m, s, m/s, kg, ...).
pub const MAX_MAGNITUDE: f64 = 1e9;

/// Why a scenario could not be loaded. Each variant displays as one line.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{path}: cannot read the scenario: {io}")]
    Read {
        /// The scenario path.
        path: PathBuf,
        /// The I/O error (shown in the message, not chained, so it is said once).
        io: std::io::Error,
    },
    /// The file is empty (or only whitespace/comments).
    #[error("{path}: the scenario file is empty")]
    Empty {
        /// The scenario path.
        path: PathBuf,
    },
    /// TOML syntax, an unknown field, a missing field or a wrong type.
    #[error("{path}:{line}:{column}: {field}{message}")]
    Syntax {
        /// The scenario path.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// "`a.b`: " naming the field when known, else empty.
        field: String,
        /// The parser's message.
        message: String,
    },
    /// The file parsed but a value is not acceptable.
    #[error("{path}: `{field}`: {message}")]
    Invalid {
        /// The scenario path.
        path: PathBuf,
        /// The dotted field path.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// Which Jacobi transform to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JacobiKind {
    /// Eq. (20), N = 3.
    Paper3,
    /// Eq. (53), N = 6.
    Paper6,
    /// Orthonormal Helmert rows, any N >= 2 (ERRATA item 17).
    Helmert,
    /// `rows` given in the scenario.
    Custom,
}

/// The `[formation]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FormationConfig {
    /// The Jacobi transform. Required.
    pub jacobi: JacobiKind,
    /// N-1 shape rows of N entries, each summing to 0; only with `jacobi = "custom"`.
    pub rows: Option<Vec<Vec<f64>>>,
    /// Desired Jacobi vectors rho_id, m (N-1 pairs). Give this or `slots_m`.
    pub rho_d_m: Option<Vec<[f64; 2]>>,
    /// Desired vehicle positions relative to the formation center, m (N pairs, in id order).
    pub slots_m: Option<Vec<[f64; 2]>>,
}

/// The law a scenario flies when `[control] law` is not given: the paper's
/// ([`crate::law::paper::ENTRY`] is registered under this name).
pub const DEFAULT_LAW: &str = "paper";

/// The `[control]` table. Defaults are ERRATA item 20.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Shape gain k_1^p of eq. (43), 1/s^2. Default 0.25.
    pub shape_k1_per_s2: f64,
    /// Shape gain k_2^p of eq. (43), 1/s. Default 0.5.
    pub shape_k2_per_s: f64,
    /// Center gain k_1^q of eq. (44), 1/s^2. Default 0.25.
    pub center_k1_per_s2: f64,
    /// Center gain k_2^q of eq. (44), 1/s. Default 0.5.
    pub center_k2_per_s: f64,
    /// Center integral gain k_i of [`FormationController::integrate_center`], 1/s^3: 0 is the
    /// paper's loop, which a current pushes off the path by a steady offset. Default 0.
    pub center_ki_per_s3: f64,
    /// Shape integral gain k_i of [`FormationController::integrate_shape`], 1/s^3: 0 is the
    /// paper's loop, which keeps a steady shape error where the vehicles' water differs (a
    /// shear). Stable with the default gains for k_i < (k_2 - a X_u) k_1 (Routh). Default 0.
    pub shape_ki_per_s3: f64,
    /// Heading gain k_1^psi of eq. (50), 1/s^2. Default 9.
    pub heading_k1_per_s2: f64,
    /// Heading gain k_2^psi of eq. (50), 1/s. Default 2.25.
    pub heading_k2_per_s: f64,
    /// Observer poles, 1/s, negative. Default [-10, -10].
    pub observer_poles_per_s: [f64; 2],
    /// |u_i| below which psi_d is held, m/s^2. Default 1e-9.
    pub command_deadband_mps2: f64,
    /// What the heading law (50) cancels: `none` (eq. 50 as printed), `munk` (plus the Munk
    /// moment, ERRATA item 13) or `model` (the whole known model of the vehicle, for
    /// torpedo-shaped vehicles). Default `munk`.
    pub heading_compensation: HeadingCompensation,
    /// A rate- and acceleration-limited reference model for the desired heading, in place of
    /// the observer (51)-(52), e.g. `{ rate_limit_radps = 0.3, accel_limit_radps2 = 0.2,
    /// bandwidth_radps = 1.0 }`. Default: none (the observer).
    pub heading_reference: Option<HeadingReference>,
    /// The least speed through the water the surge force keeps, m/s: a fin-steered vehicle
    /// that the formation asks to stop would lose its rudder and never turn round
    /// ([`crate::orientation::speed_floor_n`]). Default: none.
    pub min_water_speed_mps: Option<f64>,
    /// What a vehicle applies in safe mode (the coordinator lost, or this vehicle excluded
    /// from the formation: lost, quarantined, back from a freeze): `hold_heading` (no surge
    /// force, the yaw rate damped: it coasts to a stop on its heading) or `drift` (no force,
    /// no moment: it drifts with the water). Default `hold_heading`.
    pub safe_inputs: SafeInputs,
    /// The coordinator cancels each vehicle's unforced dynamics (the G(psi, r) p_dot coupling
    /// of eq. 17) and replaces them with the fleet's drag rate, so that every vehicle is the
    /// ideal particle of eq. (30) ([`FormationController::compensate`]). Default false.
    pub compensate_coupling: bool,
    /// The coordinator predicts each vehicle's state from its newest sample to now when that
    /// sample is older than a step (a slow or lossy link, a late process;
    /// [`crate::exchange::Exchange`]); false: it holds the stale sample. Default true (a no-op
    /// when every state is of its tick, as over the ideal link in lockstep).
    pub predict_states: bool,
    /// The formation law, by name ([`crate::law::Laws`]): `paper` (eq. 43-44, whose gains are
    /// the fields above) or one the program adds (the `shoal` executable adds
    /// `consensus`; an unknown name is refused with the list). Default `paper`.
    pub law: String,
    /// The law's own parameters, e.g. `{ k_p_per_s2 = 0.2, graph = "ring" }`: the law checks
    /// them (each law documents its table; `paper` takes none). Default: empty.
    pub law_params: toml::Table,
    /// Where the law runs: `coordinator` (one law for the fleet, from what reaches the
    /// coordinator) or `vehicle` (each vehicle runs it from its own state and its picture of
    /// the others, heard over `[link] topology = "peer" | "relay"`; [`crate::onboard`]).
    /// Default: `vehicle` over a `peer` or `relay` link, else `coordinator` (resolved in
    /// [`Scenario::placement`]).
    pub placement: Option<ControlPlacement>,
    /// With the law on the vehicles: a vehicle whose newest state a vehicle holds is older
    /// than this many frames of the link (control periods over the ideal link) is silent, and
    /// leaves that vehicle's formation until it is heard again. Default 4 (a relay's states are
    /// a frame old when they arrive, and a lost packet adds one).
    pub silence_frames: u32,
}

/// Where the formation law runs (`[control] placement`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlPlacement {
    /// On the coordinator, for the whole fleet.
    #[default]
    Coordinator,
    /// On every vehicle, each from its own picture of the fleet.
    Vehicle,
}

impl Default for ControlConfig {
    fn default() -> Self {
        let f = FormationGains::default();
        let h = HeadingGains::default();
        Self {
            shape_k1_per_s2: f.shape_k1_per_s2,
            shape_k2_per_s: f.shape_k2_per_s,
            center_k1_per_s2: f.center_k1_per_s2,
            center_k2_per_s: f.center_k2_per_s,
            center_ki_per_s3: f.center_ki_per_s3,
            shape_ki_per_s3: f.shape_ki_per_s3,
            heading_k1_per_s2: h.k1_per_s2,
            heading_k2_per_s: h.k2_per_s,
            observer_poles_per_s: [-10.0, -10.0],
            command_deadband_mps2: 1e-9,
            heading_compensation: HeadingCompensation::Munk,
            heading_reference: None,
            min_water_speed_mps: None,
            safe_inputs: SafeInputs::HoldHeading,
            compensate_coupling: false,
            predict_states: true,
            law: DEFAULT_LAW.to_owned(),
            law_params: toml::Table::new(),
            placement: None,
            silence_frames: 4,
        }
    }
}

/// One `[[vehicles]]` entry: identity and initial state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Vehicle id; the ids of a scenario are exactly 1..N. Vehicle i is column i of Phi.
    pub id: u32,
    /// Initial world x, m.
    pub x_m: f64,
    /// Initial world y, m.
    pub y_m: f64,
    /// Initial yaw, rad. Default 0.
    #[serde(default)]
    pub psi_rad: f64,
    /// Initial surge velocity, m/s. Default 0.
    #[serde(default)]
    pub u_mps: f64,
    /// Initial sway velocity, m/s. Default 0.
    #[serde(default)]
    pub v_mps: f64,
    /// Initial yaw rate, rad/s. Default 0.
    #[serde(default)]
    pub r_radps: f64,
    /// Per-vehicle model override (fields not given come from the fleet model).
    pub model: Option<ModelConfig>,
    /// Per-vehicle orientation loop override (fields not given come from `[control]`): a
    /// mixed fleet's torpedoes and ODINs each run the autopilot that suits them.
    pub autopilot: Option<AutopilotConfig>,
}

/// The whole scenario file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Name used in reports. Default: the file stem.
    pub name: Option<String>,
    /// Free text.
    pub description: Option<String>,
    /// Simulated duration, s; a multiple of `dt_s`. Required.
    pub duration_s: f64,
    /// Integration step, s: each vehicle runs its orientation loop and integrates its dynamics
    /// every `dt_s`. Default 0.01.
    #[serde(default = "default_dt_s")]
    pub dt_s: f64,
    /// Formation control period, s: the coordinator's loop and the vehicle-coordinator exchange
    /// run every `control_period_s`, a multiple of `dt_s`; between two exchanges each vehicle
    /// holds its last command (u_i1, u_i2) while its own loop runs every `dt_s` (a formation
    /// loop slower than the vehicles' autopilots, as over an acoustic link). Default: `dt_s`.
    #[serde(default)]
    pub control_period_s: Option<f64>,
    /// Fleet vehicle model. Default: `preset = "odin"`.
    #[serde(default)]
    pub vehicle_model: ModelConfig,
    /// Jacobi transform and desired shape. Required.
    pub formation: FormationConfig,
    /// Desired center path. Required.
    pub trajectory: Trajectory,
    /// Gains. Default: ERRATA item 20.
    #[serde(default)]
    pub control: ControlConfig,
    /// The vehicles, N >= 1 of them (one vehicle: center tracking only).
    pub vehicles: Vec<VehicleConfig>,
    /// Faults to inject, e.g. `["kill:3@60", "restart:3@90"]` (see `shoal run --help`).
    /// Default: none.
    #[serde(default)]
    pub faults: Vec<String>,
    /// The seed of every random draw of the run (the current, ...): one scenario and seed give
    /// the same bytes. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// The ocean current ([`crate::current::CurrentConfig`]). Default: none (still water).
    #[serde(default)]
    pub current: crate::current::CurrentConfig,
    /// Random starts: each vehicle starts at its `x_m`, `y_m` moved by a uniform draw in a box
    /// of these sides (m, centred there) from the seed, redrawn while it would start closer
    /// than the safety filter's separation to a vehicle of lower id. Default: none (as
    /// written).
    #[serde(default)]
    pub start_box_m: Option<[f64; 2]>,
    /// Each vehicle's radius for the safety figures, m: two vehicles closer than twice it
    /// collide (an ODIN is 0.63 m across; a REMUS 100's 1.33 m length needs 0.67). Default 0.5.
    #[serde(default = "default_safety_radius_m")]
    pub safety_radius_m: f64,
    /// The safety filter between the formation law and the vehicles
    /// ([`crate::barrier::SafetyConfig`]). Default: on, two radii plus 0.5 m apart.
    #[serde(default)]
    pub safety: crate::barrier::SafetyConfig,
    /// What the vehicles know of their own state ([`crate::sensing::SensingConfig`]). Default:
    /// exactly.
    #[serde(default)]
    pub sensing: crate::sensing::SensingConfig,
    /// The link between the vehicles and the coordinator ([`crate::link::LinkConfig`]).
    /// Default: ideal.
    #[serde(default)]
    pub link: crate::link::LinkConfig,
}

fn default_safety_radius_m() -> f64 {
    0.5
}

fn default_dt_s() -> f64 {
    0.01
}

/// One vehicle of a validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    /// Id, 1..N.
    pub vehicle_id: u32,
    /// Its model.
    pub params: VehicleParams,
    /// Its state at t = 0.
    pub initial: VehicleState,
    /// Its orientation loop configuration.
    pub orientation: OrientationConfig,
    /// The current it swims in (the scenario's, sampled at its own position).
    pub current: crate::current::CurrentProcess,
    /// Its navigation (what it knows of its state).
    pub navigation: crate::sensing::Navigation,
}

/// A validated scenario: everything a run needs, consistent by construction.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Report name.
    pub name: String,
    /// The file it came from.
    pub source: PathBuf,
    /// The configuration as written (for summaries and for handing to child processes).
    pub config: ScenarioConfig,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Integration step, s.
    pub dt_s: f64,
    /// Number of steps; rows are written for steps 0..=steps.
    pub steps: u64,
    /// Steps per formation control period (>= 1): the coordinator runs, and the vehicles
    /// exchange with it, at the steps k with k % control_steps == 0.
    pub control_steps: u64,
    /// Vehicles sorted by id (index i holds id i + 1).
    pub vehicles: Vec<VehicleSpec>,
    /// The coordinator's controller.
    pub formation: FormationController,
    /// Slots: desired positions relative to the center, m, by vehicle index.
    pub slots_m: Vec<Vector2<f64>>,
    /// Faults of the scenario's `faults` list, in time order.
    pub faults: Vec<crate::faults::Fault>,
    /// The link's figures (`None`: ideal).
    pub link: Option<crate::link::LinkParams>,
    /// The safety filter's figures (`None`: off).
    pub barrier: Option<crate::barrier::BarrierConfig>,
    /// Where the formation law runs (`[control] placement`, resolved).
    pub placement: ControlPlacement,
}

impl Scenario {
    /// The paper's first scenario (`scenarios/triangle.toml`) cut to `steps` steps, with a
    /// formation loop every `control_steps`: the fleet the process loops' unit tests drive.
    #[cfg(any(test, feature = "test-support"))]
    pub fn triangle_cut(steps: u64, control_steps: u64) -> Result<Self, ScenarioError> {
        let text = include_str!("../../../../scenarios/triangle.toml").replace(
            "duration_s = 300.0\ndt_s = 0.01\n",
            &format!(
                "duration_s = {}\ndt_s = 0.01\ncontrol_period_s = {}\n",
                steps as f64 * 0.01,
                control_steps as f64 * 0.01
            ),
        );
        Self::from_toml_str(&text, std::path::Path::new("scenarios/triangle.toml"))
    }

    /// The layout of this run's formation records (the information ages over a link).
    pub fn formation_layout(&self) -> crate::record::FormationRecord {
        let onboard = self.placement == ControlPlacement::Vehicle;
        crate::record::FormationRecord::with_ages(self.n(), self.link.is_some())
            .with_packets(onboard && self.link.is_some())
    }

    /// The header of this run's `formation.csv`.
    pub fn formation_header(&self) -> String {
        self.formation_layout().header()
    }

    /// The optional columns of this run's `trajectory.csv`.
    pub fn trajectory_columns(&self) -> crate::record::TrajectoryColumns {
        crate::record::TrajectoryColumns {
            current: !self.config.current.is_none(),
            estimate: !self.config.sensing.is_exact(),
        }
    }

    /// Number of vehicles N (counted by the slots, one per vehicle, so that a vehicle
    /// process's [`Scenario::keep_only_vehicle`] view still knows its fleet).
    pub fn n(&self) -> usize {
        self.slots_m.len()
    }

    /// A vehicle process's view: only vehicle `vehicle_id`'s spec (at index 0 of `vehicles`)
    /// and none of the vehicles as written in `config`. Every vehicle parses the whole
    /// scenario, and each keeping every vehicle's spec (~1.1 KB each) made a fleet's memory
    /// grow as N^2: 1.2 MB per process at N = 1024, ~4.5 MB at N = 4096 (18 GB in all).
    /// The fleet-wide figures (N, the formation, the times) are unchanged.
    pub fn keep_only_vehicle(&mut self, vehicle_id: u32) {
        self.vehicles.retain(|v| v.vehicle_id == vehicle_id);
        self.vehicles.shrink_to_fit();
        self.config.vehicles = Vec::new();
    }

    /// Simulation time of step k, s (computed, never accumulated, so every process agrees).
    pub fn time_s(&self, step: u64) -> f64 {
        step as f64 * self.dt_s
    }

    /// The step whose time is exactly `t_s` (as [`Scenario::time_s`] computes it), if one of
    /// the run's steps is.
    pub fn step_of(&self, t_s: f64) -> Option<u64> {
        let k = (t_s / self.dt_s).round();
        (k >= 0.0 && k <= self.steps as f64 && self.time_s(k as u64).to_bits() == t_s.to_bits())
            .then_some(k as u64)
    }

    /// Formation control period, s.
    pub fn control_period_s(&self) -> f64 {
        self.control_steps as f64 * self.dt_s
    }

    /// True if the coordinator runs (and the fleet exchanges) at step k.
    pub fn is_control_step(&self, step: u64) -> bool {
        step.is_multiple_of(self.control_steps)
    }

    /// The first control step at or after step k.
    pub fn next_control_step(&self, step: u64) -> u64 {
        step.div_ceil(self.control_steps) * self.control_steps
    }

    /// The first control step at or after simulated time `t_s` (a time within 1e-9 s of a
    /// step counts as that step), e.g. the tick a fault at `t_s` takes effect at.
    pub fn control_step_at(&self, t_s: f64) -> u64 {
        let step = (t_s / self.dt_s - 1e-9).ceil().max(0.0) as u64;
        self.next_control_step(step)
    }

    /// The last control step of the run (<= `steps`).
    pub fn last_control_step(&self) -> u64 {
        self.steps / self.control_steps * self.control_steps
    }

    /// True if a message of step `step` is one of the run's last: within `slack` steps of the
    /// end, or of the last control step (a peer that leaves after it has finished, not failed).
    pub fn ends_at(&self, step: u64, slack: u64) -> bool {
        step + slack >= self.steps || step >= self.last_control_step()
    }
}

#[cfg(test)]
mod tests;
