//! The layout of a figure: its frame (white background, title band, legend column), chart
//! builders with the standard margins (linear, equal-aspect for x-y plots), the standard mesh
//! (grid, tick and axis labels), and stacked time-series panels sharing the time axis.

use std::ops::Range;

use anyhow::Result;
use plotters::chart::MeshStyle;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{draw_curve, draw_legend, fmt_tick, Bounds, Curve, Extent, LegendItem, PlotResult};
use crate::style::{
    DESC_SIZE_PX, FONT, GRID_BOLD, GRID_LIGHT, LEGEND_WIDTH_PX, LIMIT_RED, TICK_SIZE_PX,
    TITLE_SIZE_PX, WIDTH_PX,
};

/// Height of the title band at the top of every figure, pixels.
const TITLE_BAND_PX: u32 = 52;

/// Fills the background, draws the title and splits the rest into the plot area and the
/// legend column: `(plot, legend)`.
pub(crate) fn frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<(DrawingArea<DB, Shift>, DrawingArea<DB, Shift>)> {
    root.fill(&WHITE).plot("filling background")?;
    let (band, body) = root.split_vertically(TITLE_BAND_PX);
    let style = TextStyle::from((FONT, TITLE_SIZE_PX).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    let (w, _) = band.dim_in_pixel();
    let cx = i32::try_from(w / 2).unwrap_or(0);
    band.draw(&Text::new(title.to_string(), (cx, 28), style))
        .plot("drawing title")?;
    let (main, side) = body.split_horizontally(WIDTH_PX - LEGEND_WIDTH_PX);
    Ok((main, side))
}

/// A chart with linear x and y axes.
pub(crate) type Chart2d<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart builder on `area` with the margins and label areas every figure uses (the same for
/// linear and log charts, so panels line up across figures).
pub(crate) fn chart_builder<'a, 'b, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
) -> ChartBuilder<'a, 'b, DB> {
    let mut b = ChartBuilder::on(area);
    b.margin_top(10)
        .margin_bottom(5)
        .margin_left(10)
        .margin_right(30)
        .x_label_area_size(50)
        .y_label_area_size(85);
    b
}

/// Builds a linear chart on `area` with the standard margins.
pub(crate) fn linear_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    x: Range<f64>,
    y: Range<f64>,
) -> Result<Chart2d<'a, DB>> {
    chart_builder(area)
        .build_cartesian_2d(x, y)
        .plot("building chart")
}

/// Widths of a linear chart's x and y ranges.
pub(crate) fn span_of<DB: DrawingBackend>(chart: &Chart2d<'_, DB>) -> (f64, f64) {
    let (x, y) = (chart.x_range(), chart.y_range());
    (x.end - x.start, y.end - y.start)
}

/// Builds a chart whose ranges cover `b` (plus `pad_frac` of it on every side) with the same
/// metres per pixel on both axes, so a circle of vehicles looks like a circle.
pub(crate) fn equal_aspect_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    b: Bounds,
    pad_frac: f64,
) -> Result<Chart2d<'a, DB>> {
    // The plotting area's size is known only once a chart is built on the area.
    let (w, h) = {
        let probe = linear_chart(area, 0.0..1.0, 0.0..1.0)?;
        probe.plotting_area().dim_in_pixel()
    };
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let (cx, cy, dx, dy) = if b.x.is_empty() {
        (0.0, 0.0, 1.0, 1.0)
    } else {
        (
            0.5 * (b.x.lo + b.x.hi),
            0.5 * (b.y.lo + b.y.hi),
            (b.x.hi - b.x.lo).max(1e-6),
            (b.y.hi - b.y.lo).max(1e-6),
        )
    };
    let m_per_px = (dx / w).max(dy / h) * (1.0 + 2.0 * pad_frac);
    let (hx, hy) = (0.5 * m_per_px * w, 0.5 * m_per_px * h);
    linear_chart(area, (cx - hx)..(cx + hx), (cy - hy)..(cy + hy))
}

