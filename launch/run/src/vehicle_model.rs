//! `shoal model`: what a vehicle model does on its own ([`shoal_core::model::report`]), for a
//! preset or for each distinct model of a scenario's fleet ([`models`]), as text ([`describe`])
//! or JSON ([`to_json`]), and its turning circles drawn over another simulator's
//! ([`plot_turning`], with [`read_reference_tracks`]).

use anyhow::Context as _;
use serde_json::{json, Value};
use shoal_base::error::BadInput;
use shoal_core::model::report::ModelReport;
use shoal_core::model::VehicleParams;
use shoal_core::scenario::Scenario;
use shoal_plots::turning::{render_turning, Track, TurningFigure};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One model and who flies it.
#[derive(Debug, Clone)]
pub struct ModelEntry {
    /// A preset's name, or the scenario's file and the vehicles.
    pub label: String,
    /// The vehicles of a scenario that fly it (empty for a preset).
    pub vehicle_ids: Vec<u32>,
    /// The model.
    pub params: VehicleParams,
    /// What it does.
    pub report: ModelReport,
}

/// The preset names `shoal model` takes.
pub const PRESETS: [&str; 2] = ["odin", "remus100"];

/// The models of `target`: a preset's name (`odin`, `remus100`), or a scenario file, whose
/// vehicles' distinct models are reported each once; at the cruise speed `cruise_mps`.
pub fn models(target: &str, cruise_mps: f64) -> Result<Vec<ModelEntry>, anyhow::Error> {
    if !(cruise_mps.is_finite() && cruise_mps > 0.0) {
        return Err(BadInput(format!(
            "--cruise-mps {cruise_mps}: must be a positive speed"
        ))
        .into());
    }
    let preset = match target {
        "odin" => Some(VehicleParams::odin()),
        "remus100" => Some(VehicleParams::remus100()),
        _ => None,
    };
    if let Some(params) = preset {
        return Ok(vec![ModelEntry {
            label: target.to_owned(),
            vehicle_ids: Vec::new(),
            params,
            report: ModelReport::of(&params, cruise_mps),
        }]);
    }
    let path = Path::new(target);
    if !path.exists() {
        return Err(BadInput(format!(
            "{target}: neither a preset ({}) nor a scenario file",
            PRESETS.join(", ")
        ))
        .into());
    }
    let sc = Scenario::load(path).map_err(|e| BadInput(e.to_string()))?;
    let mut out: Vec<ModelEntry> = Vec::new();
    for v in &sc.vehicles {
        match out.iter_mut().find(|e| e.params == v.params) {
            Some(e) => e.vehicle_ids.push(v.vehicle_id),
            None => out.push(ModelEntry {
                label: String::new(),
                vehicle_ids: vec![v.vehicle_id],
                params: v.params,
                report: ModelReport::of(&v.params, cruise_mps),
            }),
        }
    }
    for e in &mut out {
        let ids: Vec<String> = e.vehicle_ids.iter().map(u32::to_string).collect();
        e.label = format!("{} vehicles {}", sc.source.display(), ids.join(", "));
    }
    Ok(out)
}

/// The text `shoal model` prints.
pub fn describe(entries: &[ModelEntry]) -> String {
    shoal_base::text::text(|s| {
        for e in entries {
            describe_one(s, e)?;
        }
        Ok(())
    })
}

fn describe_one(s: &mut String, e: &ModelEntry) -> std::fmt::Result {
    let r = &e.report;
    writeln!(s, "{}: at a cruise of {} m/s", e.label, r.cruise_mps)?;
    let eig: Vec<String> = r
        .eigenvalues
        .iter()
        .map(|x| match x.im_radps {
            0.0 => significant(x.re_per_s),
            im => format!("{}{:+.4}i", significant(x.re_per_s), im),
        })
        .collect();
    if r.is_stable() {
        writeln!(
            s,
            "  runs straight on its own: eigenvalues of (u, v, r) {} 1/s",
            eig.join(", ")
        )?;
    } else {
        writeln!(
            s,
            "  CANNOT run straight on its own: eigenvalues of (u, v, r) {} 1/s (a positive one \
             diverges: check the signs and the yaw terms)",
            eig.join(", ")
        )?;
    }
    let thrust: Vec<String> = r
        .thrust_n
        .iter()
        .map(|(u, f)| format!("{u:.1} m/s: {f:.2} N"))
        .collect();
    let limit = r
        .thrust_limit_n
        .map_or(String::from("unlimited"), |l| format!("limit {l} N"));
    writeln!(s, "  thrust to hold {} ({limit})", thrust.join(", "))?;
    match r.yaw_authority_nm {
        Some(a) => writeln!(s, "  yaw authority at {} m/s: {a:.3} N m", r.cruise_mps)?,
        None => writeln!(s, "  yaw moment unlimited")?,
    }
    let cruise_thrust = shoal_core::model::report::thrust_to_hold_n(&e.params, r.cruise_mps);
    writeln!(
        s,
        "  steady turns at {cruise_thrust:.2} N under a pure yaw moment (no rudder sway force):"
    )?;
    for t in &r.turning {
        writeln!(
            s,
            "    {} N m: radius {:.1} m, rate {:.5} rad/s, speed {:.3} m/s, sideslip {:.1} deg{}",
            t.yaw_moment_nm,
            t.radius_m,
            t.rate_radps,
            t.speed_mps,
            t.sideslip_rad.to_degrees(),
            if t.steady {
                ""
            } else {
                " (not steady after 400 s)"
            }
        )?;
    }
    Ok(())
}

