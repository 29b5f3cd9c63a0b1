//! `shoal-vehicle`: parse arguments, start logging, run one vehicle, map the result to an exit
//! code (0 done or stopped, 2 bad arguments or scenario, 1 anything else).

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
    let args = shoal_vehicle::Args::parse();
    shoal_ipc::logging::init("vehicle", args.run.log_json);
    let span = tracing::info_span!("vehicle", vehicle_id = args.id);
    let _enter = span.enter();
    match shoal_vehicle::run(&args) {
        Ok(stats) => {
            announce(&FromChild::Stats(Box::new(ProcessStats::Vehicle(stats))));
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{:#}", e);
            eprintln!("error: vehicle {}: {:#}", args.id, e);
            let bad = e.chain().any(|c| {
                c.is::<shoal_vehicle::BadArgs>() || c.is::<shoal_core::scenario::ScenarioError>()
            });
            ExitCode::from(if bad { 2 } else { 1 })
        }
    }
}
