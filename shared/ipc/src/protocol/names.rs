//! Where a run's iceoryx2 resources live ([`IpcNamespace`]), the service names under it, and
//! the limits (readers, nodes) every process derives from the same N, as iceoryx2 requires.

use super::error::{ipc, ProtocolError};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::blackboard::PortFactory as BlackboardFactory;

/// Spare port slots per service beyond the fleet: restarted processes whose dead ports are not
/// yet cleaned, and observers.
const SPARE_PORTS: usize = 4;

/// Where a run's iceoryx2 resources live: a per-run prefix (namespacing every node, service and
/// `/dev/shm` segment) and a per-run root directory (node files, listener sockets).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcNamespace {
    /// Prefix, e.g. `shl1234x0_` (launcher pid 1234, its run 0).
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
        self.node_of(name, reap_dead)
    }

    /// [`Self::node`] of any service type (a host bridge's are `ipc_threadsafe::Service`).
    pub(crate) fn node_of<S: iceoryx2::service::Service>(
        &self,
        name: &str,
        reap_dead: bool,
    ) -> Result<Node<S>, ProtocolError> {
        let mut cfg = self.config()?;
        cfg.global.node.cleanup_dead_nodes_on_creation = reap_dead;
        cfg.global.node.cleanup_dead_nodes_on_destruction = false;
        cfg.global.service.cleanup_dead_nodes_on_open = reap_dead;
        NodeBuilder::new()
            .name(&NodeName::new(name).map_err(ipc("node name"))?)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(ipc(format!("creating node {name}")))
    }
}

// Service names (relative to the prefix). A board is named by a generation, normally the
// incarnation of the process that writes it: a blackboard entry has one writer for life, and a
// killed writer never gives it back, so a restarted process writes a fresh board and announces
// its generation in the gate page.

/// Vehicle `vehicle_id`'s state board of generation `generation`.
pub fn state(vehicle_id: u32, generation: u32) -> String {
    format!("shoal/vehicle_to_coordinator/state/{vehicle_id}/{generation}")
}

/// The fleet's command board of generation `generation`.
pub fn command(generation: u32) -> String {
    format!("shoal/coordinator_to_vehicle/command/{generation}")
}

/// The fleet's medium board of generation `generation` (the command board's).
pub fn medium(generation: u32) -> String {
    format!("shoal/coordinator_to_vehicle/medium/{generation}")
}

/// Blackboard key: the vehicle id on the command board, [`STATE_KEY`] on a state board.
pub(crate) type Key = u32;
/// The one key of a state board.
pub(crate) const STATE_KEY: Key = 0;

pub(crate) type Board<S = ipc::Service> = BlackboardFactory<S, Key>;

/// Reader and writer limits of a board. A state board is read by the coordinator (and the
/// dead predecessors it may leave behind); the command board by every vehicle and theirs.
/// Every process computes the same limits from the same N, as iceoryx2 requires.
pub(crate) struct Limits {
    pub(crate) readers: usize,
    pub(crate) nodes: usize,
}

impl Limits {
    pub(crate) fn state() -> Self {
        Self {
            readers: SPARE_PORTS,
            nodes: 2 * SPARE_PORTS,
        }
    }

    pub(crate) fn command(n: usize) -> Self {
        Self {
            readers: n + SPARE_PORTS,
            nodes: n + 2 * SPARE_PORTS,
        }
    }
}
