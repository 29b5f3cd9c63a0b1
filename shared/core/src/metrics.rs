//! The figures of a run computed as it goes, without a row written: what a sweep keeps of
//! each of its runs ([`RunMetrics`], a [`crate::sim::SimObserver`]).
//!
//! The formation figures are of the true positions (the rows' physics), not of what the
//! coordinator saw: over an imperfect link or with navigation errors the two differ, and
//! `formation.csv` holds the coordinator's view. With exact information they are the same
//! numbers.

use crate::formation::FormationStep;
use crate::record::TrajectoryRecord;
use crate::safety::{Proximity, SafetySummary};
use crate::scenario::Scenario;
use nalgebra::Vector2;
use serde::Serialize;

/// The figures of one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RunFigures {
    /// Shape error at the end, m.
    pub final_shape_error_m: f64,
    /// Largest shape error over the second half of the run, m.
    pub worst_shape_error_m: f64,
    /// Center error at the end, m.
    pub final_center_error_m: f64,
    /// Largest center error over the second half of the run, m.
    pub worst_center_error_m: f64,
    /// The first time after which the shape error stays below 1 % of its initial value, s
    /// (`None`: never).
    pub shape_error_1pct_time_s: Option<f64>,
    /// Safety figures.
    pub safety: SafetySummary,
}

/// Collects a run's figures step by step.
#[derive(Debug, Clone)]
pub struct RunMetrics {
    half_s: f64,
    initial_shape_m: Option<f64>,
    last: (f64, f64),
    worst: (f64, f64),
    /// The first control step after the last one whose shape error was at or above 1 % of
    /// the initial value (`None` while the last one is).
    settled_s: Option<f64>,
    proximity: Proximity,
    positions: Vec<(u32, Vector2<f64>)>,
    velocities: Vec<Vector2<f64>>,
    t_s: f64,
    /// The controller whose errors are measured (the scenario's), and the control tick being
    /// observed.
    formation: crate::formation::FormationController,
    control_t_s: Option<f64>,
}

impl RunMetrics {
    /// For a run of `sc`.
    pub fn new(sc: &Scenario) -> Self {
        Self {
            half_s: sc.duration_s / 2.0,
            initial_shape_m: None,
            last: (f64::NAN, f64::NAN),
            worst: (0.0, 0.0),
            settled_s: None,
            proximity: Proximity::new(sc.config.safety_radius_m),
            positions: Vec::with_capacity(sc.n()),
            velocities: Vec::with_capacity(sc.n()),
            t_s: 0.0,
            formation: sc.formation.clone(),
            control_t_s: None,
        }
    }

    /// The figures (after the run, or as far as it went).
    pub fn figures(&self) -> RunFigures {
        RunFigures {
            final_shape_error_m: self.last.0,
            worst_shape_error_m: self.worst.0,
            final_center_error_m: self.last.1,
            worst_center_error_m: self.worst.1,
            shape_error_1pct_time_s: self.settled_s,
            safety: self.proximity.summary(),
        }
    }
}

impl crate::sim::SimObserver for RunMetrics {
    fn control(&mut self, _k: u64, t_s: f64, _step: &FormationStep) -> std::io::Result<()> {
        self.control_t_s = Some(t_s);
        Ok(())
    }

    fn row(&mut self, _k: u64, row: &TrajectoryRecord) -> std::io::Result<()> {
        self.t_s = row.t_s;
        self.positions
            .push((row.vehicle_id, Vector2::new(row.state[0], row.state[1])));
        if self.control_t_s.is_some() {
            self.velocities
                .push(row.vehicle_state().world_velocity_mps());
        }
        Ok(())
    }

    fn end_of_step(&mut self, _k: u64) -> std::io::Result<()> {
        let control = self.control_t_s.take().is_some();
        let positions = std::mem::take(&mut self.positions);
        let velocities = std::mem::take(&mut self.velocities);
        self.observe(self.t_s, control, &positions, &velocities);
        self.positions = positions;
        self.velocities = velocities;
        self.positions.clear();
        self.velocities.clear();
        Ok(())
    }
}

