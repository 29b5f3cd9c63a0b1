//! Exports of a results directory into the formats of other tools: [`mcap`] writes
//! `run.mcap` for Foxglove (its messages: [`messages`]; their schemas: [`schemas`]). `shoal run` writes it after
//! every run; `shoal export DIR --mcap` writes it again for an existing directory.

pub mod mcap;
pub mod messages;
pub mod schemas;

pub use self::mcap::{write_run_mcap, McapStats};
