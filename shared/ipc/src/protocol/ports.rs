//! The port bundles each side opens: [`VehiclePorts`] (writes its state board, reads the
//! command board) and [`CoordinatorPorts`] (writes the command board, reads every state
//! board), both waking their peers through the gate.

use super::board::{follow_board, ReadBoard, ReadEntries, WriteBoard};
use super::error::ProtocolError;
use super::gate::Gate;
use super::messages::own_pid;
use super::messages::*;
use super::names::{self, IpcNamespace, Limits, STATE_KEY};
use iceoryx2::prelude::*;
use shoal_core::bounds::StateBounds;
use shoal_core::onboard::medium::{Heard, PostedCopies};
use shoal_core::scenario::ControlPlacement;
use std::cell::{Cell, RefCell};
use std::sync::atomic::Ordering;
use std::time::Duration;

/// The ports of one vehicle process.
pub struct VehiclePorts {
    vehicle_id: u32,
    /// This vehicle's state board (one entry).
    state: WriteBoard<VehicleStateMsg>,
    /// The command board of the coordinator the gate announces (none before it is up).
    command: RefCell<Option<ReadBoard<VehicleCommandMsg>>>,
    /// Gate word of a command board that could not be opened.
    command_failed: Cell<u32>,
    /// The medium board of the command board's coordinator, once [`Self::hear_medium`] asked
    /// for it (the law flies on the vehicles).
    medium: RefCell<Option<ReadEntries<MediumMsg>>>,
    wants_medium: bool,
    gate: Gate,
    /// `command` gate word read before the last drain.
    command_seen: Cell<u32>,
    /// Gate bell rings acted on.
    exits_seen: Cell<u32>,
    n: usize,
    /// What a received command may be.
    bounds: StateBounds,
    node: Node<ipc::Service>,
}

impl VehiclePorts {
    /// Opens the vehicle side for incarnation `incarnation` of vehicle `vehicle_id` of a fleet
    /// of `n`: creates its state board and announces it. A restarted process (incarnation > 0)
    /// also reaps its dead predecessor's iceoryx2 resources (see [`IpcNamespace::node`]).
    pub fn open(
        ns: &IpcNamespace,
        n: usize,
        vehicle_id: u32,
        incarnation: u32,
        bounds: StateBounds,
    ) -> Result<Self, ProtocolError> {
        if n > MAX_VEHICLES {
            return Err(ProtocolError::FleetTooLarge { n });
        }
        if vehicle_id == 0 || vehicle_id as usize > n {
            return Err(ProtocolError::UnknownVehicle { vehicle_id, n });
        }
        let node = ns.node(&format!("vehicle-{vehicle_id}"), incarnation > 0)?;
        let state = WriteBoard::create(
            &node,
            |g| names::state(vehicle_id, g),
            incarnation,
            &Limits::state(),
            &[(STATE_KEY, VehicleStateMsg::UNWRITTEN)],
        )?;
        let gate = Gate::open(ns, n)?;
        gate.state_boards()[vehicle_id as usize - 1].store(state.generation + 1, Ordering::SeqCst);
        let exits_seen = gate.page().exits.load(Ordering::SeqCst);
        Ok(Self {
            vehicle_id,
            state,
            command: RefCell::new(None),
            command_failed: Cell::new(0),
            medium: RefCell::new(None),
            wants_medium: false,
            gate,
            command_seen: Cell::new(0),
            exits_seen: Cell::new(exits_seen),
            n,
            bounds,
            node,
        })
    }

    /// Opens the command board the gate announces, unless already open.
    fn follow_coordinator(&self) {
        let word = self.gate.page().command_board.load(Ordering::SeqCst);
        follow_board(
            &mut self.command.borrow_mut(),
            &self.command_failed,
            word,
            |generation| {
                ReadBoard::open(
                    &self.node,
                    &names::command(generation),
                    Limits::command(self.n),
                    self.vehicle_id,
                    generation,
                    VehicleCommandMsg::UNWRITTEN,
                )
            },
        );
        if !self.wants_medium {
            return;
        }
        let Some(generation) = self.command.borrow().as_ref().map(|b| b.generation) else {
            return;
        };
        let mut medium = self.medium.borrow_mut();
        if medium.as_ref().is_none_or(|m| m.generation != generation) {
            // Created with the command board, before it was announced.
            *medium = ReadEntries::open(
                &self.node,
                &names::medium(generation),
                Limits::command(self.n),
                1..=self.n as u32,
                generation,
            )
            .map_err(|e| tracing::warn!(error = %e, "the medium board cannot be opened"))
            .ok();
        }
    }

