//! [`Vehicle`]: one vehicle's loop state — its core (state, orientation loop), whether it is in
//! safe mode, its deadlines and counters — and the steps both timing modes share: the state
//! message it sends, a safe-mode change (announced once), and a step (control, log, integrate).

use crate::io::VehicleIo;
use anyhow::{bail, Result};
use nalgebra::Vector2;
use shoal_core::event::{Event, EventKind, Source};
use shoal_core::law::{FormationLaw, Orders};
use shoal_core::onboard::medium::{PostedCopies, Sender, POSTED_KEPT};
use shoal_core::onboard::picture::Picture;
use shoal_core::scenario::Scenario;
use shoal_core::vehicle::VehicleCore;
use shoal_ipc::protocol::{
    ProtocolError, VehicleCommandMsg, VehicleStateMsg, STATE_FLAG_SAFE_MODE,
};
use shoal_ipc::stats::VehicleStats;
use std::time::Duration;

/// What a vehicle does with the command it holds for a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Order {
    /// Follow u_i.
    Follow(Vector2<f64>),
    /// Safe inputs (no coordinator, or excluded from the formation).
    Hold,
}

impl Order {
    /// The order a command gives: follow it, or hold if it excludes this vehicle.
    pub fn of(m: &VehicleCommandMsg) -> Self {
        if m.active != 0 {
            Order::Follow(Vector2::new(m.u1_mps2, m.u2_mps2))
        } else {
            Order::Hold
        }
    }
}

/// What an excluded vehicle says it does (`safety.safe_mode` says how it holds).
pub(crate) const EXCLUDED: &str =
    "excluded from the formation by the coordinator: safe inputs until it is back";

/// The formation law this vehicle flies itself (`[control] placement = "vehicle"`): its
/// picture of the fleet and its own instance of the law.
pub struct Onboard {
    /// What it knows of the fleet.
    pub picture: Picture,
    /// Its law, with what the law keeps between steps.
    pub law: Box<dyn FormationLaw>,
    /// What the law returned at the present step.
    pub orders: Orders,
}

/// One vehicle's loop: its world (`io`), its core and what it decided so far.
pub struct Vehicle<'a, Io> {
    /// The scenario.
    pub sc: &'a Scenario,
    /// The world: ports, liveness, rows, launcher, clocks.
    pub io: Io,
    /// State and orientation loop.
    pub core: VehicleCore,
    /// Restart count of this process.
    pub incarnation: u32,
    /// In safe mode (coordinator lost): zero surge force, hold heading.
    pub safe: bool,
    /// Excluded from the formation by the coordinator (it lost or quarantined this vehicle and
    /// orders it to hold): announced once when it starts and once when it ends.
    pub excluded: bool,
    /// The coordinator is lost when silent this long (wall time).
    pub deadline: Duration,
    /// Wall time of one step (realtime schedule; pace of a vehicle on its own).
    pub period: Duration,
    /// A restarted vehicle's last logged time: it rejoins the fleet after it.
    pub resumed_at: Option<f64>,
    /// Realtime: the command it follows at this step, (tick, coordinator incarnation), logged
    /// with the row (the replay record; None in lockstep, where the tick says it).
    pub following: Option<(u64, u32)>,
    /// Its counters.
    pub stats: VehicleStats,
    /// The law it flies itself, if it does.
    pub onboard: Option<Onboard>,
}

impl<'a, Io: VehicleIo> Vehicle<'a, Io> {
    /// A vehicle of `core.vehicle_id` at the start of its run.
    pub fn new(sc: &'a Scenario, io: Io, core: VehicleCore, incarnation: u32) -> Self {
        let stats = VehicleStats {
            vehicle_id: core.vehicle_id,
            ..Default::default()
        };
        Self {
            sc,
            io,
            core,
            incarnation,
            safe: false,
            excluded: false,
            deadline: Duration::from_millis(750),
            period: Duration::from_secs_f64(sc.dt_s),
            resumed_at: None,
            following: None,
            stats,
            onboard: None,
        }
    }

