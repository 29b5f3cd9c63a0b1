//! Running one scenario: its typed options ([`options`]), checked against the scenario and
//! executed end to end ([`run`]): in this process ([`in_process`]) or as N vehicle processes
//! plus a coordinator ([`multi`], each started as [`child_specs`] says), with its progress on
//! a terminal ([`progress`]) and its results finished ([`finish`]). Also what a scenario cannot
//! do in a mode ([`check`]), the formation laws it flies ([`laws`]), the results of a run whose launcher died ([`recover`]) and the
//! exact re-run of a realtime run from its record ([`replay`]).
#![warn(missing_docs)]

pub mod check;
pub mod checked;
pub mod child_specs;
pub mod finish;
pub mod in_process;
pub mod laws;
pub mod multi;
pub mod options;
pub mod progress;
pub mod recover;
pub mod replay;
pub mod run;
pub mod vehicle_model;
