//! [`RowFile`]: how a process appends its rows (fixed-size binary records, commit word last)
//! to its part file through a shared mapping, so a killed process loses nothing it produced;
//! and [`last_trajectory_row`], where a restarted vehicle resumes.

use crate::shm::SharedMap;
use shoal_core::record::{FormationRecord, TrajectoryRecord};
use std::sync::atomic::Ordering;

/// Appends rows to a file through a shared memory mapping of it, so every row a process has
/// produced is in the file (the kernel's page cache) even if the process is killed the next
/// instant, without a `write` system call per row: at N = 64 the per-row `write` was one of the
/// costs the lockstep tick paid per vehicle (see `shoal bench`).
///
/// Rows are binary records whose commit word is written last: vehicles append
/// [`shoal_core::record::TrajectoryRecord`]s ([`RowFile::append_record`]), the coordinator
/// [`shoal_core::record::FormationRecord`]s ([`RowFile::append_committed`]); the launcher formats
/// them when it merges the parts. The file grows in reserved chunks (`fallocate`, so a full
/// disk is an error here and not a SIGBUS later); dropping the `RowFile` cuts it to the rows
/// written. A killed process leaves its last chunk's unwritten tail as zeros and perhaps a
/// record without its commit word: readers take the committed records only, and a restarted
/// process's reopen cuts the rest.
pub struct RowFile {
    file: std::fs::File,
    /// The file's reserved chunks, mapped (None after `finish`).
    map: Option<SharedMap>,
    len: usize,
}

/// Growth step of a [`RowFile`]: about 9,000 trajectory rows.
const ROW_CHUNK_BYTES: usize = 1 << 20;

/// How far a [`RowFile`] faults its pages in ahead of its rows when it grows, bytes (~37,000
/// trajectory rows).
const ROW_POPULATE_AHEAD_BYTES: usize = 4 << 20;

const PAGE_BYTES: usize = 4096;

/// Most a [`RowFile::reserve`] reserves ahead, bytes (a long run grows past it a chunk at a
/// time rather than taking its whole disk space at the start).
pub const ROW_RESERVE_MAX_BYTES: usize = 256 << 20;

