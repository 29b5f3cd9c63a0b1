//! The one home of Shoal's inter-process protocol: message types (fixed-size, `#[repr(C)]`,
//! `Copy`, `ZeroCopySend`, explicit `#[type_name]`, a checked protocol version), service names
//! under a per-run prefix, service settings sized for the fleet, and the port bundles each side
//! opens. Services are named by direction: `vehicle_to_coordinator/*`, `coordinator_to_vehicle/*`.
//!
//! The values live on iceoryx2 **blackboards** (shared-memory key-value stores, one writer, many
//! lock-free readers): each vehicle writes its [`VehicleStateMsg`] on its own state board, the
//! coordinator writes every vehicle's [`VehicleCommandMsg`] on one command board keyed by vehicle
//! id. A control loop wants the latest state and the latest command, which is what a board holds;
//! reading one is a copy out of a mapped page, with none of the per-sample bookkeeping of
//! publish-subscribe (queues per connection, loans, returns, and a scan of every publisher's
//! queue on each receive: N^2 per tick for the coordinator's N publishers).
//!
//! Exchange per control tick k (every step, or every `control_period_s / dt_s` steps):
//! 1. each vehicle writes its state at t_k (`seq = k`) and bumps the lockstep gate (a futex
//!    word in a shared page, see `Gate`); only the last expected vehicle's bump wakes the
//!    coordinator;
//! 2. the coordinator, once its boards show the states it needs, writes every vehicle's command
//!    (`seq = k`) and wakes every vehicle with one FUTEX_WAKE.
//!
//! In realtime mode nobody waits for the other side: each process reads the latest value and
//! judges its age by the simulation time it carries.

use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::BlackboardCreateError;
use iceoryx2::service::port_factory::blackboard::PortFactory as BlackboardFactory;
use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// Version of the message layouts below; a peer with another version is refused.
pub const PROTOCOL_VERSION: u32 = 2;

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

/// One vehicle's command for one tick (coordinator -> vehicle i): its entry of the fleet's
/// command board. The coordinator writes every vehicle's entry, then wakes the fleet once.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("ShoalVehicleCommandV2")]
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
}

impl VehicleCommandMsg {
    /// The value of an entry before the coordinator's first write.
    const UNWRITTEN: Self = Self {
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
    };

    /// Bit-for-bit equality (a NaN command equals itself): "nothing new on the board".
    fn same_as(&self, o: &Self) -> bool {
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
    }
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

    /// The value of a state board before the vehicle's first write.
    const UNWRITTEN: Self = Self {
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
    };

