//! `shoal replay DIR --out OUT`: an exact re-run of a realtime run from the record its processes
//! kept (`DIR/replay/`: the part files they wrote, see [`keep_record`]).
//!
//! What a realtime run's rows depend on beyond its scenario is what the scheduler chose: which
//! state sample of each vehicle the coordinator used at each tick, and which command each
//! vehicle applied at each step (or that it held, in safe mode), and where a process died or
//! was restarted. Each vehicle's rows record the command it followed (tick and coordinator
//! incarnation) and the incarnation that logged them; each coordinator incarnation's
//! `formation-K.ticks` records, per tick, the sample of each vehicle it held (step and sender
//! incarnation), who it lost and took back. With those, no process depends on another's
//! timing, so the replay runs them in dependency order, in this process, through their own
//! state machines (`shoal_vehicle::replay`, `shoal_coordinator::replay`): every vehicle first
//! (its rows checked against the record, step by step, and the states it sent kept), then
//! each coordinator incarnation on the samples its record names (its formation records
//! checked), then every command a vehicle followed against the one the replayed coordinator
//! wrote. The first mismatch is reported as a [`Divergence`] naming the process and the step or
//! tick. (A lockstep interleaving could not feed them: a coordinator thawed after a SIGSTOP
//! used samples from the vehicles' future.)

use anyhow::{Context, Result};
use shoal_base::error::BadInput;
use shoal_base::output::OutputDir;
use shoal_coordinator::replay::{replay_coordinator, CoordinatorReplay};
use shoal_core::record::{Divergence, FormationRecord, TickLayout, TickRecord, TrajectoryRecord};
use shoal_core::scenario::Scenario;
use shoal_ipc::rowfile::{ticks_path, RowFile};
use shoal_records::merge;
use shoal_vehicle::replay::{replay_vehicle, VehicleReplay};
use std::path::{Path, PathBuf};

/// The record's directory in a results directory.
pub const RECORD_DIR: &str = "replay";

/// Keeps a realtime run's parts (`parts`, merged already) as its replay record, `DIR/replay/`,
/// each cut to its committed records (a killed process leaves its reserved tail as zeros): by
/// reopening it as its process would and closing it again.
pub fn keep_record(sc: &Scenario, dir: &Path, parts: &Path) -> Result<()> {
    let tick_layout = TickLayout { n: sc.n() };
    for e in std::fs::read_dir(parts).with_context(|| format!("reading {}", parts.display()))? {
        let path = e?.path();
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        let reopened = if name.starts_with("vehicle-") && name.ends_with(".rows") {
            RowFile::append_records_to(&path)
        } else if name.starts_with("formation-") && name.ends_with(".rows") {
            RowFile::append_formation_records_to(&path, sc.formation_layout())
        } else if name.ends_with(".ticks") {
            RowFile::append_tick_records_to(&path, tick_layout)
        } else {
            continue;
        };
        reopened
            .and_then(RowFile::finish)
            .with_context(|| format!("cutting {} to its records", path.display()))?;
    }
    let record = dir.join(RECORD_DIR);
    if record.exists() {
        std::fs::remove_dir_all(&record)
            .with_context(|| format!("removing {}", record.display()))?;
    }
    std::fs::rename(parts, &record)
        .with_context(|| format!("keeping the replay record in {}", record.display()))
}

/// What a replay made, checked against the record.
#[derive(Debug)]
pub struct Replayed {
    /// Entry i: vehicle i + 1.
    pub vehicles: Vec<VehicleReplay>,
    /// Per coordinator incarnation (0, 1, ...): what it made, cut to what its process logged.
    pub coordinators: Vec<CoordinatorReplay>,
    /// Ticks replayed, over every incarnation.
    pub ticks: usize,
}

