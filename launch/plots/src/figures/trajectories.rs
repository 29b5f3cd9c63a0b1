//! The trajectories figure (paper Fig. 2 / Fig. 6): the vehicles' x-y paths on equal axes,
//! heading triangles and the formation's outline every [`MARKER_PERIOD_S`], the desired centre
//! path, and a marker per fault/recovery event where it happened.

use std::ops::Range;

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use shoal_core::event::Event;

use super::vehicle_legend;
use crate::load::{nearest_index, Run};
use crate::primitives::{
    decimate_path, draw_curve, draw_legend, draw_marker, equal_aspect_chart, fmt_tick, frame, mesh,
    span_of, Bounds, Curve, Glyph, LegendItem, PlotResult, MAX_POINTS,
};
use crate::style::{event_style, vehicle_color, OUTLINE_GREY};

/// Simulation time between heading markers / formation outlines, s.
const MARKER_PERIOD_S: f64 = 50.0;

/// Times of the heading markers: every [`MARKER_PERIOD_S`] from the first multiple of it in
/// `t_s` (at most 1000, so a run of absurd length cannot flood the figure).
fn marker_times_s(t_s: Range<f64>) -> Vec<f64> {
    let first = (t_s.start / MARKER_PERIOD_S).ceil() * MARKER_PERIOD_S;
    let mut out = Vec::new();
    let mut k = 0.0;
    while first + k * MARKER_PERIOD_S <= t_s.end + 1e-9 && out.len() < 1000 {
        out.push(first + k * MARKER_PERIOD_S);
        k += 1.0;
    }
    out
}

/// Vehicle positions at time `t_s`, ordered around the formation for drawing its outline: by
/// the angle of each vehicle's slot, or (without a slot for every vehicle) by its angle about
/// the vehicles' centroid.
fn outline_at(run: &Run, t_s: f64) -> Vec<(f64, f64)> {
    let pos: Vec<(u32, f64, f64)> = run
        .vehicles
        .iter()
        .filter(|v| !v.t_s.is_empty())
        .map(|v| {
            let i = v.nearest(t_s);
            (v.id, v.x_m[i], v.y_m[i])
        })
        .collect();
    let n = pos.len().max(1) as f64;
    let cx = pos.iter().map(|p| p.1).sum::<f64>() / n;
    let cy = pos.iter().map(|p| p.2).sum::<f64>() / n;
    let all_slotted = run.vehicles.iter().all(|v| run.slot_of(v.id).is_some());
    let mut keyed: Vec<(f64, (f64, f64))> = pos
        .iter()
        .map(|&(id, x, y)| {
            let angle = match run.slot_of(id) {
                Some([sx, sy]) if all_slotted => sy.atan2(sx),
                _ => (y - cy).atan2(x - cx),
            };
            (angle, (x, y))
        })
        .collect();
    keyed.sort_by(|a, b| a.0.total_cmp(&b.0));
    keyed.into_iter().map(|k| k.1).collect()
}

/// Where an event is drawn: at the involved vehicle's position at its time, or (if it names
/// no vehicle with samples) at the formation centre; None if neither is known.
fn event_position(run: &Run, e: &Event) -> Option<(f64, f64)> {
    let f = &run.formation;
    let vehicle = e.vehicle_id.and_then(|id| {
        run.vehicles
            .iter()
            .find(|v| v.id == id && !v.t_s.is_empty())
    });
    let pos = match vehicle {
        Some(v) => {
            let i = v.nearest(e.t_s);
            (v.x_m[i], v.y_m[i])
        }
        None if !f.t_s.is_empty() => {
            let i = nearest_index(&f.t_s, e.t_s);
            (f.center_x_m[i], f.center_y_m[i])
        }
        None => return None,
    };
    Some(pos).filter(|p| p.0.is_finite() && p.1.is_finite())
}

