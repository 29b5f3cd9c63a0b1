//! The project's own record formats: the exact text of `trajectory.csv` and `formation.csv`
//! rows, the fixed-size binary records the processes log and the launcher formats into those
//! rows, and the typed rows a reader gets back from the CSV files (read with the `csv` crate).
//!
//! Every row is formatted here, with shortest round-trip f64 formatting (ryu), so a row is the
//! same bytes whichever process wrote it, and a user re-reading it gets the exact f64 back.
//! The coordinator's replay record of a realtime run is [`TickRecord`]. `events.jsonl` is
//! [`crate::event`].

mod divergence;
mod formation;
mod tick;
mod trajectory;

pub use divergence::Divergence;
pub use formation::{
    formation_header, formation_header_with, push_formation_row, FormationRecord, FormationRow,
};
pub use tick::{MemberChange, TickLayout, TickMember, TickRecord};
pub use trajectory::{
    push_trajectory_row, trajectory_bytes, TrajectoryColumns, TrajectoryRecord, TrajectoryRow,
    TRAJECTORY_HEADER,
};

use std::path::{Path, PathBuf};

fn num(out: &mut String, x: f64) {
    let mut b = ryu::Buffer::new();
    out.push_str(b.format(x));
}

fn sep_num(out: &mut String, x: f64) {
    out.push(',');
    num(out, x);
}

/// `,x` for an integer `x`.
fn sep_int(out: &mut String, x: impl itoa::Integer) {
    out.push(',');
    out.push_str(itoa::Buffer::new().format(x));
}

/// Why a CSV file of a run could not be read. Each variant displays as one line naming the
/// file (and the line, where there is one).
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {io}", path = .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed (shown in the message, not chained, so it is said once).
        io: std::io::Error,
    },
    /// Its header is not the one expected.
    #[error(
        "{path}: line 1: the header is not `{expected}` (header missing, or not a Shoal file?)",
        path = .path.display()
    )]
    Header {
        /// The file.
        path: PathBuf,
        /// The header expected (at the start of the file's own).
        expected: String,
    },
    /// The file does not end with an end of line: its writer was cut off mid-row.
    #[error("{path}: last row is truncated (no end of line)", path = .path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
    },
    /// A row is not what its header says.
    #[error("{path}: line {line}: {detail}", path = .path.display())]
    Row {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What is wrong.
        detail: String,
    },
}

/// Opens a CSV file whose header starts with `expected_header`, refusing a file cut off
/// mid-row (no final end of line). Returns the reader positioned at the first row, and the
/// header.
fn open_csv(
    path: &Path,
    expected_header: &str,
) -> Result<(csv::Reader<std::fs::File>, csv::StringRecord), ReadError> {
    use std::io::{Read, Seek, SeekFrom};
    let io = |io| ReadError::Io {
        path: path.to_owned(),
        io,
    };
    let mut file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    if len > 0 {
        let mut last = [0u8];
        file.seek(SeekFrom::Start(len - 1)).map_err(io)?;
        file.read_exact(&mut last).map_err(io)?;
        if last[0] != b'\n' {
            return Err(ReadError::Truncated {
                path: path.to_owned(),
            });
        }
        file.seek(SeekFrom::Start(0)).map_err(io)?;
    }
    let mut reader = csv::ReaderBuilder::new()
        .buffer_capacity(1 << 20)
        .from_reader(file);
    let expected = expected_header.trim_end();
    let headers = reader.headers().cloned().map_err(|e| ReadError::Row {
        path: path.to_owned(),
        line: 1,
        detail: e.to_string(),
    })?;
    let got: Vec<&str> = headers.iter().collect();
    if !got.join(",").starts_with(expected) {
        return Err(ReadError::Header {
            path: path.to_owned(),
            expected: expected.to_owned(),
        });
    }
    Ok((reader, headers))
}

/// Streams the typed rows (`T`, deserialized by column name) of a CSV file whose header
/// starts with `expected_header`. A short or malformed row is an error naming its line.
pub fn read_rows<T: serde::de::DeserializeOwned>(
    path: &Path,
    expected_header: &str,
) -> Result<Rows<T>, ReadError> {
    let (reader, headers) = open_csv(path, expected_header)?;
    Ok(Rows::new(reader, Some(headers), path.to_owned()))
}

/// The rows of a CSV file being read (see [`read_rows`]); one record buffer, reused.
pub struct Rows<T> {
    reader: csv::Reader<std::fs::File>,
    /// Deserialize by these column names (None: by position).
    headers: Option<csv::StringRecord>,
    record: csv::StringRecord,
    path: PathBuf,
    _row: std::marker::PhantomData<T>,
}

impl<T: serde::de::DeserializeOwned> Rows<T> {
    fn new(
        reader: csv::Reader<std::fs::File>,
        headers: Option<csv::StringRecord>,
        path: PathBuf,
    ) -> Self {
        Self {
            reader,
            headers,
            record: csv::StringRecord::new(),
            path,
            _row: std::marker::PhantomData,
        }
    }

    /// The next row and its 1-based line.
    fn next_with_line(&mut self) -> Option<Result<(u64, T), ReadError>> {
        let err = |line: u64, e: &dyn std::fmt::Display, path: &Path| ReadError::Row {
            path: path.to_owned(),
            line,
            detail: e.to_string(),
        };
        match self.reader.read_record(&mut self.record) {
            Ok(false) => None,
            Ok(true) => {
                let line = self.record.position().map_or(0, csv::Position::line);
                Some(
                    self.record
                        .deserialize(self.headers.as_ref())
                        .map(|row| (line, row))
                        .map_err(|e| err(line, &e, &self.path)),
                )
            }
            Err(e) => {
                let line = e.position().map_or(0, csv::Position::line);
                Some(Err(err(line, &e, &self.path)))
            }
        }
    }
}

impl<T: serde::de::DeserializeOwned> Iterator for Rows<T> {
    type Item = Result<T, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_with_line().map(|r| r.map(|(_, row)| row))
    }
}

#[cfg(test)]
mod tests;
