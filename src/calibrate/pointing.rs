//! A pointing log's calibration through the one engine ([`super::problem::Problem`]
//! and [`super::schedule`]'s stages): a chain's terms as a row model of two components
//! a row, the sky residual (Δlongitude wrapped · cos latitude, Δlatitude: TPOINT's
//! ΔX = Δh·cos δ); the plain stage and then the components re-weighted by their
//! residual variances (the noise is not stated); the covariance scaled by the residual
//! variance; studentized residuals against the 1 % Bonferroni bound (flagged, not
//! removed); score tests of the terms not fitted; and `--terms auto` as a forward
//! selection by those score tests. The squared loss only: a robust loss is refused.

use super::lm::Termination;
use super::problem::{Probe, Problem, Residuals, RowSet};
use super::schedule::{reweight_axes, run_stage};
use super::{covariance, outliers, CalibrationError, CalibrationSettings, FitStage, Loss};
use crate::chain::{Chain, ChainValues, Pointing, PointingRow, PreparedChain, TermKind};
use nalgebra::{DMatrix, DVector, SMatrix};
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// The most joints a chain fitted to pointing rows may have.
pub const MAX_JOINTS: usize = 3;
/// The most terms such a chain has (four a joint, three each for base and tool).
pub const MAX_TERMS: usize = 4 * MAX_JOINTS + 6;

/// The family-wise rate of `--terms auto`'s score tests (Bonferroni over the candidates).
pub const AUTO_RATE: f64 = 0.01;

/// One row as the engine reads it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Obs {
    q: [f64; MAX_JOINTS],
    joints: usize,
    measured: [f64; 2],
}

/// A pointing log's rows (no sigmas: the components' noise is estimated).
pub(super) struct PointingLog(Vec<Obs>);

impl RowSet<2> for PointingLog {
    type Row = Obs;
    fn len(&self) -> usize {
        self.0.len()
    }
    fn row(&self, i: usize) -> Obs {
        self.0[i]
    }
    fn has_sigmas(&self) -> bool {
        false
    }
    fn sqrt_weights(axis_weight: &[f64; 2], _: &Obs) -> [f64; 2] {
        axis_weight.map(f64::sqrt)
    }
}

/// The chain's terms as the engine's row model (parameters beyond the chain's terms
/// move nothing and are never free).
#[derive(Debug, Clone)]
pub(super) struct ChainRows {
    chain: Chain,
    pointing: Pointing,
}

impl Residuals<MAX_TERMS, 2, PointingLog> for ChainRows {
    /// `None` where the values give no chain (a tilt beyond 90°): every residual NaN.
    type Ready = Option<(PreparedChain, Pointing)>;
    fn ready(&self, v: &[f64; MAX_TERMS]) -> Self::Ready {
        let n = self.chain.terms().len();
        let p = self.chain.prepare(&ChainValues(v[..n].to_vec())).ok()?;
        Some((p, self.pointing))
    }
    fn residual(p: &Self::Ready, o: &Obs) -> [f64; 2] {
        let Some((p, conv)) = p else {
            return [f64::NAN; 2];
        };
        match p.pointing(&o.q[..o.joints]) {
            Ok(pred) => sky(*conv, o.measured, pred),
            Err(_) => [f64::NAN; 2],
        }
    }
    fn residual_jacobian(p: &Self::Ready, o: &Obs) -> ([f64; 2], SMatrix<f64, 2, MAX_TERMS>) {
        let mut j = SMatrix::zeros();
        let Some((p, conv)) = p else {
            return ([f64::NAN; 2], j);
        };
        let Ok((pred, jac)) = p.pointing_jacobian(&o.q[..o.joints]) else {
            return ([f64::NAN; 2], j);
        };
        let c = o.measured[1].cos();
        for k in 0..jac.ncols() {
            j[(0, k)] = jac[(0, k)] * c;
            j[(1, k)] = jac[(1, k)];
        }
        (sky(*conv, o.measured, pred), j)
    }
}

/// The sky residual measured − predicted (rad): (Δlongitude · cos latitude, Δlatitude).
fn sky(conv: Pointing, measured: [f64; 2], pred: [f64; 2]) -> [f64; 2] {
    let d = conv.minus(measured, pred);
    [d[0] * measured[1].cos(), d[1]]
}

