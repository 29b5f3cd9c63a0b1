//! The coordinator step: Jacobi transform of the fleet's positions and velocities, shape
//! control (43), center tracking (44), and `U = Phi^-1 F` (Section IV.C), giving each vehicle
//! its commanded acceleration `u_i = (u_i1, u_i2)` (eq. 45).
//!
//! For ODIN-like vehicles (X_udot = Y_vdot, X_u = Y_v) the translational dynamics are
//! `p_ddot_i = a X_u p_dot_i + u_i` (eq. 30), so in Jacobi coordinates every shape vector and
//! the center obey `x_ddot = a X_u x_dot + f` (eq. 33, ERRATA item 9) and the loops decouple.
//! Any other vehicle (a torpedo: m11 != m22, quadratic drag) has `p_ddot_i = G_i p_dot_i + u_i`
//! with G_i depending on its heading and turn rate (eq. 15-17), and a fleet of unequal
//! vehicles has a non-diagonal `A = Phi G Phi^-1` (eq. 24): shape and center are coupled.
//! [`FormationController::compensate`] removes that coupling.

use crate::jacobi::JacobiTransform;
use crate::model::{VehicleParams, VehicleState};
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
    /// Integral gain of the center loop, 1/s^3: f_c gains `-k_i integral (q_c - q_cd) dt`
    /// ([`FormationController::integrate_center`]), which removes the steady offset a current
    /// pushes the formation to. 0: the paper's loop.
    pub center_ki_per_s3: f64,
    /// Integral gain of the shape loop, 1/s^3: each f_i of eq. (43) gains `-k_i integral
    /// (rho_i - rho_id) dt` ([`FormationController::integrate_shape`]), which removes the steady
    /// shape error of vehicles in different water (a shear). 0: the paper's loop.
    pub shape_ki_per_s3: f64,
}

