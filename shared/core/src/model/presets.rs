//! The vehicle presets: ODIN as the paper gives it ([`VehicleParams::odin`]) and the REMUS 100
//! of Fossen's `remus100.py` in the horizontal plane ([`VehicleParams::remus100`]), each
//! coefficient computed where its source computes it and cited on its line.

use super::actuators::Rudder;
use super::hull::{AddedMassCoriolis, Crossflow, WATER_DENSITY_KG_PER_M3};
use super::params::VehicleParams;
use std::f64::consts::PI;

/// Fossen's REMUS 100 hull (`remus100.py`, Python Vehicle Simulator, after Fossen 2021,
/// sec. 8.4.2): a prolate spheroid of length 1.6 m and diameter 0.19 m.
const REMUS_LENGTH_M: f64 = 1.6;
/// Its diameter, m.
const REMUS_DIAMETER_M: f64 = 0.19;

/// Lamb's k-factors of a prolate spheroid with semi-axes a > b: (k1, k2, k') for surge, sway
/// and yaw added mass (Fossen 2021, sec. 8.4.2; `remus100.py`, "Lamb's k-factors").
fn lamb_k_factors(a: f64, b: f64) -> (f64, f64, f64) {
    let e = (1.0 - (b / a).powi(2)).sqrt();
    let log = ((1.0 + e) / (1.0 - e)).ln();
    let alpha_0 = (2.0 * (1.0 - e * e) / e.powi(3)) * (0.5 * log - e);
    let beta_0 = 1.0 / (e * e) - (1.0 - e * e) / (2.0 * e.powi(3)) * log;
    let k1 = alpha_0 / (2.0 - alpha_0);
    let k2 = beta_0 / (2.0 - beta_0);
    let k_prime = e.powi(4) * (beta_0 - alpha_0)
        / ((2.0 - e * e) * (2.0 * e * e - (2.0 - e * e) * (beta_0 - alpha_0)));
    (k1, k2, k_prime)
}

