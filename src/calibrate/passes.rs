//! The calibration report's passes at the estimate, in order ([`build`]),
//! over any row model ([`RowModel`]: the paper's five terms and the term
//! library's set go the same way): identifiability ([`super::table`]), the
//! inverse normal matrix, the residual pass (residuals, leverages, the robust
//! sandwich's sums), outliers ([`super::outliers`]), the covariance and its
//! scale, lack of fit and χ² ([`super::fit_checks`]), warnings, the table.
//!
//! Only the residual pass sees the row model; what comes after it sees the
//! fit through a [`Context`].

use super::fit_checks::{axis_chi2, chi2_check, lack_of_fit};
use super::outliers::{outliers_and_wss, residual_rows, RowStats};
use super::problem::{Problem, RowModel};
use super::report::*;
use super::table::{identifiability, parameter_table};
use super::{CalibrationError, CalibrationSettings, Loss, Termination};
use crate::model::{rad_to_arcsec, AxisValues, ModelKind, Param, RigParams};
use crate::rig::{CalibrationStatus as Status, LogRows, Measurement};
use nalgebra::{DMatrix, DVector, SMatrix};
use rayon::prelude::*;

/// A fit at its solution, as the report's passes take it.
pub(super) struct Inputs<'a, 'b, M, const N: usize> {
    pub rows: &'a LogRows,
    pub settings: &'a CalibrationSettings,
    /// The problem at the solution: its row model, mask, noise model and loss.
    pub problem: &'a Problem<'b, M, N>,
    /// Every parameter's value at the solution.
    pub estimate: [f64; N],
    /// The normal equations of the free parameters there (the IRLS matrix).
    pub normal: &'a super::NormalEquations,
    pub has_sigma: bool,
    pub noise: NoiseSource,
    pub iterations: u64,
    pub termination: Termination,
    /// Residuals fitted: the rows times the measurement's dimension.
    pub n_residuals: usize,
}

/// What the passes after the residual pass need of a fit, whatever its row model.
pub(super) struct Context<'a> {
    pub rows: &'a LogRows,
    pub settings: &'a CalibrationSettings,
    pub noise: NoiseSource,
    pub n_residuals: usize,
    /// The number of free (fitted) parameters.
    pub n_free: usize,
    pub loss: Loss,
    /// The loss' per-axis scales (normalised units).
    pub scale: [f64; 3],
    /// The noise model's weight per axis where the rows give no sigmas.
    pub axis_weight: [f64; 3],
}

impl Context<'_> {
    /// √w per axis for a row (as [`Problem::sqrt_w`]).
    pub fn sqrt_w(&self, m: &Measurement) -> [f64; 3] {
        super::problem::sqrt_weights(&self.axis_weight, m)
    }
}

impl<M: RowModel<N>, const N: usize> Inputs<'_, '_, M, N> {
    fn context(&self) -> Context<'_> {
        Context {
            rows: self.rows,
            settings: self.settings,
            noise: self.noise,
            n_residuals: self.n_residuals,
            n_free: self.problem.free.len(),
            loss: self.problem.loss,
            scale: self.problem.scale,
            axis_weight: self.problem.axis_weight,
        }
    }
}

/// (JᵀWJ)⁻¹ of the free parameters spread over all `N`, zero for the fixed ones.
fn spread<const N: usize>(ai: &DMatrix<f64>, free: &[usize]) -> SMatrix<f64, N, N> {
    let mut m = SMatrix::<f64, N, N>::zeros();
    for (i, &fi) in free.iter().enumerate() {
        for (j, &fj) in free.iter().enumerate() {
            m[(fi, fj)] = ai[(i, j)];
        }
    }
    m
}

/// xᵀAx of a symmetric `a` from its upper triangle: (N² + N)/2 products
/// rather than the N² + N of A·x and a dot product (a row's leverage).
#[inline(always)]
fn quadratic_form<const N: usize>(a: &SMatrix<f64, N, N>, x: &[f64; N]) -> f64 {
    let mut q = 0.0;
    // Column by column (column-major storage): column j above the diagonal is a[..j].
    for (j, col) in a.as_slice().chunks_exact(N).enumerate() {
        let off: f64 = col[..j].iter().zip(x).map(|(a, x)| a * x).sum();
        q += x[j] * (col[j] * x[j] + 2.0 * off);
    }
    q
}

