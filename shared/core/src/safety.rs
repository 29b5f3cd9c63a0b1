//! Safety metrics of a run: the minimum pairwise distance between vehicles and the number of
//! collisions (two vehicles closer than two safety radii), computed step by step from the
//! positions, as a run goes or from its `trajectory.csv`.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// What a run's safety figures are (in `summary.json`, flattened).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SafetySummary {
    /// The scenario's vehicle radius, m.
    pub safety_radius_m: f64,
    /// Smallest distance between two vehicles at one step over the run, m (`null` for a single
    /// vehicle).
    pub min_distance_m: Option<f64>,
    /// When it happened, s.
    pub min_distance_t_s: Option<f64>,
    /// Between which two vehicles.
    pub min_distance_ids: Option<[u32; 2]>,
    /// Collisions: the times a pair came closer than two radii (a pair in contact for many
    /// steps is one collision; a pair that starts in contact counts once).
    pub collisions: u64,
}

/// The running computation.
#[derive(Debug, Clone, PartialEq)]
pub struct Proximity {
    radius_m: f64,
    best: Option<(f64, f64, [u32; 2])>,
    collisions: u64,
    /// Pairs (lower id, higher id) in contact at the last step they were both seen.
    in_contact: std::collections::BTreeSet<(u32, u32)>,
}

impl Proximity {
    /// For vehicles of radius `radius_m`.
    pub fn new(radius_m: f64) -> Self {
        Self {
            radius_m,
            best: None,
            collisions: 0,
            in_contact: Default::default(),
        }
    }

    /// The positions `(id, p)` of every vehicle present at the step at `t_s`.
    pub fn observe(&mut self, t_s: f64, positions: &[(u32, Vector2<f64>)]) {
        let contact = 2.0 * self.radius_m;
        for (a, &(ia, pa)) in positions.iter().enumerate() {
            for &(ib, pb) in &positions[a + 1..] {
                let d = (pa - pb).norm();
                let pair = [ia.min(ib), ia.max(ib)];
                if self.best.is_none_or(|(m, _, _)| d < m) {
                    self.best = Some((d, t_s, pair));
                }
                let key = (pair[0], pair[1]);
                if d < contact {
                    if self.in_contact.insert(key) {
                        self.collisions += 1;
                    }
                } else {
                    self.in_contact.remove(&key);
                }
            }
        }
    }

    /// The figures so far.
    pub fn summary(&self) -> SafetySummary {
        SafetySummary {
            safety_radius_m: self.radius_m,
            min_distance_m: self.best.map(|b| b.0),
            min_distance_t_s: self.best.map(|b| b.1),
            min_distance_ids: self.best.map(|b| b.2),
            collisions: self.collisions,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_passes_through_contact_are_two_collisions_and_the_closest_approach_is_found() {
        let mut p = Proximity::new(0.5);
        // Vehicle 2 passes vehicle 1 twice, closest at t = 3 (0.2 m).
        let gaps = [5.0, 2.0, 0.9, 0.2, 0.8, 3.0, 0.5, 4.0];
        for (k, gap) in gaps.iter().enumerate() {
            p.observe(
                k as f64,
                &[
                    (1, Vector2::zeros()),
                    (2, Vector2::new(*gap, 0.0)),
                    (3, Vector2::new(0.0, 50.0)),
                ],
            );
        }
        let s = p.summary();
        assert_eq!(s.collisions, 2);
        assert_eq!(s.min_distance_m, Some(0.2));
        assert_eq!(s.min_distance_t_s, Some(3.0));
        assert_eq!(s.min_distance_ids, Some([1, 2]));
        let lone = Proximity::new(0.5);
        assert_eq!(lone.summary().min_distance_m, None);
    }
}
