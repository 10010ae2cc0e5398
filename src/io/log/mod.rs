//! Rig logs: measured attitudes at commanded setpoints, as CSV.
//!
//! The canonical columns are
//! `psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg`; each
//! may end in `_rad` instead. Optional per-row standard deviations are
//! `yaw_sigma_arcsec,roll_sigma_arcsec,pitch_sigma_arcsec` (all three or
//! none). Column order is free and other columns are ignored.
//!
//! The text follows the rules of [`super::records`]: a line whose first
//! non-blank character is `#` is a comment; blank lines are skipped; CRLF
//! line ends and a UTF-8 byte-order mark are accepted; quotes follow
//! RFC 4180 (a quoted field may span lines); whitespace around a field is
//! trimmed; a trailing comma is one more, empty, field. Lines are counted
//! from the top of the file, comments, blank lines and quoted line ends
//! included.
//!
//! The input is read once, front to back (a pipe works), in blocks of
//! 1 MiB parsed in parallel, a batch of them while the next batch is read;
//! each block's rows go compactly into its own [`LogRows`], appended in order. Each block ends at a line end outside quotes;
//! a block without any `"` is split by a fast comma splitter, one with a
//! `"` by the csv crate. The two follow the same rules (a property test
//! checks that they give the same rows and errors).

mod arrays;
mod blocks;
mod columns;
mod memory;
mod number;
mod row;
#[cfg(test)]
mod tests;
mod units;
mod write;

pub use arrays::{log_from_columns, LogColumns};
pub use columns::{LOG_QUANTITIES, SIGMA_COLUMNS};
pub use memory::available_memory;
pub use write::{log_text, write_log, write_log_rows, write_log_text};

use super::provenance::{Hashing, RunInput};
use super::records::{self, HeaderSearch};
use super::IoError;
use crate::rig::{LogRows, Measurement};
use blocks::{read_rows, BlockReader, BLOCK};
use columns::{header_error, locate};
use std::io::Read;
use std::path::{Path, PathBuf};
use units::radian_check;

/// How to read a log.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogOptions {
    /// Skip rows that fail instead of stopping at the first.
    pub skip_bad_rows: bool,
    /// Accept `_deg` columns that look like radians, all of them or some (otherwise an error).
    pub force_units: bool,
    /// The memory the rows may take (bytes); `None`: what the machine has
    /// available ([`available_memory`]).
    pub memory_limit: Option<u64>,
}

/// The largest |value| of a measured yaw or pitch and of a commanded φ (deg):
/// a full turn either way (the measured yaw and pitch are atan2 angles within ±180°).
pub const MAX_ANGLE_DEG: f64 = 360.0;
/// The largest |measured roll| (deg): roll is an arcsine.
pub const MAX_ROLL_DEG: f64 = 90.0;
/// The range of a sigma (arcsec): below a micro-arcsecond no instrument measures,
/// and its weight 1/σ² would overflow the normal equations near 1e-160.
pub const SIGMA_RANGE_ARCSEC: (f64, f64) = (1e-6, 1e6);
/// The longest record (bytes): a line without an end, or an unterminated quote, is an error
/// once it passes this instead of being held whole in memory.
pub const MAX_RECORD_BYTES: usize = 1 << 20;

/// A rig log as read: its rows as a `Vec<Measurement>` ([`read_log`]) or
/// compactly as [`LogRows`] ([`read_log_rows`], for logs of millions of rows).
#[derive(Debug)]
pub struct RigLog<R = Vec<Measurement>> {
    /// The file.
    pub path: PathBuf,
    /// The rows that were read.
    pub rows: R,
    /// Columns present but not used.
    pub ignored_columns: Vec<String>,
    /// Rows skipped under [`LogOptions::skip_bad_rows`], with why.
    pub skipped: Vec<IoError>,
    /// Warnings about the log (for example values that look like radians in `_deg` columns).
    pub warnings: Vec<String>,
}

impl RigLog {
    /// Whether the log gives per-row standard deviations.
    pub fn has_sigmas(&self) -> bool {
        self.rows.first().is_some_and(|r| r.sigma.is_some())
    }
}

impl RigLog<LogRows> {
    /// Whether the log gives per-row standard deviations.
    ///
    /// ```
    /// let text = "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n1,2,3,4,5,6\n";
    /// let dir = tempfile::tempdir().unwrap();
    /// let p = dir.path().join("log.csv");
    /// std::fs::write(&p, text).unwrap();
    /// assert!(!dockcal::io::log::read_log_rows(&p, Default::default()).unwrap().has_sigmas());
    /// ```
    pub fn has_sigmas(&self) -> bool {
        self.rows.has_sigmas()
    }