    /// This vehicle flies the law itself: it reads the medium board the coordinator writes
    /// beside its command board.
    pub fn hear_medium(&mut self) {
        self.wants_medium = true;
    }

    /// The copies of vehicle `vehicle_id`'s state on the water, checked ([`MediumMsg::copies`]);
    /// none before the medium board is open.
    pub fn posted(&self, vehicle_id: u32) -> Result<PostedCopies, ProtocolError> {
        let entry = self
            .medium
            .borrow()
            .as_ref()
            .and_then(|m| m.get(vehicle_id as usize - 1));
        match entry {
            Some(m) => m.copies(vehicle_id, &self.bounds),
            None => Ok([None; MEDIUM_COPIES]),
        }
    }

    /// Maps the coordinator's command board now, so the first exchange of a realtime run does
    /// not pay for it inside a control period. Call once all processes are up (after `start`).
    pub fn connect(&self) -> Result<(), ProtocolError> {
        self.follow_coordinator();
        Ok(())
    }

    /// Publishes a state; with `wake`, also notifies the coordinator.
    pub fn send_state(&self, msg: &VehicleStateMsg, wake: bool) -> Result<(), ProtocolError> {
        for entry in &self.state.entries {
            entry.update_with_copy(*msg);
        }
        if wake {
            self.gate.state_arrived();
        }
        Ok(())
    }

    /// Calls `f` with this vehicle's command if the coordinator wrote a new one since the last
    /// call (a board holds the latest command only), and the verdict of [`check_command`] on
    /// it: a refused command is the caller's to act on (safe mode), never to apply.
    pub fn drain_commands(
        &self,
        mut f: impl FnMut(&VehicleCommandMsg, Result<(), ProtocolError>),
    ) -> Result<(), ProtocolError> {
        self.command_seen
            .set(self.gate.page().command.load(Ordering::SeqCst));
        self.follow_coordinator();
        let fresh = self
            .command
            .borrow_mut()
            .as_mut()
            .and_then(|b| b.fresh(VehicleCommandMsg::same_as));
        if let Some(m) = fresh {
            f(&m, check_command(&m, self.vehicle_id, &self.bounds));
        }
        Ok(())
    }

    /// Blocks until a command notification arrives or `timeout` passes; true if a
    /// notification arrived (false: timed out, interrupted by a signal, or the launcher rang
    /// the gate because a process exited: check the coordinator's liveness).
    pub fn wait_command(&self, timeout: Duration) -> Result<bool, ProtocolError> {
        Ok(self.gate.wait(
            &self.gate.page().command,
            self.command_seen.get(),
            &self.exits_seen,
            timeout,
        ))
    }
}

/// The ports of the coordinator process.
pub struct CoordinatorPorts {
    /// The command board; entry i is vehicle i + 1's command.
    commands: WriteBoard<VehicleCommandMsg>,
    /// The medium board (the law flies on the vehicles); entry i: vehicle i + 1's state on the
    /// water.
    medium: Option<WriteBoard<MediumMsg>>,
    /// Entry i: the state board of vehicle i + 1 the gate announces.
    states: RefCell<Vec<Option<ReadBoard<VehicleStateMsg>>>>,
    /// Per vehicle: gate word of a state board that could not be opened.
    states_failed: Vec<Cell<u32>>,
    gate: Gate,
    /// `arrived` gate word read before the last drain.
    arrived_seen: Cell<u32>,
    /// Gate bell rings acted on.
    exits_seen: Cell<u32>,
    n: usize,
    /// What a received state may be.
    bounds: StateBounds,
    node: Node<ipc::Service>,
}

