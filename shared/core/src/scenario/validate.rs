//! [`Scenario::from_config`]: a parsed configuration checked once and resolved into a
//! [`Scenario`], part by part in a fixed order (so that a scenario with several faults is
//! always refused for the same one first): time, control, safety and the sea, vehicles, the
//! formation, faults, the link. Every error names the field.

use super::vehicle_config::resolve_model;
use super::{
    FormationConfig, JacobiKind, Preset, Scenario, ScenarioConfig, ScenarioError, VehicleConfig,
    VehicleSpec, MAX_MAGNITUDE,
};
use crate::formation::{FormationController, FormationGains};
use crate::jacobi::JacobiTransform;
use crate::model::{VehicleParams, VehicleState};
use crate::orientation::{HeadingGains, HeadingReference, ObserverGains, OrientationConfig};
use nalgebra::Vector2;
use std::path::Path;

/// The checks of one scenario file: every error names the file and the field.
struct Fields<'a> {
    path: &'a Path,
}

impl Fields<'_> {
    fn invalid(&self, field: &str, message: String) -> ScenarioError {
        ScenarioError::Invalid {
            path: self.path.to_owned(),
            field: field.to_owned(),
            message,
        }
    }

    /// Every number of a scenario is finite and of a physical size: a magnitude beyond
    /// [`MAX_MAGNITUDE`] (found by fuzzing: a slot of 7e170 m) overflows the squares of the
    /// geometry and makes every bound infinite.
    fn finite(&self, field: &str, x: f64) -> Result<f64, ScenarioError> {
        if x.is_finite() && x.abs() <= MAX_MAGNITUDE {
            Ok(x)
        } else if x.is_finite() {
            Err(self.invalid(
                field,
                format!(
                    "{x:e} is beyond any physical size (at most {MAX_MAGNITUDE:e} in its unit)"
                ),
            ))
        } else {
            Err(self.invalid(field, format!("must be a finite number, got {x}")))
        }
    }

    /// [`Fields::finite`] and > 0.
    fn positive(&self, field: &str, x: f64) -> Result<f64, ScenarioError> {
        if self.finite(field, x)? <= 0.0 {
            return Err(self.invalid(field, format!("must be > 0, got {x}")));
        }
        Ok(x)
    }

    /// [`Fields::finite`] and >= 0.
    fn non_negative(&self, field: &str, x: f64, message: String) -> Result<f64, ScenarioError> {
        if self.finite(field, x)? < 0.0 {
            return Err(self.invalid(field, message));
        }
        Ok(x)
    }
}

/// The run's time: its step, length and formation control period.
struct Timing {
    dt_s: f64,
    duration_s: f64,
    steps: u64,
    control_steps: u64,
}

fn timing(f: &Fields, config: &ScenarioConfig) -> Result<Timing, ScenarioError> {
    let dt_s = f.positive("dt_s", config.dt_s)?;
    let duration_s = f.positive("duration_s", config.duration_s)?;
    let steps_f = (duration_s / dt_s).round();
    if (steps_f * dt_s - duration_s).abs() > 1e-9 * duration_s.max(1.0) {
        return Err(f.invalid(
            "duration_s",
            format!("{duration_s} s is not a multiple of dt_s = {dt_s} s"),
        ));
    }
    if steps_f > 1e9 {
        return Err(f.invalid("duration_s", format!("{steps_f} steps is more than 1e9")));
    }
    let control_steps = match config.control_period_s {
        None => 1,
        Some(p) => {
            let p = f.finite("control_period_s", p)?;
            let m = (p / dt_s).round();
            if p <= 0.0 || m < 1.0 || (m * dt_s - p).abs() > 1e-9 * p.max(1.0) {
                return Err(f.invalid(
                    "control_period_s",
                    format!("{p} s is not a positive multiple of dt_s = {dt_s} s"),
                ));
            }
            if m > steps_f.max(1.0) {
                return Err(f.invalid(
                    "control_period_s",
                    format!("{p} s is longer than duration_s = {duration_s} s"),
                ));
            }
            m as u64
        }
    };
    Ok(Timing {
        dt_s,
        duration_s,
        steps: steps_f as u64,
        control_steps,
    })
}

fn heading_reference(f: &Fields, at: &str, r: &HeadingReference) -> Result<(), ScenarioError> {
    for (field, x) in [
        ("rate_limit_radps", r.rate_limit_radps),
        ("accel_limit_radps2", r.accel_limit_radps2),
        ("bandwidth_radps", r.bandwidth_radps),
    ] {
        f.positive(&format!("{at}.heading_reference.{field}"), x)?;
    }
    Ok(())
}

