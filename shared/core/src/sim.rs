//! The whole closed loop in one process, tick by tick: the reference against which the
//! multi-process lockstep mode is checked byte for byte. At a control step k (t = k dt, every
//! `control_steps` steps) the coordinator step reads every vehicle's state at t; at every step
//! each vehicle turns its latest command into inputs, logs its row, and integrates to t + dt.
//! No clocks, no I/O besides the two row sinks.

use crate::formation::FormationStep;
use crate::record;
use crate::scenario::Scenario;
use crate::vehicle::VehicleCore;
use nalgebra::Vector2;

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A vehicle's state became NaN or infinite (unstable gains, dt too large, ...).
    #[error("vehicle {vehicle_id}: state became non-finite at t = {t_s} s (unstable gains or dt too large?)")]
    NonFinite {
        /// Which vehicle.
        vehicle_id: u32,
        /// When.
        t_s: f64,
    },
    /// A row sink failed.
    #[error("writing results: {0}")]
    Sink(#[from] std::io::Error),
}

/// Receives the rows of a run as they are produced.
pub trait RowSink {
    /// A chunk of `trajectory.csv` rows (the header is written first, once).
    fn trajectory(&mut self, text: &str) -> std::io::Result<()>;
    /// A chunk of `formation.csv` rows.
    fn formation(&mut self, text: &str) -> std::io::Result<()>;
}

/// Runs the scenario in one process. `on_step(k, step)` sees every coordinator step (progress).
pub fn run_in_process(
    sc: &Scenario,
    sink: &mut dyn RowSink,
    on_step: &mut dyn FnMut(u64, &FormationStep),
) -> Result<(), SimError> {
    let mut vehicles: Vec<VehicleCore> = sc
        .vehicles
        .iter()
        .map(|v| VehicleCore::new(v, sc.orientation))
        .collect();
    sink.trajectory(record::TRAJECTORY_HEADER)?;
    sink.formation(&record::formation_header(sc.n()))?;
    let mut traj = String::with_capacity(1 << 16);
    let mut form = String::with_capacity(1 << 14);
    let mut positions: Vec<Vector2<f64>> = Vec::with_capacity(sc.n());
    let mut velocities: Vec<Vector2<f64>> = Vec::with_capacity(sc.n());
    // The coordinator runs at the control steps; the vehicles hold its last commands between.
    let mut commands: Vec<Vector2<f64>> = vec![Vector2::zeros(); sc.n()];
    for k in 0..=sc.steps {
        let t_s = sc.time_s(k);
        if sc.is_control_step(k) {
            positions.clear();
            velocities.clear();
            for v in &vehicles {
                positions.push(v.state.position_m());
                velocities.push(v.state.world_velocity_mps());
            }
            let step = sc.formation.step(t_s, &positions, &velocities);
            record::push_formation_row(&mut form, t_s, &step, sc.n());
            commands.copy_from_slice(&step.commands_mps2);
            on_step(k, &step);
        }
        for (v, &command) in vehicles.iter_mut().zip(&commands) {
            let out = v.control(command);
            record::push_trajectory_row(
                &mut traj,
                &record::TrajectoryRecord::new(t_s, v.vehicle_id, &v.state, &out, command),
            );
            if k < sc.steps {
                v.advance(&out.inputs, sc.dt_s);
                if !v.state.is_finite() {
                    sink.trajectory(&traj)?;
                    sink.formation(&form)?;
                    return Err(SimError::NonFinite {
                        vehicle_id: v.vehicle_id,
                        t_s: sc.time_s(k + 1),
                    });
                }
            }
        }
        if traj.len() > 1 << 16 {
            sink.trajectory(&traj)?;
            traj.clear();
            sink.formation(&form)?;
            form.clear();
        }
    }
    sink.trajectory(&traj)?;
    sink.formation(&form)?;
    Ok(())
}
