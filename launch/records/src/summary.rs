//! `summary.json`: one [`Summary`] type, written at the end of every run and read back by
//! `shoal plot` and `shoal bench`; its figures are computed from the merged CSV files
//! themselves (read as typed rows), so every mode (in-process, lockstep, realtime) is
//! summarised by one code path from exactly what the user gets. Also the table printed at the
//! end of a run ([`Summary::table`]).

use crate::fault_counts::FaultCounts;
use anyhow::{bail, Context, Result};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use shoal_base::choice::Choice as _;
use shoal_base::mode::Mode;
use shoal_base::placement::{Pin, Placement};
use shoal_core::event::Event;
use shoal_core::faults::Target;
use shoal_core::metrics::RunMetrics;
use shoal_core::record::{FormationRow, TrajectoryRow};
use shoal_core::safety::SafetySummary;
use shoal_core::scenario::Scenario;
use shoal_ipc::stats::ProcessStats;
use std::path::Path;

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// It ran to its end.
    Ok,
    /// It failed (`error` says why); the files hold what was produced up to the failure.
    Failed,
    /// SIGINT/SIGTERM to `shoal`.
    Interrupted,
    /// Its launcher died; `shoal recover` made the results from the processes' parts (no wall
    /// time, no process counters, no events).
    Recovered,
}

impl Status {
    /// As `summary.json` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Failed => "failed",
            Status::Interrupted => "interrupted",
            Status::Recovered => "recovered",
        }
    }
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// How the run ended.
    pub status: Status,
    /// Why it failed.
    pub error: Option<String>,
    /// Scenario name.
    pub scenario: String,
    /// Scenario file.
    pub scenario_file: String,
    /// N.
    pub n_vehicles: usize,
    /// Mode.
    pub mode: Mode,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Step, s.
    pub dt_s: f64,
    /// Formation control period (coordinator ticks, exchanges), s.
    pub control_period_s: f64,
    /// Steps.
    pub steps: u64,
    /// Formation figures (flattened: final_shape_error_m, ...).
    #[serde(flatten)]
    pub formation_result: FormationSummary,
    /// Safety figures (flattened: min_distance_m, collisions, ...).
    #[serde(flatten)]
    pub safety: SafetySummary,
    /// The formation figures of the true positions (from `trajectory.csv`), when the
    /// coordinator's information was not exact (a link, navigation errors): the figures above
    /// are of what it saw (`formation.csv`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_formation: Option<TrueFormation>,
    /// Desired formation.
    pub formation: FormationSpec,
    /// Actuator limits of the fleet (a limit that differs between vehicles is `null` here; each
    /// vehicle's own are in its `params`).
    pub limits: Limits,
    /// Per vehicle.
    pub vehicles: Vec<VehicleSummary>,
    /// Fault and reconfiguration events (as in `events.jsonl`).
    pub events: Vec<Event>,
    /// What those events add up to.
    #[serde(default)]
    pub faults: FaultCounts,
    /// With the law on the vehicles over a link: each vehicle's packets over the run (the last
    /// row of `formation.csv`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub packets: Option<Vec<VehiclePackets>>,
    /// Realtime: simulated seconds per wall second.
    pub time_scale: Option<f64>,
    /// Each process's final counters (multi-process modes), in spawn order: the coordinator
    /// first.
    pub processes: Vec<ProcessEntry>,
    /// User + system CPU time of all child processes, s (multi-process modes).
    pub children_cpu_s: Option<f64>,
    /// CPU placement.
    pub pin: Pin,
    /// Multi-process runs: why that placement (`--pin auto`'s probe figures in lockstep).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub placement: Option<Placement>,
    /// Pid of this `shoal` (it names the run's iceoryx2 prefix `shl<uid>u<pid>x<n>_`).
    pub launcher_pid: u32,
    /// Wall time of the simulation itself, s.
    pub wall_time_s: f64,
    /// Multi-process modes: wall time from spawning the first process until every process
    /// had connected (announced `ready`), s.
    pub startup_s: Option<f64>,
    /// Coordinator ticks (formation rows, one per control period) per wall second.
    pub ticks_per_s: f64,
    /// Multi-process modes: the processes' resident memory once every one had connected.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory: Option<FleetMemory>,
}

/// Resident memory of a run's processes, measured once all had connected (before the first
/// tick: what start-up left; the run's rows are reserved and faulted in by then).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FleetMemory {
    /// Vehicle processes measured.
    pub vehicles: usize,
    /// PSS of all the run's processes and the launcher (each shared page split among its
    /// mappers: what the run costs the machine), bytes.
    pub total_pss_bytes: u64,
    /// Mean PSS of a vehicle process, bytes.
    pub vehicle_pss_bytes: u64,
    /// Mean RSS of a vehicle process (shared pages counted whole), bytes.
    pub vehicle_rss_bytes: u64,
    /// PSS of the coordinator, bytes.
    pub coordinator_pss_bytes: u64,
    /// PSS of the launcher (`shoal` itself), bytes.
    pub launcher_pss_bytes: u64,
}

