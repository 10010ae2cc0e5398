//! The weighted least-squares problem of one log, in the manner of Ceres'
//! residual blocks: a per-row residual model ([`RowModel`]: the residual and
//! Jacobian of one measurement over the parameters of a term set), a noise
//! model (stated sigmas, per-axis weights, the instrument's noise) wrapped by a
//! robust loss (as GTSAM's `noiseModel::Robust`), and a parameter mask (the
//! free parameters; the others held at their values, as Ceres' constant
//! blocks). [`Problem`] streams over the rows in parallel and accumulates
//! the per-axis normal equations; the 3N×P Jacobian is never stored.
//!
//! The paper's five terms and the term library are two [`RowModel`]s,
//! [`PaperRows`] (`N = 5`) and [`TermRows`] (`N = 12`): the problem is
//! monomorphised over them, so that the paper's five keep their fixed-size
//! 5×5 sums.

use super::lm::{self, LeastSquares, NormalEquations};
use super::Loss;
use crate::model::{Attitude, JointAngles, ModelKind, PreparedModel, RigParams};
use crate::rig::{LogRows, Measurement};
use crate::terms::{PreparedTerms, TermValues, N_TERMS};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The residual model of one measurement over `N` parameters: what a fit's pass
/// evaluates at every row.
pub(super) trait RowModel<const N: usize>: Sync {
    /// The model at one parameter vector, with what depends on it alone worked out once.
    type Prepared: Sync;
    /// The name of parameter `i` (0 ≤ i < N), as reports write it.
    fn name(i: usize) -> &'static str;
    /// Prepares the model at `v`.
    fn prepare(&self, v: &[f64; N]) -> Self::Prepared;
    /// The attitude at commanded joints `cmd`.
    fn attitude(p: &Self::Prepared, cmd: &JointAngles) -> Attitude;
    /// The attitude and its Jacobian ∂(γ, α, β)/∂(the `N` parameters).
    fn attitude_jacobian(p: &Self::Prepared, cmd: &JointAngles) -> (Attitude, SMatrix<f64, 3, N>);
}

/// A log's rows as a [`Residuals`] model reads them: `D` measured components a row
/// (3 for an attitude, 2 for a pointing direction).
pub(super) trait RowSet<const D: usize>: Sync {
    /// One row.
    type Row;
    /// How many rows.
    fn len(&self) -> usize;
    /// Row `i`.
    fn row(&self, i: usize) -> Self::Row;
    /// Whether the rows give their sigmas (absolute weights).
    fn has_sigmas(&self) -> bool;
    /// √w per component for a row: its sigmas', else the weights' `axis_weight`.
    fn sqrt_weights(axis_weight: &[f64; D], row: &Self::Row) -> [f64; D];
}

impl RowSet<3> for LogRows {
    type Row = Measurement;
    #[inline(always)]
    fn len(&self) -> usize {
        LogRows::len(self)
    }
    #[inline(always)]
    fn row(&self, i: usize) -> Measurement {
        self.get(i)
    }
    fn has_sigmas(&self) -> bool {
        LogRows::has_sigmas(self)
    }
    #[inline(always)]
    fn sqrt_weights(axis_weight: &[f64; 3], m: &Measurement) -> [f64; 3] {
        sqrt_weights(axis_weight, m)
    }
}

/// The residual model of one row of `R` over `N` parameters, `D` components a row:
/// what [`Problem`] evaluates. Every attitude [`RowModel`] is one (`D = 3`, rows
/// [`LogRows`], residual y − f); a pointing log's chain model is another (`D = 2`).
pub(super) trait Residuals<const N: usize, const D: usize, R: RowSet<D>>: Sync {
    /// The model at one parameter vector, with what depends on it alone worked out once.
    type Ready: Sync;
    /// Prepares the model at `v`.
    fn ready(&self, v: &[f64; N]) -> Self::Ready;
    /// The residual (measured − model) of a row.
    fn residual(p: &Self::Ready, row: &R::Row) -> [f64; D];
    /// The residual and the model's Jacobian (∂ model/∂ parameters) of a row.
    fn residual_jacobian(p: &Self::Ready, row: &R::Row) -> ([f64; D], SMatrix<f64, D, N>);
}

