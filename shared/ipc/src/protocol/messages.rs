//! The wire types (fixed-size, `#[repr(C)]`, `Copy`, `ZeroCopySend`, explicit `#[type_name]`
//! carrying the protocol version), their flag bits, and the checks every received message
//! passes before use.

use super::error::ProtocolError;
use iceoryx2::prelude::*;
use shoal_core::bounds::StateBounds;
use shoal_core::exchange::Sample;
use shoal_core::onboard::medium::{Heard, Posted, PostedCopies, Sender};

pub use super::version::{MAX_VEHICLES, PROTOCOL_VERSION};

/// `flags` bit of [`VehicleStateMsg`]: the vehicle is in safe mode (coordinator lost).
pub const STATE_FLAG_SAFE_MODE: u32 = 1;
/// `flags` bit of [`VehicleStateMsg`]: the vehicle logged its last row and is leaving.
pub const STATE_FLAG_DONE: u32 = 2;

/// `flags` bit of [`VehicleCommandMsg`]: no commands, a rendezvous. Lockstep vehicles behind
/// `seq` step on (holding safe inputs, at wall-clock pace) until they reach it, then wait for
/// the command of tick `seq`. Sent by a coordinator that (re)joins a fleet whose vehicles kept
/// integrating in safe mode.
pub const COMMAND_FLAG_SYNC: u32 = 1;

/// `heard_by` entry of [`VehicleCommandMsg`]: nothing.
pub const HEARD_NONE: u32 = 0;
/// `heard_by` entry: the surface node's rebroadcast of every vehicle's state (`relay`).
pub const HEARD_RELAY: u32 = u32::MAX - 1;
/// `heard_by` entry: every vehicle's state of the tick (the ideal link).
pub const HEARD_EVERYONE: u32 = u32::MAX;
/// Transmissions one command can say reached its vehicle.
pub const HEARD_PER_TICK: usize = shoal_core::onboard::medium::HEARD_PER_STEP;
/// Copies of a vehicle's state a medium entry holds.
pub const MEDIUM_COPIES: usize = shoal_core::onboard::medium::POSTED_KEPT;

/// The tick a fleet's commands answer: its index, its simulation time and the incarnation of
/// the coordinator that writes them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandTick {
    /// Tick k.
    pub seq: u64,
    /// Its simulation time, s.
    pub t_s: f64,
    /// The coordinator's incarnation.
    pub incarnation: u32,
}

/// A vehicle's state at simulation time `t_s` (vehicle -> coordinator).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("ShoalVehicleStateV3")]
pub struct VehicleStateMsg {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Sender's vehicle id, 1..N.
    pub vehicle_id: u32,
    /// Step index k of this state (t = k dt).
    pub seq: u64,
    /// 0 for the first start of this vehicle id, +1 at each restart.
    pub incarnation: u32,
    /// `STATE_FLAG_*` bits.
    pub flags: u32,
    /// Sender's process id (the coordinator watches it with a pidfd to detect a death).
    pub pid: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// Simulation time of the state, s.
    pub t_s: f64,
    /// World x, m.
    pub x_m: f64,
    /// World y, m.
    pub y_m: f64,
    /// Yaw (continuous), rad.
    pub psi_rad: f64,
    /// Surge velocity, m/s.
    pub u_mps: f64,
    /// Sway velocity, m/s.
    pub v_mps: f64,
    /// Yaw rate, rad/s.
    pub r_radps: f64,
    /// The vehicle's true world position (x, y), m: for the simulated acoustic medium's
    /// ranges alone (a packet travels from where the vehicle is, not from where it thinks it
    /// is); the coordinator's loops never read it.
    pub medium_m: [f64; 2],
}

