//! The drift test between two calibrations of one rig (docs/MODEL.md §14).
//!
//! Each calibration is a set of term estimates with their full covariance. For
//! the terms both fitted, the difference d = b − a is, when the rig has not
//! changed and the two logs are independent, a draw of N(0, C_a + C_b): per term
//! z = d / √(σ_a² + σ_b²), and jointly χ² = dᵀ (C_a + C_b)⁻¹ d with as many
//! degrees of freedom as the rank of C_a + C_b. A stage of its own: it takes
//! plain estimates, not another stage's types.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// The joint test's level: a p-value below it says the rig drifted.
pub const DRIFT_ALPHA: f64 = 0.01;

/// A term moved by at least this many combined σ is named as moved.
pub const MOVED_Z: f64 = 3.0;

/// The drift test's errors.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DriftError {
    /// The covariance is not square in the number of estimates.
    #[error("the covariance is {rows}x{cols}; the estimates are {n}")]
    Shape {
        /// Its rows.
        rows: usize,
        /// Its columns (of the first row).
        cols: usize,
        /// The estimates.
        n: usize,
    },
    /// The two calibrations have no free term in common.
    #[error("the two calibrations have no free term in common")]
    NothingInCommon,
}

/// One term's estimate, in the term's unit (`unit`: `arcsec` or `ppm`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TermValue {
    /// The term's name (`delta1`, `bias_theta`, `scale_psi`, …).
    pub term: String,
    /// Its unit (`arcsec`, `ppm`).
    pub unit: String,
    /// The estimate (in `unit`).
    pub value: f64,
    /// Its standard deviation (in `unit`); `None` when fixed or undetermined.
    pub sigma: Option<f64>,
}

/// A calibration's estimates and their covariance (in the product of the two
/// terms' units), in the order of `terms`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Estimates {
    /// The estimates.
    pub terms: Vec<TermValue>,
    /// The covariance, row-major, `terms.len()` square.
    pub covariance: Vec<Vec<f64>>,
}

impl Estimates {
    /// Checks the covariance's shape.
    ///
    /// ```
    /// use dockcal::drift::{Estimates, TermValue};
    /// let t = TermValue { term: "delta1".into(), unit: "arcsec".into(), value: 1.0, sigma: Some(0.5) };
    /// let e = Estimates { terms: vec![t], covariance: vec![vec![0.25]] };
    /// assert!(e.check().is_ok());
    /// ```
    pub fn check(&self) -> Result<(), DriftError> {
        let n = self.terms.len();
        let bad = self.covariance.len() != n || self.covariance.iter().any(|r| r.len() != n);
        if bad {
            return Err(DriftError::Shape {
                rows: self.covariance.len(),
                cols: self.covariance.first().map_or(0, Vec::len),
                n,
            });
        }
        Ok(())
    }

    /// The index of a term with a σ (free and determined).
    fn free_index(&self, term: &str) -> Option<usize> {
        self.terms
            .iter()
            .position(|t| t.term == term && t.sigma.is_some_and(|s| s.is_finite() && s > 0.0))
    }
}

/// One term's part of the test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TermDrift {
    /// The term.
    pub term: String,
    /// Its unit.
    pub unit: String,
    /// The earlier estimate.
    pub before: f64,
    /// The later estimate.
    pub after: f64,
    /// after − before.
    pub difference: f64,
    /// √(σ_before² + σ_after²).
    pub combined_sigma: f64,
    /// difference / combined_sigma.
    pub z: f64,
}

/// The drift test of a later calibration against an earlier one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Drift {
    /// Per term both calibrations fitted freely.
    pub terms: Vec<TermDrift>,
    /// Terms in only one of them, or fixed in one (not tested).
    pub not_compared: Vec<String>,
    /// dᵀ (C_a + C_b)⁻¹ d (pseudo-inverse over the rank).
    pub chi2: f64,
    /// Its degrees of freedom (the rank of C_a + C_b).
    pub dof: usize,
    /// P(χ²_dof ≥ chi2).
    pub p_value: f64,
    /// Whether p < [`DRIFT_ALPHA`].
    pub drifted: bool,
}

