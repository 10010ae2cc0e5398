//! Calibration: fit δ₁, δ₂, Δψ, Δθ, Δφ to a rig log by weighted nonlinear
//! least squares, with honest uncertainties, and refuse what the log cannot
//! determine.
//!
//! The fit is Levenberg–Marquardt ([`lm::LevenbergMarquardt`], an argmin
//! `Solver`) with the model's analytic Jacobian. Each evaluation streams over
//! the rows in parallel and accumulates JᵀWJ and JᵀWr; the 3N×5 Jacobian is
//! never stored.
//!
//! Weights. A log with sigma columns is weighted by them, taken as absolute,
//! and checked by χ². A log without is first fitted with equal weights; the
//! per-axis residual variances then weight a second fit, and the covariance
//! is scaled by the residual variance. With a robust loss (Huber, Cauchy),
//! the residuals are scaled per axis by 1.4826·MAD and reweighted
//! iteratively.
//!
//! ```
//! use dockcal::calibrate::{calibrate, CalibrationSettings};
//! use dockcal::rig::Measurement;
//! use dockcal::model::{JointAngles, ModelKind, RigParams};
//! let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
//! let mut rows = Vec::new();
//! for i in 0..=5 { for j in 0..=5 { for k in 0..=1 {
//!     let cmd = JointAngles::from_deg(2.0 * i as f64, 2.0 * j as f64, 10.0 * k as f64);
//!     rows.push(Measurement { line: 0, cmd, att: ModelKind::Exact.attitude(&truth, &cmd), sigma: None });
//! }}}
//! let rep = calibrate(&rows, &CalibrationSettings::default()).unwrap();
//! assert!((rep.params.delta1_arcsec() - 25.0).abs() < 1e-6);
//! ```

pub mod extended;
pub mod lm;
mod report;
mod settings;
pub mod validate;

pub use settings::{CalibrationSettings, FitStage, Loss};

pub use crate::model::AxisValues;
pub use crate::rig::{CalibrationStatus as Status, ParamEstimate, Parameters};
pub use lm::Termination;
pub use report::CovarianceMethod;
pub use report::{
    t95, AxisChi2, CalibrationReport, Chi2Check, Identifiability, LackOfFit, NoiseSource, Outlier,
    ReportError, ResidualRow, Weighting,
};

use crate::model::{ModelKind, Param, PreparedModel, RigParams};
use crate::rig::{LogRows, Measurement};
use crate::settings::Validate;
use crate::terms::{TermChoice, TermSet};
use argmin::core::{Executor, State};
use lm::{LeastSquares, LevenbergMarquardt, LmSettings, NormalEquations};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use rayon::prelude::*;

/// What can stop a calibration.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// A setting refused (section `calibration`, or `instrument` for the stated noise).
    #[error(transparent)]
    Setting(#[from] crate::settings::SettingError),
    /// Some rows of the log give sigmas and some do not.
    #[error("calibration settings: some rows give sigmas and some do not ({with} with, {without} without)")]
    MixedSigmas {
        /// Rows with sigmas.
        with: usize,
        /// Rows without.
        without: usize,
    },
    /// Nothing to fit.
    #[error("the log has {rows} row(s), {} residuals: too few to fit {free} free parameters", 3 * rows)]
    TooFewRows {
        /// Rows.
        rows: usize,
        /// Free parameters.
        free: usize,
    },
    /// Every parameter is fixed.
    #[error("every parameter is fixed: nothing to fit")]
    NothingToFit,
    /// Terms beyond the paper's five asked of the closed form.
    #[error("--model closed fits the paper's five terms only; the terms {terms} need --model exact (the measured chain)")]
    ClosedFormTerms {
        /// The terms asked for.
        terms: String,
    },
    /// The per-row statistics of the report do not fit in memory.
    #[error("the log's {rows} rows need {bytes} more bytes for the residual statistics than can be allocated; split the log or fit on a machine with more memory")]
    OutOfMemory {
        /// Rows.
        rows: usize,
        /// Bytes asked for.
        bytes: usize,
    },
    /// The solver failed in one stage of the fit.
    #[error("the least-squares solver failed in the {stage} stage: {message}")]
    Solver {
        /// The stage that failed.
        stage: FitStage,
        /// What went wrong (argmin's message, or what was missing).
        message: String,
    },
}

/// The weighted least-squares problem of one log.
struct LogProblem<'a> {
    rows: &'a LogRows,
    model: ModelKind,
    free: Vec<usize>,
    base: [f64; 5],
    /// Weight per axis (1/σ²) where the rows give no sigmas.
    axis_weight: [f64; 3],
    /// Robust loss and its per-axis scales (in normalised units).
    loss: Loss,
    scale: [f64; 3],
    /// Last sums (squared loss without sigmas only).
    cache: std::sync::Mutex<Option<SumsCache>>,
    /// What the solver's run has seen, to form only the cost at a trial it will reject.
    trials: std::sync::Mutex<Trials>,
    /// Where the solver steps by the Hessian ([`Loss::newton`]): the IRLS matrix
    /// at the last point it accepted, for the report.
    irls: std::sync::Mutex<Option<(DVector<f64>, DMatrix<f64>)>>,
}

#[cfg(test)]
thread_local! {
    /// Tests: never form the cost first (on this thread).
    static NEVER_COST_FIRST: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// Tests: the final-step tolerance of the stages that take one, and whether a
    /// long log starts from its sample's fit (on this thread).
    static FIT_OVERRIDE: std::cell::Cell<Option<(f64, bool)>> = const { std::cell::Cell::new(None) };
}

/// The solver's run as [`LogProblem::normal_equations`] sees it. Levenberg–Marquardt
/// ([`lm::LevenbergMarquardt`]) accepts a trial point when its normal equations are
/// finite and its cost is at most the current point's, and otherwise uses nothing of
/// it but the cost; so where a rejection is likely (after a rejection, and in the
/// re-weighted stage, which starts at the optimum of a problem with the same
/// minimiser up to rounding), the cost is formed first, in a pass without the
/// Jacobian, and the normal equations only when the trial will be accepted. The
/// solver sees the same numbers either way.
#[derive(Debug, Clone, Copy, Default)]
struct Trials {
    /// The cost at the solver's current point (`None` before its first evaluation).
    current: Option<f64>,
    /// Whether to form the cost first at the next trial.
    cost_first: bool,
}

/// Sums over rows, per attitude axis: the full 5×5 normal equations (IRLS
/// weights ω), the objective, and under Huber's loss the Gauss–Newton
/// Hessian Σψ′·J̃J̃ᵀ of the objective (see [`Loss::newton`]).
#[derive(Clone, Copy)]
struct Sums {
    a: [SMatrix<f64, 5, 5>; 3],
    g: [SVector<f64, 5>; 3],
    cost: [f64; 3],
    hessian: [SMatrix<f64, 5, 5>; 3],
}

impl Sums {
    fn zero() -> Self {
        Self {
            a: [SMatrix::zeros(); 3],
            g: [SVector::zeros(); 3],
            cost: [0.0; 3],
            hessian: [SMatrix::zeros(); 3],
        }
    }
    fn add(mut self, o: Sums) -> Sums {
        for k in 0..3 {
            self.a[k] += o.a[k];
            self.g[k] += o.g[k];
            self.cost[k] += o.cost[k];
            self.hessian[k] += o.hessian[k];
        }
        self
    }
    /// The sums with every axis' weight multiplied by `f[k]` (valid for the squared loss).
    fn reweighted(&self, f: [f64; 3]) -> Sums {
        let mut s = *self;
        for k in 0..3 {
            s.a[k] *= f[k];
            s.g[k] *= f[k];
            s.cost[k] *= f[k];
            s.hessian[k] *= f[k];
        }
        s
    }
}

