//! The coordinator's side of the exchange ([`Exchange`]): what it has received of each vehicle
//! and when that was, what each vehicle holds of its commands, and its prediction of each
//! vehicle from the last sample to now. The same object stands between the vehicles and the
//! controller in every mode (in-process, lockstep, realtime): the link's delays and losses
//! ([`crate::link`]) live here, never in the physics or the controller.
//!
//! Each control tick the coordinator hands it every vehicle's state as the medium carries it
//! ([`Exchange::uplink`]: over the ideal link it is received at once; over an acoustic one it
//! is sent in the vehicle's slot and arrives later, or never), asks for the view
//! ([`Exchange::view`]) and hands it the commands ([`Exchange::downlink`]), which come back as
//! what each vehicle holds at this tick.
//!
//! Prediction: from a sample of time `t_m` to now `t`, each vehicle moves as the ideal particle
//! of eq. (30), `p_ddot = a p_dot + u`, under the commands the coordinator sent it, taken as
//! applied from their nominal arrival (it does not know which were lost), solved exactly over
//! each interval of constant `u`. Its heading turns with its velocity; its yaw rate is the
//! sample's. Before a vehicle's first report arrives the coordinator takes its planned initial
//! state (the scenario's) as a sample of t = 0.

use crate::link::LinkParams;
use crate::model::VehicleState;
use nalgebra::Vector2;

/// A state and the simulation time it is of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The state (as the vehicle reported it).
    pub state: VehicleState,
    /// Its time, s.
    pub t_s: f64,
    /// Where the vehicle truly was, m: what the simulated medium ranges from (the controller
    /// never reads it).
    pub medium_m: Vector2<f64>,
}

impl Sample {
    /// A sample whose state is the truth (exact navigation, or a plan).
    pub fn exact(state: VehicleState, t_s: f64) -> Self {
        Self {
            state,
            t_s,
            medium_m: state.position_m(),
        }
    }
}

/// A report on its way to the coordinator: heard over `[start_s, end_s)` there, of vehicle `i`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct InFlight {
    start_s: f64,
    end_s: f64,
    i: usize,
    sample: Sample,
}

/// The coordinator's exchange with its fleet.
#[derive(Debug, Clone)]
pub struct Exchange {
    link: Option<LinkParams>,
    dt_s: f64,
    /// a X_u of eq. (30), 1/s.
    drag_rate_per_s: f64,
    predict: bool,
    /// The newest state the medium carried of each vehicle (for the ranges).
    heard: Vec<Option<Sample>>,
    /// The newest sample received of each vehicle.
    seen: Vec<Option<Sample>>,
    /// Reports on their way to the coordinator.
    up: Vec<InFlight>,
    /// Reports sent recently (sent s, from m, vehicle), whether they reach the coordinator or
    /// not: what a vehicle may hear over the broadcast.
    sent: Vec<(f64, Vector2<f64>, usize)>,
    /// Broadcasts on their way: (arrival s, vehicle, command's time s, command).
    down: Vec<(f64, usize, f64, Vector2<f64>)>,
    /// What each vehicle holds: (command's time s, command).
    held: Vec<Option<(f64, Vector2<f64>)>>,
    /// What the coordinator believes each vehicle applies: (from s, particle command), ascending.
    schedule: Vec<Vec<(f64, Vector2<f64>)>>,
}

impl Exchange {
    /// The exchange of a fleet whose planned initial states are `initial`, over `link` (`None`:
    /// ideal), with step `dt_s` and the fleet's drag rate `a`; `predict` turns prediction on.
    pub fn new(
        initial: &[VehicleState],
        link: Option<LinkParams>,
        dt_s: f64,
        drag_rate_per_s: f64,
        predict: bool,
    ) -> Self {
        let n = initial.len();
        let planned = link.is_some().then_some(());
        Self {
            dt_s,
            drag_rate_per_s,
            predict,
            heard: vec![None; n],
            seen: initial
                .iter()
                .map(|&state| planned.map(|()| Sample::exact(state, 0.0)))
                .collect(),
            up: Vec::new(),
            sent: Vec::new(),
            down: Vec::new(),
            held: vec![None; n],
            schedule: vec![Vec::new(); n],
            link,
        }
    }

