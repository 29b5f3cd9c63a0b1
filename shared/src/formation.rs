//! The coordinator step: Jacobi transform of the fleet's positions and velocities, shape
//! control (43), center tracking (44), and `U = Phi^-1 F` (Section IV.C), giving each vehicle
//! its commanded acceleration `u_i = (u_i1, u_i2)` (eq. 45).
//!
//! For ODIN-like vehicles (X_udot = Y_vdot, X_u = Y_v) the translational dynamics are
//! `p_ddot_i = a X_u p_dot_i + u_i` (eq. 30), so in Jacobi coordinates every shape vector and
//! the center obey `x_ddot = a X_u x_dot + f` (eq. 33, ERRATA item 9) and the loops decouple.

use crate::jacobi::JacobiTransform;
use crate::trajectory::{CenterReference, Trajectory};
use nalgebra::Vector2;

/// Gains of the shape (43) and center (44) controllers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormationGains {
    /// k_1^p, 1/s^2.
    pub shape_k1_per_s2: f64,
    /// k_2^p, 1/s.
    pub shape_k2_per_s: f64,
    /// k_1^q, 1/s^2.
    pub center_k1_per_s2: f64,
    /// k_2^q, 1/s.
    pub center_k2_per_s: f64,
}

impl Default for FormationGains {
    /// ERRATA item 20: poles -0.39 and -0.65 for ODIN.
    fn default() -> Self {
        Self {
            shape_k1_per_s2: 0.25,
            shape_k2_per_s: 0.5,
            center_k1_per_s2: 0.25,
            center_k2_per_s: 0.5,
        }
    }
}

/// Everything the coordinator needs: transform, desired shape, gains, drag rate and path.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationController {
    /// The Jacobi transform Phi (N x N).
    pub jacobi: JacobiTransform,
    /// Desired constant Jacobi vectors rho_id, m (N-1 of them).
    pub rho_d_m: Vec<Vector2<f64>>,
    /// Controller gains.
    pub gains: FormationGains,
    /// a X_u of eq. (44), 1/s: the fleet's surge drag rate used in the center feed-forward.
    pub drag_rate_per_s: f64,
    /// The desired center path q_cd(t).
    pub trajectory: Trajectory,
}

/// What one coordinator step produces.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationStep {
    /// Commanded accelerations u_i = (u_i1, u_i2), m/s^2, one per vehicle in Phi's column order.
    pub commands_mps2: Vec<Vector2<f64>>,
    /// The formation center q_c, m.
    pub center_m: Vector2<f64>,
    /// The desired center and its derivatives at this time.
    pub reference: CenterReference,
    /// rho_i - rho_id per shape vector, m.
    pub rho_error_m: Vec<Vector2<f64>>,
    /// sum_i |rho_i - rho_id|, m.
    pub shape_error_m: f64,
    /// |q_c - q_cd|, m.
    pub center_error_m: f64,
}