/// One fitted term.
#[derive(Debug, Clone, PartialEq)]
pub struct PointingEstimate {
    /// The chain term's name.
    pub name: String,
    /// Its index in [`Chain::terms`].
    pub index: usize,
    /// The estimate (rad, or a ratio for a scale).
    pub value: f64,
    /// Its standard error (same unit), from the covariance scaled by the residual variance.
    pub sigma: f64,
}

/// The score (Lagrange multiplier) test of a term not fitted: χ²(1) under "the term is zero".
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreTest {
    /// The chain term's name.
    pub name: String,
    /// The statistic g²/(s²·(A_jj − A_jF A_FF⁻¹ A_Fj)); `None` where the term is aliased
    /// with the fitted ones on this log (no information left).
    pub statistic: Option<f64>,
    /// Its p-value.
    pub p_value: Option<f64>,
}

/// A pointing log's calibration.
#[derive(Debug, Clone)]
pub struct PointingCalibration {
    /// The fitted terms, in the order asked.
    pub estimates: Vec<PointingEstimate>,
    /// Every chain term's value (the fitted ones at their estimates, the others zero).
    pub values: ChainValues,
    /// The correlation matrix of the estimates.
    pub correlation: DMatrix<f64>,
    /// Each row's sky residual (rad) at the estimates.
    pub residuals: Vec<[f64; 2]>,
    /// Each row's studentized residuals (per component).
    pub studentized: Vec<[f64; 2]>,
    /// The bound |t| of a flagged residual (1 % family-wise, Student's t).
    pub outlier_bound: f64,
    /// Rows (indices) with a residual beyond the bound.
    pub outliers: Vec<usize>,
    /// RMS of the residuals per component (rad).
    pub rms: [f64; 2],
    /// The sky RMS √(Σ(ΔX² + ΔY²)/rows) (rad).
    pub sky_rms: f64,
    /// The components' noise the fit weighted by (rad): their residual standard deviations.
    pub noise: [f64; 2],
    /// Score tests of the chain's other terms.
    pub score_tests: Vec<ScoreTest>,
    /// Solver iterations over both stages.
    pub iterations: u64,
    /// Why the last stage stopped.
    pub termination: Termination,
}

/// Calibrates `chain` (with a pointing convention) on `rows`, fitting the terms `free`
/// (indices into [`Chain::terms`]) with the others held at zero.
///
/// ```
/// use dockcal::calibrate::{calibrate_pointing, CalibrationSettings};
/// use dockcal::chain::{Chain, ChainValues, PointingRow};
/// let c = Chain::german_equatorial();
/// let mut truth = ChainValues::zero(&c);
/// truth.0[c.term_index("ha_bias").unwrap()] = 1e-3;
/// truth.0[c.term_index("dec_bias").unwrap()] = -5e-4;
/// let p = c.prepare(&truth).unwrap();
/// let rows: Vec<PointingRow> = (0..40).map(|i| {
///     let q = vec![(i as f64 * 9.0 - 170.0).to_radians(), ((i % 7) as f64 * 12.0 - 30.0).to_radians()];
///     let m = p.pointing(&q).unwrap();
///     PointingRow { line: i + 2, commanded: q, measured: [m[0], m[1] + 1e-7 * ((i % 3) as f64 - 1.0)] }
/// }).collect();
/// let free = vec![c.term_index("ha_bias").unwrap(), c.term_index("dec_bias").unwrap()];
/// let fit = calibrate_pointing(&c, &rows, &free, &CalibrationSettings::default()).unwrap();
/// assert!((fit.estimates[0].value - 1e-3).abs() < 1e-7, "{:?}", fit.estimates);
/// ```
pub fn calibrate_pointing(
    chain: &Chain,
    rows: &[PointingRow],
    free: &[usize],
    s: &CalibrationSettings,
) -> Result<PointingCalibration, CalibrationError> {
    let (log, model) = prepared(chain, rows, free, s)?;
    let probe = Probe::default();
    let base = [0.0; MAX_TERMS];
    let problem = Problem::new(&log, model, free.to_vec(), base, [1.0; 2], &probe);
    let start = problem.free_of(&base);
    let mut quiet = |_: u64, _: f64| {};
    let run = run_stage(problem, start, s, FitStage::Plain, 0.0, &mut quiet)?;
    let run = reweight_axes(run, s, 0.0, &mut quiet)?;
    let v = run.values();
    let sums = run.problem.sums(&v);
    let a = sums.total_a();
    let g = sums.total_g();
    let k = free.len();
    let af = DMatrix::from_fn(k, k, |i, j| a[(free[i], free[j])]);
    let m = 2.0 * rows.len() as f64;
    if m <= k as f64 || !determined(&af) {
        return Err(aliased(chain, free, &af));
    }
    let ainv = covariance::inverse_normal(&af).ok_or_else(|| aliased(chain, free, &af))?;
    let wss = 2.0 * sums.cost.iter().sum::<f64>();
    let cov = covariance::scaled_by_residual_variance(&ainv, wss, m, k as f64);
    let s2 = wss / (m - k as f64).max(1.0);
    let names = chain.term_names();
    let estimates = free
        .iter()
        .enumerate()
        .map(|(i, &t)| PointingEstimate {
            name: names[t].clone(),
            index: t,
            value: v[t],
            sigma: cov[(i, i)].max(0.0).sqrt(),
        })
        .collect();
    let correlation = DMatrix::from_fn(k, k, |i, j| {
        cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt().max(1e-300)
    });
    let axis_weight = run.problem.axis_weight;
    let ready = run.problem.model.ready(&v);
    let stats = row_stats(&log, &ready, free, &ainv, axis_weight, s2);
    let outlier_bound = outliers::bonferroni_bound(m, Some(m - k as f64));
    let flagged = |t: &[f64; 2]| t.iter().any(|x| x.is_nan() || x.abs() > outlier_bound);
    let n = rows.len() as f64;
    let rss = |c: usize| stats.iter().map(|r| r.0[c] * r.0[c]).sum::<f64>();
    Ok(PointingCalibration {
        estimates,
        values: ChainValues(v[..chain.terms().len()].to_vec()),
        correlation,
        outliers: (0..rows.len()).filter(|&i| flagged(&stats[i].1)).collect(),
        residuals: stats.iter().map(|r| r.0).collect(),
        studentized: stats.iter().map(|r| r.1).collect(),
        outlier_bound,
        rms: [(rss(0) / n).sqrt(), (rss(1) / n).sqrt()],
        sky_rms: ((rss(0) + rss(1)) / n).sqrt(),
        noise: axis_weight.map(|w| 1.0 / w.sqrt()),
        score_tests: score_tests(chain, free, &a, &g, s2),
        iterations: run.iterations,
        termination: run.termination,
    })
}

