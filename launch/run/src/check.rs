//! `shoal check`: what a scenario asks for ([`describe`]), and [`refuse_for_mode`], what a
//! valid scenario still cannot do in a mode — one function, so that `shoal check` refuses
//! exactly what `shoal run` would.

use shoal_base::choice::Choice as _;
use shoal_base::error::BadInput;
use shoal_base::mode::Mode;
use shoal_core::faults::{Action, Fault, Target};
use shoal_core::scenario::Scenario;
use shoal_ipc::protocol::MAX_VEHICLES;
use std::fmt::Write as _;

/// Why a valid scenario cannot run in `mode` (`faults`: the faults to inject, from the
/// scenario or the command line): a formation law this program does not fly or whose
/// parameters it refuses ([`crate::laws`]), a fleet larger than the protocol addresses or than this
/// machine holds (its open files, maps, tasks, `/dev/shm` and memory:
/// [`shoal_ipc::capacity`]), or faults in one process.
pub fn refuse_for_mode(sc: &Scenario, mode: Mode, faults: &[Fault]) -> Result<(), BadInput> {
    let kills_only = faults
        .iter()
        .all(|f| f.action == Action::Kill && matches!(f.target, Target::Vehicle(_)));
    let faults = !faults.is_empty();
    crate::laws::laws_for(sc)?;
    let multi = mode != Mode::InProcess;
    if multi && sc.n() > MAX_VEHICLES {
        return Err(BadInput(format!(
            "{}: `vehicles`: {} vehicles; --mode {} carries at most {MAX_VEHICLES} \
             (--mode in-process has no such limit)",
            sc.source.display(),
            sc.n(),
            mode.name()
        )));
    }
    if multi {
        shoal_ipc::capacity::MachineLimits::read()
            .refuse(sc.n())
            .map_err(|e| {
                BadInput(format!(
                    "{}: `vehicles`: {e} (--mode {}: a process per vehicle)",
                    sc.source.display(),
                    mode.name()
                ))
            })?;
    }
    let onboard = sc.placement == shoal_core::scenario::ControlPlacement::Vehicle;
    if onboard && mode == Mode::Realtime {
        return Err(BadInput(format!(
            "{}: `control.placement`: a law on the vehicles runs in --mode lockstep and \
             --mode in-process so far, not in --mode realtime",
            sc.source.display(),
        )));
    }
    if onboard && !kills_only {
        return Err(BadInput(format!(
            "{}: `control.placement`: with the law on the vehicles a fault is a vehicle's kill \
             so far (noticed by its silence); freezes, restarts and the coordinator's faults \
             are not simulated yet",
            sc.source.display(),
        )));
    }
    if faults && !multi {
        return Err(BadInput(
            "faults need separate processes: use --mode lockstep or --mode realtime".into(),
        ));
    }
    Ok(())
}

/// The text `shoal check` prints.
pub fn describe(sc: &Scenario) -> String {
    shoal_base::text::text(|s| describe_into(s, sc))
}

fn describe_into(s: &mut String, sc: &Scenario) -> std::fmt::Result {
    let n = sc.n();
    writeln!(s, "{}: OK: scenario `{}`", sc.source.display(), sc.name)?;
    writeln!(
        s,
        "  {n} vehicles, dt {} s, control period {} s, duration {} s ({} steps), jacobi {}, trajectory {}",
        sc.dt_s,
        sc.control_period_s(),
        sc.duration_s,
        sc.steps,
        format!("{:?}", sc.config.formation.jacobi).to_lowercase(),
        match sc.formation.trajectory {
            shoal_core::trajectory::Trajectory::Line { .. } => "line",
            shoal_core::trajectory::Trajectory::Sinusoid { .. } => "sinusoid",
        }
    )?;
    // The models the vehicles run: the paper's form, or the general model's inertias.
    for v in &sc.vehicles {
        let p = &v.params;
        let form = if p.is_paper_form() {
            "the paper's form"
        } else {
            "general model"
        };
        write!(
            s,
            "  vehicle {:>3}: {form}, m11 {} kg, m22 {} kg, m33 {} kg m^2, heading law {:?}{}",
            v.vehicle_id,
            p.surge_inertia_kg(),
            p.sway_inertia_kg(),
            p.yaw_inertia_kg_m2(),
            v.orientation.compensation,
            if v.orientation.reference.is_some() {
                ", rate-limited psi_d"
            } else {
                ""
            },
        )?;
        if let Some(rudder) = &p.rudder {
            write!(s, ", a rudder ({:.3} U^2 N m)", rudder.authority_kg())?;
        }
        if let Some(u_min) = v.orientation.min_water_speed_mps {
            write!(s, ", keeps {u_min} m/s through the water")?;
        }
        writeln!(s)?;
    }
    writeln!(s, "  formation law: {}", sc.config.control.law)?;
    if !sc.config.current.is_none() {
        writeln!(
            s,
            "  current: {:?} (seed {})",
            sc.config.current, sc.config.seed
        )?;
    }
    if !sc.formation.coupling.is_empty() {
        writeln!(
            s,
            "  the coordinator compensates each vehicle's coupling G(psi, r)"
        )?;
    }
    writeln!(s, "  desired Jacobi vectors rho_d (m):")?;
    for (k, r) in sc.formation.rho_d_m.iter().enumerate() {
        writeln!(s, "    rho_{}d = ({:.3}, {:.3})", k + 1, r.x, r.y)?;
    }
    writeln!(s, "  slots relative to the formation center (m):")?;
    for (i, d) in sc.slots_m.iter().enumerate() {
        writeln!(s, "    vehicle {:>3}: ({:>9.3}, {:>9.3})", i + 1, d.x, d.y)?;
    }
    let mut pairs = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            pairs.push((i + 1, j + 1, (sc.slots_m[i] - sc.slots_m[j]).norm()));
        }
    }
    if n <= 12 {
        writeln!(s, "  pairwise distances (m):")?;
        for (i, j, d) in &pairs {
            writeln!(s, "    {i:>3}-{j:<3} {d:>9.3}")?;
        }
    } else {
        let min = pairs.iter().map(|p| p.2).fold(f64::INFINITY, f64::min);
        let max = pairs.iter().map(|p| p.2).fold(0.0, f64::max);
        writeln!(
            s,
            "  pairwise distances (m): {} pairs, min {min:.3}, max {max:.3}",
            pairs.len()
        )?;
    }
    if let Some(min) = pairs.iter().map(|p| p.2).reduce(f64::min) {
        if min < 1e-6 {
            writeln!(
                s,
                "  warning: two slots coincide (distance {min:.3e} m): vehicles would collide"
            )?;
        }
    }
    Ok(())
}
