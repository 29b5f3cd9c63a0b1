//! The coordinator process: reads every vehicle's state board, runs the coordinator step
//! (Jacobi transform, shape control (43), center tracking (44), `U = Phi^-1 F`) with the same
//! `shared` function as the in-process mode, writes every vehicle's command on the command
//! board once per tick, and writes `formation.csv` rows.
//!
//! Faults: a vehicle whose process exits is noticed through a pidfd (the pid travels in its
//! state messages) within a millisecond: the launcher rings the lockstep gate when a child
//! exits, which wakes the coordinator to poll; one that stops publishing (hung, SIGSTOP) is noticed
//! by a deadline on its messages. Lost vehicles are excluded and the survivors keep their slots
//! ([`shoal_core::formation::FormationController::for_survivors`]); a vehicle that publishes
//! fresh states again (restarted, or continued after SIGSTOP) rejoins. A restarted coordinator
//! picks up the fleet where it is (lockstep: a SYNC rendezvous at a tick ahead of every vehicle).

use anyhow::{Context, Result};
use nalgebra::Vector2;
use shoal_core::event::{Event, EventKind, LossCause, Source};
use shoal_core::formation::FormationController;
use shoal_core::record;
use shoal_core::scenario::Scenario;
use shoal_ipc::clock::{monotonic_ns, LazyInstant};
use shoal_ipc::control::{announce, Control, FromChild, StartError, Timing};
use shoal_ipc::percentiles::{histogram, Percentiles};
use shoal_ipc::pidfd::{wait_exits, Pidfd};
use shoal_ipc::protocol::{
    CoordinatorPorts, IpcNamespace, VehicleStateMsg, COMMAND_FLAG_SYNC, STATE_FLAG_DONE,
};
use shoal_ipc::rowfile::RowFile;
use shoal_ipc::sched;
use std::time::{Duration, Instant};

pub use shoal_ipc::control::CoordinatorArgs as Args;
pub use shoal_ipc::stats::CoordinatorStats as Stats;

/// Bad arguments (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadArgs(pub String);

/// What the coordinator knows of one vehicle.
struct Member {
    active: bool,
    pidfd: Option<Pidfd>,
    incarnation: Option<u32>,
    last_seq: Option<u64>,
    /// Wall instant of the last fresh message (or of the start).
    last_heard: Instant,
    latest: Option<VehicleStateMsg>,
}

/// The fleet as the coordinator sees it, and the controller for its active part.
struct Membership {
    members: Vec<Member>,
    controller: FormationController,
    hang: Duration,
}

impl Membership {
    fn new(sc: &Scenario, hang: Duration, active: bool) -> Self {
        let now = Instant::now();
        let members = (0..sc.n())
            .map(|_| Member {
                active,
                pidfd: None,
                incarnation: None,
                last_seq: None,
                last_heard: now,
                latest: None,
            })
            .collect();
        Self {
            members,
            controller: sc.formation.clone(),
            hang,
        }
    }

    fn active_ids(&self) -> Vec<usize> {
        (0..self.members.len())
            .filter(|&i| self.members[i].active)
            .collect()
    }

    /// Takes in one message; true if it is fresh (newer than what we had from that vehicle).
    /// `now`: the instant of the drain that found it (one clock read per drain, not per
    /// message).
    fn observe(&mut self, m: &VehicleStateMsg, now: &mut LazyInstant) -> bool {
        let member = &mut self.members[m.vehicle_id as usize - 1];
        let new_incarnation = member.incarnation != Some(m.incarnation);
        let fresh = new_incarnation || member.last_seq.is_none_or(|s| m.seq > s);
        if new_incarnation || member.pidfd.as_ref().is_none_or(|p| p.pid != m.pid) {
            member.pidfd = Pidfd::open(m.pid).ok();
        }
        if fresh {
            member.incarnation = Some(m.incarnation);
            member.last_seq = Some(m.seq);
            member.last_heard = now.get();
            member.latest = Some(*m);
        }
        fresh
    }

