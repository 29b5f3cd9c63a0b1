//! The realtime loop of a vehicle: each step on its own wall-clock schedule (staggered within
//! the period, see `sched::due_ns`), using the latest command the coordinator wrote. Its
//! decisions — a command too old (stale), no command yet, the coordinator silent past the
//! deadline or its process gone (safe mode), its last command (follow it to the end) — are
//! made here against an injected [`VehicleIo`]; the unit tests drive them with a fake clock.

use crate::io::VehicleIo;
use crate::vehicle::{Order, Vehicle};
use anyhow::{Context, Result};
use shoal_ipc::percentiles::{histogram, Percentiles};
use shoal_ipc::protocol::COMMAND_FLAG_SYNC;
use shoal_ipc::sched::{due_ns, Periodic};
use std::time::Instant;

/// The command a vehicle holds: (seq, coordinator incarnation, t_s, order, wall instant
/// received).
type Held = (u64, u32, f64, Order, Instant);

impl<Io: VehicleIo> Vehicle<'_, Io> {
    /// Runs the realtime loop of a fleet started at CLOCK_MONOTONIC `t0_ns` to the end of the
    /// scenario (or a stop).
    pub fn realtime(&mut self, t0_ns: u64) -> Result<()> {
        let index = self.core.vehicle_id as usize - 1;
        let period_ns = self.period.as_secs_f64() * 1e9;
        let stale_after_s = 3.0 * self.sc.control_period_s();
        // The command deadline in simulated time (the wall deadline at this time scale).
        let deadline_sim_s = self.deadline.as_secs_f64() * self.sc.dt_s / self.period.as_secs_f64();
        let mut latest: Option<Held> = None;
        let mut hist = histogram().context("creating a latency histogram")?;
        // Map the peers' segments now, in the lead before t0, not in the first periods.
        self.io.connect()?;
        // A restarted vehicle joins the schedule where the clock is.
        let first = if self.incarnation > 0 {
            ((self.io.monotonic_ns().saturating_sub(t0_ns)) as f64 / period_ns).ceil() as u64
        } else {
            0
        };
        let who = Periodic::Vehicle {
            index,
            n: self.sc.n(),
        };
        let due_at = |k: u64| due_ns(who, t0_ns, period_ns, k);
        for k in first..=self.sc.steps {
            let due = due_at(k);
            // Sleep until due, waking at once if the coordinator process dies.
            let exited = self.io.sleep_until_or_coordinator_exit(due);
            // A coordinator that exits after its last tick has finished, not failed.
            let finished = latest.is_some_and(|l| self.last_command(l.0));
            if exited && !finished {
                self.set_safe(true, self.sc.time_s(k), "coordinator process exited");
                // A dead coordinator's last command does not bring the vehicle back.
                latest = None;
            }
            if exited {
                self.io.forget_coordinator();
                self.io.sleep_until(due);
            }
            let late_ns = self.io.monotonic_ns().saturating_sub(due);
            let _ = hist.record(late_ns.max(1));
            self.stats
                .wake_ups
                .record(late_ns, self.sc.time_s(k), period_ns);
            if self.io.stop_requested() {
                self.stats.stopped_early = true;
                return Ok(());
            }
            let mut newest: Option<(u64, u32, f64, Order, u32)> = None;
            let mut refused = None;
            self.io.drain_commands(|m, verdict| match verdict {
                Ok(()) => {
                    if m.flags & COMMAND_FLAG_SYNC == 0
                        && newest.is_none_or(|n| m.seq > n.0 || m.incarnation != n.1)
                    {
                        newest = Some((m.seq, m.incarnation, m.t_s, Order::of(m), m.pid));
                    }
                }
                Err(e) => refused = Some(e),
            })?;
            if let Some(e) = refused {
                self.refuse_command(k, &e);
                // What it held before is no longer to be trusted either.
                latest = None;
            }
            if let Some((seq, inc, t, o, pid)) = newest {
                if latest.is_none_or(|l| seq > l.0 || inc != l.1) {
                    latest = Some((seq, inc, t, o, self.io.now()));
                    self.io.watch_coordinator(pid);
                }
            }
            let t_s = self.sc.time_s(k);
            let m = self.state_msg(k);
            self.io.send_state(&m, false)?;
            // The watchdog, in simulated time: a command further than the deadline from this
            // step is not this step's, whoever was late — the coordinator (an old command) or
            // this vehicle (a command from ahead: it was frozen and is replaying the steps it
            // missed, in safe mode, as fast as it can). Only a command of its own time leaves
            // safe mode.
            self.following = None;
            let order = match latest {
                Some((seq, inc, t_cmd, o, _)) if (t_s - t_cmd).abs() <= deadline_sim_s => {
                    self.heed(o, t_s);
                    if t_s - t_cmd > stale_after_s {
                        self.stats.stale_commands += 1;
                    }
                    // What it consumed, for the replay record.
                    self.following = Some((seq, inc));
                    o
                }
                Some((_, _, t_cmd, _, _)) => {
                    if !self.safe {
                        let why = format!(
                            "no command within the deadline: the latest is of t = {t_cmd} s"
                        );
                        self.set_safe(true, t_s, &why);
                    }
                    Order::Hold
                }
                None if self.safe => Order::Hold,
                None => {
                    // No command yet: safe inputs (no surge, hold the heading).
                    self.stats.steps_without_command += 1;
                    Order::Hold
                }
            };
            self.control_log_advance(k, order)?;
        }
        self.stats.lateness_us = Percentiles::from_ns(&hist);
        // Exit after the fleet's last period, not during it: a process's exit (unmapping its
        // segments) costs milliseconds of CPU, and it made the last step of the vehicles still
        // due, and the coordinator's, 3-7 ms late at N = 32.
        self.io.sleep_until(due_at(self.sc.steps + 1));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::testing::{command, scenario, FakeIo};
    use crate::vehicle::Vehicle;
    use shoal_core::vehicle::VehicleCore;
    use std::time::Duration;

    const T0_NS: u64 = 1_000_000_000;

    fn vehicle(sc: &shoal_core::scenario::Scenario, io: FakeIo) -> Vehicle<'_, FakeIo> {
        let core = VehicleCore::new(&sc.vehicles[0]);
        let mut v = Vehicle::new(sc, io, core, 0);
        v.deadline = Duration::from_millis(50);
        v
    }

    #[test]
    fn a_realtime_vehicle_steps_on_its_schedule_with_the_latest_command() {
        let sc = scenario(30, 1);
        let io = FakeIo::answering(|s| Some(command(s.seq, s.seq as f64, 0.0)));
        let mut v = vehicle(&sc, io);
        v.realtime(T0_NS).unwrap();
        assert_eq!(v.stats.rows, 31);
        // Step 0 has no command yet; step k uses the answer to the state of step k - 1.
        assert_eq!(v.stats.steps_without_command, 1);
        for (k, r) in v.io.rows.iter().enumerate().skip(1) {
            assert_eq!(r.u1_mps2, (k - 1) as f64);
        }
        assert_eq!(v.stats.stale_commands, 0);
        assert_eq!(v.stats.wake_ups.missed_deadlines, 0);
        // It stays until the fleet's last period is over: 31 periods after t0.
        assert_eq!(v.io.clock_advanced(), v.period * 31);
        assert_eq!(v.stats.lateness_us.count, 31);
    }

    #[test]
    fn an_old_command_is_counted_stale_and_a_silent_coordinator_is_lost_after_the_deadline() {
        let sc = scenario(40, 1);
        // Commands computed half a period before their tick's time (no ties with 3 periods).
        let io = FakeIo::answering(|s| {
            (s.seq < 5).then(|| {
                let mut c = command(s.seq, 1.0, 0.0);
                c.t_s = (c.t_s - 0.005).max(0.0);
                c
            })
        });
        let mut v = vehicle(&sc, io);
        v.realtime(T0_NS).unwrap();
        // The command of tick 4 (t = 0.035 s) arrived at step 5: stale (older than 3 periods)
        // from t = 0.07 s, and no longer followed once older than the 50 ms deadline (at this
        // time scale 0.05 s of simulated time): from step 9.
        assert_eq!(v.stats.stale_commands, 2);
        let on = v.io.safe_mode_changes();
        assert_eq!(on.len(), 1);
        assert!(on[0].0 && on[0].2.contains("deadline"), "{on:?}");
        assert!(on[0].2.contains("t = 0.035 s"), "{on:?}");
        assert_eq!(on[0].1, sc.time_s(9));
        assert!(v.io.rows[9..].iter().all(|r| r.u1_mps2 == 0.0));
        assert_eq!(v.stats.safe_steps, 1 + 32, "step 0 and steps 9..=40 held");
    }

    #[test]
    fn a_vehicle_that_was_frozen_replays_its_missed_steps_in_safe_mode_not_on_commands_from_ahead()
    {
        let sc = scenario(400, 1);
        // The coordinator's command of a step answers the state the vehicle sent; after a
        // freeze it is the fleet's time, far ahead of the vehicle's own steps.
        let io = FakeIo::answering(|s| Some(command(s.seq, 1.0, 0.0)));
        let mut v = vehicle(&sc, io);
        // Frozen from its step 100 for 2 s of wall time (200 steps): it wakes late for every
        // step, and the commands it finds come from 200 steps ahead.
        v.io.freeze_at = Some((100, Duration::from_secs(2)));
        v.io.answer_ahead_after_freeze = 200;
        v.realtime(T0_NS).unwrap();
        let rows = &v.io.rows;
        assert_eq!(rows.len(), 401, "every step logged");
        // While catching up, it holds: no command from ahead is applied.
        let caught_up = rows
            .iter()
            .position(|r| r.t_s > 1.0 && r.u1_mps2 == 1.0)
            .expect("it follows commands again once at the fleet's time");
        assert!(rows[101..caught_up].iter().all(|r| r.u1_mps2 == 0.0));
        // The fleet is at step 300 when it thaws; the 50 ms deadline is 5 steps here.
        assert_eq!(
            caught_up, 295,
            "held until within the deadline of the fleet's time"
        );
        let changes = v.io.safe_mode_changes();
        assert!(
            changes[0].0 && changes[0].2.contains("deadline"),
            "{changes:?}"
        );
        assert!(
            !changes.last().unwrap().0,
            "out of safe mode at the end: {changes:?}"
        );
    }

    #[test]
    fn a_coordinator_that_dies_mid_run_puts_the_vehicle_in_safe_mode_at_once() {
        let sc = scenario(20, 1);
        // It answers up to tick 5, then dies.
        let mut io = FakeIo::answering(|s| (s.seq < 6).then(|| command(s.seq, 1.0, 0.0)));
        io.coordinator_exits_after = Some(6);
        let mut v = vehicle(&sc, io);
        v.realtime(T0_NS).unwrap();
        let on = v.io.safe_mode_changes();
        assert!(on[0].0 && on[0].2.contains("exited"), "{on:?}");
        assert_eq!(on[0].1, sc.time_s(7), "noticed on waking for the next step");
        assert!(!v.io.following());
    }

    #[test]
    fn a_coordinator_leaving_after_its_last_command_is_not_a_failure() {
        let sc = scenario(20, 1);
        let mut io = FakeIo::answering(|s| Some(command(s.seq, 1.0, 0.0)));
        io.coordinator_exits_after = Some(19);
        let mut v = vehicle(&sc, io);
        v.realtime(T0_NS).unwrap();
        assert!(v.io.safe_mode_changes().is_empty());
        assert_eq!(
            v.io.rows.last().unwrap().u1_mps2,
            1.0,
            "follows the last command"
        );
    }

    #[test]
    fn each_wake_up_is_timed_from_its_due_instant() {
        let sc = scenario(10, 1);
        let mut io = FakeIo::answering(|s| Some(command(s.seq, 1.0, 0.0)));
        io.lateness = Duration::from_millis(5);
        let mut v = vehicle(&sc, io);
        v.realtime(T0_NS).unwrap();
        let w = v.stats.wake_ups;
        // Step 0 is due at t0 itself (no sleep); every later one wakes 5 ms late.
        assert_eq!(w.missed_deadlines, 0);
        assert!((w.max_lateness_us - 5_000.0).abs() < 1.0, "{w:?}");
        assert_eq!(w.max_lateness_t_s, sc.time_s(1));
        assert_eq!(v.stats.lateness_us.count, 11);
        assert!((v.stats.lateness_us.p50 - 5_000.0).abs() < 10.0);
    }
}
