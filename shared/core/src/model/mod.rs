//! The 3-DOF horizontal vehicle model: kinematics `eta_dot = R(psi) nu` and dynamics
//! `M nu_dot + C(nu) nu + D(nu) nu = tau` (Fossen 2011, sec. 6.5 and 7.1), of which the paper's
//! eq. (1)-(3) is the special case with M diagonal and D linear ([`params`] says which terms).
//!
//! Inputs are the surge force `tau_x` and the yaw moment `tau_psi`; the sway force is zero
//! (Section IV.C). Parameters follow SNAME notation: added-mass and damping coefficients are
//! negative numbers, so `M` and `D` are positive definite (ERRATA item 2).

pub mod params;

pub use params::{ParamError, VehicleParams};
use serde::{Deserialize, Serialize};
/// The state of one vehicle: pose in the world frame and velocity in the body frame.
///
/// `psi_rad` is continuous (not wrapped into (-pi, pi]), so the integrator never sees a jump.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VehicleState {
    /// World x position, m.
    pub x_m: f64,
    /// World y position, m.
    pub y_m: f64,
    /// Yaw angle, rad (continuous).
    pub psi_rad: f64,
    /// Surge velocity u (body x), m/s.
    pub u_mps: f64,
    /// Sway velocity v (body y), m/s.
    pub v_mps: f64,
    /// Yaw rate r, rad/s.
    pub r_radps: f64,
}

impl VehicleState {
    /// The state as the integrator's flat vector `[x, y, psi, u, v, r]`.
    pub fn to_array(self) -> [f64; 6] {
        [
            self.x_m,
            self.y_m,
            self.psi_rad,
            self.u_mps,
            self.v_mps,
            self.r_radps,
        ]
    }

    /// The inverse of [`VehicleState::to_array`].
    pub fn from_array(a: [f64; 6]) -> Self {
        Self {
            x_m: a[0],
            y_m: a[1],
            psi_rad: a[2],
            u_mps: a[3],
            v_mps: a[4],
            r_radps: a[5],
        }
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|c| c.is_finite())
    }

    /// World-frame position p = (x, y), m.
    pub fn position_m(&self) -> nalgebra::Vector2<f64> {
        nalgebra::Vector2::new(self.x_m, self.y_m)
    }

    /// World-frame velocity p_dot = R(psi) (u, v), m/s, eq. (4).
    pub fn world_velocity_mps(&self) -> nalgebra::Vector2<f64> {
        let (s, c) = self.psi_rad.sin_cos();
        nalgebra::Vector2::new(
            c * self.u_mps - s * self.v_mps,
            s * self.u_mps + c * self.v_mps,
        )
    }
}

/// The control inputs held over one integration step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Inputs {
    /// Surge force tau_x, N.
    pub surge_force_n: f64,
    /// Yaw moment tau_psi, N m.
    pub yaw_moment_nm: f64,
}

/// The time derivative of `[x, y, psi, u, v, r]` with tau_y = 0: the paper's eq. (1)-(3) for a
/// vehicle in the paper's form ([`VehicleParams::is_paper_form`], computed by exactly the
/// paper's expressions, so ODIN's logs keep their bytes), else the general model
/// ([`general_state_derivative`]).
///
/// The paper's form, expanding `M nu_dot = tau' - C(nu) nu - D nu` with eq. (3):
/// - (m - X_udot) u_dot = tau_x + (m - Y_vdot) v r + X_u u
/// - (m - Y_vdot) v_dot = -(m - X_udot) u r + Y_v v
/// - I_z r_dot = tau_psi - (X_udot - Y_vdot) u v + N_r r  (eq. 10, ERRATA item 3)
pub fn state_derivative(p: &VehicleParams, x: &[f64; 6], inputs: &Inputs) -> [f64; 6] {
    if !p.is_paper_form() {
        return general_state_derivative(p, x, inputs);
    }
    let [_, _, psi, u, v, r] = *x;
    let (s, c) = psi.sin_cos();
    let m11 = p.surge_inertia_kg();
    let m22 = p.sway_inertia_kg();
    [
        c * u - s * v,
        s * u + c * v,
        r,
        (inputs.surge_force_n + m22 * v * r + p.x_u_kg_per_s * u) / m11,
        (-m11 * u * r + p.y_v_kg_per_s * v) / m22,
        (inputs.yaw_moment_nm - (p.x_udot_kg - p.y_vdot_kg) * u * v + p.n_r_kg_m2_per_s * r)
            / p.i_z_kg_m2,
    ]
}

