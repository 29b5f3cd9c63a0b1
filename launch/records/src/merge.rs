//! Gathering the rows that each process wrote into the user's CSV files. The vehicles' binary
//! records are merged by (t, vehicle id), which reproduces the in-process order exactly, and
//! formatted with the same function as in-process rows; the coordinator's formation records
//! are formatted to the text the in-process run writes of the same step. A record cut by its
//! writer's death is dropped, never passed on half-written.

use anyhow::{Context, Result};
use shoal_base::output::OutputDir;
use shoal_core::record::{
    push_trajectory_row, FormationRecord, TrajectoryColumns, TrajectoryRecord,
};
use shoal_core::scenario::Scenario;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::path::Path;

struct Key(f64, u32, usize);
impl PartialEq for Key {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o).is_eq()
    }
}
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Key {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0
            .total_cmp(&o.0)
            .then(self.1.cmp(&o.1))
            .then(self.2.cmp(&o.2))
    }
}

/// Merges `parts` (the vehicles' binary record files) into `DIR/name` under `header`, formatting
/// each record as its text row; returns the row count.
pub fn merge_trajectory(
    out: &OutputDir,
    name: &str,
    columns: TrajectoryColumns,
    parts: &[impl AsRef<Path>],
) -> Result<u64> {
    let header = columns.header();
    let bytes: Vec<Vec<u8>> = parts
        .iter()
        .map(|p| {
            std::fs::read(p.as_ref())
                .or_else(|e| {
                    if e.kind() == std::io::ErrorKind::NotFound {
                        Ok(Vec::new())
                    } else {
                        Err(e)
                    }
                })
                .with_context(|| format!("reading {}", p.as_ref().display()))
        })
        .collect::<Result<_>>()?;
    let mut iters: Vec<_> = bytes
        .iter()
        .map(|b| TrajectoryRecord::read_all(b).peekable())
        .collect();
    let key = |r: &TrajectoryRecord, part: usize| Key(r.t_s, r.vehicle_id, part);
    let mut heap = BinaryHeap::new();
    for (i, it) in iters.iter_mut().enumerate() {
        if let Some(r) = it.peek() {
            heap.push(Reverse(key(r, i)));
        }
    }
    let mut file = out.create(name)?;
    file.write_all(header.as_bytes())?;
    let mut buf = String::with_capacity(1 << 20);
    let mut rows = 0;
    while let Some(Reverse(Key(_, _, i))) = heap.pop() {
        if let Some(r) = iters[i].next() {
            push_trajectory_row(&mut buf, &r, columns);
            rows += 1;
        }
        if let Some(r) = iters[i].peek() {
            heap.push(Reverse(key(r, i)));
        }
        if buf.len() > 1 << 20 {
            file.write_all(buf.as_bytes())?;
            buf.clear();
        }
    }
    file.write_all(buf.as_bytes())?;
    file.commit()?;
    Ok(rows)
}

/// Formats the coordinator's formation records (complete ones only) into `DIR/name` under
/// `header`; several parts (coordinator restarts) are concatenated in order.
pub fn merge_formation(
    out: &OutputDir,
    name: &str,
    header: &str,
    layout: FormationRecord,
    parts: &[impl AsRef<Path>],
) -> Result<u64> {
    let mut file = out.create(name)?;
    file.write_all(header.as_bytes())?;
    let mut rows = 0;
    let mut buf = String::new();
    for p in parts {
        let bytes = match std::fs::read(p.as_ref()) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e).with_context(|| format!("reading {}", p.as_ref().display())),
        };
        buf.clear();
        for rec in layout.read_all(&bytes) {
            layout.push_row(&mut buf, rec);
            rows += 1;
        }
        file.write_all(buf.as_bytes())?;
    }
    file.commit()?;
    Ok(rows)
}

/// Vehicle `id`'s part file in a run's `.parts` directory.
pub fn vehicle_part(parts: &Path, id: u32) -> std::path::PathBuf {
    parts.join(format!("vehicle-{id}.rows"))
}

/// The part file of the coordinator's incarnation `incarnation`.
pub fn formation_part(parts: &Path, incarnation: u32) -> std::path::PathBuf {
    parts.join(format!("formation-{incarnation}.rows"))
}

/// Merges a run's parts (`parts`: its `.parts` directory) into `DIR/trajectory.csv` and
/// `DIR/formation.csv`.
pub fn merge_parts(out: &OutputDir, parts: &Path, sc: &Scenario) -> Result<()> {
    let vehicle_parts: Vec<_> = sc
        .vehicles
        .iter()
        .map(|v| vehicle_part(parts, v.vehicle_id))
        .collect();
    let mut formation_parts: Vec<_> = (0..)
        .map(|inc| formation_part(parts, inc))
        .take_while(|p| p.exists())
        .collect();
    formation_parts.truncate(1000);
    merge_trajectory(
        out,
        "trajectory.csv",
        sc.trajectory_columns(),
        &vehicle_parts,
    )?;
    merge_formation(
        out,
        "formation.csv",
        &sc.formation_header(),
        sc.formation_layout(),
        &formation_parts,
    )?;
    Ok(())
}
