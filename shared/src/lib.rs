//! Shoal's pure core: the vehicle model (eq. 1-3), its integrator, the Jacobi transform
//! (eq. 18-20, 53), the formation controllers (eq. 43-44), the orientation loop (eq. 45-52),
//! trajectories, scenario configuration, row formatting and the wire protocol.
//!
//! Physics and control are pure functions over explicit state, parameters and `dt`: no clocks,
//! no processes. The `protocol` module is the one home of the inter-process message types and
//! service names, shared by the vehicle, coordinator and launcher binaries.
#![warn(missing_docs)]

pub mod child;
pub mod faults;
pub mod formation;
pub mod integrator;
pub mod jacobi;
pub mod logging;
pub mod model;
pub mod orientation;
pub mod protocol;
pub mod record;
pub mod scenario;
pub mod sim;
pub mod trajectory;
pub mod vehicle;
