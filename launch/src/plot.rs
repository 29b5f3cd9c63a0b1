//! Plot rendering for Shoal results directories and benchmark latency CDFs.
//!
//! [`render_run`] reads `trajectory.csv`, `formation.csv` and `summary.json` from a
//! results directory and writes 1200x800 PNG and SVG figures into `DIR/plots/`, laid
//! out like the figures of Yang & Zhang, "Geometric Formation Control for AUVs":
//!
//! * `trajectories`: x-y paths, heading triangles and formation outlines every 50 s
//!   (Fig. 2 / Fig. 6), the desired centre path and fault/recovery event markers;
//! * `velocities`: surge u and sway v against time (Fig. 3);
//! * `heading`: yaw psi against desired yaw psi_d, and yaw rate r (Fig. 4);
//! * `shape`: the desired formation with its Jacobi vectors (Fig. 1 / Fig. 5);
//! * `errors`: shape and centre error on a log scale, with event lines;
//! * `inputs`: surge force and yaw moment with the actuator limits.
//!
//! [`render_latency_cdfs`] draws one latency CDF per transport for the benchmarks.
//!
//! Text uses a bundled DejaVu Sans (`assets/DejaVuSans.ttf`, registered with plotters'
//! `ab_glyph` font backend), so rendering needs no system fonts. Long series are
//! decimated (at most about 2000 points each), and every output file is written
//! under a temporary name and renamed into place, so an interrupted run never leaves a
//! file that looks complete.

use std::collections::BTreeMap;
use std::fmt::Display;
use std::fs;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Once;

use anyhow::{anyhow, bail, Context, Result};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::Deserialize;

/// Width of every figure in pixels.
const WIDTH: u32 = 1200;
/// Height of every figure in pixels.
const HEIGHT: u32 = 800;
/// Upper bound on the points drawn per series (longer series are decimated).
const MAX_POINTS: usize = 2000;
/// Simulation time between heading markers / formation outlines on the trajectories plot.
const MARKER_PERIOD_S: f64 = 50.0;
/// Values at or below zero are clamped to this floor on log-scale axes.
const LOG_FLOOR: f64 = 1e-16;
/// Font family name the bundled font is registered under (plotters' default family).
const FONT: &str = "sans-serif";
/// Width of the legend column on the right of every figure.
const LEGEND_W: u32 = 250;
const TITLE_SIZE: u32 = 26;
const TICK_SIZE: u32 = 15;
const DESC_SIZE: u32 = 18;
const LEGEND_SIZE: u32 = 15;

