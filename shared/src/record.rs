//! The exact text of `trajectory.csv` and `formation.csv` rows. Every process that writes rows
//! formats them here, with shortest round-trip f64 formatting (ryu), so a row is the same bytes
//! whichever process wrote it, and a user re-reading it gets the exact f64 back.

use crate::formation::FormationStep;
use crate::model::VehicleState;
use crate::orientation::OrientationOutput;
use nalgebra::Vector2;
use std::fmt::Write as _;

/// Header of `trajectory.csv`.
pub const TRAJECTORY_HEADER: &str =
    "t,id,x,y,psi,u,v,r,tau_x,tau_psi,psi_d,u1,u2,sat_tau_x,sat_tau_psi\n";

/// Header of `formation.csv` for N vehicles.
pub fn formation_header(n: usize) -> String {
    let mut h = String::from("t,qc_x,qc_y,qcd_x,qcd_y");
    for k in 1..n {
        let _ = write!(h, ",rho{k}_err_x,rho{k}_err_y");
    }
    h.push_str(",shape_error,center_error,n_active\n");
    h
}

fn num(out: &mut String, x: f64) {
    let mut b = ryu::Buffer::new();
    out.push_str(b.format(x));
}

fn sep_num(out: &mut String, x: f64) {
    out.push(',');
    num(out, x);
}

/// Appends one `trajectory.csv` row: the state at `t_s` and the input applied over [t, t + dt).
pub fn push_trajectory_row(
    out: &mut String,
    t_s: f64,
    vehicle_id: u32,
    x: &VehicleState,
    control: &OrientationOutput,
    command_mps2: Vector2<f64>,
) {
    num(out, t_s);
    let _ = write!(out, ",{vehicle_id}");
    for v in [x.x_m, x.y_m, x.psi_rad, x.u_mps, x.v_mps, x.r_radps] {
        sep_num(out, v);
    }
    for v in [
        control.inputs.surge_force_n,
        control.inputs.yaw_moment_nm,
        control.psi_d_rad,
        command_mps2.x,
        command_mps2.y,
    ] {
        sep_num(out, v);
    }
    let _ = writeln!(
        out,
        ",{},{}",
        u8::from(control.surge_saturated),
        u8::from(control.yaw_saturated)
    );
}

/// Appends one `formation.csv` row for a fleet of `n`: when fewer vehicles fly, the shape
/// columns hold the survivors' Jacobi vectors first and NaN for the rest.
pub fn push_formation_row(out: &mut String, t_s: f64, f: &FormationStep, n: usize) {
    num(out, t_s);
    for v in [
        f.center_m.x,
        f.center_m.y,
        f.reference.position_m.x,
        f.reference.position_m.y,
    ] {
        sep_num(out, v);
    }
    for k in 0..n.saturating_sub(1) {
        let e = f
            .rho_error_m
            .get(k)
            .copied()
            .unwrap_or(Vector2::new(f64::NAN, f64::NAN));
        sep_num(out, e.x);
        sep_num(out, e.y);
    }
    sep_num(out, f.shape_error_m);
    sep_num(out, f.center_error_m);
    let _ = writeln!(out, ",{}", f.commands_mps2.len());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip_exactly() {
        let mut s = String::new();
        for x in [0.1 + 0.2, 1e-300, -2.5e17, std::f64::consts::PI, 0.0] {
            s.clear();
            num(&mut s, x);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{s}");
        }
    }

    #[test]
    fn formation_header_has_one_pair_per_shape_vector() {
        assert_eq!(
            formation_header(3),
            "t,qc_x,qc_y,qcd_x,qcd_y,rho1_err_x,rho1_err_y,rho2_err_x,rho2_err_y,shape_error,center_error,n_active\n"
        );
    }
}
