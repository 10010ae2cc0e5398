//! Checks a calibration read from JSON before any stage uses it.
//!
//! [`CalibrationReport::from_json`] calls
//! [`check`] after serde has read the text, so a file that parses but is not a
//! calibration a stage may use is refused with the JSON key and its own
//! line:column:
//!
//! - every parameter value finite and within ±[`MAX_PARAM_ARCSEC`];
//! - every σ finite and ≥ 0 (a free parameter of a determined calibration must
//!   have one; a fixed parameter's σ is 0 or null);
//! - `parameter_order` the five parameters; `covariance_arcsec2` and
//!   `correlation` 5 × 5; the covariance of the free parameters finite,
//!   symmetric and positive semi-definite, zero (or null) in the rows and columns
//!   of fixed ones; correlations within [−1, 1];
//! - `status` consistent with `identifiability.undetermined` (a calibration
//!   marked undetermined is never usable; one with undetermined directions is
//!   never marked usable).

use crate::calibrate::{CalibrationReport, ReportError};
use crate::model::Param;
use crate::rig::CalibrationStatus;
use crate::text::{key, line_col, locate, path_name, Seg};

/// The largest |value| of any parameter a calibration may carry (arc-seconds, 1°):
/// the plausibility rule's ([`crate::rig::check_plausible`]).
pub use crate::rig::MAX_PARAM_ARCSEC;

/// Relative tolerance of the symmetry and semi-definiteness checks.
const REL_TOL: f64 = 1e-8;

/// Builds the errors of one text.
struct Ctx<'a> {
    text: &'a str,
}

impl Ctx<'_> {
    fn err(&self, path: &[Seg], message: impl Into<String>) -> ReportError {
        let off = locate(self.text.as_bytes(), 0, path);
        let (line, column) = line_col(self.text, off);
        ReportError::Invalid {
            key: path_name(path),
            message: message.into(),
            line,
            column,
        }
    }
}

/// Checks the parameters' values and σ.
fn check_parameters(c: &Ctx<'_>, r: &CalibrationReport) -> Result<(), ReportError> {
    let determined = r.status != CalibrationStatus::Undetermined;
    for p in Param::ALL.iter().copied() {
        let e = &r.parameters[p];
        let at = |field: &str| vec![key("parameters"), key(p.name()), key(field)];
        let v = e.value_arcsec;
        if !(v.is_finite() && v.abs() <= MAX_PARAM_ARCSEC) {
            return Err(c.err(
                &at("value_arcsec"),
                format!("{v} is out of range (allowed [-{MAX_PARAM_ARCSEC}, {MAX_PARAM_ARCSEC}] arcsec)"),
            ));
        }
        match e.std_arcsec {
            Some(s) if !(s.is_finite() && s >= 0.0) => {
                return Err(c.err(
                    &at("std_arcsec"),
                    format!("{s} is not a standard deviation (expected a finite number ≥ 0)"),
                ))
            }
            Some(s) if e.fixed && s != 0.0 => {
                return Err(c.err(
                    &at("std_arcsec"),
                    format!("{s}: a fixed parameter has no uncertainty (expected 0 or null)"),
                ))
            }
            None if determined && !e.fixed => return Err(c.err(
                &at("std_arcsec"),
                "missing: a free parameter of a usable calibration needs its standard deviation",
            )),
            _ => {}
        }
    }
    Ok(())
}

/// A 5 × 5 matrix of optional numbers, or the error naming what is wrong with its shape.
fn check_shape(c: &Ctx<'_>, name: &str, m: &[Vec<Option<f64>>]) -> Result<(), ReportError> {
    if m.len() != 5 {
        return Err(c.err(
            &[key(name)],
            format!("{} rows, expected 5 (one per parameter)", m.len()),
        ));
    }
    for (i, row) in m.iter().enumerate() {
        if row.len() != 5 {
            return Err(c.err(
                &[key(name), Seg::Index(i)],
                format!("{} entries, expected 5", row.len()),
            ));
        }
    }
    Ok(())
}

