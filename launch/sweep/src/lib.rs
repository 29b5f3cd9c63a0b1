//! `shoal sweep`: a base scenario run over a grid (or a Monte Carlo draw) of any of its fields
//! and over seeds, in-process on every core, keeping only each run's figures
//! ([`shoal_core::metrics::RunMetrics`]: no rows written) in one `sweep.csv`; `--shard K/M`
//! to split a sweep over machines and `shoal sweep merge` to join the shards into the file the
//! whole sweep would have written.
//!
//! A sweep file:
//! ```toml
//! base = "../scenarios/hexagon.toml"   # relative to the sweep file
//! seeds = 20                           # seeds 0..20 for each point (default 1)
//! samples = 50                         # Monte Carlo draws, with `uniform` parameters
//! [[parameters]]
//! field = "current.speed_mps"          # a dotted path into the scenario (`vehicles[2].x_m`)
//! values = [0.0, 0.1, 0.2]             # a grid ...
//! [[parameters]]
//! field = "control.center_ki_per_s3"
//! uniform = [0.0, 0.1]                 # ... or a uniform draw per sample
//! ```

#![warn(missing_docs)]

pub mod selection;
pub mod sweep_csv;
pub mod sweep_file;
pub mod sweep_run;
