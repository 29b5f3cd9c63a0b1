//! Gathering the rows that each process wrote into the user's CSV files. The vehicles' binary
//! records are merged by (t, vehicle id), which reproduces the in-process order exactly, and
//! formatted with the same function as in-process rows; a record or line cut by its writer's
//! death is dropped, never passed on half-written.

use crate::output::OutputDir;
use anyhow::{Context, Result};
use shoal_shared::record::{push_trajectory_row, TrajectoryRecord};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::path::Path;

/// Complete lines of a part file after its header.
fn complete_rows(text: &str) -> impl Iterator<Item = &str> {
    let end = text.rfind('\n').map_or(0, |i| i + 1);
    text[..end].lines().skip(1)
}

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
    header: &str,
    parts: &[impl AsRef<Path>],
) -> Result<u64> {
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
            push_trajectory_row(&mut buf, &r);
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

/// Copies a formation part (complete rows only) to `DIR/name`; several parts (coordinator
/// restarts) are concatenated in order.
pub fn merge_formation(
    out: &OutputDir,
    name: &str,
    header: &str,
    parts: &[impl AsRef<Path>],
) -> Result<u64> {
    let mut file = out.create(name)?;
    file.write_all(header.as_bytes())?;
    let mut rows = 0;
    for p in parts {
        let text = match std::fs::read_to_string(p.as_ref()) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e).with_context(|| format!("reading {}", p.as_ref().display())),
        };
        let mut buf = String::with_capacity(text.len());
        for l in complete_rows(&text) {
            buf.push_str(l);
            buf.push('\n');
            rows += 1;
        }
        file.write_all(buf.as_bytes())?;
    }
    file.commit()?;
    Ok(rows)
}
