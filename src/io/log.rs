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

use super::records::{self, Header, HeaderSearch, Splitter};
use super::{parse_finite, ragged_row, CsvPos, IoError};
use crate::model::{arcsec_to_rad, rad_to_arcsec, Attitude, JointAngles};
use crate::rig::{LogRows, Measurement};
use rayon::prelude::*;
use std::io::Read;
use std::path::{Path, PathBuf};

/// How to read a log.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogOptions {
    /// Skip rows that fail instead of stopping at the first.
    pub skip_bad_rows: bool,
    /// Accept `_deg` columns whose values all look like radians (otherwise an error).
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
/// The memory a row takes while the log is read and fitted, beyond its compact
/// storage ([`LogRows::row_bytes`]) (bytes): 4 for a line number, and the fit's
/// per-row statistics: normalised residuals (24), leverages (12, `f32`) and the
/// outlier mask (1). (The robust stages' residuals, 24, are gone before these come.)
const FIT_ROW_BYTES: u64 = 4 + 24 + 12 + 1;
/// The memory a row takes while the log is read and fitted is this many quarters of
/// its bytes: a quarter more for the vectors' growth and the allocator.
const ROW_MEMORY_QUARTERS: u64 = 5;
/// Memory kept back for the rest of the process (bytes): thread stacks, the
/// allocator's per-thread arenas (address space under `ulimit -v`), the fit's buffers.
const PROCESS_RESERVE: u64 = 256 << 20;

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

/// The six angle quantities of a log, in the order cmd ψ, θ, φ, then γ, α, β.
pub const LOG_QUANTITIES: [&str; 6] = ["psi_cmd", "theta_cmd", "phi_cmd", "yaw", "roll", "pitch"];
/// The optional sigma columns.
pub const SIGMA_COLUMNS: [&str; 3] = [
    "yaw_sigma_arcsec",
    "roll_sigma_arcsec",
    "pitch_sigma_arcsec",
];

/// The size of the blocks parsed in parallel.
const BLOCK: usize = 1 << 20;
/// How many blocks are read (while the batch before is parsed) before they
/// are parsed in parallel.
const BATCH: usize = 8;

/// One angle column of the log.
#[derive(Debug)]
struct Column {
    index: usize,
    name: String,
    radians: bool,
}

/// Where the log's quantities sit in its rows.
#[derive(Debug)]
struct Layout {
    /// The six angle columns, in the order of [`LOG_QUANTITIES`].
    cols: Vec<Column>,
    /// The three sigma columns, if given.
    sigma: Option<Vec<usize>>,
    /// The names of the columns not used.
    ignored: Vec<String>,
    /// The header's field count: every row must have as many.
    n_fields: usize,
}

/// An error about the header's column `key`.
fn header_error(path: &Path, header: &Header, key: &str, message: String) -> IoError {
    IoError::Value {
        path: path.to_path_buf(),
        line: header.line,
        key: key.to_string(),
        message,
    }
}

/// The column of quantity `q`, as `q_deg` or `q_rad` (exactly one of them).
fn angle_column(path: &Path, header: &Header, q: &str) -> Result<Column, IoError> {
    let find = |name: &str| header.names.iter().position(|h| h == name);
    let (deg, rad) = (format!("{q}_deg"), format!("{q}_rad"));
    match (find(&deg), find(&rad)) {
        (Some(i), None) => Ok(Column { index: i, name: deg, radians: false }),
        (None, Some(i)) => Ok(Column { index: i, name: rad, radians: true }),
        (Some(_), Some(_)) => Err(header_error(
            path,
            header,
            &deg,
            format!("both `{deg}` and `{rad}` are present; give one"),
        )),
        (None, None) => Err(header_error(
            path,
            header,
            &deg,
            format!(
                "missing column (expected `{deg}` or `{rad}`; a log needs psi_cmd, theta_cmd, phi_cmd, yaw, roll, pitch; found {})",
                super::echo(&header.names.join(","))
            ),
        )),
    }
}

/// The three sigma columns, or none; one or two of them is an error.
fn sigma_columns(path: &Path, header: &Header) -> Result<Option<Vec<usize>>, IoError> {
    let sig: Vec<Option<usize>> = SIGMA_COLUMNS
        .iter()
        .map(|c| header.names.iter().position(|h| h == c))
        .collect();
    if sig.iter().all(Option::is_none) {
        return Ok(None);
    }
    if let Some(k) = sig.iter().position(Option::is_none) {
        return Err(header_error(
            path,
            header,
            SIGMA_COLUMNS[k],
            "missing column: give all three sigma columns or none".into(),
        ));
    }
    Ok(Some(sig.into_iter().flatten().collect()))
}

/// Finds the log's columns in its header.
fn locate(path: &Path, header: &Header) -> Result<Layout, IoError> {
    let cols = LOG_QUANTITIES
        .iter()
        .map(|q| angle_column(path, header, q))
        .collect::<Result<Vec<_>, _>>()?;
    let sigma = sigma_columns(path, header)?;
    let mut used = vec![false; header.names.len()];
    for i in cols
        .iter()
        .map(|c| c.index)
        .chain(sigma.iter().flatten().copied())
    {
        used[i] = true;
    }
    let ignored = header
        .names
        .iter()
        .zip(&used)
        .filter(|(_, u)| !**u)
        .map(|(h, _)| h.clone())
        .collect();
    Ok(Layout {
        cols,
        sigma,
        ignored,
        n_fields: header.names.len(),
    })
}

