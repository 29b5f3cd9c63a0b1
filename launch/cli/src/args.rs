//! The `shoal` command line as clap parses it: raw values, one struct per command. Each is
//! resolved once into the library's typed options by `crate::resolve`; the defaults shown in
//! `--help` are the library's own (`RunOptions::new`, `BenchOptions::new`).

use crate::choice::choice;
use clap::{Args, Parser, Subcommand};
use shoal::{LogFormat, Mode, Pin, RestartPolicy, RunOptions};
use std::path::PathBuf;

/// The defaults of a run, as the library has them.
fn run_defaults() -> RunOptions {
    RunOptions::new(PathBuf::new())
}

/// Shoal: formations of AUVs (Yang & Zhang, geometric formation control) simulated as a real
/// distributed system: one OS process per vehicle, one coordinator, iceoryx2 shared memory.
#[derive(Debug, Parser)]
#[command(
    name = "shoal",
    version,
    after_help = "Examples:\n  shoal run scenarios/triangle.toml --out out/triangle\n  shoal run scenarios/hexagon.toml --out out/hex-rt --mode realtime --time-scale 20\n  shoal run scenarios/hexagon.toml --out out/hex-fault --fault kill:3@60 --fault restart:3@90\n  shoal run scenarios/hexagon.toml --out out/hex --mode in-process --force\n  shoal check scenarios/hexagon.toml\n  shoal plot out/triangle"
)]
pub struct Cli {
    /// Log format on stderr (filter with RUST_LOG, e.g. RUST_LOG=shoal=debug).
    #[arg(long, value_parser = choice::<LogFormat>(), default_value_t = run_defaults().log_format, global = true)]
    pub log_format: LogFormat,
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scenario and write trajectory.csv, formation.csv, summary.json and plots to --out.
    #[command(
        after_help = "Example:\n  shoal run scenarios/triangle.toml --out out/triangle --force"
    )]
    Run(Box<RunArgs>),
    /// Join a run on another host with some of its vehicles: they run here, bridged over Zenoh
    /// to the coordinator's host (`shoal run ... --zenoh-listen ENDPOINT --remote IDS`).
    #[command(
        after_help = "Example:\n  shoal join scenarios/hexagon.toml --out out/hex-b --zenoh-connect tcp/10.0.0.1:7447 --vehicles 4,5,6 --run-id hex1"
    )]
    Join(JoinArgs),
    /// Validate a scenario and print the formation it asks for (slots, pairwise distances).
    #[command(after_help = "Example:\n  shoal check scenarios/hexagon.toml")]
    Check {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Check it for this execution mode (what `shoal run --mode` would refuse).
        #[arg(long, value_parser = choice::<Mode>(), default_value_t = run_defaults().mode)]
        mode: Mode,
    },
    /// Say what a vehicle model does on its own: whether it runs straight (its eigenvalues at
    /// cruise), the thrust for 1, 1.5 and 2 m/s, and its steady turns under pure yaw moments of
    /// 0.25, 0.5 and 1 N m. MODEL is a preset (odin, remus100) or a scenario file (each of its
    /// fleet's models).
    #[command(
        after_help = "Examples:\n  shoal model remus100\n  shoal model scenarios/hexagon-mixed.toml --json\n  shoal model remus100 --plot out/remus-turns --compare docs/models/fossen-remus100-turning.csv --compare-name Fossen"
    )]
    Model(ModelArgs),
    /// Benchmark the exchange: lockstep ticks/s and latency for iceoryx2, Unix sockets, a futex
    /// floor and in-process; realtime jitter. Writes bench.json and bench.md.
    #[command(after_help = "Example:\n  shoal bench --out out/bench")]
    Bench(crate::bench_args::BenchArgs),
    /// Remove iceoryx2 leftovers (/dev/shm segments, /dev/shm/shoal-UID roots) of your runs that died.
    Clean,
    /// Turn the parts left by a run whose launcher died (killed) into its results: CSV files,
    /// summary.json (status recovered) and plots.
    #[command(after_help = "Example:\n  shoal recover out/hexagon")]
    Recover {
        /// The run's results directory (holding `.parts/`).
        dir: PathBuf,
    },
    /// Redraw the plots of a results directory from its CSV files.
    #[command(after_help = "Example:\n  shoal plot out/triangle")]
    Plot {
        /// A results directory written by `shoal run`.
        dir: PathBuf,
    },
    /// Write DIR/report.html again: one self-contained page of a run (its figures, vehicles,
    /// events, plots, scenario) or of a sweep (its plots and runs).
    #[command(after_help = "Example:\n  shoal report out/triangle")]
    Report {
        /// A results directory written by `shoal run` or `shoal sweep`.
        dir: PathBuf,
    },
    /// Write a results directory again in another tool's format: --mcap writes DIR/run.mcap
    /// (Foxglove) from its CSV files, events and scenario.
    #[command(after_help = "Example:\n  shoal export out/triangle --mcap")]
    Export {
        /// A results directory written by `shoal run`.
        dir: PathBuf,
        /// Write DIR/run.mcap.
        #[arg(long)]
        mcap: bool,
    },
    /// Re-run a realtime run exactly, from the record its processes kept (DIR/replay/): each
    /// vehicle is fed the commands it followed, the coordinator the samples it used and the
    /// losses and rejoins it decided, tick by tick. Writes trajectory.csv and formation.csv to
    /// OUT and says whether they are the run's byte for byte, or where the replay diverged.
    #[command(
        after_help = "Example:\n  shoal run scenarios/triangle.toml --mode realtime --out out/rt\n  shoal replay out/rt --out out/rt-replay"
    )]
    Replay {
        /// The results directory of a realtime run.
        dir: PathBuf,
        /// Where the replay writes its results.
        #[arg(long)]
        out: PathBuf,
        /// Overwrite a non-empty OUT.
        #[arg(long)]
        force: bool,
    },
    /// Run a base scenario over a grid or Monte Carlo draw of its fields and seeds, in-process
    /// on every core, into DIR/sweep.csv (one row per run: parameters, errors, closest
    /// approach, collisions, status). `shoal sweep merge` joins shards.
    #[command(
        args_conflicts_with_subcommands = true,
        after_help = "Examples:\n  shoal sweep scenarios/sweep-hexagon-current.toml --out out/sweep\n  shoal sweep SWEEP.toml --out out/s0 --shard 0/2   (and --shard 1/2 elsewhere)\n  shoal sweep merge out/s0 out/s1 --out out/sweep"
    )]
    Sweep(SweepArgs),
}