    /// Bit-for-bit equality (a NaN state equals itself): "nothing new on the board".
    fn same_as(&self, o: &Self) -> bool {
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
            [m.t_s, m.x_m, m.y_m, m.psi_rad, m.u_mps, m.v_mps, m.r_radps].map(f64::to_bits)
        };
        ints(self) == ints(o) && floats(self) == floats(o)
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

/// Checks a received command's version.
pub fn check_command(msg: &VehicleCommandMsg) -> Result<(), ProtocolError> {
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

/// Service names (relative to the prefix). A board is named by a generation, normally the
/// incarnation of the process that writes it: a blackboard entry has one writer for life, and a
/// killed writer never gives it back, so a restarted process writes a fresh board and announces
/// its generation in the gate page.
pub mod names {
    /// Vehicle `vehicle_id`'s state board of generation `generation`.
    pub fn state(vehicle_id: u32, generation: u32) -> String {
        format!("shoal/vehicle_to_coordinator/state/{vehicle_id}/{generation}")
    }
    /// The fleet's command board of generation `generation`.
    pub fn command(generation: u32) -> String {
        format!("shoal/coordinator_to_vehicle/command/{generation}")
    }
}

/// Blackboard key: the vehicle id on the command board, [`STATE_KEY`] on a state board.
type Key = u32;
/// The one key of a state board.
const STATE_KEY: Key = 0;

type Board = BlackboardFactory<ipc::Service, Key>;

/// Reader and writer limits of a board. A state board is read by the coordinator (and the
/// dead predecessors it may leave behind); the command board by every vehicle and theirs.
/// Every process computes the same limits from the same N, as iceoryx2 requires.
struct Limits {
    readers: usize,
    nodes: usize,
}

impl Limits {
    fn state() -> Self {
        Self {
            readers: SPARE_PORTS,
            nodes: 2 * SPARE_PORTS,
        }
    }

    fn command(n: usize) -> Self {
        Self {
            readers: n + SPARE_PORTS,
            nodes: n + 2 * SPARE_PORTS,
        }
    }
}

/// Attempts at a fresh board name before giving up (see [`WriteBoard::create`]).
const BOARD_GENERATIONS: u32 = 64;

/// A board this process writes, and its entries in the order they were created.
struct WriteBoard<V: Copy + 'static> {
    // Field order is drop order: the entries before their writer, the writer before its service.
    entries: Vec<EntryHandleMut<ipc::Service, Key, V>>,
    _writer: Writer<ipc::Service, Key>,
    _board: Board,
    /// Generation of the board (its name's last part).
    generation: u32,
}

impl<V: Copy + ZeroCopySend + std::fmt::Debug + 'static> WriteBoard<V> {
    /// Creates a board holding `entries` (key, initial value), named `name(g)` for the first
    /// generation g >= `first` not taken (a process started again with an incarnation whose
    /// board a dead process left behind writes the next one), and this process's writer.
    fn create(
        node: &Node<ipc::Service>,
        name: impl Fn(u32) -> String,
        first: u32,
        limits: &Limits,
        entries: &[(Key, V)],
    ) -> Result<Self, ProtocolError> {
        let mut generation = first;
        let (board, name) = loop {
            let full = name(generation);
            let service = ServiceName::new(&full).map_err(ipc(format!("service name {full}")))?;
            let mut creator = node
                .service_builder(&service)
                .blackboard_creator::<Key>()
                .max_readers(limits.readers)
                .max_nodes(limits.nodes);
            for &(key, value) in entries {
                creator = creator.add::<V>(key, value);
            }
            match creator.create() {
                Ok(board) => break (board, full),
                Err(BlackboardCreateError::AlreadyExists)
                    if generation < first.saturating_add(BOARD_GENERATIONS) =>
                {
                    generation += 1;
                }
                Err(e) => return Err(ipc(format!("creating {full}"))(e)),
            }
        };
        let writer = board
            .writer_builder()
            .create()
            .map_err(ipc(format!("writer of {name}")))?;
        let handles = entries
            .iter()
            .map(|(key, _)| {
                writer
                    .entry::<V>(key)
                    .map_err(ipc(format!("entry {key} of {name}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            entries: handles,
            _writer: writer,
            _board: board,
            generation,
        })
    }
}

/// A peer's board as this process reads it: one entry, and the value last handed on.
struct ReadBoard<V: Copy + 'static> {
    /// Generation of the board (its name's last part).
    generation: u32,
    // Field order is drop order: the entry before its reader, the reader before its service.
    entry: EntryHandle<ipc::Service, Key, V>,
    _reader: Reader<ipc::Service, Key>,
    _board: Board,
    last: V,
}

impl<V: Copy + ZeroCopySend + std::fmt::Debug + 'static> ReadBoard<V> {
    fn open(
        node: &Node<ipc::Service>,
        name: &str,
        limits: Limits,
        key: Key,
        generation: u32,
        unwritten: V,
    ) -> Result<Self, ProtocolError> {
        let service = ServiceName::new(name).map_err(ipc(format!("service name {name}")))?;
        let board = node
            .service_builder(&service)
            .blackboard_opener::<Key>()
            .max_readers(limits.readers)
            .max_nodes(limits.nodes)
            .open()
            .map_err(ipc(format!("opening {name}")))?;
        let reader = board
            .reader_builder()
            .create()
            .map_err(ipc(format!("reader of {name}")))?;
        let entry = reader
            .entry::<V>(&key)
            .map_err(ipc(format!("entry {key} of {name}")))?;
        Ok(Self {
            generation,
            entry,
            _reader: reader,
            _board: board,
            last: unwritten,
        })
    }

    /// The entry's value if it changed since the last call (`same`: bit-equality).
    fn fresh(&mut self, same: impl Fn(&V, &V) -> bool) -> Option<V> {
        let v = *self.entry.get();
        if same(&v, &self.last) {
            return None;
        }
        self.last = v;
        Some(v)
    }
}

/// `board` if it is the one `word` (a gate board word: generation + 1, 0 for none) announces,
/// else the announced one, opened now. A board that cannot be opened is reported once per word
/// and left closed (its writer died before it was usable; its successor announces a new one).
fn follow_board<V: Copy + ZeroCopySend + std::fmt::Debug + 'static>(
    board: &mut Option<ReadBoard<V>>,
    failed_word: &Cell<u32>,
    word: u32,
    open: impl FnOnce(u32) -> Result<ReadBoard<V>, ProtocolError>,
) {
    if word == 0 || board.as_ref().is_some_and(|b| b.generation + 1 == word) {
        return;
    }
    match open(word - 1) {
        Ok(b) => *board = Some(b),
        Err(e) => {
            if failed_word.replace(word) != word {
                tracing::warn!(error = %e, "a peer announced a board that cannot be opened");
            }
        }
    }
}

