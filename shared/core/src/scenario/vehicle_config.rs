//! The vehicle tables of a scenario: [`ModelConfig`] (a preset, explicit parameters of the
//! general model, or a preset with fields overridden), [`AutopilotConfig`] (a vehicle's own
//! orientation loop settings) and their resolution into [`VehicleParams`].

use crate::model::{AddedMassCoriolis, Crossflow, Rudder, VehicleParams};
use crate::orientation::{HeadingCompensation, HeadingReference};
use serde::{Deserialize, Serialize};

/// A named vehicle model preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// The ODIN vehicle of Section V (ERRATA item 1).
    Odin,
    /// A REMUS 100 as Fossen's `remus100.py` models it, see [`VehicleParams::remus100`].
    Remus100,
}

/// A vehicle model table: a preset, explicit fields, or a preset with fields overridden.
/// Without a preset the seven fields of the paper's eq. (3) are required; the terms of the
/// general model default to 0 and the limits to none. Units and signs: [`VehicleParams`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Preset to start from: `odin` or `remus100`. Default: `odin` for the fleet model, none
    /// (the fleet's model) for a per-vehicle override.
    pub preset: Option<Preset>,
    /// m, kg.
    pub mass_kg: Option<f64>,
    /// X_udot, kg (negative).
    pub x_udot_kg: Option<f64>,
    /// Y_vdot, kg (negative).
    pub y_vdot_kg: Option<f64>,
    /// X_u, kg/s (negative).
    pub x_u_kg_per_s: Option<f64>,
    /// Y_v, kg/s (negative).
    pub y_v_kg_per_s: Option<f64>,
    /// N_r, kg m^2/s (negative).
    pub n_r_kg_m2_per_s: Option<f64>,
    /// I_z, kg m^2.
    pub i_z_kg_m2: Option<f64>,
    /// N_rdot, kg m^2 (negative). Default 0.
    pub n_rdot_kg_m2: Option<f64>,
    /// Y_rdot, kg m. Default 0.
    pub y_rdot_kg_m: Option<f64>,
    /// N_vdot, kg m; must equal Y_rdot. Default 0.
    pub n_vdot_kg_m: Option<f64>,
    /// x_g, m (centre of gravity ahead of the origin). Default 0.
    pub x_g_m: Option<f64>,
    /// X_u|u|, kg/m (negative). Default 0.
    pub x_uu_kg_per_m: Option<f64>,
    /// Y_v|v|, kg/m (negative). Default 0.
    pub y_vv_kg_per_m: Option<f64>,
    /// N_r|r|, kg m^2 (negative). Default 0.
    pub n_rr_kg_m2: Option<f64>,
    /// Limit on forward thrust tau_x, N. Default: the preset's (none for `odin`, 39.8 N for
    /// `remus100`).
    pub max_surge_force_n: Option<f64>,
    /// Limit on astern thrust -tau_x, N. Default: `max_surge_force_n`.
    pub max_reverse_force_n: Option<f64>,
    /// Limit on |tau_psi|, N m. Default: none.
    pub max_yaw_moment_nm: Option<f64>,
    /// Fin-actuated yaw without a rudder model, |tau_psi| <= fin_yaw_kg U^2 (N m, U the water
    /// speed in m/s). Default: none. Refused with a `rudder`.
    pub fin_yaw_kg: Option<f64>,
    /// `kept` (C = C_RB + C_A, the Munk moment in yaw) or `dropped` (C = C_RB, as Fossen's
    /// `remus100.py`). Default: the preset's (`kept` for `odin`, `dropped` for `remus100`).
    pub added_mass_coriolis: Option<AddedMassCoriolis>,
    /// k of the fade exp(-k U) on X_u and Y_v, s/m (>= 0). Default: the preset's (0 for
    /// `odin`, 3 for `remus100`).
    pub linear_damping_fade_s_per_m: Option<f64>,
    /// Strip-theory cross-flow drag: `{ length_m, draft_m, drag_coefficient }`. Default: the
    /// preset's (none for `odin`; 1.6 m, 0.19 m, 1.1977 for `remus100`).
    pub crossflow: Option<Crossflow>,
    /// A rudder: `{ x_m, lift_kg_per_m, max_angle_rad }` (position, m, negative aft; 1/2 rho
    /// A_r C_L, kg/m; largest deflection, rad). Default: the preset's (none for `odin`;
    /// -0.8 m, 3.411 kg/m, 15 degrees for `remus100`).
    pub rudder: Option<Rudder>,
}

