//! The figures of vehicle signals against time, two stacked panels each: surge and sway
//! velocities (paper Fig. 3), yaw against desired yaw and yaw rate (Fig. 4), and the control
//! inputs with the actuator limits.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use shoal_core::orientation::wrap_angle_rad;

use super::vehicle_legend;
use crate::load::{Run, VehicleSeries};
use crate::primitives::{
    decimate_minmax, draw_time_panels, fmt_num, Curve, LegendItem, Panel, MAX_POINTS,
};
use crate::style::{vehicle_color, LIMIT_RED};

/// One decimated curve per vehicle of the signal `get`, in the vehicle's colour.
fn per_vehicle(run: &Run, get: fn(&VehicleSeries) -> &[f64]) -> Vec<Curve> {
    run.vehicles
        .iter()
        .enumerate()
        .map(|(k, v)| {
            Curve::solid(
                decimate_minmax(&v.t_s, get(v), MAX_POINTS),
                vehicle_color(k),
                2,
            )
        })
        .collect()
}

pub(super) fn draw_velocities<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> Result<()> {
    let panels = [
        Panel {
            y_desc: "surge u [m/s]".into(),
            curves: per_vehicle(run, |v| &v.u_mps),
            hlines: Vec::new(),
        },
        Panel {
            y_desc: "sway v [m/s]".into(),
            curves: per_vehicle(run, |v| &v.v_mps),
            hlines: Vec::new(),
        },
    ];
    let title = format!("{}: surge and sway velocities", run.scenario);
    draw_time_panels(
        root,
        &title,
        run.time_range_s(),
        &panels,
        &vehicle_legend(run),
    )
}

/// psi_d moved onto the branch of psi (psi + the wrapped difference): the log's yaw is
/// continuous and may have turned past pi while psi_d is an atan2 in (-pi, pi], and a 2 pi
/// jump between them is not a heading error.
fn psi_d_on_branch_of_psi(psi_rad: &[f64], psi_d_rad: &[f64]) -> Vec<f64> {
    psi_rad
        .iter()
        .zip(psi_d_rad)
        .map(|(p, d)| p + wrap_angle_rad(d - p))
        .collect()
}

pub(super) fn draw_heading<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> Result<()> {
    let mut yaw = Vec::new();
    let mut rate = Vec::new();
    for (k, v) in run.vehicles.iter().enumerate() {
        let color = vehicle_color(k);
        let psi_d = psi_d_on_branch_of_psi(&v.psi_rad, &v.psi_d_rad);
        yaw.push(Curve::solid(
            decimate_minmax(&v.t_s, &v.psi_rad, MAX_POINTS),
            color,
            2,
        ));
        yaw.push(Curve::dashed(
            decimate_minmax(&v.t_s, &psi_d, MAX_POINTS),
            color,
            2,
        ));
        rate.push(Curve::solid(
            decimate_minmax(&v.t_s, &v.r_radps, MAX_POINTS),
            color,
            2,
        ));
    }
    let panels = [
        Panel {
            y_desc: "yaw ψ, desired ψ_d [rad]".into(),
            curves: yaw,
            hlines: Vec::new(),
        },
        Panel {
            y_desc: "yaw rate r [rad/s]".into(),
            curves: rate,
            hlines: Vec::new(),
        },
    ];
    let mut legend = vehicle_legend(run);
    legend.push(LegendItem::line("ψ (actual)", BLACK, 2, false));
    legend.push(LegendItem::line("ψ_d (desired)", BLACK, 2, true));
    let title = format!("{}: yaw angle and yaw rate", run.scenario);
    draw_time_panels(root, &title, run.time_range_s(), &panels, &legend)
}

/// Largest |value| of the finite values of `get` over all vehicles (0 if none).
fn peak_abs(run: &Run, get: fn(&VehicleSeries) -> &[f64]) -> f64 {
    run.vehicles
        .iter()
        .flat_map(|v| get(v).iter())
        .filter(|x| x.is_finite())
        .fold(0.0, |peak: f64, x| peak.max(x.abs()))
}