/// `x` to 4 significant digits (an eigenvalue of -0.000559 1/s is not -0.0006).
fn significant(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (3 - x.abs().log10().floor() as i32).clamp(0, 12) as usize;
    format!("{x:.digits$}")
}

/// One model's report as JSON: `eigenvalues_per_s` (real parts), `eigenvalues_imag_radps`,
/// `thrust_n` by speed, `turning` by moment, and the limits.
fn entry_json(e: &ModelEntry) -> Value {
    let r = &e.report;
    let thrust: serde_json::Map<String, Value> = r
        .thrust_n
        .iter()
        .map(|(u, f)| (format!("{u:.1}"), json!(f)))
        .collect();
    json!({
        "model": e.label,
        "cruise_mps": r.cruise_mps,
        "stable": r.is_stable(),
        "eigenvalues_per_s": r.eigenvalues.iter().map(|x| x.re_per_s).collect::<Vec<_>>(),
        "eigenvalues_imag_radps": r.eigenvalues.iter().map(|x| x.im_radps).collect::<Vec<_>>(),
        "thrust_n": thrust,
        "thrust_limit_n": r.thrust_limit_n,
        "yaw_authority_nm": r.yaw_authority_nm,
        "turning": r.turning,
    })
}

/// The JSON `shoal model --json` prints: one object for a preset, `{"models": [..]}` (each
/// with its `vehicles`) for a scenario.
pub fn to_json(entries: &[ModelEntry]) -> Value {
    match entries {
        [one] if one.vehicle_ids.is_empty() => entry_json(one),
        many => json!({
            "models": many
                .iter()
                .map(|e| {
                    let mut v = entry_json(e);
                    v["vehicles"] = json!(e.vehicle_ids);
                    v
                })
                .collect::<Vec<_>>()
        }),
    }
}

/// Another simulator's track of one turn: its yaw moment (N m) and its points (x m, y m).
pub type ReferenceTrack = (f64, Vec<(f64, f64)>);

/// Reads another simulator's turning circles: a CSV with the header
/// `yaw_moment_nm,t_s,x_m,y_m`, one track per yaw moment (as `docs/models/fossen_remus100.py`
/// writes Fossen's). Refuses anything else naming the file and the line.
pub fn read_reference_tracks(path: &Path) -> Result<Vec<ReferenceTrack>, anyhow::Error> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading {}", path.display()))
        .map_err(|e| BadInput(format!("{e:#}")))?;
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some("yaw_moment_nm,t_s,x_m,y_m") {
        return Err(BadInput(format!(
            "{}:1: the header must be `yaw_moment_nm,t_s,x_m,y_m`",
            path.display()
        ))
        .into());
    }
    let mut tracks: Vec<ReferenceTrack> = Vec::new();
    for (i, line) in lines.enumerate() {
        let nums: Result<Vec<f64>, _> = line.split(',').map(|w| w.trim().parse::<f64>()).collect();
        let nums = match nums {
            Ok(n) if n.len() == 4 && n.iter().all(|x| x.is_finite()) => n,
            _ => {
                return Err(BadInput(format!(
                    "{}:{}: expected four finite numbers, got `{line}`",
                    path.display(),
                    i + 2
                ))
                .into())
            }
        };
        match tracks.last_mut() {
            Some((moment, pts)) if *moment == nums[0] => pts.push((nums[2], nums[3])),
            _ => tracks.push((nums[0], vec![(nums[2], nums[3])])),
        }
    }
    Ok(tracks)
}

/// Draws `entry`'s turns into `out_dir/turning.{png,svg}`, with `reference`'s tracks (from
/// [`read_reference_tracks`], labelled `reference_name`) dashed beside them.
pub fn plot_turning(
    entry: &ModelEntry,
    out_dir: &Path,
    reference: Option<(&str, &[ReferenceTrack])>,
) -> Result<Vec<PathBuf>, anyhow::Error> {
    // Both labelled by the same measure: half the widest span of the track from its start.
    let half_span = |pts: &[(f64, f64)]| {
        let (x0, y0) = pts.first().copied().unwrap_or_default();
        0.5 * pts
            .iter()
            .map(|&(x, y)| (x - x0).hypot(y - y0))
            .fold(0.0, f64::max)
    };
    let tracks: Vec<Track> = entry
        .report
        .turning
        .iter()
        .map(|t| {
            let points_m: Vec<(f64, f64)> = t.track.iter().map(|p| (p[1], p[2])).collect();
            Track {
                label: format!(
                    "Shoal, {} N m: {:.1} m",
                    t.yaw_moment_nm,
                    half_span(&points_m)
                ),
                points_m,
            }
        })
        .collect();
    let reference: Vec<Track> = reference
        .map(|(name, tracks)| {
            tracks
                .iter()
                .map(|(moment, pts)| Track {
                    label: format!("{name}, {moment} N m: {:.1} m", half_span(pts)),
                    points_m: pts.clone(),
                })
                .collect()
        })
        .unwrap_or_default();
    let title = format!(
        "{}: turns under pure yaw moments from {} m/s (radius: half the track's span)",
        entry.label, entry.report.cruise_mps
    );
    render_turning(
        out_dir,
        "turning",
        &TurningFigure {
            title: &title,
            tracks: &tracks,
            reference: &reference,
        },
    )
}