impl RowFile {
    /// Creates (truncates) `path` for binary trajectory records
    /// ([`shoal_core::record::TrajectoryRecord`]; no header).
    pub fn create_records(path: &std::path::Path) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)?;
        Self::over(file, 0)
    }

    /// Opens a record file for appending (a restarted process continues its own file): a
    /// record cut by the previous incarnation's death, and the zeroed tail of its last chunk,
    /// are dropped.
    pub fn append_records_to(path: &std::path::Path) -> std::io::Result<Self> {
        Self::reopen(path, |bytes| {
            TrajectoryRecord::read_all(bytes).count() * TrajectoryRecord::BYTES
        })
    }

    /// Opens (or creates) a coordinator's formation record file for appending (a restarted
    /// process continues its own file): a record cut by the previous incarnation's death,
    /// and the zeroed tail of its last chunk, are dropped.
    pub fn append_formation_records_to(
        path: &std::path::Path,
        layout: FormationRecord,
    ) -> std::io::Result<Self> {
        Self::reopen(path, |bytes| {
            layout.read_all(bytes).count() * layout.bytes()
        })
    }

    /// Opens (or creates) a coordinator's replay record file for appending: a record cut by
    /// the previous incarnation's death is dropped.
    pub fn append_tick_records_to(
        path: &std::path::Path,
        layout: shoal_core::record::TickLayout,
    ) -> std::io::Result<Self> {
        Self::reopen(path, |bytes| {
            layout.read_all(bytes).count() * layout.bytes()
        })
    }

    /// Opens (or creates) `path` and cuts it to the first `keep(contents)` bytes, to append
    /// after them.
    fn reopen(path: &std::path::Path, keep: impl Fn(&[u8]) -> usize) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)?;
        let keep = keep(&std::fs::read(path)?);
        file.set_len(keep as u64)?;
        Self::over(file, keep)
    }

    /// Reserves room for `bytes` more now (at most [`ROW_RESERVE_MAX_BYTES`] ahead; beyond,
    /// the file grows a chunk at a time): a process that knows how much it will write reserves
    /// it before its run, so no row in the run pays for growing the file (an allocation and a
    /// first write fault: ~1 ms here, once per process per chunk, and in lockstep on one CPU
    /// all processes cross a chunk in the same tick).
    pub fn reserve(&mut self, bytes: usize) -> std::io::Result<()> {
        let bytes = bytes.min(ROW_RESERVE_MAX_BYTES);
        if self.len + bytes > self.cap() {
            self.grow(bytes)?;
        }
        self.populate(bytes);
        Ok(())
    }

    /// Appends one record: its bytes, then its commit word, so that a reader (after this
    /// process's death, even mid-append) sees either the whole record or none of it.
    pub fn append_record(
        &mut self,
        r: &shoal_core::record::TrajectoryRecord,
    ) -> std::io::Result<()> {
        let n = TrajectoryRecord::BYTES;
        if self.len + n > self.cap() {
            self.grow(n)?;
            self.populate(ROW_POPULATE_AHEAD_BYTES);
        }
        if let Some(map) = &self.map {
            let mut body = *r;
            body.commit = 0;
            // SAFETY: `len + n <= cap`, the mapped length; the source is a distinct value.
            // Records start at multiples of 168 bytes in a page-aligned mapping, so the commit
            // word (offset 164) is 4-byte aligned for the atomic store.
            unsafe {
                let at = map.as_ptr().add(self.len);
                std::ptr::copy_nonoverlapping(body.as_bytes().as_ptr(), at, n);
                let commit = &*at
                    .add(TrajectoryRecord::COMMIT_OFFSET)
                    .cast::<std::sync::atomic::AtomicU32>();
                commit.store(r.commit, Ordering::Release);
            }
            self.len += n;
        }
        Ok(())
    }

    /// A row file over `file` whose first `len` bytes are kept, with its first chunk already
    /// reserved and mapped: reserving one (`posix_fallocate` of a fresh file on ext4) took
    /// ~0.5 ms here, which, left to the first row, lands in a lockstep run's first tick once
    /// per process (32 ms at N = 64 on one CPU) instead of in its start-up.
    /// Appends one record whose last 4 bytes are its commit word, 4-byte aligned in the file
    /// (records of a size that is a multiple of 8, from the file's start): its other bytes
    /// first, then the commit word, so that a reader (after this process's death, even
    /// mid-append) sees either the whole record or none of it.
    pub fn append_committed(&mut self, rec: &[u8]) -> std::io::Result<()> {
        let n = rec.len();
        if n < 4 || !n.is_multiple_of(4) || !self.len.is_multiple_of(4) {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "a committed record must be 4-byte aligned and hold its commit word",
            ));
        }
        if self.len + n > self.cap() {
            self.grow(n)?;
            self.populate(ROW_POPULATE_AHEAD_BYTES);
        }
        if let Some(map) = &self.map {
            let mut commit = [0u8; 4];
            commit.copy_from_slice(&rec[n - 4..]);
            // SAFETY: `len + n <= cap`, the mapped length; the source is a distinct buffer.
            // The commit word's offset, `len + n - 4`, is a multiple of 4 (both checked) in a
            // page-aligned mapping, aligned for the atomic store.
            unsafe {
                let at = map.as_ptr().add(self.len);
                std::ptr::copy_nonoverlapping(rec.as_ptr(), at, n - 4);
                let word = &*at.add(n - 4).cast::<std::sync::atomic::AtomicU32>();
                word.store(u32::from_le_bytes(commit), Ordering::Release);
            }
            self.len += n;
        }
        Ok(())
    }

    fn over(file: std::fs::File, len: usize) -> std::io::Result<Self> {
        let mut rows = Self {
            file,
            map: None,
            len,
        };
        rows.grow(0)?;
        rows.populate(0);
        Ok(rows)
    }

    fn cap(&self) -> usize {
        self.map.as_ref().map_or(0, SharedMap::len)
    }

    /// Maps the file again with room for at least `extra` more bytes.
    fn grow(&mut self, extra: usize) -> std::io::Result<()> {
        let old = self.cap();
        let want = (self.len + extra).max(old + ROW_CHUNK_BYTES);
        let cap = want.div_ceil(ROW_CHUNK_BYTES) * ROW_CHUNK_BYTES;
        // Reserved, not just sized, so a full disk is an error here and not a SIGBUS in a tick.
        // A filesystem without fallocate gets a plain (sparse) size, as posix_fallocate's
        // emulation would have written zeros instead.
        match rustix::fs::fallocate(
            &self.file,
            rustix::fs::FallocateFlags::empty(),
            old as u64,
            (cap - old) as u64,
        ) {
            Ok(()) => {}
            Err(rustix::io::Errno::OPNOTSUPP) => self.file.set_len(cap as u64)?,
            Err(e) => return Err(e.into()),
        }
        self.map = None;
        let map = SharedMap::new(&self.file, cap)?;
        // Read-ahead off: faulting a page of a fresh file read ahead its zero pages (crossing
        // a file's first MiB cost every process ~0.5 ms in one tick). A hint: failing it
        // costs speed only.
        let _ = map.advise(0, cap, rustix::mm::Advice::Random);
        self.map = Some(map);
        Ok(())
    }

    /// Faults in the pages of the next `bytes` (at least the page the next row goes to, at
    /// most [`ROW_POPULATE_AHEAD_BYTES`]) now, not in a tick. Measured here (ext4, N = 6
    /// lockstep on one CPU): the first write fault on a freshly reserved file took
    /// 0.35-0.6 ms; faulted in at start, the run's rows take no page fault at all (+6 % ticks/s
    /// at N = 6). Only what is asked for: faulting in a whole 1 MiB chunk for a short run's
    /// 170 KB of rows cost every vehicle 1 MiB of resident page cache (1 GiB at N = 1024).
    /// A hint: failing it (populate: Linux < 5.14) costs speed only.
    fn populate(&self, bytes: usize) {
        let Some(map) = &self.map else { return };
        let cap = map.len();
        let from = self.len & !(PAGE_BYTES - 1);
        let ahead = (cap - from)
            .min(ROW_POPULATE_AHEAD_BYTES)
            .min((self.len + bytes.max(1)).next_multiple_of(PAGE_BYTES) - from);
        if map
            .advise(from, ahead, rustix::mm::Advice::LinuxPopulateWrite)
            .is_err()
            && self.len < cap
        {
            // SAFETY: `len < cap`, within the mapping; the byte past every row written is zero
            // and written with zero (faulting its page in now, not in a tick).
            unsafe { std::ptr::write_volatile(map.as_ptr().add(self.len), 0u8) };
        }
    }

    /// Unmaps and cuts the file to the rows written (also done on drop; this reports errors).
    pub fn finish(mut self) -> std::io::Result<()> {
        self.close()
    }

    fn close(&mut self) -> std::io::Result<()> {
        if self.map.take().is_some() {
            self.file.set_len(self.len as u64)?;
        }
        Ok(())
    }
}