/// Checks the covariance: shape, finite, symmetric, PSD over the free parameters.
fn check_covariance(c: &Ctx<'_>, r: &CalibrationReport) -> Result<(), ReportError> {
    const NAME: &str = "covariance_arcsec2";
    let m = &r.covariance_arcsec2;
    check_shape(c, NAME, m)?;
    let determined = r.status != CalibrationStatus::Undetermined;
    let free: Vec<usize> = (0..5)
        .filter(|&k| !r.parameters[Param::ALL[k]].fixed)
        .collect();
    let at = |i: usize, j: usize| [key(NAME), Seg::Index(i), Seg::Index(j)];
    for i in 0..5 {
        for j in 0..5 {
            let both_free = free.contains(&i) && free.contains(&j);
            match m[i][j] {
                Some(v) if !v.is_finite() => return Err(c.err(&at(i, j), "not finite")),
                Some(v) if !both_free && v != 0.0 => {
                    return Err(c.err(
                        &at(i, j),
                        format!("{v}: a fixed parameter's row and column must be 0 or null"),
                    ))
                }
                None if both_free && determined => return Err(c.err(
                    &at(i, j),
                    "missing (a usable calibration gives the covariance of its free parameters)",
                )),
                _ => {}
            }
        }
    }
    if !determined {
        return Ok(());
    }
    let n = free.len();
    let a = nalgebra::DMatrix::from_fn(n, n, |i, j| m[free[i]][free[j]].unwrap_or(0.0));
    let scale = (0..n).fold(0.0f64, |s, i| s.max(a[(i, i)].abs()));
    for i in 0..n {
        if a[(i, i)] < 0.0 {
            return Err(c.err(
                &at(free[i], free[i]),
                format!("{}: a variance is never negative", a[(i, i)]),
            ));
        }
        for j in 0..i {
            if (a[(i, j)] - a[(j, i)]).abs() > REL_TOL * scale.max(f64::MIN_POSITIVE) {
                return Err(c.err(
                    &at(free[i], free[j]),
                    format!(
                        "{} but [{}][{}] is {}: the covariance must be symmetric",
                        a[(i, j)],
                        free[j],
                        free[i],
                        a[(j, i)]
                    ),
                ));
            }
        }
    }
    if n > 0 {
        let eig = nalgebra::SymmetricEigen::new(a);
        let min = eig.eigenvalues.iter().fold(f64::INFINITY, |x, &y| x.min(y));
        if min < -REL_TOL * scale {
            return Err(c.err(
                &[key(NAME)],
                format!("not positive semi-definite (smallest eigenvalue {min:.3e} arcsec², largest variance {scale:.3e})"),
            ));
        }
    }
    Ok(())
}

/// Checks the correlation matrix: shape and entries within [−1, 1].
fn check_correlation(c: &Ctx<'_>, r: &CalibrationReport) -> Result<(), ReportError> {
    const NAME: &str = "correlation";
    check_shape(c, NAME, &r.correlation)?;
    for (i, row) in r.correlation.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            if let Some(v) = *v
                && v.abs() > 1.0 + 1e-9
            {
                let at = [key(NAME), Seg::Index(i), Seg::Index(j)];
                return Err(c.err(
                    &at,
                    format!("{v} is not a correlation (expected within [-1, 1])"),
                ));
            }
        }
    }
    Ok(())
}

/// Checks that the status and the identifiability agree.
fn check_status(c: &Ctx<'_>, r: &CalibrationReport) -> Result<(), ReportError> {
    let marked = r.status == CalibrationStatus::Undetermined;
    let has = !r.identifiability.undetermined.is_empty();
    if marked != has {
        return Err(c.err(
            &[key("status")],
            format!(
                "`{}` contradicts identifiability.undetermined ({} entries)",
                r.status,
                r.identifiability.undetermined.len()
            ),
        ));
    }
    Ok(())
}

/// Checks a calibration read from `text` (see the [module](self) for what).
///
/// ```
/// use dockcal::calibrate::CalibrationReport;
/// let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/calibration.json")).unwrap();
/// let bad = text.replacen("23.28962396391036", "1e6", 1);
/// let e = CalibrationReport::from_json(&bad).unwrap_err();
/// assert!(e.to_string().contains("parameters.delta1.value_arcsec"), "{e}");
/// assert_eq!((e.line(), e.column()), (4, 23));
/// ```
pub fn check(r: &CalibrationReport, text: &str) -> Result<(), ReportError> {
    let c = Ctx { text };
    check_status(&c, r)?;
    check_parameters(&c, r)?;
    check_covariance(&c, r)?;
    check_correlation(&c, r)
}

impl CalibrationReport {
    /// Reads a report back from its JSON text, restoring [`CalibrationReport::params`].
    ///
    /// ```
    /// use dockcal::calibrate::CalibrationReport;
    /// let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/calibration.json")).unwrap();
    /// let rep = CalibrationReport::from_json(&text).unwrap();
    /// assert!(rep.params.delta1 != 0.0);
    /// let e = CalibrationReport::from_json("{\n  \"parameters\": 3\n}").unwrap_err();
    /// assert_eq!(e.line(), 2);
    /// ```
    pub fn from_json(text: &str) -> Result<Self, ReportError> {
        let mut r: CalibrationReport = serde_json::from_str(text)?;
        if r.parameter_order != Param::ALL {
            return Err(ReportError::ParameterOrder {
                found: r.parameter_order,
            });
        }
        check(&r, text)?;
        r.params = r.parameters.rig_params();
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_finds_keys_and_indices() {
        let t = "{\n \"a\": {\"b\": [1, [2, 3]]},\n \"c\": \"x,]\" }";
        let b = t.as_bytes();
        let at = |p: &[Seg]| line_col(t, locate(b, 0, p));
        assert_eq!(at(&[key("c")]), (3, 7));
        assert_eq!(
            at(&[key("a"), key("b"), Seg::Index(1), Seg::Index(1)]),
            (2, 21)
        );
        // A missing key: the deepest value found.
        assert_eq!(at(&[key("a"), key("z")]), (2, 7));
        assert_eq!(path_name(&[key("a"), Seg::Index(2), key("b")]), "a[2].b");
    }
}