/// The body-frame forces on the vehicle other than its inputs, `-C(nu) nu - D(nu) nu`
/// (surge N, sway N, yaw N m), with Fossen's C(nu) of the symmetric M (his `m2c`):
/// `c13 = -(m22 v + m23 r)`, `c23 = m11 u`, `C = [[0, 0, c13], [0, 0, c23], [-c13, -c23, 0]]`,
/// so `C nu = (c13 r, c23 r, -c13 u - c23 v)`; and the damping
/// `-D(nu) nu = (X_u u + X_u|u| |u| u, Y_v v + Y_v|v| |v| v, N_r r + N_r|r| |r| r)`.
/// C is skew-symmetric, so it does no work: `nu . C nu = 0`.
pub fn unforced_body_forces(p: &VehicleParams, u: f64, v: f64, r: f64) -> [f64; 3] {
    let m11 = p.surge_inertia_kg();
    let m22 = p.sway_inertia_kg();
    let m23 = p.sway_yaw_inertia_kg_m();
    let c13 = -(m22 * v + m23 * r);
    let c23 = m11 * u;
    [
        -c13 * r + (p.x_u_kg_per_s + p.x_uu_kg_per_m * u.abs()) * u,
        -c23 * r + (p.y_v_kg_per_s + p.y_vv_kg_per_m * v.abs()) * v,
        c13 * u + c23 * v + (p.n_r_kg_m2_per_s + p.n_rr_kg_m2 * r.abs()) * r,
    ]
}

/// Solves M's sway-yaw block: `[[m22, m23], [m23, m33]] [v_dot, r_dot] = [b_v, b_r]`.
pub fn solve_sway_yaw(p: &VehicleParams, b_v: f64, b_r: f64) -> (f64, f64) {
    let m22 = p.sway_inertia_kg();
    let m23 = p.sway_yaw_inertia_kg_m();
    let m33 = p.yaw_inertia_kg_m2();
    let det = p.sway_yaw_determinant();
    ((m33 * b_v - m23 * b_r) / det, (m22 * b_r - m23 * b_v) / det)
}

/// The time derivative of `[x, y, psi, u, v, r]` of the general model:
/// `M nu_dot = tau - C(nu) nu - D(nu) nu` with tau = (tau_x, 0, tau_psi)
/// ([`unforced_body_forces`]), the sway and yaw rows solved together ([`solve_sway_yaw`]).
/// With the optional terms zero it equals the paper's eq. (1)-(3) up to rounding.
pub fn general_state_derivative(p: &VehicleParams, x: &[f64; 6], inputs: &Inputs) -> [f64; 6] {
    relative_state_derivative(p, x, inputs, (0.0, 0.0))
}

/// The general model with the body-frame current `(u_c, v_c)`: the hydrodynamics on the
/// relative velocity, the kinematics on the absolute one (see [`state_derivative_in_current`]).
fn relative_state_derivative(
    p: &VehicleParams,
    x: &[f64; 6],
    inputs: &Inputs,
    (u_c, v_c): (f64, f64),
) -> [f64; 6] {
    let [_, _, psi, u, v, r] = *x;
    let (s, c) = psi.sin_cos();
    let [f_u, f_v, f_r] = unforced_body_forces(p, u - u_c, v - v_c, r);
    let (v_r_dot, r_dot) = solve_sway_yaw(p, f_v, f_r + inputs.yaw_moment_nm);
    [
        c * u - s * v,
        s * u + c * v,
        r,
        (inputs.surge_force_n + f_u) / p.surge_inertia_kg() + r * v_c,
        v_r_dot - r * u_c,
        r_dot,
    ]
}

