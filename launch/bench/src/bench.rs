//! Running `shoal bench` ([`bench()`]): the plan of cases, run round after round, the
//! sweep, export and cross-host cases, and the report; and the baselines' processes
//! ([`child_main`]).

use crate::options::{BenchChildArgs, BenchChildRole, BenchOptions};
use crate::records::Machine;
use anyhow::{Context, Result};
use serde::Serialize;
use shoal_base::error::BadInput;
use shoal_base::output::OutputDir;
use std::path::Path;
use std::time::Instant;

/// Marks a directory as written by `shoal bench` (also an interrupted one).
const MARKER: &str = ".shoal-bench";

/// Prepares `--out`: created if missing, replaced if it holds a previous (possibly
/// interrupted) bench run or is empty, refused otherwise.
fn prepare_out(path: &Path) -> Result<OutputDir> {
    let non_empty = std::fs::read_dir(path).is_ok_and(|mut d| d.next().is_some());
    if non_empty && !path.join("bench.json").exists() && !path.join(MARKER).exists() {
        return Err(BadInput(format!(
            "--out {}: not empty and not a previous bench directory",
            path.display()
        ))
        .into());
    }
    let out = OutputDir::prepare(path, true)?;
    out.write(MARKER, b"shoal bench results\n")?;
    Ok(out)
}

/// Runs `shoal bench` as `args` says.
pub fn bench(args: &BenchOptions) -> Result<()> {
    let started = Instant::now();
    let plan = crate::plan::plan(args)?;
    // The largest fleet decides the machine's limits (refused here, as `shoal run` refuses).
    if let Some(n) = plan.cases.iter().map(crate::plan::Case::n).max() {
        shoal_ipc::capacity::plan(n).map_err(|e| BadInput(format!("--n {n}: {e}")))?;
    }
    let out = prepare_out(&args.out)?;
    let mut dirs = crate::runners::CaseDirs::create(&out)?;
    let mut machine = Machine::probe();
    eprintln!(
        "shoal bench: {} cases on {} CPU(s) ({}); lockstep N = {:?}, steps {}, {} round(s); realtime {}, {:.0} s of timers; results in {}",
        plan.cases.len(),
        machine.nproc,
        machine.cpu_model,
        plan.ns,
        plan.ns
            .iter()
            .map(|&n| format!("{n}:{}", crate::plan::lockstep_steps(n, args.quick)))
            .collect::<Vec<_>>()
            .join(" "),
        args.rounds(),
        plan.realtime_label(),
        plan.timers_s(),
        out.path().display()
    );
    let mut records = crate::runners::run_plan(&plan, args, &mut dirs);
    let round_trips = crate::records::round_trips(&records);
    records.extend(round_trips);
    eprintln!("shoal bench: the sweep case");
    let sweep = crate::sweep_case::measure(&dirs.case_root.join("sweep"), args.quick)
        .map_err(|e| format!("{e:#}"));
    eprintln!("shoal bench: the MCAP export case");
    let export = crate::export_case::measure(&dirs.case_root.join("export"), args.quick)
        .map_err(|e| format!("{e:#}"));
    eprintln!("shoal bench: the cross-host cases");
    let hosts =
        crate::hosts_case::measure(&dirs.case_root.join("hosts"), args.quick, args.rounds())
            .map_err(|e| format!("{e:#}"));
    let wall_s = started.elapsed().as_secs_f64();
    machine.loadavg_end = crate::records::loadavg_1min();
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let extra = crate::report::Extra {
        sweep: &sweep,
        export: &export,
        hosts: &hosts,
    };
    crate::report::write_all(&out, &machine, &records, args, &command, wall_s, &extra)?;
    let failed = records.iter().filter(|r| r.error.is_some()).count()
        + usize::from(sweep.is_err())
        + usize::from(export.is_err())
        + usize::from(hosts.is_err());
    eprintln!(
        "shoal bench: done in {wall_s:.0} s; {} written{}",
        out.join("bench.md").display(),
        if failed > 0 {
            format!(" ({failed} case(s) FAILED, see bench.md)")
        } else {
            String::new()
        }
    );
    Ok(())
}

fn to_json(r: impl Serialize) -> Result<serde_json::Value> {
    serde_json::to_value(r).context("encoding the result")
}

/// Runs the baseline process that `args_json` (a [`BenchChildArgs`] as JSON) describes; a
/// process that measures prints its result as `result {json}` on stdout.
pub fn child_main(args_json: &str) -> Result<()> {
    let args: BenchChildArgs = serde_json::from_str(args_json).map_err(|e| {
        BadInput(format!(
            "shoal-bench-child: its argument is not BenchChildArgs: {e}"
        ))
    })?;
    // Die with the bench (also asked for by the parent before exec; kept for direct starts).
    shoal_ipc::process::set_death_signal(shoal_ipc::process::Signal::KILL)
        .context("PR_SET_PDEATHSIG")?;
    if let Some(cpu) = args.cpu {
        shoal_ipc::sched::pin_thread(0, cpu)
            .with_context(|| format!("sched_setaffinity to CPU {cpu}"))?;
    }
    let result = match args.role {
        BenchChildRole::UdsCoordinator => Some(to_json(crate::uds::coordinator(&args)?)?),
        BenchChildRole::UdsVehicle => {
            crate::uds::vehicle(&args)?;
            None
        }
        BenchChildRole::TimerFloor => Some(to_json(crate::timer::run(&args)?)?),
        #[cfg(feature = "zenoh")]
        BenchChildRole::ZenohPong => {
            shoal_bridge::ping_pong::pong(args.endpoint.as_deref().unwrap_or_default())?;
            None
        }
        #[cfg(feature = "zenoh")]
        BenchChildRole::ZenohPing => Some(to_json(shoal_bridge::ping_pong::ping(
            args.endpoint.as_deref().unwrap_or_default(),
            args.steps,
        )?)?),
        #[cfg(not(feature = "zenoh"))]
        BenchChildRole::ZenohPong | BenchChildRole::ZenohPing => {
            anyhow::bail!(shoal_bridge::handshake::without_zenoh(
                "the Zenoh round trip"
            ))
        }
    };
    if let Some(r) = result {
        let json = serde_json::to_string(&r).context("encoding the result")?;
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        writeln!(out, "result {json}").context("writing the result")?;
        out.flush().context("writing the result")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_is_refused_when_it_holds_other_files_and_replaced_when_it_holds_a_bench() {
        let dir = tempfile::tempdir().unwrap();
        let other = dir.path().join("other");
        std::fs::create_dir(&other).unwrap();
        std::fs::write(other.join("notes.txt"), "mine").unwrap();
        let e = prepare_out(&other).unwrap_err();
        assert_eq!(shoal_base::error::exit_code_for(&e), 2, "{e:#}");
        assert!(
            other.join("notes.txt").exists(),
            "a refused directory is left alone"
        );

        // Missing: created and marked.
        let bench = dir.path().join("bench");
        prepare_out(&bench).unwrap();
        assert!(bench.join(MARKER).exists());
        // A previous (maybe interrupted) bench: emptied, then marked again.
        std::fs::write(bench.join("stale.png"), "old").unwrap();
        prepare_out(&bench).unwrap();
        assert!(!bench.join("stale.png").exists());
        assert!(bench.join(MARKER).exists());
        // A finished bench from before the marker existed.
        std::fs::remove_file(bench.join(MARKER)).unwrap();
        std::fs::write(bench.join("bench.json"), "{}").unwrap();
        prepare_out(&bench).unwrap();
        assert!(!bench.join("bench.json").exists());
    }
}
