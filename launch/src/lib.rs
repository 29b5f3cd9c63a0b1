//! The `shoal` launcher: the user's entry point. It validates scenarios, runs them (in one
//! process, or as N vehicle processes plus a coordinator), supervises the processes, and writes
//! the results directory: CSVs, `summary.json`, `run.mcap`, plots, `report.html`.

pub mod bench;
pub mod bridge;
pub mod check;
pub mod children;
pub mod cli;
pub mod export;
pub mod hosts;
pub mod merge;
pub mod namespace;
pub mod output;
pub mod plot;
pub mod replay;
pub mod report;
pub mod run;
pub mod summary;
pub mod supervise;
pub mod sweep;

/// An error caused by the user's input (bad scenario, bad arguments, non-empty --out):
/// `shoal` exits with code 2 for these, 1 for everything else.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// The run was interrupted by SIGINT/SIGTERM (exit code 130).
#[derive(Debug, thiserror::Error)]
#[error("interrupted")]
pub struct Interrupted;

/// Exit code for an error: 2 for bad input anywhere in its chain, 130 if interrupted, 1 otherwise.
pub fn exit_code_for(e: &anyhow::Error) -> u8 {
    if e.chain().any(|c| c.is::<Interrupted>()) {
        return 130;
    }
    let bad = e
        .chain()
        .any(|c| c.is::<BadInput>() || c.is::<shoal_core::scenario::ScenarioError>());
    if bad {
        2
    } else {
        1
    }
}

/// A duration in seconds from the command line: finite and > 0, else refused naming `flag`.
fn seconds(s: f64, flag: &str) -> Result<std::time::Duration, BadInput> {
    if s.is_finite() && s > 0.0 && s < 1e9 {
        Ok(std::time::Duration::from_secs_f64(s))
    } else {
        Err(BadInput(format!(
            "{flag} {s}: must be a number of seconds > 0"
        )))
    }
}

/// Runs a parsed command line.
pub fn main_with(cli: cli::Cli) -> anyhow::Result<()> {
    let json_logs = cli.log_format == cli::LogFormat::Json;
    match cli.command {
        cli::Command::Run {
            scenario,
            out,
            mode,
            time_scale,
            faults,
            misbehave,
            restart_vehicles,
            restart_coordinator,
            max_restarts,
            restart_backoff_ms,
            hang_deadline_ms,
            coordinator_deadline_ms,
            rt_priority,
            pin,
            bin_dir,
            force,
            quiet,
            no_plots,
            no_replay_record,
            zenoh_listen,
            remote,
            run_id,
            join_deadline_s,
            zenoh_config,
        } => {
            let remote = match (zenoh_listen, remote) {
                (Some(listen), Some(remote_spec)) => Some(bridge::RemoteOptions {
                    listen,
                    remote_spec,
                    remote: Vec::new(),
                    run_id,
                    join_deadline: seconds(join_deadline_s, "--join-deadline-s")?,
                    zenoh_config,
                }),
                _ => None,
            };
            let restart = |policy| supervise::Restart {
                policy,
                max: max_restarts,
                backoff: std::time::Duration::from_millis(restart_backoff_ms),
            };
            run::run(&run::RunOptions {
                scenario,
                out,
                mode,
                time_scale,
                pin,
                bin_dir,
                faults: Vec::new(),
                fault_specs: faults,
                misbehave,
                restart_vehicles: restart(restart_vehicles),
                restart_coordinator: restart(restart_coordinator),
                hang_deadline_ms,
                coordinator_deadline_ms,
                log_json: json_logs,
                rt_priority,
                force,
                quiet,
                plots: !no_plots,
                replay_record: !no_replay_record,
                placement: None,
                remote,
            })
        }
        cli::Command::Join {
            scenario,
            out,
            zenoh_connect,
            vehicles,
            run_id,
            deadline_s,
            force,
            bin_dir,
            pin,
            zenoh_config,
            resume,
        } => bridge::join(&bridge::JoinOptions {
            scenario,
            out,
            connect: zenoh_connect,
            vehicles,
            run_id,
            deadline: seconds(deadline_s, "--deadline-s")?,
            pin,
            force,
            bin_dir,
            zenoh_config,
            log_json: json_logs,
            resume,
        }),
        cli::Command::Replay { dir, out, force } => crate::replay::replay_main(&dir, &out, force),
        cli::Command::Check { scenario, mode } => check::check(&scenario, mode),
        cli::Command::Bench(args) => bench::bench_main(&args),
        cli::Command::BenchChild(args) => bench::child_main(&args),
        cli::Command::Clean => {
            let stale = namespace::find_stale();
            let n = namespace::clean_stale();
            println!(
                "removed {n} leftover(s) of dead runs ({} root dir(s), {} /dev/shm file(s) found)",
                stale.roots.len(),
                stale.shm.len()
            );
            Ok(())
        }
        cli::Command::Recover { dir } => run::recover(&dir),
        cli::Command::Sweep {
            merge: Some(cli::SweepCommand::Merge { dirs, out }),
            ..
        } => crate::sweep::merge_main(&dirs, &out),
        cli::Command::Sweep {
            merge: None,
            sweep,
            out,
            shard,
            jobs,
            keep_runs,
        } => {
            let (Some(sweep), Some(out)) = (sweep, out) else {
                anyhow::bail!("shoal sweep: give a sweep file and --out DIR (see --help)");
            };
            crate::sweep::sweep_main(&sweep, &out, shard, jobs, keep_runs.as_ref())
        }
        cli::Command::Export { dir, mcap } => {
            if !mcap {
                return Err(BadInput("shoal export: say which format (--mcap)".into()).into());
            }
            let stats = export::write_run_mcap(&dir)?;
            println!(
                "{}: {} messages on {} channels, {} bytes",
                dir.join(export::mcap::FILE_NAME).display(),
                stats.messages,
                stats.channels,
                stats.bytes
            );
            Ok(())
        }
        cli::Command::Report { dir } => {
            let page = if dir.join("sweep.csv").exists() {
                report::sweep::write_sweep_report(&dir)?
            } else {
                report::write_run_report(&dir)?
            };
            println!("{}", page.display());
            Ok(())
        }
        cli::Command::Plot { dir } => {
            let written = plot::render_run(&dir)?;
            for p in written {
                println!("{}", p.display());
            }
            Ok(())
        }
    }
}