static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static FONT_INIT: Once = Once::new();
static FONT_OK: AtomicBool = AtomicBool::new(false);
static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Vehicle colours (matplotlib's tab10), indexed by the vehicle's rank in id order.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
const GRID_LIGHT: RGBColor = RGBColor(242, 242, 242);
const GRID_BOLD: RGBColor = RGBColor(215, 215, 215);
const OUTLINE_GREY: RGBColor = RGBColor(150, 150, 150);
const LIMIT_RED: RGBColor = RGBColor(200, 30, 30);

fn vehicle_color(rank: usize) -> RGBColor {
    PALETTE[rank % PALETTE.len()]
}

/// Registers the bundled font with plotters exactly once.
fn ensure_font() -> Result<()> {
    FONT_INIT.call_once(|| {
        let ok = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok();
        FONT_OK.store(ok, Ordering::SeqCst);
    });
    if FONT_OK.load(Ordering::SeqCst) {
        Ok(())
    } else {
        bail!("the bundled font assets/DejaVuSans.ttf could not be parsed")
    }
}

/// Converts plotters' errors (which are generic over the backend) into anyhow errors.
trait PlotResult<T> {
    fn plot(self, what: &str) -> Result<T>;
}

impl<T, E: Display> PlotResult<T> for std::result::Result<T, E> {
    fn plot(self, what: &str) -> Result<T> {
        self.map_err(|e| anyhow!("{what}: {e}"))
    }
}

// ---------------------------------------------------------------------------------------
// Input parsing
// ---------------------------------------------------------------------------------------

/// Selected numeric columns of a CSV file, with the file line of every row.
struct Table {
    cols: Vec<Vec<f64>>,
    lines: Vec<usize>,
}

/// Reads `path`, a CSV file with a header line, returning the `required` columns in that
/// order. Errors name the file and the offending line.
fn read_csv(path: &Path, required: &[&str]) -> Result<Table> {
    let name = path.display();
    let text = fs::read_to_string(path).with_context(|| format!("cannot read {name}"))?;
    // Only newline-terminated lines are complete; a non-empty tail means the writer was
    // interrupted mid-row.
    let (complete, tail) = match text.rfind('\n') {
        Some(p) => (&text[..=p], &text[p + 1..]),
        None => ("", text.as_str()),
    };
    if !tail.trim().is_empty() {
        let line = complete.matches('\n').count() + 1;
        bail!("{name}: line {line}: incomplete last line (no newline at end; file truncated?)");
    }
    let mut lines = complete.split_terminator('\n');
    let header_line = lines.next().unwrap_or("").trim_end_matches('\r');
    if header_line.trim().is_empty() {
        bail!("{name}: line 1: missing header line (file is empty)");
    }
    let header: Vec<&str> = header_line.split(',').map(str::trim).collect();
    let mut want: Vec<Option<usize>> = vec![None; header.len()];
    for (slot, col) in required.iter().enumerate() {
        let pos = header.iter().position(|h| h == col).ok_or_else(|| {
            anyhow!(
                "{name}: line 1: header has no column `{col}` (header missing?): `{header_line}`"
            )
        })?;
        want[pos] = Some(slot);
    }
    let n_fields = header.len();
    let guess_rows = complete.len() / (n_fields * 6).max(1);
    let mut cols: Vec<Vec<f64>> = (0..required.len())
        .map(|_| Vec::with_capacity(guess_rows))
        .collect();
    let mut row_lines = Vec::with_capacity(guess_rows);
    for (i, raw) in lines.enumerate() {
        let line_no = i + 2;
        let line = raw.trim_end_matches('\r');
        if line.trim().is_empty() {
            continue;
        }
        let mut count = 0;
        for (j, field) in line.split(',').enumerate() {
            count += 1;
            if let Some(Some(slot)) = want.get(j) {
                let v: f64 = field.trim().parse().map_err(|_| {
                    anyhow!(
                        "{name}: line {line_no}: column `{}`: cannot parse `{field}` as a number",
                        required[*slot]
                    )
                })?;
                cols[*slot].push(v);
            }
        }
        if count != n_fields {
            bail!("{name}: line {line_no}: expected {n_fields} fields, found {count} (truncated row?)");
        }
        row_lines.push(line_no);
    }
    if row_lines.is_empty() {
        bail!("{name}: no data rows after the header");
    }
    Ok(Table {
        cols,
        lines: row_lines,
    })
}

/// One vehicle's time series from `trajectory.csv`, sorted by time.
#[derive(Default)]
struct Vehicle {
    id: u32,
    t: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    psi: Vec<f64>,
    u: Vec<f64>,
    v: Vec<f64>,
    r: Vec<f64>,
    tau_x: Vec<f64>,
    tau_psi: Vec<f64>,
    psi_d: Vec<f64>,
}

impl Vehicle {
    /// Index of the sample nearest to time `t`.
    fn nearest(&self, t: f64) -> usize {
        nearest_index(&self.t, t)
    }
}

/// Index of the entry of the sorted, non-empty slice `ts` nearest to `t` (0 if empty).
fn nearest_index(ts: &[f64], t: f64) -> usize {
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

const TRAJ_COLS: [&str; 11] = [
    "t", "id", "x", "y", "psi", "u", "v", "r", "tau_x", "tau_psi", "psi_d",
];

fn read_trajectory(path: &Path) -> Result<Vec<Vehicle>> {
    let table = read_csv(path, &TRAJ_COLS)?;
    let c = &table.cols;
    let mut by_id: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (row, &id) in c[1].iter().enumerate() {
        if !(id >= 0.0 && id.fract() == 0.0 && id <= f64::from(u32::MAX)) {
            bail!(
                "{}: line {}: column `id`: `{id}` is not a vehicle id",
                path.display(),
                table.lines[row]
            );
        }
        // The check above makes the cast exact.
        by_id.entry(id as u32).or_default().push(row);
    }
    let mut vehicles = Vec::with_capacity(by_id.len());
    for (id, mut rows) in by_id {
        if rows.windows(2).any(|w| c[0][w[1]] < c[0][w[0]]) {
            rows.sort_by(|&a, &b| c[0][a].total_cmp(&c[0][b]));
        }
        let take = |k: usize| rows.iter().map(|&r| c[k][r]).collect::<Vec<f64>>();
        vehicles.push(Vehicle {
            id,
            t: take(0),
            x: take(2),
            y: take(3),
            psi: take(4),
            u: take(5),
            v: take(6),
            r: take(7),
            tau_x: take(8),
            tau_psi: take(9),
            psi_d: take(10),
        });
    }
    Ok(vehicles)
}

/// Formation-level time series from `formation.csv`.
struct Formation {
    t: Vec<f64>,
    qc_x: Vec<f64>,
    qc_y: Vec<f64>,
    qcd_x: Vec<f64>,
    qcd_y: Vec<f64>,
    shape_error: Vec<f64>,
    center_error: Vec<f64>,
}

fn read_formation(path: &Path) -> Result<Formation> {
    let cols = [
        "t",
        "qc_x",
        "qc_y",
        "qcd_x",
        "qcd_y",
        "shape_error",
        "center_error",
    ];
    let mut table = read_csv(path, &cols)?;
    let t = &table.cols[0];
    if t.windows(2).any(|w| w[1] < w[0]) {
        let mut order: Vec<usize> = (0..t.len()).collect();
        order.sort_by(|&a, &b| t[a].total_cmp(&t[b]));
        for col in &mut table.cols {
            *col = order.iter().map(|&i| col[i]).collect();
        }
    }
    let mut it = table.cols.into_iter();
    let mut next = || it.next().unwrap_or_default();
    Ok(Formation {
        t: next(),
        qc_x: next(),
        qc_y: next(),
        qcd_x: next(),
        qcd_y: next(),
        shape_error: next(),
        center_error: next(),
    })
}

/// The parts of `summary.json` the plots use; everything else is ignored.
#[derive(Deserialize, Default)]
struct Summary {
    #[serde(default)]
    scenario: Option<String>,
    #[serde(default)]
    formation: Option<FormationSummary>,
    #[serde(default)]
    limits: Option<Limits>,
    #[serde(default)]
    events: Option<Vec<Event>>,
}

#[derive(Deserialize, Default)]
struct FormationSummary {
    #[serde(default)]
    jacobi: Option<String>,
    #[serde(default)]
    phi: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    rho_d_m: Option<Vec<[f64; 2]>>,
    #[serde(default)]
    slots_m: Option<Vec<[f64; 2]>>,
}

#[derive(Deserialize, Default)]
struct Limits {
    #[serde(default)]
    max_surge_force_n: Option<f64>,
    #[serde(default)]
    max_yaw_moment_nm: Option<f64>,
}

#[derive(Deserialize, Clone)]
struct Event {
    kind: String,
    t_s: f64,
    #[serde(default)]
    vehicle_id: Option<u32>,
}

fn read_summary(path: &Path) -> Result<Summary> {
    let name = path.display();
    let text = fs::read_to_string(path).with_context(|| format!("cannot read {name}"))?;
    serde_json::from_str(&text).with_context(|| format!("{name}: invalid summary JSON"))
}

/// Everything read from a results directory.
struct Run {
    scenario: String,
    vehicles: Vec<Vehicle>,
    formation: Formation,
    slots: Option<Vec<[f64; 2]>>,
    phi: Vec<Vec<f64>>,
    rho_d: Vec<[f64; 2]>,
    jacobi: Option<String>,
    limit_surge: Option<f64>,
    limit_yaw: Option<f64>,
    events: Vec<Event>,
}

fn load_run(dir: &Path) -> Result<Run> {
    let vehicles = read_trajectory(&dir.join("trajectory.csv"))?;
    let formation = read_formation(&dir.join("formation.csv"))?;
    let summary = read_summary(&dir.join("summary.json"))?;
    let fs = summary.formation.unwrap_or_default();
    let limits = summary.limits.unwrap_or_default();
    let positive = |v: Option<f64>| v.filter(|l| l.is_finite() && *l > 0.0);
    Ok(Run {
        scenario: summary.scenario.unwrap_or_else(|| "run".to_string()),
        vehicles,
        formation,
        slots: fs.slots_m.filter(|s| !s.is_empty()),
        phi: fs.phi.unwrap_or_default(),
        rho_d: fs.rho_d_m.unwrap_or_default(),
        jacobi: fs.jacobi,
        limit_surge: positive(limits.max_surge_force_n),
        limit_yaw: positive(limits.max_yaw_moment_nm),
        events: summary
            .events
            .unwrap_or_default()
            .into_iter()
            .filter(|e| e.t_s.is_finite())
            .collect(),
    })
}

impl Run {
    /// Time span covered by the trajectory (never empty).
    fn time_range(&self) -> Range<f64> {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for v in &self.vehicles {
            if let (Some(a), Some(b)) = (v.t.first(), v.t.last()) {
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

    fn slot_of(&self, id: u32) -> Option<[f64; 2]> {
        let slots = self.slots.as_ref()?;
        let idx = usize::try_from(id).ok()?.checked_sub(1)?;
        slots.get(idx).copied()
    }
}

// ---------------------------------------------------------------------------------------
// Generic helpers: decimation, ranges, number formatting
// ---------------------------------------------------------------------------------------

/// Decimates a time series to at most about `max_points` points, keeping each bucket's
/// minimum and maximum so spikes survive. Non-finite samples are dropped.
fn decimate_minmax(t: &[f64], y: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let n = t.len().min(y.len());
    let finite = |i: usize| t[i].is_finite() && y[i].is_finite();
    if n <= max_points {
        return (0..n)
            .filter(|&i| finite(i))
            .map(|i| (t[i], y[i]))
            .collect();
    }
    let buckets = (max_points / 2).max(1);
    let size = n.div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    let mut start = 0;
    while start < n {
        let end = (start + size).min(n);
        let mut lo: Option<usize> = None;
        let mut hi: Option<usize> = None;
        for i in (start..end).filter(|&i| finite(i)) {
            if lo.is_none_or(|j| y[i] < y[j]) {
                lo = Some(i);
            }
            if hi.is_none_or(|j| y[i] > y[j]) {
                hi = Some(i);
            }
        }
        if let (Some(a), Some(b)) = (lo, hi) {
            let (first, second) = if a <= b { (a, b) } else { (b, a) };
            out.push((t[first], y[first]));
            if second != first {
                out.push((t[second], y[second]));
            }
        }
        start = end;
    }
    out
}

/// Decimates a path by taking every k-th point (keeping the last one).
fn decimate_path(x: &[f64], y: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let n = x.len().min(y.len());
    if n == 0 {
        return Vec::new();
    }
    let stride = n.div_ceil(max_points.max(2) - 1).max(1);
    let mut out: Vec<(f64, f64)> = (0..n)
        .step_by(stride)
        .filter(|&i| x[i].is_finite() && y[i].is_finite())
        .map(|i| (x[i], y[i]))
        .collect();
    let last = n - 1;
    if !last.is_multiple_of(stride) && x[last].is_finite() && y[last].is_finite() {
        out.push((x[last], y[last]));
    }
    out
}

/// Running min/max of finite values.
#[derive(Clone, Copy)]
struct Extent {
    lo: f64,
    hi: f64,
}

impl Extent {
    fn new() -> Self {
        Extent {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }
    fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }
    fn add_all(&mut self, vs: &[f64]) {
        for &v in vs {
            self.add(v);
        }
    }
    fn is_empty(&self) -> bool {
        self.lo > self.hi
    }
    /// The extent with 5 % padding; degenerate extents get a sensible width.
    fn padded(&self) -> Range<f64> {
        if self.is_empty() {
            return -1.0..1.0;
        }
        let span = self.hi - self.lo;
        let scale = self.lo.abs().max(self.hi.abs());
        if span <= (scale * 1e-6).max(1e-9) {
            let mid = 0.5 * (self.lo + self.hi);
            let half = (0.1 * scale).max(0.5);
            return (mid - half)..(mid + half);
        }
        (self.lo - 0.05 * span)..(self.hi + 0.05 * span)
    }
}

/// A 2-D bounding box.
#[derive(Clone, Copy)]
struct Bounds {
    x: Extent,
    y: Extent,
}

impl Bounds {
    fn new() -> Self {
        Bounds {
            x: Extent::new(),
            y: Extent::new(),
        }
    }
    fn add(&mut self, x: f64, y: f64) {
        if x.is_finite() && y.is_finite() {
            self.x.add(x);
            self.y.add(y);
        }
    }
}

/// Formats an axis value with at most 3 significant digits, switching to exponent
/// notation for very small or large magnitudes.
fn fmt_num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.1e}");
        return s.replace(".0e", "e");
    }
    let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Formats a tick value on a linear axis spanning `span`: rounding noise near zero
/// shows as 0, and enough decimals are kept to tell neighbouring ticks apart.
fn fmt_tick(v: f64, span: f64) -> String {
    let span = span.abs();
    if span > 0.0 && v.abs() < 1e-9 * span {
        return "0".to_string();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) || span <= 0.0 {
        return fmt_num(v);
    }
    let sig = (2 - a.log10().floor() as i32).max(0);
    let step = (-(span / 10.0).log10().floor() as i32).max(0);
    let decimals = sig.max(step).min(12) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Wraps an angle to (-pi, pi].
fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let w = (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + two_pi
    } else {
        w
    }
}

// ---------------------------------------------------------------------------------------
// Drawing primitives
// ---------------------------------------------------------------------------------------

#[derive(Clone, Copy, PartialEq, Eq)]
enum Shape {
    Circle,
    Square,
    Diamond,
    Cross,
    Star,
    TriangleUp,
    TriangleDown,
}

/// Marker shape, colour and legend label of an event kind.
fn event_style(kind: &str) -> (Shape, RGBColor, String) {
    match kind {
        "fault_injected" => (Shape::Cross, RGBColor(200, 0, 0), "fault injected".into()),
        "fault_detected" => (
            Shape::Diamond,
            RGBColor(255, 140, 0),
            "fault detected".into(),
        ),
        "reconfigured" => (Shape::Square, RGBColor(0, 90, 200), "reconfigured".into()),
        "rejoined" => (Shape::Circle, RGBColor(0, 160, 60), "rejoined".into()),
        "restarted" => (Shape::Star, RGBColor(150, 60, 200), "restarted".into()),
        "safe_mode" => (
            Shape::TriangleDown,
            RGBColor(40, 40, 40),
            "safe mode".into(),
        ),
        other => (
            Shape::TriangleUp,
            RGBColor(120, 120, 120),
            other.replace('_', " "),
        ),
    }
}

/// Vertices (pixel offsets, y down) of a polygonal marker of radius `s`.
fn marker_polygon(shape: Shape, s: i32) -> Vec<(i32, i32)> {
    match shape {
        Shape::Square => vec![(-s, -s), (s, -s), (s, s), (-s, s)],
        Shape::Diamond => vec![(0, -s - 1), (s + 1, 0), (0, s + 1), (-s - 1, 0)],
        Shape::TriangleUp => vec![(0, -s - 1), (s + 1, s), (-s - 1, s)],
        Shape::TriangleDown => vec![(0, s + 1), (s + 1, -s), (-s - 1, -s)],
        Shape::Star => (0..10)
            .map(|k| {
                let rad = if k % 2 == 0 {
                    f64::from(s) * 1.5
                } else {
                    f64::from(s) * 0.6
                };
                let a = -std::f64::consts::FRAC_PI_2 + f64::from(k) * std::f64::consts::PI / 5.0;
                (
                    (rad * a.cos()).round() as i32,
                    (rad * a.sin()).round() as i32,
                )
            })
            .collect(),
        Shape::Circle | Shape::Cross => Vec::new(),
    }
}

/// Draws a pixel-sized marker centred on `at` (in the area's own coordinates).
fn draw_marker<DB, CT>(
    area: &DrawingArea<DB, CT>,
    at: CT::From,
    shape: Shape,
    color: RGBColor,
    s: i32,
) -> Result<()>
where
    DB: DrawingBackend,
    CT: CoordTranslate,
    CT::From: Clone,
{
    let edge = BLACK.stroke_width(1);
    match shape {
        Shape::Circle => area
            .draw(
                &(EmptyElement::at(at)
                    + Circle::new((0, 0), s, color.filled())
                    + Circle::new((0, 0), s, edge)),
            )
            .plot("drawing marker"),
        Shape::Cross => {
            let w = ShapeStyle::from(color).stroke_width(3);
            area.draw(
                &(EmptyElement::at(at)
                    + PathElement::new(vec![(-s, -s), (s, s)], w)
                    + PathElement::new(vec![(-s, s), (s, -s)], w)),
            )
            .plot("drawing marker")
        }
        _ => {
            let pts = marker_polygon(shape, s);
            let mut ring = pts.clone();
            ring.extend(pts.first().copied());
            area.draw(
                &(EmptyElement::at(at)
                    + Polygon::new(pts, color.filled())
                    + PathElement::new(ring, edge)),
            )
            .plot("drawing marker")
        }
    }
}

/// A line in data coordinates.
struct Curve {
    pts: Vec<(f64, f64)>,
    color: RGBColor,
    width: u32,
    dashed: bool,
}

impl Curve {
    fn solid(pts: Vec<(f64, f64)>, color: RGBColor, width: u32) -> Self {
        Curve {
            pts,
            color,
            width,
            dashed: false,
        }
    }
    fn dashed(pts: Vec<(f64, f64)>, color: RGBColor, width: u32) -> Self {
        Curve {
            pts,
            color,
            width,
            dashed: true,
        }
    }
}

fn draw_curve<DB, CT>(area: &DrawingArea<DB, CT>, c: &Curve) -> Result<()>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    if c.pts.len() < 2 {
        return Ok(());
    }
    let style = ShapeStyle::from(c.color).stroke_width(c.width);
    if c.dashed {
        area.draw(&DashedPathElement::new(c.pts.iter().copied(), 9, 6, style))
            .plot("drawing dashed line")
    } else {
        area.draw(&PathElement::new(c.pts.clone(), style))
            .plot("drawing line")
    }
}

/// What a legend entry shows next to its label.
enum Glyph {
    Line {
        color: RGBColor,
        width: u32,
        dashed: bool,
    },
    Marker(Shape, RGBColor),
    /// A heading triangle pointing right.
    Heading(RGBColor),
    /// An arrow pointing right.
    Arrow(RGBColor),
    /// A note without a symbol.
    Blank,
}

struct LegendItem {
    label: String,
    glyph: Glyph,
}

impl LegendItem {
    fn line(label: impl Into<String>, color: RGBColor, width: u32, dashed: bool) -> Self {
        LegendItem {
            label: label.into(),
            glyph: Glyph::Line {
                color,
                width,
                dashed,
            },
        }
    }
    fn new(label: impl Into<String>, glyph: Glyph) -> Self {
        LegendItem {
            label: label.into(),
            glyph,
        }
    }
}

/// Draws a framed legend at the top of `area` (a pixel-coordinate column). Labels may
/// contain `\n` for extra lines.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    items: &[LegendItem],
) -> Result<()> {
    if items.is_empty() {
        return Ok(());
    }
    let (w, _) = area.dim_in_pixel();
    let w = i32::try_from(w).unwrap_or(i32::MAX);
    let line_h = 20;
    let gap = 8;
    let x0 = 6;
    let y0 = 12;
    let total: i32 = items
        .iter()
        .map(|it| it.label.lines().count().max(1) as i32 * line_h + gap)
        .sum::<i32>()
        + gap;
    area.draw(&Rectangle::new(
        [(x0, y0), (w - 10, y0 + total)],
        RGBColor(252, 252, 252).filled(),
    ))
    .plot("drawing legend")?;
    area.draw(&Rectangle::new(
        [(x0, y0), (w - 10, y0 + total)],
        GRID_BOLD.stroke_width(1),
    ))
    .plot("drawing legend")?;
    let text = TextStyle::from((FONT, LEGEND_SIZE).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let gx0 = x0 + 10;
    let gx1 = x0 + 42;
    let gmid = (gx0 + gx1) / 2;
    let mut y = y0 + gap;
    for item in items {
        let cy = y + line_h / 2;
        match &item.glyph {
            Glyph::Line {
                color,
                width,
                dashed,
            } => {
                let style = ShapeStyle::from(*color).stroke_width(*width);
                if *dashed {
                    area.draw(&DashedPathElement::new(
                        vec![(gx0, cy), (gx1, cy)],
                        7,
                        4,
                        style,
                    ))
                    .plot("drawing legend")?;
                } else {
                    area.draw(&PathElement::new(vec![(gx0, cy), (gx1, cy)], style))
                        .plot("drawing legend")?;
                }
            }
            Glyph::Marker(shape, color) => draw_marker(area, (gmid, cy), *shape, *color, 6)?,
            Glyph::Heading(color) => {
                let pts = vec![(gmid + 10, cy), (gmid - 7, cy - 6), (gmid - 7, cy + 6)];
                let mut ring = pts.clone();
                ring.push(pts[0]);
                area.draw(&Polygon::new(pts, color.filled()))
                    .plot("drawing legend")?;
                area.draw(&PathElement::new(ring, BLACK.stroke_width(1)))
                    .plot("drawing legend")?;
            }
            Glyph::Arrow(color) => {
                let style = ShapeStyle::from(*color).stroke_width(2);
                area.draw(&PathElement::new(vec![(gx0, cy), (gx1 - 8, cy)], style))
                    .plot("drawing legend")?;
                area.draw(&Polygon::new(
                    vec![(gx1, cy), (gx1 - 10, cy - 5), (gx1 - 10, cy + 5)],
                    color.filled(),
                ))
                .plot("drawing legend")?;
            }
            Glyph::Blank => {}
        }
        for (k, l) in item.label.lines().enumerate() {
            area.draw(&Text::new(
                l.to_string(),
                (gx1 + 10, cy + k as i32 * line_h),
                text.clone(),
            ))
            .plot("drawing legend")?;
        }
        y += item.label.lines().count().max(1) as i32 * line_h + gap;
    }
    Ok(())
}

/// Fills the background, draws the title and splits off the legend column.
fn frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<(DrawingArea<DB, Shift>, DrawingArea<DB, Shift>)> {
    root.fill(&WHITE).plot("filling background")?;
    let (band, body) = root.split_vertically(52);
    let style = TextStyle::from((FONT, TITLE_SIZE).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    let (w, _) = band.dim_in_pixel();
    let cx = i32::try_from(w / 2).unwrap_or(0);
    band.draw(&Text::new(title.to_string(), (cx, 28), style))
        .plot("drawing title")?;
    let (main, side) = body.split_horizontally(WIDTH - LEGEND_W);
    Ok((main, side))
}

type Chart2d<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Builds a linear chart on `area` with the standard label areas.
fn linear_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    x: Range<f64>,
    y: Range<f64>,
) -> Result<Chart2d<'a, DB>> {
    ChartBuilder::on(area)
        .margin_top(10)
        .margin_bottom(5)
        .margin_left(10)
        .margin_right(30)
        .x_label_area_size(50)
        .y_label_area_size(85)
        .build_cartesian_2d(x, y)
        .plot("building chart")
}

/// Widths of a linear chart's x and y ranges.
fn span_of<DB: DrawingBackend>(chart: &Chart2d<'_, DB>) -> (f64, f64) {
    let (x, y) = (chart.x_range(), chart.y_range());
    (x.end - x.start, y.end - y.start)
}

/// Builds a chart whose ranges cover `b` with the same metres per pixel on both axes.
fn equal_aspect_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    b: Bounds,
    pad_frac: f64,
) -> Result<Chart2d<'a, DB>> {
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
    let scale = (dx / w).max(dy / h) * (1.0 + 2.0 * pad_frac);
    let (hx, hy) = (0.5 * scale * w, 0.5 * scale * h);
    linear_chart(area, (cx - hx)..(cx + hx), (cy - hy)..(cy + hy))
}