    /// Active vehicles whose process exited, or that are silent past the deadline, counted
    /// from the later of their last fresh message and `waiting_since` (the start of the wait
    /// for the current tick: time spent waiting for someone else is not their silence).
    fn find_lost(
        &self,
        sc: &Scenario,
        skip: &dyn Fn(usize) -> bool,
        waiting_since: Option<Instant>,
    ) -> Vec<(usize, LossCause)> {
        let watched = self.watched_active();
        let mut lost: Vec<(usize, LossCause)> = wait_exits(&watched, None)
            .into_iter()
            .map(|i| (i, LossCause::Exited))
            .collect();
        // A vehicle leaving after its last step has finished, not failed.
        lost.retain(|(i, _)| !self.finished(sc, *i));
        for (i, m) in self.members.iter().enumerate() {
            let since = waiting_since.map_or(m.last_heard, |w| w.max(m.last_heard));
            if m.active
                && !skip(i)
                && !self.finished(sc, i)
                && since.elapsed() > self.hang
                && !lost.iter().any(|(j, _)| *j == i)
            {
                lost.push((i, LossCause::Deadline));
            }
        }
        lost
    }

    fn lose(&mut self, i: usize, why: LossCause, t_s: f64, stats: &mut Stats) {
        let m = &mut self.members[i];
        m.active = false;
        m.pidfd = None;
        stats.vehicles_lost += 1;
        tracing::warn!(vehicle_id = i + 1, cause = ?why, t_s, "vehicle lost");
        event(
            EventKind::FaultDetected { cause: why },
            t_s,
            Some(i as u32 + 1),
        );
    }

    /// The pidfds of the active vehicles, keyed by vehicle index.
    fn watched_active(&self) -> Vec<(usize, &Pidfd)> {
        self.members
            .iter()
            .enumerate()
            .filter(|(_, m)| m.active)
            .filter_map(|(i, m)| m.pidfd.as_ref().map(|p| (i, p)))
            .collect()
    }

    /// True if vehicle i has sent (one of) its last states: of the last step, or (lockstep)
    /// of the last control step.
    fn finished(&self, sc: &Scenario, i: usize) -> bool {
        self.members[i].last_seq.is_some_and(|s| sc.ends_at(s, 1))
    }

    /// True if vehicle i may rejoin: the process that sent its latest state is alive (a state
    /// sent just before a death must not bring the dead vehicle back).
    fn can_rejoin(&self, i: usize) -> bool {
        self.members[i].latest.is_some_and(|m| {
            Pidfd::open(m.pid).is_ok_and(|p| wait_exits(&[((), &p)], None).is_empty())
        })
    }

    fn rejoin(&mut self, i: usize, t_s: f64, stats: &mut Stats) {
        let m = &mut self.members[i];
        m.active = true;
        stats.vehicles_rejoined += 1;
        tracing::info!(vehicle_id = i + 1, t_s, "vehicle rejoined");
        event(
            EventKind::Rejoined {
                incarnation: m.incarnation,
            },
            t_s,
            Some(i as u32 + 1),
        );
    }

    /// Re-derives the controller for the active vehicles (keep-slots).
    fn reconfigure(&mut self, sc: &Scenario, t_s: f64) -> Result<()> {
        let active = self.active_ids();
        self.controller = if active.len() == sc.n() {
            // Everyone flies: exactly the scenario's own transform and shape.
            sc.formation.clone()
        } else if active.is_empty() {
            sc.formation.clone()
        } else {
            sc.formation
                .for_survivors(&sc.slots_m, &active)
                .context("re-deriving the formation for the survivors")?
        };
        let ids: Vec<u32> = active.iter().map(|&i| i as u32 + 1).collect();
        tracing::info!(?ids, t_s, "formation reconfigured");
        event(
            EventKind::Reconfigured {
                n_active: ids.len(),
                active: ids,
            },
            t_s,
            None,
        );
        Ok(())
    }
}