/// Parses a field's bytes as a finite number: the fast path of [`parse_finite`],
/// which gives the message when the bytes are not one.
fn parse_field(bytes: &[u8], pos: &CsvPos<'_>) -> Result<f64, IoError> {
    if let Some(v) = parse_plain(bytes) {
        return Ok(v);
    }
    match fast_float2::parse::<f64, _>(bytes) {
        Ok(v) if v.is_finite() => Ok(v),
        _ => parse_finite(&String::from_utf8_lossy(bytes), pos),
    }
}

/// Exact powers of ten, 10⁰ … 10¹⁹.
const POW10: [f64; 20] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19,
];

/// A plain decimal (`[+-]digits[.digits]`, at least one digit, at most 19)
/// whose digits, read as an integer `w`, have `w ≤ 2⁵³` (at most 19 after
/// the point): then `w` and `10^frac` are exact doubles and `w / 10^frac` is
/// one correctly rounded operation, the same bits as any correct parser
/// (fast-float's own fast path). `None` for anything else, which the full
/// parser then reads.
#[inline]
fn parse_plain(bytes: &[u8]) -> Option<f64> {
    let (neg, digits) = match bytes.first()? {
        b'-' => (true, &bytes[1..]),
        b'+' => (false, &bytes[1..]),
        _ => (false, bytes),
    };
    if digits.is_empty() || digits.len() > 20 {
        return None;
    }
    // The integer part a byte at a time (it is short), up to the point.
    let mut w: u64 = 0;
    let mut i = 0;
    while let Some(&b) = digits.get(i) {
        let d = b.wrapping_sub(b'0');
        if d >= 10 {
            break;
        }
        // Past 19 digits `w` may wrap: such fields are refused below.
        w = w.wrapping_mul(10).wrapping_add(d as u64);
        i += 1;
    }
    let frac = match digits.get(i) {
        None => &digits[i..],
        Some(b'.') => &digits[i + 1..],
        Some(_) => return None,
    };
    if i + frac.len() == 0 || i + frac.len() > 19 {
        return None;
    }
    let w = decimal_digits(bytes, frac, w)?;
    if w > 1 << 53 {
        return None;
    }
    let v = w as f64 / POW10[frac.len()];
    Some(if neg { -v } else { v })
}

/// `w` followed by the decimal digits `s`, a suffix of `field`, eight at a
/// time (the last few padded with leading zeros), or `None` if a byte is not
/// a digit. The caller keeps the count small enough not to overflow.
#[inline(always)]
fn decimal_digits(field: &[u8], mut s: &[u8], mut w: u64) -> Option<u64> {
    while let Some((chunk, rest)) = s.split_first_chunk::<8>() {
        w = w * 100_000_000 + eight_digits(u64::from_le_bytes(*chunk))?;
        s = rest;
    }
    let k = s.len();
    if k > 0 {
        let v = match field.last_chunk::<8>() {
            // The field's last eight bytes end with `s`: the 8 − k before it become '0's.
            Some(last) => {
                let keep = !0u64 << (8 * (8 - k));
                (u64::from_le_bytes(*last) & keep) | (0x3030_3030_3030_3030 & !keep)
            }
            None => s.iter().fold(0x3030_3030_3030_3030u64, |v, &b| {
                (v >> 8) | (b as u64) << 56
            }),
        };
        w = w * TEN_TO[k] + eight_digits(v)?;
    }
    Some(w)
}

/// 10⁰ … 10⁷ as integers.
const TEN_TO: [u64; 8] = [1, 10, 100, 1_000, 10_000, 100_000, 1_000_000, 10_000_000];

/// The value of eight ASCII digits (the first byte the most significant), or
/// `None` if a byte is not a digit.
#[inline(always)]
fn eight_digits(v: u64) -> Option<u64> {
    // Every byte in b'0'..=b'9': neither v − '0' nor v + (0x7f − '9') sets bit 7
    // of the lowest byte that is not a digit.
    let lo = v.wrapping_sub(0x3030_3030_3030_3030);
    let hi = v.wrapping_add(0x4646_4646_4646_4646);
    if (lo | hi) & 0x8080_8080_8080_8080 != 0 {
        return None;
    }
    // Pairs, then quadruples, then the eight.
    let v = lo.wrapping_mul(10).wrapping_add(lo >> 8);
    let m = 0x0000_00ff_0000_00ff;
    let v = ((v & m).wrapping_mul(100 + (1_000_000 << 32)))
        .wrapping_add(((v >> 16) & m).wrapping_mul(1 + (10_000 << 32)))
        >> 32;
    Some(v & 0xffff_ffff)
}