impl FormationController {
    /// One coordinator step at time `t_s` from world positions p_i and velocities p_dot_i.
    ///
    /// ```
    /// use approx::assert_relative_eq;
    /// use nalgebra::Vector2;
    /// use shoal_shared::{formation::*, jacobi::JacobiTransform, trajectory::Trajectory};
    /// let c = FormationController {
    ///     jacobi: JacobiTransform::paper3().unwrap(),
    ///     rho_d_m: vec![Vector2::new(0.0, 10.0), Vector2::new(30.0, 0.0)],
    ///     gains: FormationGains::default(),
    ///     drag_rate_per_s: -100.0 / 187.5,
    ///     trajectory: Trajectory::Line { start_m: [0.0, 0.0], velocity_mps: [1.0, 0.0] },
    /// };
    /// // Vehicles exactly in their slots, moving with the path: only the drag feed-forward
    /// // -a X_u q_cd_dot of eq. (44) remains, the same for every vehicle.
    /// let slots = c.jacobi.slots_from_shape(&c.rho_d_m);
    /// let v = vec![Vector2::new(1.0, 0.0); 3];
    /// let out = c.step(0.0, &slots, &v);
    /// assert_relative_eq!(out.shape_error_m, 0.0, epsilon = 1e-12);
    /// for u in &out.commands_mps2 {
    ///     assert_relative_eq!(u.x, 100.0 / 187.5, epsilon = 1e-12);
    /// }
    /// ```
    pub fn step(
        &self,
        t_s: f64,
        positions_m: &[Vector2<f64>],
        velocities_mps: &[Vector2<f64>],
    ) -> FormationStep {
        let (rho, center) = self.jacobi.forward(positions_m);
        let (rho_dot, center_dot) = self.jacobi.forward(velocities_mps);
        let g = self.gains;
        let mut rho_error_m = Vec::with_capacity(rho.len());
        let mut shape_error_m = 0.0;
        // Eq. (43), constant desired shape: f_i = -k1 (rho_i - rho_id) - k2 rho_dot_i.
        // (For a moving shape the feed-forward rho_ddot_id - a X_u rho_dot_id of eq. (39)
        // would be added; rho_d is constant here.)
        let f_shape: Vec<Vector2<f64>> = rho
            .iter()
            .zip(&rho_dot)
            .zip(&self.rho_d_m)
            .map(|((r, rd), r_d)| {
                let e = r - r_d;
                shape_error_m += e.norm();
                rho_error_m.push(e);
                -g.shape_k1_per_s2 * e - g.shape_k2_per_s * rd
            })
            .collect();
        // Eq. (44): f_c = q_cd_ddot - a X_u q_cd_dot - k1 (q_c - q_cd) - k2 (q_c_dot - q_cd_dot).
        let reference = self.trajectory.at(t_s);
        let f_center = reference.acceleration_mps2
            - self.drag_rate_per_s * reference.velocity_mps
            - g.center_k1_per_s2 * (center - reference.position_m)
            - g.center_k2_per_s * (center_dot - reference.velocity_mps);
        // U = Phi^-1 F.
        let commands_mps2 = self.jacobi.inverse(&f_shape, f_center);
        FormationStep {
            commands_mps2,
            center_m: center,
            reference,
            rho_error_m,
            shape_error_m,
            center_error_m: (center - reference.position_m).norm(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With ideal particles p_ddot = a X_u p_dot + u (eq. 30), the closed loop is linear and
    /// stable: shape and center errors must vanish for any transform.
    #[test]
    fn ideal_particles_converge_to_shape_and_path() {
        let drag = -100.0 / 187.5;
        let jacobi = JacobiTransform::helmert(5).unwrap();
        let rho_d_m = (0..4).map(|k| Vector2::new(5.0 * k as f64, -3.0)).collect();
        let c = FormationController {
            jacobi,
            rho_d_m,
            gains: FormationGains::default(),
            drag_rate_per_s: drag,
            trajectory: Trajectory::Sinusoid {
                speed_mps: 1.0,
                amplitude_m: 10.0,
                angular_frequency_radps: 0.1,
                phase_rad: 0.0,
                offset_m: [0.0, 0.0],
            },
        };
        let mut p: Vec<Vector2<f64>> = (0..5)
            .map(|i| Vector2::new(i as f64 * 7.0, (i * i) as f64))
            .collect();
        let mut v = vec![Vector2::zeros(); 5];
        let dt = 0.01;
        let mut last = None;
        for k in 0..10_000 {
            let out = c.step(k as f64 * dt, &p, &v);
            for i in 0..5 {
                let a = drag * v[i] + out.commands_mps2[i];
                p[i] += dt * v[i];
                v[i] += dt * a;
            }
            last = Some(out);
        }
        let out = last.unwrap();
        assert!(
            out.shape_error_m < 1e-6,
            "shape error {}",
            out.shape_error_m
        );
        assert!(
            out.center_error_m < 0.05,
            "center error {}",
            out.center_error_m
        );
    }
}