/// One vehicle's command for one tick (coordinator -> vehicle i): its entry of the fleet's
/// command board. The coordinator writes every vehicle's entry, then wakes the fleet once.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("ShoalVehicleCommandV3")]
pub struct VehicleCommandMsg {
    /// [`PROTOCOL_VERSION`] of the sender; 0 in an entry nobody has written yet.
    pub protocol_version: u32,
    /// The addressed vehicle's id, 1..N.
    pub vehicle_id: u32,
    /// Tick k whose states this answers.
    pub seq: u64,
    /// Simulation time of tick k, s.
    pub t_s: f64,
    /// Coordinator incarnation (0, then +1 per restart).
    pub incarnation: u32,
    /// Coordinator's process id (vehicles watch it with a pidfd).
    pub pid: u32,
    /// `COMMAND_FLAG_*` bits.
    pub flags: u32,
    /// 1 if the vehicle is part of the formation, 0 if it is excluded (lost, not yet
    /// rejoined): an excluded vehicle holds safe inputs.
    pub active: u32,
    /// u_i1, m/s^2 (eq. (45)).
    pub u1_mps2: f64,
    /// u_i2, m/s^2.
    pub u2_mps2: f64,
    /// With the law on the vehicles (`placement = "vehicle"`): who sent each transmission that
    /// reached this vehicle by this tick ([`HEARD_NONE`], vehicle id j for j's report,
    /// [`HEARD_RELAY`], [`HEARD_EVERYONE`]); the states they carry are on the medium board
    /// ([`MediumMsg`]).
    pub heard_by: [u32; HEARD_PER_TICK],
    /// The tick each of `heard_by`'s transmissions was sent at.
    pub heard_seq: [u64; HEARD_PER_TICK],
}

impl VehicleCommandMsg {
    /// The value of an entry before the coordinator's first write.
    pub(crate) const UNWRITTEN: Self = Self {
        protocol_version: 0,
        vehicle_id: 0,
        seq: 0,
        t_s: 0.0,
        incarnation: 0,
        pid: 0,
        flags: 0,
        active: 0,
        u1_mps2: 0.0,
        u2_mps2: 0.0,
        heard_by: [HEARD_NONE; HEARD_PER_TICK],
        heard_seq: [0; HEARD_PER_TICK],
    };

    /// The transmissions that reached vehicle index `to` of a fleet of `n`, as this command
    /// says: a sender outside the fleet or a tick after the command's is refused.
    pub fn heard(&self, to: usize, n: usize) -> Result<Vec<Heard>, ProtocolError> {
        let mut out = Vec::new();
        for (&by, &sent_k) in self.heard_by.iter().zip(&self.heard_seq) {
            let by = match by {
                HEARD_NONE => continue,
                HEARD_RELAY => Sender::Relay,
                HEARD_EVERYONE => Sender::Everyone,
                j if (j as usize) <= n && j as usize != to + 1 => Sender::Vehicle(j as usize - 1),
                j => {
                    return Err(ProtocolError::Invalid {
                        peer: "the coordinator".into(),
                        detail: format!(
                            "a transmission heard from vehicle {j} by vehicle {}",
                            to + 1
                        ),
                    })
                }
            };
            if sent_k > self.seq {
                return Err(ProtocolError::Invalid {
                    peer: "the coordinator".into(),
                    detail: format!("a transmission of tick {sent_k} heard at tick {}", self.seq),
                });
            }
            out.push(Heard { to, by, sent_k });
        }
        Ok(out)
    }

    /// The `heard_by` and `heard_seq` fields saying that `heard` reached vehicle index `to`
    /// (its first [`HEARD_PER_TICK`]; the medium hands no more per tick).
    pub fn hearing(heard: &[Heard], to: usize) -> ([u32; HEARD_PER_TICK], [u64; HEARD_PER_TICK]) {
        let mut by = [HEARD_NONE; HEARD_PER_TICK];
        let mut seq = [0; HEARD_PER_TICK];
        for (m, h) in heard
            .iter()
            .filter(|h| h.to == to)
            .take(HEARD_PER_TICK)
            .enumerate()
        {
            by[m] = match h.by {
                Sender::Vehicle(j) => j as u32 + 1,
                Sender::Relay => HEARD_RELAY,
                Sender::Everyone => HEARD_EVERYONE,
            };
            seq[m] = h.sent_k;
        }
        (by, seq)
    }

    /// Bit-for-bit equality (a NaN command equals itself): "nothing new on the board".
    pub(crate) fn same_as(&self, o: &Self) -> bool {
        (
            self.protocol_version,
            self.vehicle_id,
            self.seq,
            self.t_s.to_bits(),
        ) == (o.protocol_version, o.vehicle_id, o.seq, o.t_s.to_bits())
            && (self.incarnation, self.pid, self.flags, self.active)
                == (o.incarnation, o.pid, o.flags, o.active)
            && (self.u1_mps2.to_bits(), self.u2_mps2.to_bits())
                == (o.u1_mps2.to_bits(), o.u2_mps2.to_bits())
            && (self.heard_by, self.heard_seq) == (o.heard_by, o.heard_seq)
    }
}

