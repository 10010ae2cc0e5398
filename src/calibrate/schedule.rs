//! The one stage schedule of a fit, over any [`RowModel`]: plain least squares
//! (weighted by sigmas where given), the axes re-weighted by their residual
//! variances where the noise is not stated, the robust rounds under a robust
//! loss (the MAD scale taken again before each of the two), each stage a
//! Levenberg–Marquardt run ([`super::lm`]); a long log (at least four times
//! [`WARM_ROWS`] rows) starts from the fit of a sample of it; and a stage may
//! end with an unevaluated final Gauss–Newton step, which is then confirmed.
//!
//! Two choices differ between the paper's five terms and a fit of the term
//! library ([`Schedule::PAPER`], [`Schedule::TERMS`]); they keep the answers
//! of the two fits this engine replaced to the last bits (the pins of
//! `tests/pinned_fits.rs`):
//!
//! - the final-step tolerance: 5e-2 for the five terms, whose standard errors
//!   are those of nearly uncorrelated parameters; 0.5 for the terms, whose
//!   conditional standard errors the strongly correlated terms make small (the
//!   step from a sample's optimum measures about 0.1 there, 2e-2 for the five);
//! - the long log's start: the five terms fit the sample by the plain stage
//!   alone and then run every stage on every row (each a step or two: the
//!   5×5 passes are cheap); the terms run every stage on the sample and only
//!   the last on every row (the 12×12 passes are not), with the axes'
//!   variances taken again from every row without a further run.

use super::lm::{LevenbergMarquardt, NormalEquations, Termination};
use super::mad::mad_scales_of;
use super::problem::{Problem, Residuals, RowModel, RowSet};
use super::{covariance, CalibrationError, CalibrationSettings, FitStage, Loss};
use crate::rig::LogRows;
use argmin::core::{Executor, State};
use nalgebra::DVector;

/// Rows of the sample whose fit starts the fit of a log of at least four times as many.
pub const WARM_ROWS: usize = 25_000;

/// The initial damping (relative) of a long log's last stage, which starts at
/// the sample's optimum: from there a Gauss–Newton step is the step, so that
/// one step, not two, reaches the full log's optimum (λ grows as usual if a
/// step is rejected).
const WARM_LAMBDA: f64 = 1e-12;

/// The largest Gauss–Newton step (in standard errors) left at the end of an
/// unevaluated final step, as its confirming pass finds it, for the fit to
/// stand; above it the fit goes on from there with every step evaluated.
pub(super) const FINAL_STEP_CHECK: f64 = 1e-3;

/// How a long log starts (see the module's notes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum WarmStart {
    /// The sample's plain stage, then every stage on every row.
    PlainStage,
    /// Every stage on the sample, then the last on every row.
    LastStage,
}

/// The two choices of the schedule that depend on the term set (see the module's notes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Schedule {
    /// The final-step tolerance, in the units of `lm.step_tol`
    /// (|δᵢ|·√(JᵀWJ)ᵢᵢ / √cost): a nearly undamped Gauss–Newton step below it
    /// is taken without evaluating its end.
    pub final_step_tol: f64,
    /// How a long log starts.
    pub warm: WarmStart,
}

impl Schedule {
    /// The paper's five terms: on this rig's nearly linear model a final step
    /// below 5e-2 lands within about 1e-4 σ of its end's optimum; it admits
    /// the one step from a long log's sample optimum (about 2e-2). The plain
    /// and axis-weight stages may end with one; the report's pass confirms it.
    pub const PAPER: Schedule = Schedule {
        final_step_tol: 5e-2,
        warm: WarmStart::PlainStage,
    };
    /// The term library: ten times the five terms' tolerance, because the step
    /// from the sample's optimum is measured against the conditional standard
    /// errors (about 0.1 on the 100k and 1M logs) for a step of a few σ, after
    /// which the step left is below 1e-5σ. Only a long log's last plain stage
    /// takes one, confirmed by a pass forming only the gradient.
    pub const TERMS: Schedule = Schedule {
        final_step_tol: 0.5,
        warm: WarmStart::LastStage,
    };
}

