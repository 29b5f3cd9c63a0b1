//! `shoal bench`: lockstep and realtime benchmarks of Shoal's exchange against baselines,
//! measured side by side in one run (issue "Latency and timing benchmarks").
//!
//! Lockstep, for each N: Shoal's real iceoryx2 path (`shoal run --mode lockstep`), a
//! Unix-domain-socket baseline of the same exchange (`uds`), the futex floor (`floor`) pinned
//! to one CPU and unpinned, and in-process (`sim::run_in_process`, no IPC). The N = 1 cases are
//! the 1:1 round trip. Realtime: wake-up lateness (jitter) and missed deadlines of
//! `shoal run --mode realtime` at 100 Hz and 1 kHz, beside the timer floor (`timer`: the same
//! schedules with no work and no IPC). Results: `bench.json`, `bench.md` and CDF
//! plots in `--out` (`report`).
//!
//! The baselines' processes are `shoal bench-child ROLE ...` of the running executable
//! ([`child_main`]); every process is killed and reaped on every path (`crate::children::ChildSet`).
//!
//! The pieces: `args` (the command lines, [`BenchArgs`] and [`ChildArgs`]), `plan` (which
//! cases run, with how many steps), `runners` (running a plan round after round, and one case
//! of each kind), `records` (what a case records and the derivations between records:
//! pooling, median round, slow loop, round trip), `progress` (stderr), `report` (the
//! outputs); the transports: `iox` (Shoal's real path, through `shoal run`), `uds`, `floor`,
//! `timer`; `scaling` (the figure of vehicle-steps/s against N); `export` (the MCAP export case: `run.mcap` of the 300 s triangle, timed and sized);
//! `sweep` (the sweep case: a 100-run hexagon sweep on one thread and on every CPU
//! against the in-process run alone); and `procs` (spawning and reaping the helper processes). This file ties them
//! together: [`bench_main`] and [`child_main`].

mod args;
mod cdf;
mod export;
mod floor;
mod hosts;
mod iox;
mod plan;
mod procs;
mod progress;
mod records;
mod report;
mod runners;
mod scaling;
mod sweep;
mod timer;
mod uds;

pub use args::{BenchArgs, ChildArgs};
pub use runners::floor_ticks_per_s;

use anyhow::{bail, Context, Result};
use records::Machine;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// Marks a directory as written by `shoal bench` (also an interrupted one).
const MARKER: &str = ".shoal-bench";

/// Prepares `--out`: created if missing, replaced if it holds a previous (possibly
/// interrupted) bench run or is empty, refused otherwise.
fn prepare_out(path: &Path) -> Result<crate::output::OutputDir> {
    let non_empty = std::fs::read_dir(path).is_ok_and(|mut d| d.next().is_some());
    if non_empty && !path.join("bench.json").exists() && !path.join(MARKER).exists() {
        return Err(crate::BadInput(format!(
            "--out {}: not empty and not a previous bench directory",
            path.display()
        ))
        .into());
    }
    let out = crate::output::OutputDir::prepare(path, true)?;
    out.write(MARKER, b"shoal bench results\n")?;
    Ok(out)
}

/// Runs `shoal bench`.
pub fn bench_main(args: &BenchArgs) -> Result<()> {
    let started = Instant::now();
    let plan = plan::plan(args)?;
    // The largest fleet decides the machine's limits (refused here, as `shoal run` refuses).
    if let Some(n) = plan.cases.iter().map(plan::Case::n).max() {
        shoal_ipc::capacity::plan(n).map_err(|e| crate::BadInput(format!("--n {n}: {e}")))?;
    }
    let out = prepare_out(&args.out)?;
    let mut dirs = runners::CaseDirs::create(&out)?;
    let mut machine = Machine::probe();
    eprintln!(
        "shoal bench: {} cases on {} CPU(s) ({}); lockstep N = {:?}, steps {}, {} round(s); realtime {}, {:.0} s of timers; results in {}",
        plan.cases.len(),
        machine.nproc,
        machine.cpu_model,
        plan.ns,
        plan.ns
            .iter()
            .map(|&n| format!("{n}:{}", plan::lockstep_steps(n, args.quick)))
            .collect::<Vec<_>>()
            .join(" "),
        args.rounds(),
        plan.realtime_label(),
        plan.timers_s(),
        out.path().display()
    );
    let mut records = runners::run_plan(&plan, args, &mut dirs);
    let round_trips = records::round_trips(&records);
    records.extend(round_trips);
    eprintln!("shoal bench: the sweep case");
    let sweep =
        sweep::measure(&dirs.case_root.join("sweep"), args.quick).map_err(|e| format!("{e:#}"));
    eprintln!("shoal bench: the MCAP export case");
    let export =
        export::measure(&dirs.case_root.join("export"), args.quick).map_err(|e| format!("{e:#}"));
    eprintln!("shoal bench: the cross-host cases");
    let hosts = hosts::measure(&dirs.case_root.join("hosts"), args.quick, args.rounds())
        .map_err(|e| format!("{e:#}"));
    let wall_s = started.elapsed().as_secs_f64();
    machine.loadavg_end = records::loadavg_1min();
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let extra = report::Extra {
        sweep: &sweep,
        export: &export,
        hosts: &hosts,
    };
    report::write_all(&out, &machine, &records, args, &command, wall_s, &extra)?;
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

/// Runs one baseline child process.
pub fn child_main(args: &ChildArgs) -> Result<()> {
    // Die with the bench (also set by the parent before exec; kept for direct starts).
    rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::KILL))
        .context("PR_SET_PDEATHSIG")?;
    if let Some(cpu) = args.cpu {
        procs::pin_to_cpu(cpu)?;
    }
    let result = match args.role.as_str() {
        "uds-coordinator" => Some(to_json(uds::coordinator(args)?)?),
        "uds-vehicle" => {
            uds::vehicle(args)?;
            None
        }
        "floor-coordinator" => Some(to_json(floor::coordinator(args)?)?),
        "floor-vehicle" => {
            floor::vehicle(args)?;
            None
        }
        "timer-floor" => Some(to_json(timer::run(args)?)?),
        #[cfg(feature = "zenoh")]
        "zenoh-pong" => {
            hosts::pong(args.endpoint.as_deref().unwrap_or_default())?;
            None
        }
        #[cfg(feature = "zenoh")]
        "zenoh-ping" => Some(to_json(hosts::ping(
            args.endpoint.as_deref().unwrap_or_default(),
            args.steps,
        )?)?),
        other => bail!(crate::BadInput(format!(
            "bench-child: unknown role `{other}` (uds-coordinator, uds-vehicle, floor-coordinator, floor-vehicle, timer-floor)"
        ))),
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
        assert_eq!(crate::exit_code_for(&e), 2, "{e:#}");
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
