//! Without the `zenoh` feature: a run across hosts and `shoal join` are refused in one line,
//! saying how to build Zenoh in.

use crate::handshake::{without_zenoh, JoinOptions, RemoteOptions, RunInfo};

/// Without Zenoh: a run across hosts is refused in one line, saying how to build it in.
pub struct CoordinatorHost;

impl CoordinatorHost {
    /// Refuses: this build has no Zenoh.
    pub fn start(
        _: &RemoteOptions,
        _: &shoal_core::scenario::Scenario,
        _: &shoal_ipc::protocol::IpcNamespace,
        _: &RunInfo,
    ) -> anyhow::Result<Self> {
        Err(without_zenoh("--zenoh-listen").into())
    }
    /// Never reached (see `start`).
    pub fn wait_joined(&self, _: &std::path::Path) -> anyhow::Result<()> {
        Ok(())
    }
    /// Never reached (see `start`).
    pub fn start_fleet(&self, _: u64) -> anyhow::Result<()> {
        Ok(())
    }
    /// Never reached (see `start`).
    pub fn close(self) {}
    /// Never reached (see `start`).
    pub fn stop_relay(&mut self) {}
    /// Never reached (see `start`).
    pub fn collect(
        &mut self,
        _: &std::path::Path,
        _: u64,
    ) -> anyhow::Result<Vec<shoal_core::event::Event>> {
        Ok(Vec::new())
    }
}

/// Without Zenoh: `shoal join` is refused in one line, saying how to build it in.
pub fn join(_: &JoinOptions) -> anyhow::Result<()> {
    Err(without_zenoh("shoal join").into())
}
