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
//!
//! The modules follow the protocol's seams: [`version`] (the layouts' version and the largest
//! fleet), [`messages`] (the wire types and their checks), [`names`] (the run's namespace, service names and the limits every process
//! derives from N), `board` (blackboards written and read, following a restarted peer to its
//! new board), [`gate`] (the futex page of the lockstep wake-ups and the launcher's bell) and
//! [`ports`] (what a vehicle and the coordinator open, named by direction) and [`relay`] (what
//! a host bridge opens to stand in for the peers on other hosts).

mod board;
pub mod error;
pub mod gate;
pub mod messages;
pub mod names;
pub mod ports;
pub mod relay;
#[cfg(test)]
mod testing;
pub mod version;

pub use error::ProtocolError;
pub use gate::GateBell;
pub use messages::*;
pub use names::IpcNamespace;
pub use ports::{CoordinatorPorts, VehiclePorts};
