//! Each `shoal` command, carried out through the library: its options resolved once
//! (`crate::resolve`), the call, and what the command prints.

use crate::args::{Cli, Command, SweepCommand};
use shoal::{Error, LogFormat};
use std::io::Write;

/// Writes `text` to stdout; a reader that stops early (`shoal check big.toml | head`) is not
/// an error, nor a panic.
fn print(text: &str) -> Result<(), Error> {
    match std::io::stdout().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(Error::Failed(format!("writing to stdout: {e}")))
        }
        _ => Ok(()),
    }
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), Error> {
    let log_format = cli.log_format;
    match cli.command {
        Command::Run(args) => run_scenario(*args, log_format),
        Command::Join(args) => {
            shoal::join(&args.resolve(log_format).map_err(|e| Error::Input(e.0))?)
        }
        Command::Check { scenario, mode } => print(&shoal::check(&scenario, mode)?),
        Command::Model(args) => model(&args),
        Command::Bench(args) => Ok(shoal_bench::bench::bench(&args.resolve())?),
        Command::Clean => {
            let c = shoal::clean();
            print(&format!(
                "removed {} leftover(s) of dead runs ({} root dir(s), {} /dev/shm file(s) found)\n",
                c.removed, c.roots, c.shm_files
            ))
        }
        Command::Recover { dir } => {
            let outcome = shoal::recover(&dir)?;
            print(&outcome.summary.table(&outcome.out))
        }
        Command::Sweep(args) => match args.merge {
            Some(SweepCommand::Merge { dirs, out }) => shoal::merge_sweeps(&dirs, &out),
            None => {
                let (file, opts) = args.resolve().map_err(|e| Error::Input(e.0))?;
                let outcome = shoal::sweep(&file, &opts)?;
                eprintln!("{outcome}");
                Ok(())
            }
        },
        Command::Export { dir, mcap } => {
            if !mcap {
                return Err(Error::Input(
                    "shoal export: say which format (--mcap)".into(),
                ));
            }
            let stats = shoal::export_mcap(&dir)?;
            print(&format!(
                "{}: {} messages on {} channels, {} bytes\n",
                dir.join("run.mcap").display(),
                stats.messages,
                stats.channels,
                stats.bytes
            ))
        }
        Command::Report { dir } => print(&format!("{}\n", shoal::report(&dir)?.display())),
        Command::Plot { dir } => {
            let written = shoal::plot(&dir)?;
            print(
                &written
                    .iter()
                    .map(|p| format!("{}\n", p.display()))
                    .collect::<String>(),
            )
        }
        Command::Replay { dir, out, force } => {
            print(&format!("{}\n", shoal::replay(&dir, &out, force)?))
        }
    }
}

/// `shoal run`: the run, then its summary table unless `--quiet`.
/// `shoal model`: the report, and the turning figure when asked.
fn model(args: &crate::args::ModelArgs) -> Result<(), Error> {
    let entries = shoal::model(&args.model, args.cruise_mps)?;
    if let (Some(dir), Some(first)) = (&args.plot, entries.first()) {
        let reference = args
            .compare
            .as_deref()
            .map(|p| (args.compare_name.as_str(), p));
        for path in shoal::plot_turning(first, dir, reference)? {
            eprintln!("wrote {}", path.display());
        }
    }
    if args.json {
        print(&format!("{}\n", shoal::models_json(&entries)))
    } else {
        print(&shoal::describe_models(&entries))
    }
}

fn run_scenario(args: crate::args::RunArgs, log_format: LogFormat) -> Result<(), Error> {
    let (scenario, opts) = args.resolve(log_format)?;
    let outcome = shoal::run(&scenario, &opts)?;
    if opts.quiet {
        return Ok(());
    }
    print(&outcome.summary.table(&outcome.out))
}
