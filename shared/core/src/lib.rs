//! Shoal's pure core: the vehicle model (eq. 1-3), its integrator, the Jacobi transform
//! (eq. 18-20, 53), the formation controllers (eq. 43-44) and the interface any formation law
//! implements (`law`), the orientation loop (eq. 45-52),
//! trajectories, the in-process closed loop, scenario configuration, fault specifications and
//! the record formats (`trajectory.csv`, `formation.csv`, their binary records, `events.jsonl`).
//!
//! Physics and control are pure functions over explicit state, parameters and `dt`: no
//! transport, no clock, no process, no `unsafe` (byte views of the records go through
//! `bytemuck`). The inter-process layer is the `shoal-ipc` crate, built on this one.
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod barrier;
pub mod bounds;
pub mod current;
pub mod event;
pub mod exchange;
pub mod faults;
pub mod formation;
pub mod integrator;
pub mod jacobi;
pub mod law;
pub mod link;
pub mod metrics;
pub mod model;
pub mod onboard;
pub mod orientation;
pub mod record;
pub mod rejoin;
pub mod safety;
pub mod scenario;
pub mod sensing;
pub mod sim;
pub mod trajectory;
pub mod vehicle;
