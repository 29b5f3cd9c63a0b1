//! `shoal bench`: lockstep and realtime benchmarks of Shoal's exchange against baselines.
//! (Being written; see the issue "Latency and timing benchmarks".)

use anyhow::Result;

/// Arguments of `shoal bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Results directory for bench.json, bench.md and plots.
    #[arg(long, default_value = "out/bench")]
    pub out: std::path::PathBuf,
    /// Longer runs and N = 256.
    #[arg(long)]
    pub full: bool,
}

/// Arguments of the hidden `shoal bench-child` (processes of the baselines).
#[derive(Debug, Clone, clap::Args)]
pub struct ChildArgs {
    /// Which child.
    pub role: String,
}

/// Runs `shoal bench`.
pub fn bench_main(_args: &BenchArgs) -> Result<()> {
    anyhow::bail!("shoal bench is not built yet")
}

/// Runs one baseline child process.
pub fn child_main(_args: &ChildArgs) -> Result<()> {
    anyhow::bail!("not built yet")
}
