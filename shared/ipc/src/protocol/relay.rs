//! The ports of a host bridge (a fleet spread over hosts): on each host it stands in for the
//! peers that run elsewhere, through the same boards and gate, so the coordinator and the
//! vehicles stay exactly the programs they are and never learn which peers are remote.
//!
//! - On the coordinator's host, for the remote vehicles: [`StateRelay`] writes their state
//!   boards (as each vehicle writes its own, announced in the gate, with a wake per state in
//!   lockstep) and [`CommandTap`] reads their entries of the command board.
//! - On a joining host, for the coordinator: [`CommandRelay`] writes the command board (as the
//!   coordinator does, announced in the gate, one fleet wake-up per batch) and [`StateTap`]
//!   reads the local vehicles' state boards.
//!
//! Every message is checked before it is written on (the bridge is a peer like any other), and
//! carries the bridge's own pid: a peer watches the process that speaks for the remote one, so
//! the bridge's death is a loss, and a remote pid (meaningless on this host) is never watched.
//!
//! The two writers ([`StateRelay`], [`CommandRelay`]) are `Send`: their ports are
//! `ipc_threadsafe::Service`, so a bridge writes a message from the thread it arrived on
//! (Zenoh's callback) instead of handing it to a thread of its own, a wake-up less per hop.

use super::board::{follow_board, ReadBoard, WriteBoard};
use super::error::ProtocolError;
use super::gate::Gate;
use super::messages::*;
use super::names::{self, IpcNamespace, Limits, STATE_KEY};
use iceoryx2::prelude::*;
use shoal_core::bounds::StateBounds;
use std::cell::Cell;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Checks a fleet size and a set of vehicle ids against it.
fn check_ids(n: usize, ids: &[u32]) -> Result<(), ProtocolError> {
    if n > MAX_VEHICLES {
        return Err(ProtocolError::FleetTooLarge { n });
    }
    match ids.iter().find(|&&id| id == 0 || id as usize > n) {
        Some(&vehicle_id) => Err(ProtocolError::UnknownVehicle { vehicle_id, n }),
        None => Ok(()),
    }
}

/// The coordinator's host: writes the remote vehicles' states on boards of their own.
pub struct StateRelay {
    /// (vehicle id, its board), in the order of the ids given.
    boards: Vec<(u32, WriteBoard<VehicleStateMsg, ipc_threadsafe::Service>)>,
    gate: Gate,
    n: usize,
    bounds: StateBounds,
    _node: Node<ipc_threadsafe::Service>,
}

impl StateRelay {
    /// Creates and announces a state board for each of `ids` (vehicles of a fleet of `n` that
    /// run on other hosts).
    pub fn open(
        ns: &IpcNamespace,
        n: usize,
        ids: &[u32],
        bounds: StateBounds,
    ) -> Result<Self, ProtocolError> {
        check_ids(n, ids)?;
        let node = ns.node_of("bridge-states", false)?;
        let gate = Gate::open(ns, n)?;
        let mut boards = Vec::with_capacity(ids.len());
        for &id in ids {
            let board = WriteBoard::create(
                &node,
                |g| names::state(id, g),
                0,
                &Limits::state(),
                &[(STATE_KEY, VehicleStateMsg::UNWRITTEN)],
            )?;
            gate.state_boards()[id as usize - 1].store(board.generation + 1, Ordering::SeqCst);
            boards.push((id, board));
        }
        Ok(Self {
            boards,
            gate,
            n,
            bounds,
            _node: node,
        })
    }

    /// Checks a state that came from `peer` and writes it on its vehicle's board, stamped
    /// with this process's pid; with `wake`, counts it at the gate (lockstep).
    pub fn relay(
        &self,
        msg: &VehicleStateMsg,
        peer: &str,
        wake: bool,
    ) -> Result<(), ProtocolError> {
        check_state(msg, self.n, &self.bounds)?;
        let Some((_, board)) = self.boards.iter().find(|(id, _)| *id == msg.vehicle_id) else {
            return Err(ProtocolError::Invalid {
                peer: peer.to_owned(),
                detail: format!(
                    "a state of vehicle {}, which is not one of its vehicles",
                    msg.vehicle_id
                ),
            });
        };
        let stamped = VehicleStateMsg {
            pid: own_pid(),
            ..*msg
        };
        for entry in &board.entries {
            entry.update_with_copy(stamped);
        }
        if wake {
            self.gate.state_arrived();
        }
        Ok(())
    }
}