impl Drop for RowFile {
    fn drop(&mut self) {
        if let Err(e) = self.close() {
            tracing::warn!("cutting a row file to its rows: {e}");
        }
    }
}

/// The coordinator's replay record beside its part file `rows` (its [`TickRecord`]s,
/// realtime runs only).
///
/// [`TickRecord`]: shoal_core::record::TickRecord
pub fn ticks_path(rows: &std::path::Path) -> std::path::PathBuf {
    rows.with_extension("ticks")
}

/// The last complete record of a vehicle's part file: (t, state). A restarted vehicle resumes
/// from it: its body stayed where it was while its process was down.
pub fn last_trajectory_row(path: &std::path::Path) -> Option<TrajectoryRecord> {
    let bytes = std::fs::read(path).ok()?;
    TrajectoryRecord::read_all(&bytes).last()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh row file path in a directory removed with the guard.
    fn scratch() -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rows.bin");
        (dir, path)
    }

    /// A 24-byte committed record holding `i`.
    fn committed(i: u64) -> [u8; 24] {
        let mut r = [0u8; 24];
        r[..8].copy_from_slice(&i.to_le_bytes());
        r[20..].copy_from_slice(&TrajectoryRecord::COMMITTED.to_le_bytes());
        r
    }

    #[test]
    fn committed_records_are_cut_to_their_count_across_chunk_growth() {
        let (_dir, path) = scratch();
        let mut rows = RowFile::create_records(&path).unwrap();
        let n = 3 * ROW_CHUNK_BYTES / 24;
        for i in 0..n {
            rows.append_committed(&committed(i as u64)).unwrap();
        }
        // A record that would leave the commit word unaligned is refused, not written.
        rows.append_committed(&[0u8; 6]).unwrap_err();
        rows.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), n * 24);
        for (i, r) in bytes.chunks(24).enumerate() {
            assert_eq!(r, committed(i as u64));
        }
    }

    #[test]
    fn a_row_file_reserved_for_its_run_takes_every_row_without_growing() {
        use shoal_core::record::trajectory_bytes;
        let (_dir, path) = scratch();
        let mut rows = RowFile::create_records(&path).unwrap();
        // Three chunks' worth: without the reservation the file grows twice on the way.
        let n = 3 * ROW_CHUNK_BYTES / TrajectoryRecord::BYTES;
        rows.reserve(trajectory_bytes(n as u64)).unwrap();
        let reserved = rows.cap();
        assert!(reserved >= n * TrajectoryRecord::BYTES);
        let mapped_at = rows.map.as_ref().unwrap().as_ptr();
        for i in 0..n {
            rows.append_record(&record(i as f64)).unwrap();
        }
        assert_eq!(rows.cap(), reserved, "the file grew after its reservation");
        assert_eq!(rows.map.as_ref().unwrap().as_ptr(), mapped_at);
        // A reservation never shrinks or moves what is there.
        rows.reserve(0).unwrap();
        assert_eq!(rows.cap(), reserved);
        rows.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), n * TrajectoryRecord::BYTES);
        let read: Vec<_> = TrajectoryRecord::read_all(&bytes).collect();
        assert_eq!(read.len(), n);
        assert_eq!(read[n - 1], record((n - 1) as f64));
    }

    #[test]
    fn formation_records_of_a_killed_writer_survive_a_cut_one_is_dropped_and_a_restart_resumes() {
        let layout = FormationRecord::new(1);
        let rec = |t_s: f64| {
            let step = shoal_core::formation::FormationStep {
                commands_mps2: vec![nalgebra::Vector2::zeros()],
                center_m: nalgebra::Vector2::zeros(),
                reference: shoal_core::trajectory::CenterReference {
                    position_m: nalgebra::Vector2::zeros(),
                    velocity_mps: nalgebra::Vector2::zeros(),
                    acceleration_mps2: nalgebra::Vector2::zeros(),
                },
                rho_error_m: Vec::new(),
                shape_error_m: t_s,
                ages_s: Vec::new(),
                packets: Vec::new(),
                center_error_m: 0.0,
            };
            let mut b = Vec::new();
            layout.push(&mut b, t_s, &step);
            b
        };
        let (_dir, path) = scratch();
        let mut rows = RowFile::append_formation_records_to(&path, layout).unwrap();
        rows.append_committed(&rec(0.0)).unwrap();
        rows.append_committed(&rec(0.01)).unwrap();
        // Killed mid-append: the next record's bytes are there, its commit word is not.
        let mut cut = rec(0.02);
        let at = cut.len() - 4;
        cut[at..].fill(0);
        rows.append_committed(&cut).unwrap();
        // A killed process runs no destructor: the file keeps its reserved, unwritten tail.
        std::mem::forget(rows);
        let raw = std::fs::read(&path).unwrap();
        assert_eq!(raw.len(), ROW_CHUNK_BYTES);
        assert_eq!(layout.read_all(&raw).count(), 2);
        let mut again = RowFile::append_formation_records_to(&path, layout).unwrap();
        again.append_committed(&rec(0.03)).unwrap();
        again.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 3 * layout.bytes());
        let times: Vec<_> = layout
            .read_all(&bytes)
            .map(|r| layout.time_and_shape_error(r).unwrap().0)
            .collect();
        assert_eq!(times, [0.0, 0.01, 0.03]);
    }

    fn record(t_s: f64) -> TrajectoryRecord {
        let mut r = TrajectoryRecord::new(
            t_s,
            3,
            &shoal_core::model::VehicleState {
                x_m: t_s,
                ..Default::default()
            },
            &shoal_core::orientation::OrientationOutput {
                inputs: shoal_core::model::Inputs::default(),
                psi_d_rad: 0.0,
                psi_d_dot_radps: 0.0,
                psi_d_ddot_radps2: 0.0,
                surge_saturated: false,
                yaw_saturated: false,
            },
            nalgebra::Vector2::new(0.5, -0.5),
            nalgebra::Vector2::zeros(),
        );
        r.saturated = 2;
        r
    }

    #[test]
    fn records_of_a_killed_writer_survive_a_cut_one_is_dropped_and_a_restart_resumes() {
        let (_dir, path) = scratch();
        let mut rows = RowFile::create_records(&path).unwrap();
        for k in 0..3 {
            rows.append_record(&record(f64::from(k))).unwrap();
        }
        // Killed mid-append: the body of a fourth record is there, its commit word is not.
        let mut cut = record(3.0);
        cut.commit = 0;
        rows.append_record(&cut).unwrap();
        std::mem::forget(rows);
        let raw = std::fs::read(&path).unwrap();
        assert_eq!(
            raw.len(),
            ROW_CHUNK_BYTES,
            "the reserved tail is still there"
        );
        let got: Vec<TrajectoryRecord> = TrajectoryRecord::read_all(&raw).collect();
        assert_eq!(got, [record(0.0), record(1.0), record(2.0)]);
        let last = last_trajectory_row(&path).unwrap();
        assert_eq!((last.t_s, last.vehicle_state().x_m), (2.0, 2.0));
        let mut again = RowFile::append_records_to(&path).unwrap();
        again.append_record(&record(9.0)).unwrap();
        again.finish().unwrap();
        let raw = std::fs::read(&path).unwrap();
        assert_eq!(raw.len(), 4 * TrajectoryRecord::BYTES);
        let t: Vec<f64> = TrajectoryRecord::read_all(&raw).map(|r| r.t_s).collect();
        assert_eq!(t, [0.0, 1.0, 2.0, 9.0]);
    }
}
