//! The turning-circle figure of `shoal model --plot`: a vehicle model's steady turns under
//! pure yaw moments, x-y at equal scale, each drawn solid, and beside it (dashed, the same
//! colour) another simulator's tracks of the same turns when given, so that a user sees at a
//! glance whether their model turns as the reference does. Written as PNG and SVG.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::output::{write_figure, Draw};
use crate::primitives::{
    draw_curve, draw_legend, equal_aspect_chart, fmt_tick, frame, mesh, span_of, Bounds, Curve,
    LegendItem, PlotResult,
};
use crate::style::{ensure_font, vehicle_color};

/// One turn: its label (the moment, the radius) and its track (x m, y m).
pub struct Track {
    /// The legend's text.
    pub label: String,
    /// The points, in order.
    pub points_m: Vec<(f64, f64)>,
}

/// What the figure shows: Shoal's tracks and, index for index, a reference's (may be empty).
pub struct TurningFigure<'a> {
    /// The title.
    pub title: &'a str,
    /// The model's turns.
    pub tracks: &'a [Track],
    /// The reference's turns, drawn dashed in the colour of the same index.
    pub reference: &'a [Track],
}

/// Writes `out_dir/NAME.png` and `.svg` of `figure`.
pub fn render_turning(out_dir: &Path, name: &str, figure: &TurningFigure) -> Result<Vec<PathBuf>> {
    ensure_font()?;
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    write_figure(out_dir, name, figure)
}

impl Draw for TurningFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let mut b = Bounds::new();
        for t in self.tracks.iter().chain(self.reference) {
            for &(x, y) in &t.points_m {
                b.add(x, y);
            }
        }
        let (main, side) = frame(root, self.title)?;
        let mut chart = equal_aspect_chart(&main, b, 0.04)?;
        let (span_x, span_y) = span_of(&chart);
        mesh(&mut chart, "x (m)", "y (m)")
            .x_label_formatter(&|v| fmt_tick(*v, span_x))
            .y_label_formatter(&|v| fmt_tick(*v, span_y))
            .draw()
            .plot("drawing axes")?;
        let pa = chart.plotting_area();
        let mut legend = Vec::new();
        for (k, t) in self.tracks.iter().enumerate() {
            let color = vehicle_color(k);
            draw_curve(pa, &Curve::solid(t.points_m.clone(), color, 3))?;
            legend.push(LegendItem::line(t.label.clone(), color, 3, false));
        }
        for (k, t) in self.reference.iter().enumerate() {
            let color = vehicle_color(k);
            draw_curve(pa, &Curve::dashed(t.points_m.clone(), color, 2))?;
            legend.push(LegendItem::line(t.label.clone(), color, 2, true));
        }
        draw_legend(&side, &legend)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_run::{check_outputs, TempDir};

    #[test]
    fn the_turning_figure_draws_each_turn_and_its_reference_and_names_them() {
        let circle = |r: f64| -> Vec<(f64, f64)> {
            (0..100)
                .map(|i| {
                    let a = f64::from(i) * 0.07;
                    (r * a.sin(), r * (1.0 - a.cos()))
                })
                .collect()
        };
        let tracks = [Track {
            label: "Shoal 1 N m: 26.5 m".into(),
            points_m: circle(26.5),
        }];
        let reference = [Track {
            label: "Fossen 1 N m: 26.4 m".into(),
            points_m: circle(26.4),
        }];
        let tmp = TempDir::new("turning");
        let out = tmp.0.join("plots");
        let fig = TurningFigure {
            title: "turns",
            tracks: &tracks,
            reference: &reference,
        };
        let written = render_turning(&out, "turning", &fig).unwrap();
        check_outputs(&out, &written, &["turning"]);
        let svg = std::fs::read_to_string(out.join("turning.svg")).unwrap();
        assert!(svg.contains("Shoal 1 N m") && svg.contains("Fossen 1 N m"));
    }
}
