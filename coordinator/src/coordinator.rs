//! [`Coordinator`]: the coordinator's loop state — the fleet ([`Membership`]), the report
//! points still ahead, its counters — and the steps both timing modes share: the coordinator
//! step of a tick (eq. 43-44 and `U = Phi^-1 F` for the active vehicles, logged and sent), a
//! SYNC rendezvous, a report point, and a loss, rejoin or reconfiguration (each announced).

use crate::io::CoordinatorIo;
use crate::membership::{Membership, Observed};
use anyhow::Result;
use nalgebra::Vector2;
use shoal_core::event::{Event, EventKind, LossCause, Source};
use shoal_core::exchange::{Exchange, Sample};
use shoal_core::law::{FormationLaw, Knowledge, Orders};
use shoal_core::onboard::medium::{Heard, Medium};
use shoal_core::record::{FormationRecord, MemberChange, TickLayout, TickMember, TickRecord};
use shoal_core::scenario::{ControlPlacement, Scenario};
use shoal_ipc::clock::{Clock, LazyInstant};
use shoal_ipc::protocol::{CommandTick, VehicleStateMsg, COMMAND_FLAG_SYNC, STATE_FLAG_DONE};
use shoal_ipc::stats::CoordinatorStats;
use std::time::{Duration, Instant};

/// Least [`Coordinator::alone_deadline`]: time for a restarted or thawed vehicle to come back
/// (the launcher's restarts back off 100 ms, doubled per restart).
pub const ALONE_DEADLINE_MIN: Duration = Duration::from_secs(10);

/// The coordinator's loop: its world (`io`), the fleet, and what it decided so far.
pub struct Coordinator<'a, Io> {
    /// The scenario.
    pub sc: &'a Scenario,
    /// The world: ports, the vehicles' processes, rows, launcher, clocks.
    pub io: Io,
    /// Restart count of this process.
    pub incarnation: u32,
    /// The fleet as it sees it.
    pub fleet: Membership,
    /// Simulated times still to report to the launcher (ascending).
    pub report_at: Vec<f64>,
    /// Lockstep: the vehicles the run's faults bring back (index, simulated time; ascending
    /// in time), waited for at the first tick at or after their time.
    pub rejoin_at: Vec<(usize, f64)>,
    /// How long (wall) the fleet waits for a vehicle due back before it goes on without it.
    pub rejoin_deadline: Duration,
    /// Lockstep: its own stop windows (from, to; simulated s, ascending): frozen after the
    /// report of `from`, it meets the fleet again at the first tick at or after `to`.
    pub pauses: Vec<(f64, f64)>,
    /// Lockstep, restarted: meet the fleet at the first tick at or after this time.
    pub rendezvous_at: Option<f64>,
    /// Wall seconds per simulation step.
    pub period_s: f64,
    /// Its counters.
    pub stats: CoordinatorStats,
    /// Layout of the formation records, and the one being written.
    layout: FormationRecord,
    record: Vec<u8>,
    /// Senders a drain found whose processes are to be watched (vehicle index, pid).
    new_senders: Vec<(usize, u32)>,
    /// Messages a drain refused: (the vehicle whose board they were on, why).
    refused: Vec<(u32, String)>,
    /// With no vehicle left in the formation, the run ends after this long (wall time).
    pub alone_deadline: Duration,
    /// A vehicle was lost or rejoined since the controller was last derived.
    pub(crate) changed: bool,
    /// The scenario's formation law, with what it keeps between steps (a restarted
    /// coordinator builds it afresh).
    law: Box<dyn FormationLaw>,
    /// What the law returned at the present tick.
    orders: Orders,
    /// Between the vehicles and the controller: what it has of each and what each holds.
    pub(crate) exchange: Exchange,
    /// With the law on the vehicles: the water between them, which this process simulates
    /// (it alone sees every true position).
    medium: Option<Medium>,
    /// What the present tick changed of each vehicle's membership, and whether it re-derived
    /// the controller (the replay record, [`TickRecord`]).
    pub(crate) tick_changes: Vec<MemberChange>,
    pub(crate) tick_reconfigured: bool,
    /// Layout of the replay records, and the one being written.
    tick_layout: TickLayout,
    tick_bytes: Vec<u8>,
}

