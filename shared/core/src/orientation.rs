//! The vehicle's own orientation loop (Section IV.C-D): desired heading and surge force from the
//! commanded acceleration (eq. 45-48 as corrected in ERRATA items 11-12), the reduced-order
//! Luenberger observer for the desired heading's derivatives (eq. 51-52, exact discrete-time
//! design) or, for vehicles that cannot turn on the spot, a rate- and acceleration-limited
//! reference model in its place ([`HeadingReference`]), and the heading controller: eq. (50)
//! as printed, with the Munk term of ERRATA item 13, or cancelling the whole general model
//! ([`HeadingCompensation`]); actuator limits with anti-windup.

use crate::model::{Inputs, VehicleParams, VehicleState};
use nalgebra::Vector2;
use std::f64::consts::PI;

/// Wraps an angle into (-pi, pi].
///
/// ```
/// use approx::assert_relative_eq;
/// use shoal_core::orientation::wrap_angle_rad;
/// assert_relative_eq!(wrap_angle_rad(3.0 * std::f64::consts::PI), std::f64::consts::PI);
/// assert_relative_eq!(wrap_angle_rad(-0.5), -0.5);
/// ```
pub fn wrap_angle_rad(a: f64) -> f64 {
    let w = a - 2.0 * PI * (a / (2.0 * PI)).round();
    if w <= -PI {
        w + 2.0 * PI
    } else if w > PI {
        w - 2.0 * PI
    } else {
        w
    }
}

/// Gains of the heading controller (50).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingGains {
    /// k_1^psi, 1/s^2.
    pub k1_per_s2: f64,
    /// k_2^psi, 1/s.
    pub k2_per_s: f64,
}

impl Default for HeadingGains {
    /// ERRATA item 20: a double pole at -3.
    fn default() -> Self {
        Self {
            k1_per_s2: 9.0,
            k2_per_s: 2.25,
        }
    }
}

/// The reduced-order observer of eq. (51)-(52), designed in discrete time.
///
/// The sampled triple integrator with state (psi_d, psi_d_dot, psi_d_ddot) and step h is
/// `x1+ = x1 + A12 x2`, `x2+ = A22 x2` with A12 = [h, h^2/2], A22 = [[1, h], [0, 1]], where x1 =
/// psi_d is measured. The observer
/// `x2_hat+ = A22 x2_hat + L (y+ - y - A12 x2_hat)` has error dynamics `e+ = (A22 - L A12) e`,
/// whose characteristic polynomial is `z^2 - (2 - l1 h - l2 h^2/2) z + (1 - l1 h + l2 h^2/2)`.
/// Matching it to the poles z_i = exp(p_i h) gives l1 and l2 in closed form. Unlike the
/// continuous form run on zero-order-held samples, this has no half-sample bias (ERRATA,
/// "Implementation pitfalls").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverGains {
    /// Gain on the rate estimate, 1/s.
    pub l1: f64,
    /// Gain on the acceleration estimate, 1/s^2.
    pub l2: f64,
    /// Sample time h, s.
    pub dt_s: f64,
}

impl ObserverGains {
    /// Places the observer's two continuous-time poles (1/s, negative reals) at sample time `dt_s`.
    ///
    /// ```
    /// use approx::assert_relative_eq;
    /// let g = shoal_core::orientation::ObserverGains::from_poles([-10.0, -10.0], 0.01);
    /// // Zero correction for poles at z = 1 would give l1 = l2 = 0; these are positive.
    /// assert!(g.l1 > 0.0 && g.l2 > 0.0);
    /// assert_relative_eq!(g.dt_s, 0.01);
    /// ```
    pub fn from_poles(poles_per_s: [f64; 2], dt_s: f64) -> Self {
        let z1 = (poles_per_s[0] * dt_s).exp();
        let z2 = (poles_per_s[1] * dt_s).exp();
        let (sum, prod) = (z1 + z2, z1 * z2);
        Self {
            l1: (3.0 - sum - prod) / (2.0 * dt_s),
            l2: (1.0 - sum + prod) / (dt_s * dt_s),
            dt_s,
        }
    }
}

