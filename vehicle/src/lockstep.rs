//! The lockstep loop of a vehicle: at a control step k publish the state of tick k, wait for
//! the command of tick k, step; between control steps, step on the held command. Its
//! decisions — safe mode when the coordinator is gone (its process exited, or silent past the
//! deadline), the pace of a vehicle on its own, a rendezvous a (re)started coordinator asks
//! for (SYNC), a replay in safe mode of the steps it missed when the fleet went on without it
//! (it was frozen, or its process restarted) — are made here against an injected
//! [`VehicleIo`], so the unit tests below drive them with a fake clock.

use crate::io::VehicleIo;
use crate::vehicle::{Order, Vehicle};
use anyhow::Result;
use shoal_ipc::clock::LazyInstant;
use shoal_ipc::protocol::{VehicleCommandMsg, VehicleStateMsg, COMMAND_FLAG_SYNC, STATE_FLAG_DONE};
use shoal_ipc::sched::idle_timeout;
use std::time::Duration;

/// A vehicle holding for a lost coordinator with no word from the launcher (it died too)
/// goes on alone after this long.
const HOLD_ALONE: Duration = Duration::from_secs(60);

/// The newest command a drain found: (seq, coordinator incarnation, order, SYNC, pid), and
/// the message.
type Newest = (u64, u32, Order, bool, u32, VehicleCommandMsg);