impl<T: RowModel<N>, const N: usize> Residuals<N, 3, LogRows> for T {
    type Ready = T::Prepared;
    #[inline(always)]
    fn ready(&self, v: &[f64; N]) -> T::Prepared {
        self.prepare(v)
    }
    #[inline(always)]
    fn residual(p: &T::Prepared, m: &Measurement) -> [f64; 3] {
        m.att.minus(&T::attitude(p, &m.cmd))
    }
    #[inline(always)]
    fn residual_jacobian(p: &T::Prepared, m: &Measurement) -> ([f64; 3], SMatrix<f64, 3, N>) {
        let (att, jac) = T::attitude_jacobian(p, &m.cmd);
        (m.att.minus(&att), jac)
    }
}

/// The paper's five terms (δ₁, δ₂, Δψ, Δθ, Δφ) under the exact chain or the closed form.
#[derive(Debug, Clone, Copy)]
pub(super) struct PaperRows(pub ModelKind);

impl RowModel<5> for PaperRows {
    type Prepared = PreparedModel;
    fn name(i: usize) -> &'static str {
        crate::model::Param::ALL[i].name()
    }
    fn prepare(&self, v: &[f64; 5]) -> PreparedModel {
        self.0.prepare(&RigParams::from_array(*v))
    }
    #[inline(always)]
    fn attitude(p: &PreparedModel, cmd: &JointAngles) -> Attitude {
        p.attitude(cmd)
    }
    #[inline(always)]
    fn attitude_jacobian(p: &PreparedModel, cmd: &JointAngles) -> (Attitude, SMatrix<f64, 3, 5>) {
        let (att, jac) = p.attitude_jacobian(cmd);
        (att, jac.params)
    }
}

/// Every term of the library ([`crate::terms::Term::ALL`]) through the measured chain.
#[derive(Debug, Clone, Copy)]
pub(super) struct TermRows;

impl RowModel<N_TERMS> for TermRows {
    type Prepared = PreparedTerms;
    fn name(i: usize) -> &'static str {
        crate::terms::Term::ALL[i].name()
    }
    fn prepare(&self, v: &[f64; N_TERMS]) -> PreparedTerms {
        PreparedTerms::new(&TermValues(*v))
    }
    #[inline(always)]
    fn attitude(p: &PreparedTerms, cmd: &JointAngles) -> Attitude {
        p.attitude(cmd)
    }
    #[inline(always)]
    fn attitude_jacobian(
        p: &PreparedTerms,
        cmd: &JointAngles,
    ) -> (Attitude, SMatrix<f64, 3, N_TERMS>) {
        p.attitude_jacobian(cmd)
    }
}

/// Switches for tests of the engine's shortcuts, and what they count: an
/// explicit option of the fit ([`super::schedule::FitOptions`]), never on in a
/// calibration.
#[derive(Debug, Default)]
pub(super) struct Probe {
    /// Every trial's full normal equations: never the cost first, never sums
    /// reused at the same point (re-weighted sums still are).
    pub plain_passes: bool,
    /// Cost-only passes so far.
    pub cost_passes: AtomicUsize,
    /// Gradient-only passes so far.
    pub gradient_passes: AtomicUsize,
    /// The step the last confirmation of a final step found left, in standard errors.
    pub step_left: Mutex<Option<f64>>,
}

/// The solver's run as [`Problem::normal_equations`] sees it. Levenberg–Marquardt
/// ([`lm::LevenbergMarquardt`]) accepts a trial point when its normal equations are
/// finite and its cost is at most the current point's, and otherwise uses nothing of
/// it but the cost; so where a rejection is likely (after a rejection, and in the
/// re-weighted stage, which starts at the optimum of a problem with the same
/// minimiser up to rounding), the cost is formed first, in a pass without the
/// Jacobian, and the normal equations only when the trial will be accepted. The
/// solver sees the same numbers either way.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Trials {
    /// The cost at the solver's current point (`None` before its first evaluation).
    pub current: Option<f64>,
    /// Whether to form the cost first at the next trial.
    pub cost_first: bool,
}

/// Sums over rows, per measured component (attitude axis, or pointing angle):
/// the full N×N normal equations (IRLS weights ω; upper triangles until
/// [`Sums::mirrored`]), the objective, and where the solver steps by it the
/// Gauss–Newton Hessian Σψ′·J̃J̃ᵀ of the objective (see [`Loss::newton`]).
#[derive(Clone, Copy, PartialEq)]
pub(super) struct Sums<const N: usize, const D: usize = 3> {
    pub a: [SMatrix<f64, N, N>; D],
    pub g: [SVector<f64, N>; D],
    pub cost: [f64; D],
    pub hessian: [SMatrix<f64, N, N>; D],
}

