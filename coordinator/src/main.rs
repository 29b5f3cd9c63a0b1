//! `shoal-coordinator`: parse arguments, start logging, run the coordinator, map the result to
//! an exit code (0 done or stopped, 2 bad arguments or scenario, 1 anything else).

use clap::Parser;
use shoal_ipc::control::{announce, FromChild};
use shoal_ipc::stats::ProcessStats;
use std::process::ExitCode;

fn main() -> ExitCode {
    // First: a child whose launcher is gone must not run on (see `shoal_ipc::parent`).
    if let Err(e) = shoal_ipc::parent::die_with_parent() {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let args = shoal_coordinator::Args::parse();
    shoal_ipc::logging::init("coordinator", args.run.log_json);
    let span = tracing::info_span!("coordinator", incarnation = args.run.incarnation);
    let _enter = span.enter();
    match shoal_coordinator::run(&args) {
        Ok(stats) => {
            announce(&FromChild::Stats(Box::new(ProcessStats::Coordinator(
                stats,
            ))));
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{:#}", e);
            eprintln!("error: coordinator: {e:#}");
            let bad = e.chain().any(|c| {
                c.is::<shoal_coordinator::BadArgs>()
                    || c.is::<shoal_core::scenario::ScenarioError>()
            });
            ExitCode::from(if bad { 2 } else { 1 })
        }
    }
}