/// Draws the standard mesh (axes, grid, tick labels) of a chart.
macro_rules! mesh {
    ($chart:expr, $x_desc:expr, $y_desc:expr) => {
        $chart
            .configure_mesh()
            .x_desc($x_desc)
            .y_desc($y_desc)
            .label_style((FONT, TICK_SIZE))
            .axis_desc_style((FONT, DESC_SIZE))
            .light_line_style(GRID_LIGHT)
            .bold_line_style(GRID_BOLD)
    };
}

/// One panel of a time-series figure.
struct Panel {
    y_desc: String,
    curves: Vec<Curve>,
    /// Horizontal dashed reference lines (e.g. actuator limits).
    hlines: Vec<f64>,
}

/// Draws stacked time-series panels sharing the x (time) axis.
fn draw_time_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    t_range: Range<f64>,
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
        let (xs, ys) = (t_range.end - t_range.start, y_range.end - y_range.start);
        let mut chart = linear_chart(area, t_range.clone(), y_range)?;
        mesh!(chart, "time t [s]", panel.y_desc.as_str())
            .x_label_formatter(&|v| fmt_tick(*v, xs))
            .y_label_formatter(&|v| fmt_tick(*v, ys))
            .draw()
            .plot("drawing axes")?;
        let pa = chart.plotting_area();
        for &h in &panel.hlines {
            let line = vec![(t_range.start, h), (t_range.end, h)];
            draw_curve(pa, &Curve::dashed(line, LIMIT_RED, 2))?;
        }
        for c in &panel.curves {
            draw_curve(pa, c)?;
        }
    }
    draw_legend(&side, legend)
}

