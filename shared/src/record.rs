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

/// One `trajectory.csv` row as a vehicle process logs it: the values themselves, fixed-size,
/// `#[repr(C)]`, 112 bytes without padding. Vehicle processes append these to their part
/// files and the launcher formats them ([`push_trajectory_row`]) when it merges the parts:
/// formatting 15 shortest-round-trip numbers per step was the largest share of a vehicle's
/// tick (its code runs cold in each of the fleet's processes on a shared CPU: at N = 64 a
/// lockstep fleet ran ~2x the ticks/s without it).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryRecord {
    /// Simulation time of the state, s.
    pub t_s: f64,
    /// The state at `t_s`: x, y (m), psi (rad), u, v (m/s), r (rad/s).
    pub state: [f64; 6],
    /// Surge force held over [t, t + dt), N.
    pub surge_force_n: f64,
    /// Yaw moment held over [t, t + dt), N m.
    pub yaw_moment_nm: f64,
    /// Desired heading psi_d, rad.
    pub psi_d_rad: f64,
    /// Commanded u_i1, m/s^2.
    pub u1_mps2: f64,
    /// Commanded u_i2, m/s^2.
    pub u2_mps2: f64,
    /// Vehicle id.
    pub vehicle_id: u32,
    /// Bit 0: surge force saturated; bit 1: yaw moment saturated.
    pub saturated: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// [`TrajectoryRecord::COMMITTED`] in a complete record: written last, so a record cut by
    /// its writer's death (or the zeroed tail of a file) is never taken for a row.
    pub commit: u32,
}

const _: () = assert!(std::mem::size_of::<TrajectoryRecord>() == TrajectoryRecord::BYTES);

impl TrajectoryRecord {
    /// Size in a part file, bytes.
    pub const BYTES: usize = 112;
    /// Byte offset of `commit`.
    pub const COMMIT_OFFSET: usize = 108;
    /// The `commit` word of a complete record ("SHRW").
    pub const COMMITTED: u32 = u32::from_le_bytes(*b"SHRW");

    /// The row of vehicle `vehicle_id` at `t_s`: its state and the input applied over
    /// [t, t + dt) for the command `command_mps2` (committed).
    pub fn new(
        t_s: f64,
        vehicle_id: u32,
        x: &VehicleState,
        control: &OrientationOutput,
        command_mps2: Vector2<f64>,
    ) -> Self {
        Self {
            t_s,
            state: [x.x_m, x.y_m, x.psi_rad, x.u_mps, x.v_mps, x.r_radps],
            surge_force_n: control.inputs.surge_force_n,
            yaw_moment_nm: control.inputs.yaw_moment_nm,
            psi_d_rad: control.psi_d_rad,
            u1_mps2: command_mps2.x,
            u2_mps2: command_mps2.y,
            vehicle_id,
            saturated: u32::from(control.surge_saturated) | (u32::from(control.yaw_saturated) << 1),
            reserved: 0,
            commit: Self::COMMITTED,
        }
    }

    /// The vehicle state it holds.
    pub fn vehicle_state(&self) -> VehicleState {
        let [x_m, y_m, psi_rad, u_mps, v_mps, r_radps] = self.state;
        VehicleState {
            x_m,
            y_m,
            psi_rad,
            u_mps,
            v_mps,
            r_radps,
        }
    }

    /// Its bytes as laid out in memory (and in a part file).
    pub fn as_bytes(&self) -> &[u8] {
        // SAFETY: #[repr(C)], Copy, f64 and u32 fields laid out without padding (12 x 8 then
        // 4 x 4 bytes, size asserted above): every byte is initialised.
        unsafe { std::slice::from_raw_parts((self as *const Self).cast::<u8>(), Self::BYTES) }
    }

    /// The record at the start of `bytes`, if `bytes` holds a complete, committed one.
    pub fn read(bytes: &[u8]) -> Option<Self> {
        let b = bytes.get(..Self::BYTES)?;
        // SAFETY: the length is checked and every bit pattern is a valid f64 / u32.
        let r = unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<Self>()) };
        (r.commit == Self::COMMITTED).then_some(r)
    }

    /// The complete records at the start of a part file's bytes, up to the first that is not.
    pub fn read_all(bytes: &[u8]) -> impl Iterator<Item = Self> + '_ {
        bytes.chunks(Self::BYTES).map_while(Self::read)
    }
}

/// Appends one `trajectory.csv` row: the state at `t` and the input applied over [t, t + dt).
pub fn push_trajectory_row(out: &mut String, r: &TrajectoryRecord) {
    num(out, r.t_s);
    let _ = write!(out, ",{}", r.vehicle_id);
    for v in r.state {
        sep_num(out, v);
    }
    for v in [
        r.surge_force_n,
        r.yaw_moment_nm,
        r.psi_d_rad,
        r.u1_mps2,
        r.u2_mps2,
    ] {
        sep_num(out, v);
    }
    let _ = writeln!(out, ",{},{}", r.saturated & 1, (r.saturated >> 1) & 1);
}

/// Bytes of the trajectory records of a vehicle that logs `rows` rows.
pub fn trajectory_bytes(rows: u64) -> usize {
    usize::try_from(rows)
        .unwrap_or(usize::MAX)
        .saturating_mul(TrajectoryRecord::BYTES)
}

/// An upper estimate of the bytes of `rows` `formation.csv` rows for a fleet of `n`: every
/// number at its longest shortest-round-trip text (24 bytes, `-1.2345678901234567e-100`) and
/// its separator.
pub fn formation_bytes_estimate(rows: u64, n: usize) -> usize {
    let numbers_per_row = 2 * n.max(1) + 6;
    usize::try_from(rows)
        .unwrap_or(usize::MAX)
        .saturating_mul(numbers_per_row * 25)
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
    fn the_formation_estimate_bounds_its_longest_rows() {
        for n in [1usize, 2, 3, 6, 64, 256] {
            // The longest numbers there are: 17 significant digits and a 3-digit exponent.
            for v in [-1.234_567_890_123_456_7e-100, -f64::MAX, f64::NAN, -0.1] {
                let step = FormationStep {
                    center_m: Vector2::new(v, v),
                    reference: crate::trajectory::CenterReference {
                        position_m: Vector2::new(v, v),
                        velocity_mps: Vector2::zeros(),
                        acceleration_mps2: Vector2::zeros(),
                    },
                    rho_error_m: vec![Vector2::new(v, v); n.saturating_sub(1)],
                    shape_error_m: v,
                    center_error_m: v,
                    commands_mps2: vec![Vector2::new(v, v); n],
                };
                let mut line = String::new();
                push_formation_row(&mut line, v, &step, n);
                push_formation_row(&mut line, v, &step, n);
                assert!(
                    line.len() <= formation_bytes_estimate(2, n),
                    "n = {n}, {v}: {} bytes > {}",
                    line.len(),
                    formation_bytes_estimate(2, n)
                );
            }
        }
        assert_eq!(trajectory_bytes(3), 3 * TrajectoryRecord::BYTES);
    }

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