fn read_or_empty(path: &Path) -> Result<Vec<u8>> {
    match std::fs::read(path) {
        Ok(b) => Ok(b),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// Replays the record in `record` (a `DIR/replay/`) of a run of `sc`.
pub fn replay_record(sc: &Scenario, record: &Path) -> Result<Replayed> {
    let mut vehicles = Vec::with_capacity(sc.n());
    for v in &sc.vehicles {
        let bytes = read_or_empty(&merge::vehicle_part(record, v.vehicle_id))?;
        let rows: Vec<TrajectoryRecord> = TrajectoryRecord::read_all(&bytes).collect();
        vehicles.push(replay_vehicle(sc, v.vehicle_id, &rows)?);
    }
    let layout = sc.formation_layout();
    let tick_layout = TickLayout { n: sc.n() };
    let mut coordinators = Vec::new();
    let mut ticks_replayed = 0;
    for inc in 0u32.. {
        let part = merge::formation_part(record, inc);
        let ticks_file = ticks_path(&part);
        if !ticks_file.exists() {
            if inc == 0 {
                return Err(BadInput(format!(
                    "{}: no coordinator record (formation-0.ticks): the run was not recorded for replay",
                    record.display()
                ))
                .into());
            }
            break;
        }
        let tick_bytes = read_or_empty(&ticks_file)?;
        let ticks: Vec<TickRecord> = tick_layout.read_all(&tick_bytes).collect();
        ticks_replayed += ticks.len();
        let mut made = replay_coordinator(
            sc,
            crate::laws::law_for(sc)?,
            inc,
            &ticks,
            |i, step, vinc| {
                vehicles
                    .get(i)
                    .and_then(|v| v.samples.get(&(vinc, step)).copied())
            },
        )?;
        let recorded = read_or_empty(&part)?;
        check_formation(sc, layout, inc, &ticks, &recorded, &mut made)?;
        coordinators.push(made);
    }
    check_commands(sc, &vehicles, &coordinators)?;
    Ok(Replayed {
        vehicles,
        coordinators,
        ticks: ticks_replayed,
    })
}

/// Checks the formation records a coordinator incarnation's replay made against its part: the
/// same records, byte for byte, except that a process killed inside its last tick's step (its
/// tick record written, its formation record not) made one fewer.
fn check_formation(
    sc: &Scenario,
    layout: FormationRecord,
    inc: u32,
    ticks: &[TickRecord],
    recorded: &[u8],
    made: &mut CoordinatorReplay,
) -> Result<(), Divergence> {
    let recorded: Vec<&[u8]> = layout.read_all(recorded).collect();
    let process = format!("the coordinator (incarnation {inc})");
    let last_tick = ticks.last().map(|t| t.k);
    if made.records.len() == recorded.len() + 1 && made.record_ticks.last().copied() == last_tick {
        made.records.pop();
        made.record_ticks.pop();
    }
    for (j, rec) in made.records.iter().enumerate() {
        let k = made.record_ticks[j];
        let Some(want) = recorded.get(j) else {
            return Err(Divergence::at_step(
                process,
                "tick",
                k,
                sc.time_s(k),
                format!(
                    "it makes a formation record its process did not log (the record holds {})",
                    recorded.len()
                ),
            ));
        };
        if rec.as_slice() != *want {
            let at = rec
                .chunks(8)
                .zip(want.chunks(8))
                .position(|(a, b)| a != b)
                .unwrap_or(0);
            return Err(Divergence::at_step(
                process,
                "tick",
                k,
                sc.time_s(k),
                format!(
                    "its formation record differs from the record in value {at} of {}",
                    rec.len() / 8
                ),
            ));
        }
    }
    if recorded.len() > made.records.len() {
        return Err(Divergence {
            process,
            at: format!("its end (tick {})", last_tick.unwrap_or(0)),
            what: format!(
                "its process logged {} formation records, the replay makes {}",
                recorded.len(),
                made.records.len()
            ),
        });
    }
    Ok(())
}

/// Checks every command a vehicle followed against the one the replayed coordinator wrote.
fn check_commands(
    sc: &Scenario,
    vehicles: &[VehicleReplay],
    coordinators: &[CoordinatorReplay],
) -> Result<(), Divergence> {
    for (i, v) in vehicles.iter().enumerate() {
        for r in &v.rows {
            if r.order != TrajectoryRecord::FOLLOWED
                || r.command_seq == TrajectoryRecord::NO_COMMAND
            {
                continue;
            }
            let k = sc.step_of(r.t_s).unwrap_or_default();
            let written = coordinators
                .get(r.command_incarnation as usize)
                .and_then(|c| c.commands.get(&r.command_seq))
                .and_then(|c| c.get(i).copied().flatten());
            let same = written.is_some_and(|u| {
                u.x.to_bits() == r.u1_mps2.to_bits() && u.y.to_bits() == r.u2_mps2.to_bits()
            });
            if !same {
                let wrote = written.map_or("no command for it".to_owned(), |u| {
                    format!("({}, {})", u.x, u.y)
                });
                return Err(Divergence::at_step(
                    format!("vehicle {} (incarnation {})", i + 1, r.incarnation),
                    "step",
                    k,
                    r.t_s,
                    format!(
                        "it followed the command of tick {} of coordinator incarnation {}, ({}, {}); the replayed coordinator wrote {wrote}",
                        r.command_seq, r.command_incarnation, r.u1_mps2, r.u2_mps2
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Writes a replay's rows into `out` as `trajectory.csv` and `formation.csv` (through the same
/// merge as a run's parts).
fn write_results(sc: &Scenario, out: &OutputDir, replayed: &Replayed) -> Result<()> {
    let parts = out.join(".parts");
    std::fs::create_dir_all(&parts).context("creating the parts directory")?;
    for (v, made) in sc.vehicles.iter().zip(&replayed.vehicles) {
        let bytes: Vec<u8> = made
            .rows
            .iter()
            .flat_map(|r| r.as_bytes().iter().copied())
            .collect();
        std::fs::write(merge::vehicle_part(&parts, v.vehicle_id), bytes)
            .context("writing a vehicle's replayed rows")?;
    }
    for (inc, c) in replayed.coordinators.iter().enumerate() {
        let bytes = c.records.concat();
        std::fs::write(merge::formation_part(&parts, inc as u32), bytes)
            .context("writing the coordinator's replayed rows")?;
    }
    merge::merge_parts(out, &parts, sc)?;
    std::fs::remove_dir_all(&parts).context("removing the parts directory")
}

/// The first line where two files differ, 1-based (None: the same bytes).
fn first_different_line(a: &[u8], b: &[u8]) -> Option<usize> {
    if a == b {
        return None;
    }
    let mut la = a.split(|&c| c == b'\n');
    let mut lb = b.split(|&c| c == b'\n');
    let mut line = 1;
    loop {
        match (la.next(), lb.next()) {
            (Some(x), Some(y)) if x == y => line += 1,
            _ => return Some(line),
        }
    }
}

/// What a replay did: it wrote `out`, whose `trajectory.csv` and `formation.csv` are the run's
/// byte for byte.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    /// The run replayed.
    pub dir: PathBuf,
    /// Where the replay wrote its results.
    pub out: PathBuf,
    /// Vehicles replayed.
    pub vehicles: usize,
    /// Coordinator incarnations replayed.
    pub coordinator_incarnations: usize,
    /// Ticks replayed, over every incarnation.
    pub ticks: usize,
    /// Rows of `trajectory.csv`.
    pub trajectory_rows: usize,
    /// Rows of `formation.csv`.
    pub formation_rows: usize,
}

impl std::fmt::Display for ReplayOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "replayed {}: {} vehicle(s), {} coordinator incarnation(s), {} ticks; trajectory.csv ({} rows) and formation.csv ({} rows) in {} are the run's, byte for byte",
            self.dir.display(),
            self.vehicles,
            self.coordinator_incarnations,
            self.ticks,
            self.trajectory_rows,
            self.formation_rows,
            self.out.display()
        )
    }
}

/// `shoal replay DIR --out OUT`: replays the realtime run in `dir` into `out` (its files
/// replaced with `force`) and checks the result against the run's, byte for byte.
pub fn replay(dir: &Path, out: &Path, force: bool) -> Result<ReplayOutcome> {
    let record = dir.join(RECORD_DIR);
    if !record.is_dir() {
        return Err(BadInput(format!(
            "{}: no replay record ({}/): realtime runs keep one (unless run with --no-replay-record); a lockstep or in-process run is reproduced by running its scenario.toml again",
            dir.display(),
            record.display()
        ))
        .into());
    }
    if out.exists() && dir.canonicalize().ok() == out.canonicalize().ok() {
        return Err(BadInput(format!(
            "--out {}: is the run being replayed",
            out.display()
        ))
        .into());
    }
    let scenario = dir.join("scenario.toml");
    let sc = Scenario::load(&scenario)?;
    // The processes' state machines log their decisions as they make them; replayed, they
    // are the record's, not news.
    let replayed =
        tracing::subscriber::with_default(tracing::subscriber::NoSubscriber::default(), || {
            replay_record(&sc, &record)
        })?;
    let out_dir = OutputDir::prepare(out, force).map_err(|e| BadInput(format!("{e:#}")))?;
    let source =
        std::fs::read(&scenario).with_context(|| format!("reading {}", scenario.display()))?;
    out_dir.write("scenario.toml", &source)?;
    write_results(&sc, &out_dir, &replayed)?;
    for name in ["trajectory.csv", "formation.csv"] {
        let a = std::fs::read(dir.join(name))
            .with_context(|| format!("reading {}", dir.join(name).display()))?;
        let b = std::fs::read(out_dir.join(name))?;
        if let Some(line) = first_different_line(&a, &b) {
            anyhow::bail!(
                "the replay's {name} differs from the run's at line {line} ({} and {}): the record and the run's results disagree",
                dir.join(name).display(),
                out_dir.join(name).display()
            );
        }
    }
    Ok(ReplayOutcome {
        dir: dir.to_owned(),
        out: out.to_owned(),
        vehicles: sc.n(),
        coordinator_incarnations: replayed.coordinators.len(),
        ticks: replayed.ticks,
        trajectory_rows: replayed.vehicles.iter().map(|v| v.rows.len()).sum(),
        formation_rows: replayed.coordinators.iter().map(|c| c.records.len()).sum(),
    })
}