fn vehicle_legend(run: &Run) -> Vec<LegendItem> {
    run.vehicles
        .iter()
        .enumerate()
        .map(|(k, v)| LegendItem::line(format!("vehicle {}", v.id), vehicle_color(k), 3, false))
        .collect()
}

// ---------------------------------------------------------------------------------------
// The figures
// ---------------------------------------------------------------------------------------

enum Figure<'a> {
    Trajectories(&'a Run),
    Velocities(&'a Run),
    Heading(&'a Run),
    Shape(&'a Run),
    Errors(&'a Run),
    Inputs(&'a Run),
    Latency {
        title: &'a str,
        series: &'a [(String, Vec<f64>)],
    },
}

impl Figure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        match self {
            Figure::Trajectories(run) => draw_trajectories(root, run),
            Figure::Velocities(run) => draw_velocities(root, run),
            Figure::Heading(run) => draw_heading(root, run),
            Figure::Shape(run) => draw_shape(root, run),
            Figure::Errors(run) => draw_errors(root, run),
            Figure::Inputs(run) => draw_inputs(root, run),
            Figure::Latency { title, series } => draw_latency(root, title, series),
        }
    }
}

/// Times of the heading markers: every [`MARKER_PERIOD_S`] from the start.
fn marker_times(t: Range<f64>) -> Vec<f64> {
    let first = (t.start / MARKER_PERIOD_S).ceil() * MARKER_PERIOD_S;
    let mut out = Vec::new();
    let mut k = 0.0;
    while first + k * MARKER_PERIOD_S <= t.end + 1e-9 && out.len() < 1000 {
        out.push(first + k * MARKER_PERIOD_S);
        k += 1.0;
    }
    out
}

/// Vehicle positions at time `t`, ordered around the formation for drawing its outline:
/// by the angle of each vehicle's slot, or (without slots) by its angle about the
/// vehicles' centroid.
fn outline_at(run: &Run, t: f64) -> Vec<(f64, f64)> {
    let pos: Vec<(u32, f64, f64)> = run
        .vehicles
        .iter()
        .filter(|v| !v.t.is_empty())
        .map(|v| {
            let i = v.nearest(t);
            (v.id, v.x[i], v.y[i])
        })
        .collect();
    let n = pos.len().max(1) as f64;
    let cx = pos.iter().map(|p| p.1).sum::<f64>() / n;
    let cy = pos.iter().map(|p| p.2).sum::<f64>() / n;
    let mut keyed: Vec<(f64, (f64, f64))> = pos
        .iter()
        .map(|&(id, x, y)| {
            let angle = match run.slot_of(id) {
                Some([sx, sy]) if run.vehicles.iter().all(|v| run.slot_of(v.id).is_some()) => {
                    sy.atan2(sx)
                }
                _ => (y - cy).atan2(x - cx),
            };
            (angle, (x, y))
        })
        .collect();
    keyed.sort_by(|a, b| a.0.total_cmp(&b.0));
    keyed.into_iter().map(|k| k.1).collect()
}

fn draw_trajectories<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &Run) -> Result<()> {
    let title = format!(
        "{}: vehicle trajectories (heading markers every {} s)",
        run.scenario, MARKER_PERIOD_S
    );
    let (main, side) = frame(root, &title)?;
    let f = &run.formation;
    let mut b = Bounds::new();
    for v in &run.vehicles {
        for i in 0..v.x.len() {
            b.add(v.x[i], v.y[i]);
        }
    }
    for i in 0..f.qcd_x.len() {
        b.add(f.qcd_x[i], f.qcd_y[i]);
    }
    let mut chart = equal_aspect_chart(&main, b, 0.04)?;
    let (xs, ys) = span_of(&chart);
    mesh!(chart, "x [m]", "y [m]")
        .x_label_formatter(&|v| fmt_tick(*v, xs))
        .y_label_formatter(&|v| fmt_tick(*v, ys))
        .draw()
        .plot("drawing axes")?;
    let xr = chart.x_range();
    let yr = chart.y_range();
    let extent = (xr.end - xr.start).max(yr.end - yr.start);
    let pa = chart.plotting_area();
    let mut legend = vehicle_legend(run);
    let t_range = run.time_range();
    let times = marker_times(t_range);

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
    let qcd = decimate_path(&f.qcd_x, &f.qcd_y, MAX_POINTS);
    if qcd.len() >= 2 {
        draw_curve(pa, &Curve::dashed(qcd, BLACK, 1))?;
        legend.push(LegendItem::line("desired centre q_cd", BLACK, 1, true));
    }
    // Vehicle paths.
    for (k, v) in run.vehicles.iter().enumerate() {
        let pts = decimate_path(&v.x, &v.y, MAX_POINTS);
        draw_curve(pa, &Curve::solid(pts, vehicle_color(k), 2))?;
    }
    // Heading triangles.
    let len = 0.02 * extent;
    for (k, v) in run.vehicles.iter().enumerate() {
        if v.t.is_empty() {
            continue;
        }
        for &t in &times {
            let i = v.nearest(t);
            let (x, y, psi) = (v.x[i], v.y[i], v.psi[i]);
            if !(x.is_finite() && y.is_finite() && psi.is_finite()) {
                continue;
            }
            let (s, c) = psi.sin_cos();
            let pt = |a: f64, l: f64| (x + len * (a * c - l * s), y + len * (a * s + l * c));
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
    // Events at the involved vehicle's position (formation centre if none).
    let mut kinds_seen: Vec<String> = Vec::new();
    for e in &run.events {
        let pos = match e
            .vehicle_id
            .and_then(|id| run.vehicles.iter().find(|v| v.id == id && !v.t.is_empty()))
        {
            Some(v) => {
                let i = v.nearest(e.t_s);
                Some((v.x[i], v.y[i]))
            }
            None if !f.t.is_empty() => {
                let i = nearest_index(&f.t, e.t_s);
                Some((f.qc_x[i], f.qc_y[i]))
            }
            None => None,
        };
        let (shape, color, _) = event_style(&e.kind);
        if let Some((x, y)) = pos.filter(|p| p.0.is_finite() && p.1.is_finite()) {
            draw_marker(pa, (x, y), shape, color, 7)?;
            if !kinds_seen.contains(&e.kind) {
                kinds_seen.push(e.kind.clone());
            }
        }
    }
    for kind in &kinds_seen {
        let (shape, color, label) = event_style(kind);
        legend.push(LegendItem::new(label, Glyph::Marker(shape, color)));
    }
    draw_legend(&side, &legend)
}

fn draw_velocities<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &Run) -> Result<()> {
    let series = |get: fn(&Vehicle) -> &[f64]| -> Vec<Curve> {
        run.vehicles
            .iter()
            .enumerate()
            .map(|(k, v)| {
                Curve::solid(
                    decimate_minmax(&v.t, get(v), MAX_POINTS),
                    vehicle_color(k),
                    2,
                )
            })
            .collect()
    };
    let panels = [
        Panel {
            y_desc: "surge u [m/s]".into(),
            curves: series(|v| &v.u),
            hlines: Vec::new(),
        },
        Panel {
            y_desc: "sway v [m/s]".into(),
            curves: series(|v| &v.v),
            hlines: Vec::new(),
        },
    ];
    let title = format!("{}: surge and sway velocities", run.scenario);
    draw_time_panels(
        root,
        &title,
        run.time_range(),
        &panels,
        &vehicle_legend(run),
    )
}

fn draw_heading<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &Run) -> Result<()> {
    let mut yaw = Vec::new();
    let mut rate = Vec::new();
    for (k, v) in run.vehicles.iter().enumerate() {
        let color = vehicle_color(k);
        // Show psi_d on the same branch as psi so a wrapped/unwrapped mismatch does
        // not look like a 2*pi heading error.
        let psi_d: Vec<f64> = v
            .psi
            .iter()
            .zip(&v.psi_d)
            .map(|(p, d)| p + wrap_pi(d - p))
            .collect();
        yaw.push(Curve::solid(
            decimate_minmax(&v.t, &v.psi, MAX_POINTS),
            color,
            2,
        ));
        yaw.push(Curve::dashed(
            decimate_minmax(&v.t, &psi_d, MAX_POINTS),
            color,
            2,
        ));
        rate.push(Curve::solid(
            decimate_minmax(&v.t, &v.r, MAX_POINTS),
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
    draw_time_panels(root, &title, run.time_range(), &panels, &legend)
}

fn draw_inputs<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &Run) -> Result<()> {
    let series = |get: fn(&Vehicle) -> &[f64]| -> (Vec<Curve>, f64) {
        let mut peak: f64 = 0.0;
        let curves = run
            .vehicles
            .iter()
            .enumerate()
            .map(|(k, v)| {
                for &x in get(v) {
                    if x.is_finite() {
                        peak = peak.max(x.abs());
                    }
                }
                Curve::solid(
                    decimate_minmax(&v.t, get(v), MAX_POINTS),
                    vehicle_color(k),
                    2,
                )
            })
            .collect();
        (curves, peak)
    };
    let mut legend = vehicle_legend(run);
    let mut limit_lines = |limit: Option<f64>, peak: f64, what: &str, unit: &str| -> Vec<f64> {
        match limit {
            // A limit far above the data would squash the curves: mention it only.
            Some(l) if l <= 3.0 * peak || peak == 0.0 => {
                legend.push(LegendItem::line(
                    format!("{what} limit ±{} {unit}", fmt_num(l)),
                    LIMIT_RED,
                    2,
                    true,
                ));
                vec![l, -l]
            }
            Some(l) => {
                legend.push(LegendItem::line(
                    format!("{what} limit ±{} {unit}\n(off scale)", fmt_num(l)),
                    LIMIT_RED,
                    2,
                    true,
                ));
                Vec::new()
            }
            None => Vec::new(),
        }
    };
    let (surge, surge_peak) = series(|v| &v.tau_x);
    let (yaw, yaw_peak) = series(|v| &v.tau_psi);
    let surge_h = limit_lines(run.limit_surge, surge_peak, "τ_x", "N");
    let yaw_h = limit_lines(run.limit_yaw, yaw_peak, "τ_ψ", "N·m");
    let panels = [
        Panel {
            y_desc: "surge force τ_x [N]".into(),
            curves: surge,
            hlines: surge_h,
        },
        Panel {
            y_desc: "yaw moment τ_ψ [N·m]".into(),
            curves: yaw,
            hlines: yaw_h,
        },
    ];
    let title = format!("{}: control inputs", run.scenario);
    draw_time_panels(root, &title, run.time_range(), &panels, &legend)
}

/// Jacobi vector arrow of one shape row of Phi, in slot coordinates.
struct JacobiArrow {
    row: usize,
    from: (f64, f64),
    to: (f64, f64),
}

/// For each shape row of `phi` (a row with both positive and negative weights), the
/// arrow from the weighted mean of the negatively weighted slots to the weighted mean
/// of the positively weighted ones.
fn jacobi_arrows(phi: &[Vec<f64>], slots: &[[f64; 2]]) -> Vec<JacobiArrow> {
    let mut out = Vec::new();
    for (row, w) in phi.iter().enumerate() {
        let mean = |positive: bool| -> Option<(f64, f64)> {
            let mut acc = (0.0, 0.0, 0.0);
            for (j, &wj) in w.iter().enumerate() {
                let take = if positive { wj > 1e-12 } else { wj < -1e-12 };
                if let (true, Some(s)) = (take, slots.get(j)) {
                    let a = wj.abs();
                    acc = (acc.0 + a * s[0], acc.1 + a * s[1], acc.2 + a);
                }
            }
            (acc.2 > 0.0).then(|| (acc.0 / acc.2, acc.1 / acc.2))
        };
        if let (Some(from), Some(to)) = (mean(false), mean(true)) {
            out.push(JacobiArrow { row, from, to });
        }
    }
    out
}

fn draw_shape<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &Run) -> Result<()> {
    let slots = run.slots.clone().unwrap_or_default();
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
    mesh!(
        chart,
        "x relative to formation centre [m]",
        "y relative to centre [m]"
    )
    .x_label_formatter(&|v| fmt_tick(*v, xs))
    .y_label_formatter(&|v| fmt_tick(*v, ys))
    .draw()
    .plot("drawing axes")?;
    let xr = chart.x_range();
    let yr = chart.y_range();
    let extent = (xr.end - xr.start).max(yr.end - yr.start);
    let pa = chart.plotting_area();
    let mut legend = Vec::new();

    // Outline through the slots ordered by angle.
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

    // Jacobi arrows.
    let label_style =
        TextStyle::from((FONT, 17).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    let head = 0.035 * extent;
    let tiny = 1e-6 * extent.max(1e-9);
    // Zero-length vectors (both weighted means coincide), grouped by location.
    // (location, [(label, colour)]) of each group.
    type ZeroGroup = ((f64, f64), Vec<(String, RGBColor)>);
    let mut zero_groups: Vec<ZeroGroup> = Vec::new();
    for (k, a) in arrows.iter().enumerate() {
        let color = PALETTE[(k + 3) % PALETTE.len()];
        let (dx, dy) = (a.to.0 - a.from.0, a.to.1 - a.from.1);
        let len = dx.hypot(dy);
        let name = format!("ρ{}", a.row + 1);
        if len < tiny {
            draw_marker(pa, a.to, Shape::Circle, color, 5)?;
            let entry = (format!("{name} = 0"), color);
            match zero_groups
                .iter_mut()
                .find(|g| (g.0 .0 - a.to.0).hypot(g.0 .1 - a.to.1) < tiny)
            {
                Some(g) => g.1.push(entry),
                None => zero_groups.push((a.to, vec![entry])),
            }
        } else {
            let (ux, uy) = (dx / len, dy / len);
            let h = head.min(0.4 * len);
            let base = (a.to.0 - h * ux, a.to.1 - h * uy);
            draw_curve(pa, &Curve::solid(vec![a.from, base], color, 3))?;
            let (px, py) = (-uy, ux);
            let tri = vec![
                a.to,
                (base.0 + 0.4 * h * px, base.1 + 0.4 * h * py),
                (base.0 - 0.4 * h * px, base.1 - 0.4 * h * py),
            ];
            pa.draw(&Polygon::new(tri, color.filled()))
                .plot("drawing arrow")?;
            // Label 70 % of the way along, 18 px to the arrow's left (pixel y is down).
            let at = (a.from.0 + 0.7 * dx, a.from.1 + 0.7 * dy);
            let off = ((18.0 * px).round() as i32, (-18.0 * py).round() as i32);
            pa.draw(
                &(EmptyElement::at(at) + Text::new(name.clone(), off, label_style.color(&color))),
            )
            .plot("drawing label")?;
        }
        let value = run
            .rho_d
            .get(a.row)
            .map(|r| format!(" = ({}, {}) m", fmt_num(r[0]), fmt_num(r[1])))
            .unwrap_or_default();
        legend.push(LegendItem::new(
            format!("Jacobi {name}_d{value}"),
            Glyph::Arrow(color),
        ));
    }
    // Label zero-length vectors in the direction least crowded by arrows and slots.
    for (at, labels) in &zero_groups {
        let mut taken: Vec<f64> = Vec::new();
        let mut add = |p: (f64, f64)| {
            if (p.0 - at.0).hypot(p.1 - at.1) > tiny {
                taken.push((p.1 - at.1).atan2(p.0 - at.0));
            }
        };
        for a in &arrows {
            add(a.from);
            add(a.to);
        }
        for s in &slots {
            add((s[0], s[1]));
        }
        let clearance = |ang: f64| {
            taken
                .iter()
                .map(|&t| wrap_pi(ang - t).abs())
                .fold(std::f64::consts::PI, f64::min)
        };
        let mut best = 0.0;
        for k in 0..24 {
            let ang = f64::from(k) * std::f64::consts::PI / 12.0;
            if clearance(ang) > clearance(best) + 1e-9 {
                best = ang;
            }
        }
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

    // Formation centre and the slots, labelled by vehicle id.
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
    draw_legend(&side, &legend)
}

/// Decade range covering `ext` (positive values) for a log axis.
fn log_range(ext: Extent) -> Range<f64> {
    if ext.is_empty() {
        return LOG_FLOOR..1.0;
    }
    let lo = 10f64.powf(ext.lo.max(LOG_FLOOR).log10().floor());
    let mut hi = 10f64.powf(ext.hi.max(LOG_FLOOR).log10().ceil());
    if hi <= lo {
        hi = lo * 10.0;
    }
    lo..hi
}

fn draw_errors<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &Run) -> Result<()> {
    let f = &run.formation;
    let clamp = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .map(|&x| {
                if x.is_finite() && x > LOG_FLOOR {
                    x
                } else {
                    LOG_FLOOR
                }
            })
            .collect()
    };
    let shape = clamp(&f.shape_error);
    let center = clamp(&f.center_error);
    let clamped = shape.iter().chain(&center).any(|&v| v == LOG_FLOOR);
    let mut ext = Extent::new();
    ext.add_all(&shape);
    ext.add_all(&center);
    let y_range = log_range(ext);
    let mut te = Extent::new();
    te.add_all(&f.t);
    let t_range = if te.is_empty() || te.hi - te.lo < 1e-9 {
        run.time_range()
    } else {
        te.lo..te.hi
    };
    let title = format!("{}: formation shape and centre errors", run.scenario);
    let (main, side) = frame(root, &title)?;
    let mut chart = ChartBuilder::on(&main)
        .margin_top(10)
        .margin_bottom(5)
        .margin_left(10)
        .margin_right(30)
        .x_label_area_size(50)
        .y_label_area_size(85)
        .build_cartesian_2d(t_range.clone(), y_range.clone().log_scale())
        .plot("building chart")?;
    let ts = t_range.end - t_range.start;
    mesh!(chart, "time t [s]", "error [m] (log scale)")
        .x_label_formatter(&|v| fmt_tick(*v, ts))
        .y_label_formatter(&|v| fmt_num(*v))
        .draw()
        .plot("drawing axes")?;
    let pa = chart.plotting_area();
    let mut legend = Vec::new();
    let mut kinds_seen: Vec<String> = Vec::new();
    for e in &run.events {
        if e.t_s < t_range.start || e.t_s > t_range.end {
            continue;
        }
        let (_, color, _) = event_style(&e.kind);
        let line = vec![(e.t_s, y_range.start), (e.t_s, y_range.end)];
        draw_curve(pa, &Curve::dashed(line, color, 2))?;
        if !kinds_seen.contains(&e.kind) {
            kinds_seen.push(e.kind.clone());
        }
    }
    let shape_c = PALETTE[0];
    let center_c = PALETTE[1];
    draw_curve(
        pa,
        &Curve::solid(decimate_minmax(&f.t, &shape, MAX_POINTS), shape_c, 2),
    )?;
    draw_curve(
        pa,
        &Curve::solid(decimate_minmax(&f.t, &center, MAX_POINTS), center_c, 2),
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
    for kind in &kinds_seen {
        let (_, color, label) = event_style(kind);
        legend.push(LegendItem::line(label, color, 2, true));
    }
    if clamped {
        legend.push(LegendItem::new(
            format!("values ≤ 0 are drawn\nat {}", fmt_num(LOG_FLOOR)),
            Glyph::Blank,
        ));
    }
    draw_legend(&side, &legend)
}

fn draw_latency<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    series: &[(String, Vec<f64>)],
) -> Result<()> {
    const FLOOR_US: f64 = 1e-3;
    let sorted: Vec<(&str, Vec<f64>)> = series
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
        .collect();
    let mut ext = Extent::new();
    for (_, v) in &sorted {
        if let (Some(a), Some(b)) = (v.first(), v.last()) {
            ext.add(*a);
            ext.add(*b);
        }
    }
    let x_range = if ext.is_empty() {
        1.0..1000.0
    } else {
        log_range(ext)
    };
    let (main, side) = frame(root, &format!("{title}: latency CDF per transport"))?;
    let mut chart = ChartBuilder::on(&main)
        .margin_top(10)
        .margin_bottom(5)
        .margin_left(10)
        .margin_right(30)
        .x_label_area_size(50)
        .y_label_area_size(85)
        .build_cartesian_2d(x_range.clone().log_scale(), 0.0..1.02)
        .plot("building chart")?;
    mesh!(
        chart,
        "latency [µs] (log scale)",
        "fraction of samples ≤ latency"
    )
    .x_label_formatter(&|v| fmt_num(*v))
    .y_label_formatter(&|v| fmt_tick(*v, 1.0))
    .draw()
    .plot("drawing axes")?;
    let pa = chart.plotting_area();
    for q in [0.5, 0.99] {
        let line = vec![(x_range.start, q), (x_range.end, q)];
        draw_curve(pa, &Curve::dashed(line, RGBColor(170, 170, 170), 1))?;
        pa.draw(&Text::new(
            format!("p{}", (q * 100.0).round()),
            (x_range.start * 1.15, q + 0.008),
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
        let quant = |q: f64| v[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        let m = MAX_POINTS.min(n);
        let mut pts = vec![(v[0], 0.0)];
        for j in 0..m {
            let i = if m > 1 { j * (n - 1) / (m - 1) } else { 0 };
            pts.push((v[i], (i + 1) as f64 / n as f64));
        }
        draw_curve(pa, &Curve::solid(pts, color, 3))?;
        legend.push(LegendItem::line(
            format!(
                "{name} (n={n})\np50 {} µs, p99 {} µs",
                fmt_num(quant(0.5)),
                fmt_num(quant(0.99))
            ),
            color,
            3,
            false,
        ));
    }
    draw_legend(&side, &legend)
}

// ---------------------------------------------------------------------------------------
// Output
// ---------------------------------------------------------------------------------------

fn tmp_path(dir: &Path, name: &str, ext: &str) -> PathBuf {
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    // The bitmap encoder picks the format from the extension, so keep it last.
    dir.join(format!(".{name}.tmp-{}-{n}.{ext}", std::process::id()))
}

/// Renders `fig` to `out_dir/NAME.png` and `out_dir/NAME.svg` via temporary files.
fn write_figure(out_dir: &Path, name: &str, fig: &Figure<'_>) -> Result<Vec<PathBuf>> {
    let png = out_dir.join(format!("{name}.png"));
    let svg = out_dir.join(format!("{name}.svg"));

    let tmp = tmp_path(out_dir, name, "png");
    let res = (|| {
        let root = BitMapBackend::new(&tmp, (WIDTH, HEIGHT)).into_drawing_area();
        fig.draw(&root)?;
        root.present().plot("encoding PNG")
    })();
    let res = res.and_then(|()| {
        fs::rename(&tmp, &png).with_context(|| format!("cannot move PNG into {}", png.display()))
    });
    if let Err(e) = res {
        let _ = fs::remove_file(&tmp);
        return Err(e.context(format!("rendering {}", png.display())));
    }

    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (WIDTH, HEIGHT)).into_drawing_area();
        fig.draw(&root)
            .and_then(|()| root.present().plot("finishing SVG"))
            .with_context(|| format!("rendering {}", svg.display()))?;
    }
    let tmp = tmp_path(out_dir, name, "svg");
    let res = fs::write(&tmp, text.as_bytes())
        .with_context(|| format!("cannot write {}", tmp.display()))
        .and_then(|()| {
            fs::rename(&tmp, &svg)
                .with_context(|| format!("cannot move SVG into {}", svg.display()))
        });
    if let Err(e) = res {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(vec![png, svg])
}

/// Reads `DIR/trajectory.csv`, `DIR/formation.csv` and `DIR/summary.json` and writes the
/// trajectories, velocities, heading, shape, errors and inputs figures as PNG and SVG to
/// `DIR/plots/`. Returns the paths written. The shape figure is skipped when the summary
/// has no formation slots.
pub fn render_run(dir: &Path) -> Result<Vec<PathBuf>> {
    ensure_font()?;
    let run = load_run(dir)?;
    let out = dir.join("plots");
    fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut figures = vec![
        ("trajectories", Figure::Trajectories(&run)),
        ("velocities", Figure::Velocities(&run)),
        ("heading", Figure::Heading(&run)),
    ];
    if run.slots.is_some() {
        figures.push(("shape", Figure::Shape(&run)));
    }
    figures.push(("errors", Figure::Errors(&run)));
    figures.push(("inputs", Figure::Inputs(&run)));
    let mut written = Vec::new();
    for (name, fig) in &figures {
        written.extend(write_figure(&out, name, fig)?);
    }
    Ok(written)
}

/// Writes `out_dir/NAME.png` and `out_dir/NAME.svg`: one CDF per `(transport, samples)`
/// pair, x = latency in microseconds (log scale), y = fraction of samples <= x.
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
        &Figure::Latency {
            title: name,
            series,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fmt::Write as _;

    /// A unique scratch directory, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> Self {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0);
            let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
            let p = std::env::temp_dir().join(format!(
                "shoal-plot-test-{tag}-{}-{nanos}-{n}",
                std::process::id()
            ));
            fs::create_dir_all(&p).unwrap();
            TempDir(p)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            // Set SHOAL_PLOT_KEEP_TEST_DIRS=1 to keep the rendered plots for inspection.
            if std::env::var_os("SHOAL_PLOT_KEEP_TEST_DIRS").is_some() {
                eprintln!("kept {}", self.0.display());
            } else {
                let _ = fs::remove_dir_all(&self.0);
            }
        }
    }

    struct Synth {
        n: usize,
        duration: f64,
        dt: f64,
        sinusoid: bool,
        events: &'static str,
        limits: &'static str,
    }

    fn slots(n: usize) -> Vec<[f64; 2]> {
        if n == 6 {
            // Paper eq. (54): rho1 = (0, 30), rho2 = (20, 20), rho3 = (-20, 20), rho4 = rho5 = 0.
            let a = 30.0 * std::f64::consts::FRAC_1_SQRT_2;
            let d = 20.0 * std::f64::consts::FRAC_1_SQRT_2;
            vec![[0.0, -a], [0.0, a], [d, d], [-d, -d], [-d, d], [d, -d]]
        } else {
            vec![[-10.0, -5.0], [-10.0, 5.0], [20.0, 0.0]]
        }
    }

    fn phi(n: usize) -> Vec<Vec<f64>> {
        let s2 = std::f64::consts::FRAC_1_SQRT_2;
        if n == 6 {
            vec![
                vec![-s2, s2, 0.0, 0.0, 0.0, 0.0],
                vec![0.0, 0.0, s2, -s2, 0.0, 0.0],
                vec![0.0, 0.0, 0.0, 0.0, s2, -s2],
                vec![-0.5, -0.5, 0.5, 0.5, 0.0, 0.0],
                vec![0.25, 0.25, 0.25, 0.25, -0.5, -0.5],
                vec![1.0 / 6.0; 6],
            ]
        } else {
            let s6 = 1.0 / 6f64.sqrt();
            vec![
                vec![-s2, s2, 0.0],
                vec![-s6, -s6, 2.0 * s6],
                vec![1.0 / 3.0; 3],
            ]
        }
    }

    fn write_run(dir: &Path, s: &Synth) {
        let slots = slots(s.n);
        let steps = (s.duration / s.dt).round() as usize;
        let mut traj = String::from("t,id,x,y,psi,u,v,r,tau_x,tau_psi,psi_d,u1,u2\n");
        let mut form = String::from("t,qc_x,qc_y,qcd_x,qcd_y,");
        for k in 1..s.n {
            write!(form, "rho{k}_err_x,rho{k}_err_y,").unwrap();
        }
        form.push_str("shape_error,center_error\n");
        for step in 0..=steps {
            let t = step as f64 * s.dt;
            let (cx, cy, heading) = if s.sinusoid {
                (t, 30.0 * (0.1 * t).sin(), (3.0 * (0.1 * t).cos()).atan())
            } else {
                (t, 10.0, 0.0)
            };
            let decay = (-0.05 * t).exp();
            let (mut qx, mut qy) = (0.0, 0.0);
            for (i, sl) in slots.iter().enumerate() {
                let phase = i as f64;
                let x = cx + sl[0] + 8.0 * decay * phase.cos();
                let y = cy + sl[1] + 8.0 * decay * phase.sin();
                qx += x / s.n as f64;
                qy += y / s.n as f64;
                // Unwrapped yaw that grows past pi for the sinusoid run.
                let psi = heading
                    + 0.5 * decay * (0.3 * t + phase).sin()
                    + if s.sinusoid {
                        std::f64::consts::TAU
                    } else {
                        0.0
                    };
                writeln!(
                    traj,
                    "{t},{},{x},{y},{psi},{},{},{},{},{},{heading},0,0",
                    i + 1,
                    1.0 + 0.5 * decay * (0.2 * t + phase).cos(),
                    0.3 * decay * (0.4 * t).sin(),
                    0.05 * decay * (0.3 * t + phase).cos(),
                    150.0 * decay * (0.5 * t).cos() + 20.0,
                    30.0 * decay * (0.7 * t + phase).sin(),
                )
                .unwrap();
            }
            write!(form, "{t},{qx},{qy},{cx},{cy},").unwrap();
            for _ in 1..s.n {
                form.push_str("1e-3,-2e-3,");
            }
            let shape_err = if t > 100.0 { 0.0 } else { 10.0 * decay.powi(6) };
            writeln!(
                form,
                "{shape_err},{}",
                ((qx - cx).hypot(qy - cy)).max(1e-12)
            )
            .unwrap();
        }
        fs::write(dir.join("trajectory.csv"), traj).unwrap();
        fs::write(dir.join("formation.csv"), form).unwrap();
        let phi = phi(s.n);
        let rho_d: Vec<[f64; 2]> = phi[..s.n - 1]
            .iter()
            .map(|row| {
                let mut r = [0.0, 0.0];
                for (w, sl) in row.iter().zip(&slots) {
                    r[0] += w * sl[0];
                    r[1] += w * sl[1];
                }
                r
            })
            .collect();
        let summary = format!(
            r#"{{"scenario": "{}", "n_vehicles": {}, "duration_s": {}, "dt_s": {},
               "formation": {{"jacobi": "paper{}", "phi": {:?}, "rho_d_m": {:?}, "slots_m": {:?}}},
               "limits": {}, "extra": {{"ignored": true}}{}}}"#,
            if s.sinusoid { "hexagon" } else { "triangle" },
            s.n,
            s.duration,
            s.dt,
            s.n,
            phi,
            rho_d,
            slots,
            s.limits,
            s.events
        );
        fs::write(dir.join("summary.json"), summary).unwrap();
    }

    const NAMES: [&str; 6] = [
        "trajectories",
        "velocities",
        "heading",
        "shape",
        "errors",
        "inputs",
    ];

    fn check_outputs(dir: &Path, written: &[PathBuf], names: &[&str]) {
        assert_eq!(written.len(), 2 * names.len(), "{written:?}");
        for name in names {
            let png = dir.join(format!("{name}.png"));
            let svg = dir.join(format!("{name}.svg"));
            assert!(written.contains(&png) && written.contains(&svg), "{name}");
            let bytes = fs::read(&png).unwrap();
            assert!(
                bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
                "{name}.png signature"
            );
            assert!(
                bytes.len() > 8 * 1024,
                "{name}.png only {} bytes",
                bytes.len()
            );
            let text = fs::read_to_string(&svg).unwrap();
            assert!(text.contains("<svg"), "{name}.svg");
            assert!(
                text.matches("<text").count() >= 5,
                "{name}.svg has no labels"
            );
            assert!(
                text.contains("<polyline") || text.contains("<path"),
                "{name}.svg has no lines"
            );
        }
        // No temporary files are left behind.
        for entry in fs::read_dir(dir).unwrap() {
            let name = entry.unwrap().file_name();
            assert!(
                !name.to_string_lossy().contains(".tmp-"),
                "{name:?} left over"
            );
        }
    }

    #[test]
    fn render_run_triangle_writes_all_plots() {
        let tmp = TempDir::new("triangle");
        write_run(
            &tmp.0,
            &Synth {
                n: 3,
                duration: 120.0,
                dt: 0.1,
                sinusoid: false,
                events: "",
                limits: r#"{"max_surge_force_n": null, "max_yaw_moment_nm": null}"#,
            },
        );
        let written = render_run(&tmp.0).unwrap();
        check_outputs(&tmp.0.join("plots"), &written, &NAMES);
    }

    #[test]
    fn render_run_hexagon_with_events_and_limits() {
        let tmp = TempDir::new("hexagon");
        write_run(
            &tmp.0,
            &Synth {
                n: 6,
                duration: 200.0,
                dt: 0.1,
                sinusoid: true,
                events: r#", "events": [
                    {"kind": "fault_injected", "t_s": 40.0, "vehicle_id": 3, "detail": "thruster"},
                    {"kind": "fault_detected", "t_s": 42.5, "vehicle_id": 3, "detail": ""},
                    {"kind": "reconfigured", "t_s": 45.0, "vehicle_id": null, "detail": "5 left"},
                    {"kind": "restarted", "t_s": 90.0, "vehicle_id": 3, "detail": ""},
                    {"kind": "rejoined", "t_s": 110.0, "vehicle_id": 3, "detail": ""},
                    {"kind": "safe_mode", "t_s": 150.0, "vehicle_id": 5, "detail": ""},
                    {"kind": "something_new", "t_s": 160.0, "detail": "unknown kind"}]"#,
                limits: r#"{"max_surge_force_n": 150.0, "max_yaw_moment_nm": 40.0}"#,
            },
        );
        let written = render_run(&tmp.0).unwrap();
        let plots = tmp.0.join("plots");
        check_outputs(&plots, &written, &NAMES);
        let svg = fs::read_to_string(plots.join("errors.svg")).unwrap();
        assert!(svg.contains("fault injected") && svg.contains("rejoined"));
        let svg = fs::read_to_string(plots.join("inputs.svg")).unwrap();
        assert!(svg.contains("limit"));
        let svg = fs::read_to_string(plots.join("shape.svg")).unwrap();
        assert!(svg.contains("ρ5"));
    }

    #[test]
    fn render_run_full_size_run_is_decimated() {
        let tmp = TempDir::new("fullsize");
        write_run(
            &tmp.0,
            &Synth {
                n: 3,
                duration: 300.0,
                dt: 0.01,
                sinusoid: false,
                events: r#", "events": []"#,
                limits: "null",
            },
        );
        let start = std::time::Instant::now();
        let written = render_run(&tmp.0).unwrap();
        check_outputs(&tmp.0.join("plots"), &written, &NAMES);
        // Decimated SVGs stay small: 3 vehicles x 2 panels x ~2000 points.
        let svg = fs::metadata(tmp.0.join("plots/velocities.svg"))
            .unwrap()
            .len();
        assert!(svg < 2_000_000, "velocities.svg is {svg} bytes");
        eprintln!("full-size render took {:?}", start.elapsed());
    }

    #[test]
    fn truncated_or_missing_inputs_are_errors_naming_the_file() {
        let tmp = TempDir::new("truncated");
        let synth = Synth {
            n: 3,
            duration: 10.0,
            dt: 0.1,
            sinusoid: false,
            events: "",
            limits: "{}",
        };
        write_run(&tmp.0, &synth);
        let traj_path = tmp.0.join("trajectory.csv");
        let good = fs::read_to_string(&traj_path).unwrap();

        // Last line cut mid-row (no trailing newline).
        fs::write(&traj_path, &good[..good.len() - 7]).unwrap();
        let err = format!("{:#}", render_run(&tmp.0).unwrap_err());
        assert!(
            err.contains("trajectory.csv") && err.contains("line"),
            "{err}"
        );

        // A row with too few fields in the middle of the file.
        let mut lines: Vec<&str> = good.lines().collect();
        lines[5] = "0.4,2,1.0";
        fs::write(&traj_path, lines.join("\n") + "\n").unwrap();
        let err = format!("{:#}", render_run(&tmp.0).unwrap_err());
        assert!(
            err.contains("trajectory.csv") && err.contains("line 6"),
            "{err}"
        );

        // Header missing.
        let body: String = good.lines().skip(1).map(|l| format!("{l}\n")).collect();
        fs::write(&traj_path, body).unwrap();
        let err = format!("{:#}", render_run(&tmp.0).unwrap_err());
        assert!(
            err.contains("trajectory.csv") && err.contains("line 1"),
            "{err}"
        );

        // Not a number.
        let bad = good.replacen("\n0,1,", "\n0,1,abc", 1);
        fs::write(&traj_path, bad).unwrap();
        let err = format!("{:#}", render_run(&tmp.0).unwrap_err());
        assert!(
            err.contains("trajectory.csv") && err.contains("line 2"),
            "{err}"
        );

        // Empty file.
        fs::write(&traj_path, "").unwrap();
        let err = format!("{:#}", render_run(&tmp.0).unwrap_err());
        assert!(err.contains("trajectory.csv"), "{err}");

        // Formation file truncated, then missing.
        fs::write(&traj_path, &good).unwrap();
        let form_path = tmp.0.join("formation.csv");
        let form = fs::read_to_string(&form_path).unwrap();
        fs::write(&form_path, &form[..form.len() / 2]).unwrap();
        let err = format!("{:#}", render_run(&tmp.0).unwrap_err());
        assert!(
            err.contains("formation.csv") && err.contains("line"),
            "{err}"
        );
        fs::remove_file(&form_path).unwrap();
        let err = format!("{:#}", render_run(&tmp.0).unwrap_err());
        assert!(err.contains("formation.csv"), "{err}");

        // Summary truncated.
        fs::write(&form_path, &form).unwrap();
        let sum_path = tmp.0.join("summary.json");
        let sum = fs::read_to_string(&sum_path).unwrap();
        fs::write(&sum_path, &sum[..sum.len() / 2]).unwrap();
        let err = format!("{:#}", render_run(&tmp.0).unwrap_err());
        assert!(
            err.contains("summary.json") && err.contains("line"),
            "{err}"
        );

        // Restored inputs render again.
        fs::write(&sum_path, &sum).unwrap();
        assert!(render_run(&tmp.0).is_ok());
    }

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
    fn decimation_bounds_points_and_keeps_extremes() {
        let n = 100_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let mut y: Vec<f64> = t.iter().map(|t| t.sin()).collect();
        y[54_321] = 50.0;
        y[77_777] = -50.0;
        let d = decimate_minmax(&t, &y, MAX_POINTS);
        assert!(d.len() <= MAX_POINTS + 2, "{}", d.len());
        assert!(d.iter().any(|p| p.1 == 50.0) && d.iter().any(|p| p.1 == -50.0));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        let p = decimate_path(&t, &y, MAX_POINTS);
        assert!(p.len() <= MAX_POINTS + 1);
        assert_eq!(p.last(), Some(&(t[n - 1], y[n - 1])));
    }

    #[test]
    fn helpers_behave() {
        assert_eq!(fmt_num(1e-10), "1e-10");
        assert_eq!(fmt_num(0.5), "0.5");
        assert_eq!(fmt_num(250.0), "250");
        assert_eq!(fmt_num(-12.5), "-12.5");
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], 1.4), 1);
        assert_eq!(nearest_index(&[0.0, 1.0, 2.0], 9.0), 2);
        let arrows = jacobi_arrows(&phi(3), &slots(3));
        assert_eq!(arrows.len(), 2);
        assert_eq!(arrows[0].from, (-10.0, -5.0));
        assert_eq!(arrows[0].to, (-10.0, 5.0));
        assert_eq!(marker_times(0.0..120.0), vec![0.0, 50.0, 100.0]);
    }
}
