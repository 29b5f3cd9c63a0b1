//! `trajectory.csv`: its header, the binary record a vehicle process logs per step
//! ([`TrajectoryRecord`]), the text row made of it ([`push_trajectory_row`]) and the typed row
//! a reader gets back ([`TrajectoryRow`]).

use super::{num, sep_int, sep_num};
use crate::model::{Inputs, VehicleState};
use crate::orientation::OrientationOutput;
use nalgebra::Vector2;

/// Header of `trajectory.csv` (the paper's columns; [`TrajectoryColumns`] appends more).
pub const TRAJECTORY_HEADER: &str =
    "t,id,x,y,psi,u,v,r,tau_x,tau_psi,psi_d,u1,u2,sat_tau_x,sat_tau_psi\n";

/// Which optional columns a run's `trajectory.csv` carries after [`TRAJECTORY_HEADER`]'s:
/// only what its scenario needs, so that a still-water run's file is the paper's, byte for
/// byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TrajectoryColumns {
    /// `current_x,current_y`: the world-frame current held over [t, t + dt), m/s.
    pub current: bool,
    /// `est_x,est_y,est_psi`: the vehicle's estimate of its position (m) and heading (rad),
    /// what it reported and steered by.
    pub estimate: bool,
}

impl TrajectoryColumns {
    /// The header line.
    pub fn header(&self) -> String {
        let mut h = TRAJECTORY_HEADER.trim_end().to_owned();
        if self.current {
            h.push_str(",current_x,current_y");
        }
        if self.estimate {
            h.push_str(",est_x,est_y,est_psi");
        }
        h.push('\n');
        h
    }
}

/// One `trajectory.csv` row as a vehicle process logs it: the values themselves, fixed-size,
/// `#[repr(C)]`, 168 bytes without padding, and what the vehicle consumed at the step (the
/// command it followed, by tick and coordinator incarnation: the replay record of a realtime
/// run, see `shoal replay`). Vehicle processes append these to their part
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
    /// The world-frame current held over [t, t + dt), m/s (zero in still water).
    pub current_mps: [f64; 2],
    /// The vehicle's estimate of x, y (m) and psi (rad) (the true ones when it knows them).
    pub estimate: [f64; 3],
    /// Realtime: the tick (seq) of the command it followed over [t, t + dt);
    /// [`TrajectoryRecord::NO_COMMAND`] when it held (safe inputs) or in the other modes.
    pub command_seq: u64,
    /// Vehicle id.
    pub vehicle_id: u32,
    /// Bit 0: surge force saturated; bit 1: yaw moment saturated.
    pub saturated: u32,
    /// The restart count of the process that logged the row.
    pub incarnation: u32,
    /// [`TrajectoryRecord::FOLLOWED`] if it followed a command (`u1`, `u2`) over the step,
    /// else [`TrajectoryRecord::HELD`] (safe inputs: zero surge force, hold the heading).
    pub order: u16,
    /// Reserved, 0.
    pub reserved: u16,
    /// Realtime: the incarnation of the coordinator whose command it followed.
    pub command_incarnation: u32,
    /// [`TrajectoryRecord::COMMITTED`] in a complete record: written last, so a record cut by
    /// its writer's death (or the zeroed tail of a file) is never taken for a row.
    pub commit: u32,
}

const _: () = assert!(std::mem::size_of::<TrajectoryRecord>() == TrajectoryRecord::BYTES);

impl TrajectoryRecord {
    /// Size in a part file, bytes.
    pub const BYTES: usize = 168;
    /// Byte offset of `commit`.
    pub const COMMIT_OFFSET: usize = 164;
    /// `command_seq` of a step that followed no recorded command.
    pub const NO_COMMAND: u64 = u64::MAX;
    /// `order` of a step that followed its command.
    pub const FOLLOWED: u16 = 1;
    /// `order` of a step that held (safe inputs).
    pub const HELD: u16 = 0;
    /// The `commit` word of a complete record ("SHRW").
    pub const COMMITTED: u32 = u32::from_le_bytes(*b"SHRW");

