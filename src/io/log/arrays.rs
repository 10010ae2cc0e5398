//! A log given as columns of numbers (the Python bindings' NumPy arrays) rather than a
//! file: each row checked as the CSV reader checks it (finite, in range, in the model's
//! domain, usable sigmas) and the columns' units as it checks them (`_deg` columns that
//! hold radians), the error naming the column and the row.

use super::columns::{Column, LOG_QUANTITIES, SIGMA_COLUMNS};
use super::row::{check_angles, check_sigma};
use super::units::radian_check;
use crate::io::IoError;
use crate::rig::{LogRows, Measurement};

/// A log's columns: the six angles in the order of [`LOG_QUANTITIES`], each in degrees
/// or radians, and the optional sigmas (arcsec), all of one length.
#[derive(Debug, Clone, Copy)]
pub struct LogColumns<'a> {
    /// ψ, θ, φ commanded, then yaw, roll, pitch measured.
    pub angles: [&'a [f64]; 6],
    /// Whether each angle column holds radians (named `_rad`) rather than degrees (`_deg`).
    pub radians: [bool; 6],
    /// The yaw, roll and pitch sigmas (arcsec), all three or none.
    pub sigmas: Option<[&'a [f64]; 3]>,
}

impl LogColumns<'_> {
    /// The name of angle column `k` (`psi_cmd_deg`, `yaw_rad`, …).
    fn name(&self, k: usize) -> String {
        let unit = if self.radians[k] { "rad" } else { "deg" };
        format!("{}_{unit}", LOG_QUANTITIES[k])
    }
}

/// An error about a value of `column` in `row`.
fn at(column: String, row: usize, message: String) -> IoError {
    IoError::Column {
        column,
        row: Some(row),
        message,
    }
}

/// The columns' length, or the first whose length differs.
fn rows_in(c: &LogColumns<'_>) -> Result<usize, IoError> {
    let n = c.angles[0].len();
    let lens = (0..6).map(|k| (c.name(k), c.angles[k].len()));
    let sig = c
        .sigmas
        .iter()
        .flat_map(|s| (0..3).map(|k| (SIGMA_COLUMNS[k].to_string(), s[k].len())));
    for (column, len) in lens.chain(sig) {
        if len != n {
            return Err(IoError::Column {
                message: format!("{len} values, expected {n} (as {})", c.name(0)),
                column,
                row: None,
            });
        }
    }
    if n == 0 {
        return Err(IoError::Column {
            column: c.name(0),
            row: None,
            message: "the log has no rows (expected measurements)".into(),
        });
    }
    Ok(n)
}

/// One row as a measurement (its `line`: the row's number from 1), checked.
fn row(c: &LogColumns<'_>, i: usize) -> Result<Measurement, IoError> {
    let given: [f64; 6] = std::array::from_fn(|k| c.angles[k][i]);
    if let Some(k) = (0..6).find(|&k| !given[k].is_finite()) {
        let m = format!("`{}` is not a finite number", given[k]);
        return Err(at(c.name(k), i, m));
    }
    let v = std::array::from_fn(|k| {
        if c.radians[k] {
            given[k]
        } else {
            given[k].to_radians()
        }
    });
    let (cmd, att) =
        check_angles(&v, |k| given[k].to_string()).map_err(|(k, m)| at(c.name(k), i, m))?;
    let sigma = match c.sigmas {
        None => None,
        Some(s) => {
            let mut out = [0.0; 3];
            for k in 0..3 {
                let x = s[k][i];
                out[k] = check_sigma(x, || x.to_string())
                    .map_err(|m| at(SIGMA_COLUMNS[k].to_string(), i, m))?;
            }
            Some(out)
        }
    };
    Ok(Measurement {
        line: i + 1,
        cmd,
        att,
        sigma,
    })
}

