//! The hull's forces in the horizontal plane, on the velocity relative to the water: the
//! Coriolis-centripetal terms `-C(nu) nu` ([`coriolis_forces`], with the choice of
//! [`AddedMassCoriolis`]) and the damping `-D(nu) nu` ([`damping_forces`]: linear, optionally
//! fading with speed, quadratic, and the strip-theory cross-flow drag of [`Crossflow`]).

use super::params::{ParamError, VehicleParams};
use serde::{Deserialize, Serialize};

/// Density of sea water, kg/m^3 (Fossen's `rho` in the MSS and Python Vehicle Simulator).
pub const WATER_DENSITY_KG_PER_M3: f64 = 1026.0;

/// Which added-mass Coriolis terms C_A(nu) the model keeps in the horizontal plane.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AddedMassCoriolis {
    /// All of them: C = C_RB + C_A of the whole M (Fossen's `m2c`), with the Munk moment
    /// `-(X_udot - Y_vdot) u v` in yaw (eq. 10). The paper's form.
    #[default]
    Kept,
    /// None: C = C_RB only, as Fossen's `remus100.py` does (it sets C_A's surge, sway and yaw
    /// entries to zero: without the hull's and fins' lift the Munk moment would make a torpedo
    /// unstable running straight).
    Dropped,
}

/// Cross-flow drag by strip theory (Fossen 2021, sec. 6.7; his `crossFlowDrag`): along a hull
/// of length L and draft T, with the 2-D drag coefficient C_d of its section,
/// `Y = -1/2 rho T C_d sum |v + x r| (v + x r) dx`, `N = -1/2 rho T C_d sum x |v + x r| (v + x r) dx`,
/// over Fossen's 21 strips `x = -L/2 + i L/20`, i = 0..20, each L/20 long.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Crossflow {
    /// Hull length L, m.
    pub length_m: f64,
    /// Draft T (the section's height across the flow; a torpedo's diameter), m.
    pub draft_m: f64,
    /// 2-D cross-flow drag coefficient C_d of the section (Hoerner's curve: 1.1977 for a
    /// circle, Fossen's `Hoerner(B, T)` at B / 2T = 0.5).
    pub drag_coefficient: f64,
}

impl Crossflow {
    /// Fossen's number of strips less one (`n = 20`; his loop takes 21).
    const STRIPS: u32 = 20;

    /// The cross-flow sway force and yaw moment (N, N m) at the relative sway velocity
    /// `v_mps` and yaw rate `r_radps`.
    pub fn forces(&self, v_mps: f64, r_radps: f64) -> [f64; 2] {
        let dx = self.length_m / f64::from(Self::STRIPS);
        let k = 0.5 * WATER_DENSITY_KG_PER_M3 * self.draft_m * self.drag_coefficient * dx;
        let (mut y, mut n) = (0.0, 0.0);
        for i in 0..=Self::STRIPS {
            let x = -0.5 * self.length_m + f64::from(i) * dx;
            let w = v_mps + x * r_radps;
            let q = w.abs() * w;
            y -= k * q;
            n -= k * x * q;
        }
        [y, n]
    }

    /// Each field positive and finite.
    pub fn validate(&self) -> Result<(), ParamError> {
        for (field, value) in [
            ("crossflow.length_m", self.length_m),
            ("crossflow.draft_m", self.draft_m),
            ("crossflow.drag_coefficient", self.drag_coefficient),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ParamError::Invalid {
                    field,
                    reason: format!("{value} must be a positive finite number"),
                });
            }
        }
        Ok(())
    }
}

/// The Coriolis-centripetal forces `-C(nu) nu` (surge N, sway N, yaw N m) with Fossen's C(nu)
/// of a symmetric M (his `m2c`): `c13 = -(m22 v + m23 r)`, `c23 = m11 u`,
/// `C = [[0, 0, c13], [0, 0, c23], [-c13, -c23, 0]]`, so `C nu = (c13 r, c23 r, -c13 u - c23 v)`;
/// M = M_RB + M_A, or M_RB alone when the added-mass terms are [`AddedMassCoriolis::Dropped`].
/// C is skew-symmetric, so it does no work: `nu . C nu = 0`.
pub fn coriolis_forces(p: &VehicleParams, u: f64, v: f64, r: f64) -> [f64; 3] {
    let (m11, m22, m23) = match p.added_mass_coriolis {
        AddedMassCoriolis::Kept => (
            p.surge_inertia_kg(),
            p.sway_inertia_kg(),
            p.sway_yaw_inertia_kg_m(),
        ),
        AddedMassCoriolis::Dropped => (p.mass_kg, p.mass_kg, p.mass_kg * p.x_g_m),
    };
    let c13 = -(m22 * v + m23 * r);
    let c23 = m11 * u;
    [-c13 * r, -c23 * r, c13 * u + c23 * v]
}

/// The damping forces `-D(nu) nu` (surge N, sway N, yaw N m):
/// `(X_u f u + X_u|u| |u| u, Y_v f v + Y_v|v| |v| v + Y_cf, N_r r + N_r|r| |r| r + N_cf)` with the
/// fade `f = exp(-k sqrt(u^2 + v^2))` and the cross-flow terms of [`Crossflow`]. Every term
/// takes energy out: `nu . (-D(nu) nu) <= 0`.
pub fn damping_forces(p: &VehicleParams, u: f64, v: f64, r: f64) -> [f64; 3] {
    let fade = if p.linear_damping_fade_s_per_m == 0.0 {
        1.0
    } else {
        (-p.linear_damping_fade_s_per_m * u.hypot(v)).exp()
    };
    let mut f = [
        (p.x_u_kg_per_s * fade + p.x_uu_kg_per_m * u.abs()) * u,
        (p.y_v_kg_per_s * fade + p.y_vv_kg_per_m * v.abs()) * v,
        (p.n_r_kg_m2_per_s + p.n_rr_kg_m2 * r.abs()) * r,
    ];
    if let Some(c) = &p.crossflow {
        let [y, n] = c.forces(v, r);
        f[1] += y;
        f[2] += n;
    }
    f
}
