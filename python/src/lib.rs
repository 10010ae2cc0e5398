//! `dockcal._native`: the Python bindings of the dockcal library (issue 24).
//!
//! Every function here calls the library (the pipeline, `io`, the stages) the
//! binary calls, never the binary; the Python package `dockcal` (python/dockcal/)
//! wraps these in pandas DataFrames. Radians inside; degrees, arc-seconds and ppm
//! at this edge, named in every argument and key. The work runs with the GIL
//! released (`Python::detach`).

// The library's `PipelineError` is large (it carries an undetermined calibration's report);
// the closures run under `detach` return it as the library does.
#![allow(clippy::result_large_err)]

use pyo3::prelude::*;

mod cal;
mod errors;
mod history;
mod log;
mod stages;
mod table;

/// Three arrays (ψ, θ, φ in degrees).
pub type Arrays3<'py> = (
    Bound<'py, numpy::PyArray1<f64>>,
    Bound<'py, numpy::PyArray1<f64>>,
    Bound<'py, numpy::PyArray1<f64>>,
);

pub use errors::{CompensationError, DockcalError, InputError, Unidentifiable};

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("DockcalError", py.get_type::<DockcalError>())?;
    m.add("InputError", py.get_type::<InputError>())?;
    m.add("Unidentifiable", py.get_type::<Unidentifiable>())?;
    m.add("CompensationError", py.get_type::<CompensationError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<log::Log>()?;
    m.add_class::<cal::Calibration>()?;
    m.add_class::<table::Table>()?;
    m.add_class::<history::History>()?;
    m.add_function(wrap_pyfunction!(log::read_log, m)?)?;
    m.add_function(wrap_pyfunction!(cal::calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(table::compensate, m)?)?;
    m.add_function(wrap_pyfunction!(table::verify, m)?)?;
    m.add_function(wrap_pyfunction!(stages::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(stages::plan, m)?)?;
    m.add_function(wrap_pyfunction!(stages::run, m)?)?;
    Ok(())
}
