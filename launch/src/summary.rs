//! `summary.json` and the table printed at the end of a run, computed from the merged CSV
//! files themselves, so every mode (in-process, lockstep, realtime) is summarised by one code
//! path from exactly what the user gets.

use anyhow::{bail, Context, Result};
use serde::Serialize;
use shoal_core::scenario::Scenario;
use std::io::BufRead;
use std::path::Path;

/// Per-vehicle figures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct VehicleSummary {
    /// Vehicle id.
    pub id: u32,
    /// Number of rows found for it.
    pub rows: u64,
    /// Peak |tau_x|, N.
    pub peak_abs_tau_x_n: f64,
    /// Peak |tau_psi|, N m.
    pub peak_abs_tau_psi_nm: f64,
    /// Steps with tau_x clamped.
    pub saturation_count_tau_x: u64,
    /// Steps with tau_psi clamped.
    pub saturation_count_tau_psi: u64,
    /// Last row's time, s.
    pub final_t_s: f64,
    /// Final surge velocity, m/s.
    pub final_u_mps: f64,
    /// Final sway velocity, m/s.
    pub final_v_mps: f64,
    /// Final yaw rate, rad/s.
    pub final_r_radps: f64,
    /// |p_i - (q_cd + d_i)| at the last row, m: distance from its slot on the desired path.
    pub final_slot_error_m: f64,
}

/// Formation-level figures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FormationSummary {
    /// Shape error at t = 0, m.
    pub initial_shape_error_m: f64,
    /// Shape error at the end, m.
    pub final_shape_error_m: f64,
    /// Center error at the end, m.
    pub final_center_error_m: f64,
    /// Largest center error after the shape settled (1 % time), m.
    pub max_center_error_after_settling_m: Option<f64>,
    /// First time after which the shape error stays below 1 % of its initial value, s.
    pub shape_error_1pct_time_s: Option<f64>,
    /// Rows in formation.csv.
    pub rows: u64,
}

/// Reads `trajectory.csv` and returns per-vehicle figures (index id - 1).
pub fn vehicles_from_csv(
    path: &Path,
    sc: &Scenario,
    desired_center_at: &dyn Fn(f64) -> [f64; 2],
) -> Result<Vec<VehicleSummary>> {
    let n = sc.n();
    let mut out: Vec<VehicleSummary> = (1..=n as u32)
        .map(|id| VehicleSummary {
            id,
            rows: 0,
            peak_abs_tau_x_n: 0.0,
            peak_abs_tau_psi_nm: 0.0,
            saturation_count_tau_x: 0,
            saturation_count_tau_psi: 0,
            final_t_s: f64::NAN,
            final_u_mps: f64::NAN,
            final_v_mps: f64::NAN,
            final_r_radps: f64::NAN,
            final_slot_error_m: f64::NAN,
        })
        .collect();
    let mut last_xy = vec![[f64::NAN; 2]; n];
    for_each_row(path, shoal_core::record::TRAJECTORY_HEADER, |line_no, f| {
        let num = |i: usize| parse(f[i], path, line_no);
        let id: usize = f[1]
            .parse()
            .with_context(|| format!("{}:{line_no}: bad id `{}`", path.display(), f[1]))?;
        if id == 0 || id > n {
            bail!(
                "{}:{line_no}: vehicle id {id} outside 1..={n}",
                path.display()
            );
        }
        let v = &mut out[id - 1];
        v.rows += 1;
        v.final_t_s = num(0)?;
        last_xy[id - 1] = [num(2)?, num(3)?];
        v.final_u_mps = num(5)?;
        v.final_v_mps = num(6)?;
        v.final_r_radps = num(7)?;
        v.peak_abs_tau_x_n = v.peak_abs_tau_x_n.max(num(8)?.abs());
        v.peak_abs_tau_psi_nm = v.peak_abs_tau_psi_nm.max(num(9)?.abs());
        v.saturation_count_tau_x += u64::from(f[13] == "1");
        v.saturation_count_tau_psi += u64::from(f[14] == "1");
        Ok(())
    })?;
    for (i, v) in out.iter_mut().enumerate() {
        if v.rows > 0 {
            let c = desired_center_at(v.final_t_s);
            let slot = sc.slots_m[i];
            v.final_slot_error_m = ((last_xy[i][0] - c[0] - slot.x).powi(2)
                + (last_xy[i][1] - c[1] - slot.y).powi(2))
            .sqrt();
        }
    }
    Ok(out)
}