impl<Io: VehicleIo> Vehicle<'_, Io> {
    /// Runs the lockstep loop to the end of the scenario (or a stop).
    pub fn lockstep(&mut self) -> Result<()> {
        // Map the peers' segments before the first tick (see the coordinator's `lockstep`).
        self.io.connect()?;
        tracing::debug!("connected to the coordinator's ports");
        let mut k: u64 = 0;
        let mut last_cmd_seen: Option<(u32, u64)> = None;
        if let Some(t_resume) = self.resumed_at {
            // A restarted vehicle goes on after its last logged row; the fleet's next command
            // (or SYNC) says how far it is ahead, and the missed steps are replayed.
            k = ((t_resume / self.sc.dt_s).round() as u64) + 1;
        }
        // The coordinator deadline's clock: from the first liveness check after the last new
        // command or bell (reset by each, so the every-tick path reads no clock).
        let mut since_command = LazyInstant::default();
        let idle = idle_timeout(self.sc.n());
        // The order of the last exchange, held until the next control step.
        let mut held = Order::Hold;
        // The coordinator is lost (exited, or silent past the deadline): hold at this tick.
        let mut lost_coordinator = false;
        let mut holding_since = LazyInstant::default();
        'steps: while k <= self.sc.steps {
            // Between control steps nothing is exchanged: the vehicle's own loop runs on the
            // held command. A vehicle pacing itself (safe mode) listens every step.
            if !self.sc.is_control_step(k) && !self.safe {
                self.control_log_advance(k, held)?;
                k += 1;
                continue;
            }
            let m = self.state_msg(k);
            self.io.send_state(&m, true)?;
            // Pacing (safe mode) from the step's start, or from the moment the vehicle began
            // pacing within it.
            let mut step_clock = LazyInstant::default();
            if self.safe {
                step_clock.mark_now(&self.io);
            }
            // Liveness is checked after a wait without news, and at least every `idle`
            // through wake-ups that bring none of ours (timed from the first of them).
            let mut last_check = LazyInstant::default();
            let mut check_liveness = false;
            let mut woken = false;
            let order = loop {
                if let Some((seq, inc, o, sync, pid, msg)) = self.newest_command(k)? {
                    let new = last_cmd_seen != Some((inc, seq));
                    last_cmd_seen = Some((inc, seq));
                    if new {
                        self.io.watch_coordinator(pid);
                        since_command.reset();
                        lost_coordinator = false;
                        holding_since.reset();
                    }
                    // The fleet's tick: a SYNC names it; a command of a later tick than ours
                    // (we were frozen, or restarted) means the fleet meets at its next one.
                    let fleet_at = match (sync, seq > k) {
                        (true, _) => seq,
                        (false, true) => self.sc.next_control_step(seq + 1),
                        (false, false) => k,
                    };
                    if !sync && seq >= k {
                        // Excluded or steered: said once, before a replay it makes quiet.
                        self.heed(o, self.sc.time_s(k));
                    }
                    if fleet_at > k {
                        // In safe mode already (the coordinator was lost), the replay goes on
                        // in it; safe mode ends where the fleet is.
                        self.replay_missed(k, fleet_at)?;
                        k = fleet_at;
                        if new {
                            self.set_safe(false, self.sc.time_s(k), "coordinator present");
                        }
                        if k > self.sc.steps {
                            break 'steps;
                        }
                        let m = self.state_msg(k);
                        self.io.send_state(&m, true)?;
                        continue;
                    }
                    if new {
                        self.set_safe(false, self.sc.time_s(k), "coordinator present");
                    }
                    if sync && seq == k {
                        // Already here: announce the state the coordinator waits for.
                        let m = self.state_msg(k);
                        self.io.send_state(&m, true)?;
                    } else if !sync && seq == k {
                        break self.fly(k, o, &msg)?;
                    }
                }
                if self.safe && lost_coordinator {
                    if self.hold_for_coordinator(&mut holding_since) {
                        self.replay_missed(k, self.sc.steps + 1)?;
                        break 'steps;
                    }
                } else if self.safe {
                    if step_clock.elapsed(&self.io) >= self.period {
                        break Order::Hold;
                    }
                } else if check_liveness || (woken && last_check.elapsed(&self.io) >= idle) {
                    // Only after a wait without news (or a timeout's worth of them): not a
                    // ppoll on every wake-up.
                    if self.io.coordinator_exited() {
                        self.set_safe(true, self.sc.time_s(k), "coordinator process exited");
                        lost_coordinator = true;
                    } else if since_command.elapsed(&self.io) > self.deadline {
                        self.set_safe(true, self.sc.time_s(k), "no command within the deadline");
                        lost_coordinator = true;
                    }
                    last_check.mark_now(&self.io);
                }
                if self.io.stop_requested() {
                    self.stats.stopped_early = true;
                    return Ok(());
                }
                // Pacing at wall-clock pace: wake up in time for the next step.
                let timeout = if self.safe && !lost_coordinator {
                    idle.min(self.period.saturating_sub(step_clock.elapsed(&self.io)))
                } else {
                    idle
                };
                let woke = self.io.wait_command(timeout)?;
                if woke {
                    // The coordinator's bell: it is alive and writing, if only the same SYNC
                    // again while the fleet waits for a vehicle coming back.
                    since_command.reset();
                }
                check_liveness = !woke;
                woken |= woke;
            };
            held = order;
            self.control_log_advance(k, order)?;
            k += 1;
        }
        let mut done = VehicleStateMsg::new(
            self.core.vehicle_id,
            self.sc.steps + 1,
            self.sc.duration_s,
            self.incarnation,
            &self.core.state,
        );
        done.flags |= STATE_FLAG_DONE;
        self.io.send_state(&done, true)?;
        Ok(())
    }

    /// The newest command on the board, if any; a refused one is logged as refused at step
    /// `k` (the newest refusal of the drain).
    fn newest_command(&mut self, k: u64) -> Result<Option<Newest>> {
        let mut got: Option<Newest> = None;
        let mut refused = None;
        self.io.drain_commands(|m, verdict| match verdict {
            Ok(()) => {
                let sync = m.flags & COMMAND_FLAG_SYNC != 0;
                if got.is_none_or(|g| m.seq >= g.0) {
                    got = Some((m.seq, m.incarnation, Order::of(m), sync, m.pid, *m));
                }
            }
            Err(e) => refused = Some(e),
        })?;
        if let Some(e) = refused {
            self.refuse_command(k, &e);
        }
        Ok(got)
    }

    /// With the coordinator lost: the fleet's time is the coordinator's, so the vehicle holds
    /// at this tick (the same one in every run) until a coordinator is back and names the tick
    /// the fleet meets at; true when none is coming (the launcher is gone, or said nothing for
    /// [`HOLD_ALONE`]), and the vehicle goes on alone.
    fn hold_for_coordinator(&mut self, holding_since: &mut LazyInstant) -> bool {
        let waited = holding_since.elapsed(&self.io);
        let alone = self.io.alone();
        if !alone && waited > HOLD_ALONE {
            tracing::warn!(?waited, "no coordinator, no word from the launcher");
        }
        alone || waited > HOLD_ALONE
    }
}

