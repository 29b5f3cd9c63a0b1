//! [`VehicleParams`]: the rigid-body, hydrodynamic and actuator parameters of one vehicle in
//! Fossen's 3-DOF horizontal form, and their validation ([`ParamError`]: positive definite M,
//! dissipative D, sane actuator limits). The presets are constructors ([`VehicleParams::odin`],
//! [`VehicleParams::remus100`], ...), the terms' forces in [`super::hull`] and
//! [`super::actuators`].
//!
//! Sign conventions are SNAME's: added-mass and damping coefficients are negative numbers.
//! Every term beyond the paper's eq. (3) defaults to zero, and with all of them zero the model
//! is exactly the paper's ([`VehicleParams::is_paper_form`]).

use super::actuators::Rudder;
use super::hull::{AddedMassCoriolis, Crossflow};
use serde::{Deserialize, Serialize};

/// Hydrodynamic, rigid-body and actuator parameters of one vehicle (Fossen 2011, sec. 6.5, the
/// 3-DOF horizontal model; the paper's eq. (3) is the case with the optional terms zero).
///
/// The mass matrix is M = M_RB + M_A with
/// `M = [[m - X_udot, 0, 0], [0, m - Y_vdot, m x_g - Y_rdot], [0, m x_g - N_vdot, I_z - N_rdot]]`,
/// which must be symmetric (Y_rdot = N_vdot) and positive definite. Damping is
/// `D(nu) = -diag(X_u f + X_u|u| |u|, Y_v f + Y_v|v| |v|, N_r + N_r|r| |r|)` with the fade
/// `f = exp(-k U)` (1 unless `linear_damping_fade_s_per_m` is set), plus an optional strip-theory
/// cross-flow drag ([`Crossflow`]); dissipative when every coefficient is <= 0. Body lift
/// (Y_uv, N_uv, Y_ur, N_ur) is not modelled.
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
    /// Yaw moment of inertia I_z about the body origin, kg m^2.
    pub i_z_kg_m2: f64,
    /// Yaw added mass N_rdot, kg m^2 (negative). Default 0.
    #[serde(default)]
    pub n_rdot_kg_m2: f64,
    /// Sway-yaw added mass Y_rdot, kg m (sway force per unit yaw acceleration). Default 0.
    #[serde(default)]
    pub y_rdot_kg_m: f64,
    /// Yaw-sway added mass N_vdot, kg m; equal to Y_rdot (M is symmetric). Default 0.
    #[serde(default)]
    pub n_vdot_kg_m: f64,
    /// Centre of gravity ahead of the body origin, x_g, m. Default 0.
    #[serde(default)]
    pub x_g_m: f64,
    /// Quadratic surge damping X_u|u|, kg/m (negative). Default 0.
    #[serde(default)]
    pub x_uu_kg_per_m: f64,
    /// Quadratic sway damping Y_v|v|, kg/m (negative). Default 0.
    #[serde(default)]
    pub y_vv_kg_per_m: f64,
    /// Quadratic yaw damping N_r|r|, kg m^2 (per rad^2, negative). Default 0.
    #[serde(default)]
    pub n_rr_kg_m2: f64,
    /// Optional actuator limit on forward thrust tau_x, N. `None`: unlimited.
    pub max_surge_force_n: Option<f64>,
    /// Optional limit on astern thrust -tau_x, N. `None`: the same as `max_surge_force_n`.
    #[serde(default)]
    pub max_reverse_force_n: Option<f64>,
    /// Optional actuator limit on |tau_psi|, N m. `None`: unlimited.
    pub max_yaw_moment_nm: Option<f64>,
    /// Fin-actuated yaw without a modelled rudder: |tau_psi| <= `fin_yaw_kg` U^2 (N m for the
    /// water speed U in m/s), so a vehicle at rest in the water has no yaw authority.
    /// `None`: thrusters, no speed dependence. Default none; refused beside `rudder` (which
    /// brings its own authority).
    #[serde(default)]
    pub fin_yaw_kg: Option<f64>,
    /// Which added-mass Coriolis terms act ([`AddedMassCoriolis`]). Default `kept`.
    #[serde(default)]
    pub added_mass_coriolis: AddedMassCoriolis,
    /// k of the fade `exp(-k U)` on the linear surge and sway damping X_u, Y_v (U the water
    /// speed), s/m: linear damping that vanishes at speed, where the quadratic drag takes over
    /// (Fossen's `remus100.py` uses 3). Default 0 (no fade).
    #[serde(default)]
    pub linear_damping_fade_s_per_m: f64,
    /// Cross-flow drag of the hull by strip theory ([`Crossflow`]). Default none.
    #[serde(default)]
    pub crossflow: Option<Crossflow>,
    /// A rudder: yaw authority from the water speed, with its sway force and drag
    /// ([`Rudder`]). Default none (the yaw moment is a pure moment).
    #[serde(default)]
    pub rudder: Option<Rudder>,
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
    /// An entry or minor of M (m - X_udot, m - Y_vdot, I_z - N_rdot, the sway-yaw block's
    /// determinant) is not positive: M is not positive definite.
    NonPositiveInertia {
        /// The field that makes it so.
        field: &'static str,
        /// Which inertia.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// Y_rdot and N_vdot differ: M would not be symmetric (and its kinetic energy not defined).
    Asymmetric {
        /// N_vdot.
        n_vdot: f64,
        /// Y_rdot.
        y_rdot: f64,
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
    /// Any other refusal of one field, with its reason.
    Invalid {
        /// The offending field name.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

impl ParamError {
    /// The parameter's field name.
    pub fn field(&self) -> &'static str {
        match self {
            Self::NotFinite { field, .. }
            | Self::NonPositiveInertia { field, .. }
            | Self::PositiveDamping { field, .. }
            | Self::BadLimit { field, .. }
            | Self::Invalid { field, .. } => field,
            Self::Asymmetric { .. } => "n_vdot_kg_m",
        }
    }

    /// What is wrong, without the field name.
    pub fn reason(&self) -> String {
        match self {
            Self::NotFinite { value, .. } => format!("must be finite, got {value}"),
            Self::NonPositiveInertia { what, value, .. } => format!("{what} = {value} must be > 0"),
            Self::Asymmetric { n_vdot, y_rdot } => {
                format!("{n_vdot} must equal y_rdot_kg_m = {y_rdot} (the mass matrix is symmetric)")
            }
            Self::PositiveDamping { value, .. } => {
                format!("{value} must be <= 0 (SNAME damping coefficients are negative)")
            }
            Self::BadLimit { value, .. } => format!("{value} must be a positive finite number"),
            Self::Invalid { reason, .. } => reason.clone(),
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
    /// True if every term beyond the paper's eq. (3) is zero: the model (and the logs) are the
    /// paper's exactly, computed by the paper's expressions.
    pub fn is_paper_form(&self) -> bool {
        [
            self.n_rdot_kg_m2,
            self.y_rdot_kg_m,
            self.n_vdot_kg_m,
            self.x_g_m,
            self.x_uu_kg_per_m,
            self.y_vv_kg_per_m,
            self.n_rr_kg_m2,
            self.linear_damping_fade_s_per_m,
        ]
        .iter()
        .all(|&c| c == 0.0)
            && self.added_mass_coriolis == AddedMassCoriolis::Kept
            && self.crossflow.is_none()
            && self.rudder.is_none()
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
            ("n_rdot_kg_m2", self.n_rdot_kg_m2),
            ("y_rdot_kg_m", self.y_rdot_kg_m),
            ("n_vdot_kg_m", self.n_vdot_kg_m),
            ("x_g_m", self.x_g_m),
            ("x_uu_kg_per_m", self.x_uu_kg_per_m),
            ("y_vv_kg_per_m", self.y_vv_kg_per_m),
            ("n_rr_kg_m2", self.n_rr_kg_m2),
            (
                "linear_damping_fade_s_per_m",
                self.linear_damping_fade_s_per_m,
            ),
        ];
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(ParamError::NotFinite { field, value });
            }
        }
        if self.mass_kg <= 0.0 {
            return Err(ParamError::NonPositiveInertia {
                field: "mass_kg",
                what: "m",
                value: self.mass_kg,
            });
        }
        if self.i_z_kg_m2 <= 0.0 {
            return Err(ParamError::NonPositiveInertia {
                field: "i_z_kg_m2",
                what: "I_z",
                value: self.i_z_kg_m2,
            });
        }
        if self.n_vdot_kg_m != self.y_rdot_kg_m {
            return Err(ParamError::Asymmetric {
                n_vdot: self.n_vdot_kg_m,
                y_rdot: self.y_rdot_kg_m,
            });
        }
        // Sylvester's criterion on M: its leading minors are positive.
        for (field, what, value) in [
            ("x_udot_kg", "m - X_udot", self.surge_inertia_kg()),
            ("y_vdot_kg", "m - Y_vdot", self.sway_inertia_kg()),
            ("n_rdot_kg_m2", "I_z - N_rdot", self.yaw_inertia_kg_m2()),
            (
                "y_rdot_kg_m",
                "(m - Y_vdot)(I_z - N_rdot) - (m x_g - Y_rdot)^2",
                self.sway_yaw_determinant(),
            ),
        ] {
            if value <= 0.0 {
                return Err(ParamError::NonPositiveInertia { field, what, value });
            }
        }
        for (field, value) in [
            ("x_u_kg_per_s", self.x_u_kg_per_s),
            ("y_v_kg_per_s", self.y_v_kg_per_s),
            ("n_r_kg_m2_per_s", self.n_r_kg_m2_per_s),
            ("x_uu_kg_per_m", self.x_uu_kg_per_m),
            ("y_vv_kg_per_m", self.y_vv_kg_per_m),
            ("n_rr_kg_m2", self.n_rr_kg_m2),
        ] {
            if value > 0.0 {
                return Err(ParamError::PositiveDamping { field, value });
            }
        }
        if self.linear_damping_fade_s_per_m < 0.0 {
            return Err(ParamError::Invalid {
                field: "linear_damping_fade_s_per_m",
                reason: format!(
                    "{} must be >= 0 (a negative fade would grow the damping without bound)",
                    self.linear_damping_fade_s_per_m
                ),
            });
        }
        self.validate_limits()?;
        if let Some(c) = &self.crossflow {
            c.validate()?;
        }
        if let Some(r) = &self.rudder {
            r.validate()?;
        }
        Ok(())
    }

    /// The actuator limits: positive and finite, and one source of yaw authority.
    fn validate_limits(&self) -> Result<(), ParamError> {
        if self.rudder.is_some() && self.fin_yaw_kg.is_some() {
            return Err(ParamError::Invalid {
                field: "fin_yaw_kg",
                reason: "a vehicle with a `rudder` takes its yaw authority from it; leave \
                         fin_yaw_kg out"
                    .to_owned(),
            });
        }
        for (field, limit) in [
            ("max_surge_force_n", self.max_surge_force_n),
            ("max_reverse_force_n", self.max_reverse_force_n),
            ("max_yaw_moment_nm", self.max_yaw_moment_nm),
            ("fin_yaw_kg", self.fin_yaw_kg),
        ] {
            if let Some(value) = limit {
                if !(value.is_finite() && value > 0.0) {
                    return Err(ParamError::BadLimit { field, value });
                }
            }
        }
        Ok(())
    }

    /// m11 = m - X_udot, kg: the surge entry of M (and of M_1, eq. 11).
    pub fn surge_inertia_kg(&self) -> f64 {
        self.mass_kg - self.x_udot_kg
    }

    /// m22 = m - Y_vdot, kg: the sway entry of M.
    pub fn sway_inertia_kg(&self) -> f64 {
        self.mass_kg - self.y_vdot_kg
    }

    /// m33 = I_z - N_rdot, kg m^2: the yaw entry of M.
    pub fn yaw_inertia_kg_m2(&self) -> f64 {
        self.i_z_kg_m2 - self.n_rdot_kg_m2
    }

    /// m23 = m32 = m x_g - Y_rdot, kg m: the sway-yaw coupling of M.
    pub fn sway_yaw_inertia_kg_m(&self) -> f64 {
        self.mass_kg * self.x_g_m - self.y_rdot_kg_m
    }

    /// m22 m33 - m23^2: the determinant of M's sway-yaw block.
    pub fn sway_yaw_determinant(&self) -> f64 {
        let m23 = self.sway_yaw_inertia_kg_m();
        self.sway_inertia_kg() * self.yaw_inertia_kg_m2() - m23 * m23
    }

    /// The Munk moment coefficient X_udot - Y_vdot, kg, of the yaw row's `-(X_udot - Y_vdot) u v`
    /// (eq. 10): zero when the added-mass Coriolis terms are dropped.
    pub fn munk_coefficient_kg(&self) -> f64 {
        match self.added_mass_coriolis {
            AddedMassCoriolis::Kept => self.x_udot_kg - self.y_vdot_kg,
            AddedMassCoriolis::Dropped => 0.0,
        }
    }

    /// a X_u = X_u / (m - X_udot), 1/s: the surge drag rate, the `a X_u` of eq. (30)-(44).
    pub fn surge_drag_rate_per_s(&self) -> f64 {
        self.x_u_kg_per_s / self.surge_inertia_kg()
    }

    /// The thrust interval [-astern, forward], N (infinite where unlimited).
    pub fn surge_force_range_n(&self) -> (f64, f64) {
        let forward = self.max_surge_force_n.unwrap_or(f64::INFINITY);
        let astern = self.max_reverse_force_n.unwrap_or(forward);
        (-astern, forward)
    }

    /// The largest |tau_psi| available at the water speed `water_speed_mps`, N m: the yaw
    /// limit, and for a fin-actuated vehicle its authority `k U^2` (zero at rest in the water:
    /// `fin_yaw_kg`, or the rudder's [`Rudder::authority_kg`]). `None`: unlimited.
    pub fn yaw_moment_limit_nm(&self, water_speed_mps: f64) -> Option<f64> {
        let authority = self.rudder.map(|r| r.authority_kg()).or(self.fin_yaw_kg);
        let fin = authority.map(|c| c * water_speed_mps * water_speed_mps);
        match (self.max_yaw_moment_nm, fin) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}
