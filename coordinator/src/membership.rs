//! [`Membership`]: the fleet as the coordinator sees it — which vehicles fly (are active),
//! each one's latest state, when it was last heard of, which process sent it — and the
//! decisions made of that: is a message fresh, who is lost (its process exited, or it is silent
//! past the hang deadline), who has finished, and the controller for the active part
//! (keep-slots). No I/O: the clock readings and the processes' exits are passed in.

use anyhow::{Context, Result};
use shoal_core::event::LossCause;
use shoal_core::formation::FormationController;
use shoal_core::rejoin::Glide;
use shoal_core::scenario::Scenario;
use shoal_ipc::protocol::VehicleStateMsg;
use std::time::{Duration, Instant};

/// What the coordinator knows of one vehicle.
#[derive(Debug, Clone)]
pub struct Member {
    /// Part of the formation.
    pub active: bool,
    /// The pid whose exit is being watched (None: none, or its pidfd could not be opened).
    pub watched_pid: Option<u32>,
    /// Incarnation of its latest state's sender.
    pub incarnation: Option<u32>,
    /// Tick of its latest fresh state.
    pub last_seq: Option<u64>,
    /// Wall instant of the last fresh message (or of the start).
    pub last_heard: Instant,
    /// Its latest fresh state.
    pub latest: Option<VehicleStateMsg>,
    /// It said it logged its last row and left (its done message): it sends nothing more.
    pub done: bool,
    /// Rejoining: the controller sees it against a target gliding to its slot.
    pub glide: Option<Glide>,
}

/// The fleet, and the controller for its active part.
#[derive(Debug, Clone)]
pub struct Membership {
    /// Entry i: vehicle i + 1.
    pub members: Vec<Member>,
    /// The controller for the active vehicles.
    pub controller: FormationController,
    /// A vehicle silent this long is lost.
    pub hang: Duration,
}

/// What taking in a message asks of the coordinator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Observed {
    /// Newer than what we had from that vehicle.
    pub fresh: bool,
    /// Its sender is a process not watched yet: watch `pid`'s exit.
    pub watch: Option<u32>,
}

impl Membership {
    /// A fleet of the scenario's vehicles, all `active` or none, heard of at `now`.
    pub fn new(sc: &Scenario, hang: Duration, active: bool, now: Instant) -> Self {
        let members = (0..sc.n())
            .map(|_| Member {
                active,
                watched_pid: None,
                incarnation: None,
                last_seq: None,
                last_heard: now,
                latest: None,
                done: false,
                glide: None,
            })
            .collect();
        Self {
            members,
            controller: sc.formation.clone(),
            hang,
        }
    }

    /// Indices of the active vehicles.
    pub fn active_ids(&self) -> Vec<usize> {
        (0..self.members.len())
            .filter(|&i| self.members[i].active)
            .collect()
    }

    /// Takes in one message found at `now` (one clock read per drain, not per message).
    pub fn observe(&mut self, m: &VehicleStateMsg, now: impl FnOnce() -> Instant) -> Observed {
        let member = &mut self.members[m.vehicle_id as usize - 1];
        let new_incarnation = member.incarnation != Some(m.incarnation);
        let fresh = new_incarnation || member.last_seq.is_none_or(|s| m.seq > s);
        let watch = (new_incarnation || member.watched_pid != Some(m.pid)).then_some(m.pid);
        if fresh {
            member.incarnation = Some(m.incarnation);
            member.last_seq = Some(m.seq);
            member.last_heard = now();
            member.latest = Some(*m);
        }
        Observed { fresh, watch }
    }

    /// The fleet's own checks of a message that passed the protocol's: within one incarnation
    /// its sequence only grows, and it comes from the process that incarnation's messages came
    /// from. The error says what is wrong.
    pub fn check_sender(&self, m: &VehicleStateMsg) -> Result<(), String> {
        let Some(member) = self.members.get((m.vehicle_id as usize).wrapping_sub(1)) else {
            return Err(format!("a state naming vehicle {}", m.vehicle_id));
        };
        let Some(latest) = member
            .latest
            .as_ref()
            .filter(|l| l.incarnation == m.incarnation)
        else {
            return Ok(());
        };
        if latest.pid != m.pid {
            return Err(format!(
                "vehicle {} sent incarnation {} from pid {}, whose process is {}",
                m.vehicle_id, m.incarnation, m.pid, latest.pid
            ));
        }
        if m.seq < latest.seq {
            return Err(format!(
                "vehicle {} sent tick {} after tick {}: its sequence went back",
                m.vehicle_id, m.seq, latest.seq
            ));
        }
        Ok(())
    }