impl FleetMemory {
    /// Measures `vehicles` and `coordinators` (pids) and this process.
    pub fn measure(vehicles: &[i32], coordinators: &[i32]) -> Self {
        let of = |pids: &[i32]| {
            pids.iter()
                .filter_map(|&p| shoal_ipc::capacity::process_memory(p))
                .fold((0u64, 0u64, 0usize), |(r, p, k), (rss, pss)| {
                    (r + rss, p + pss, k + 1)
                })
        };
        let (v_rss, v_pss, v_count) = of(vehicles);
        let (_, c_pss, _) = of(coordinators);
        let (_, l_pss, _) = of(&[std::process::id() as i32]);
        Self {
            vehicles: v_count,
            total_pss_bytes: v_pss + c_pss + l_pss,
            vehicle_pss_bytes: v_pss / v_count.max(1) as u64,
            vehicle_rss_bytes: v_rss / v_count.max(1) as u64,
            coordinator_pss_bytes: c_pss,
            launcher_pss_bytes: l_pss,
        }
    }
}

/// The formation figures of the vehicles' true positions at the control ticks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrueFormation {
    /// Shape error at the end, m.
    #[serde(with = "nan_as_null")]
    pub final_shape_error_m: f64,
    /// Largest shape error over the second half, m.
    pub worst_shape_error_m: f64,
    /// Center error at the end, m.
    #[serde(with = "nan_as_null")]
    pub final_center_error_m: f64,
    /// Largest center error over the second half, m.
    pub worst_center_error_m: f64,
}

/// Largest fleet whose `Phi` the summary writes out.
pub const PHI_MAX_VEHICLES: usize = 64;

/// The desired formation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationSpec {
    /// Transform name.
    pub jacobi: String,
    /// Phi, N rows of N (the last the centroid); empty for a fleet of more than
    /// [`PHI_MAX_VEHICLES`] (N^2 numbers: 24 MB of JSON at N = 1024; `jacobi` names it).
    pub phi: Vec<Vec<f64>>,
    /// rho_d, m.
    pub rho_d_m: Vec<[f64; 2]>,
    /// Slots relative to the center, m.
    pub slots_m: Vec<[f64; 2]>,
}

/// Fleet actuator limits: a limit every vehicle shares (one that differs between vehicles is
/// `null` here; each vehicle's own are in its `params`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Forward thrust (|tau_x|) limit, N.
    pub max_surge_force_n: Option<f64>,
    /// |tau_psi| limit, N m.
    pub max_yaw_moment_nm: Option<f64>,
}

impl Limits {
    /// The limits the vehicles of `sc` share.
    pub fn of(sc: &Scenario) -> Self {
        let shared = |f: fn(&shoal_core::model::VehicleParams) -> Option<f64>| {
            let first = sc.vehicles.first().and_then(|v| f(&v.params));
            sc.vehicles
                .iter()
                .all(|v| f(&v.params) == first)
                .then_some(first)
                .flatten()
        };
        Self {
            max_surge_force_n: shared(|p| p.max_surge_force_n),
            max_yaw_moment_nm: shared(|p| p.max_yaw_moment_nm),
        }
    }
}

/// One process of a multi-process run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessEntry {
    /// Which process.
    pub process: Target,
    /// Its pid.
    pub pid: i32,
    /// What it reported at its end (none if it died first).
    pub stats: Option<ProcessStats>,
}

/// Per-vehicle figures.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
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
    /// Last row's time, s (NaN, written `null`, without rows).
    #[serde(with = "nan_as_null")]
    pub final_t_s: f64,
    /// Final surge velocity, m/s.
    #[serde(with = "nan_as_null")]
    pub final_u_mps: f64,
    /// Final sway velocity, m/s.
    #[serde(with = "nan_as_null")]
    pub final_v_mps: f64,
    /// Final yaw rate, rad/s.
    #[serde(with = "nan_as_null")]
    pub final_r_radps: f64,
    /// |p_i - (q_cd + d_i)| at the last row, m: distance from its slot on the desired path.
    #[serde(with = "nan_as_null")]
    pub final_slot_error_m: f64,
    /// Its model as it ran (the preset resolved, every term of the general model and the
    /// actuator limits), so that its rows can be re-integrated from this file alone.
    pub params: shoal_core::model::VehicleParams,
}

