//! One row of the log as a [`Measurement`], and one block of rows: the angles in their
//! units and within their ranges, the sigmas within theirs.

use super::columns::{Column, Layout, SIGMA_COLUMNS};
use super::number::parse_field;
use super::{MAX_ANGLE_DEG, MAX_ROLL_DEG, SIGMA_RANGE_ARCSEC};
use crate::io::records::{self, Splitter};
use crate::io::{ragged_row, CsvPos, IoError};
use crate::model::{arcsec_to_rad, Attitude, JointAngles};
use crate::rig::{LogRows, Measurement};
use std::path::Path;

/// The commanded joints and the measured attitude of a row, in radians.
pub(super) fn parse_angles(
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
    check_angles(&v, |k| {
        crate::io::echo(&String::from_utf8_lossy(rec[cols[k].index]))
    })
    .map_err(|(k, message)| {
        CsvPos {
            path,
            line,
            column: &cols[k].name,
        }
        .error(message)
    })
}

/// Checks a row's six angles (rad, in the order of [`super::LOG_QUANTITIES`]): the
/// measured yaw, pitch and commanded φ within ±[`MAX_ANGLE_DEG`], the roll within
/// ±[`MAX_ROLL_DEG`], the commands in the model's domain. The error: the column's
/// index and what is wrong, with `shown(k)` the value as given.
pub(super) fn check_angles(
    v: &[f64; 6],
    shown: impl Fn(usize) -> String,
) -> Result<(JointAngles, Attitude), (usize, String)> {
    for (k, limit) in [
        (2, MAX_ANGLE_DEG),
        (3, MAX_ANGLE_DEG),
        (4, MAX_ROLL_DEG),
        (5, MAX_ANGLE_DEG),
    ] {
        if v[k].to_degrees().abs() > limit {
            let f = shown(k);
            return Err((
                k,
                format!("`{f}` is out of range (allowed |value| <= {limit} deg)"),
            ));
        }
    }
    let cmd = JointAngles::new(v[0], v[1], v[2]);
    if let Err(e) = cmd.check_domain() {
        let k = match e {
            crate::model::DomainError::OutOfRange { name: "psi", .. } => 0,
            _ => 1,
        };
        return Err((k, e.to_string()));
    }
    Ok((cmd, Attitude::new(v[3], v[4], v[5])))
}

/// Checks a standard deviation (arcsec) against [`SIGMA_RANGE_ARCSEC`]; the error says
/// what is wrong with `shown`, the value as given.
pub(super) fn check_sigma(x: f64, shown: impl Fn() -> String) -> Result<f64, String> {
    let (lo, hi) = SIGMA_RANGE_ARCSEC;
    if !(lo..=hi).contains(&x) {
        let f = shown();
        return Err(format!(
            "`{f}` is not a usable standard deviation (allowed [{lo:e}, {hi:e}] arcsec)"
        ));
    }
    Ok(arcsec_to_rad(x))
}

/// A row's three standard deviations in radians, from arcsec; each must be positive.
pub(super) fn parse_sigma(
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
        s[k] = check_sigma(x, || crate::io::echo(&String::from_utf8_lossy(rec[i])))
            .map_err(|m| pos.error(m))?;
    }
    Ok(s)
}

/// One row of the log as a measurement, or why not.
pub(super) fn parse_row(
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
pub(super) fn shift_line(e: &mut IoError, offset: usize) {
    if let IoError::Syntax { line, .. } | IoError::Value { line, .. } = e {
        *line += offset;
    }
}

/// The rows and errors of one block.
#[derive(Debug)]
pub(super) struct BlockRows {
    pub(super) rows: LogRows,
    pub(super) errs: Vec<IoError>,
}

/// Parses one block of whole records with `splitter` into `rows` (empty; its
/// memory is reused), its lines numbered from `offset + 1`; stops at the first
/// error unless `keep_going`.
pub(super) fn parse_block(
    path: &Path,
    bytes: &[u8],
    offset: usize,
    layout: &Layout,
    keep_going: bool,
    splitter: Splitter,
    mut rows: LogRows,
) -> BlockRows {
    debug_assert!(rows.is_empty());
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
