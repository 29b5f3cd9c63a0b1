//! The figures of a sweep: each metric against the first swept parameter, the median over the
//! runs at each value (seeds, and the other parameters' values, pooled) and the 10-90 % band;
//! one curve per value of the second parameter when it is a grid (`control.predict_states`
//! over 0 and 1: with and without prediction).

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::output::{write_figure, Draw};
use super::primitives::{
    chart_builder, draw_curve, draw_legend, fmt_num, frame, mesh, Curve, Extent, Glyph, LegendItem,
    PlotResult,
};
use super::style::PALETTE;

/// The `q` quantile (0..=1) of sorted values, linearly interpolated.
pub(crate) fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let at = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (at - lo as f64)
}

/// (x, p10, median, p90) per value of x.
type Points = Vec<(f64, f64, f64, f64)>;

/// One metric against one parameter, a curve per value of a second one.
pub(crate) struct SweepFigure {
    title: String,
    x_desc: String,
    y_desc: String,
    /// (the second parameter's value: `None` when there is none, its points).
    series: Vec<(Option<f64>, Points)>,
    /// The second parameter's name, and its values' names when it is a choice.
    group: Option<String>,
    labels: Option<Vec<String>>,
}

/// The second parameter of a sweep, whose values split the runs into curves.
#[derive(Debug, Clone, Copy)]
pub struct Group<'a> {
    /// Its field.
    pub field: &'a str,
    /// The names of its values when it is a choice (`link.topology`), by index.
    pub labels: Option<&'a [String]>,
}

impl SweepFigure {
    /// From (x, group, metric) of the runs that finished (non-finite metrics are left out);
    /// `group` names the second parameter whose values split the runs into curves.
    pub(crate) fn new(
        title: String,
        x_desc: &str,
        y_desc: &str,
        group: Option<Group<'_>>,
        runs: &[(f64, f64, f64)],
    ) -> Self {
        let mut groups: Vec<f64> = runs.iter().map(|r| r.1).collect();
        groups.sort_by(f64::total_cmp);
        groups.dedup_by(|a, b| a.total_cmp(b).is_eq());
        let series = match group {
            None => vec![(None, Self::points(runs.iter().map(|r| (r.0, r.2))))],
            Some(_) => groups
                .iter()
                .map(|&g| {
                    let of = runs.iter().filter(|r| r.1.total_cmp(&g).is_eq());
                    (Some(g), Self::points(of.map(|r| (r.0, r.2))))
                })
                .collect(),
        };
        Self {
            title,
            x_desc: x_desc.to_owned(),
            y_desc: y_desc.to_owned(),
            series,
            group: group.map(|g| g.field.to_owned()),
            labels: group.and_then(|g| g.labels).map(<[String]>::to_vec),
        }
    }

    fn points(runs: impl Iterator<Item = (f64, f64)>) -> Points {
        let runs: Vec<(f64, f64)> = runs.collect();
        let mut xs: Vec<f64> = runs.iter().map(|r| r.0).collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup();
        xs.iter()
            .filter_map(|&x| {
                let mut v: Vec<f64> = runs
                    .iter()
                    .filter(|r| r.0 == x && r.1.is_finite())
                    .map(|r| r.1)
                    .collect();
                v.sort_by(f64::total_cmp);
                (!v.is_empty())
                    .then(|| (x, quantile(&v, 0.1), quantile(&v, 0.5), quantile(&v, 0.9)))
            })
            .collect()
    }
}