/// The commanded joints and the measured attitude of a row, in radians.
fn parse_angles(
    path: &Path,
    rec: &[&[u8]],
    line: usize,
    cols: &[Column],
) -> Result<(JointAngles, Attitude), IoError> {
    let mut v = [0.0; 6];
    for (k, c) in cols.iter().enumerate() {
        let pos = CsvPos {
            path,
            line,
            column: &c.name,
        };
        let x = parse_field(rec[c.index], &pos)?;
        v[k] = if c.radians { x } else { x.to_radians() };
    }
    for (k, limit) in [
        (2, MAX_ANGLE_DEG),
        (3, MAX_ANGLE_DEG),
        (4, MAX_ROLL_DEG),
        (5, MAX_ANGLE_DEG),
    ] {
        let deg = v[k].to_degrees();
        if deg.abs() > limit {
            let pos = CsvPos {
                path,
                line,
                column: &cols[k].name,
            };
            let f = super::echo(&String::from_utf8_lossy(rec[cols[k].index]));
            return Err(pos.error(format!(
                "`{f}` is out of range (allowed |value| <= {limit} deg)"
            )));
        }
    }
    let cmd = JointAngles::new(v[0], v[1], v[2]);
    if let Err(e) = cmd.check_domain() {
        let k = match e {
            crate::model::DomainError::OutOfRange { name: "psi", .. } => 0,
            _ => 1,
        };
        let pos = CsvPos {
            path,
            line,
            column: &cols[k].name,
        };
        return Err(pos.error(e));
    }
    Ok((cmd, Attitude::new(v[3], v[4], v[5])))
}

/// A row's three standard deviations in radians, from arcsec; each must be positive.
fn parse_sigma(
    path: &Path,
    rec: &[&[u8]],
    line: usize,
    idx: &[usize],
) -> Result<[f64; 3], IoError> {
    let mut s = [0.0; 3];
    for (k, &i) in idx.iter().enumerate() {
        let pos = CsvPos {
            path,
            line,
            column: SIGMA_COLUMNS[k],
        };
        let x = parse_field(rec[i], &pos)?;
        let (lo, hi) = SIGMA_RANGE_ARCSEC;
        if !(lo..=hi).contains(&x) {
            let f = super::echo(&String::from_utf8_lossy(rec[i]));
            return Err(pos.error(format!(
                "`{f}` is not a usable standard deviation (allowed [{lo:e}, {hi:e}] arcsec)"
            )));
        }
        s[k] = arcsec_to_rad(x);
    }
    Ok(s)
}

/// One row of the log as a measurement, or why not.
fn parse_row(
    path: &Path,
    rec: &[&[u8]],
    line: usize,
    layout: &Layout,
) -> Result<Measurement, IoError> {
    if rec.len() != layout.n_fields {
        return Err(ragged_row(path, line, rec.len(), layout.n_fields));
    }
    let (cmd, att) = parse_angles(path, rec, line, &layout.cols)?;
    let sigma = match &layout.sigma {
        None => None,
        Some(idx) => Some(parse_sigma(path, rec, line, idx)?),
    };
    Ok(Measurement {
        line,
        cmd,
        att,
        sigma,
    })
}

/// Adds `offset` to the line an error names.
fn shift_line(e: &mut IoError, offset: usize) {
    if let IoError::Syntax { line, .. } | IoError::Value { line, .. } = e {
        *line += offset;
    }
}

/// The rows and errors of one block.
#[derive(Debug)]
struct BlockRows {
    rows: LogRows,
    errs: Vec<IoError>,
}

/// Parses one block of whole records with `splitter`, its lines numbered
/// from `offset + 1`; stops at the first error unless `keep_going`.
fn parse_block(
    path: &Path,
    bytes: &[u8],
    offset: usize,
    layout: &Layout,
    keep_going: bool,
    splitter: Splitter,
) -> BlockRows {
    let mut rows = LogRows::new();
    // A row takes at least a dozen bytes; most, thirty or more.
    let _ = rows.try_reserve(bytes.len() / 32 + 1);
    let mut errs = Vec::new();
    let done = records::for_each_fields(path, bytes, splitter, |line, rec| {
        match parse_row(path, rec, offset + line, layout) {
            Ok(m) => rows.push(m),
            Err(e) => errs.push(e),
        }
        keep_going || errs.is_empty()
    });
    if let Err(mut e) = done {
        shift_line(&mut e, offset);
        errs.push(e);
    }
    BlockRows { rows, errs }
}

/// Reads an input in blocks that each end at a record end (a line end
/// outside quotes), or at the end of the input.
struct BlockReader<'a, R> {
    input: R,
    /// Bytes read past the last whole record.
    carry: Vec<u8>,
    eof: bool,
    block: usize,
    /// The input, for errors.
    path: &'a Path,
    /// The line before the first block's first line, plus the line ends of the blocks returned.
    lines: usize,
}

impl<'a, R: Read> BlockReader<'a, R> {
    fn new(input: R, block: usize, path: &'a Path, header_line: usize) -> Self {
        Self {
            input,
            carry: Vec::new(),
            eof: false,
            block: block.max(1),
            path,
            lines: header_line,
        }
    }

    /// The error for a record that grows past [`MAX_RECORD_BYTES`] without ending.
    fn too_long(&self) -> IoError {
        IoError::Syntax {
            path: self.path.to_path_buf(),
            line: self.lines + 1,
            column: 1,
            message: format!(
                "a record (a line, or a quoted field with its line ends) longer than {} bytes: expected a line end, or a closing quote",
                MAX_RECORD_BYTES
            ),
        }
    }

