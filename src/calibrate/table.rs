//! The report's figures of the parameters ([`super::passes`]): what the log
//! determines (the spectrum of the column-scaled JᵀWJ, and the combinations
//! it leaves undetermined, in words), the parameter table (estimates ± 1σ,
//! the paper terms' covariance and correlations) and, for a fit of the term
//! library, the terms' correlations and the pairs hard to separate.
//!
//! Parameters are indexed as [`Term::ALL`] (the paper's five first, as
//! [`Param::ALL`]): the two row models of the rig, the paper's five and the
//! term library's twelve, share that order.

use super::passes::Context;
use super::report::{finite, Identifiability};
use super::terms_report::{separation_advice, StrongCorrelation, TermsReport};
use super::CalibrationSettings;
use crate::model::{rad_to_arcsec, Param, RigParams};
use crate::rig::{ParamEstimate, Parameters, TermEstimate};
use crate::terms::Term;
use nalgebra::{DMatrix, SymmetricEigen};

/// |ρ| above which a pair of terms is reported as hard to separate.
pub const STRONG_CORRELATION: f64 = 0.95;

/// Joins coefficients and names into "0.71·delta1 − 0.70·bias_phi".
pub(super) fn combination(v: &[f64], names: &[&str]) -> String {
    let mut terms: Vec<(f64, &str)> = v
        .iter()
        .copied()
        .zip(names.iter().copied())
        .filter(|(c, _)| c.abs() >= 0.2)
        .collect();
    terms.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
    let sign = if terms.first().is_some_and(|t| t.0 < 0.0) {
        -1.0
    } else {
        1.0
    };
    let mut s = String::new();
    for (i, (c, n)) in terms.iter().enumerate() {
        let c = c * sign;
        if i == 0 {
            s.push_str(&format!("{c:.2}·{n}"));
        } else {
            s.push_str(&format!(
                " {} {:.2}·{n}",
                if c < 0.0 { "−" } else { "+" },
                c.abs()
            ));
        }
    }
    s
}

/// The spectrum of the column-scaled JᵀWJ over the `live` parameters: its
/// singular values (largest first), their eigenvector columns, and the eigenvectors.
fn scaled_spectrum(
    a: &DMatrix<f64>,
    d: &[f64],
    live: &[usize],
) -> (Vec<f64>, Vec<usize>, DMatrix<f64>) {
    if live.is_empty() {
        // Nothing the log determines (SymmetricEigen panics on an empty matrix).
        return (Vec::new(), Vec::new(), DMatrix::zeros(0, 0));
    }
    let scaled = DMatrix::from_fn(live.len(), live.len(), |i, j| {
        a[(live[i], live[j])] / (d[live[i]] * d[live[j]])
    });
    let eig = SymmetricEigen::new(scaled);
    let mut order: Vec<usize> = (0..live.len()).collect();
    order.sort_by(|&x, &y| eig.eigenvalues[y].total_cmp(&eig.eigenvalues[x]));
    let sv: Vec<f64> = order
        .iter()
        .map(|&i| eig.eigenvalues[i].max(0.0).sqrt())
        .collect();
    (sv, order, eig.eigenvectors)
}

/// Stage 1, identifiability: the SVD of the column-scaled Jacobian, through
/// JᵀWJ = VΣ²Vᵀ, and plain statements of what the log leaves undetermined.
pub(super) fn identifiability(
    ctx: &Context<'_>,
    free: &[usize],
    names: &[&str],
    a: &DMatrix<f64>,
) -> Identifiability {
    let k = free.len();
    let d: Vec<f64> = (0..k).map(|i| a[(i, i)].max(0.0).sqrt()).collect();
    let dmax = d.iter().fold(0.0f64, |x, &y| x.max(y));
    let live: Vec<usize> = (0..k)
        .filter(|&i| d[i] > 1e-12 * dmax && d[i] > 0.0)
        .collect();
    let mut undetermined: Vec<String> = (0..k)
        .filter(|i| !live.contains(i))
        .map(|i| {
            format!(
                "{} has no effect on any measured attitude in this log",
                names[i]
            )
        })
        .collect();
    let (sv, order, vectors) = scaled_spectrum(a, &d, &live);
    let smax = sv.first().copied().unwrap_or(0.0);
    let smin = sv.last().copied().unwrap_or(0.0);
    let condition_number = if live.len() < k || smin <= 0.0 {
        None
    } else {
        finite(smax / smin)
    };
    let live_names: Vec<&str> = live.iter().map(|&i| names[i]).collect();
    for (pos, &i) in order.iter().enumerate() {
        if sv[pos] < ctx.settings.rank_tolerance * smax {
            let v: Vec<f64> = vectors.column(i).iter().copied().collect();
            undetermined.push(format!(
                "the log cannot determine the combination {} (relative singular value {:.1e}): the data fit any value of it equally well",
                combination(&v, &live_names),
                sv[pos] / smax
            ));
        }
    }
    if !undetermined.is_empty() {
        undetermined.extend(single_psi_note(ctx, free));
    }
    Identifiability {
        condition_number,
        singular_values: sv,
        undetermined,
    }
}