/// `shoal model`.
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// A preset (odin, remus100) or a scenario file.
    pub model: String,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// The cruise speed the eigenvalues and turns are taken at, m/s.
    #[arg(long, default_value_t = 1.5)]
    pub cruise_mps: f64,
    /// Draw the turning circles into DIR/turning.png and .svg (the first model's).
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    /// With --plot: another simulator's tracks of the same turns, drawn dashed (a CSV
    /// `yaw_moment_nm,t_s,x_m,y_m`).
    #[arg(long, value_name = "CSV", requires = "plot")]
    pub compare: Option<PathBuf>,
    /// The name of the --compare tracks in the figure's legend.
    #[arg(long, default_value = "reference", requires = "compare")]
    pub compare_name: String,
}

/// `shoal run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Results directory; refused if not empty unless --force. Default: out/NAME (the scenario name).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Execution mode.
    #[arg(long, value_parser = choice::<Mode>(), default_value_t = run_defaults().mode)]
    pub mode: Mode,
    /// Realtime mode: simulated seconds per wall second (1 = real time).
    #[arg(long, default_value_t = RunOptions::DEFAULT_TIME_SCALE)]
    pub time_scale: f64,
    /// Inject a fault (repeatable), in simulation time: kill:ID@T (SIGKILL), stop:ID@T1-T2
    /// (SIGSTOP, then SIGCONT), restart:ID@T; ID is a vehicle id or `coordinator`.
    /// Adds to the scenario's `faults` list.
    #[arg(long = "fault", value_name = "SPEC")]
    pub faults: Vec<String>,
    /// Test fixture (repeatable): WHO:KIND@T makes vehicle WHO (or `coordinator`) send
    /// garbage from simulated time T: nan, inf, wrong-id or stale-seq (coordinator: nan
    /// or inf commands).
    #[arg(long, value_name = "WHO:KIND@T", hide = true)]
    pub misbehave: Vec<String>,
    /// Test fixture: start ROLE (vehicle or coordinator) from the file PATH instead of this
    /// executable (a child that fails before it connects).
    #[arg(long, value_name = "ROLE=PATH", hide = true)]
    pub child_program: Vec<String>,
    /// Restart policy for vehicle processes.
    #[arg(long, value_parser = choice::<RestartPolicy>(), default_value_t = run_defaults().restart_vehicles.policy)]
    pub restart_vehicles: RestartPolicy,
    /// Restart policy for the coordinator process.
    #[arg(long, value_parser = choice::<RestartPolicy>(), default_value_t = run_defaults().restart_coordinator.policy)]
    pub restart_coordinator: RestartPolicy,
    /// With on-failure: restarts allowed per process.
    #[arg(long, default_value_t = RunOptions::DEFAULT_MAX_RESTARTS)]
    pub max_restarts: u32,
    /// With on-failure: first backoff before a restart, ms (doubled each time, up to 32
    /// times this).
    #[arg(long, default_value_t = RunOptions::DEFAULT_RESTART_BACKOFF_MS)]
    pub restart_backoff_ms: u64,
    /// The coordinator declares a silent vehicle lost after this long (wall ms). Default:
    /// realtime 3 control periods at the time scale (>= 50 ms); lockstep 250.
    #[arg(long)]
    pub hang_deadline_ms: Option<f64>,
    /// A vehicle enters safe mode when the coordinator is silent this long (wall ms).
    /// Default: realtime 3 control periods (>= 50 ms); lockstep 750.
    #[arg(long)]
    pub coordinator_deadline_ms: Option<f64>,
    /// Realtime: SCHED_FIFO priority for the processes (1..=99; 0 = normal scheduling).
    /// Granted when permitted (root, or CAP_SYS_NICE), silently normal otherwise.
    #[arg(long, default_value_t = run_defaults().rt_priority, value_parser = clap::value_parser!(u32).range(0..=99))]
    pub rt_priority: u32,
    /// CPU placement of the processes (auto: lockstep, one-cpu, none or spread, whichever runs
    /// the fleet's futex floor fastest on this machine, measured at the start; realtime, none).
    #[arg(long, value_parser = choice::<Pin>(), default_value_t = run_defaults().pin)]
    pub pin: Pin,
    /// Overwrite a non-empty results directory.
    #[arg(long)]
    pub force: bool,
    /// No progress bar and no summary table.
    #[arg(long, short)]
    pub quiet: bool,
    /// Skip drawing plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Realtime: do not keep the replay record (DIR/replay/, what `shoal replay` needs).
    #[arg(long)]
    pub no_replay_record: bool,
    /// A fleet across hosts: listen for joining hosts on this Zenoh endpoint only
    /// (tcp/ADDR:PORT, quic/ADDR:PORT or unixsock-stream/PATH). Needs --remote, and a shoal
    /// built with `--features zenoh`.
    #[arg(long, value_name = "ENDPOINT", requires = "remote")]
    pub zenoh_listen: Option<String>,
    /// With --zenoh-listen: the vehicles that run on other hosts (`shoal join`), e.g. 4,5,6
    /// or 4-6.
    #[arg(long, value_name = "IDS", requires = "zenoh_listen")]
    pub remote: Option<String>,
    /// With --zenoh-listen: the run's id, which every join must name (default: made up and
    /// printed).
    #[arg(long, requires = "zenoh_listen")]
    pub run_id: Option<String>,
    /// With --zenoh-listen: how long to wait for every remote vehicle to join, s.
    #[arg(long, default_value_t = 120.0)]
    pub join_deadline_s: f64,
    /// A Zenoh configuration file (JSON5) to start from, e.g. QUIC's TLS certificates (the
    /// endpoints and scouting are always Shoal's).
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