/// The observer's explicit state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObserverState {
    /// Last measurement y = psi_d (unwrapped), rad.
    pub last_psi_d_rad: f64,
    /// Estimate of psi_d_dot, rad/s.
    pub psi_d_dot_radps: f64,
    /// Estimate of psi_d_ddot, rad/s^2.
    pub psi_d_ddot_radps2: f64,
}

impl ObserverState {
    /// Starts at measurement `psi_d_rad` with zero derivative estimates.
    pub fn new(psi_d_rad: f64) -> Self {
        Self {
            last_psi_d_rad: psi_d_rad,
            psi_d_dot_radps: 0.0,
            psi_d_ddot_radps2: 0.0,
        }
    }

    /// One observer update with the new measurement `psi_d_rad`.
    pub fn update(self, g: &ObserverGains, psi_d_rad: f64) -> Self {
        let h = g.dt_s;
        let (w1, w2) = (self.psi_d_dot_radps, self.psi_d_ddot_radps2);
        let innovation = psi_d_rad - self.last_psi_d_rad - (h * w1 + 0.5 * h * h * w2);
        Self {
            last_psi_d_rad: psi_d_rad,
            psi_d_dot_radps: w1 + h * w2 + g.l1 * innovation,
            psi_d_ddot_radps2: w2 + g.l2 * innovation,
        }
    }
}

/// What a vehicle applies when no formation command steers it (safe mode: the coordinator is
/// lost, or excluded this vehicle from the formation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafeInputs {
    /// No surge force; the yaw moment damps the yaw rate (the vehicle coasts to a stop on the
    /// heading it had).
    #[default]
    HoldHeading,
    /// No surge force, no yaw moment: the vehicle drifts with the water, as one whose
    /// actuators are off.
    Drift,
}

/// What the heading law (50) cancels of the vehicle's yaw dynamics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadingCompensation {
    /// Eq. (50) as printed: I_z (psi_d_ddot - N_r / I_z psi_d_dot - k1 e - k2 e_dot), exact for
    /// ODIN only (it assumes X_udot = Y_vdot).
    None,
    /// Eq. (50) plus the Munk moment (X_udot - Y_vdot) u v (ERRATA item 13). The default; zero
    /// for ODIN.
    #[default]
    Munk,
    /// Cancels the whole known model: with the sway-yaw block of M solved, tau_psi is the
    /// moment that makes r_dot = psi_d_ddot - k1 e - k2 (r - psi_d_dot) exactly, given the
    /// Coriolis, centripetal and damping terms of [`crate::model::unforced_body_forces`].
    Model,
}

/// A second-order reference model for the desired heading, in place of the observer (51)-(52):
/// `psi_r_ddot = w^2 wrap(psi_d - psi_r) - 2 w psi_r_dot`, the acceleration clamped to
/// `accel_limit` and the rate to `rate_limit`. Its outputs (psi_r, psi_r_dot, psi_r_ddot) are
/// exact derivatives of one another, so a jump of psi_d by ~pi (the commanded vector passing
/// near zero) becomes a bounded turn instead of a spike of ~-250 rad/s^2.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadingReference {
    /// Largest |psi_r_dot|, rad/s.
    pub rate_limit_radps: f64,
    /// Largest |psi_r_ddot|, rad/s^2.
    pub accel_limit_radps2: f64,
    /// Natural frequency w of the (critically damped) reference, rad/s.
    pub bandwidth_radps: f64,
}

/// The reference model's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceState {
    /// The last raw desired heading atan2(u2, u1), unwrapped, rad.
    pub target_rad: f64,
    /// psi_r, rad.
    pub psi_rad: f64,
    /// psi_r_dot, rad/s.
    pub rate_radps: f64,
}

