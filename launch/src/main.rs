//! `shoal`: parse arguments, start logging, run, map the result to an exit code.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    // First: a `shoal` the bench started must not outlive it (see `shoal_ipc::parent`).
    if let Err(e) = shoal_ipc::parent::die_with_parent() {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let cli = shoal_launch::cli::Cli::parse();
    shoal_ipc::logging::init(
        "shoal",
        cli.log_format == shoal_launch::cli::LogFormat::Json,
    );
    match shoal_launch::main_with(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let msg = format!("{e:#}");
            eprintln!("error: {}", msg.replace('\n', " "));
            ExitCode::from(shoal_launch::exit_code_for(&e))
        }
    }
}