/// The coordinator's host: reads the remote vehicles' entries of the command board the gate
/// announces (following a restarted coordinator to its new board).
pub struct CommandTap {
    /// (vehicle id, its entry of the announced board).
    entries: Vec<(u32, Option<ReadBoard<VehicleCommandMsg>>, Cell<u32>)>,
    gate: Gate,
    command_seen: Cell<u32>,
    exits_seen: Cell<u32>,
    n: usize,
    bounds: StateBounds,
    node: Node<ipc::Service>,
}

impl CommandTap {
    /// Reads the command entries of `ids` (vehicles of a fleet of `n` on other hosts).
    pub fn open(
        ns: &IpcNamespace,
        n: usize,
        ids: &[u32],
        bounds: StateBounds,
    ) -> Result<Self, ProtocolError> {
        check_ids(n, ids)?;
        let node = ns.node("bridge-commands", false)?;
        let gate = Gate::open(ns, n)?;
        let exits_seen = Cell::new(gate.page().exits.load(Ordering::SeqCst));
        Ok(Self {
            entries: ids.iter().map(|&id| (id, None, Cell::new(0))).collect(),
            gate,
            command_seen: Cell::new(0),
            exits_seen,
            n,
            bounds,
            node,
        })
    }

    /// Calls `f` with every entry written since the last call, and its verdict
    /// ([`check_command`]): a refused command is never passed on.
    pub fn drain(&mut self, mut f: impl FnMut(&VehicleCommandMsg, Result<(), ProtocolError>)) {
        self.command_seen
            .set(self.gate.page().command.load(Ordering::SeqCst));
        let word = self.gate.page().command_board.load(Ordering::SeqCst);
        for (id, board, failed) in &mut self.entries {
            let id = *id;
            follow_board(board, failed, word, |generation| {
                ReadBoard::open(
                    &self.node,
                    &names::command(generation),
                    Limits::command(self.n),
                    id,
                    generation,
                    VehicleCommandMsg::UNWRITTEN,
                )
            });
            if let Some(m) = board
                .as_mut()
                .and_then(|b| b.fresh(VehicleCommandMsg::same_as))
            {
                f(&m, check_command(&m, id, &self.bounds));
            }
        }
    }

    /// Waits until the coordinator publishes commands (lockstep), or `timeout` (realtime's
    /// coordinator wakes nobody: the tap polls); true if commands were published.
    pub fn wait(&self, timeout: Duration) -> bool {
        self.gate.wait(
            &self.gate.page().command,
            self.command_seen.get(),
            &self.exits_seen,
            timeout,
        )
    }
}

/// A joining host: writes the command board its vehicles read, standing in for the coordinator.
pub struct CommandRelay {
    commands: WriteBoard<VehicleCommandMsg, ipc_threadsafe::Service>,
    /// The vehicles of this host.
    ids: Vec<u32>,
    gate: Gate,
    bounds: StateBounds,
    _node: Node<ipc_threadsafe::Service>,
}

impl CommandRelay {
    /// Creates and announces the command board of a fleet of `n` whose vehicles `ids` run on
    /// this host. Unless [`Self::publish`] arms the gate, every state wakes the [`StateTap`],
    /// which passes each on at once (the coordinator counts them on its own host).
    pub fn open(
        ns: &IpcNamespace,
        n: usize,
        ids: &[u32],
        bounds: StateBounds,
    ) -> Result<Self, ProtocolError> {
        check_ids(n, ids)?;
        let node = ns.node_of("bridge-coordinator", false)?;
        let entries: Vec<_> = (1..=n as u32)
            .map(|id| (id, VehicleCommandMsg::UNWRITTEN))
            .collect();
        let commands = WriteBoard::create(&node, names::command, 0, &Limits::command(n), &entries)?;
        let gate = Gate::open(ns, n)?;
        gate.page()
            .command_board
            .store(commands.generation + 1, Ordering::SeqCst);
        Ok(Self {
            commands,
            ids: ids.to_vec(),
            gate,
            bounds,
            _node: node,
        })
    }