/// A vehicle's own orientation loop settings, overriding `[control]`'s (each field optional).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AutopilotConfig {
    /// Heading gain k_1^psi of eq. (50), 1/s^2.
    pub heading_k1_per_s2: Option<f64>,
    /// Heading gain k_2^psi of eq. (50), 1/s.
    pub heading_k2_per_s: Option<f64>,
    /// `none`, `munk` or `model` (see `[control]`).
    pub heading_compensation: Option<HeadingCompensation>,
    /// The desired heading's reference model (see `[control]`); `false` is not a value: leave
    /// it out to keep the fleet's.
    pub heading_reference: Option<HeadingReference>,
    /// The least speed through the water, m/s (see `[control]`).
    pub min_water_speed_mps: Option<f64>,
}

/// Resolves a model table against a preset (fleet) or a base model (per-vehicle override).
/// Errors are (field, message).
pub(super) fn resolve_model(
    m: &ModelConfig,
    default_preset: Option<Preset>,
    base: Option<&VehicleParams>,
) -> Result<VehicleParams, (String, String)> {
    let start = match (m.preset.or(default_preset), base) {
        (Some(Preset::Odin), _) => Some(VehicleParams::odin()),
        (Some(Preset::Remus100), _) => Some(VehicleParams::remus100()),
        (None, Some(b)) => Some(*b),
        (None, None) => None,
    };
    let s = start.as_ref();
    let pick = |name: &str, given: Option<f64>, from: fn(&VehicleParams) -> f64| {
        given.or(s.map(from)).ok_or_else(|| {
            (
                name.to_owned(),
                "required when no preset is given".to_owned(),
            )
        })
    };
    // The general model's terms are zero unless given (or in the preset).
    let extra =
        |given: Option<f64>, from: fn(&VehicleParams) -> f64| given.or(s.map(from)).unwrap_or(0.0);
    let limit =
        |given: Option<f64>, from: fn(&VehicleParams) -> Option<f64>| given.or(s.and_then(from));
    let p = VehicleParams {
        mass_kg: pick("mass_kg", m.mass_kg, |p| p.mass_kg)?,
        x_udot_kg: pick("x_udot_kg", m.x_udot_kg, |p| p.x_udot_kg)?,
        y_vdot_kg: pick("y_vdot_kg", m.y_vdot_kg, |p| p.y_vdot_kg)?,
        x_u_kg_per_s: pick("x_u_kg_per_s", m.x_u_kg_per_s, |p| p.x_u_kg_per_s)?,
        y_v_kg_per_s: pick("y_v_kg_per_s", m.y_v_kg_per_s, |p| p.y_v_kg_per_s)?,
        n_r_kg_m2_per_s: pick("n_r_kg_m2_per_s", m.n_r_kg_m2_per_s, |p| p.n_r_kg_m2_per_s)?,
        i_z_kg_m2: pick("i_z_kg_m2", m.i_z_kg_m2, |p| p.i_z_kg_m2)?,
        n_rdot_kg_m2: extra(m.n_rdot_kg_m2, |p| p.n_rdot_kg_m2),
        y_rdot_kg_m: extra(m.y_rdot_kg_m, |p| p.y_rdot_kg_m),
        n_vdot_kg_m: extra(m.n_vdot_kg_m, |p| p.n_vdot_kg_m),
        x_g_m: extra(m.x_g_m, |p| p.x_g_m),
        x_uu_kg_per_m: extra(m.x_uu_kg_per_m, |p| p.x_uu_kg_per_m),
        y_vv_kg_per_m: extra(m.y_vv_kg_per_m, |p| p.y_vv_kg_per_m),
        n_rr_kg_m2: extra(m.n_rr_kg_m2, |p| p.n_rr_kg_m2),
        max_surge_force_n: limit(m.max_surge_force_n, |p| p.max_surge_force_n),
        max_reverse_force_n: limit(m.max_reverse_force_n, |p| p.max_reverse_force_n),
        max_yaw_moment_nm: limit(m.max_yaw_moment_nm, |p| p.max_yaw_moment_nm),
        fin_yaw_kg: limit(m.fin_yaw_kg, |p| p.fin_yaw_kg),
        added_mass_coriolis: m
            .added_mass_coriolis
            .or(s.map(|p| p.added_mass_coriolis))
            .unwrap_or_default(),
        linear_damping_fade_s_per_m: extra(m.linear_damping_fade_s_per_m, |p| {
            p.linear_damping_fade_s_per_m
        }),
        crossflow: m.crossflow.or(s.and_then(|p| p.crossflow)),
        rudder: m.rudder.or(s.and_then(|p| p.rudder)),
    };
    p.validate()
        .map_err(|e| (e.field().to_owned(), e.reason()))?;
    Ok(p)
}