/// Formation-level figures.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FormationSummary {
    /// Shape error at t = 0, m.
    #[serde(with = "nan_as_null")]
    pub initial_shape_error_m: f64,
    /// Shape error at the end, m.
    #[serde(with = "nan_as_null")]
    pub final_shape_error_m: f64,
    /// Center error at the end, m.
    #[serde(with = "nan_as_null")]
    pub final_center_error_m: f64,
    /// Largest center error after the shape settled (1 % time), m.
    pub max_center_error_after_settling_m: Option<f64>,
    /// First time after which the shape error stays below 1 % of its initial value, s.
    pub shape_error_1pct_time_s: Option<f64>,
    /// Rows in formation.csv.
    pub rows: u64,
}

/// JSON has no NaN: serde_json writes a NaN f64 as `null`; this reads `null` back as NaN.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(*x)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

impl Summary {
    /// Reads a results directory's `summary.json`.
    pub fn read(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{}: not a Shoal summary", path.display()))
    }

    /// The coordinator's counters (of its last incarnation), if it reported them.
    pub fn coordinator_stats(&self) -> Option<&shoal_ipc::stats::CoordinatorStats> {
        self.processes
            .iter()
            .rev()
            .filter(|p| p.process == Target::Coordinator)
            .find_map(|p| p.stats.as_ref()?.coordinator())
    }

    /// The compact table printed after a run (`results` names where the files are).
    pub fn table(&self, results: &Path) -> String {
        use std::fmt::Write as _;
        shoal_base::text::text(|t| {
            let f = &self.formation_result;
            writeln!(
                t,
                "scenario {} ({} vehicles, {}, {} s simulated in {:.3} s wall, {:.0} ticks/s)",
                self.scenario,
                self.n_vehicles,
                self.mode.name(),
                self.duration_s,
                self.wall_time_s,
                self.ticks_per_s
            )?;
            writeln!(
                t,
                "  {:>3}  {:>14}  {:>12}  {:>14}  {:>10}",
                "id", "slot error (m)", "peak |tau_x|", "peak |tau_psi|", "saturated"
            )?;
            for v in &self.vehicles {
                writeln!(
                    t,
                    "  {:>3}  {:>14.3e}  {:>10.2} N  {:>10.3} N m  {:>10}",
                    v.id,
                    v.final_slot_error_m,
                    v.peak_abs_tau_x_n,
                    v.peak_abs_tau_psi_nm,
                    v.saturation_count_tau_x + v.saturation_count_tau_psi
                )?;
            }
            let settle = f
                .shape_error_1pct_time_s
                .map_or_else(|| "never".to_owned(), |t| format!("{t:.2} s"));
            writeln!(t, "  formation: final shape error {:.3e} m, final center error {:.3e} m, shape error < 1 % after {settle}",
            f.final_shape_error_m, f.final_center_error_m)?;
            if let (Some(d), Some(at), Some([a, b])) = (
                self.safety.min_distance_m,
                self.safety.min_distance_t_s,
                self.safety.min_distance_ids,
            ) {
                writeln!(
                t,
                "  safety: closest approach {d:.3} m (vehicles {a} and {b} at {at} s), {} collisions (radius {} m)",
                self.safety.collisions, self.safety.safety_radius_m
            )?;
            }
            if !self.events.is_empty() {
                writeln!(t, "  faults: {} (events.jsonl)", self.faults.line())?;
            }
            if let Some(p) = &self.packets {
                let sum = |f: fn(&VehiclePackets) -> u64| p.iter().map(f).sum::<u64>();
                let (sent, heard, missed) = (sum(|v| v.sent), sum(|v| v.heard), sum(|v| v.missed));
                let share = 100.0 * missed as f64 / (heard + missed).max(1) as f64;
                writeln!(
                    t,
                    "  packets: {sent} sent, {heard} heard, {missed} missed ({share:.1} % of those meant for a vehicle)"
                )?;
            }
            writeln!(t, "  results in {}", results.display())
        })
    }
}

