//! The one home of Shoal's inter-process protocol: message types (fixed-size, `#[repr(C)]`,
//! `Copy`, `ZeroCopySend`, explicit `#[type_name]`, a checked protocol version), service names
//! under a per-run prefix, service settings sized for the fleet, and the port bundles each side
//! opens. Services are named by direction: `vehicle_to_coordinator/*`, `coordinator_to_vehicle/*`.
//!
//! Exchange per control tick k:
//! 1. each vehicle publishes its [`VehicleStateMsg`] (state at t_k, `seq = k`) and bumps the
//!    lockstep gate (a futex word in a shared page, see `Gate`); only the last expected
//!    vehicle's bump wakes the coordinator;
//! 2. the coordinator, once it holds the states it needs, publishes ONE [`FleetCommandMsg`]
//!    (every vehicle's `u_i`, `seq = k`) and wakes every vehicle with one FUTEX_WAKE.
//!
//! The `*_ready` iceoryx2 event services are still opened (same service layout), but lockstep
//! wake-ups go through the gate: an iceoryx2 event costs a Unix datagram per wake-up.
//!
//! In realtime mode nobody waits for the other side: each process uses the latest sample and
//! judges its age by the simulation time it carries.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::cell::Cell;
use std::sync::atomic::{AtomicU32, Ordering};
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
            pid: own_pid(),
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

/// Maps an iceoryx2 error; `what` becomes a `String` only on the error path (the per-tick
/// calls pass a `&'static str`, so the hot path does not allocate).
fn ipc<E: std::fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> ProtocolError {
    move |e| ProtocolError::Ipc {
        what: what.into(),
        detail: format!("{e:?}"),
    }
}

