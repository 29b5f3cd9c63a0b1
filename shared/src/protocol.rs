//! The one home of Shoal's inter-process protocol: message types (fixed-size, `#[repr(C)]`,
//! `Copy`, `ZeroCopySend`, explicit `#[type_name]`, a checked protocol version), service names
//! under a per-run prefix, service settings sized for the fleet, and the port bundles each side
//! opens. Services are named by direction: `vehicle_to_coordinator/*`, `coordinator_to_vehicle/*`.
//!
//! Exchange per control tick k:
//! 1. each vehicle publishes its [`VehicleStateMsg`] (state at t_k, `seq = k`) and notifies
//!    `vehicle_to_coordinator/state_ready`;
//! 2. the coordinator, once it holds the states it needs, publishes ONE [`FleetCommandMsg`]
//!    (every vehicle's `u_i`, `seq = k`) and notifies `coordinator_to_vehicle/command_ready`.
//!
//! In realtime mode nobody waits for the other side: each process uses the latest sample and
//! judges its age by the simulation time it carries.

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::time::Duration;

/// Version of the message layouts below; a peer with another version is refused.
pub const PROTOCOL_VERSION: u32 = 1;

/// Largest fleet the fixed-size messages carry.
pub const MAX_VEHICLES: usize = 256;

/// Spare port slots per service beyond the fleet: restarted processes whose dead ports are not
/// yet cleaned, and observers.
const SPARE_PORTS: usize = 4;

/// `flags` bit of [`VehicleStateMsg`]: the vehicle is in safe mode (coordinator lost).
pub const STATE_FLAG_SAFE_MODE: u32 = 1;
/// `flags` bit of [`VehicleStateMsg`]: the vehicle logged its last row and is leaving.
pub const STATE_FLAG_DONE: u32 = 2;

/// `flags` bit of [`FleetCommandMsg`]: no commands, a rendezvous. Lockstep vehicles behind
/// `seq` step on (holding safe inputs, at wall-clock pace) until they reach it, then wait for
/// the command of tick `seq`. Sent by a coordinator that (re)joins a fleet whose vehicles kept
/// integrating in safe mode.
pub const COMMAND_FLAG_SYNC: u32 = 1;

/// A vehicle's state at simulation time `t_s` (vehicle -> coordinator).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("ShoalVehicleStateV1")]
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
}

/// One vehicle's commanded acceleration u_i = (u_i1, u_i2), eq. (45).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("ShoalCommandEntryV1")]
pub struct CommandEntry {
    /// u_i1, m/s^2.
    pub u1_mps2: f64,
    /// u_i2, m/s^2.
    pub u2_mps2: f64,
    /// 1 if the vehicle is part of the formation, 0 if it is excluded (lost, not yet
    /// rejoined): an excluded vehicle holds safe inputs.
    pub active: u32,
    /// Reserved, 0.
    pub reserved: u32,
}

/// Every vehicle's command for one tick in one sample (coordinator -> vehicles): one send and
/// one wake-up per tick for the whole fleet instead of N.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("ShoalFleetCommandV1")]
pub struct FleetCommandMsg {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Number of valid entries (N).
    pub n_vehicles: u32,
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
    /// Reserved, 0.
    pub reserved: u32,
    /// Entry i is vehicle i + 1's command.
    pub commands: [CommandEntry; MAX_VEHICLES],
}

impl VehicleStateMsg {
    /// Wraps a state for sending.
    pub fn new(
        vehicle_id: u32,
        seq: u64,
        t_s: f64,
        incarnation: u32,
        s: &crate::model::VehicleState,
    ) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            vehicle_id,
            seq,
            incarnation,
            flags: 0,
            pid: std::process::id(),
            reserved: 0,
            t_s,
            x_m: s.x_m,
            y_m: s.y_m,
            psi_rad: s.psi_rad,
            u_mps: s.u_mps,
            v_mps: s.v_mps,
            r_radps: s.r_radps,
        }
    }

    /// The state it carries (bit-exact).
    pub fn state(&self) -> crate::model::VehicleState {
        crate::model::VehicleState {
            x_m: self.x_m,
            y_m: self.y_m,
            psi_rad: self.psi_rad,
            u_mps: self.u_mps,
            v_mps: self.v_mps,
            r_radps: self.r_radps,
        }
    }
}

