//! Reading a results directory into the [`Run`] the figures draw: `trajectory.csv` and
//! `formation.csv` as the typed rows of `shoal_core::record`, `summary.json` as the launcher's
//! one [`Summary`] type. Every error names the file (and the line, where there is one).

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;

use anyhow::{bail, Result};
use shoal_core::event::Event;
use shoal_core::record::{FormationRow, TrajectoryRow};

use shoal_records::summary::Summary;

/// One vehicle's time series from `trajectory.csv`, sorted by time.
#[derive(Debug, Default, PartialEq)]
pub(crate) struct VehicleSeries {
    pub(crate) id: u32,
    pub(crate) t_s: Vec<f64>,
    pub(crate) x_m: Vec<f64>,
    pub(crate) y_m: Vec<f64>,
    /// Yaw as logged (continuous, not wrapped), rad.
    pub(crate) psi_rad: Vec<f64>,
    pub(crate) u_mps: Vec<f64>,
    pub(crate) v_mps: Vec<f64>,
    pub(crate) r_radps: Vec<f64>,
    pub(crate) surge_force_n: Vec<f64>,
    pub(crate) yaw_moment_nm: Vec<f64>,
    pub(crate) psi_d_rad: Vec<f64>,
}

impl VehicleSeries {
    fn push(&mut self, row: &TrajectoryRow) {
        self.t_s.push(row.t_s);
        self.x_m.push(row.x_m);
        self.y_m.push(row.y_m);
        self.psi_rad.push(row.psi_rad);
        self.u_mps.push(row.u_mps);
        self.v_mps.push(row.v_mps);
        self.r_radps.push(row.r_radps);
        self.surge_force_n.push(row.surge_force_n);
        self.yaw_moment_nm.push(row.yaw_moment_nm);
        self.psi_d_rad.push(row.psi_d_rad);
    }

    /// Sorts the samples by time (stable: samples of equal time keep their file order).
    fn sort_by_time(&mut self) {
        let Some(order) = time_order(&self.t_s) else {
            return;
        };
        for col in [
            &mut self.t_s,
            &mut self.x_m,
            &mut self.y_m,
            &mut self.psi_rad,
            &mut self.u_mps,
            &mut self.v_mps,
            &mut self.r_radps,
            &mut self.surge_force_n,
            &mut self.yaw_moment_nm,
            &mut self.psi_d_rad,
        ] {
            permute(col, &order);
        }
    }

    /// Index of the sample nearest to time `t_s`.
    pub(crate) fn nearest(&self, t_s: f64) -> usize {
        nearest_index(&self.t_s, t_s)
    }
}

/// Formation-level time series from `formation.csv`, sorted by time.
#[derive(Debug, Default, PartialEq)]
pub(crate) struct FormationSeries {
    pub(crate) t_s: Vec<f64>,
    /// The formation centre q_c.
    pub(crate) center_x_m: Vec<f64>,
    pub(crate) center_y_m: Vec<f64>,
    /// The desired centre q_cd.
    pub(crate) desired_x_m: Vec<f64>,
    pub(crate) desired_y_m: Vec<f64>,
    pub(crate) shape_error_m: Vec<f64>,
    pub(crate) center_error_m: Vec<f64>,
}

impl FormationSeries {
    fn push(&mut self, row: &FormationRow) {
        self.t_s.push(row.t_s);
        self.center_x_m.push(row.center_m[0]);
        self.center_y_m.push(row.center_m[1]);
        self.desired_x_m.push(row.desired_center_m[0]);
        self.desired_y_m.push(row.desired_center_m[1]);
        self.shape_error_m.push(row.shape_error_m);
        self.center_error_m.push(row.center_error_m);
    }

    /// Sorts the rows by time (stable).
    fn sort_by_time(&mut self) {
        let Some(order) = time_order(&self.t_s) else {
            return;
        };
        for col in [
            &mut self.t_s,
            &mut self.center_x_m,
            &mut self.center_y_m,
            &mut self.desired_x_m,
            &mut self.desired_y_m,
            &mut self.shape_error_m,
            &mut self.center_error_m,
        ] {
            permute(col, &order);
        }
    }
}

