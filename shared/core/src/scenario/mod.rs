//! Scenario files: one serde tree in TOML (`deny_unknown_fields` everywhere), parsed once into
//! a validated [`Scenario`] ("parse, don't validate"). Every field documents its unit and
//! default. Errors are one line naming the file, the field and, for TOML syntax and type
//! errors, the line and column. Reading the files (TOML, or the exact JSON form the vehicle
//! processes get) is in `read`; the validation of a parsed configuration here.

use crate::formation::{FormationController, FormationGains};
use crate::jacobi::JacobiTransform;
use crate::model::{VehicleParams, VehicleState};
use crate::orientation::{
    HeadingCompensation, HeadingGains, HeadingReference, ObserverGains, OrientationConfig,
};
use crate::trajectory::Trajectory;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod read;
mod vehicle_config;

use vehicle_config::resolve_model;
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

/// The `[control]` table. Defaults are ERRATA item 20.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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
    /// The coordinator cancels each vehicle's unforced dynamics (the G(psi, r) p_dot coupling
    /// of eq. 17) and replaces them with the fleet's drag rate, so that every vehicle is the
    /// ideal particle of eq. (30) ([`FormationController::compensate`]). Default false.
    pub compensate_coupling: bool,
    /// The coordinator predicts each vehicle's state from its newest sample to now when that
    /// sample is older than a step (a slow or lossy link, a late process;
    /// [`crate::exchange::Exchange`]); false: it holds the stale sample. Default true (a no-op
    /// when every state is of its tick, as over the ideal link in lockstep).
    pub predict_states: bool,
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
            heading_k1_per_s2: h.k1_per_s2,
            heading_k2_per_s: h.k2_per_s,
            observer_poles_per_s: [-10.0, -10.0],
            command_deadband_mps2: 1e-9,
            heading_compensation: HeadingCompensation::Munk,
            heading_reference: None,
            compensate_coupling: false,
            predict_states: true,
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
    /// Each vehicle's radius for the safety figures, m: two vehicles closer than twice it
    /// collide (an ODIN is 0.63 m across; a REMUS 100's 1.33 m length needs 0.67). Default 0.5.
    #[serde(default = "default_safety_radius_m")]
    pub safety_radius_m: f64,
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
}