/// `shoal join`.
#[derive(Debug, Args)]
pub struct JoinArgs {
    /// Scenario file: the coordinator's (compared by hash).
    pub scenario: PathBuf,
    /// Results directory of this host's vehicles; refused if not empty unless --force.
    #[arg(long)]
    pub out: PathBuf,
    /// The coordinator's host's endpoint (its --zenoh-listen).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_connect: String,
    /// The vehicles to run on this host, e.g. 4,5,6 or 4-6.
    #[arg(long, value_name = "IDS")]
    pub vehicles: String,
    /// The run's id (its --run-id).
    #[arg(long)]
    pub run_id: String,
    /// How long to wait for the run to answer, and then to start, s.
    #[arg(long, default_value_t = 120.0)]
    pub deadline_s: f64,
    /// Overwrite a non-empty results directory.
    #[arg(long)]
    pub force: bool,
    /// Test fixture: start the vehicles from the file PATH instead of this executable
    /// (`vehicle=PATH`).
    #[arg(long, value_name = "ROLE=PATH", hide = true)]
    pub child_program: Vec<String>,
    /// CPU placement of this host's vehicles, as `shoal run --pin` (auto: lockstep measured
    /// here, one-cpu also takes the bridge there; realtime, none).
    #[arg(long, value_parser = choice::<Pin>(), default_value_t = run_defaults().pin)]
    pub pin: Pin,
    /// A Zenoh configuration file (JSON5) to start from, e.g. QUIC's TLS certificates.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Go on in --out after a `shoal join` of these vehicles that died (killed, host
    /// rebooted): they start again after their last row and rejoin the running run.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
}

/// `shoal sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// `merge`: join shards.
    #[command(subcommand)]
    pub merge: Option<SweepCommand>,
    /// The sweep file (TOML: `base`, `seeds`, `samples`, `[[parameters]]`).
    pub sweep: Option<PathBuf>,
    /// The output directory (created).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run only runs K, K + M, ... of the sweep (0 <= K < M), for a batch array job.
    #[arg(long, value_name = "K/M")]
    pub shard: Option<shoal::Shard>,
    /// Threads. Default: every CPU.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Also write these runs' directories (rows, summary, plots, their scenario.toml) under
    /// DIR/runs/run-NNNN: `all`, or run indices and ranges, e.g. `0,3,10-19`.
    #[arg(long, value_name = "RUNS")]
    pub keep_runs: Option<shoal::KeepRuns>,
}

/// `shoal sweep` subcommands.
#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// Join the sweep.csv of shard directories into one, identical to the unsharded sweep's.
    Merge {
        /// The shard directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// The output directory.
        #[arg(long)]
        out: PathBuf,
    },
}
