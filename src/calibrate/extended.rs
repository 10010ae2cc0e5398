//! Calibration over any set of terms ([`crate::terms`]): the fit of the
//! measured chain with the instrument's and the target's mounting and the
//! joints' scale errors, the choice of terms by BIC (`--terms auto`), and the
//! score (Lagrange-multiplier) test of the families a paper-terms fit left
//! out (`docs/MODEL.md` §11).
//!
//! The five-term path is untouched: a fit with extra terms is a joint fit of
//! every active term by Levenberg–Marquardt here, over the compact rows,
//! followed by the five-term report's passes at the joint estimate on the rows
//! with the extra terms taken out ([`crate::terms::remove_extra`]), whose
//! standard deviations, correlations and identifiability are then replaced by
//! those of the joint fit (`paper_report`, `overlay`).

use super::lm::{LeastSquares, LevenbergMarquardt, NormalEquations, Termination};
use super::report::NoiseSource;
use super::{CalibrationError, CalibrationReport, CalibrationSettings, FitStage, Loss};
use crate::model::{rad_to_arcsec, Param};
use crate::rig::{LogRows, Measurement, ParamEstimate, TermEstimate};
use crate::terms::{PreparedTerms, Term, TermChoice, TermFamily, TermSet, TermValues, N_TERMS};
use argmin::core::{Executor, State};
use nalgebra::{DMatrix, DVector, SMatrix, SVector, SymmetricEigen};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF};
use std::fmt;

/// Significance level of the score test of a left-out family.
pub const SCORE_TEST_ALPHA: f64 = 0.001;

/// The final-step tolerance of the long log's last plain stage, in the units of
/// `lm.step_tol` (|δᵢ|·√(JᵀWJ)ᵢᵢ / √cost): ten times the five-term fit's,
/// because the step from the sample's optimum is measured against the
/// conditional standard errors, which the strongly correlated terms make
/// small: about 0.1 on the 100k and 1M logs (the five-term fit's about 2e-2)
/// for a step of a few σ, after which the step left is below 1e-5σ. The
/// confirming pass ([`FINAL_STEP_CHECK`](super::FINAL_STEP_CHECK)) guards it.
const FINAL_STEP_TOL: f64 = 0.5;

/// Rows of the sample whose fit starts the fit of a log of at least four times as many.
pub const WARM_ROWS: usize = 25_000;

/// The initial damping (relative) of the long log's last stage, which starts
/// at the sample's optimum.
const WARM_LAMBDA: f64 = 1e-12;

/// At most about this many rows (every k-th of a longer log) enter the score tests.
pub const SCORE_ROWS: usize = 50_000;

/// |ρ| above which a pair of terms is reported as hard to separate.
pub const STRONG_CORRELATION: f64 = 0.95;

/// One candidate family as `--terms auto` judged it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateTest {
    /// The family.
    pub family: TermFamily,
    /// Whether it was added.
    pub added: bool,
    /// BIC with the family minus BIC without, against the model it was judged
    /// against (negative: the data support it).
    pub delta_bic: f64,
    /// The likelihood-ratio statistic −2·Δlog L of adding the family.
    pub lr_statistic: f64,
    /// Its degrees of freedom (the family's number of free terms).
    pub dof: usize,
    /// Whether the log can determine the family beside the other terms.
    pub identifiable: bool,
}

/// The score (Lagrange-multiplier) test of one family left out of a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreTest {
    /// The family.
    pub family: TermFamily,
    /// The statistic, χ² with `dof` degrees of freedom when the family is absent: the
    /// increase of the score statistic over the families found significant before it.
    pub statistic: f64,
    /// Its degrees of freedom.
    pub dof: usize,
    /// The p-value.
    pub p_value: f64,
    /// Whether p < [`SCORE_TEST_ALPHA`].
    pub significant: bool,
}

/// A pair of terms the log hardly separates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StrongCorrelation {
    /// The first term.
    pub a: Term,
    /// The second term.
    pub b: Term,
    /// Their correlation.
    pub rho: f64,
    /// What measurement would separate them, in plain words.
    pub separate_by: String,
}

/// What the term library added to a calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TermsReport {
    /// The families fitted.
    pub families: TermSet,
    /// How they were chosen: `given` (`--terms LIST`); under `--terms auto`
    /// `bic` (squared loss: least squares on the rows within 5 robust scales) or
    /// `robust_bic` (a robust loss: its deviance, weights and MAD scales held;
    /// docs/MODEL.md §11.4).
    pub selection: String,
    /// Under `--terms auto`: every candidate family and its test.
    #[serde(default)]
    pub candidates: Vec<CandidateTest>,
    /// Score tests of the families left out (paper-terms fits).
    #[serde(default)]
    pub score_tests: Vec<ScoreTest>,
    /// The order of `correlation`'s rows and columns: every fitted term.
    #[serde(default)]
    pub term_order: Vec<Term>,
    /// Correlations of the fitted terms (`null` for fixed ones).
    #[serde(default)]
    pub correlation: Vec<Vec<Option<f64>>>,
    /// Singular values of the column-scaled Jacobian of the free terms, largest first.
    #[serde(default)]
    pub singular_values: Vec<f64>,
    /// Their ratio, largest over smallest.
    #[serde(default)]
    pub condition_number: Option<f64>,
    /// The pairs with |ρ| > 0.95 and what would separate them.
    #[serde(default)]
    pub strong_correlations: Vec<StrongCorrelation>,
    /// What the desired attitude is referred to (`rig` or `instrument`), when a problem file said.
    #[serde(default)]
    pub reference: Option<crate::terms::Reference>,
}

impl TermsReport {
    pub(super) fn new(families: TermSet, selection: &str) -> Self {
        Self {
            families,
            selection: selection.into(),
            candidates: Vec::new(),
            score_tests: Vec::new(),
            term_order: Vec::new(),
            correlation: Vec::new(),
            singular_values: Vec::new(),
            condition_number: None,
            strong_correlations: Vec::new(),
            reference: None,
        }
    }
}

impl fmt::Display for TermsReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "terms: {} ({})", self.families, self.selection)?;
        for c in &self.candidates {
            writeln!(
                f,
                "  candidate {:<7} {}: delta BIC {:+.1}, LR {:.1} on {} dof{}",
                c.family.name(),
                if c.added { "added" } else { "not added" },
                c.delta_bic,
                c.lr_statistic,
                c.dof,
                if c.identifiable {
                    ""
                } else {
                    ", not identifiable beside the others"
                }
            )?;
        }
        for s in &self.score_tests {
            writeln!(
                f,
                "  score test {:<7} chi2 {:.1} on {} dof, p = {:.2e}{}",
                s.family.name(),
                s.statistic,
                s.dof,
                s.p_value,
                if s.significant { "  SIGNIFICANT" } else { "" }
            )?;
        }
        if let Some(c) = self.condition_number {
            writeln!(
                f,
                "  condition number of the {} free terms: {c:.3e}",
                self.singular_values.len()
            )?;
        }
        for s in &self.strong_correlations {
            writeln!(
                f,
                "  rho({}, {}) = {:+.3}: {}",
                s.a, s.b, s.rho, s.separate_by
            )?;
        }
        Ok(())
    }
}