    /// The exchange of a scenario's fleet, link and prediction switch.
    pub fn of(sc: &crate::scenario::Scenario) -> Self {
        let initial: Vec<VehicleState> = sc.vehicles.iter().map(|v| v.initial).collect();
        Self::new(
            &initial,
            sc.link.clone(),
            sc.dt_s,
            sc.formation.drag_rate_per_s,
            sc.config.control.predict_states,
        )
    }

    /// A restarted coordinator has no plan to stand in for the vehicles it has not heard from:
    /// it waits for their reports (see the coordinator's step, which uses the state the medium
    /// carries until then).
    pub fn forget_plan(&mut self) {
        self.seen.iter_mut().for_each(|s| *s = None);
    }

    /// True over the ideal link.
    pub fn is_ideal(&self) -> bool {
        self.link.is_none()
    }

    fn coordinator_m(&self, link: &LinkParams) -> Vector2<f64> {
        let host = link.host().and_then(|h| self.heard[h].map(|s| s.medium_m));
        link.coordinator_at(host)
    }

    /// The slant range from the coordinator's modem to the one at `p_m`.
    fn range_m(&self, link: &LinkParams, p_m: Vector2<f64>) -> f64 {
        link.slant_m(
            (p_m - self.coordinator_m(link)).norm(),
            link.host().is_none(),
        )
    }

    /// Vehicle i's state of time `t_s` as the medium carries it at step k (at tick k of
    /// lockstep the state of tick k; in realtime its newest).
    pub fn uplink(&mut self, k: u64, i: usize, sample: Sample) {
        if self.heard[i].is_none_or(|h| sample.t_s >= h.t_s) {
            self.heard[i] = Some(sample);
        }
        let Some(link) = &self.link else {
            self.receive(i, sample);
            return;
        };
        if link.on_board(i) {
            self.receive(i, sample);
        } else if link.uplink_at(i, k) {
            let range = self.range_m(link, sample.medium_m);
            let sent_s = k as f64 * self.dt_s;
            let horizon = sent_s - 2.0 * link.frame_s() - link.max_range_m / link.sound_speed_mps;
            self.sent.retain(|(t, _, _)| *t >= horizon);
            self.sent.push((sent_s, sample.medium_m, i));
            if let Some(travel) = link.uplink(i, k, self.dt_s, range) {
                let packet = InFlight {
                    start_s: sent_s + travel - link.packet_s,
                    end_s: sent_s + travel,
                    i,
                    sample,
                };
                // Two reports heard at once at the coordinator are both lost.
                let before = self.up.len();
                self.up
                    .retain(|o| !(o.start_s < packet.end_s && packet.start_s < o.end_s));
                if self.up.len() == before {
                    self.up.push(packet);
                }
            }
        }
    }

    fn receive(&mut self, i: usize, sample: Sample) {
        if self.seen[i].is_none_or(|s| sample.t_s >= s.t_s) {
            self.seen[i] = Some(sample);
        }
    }

    /// Takes in the reports arrived by `t_s`.
    pub fn arrive(&mut self, t_s: f64) {
        let mut k = 0;
        while k < self.up.len() {
            if self.up[k].end_s <= t_s + 1e-9 {
                let p = self.up.swap_remove(k);
                self.receive(p.i, p.sample);
            } else {
                k += 1;
            }
        }
    }

    /// The newest sample of vehicle i (`None`: never heard of).
    pub fn sample(&self, i: usize) -> Option<Sample> {
        self.seen[i]
    }

    /// How old vehicle i's information is at `t_s`, s (NaN: none).
    pub fn age_s(&self, i: usize, t_s: f64) -> f64 {
        self.seen[i].map_or(f64::NAN, |s| t_s - s.t_s)
    }

    /// Vehicle i's state at `t_s` as the coordinator sees it: its newest sample, predicted
    /// forward to `t_s` when it is older (and prediction is on).
    pub fn view(&self, i: usize, t_s: f64) -> Option<VehicleState> {
        let s = self.seen[i]?;
        if !self.predict || t_s - s.t_s <= 0.5 * self.dt_s {
            return Some(s.state);
        }
        Some(self.predict_from(i, s, t_s))
    }