impl<'a, Io: CoordinatorIo> Coordinator<'a, Io> {
    /// The coordinator of incarnation `incarnation` flying `law` (the scenario's, built by
    /// [`shoal_core::law::Laws::build`]) with a vehicle hang deadline of `hang`: a first start
    /// counts every vehicle in, a restarted one waits to hear from them.
    pub fn new(
        sc: &'a Scenario,
        law: Box<dyn FormationLaw>,
        io: Io,
        incarnation: u32,
        hang: Duration,
    ) -> Self {
        let layout = sc.formation_layout();
        let tick_layout = TickLayout { n: sc.n() };
        let mut exchange = Exchange::of(sc);
        if incarnation > 0 {
            exchange.forget_plan();
        }
        let fleet = Membership::new(sc, hang, incarnation == 0, io.clock().now());
        Self {
            sc,
            io,
            incarnation,
            fleet,
            report_at: Vec::new(),
            rejoin_at: Vec::new(),
            rejoin_deadline: ALONE_DEADLINE_MIN,
            pauses: Vec::new(),
            rendezvous_at: None,
            period_s: sc.dt_s,
            stats: CoordinatorStats::default(),
            layout,
            record: Vec::with_capacity(layout.bytes()),
            new_senders: Vec::new(),
            refused: Vec::new(),
            alone_deadline: ALONE_DEADLINE_MIN.max(hang * 40),
            changed: false,
            law,
            orders: Orders::default(),
            exchange,
            medium: (sc.placement == ControlPlacement::Vehicle).then(|| Medium::of(sc)),
            tick_changes: vec![MemberChange::default(); sc.n()],
            tick_reconfigured: false,
            tick_layout,
            tick_bytes: Vec::with_capacity(tick_layout.bytes()),
        }
    }

    /// True if every vehicle of the formation has been heard of: a tick steps only then.
    pub(crate) fn all_active_heard(&self) -> bool {
        self.fleet
            .members
            .iter()
            .all(|m| !m.active || m.latest.is_some())
    }

    /// Starts a tick's replay record: nothing changed yet.
    pub(crate) fn begin_tick(&mut self) {
        self.tick_changes.fill(MemberChange::default());
        self.tick_reconfigured = false;
    }

    /// Writes tick k's replay record (realtime; see [`TickRecord`]): the samples held now,
    /// what the tick changed; before its step, since a vehicle may follow the tick's commands
    /// even if this process dies in the step.
    pub(crate) fn record_tick(&mut self, k: u64, stepped: bool) -> Result<()> {
        let head = TickRecord {
            k,
            incarnation: self.incarnation,
            reconfigured: self.tick_reconfigured,
            stepped,
            members: Vec::new(),
        };
        let members = self
            .fleet
            .members
            .iter()
            .zip(&self.tick_changes)
            .map(|(m, &change)| TickMember {
                sample: m.latest.map(|l| (l.seq, l.incarnation)),
                change,
            });
        self.tick_bytes.clear();
        self.tick_layout
            .push_members(&mut self.tick_bytes, &head, members);
        self.io.record_tick(&self.tick_bytes)
    }

    /// Reports an event at simulation time `t_s` to the launcher.
    pub(crate) fn event(&mut self, kind: EventKind, t_s: f64, vehicle_id: Option<u32>) {
        let wall_ns = self.io.monotonic_ns();
        let e = Event::new(kind, Source::Coordinator, t_s, wall_ns, vehicle_id);
        self.io.announce(e);
    }