/// Explicit options of a fit for the tests of its shortcuts (never set by a calibration).
#[derive(Debug)]
pub(super) struct FitOptions {
    /// Test switches and counts the problem reports to.
    pub probe: super::problem::Probe,
    /// The final-step tolerance instead of the schedule's (0: every step evaluated).
    pub final_step_tol: Option<f64>,
    /// The final step's confirmation tolerance instead of [`FINAL_STEP_CHECK`].
    pub final_step_check: Option<f64>,
    /// Whether a long log starts from its sample's fit.
    pub warm_start: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            probe: Default::default(),
            final_step_tol: None,
            final_step_check: None,
            warm_start: true,
        }
    }
}

impl FitOptions {
    /// The final-step tolerance of a stage that takes one at `tol` (0 stays 0).
    fn final_step(&self, tol: f64) -> f64 {
        match self.final_step_tol {
            Some(t) if tol > 0.0 => t,
            _ => tol,
        }
    }
    fn check(&self) -> f64 {
        self.final_step_check.unwrap_or(FINAL_STEP_CHECK)
    }
}

/// One Levenberg–Marquardt run's outcome (or a schedule's: the iterations added up).
pub(super) struct LmRun<'a, M, const N: usize, const D: usize = 3, R = LogRows> {
    /// The free parameters at the solution.
    pub p: DVector<f64>,
    pub iterations: u64,
    pub termination: Termination,
    /// The normal equations at the solution (the IRLS matrix where the solver
    /// stepped by the Hessian).
    pub normal: NormalEquations,
    /// Where `normal` was formed: `p`, or the start of a final step.
    pub normal_at: DVector<f64>,
    /// The problem, handed back for the next stage.
    pub problem: Problem<'a, M, N, D, R>,
    /// A robust fit that stayed far from its squared-loss fit
    /// ([`super::breakdown`]).
    pub breakdown: Option<super::breakdown::Breakdown>,
}

impl<M: Residuals<N, D, R>, const N: usize, const D: usize, R: RowSet<D>> LmRun<'_, M, N, D, R> {
    /// Every parameter's value at the solution.
    pub fn values(&self) -> [f64; N] {
        self.problem.values(&self.p)
    }
}

/// One stage's Levenberg–Marquardt run from `start`, ending with an
/// unevaluated final step below `final_step` (0: every step evaluated). The
/// re-weighted stage forms its first trials' cost first: it starts next to its
/// optimum. Calls `observer(iterations, cost)` at the end.
pub(super) fn run_stage<'a, M, const N: usize, const D: usize, R>(
    mut problem: Problem<'a, M, N, D, R>,
    start: DVector<f64>,
    s: &CalibrationSettings,
    stage: FitStage,
    final_step: f64,
    observer: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a, M, N, D, R>, CalibrationError>
where
    M: Residuals<N, D, R>,
    R: RowSet<D>,
{
    let fail = |message: String| CalibrationError::Solver { stage, message };
    problem.start_run(stage == FitStage::AxisWeights);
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
    if let Some(irls) = problem.take_irls(&p) {
        normal.jtwj = irls;
    }
    Ok(LmRun {
        p,
        iterations,
        termination,
        normal,
        normal_at,
        problem,
        breakdown: None,
    })
}