/// The drift test of `after` against `before` (both independent calibrations of one
/// rig): per term z, jointly χ² and its p-value.
///
/// ```
/// use dockcal::drift::{compare, Estimates, TermValue};
/// let one = |v: f64| Estimates {
///     terms: vec![TermValue { term: "delta1".into(), unit: "arcsec".into(), value: v, sigma: Some(1.0) }],
///     covariance: vec![vec![1.0]],
/// };
/// let d = compare(&one(0.0), &one(2.0f64.sqrt() * 4.0)).unwrap();
/// assert!((d.terms[0].z - 4.0).abs() < 1e-12 && (d.chi2 - 16.0).abs() < 1e-9);
/// assert!(d.drifted && d.p_value < 1e-4);
/// ```
pub fn compare(before: &Estimates, after: &Estimates) -> Result<Drift, DriftError> {
    before.check()?;
    after.check()?;
    let mut pairs = Vec::new();
    let mut not_compared = Vec::new();
    for (i, t) in before.terms.iter().enumerate() {
        match (before.free_index(&t.term), after.free_index(&t.term)) {
            (Some(_), Some(j)) if after.terms[j].unit == t.unit => pairs.push((i, j)),
            _ => not_compared.push(t.term.clone()),
        }
    }
    for t in &after.terms {
        if !before.terms.iter().any(|b| b.term == t.term) {
            not_compared.push(t.term.clone());
        }
    }
    if pairs.is_empty() {
        return Err(DriftError::NothingInCommon);
    }
    let n = pairs.len();
    let d = nalgebra::DVector::from_iterator(
        n,
        pairs
            .iter()
            .map(|&(i, j)| after.terms[j].value - before.terms[i].value),
    );
    let c = nalgebra::DMatrix::from_fn(n, n, |r, k| {
        let ((ia, ja), (ib, jb)) = (pairs[r], pairs[k]);
        before.covariance[ia][ib] + after.covariance[ja][jb]
    });
    let terms = pairs
        .iter()
        .enumerate()
        .map(|(k, &(i, j))| {
            let s = c[(k, k)].sqrt();
            TermDrift {
                term: before.terms[i].term.clone(),
                unit: before.terms[i].unit.clone(),
                before: before.terms[i].value,
                after: after.terms[j].value,
                difference: d[k],
                combined_sigma: s,
                z: d[k] / s,
            }
        })
        .collect();
    let (chi2, dof) = chi2_form(&d, &c);
    let p_value = ChiSquared::new(dof.max(1) as f64).map_or(f64::NAN, |x| x.sf(chi2));
    Ok(Drift {
        terms,
        not_compared,
        chi2,
        dof,
        p_value,
        drifted: p_value < DRIFT_ALPHA,
    })
}

/// dᵀ C⁺ d and the rank of C, by the symmetric eigen-decomposition of C scaled to unit
/// diagonal (eigenvalues below 1e-10 of the largest are the null space).
fn chi2_form(d: &nalgebra::DVector<f64>, c: &nalgebra::DMatrix<f64>) -> (f64, usize) {
    let n = d.len();
    let s = nalgebra::DVector::from_fn(n, |k, _| c[(k, k)].sqrt());
    let r = nalgebra::DMatrix::from_fn(n, n, |i, j| c[(i, j)] / (s[i] * s[j]));
    let z = d.component_div(&s);
    let eig = nalgebra::SymmetricEigen::new(r);
    let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let mut chi2 = 0.0;
    let mut rank = 0;
    for k in 0..n {
        let l = eig.eigenvalues[k];
        if l > 1e-10 * top {
            let proj = eig.eigenvectors.column(k).dot(&z);
            chi2 += proj * proj / l;
            rank += 1;
        }
    }
    (chi2, rank)
}

