//! One vehicle's picture of its fleet ([`Picture`]) and the decision it takes from it: the
//! vehicle-side formation law's step. Its own state is its navigation's, of this step; each
//! other vehicle is its newest packet, predicted to now as the particle of eq. (30) under the
//! commands this vehicle's own law gave it at each step since (the law runs for the whole fleet
//! on every vehicle: what it gives the others is this vehicle's prediction of what they do).
//! A packet that arrives resets that vehicle's prediction; before the first, the scenario's
//! initial state stands for it as a sample of t = 0 (every vehicle knows the plan).
//!
//! A vehicle whose newest state is older than `[control] silence_frames` frames has gone
//! silent (lost, or out of range): it leaves this vehicle's formation, which re-forms over the
//! others by the keep-slots rule ([`FormationController::for_survivors`]), and it is avoided
//! where it was last known ([`crate::barrier::Obstacle`]); a fresh state brings it back.

use crate::barrier::Obstacle;
use crate::exchange::{command_at, particle, plan, predict_particle, turned, Sample};
use crate::formation::FormationController;
use crate::law::{FormationLaw, Knowledge, LawError, Orders};
use crate::model::VehicleState;
use crate::scenario::Scenario;
use nalgebra::Vector2;

/// What vehicle `own` knows of its fleet, and what its law has told it of the others.
#[derive(Debug, Clone)]
pub struct Picture {
    own: usize,
    /// a X_u of eq. (30), 1/s.
    drag_rate_per_s: f64,
    predict: bool,
    dt_s: f64,
    /// The newest sample of each vehicle (its own entry unused).
    seen: Vec<Sample>,
    /// Per vehicle: (from s, particle command) this vehicle's law gave it, ascending.
    plans: Vec<Vec<(f64, Vector2<f64>)>>,
    /// Per vehicle: its predicted particle (position, velocity) at a time, carried on a step
    /// at a time (`None`: predict afresh from the sample, which a new packet asks for).
    tracks: Vec<Option<Track>>,
    /// A state older than this is a silent vehicle's, s.
    silence_s: f64,
    /// The vehicles in this vehicle's formation now (those it has heard from lately, and
    /// itself), ascending, and the formation over them (`None`: the whole fleet's).
    members: Vec<usize>,
    survivors: Option<FormationController>,
    states: Vec<VehicleState>,
    ages_s: Vec<f64>,
    positions_m: Vec<Vector2<f64>>,
    velocities_mps: Vec<Vector2<f64>>,
}

/// A vehicle's predicted particle of eq. (30) at a time.
#[derive(Debug, Clone, Copy)]
struct Track {
    p: Vector2<f64>,
    v: Vector2<f64>,
    at_s: f64,
}

impl Picture {
    /// Vehicle `own`'s picture at the start of a run of `sc`: the plan.
    pub fn new(sc: &Scenario, own: usize) -> Self {
        let n = sc.n();
        Self {
            own,
            drag_rate_per_s: sc.formation.drag_rate_per_s,
            predict: sc.config.control.predict_states,
            dt_s: sc.dt_s,
            seen: sc
                .vehicles
                .iter()
                .map(|v| Sample::exact(v.initial, 0.0))
                .collect(),
            plans: vec![Vec::new(); n],
            tracks: vec![None; n],
            silence_s: f64::from(sc.config.control.silence_frames)
                * sc.link
                    .as_ref()
                    .map_or(sc.control_period_s(), |l| l.frame_s()),
            members: (0..n).collect(),
            survivors: None,
            states: Vec::with_capacity(n),
            ages_s: Vec::with_capacity(n),
            positions_m: Vec::with_capacity(n),
            velocities_mps: Vec::with_capacity(n),
        }
    }

    /// A packet of vehicle `from` reached this vehicle (an older one than it holds is
    /// dropped).
    pub fn hear(&mut self, from: usize, sample: Sample) {
        if from != self.own && sample.t_s >= self.seen[from].t_s {
            self.seen[from] = sample;
            self.tracks[from] = None;
        }
    }

    /// The vehicles in this vehicle's formation at its last decision, by index, ascending.
    pub fn members(&self) -> &[usize] {
        &self.members
    }

    /// The fleet's size.
    pub fn n(&self) -> usize {
        self.seen.len()
    }

    /// Takes in the states a transmission that reached this vehicle carries (see
    /// [`super::medium::expand`]).
    pub fn hear_all(
        &mut self,
        heard: &super::medium::Heard,
        posted: impl Fn(usize) -> super::medium::PostedCopies,
    ) {
        for (from, sample) in super::medium::expand(heard, self.n(), posted) {
            self.hear(from, sample);
        }
    }