    /// Checks a command that came from `peer` and writes it on its vehicle's entry, stamped
    /// with this process's pid (follow a batch with [`Self::publish`]).
    pub fn relay(&self, msg: &VehicleCommandMsg, peer: &str) -> Result<(), ProtocolError> {
        let id = msg.vehicle_id;
        if !self.ids.contains(&id) {
            return Err(ProtocolError::Invalid {
                peer: peer.to_owned(),
                detail: format!("a command for vehicle {id}, which is not on this host"),
            });
        }
        check_command(msg, id, &self.bounds)?;
        let stamped = VehicleCommandMsg {
            pid: own_pid(),
            ..*msg
        };
        self.commands.entries[id as usize - 1].update_with_copy(stamped);
        Ok(())
    }

    /// Wakes every vehicle waiting for a command (one FUTEX_WAKE for the batch just written).
    /// With `expect` (lockstep), first arms the gate for that many states, so that the
    /// [`StateTap`] is woken once, when the last of them is in (else at every state).
    pub fn publish(&self, expect: Option<u32>) {
        if let Some(expected) = expect {
            self.gate.arm(expected);
        }
        self.gate.command_published();
    }
}

/// A joining host: reads its vehicles' state boards (following a restarted vehicle to its new
/// board).
pub struct StateTap {
    boards: Vec<(u32, Option<ReadBoard<VehicleStateMsg>>, Cell<u32>)>,
    gate: Gate,
    arrived_seen: Cell<u32>,
    exits_seen: Cell<u32>,
    n: usize,
    bounds: StateBounds,
    node: Node<ipc::Service>,
}

impl StateTap {
    /// Reads the state boards of `ids` (the vehicles of a fleet of `n` on this host).
    pub fn open(
        ns: &IpcNamespace,
        n: usize,
        ids: &[u32],
        bounds: StateBounds,
    ) -> Result<Self, ProtocolError> {
        check_ids(n, ids)?;
        let node = ns.node("bridge-vehicles", false)?;
        let gate = Gate::open(ns, n)?;
        let exits_seen = Cell::new(gate.page().exits.load(Ordering::SeqCst));
        Ok(Self {
            boards: ids.iter().map(|&id| (id, None, Cell::new(0))).collect(),
            gate,
            arrived_seen: Cell::new(0),
            exits_seen,
            n,
            bounds,
            node,
        })
    }

    /// Calls `f` with every state written since the last call and its verdict
    /// ([`check_state`], and that it names its board's vehicle).
    pub fn drain(&mut self, mut f: impl FnMut(&VehicleStateMsg, Result<(), ProtocolError>)) {
        self.arrived_seen
            .set(self.gate.page().arrived.load(Ordering::SeqCst));
        for (id, board, failed) in &mut self.boards {
            let id = *id;
            let word = self.gate.state_boards()[id as usize - 1].load(Ordering::SeqCst);
            follow_board(board, failed, word, |generation| {
                ReadBoard::open(
                    &self.node,
                    &names::state(id, generation),
                    Limits::state(),
                    STATE_KEY,
                    generation,
                    VehicleStateMsg::UNWRITTEN,
                )
            });
            if let Some(m) = board
                .as_mut()
                .and_then(|b| b.fresh(VehicleStateMsg::same_as))
            {
                let verdict = check_state(&m, self.n, &self.bounds).and_then(|()| {
                    if m.vehicle_id == id {
                        Ok(())
                    } else {
                        Err(ProtocolError::Invalid {
                            peer: format!("vehicle {id}"),
                            detail: format!("a state naming vehicle {}", m.vehicle_id),
                        })
                    }
                });
                f(&m, verdict);
            }
        }
    }