/// The last sums formed, to re-weight axes without another pass over the rows.
#[derive(Clone)]
struct SumsCache {
    p: DVector<f64>,
    axis_weight: [f64; 3],
    sums: Sums,
}

const CHUNK: usize = 4096;

/// Maps each fixed chunk of [`CHUNK`] rows (its range of row indices, of `n`)
/// in parallel and folds the results in chunk order: the same sums whatever
/// the threads do.
fn fold_chunks<T: Send>(
    n: usize,
    map: impl Fn(std::ops::Range<usize>) -> T + Sync,
    zero: T,
    add: impl Fn(T, T) -> T,
) -> T {
    let parts: Vec<T> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| map(c * CHUNK..((c + 1) * CHUNK).min(n)))
        .collect();
    parts.into_iter().fold(zero, add)
}

/// Adds w·x·xᵀ to the upper triangle of `a` (element (i, j), i ≤ j, gets
/// (w·xᵢ)·xⱼ): a third fewer products than the full outer product, and no
/// temporaries. [`mirror_upper`] fills the lower triangle once the sums are done.
#[inline(always)]
fn add_outer_upper(a: &mut SMatrix<f64, 5, 5>, x: &[f64; 5], w: f64) {
    let wx: [f64; 5] = std::array::from_fn(|i| w * x[i]);
    let a = a.as_mut_slice();
    for j in 0..5 {
        for i in 0..=j {
            a[i + 5 * j] += wx[i] * x[j];
        }
    }
}

/// The largest component, in standard errors, of the Gauss–Newton step
/// `ainv · g` (`ainv` the inverse of JᵀWJ, `g` the gradient JᵀWr, `s2` the
/// variance scale of the covariance `ainv · s2`): how far a point is from the
/// optimum of its normal equations. Not a number when any component is (a
/// final step whose confirmation must then fail; `f64::max` would drop it).
fn step_in_sigmas(ainv: &DMatrix<f64>, g: &DVector<f64>, s2: f64) -> f64 {
    let step = ainv * g;
    (0..step.len())
        .map(|i| step[i].abs() / (ainv[(i, i)] * s2).sqrt().max(1e-300))
        .fold(0.0, |a: f64, b| {
            if a.is_nan() || b.is_nan() {
                f64::NAN
            } else {
                a.max(b)
            }
        })
}

/// Copies the upper triangle of `a` onto its lower one.
fn mirror_upper(a: &mut SMatrix<f64, 5, 5>) {
    for j in 0..5 {
        for i in 0..j {
            a[(j, i)] = a[(i, j)];
        }
    }
}

impl LogProblem<'_> {
    fn params(&self, p: &DVector<f64>) -> RigParams {
        let mut a = self.base;
        for (k, &i) in self.free.iter().enumerate() {
            a[i] = p[k];
        }
        RigParams::from_array(a)
    }

    /// √w per axis for a row.
    fn sqrt_w(&self, m: &Measurement) -> [f64; 3] {
        match m.sigma {
            Some(s) => [1.0 / s[0], 1.0 / s[1], 1.0 / s[2]],
            None => self.axis_weight.map(f64::sqrt),
        }
    }

    /// Residuals y − f (rad) of a row at the prepared model's parameters, with the Jacobian.
    #[inline(always)]
    fn residual(&self, pm: &PreparedModel, m: &Measurement) -> ([f64; 3], SMatrix<f64, 3, 5>) {
        let (att, jac) = pm.attitude_jacobian(&m.cmd);
        (m.att.minus(&att), jac.params)
    }

    fn sums(&self, p: &RigParams) -> Sums {
        let tuning = self.loss.tuning();
        let newton = self.loss.newton();
        let p = &self.model.prepare(p);
        let mut sums = fold_chunks(
            self.rows.len(),
            |chunk| {
                let mut s = Sums::zero();
                for m in chunk.map(|i| self.rows.get(i)) {
                    let (r, j) = self.residual(p, &m);
                    let sw = self.sqrt_w(&m);
                    for k in 0..3 {
                        let u = r[k] * sw[k];
                        let c = tuning * self.scale[k];
                        let (rho, omega) = self.loss.rho_weight(u, c);
                        s.cost[k] += 0.5 * rho;
                        let jr: [f64; 5] = std::array::from_fn(|i| j[(k, i)] * sw[k]);
                        add_outer_upper(&mut s.a[k], &jr, omega);
                        for (g, x) in s.g[k].iter_mut().zip(&jr) {
                            *g += x * (omega * u);
                        }
                        if newton {
                            add_outer_upper(&mut s.hessian[k], &jr, self.loss.psi_slope(u, c));
                        }
                    }
                }
                s
            },
            Sums::zero(),
            Sums::add,
        );
        for a in sums.a.iter_mut().chain(&mut sums.hessian) {
            mirror_upper(a);
        }
        sums
    }

    /// The objective at `p`, as [`LogProblem::sums`] forms it (the same terms, added in
    /// the same order: the same bits), without the Jacobian.
    fn cost(&self, p: &RigParams) -> f64 {
        let tuning = self.loss.tuning();
        let pm = &self.model.prepare(p);
        let cost = fold_chunks(
            self.rows.len(),
            |chunk| {
                let mut cost = [0.0f64; 3];
                for m in chunk.map(|i| self.rows.get(i)) {
                    let r = m.att.minus(&pm.attitude(&m.cmd));
                    let sw = self.sqrt_w(&m);
                    for k in 0..3 {
                        let u = r[k] * sw[k];
                        cost[k] += 0.5 * self.loss.rho_weight(u, tuning * self.scale[k]).0;
                    }
                }
                cost
            },
            [0.0; 3],
            |a, b| std::array::from_fn(|k| a[k] + b[k]),
        );
        cost.iter().sum()
    }

    /// Whether axis re-weighting can reuse earlier sums.
    fn reweightable(&self) -> bool {
        self.loss == Loss::Squared && !self.rows.has_sigmas()
    }

    /// The sums at free parameters `p`, from the cache when only the axis weights changed.
    fn sums_at(&self, p: &DVector<f64>) -> Sums {
        if self.reweightable()
            && let Some(c) = self.cache.lock().ok().and_then(|g| g.clone())
            && c.p == *p
        {
            return c.sums.reweighted(std::array::from_fn(|k| {
                self.axis_weight[k] / c.axis_weight[k]
            }));
        }
        let s = self.sums(&self.params(p));
        if self.reweightable()
            && let Ok(mut g) = self.cache.lock()
        {
            *g = Some(SumsCache {
                p: p.clone(),
                axis_weight: self.axis_weight,
                sums: s,
            });
        }
        s
    }

    /// Normalised residuals u = r·√w per axis, at `p`.
    fn normalised_residuals(&self, p: &RigParams) -> [Vec<f64>; 3] {
        let pm = &self.model.prepare(p);
        let n = self.rows.len();
        let mut u: [Vec<f64>; 3] = std::array::from_fn(|_| vec![0.0; n]);
        let [u0, u1, u2] = &mut u;
        u0.par_chunks_mut(CHUNK)
            .zip(u1.par_chunks_mut(CHUNK))
            .zip(u2.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, ((a, b), d))| {
                for (k, ((a, b), d)) in a.iter_mut().zip(b).zip(d).enumerate() {
                    let m = self.rows.get(c * CHUNK + k);
                    let r = m.att.minus(&pm.attitude(&m.cmd));
                    let sw = self.sqrt_w(&m);
                    (*a, *b, *d) = (r[0] * sw[0], r[1] * sw[1], r[2] * sw[2]);
                }
            });
        u
    }
}

