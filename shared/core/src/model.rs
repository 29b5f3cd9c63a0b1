//! The 3-DOF horizontal vehicle model of eq. (1)-(3): kinematics `eta_dot = R(psi) nu` and
//! dynamics `M nu_dot + C(nu) nu + D nu = tau'` with the general (not only ODIN) M, C(v) and D.
//!
//! Inputs are the surge force `tau_x` and the yaw moment `tau_psi`; the sway force is zero
//! (Section IV.C). Parameters follow SNAME notation: added-mass and damping coefficients are
//! negative numbers, so `M` and `D` are positive definite (ERRATA item 2).

use serde::{Deserialize, Serialize};

/// Hydrodynamic and rigid-body parameters of one vehicle, eq. (3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleParams {
    /// Rigid-body mass m, kg.
    pub mass_kg: f64,
    /// Surge added mass X_udot, kg (SNAME sign: negative).
    pub x_udot_kg: f64,
    /// Sway added mass Y_vdot, kg (SNAME sign: negative).
    pub y_vdot_kg: f64,
    /// Linear surge damping X_u, kg/s (negative).
    pub x_u_kg_per_s: f64,
    /// Linear sway damping Y_v, kg/s (negative).
    pub y_v_kg_per_s: f64,
    /// Linear yaw damping N_r, kg m^2/s (negative).
    pub n_r_kg_m2_per_s: f64,
    /// Yaw moment of inertia I_z, kg m^2.
    pub i_z_kg_m2: f64,
    /// Optional actuator limit on |tau_x|, N. `None`: unlimited.
    pub max_surge_force_n: Option<f64>,
    /// Optional actuator limit on |tau_psi|, N m. `None`: unlimited.
    pub max_yaw_moment_nm: Option<f64>,
}

/// Why a parameter table is not a physical vehicle. Displays as "`field`: reason".
#[derive(Debug, Clone, PartialEq)]
pub enum ParamError {
    /// A parameter is NaN or infinite.
    NotFinite {
        /// The offending field name.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The surge or sway inertia m - X_udot / m - Y_vdot (or I_z) is not positive.
    NonPositiveInertia {
        /// The field that makes it so.
        field: &'static str,
        /// Which inertia.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A damping coefficient is positive (it would inject energy).
    PositiveDamping {
        /// The offending field name.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// An actuator limit is not a positive finite number.
    BadLimit {
        /// The offending field name.
        field: &'static str,
        /// Its value.
        value: f64,
    },
}

impl ParamError {
    /// The parameter's field name.
    pub fn field(&self) -> &'static str {
        match self {
            Self::NotFinite { field, .. }
            | Self::NonPositiveInertia { field, .. }
            | Self::PositiveDamping { field, .. }
            | Self::BadLimit { field, .. } => field,
        }
    }

    /// What is wrong, without the field name.
    pub fn reason(&self) -> String {
        match self {
            Self::NotFinite { value, .. } => format!("must be finite, got {value}"),
            Self::NonPositiveInertia { what, value, .. } => format!("{what} = {value} must be > 0"),
            Self::PositiveDamping { value, .. } => {
                format!("{value} must be <= 0 (SNAME damping coefficients are negative)")
            }
            Self::BadLimit { value, .. } => format!("{value} must be a positive finite number"),
        }
    }
}

impl std::fmt::Display for ParamError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}`: {}", self.field(), self.reason())
    }
}

impl std::error::Error for ParamError {}

impl VehicleParams {
    /// The ODIN vehicle of Section V as corrected in ERRATA item 1.
    ///
    /// ```
    /// use approx::assert_relative_eq;
    /// let odin = shoal_core::model::VehicleParams::odin();
    /// // a X_u = -100 / 187.5 (ERRATA item 8).
    /// assert_relative_eq!(odin.surge_drag_rate_per_s(), -0.533_333_333, epsilon = 1e-9);
    /// ```
    pub fn odin() -> Self {
        Self {
            mass_kg: 125.0,
            x_udot_kg: -62.5,
            y_vdot_kg: -62.5,
            x_u_kg_per_s: -100.0,
            y_v_kg_per_s: -100.0,
            n_r_kg_m2_per_s: -30.0,
            i_z_kg_m2: 8.0,
            max_surge_force_n: None,
            max_yaw_moment_nm: None,
        }
    }

