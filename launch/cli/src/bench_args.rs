//! `shoal bench`'s command line ([`BenchArgs`]), resolved into the benchmark's
//! [`shoal_bench::options::BenchOptions`].

use crate::choice::choice;
use shoal::Pin;
use shoal_bench::options::BenchOptions;
use std::path::PathBuf;

/// Arguments of `shoal bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Results directory for bench.json, bench.md and plots (a previous bench directory there
    /// is replaced; any other non-empty directory is refused).
    #[arg(long, default_value = BenchOptions::DEFAULT_OUT)]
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
    #[arg(long, value_parser = choice::<Pin>(), default_value_t = BenchOptions::new("").pin)]
    pub pin: Pin,
    /// Rounds of the lockstep cases: every lockstep case runs once per round, round after
    /// round, and reports its median round; ratios are the median of the ratios within a
    /// round (cases of one round ran seconds apart), with their range. Default 3, 1 with
    /// --quick.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=99))]
    pub rounds: Option<u32>,
}

impl BenchArgs {
    /// The benchmark's options.
    pub fn resolve(self) -> BenchOptions {
        BenchOptions {
            out: self.out,
            full: self.full,
            quick: self.quick,
            n: self.n,
            realtime_n: self.realtime_n,
            pin: self.pin,
            rounds: self.rounds,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::args::{Cli, Command};
    use clap::Parser;

    /// `shoal bench ARGS`, parsed by the real command line.
    fn bench_args(args: &[&str]) -> Result<BenchOptions, clap::Error> {
        let cli = Cli::try_parse_from(["shoal", "bench"].iter().chain(args))?;
        match cli.command {
            Command::Bench(a) => Ok(a.resolve()),
            other => panic!("`shoal bench` parsed as {other:?}"),
        }
    }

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
}