impl LeastSquares for LogProblem<'_> {
    fn normal_equations(&self, p: &DVector<f64>) -> Result<NormalEquations, argmin::core::Error> {
        let mut trials = self.trials.lock().map(|t| *t).unwrap_or_default();
        let n = self.free.len();
        #[cfg(test)]
        if NEVER_COST_FIRST.with(|f| f.get()) {
            trials.cost_first = false;
        }
        if let (Some(cur), true) = (trials.current, trials.cost_first) {
            let cost = self.cost(&self.params(p));
            if !(cost.is_finite() && cur - cost >= 0.0) {
                // Rejected: the solver uses only the cost. (A rejected trial's full sums
                // would have replaced the cache; it holds nothing at this point either.)
                if let Ok(mut g) = self.cache.lock() {
                    *g = None;
                }
                return Ok(NormalEquations {
                    jtwj: DMatrix::zeros(n, n),
                    jtwr: DVector::zeros(n),
                    cost,
                });
            }
        }
        let (ne, irls) = self.full_normal_equations(p);
        let accepted = trials
            .current
            .is_none_or(|cur| lm::all_finite(&ne) && cur - ne.cost >= 0.0);
        if accepted {
            trials.current = Some(ne.cost);
            if let (Some(m), Ok(mut g)) = (irls, self.irls.lock()) {
                *g = Some((p.clone(), m));
            }
        }
        trials.cost_first = !accepted;
        if let Ok(mut t) = self.trials.lock() {
            *t = trials;
        }
        Ok(ne)
    }
}

impl LogProblem<'_> {
    /// The normal equations at free parameters `p`; where the solver steps by
    /// the Hessian ([`Loss::newton`]) their matrix is it, and the IRLS matrix
    /// comes beside.
    fn full_normal_equations(&self, p: &DVector<f64>) -> (NormalEquations, Option<DMatrix<f64>>) {
        let s = self.sums_at(p);
        let n = self.free.len();
        let pick = |m: [SMatrix<f64, 5, 5>; 3]| {
            let a = m[0] + m[1] + m[2];
            DMatrix::from_fn(n, n, |i, j| a[(self.free[i], self.free[j])])
        };
        let g = s.g[0] + s.g[1] + s.g[2];
        let irls = pick(s.a);
        let hessian = self.loss.newton().then(|| pick(s.hessian));
        // The Hessian only while it keeps every direction (ψ′ = 0 on most rows
        // would leave it near singular): else IRLS.
        let hessian = hessian.filter(|h| (0..n).all(|i| h[(i, i)] >= 1e-3 * irls[(i, i)]));
        let ne = |jtwj| NormalEquations {
            jtwj,
            jtwr: DVector::from_fn(n, |i, _| g[self.free[i]]),
            cost: s.cost.iter().sum(),
        };
        match hessian {
            Some(h) => (ne(h), Some(irls)),
            None => (ne(irls), None),
        }
    }
}

/// 1.4826 × the median absolute deviation from the median.
fn mad_scale(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let med = *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    for x in v.iter_mut() {
        *x = (*x - med).abs();
    }
    1.4826 * *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
}

/// [`mad_scale`] of the values `f(0)`, …, `f(n − 1)`, without a copy of them
/// (the same value: the same order statistics, by [`kth_smallest`]).
#[cfg(test)]
fn mad_scale_of(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    mad_scales_of(n, |i| [f(i)])[0]
}

/// [`mad_scale_of`] of each of `A` series at once, `f(i)[a]` the `i`-th value of
/// series `a`: two passes over the values in all, whatever `A`.
fn mad_scales_of<const A: usize>(n: usize, f: impl Fn(usize) -> [f64; A] + Sync) -> [f64; A] {
    if n == 0 {
        return [0.0; A];
    }
    let mid = n / 2;
    let med = kth_smallest_each(n, mid, &f);
    let dev = |i| {
        let x = f(i);
        std::array::from_fn(|a| (x[a] - med[a]).abs())
    };
    kth_smallest_each(n, mid, dev).map(|m| 1.4826 * m)
}

/// The key whose unsigned order is [`f64::total_cmp`]'s.
fn total_key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 {
        !b
    } else {
        b | (1 << 63)
    }
}

/// The `k`-th smallest (from 0, by [`f64::total_cmp`]) of `f(0)`, …, `f(n − 1)`, the
/// value `select_nth_unstable_by(k, total_cmp)` gives on a copy (see [`kth_smallest_each`]).
#[cfg(test)]
fn kth_smallest(n: usize, k: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    kth_smallest_each(n, k, |i| [f(i)])[0]
}

/// The `k`-th smallest (from 0, by [`f64::total_cmp`]) of each of `A` series,
/// `f(i)[a]` the `i`-th value of series `a`: for each, the value
/// `select_nth_unstable_by(k, total_cmp)` gives on a copy, without a copy of
/// them all. A sorted sample of every (n / 16384)-th value brackets it (six
/// standard deviations of its binomial sample rank either side), one parallel pass counts
/// the values below each series' bracket and copies those inside, and the copies
/// are selected; where a bracket misses (a log in an adverse order), by
/// [`kth_smallest_hist`]. The same value either way, whatever the threads do.
fn kth_smallest_each<const A: usize>(
    n: usize,
    k: usize,
    f: impl Fn(usize) -> [f64; A] + Sync,
) -> [f64; A] {
    const SAMPLE: usize = 1 << 14;
    if n <= 4 * SAMPLE {
        let all: Vec<[f64; A]> = (0..n).map(&f).collect();
        return std::array::from_fn(|a| {
            let mut v: Vec<f64> = all.iter().map(|x| x[a]).collect();
            *v.select_nth_unstable_by(k, f64::total_cmp).1
        });
    }
    let bracket = sample_brackets(n, k, SAMPLE, &f);
    let (below, mut inside) = count_in_brackets(n, &bracket, &f);
    std::array::from_fn(|a| {
        if below[a] <= k && k - below[a] < inside[a].len() {
            *inside[a]
                .select_nth_unstable_by(k - below[a], f64::total_cmp)
                .1
        } else {
            kth_smallest_hist(n, k, |i| f(i)[a])
        }
    })
}

/// Each series' bracket `[lo, hi]` of [`total_key`]s around its `k`-th smallest
/// of `n`, from a sorted sample of `sample` values every `n / sample` rows.
fn sample_brackets<const A: usize>(
    n: usize,
    k: usize,
    sample: usize,
    f: impl Fn(usize) -> [f64; A],
) -> [(u64, u64); A] {
    let stride = n / sample;
    let mut keys: [Vec<u64>; A] = std::array::from_fn(|_| Vec::with_capacity(sample));
    for i in 0..sample {
        let x = f(i * stride);
        for (ks, v) in keys.iter_mut().zip(x) {
            ks.push(total_key(v));
        }
    }
    let q = k as f64 / n as f64;
    let at = (q * sample as f64) as usize;
    // Six standard deviations of the sample rank of the wanted value (binomial).
    let half = (6.0 * (sample as f64 * q * (1.0 - q)).sqrt()).ceil() as usize + 1;
    keys.map(|mut ks| {
        ks.sort_unstable();
        let lo = if at < half { 0 } else { ks[at - half] };
        (lo, ks.get(at + half).copied().unwrap_or(u64::MAX))
    })
}