/// The order that sorts `t_s` (stable), or None if it is sorted already (the usual case: the
/// launcher merges rows in time order, so sorting is only a fallback for files put together
/// by other means).
fn time_order(t_s: &[f64]) -> Option<Vec<usize>> {
    if !t_s.windows(2).any(|w| w[1] < w[0]) {
        return None;
    }
    let mut order: Vec<usize> = (0..t_s.len()).collect();
    order.sort_by(|&a, &b| t_s[a].total_cmp(&t_s[b]));
    Some(order)
}

fn permute(col: &mut Vec<f64>, order: &[usize]) {
    *col = order.iter().map(|&i| col[i]).collect();
}

/// Index of the entry of the sorted slice `ts` nearest to `t` (0 if empty).
pub(crate) fn nearest_index(ts: &[f64], t: f64) -> usize {
    let i = ts.partition_point(|&s| s < t);
    if i == 0 {
        0
    } else if i >= ts.len() {
        ts.len().saturating_sub(1)
    } else if (ts[i] - t).abs() < (t - ts[i - 1]).abs() {
        i
    } else {
        i - 1
    }
}

/// Everything the figures draw, read from a results directory.
#[derive(Debug)]
pub(crate) struct Run {
    pub(crate) scenario: String,
    /// In id order.
    pub(crate) vehicles: Vec<VehicleSeries>,
    pub(crate) formation: FormationSeries,
    /// The desired slots relative to the formation centre, m (None if the summary has none).
    pub(crate) slots_m: Option<Vec<[f64; 2]>>,
    /// Phi, N rows of N (the last the centroid).
    pub(crate) phi: Vec<Vec<f64>>,
    /// The desired Jacobi vectors rho_d, m.
    pub(crate) rho_d_m: Vec<[f64; 2]>,
    /// The Jacobi transform's name (None if the summary gives none).
    pub(crate) jacobi: Option<String>,
    /// |tau_x| limit, N (None if unlimited).
    pub(crate) max_surge_force_n: Option<f64>,
    /// |tau_psi| limit, N m (None if unlimited).
    pub(crate) max_yaw_moment_nm: Option<f64>,
    /// Fault and recovery events (with a finite time).
    pub(crate) events: Vec<Event>,
}

