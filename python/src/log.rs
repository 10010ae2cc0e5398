//! `Log`: a rig log's rows, read from a CSV file by the library's reader or built
//! from NumPy arrays (in degrees, sigmas in arc-seconds) with the reader's checks.

use crate::errors::{bad, input};
use dockcal::io::log::{
    read_log_rows, LogOptions, MAX_ANGLE_DEG, MAX_ROLL_DEG, SIGMA_RANGE_ARCSEC,
};
use dockcal::model::{arcsec_to_rad, rad_to_arcsec, Attitude, JointAngles};
use dockcal::rig::{LogRows, Measurement};
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// The columns of a log, in the order of `from_arrays`' arguments.
pub const COLUMNS: [&str; 6] = [
    "psi_cmd_deg",
    "theta_cmd_deg",
    "phi_cmd_deg",
    "yaw_deg",
    "roll_deg",
    "pitch_deg",
];

/// The sigma columns (arcsec).
pub const SIGMAS: [&str; 3] = [
    "yaw_sigma_arcsec",
    "roll_sigma_arcsec",
    "pitch_sigma_arcsec",
];

/// A rig log: commanded joints and measured attitudes (and optional sigmas) per row.
#[pyclass(module = "dockcal._native", frozen)]
pub struct Log {
    pub rows: LogRows,
    /// The file read (`None` for arrays).
    pub path: Option<PathBuf>,
    pub warnings: Vec<String>,
    pub skipped: Vec<String>,
    pub ignored_columns: Vec<String>,
}

/// A column, borrowed from NumPy without a copy (contiguous float64 only).
fn column<'a>(name: &str, a: &'a PyReadonlyArray1<'_, f64>) -> PyResult<&'a [f64]> {
    a.as_slice()
        .map_err(|_| bad(format!("{name}: expected a contiguous float64 array")))
}

/// Row `i`'s value of column `name` is out of its range, or not finite.
fn row_error(name: &str, i: usize, v: f64, why: &str) -> PyErr {
    bad(format!("{name}[{i}]: `{v}` {why}"))
}

/// Checks one row as the CSV reader does (finite, in range, in the model's domain).
fn check_row(v: &[f64; 6], i: usize) -> PyResult<(JointAngles, Attitude)> {
    for (k, &x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(row_error(COLUMNS[k], i, x, "is not finite"));
        }
    }
    for (k, limit) in [
        (2, MAX_ANGLE_DEG),
        (3, MAX_ANGLE_DEG),
        (4, MAX_ROLL_DEG),
        (5, MAX_ANGLE_DEG),
    ] {
        if v[k].abs() > limit {
            let why = format!("is out of range (allowed |value| <= {limit} deg)");
            return Err(row_error(COLUMNS[k], i, v[k], &why));
        }
    }
    let r = v.map(f64::to_radians);
    let cmd = JointAngles::new(r[0], r[1], r[2]);
    if let Err(e) = cmd.check_domain() {
        let k = usize::from(!matches!(
            e,
            dockcal::model::DomainError::OutOfRange { name: "psi", .. }
        ));
        return Err(bad(format!("{}[{i}]: {e}", COLUMNS[k])));
    }
    Ok((cmd, Attitude::new(r[3], r[4], r[5])))
}

/// A row's sigmas (arcsec in, rad out), each within the reader's range.
fn check_sigma(s: [f64; 3], i: usize) -> PyResult<[f64; 3]> {
    let (lo, hi) = SIGMA_RANGE_ARCSEC;
    for (k, &x) in s.iter().enumerate() {
        if !(lo..=hi).contains(&x) {
            let why =
                format!("is not a usable standard deviation (allowed [{lo:e}, {hi:e}] arcsec)");
            return Err(row_error(SIGMAS[k], i, x, &why));
        }
    }
    Ok(s.map(arcsec_to_rad))
}

/// The rows of the columns (deg; sigmas arcsec), checked; row `i` gets line `i + 1`.
fn rows_of(cols: [&[f64]; 6], sig: Option<[&[f64]; 3]>) -> PyResult<LogRows> {
    let n = cols[0].len();
    for (k, c) in cols.iter().enumerate() {
        if c.len() != n {
            return Err(bad(format!(
                "{}: {} values, expected {n} (as psi_deg)",
                COLUMNS[k],
                c.len()
            )));
        }
    }
    for (k, c) in sig.iter().flatten().enumerate() {
        if c.len() != n {
            return Err(bad(format!(
                "{}: {} values, expected {n} (as psi_deg)",
                SIGMAS[k],
                c.len()
            )));
        }
    }
    if n == 0 {
        return Err(bad("the log has no rows"));
    }
    let mut rows = LogRows::new();
    for i in 0..n {
        let (cmd, att) = check_row(&cols.map(|c| c[i]), i)?;
        let sigma = match sig {
            Some(s) => Some(check_sigma(s.map(|c| c[i]), i)?),
            None => None,
        };
        rows.push(Measurement {
            line: i + 1,
            cmd,
            att,
            sigma,
        });
    }
    Ok(rows)
}

type Sig<'py> = Option<PyReadonlyArray1<'py, f64>>;

