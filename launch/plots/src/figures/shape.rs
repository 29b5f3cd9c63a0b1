//! The shape figure (paper Fig. 1 / Fig. 5): the desired formation in slot coordinates, its
//! outline, the centre, the slots labelled by vehicle id, and the Jacobi vectors rho_k drawn as
//! arrows between the weighted means their row of Phi combines.

use std::f64::consts::PI;

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use shoal_core::orientation::wrap_angle_rad;

use crate::load::Run;
use crate::primitives::{
    draw_curve, draw_legend, draw_marker, equal_aspect_chart, fmt_num, fmt_tick, frame, mesh,
    span_of, Bounds, Curve, Glyph, LegendItem, PlotResult, Shape,
};
use crate::style::{vehicle_color, FONT, OUTLINE_GREY, PALETTE};

/// Jacobi vector arrow of one shape row of Phi, in slot coordinates (m).
#[derive(Debug)]
struct JacobiArrow {
    row: usize,
    from_m: (f64, f64),
    to_m: (f64, f64),
}

/// For each shape row of `phi` (a row with both positive and negative weights), the arrow from
/// the weighted mean of the negatively weighted slots to the weighted mean of the positively
/// weighted ones: rho_k = sum_j phi_kj d_j is that difference scaled, so the arrow shows what
/// the vector measures.
fn jacobi_arrows(phi: &[Vec<f64>], slots_m: &[[f64; 2]]) -> Vec<JacobiArrow> {
    let mut out = Vec::new();
    for (row, w) in phi.iter().enumerate() {
        let mean = |positive: bool| -> Option<(f64, f64)> {
            let mut acc = (0.0, 0.0, 0.0);
            for (j, &wj) in w.iter().enumerate() {
                let take = if positive { wj > 1e-12 } else { wj < -1e-12 };
                if let (true, Some(s)) = (take, slots_m.get(j)) {
                    let a = wj.abs();
                    acc = (acc.0 + a * s[0], acc.1 + a * s[1], acc.2 + a);
                }
            }
            (acc.2 > 0.0).then(|| (acc.0 / acc.2, acc.1 / acc.2))
        };
        if let (Some(from_m), Some(to_m)) = (mean(false), mean(true)) {
            out.push(JacobiArrow { row, from_m, to_m });
        }
    }
    out
}

/// Of 24 directions (every 15 degrees, from 0), the first whose angular clearance from the
/// directions `taken_rad` is largest: where a label crowds nothing.
fn least_crowded_direction_rad(taken_rad: &[f64]) -> f64 {
    let clearance = |ang: f64| {
        taken_rad
            .iter()
            .map(|&t| wrap_angle_rad(ang - t).abs())
            .fold(PI, f64::min)
    };
    let mut best = 0.0;
    for k in 0..24 {
        let ang = f64::from(k) * PI / 12.0;
        if clearance(ang) > clearance(best) + 1e-9 {
            best = ang;
        }
    }
    best
}

/// A chart's plotting area in slot coordinates (m).
type SlotArea<'a, DB> = DrawingArea<
    DB,
    plotters::coord::cartesian::Cartesian2d<
        plotters::coord::types::RangedCoordf64,
        plotters::coord::types::RangedCoordf64,
    >,
>;

/// Zero-length Jacobi vectors at one place: (place, [(label, colour)]).
type ZeroGroup = ((f64, f64), Vec<(String, RGBColor)>);

pub(super) fn draw_shape<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> Result<()> {
    let slots = run.slots_m.clone().unwrap_or_default();
    let title = match &run.jacobi {
        Some(j) => format!(
            "{}: desired formation shape, {} vehicles (Jacobi vectors: {j})",
            run.scenario,
            slots.len()
        ),
        None => format!(
            "{}: desired formation shape, {} vehicles",
            run.scenario,
            slots.len()
        ),
    };
    let (main, side) = frame(root, &title)?;
    let mut b = Bounds::new();
    b.add(0.0, 0.0);
    for s in &slots {
        b.add(s[0], s[1]);
    }
    let arrows = jacobi_arrows(&run.phi, &slots);
    let mut chart = equal_aspect_chart(&main, b, 0.12)?;
    let (xs, ys) = span_of(&chart);
    mesh(
        &mut chart,
        "x relative to formation centre [m]",
        "y relative to centre [m]",
    )
    .x_label_formatter(&|v| fmt_tick(*v, xs))
    .y_label_formatter(&|v| fmt_tick(*v, ys))
    .draw()
    .plot("drawing axes")?;
    let extent_m = xs.max(ys);
    let pa = chart.plotting_area();
    let mut legend = Vec::new();
    draw_outline(pa, &slots, &mut legend)?;
    let tiny_m = 1e-6 * extent_m.max(1e-9);
    let zero_groups = draw_jacobi_arrows(pa, run, &arrows, (extent_m, tiny_m), &mut legend)?;
    label_zero_vectors(pa, &zero_groups, &arrows, &slots, tiny_m)?;
    draw_slots(pa, &slots, &mut legend)?;
    draw_legend(&side, &legend)
}