/// The engine's rows and model, after the checks.
fn prepared(
    chain: &Chain,
    rows: &[PointingRow],
    free: &[usize],
    s: &CalibrationSettings,
) -> Result<(PointingLog, ChainRows), CalibrationError> {
    use crate::settings::Validate;
    s.validate()?;
    let refuse = |message: String| Err(CalibrationError::Pointing(message));
    let Some(pointing) = chain.pointing() else {
        return refuse("the chain has no pointing convention ([rig.tool] pointing)".into());
    };
    if s.loss != Loss::Squared {
        return refuse(format!(
            "a pointing log is fitted with the squared loss only (asked: {}); drop --loss",
            s.loss
        ));
    }
    let nj = chain.joints().len();
    if nj > MAX_JOINTS || chain.terms().len() > MAX_TERMS {
        return refuse(format!(
            "a pointing log's chain may have at most {MAX_JOINTS} joints (this one has {nj})"
        ));
    }
    if free.is_empty() {
        return Err(CalibrationError::NothingToFit);
    }
    if 2 * rows.len() <= free.len() {
        return Err(CalibrationError::TooFewRows {
            rows: rows.len(),
            free: free.len(),
        });
    }
    let mut obs = Vec::with_capacity(rows.len());
    for r in rows {
        if r.commanded.len() != nj {
            return refuse(format!(
                "row at line {}: {} commanded angles for a chain of {nj} joints",
                r.line,
                r.commanded.len()
            ));
        }
        let mut q = [0.0; MAX_JOINTS];
        q[..nj].copy_from_slice(&r.commanded);
        obs.push(Obs {
            q,
            joints: nj,
            measured: r.measured,
        });
    }
    let model = ChainRows {
        chain: chain.clone(),
        pointing,
    };
    Ok((PointingLog(obs), model))
}

/// The refusal of a singular normal matrix: the free terms in its null direction.
/// Relative smallest singular value of the column-scaled Jacobian below which the log
/// cannot separate the free terms (the attitude term fit's rule, `extended::IDENTIFIABLE`).
const DETERMINED: f64 = 1e-4;