/// Why the protocol could not be set up or a message was refused.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// A peer speaks another protocol version.
    #[error("{peer} speaks protocol version {got}, this process speaks {PROTOCOL_VERSION}")]
    VersionMismatch {
        /// Who sent it.
        peer: String,
        /// Its version.
        got: u32,
    },
    /// A message names a vehicle outside the fleet.
    #[error("a state message names vehicle {vehicle_id}, the fleet is 1..={n}")]
    UnknownVehicle {
        /// The id in the message.
        vehicle_id: u32,
        /// Fleet size.
        n: usize,
    },
    /// The fleet is larger than the messages carry.
    #[error("{n} vehicles: the protocol carries at most {MAX_VEHICLES}")]
    FleetTooLarge {
        /// Requested N.
        n: usize,
    },
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {what}: {detail}")]
    Ipc {
        /// What was being done.
        what: String,
        /// The iceoryx2 error.
        detail: String,
    },
}

fn ipc<E: std::fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> ProtocolError {
    let what = what.into();
    move |e| ProtocolError::Ipc {
        what,
        detail: format!("{e:?}"),
    }
}

/// Checks a received state: version and vehicle id.
pub fn check_state(msg: &VehicleStateMsg, n: usize) -> Result<(), ProtocolError> {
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
    Ok(())
}

/// Checks a received fleet command's version.
pub fn check_command(msg: &FleetCommandMsg) -> Result<(), ProtocolError> {
    if msg.protocol_version != PROTOCOL_VERSION {
        return Err(ProtocolError::VersionMismatch {
            peer: "the coordinator".into(),
            got: msg.protocol_version,
        });
    }
    Ok(())
}

/// Where a run's iceoryx2 resources live: a per-run prefix (namespacing every node, service and
/// `/dev/shm` segment) and a per-run root directory (node files, listener sockets).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcNamespace {
    /// Prefix, e.g. `shl_1234_0_`.
    pub prefix: String,
    /// Root directory, e.g. `/tmp/shoal/shl_1234_0_/`.
    pub root: String,
}

impl IpcNamespace {
    /// The iceoryx2 configuration for this namespace.
    pub fn config(&self) -> Result<Config, ProtocolError> {
        let mut cfg = Config::default();
        cfg.global.prefix = FileName::new(self.prefix.as_bytes()).map_err(ipc("prefix"))?;
        let root = if self.root.ends_with('/') {
            self.root.clone()
        } else {
            format!("{}/", self.root)
        };
        cfg.global.set_root_path(
            &iceoryx2::prelude::Path::new(root.as_bytes()).map_err(ipc("root path"))?,
        );
        Ok(cfg)
    }

    /// Creates this process's node (signals are left to the process, not iceoryx2).
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, ProtocolError> {
        let cfg = self.config()?;
        NodeBuilder::new()
            .name(&NodeName::new(name).map_err(ipc("node name"))?)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(ipc(format!("creating node {name}")))
    }
}

/// Service names (relative to the prefix).
pub mod names {
    /// Vehicle states.
    pub const STATE: &str = "shoal/vehicle_to_coordinator/state";
    /// "A state was published."
    pub const STATE_READY: &str = "shoal/vehicle_to_coordinator/state_ready";
    /// Fleet commands.
    pub const COMMAND: &str = "shoal/coordinator_to_vehicle/command";
    /// "A fleet command was published."
    pub const COMMAND_READY: &str = "shoal/coordinator_to_vehicle/command_ready";
}

type StateFactory = PubSubFactory<ipc::Service, VehicleStateMsg, ()>;
type CommandFactory = PubSubFactory<ipc::Service, FleetCommandMsg, ()>;

struct Services {
    state: StateFactory,
    state_ready: EventFactory<ipc::Service>,
    command: CommandFactory,
    command_ready: EventFactory<ipc::Service>,
}