    /// The row of vehicle `vehicle_id` at `t_s`: its state and the input applied over
    /// [t, t + dt) for the command `command_mps2`, in the current `current_mps` (committed).
    pub fn new(
        t_s: f64,
        vehicle_id: u32,
        x: &VehicleState,
        control: &OrientationOutput,
        command_mps2: Vector2<f64>,
        current_mps: Vector2<f64>,
    ) -> Self {
        Self {
            t_s,
            state: [x.x_m, x.y_m, x.psi_rad, x.u_mps, x.v_mps, x.r_radps],
            surge_force_n: control.inputs.surge_force_n,
            yaw_moment_nm: control.inputs.yaw_moment_nm,
            psi_d_rad: control.psi_d_rad,
            u1_mps2: command_mps2.x,
            u2_mps2: command_mps2.y,
            current_mps: [current_mps.x, current_mps.y],
            estimate: [x.x_m, x.y_m, x.psi_rad],
            command_seq: Self::NO_COMMAND,
            vehicle_id,
            saturated: u32::from(control.surge_saturated) | (u32::from(control.yaw_saturated) << 1),
            incarnation: 0,
            order: Self::FOLLOWED,
            reserved: 0,
            command_incarnation: 0,
            commit: Self::COMMITTED,
        }
    }

    /// The row with the vehicle's estimate `e` of its state.
    pub fn with_estimate(mut self, e: &VehicleState) -> Self {
        self.estimate = [e.x_m, e.y_m, e.psi_rad];
        self
    }