/// The rows of a log given as columns, checked as [`super::read_log_rows`] checks a
/// file's: the first bad value is an error naming its column and row (from 0); `_deg`
/// columns that look like radians are an error unless `force_units` (then a warning,
/// returned with the rows). Each row's `line` is its number from 1.
///
/// ```
/// use dockcal::io::log::{log_from_columns, LogColumns};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// let (psi, theta, phi) = ([10.0, 20.0], [5.0, -5.0], [0.0, 30.0]);
/// let att: Vec<[f64; 3]> = (0..2).map(|i| {
///     let cmd = JointAngles::from_deg(psi[i], theta[i], phi[i]);
///     ModelKind::Exact.attitude(&RigParams::ideal(), &cmd).to_deg()
/// }).collect();
/// let [yaw, roll, pitch]: [Vec<f64>; 3] = std::array::from_fn(|k| att.iter().map(|a| a[k]).collect());
/// let mut c = LogColumns { angles: [&psi, &theta, &phi, &yaw, &roll, &pitch], radians: [false; 6], sigmas: None };
/// let (rows, warnings) = log_from_columns(&c, false).unwrap();
/// assert!(rows.len() == 2 && warnings.is_empty());
/// let bad = [0.0, 95.0];
/// c.angles[4] = &bad;
/// let e = log_from_columns(&c, false).unwrap_err().to_string();
/// assert!(e.starts_with("column roll_deg, row 1: `95` is out of range"), "{e}");
/// ```
pub fn log_from_columns(
    c: &LogColumns<'_>,
    force_units: bool,
) -> Result<(LogRows, Vec<String>), IoError> {
    let n = rows_in(c)?;
    let mut rows = LogRows::new();
    for i in 0..n {
        rows.push(row(c, i)?);
    }
    let cols: Vec<Column> = (0..6)
        .map(|k| Column {
            index: k,
            name: c.name(k),
            radians: c.radians[k],
        })
        .collect();
    let mut warnings = Vec::new();
    if let Some(r) = radian_check(&cols, &rows) {
        let e = IoError::Column {
            column: r.key,
            row: None,
            message: r.message,
        };
        if !force_units {
            return Err(e);
        }
        warnings.push(format!("{e} (accepted: force_units)"));
    }
    Ok((rows, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::log::{read_log_reader, read_log_rows, LogOptions};

    /// The sample log from its columns: the rows the CSV reader reads from the file (to
    /// rounding of the degree/radian round trip), and a bad value named as the reader
    /// names it (the message after the position).
    #[test]
    fn columns_read_as_the_file_reads() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sample-rig-log.csv");
        let file = read_log_rows(&path, LogOptions::default()).unwrap();
        let mut cols: [Vec<f64>; 6] = Default::default();
        for i in 0..file.rows.len() {
            let m = file.rows.get(i);
            for (k, v) in m.cmd.to_deg().into_iter().chain(m.att.to_deg()).enumerate() {
                cols[k].push(v);
            }
        }
        let c = LogColumns {
            angles: std::array::from_fn(|k| &cols[k][..]),
            radians: [false; 6],
            sigmas: None,
        };
        let (rows, warnings) = log_from_columns(&c, false).unwrap();
        assert!(warnings.is_empty() && rows.len() == file.rows.len());
        for i in 0..rows.len() {
            let (a, b) = (rows.get(i), file.rows.get(i));
            assert_eq!(a.line, i + 1);
            let d = a.att.minus(&b.att);
            assert!(d.iter().all(|x| x.abs() < 1e-15), "row {i}");
            assert!(
                (a.cmd.psi - b.cmd.psi).abs() < 1e-15 && (a.cmd.theta - b.cmd.theta).abs() < 1e-15
            );
        }
        let mut bad = cols[4].clone();
        bad[9] = -91.5;
        let c = LogColumns {
            angles: std::array::from_fn(|k| if k == 4 { &bad[..] } else { &cols[k][..] }),
            ..c
        };
        let e = log_from_columns(&c, false).unwrap_err().to_string();
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let row = file.rows.get(9).line - 1;
        let mut f: Vec<String> = lines[row].split(',').map(str::to_string).collect();
        f[4] = "-91.5".into();
        lines[row] = f.join(",");
        let e2 = read_log_reader(&path, lines.join("\n").as_bytes(), LogOptions::default())
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            format!(
                "column roll_deg, row 9: {}",
                e2.split("`: ").nth(1).unwrap()
            )
        );
    }
}