/// Opens (or creates) the four services with limits sized for `n` vehicles. Every process
/// computes the same limits from the same N, as iceoryx2 requires.
fn services(node: &Node<ipc::Service>, n: usize) -> Result<Services, ProtocolError> {
    if n > MAX_VEHICLES {
        return Err(ProtocolError::FleetTooLarge { n });
    }
    let fleet = n + SPARE_PORTS;
    let nodes = n + 2 * SPARE_PORTS;
    let name = |s: &str| ServiceName::new(s).map_err(ipc(format!("service name {s}")));
    let state = node
        .service_builder(&name(names::STATE)?)
        .publish_subscribe::<VehicleStateMsg>()
        .max_publishers(fleet)
        .max_subscribers(SPARE_PORTS)
        .max_nodes(nodes)
        // Each vehicle has at most a couple of states in flight; in realtime the oldest are
        // dropped, which is what a consumer of "the latest state" wants.
        .subscriber_max_buffer_size(4)
        .history_size(0)
        .open_or_create()
        .map_err(ipc(names::STATE))?;
    let state_ready = node
        .service_builder(&name(names::STATE_READY)?)
        .event()
        .max_notifiers(fleet)
        .max_listeners(SPARE_PORTS)
        .max_nodes(nodes)
        .open_or_create()
        .map_err(ipc(names::STATE_READY))?;
    let command = node
        .service_builder(&name(names::COMMAND)?)
        .publish_subscribe::<FleetCommandMsg>()
        .max_publishers(SPARE_PORTS)
        .max_subscribers(fleet)
        .max_nodes(nodes)
        .subscriber_max_buffer_size(2)
        .history_size(0)
        .open_or_create()
        .map_err(ipc(names::COMMAND))?;
    let command_ready = node
        .service_builder(&name(names::COMMAND_READY)?)
        .event()
        .max_notifiers(SPARE_PORTS)
        .max_listeners(fleet)
        .max_nodes(nodes)
        .open_or_create()
        .map_err(ipc(names::COMMAND_READY))?;
    Ok(Services {
        state,
        state_ready,
        command,
        command_ready,
    })
}