#[cfg(test)]
mod tests {
    use crate::testing::{command, scenario, sync, FakeIo, Said};
    use crate::vehicle::Vehicle;
    use shoal_core::vehicle::VehicleCore;
    use shoal_ipc::protocol::STATE_FLAG_DONE;
    use std::time::Duration;

    /// A vehicle 1 of the triangle, `steps` steps long, over `io`.
    fn vehicle(sc: &shoal_core::scenario::Scenario, io: FakeIo) -> Vehicle<'_, FakeIo> {
        let core = VehicleCore::new(&sc.vehicles[0]);
        Vehicle::new(sc, io, core, 0)
    }

    #[test]
    fn a_vehicle_answered_every_tick_logs_one_row_per_step_and_says_it_is_done() {
        let sc = scenario(20, 1);
        let io = FakeIo::answering(|state| Some(command(state.seq, 0.5, 0.0)));
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        assert_eq!(v.stats.rows, 21);
        assert_eq!(v.stats.safe_steps, 0);
        assert!(!v.safe);
        let rows = &v.io.rows;
        assert!(
            rows.iter().all(|r| r.u1_mps2 == 0.5),
            "followed every command"
        );
        assert_eq!(
            rows.iter().map(|r| r.t_s).collect::<Vec<_>>(),
            sc_times(&sc)
        );
        let last = v.io.states.last().unwrap();
        assert_eq!(
            (last.seq, last.flags & STATE_FLAG_DONE),
            (21, STATE_FLAG_DONE)
        );
        assert!(v.io.said.is_empty(), "no event: {:?}", v.io.said);
        assert_eq!(v.io.clock_advanced(), Duration::ZERO, "never waited");
    }

    fn sc_times(sc: &shoal_core::scenario::Scenario) -> Vec<f64> {
        (0..=sc.steps).map(|k| sc.time_s(k)).collect()
    }

    #[test]
    fn between_control_steps_a_vehicle_holds_its_last_command_and_exchanges_nothing() {
        let sc = scenario(20, 5);
        let io = FakeIo::answering(|state| Some(command(state.seq, state.seq as f64, 0.0)));
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        assert_eq!(v.stats.rows, 21);
        // States only at control steps (0, 5, ..., 20), then the last one.
        let seqs: Vec<u64> = v.io.states.iter().map(|s| s.seq).collect();
        assert_eq!(seqs, [0, 5, 10, 15, 20, 21]);
        for r in &v.io.rows {
            let k = (r.t_s / sc.dt_s).round();
            assert_eq!(r.u1_mps2, (k / 5.0).floor() * 5.0, "t = {}", r.t_s);
        }
    }

    #[test]
    fn a_silent_coordinator_is_lost_after_the_deadline_and_the_vehicle_holds_at_its_tick_until_told_alone(
    ) {
        let sc = scenario(40, 1);
        // Answers ticks 0..=9, then never again; the launcher says `alone` after 100 waits.
        let mut io =
            FakeIo::answering(|state| (state.seq < 10).then(|| command(state.seq, 1.0, 0.0)));
        io.alone_after_waits = Some(100);
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        assert_eq!(v.stats.rows, 41, "it logs every step, on its own");
        let on: Vec<_> = v.io.safe_mode_changes();
        assert_eq!(on.len(), 1);
        assert!(on[0].0 && on[0].2.contains("deadline"), "{on:?}");
        assert_eq!(on[0].1, sc.time_s(10), "lost while waiting for tick 10");
        // It held at tick 10 (no state of a later tick sent) until `alone`, 100 waits of
        // 20 ms, then replayed the rest at once.
        assert_eq!(
            v.io.states
                .iter()
                .filter(|s| s.seq > 10 && s.seq <= 40)
                .count(),
            0
        );
        assert_eq!(v.io.clock_advanced(), Duration::from_millis(100 * 20));
        assert_eq!((v.stats.safe_steps, v.stats.replayed_steps), (31, 31));
        assert!(v.io.rows[10..]
            .iter()
            .all(|r| r.u1_mps2 == 0.0 && r.surge_force_n == 0.0));
        assert!(
            !v.io.following(),
            "a lost coordinator is not followed any more"
        );
    }

    #[test]
    fn a_vehicle_holding_for_a_coordinator_with_no_word_at_all_goes_on_alone_after_a_minute() {
        let sc = scenario(40, 1);
        let io = FakeIo::answering(|state| (state.seq < 10).then(|| command(state.seq, 1.0, 0.0)));
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        assert_eq!(v.stats.rows, 41);
        let held = v.io.clock_advanced();
        assert!(
            held > Duration::from_secs(60) && held < Duration::from_secs(62),
            "{held:?}"
        );
    }

    #[test]
    fn a_coordinator_whose_process_exited_is_lost_at_the_first_liveness_check() {
        let sc = scenario(10, 1);
        let mut io =
            FakeIo::answering(|state| (state.seq < 3).then(|| command(state.seq, 1.0, 0.0)));
        io.coordinator_exits_after = Some(3);
        io.alone_after_waits = Some(2);
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        let on = v.io.safe_mode_changes();
        assert!(on[0].0 && on[0].2.contains("exited"), "{on:?}");
        // One idle wait (no news), then the pidfd says so: well before the deadline.
        assert!(
            v.io.clock_advanced() < v.deadline,
            "{:?}",
            v.io.clock_advanced()
        );
    }

    #[test]
    fn an_excluded_vehicle_says_so_once_however_often_the_fleet_leaves_it_behind_and_once_when_back(
    ) {
        let sc = scenario(40, 1);
        // Excluded (active = 0) from tick 10 to 19, the fleet two ticks ahead at every other
        // one of them (it no longer waits for this vehicle); steered again from tick 20.
        let io = FakeIo::answering(|state| {
            let k = state.seq;
            let mut m = command(k, 1.0, 0.0);
            if (10..20).contains(&k) {
                m.active = 0;
                if k % 2 == 1 {
                    m.seq = k + 2;
                }
            }
            Some(m)
        });
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        let changes = v.io.safe_mode_changes();
        assert_eq!(changes.len(), 2, "{changes:?}");
        assert!(changes[0].0 && changes[0].2.starts_with("excluded from the formation"));
        assert_eq!(changes[0].1, sc.time_s(10));
        assert!(!changes[1].0 && changes[1].2 == "back in the formation");
        assert!(v.stats.replayed_steps > 0, "it was left behind");
        // Every step logged once; held while excluded, followed otherwise.
        let times: Vec<f64> = v.io.rows.iter().map(|r| r.t_s).collect();
        assert_eq!(times, sc_times(&sc));
        assert!(v.io.rows[10..20].iter().all(|r| r.u1_mps2 == 0.0));
        assert!(v.io.rows[22..].iter().all(|r| r.u1_mps2 == 1.0));
    }

    #[test]
    fn a_command_ahead_of_the_vehicle_makes_it_replay_the_missed_steps_in_safe_mode_to_the_fleets_next_tick(
    ) {
        let sc = scenario(30, 1);
        // The coordinator is at tick 12 when the vehicle sends tick 2: it answers 12.
        let io = FakeIo::answering(|state| {
            Some(command(
                if state.seq == 2 { 12 } else { state.seq },
                1.0,
                0.0,
            ))
        });
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        assert_eq!(v.stats.replayed_steps, 11, "2 -> 13");
        let seqs: Vec<u64> = v.io.states.iter().map(|s| s.seq).collect();
        assert_eq!(&seqs[..4], [0, 1, 2, 13]);
        // Every step is logged, the missed ones in safe mode; no gap, no jump.
        assert_eq!(v.stats.rows, 31);
        let times: Vec<f64> = v.io.rows.iter().map(|r| r.t_s).collect();
        assert_eq!(times, sc_times(&sc));
        assert!(v.io.rows[2..13]
            .iter()
            .all(|r| r.u1_mps2 == 0.0 && r.surge_force_n == 0.0));
        assert!(v.io.rows[13..].iter().all(|r| r.u1_mps2 == 1.0));
        let changes = v.io.safe_mode_changes();
        assert_eq!(changes.len(), 2, "{changes:?}");
        assert!(changes[0].0 && changes[0].2.contains("missed t = 0.02 s to 0.13 s"));
        assert_eq!((changes[0].1, changes[1].1), (sc.time_s(2), sc.time_s(13)));
        assert!(!changes[1].0 && !v.safe);
        assert_eq!(v.io.clock_advanced(), Duration::ZERO, "replayed, not paced");
    }

    #[test]
    fn a_sync_ahead_makes_the_vehicle_replay_holding_to_the_rendezvous_and_wait_there() {
        let sc = scenario(40, 1);
        // A restarted coordinator invites everyone to tick 20; it answers every tick from 20.
        let io = FakeIo::answering(|state| {
            if state.seq < 20 {
                Some(sync(20))
            } else {
                Some(command(state.seq, 1.0, 0.0))
            }
        });
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        assert_eq!(v.stats.rows, 41);
        // Steps 0..=19 are replayed holding, at once, without sending a state.
        let seqs: Vec<u64> = v.io.states.iter().map(|s| s.seq).collect();
        assert_eq!(&seqs[..3], [0, 20, 21]);
        assert!(v.io.rows[..20].iter().all(|r| r.u1_mps2 == 0.0));
        assert!(v.io.rows[20..].iter().all(|r| r.u1_mps2 == 1.0));
        assert_eq!(v.io.clock_advanced(), Duration::ZERO);
        assert_eq!((v.stats.safe_steps, v.stats.replayed_steps), (20, 20));
    }

    #[test]
    fn a_coordinator_back_after_safe_mode_is_followed_again_from_the_tick_it_names() {
        let sc = scenario(200, 1);
        // Silent from tick 5 (frozen, or dead); after 100 waits a coordinator invites the
        // fleet to tick 100 and answers every tick from there.
        let mut io = FakeIo::answering(|state| {
            (!(5..100).contains(&state.seq)).then(|| command(state.seq, 1.0, 0.0))
        });
        io.sync_after_waits = Some((100, 100));
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        let changes = v.io.safe_mode_changes();
        assert_eq!(changes.len(), 2, "{changes:?}");
        assert!(changes[0].0 && !changes[1].0);
        assert_eq!((changes[0].1, changes[1].1), (sc.time_s(5), sc.time_s(100)));
        assert!(!v.safe);
        // Held at tick 5, then replayed 5..100 holding, then followed again.
        let seqs: Vec<u64> = v.io.states.iter().map(|s| s.seq).collect();
        assert_eq!(&seqs[5..8], [5, 100, 101]);
        assert_eq!(v.stats.rows, 201);
        assert!(v.io.rows[5..100].iter().all(|r| r.u1_mps2 == 0.0));
        assert!(v.io.rows[100..].iter().all(|r| r.u1_mps2 == 1.0));
        assert!(v.io.following());
    }

    #[test]
    fn a_stop_request_ends_the_loop_early_and_says_so() {
        let sc = scenario(100, 1);
        let mut io =
            FakeIo::answering(|state| (state.seq < 5).then(|| command(state.seq, 1.0, 0.0)));
        io.stop_after_waits = Some(3);
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        assert!(v.stats.stopped_early);
        assert_eq!(v.stats.rows, 5);
        assert!(v.io.states.iter().all(|s| s.flags & STATE_FLAG_DONE == 0));
        assert!(!v.io.said.iter().any(|s| matches!(s, Said::SafeMode { .. })));
    }

    #[test]
    fn a_restarted_vehicle_goes_on_after_its_last_logged_step_and_replays_to_the_fleet() {
        let sc = scenario(30, 1);
        let io = FakeIo::answering(|state| Some(command(state.seq, 1.0, 0.0)));
        let mut v = vehicle(&sc, io);
        v.incarnation = 1;
        v.resumed_at = Some(sc.time_s(12));
        v.lockstep().unwrap();
        assert_eq!(v.io.states[0].seq, 13);
        assert_eq!(v.io.states[0].incarnation, 1);
        assert_eq!(v.stats.rows, 30 - 12);
        assert_eq!(v.stats.replayed_steps, 0, "the fleet was at its tick");
    }

    #[test]
    fn a_restarted_vehicle_behind_the_fleet_replays_to_the_sync_it_is_invited_to() {
        let sc = scenario(60, 1);
        // The fleet waits at tick 40 for the restarted vehicle (which logged up to 12).
        let io = FakeIo::answering(|state| {
            if state.seq < 40 {
                Some(sync(40))
            } else {
                Some(command(state.seq, 1.0, 0.0))
            }
        });
        let mut v = vehicle(&sc, io);
        v.incarnation = 1;
        v.resumed_at = Some(sc.time_s(12));
        v.lockstep().unwrap();
        let seqs: Vec<u64> = v.io.states.iter().map(|s| s.seq).collect();
        assert_eq!(&seqs[..3], [13, 40, 41]);
        assert_eq!(v.io.rows.first().unwrap().t_s, sc.time_s(13));
        assert_eq!(v.stats.rows, 60 - 12);
        assert_eq!(v.stats.replayed_steps, 40 - 13);
        assert!(v.io.rows[..27].iter().all(|r| r.u1_mps2 == 0.0));
    }

    #[test]
    fn a_garbage_command_is_never_applied_and_puts_the_vehicle_in_safe_mode_until_a_good_one() {
        let sc = scenario(40, 1);
        // Ticks 10..20 come with NaN commands.
        let io = FakeIo::answering(|state| {
            let u1 = if (10..20).contains(&state.seq) {
                f64::NAN
            } else {
                1.0
            };
            Some(command(state.seq, u1, 0.0))
        });
        let mut v = vehicle(&sc, io);
        v.lockstep().unwrap();
        assert!(v
            .io
            .rows
            .iter()
            .all(|r| r.u1_mps2.is_finite() && r.surge_force_n.is_finite()));
        let changes = v.io.safe_mode_changes();
        assert!(
            changes[0].0 && changes[0].2.contains("invalid command"),
            "{changes:?}"
        );
        assert!(changes[0].2.contains("`u1_mps2` = NaN"), "{changes:?}");
        assert_eq!(changes[0].1, sc.time_s(10));
        assert!(!changes.last().unwrap().0, "back when a valid command came");
        assert_eq!(v.stats.rejected_commands, 10);
        assert!(
            v.io.rows[10..20].iter().all(|r| r.u1_mps2 == 0.0),
            "held, not followed"
        );
        assert!(v.io.rows[20..].iter().all(|r| r.u1_mps2 == 1.0));
    }
}
