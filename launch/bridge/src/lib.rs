//! A fleet spread over hosts: a bridge per host relays the run's local iceoryx2 boards to Zenoh
//! key expressions (one per vehicle and direction, under a per-run prefix) and back, standing in
//! on each host for the peers that run elsewhere (`shoal_ipc::protocol::relay`), so the
//! coordinator and the vehicles stay exactly the programs they are.
//!
//! - `shoal run SCENARIO --zenoh-listen ENDPOINT --remote IDS` (the coordinator's host) listens
//!   on ENDPOINT only, answers joins, waits (with a deadline) until every remote vehicle is
//!   connected on its host, starts the fleet on both hosts, and at the end fetches the remote
//!   vehicles' rows and events into its own results.
//! - `shoal join SCENARIO --zenoh-connect ENDPOINT --vehicles IDS --run-id ID` (any other host)
//!   asks to join run ID with a hash of its scenario (refused, in one line, when the run id,
//!   the scenario or the vehicles differ), runs its vehicles, and keeps their rows in its own
//!   results directory too.
//!
//! What is here without the `zenoh` feature: the options and the join handshake's types and
//! checks ([`handshake`]) and the reading of the other host's clock ([`clock`]; pure,
//! tested), and the refusal of a run across hosts in one line; with it, `link` (sessions, key
//! expressions), `relay` (what the bridge writes from Zenoh's callbacks, and the threads that
//! read the boards), `host` (the coordinator's side) and `join` (the joining side).

#![warn(missing_docs)]

pub mod clock;
pub mod handshake;
#[cfg(feature = "zenoh")]
mod host;
#[cfg(feature = "zenoh")]
mod join;
#[cfg(feature = "zenoh")]
mod link;
pub mod ping_pong;
#[cfg(feature = "zenoh")]
mod relay;
#[cfg(not(feature = "zenoh"))]
mod unbuilt;

#[cfg(feature = "zenoh")]
pub use host::CoordinatorHost;
#[cfg(feature = "zenoh")]
pub use join::join;
#[cfg(feature = "zenoh")]
pub use link::open as open_session;
#[cfg(not(feature = "zenoh"))]
pub use unbuilt::{join, CoordinatorHost};