/// Parameters of the orientation loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationConfig {
    /// Heading controller gains.
    pub heading: HeadingGains,
    /// Observer gains (carry the step h).
    pub observer: ObserverGains,
    /// Below this |u_i|, m/s^2, psi_d is undefined and the previous value is held (ERRATA 12).
    pub command_deadband_mps2: f64,
    /// What the heading law cancels.
    pub compensation: HeadingCompensation,
    /// `Some`: the reference model replaces the observer.
    pub reference: Option<HeadingReference>,
    /// `Some(u_min)`: the surge force never lets the speed through the water fall below
    /// u_min, m/s ([`speed_floor_n`]): a fin-steered vehicle keeps way on to steer.
    pub min_water_speed_mps: Option<f64>,
    /// What it applies in safe mode.
    pub safe_inputs: SafeInputs,
}

/// The orientation loop's explicit state between steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OrientationState {
    /// `None` before the first command.
    pub observer: Option<ObserverState>,
    /// The reference model's state (`None` before the first command, or without one).
    pub reference: Option<ReferenceState>,
    /// The last step's yaw moment was clamped (the reference model's anti-windup).
    pub yaw_saturated: bool,
}

impl HeadingReference {
    /// One step of the reference model towards the raw desired heading `target_rad`, from
    /// `st`, with step `h_s`. With `hold_towards` = Some(psi) (the actuator saturated on the
    /// last step), the reference does not accelerate further away from the vehicle's heading
    /// psi (conditional integration: the anti-windup). Returns the new state and psi_r_ddot.
    pub fn step(
        &self,
        st: ReferenceState,
        target_rad: f64,
        h_s: f64,
        hold_towards: Option<f64>,
    ) -> (ReferenceState, f64) {
        let w = self.bandwidth_radps;
        let error = wrap_angle_rad(target_rad - st.psi_rad);
        let mut accel = (w * w * error - 2.0 * w * st.rate_radps)
            .clamp(-self.accel_limit_radps2, self.accel_limit_radps2);
        if let Some(psi) = hold_towards {
            let lead = wrap_angle_rad(st.psi_rad - psi);
            if accel * lead > 0.0 {
                accel = 0.0;
            }
        }
        let rate =
            (st.rate_radps + h_s * accel).clamp(-self.rate_limit_radps, self.rate_limit_radps);
        let accel = (rate - st.rate_radps) / h_s;
        let next = ReferenceState {
            target_rad,
            psi_rad: st.psi_rad + h_s * st.rate_radps + 0.5 * h_s * h_s * accel,
            rate_radps: rate,
        };
        (next, accel)
    }
}

/// What one orientation step produces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationOutput {
    /// The inputs to hold over the next step (after saturation).
    pub inputs: Inputs,
    /// Desired heading psi_d (unwrapped), rad.
    pub psi_d_rad: f64,
    /// Observed psi_d_dot, rad/s.
    pub psi_d_dot_radps: f64,
    /// Observed psi_d_ddot, rad/s^2.
    pub psi_d_ddot_radps2: f64,
    /// True if |tau_x| was clamped to its limit.
    pub surge_saturated: bool,
    /// True if |tau_psi| was clamped to its limit.
    pub yaw_saturated: bool,
}

/// Projection surge force (ERRATA item 11): tau_x = (u1 cos psi + u2 sin psi) / a, the
/// least-squares force along the current heading; equals eq. (47) once psi = psi_d.
pub fn projection_surge_force_n(
    p: &VehicleParams,
    psi_rad: f64,
    command_mps2: Vector2<f64>,
) -> f64 {
    let (s, c) = psi_rad.sin_cos();
    (command_mps2.x * c + command_mps2.y * s) * p.surge_inertia_kg()
}

/// How fast the speed floor restores the water speed, 1/s.
const SPEED_FLOOR_GAIN_PER_S: f64 = 1.0;

