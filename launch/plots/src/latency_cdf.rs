//! The benchmark's latency figures: one CDF per series (a transport, a fleet size, a rate) of
//! measured latencies on a log time axis, with the p50 and p99 lines, written as PNG and SVG
//! with the run plots' primitives and output.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::output::{write_figure, Draw};
use crate::primitives::{
    chart_builder, draw_curve, draw_legend, fmt_num, fmt_tick, frame, log_range, mesh, Curve,
    Extent, LegendItem, PlotResult, MAX_POINTS,
};
use crate::style::{ensure_font, vehicle_color, FONT};

/// Latencies below this are drawn at it, us: a log axis has no place for 0, and the clocks
/// resolve nothing finer.
const FLOOR_US: f64 = 1e-3;

/// Writes `out_dir/NAME.png` and `out_dir/NAME.svg`: one CDF per `(label, samples)` pair,
/// x = latency in microseconds (log scale), y = fraction of samples <= x. `name` must be a
/// plain file stem (it is also the figure's title).
pub fn render_latency_cdfs(
    out_dir: &Path,
    name: &str,
    series: &[(String, Vec<f64>)],
) -> Result<Vec<PathBuf>> {
    if name.is_empty() || name.starts_with('.') || name.contains(['/', '\\']) {
        bail!("invalid plot name `{name}` (must be a plain file stem)");
    }
    ensure_font()?;
    fs::create_dir_all(out_dir).with_context(|| format!("cannot create {}", out_dir.display()))?;
    write_figure(
        out_dir,
        name,
        &LatencyCdfs {
            title: name,
            series,
        },
    )
}

/// The figure: a title and the series, latencies in us.
struct LatencyCdfs<'a> {
    title: &'a str,
    series: &'a [(String, Vec<f64>)],
}

impl Draw for LatencyCdfs<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        draw_latency(root, self.title, self.series)
    }
}

/// The finite samples of each series, floored at [`FLOOR_US`] and sorted.
fn sorted_samples(series: &[(String, Vec<f64>)]) -> Vec<(&str, Vec<f64>)> {
    series
        .iter()
        .map(|(name, s)| {
            let mut v: Vec<f64> = s
                .iter()
                .filter(|x| x.is_finite())
                .map(|&x| x.max(FLOOR_US))
                .collect();
            v.sort_by(f64::total_cmp);
            (name.as_str(), v)
        })
        .collect()
}

/// The q-quantile of sorted samples `v` (non-empty): the smallest sample with at least a
/// fraction q of the samples at or below it.
fn quantile(v: &[f64], q: f64) -> f64 {
    let n = v.len();
    v[((q * n as f64).ceil() as usize).clamp(1, n) - 1]
}

/// The points of the empirical CDF of sorted samples `v` (non-empty): a start at (v_0, 0),
/// then at most `max_points` evenly spaced samples (the first and last included) at the
/// fraction of samples up to them.
fn cdf_points(v: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let n = v.len();
    let m = max_points.min(n);
    let mut pts = vec![(v[0], 0.0)];
    for j in 0..m {
        let i = if m > 1 { j * (n - 1) / (m - 1) } else { 0 };
        pts.push((v[i], (i + 1) as f64 / n as f64));
    }
    pts
}

