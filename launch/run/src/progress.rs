//! A run's progress on stderr ([`RunProgress`], indicatif): only on a terminal and not
//! `--quiet`; an in-process run reports its steps, a multi-process one is followed from the
//! coordinator's formation records as they are written (`last_formation_row`).

use shoal_core::formation::FormationStep;
use shoal_core::scenario::Scenario;
use std::io::IsTerminal;

/// Progress on stderr (indicatif), only when stderr is a terminal and not --quiet.
pub struct RunProgress {
    bar: Option<indicatif::ProgressBar>,
    every: u64,
    dt_s: f64,
    /// Layout of the coordinator's formation records.
    layout: shoal_core::record::FormationRecord,
}

impl RunProgress {
    /// A bar for a run of `sc`, unless `quiet` or stderr is not a terminal.
    pub fn new(sc: &Scenario, quiet: bool) -> Self {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(sc.steps + 1);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:30} t = {msg} {per_sec} ETA {eta}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        Self {
            bar,
            // A multiple of the control period: only control steps report.
            every: sc.next_control_step((sc.steps / 200).max(1)),
            dt_s: sc.dt_s,
            layout: sc.formation_layout(),
        }
    }

    /// Step `k` of an in-process run.
    pub fn step(&self, k: u64, step: &FormationStep) {
        if let Some(bar) = &self.bar {
            if k.is_multiple_of(self.every) {
                bar.set_position(k);
                bar.set_message(format!(
                    "{:.1} s, shape error {:.2e} m",
                    k as f64 * self.dt_s,
                    step.shape_error_m
                ));
            }
        }
    }

    /// Progress from the last complete record of a formation part being written by another
    /// process.
    pub fn follow_rows_file(&self, path: &std::path::Path) {
        let Some(bar) = &self.bar else { return };
        let Some((t_s, shape)) = last_formation_row(path, self.layout) else {
            return;
        };
        bar.set_position((t_s / self.dt_s).round() as u64);
        bar.set_message(format!("{t_s:.1} s, shape error {shape:.2e} m"));
    }

    /// Clears the bar.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// (t, shape_error) of the last complete record of a coordinator's formation part being
/// written, reading a few records only: committed records are a prefix of the file (the rest,
/// up to the writer's reservation, is zeros), so the last one is found by bisection.
fn last_formation_row(
    path: &std::path::Path,
    layout: shoal_core::record::FormationRecord,
) -> Option<(f64, f64)> {
    use std::os::unix::fs::FileExt;
    let f = std::fs::File::open(path).ok()?;
    let size = layout.bytes() as u64;
    let mut rec = vec![0u8; layout.bytes()];
    let committed = |k: u64, rec: &mut Vec<u8>| -> bool {
        f.read_exact_at(rec, k * size).is_ok() && layout.is_committed(rec)
    };
    // Records [0, lo) are committed, [hi, ..) are not.
    let (mut lo, mut hi) = (0u64, f.metadata().ok()?.len() / size);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if committed(mid, &mut rec) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    let last = lo.checked_sub(1)?;
    f.read_exact_at(&mut rec, last * size).ok()?;
    layout.time_and_shape_error(&rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_progress_follows_the_last_complete_record_of_a_file_still_being_written() {
        use shoal_core::formation::FormationStep;
        use shoal_core::record::FormationRecord;
        let dir = std::env::temp_dir().join(format!(
            "shoal-run-test-follow-{}-{:?}",
            std::process::id(),
            std::time::SystemTime::now()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("formation-0.rows");
        let layout = FormationRecord::new(3);
        let mut rows = shoal_ipc::rowfile::RowFile::create_records(&path).unwrap();
        assert_eq!(last_formation_row(&path, layout), None, "no record yet");
        let step = |shape_error_m: f64| FormationStep {
            commands_mps2: vec![nalgebra::Vector2::zeros(); 3],
            center_m: nalgebra::Vector2::new(1.0, 2.0),
            reference: shoal_core::trajectory::CenterReference {
                position_m: nalgebra::Vector2::new(3.0, 4.0),
                velocity_mps: nalgebra::Vector2::zeros(),
                acceleration_mps2: nalgebra::Vector2::zeros(),
            },
            rho_error_m: vec![nalgebra::Vector2::new(5.0, 6.0); 2],
            shape_error_m,
            ages_s: Vec::new(),
            packets: Vec::new(),
            center_error_m: 0.125,
        };
        // Enough records for the bisection to take several steps.
        let mut rec = Vec::new();
        for k in 0..1000 {
            rec.clear();
            layout.push(&mut rec, k as f64 * 0.01, &step(1.0 / (k + 1) as f64));
            rows.append_committed(&rec).unwrap();
        }
        // A record cut mid-write (no commit word yet) is not read.
        rec.clear();
        layout.push(&mut rec, 10.0, &step(9.0));
        let cut = rec.len() - 4;
        let mut raw = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        std::io::Seek::seek(
            &mut raw,
            std::io::SeekFrom::Start((1000 * rec.len()) as u64),
        )
        .unwrap();
        std::io::Write::write_all(&mut raw, &rec[..cut]).unwrap();
        assert!(
            std::fs::metadata(&path).unwrap().len() > 100_000,
            "the writer's file is padded to its chunk"
        );
        assert_eq!(
            last_formation_row(&path, layout),
            Some((9.99, 1.0 / 1000.0))
        );
        drop(rows);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