impl VehicleParams {
    /// The ODIN vehicle of Section V as corrected in ERRATA item 1.
    ///
    /// ```
    /// use approx::assert_relative_eq;
    /// let odin = shoal_core::model::VehicleParams::odin();
    /// // a X_u = -100 / 187.5 (ERRATA item 8).
    /// assert_relative_eq!(odin.surge_drag_rate_per_s(), -0.533_333_333, epsilon = 1e-9);
    /// assert!(odin.is_paper_form());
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
            ..Self::zero_extras()
        }
    }

    /// A REMUS 100 as Fossen's `remus100.py` models it (Python Vehicle Simulator, commit
    /// c717e07; Fossen 2021, sec. 8.4.2), reduced to the horizontal plane: the same masses,
    /// added masses, damping, Coriolis treatment and rudder. Its figures (`shoal model
    /// remus100`): cruise eigenvalues -1.0, -0.57, -0.0006 1/s at 1.5 m/s, 13.8 N to hold
    /// 1.5 m/s. The thrust limit is the drag at the top speed of Fossen's propeller.
    ///
    /// ```
    /// let remus = shoal_core::model::VehicleParams::remus100();
    /// assert!(remus.validate().is_ok() && !remus.is_paper_form());
    /// // A 31.0 kg spheroid with Lamb's added masses.
    /// assert!((remus.mass_kg - 31.029).abs() < 1e-3);
    /// assert!((remus.sway_inertia_kg() - 60.467).abs() < 1e-3);
    /// ```
    pub fn remus100() -> Self {
        let rho = WATER_DENSITY_KG_PER_M3;
        let (a, b) = (REMUS_LENGTH_M / 2.0, REMUS_DIAMETER_M / 2.0);
        // remus100.py: "m = 4/3 * math.pi * self.rho * a * b**2" (neutrally buoyant spheroid).
        let m = 4.0 / 3.0 * PI * rho * a * b * b;
        // remus100.py: "Iy = (1/5) * m * (a**2 + b**2)", "Iz = Iy".
        let i_z = 0.2 * m * (a * a + b * b);
        let (k1, k2, k_prime) = lamb_k_factors(a, b);
        // remus100.py: "MA = np.diag([m*k1, m*k2, m*k2, MA_44, k_prime*Iy, k_prime*Iy])".
        let (x_udot, y_vdot, n_rdot) = (-m * k1, -m * k2, -k_prime * i_z);
        // remus100.py: "D = diag(M[0][0] / T_surge, M[1][1] / T_sway, ..., M[5][5] / T_yaw)"
        // with T_surge = T_sway = 20 s, T_yaw = 1 s; surge and sway fade by exp(-3 U_r).
        let (t_surge_s, t_sway_s, t_yaw_s) = (20.0, 20.0, 1.0);
        // remus100.py: "Cd = 0.42 # from Allen et al. (2000)", drag 1/2 rho Cd (pi b^2) U_r^2.
        let axial_drag_kg_per_m = -0.5 * rho * 0.42 * PI * b * b;
        Self {
            mass_kg: m,
            x_udot_kg: x_udot,
            y_vdot_kg: y_vdot,
            x_u_kg_per_s: -(m - x_udot) / t_surge_s,
            y_v_kg_per_s: -(m - y_vdot) / t_sway_s,
            n_r_kg_m2_per_s: -(i_z - n_rdot) / t_yaw_s,
            i_z_kg_m2: i_z,
            n_rdot_kg_m2: n_rdot,
            x_uu_kg_per_m: axial_drag_kg_per_m,
            // remus100.py: "CA[5][0] = 0 # Munk moment in yaw", CA[0][5], CA[5][1], CA[1][5] too.
            added_mass_coriolis: AddedMassCoriolis::Dropped,
            // remus100.py: "D[0][0] = D[0][0] * math.exp(-3*U_r)", and D[1][1].
            linear_damping_fade_s_per_m: 3.0,
            // remus100.py: "crossFlowDrag(self.L, self.diam, self.diam, nu_r)"; gnc.py's
            // Hoerner(B, T) at B / 2T = 0.5 interpolates its table to 1.1977.
            crossflow: Some(Crossflow {
                length_m: REMUS_LENGTH_M,
                draft_m: REMUS_DIAMETER_M,
                drag_coefficient: 1.197_728_834_355_828,
            }),
            // remus100.py: "S_fin = 0.00665", "A_r = 2 * S_fin", "CL_delta_r = 0.5",
            // "x_r = -a", "deltaMax_r = 15 * D2R"; Y_r = -1/2 rho U_rh^2 A_r CL_delta_r delta_r.
            rudder: Some(Rudder {
                x_m: -a,
                lift_kg_per_m: 0.5 * rho * 2.0 * 0.006_65 * 0.5,
                max_angle_rad: 15.0_f64.to_radians(),
            }),
            // The drag at 2.55 m/s, the top speed of remus100.py's propeller at its 1525 rpm
            // limit ((1 - t) X_prop(n_max, U) = drag, t = 0.1, Wageningen K_T of the file):
            // 39.8 N. Below top speed the propeller could give more; the limit is the thrust
            // that holds the top speed. Astern the same.
            max_surge_force_n: Some(39.8),
            ..Self::zero_extras()
        }
    }

    /// All-zero optional terms and no limits (the base of the presets).
    fn zero_extras() -> Self {
        Self {
            mass_kg: 0.0,
            x_udot_kg: 0.0,
            y_vdot_kg: 0.0,
            x_u_kg_per_s: 0.0,
            y_v_kg_per_s: 0.0,
            n_r_kg_m2_per_s: 0.0,
            i_z_kg_m2: 0.0,
            n_rdot_kg_m2: 0.0,
            y_rdot_kg_m: 0.0,
            n_vdot_kg_m: 0.0,
            x_g_m: 0.0,
            x_uu_kg_per_m: 0.0,
            y_vv_kg_per_m: 0.0,
            n_rr_kg_m2: 0.0,
            max_surge_force_n: None,
            max_reverse_force_n: None,
            max_yaw_moment_nm: None,
            fin_yaw_kg: None,
            added_mass_coriolis: AddedMassCoriolis::Kept,
            linear_damping_fade_s_per_m: 0.0,
            crossflow: None,
            rudder: None,
        }
    }
}