impl Default for FormationGains {
    /// ERRATA item 20: poles -0.39 and -0.65 for ODIN.
    fn default() -> Self {
        Self {
            shape_k1_per_s2: 0.25,
            shape_k2_per_s: 0.5,
            center_k1_per_s2: 0.25,
            center_k2_per_s: 0.5,
            center_ki_per_s3: 0.0,
            shape_ki_per_s3: 0.0,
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
    /// Added to q_cd(t): non-zero when only some vehicles fly (see [`FormationController::for_survivors`]).
    pub center_offset_m: Vector2<f64>,
    /// The models of the vehicles, in Phi's column order, whose coupling
    /// [`FormationController::compensate`] cancels; empty: no compensation (the paper's).
    pub coupling: Vec<VehicleParams>,
}

impl FormationController {
    /// The controller for a subset of the fleet under the `keep-slots` policy.
    ///
    /// Each vehicle i has a slot d_i, its desired position relative to the full formation's
    /// center (`slots_m`, from `Phi^-1 [rho_d; 0]`). When only the vehicles S = `survivors`
    /// (indices into `slots_m`, ascending) fly, they keep their slots: vehicle i must reach
    /// q_cd(t) + d_i. For m = |S| >= 2 that is a formation of its own:
    /// - transform: the Helmert rows for m (orthonormal, valid for any m, ERRATA item 17)
    ///   completed by the centroid row;
    /// - desired shape: rho_d^S = Phi_S [d_i for i in S] (only differences of slots enter, so
    ///   the survivors' pairwise distances converge to their slots' pairwise distances);
    /// - desired center: q_cd^S(t) = q_cd(t) + c_S with c_S = mean of d_i over S, the
    ///   centroid of the surviving slots, so that q_c^S + Phi_S^-1 [rho_d^S; 0] = q_cd + d_i
    ///   for every survivor.
    ///
    /// For m = 1 the transform is trivial and the survivor tracks q_cd(t) + d_i alone. The
    /// gains and the drag feed-forward are unchanged: the decoupled loops of eq. (33) do not
    /// depend on N. With S = everyone, rho_d^S and c_S reproduce the original formation up to
    /// the change of transform.
    pub fn for_survivors(
        &self,
        slots_m: &[Vector2<f64>],
        survivors: &[usize],
    ) -> Result<Self, crate::jacobi::JacobiError> {
        let m = survivors.len();
        let kept: Vec<Vector2<f64>> = survivors.iter().map(|&i| slots_m[i]).collect();
        let jacobi = match m {
            0 => return Err(crate::jacobi::JacobiError::TooFewVehicles { n: 0 }),
            1 => JacobiTransform::single(),
            _ => JacobiTransform::helmert(m)?,
        };
        let center_offset_m = kept.iter().sum::<Vector2<f64>>() / m as f64;
        let rho_d_m = jacobi.shape_from_slots(&kept);
        let coupling = if self.coupling.is_empty() {
            Vec::new()
        } else {
            survivors
                .iter()
                .filter_map(|&i| self.coupling.get(i).copied())
                .collect()
        };
        Ok(Self {
            jacobi,
            rho_d_m,
            gains: self.gains,
            drag_rate_per_s: self.drag_rate_per_s,
            trajectory: self.trajectory.clone(),
            center_offset_m,
            coupling,
        })
    }

    /// What the coordinator does to the commands of [`FormationController::step`] before it
    /// sends them, in this order, the same in every mode: the center loop's integral action
    /// (`integral_m_s` accumulates `center_error_m` over `period_s` first) and the coupling
    /// compensation on the vehicles' `states` (as the coordinator sees them). Each does
    /// nothing when it is off. `particle_mps2` gets the commands between the two: what each
    /// vehicle is meant to realise as the particle of eq. (30) (what a prediction integrates).
    pub fn correct(
        &self,
        commands_mps2: &mut [Vector2<f64>],
        states: &[VehicleState],
        center_error_m: Vector2<f64>,
        period_s: f64,
        integral_m_s: &mut Vector2<f64>,
        particle_mps2: &mut Vec<Vector2<f64>>,
    ) {
        if self.gains.center_ki_per_s3 != 0.0 {
            *integral_m_s += period_s * center_error_m;
            self.integrate_center(commands_mps2, *integral_m_s);
        }
        particle_mps2.clear();
        particle_mps2.extend_from_slice(commands_mps2);
        self.compensate(commands_mps2, states);
    }

    /// The center loop's integral action: adds `Phi^-1 [0, ..., 0, -k_i integral]` to the
    /// commands, with `integral_m_s` the integral of q_c - q_cd over time (the caller keeps it:
    /// the controller is stateless). With k_i = 0 it does nothing.
    pub fn integrate_center(&self, commands_mps2: &mut [Vector2<f64>], integral_m_s: Vector2<f64>) {
        let ki = self.gains.center_ki_per_s3;
        if ki == 0.0 {
            return;
        }
        let shape = vec![Vector2::zeros(); self.rho_d_m.len()];
        let extra = self.jacobi.inverse(&shape, -ki * integral_m_s);
        for (u, e) in commands_mps2.iter_mut().zip(extra) {
            *u += e;
        }
    }

    /// The shape loop's integral action: adds `Phi^-1 [-k_i integral_1, ..., -k_i
    /// integral_{N-1}, 0]` to the commands, with `integral_m_s[i]` the integral of rho_i -
    /// rho_id over time (the caller keeps it). With k_i = 0 it does nothing.
    pub fn integrate_shape(
        &self,
        commands_mps2: &mut [Vector2<f64>],
        integral_m_s: &[Vector2<f64>],
    ) {
        let ki = self.gains.shape_ki_per_s3;
        if ki == 0.0 || integral_m_s.len() != self.rho_d_m.len() {
            return;
        }
        let shape: Vec<Vector2<f64>> = integral_m_s.iter().map(|i| -ki * i).collect();
        let extra = self.jacobi.inverse(&shape, Vector2::zeros());
        for (u, e) in commands_mps2.iter_mut().zip(extra) {
            *u += e;
        }
    }

    /// Cancels each vehicle's own translational dynamics in its command: `u_i += a p_dot_i -
    /// g_i(x_i)`, with `a` the fleet's drag rate (the `a X_u` of eq. 44) and `g_i` the world
    /// acceleration vehicle i would have with zero surge force and a yaw moment that holds its
    /// turn rate ([`crate::model::drift_acceleration_mps2`], `G(psi_i, r_i) p_dot_i` of eq. 17
    /// for the paper's form). If vehicle i then produced exactly its command, `p_ddot_i = a
    /// p_dot_i + u_i` for every i: the ideal particles of eq. (30), so `A = a I` (eq. 31) and
    /// the shape and center loops of eq. (43)-(44) decouple again, even for a fleet of unequal
    /// vehicles. What this assumes: the coordinator knows every vehicle's model (the scenario's)
    /// and its current state; the vehicle's heading has converged to psi_d, so that its surge
    /// force alone realises the command (the sway direction is unactuated: any lag of the
    /// heading loop is not compensated); and the vehicle's yaw moment is the one that holds its
    /// turn rate (through M's coupling m23 a yaw moment also pushes sideways; the moment the
    /// vehicle actually applies is its own, unknown to the coordinator, and the part of it that
    /// changes r is not compensated). Does nothing when [`FormationController::coupling`] is empty.
    pub fn compensate(&self, commands_mps2: &mut [Vector2<f64>], states: &[VehicleState]) {
        for ((u, p), s) in commands_mps2.iter_mut().zip(&self.coupling).zip(states) {
            *u += self.drag_rate_per_s * s.world_velocity_mps()
                - crate::model::drift_acceleration_mps2(p, s);
        }
    }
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
    /// How old the coordinator's information of each vehicle was, s, by vehicle index (NaN:
    /// none; empty: not logged). Filled by the coordinator, not by [`FormationController::step`].
    pub ages_s: Vec<f64>,
    /// With the law on the vehicles over a link: each vehicle's packets so far, by index
    /// (empty: not logged). Filled by the medium's keeper, not by [`FormationController::step`].
    pub packets: Vec<PacketCounts>,
}

/// One vehicle's packets over an acoustic link, from the start of the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct PacketCounts {
    /// Reports it sent.
    pub sent: u64,
    /// Transmissions that reached it whole.
    pub heard: u64,
    /// Transmissions meant for it (its peers' reports, the relay's broadcasts) that did not:
    /// lost to the loss draw, to half duplex or to another packet heard at the same time.
    pub missed: u64,
}

impl FormationController {
    /// One coordinator step at time `t_s` from world positions p_i and velocities p_dot_i.
    ///
    /// ```
    /// use approx::assert_relative_eq;
    /// use nalgebra::Vector2;
    /// use shoal_core::{formation::*, jacobi::JacobiTransform, trajectory::Trajectory};
    /// let c = FormationController {
    ///     jacobi: JacobiTransform::paper3().unwrap(),
    ///     rho_d_m: vec![Vector2::new(0.0, 10.0), Vector2::new(30.0, 0.0)],
    ///     gains: FormationGains::default(),
    ///     drag_rate_per_s: -100.0 / 187.5,
    ///     trajectory: Trajectory::Line { start_m: [0.0, 0.0], velocity_mps: [1.0, 0.0] },
    ///     center_offset_m: Vector2::zeros(),
    ///     coupling: Vec::new(),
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
        let mut reference = self.trajectory.at(t_s);
        reference.position_m += self.center_offset_m;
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
            ages_s: Vec::new(),
            packets: Vec::new(),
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
            center_offset_m: Vector2::zeros(),
            coupling: Vec::new(),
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

#[cfg(test)]
mod compensation_tests {
    use super::*;