impl Run {
    /// Time span covered by the trajectory, s (never empty, so it can be an axis range).
    pub(crate) fn time_range_s(&self) -> Range<f64> {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for v in &self.vehicles {
            if let (Some(a), Some(b)) = (v.t_s.first(), v.t_s.last()) {
                lo = lo.min(*a);
                hi = hi.max(*b);
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            return 0.0..1.0;
        }
        if hi - lo < 1e-9 {
            hi = lo + 1.0;
        }
        lo..hi
    }

    /// The slot of vehicle `id` (ids count from 1), m.
    pub(crate) fn slot_of(&self, id: u32) -> Option<[f64; 2]> {
        let slots = self.slots_m.as_ref()?;
        let idx = usize::try_from(id).ok()?.checked_sub(1)?;
        slots.get(idx).copied()
    }
}

/// Reads `DIR/trajectory.csv`, `DIR/formation.csv` and `DIR/summary.json`.
pub(crate) fn load_run(dir: &Path) -> Result<Run> {
    let vehicles = read_trajectory(&dir.join("trajectory.csv"))?;
    let formation = read_formation(&dir.join("formation.csv"))?;
    let summary = Summary::read(&dir.join("summary.json"))?;
    Ok(run_of(vehicles, formation, summary))
}

/// The run of the series read and the summary: what the figures need of the summary, with
/// the absent made explicit (no slots, no transform name, no limit).
fn run_of(vehicles: Vec<VehicleSeries>, formation: FormationSeries, summary: Summary) -> Run {
    let spec = summary.formation;
    let limits = summary.limits;
    // A limit of 0, a negative or a non-finite one limits nothing a plot could show.
    let positive = |v: Option<f64>| v.filter(|l| l.is_finite() && *l > 0.0);
    Run {
        scenario: summary.scenario,
        vehicles,
        formation,
        slots_m: Some(spec.slots_m).filter(|s| !s.is_empty()),
        phi: spec.phi,
        rho_d_m: spec.rho_d_m,
        jacobi: Some(spec.jacobi).filter(|j| !j.is_empty()),
        max_surge_force_n: positive(limits.max_surge_force_n),
        max_yaw_moment_nm: positive(limits.max_yaw_moment_nm),
        events: summary
            .events
            .into_iter()
            .filter(|e| e.t_s.is_finite())
            .collect(),
    }
}

/// Reads `trajectory.csv` into one series per vehicle, in id order.
fn read_trajectory(path: &Path) -> Result<Vec<VehicleSeries>> {
    let mut by_id: BTreeMap<u32, VehicleSeries> = BTreeMap::new();
    for row in TrajectoryRow::read(path)? {
        let row = row?;
        by_id
            .entry(row.vehicle_id)
            .or_insert_with(|| VehicleSeries {
                id: row.vehicle_id,
                ..VehicleSeries::default()
            })
            .push(&row);
    }
    if by_id.is_empty() {
        bail!("{}: no data rows after the header", path.display());
    }
    let mut vehicles: Vec<VehicleSeries> = by_id.into_values().collect();
    for v in &mut vehicles {
        v.sort_by_time();
    }
    Ok(vehicles)
}

/// Reads `formation.csv`.
fn read_formation(path: &Path) -> Result<FormationSeries> {
    let mut f = FormationSeries::default();
    for row in FormationRow::read(path)? {
        f.push(&row?);
    }
    if f.t_s.is_empty() {
        bail!("{}: no data rows after the header", path.display());
    }
    f.sort_by_time();
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_run::{summary_json, TempDir};
    use shoal_core::event::{EventKind, Source};
    use shoal_core::record::{formation_header, TRAJECTORY_HEADER};
    use std::fs;

    #[test]
    fn nearest_index_picks_the_closer_neighbour_and_clamps_at_the_ends() {
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], 1.4), 1);
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], 9.0), 2);
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], 1.6), 2);
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], -3.0), 0);
        assert_eq!(nearest_index(&[], 1.0), 0);
    }

    /// A results directory written by hand: two vehicles (vehicle 2's rows out of time order,
    /// listed first), three formation rows out of order, and a summary with slots, a limit and
    /// one event.
    fn hand_written(dir: &Path) {
        let traj = format!(
            "{TRAJECTORY_HEADER}\
             0.1,2,1.1,2.1,0.5,1.0,0.0,0.1,10.0,1.0,0.6,0,0,0,0\n\
             0.0,2,1.0,2.0,0.4,0.9,0.0,0.1,11.0,2.0,0.5,0,0,1,0\n\
             0.0,1,-1.0,-2.0,0.0,1.0,0.1,0.0,12.0,3.0,0.1,0,0,0,1\n\
             0.1,1,-0.9,-2.0,0.0,1.0,0.1,0.0,13.0,4.0,0.1,0,0,0,0\n"
        );
        fs::write(dir.join("trajectory.csv"), traj).unwrap();
        let form = format!(
            "{}\
             0.2,0.1,0.0,0.2,0.0,0.5,0.5,1.0,0.1,2\n\
             0.0,0.0,0.0,0.0,0.0,2.0,2.0,3.0,0.0,2\n\
             0.1,0.05,0.0,0.1,0.0,1.0,1.0,2.0,0.05,2\n",
            formation_header(2)
        );
        fs::write(dir.join("formation.csv"), form).unwrap();
        let s = summary_json(
            "pair",
            vec![[-5.0, 0.0], [5.0, 0.0]],
            Some(150.0),
            Some(-1.0),
            vec![Event::new(
                EventKind::Rejoined {
                    incarnation: Some(1),
                },
                Source::Coordinator,
                0.1,
                0,
                Some(2),
            )],
        );
        fs::write(dir.join("summary.json"), s).unwrap();
    }

    #[test]
    fn a_hand_written_results_directory_loads_as_the_series_it_holds() {
        let tmp = TempDir::new("load");
        hand_written(&tmp.0);
        let run = load_run(&tmp.0).unwrap();
        assert_eq!(run.scenario, "pair");
        assert_eq!(
            run.vehicles.iter().map(|v| v.id).collect::<Vec<_>>(),
            [1, 2]
        );
        let v1 = &run.vehicles[0];
        assert_eq!(v1.t_s, [0.0, 0.1]);
        assert_eq!(v1.x_m, [-1.0, -0.9]);
        assert_eq!(v1.surge_force_n, [12.0, 13.0]);
        assert_eq!(v1.yaw_moment_nm, [3.0, 4.0]);
        // Vehicle 2's rows come back in time order, every column moved with its time.
        let v2 = &run.vehicles[1];
        assert_eq!(v2.t_s, [0.0, 0.1]);
        assert_eq!(v2.x_m, [1.0, 1.1]);
        assert_eq!(v2.y_m, [2.0, 2.1]);
        assert_eq!(v2.psi_rad, [0.4, 0.5]);
        assert_eq!(v2.u_mps, [0.9, 1.0]);
        assert_eq!(v2.surge_force_n, [11.0, 10.0]);
        assert_eq!(v2.psi_d_rad, [0.5, 0.6]);
        let f = &run.formation;
        assert_eq!(f.t_s, [0.0, 0.1, 0.2]);
        assert_eq!(f.center_x_m, [0.0, 0.05, 0.1]);
        assert_eq!(f.desired_x_m, [0.0, 0.1, 0.2]);
        assert_eq!(f.shape_error_m, [3.0, 2.0, 1.0]);
        assert_eq!(f.center_error_m, [0.0, 0.05, 0.1]);
        assert_eq!(run.slots_m, Some(vec![[-5.0, 0.0], [5.0, 0.0]]));
        assert_eq!(run.slot_of(2), Some([5.0, 0.0]));
        assert_eq!(run.slot_of(0), None);
        assert_eq!(run.slot_of(3), None);
        assert_eq!(run.jacobi.as_deref(), Some("paper2"));
        // A negative limit limits nothing.
        assert_eq!(
            (run.max_surge_force_n, run.max_yaw_moment_nm),
            (Some(150.0), None)
        );
        assert_eq!(run.events.len(), 1);
        assert_eq!(run.events[0].kind_name(), "rejoined");
        assert_eq!(run.events[0].vehicle_id, Some(2));
        assert_eq!(run.time_range_s(), 0.0..0.1);
    }

    #[test]
    fn a_missing_or_invalid_summary_is_an_error_naming_it() {
        let tmp = TempDir::new("badsummary");
        hand_written(&tmp.0);
        let path = tmp.0.join("summary.json");
        let good = fs::read_to_string(&path).unwrap();
        let err_of = |tmp: &TempDir| format!("{:#}", load_run(&tmp.0).unwrap_err());

        fs::remove_file(&path).unwrap();
        let err = err_of(&tmp);
        assert!(err.contains("summary.json"), "{err}");

        fs::write(&path, "{}").unwrap();
        let err = err_of(&tmp);
        assert!(
            err.contains("summary.json") && err.contains("missing field"),
            "{err}"
        );

        // A summary of another shape: `formation` is not a formation.
        let other = good.replacen(r#""formation": {"#, r#""formation": 3, "was": {"#, 1);
        fs::write(&path, other).unwrap();
        let err = err_of(&tmp);
        assert!(err.contains("summary.json"), "{err}");

        fs::write(&path, &good).unwrap();
        assert!(load_run(&tmp.0).is_ok());
    }

    #[test]
    fn empty_or_foreign_csv_files_are_errors_naming_them() {
        let tmp = TempDir::new("badcsv");
        hand_written(&tmp.0);
        let traj = tmp.0.join("trajectory.csv");
        fs::write(&traj, TRAJECTORY_HEADER).unwrap();
        let err = format!("{:#}", load_run(&tmp.0).unwrap_err());
        assert!(
            err.contains("trajectory.csv") && err.contains("no data rows"),
            "{err}"
        );

        // A vehicle id that is not one.
        fs::write(
            &traj,
            format!("{TRAJECTORY_HEADER}0,-1,0,0,0,0,0,0,0,0,0,0,0,0,0\n"),
        )
        .unwrap();
        let err = format!("{:#}", load_run(&tmp.0).unwrap_err());
        assert!(err.contains("trajectory.csv: line 2"), "{err}");

        hand_written(&tmp.0);
        let form = tmp.0.join("formation.csv");
        fs::write(&form, "t,x\n1,2\n").unwrap();
        let err = format!("{:#}", load_run(&tmp.0).unwrap_err());
        assert!(err.contains("formation.csv: line 1"), "{err}");
        fs::write(&form, formation_header(2)).unwrap();
        let err = format!("{:#}", load_run(&tmp.0).unwrap_err());
        assert!(
            err.contains("formation.csv") && err.contains("no data rows"),
            "{err}"
        );
    }
}