impl CoordinatorPorts {
    /// Opens the coordinator side (incarnation `incarnation`) for a fleet of `n` whose law
    /// flies at `placement`: creates the command board (and with the law on the vehicles the
    /// medium board) and announces it. A restarted process reaps its dead predecessor's
    /// resources (see [`IpcNamespace::node`]).
    pub fn open(
        ns: &IpcNamespace,
        n: usize,
        incarnation: u32,
        bounds: StateBounds,
        placement: ControlPlacement,
    ) -> Result<Self, ProtocolError> {
        if n > MAX_VEHICLES {
            return Err(ProtocolError::FleetTooLarge { n });
        }
        let node = ns.node("coordinator", incarnation > 0)?;
        let entries: Vec<_> = (1..=n as u32)
            .map(|id| (id, VehicleCommandMsg::UNWRITTEN))
            .collect();
        let commands = WriteBoard::create(
            &node,
            names::command,
            incarnation,
            &Limits::command(n),
            &entries,
        )?;
        let medium = match placement {
            ControlPlacement::Coordinator => None,
            ControlPlacement::Vehicle => {
                let entries: Vec<_> = (1..=n as u32)
                    .map(|id| (id, MediumMsg::UNWRITTEN))
                    .collect();
                let g = commands.generation;
                let board =
                    WriteBoard::create(&node, names::medium, g, &Limits::command(n), &entries)?;
                if board.generation != g {
                    return Err(ProtocolError::Invalid {
                        peer: "this coordinator".into(),
                        detail: format!(
                            "medium board {} taken by a dead coordinator",
                            names::medium(g)
                        ),
                    });
                }
                Some(board)
            }
        };
        let gate = Gate::open(ns, n)?;
        gate.page()
            .command_board
            .store(commands.generation + 1, Ordering::SeqCst);
        let exits_seen = gate.page().exits.load(Ordering::SeqCst);
        Ok(Self {
            commands,
            medium,
            states: RefCell::new((0..n).map(|_| None).collect()),
            states_failed: (0..n).map(|_| Cell::new(0)).collect(),
            gate,
            arrived_seen: Cell::new(0),
            exits_seen: Cell::new(exits_seen),
            n,
            bounds,
            node,
        })
    }

    /// Opens every state board the gate announces that is not open yet (a new vehicle
    /// incarnation announces a new board).
    fn follow_vehicles(&self) {
        let mut states = self.states.borrow_mut();
        for (i, board) in states.iter_mut().enumerate() {
            let word = self.gate.state_boards()[i].load(Ordering::SeqCst);
            let vehicle_id = i as u32 + 1;
            follow_board(board, &self.states_failed[i], word, |generation| {
                ReadBoard::open(
                    &self.node,
                    &names::state(vehicle_id, generation),
                    Limits::state(),
                    STATE_KEY,
                    generation,
                    VehicleStateMsg::UNWRITTEN,
                )
            });
        }
    }

    /// Maps every vehicle's state board now; see [`VehiclePorts::connect`].
    pub fn connect(&self) -> Result<(), ProtocolError> {
        self.follow_vehicles();
        Ok(())
    }

    /// Calls `f` with every vehicle's state that changed since the last call: the id of the
    /// vehicle whose board it was on, the message, and its verdict ([`check_state`], and that
    /// it names its own board's vehicle). A refused state is the caller's to act on
    /// (quarantine of the board's vehicle), never to use.
    pub fn drain_states(
        &self,
        mut f: impl FnMut(u32, &VehicleStateMsg, Result<(), ProtocolError>),
    ) -> Result<(), ProtocolError> {
        self.arrived_seen
            .set(self.gate.page().arrived.load(Ordering::SeqCst));
        self.follow_vehicles();
        for (i, board) in self.states.borrow_mut().iter_mut().enumerate() {
            let Some(m) = board
                .as_mut()
                .and_then(|b| b.fresh(VehicleStateMsg::same_as))
            else {
                continue;
            };
            let board_id = i as u32 + 1;
            let verdict = check_state(&m, self.n, &self.bounds).and_then(|()| {
                if m.vehicle_id == board_id {
                    Ok(())
                } else {
                    Err(ProtocolError::Invalid {
                        peer: format!("vehicle {board_id}"),
                        detail: format!("a state naming vehicle {}", m.vehicle_id),
                    })
                }
            });
            f(board_id, &m, verdict);
        }
        Ok(())
    }

    /// Blocks until a state notification arrives or `timeout` passes; true if a notification
    /// arrived (false: timed out, interrupted by a signal, or the launcher rang the gate
    /// because a process exited: check the vehicles' liveness).
    pub fn wait_state(&self, timeout: Duration) -> Result<bool, ProtocolError> {
        Ok(self.gate.wait(
            &self.gate.page().arrived,
            self.arrived_seen.get(),
            &self.exits_seen,
            timeout,
        ))
    }

