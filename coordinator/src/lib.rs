//! The coordinator process: reads every vehicle's state board, runs the coordinator step
//! (Jacobi transform, shape control (43), center tracking (44), `U = Phi^-1 F`) with the same
//! `shoal-core` function as the in-process mode, writes every vehicle's command on the command
//! board once per tick, and logs `formation.csv` records.
//!
//! [`run`] is the shell: it opens the ports, the row file and the launcher's channel, and
//! hands them as a [`io::ProcessIo`] to the [`coordinator::Coordinator`] loop of the timing
//! mode (`lockstep`, `realtime`); the fleet's bookkeeping is [`membership::Membership`]. The
//! decisions are made against the [`io::CoordinatorIo`] trait and unit-tested with a fake fleet.
//!
//! Faults: a vehicle whose process exits is noticed through a pidfd (the pid travels in its
//! state messages) within a millisecond: the launcher rings the lockstep gate when a child
//! exits, which wakes the coordinator to poll; one that stops publishing (hung, SIGSTOP) is noticed
//! by a deadline on its messages. Lost vehicles are excluded and the survivors keep their slots
//! ([`shoal_core::formation::FormationController::for_survivors`]); a vehicle that publishes
//! fresh states again (restarted, or continued after SIGSTOP) rejoins. A restarted coordinator
//! picks up the fleet where it is (lockstep: a SYNC rendezvous at a tick ahead of every vehicle).

pub mod coordinator;
pub mod io;
mod lockstep;
pub mod membership;
mod process;
mod realtime;
pub mod replay;
#[cfg(test)]
mod testing;

use anyhow::{Context, Result};
use coordinator::Coordinator;
use io::ProcessIo;
use shoal_core::bounds::StateBounds;
use shoal_core::law::Laws;
use shoal_core::scenario::Scenario;
use shoal_ipc::control::{announce, Control, FromChild, MisbehaveKind, StartError, Timing};
use shoal_ipc::protocol::{CoordinatorPorts, IpcNamespace};
use shoal_ipc::rowfile::RowFile;
use shoal_ipc::sched;
use std::time::Duration;

pub use process::process_main;
pub use shoal_ipc::control::CoordinatorArgs as Args;
pub use shoal_ipc::stats::CoordinatorStats as Stats;

/// Bad arguments (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadArgs(pub String);

/// Bytes of `ticks` records of `bytes` each (saturating).
fn room(ticks: u64, bytes: usize) -> usize {
    usize::try_from(ticks)
        .unwrap_or(usize::MAX)
        .saturating_mul(bytes)
}

/// Runs the coordinator to the end of the scenario (or a stop), flying the scenario's law
/// from `laws`.
pub fn run(args: &Args, laws: &Laws) -> Result<Stats> {
    let sc = Scenario::load(&args.run.scenario)?;
    let law = laws.build(&sc)?;
    if !(args.run.time_scale.is_finite() && args.run.time_scale > 0.0) {
        return Err(BadArgs(format!("--time-scale {}: must be > 0", args.run.time_scale)).into());
    }
    if let Some(m) = args.misbehave {
        if !matches!(m.kind, MisbehaveKind::Nan | MisbehaveKind::Inf) {
            return Err(BadArgs(format!(
                "--misbehave {m}: the coordinator's fixture sends nan or inf commands only"
            ))
            .into());
        }
    }
    let mut rejoin_at = Vec::with_capacity(args.rejoin_at.len());
    for r in &args.rejoin_at {
        if r.vehicle_id == 0 || r.vehicle_id as usize > sc.n() {
            return Err(BadArgs(format!(
                "--rejoin-at {r}: the scenario's vehicles are 1..={}",
                sc.n()
            ))
            .into());
        }
        rejoin_at.push((r.vehicle_id as usize - 1, r.t_s));
    }
    rejoin_at.sort_by(|a, b| a.1.total_cmp(&b.1));
    let control = Control::from_stdin()?;
    let ns = IpcNamespace {
        prefix: args.run.prefix.clone(),
        root: args.run.root.clone(),
    };
    let ports = CoordinatorPorts::open(
        &ns,
        sc.n(),
        args.run.incarnation,
        StateBounds::of(&sc),
        sc.placement,
    )
    .context("opening the coordinator's iceoryx2 ports")?;
    // The values, not their text: the launcher formats them when it merges the parts.
    let layout = sc.formation_layout();
    let mut rows = RowFile::append_formation_records_to(&args.run.rows, layout)
        .with_context(|| format!("creating {}", args.run.rows.display()))?;
    // Room for the whole run now, not in a tick (see `RowFile::reserve`).
    let ticks = sc.steps / sc.control_steps + 1;
    rows.reserve(room(ticks, layout.bytes()))
        .with_context(|| format!("reserving room in {}", args.run.rows.display()))?;
    // Realtime: what each tick consumed, for `shoal replay` (lockstep runs replay themselves).
    let mut ticks = match args.run.timing {
        Timing::Realtime if !args.run.no_replay_record => {
            let path = shoal_ipc::rowfile::ticks_path(&args.run.rows);
            let tick_layout = shoal_core::record::TickLayout { n: sc.n() };
            let mut t = RowFile::append_tick_records_to(&path, tick_layout)
                .with_context(|| format!("creating {}", path.display()))?;
            t.reserve(room(ticks, tick_layout.bytes()))
                .with_context(|| format!("reserving room in {}", path.display()))?;
            Some(t)
        }
        _ => None,
    };
    announce(&FromChild::Ready);
    let t0_ns = match control.wait_start(Duration::from_secs(120)) {
        Ok(t0) => t0,
        Err(StartError::Stopped) => {
            return Ok(Stats {
                stopped_early: true,
                ..Default::default()
            })
        }
        Err(e) => return Err(e.into()),
    };
    let period_s = sc.dt_s / args.run.time_scale;
    let hang = Duration::from_secs_f64(match (args.hang_deadline_ms, args.run.timing) {
        (Some(ms), _) => ms / 1e3,
        (None, Timing::Lockstep) => 0.25,
        (None, Timing::Realtime) => (3.0 * period_s).max(0.050),
    });
    let io = ProcessIo {
        ports,
        rows: &mut rows,
        ticks: ticks.as_mut(),
        control: &control,
        pidfds: (0..sc.n()).map(|_| None).collect(),
        misbehave: args.misbehave.map(|m| (m, Vec::new())),
    };
    let mut c = Coordinator::new(&sc, law, io, args.run.incarnation, hang);
    c.report_at = args.report_at.clone();
    c.report_at.sort_by(f64::total_cmp);
    c.rejoin_at = rejoin_at;
    c.pauses = args.pause.iter().map(|p| (p.from_s, p.to_s)).collect();
    c.pauses.sort_by(|a, b| a.0.total_cmp(&b.0));
    c.rendezvous_at = args.rendezvous_at;
    c.period_s = period_s;
    match args.run.timing {
        Timing::Lockstep => c.lockstep()?,
        Timing::Realtime => {
            // Same scheduling as the vehicles: a SCHED_FIFO fleet would otherwise starve a
            // normally scheduled coordinator on a shared CPU.
            sched::prepare_periodic();
            c.realtime(t0_ns)?;
        }
    }
    let stats = c.stats;
    rows.finish()
        .with_context(|| format!("closing {}", args.run.rows.display()))?;
    if let Some(t) = ticks {
        t.finish().context("closing the replay record")?;
    }
    Ok(stats)
}
