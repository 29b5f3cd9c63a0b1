//! Test fixtures of the plot tests (and of the benchmark CDF's): scratch directories,
//! synthetic results directories in the formats a run writes (typed rows' headers, a real
//! [`Summary`]), and the checks every written figure must pass.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use shoal_core::event::Event;
use shoal_core::record::{formation_header, TRAJECTORY_HEADER};

use shoal_base::mode::Mode;
use shoal_base::placement::Pin;
use shoal_records::fault_counts::FaultCounts;
use shoal_records::summary::{FormationSpec, FormationSummary, Limits, Status, Summary};

static DIR_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A unique scratch directory, removed on drop.
pub(crate) struct TempDir(pub(crate) PathBuf);

impl TempDir {
    pub(crate) fn new(tag: &str) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        let n = DIR_COUNTER.fetch_add(1, Ordering::Relaxed);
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

/// The text of a `summary.json` as a run writes it, of scenario `scenario` with `slots_m`
/// (and the paper's Jacobi transform for their number), actuator limits and events, plus a
/// field no Shoal version wrote (readers must ignore it).
pub(crate) fn summary_json(
    scenario: &str,
    slots_m: Vec<[f64; 2]>,
    max_surge_force_n: Option<f64>,
    max_yaw_moment_nm: Option<f64>,
    events: Vec<Event>,
) -> String {
    let n = slots_m.len();
    let phi = phi(n);
    let rho_d_m: Vec<[f64; 2]> = phi[..n.saturating_sub(1)]
        .iter()
        .map(|row| {
            let mut r = [0.0, 0.0];
            for (w, sl) in row.iter().zip(&slots_m) {
                r[0] += w * sl[0];
                r[1] += w * sl[1];
            }
            r
        })
        .collect();
    let summary = Summary {
        status: Status::Ok,
        error: None,
        scenario: scenario.to_owned(),
        scenario_file: format!("scenarios/{scenario}.toml"),
        n_vehicles: n,
        mode: Mode::Lockstep,
        duration_s: 0.0,
        dt_s: 0.1,
        control_period_s: 0.1,
        steps: 0,
        true_formation: None,
        formation_result: FormationSummary {
            initial_shape_error_m: f64::NAN,
            final_shape_error_m: f64::NAN,
            final_center_error_m: f64::NAN,
            max_center_error_after_settling_m: None,
            shape_error_1pct_time_s: None,
            rows: 0,
        },
        safety: shoal_core::safety::Proximity::new(0.5).summary(),
        formation: FormationSpec {
            jacobi: format!("paper{n}"),
            phi,
            rho_d_m,
            slots_m,
        },
        limits: Limits {
            max_surge_force_n,
            max_yaw_moment_nm,
        },
        vehicles: Vec::new(),
        faults: FaultCounts::of(&events),
        packets: None,
        events,
        time_scale: None,
        processes: Vec::new(),
        children_cpu_s: None,
        pin: Pin::Auto,
        placement: None,
        launcher_pid: 0,
        wall_time_s: 0.0,
        startup_s: None,
        ticks_per_s: 0.0,
        memory: None,
    };
    let mut value = serde_json::to_value(&summary).unwrap();
    value["extra"] = serde_json::json!({"ignored": true});
    serde_json::to_string_pretty(&value).unwrap()
}

/// A synthetic run: `n` (3 or 6) vehicles converging onto their slots over `duration_s` at
/// step `dt_s`, along a straight line or a sinusoid.
pub(crate) struct Synth {
    pub(crate) n: usize,
    pub(crate) duration_s: f64,
    pub(crate) dt_s: f64,
    pub(crate) sinusoid: bool,
    pub(crate) events: Vec<Event>,
    pub(crate) max_surge_force_n: Option<f64>,
    pub(crate) max_yaw_moment_nm: Option<f64>,
}

/// The slots of a fleet of `n` (6: the paper's hexagon, else a triangle), m.
pub(crate) fn slots(n: usize) -> Vec<[f64; 2]> {
    if n == 6 {
        // Paper eq. (54): rho1 = (0, 30), rho2 = (20, 20), rho3 = (-20, 20), rho4 = rho5 = 0.
        let a = 30.0 * std::f64::consts::FRAC_1_SQRT_2;
        let d = 20.0 * std::f64::consts::FRAC_1_SQRT_2;
        vec![[0.0, -a], [0.0, a], [d, d], [-d, -d], [-d, d], [d, -d]]
    } else {
        vec![[-10.0, -5.0], [-10.0, 5.0], [20.0, 0.0]]
    }
}

/// The paper's Phi for `n` (6, else 3) vehicles.
pub(crate) fn phi(n: usize) -> Vec<Vec<f64>> {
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
    } else if n == 3 {
        let s6 = 1.0 / 6f64.sqrt();
        vec![
            vec![-s2, s2, 0.0],
            vec![-s6, -s6, 2.0 * s6],
            vec![1.0 / 3.0; 3],
        ]
    } else {
        // Any other n: a centroid row after n - 1 pairwise differences.
        let mut rows: Vec<Vec<f64>> = (1..n)
            .map(|k| {
                let mut r = vec![0.0; n];
                r[k - 1] = -s2;
                r[k] = s2;
                r
            })
            .collect();
        rows.push(vec![1.0 / n as f64; n]);
        rows
    }
}

/// Writes `trajectory.csv`, `formation.csv` and `summary.json` of `s` into `dir`.
pub(crate) fn write_run(dir: &Path, s: &Synth) {
    let slots = slots(s.n);
    let steps = (s.duration_s / s.dt_s).round() as usize;
    let mut traj = String::from(TRAJECTORY_HEADER);
    let mut form = formation_header(s.n);
    for step in 0..=steps {
        let t = step as f64 * s.dt_s;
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
                "{t},{},{x},{y},{psi},{},{},{},{},{},{heading},0,0,0,0",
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
            "{shape_err},{},{}",
            ((qx - cx).hypot(qy - cy)).max(1e-12),
            s.n
        )
        .unwrap();
    }
    fs::write(dir.join("trajectory.csv"), traj).unwrap();
    fs::write(dir.join("formation.csv"), form).unwrap();
    let summary = summary_json(
        if s.sinusoid { "hexagon" } else { "triangle" },
        slots,
        s.max_surge_force_n,
        s.max_yaw_moment_nm,
        s.events.clone(),
    );
    fs::write(dir.join("summary.json"), summary).unwrap();
}

/// Checks that `written` is exactly the PNG and SVG of each of `names` in `dir`, that each is
/// a real, non-trivial image with labels and lines, and that no temporary file is left.
pub(crate) fn check_outputs(dir: &Path, written: &[PathBuf], names: &[&str]) {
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