    /// The log with its rows as [`Measurement`]s; an error when they do not fit in memory.
    fn expanded(self) -> Result<RigLog, IoError> {
        let mut rows = Vec::new();
        if rows.try_reserve_exact(self.rows.len()).is_err() {
            let n = self.rows.len() as u64;
            let bytes = n.saturating_mul(std::mem::size_of::<Measurement>() as u64);
            return Err(IoError::TooLarge {
                path: self.path,
                rows: n,
                need_mb: bytes / (1 << 20),
                available_mb: available_memory().unwrap_or(0) / (1 << 20),
                whole: true,
            });
        }
        rows.extend(self.rows.iter());
        Ok(RigLog {
            path: self.path,
            rows,
            ignored_columns: self.ignored_columns,
            skipped: self.skipped,
            warnings: self.warnings,
        })
    }
}

/// The error for a log without usable rows.
pub(super) fn no_rows(path: &Path, header_line: usize, skipped: &[IoError]) -> IoError {
    let message = match skipped.first() {
        None => "the log has a header but no rows".to_string(),
        Some(first) => format!(
            "no usable rows: all {} rows were bad; the first: {first}",
            skipped.len()
        ),
    };
    IoError::Syntax {
        path: path.to_path_buf(),
        line: header_line,
        column: 1,
        message,
    }
}

/// Reads a rig log.
///
/// A row that fails (missing field, ragged row, not a number, NaN or inf, an
/// angle outside the model's domain) is an error naming the file, the line and
/// the column, unless `opts.skip_bad_rows`, when it is skipped and recorded.
/// An empty file, or a header with no rows, is an error. The file is read
/// once, front to back, so a pipe or a named FIFO works; `-` is the standard input.
/// A measured yaw or pitch or a commanded φ beyond ±[`MAX_ANGLE_DEG`], a roll
/// beyond ±[`MAX_ROLL_DEG`] and a sigma outside [`SIGMA_RANGE_ARCSEC`] are bad rows.
/// `_deg` columns whose values all look like radians, or a mix of units (a `_deg`
/// column that fits the ideal rig only when read as radians, checked column by column)
/// are an error unless `opts.force_units` (then a warning). A log whose rows would not fit in the
/// memory available (`opts.memory_limit`, or [`available_memory`]) is an error
/// once its first 2 MiB are parsed (while at most the next 8 MiB are read),
/// before the rest is.
///
/// ```
/// use dockcal::io::log::{read_log, LogOptions};
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("log.csv");
/// std::fs::write(&p, "yaw_deg,roll_deg,pitch_deg,psi_cmd_deg,theta_cmd_deg,phi_cmd_rad,note\n2,1,0,2,1,0,x\n").unwrap();
/// let log = read_log(&p, LogOptions::default()).unwrap();
/// assert_eq!(log.rows.len(), 1);
/// assert_eq!(log.ignored_columns, vec!["note"]);
/// assert!((log.rows[0].cmd.psi - 2f64.to_radians()).abs() < 1e-15);
/// ```
pub fn read_log(path: &Path, opts: LogOptions) -> Result<RigLog, IoError> {
    read_log_rows(path, opts)?.expanded()
}

/// [`read_log`], the rows kept compactly as [`LogRows`] (about half the memory
/// of `Vec<Measurement>`): how `dockcal calibrate` reads a log.
///
/// ```
/// use dockcal::io::log::{read_log, read_log_rows, LogOptions};
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("log.csv");
/// std::fs::write(&p, "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n1,2,3,4,5,6\n# c\n2,3,4,5,6,7\n").unwrap();
/// let log = read_log_rows(&p, LogOptions::default()).unwrap();
/// assert_eq!(log.rows.to_vec(), read_log(&p, LogOptions::default()).unwrap().rows);
/// assert_eq!(log.rows.get(1).line, 4);
/// ```
pub fn read_log_rows(path: &Path, opts: LogOptions) -> Result<RigLog<LogRows>, IoError> {
    Ok(read_log_rows_as(path, opts, false)?.0)
}