impl<const N: usize, const D: usize> Sums<N, D> {
    fn zero() -> Self {
        Self {
            a: [SMatrix::zeros(); D],
            g: [SVector::zeros(); D],
            cost: [0.0; D],
            hessian: [SMatrix::zeros(); D],
        }
    }
    fn add(mut self, o: Self) -> Self {
        for k in 0..D {
            self.a[k] += o.a[k];
            self.g[k] += o.g[k];
            self.cost[k] += o.cost[k];
            self.hessian[k] += o.hessian[k];
        }
        self
    }
    /// The lower triangles filled from the upper.
    fn mirrored(mut self) -> Self {
        for a in self.a.iter_mut().chain(&mut self.hessian) {
            mirror_upper(a);
        }
        self
    }
    /// The sums with every axis' weight multiplied by `f[k]` (valid for the squared loss).
    pub fn reweighted(mut self, f: [f64; D]) -> Self {
        for k in 0..D {
            self.a[k] *= f[k];
            self.g[k] *= f[k];
            self.cost[k] *= f[k];
            self.hessian[k] *= f[k];
        }
        self
    }
    /// JᵀWJ over the components (the first plus the others, in order).
    pub fn total_a(&self) -> SMatrix<f64, N, N> {
        self.a[1..].iter().fold(self.a[0], |t, a| t + a)
    }
    /// JᵀWr over the components.
    pub fn total_g(&self) -> SVector<f64, N> {
        self.g[1..].iter().fold(self.g[0], |t, g| t + g)
    }
    /// The Hessian over the components.
    fn total_hessian(&self) -> SMatrix<f64, N, N> {
        self.hessian[1..].iter().fold(self.hessian[0], |t, h| t + h)
    }
}

/// Everything [`Problem::sums`] depends on besides the rows.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SumsKey<const N: usize, const D: usize> {
    values: [f64; N],
    axis_weight: [f64; D],
    loss: Loss,
    scale: [f64; D],
}

/// Rows per chunk of the parallel passes (the sums are folded in chunk order).
pub(super) const CHUNK: usize = 4096;

/// Maps each fixed chunk of [`CHUNK`] rows (its range of row indices, of `n`)
/// in parallel and folds the results in chunk order: the same sums whatever
/// the threads do.
pub(super) fn fold_chunks<T: Send>(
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
pub(super) fn add_outer_upper<const N: usize>(a: &mut SMatrix<f64, N, N>, x: &[f64; N], w: f64) {
    let wx: [f64; N] = std::array::from_fn(|i| w * x[i]);
    // Column by column (column-major storage), without index checks.
    for (j, col) in a.as_mut_slice().chunks_exact_mut(N).enumerate() {
        let xj = x[j];
        for (y, wxi) in col[..=j].iter_mut().zip(&wx) {
            *y += wxi * xj;
        }
    }
}

/// Copies the upper triangle of `a` onto its lower one.
pub(super) fn mirror_upper<const N: usize>(a: &mut SMatrix<f64, N, N>) {
    for j in 0..N {
        for i in 0..j {
            a[(j, i)] = a[(i, j)];
        }
    }
}

/// √w per axis for a row: its sigmas', else the axis weights' `axis_weight`.
#[inline(always)]
pub(super) fn sqrt_weights(axis_weight: &[f64; 3], m: &Measurement) -> [f64; 3] {
    match m.sigma {
        Some(s) => [1.0 / s[0], 1.0 / s[1], 1.0 / s[2]],
        None => axis_weight.map(f64::sqrt),
    }
}

/// The weighted least-squares problem of one log (rows `R`, `D` components a
/// row) over the `N` parameters of `M`.
pub(super) struct Problem<'a, M, const N: usize, const D: usize = 3, R = LogRows> {
    pub rows: &'a R,
    pub model: M,
    /// The parameter mask: indices of the free parameters; the others are held at `base`.
    pub free: Vec<usize>,
    /// Every parameter's value, the free ones where the fit starts.
    pub base: [f64; N],
    /// The noise model: weight per axis (1/σ²) where the rows give no sigmas.
    pub axis_weight: [f64; D],
    /// Whether the weights are absolute (sigmas, or the instrument's stated noise).
    pub absolute: bool,
    /// The robust loss and its per-axis scales (in normalised units).
    pub loss: Loss,
    pub scale: [f64; D],
    /// Whether the solver may step by the Hessian where the loss has one
    /// ([`Loss::newton`]); the IRLS matrix at the solution is kept for the report.
    pub newton: bool,
    /// Test switches and counts.
    pub probe: &'a Probe,
    /// The last accepted (or explicitly formed) sums and what they were formed at.
    cache: Mutex<Option<(SumsKey<N, D>, Sums<N, D>)>>,
    trials: Mutex<Trials>,
    /// Where the solver steps by the Hessian: the IRLS matrix at the last point
    /// it accepted, for the report.
    irls: Mutex<Option<(DVector<f64>, DMatrix<f64>)>>,
}

