//! Shoal as a library: what the `shoal` command, the tests and other front ends call.
//!
//! Load a [`Scenario`] (or build one from TOML text), then [`run`] it with [`RunOptions`]: in
//! this process, or as one OS process per vehicle plus a coordinator, tick by tick
//! ([`Mode::Lockstep`], byte-identical to in-process) or each on its own clock
//! ([`Mode::Realtime`]). A run writes its results directory (`trajectory.csv`,
//! `formation.csv`, `summary.json`, `events.jsonl`, `run.mcap`, plots, `report.html`) and
//! returns its [`Summary`]. [`sweep`] runs a scenario over a grid of its fields and seeds;
//! [`replay`] re-runs a realtime run exactly from its record; [`check`] says what a scenario
//! asks for, or why it cannot run in a mode; [`model`] says what a vehicle model does on its
//! own (can it run straight, what thrust, how it turns). A scenario's formation law is chosen
//! by name (`[control] law`) among [`laws`]: the paper's and those of their own crates
//! ([`FormationLaw`] is the interface).
//!
//! ```
//! # fn main() -> Result<(), shoal::Error> {
//! let dir = tempfile::tempdir().map_err(|e| shoal::Error::Failed(e.to_string()))?;
//! let scenario = shoal::Scenario::load(std::path::Path::new(concat!(
//!     env!("CARGO_MANIFEST_DIR"),
//!     "/../../scenarios/triangle.toml"
//! )))?;
//! let mut opts = shoal::RunOptions::new(dir.path().join("triangle"));
//! opts.mode = shoal::Mode::InProcess;
//! opts.quiet = true;
//! opts.plots = false;
//! let outcome = shoal::run(&scenario, &opts)?;
//! assert_eq!(outcome.summary.status, shoal::Status::Ok);
//! // The paper's first simulation: the triangle forms to within a millimetre.
//! assert!(outcome.summary.formation_result.final_shape_error_m < 1e-3);
//! assert!(outcome.out.join("trajectory.csv").is_file());
//! # Ok(())
//! # }
//! ```
//!
//! Every failure is an [`Error`]: the input refused ([`Error::Input`], one line naming where
//! it came from), an interruption, or a run that failed after it started (its results
//! directory keeps what it logged until then).
#![warn(missing_docs)]

use std::path::{Path, PathBuf};

pub use shoal_base::choice::Choice;
pub use shoal_base::mode::{LogFormat, Mode};
pub use shoal_base::placement::Pin;
pub use shoal_base::programs::{Program, Programs};
pub use shoal_core::faults::{Fault, Target};
pub use shoal_core::law::{FormationLaw, Knowledge, LawEntry, LawError, Laws, Orders};
pub use shoal_core::model::report::{Eigenvalue, ModelReport, Turn};
pub use shoal_core::model::VehicleParams;
pub use shoal_core::scenario::{Scenario, ScenarioError};
pub use shoal_records::summary::{Status, Summary};
pub use shoal_run::finish::RunOutcome;
pub use shoal_run::laws::laws;
pub use shoal_run::options::{parse_misbehave, Misbehaving, RunOptions};
pub use shoal_run::replay::ReplayOutcome;
pub use shoal_run::vehicle_model::{
    describe as describe_models, to_json as models_json, ModelEntry,
};
pub use shoal_supervise::plan::{Restart, RestartPolicy};
pub use shoal_sweep::selection::{KeepRuns, Shard};
pub use shoal_sweep::sweep_run::{SweepOptions, SweepOutcome};

/// Why a call failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The input was refused (a scenario, an option, a results directory): the message says
    /// which and why, in one line. `shoal` exits with code 2.
    #[error("{0}")]
    Input(String),
    /// SIGINT or SIGTERM stopped it (exit code 130); what was logged until then is kept.
    #[error("interrupted")]
    Interrupted,
    /// It failed (exit code 1); a run that had started keeps what it logged.
    #[error("{0}")]
    Failed(String),
}

impl Error {
    /// The exit code `shoal` gives this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Input(_) => 2,
            Error::Interrupted => 130,
            Error::Failed(_) => 1,
        }
    }
}

impl From<anyhow::Error> for Error {
    fn from(e: anyhow::Error) -> Self {
        // The whole chain, on one line: what failed and, after each colon, why.
        let message = format!("{e:#}").replace('\n', " ");
        match shoal_base::error::exit_code_for(&e) {
            2 => Error::Input(message),
            130 => Error::Interrupted,
            _ => Error::Failed(message),
        }
    }
}

impl From<ScenarioError> for Error {
    fn from(e: ScenarioError) -> Self {
        Error::Input(e.to_string())
    }
}

/// Runs `scenario` as `opts` says and writes its results directory; see the crate's example.
pub fn run(scenario: &Scenario, opts: &RunOptions) -> Result<RunOutcome, Error> {
    Ok(shoal_run::run::run(scenario, opts)?)
}

/// Runs the sweep file `file` (a base scenario, the swept fields, the seeds) as `opts` says.
pub fn sweep(file: &Path, opts: &SweepOptions) -> Result<SweepOutcome, Error> {
    Ok(shoal_sweep::sweep_run::sweep(file, opts)?)
}