/// Weights each axis by its residual variance at `v` (the objective there
/// from the kept sums, or a cost pass); false, and nothing changed, when the
/// residuals vanish.
pub(super) fn set_axis_weights<M, const N: usize, const D: usize, R>(
    problem: &mut Problem<'_, M, N, D, R>,
    v: &[f64; N],
) -> bool
where
    M: Residuals<N, D, R>,
    R: RowSet<D>,
{
    let (n, k) = (problem.rows.len() as f64, problem.free.len() as f64);
    let cost = problem.cost_at(v);
    let d = D as f64;
    let var: [f64; D] =
        std::array::from_fn(|a| 2.0 * cost[a] / problem.axis_weight[a] / (n - k / d).max(1.0));
    let vmax = var.iter().fold(0.0f64, |a, &b| a.max(b));
    if vmax <= 0.0 {
        return false;
    }
    problem.axis_weight = var.map(|v| 1.0 / v.max(vmax * 1e-6).max(1e-300));
    true
}

/// Stage 2 (noise not stated): weights each axis by its residual variance at
/// `run`'s normal equations (the start of a final step) and fits again from
/// there; `run` itself when the residuals vanish.
pub(super) fn reweight_axes<'a, M, const N: usize, const D: usize, R>(
    mut run: LmRun<'a, M, N, D, R>,
    s: &CalibrationSettings,
    final_step: f64,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a, M, N, D, R>, CalibrationError>
where
    M: Residuals<N, D, R>,
    R: RowSet<D>,
{
    let at = run.problem.values(&run.normal_at);
    if !set_axis_weights(&mut run.problem, &at) {
        return Ok(run);
    }
    let (problem, start) = (run.problem, run.normal_at);
    let next = run_stage(
        problem,
        start,
        s,
        FitStage::AxisWeights,
        final_step,
        progress,
    )?;
    Ok(LmRun {
        iterations: run.iterations + next.iterations,
        ..next
    })
}

/// Sets the robust loss and its scale: with absolute noise (sigma columns,
/// the instrument's stated noise) the stated noise itself (a scale of 1 in
/// normalised units; the χ² tests check it), not the MAD of a few dozen
/// residuals; without, the MAD of the normalised residuals at `p` is the
/// axis' noise and weights the axis.
fn robust_weights<M: RowModel<N>, const N: usize>(
    problem: &mut Problem<'_, M, N>,
    p: &DVector<f64>,
    loss: Loss,
) {
    problem.loss = loss;
    if problem.absolute {
        problem.scale = [1.0; 3];
        return;
    }
    let u = problem.normalised_residuals(&problem.values(p));
    let mad = mad_scales_of(u[0].len(), |i| [u[0][i], u[1][i], u[2][i]]).map(|m| m.max(1e-12));
    problem.axis_weight = std::array::from_fn(|a| problem.axis_weight[a] / (mad[a] * mad[a]));
    problem.scale = [1.0; 3];
}

/// Stage 3 (robust loss): scales by the MAD and reweights iteratively,
/// `rounds` times, so that the scale follows the robust fit.
fn robust_rounds<'a, M: RowModel<N>, const N: usize>(
    mut run: LmRun<'a, M, N>,
    s: &CalibrationSettings,
    rounds: usize,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a, M, N>, CalibrationError> {
    for _ in 0..rounds {
        robust_weights(&mut run.problem, &run.p, s.loss);
        let (problem, p) = (run.problem, run.p);
        let next = run_stage(problem, p, s, FitStage::Robust, 0.0, progress)?;
        run = LmRun {
            iterations: run.iterations + next.iterations,
            ..next
        };
    }
    Ok(run)
}

/// The stages from `start`: plain, the axes re-weighted where the noise is
/// not absolute, and with `robust` the two robust rounds under a robust loss;
/// the first two may end with an unevaluated final step below `final_step`.
pub(super) fn fit_stages<'a, M: RowModel<N>, const N: usize>(
    problem: Problem<'a, M, N>,
    start: DVector<f64>,
    s: &CalibrationSettings,
    final_step: f64,
    robust: bool,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a, M, N>, CalibrationError> {
    let mut run = run_stage(problem, start, s, FitStage::Plain, final_step, progress)?;
    if !run.problem.absolute {
        run = reweight_axes(run, s, final_step, progress)?;
    }
    if robust && s.loss != Loss::Squared {
        let squared = (run.p.clone(), run.normal.jtwj.clone());
        run = robust_rounds(run, s, 2, progress)?;
        run = breakdown_restart(run, &squared, s, progress)?;
    }
    Ok(run)
}

