//! `History`: the rig's record (`dockcal history`, the library's `dockcal::record`):
//! its records listed and shown, the drift test between two of them, deployments.
//! Each method opens the database, answers with the typed result's JSON (the text
//! `dockcal --json history …` prints, parsed by the Python wrapper) and closes it.

use crate::errors::chain;
use crate::errors::{DockcalError, InputError};
use dockcal::record::{compare_runs, open_existing, same_measurement, RecordError, Store};
use pyo3::prelude::*;
use pyo3::PyErr;
use serde::Serialize;
use std::path::PathBuf;

/// A record error with the CLI's message: bad input (exit 2 there) or a failure.
fn record_error(e: RecordError) -> PyErr {
    if e.is_bad_input() {
        InputError::new_err(chain(&e))
    } else {
        DockcalError::new_err(chain(&e))
    }
}

/// A typed result's JSON text.
fn json(v: &impl Serialize) -> PyResult<String> {
    serde_json::to_string(v).map_err(|e| DockcalError::new_err(e.to_string()))
}

/// A rig's record database (SQLite), which must exist (`dockcal run` makes it).
#[pyclass(module = "dockcal._native", frozen)]
pub struct History {
    path: PathBuf,
}

impl History {
    /// Runs `f` on the open database with the GIL released; its result as JSON.
    fn with<T: Serialize + Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut Store) -> Result<T, RecordError> + Send,
    ) -> PyResult<String> {
        let v = py
            .detach(|| open_existing(&self.path).and_then(|mut s| f(&mut s)))
            .map_err(record_error)?;
        json(&v)
    }
}

#[pymethods]
impl History {
    /// Opens the database at `path` (an error when there is none, or it is not a
    /// dockcal record).
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<History> {
        let h = History { path };
        h.with(py, |_| Ok(()))?;
        Ok(h)
    }

    /// The database's path.
    #[getter]
    fn path(&self) -> String {
        self.path.display().to_string()
    }

    /// `history list`: every record's summary, oldest first (one rig's when given).
    #[pyo3(signature = (rig=None))]
    fn list_json(&self, py: Python<'_>, rig: Option<String>) -> PyResult<String> {
        self.with(py, |s| s.list(rig.as_deref()))
    }

    /// `history show RUN`: one record in full (a unique prefix of the run id is enough).
    fn show_json(&self, py: Python<'_>, run: String) -> PyResult<String> {
        self.with(py, |s| s.get(&run))
    }

    /// `history compare A B`: the drift test of B against A.
    fn compare_json(&self, py: Python<'_>, a: String, b: String) -> PyResult<String> {
        self.with(py, |s| {
            let (ra, rb, d) = compare_runs(s, &a, &b)?;
            // As `dockcal history compare` says: one measurement cannot test drift.
            match same_measurement(&ra, &rb) {
                Some(why) => Err(RecordError::NotFound {
                    path: s.path().to_path_buf(),
                    what: format!("{why}: {}", dockcal::record::NO_DRIFT_TEST),
                }),
                None => Ok(d),
            }
        })
    }

    /// `history deploy RUN`: marks the table of RUN as the one now on the controller.
    #[pyo3(signature = (run, operator=None))]
    fn deploy_json(
        &self,
        py: Python<'_>,
        run: String,
        operator: Option<String>,
    ) -> PyResult<String> {
        let now = dockcal::io::output::utc_iso(std::time::SystemTime::now());
        self.with(py, |s| s.deploy(&run, operator.as_deref(), &now))
    }

    /// The rig's deployment now (`null` when none).
    fn deployed_json(&self, py: Python<'_>, rig: String) -> PyResult<String> {
        self.with(py, |s| s.deployed(&rig))
    }

    fn __repr__(&self) -> String {
        format!("History({})", self.path.display())
    }
}
