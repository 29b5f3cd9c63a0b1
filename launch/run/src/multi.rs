//! Lockstep or realtime: N vehicle processes and a coordinator ([`run_multi`]). Errors before
//! the start (a child that cannot start or connect) leave no CSV; after the start, whatever
//! the processes wrote is merged into the results, even when the run failed or was
//! interrupted.

use crate::checked::Checked;
use crate::child_specs::{lay_out_parts, ChildSpecs, PartsLayout};
use crate::finish::ExecutionEnd;
use crate::options::{How, RunOptions};
use crate::progress::RunProgress;
use anyhow::{Context, Result};
use shoal_base::children::{describe, last_line};
use shoal_base::error::Interrupted;
use shoal_base::mode::Mode;
use shoal_base::output::OutputDir;
use shoal_bridge::handshake::RunInfo;
use shoal_bridge::CoordinatorHost;
use shoal_core::event::Event;
use shoal_core::faults::{Fault, Target};
use shoal_core::scenario::Scenario;
use shoal_ipc::control::ToChild;
use shoal_records::summary::{FleetMemory, ProcessEntry};
use shoal_supervise::event_log::EventLog;
use shoal_supervise::fleet::{Fleet, Outcome, SpecFactory};
use shoal_supervise::plan::Plan;
use std::time::{Duration, Instant};

/// Runs `sc` as a fleet of processes into `out` (see the module doc).
pub fn run_multi(
    sc: &Scenario,
    out: &OutputDir,
    (opts, checked, how): (&RunOptions, &Checked, &How),
    progress: &RunProgress,
) -> Result<ExecutionEnd> {
    shoal_base::signals::install_signal_handlers()?;
    let layout = lay_out_parts(out.path(), how, sc)?;
    let cpu_before = shoal_ipc::process::children_cpu_s();
    let mut fleet = Fleet::new()?;
    let ns = fleet.ns.clone();
    let specs = ChildSpecs::new(&layout, opts, how, &ns)?;
    let make_spec = |role: Target, incarnation: u32, faults: &[Fault], at: Option<f64>| {
        specs.spec(role, incarnation, faults, at)
    };
    let spawn_started = Instant::now();
    // A fleet across hosts: the bridge stands in for the remote vehicles from the start.
    let mut bridge = match &checked.remote {
        Some(r) => Some(CoordinatorHost::start(
            r,
            sc,
            &fleet.ns,
            &RunInfo {
                mode: opts.mode,
                time_scale: opts.time_scale,
                coordinator_deadline_ms: opts.coordinator_deadline_ms,
                replay_record: opts.replay_record,
                t0_coordinator_ns: None,
            },
        )?),
        None => None,
    };
    let bridge_pin = bridge.as_ref().and_then(|_| {
        shoal_supervise::affinity::pin_bridge_with_fleet(std::process::id() as i32, how.pin)
    });
    if let Err(e) = connect(sc, &mut fleet, &make_spec, checked, bridge.as_ref()) {
        // Nothing ran: no part holds a row (a full disk, a full /dev/shm, a missing binary),
        // so none is left to look like a run to recover.
        drop(fleet);
        let _ = std::fs::remove_dir_all(&layout.parts);
        return Err(e);
    }
    let startup_s = spawn_started.elapsed().as_secs_f64();
    tracing::debug!(startup_s, n = sc.n(), "every process connected");
    let memory = measure_memory(&fleet);
    let t0_ns = shoal_ipc::clock::monotonic_ns() + shoal_ipc::sched::start_lead_ns(sc.n());
    if let Some(b) = &bridge {
        b.start_fleet(t0_ns)?;
    }
    fleet.broadcast(ToChild::Start { t0_ns });
    let mut log = EventLog::new(t0_ns);
    let mut plan = fault_plan(opts, &checked.faults, t0_ns);
    let follow = layout.formation_part(0);
    let outcome = fleet.supervise(&mut plan, &mut log, &make_spec, || {
        progress.follow_rows_file(&follow)
    });
    let processes = process_entries(&fleet);
    let coordinator_failed = coordinator_failure(&fleet);
    drop(plan);
    if let Some(b) = bridge.as_mut() {
        b.stop_relay();
    }
    drop(fleet);
    let children_cpu_s = Some(shoal_ipc::process::children_cpu_s() - cpu_before);
    // The remote vehicles' rows and events, from their hosts.
    let fetched = match bridge.as_mut() {
        Some(b) => b.collect(&layout.parts, t0_ns),
        None => Ok(Vec::new()),
    };
    if let Some(b) = bridge.take() {
        b.close();
    }
    drop(bridge_pin);
    let fetched = fetched.map(|events| log.entries.extend(events));
    let events = gather(sc, out, &layout, (opts, how), log)?;
    let outcome = match (outcome, coordinator_failed) {
        (Outcome::Interrupted, _) => Err(Interrupted.into()),
        (Outcome::Completed, Some(msg)) => Err(anyhow::anyhow!(msg)),
        (Outcome::Completed, None) => fetched,
    };
    Ok(ExecutionEnd {
        outcome,
        processes,
        children_cpu_s,
        events,
        startup_s: Some(startup_s),
        memory: Some(memory),
        recovered: false,
    })
}