/// Reports an event at simulation time `t_s` to the launcher, stamped with CLOCK_MONOTONIC
/// (shared by all processes).
fn event(kind: EventKind, t_s: f64, vehicle_id: Option<u32>) {
    let e = Event::new(kind, Source::Coordinator, t_s, monotonic_ns(), vehicle_id);
    announce(&FromChild::Event(Box::new(e)));
}

/// Runs the coordinator to the end of the scenario (or a stop).
pub fn run(args: &Args) -> Result<Stats> {
    let sc = Scenario::load(&args.run.scenario)?;
    if !(args.run.time_scale.is_finite() && args.run.time_scale > 0.0) {
        return Err(BadArgs(format!("--time-scale {}: must be > 0", args.run.time_scale)).into());
    }
    let control = Control::from_stdin()?;
    let ns = IpcNamespace {
        prefix: args.run.prefix.clone(),
        root: args.run.root.clone(),
    };
    let ports = CoordinatorPorts::open(&ns, sc.n(), args.run.incarnation)
        .context("opening the coordinator's iceoryx2 ports")?;
    // The values, not their text: the launcher formats them when it merges the parts.
    let layout = record::FormationRecord::new(sc.n());
    let mut rows = RowFile::append_formation_records_to(&args.run.rows, layout)
        .with_context(|| format!("creating {}", args.run.rows.display()))?;
    // Room for the whole run now, not in a tick (see `RowFile::reserve`).
    let ticks = sc.steps / sc.control_steps + 1;
    rows.reserve(
        usize::try_from(ticks)
            .unwrap_or(usize::MAX)
            .saturating_mul(layout.bytes()),
    )
    .with_context(|| format!("reserving room in {}", args.run.rows.display()))?;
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
    let mut report_at: Vec<f64> = args.report_at.clone();
    report_at.sort_by(f64::total_cmp);
    let mut stats = Stats::default();
    let mut c = Coordinator {
        sc: &sc,
        args,
        ports: &ports,
        control: &control,
        rows: &mut rows,
        layout,
        record: Vec::with_capacity(layout.bytes()),
        fleet: Membership::new(&sc, hang, args.run.incarnation == 0),
        report_at,
        period_s,
    };
    match args.run.timing {
        Timing::Lockstep => c.lockstep(&mut stats)?,
        Timing::Realtime => c.realtime(&mut stats, t0_ns)?,
    }
    rows.finish()
        .with_context(|| format!("closing {}", args.run.rows.display()))?;
    Ok(stats)
}

struct Coordinator<'a> {
    sc: &'a Scenario,
    args: &'a Args,
    ports: &'a CoordinatorPorts,
    control: &'a Control,
    rows: &'a mut RowFile,
    /// Layout of the formation records, and the one being written.
    layout: record::FormationRecord,
    record: Vec<u8>,
    fleet: Membership,
    report_at: Vec<f64>,
    /// Wall seconds per simulation step.
    period_s: f64,
}

