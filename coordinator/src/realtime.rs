//! The realtime loop of the coordinator: a tick every control period, half a period after the
//! vehicles' steps (`sched::due_ns`), on the latest states. Its decisions — a vehicle lost when
//! its process dies (woken at once) or it falls silent, a stale state counted, a rejoin on a
//! fresh state from a live process, no step before every active vehicle has been heard of —
//! are made here against an injected [`CoordinatorIo`]; the unit tests drive them with a fake
//! fleet and a fake clock.

use crate::coordinator::Coordinator;
use crate::io::CoordinatorIo;
use anyhow::{Context, Result};
use shoal_core::event::LossCause;
use shoal_ipc::clock::Clock;
use shoal_ipc::percentiles::{histogram, Percentiles};
use shoal_ipc::sched::{due_ns, Periodic};

impl<Io: CoordinatorIo> Coordinator<'_, Io> {
    /// Runs the realtime loop of a fleet started at CLOCK_MONOTONIC `t0_ns` to the end of the
    /// scenario (or a stop).
    pub fn realtime(&mut self, t0_ns: u64) -> Result<()> {
        let clock = self.io.clock();
        let period_ns = self.period_s * 1e9;
        let stale_after_s = 3.0 * self.sc.dt_s;
        let mut hist = histogram().context("creating a latency histogram")?;
        // Map the peers' segments now, in the lead before t0, not in the first periods.
        self.io.connect()?;
        let started = clock.now();
        // A restarted coordinator joins the schedule where the clock is.
        let first =
            ((self.io.monotonic_ns().saturating_sub(t0_ns)) as f64 / period_ns).ceil() as u64;
        let first = if self.incarnation == 0 {
            0
        } else {
            self.sc.next_control_step(first)
        };
        for k in (first..=self.sc.steps).step_by(self.sc.control_steps as usize) {
            // Half a period in: the states of tick k are in (`sched::due_ns`).
            let due = due_ns(Periodic::Coordinator, t0_ns, period_ns, k);
            let t_s = self.sc.time_s(k);
            self.begin_tick();
            // Sleep until due, waking at once if a vehicle process dies.
            loop {
                let watched = self.fleet.watched_active();
                let exited: Vec<usize> = self
                    .io
                    .exited(&watched, Some(due))
                    .into_iter()
                    .filter(|&i| !self.fleet.finished(self.sc, i))
                    .collect();
                if exited.is_empty() {
                    break;
                }
                for i in exited {
                    self.lose(i, LossCause::Exited, t_s, None);
                }
            }
            let late_ns = self.io.monotonic_ns().saturating_sub(due);
            let _ = hist.record(late_ns.max(1));
            self.stats.wake_ups.record(late_ns, t_s, period_ns);
            if self.io.stop_requested() {
                self.stats.stopped_early = true;
                return Ok(());
            }
            let mut discarded = 0;
            let mut fresh_from = vec![false; self.sc.n()];
            self.drain_observed(t_s, |m, o, _| {
                if o.fresh {
                    fresh_from[m.vehicle_id as usize - 1] = true;
                } else {
                    discarded += 1;
                }
            })?;
            self.stats.discarded_samples += discarded;
            let watched = self.fleet.watched_active();
            let exited = self.io.exited(&watched, None);
            for (i, why) in self
                .fleet
                .find_lost(self.sc, &exited, &|_| false, None, clock.now())
            {
                self.lose(i, why, t_s, None);
            }
            for (i, fresh) in fresh_from.iter().enumerate() {
                // Not from the past: a vehicle that was frozen replays the steps it missed
                // (in safe mode) before its states are of the fleet's time again.
                let current = self.fleet.members[i]
                    .latest
                    .is_some_and(|m| t_s - m.t_s <= stale_after_s);
                if *fresh && current && !self.fleet.members[i].active && self.can_rejoin(i) {
                    self.rejoin(i, t_s);
                }
            }
            if self.changed {
                self.reconfigure(t_s)?;
            }
            let active = self.fleet.active_ids();
            self.stats.stale_states += active
                .iter()
                .filter(|&&i| {
                    self.fleet.members[i]
                        .latest
                        .is_some_and(|m| t_s - m.t_s > stale_after_s)
                })
                .count() as u64;
            let stepped = self.all_active_heard();
            // What this tick consumed, for an exact replay (`shoal replay`).
            self.record_tick(k, stepped)?;
            if stepped {
                self.step(k, false)?;
                self.stats.ticks += 1;
            }
            self.report(k, false);
        }
        self.stats.loop_wall_s = clock.now().duration_since(started).as_secs_f64();
        self.stats.tick_us = Percentiles::from_ns(&hist);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::coordinator::Coordinator;
    use crate::testing::{scenario, FakeFleet};
    use shoal_core::event::{EventKind, LossCause};
    use std::time::Duration;

    const T0_NS: u64 = 1_000_000_000;
    const PERIOD_NS: f64 = 10_000_000.0;

    fn fleet(sc: &shoal_core::scenario::Scenario) -> FakeFleet {
        let mut f = FakeFleet::at_tick(sc, 0);
        f.schedule = Some((T0_NS, PERIOD_NS));
        f
    }

    #[test]
    fn a_realtime_coordinator_ticks_half_a_period_after_the_vehicles_on_their_latest_states() {
        let sc = scenario(30, 1, 3);
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            fleet(&sc),
            0,
            Duration::from_millis(50),
        );
        c.realtime(T0_NS).unwrap();
        assert_eq!(c.stats.ticks, 31);
        assert_eq!(c.stats.wake_ups.missed_deadlines, 0);
        assert_eq!(c.stats.stale_states, 0);
        assert!(c.io.events.is_empty(), "{:?}", c.io.events);
        // The last tick was due 30.5 periods after t0.
        assert_eq!(c.io.clock_advanced(), Duration::from_micros(305_000));
    }

    #[test]
    fn a_vehicle_that_dies_is_lost_on_waking_and_a_silent_one_after_the_deadline() {
        let sc = scenario(40, 1, 3);
        let mut f = fleet(&sc);
        f.vehicles[0].dies_after = Some(10);
        f.vehicles[1].silent = 20..41;
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            f,
            0,
            Duration::from_millis(50),
        );
        c.realtime(T0_NS).unwrap();
        let lost: Vec<_> =
            c.io.events
                .iter()
                .filter_map(|e| match e.kind {
                    EventKind::FaultDetected { cause, .. } => Some((e.vehicle_id, cause, e.t_s)),
                    _ => None,
                })
                .collect();
        // Its process died right after its state of tick 10: seen by the exit poll after that
        // tick's drain.
        assert_eq!(lost[0], (Some(1), LossCause::Exited, sc.time_s(10)));
        // Last heard at tick 19 (0.195 s): silent more than 50 ms at tick 25 (0.255 s).
        assert_eq!(lost[1], (Some(2), LossCause::Deadline, sc.time_s(25)));
        // Its state grew stale (older than 3 steps) from tick 23 until it was lost.
        assert_eq!(c.stats.stale_states, 2);
        assert_eq!(c.stats.ticks, 41);
    }

    #[test]
    fn a_vehicle_whose_states_come_from_the_past_is_not_rejoined_until_they_are_current() {
        let sc = scenario(60, 1, 3);
        let mut f = fleet(&sc);
        // Silent (frozen) over ticks 10..20, then its states lag 5 ticks behind.
        f.vehicles[2].silent = 10..20;
        f.vehicles[2].lags_from = Some((20, 5));
        let mut c = Coordinator::new(
            &sc,
            crate::testing::paper(),
            f,
            0,
            Duration::from_millis(50),
        );
        c.realtime(T0_NS).unwrap();
        assert_eq!(c.io.event_kinds()[..2], ["fault_detected", "reconfigured"]);
        assert!(
            !c.io.event_kinds().contains(&"rejoined"),
            "{:?}",
            c.io.event_kinds()
        );
        assert_eq!(c.stats.vehicles_rejoined, 0);
    }
}
