//! What the actuators do with the commanded inputs: the thrust clamped to its range, the yaw
//! moment clamped to the authority at the present water speed, and a rudder's sway force and
//! drag ([`Rudder`], [`actuator_forces`]). The limits act here, in the plant, on the true water
//! speed; the orientation loop clamps its command to the same limits for its anti-windup.

use super::params::{ParamError, VehicleParams};
use super::Inputs;
use serde::{Deserialize, Serialize};

/// A rudder (Fossen's `remus100.py`, after Fossen 2021, sec. 9.5): at the horizontal water
/// speed U and deflection delta, the sway force `Y = -L U^2 delta` (L = 1/2 rho A_r C_L, the
/// lift per unit speed squared and radian) acting at `x_m`, so the yaw moment `N = x_m Y`, and
/// the drag `X = -L U^2 delta^2`. The vehicle commands the moment; the deflection follows as
/// `delta = -N / (x_m L U^2)`, limited to `max_angle_rad`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rudder {
    /// The rudder's position along the body x axis, m (negative: aft of the origin).
    pub x_m: f64,
    /// Lift per unit speed squared and radian, 1/2 rho A_r C_L, kg/m.
    pub lift_kg_per_m: f64,
    /// Largest deflection, rad.
    pub max_angle_rad: f64,
}

impl Rudder {
    /// Yaw authority k of |N| <= k U^2, kg: |x_m| L delta_max.
    pub fn authority_kg(&self) -> f64 {
        self.x_m.abs() * self.lift_kg_per_m * self.max_angle_rad
    }

    /// The drag and sway force (N) that come with the yaw moment `yaw_nm` at the squared
    /// horizontal water speed `speed_squared`: `Y = N / x_m`, `X = -Y^2 / (L U^2)` (zero at rest).
    pub fn forces_n(&self, yaw_nm: f64, speed_squared: f64) -> (f64, f64) {
        let sway = yaw_nm / self.x_m;
        let drag = if speed_squared > 0.0 {
            -sway * sway / (self.lift_kg_per_m * speed_squared)
        } else {
            0.0
        };
        (drag, sway)
    }

    /// Its position nonzero and finite, its lift positive, its largest angle in (0, pi/2).
    pub fn validate(&self) -> Result<(), ParamError> {
        let bad = |field, reason: String| Err(ParamError::Invalid { field, reason });
        if !(self.x_m.is_finite() && self.x_m != 0.0) {
            return bad(
                "rudder.x_m",
                format!(
                    "{} must be a nonzero finite number (a rudder at the origin makes no moment)",
                    self.x_m
                ),
            );
        }
        if !(self.lift_kg_per_m.is_finite() && self.lift_kg_per_m > 0.0) {
            return bad(
                "rudder.lift_kg_per_m",
                format!("{} must be a positive finite number", self.lift_kg_per_m),
            );
        }
        if !(self.max_angle_rad > 0.0 && self.max_angle_rad < std::f64::consts::FRAC_PI_2) {
            return bad(
                "rudder.max_angle_rad",
                format!("{} must be in (0, pi/2)", self.max_angle_rad),
            );
        }
        Ok(())
    }
}

/// The body-frame forces the actuators apply (surge N, sway N, yaw N m) for the commanded
/// `inputs` at the water-relative velocity (`u_r`, `v_r`): thrust clamped to
/// [`VehicleParams::surge_force_range_n`], the yaw moment to
/// [`VehicleParams::yaw_moment_limit_nm`] at the water speed `sqrt(u_r^2 + v_r^2)`, and with a
/// rudder its sway force `N / x_m` and drag `-Y^2 / (L U^2)`.
pub fn actuator_forces(p: &VehicleParams, inputs: &Inputs, u_r: f64, v_r: f64) -> [f64; 3] {
    let (astern, ahead) = p.surge_force_range_n();
    let surge = inputs.surge_force_n.clamp(astern, ahead);
    let speed_squared = u_r * u_r + v_r * v_r;
    let yaw = match p.yaw_moment_limit_nm(speed_squared.sqrt()) {
        Some(limit) => inputs.yaw_moment_nm.clamp(-limit, limit),
        None => inputs.yaw_moment_nm,
    };
    match &p.rudder {
        None => [surge, 0.0, yaw],
        Some(rudder) => {
            let (drag, sway) = rudder.forces_n(yaw, speed_squared);
            [surge + drag, sway, yaw]
        }
    }
}