/// The standard mesh (axes, grid, tick labels, axis descriptions) of a chart; the caller adds
/// its label formatters and draws it.
pub(crate) fn mesh<'a, 'b, DB, X, Y, XT, YT>(
    chart: &'b mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    x_desc: &str,
    y_desc: &str,
) -> MeshStyle<'a, 'b, X, Y, DB>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = XT> + ValueFormatter<XT>,
    Y: Ranged<ValueType = YT> + ValueFormatter<YT>,
{
    let mut m = chart.configure_mesh();
    m.x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FONT, TICK_SIZE_PX))
        .axis_desc_style((FONT, DESC_SIZE_PX))
        .light_line_style(GRID_LIGHT)
        .bold_line_style(GRID_BOLD);
    m
}

/// One panel of a time-series figure.
pub(crate) struct Panel {
    pub(crate) y_desc: String,
    pub(crate) curves: Vec<Curve>,
    /// Horizontal dashed reference lines (e.g. actuator limits), in the panel's unit.
    pub(crate) hlines: Vec<f64>,
}

/// Draws stacked time-series panels sharing the x (time) axis, each scaled to its curves and
/// reference lines, and the legend.
pub(crate) fn draw_time_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    t_range_s: Range<f64>,
    panels: &[Panel],
    legend: &[LegendItem],
) -> Result<()> {
    let (main, side) = frame(root, title)?;
    let areas = main.split_evenly((panels.len().max(1), 1));
    for (area, panel) in areas.iter().zip(panels) {
        let mut ext = Extent::new();
        for c in &panel.curves {
            for &(_, y) in &c.pts {
                ext.add(y);
            }
        }
        for &h in &panel.hlines {
            ext.add(h);
        }
        let y_range = ext.padded();
        let (xs, ys) = (t_range_s.end - t_range_s.start, y_range.end - y_range.start);
        let mut chart = linear_chart(area, t_range_s.clone(), y_range)?;
        mesh(&mut chart, "time t [s]", panel.y_desc.as_str())
            .x_label_formatter(&|v| fmt_tick(*v, xs))
            .y_label_formatter(&|v| fmt_tick(*v, ys))
            .draw()
            .plot("drawing axes")?;
        let pa = chart.plotting_area();
        for &h in &panel.hlines {
            let line = vec![(t_range_s.start, h), (t_range_s.end, h)];
            draw_curve(pa, &Curve::dashed(line, LIMIT_RED, 2))?;
        }
        for c in &panel.curves {
            draw_curve(pa, c)?;
        }
    }
    draw_legend(&side, legend)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::style::HEIGHT_PX;

    #[test]
    fn an_equal_aspect_chart_has_the_same_metres_per_pixel_on_both_axes_and_covers_its_box() {
        let mut pixels = vec![0u8; (WIDTH_PX * HEIGHT_PX * 3) as usize];
        let root =
            BitMapBackend::with_buffer(&mut pixels, (WIDTH_PX, HEIGHT_PX)).into_drawing_area();
        let mut b = Bounds::new();
        b.add(-10.0, 0.0);
        b.add(90.0, 5.0);
        let chart = equal_aspect_chart(&root, b, 0.04).unwrap();
        let (w, h) = chart.plotting_area().dim_in_pixel();
        let (xs, ys) = span_of(&chart);
        let (x_per_px, y_per_px) = (xs / f64::from(w), ys / f64::from(h));
        assert!(
            (x_per_px / y_per_px - 1.0).abs() < 1e-9,
            "{x_per_px} {y_per_px}"
        );
        let (xr, yr) = (chart.x_range(), chart.y_range());
        assert!(xr.start < -10.0 && xr.end > 90.0, "{xr:?}");
        assert!(yr.start < 0.0 && yr.end > 5.0, "{yr:?}");
        // The wide box fills the width (plus the padding) and is centred.
        assert!((xs / 100.0 - 1.08).abs() < 1e-9, "{xs}");
        assert!((0.5 * (yr.start + yr.end) - 2.5).abs() < 1e-9);
    }
}
