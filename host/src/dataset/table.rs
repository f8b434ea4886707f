//! One CSV file of a recording read by column name: the header is read
//! once, each needed column looked up by name (a missing one is a typed
//! error naming the file and the column), and each row read into numbers
//! with its line number kept for the error that names a broken field.

use super::{DatasetError, RowError, Source};
use std::io::Read;
use std::path::{Path, PathBuf};

/// A CSV file with its header.
pub(super) struct Table<'a> {
    path: PathBuf,
    header: csv::StringRecord,
    reader: csv::Reader<Box<dyn Read + 'a>>,
}

impl<'a> Table<'a> {
    /// Reads `source`'s header.
    pub(super) fn open(source: Source<'a>) -> Result<Self, DatasetError> {
        let Source { path, reader } = source;
        let io = |e: &dyn std::fmt::Display| DatasetError::Io {
            path: path.clone(),
            why: e.to_string(),
        };
        let mut reader = csv::ReaderBuilder::new()
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(reader);
        let header = reader.headers().map_err(|e| io(&e))?.clone();
        Ok(Table {
            path,
            header,
            reader,
        })
    }

    /// The index of column `name`.
    pub(super) fn column(&self, name: &'static str) -> Result<Column, DatasetError> {
        self.header
            .iter()
            .position(|h| h == name)
            .map(|index| Column { index, name })
            .ok_or_else(|| DatasetError::MissingColumn {
                file: self.path.clone(),
                column: name,
            })
    }

    /// Every data row in file order: a row, or why it cannot be read.
    pub(super) fn rows(&mut self) -> impl Iterator<Item = Result<Row<'_>, RowError>> + '_ {
        let width = self.header.len();
        let path = self.path.as_path();
        self.reader.records().map(move |record| {
            let record = record.map_err(|e| RowError {
                file: path.to_owned(),
                line: e.position().map_or(0, csv::Position::line),
                column: None,
                why: e.to_string(),
            })?;
            let line = record.position().map_or(0, csv::Position::line);
            if record.len() != width {
                return Err(RowError {
                    file: path.to_owned(),
                    line,
                    column: None,
                    why: format!("{} fields where the header has {width}", record.len()),
                });
            }
            Ok(Row { path, line, record })
        })
    }

    /// The first data row: a recording meta file's only one.
    pub(super) fn first_row(&mut self) -> Result<Row<'_>, DatasetError> {
        let path = self.path.clone();
        match self.rows().next() {
            Some(Ok(row)) => Ok(row),
            Some(Err(e)) => Err(e.into_meta()),
            None => Err(DatasetError::Meta {
                file: path,
                why: "no data row".to_owned(),
            }),
        }
    }
}

/// A column found in the header.
#[derive(Clone, Copy)]
pub(super) struct Column {
    index: usize,
    name: &'static str,
}

/// One data row.
pub(super) struct Row<'a> {
    path: &'a Path,
    line: u64,
    record: csv::StringRecord,
}

impl Row<'_> {
    /// The row's line in its file (1 is the header).
    pub(super) fn line(&self) -> u64 {
        self.line
    }

    /// An error about this row's `column`.
    pub(super) fn error(&self, column: Option<Column>, why: impl Into<String>) -> RowError {
        RowError {
            file: self.path.to_owned(),
            line: self.line,
            column: column.map(|c| c.name),
            why: why.into(),
        }
    }

    /// The text of `column`.
    pub(super) fn text(&self, column: Column) -> &str {
        self.record.get(column.index).unwrap_or("")
    }

    /// `column` as a finite number.
    pub(super) fn number(&self, column: Column) -> Result<f32, RowError> {
        let text = self.text(column);
        match text.parse::<f32>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(self.error(Some(column), format!("{text:?} is not finite"))),
            Err(_) => Err(self.error(Some(column), format!("{text:?} is not a number"))),
        }
    }

    /// `column` as a number in `[lo, hi]` (a physical range: a finite
    /// number beyond it is a broken row, not data).
    pub(super) fn number_in(&self, column: Column, lo: f32, hi: f32) -> Result<f32, RowError> {
        let v = self.number(column)?;
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(self.error(Some(column), format!("{v} is outside [{lo}, {hi}]")))
        }
    }

    /// `column` as an integer (written `7` or `7.0`).
    pub(super) fn integer(&self, column: Column) -> Result<i64, RowError> {
        let text = self.text(column);
        if let Ok(v) = text.parse::<i64>() {
            return Ok(v);
        }
        match text.parse::<f64>() {
            Ok(v) if v.fract() == 0.0 && v.abs() < 9.0e15 => Ok(v as i64),
            _ => Err(self.error(Some(column), format!("{text:?} is not an integer"))),
        }
    }

    /// `column` as a non-negative integer that fits `u32`.
    pub(super) fn index(&self, column: Column) -> Result<u32, RowError> {
        let v = self.integer(column)?;
        u32::try_from(v).map_err(|_| self.error(Some(column), format!("{v} is out of range")))
    }
}