pub(super) fn draw_trajectories<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> Result<()> {
    let title = format!(
        "{}: vehicle trajectories (heading markers every {} s)",
        run.scenario, MARKER_PERIOD_S
    );
    let (main, side) = frame(root, &title)?;
    let f = &run.formation;
    let mut b = Bounds::new();
    for v in &run.vehicles {
        for (&x, &y) in v.x_m.iter().zip(&v.y_m) {
            b.add(x, y);
        }
    }
    for (&x, &y) in f.desired_x_m.iter().zip(&f.desired_y_m) {
        b.add(x, y);
    }
    let mut chart = equal_aspect_chart(&main, b, 0.04)?;
    let (xs, ys) = span_of(&chart);
    mesh(&mut chart, "x [m]", "y [m]")
        .x_label_formatter(&|v| fmt_tick(*v, xs))
        .y_label_formatter(&|v| fmt_tick(*v, ys))
        .draw()
        .plot("drawing axes")?;
    let extent_m = xs.max(ys);
    let pa = chart.plotting_area();
    let mut legend = vehicle_legend(run);
    let times = marker_times_s(run.time_range_s());

    // Formation outlines at the marker times.
    if run.vehicles.len() >= 2 {
        for &t in &times {
            let mut ring = outline_at(run, t);
            if let Some(first) = ring.first().copied() {
                ring.push(first);
            }
            draw_curve(pa, &Curve::solid(ring, OUTLINE_GREY, 1))?;
        }
        legend.push(LegendItem::line(
            "formation at markers",
            OUTLINE_GREY,
            1,
            false,
        ));
    }
    // Desired centre path.
    let qcd = decimate_path(&f.desired_x_m, &f.desired_y_m, MAX_POINTS);
    if qcd.len() >= 2 {
        draw_curve(pa, &Curve::dashed(qcd, BLACK, 1))?;
        legend.push(LegendItem::line("desired centre q_cd", BLACK, 1, true));
    }
    // Vehicle paths.
    for (k, v) in run.vehicles.iter().enumerate() {
        let pts = decimate_path(&v.x_m, &v.y_m, MAX_POINTS);
        draw_curve(pa, &Curve::solid(pts, vehicle_color(k), 2))?;
    }
    // Heading triangles, 2 % of the plot across so they read at any scale.
    let len_m = 0.02 * extent_m;
    for (k, v) in run.vehicles.iter().enumerate() {
        if v.t_s.is_empty() {
            continue;
        }
        for &t in &times {
            let i = v.nearest(t);
            let (x, y, psi) = (v.x_m[i], v.y_m[i], v.psi_rad[i]);
            if !(x.is_finite() && y.is_finite() && psi.is_finite()) {
                continue;
            }
            let (s, c) = psi.sin_cos();
            // A point `a` ahead and `l` to the left of the vehicle, in heading lengths.
            let pt = |a: f64, l: f64| (x + len_m * (a * c - l * s), y + len_m * (a * s + l * c));
            let tri = vec![pt(0.6, 0.0), pt(-0.4, 0.32), pt(-0.4, -0.32)];
            let mut ring = tri.clone();
            ring.push(tri[0]);
            pa.draw(&Polygon::new(tri, vehicle_color(k).filled()))
                .plot("drawing heading marker")?;
            pa.draw(&PathElement::new(ring, BLACK.stroke_width(1)))
                .plot("drawing heading marker")?;
        }
    }
    if !times.is_empty() && !run.vehicles.is_empty() {
        legend.push(LegendItem::new(
            format!("heading, every {MARKER_PERIOD_S} s"),
            Glyph::Heading(RGBColor(90, 90, 90)),
        ));
    }
    // Events; the legend names each kind drawn once, in order of first appearance.
    let mut kinds_seen: Vec<&Event> = Vec::new();
    for e in &run.events {
        let style = event_style(e);
        if let Some(at) = event_position(run, e) {
            draw_marker(pa, at, style.shape, style.color, 7)?;
            if !kinds_seen.iter().any(|s| s.kind_name() == e.kind_name()) {
                kinds_seen.push(e);
            }
        }
    }
    for e in kinds_seen {
        let style = event_style(e);
        legend.push(LegendItem::new(
            style.label,
            Glyph::Marker(style.shape, style.color),
        ));
    }
    draw_legend(&side, &legend)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::load::{FormationSeries, VehicleSeries};
    use shoal_core::event::{EventKind, Source};

    #[test]
    fn markers_fall_on_multiples_of_the_period_within_the_run() {
        assert_eq!(marker_times_s(0.0..120.0), vec![0.0, 50.0, 100.0]);
        assert_eq!(marker_times_s(10.0..100.0), vec![50.0, 100.0]);
        assert!(marker_times_s(1.0..20.0).is_empty());
    }

    fn vehicle(id: u32, x_m: f64, y_m: f64) -> VehicleSeries {
        VehicleSeries {
            id,
            t_s: vec![0.0, 10.0],
            x_m: vec![x_m, x_m + 1.0],
            y_m: vec![y_m, y_m],
            ..VehicleSeries::default()
        }
    }

    fn run(slots_m: Option<Vec<[f64; 2]>>) -> Run {
        Run {
            scenario: "t".into(),
            // Listed so that id order is not the order around the formation.
            vehicles: vec![
                vehicle(1, 1.0, 0.0),
                vehicle(2, -1.0, 0.0),
                vehicle(3, 0.0, 1.0),
            ],
            formation: FormationSeries {
                t_s: vec![0.0, 10.0],
                center_x_m: vec![5.0, 6.0],
                center_y_m: vec![7.0, 7.0],
                ..FormationSeries::default()
            },
            slots_m,
            phi: Vec::new(),
            rho_d_m: Vec::new(),
            jacobi: None,
            max_surge_force_n: None,
            max_yaw_moment_nm: None,
            events: Vec::new(),
        }
    }

    #[test]
    fn the_outline_goes_around_the_formation_by_slot_angle_or_else_by_position() {
        // Without slots: by angle about the centroid (0, 1/3), from -pi: vehicle 2 (~ -2.82),
        // 1 (~ -0.32), 3 (pi/2).
        let r = run(None);
        assert_eq!(
            outline_at(&r, 0.0),
            vec![(-1.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
        );
        // With slots, their angles decide (here the reverse of the positions' order).
        let r = run(Some(vec![[0.0, 1.0], [1.0, 0.0], [-1.0, -1.0]]));
        assert_eq!(
            outline_at(&r, 9.0),
            vec![(1.0, 1.0), (0.0, 0.0), (2.0, 0.0)]
        );
    }

    #[test]
    fn an_event_is_drawn_at_its_vehicle_or_else_at_the_formation_centre() {
        let r = run(None);
        let at = |vehicle_id| {
            let e = Event::new(
                EventKind::RestartLimit { restarts: 1 },
                Source::Launcher,
                9.0,
                0,
                vehicle_id,
            );
            event_position(&r, &e)
        };
        assert_eq!(at(Some(2)), Some((0.0, 0.0)));
        assert_eq!(at(None), Some((6.0, 7.0)));
        assert_eq!(at(Some(99)), Some((6.0, 7.0)));
    }
}