/// What measurement would separate two terms, in plain words.
pub fn separation_advice(a: Term, b: Term) -> String {
    use Term::*;
    let has = |t: Term| a == t || b == t;
    let joint = |t: Term| match t {
        BiasPsi | ScalePsi | Delta1 | Delta2 | TargetZ => Some("psi"),
        BiasTheta | ScaleTheta | MountX | TargetY => Some("theta"),
        BiasPhi | ScalePhi | MountY => Some("phi"),
    };
    if has(MountX) || has(MountY) {
        return "vary phi (the third joint) over a wider range: the instrument's tilt turns with the base, the joints' errors with phi".into();
    }
    for (bias, scale, j) in [
        (BiasPsi, ScalePsi, "psi"),
        (BiasTheta, ScaleTheta, "theta"),
        (BiasPhi, ScalePhi, "phi"),
    ] {
        if has(bias) && has(scale) {
            return format!("vary {j} over a wider range, both signs if the rig can: a scale error grows with {j}, a zero error does not");
        }
    }
    if has(TargetY) || has(TargetZ) {
        return "add poses at larger theta and psi together: the target's turn is carried through both joints".into();
    }
    let j = joint(a).unwrap_or("psi");
    let k = joint(b).unwrap_or("theta");
    format!("vary {j} and {k} independently over a wider range")
}

/// The joint least-squares problem over the active terms.
struct TermProblem<'a> {
    rows: &'a LogRows,
    free: Vec<Term>,
    base: TermValues,
    axis_weight: [f64; 3],
    loss: Loss,
    scale: [f64; 3],
    /// Whether the weights are absolute (sigmas, or the instrument's stated noise).
    absolute: bool,
    /// What the solver's run has seen, to form only the cost at a trial it will
    /// reject (the paper-terms fit's [`super::Trials`]).
    trials: std::sync::Mutex<super::Trials>,
    /// The last full sums and what they were formed at, so that the passes at the
    /// solution (the residual variances, the final information) are not repeated.
    cache: std::sync::Mutex<Option<(SumsKey, TermSums)>>,
}

/// Everything [`TermProblem::sums`] depends on besides the rows.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SumsKey {
    values: [f64; N_TERMS],
    axis_weight: [f64; 3],
    loss: Loss,
    scale: [f64; 3],
}

/// Sums over rows of the full 12-term normal equations and the objective, per axis.
#[derive(Clone, Copy)]
struct TermSums {
    a: [SMatrix<f64, N_TERMS, N_TERMS>; 3],
    g: [SVector<f64, N_TERMS>; 3],
    cost: [f64; 3],
}

impl TermSums {
    fn zero() -> Self {
        Self {
            a: [SMatrix::zeros(); 3],
            g: [SVector::zeros(); 3],
            cost: [0.0; 3],
        }
    }
    /// The lower triangles of `a` filled from the upper.
    fn mirrored(mut self) -> Self {
        for a in &mut self.a {
            for c in 0..N_TERMS {
                for r in 0..c {
                    a[(c, r)] = a[(r, c)];
                }
            }
        }
        self
    }
    /// Adds w·x·xᵀ to the upper triangle of axis `k`'s `a` (mirrored once the sums are done).
    #[inline(always)]
    fn add_outer(&mut self, k: usize, x: &[f64; N_TERMS], w: f64) {
        let a = self.a[k].as_mut_slice();
        for (c, col) in a.chunks_exact_mut(N_TERMS).enumerate() {
            let wc = w * x[c];
            for (y, xr) in col[..=c].iter_mut().zip(x) {
                *y += xr * wc;
            }
        }
    }
    fn add(mut self, o: Self) -> Self {
        for k in 0..3 {
            self.a[k] += o.a[k];
            self.g[k] += o.g[k];
            self.cost[k] += o.cost[k];
        }
        self
    }
    /// JᵀWJ over the three axes.
    fn total_a(&self) -> SMatrix<f64, N_TERMS, N_TERMS> {
        self.a[0] + self.a[1] + self.a[2]
    }
    /// JᵀWr over the three axes.
    fn total_g(&self) -> SVector<f64, N_TERMS> {
        self.g[0] + self.g[1] + self.g[2]
    }
    /// The sums with every axis' weight multiplied by `f[k]` (valid for the squared loss).
    fn reweighted(mut self, f: [f64; 3]) -> Self {
        for k in 0..3 {
            self.a[k] *= f[k];
            self.g[k] *= f[k];
            self.cost[k] *= f[k];
        }
        self
    }
}

impl<'a> TermProblem<'a> {
    /// The squared-loss problem over `free` from `base`.
    fn new(rows: &'a LogRows, free: Vec<Term>, base: TermValues, axis_weight: [f64; 3]) -> Self {
        Self {
            rows,
            free,
            base,
            axis_weight,
            loss: Loss::Squared,
            scale: [1.0; 3],
            absolute: rows.has_sigmas(),
            trials: Default::default(),
            cache: Default::default(),
        }
    }

    fn key(&self, v: &TermValues) -> SumsKey {
        SumsKey {
            values: v.0,
            axis_weight: self.axis_weight,
            loss: self.loss,
            scale: self.scale,
        }
    }