    /// Reads into `buf` until it is full or the input ends; returns the count.
    fn fill(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut got = 0;
        while got < buf.len() {
            match self.input.read(&mut buf[got..]) {
                Ok(0) => {
                    self.eof = true;
                    break;
                }
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(got)
    }

    /// The next block and the line before its first, or `None` at the end of the input.
    fn next_block(&mut self) -> Result<Option<(usize, Vec<u8>)>, IoError> {
        let read_err = |source| IoError::Read {
            path: self.path.to_path_buf(),
            source,
        };
        let mut buf = std::mem::take(&mut self.carry);
        while !self.eof {
            let start = buf.len();
            buf.resize(start + self.block, 0);
            let got = self.fill(&mut buf[start..]).map_err(read_err)?;
            buf.truncate(start + got);
            let whole = records::whole_records_len(&buf);
            if whole.is_none() && buf.len() > self.block + MAX_RECORD_BYTES {
                return Err(self.too_long());
            }
            if self.eof {
                break;
            }
            if let Some(k) = whole {
                self.carry = buf.split_off(k);
                let first = self.lines;
                self.lines += memchr::memchr_iter(b'\n', &buf).count();
                return Ok(Some((first, buf)));
            }
        }
        Ok((!buf.is_empty()).then_some((self.lines, buf)))
    }

    /// Up to `n` next blocks (none at the end of the input).
    fn next_batch(&mut self, n: usize) -> Result<Vec<(usize, Vec<u8>)>, IoError> {
        let mut blocks = Vec::with_capacity(n);
        while blocks.len() < n {
            match self.next_block()? {
                Some(b) => blocks.push(b),
                None => break,
            }
        }
        Ok(blocks)
    }
}

/// The rows of a log and the rows skipped.
type Rows = (LogRows, Vec<IoError>);

/// Reads and parses the rows after the header: each batch of blocks is
/// parsed in parallel on a second thread while this one appends the batch
/// before it and reads the next.
fn read_rows<R: Read>(
    path: &Path,
    blocks: &mut BlockReader<'_, R>,
    layout: &Layout,
    opts: LogOptions,
    size_hint: u64,
) -> Result<Rows, IoError> {
    let mut acc = (LogRows::new(), Vec::new());
    let budget = Budget {
        limit: opts
            .memory_limit
            .or_else(|| available_memory().map(|m| m.saturating_sub(PROCESS_RESERVE)))
            .unwrap_or(u64::MAX),
        size_hint,
        row_bytes: LogRows::row_bytes(layout.sigma.is_some()) as u64,
    };
    // A short first batch, so that parsing starts early.
    let mut batch = blocks.next_batch(2)?;
    // The batch parsed but not yet appended, and its first block's length.
    let mut pending: Option<(Vec<BlockRows>, usize)> = None;
    while !batch.is_empty() {
        let first_bytes = batch[0].1.len();
        let (parsed, appended, next) = std::thread::scope(|sc| {
            let parse = sc.spawn(|| {
                batch
                    .par_iter()
                    .map(|(first, b)| {
                        let split = Splitter::for_text(b);
                        parse_block(path, b, *first, layout, opts.skip_bad_rows, split)
                    })
                    .collect::<Vec<BlockRows>>()
            });
            let appended = match pending.take() {
                Some((p, bytes)) => absorb(path, &mut acc, p, bytes, opts, &budget),
                None => Ok(()),
            };
            let next = match appended {
                Ok(()) => blocks.next_batch(BATCH),
                Err(_) => Ok(Vec::new()),
            };
            let parsed = parse
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p));
            (parsed, appended, next)
        });
        appended?;
        pending = Some((parsed, first_bytes));
        batch = next?;
    }
    if let Some((p, bytes)) = pending {
        absorb(path, &mut acc, p, bytes, opts, &budget)?;
    }
    Ok(acc)
}

/// The memory the rows may take.
struct Budget {
    /// Bytes the rows may take.
    limit: u64,
    /// The input's size (bytes; 0 when unknown).
    size_hint: u64,
    /// Bytes a row takes.
    row_bytes: u64,
}

/// Appends a parsed batch (whose first block had `first_bytes` bytes) to the
/// rows and the rows skipped; at the first batch reserves room for the whole input. An error when the
/// rows would pass the budget, or a row is bad and not to be skipped.
fn absorb(
    path: &Path,
    (rows, skipped): &mut Rows,
    parsed: Vec<BlockRows>,
    first_bytes: usize,
    opts: LogOptions,
    budget: &Budget,
) -> Result<(), IoError> {
    let Budget {
        limit,
        size_hint,
        row_bytes,
    } = *budget;
    if rows.is_empty() {
        let per_byte = parsed[0].rows.len() as f64 / first_bytes.max(1) as f64;
        let est = (size_hint as f64 * per_byte * 1.02) as usize;
        if rows_memory(est as u64, row_bytes) > limit {
            return Err(too_large(path, est as u64, limit, true, row_bytes));
        }
        if rows
            .try_reserve(est.min(size_hint as usize / 8 + 16))
            .is_err()
        {
            return Err(too_large(path, est as u64, limit, true, row_bytes));
        }
    }
    let after: usize = rows.len() + parsed.iter().map(|b| b.rows.len()).sum::<usize>();
    if rows_memory(after as u64, row_bytes) > limit {
        return Err(too_large(path, after as u64, limit, false, row_bytes));
    }
    for b in parsed {
        for e in b.errs {
            if !opts.skip_bad_rows {
                return Err(e);
            }
            skipped.push(e);
        }
        rows.append(b.rows);
    }
    Ok(())
}