/// Per series, how many values fall below its bracket, and a copy of those inside.
fn count_in_brackets<const A: usize>(
    n: usize,
    bracket: &[(u64, u64); A],
    f: impl Fn(usize) -> [f64; A] + Sync,
) -> ([usize; A], [Vec<f64>; A]) {
    let empty = || ([0usize; A], std::array::from_fn(|_| Vec::new()));
    (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .fold(empty, |(mut below, mut inside), c| {
            for i in c * CHUNK..n.min((c + 1) * CHUNK) {
                let x = f(i);
                for a in 0..A {
                    let key = total_key(x[a]);
                    if key < bracket[a].0 {
                        below[a] += 1;
                    } else if key <= bracket[a].1 {
                        inside[a].push(x[a]);
                    }
                }
            }
            (below, inside)
        })
        .reduce(empty, |(mut b, mut u), (c, v)| {
            for a in 0..A {
                b[a] += c[a];
                u[a].extend_from_slice(&v[a]);
            }
            (b, u)
        })
}

/// [`kth_smallest`] by histograms: a histogram of the next 16 bits of the values'
/// [`total_key`]s finds the bucket that holds the `k`-th, and once a bucket holds
/// at most a 32nd of the values they are copied and selected.
fn kth_smallest_hist(n: usize, k: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let limit = (n / 32).max(4096);
    let (mut prefix, mut bits, mut k) = (0u64, 0u32, k);
    loop {
        let in_prefix = |key: u64| bits == 0 || key >> (64 - bits) == prefix;
        // Counts, in parallel (integers: the same whatever the split).
        let hist = (0..n)
            .into_par_iter()
            .with_min_len(1 << 16)
            .fold(
                || vec![0usize; 1 << 16],
                |mut h, i| {
                    let key = total_key(f(i));
                    if in_prefix(key) {
                        h[((key >> (48 - bits)) & 0xffff) as usize] += 1;
                    }
                    h
                },
            )
            .reduce(
                || vec![0usize; 1 << 16],
                |mut a, b| {
                    a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                    a
                },
            );
        let (mut b, mut before) = (0usize, 0usize);
        while before + hist[b] <= k {
            before += hist[b];
            b += 1;
        }
        k -= before;
        prefix = (prefix << 16) | b as u64;
        bits += 16;
        if hist[b] <= limit || bits == 64 {
            let mut v: Vec<f64> = (0..n)
                .into_par_iter()
                .map(&f)
                .filter(|&x| total_key(x) >> (64 - bits) == prefix)
                .collect();
            return *v.select_nth_unstable_by(k, f64::total_cmp).1;
        }
    }
}

/// One Levenberg–Marquardt run's outcome.
struct LmRun<'a> {
    /// The free parameters at the solution.
    p: DVector<f64>,
    iterations: u64,
    termination: Termination,
    normal: NormalEquations,
    /// Where `normal` was formed: `p`, or the start of a final step.
    normal_at: DVector<f64>,
    /// The problem, handed back for the next stage.
    problem: LogProblem<'a>,
}

/// One stage's Levenberg–Marquardt run from `start`. With `final_steps`, the
/// plain and axis-weight stages may end with an unevaluated final step
/// ([`FINAL_STEP_TOL`]; the report's pass evaluates its end and confirms it);
/// the robust rounds, whose weights follow the residuals, evaluate every step.
fn run_lm<'a>(
    problem: LogProblem<'a>,
    start: DVector<f64>,
    s: &CalibrationSettings,
    stage: FitStage,
    final_steps: bool,
    observer: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a>, CalibrationError> {
    let final_step = match stage {
        FitStage::Plain | FitStage::AxisWeights if final_steps => FINAL_STEP_TOL,
        _ => 0.0,
    };
    #[cfg(test)]
    let final_step = match FIT_OVERRIDE.with(|o| o.get()) {
        Some((tol, _)) if final_step > 0.0 => tol,
        _ => final_step,
    };
    let fail = |message: String| CalibrationError::Solver { stage, message };
    let mut problem = problem;
    problem.trials = std::sync::Mutex::new(Trials {
        current: None,
        cost_first: stage == FitStage::AxisWeights,
    });
    let lm = LevenbergMarquardt::new(s.lm).with_final_step(final_step);
    let mut res = Executor::new(problem, lm)
        .configure(|st| st.param(start).max_iters(s.max_iterations))
        .run()
        .map_err(|e| fail(e.to_string()))?;
    let state = res.state();
    let iterations = state.get_iter();
    let termination = Termination::from_argmin(state.get_termination_reason(), res.solver().exit());
    let p = state
        .get_param()
        .cloned()
        .ok_or_else(|| fail("no solution".into()))?;
    observer(iterations, state.get_cost());
    let mut normal = res
        .solver()
        .normal_equations()
        .cloned()
        .ok_or_else(|| fail("no normal equations at the solution".into()))?;
    let normal_at = res
        .solver()
        .normal_equations_at()
        .cloned()
        .unwrap_or_else(|| p.clone());
    let problem = res
        .problem
        .take_problem()
        .ok_or_else(|| fail("the problem was lost".into()))?;
    // The solver stepped by the Hessian: the report takes the IRLS matrix.
    if let Some((q, irls)) = problem.irls.lock().ok().and_then(|mut g| g.take())
        && q == p
    {
        normal.jtwj = irls;
    }
    Ok(LmRun {
        p,
        iterations,
        termination,
        normal,
        normal_at,
        problem,
    })
}

/// The final-step tolerance of the plain and axis-weight stages (in the units of
/// `lm.step_tol`, about (step / σ) / √(3·rows)): on this rig's nearly linear
/// model such a step lands within about 1e-4 σ of its end's optimum, and the
/// report's pass confirms it ([`FINAL_STEP_CHECK`]). It admits the one step
/// from a long log's sample optimum ([`warm_start`]), about 2e-2.
const FINAL_STEP_TOL: f64 = 5e-2;

/// The largest Gauss–Newton step (in standard errors) left at the end of an
/// unevaluated final step, as the report's pass finds it, for the fit to stand;
/// above it the fit goes on from there with every step evaluated.
const FINAL_STEP_CHECK: f64 = 1e-3;

/// Fits the rig parameters to `rows` and reports estimates, uncertainties,
/// identifiability, residuals and outliers.
///
/// When the log cannot determine a direction of the parameters, the report's
/// [`CalibrationReport::is_determined`] is false and its
/// `identifiability.undetermined` says why in plain words: such a report must
/// not be used as a calibration.
pub fn calibrate(
    rows: &[Measurement],
    s: &CalibrationSettings,
) -> Result<CalibrationReport, CalibrationError> {
    calibrate_rows_observed(&LogRows::from(rows), s, &mut |_, _| {})
}