impl VehicleStateMsg {
    /// Wraps a state for sending.
    pub fn new(
        vehicle_id: u32,
        seq: u64,
        t_s: f64,
        incarnation: u32,
        s: &shoal_core::model::VehicleState,
    ) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            vehicle_id,
            seq,
            incarnation,
            flags: 0,
            pid: own_pid(),
            reserved: 0,
            t_s,
            x_m: s.x_m,
            y_m: s.y_m,
            psi_rad: s.psi_rad,
            u_mps: s.u_mps,
            v_mps: s.v_mps,
            r_radps: s.r_radps,
            medium_m: [s.x_m, s.y_m],
        }
    }

    /// The message with the sender's true position for the medium (by default the state's).
    pub fn with_medium(self, p_m: [f64; 2]) -> Self {
        Self {
            medium_m: p_m,
            ..self
        }
    }

    /// The true position the medium ranges from, m.
    pub fn medium_position_m(&self) -> nalgebra::Vector2<f64> {
        nalgebra::Vector2::new(self.medium_m[0], self.medium_m[1])
    }

    /// The value of a state board before the vehicle's first write.
    pub(crate) const UNWRITTEN: Self = Self {
        protocol_version: 0,
        vehicle_id: 0,
        seq: 0,
        incarnation: 0,
        flags: 0,
        pid: 0,
        reserved: 0,
        t_s: 0.0,
        x_m: 0.0,
        y_m: 0.0,
        psi_rad: 0.0,
        u_mps: 0.0,
        v_mps: 0.0,
        r_radps: 0.0,
        medium_m: [0.0, 0.0],
    };

    /// Bit-for-bit equality (a NaN state equals itself): "nothing new on the board".
    pub(crate) fn same_as(&self, o: &Self) -> bool {
        let ints = |m: &Self| {
            (
                m.protocol_version,
                m.vehicle_id,
                m.seq,
                m.incarnation,
                m.flags,
                m.pid,
                m.reserved,
            )
        };
        let floats = |m: &Self| {
            [
                m.t_s,
                m.x_m,
                m.y_m,
                m.psi_rad,
                m.u_mps,
                m.v_mps,
                m.r_radps,
                m.medium_m[0],
                m.medium_m[1],
            ]
            .map(f64::to_bits)
        };
        ints(self) == ints(o) && floats(self) == floats(o)
    }

    /// The state it carries (bit-exact).
    pub fn state(&self) -> shoal_core::model::VehicleState {
        shoal_core::model::VehicleState {
            x_m: self.x_m,
            y_m: self.y_m,
            psi_rad: self.psi_rad,
            u_mps: self.u_mps,
            v_mps: self.v_mps,
            r_radps: self.r_radps,
        }
    }
}

/// What the medium carries of one vehicle (coordinator -> vehicles, `placement = "vehicle"`):
/// the newest copies of its state put on the water, newest first, each with the tick it was
/// sent at: the medium board's entry for that vehicle, written by the coordinator, which
/// simulates the water (it alone knows every true position).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[type_name("ShoalMediumV1")]
pub struct MediumMsg {
    /// [`PROTOCOL_VERSION`] of the sender; 0 in an entry nobody has written yet.
    pub protocol_version: u32,
    /// Whose state, vehicle id 1..N.
    pub vehicle_id: u32,
    /// 1 where a copy is held.
    pub held: [u32; MEDIUM_COPIES],
    /// The tick each copy was sent at.
    pub sent_seq: [u64; MEDIUM_COPIES],
    /// The time of each copy's state, s.
    pub t_s: [f64; MEDIUM_COPIES],
    /// Each copy's state: x, y (m), psi (rad), u, v (m/s), r (rad/s).
    pub state: [[f64; 6]; MEDIUM_COPIES],
}

impl MediumMsg {
    /// The value of an entry before the coordinator's first write.
    pub(crate) const UNWRITTEN: Self = Self {
        protocol_version: 0,
        vehicle_id: 0,
        held: [0; MEDIUM_COPIES],
        sent_seq: [0; MEDIUM_COPIES],
        t_s: [0.0; MEDIUM_COPIES],
        state: [[0.0; 6]; MEDIUM_COPIES],
    };

    /// Vehicle `vehicle_id`'s copies on the water.
    pub fn of(vehicle_id: u32, copies: &PostedCopies) -> Self {
        let mut m = Self {
            protocol_version: PROTOCOL_VERSION,
            vehicle_id,
            ..Self::UNWRITTEN
        };
        for (c, p) in copies.iter().enumerate() {
            if let Some(p) = p {
                m.held[c] = 1;
                m.sent_seq[c] = p.sent_k;
                m.t_s[c] = p.sample.t_s;
                m.state[c] = p.sample.state.to_array();
            }
        }
        m
    }

