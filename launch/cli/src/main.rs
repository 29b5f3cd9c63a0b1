//! `shoal`, the one executable: the command line a user types, and every child process of a
//! run, chosen by the name it was started under (`shoal_base::programs::Program`).

mod args;
mod bench_args;
mod choice;
mod commands;
mod resolve;

use clap::Parser;
use shoal_base::programs::Program;
use std::ffi::OsString;
use std::process::ExitCode;

fn main() -> ExitCode {
    // First: a child of a launcher that is gone must not run on (see `shoal_ipc::parent`).
    if let Err(e) = shoal_ipc::parent::die_with_parent() {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let mut argv = std::env::args_os();
    let program = Program::of_argv0(&argv.next().unwrap_or_default());
    let rest: Vec<OsString> = argv.collect();
    match program {
        Program::Shoal => shoal_main(),
        Program::Vehicle => shoal_vehicle::process_main(&rest, &shoal::laws()),
        Program::Coordinator => shoal_coordinator::process_main(&rest, &shoal::laws()),
        Program::Floor => child_main(program, &rest, shoal_supervise::floor::child_main),
        Program::BenchChild => child_main(program, &rest, shoal_bench::bench::child_main),
    }
}

/// The command line: parse, start logging, run, map the result to an exit code.
fn shoal_main() -> ExitCode {
    let cli = args::Cli::parse();
    shoal_ipc::logging::init("shoal", cli.log_format == shoal::LogFormat::Json);
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// A measuring child (the futex floor's, the benchmark's): its one argument is its JSON.
fn child_main(
    program: Program,
    args: &[OsString],
    main: fn(&str) -> anyhow::Result<()>,
) -> ExitCode {
    shoal_ipc::logging::init(program.name(), false);
    let result = match args {
        [json] => json
            .to_str()
            .ok_or_else(|| anyhow::anyhow!("its argument is not UTF-8"))
            .and_then(main),
        _ => Err(anyhow::anyhow!(
            "expected one argument (its arguments as JSON), got {}",
            args.len()
        )),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let e = shoal::Error::from(e);
            eprintln!("error: {}: {e}", program.name());
            ExitCode::from(e.exit_code())
        }
    }
}