    /// Vehicle i's process `pid` is watched (`opened`: its pidfd could be opened).
    pub fn watching(&mut self, i: usize, pid: u32, opened: bool) {
        self.members[i].watched_pid = opened.then_some(pid);
    }

    /// The active vehicles whose process exit is watched.
    pub fn watched_active(&self) -> Vec<usize> {
        (0..self.members.len())
            .filter(|&i| self.members[i].active && self.members[i].watched_pid.is_some())
            .collect()
    }

    /// Active vehicles lost at `now`: those of `exited` (watched processes that exited) that
    /// have not finished, and those silent past the deadline, counted from the later of their
    /// last fresh message and `waiting_since` (the start of the wait for the current tick: time
    /// spent waiting for someone else is not their silence). `skip(i)`: not to be judged now.
    pub fn find_lost(
        &self,
        sc: &Scenario,
        exited: &[usize],
        skip: &dyn Fn(usize) -> bool,
        waiting_since: Option<Instant>,
        now: Instant,
    ) -> Vec<(usize, LossCause)> {
        let mut lost: Vec<(usize, LossCause)> =
            exited.iter().map(|&i| (i, LossCause::Exited)).collect();
        // A vehicle leaving after its last step has finished, not failed.
        lost.retain(|(i, _)| !self.finished(sc, *i));
        for (i, m) in self.members.iter().enumerate() {
            let since = waiting_since.map_or(m.last_heard, |w| w.max(m.last_heard));
            if m.active
                && !skip(i)
                && !self.finished(sc, i)
                && now.saturating_duration_since(since) > self.hang
                && !lost.iter().any(|(j, _)| *j == i)
            {
                lost.push((i, LossCause::Deadline));
            }
        }
        lost
    }

    /// Vehicle i is lost: out of the formation, its process no longer watched.
    pub fn lose(&mut self, i: usize) {
        let m = &mut self.members[i];
        m.active = false;
        m.watched_pid = None;
    }

    /// Vehicle i flies again from `t_s`, led back to its slot (q_cd(t) + d_i) by a glide
    /// from where its latest state puts it.
    pub fn rejoin(&mut self, sc: &Scenario, i: usize, t_s: f64) {
        let m = &mut self.members[i];
        m.active = true;
        m.glide = m.latest.map(|s| {
            let slot = sc.formation.trajectory.at(t_s).position_m + sc.slots_m[i];
            Glide::new(t_s, s.state().position_m(), slot)
        });
    }

    /// True if vehicle i has finished: it said so (its done message), or it sent (one of) its
    /// last states: of the last step, or (lockstep) of the last control step.
    pub fn finished(&self, sc: &Scenario, i: usize) -> bool {
        let m = &self.members[i];
        m.done || m.last_seq.is_some_and(|s| sc.ends_at(s, 1))
    }