    /// Checks that the table describes a physical, dissipative vehicle.
    pub fn validate(&self) -> Result<(), ParamError> {
        let fields = [
            ("mass_kg", self.mass_kg),
            ("x_udot_kg", self.x_udot_kg),
            ("y_vdot_kg", self.y_vdot_kg),
            ("x_u_kg_per_s", self.x_u_kg_per_s),
            ("y_v_kg_per_s", self.y_v_kg_per_s),
            ("n_r_kg_m2_per_s", self.n_r_kg_m2_per_s),
            ("i_z_kg_m2", self.i_z_kg_m2),
        ];
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(ParamError::NotFinite { field, value });
            }
        }
        if self.surge_inertia_kg() <= 0.0 {
            return Err(ParamError::NonPositiveInertia {
                field: "x_udot_kg",
                what: "m - X_udot",
                value: self.surge_inertia_kg(),
            });
        }
        if self.sway_inertia_kg() <= 0.0 {
            return Err(ParamError::NonPositiveInertia {
                field: "y_vdot_kg",
                what: "m - Y_vdot",
                value: self.sway_inertia_kg(),
            });
        }
        if self.i_z_kg_m2 <= 0.0 {
            return Err(ParamError::NonPositiveInertia {
                field: "i_z_kg_m2",
                what: "I_z",
                value: self.i_z_kg_m2,
            });
        }
        for (field, value) in [
            ("x_u_kg_per_s", self.x_u_kg_per_s),
            ("y_v_kg_per_s", self.y_v_kg_per_s),
            ("n_r_kg_m2_per_s", self.n_r_kg_m2_per_s),
        ] {
            if value > 0.0 {
                return Err(ParamError::PositiveDamping { field, value });
            }
        }
        for (field, limit) in [
            ("max_surge_force_n", self.max_surge_force_n),
            ("max_yaw_moment_nm", self.max_yaw_moment_nm),
        ] {
            if let Some(value) = limit {
                if !(value.is_finite() && value > 0.0) {
                    return Err(ParamError::BadLimit { field, value });
                }
            }
        }
        Ok(())
    }

    /// m - X_udot, kg: the surge entry of M (and of M_1, eq. 11).
    pub fn surge_inertia_kg(&self) -> f64 {
        self.mass_kg - self.x_udot_kg
    }

    /// m - Y_vdot, kg: the sway entry of M.
    pub fn sway_inertia_kg(&self) -> f64 {
        self.mass_kg - self.y_vdot_kg
    }

    /// a X_u = X_u / (m - X_udot), 1/s: the surge drag rate, the `a X_u` of eq. (30)-(44).
    pub fn surge_drag_rate_per_s(&self) -> f64 {
        self.x_u_kg_per_s / self.surge_inertia_kg()
    }
}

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

/// The time derivative of `[x, y, psi, u, v, r]`, eq. (1)-(3) with tau_y = 0.
///
/// Expanding `M nu_dot = tau' - C(nu) nu - D nu` with eq. (3):
/// - (m - X_udot) u_dot = tau_x + (m - Y_vdot) v r + X_u u
/// - (m - Y_vdot) v_dot = -(m - X_udot) u r + Y_v v
/// - I_z r_dot = tau_psi - (X_udot - Y_vdot) u v + N_r r  (eq. 10, ERRATA item 3)
pub fn state_derivative(p: &VehicleParams, x: &[f64; 6], inputs: &Inputs) -> [f64; 6] {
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

/// Kinetic energy 1/2 nu^T M nu, J. With zero input it never grows (C skew, D >= 0).
pub fn kinetic_energy_j(p: &VehicleParams, s: &VehicleState) -> f64 {
    0.5 * (p.surge_inertia_kg() * s.u_mps * s.u_mps
        + p.sway_inertia_kg() * s.v_mps * s.v_mps
        + p.i_z_kg_m2 * s.r_radps * s.r_radps)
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
            max_surge_force_n: None,
            max_yaw_moment_nm: None,
        }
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