impl Draw for SweepFigure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let (main, side) = frame(root, &self.title)?;
        // Runs that span more than three decades (a formation held to 1e-12 m beside one lost
        // at 1e4 m) are drawn on a logarithmic axis.
        let all = || self.series.iter().flat_map(|s| &s.1);
        let least = all().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let most = all().map(|p| p.3).fold(0.0, f64::max);
        let log = least > 0.0 && most / least > 1e3;
        let y = |v: f64| if log { v.log10() } else { v };
        let (mut xe, mut ye) = (Extent::new(), Extent::new());
        for &(x, lo, _, hi) in all() {
            xe.add(x);
            ye.add(y(lo));
            ye.add(y(hi));
        }
        if !log {
            ye.add(0.0);
        }
        let y_desc = if log {
            format!("{} (log scale)", self.y_desc)
        } else {
            self.y_desc.clone()
        };
        let mut chart = chart_builder(&main)
            .build_cartesian_2d(xe.padded(), ye.padded())
            .plot("building chart")?;
        mesh(&mut chart, &self.x_desc, &y_desc)
            .x_label_formatter(&|v| fmt_num(*v))
            .y_label_formatter(&|v| {
                if log {
                    format!("1e{}", fmt_num(*v))
                } else {
                    fmt_num(*v)
                }
            })
            .draw()
            .plot("drawing axes")?;
        // The band's colour, a quarter of the line's over white (also its legend swatch).
        let light = |c: u8| c + ((255 - u16::from(c)) * 3 / 4) as u8;
        let mut legend = Vec::new();
        for (j, (g, points)) in self.series.iter().enumerate() {
            let color = PALETTE[j % PALETTE.len()];
            let band_color = RGBColor(light(color.0), light(color.1), light(color.2));
            let band: Vec<(f64, f64)> = points
                .iter()
                .map(|p| (p.0, y(p.3)))
                .chain(points.iter().rev().map(|p| (p.0, y(p.1))))
                .collect();
            chart
                .plotting_area()
                .draw(&Polygon::new(band, band_color.mix(0.6).filled()))
                .plot("drawing the band")?;
            let median: Vec<(f64, f64)> = points.iter().map(|p| (p.0, y(p.2))).collect();
            draw_curve(chart.plotting_area(), &Curve::solid(median, color, 3))?;
            let name = match (g, &self.group) {
                (Some(g), Some(name)) => {
                    let short = name.rsplit('.').next().unwrap_or(name);
                    let value = self
                        .labels
                        .as_ref()
                        .and_then(|l| l.get(*g as usize).cloned())
                        .unwrap_or_else(|| fmt_num(*g));
                    format!("median, {short} = {value}")
                }
                _ => "median over the runs".to_owned(),
            };
            legend.push(LegendItem::line(name, color, 3, false));
            legend.push(LegendItem::line(
                "10-90 % of the runs",
                band_color,
                10,
                false,
            ));
        }
        let values = self.series.first().map_or(0, |s| s.1.len());
        legend.push(LegendItem::new(format!("{values} values"), Glyph::Blank));
        draw_legend(&side, &legend)
    }
}

/// One metric of a sweep: its name, its unit, and (parameter value, second parameter's value
/// (any, without one), metric) per finished run.
pub type SweepMetric<'a> = (&'a str, &'a str, Vec<(f64, f64, f64)>);

/// Writes `out/plots/sweep-METRIC.{png,svg}` for each metric, a curve per value of `group`
/// (the second parameter) when there is one.
pub fn render_sweep(
    out: &Path,
    parameter: &str,
    group: Option<Group<'_>>,
    metrics: &[SweepMetric],
) -> Result<Vec<PathBuf>> {
    super::style::ensure_font()?;
    let dir = out.join("plots");
    fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut written = Vec::new();
    for (metric, unit, runs) in metrics {
        let fig = SweepFigure::new(
            format!("{metric} against {parameter}"),
            parameter,
            &format!("{metric} [{unit}]"),
            group,
            runs,
        );
        written.extend(write_figure(&dir, &format!("sweep-{metric}"), &fig)?);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_the_sorted_values() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert!((quantile(&v, 0.1) - 1.4).abs() < 1e-12);
        assert!((quantile(&v, 0.9) - 4.6).abs() < 1e-12);
        let runs = [
            (0.0, 0.0, 1.0),
            (0.0, 1.0, 3.0),
            (1.0, 0.0, f64::NAN),
            (1.0, 1.0, 5.0),
        ];
        let f = SweepFigure::new("t".into(), "x", "y", None, &runs);
        assert_eq!(
            f.series[0].1,
            vec![(0.0, 1.2, 2.0, 2.8), (1.0, 5.0, 5.0, 5.0)]
        );
        // Split by the second parameter: one curve per value.
        let g = Group {
            field: "g",
            labels: None,
        };
        let f = SweepFigure::new("t".into(), "x", "y", Some(g), &runs);
        assert_eq!(f.series.len(), 2);
        assert_eq!(f.series[0], (Some(0.0), vec![(0.0, 1.0, 1.0, 1.0)]));
        assert_eq!(
            f.series[1],
            (Some(1.0), vec![(0.0, 3.0, 3.0, 3.0), (1.0, 5.0, 5.0, 5.0)])
        );
    }
}