/// Kinetic energy 1/2 nu^T M nu, J. With zero input it never grows (C skew, D >= 0).
pub fn kinetic_energy_j(p: &VehicleParams, s: &VehicleState) -> f64 {
    let (u, v, r) = (s.u_mps, s.v_mps, s.r_radps);
    0.5 * (p.surge_inertia_kg() * u * u
        + p.sway_inertia_kg() * v * v
        + 2.0 * p.sway_yaw_inertia_kg_m() * v * r
        + p.yaw_inertia_kg_m2() * r * r)
}

/// The world-frame acceleration of a vehicle with zero surge force whose yaw moment holds its
/// turn rate (r_dot = 0), m/s^2: `p_ddot = R(psi) (S(r) gamma + gamma_dot)` (eq. 13) with
/// `gamma_dot = (f_u / m11, f_v / m22)`, f the unforced body forces
/// ([`unforced_body_forces`]). For the paper's form this is `G(psi, r) p_dot` of eq. (15),
/// `a X_u p_dot` for ODIN (eq. 30). With M's sway-yaw coupling m23 the yaw moment also pushes
/// sideways; the moment that holds r (the one a vehicle cruising on a gentle path applies)
/// makes the sway row exactly `m22 v_dot = f_v`, which is why it is the one assumed here.
pub fn drift_acceleration_mps2(p: &VehicleParams, s: &VehicleState) -> nalgebra::Vector2<f64> {
    let (u, v, r) = (s.u_mps, s.v_mps, s.r_radps);
    let [f_u, f_v, _] = unforced_body_forces(p, u, v, r);
    let body = nalgebra::Vector2::new(
        f_u / p.surge_inertia_kg() - r * v,
        f_v / p.sway_inertia_kg() + r * u,
    );
    let (sn, cs) = s.psi_rad.sin_cos();
    nalgebra::Vector2::new(cs * body.x - sn * body.y, sn * body.x + cs * body.y)
}

/// The time derivative of `[x, y, psi, u, v, r]` in a current `current_mps` (world frame, held
/// over the step), the way Fossen's simulators do it: the hydrodynamic terms act on the
/// velocity relative to the water `nu_r = nu - nu_c`, `nu_c = R(psi)^T V_c`, so
/// `M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau` (the constant, irrotational current form,
/// rigid-body terms in nu_r too), while the kinematics use the absolute velocity nu; the state
/// is nu, with `nu_dot = nu_r_dot + nu_c_dot` and `nu_c_dot = (r v_c, -r u_c, 0)` (the body
/// turning in a current fixed in the world). Still water: exactly [`state_derivative`].
pub fn state_derivative_in_current(
    p: &VehicleParams,
    x: &[f64; 6],
    inputs: &Inputs,
    current_mps: nalgebra::Vector2<f64>,
) -> [f64; 6] {
    if current_mps.x == 0.0 && current_mps.y == 0.0 {
        return state_derivative(p, x, inputs);
    }
    let (s, c) = x[2].sin_cos();
    let body = (
        c * current_mps.x + s * current_mps.y,
        -s * current_mps.x + c * current_mps.y,
    );
    relative_state_derivative(p, x, inputs, body)
}

/// Advances the vehicle by one step in the current `current_mps` (world frame, held over the
/// step); still water is exactly [`step`].
pub fn step_in_current(
    p: &VehicleParams,
    s: &VehicleState,
    inputs: &Inputs,
    current_mps: nalgebra::Vector2<f64>,
    dt_s: f64,
) -> VehicleState {
    let x = crate::integrator::rk4_step(
        |x| state_derivative_in_current(p, x, inputs, current_mps),
        &s.to_array(),
        dt_s,
    );
    VehicleState::from_array(x)
}