/// The breakdown diagnostic's restart ([`super::breakdown`]): a robust fit
/// further than [`super::breakdown::FAR_SIGMAS`] from the squared-loss fit
/// `squared` (its free parameters and JᵀWJ) is compared with it under the
/// final robust objective (its scale and weights); where the squared-loss
/// fit's cost is lower, the robust stage runs again from it and its solution
/// (of lower cost still) is kept. A fit still far is diagnosed.
fn breakdown_restart<'a, M: RowModel<N>, const N: usize>(
    run: LmRun<'a, M, N>,
    squared: &(DVector<f64>, nalgebra::DMatrix<f64>),
    s: &CalibrationSettings,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a, M, N>, CalibrationError> {
    use super::breakdown::{diagnose, moved_in_sigmas, FAR_SIGMAS};
    if moved_in_sigmas(&run.p, &squared.0, &squared.1) <= FAR_SIGMAS {
        return Ok(run);
    }
    let cost = |pr: &Problem<'_, M, N>, p: &DVector<f64>| -> f64 {
        pr.cost_at(&pr.values(p)).iter().sum()
    };
    let mut run = run;
    if cost(&run.problem, &squared.0) < cost(&run.problem, &run.p) {
        let (problem, iterations) = (run.problem, run.iterations);
        let next = run_stage(
            problem,
            squared.0.clone(),
            s,
            FitStage::Robust,
            0.0,
            progress,
        )?;
        run = LmRun {
            iterations: iterations + next.iterations,
            ..next
        };
    }
    run.breakdown = diagnose(&run.problem, &run.p, squared);
    Ok(run)
}

/// The sample whose fit starts a long log's: every k-th row, [`WARM_ROWS`] of
/// them, of a log of at least four times as many (None for a shorter log).
pub(super) fn warm_sample(rows: &LogRows) -> Option<LogRows> {
    (rows.len() >= 4 * WARM_ROWS).then(|| {
        let stride = rows.len().div_ceil(WARM_ROWS);
        rows.iter().step_by(stride).collect()
    })
}

/// [`WarmStart::PlainStage`]: the fit of `problem` from `start`, a long
/// log's from its sample's plain stage (the same problem on every k-th row),
/// then every stage with final steps ([`Schedule::PAPER`]). The caller
/// confirms a final step at the end ([`Termination::FinalStep`]).
pub(super) fn fit_from_plain_sample<'a, M: RowModel<N> + Clone, const N: usize>(
    problem: Problem<'a, M, N>,
    start: DVector<f64>,
    s: &CalibrationSettings,
    opts: &FitOptions,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<LmRun<'a, M, N>, CalibrationError> {
    let tol = opts.final_step(Schedule::PAPER.final_step_tol);
    let sample = warm_sample(problem.rows).filter(|_| opts.warm_start);
    let (start, warm_iterations) = match sample {
        Some(sample) => {
            let sampled = problem.with_rows(&sample);
            match run_stage(sampled, start.clone(), s, FitStage::Plain, tol, progress) {
                Ok(run) if run.p.iter().all(|v| v.is_finite()) => (run.p, run.iterations),
                _ => (start, 0),
            }
        }
        None => (start, 0),
    };
    let mut run = fit_stages(problem, start, s, tol, true, progress)?;
    run.iterations += warm_iterations;
    Ok(run)
}