    /// The objective per axis at `v`, in a pass without the Jacobian: the same
    /// numbers as [`TermProblem::sums`]' `cost`, bit for bit (same attitude, same
    /// order of the sums).
    fn costs(&self, v: &TermValues) -> [f64; 3] {
        #[cfg(test)]
        tests::COST_PASSES.with(|c| c.set(c.get() + 1));
        let tuning = self.loss.tuning();
        let pt = PreparedTerms::new(v);
        super::fold_chunks(
            self.rows.len(),
            |chunk| {
                let mut cost = [0.0; 3];
                for m in chunk.map(|i| self.rows.get(i)) {
                    let r = m.att.minus(&pt.attitude(&m.cmd));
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
        )
    }

    /// ξ = Σψ′(u) / Σψ(u)² over every residual at `v`: the factor that makes
    /// the drop in the robust deviance 2·Σ½ρ(u) a χ² statistic (the ρ-test of
    /// an M-estimator, with the scale held), 1/σ² under the squared loss.
    fn xi(&self, v: &TermValues) -> f64 {
        let tuning = self.loss.tuning();
        let pt = PreparedTerms::new(v);
        let [d, p2] = super::fold_chunks(
            self.rows.len(),
            |chunk| {
                let mut acc = [0.0; 2];
                for m in chunk.map(|i| self.rows.get(i)) {
                    let r = m.att.minus(&pt.attitude(&m.cmd));
                    let sw = self.sqrt_w(&m);
                    for k in 0..3 {
                        let (u, c) = (r[k] * sw[k], tuning * self.scale[k]);
                        acc[0] += self.loss.psi_slope(u, c);
                        acc[1] += (self.loss.rho_weight(u, c).1 * u).powi(2);
                    }
                }
                acc
            },
            [0.0; 2],
            |a, b| [a[0] + b[0], a[1] + b[1]],
        );
        if p2 > 0.0 && d > 0.0 {
            d / p2
        } else {
            1.0
        }
    }

    fn values(&self, p: &DVector<f64>) -> TermValues {
        let mut v = self.base;
        for (k, t) in self.free.iter().enumerate() {
            v.set(*t, p[k]);
        }
        v
    }

    fn sqrt_w(&self, m: &Measurement) -> [f64; 3] {
        match m.sigma {
            Some(s) => [1.0 / s[0], 1.0 / s[1], 1.0 / s[2]],
            None => self.axis_weight.map(f64::sqrt),
        }
    }

    /// The full sums at `v`, from the cache when they were formed there (and then kept).
    fn sums(&self, v: &TermValues) -> TermSums {
        let s = self.sums_once(v);
        self.keep(v, s);
        s
    }

    /// The full sums at `v`, from the cache when they were formed there, without keeping them.
    fn sums_once(&self, v: &TermValues) -> TermSums {
        self.cached(v).unwrap_or_else(|| self.full_sums(v))
    }

    /// The kept sums when they were formed at `v`, re-weighted when only the
    /// axis weights changed since (squared loss, no sigmas: the weights then
    /// scale each axis' sums).
    fn cached(&self, v: &TermValues) -> Option<TermSums> {
        let key = self.key(v);
        let (k, s) = self.cache.lock().ok().and_then(|g| *g)?;
        let reweightable = self.loss == Loss::Squared && !self.rows.has_sigmas();
        if k.values != key.values || k.loss != key.loss || k.scale != key.scale {
            return None;
        }
        if k.axis_weight == key.axis_weight {
            #[cfg(test)]
            if tests::PLAIN_PASSES.with(|f| f.get()) {
                return None;
            }
            return Some(s);
        }
        reweightable.then(|| {
            s.reweighted(std::array::from_fn(|a| {
                key.axis_weight[a] / k.axis_weight[a]
            }))
        })
    }

    /// Keeps `s`, the sums at `v`, for the next stage or the passes at the solution.
    fn keep(&self, v: &TermValues, s: TermSums) {
        if let Ok(mut g) = self.cache.lock() {
            *g = Some((self.key(v), s));
        }
    }

    /// The objective per axis at `v`: from the last sums if they were formed there, else [`TermProblem::costs`].
    fn cost_at(&self, v: &TermValues) -> [f64; 3] {
        match self.cached(v) {
            Some(s) => s.cost,
            #[cfg(test)]
            _ if tests::PLAIN_PASSES.with(|f| f.get()) => self.full_sums(v).cost,
            _ => self.costs(v),
        }
    }

    fn full_sums(&self, v: &TermValues) -> TermSums {
        self.sums_pass(v, true).mirrored()
    }

    /// The gradient Σ J̃ᵀω·ũ and the objective per axis at `v`, in a pass with
    /// the Jacobian but no outer products: what confirms an unevaluated final
    /// step ([`confirm_final_step`]). The same `g` and `cost` as
    /// [`TermProblem::full_sums`], bit for bit (the same pass without its outer products).
    fn gradient(&self, v: &TermValues) -> ([SVector<f64, N_TERMS>; 3], [f64; 3]) {
        #[cfg(test)]
        tests::GRADIENT_PASSES.with(|c| c.set(c.get() + 1));
        let s = self.sums_pass(v, false);
        (s.g, s.cost)
    }

    /// One pass of the term model over the rows at `v`: the objective and the
    /// gradient per axis, and with `outer` the upper triangles of JᵀWJ (zero
    /// without).
    fn sums_pass(&self, v: &TermValues, outer: bool) -> TermSums {
        let tuning = self.loss.tuning();
        let pt = PreparedTerms::new(v);
        super::fold_chunks(
            self.rows.len(),
            |chunk| {
                let mut s = TermSums::zero();
                for m in chunk.map(|i| self.rows.get(i)) {
                    let (att, jac) = pt.attitude_jacobian(&m.cmd);
                    let r = m.att.minus(&att);
                    let sw = self.sqrt_w(&m);
                    for k in 0..3 {
                        let u = r[k] * sw[k];
                        let (rho, omega) = self.loss.rho_weight(u, tuning * self.scale[k]);
                        s.cost[k] += 0.5 * rho;
                        let jr: [f64; N_TERMS] = std::array::from_fn(|c| jac[(k, c)] * sw[k]);
                        if outer {
                            s.add_outer(k, &jr, omega);
                        }
                        for (g, x) in s.g[k].iter_mut().zip(&jr) {
                            *g += x * (omega * u);
                        }
                    }
                }
                s
            },
            // Folded in chunk order: the same bits on any number of threads.
            TermSums::zero(),
            TermSums::add,
        )
    }

    /// Normalised residuals per axis at `v`.
    fn normalised(&self, v: &TermValues) -> [Vec<f64>; 3] {
        let pt = PreparedTerms::new(v);
        let per: Vec<[f64; 3]> = (0..self.rows.len())
            .into_par_iter()
            .map(|i| {
                let m = self.rows.get(i);
                let r = m.att.minus(&pt.attitude(&m.cmd));
                let sw = self.sqrt_w(&m);
                [r[0] * sw[0], r[1] * sw[1], r[2] * sw[2]]
            })
            .collect();
        std::array::from_fn(|k| per.iter().map(|u| u[k]).collect())
    }

    /// The normal equations of the free terms from the sums.
    fn restrict(&self, s: &TermSums) -> NormalEquations {
        let n = self.free.len();
        let idx: Vec<usize> = self.free.iter().map(|t| t.index()).collect();
        let (a, g) = (s.total_a(), s.total_g());
        NormalEquations {
            jtwj: DMatrix::from_fn(n, n, |i, j| a[(idx[i], idx[j])]),
            jtwr: DVector::from_fn(n, |i, _| g[idx[i]]),
            cost: s.cost.iter().sum(),
        }
    }
}

impl LeastSquares for TermProblem<'_> {
    /// Levenberg–Marquardt uses nothing of a rejected trial but its cost, so
    /// where a rejection is likely (after one, and at the start of the
    /// re-weighted stage) the cost is formed first and the normal equations only
    /// when the trial will be accepted. The solver sees the same numbers either way.
    fn normal_equations(&self, p: &DVector<f64>) -> Result<NormalEquations, argmin::core::Error> {
        let mut trials = self.trials.lock().map(|t| *t).unwrap_or_default();
        #[cfg(test)]
        if tests::PLAIN_PASSES.with(|f| f.get()) {
            trials.cost_first = false;
        }
        let v = self.values(p);
        if let (Some(cur), true) = (trials.current, trials.cost_first) {
            let cost: f64 = self.costs(&v).iter().sum();
            if !(cost.is_finite() && cur - cost >= 0.0) {
                let n = self.free.len();
                return Ok(NormalEquations {
                    jtwj: DMatrix::zeros(n, n),
                    jtwr: DVector::zeros(n),
                    cost,
                });
            }
        }
        // Only an accepted point's sums are kept: the solution is the last one
        // accepted, and its sums serve the passes after the solver's run.
        let sums = self.sums_once(&v);
        let ne = self.restrict(&sums);
        let accepted = trials
            .current
            .is_none_or(|cur| super::lm::all_finite(&ne) && cur - ne.cost >= 0.0);
        if accepted {
            trials.current = Some(ne.cost);
            self.keep(&v, sums);
        }
        trials.cost_first = !accepted;
        if let Ok(mut t) = self.trials.lock() {
            *t = trials;
        }
        Ok(ne)
    }
}

/// The weights and the loss a fit ended with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct FitState {
    /// Weight per axis (1/σ²) where the rows give no sigmas.
    pub axis_weight: [f64; 3],
    /// The loss.
    pub loss: Loss,
    /// The loss' per-axis scales (normalised units).
    pub scale: [f64; 3],
}

/// A joint fit over a set of terms.
pub(super) struct TermFit {
    /// Every term's value at the solution.
    pub values: TermValues,
    /// The free terms.
    pub free: Vec<Term>,
    /// JᵀWJ of the free terms at the solution (final weights).
    pub info: DMatrix<f64>,
    /// Factor by which (JᵀWJ)⁻¹ is scaled to the covariance.
    pub cov_scale: f64,
    /// −2 log L up to a constant (per-axis variances profiled out unless absolute).
    pub m2ll: f64,
    /// 2 × the objective at the solution: χ² under the squared loss, the
    /// robust deviance Σρ(u) under another.
    pub deviance: f64,
    /// Solver iterations over all stages.
    pub iterations: u64,
    /// Why the last solver run stopped.
    pub termination: Termination,
    /// The weights and the loss at the end.
    pub state: FitState,
    /// The full 12-term normal equations at the solution.
    sums: TermSums,
}

/// A solved problem: the problem, the free terms' values, the iterations so
/// far, why the last run stopped.
struct Solved<'a> {
    problem: TermProblem<'a>,
    p: DVector<f64>,
    iterations: u64,
    termination: Termination,
}