/// Joins the `sweep.csv` of shard directories into `out`, identical to the whole sweep's.
pub fn merge_sweeps(shards: &[PathBuf], out: &Path) -> Result<(), Error> {
    Ok(shoal_sweep::sweep_csv::merge(shards, out)?)
}

/// Replays the realtime run in `dir` exactly, from its record, into `out` (its files replaced
/// with `force`), and checks the result against the run's, byte for byte.
pub fn replay(dir: &Path, out: &Path, force: bool) -> Result<ReplayOutcome, Error> {
    Ok(shoal_run::replay::replay(dir, out, force)?)
}

/// Turns the parts left by a run whose launcher died into its results.
pub fn recover(dir: &Path) -> Result<RunOutcome, Error> {
    Ok(shoal_run::recover::recover(dir)?)
}

/// Loads the scenario at `path` and says what formation it asks for (slots, distances), after
/// refusing what a run in `mode` would refuse.
pub fn check(path: &Path, mode: Mode) -> Result<String, Error> {
    let sc = Scenario::load(path)?;
    shoal_run::check::refuse_for_mode(&sc, mode, &sc.faults)
        .map_err(|e| Error::Input(e.to_string()))?;
    Ok(shoal_run::check::describe(&sc))
}

/// What a vehicle model does on its own (`shoal model`): for a preset's name (`odin`,
/// `remus100`) or each distinct model of a scenario file's fleet, its eigenvalues running
/// straight at `cruise_mps`, the thrust for 1, 1.5 and 2 m/s and its steady turns under pure
/// yaw moments ([`ModelReport`]).
///
/// ```
/// let remus = &shoal::model("remus100", 1.5)?[0];
/// assert!(remus.report.is_stable());
/// // Fossen's remus100.py turns at 26.4 m under 1 N m from 1.5 m/s.
/// assert!((remus.report.turning[2].radius_m - 26.4).abs() < 0.5);
/// # Ok::<(), shoal::Error>(())
/// ```
pub fn model(target: &str, cruise_mps: f64) -> Result<Vec<ModelEntry>, Error> {
    Ok(shoal_run::vehicle_model::models(target, cruise_mps)?)
}

/// Draws `entry`'s turning circles into `out_dir/turning.{png,svg}`, with another simulator's
/// tracks of the same turns (a CSV `yaw_moment_nm,t_s,x_m,y_m`, named `reference_name`) dashed
/// beside them when given.
pub fn plot_turning(
    entry: &ModelEntry,
    out_dir: &Path,
    reference: Option<(&str, &Path)>,
) -> Result<Vec<PathBuf>, Error> {
    let tracks = reference
        .map(|(name, path)| {
            shoal_run::vehicle_model::read_reference_tracks(path).map(|t| (name, t))
        })
        .transpose()?;
    let reference = tracks.as_ref().map(|(name, t)| (*name, t.as_slice()));
    Ok(shoal_run::vehicle_model::plot_turning(
        entry, out_dir, reference,
    )?)
}

/// Refuses a directory that holds no results of a run (no `summary.json`).
fn results_dir(dir: &Path) -> Result<(), Error> {
    if dir.join("summary.json").is_file() {
        Ok(())
    } else {
        Err(Error::Input(format!(
            "{}: not a results directory of `shoal run` or `shoal sweep` (no summary.json)",
            dir.display()
        )))
    }
}

/// Draws the plots of the results directory `dir` again; returns the files written.
pub fn plot(dir: &Path) -> Result<Vec<PathBuf>, Error> {
    results_dir(dir)?;
    Ok(shoal_plots::render_run(dir)?)
}

/// Writes `dir/report.html` again: a run's page, or a sweep's (a directory with a
/// `sweep.csv`); returns the page.
pub fn report(dir: &Path) -> Result<PathBuf, Error> {
    if !dir.join("sweep.csv").exists() {
        results_dir(dir)?;
    }
    Ok(if dir.join("sweep.csv").exists() {
        shoal_records::sweep_page::write_sweep_report(dir)?
    } else {
        shoal_records::run_page::write_run_report(dir)?
    })
}

/// What [`export_mcap`] wrote.
pub use shoal_records::export::McapStats;

/// Writes `dir/run.mcap` (Foxglove) again from a results directory.
pub fn export_mcap(dir: &Path) -> Result<McapStats, Error> {
    Ok(shoal_records::export::write_run_mcap(dir)?)
}

/// What [`clean`] removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cleaned {
    /// Entries removed.
    pub removed: usize,
    /// Run root directories found.
    pub roots: usize,
    /// `/dev/shm` files found.
    pub shm_files: usize,
}

/// Removes the iceoryx2 leftovers (`/dev/shm` segments, run roots) of the caller's runs
/// whose launcher died.
pub fn clean() -> Cleaned {
    let stale = shoal_base::namespace::find_stale();
    let removed = shoal_base::namespace::clean_stale();
    Cleaned {
        removed,
        roots: stale.roots.len(),
        shm_files: stale.shm.len(),
    }
}

/// A fleet across hosts: the coordinator's host's part (see [`RunOptions::remote`]) and a
/// joining host's options and its run ([`join`]).
pub use shoal_bridge::handshake::{JoinOptions, RemoteOptions};

/// Joins a run on another host with some of its vehicles (`shoal join`).
pub fn join(opts: &JoinOptions) -> Result<(), Error> {
    Ok(shoal_bridge::join(opts)?)
}