    fn predict_from(&self, i: usize, s: Sample, t_s: f64) -> VehicleState {
        predict(s, &self.schedule[i], self.drag_rate_per_s, t_s)
    }

    /// The commands of step k (time `t_s`): `commands[i]` what goes to vehicle i (`None`:
    /// nothing, it is not flying), `particle[i]` what it is meant to realise as the particle of
    /// eq. (30) (the command before the coupling compensation). Returns what each vehicle holds
    /// at this tick (`None`: nothing yet, or older than the link's command timeout: it holds).
    pub fn downlink(
        &mut self,
        k: u64,
        t_s: f64,
        commands: &[Option<Vector2<f64>>],
        particle: &[Option<Vector2<f64>>],
    ) -> Vec<Option<Vector2<f64>>> {
        let Some(link) = &self.link else {
            for (i, u) in particle.iter().enumerate() {
                if let Some(u) = u {
                    plan(&mut self.schedule[i], t_s, *u, self.seen[i]);
                }
            }
            return commands.to_vec();
        };
        let broadcast = link.downlink_at(k);
        let here = self.coordinator_m(link);
        for (i, (c, u)) in commands.iter().zip(particle).enumerate() {
            let (Some(c), Some(u)) = (c, u) else {
                continue;
            };
            if link.on_board(i) {
                self.held[i] = Some((t_s, *c));
                plan(&mut self.schedule[i], t_s, *u, self.seen[i]);
            } else if broadcast {
                let at = self.heard[i].map(|h| h.medium_m);
                let range = at.map_or(0.0, |p| {
                    link.slant_m((p - here).norm(), link.host().is_none())
                });
                plan(
                    &mut self.schedule[i],
                    t_s + link.travel_s(range),
                    *u,
                    self.seen[i],
                );
                let heard_clear = at.is_none_or(|p| !self.hears_a_report(link, i, p, t_s, range));
                if let Some(travel) = link.downlink(i, k, self.dt_s, range) {
                    if heard_clear {
                        self.down.push((t_s + travel, i, t_s, *c));
                    }
                }
            }
        }
        let mut j = 0;
        while j < self.down.len() {
            if self.down[j].0 <= t_s + 1e-9 {
                let (_, i, t_cmd, c) = self.down.swap_remove(j);
                if self.held[i].is_none_or(|(t, _)| t_cmd >= t) {
                    self.held[i] = Some((t_cmd, c));
                }
            } else {
                j += 1;
            }
        }
        let timeout = link.command_timeout_s;
        commands
            .iter()
            .zip(&self.held)
            .map(|(c, h)| {
                c.and(*h)
                    .filter(|(t, _)| t_s - t <= timeout + 1e-9)
                    .map(|(_, u)| u)
            })
            .collect()
    }
}

impl Exchange {
    /// The fate at each vehicle of the coordinator's broadcast of step k (time `t_s`): the
    /// interval over which it hears it whole, or `None` (lost: the draw, half duplex, another
    /// vehicle's report heard at once). A vehicle on board hears it at once; over the ideal
    /// link every vehicle does.
    pub fn broadcast_fates(&self, k: u64, t_s: f64) -> Vec<Option<(f64, f64)>> {
        let n = self.heard.len();
        let Some(link) = &self.link else {
            return vec![Some((t_s, t_s)); n];
        };
        let here = self.coordinator_m(link);
        (0..n)
            .map(|i| {
                if link.on_board(i) {
                    return Some((t_s, t_s));
                }
                let at = self.heard[i].map(|h| h.medium_m);
                let range = at.map_or(0.0, |p| {
                    link.slant_m((p - here).norm(), link.host().is_none())
                });
                let clear = at.is_none_or(|p| !self.hears_a_report(link, i, p, t_s, range));
                let travel = link.downlink(i, k, self.dt_s, range)?;
                clear.then_some((t_s + range / link.sound_speed_mps, t_s + travel))
            })
            .collect()
    }

