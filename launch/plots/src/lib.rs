//! Plot rendering for Shoal results directories.
//!
//! [`render_run`] reads `trajectory.csv`, `formation.csv` and `summary.json` from a results
//! directory and writes 1200x800 PNG and SVG figures into `DIR/plots/`, laid out like the
//! figures of Yang & Zhang, "Geometric Formation Control for AUVs":
//!
//! * `trajectories`: x-y paths, heading triangles and formation outlines every 50 s
//!   (Fig. 2 / Fig. 6), the desired centre path and fault/recovery event markers;
//! * `velocities`: surge u and sway v against time (Fig. 3);
//! * `heading`: yaw psi against desired yaw psi_d, and yaw rate r (Fig. 4);
//! * `shape`: the desired formation with its Jacobi vectors (Fig. 1 / Fig. 5);
//! * `errors`: shape and centre error on a log scale, with event lines;
//! * `inputs`: surge force and yaw moment with the actuator limits.
//!
//! The parts: `load` reads the directory (the typed rows of `shoal_core::record` and the
//! results' [`shoal_records::summary::Summary`]), `figures` draws the six figures with the drawing
//! `primitives` (shared with the benchmark's figures: `latency_cdf`, `scaling`) in the `style` of
//! every figure, and `output` writes each figure.
//!
//! Text uses a bundled DejaVu Sans (`assets/DejaVuSans.ttf`, registered with plotters'
//! `ab_glyph` font backend), so rendering needs no system fonts. Long series are decimated (at
//! most about 2000 points each), and every output file is written under a temporary name and
//! renamed into place, so an interrupted run never leaves a file that looks complete.

mod figures;
pub mod latency_cdf;
mod load;
pub(crate) mod output;
pub(crate) mod primitives;
pub mod scaling;
pub(crate) mod style;
pub mod sweep_plots;
#[cfg(test)]
pub(crate) mod test_run;
pub mod turning;

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use figures::RunFigure;

/// Reads `DIR/trajectory.csv`, `DIR/formation.csv` and `DIR/summary.json` and writes the
/// trajectories, velocities, heading, shape, errors and inputs figures as PNG and SVG to
/// `DIR/plots/`. Returns the paths written. The shape figure is skipped when the summary has no
/// formation slots.
pub fn render_run(dir: &Path) -> Result<Vec<PathBuf>> {
    style::ensure_font()?;
    let run = load::load_run(dir)?;
    let out = dir.join("plots");
    fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut figures = vec![
        ("trajectories", RunFigure::Trajectories(&run)),
        ("velocities", RunFigure::Velocities(&run)),
        ("heading", RunFigure::Heading(&run)),
    ];
    if run.slots_m.is_some() {
        figures.push(("shape", RunFigure::Shape(&run)));
    }
    figures.push(("errors", RunFigure::Errors(&run)));
    figures.push(("inputs", RunFigure::Inputs(&run)));
    let mut written = Vec::new();
    for (name, fig) in &figures {
        written.extend(output::write_figure(&out, name, fig)?);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::event::{Event, EventKind, LossCause, Source};
    use shoal_core::faults::Action;
    use test_run::{check_outputs, write_run, Synth, TempDir};

    const NAMES: [&str; 6] = [
        "trajectories",
        "velocities",
        "heading",
        "shape",
        "errors",
        "inputs",
    ];

    #[test]
    fn render_run_triangle_writes_all_plots() {
        let tmp = TempDir::new("triangle");
        write_run(
            &tmp.0,
            &Synth {
                n: 3,
                duration_s: 120.0,
                dt_s: 0.1,
                sinusoid: false,
                events: Vec::new(),
                max_surge_force_n: None,
                max_yaw_moment_nm: None,
            },
        );
        let written = render_run(&tmp.0).unwrap();
        check_outputs(&tmp.0.join("plots"), &written, &NAMES);
    }

    /// The events of a fault run: every kind with a style of its own, and one without
    /// (`process_exited`, naming no vehicle).
    fn fault_events() -> Vec<Event> {
        let ev = |kind, source, t_s, vehicle_id| Event::new(kind, source, t_s, 0, vehicle_id);
        vec![
            ev(
                EventKind::FaultInjected {
                    action: Action::Kill,
                    pid: Some(42),
                },
                Source::Launcher,
                40.0,
                Some(3),
            ),
            ev(
                EventKind::FaultDetected {
                    cause: LossCause::Exited,
                    detail: None,
                },
                Source::Coordinator,
                42.5,
                Some(3),
            ),
            ev(
                EventKind::Reconfigured {
                    n_active: 5,
                    active: vec![1, 2, 4, 5, 6],
                },
                Source::Coordinator,
                45.0,
                None,
            ),
            ev(
                EventKind::Restarted {
                    incarnation: 1,
                    pid: 43,
                },
                Source::Launcher,
                90.0,
                Some(3),
            ),
            ev(
                EventKind::Rejoined {
                    incarnation: Some(1),
                },
                Source::Coordinator,
                110.0,
                Some(3),
            ),
            ev(
                EventKind::SafeMode {
                    on: true,
                    detail: String::new(),
                },
                Source::Vehicle,
                150.0,
                Some(5),
            ),
            ev(
                EventKind::ProcessExited {
                    status: "killed by signal 9".into(),
                    pid: 44,
                },
                Source::Launcher,
                160.0,
                None,
            ),
        ]
    }

    #[test]
    fn render_run_hexagon_with_events_and_limits() {
        let tmp = TempDir::new("hexagon");
        write_run(
            &tmp.0,
            &Synth {
                n: 6,
                duration_s: 200.0,
                dt_s: 0.1,
                sinusoid: true,
                events: fault_events(),
                max_surge_force_n: Some(150.0),
                max_yaw_moment_nm: Some(40.0),
            },
        );
        let written = render_run(&tmp.0).unwrap();
        let plots = tmp.0.join("plots");
        check_outputs(&plots, &written, &NAMES);
        let svg = fs::read_to_string(plots.join("errors.svg")).unwrap();
        assert!(svg.contains("fault injected") && svg.contains("rejoined"));
        // A kind without a style of its own is named by its kind.
        assert!(svg.contains("process exited"));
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
                duration_s: 300.0,
                dt_s: 0.01,
                sinusoid: false,
                events: Vec::new(),
                max_surge_force_n: None,
                max_yaw_moment_nm: None,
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
    fn a_summary_without_slots_skips_the_shape_figure() {
        let tmp = TempDir::new("noslots");
        write_run(
            &tmp.0,
            &Synth {
                n: 3,
                duration_s: 20.0,
                dt_s: 0.1,
                sinusoid: false,
                events: Vec::new(),
                max_surge_force_n: None,
                max_yaw_moment_nm: None,
            },
        );
        let path = tmp.0.join("summary.json");
        let mut summary = shoal_records::summary::Summary::read(&path).unwrap();
        summary.formation.slots_m.clear();
        fs::write(&path, serde_json::to_string(&summary).unwrap()).unwrap();
        let written = render_run(&tmp.0).unwrap();
        let names: Vec<&str> = NAMES.iter().copied().filter(|n| *n != "shape").collect();
        check_outputs(&tmp.0.join("plots"), &written, &names);
    }

    #[test]
    fn truncated_or_missing_inputs_are_errors_naming_the_file() {
        let tmp = TempDir::new("truncated");
        let synth = Synth {
            n: 3,
            duration_s: 10.0,
            dt_s: 0.1,
            sinusoid: false,
            events: Vec::new(),
            max_surge_force_n: None,
            max_yaw_moment_nm: None,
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
}
