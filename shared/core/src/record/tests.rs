//! Tests of the record formats: text rows, binary records and the CSV readers.

use super::*;
use crate::formation::FormationStep;
use nalgebra::Vector2;

#[test]
fn a_formation_record_formats_as_the_row_of_its_step() {
    for n in [1usize, 2, 3, 6, 64] {
        let layout = FormationRecord::new(n);
        for (k, v) in [
            -1.234_567_890_123_456_7e-100,
            -f64::MAX,
            f64::NAN,
            -0.1,
            0.0,
        ]
        .into_iter()
        .enumerate()
        {
            // Fewer survivors than slots: the missing shape vectors are NaN in both.
            let survivors = n.saturating_sub(k % 2).max(1);
            let step = FormationStep {
                center_m: Vector2::new(v, 1.5),
                reference: crate::trajectory::CenterReference {
                    position_m: Vector2::new(2.5, v),
                    velocity_mps: Vector2::zeros(),
                    acceleration_mps2: Vector2::zeros(),
                },
                rho_error_m: (0..survivors.saturating_sub(1))
                    .map(|i| Vector2::new(v * i as f64, 0.25 + i as f64))
                    .collect(),
                shape_error_m: 0.75,
                ages_s: Vec::new(),
                packets: Vec::new(),
                center_error_m: v,
                commands_mps2: vec![Vector2::new(v, v); survivors],
            };
            let mut text = String::new();
            push_formation_row(&mut text, 0.01 * k as f64, &step, n);
            let mut rec = Vec::new();
            layout.push(&mut rec, 0.01 * k as f64, &step);
            assert_eq!(rec.len(), layout.bytes());
            assert!(layout.is_committed(&rec));
            let mut from_rec = String::new();
            layout.push_row(&mut from_rec, &rec);
            assert_eq!(from_rec, text, "n = {n}, {v}");
            assert_eq!(
                layout.time_and_shape_error(&rec),
                Some((0.01 * k as f64, 0.75))
            );
            // Cut before its commit word, it is no record.
            assert!(!layout.is_committed(&rec[..rec.len() - 1]));
            let mut cut = rec.clone();
            cut[layout.bytes() - 1] = 0;
            assert_eq!(layout.read_all(&cut).count(), 0);
        }
    }
    assert_eq!(trajectory_bytes(3), 3 * TrajectoryRecord::BYTES);
}

#[test]
fn a_formation_record_with_ages_and_packet_counts_formats_as_its_row_does() {
    let n = 4;
    let layout = FormationRecord::with_ages(n, true).with_packets(true);
    let mut step = self::step(n, n, 0.5);
    step.ages_s = vec![0.0, 28.0, 13.5, f64::NAN];
    step.packets = (0..n as u64)
        .map(|i| crate::formation::PacketCounts {
            sent: i,
            heard: 1 << (40 + i),
            missed: 7 * i,
        })
        .collect();
    let mut text = String::new();
    push_formation_row(&mut text, 1.0, &step, n);
    let mut rec = Vec::new();
    layout.push(&mut rec, 1.0, &step);
    assert_eq!(rec.len(), layout.bytes());
    let mut from_rec = String::new();
    layout.push_row(&mut from_rec, &rec);
    assert_eq!(from_rec, text);
    assert!(text.trim_end().ends_with(",3,8796093022208,21"), "{text}");
    let header = layout.header();
    assert_eq!(header.split(',').count(), text.split(',').count());
    assert!(header.trim_end().ends_with(",age_4,sent_1,heard_1,missed_1,sent_2,heard_2,missed_2,sent_3,heard_3,missed_3,sent_4,heard_4,missed_4"));
}