    /// The row with what the vehicle consumed: `held` (safe inputs) or the command of tick
    /// `command` = (seq, coordinator incarnation) it followed (None: not known, lockstep), by
    /// the process of restart count `incarnation`.
    pub fn with_consumed(
        mut self,
        incarnation: u32,
        held: bool,
        command: Option<(u64, u32)>,
    ) -> Self {
        self.incarnation = incarnation;
        self.order = if held { Self::HELD } else { Self::FOLLOWED };
        if let Some((seq, inc)) = command.filter(|_| !held) {
            self.command_seq = seq;
            self.command_incarnation = inc;
        }
        self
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

    /// The first field in which `self` (recorded) and `other` (replayed) differ, bit for bit,
    /// as `name: recorded A, replayed B`; None if they are the same record.
    pub fn first_difference(&self, other: &Self) -> Option<String> {
        let values = |r: &Self| {
            let mut v = vec![
                ("t", r.t_s),
                ("x", r.state[0]),
                ("y", r.state[1]),
                ("psi", r.state[2]),
                ("u", r.state[3]),
                ("v", r.state[4]),
                ("r", r.state[5]),
                ("tau_x", r.surge_force_n),
                ("tau_psi", r.yaw_moment_nm),
                ("psi_d", r.psi_d_rad),
                ("u1", r.u1_mps2),
                ("u2", r.u2_mps2),
                ("current_x", r.current_mps[0]),
                ("current_y", r.current_mps[1]),
                ("est_x", r.estimate[0]),
                ("est_y", r.estimate[1]),
                ("est_psi", r.estimate[2]),
            ];
            v.extend([
                ("command_seq", r.command_seq as f64),
                ("id", f64::from(r.vehicle_id)),
                ("saturated", f64::from(r.saturated)),
                ("incarnation", f64::from(r.incarnation)),
                ("order", f64::from(r.order)),
                ("command_incarnation", f64::from(r.command_incarnation)),
            ]);
            v
        };
        if self.as_bytes() == other.as_bytes() {
            return None;
        }
        values(self)
            .into_iter()
            .zip(values(other))
            .find(|((_, a), (_, b))| a.to_bits() != b.to_bits())
            .map(|((name, a), (_, b))| format!("{name}: recorded {a}, replayed {b}"))
            .or_else(|| Some("the records' bytes differ".to_owned()))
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

/// Appends one `trajectory.csv` row: the state at `t` and the input applied over [t, t + dt),
/// and the optional `columns`.
pub fn push_trajectory_row(out: &mut String, r: &TrajectoryRecord, columns: TrajectoryColumns) {
    num(out, r.t_s);
    sep_int(out, r.vehicle_id);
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
    sep_int(out, r.saturated & 1);
    sep_int(out, (r.saturated >> 1) & 1);
    if columns.current {
        sep_num(out, r.current_mps[0]);
        sep_num(out, r.current_mps[1]);
    }
    if columns.estimate {
        for v in r.estimate {
            sep_num(out, v);
        }
    }
    out.push('\n');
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
    /// `current_x`: world x of the current held over [t, t + dt), m/s (absent: still water).
    #[serde(rename = "current_x", default)]
    pub current_x_mps: Option<f64>,
    /// `current_y`: world y of the current, m/s (absent: still water).
    #[serde(rename = "current_y", default)]
    pub current_y_mps: Option<f64>,
    /// `est_x`: the vehicle's estimate of x, m (absent: it knows its state).
    #[serde(rename = "est_x", default)]
    pub est_x_m: Option<f64>,
    /// `est_y`: its estimate of y, m.
    #[serde(rename = "est_y", default)]
    pub est_y_m: Option<f64>,
    /// `est_psi`: its estimate of psi, rad.
    #[serde(rename = "est_psi", default)]
    pub est_psi_rad: Option<f64>,
}

impl TrajectoryRow {
    /// The rows of a `trajectory.csv`, streamed (a long run's file need not fit in memory);
    /// see [`super::read_rows`].
    pub fn read(path: &std::path::Path) -> Result<super::Rows<Self>, super::ReadError> {
        super::read_rows(path, TRAJECTORY_HEADER)
    }

    /// The current the row's step was integrated in (zero without current columns).
    pub fn current_mps(&self) -> Vector2<f64> {
        Vector2::new(
            self.current_x_mps.unwrap_or(0.0),
            self.current_y_mps.unwrap_or(0.0),
        )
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
            Vector2::new(0.125, -0.25),
        );
        r.saturated = 2;
        r
    }

    #[test]
    fn a_record_formats_as_the_row_it_was_made_from() {
        let mut s = String::new();
        push_trajectory_row(&mut s, &record(0.25), TrajectoryColumns::default());
        assert_eq!(
            s,
            "0.25,3,0.25,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.5,-0.5,0,1\n"
        );
        s.clear();
        let current = TrajectoryColumns {
            current: true,
            estimate: false,
        };
        push_trajectory_row(&mut s, &record(0.25), current);
        assert_eq!(
            s,
            "0.25,3,0.25,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.5,-0.5,0,1,0.125,-0.25\n"
        );
        s.clear();
        let both = TrajectoryColumns {
            current: true,
            estimate: true,
        };
        let estimated = record(0.25).with_estimate(&VehicleState {
            x_m: 1.5,
            y_m: -2.0,
            psi_rad: 0.125,
            u_mps: 9.0,
            v_mps: 9.0,
            r_radps: 9.0,
        });
        push_trajectory_row(&mut s, &estimated, both);
        assert!(s.ends_with(",0.125,-0.25,1.5,-2.0,0.125\n"), "{s}");
        assert!(both
            .header()
            .ends_with(",current_x,current_y,est_x,est_y,est_psi\n"));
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
            let columns = TrajectoryColumns { current: t_s > 0.0, estimate: x > 0.0 };
            r.estimate = [x, -x, u1];
            let mut text = columns.header();
            push_trajectory_row(&mut text, &r, columns);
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
            if x > 0.0 {
                prop_assert_eq!(row.est_x_m.map(f64::to_bits), Some(x.to_bits()));
                prop_assert_eq!(row.est_psi_rad.map(f64::to_bits), Some(u1.to_bits()));
            } else {
                prop_assert_eq!(row.est_x_m, None);
            }
            prop_assert_eq!(u32::from(row.surge_saturated), saturated & 1);
            prop_assert_eq!(u32::from(row.yaw_saturated), saturated >> 1);
            let current = if t_s > 0.0 { Vector2::new(0.125, -0.25) } else { Vector2::zeros() };
            prop_assert_eq!(row.current_mps(), current);
        }
    }
}