    /// The coordinator step at tick k from the active vehicles' states; logs the row and sends
    /// the commands. With `wake` (lockstep) it wakes the vehicles and returns the instant the
    /// commands were written, read just before the wake-up: a lockstep tick ends there (on one
    /// CPU the woken vehicles run inside the wake-up call, and after the last tick that is
    /// their exit, not a tick).
    pub(crate) fn step(&mut self, k: u64, wake: bool) -> Result<Option<Instant>> {
        let t_s = self.sc.time_s(k);
        let active = self.fleet.active_ids();
        let mut commands: Vec<Option<Vector2<f64>>> = vec![None; self.sc.n()];
        let mut heard = Vec::new();
        if self.medium.is_some() {
            heard = self.carry(k, t_s)?;
            for &i in &active {
                // The vehicle computes its own command; this one says it is in the formation.
                commands[i] = Some(Vector2::zeros());
            }
        } else if !active.is_empty() {
            // What the medium carries of each active vehicle reaches the exchange, which says
            // what the coordinator has of it at this tick (and predicts it to now).
            for &i in &active {
                if let Some(m) = self.fleet.members[i].latest {
                    let sample = Sample {
                        state: m.state(),
                        t_s: m.t_s,
                        medium_m: m.medium_position_m(),
                    };
                    self.exchange.uplink(k, i, sample);
                }
            }
            self.exchange.arrive(t_s);
            // One state per active vehicle, in order: a vehicle the exchange has nothing of
            // (a restarted coordinator over a link, before its report) is taken as the medium
            // carries it; every active vehicle has one (the loops step only then).
            let states: Vec<_> = active
                .iter()
                .filter_map(|&i| {
                    let heard = self.fleet.members[i].latest.map(|m| m.state());
                    self.exchange.view(i, t_s).or(heard)
                })
                .collect();
            if states.len() != active.len() {
                anyhow::bail!("tick {k}: a vehicle of the formation has no state");
            }
            let positions: Vec<Vector2<f64>> = states.iter().map(|s| s.position_m()).collect();
            let velocities: Vec<Vector2<f64>> =
                states.iter().map(|s| s.world_velocity_mps()).collect();
            let mut step = self.fleet.controller.step(t_s, &positions, &velocities);
            if self.sc.link.is_some() {
                let n = self.sc.n();
                step.ages_s = (0..n).map(|i| self.exchange.age_s(i, t_s)).collect();
            }
            // The record says where the fleet is; a rejoining vehicle is steered against its
            // gliding target (see `shoal_core::rejoin`).
            self.record.clear();
            self.layout.push(&mut self.record, t_s, &step);
            self.io.log(&self.record)?;
            let (steer_positions_m, steer_velocities_mps) =
                self.steer(t_s, &active, &positions, &velocities);
            let ages_s: Vec<f64> = active
                .iter()
                .map(|&i| self.exchange.age_s(i, t_s))
                .collect();
            let know = Knowledge {
                t_s,
                period_s: self.sc.control_period_s(),
                members: &active,
                states: &states,
                ages_s: &ages_s,
                positions_m: &positions,
                velocities_mps: &velocities,
                steer_positions_m: &steer_positions_m,
                steer_velocities_mps: &steer_velocities_mps,
                formation: &self.fleet.controller,
                measured: &step,
                slots_m: &self.sc.slots_m,
            };
            self.orders.clear();
            self.law.step(&know, &mut self.orders)?;
            self.orders.check(&self.sc.config.control.law, &know)?;
            if let Some(cfg) = &self.sc.barrier {
                let obstacles = self.obstacles(t_s);
                self.orders.keep_clear(cfg, &know, &obstacles);
            }
            let mut meant: Vec<Option<Vector2<f64>>> = vec![None; self.sc.n()];
            for ((&i, u), p) in active
                .iter()
                .zip(&self.orders.commands_mps2)
                .zip(&self.orders.particle_mps2)
            {
                commands[i] = Some(*u);
                meant[i] = Some(*p);
            }
            commands = self.exchange.downlink(k, t_s, &commands, &meant);
        }
        self.io
            .write_commands(self.tick(k), &commands, &heard, 0, wake)?;
        if !wake {
            return Ok(None);
        }
        let written = self.io.clock().now();
        self.io.publish_commands();
        Ok(Some(written))
    }

    /// With the law on the vehicles, tick k: the medium carries every vehicle's state
    /// ([`Medium::step`]), its copies go on the medium board, and the record holds the true
    /// figures ([`shoal_core::onboard::true_figures`]); returns what reached each vehicle.
    fn carry(&mut self, k: u64, t_s: f64) -> Result<Vec<Heard>> {
        // A vehicle out of the formation (its process gone) sends nothing and hears nothing.
        let samples: Vec<Option<Sample>> = self
            .fleet
            .members
            .iter()
            .map(|m| {
                m.latest.filter(|_| m.active).map(|l| Sample {
                    state: l.state(),
                    t_s: l.t_s,
                    medium_m: l.medium_position_m(),
                })
            })
            .collect();
        let active = self.fleet.active_ids();
        let positions = active
            .iter()
            .map(|&i| samples[i].map(|s| s.medium_m))
            .collect::<Option<Vec<Vector2<f64>>>>()
            .ok_or_else(|| anyhow::anyhow!("tick {k}: a vehicle of the formation has no state"))?;
        let Some(medium) = self.medium.as_mut() else {
            return Ok(Vec::new());
        };
        let heard = medium.step(k, t_s, &samples);
        let mut step = shoal_core::onboard::true_figures(&self.fleet.controller, t_s, &positions);
        let n = self.sc.n();
        if self.sc.link.is_some() {
            step.ages_s = (0..n).map(|j| medium.oldest_age_s(j, t_s)).collect();
            step.packets = medium.counts().to_vec();
        }
        let copies: Vec<_> = (0..n).map(|j| medium.posted(j)).collect();
        self.record.clear();
        self.layout.push(&mut self.record, t_s, &step);
        self.io.log(&self.record)?;
        self.io.write_medium(&copies);
        Ok(heard)
    }