    /// The copies it holds, checked: its version, the vehicle it should be of, and each state
    /// within the scenario's `bounds`.
    pub fn copies(
        &self,
        vehicle_id: u32,
        bounds: &StateBounds,
    ) -> Result<PostedCopies, ProtocolError> {
        let mut out: PostedCopies = [None; MEDIUM_COPIES];
        if self.protocol_version == 0 {
            return Ok(out);
        }
        let invalid = |detail: String| ProtocolError::Invalid {
            peer: "the coordinator's medium".into(),
            detail,
        };
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(ProtocolError::VersionMismatch {
                peer: "the coordinator's medium".into(),
                got: self.protocol_version,
            });
        }
        if self.vehicle_id != vehicle_id {
            return Err(invalid(format!(
                "vehicle {}'s state on vehicle {vehicle_id}'s entry",
                self.vehicle_id
            )));
        }
        for (c, slot) in out.iter_mut().enumerate() {
            if self.held[c] == 0 {
                continue;
            }
            let state = shoal_core::model::VehicleState::from_array(self.state[c]);
            bounds
                .check_state(self.t_s[c], &state)
                .map_err(|e| invalid(e.to_string()))?;
            *slot = Some(Posted {
                sent_k: self.sent_seq[c],
                sample: Sample::exact(state, self.t_s[c]),
            });
        }
        Ok(out)
    }
}

/// A wire message read from bytes that crossed a host boundary (the Zenoh bridge): exactly
/// its size, else refused naming `peer` and what came. The values are still to be checked
/// ([`check_state`], [`check_command`]) before use.
pub fn from_wire<M: bytemuck::Pod>(bytes: &[u8], peer: &str) -> Result<M, ProtocolError> {
    if bytes.len() != std::mem::size_of::<M>() {
        return Err(ProtocolError::Invalid {
            peer: peer.to_owned(),
            detail: format!(
                "a message of {} bytes where {} were expected",
                bytes.len(),
                std::mem::size_of::<M>()
            ),
        });
    }
    Ok(bytemuck::pod_read_unaligned(bytes))
}

/// This process's id, asked of the kernel once (it is stamped on every message).
pub fn own_pid() -> u32 {
    static PID: std::sync::OnceLock<u32> = std::sync::OnceLock::new();
    *PID.get_or_init(std::process::id)
}

/// Checks a received state before anything uses it: its protocol version, a vehicle id of the
/// fleet, and values within the scenario's `bounds` (finite, physically possible). The error
/// names the sender and the field.
pub fn check_state(
    msg: &VehicleStateMsg,
    n: usize,
    bounds: &StateBounds,
) -> Result<(), ProtocolError> {
    if msg.protocol_version != PROTOCOL_VERSION {
        return Err(ProtocolError::VersionMismatch {
            peer: format!("vehicle {}", msg.vehicle_id),
            got: msg.protocol_version,
        });
    }
    if msg.vehicle_id == 0 || msg.vehicle_id as usize > n {
        return Err(ProtocolError::UnknownVehicle {
            vehicle_id: msg.vehicle_id,
            n,
        });
    }
    bounds
        .check_state(msg.t_s, &msg.state())
        .and_then(|()| bounds.check_position("medium_m", msg.medium_m))
        .map_err(|e| ProtocolError::Invalid {
            peer: format!("vehicle {}", msg.vehicle_id),
            detail: e.to_string(),
        })
}

