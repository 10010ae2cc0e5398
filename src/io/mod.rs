//! Input and output at the edges: problem files, CSV tables, atomic writes.
//!
//! Every error names the file, and where it can the line and the key or
//! column. Every output is written to a temporary file beside its target
//! and then renamed, so a failed run never leaves a half-written file.

pub mod builtin;
pub mod calibration;
pub mod chain;
pub mod log;
pub mod output;
pub mod paper;
pub mod pointing;
pub mod poses;
pub mod problem;
pub mod provenance;
pub mod records;
pub mod residuals;
pub mod results;
pub mod sidecar;
pub mod table;
pub mod tpoint;

use std::fmt;
use std::path::{Path, PathBuf};

pub(crate) use crate::text::line_col;
pub use problem::Problem;
use records::{Header, HeaderSearch, Splitter};
pub use sidecar::{
    CalibrationSummary, SidecarPhiTable, SidecarTerms, TableKind, TableSidecar, VerifiedBounds,
    VerifyReport,
};

/// What went wrong reading or writing a file.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The file could not be opened or read.
    #[error("{path}: cannot read")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file could not be written.
    #[error("{path}: cannot write")]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file's syntax or structure is wrong (TOML or CSV).
    #[error("{path}:{line}:{column}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column (characters).
        column: usize,
        /// What was expected.
        message: String,
    },
    /// The input would not fit in the memory available.
    #[error("{path}: the log's {rows} rows need about {need_mb} MB, more than the {available_mb} MB available{}; split the log, or run where there is more memory", if *whole { " (estimated from its size before reading it)" } else { "" })]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Rows (estimated, or read so far).
        rows: u64,
        /// Memory they need (MB).
        need_mb: u64,
        /// Memory available (MB).
        available_mb: u64,
        /// Whether the estimate is for the whole file (from its size).
        whole: bool,
    },
    /// A setting out of range, at the line and column of its key.
    #[error("{path}:{line}:{column}: {error}")]
    Setting {
        /// The file.
        path: PathBuf,
        /// 1-based line of the key.
        line: usize,
        /// 1-based column (characters) of the key.
        column: usize,
        /// The setting, its value and what it may be (boxed: the variant stays small).
        error: Box<crate::settings::SettingError>,
    },
    /// A value of a log given as arrays (not a file) is refused: its column and, for
    /// a value, its row (the array's index, from 0).
    #[error("column {column}{}: {message}", row.map_or(String::new(), |r| format!(", row {r}")))]
    Column {
        /// The column (`yaw_deg`, …).
        column: String,
        /// The row (from 0), or `None` for the column as a whole.
        row: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("{path}:{line}: `{key}`: {message}")]
    Value {
        /// The file.
        path: PathBuf,
        /// 1-based line (0 when unknown).
        line: usize,
        /// The key or column.
        key: String,
        /// What was expected.
        message: String,
    },
}

