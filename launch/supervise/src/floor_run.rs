//! Starting and measuring the futex floor ([`crate::floor`]): N + 1 processes of this
//! executable (`shoal-floor`) placed as asked, their ticks per second, tick-time percentiles
//! and CPU time. `--pin auto`'s probe ([`ticks_per_s`]) and `shoal bench`'s floor cases
//! ([`measure`]) both run it so.

use crate::floor::{create_page, FloorArgs, FloorRole, TickLoop};
use anyhow::{bail, Context, Result};
use shoal_base::children::{ChildSet, Spawn};
use shoal_base::placement::Pin;
use shoal_base::programs::{Program, Programs};
use shoal_ipc::percentiles::Percentiles;
use std::os::fd::AsRawFd;
use std::path::Path;
use std::time::Duration;

/// What a floor run measured.
#[derive(Debug, Clone)]
pub struct FloorRun {
    /// Measured ticks.
    pub ticks: u64,
    /// Ticks per wall second.
    pub ticks_per_s: f64,
    /// Tick-to-tick wall time.
    pub tick_us: Percentiles,
    /// User + system CPU time of the floor's processes, s.
    pub cpu_s: f64,
}

/// The CPU of floor process `index` (0: the coordinator) placed as `pin` says: every process
/// on the last CPU (`one-cpu`), left to the scheduler (`none`, `auto`), or the coordinator
/// on CPU 0 and the vehicles round-robin over the CPUs (`spread`).
fn cpu_of(pin: Pin, index: usize) -> Option<usize> {
    match pin {
        Pin::Auto | Pin::None => None,
        Pin::OneCpu | Pin::Spread => pin.cpu_for(index),
    }
}

/// Runs the floor of `n` vehicles for ticks 0..=`steps`, placed as `pin` says, its logs in
/// `logs`; fails past `timeout` or when a process fails (named, with its last log line).
pub fn measure(n: usize, steps: u64, pin: Pin, logs: &Path, timeout: Duration) -> Result<FloorRun> {
    let page = create_page()?;
    let program = Programs::this_executable().path(Program::Floor)?;
    let command = |id: usize| -> Result<std::process::Command> {
        let args = FloorArgs {
            role: if id == 0 {
                FloorRole::Coordinator
            } else {
                FloorRole::Vehicle
            },
            n,
            steps,
            id,
            shm_fd: page.as_raw_fd(),
            cpu: cpu_of(pin, id),
        };
        let mut cmd = program.command();
        cmd.env("RUST_LOG", "warn")
            .arg(serde_json::to_string(&args).context("encoding the floor's arguments")?);
        Ok(cmd)
    };
    let (result, cpu_s) = run_tick_loop(n, (logs, "floor"), timeout, &command)?;
    drop(page);
    Ok(FloorRun {
        ticks: result.ticks,
        ticks_per_s: result.ticks as f64 / result.loop_wall_s,
        tick_us: result.tick_us,
        cpu_s,
    })
}

/// Runs a lockstep baseline of `n` vehicles: its coordinator (`command(0)`) and, once that
/// said `ready`, its vehicles (`command(1..=n)`), each logging in `logs` under `label`; waits
/// for the coordinator's `result {json}` within `timeout`. Returns the coordinator's
/// [`TickLoop`] (at least one tick) and the CPU time of the processes, s. A process that
/// fails is named with the last line of its log. (The futex floor, and the benchmark's
/// Unix-socket baseline.)
pub fn run_tick_loop(
    n: usize,
    (logs, label): (&Path, &str),
    timeout: Duration,
    command: &dyn Fn(usize) -> Result<std::process::Command>,
) -> Result<(TickLoop, f64)> {
    let cpu_before_s = shoal_ipc::process::children_cpu_s();
    let mut set = ChildSet::new();
    let mut how = Spawn::new(
        format!("{label} coordinator"),
        logs.join(format!("{label}-coordinator.log")),
    );
    how.stdout_lines = true;
    let coordinator = set.spawn(command(0)?, how)?;
    set.expect_line(coordinator, "ready", Duration::from_secs(30))
        .map_err(|e| set.with_log_tail(coordinator, e))?;
    for id in 1..=n {
        let log = logs.join(format!("{label}-vehicle-{id}.log"));
        set.spawn(
            command(id)?,
            Spawn::new(format!("{label} vehicle {id}"), log),
        )?;
    }
    let result = set
        .expect_line(coordinator, "result", timeout)
        .map_err(|e| set.with_log_tail(coordinator, e))?;
    set.wait_all(Duration::from_secs(30))?;
    drop(set);
    let cpu_s = shoal_ipc::process::children_cpu_s() - cpu_before_s;
    let result: TickLoop = serde_json::from_str(&result)
        .with_context(|| format!("parsing the {label} coordinator's result"))?;
    if result.ticks == 0 || result.loop_wall_s <= 0.0 {
        bail!("the {label} coordinator measured no ticks");
    }
    Ok((result, cpu_s))
}

/// The floor's ticks per second for a fleet of `n` over `steps` ticks placed as `pin` says:
/// what `--pin auto`'s probe compares.
pub fn ticks_per_s(n: usize, steps: u64, pin: Pin) -> Result<f64> {
    let scratch = tempfile::tempdir().context("creating the probe's scratch directory")?;
    Ok(measure(n, steps, pin, scratch.path(), Duration::from_secs(30))?.ticks_per_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_cpu_puts_every_floor_process_on_the_last_cpu_and_spread_deals_them_out() {
        let cpus = shoal_ipc::sched::cpus();
        assert_eq!(cpu_of(Pin::OneCpu, 0), Some(cpus - 1));
        assert_eq!(cpu_of(Pin::OneCpu, 5), Some(cpus - 1));
        assert_eq!(cpu_of(Pin::Spread, 0), Some(0));
        assert_eq!(cpu_of(Pin::Spread, 1), Some(1 % cpus));
        assert_eq!(cpu_of(Pin::None, 1), None);
        assert_eq!(cpu_of(Pin::Auto, 1), None);
    }
}