    /// Point vehicles whose heading follows their velocity (v = r = 0), each with its own
    /// model's drift: p_ddot_i = g_i(x_i) + u_i. Returns the last step's errors.
    fn fly_unequal(compensated: bool) -> (f64, f64) {
        let models = [
            VehicleParams::odin(),
            VehicleParams::remus100(),
            VehicleParams::odin(),
            VehicleParams::remus100(),
        ];
        let jacobi = JacobiTransform::helmert(4).unwrap();
        let rho_d_m = vec![
            Vector2::new(10.0, 0.0),
            Vector2::new(0.0, 8.0),
            Vector2::new(-4.0, 4.0),
        ];
        let drag = models
            .iter()
            .map(|p| p.surge_drag_rate_per_s())
            .sum::<f64>()
            / 4.0;
        let c = FormationController {
            jacobi,
            rho_d_m,
            gains: FormationGains::default(),
            drag_rate_per_s: drag,
            trajectory: Trajectory::Line {
                start_m: [0.0, 0.0],
                velocity_mps: [1.5, 0.5],
            },
            center_offset_m: Vector2::zeros(),
            coupling: if compensated {
                models.to_vec()
            } else {
                Vec::new()
            },
        };
        let mut p: Vec<Vector2<f64>> = (0..4)
            .map(|i| Vector2::new(3.0 * i as f64, -(i as f64)))
            .collect();
        let mut v: Vec<Vector2<f64>> = vec![Vector2::new(1.0, 0.0); 4];
        let dt = 0.01;
        let mut last = (0.0, 0.0);
        for k in 0..20_000 {
            let states: Vec<VehicleState> = p
                .iter()
                .zip(&v)
                .map(|(p, v)| VehicleState {
                    x_m: p.x,
                    y_m: p.y,
                    psi_rad: v.y.atan2(v.x),
                    u_mps: v.norm(),
                    v_mps: 0.0,
                    r_radps: 0.0,
                })
                .collect();
            let mut out = c.step(k as f64 * dt, &p, &v);
            c.compensate(&mut out.commands_mps2, &states);
            for i in 0..4 {
                let a = crate::model::drift_acceleration_mps2(&models[i], &states[i])
                    + out.commands_mps2[i];
                p[i] += dt * v[i];
                v[i] += dt * a;
            }
            last = (out.shape_error_m, out.center_error_m);
        }
        last
    }

