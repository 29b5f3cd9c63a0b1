//! The ground floor of Shoal's launcher, which every crate above it stands on: what a user's
//! input error is and which exit code each failure gets ([`error`]), the named choices a user
//! picks from ([`choice`], [`mode`], [`placement`]'s `Pin`), results directories whose files
//! appear only when complete ([`output`]), per-run iceoryx2 namespaces ([`namespace`]), child
//! processes ([`children`]), the launcher's signal count ([`signals`]), the programs of the one
//! `shoal` executable ([`programs`]) and two hosts on one machine for tests and benchmarks
//! ([`hosts`]).
#![warn(missing_docs)]

pub mod children;
pub mod choice;
pub mod error;
pub mod hosts;
pub mod mode;
pub mod namespace;
pub mod output;
pub mod placement;
pub mod programs;
pub mod signals;
pub mod text;