/// [`calibrate`] of rows stored compactly ([`LogRows`], as
/// [`crate::io::log::read_log_rows`] reads them): the same report, in about
/// half the memory.
///
/// ```
/// use dockcal::calibrate::{calibrate, calibrate_rows, CalibrationSettings};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// use dockcal::rig::{LogRows, Measurement};
/// let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let rows: Vec<Measurement> = (0..36).map(|i| {
///     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
///     Measurement { line: i + 2, cmd, att: ModelKind::Exact.attitude(&truth, &cmd), sigma: None }
/// }).collect();
/// let s = CalibrationSettings::default();
/// let rep = calibrate_rows(&LogRows::from(&rows[..]), &s).unwrap();
/// assert_eq!(rep.to_json(), calibrate(&rows, &s).unwrap().to_json());
/// ```
pub fn calibrate_rows(
    rows: &LogRows,
    s: &CalibrationSettings,
) -> Result<CalibrationReport, CalibrationError> {
    calibrate_rows_observed(rows, s, &mut |_, _| {})
}

/// What a log and the settings leave to fit.
struct Setup {
    /// Every parameter's starting value, fixed ones at their value (rad).
    base: [f64; 5],
    /// Indices of the free parameters.
    free: Vec<usize>,
    /// Whether the rows give sigmas.
    has_sigma: bool,
}

/// Checks the settings against the rows and lays out the free parameters.
fn setup(rows: &LogRows, s: &CalibrationSettings) -> Result<Setup, CalibrationError> {
    s.validate()?;
    let mut base = s.initial.to_array();
    for (k, f) in s.fixed.iter().enumerate() {
        if let Some(v) = f {
            base[k] = *v;
        }
    }
    let free: Vec<usize> = (0..5).filter(|&k| s.fixed[k].is_none()).collect();
    if free.is_empty() {
        return Err(CalibrationError::NothingToFit);
    }
    if 3 * rows.len() <= free.len() {
        return Err(CalibrationError::TooFewRows {
            rows: rows.len(),
            free: free.len(),
        });
    }
    let with = rows.with_sigmas();
    if with != 0 && with != rows.len() {
        return Err(CalibrationError::MixedSigmas {
            with,
            without: rows.len() - with,
        });
    }
    Ok(Setup {
        base,
        free,
        has_sigma: with == rows.len(),
    })
}

/// Stage 2 (no sigmas): weights each axis by its residual variance at `run`'s
/// solution and fits again; `run` itself when the residuals vanish.
fn reweight_axes<'a>(
    run: LmRun<'a>,
    s: &CalibrationSettings,
    final_steps: bool,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a>, CalibrationError> {
    let (n, k) = (run.problem.rows.len() as f64, run.problem.free.len() as f64);
    // The per-axis objective at the solution is ½ Σ u² (unit weights): no pass needed.
    // (At the start of stage 1's final step, whose sums are cached.)
    let sums = run.problem.sums_at(&run.normal_at);
    let var: [f64; 3] = std::array::from_fn(|a| {
        2.0 * sums.cost[a] / run.problem.axis_weight[a] / (n - k / 3.0).max(1.0)
    });
    let vmax = var.iter().fold(0.0f64, |a, &b| a.max(b));
    if vmax <= 0.0 {
        return Ok(run);
    }
    let LmRun {
        normal_at: p,
        iterations,
        mut problem,
        ..
    } = run;
    problem.axis_weight = var.map(|v| 1.0 / v.max(vmax * 1e-6).max(1e-300));
    let next = run_lm(problem, p, s, FitStage::AxisWeights, final_steps, progress)?;
    Ok(LmRun {
        iterations: iterations + next.iterations,
        ..next
    })
}

/// Stage 3 (robust loss): scales by the MAD and reweights iteratively; twice,
/// so the scale follows the robust fit.
fn robust_rounds<'a>(
    mut run: LmRun<'a>,
    s: &CalibrationSettings,
    absolute: bool,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a>, CalibrationError> {
    run.problem.loss = s.loss;
    for _ in 0..2 {
        let problem = &mut run.problem;
        let u = problem.normalised_residuals(&problem.params(&run.p));
        let mad = mad_scales_of(u[0].len(), |i| [u[0][i], u[1][i], u[2][i]]).map(|m| m.max(1e-12));
        if absolute {
            // The sigmas (or the instrument's noise) weight the rows; the MAD only sets
            // where the loss turns robust.
            problem.scale = mad;
        } else {
            // Without sigmas the MAD is the axis' noise: it weights the axis too.
            problem.axis_weight =
                std::array::from_fn(|a| problem.axis_weight[a] / (mad[a] * mad[a]));
            problem.scale = [1.0; 3];
        }
        let LmRun {
            p,
            iterations,
            problem,
            ..
        } = run;
        let next = run_lm(problem, p, s, FitStage::Robust, false, progress)?;
        run = LmRun {
            iterations: iterations + next.iterations,
            ..next
        };
    }
    Ok(run)
}

