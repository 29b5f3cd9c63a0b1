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
    /// Longer runs (10^5 realtime cycles per case) and N = 256.
    #[arg(long)]
    pub full: bool,
    /// Tiny durations (a smoke test of the harness; the figures mean little).
    #[arg(long, conflicts_with = "full")]
    pub quick: bool,
    /// Fleet sizes of the lockstep cases, comma separated (default 1,3,6,16,64; +256 with --full).
    #[arg(long, value_delimiter = ',')]
    pub n: Option<Vec<usize>>,
    /// CPU placement of the iceoryx2 and UDS processes, as `shoal run --pin` (auto: one-cpu
    /// for lockstep, none for realtime; the futex floor is always measured both pinned to one
    /// CPU and unpinned).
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
}