/// [`read_log_rows`] and the log's record for the provenance, the same as
/// [`RunInput::of_file`] gives, but hashed as the log is read: a log is read once.
///
/// ```
/// use dockcal::io::log::{read_log_rows_traced, LogOptions};
/// use dockcal::io::provenance::RunInput;
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("log.csv");
/// std::fs::write(&p, "# c\npsi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n1,2,3,4,5,6\n").unwrap();
/// let (log, input) = read_log_rows_traced(&p, LogOptions::default()).unwrap();
/// assert_eq!((log.rows.len(), input), (1, RunInput::of_file(&p)));
/// ```
pub fn read_log_rows_traced(
    path: &Path,
    opts: LogOptions,
) -> Result<(RigLog<LogRows>, RunInput), IoError> {
    let (log, input) = read_log_rows_as(path, opts, true)?;
    Ok((log, input.unwrap_or_else(|| RunInput::of_file(path))))
}

/// [`read_log_rows`]; with `hash`, a regular file's record (the standard input,
/// a FIFO or a built-in log: `None`).
fn read_log_rows_as(
    path: &Path,
    opts: LogOptions,
    hash: bool,
) -> Result<(RigLog<LogRows>, Option<RunInput>), IoError> {
    if super::is_stdin(path) {
        let log = read_rows_from(path, std::io::stdin().lock(), 0, opts, BLOCK)?;
        return Ok((log, None));
    }
    if let Some(text) = super::builtin::lookup(path) {
        let log = read_rows_from(path, text.as_bytes(), text.len() as u64, opts, BLOCK)?;
        return Ok((log, None));
    }
    let file = std::fs::File::open(path).map_err(|source| IoError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    // Only a regular file's length is its size (a FIFO or a device says 0 or anything).
    let regular = file.metadata().ok().filter(|m| m.is_file());
    let size = regular.as_ref().map_or(0, |m| m.len());
    if !(hash && regular.is_some()) {
        return Ok((read_rows_from(path, file, size, opts, BLOCK)?, None));
    }
    let mut hashing = Hashing::new(file);
    let log = read_rows_from(path, &mut hashing, size, opts, BLOCK)?;
    Ok((log, Some(hashing.input(path))))
}

/// [`read_log`] from any input read once, front to back (`path` names it in errors).
///
/// ```
/// use dockcal::io::log::{read_log_reader, LogOptions};
/// let text = "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n1,2,3,4,5,6\n";
/// let log = read_log_reader(std::path::Path::new("-"), text.as_bytes(), LogOptions::default()).unwrap();
/// assert_eq!(log.rows[0].line, 2);
/// ```
pub fn read_log_reader(path: &Path, input: impl Read, opts: LogOptions) -> Result<RigLog, IoError> {
    read_log_from(path, input, 0, opts, BLOCK)
}

/// [`read_log_reader`] in blocks of `block` bytes (for tests and fuzzing of the block boundaries).
#[doc(hidden)]
pub fn read_log_blocks(
    path: &Path,
    input: impl Read,
    opts: LogOptions,
    block: usize,
) -> Result<RigLog, IoError> {
    read_log_from(path, input, 0, opts, block)
}

/// [`read_log`] from any input (`path` names it), in blocks of `block` bytes.
fn read_log_from(
    path: &Path,
    input: impl Read,
    size_hint: u64,
    opts: LogOptions,
    block: usize,
) -> Result<RigLog, IoError> {
    read_rows_from(path, input, size_hint, opts, block)?.expanded()
}

/// [`read_log_rows`] from any input (`path` names it), in blocks of `block` bytes.
fn read_rows_from(
    path: &Path,
    input: impl Read,
    size_hint: u64,
    opts: LogOptions,
    block: usize,
) -> Result<RigLog<LogRows>, IoError> {
    let mut reader = std::io::BufReader::with_capacity(block.max(8 << 10), input);
    let header = match records::read_header(path, &mut reader)? {
        HeaderSearch::Found(h) => h,
        HeaderSearch::Missing { lines } => {
            return Err(IoError::Syntax {
                path: path.to_path_buf(),
                line: lines.max(1),
                column: 1,
                message: "the file is empty (expected a header row and measurements)".into(),
            })
        }
    };
    let layout = locate(path, &header)?;
    let mut blocks = BlockReader::new(reader, block, path, header.line);
    let (rows, skipped) = read_rows(path, &mut blocks, &layout, opts, size_hint)?;
    if rows.is_empty() {
        return Err(no_rows(path, header.line, &skipped));
    }
    let mut warnings = Vec::new();
    if let Some(r) = radian_check(&layout.cols, &rows) {
        if !opts.force_units {
            return Err(header_error(path, &header, &r.key, r.message));
        }
        warnings.push(format!(
            "{}: {} (accepted: --force-units)",
            path.display(),
            r.message
        ));
    }
    Ok(RigLog {
        path: path.to_path_buf(),
        warnings,
        rows,
        ignored_columns: layout.ignored,
        skipped,
    })
}
