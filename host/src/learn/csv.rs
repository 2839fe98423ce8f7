//! The sample tables of `pegctl learn`: comma-separated, one header line of column
//! names, then one line of numbers per sample. Columns are found by name (any order,
//! extra columns ignored). Blank lines are skipped; every other defect (a missing
//! column, a line with too few or too many fields, a field that is not a number, a
//! NaN or infinity) is an error that names the file and the line.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Why a table cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// No header line.
    #[error("{path}: empty file (no header line)")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A required column is absent from the header.
    #[error("{path}: line 1: missing column {column:?} (header has {header:?})")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: String,
        /// The header's columns.
        header: Vec<String>,
    },
    /// Two header columns share a name.
    #[error("{path}: line 1: column {column:?} appears twice")]
    DuplicateColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: String,
    },
    /// A line has another number of fields than the header (e.g. a truncated line).
    #[error("{path}: line {line}: {found} fields, the header has {expected}")]
    FieldCount {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Fields in the header.
        expected: usize,
        /// Fields on this line.
        found: usize,
    },
    /// A field is not a number.
    #[error("{path}: line {line}: column {column:?}: {text:?} is not a number")]
    BadNumber {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The column.
        column: String,
        /// The field.
        text: String,
    },
    /// A field is NaN or infinite.
    #[error("{path}: line {line}: column {column:?} is not finite ({text:?})")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The column.
        column: String,
        /// The field.
        text: String,
    },
    /// The header has no data lines under it.
    #[error("{path}: no data lines")]
    NoRows {
        /// The file.
        path: PathBuf,
    },
}

/// A table read from a file.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// Where it came from (for messages).
    pub path: PathBuf,
    /// The header's column names.
    pub columns: Vec<String>,
    /// One row per data line, one value per column.
    pub rows: Vec<Vec<f64>>,
    /// The 1-based file line of each row (for messages about a row).
    pub lines: Vec<usize>,
}

impl Table {
    /// Parses CSV text (`path` names it in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Self, CsvError> {
        let path = path.to_path_buf();
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty());
        let Some((_, header)) = lines.next() else {
            return Err(CsvError::Empty { path });
        };
        let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
        for (i, c) in columns.iter().enumerate() {
            if columns[..i].contains(c) {
                return Err(CsvError::DuplicateColumn {
                    path,
                    column: c.clone(),
                });
            }
        }
        let mut rows = Vec::new();
        let mut line_numbers = Vec::new();
        for (line, text) in lines {
            let fields: Vec<&str> = text.split(',').map(str::trim).collect();
            if fields.len() != columns.len() {
                return Err(CsvError::FieldCount {
                    path,
                    line,
                    expected: columns.len(),
                    found: fields.len(),
                });
            }
            let mut row = Vec::with_capacity(fields.len());
            for (field, column) in fields.iter().zip(&columns) {
                let value: f64 = field.parse().map_err(|_| CsvError::BadNumber {
                    path: path.clone(),
                    line,
                    column: column.clone(),
                    text: field.to_string(),
                })?;
                if !value.is_finite() {
                    return Err(CsvError::NonFinite {
                        path,
                        line,
                        column: column.clone(),
                        text: field.to_string(),
                    });
                }
                row.push(value);
            }
            rows.push(row);
            line_numbers.push(line);
        }
        if rows.is_empty() {
            return Err(CsvError::NoRows { path });
        }
        Ok(Self {
            path,
            columns,
            rows,
            lines: line_numbers,
        })
    }

    /// Reads and parses a file.
    pub fn read(path: &Path) -> Result<Self, CsvError> {
        let text = std::fs::read_to_string(path).map_err(|source| CsvError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// The named columns, in the order given, as fixed-size rows.
    pub fn select<const C: usize>(&self, names: &[&str; C]) -> Result<Vec<[f64; C]>, CsvError> {
        let mut index = [0; C];
        for (slot, name) in index.iter_mut().zip(names) {
            *slot = self.columns.iter().position(|c| c == name).ok_or_else(|| {
                CsvError::MissingColumn {
                    path: self.path.clone(),
                    column: name.to_string(),
                    header: self.columns.clone(),
                }
            })?;
        }
        Ok(self
            .rows
            .iter()
            .map(|r| core::array::from_fn(|c| r[index[c]]))
            .collect())
    }

    /// All values row after row (row-major), for sequences of any width.
    pub fn flat(&self) -> Vec<f64> {
        self.rows.concat()
    }
}

/// Writes a table to `out` (standard output when `None`). Values are written with
/// Rust's shortest round-trip formatting, so reading them back is exact.
pub fn write<const C: usize>(
    out: Option<&Path>,
    header: &[&str; C],
    rows: &[[f64; C]],
) -> Result<(), CsvError> {
    let name = out.map_or_else(|| PathBuf::from("<stdout>"), Path::to_path_buf);
    let io = |source| CsvError::Io {
        path: name.clone(),
        source,
    };
    let mut text = header.join(",");
    text.push('\n');
    for r in rows {
        let fields: Vec<String> = r.iter().map(|x| x.to_string()).collect();
        text.push_str(&fields.join(","));
        text.push('\n');
    }
    match out {
        Some(p) => std::fs::write(p, text).map_err(io),
        None => std::io::stdout()
            .lock()
            .write_all(text.as_bytes())
            .map_err(io),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Table, CsvError> {
        Table::parse(Path::new("t.csv"), text)
    }

    #[test]
    fn reads_columns_by_name_in_any_order() {
        let t = parse("b, a ,c\n1,2,3\n\n4,5e-3,-6\n").unwrap();
        assert_eq!(
            t.select(&["a", "b"]).unwrap(),
            vec![[2.0, 1.0], [5e-3, 4.0]]
        );
        assert_eq!(t.flat(), vec![1.0, 2.0, 3.0, 4.0, 5e-3, -6.0]);
        assert_eq!(t.lines, vec![2, 4]);
    }

    #[test]
    fn round_trips_exactly() {
        let dir = std::env::temp_dir().join(format!("learn-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.csv");
        let rows = [[0.1 + 0.2, -1e-300], [std::f64::consts::PI, 12345.678]];
        write(Some(&path), &["x", "y"], &rows).unwrap();
        assert_eq!(
            Table::read(&path).unwrap().select(&["x", "y"]).unwrap(),
            rows
        );
    }

    #[test]
    fn defects_name_the_line() {
        let e = parse("a,b\n1,2\n3\n").unwrap_err();
        assert!(matches!(
            e,
            CsvError::FieldCount {
                line: 3,
                expected: 2,
                found: 1,
                ..
            }
        ));
        assert!(e.to_string().contains("line 3"), "{e}");
        let e = parse("a,b\n1,NaN\n").unwrap_err();
        assert!(matches!(e, CsvError::NonFinite { line: 2, .. }), "{e}");
        let e = parse("a,b\n1,2\n1,2.5e\n").unwrap_err();
        assert!(matches!(e, CsvError::BadNumber { line: 3, .. }), "{e}");
        let e = parse("a,b\n1,2\n")
            .unwrap()
            .select(&["a", "c"])
            .unwrap_err();
        assert!(e.to_string().contains("missing column \"c\""), "{e}");
        assert!(matches!(parse(""), Err(CsvError::Empty { .. })));
        assert!(matches!(parse("a,b\n"), Err(CsvError::NoRows { .. })));
        assert!(matches!(
            parse("a,a\n1,2\n"),
            Err(CsvError::DuplicateColumn { .. })
        ));
    }
}