/// The `[control]` gains checked, and the fleet's orientation loop (eq. 45-52) they make.
fn control(
    f: &Fields,
    config: &ScenarioConfig,
    dt_s: f64,
) -> Result<OrientationConfig, ScenarioError> {
    let c = &config.control;
    for (field, x) in [
        ("control.shape_k1_per_s2", c.shape_k1_per_s2),
        ("control.shape_k2_per_s", c.shape_k2_per_s),
        ("control.center_k1_per_s2", c.center_k1_per_s2),
        ("control.center_k2_per_s", c.center_k2_per_s),
        ("control.heading_k1_per_s2", c.heading_k1_per_s2),
        ("control.heading_k2_per_s", c.heading_k2_per_s),
    ] {
        f.positive(field, x)?;
    }
    f.non_negative(
        "control.center_ki_per_s3",
        c.center_ki_per_s3,
        format!("must be >= 0, got {}", c.center_ki_per_s3),
    )?;
    if c.silence_frames == 0 {
        return Err(f.invalid("control.silence_frames", "must be at least 1".to_owned()));
    }
    f.non_negative(
        "control.shape_ki_per_s3",
        c.shape_ki_per_s3,
        format!("must be >= 0, got {}", c.shape_ki_per_s3),
    )?;
    for x in c.observer_poles_per_s {
        if f.finite("control.observer_poles_per_s", x)? >= 0.0 {
            return Err(f.invalid(
                "control.observer_poles_per_s",
                format!("poles must be < 0, got {x}"),
            ));
        }
    }
    f.non_negative(
        "control.command_deadband_mps2",
        c.command_deadband_mps2,
        "must be >= 0".into(),
    )?;
    if let Some(r) = &c.heading_reference {
        heading_reference(f, "control", r)?;
    }
    if let Some(x) = c.min_water_speed_mps {
        f.positive("control.min_water_speed_mps", x)?;
    }
    Ok(OrientationConfig {
        heading: HeadingGains {
            k1_per_s2: c.heading_k1_per_s2,
            k2_per_s: c.heading_k2_per_s,
        },
        observer: ObserverGains::from_poles(c.observer_poles_per_s, dt_s),
        command_deadband_mps2: c.command_deadband_mps2,
        compensation: c.heading_compensation,
        reference: c.heading_reference,
        min_water_speed_mps: c.min_water_speed_mps,
        safe_inputs: c.safe_inputs,
    })
}

/// The safety radius, the current and the navigation's figures.
fn safety_and_sea(f: &Fields, config: &ScenarioConfig, dt_s: f64) -> Result<(), ScenarioError> {
    f.positive("safety_radius_m", config.safety_radius_m)?;
    for (field, x) in config.current.numbers() {
        f.finite(&format!("current.{field}"), x)?;
    }
    config
        .current
        .validate()
        .map_err(|(field, message)| f.invalid(&format!("current.{field}"), message))?;
    config
        .sensing
        .validate(dt_s)
        .map_err(|(field, message)| f.invalid(&format!("sensing.{field}"), message))
}

/// Vehicle ids are exactly 1..N, each once.
fn vehicle_ids(f: &Fields, vehicles: &[VehicleConfig]) -> Result<(), ScenarioError> {
    let n = vehicles.len();
    if n == 0 {
        return Err(f.invalid("vehicles", "the scenario has no vehicles".into()));
    }
    let mut seen = vec![false; n];
    for (i, v) in vehicles.iter().enumerate() {
        let field = format!("vehicles[{i}].id");
        let idx = (v.id as usize).wrapping_sub(1);
        if v.id == 0 || idx >= n {
            return Err(f.invalid(
                &field,
                format!("id {} is outside 1..={n} (ids are 1..N)", v.id),
            ));
        }
        if seen[idx] {
            return Err(f.invalid(&field, format!("duplicate vehicle id {}", v.id)));
        }
        seen[idx] = true;
    }
    Ok(())
}

