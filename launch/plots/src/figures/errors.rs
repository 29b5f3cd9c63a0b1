//! The errors figure: the formation's shape error (sum of |rho_k - rho_kd|) and centre error
//! (|q_c - q_cd|) against time on a log scale, with a dashed line at each event's time.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use shoal_core::event::Event;

use crate::load::Run;
use crate::primitives::{
    chart_builder, decimate_minmax, draw_curve, draw_legend, fmt_num, fmt_tick, frame, log_range,
    mesh, Curve, Extent, Glyph, LegendItem, PlotResult, LOG_FLOOR, MAX_POINTS,
};
use crate::style::{event_style, PALETTE};

/// `v` with every value that a log axis cannot show (non-finite, or at or below
/// [`LOG_FLOOR`]) replaced by the floor, and whether any was.
fn clamp_to_log_floor(v: &[f64]) -> (Vec<f64>, bool) {
    let mut clamped = false;
    let out = v
        .iter()
        .map(|&x| {
            if x.is_finite() && x > LOG_FLOOR {
                x
            } else {
                clamped = true;
                LOG_FLOOR
            }
        })
        .collect();
    (out, clamped)
}

pub(super) fn draw_errors<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> Result<()> {
    let f = &run.formation;
    let (shape_m, shape_clamped) = clamp_to_log_floor(&f.shape_error_m);
    let (center_m, center_clamped) = clamp_to_log_floor(&f.center_error_m);
    let mut ext = Extent::new();
    ext.add_all(&shape_m);
    ext.add_all(&center_m);
    let y_range = log_range(ext);
    let mut te = Extent::new();
    te.add_all(&f.t_s);
    // The formation's own time span, or the trajectory's if it has next to none.
    let t_range_s = if te.is_empty() || te.hi - te.lo < 1e-9 {
        run.time_range_s()
    } else {
        te.lo..te.hi
    };
    let title = format!("{}: formation shape and centre errors", run.scenario);
    let (main, side) = frame(root, &title)?;
    let mut chart = chart_builder(&main)
        .build_cartesian_2d(t_range_s.clone(), y_range.clone().log_scale())
        .plot("building chart")?;
    let ts = t_range_s.end - t_range_s.start;
    mesh(&mut chart, "time t [s]", "error [m] (log scale)")
        .x_label_formatter(&|v| fmt_tick(*v, ts))
        .y_label_formatter(&|v| fmt_num(*v))
        .draw()
        .plot("drawing axes")?;
    let pa = chart.plotting_area();
    let mut legend = Vec::new();
    // Event lines go first so the error curves are drawn over them. The legend names each
    // kind drawn once, in order of first appearance.
    let mut kinds_seen: Vec<&Event> = Vec::new();
    for e in &run.events {
        if e.t_s < t_range_s.start || e.t_s > t_range_s.end {
            continue;
        }
        let style = event_style(e);
        let line = vec![(e.t_s, y_range.start), (e.t_s, y_range.end)];
        draw_curve(pa, &Curve::dashed(line, style.color, 2))?;
        if !kinds_seen.iter().any(|s| s.kind_name() == e.kind_name()) {
            kinds_seen.push(e);
        }
    }
    let shape_c = PALETTE[0];
    let center_c = PALETTE[1];
    draw_curve(
        pa,
        &Curve::solid(decimate_minmax(&f.t_s, &shape_m, MAX_POINTS), shape_c, 2),
    )?;
    draw_curve(
        pa,
        &Curve::solid(decimate_minmax(&f.t_s, &center_m, MAX_POINTS), center_c, 2),
    )?;
    legend.push(LegendItem::line(
        "shape error\nΣ_k |ρ_k − ρ_kd|",
        shape_c,
        2,
        false,
    ));
    legend.push(LegendItem::line(
        "centre error\n|q_c − q_cd|",
        center_c,
        2,
        false,
    ));
    for e in kinds_seen {
        let style = event_style(e);
        legend.push(LegendItem::line(style.label, style.color, 2, true));
    }
    if shape_clamped || center_clamped {
        legend.push(LegendItem::new(
            format!("values ≤ 0 are drawn\nat {}", fmt_num(LOG_FLOOR)),
            Glyph::Blank,
        ));
    }
    draw_legend(&side, &legend)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_a_log_axis_cannot_show_go_to_the_floor_and_are_reported() {
        let (v, clamped) = clamp_to_log_floor(&[1.0, 0.0, -2.0, f64::NAN, 1e-20, 3e-3]);
        assert_eq!(v, [1.0, LOG_FLOOR, LOG_FLOOR, LOG_FLOOR, LOG_FLOOR, 3e-3]);
        assert!(clamped);
        assert_eq!(clamp_to_log_floor(&[2.0, 1e-3]), (vec![2.0, 1e-3], false));
    }
}