#[test]
fn numbers_round_trip_exactly() {
    let mut s = String::new();
    for x in [0.1 + 0.2, 1e-300, -2.5e17, std::f64::consts::PI, 0.0] {
        s.clear();
        num(&mut s, x);
        assert_eq!(s.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{s}");
    }
}

#[test]
fn formation_header_has_one_pair_per_shape_vector() {
    assert_eq!(
        formation_header(3),
        "t,qc_x,qc_y,qcd_x,qcd_y,rho1_err_x,rho1_err_y,rho2_err_x,rho2_err_y,shape_error,center_error,n_active\n"
    );
}

/// Writes `text` as a file in a fresh directory.
fn file(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rows.csv");
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

fn step(n: usize, survivors: usize, v: f64) -> FormationStep {
    FormationStep {
        center_m: Vector2::new(v, 1.5),
        reference: crate::trajectory::CenterReference {
            position_m: Vector2::new(2.5, -v),
            velocity_mps: Vector2::zeros(),
            acceleration_mps2: Vector2::zeros(),
        },
        rho_error_m: (0..survivors.saturating_sub(1).min(n.saturating_sub(1)))
            .map(|i| Vector2::new(v * i as f64, 0.25 + i as f64))
            .collect(),
        shape_error_m: 0.75 * v,
        ages_s: Vec::new(),
        packets: Vec::new(),
        center_error_m: v.abs(),
        commands_mps2: vec![Vector2::zeros(); survivors],
    }
}

#[test]
fn formation_rows_read_back_as_the_exact_values_they_were_written_from() {
    for n in [1usize, 2, 6, 64] {
        let mut text = formation_header(n);
        let values = [0.5, -1e-300, 3.25e17];
        for (k, &v) in values.iter().enumerate() {
            push_formation_row(&mut text, k as f64 * 0.01, &step(n, n - k.min(n - 1), v), n);
        }
        let (_dir, path) = file(&text);
        let rows: Vec<FormationRow> = FormationRow::read(&path)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(rows.len(), values.len());
        for (k, (row, &v)) in rows.iter().zip(&values).enumerate() {
            let survivors = n - k.min(n - 1);
            assert_eq!(row.t_s, k as f64 * 0.01);
            assert_eq!(row.center_m, [v, 1.5]);
            assert_eq!(row.desired_center_m, [2.5, -v]);
            assert_eq!(row.rho_error_m.len(), n - 1);
            for (i, e) in row.rho_error_m.iter().enumerate() {
                if i + 1 < survivors {
                    assert_eq!(*e, [v * i as f64, 0.25 + i as f64]);
                } else {
                    assert!(e[0].is_nan() && e[1].is_nan(), "a missing vector is NaN");
                }
            }
            assert_eq!((row.shape_error_m, row.center_error_m), (0.75 * v, v.abs()));
            assert_eq!(row.n_active as usize, survivors);
        }
    }
}

#[test]
fn a_bad_csv_file_is_refused_naming_the_file_and_the_line() {
    let header = formation_header(3);
    let mut good = header.clone();
    push_formation_row(&mut good, 0.0, &step(3, 3, 1.0), 3);
    let cases = [
        (good.trim_end().to_owned(), "truncated"),
        ("t,id\n0,1\n".to_owned(), "line 1: the header is not"),
        (format!("{header}1,2,3\n"), "line 2:"),
        (good.replace("1.5", "x"), "line 2:"),
        (good.replace(",3\n", ",2.5\n"), "n_active"),
    ];
    for (text, want) in cases {
        let (_dir, path) = file(&text);
        let err = match FormationRow::read(&path) {
            Err(e) => e,
            Ok(mut rows) => rows.find_map(Result::err).expect("an error"),
        };
        let msg = err.to_string();
        assert!(
            msg.contains(want) && msg.contains("rows.csv"),
            "{text:?}: {msg}"
        );
        assert!(!msg.contains('\n'), "one line: {msg}");
    }
    let (_dir, path) = file(&format!(
        "{TRAJECTORY_HEADER}0.0,1,0,0,0,0,0,0,0,0,0,0,0,0\n"
    ));
    let err = TrajectoryRow::read(&path)
        .unwrap()
        .find_map(Result::err)
        .expect("a short row");
    assert!(err.to_string().contains("line 2:"), "{err}");
    assert!(matches!(
        TrajectoryRow::read(&path.with_file_name("missing.csv")),
        Err(ReadError::Io { .. })
    ));
}

#[test]
fn columns_appended_after_the_header_are_ignored() {
    let mut text = TRAJECTORY_HEADER.trim_end().to_owned() + ",extra\n";
    text.push_str("0.5,2,1,2,3,4,5,6,7,8,9,10,11,0,1,99\n");
    let (_dir, path) = file(&text);
    let rows: Vec<TrajectoryRow> = TrajectoryRow::read(&path)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(rows[0].vehicle_id, 2);
    assert_eq!(rows[0].u2_mps2, 11.0);
    assert_eq!((rows[0].surge_saturated, rows[0].yaw_saturated), (0, 1));
    let mut text = formation_header(2).trim_end().to_owned() + ",extra\n";
    text.push_str("0,1,2,3,4,5,6,7,8,2,99\n");
    let (_dir, path) = file(&text);
    let rows: Vec<FormationRow> = FormationRow::read(&path)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(rows[0].rho_error_m, [[5.0, 6.0]]);
    assert_eq!(rows[0].n_active, 2);
}