/// The error for a log without usable rows.
fn no_rows(path: &Path, header_line: usize, skipped: &[IoError]) -> IoError {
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

/// When every value in the degree columns is so small that they look like
/// radians: the columns' names and what the values look like.
fn radian_check(cols: &[Column], rows: &LogRows) -> Option<(String, String)> {
    let deg_cols: Vec<usize> = (0..6).filter(|&k| !cols[k].radians).collect();
    if deg_cols.is_empty() {
        return None;
    }
    let row_max = |i: usize| {
        let m = rows.get(i);
        let v = [
            m.cmd.psi,
            m.cmd.theta,
            m.cmd.phi,
            m.att.yaw,
            m.att.roll,
            m.att.pitch,
        ];
        deg_cols
            .iter()
            .fold(0.0f64, |a, &k| a.max(v[k].to_degrees().abs()))
    };
    // A real log has a value above the radian-like bound within its first rows: stop there.
    if (0..rows.len()).into_par_iter().any(|i| row_max(i) > 0.2) {
        return None;
    }
    let max_deg = (0..rows.len())
        .into_par_iter()
        .map(row_max)
        .reduce(|| 0.0, f64::max);
    if !(max_deg > 0.0 && max_deg <= 0.2) {
        return None;
    }
    let names: Vec<&str> = deg_cols.iter().map(|&k| cols[k].name.as_str()).collect();
    Some((
        names.join(","),
        format!(
            "every value in the degree columns ({}) is at most {max_deg:.4} in magnitude: they look like radians (as degrees, the largest would be {:.2} deg); name the columns `_rad`, or pass --force-units if they really are degrees",
            names.join(", "),
            max_deg.to_degrees()
        ),
    ))
}

/// The memory this process may still take (bytes), if the system says: the least
/// of the available memory (`MemAvailable`), the cgroup's limit less its use, and
/// the address-space limit (`ulimit -v`) less the process' size.
///
/// ```
/// if let Some(m) = dockcal::io::log::available_memory() {
///     assert!(m > 0);
/// }
/// ```
pub fn available_memory() -> Option<u64> {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    let field = |text: &str, key: &str| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        line[key.len()..].split_whitespace().next()?.parse().ok()
    };
    let mut out: Option<u64> = None;
    let mut take = |v: Option<u64>| {
        if let Some(v) = v {
            out = Some(out.map_or(v, |o| o.min(v)));
        }
    };
    take(
        read("/proc/meminfo")
            .and_then(|t| field(&t, "MemAvailable:"))
            .map(|kb| kb * 1024),
    );
    let cg_max = read("/sys/fs/cgroup/memory.max").and_then(|t| t.trim().parse::<u64>().ok());
    let cg_cur = read("/sys/fs/cgroup/memory.current").and_then(|t| t.trim().parse::<u64>().ok());
    take(cg_max.map(|m| m.saturating_sub(cg_cur.unwrap_or(0))));
    let vm = read("/proc/self/status")
        .and_then(|t| field(&t, "VmSize:"))
        .map(|kb| kb * 1024);
    let limit = read("/proc/self/limits").and_then(|t| {
        let l = t.lines().find(|l| l.starts_with("Max address space"))?;
        l["Max address space".len()..]
            .split_whitespace()
            .next()?
            .parse::<u64>()
            .ok()
    });
    take(limit.map(|l| l.saturating_sub(vm.unwrap_or(0))));
    out
}

/// The memory `rows` rows of `row_bytes` ([`LogRows::row_bytes`]) take while read
/// and fitted (bytes).
fn rows_memory(rows: u64, row_bytes: u64) -> u64 {
    rows.saturating_mul((row_bytes + FIT_ROW_BYTES) * ROW_MEMORY_QUARTERS / 4)
}

