//! Checks a calibration read from JSON before any stage uses it.
//!
//! [`CalibrationReport::from_json`] calls
//! [`check`] after serde has read the text, so a file that parses but is not a
//! calibration a stage may use is refused with the JSON key and its own
//! line:column:
//!
//! - every parameter value finite and within ±[`MAX_PARAM_ARCSEC`], every term
//!   beyond the paper's five within its own bound ([`Term::max_abs`]: ±3600″
//!   for mount and target terms, ±10,000 ppm for scale terms);
//! - every σ finite, ≥ 0 and at most that bound (an uncertainty wider than
//!   every value a term may take says nothing); a free parameter of a
//!   determined calibration must have one; a fixed parameter's σ is 0 or null;
//! - a `terms` section: every term of its families in `parameters` and no
//!   other, `term_order` exactly those terms, `correlation` square of that
//!   size with entries within [−1, 1], a non-null 1 on the diagonal of free
//!   terms, non-null and symmetric between free terms, positive semi-definite
//!   over them, its paper block times the σ `covariance_arcsec2` (relative
//!   1e-6); both required when a usable calibration has terms beyond the paper's;
//! - `parameter_order` the five parameters; `covariance_arcsec2` and
//!   `correlation` 5 × 5; the covariance of the free parameters finite,
//!   symmetric and positive semi-definite, zero (or null) in the rows and columns
//!   of fixed ones, variances at most `MAX_PARAM_ARCSEC²`; correlations within [−1, 1];
//! - `status` consistent with `identifiability.undetermined` (a calibration
//!   marked undetermined is never usable; one with undetermined directions is
//!   never marked usable).

use crate::calibrate::{CalibrationReport, ReportError};
use crate::model::Param;
use crate::rig::CalibrationStatus;
use crate::terms::Term;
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

/// One estimate as the checks see it: the term, its value, σ and whether it was fixed.
struct Estimate {
    term: Term,
    value: f64,
    std: Option<f64>,
    fixed: bool,
}

/// Checks one estimate's value and σ against the term's bound.
fn check_estimate(c: &Ctx<'_>, e: &Estimate, determined: bool) -> Result<(), ReportError> {
    let u = e.term.unit().suffix();
    let at = |field: &str| vec![key("parameters"), key(e.term.name()), key(field)];
    let (max, why) = e.term.max_abs();
    let v = e.value;
    let num = |x: f64| crate::settings::Value::from(x).to_string();
    if !(v.is_finite() && v.abs() <= max) {
        return Err(c.err(
            &at(&format!("value_{u}")),
            format!(
                "{} is out of range (allowed [-{max}, {max}] {u}: {why})",
                num(v)
            ),
        ));
    }
    match e.std {
        Some(s) if !(s.is_finite() && (0.0..=max).contains(&s)) => Err(c.err(
            &at(&format!("std_{u}")),
            format!("{} is not a standard deviation usable here (allowed [0, {max}] {u}: a wider one says nothing of a term bounded by ±{max})", num(s)),
        )),
        Some(s) if e.fixed && s != 0.0 => Err(c.err(
            &at(&format!("std_{u}")),
            format!("{s}: a fixed parameter has no uncertainty (expected 0 or null)"),
        )),
        None if determined && !e.fixed => Err(c.err(
            &at(&format!("std_{u}")),
            "missing: a free parameter of a usable calibration needs its standard deviation",
        )),
        _ => Ok(()),
    }
}

/// Checks the parameters' values and σ, the paper's five and every term beyond them.
fn check_parameters(c: &Ctx<'_>, r: &CalibrationReport) -> Result<(), ReportError> {
    let determined = r.status != CalibrationStatus::Undetermined;
    let paper = Param::ALL.iter().map(|&p| {
        let e = &r.parameters[p];
        let term = Term::ALL[p.index()];
        let (value, std, fixed) = (e.value_arcsec, e.std_arcsec, e.fixed);
        Estimate {
            term,
            value,
            std,
            fixed,
        }
    });
    let extra = r.parameters.extras().map(|(term, e)| {
        let (value, std, fixed) = (e.value, e.std, e.fixed);
        Estimate {
            term,
            value,
            std,
            fixed,
        }
    });
    paper
        .chain(extra)
        .try_for_each(|e| check_estimate(c, &e, determined))
}

