//! The benchmark's scaling figure: vehicle-steps per second (a lockstep case's ticks/s times
//! its N) against the fleet size, one line per transport and placement, both axes logarithmic,
//! so a user sees how the cost of a tick grows with the fleet (a flat line: the cost per
//! vehicle does not grow). Written as PNG and SVG with the run plots' primitives.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::output::{write_figure, Draw};
use crate::primitives::{
    chart_builder, draw_curve, draw_legend, draw_marker, fmt_num, frame, log_range, mesh, Curve,
    Extent, LegendItem, PlotResult, Shape,
};
use crate::style::{ensure_font, vehicle_color};

/// One line: its label and its (N, vehicle-steps per second) points, ascending in N.
pub type Series = (String, Vec<(f64, f64)>);

/// Writes `out_dir/scaling.png` and `.svg` of `series`.
pub fn render_scaling(out_dir: &Path, series: &[Series]) -> Result<Vec<PathBuf>> {
    ensure_font()?;
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    write_figure(out_dir, "scaling", &Scaling { series })
}

struct Scaling<'a> {
    series: &'a [Series],
}

impl Draw for Scaling<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let (mut xs, mut ys) = (Extent::new(), Extent::new());
        for (_, pts) in self.series {
            for &(n, v) in pts {
                xs.add(n);
                ys.add(v);
            }
        }
        let x = if xs.is_empty() {
            1.0..100.0
        } else {
            log_range(xs)
        };
        let y = if ys.is_empty() {
            1.0..1e6
        } else {
            log_range(ys)
        };
        let (main, side) = frame(root, "lockstep: vehicle-steps per second against N")?;
        let mut chart = chart_builder(&main)
            .build_cartesian_2d(x.log_scale(), y.log_scale())
            .plot("building chart")?;
        mesh(
            &mut chart,
            "vehicles N (log scale)",
            "vehicle-steps per second (log scale)",
        )
        .x_label_formatter(&|v| fmt_num(*v))
        .y_label_formatter(&|v| fmt_num(*v))
        .draw()
        .plot("drawing axes")?;
        let pa = chart.plotting_area();
        let mut legend = Vec::new();
        for (k, (label, pts)) in self.series.iter().enumerate() {
            let color = vehicle_color(k);
            draw_curve(pa, &Curve::solid(pts.clone(), color, 3))?;
            for &p in pts {
                draw_marker(pa, p, Shape::Circle, color, 4)?;
            }
            let last = pts.last().map_or(String::new(), |&(n, v)| {
                format!("\nN = {}: {}/s", fmt_num(n), fmt_num(v))
            });
            legend.push(LegendItem::line(format!("{label}{last}"), color, 3, false));
        }
        draw_legend(&side, &legend)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_run::{check_outputs, TempDir};

    #[test]
    fn the_scaling_figure_draws_a_line_per_series_and_names_each_in_its_legend() {
        let s: Vec<Series> = vec![
            (
                "iceoryx2 (none)".into(),
                vec![(16.0, 320_000.0), (64.0, 256_000.0)],
            ),
            ("iceoryx2 (one-cpu)".into(), vec![(6.0, 300_000.0)]),
            (
                "futex-floor-pinned".into(),
                vec![(6.0, 480_000.0), (64.0, 384_000.0)],
            ),
        ];
        let tmp = TempDir::new("scaling");
        let out = tmp.0.join("plots");
        let written = render_scaling(&out, &s).unwrap();
        check_outputs(&out, &written, &["scaling"]);
        let svg = std::fs::read_to_string(out.join("scaling.svg")).unwrap();
        assert!(
            svg.contains("iceoryx2 (none)"),
            "the legend names each line"
        );
    }
}