/// Whether `path` names the standard input (`-`).
///
/// ```
/// assert!(dockcal::io::is_stdin(std::path::Path::new("-")));
/// assert!(!dockcal::io::is_stdin(std::path::Path::new("./-")));
/// ```
pub fn is_stdin(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// The most bytes a text input (problem file, table, sidecar, calibration) may have.
pub const MAX_TEXT_BYTES: u64 = 256 << 20;

/// Reads a whole input as bytes, once (`-`: the standard input; a
/// [`builtin`] path: the compiled-in copy), refusing one longer than [`MAX_TEXT_BYTES`].
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("t.txt");
/// std::fs::write(&p, "a\n").unwrap();
/// assert_eq!(dockcal::io::read_bytes(&p).unwrap(), b"a\n");
/// ```
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, IoError> {
    use std::io::Read;
    let rerr = |source| IoError::Read {
        path: path.to_path_buf(),
        source,
    };
    if let Some(text) = builtin::lookup(path) {
        return Ok(text.as_bytes().to_vec());
    }
    let mut out = Vec::new();
    let n = if is_stdin(path) {
        std::io::stdin()
            .lock()
            .take(MAX_TEXT_BYTES + 1)
            .read_to_end(&mut out)
    } else {
        std::fs::File::open(path)
            .map_err(rerr)?
            .take(MAX_TEXT_BYTES + 1)
            .read_to_end(&mut out)
    }
    .map_err(rerr)?;
    if n as u64 > MAX_TEXT_BYTES {
        return Err(IoError::Syntax {
            path: path.to_path_buf(),
            line: 1,
            column: 1,
            message: format!(
                "longer than {} MiB: not an input of this kind",
                MAX_TEXT_BYTES >> 20
            ),
        });
    }
    Ok(out)
}

/// `bytes` as UTF-8 text, or an error at the line and column of the first byte that is not.
///
/// ```
/// use std::path::Path;
/// let e = dockcal::io::utf8_text(Path::new("p.toml"), b"a = 1\n# caf\xe9\n".to_vec()).unwrap_err();
/// assert_eq!(e.to_string(), "p.toml:2:6: byte 0xE9 is not UTF-8 (the file must be UTF-8 text)");
/// ```
pub fn utf8_text(path: &Path, bytes: Vec<u8>) -> Result<String, IoError> {
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let bytes = e.as_bytes();
        let text = std::str::from_utf8(&bytes[..at]).unwrap_or("");
        let (line, column) = line_col(text, at);
        IoError::Syntax {
            path: path.to_path_buf(),
            line,
            column,
            message: format!(
                "byte 0x{:02X} is not UTF-8 (the file must be UTF-8 text)",
                bytes[at]
            ),
        }
    })
}

/// Reads a whole text input once ([`read_bytes`], then [`utf8_text`]).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("t.txt");
/// std::fs::write(&p, "a\n").unwrap();
/// assert_eq!(dockcal::io::read_text(&p).unwrap(), "a\n");
/// ```
pub fn read_text(path: &Path) -> Result<String, IoError> {
    utf8_text(path, read_bytes(path)?)
}

/// Where a CSV value sits, for error messages.
#[derive(Debug, Clone)]
pub struct CsvPos<'a> {
    /// The file.
    pub path: &'a Path,
    /// 1-based line.
    pub line: usize,
    /// The column's name.
    pub column: &'a str,
}

impl CsvPos<'_> {
    /// An error at this position.
    pub fn error(&self, message: impl fmt::Display) -> IoError {
        IoError::Value {
            path: self.path.to_path_buf(),
            line: self.line,
            key: self.column.to_string(),
            message: message.to_string(),
        }
    }
}

/// The most characters of a field an error message echoes.
pub const ECHO_CHARS: usize = 80;

/// A field as an error message echoes it: at most [`ECHO_CHARS`] characters,
/// then `…` and how many more there were; control characters (a NUL byte, an
/// escape) written out (`\0`, `\u{1b}`), so that none hides in a terminal.
///
/// ```
/// assert_eq!(dockcal::io::echo("1.5x"), "1.5x");
/// let long = "9".repeat(100);
/// assert_eq!(dockcal::io::echo(&long), format!("{}… (100 characters)", "9".repeat(80)));
/// assert_eq!(dockcal::io::echo("yaw\0_deg\x1b"), "yaw\\0_deg\\u{1b}");
/// ```
pub fn echo(field: &str) -> String {
    let shown = |s: &mut dyn Iterator<Item = char>| -> String {
        s.map(|c| match c {
            '\0' => "\\0".to_string(),
            c if c.is_control() => format!("\\u{{{:x}}}", c as u32),
            c => c.to_string(),
        })
        .collect()
    };
    let n = field.chars().count();
    if n <= ECHO_CHARS {
        return shown(&mut field.chars());
    }
    let head = shown(&mut field.chars().take(ECHO_CHARS));
    format!("{head}… ({n} characters)")
}

