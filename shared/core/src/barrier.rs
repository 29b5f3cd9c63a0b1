//! The safety filter: a control barrier function between any formation law and the vehicles.
//! It changes the commands u_i as little as it must (least squares) so that every pair keeps
//! at least `min_separation_m`, on the particle model of eq. (30), p_ddot = u + a X_u p_dot,
//! with each vehicle able to brake at `max_accel_mps2`.
//!
//! The barrier is Wang, Ames & Egerstedt's (*Safety barrier certificates for collisions-free
//! multirobot systems*, IEEE T-RO 33(3), 2017, eq. 6-9): for a pair with relative position
//! dp, velocity dv and d = |dp|,
//! `h = sqrt(2 (a_i + a_j) (d - D_s)) + dp . dv / d`, positive while the pair can still brake
//! apart in time, kept so by `h_dot >= -gamma h^3`, which is linear in the commands:
//! `-dp . (u_i - u_j) <= b_ij` with
//! `b_ij = gamma h^3 d + |dv|^2 - (dp . dv)^2 / d^2 + (a_i + a_j) dp . dv / sqrt(2 (a_i + a_j) (d - D_s)) + a X_u dp . dv`
//! (the last term: the drag of eq. 30, which acts on both; a separation D_s growing at g
//! turns d_dot into d_dot - g in h and in the third term, our extension for obstacles). Their
//! centralised programme (eq. 12) is solved over the whole fleet: the commands nearest the
//! law's that every pair's constraint admits. A vehicle nobody steers (lost, quarantined,
//! frozen) is an obstacle whose constraint the steered vehicle takes alone: it is placed where
//! it was last known, coasting on the drag of eq. (30) since (safe inputs), and the separation
//! kept from it grows by `uncertainty_growth_mps` per second of age. Where the filter runs
//! follows the law: on the coordinator, from what it knows.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// The `[safety]` table: the safety filter between the formation law and the vehicles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Filter the law's commands (false: fly the raw law, to see what it does). Default true.
    pub filter: bool,
    /// The least distance kept between two vehicles' centres, m. Default: two
    /// `safety_radius_m` plus 0.5 m.
    pub min_separation_m: Option<f64>,
    /// The deceleration each vehicle is counted on for braking, m/s^2. Default 0.5.
    pub max_accel_mps2: f64,
    /// The barrier's gain gamma (`h_dot >= -gamma h^3`), 1/(m s). Default 1.
    pub barrier_gain: f64,
    /// How fast the separation kept from a vehicle the law no longer steers grows with the
    /// age of what is known of it, m/s. Default 0.1.
    pub uncertainty_growth_mps: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            filter: true,
            min_separation_m: None,
            max_accel_mps2: 0.5,
            barrier_gain: 1.0,
            uncertainty_growth_mps: 0.1,
        }
    }
}

/// The margin added to two safety radii for the default separation, m.
pub const DEFAULT_MARGIN_M: f64 = 0.5;

impl SafetyConfig {
    /// The filter's figures for vehicles of `safety_radius_m` on the particle model of drag
    /// rate `drag_rate_per_s` (`None`: the filter is off), or the field that is wrong and why.
    pub fn barrier(
        &self,
        safety_radius_m: f64,
        drag_rate_per_s: f64,
    ) -> Result<Option<BarrierConfig>, (&'static str, String)> {
        let min_separation_m = self
            .min_separation_m
            .unwrap_or(2.0 * safety_radius_m + DEFAULT_MARGIN_M);
        for (field, x) in [
            ("min_separation_m", min_separation_m),
            ("max_accel_mps2", self.max_accel_mps2),
            ("barrier_gain", self.barrier_gain),
        ] {
            if !(x.is_finite() && x > 0.0) {
                return Err((field, format!("must be finite and > 0, got {x}")));
            }
        }
        let g = self.uncertainty_growth_mps;
        if !(g.is_finite() && g >= 0.0) {
            return Err((
                "uncertainty_growth_mps",
                format!("must be finite and >= 0, got {g}"),
            ));
        }
        Ok(self.filter.then_some(BarrierConfig {
            min_separation_m,
            max_accel_mps2: self.max_accel_mps2,
            gain: self.barrier_gain,
            uncertainty_growth_mps: g,
            drag_rate_per_s,
        }))
    }
}

