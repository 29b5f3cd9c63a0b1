//! [`ProtocolError`]: why the protocol could not be set up or a message was refused.

use super::version::{MAX_VEHICLES, PROTOCOL_VERSION};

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
    /// A message carries a value no vehicle of the scenario could have, or is addressed to
    /// another than the entry it sits in.
    #[error("{peer} sent {detail}")]
    Invalid {
        /// Who sent it.
        peer: String,
        /// What is wrong with it.
        detail: String,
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
pub(crate) fn ipc<E: std::fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> ProtocolError {
    move |e| ProtocolError::Ipc {
        what: what.into(),
        detail: format!("{e:?}{}", shm_full_hint(SHM_DIR)),
    }
}

/// Where iceoryx2's segments and Shoal's run roots live.
pub const SHM_DIR: &str = "/dev/shm";

/// Below this much free space a failed iceoryx2 call is blamed on a full `/dev/shm`: one
/// vehicle's ports take a few hundred KiB.
const SHM_LOW_BYTES: u64 = 1 << 20;

/// `"; <dir> is full: ..."` when the file system of `dir` has (almost) no room left, else
/// empty: iceoryx2 reports a full tmpfs as an opaque "could not be created".
pub fn shm_full_hint(dir: &str) -> String {
    match rustix::fs::statvfs(dir) {
        Ok(st) => {
            let free = st.f_bavail.saturating_mul(st.f_frsize);
            let size = st.f_blocks.saturating_mul(st.f_frsize);
            if free < SHM_LOW_BYTES {
                format!(
                    "; {dir} is full ({} KiB free of {} KiB): free space there (`shoal clean`) or enlarge it",
                    free / 1024,
                    size / 1024
                )
            } else {
                String::new()
            }
        }
        Err(_) => String::new(),
    }
}