impl Drift {
    /// The result in plain words: the terms that moved by [`MOVED_Z`] σ or more, those
    /// that did not, and the joint test (`since`: the earlier calibration's date or id).
    ///
    /// ```
    /// use dockcal::drift::{compare, Estimates, TermValue};
    /// let e = |v: f64| Estimates {
    ///     terms: vec![
    ///         TermValue { term: "delta1".into(), unit: "arcsec".into(), value: v, sigma: Some(1.0) },
    ///         TermValue { term: "bias_theta".into(), unit: "arcsec".into(), value: 0.0, sigma: Some(1.0) },
    ///     ],
    ///     covariance: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
    /// };
    /// let w = compare(&e(0.0), &e(5.0)).unwrap().words("2026-11-02");
    /// assert!(w.contains("delta1 moved 3.5") && w.contains("bias_theta did not"), "{w}");
    /// ```
    pub fn words(&self, since: &str) -> String {
        let moved: Vec<String> = self
            .terms
            .iter()
            .filter(|t| t.z.abs() >= MOVED_Z)
            .map(|t| {
                format!(
                    "{} moved {:.1}σ ({:+.3} {}) since {since}",
                    t.term,
                    t.z.abs(),
                    t.difference,
                    t.unit
                )
            })
            .collect();
        let still: Vec<&str> = self
            .terms
            .iter()
            .filter(|t| t.z.abs() < MOVED_Z)
            .map(|t| t.term.as_str())
            .collect();
        let mut s = if moved.is_empty() {
            format!("no term moved {MOVED_Z}σ or more since {since}")
        } else {
            moved.join("; ")
        };
        if !moved.is_empty() && !still.is_empty() {
            s.push_str(&format!("; {} did not", still.join(", ")));
        }
        let verdict = if self.drifted {
            "the rig drifted"
        } else {
            "no drift shown"
        };
        s.push_str(&format!(
            ". Jointly χ² = {:.2} on {} terms, p = {:.3e}: {verdict} (at p < {DRIFT_ALPHA}; assumes independent logs and Gaussian estimates with the stated covariances)",
            self.chi2, self.dof, self.p_value
        ));
        if !self.not_compared.is_empty() {
            s.push_str(&format!(
                "; not compared (fitted in one only, or fixed): {}",
                self.not_compared.join(", ")
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn est(values: &[f64], cov: Vec<Vec<f64>>) -> Estimates {
        let names = ["delta1", "delta2", "bias_psi"];
        Estimates {
            terms: values
                .iter()
                .enumerate()
                .map(|(k, v)| TermValue {
                    term: names[k].into(),
                    unit: "arcsec".into(),
                    value: *v,
                    sigma: Some(cov[k][k].sqrt()),
                })
                .collect(),
            covariance: cov,
        }
    }

    /// The pseudo-inverse form equals the plain inverse on a full-rank, correlated case
    /// (inverse by nalgebra's LU, a second formulation).
    #[test]
    fn chi2_is_the_inverse_form_when_full_rank() {
        let cov = vec![
            vec![4.0, 1.2, 0.3],
            vec![1.2, 2.0, -0.4],
            vec![0.3, -0.4, 1.0],
        ];
        let a = est(&[0.0, 0.0, 0.0], cov.clone());
        let b = est(&[1.0, -2.0, 0.5], cov.clone());
        let d = compare(&a, &b).unwrap();
        let c = nalgebra::DMatrix::from_fn(3, 3, |i, j| 2.0 * cov[i][j]);
        let v = nalgebra::DVector::from_vec(vec![1.0, -2.0, 0.5]);
        let want = (v.transpose() * c.lu().try_inverse().unwrap() * &v)[(0, 0)];
        assert!((d.chi2 - want).abs() < 1e-10 * want, "{} {want}", d.chi2);
        assert_eq!(d.dof, 3);
    }

    /// A perfectly correlated pair counts once: rank 1.
    #[test]
    fn a_singular_covariance_loses_a_degree_of_freedom() {
        let cov = vec![vec![1.0, 1.0], vec![1.0, 1.0]];
        let mut a = est(&[0.0, 0.0], cov.clone());
        a.terms.truncate(2);
        let b = Estimates {
            terms: a
                .terms
                .iter()
                .map(|t| TermValue {
                    value: 1.0,
                    ..t.clone()
                })
                .collect(),
            covariance: cov,
        };
        let d = compare(&a, &b).unwrap();
        assert_eq!(d.dof, 1);
        // d = (1, 1) lies along (1, 1), where C = [[2, 2], [2, 2]] has variance 4 per unit
        // of d·(1,1)/√2 = √2 … χ² = (√2)² / 4 = 0.5.
        assert!((d.chi2 - 0.5).abs() < 1e-9, "{}", d.chi2);
    }

    #[test]
    fn fixed_terms_are_not_compared() {
        let mut a = est(&[0.0, 0.0], vec![vec![1.0, 0.0], vec![0.0, 1.0]]);
        a.terms[1].sigma = None;
        let b = est(&[0.0, 9.0], vec![vec![1.0, 0.0], vec![0.0, 1.0]]);
        let d = compare(&a, &b).unwrap();
        assert_eq!(d.not_compared, vec!["delta2".to_string()]);
        assert_eq!(d.terms.len(), 1);
        let bad = Estimates {
            terms: a.terms.clone(),
            covariance: vec![vec![1.0]],
        };
        assert!(matches!(compare(&bad, &b), Err(DriftError::Shape { .. })));
    }
}
