//! `shoal`: parse arguments, start logging, run, map the result to an exit code.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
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