/// Parses one CSV field as a finite number.
///
/// ```
/// use dockcal::io::{parse_finite, CsvPos};
/// use std::path::Path;
/// let pos = CsvPos { path: Path::new("log.csv"), line: 3, column: "yaw_deg" };
/// assert_eq!(parse_finite(" 1.5", &pos).unwrap(), 1.5);
/// let err = parse_finite("NaN", &pos).unwrap_err().to_string();
/// assert!(err.contains("log.csv:3") && err.contains("yaw_deg"));
/// ```
pub fn parse_finite(field: &str, pos: &CsvPos<'_>) -> Result<f64, IoError> {
    let f = field.trim();
    if f.is_empty() {
        return Err(pos.error("missing value (expected a number)"));
    }
    match f.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(pos.error(format!("`{}` is not a finite number", echo(f)))),
        Err(_) => Err(pos.error(format!("`{}` is not a number", echo(f)))),
    }
}

/// One data row of a numeric CSV table: its line and the requested columns' values.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvRow {
    /// 1-based line in the file.
    pub line: usize,
    /// The values, in the order the columns were requested.
    pub values: Vec<f64>,
}

/// Finds each named column in a header, or names the first one missing.
pub(crate) fn locate_columns(
    path: &Path,
    header: &Header,
    columns: &[&str],
) -> Result<Vec<usize>, IoError> {
    columns
        .iter()
        .map(|c| {
            header
                .names
                .iter()
                .position(|h| h == c)
                .ok_or_else(|| IoError::Value {
                    path: path.to_path_buf(),
                    line: header.line,
                    key: (*c).to_string(),
                    message: format!(
                        "missing column (the header must name {}; found {})",
                        columns.join(","),
                        echo(&header.names.join(","))
                    ),
                })
        })
        .collect()
}