    /// The order of the command `m` of step k for a vehicle that flies the law itself: it
    /// takes in the transmissions the command says reached it (their states from the medium
    /// board), and, in the formation, follows its own law's command from its picture. A
    /// vehicle that does not fly the law follows `order`. A transmission or a copy that
    /// fails validation is refused (safe inputs until the next valid command).
    pub(crate) fn fly(&mut self, k: u64, order: Order, m: &VehicleCommandMsg) -> Result<Order> {
        let Some(onboard) = self.onboard.as_mut() else {
            return Ok(order);
        };
        let own = self.core.vehicle_id as usize - 1;
        let n = onboard.picture.n();
        let heard = match m.heard(own, n) {
            Ok(h) => h,
            Err(e) => {
                self.refuse_command(k, &e);
                return Ok(Order::Hold);
            }
        };
        let mut copies: Vec<PostedCopies> = vec![[None; POSTED_KEPT]; n];
        let mut read = vec![false; n];
        for h in &heard {
            let whose: Vec<usize> = match h.by {
                Sender::Vehicle(j) => vec![j],
                Sender::Relay | Sender::Everyone => (0..n).filter(|&j| j != own).collect(),
            };
            for j in whose {
                if !read[j] {
                    read[j] = true;
                    match self.io.posted(j as u32 + 1) {
                        Ok(c) => copies[j] = c,
                        Err(e) => {
                            self.refuse_command(k, &e);
                            return Ok(Order::Hold);
                        }
                    }
                }
            }
        }
        let Some(onboard) = self.onboard.as_mut() else {
            return Ok(order);
        };
        for h in &heard {
            onboard.picture.hear_all(h, |j| copies[j]);
        }
        if order == Order::Hold {
            return Ok(order);
        }
        let t_s = self.sc.time_s(k);
        let before = onboard.picture.members().to_vec();
        let u = onboard.picture.decide(
            self.sc,
            onboard.law.as_mut(),
            self.core.measured(k),
            t_s,
            &mut onboard.orders,
        )?;
        let members = onboard.picture.members();
        if members != before.as_slice() {
            // A vehicle went silent, or was heard again: this vehicle re-formed over the
            // others it hears (said once per change).
            let active: Vec<u32> = members.iter().map(|&j| j as u32 + 1).collect();
            tracing::info!(?active, t_s, "re-formed over the vehicles heard");
            let kind = EventKind::Reconfigured {
                n_active: active.len(),
                active,
            };
            let e = Event::new(
                kind,
                Source::Vehicle,
                t_s,
                self.io.monotonic_ns(),
                Some(self.core.vehicle_id),
            );
            self.io.announce(e);
        }
        Ok(Order::Follow(u))
    }

    /// The state message of step k.
    pub(crate) fn state_msg(&self, k: u64) -> VehicleStateMsg {
        let mut m = VehicleStateMsg::new(
            self.core.vehicle_id,
            k,
            self.sc.time_s(k),
            self.incarnation,
            &self.core.measured(k),
        )
        .with_medium([self.core.state.x_m, self.core.state.y_m]);
        if self.safe {
            m.flags |= STATE_FLAG_SAFE_MODE;
        }
        m
    }

    /// True if a command of tick `seq` is (one of) the coordinator's last.
    pub(crate) fn last_command(&self, seq: u64) -> bool {
        self.sc.ends_at(seq, 2)
    }

    /// True while the vehicle applies safe inputs: in safe mode, or excluded.
    pub(crate) fn holding(&self) -> bool {
        self.safe || self.excluded
    }

    /// Enters or leaves safe mode at simulation time `t_s` (entering it stops following the
    /// coordinator). A change of whether the vehicle holds is logged and announced, once: a
    /// vehicle excluded and in safe mode holds through either ending.
    pub(crate) fn set_safe(&mut self, safe: bool, t_s: f64, why: &str) {
        if self.safe != safe {
            let was = self.holding();
            self.safe = safe;
            if self.holding() != was {
                self.announce_safe(safe, t_s, why);
            }
            if safe {
                self.io.forget_coordinator();
            }
        }
    }