    /// True if vehicle `i` at `p_m`, hearing the broadcast of `t_s` over `range_m`, hears
    /// another vehicle's report at the same time (both signals at its modem: the broadcast is
    /// lost there).
    fn hears_a_report(
        &self,
        link: &LinkParams,
        i: usize,
        p_m: Vector2<f64>,
        t_s: f64,
        range_m: f64,
    ) -> bool {
        let c = link.sound_speed_mps;
        let hear = (t_s + range_m / c, t_s + range_m / c + link.packet_s);
        self.sent.iter().any(|&(sent_s, from_m, j)| {
            let arrive = sent_s + (from_m - p_m).norm() / c;
            j != i && arrive < hear.1 && hear.0 < arrive + link.packet_s
        })
    }
}

/// A vehicle's state at `t_s` predicted from its sample `s` as the particle of eq. (30) with
/// drag rate `a` under `plan` ((from s, particle command), ascending): solved exactly over each
/// interval of constant command. Its heading turns with its velocity; its yaw rate is the
/// sample's.
pub(crate) fn predict(s: Sample, plan: &[(f64, Vector2<f64>)], a: f64, t_s: f64) -> VehicleState {
    let (p, v) = predict_particle(s, plan, a, t_s);
    turned(&s.state, p, v)
}

/// The particle's position and velocity of [`predict`].
pub(crate) fn predict_particle(
    s: Sample,
    plan: &[(f64, Vector2<f64>)],
    a: f64,
    t_s: f64,
) -> (Vector2<f64>, Vector2<f64>) {
    let mut p = s.state.position_m();
    let mut v = s.state.world_velocity_mps();
    // The command in effect at the sample, then each change up to now.
    let mut at = s.t_s;
    let mut u = command_at(plan, at);
    let t_m = s.t_s;
    let changes = plan.iter().filter(|(from, _)| *from > t_m && *from < t_s);
    for &(from, next) in changes.chain(std::iter::once(&(t_s, Vector2::zeros()))) {
        (p, v) = particle(p, v, u, a, from - at);
        at = from;
        u = next;
    }
    (p, v)
}

/// The command of `plan` in effect at `t_s` (zero before its first).
pub(crate) fn command_at(plan: &[(f64, Vector2<f64>)], t_s: f64) -> Vector2<f64> {
    // The plan is sorted by time.
    match plan.partition_point(|(from, _)| *from <= t_s) {
        0 => Vector2::zeros(),
        i => plan[i - 1].1,
    }
}

/// The state of a vehicle sampled at `s` that is now at `p` with velocity `v`: the heading
/// turns with the velocity (the sideslip kept), the body speeds follow; the yaw rate is the
/// sample's.
pub(crate) fn turned(s: &VehicleState, p: Vector2<f64>, v: Vector2<f64>) -> VehicleState {
    let v0 = s.world_velocity_mps();
    let mut psi = s.psi_rad;
    if v0.norm() > 1e-3 && v.norm() > 1e-3 {
        let turn = v0.x * v.y - v0.y * v.x;
        psi += turn.atan2(v0.dot(&v));
    }
    let (sn, cs) = psi.sin_cos();
    VehicleState {
        x_m: p.x,
        y_m: p.y,
        psi_rad: psi,
        u_mps: cs * v.x + sn * v.y,
        v_mps: -sn * v.x + cs * v.y,
        r_radps: s.r_radps,
    }
}

/// Appends "from `from_s` on, `u`" to a vehicle's plan, dropping what its newest sample no
/// longer needs (every entry before the one in effect at the sample).
pub(crate) fn plan(
    plan: &mut Vec<(f64, Vector2<f64>)>,
    from_s: f64,
    u: Vector2<f64>,
    seen: Option<Sample>,
) {
    // Entries arrive in time order except when a nearer vehicle's broadcast lands sooner;
    // keep the plan sorted.
    let at = plan.partition_point(|(f, _)| *f <= from_s);
    plan.insert(at, (from_s, u));
    if let Some(s) = seen {
        let in_effect = plan.partition_point(|(f, _)| *f <= s.t_s);
        if in_effect > 1 {
            plan.drain(..in_effect - 1);
        }
    }
}