/// Whether the normal matrix's column-scaled singular values are all above
/// [`DETERMINED`] of the largest: a rank or conditioning check, so that an aliased or
/// rank-deficient log (two poses repeated, one declination) is refused, not given σ = 0.
fn determined(a: &DMatrix<f64>) -> bool {
    let (sv, _, _) = covariance::scaled_singular_values(a);
    let smax = sv.first().copied().unwrap_or(0.0);
    smax > 0.0 && sv.last().is_some_and(|s| *s > DETERMINED * smax)
}

fn aliased(chain: &Chain, free: &[usize], a: &DMatrix<f64>) -> CalibrationError {
    let d: Vec<f64> = (0..a.nrows())
        .map(|i| a[(i, i)].max(1e-300).sqrt())
        .collect();
    let scaled = DMatrix::from_fn(a.nrows(), a.ncols(), |i, j| a[(i, j)] / (d[i] * d[j]));
    let eig = scaled.symmetric_eigen();
    let imin = eig.eigenvalues.imin();
    let v = eig.eigenvectors.column(imin);
    let names: Vec<String> = (0..free.len())
        .filter(|&i| v[i].abs() > 0.1 || a[(i, i)] <= 0.0)
        .map(|i| chain.term_names()[free[i]].clone())
        .collect();
    CalibrationError::Undetermined(format!(
        "the log cannot determine the terms {} (their normal matrix is singular or nearly so: too few distinct poses, or poses that alias them); measure more poses or fit fewer terms",
        names.join(", ")
    ))
}

/// Per row: the sky residual (rad) and the studentized residuals u/(s·√(1 − h)).
fn row_stats(
    log: &PointingLog,
    ready: &<ChainRows as Residuals<MAX_TERMS, 2, PointingLog>>::Ready,
    free: &[usize],
    ainv: &DMatrix<f64>,
    axis_weight: [f64; 2],
    s2: f64,
) -> Vec<([f64; 2], [f64; 2])> {
    let sw = axis_weight.map(f64::sqrt);
    log.0
        .iter()
        .map(|o| {
            let (r, j) = ChainRows::residual_jacobian(ready, o);
            let t = std::array::from_fn(|c| {
                let x = DVector::from_fn(free.len(), |i, _| j[(c, free[i])] * sw[c]);
                let h = (x.transpose() * ainv * &x)[(0, 0)];
                r[c] * sw[c] / (s2 * (1.0 - h).max(1e-6)).sqrt().max(1e-300)
            });
            (r, t)
        })
        .collect()
}

/// Score tests of every chain term not in `free` that moves the direction, from the
/// full sums A = JᵀWJ, g = JᵀWr at the estimates (`s2` the residual variance).
fn score_tests(
    chain: &Chain,
    free: &[usize],
    a: &SMatrix<f64, MAX_TERMS, MAX_TERMS>,
    g: &nalgebra::SVector<f64, MAX_TERMS>,
    s2: f64,
) -> Vec<ScoreTest> {
    let k = free.len();
    let af = DMatrix::from_fn(k, k, |i, j| a[(free[i], free[j])]);
    let Some(afi) = covariance::inverse_normal(&af) else {
        return Vec::new();
    };
    let chi = ChiSquared::new(1.0).ok();
    (0..chain.terms().len())
        .filter(|t| !free.contains(t) && a[(*t, *t)] > 0.0)
        .map(|t| {
            let c = DVector::from_fn(k, |i, _| a[(free[i], t)]);
            let info = a[(t, t)] - (c.transpose() * &afi * &c)[(0, 0)];
            let statistic = (info > 1e-9 * a[(t, t)]).then(|| g[t] * g[t] / (s2 * info));
            ScoreTest {
                name: chain.term_names()[t].clone(),
                statistic,
                p_value: statistic.and_then(|x| chi.map(|d| d.sf(x))),
            }
        })
        .collect()
}