/// The filter's figures (`[safety]`, validated by the scenario).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BarrierConfig {
    /// The least distance kept between two vehicles' centres, m.
    pub min_separation_m: f64,
    /// The deceleration each vehicle is counted on for braking, m/s^2 (a_i above).
    pub max_accel_mps2: f64,
    /// gamma of `h_dot >= -gamma h^3`, 1/(m s): larger lets pairs approach the barrier
    /// faster.
    pub gain: f64,
    /// How fast the separation kept from an unsteered vehicle grows with the age of what is
    /// known of it, m/s.
    pub uncertainty_growth_mps: f64,
    /// The drag rate a X_u of eq. (30), 1/s (negative).
    pub drag_rate_per_s: f64,
}

/// A vehicle the law does not steer, as last known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Its world position then, m.
    pub position_m: Vector2<f64>,
    /// Its world velocity then, m/s.
    pub velocity_mps: Vector2<f64>,
    /// How long ago, s.
    pub age_s: f64,
}

impl Obstacle {
    /// Where it is now and how fast it moves, coasting on the drag of eq. (30) (safe inputs:
    /// no thrust) since it was last known: p + v (1 - e^(lambda t)) / (-lambda), v e^(lambda t).
    fn predicted(&self, drag_rate_per_s: f64) -> (Vector2<f64>, Vector2<f64>) {
        let t = self.age_s.max(0.0);
        if drag_rate_per_s >= 0.0 {
            return (self.position_m + self.velocity_mps * t, self.velocity_mps);
        }
        let decay = (drag_rate_per_s * t).exp();
        let travelled = (1.0 - decay) / -drag_rate_per_s;
        (
            self.position_m + self.velocity_mps * travelled,
            self.velocity_mps * decay,
        )
    }
}

/// A half-plane `a . u <= b` on one vehicle's command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct HalfPlane {
    pub(crate) a: Vector2<f64>,
    pub(crate) b: f64,
}

/// One constraint of the fleet's programme: `a . u_i - a . u_j <= b` for a pair, `a . u_i <= b`
/// against an obstacle (`j` = None).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Constraint {
    i: usize,
    j: Option<usize>,
    plane: HalfPlane,
}

impl Constraint {
    /// `a_k . x - b_k` at the commands `u`.
    fn excess(&self, u: &[Vector2<f64>]) -> f64 {
        let mut lhs = self.plane.a.dot(&u[self.i]);
        if let Some(j) = self.j {
            lhs -= self.plane.a.dot(&u[j]);
        }
        lhs - self.plane.b
    }

    /// |a_k|^2 over the stacked commands.
    fn norm_squared(&self) -> f64 {
        let one = self.plane.a.norm_squared();
        if self.j.is_some() {
            2.0 * one
        } else {
            one
        }
    }

    /// Moves the commands by `-step a_k`.
    fn apply(&self, u: &mut [Vector2<f64>], step: f64) {
        u[self.i] -= self.plane.a * step;
        if let Some(j) = self.j {
            u[j] += self.plane.a * step;
        }
    }

    /// Admitted, to rounding.
    fn admits(&self, u: &[Vector2<f64>]) -> bool {
        self.excess(u) <= 1e-9 * (1.0 + self.plane.b.abs())
    }
}

/// What the filter did at one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Filtered {
    /// Commands it changed.
    pub changed: usize,
    /// The largest change, m/s^2.
    pub largest_change_mps2: f64,
}

/// `-dp . du <= b` for a pair at relative position `dp`, velocity `dv`, separation `ds_m`
/// growing at `growth_mps`, braking `brake_mps2` together (a_i + a_j): the constraint as
/// (`-dp`, b). A growing separation is an approach at `growth_mps` more: the d_dot of `h`
/// becomes d_dot - growth.
fn pair_constraint(
    cfg: &BarrierConfig,
    (dp, dv): (Vector2<f64>, Vector2<f64>),
    (ds_m, growth_mps): (f64, f64),
    brake_mps2: f64,
) -> HalfPlane {
    let d = dp.norm();
    if d <= ds_m || d == 0.0 {
        // Inside the barrier already: push apart at full braking.
        let away = if d > 0.0 { dp / d } else { Vector2::x() };
        return HalfPlane {
            a: -away,
            b: -brake_mps2,
        };
    }
    let closing = dp.dot(&dv);
    let root = (2.0 * brake_mps2 * (d - ds_m)).sqrt();
    let h = root + closing / d - growth_mps;
    let b = cfg.gain * h.powi(3) * d + dv.norm_squared() - closing * closing / (d * d)
        + brake_mps2 * (closing - growth_mps * d) / root
        + cfg.drag_rate_per_s * closing;
    HalfPlane { a: -dp, b }
}

