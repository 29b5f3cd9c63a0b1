//! `report.html`: one self-contained page per results directory (no network, no script, the
//! SVG plots inline): the run's status and figures, a table per vehicle, the events on a
//! timeline and in a table, every plot, the scenario as written, and links to the CSV files,
//! `run.mcap`, `events.jsonl` and the logs. `shoal run` writes it after the plots; `shoal
//! report DIR` writes it again. A sweep's page is [`crate::sweep_page`].

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use shoal_core::event::Event;

use crate::event_words::{self, Severity};
use crate::html::{self, escape, num};
use crate::summary::Summary;
use shoal_base::choice::Choice as _;
use shoal_base::output::AtomicFile;

/// The page's name in a results directory.
pub const FILE_NAME: &str = "report.html";

/// The run's figures in the order the page shows them, with their captions.
pub const FIGURES: [(&str, &str); 6] = [
    (
        "trajectories",
        "Trajectories in the plane, with the formation drawn at intervals",
    ),
    (
        "shape",
        "The formation's shape at the start and the end against its slots",
    ),
    ("errors", "Shape and center errors against time"),
    ("velocities", "Surge, sway and yaw rate of each vehicle"),
    ("heading", "Heading and desired heading of each vehicle"),
    ("inputs", "Surge force and yaw moment, with saturation"),
];

/// Files a results directory may hold that the page links to, with what each is.
const LINKS: [(&str, &str); 7] = [
    ("trajectory.csv", "every vehicle's rows"),
    ("formation.csv", "the coordinator's rows"),
    ("run.mcap", "for Foxglove"),
    ("events.jsonl", "events"),
    ("summary.json", "summary"),
    ("scenario.toml", "scenario"),
    ("logs", "process logs"),
];

/// Writes `DIR/report.html` from the results in `dir`; returns its path.
pub fn write_run_report(dir: &Path) -> Result<PathBuf> {
    let summary = Summary::read(&dir.join("summary.json"))?;
    let scenario_path = dir.join("scenario.toml");
    let scenario = std::fs::read_to_string(&scenario_path)
        .with_context(|| format!("reading {}", scenario_path.display()))?;
    let mut body = String::new();
    writeln!(
        body,
        "<h1>{} <span class=\"status-{status}\">({status})</span></h1>",
        escape(&summary.scenario),
        status = summary.status.name()
    )?;
    if let Some(e) = &summary.error {
        writeln!(body, "<p class=\"status-failed\">{}</p>", escape(e))?;
    }
    body.push_str(&links(dir, ""));
    body.push_str("<h2>Summary</h2>\n");
    body.push_str(&html::table(&["", ""], &summary_rows(&summary)));
    body.push_str("<h2>Vehicles</h2>\n");
    body.push_str(&vehicle_table(&summary));
    body.push_str("<h2>Events</h2>\n");
    if !summary.events.is_empty() {
        writeln!(body, "<p>{}.</p>", escape(&summary.faults.line()))?;
    }
    body.push_str(&events_section(&summary.events, summary.duration_s));
    body.push_str("<h2>Figures</h2>\n");
    let mut drawn = 0;
    for (name, caption) in FIGURES {
        let path = dir.join("plots").join(format!("{name}.svg"));
        let figure = html::inline_svg(&path, caption)
            .with_context(|| format!("reading {}", path.display()))?;
        if let Some(f) = figure {
            body.push_str(&f);
            drawn += 1;
        }
    }
    if drawn == 0 {
        body.push_str("<p>No plots (the run was made with <code>--no-plots</code>: <code>shoal plot DIR</code> draws them, then <code>shoal report DIR</code>).</p>\n");
    }
    body.push_str("<h2>Scenario</h2>\n");
    writeln!(body, "<pre>{}</pre>", escape(&scenario))?;
    let page = html::page(&format!("Shoal: {}", summary.scenario), &body);
    let dest = dir.join(FILE_NAME);
    let mut f = AtomicFile::create(&dest)?;
    f.write_all(page.as_bytes())?;
    f.commit()?;
    Ok(dest)
}

/// A navigation line to the files of `dir` that exist, as links relative to the page (with
/// `prefix` before each, for a page one directory up).
pub(crate) fn links(dir: &Path, prefix: &str) -> String {
    shoal_base::text::text(|nav| {
        nav.push_str("<nav>");
        for (name, what) in LINKS {
            if dir.join(name).exists() {
                write!(
                    nav,
                    "<a href=\"{}{}\" title=\"{}\">{}</a>",
                    escape(prefix),
                    escape(name),
                    escape(what),
                    escape(name)
                )?;
            }
        }
        nav.push_str("</nav>\n");
        Ok(())
    })
}

