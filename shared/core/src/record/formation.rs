//! `formation.csv`: its header for a fleet of N, the binary record the coordinator logs per
//! control tick ([`FormationRecord`]), the text row ([`push_formation_row`], and
//! [`FormationRecord::push_row`] for a record) and the typed row a reader gets back
//! ([`FormationRow`]).

use super::{num, sep_int, sep_num, ReadError, TrajectoryRecord};
use crate::formation::FormationStep;
use nalgebra::Vector2;

/// Header of `formation.csv` for N vehicles.
pub fn formation_header(n: usize) -> String {
    formation_header_with(n, false)
}

/// Header of `formation.csv` for N vehicles, with `age_1..age_N` (how old the coordinator's
/// information of each vehicle was, s) when `ages`.
pub fn formation_header_with(n: usize, ages: bool) -> String {
    FormationRecord::with_ages(n, ages).header()
}

impl FormationRecord {
    /// The `formation.csv` header of this layout.
    pub fn header(&self) -> String {
        let (n, ages) = (self.n, self.ages);
        let mut h = String::from("t,qc_x,qc_y,qcd_x,qcd_y");
        for k in 1..n {
            h.push_str(&format!(",rho{k}_err_x,rho{k}_err_y"));
        }
        h.push_str(",shape_error,center_error,n_active");
        if ages {
            for i in 1..=n {
                h.push_str(&format!(",age_{i}"));
            }
        }
        if self.packets {
            for i in 1..=n {
                h.push_str(&format!(",sent_{i},heard_{i},missed_{i}"));
            }
        }
        h.push('\n');
        h
    }
}

/// One `formation.csv` row as the coordinator logs it: its values, little-endian, for a fleet
/// of `n` ([`FormationRecord::bytes`] long): `t_s`, q_c, q_cd, `shape_error_m`,
/// `center_error_m` (7 f64), the n - 1 rho errors (2 f64 each), the number of commands and the
/// commit word (2 u32, the commit word last). The launcher formats them
/// ([`FormationRecord::push_row`]) when it merges the parts, as for the vehicles' records:
/// formatting the ~2N numbers of a row was half the coordinator's instructions per tick (N = 6,
/// callgrind: ~7,000 of ~14,000).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FormationRecord {
    /// Fleet size the layout is for.
    pub n: usize,
    /// The record carries every vehicle's information age (n f64 after the rho errors).
    pub ages: bool,
    /// The record carries every vehicle's packet counts (3 n values after the ages: sent,
    /// heard, missed, as f64, exact below 2^53).
    pub packets: bool,
}

impl FormationRecord {
    /// Values before the rho errors.
    const HEAD: usize = 7;
    /// Index of `shape_error_m` among the values.
    const SHAPE_ERROR: usize = 5;

