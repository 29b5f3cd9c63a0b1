//! The vehicle step: the orientation loop ([`crate::orientation`]) followed by the dynamics
//! ([`crate::model`]), over explicit state. The vehicle process and the in-process runner
//! both call exactly this, which is what makes their outputs byte-identical.

use crate::model::{self, Inputs, VehicleParams, VehicleState};
use crate::orientation::{
    self, OrientationConfig, OrientationOutput, OrientationState, SafeInputs,
};
use crate::record::TrajectoryRecord;
use crate::scenario::{Scenario, VehicleSpec};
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
    /// The current it swims in.
    pub water: crate::current::CurrentProcess,
    /// The world current at the vehicle at the present step's start, m/s (logged;
    /// [`VehicleCore::sense_current`]).
    pub current_mps: Vector2<f64>,
    /// The current over the present step, as the dynamics see it.
    pub field: crate::current::CurrentField,
    /// Its navigation: what it knows of its state ([`crate::sensing`]).
    pub navigation: crate::sensing::Navigation,
    /// Its estimate of its state at the present step ([`VehicleCore::sense_current`]): what
    /// its own loops use.
    pub measured: VehicleState,
    /// The present step (set by [`VehicleCore::sense_current`]).
    pub step: u64,
}

impl VehicleCore {
    /// A vehicle at its scenario initial state, with its own orientation loop.
    pub fn new(spec: &VehicleSpec) -> Self {
        Self {
            vehicle_id: spec.vehicle_id,
            params: spec.params,
            state: spec.initial,
            orientation: OrientationState::default(),
            config: spec.orientation,
            water: spec.current,
            current_mps: Vector2::zeros(),
            field: crate::current::CurrentField::STILL,
            navigation: spec.navigation.clone(),
            measured: spec.initial,
            step: 0,
        }
    }

    /// Samples the current at the start of step `k` at the vehicle's position (logged with
    /// the row) and the field the dynamics integrate through over the step (the physics'
    /// input; the vehicle's controllers do not see it).
    /// Its estimate of its own state is taken here too (and a fix, if one is due).
    pub fn sense_current(&mut self, k: u64) -> Vector2<f64> {
        self.step = k;
        self.current_mps = self.water.at(k, self.state.position_m());
        self.field = self.water.field(k);
        self.measured = self.navigation.estimate(k, &self.state, self.current_mps);
        self.current_mps
    }

    /// Its estimate of its state at step k (what it reports; the same as after
    /// [`VehicleCore::sense_current`] of step k, and may be asked before it).
    pub fn measured(&self, k: u64) -> VehicleState {
        let current_mps = if self.navigation.needs_current() {
            // A copy: asking must not move the current's process on.
            { self.water }.at(k, self.state.position_m())
        } else {
            Vector2::zeros()
        };
        self.navigation.estimate(k, &self.state, current_mps)
    }

    /// The row of step k at `t_s` for `out`, the command it followed and its estimate.
    pub fn record(
        &self,
        t_s: f64,
        out: &OrientationOutput,
        command_mps2: Vector2<f64>,
    ) -> TrajectoryRecord {
        TrajectoryRecord::new(
            t_s,
            self.vehicle_id,
            &self.state,
            out,
            command_mps2,
            self.current_mps,
        )
        .with_estimate(&self.measured)
    }

    /// The inputs to hold over [t, t + dt) given the command `u_i` received for time t.
    pub fn control(&mut self, command_mps2: Vector2<f64>) -> OrientationOutput {
        let water_speed_mps = self.water_speed_mps();
        orientation::step(
            &self.config,
            &self.params,
            &mut self.orientation,
            &self.measured,
            water_speed_mps,
            command_mps2,
        )
    }

    /// Where the vehicle is one step after its logged `row`: the row's state integrated over
    /// `dt_s` with the row's inputs, exactly as the process that logged it did. A restarted
    /// vehicle resumes here, so its rows go on without a gap or a jump.
    pub fn resume_after(&mut self, row: &TrajectoryRecord, sc: &Scenario) {
        // A row's time is always one of the run's steps (rows are validated on reading).
        let row_step = sc
            .step_of(row.t_s)
            .unwrap_or_else(|| (row.t_s / sc.dt_s).round().max(0.0) as u64);
        let field = self.water.field(row_step);
        self.state = model::step_in_field(
            &self.params,
            &row.vehicle_state(),
            &row.inputs(),
            &field,
            sc.dt_s,
        );
        // A restarted vehicle's navigation starts from a fix where it is.
        self.navigation.restart_at();
    }