/// The sandwich's sums over the rows, per axis: Mₐ = ΣJ̃J̃ᵀ (upper
/// triangles until [`PassSums::finish`]), Σψ′, Σψ′² and Σψ²; and,
/// for every loss, the raw residuals' sum of squares per axis (rad²); and,
/// with a covariance, the objective's gradient Σω·u·J̃, ½Σu² (the normalised
/// residuals' half sum of squares, row by row), and per axis Σu² and Σh (as
/// [`RowStats::kept_sums`] forms them over every row: the same bits).
#[derive(Clone, Copy)]
pub(super) struct PassSums<const N: usize> {
    m: [SMatrix<f64, N, N>; 3],
    psi: [super::covariance::AxisPsi; 3],
    rss: [f64; 3],
    g: [f64; N],
    pub half_wss: f64,
    pub uu: [f64; 3],
    pub hh: [f64; 3],
}

impl<const N: usize> PassSums<N> {
    fn zero() -> Self {
        Self {
            m: [SMatrix::zeros(); 3],
            psi: Default::default(),
            rss: [0.0; 3],
            g: [0.0; N],
            half_wss: 0.0,
            uu: [0.0; 3],
            hh: [0.0; 3],
        }
    }
    fn add(self, o: Self) -> Self {
        Self {
            m: std::array::from_fn(|ax| self.m[ax] + o.m[ax]),
            psi: std::array::from_fn(|ax| {
                let (a, b) = (self.psi[ax], o.psi[ax]);
                super::covariance::AxisPsi {
                    n: a.n + b.n,
                    s1: a.s1 + b.s1,
                    s2: a.s2 + b.s2,
                    p2: a.p2 + b.p2,
                }
            }),
            rss: std::array::from_fn(|ax| self.rss[ax] + o.rss[ax]),
            g: std::array::from_fn(|i| self.g[i] + o.g[i]),
            half_wss: self.half_wss + o.half_wss,
            uu: std::array::from_fn(|ax| self.uu[ax] + o.uu[ax]),
            hh: std::array::from_fn(|ax| self.hh[ax] + o.hh[ax]),
        }
    }
    fn finish(mut self) -> Self {
        for m in &mut self.m {
            super::problem::mirror_upper(m);
        }
        self
    }
}

/// One row's share of the residual pass: its normalised residuals `su` and
/// leverages `sh`, and its terms of the sums (`ainv`: the spread inverse, where
/// the fit is determined).
#[inline(always)]
fn residual_row<M: RowModel<N>, const N: usize>(
    pr: &Problem<'_, M, N>,
    pm: &M::Prepared,
    m: &Measurement,
    ainv: Option<&SMatrix<f64, N, N>>,
    (su, sh): (&mut [f64; 3], &mut [f32; 3]),
    acc: &mut PassSums<N>,
) {
    let tuning = pr.loss.tuning();
    let robust = pr.loss != Loss::Squared;
    let (r, j) = pr.residual(pm, m);
    let sw = pr.sqrt_w(m);
    for ax in 0..3 {
        su[ax] = r[ax] * sw[ax];
        acc.rss[ax] += r[ax] * r[ax];
        let Some(ai) = ainv else { continue };
        let x: [f64; N] = std::array::from_fn(|i| j[(ax, i)] * sw[ax]);
        let c = tuning * pr.scale[ax];
        let (_, omega) = pr.loss.rho_weight(su[ax], c);
        sh[ax] = (omega * quadratic_form(ai, &x)) as f32;
        acc.half_wss += 0.5 * su[ax] * su[ax];
        acc.uu[ax] += su[ax] * su[ax];
        acc.hh[ax] += sh[ax] as f64;
        for (g, x) in acc.g.iter_mut().zip(&x) {
            *g += x * (omega * su[ax]);
        }
        if robust {
            let d = pr.loss.psi_slope(su[ax], c);
            super::problem::add_outer_upper(&mut acc.m[ax], &x, 1.0);
            let p = &mut acc.psi[ax];
            p.n += 1.0;
            p.s1 += d;
            p.s2 += d * d;
            p.p2 += (omega * su[ax]).powi(2);
        }
    }
}

