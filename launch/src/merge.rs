//! Gathering the rows that each process wrote into the user's CSV files. Rows are merged by
//! (t, vehicle id), which reproduces the in-process order exactly; a last line without its end
//! of line (a process killed mid-write) is dropped, never passed on half-written.

use crate::output::OutputDir;
use anyhow::{Context, Result};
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

fn key(line: &str, part: usize) -> Key {
    let mut f = line.splitn(3, ',');
    let t = f
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or(f64::INFINITY);
    let id = f.next().and_then(|s| s.parse().ok()).unwrap_or(u32::MAX);
    Key(t, id, part)
}

/// Merges `parts` (trajectory part files) into `DIR/name` under `header`; returns the row count.
pub fn merge_trajectory(
    out: &OutputDir,
    name: &str,
    header: &str,
    parts: &[impl AsRef<Path>],
) -> Result<u64> {
    let texts: Vec<String> = parts
        .iter()
        .map(|p| {
            std::fs::read_to_string(p.as_ref())
                .or_else(|e| {
                    if e.kind() == std::io::ErrorKind::NotFound {
                        Ok(String::new())
                    } else {
                        Err(e)
                    }
                })
                .with_context(|| format!("reading {}", p.as_ref().display()))
        })
        .collect::<Result<_>>()?;
    let mut iters: Vec<_> = texts.iter().map(|t| complete_rows(t).peekable()).collect();
    let mut heap = BinaryHeap::new();
    for (i, it) in iters.iter_mut().enumerate() {
        if let Some(l) = it.peek() {
            heap.push(Reverse(key(l, i)));
        }
    }
    let mut file = out.create(name)?;
    file.write_all(header.as_bytes())?;
    let mut buf = String::with_capacity(1 << 20);
    let mut rows = 0;
    while let Some(Reverse(Key(_, _, i))) = heap.pop() {
        if let Some(l) = iters[i].next() {
            buf.push_str(l);
            buf.push('\n');
            rows += 1;
        }
        if let Some(l) = iters[i].peek() {
            heap.push(Reverse(key(l, i)));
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
