//! Rig logs: measured attitudes at commanded setpoints, as CSV.
//!
//! The canonical columns are
//! `psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg`; each
//! may end in `_rad` instead. Optional per-row standard deviations are
//! `yaw_sigma_arcsec,roll_sigma_arcsec,pitch_sigma_arcsec` (all three or
//! none). Column order is free, other columns are ignored, and lines that
//! start with `#` are comments.

use super::{csv_error, header_line, parse_finite, CsvPos, IoError};
use crate::model::{arcsec_to_rad, rad_to_arcsec, Attitude, JointAngles};
use crate::rig::Measurement;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// How to read a log.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogOptions {
    /// Skip rows that fail instead of stopping at the first.
    pub skip_bad_rows: bool,
}

/// A rig log as read.
#[derive(Debug)]
pub struct RigLog {
    /// The file.
    pub path: PathBuf,
    /// The rows that were read.
    pub rows: Vec<Measurement>,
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

/// The six angle quantities of a log, in the order cmd ψ, θ, φ, then γ, α, β.
pub const LOG_QUANTITIES: [&str; 6] = ["psi_cmd", "theta_cmd", "phi_cmd", "yaw", "roll", "pitch"];
/// The optional sigma columns.
pub const SIGMA_COLUMNS: [&str; 3] = [
    "yaw_sigma_arcsec",
    "roll_sigma_arcsec",
    "pitch_sigma_arcsec",
];

struct Column {
    index: usize,
    name: String,
    radians: bool,
}

/// The angle columns, the sigma columns if any, and the ignored column names.
type LocatedColumns = (Vec<Column>, Option<Vec<usize>>, Vec<String>);

fn locate(path: &Path, headers: &csv::StringRecord) -> Result<LocatedColumns, IoError> {
    let line = header_line(path);
    let err = |key: &str, message: String| IoError::Value {
        path: path.to_path_buf(),
        line,
        key: key.to_string(),
        message,
    };
    let find = |name: &str| headers.iter().position(|h| h == name);
    let mut used = vec![false; headers.len()];
    let mut cols = Vec::new();
    for q in LOG_QUANTITIES {
        let (deg, rad) = (format!("{q}_deg"), format!("{q}_rad"));
        let col = match (find(&deg), find(&rad)) {
            (Some(i), None) => Column { index: i, name: deg, radians: false },
            (None, Some(i)) => Column { index: i, name: rad, radians: true },
            (Some(_), Some(_)) => return Err(err(&deg, format!("both `{deg}` and `{rad}` are present; give one"))),
            (None, None) => {
                return Err(err(
                    &deg,
                    format!(
                        "missing column (expected `{deg}` or `{rad}`; a log needs psi_cmd, theta_cmd, phi_cmd, yaw, roll, pitch; found {})",
                        headers.iter().collect::<Vec<_>>().join(",")
                    ),
                ))
            }
        };
        used[col.index] = true;
        cols.push(col);
    }
    let sig: Vec<Option<usize>> = SIGMA_COLUMNS.iter().map(|c| find(c)).collect();
    let sigma = if sig.iter().all(Option::is_none) {
        None
    } else if let Some(k) = sig.iter().position(Option::is_none) {
        return Err(err(
            SIGMA_COLUMNS[k],
            "missing column: give all three sigma columns or none".into(),
        ));
    } else {
        let idx: Vec<usize> = sig.into_iter().flatten().collect();
        for &i in &idx {
            used[i] = true;
        }
        Some(idx)
    };
    let ignored = headers
        .iter()
        .zip(&used)
        .filter(|(_, u)| !**u)
        .map(|(h, _)| h.to_string())
        .collect();
    Ok((cols, sigma, ignored))
}

/// Parses a field's bytes as a finite number: the fast path of [`parse_finite`],
/// which gives the message when the bytes are not one.
fn parse_field(bytes: &[u8], pos: &CsvPos<'_>) -> Result<f64, IoError> {
    match fast_float2::parse::<f64, _>(bytes) {
        Ok(v) if v.is_finite() => Ok(v),
        _ => parse_finite(&String::from_utf8_lossy(bytes), pos),
    }
}

fn parse_row(
    path: &Path,
    rec: &csv::ByteRecord,
    line: usize,
    n_fields: usize,
    cols: &[Column],
    sigma: &Option<Vec<usize>>,
) -> Result<Measurement, IoError> {
    if rec.len() != n_fields {
        return Err(IoError::Syntax {
            path: path.to_path_buf(),
            line,
            column: 1,
            message: format!(
                "ragged row: {} fields where the header has {n_fields}",
                rec.len()
            ),
        });
    }
    let mut v = [0.0; 6];
    for (k, c) in cols.iter().enumerate() {
        let x = parse_field(
            &rec[c.index],
            &CsvPos {
                path,
                line,
                column: &c.name,
            },
        )?;
        v[k] = if c.radians { x } else { x.to_radians() };
    }
    let cmd = JointAngles::new(v[0], v[1], v[2]);
    if let Err(e) = cmd.check_domain() {
        let k = match e {
            crate::model::DomainError::OutOfRange { name: "psi", .. } => 0,
            _ => 1,
        };
        return Err(CsvPos {
            path,
            line,
            column: &cols[k].name,
        }
        .error(e));
    }
    let sigma = match sigma {
        None => None,
        Some(idx) => {
            let mut s = [0.0; 3];
            for (k, &i) in idx.iter().enumerate() {
                let pos = CsvPos {
                    path,
                    line,
                    column: SIGMA_COLUMNS[k],
                };
                let x = parse_field(&rec[i], &pos)?;
                if x <= 0.0 {
                    return Err(pos.error(format!("{x} is not a positive standard deviation")));
                }
                s[k] = arcsec_to_rad(x);
            }
            Some(s)
        }
    };
    Ok(Measurement {
        line,
        cmd,
        att: Attitude::new(v[3], v[4], v[5]),
        sigma,
    })
}

/// Adds `offset` to the line an error names.
fn shift_line(e: &mut IoError, offset: usize) {
    if let IoError::Syntax { line, .. } | IoError::Value { line, .. } = e {
        *line += offset;
    }
}

/// Parses one block of whole lines; lines are numbered from 1 within the block.
/// Returns the rows, the errors (stopping at the first unless `keep_going`), and the block's line count.
fn parse_block(
    path: &Path,
    bytes: &[u8],
    n_fields: usize,
    cols: &[Column],
    sigma: &Option<Vec<usize>>,
    keep_going: bool,
) -> (Vec<Measurement>, Vec<IoError>, usize) {
    let newlines = bytes.iter().filter(|&&b| b == b'\n').count();
    if !bytes.contains(&b'"') {
        return parse_block_plain(path, bytes, n_fields, cols, sigma, keep_going, newlines);
    }
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .comment(Some(b'#'))
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let mut out = BlockRows::new(newlines, keep_going);
    let mut rec = csv::ByteRecord::new();
    loop {
        let result = match rdr.read_byte_record(&mut rec) {
            Ok(false) => break,
            Ok(true) => {
                let line = rec.position().map(|p| p.line() as usize).unwrap_or(0);
                parse_row(path, &rec, line, n_fields, cols, sigma)
            }
            Err(e) => Err(csv_error(path, e)),
        };
        if !out.take(result) {
            break;
        }
    }
    out.finish()
}

/// The rows and errors of one block; stops at the first error unless `keep_going`.
struct BlockRows {
    rows: Vec<Measurement>,
    errs: Vec<IoError>,
    newlines: usize,
    keep_going: bool,
}

impl BlockRows {
    fn new(newlines: usize, keep_going: bool) -> Self {
        Self {
            rows: Vec::with_capacity(newlines + 1),
            errs: Vec::new(),
            newlines,
            keep_going,
        }
    }
    /// Records a row's outcome; false when parsing should stop.
    fn take(&mut self, r: Result<Measurement, IoError>) -> bool {
        match r {
            Ok(m) => self.rows.push(m),
            Err(e) => {
                self.errs.push(e);
                return self.keep_going;
            }
        }
        true
    }
    fn finish(self) -> (Vec<Measurement>, Vec<IoError>, usize) {
        (self.rows, self.errs, self.newlines)
    }
}

/// The fast path of [`parse_block`] for blocks without quotes: fields are split on commas.
fn parse_block_plain(
    path: &Path,
    bytes: &[u8],
    n_fields: usize,
    cols: &[Column],
    sigma: &Option<Vec<usize>>,
    keep_going: bool,
    newlines: usize,
) -> (Vec<Measurement>, Vec<IoError>, usize) {
    let mut out = BlockRows::new(newlines, keep_going);
    let mut rec = csv::ByteRecord::new();
    for (i, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line = raw.strip_suffix(b"\r").unwrap_or(raw);
        let first = line.iter().position(|b| !b.is_ascii_whitespace());
        match first {
            None => continue,
            Some(k) if line[k] == b'#' => continue,
            _ => {}
        }
        rec.clear();
        for f in line.split(|&b| b == b',') {
            rec.push_field(f.trim_ascii());
        }
        if !out.take(parse_row(path, &rec, i + 1, n_fields, cols, sigma)) {
            break;
        }
    }
    out.finish()
}

/// Reads a rig log.
///
/// A row that fails (missing field, ragged row, not a number, NaN or inf, an
/// angle outside the model's domain) is an error naming the file, the line and
/// the column, unless `opts.skip_bad_rows`, when it is skipped and recorded.
/// An empty file, or a header with no rows, is an error.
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
    use std::io::{BufRead, Read};
    let rerr = |source| IoError::Read {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(rerr)?;
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    let mut reader = std::io::BufReader::with_capacity(1 << 20, file);

    // The header: the first line that is not a comment or blank.
    let mut line_no = 0usize;
    let mut text = String::new();
    let header_text = loop {
        text.clear();
        if reader.read_line(&mut text).map_err(rerr)? == 0 {
            break None;
        }
        line_no += 1;
        let t = text.trim();
        if !t.is_empty() && !t.starts_with('#') {
            break Some(t.to_string());
        }
    };
    let Some(header_text) = header_text else {
        return Err(IoError::Syntax {
            path: path.to_path_buf(),
            line: line_no.max(1),
            column: 1,
            message: "the file is empty (expected a header row and measurements)".into(),
        });
    };
    let headers = csv::ReaderBuilder::new()
        .has_headers(false)
        .trim(csv::Trim::All)
        .from_reader(header_text.as_bytes())
        .records()
        .next()
        .transpose()
        .map_err(|e| csv_error(path, e))?
        .unwrap_or_default();
    let (cols, sigma, ignored_columns) = locate(path, &headers)?;
    let n_fields = headers.len();

    // The rows, in batches of blocks parsed in parallel; each block ends at a line end.
    const BLOCK: usize = 1 << 20;
    const BATCH: usize = 16;
    let mut rows: Vec<Measurement> = Vec::new();
    let mut skipped = Vec::new();
    let mut carry: Vec<u8> = Vec::new();
    let mut eof = false;
    let mut first_line = line_no + 1;
    while !eof {
        let mut blocks: Vec<Vec<u8>> = Vec::with_capacity(BATCH);
        while blocks.len() < BATCH && !eof {
            let mut buf = std::mem::take(&mut carry);
            let start = buf.len();
            buf.resize(start + BLOCK, 0);
            let mut got = start;
            while got < buf.len() {
                let n = reader.read(&mut buf[got..]).map_err(rerr)?;
                if n == 0 {
                    eof = true;
                    break;
                }
                got += n;
            }
            buf.truncate(got);
            if !eof {
                match buf.iter().rposition(|&b| b == b'\n') {
                    Some(k) => {
                        carry = buf[k + 1..].to_vec();
                        buf.truncate(k + 1);
                    }
                    None => {
                        carry = buf;
                        continue;
                    }
                }
            }
            if !buf.is_empty() {
                blocks.push(buf);
            }
        }
        let parsed: Vec<(Vec<Measurement>, Vec<IoError>, usize)> = blocks
            .par_iter()
            .map(|b| parse_block(path, b, n_fields, &cols, &sigma, opts.skip_bad_rows))
            .collect();
        if rows.is_empty() {
            if let Some((r, _, _)) = parsed.first() {
                let bytes = blocks[0].len().max(1) as f64;
                let est = (size as f64 / bytes * r.len() as f64 * 1.02) as usize;
                rows.reserve(est.min(size as usize / 8 + 16));
            }
        }
        for (mut r, errs, newlines) in parsed {
            let offset = first_line - 1;
            for mut e in errs {
                shift_line(&mut e, offset);
                if !opts.skip_bad_rows {
                    return Err(e);
                }
                skipped.push(e);
            }
            for m in r.iter_mut() {
                m.line += offset;
            }
            rows.append(&mut r);
            first_line += newlines;
        }
    }
    if rows.is_empty() {
        let why = if skipped.is_empty() {
            "the log has a header but no rows".to_string()
        } else {
            format!(
                "no usable rows: all {} rows were bad; the first: {}",
                skipped.len(),
                skipped[0]
            )
        };
        return Err(IoError::Syntax {
            path: path.to_path_buf(),
            line: header_line(path),
            column: 1,
            message: why,
        });
    }
    let mut warnings = Vec::new();
    let deg_cols: Vec<usize> = (0..6).filter(|&k| !cols[k].radians).collect();
    if !deg_cols.is_empty() {
        let max_deg = rows
            .par_iter()
            .map(|m| {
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
            })
            .reduce(|| 0.0, f64::max);
        if max_deg > 0.0 && max_deg <= 0.2 {
            let names: Vec<&str> = deg_cols.iter().map(|&k| cols[k].name.as_str()).collect();
            warnings.push(format!(
                "{}: every value in the degree columns ({}) is at most {max_deg:.4} in magnitude: they look like radians; if so, name the columns `_rad`",
                path.display(),
                names.join(", ")
            ));
        }
    }
    Ok(RigLog {
        path: path.to_path_buf(),
        rows,
        ignored_columns,
        skipped,
        warnings,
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
    super::write_atomic(path, s.as_bytes())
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

    #[test]
    fn fast_parse_rejects_what_std_rejects() {
        for bad in ["", "abc", "1.2.3", "nan", "inf", "-inf", "1e999", "0x10"] {
            assert!(parse_field(bad.as_bytes(), &pos()).is_err(), "{bad}");
        }
    }
}