/// `--terms auto` on a pointing log: from the joints' zero biases, adds the term with
/// the largest score statistic while its p-value is below [`AUTO_RATE`] over the
/// candidates left (Bonferroni), refitting after each; the fit of the last set and the
/// terms chosen, in order.
///
/// ```
/// use dockcal::calibrate::{select_pointing_terms, CalibrationSettings};
/// use dockcal::chain::{Chain, ChainValues, PointingRow};
/// let c = Chain::german_equatorial();
/// let mut truth = ChainValues::zero(&c);
/// truth.0[c.term_index("tool_z").unwrap()] = 2e-3;
/// let p = c.prepare(&truth).unwrap();
/// let rows: Vec<PointingRow> = (0..60).map(|i| {
///     let q = vec![(i as f64 * 6.0 - 170.0).to_radians(), ((i % 9) as f64 * 15.0 - 40.0).to_radians()];
///     let m = p.pointing(&q).unwrap();
///     let e = 1e-6 * (((i * 7919) % 13) as f64 - 6.0);
///     PointingRow { line: i + 2, commanded: q, measured: [m[0] + e, m[1] - e] }
/// }).collect();
/// let (fit, _) = select_pointing_terms(&c, &rows, &CalibrationSettings::default()).unwrap();
/// assert!(fit.estimates.iter().any(|e| e.name == "tool_z"), "{:?}", fit.estimates);
/// ```
pub fn select_pointing_terms(
    chain: &Chain,
    rows: &[PointingRow],
    s: &CalibrationSettings,
) -> Result<(PointingCalibration, Vec<String>), CalibrationError> {
    let mut free: Vec<usize> = chain
        .terms()
        .iter()
        .enumerate()
        .filter(|(_, t)| matches!(t, TermKind::Bias(_)))
        .map(|(i, _)| i)
        .collect();
    let a0 = first_order_normal(chain, rows)?;
    let mut last: Option<PointingCalibration> = None;
    loop {
        let fit = match (calibrate_pointing(chain, rows, &free, s), last.take()) {
            (Ok(fit), _) => fit,
            // The term just added leaves the log unable to determine the set: keep the last.
            (Err(CalibrationError::Undetermined(_)), Some(prev)) => {
                free.pop();
                let names = free.iter().map(|&i| chain.term_names()[i].clone());
                return Ok((prev, names.collect()));
            }
            (Err(e), _) => return Err(e),
        };
        let tested: Vec<&ScoreTest> = fit
            .score_tests
            .iter()
            .filter(|t| t.statistic.is_some())
            .filter(|t| {
                chain
                    .term_index(&t.name)
                    .is_some_and(|i| separable(&a0, &free, i))
            })
            .collect();
        let best = tested.iter().max_by(|a, b| {
            a.statistic
                .partial_cmp(&b.statistic)
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        let add = best.filter(|t| {
            t.p_value
                .is_some_and(|p| p < AUTO_RATE / tested.len() as f64)
                && 2 * rows.len() > free.len() + 1
        });
        match add.and_then(|t| chain.term_index(&t.name)) {
            Some(i) => {
                free.push(i);
                last = Some(fit);
            }
            None => {
                let names = free
                    .iter()
                    .map(|&i| chain.term_names()[i].clone())
                    .collect();
                return Ok((fit, names));
            }
        }
    }
}

/// Conditional information below this fraction of a term's own marks it as aliased with
/// the fitted ones to first order (|correlation| above 1 − 5e-9).
const FIRST_ORDER_ALIAS: f64 = 1e-8;

/// JᵀJ of the sky residuals over every chain term at zero values (first order) on
/// the log's rows: what tells a term the chain itself aliases from one the data cannot
/// separate.
fn first_order_normal(
    chain: &Chain,
    rows: &[PointingRow],
) -> Result<DMatrix<f64>, CalibrationError> {
    let p = chain
        .prepare(&ChainValues::zero(chain))
        .map_err(|e| CalibrationError::Pointing(e.to_string()))?;
    let n = chain.terms().len();
    let mut a = DMatrix::zeros(n, n);
    for r in rows {
        let Ok((_, mut j)) = p.pointing_jacobian(&r.commanded) else {
            continue;
        };
        let c = r.measured[1].cos();
        for k in 0..n {
            j[(0, k)] *= c;
        }
        a += j.transpose() * &j;
    }
    Ok(a)
}

/// Whether term `t` adds information to `free` in `a` (to [`FIRST_ORDER_ALIAS`]).
fn separable(a: &DMatrix<f64>, free: &[usize], t: usize) -> bool {
    let k = free.len();
    let af = DMatrix::from_fn(k, k, |i, j| a[(free[i], free[j])]);
    let Some(afi) = covariance::inverse_normal(&af) else {
        return false;
    };
    let c = DVector::from_fn(k, |i, _| a[(free[i], t)]);
    let info = a[(t, t)] - (c.transpose() * &afi * &c)[(0, 0)];
    a[(t, t)] > 0.0 && info > FIRST_ORDER_ALIAS * a[(t, t)]
}