/// The least surge force that keeps a vehicle at `water_speed_mps` from falling below
/// `min_mps` through the water, N: the thrust that holds u_min plus `m11 (u_min - U) / 1 s`. A
/// rudder's authority goes with U^2, so a vehicle the formation asks to stop (its slot behind
/// it) would lose its steering and never turn round; with the floor it turns at speed.
pub fn speed_floor_n(p: &VehicleParams, min_mps: f64, water_speed_mps: f64) -> f64 {
    crate::model::report::thrust_to_hold_n(p, min_mps)
        + p.surge_inertia_kg() * SPEED_FLOOR_GAIN_PER_S * (min_mps - water_speed_mps)
}

/// Clamps `x` to `[-limit, limit]`; reports whether it clamped.
fn saturate(x: f64, limit: Option<f64>) -> (f64, bool) {
    match limit {
        Some(l) if x.abs() > l => (l.copysign(x), true),
        _ => (x, false),
    }
}

/// Clamps `x` to `[lo, hi]`; reports whether it clamped.
fn saturate_range(x: f64, (lo, hi): (f64, f64)) -> (f64, bool) {
    if x > hi {
        (hi, true)
    } else if x < lo {
        (lo, true)
    } else {
        (x, false)
    }
}

/// The yaw moment of the heading law for heading error `e` (wrapped) and the desired heading's
/// rate and acceleration, N m, before saturation ([`HeadingCompensation`]).
pub fn heading_law_nm(
    cfg: &OrientationConfig,
    p: &VehicleParams,
    x: &VehicleState,
    heading_error_rad: f64,
    psi_d_dot: f64,
    psi_d_ddot: f64,
) -> f64 {
    let k = cfg.heading;
    match cfg.compensation {
        HeadingCompensation::None | HeadingCompensation::Munk => {
            // Eq. (50); the Munk moment (ERRATA item 13) cancels the -(X_udot - Y_vdot) u v
            // term of eq. (10) (zero for ODIN).
            let law = p.i_z_kg_m2
                * (psi_d_ddot
                    - p.n_r_kg_m2_per_s / p.i_z_kg_m2 * psi_d_dot
                    - k.k1_per_s2 * heading_error_rad
                    - k.k2_per_s * (x.r_radps - psi_d_dot));
            if cfg.compensation == HeadingCompensation::Munk {
                law + p.munk_coefficient_kg() * x.u_mps * x.v_mps
            } else {
                law
            }
        }
        HeadingCompensation::Model => {
            // The moment that makes r_dot = alpha, the model's sway-yaw rows solved.
            let alpha =
                psi_d_ddot - k.k1_per_s2 * heading_error_rad - k.k2_per_s * (x.r_radps - psi_d_dot);
            crate::model::yaw_moment_for_nm(p, x.u_mps, x.v_mps, x.r_radps, alpha)
        }
    }
}