/// Why a log at one ψ cannot determine the tilts, when that is the case.
fn single_psi_note(ctx: &Context<'_>, free: &[usize]) -> Option<String> {
    let psi0 = ctx.rows.get(0).cmd.psi;
    let tilt_free = free.iter().any(|&i| i < 2);
    (tilt_free && ctx.rows.iter().all(|m| (m.cmd.psi - psi0).abs() < 1e-9)).then(|| format!(
        "every pose has psi = {:.4} deg: at a single psi the tilts delta1, delta2 act exactly like a combination of the joint biases (at psi = 0 they have no effect at all); add poses at other psi, or hold delta1 and delta2 with --fix",
        psi0.to_degrees()
    ))
}

/// A 5×5 matrix in the order of [`Param::ALL`], `None` off the free parameters.
type Matrix5 = Vec<Vec<Option<f64>>>;

/// Stage 8, the parameter table: estimates ± 1σ of every term of `estimate`
/// (rad, plain ratios; the free ones `free`, with covariance `cov`), and the
/// paper terms' covariance (arcsec²) and correlations. Terms beyond the
/// paper's five not free are written fixed when the settings fix them, else
/// left out.
pub(super) fn parameter_table(
    s: &CalibrationSettings,
    estimate: &[f64],
    free: &[usize],
    cov: Option<&DMatrix<f64>>,
) -> (Parameters, Matrix5, Matrix5) {
    let mut cov5 = vec![vec![None; 5]; 5];
    let mut corr = vec![vec![None; 5]; 5];
    let mut std = vec![None; estimate.len()];
    if let Some(c) = cov {
        for (i, &fi) in free.iter().enumerate() {
            for (j, &fj) in free.iter().enumerate().filter(|&(_, &fj)| fi < 5 && fj < 5) {
                cov5[fi][fj] = finite(rad_to_arcsec(1.0).powi(2) * c[(i, j)]);
                corr[fi][fj] = finite(c[(i, j)] / (c[(i, i)] * c[(j, j)]).sqrt());
            }
            std[fi] = Some(c[(i, i)].sqrt());
        }
    }
    let paper = RigParams::from_array(std::array::from_fn(|k| estimate[k]));
    let est = paper.to_arcsec();
    let mut parameters = Parameters::from_fn(|p| ParamEstimate {
        value_arcsec: est[p.index()],
        std_arcsec: std[p.index()].and_then(|v| finite(rad_to_arcsec(v))),
        fixed: s.fixed[p.index()].is_some(),
    });
    for (i, t) in Term::ALL
        .iter()
        .enumerate()
        .take(estimate.len())
        .skip(Param::ALL.len())
    {
        let e = match (free.contains(&i), s.fixed_term(*t)) {
            (true, _) => Some(TermEstimate {
                value: t.to_unit(estimate[i]),
                std: std[i].map(|v| t.to_unit(v)),
                fixed: false,
            }),
            (false, Some(v)) => Some(TermEstimate {
                value: t.to_unit(v),
                std: None,
                fixed: true,
            }),
            (false, None) => None,
        };
        parameters.set_extra(*t, e);
    }
    (parameters, cov5, corr)
}

/// A term fit's part of the report: every fitted term's correlations (from
/// `cov`, the covariance of the `free` terms, where determined), the
/// spectrum of `ident`, and the pairs with |ρ| above [`STRONG_CORRELATION`],
/// each with a warning of its own in `warnings`.
pub(super) fn term_table(
    tr: &mut TermsReport,
    ident: &Identifiability,
    free: &[usize],
    cov: Option<&DMatrix<f64>>,
    warnings: &mut Vec<String>,
) {
    tr.singular_values = ident.singular_values.clone();
    tr.condition_number = ident.condition_number;
    let Some(cov) = cov else {
        return;
    };
    let sd: Vec<f64> = (0..free.len())
        .map(|i| cov[(i, i)].max(0.0).sqrt())
        .collect();
    let pos = |t: Term| free.iter().position(|&x| x == t.index());
    tr.term_order = tr.families.terms();
    tr.correlation = tr
        .term_order
        .iter()
        .map(|a| {
            tr.term_order
                .iter()
                .map(|b| match (pos(*a), pos(*b)) {
                    (Some(i), Some(j)) => Some(cov[(i, j)] / (sd[i] * sd[j])),
                    _ => None,
                })
                .collect()
        })
        .collect();
    for (i, &a) in free.iter().enumerate() {
        for (j, &b) in free.iter().enumerate().skip(i + 1) {
            let (a, b) = (Term::ALL[a], Term::ALL[b]);
            let rho = cov[(i, j)] / (sd[i] * sd[j]);
            if rho.abs() > STRONG_CORRELATION {
                let advice = separation_advice(a, b);
                warnings.push(format!(
                    "{a} and {b} are hard to separate in this log (correlation {rho:+.3}): {advice}"
                ));
                tr.strong_correlations.push(StrongCorrelation {
                    a,
                    b,
                    rho,
                    separate_by: advice,
                });
            }
        }
    }
}