    /// A present coordinator's order for one of this vehicle's ticks, at `t_s`: it ends safe
    /// mode; a hold (the coordinator excluded this vehicle: lost or quarantined) starts an
    /// exclusion, a command to follow ends one. Whether the vehicle holds is announced when it
    /// changes, once, however many ticks it lasts; the steps an excluded vehicle falls behind
    /// the fleet (which no longer waits for it) are replayed without a word.
    pub(crate) fn heed(&mut self, order: Order, t_s: f64) {
        let (was, was_excluded) = (self.holding(), self.excluded);
        self.safe = false;
        self.excluded = order == Order::Hold;
        if self.excluded != was {
            let why = match (self.excluded, was_excluded) {
                (true, _) => EXCLUDED,
                (false, true) => "back in the formation",
                (false, false) => "coordinator present",
            };
            self.announce_safe(self.excluded, t_s, why);
        }
    }

    /// Logs and announces a safe-mode change at `t_s`.
    fn announce_safe(&mut self, on: bool, t_s: f64, why: &str) {
        tracing::warn!(safe = on, why, t_s, "safe mode");
        let event = Event::new(
            EventKind::SafeMode {
                on,
                detail: why.to_owned(),
            },
            Source::Vehicle,
            t_s,
            self.io.monotonic_ns(),
            Some(self.core.vehicle_id),
        );
        self.io.announce(event);
    }

    /// Lockstep: the fleet is at tick `to`, this vehicle at `from` — it was frozen, or its
    /// process was down and restarted. Its body went on meanwhile: the missed steps are
    /// logged and integrated in safe mode (zero surge force, hold heading), as fast as they
    /// can be, and announced as one safe-mode window; then it meets the fleet at `to`. The
    /// rows are the same in every run: they depend on `from` and `to` only.
    pub(crate) fn replay_missed(&mut self, from: u64, to: u64) -> Result<()> {
        let to = to.min(self.sc.steps + 1);
        if to <= from {
            return Ok(());
        }
        let (t_from, t_to) = (self.sc.time_s(from), self.sc.time_s(to));
        let quiet = self.holding();
        if !quiet {
            let why = format!("missed t = {t_from} s to {t_to} s (frozen or down): replayed");
            self.announce_safe(true, t_from, &why);
        }
        for j in from..to {
            self.control_log_advance(j, Order::Hold)?;
        }
        self.stats.replayed_steps += to - from;
        if !quiet {
            self.announce_safe(false, t_to, "back at the fleet's tick");
        }
        Ok(())
    }

    /// A command that failed validation arrived at step k: it is not applied, and the vehicle
    /// goes to safe mode (it leaves it at the next valid command).
    pub(crate) fn refuse_command(&mut self, k: u64, e: &ProtocolError) {
        self.stats.rejected_commands += 1;
        let why = format!("invalid command: {e}");
        if self.safe {
            tracing::debug!(why, "refused a command");
        }
        self.set_safe(true, self.sc.time_s(k), &why);
    }

    /// Logs the row of step k and integrates to k + 1 (not after the last step).
    pub(crate) fn control_log_advance(&mut self, k: u64, order: Order) -> Result<()> {
        let t_s = self.sc.time_s(k);
        self.core.sense_current(k);
        let held = order == Order::Hold;
        let (out, command) = match order {
            Order::Follow(u) => (self.core.control(u), u),
            Order::Hold => {
                self.stats.safe_steps += 1;
                (self.core.hold(), Vector2::zeros())
            }
        };
        // The values, not their text: the launcher formats them when it merges the parts.
        let row = self.core.record(t_s, &out, command).with_consumed(
            self.incarnation,
            held,
            self.following,
        );
        self.io.log(&row)?;
        self.stats.rows += 1;
        if k < self.sc.steps {
            self.core.advance(&out.inputs, self.sc.dt_s);
            if !self.core.state.is_finite() {
                bail!(
                    "vehicle {}: state became non-finite at t = {} s",
                    self.core.vehicle_id,
                    self.sc.time_s(k + 1)
                );
            }
        }
        Ok(())
    }
}