    /// How old what this vehicle knows of vehicle `j` is at `t_s`, s (0 for itself).
    fn age_s(&self, j: usize, t_s: f64) -> f64 {
        if j == self.own {
            0.0
        } else {
            t_s - self.seen[j].t_s
        }
    }

    /// The vehicles this one has heard from within the silence, and itself; when they change,
    /// the formation over them (keep-slots).
    fn admit(&mut self, sc: &Scenario, t_s: f64) -> Result<(), LawError> {
        let members: Vec<usize> = (0..self.n())
            .filter(|&j| j == self.own || self.age_s(j, t_s) <= self.silence_s + 1e-9)
            .collect();
        if members != self.members {
            self.survivors = if members.len() == self.n() {
                None
            } else {
                let f = sc
                    .formation
                    .for_survivors(&sc.slots_m, &members)
                    .map_err(|e| LawError::new(&sc.config.control.law, t_s, e.to_string()))?;
                Some(f)
            };
            self.members = members;
        }
        Ok(())
    }

    /// The silent vehicles, where they were last known: what the safety filter keeps clear of.
    fn obstacles(&self, t_s: f64) -> Vec<Obstacle> {
        (0..self.n())
            .filter(|j| self.members.binary_search(j).is_err())
            .map(|j| {
                let s = self.seen[j];
                Obstacle {
                    position_m: s.state.position_m(),
                    velocity_mps: s.state.world_velocity_mps(),
                    age_s: t_s - s.t_s,
                }
            })
            .collect()
    }

    /// The members as this vehicle sees them at `t_s`, its own state being `own_state`.
    fn read(&mut self, own_state: VehicleState, t_s: f64) {
        self.states.clear();
        self.ages_s.clear();
        self.positions_m.clear();
        self.velocities_mps.clear();
        for m in 0..self.members.len() {
            let j = self.members[m];
            let s = self.seen[j];
            let state = if j == self.own {
                own_state
            } else if !self.predict || t_s - s.t_s <= 0.5 * self.dt_s {
                s.state
            } else {
                self.predicted(j, t_s)
            };
            self.ages_s.push(self.age_s(j, t_s));
            self.positions_m.push(state.position_m());
            self.velocities_mps.push(state.world_velocity_mps());
            self.states.push(state);
        }
    }

    /// Vehicle j at `t_s`: its track carried on from where it was under the command in effect
    /// there, or predicted afresh from its sample.
    fn predicted(&mut self, j: usize, t_s: f64) -> VehicleState {
        let (s, plan, a) = (self.seen[j], &self.plans[j], self.drag_rate_per_s);
        let track = match self.tracks[j] {
            Some(tr) if tr.at_s <= t_s => {
                let (p, v) = particle(tr.p, tr.v, command_at(plan, tr.at_s), a, t_s - tr.at_s);
                Track { p, v, at_s: t_s }
            }
            _ => {
                let (p, v) = predict_particle(s, plan, a, t_s);
                Track { p, v, at_s: t_s }
            }
        };
        self.tracks[j] = Some(track);
        turned(&s.state, track.p, track.v)
    }

    /// The law's step on this vehicle at `t_s`: the commands of the whole fleet from its
    /// picture (through the safety filter when the scenario has one), of which it applies its
    /// own and keeps the others' to predict them by.
    pub fn decide(
        &mut self,
        sc: &Scenario,
        law: &mut dyn FormationLaw,
        own_state: VehicleState,
        t_s: f64,
        orders: &mut Orders,
    ) -> Result<Vector2<f64>, LawError> {
        self.admit(sc, t_s)?;
        self.read(own_state, t_s);
        let formation = self.survivors.as_ref().unwrap_or(&sc.formation);
        let step = formation.step(t_s, &self.positions_m, &self.velocities_mps);
        let know = Knowledge {
            t_s,
            period_s: sc.control_period_s(),
            members: &self.members,
            states: &self.states,
            ages_s: &self.ages_s,
            positions_m: &self.positions_m,
            velocities_mps: &self.velocities_mps,
            steer_positions_m: &self.positions_m,
            steer_velocities_mps: &self.velocities_mps,
            formation,
            measured: &step,
            slots_m: &sc.slots_m,
        };
        orders.clear();
        law.step(&know, orders)?;
        orders.check(&sc.config.control.law, &know)?;
        if let Some(cfg) = &sc.barrier {
            orders.keep_clear(cfg, &know, &self.obstacles(t_s));
        }
        let mut own = Vector2::zeros();
        for (m, (&u, &c)) in orders
            .particle_mps2
            .iter()
            .zip(&orders.commands_mps2)
            .enumerate()
        {
            let j = self.members[m];
            if j == self.own {
                own = c;
            } else {
                plan(&mut self.plans[j], t_s, u, Some(self.seen[j]));
            }
        }
        Ok(own)
    }
}