#[pymethods]
impl Log {
    /// A log from arrays: commanded joints and measured attitudes in degrees, the
    /// optional sigmas in arc-seconds (all three or none). Contiguous float64 arrays
    /// are read in place (no copy); the rows are checked as the CSV reader checks them.
    #[staticmethod]
    #[pyo3(signature = (psi_deg, theta_deg, phi_deg, yaw_deg, roll_deg, pitch_deg,
        yaw_sigma_arcsec=None, roll_sigma_arcsec=None, pitch_sigma_arcsec=None))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays<'py>(
        py: Python<'py>,
        psi_deg: PyReadonlyArray1<'py, f64>,
        theta_deg: PyReadonlyArray1<'py, f64>,
        phi_deg: PyReadonlyArray1<'py, f64>,
        yaw_deg: PyReadonlyArray1<'py, f64>,
        roll_deg: PyReadonlyArray1<'py, f64>,
        pitch_deg: PyReadonlyArray1<'py, f64>,
        yaw_sigma_arcsec: Sig<'py>,
        roll_sigma_arcsec: Sig<'py>,
        pitch_sigma_arcsec: Sig<'py>,
    ) -> PyResult<Log> {
        let arrays = [
            &psi_deg, &theta_deg, &phi_deg, &yaw_deg, &roll_deg, &pitch_deg,
        ];
        let mut cols: [&[f64]; 6] = [&[]; 6];
        for (k, a) in arrays.iter().enumerate() {
            cols[k] = column(COLUMNS[k], a)?;
        }
        let sig = match (&yaw_sigma_arcsec, &roll_sigma_arcsec, &pitch_sigma_arcsec) {
            (None, None, None) => None,
            (Some(a), Some(b), Some(c)) => Some([
                column(SIGMAS[0], a)?,
                column(SIGMAS[1], b)?,
                column(SIGMAS[2], c)?,
            ]),
            _ => {
                return Err(bad(
                    "give all three sigma columns (yaw, roll, pitch) or none",
                ))
            }
        };
        let rows = py.detach(|| rows_of(cols, sig))?;
        Ok(Log {
            rows,
            path: None,
            warnings: Vec::new(),
            skipped: Vec::new(),
            ignored_columns: Vec::new(),
        })
    }

    /// The number of rows.
    fn __len__(&self) -> usize {
        self.rows.len()
    }

    /// The file the log was read from (`None` for arrays).
    #[getter]
    fn path(&self) -> Option<String> {
        self.path.as_ref().map(|p| p.display().to_string())
    }

    /// The reader's warnings (values that look like radians under `force_units`).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.warnings.clone()
    }

    /// The rows skipped under `skip_bad_rows`, each with the reader's message.
    #[getter]
    fn skipped(&self) -> Vec<String> {
        self.skipped.clone()
    }

    /// Columns present in the file but not used.
    #[getter]
    fn ignored_columns(&self) -> Vec<String> {
        self.ignored_columns.clone()
    }

    /// The columns as NumPy arrays (degrees; sigmas in arc-seconds when the log has
    /// them; `line`: the row's line in the file, or its number from 1 for arrays).
    fn to_arrays<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let n = self.rows.len();
        let has_sigma = self.rows.has_sigmas();
        let (mut cols, mut sig, mut line) = (
            (0..6).map(|_| Vec::with_capacity(n)).collect::<Vec<_>>(),
            vec![Vec::new(); 3],
            Vec::with_capacity(n),
        );
        for m in self.rows.iter() {
            let v = m.cmd.to_deg().into_iter().chain(m.att.to_deg());
            cols.iter_mut().zip(v).for_each(|(c, x)| c.push(x));
            line.push(m.line as u64);
            if let (true, Some(s)) = (has_sigma, m.sigma) {
                sig.iter_mut()
                    .zip(s)
                    .for_each(|(c, x)| c.push(rad_to_arcsec(x)));
            }
        }
        let d = PyDict::new(py);
        d.set_item("line", PyArray1::from_vec(py, line))?;
        for (name, c) in COLUMNS.iter().zip(cols) {
            d.set_item(name, PyArray1::from_vec(py, c))?;
        }
        if has_sigma {
            for (name, c) in SIGMAS.iter().zip(sig) {
                d.set_item(name, PyArray1::from_vec(py, c))?;
            }
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Log({} rows{}{})",
            self.rows.len(),
            if self.rows.has_sigmas() {
                ", with sigmas"
            } else {
                ""
            },
            self.path
                .as_ref()
                .map(|p| format!(", from {}", p.display()))
                .unwrap_or_default()
        )
    }
}

/// Reads a rig log (CSV) with the library's reader, as `dockcal calibrate` does.
#[pyfunction]
#[pyo3(signature = (path, skip_bad_rows=false, force_units=false))]
pub fn read_log(
    py: Python<'_>,
    path: PathBuf,
    skip_bad_rows: bool,
    force_units: bool,
) -> PyResult<Log> {
    let opts = LogOptions {
        skip_bad_rows,
        force_units,
        memory_limit: None,
    };
    let log = py.detach(|| read_log_rows(&path, opts)).map_err(input)?;
    Ok(Log {
        rows: log.rows,
        path: Some(log.path),
        warnings: log.warnings,
        skipped: log.skipped.iter().map(ToString::to_string).collect(),
        ignored_columns: log.ignored_columns,
    })
}
