//! The safety filter's tests: pairs and obstacles kept apart on the particle model whatever the
//! law asks, commands left alone where nothing is near, and the two-variable programme against
//! sampling.

use super::*;
use proptest::prelude::*;

const CFG: BarrierConfig = BarrierConfig {
    min_separation_m: 1.5,
    max_accel_mps2: 0.5,
    gain: 1.0,
    uncertainty_growth_mps: 0.1,
    drag_rate_per_s: -0.5,
};

/// Flies the particles of eq. (30) for `steps` of 0.01 s, each step asking `wanted(i, p, v)`
/// and applying what the filter lets through; the closest approach of any pair, and of any
/// vehicle to the (coasting) obstacles less their grown separation.
fn fly(
    mut p: Vec<Vector2<f64>>,
    mut v: Vec<Vector2<f64>>,
    obstacles: &[Obstacle],
    steps: usize,
    wanted: impl Fn(usize, Vector2<f64>, Vector2<f64>) -> Vector2<f64>,
) -> (f64, f64) {
    let dt = 0.01;
    let mut closest_pair = f64::INFINITY;
    let mut closest_obstacle = f64::INFINITY;
    let mut obstacles = obstacles.to_vec();
    for _ in 0..steps {
        let mut u: Vec<Vector2<f64>> = (0..p.len()).map(|i| wanted(i, p[i], v[i])).collect();
        filter(&CFG, &p, &v, &obstacles, &mut u);
        for i in 0..p.len() {
            let a = u[i] + CFG.drag_rate_per_s * v[i];
            p[i] += v[i] * dt + a * (dt * dt / 2.0);
            v[i] += a * dt;
        }
        for o in &mut obstacles {
            o.age_s += dt;
        }
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                closest_pair = closest_pair.min((p[i] - p[j]).norm());
            }
            for o in &obstacles {
                let (q, _) = o.predicted(CFG.drag_rate_per_s);
                let grown = CFG.uncertainty_growth_mps * o.age_s;
                closest_obstacle = closest_obstacle.min((p[i] - q).norm() - grown);
            }
        }
    }
    (closest_pair, closest_obstacle)
}

#[test]
fn two_vehicles_sent_head_on_stop_short_of_the_separation() {
    let p = vec![Vector2::new(-10.0, 0.0), Vector2::new(10.0, 0.0)];
    let v = vec![Vector2::new(1.0, 0.0), Vector2::new(-1.0, 0.0)];
    // The law drives each at the other's position.
    let target = [Vector2::new(10.0, 0.0), Vector2::new(-10.0, 0.0)];
    let (pair, _) = fly(p, v, &[], 6000, |i, p, v| 0.3 * (target[i] - p) - 0.5 * v);
    assert!(pair >= CFG.min_separation_m - 0.01, "closest {pair} m");
    assert!(pair < 3.0, "they do get close: {pair} m");
}

#[test]
fn a_vehicle_driven_at_a_lost_one_keeps_off_it_and_its_growing_uncertainty() {
    let lost = Obstacle {
        position_m: Vector2::new(5.0, 0.2),
        velocity_mps: Vector2::new(0.3, 0.0),
        age_s: 0.0,
    };
    let (_, off) = fly(
        vec![Vector2::zeros()],
        vec![Vector2::new(1.0, 0.0)],
        &[lost],
        3000,
        |_, p, v| 0.3 * (Vector2::new(8.0, 0.0) - p) - 0.5 * v,
    );
    assert!(
        off >= CFG.min_separation_m - 0.01,
        "{off} m from the lost vehicle's disc"
    );
}

#[test]
fn commands_far_from_any_other_vehicle_pass_bit_for_bit() {
    let p = [Vector2::new(0.0, 0.0), Vector2::new(30.0, 0.0)];
    let v = [Vector2::new(1.5, 0.0), Vector2::new(-1.5, 0.0)];
    let mut u = [Vector2::new(0.123456789, -0.2), Vector2::new(-0.3, 0.7)];
    let before = u;
    let done = filter(&CFG, &p, &v, &[], &mut u);
    assert_eq!(u, before);
    assert_eq!(done, Filtered::default());
}

