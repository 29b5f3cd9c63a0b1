//! The lockstep loop of the coordinator: collect the states of tick k from every active
//! vehicle, step, send the commands, wake the fleet. Its decisions — who is lost (its process
//! exited, or silent past the hang deadline), who rejoins (a fresh state of this very tick
//! from a live process), following a fleet that went on without it (after a stop), inviting
//! whoever comes back when nobody is left (SYNC), and a restarted coordinator's rendezvous —
//! are made here against an injected [`CoordinatorIo`]; the unit tests below drive them with a
//! fake fleet and a fake clock.

use crate::coordinator::Coordinator;
use crate::io::CoordinatorIo;
use anyhow::{bail, Context, Result};
use shoal_core::event::EventKind;
use shoal_ipc::clock::{Clock, LazyInstant};
use shoal_ipc::percentiles::{histogram, Percentiles};
use shoal_ipc::sched::idle_timeout;
use std::time::{Duration, Instant};

/// How collecting the states of a tick ended.
enum Collected {
    /// Every vehicle waited for sent its state (or was lost, or given up on).
    Held,
    /// The fleet is ahead of us (we were stopped or restarted): follow it from this tick.
    Ahead(u64),
    /// A stop was asked for.
    Stopped,
}

impl<Io: CoordinatorIo> Coordinator<'_, Io> {
    /// Runs the lockstep loop to the end of the scenario (or a stop).
    ///
    /// A tick: collect the active vehicles' states, stop at the tick's report points (the
    /// launcher injects its faults between the states of a tick and its commands, so that a
    /// fault has the same simulated effect in every run), wait for the vehicles the faults
    /// bring back at this tick (a thawed or restarted vehicle rejoins exactly there), step.
    pub fn lockstep(&mut self) -> Result<()> {
        let n = self.sc.n();
        let clock = self.io.clock();
        let mut hist = histogram().context("creating a latency histogram")?;
        // Map the peers' segments before the first tick: at N = 256 on one CPU, doing it in
        // tick 0 took longer than the vehicles' 750 ms coordinator deadline.
        self.io.connect()?;
        tracing::debug!("connected to the vehicles' ports");
        let started = clock.now();
        // The command of the first tick written (see `step`), and of the last so far.
        let mut first_written: Option<Instant> = None;
        let mut last_written = started;
        let mut k: u64 = 0;
        if self.incarnation > 0 {
            k = self.rendezvous()?;
        }
        let mut reported_to = None;
        let mut held: Vec<bool> = Vec::with_capacity(n);
        while k <= self.sc.steps {
            let t_s = self.sc.time_s(k);
            held.clear();
            held.resize(n, false);
            let mut collected = self.collect(k, &mut held, &[])?;
            if let Collected::Held = collected {
                if reported_to != Some(k) {
                    self.report(k, true);
                    reported_to = Some(k);
                }
                if let Some(back) = self.paused_until(k).filter(|&b| b > k) {
                    // We were frozen here (our own stop window): the fleet held at this tick
                    // and replays to the window's end, where we meet it.
                    tracing::info!(t_s, back_s = self.sc.time_s(back), "back from a pause");
                    k = back;
                    self.sync(k)?;
                    continue;
                }
                let due = self.due_back(k);
                if !due.is_empty() {
                    self.sync(k)?;
                    collected = self.collect(k, &mut held, &due)?;
                }
            }
            match collected {
                Collected::Held => {}
                Collected::Ahead(j) => {
                    k = self.sc.next_control_step(j);
                    self.sync(k)?;
                    continue;
                }
                Collected::Stopped => return Ok(()),
            }
            // Rejoin: an excluded vehicle that sent a fresh state of this very tick.
            for (i, &h) in held.iter().enumerate() {
                if h && !self.fleet.members[i].active && self.can_rejoin(i) {
                    self.rejoin(i, t_s);
                }
            }
            if self.changed {
                self.reconfigure(t_s)?;
            }
            let written = self.step(k, true)?.unwrap_or_else(|| clock.now());
            self.stats.ticks += 1;
            if first_written.is_some() {
                let _ = hist.record((written - last_written).as_nanos().max(1) as u64);
            } else {
                first_written = Some(written);
            }
            last_written = written;
            k += self.sc.control_steps;
        }
        self.stats.loop_wall_s = clock.now().duration_since(started).as_secs_f64();
        self.stats.tick_span_s = first_written.map_or(0.0, |f| (last_written - f).as_secs_f64());
        self.stats.tick_us = Percentiles::from_ns(&hist);
        // Stay until every active vehicle has taken its last command (a vanished publisher
        // could take an unread sample with it).
        let deadline = clock.now() + Duration::from_secs(2);
        let t_end = self.sc.duration_s;
        while clock.now() < deadline && !self.io.stop_requested() {
            self.drain_observed(t_end, |_, _, _| {})?;
            let fleet = &self.fleet;
            if fleet.active_ids().iter().all(|&i| fleet.members[i].done) {
                break;
            }
            let _ = self.io.wait_state(Duration::from_millis(5))?;
        }
        Ok(())
    }

    /// Collects the states of tick k into `held`: from every active vehicle, and from the
    /// vehicles `due` back at this tick (invited with a SYNC every 100 ms, which also tells the
    /// waiting fleet that we are alive; given up on after the rejoin deadline). Liveness (a
    /// ppoll over the pidfds, deadlines) is checked only when a wait returned without news or
    /// a timeout's worth of time passed since the last check, not on every wake-up.
    fn collect(&mut self, k: u64, held: &mut [bool], due: &[usize]) -> Result<Collected> {
        let clock = self.io.clock();
        let t_s = self.sc.time_s(k);
        let idle = idle_timeout(self.sc.n());
        // Clocks read only off the every-tick path (see `LazyInstant`): the wait's start as of
        // its first liveness check (at most one idle timeout late), the last liveness check
        // and the last SYNC, each from its first use in this tick.
        let mut collect_started = LazyInstant::default();
        let mut last_sync = LazyInstant::default();
        let mut alone_since = LazyInstant::default();
        let mut last_check = LazyInstant::default();
        let mut due_since = LazyInstant::default();
        let mut waiting_due = !due.is_empty();
        if waiting_due {
            last_sync.mark_now(&clock);
            due_since.mark_now(&clock);
        }
        let mut check_liveness = false;
        let mut woken = false;
        let mut jump_to = None;
        loop {
            let mut discarded = 0;
            self.drain_observed(t_s, |m, _, fleet| {
                let i = m.vehicle_id as usize - 1;
                if m.seq == k {
                    held[i] = true;
                } else if m.seq > k && fleet.members[i].active {
                    // This vehicle went on without us (we were stopped or restarted): follow.
                    jump_to = Some(jump_to.map_or(m.seq, |j: u64| j.max(m.seq)));
                } else {
                    discarded += 1;
                }
            })?;
            self.stats.discarded_samples += discarded;
            if let Some(j) = jump_to {
                return Ok(Collected::Ahead(j));
            }
            if check_liveness || (woken && last_check.elapsed(&clock) >= idle) {
                let watched = self.fleet.watched_active();
                let exited = self.io.exited(&watched, None);
                let since = Some(collect_started.get(&clock));
                let lost = self
                    .fleet
                    .find_lost(self.sc, &exited, &|i| held[i], since, clock.now());
                for (i, why) in lost {
                    self.lose(i, why, t_s, None);
                }
                last_check.mark_now(&clock);
            }
            let mut any_active = false;
            let mut all_held = true;
            for (m, &h) in self.fleet.members.iter().zip(held.iter()) {
                if m.active {
                    any_active = true;
                    // A vehicle that has left after its last step (pacing on its own, it may
                    // have overwritten this tick's state with its done message before this
                    // drain) sends nothing more: not waited for.
                    all_held &= h || m.done;
                }
            }
            if waiting_due {
                if due.iter().all(|&i| held[i]) {
                    waiting_due = false;
                } else if due_since.elapsed(&clock) > self.rejoin_deadline {
                    let waited_ms = self.rejoin_deadline.as_millis() as u64;
                    for &i in due.iter().filter(|&&i| !held[i]) {
                        tracing::warn!(vehicle_id = i + 1, t_s, "not back in time");
                        let kind = EventKind::RejoinMissed { waited_ms };
                        self.event(kind, t_s, Some(i as u32 + 1));
                    }
                    waiting_due = false;
                }
            }
            if !waiting_due && (any_active || !due.is_empty()) && all_held {
                return Ok(Collected::Held);
            }
            if !any_active && due.is_empty() {
                // Nobody in the formation: one who came back with this tick's state rejoins;
                // with vehicles due back later, time goes on to their tick.
                if held.iter().any(|h| *h) || !self.rejoin_at.is_empty() {
                    return Ok(Collected::Held);
                }
            }
            if self.io.stop_requested() {
                self.stats.stopped_early = true;
                return Ok(Collected::Stopped);
            }
            if (waiting_due || !any_active)
                && last_sync.elapsed(&clock) > Duration::from_millis(100)
            {
                // Invite whoever is due back, or with nobody left whoever comes back, to this
                // tick...
                self.sync(k)?;
                last_sync.mark_now(&clock);
            }
            // ... for a while: a run whose fleet is gone ends, it does not wait forever.
            if !any_active && !waiting_due && alone_since.elapsed(&clock) > self.alone_deadline {
                bail!(
                    "no vehicle left in the formation for {:?} (since t = {t_s} s): the run cannot go on",
                    self.alone_deadline
                );
            }
            let woke = self.io.wait_state(idle)?;
            check_liveness = !woke;
            woken |= woke;
        }
    }

    /// A restarted lockstep coordinator: listen to the fleet briefly, then invite everyone to
    /// a tick ahead of the most advanced vehicle. Returns that tick.
    fn rendezvous(&mut self) -> Result<u64> {
        let clock = self.io.clock();
        let listen = Duration::from_secs_f64((5.0 * self.period_s).clamp(0.05, 1.0));
        let until = clock.now() + listen;
        let mut max_seq = 0;
        while clock.now() < until && !self.io.stop_requested() {
            let t_s = self.sc.time_s(max_seq);
            self.drain_observed(t_s, |m, o, _| {
                if o.fresh {
                    max_seq = max_seq.max(m.seq);
                }
            })?;
            let _ = self.io.wait_state(Duration::from_millis(2))?;
        }
        let t_s = self.sc.time_s(max_seq);
        for i in 0..self.sc.n() {
            if self.can_rejoin(i) {
                self.rejoin(i, t_s);
            }
        }
        self.reconfigure(t_s)?;
        // Held vehicles wait at the tick they lost us (the same in every run): 5 ahead of it,
        // or the restart fault's tick.
        let at = self.rendezvous_at.map_or(0, |t| self.sc.control_step_at(t));
        let k = self.sc.next_control_step(max_seq + 5).max(at);
        self.sync(k)?;
        Ok(k)
    }
}