/// The reference lines of an actuator limit `limit` (±limit) for a signal of peak |value|
/// `peak`, and its legend entry. A limit far above the data would squash the curves to a flat
/// line, so it is then only mentioned.
fn limit_lines(
    limit: Option<f64>,
    peak: f64,
    what: &str,
    unit: &str,
) -> (Vec<f64>, Option<LegendItem>) {
    match limit {
        Some(l) if l <= 3.0 * peak || peak == 0.0 => (
            vec![l, -l],
            Some(LegendItem::line(
                format!("{what} limit ±{} {unit}", fmt_num(l)),
                LIMIT_RED,
                2,
                true,
            )),
        ),
        Some(l) => (
            Vec::new(),
            Some(LegendItem::line(
                format!("{what} limit ±{} {unit}\n(off scale)", fmt_num(l)),
                LIMIT_RED,
                2,
                true,
            )),
        ),
        None => (Vec::new(), None),
    }
}

pub(super) fn draw_inputs<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> Result<()> {
    let surge_peak_n = peak_abs(run, |v| &v.surge_force_n);
    let yaw_peak_nm = peak_abs(run, |v| &v.yaw_moment_nm);
    let (surge_h, surge_entry) = limit_lines(run.max_surge_force_n, surge_peak_n, "τ_x", "N");
    let (yaw_h, yaw_entry) = limit_lines(run.max_yaw_moment_nm, yaw_peak_nm, "τ_ψ", "N·m");
    let mut legend = vehicle_legend(run);
    legend.extend(surge_entry);
    legend.extend(yaw_entry);
    let panels = [
        Panel {
            y_desc: "surge force τ_x [N]".into(),
            curves: per_vehicle(run, |v| &v.surge_force_n),
            hlines: surge_h,
        },
        Panel {
            y_desc: "yaw moment τ_ψ [N·m]".into(),
            curves: per_vehicle(run, |v| &v.yaw_moment_nm),
            hlines: yaw_h,
        },
    ];
    let title = format!("{}: control inputs", run.scenario);
    draw_time_panels(root, &title, run.time_range_s(), &panels, &legend)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{PI, TAU};

    #[test]
    fn the_desired_yaw_is_drawn_on_the_branch_of_the_actual_yaw() {
        // The wrap the plots use: (-pi, pi], pi itself kept.
        assert!((wrap_angle_rad(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle_rad(-PI) - PI).abs() < 1e-12);
        // A vehicle that turned one and a half times: psi_d comes back near psi, not 2 pi off.
        let psi = [0.1, 3.0 * PI, TAU + 0.2];
        let psi_d = [0.2, -PI + 0.05, 0.1];
        let on = psi_d_on_branch_of_psi(&psi, &psi_d);
        assert!((on[0] - 0.2).abs() < 1e-12);
        assert!((on[1] - (3.0 * PI + 0.05)).abs() < 1e-12, "{}", on[1]);
        assert!((on[2] - (TAU + 0.1)).abs() < 1e-12, "{}", on[2]);
    }

    #[test]
    fn a_limit_is_drawn_unless_far_above_the_data() {
        let (lines, entry) = limit_lines(Some(150.0), 100.0, "τ_x", "N");
        assert_eq!(lines, [150.0, -150.0]);
        assert_eq!(entry.map(|e| e.label).as_deref(), Some("τ_x limit ±150 N"));
        let (lines, entry) = limit_lines(Some(400.0), 100.0, "τ_x", "N");
        assert!(lines.is_empty());
        assert!(entry.is_some_and(|e| e.label.ends_with("(off scale)")));
        // No data (all zero): the limit is the only scale there is.
        assert_eq!(limit_lines(Some(400.0), 0.0, "τ_x", "N").0, [400.0, -400.0]);
        let (lines, entry) = limit_lines(None, 100.0, "τ_x", "N");
        assert!(lines.is_empty() && entry.is_none());
    }
}