impl Coordinator<'_> {
    /// The coordinator step at tick k from the active vehicles' states; logs the row and sends
    /// the commands. With `wake` (lockstep) it wakes the vehicles and returns the instant the
    /// commands were written, read just before the wake-up: a lockstep tick ends there (on one
    /// CPU the woken vehicles run inside the wake-up call, and after the last tick that is
    /// their exit, not a tick).
    fn step(&mut self, k: u64, wake: bool) -> Result<Option<Instant>> {
        let t_s = self.sc.time_s(k);
        let active = self.fleet.active_ids();
        let mut commands: Vec<Option<Vector2<f64>>> = vec![None; self.sc.n()];
        if !active.is_empty() {
            let states: Vec<_> = active
                .iter()
                .filter_map(|&i| self.fleet.members[i].latest.map(|m| m.state()))
                .collect();
            let positions: Vec<Vector2<f64>> = states.iter().map(|s| s.position_m()).collect();
            let velocities: Vec<Vector2<f64>> =
                states.iter().map(|s| s.world_velocity_mps()).collect();
            let step = self.fleet.controller.step(t_s, &positions, &velocities);
            self.record.clear();
            self.layout.push(&mut self.record, t_s, &step);
            self.rows
                .append_committed(&self.record)
                .context("writing formation rows")?;
            for (&i, u) in active.iter().zip(&step.commands_mps2) {
                commands[i] = Some(*u);
            }
        }
        self.ports
            .write_commands(k, t_s, self.args.run.incarnation, &commands, 0, wake)?;
        if !wake {
            return Ok(None);
        }
        let written = Instant::now();
        self.ports.publish_commands();
        Ok(Some(written))
    }

    /// Prints `at T` for every report point reached by tick k; in lockstep waits for `go`.
    fn report(&mut self, k: u64, pause: bool) {
        let t_s = self.sc.time_s(k);
        while self.report_at.first().is_some_and(|&t| t <= t_s + 1e-9) {
            let t = self.report_at.remove(0);
            announce(&FromChild::At { t_s: t });
            if pause
                && !self.control.wait_go(Duration::from_secs(5))
                && !self.control.stop_requested()
            {
                tracing::warn!(t, "no go from the launcher; continuing");
            }
        }
    }

    fn sync(&self, k: u64) -> Result<()> {
        let none = vec![None; self.sc.n()];
        self.ports.write_commands(
            k,
            self.sc.time_s(k),
            self.args.run.incarnation,
            &none,
            COMMAND_FLAG_SYNC,
            true,
        )?;
        self.ports.publish_commands();
        Ok(())
    }

    fn lockstep(&mut self, stats: &mut Stats) -> Result<()> {
        let n = self.sc.n();
        let mut hist = histogram().context("creating a latency histogram")?;
        // Map the peers' segments before the first tick: at N = 256 on one CPU, doing it in
        // tick 0 took longer than the vehicles' 750 ms coordinator deadline.
        self.ports.connect()?;
        tracing::debug!("connected to the vehicles' ports");
        let started = Instant::now();
        // The command of the first tick written (see `step`), and of the last so far.
        let mut first_written: Option<Instant> = None;
        let mut last_written = started;
        let mut k: u64 = 0;
        if self.args.run.incarnation > 0 {
            k = self.rendezvous(stats)?;
        }
        let mut reported_to = None;
        let mut held: Vec<bool> = Vec::with_capacity(n);
        let idle = sched::idle_timeout(n);
        while k <= self.sc.steps {
            let t_s = self.sc.time_s(k);
            if reported_to != Some(k) {
                self.report(k, true);
                reported_to = Some(k);
            }
            // Collect the states of tick k from every active vehicle. Liveness (a ppoll over
            // the pidfds, deadlines) is checked only when a wait returned without news or a
            // timeout's worth of time passed since the last check, not on every wake-up.
            held.clear();
            held.resize(n, false);
            // Clocks read only off the every-tick path (see `LazyInstant`): the wait's
            // start as of its first liveness check (at most one idle timeout late), the
            // last liveness check and the last SYNC, each from its first use in this tick.
            let mut collect_started = LazyInstant::default();
            let mut last_sync = LazyInstant::default();
            let mut last_check = LazyInstant::default();
            let mut check_liveness = false;
            let mut woken = false;
            let mut jump_to = None;
            let mut changed = false;
            loop {
                let fleet = &mut self.fleet;
                let mut discarded = 0;
                let mut now = LazyInstant::default();
                self.ports.drain_states(|m| {
                    let i = m.vehicle_id as usize - 1;
                    if m.flags & STATE_FLAG_DONE != 0 {
                        return;
                    }
                    fleet.observe(m, &mut now);
                    if m.seq == k {
                        held[i] = true;
                    } else if m.seq > k && fleet.members[i].active {
                        // This vehicle went on without us (we were stopped or restarted): follow.
                        jump_to = Some(jump_to.map_or(m.seq, |j: u64| j.max(m.seq)));
                    } else {
                        discarded += 1;
                    }
                })?;
                stats.discarded_samples += discarded;
                if jump_to.is_some() {
                    break;
                }
                if check_liveness || (woken && last_check.elapsed() >= idle) {
                    let lost =
                        self.fleet
                            .find_lost(self.sc, &|i| held[i], Some(collect_started.get()));
                    for (i, why) in lost {
                        self.fleet.lose(i, why, t_s, stats);
                        changed = true;
                    }
                    last_check.mark_now();
                }
                let mut any_active = false;
                let mut all_held = true;
                for (m, &h) in self.fleet.members.iter().zip(held.iter()) {
                    if m.active {
                        any_active = true;
                        all_held &= h;
                    }
                }
                if any_active && all_held {
                    break;
                }
                if !any_active && held.iter().any(|h| *h) {
                    break;
                }
                if self.control.stop_requested() {
                    stats.stopped_early = true;
                    return Ok(());
                }
                if !any_active && last_sync.elapsed() > Duration::from_millis(100) {
                    // Nobody left: invite whoever comes back to this tick.
                    self.sync(k)?;
                    last_sync.mark_now();
                }
                let woke = self.ports.wait_state(idle)?;
                check_liveness = !woke;
                woken |= woke;
            }
            if let Some(j) = jump_to {
                k = self.sc.next_control_step(j);
                self.sync(k)?;
                continue;
            }
            // Rejoin: an excluded vehicle that sent a fresh state of this very tick.
            for (i, &h) in held.iter().enumerate() {
                if h && !self.fleet.members[i].active && self.fleet.can_rejoin(i) {
                    self.fleet.rejoin(i, t_s, stats);
                    changed = true;
                }
            }
            if changed {
                self.fleet.reconfigure(self.sc, t_s)?;
            }
            let written = self.step(k, true)?.unwrap_or_else(Instant::now);
            stats.ticks += 1;
            if first_written.is_some() {
                let _ = hist.record((written - last_written).as_nanos().max(1) as u64);
            } else {
                first_written = Some(written);
            }
            last_written = written;
            k += self.sc.control_steps;
        }
        stats.loop_wall_s = started.elapsed().as_secs_f64();
        stats.tick_span_s = first_written.map_or(0.0, |f| (last_written - f).as_secs_f64());
        stats.tick_us = Percentiles::from_ns(&hist);
        // Stay until every active vehicle has taken its last command (a vanished publisher
        // could take an unread sample with it).
        let mut done = vec![false; n];
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline && !self.control.stop_requested() {
            self.ports.drain_states(|m| {
                if m.flags & STATE_FLAG_DONE != 0 {
                    done[m.vehicle_id as usize - 1] = true;
                }
            })?;
            if self.fleet.active_ids().iter().all(|&i| done[i]) {
                break;
            }
            let _ = self.ports.wait_state(Duration::from_millis(5))?;
        }
        Ok(())
    }

    /// A restarted lockstep coordinator: listen to the fleet briefly, then invite everyone to
    /// a tick ahead of the most advanced vehicle.
    fn rendezvous(&mut self, stats: &mut Stats) -> Result<u64> {
        let listen = Duration::from_secs_f64((5.0 * self.period_s).clamp(0.05, 1.0));
        let until = Instant::now() + listen;
        let mut max_seq = 0;
        while Instant::now() < until && !self.control.stop_requested() {
            let fleet = &mut self.fleet;
            let mut now = LazyInstant::default();
            self.ports.drain_states(|m| {
                if m.flags & STATE_FLAG_DONE == 0 && fleet.observe(m, &mut now) {
                    max_seq = max_seq.max(m.seq);
                }
            })?;
            let _ = self.ports.wait_state(Duration::from_millis(2))?;
        }
        let t_s = self.sc.time_s(max_seq);
        for i in 0..self.sc.n() {
            if self.fleet.can_rejoin(i) {
                self.fleet.rejoin(i, t_s, stats);
            }
        }
        self.fleet.reconfigure(self.sc, t_s)?;
        let k = self.sc.next_control_step(max_seq + 5);
        self.sync(k)?;
        Ok(k)
    }

    fn realtime(&mut self, stats: &mut Stats, t0_ns: u64) -> Result<()> {
        let period_ns = self.period_s * 1e9;
        let stale_after_s = 3.0 * self.sc.dt_s;
        let mut hist = histogram().context("creating a latency histogram")?;
        // Same scheduling as the vehicles: a SCHED_FIFO fleet would otherwise starve a
        // normally scheduled coordinator on a shared CPU.
        sched::prepare_periodic();
        // Map the peers' segments now, in the lead before t0, not in the first periods.
        self.ports.connect()?;
        let started = Instant::now();
        // A restarted coordinator joins the schedule where the clock is.
        let first = ((monotonic_ns().saturating_sub(t0_ns)) as f64 / period_ns).ceil() as u64;
        let first = if self.args.run.incarnation == 0 {
            0
        } else {
            self.sc.next_control_step(first)
        };
        for k in (first..=self.sc.steps).step_by(self.sc.control_steps as usize) {
            // Half a period in: the states of tick k are in (`sched::due_ns`).
            let due = sched::due_ns(sched::Periodic::Coordinator, t0_ns, period_ns, k);
            let t_s = self.sc.time_s(k);
            let mut changed = false;
            // Sleep until due, waking at once if a vehicle process dies.
            loop {
                let watched = self.fleet.watched_active();
                let exited: Vec<usize> = wait_exits(&watched, Some(due))
                    .into_iter()
                    .filter(|&i| !self.fleet.finished(self.sc, i))
                    .collect();
                if exited.is_empty() {
                    break;
                }
                for i in exited {
                    self.fleet.lose(i, LossCause::Exited, t_s, stats);
                    changed = true;
                }
            }
            let late_ns = monotonic_ns().saturating_sub(due);
            let _ = hist.record(late_ns.max(1));
            stats.wake_ups.record(late_ns, t_s, period_ns);
            if self.control.stop_requested() {
                stats.stopped_early = true;
                return Ok(());
            }
            let fleet = &mut self.fleet;
            let mut discarded = 0;
            let mut fresh_from = vec![false; self.sc.n()];
            let mut now = LazyInstant::default();
            self.ports.drain_states(|m| {
                if m.flags & STATE_FLAG_DONE != 0 {
                    return;
                }
                if fleet.observe(m, &mut now) {
                    fresh_from[m.vehicle_id as usize - 1] = true;
                } else {
                    discarded += 1;
                }
            })?;
            stats.discarded_samples += discarded;
            for (i, why) in self.fleet.find_lost(self.sc, &|_| false, None) {
                self.fleet.lose(i, why, t_s, stats);
                changed = true;
            }
            for (i, fresh) in fresh_from.iter().enumerate() {
                if *fresh && !self.fleet.members[i].active && self.fleet.can_rejoin(i) {
                    self.fleet.rejoin(i, t_s, stats);
                    changed = true;
                }
            }
            if changed {
                self.fleet.reconfigure(self.sc, t_s)?;
            }
            let active = self.fleet.active_ids();
            stats.stale_states += active
                .iter()
                .filter(|&&i| {
                    self.fleet.members[i]
                        .latest
                        .is_some_and(|m| t_s - m.t_s > stale_after_s)
                })
                .count() as u64;
            if active
                .iter()
                .all(|&i| self.fleet.members[i].latest.is_some())
            {
                self.step(k, false)?;
                stats.ticks += 1;
            }
            self.report(k, false);
        }
        stats.loop_wall_s = started.elapsed().as_secs_f64();
        stats.tick_us = Percentiles::from_ns(&hist);
        Ok(())
    }
}