/// Checks the `terms` section against the parameters: the families' terms all
/// estimated (and no other), `term_order` those terms, `correlation` of their size.
fn check_terms(c: &Ctx<'_>, r: &CalibrationReport) -> Result<(), ReportError> {
    let Some(t) = &r.terms else {
        return Ok(());
    };
    let want = t.families.terms();
    for term in Term::extra() {
        let has = r.parameters.extra(*term).is_some();
        if want.contains(term) && !has {
            return Err(c.err(
                &[key("parameters")],
                format!(
                    "missing `{term}`: terms.families is {} and every term of it needs an estimate",
                    t.families
                ),
            ));
        }
        if !want.contains(term) && has {
            return Err(c.err(
                &[key("parameters"), key(term.name())],
                format!("`{term}` is not a term of terms.families ({})", t.families),
            ));
        }
    }
    let names = |v: &[Term]| v.iter().map(|x| x.name()).collect::<Vec<_>>().join(", ");
    let determined = r.status != CalibrationStatus::Undetermined;
    if determined && want.len() > 5 {
        for (field, empty) in [
            ("term_order", t.term_order.is_empty()),
            ("correlation", t.correlation.is_empty()),
        ] {
            if empty {
                return Err(c.err(
                    &[key("terms"), key(field)],
                    format!("missing or empty: a usable calibration with terms beyond the paper's ({}) gives their {}", t.families, field.replace('_', " ")),
                ));
            }
        }
    }
    if !t.term_order.is_empty() && t.term_order != want {
        return Err(c.err(
            &[key("terms"), key("term_order")],
            format!(
                "[{}], expected [{}] (the terms of terms.families, in order)",
                names(&t.term_order),
                names(&want)
            ),
        ));
    }
    check_term_correlation(c, r, &t.correlation, &t.term_order)
}

/// `terms.correlation`: square over `order`, entries within [−1, 1], non-null 1 on
/// the diagonal of a free term and non-null between free terms, positive
/// semi-definite over the free terms, and its paper block the covariance's.
fn check_term_correlation(
    c: &Ctx<'_>,
    r: &CalibrationReport,
    m: &[Vec<Option<f64>>],
    order: &[Term],
) -> Result<(), ReportError> {
    let n = order.len();
    let name = || [key("terms"), key("correlation")];
    if m.is_empty() {
        return Ok(());
    }
    if m.len() != n || m.iter().any(|row| row.len() != n) {
        let shape = m.iter().map(Vec::len).max().unwrap_or(0);
        return Err(c.err(
            &name(),
            format!(
                "{} x {shape}, expected {n} x {n} (one row and column per term of term_order)",
                m.len()
            ),
        ));
    }
    let free: Vec<usize> = (0..n).filter(|&i| !term_fixed(r, order[i])).collect();
    check_term_entries(c, m, &free)?;
    let a = nalgebra::DMatrix::from_fn(free.len(), free.len(), |i, j| {
        m[free[i]][free[j]].unwrap_or(0.0)
    });
    if !free.is_empty() {
        let min = a.symmetric_eigen().eigenvalues.min();
        if min < -1e-9 {
            return Err(c.err(
                &name(),
                format!("not positive semi-definite over the free terms (smallest eigenvalue {min:.3e}, expected >= -1e-9)"),
            ));
        }
    }
    check_paper_block(c, r, m, order)
}

/// Whether a term was held fixed by the fit (a term the calibration lacks counts as fixed).
fn term_fixed(r: &CalibrationReport, t: Term) -> bool {
    match t.param() {
        Some(p) => r.parameters[p].fixed,
        None => r.parameters.extra(t).is_none_or(|e| e.fixed),
    }
}

