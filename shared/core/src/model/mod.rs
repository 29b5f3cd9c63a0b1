//! The 3-DOF horizontal vehicle model: kinematics `eta_dot = R(psi) nu` and dynamics
//! `M nu_dot + C(nu) nu + D(nu) nu = tau` (Fossen 2011, sec. 6.5 and 7.1), of which the paper's
//! eq. (1)-(3) is the special case with M diagonal and D linear ([`params`] says which terms),
//! in still water or in a current that may vary in space and time ([`step_in_field`]).
//!
//! Inputs are the surge force `tau_x` and the yaw moment `tau_psi`; the sway force is zero
//! (Section IV.C) unless the vehicle steers with a rudder ([`actuators`]). Parameters follow
//! SNAME notation: added-mass and damping coefficients are negative numbers, so `M` and `D` are
//! positive definite (ERRATA item 2). [`report`] linearises a model and measures its turns.

pub mod actuators;
pub mod hull;
pub mod params;
mod presets;
pub mod report;
#[cfg(test)]
mod water_tests;

use crate::current::{CurrentField, WaterMotion};
pub use actuators::{actuator_forces, Rudder};
pub use hull::{coriolis_forces, damping_forces, AddedMassCoriolis, Crossflow};
use nalgebra::Vector2;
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
    pub fn position_m(&self) -> Vector2<f64> {
        Vector2::new(self.x_m, self.y_m)
    }

    /// World-frame velocity p_dot = R(psi) (u, v), m/s, eq. (4).
    pub fn world_velocity_mps(&self) -> Vector2<f64> {
        let (s, c) = self.psi_rad.sin_cos();
        Vector2::new(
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

/// The time derivative of `[x, y, psi, u, v, r]` in still water: the paper's eq. (1)-(3) for
/// a vehicle in the paper's form ([`VehicleParams::is_paper_form`], computed by exactly the
/// paper's expressions, so ODIN's logs keep their bytes), else the general model
/// ([`general_state_derivative`]).
///
/// The paper's form, expanding `M nu_dot = tau' - C(nu) nu - D nu` with eq. (3):
/// - (m - X_udot) u_dot = tau_x + (m - Y_vdot) v r + X_u u
/// - (m - Y_vdot) v_dot = -(m - X_udot) u r + Y_v v
/// - I_z r_dot = tau_psi - (X_udot - Y_vdot) u v + N_r r  (eq. 10, ERRATA item 3)
///
/// with the inputs clamped to the vehicle's limits ([`actuator_forces`]).
pub fn state_derivative(p: &VehicleParams, x: &[f64; 6], inputs: &Inputs) -> [f64; 6] {
    if !p.is_paper_form() {
        return general_state_derivative(p, x, inputs);
    }
    let [_, _, psi, u, v, r] = *x;
    let (s, c) = psi.sin_cos();
    let m11 = p.surge_inertia_kg();
    let m22 = p.sway_inertia_kg();
    let [tau_x, _, tau_psi] = actuator_forces(p, inputs, u, v);
    [
        c * u - s * v,
        s * u + c * v,
        r,
        (tau_x + m22 * v * r + p.x_u_kg_per_s * u) / m11,
        (-m11 * u * r + p.y_v_kg_per_s * v) / m22,
        (tau_psi - (p.x_udot_kg - p.y_vdot_kg) * u * v + p.n_r_kg_m2_per_s * r) / p.i_z_kg_m2,
    ]
}

/// The body-frame forces on the vehicle other than its inputs, `-C(nu) nu - D(nu) nu`
/// (surge N, sway N, yaw N m): [`coriolis_forces`] plus [`damping_forces`].
pub fn unforced_body_forces(p: &VehicleParams, u: f64, v: f64, r: f64) -> [f64; 3] {
    let c = coriolis_forces(p, u, v, r);
    let d = damping_forces(p, u, v, r);
    [c[0] + d[0], c[1] + d[1], c[2] + d[2]]
}

/// Solves M's sway-yaw block: `[[m22, m23], [m23, m33]] [v_dot, r_dot] = [b_v, b_r]`.
pub fn solve_sway_yaw(p: &VehicleParams, b_v: f64, b_r: f64) -> (f64, f64) {
    let m22 = p.sway_inertia_kg();
    let m23 = p.sway_yaw_inertia_kg_m();
    let m33 = p.yaw_inertia_kg_m2();
    let det = p.sway_yaw_determinant();
    ((m33 * b_v - m23 * b_r) / det, (m22 * b_r - m23 * b_v) / det)
}

/// The yaw moment that gives the yaw acceleration `r_dot` at (u, v, r) relative to still
/// water, N m, with the sway-yaw block of M solved and a rudder's sway force `tau / x_m`
/// counted: `m22 (f_r + tau) - m23 (f_v + tau / x_m) = det r_dot`. The heading law that cancels
/// the model ([`crate::orientation::HeadingCompensation::Model`]) and the coordinator's drift
/// model ([`drift_acceleration_mps2`], `r_dot = 0`) both use it.
pub fn yaw_moment_for_nm(p: &VehicleParams, u: f64, v: f64, r: f64, r_dot: f64) -> f64 {
    let [_, f_v, f_r] = unforced_body_forces(p, u, v, r);
    let det = p.sway_yaw_determinant();
    let m22 = p.sway_inertia_kg();
    let m23 = p.sway_yaw_inertia_kg_m();
    match &p.rudder {
        None => (det * r_dot + m23 * f_v) / m22 - f_r,
        Some(rudder) => (det * r_dot + m23 * f_v - m22 * f_r) / (m22 - m23 / rudder.x_m),
    }
}

/// The time derivative of `[x, y, psi, u, v, r]` of the general model in still water:
/// `M nu_dot = tau - C(nu) nu - D(nu) nu` ([`unforced_body_forces`], [`actuator_forces`]),
/// the sway and yaw rows solved together ([`solve_sway_yaw`]). With the optional terms zero it
/// equals the paper's eq. (1)-(3) up to rounding.
pub fn general_state_derivative(p: &VehicleParams, x: &[f64; 6], inputs: &Inputs) -> [f64; 6] {
    relative_state_derivative(p, x, inputs, &WaterMotion::default())
}

/// The general model in the water `w` (world frame, at the vehicle): Fossen's relative-velocity
/// form `M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau` with `nu_r = nu - nu_c`,
/// `nu_c = (R(psi)^T V_c, omega_c)` (omega_c the water's turn rate, so yaw damping acts on
/// r - omega_c), the kinematics on the absolute velocity, and
/// `nu_dot = nu_r_dot + nu_c_dot`, `nu_c_dot = (r v_c, -r u_c, 0) + (R(psi)^T dV_c/dt, 0)`:
/// the body turning in the current, and the current's rate along the path
/// (`dV_c/dt = dV_c/dt|_point + J p_dot`, [`WaterMotion::rate_along_mps2`]). For a uniform,
/// steady current the last term is zero and this is Fossen's constant-current model.
fn relative_state_derivative(
    p: &VehicleParams,
    x: &[f64; 6],
    inputs: &Inputs,
    w: &WaterMotion,
) -> [f64; 6] {
    let [_, _, psi, u, v, r] = *x;
    let (s, c) = psi.sin_cos();
    let (u_c, v_c) = (
        c * w.velocity_mps.x + s * w.velocity_mps.y,
        -s * w.velocity_mps.x + c * w.velocity_mps.y,
    );
    let steady = w.is_uniform_and_steady();
    let r_r = if steady { r } else { r - w.turn_rate_radps() };
    let (u_r, v_r) = (u - u_c, v - v_c);
    let [f_u, f_v, f_r] = unforced_body_forces(p, u_r, v_r, r_r);
    let [tau_x, tau_y, tau_psi] = actuator_forces(p, inputs, u_r, v_r);
    let (v_r_dot, r_dot) = if tau_y == 0.0 {
        solve_sway_yaw(p, f_v, f_r + tau_psi)
    } else {
        solve_sway_yaw(p, f_v + tau_y, f_r + tau_psi)
    };
    let p_dot = Vector2::new(c * u - s * v, s * u + c * v);
    let mut nu_dot = [
        (tau_x + f_u) / p.surge_inertia_kg() + r * v_c,
        v_r_dot - r * u_c,
        r_dot,
    ];
    if !steady {
        let a = w.rate_along_mps2(p_dot);
        nu_dot[0] += c * a.x + s * a.y;
        nu_dot[1] += -s * a.x + c * a.y;
    }
    [p_dot.x, p_dot.y, r, nu_dot[0], nu_dot[1], nu_dot[2]]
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
/// `gamma_dot = ((f_u + X_r) / m11, (f_v + Y_r) / m22)`, f the unforced body forces
/// ([`unforced_body_forces`]) and (X_r, Y_r) a rudder's drag and sway force for the holding
/// moment ([`yaw_moment_for_nm`], [`Rudder::forces_n`]). For the paper's form this is `G(psi, r) p_dot` of eq. (15),
/// `a X_u p_dot` for ODIN (eq. 30). With M's sway-yaw coupling m23 the yaw moment also pushes
/// sideways; the moment that holds r (the one a vehicle cruising on a gentle path applies)
/// makes the sway row exactly `m22 v_dot = f_v + tau_y`, which is why it is the one assumed.
pub fn drift_acceleration_mps2(p: &VehicleParams, s: &VehicleState) -> Vector2<f64> {
    let (u, v, r) = (s.u_mps, s.v_mps, s.r_radps);
    let [f_u, f_v, _] = unforced_body_forces(p, u, v, r);
    let (surge_force_n, sway_force_n) = match &p.rudder {
        None => (f_u, f_v),
        Some(rudder) => {
            let hold_nm = yaw_moment_for_nm(p, u, v, r, 0.0);
            let (drag, sway) = rudder.forces_n(hold_nm, u * u + v * v);
            (f_u + drag, f_v + sway)
        }
    };
    let body = Vector2::new(
        surge_force_n / p.surge_inertia_kg() - r * v,
        sway_force_n / p.sway_inertia_kg() + r * u,
    );
    let (sn, cs) = s.psi_rad.sin_cos();
    Vector2::new(cs * body.x - sn * body.y, sn * body.x + cs * body.y)
}

/// The time derivative of `[x, y, psi, u, v, r]` in a uniform, steady current `current_mps`
/// (world frame): the relative-velocity form (`relative_state_derivative`) with that water.
/// Still water: exactly [`state_derivative`].
pub fn state_derivative_in_current(
    p: &VehicleParams,
    x: &[f64; 6],
    inputs: &Inputs,
    current_mps: Vector2<f64>,
) -> [f64; 6] {
    if current_mps.x == 0.0 && current_mps.y == 0.0 {
        return state_derivative(p, x, inputs);
    }
    let water = WaterMotion {
        velocity_mps: current_mps,
        ..WaterMotion::default()
    };
    relative_state_derivative(p, x, inputs, &water)
}

/// Advances the vehicle by one step in the current `field` (sampled at each RK4 stage's
/// position and time); still water is exactly [`step`]. The stage time rides along as a
/// seventh state with derivative 1, so the RK4 stages see the water at t, t + h/2 and t + h.
pub fn step_in_field(
    p: &VehicleParams,
    s: &VehicleState,
    inputs: &Inputs,
    field: &CurrentField,
    dt_s: f64,
) -> VehicleState {
    if field.is_still() {
        return step(p, s, inputs, dt_s);
    }
    let [a, b, c, d, e, f] = s.to_array();
    let x = crate::integrator::rk4_step(
        |x: &[f64; 7]| {
            let six = [x[0], x[1], x[2], x[3], x[4], x[5]];
            let water = field.at(Vector2::new(x[0], x[1]), x[6]);
            let d = if water.velocity_mps == Vector2::zeros() && water.is_uniform_and_steady() {
                state_derivative(p, &six, inputs)
            } else {
                relative_state_derivative(p, &six, inputs, &water)
            };
            [d[0], d[1], d[2], d[3], d[4], d[5], 1.0]
        },
        &[a, b, c, d, e, f, 0.0],
        dt_s,
    );
    VehicleState::from_array([x[0], x[1], x[2], x[3], x[4], x[5]])
}

/// Advances the vehicle by one step in the uniform, steady current `current_mps` (world
/// frame); still water is exactly [`step`].
pub fn step_in_current(
    p: &VehicleParams,
    s: &VehicleState,
    inputs: &Inputs,
    current_mps: Vector2<f64>,
    dt_s: f64,
) -> VehicleState {
    let field = CurrentField::Uniform {
        start_mps: current_mps,
        rate_mps2: Vector2::zeros(),
    };
    step_in_field(p, s, inputs, &field, dt_s)
}

/// Advances the vehicle by one step `dt_s` with the inputs held (RK4, [`crate::integrator`]).
pub fn step(p: &VehicleParams, s: &VehicleState, inputs: &Inputs, dt_s: f64) -> VehicleState {
    let x = crate::integrator::rk4_step(|x| state_derivative(p, x, inputs), &s.to_array(), dt_s);
    VehicleState::from_array(x)
}

/// Prestero's REMUS 100 table (m23 != 0, no rudder, the Munk moment kept, no lift): the
/// general model's coupled case in tests, and a vehicle that cannot run straight.
#[cfg(test)]
pub(crate) fn prestero_table() -> VehicleParams {
    VehicleParams {
        mass_kg: 30.48,
        x_udot_kg: -0.93,
        y_vdot_kg: -35.5,
        x_u_kg_per_s: 0.0,
        y_v_kg_per_s: -42.9,
        n_r_kg_m2_per_s: -3.0,
        i_z_kg_m2: 3.45,
        n_rdot_kg_m2: -4.88,
        y_rdot_kg_m: 1.93,
        n_vdot_kg_m: 1.93,
        x_uu_kg_per_m: -1.62,
        y_vv_kg_per_m: -131.0,
        n_rr_kg_m2: -9.4,
        ..VehicleParams::odin()
    }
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
            (
                0.0..5.0f64,
                proptest::option::of(0.1..2.0f64),
                any::<bool>(),
            ),
        )
            .prop_map(
                |(
                    (m, xu, yv, iz),
                    (nr, yr, xg),
                    (dxu, dyv, dnr),
                    (qu, qv, qr),
                    (fade, cd, drop),
                )| VehicleParams {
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
                    linear_damping_fade_s_per_m: fade,
                    crossflow: cd.map(|drag_coefficient| Crossflow {
                        length_m: 1.5,
                        draft_m: 0.2,
                        drag_coefficient,
                    }),
                    added_mass_coriolis: if drop {
                        AddedMassCoriolis::Dropped
                    } else {
                        AddedMassCoriolis::Kept
                    },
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

    fn coupled() -> VehicleParams {
        prestero_table()
    }

    #[test]
    fn the_general_model_is_refused_when_m_is_not_symmetric_or_not_positive_definite() {
        let mut p = coupled();
        p.n_vdot_kg_m = 0.0;
        let e = p.validate().unwrap_err();
        assert_eq!(e.field(), "n_vdot_kg_m");
        assert!(e.to_string().contains("symmetric"), "{e}");
        // A centre of gravity 2 m ahead on a 1.3 m vehicle: m23^2 > m22 m33.
        let mut p = coupled();
        p.x_g_m = 2.0;
        assert_eq!(p.validate().unwrap_err().field(), "y_rdot_kg_m");
        let mut p = coupled();
        p.n_rdot_kg_m2 = p.i_z_kg_m2 + 1.0;
        let e = p.validate().unwrap_err();
        assert!(matches!(e, ParamError::NonPositiveInertia { .. }));
        // A positive damping coefficient could push the vehicle: refused, named.
        let mut p = coupled();
        p.y_vv_kg_per_m = 5.0;
        assert_eq!(p.validate().unwrap_err().field(), "y_vv_kg_per_m");
        let mut p = coupled();
        p.fin_yaw_kg = Some(0.0);
        assert_eq!(p.validate().unwrap_err().field(), "fin_yaw_kg");
    }

    #[test]
    fn the_new_terms_are_refused_naming_their_field_when_they_are_not_physical() {
        let refused = |f: &dyn Fn(&mut VehicleParams)| {
            let mut p = VehicleParams::remus100();
            f(&mut p);
            let e = p.validate().unwrap_err();
            (e.field(), e.to_string())
        };
        let (field, msg) = refused(&|p| p.fin_yaw_kg = Some(1.0));
        assert_eq!(field, "fin_yaw_kg");
        assert!(msg.contains("rudder"), "{msg}");
        assert_eq!(
            refused(&|p| p.linear_damping_fade_s_per_m = -1.0).0,
            "linear_damping_fade_s_per_m"
        );
        assert_eq!(
            refused(&|p| p.linear_damping_fade_s_per_m = f64::NAN).0,
            "linear_damping_fade_s_per_m"
        );
        let mut rudder = VehicleParams::remus100().rudder.unwrap();
        rudder.x_m = 0.0;
        assert_eq!(refused(&|p| p.rudder = Some(rudder)).0, "rudder.x_m");
        rudder.x_m = -0.8;
        rudder.max_angle_rad = 2.0;
        assert_eq!(
            refused(&|p| p.rudder = Some(rudder)).0,
            "rudder.max_angle_rad"
        );
        let mut crossflow = VehicleParams::remus100().crossflow.unwrap();
        crossflow.drag_coefficient = -1.0;
        assert_eq!(
            refused(&|p| p.crossflow = Some(crossflow)).0,
            "crossflow.drag_coefficient"
        );
    }

    #[test]
    fn a_fin_steered_vehicle_has_no_yaw_authority_at_rest_and_u_squared_under_way() {
        let mut p = coupled();
        p.max_surge_force_n = Some(9.0);
        assert_eq!(p.yaw_moment_limit_nm(0.0), None);
        p.fin_yaw_kg = Some(1.5);
        assert_eq!(p.yaw_moment_limit_nm(0.0), Some(0.0));
        assert_eq!(p.yaw_moment_limit_nm(2.0), Some(6.0));
        p.max_yaw_moment_nm = Some(4.0);
        assert_eq!(p.yaw_moment_limit_nm(2.0), Some(4.0));
        assert_eq!(p.surge_force_range_n(), (-9.0, 9.0));
        p.max_reverse_force_n = Some(3.0);
        assert_eq!(p.surge_force_range_n(), (-3.0, 9.0));
        // Fossen's rudder: 0.8 m x 3.41 kg/m x 15 degrees = 0.714 N m per (m/s)^2.
        let remus = VehicleParams::remus100();
        let k = remus.yaw_moment_limit_nm(1.0).unwrap();
        assert!((k - 0.7145).abs() < 1e-4, "{k}");
        assert_eq!(remus.yaw_moment_limit_nm(0.0), Some(0.0));
    }

    #[test]
    fn a_rudder_pushes_the_stern_sideways_and_drags_and_the_plant_holds_its_limit() {
        let p = VehicleParams::remus100();
        let rudder = p.rudder.unwrap();
        let inputs = Inputs {
            surge_force_n: 10.0,
            yaw_moment_nm: 0.5,
        };
        let [x, y, n] = actuator_forces(&p, &inputs, 1.5, 0.0);
        assert_eq!(n, 0.5);
        assert_eq!(y, 0.5 / rudder.x_m);
        assert!(y < 0.0, "a left turn pushes the stern right");
        // delta = -N / (x L U^2); drag = -L U^2 delta^2.
        let delta = -0.5 / (rudder.x_m * rudder.lift_kg_per_m * 2.25);
        assert!((x - (10.0 - rudder.lift_kg_per_m * 2.25 * delta * delta)).abs() < 1e-12);
        // Beyond the authority at the water speed, the moment is the authority.
        let big = Inputs {
            surge_force_n: 100.0,
            yaw_moment_nm: 50.0,
        };
        let [x, _, n] = actuator_forces(&p, &big, 1.0, 0.0);
        assert!((n - rudder.authority_kg()).abs() < 1e-12);
        assert!(
            x < 39.8,
            "thrust clamped to the limit, less the rudder drag: {x}"
        );
        // At rest in the water the rudder does nothing.
        assert_eq!(actuator_forces(&p, &big, 0.0, 0.0), [39.8, 0.0, 0.0]);
    }

    #[test]
    fn the_drift_is_the_models_acceleration_when_the_yaw_moment_holds_the_turn_rate() {
        for p in [coupled(), VehicleParams::remus100()] {
            drift_matches_the_model(&p);
        }
    }

    fn drift_matches_the_model(p: &VehicleParams) {
        let p = *p;
        let s = VehicleState {
            x_m: 0.0,
            y_m: 0.0,
            psi_rad: -0.4,
            u_mps: 1.6,
            v_mps: 0.1,
            r_radps: -0.05,
        };
        let tau = yaw_moment_for_nm(&p, s.u_mps, s.v_mps, s.r_radps, 0.0);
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
                // A short step: the claim is the model's (its Coriolis terms do no work), and
                // an undamped light vehicle turning fast gains RK4's local truncation error,
                // which at 0.01 s reached 4e-7 of e per step (the regression file's case) and
                // at 0.002 s is 3000 times smaller.
                s = step(&p, &s, &Inputs::default(), 0.002);
                let e_next = kinetic_energy_j(&p, &s);
                prop_assert!(e_next <= e * (1.0 + 1e-8) + 1e-12, "energy grew {e} -> {e_next}");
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
            let df = damping_forces(&p, u, v, r);
            let damping = u * df[0] + v * df[1] + r * df[2];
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
            // Damped at every speed: a linear damping that fades with speed (Fossen's form) is
            // taken over by a quadratic one; without it, a faded hull at 1.5 m/s through the
            // water has time constants of hours (the regression file's case).
            let q = VehicleParams { x_u_kg_per_s: p.x_u_kg_per_s.min(-30.0), y_v_kg_per_s: p.y_v_kg_per_s.min(-30.0),
                n_r_kg_m2_per_s: p.n_r_kg_m2_per_s.min(-5.0),
                x_uu_kg_per_m: p.x_uu_kg_per_m.min(-20.0), y_vv_kg_per_m: p.y_vv_kg_per_m.min(-40.0),
                n_rr_kg_m2: p.n_rr_kg_m2.min(-5.0), ..p };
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
                x_uu_kg_per_m: 0.0, y_vv_kg_per_m: 0.0, n_rr_kg_m2: 0.0, crossflow: None, ..p };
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