impl Scenario {
    /// Validates an already-parsed configuration.
    pub fn from_config(config: ScenarioConfig, path: &Path) -> Result<Self, ScenarioError> {
        let invalid = |field: &str, message: String| ScenarioError::Invalid {
            path: path.to_owned(),
            field: field.to_owned(),
            message,
        };
        // Every number of a scenario is finite and of a physical size: a magnitude beyond
        // MAX_MAGNITUDE (found by fuzzing: a slot of 7e170 m) overflows the squares of the
        // geometry and makes every bound infinite.
        let finite = |field: &str, x: f64| {
            if x.is_finite() && x.abs() <= MAX_MAGNITUDE {
                Ok(x)
            } else if x.is_finite() {
                Err(invalid(
                    field,
                    format!(
                        "{x:e} is beyond any physical size (at most {MAX_MAGNITUDE:e} in its unit)"
                    ),
                ))
            } else {
                Err(invalid(field, format!("must be a finite number, got {x}")))
            }
        };
        // Time.
        let dt_s = finite("dt_s", config.dt_s)?;
        if dt_s <= 0.0 {
            return Err(invalid("dt_s", format!("must be > 0, got {dt_s}")));
        }
        let duration_s = finite("duration_s", config.duration_s)?;
        if duration_s <= 0.0 {
            return Err(invalid(
                "duration_s",
                format!("must be > 0, got {duration_s}"),
            ));
        }
        let steps_f = (duration_s / dt_s).round();
        if (steps_f * dt_s - duration_s).abs() > 1e-9 * duration_s.max(1.0) {
            return Err(invalid(
                "duration_s",
                format!("{duration_s} s is not a multiple of dt_s = {dt_s} s"),
            ));
        }
        if steps_f > 1e9 {
            return Err(invalid(
                "duration_s",
                format!("{steps_f} steps is more than 1e9"),
            ));
        }
        let steps = steps_f as u64;
        let control_steps = match config.control_period_s {
            None => 1,
            Some(p) => {
                let p = finite("control_period_s", p)?;
                let m = (p / dt_s).round();
                if p <= 0.0 || m < 1.0 || (m * dt_s - p).abs() > 1e-9 * p.max(1.0) {
                    return Err(invalid(
                        "control_period_s",
                        format!("{p} s is not a positive multiple of dt_s = {dt_s} s"),
                    ));
                }
                if m > steps_f.max(1.0) {
                    return Err(invalid(
                        "control_period_s",
                        format!("{p} s is longer than duration_s = {duration_s} s"),
                    ));
                }
                m as u64
            }
        };

        // Control.
        let c = config.control;
        for (field, x) in [
            ("control.shape_k1_per_s2", c.shape_k1_per_s2),
            ("control.shape_k2_per_s", c.shape_k2_per_s),
            ("control.center_k1_per_s2", c.center_k1_per_s2),
            ("control.center_k2_per_s", c.center_k2_per_s),
            ("control.heading_k1_per_s2", c.heading_k1_per_s2),
            ("control.heading_k2_per_s", c.heading_k2_per_s),
        ] {
            if finite(field, x)? <= 0.0 {
                return Err(invalid(field, format!("must be > 0, got {x}")));
            }
        }
        if finite("control.center_ki_per_s3", c.center_ki_per_s3)? < 0.0 {
            return Err(invalid(
                "control.center_ki_per_s3",
                format!("must be >= 0, got {}", c.center_ki_per_s3),
            ));
        }
        for x in c.observer_poles_per_s {
            if finite("control.observer_poles_per_s", x)? >= 0.0 {
                return Err(invalid(
                    "control.observer_poles_per_s",
                    format!("poles must be < 0, got {x}"),
                ));
            }
        }
        if finite("control.command_deadband_mps2", c.command_deadband_mps2)? < 0.0 {
            return Err(invalid(
                "control.command_deadband_mps2",
                "must be >= 0".into(),
            ));
        }
        let check_reference = |at: &str, r: &HeadingReference| -> Result<(), ScenarioError> {
            for (field, x) in [
                ("rate_limit_radps", r.rate_limit_radps),
                ("accel_limit_radps2", r.accel_limit_radps2),
                ("bandwidth_radps", r.bandwidth_radps),
            ] {
                let field = format!("{at}.heading_reference.{field}");
                if finite(&field, x)? <= 0.0 {
                    return Err(invalid(&field, format!("must be > 0, got {x}")));
                }
            }
            Ok(())
        };
        if let Some(r) = &c.heading_reference {
            check_reference("control", r)?;
        }
        let fleet_orientation = OrientationConfig {
            heading: HeadingGains {
                k1_per_s2: c.heading_k1_per_s2,
                k2_per_s: c.heading_k2_per_s,
            },
            observer: ObserverGains::from_poles(c.observer_poles_per_s, dt_s),
            command_deadband_mps2: c.command_deadband_mps2,
            compensation: c.heading_compensation,
            reference: c.heading_reference,
        };

        if finite("safety_radius_m", config.safety_radius_m)? <= 0.0 {
            return Err(invalid(
                "safety_radius_m",
                format!("must be > 0, got {}", config.safety_radius_m),
            ));
        }
        for (field, x) in config.current.numbers() {
            finite(&format!("current.{field}"), x)?;
        }
        config
            .current
            .validate()
            .map_err(|(field, message)| invalid(&format!("current.{field}"), message))?;

        config
            .sensing
            .validate(dt_s)
            .map_err(|(field, message)| invalid(&format!("sensing.{field}"), message))?;

        // Vehicles: ids exactly 1..N, unique.
        let n = config.vehicles.len();
        if n == 0 {
            return Err(invalid("vehicles", "the scenario has no vehicles".into()));
        }
        let mut seen = vec![false; n];
        for (i, v) in config.vehicles.iter().enumerate() {
            let field = format!("vehicles[{i}].id");
            let idx = (v.id as usize).wrapping_sub(1);
            if v.id == 0 || idx >= n {
                return Err(invalid(
                    &field,
                    format!("id {} is outside 1..={n} (ids are 1..N)", v.id),
                ));
            }
            if seen[idx] {
                return Err(invalid(&field, format!("duplicate vehicle id {}", v.id)));
            }
            seen[idx] = true;
        }
        let fleet_model = resolve_model(&config.vehicle_model, Some(Preset::Odin), None)
            .map_err(|(f, m)| invalid(&format!("vehicle_model.{f}"), m))?;
        let mut vehicles: Vec<VehicleSpec> = Vec::with_capacity(n);
        for (i, v) in config.vehicles.iter().enumerate() {
            let at = |f: &str| format!("vehicles[{i}].{f}");
            let initial = VehicleState {
                x_m: finite(&at("x_m"), v.x_m)?,
                y_m: finite(&at("y_m"), v.y_m)?,
                psi_rad: finite(&at("psi_rad"), v.psi_rad)?,
                u_mps: finite(&at("u_mps"), v.u_mps)?,
                v_mps: finite(&at("v_mps"), v.v_mps)?,
                r_radps: finite(&at("r_radps"), v.r_radps)?,
            };
            let params = match &v.model {
                None => fleet_model,
                Some(m) => resolve_model(m, None, Some(&fleet_model))
                    .map_err(|(f, m)| invalid(&at(&format!("model.{f}")), m))?,
            };
            let mut orientation = fleet_orientation;
            if let Some(a) = &v.autopilot {
                for (field, x) in [
                    ("autopilot.heading_k1_per_s2", a.heading_k1_per_s2),
                    ("autopilot.heading_k2_per_s", a.heading_k2_per_s),
                ] {
                    if let Some(x) = x {
                        if finite(&at(field), x)? <= 0.0 {
                            return Err(invalid(&at(field), format!("must be > 0, got {x}")));
                        }
                    }
                }
                if let Some(r) = &a.heading_reference {
                    check_reference(&at("autopilot"), r)?;
                }
                let h = &mut orientation.heading;
                h.k1_per_s2 = a.heading_k1_per_s2.unwrap_or(h.k1_per_s2);
                h.k2_per_s = a.heading_k2_per_s.unwrap_or(h.k2_per_s);
                orientation.compensation =
                    a.heading_compensation.unwrap_or(orientation.compensation);
                orientation.reference = a.heading_reference.or(orientation.reference);
            }
            vehicles.push(VehicleSpec {
                vehicle_id: v.id,
                params,
                initial,
                orientation,
                current: crate::current::CurrentProcess::new(config.current, config.seed, dt_s),
                navigation: crate::sensing::Navigation::new(
                    config.sensing,
                    config.seed,
                    v.id,
                    dt_s,
                    initial.position_m(),
                ),
            });
        }
        vehicles.sort_by_key(|v| v.vehicle_id);

        // Formation.
        let f = &config.formation;
        let jacobi = match f.jacobi {
            JacobiKind::Paper3 | JacobiKind::Paper6 | JacobiKind::Helmert if f.rows.is_some() => {
                return Err(invalid(
                    "formation.rows",
                    "only allowed with jacobi = \"custom\"".into(),
                ));
            }
            JacobiKind::Paper3 if n != 3 => Err(crate::jacobi::JacobiError::WrongVehicleCount {
                name: "paper3",
                expected: 3,
                actual: n,
            }),
            JacobiKind::Paper6 if n != 6 => Err(crate::jacobi::JacobiError::WrongVehicleCount {
                name: "paper6",
                expected: 6,
                actual: n,
            }),
            JacobiKind::Paper3 => JacobiTransform::paper3(),
            JacobiKind::Paper6 => JacobiTransform::paper6(),
            // One vehicle has no shape: only its center (itself) is controlled.
            JacobiKind::Helmert if n == 1 => Ok(JacobiTransform::single()),
            JacobiKind::Helmert => JacobiTransform::helmert(n),
            JacobiKind::Custom => {
                let rows = f.rows.as_ref().ok_or_else(|| {
                    invalid("formation.rows", "required with jacobi = \"custom\"".into())
                })?;
                if rows.len() + 1 != n {
                    return Err(invalid(
                        "formation.rows",
                        format!(
                            "{} vehicles need {} shape rows, got {}",
                            n,
                            n - 1,
                            rows.len()
                        ),
                    ));
                }
                if n == 1 {
                    Ok(JacobiTransform::single())
                } else {
                    JacobiTransform::from_shape_rows(rows)
                }
            }
        }
        .map_err(|e| {
            invalid(
                if f.jacobi == JacobiKind::Custom {
                    "formation.rows"
                } else {
                    "formation.jacobi"
                },
                e.to_string(),
            )
        })?;
        let to_vecs = |field: &str, v: &[[f64; 2]]| -> Result<Vec<Vector2<f64>>, ScenarioError> {
            v.iter()
                .map(|p| Ok(Vector2::new(finite(field, p[0])?, finite(field, p[1])?)))
                .collect()
        };
        let (rho_d_m, slots_m) = match (&f.rho_d_m, &f.slots_m) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "formation",
                    "give either rho_d_m or slots_m, not both".into(),
                ));
            }
            (None, None) => {
                return Err(invalid("formation", "missing rho_d_m (or slots_m)".into()))
            }
            (Some(r), None) => {
                if r.len() + 1 != n {
                    return Err(invalid(
                        "formation.rho_d_m",
                        format!(
                            "{n} vehicles need {} desired Jacobi vectors, got {}",
                            n - 1,
                            r.len()
                        ),
                    ));
                }
                let rho = to_vecs("formation.rho_d_m", r)?;
                let slots = jacobi.slots_from_shape(&rho);
                (rho, slots)
            }
            (None, Some(s)) => {
                if s.len() != n {
                    return Err(invalid(
                        "formation.slots_m",
                        format!("{n} vehicles need {n} slots, got {}", s.len()),
                    ));
                }
                let raw = to_vecs("formation.slots_m", s)?;
                let rho = jacobi.shape_from_slots(&raw);
                // Re-derive so that the slots are centered (their offset carries no shape).
                let slots = jacobi.slots_from_shape(&rho);
                (rho, slots)
            }
        };
        let trajectory = config.trajectory.clone();
        for (field, x) in trajectory.numbers() {
            finite(&format!("trajectory.{field}"), x)?;
        }
        let drag_rate_per_s = vehicles
            .iter()
            .map(|v| v.params.surge_drag_rate_per_s())
            .sum::<f64>()
            / n as f64;
        let formation = FormationController {
            jacobi,
            rho_d_m,
            gains: FormationGains {
                shape_k1_per_s2: c.shape_k1_per_s2,
                shape_k2_per_s: c.shape_k2_per_s,
                center_k1_per_s2: c.center_k1_per_s2,
                center_k2_per_s: c.center_k2_per_s,
                center_ki_per_s3: c.center_ki_per_s3,
            },
            drag_rate_per_s,
            trajectory,
            center_offset_m: Vector2::zeros(),
            coupling: if c.compensate_coupling {
                vehicles.iter().map(|v| v.params).collect()
            } else {
                Vec::new()
            },
        };
        let mut faults = Vec::new();
        for (i, spec) in config.faults.iter().enumerate() {
            faults.extend(
                crate::faults::parse(spec, n, duration_s)
                    .map_err(|e| invalid(&format!("faults[{i}]"), e.to_string()))?,
            );
        }
        faults.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        let ids: Vec<u32> = vehicles.iter().map(|v| v.vehicle_id).collect();
        let link = config
            .link
            .resolve(&ids, dt_s, control_steps, config.seed)
            .map_err(|(field, message)| invalid(&format!("link.{field}"), message))?;
        let name = config.name.clone().unwrap_or_else(|| {
            path.file_stem().map_or_else(
                || "scenario".to_owned(),
                |s| s.to_string_lossy().into_owned(),
            )
        });
        Ok(Self {
            name,
            source: path.to_owned(),
            config,
            duration_s,
            dt_s,
            steps,
            control_steps,
            vehicles,
            formation,
            slots_m,
            faults,
            link,
        })
    }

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
        Self::from_toml_str(&text, Path::new("scenarios/triangle.toml"))
    }

    /// The layout of this run's formation records (the information ages over a link).
    pub fn formation_layout(&self) -> crate::record::FormationRecord {
        crate::record::FormationRecord::with_ages(self.n(), self.link.is_some())
    }

    /// The header of this run's `formation.csv`.
    pub fn formation_header(&self) -> String {
        crate::record::formation_header_with(self.n(), self.link.is_some())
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