/// Vehicle `i`'s orientation loop: the fleet's, with its own `autopilot` overrides.
fn vehicle_orientation(
    f: &Fields,
    i: usize,
    v: &VehicleConfig,
    fleet: OrientationConfig,
) -> Result<OrientationConfig, ScenarioError> {
    let at = |field: &str| format!("vehicles[{i}].{field}");
    let mut orientation = fleet;
    let Some(a) = &v.autopilot else {
        return Ok(orientation);
    };
    for (field, x) in [
        ("autopilot.heading_k1_per_s2", a.heading_k1_per_s2),
        ("autopilot.heading_k2_per_s", a.heading_k2_per_s),
        ("autopilot.min_water_speed_mps", a.min_water_speed_mps),
    ] {
        if let Some(x) = x {
            f.positive(&at(field), x)?;
        }
    }
    if let Some(r) = &a.heading_reference {
        heading_reference(f, &at("autopilot"), r)?;
    }
    let h = &mut orientation.heading;
    h.k1_per_s2 = a.heading_k1_per_s2.unwrap_or(h.k1_per_s2);
    h.k2_per_s = a.heading_k2_per_s.unwrap_or(h.k2_per_s);
    orientation.compensation = a.heading_compensation.unwrap_or(orientation.compensation);
    orientation.reference = a.heading_reference.or(orientation.reference);
    orientation.min_water_speed_mps = a.min_water_speed_mps.or(orientation.min_water_speed_mps);
    Ok(orientation)
}

/// Every vehicle resolved (its initial state, model and orientation loop), in id order.
fn vehicles(
    f: &Fields,
    config: &ScenarioConfig,
    fleet_orientation: OrientationConfig,
    dt_s: f64,
) -> Result<Vec<VehicleSpec>, ScenarioError> {
    vehicle_ids(f, &config.vehicles)?;
    let fleet_model = resolve_model(&config.vehicle_model, Some(Preset::Odin), None)
        .map_err(|(field, m)| f.invalid(&format!("vehicle_model.{field}"), m))?;
    let mut vehicles: Vec<VehicleSpec> = Vec::with_capacity(config.vehicles.len());
    for (i, v) in config.vehicles.iter().enumerate() {
        let at = |field: &str| format!("vehicles[{i}].{field}");
        let initial = VehicleState {
            x_m: f.finite(&at("x_m"), v.x_m)?,
            y_m: f.finite(&at("y_m"), v.y_m)?,
            psi_rad: f.finite(&at("psi_rad"), v.psi_rad)?,
            u_mps: f.finite(&at("u_mps"), v.u_mps)?,
            v_mps: f.finite(&at("v_mps"), v.v_mps)?,
            r_radps: f.finite(&at("r_radps"), v.r_radps)?,
        };
        let params = match &v.model {
            None => fleet_model,
            Some(m) => resolve_model(m, None, Some(&fleet_model))
                .map_err(|(field, m)| f.invalid(&at(&format!("model.{field}")), m))?,
        };
        vehicles.push(VehicleSpec {
            vehicle_id: v.id,
            params,
            initial,
            orientation: vehicle_orientation(f, i, v, fleet_orientation)?,
            current: crate::current::CurrentProcess::new(config.current, config.seed, dt_s),
            navigation: crate::sensing::Navigation::new(config.sensing, config.seed, v.id, dt_s),
        });
    }
    vehicles.sort_by_key(|v| v.vehicle_id);
    Ok(vehicles)
}