    /// Waits until a vehicle of this host publishes a state with a wake-up (lockstep), or
    /// `timeout` (realtime vehicles wake nobody: the tap polls).
    pub fn wait(&self, timeout: Duration) -> bool {
        self.gate.wait(
            &self.gate.page().arrived,
            self.arrived_seen.get(),
            &self.exits_seen,
            timeout,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{CoordinatorPorts, VehiclePorts};
    use nalgebra::Vector2;

    use crate::protocol::testing::{TestNs, WIDE};

    fn state(id: u32, seq: u64) -> VehicleStateMsg {
        let s = shoal_core::model::VehicleState {
            x_m: f64::from(id),
            y_m: seq as f64,
            ..Default::default()
        };
        let mut m = VehicleStateMsg::new(id, seq, seq as f64 * 0.01, 0, &s);
        m.pid = 999_999;
        m
    }

    /// The commands a vehicle is woken for (each passing its check).
    fn commands_woken_for(vehicle: &VehiclePorts) -> Vec<VehicleCommandMsg> {
        assert!(vehicle.wait_command(Duration::from_secs(5)).unwrap());
        let mut got = Vec::new();
        vehicle
            .drain_commands(|m, verdict| {
                verdict.unwrap();
                got.push(*m);
            })
            .unwrap();
        got
    }

    /// The states the coordinator reads (each passing its check), by vehicle.
    fn states_seen(coordinator: &CoordinatorPorts) -> Vec<(u32, VehicleStateMsg)> {
        let mut seen = Vec::new();
        coordinator
            .drain_states(|id, m, verdict| {
                verdict.unwrap();
                seen.push((id, *m));
            })
            .unwrap();
        seen
    }

    /// Two hosts in two namespaces of this process, joined by hand (what the Zenoh bridge
    /// carries): a tick goes coordinator -> tap -> relay -> vehicle and back, bit for bit, with
    /// the bridge's pid on what each side reads.
    #[test]
    fn a_tick_crosses_two_namespaces_through_the_relays_bit_for_bit() {
        let (a, b) = (TestNs::new(), TestNs::new());
        let coordinator = CoordinatorPorts::open(
            &a.0,
            2,
            0,
            WIDE,
            shoal_core::scenario::ControlPlacement::Coordinator,
        )
        .unwrap();
        let states_in = StateRelay::open(&a.0, 2, &[2], WIDE).unwrap();
        let mut commands_out = CommandTap::open(&a.0, 2, &[2], WIDE).unwrap();
        let commands_in = CommandRelay::open(&b.0, 2, &[2], WIDE).unwrap();
        let mut states_out = StateTap::open(&b.0, 2, &[2], WIDE).unwrap();
        let vehicle = VehiclePorts::open(&b.0, 2, 2, 0, WIDE).unwrap();
        coordinator.connect().unwrap();
        vehicle.connect().unwrap();

        coordinator
            .write_commands(
                CommandTick {
                    seq: 7,
                    t_s: 0.07,
                    incarnation: 0,
                },
                &[Some(Vector2::new(1.0, 2.0)), Some(Vector2::new(0.25, -0.5))],
                &[],
                0,
                true,
            )
            .unwrap();
        coordinator.publish_commands();
        assert!(commands_out.wait(Duration::from_secs(5)));
        let mut carried = Vec::new();
        commands_out.drain(|m, verdict| {
            verdict.unwrap();
            carried.push(*m);
        });
        assert_eq!(
            carried.len(),
            1,
            "only the remote vehicle's entry is carried"
        );
        assert_eq!((carried[0].vehicle_id, carried[0].seq), (2, 7));
        commands_in.relay(&carried[0], "host a").unwrap();
        commands_in.publish(Some(1));
        let got = commands_woken_for(&vehicle);
        assert_eq!(got.len(), 1);
        assert_eq!(
            (got[0].u1_mps2, got[0].u2_mps2, got[0].pid),
            (0.25, -0.5, std::process::id())
        );

        vehicle.send_state(&state(2, 7), true).unwrap();
        assert!(states_out.wait(Duration::from_secs(5)));
        let mut up = Vec::new();
        states_out.drain(|m, verdict| {
            verdict.unwrap();
            up.push(*m);
        });
        assert_eq!(up.len(), 1);
        states_in.relay(&up[0], "host b", true).unwrap();
        let seen = states_seen(&coordinator);
        assert_eq!(seen.len(), 1);
        let (id, m) = seen[0];
        assert_eq!(id, 2);
        assert!(VehicleStateMsg { pid: 999_999, ..m }.same_as(&state(2, 7)));
        assert_eq!(
            m.pid,
            std::process::id(),
            "the bridge speaks for the vehicle"
        );
    }

    /// The writers move to the thread a message arrives on (a bridge writes from Zenoh's
    /// callback): made on one thread, written from another, read by the single-threaded ports.
    #[test]
    fn relays_made_on_one_thread_write_from_another_onto_the_processes_boards() {
        fn send<T: Send>(t: T) -> T {
            t
        }
        let (a, b) = (TestNs::new(), TestNs::new());
        let coordinator = CoordinatorPorts::open(
            &a.0,
            2,
            0,
            WIDE,
            shoal_core::scenario::ControlPlacement::Coordinator,
        )
        .unwrap();
        let states_in = send(StateRelay::open(&a.0, 2, &[1], WIDE).unwrap());
        let commands_in = send(CommandRelay::open(&b.0, 2, &[1], WIDE).unwrap());
        let vehicle = VehiclePorts::open(&b.0, 2, 1, 0, WIDE).unwrap();
        coordinator.connect().unwrap();
        vehicle.connect().unwrap();
        let command = VehicleCommandMsg {
            protocol_version: PROTOCOL_VERSION,
            vehicle_id: 1,
            seq: 3,
            t_s: 0.03,
            incarnation: 0,
            pid: 1,
            flags: 0,
            active: 1,
            u1_mps2: 0.5,
            u2_mps2: -0.125,
            ..VehicleCommandMsg::UNWRITTEN
        };
        std::thread::spawn(move || {
            states_in.relay(&state(1, 3), "host b", true).unwrap();
            commands_in.relay(&command, "host a").unwrap();
            commands_in.publish(Some(1));
            // Dropped here, on the thread that wrote: the boards stay until their readers go.
        })
        .join()
        .unwrap();
        let got = commands_woken_for(&vehicle);
        assert_eq!(got.len(), 1);
        assert_eq!(
            (got[0].seq, got[0].u1_mps2, got[0].u2_mps2),
            (3, 0.5, -0.125)
        );
        let seen = states_seen(&coordinator);
        assert_eq!(seen.len(), 1);
        assert_eq!((seen[0].0, seen[0].1.seq), (1, 3));
    }

    #[test]
    fn a_relay_refuses_a_message_for_a_vehicle_it_does_not_carry_or_out_of_bounds() {
        let a = TestNs::new();
        let states_in = StateRelay::open(&a.0, 3, &[3], WIDE).unwrap();
        let e = states_in.relay(&state(2, 1), "host b", false).unwrap_err();
        assert!(e.to_string().contains("not one of its vehicles"), "{e}");
        let bad = VehicleStateMsg {
            x_m: f64::NAN,
            ..state(3, 1)
        };
        let e = states_in.relay(&bad, "host b", false).unwrap_err();
        assert!(e.to_string().contains("x_m"), "{e}");
        let b = TestNs::new();
        let commands_in = CommandRelay::open(&b.0, 3, &[3], WIDE).unwrap();
        let c = VehicleCommandMsg {
            protocol_version: PROTOCOL_VERSION,
            vehicle_id: 1,
            seq: 1,
            t_s: 0.01,
            incarnation: 0,
            pid: 1,
            flags: 0,
            active: 1,
            ..VehicleCommandMsg::UNWRITTEN
        };
        let e = commands_in.relay(&c, "host a").unwrap_err();
        assert!(e.to_string().contains("not on this host"), "{e}");
        assert!(StateRelay::open(&a.0, 3, &[4], WIDE).is_err());
    }
}