/// Checks a command received on vehicle `vehicle_id`'s entry before it is applied: its
/// protocol version, the entry's own vehicle id, a finite time within the run and (when it
/// addresses the vehicle as active) commands within the scenario's `bounds`.
pub fn check_command(
    msg: &VehicleCommandMsg,
    vehicle_id: u32,
    bounds: &StateBounds,
) -> Result<(), ProtocolError> {
    let invalid = |detail: String| ProtocolError::Invalid {
        peer: "the coordinator".into(),
        detail,
    };
    if msg.protocol_version != PROTOCOL_VERSION {
        return Err(ProtocolError::VersionMismatch {
            peer: "the coordinator".into(),
            got: msg.protocol_version,
        });
    }
    if msg.vehicle_id != vehicle_id {
        return Err(invalid(format!(
            "a command for vehicle {} on vehicle {vehicle_id}'s entry",
            msg.vehicle_id
        )));
    }
    if !(msg.t_s.is_finite() && (0.0..=bounds.time_s).contains(&msg.t_s)) {
        return Err(invalid(format!(
            "a command at t = {} s, outside the run",
            msg.t_s
        )));
    }
    if msg.active != 0 {
        bounds
            .check_command(nalgebra::Vector2::new(msg.u1_mps2, msg.u2_mps2))
            .map_err(|e| invalid(e.to_string()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_messages_have_the_sizes_their_docs_and_the_bench_report_give() {
        assert_eq!(std::mem::size_of::<VehicleStateMsg>(), 104);
        assert_eq!(std::mem::size_of::<VehicleCommandMsg>(), 104);
        let s = VehicleStateMsg::new(3, 7, 0.07, 1, &shoal_core::model::VehicleState::default());
        let back: VehicleStateMsg = bytemuck::pod_read_unaligned(bytemuck::bytes_of(&s));
        assert!(back.same_as(&s));
        assert_eq!(
            (back.vehicle_id, back.seq, back.pid),
            (3, 7, std::process::id())
        );
    }

    fn bounds() -> StateBounds {
        StateBounds {
            position_m: 1e4,
            heading_rad: 1e3,
            speed_mps: 100.0,
            yaw_rate_radps: 20.0,
            time_s: 300.01,
            command_mps2: 1e4,
        }
    }

    fn command(vehicle_id: u32) -> VehicleCommandMsg {
        VehicleCommandMsg {
            protocol_version: PROTOCOL_VERSION,
            vehicle_id,
            seq: 5,
            t_s: 0.05,
            incarnation: 0,
            pid: 1,
            flags: 0,
            active: 1,
            u1_mps2: 0.5,
            u2_mps2: -0.5,
            heard_by: [HEARD_NONE; HEARD_PER_TICK],
            heard_seq: [0; HEARD_PER_TICK],
        }
    }

    #[test]
    fn a_message_from_the_wire_is_its_bytes_or_refused_for_its_length() {
        let c = command(4);
        let back: VehicleCommandMsg =
            from_wire(bytemuck::bytes_of(&c), "the coordinator's host").unwrap();
        assert!(back.same_as(&c));
        let e = from_wire::<VehicleStateMsg>(&[0u8; 87], "host b")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("host b") && e.contains("87 bytes where 104"),
            "{e}"
        );
    }

    #[test]
    fn a_state_is_refused_for_its_version_its_id_or_a_value_out_of_bounds_naming_it() {
        let ok = VehicleStateMsg::new(3, 7, 0.07, 0, &shoal_core::model::VehicleState::default());
        check_state(&ok, 6, &bounds()).unwrap();
        let e = check_state(
            &VehicleStateMsg {
                protocol_version: 1,
                ..ok
            },
            6,
            &bounds(),
        );
        assert!(matches!(
            e,
            Err(ProtocolError::VersionMismatch { got: 1, .. })
        ));
        let e = check_state(
            &VehicleStateMsg {
                vehicle_id: 9,
                ..ok
            },
            6,
            &bounds(),
        );
        assert!(matches!(
            e,
            Err(ProtocolError::UnknownVehicle {
                vehicle_id: 9,
                n: 6
            })
        ));
        for (bad, field) in [
            (
                VehicleStateMsg {
                    x_m: f64::NAN,
                    ..ok
                },
                "`x_m` = NaN is not finite",
            ),
            (VehicleStateMsg { u_mps: 1e6, ..ok }, "`u_mps` = 1000000"),
            (
                VehicleStateMsg {
                    t_s: f64::INFINITY,
                    ..ok
                },
                "`t_s` = inf",
            ),
        ] {
            let e = check_state(&bad, 6, &bounds()).unwrap_err().to_string();
            assert!(e.starts_with("vehicle 3 sent ") && e.contains(field), "{e}");
        }
    }

    #[test]
    fn a_command_is_refused_off_its_entry_out_of_the_run_or_out_of_bounds_when_active() {
        check_command(&command(2), 2, &bounds()).unwrap();
        let e = check_command(&command(3), 2, &bounds())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a command for vehicle 3 on vehicle 2's entry"),
            "{e}"
        );
        let late = VehicleCommandMsg {
            t_s: 1e9,
            ..command(2)
        };
        assert!(check_command(&late, 2, &bounds()).is_err());
        let nan = VehicleCommandMsg {
            u1_mps2: f64::NAN,
            ..command(2)
        };
        let e = check_command(&nan, 2, &bounds()).unwrap_err().to_string();
        assert!(e.starts_with("the coordinator sent `u1_mps2` = NaN"), "{e}");
        // An excluded vehicle's command values are not used: not judged.
        let excluded = VehicleCommandMsg { active: 0, ..nan };
        check_command(&excluded, 2, &bounds()).unwrap();
    }
}