    /// Writes every vehicle's command for `tick` without waking anyone; with `arm`, first arms
    /// the gate for the states these commands ask for (a lockstep tick: follow with
    /// [`Self::publish_commands`]). `commands[i]` is vehicle i + 1's command, `None` if it is
    /// excluded from the formation; `heard` what reached each vehicle (the law on the
    /// vehicles); `flags` are `COMMAND_FLAG_*` bits.
    pub fn write_commands(
        &self,
        tick: CommandTick,
        commands: &[Option<nalgebra::Vector2<f64>>],
        heard: &[Heard],
        flags: u32,
        arm: bool,
    ) -> Result<(), ProtocolError> {
        if arm {
            self.gate
                .arm(commands.iter().filter(|c| c.is_some()).count() as u32);
        }
        for (i, (entry, u)) in self.commands.entries.iter().zip(commands).enumerate() {
            let (u1_mps2, u2_mps2) = u.map_or((0.0, 0.0), |u| (u.x, u.y));
            let (heard_by, heard_seq) = VehicleCommandMsg::hearing(heard, i);
            entry.update_with_copy(VehicleCommandMsg {
                protocol_version: PROTOCOL_VERSION,
                vehicle_id: i as u32 + 1,
                seq: tick.seq,
                t_s: tick.t_s,
                incarnation: tick.incarnation,
                pid: own_pid(),
                flags,
                active: u32::from(u.is_some()),
                u1_mps2,
                u2_mps2,
                heard_by,
                heard_seq,
            });
        }
        Ok(())
    }

    /// Writes what the medium carries of each vehicle (`posted[i]`: vehicle i + 1's copies on
    /// the water) on the medium board, if this coordinator has one.
    pub fn write_medium(&self, posted: impl Fn(usize) -> PostedCopies) {
        if let Some(board) = &self.medium {
            for (i, entry) in board.entries.iter().enumerate() {
                entry.update_with_copy(MediumMsg::of(i as u32 + 1, &posted(i)));
            }
        }
    }