/// One orientation step at the vehicle: from the commanded acceleration and the vehicle's
/// state at time t, the inputs held over [t, t + dt), clamped to the thrust range and to the
/// yaw authority at the vehicle's speed through the water `water_speed_mps` (what its speed
/// log reads; the plant applies the same limits, [`crate::model::actuator_forces`]).
pub fn step(
    cfg: &OrientationConfig,
    p: &VehicleParams,
    st: &mut OrientationState,
    x: &VehicleState,
    water_speed_mps: f64,
    command_mps2: Vector2<f64>,
) -> OrientationOutput {
    // Eq. (48) as corrected: psi_d = atan2(u2, u1), unwrapped next to the previous value (or
    // next to the vehicle's heading at the first step), held when |u| is ~0.
    let previous = match (st.observer, st.reference) {
        (Some(o), _) => o.last_psi_d_rad,
        (None, Some(r)) => r.target_rad,
        (None, None) => x.psi_rad,
    };
    let psi_d_rad = if command_mps2.norm() > cfg.command_deadband_mps2 {
        previous + wrap_angle_rad(command_mps2.y.atan2(command_mps2.x) - previous)
    } else {
        previous
    };
    let (psi_d_rad, psi_d_dot, psi_d_ddot) = match cfg.reference {
        None => {
            let obs = match st.observer {
                None => ObserverState::new(psi_d_rad),
                Some(o) => o.update(&cfg.observer, psi_d_rad),
            };
            st.observer = Some(obs);
            (psi_d_rad, obs.psi_d_dot_radps, obs.psi_d_ddot_radps2)
        }
        Some(reference) => {
            let r0 = st.reference.unwrap_or(ReferenceState {
                target_rad: x.psi_rad,
                psi_rad: x.psi_rad,
                rate_radps: x
                    .r_radps
                    .clamp(-reference.rate_limit_radps, reference.rate_limit_radps),
            });
            let (next, accel) = reference.step(
                r0,
                psi_d_rad,
                cfg.observer.dt_s,
                st.yaw_saturated.then_some(x.psi_rad),
            );
            st.reference = Some(next);
            (next.psi_rad, next.rate_radps, accel)
        }
    };

    let heading_error = wrap_angle_rad(x.psi_rad - psi_d_rad);
    let yaw_moment = heading_law_nm(cfg, p, x, heading_error, psi_d_dot, psi_d_ddot);
    let surge = projection_surge_force_n(p, x.psi_rad, command_mps2);
    let surge = match cfg.min_water_speed_mps {
        Some(min_mps) => surge.max(speed_floor_n(p, min_mps, water_speed_mps)),
        None => surge,
    };
    let (surge_force_n, surge_saturated) = saturate_range(surge, p.surge_force_range_n());
    let (yaw_moment_nm, yaw_saturated) =
        saturate(yaw_moment, p.yaw_moment_limit_nm(water_speed_mps));
    st.yaw_saturated = yaw_saturated;
    OrientationOutput {
        inputs: Inputs {
            surge_force_n,
            yaw_moment_nm,
        },
        psi_d_rad,
        psi_d_dot_radps: psi_d_dot,
        psi_d_ddot_radps2: psi_d_ddot,
        surge_saturated,
        yaw_saturated,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn run_observer(signal: impl Fn(f64) -> f64, t_end: f64) -> (ObserverState, f64) {
        let g = ObserverGains::from_poles([-10.0, -10.0], 0.01);
        let mut o = ObserverState::new(signal(0.0));
        let steps = (t_end / 0.01).round() as usize;
        for k in 1..=steps {
            o = o.update(&g, signal(k as f64 * 0.01));
        }
        (o, steps as f64 * 0.01)
    }

    #[test]
    fn observer_gains_place_the_discrete_poles() {
        let h = 0.01;
        let g = ObserverGains::from_poles([-10.0, -20.0], h);
        // Eigenvalues of A22 - L A12.
        let m = nalgebra::Matrix2::new(
            1.0 - g.l1 * h,
            h - g.l1 * h * h / 2.0,
            -g.l2 * h,
            1.0 - g.l2 * h * h / 2.0,
        );
        let mut ev: Vec<f64> = m.complex_eigenvalues().iter().map(|c| c.re).collect();
        ev.sort_by(f64::total_cmp);
        assert_relative_eq!(ev[0], (-20.0f64 * h).exp(), epsilon = 1e-9);
        assert_relative_eq!(ev[1], (-10.0f64 * h).exp(), epsilon = 1e-9);
    }

    #[test]
    fn observer_tracks_a_ramp_exactly() {
        let (o, _) = run_observer(|t| 0.3 + 0.7 * t, 5.0);
        assert_relative_eq!(o.psi_d_dot_radps, 0.7, epsilon = 1e-9);
        assert_relative_eq!(o.psi_d_ddot_radps2, 0.0, epsilon = 1e-7);
    }

    #[test]
    fn observer_tracks_a_sine_without_bias() {
        // A slow sine: the triple-integrator model is only approximate (nonzero jerk), but the
        // rate estimate must not be scaled (the ZOH-continuous design is biased by ~10 %).
        let w: f64 = 0.5;
        let mut worst: f64 = 0.0;
        let mut t_end = 20.0;
        while t_end < 32.0 {
            let (o, t) = run_observer(|t| (w * t).sin(), t_end);
            let truth = w * (w * t).cos();
            worst = worst.max((o.psi_d_dot_radps - truth).abs() / w);
            t_end += 1.3;
        }
        assert!(worst < 0.01, "relative rate error {worst}");
    }

    #[test]
    fn surge_projection_equals_eq_47_when_heading_converged() {
        let p = VehicleParams::odin();
        let u = Vector2::new(0.3f64, 0.4);
        let psi_d = u.y.atan2(u.x);
        let tau = projection_surge_force_n(&p, psi_d, u);
        // Eq. (47): tau = u1 / (a cos psi_d) = u2 / (a sin psi_d).
        assert_relative_eq!(
            tau,
            u.x * p.surge_inertia_kg() / psi_d.cos(),
            epsilon = 1e-9
        );
        assert_relative_eq!(
            tau,
            u.y * p.surge_inertia_kg() / psi_d.sin(),
            epsilon = 1e-9
        );
        // Off by more than 90 degrees the projection reverses thrust.
        assert!(projection_surge_force_n(&p, psi_d + 2.0, u) < 0.0);
    }

    #[test]
    fn desired_heading_is_held_when_the_command_vanishes() {
        let cfg = OrientationConfig {
            heading: HeadingGains::default(),
            observer: ObserverGains::from_poles([-10.0, -10.0], 0.01),
            command_deadband_mps2: 1e-9,
            compensation: HeadingCompensation::Munk,
            reference: None,
            min_water_speed_mps: None,
            safe_inputs: SafeInputs::HoldHeading,
        };
        let p = VehicleParams::odin();
        let x = VehicleState {
            psi_rad: 0.2,
            ..Default::default()
        };
        let mut st = OrientationState::default();
        let a = step(
            &cfg,
            &p,
            &mut st,
            &x,
            x.u_mps.hypot(x.v_mps),
            Vector2::new(0.0, 1.0),
        );
        assert_relative_eq!(a.psi_d_rad, std::f64::consts::FRAC_PI_2);
        let b = step(
            &cfg,
            &p,
            &mut st,
            &x,
            x.u_mps.hypot(x.v_mps),
            Vector2::zeros(),
        );
        assert_relative_eq!(b.psi_d_rad, std::f64::consts::FRAC_PI_2);
        assert_eq!(b.inputs.surge_force_n, 0.0);
    }

    proptest! {
        #[test]
        fn heading_error_wraps_across_pi(psi in -50.0..50.0f64, d in -3.1..3.1f64) {
            // A command at psi + d, with the vehicle having turned any number of times:
            // the wrapped error is exactly -d, never off by 2 pi.
            let cfg = OrientationConfig {
                heading: HeadingGains { k1_per_s2: 1.0, k2_per_s: 0.0 },
                observer: ObserverGains::from_poles([-10.0, -10.0], 0.01),
                command_deadband_mps2: 1e-9,
                compensation: HeadingCompensation::Munk,
                reference: None,
                min_water_speed_mps: None,
                safe_inputs: SafeInputs::HoldHeading,
            };
            let mut p = VehicleParams::odin();
            p.i_z_kg_m2 = 1.0;
            let x = VehicleState { psi_rad: psi, ..Default::default() };
            let mut st = OrientationState::default();
            let out = step(&cfg, &p, &mut st, &x, x.u_mps.hypot(x.v_mps), Vector2::new((psi + d).cos(), (psi + d).sin()));
            prop_assert!((out.inputs.yaw_moment_nm - d).abs() < 1e-9, "tau {} d {}", out.inputs.yaw_moment_nm, d);
            prop_assert!((wrap_angle_rad(out.psi_d_rad - psi) - d).abs() < 1e-9);
            let w = wrap_angle_rad(psi);
            prop_assert!(w > -PI && w <= PI);
        }
    }

    fn torpedo_config(reference: Option<HeadingReference>) -> OrientationConfig {
        OrientationConfig {
            heading: HeadingGains {
                k1_per_s2: 9.0,
                k2_per_s: 6.0,
            },
            observer: ObserverGains::from_poles([-10.0, -10.0], 0.01),
            command_deadband_mps2: 1e-9,
            compensation: HeadingCompensation::Model,
            reference,
            min_water_speed_mps: None,
            safe_inputs: SafeInputs::HoldHeading,
        }
    }

    const REFERENCE: HeadingReference = HeadingReference {
        rate_limit_radps: 0.1,
        accel_limit_radps2: 0.05,
        bandwidth_radps: 4.0,
    };

    /// Drives a REMUS 100 whose commanded vector swings through (near) zero to the opposite
    /// direction, as at a formation's start; returns the peaks of |psi_d_ddot|, |r|, |tau_psi|.
    /// Its yaw is unlimited (a pure moment): the peaks are the laws', not the rudder's.
    fn reversal_peaks(reference: Option<HeadingReference>) -> (f64, f64, f64) {
        let cfg = torpedo_config(reference);
        let p = VehicleParams {
            rudder: None,
            ..VehicleParams::remus100()
        };
        let mut x = VehicleState {
            u_mps: 1.5,
            ..Default::default()
        };
        let mut st = OrientationState::default();
        let (mut acc, mut rate, mut tau) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..3000 {
            let t = k as f64 * 0.01;
            // (0.2, 0.001) -> (-0.2, 0.001) over 2 s around t = 5 s: psi_d = atan2 jumps ~pi.
            let u1 = 0.2 * (1.0 - 2.0 * ((t - 4.0) / 2.0).clamp(0.0, 1.0));
            let out = step(
                &cfg,
                &p,
                &mut st,
                &x,
                x.u_mps.hypot(x.v_mps),
                Vector2::new(u1, 0.001),
            );
            acc = acc.max(out.psi_d_ddot_radps2.abs());
            rate = rate.max(x.r_radps.abs());
            tau = tau.max(out.inputs.yaw_moment_nm.abs());
            x = crate::model::step(&p, &x, &out.inputs, 0.01);
        }
        (acc, rate, tau)
    }

    #[test]
    fn the_reference_model_turns_a_pi_jump_of_psi_d_into_a_bounded_turn() {
        let (acc_obs, rate_obs, tau_obs) = reversal_peaks(None);
        let (acc_ref, rate_ref, tau_ref) = reversal_peaks(Some(REFERENCE));
        // The observer differentiates the jump; the reference model never exceeds its limits.
        assert!(acc_ref <= REFERENCE.accel_limit_radps2 + 1e-9, "{acc_ref}");
        assert!(rate_ref <= 1.2 * REFERENCE.rate_limit_radps, "{rate_ref}");
        assert!(
            acc_obs > 100.0 * acc_ref,
            "observer {acc_obs} vs reference {acc_ref}"
        );
        assert!(
            tau_obs > 10.0 * tau_ref,
            "observer {tau_obs} N m vs reference {tau_ref} N m"
        );
        assert!(
            rate_obs > 5.0 * rate_ref,
            "observer {rate_obs} vs reference {rate_ref}"
        );
    }

    #[test]
    fn the_reference_models_outputs_are_derivatives_of_one_another() {
        let mut st = ReferenceState::default();
        let h = 0.01;
        // 40 s each way: 3 rad at the 0.1 rad/s limit take 30 s.
        for k in 0..8000 {
            let target = if k < 4000 { 2.0 } else { -1.0 };
            let (next, accel) = REFERENCE.step(st, target, h, None);
            // psi advances by the trapezoid of the rate, the rate by h * accel.
            assert!((next.rate_radps - st.rate_radps - h * accel).abs() < 1e-12);
            let trapezoid = 0.5 * h * (st.rate_radps + next.rate_radps);
            assert!((next.psi_rad - st.psi_rad - trapezoid).abs() < 1e-12);
            assert!(accel.abs() <= REFERENCE.accel_limit_radps2 + 1e-12);
            assert!(next.rate_radps.abs() <= REFERENCE.rate_limit_radps + 1e-12);
            st = next;
        }
        // And it settles on the target.
        assert!((st.psi_rad + 1.0).abs() < 1e-3, "{}", st.psi_rad);
    }

    #[test]
    fn with_the_yaw_moment_saturated_the_reference_waits_for_the_vehicle() {
        // Anti-windup: with a fin-limited yaw (no authority at 0.2 m/s) a 90 degree turn cannot
        // be followed; the reference must not run off ahead of the heading.
        let run = |anti_windup: bool| {
            let cfg = torpedo_config(Some(HeadingReference {
                rate_limit_radps: 0.5,
                accel_limit_radps2: 0.5,
                bandwidth_radps: 4.0,
            }));
            let p = VehicleParams::remus100();
            let mut x = VehicleState {
                u_mps: 0.2,
                ..Default::default()
            };
            let mut st = OrientationState::default();
            let mut lead = 0.0f64;
            let mut saturated = 0;
            for _ in 0..1000 {
                if !anti_windup {
                    st.yaw_saturated = false;
                }
                let out = step(
                    &cfg,
                    &p,
                    &mut st,
                    &x,
                    x.u_mps.hypot(x.v_mps),
                    Vector2::new(0.0, 0.05),
                );
                saturated += usize::from(out.yaw_saturated);
                lead = lead.max(wrap_angle_rad(out.psi_d_rad - x.psi_rad).abs());
                x = crate::model::step(&p, &x, &out.inputs, 0.01);
            }
            (lead, saturated)
        };
        let (lead_with, saturated) = run(true);
        let (lead_without, _) = run(false);
        assert!(
            saturated > 100,
            "the test must saturate ({saturated} steps)"
        );
        assert!(
            lead_with < 0.5 * lead_without,
            "lead {lead_with} rad with anti-windup, {lead_without} rad without"
        );
    }

    proptest! {
        #[test]
        fn the_model_heading_law_gives_exactly_the_desired_yaw_acceleration(
            u in -2.5..2.5f64, v in -1.0..1.0f64, r in -1.0..1.0f64,
            e in -3.0..3.0f64, rd in -0.5..0.5f64, add in -0.5..0.5f64,
        ) {
            let cfg = torpedo_config(None);
            // Prestero's coupled table (m23 != 0) with a rudder strong enough never to
            // saturate here, so the rudder's sway force enters the yaw row through m23.
            let p = VehicleParams {
                rudder: Some(crate::model::Rudder { x_m: -0.8, lift_kg_per_m: 1e6, max_angle_rad: 0.26 }),
                ..crate::model::prestero_table()
            };
            let x = VehicleState { u_mps: u, v_mps: v, r_radps: r, ..Default::default() };
            prop_assume!(u.hypot(v) > 0.1);
            let tau = heading_law_nm(&cfg, &p, &x, e, rd, add);
            let d = crate::model::state_derivative(&p, &x.to_array(),
                &Inputs { surge_force_n: 0.0, yaw_moment_nm: tau });
            let want = add - 9.0 * e - 6.0 * (r - rd);
            prop_assert!((d[5] - want).abs() < 1e-9 * (1.0 + want.abs()), "r_dot {} want {}", d[5], want);
        }
    }
}