    /// The layout of a fleet of `n`.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            ages: false,
            packets: false,
        }
    }

    /// The layout of a fleet of `n`, with the information ages when `ages`.
    pub fn with_ages(n: usize, ages: bool) -> Self {
        Self {
            n,
            ages,
            packets: false,
        }
    }

    /// This layout with the packet counts when `packets` (the law on the vehicles over a
    /// link).
    #[must_use]
    pub fn with_packets(self, packets: bool) -> Self {
        Self { packets, ..self }
    }

    fn packets_at(&self) -> usize {
        self.ages_at() + if self.ages { self.n } else { 0 }
    }

    fn ages_at(&self) -> usize {
        Self::HEAD + 2 * self.shape_vectors()
    }

    fn shape_vectors(&self) -> usize {
        self.n.saturating_sub(1)
    }

    fn values(&self) -> usize {
        self.packets_at() + if self.packets { 3 * self.n } else { 0 }
    }

    /// Size of one record, bytes (a multiple of 8, so records stay 4-byte aligned in a file).
    pub fn bytes(&self) -> usize {
        8 * self.values() + 8
    }

    /// Appends the record of the coordinator step `f` at `t_s` (committed) to `out`.
    pub fn push(&self, out: &mut Vec<u8>, t_s: f64, f: &FormationStep) {
        let head = [
            t_s,
            f.center_m.x,
            f.center_m.y,
            f.reference.position_m.x,
            f.reference.position_m.y,
            f.shape_error_m,
            f.center_error_m,
        ];
        for v in head {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for k in 0..self.shape_vectors() {
            let e = f
                .rho_error_m
                .get(k)
                .copied()
                .unwrap_or(Vector2::new(f64::NAN, f64::NAN));
            out.extend_from_slice(&e.x.to_le_bytes());
            out.extend_from_slice(&e.y.to_le_bytes());
        }
        if self.ages {
            for i in 0..self.n {
                let age = f.ages_s.get(i).copied().unwrap_or(f64::NAN);
                out.extend_from_slice(&age.to_le_bytes());
            }
        }
        if self.packets {
            for i in 0..self.n {
                let p = f.packets.get(i).copied().unwrap_or_default();
                for count in [p.sent, p.heard, p.missed] {
                    out.extend_from_slice(&(count as f64).to_le_bytes());
                }
            }
        }
        let commands = u32::try_from(f.commands_mps2.len()).unwrap_or(u32::MAX);
        out.extend_from_slice(&commands.to_le_bytes());
        out.extend_from_slice(&TrajectoryRecord::COMMITTED.to_le_bytes());
    }

    fn value(rec: &[u8], i: usize) -> f64 {
        let mut b = [0u8; 8];
        b.copy_from_slice(&rec[8 * i..8 * i + 8]);
        f64::from_le_bytes(b)
    }

    fn word(rec: &[u8], at: usize) -> u32 {
        let mut b = [0u8; 4];
        b.copy_from_slice(&rec[at..at + 4]);
        u32::from_le_bytes(b)
    }

    /// True if `rec` (at least [`Self::bytes`] long) is a complete, committed record.
    pub fn is_committed(&self, rec: &[u8]) -> bool {
        rec.len() >= self.bytes()
            && Self::word(rec, self.bytes() - 4) == TrajectoryRecord::COMMITTED
    }

    /// The complete records at the start of a part file's bytes, up to the first that is not.
    pub fn read_all<'a>(&self, bytes: &'a [u8]) -> impl Iterator<Item = &'a [u8]> + 'a {
        let this = *self;
        bytes
            .chunks(self.bytes())
            .take_while(move |r| this.is_committed(r))
    }

    /// (t_s, shape_error_m) of a committed record.
    pub fn time_and_shape_error(&self, rec: &[u8]) -> Option<(f64, f64)> {
        self.is_committed(rec)
            .then(|| (Self::value(rec, 0), Self::value(rec, Self::SHAPE_ERROR)))
    }

    /// Appends the `formation.csv` row of a committed record `rec`: the text
    /// [`push_formation_row`] makes of the same step.
    pub fn push_row(&self, out: &mut String, rec: &[u8]) {
        num(out, Self::value(rec, 0));
        for i in 1..5 {
            sep_num(out, Self::value(rec, i));
        }
        for i in Self::HEAD..self.ages_at() {
            sep_num(out, Self::value(rec, i));
        }
        sep_num(out, Self::value(rec, Self::SHAPE_ERROR));
        sep_num(out, Self::value(rec, Self::SHAPE_ERROR + 1));
        sep_int(out, Self::word(rec, 8 * self.values()));
        for i in self.ages_at()..self.packets_at() {
            sep_num(out, Self::value(rec, i));
        }
        for i in self.packets_at()..self.values() {
            sep_int(out, Self::value(rec, i) as u64);
        }
        out.push('\n');
    }
}

