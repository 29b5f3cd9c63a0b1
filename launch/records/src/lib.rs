//! A run's results as files: `summary.json` ([`summary`]: one `Summary`, computed from the CSV
//! files themselves), the merge of the processes' binary rows into `trajectory.csv` and
//! `formation.csv` ([`merge`]), `run.mcap` for Foxglove ([`export`]), and the pages a user
//! opens: `report.html` of a run ([`run_page`]) and of a sweep ([`sweep_page`]), built from
//! [`html`]'s pieces, with events in words ([`event_words`]) and counted ([`fault_counts`]).
#![warn(missing_docs)]

pub mod event_words;
pub mod export;
pub mod fault_counts;
pub mod html;
pub mod merge;
pub mod run_page;
pub mod summary;
pub mod sweep_page;