/// Sweeps of Hildreth's method at most (each visits every constraint once).
const MAX_SWEEPS: usize = 5000;

/// Pairs farther apart than this are left out, m: at the fleets' speeds (a few m/s) and the
/// barrier's braking their constraint is slack by orders of magnitude.
pub const RANGE_M: f64 = 50.0;

/// Filters `commands` (one per steered vehicle, with their `positions_m` and
/// `velocities_mps`) against each other and the `obstacles`, in place; returns what changed.
/// Commands every constraint already admits are returned bit for bit; otherwise the nearest
/// admissible ones (least squares over the fleet), by Hildreth's dual coordinate ascent
/// (Hildreth 1957; Luenberger & Ye, *Linear and Nonlinear Programming*, 4th ed., sec. 14.9).
/// Without actuator limits the pairs' constraints always admit a solution (an expansion of
/// the fleet satisfies every one); obstacles can corner a vehicle, and then the method stops
/// after its last sweep with the commands it has, the nearest it found.
pub fn filter(
    cfg: &BarrierConfig,
    positions_m: &[Vector2<f64>],
    velocities_mps: &[Vector2<f64>],
    obstacles: &[Obstacle],
    commands: &mut [Vector2<f64>],
) -> Filtered {
    let constraints = constraints(cfg, positions_m, velocities_mps, obstacles);
    if constraints.iter().all(|c| c.admits(commands)) {
        return Filtered::default();
    }
    let wanted = commands.to_vec();
    project(&constraints, commands);
    let mut done = Filtered::default();
    for (u, w) in commands.iter().zip(&wanted) {
        if u != w {
            done.changed += 1;
            done.largest_change_mps2 = done.largest_change_mps2.max((u - w).norm());
        }
    }
    done
}

/// Moves `commands` to the nearest point every constraint admits: Hildreth's method, then the
/// exact solution on the constraints it found active where that one satisfies the optimality
/// conditions (Hildreth converges slowly where two constraints are nearly parallel).
fn project(constraints: &[Constraint], commands: &mut [Vector2<f64>]) {
    let wanted = commands.to_vec();
    let lambda = hildreth(constraints, commands);
    // From the constraints Hildreth holds active: drop the one of the most negative multiplier
    // or add the most violated one, until the optimality conditions hold (a few rounds: the
    // active sets of these programmes are small).
    // Largest multipliers first: a dependent set (more active constraints than the commands
    // can meet at once) loses its weakest member.
    let mut active: Vec<usize> = (0..constraints.len())
        .filter(|&k| lambda[k] > 0.0)
        .collect();
    active.sort_by(|&a, &b| lambda[b].total_cmp(&lambda[a]).then(a.cmp(&b)));
    for _ in 0..2 * constraints.len() + 2 {
        let set: Vec<&Constraint> = active.iter().map(|&k| &constraints[k]).collect();
        let (x, mu) = on_active_set(&set, &wanted);
        let Some(x) = x else {
            active.pop();
            continue;
        };
        if let Some(worst) = (0..mu.len())
            .filter(|&k| mu[k] < 0.0)
            .min_by(|&a, &b| mu[a].total_cmp(&mu[b]))
        {
            active.remove(worst);
            continue;
        }
        let violated = (0..constraints.len())
            .filter(|&k| !constraints[k].admits(&x))
            .max_by(|&a, &b| {
                constraints[a]
                    .excess(&x)
                    .total_cmp(&constraints[b].excess(&x))
            });
        match violated {
            None => {
                commands.copy_from_slice(&x);
                return;
            }
            Some(k) if !active.contains(&k) => active.push(k),
            Some(_) => return,
        }
    }
}