    /// Re-derives the controller for the active vehicles (keep-slots); returns their ids.
    pub fn reconfigure(&mut self, sc: &Scenario) -> Result<Vec<u32>> {
        let active = self.active_ids();
        self.controller = if active.len() == sc.n() || active.is_empty() {
            // Everyone flies (or no one): exactly the scenario's own transform and shape.
            sc.formation.clone()
        } else {
            sc.formation
                .for_survivors(&sc.slots_m, &active)
                .context("re-deriving the formation for the survivors")?
        };
        Ok(active.iter().map(|&i| i as u32 + 1).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{scenario, state};

    #[test]
    fn a_message_is_fresh_if_newer_or_from_a_new_incarnation_and_a_new_sender_is_watched() {
        let sc = scenario(100, 1, 3);
        let t0 = Instant::now();
        let mut fleet = Membership::new(&sc, Duration::from_millis(250), true, t0);
        let at = |ms| t0 + Duration::from_millis(ms);
        let o = fleet.observe(&state(2, 5, 0, 100), || at(1));
        assert_eq!(
            o,
            Observed {
                fresh: true,
                watch: Some(100)
            }
        );
        fleet.watching(1, 100, true);
        assert_eq!(fleet.members[1].last_heard, at(1));
        // Older or the same tick: not fresh, nothing heard.
        let o = fleet.observe(&state(2, 5, 0, 100), || at(2));
        assert_eq!(
            o,
            Observed {
                fresh: false,
                watch: None
            }
        );
        assert!(!fleet.observe(&state(2, 3, 0, 100), || at(2)).fresh);
        assert_eq!(fleet.members[1].last_heard, at(1));
        // A restarted vehicle starts over at an earlier tick, from another process.
        let o = fleet.observe(&state(2, 4, 1, 200), || at(3));
        assert_eq!(
            o,
            Observed {
                fresh: true,
                watch: Some(200)
            }
        );
        assert_eq!(fleet.members[1].last_seq, Some(4));
        // A pidfd that could not be opened is tried again at the next message.
        fleet.watching(1, 200, false);
        assert_eq!(
            fleet.observe(&state(2, 5, 1, 200), || at(4)).watch,
            Some(200)
        );
        assert_eq!(fleet.watched_active(), Vec::<usize>::new());
    }

    #[test]
    fn a_vehicle_is_lost_when_its_process_exits_or_it_is_silent_past_the_deadline() {
        let sc = scenario(100, 1, 3);
        let t0 = Instant::now();
        let hang = Duration::from_millis(250);
        let mut fleet = Membership::new(&sc, hang, true, t0);
        for id in 1..=3 {
            fleet.observe(&state(id, 10, 0, 100 + id), || t0);
        }
        let ms = Duration::from_millis;
        let none = |_: usize| false;
        assert!(fleet
            .find_lost(&sc, &[], &none, None, t0 + ms(250))
            .is_empty());
        let lost = fleet.find_lost(&sc, &[0], &none, None, t0 + ms(251));
        assert!(lost.contains(&(0, LossCause::Exited)), "{lost:?}");
        assert!(lost.contains(&(1, LossCause::Deadline)));
        assert_eq!(lost.len(), 3, "an exit is not also a deadline: {lost:?}");
        // Time spent waiting for someone else is not a vehicle's silence; a vehicle skipped
        // (it sent this tick's state already) is not judged.
        let waiting_since = Some(t0 + ms(100));
        let lost = fleet.find_lost(&sc, &[], &|i| i == 2, waiting_since, t0 + ms(300));
        assert!(lost.is_empty(), "{lost:?}");
        fleet.lose(0);
        assert_eq!(fleet.active_ids(), [1, 2]);
        assert!(fleet.members[0].watched_pid.is_none());
        assert!(fleet
            .find_lost(&sc, &[], &none, None, t0 + ms(999))
            .iter()
            .all(|l| l.0 != 0));
    }

    #[test]
    fn a_vehicle_leaving_after_its_last_step_has_finished_not_failed() {
        let sc = scenario(100, 1, 3);
        let t0 = Instant::now();
        let mut fleet = Membership::new(&sc, Duration::from_millis(250), true, t0);
        fleet.observe(&state(1, 99, 0, 101), || t0);
        fleet.observe(&state(2, 50, 0, 102), || t0);
        assert!(fleet.finished(&sc, 0));
        assert!(!fleet.finished(&sc, 1));
        let lost = fleet.find_lost(&sc, &[0, 1], &|i| i == 2, None, t0);
        assert_eq!(lost, [(1, LossCause::Exited)]);
    }

    #[test]
    fn survivors_keep_their_slots_and_the_full_fleet_gets_the_scenarios_own_controller() {
        let sc = scenario(100, 1, 3);
        let mut fleet = Membership::new(&sc, Duration::from_millis(250), true, Instant::now());
        fleet.lose(1);
        assert_eq!(fleet.reconfigure(&sc).unwrap(), [1, 3]);
        let survivors = sc.formation.for_survivors(&sc.slots_m, &[0, 2]).unwrap();
        assert_eq!(fleet.controller.rho_d_m, survivors.rho_d_m);
        fleet.rejoin(&sc, 1, 0.0);
        assert_eq!(fleet.reconfigure(&sc).unwrap(), [1, 2, 3]);
        assert_eq!(fleet.controller.rho_d_m, sc.formation.rho_d_m);
        for i in 0..3 {
            fleet.lose(i);
        }
        assert!(fleet.reconfigure(&sc).unwrap().is_empty());
    }

    #[test]
    fn a_vehicle_rejoining_is_led_from_where_it_is_to_its_slot() {
        let sc = scenario(100, 1, 3);
        let t0 = Instant::now();
        let mut fleet = Membership::new(&sc, Duration::from_millis(250), true, t0);
        fleet.lose(2);
        fleet.observe(&state(3, 40, 1, 203), || t0);
        fleet.rejoin(&sc, 2, 0.4);
        let g = fleet.members[2].glide.expect("a glide");
        let slot = sc.formation.trajectory.at(0.4).position_m + sc.slots_m[2];
        let at = fleet.members[2].latest.unwrap().state().position_m();
        assert_eq!(g.offset0_m, at - slot);
        assert_eq!(g.start_t_s, 0.4);
        assert!(
            fleet.members[0].glide.is_none(),
            "the others fly on as they were"
        );
    }
}