    /// Wakes every vehicle waiting for the commands written by [`Self::write_commands`]. On one
    /// CPU the woken vehicles run before this returns (wake-up preemption): their whole next
    /// step is inside the call.
    pub fn publish_commands(&self) {
        self.gate.command_published();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lockstep tick's commands: written (gate armed), then published.
    fn send(
        c: &CoordinatorPorts,
        seq: u64,
        t_s: f64,
        incarnation: u32,
        commands: &[Option<nalgebra::Vector2<f64>>],
    ) -> Result<(), ProtocolError> {
        let tick = CommandTick {
            seq,
            t_s,
            incarnation,
        };
        c.write_commands(tick, commands, &[], 0, true)?;
        c.publish_commands();
        Ok(())
    }
    use nalgebra::Vector2;

    use crate::protocol::testing::{TestNs, WIDE};

    fn state(id: u32, seq: u64, incarnation: u32) -> VehicleStateMsg {
        let s = shoal_core::model::VehicleState {
            x_m: f64::from(id),
            y_m: seq as f64,
            ..Default::default()
        };
        VehicleStateMsg::new(id, seq, seq as f64 * 0.01, incarnation, &s)
    }

    fn drain_commands(v: &VehiclePorts) -> Vec<VehicleCommandMsg> {
        let mut got = Vec::new();
        v.drain_commands(|m, verdict| {
            verdict.unwrap();
            got.push(*m);
        })
        .unwrap();
        got
    }

    fn drain_states(c: &CoordinatorPorts) -> Vec<VehicleStateMsg> {
        let mut got = Vec::new();
        c.drain_states(|board, m, verdict| {
            verdict.unwrap();
            assert_eq!(board, m.vehicle_id);
            got.push(*m);
        })
        .unwrap();
        got
    }

    #[test]
    fn each_vehicle_reads_its_own_command_once_per_write() {
        let ns = TestNs::new();
        let c = CoordinatorPorts::open(&ns.0, 2, 0, WIDE, ControlPlacement::Coordinator).unwrap();
        let v1 = VehiclePorts::open(&ns.0, 2, 1, 0, WIDE).unwrap();
        let v2 = VehiclePorts::open(&ns.0, 2, 2, 0, WIDE).unwrap();
        v1.connect().unwrap();
        assert!(drain_commands(&v1).is_empty(), "nothing written yet");
        let u = [Some(Vector2::new(0.5, -0.25)), None];
        send(&c, 7, 0.07, 0, &u).unwrap();
        let got1 = drain_commands(&v1);
        assert_eq!(got1.len(), 1);
        assert_eq!((got1[0].vehicle_id, got1[0].seq, got1[0].active), (1, 7, 1));
        assert_eq!((got1[0].u1_mps2, got1[0].u2_mps2), (0.5, -0.25));
        let got2 = drain_commands(&v2);
        assert_eq!((got2[0].vehicle_id, got2[0].active), (2, 0), "excluded");
        assert!(drain_commands(&v1).is_empty(), "handed on once");
        send(&c, 8, 0.08, 0, &u).unwrap();
        assert_eq!(drain_commands(&v1)[0].seq, 8);
    }

    #[test]
    fn the_coordinator_reads_every_new_state_once() {
        let ns = TestNs::new();
        let c = CoordinatorPorts::open(&ns.0, 3, 0, WIDE, ControlPlacement::Coordinator).unwrap();
        let vs: Vec<_> = (1..=3)
            .map(|id| VehiclePorts::open(&ns.0, 3, id, 0, WIDE).unwrap())
            .collect();
        c.connect().unwrap();
        assert!(drain_states(&c).is_empty());
        for (i, v) in vs.iter().enumerate() {
            v.send_state(&state(i as u32 + 1, 0, 0), true).unwrap();
        }
        let mut ids: Vec<u32> = drain_states(&c).iter().map(|m| m.vehicle_id).collect();
        ids.sort_unstable();
        assert_eq!(ids, [1, 2, 3]);
        assert!(drain_states(&c).is_empty(), "handed on once");
        vs[1].send_state(&state(2, 1, 0), true).unwrap();
        let got = drain_states(&c);
        assert_eq!((got.len(), got[0].vehicle_id, got[0].seq), (1, 2, 1));
    }

    #[test]
    fn a_vehicle_restarted_over_a_dead_writers_board_is_followed_to_a_new_one() {
        let ns = TestNs::new();
        let c = CoordinatorPorts::open(&ns.0, 1, 0, WIDE, ControlPlacement::Coordinator).unwrap();
        let dead = VehiclePorts::open(&ns.0, 1, 1, 0, WIDE).unwrap();
        dead.send_state(&state(1, 3, 0), true).unwrap();
        assert_eq!(drain_states(&c)[0].seq, 3);
        // A killed process never releases its board entry: leak it as one would be.
        std::mem::forget(dead);
        // Started again with the same incarnation, it cannot have that board back...
        let again = VehiclePorts::open(&ns.0, 1, 1, 0, WIDE).unwrap();
        again.send_state(&state(1, 4, 0), true).unwrap();
        // ...and the coordinator follows the gate's announcement to the next generation.
        let got = drain_states(&c);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].seq, 4);
    }

    #[test]
    fn vehicles_follow_a_restarted_coordinator_to_its_board() {
        let ns = TestNs::new();
        let first =
            CoordinatorPorts::open(&ns.0, 1, 0, WIDE, ControlPlacement::Coordinator).unwrap();
        let v = VehiclePorts::open(&ns.0, 1, 1, 0, WIDE).unwrap();
        send(&first, 1, 0.01, 0, &[Some(Vector2::new(1.0, 0.0))]).unwrap();
        assert_eq!(drain_commands(&v)[0].incarnation, 0);
        std::mem::forget(first);
        let second =
            CoordinatorPorts::open(&ns.0, 1, 1, WIDE, ControlPlacement::Coordinator).unwrap();
        send(&second, 9, 0.09, 1, &[Some(Vector2::new(2.0, 0.0))]).unwrap();
        let got = drain_commands(&v);
        assert_eq!(
            (got[0].incarnation, got[0].seq, got[0].u1_mps2),
            (1, 9, 2.0)
        );
    }

    #[test]
    fn a_bell_ring_ends_a_wait_without_news_even_one_rung_before_it() {
        let ns = TestNs::new();
        let c = CoordinatorPorts::open(&ns.0, 1, 0, WIDE, ControlPlacement::Coordinator).unwrap();
        let bell = super::super::GateBell::open(&ns.0).unwrap();
        let long = Duration::from_secs(30);
        c.drain_states(|_, _, _| {}).unwrap();
        // Rung while nobody waits: the next wait returns at once, as "check liveness".
        bell.ring();
        let t = std::time::Instant::now();
        assert!(!c.wait_state(long).unwrap());
        assert!(t.elapsed() < Duration::from_secs(10));
        // Rung during the wait: it wakes the waiter.
        std::thread::scope(|s| {
            s.spawn(|| {
                std::thread::sleep(Duration::from_millis(50));
                bell.ring();
            });
            let t = std::time::Instant::now();
            assert!(!c.wait_state(long).unwrap());
            assert!(t.elapsed() < Duration::from_secs(10));
        });
        // News still reads as news.
        let v = VehiclePorts::open(&ns.0, 1, 1, 0, WIDE).unwrap();
        send(&c, 0, 0.0, 0, &[Some(Vector2::zeros())]).unwrap();
        v.send_state(&state(1, 0, 0), true).unwrap();
        assert!(c.wait_state(long).unwrap());
    }
}