impl<'a, M: Residuals<N, D, R>, const N: usize, const D: usize, R: RowSet<D>>
    Problem<'a, M, N, D, R>
{
    /// The squared-loss problem over the free parameters `free` from `base`.
    pub fn new(
        rows: &'a R,
        model: M,
        free: Vec<usize>,
        base: [f64; N],
        axis_weight: [f64; D],
        probe: &'a Probe,
    ) -> Self {
        Self {
            rows,
            model,
            free,
            base,
            axis_weight,
            absolute: rows.has_sigmas(),
            loss: Loss::Squared,
            scale: [1.0; D],
            newton: false,
            probe,
            cache: Mutex::new(None),
            trials: Mutex::new(Trials::default()),
            irls: Mutex::new(None),
        }
    }

    /// The same problem (model, mask, noise, loss) on other rows, with nothing kept.
    pub fn with_rows<'b>(&self, rows: &'b R) -> Problem<'b, M, N, D, R>
    where
        'a: 'b,
        M: Clone,
    {
        Problem {
            rows,
            model: self.model.clone(),
            free: self.free.clone(),
            base: self.base,
            axis_weight: self.axis_weight,
            absolute: self.absolute,
            loss: self.loss,
            scale: self.scale,
            newton: self.newton,
            probe: self.probe,
            cache: Mutex::new(None),
            trials: Mutex::new(Trials::default()),
            irls: Mutex::new(None),
        }
    }

    /// Every parameter's value at free parameters `p`.
    pub fn values(&self, p: &DVector<f64>) -> [f64; N] {
        let mut v = self.base;
        for (k, &i) in self.free.iter().enumerate() {
            v[i] = p[k];
        }
        v
    }

    /// The free parameters of `v`.
    pub fn free_of(&self, v: &[f64; N]) -> DVector<f64> {
        DVector::from_fn(self.free.len(), |i, _| v[self.free[i]])
    }

    /// √w per axis for a row.
    #[inline(always)]
    pub fn sqrt_w(&self, m: &R::Row) -> [f64; D] {
        R::sqrt_weights(&self.axis_weight, m)
    }

    /// Residuals y − f (rad) of a row at the prepared model, with the Jacobian.
    #[inline(always)]
    pub fn residual(&self, pm: &M::Ready, m: &R::Row) -> ([f64; D], SMatrix<f64, D, N>) {
        M::residual_jacobian(pm, m)
    }

    /// A fresh solver run: no trial seen, the first formed cost first or not.
    pub fn start_run(&mut self, cost_first: bool) {
        self.trials = Mutex::new(Trials {
            current: None,
            cost_first,
        });
    }

    /// The IRLS matrix kept where the solver stepped by the Hessian, if it was kept at `p`.
    pub fn take_irls(&self, p: &DVector<f64>) -> Option<DMatrix<f64>> {
        let (q, irls) = self.irls.lock().ok().and_then(|mut g| g.take())?;
        (q == *p).then_some(irls)
    }

    fn key(&self, v: &[f64; N]) -> SumsKey<N, D> {
        SumsKey {
            values: *v,
            axis_weight: self.axis_weight,
            loss: self.loss,
            scale: self.scale,
        }
    }

    /// Whether the Hessian is formed: the solver may step by it.
    fn with_hessian(&self) -> bool {
        self.newton && self.loss.newton()
    }

    /// One pass of the model over the rows at `v`: the objective and the
    /// gradient per axis, with `OUTER` the upper triangles of JᵀWJ, and with
    /// `HESSIAN` those of the Hessian (zero without).
    /// (`OUTER` and `HESSIAN` are constants so that each pass is its own loop.)
    fn sums_pass<const OUTER: bool, const HESSIAN: bool>(&self, v: &[f64; N]) -> Sums<N, D> {
        let tuning = self.loss.tuning();
        let p = &self.model.ready(v);
        fold_chunks(
            self.rows.len(),
            |chunk| {
                let mut s = Sums::zero();
                for m in chunk.map(|i| self.rows.row(i)) {
                    let (r, j) = self.residual(p, &m);
                    let sw = self.sqrt_w(&m);
                    for k in 0..D {
                        let u = r[k] * sw[k];
                        let c = tuning * self.scale[k];
                        let (rho, omega) = self.loss.rho_weight(u, c);
                        s.cost[k] += 0.5 * rho;
                        let jr: [f64; N] = std::array::from_fn(|i| j[(k, i)] * sw[k]);
                        if OUTER {
                            add_outer_upper(&mut s.a[k], &jr, omega);
                        }
                        for (g, x) in s.g[k].iter_mut().zip(&jr) {
                            *g += x * (omega * u);
                        }
                        if HESSIAN {
                            add_outer_upper(&mut s.hessian[k], &jr, self.loss.psi_slope(u, c));
                        }
                    }
                }
                s
            },
            Sums::zero(),
            Sums::add,
        )
    }

    /// The full sums at `v`, in one pass.
    pub fn full_sums(&self, v: &[f64; N]) -> Sums<N, D> {
        match self.with_hessian() {
            true => self.sums_pass::<true, true>(v),
            false => self.sums_pass::<true, false>(v),
        }
        .mirrored()
    }

    /// The objective per axis at `v`, in a pass without the Jacobian: the same
    /// numbers as [`Problem::full_sums`]' `cost`, bit for bit (the same attitude,
    /// the same order of the sums).
    pub fn costs(&self, v: &[f64; N]) -> [f64; D] {
        self.probe.cost_passes.fetch_add(1, Ordering::Relaxed);
        let tuning = self.loss.tuning();
        let pm = &self.model.ready(v);
        fold_chunks(
            self.rows.len(),
            |chunk| {
                let mut cost = [0.0f64; D];
                for m in chunk.map(|i| self.rows.row(i)) {
                    let r = M::residual(pm, &m);
                    let sw = self.sqrt_w(&m);
                    for k in 0..D {
                        let u = r[k] * sw[k];
                        cost[k] += 0.5 * self.loss.rho_weight(u, tuning * self.scale[k]).0;
                    }
                }
                cost
            },
            [0.0; D],
            |a, b| std::array::from_fn(|k| a[k] + b[k]),
        )
    }

    /// The gradient Σ J̃ᵀω·ũ and the objective per axis at `v`, in a pass with
    /// the Jacobian but no outer products (what confirms an unevaluated final
    /// step): the same `g` and `cost` as [`Problem::full_sums`], bit for bit.
    pub fn gradient(&self, v: &[f64; N]) -> ([SVector<f64, N>; D], [f64; D]) {
        self.probe.gradient_passes.fetch_add(1, Ordering::Relaxed);
        let s = self.sums_pass::<false, false>(v);
        (s.g, s.cost)
    }

    /// The full sums at `v`, from the cache when they were formed there (and then kept).
    pub fn sums(&self, v: &[f64; N]) -> Sums<N, D> {
        let s = self.cached(v).unwrap_or_else(|| self.full_sums(v));
        self.keep(v, s);
        s
    }

    /// The kept sums when they were formed at `v`, re-weighted when only the
    /// axis weights changed since (squared loss, no sigmas: the weights then
    /// scale each axis' sums).
    pub fn cached(&self, v: &[f64; N]) -> Option<Sums<N, D>> {
        let key = self.key(v);
        let (k, s) = self.cache.lock().ok().and_then(|g| *g)?;
        let reweightable = self.loss == Loss::Squared && !self.rows.has_sigmas();
        if k.values != key.values || k.loss != key.loss || k.scale != key.scale {
            return None;
        }
        if k.axis_weight == key.axis_weight {
            return (!self.probe.plain_passes).then_some(s);
        }
        reweightable.then(|| {
            s.reweighted(std::array::from_fn(|a| {
                key.axis_weight[a] / k.axis_weight[a]
            }))
        })
    }

    /// Keeps `s`, the sums at `v`, for the next stage or the passes at the solution.
    pub fn keep(&self, v: &[f64; N], s: Sums<N, D>) {
        if let Ok(mut g) = self.cache.lock() {
            *g = Some((self.key(v), s));
        }
    }

    /// The sums kept last and the weights they were formed with, if they are the current ones.
    pub fn kept_at_current_weights(&self) -> Option<Sums<N, D>> {
        let (k, s) = self.cache.lock().ok().and_then(|g| *g)?;
        ((k.axis_weight, k.loss, k.scale) == (self.axis_weight, self.loss, self.scale)).then_some(s)
    }

    /// The objective per axis at `v`: from the kept sums if they were formed there, else a cost pass.
    pub fn cost_at(&self, v: &[f64; N]) -> [f64; D] {
        match self.cached(v) {
            Some(s) => s.cost,
            _ if self.probe.plain_passes => self.full_sums(v).cost,
            _ => self.costs(v),
        }
    }

    /// Normalised residuals u = r·√w per axis, at `v`.
    pub fn normalised_residuals(&self, v: &[f64; N]) -> [Vec<f64>; D] {
        let pm = &self.model.ready(v);
        let rows: Vec<[f64; D]> = (0..self.rows.len())
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|i| {
                let m = self.rows.row(i);
                let (r, sw) = (M::residual(pm, &m), self.sqrt_w(&m));
                std::array::from_fn(|k| r[k] * sw[k])
            })
            .collect();
        std::array::from_fn(|k| rows.iter().map(|u| u[k]).collect())
    }

    /// The normal equations of the free parameters from the sums (the IRLS matrix).
    pub fn restrict(&self, s: &Sums<N, D>) -> NormalEquations {
        let n = self.free.len();
        let (a, g) = (s.total_a(), s.total_g());
        NormalEquations {
            jtwj: DMatrix::from_fn(n, n, |i, j| a[(self.free[i], self.free[j])]),
            jtwr: DVector::from_fn(n, |i, _| g[self.free[i]]),
            cost: s.cost.iter().sum(),
        }
    }

    /// The normal equations from the sums; where the solver steps by the
    /// Hessian their matrix is it, and the IRLS matrix comes beside.
    fn solver_equations(&self, s: &Sums<N, D>) -> (NormalEquations, Option<DMatrix<f64>>) {
        let mut ne = self.restrict(s);
        if !self.with_hessian() {
            return (ne, None);
        }
        let n = self.free.len();
        let h = s.total_hessian();
        let h = DMatrix::from_fn(n, n, |i, j| h[(self.free[i], self.free[j])]);
        // The Hessian only while it keeps every direction (ψ′ = 0 on most rows
        // would leave it near singular): else IRLS.
        if (0..n).all(|i| h[(i, i)] >= 1e-3 * ne.jtwj[(i, i)]) {
            let irls = std::mem::replace(&mut ne.jtwj, h);
            return (ne, Some(irls));
        }
        (ne, None)
    }
}

impl<M: Residuals<N, D, R>, const N: usize, const D: usize, R: RowSet<D>> LeastSquares
    for Problem<'_, M, N, D, R>
{
    fn normal_equations(&self, p: &DVector<f64>) -> Result<NormalEquations, argmin::core::Error> {
        let mut trials = self.trials.lock().map(|t| *t).unwrap_or_default();
        if self.probe.plain_passes {
            trials.cost_first = false;
        }
        let v = self.values(p);
        if let (Some(cur), true) = (trials.current, trials.cost_first) {
            let cost: f64 = self.costs(&v).iter().sum();
            if !(cost.is_finite() && cur - cost >= 0.0) {
                // Rejected: the solver uses only the cost.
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
        let sums = self.cached(&v).unwrap_or_else(|| self.full_sums(&v));
        let (ne, irls) = self.solver_equations(&sums);
        let accepted = trials
            .current
            .is_none_or(|cur| lm::all_finite(&ne) && cur - ne.cost >= 0.0);
        if accepted {
            trials.current = Some(ne.cost);
            self.keep(&v, sums);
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