/// The residual pass's outcome: the rows' statistics, the sandwich's sums
/// (robust loss, determined fit) and every sum of the pass.
type Pass<const N: usize> = (RowStats, Option<PassSums<N>>, PassSums<N>);

/// Stage 3, the residual pass: normalised residuals and, with a covariance,
/// leverages (robustly weighted) of every row; under a robust loss, in the
/// same pass over the model, the sandwich's sums (stage 3b); and the raw
/// residuals' sum of squares per axis.
/// The allocation is tried first, so that a log too large for memory is an
/// error ([`CalibrationError::OutOfMemory`]) rather than an abort.
fn residual_pass<M: RowModel<N>, const N: usize>(
    inp: &Inputs<'_, '_, M, N>,
    ainv: Option<&SMatrix<f64, N, N>>,
) -> Result<Pass<N>, CalibrationError> {
    let pr = inp.problem;
    let robust = ainv.is_some() && pr.loss != Loss::Squared;
    let n = inp.rows.len();
    let (mut u, mut h) = (Vec::new(), Vec::new());
    if u.try_reserve_exact(n).is_err() || h.try_reserve_exact(n).is_err() {
        return Err(CalibrationError::OutOfMemory {
            rows: n,
            bytes: n * (std::mem::size_of::<[f64; 3]>() + std::mem::size_of::<[f32; 3]>()),
        });
    }
    // Zeroed in parallel: the fresh pages are faulted in on both threads.
    u.par_extend(rayon::iter::repeat_n([0.0; 3], n));
    h.par_extend(rayon::iter::repeat_n([0.0; 3], n));
    let pm = &pr.model.prepare(&inp.estimate);
    let sums = u
        .par_chunks_mut(super::problem::CHUNK)
        .zip(h.par_chunks_mut(super::problem::CHUNK))
        .enumerate()
        .map(|(c, (us, hs))| {
            let mut acc = PassSums::zero();
            for (k, row) in us.iter_mut().zip(hs).enumerate() {
                let m = inp.rows.get(c * super::problem::CHUNK + k);
                residual_row(pr, pm, &m, ainv, row, &mut acc);
            }
            acc
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold(PassSums::zero(), PassSums::add);
    Ok((RowStats { u, h }, robust.then(|| sums.finish()), sums))
}

/// The RMS of the raw residuals (arcsec, from their sum of squares `rss`) and
/// the robust scale of the normalised ones, per axis.
fn residual_scales(n: usize, stats: &RowStats, rss: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let n = n as f64;
    let rms: [f64; 3] = std::array::from_fn(|ax| rad_to_arcsec((rss[ax] / n).sqrt()));
    let robust_scale = super::mad::mad_scales_of(stats.len(), |i| stats.u[i]);
    (rms, robust_scale)
}

/// Stage 3b (robust losses), the sandwich covariance of the free parameters
/// from the residual pass's sums ([`super::covariance::sandwich`]).
fn sandwich<const N: usize>(free: &[usize], sums: &PassSums<N>) -> Option<DMatrix<f64>> {
    let k = free.len();
    let pick = |m: &SMatrix<f64, N, N>| DMatrix::from_fn(k, k, |i, j| m[(free[i], free[j])]);
    super::covariance::sandwich(&sums.m.each_ref().map(pick), &sums.psi)
}

/// The down-weighted residuals (IRLS weight below
/// [`super::breakdown::DOWN_WEIGHT`]) whose row's leverage at full weight,
/// q/(1 + (1 − ω)q) with q = J̃ᵀ(JᵀWJ)⁻¹J̃ of the robust fit's matrix (the
/// pass' leverage is ω·q), is at least [`super::breakdown::CARRY_LEVERAGE`]:
/// (log line, axis, that leverage). None under the squared loss.
fn carriers(ctx: &Context<'_>, stats: &RowStats) -> Vec<(usize, &'static str, f64)> {
    use super::breakdown::{CARRY_LEVERAGE, DOWN_WEIGHT};
    if ctx.loss == Loss::Squared {
        return Vec::new();
    }
    let tuning = ctx.loss.tuning();
    let mut out = Vec::new();
    for (i, (u, h)) in stats.u.iter().zip(&stats.h).enumerate() {
        for ax in 0..3 {
            let omega = ctx.loss.rho_weight(u[ax], tuning * ctx.scale[ax]).1;
            if omega >= DOWN_WEIGHT {
                continue;
            }
            let q = h[ax] as f64 / omega.max(1e-300);
            let full = q / (1.0 + (1.0 - omega) * q);
            if full >= CARRY_LEVERAGE {
                out.push((ctx.rows.get(i).line, ["yaw", "roll", "pitch"][ax], full));
            }
        }
    }
    out
}

/// Stage 9, the warnings on conditioning, the model, the loss and the solver.
fn fit_warnings(
    ctx: &Context<'_>,
    estimate: &[f64],
    ident: &Identifiability,
    termination: Termination,
    n_outliers: usize,
) -> Vec<String> {
    let s = ctx.settings;
    let mut warnings = Vec::new();
    let condition = ident.condition_number.unwrap_or(f64::INFINITY);
    if ident.undetermined.is_empty() && condition > s.condition_warning {
        warnings.push(format!(
            "the parameters are ill-conditioned in this log: condition number {condition:.3e} of the column-scaled Jacobian (warning above {:.0e}); their uncertainties are large and strongly correlated",
            s.condition_warning
        ));
    }
    if s.model == ModelKind::Closed {
        let dmax = rad_to_arcsec(estimate[0].abs().max(estimate[1].abs()));
        if dmax > 300.0 {
            warnings.push(format!(
                "the closed form is first order in delta: at |delta| = {dmax:.0}\" it departs from the exact chain by far more than 0.08\" (docs/MODEL.md §4); its estimates are biased: fit with --model exact"
            ));
        }
    }
    if ctx.loss == Loss::Squared && n_outliers > 0 {
        warnings.push(format!(
            "{n_outliers} residuals are outliers under the squared loss, which they pull on: consider --loss huber or --loss cauchy"
        ));
    }
    if termination == Termination::MaxIterations {
        warnings.push(format!(
            "the solver stopped at its iteration limit ({}) before converging",
            s.max_iterations
        ));
    }
    warnings
}

/// The covariance of the free parameters and how it was formed: the robust
/// sandwich under a robust loss, else (JᵀWJ)⁻¹, scaled by the residual
/// variance `wss/(m − k)` when the noise is unknown (k the free parameters).
fn covariance(
    ctx: &Context<'_>,
    ainv: Option<&DMatrix<f64>>,
    sandwich: Option<DMatrix<f64>>,
    wss: f64,
) -> (Option<DMatrix<f64>>, CovarianceMethod) {
    let (m, k) = (ctx.n_residuals as f64, ctx.n_free as f64);
    if ctx.loss != Loss::Squared
        && let Some(c) = ainv.and(sandwich)
    {
        return (Some(c), CovarianceMethod::Sandwich);
    }
    if ctx.noise.is_absolute() {
        (ainv.cloned(), CovarianceMethod::InverseNormal)
    } else {
        (
            ainv.map(|a| super::covariance::scaled_by_residual_variance(a, wss, m, k)),
            CovarianceMethod::ScaledInverseNormal,
        )
    }
}

/// The robust scale as reported: σ units with known noise, else arcsec (u·σ_axis).
fn reported_robust_scale(ctx: &Context<'_>, scale: [f64; 3]) -> [f64; 3] {
    if ctx.noise.is_absolute() {
        scale
    } else {
        std::array::from_fn(|ax| rad_to_arcsec(scale[ax] / ctx.axis_weight[ax].sqrt()))
    }
}

/// The instrument's stated noise (arcsec) where it weighted the fit.
fn instrument_noise_arcsec(ctx: &Context<'_>) -> Option<AxisValues> {
    let n = ctx
        .settings
        .instrument_noise
        .filter(|_| ctx.noise == NoiseSource::Instrument)?;
    Some(AxisValues::new(n.map(rad_to_arcsec)))
}

/// Stage 7's χ² checks against the stated noise, and their warnings.
struct NoiseChecks {
    chi2: Option<Chi2Check>,
    per_axis: Vec<AxisChi2>,
    warnings: Vec<String>,
}

/// Stage 7, χ² against the stated noise: over the `used` residuals (sigma
/// columns; `wss` their weighted sum of squares) and per axis (any stated
/// noise), from the rows' statistics and outlier flags.
fn noise_checks(
    ctx: &Context<'_>,
    has_sigma: bool,
    (stats, flags): (&RowStats, &[u8]),
    wss: f64,
    used: f64,
) -> NoiseChecks {
    let k = ctx.n_free as f64;
    let mut warnings = Vec::new();
    let chi2 = has_sigma.then(|| {
        let (check, warning) = chi2_check(wss, (used - k).max(1.0));
        warnings.extend(warning);
        check
    });
    let per_axis = if ctx.noise.is_absolute() {
        let (tests, w) = axis_chi2(ctx, stats, flags, ctx.loss != Loss::Squared);
        warnings.extend(w);
        tests
    } else {
        Vec::new()
    };
    NoiseChecks {
        chi2,
        per_axis,
        warnings,
    }
}

/// A report as [`build_checked`] builds it.
pub(super) struct Built {
    pub report: CalibrationReport,
    /// How far the estimate is from the optimum of the normal equations formed
    /// at it in the residual pass: the largest component of the Gauss–Newton
    /// step from it, in standard errors (None when the fit is undetermined).
    pub remaining: Option<f64>,
    /// The free parameters' covariance (rad², plain ratios; None when undetermined).
    pub covariance: Option<DMatrix<f64>>,
}

/// Stages 1 and 2: what the log determines, and (JᵀWJ)⁻¹ of the free
/// parameters where it determines them all.
fn identify<M: RowModel<N>, const N: usize>(
    inp: &Inputs<'_, '_, M, N>,
    ctx: &Context<'_>,
) -> (Identifiability, Option<DMatrix<f64>>) {
    let free = &inp.problem.free;
    let names: Vec<&str> = free.iter().map(|&i| M::name(i)).collect();
    let ident = identifiability(ctx, free, &names, &inp.normal.jtwj);
    let ainv = ident.undetermined.is_empty();
    let ainv = ainv
        .then(|| super::covariance::inverse_normal(&inp.normal.jtwj))
        .flatten();
    (ident, ainv)
}

/// Builds the report of a finished fit, stage by stage.
pub(super) fn build<M: RowModel<N>, const N: usize>(
    inp: Inputs<'_, '_, M, N>,
) -> Result<CalibrationReport, CalibrationError> {
    Ok(build_checked(inp)?.report)
}

/// [`build`], with the step left ([`Built::remaining`]: a fit that ended
/// with an unevaluated final step is confirmed by it) and the covariance.
pub(super) fn build_checked<M: RowModel<N>, const N: usize>(
    inp: Inputs<'_, '_, M, N>,
) -> Result<Built, CalibrationError> {
    let ctx = &inp.context();
    let free = &inp.problem.free;
    let k = free.len() as f64;
    let (ident, ainv) = identify(&inp, ctx);
    let determined = ident.undetermined.is_empty();
    let ainv_n = ainv.as_ref().map(|ai| spread::<N>(ai, free));
    let (stats, sandwich_sums, pass_sums) = residual_pass(&inp, ainv_n.as_ref())?;
    let remaining = ainv
        .as_ref()
        .map(|a| remaining_step(ctx, free, a, &pass_sums));
    let (rms, robust_scale) = residual_scales(inp.rows.len(), &stats, pass_sums.rss);
    let m = inp.n_residuals as f64;
    let pass = ainv.is_some().then_some(&pass_sums);
    let (outliers, flags, studentizer, wss) = outliers_and_wss(ctx, &stats, &robust_scale, pass);
    let robust = ctx.loss != Loss::Squared;
    let used = m - if robust { outliers.len() as f64 } else { 0.0 };
    let sandwich = sandwich_sums.and_then(|ss| sandwich(free, &ss));
    let (cov, method) = covariance(ctx, ainv.as_ref(), sandwich, wss);
    let (lack_of_fit, mut warnings) = lack_of_fit(ctx, &stats);
    warnings.extend(super::breakdown::carrier_warning(&carriers(ctx, &stats)));
    let noise = noise_checks(ctx, inp.has_sigma, (&stats, &flags), wss, used);
    warnings.extend(noise.warnings);
    let (chi2, chi2_per_axis) = (noise.chi2, noise.per_axis);
    let (parameters, covariance, correlation) =
        parameter_table(inp.settings, &inp.estimate, free, cov.as_ref());
    let n_out = outliers.len();
    let fw = fit_warnings(ctx, &inp.estimate, &ident, inp.termination, n_out);
    warnings.extend(fw);
    let residuals = if inp.settings.keep_residuals {
        residual_rows(ctx, &stats, &flags, &studentizer)
    } else {
        Vec::new()
    };
    let residual_stats = inp
        .settings
        .keep_residual_stats
        .then(|| super::residuals::Residuals::new(ctx, stats, flags, &studentizer));
    let robust_scale = reported_robust_scale(ctx, robust_scale);
    let absolute_std = inp.noise.is_absolute() && method != CovarianceMethod::Sandwich;
    let report = CalibrationReport {
        parameters,
        correlation,
        covariance_arcsec2: covariance,
        parameter_order: Param::ALL.to_vec(),
        residual_rms_arcsec: AxisValues::new(rms),
        residual_robust_scale: AxisValues::new(robust_scale),
        model: inp.settings.model,
        loss: ctx.loss,
        n_rows: inp.rows.len(),
        status: Status::of(determined, inp.termination),
        weighting: Weighting::with_noise(inp.noise, ctx.loss),
        iterations: inp.iterations,
        termination: inp.termination,
        final_cost: finite(inp.normal.cost),
        identifiability: ident,
        chi2,
        lack_of_fit,
        std_dof: (!absolute_std).then(|| (inp.rows.len() as f64 - k / 3.0).max(1.0)),
        outlier_threshold: studentizer.bound.iter().fold(0.0, |a: f64, &b| a.max(b)),
        outliers,
        warnings,
        source_log: None,
        noise_source: Some(inp.noise),
        instrument_noise_arcsec: instrument_noise_arcsec(ctx),
        covariance_method: Some(method),
        chi2_per_axis,
        robust_comparison: None,
        terms: None,
        residuals,
        residual_stats,
        params: RigParams::from_array(std::array::from_fn(|i| inp.estimate[i])),
    };
    Ok(Built {
        report,
        remaining,
        covariance: cov,
    })
}

/// The largest component, in standard errors (the residual variance's), of the
/// Gauss–Newton step (JᵀWJ)⁻¹·g from the estimate, `ainv` the inverse and `g`
/// the gradient of the residual pass, over the free parameters.
fn remaining_step<const N: usize>(
    ctx: &Context<'_>,
    free: &[usize],
    ainv: &DMatrix<f64>,
    sums: &PassSums<N>,
) -> f64 {
    let g = DVector::from_iterator(free.len(), free.iter().map(|&i| sums.g[i]));
    let dof = (ctx.n_residuals as f64 - free.len() as f64).max(1.0);
    super::covariance::step_in_sigmas(ainv, &g, 2.0 * sums.half_wss / dof)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quadratic form from the upper triangle against xᵀ(Ax), formed in full.
    #[test]
    fn the_quadratic_form_is_x_a_x() {
        let b = SMatrix::<f64, 7, 7>::from_fn(|i, j| ((3 * i + 5 * j) % 11) as f64 - 4.5);
        let a = b * b.transpose();
        let x: [f64; 7] = std::array::from_fn(|i| (i as f64 - 2.7) * 0.31);
        let v = nalgebra::SVector::<f64, 7>::from(x);
        let want = v.dot(&(a * v));
        assert!((quadratic_form(&a, &x) - want).abs() < 1e-12 * want.abs().max(1.0));
        assert!(
            want.abs() > 1.0,
            "a form that cannot be told from zero: {want}"
        );
    }
}