/// [`WarmStart::LastStage`]: a long log's fit from the sample's fit `warm`
/// (every stage on the sample, its weights and loss in `problem`, which
/// starts at its optimum): the last stage on every row. Under a robust loss
/// one robust round (its MAD scale from every row's residuals); under the
/// squared loss the plain stage with the final step ([`last_plain_stage`]),
/// and, noise not stated, the axes' variances from every row's residuals (the
/// kept sums re-weighted, no run: the optimum they would move to is a
/// negligible fraction of σ from this one).
pub(super) fn fit_last_stage<'a, M: RowModel<N>, const N: usize>(
    problem: Problem<'a, M, N>,
    warm_iterations: u64,
    s: &CalibrationSettings,
    opts: &FitOptions,
) -> Result<LmRun<'a, M, N>, CalibrationError> {
    let x0 = problem.free_of(&problem.base);
    let mut sg = s.clone();
    sg.lm.initial_lambda = sg.lm.initial_lambda.min(WARM_LAMBDA);
    let (robust, absolute) = (problem.loss != Loss::Squared, problem.absolute);
    let mut run = if robust {
        let mut problem = problem;
        robust_weights(&mut problem, &x0, s.loss);
        run_stage(problem, x0, &sg, FitStage::Robust, 0.0, &mut |_, _| {})?
    } else {
        last_plain_stage(problem, x0, &sg, opts)?
    };
    run.iterations += warm_iterations;
    if !robust && !absolute {
        let v = run.values();
        set_axis_weights(&mut run.problem, &v);
    }
    Ok(run)
}

/// The long log's last stage under the squared loss, from the sample's
/// optimum: one pass with the full sums at the start, the Gauss–Newton step
/// taken unevaluated when it is nearly undamped and below
/// [`Schedule::TERMS`]' tolerance and then confirmed by one pass forming
/// only the gradient ([`confirm_final_step`]); where the step left is
/// larger, the stage goes on from the step's end with every step evaluated.
fn last_plain_stage<'a, M: RowModel<N>, const N: usize>(
    problem: Problem<'a, M, N>,
    x0: DVector<f64>,
    s: &CalibrationSettings,
    opts: &FitOptions,
) -> Result<LmRun<'a, M, N>, CalibrationError> {
    let tol = opts.final_step(Schedule::TERMS.final_step_tol);
    let quiet = &mut |_, _| {};
    let run = run_stage(problem, x0, s, FitStage::Plain, tol, quiet)?;
    if run.termination != Termination::FinalStep || confirm_final_step(&run, opts) {
        return Ok(run);
    }
    let (problem, p) = (run.problem, run.p);
    let next = run_stage(problem, p, s, FitStage::Plain, 0.0, quiet)?;
    Ok(LmRun {
        iterations: run.iterations + next.iterations,
        ..next
    })
}

/// Confirms the unevaluated final step to `run.p`: one pass at its end
/// forms the gradient and the objective ([`Problem::gradient`]), and the
/// Gauss–Newton step left there, (JᵀWJ)⁻¹g with JᵀWJ formed at the step's
/// start (the last accepted point, whose sums are kept), must be at most
/// the check's standard errors (the residual variance's where the noise is
/// not stated) in every free parameter. Then the sums at the end (JᵀWJ of the
/// start, about 1e−8 relative from the end's; the end's gradient and
/// objective, exact) are kept for the passes after the fit; otherwise false
/// and nothing kept.
fn confirm_final_step<M: RowModel<N>, const N: usize>(
    run: &LmRun<'_, M, N>,
    opts: &FitOptions,
) -> bool {
    let problem = &run.problem;
    // The final step starts at the last accepted point, whose sums are the kept ones.
    let Some(at_start) = problem.kept_at_current_weights() else {
        return false;
    };
    let end = run.values();
    let (g, cost) = problem.gradient(&end);
    let sums = super::problem::Sums {
        g,
        cost,
        ..at_start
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
    let left = covariance::step_in_sigmas(&ainv, &ne.jtwr, s2);
    if let Ok(mut l) = problem.probe.step_left.lock() {
        *l = Some(left);
    }
    if left.is_nan() || left > opts.check() {
        return false;
    }
    problem.keep(&end, sums);
    true
}