/// Appends one `formation.csv` row for a fleet of `n`: when fewer vehicles fly, the shape
/// columns hold the survivors' Jacobi vectors first and NaN for the rest.
pub fn push_formation_row(out: &mut String, t_s: f64, f: &FormationStep, n: usize) {
    num(out, t_s);
    for v in [
        f.center_m.x,
        f.center_m.y,
        f.reference.position_m.x,
        f.reference.position_m.y,
    ] {
        sep_num(out, v);
    }
    for k in 0..n.saturating_sub(1) {
        let e = f
            .rho_error_m
            .get(k)
            .copied()
            .unwrap_or(Vector2::new(f64::NAN, f64::NAN));
        sep_num(out, e.x);
        sep_num(out, e.y);
    }
    sep_num(out, f.shape_error_m);
    sep_num(out, f.center_error_m);
    sep_int(out, f.commands_mps2.len());
    for &age in &f.ages_s {
        sep_num(out, age);
    }
    for p in &f.packets {
        for count in [p.sent, p.heard, p.missed] {
            sep_int(out, count);
        }
    }
    out.push('\n');
}

/// One row of `formation.csv` as a reader gets it back.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationRow {
    /// `t`: simulation time of the control tick, s.
    pub t_s: f64,
    /// `qc_x, qc_y`: the formation center q_c, m.
    pub center_m: [f64; 2],
    /// `qcd_x, qcd_y`: the desired center q_cd, m.
    pub desired_center_m: [f64; 2],
    /// `rho{k}_err_x, rho{k}_err_y`: rho_k - rho_kd for k = 1..N-1, m (NaN past the survivors'
    /// Jacobi vectors when fewer vehicles fly).
    pub rho_error_m: Vec<[f64; 2]>,
    /// `shape_error`: the sum of the rho error norms, m.
    pub shape_error_m: f64,
    /// `center_error`: |q_c - q_cd|, m.
    pub center_error_m: f64,
    /// `n_active`: vehicles in the formation.
    pub n_active: u32,
}

impl FormationRow {
    /// The rows of a `formation.csv`, streamed, for the fleet its header is for (columns
    /// appended after the header's are ignored); see [`super::read_rows`].
    pub fn read(
        path: &std::path::Path,
    ) -> Result<impl Iterator<Item = Result<Self, ReadError>>, ReadError> {
        let (reader, headers) = super::open_csv(path, "t,qc_x,qc_y,qcd_x,qcd_y")?;
        let shape_col = headers
            .iter()
            .position(|h| h == "shape_error")
            .filter(|&c| c >= 5 && (c - 5) % 2 == 0)
            .ok_or_else(|| ReadError::Header {
                path: path.to_owned(),
                expected: formation_header(1).trim_end().to_owned(),
            })?;
        let n = (shape_col - 5) / 2 + 1;
        let expected = formation_header(n);
        let got: Vec<&str> = headers.iter().collect();
        if !got.join(",").starts_with(expected.trim_end()) {
            return Err(ReadError::Header {
                path: path.to_owned(),
                expected: expected.trim_end().to_owned(),
            });
        }
        let path = path.to_owned();
        let mut rows = super::Rows::<Vec<f64>>::new(reader, None, path.clone());
        Ok(std::iter::from_fn(move || {
            let row = rows.next_with_line()?;
            Some(row.and_then(|(line, v)| {
                Self::from_values(&v, n).ok_or_else(|| ReadError::Row {
                    path: path.clone(),
                    line,
                    detail: format!("n_active `{}` is not a count", v[2 * n + 5]),
                })
            }))
        }))
    }

    /// The row of a fleet of `n` from its values (at least the header's 2 n + 6); None if
    /// `n_active` is not a whole count.
    fn from_values(v: &[f64], n: usize) -> Option<Self> {
        let shape = 2 * n + 3;
        let n_active = v[shape + 2];
        if !(n_active >= 0.0 && n_active <= f64::from(u32::MAX) && n_active.fract() == 0.0) {
            return None;
        }
        Some(Self {
            t_s: v[0],
            center_m: [v[1], v[2]],
            desired_center_m: [v[3], v[4]],
            rho_error_m: v[5..shape].chunks(2).map(|p| [p[0], p[1]]).collect(),
            shape_error_m: v[shape],
            center_error_m: v[shape + 1],
            n_active: n_active as u32,
        })
    }
}