#[cfg(test)]
mod tests {
    use crate::coordinator::Coordinator;
    use crate::testing::{scenario, FakeFleet};
    use shoal_core::event::{EventKind, LossCause};
    use std::time::Duration;

    const HANG: Duration = Duration::from_millis(250);

    #[test]
    fn a_full_fleet_is_stepped_every_tick_and_every_vehicle_gets_its_command() {
        let sc = scenario(20, 1, 3);
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            FakeFleet::at_tick(&sc, 0),
            0,
            HANG,
        );
        c.lockstep().unwrap();
        assert_eq!(c.stats.ticks, 21);
        assert_eq!(c.io.records, 21);
        let seqs: Vec<u64> = c.io.written.iter().map(|w| w.seq).collect();
        assert_eq!(seqs, (0..=20).collect::<Vec<_>>());
        assert!(c
            .io
            .written
            .iter()
            .all(|w| !w.sync && w.commands.iter().all(Option::is_some)));
        assert!(c.io.events.is_empty(), "{:?}", c.io.events);
        assert_eq!(c.stats.vehicles_lost, 0);
        assert!(c.stats.tick_span_s >= 0.0 && c.stats.tick_us.count == 20);
    }

    #[test]
    fn a_formation_loop_every_5_steps_exchanges_at_control_steps_only() {
        let sc = scenario(20, 5, 3);
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            FakeFleet::at_tick(&sc, 0),
            0,
            HANG,
        );
        c.lockstep().unwrap();
        let seqs: Vec<u64> = c.io.written.iter().map(|w| w.seq).collect();
        assert_eq!(seqs, [0, 5, 10, 15, 20]);
        assert_eq!(c.stats.ticks, 5);
    }

    #[test]
    fn a_dead_vehicle_is_lost_at_the_first_liveness_check_and_the_survivors_fly_on() {
        let sc = scenario(20, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        fleet.vehicles[1].dies_after = Some(5);
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.lockstep().unwrap();
        assert_eq!(c.io.event_kinds(), ["fault_detected", "reconfigured"]);
        let lost = &c.io.events[0];
        assert_eq!(
            lost.kind,
            EventKind::FaultDetected {
                cause: LossCause::Exited,
                detail: None,
            }
        );
        assert_eq!((lost.vehicle_id, lost.t_s), (Some(2), sc.time_s(6)));
        assert_eq!(
            c.io.events[1].kind,
            EventKind::Reconfigured {
                n_active: 2,
                active: vec![1, 3]
            }
        );
        // Excluded from tick 6 on; one idle wait (20 ms) to notice, not the hang deadline.
        assert!(c.io.written[6..].iter().all(|w| w.commands[1].is_none()));
        assert!(c.io.written[..6].iter().all(|w| w.commands[1].is_some()));
        assert_eq!(c.io.clock_advanced(), Duration::from_millis(20));
        assert_eq!((c.stats.ticks, c.stats.vehicles_lost), (21, 1));
    }

    #[test]
    fn a_silent_vehicle_is_lost_after_the_hang_deadline_and_rejoins_when_it_speaks_again() {
        let sc = scenario(60, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        fleet.vehicles[2].silent = 5..40;
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.lockstep().unwrap();
        assert_eq!(
            c.io.event_kinds(),
            ["fault_detected", "reconfigured", "rejoined", "reconfigured"]
        );
        let e = &c.io.events;
        assert_eq!(
            e[0].kind,
            EventKind::FaultDetected {
                cause: LossCause::Deadline,
                detail: None,
            }
        );
        assert_eq!((e[0].vehicle_id, e[0].t_s), (Some(3), sc.time_s(5)));
        assert_eq!((e[2].vehicle_id, e[2].t_s), (Some(3), sc.time_s(40)));
        assert_eq!(
            e[3].kind,
            EventKind::Reconfigured {
                n_active: 3,
                active: vec![1, 2, 3]
            }
        );
        // Waited just past the deadline (checks every 20 ms), then never again.
        let waited = c.io.clock_advanced();
        assert!(
            waited > HANG && waited <= HANG + Duration::from_millis(40),
            "{waited:?}"
        );
        assert!(c.io.written[5..40].iter().all(|w| w.commands[2].is_none()));
        assert!(c.io.written[40..].iter().all(|w| w.commands[2].is_some()));
        assert_eq!((c.stats.vehicles_lost, c.stats.vehicles_rejoined), (1, 1));
    }

    #[test]
    fn a_fleet_gone_ahead_of_the_coordinator_is_followed_with_a_sync() {
        let sc = scenario(30, 1, 3);
        // The coordinator was stopped: every vehicle is at tick 12 already.
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            FakeFleet::at_tick(&sc, 12),
            0,
            HANG,
        );
        c.lockstep().unwrap();
        assert_eq!(c.io.written[0].seq, 12);
        assert!(c.io.written[0].sync);
        assert!(c.io.written[1..].iter().all(|w| !w.sync));
        assert_eq!(c.io.written[1].seq, 12);
        assert_eq!(c.stats.ticks, 30 - 12 + 1);
    }

    #[test]
    fn a_restarted_coordinator_meets_the_fleet_at_a_rendezvous_ahead_of_every_vehicle() {
        let sc = scenario(100, 1, 3);
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            FakeFleet::at_tick(&sc, 30),
            1,
            HANG,
        );
        assert!(
            c.fleet.active_ids().is_empty(),
            "a restarted coordinator counts no one in"
        );
        c.lockstep().unwrap();
        assert_eq!(
            c.io.written[0].seq, 35,
            "5 ticks ahead of the most advanced"
        );
        assert!(c.io.written[0].sync);
        assert_eq!(c.io.written[1].seq, 35);
        assert!(c.io.written[1].commands.iter().all(Option::is_some));
        assert_eq!(c.stats.vehicles_rejoined, 3);
        assert_eq!(
            c.io.event_kinds(),
            ["rejoined", "rejoined", "rejoined", "reconfigured"]
        );
        // It listened for 5 periods (at least 50 ms) before inviting them.
        assert!(c.io.clock_advanced() >= Duration::from_millis(50));
    }

    #[test]
    fn report_points_pause_the_lockstep_for_the_launchers_go() {
        let sc = scenario(20, 1, 3);
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            FakeFleet::at_tick(&sc, 0),
            0,
            HANG,
        );
        c.report_at = vec![0.05, 0.05 + 1e-12, 0.15];
        c.lockstep().unwrap();
        assert_eq!(c.io.reports, [0.05, 0.05 + 1e-12, 0.15]);
        assert_eq!(c.io.gos, 3);
    }

    #[test]
    fn with_nobody_left_the_coordinator_invites_whoever_comes_back_and_a_stop_ends_it() {
        let sc = scenario(100, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        for v in &mut fleet.vehicles {
            v.dies_after = Some(3);
        }
        fleet.stop_after_waits = Some(40);
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.lockstep().unwrap();
        assert!(c.stats.stopped_early);
        assert_eq!(c.stats.vehicles_lost, 3);
        let syncs: Vec<u64> =
            c.io.written
                .iter()
                .filter(|w| w.sync)
                .map(|w| w.seq)
                .collect();
        assert!(
            syncs.len() >= 5 && syncs.iter().all(|&s| s == 4),
            "{syncs:?}"
        );
    }

    fn lost_with(c: &Coordinator<'_, FakeFleet>) -> Vec<(Option<u32>, LossCause, String, f64)> {
        c.io.events
            .iter()
            .filter_map(|e| match &e.kind {
                EventKind::FaultDetected { cause, detail } => Some((
                    e.vehicle_id,
                    *cause,
                    detail.clone().unwrap_or_default(),
                    e.t_s,
                )),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_vehicle_sending_garbage_is_quarantined_and_never_reaches_another_vehicles_command() {
        let sc = scenario(30, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        fleet.vehicles[2].garbage_from = Some(10);
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.lockstep().unwrap();
        let lost = lost_with(&c);
        assert_eq!(lost.len(), 1, "{lost:?}");
        let (id, cause, why, t_s) = &lost[0];
        assert_eq!(
            (*id, *cause, *t_s),
            (Some(3), LossCause::Invalid, sc.time_s(10))
        );
        assert!(
            why.contains("vehicle 3 sent `x_m` = NaN is not finite"),
            "{why}"
        );
        assert_eq!(c.stats.ticks, 31, "the others fly to the end");
        assert!(c.stats.rejected_samples >= 21, "every later state refused");
        for w in &c.io.written {
            assert!(w
                .commands
                .iter()
                .flatten()
                .all(|u| u.x.is_finite() && u.y.is_finite()));
        }
        assert!(c.io.written[10..].iter().all(|w| w.commands[2].is_none()));
        assert_eq!(
            c.io.clock_advanced(),
            Duration::ZERO,
            "refused at once, no deadline"
        );
    }

    #[test]
    fn a_state_from_another_process_or_a_sequence_going_back_is_refused() {
        let sc = scenario(30, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        fleet.vehicles[0].impostor_from = Some(8);
        fleet.vehicles[1].stale_at = Some(12);
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.lockstep().unwrap();
        let lost = lost_with(&c);
        let impostor = lost
            .iter()
            .find(|l| l.0 == Some(1))
            .expect("vehicle 1 quarantined");
        assert!(
            impostor.2.contains("from pid 1101, whose process is 101"),
            "{impostor:?}"
        );
        assert_eq!(impostor.3, sc.time_s(8));
        let stale = lost
            .iter()
            .find(|l| l.0 == Some(2))
            .expect("vehicle 2 quarantined");
        assert!(stale.2.contains("sent tick 2 after tick 11"), "{stale:?}");
        // The stale one is back with its next state; the impostor's states are all refused.
        let rejoined: Vec<_> =
            c.io.events
                .iter()
                .filter(|e| e.kind_name() == "rejoined")
                .collect();
        assert_eq!(rejoined.len(), 1);
        assert_eq!(rejoined[0].vehicle_id, Some(2));
        assert!(c.io.written.last().unwrap().commands[0].is_none());
    }

    #[test]
    fn with_nobody_left_the_run_ends_with_an_error_after_the_alone_deadline() {
        let sc = scenario(100, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        for v in &mut fleet.vehicles {
            v.dies_after = Some(3);
        }
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.alone_deadline = Duration::from_secs(2);
        let e = c.lockstep().unwrap_err().to_string();
        assert!(e.contains("no vehicle left in the formation"), "{e}");
        assert!(e.contains("since t = 0.04 s"), "{e}");
        let waited = c.io.clock_advanced();
        assert!(
            waited > Duration::from_secs(2) && waited < Duration::from_secs(3),
            "{waited:?}"
        );
        assert!(!c.stats.stopped_early);
    }

    #[test]
    fn vehicles_that_paced_on_to_the_end_and_left_are_not_waited_for_nor_lost() {
        let sc = scenario(30, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        for v in &mut fleet.vehicles {
            // Their state of tick 25 never comes: their done message took its place.
            v.leaves_at = Some(25);
        }
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.lockstep().unwrap();
        assert_eq!(c.stats.ticks, 31);
        assert!(c.io.events.is_empty(), "{:?}", c.io.events);
        assert_eq!(c.io.clock_advanced(), Duration::ZERO, "nobody waited for");
    }

    #[test]
    fn a_vehicle_due_back_is_waited_for_at_its_tick_and_rejoins_exactly_there() {
        let sc = scenario(60, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        // Frozen from tick 1 until 1 s of wall time has passed: the fleet is at tick 40 long
        // before that, and the fault plan says it is back at t = 0.40 s.
        fleet.vehicles[2].thaws_at = Some(Duration::from_secs(1));
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.rejoin_at = vec![(2, sc.time_s(40))];
        c.lockstep().unwrap();
        let rejoined: Vec<_> =
            c.io.events
                .iter()
                .filter(|e| e.kind_name() == "rejoined")
                .map(|e| (e.vehicle_id, e.t_s))
                .collect();
        assert_eq!(rejoined, [(Some(3), sc.time_s(40))]);
        assert!(c.io.clock_advanced() >= Duration::from_secs(1), "it waited");
        // Nobody got a command of tick 40 before vehicle 3 was back: the first is for all.
        let first_40 =
            c.io.written
                .iter()
                .find(|w| w.seq == 40 && !w.sync)
                .unwrap();
        assert!(first_40.commands.iter().all(Option::is_some));
        assert!(
            c.io.written.iter().any(|w| w.seq == 40 && w.sync),
            "invited"
        );
        let before: Vec<_> =
            c.io.written
                .iter()
                .filter(|w| !w.sync && w.seq < 40)
                .collect();
        assert!(before[1..].iter().all(|w| w.commands[2].is_none()));
        assert_eq!(c.stats.ticks, 61);
    }

    #[test]
    fn a_vehicle_not_back_by_the_rejoin_deadline_is_named_and_the_fleet_goes_on() {
        let sc = scenario(60, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        fleet.vehicles[2].thaws_at = Some(Duration::from_secs(3600));
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.rejoin_at = vec![(2, sc.time_s(40))];
        c.rejoin_deadline = Duration::from_secs(2);
        c.lockstep().unwrap();
        let missed: Vec<_> =
            c.io.events
                .iter()
                .filter(|e| e.kind_name() == "rejoin_missed")
                .map(|e| (e.vehicle_id, e.t_s, e.kind.clone()))
                .collect();
        assert_eq!(
            missed,
            [(
                Some(3),
                sc.time_s(40),
                EventKind::RejoinMissed { waited_ms: 2000 }
            )]
        );
        let waited = c.io.clock_advanced();
        assert!(
            waited > Duration::from_secs(2) && waited < Duration::from_secs(3),
            "{waited:?}"
        );
        assert_eq!(c.stats.ticks, 61);
        assert!(c.io.written.last().unwrap().commands[2].is_none());
    }

    #[test]
    fn with_everyone_down_and_restarts_due_time_goes_on_to_their_tick_without_waiting() {
        let sc = scenario(60, 1, 3);
        let mut fleet = FakeFleet::at_tick(&sc, 0);
        for v in &mut fleet.vehicles {
            v.dies_after = Some(3);
            v.restarts_at = Some(30);
        }
        let mut c = Coordinator::new(&sc, crate::testing::paper(), fleet, 0, HANG);
        c.rejoin_at = (0..3).map(|i| (i, sc.time_s(30))).collect();
        c.lockstep().unwrap();
        assert_eq!(c.stats.ticks, 61, "every tick stepped");
        assert_eq!(c.stats.vehicles_rejoined, 3);
        let rejoined: Vec<_> =
            c.io.events
                .iter()
                .filter(|e| e.kind_name() == "rejoined")
                .map(|e| (e.vehicle_id, e.t_s))
                .collect();
        assert_eq!(
            rejoined,
            [1, 2, 3].map(|id| (Some(id), sc.time_s(30))),
            "each at its tick"
        );
        // Ticks 4..30 went by with nobody to wait for: one idle wait to see the deaths.
        assert!(
            c.io.clock_advanced() < Duration::from_millis(100),
            "{:?}",
            c.io.clock_advanced()
        );
        let w30 =
            c.io.written
                .iter()
                .find(|w| w.seq == 30 && !w.sync)
                .unwrap();
        assert!(w30.commands.iter().all(Option::is_some));
    }

    #[test]
    fn a_coordinator_frozen_in_its_stop_window_meets_the_fleet_at_the_windows_end() {
        let sc = scenario(60, 1, 3);
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            FakeFleet::at_tick(&sc, 0),
            0,
            HANG,
        );
        c.report_at = vec![0.2, 0.45];
        c.pauses = vec![(0.2, 0.45)];
        c.lockstep().unwrap();
        // No command of ticks 20..45: it was frozen after the states of tick 20.
        let stepped: Vec<u64> =
            c.io.written
                .iter()
                .filter(|w| !w.sync)
                .map(|w| w.seq)
                .collect();
        assert_eq!(stepped, (0..20).chain(45..=60).collect::<Vec<_>>());
        assert!(
            c.io.written.iter().any(|w| w.sync && w.seq == 45),
            "invited to 45"
        );
        assert_eq!(c.io.reports, [0.2, 0.45]);
        assert!(c.io.events.is_empty(), "nobody lost: {:?}", c.io.events);
    }

    #[test]
    fn a_coordinator_restarted_by_a_fault_meets_the_fleet_at_the_faults_tick() {
        let sc = scenario(100, 1, 3);
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            FakeFleet::at_tick(&sc, 30),
            1,
            HANG,
        );
        c.rendezvous_at = Some(0.7);
        c.lockstep().unwrap();
        assert_eq!(c.io.written[0].seq, 70);
        assert!(c.io.written[0].sync);
        assert_eq!(c.stats.ticks, 100 - 70 + 1);
    }
}
