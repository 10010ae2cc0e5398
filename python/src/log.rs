//! `Log`: a rig log's rows, read from a CSV file by the library's reader or built
//! from NumPy arrays (in degrees, sigmas in arc-seconds) with the reader's checks
//! (`dockcal::io::log::log_from_columns`).

use crate::errors::{bad, input};
use dockcal::io::log::{log_from_columns, read_log_rows, LogColumns, LogOptions, SIGMA_COLUMNS};
use dockcal::model::rad_to_arcsec;
use dockcal::rig::LogRows;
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

type Sig<'py> = Option<PyReadonlyArray1<'py, f64>>;

#[pymethods]
impl Log {
    /// A log from arrays: commanded joints and measured attitudes in degrees (radians
    /// for the columns `radians` marks), the optional sigmas in arc-seconds (all three
    /// or none). Contiguous float64 arrays are read in place (no copy); the rows and the
    /// columns' units are checked as the CSV reader checks them (`force_units`: accept
    /// degree columns that look like radians, with a warning).
    #[staticmethod]
    #[pyo3(signature = (psi_deg, theta_deg, phi_deg, yaw_deg, roll_deg, pitch_deg,
        yaw_sigma_arcsec=None, roll_sigma_arcsec=None, pitch_sigma_arcsec=None,
        radians=[false; 6], force_units=false))]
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
        radians: [bool; 6],
        force_units: bool,
    ) -> PyResult<Log> {
        let arrays = [
            &psi_deg, &theta_deg, &phi_deg, &yaw_deg, &roll_deg, &pitch_deg,
        ];
        let mut angles: [&[f64]; 6] = [&[]; 6];
        for (k, a) in arrays.iter().enumerate() {
            angles[k] = column(COLUMNS[k], a)?;
        }
        let sigmas = match (&yaw_sigma_arcsec, &roll_sigma_arcsec, &pitch_sigma_arcsec) {
            (None, None, None) => None,
            (Some(a), Some(b), Some(c)) => Some([
                column(SIGMA_COLUMNS[0], a)?,
                column(SIGMA_COLUMNS[1], b)?,
                column(SIGMA_COLUMNS[2], c)?,
            ]),
            _ => {
                return Err(bad(
                    "give all three sigma columns (yaw, roll, pitch) or none",
                ))
            }
        };
        let c = LogColumns {
            angles,
            radians,
            sigmas,
        };
        let (rows, warnings) = py
            .detach(|| log_from_columns(&c, force_units))
            .map_err(input)?;
        Ok(Log {
            rows,
            path: None,
            warnings,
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
            for (name, c) in SIGMA_COLUMNS.iter().zip(sig) {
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
