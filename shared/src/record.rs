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

/// One `formation.csv` row as the coordinator logs it: its values, little-endian, for a fleet
/// of `n` ([`FormationRecord::bytes`] long): `t_s`, q_c, q_cd, `shape_error_m`,
/// `center_error_m` (7 f64), the n - 1 rho errors (2 f64 each), the number of commands and the
/// commit word (2 u32, the commit word last). The launcher formats them
/// ([`FormationRecord::push_row`]) when it merges the parts, as for the vehicles' records:
/// formatting the ~2N numbers of a row was half the coordinator's instructions per tick (N = 6,
/// callgrind: ~7,000 of ~14,000).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FormationRecord {
    /// Fleet size the layout is for.
    pub n: usize,
}

impl FormationRecord {
    /// Values before the rho errors.
    const HEAD: usize = 7;
    /// Index of `shape_error_m` among the values.
    const SHAPE_ERROR: usize = 5;

    /// The layout of a fleet of `n`.
    pub fn new(n: usize) -> Self {
        Self { n }
    }

    fn shape_vectors(&self) -> usize {
        self.n.saturating_sub(1)
    }

    fn values(&self) -> usize {
        Self::HEAD + 2 * self.shape_vectors()
    }

    /// Size of one record, bytes (a multiple of 8, so records stay 4-byte aligned in a file).
    pub fn bytes(&self) -> usize {
        8 * self.values() + 8
    }

    /// Appends the record of the coordinator step `f` at `t_s` (committed) to `out`.
    pub fn push(&self, out: &mut Vec<u8>, t_s: f64, f: &FormationStep) {
        let head = [
            t_s,
            f.center_m.x,
            f.center_m.y,
            f.reference.position_m.x,
            f.reference.position_m.y,
            f.shape_error_m,
            f.center_error_m,
        ];
        for v in head {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for k in 0..self.shape_vectors() {
            let e = f
                .rho_error_m
                .get(k)
                .copied()
                .unwrap_or(Vector2::new(f64::NAN, f64::NAN));
            out.extend_from_slice(&e.x.to_le_bytes());
            out.extend_from_slice(&e.y.to_le_bytes());
        }
        let commands = u32::try_from(f.commands_mps2.len()).unwrap_or(u32::MAX);
        out.extend_from_slice(&commands.to_le_bytes());
        out.extend_from_slice(&TrajectoryRecord::COMMITTED.to_le_bytes());
    }

    fn value(rec: &[u8], i: usize) -> f64 {
        let mut b = [0u8; 8];
        b.copy_from_slice(&rec[8 * i..8 * i + 8]);
        f64::from_le_bytes(b)
    }

    fn word(rec: &[u8], at: usize) -> u32 {
        let mut b = [0u8; 4];
        b.copy_from_slice(&rec[at..at + 4]);
        u32::from_le_bytes(b)
    }

    /// True if `rec` (at least [`Self::bytes`] long) is a complete, committed record.
    pub fn is_committed(&self, rec: &[u8]) -> bool {
        rec.len() >= self.bytes()
            && Self::word(rec, self.bytes() - 4) == TrajectoryRecord::COMMITTED
    }

    /// The complete records at the start of a part file's bytes, up to the first that is not.
    pub fn read_all<'a>(&self, bytes: &'a [u8]) -> impl Iterator<Item = &'a [u8]> + 'a {
        let this = *self;
        bytes
            .chunks(self.bytes())
            .take_while(move |r| this.is_committed(r))
    }

    /// (t_s, shape_error_m) of a committed record.
    pub fn time_and_shape_error(&self, rec: &[u8]) -> Option<(f64, f64)> {
        self.is_committed(rec)
            .then(|| (Self::value(rec, 0), Self::value(rec, Self::SHAPE_ERROR)))
    }

    /// Appends the `formation.csv` row of a committed record `rec`: the text
    /// [`push_formation_row`] makes of the same step.
    pub fn push_row(&self, out: &mut String, rec: &[u8]) {
        num(out, Self::value(rec, 0));
        for i in 1..5 {
            sep_num(out, Self::value(rec, i));
        }
        for i in Self::HEAD..self.values() {
            sep_num(out, Self::value(rec, i));
        }
        sep_num(out, Self::value(rec, Self::SHAPE_ERROR));
        sep_num(out, Self::value(rec, Self::SHAPE_ERROR + 1));
        let _ = writeln!(out, ",{}", Self::word(rec, 8 * self.values()));
    }
}

/// Bytes of the trajectory records of a vehicle that logs `rows` rows.
pub fn trajectory_bytes(rows: u64) -> usize {
    usize::try_from(rows)
        .unwrap_or(usize::MAX)
        .saturating_mul(TrajectoryRecord::BYTES)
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
    fn a_formation_record_formats_as_the_row_of_its_step() {
        for n in [1usize, 2, 3, 6, 64] {
            let layout = FormationRecord::new(n);
            for (k, v) in [
                -1.234_567_890_123_456_7e-100,
                -f64::MAX,
                f64::NAN,
                -0.1,
                0.0,
            ]
            .into_iter()
            .enumerate()
            {
                // Fewer survivors than slots: the missing shape vectors are NaN in both.
                let survivors = n.saturating_sub(k % 2).max(1);
                let step = FormationStep {
                    center_m: Vector2::new(v, 1.5),
                    reference: crate::trajectory::CenterReference {
                        position_m: Vector2::new(2.5, v),
                        velocity_mps: Vector2::zeros(),
                        acceleration_mps2: Vector2::zeros(),
                    },
                    rho_error_m: (0..survivors.saturating_sub(1))
                        .map(|i| Vector2::new(v * i as f64, 0.25 + i as f64))
                        .collect(),
                    shape_error_m: 0.75,
                    center_error_m: v,
                    commands_mps2: vec![Vector2::new(v, v); survivors],
                };
                let mut text = String::new();
                push_formation_row(&mut text, 0.01 * k as f64, &step, n);
                let mut rec = Vec::new();
                layout.push(&mut rec, 0.01 * k as f64, &step);
                assert_eq!(rec.len(), layout.bytes());
                assert!(layout.is_committed(&rec));
                let mut from_rec = String::new();
                layout.push_row(&mut from_rec, &rec);
                assert_eq!(from_rec, text, "n = {n}, {v}");
                assert_eq!(
                    layout.time_and_shape_error(&rec),
                    Some((0.01 * k as f64, 0.75))
                );
                // Cut before its commit word, it is no record.
                assert!(!layout.is_committed(&rec[..rec.len() - 1]));
                let mut cut = rec.clone();
                cut[layout.bytes() - 1] = 0;
                assert_eq!(layout.read_all(&cut).count(), 0);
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
