//! The command lines of the benchmark: `shoal bench` ([`BenchArgs`]) and the hidden
//! `shoal bench-child` that runs one process of a baseline ([`ChildArgs`]).

use std::path::PathBuf;

/// Arguments of `shoal bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Results directory for bench.json, bench.md and plots (a previous bench directory there
    /// is replaced; any other non-empty directory is refused).
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// Longer runs (10^5 realtime cycles per case), N = 256, and a 256-vehicle realtime fleet
    /// at 100 Hz.
    #[arg(long)]
    pub full: bool,
    /// Tiny durations (a smoke test of the harness; the figures mean little).
    #[arg(long, conflicts_with = "full")]
    pub quick: bool,
    /// Fleet sizes of the lockstep cases, comma separated (default 1,3,6,16,64; +256 with --full).
    #[arg(long, value_delimiter = ',')]
    pub n: Option<Vec<usize>>,
    /// Fleet sizes of the realtime cases (at 100 Hz and 1 kHz), comma separated (default 6,32;
    /// --full adds 256 at 100 Hz).
    #[arg(long, value_delimiter = ',')]
    pub realtime_n: Option<Vec<usize>>,
    /// CPU placement of the iceoryx2 and UDS processes, as `shoal run --pin` (auto: lockstep,
    /// probed once per N as `shoal run` probes it; realtime, none; the futex floor is always
    /// measured three ways: pinned to one CPU, unpinned, and split over the CPUs).
    #[arg(long, value_enum, default_value_t = crate::supervise::Pin::Auto)]
    pub pin: crate::supervise::Pin,
    /// Rounds of the lockstep cases: every lockstep case runs once per round, round after
    /// round, and reports its median round; ratios are the median of the ratios within a
    /// round (cases of one round ran seconds apart), with their range. Default 3, 1 with
    /// --quick.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=99))]
    pub rounds: Option<u32>,
}

impl BenchArgs {
    /// Rounds of the lockstep cases (see `--rounds`).
    pub fn rounds(&self) -> u32 {
        self.rounds.unwrap_or(if self.quick { 1 } else { 3 })
    }
}

/// Arguments of the hidden `shoal bench-child` (processes of the baselines).
#[derive(Debug, Clone, clap::Args)]
pub struct ChildArgs {
    /// Which child: uds-coordinator, uds-vehicle, floor-coordinator, floor-vehicle.
    pub role: String,
    /// Scenario (UDS children).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Fleet size (floor children).
    #[arg(long, default_value_t = 1)]
    pub n: usize,
    /// Steps: ticks 0..=steps (floor children).
    #[arg(long, default_value_t = 0)]
    pub steps: u64,
    /// Vehicle id, 1..N.
    #[arg(long, default_value_t = 0)]
    pub id: u32,
    /// Base of the abstract socket names (UDS children).
    #[arg(long)]
    pub socket: Option<String>,
    /// Row file to write (UDS children).
    #[arg(long)]
    pub rows: Option<PathBuf>,
    /// Inherited memfd of the shared page (floor children).
    #[arg(long)]
    pub shm_fd: Option<i32>,
    /// Pin this process to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Control rate, Hz (timer floor).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Zenoh endpoint (zenoh-ping connects to it, zenoh-pong listens on it).
    #[arg(long)]
    pub endpoint: Option<String>,
}

/// Test helpers: the arguments as `shoal` parses them.
#[cfg(test)]
pub mod testing {
    use super::{BenchArgs, ChildArgs};
    use crate::cli::{Cli, Command};
    use clap::Parser;

    /// `shoal bench ARGS`, parsed by the real command line.
    pub fn bench_args(args: &[&str]) -> Result<BenchArgs, clap::Error> {
        let cli = Cli::try_parse_from(["shoal", "bench"].iter().chain(args))?;
        match cli.command {
            Command::Bench(a) => Ok(a),
            other => panic!("`shoal bench` parsed as {other:?}"),
        }
    }

    /// `shoal bench-child ARGS`, parsed by the real command line.
    pub fn child_args(args: &[&str]) -> Result<ChildArgs, clap::Error> {
        let cli = Cli::try_parse_from(["shoal", "bench-child"].iter().chain(args))?;
        match cli.command {
            Command::BenchChild(a) => Ok(a),
            other => panic!("`shoal bench-child` parsed as {other:?}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{bench_args, child_args};
    use crate::supervise::Pin;

    #[test]
    fn bench_defaults_to_three_rounds_of_the_default_fleets_in_out_bench() {
        let a = bench_args(&[]).unwrap();
        assert_eq!(a.out, std::path::PathBuf::from("out/bench"));
        assert!(!a.full && !a.quick);
        assert_eq!(a.n, None);
        assert_eq!(a.pin, Pin::Auto);
        assert_eq!(a.rounds(), 3);
    }

    #[test]
    fn quick_defaults_to_one_round_but_an_explicit_rounds_wins() {
        assert_eq!(bench_args(&["--quick"]).unwrap().rounds(), 1);
        assert_eq!(
            bench_args(&["--quick", "--rounds", "4"]).unwrap().rounds(),
            4
        );
        assert_eq!(
            bench_args(&["--full", "--rounds", "2"]).unwrap().rounds(),
            2
        );
    }

    #[test]
    fn rounds_outside_1_to_99_are_refused() {
        assert!(bench_args(&["--rounds", "0"]).is_err());
        assert!(bench_args(&["--rounds", "100"]).is_err());
        assert_eq!(bench_args(&["--rounds", "99"]).unwrap().rounds(), 99);
    }

    #[test]
    fn quick_and_full_exclude_each_other() {
        let e = bench_args(&["--quick", "--full"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::ArgumentConflict);
    }

    #[test]
    fn fleet_sizes_are_a_comma_separated_list() {
        let a = bench_args(&["--n", "1,6,64", "--pin", "spread"]).unwrap();
        assert_eq!(a.n, Some(vec![1, 6, 64]));
        assert_eq!(a.pin, Pin::Spread);
        assert!(bench_args(&["--n", "1,x"]).is_err());
    }

    #[test]
    fn a_bench_child_takes_its_role_and_defaults_to_one_vehicle_and_no_steps() {
        let c = child_args(&["floor-vehicle", "--id", "3", "--shm-fd", "7"]).unwrap();
        assert_eq!(c.role, "floor-vehicle");
        assert_eq!((c.n, c.steps, c.id), (1, 0, 3));
        assert_eq!(c.shm_fd, Some(7));
        assert_eq!(
            (c.scenario, c.socket, c.rows, c.cpu, c.rate_hz),
            (None, None, None, None, None)
        );
    }
}