/// Reads `formation.csv`.
pub fn formation_from_csv(path: &Path, n: usize) -> Result<FormationSummary> {
    let header = shoal_core::record::formation_header(n);
    let names: Vec<&str> = header.trim_end().split(',').collect();
    let col = |name: &str| names.iter().position(|c| *c == name).unwrap_or(0);
    let (shape_col, center_col) = (col("shape_error"), col("center_error"));
    let mut rows: Vec<(f64, f64, f64)> = Vec::new();
    for_each_row(path, &header, |line_no, f| {
        rows.push((
            parse(f[0], path, line_no)?,
            parse(f[shape_col], path, line_no)?,
            parse(f[center_col], path, line_no)?,
        ));
        Ok(())
    })?;
    let Some(&(_, initial, _)) = rows.first() else {
        bail!("{}: no rows", path.display());
    };
    let &(_, final_shape, final_center) = rows.last().unwrap_or(&(0.0, f64::NAN, f64::NAN));
    // The settling time: the first row after the last one at or above 1 % of the initial error.
    let threshold = 0.01 * initial;
    let settle_idx = match rows
        .iter()
        .rposition(|r| r.1.is_nan() || (r.1 >= threshold && r.1 > 0.0))
    {
        None => Some(0),
        Some(i) if i + 1 < rows.len() => Some(i + 1),
        Some(_) => None,
    };
    let max_center_after = settle_idx.map(|i| rows[i..].iter().map(|r| r.2).fold(0.0, f64::max));
    Ok(FormationSummary {
        initial_shape_error_m: initial,
        final_shape_error_m: final_shape,
        final_center_error_m: final_center,
        max_center_error_after_settling_m: max_center_after,
        shape_error_1pct_time_s: settle_idx.map(|i| rows[i].0),
        rows: rows.len() as u64,
    })
}

fn parse(s: &str, path: &Path, line_no: usize) -> Result<f64> {
    s.parse::<f64>()
        .with_context(|| format!("{}:{line_no}: `{s}` is not a number", path.display()))
}

/// Streams the rows of a CSV file after checking its header starts with `expected_header`.
/// A row with the wrong number of fields (a truncated file) is an error naming the line.
pub fn for_each_row(
    path: &Path,
    expected_header: &str,
    mut f: impl FnMut(usize, &[&str]) -> Result<()>,
) -> Result<()> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut reader = std::io::BufReader::with_capacity(1 << 20, file);
    let mut line = String::new();
    let expected = expected_header.trim_end();
    let n_fields = expected.split(',').count();
    reader
        .read_line(&mut line)
        .with_context(|| format!("reading {}", path.display()))?;
    if !line.trim_end().starts_with(expected) {
        bail!("{}:1: header is not `{expected}`", path.display());
    }
    let mut line_no = 1;
    loop {
        line.clear();
        let read = reader
            .read_line(&mut line)
            .with_context(|| format!("reading {}", path.display()))?;
        if read == 0 {
            return Ok(());
        }
        line_no += 1;
        if !line.ends_with('\n') {
            bail!(
                "{}:{line_no}: last row is truncated (no end of line)",
                path.display()
            );
        }
        let fields: Vec<&str> = line.trim_end().split(',').collect();
        if fields.len() < n_fields {
            bail!(
                "{}:{line_no}: {} fields, expected {n_fields}",
                path.display(),
                fields.len()
            );
        }
        f(line_no, &fields)?;
    }
}
