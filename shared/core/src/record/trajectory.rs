//! `trajectory.csv`: its header, the binary record a vehicle process logs per step
//! ([`TrajectoryRecord`]), the text row made of it ([`push_trajectory_row`]) and the typed row
//! a reader gets back ([`TrajectoryRow`]).

use super::{num, sep_num};
use crate::model::{Inputs, VehicleState};
use crate::orientation::OrientationOutput;
use nalgebra::Vector2;
use std::fmt::Write as _;

/// Header of `trajectory.csv`.
pub const TRAJECTORY_HEADER: &str =
    "t,id,x,y,psi,u,v,r,tau_x,tau_psi,psi_d,u1,u2,sat_tau_x,sat_tau_psi\n";

/// One `trajectory.csv` row as a vehicle process logs it: the values themselves, fixed-size,
/// `#[repr(C)]`, 112 bytes without padding. Vehicle processes append these to their part
/// files and the launcher formats them ([`push_trajectory_row`]) when it merges the parts:
/// formatting 15 shortest-round-trip numbers per step was the largest share of a vehicle's
/// tick (its code runs cold in each of the fleet's processes on a shared CPU: at N = 64 a
/// lockstep fleet ran ~2x the ticks/s without it).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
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

    /// The inputs held over [t, t + dt).
    pub fn inputs(&self) -> Inputs {
        Inputs {
            surge_force_n: self.surge_force_n,
            yaw_moment_nm: self.yaw_moment_nm,
        }
    }

    /// Its bytes as laid out in memory (and in a part file).
    pub fn as_bytes(&self) -> &[u8] {
        bytemuck::bytes_of(self)
    }

    /// The record at the start of `bytes`, if `bytes` holds a complete, committed one.
    pub fn read(bytes: &[u8]) -> Option<Self> {
        let r: Self = bytemuck::pod_read_unaligned(bytes.get(..Self::BYTES)?);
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

/// One row of `trajectory.csv` as a reader gets it back: the columns of
/// [`TRAJECTORY_HEADER`], by name (columns appended after them are ignored).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
pub struct TrajectoryRow {
    /// `t`: simulation time, s.
    #[serde(rename = "t")]
    pub t_s: f64,
    /// `id`: vehicle id.
    #[serde(rename = "id")]
    pub vehicle_id: u32,
    /// `x`: world x, m.
    #[serde(rename = "x")]
    pub x_m: f64,
    /// `y`: world y, m.
    #[serde(rename = "y")]
    pub y_m: f64,
    /// `psi`: yaw (continuous), rad.
    #[serde(rename = "psi")]
    pub psi_rad: f64,
    /// `u`: surge velocity, m/s.
    #[serde(rename = "u")]
    pub u_mps: f64,
    /// `v`: sway velocity, m/s.
    #[serde(rename = "v")]
    pub v_mps: f64,
    /// `r`: yaw rate, rad/s.
    #[serde(rename = "r")]
    pub r_radps: f64,
    /// `tau_x`: surge force held over [t, t + dt), N.
    #[serde(rename = "tau_x")]
    pub surge_force_n: f64,
    /// `tau_psi`: yaw moment held over [t, t + dt), N m.
    #[serde(rename = "tau_psi")]
    pub yaw_moment_nm: f64,
    /// `psi_d`: desired heading, rad.
    #[serde(rename = "psi_d")]
    pub psi_d_rad: f64,
    /// `u1`: commanded u_i1, m/s^2.
    #[serde(rename = "u1")]
    pub u1_mps2: f64,
    /// `u2`: commanded u_i2, m/s^2.
    #[serde(rename = "u2")]
    pub u2_mps2: f64,
    /// `sat_tau_x`: 1 if the surge force was clamped.
    #[serde(rename = "sat_tau_x")]
    pub surge_saturated: u8,
    /// `sat_tau_psi`: 1 if the yaw moment was clamped.
    #[serde(rename = "sat_tau_psi")]
    pub yaw_saturated: u8,
}

impl TrajectoryRow {
    /// The rows of a `trajectory.csv`, streamed (a long run's file need not fit in memory);
    /// see [`super::read_rows`].
    pub fn read(path: &std::path::Path) -> Result<super::Rows<Self>, super::ReadError> {
        super::read_rows(path, TRAJECTORY_HEADER)
    }

    /// The vehicle state of the row.
    pub fn vehicle_state(&self) -> VehicleState {
        VehicleState {
            x_m: self.x_m,
            y_m: self.y_m,
            psi_rad: self.psi_rad,
            u_mps: self.u_mps,
            v_mps: self.v_mps,
            r_radps: self.r_radps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn record(t_s: f64) -> TrajectoryRecord {
        let mut r = TrajectoryRecord::new(
            t_s,
            3,
            &VehicleState {
                x_m: t_s,
                ..Default::default()
            },
            &OrientationOutput {
                inputs: crate::model::Inputs::default(),
                psi_d_rad: 0.0,
                psi_d_dot_radps: 0.0,
                psi_d_ddot_radps2: 0.0,
                surge_saturated: false,
                yaw_saturated: false,
            },
            Vector2::new(0.5, -0.5),
        );
        r.saturated = 2;
        r
    }

    #[test]
    fn a_record_formats_as_the_row_it_was_made_from() {
        let mut s = String::new();
        push_trajectory_row(&mut s, &record(0.25));
        assert_eq!(
            s,
            "0.25,3,0.25,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.5,-0.5,0,1\n"
        );
    }

    #[test]
    fn a_record_reads_back_from_its_bytes_and_a_cut_or_uncommitted_one_does_not() {
        let r = record(1.5);
        let bytes = r.as_bytes().to_vec();
        assert_eq!(bytes.len(), TrajectoryRecord::BYTES);
        assert_eq!(TrajectoryRecord::read(&bytes), Some(r));
        assert_eq!(TrajectoryRecord::read(&bytes[1..]), None);
        let mut uncommitted = r;
        uncommitted.commit = 0;
        assert_eq!(TrajectoryRecord::read(uncommitted.as_bytes()), None);
        assert_eq!(
            bytes[TrajectoryRecord::COMMIT_OFFSET..],
            TrajectoryRecord::COMMITTED.to_le_bytes()
        );
    }

    proptest! {
        #[test]
        fn a_row_reads_back_as_the_exact_values_of_its_record(
            t_s in -1e9..1e9f64, x in proptest::num::f64::ANY, u1 in -1e3..1e3f64,
            id in 1u32..=256, saturated in 0u32..4,
        ) {
            let mut r = record(t_s);
            r.vehicle_id = id;
            r.state[0] = x;
            r.u1_mps2 = u1;
            r.saturated = saturated;
            let mut text = String::from(TRAJECTORY_HEADER);
            push_trajectory_row(&mut text, &r);
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("trajectory.csv");
            std::fs::write(&path, &text).unwrap();
            let rows: Vec<TrajectoryRow> =
                TrajectoryRow::read(&path).unwrap().collect::<Result<_, _>>().unwrap();
            prop_assert_eq!(rows.len(), 1);
            let row = rows[0];
            prop_assert_eq!(row.t_s.to_bits(), t_s.to_bits());
            if x.is_nan() {
                prop_assert!(row.x_m.is_nan());
            } else {
                prop_assert_eq!(row.x_m.to_bits(), x.to_bits());
            }
            prop_assert_eq!(row.vehicle_id, id);
            prop_assert_eq!(row.u1_mps2.to_bits(), u1.to_bits());
            prop_assert_eq!(u32::from(row.surge_saturated), saturated & 1);
            prop_assert_eq!(u32::from(row.yaw_saturated), saturated >> 1);
        }
    }
}