proptest! {
    #[test]
    fn random_fleets_driven_together_never_come_closer_than_the_separation(
        seed in prop::collection::vec((-15.0..15.0f64, -15.0..15.0f64, -0.5..0.5f64, -0.5..0.5f64), 3..6),
    ) {
        // Starts that are safe (apart by 3 m, slow), every vehicle driven at the origin.
        let p: Vec<Vector2<f64>> = seed.iter().map(|s| Vector2::new(s.0, s.1)).collect();
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                prop_assume!((p[i] - p[j]).norm() > 3.0);
            }
        }
        let v: Vec<Vector2<f64>> = seed.iter().map(|s| Vector2::new(s.2, s.3)).collect();
        let (pair, _) = fly(p, v, &[], 3000, |_, p, v| -0.25 * p - 0.5 * v);
        // (The discrete step may cross the continuous barrier by its rounding: 1 cm.)
        prop_assert!(pair >= CFG.min_separation_m - 0.01, "closest {}", pair);
    }

    #[test]
    fn one_vehicles_projection_is_the_exact_optimum_of_its_two_variable_programme(
        u0 in (-3.0..3.0f64, -3.0..3.0f64),
        planes in prop::collection::vec((-1.0..1.0f64, -1.0..1.0f64, -1.0..2.0f64), 1..5),
        samples in prop::collection::vec((-6.0..6.0f64, -6.0..6.0f64), 400),
    ) {
        let u0 = Vector2::new(u0.0, u0.1);
        let planes: Vec<HalfPlane> = planes
            .iter()
            .filter(|p| p.0.hypot(p.1) > 0.1)
            .map(|p| HalfPlane { a: Vector2::new(p.0, p.1), b: p.2 })
            .collect();
        let admits = |u: Vector2<f64>, slack: f64| planes.iter().all(|p| p.a.dot(&u) <= p.b + slack);
        // Feasible sets only (sampling finds a point of them): the claim is about those.
        prop_assume!(samples.iter().any(|s| admits(Vector2::new(s.0, s.1), 0.0)));
        let constraints: Vec<Constraint> =
            planes.iter().map(|&plane| Constraint { i: 0, j: None, plane }).collect();
        let mut u = [u0];
        project(&constraints, &mut u);
        prop_assert!(admits(u[0], 1e-7), "{:?} violates one of {planes:?}", u[0]);
        let exact = nearest_by_enumeration(u0, &planes);
        prop_assert!((u[0] - exact).norm() < 1e-6, "{:?} against the exact {exact:?}", u[0]);
    }
}

/// The independent reference: the optimum of a two-variable programme is `u0`, its projection
/// on one boundary line, or the meeting point of two; the nearest admissible candidate.
fn nearest_by_enumeration(u0: Vector2<f64>, planes: &[HalfPlane]) -> Vector2<f64> {
    let admits = |u: Vector2<f64>| planes.iter().all(|p| p.a.dot(&u) <= p.b + 1e-9);
    let mut candidates = vec![u0];
    for p in planes {
        candidates.push(u0 - p.a * ((p.a.dot(&u0) - p.b) / p.a.norm_squared()));
    }
    for (k, p) in planes.iter().enumerate() {
        for q in &planes[k + 1..] {
            let det = p.a.x * q.a.y - p.a.y * q.a.x;
            if det.abs() > 1e-9 {
                candidates.push(Vector2::new(
                    (p.b * q.a.y - q.b * p.a.y) / det,
                    (p.a.x * q.b - q.a.x * p.b) / det,
                ));
            }
        }
    }
    candidates
        .into_iter()
        .filter(|&c| admits(c))
        .min_by(|a, b| (a - u0).norm().total_cmp(&(b - u0).norm()))
        .expect("a feasible programme has an admissible candidate")
}