/// The lockstep wake-up gate: one shared page (`/dev/shm/<prefix>shoal_gate`, removed with the
/// run's other segments) holding the futex words and the board announcements. The values travel
/// on iceoryx2 blackboards; the gate says when to look (iceoryx2's event services cost a Unix
/// datagram per wake-up plus a scan of the event bit set) and which board incarnation to read.
/// Vehicles bump `arrived` after writing a state and wake the coordinator only when the count
/// since the last command reaches the number of vehicles that command addressed (one
/// FUTEX_WAKE per tick instead of N); the coordinator bumps `command` after writing the commands
/// and wakes every vehicle with one FUTEX_WAKE. Every wait still has a finite timeout, so a
/// vehicle that never arrives (dead, hung) costs the same liveness checks as before.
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
    /// Child exits the launcher has rung the gate for (wrapping), see [`GateBell`].
    exits: AtomicU32,
    /// Generation + 1 of the command board to read (0: none yet).
    command_board: AtomicU32,
    /// Entry i: generation + 1 of vehicle i + 1's state board (0: none yet).
    state_boards: [AtomicU32; MAX_VEHICLES],
}

/// The gate is one page.
const GATE_BYTES: usize = 4096;
const _: () = assert!(std::mem::size_of::<GatePage>() <= GATE_BYTES);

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
            let len = GATE_BYTES as libc::off_t;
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
    /// word changed; false on a timeout, a signal, or a ring of the [`GateBell`] (also one that
    /// rang while this process was not waiting: `exits_seen` is the count it last acted on).
    fn wait(&self, word: &AtomicU32, seen: u32, exits_seen: &Cell<u32>, timeout: Duration) -> bool {
        if word.load(Ordering::SeqCst) != seen {
            return true;
        }
        let exits = self.page().exits.load(Ordering::SeqCst);
        if exits != exits_seen.get() {
            exits_seen.set(exits);
            return false;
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

/// The launcher's hold on a run's gate: [`GateBell::ring`] when a child exits wakes every
/// process waiting at the gate to check its peers' liveness at once (a pidfd poll), so a death
/// is noticed within a wake-up instead of an idle timeout (`child::idle_timeout`, kept long
/// because short timeouts cost a timer reprogramming per wait).
pub struct GateBell {
    gate: Gate,
}

// SAFETY: the gate is a shared mapping owned by `GateBell` for its whole life, and only its
// atomics are ever accessed (from any thread, as from any process).
unsafe impl Send for GateBell {}
// SAFETY: as above: shared access goes through atomics only.
unsafe impl Sync for GateBell {}

impl GateBell {
    /// Maps (creating if needed) the gate of the namespace.
    pub fn open(ns: &IpcNamespace) -> Result<Self, ProtocolError> {
        Ok(Self {
            gate: Gate::open(ns)?,
        })
    }

    /// A child exited: count it and wake every waiter (they see no news, and check liveness).
    pub fn ring(&self) {
        let g = self.gate.page();
        g.exits.fetch_add(1, Ordering::SeqCst);
        Gate::wake(&g.arrived, i32::MAX);
        Gate::wake(&g.command, i32::MAX);
    }
}

/// The ports of one vehicle process.
pub struct VehiclePorts {
    vehicle_id: u32,
    /// This vehicle's state board (one entry).
    state: WriteBoard<VehicleStateMsg>,
    /// The command board of the coordinator the gate announces (none before it is up).
    command: RefCell<Option<ReadBoard<VehicleCommandMsg>>>,
    /// Gate word of a command board that could not be opened.
    command_failed: Cell<u32>,
    gate: Gate,
    /// `command` gate word read before the last drain.
    command_seen: Cell<u32>,
    /// Gate bell rings acted on.
    exits_seen: Cell<u32>,
    n: usize,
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
        let gate = Gate::open(ns)?;
        gate.page().state_boards[vehicle_id as usize - 1]
            .store(state.generation + 1, Ordering::SeqCst);
        let exits_seen = gate.page().exits.load(Ordering::SeqCst);
        Ok(Self {
            vehicle_id,
            state,
            command: RefCell::new(None),
            command_failed: Cell::new(0),
            gate,
            command_seen: Cell::new(0),
            exits_seen: Cell::new(exits_seen),
            n,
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
    /// call (a board holds the latest command only).
    pub fn drain_commands(
        &self,
        mut f: impl FnMut(&VehicleCommandMsg) -> Result<(), ProtocolError>,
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
            check_command(&m)?;
            f(&m)?;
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
    node: Node<ipc::Service>,
}

impl CoordinatorPorts {
    /// Opens the coordinator side (incarnation `incarnation`) for a fleet of `n`: creates the
    /// command board and announces it. A restarted process reaps its dead predecessor's
    /// resources (see [`IpcNamespace::node`]).
    pub fn open(ns: &IpcNamespace, n: usize, incarnation: u32) -> Result<Self, ProtocolError> {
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
        let gate = Gate::open(ns)?;
        gate.page()
            .command_board
            .store(commands.generation + 1, Ordering::SeqCst);
        let exits_seen = gate.page().exits.load(Ordering::SeqCst);
        Ok(Self {
            commands,
            states: RefCell::new((0..n).map(|_| None).collect()),
            states_failed: (0..n).map(|_| Cell::new(0)).collect(),
            gate,
            arrived_seen: Cell::new(0),
            exits_seen: Cell::new(exits_seen),
            n,
            node,
        })
    }

    /// Opens every state board the gate announces that is not open yet (a new vehicle
    /// incarnation announces a new board).
    fn follow_vehicles(&self) {
        let mut states = self.states.borrow_mut();
        for (i, board) in states.iter_mut().enumerate() {
            let word = self.gate.page().state_boards[i].load(Ordering::SeqCst);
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

    /// Calls `f` with every vehicle's state that changed since the last call (checked); a
    /// board holds each vehicle's latest state only.
    pub fn drain_states(&self, mut f: impl FnMut(&VehicleStateMsg)) -> Result<(), ProtocolError> {
        self.arrived_seen
            .set(self.gate.page().arrived.load(Ordering::SeqCst));
        self.follow_vehicles();
        for board in self.states.borrow_mut().iter_mut().flatten() {
            if let Some(m) = board.fresh(VehicleStateMsg::same_as) {
                check_state(&m, self.n)?;
                f(&m);
            }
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

    /// Writes every vehicle's command for tick `seq` without waking anyone; with `arm`, first
    /// arms the gate for the states these commands ask for (a lockstep tick: follow with
    /// [`Self::publish_commands`]). `commands[i]` is vehicle i + 1's command, `None` if it is
    /// excluded from the formation. `flags` are `COMMAND_FLAG_*` bits.
    pub fn write_commands(
        &self,
        seq: u64,
        t_s: f64,
        incarnation: u32,
        commands: &[Option<nalgebra::Vector2<f64>>],
        flags: u32,
        arm: bool,
    ) -> Result<(), ProtocolError> {
        if arm {
            self.gate
                .arm(commands.iter().filter(|c| c.is_some()).count() as u32);
        }
        for (i, (entry, u)) in self.commands.entries.iter().zip(commands).enumerate() {
            let (u1_mps2, u2_mps2) = u.map_or((0.0, 0.0), |u| (u.x, u.y));
            entry.update_with_copy(VehicleCommandMsg {
                protocol_version: PROTOCOL_VERSION,
                vehicle_id: i as u32 + 1,
                seq,
                t_s,
                incarnation,
                pid: own_pid(),
                flags,
                active: u32::from(u.is_some()),
                u1_mps2,
                u2_mps2,
            });
        }
        Ok(())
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
        c.write_commands(seq, t_s, incarnation, commands, 0, true)?;
        c.publish_commands();
        Ok(())
    }
    use nalgebra::Vector2;
    use std::sync::atomic::AtomicUsize;

    /// A namespace of its own for one test, removed (root and `/dev/shm` segments) on drop.
    struct TestNs(IpcNamespace);

    impl TestNs {
        fn new() -> Self {
            static COUNTER: AtomicUsize = AtomicUsize::new(0);
            let prefix = format!(
                "shoaltest{}x{}_",
                std::process::id(),
                COUNTER.fetch_add(1, Ordering::Relaxed)
            );
            let root = format!("/dev/shm/{prefix}root/");
            std::fs::create_dir_all(&root).unwrap();
            Self(IpcNamespace { prefix, root })
        }
    }

    impl Drop for TestNs {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0.root);
            for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.0.prefix) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }

    fn state(id: u32, seq: u64, incarnation: u32) -> VehicleStateMsg {
        let s = crate::model::VehicleState {
            x_m: f64::from(id),
            y_m: seq as f64,
            ..Default::default()
        };
        VehicleStateMsg::new(id, seq, seq as f64 * 0.01, incarnation, &s)
    }

    fn drain_commands(v: &VehiclePorts) -> Vec<VehicleCommandMsg> {
        let mut got = Vec::new();
        v.drain_commands(|m| {
            got.push(*m);
            Ok(())
        })
        .unwrap();
        got
    }

    fn drain_states(c: &CoordinatorPorts) -> Vec<VehicleStateMsg> {
        let mut got = Vec::new();
        c.drain_states(|m| got.push(*m)).unwrap();
        got
    }

    #[test]
    fn each_vehicle_reads_its_own_command_once_per_write() {
        let ns = TestNs::new();
        let c = CoordinatorPorts::open(&ns.0, 2, 0).unwrap();
        let v1 = VehiclePorts::open(&ns.0, 2, 1, 0).unwrap();
        let v2 = VehiclePorts::open(&ns.0, 2, 2, 0).unwrap();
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
        let c = CoordinatorPorts::open(&ns.0, 3, 0).unwrap();
        let vs: Vec<_> = (1..=3)
            .map(|id| VehiclePorts::open(&ns.0, 3, id, 0).unwrap())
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
        let c = CoordinatorPorts::open(&ns.0, 1, 0).unwrap();
        let dead = VehiclePorts::open(&ns.0, 1, 1, 0).unwrap();
        dead.send_state(&state(1, 3, 0), true).unwrap();
        assert_eq!(drain_states(&c)[0].seq, 3);
        // A killed process never releases its board entry: leak it as one would be.
        std::mem::forget(dead);
        // Started again with the same incarnation, it cannot have that board back...
        let again = VehiclePorts::open(&ns.0, 1, 1, 0).unwrap();
        again.send_state(&state(1, 4, 0), true).unwrap();
        // ...and the coordinator follows the gate's announcement to the next generation.
        let got = drain_states(&c);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].seq, 4);
    }

    #[test]
    fn vehicles_follow_a_restarted_coordinator_to_its_board() {
        let ns = TestNs::new();
        let first = CoordinatorPorts::open(&ns.0, 1, 0).unwrap();
        let v = VehiclePorts::open(&ns.0, 1, 1, 0).unwrap();
        send(&first, 1, 0.01, 0, &[Some(Vector2::new(1.0, 0.0))]).unwrap();
        assert_eq!(drain_commands(&v)[0].incarnation, 0);
        std::mem::forget(first);
        let second = CoordinatorPorts::open(&ns.0, 1, 1).unwrap();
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
        let c = CoordinatorPorts::open(&ns.0, 1, 0).unwrap();
        let bell = GateBell::open(&ns.0).unwrap();
        let long = Duration::from_secs(30);
        c.drain_states(|_| {}).unwrap();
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
        let v = VehiclePorts::open(&ns.0, 1, 1, 0).unwrap();
        send(&c, 0, 0.0, 0, &[Some(Vector2::zeros())]).unwrap();
        v.send_state(&state(1, 0, 0), true).unwrap();
        assert!(c.wait_state(long).unwrap());
    }
}
