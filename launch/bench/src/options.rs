//! What `shoal bench` is asked ([`BenchOptions`], typed) and what each of its baselines'
//! processes is started with ([`BenchChildArgs`], its one argument as JSON: this executable
//! started as `shoal-bench-child`).

use serde::{Deserialize, Serialize};
use shoal_base::placement::Pin;
use std::path::PathBuf;

/// `shoal bench`'s options.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchOptions {
    /// Results directory for bench.json, bench.md and plots (a previous bench directory there
    /// is replaced; any other non-empty directory is refused).
    pub out: PathBuf,
    /// Longer runs (10^5 realtime cycles per case), N = 256, and a 256-vehicle realtime fleet
    /// at 100 Hz.
    pub full: bool,
    /// Tiny durations (a smoke test of the harness; the figures mean little).
    pub quick: bool,
    /// Fleet sizes of the lockstep cases (None: 1, 3, 6, 16, 64; and 256 with `full`).
    pub n: Option<Vec<usize>>,
    /// Fleet sizes of the realtime cases (None: 6, 32; `full` adds 256 at 100 Hz).
    pub realtime_n: Option<Vec<usize>>,
    /// CPU placement of the iceoryx2 and UDS processes, as `shoal run --pin`.
    pub pin: Pin,
    /// Rounds of the lockstep cases (None: 3, 1 with `quick`).
    pub rounds: Option<u32>,
}

impl BenchOptions {
    /// The default results directory.
    pub const DEFAULT_OUT: &'static str = "out/bench";

    /// The default benchmark into `out`.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            full: false,
            quick: false,
            n: None,
            realtime_n: None,
            pin: Pin::Auto,
            rounds: None,
        }
    }

    /// The smoke test of the harness (`--quick`) into `out`.
    pub fn quick(out: impl Into<PathBuf>) -> Self {
        Self {
            quick: true,
            ..Self::new(out)
        }
    }

    /// Rounds of the lockstep cases.
    pub fn rounds(&self) -> u32 {
        self.rounds.unwrap_or(if self.quick { 1 } else { 3 })
    }
}

/// Which process of a baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BenchChildRole {
    /// The coordinator of the Unix-socket baseline.
    UdsCoordinator,
    /// A vehicle of the Unix-socket baseline.
    UdsVehicle,
    /// The timer floor of a realtime case.
    TimerFloor,
    /// The echoing end of the Zenoh round trip.
    ZenohPong,
    /// The timing end of the Zenoh round trip.
    ZenohPing,
}

/// What a baseline's process is started with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchChildArgs {
    /// Which process.
    pub role: BenchChildRole,
    /// Scenario (UDS processes).
    pub scenario: Option<PathBuf>,
    /// Fleet size.
    pub n: usize,
    /// Steps: ticks 0..=steps (or round trips).
    pub steps: u64,
    /// Vehicle id, 1..N (0: the coordinator).
    pub id: u32,
    /// Base of the abstract socket names (UDS processes).
    pub socket: Option<String>,
    /// Row file to write (UDS processes).
    pub rows: Option<PathBuf>,
    /// Pin this process to this CPU.
    pub cpu: Option<usize>,
    /// Control rate, Hz (timer floor).
    pub rate_hz: Option<f64>,
    /// Zenoh endpoint (the ping connects to it, the pong listens on it).
    pub endpoint: Option<String>,
}

impl BenchChildArgs {
    /// A `role` process of a fleet of `n` over `steps` steps, everything else unset.
    pub fn new(role: BenchChildRole, n: usize, steps: u64) -> Self {
        Self {
            role,
            scenario: None,
            n,
            steps,
            id: 0,
            socket: None,
            rows: None,
            cpu: None,
            rate_hz: None,
            endpoint: None,
        }
    }

    /// A command that starts this process: this executable as `shoal-bench-child`, with these
    /// arguments as its one argument.
    pub fn command(&self) -> anyhow::Result<std::process::Command> {
        use anyhow::Context;
        let program = shoal_base::programs::Programs::this_executable()
            .path(shoal_base::programs::Program::BenchChild)?;
        let mut cmd = program.command();
        cmd.env("RUST_LOG", "warn")
            .arg(serde_json::to_string(self).context("encoding a bench child's arguments")?);
        Ok(cmd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_three_rounds_and_quick_one_unless_rounds_are_given() {
        assert_eq!(BenchOptions::new("x").rounds(), 3);
        assert_eq!(BenchOptions::quick("x").rounds(), 1);
        let four = BenchOptions {
            rounds: Some(4),
            ..BenchOptions::quick("x")
        };
        assert_eq!(four.rounds(), 4);
    }

    #[test]
    fn a_bench_childs_arguments_read_back_from_their_json() {
        let mut a = BenchChildArgs::new(BenchChildRole::UdsVehicle, 6, 100);
        a.id = 3;
        a.socket = Some("s".into());
        let json = serde_json::to_string(&a).unwrap();
        assert!(json.contains("\"role\":\"uds-vehicle\""), "{json}");
        assert_eq!(serde_json::from_str::<BenchChildArgs>(&json).unwrap(), a);
        assert!(serde_json::from_str::<BenchChildArgs>("{\"role\":\"x\"}").is_err());
    }
}
