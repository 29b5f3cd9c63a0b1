//! The vehicle process's entry ([`process_main`]), which the one `shoal` executable runs when
//! it is started as `shoal-vehicle`: read its arguments, start logging, run one vehicle, map
//! the result to an exit code (0 done or stopped, 2 bad arguments or scenario, 1 anything
//! else).

use crate::{run, Args, BadArgs};
use shoal_ipc::control::{announce, FromChild};
use shoal_ipc::stats::ProcessStats;
use std::ffi::OsString;
use std::process::ExitCode;

/// Runs a vehicle process with `args` (its arguments, without the program name), flying the
/// scenario's law from `laws` when it runs on the vehicles.
pub fn process_main(args: &[OsString], laws: &shoal_core::law::Laws) -> ExitCode {
    let args = match Args::from_args(args) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    shoal_ipc::logging::init("vehicle", args.run.log_json);
    let span = tracing::info_span!("vehicle", vehicle_id = args.id);
    let _enter = span.enter();
    match run(&args, laws) {
        Ok(stats) => {
            announce(&FromChild::Stats(Box::new(ProcessStats::Vehicle(stats))));
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{:#}", e);
            eprintln!("error: vehicle {}: {:#}", args.id, e);
            let bad = e
                .chain()
                .any(|c| c.is::<BadArgs>() || c.is::<shoal_core::scenario::ScenarioError>());
            ExitCode::from(if bad { 2 } else { 1 })
        }
    }
}