/// The entries of `terms.correlation`: within [−1, 1]; between free terms non-null,
/// 1 on the diagonal, symmetric.
fn check_term_entries(
    c: &Ctx<'_>,
    m: &[Vec<Option<f64>>],
    free: &[usize],
) -> Result<(), ReportError> {
    let at = |i: usize, j: usize| {
        [
            key("terms"),
            key("correlation"),
            Seg::Index(i),
            Seg::Index(j),
        ]
    };
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            let both_free = free.contains(&i) && free.contains(&j);
            match *v {
                Some(v) if v.is_nan() || v.abs() > 1.0 + 1e-9 => {
                    return Err(c.err(
                        &at(i, j),
                        format!("{v} is not a correlation (expected within [-1, 1])"),
                    ))
                }
                Some(v) if i == j && both_free && (v - 1.0).abs() > 1e-9 => {
                    return Err(c.err(
                        &at(i, j),
                        format!("{v}: a term's correlation with itself is 1"),
                    ))
                }
                Some(v) if both_free && (v - m[j][i].unwrap_or(f64::NAN)).abs() > 1e-9 => {
                    return Err(c.err(
                        &at(i, j),
                        format!(
                            "{v} but [{j}][{i}] is {:?}: the correlation must be symmetric",
                            m[j][i]
                        ),
                    ))
                }
                None if both_free => {
                    return Err(c.err(
                        &at(i, j),
                        "null: expected a number (the correlation of two free terms)",
                    ))
                }
                _ => {}
            }
        }
    }
    Ok(())
}

/// The paper's block of `terms.correlation`, scaled by the parameters' σ, is
/// `covariance_arcsec2` (relative 1e-6 of σᵢσⱼ) wherever both parameters are free.
fn check_paper_block(
    c: &Ctx<'_>,
    r: &CalibrationReport,
    m: &[Vec<Option<f64>>],
    order: &[Term],
) -> Result<(), ReportError> {
    let paper: Vec<(usize, Param)> = order
        .iter()
        .enumerate()
        .filter_map(|(i, t)| t.param().map(|p| (i, p)))
        .filter(|(_, p)| !r.parameters[*p].fixed)
        .collect();
    for &(i, p) in &paper {
        for &(j, q) in &paper {
            let sd = |p: Param| r.parameters[p].std_arcsec;
            let (Some(rho), Some(cov), Some(si), Some(sj)) = (
                m[i][j],
                r.covariance_arcsec2[p.index()][q.index()],
                sd(p),
                sd(q),
            ) else {
                continue;
            };
            let scale = si * sj;
            if (rho * scale - cov).abs() > 1e-6 * scale.max(f64::MIN_POSITIVE) {
                return Err(c.err(
                    &[key("terms"), key("correlation"), Seg::Index(i), Seg::Index(j)],
                    format!(
                        "{rho} × σ {si} × σ {sj} = {} arcsec², but covariance_arcsec2[{}][{}] is {cov}: the two must agree (relative 1e-6)",
                        rho * scale,
                        p.index(),
                        q.index()
                    ),
                ));
            }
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
    let max_var = MAX_PARAM_ARCSEC * MAX_PARAM_ARCSEC;
    for i in 0..n {
        if a[(i, i)] < 0.0 {
            return Err(c.err(
                &at(free[i], free[i]),
                format!("{}: a variance is never negative", a[(i, i)]),
            ));
        }
        if a[(i, i)] > max_var {
            return Err(c.err(
                &at(free[i], free[i]),
                format!("{:e}: out of range (allowed [0, {max_var}] arcsec², the square of the ±{MAX_PARAM_ARCSEC}″ a parameter may take: a wider variance says nothing)", a[(i, i)]),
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
    check_correlation(&c, r)?;
    check_terms(&c, r)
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