/// Reads `trajectory.csv` and returns per-vehicle figures (index id - 1), the safety
/// figures of the fleet and its true formation figures.
pub fn vehicles_from_csv(
    path: &Path,
    sc: &Scenario,
    desired_center_at: &dyn Fn(f64) -> [f64; 2],
) -> Result<(Vec<VehicleSummary>, SafetySummary, TrueFormation)> {
    let n = sc.n();
    let mut out: Vec<VehicleSummary> = sc
        .vehicles
        .iter()
        .map(|v| VehicleSummary {
            id: v.vehicle_id,
            params: v.params,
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
    // The rows come in time order: one step's positions at a time.
    let mut metrics = RunMetrics::new(sc);
    let control = |t_s: f64| sc.is_control_step((t_s / sc.dt_s).round() as u64);
    let mut step: (f64, Vec<(u32, Vector2<f64>)>) = (f64::NAN, Vec::with_capacity(n));
    let mut velocities = Vec::with_capacity(n);
    for row in TrajectoryRow::read(path)? {
        let row = row?;
        if row.t_s != step.0 {
            if !step.1.is_empty() {
                metrics.observe(step.0, control(step.0), &step.1, &velocities);
            }
            step.0 = row.t_s;
            step.1.clear();
            velocities.clear();
        }
        step.1
            .push((row.vehicle_id, Vector2::new(row.x_m, row.y_m)));
        velocities.push(row.vehicle_state().world_velocity_mps());
        let id = row.vehicle_id as usize;
        if id == 0 || id > n {
            bail!(
                "{}: vehicle id {id} outside 1..={n} (at t = {} s)",
                path.display(),
                row.t_s
            );
        }
        let v = &mut out[id - 1];
        v.rows += 1;
        v.final_t_s = row.t_s;
        last_xy[id - 1] = [row.x_m, row.y_m];
        v.final_u_mps = row.u_mps;
        v.final_v_mps = row.v_mps;
        v.final_r_radps = row.r_radps;
        v.peak_abs_tau_x_n = v.peak_abs_tau_x_n.max(row.surge_force_n.abs());
        v.peak_abs_tau_psi_nm = v.peak_abs_tau_psi_nm.max(row.yaw_moment_nm.abs());
        v.saturation_count_tau_x += u64::from(row.surge_saturated == 1);
        v.saturation_count_tau_psi += u64::from(row.yaw_saturated == 1);
    }
    if !step.1.is_empty() {
        metrics.observe(step.0, control(step.0), &step.1, &velocities);
    }
    for (i, v) in out.iter_mut().enumerate() {
        if v.rows > 0 {
            let c = desired_center_at(v.final_t_s);
            let slot = sc.slots_m[i];
            v.final_slot_error_m = ((last_xy[i][0] - c[0] - slot.x).powi(2)
                + (last_xy[i][1] - c[1] - slot.y).powi(2))
            .sqrt();
        }
    }
    let f = metrics.figures();
    let truth = TrueFormation {
        final_shape_error_m: f.final_shape_error_m,
        worst_shape_error_m: f.worst_shape_error_m,
        final_center_error_m: f.final_center_error_m,
        worst_center_error_m: f.worst_center_error_m,
    };
    Ok((out, f.safety, truth))
}

/// One vehicle's packets over a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehiclePackets {
    /// Vehicle id.
    pub id: u32,
    /// Reports it sent.
    pub sent: u64,
    /// Transmissions that reached it whole.
    pub heard: u64,
    /// Transmissions meant for it that did not (loss, half duplex, overlap).
    pub missed: u64,
}

/// The packet counts of `formation.csv`'s last row (`sent_i`, `heard_i`, `missed_i`), if the
/// run logged them (the law on the vehicles over a link).
pub fn packets_from_csv(path: &Path, n: usize) -> Result<Option<Vec<VehiclePackets>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let Some(first) = header.iter().position(|h| *h == "sent_1") else {
        return Ok(None);
    };
    let Some(last) = lines.rfind(|l| !l.is_empty()) else {
        return Ok(None);
    };
    let fields: Vec<&str> = last.split(',').collect();
    let count = |c: usize| -> Result<u64> {
        fields.get(c).and_then(|x| x.parse().ok()).with_context(|| {
            format!(
                "{}: column {} of the last row is not a count",
                path.display(),
                c + 1
            )
        })
    };
    (0..n)
        .map(|i| {
            let at = first + 3 * i;
            Ok(VehiclePackets {
                id: i as u32 + 1,
                sent: count(at)?,
                heard: count(at + 1)?,
                missed: count(at + 2)?,
            })
        })
        .collect::<Result<Vec<_>>>()
        .map(Some)
}

/// Reads `formation.csv` (of a fleet of `n`).
pub fn formation_from_csv(path: &Path, n: usize) -> Result<FormationSummary> {
    let mut rows: Vec<(f64, f64, f64)> = Vec::new();
    for row in FormationRow::read(path)? {
        let row = row?;
        if row.rho_error_m.len() + 1 != n {
            bail!(
                "{}: a formation of {} vehicles, the scenario has {n}",
                path.display(),
                row.rho_error_m.len() + 1
            );
        }
        rows.push((row.t_s, row.shape_error_m, row.center_error_m));
    }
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