/// The outline through the slots, ordered by angle.
fn draw_outline<DB: DrawingBackend>(
    pa: &SlotArea<'_, DB>,
    slots: &[[f64; 2]],
    legend: &mut Vec<LegendItem>,
) -> Result<()> {
    let mut order: Vec<usize> = (0..slots.len()).collect();
    order.sort_by(|&a, &b| {
        let ang = |i: usize| slots[i][1].atan2(slots[i][0]);
        ang(a).total_cmp(&ang(b))
    });
    if slots.len() >= 2 {
        let mut ring: Vec<(f64, f64)> = order.iter().map(|&i| (slots[i][0], slots[i][1])).collect();
        ring.push(ring[0]);
        draw_curve(pa, &Curve::solid(ring, OUTLINE_GREY, 2))?;
        legend.push(LegendItem::line(
            "formation outline",
            OUTLINE_GREY,
            2,
            false,
        ));
    }
    Ok(())
}

/// The Jacobi vectors as arrows (a dot for a zero-length one), each in the legend with its
/// desired value; returns the zero-length ones grouped by place, for their labels.
fn draw_jacobi_arrows<DB: DrawingBackend>(
    pa: &SlotArea<'_, DB>,
    run: &Run,
    arrows: &[JacobiArrow],
    (extent_m, tiny_m): (f64, f64),
    legend: &mut Vec<LegendItem>,
) -> Result<Vec<ZeroGroup>> {
    let label_style =
        TextStyle::from((FONT, 17).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    let head_m = 0.035 * extent_m;
    // Zero-length vectors (both weighted means coincide, as rho4 = rho5 = 0 of the paper's
    // hexagon) have no arrow: a dot, and labels grouped by location so they do not overprint.
    let mut zero_groups: Vec<ZeroGroup> = Vec::new();
    for (k, a) in arrows.iter().enumerate() {
        // Offset into the palette so arrows do not share the first vehicles' colours.
        let color = PALETTE[(k + 3) % PALETTE.len()];
        let (dx, dy) = (a.to_m.0 - a.from_m.0, a.to_m.1 - a.from_m.1);
        let len_m = dx.hypot(dy);
        let name = format!("ρ{}", a.row + 1);
        if len_m < tiny_m {
            draw_marker(pa, a.to_m, Shape::Circle, color, 5)?;
            let entry = (format!("{name} = 0"), color);
            match zero_groups
                .iter_mut()
                .find(|g| (g.0 .0 - a.to_m.0).hypot(g.0 .1 - a.to_m.1) < tiny_m)
            {
                Some(g) => g.1.push(entry),
                None => zero_groups.push((a.to_m, vec![entry])),
            }
        } else {
            let (ux, uy) = (dx / len_m, dy / len_m);
            let h = head_m.min(0.4 * len_m);
            let base = (a.to_m.0 - h * ux, a.to_m.1 - h * uy);
            draw_curve(pa, &Curve::solid(vec![a.from_m, base], color, 3))?;
            let (px, py) = (-uy, ux);
            let tri = vec![
                a.to_m,
                (base.0 + 0.4 * h * px, base.1 + 0.4 * h * py),
                (base.0 - 0.4 * h * px, base.1 - 0.4 * h * py),
            ];
            pa.draw(&Polygon::new(tri, color.filled()))
                .plot("drawing arrow")?;
            // Label 70 % of the way along, 18 px to the arrow's left (pixel y is down).
            let at = (a.from_m.0 + 0.7 * dx, a.from_m.1 + 0.7 * dy);
            let off = ((18.0 * px).round() as i32, (-18.0 * py).round() as i32);
            pa.draw(
                &(EmptyElement::at(at) + Text::new(name.clone(), off, label_style.color(&color))),
            )
            .plot("drawing label")?;
        }
        let value = run
            .rho_d_m
            .get(a.row)
            .map(|r| format!(" = ({}, {}) m", fmt_num(r[0]), fmt_num(r[1])))
            .unwrap_or_default();
        legend.push(LegendItem::new(
            format!("Jacobi {name}_d{value}"),
            Glyph::Arrow(color),
        ));
    }
    Ok(zero_groups)
}

/// Labels the zero-length vectors in the direction least crowded by arrows and slots.
fn label_zero_vectors<DB: DrawingBackend>(
    pa: &SlotArea<'_, DB>,
    zero_groups: &[ZeroGroup],
    arrows: &[JacobiArrow],
    slots: &[[f64; 2]],
    tiny_m: f64,
) -> Result<()> {
    for (at, labels) in zero_groups {
        let mut taken_rad: Vec<f64> = Vec::new();
        let mut add = |p: (f64, f64)| {
            if (p.0 - at.0).hypot(p.1 - at.1) > tiny_m {
                taken_rad.push((p.1 - at.1).atan2(p.0 - at.0));
            }
        };
        for a in arrows {
            add(a.from_m);
            add(a.to_m);
        }
        for s in slots {
            add((s[0], s[1]));
        }
        let best = least_crowded_direction_rad(&taken_rad);
        let (c, s) = (best.cos(), best.sin());
        let h = if c > 0.3 {
            HPos::Left
        } else if c < -0.3 {
            HPos::Right
        } else {
            HPos::Center
        };
        let style = TextStyle::from((FONT, 17).into_font()).pos(Pos::new(h, VPos::Center));
        let n = labels.len() as f64;
        for (j, (text, color)) in labels.iter().enumerate() {
            let dy = (j as f64 - 0.5 * (n - 1.0)) * 20.0;
            let off = ((30.0 * c).round() as i32, (-30.0 * s + dy).round() as i32);
            pa.draw(&(EmptyElement::at(*at) + Text::new(text.clone(), off, style.color(color))))
                .plot("drawing label")?;
        }
    }
    Ok(())
}

/// The formation centre and the slots, labelled by vehicle id.
fn draw_slots<DB: DrawingBackend>(
    pa: &SlotArea<'_, DB>,
    slots: &[[f64; 2]],
    legend: &mut Vec<LegendItem>,
) -> Result<()> {
    draw_marker(pa, (0.0, 0.0), Shape::Cross, BLACK, 6)?;
    legend.push(LegendItem::new(
        "formation centre",
        Glyph::Marker(Shape::Cross, BLACK),
    ));
    let id_style =
        TextStyle::from((FONT, 20).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    for (i, s) in slots.iter().enumerate() {
        let color = vehicle_color(i);
        draw_marker(pa, (s[0], s[1]), Shape::Circle, color, 8)?;
        // Push the label outward from the centre.
        let r = s[0].hypot(s[1]);
        let (ox, oy) = if r > 1e-9 {
            (s[0] / r, s[1] / r)
        } else {
            (0.0, 1.0)
        };
        let off = ((22.0 * ox).round() as i32, (-22.0 * oy).round() as i32);
        pa.draw(
            &(EmptyElement::at((s[0], s[1]))
                + Text::new(format!("{}", i + 1), off, id_style.color(&BLACK))),
        )
        .plot("drawing label")?;
    }
    legend.push(LegendItem::new(
        "slot of vehicle (id)",
        Glyph::Marker(Shape::Circle, vehicle_color(0)),
    ));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_run::{phi, slots};

    #[test]
    fn jacobi_arrows_join_the_weighted_means_of_each_shape_row() {
        let arrows = jacobi_arrows(&phi(3), &slots(3));
        assert_eq!(arrows.len(), 2);
        assert_eq!(arrows[0].from_m, (-10.0, -5.0));
        assert_eq!(arrows[0].to_m, (-10.0, 5.0));
        // Row 2: from the mean of slots 1 and 2 to slot 3; the centroid row (all weights
        // positive) has no arrow.
        assert_eq!(arrows[1].row, 1);
        let (fx, fy) = arrows[1].from_m;
        assert!((fx + 10.0).abs() < 1e-12 && fy.abs() < 1e-12, "{fx} {fy}");
        assert_eq!(arrows[1].to_m, (20.0, 0.0));
        // The paper's hexagon: rho4 and rho5 join coinciding means (zero length).
        let arrows = jacobi_arrows(&phi(6), &slots(6));
        assert_eq!(arrows.len(), 5);
        for a in &arrows[3..] {
            let len = (a.to_m.0 - a.from_m.0).hypot(a.to_m.1 - a.from_m.1);
            assert!(len < 1e-12, "rho{} has length {len}", a.row + 1);
        }
    }

    #[test]
    fn a_label_goes_where_nothing_else_points() {
        // Nothing taken: the first direction (0, to the right).
        assert_eq!(least_crowded_direction_rad(&[]), 0.0);
        // Everything on the right half: straight left.
        let best = least_crowded_direction_rad(&[0.0, PI / 2.0, -PI / 2.0]);
        assert!((best - PI).abs() < 1e-12, "{best}");
        // Directions given past pi wrap: -pi/2 given as 3 pi / 2.
        let best = least_crowded_direction_rad(&[0.0, PI / 2.0, 1.5 * PI]);
        assert!((best - PI).abs() < 1e-12, "{best}");
    }
}
