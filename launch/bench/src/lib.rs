//! `shoal bench`: lockstep and realtime benchmarks of Shoal's exchange against baselines,
//! measured side by side in one run (issue "Latency and timing benchmarks").
//!
//! Lockstep, for each N: Shoal's real iceoryx2 path (`shoal run --mode lockstep`), a
//! Unix-domain-socket baseline of the same exchange (`uds`), the futex floor (`floor`) pinned
//! to one CPU and unpinned, and in-process (`sim::run_in_process`, no IPC). The N = 1 cases are
//! the 1:1 round trip. Realtime: wake-up lateness (jitter) and missed deadlines of
//! `shoal run --mode realtime` at 100 Hz and 1 kHz, beside the timer floor (`timer`: the same
//! schedules with no work and no IPC). Results: `bench.json`, `bench.md` and CDF
//! plots in `--out` (`report`).
//!
//! The baselines' processes are the running executable started as `shoal-bench-child` (the
//! futex floor's as `shoal-floor`, `shoal_supervise::floor`); every process is killed and
//! reaped on every path (`shoal_base::children::ChildSet`).
//!
//! The pieces: [`mod@bench`] (the run as a whole and the baselines' processes), [`options`]
//! (what the bench and each baseline process are asked), `plan` (which
//! cases run, with how many steps), `runners` (running a plan round after round, and one case
//! of each kind), `records` (what a case records and the derivations between records:
//! pooling, median round, slow loop, round trip), `progress` (stderr), `report` (the
//! outputs); the transports: `iox` (Shoal's real path, through `shoal run`), `uds`, `timer`;
//! `scaling` (the lines of the figure of vehicle-steps/s against N); `export_case` (the MCAP
//! export case: `run.mcap` of the 300 s triangle, timed and sized); `sweep_case` (the sweep case: a 100-run hexagon sweep on one thread and on every CPU
//! against the in-process run alone); `hosts_case` (the fleet across two hosts and the Zenoh round trip beside it); and `procs`
//! (the command that runs this executable again as `shoal run`).

#![warn(missing_docs)]

pub mod bench;
mod case_progress;
mod export_case;
mod hosts_case;
mod iox;
pub mod options;
mod plan;
mod records;
mod report;
mod runners;
mod scaling;
mod sweep_case;
mod timer;
mod uds;
