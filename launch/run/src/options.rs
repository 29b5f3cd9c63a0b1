//! What a run is asked to do besides its scenario ([`RunOptions`]: `shoal run`'s options,
//! typed, with their defaults in one place), the test fixtures a front end parses into them
//! ([`parse_misbehave`]), and how a run was started ([`How`], which a multi-process run keeps
//! in `.parts/run.json` for `shoal recover`).

use serde::{Deserialize, Serialize};
use shoal_base::error::BadInput;
use shoal_base::mode::{LogFormat, Mode};
use shoal_base::placement::{Pin, Placement, DEFAULT_RT_PRIORITY};
use shoal_base::programs::Programs;
use shoal_bridge::handshake::RemoteOptions;
use shoal_core::faults::{Fault, Target};
use shoal_ipc::control::Misbehave;
use shoal_supervise::plan::{Restart, RestartPolicy};
use std::path::PathBuf;
use std::time::Duration;

/// A vehicle (or the coordinator) that sends garbage from a simulated time on: a test
/// fixture, so that tests can show what the receivers make of it through the real processes.
pub type Misbehaving = (Target, Misbehave);

/// How a run is executed and what it writes, besides its scenario.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The results directory.
    pub out: PathBuf,
    /// Replace a non-empty results directory's files (else a non-empty one is refused).
    pub force: bool,
    /// Execution mode.
    pub mode: Mode,
    /// Realtime: simulated seconds per wall second (> 0).
    pub time_scale: f64,
    /// CPU placement of the processes.
    pub pin: Pin,
    /// Where the child processes are started from (this executable, unless a test says).
    pub programs: Programs,
    /// Faults to inject besides the scenario's own `faults`.
    pub faults: Vec<Fault>,
    /// Test fixtures: processes that send garbage from a simulated time on.
    pub misbehave: Vec<Misbehaving>,
    /// Vehicles' restart settings.
    pub restart_vehicles: Restart,
    /// The coordinator's restart settings.
    pub restart_coordinator: Restart,
    /// Coordinator: a vehicle silent this long (wall ms) is lost (None: the mode's default).
    pub hang_deadline_ms: Option<f64>,
    /// Vehicles: a coordinator silent this long (wall ms) is lost (None: the mode's default).
    pub coordinator_deadline_ms: Option<f64>,
    /// How the children write their logs.
    pub log_format: LogFormat,
    /// Realtime: the SCHED_FIFO priority asked for (0: normal scheduling).
    pub rt_priority: u32,
    /// No progress bar on stderr.
    pub quiet: bool,
    /// Draw the plots after the run.
    pub plots: bool,
    /// Realtime: keep the replay record (`DIR/replay/`).
    pub replay_record: bool,
    /// A fleet across hosts: the vehicles elsewhere and where they join.
    pub remote: Option<RemoteOptions>,
}

impl RunOptions {
    /// Default time scale: real time.
    pub const DEFAULT_TIME_SCALE: f64 = 1.0;
    /// Default restarts allowed per process with the on-failure policy.
    pub const DEFAULT_MAX_RESTARTS: u32 = 3;
    /// Default first backoff before a restart, ms (doubled each time, up to 32 times this).
    pub const DEFAULT_RESTART_BACKOFF_MS: u64 = 100;

    /// A lockstep run into `out` with every other option at its default: refuse a non-empty
    /// `out`, placement by measurement, no faults, no restarts, text logs, a progress bar on a
    /// terminal, plots, the replay record kept.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        let never = Restart {
            policy: RestartPolicy::Never,
            max: Self::DEFAULT_MAX_RESTARTS,
            backoff: Duration::from_millis(Self::DEFAULT_RESTART_BACKOFF_MS),
        };
        Self {
            out: out.into(),
            force: false,
            mode: Mode::Lockstep,
            time_scale: Self::DEFAULT_TIME_SCALE,
            pin: Pin::Auto,
            programs: Programs::this_executable(),
            faults: Vec::new(),
            misbehave: Vec::new(),
            restart_vehicles: never,
            restart_coordinator: never,
            hang_deadline_ms: None,
            coordinator_deadline_ms: None,
            log_format: LogFormat::Text,
            rt_priority: DEFAULT_RT_PRIORITY,
            quiet: false,
            plots: true,
            replay_record: true,
            remote: None,
        }
    }
}

/// Reads a `WHO:KIND@T` test fixture of a fleet of `n` (`3:nan@50`, `coordinator:inf@10`).
pub fn parse_misbehave(spec: &str, n: usize) -> Result<Misbehaving, BadInput> {
    let bad = |why: String| BadInput(format!("--misbehave {spec}: {why}"));
    let (who, what) = spec
        .split_once(':')
        .ok_or_else(|| bad("expected WHO:KIND@T".into()))?;
    let who = match who {
        "coordinator" => Target::Coordinator,
        id => match id.parse::<u32>() {
            Ok(id) if (1..=n as u32).contains(&id) => Target::Vehicle(id),
            _ => return Err(bad(format!("`{id}` is neither `coordinator` nor 1..={n}"))),
        },
    };
    Ok((who, what.parse().map_err(bad)?))
}

/// How a run was started: what its summary needs that its rows do not say.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct How {
    /// Its mode.
    pub mode: Mode,
    /// Its time scale.
    pub time_scale: f64,
    /// Its placement.
    pub pin: Pin,
    /// Why that placement (multi-process runs).
    #[serde(default)]
    pub placement: Option<Placement>,
}

impl How {
    /// An in-process run: one process, nowhere to place.
    pub fn in_process() -> Self {
        Self {
            mode: Mode::InProcess,
            time_scale: 1.0,
            pin: Pin::None,
            placement: None,
        }
    }

    /// How a run of `n` vehicles in `mode` is placed for `--pin pin`: an in-process run
    /// nowhere, a multi-process one where [`shoal_supervise::probe::choose`] says.
    pub fn choose(mode: Mode, time_scale: f64, pin: Pin, n: usize) -> Self {
        if !mode.is_multi_process() {
            return Self {
                time_scale,
                pin: pin.resolve(false),
                ..Self::in_process()
            };
        }
        let placement = shoal_supervise::probe::choose(pin, mode, n);
        tracing::debug!(pin = ?placement.pin, why = placement.why, "placement");
        Self {
            mode,
            time_scale,
            pin: placement.pin,
            placement: Some(placement),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fixture_names_a_vehicle_of_the_fleet_or_the_coordinator() {
        let (who, m) = parse_misbehave("3:nan@50", 6).unwrap();
        assert_eq!((who, m.from_s), (Target::Vehicle(3), 50.0));
        assert_eq!(
            parse_misbehave("coordinator:inf@1", 6).unwrap().0,
            Target::Coordinator
        );
        for bad in ["7:nan@50", "0:nan@1", "3nan@50", "x:nan@1"] {
            let e = parse_misbehave(bad, 6).unwrap_err().to_string();
            assert!(e.starts_with(&format!("--misbehave {bad}:")), "{e}");
        }
    }
}