/// One Levenberg–Marquardt run from `start`; `cost_first` when its first
/// trial is likely to be rejected (it starts at or next to its optimum).
fn solve<'a>(
    problem: TermProblem<'a>,
    start: DVector<f64>,
    s: &CalibrationSettings,
    stage: FitStage,
    cost_first: bool,
) -> Result<Solved<'a>, CalibrationError> {
    solve_to(problem, start, s, stage, cost_first, 0.0)
}

/// [`solve`], the run ending with an unevaluated final Gauss–Newton step
/// ([`LevenbergMarquardt::with_final_step`]) below `final_step` (0: every step evaluated).
fn solve_to<'a>(
    problem: TermProblem<'a>,
    start: DVector<f64>,
    s: &CalibrationSettings,
    stage: FitStage,
    cost_first: bool,
    final_step: f64,
) -> Result<Solved<'a>, CalibrationError> {
    let fail = |message: String| CalibrationError::Solver { stage, message };
    let mut problem = problem;
    problem.trials = std::sync::Mutex::new(super::Trials {
        current: None,
        cost_first,
    });
    let lm = LevenbergMarquardt::new(s.lm).with_final_step(final_step);
    let mut res = Executor::new(problem, lm)
        .configure(|st| st.param(start).max_iters(s.max_iterations))
        .run()
        .map_err(|e| fail(e.to_string()))?;
    let iterations = res.state().get_iter();
    let termination =
        Termination::from_argmin(res.state().get_termination_reason(), res.solver().exit());
    let p = res
        .state()
        .get_param()
        .cloned()
        .ok_or_else(|| fail("no solution".into()))?;
    let problem = res
        .problem
        .take_problem()
        .ok_or_else(|| fail("the problem was lost".into()))?;
    Ok(Solved {
        problem,
        p,
        iterations,
        termination,
    })
}

/// [`solve`] as the next stage of `prev`, the iterations added up.
fn next_stage<'a>(
    prev: Solved<'a>,
    s: &CalibrationSettings,
    stage: FitStage,
    cost_first: bool,
) -> Result<Solved<'a>, CalibrationError> {
    let next = solve(prev.problem, prev.p, s, stage, cost_first)?;
    Ok(Solved {
        iterations: prev.iterations + next.iterations,
        ..next
    })
}

/// The starting values (terms outside `set` zero, fixed ones at their value) and the free terms.
fn layout(
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
) -> Result<(TermValues, Vec<Term>), CalibrationError> {
    let mut base = *start;
    for t in Term::ALL {
        if !set.has(*t) {
            base.set(*t, 0.0);
        }
        if let Some(v) = s.fixed_term(*t) {
            base.set(*t, v);
        }
    }
    let free: Vec<Term> = set
        .terms()
        .into_iter()
        .filter(|t| s.fixed_term(*t).is_none())
        .collect();
    if free.is_empty() {
        return Err(CalibrationError::NothingToFit);
    }
    Ok((base, free))
}

/// The problem over `set` from `start` with the weights and loss of `state`, and its start.
fn problem_at<'a>(
    rows: &'a LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
    state: FitState,
) -> Result<(TermProblem<'a>, DVector<f64>), CalibrationError> {
    let (base, free) = layout(s, set, start)?;
    let x0 = DVector::from_fn(free.len(), |i, _| base.get(free[i]));
    let mut problem = TermProblem::new(rows, free, base, state.axis_weight);
    problem.absolute = absolute_noise(rows, s);
    problem.loss = state.loss;
    problem.scale = state.scale;
    Ok((problem, x0))
}

/// Stage 2 (noise not stated): each axis weighted by its residual variance, fitted again.
fn reweight_stage<'a>(
    mut solved: Solved<'a>,
    s: &CalibrationSettings,
) -> Result<Solved<'a>, CalibrationError> {
    if !reweight(&mut solved) {
        return Ok(solved);
    }
    next_stage(solved, s, FitStage::AxisWeights, true)
}

/// Weights each axis by its residual variance at the solution; false when the residuals vanish.
fn reweight(solved: &mut Solved<'_>) -> bool {
    let problem = &mut solved.problem;
    let (n, k) = (problem.rows.len() as f64, problem.free.len() as f64);
    let cost = problem.cost_at(&problem.values(&solved.p));
    let var: [f64; 3] =
        std::array::from_fn(|a| 2.0 * cost[a] / problem.axis_weight[a] / (n - k / 3.0).max(1.0));
    let vmax = var.iter().fold(0.0f64, |a, &b| a.max(b));
    if vmax <= 0.0 {
        return false;
    }
    problem.axis_weight = var.map(|v| 1.0 / v.max(vmax * 1e-6).max(1e-300));
    true
}

/// Stage 3 (robust loss): MAD scales and the loss' weights, `rounds` times.
fn robust_stage<'a>(
    mut solved: Solved<'a>,
    s: &CalibrationSettings,
    absolute: bool,
    rounds: usize,
) -> Result<Solved<'a>, CalibrationError> {
    solved.problem.loss = s.loss;
    for _ in 0..rounds {
        let problem = &mut solved.problem;
        let mut u = problem.normalised(&problem.values(&solved.p));
        let mad: [f64; 3] = std::array::from_fn(|a| super::mad_scale(&mut u[a]).max(1e-12));
        if absolute {
            problem.scale = mad;
        } else {
            problem.axis_weight =
                std::array::from_fn(|a| problem.axis_weight[a] / (mad[a] * mad[a]));
            problem.scale = [1.0; 3];
        }
        solved = next_stage(solved, s, FitStage::Robust, false)?;
    }
    Ok(solved)
}

/// Whether the rows' noise is absolute (sigmas, or the instrument's stated noise).
fn absolute_noise(rows: &LogRows, s: &CalibrationSettings) -> bool {
    rows.has_sigmas() || s.instrument_noise.is_some()
}

/// The fit from `start` on every row: plain least squares, the axes
/// re-weighted (noise not stated), the robust rounds (`robust`).
fn cold_fit<'a>(
    rows: &'a LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
    robust: bool,
) -> Result<Solved<'a>, CalibrationError> {
    let absolute = absolute_noise(rows, s);
    let axis_weight = match (rows.has_sigmas(), s.instrument_noise) {
        (false, Some(n)) => n.map(|v| 1.0 / (v * v)),
        _ => [1.0; 3],
    };
    let state = FitState {
        axis_weight,
        loss: Loss::Squared,
        scale: [1.0; 3],
    };
    let (problem, x0) = problem_at(rows, s, set, start, state)?;
    let mut solved = solve(problem, x0, s, FitStage::Plain, false)?;
    if !absolute {
        solved = reweight_stage(solved, s)?;
    }
    if robust && s.loss != Loss::Squared {
        solved = robust_stage(solved, s, absolute, 2)?;
    }
    Ok(solved)
}

/// The fit of a long log: every stage of [`cold_fit`] on every k-th row
/// ([`WARM_ROWS`] of them), then on every row only the last, from the
/// sample's estimate and with its axis weights (the robust loss' scale, or
/// the axes' variances, taken again from every row's residuals). Under the
/// squared loss that stage is one pass with the full sums and a final step
/// confirmed by a pass forming only the gradient ([`last_plain_stage`]).
fn warm_fit<'a>(
    rows: &'a LogRows,
    sample: &LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
    robust: bool,
) -> Result<Solved<'a>, CalibrationError> {
    let warm = finish(cold_fit(sample, s, set, start, robust)?);
    let (problem, x0) = problem_at(rows, s, set, &warm.values, warm.state)?;
    let solved = Solved {
        problem,
        p: x0,
        iterations: warm.iterations,
        termination: warm.termination,
    };
    let absolute = absolute_noise(rows, s);
    // From the sample's optimum a Gauss–Newton step is the step: the damping
    // starts at a negligible λ (it grows as usual if a step is rejected), so
    // that one step, not two, reaches the full log's optimum.
    let mut sg = s.clone();
    sg.lm.initial_lambda = sg.lm.initial_lambda.min(WARM_LAMBDA);
    if warm.state.loss != Loss::Squared {
        return robust_stage(solved, &sg, absolute, 1);
    }
    let mut solved = last_plain_stage(solved, &sg)?;
    if !absolute {
        // The full log's residual variances weight the axes of the final normal
        // equations (the kept sums re-weighted, no pass); the optimum they would
        // move to is a negligible fraction of σ from this one.
        reweight(&mut solved);
    }
    Ok(solved)
}