fn summary_rows(s: &Summary) -> Vec<Vec<String>> {
    let f = &s.formation_result;
    let mut rows = vec![
        vec!["mode".into(), escape(s.mode.name())],
        vec!["vehicles".into(), s.n_vehicles.to_string()],
        vec![
            "simulated".into(),
            format!(
                "{} s, step {} s, control period {} s",
                s.duration_s, s.dt_s, s.control_period_s
            ),
        ],
        vec![
            "wall time".into(),
            format!(
                "{} s ({} ticks/s)",
                num(Some(s.wall_time_s)),
                num(Some(s.ticks_per_s))
            ),
        ],
        vec![
            "final shape error".into(),
            format!("{} m", num(Some(f.final_shape_error_m))),
        ],
        vec![
            "final center error".into(),
            format!("{} m", num(Some(f.final_center_error_m))),
        ],
        vec![
            "shape error under 1 % after".into(),
            f.shape_error_1pct_time_s
                .map_or_else(|| "never".into(), |t| format!("{} s", num(Some(t)))),
        ],
        vec![
            "worst center error after settling".into(),
            format!("{} m", num(f.max_center_error_after_settling_m)),
        ],
    ];
    if let Some(scale) = s.time_scale {
        rows.insert(1, vec!["time scale".into(), num(Some(scale))]);
    }
    if let Some(t) = &s.true_formation {
        rows.push(vec![
            "true shape error (final / worst)".into(),
            format!(
                "{} / {} m",
                num(Some(t.final_shape_error_m)),
                num(Some(t.worst_shape_error_m))
            ),
        ]);
        rows.push(vec![
            "true center error (final / worst)".into(),
            format!(
                "{} / {} m",
                num(Some(t.final_center_error_m)),
                num(Some(t.worst_center_error_m))
            ),
        ]);
    }
    let safety = &s.safety;
    if let (Some(d), Some(at), Some([a, b])) = (
        safety.min_distance_m,
        safety.min_distance_t_s,
        safety.min_distance_ids,
    ) {
        rows.push(vec![
            "closest approach".into(),
            format!(
                "{} m (vehicles {a} and {b} at {} s)",
                num(Some(d)),
                num(Some(at))
            ),
        ]);
    }
    rows.push(vec![
        "collisions".into(),
        format!(
            "{} (radius {} m)",
            safety.collisions,
            num(Some(safety.safety_radius_m))
        ),
    ]);
    rows
}

fn vehicle_table(s: &Summary) -> String {
    let rows: Vec<Vec<String>> = s
        .vehicles
        .iter()
        .map(|v| {
            vec![
                v.id.to_string(),
                v.rows.to_string(),
                num(Some(v.final_slot_error_m)),
                num(Some(v.peak_abs_tau_x_n)),
                num(Some(v.peak_abs_tau_psi_nm)),
                format!(
                    "{} / {}",
                    v.saturation_count_tau_x, v.saturation_count_tau_psi
                ),
                num(Some(v.final_t_s)),
                num(Some(v.final_u_mps)),
            ]
        })
        .collect();
    html::table(
        &[
            "id",
            "rows",
            "final slot error (m)",
            "peak |tau_x| (N)",
            "peak |tau_psi| (N m)",
            "saturated steps (tau_x / tau_psi)",
            "last row (s)",
            "final u (m/s)",
        ],
        &rows,
    )
}

/// A timeline (an inline SVG: one mark per event along the run's simulated time, coloured
/// by severity, its line as a tooltip) and the table of events.
fn events_section(events: &[Event], duration_s: f64) -> String {
    if events.is_empty() {
        return "<p>No events: no fault was injected and none was detected.</p>\n".to_owned();
    }
    const W: f64 = 1000.0;
    const LEFT: f64 = 20.0;
    let span = if duration_s > 0.0 { duration_s } else { 1.0 };
    let x = |t: f64| LEFT + (t.clamp(0.0, span) / span) * (W - 2.0 * LEFT);
    let svg = shoal_base::text::text(|svg| {
        write!(
        svg,
        "<figure><svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"70\" viewBox=\"0 0 {W} 70\" role=\"img\" aria-label=\"events timeline\">\n\
         <line x1=\"{LEFT}\" y1=\"40\" x2=\"{}\" y2=\"40\" stroke=\"#444\"/>\n",
        W - LEFT
    )?;
        for i in 0..=4 {
            let t = span * f64::from(i) / 4.0;
            writeln!(
            svg,
            "<line x1=\"{0:.1}\" y1=\"37\" x2=\"{0:.1}\" y2=\"43\" stroke=\"#444\"/><text x=\"{0:.1}\" y=\"60\" font-size=\"11\" text-anchor=\"{2}\">{1} s</text>",
            x(t),
            num(Some(t)),
            // The end labels run inward: centred on the axis's ends they would be cut.
            match i {
                0 => "start",
                4 => "end",
                _ => "middle",
            }
        )?;
        }
        for e in events {
            let sev = Severity::of(&e.kind);
            let (color, y) = match sev {
                Severity::Info => ("#1a7f37", 30.0),
                Severity::Warning => ("#d29922", 20.0),
                Severity::Error => ("#b42318", 10.0),
            };
            writeln!(
            svg,
            "<circle cx=\"{:.1}\" cy=\"{y}\" r=\"5\" fill=\"{color}\"><title>{} s: {}</title></circle>",
            x(e.t_s),
            num(Some(e.t_s)),
            escape(&event_words::line(e))
        )?;
        }
        svg.push_str("</svg><figcaption>Events against simulated time: errors (red) on top, warnings (amber), recoveries (green); hover for each.</figcaption></figure>\n");
        Ok(())
    });
    let rows = events.iter().map(|e| {
        let sev = Severity::of(&e.kind);
        let class = match sev {
            Severity::Info => "",
            Severity::Warning => "warning",
            Severity::Error => "error",
        };
        (
            vec![
                num(Some(e.t_s)),
                sev.name().to_owned(),
                escape(&event_words::source(e)),
                escape(e.kind_name()),
                escape(event_words::about(e).trim()),
                format!("<code>{}</code>", escape(&event_words::fields(e))),
            ],
            class,
        )
    });
    svg + &html::table_with_classes(
        &[
            "t (s)",
            "severity",
            "reported by",
            "event",
            "about",
            "fields",
        ],
        rows,
    )
}
