//! The vehicle step: the orientation loop ([`crate::orientation`]) followed by the dynamics
//! ([`crate::model`]), over explicit state. The vehicle process and the in-process runner
//! both call exactly this, which is what makes their outputs byte-identical.

use crate::model::{self, Inputs, VehicleParams, VehicleState};
use crate::orientation::{self, OrientationConfig, OrientationOutput, OrientationState};
use crate::record::TrajectoryRecord;
use crate::scenario::VehicleSpec;
use nalgebra::Vector2;

/// One vehicle's complete explicit state and parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleCore {
    /// Id, 1..N.
    pub vehicle_id: u32,
    /// Model parameters.
    pub params: VehicleParams,
    /// Dynamic state.
    pub state: VehicleState,
    /// Orientation loop state (observer).
    pub orientation: OrientationState,
    /// Orientation loop parameters.
    pub config: OrientationConfig,
}

impl VehicleCore {
    /// A vehicle at its scenario initial state.
    pub fn new(spec: &VehicleSpec, config: OrientationConfig) -> Self {
        Self {
            vehicle_id: spec.vehicle_id,
            params: spec.params,
            state: spec.initial,
            orientation: OrientationState::default(),
            config,
        }
    }

    /// The inputs to hold over [t, t + dt) given the command `u_i` received for time t.
    pub fn control(&mut self, command_mps2: Vector2<f64>) -> OrientationOutput {
        orientation::step(
            &self.config,
            &self.params,
            &mut self.orientation,
            &self.state,
            command_mps2,
        )
    }

    /// Where the vehicle is one step after its logged `row`: the row's state integrated over
    /// `dt_s` with the row's inputs, exactly as the process that logged it did. A restarted
    /// vehicle resumes here, so its rows go on without a gap or a jump.
    pub fn resume_after(&mut self, row: &TrajectoryRecord, dt_s: f64) {
        self.state = model::step(&self.params, &row.vehicle_state(), &row.inputs(), dt_s);
    }

    /// Integrates the dynamics over one step with `inputs` held.
    pub fn advance(&mut self, inputs: &Inputs, dt_s: f64) {
        self.state = model::step(&self.params, &self.state, inputs, dt_s);
    }

    /// Safe mode (no command to follow): zero surge force and hold the heading (the yaw rate is
    /// damped to zero by the rate term of eq. (50)). The observer is reset, so the next real
    /// command starts it afresh instead of producing a jump in psi_d and a spike in its
    /// derivatives.
    pub fn hold(&mut self) -> OrientationOutput {
        self.orientation = OrientationState::default();
        let k = self.config.heading;
        let p = &self.params;
        let yaw = p.i_z_kg_m2 * (-k.k2_per_s * self.state.r_radps);
        let yaw_moment_nm = p.max_yaw_moment_nm.map_or(yaw, |l| yaw.clamp(-l, l));
        OrientationOutput {
            inputs: Inputs {
                surge_force_n: 0.0,
                yaw_moment_nm,
            },
            psi_d_rad: self.state.psi_rad,
            psi_d_dot_radps: 0.0,
            psi_d_ddot_radps2: 0.0,
            surge_saturated: false,
            yaw_saturated: yaw_moment_nm != yaw,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    #[test]
    fn a_vehicle_resumed_after_its_last_row_is_exactly_where_its_predecessor_went() {
        let sc = Scenario::triangle_cut(40, 1).unwrap();
        let mut v = VehicleCore::new(&sc.vehicles[0], sc.orientation);
        let mut last = None;
        for k in 0..25 {
            let command = Vector2::new(0.3, -0.1 * k as f64);
            let out = v.control(command);
            last = Some(TrajectoryRecord::new(
                sc.time_s(k),
                v.vehicle_id,
                &v.state,
                &out,
                command,
            ));
            v.advance(&out.inputs, sc.dt_s);
        }
        let mut resumed = VehicleCore::new(&sc.vehicles[0], sc.orientation);
        resumed.resume_after(&last.unwrap(), sc.dt_s);
        assert_eq!(resumed.state, v.state, "bit for bit");
        assert_ne!(resumed.state, sc.vehicles[0].initial);
    }
}