/// This process's id, asked of the kernel once (it is stamped on every message).
fn own_pid() -> u32 {
    static PID: std::sync::OnceLock<u32> = std::sync::OnceLock::new();
    *PID.get_or_init(std::process::id)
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
    /// Root directory, e.g. `/dev/shm/shoal/shl1234x0_/`.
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
    ///
    /// With `reap_dead`, iceoryx2 first looks for dead nodes of the namespace, and of each
    /// service it opens, and removes their resources (a restarted process, whose predecessor was
    /// killed). Without it, it does not: those scans list and probe every node, so a fleet
    /// starting at once paid for them N^2 times. A run's namespace is new
    /// and the launcher removes it at the end, so a first start has nothing to reap.
    pub fn node(&self, name: &str, reap_dead: bool) -> Result<Node<ipc::Service>, ProtocolError> {
        let mut cfg = self.config()?;
        cfg.global.node.cleanup_dead_nodes_on_creation = reap_dead;
        cfg.global.node.cleanup_dead_nodes_on_destruction = false;
        cfg.global.service.cleanup_dead_nodes_on_open = reap_dead;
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

/// The lockstep wake-up gate: one shared page (`/dev/shm/<prefix>shoal_gate`, removed with the
/// run's other segments) holding two futex words. The samples themselves still travel over
/// iceoryx2; the gate only replaces the `*_ready` event notifications, which cost a Unix datagram
/// per wake-up plus a scan of the event bit set. Vehicles bump `arrived` after publishing a
/// state and wake the coordinator only when the count since the last command reaches the
/// number of vehicles that command addressed (one FUTEX_WAKE per tick instead of N); the
/// coordinator bumps `command` after publishing and wakes every vehicle with one FUTEX_WAKE.
/// Every wait still has a finite timeout, so a vehicle that never arrives (dead, hung) costs
/// the same liveness checks as before.
#[repr(C)]
struct GatePage {
    /// States published (wrapping).
    arrived: AtomicU32,
    /// Value of `arrived` when the last command was published.
    base: AtomicU32,
    /// States expected for that command (vehicles it addressed); 0: wake on any.
    expected: AtomicU32,
    /// Commands published (wrapping).
    command: AtomicU32,
}

struct Gate {
    /// One page holding a `GatePage`.
    map: crate::child::SharedMap,
}

impl Gate {
    fn open(ns: &IpcNamespace) -> Result<Self, ProtocolError> {
        let err = |what: &str| ProtocolError::Ipc {
            what: format!("lockstep gate: {what}"),
            detail: std::io::Error::last_os_error().to_string(),
        };
        let name = std::ffi::CString::new(format!("/{}shoal_gate", ns.prefix)).map_err(|e| {
            ProtocolError::Ipc {
                what: "lockstep gate name".into(),
                detail: e.to_string(),
            }
        })?;
        // SAFETY: plain libc calls on a name we own; the mapping lives as long as `Gate`.
        unsafe {
            let fd = libc::shm_open(
                name.as_ptr(),
                libc::O_RDWR | libc::O_CREAT | libc::O_CLOEXEC,
                0o600,
            );
            if fd < 0 {
                return Err(err("shm_open"));
            }
            let len = 4096;
            let mut st: libc::stat = std::mem::zeroed();
            if libc::fstat(fd, &mut st) != 0 {
                libc::close(fd);
                return Err(err("fstat"));
            }
            // A fresh page is zero-filled; growing it never changes existing words.
            if st.st_size < len && libc::ftruncate(fd, len) != 0 {
                libc::close(fd);
                return Err(err("ftruncate"));
            }
            let map = crate::child::SharedMap::new(fd, len as usize);
            libc::close(fd);
            Ok(Self {
                map: map.map_err(|e| ProtocolError::Ipc {
                    what: "lockstep gate: mmap".into(),
                    detail: e.to_string(),
                })?,
            })
        }
    }

    fn page(&self) -> &GatePage {
        // SAFETY: a page-aligned page mapped in `open` for as long as `self`; a fresh page is
        // zeroed, a valid `GatePage`; only atomics are accessed.
        unsafe { &*self.map.as_ptr().cast::<GatePage>() }
    }

    /// Waits (shared futex) while `word` still holds `seen`, at most `timeout`. True if the
    /// word changed.
    fn wait(word: &AtomicU32, seen: u32, timeout: Duration) -> bool {
        if word.load(Ordering::SeqCst) != seen {
            return true;
        }
        crate::child::futex_wait(word, seen, timeout);
        word.load(Ordering::SeqCst) != seen
    }

    fn wake(word: &AtomicU32, count: i32) {
        crate::child::futex_wake(word, count);
    }

    /// A vehicle published a state.
    fn state_arrived(&self) {
        let g = self.page();
        let c = g.arrived.fetch_add(1, Ordering::SeqCst).wrapping_add(1);
        if c.wrapping_sub(g.base.load(Ordering::SeqCst)) >= g.expected.load(Ordering::SeqCst) {
            Self::wake(&g.arrived, 1);
        }
    }

    /// The coordinator is about to publish a command addressed to `expected` vehicles.
    fn arm(&self, expected: u32) {
        let g = self.page();
        g.expected.store(u32::MAX, Ordering::SeqCst);
        g.base
            .store(g.arrived.load(Ordering::SeqCst), Ordering::SeqCst);
        g.expected.store(expected, Ordering::SeqCst);
    }

    /// The coordinator published a command.
    fn command_published(&self) {
        let g = self.page();
        g.command.fetch_add(1, Ordering::SeqCst);
        Self::wake(&g.command, i32::MAX);
    }
}

/// The ports of one vehicle process.
pub struct VehiclePorts {
    state: Publisher<ipc::Service, VehicleStateMsg, ()>,
    _state_ready: Notifier<ipc::Service>,
    commands: Subscriber<ipc::Service, FleetCommandMsg, ()>,
    _command_ready: Listener<ipc::Service>,
    gate: Gate,
    /// `command` gate word read before the last drain.
    command_seen: Cell<u32>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl VehiclePorts {
    /// Opens the vehicle side for vehicle `vehicle_id` of a fleet of `n` (`reap_dead`: see
    /// [`IpcNamespace::node`]).
    pub fn open(
        ns: &IpcNamespace,
        n: usize,
        vehicle_id: u32,
        reap_dead: bool,
    ) -> Result<Self, ProtocolError> {
        let node = ns.node(&format!("vehicle-{vehicle_id}"), reap_dead)?;
        let s = services(&node, n)?;
        Ok(Self {
            state: s
                .state
                .publisher_builder()
                .create()
                .map_err(ipc("state publisher"))?,
            _state_ready: s
                .state_ready
                .notifier_builder()
                .create()
                .map_err(ipc("state_ready notifier"))?,
            commands: s
                .command
                .subscriber_builder()
                .create()
                .map_err(ipc("command subscriber"))?,
            _command_ready: s
                .command_ready
                .listener_builder()
                .create()
                .map_err(ipc("command_ready listener"))?,
            gate: Gate::open(ns)?,
            command_seen: Cell::new(0),
            _services: s,
            _node: node,
        })
    }

    /// Connects to every peer port now (mapping their data segments), so the first exchange
    /// of a realtime run does not pay for it inside a control period. Call once all processes
    /// are up (after `start`).
    pub fn connect(&self) -> Result<(), ProtocolError> {
        self.state
            .update_connections()
            .map_err(ipc("connecting the state publisher"))?;
        self.commands
            .has_samples()
            .map_err(ipc("connecting the command subscriber"))?;
        Ok(())
    }

    /// Publishes a state; with `wake`, also notifies the coordinator.
    pub fn send_state(&self, msg: &VehicleStateMsg, wake: bool) -> Result<(), ProtocolError> {
        self.state.send_copy(*msg).map_err(ipc("sending state"))?;
        if wake {
            self.gate.state_arrived();
        }
        Ok(())
    }

    /// Drains received fleet commands, calling `f` for each (oldest first).
    pub fn drain_commands(
        &self,
        mut f: impl FnMut(&FleetCommandMsg) -> Result<(), ProtocolError>,
    ) -> Result<(), ProtocolError> {
        self.command_seen
            .set(self.gate.page().command.load(Ordering::SeqCst));
        while let Some(sample) = self.commands.receive().map_err(ipc("receiving command"))? {
            check_command(sample.payload())?;
            f(sample.payload())?;
        }
        Ok(())
    }

    /// Blocks until a command notification arrives or `timeout` passes; true if a
    /// notification arrived (false: timed out or interrupted by a signal).
    pub fn wait_command(&self, timeout: Duration) -> Result<bool, ProtocolError> {
        Ok(Gate::wait(
            &self.gate.page().command,
            self.command_seen.get(),
            timeout,
        ))
    }
}

/// The ports of the coordinator process.
pub struct CoordinatorPorts {
    states: Subscriber<ipc::Service, VehicleStateMsg, ()>,
    _state_ready: Listener<ipc::Service>,
    command: Publisher<ipc::Service, FleetCommandMsg, ()>,
    _command_ready: Notifier<ipc::Service>,
    gate: Gate,
    /// `arrived` gate word read before the last drain.
    arrived_seen: Cell<u32>,
    n: usize,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl CoordinatorPorts {
    /// Opens the coordinator side for a fleet of `n` (`reap_dead`: see
    /// [`IpcNamespace::node`]).
    pub fn open(ns: &IpcNamespace, n: usize, reap_dead: bool) -> Result<Self, ProtocolError> {
        let node = ns.node("coordinator", reap_dead)?;
        let s = services(&node, n)?;
        Ok(Self {
            states: s
                .state
                .subscriber_builder()
                .create()
                .map_err(ipc("state subscriber"))?,
            _state_ready: s
                .state_ready
                .listener_builder()
                .create()
                .map_err(ipc("state_ready listener"))?,
            command: s
                .command
                .publisher_builder()
                .create()
                .map_err(ipc("command publisher"))?,
            _command_ready: s
                .command_ready
                .notifier_builder()
                .create()
                .map_err(ipc("command_ready notifier"))?,
            gate: Gate::open(ns)?,
            arrived_seen: Cell::new(0),
            n,
            _services: s,
            _node: node,
        })
    }

    /// Connects to every peer port now; see [`VehiclePorts::connect`].
    pub fn connect(&self) -> Result<(), ProtocolError> {
        self.states
            .has_samples()
            .map_err(ipc("connecting the state subscriber"))?;
        self.command
            .update_connections()
            .map_err(ipc("connecting the command publisher"))?;
        Ok(())
    }

    /// Drains received states (checked), calling `f` for each.
    pub fn drain_states(&self, mut f: impl FnMut(&VehicleStateMsg)) -> Result<(), ProtocolError> {
        self.arrived_seen
            .set(self.gate.page().arrived.load(Ordering::SeqCst));
        while let Some(sample) = self.states.receive().map_err(ipc("receiving state"))? {
            check_state(sample.payload(), self.n)?;
            f(sample.payload());
        }
        Ok(())
    }

    /// Blocks until a state notification arrives or `timeout` passes; true if a notification
    /// arrived (false: timed out or interrupted by a signal).
    pub fn wait_state(&self, timeout: Duration) -> Result<bool, ProtocolError> {
        Ok(Gate::wait(
            &self.gate.page().arrived,
            self.arrived_seen.get(),
            timeout,
        ))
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
            pid: own_pid(),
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
        if wake {
            self.gate
                .arm(commands.iter().filter(|c| c.is_some()).count() as u32);
        }
        self.command
            .send_copy(msg)
            .map_err(ipc("sending fleet command"))?;
        if wake {
            self.gate.command_published();
        }
        Ok(())
    }
}
