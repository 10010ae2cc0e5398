//! Calibration over any set of terms ([`crate::terms`]): the fit of the
//! measured chain with the instrument's and the target's mounting and the
//! joints' scale errors, the choice of terms by BIC (`--terms auto`), and the
//! score (Lagrange-multiplier) test of the families a paper-terms fit left
//! out (`docs/MODEL.md` §11).
//!
//! The fit itself is [`super::term_fit`]'s, and its report comes from the
//! report's passes over its own problem ([`super::passes`]), as the paper's
//! five terms' does.

use super::covariance::scaled_singular_values;
use super::mad::mad_scale;
use super::problem::{Probe, Problem, Sums, TermRows};
use super::schedule::FitOptions;
use super::term_fit::{fit_held, fit_terms, problem_at, xi, TermFit};
pub use super::terms_report::{
    separation_advice, CandidateTest, ScoreTest, StrongCorrelation, TermsReport,
};
use super::{CalibrationError, CalibrationSettings, Loss};
use crate::model::Param;
use crate::rig::LogRows;
use crate::terms::{PreparedTerms, TermFamily, TermSet, TermValues, N_TERMS};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Significance level of the score test of a left-out family.
pub const SCORE_TEST_ALPHA: f64 = 0.001;

/// At most about this many rows (every k-th of a longer log) enter the score tests.
pub const SCORE_ROWS: usize = 50_000;

pub use super::table::STRONG_CORRELATION;

/// Residuals beyond this many robust scales (1.4826·MAD, per axis) leave a row
/// out of the choice of terms under the squared loss and out of the score
/// tests: gross outliers are not a family of terms.
pub const TRIM_SCALES: f64 = 5.0;

/// The rows whose residuals at `v` lie within [`TRIM_SCALES`] robust scales on every axis.
fn trimmed(rows: &LogRows, v: &TermValues) -> (LogRows, Vec<[f64; 3]>) {
    let pt = PreparedTerms::new(v);
    let res: Vec<[f64; 3]> = (0..rows.len())
        .into_par_iter()
        .map(|i| {
            let m = rows.get(i);
            m.att.minus(&pt.attitude(&m.cmd))
        })
        .collect();
    let mad: [f64; 3] = std::array::from_fn(|a| {
        let mut u: Vec<f64> = res.iter().map(|r| r[a]).collect();
        mad_scale(&mut u)
    });
    let keep = |r: &[f64; 3]| (0..3).all(|a| r[a].abs() <= TRIM_SCALES * mad[a] || mad[a] == 0.0);
    let kept = rows
        .iter()
        .zip(&res)
        .filter(|(_, r)| keep(r))
        .map(|(m, _)| m)
        .collect();
    let kept_res = res.into_iter().filter(keep).collect();
    (kept, kept_res)
}

/// Relative smallest singular value below which `--terms auto` calls a family unidentifiable.
const IDENTIFIABLE: f64 = 1e-4;

fn identifiable(fit: &TermFit) -> bool {
    let (sv, _, _) = scaled_singular_values(&fit.info);
    let smax = sv.first().copied().unwrap_or(0.0);
    sv.last().is_some_and(|s| *s > IDENTIFIABLE * smax)
}

/// What `--terms auto` chose, and how.
pub(super) struct Selection {
    /// The families.
    pub set: TermSet,
    /// Every candidate family and its test.
    pub candidates: Vec<CandidateTest>,
    /// The chosen families' fit: where the calibration starts.
    pub values: TermValues,
    /// How (`terms.selection`): `bic` or `robust_bic`.
    pub how: &'static str,
}

