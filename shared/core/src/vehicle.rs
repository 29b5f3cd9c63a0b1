//! The vehicle step: the orientation loop ([`crate::orientation`]) followed by the dynamics
//! ([`crate::model`]), over explicit state. The vehicle process and the in-process runner
//! both call exactly this, which is what makes their outputs byte-identical.

use crate::model::{self, Inputs, VehicleParams, VehicleState};
use crate::orientation::{self, OrientationConfig, OrientationOutput, OrientationState};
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