/// The ports of one vehicle process.
pub struct VehiclePorts {
    state: Publisher<ipc::Service, VehicleStateMsg, ()>,
    state_ready: Notifier<ipc::Service>,
    commands: Subscriber<ipc::Service, FleetCommandMsg, ()>,
    command_ready: Listener<ipc::Service>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl VehiclePorts {
    /// Opens the vehicle side for vehicle `vehicle_id` of a fleet of `n`.
    pub fn open(ns: &IpcNamespace, n: usize, vehicle_id: u32) -> Result<Self, ProtocolError> {
        let node = ns.node(&format!("vehicle-{vehicle_id}"))?;
        let s = services(&node, n)?;
        Ok(Self {
            state: s
                .state
                .publisher_builder()
                .create()
                .map_err(ipc("state publisher"))?,
            state_ready: s
                .state_ready
                .notifier_builder()
                .create()
                .map_err(ipc("state_ready notifier"))?,
            commands: s
                .command
                .subscriber_builder()
                .create()
                .map_err(ipc("command subscriber"))?,
            command_ready: s
                .command_ready
                .listener_builder()
                .create()
                .map_err(ipc("command_ready listener"))?,
            _services: s,
            _node: node,
        })
    }

    /// Publishes a state; with `wake`, also notifies the coordinator.
    pub fn send_state(&self, msg: &VehicleStateMsg, wake: bool) -> Result<(), ProtocolError> {
        self.state.send_copy(*msg).map_err(ipc("sending state"))?;
        if wake {
            self.state_ready
                .notify()
                .map_err(ipc("notifying state_ready"))?;
        }
        Ok(())
    }

    /// Drains received fleet commands, calling `f` for each (oldest first).
    pub fn drain_commands(
        &self,
        mut f: impl FnMut(&FleetCommandMsg) -> Result<(), ProtocolError>,
    ) -> Result<(), ProtocolError> {
        while let Some(sample) = self.commands.receive().map_err(ipc("receiving command"))? {
            check_command(sample.payload())?;
            f(sample.payload())?;
        }
        Ok(())
    }

    /// Blocks until a command notification arrives or `timeout` passes.
    pub fn wait_command(&self, timeout: Duration) -> Result<(), ProtocolError> {
        wait_interruptible(&self.command_ready, timeout, "waiting for command_ready")
    }
}

/// The ports of the coordinator process.
pub struct CoordinatorPorts {
    states: Subscriber<ipc::Service, VehicleStateMsg, ()>,
    state_ready: Listener<ipc::Service>,
    command: Publisher<ipc::Service, FleetCommandMsg, ()>,
    command_ready: Notifier<ipc::Service>,
    n: usize,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl CoordinatorPorts {
    /// Opens the coordinator side for a fleet of `n`.
    pub fn open(ns: &IpcNamespace, n: usize) -> Result<Self, ProtocolError> {
        let node = ns.node("coordinator")?;
        let s = services(&node, n)?;
        Ok(Self {
            states: s
                .state
                .subscriber_builder()
                .create()
                .map_err(ipc("state subscriber"))?,
            state_ready: s
                .state_ready
                .listener_builder()
                .create()
                .map_err(ipc("state_ready listener"))?,
            command: s
                .command
                .publisher_builder()
                .create()
                .map_err(ipc("command publisher"))?,
            command_ready: s
                .command_ready
                .notifier_builder()
                .create()
                .map_err(ipc("command_ready notifier"))?,
            n,
            _services: s,
            _node: node,
        })
    }

    /// Drains received states (checked), calling `f` for each.
    pub fn drain_states(&self, mut f: impl FnMut(&VehicleStateMsg)) -> Result<(), ProtocolError> {
        while let Some(sample) = self.states.receive().map_err(ipc("receiving state"))? {
            check_state(sample.payload(), self.n)?;
            f(sample.payload());
        }
        Ok(())
    }

    /// Blocks until a state notification arrives or `timeout` passes.
    pub fn wait_state(&self, timeout: Duration) -> Result<(), ProtocolError> {
        wait_interruptible(&self.state_ready, timeout, "waiting for state_ready")
    }

    /// Publishes one fleet command; with `wake`, notifies the vehicles. `commands[i]` is
    /// vehicle i + 1's command, `None` if it is excluded from the formation. `flags` are
    /// `COMMAND_FLAG_*` bits.
    pub fn send_commands(
        &self,
        seq: u64,
        t_s: f64,
        incarnation: u32,
        commands: &[Option<nalgebra::Vector2<f64>>],
        flags: u32,
        wake: bool,
    ) -> Result<(), ProtocolError> {
        let mut msg = FleetCommandMsg {
            protocol_version: PROTOCOL_VERSION,
            n_vehicles: commands.len() as u32,
            seq,
            t_s,
            incarnation,
            pid: std::process::id(),
            flags,
            reserved: 0,
            commands: [CommandEntry::default(); MAX_VEHICLES],
        };
        for (e, u) in msg.commands.iter_mut().zip(commands) {
            if let Some(u) = u {
                *e = CommandEntry {
                    u1_mps2: u.x,
                    u2_mps2: u.y,
                    active: 1,
                    reserved: 0,
                };
            }
        }
        self.command
            .send_copy(msg)
            .map_err(ipc("sending fleet command"))?;
        if wake {
            self.command_ready
                .notify()
                .map_err(ipc("notifying command_ready"))?;
        }
        Ok(())
    }
}

/// `timed_wait` that treats a signal (EINTR: SIGCONT after SIGSTOP, SIGCHLD...) as an early
/// wake-up: callers re-check their condition and wait again.
fn wait_interruptible(
    l: &Listener<ipc::Service>,
    timeout: Duration,
    what: &str,
) -> Result<(), ProtocolError> {
    match l.timed_wait(|_| {}, timeout) {
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(ipc(what)(e)),
    }
}