/// The Jacobi transform `[formation]` names, for `n` vehicles (eq. 18-20, 53).
fn jacobi(f: &Fields, fc: &FormationConfig, n: usize) -> Result<JacobiTransform, ScenarioError> {
    let wrong_count = |name, expected| crate::jacobi::JacobiError::WrongVehicleCount {
        name,
        expected,
        actual: n,
    };
    match fc.jacobi {
        JacobiKind::Paper3 | JacobiKind::Paper6 | JacobiKind::Helmert if fc.rows.is_some() => {
            return Err(f.invalid(
                "formation.rows",
                "only allowed with jacobi = \"custom\"".into(),
            ));
        }
        JacobiKind::Paper3 if n != 3 => Err(wrong_count("paper3", 3)),
        JacobiKind::Paper6 if n != 6 => Err(wrong_count("paper6", 6)),
        JacobiKind::Paper3 => JacobiTransform::paper3(),
        JacobiKind::Paper6 => JacobiTransform::paper6(),
        // One vehicle has no shape: only its center (itself) is controlled.
        JacobiKind::Helmert if n == 1 => Ok(JacobiTransform::single()),
        JacobiKind::Helmert => JacobiTransform::helmert(n),
        JacobiKind::Custom => {
            let rows = fc.rows.as_ref().ok_or_else(|| {
                f.invalid("formation.rows", "required with jacobi = \"custom\"".into())
            })?;
            if rows.len() + 1 != n {
                return Err(f.invalid(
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
        f.invalid(
            if fc.jacobi == JacobiKind::Custom {
                "formation.rows"
            } else {
                "formation.jacobi"
            },
            e.to_string(),
        )
    })
}

/// The desired Jacobi vectors rho_d and the slots relative to the center, m.
type Shape = (Vec<Vector2<f64>>, Vec<Vector2<f64>>);

/// The desired shape: the desired Jacobi vectors and the slots relative to the center, from
/// whichever of the two `[formation]` gives.
fn shape(
    f: &Fields,
    fc: &FormationConfig,
    jacobi: &JacobiTransform,
    n: usize,
) -> Result<Shape, ScenarioError> {
    let to_vecs = |field: &str, v: &[[f64; 2]]| -> Result<Vec<Vector2<f64>>, ScenarioError> {
        v.iter()
            .map(|p| Ok(Vector2::new(f.finite(field, p[0])?, f.finite(field, p[1])?)))
            .collect()
    };
    match (&fc.rho_d_m, &fc.slots_m) {
        (Some(_), Some(_)) => Err(f.invalid(
            "formation",
            "give either rho_d_m or slots_m, not both".into(),
        )),
        (None, None) => Err(f.invalid("formation", "missing rho_d_m (or slots_m)".into())),
        (Some(r), None) => {
            if r.len() + 1 != n {
                return Err(f.invalid(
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
            Ok((rho, slots))
        }
        (None, Some(s)) => {
            if s.len() != n {
                return Err(f.invalid(
                    "formation.slots_m",
                    format!("{n} vehicles need {n} slots, got {}", s.len()),
                ));
            }
            let raw = to_vecs("formation.slots_m", s)?;
            let rho = jacobi.shape_from_slots(&raw);
            // Re-derive so that the slots are centered (their offset carries no shape).
            let slots = jacobi.slots_from_shape(&rho);
            Ok((rho, slots))
        }
    }
}

/// The coordinator's formation controller (eq. 43-44) and the slots it holds the fleet to.
fn formation(
    f: &Fields,
    config: &ScenarioConfig,
    vehicles: &[VehicleSpec],
) -> Result<(FormationController, Vec<Vector2<f64>>), ScenarioError> {
    let n = vehicles.len();
    let fc = &config.formation;
    let jacobi = jacobi(f, fc, n)?;
    let (rho_d_m, slots_m) = shape(f, fc, &jacobi, n)?;
    let trajectory = config.trajectory.clone();
    for (field, x) in trajectory.numbers() {
        f.finite(&format!("trajectory.{field}"), x)?;
    }
    let drag_rate_per_s = vehicles
        .iter()
        .map(|v| v.params.surge_drag_rate_per_s())
        .sum::<f64>()
        / n as f64;
    let c = &config.control;
    let controller = FormationController {
        jacobi,
        rho_d_m,
        gains: FormationGains {
            shape_k1_per_s2: c.shape_k1_per_s2,
            shape_k2_per_s: c.shape_k2_per_s,
            center_k1_per_s2: c.center_k1_per_s2,
            center_k2_per_s: c.center_k2_per_s,
            center_ki_per_s3: c.center_ki_per_s3,
            shape_ki_per_s3: c.shape_ki_per_s3,
        },
        drag_rate_per_s,
        trajectory,
        center_offset_m: Vector2::zeros(),
        coupling: if c.compensate_coupling {
            vehicles
                .iter()
                .map(|v| v.params)
                .collect::<Vec<VehicleParams>>()
        } else {
            Vec::new()
        },
    };
    Ok((controller, slots_m))
}

/// The scenario's `faults`, in time order.
fn faults(
    f: &Fields,
    config: &ScenarioConfig,
    n: usize,
    duration_s: f64,
) -> Result<Vec<crate::faults::Fault>, ScenarioError> {
    let mut faults = Vec::new();
    for (i, spec) in config.faults.iter().enumerate() {
        faults.extend(
            crate::faults::parse(spec, n, duration_s)
                .map_err(|e| f.invalid(&format!("faults[{i}]"), e.to_string()))?,
        );
    }
    faults.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    Ok(faults)
}

/// Over an acoustic link, the USBL fixes ride the broadcast: their period is a whole number
/// of frames, and each vehicle's navigation is given the link.
fn usbl_over_link(
    f: &Fields,
    config: &ScenarioConfig,
    link: Option<&crate::link::LinkParams>,
    vehicles: &mut [VehicleSpec],
) -> Result<(), ScenarioError> {
    let (Some(usbl), Some(link)) = (config.sensing.usbl, link) else {
        return Ok(());
    };
    let frames = usbl.period_s / link.frame_s();
    if (frames - frames.round()).abs() > 1e-6 || frames.round() < 1.0 {
        return Err(f.invalid(
            "sensing.usbl.period_s",
            format!(
                "over an acoustic link the fixes ride the broadcast: must be a multiple of the \
                 link's frame ({} s), got {}",
                link.frame_s(),
                usbl.period_s
            ),
        ));
    }
    let shared = std::sync::Arc::new(link.clone());
    for (i, v) in vehicles.iter_mut().enumerate() {
        v.navigation.over_link(shared.clone(), i);
    }
    Ok(())
}

/// Where the law runs (`[control] placement`, by default where the link's topology carries
/// what it needs), against what the link carries: a vehicle-side law needs the others' states
/// (`peer` or `relay`, or the ideal link), and only it has a use for them.
fn placement(
    f: &Fields<'_>,
    config: &ScenarioConfig,
    link: Option<&crate::link::LinkParams>,
) -> Result<super::ControlPlacement, ScenarioError> {
    use super::ControlPlacement;
    use crate::link::Topology;
    let topology = link.map(|l| l.topology);
    let placement = config.control.placement.unwrap_or(match topology {
        Some(Topology::Peer | Topology::Relay) => ControlPlacement::Vehicle,
        _ => ControlPlacement::Coordinator,
    });
    match (placement, topology) {
        (ControlPlacement::Vehicle, Some(Topology::Star)) => Err(f.invalid(
            "control.placement",
            "a law on the vehicles hears the others over [link] topology = \"peer\" or \"relay\"; \
             this link only carries reports to the coordinator and its commands back (topology = \"star\")"
                .to_owned(),
        )),
        (ControlPlacement::Coordinator, Some(Topology::Peer | Topology::Relay)) => Err(f.invalid(
            "link.topology",
            "peer and relay carry the vehicles' states to each other, for a law on the vehicles: \
             set [control] placement = \"vehicle\""
                .to_owned(),
        )),
        (_, Some(Topology::Peer)) if link.and_then(|l| l.host()).is_some() => Err(f.invalid(
            "link.coordinator",
            "with topology = \"peer\" every vehicle needs its own slot: the coordinator cannot sit on one"
                .to_owned(),
        )),
        _ => Ok(placement),
    }
}

impl Scenario {
    /// Validates an already-parsed configuration.
    pub fn from_config(config: ScenarioConfig, path: &Path) -> Result<Self, ScenarioError> {
        let f = Fields { path };
        let t = timing(&f, &config)?;
        let fleet_orientation = control(&f, &config, t.dt_s)?;
        safety_and_sea(&f, &config, t.dt_s)?;
        let mut vehicles = vehicles(&f, &config, fleet_orientation, t.dt_s)?;
        let gap_m = config
            .safety
            .min_separation_m
            .unwrap_or(2.0 * config.safety_radius_m + crate::barrier::DEFAULT_MARGIN_M);
        super::scatter::scatter(&config, gap_m, &mut vehicles)
            .map_err(|(field, message)| f.invalid(field, message))?;
        let (formation, slots_m) = formation(&f, &config, &vehicles)?;
        let faults = faults(&f, &config, vehicles.len(), t.duration_s)?;
        let ids: Vec<u32> = vehicles.iter().map(|v| v.vehicle_id).collect();
        let link = config
            .link
            .resolve(&ids, t.dt_s, t.control_steps, config.seed)
            .map_err(|(field, message)| f.invalid(&format!("link.{field}"), message))?;
        usbl_over_link(&f, &config, link.as_ref(), &mut vehicles)?;
        let placement = placement(&f, &config, link.as_ref())?;
        let barrier = config
            .safety
            .barrier(config.safety_radius_m, formation.drag_rate_per_s)
            .map_err(|(field, message)| f.invalid(&format!("safety.{field}"), message))?;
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
            duration_s: t.duration_s,
            dt_s: t.dt_s,
            steps: t.steps,
            control_steps: t.control_steps,
            vehicles,
            formation,
            slots_m,
            faults,
            link,
            barrier,
            placement,
        })
    }
}
