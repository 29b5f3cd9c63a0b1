//! Fixed-step classic Runge-Kutta (RK4) for time-invariant vector fields, inputs held over the
//! step (zero-order hold), as the vehicle process applies them.

/// One RK4 step of `x_dot = f(x)` over `dt`.
///
/// ```
/// use approx::assert_relative_eq;
/// // x_dot = -x from x = 1 over 0.1 s: exact value exp(-0.1).
/// let x = shoal_core::integrator::rk4_step(|x: &[f64; 1]| [-x[0]], &[1.0], 0.1);
/// assert_relative_eq!(x[0], (-0.1f64).exp(), epsilon = 1e-7);
/// ```
pub fn rk4_step<const N: usize>(
    f: impl Fn(&[f64; N]) -> [f64; N],
    x: &[f64; N],
    dt: f64,
) -> [f64; N] {
    let axpy = |a: &[f64; N], k: &[f64; N], h: f64| -> [f64; N] {
        let mut out = *a;
        for (o, ki) in out.iter_mut().zip(k) {
            *o += h * ki;
        }
        out
    };
    let k1 = f(x);
    let k2 = f(&axpy(x, &k1, 0.5 * dt));
    let k3 = f(&axpy(x, &k2, 0.5 * dt));
    let k4 = f(&axpy(x, &k3, dt));
    let mut out = *x;
    for i in 0..N {
        out[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Inputs, VehicleParams, VehicleState};

    /// Integrates the full nonlinear vehicle to `t_end` with step `dt`.
    fn run(dt: f64, t_end: f64) -> [f64; 6] {
        let p = VehicleParams::odin();
        let inputs = Inputs {
            surge_force_n: 80.0,
            yaw_moment_nm: 1.5,
        };
        let mut x = VehicleState {
            x_m: 0.0,
            y_m: 0.0,
            psi_rad: 0.3,
            u_mps: 1.0,
            v_mps: 0.5,
            r_radps: 0.1,
        }
        .to_array();
        let steps = (t_end / dt).round() as usize;
        for _ in 0..steps {
            x = rk4_step(|x| crate::model::state_derivative(&p, x, &inputs), &x, dt);
        }
        x
    }

    #[test]
    fn rk4_error_falls_about_16x_when_dt_halves() {
        let reference = run(0.000_625, 10.0);
        let err = |dt: f64| {
            let x = run(dt, 10.0);
            x.iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        let (e1, e2) = (err(0.04), err(0.02));
        let ratio = e1 / e2;
        assert!(
            (12.0..20.0).contains(&ratio),
            "error ratio {ratio} (e(0.04) = {e1}, e(0.02) = {e2})"
        );
    }
}
