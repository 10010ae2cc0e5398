//! The exceptions, and the library's errors mapped to them with the CLI's message
//! (the error and its causes joined by ": ", as the binary prints them).

use dockcal::calibrate::CalibrationError;
use dockcal::compensate::CompensateError;
use dockcal::pipeline::PipelineError;
use pyo3::exceptions::PyException;
use pyo3::PyErr;

pyo3::create_exception!(
    _native,
    DockcalError,
    PyException,
    "Any dockcal error; the message is the CLI's."
);
pyo3::create_exception!(
    _native,
    InputError,
    DockcalError,
    "Bad input: a file, a column, an argument or a setting (the CLI's exit code 2)."
);
pyo3::create_exception!(
    _native,
    Unidentifiable,
    DockcalError,
    "The log cannot determine the parameters (the CLI's exit code 3); `.report` holds the calibration."
);
pyo3::create_exception!(
    _native,
    CompensationError,
    DockcalError,
    "The compensation, its baseline or its verification failed."
);

/// The error and its causes, as the binary prints them (`{:#}` of anyhow).
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut parts = vec![e.to_string()];
    let mut s = e.source();
    while let Some(x) = s {
        let t = x.to_string();
        if !parts.last().is_some_and(|p| p.ends_with(&t)) {
            parts.push(t);
        }
        s = x.source();
    }
    parts.join(": ")
}

/// An [`InputError`] with `e`'s message.
pub fn input(e: impl std::error::Error) -> PyErr {
    InputError::new_err(chain(&e))
}

/// An [`InputError`] with a message.
pub fn bad(message: impl Into<String>) -> PyErr {
    InputError::new_err(message.into())
}

/// A calibration error: bad input (settings, too few rows, mixed sigmas) or a failure.
pub fn calibration(e: CalibrationError, context: &str) -> PyErr {
    let m = format!("{context}{}", chain(&e));
    match e {
        CalibrationError::OutOfMemory { .. } | CalibrationError::Solver { .. } => {
            DockcalError::new_err(m)
        }
        _ => InputError::new_err(m),
    }
}

/// A compensation error: bad settings are input errors, the rest compensation errors.
pub fn compensation(e: CompensateError, context: &str) -> PyErr {
    let m = format!("{context}{}", chain(&e));
    match e {
        CompensateError::Setting(_) => InputError::new_err(m),
        _ => CompensationError::new_err(m),
    }
}

/// A pipeline error, `context` (such as "calibrating LOG: ") before its message.
pub fn pipeline(e: PipelineError, context: &str) -> PyErr {
    match e {
        PipelineError::Calibrate(c) => calibration(c, context),
        PipelineError::Compensate(c) => compensation(c, context),
        PipelineError::Undetermined(rep) => Unidentifiable::new_err(undetermined(&rep)),
        e @ PipelineError::TermCovariance { .. } => InputError::new_err(chain(&e)),
    }
}

/// The message of an undetermined calibration: which directions the log leaves free.
pub fn undetermined(rep: &dockcal::calibrate::CalibrationReport) -> String {
    let log = rep.source_log.as_deref().unwrap_or("the log");
    format!(
        "{log}: the log cannot determine the parameters (undetermined: {}); no calibration written",
        rep.identifiability.undetermined.join("; ")
    )
}