/// One row of a numeric table: the requested columns' values, or why not.
fn numeric_row(
    path: &Path,
    rec: &csv::ByteRecord,
    line: usize,
    n_fields: usize,
    idx: &[usize],
    columns: &[&str],
) -> Result<CsvRow, IoError> {
    if rec.len() != n_fields {
        return Err(ragged_row(path, line, rec.len(), n_fields));
    }
    let values = idx
        .iter()
        .zip(columns)
        .map(|(&i, c)| {
            let pos = CsvPos {
                path,
                line,
                column: c,
            };
            parse_finite(&String::from_utf8_lossy(&rec[i]), &pos)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(CsvRow { line, values })
}

/// The error for a row whose field count is not the header's.
pub(crate) fn ragged_row(path: &Path, line: usize, fields: usize, n_fields: usize) -> IoError {
    IoError::Syntax {
        path: path.to_path_buf(),
        line,
        column: 1,
        message: format!("ragged row: {fields} fields where the header has {n_fields}"),
    }
}

/// Reads the named numeric columns of a CSV table (other columns are ignored).
///
/// The text follows the rules of [`records`] (`#` comments, blank lines,
/// CRLF, a byte-order mark, RFC 4180 quotes). A missing column, a ragged
/// row, an empty or non-numeric field, NaN or infinity is an error naming
/// the file, the line and the column; so is a table with no rows. The file
/// is read once, so a pipe works as well as a file.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("t.csv");
/// std::fs::write(&p, "# a table\nb,a\n1,2\n3,4\n").unwrap();
/// let rows = dockcal::io::read_numeric_csv(&p, &["a", "b"]).unwrap();
/// assert_eq!(rows[1].values, vec![4.0, 3.0]);
/// assert_eq!(rows[1].line, 4);
/// ```
pub fn read_numeric_csv(path: &Path, columns: &[&str]) -> Result<Vec<CsvRow>, IoError> {
    numeric_csv_from_bytes(path, &read_bytes(path)?, columns)
}

/// [`read_numeric_csv`] of text already read (`path` names it in errors).
///
/// ```
/// let rows = dockcal::io::numeric_csv_from_bytes(std::path::Path::new("t.csv"), b"a\n1\n", &["a"]).unwrap();
/// assert_eq!(rows[0].values, vec![1.0]);
/// ```
pub fn numeric_csv_from_bytes(
    path: &Path,
    bytes: &[u8],
    columns: &[&str],
) -> Result<Vec<CsvRow>, IoError> {
    let mut body = bytes;
    let header = match records::read_header(path, &mut body)? {
        HeaderSearch::Found(h) => h,
        HeaderSearch::Missing { .. } => {
            return Err(IoError::Syntax {
                path: path.to_path_buf(),
                line: 1,
                column: 1,
                message: "the file is empty (expected a header row)".into(),
            })
        }
    };
    let idx = locate_columns(path, &header, columns)?;
    let n_fields = header.names.len();
    let mut rows = Vec::new();
    let mut first_error = None;
    let splitter = Splitter::for_text(body);
    records::for_each_record(path, body, splitter, |k, rec| {
        let line = header.line + k;
        match numeric_row(path, rec, line, n_fields, &idx, columns) {
            Ok(r) => rows.push(r),
            Err(e) => first_error = Some(e),
        }
        first_error.is_none()
    })?;
    if let Some(e) = first_error {
        return Err(e);
    }
    if rows.is_empty() {
        return Err(IoError::Syntax {
            path: path.to_path_buf(),
            line: header.line,
            column: 1,
            message: "the table has a header but no rows".into(),
        });
    }
    Ok(rows)
}

/// Writes `bytes` to `path` atomically: a one-file [`output::OutputSet`].
///
/// The file goes to a temporary beside the target and is renamed over it;
/// the parent folder is made if needed. On failure the target is untouched
/// and no temporary is left. A target that is a folder, a FIFO, a device
/// node or a symbolic link is refused, never replaced.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("sub/out.csv");
/// dockcal::io::write_atomic(&p, b"a,b\n").unwrap();
/// assert_eq!(std::fs::read_to_string(&p).unwrap(), "a,b\n");
/// assert!(dockcal::io::write_atomic(std::path::Path::new("/dev/null"), b"x").is_err());
/// ```
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let mut set = output::OutputSet::new();
    set.stage(path, bytes.to_vec())?;
    set.commit()?;
    Ok(())
}

/// Formats rows of numbers as CSV under a header, with optional `#` comment lines first.
///
/// ```
/// let s = dockcal::io::format_csv(&["# made by a test"], &["a_deg", "b_deg"], &[vec![1.0, 2.5]]);
/// assert_eq!(s, "# made by a test\na_deg,b_deg\n1,2.5\n");
/// ```
pub fn format_csv(comments: &[&str], header: &[&str], rows: &[Vec<f64>]) -> String {
    let mut s = String::new();
    for c in comments {
        s.push_str(c);
        s.push('\n');
    }
    s.push_str(&header.join(","));
    s.push('\n');
    for r in rows {
        let fields: Vec<String> = r.iter().map(|v| format!("{v}")).collect();
        s.push_str(&fields.join(","));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numeric_csv_rejects_bad_fields_with_position() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        for (body, want) in [
            ("a,b\n1,2\n3,x\n", "t.csv:3: `b`: `x` is not a number"),
            ("a,b\n1,2\n3\n", "t.csv:3:1: ragged row"),
            ("a,b\n1,inf\n", "t.csv:2: `b`: `inf` is not a finite number"),
            ("a,c\n1,2\n", "t.csv:1: `b`: missing column"),
            ("a,b\n", "header but no rows"),
            ("", "empty"),
            ("a,b\n1,\n", "t.csv:2: `b`: missing value"),
        ] {
            std::fs::write(&p, body).unwrap();
            let e = read_numeric_csv(&p, &["a", "b"]).unwrap_err().to_string();
            assert!(e.contains(want), "{body:?}: got {e}");
        }
    }

    #[test]
    fn atomic_write_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.txt");
        write_atomic(&p, b"1").unwrap();
        write_atomic(&p, b"2").unwrap();
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "2");
    }
}