/// The error when the rows will not fit in `limit` bytes.
fn too_large(path: &Path, rows: u64, limit: u64, whole: bool, row_bytes: u64) -> IoError {
    IoError::TooLarge {
        path: path.to_path_buf(),
        rows,
        need_mb: rows_memory(rows, row_bytes) / (1 << 20),
        available_mb: limit / (1 << 20),
        whole,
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
/// `_deg` columns whose values all look like radians are an error unless
/// `opts.force_units` (then a warning). A log whose rows would not fit in the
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
    if super::is_stdin(path) {
        return read_rows_from(path, std::io::stdin().lock(), 0, opts, BLOCK);
    }
    if let Some(text) = super::builtin::lookup(path) {
        return read_rows_from(path, text.as_bytes(), text.len() as u64, opts, BLOCK);
    }
    let file = std::fs::File::open(path).map_err(|source| IoError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    // Only a regular file's length is its size (a FIFO or a device says 0 or anything).
    let size = file
        .metadata()
        .ok()
        .filter(|m| m.is_file())
        .map_or(0, |m| m.len());
    read_rows_from(path, file, size, opts, BLOCK)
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
    if let Some((key, message)) = radian_check(&layout.cols, &rows) {
        if !opts.force_units {
            return Err(header_error(path, &header, &key, message));
        }
        warnings.push(format!(
            "{}: {message} (accepted: --force-units)",
            path.display()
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

/// Writes measurements as a log with the canonical `_deg` columns (and sigma
/// columns if every row has them), after `#` comment lines. Atomic.
///
/// ```
/// use dockcal::io::log::{read_log, write_log, LogOptions};
/// use dockcal::rig::Measurement;
/// use dockcal::model::{Attitude, JointAngles};
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("log.csv");
/// let m = Measurement { line: 0, cmd: JointAngles::from_deg(1.0, 2.0, 3.0), att: Attitude::new(0.01, 0.02, 0.03), sigma: None };
/// write_log(&p, &["# test"], &[m]).unwrap();
/// let back = read_log(&p, LogOptions::default()).unwrap();
/// // Attitudes are written to 1e-12 deg, about 2e-14 rad.
/// assert!((back.rows[0].att.roll - 0.02).abs() < 2e-14);
/// ```
pub fn write_log(path: &Path, comments: &[&str], rows: &[Measurement]) -> Result<(), IoError> {
    super::write_atomic(path, log_text(comments, rows).as_bytes())
}

/// A log as CSV text, as [`write_log`] writes it (for an [`super::output::OutputSet`]).
///
/// ```
/// let t = dockcal::io::log::log_text(&["# empty"], &[]);
/// assert_eq!(t, "# empty\npsi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n");
/// ```
pub fn log_text(comments: &[&str], rows: &[Measurement]) -> String {
    use std::fmt::Write;
    let with_sigma = !rows.is_empty() && rows.iter().all(|r| r.sigma.is_some());
    let mut s = String::with_capacity(rows.len() * 100 + 200);
    for c in comments {
        s.push_str(c);
        s.push('\n');
    }
    s.push_str("psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg");
    if with_sigma {
        s.push_str(",yaw_sigma_arcsec,roll_sigma_arcsec,pitch_sigma_arcsec");
    }
    s.push('\n');
    for r in rows {
        let c = r.cmd.to_deg();
        let a = r.att.to_deg();
        let _ = write!(
            s,
            "{},{},{},{:.12},{:.12},{:.12}",
            c[0], c[1], c[2], a[0], a[1], a[2]
        );
        if let (true, Some(sg)) = (with_sigma, r.sigma) {
            let _ = write!(
                s,
                ",{},{},{}",
                rad_to_arcsec(sg[0]),
                rad_to_arcsec(sg[1]),
                rad_to_arcsec(sg[2])
            );
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pos() -> CsvPos<'static> {
        CsvPos {
            path: Path::new("log.csv"),
            line: 2,
            column: "yaw_deg",
        }
    }

    proptest! {
        /// The fast byte parser reads every number exactly as the standard library does.
        #[test]
        fn fast_parse_agrees_with_std(x in -1e6f64..1e6, digits in 0usize..17) {
            for text in [format!("{x:.digits$}"), format!("{x:e}"), format!("{x}")] {
                let want: f64 = text.parse().unwrap();
                prop_assert_eq!(parse_field(text.as_bytes(), &pos()).unwrap().to_bits(), want.to_bits());
            }
        }
    }

    /// One numeric field of a generated row.
    #[derive(Debug, Clone)]
    struct Num {
        x: f64,
        fmt: u8,
        quoted: bool,
        pre: &'static str,
        post: &'static str,
    }

    /// One generated line (a row may span lines inside its quoted note).
    #[derive(Debug, Clone)]
    enum Line {
        Blank(&'static str),
        Comment(&'static str, String),
        /// The six angles (in the header's order), the note, and what is wrong (0: nothing,
        /// 1: the last field is missing, 2: the first is not a number).
        Row(Vec<Num>, String, u8),
    }

    /// A generated log.
    #[derive(Debug, Clone)]
    struct Gen {
        bom: bool,
        before: Vec<Line>,
        quote_header: bool,
        note_at: usize,
        body: Vec<(Line, bool)>,
        last_terminated: bool,
    }

    /// The text of a generated log, its header line, its good rows and its bad rows' lines.
    struct Rendered {
        text: String,
        header_line: usize,
        header_end: usize,
        rows: Vec<Measurement>,
        bad: Vec<usize>,
    }

    fn number(n: &Num) -> String {
        let x = n.x;
        let s = match n.fmt % 6 {
            0 => format!("{x}"),
            1 => format!("{x:e}"),
            2 => format!("{x:.3}"),
            3 => format!("{x:+.2}"),
            4 => format!("{x:E}"),
            _ => {
                let s = format!("{x:.4}");
                if let Some(r) = s.strip_prefix("-0.") {
                    format!("-.{r}")
                } else if let Some(r) = s.strip_prefix("0.") {
                    format!(".{r}")
                } else {
                    s
                }
            }
        };
        if n.quoted {
            format!("\"{}{s}{}\"{}", n.pre, n.post, n.post)
        } else {
            format!("{}{s}{}", n.pre, n.post)
        }
    }

    /// A note: quoted (with `""` for `"`) unless it is letters only.
    fn note(t: &str) -> String {
        if t.chars().all(|c| c.is_ascii_lowercase()) {
            t.to_string()
        } else {
            format!("\"{}\"", t.replace('"', "\"\""))
        }
    }

    const NAMES: [&str; 6] = [
        "yaw_deg",
        "psi_cmd_deg",
        "roll_deg",
        "theta_cmd_deg",
        "pitch_deg",
        "phi_cmd_deg",
    ];

    fn render_line(line: &Line, note_at: usize) -> String {
        match line {
            Line::Blank(ws) => ws.to_string(),
            Line::Comment(indent, t) => format!("{indent}#{t}"),
            Line::Row(nums, t, bad) => {
                let mut f: Vec<String> = nums.iter().map(number).collect();
                if *bad == 2 {
                    f[0] = format!("x{}", f[0]);
                }
                f.insert(note_at, note(t));
                if *bad == 1 {
                    f.pop();
                }
                f.join(",")
            }
        }
    }

    /// The measurement a good row stands for, by the standard library's parser.
    fn expected_row(nums: &[Num], line: usize) -> Measurement {
        let v: Vec<f64> = nums
            .iter()
            .map(|n| {
                number(n)
                    .trim()
                    .trim_matches('"')
                    .trim()
                    .parse::<f64>()
                    .unwrap()
                    .to_radians()
            })
            .collect();
        Measurement {
            line,
            cmd: JointAngles::new(v[1], v[3], v[5]),
            att: Attitude::new(v[0], v[2], v[4]),
            sigma: None,
        }
    }

    fn render(g: &Gen) -> Rendered {
        let mut text = String::from(if g.bom { "\u{feff}" } else { "" });
        for l in &g.before {
            text += &render_line(l, g.note_at);
            text += "\n";
        }
        let header_line = g.before.len() + 1;
        let mut names: Vec<String> = NAMES.iter().map(|n| n.to_string()).collect();
        names.insert(g.note_at, "note".into());
        if g.quote_header {
            names = names.iter().map(|n| format!("\"{n}\"")).collect();
        }
        text += &names.join(",");
        text += "\r\n";
        let header_end = text.len();
        let (mut line, mut rows, mut bad) = (header_line + 1, Vec::new(), Vec::new());
        for (k, (l, crlf)) in g.body.iter().enumerate() {
            let r = render_line(l, g.note_at);
            match l {
                Line::Row(nums, _, 0) => rows.push(expected_row(nums, line)),
                Line::Row(..) => bad.push(line),
                _ => {}
            }
            line += 1 + r.matches('\n').count();
            text += &r;
            if k + 1 < g.body.len() || g.last_terminated {
                text += if *crlf { "\r\n" } else { "\n" };
            }
        }
        Rendered {
            text,
            header_line,
            header_end,
            rows,
            bad,
        }
    }

    fn blank() -> impl Strategy<Value = &'static str> {
        prop::sample::select(vec!["", " ", "\t", "  \t "])
    }

    fn comment() -> impl Strategy<Value = Line> {
        prop_oneof![
            blank().prop_map(Line::Blank),
            (blank(), "[a-z ,#\"]{0,12}").prop_map(|(i, t)| Line::Comment(i, t)),
        ]
    }

    fn num() -> impl Strategy<Value = Num> {
        let pad = || prop::sample::select(vec!["", " ", "\t"]);
        (
            -80.0f64..80.0,
            0u8..6,
            prop::bool::weighted(0.2),
            pad(),
            pad(),
        )
            .prop_map(|(x, fmt, quoted, pre, post)| Num {
                x,
                fmt,
                quoted,
                // A blank before a quote would make it an ordinary character.
                pre: if quoted { "" } else { pre },
                post,
            })
    }

    fn line() -> impl Strategy<Value = Line> {
        let row = (
            prop::collection::vec(num(), 6),
            prop_oneof!["[a-z]{0,4}", "[a-z ,#\"\n]{0,10}", "[a-z]{0,3}\r\n# x"],
            prop::sample::select(vec![0u8, 0, 0, 0, 0, 0, 0, 0, 1, 2]),
        )
            .prop_map(|(n, t, b)| Line::Row(n, t, b));
        prop_oneof![1 => comment(), 3 => row]
    }

    fn log() -> impl Strategy<Value = Gen> {
        (
            any::<bool>(),
            prop::collection::vec(comment(), 0..4),
            any::<bool>(),
            0usize..7,
            prop::collection::vec((line(), any::<bool>()), 0..24),
            any::<bool>(),
        )
            .prop_map(
                |(bom, before, quote_header, note_at, body, last_terminated)| Gen {
                    bom,
                    before,
                    quote_header,
                    note_at,
                    body,
                    last_terminated,
                },
            )
    }

    fn layout_of(r: &Rendered) -> Layout {
        let mut input = r.text.as_bytes();
        let HeaderSearch::Found(h) = records::read_header(Path::new("g.csv"), &mut input).unwrap()
        else {
            panic!("no header");
        };
        assert_eq!(h.line, r.header_line);
        locate(Path::new("g.csv"), &h).unwrap()
    }

    fn lines_of(errs: &[IoError]) -> Vec<usize> {
        errs.iter()
            .map(|e| match e {
                IoError::Syntax { line, .. } | IoError::Value { line, .. } => *line,
                _ => 0,
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]

        /// The fast splitter (when there is no quote) and the csv crate give the rows
        /// and errors the generator wrote, at their lines; so does the whole reader,
        /// whatever its block size.
        #[test]
        fn both_paths_read_what_was_written(g in log(), block in 1usize..96) {
            let r = render(&g);
            let layout = layout_of(&r);
            let body = &r.text.as_bytes()[r.header_end..];
            let shift = |v: &[usize]| v.iter().map(|l| l - r.header_line).collect::<Vec<_>>();
            let want_rows: Vec<Measurement> = r.rows.iter()
                .map(|m| Measurement { line: m.line - r.header_line, ..*m })
                .collect();
            let csv = parse_block(Path::new("g.csv"), body, 0, &layout, true, Splitter::Csv);
            prop_assert_eq!(&csv.rows.to_vec(), &want_rows);
            prop_assert_eq!(lines_of(&csv.errs), shift(&r.bad));
            if !body.contains(&b'"') {
                let plain = parse_block(Path::new("g.csv"), body, 0, &layout, true, Splitter::Plain);
                prop_assert_eq!(&plain.rows, &csv.rows);
                let msgs = |e: &[IoError]| e.iter().map(|e| e.to_string()).collect::<Vec<_>>();
                prop_assert_eq!(msgs(&plain.errs), msgs(&csv.errs));
            }
            let opts = LogOptions { skip_bad_rows: true, ..Default::default() };
            for b in [block, BLOCK] {
                let got = read_log_from(Path::new("g.csv"), r.text.as_bytes(), 0, opts, b);
                match got {
                    Ok(log) => {
                        prop_assert_eq!(&log.rows, &r.rows);
                        prop_assert_eq!(lines_of(&log.skipped), r.bad.clone());
                    }
                    Err(e) => {
                        prop_assert!(r.rows.is_empty(), "{}", e);
                        prop_assert_eq!(lines_of(&[e]), vec![r.header_line]);
                    }
                }
            }
        }
    }

    #[test]
    fn a_quoted_line_end_across_a_block_boundary_is_not_a_ragged_row() {
        let head = "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg,note\n";
        let row = "1,2,3,4,5,6,\"a\nb\"\n";
        let text = format!("{head}{}", row.repeat(50));
        for block in [1, 7, 14, 15, 16, 17, 100] {
            let log = read_log_from(
                Path::new("q.csv"),
                text.as_bytes(),
                0,
                LogOptions::default(),
                block,
            )
            .unwrap();
            let lines: Vec<usize> = log.rows.iter().map(|m| m.line).collect();
            assert_eq!(
                lines,
                (0..50).map(|k| 2 + 2 * k).collect::<Vec<_>>(),
                "block {block}"
            );
        }
    }

    #[test]
    fn indented_comments_and_blank_lines_before_the_header_keep_line_numbers() {
        let text = "\n   # indented\r\n\npsi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\r\n  # c\r\n1,2,3,4,5,6\r\n1,2,3\n";
        for block in [3, BLOCK] {
            let e = read_log_from(
                Path::new("l.csv"),
                text.as_bytes(),
                0,
                LogOptions::default(),
                block,
            )
            .unwrap_err()
            .to_string();
            assert_eq!(e, "l.csv:7:1: ragged row: 3 fields where the header has 6");
            let log = read_log_from(
                Path::new("l.csv"),
                text.as_bytes(),
                0,
                LogOptions {
                    skip_bad_rows: true,
                    ..Default::default()
                },
                block,
            )
            .unwrap();
            assert_eq!(log.rows[0].line, 6);
        }
    }

    proptest! {
        /// Plain decimals (the quick path) read as the standard library reads them.
        #[test]
        fn plain_decimals_agree_with_std(w in 0u64..(1 << 53), frac in 0usize..23, neg: bool, point: bool) {
            let s = w.to_string();
            let s = if frac == 0 {
                if point { format!("{s}.") } else { s }
            } else {
                let s = format!("{s:0>width$}", width = frac + 1);
                format!("{}.{}", &s[..s.len() - frac], &s[s.len() - frac..])
            };
            let text = if neg { format!("-{s}") } else { s };
            let want: f64 = text.parse().unwrap();
            prop_assert_eq!(parse_field(text.as_bytes(), &pos()).unwrap().to_bits(), want.to_bits());
        }
    }

    #[test]
    fn plain_parse_defers_what_it_cannot_read_exactly() {
        for text in [
            "",
            "-",
            "+",
            ".",
            "-.",
            "1.2.3",
            "1e3",
            "1 ",
            " 1",
            "9007199254740993",
            "0.12345678901234567890",
            "12345678901234567890",
            "1,5",
            "1234567:",
            "12345678.1234567/",
            "1.2345678-",
            "-+1",
            "1/345678.0",
        ] {
            assert_eq!(parse_plain(text.as_bytes()), None, "{text}");
        }
        assert_eq!(
            parse_plain(b"-0.0").map(f64::to_bits),
            Some((-0.0f64).to_bits())
        );
        assert_eq!(parse_plain(b"4.024857"), Some(4.024857));
        assert_eq!(parse_plain(b".5"), Some(0.5));
        assert_eq!(parse_plain(b"5."), Some(5.0));
    }

    #[test]
    fn fast_parse_rejects_what_std_rejects() {
        for bad in ["", "abc", "1.2.3", "nan", "inf", "-inf", "1e999", "0x10"] {
            assert!(parse_field(bad.as_bytes(), &pos()).is_err(), "{bad}");
        }
    }
}