/// `--terms auto`: starts from the paper's terms and adds, one family at a time,
/// the identifiable candidate with the lowest BIC while it lowers the BIC.
///
/// Under the squared loss (`bic`) the fits are least squares on the rows within
/// [`TRIM_SCALES`] robust scales of the paper-terms fit, −2 log L with each
/// axis' variance profiled out. Under a robust loss (`robust_bic`) every row
/// stays in: the paper-terms fit is the robust one, its weights and the loss'
/// MAD scales are held for every candidate's fit, and the likelihood ratio is
/// the drop in the robust deviance Σρ(u) times ξ = Σψ′/Σψ² at the paper-terms
/// fit (the ρ-test of an M-estimator; χ² when the family is absent).
pub(super) fn select(
    rows: &LogRows,
    s: &CalibrationSettings,
    opts: &FitOptions,
) -> Result<Selection, CalibrationError> {
    let start = TermValues::from_rig(&s.initial);
    let s = &selection_settings(s, rows.len());
    if s.loss == Loss::Squared {
        let first = fit_terms(rows, s, TermSet::paper(), &start, false, opts)?;
        let (kept, _) = trimmed(rows, &first.values);
        let n_res = (3 * kept.len()) as f64;
        let fit = |set: TermSet, v: &TermValues| fit_terms(&kept, s, set, v, false, opts);
        let cur = fit(TermSet::paper(), &first.values)?;
        let lr = |a: &TermFit, b: &TermFit| a.m2ll - b.m2ll;
        let (set, candidates, values) = forward_bic(s, n_res, cur, &fit, &lr)?;
        return Ok(Selection {
            set,
            candidates,
            values,
            how: "bic",
        });
    }
    let first = fit_terms(rows, s, TermSet::paper(), &start, true, opts)?;
    let state = first.state;
    let probe = &opts.probe;
    let problem = problem_at(rows, s, TermSet::paper(), &first.values, state, probe)?;
    let xi = xi(&problem, &first.values);
    let n_res = (3 * rows.len()) as f64;
    let fit = |set: TermSet, v: &TermValues| fit_held(rows, s, set, v, state, probe);
    let lr = |a: &TermFit, b: &TermFit| xi * (a.deviance - b.deviance);
    let (set, candidates, values) = forward_bic(s, n_res, first, &fit, &lr)?;
    Ok(Selection {
        set,
        candidates,
        values,
        how: "robust_bic",
    })
}

/// How close to its optimum a fit that [`select`] compares must come: its
/// last step below this many standard errors over √(3N) (about 0.004σ of each
/// term), its last decrease of the objective below this over 3N. The deviance
/// is then within about 1e−5 of its minimum; the LR needs 0.01.
const SELECTION_TOLERANCE: f64 = 0.003;

/// The settings for [`select`]'s fits: the solver's tolerances loosened to
/// [`SELECTION_TOLERANCE`] (never tightened). The final fit keeps the given ones.
fn selection_settings(s: &CalibrationSettings, rows: usize) -> CalibrationSettings {
    let m = (3 * rows.max(1)) as f64;
    let mut t = s.clone();
    t.lm.step_tol = t.lm.step_tol.max(SELECTION_TOLERANCE / m.sqrt());
    t.lm.cost_rtol = t.lm.cost_rtol.max(SELECTION_TOLERANCE / m);
    t
}

/// The fit of a set of terms from a start, as [`select`] compares them.
type FitFn<'a> = dyn Fn(TermSet, &TermValues) -> Result<TermFit, CalibrationError> + 'a;

/// The forward selection from the paper's terms (`cur`, their fit): each
/// round fits every candidate family beside the chosen ones from the chosen
/// ones' estimate, and takes the identifiable one with the lowest BIC while
/// it lowers the BIC. `lr(a, b)` is the likelihood-ratio statistic of fit
/// `b` over fit `a`; `n_res` the residuals in the BIC's penalty.
fn forward_bic(
    s: &CalibrationSettings,
    n_res: f64,
    mut cur_fit: TermFit,
    fit: &FitFn<'_>,
    lr: &dyn Fn(&TermFit, &TermFit) -> f64,
) -> Result<(TermSet, Vec<CandidateTest>, TermValues), CalibrationError> {
    let mut cur = TermSet::paper();
    let mut tests: Vec<CandidateTest> = Vec::new();
    loop {
        let mut best: Option<(TermFamily, TermFit, CandidateTest)> = None;
        let mut judged = Vec::new();
        for f in TermFamily::candidates() {
            if cur.contains(*f) {
                continue;
            }
            let dof = f
                .terms()
                .iter()
                .filter(|t| s.fixed_term(**t).is_none())
                .count();
            let next = fit(cur.with(*f), &cur_fit.values)?;
            let stat = lr(&cur_fit, &next);
            let t = CandidateTest {
                family: *f,
                added: false,
                delta_bic: -stat + dof as f64 * n_res.ln(),
                lr_statistic: stat,
                dof,
                identifiable: identifiable(&next),
            };
            let better = best.as_ref().is_none_or(|b| t.delta_bic < b.2.delta_bic);
            if dof > 0 && t.identifiable && t.delta_bic < 0.0 && better {
                best = Some((*f, next, t.clone()));
            }
            judged.push(t);
        }
        match best {
            Some((f, next, mut t)) => {
                t.added = true;
                tests.retain(|x| x.family != f);
                tests.push(t);
                cur = cur.with(f);
                cur_fit = next;
            }
            None => {
                tests.extend(judged);
                break;
            }
        }
    }
    tests.sort_by_key(|t| t.family);
    Ok((cur, tests, cur_fit.values))
}