/// The long log's last stage under the squared loss, from the sample's
/// optimum: one pass with the full sums at the start, the Gauss–Newton step
/// taken unevaluated when it is nearly undamped and small (the five-term fit's
/// final step, below [`FINAL_STEP_TOL`]) and then confirmed by one pass forming only the
/// gradient ([`confirm_final_step`]); where the step left is larger, the stage
/// goes on from the step's end with every step evaluated.
fn last_plain_stage<'a>(
    solved: Solved<'a>,
    s: &CalibrationSettings,
) -> Result<Solved<'a>, CalibrationError> {
    let (tol, check) = final_step_tolerances();
    let iterations = solved.iterations;
    let next = solve_to(solved.problem, solved.p, s, FitStage::Plain, false, tol)?;
    let solved = Solved {
        iterations: iterations + next.iterations,
        ..next
    };
    if solved.termination != Termination::FinalStep || confirm_final_step(&solved, check) {
        return Ok(solved);
    }
    next_stage(solved, s, FitStage::Plain, false)
}

/// The final-step tolerance (`lm.step_tol`'s units) and the confirmation's
/// (standard errors, the five-term fit's) of [`last_plain_stage`].
fn final_step_tolerances() -> (f64, f64) {
    #[cfg(test)]
    if let Some(o) = tests::FINAL_STEP_OVERRIDE.with(|c| c.get()) {
        return o;
    }
    (FINAL_STEP_TOL, super::FINAL_STEP_CHECK)
}

/// Confirms the unevaluated final step to `solved.p`: one pass at its end
/// forms the gradient and the objective ([`TermProblem::gradient`]), and the
/// Gauss–Newton step left there, (JᵀWJ)⁻¹g with JᵀWJ formed at the step's
/// start (the last accepted point, whose sums are kept), must be at most `check` standard errors (the residual variance's
/// where the noise is not stated) in every free term. Then the sums at the end
/// (JᵀWJ of the start, about 1e−8 relative from the end's; the end's gradient
/// and objective, exact) are kept for the passes after the fit (the axis
/// weights, [`finish`]); otherwise false and nothing kept.
fn confirm_final_step(solved: &Solved<'_>, check: f64) -> bool {
    let problem = &solved.problem;
    // The final step starts at the last accepted point, whose sums are the kept ones.
    let kept = problem.cache.lock().ok().and_then(|g| *g);
    let same = |k: &SumsKey| {
        (k.axis_weight, k.loss, k.scale) == (problem.axis_weight, problem.loss, problem.scale)
    };
    let Some((_, at_start)) = kept.filter(|(k, _)| same(k)) else {
        return false;
    };
    let end = problem.values(&solved.p);
    let (g, cost) = problem.gradient(&end);
    let sums = TermSums {
        a: at_start.a,
        g,
        cost,
    };
    let ne = problem.restrict(&sums);
    let Some(chol) = ne.jtwj.clone().cholesky() else {
        return false;
    };
    let ainv = chol.inverse();
    let (n, k) = (problem.rows.len() as f64, problem.free.len() as f64);
    let s2 = if problem.absolute {
        1.0
    } else {
        2.0 * ne.cost / (3.0 * n - k).max(1.0)
    };
    // A step left that is not a number (the gradient overflowed) fails.
    let left = super::step_in_sigmas(&ainv, &ne.jtwr, s2);
    #[cfg(test)]
    tests::STEP_LEFT.with(|c| c.set(Some(left)));
    if left.is_nan() || left > check {
        return false;
    }
    problem.keep(&end, sums);
    true
}

/// The fit's figures at the solution (from the last accepted trial's sums, or
/// those [`confirm_final_step`] kept at a final step's end).
fn finish(solved: Solved<'_>) -> TermFit {
    let Solved {
        problem,
        p,
        iterations,
        termination,
    } = solved;
    let absolute = problem.absolute;
    let (n, k) = (problem.rows.len() as f64, problem.free.len() as f64);
    let values = problem.values(&p);
    let sums = problem.sums(&values);
    let info = problem.restrict(&sums).jtwj;
    let chi2: f64 = 2.0 * sums.cost.iter().sum::<f64>();
    let cov_scale = if absolute {
        1.0
    } else {
        chi2 / (3.0 * n - k).max(1.0)
    };
    // −2 log L: χ² with absolute noise; with the per-axis variances profiled out
    // Σ N·ln(RSS/N) (plain residuals, the weights undone).
    let m2ll = if absolute {
        chi2
    } else {
        (0..3)
            .map(|a| {
                n * (2.0 * sums.cost[a] / problem.axis_weight[a] / n)
                    .max(1e-300)
                    .ln()
            })
            .sum()
    };
    TermFit {
        values,
        free: problem.free.clone(),
        info,
        cov_scale,
        m2ll,
        deviance: chi2,
        iterations,
        termination,
        state: FitState {
            axis_weight: problem.axis_weight,
            loss: problem.loss,
            scale: problem.scale,
        },
        sums,
    }
}

/// Fits the free terms of `set` (the settings' fixed terms held) from `start`.
pub(super) fn fit_terms(
    rows: &LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
    robust: bool,
) -> Result<TermFit, CalibrationError> {
    let solved = match warm_sample(rows) {
        Some(sample) => warm_fit(rows, &sample, s, set, start, robust)?,
        None => cold_fit(rows, s, set, start, robust)?,
    };
    Ok(finish(solved))
}

/// The sample whose fit starts a long log's: every k-th row, [`WARM_ROWS`] of
/// them, of a log of at least four times as many (None for a shorter log).
pub(super) fn warm_sample(rows: &LogRows) -> Option<LogRows> {
    (rows.len() >= 4 * WARM_ROWS).then(|| {
        let stride = rows.len().div_ceil(WARM_ROWS);
        rows.iter().step_by(stride).collect()
    })
}

/// Fits `set` from `start` with the weights, the loss and its scales of
/// `state` held: the fits `--terms auto` compares under a robust loss.
fn fit_held(
    rows: &LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
    state: FitState,
) -> Result<TermFit, CalibrationError> {
    let (problem, x0) = problem_at(rows, s, set, start, state)?;
    Ok(finish(solve(problem, x0, s, FitStage::Robust, false)?))
}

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
        super::mad_scale(&mut u)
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