    /// Integrates the dynamics over one step with `inputs` (and the sensed current) held, and
    /// the navigation's errors with them.
    pub fn advance(&mut self, inputs: &Inputs, dt_s: f64) {
        self.navigation
            .advance(self.step, &self.state, self.current_mps);
        self.state = model::step_in_field(&self.params, &self.state, inputs, &self.field, dt_s);
    }

    /// Its true speed through the water at the present step, m/s: what its speed log reads,
    /// and what its rudder's authority goes with.
    pub fn water_speed_mps(&self) -> f64 {
        let (s, c) = self.state.psi_rad.sin_cos();
        let (vx, vy) = (self.current_mps.x, self.current_mps.y);
        let u_r = self.state.u_mps - (c * vx + s * vy);
        let v_r = self.state.v_mps - (-s * vx + c * vy);
        u_r.hypot(v_r)
    }

    /// Safe mode (no command to follow), as `safe_inputs` says: zero surge force, and either
    /// hold the heading (the yaw rate is damped to zero by the rate term of eq. 50) or no yaw
    /// moment at all (drift). The observer is reset, so the next real
    /// command starts it afresh instead of producing a jump in psi_d and a spike in its
    /// derivatives.
    pub fn hold(&mut self) -> OrientationOutput {
        self.orientation = OrientationState::default();
        let k = self.config.heading;
        let p = &self.params;
        let yaw = match self.config.safe_inputs {
            SafeInputs::HoldHeading => {
                p.yaw_inertia_kg_m2() * (-k.k2_per_s * self.measured.r_radps)
            }
            SafeInputs::Drift => 0.0,
        };
        let yaw_moment_nm = p
            .yaw_moment_limit_nm(self.water_speed_mps())
            .map_or(yaw, |l| yaw.clamp(-l, l));
        OrientationOutput {
            inputs: Inputs {
                surge_force_n: 0.0,
                yaw_moment_nm,
            },
            psi_d_rad: self.measured.psi_rad,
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

    #[test]
    fn a_vehicle_resumed_after_its_last_row_is_exactly_where_its_predecessor_went() {
        let sc = Scenario::triangle_cut(40, 1).unwrap();
        let mut v = VehicleCore::new(&sc.vehicles[0]);
        let mut last = None;
        for k in 0..25 {
            let command = Vector2::new(0.3, -0.1 * k as f64);
            v.sense_current(k);
            let out = v.control(command);
            last = Some(TrajectoryRecord::new(
                sc.time_s(k),
                v.vehicle_id,
                &v.state,
                &out,
                command,
                v.current_mps,
            ));
            v.advance(&out.inputs, sc.dt_s);
        }
        let mut resumed = VehicleCore::new(&sc.vehicles[0]);
        resumed.resume_after(&last.unwrap(), &sc);
        assert_eq!(resumed.state, v.state, "bit for bit");
        assert_ne!(resumed.state, sc.vehicles[0].initial);
    }

    /// The yaw rate after 2 s of safe inputs from a turn at 0.3 rad/s, 1 m/s.
    fn yaw_rate_after_safe_inputs(safe_inputs: SafeInputs) -> (f64, f64) {
        let sc = Scenario::triangle_cut(40, 1).unwrap();
        let mut v = VehicleCore::new(&sc.vehicles[0]);
        v.config.safe_inputs = safe_inputs;
        v.state.u_mps = 1.0;
        v.state.r_radps = 0.3;
        let mut worst_surge_n = 0.0f64;
        for k in 0..200 {
            v.sense_current(k);
            let out = v.hold();
            worst_surge_n = worst_surge_n.max(out.inputs.surge_force_n.abs());
            v.advance(&out.inputs, sc.dt_s);
        }
        (v.state.r_radps, worst_surge_n)
    }

    #[test]
    fn holding_the_heading_damps_a_turn_and_drifting_leaves_it_to_the_hull_with_no_thrust_either_way(
    ) {
        let (held, held_surge) = yaw_rate_after_safe_inputs(SafeInputs::HoldHeading);
        let (drifted, drift_surge) = yaw_rate_after_safe_inputs(SafeInputs::Drift);
        assert_eq!((held_surge, drift_surge), (0.0, 0.0));
        // k2 = 2.25 1/s on top of the hull's damping: the held turn dies out far faster.
        assert!(held.abs() < 0.01 * 0.3, "held: {held}");
        assert!(
            drifted.abs() > 10.0 * held.abs(),
            "drifted {drifted}, held {held}"
        );
        assert!(
            drifted > 0.0,
            "the turn decays, it does not reverse: {drifted}"
        );
    }
}