/// [`calibrate`], calling `progress(iterations, cost)` after each solver run.
///
/// ```
/// use dockcal::calibrate::{calibrate_observed, CalibrationSettings};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// use dockcal::rig::Measurement;
/// let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let rows: Vec<Measurement> = (0..36).map(|i| {
///     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
///     Measurement { line: i + 2, cmd, att: ModelKind::Exact.attitude(&truth, &cmd), sigma: None }
/// }).collect();
/// let mut runs = 0;
/// let rep = calibrate_observed(&rows, &CalibrationSettings::default(), &mut |_, _| runs += 1).unwrap();
/// // Without sigmas: a plain fit, then one weighted by the per-axis residual variances.
/// assert_eq!(runs, 2);
/// assert!((rep.params.delta2_arcsec() + 18.0).abs() < 1e-6);
/// ```
pub fn calibrate_observed(
    rows: &[Measurement],
    s: &CalibrationSettings,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<CalibrationReport, CalibrationError> {
    calibrate_rows_observed(&LogRows::from(rows), s, progress)
}

/// [`calibrate_observed`] of rows stored compactly ([`LogRows`]).
///
/// ```
/// use dockcal::calibrate::{calibrate_rows_observed, CalibrationSettings};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// use dockcal::rig::{LogRows, Measurement};
/// let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let rows: LogRows = (0..36).map(|i| {
///     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
///     Measurement { line: i + 2, cmd, att: ModelKind::Exact.attitude(&truth, &cmd), sigma: None }
/// }).collect();
/// let mut runs = 0;
/// let rep = calibrate_rows_observed(&rows, &CalibrationSettings::default(), &mut |_, _| runs += 1).unwrap();
/// assert_eq!(runs, 2);
/// assert!((rep.params.delta1_arcsec() - 25.0).abs() < 1e-6);
/// ```
pub fn calibrate_rows_observed(
    rows: &LogRows,
    s: &CalibrationSettings,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<CalibrationReport, CalibrationError> {
    if s.model == ModelKind::Closed {
        if s.extended() {
            return Err(CalibrationError::ClosedFormTerms {
                terms: s.terms.to_string(),
            });
        }
        return calibrate_paper(rows, s, progress);
    }
    s.validate()?;
    let start = crate::terms::TermValues::from_rig(&s.initial);
    let (set, candidates, selection, start) = match s.terms {
        TermChoice::Auto => {
            // The chosen families' fit starts the calibration.
            let c = extended::select(rows, s)?;
            (c.set, c.candidates, c.how, c.values)
        }
        TermChoice::Set(set) => (set, Vec::new(), "given", start),
    };
    let mut tr = extended::TermsReport::new(set, selection);
    tr.candidates = candidates;
    if set.is_paper() && s.fixed_extra.iter().all(Option::is_none) {
        let (mut rep, tests) = calibrate_paper_scored(rows, s, s.score_tests, progress)?;
        tr.score_tests = tests;
        for t in tr.score_tests.iter().filter(|t| t.significant) {
            rep.warnings.push(format!(
                "the residuals carry the {} terms ({}): score test chi2 = {:.1} on {} dof, p = {:.1e}; rerun with --terms paper,{} (or --terms auto)",
                t.family,
                t.family.terms().iter().map(|x| x.name()).collect::<Vec<_>>().join(", "),
                t.statistic,
                t.dof,
                t.p_value,
                t.family
            ));
        }
        rep.terms = Some(tr);
        return Ok(rep);
    }
    calibrate_terms(rows, s, set, &start, tr, progress)
}

/// A fit with terms beyond the paper's five from `start`: the joint fit, then
/// the five-term report's passes at its estimate on the rows with the extra
/// terms taken out, overlaid with the joint fit's figures.
fn calibrate_terms(
    rows: &LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &crate::terms::TermValues,
    mut tr: extended::TermsReport,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<CalibrationReport, CalibrationError> {
    let fit = extended::fit_terms(rows, s, set, start, true)?;
    progress(fit.iterations, fit.deviance / 2.0);
    let mut rep = extended::paper_report(rows, &fit, s)?;
    extended::overlay(&mut rep, &fit, s, &mut tr);
    rep.terms = Some(tr);
    Ok(rep)
}

/// The paper's five-term fit (today's path, untouched by the term library).
fn calibrate_paper(
    rows: &LogRows,
    s: &CalibrationSettings,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<CalibrationReport, CalibrationError> {
    Ok(calibrate_paper_scored(rows, s, false, progress)?.0)
}

/// [`calibrate_paper`], and with `scores` the score tests of the left-out
/// terms at the estimate (none when the fit is undetermined), run beside the
/// report's passes.
fn calibrate_paper_scored(
    rows: &LogRows,
    s: &CalibrationSettings,
    scores: bool,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<(CalibrationReport, Vec<extended::ScoreTest>), CalibrationError> {
    let setup = setup(rows, s)?;
    let noise = NoiseSource::of(setup.has_sigma, s.instrument_noise.is_some());
    let cold = DVector::from_fn(setup.free.len(), |i, _| setup.base[setup.free[i]]);
    let (start, warm_iterations) = warm_start(rows, s, &setup, noise, cold, progress);
    let problem = log_problem(rows, s, &setup, noise);
    let mut run = fit_stages(problem, start, s, noise, true, progress)?;
    run.iterations += warm_iterations;
    let score = |p: &RigParams| match scores {
        true => extended::score_tests(rows, s, p),
        false => Vec::new(),
    };
    let estimate = run.problem.params(&run.p);
    let (built, mut tests) = rayon::join(
        || report::build_checked(report_inputs(rows, s, &setup, noise, &run)),
        || score(&estimate),
    );
    let (mut rep, remaining) = built?;
    // An unevaluated final step is confirmed by the report's pass at its end; where
    // the model was not linear enough over it, the fit goes on from there.
    if run.termination == Termination::FinalStep
        && remaining.is_some_and(|r| r.is_nan() || r > FINAL_STEP_CHECK)
    {
        // Every stage again from its end (the axes' variances too), every step evaluated.
        let problem = log_problem(rows, s, &setup, noise);
        let next = fit_stages(problem, run.p.clone(), s, noise, false, progress)?;
        run = LmRun {
            iterations: run.iterations + next.iterations,
            ..next
        };
        rep = report::build(report_inputs(rows, s, &setup, noise, &run))?;
        tests = score(&rep.params);
    }
    if !rep.is_determined() {
        tests.clear();
    }
    if s.loss == Loss::Squared && !rep.outliers.is_empty() && rep.is_determined() {
        robust_comparison(rows, s, &mut rep)?;
    }
    Ok((rep, tests))
}

/// The squared-loss problem of `rows` under the setup, unit axis weights
/// unless the instrument's stated noise weights them.
fn log_problem<'a>(
    rows: &'a LogRows,
    s: &CalibrationSettings,
    setup: &Setup,
    noise: NoiseSource,
) -> LogProblem<'a> {
    LogProblem {
        rows,
        model: s.model,
        free: setup.free.clone(),
        base: setup.base,
        // The instrument's stated noise weights every row as absolute.
        axis_weight: match (noise, s.instrument_noise) {
            (NoiseSource::Instrument, Some(n)) => n.map(|v| 1.0 / (v * v)),
            _ => [1.0; 3],
        },
        loss: Loss::Squared,
        scale: [1.0; 3],
        cache: std::sync::Mutex::new(None),
        trials: std::sync::Mutex::new(Trials::default()),
        irls: std::sync::Mutex::new(None),
    }
}

/// The fit's stages from `start`: plain least squares (weighted by sigmas
/// where given), the axes re-weighted by their residual variances where the
/// noise is not known, and the robust rounds under a robust loss; with
/// `final_steps`, the first two may end with an unevaluated final step ([`run_lm`]).
fn fit_stages<'a>(
    problem: LogProblem<'a>,
    start: DVector<f64>,
    s: &CalibrationSettings,
    noise: NoiseSource,
    final_steps: bool,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a>, CalibrationError> {
    let mut run = run_lm(problem, start, s, FitStage::Plain, final_steps, progress)?;
    if !noise.is_absolute() {
        run = reweight_axes(run, s, final_steps, progress)?;
    }
    if s.loss != Loss::Squared {
        run = robust_rounds(run, s, noise.is_absolute(), progress)?;
    }
    Ok(run)
}

/// A long log's start (at least four times [`extended::WARM_ROWS`] rows): the
/// plain fit of every k-th row ([`extended::WARM_ROWS`] of them), whose optimum
/// is a few standard errors of the full log's from it, so that the full log's
/// plain stage is one Gauss–Newton step. `cold` (and no iterations) for a
/// shorter log, or where the sample cannot be fitted.
fn warm_start(
    rows: &LogRows,
    s: &CalibrationSettings,
    setup: &Setup,
    noise: NoiseSource,
    cold: DVector<f64>,
    progress: &mut dyn FnMut(u64, f64),
) -> (DVector<f64>, u64) {
    if setup.free.is_empty() {
        return (cold, 0);
    }
    #[cfg(test)]
    if FIT_OVERRIDE
        .with(|o| o.get())
        .is_some_and(|(_, warm)| !warm)
    {
        return (cold, 0);
    }
    let Some(sample) = extended::warm_sample(rows) else {
        return (cold, 0);
    };
    let problem = log_problem(&sample, s, setup, noise);
    match run_lm(problem, cold.clone(), s, FitStage::Plain, true, progress) {
        Ok(run) if run.p.iter().all(|v| v.is_finite()) => (run.p, run.iterations),
        _ => (cold, 0),
    }
}

/// The report's inputs for a run of the paper's five terms.
fn report_inputs<'r>(
    rows: &'r LogRows,
    s: &'r CalibrationSettings,
    setup: &'r Setup,
    noise: NoiseSource,
    run: &'r LmRun<'_>,
) -> report::Inputs<'r, 'r> {
    report::Inputs {
        rows,
        settings: s,
        problem: &run.problem,
        estimate: run.problem.params(&run.p),
        normal: &run.normal,
        free: &setup.free,
        has_sigma: setup.has_sigma,
        noise,
        iterations: run.iterations,
        termination: run.termination,
        n_residuals: 3 * rows.len(),
    }
}

/// A squared-loss fit that flagged outliers: fits Huber from its optimum and
/// puts the robust figures beside the squared ones in the outlier warning.
fn robust_comparison(
    rows: &LogRows,
    s: &CalibrationSettings,
    rep: &mut CalibrationReport,
) -> Result<(), CalibrationError> {
    let hs = CalibrationSettings {
        loss: Loss::Huber,
        initial: rep.params,
        keep_residuals: false,
        ..s.clone()
    };
    let huber = calibrate_paper(rows, &hs, &mut |_, _| {})?;
    let figures: Vec<String> = Param::ALL
        .iter()
        .filter(|p| !rep.parameters[**p].fixed)
        .map(|&p| {
            let (a, b) = (&huber.parameters[p], &rep.parameters[p]);
            let sd = |e: &ParamEstimate| e.std_arcsec.map_or("?".into(), |v| format!("{v:.2}"));
            format!(
                "{p} {:.2} ± {} (squared {:.2} ± {})",
                a.value_arcsec,
                sd(a),
                b.value_arcsec,
                sd(b)
            )
        })
        .collect();
    let note = format!("; the Huber fit gives (arcsec) {}", figures.join(", "));
    if let Some(w) = rep
        .warnings
        .iter_mut()
        .find(|w| w.contains("outliers under the squared loss"))
    {
        w.push_str(&note);
    }
    rep.robust_comparison = Some(huber.parameters);
    Ok(())
}

/// The Cramér–Rao bound: standard deviations (rad) of the free parameters'
/// estimates for poses `cmds` measured with noise `sigma` (rad, per axis) on a
/// rig with parameters `truth`. Fixed parameters get `None`; so does every
/// parameter when the Fisher information is singular.
///
/// ```
/// use dockcal::calibrate::cramer_rao_std;
/// use dockcal::model::{arcsec_to_rad, rad_to_arcsec, JointAngles, ModelKind, RigParams};
/// // docs/MODEL.md §5.3: the paper's 24 groups, σ = 1″, δ ≈ 30″: std(δ₁) ≈ 3.96″.
/// let cmds: Vec<_> = [2.0, 4.0, 6.0, 10.0].iter().flat_map(|&p| (0..6).map(move |t| JointAngles::from_deg(p, 2.0 * t as f64, 0.0))).collect();
/// let truth = RigParams::from_arcsec(30.0, 30.0, 0.0, 0.0, 0.0);
/// let s = cramer_rao_std(&cmds, &truth, [arcsec_to_rad(1.0); 3], ModelKind::Exact, &[None; 5]);
/// assert!((rad_to_arcsec(s[0].unwrap()) - 3.96).abs() < 0.02);
/// ```
pub fn cramer_rao_std(
    cmds: &[crate::model::JointAngles],
    truth: &RigParams,
    sigma: [f64; 3],
    model: ModelKind,
    fixed: &[Option<f64>; 5],
) -> [Option<f64>; 5] {
    let free: Vec<usize> = (0..5).filter(|&k| fixed[k].is_none()).collect();
    let mut fisher = DMatrix::<f64>::zeros(free.len(), free.len());
    for c in cmds {
        let (_, jac) = model.attitude_jacobian(truth, c);
        for ax in 0..3 {
            for (i, &fi) in free.iter().enumerate() {
                for (j, &fj) in free.iter().enumerate() {
                    fisher[(i, j)] +=
                        jac.params[(ax, fi)] * jac.params[(ax, fj)] / (sigma[ax] * sigma[ax]);
                }
            }
        }
    }
    let mut out = [None; 5];
    if let Some(inv) = fisher.cholesky().map(|c| c.inverse()) {
        for (i, &fi) in free.iter().enumerate() {
            out[fi] = Some(inv[(i, i)].sqrt());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{arcsec_to_rad, Attitude, JointAngles};

    /// Rows of a rig off by a few arc-seconds from `truth`, some with large errors.
    fn rows(n: usize, sigma: bool) -> LogRows {
        let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
        (0..n)
            .map(|i| {
                let x = i as f64;
                let cmd =
                    JointAngles::from_deg((x * 0.37) % 10.0, (x * 0.73) % 10.0, (x * 1.1) % 20.0);
                let a = ModelKind::Exact.attitude(&truth, &cmd);
                let e = arcsec_to_rad(((i * 7919) % 17) as f64 - 8.0)
                    * if i % 50 == 0 { 30.0 } else { 1.0 };
                Measurement {
                    line: i + 2,
                    cmd,
                    att: Attitude::new(a.yaw + e, a.roll - 0.5 * e, a.pitch + 0.25 * e),
                    sigma: sigma.then_some([arcsec_to_rad(1.0 + (i % 3) as f64); 3]),
                }
            })
            .collect()
    }

    /// Rows of a rig at `truth` over 0–10° in each joint, with 1″ noise per axis
    /// (a Box–Muller normal from a 64-bit LCG seeded by `seed`).
    fn noisy_rows(n: usize, truth: &RigParams, seed: u64) -> LogRows {
        let mut x = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut uniform = move || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let mut normal = move || {
            let (a, b) = (uniform(), uniform());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        (0..n)
            .map(|i| {
                let cmd = JointAngles::from_deg(
                    10.0 * ((i as f64 * 0.618_034) % 1.0),
                    10.0 * ((i as f64 * 0.414_214) % 1.0),
                    10.0 * ((i as f64 * 0.732_051) % 1.0),
                );
                let a = ModelKind::Exact.attitude(truth, &cmd);
                let e: [f64; 3] = std::array::from_fn(|_| arcsec_to_rad(normal()));
                Measurement {
                    line: i + 2,
                    cmd,
                    att: Attitude::new(a.yaw + e[0], a.roll + e[1], a.pitch + e[2]),
                    sigma: None,
                }
            })
            .collect()
    }

    /// The fit of `rows` with [`FIT_OVERRIDE`] set to `o` on this thread.
    fn fit_with(rows: &LogRows, o: Option<(f64, bool)>) -> CalibrationReport {
        FIT_OVERRIDE.with(|c| c.set(o));
        let rep = calibrate_rows(rows, &CalibrationSettings::default());
        FIT_OVERRIDE.with(|c| c.set(None));
        rep.unwrap()
    }

    /// `a`'s estimates against `b`'s, in `b`'s standard errors, and the
    /// largest relative difference of their standard errors.
    fn apart(a: &CalibrationReport, b: &CalibrationReport) -> (f64, f64) {
        let pairs = a.parameters.iter().zip(b.parameters.iter());
        pairs.fold((0.0f64, 0.0f64), |(dz, ds), ((_, x), (_, y))| {
            let (sx, sy) = (x.std_arcsec.unwrap(), y.std_arcsec.unwrap());
            (
                dz.max((x.value_arcsec - y.value_arcsec).abs() / sy),
                ds.max((sx / sy - 1.0).abs()),
            )
        })
    }

    /// A long log's fit (its sample's optimum, then one unevaluated Gauss–Newton
    /// step on every row, confirmed by the report's pass) against the fit from
    /// the cold start with every step evaluated: the same estimates to 2e-3 σ and
    /// the same σ to 1e-3.
    #[test]
    fn a_long_log_from_its_sample_in_one_final_step_gives_the_fit_of_every_step() {
        let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
        let rows = noisy_rows(4 * extended::WARM_ROWS, &truth, 7);
        let fast = fit_with(&rows, None);
        let every = fit_with(&rows, Some((0.0, false)));
        assert_eq!(fast.termination, Termination::FinalStep);
        assert_ne!(every.termination, Termination::FinalStep);
        let (dz, ds) = apart(&fast, &every);
        assert!(dz < 2e-3 && ds < 1e-3, "{dz} sigma apart, sd {ds}");
    }

    /// A final step taken where the model is not linear over it (every step
    /// final, from a start 5′ off) is caught by the report's pass, and the fit
    /// goes on to the optimum the fit with every step evaluated finds.
    #[test]
    fn a_final_step_that_lands_off_the_optimum_is_refitted() {
        let truth = RigParams::from_arcsec(300.0, -200.0, 150.0, -100.0, 80.0);
        let rows = noisy_rows(121, &truth, 3);
        let caught = fit_with(&rows, Some((1e9, false)));
        let every = fit_with(&rows, Some((0.0, false)));
        assert_ne!(caught.termination, Termination::FinalStep);
        let (dz, ds) = apart(&caught, &every);
        assert!(dz < 2e-3 && ds < 1e-3, "{dz} sigma apart, sd {ds}");
    }

    /// The cost-only pass that decides a rejected trial gives the bits of the full
    /// sums' cost (a second formulation: the attitude without its Jacobian, and no
    /// normal equations), under every loss, with and without sigmas.
    #[test]
    fn the_cost_pass_gives_the_full_sums_cost_exactly() {
        for sigma in [false, true] {
            let rows = rows(9_001, sigma);
            for loss in Loss::ALL {
                let pr = LogProblem {
                    rows: &rows,
                    model: ModelKind::Exact,
                    free: vec![0, 1, 2, 3, 4],
                    base: [0.0; 5],
                    axis_weight: [3.0e10, 1.0e10, 2.0e10],
                    loss: *loss,
                    scale: [1.1, 0.9, 1.3],
                    cache: std::sync::Mutex::new(None),
                    trials: std::sync::Mutex::new(Trials::default()),
                    irls: std::sync::Mutex::new(None),
                };
                for k in 0..5 {
                    let p =
                        RigParams::from_arcsec(24.0 + k as f64, -17.0, 11.5, -9.5, 6.0 * k as f64);
                    let full = pr.sums(&p);
                    let want: f64 = full.cost.iter().sum();
                    assert_eq!(
                        pr.cost(&p).to_bits(),
                        want.to_bits(),
                        "{loss} sigma {sigma}"
                    );
                }
            }
        }
    }

    use proptest::prelude::*;

    proptest! {
        /// The histogram selection gives what sorting a copy gives: any values, ties,
        /// signed zeros, and buckets too large for one level.
        #[test]
        fn mad_without_a_copy_is_the_mad_of_a_copy(
            v in prop::collection::vec(prop_oneof![
                -1e3f64..1e3,
                prop::sample::select(vec![0.0, -0.0, 1.0, -2.5, 1e-300, 3.0]),
                (0u64..50).prop_map(|k| 1.0 + k as f64 * f64::EPSILON),
            ], 1..9000),
        ) {
            let mut c = v.clone();
            let want = mad_scale(&mut c);
            prop_assert_eq!(mad_scale_of(v.len(), |i| v[i]).to_bits(), want.to_bits());
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            for k in [0, v.len() / 3, v.len() / 2, v.len() - 1] {
                prop_assert_eq!(kth_smallest(v.len(), k, |i| v[i]).to_bits(), sorted[k].to_bits());
                prop_assert_eq!(kth_smallest_hist(v.len(), k, |i| v[i]).to_bits(), sorted[k].to_bits());
            }
        }
    }

    /// Past the copied sizes, the sampled bracket (and, where the order of the values
    /// defeats the sample, the histograms) gives the order statistic of a sorted copy.
    #[test]
    fn the_sampled_bracket_finds_the_order_statistic_in_any_order() {
        let n = 300_007usize;
        let shuffled: Vec<f64> = (0..n as u64)
            .map(|i| ((i * 2_654_435_761) % 1_000_003) as f64 * 1e-3 - 400.0)
            .collect();
        // Sorted values every sample hits at the same place, and many ties.
        let sorted_in: Vec<f64> = (0..n).map(|i| (i / 3) as f64).collect();
        let adverse: Vec<f64> = (0..n)
            .map(|i| if i % 18 == 0 { 0.0 } else { i as f64 })
            .collect();
        for v in [shuffled, sorted_in, adverse] {
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            for k in [0, 1, n / 4, n / 2, n / 2 + 1, n - 2, n - 1] {
                assert_eq!(
                    kth_smallest(n, k, |i| v[i]).to_bits(),
                    sorted[k].to_bits(),
                    "k {k}"
                );
            }
            let mut c = v.clone();
            assert_eq!(
                mad_scale_of(n, |i| v[i]).to_bits(),
                mad_scale(&mut c).to_bits()
            );
        }
    }

    /// Three series at once, one of them in an order that defeats the sample: each
    /// series' order statistics and MAD are those of its own sorted copy.
    #[test]
    fn three_series_at_once_match_each_alone() {
        let n = 200_003usize;
        let series = |i: usize| {
            let i64_ = i as u64;
            [
                ((i64_ * 2_654_435_761) % 1_000_003) as f64 * 1e-3 - 400.0,
                if i.is_multiple_of(12) { 0.0 } else { i as f64 },
                ((i64_ * 40_503) % 65_537) as f64 * -0.5,
            ]
        };
        let mut want: [Vec<f64>; 3] =
            std::array::from_fn(|a| (0..n).map(|i| series(i)[a]).collect());
        for k in [0, n / 2, n - 1] {
            let got = kth_smallest_each(n, k, series);
            for a in 0..3 {
                let mut c = want[a].clone();
                let w = *c.select_nth_unstable_by(k, f64::total_cmp).1;
                assert_eq!(got[a].to_bits(), w.to_bits(), "series {a}, k {k}");
            }
        }
        let got = mad_scales_of(n, series);
        for a in 0..3 {
            assert_eq!(
                got[a].to_bits(),
                mad_scale(&mut want[a]).to_bits(),
                "series {a}"
            );
        }
    }

    /// Values packed closer than one bucket (every level of the histogram is used).
    #[test]
    fn kth_smallest_resolves_values_a_few_ulps_apart() {
        let v: Vec<f64> = (0..20_000u64)
            .map(|i| f64::from_bits(1.0f64.to_bits() + (i * 7919) % 13))
            .collect();
        let mut sorted = v.clone();
        sorted.sort_by(f64::total_cmp);
        for k in [0, 1, 9_999, 10_000, 19_999] {
            assert_eq!(kth_smallest(v.len(), k, |i| v[i]), sorted[k]);
        }
        let mut c = v.clone();
        assert_eq!(mad_scale_of(v.len(), |i| v[i]), mad_scale(&mut c));
    }

    /// A fit that forms the cost first gives the solver the numbers it would have
    /// had from the full normal equations: the same report as a fit that never does.
    #[test]
    fn forming_the_cost_first_changes_nothing() {
        let rows = rows(5_000, false);
        for loss in Loss::ALL {
            let s = CalibrationSettings {
                loss: *loss,
                ..Default::default()
            };
            let with = calibrate_rows(&rows, &s).unwrap();
            NEVER_COST_FIRST.with(|f| f.set(true));
            let without = calibrate_rows(&rows, &s).unwrap();
            NEVER_COST_FIRST.with(|f| f.set(false));
            assert_eq!(with.to_json(), without.to_json(), "{loss}");
        }
    }
}