/// Starts the coordinator and this host's vehicles and waits until every one has connected
/// (and, across hosts, every remote vehicle has joined).
fn connect(
    sc: &Scenario,
    fleet: &mut Fleet,
    make_spec: &SpecFactory<'_>,
    checked: &Checked,
    bridge: Option<&CoordinatorHost>,
) -> Result<()> {
    let connect_deadline = Duration::from_secs(10) + Duration::from_millis(50 * sc.n() as u64);
    let remote_ids = checked.remote.as_ref().map_or(&[][..], |r| &r.remote[..]);
    fleet.spawn(make_spec(Target::Coordinator, 0, &checked.faults, None))?;
    for v in sc
        .vehicles
        .iter()
        .filter(|v| !remote_ids.contains(&v.vehicle_id))
    {
        fleet.spawn(make_spec(Target::Vehicle(v.vehicle_id), 0, &[], None))?;
    }
    fleet.wait_ready(connect_deadline)?;
    if let Some(b) = bridge {
        b.wait_joined(&sc.source)?;
    }
    Ok(())
}

/// The processes' memory once all are ready, before the first tick, so that reading N
/// processes' maps (~0.1 s at N = 1024) lands in no tick; start-up is over and the run's rows
/// are already reserved.
fn measure_memory(fleet: &Fleet) -> FleetMemory {
    let pids_of = |coordinator: bool| -> Vec<i32> {
        fleet
            .procs
            .iter()
            .filter(|p| (p.spec.role == Target::Coordinator) == coordinator)
            .map(|p| p.pid)
            .collect()
    };
    FleetMemory::measure(&pids_of(false), &pids_of(true))
}

/// The plan of the run's faults and restarts, timed for its mode.
fn fault_plan(opts: &RunOptions, faults: &[Fault], t0_ns: u64) -> Plan {
    let plan = Plan::new(
        faults.to_vec(),
        opts.restart_vehicles,
        opts.restart_coordinator,
    );
    if opts.mode == Mode::Realtime {
        let ahead = Duration::from_nanos(t0_ns.saturating_sub(shoal_ipc::clock::monotonic_ns()));
        plan.realtime(Instant::now() + ahead, opts.time_scale)
    } else {
        // Frozen long enough for the vehicles to notice (twice their deadline, 750 ms).
        let deadline_s = opts.coordinator_deadline_ms.map_or(0.75, |ms| ms / 1e3);
        plan.lockstep(Duration::from_secs_f64(2.0 * deadline_s))
    }
}

/// Each process with its final counters, in spawn order.
fn process_entries(fleet: &Fleet) -> Vec<ProcessEntry> {
    fleet
        .procs
        .iter()
        .map(|p| ProcessEntry {
            process: p.spec.role,
            pid: p.pid,
            stats: p.stats.clone(),
        })
        .collect()
}

/// Why the run did not complete, if its coordinator's last incarnation did not finish.
fn coordinator_failure(fleet: &Fleet) -> Option<String> {
    fleet
        .procs
        .iter()
        .rev()
        .find(|p| p.spec.role == Target::Coordinator)
        .filter(|p| !p.exit.is_some_and(|s| s.success()))
        .map(|p| {
            format!(
                "the coordinator did not finish ({}): {}",
                describe(p.exit),
                last_line(&p.spec.log)
            )
        })
}

/// Merges the processes' parts into the results, writes `events.jsonl`, and keeps a realtime
/// run's parts as its replay record (removes them otherwise). Returns the run's events.
fn gather(
    sc: &Scenario,
    out: &OutputDir,
    layout: &PartsLayout,
    (opts, how): (&RunOptions, &How),
    mut log: EventLog,
) -> Result<Vec<Event>> {
    let parts = &layout.parts;
    shoal_records::merge::merge_parts(out, parts, sc).with_context(|| {
        format!(
            "making the results (every row is kept in {}: once there is room, `shoal recover {}` makes them)",
            parts.display(),
            out.path().display()
        )
    })?;
    log.finish();
    let jsonl = log.jsonl().context("serialising events.jsonl")?;
    out.write("events.jsonl", jsonl.as_bytes())?;
    // A realtime run keeps what its processes consumed: `shoal replay` re-runs it from there.
    if how.mode == Mode::Realtime && opts.replay_record {
        crate::replay::keep_record(sc, out.path(), parts)?;
    } else {
        std::fs::remove_dir_all(parts).context("removing the parts directory")?;
    }
    Ok(log.entries)
}
