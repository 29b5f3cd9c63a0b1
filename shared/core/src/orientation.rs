//! The vehicle's own orientation loop (Section IV.C-D): desired heading and surge force from the
//! commanded acceleration (eq. 45-48 as corrected in ERRATA items 11-12), the reduced-order
//! Luenberger observer for the desired heading's derivatives (eq. 51-52, exact discrete-time
//! design), and the heading controller (eq. 50 with the Munk term of ERRATA item 13).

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

/// Parameters of the orientation loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationConfig {
    /// Heading controller gains.
    pub heading: HeadingGains,
    /// Observer gains (carry the step h).
    pub observer: ObserverGains,
    /// Below this |u_i|, m/s^2, psi_d is undefined and the previous value is held (ERRATA 12).
    pub command_deadband_mps2: f64,
}

/// The orientation loop's explicit state between steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OrientationState {
    /// `None` before the first command.
    pub observer: Option<ObserverState>,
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

/// Clamps `x` to `[-limit, limit]`; reports whether it clamped.
fn saturate(x: f64, limit: Option<f64>) -> (f64, bool) {
    match limit {
        Some(l) if x.abs() > l => (l.copysign(x), true),
        _ => (x, false),
    }
}

/// One orientation step at the vehicle: from the commanded acceleration and the vehicle's
/// state at time t, the inputs held over [t, t + dt).
pub fn step(
    cfg: &OrientationConfig,
    p: &VehicleParams,
    st: &mut OrientationState,
    x: &VehicleState,
    command_mps2: Vector2<f64>,
) -> OrientationOutput {
    // Eq. (48) as corrected: psi_d = atan2(u2, u1), unwrapped next to the previous value (or
    // next to the vehicle's heading at the first step), held when |u| is ~0.
    let reference = st.observer.map_or(x.psi_rad, |o| o.last_psi_d_rad);
    let psi_d_rad = if command_mps2.norm() > cfg.command_deadband_mps2 {
        reference + wrap_angle_rad(command_mps2.y.atan2(command_mps2.x) - reference)
    } else {
        reference
    };
    let obs = match st.observer {
        None => ObserverState::new(psi_d_rad),
        Some(o) => o.update(&cfg.observer, psi_d_rad),
    };
    st.observer = Some(obs);
    let (psi_d_dot, psi_d_ddot) = (obs.psi_d_dot_radps, obs.psi_d_ddot_radps2);

    // Eq. (50), heading error wrapped into (-pi, pi], plus the Munk moment (ERRATA item 13)
    // that cancels the -(X_udot - Y_vdot) u v term of eq. (10) (zero for ODIN).
    let k = cfg.heading;
    let heading_error = wrap_angle_rad(x.psi_rad - psi_d_rad);
    let yaw_moment = p.i_z_kg_m2
        * (psi_d_ddot
            - p.n_r_kg_m2_per_s / p.i_z_kg_m2 * psi_d_dot
            - k.k1_per_s2 * heading_error
            - k.k2_per_s * (x.r_radps - psi_d_dot))
        + (p.x_udot_kg - p.y_vdot_kg) * x.u_mps * x.v_mps;
    let surge = projection_surge_force_n(p, x.psi_rad, command_mps2);
    let (surge_force_n, surge_saturated) = saturate(surge, p.max_surge_force_n);
    let (yaw_moment_nm, yaw_saturated) = saturate(yaw_moment, p.max_yaw_moment_nm);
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
        };
        let p = VehicleParams::odin();
        let x = VehicleState {
            psi_rad: 0.2,
            ..Default::default()
        };
        let mut st = OrientationState::default();
        let a = step(&cfg, &p, &mut st, &x, Vector2::new(0.0, 1.0));
        assert_relative_eq!(a.psi_d_rad, std::f64::consts::FRAC_PI_2);
        let b = step(&cfg, &p, &mut st, &x, Vector2::zeros());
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
            };
            let mut p = VehicleParams::odin();
            p.i_z_kg_m2 = 1.0;
            let x = VehicleState { psi_rad: psi, ..Default::default() };
            let mut st = OrientationState::default();
            let out = step(&cfg, &p, &mut st, &x, Vector2::new((psi + d).cos(), (psi + d).sin()));
            prop_assert!((out.inputs.yaw_moment_nm - d).abs() < 1e-9, "tau {} d {}", out.inputs.yaw_moment_nm, d);
            prop_assert!((wrap_angle_rad(out.psi_d_rad - psi) - d).abs() < 1e-9);
            let w = wrap_angle_rad(psi);
            prop_assert!(w > -PI && w <= PI);
        }
    }
}