    #[test]
    fn an_unequal_fleet_converges_exactly_only_with_its_coupling_compensated() {
        let (shape, center) = fly_unequal(true);
        assert!(
            shape < 1e-6 && center < 1e-3,
            "compensated: shape {shape} m, center {center} m"
        );
        let (shape, center) = fly_unequal(false);
        assert!(
            shape > 1e-2 || center > 1e-2,
            "uncompensated: shape {shape} m, center {center} m"
        );
    }
}

#[cfg(test)]
mod survivor_tests {
    use super::*;
    use proptest::prelude::*;

    fn hexagon() -> (FormationController, Vec<Vector2<f64>>) {
        let jacobi = JacobiTransform::paper6().unwrap();
        let rho_d_m: Vec<_> = [
            (0.0, 30.0),
            (20.0, 20.0),
            (-20.0, 20.0),
            (0.0, 0.0),
            (0.0, 0.0),
        ]
        .iter()
        .map(|&(x, y)| Vector2::new(x, y))
        .collect();
        let slots = jacobi.slots_from_shape(&rho_d_m);
        let c = FormationController {
            jacobi,
            rho_d_m,
            gains: FormationGains::default(),
            drag_rate_per_s: -100.0 / 187.5,
            trajectory: Trajectory::Sinusoid {
                speed_mps: 1.0,
                amplitude_m: 30.0,
                angular_frequency_radps: 0.1,
                phase_rad: 0.0,
                offset_m: [0.0, 0.0],
            },
            center_offset_m: Vector2::zeros(),
            coupling: Vec::new(),
        };
        (c, slots)
    }

    /// Ideal particles (eq. 30) under the survivors' controller.
    fn fly(c: &FormationController, mut p: Vec<Vector2<f64>>, t_end: f64) -> Vec<Vector2<f64>> {
        let mut v = vec![Vector2::zeros(); p.len()];
        let dt = 0.01;
        for k in 0..(t_end / dt) as usize {
            let out = c.step(k as f64 * dt, &p, &v);
            for i in 0..p.len() {
                let a = c.drag_rate_per_s * v[i] + out.commands_mps2[i];
                p[i] += dt * v[i];
                v[i] += dt * a;
            }
        }
        p
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(12))]
        #[test]
        fn survivors_converge_to_their_slots_on_the_path(mask in 1u32..63) {
            let (c, slots) = hexagon();
            let survivors: Vec<usize> = (0..6).filter(|i| mask & (1 << i) != 0).collect();
            let sc = c.for_survivors(&slots, &survivors).unwrap();
            let start: Vec<_> = survivors.iter().map(|&i| slots[i] + Vector2::new(3.0 * i as f64 - 7.0, 5.0)).collect();
            let t_end = 120.0;
            let p = fly(&sc, start, t_end);
            let q = c.trajectory.at(t_end - 0.01).position_m;
            for (k, &i) in survivors.iter().enumerate() {
                // Each survivor ends near q_cd + d_i (the path moves, so allow the lag).
                prop_assert!((p[k] - (q + slots[i])).norm() < 0.1, "vehicle {} off its slot by {}", i + 1, (p[k] - (q + slots[i])).norm());
            }
            for a in 0..p.len() {
                for b in a + 1..p.len() {
                    let want = (slots[survivors[a]] - slots[survivors[b]]).norm();
                    prop_assert!(((p[a] - p[b]).norm() - want).abs() < 1e-3);
                }
            }
        }
    }

    #[test]
    fn all_survivors_reproduce_the_original_slots() {
        let (c, slots) = hexagon();
        let all = c.for_survivors(&slots, &[0, 1, 2, 3, 4, 5]).unwrap();
        let back = all.jacobi.slots_from_shape(&all.rho_d_m);
        for (a, b) in back.iter().zip(&slots) {
            assert!((a + all.center_offset_m - b).norm() < 1e-9);
        }
        assert!(all.center_offset_m.norm() < 1e-9);
        assert!(c.for_survivors(&slots, &[]).is_err());
    }
}