/// The exact solution of `p_ddot = a p_dot + u` over `h` seconds from (p, v).
pub(crate) fn particle(
    p: Vector2<f64>,
    v: Vector2<f64>,
    u: Vector2<f64>,
    a: f64,
    h: f64,
) -> (Vector2<f64>, Vector2<f64>) {
    if h <= 0.0 {
        return (p, v);
    }
    let ah = a * h;
    if ah.abs() < 1e-6 {
        // a -> 0: constant acceleration (the series to second order in a h).
        let e1 = h * (1.0 + ah / 2.0);
        let e2 = h * h / 2.0 * (1.0 + ah / 3.0);
        return (p + v * e1 + u * e2, v * (1.0 + ah) + u * e1);
    }
    let g = ah.exp_m1() / a; // (e^{ah} - 1) / a
    (p + v * g + u * ((g - h) / a), v * (1.0 + a * g) + u * g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::{LinkConfig, LinkPreset};
    use proptest::prelude::*;

    fn still(x: f64, y: f64, u: f64) -> VehicleState {
        VehicleState {
            x_m: x,
            y_m: y,
            psi_rad: 0.0,
            u_mps: u,
            v_mps: 0.0,
            r_radps: 0.0,
        }
    }

    proptest! {
        #[test]
        fn the_particle_solution_satisfies_its_equation(
            a in -1.0..-1e-4f64, u in -1.0..1.0f64, v in -2.0..2.0f64, h in 0.0..30.0f64,
        ) {
            // Against a fine RK4 of p_ddot = a p_dot + u.
            let (p1, v1) = particle(Vector2::zeros(), Vector2::new(v, 0.0), Vector2::new(u, 0.0), a, h);
            let n = 20_000;
            let dt = h / n as f64;
            let (mut p, mut w) = (0.0, v);
            for _ in 0..n {
                let f = |w: f64| a * w + u;
                let (k1, l1) = (w, f(w));
                let (k2, l2) = (w + dt / 2.0 * l1, f(w + dt / 2.0 * l1));
                let (k3, l3) = (w + dt / 2.0 * l2, f(w + dt / 2.0 * l2));
                let (k4, l4) = (w + dt * l3, f(w + dt * l3));
                p += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
                w += dt / 6.0 * (l1 + 2.0 * l2 + 2.0 * l3 + l4);
            }
            prop_assert!((p1.x - p).abs() < 1e-6 * (1.0 + p.abs()), "{} vs {}", p1.x, p);
            prop_assert!((v1.x - w).abs() < 1e-8);
            // And the a -> 0 branch joins the exact one.
            let (q, _) = particle(Vector2::zeros(), Vector2::new(v, 0.0), Vector2::new(u, 0.0), 1e-9, h);
            prop_assert!((q.x - (v * h + u * h * h / 2.0)).abs() < 1e-6 * (1.0 + q.x.abs()));
        }
    }

    #[test]
    fn over_the_ideal_link_the_view_is_the_state_of_this_tick() {
        let init = [still(0.0, 0.0, 1.0)];
        let mut x = Exchange::new(&init, None, 0.01, -0.5, true);
        assert_eq!(x.view(0, 0.0), None, "nothing heard yet");
        let s = Sample::exact(still(3.0, 1.0, 1.0), 0.5);
        x.uplink(50, 0, s);
        assert_eq!(x.view(0, 0.5), Some(s.state));
        assert_eq!(x.age_s(0, 0.5), 0.0);
        let sent = x.downlink(
            50,
            0.5,
            &[Some(Vector2::new(0.1, 0.0))],
            &[Some(Vector2::new(0.1, 0.0))],
        );
        assert_eq!(sent, vec![Some(Vector2::new(0.1, 0.0))]);
    }

    #[test]
    fn a_stale_sample_is_predicted_forward_under_the_commands_sent() {
        let init = [still(0.0, 0.0, 0.0)];
        let mut x = Exchange::new(&init, None, 0.01, -0.5, true);
        x.uplink(0, 0, Sample::exact(still(0.0, 0.0, 1.0), 0.0));
        let u = Vector2::new(0.5, 0.0);
        x.downlink(0, 0.0, &[Some(u)], &[Some(u)]);
        // u = -a v: the particle keeps its speed, 1 m/s, for the 2 s since the sample.
        let p = x.view(0, 2.0).unwrap();
        assert!(
            (p.x_m - 2.0).abs() < 1e-12 && (p.u_mps - 1.0).abs() < 1e-12,
            "{p:?}"
        );
        assert_eq!(x.age_s(0, 2.0), 2.0);
        // Without prediction the stale sample is held.
        let mut held = Exchange::new(&init, None, 0.01, -0.5, false);
        held.uplink(0, 0, Sample::exact(still(0.0, 0.0, 1.0), 0.0));
        assert_eq!(held.view(0, 2.0).unwrap().x_m, 0.0);
    }

    /// A lossless acoustic link for `ids` with `f` applied to its table.
    fn lossless(ids: &[u32], f: impl Fn(&mut LinkConfig)) -> Option<LinkParams> {
        let mut c = LinkConfig {
            preset: LinkPreset::AcousticModem,
            loss_within_range: Some(0.0),
            max_range_m: Some(1e5),
            nominal_range_m: Some(5e4),
            half_duplex: Some(false),
            ..Default::default()
        };
        f(&mut c);
        c.resolve(ids, 0.01, 1, 0).unwrap()
    }

    #[test]
    fn a_report_travels_from_where_the_vehicle_is_not_where_it_thinks_it_is_and_down_to_it() {
        let link = lossless(&[1], |c| c.vehicle_depth_m = Some(400.0));
        let mut x = Exchange::new(&[still(0.0, 0.0, 0.0)], link, 0.01, -0.5, false);
        // It believes it is at the coordinator; it is 300 m away, 400 m down: 500 m slant.
        let sample = Sample {
            state: still(0.0, 0.0, 1.0),
            t_s: 4.0,
            medium_m: Vector2::new(300.0, 0.0),
        };
        x.uplink(400, 0, sample);
        x.arrive(7.0 + 0.333);
        assert_eq!(x.sample(0).unwrap().t_s, 0.0, "still on its way");
        x.arrive(7.0 + 0.334);
        assert_eq!(
            x.sample(0).unwrap().t_s,
            4.0,
            "3 s of signal and 500 m / 1500 m/s"
        );
    }

    #[test]
    fn two_reports_heard_at_once_at_the_coordinator_are_both_lost() {
        // Vehicle 1 reports at 4 s from 2400 m (heard over [5.6, 8.6)), vehicle 2 at 8 s
        // from 30 m (heard over [8.02, 11.02)): they overlap, and neither arrives.
        let link = lossless(&[1, 2], |_| {});
        let init = [still(0.0, 0.0, 0.0), still(0.0, 0.0, 0.0)];
        let run = |far_m: f64| {
            let mut x = Exchange::new(&init, link.clone(), 0.01, -0.5, false);
            for k in 0..=1500u64 {
                let t = k as f64 * 0.01;
                x.uplink(k, 0, Sample::exact(still(far_m, 0.0, 1.0), t));
                x.uplink(k, 1, Sample::exact(still(30.0, 0.0, 1.0), t));
                x.arrive(t);
            }
            (x.sample(0).unwrap().t_s, x.sample(1).unwrap().t_s)
        };
        assert_eq!(run(2400.0), (0.0, 0.0), "both lost");
        // From 1200 m vehicle 1's report is heard over [4.8, 7.8): clear of vehicle 2's.
        assert_eq!(run(1200.0), (4.0, 8.0));
    }

    #[test]
    fn a_broadcast_is_lost_at_a_vehicle_that_hears_another_report_at_the_same_time() {
        // Vehicle 2 reports at 8 s, from 3000 m along x; the next broadcast (at 12 s) reaches
        // vehicle 1, 3000 m along -x, over [14, 17); vehicle 2's report reaches vehicle 1
        // (6000 m away) over [12, 15): at once.
        let link = lossless(&[1, 2], |_| {});
        let init = [still(-3000.0, 0.0, 0.0), still(3000.0, 0.0, 0.0)];
        // The command of tick t is (t, 0): what vehicle 1 holds at 17.5 s says which
        // broadcast reached it last.
        let run = |report_from_m: f64| {
            let mut x = Exchange::new(&init, link.clone(), 0.01, -0.5, false);
            let mut held = None;
            for k in 0..=1750u64 {
                let t = k as f64 * 0.01;
                x.uplink(k, 0, Sample::exact(still(-3000.0, 0.0, 0.0), t));
                x.uplink(k, 1, Sample::exact(still(report_from_m, 0.0, 0.0), t));
                x.arrive(t);
                let u = Some(Vector2::new(t, 0.0));
                held = x.downlink(k, t, &[u, u], &[u, u])[0].map(|c| c.x);
            }
            held
        };
        assert_eq!(
            run(3000.0),
            Some(0.0),
            "the 12 s broadcast is lost at vehicle 1"
        );
        assert_eq!(
            run(-2990.0),
            Some(12.0),
            "a report heard before it leaves it clear"
        );
    }

    #[test]
    fn over_an_acoustic_link_a_report_arrives_in_its_slot_after_its_travel() {
        let c = LinkConfig {
            preset: LinkPreset::AcousticModem,
            loss_within_range: Some(0.0),
            ..Default::default()
        };
        let link = c.resolve(&[1, 2], 0.01, 1, 0).unwrap();
        let init = [still(0.0, 0.0, 0.0), still(0.0, 0.0, 0.0)];
        let mut x = Exchange::new(&init, link, 0.01, -0.5, false);
        // Before any report the plan stands in, as of t = 0.
        assert_eq!(x.sample(1).unwrap().t_s, 0.0);
        let at = |t: f64| Sample::exact(still(1500.0, 0.0, 1.0), t);
        for k in 0..=1000u64 {
            let t = k as f64 * 0.01;
            x.uplink(k, 1, at(t));
            x.arrive(t);
        }
        // Vehicle 2 reports in slot 2 (t = 8 s) from 1500 m: 3 s of signal and 1 s of travel.
        assert_eq!(x.sample(1).unwrap().t_s, 0.0);
        let mut x2 = x.clone();
        x2.arrive(11.999);
        assert_eq!(x2.sample(1).unwrap().t_s, 0.0);
        x.arrive(12.0);
        assert_eq!(x.sample(1).unwrap().t_s, 8.0);
        assert!((x.age_s(1, 12.0) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn a_vehicle_holds_the_broadcast_until_the_next_arrives_and_then_times_out() {
        let c = LinkConfig {
            preset: LinkPreset::AcousticModem,
            loss_within_range: Some(0.0),
            command_timeout_s: Some(12.0),
            ..Default::default()
        };
        let link = c.resolve(&[1], 0.01, 1, 0).unwrap();
        let init = [still(0.0, 0.0, 0.0)];
        let mut x = Exchange::new(&init, link, 0.01, -0.5, false);
        x.uplink(0, 0, Sample::exact(still(0.0, 0.0, 0.0), 0.0));
        let mut held = Vec::new();
        for k in 0..2000u64 {
            let t = k as f64 * 0.01;
            let u = Some(Vector2::new(t, 0.0));
            held.push(x.downlink(k, t, &[u], &[u])[0]);
        }
        // Frame 8 s (2 slots); the broadcast of t = 0 lands at 3 s, that of 8 s at 11 s.
        assert_eq!(held[299], None);
        assert_eq!(held[300], Some(Vector2::new(0.0, 0.0)));
        assert_eq!(held[1099], Some(Vector2::new(0.0, 0.0)));
        assert_eq!(held[1100], Some(Vector2::new(8.0, 0.0)));
        // The command of t = 16 s arrived at 19 s; when nothing arrives, it times out.
        assert_eq!(held[1999], Some(Vector2::new(16.0, 0.0)));
        let mut lossy = Exchange::new(
            &init,
            c.resolve(&[1], 0.01, 1, 0).unwrap().map(|mut p| {
                p.loss_within_range = 1.0;
                p
            }),
            0.01,
            -0.5,
            false,
        );
        lossy.held[0] = Some((0.0, Vector2::new(1.0, 0.0)));
        let u = Some(Vector2::new(2.0, 0.0));
        assert_eq!(
            lossy.downlink(1200, 12.0, &[u], &[u])[0],
            Some(Vector2::new(1.0, 0.0))
        );
        assert_eq!(lossy.downlink(1201, 12.01, &[u], &[u])[0], None);
    }
}
