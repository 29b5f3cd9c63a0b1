//! Shoal's inter-process layer, built on `shoal-core`: the iceoryx2 protocol between the
//! vehicle and coordinator processes ([`protocol`]), the launcher's control channel with its
//! children and their arguments ([`control`], [`stats`]), the row files each process logs into
//! ([`rowfile`]), what a fleet needs of the machine ([`capacity`]), and the operating-system pieces under them: shared mappings ([`shm`]),
//! futexes ([`futex`]), pidfds ([`pidfd`]), processes ([`process`]), clocks ([`clock`]), scheduling ([`sched`]), a child's tie to its launcher ([`parent`]), the heap ([`memory`]),
//! latency percentiles ([`percentiles`]) and logging set-up ([`logging`]).
//!
//! System calls go through `rustix`; the few it does not cover (SCHED_FIFO) through `libc`,
//! each with its reason.
#![warn(missing_docs)]

pub mod capacity;
pub mod clock;
pub mod control;
pub mod futex;
pub mod logging;
pub mod memory;
pub mod parent;
pub mod percentiles;
pub mod pidfd;
pub mod process;
pub mod protocol;
pub mod rowfile;
pub mod sched;
pub mod shm;
pub mod stats;
