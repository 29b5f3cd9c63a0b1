//! What the protocol's unit tests share: a namespace of a test's own, and bounds no test
//! message comes near.

use super::IpcNamespace;
use shoal_core::bounds::StateBounds;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Bounds no test message comes near.
pub(crate) const WIDE: StateBounds = StateBounds {
    position_m: 1e6,
    heading_rad: 1e6,
    speed_mps: 1e3,
    yaw_rate_radps: 1e3,
    time_s: 1e6,
    command_mps2: 1e6,
};

/// A namespace of its own for one test, removed (root and `/dev/shm` segments) on drop.
pub(crate) struct TestNs(pub(crate) IpcNamespace);

impl TestNs {
    pub(crate) fn new() -> Self {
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