fn draw_latency<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    series: &[(String, Vec<f64>)],
) -> Result<()> {
    let sorted = sorted_samples(series);
    let mut ext = Extent::new();
    for (_, v) in &sorted {
        if let (Some(a), Some(b)) = (v.first(), v.last()) {
            ext.add(*a);
            ext.add(*b);
        }
    }
    let x_range_us = if ext.is_empty() {
        1.0..1000.0
    } else {
        log_range(ext)
    };
    let (main, side) = frame(root, &format!("{title}: latency CDF per transport"))?;
    let mut chart = chart_builder(&main)
        .build_cartesian_2d(x_range_us.clone().log_scale(), 0.0..1.02)
        .plot("building chart")?;
    mesh(
        &mut chart,
        "latency [µs] (log scale)",
        "fraction of samples ≤ latency",
    )
    .x_label_formatter(&|v| fmt_num(*v))
    .y_label_formatter(&|v| fmt_tick(*v, 1.0))
    .draw()
    .plot("drawing axes")?;
    let pa = chart.plotting_area();
    for q in [0.5, 0.99] {
        let line = vec![(x_range_us.start, q), (x_range_us.end, q)];
        draw_curve(pa, &Curve::dashed(line, RGBColor(170, 170, 170), 1))?;
        pa.draw(&Text::new(
            format!("p{}", (q * 100.0).round()),
            (x_range_us.start * 1.15, q + 0.008),
            TextStyle::from((FONT, 14).into_font())
                .color(&RGBColor(110, 110, 110))
                .pos(Pos::new(HPos::Left, VPos::Bottom)),
        ))
        .plot("drawing label")?;
    }
    let mut legend = Vec::new();
    for (k, (name, v)) in sorted.iter().enumerate() {
        let color = vehicle_color(k);
        let n = v.len();
        if n == 0 {
            legend.push(LegendItem::line(
                format!("{name}\n(no samples)"),
                color,
                3,
                false,
            ));
            continue;
        }
        draw_curve(pa, &Curve::solid(cdf_points(v, MAX_POINTS), color, 3))?;
        legend.push(LegendItem::line(
            format!(
                "{name} (n={n})\np50 {} µs, p99 {} µs",
                fmt_num(quantile(v, 0.5)),
                fmt_num(quantile(v, 0.99))
            ),
            color,
            3,
            false,
        ));
    }
    draw_legend(&side, &legend)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_run::{check_outputs, TempDir};

    #[test]
    fn render_latency_cdfs_writes_valid_files() {
        let tmp = TempDir::new("latency");
        let out = tmp.0.join("bench");
        let mut state = 12345u64;
        let mut rand = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let shm: Vec<f64> = (0..20_000)
            .map(|_| 2.0 + 3.0 * rand().powi(3) * 10.0)
            .collect();
        let udp: Vec<f64> = (0..5_000)
            .map(|_| 40.0 * (1.0 + 4.0 * rand().powi(4)))
            .collect();
        let series = vec![
            ("iceoryx2".to_string(), shm),
            ("udp".to_string(), udp),
            ("empty".to_string(), Vec::new()),
        ];
        let written = render_latency_cdfs(&out, "latency", &series).unwrap();
        check_outputs(&out, &written, &["latency"]);
        let svg = fs::read_to_string(out.join("latency.svg")).unwrap();
        assert!(svg.contains("iceoryx2") && svg.contains("no samples"));
        assert!(render_latency_cdfs(&out, "../escape", &series).is_err());
    }

    #[test]
    fn samples_are_floored_sorted_and_stripped_of_non_finite_values() {
        let series = vec![(
            "a".to_string(),
            vec![5.0, f64::NAN, 0.0, 2.0, f64::INFINITY],
        )];
        let sorted = sorted_samples(&series);
        assert_eq!(sorted, vec![("a", vec![FLOOR_US, 2.0, 5.0])]);
    }

    #[test]
    fn quantiles_are_samples_with_that_fraction_at_or_below_them() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&[7.0], 0.99), 7.0);
    }

    #[test]
    fn a_cdf_starts_at_zero_ends_at_one_and_is_bounded_in_points() {
        let v: Vec<f64> = (0..50_000).map(f64::from).collect();
        let pts = cdf_points(&v, MAX_POINTS);
        assert_eq!(pts.len(), MAX_POINTS + 1);
        assert_eq!(pts[0], (0.0, 0.0));
        assert_eq!(pts.last(), Some(&(49_999.0, 1.0)));
        assert!(pts.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1));
        // A single sample: a step from 0 to 1.
        assert_eq!(cdf_points(&[3.0], MAX_POINTS), vec![(3.0, 0.0), (3.0, 1.0)]);
    }
}