impl RunMetrics {
    /// One step at `t_s` of the whole fleet: (id, true position) per vehicle in id order and,
    /// at a control step (`control`), the true world velocities (else ignored).
    pub fn observe(
        &mut self,
        t_s: f64,
        control: bool,
        positions: &[(u32, Vector2<f64>)],
        velocities: &[Vector2<f64>],
    ) {
        self.proximity.observe(t_s, positions);
        if control && positions.len() == self.formation.jacobi.n() {
            let p: Vec<Vector2<f64>> = positions.iter().map(|(_, p)| *p).collect();
            let truth = self.formation.step(t_s, &p, velocities);
            self.note(t_s, truth.shape_error_m, truth.center_error_m);
        }
    }

    fn note(&mut self, t_s: f64, shape: f64, center: f64) {
        let initial = *self.initial_shape_m.get_or_insert(shape);
        // The settling time as `summary.json` defines it.
        if shape.is_nan() || (shape >= 0.01 * initial && shape > 0.0) {
            self.settled_s = None;
        } else if self.settled_s.is_none() {
            self.settled_s = Some(t_s);
        }
        self.last = (shape, center);
        if t_s >= self.half_s {
            self.worst = (self.worst.0.max(shape), self.worst.1.max(center));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figures_kept_without_rows_are_the_figures_of_the_rows() {
        // The triangle's in-process rows, and the metrics of the same run without them.
        struct Keep(String, String);
        impl crate::sim::RowSink for Keep {
            fn trajectory(&mut self, t: &str) -> std::io::Result<()> {
                self.0.push_str(t);
                Ok(())
            }
            fn formation(&mut self, t: &str) -> std::io::Result<()> {
                self.1.push_str(t);
                Ok(())
            }
        }
        let sc = Scenario::triangle_cut(3000, 1).unwrap();
        let mut rows = Keep(String::new(), String::new());
        crate::sim::run_in_process(
            &sc,
            &mut [Box::new(crate::law::paper::PaperLaw::default())
                as Box<dyn crate::law::FormationLaw>],
            &mut rows,
            &mut |_, _| {},
        )
        .unwrap();
        let mut m = RunMetrics::new(&sc);
        crate::sim::simulate(
            &sc,
            &mut crate::law::Laws::builtin().build_all(&sc).unwrap(),
            &mut m,
        )
        .unwrap();
        let f = m.figures();
        let formation: Vec<Vec<f64>> = rows
            .1
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
            .collect();
        let (shape_col, center_col) = (5 + 2 * 2, 5 + 2 * 2 + 1);
        let last = formation.last().unwrap();
        assert_eq!(f.final_shape_error_m, last[shape_col]);
        assert_eq!(f.final_center_error_m, last[center_col]);
        let worst = formation
            .iter()
            .filter(|r| r[0] >= 15.0)
            .map(|r| r[shape_col])
            .fold(0.0, f64::max);
        assert_eq!(f.worst_shape_error_m, worst);
        let initial = formation[0][shape_col];
        let last_above = formation
            .iter()
            .rposition(|r| r[shape_col] >= 0.01 * initial)
            .unwrap();
        assert_eq!(
            f.shape_error_1pct_time_s,
            Some(formation[last_above + 1][0])
        );
        // The closest approach, from the trajectory rows (three per step, in id order).
        let xy: Vec<(f64, f64)> = rows
            .0
            .lines()
            .skip(1)
            .map(|l| {
                let c: Vec<f64> = l.split(',').take(4).map(|x| x.parse().unwrap()).collect();
                (c[2], c[3])
            })
            .collect();
        let closest = xy
            .chunks(3)
            .flat_map(|s| {
                let d = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).hypot(a.1 - b.1);
                [d(s[0], s[1]), d(s[0], s[2]), d(s[1], s[2])]
            })
            .fold(f64::INFINITY, f64::min);
        let d = f.safety.min_distance_m.unwrap();
        assert!((d - closest).abs() < 1e-12, "{d} vs {closest}");
    }
}