    /// The vehicles out of the formation (lost, quarantined, away) as last known from a valid
    /// state: the safety filter keeps the formation off their hulls.
    fn obstacles(&self, t_s: f64) -> Vec<shoal_core::barrier::Obstacle> {
        self.fleet
            .members
            .iter()
            .filter(|m| !m.active)
            .filter_map(|m| m.latest)
            .map(|m| {
                let s = m.state();
                shoal_core::barrier::Obstacle {
                    position_m: s.position_m(),
                    velocity_mps: s.world_velocity_mps(),
                    age_s: t_s - m.t_s,
                }
            })
            .collect()
    }

    /// The positions and velocities to steer the active vehicles by: their own, except a
    /// rejoining vehicle's, seen against its target gliding to its slot (a finished glide is
    /// dropped here).
    fn steer(
        &mut self,
        t_s: f64,
        active: &[usize],
        positions: &[Vector2<f64>],
        velocities: &[Vector2<f64>],
    ) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
        let mut p = positions.to_vec();
        let mut v = velocities.to_vec();
        for (j, &i) in active.iter().enumerate() {
            let member = &mut self.fleet.members[i];
            if let Some(g) = member.glide {
                if g.done(t_s) {
                    member.glide = None;
                } else {
                    (p[j], v[j]) = g.seen(t_s, p[j], v[j]);
                }
            }
        }
        (p, v)
    }

    /// Tells the launcher of every report point reached by tick k; in lockstep (`pause`)
    /// waits for its `go` (it injects the faults due).
    pub(crate) fn report(&mut self, k: u64, pause: bool) {
        let t_s = self.sc.time_s(k);
        while self.report_at.first().is_some_and(|&t| t <= t_s + 1e-9) {
            let t = self.report_at.remove(0);
            self.io.report_at(t);
            if pause && !self.io.wait_go(Duration::from_secs(5)) && !self.io.stop_requested() {
                tracing::warn!(t, "no go from the launcher; continuing");
            }
        }
    }

    /// If one of its stop windows starts by tick k (taken), the tick where it ends: where this
    /// coordinator, frozen since the report of tick k, meets the fleet again.
    pub(crate) fn paused_until(&mut self, k: u64) -> Option<u64> {
        let t_s = self.sc.time_s(k);
        let due = self.pauses.partition_point(|&(from, _)| from <= t_s + 1e-9);
        let to = self.pauses.drain(..due).map(|(_, to)| to).next_back()?;
        Some(self.sc.control_step_at(to).max(k))
    }

    /// The vehicles due back by tick k (taken: each is waited for once) that are not in the
    /// formation: the ones to wait for at this tick.
    pub(crate) fn due_back(&mut self, k: u64) -> Vec<usize> {
        let t_s = self.sc.time_s(k);
        let due = self.rejoin_at.partition_point(|&(_, t)| t <= t_s + 1e-9);
        let mut back: Vec<usize> = self
            .rejoin_at
            .drain(..due)
            .map(|(i, _)| i)
            .filter(|&i| !self.fleet.members[i].active)
            .collect();
        back.sort_unstable();
        back.dedup();
        back
    }

    /// Tick k as this coordinator's commands carry it.
    fn tick(&self, k: u64) -> CommandTick {
        CommandTick {
            seq: k,
            t_s: self.sc.time_s(k),
            incarnation: self.incarnation,
        }
    }

    /// Invites the fleet to a rendezvous at tick k (no commands, SYNC).
    pub(crate) fn sync(&mut self, k: u64) -> Result<()> {
        let none = vec![None; self.sc.n()];
        self.io
            .write_commands(self.tick(k), &none, &[], COMMAND_FLAG_SYNC, true)?;
        self.io.publish_commands();
        Ok(())
    }

    /// Takes in every vehicle state that changed since the last drain (a vehicle's last,
    /// "done" message aside): each is validated first (the protocol's checks, then the
    /// fleet's: a sequence that only grows, from the process of its incarnation); the fleet
    /// observes each valid one, `f` sees it with what was observed and the fleet, and the
    /// processes of new senders are watched. A vehicle of the formation that sent a refused
    /// message is quarantined at simulation time `t_s`: lost, with an event naming why; its
    /// message reaches nothing. The clock is read once per drain, at its first fresh state.
    pub(crate) fn drain_observed(
        &mut self,
        t_s: f64,
        mut f: impl FnMut(&VehicleStateMsg, Observed, &Membership),
    ) -> Result<()> {
        let clock = self.io.clock();
        let fleet = &mut self.fleet;
        let new_senders = &mut self.new_senders;
        let refused = &mut self.refused;
        let mut now = LazyInstant::default();
        self.io.drain_states(|board, m, verdict| {
            let verdict = verdict
                .map_err(|e| e.to_string())
                .and_then(|()| fleet.check_sender(m));
            if let Err(why) = verdict {
                refused.push((board, why));
                return;
            }
            if m.flags & STATE_FLAG_DONE != 0 {
                fleet.members[board as usize - 1].done = true;
                return;
            }
            let o = fleet.observe(m, || now.get(&clock));
            if let Some(pid) = o.watch {
                new_senders.push((m.vehicle_id as usize - 1, pid));
            }
            f(m, o, fleet);
        })?;
        if !self.refused.is_empty() {
            self.quarantine_refused(t_s);
        }
        for k in 0..self.new_senders.len() {
            let (i, pid) = self.new_senders[k];
            let opened = self.io.watch(i, pid);
            self.fleet.watching(i, pid, opened);
        }
        self.new_senders.clear();
        Ok(())
    }

    /// Acts on the messages the last drain refused: each is counted; its vehicle, if it names
    /// one of the formation, is quarantined.
    fn quarantine_refused(&mut self, t_s: f64) {
        let mut refused = std::mem::take(&mut self.refused);
        for (id, why) in refused.drain(..) {
            self.stats.rejected_samples += 1;
            let i = (id as usize).wrapping_sub(1);
            if self.fleet.members.get(i).is_some_and(|m| m.active) {
                self.lose(i, LossCause::Invalid, t_s, Some(why));
            } else {
                tracing::debug!(vehicle_id = id, why, "refused a message");
            }
        }
        self.refused = refused;
    }

    /// Vehicle i is lost at `t_s` (its process exited, it is silent past the deadline, or it
    /// sent garbage: `detail` says what).
    pub(crate) fn lose(&mut self, i: usize, why: LossCause, t_s: f64, detail: Option<String>) {
        self.fleet.lose(i);
        self.tick_changes[i].lost = Some(why.code());
        self.io.unwatch(i);
        self.changed = true;
        self.stats.vehicles_lost += 1;
        tracing::warn!(vehicle_id = i + 1, cause = ?why, detail, t_s, "vehicle lost");
        let kind = EventKind::FaultDetected { cause: why, detail };
        self.event(kind, t_s, Some(i as u32 + 1));
    }

    /// True if vehicle i may rejoin: the process that sent its latest state is alive (a state
    /// sent just before a death must not bring the dead vehicle back).
    pub(crate) fn can_rejoin(&mut self, i: usize) -> bool {
        match self.fleet.members[i].latest {
            Some(m) => self.io.alive(m.pid),
            None => false,
        }
    }

    /// Vehicle i flies again from `t_s`.
    pub(crate) fn rejoin(&mut self, i: usize, t_s: f64) {
        self.fleet.rejoin(self.sc, i, t_s);
        self.tick_changes[i].rejoined = true;
        self.changed = true;
        self.stats.vehicles_rejoined += 1;
        tracing::info!(vehicle_id = i + 1, t_s, "vehicle rejoined");
        let incarnation = self.fleet.members[i].incarnation;
        self.event(EventKind::Rejoined { incarnation }, t_s, Some(i as u32 + 1));
    }

    /// Re-derives the controller for the active vehicles (keep-slots) at `t_s`.
    pub(crate) fn reconfigure(&mut self, t_s: f64) -> Result<()> {
        let ids = self.fleet.reconfigure(self.sc)?;
        self.changed = false;
        self.tick_reconfigured = true;
        tracing::info!(?ids, t_s, "formation reconfigured");
        let kind = EventKind::Reconfigured {
            n_active: ids.len(),
            active: ids,
        };
        self.event(kind, t_s, None);
        Ok(())
    }
}