/// The commands nearest `wanted` on the boundary of every `active` constraint (the equality
/// constrained least squares `x = x0 - A^T mu`, `(A A^T) mu = A x0 - b`) and the multipliers
/// mu; no commands when A A^T is singular (then no multipliers either).
fn on_active_set(
    active: &[&Constraint],
    wanted: &[Vector2<f64>],
) -> (Option<Vec<Vector2<f64>>>, Vec<f64>) {
    let m = active.len();
    if m == 0 {
        return (Some(wanted.to_vec()), Vec::new());
    }
    // (A A^T)_kl: the overlap of two constraints' rows over the vehicles they share.
    let row = |c: &Constraint, v: usize| -> Vector2<f64> {
        if c.i == v {
            c.plane.a
        } else if c.j == Some(v) {
            -c.plane.a
        } else {
            Vector2::zeros()
        }
    };
    let gram = nalgebra::DMatrix::from_fn(m, m, |k, l| {
        let (p, q) = (active[k], active[l]);
        [Some(p.i), p.j]
            .into_iter()
            .flatten()
            .map(|v| row(p, v).dot(&row(q, v)))
            .sum::<f64>()
    });
    let excess = nalgebra::DVector::from_fn(m, |k, _| active[k].excess(wanted));
    let Some(mu) = gram
        .lu()
        .solve(&excess)
        .filter(|mu| mu.iter().all(|x| x.is_finite()))
    else {
        return (None, Vec::new());
    };
    let mut x = wanted.to_vec();
    for (c, &step) in active.iter().zip(mu.iter()) {
        c.apply(&mut x, step);
    }
    (Some(x), mu.iter().copied().collect())
}

/// Hildreth's dual coordinate ascent: moves `commands` towards the nearest admissible point
/// and returns the multipliers it reached.
fn hildreth(constraints: &[Constraint], commands: &mut [Vector2<f64>]) -> Vec<f64> {
    let mut lambda = vec![0.0; constraints.len()];
    for _ in 0..MAX_SWEEPS {
        // The sweep's largest move of the commands, m/s^2: the first admissible iterate is
        // not yet the nearest; the method has converged when a sweep barely moves them.
        let mut moved = 0.0f64;
        for (c, l) in constraints.iter().zip(&mut lambda) {
            let next = (*l + c.excess(commands) / c.norm_squared()).max(0.0);
            c.apply(commands, next - *l);
            moved = moved.max((next - *l).abs() * c.norm_squared().sqrt());
            *l = next;
        }
        if moved < 1e-10 && constraints.iter().all(|c| c.admits(commands)) {
            break;
        }
    }
    lambda
}

/// The barrier's constraints: every pair of steered vehicles within [`RANGE_M`] (found by
/// sorting on x, not by visiting every pair), and every steered vehicle against every
/// obstacle within it.
fn constraints(
    cfg: &BarrierConfig,
    positions_m: &[Vector2<f64>],
    velocities_mps: &[Vector2<f64>],
    obstacles: &[Obstacle],
) -> Vec<Constraint> {
    let a = cfg.max_accel_mps2;
    let mut order: Vec<usize> = (0..positions_m.len()).collect();
    order.sort_by(|&i, &j| {
        positions_m[i]
            .x
            .total_cmp(&positions_m[j].x)
            .then(i.cmp(&j))
    });
    let mut out = Vec::new();
    for (k, &i) in order.iter().enumerate() {
        for &j in &order[k + 1..] {
            if positions_m[j].x - positions_m[i].x > RANGE_M {
                break;
            }
            let (i, j) = (i.min(j), i.max(j));
            let dp = positions_m[i] - positions_m[j];
            if dp.norm() > RANGE_M {
                continue;
            }
            let dv = velocities_mps[i] - velocities_mps[j];
            let plane = pair_constraint(cfg, (dp, dv), (cfg.min_separation_m, 0.0), 2.0 * a);
            out.push(Constraint {
                i,
                j: Some(j),
                plane,
            });
        }
    }
    // The sweep's order is the sort's; the programme's solution does not depend on it, but
    // its last bits would: a fixed order keeps runs byte-identical.
    out.sort_by_key(|c| (c.i, c.j));
    for o in obstacles {
        let (p, v) = o.predicted(cfg.drag_rate_per_s);
        let ds = cfg.min_separation_m + cfg.uncertainty_growth_mps * o.age_s.max(0.0);
        let growth = cfg.uncertainty_growth_mps;
        for (i, (&pi, &vi)) in positions_m.iter().zip(velocities_mps).enumerate() {
            if (pi - p).norm() > RANGE_M + ds {
                continue;
            }
            // The obstacle brakes by drag alone: the steered vehicle takes it all.
            let plane = pair_constraint(cfg, (pi - p, vi - v), (ds, growth), a);
            out.push(Constraint { i, j: None, plane });
        }
    }
    out
}

#[cfg(test)]
mod tests;