/// Advances the vehicle by one step `dt_s` with the inputs held (RK4, [`crate::integrator`]).
pub fn step(p: &VehicleParams, s: &VehicleState, inputs: &Inputs, dt_s: f64) -> VehicleState {
    let x = crate::integrator::rk4_step(|x| state_derivative(p, x, inputs), &s.to_array(), dt_s);
    VehicleState::from_array(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn slender() -> VehicleParams {
        VehicleParams {
            mass_kg: 50.0,
            x_udot_kg: -5.0,
            y_vdot_kg: -60.0,
            x_u_kg_per_s: -20.0,
            y_v_kg_per_s: -150.0,
            n_r_kg_m2_per_s: -12.0,
            i_z_kg_m2: 10.0,
            ..VehicleParams::odin()
        }
    }

    /// A general vehicle: every optional term of the model, drawn within the physical range.
    fn general() -> impl Strategy<Value = VehicleParams> {
        (
            (5.0..200.0f64, -50.0..0.0f64, -100.0..0.0f64, 0.5..20.0f64),
            (-10.0..0.0f64, -2.0..2.0f64, -0.2..0.2f64),
            (-50.0..0.0f64, -200.0..0.0f64, -20.0..0.0f64),
            (-5.0..0.0f64, -300.0..0.0f64, -20.0..0.0f64),
        )
            .prop_map(
                |((m, xu, yv, iz), (nr, yr, xg), (dxu, dyv, dnr), (qu, qv, qr))| VehicleParams {
                    mass_kg: m,
                    x_udot_kg: xu,
                    y_vdot_kg: yv,
                    x_u_kg_per_s: dxu,
                    y_v_kg_per_s: dyv,
                    n_r_kg_m2_per_s: dnr,
                    i_z_kg_m2: iz,
                    n_rdot_kg_m2: nr,
                    y_rdot_kg_m: yr,
                    n_vdot_kg_m: yr,
                    x_g_m: xg,
                    x_uu_kg_per_m: qu,
                    y_vv_kg_per_m: qv,
                    n_rr_kg_m2: qr,
                    ..VehicleParams::odin()
                },
            )
            // Positive definite, and not so near singular that RK4 at 0.01 s is off its
            // accuracy (a sway-yaw mode faster than ~100 rad/s).
            .prop_filter("M well-conditioned", |p| {
                p.validate().is_ok()
                    && p.sway_yaw_determinant() > 0.2 * p.sway_inertia_kg() * p.yaw_inertia_kg_m2()
            })
    }

    #[test]
    fn the_general_model_is_refused_when_m_is_not_symmetric_or_not_positive_definite() {
        let mut p = VehicleParams::remus100();
        p.n_vdot_kg_m = 0.0;
        let e = p.validate().unwrap_err();
        assert_eq!(e.field(), "n_vdot_kg_m");
        assert!(e.to_string().contains("symmetric"), "{e}");
        // A centre of gravity 2 m ahead on a 1.3 m vehicle: m23^2 > m22 m33.
        let mut p = VehicleParams::remus100();
        p.x_g_m = 2.0;
        assert_eq!(p.validate().unwrap_err().field(), "y_rdot_kg_m");
        let mut p = VehicleParams::remus100();
        p.n_rdot_kg_m2 = p.i_z_kg_m2 + 1.0;
        let e = p.validate().unwrap_err();
        assert!(matches!(e, ParamError::NonPositiveInertia { .. }));
        // A positive damping coefficient could push the vehicle: refused, named.
        let mut p = VehicleParams::remus100();
        p.y_vv_kg_per_m = 5.0;
        assert_eq!(p.validate().unwrap_err().field(), "y_vv_kg_per_m");
        let mut p = VehicleParams::remus100();
        p.fin_yaw_kg = Some(0.0);
        assert_eq!(p.validate().unwrap_err().field(), "fin_yaw_kg");
    }

    #[test]
    fn a_fin_steered_vehicle_has_no_yaw_authority_at_rest_and_u_squared_under_way() {
        let mut p = VehicleParams::remus100();
        assert_eq!(p.yaw_moment_limit_nm(0.0), None);
        p.fin_yaw_kg = Some(1.5);
        assert_eq!(p.yaw_moment_limit_nm(0.0), Some(0.0));
        assert_eq!(p.yaw_moment_limit_nm(2.0), Some(6.0));
        p.max_yaw_moment_nm = Some(4.0);
        assert_eq!(p.yaw_moment_limit_nm(2.0), Some(4.0));
        assert_eq!(p.surge_force_range_n(), (-9.0, 9.0));
        p.max_reverse_force_n = Some(3.0);
        assert_eq!(p.surge_force_range_n(), (-3.0, 9.0));
    }

    #[test]
    fn the_drift_is_the_models_acceleration_when_the_yaw_moment_holds_the_turn_rate() {
        let p = VehicleParams::remus100();
        let s = VehicleState {
            x_m: 0.0,
            y_m: 0.0,
            psi_rad: -0.4,
            u_mps: 1.6,
            v_mps: 0.2,
            r_radps: -0.15,
        };
        // The yaw moment with r_dot = 0: m23 v_dot = tau + f_r and m22 v_dot + 0 = f_v.
        let [_, f_v, f_r] = unforced_body_forces(&p, s.u_mps, s.v_mps, s.r_radps);
        let tau = p.sway_yaw_inertia_kg_m() * f_v / p.sway_inertia_kg() - f_r;
        let d = state_derivative(
            &p,
            &s.to_array(),
            &Inputs {
                surge_force_n: 0.0,
                yaw_moment_nm: tau,
            },
        );
        assert!(d[5].abs() < 1e-12, "r_dot {}", d[5]);
        let h = 1e-6;
        let ahead = VehicleState::from_array(crate::integrator::rk4_step(
            |x| {
                state_derivative(
                    &p,
                    x,
                    &Inputs {
                        surge_force_n: 0.0,
                        yaw_moment_nm: tau,
                    },
                )
            },
            &s.to_array(),
            h,
        ));
        let numeric = (ahead.world_velocity_mps() - s.world_velocity_mps()) / h;
        let drift = drift_acceleration_mps2(&p, &s);
        assert!((numeric - drift).norm() < 1e-4, "{numeric} vs {drift}");
    }

    #[test]
    fn odins_unforced_acceleration_is_its_drag_rate_times_its_velocity() {
        // Eq. (30): G(psi, r) = a X_u I for ODIN, whatever its heading and turn rate.
        let p = VehicleParams::odin();
        let s = VehicleState {
            x_m: 3.0,
            y_m: -1.0,
            psi_rad: 0.7,
            u_mps: 1.2,
            v_mps: -0.4,
            r_radps: 0.3,
        };
        let a = drift_acceleration_mps2(&p, &s);
        let want = p.surge_drag_rate_per_s() * s.world_velocity_mps();
        assert!((a - want).norm() < 1e-12, "{a} vs {want}");
    }

    #[test]
    fn odin_is_valid_and_bad_tables_are_named() {
        assert_eq!(VehicleParams::odin().validate(), Ok(()));
        let mut p = VehicleParams::odin();
        p.x_udot_kg = 200.0;
        assert!(matches!(
            p.validate(),
            Err(ParamError::NonPositiveInertia {
                field: "x_udot_kg",
                ..
            })
        ));
        let mut p = VehicleParams::odin();
        p.y_v_kg_per_s = 3.0;
        assert!(matches!(
            p.validate(),
            Err(ParamError::PositiveDamping {
                field: "y_v_kg_per_s",
                ..
            })
        ));
        let mut p = VehicleParams::odin();
        p.i_z_kg_m2 = f64::NAN;
        assert!(matches!(
            p.validate(),
            Err(ParamError::NotFinite {
                field: "i_z_kg_m2",
                ..
            })
        ));
        let mut p = VehicleParams::odin();
        p.max_yaw_moment_nm = Some(-1.0);
        assert!(matches!(p.validate(), Err(ParamError::BadLimit { .. })));
    }

    #[test]
    fn steady_surge_needs_100_n_at_1_mps_for_odin() {
        // ERRATA item 18: the steady surge force is -X_u * 1 m/s = 100 N.
        let p = VehicleParams::odin();
        let s = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let d = state_derivative(
            &p,
            &s,
            &Inputs {
                surge_force_n: 100.0,
                yaw_moment_nm: 0.0,
            },
        );
        assert!(d[3].abs() < 1e-15);
    }

    proptest! {
        #[test]
        fn the_general_model_reduces_to_the_papers_when_its_extra_terms_are_zero(
            m in 5.0..200.0f64, xu in -50.0..0.0f64, yv in -100.0..0.0f64, iz in 0.5..20.0f64,
            d in (-50.0..0.0f64, -200.0..0.0f64, -20.0..0.0f64),
            x in (-4.0..4.0f64, -3.0..3.0f64, -3.0..3.0f64, -2.0..2.0f64),
            tau in (-100.0..100.0f64, -20.0..20.0f64),
        ) {
            let p = VehicleParams {
                mass_kg: m, x_udot_kg: xu, y_vdot_kg: yv, i_z_kg_m2: iz,
                x_u_kg_per_s: d.0, y_v_kg_per_s: d.1, n_r_kg_m2_per_s: d.2,
                ..VehicleParams::odin()
            };
            prop_assert!(p.is_paper_form());
            let s = [1.0, 2.0, x.0, x.1, x.2, x.3];
            let inputs = Inputs { surge_force_n: tau.0, yaw_moment_nm: tau.1 };
            let paper = state_derivative(&p, &s, &inputs);
            let general = general_state_derivative(&p, &s, &inputs);
            for (a, b) in paper.iter().zip(&general) {
                prop_assert!((a - b).abs() <= 1e-12 * (1.0 + a.abs()), "{paper:?} vs {general:?}");
            }
        }

        #[test]
        fn the_general_models_energy_never_grows_with_zero_input(
            p in general(),
            x in (-3.0..3.0f64, -3.0..3.0f64, -2.0..2.0f64, -4.0..4.0f64),
        ) {
            let mut s = VehicleState { x_m: 0.0, y_m: 0.0, psi_rad: x.3, u_mps: x.0, v_mps: x.1, r_radps: x.2 };
            let mut e = kinetic_energy_j(&p, &s);
            prop_assert!(e >= 0.0);
            for _ in 0..200 {
                s = step(&p, &s, &Inputs::default(), 0.01);
                let e_next = kinetic_energy_j(&p, &s);
                // Undamped, RK4 may gain its local truncation error (~1e-9 of e per step).
                prop_assert!(e_next <= e * (1.0 + 1e-7) + 1e-12, "energy grew {e} -> {e_next}");
                e = e_next;
            }
        }

        #[test]
        fn the_general_models_power_is_the_damping_power(
            p in general(),
            x in (-3.0..3.0f64, -3.0..3.0f64, -2.0..2.0f64, -4.0..4.0f64),
        ) {
            // dE/dt = nu^T M nu_dot = nu . (-D(nu) nu) <= 0 with zero input, exactly (no
            // integrator involved): C does no work and D only takes energy out.
            let (u, v, r) = (x.0, x.1, x.2);
            let d = general_state_derivative(&p, &[0.0, 0.0, x.3, u, v, r], &Inputs::default());
            let (ud, vd, rd) = (d[3], d[4], d[5]);
            let m23 = p.sway_yaw_inertia_kg_m();
            let power = u * p.surge_inertia_kg() * ud
                + v * (p.sway_inertia_kg() * vd + m23 * rd)
                + r * (m23 * vd + p.yaw_inertia_kg_m2() * rd);
            let damping = u * (p.x_u_kg_per_s + p.x_uu_kg_per_m * u.abs()) * u
                + v * (p.y_v_kg_per_s + p.y_vv_kg_per_m * v.abs()) * v
                + r * (p.n_r_kg_m2_per_s + p.n_rr_kg_m2 * r.abs()) * r;
            prop_assert!(damping <= 0.0);
            prop_assert!((power - damping).abs() < 1e-9 * (1.0 + damping.abs() + power.abs()), "{power} vs {damping}");
        }

        #[test]
        fn a_vehicle_left_alone_in_a_current_ends_up_drifting_with_it(
            p in general(),
            speed in 0.05..1.0f64, direction in -3.0..3.0f64, psi in -3.0..3.0f64,
        ) {
            // With zero input the relative velocity decays (damping), so the vehicle's
            // absolute velocity tends to the water's.
            let current = nalgebra::Vector2::new(speed * direction.cos(), speed * direction.sin());
            let mut s = VehicleState { psi_rad: psi, u_mps: 0.5, ..Default::default() };
            let q = VehicleParams { x_u_kg_per_s: p.x_u_kg_per_s.min(-30.0), y_v_kg_per_s: p.y_v_kg_per_s.min(-30.0),
                n_r_kg_m2_per_s: p.n_r_kg_m2_per_s.min(-5.0), ..p };
            for _ in 0..20_000 {
                s = step_in_current(&q, &s, &Inputs::default(), current, 0.01);
            }
            prop_assert!((s.world_velocity_mps() - current).norm() < 1e-3,
                "drifts at {} in a current of {}", s.world_velocity_mps(), current);
        }

        #[test]
        fn in_still_water_the_current_model_is_the_model(p in general(), x in (-3.0..3.0f64, -3.0..3.0f64, -2.0..2.0f64, -4.0..4.0f64)) {
            let s = [1.0, 2.0, x.3, x.0, x.1, x.2];
            let inputs = Inputs { surge_force_n: 3.0, yaw_moment_nm: -1.0 };
            prop_assert_eq!(state_derivative_in_current(&p, &s, &inputs, nalgebra::Vector2::zeros()), state_derivative(&p, &s, &inputs));
        }

        #[test]
        fn coriolis_does_no_work(p in general(), u in -3.0..3.0f64, v in -3.0..3.0f64, r in -2.0..2.0f64) {
            // With the damping removed, nu . (-C(nu) nu) = 0: the rigid-body and added-mass
            // Coriolis terms only exchange energy between the axes.
            let q = VehicleParams { x_u_kg_per_s: 0.0, y_v_kg_per_s: 0.0, n_r_kg_m2_per_s: 0.0,
                x_uu_kg_per_m: 0.0, y_vv_kg_per_m: 0.0, n_rr_kg_m2: 0.0, ..p };
            let f = unforced_body_forces(&q, u, v, r);
            let power = u * f[0] + v * f[1] + r * f[2];
            prop_assert!(power.abs() < 1e-9 * (1.0 + f.iter().map(|x| x.abs()).sum::<f64>()), "{power}");
        }

        #[test]
        fn kinetic_energy_never_grows_with_zero_input(
            u in -3.0..3.0f64, v in -3.0..3.0f64, r in -2.0..2.0f64, psi in -4.0..4.0f64,
            slender_vehicle in any::<bool>(),
        ) {
            let p = if slender_vehicle { slender() } else { VehicleParams::odin() };
            let mut s = VehicleState { x_m: 0.0, y_m: 0.0, psi_rad: psi, u_mps: u, v_mps: v, r_radps: r };
            let mut e = kinetic_energy_j(&p, &s);
            for _ in 0..200 {
                s = step(&p, &s, &Inputs::default(), 0.01);
                let e_next = kinetic_energy_j(&p, &s);
                prop_assert!(e_next <= e * (1.0 + 1e-12) + 1e-15, "energy grew {e} -> {e_next}");
                e = e_next;
            }
        }
    }
}
