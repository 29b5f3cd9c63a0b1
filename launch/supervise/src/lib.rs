//! Running a scenario as N vehicle processes plus a coordinator: the [`fleet::Fleet`] of
//! children, which starts, watches, stops and reaps them; the [`plan::Plan`] of faults and
//! restarts it carries out; the run's [`event_log::EventLog`]; and where the processes go:
//! `--pin auto`'s measurement ([`probe`]) of the futex floor ([`floor`], started and timed by
//! [`floor_run`]), and pinning a running process ([`affinity`]).
#![warn(missing_docs)]

pub mod affinity;
pub mod event_log;
pub mod fleet;
pub mod floor;
pub mod floor_run;
pub mod plan;
pub mod probe;