/// The singular values (largest first) of the column-scaled Jacobian, from JᵀWJ.
fn scaled_singular_values(info: &DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>, Vec<usize>) {
    let n = info.nrows();
    let d: Vec<f64> = (0..n).map(|i| info[(i, i)].max(1e-300).sqrt()).collect();
    let scaled = DMatrix::from_fn(n, n, |i, j| info[(i, j)] / (d[i] * d[j]));
    let eig = SymmetricEigen::new(scaled);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let sv = order
        .iter()
        .map(|&i| eig.eigenvalues[i].max(0.0).sqrt())
        .collect();
    (sv, eig.eigenvectors, order)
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
) -> Result<Selection, CalibrationError> {
    let start = TermValues::from_rig(&s.initial);
    let s = &selection_settings(s, rows.len());
    if s.loss == Loss::Squared {
        let first = fit_terms(rows, s, TermSet::paper(), &start, false)?;
        let (kept, _) = trimmed(rows, &first.values);
        let n_res = (3 * kept.len()) as f64;
        let fit = |set: TermSet, v: &TermValues| fit_terms(&kept, s, set, v, false);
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
    let first = fit_terms(rows, s, TermSet::paper(), &start, true)?;
    let state = first.state;
    let (problem, _) = problem_at(rows, s, TermSet::paper(), &first.values, state)?;
    let xi = problem.xi(&first.values);
    let n_res = (3 * rows.len()) as f64;
    let fit = |set: TermSet, v: &TermValues| fit_held(rows, s, set, v, state);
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
) -> TermSums {
    let has_sigma = rows.has_sigmas();
    let mut problem = TermProblem::new(rows, Term::ALL.to_vec(), *v, [1.0; 3]);
    if !has_sigma {
        problem.axis_weight = match s.instrument_noise {
            Some(n) => n.map(|x| 1.0 / (x * x)),
            None => std::array::from_fn(|a| {
                let mut u: Vec<f64> = residuals.iter().map(|r| r[a]).collect();
                1.0 / super::mad_scale(&mut u).max(1e-15).powi(2)
            }),
        };
    }
    problem.sums(v)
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

/// mapped in parallel into compact rows (the same lines and sigmas).
/// formed a block at a time straight into compact rows.
fn corrected_rows(rows: &LogRows, v: &TermValues) -> Result<LogRows, CalibrationError> {
    let pt = PreparedTerms::new(v);
    rows.map_poses(|cmd, att| pt.remove_extra(cmd, att))
        .map_err(|_| CalibrationError::OutOfMemory {
            rows: rows.len(),
            bytes: rows.len() * LogRows::row_bytes(rows.has_sigmas()),
        })
}

/// The five-term report of a joint fit: the report's passes (residuals,
/// leverages, outliers, the statistics) on the rows with the fitted extra
/// terms taken out, at the joint estimate, with the joint fit's weights and
/// loss and the paper terms' block of its normal equations; no five-term fit
/// is run. [`overlay`] then puts in the joint fit's σ, correlations and
/// identifiability.
pub(super) fn paper_report(
    rows: &LogRows,
    fit: &TermFit,
    s: &CalibrationSettings,
) -> Result<CalibrationReport, CalibrationError> {
    let fixed_rows = corrected_rows(rows, &fit.values)?;
    let s5 = CalibrationSettings {
        initial: fit.values.rig_params(),
        terms: TermChoice::default(),
        fixed_extra: [None; 7],
        score_tests: false,
        ..s.clone()
    };
    let super::Setup {
        base,
        free,
        has_sigma,
    } = super::setup(&fixed_rows, &s5)?;
    let problem = super::LogProblem {
        rows: &fixed_rows,
        model: s.model,
        free: free.clone(),
        base,
        axis_weight: fit.state.axis_weight,
        loss: fit.state.loss,
        scale: fit.state.scale,
        cache: std::sync::Mutex::new(None),
        trials: std::sync::Mutex::new(Default::default()),
        irls: std::sync::Mutex::new(None),
    };
    // Paper terms come first in the term order: Term::ALL[p] is Param::ALL[p].
    let (a, g) = (fit.sums.total_a(), fit.sums.total_g());
    let normal = NormalEquations {
        jtwj: DMatrix::from_fn(free.len(), free.len(), |i, j| a[(free[i], free[j])]),
        jtwr: DVector::from_fn(free.len(), |i, _| g[free[i]]),
        cost: fit.sums.cost.iter().sum(),
    };
    let mut rep = super::report::build(super::report::Inputs {
        rows: &fixed_rows,
        settings: &s5,
        problem: &problem,
        estimate: fit.values.rig_params(),
        normal: &normal,
        free: &free,
        has_sigma,
        noise: NoiseSource::of(has_sigma, s.instrument_noise.is_some()),
        iterations: fit.iterations,
        termination: fit.termination,
        n_residuals: 3 * rows.len(),
    })?;
    if s.loss == Loss::Squared && !rep.outliers.is_empty() && rep.is_determined() {
        super::robust_comparison(&fixed_rows, &s5, &mut rep)?;
    }
    for (r, m) in rep.residuals.iter_mut().zip(rows.iter()) {
        r.cmd = m.cmd;
    }
    Ok(rep)
}

/// Puts the joint fit's estimates, standard deviations, correlations and
/// identifiability into the five-term report of the corrected rows.
pub(super) fn overlay(
    rep: &mut CalibrationReport,
    fit: &TermFit,
    s: &CalibrationSettings,
    tr: &mut TermsReport,
) {
    let free = &fit.free;
    let (sv, vectors, order) = scaled_singular_values(&fit.info);
    let smax = sv.first().copied().unwrap_or(0.0);
    let smin = sv.last().copied().unwrap_or(0.0);
    let names: Vec<&str> = free.iter().map(|t| t.name()).collect();
    for (pos, &i) in order.iter().enumerate() {
        if sv[pos] < s.rank_tolerance * smax {
            let v: Vec<f64> = vectors.column(i).iter().copied().collect();
            rep.identifiability.undetermined.push(format!(
                "the log cannot determine the combination {} (relative singular value {:.1e}): the data fit any value of it equally well; drop a family from --terms or vary the poses",
                super::report::combination(&v, &names),
                sv[pos] / smax
            ));
        }
    }
    tr.singular_values = sv;
    tr.condition_number = (smin > 0.0).then(|| smax / smin).filter(|c| c.is_finite());
    if let Some(c) = tr.condition_number.filter(|c| *c > s.condition_warning) {
        rep.warnings.push(format!(
            "the {} free terms are poorly conditioned (condition number {c:.2e}): see the pairs named below",
            free.len()
        ));
    }
    let cov = fit
        .info
        .clone()
        .cholesky()
        .map(|c| c.inverse() * fit.cov_scale);
    let Some(cov) = cov.filter(|_| rep.identifiability.undetermined.is_empty()) else {
        return;
    };
    let sd: Vec<f64> = (0..free.len())
        .map(|i| cov[(i, i)].max(0.0).sqrt())
        .collect();
    let pos = |t: Term| free.iter().position(|x| *x == t);
    let order_terms: Vec<Term> = tr.families.terms();
    tr.term_order = order_terms.clone();
    tr.correlation = order_terms
        .iter()
        .map(|a| {
            order_terms
                .iter()
                .map(|b| match (pos(*a), pos(*b)) {
                    (Some(i), Some(j)) => Some(cov[(i, j)] / (sd[i] * sd[j])),
                    _ => None,
                })
                .collect()
        })
        .collect();
    for (i, a) in free.iter().enumerate() {
        for (j, b) in free.iter().enumerate().skip(i + 1) {
            let rho = cov[(i, j)] / (sd[i] * sd[j]);
            if rho.abs() > STRONG_CORRELATION {
                let advice = separation_advice(*a, *b);
                rep.warnings.push(format!(
                    "{a} and {b} are hard to separate in this log (correlation {rho:+.3}): {advice}"
                ));
                tr.strong_correlations.push(StrongCorrelation {
                    a: *a,
                    b: *b,
                    rho,
                    separate_by: advice,
                });
            }
        }
    }
    write_estimates(rep, fit, &cov, &sd, s);
}

/// The estimates and their σ in the report's parameters, correlation and covariance.
fn write_estimates(
    rep: &mut CalibrationReport,
    fit: &TermFit,
    cov: &DMatrix<f64>,
    sd: &[f64],
    s: &CalibrationSettings,
) {
    let pos = |t: Term| fit.free.iter().position(|x| *x == t);
    for p in Param::ALL {
        let t = Term::ALL[p.index()];
        let old = rep.parameters[*p];
        rep.parameters.set(
            *p,
            ParamEstimate {
                std_arcsec: pos(t).map(|i| rad_to_arcsec(sd[i])),
                ..old
            },
        );
        for q in Param::ALL {
            let u = Term::ALL[q.index()];
            if let (Some(i), Some(j)) = (pos(t), pos(u)) {
                let (a, b) = (p.index(), q.index());
                rep.correlation[a][b] = Some(cov[(i, j)] / (sd[i] * sd[j]));
                rep.covariance_arcsec2[a][b] = Some(rad_to_arcsec(rad_to_arcsec(cov[(i, j)])));
            }
        }
    }
    for t in Term::extra() {
        let e = if let Some(i) = pos(*t) {
            Some(TermEstimate {
                value: t.to_unit(fit.values.get(*t)),
                std: Some(t.to_unit(sd[i])),
                fixed: false,
            })
        } else {
            s.fixed_term(*t).map(|v| TermEstimate {
                value: t.to_unit(v),
                std: None,
                fixed: true,
            })
        };
        rep.parameters.set_extra(*t, e);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::JointAngles;
    use crate::terms::{measured_attitude, measured_attitude_jacobian};
    use rand::{Rng, SeedableRng};

    thread_local! {
        /// Tests: every trial's full normal equations, no sums reused (on this thread).
        pub(super) static PLAIN_PASSES: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
        /// Tests: cost-only passes so far (on this thread).
        pub(super) static COST_PASSES: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
        /// Tests: gradient-only passes so far (on this thread).
        pub(super) static GRADIENT_PASSES: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
        /// Tests: the long log's final-step tolerance and its confirmation's (on this thread).
        pub(super) static FINAL_STEP_OVERRIDE: std::cell::Cell<Option<(f64, f64)>> = const { std::cell::Cell::new(None) };
        /// Tests: the step the last confirmation found left, in standard errors (on this thread).
        pub(super) static STEP_LEFT: std::cell::Cell<Option<f64>> = const { std::cell::Cell::new(None) };
    }

    fn truth() -> TermValues {
        let a = [
            24.0, -17.5, 22.0, -15.0, 12.0, 20.0, -10.0, 8.0, -12.0, -100.0, 200.0, 50.0,
        ];
        TermValues(std::array::from_fn(|k| Term::ALL[k].from_unit(a[k])))
    }

    /// Random poses over ±10°, the truth's measured attitude plus 1″ noise.
    fn rows(n: usize, seed: u64) -> LogRows {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let v = truth();
        let noise = crate::model::arcsec_to_rad(1.0);
        (0..n)
            .map(|i| {
                let cmd = JointAngles::from_deg(
                    rng.random_range(-10.0..10.0),
                    rng.random_range(0.0..10.0),
                    rng.random_range(-10.0..10.0),
                );
                let mut att = measured_attitude(&v, &cmd);
                att.yaw += noise * rng.random_range(-1.7..1.7);
                att.roll += noise * rng.random_range(-1.7..1.7);
                att.pitch += noise * rng.random_range(-1.7..1.7);
                Measurement {
                    line: i + 1,
                    cmd,
                    att,
                    sigma: None,
                }
            })
            .collect()
    }

    /// The sums against JᵀWJ, JᵀWr and ½ rᵀWr of the stacked 3n × 12 Jacobian,
    /// built from the unprepared chain, with a robust loss' weights.
    #[test]
    fn sums_are_the_stacked_normal_equations() {
        let rows = rows(300, 1);
        let mut v = truth();
        v.0[5] *= 1.5;
        v.0[10] *= 0.5;
        let mut p = TermProblem::new(&rows, Term::ALL.to_vec(), v, [2.0, 0.5, 1.0]);
        p.loss = Loss::Huber;
        p.scale = [3e-6, 4e-6, 5e-6];
        let got = p.sums(&v);
        let (got_a, got_g) = (got.total_a(), got.total_g());
        let (n, tuning) = (rows.len(), Loss::Huber.tuning());
        let mut j = DMatrix::zeros(3 * n, N_TERMS);
        let (mut u, mut w, mut cost) = (DVector::zeros(3 * n), DVector::zeros(3 * n), 0.0);
        for (i, m) in rows.iter().enumerate() {
            let (att, jac) = measured_attitude_jacobian(&v, &m.cmd);
            let r = m.att.minus(&att);
            for k in 0..3 {
                let sw = p.axis_weight[k].sqrt();
                u[3 * i + k] = r[k] * sw;
                let (rho, omega) = Loss::Huber.rho_weight(u[3 * i + k], tuning * p.scale[k]);
                cost += 0.5 * rho;
                w[3 * i + k] = omega;
                for c in 0..N_TERMS {
                    j[(3 * i + k, c)] = jac[(k, c)] * sw;
                }
            }
        }
        let wj = DMatrix::from_fn(3 * n, N_TERMS, |r, c| w[r] * j[(r, c)]);
        let a = j.transpose() * &wj;
        let g = wj.transpose() * &u;
        let rel = |x: f64, y: f64, s: f64| (x - y).abs() / s;
        let amax = a.amax();
        for r in 0..N_TERMS {
            for c in 0..N_TERMS {
                assert!(rel(got_a[(r, c)], a[(r, c)], amax) < 1e-12, "a({r},{c})");
            }
            assert!(rel(got_g[r], g[r], g.amax()) < 1e-10, "g({r})");
        }
        let total: f64 = got.cost.iter().sum();
        assert!(rel(total, cost, cost) < 1e-12, "{total} vs {cost}");
        assert!(
            w.iter().any(|x| *x < 1.0),
            "the loss must down-weight some residuals"
        );
        // The cost-only pass gives the sums' cost bit for bit.
        assert_eq!(p.costs(&v), got.cost);
    }

    /// Cost-first trials and reused sums change no bit of a fit (every stage:
    /// plain, axis weights, robust).
    #[test]
    fn cost_first_trials_and_reused_sums_change_nothing() {
        let rows = rows(2000, 2);
        let s = CalibrationSettings {
            loss: Loss::Huber,
            ..CalibrationSettings::default()
        };
        let start = TermValues::default();
        COST_PASSES.with(|c| c.set(0));
        let fast = fit_terms(&rows, &s, TermSet::all(), &start, true).unwrap();
        assert!(
            COST_PASSES.with(|c| c.get()) > 0,
            "no trial was formed cost first"
        );
        PLAIN_PASSES.with(|f| f.set(true));
        let plain = fit_terms(&rows, &s, TermSet::all(), &start, true);
        PLAIN_PASSES.with(|f| f.set(false));
        let plain = plain.unwrap();
        assert_eq!(fast.values, plain.values);
        assert_eq!(fast.info, plain.info);
        assert_eq!(fast.m2ll.to_bits(), plain.m2ll.to_bits());
        assert_eq!(fast.cov_scale.to_bits(), plain.cov_scale.to_bits());
        assert_eq!(fast.iterations, plain.iterations);
        // And the fit finds the truth (within 4σ, σ from the fit's own covariance).
        let cov = fast.info.clone().cholesky().unwrap().inverse() * fast.cov_scale;
        for (i, t) in fast.free.iter().enumerate() {
            let z = (fast.values.get(*t) - truth().get(*t)) / cov[(i, i)].sqrt();
            assert!(z.abs() < 4.0, "{t}: z = {z}");
        }
    }

    /// Sums kept at one set of axis weights and re-weighted to another are the
    /// sums formed directly at the other (to rounding).
    #[test]
    fn reweighted_sums_are_the_sums_at_the_new_weights() {
        let rows = rows(500, 3);
        let v = truth();
        let mut p = TermProblem::new(&rows, Term::ALL.to_vec(), v, [1.0; 3]);
        let kept = p.sums(&v);
        p.axis_weight = [4.0, 0.25, 9.0];
        let got = p.cached(&v).expect("re-weighted from the kept sums");
        let direct = p.full_sums(&v);
        for k in 0..3 {
            let amax = direct.a[k].amax();
            assert!((got.a[k] - direct.a[k]).amax() < 1e-12 * amax, "axis {k}");
            assert!((got.g[k] - direct.g[k]).amax() < 1e-12 * direct.g[k].amax());
            assert!((got.cost[k] - direct.cost[k]).abs() < 1e-12 * direct.cost[k]);
            assert!(
                (kept.cost[k] * p.axis_weight[k] - direct.cost[k]).abs() < 1e-12 * direct.cost[k]
            );
        }
        // Not under a robust loss: its weights are not a scale of the sums.
        p.loss = Loss::Huber;
        assert!(p.cached(&v).is_none());
    }

    /// A long log's fit (a sample's fit, then the last stage on every row)
    /// against the fit of every stage on every row: the same estimate to a
    /// small fraction of σ, the same σ.
    #[test]
    fn the_warm_start_of_a_long_log_gives_the_fit_of_every_row() {
        let rows = rows(4 * WARM_ROWS, 4);
        for loss in [Loss::Squared, Loss::Huber] {
            let s = CalibrationSettings {
                loss,
                ..CalibrationSettings::default()
            };
            let start = TermValues::default();
            let warm = fit_terms(&rows, &s, TermSet::all(), &start, true).unwrap();
            let cold = finish(cold_fit(&rows, &s, TermSet::all(), &start, true).unwrap());
            let sd = |f: &TermFit| -> Vec<f64> {
                let c = f.info.clone().cholesky().unwrap().inverse() * f.cov_scale;
                (0..f.free.len()).map(|i| c[(i, i)].sqrt()).collect()
            };
            let (sw, sc) = (sd(&warm), sd(&cold));
            for (i, t) in cold.free.iter().enumerate() {
                let dz = (warm.values.get(*t) - cold.values.get(*t)) / sc[i];
                assert!(dz.abs() < 0.02, "{loss}: {t} moved {dz} sigma");
                assert!(
                    (sw[i] / sc[i] - 1.0).abs() < 2e-3,
                    "{loss}: {t} sd {} vs {}",
                    sw[i],
                    sc[i]
                );
            }
            assert!(warm.iterations < cold.iterations + 20);
        }
    }

    /// The σ of every free term from a fit's own covariance.
    fn sds(f: &TermFit) -> Vec<f64> {
        let c = f.info.clone().cholesky().unwrap().inverse() * f.cov_scale;
        (0..f.free.len()).map(|i| c[(i, i)].sqrt()).collect()
    }

    /// The long log's fit with `FINAL_STEP_OVERRIDE` set to `o`, the gradient
    /// passes it made and the step its confirmation found left.
    fn long_fit(
        rows: &LogRows,
        s: &CalibrationSettings,
        o: Option<(f64, f64)>,
    ) -> (TermFit, usize, Option<f64>) {
        FINAL_STEP_OVERRIDE.with(|c| c.set(o));
        GRADIENT_PASSES.with(|c| c.set(0));
        STEP_LEFT.with(|c| c.set(None));
        let fit = fit_terms(rows, s, TermSet::all(), &TermValues::default(), true);
        FINAL_STEP_OVERRIDE.with(|c| c.set(None));
        let passes = GRADIENT_PASSES.with(|c| c.get());
        (fit.unwrap(), passes, STEP_LEFT.with(|c| c.get()))
    }

    /// The long log's last plain stage ends with an unevaluated final step,
    /// confirmed by one gradient pass, and gives the fit with every step
    /// evaluated: estimates within 2e-3σ, σ within 1e-3, and the objective
    /// reported (−2 log L, χ²) the one at the final point, as a separate cost
    /// pass there finds it. Noise not stated (the axes re-weighted after the
    /// stage) and stated (absolute).
    #[test]
    fn the_final_step_of_a_long_log_is_confirmed_and_gives_the_fit_of_every_step() {
        let rows = rows(4 * WARM_ROWS, 5);
        for noise in [None, Some([crate::model::arcsec_to_rad(1.0); 3])] {
            let s = CalibrationSettings {
                instrument_noise: noise,
                ..CalibrationSettings::default()
            };
            let (fast, passes, left) = long_fit(&rows, &s, None);
            assert_eq!(fast.termination, Termination::FinalStep, "{noise:?}");
            assert_eq!(passes, 1, "one confirming pass");
            let left = left.expect("the step was confirmed");
            assert!(left <= super::super::FINAL_STEP_CHECK, "{left}");
            let (every, passes, _) = long_fit(&rows, &s, Some((0.0, 0.0)));
            assert_ne!(every.termination, Termination::FinalStep);
            assert_eq!(passes, 0);
            let (sf, se) = (sds(&fast), sds(&every));
            for (i, t) in every.free.iter().enumerate() {
                let dz = (fast.values.get(*t) - every.values.get(*t)) / se[i];
                assert!(dz.abs() < 2e-3, "{noise:?}: {t} moved {dz} sigma");
                let rel = sf[i] / se[i] - 1.0;
                assert!(rel.abs() < 1e-3, "{noise:?}: {t} sd {rel:e} relative");
            }
            assert!((fast.m2ll - every.m2ll).abs() < 1e-3, "{noise:?}");
            // The objective reported is the final point's, not the quadratic model's.
            let (p, _) = problem_at(&rows, &s, TermSet::all(), &fast.values, fast.state).unwrap();
            let chi2 = 2.0 * p.costs(&fast.values).iter().sum::<f64>();
            assert!((fast.deviance - chi2).abs() < 1e-12 * chi2, "{noise:?}");
        }
    }

    /// A confirmation that finds the step left above its tolerance (forced:
    /// half the step a first run found left) makes the stage go on with every
    /// step evaluated, to the fit with every step evaluated.
    #[test]
    fn a_final_step_that_fails_its_confirmation_goes_on() {
        let rows = rows(4 * WARM_ROWS, 6);
        let s = CalibrationSettings::default();
        let (_, _, left) = long_fit(&rows, &s, None);
        let left = left.expect("a final step was taken");
        assert!(left > 0.0);
        let tol = FINAL_STEP_TOL;
        let (caught, passes, found) = long_fit(&rows, &s, Some((tol, 0.5 * left)));
        assert_eq!(passes, 1);
        assert_eq!(found, Some(left), "the same step, the same pass");
        assert_ne!(caught.termination, Termination::FinalStep);
        let (every, _, _) = long_fit(&rows, &s, Some((0.0, 0.0)));
        let se = sds(&every);
        for (i, t) in every.free.iter().enumerate() {
            let dz = (caught.values.get(*t) - every.values.get(*t)) / se[i];
            assert!(dz.abs() < 2e-3, "{t} moved {dz} sigma");
        }
    }

    /// The gradient pass gives the full sums' gradient and objective bit for bit.
    #[test]
    fn the_gradient_pass_is_the_full_sums_gradient() {
        let rows = rows(700, 7);
        let mut v = truth();
        v.0[3] *= 1.2;
        let mut p = TermProblem::new(&rows, Term::ALL.to_vec(), v, [2.0, 0.5, 1.0]);
        p.loss = Loss::Huber;
        p.scale = [3e-6, 4e-6, 5e-6];
        let full = p.full_sums(&v);
        let (g, cost) = p.gradient(&v);
        assert_eq!(cost, full.cost);
        assert_eq!(g, full.g);
    }
}