/// The score test of every candidate family at a paper-terms estimate: the
/// gradient of the log-likelihood in the left-out terms, against its variance.
pub(super) fn score_tests(
    rows: &LogRows,
    s: &CalibrationSettings,
    params: &crate::model::RigParams,
) -> Vec<ScoreTest> {
    let v = TermValues::from_rig(params);
    // On long logs every k-th row: the test's power is ample, and the paper-terms
    // fit keeps its speed.
    let stride = rows.len().div_ceil(SCORE_ROWS).max(1);
    let sample: LogRows = rows.iter().step_by(stride).collect();
    let (kept, residuals) = trimmed(&sample, &v);
    let sums = score_sums(&kept, &residuals, s, &v);
    let (sa, sg) = (sums.total_a(), sums.total_g());
    let paper_free: Vec<usize> = Param::ALL
        .iter()
        .filter(|p| s.fixed[p.index()].is_none())
        .map(|p| p.index())
        .collect();
    // gᵀ (JᵀWJ)⁻¹ g over the paper's free terms and `extra`.
    let statistic = |extra: &[usize]| -> Option<f64> {
        let idx: Vec<usize> = paper_free.iter().chain(extra).copied().collect();
        let n = idx.len();
        let a = DMatrix::from_fn(n, n, |i, j| sa[(idx[i], idx[j])]);
        let g = DVector::from_fn(n, |i, _| sg[idx[i]]);
        let ai = a.cholesky()?.inverse();
        Some((g.transpose() * ai * &g)[(0, 0)].max(0.0))
    };
    forward_scores(s, &statistic)
}

/// The full 12-term sums at `v`, each axis weighted by its noise: stated, or
/// 1.4826·MAD of the rows' `residuals` (rad) at `v`.
fn score_sums(
    rows: &LogRows,
    residuals: &[[f64; 3]],
    s: &CalibrationSettings,
    v: &TermValues,
) -> Sums<N_TERMS> {
    let has_sigma = rows.has_sigmas();
    let probe = Probe::default();
    let all = (0..N_TERMS).collect();
    let mut problem = Problem::new(rows, TermRows, all, v.0, [1.0; 3], &probe);
    if !has_sigma {
        problem.axis_weight = match s.instrument_noise {
            Some(n) => n.map(|x| 1.0 / (x * x)),
            None => std::array::from_fn(|a| {
                let mut u: Vec<f64> = residuals.iter().map(|r| r[a]).collect();
                1.0 / mad_scale(&mut u).max(1e-15).powi(2)
            }),
        };
    }
    problem.sums(&v.0)
}

/// The score tests taken forward: the family with the smallest significant
/// p-value is taken in, and the others tested by the statistic's increase
/// beside it, so that one missing family does not make another look present
/// through their correlation. The first increase is over the paper's terms'
/// own statistic (not zero when the rows were trimmed).
fn forward_scores(
    s: &CalibrationSettings,
    statistic: &dyn Fn(&[usize]) -> Option<f64>,
) -> Vec<ScoreTest> {
    let free_of = |f: &TermFamily| -> Vec<usize> {
        f.terms()
            .iter()
            .filter(|t| s.fixed_term(**t).is_none())
            .map(|t| t.index())
            .collect()
    };
    let mut taken: Vec<usize> = Vec::new();
    let mut base = statistic(&[]).unwrap_or(0.0);
    let mut left: Vec<TermFamily> = TermFamily::candidates()
        .iter()
        .copied()
        .filter(|f| !free_of(f).is_empty())
        .collect();
    let mut out = Vec::new();
    while !left.is_empty() {
        let mut tests: Vec<ScoreTest> = left
            .iter()
            .filter_map(|f| {
                let extra = free_of(f);
                let all: Vec<usize> = taken.iter().chain(&extra).copied().collect();
                let stat = (statistic(&all)? - base).max(0.0);
                let dof = extra.len();
                let p_value = ChiSquared::new(dof as f64).map_or(f64::NAN, |d| d.sf(stat));
                Some(ScoreTest {
                    family: *f,
                    statistic: stat,
                    dof,
                    p_value,
                    significant: p_value < SCORE_TEST_ALPHA,
                })
            })
            .collect();
        tests.sort_by(|a, b| a.p_value.total_cmp(&b.p_value));
        match tests.first().filter(|t| t.significant).cloned() {
            Some(t) => {
                taken.extend(free_of(&t.family));
                base += t.statistic;
                left.retain(|f| *f != t.family);
                out.push(t);
            }
            None => {
                out.extend(tests);
                break;
            }
        }
    }
    out.sort_by_key(|t| t.family);
    out
}
