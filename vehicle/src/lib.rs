//! The vehicle process: one AUV. It owns its state, writes it on its state board, reads its
//! command from the coordinator's board, runs the orientation loop and integrates its dynamics
//! with exactly the `shoal-core` functions the in-process mode uses, and appends its own rows
//! to its part of `trajectory.csv`.
//!
//! [`run`] is the shell: it opens the ports, the row file and the launcher's channel, and
//! hands them as a [`io::ProcessIo`] to the [`vehicle::Vehicle`] loop of the timing mode
//! (`lockstep`, `realtime`), whose decisions are made against the [`io::VehicleIo`] trait and
//! unit-tested with a fake world. [`replay`] replays a realtime run's vehicle from its record.

pub mod io;
mod lockstep;
mod process;
mod realtime;
pub mod replay;
#[cfg(test)]
mod testing;
pub mod vehicle;

use anyhow::{Context, Result};
use io::ProcessIo;
use shoal_core::bounds::StateBounds;
use shoal_core::law::{Laws, Orders};
use shoal_core::onboard::picture::Picture;
use shoal_core::record;
use shoal_core::scenario::ControlPlacement;
use shoal_core::scenario::Scenario;
use shoal_core::vehicle::VehicleCore;
use shoal_ipc::control::{announce, Control, FromChild, StartError, Timing};
use shoal_ipc::protocol::{IpcNamespace, VehiclePorts};
use shoal_ipc::rowfile::{last_trajectory_row, RowFile};
use shoal_ipc::sched;
use std::time::Duration;
use vehicle::{Onboard, Vehicle};

pub use process::process_main;
pub use shoal_ipc::control::VehicleArgs as Args;
pub use shoal_ipc::stats::VehicleStats as Stats;

/// Bad arguments (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadArgs(pub String);

/// Runs the vehicle process to the end of the scenario (or a stop); a vehicle that flies the
/// law itself (`placement = "vehicle"`) builds the scenario's from `laws`.
pub fn run(args: &Args, laws: &Laws) -> Result<Stats> {
    let mut sc = Scenario::load(&args.run.scenario)?;
    let n = sc.n();
    let spec = sc
        .vehicles
        .get((args.id as usize).wrapping_sub(1))
        .ok_or_else(|| {
            BadArgs(format!(
                "--id {}: the scenario's vehicles are 1..={n}",
                args.id
            ))
        })?;
    let mut core = VehicleCore::new(spec);
    // Fleet-wide bounds and the picture of the fleet first, then this process keeps its own
    // vehicle only.
    let bounds = StateBounds::of(&sc);
    let onboard = match sc.placement {
        ControlPlacement::Coordinator => None,
        ControlPlacement::Vehicle => Some(Onboard {
            picture: Picture::new(&sc, args.id as usize - 1),
            law: laws.build(&sc)?,
            orders: Orders::default(),
        }),
    };
    sc.keep_only_vehicle(args.id);
    let sc = sc;
    if !(args.run.time_scale.is_finite() && args.run.time_scale > 0.0) {
        return Err(BadArgs(format!("--time-scale {}: must be > 0", args.run.time_scale)).into());
    }
    let control = Control::from_stdin()?;
    let ns = IpcNamespace {
        prefix: args.run.prefix.clone(),
        root: args.run.root.clone(),
    };
    let mut ports = VehiclePorts::open(&ns, n, args.id, args.run.incarnation, bounds)
        .context("opening the vehicle's iceoryx2 ports")?;
    if onboard.is_some() {
        ports.hear_medium();
    }
    // A restarted vehicle continues its own file from where its last logged row took it (its
    // state integrated over that row's step with that row's inputs, as its predecessor did).
    let resumed = if args.run.incarnation > 0 {
        last_trajectory_row(&args.run.rows)
    } else {
        None
    };
    if let Some(row) = &resumed {
        core.resume_after(row, &sc);
    }
    let mut rows = if args.run.incarnation > 0 {
        RowFile::append_records_to(&args.run.rows)
    } else {
        RowFile::create_records(&args.run.rows)
    }
    .with_context(|| format!("opening {}", args.run.rows.display()))?;
    // Room for the whole run now, not in a tick (see `RowFile::reserve`).
    rows.reserve(record::trajectory_bytes(sc.steps + 1))
        .with_context(|| format!("reserving room in {}", args.run.rows.display()))?;
    // Start-up's garbage (the scenario's text and document) is not kept resident for the run.
    shoal_ipc::memory::trim_heap();
    announce(&FromChild::Ready);
    let t0_ns = match control.wait_start(Duration::from_secs(120)) {
        Ok(t0) => t0,
        Err(StartError::Stopped) => {
            return Ok(Stats {
                vehicle_id: args.id,
                stopped_early: true,
                ..Default::default()
            })
        }
        Err(e) => return Err(e.into()),
    };
    let io = ProcessIo {
        ports,
        rows: &mut rows,
        control: &control,
        coordinator: None,
        misbehave: args.misbehave.map(|m| (m, n)),
    };
    let mut v = Vehicle::new(&sc, io, core, args.run.incarnation);
    v.onboard = onboard;
    v.period = Duration::from_secs_f64(sc.dt_s / args.run.time_scale);
    v.deadline = Duration::from_secs_f64(match (args.coordinator_deadline_ms, args.run.timing) {
        (Some(ms), _) => ms / 1e3,
        (None, Timing::Lockstep) => 0.75,
        (None, Timing::Realtime) => (3.0 * sc.control_period_s() / args.run.time_scale).max(0.050),
    });
    v.resumed_at = resumed.map(|row| row.t_s);
    match args.run.timing {
        Timing::Lockstep => v.lockstep()?,
        Timing::Realtime => {
            sched::prepare_periodic();
            v.realtime(t0_ns)?;
        }
    }
    let stats = v.stats;
    rows.finish()
        .with_context(|| format!("closing {}", args.run.rows.display()))?;
    Ok(stats)
}
