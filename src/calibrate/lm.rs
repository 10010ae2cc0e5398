//! Levenberg–Marquardt as an argmin [`Solver`], for problems that
//! accumulate their normal equations in one streaming pass.
//!
//! argmin has no Levenberg–Marquardt; this one follows its
//! `GaussNewton` solver's shape (`init`, `next_iter`, `terminate`), with
//! Marquardt's diagonal scaling and Nielsen's update of the damping.

use argmin::core::{
    Error, IterState, Problem, Solver, State, TerminationReason, TerminationStatus, KV,
};
use nalgebra::{DMatrix, DVector};

use crate::settings::{check, Allowed, SettingError, Validate};

crate::named_enum! {
    /// Why a Levenberg–Marquardt run stopped: argmin's own reasons and this
    /// solver's exits, by name (the name is the text argmin reports).
    ///
    /// ```
    /// use dockcal::calibrate::Termination;
    /// assert_eq!(Termination::MaxIterations.to_string(), "Maximum number of iterations reached");
    /// assert_eq!("step below tolerance".parse::<Termination>().unwrap(), Termination::StepBelowTolerance);
    /// ```
    pub enum Termination ("termination") {
        /// The iteration limit was reached (argmin's `MaxItersReached`).
        MaxIterations = "Maximum number of iterations reached",
        /// The last step was negligible against the standard errors.
        StepBelowTolerance = "step below tolerance",
        /// The last accepted step decreased the cost by a negligible fraction.
        CostChangeBelowTolerance = "cost change below tolerance",
        /// The last step, a nearly undamped Gauss–Newton step of at most the final-step
        /// tolerance ([`LevenbergMarquardt::with_final_step`]), was taken without
        /// evaluating its end.
        FinalStep = "final Gauss-Newton step",
        /// The damping grew past its limit without a decrease of the cost.
        DampingAtLimit = "no further decrease (damping at its limit)",
        /// argmin's `TargetCostReached`.
        TargetCost = "Target cost value reached",
        /// argmin's `SolverConverged`.
        SolverConverged = "Solver converged",
        /// argmin's `Interrupt`.
        Interrupt = "Interrupt",
        /// argmin's `Timeout`.
        Timeout = "Timeout reached",
        /// No reason recorded (or a solver exit this solver does not make).
        Unknown = "unknown" | "Undefined",
    }
}

impl Termination {
    /// The termination from argmin's reason, with `exit`, the solver's own
    /// exit, standing for a `SolverExit`.
    ///
    /// ```
    /// use argmin::core::TerminationReason;
    /// use dockcal::calibrate::Termination;
    /// let t = Termination::from_argmin(Some(&TerminationReason::MaxItersReached), None);
    /// assert_eq!(t, Termination::MaxIterations);
    /// let exit = TerminationReason::SolverExit("any text".into());
    /// let t = Termination::from_argmin(Some(&exit), Some(Termination::DampingAtLimit));
    /// assert_eq!(t, Termination::DampingAtLimit);
    /// ```
    pub fn from_argmin(reason: Option<&TerminationReason>, exit: Option<Termination>) -> Self {
        match reason {
            Some(TerminationReason::MaxItersReached) => Termination::MaxIterations,
            Some(TerminationReason::TargetCostReached) => Termination::TargetCost,
            Some(TerminationReason::SolverConverged) => Termination::SolverConverged,
            Some(TerminationReason::Interrupt) => Termination::Interrupt,
            Some(TerminationReason::Timeout) => Termination::Timeout,
            Some(TerminationReason::SolverExit(_)) => exit.unwrap_or(Termination::Unknown),
            None => Termination::Unknown,
        }
    }
}

/// The normal equations of a weighted least-squares problem at one point.
///
/// For residuals `r = y − f(p)` with Jacobian `J = ∂f/∂p` and weights `W`:
/// `jtwj = JᵀWJ`, `jtwr = JᵀWr`, and `cost` is the objective (½ Σ w r² for
/// the squared loss, its robust counterpart otherwise).
#[derive(Debug, Clone, PartialEq)]
pub struct NormalEquations {
    /// JᵀWJ.
    pub jtwj: DMatrix<f64>,
    /// JᵀWr.
    pub jtwr: DVector<f64>,
    /// The objective.
    pub cost: f64,
}

/// A least-squares problem that can form its normal equations at a point.
pub trait LeastSquares {
    /// The normal equations at `p`.
    fn normal_equations(&self, p: &DVector<f64>) -> Result<NormalEquations, Error>;
}

/// Settings of [`LevenbergMarquardt`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmSettings {
    /// Initial damping λ relative to the largest diagonal of JᵀWJ.
    pub initial_lambda: f64,
    /// Converged when the accepted step decreases the cost by less than this fraction.
    pub cost_rtol: f64,
    /// Converged when every step component is below this many standard errors
    /// (|δᵢ|·√(JᵀWJ)ᵢᵢ / √max(cost, tiny)).
    pub step_tol: f64,
    /// Gives up when λ grows past this.
    pub max_lambda: f64,
    /// Wall-clock guard: a run that takes longer than this many seconds stops
    /// with [`LmError::WallClock`] (the iteration guard is argmin's `max_iters`).
    pub max_seconds: f64,
}

impl Default for LmSettings {
    fn default() -> Self {
        Self {
            initial_lambda: 1e-6,
            cost_rtol: 1e-12,
            step_tol: 1e-7,
            max_lambda: 1e16,
            max_seconds: 600.0,
        }
    }
}

impl Validate for LmSettings {
    /// Checks that every setting is positive and finite (keys `lm.*` of the
    /// calibration's settings).
    ///
    /// ```
    /// use dockcal::calibrate::lm::LmSettings;
    /// use dockcal::settings::Validate;
    /// let e = LmSettings { max_lambda: f64::INFINITY, ..Default::default() }.validate().unwrap_err();
    /// assert_eq!(e.to_string(), "calibration.lm.max_lambda = inf must be positive and finite");
    /// ```
    fn validate(&self) -> Result<(), SettingError> {
        for (key, value) in [
            ("lm.initial_lambda", self.initial_lambda),
            ("lm.cost_rtol", self.cost_rtol),
            ("lm.step_tol", self.step_tol),
            ("lm.max_lambda", self.max_lambda),
            ("lm.max_seconds", self.max_seconds),
        ] {
            check(super::settings::SECTION, key, value, Allowed::Positive)?;
        }
        Ok(())
    }
}

/// Why a Levenberg–Marquardt run cannot go on (returned through argmin's
/// `Error`; the calibration names the stage).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LmError {
    /// JᵀWJ, JᵀWr or the cost is NaN or infinite at the current point: a residual
    /// or a weight overflowed (an absurd value in the data or the settings).
    #[error("the normal equations are not finite at iteration {iteration} (a residual or a weight overflowed: look for an absurd measurement, sigma or fixed value)")]
    NotFinite {
        /// The iteration (0: the starting point).
        iteration: u64,
    },
    /// The damped system could not be solved (its SVD did not converge).
    #[error("the damped normal equations could not be solved at iteration {iteration}")]
    Singular {
        /// The iteration.
        iteration: u64,
    },
    /// The run took longer than [`LmSettings::max_seconds`].
    #[error("the wall-clock limit of {limit_s} s was reached after {iteration} iterations")]
    WallClock {
        /// The limit (s).
        limit_s: f64,
        /// Iterations done.
        iteration: u64,
    },
}

/// Whether every entry of the normal equations is finite.
///
/// ```
/// use dockcal::calibrate::lm::{all_finite, NormalEquations};
/// use nalgebra::{DMatrix, DVector};
/// let mut ne = NormalEquations { jtwj: DMatrix::identity(2, 2), jtwr: DVector::zeros(2), cost: 1.0 };
/// assert!(all_finite(&ne));
/// ne.jtwj[(0, 1)] = f64::NAN;
/// assert!(!all_finite(&ne));
/// ```
pub fn all_finite(ne: &NormalEquations) -> bool {
    ne.cost.is_finite()
        && ne.jtwj.iter().all(|v| v.is_finite())
        && ne.jtwr.iter().all(|v| v.is_finite())
}

/// Solves the damped system `a·δ = g` by Cholesky, else by an SVD with a
/// bounded number of sweeps (never an unbounded loop), else `None`.
fn solve_damped(a: &DMatrix<f64>, g: &DVector<f64>) -> Option<DVector<f64>> {
    if let Some(ch) = a.clone().cholesky() {
        return Some(ch.solve(g));
    }
    let svd = nalgebra::SVD::try_new(a.clone(), true, true, f64::EPSILON, 500)?;
    let step = svd.pseudo_inverse(1e-14).ok()? * g;
    step.iter().all(|v| v.is_finite()).then_some(step)
}

/// Levenberg–Marquardt with Marquardt scaling: solves
/// `(JᵀWJ + λ·diag(JᵀWJ)) δ = JᵀWr` and accepts the step when the cost falls.
///
/// ```
/// use argmin::core::{Executor, State};
/// use dockcal::calibrate::lm::{LeastSquares, LevenbergMarquardt, NormalEquations};
/// use nalgebra::{DMatrix, DVector};
/// // Fit y = a·exp(b·x) to exact data.
/// struct Exp(Vec<(f64, f64)>);
/// impl LeastSquares for Exp {
///     fn normal_equations(&self, p: &DVector<f64>) -> Result<NormalEquations, argmin::core::Error> {
///         let (mut a, mut g, mut cost) = (DMatrix::zeros(2, 2), DVector::zeros(2), 0.0);
///         for &(x, y) in &self.0 {
///             let f = p[0] * (p[1] * x).exp();
///             let j = DVector::from_vec(vec![(p[1] * x).exp(), p[0] * x * (p[1] * x).exp()]);
///             a += &j * j.transpose();
///             g += &j * (y - f);
///             cost += 0.5 * (y - f).powi(2);
///         }
///         Ok(NormalEquations { jtwj: a, jtwr: g, cost })
///     }
/// }
/// let data = (0..10).map(|i| { let x = i as f64 * 0.1; (x, 2.0 * (0.5 * x).exp()) }).collect();
/// let res = Executor::new(Exp(data), LevenbergMarquardt::default())
///     .configure(|s| s.param(DVector::from_vec(vec![1.0, 0.0])).max_iters(100))
///     .run().unwrap();
/// let p = res.state().get_best_param().unwrap();
/// assert!((p[0] - 2.0).abs() < 1e-9 && (p[1] - 0.5).abs() < 1e-9);
/// ```
#[derive(Debug, Clone)]
pub struct LevenbergMarquardt {
    settings: LmSettings,
    lambda: f64,
    nu: f64,
    current: Option<NormalEquations>,
    /// The point of `current`.
    current_at: Option<DVector<f64>>,
    /// [`LevenbergMarquardt::with_final_step`]'s tolerance (0: off).
    final_step_tol: f64,
    exit: Option<Termination>,
    rejected: u64,
    started: Option<std::time::Instant>,
}

impl Default for LevenbergMarquardt {
    fn default() -> Self {
        Self::new(LmSettings::default())
    }
}

impl LevenbergMarquardt {
    /// A solver with these settings.
    pub fn new(settings: LmSettings) -> Self {
        Self {
            settings,
            lambda: 0.0,
            nu: 2.0,
            current: None,
            current_at: None,
            final_step_tol: 0.0,
            exit: None,
            rejected: 0,
            started: None,
        }
    }

    /// Ends the run with a last step taken without evaluating its end, when that
    /// step is nearly undamped (λ ≤ 1e-3) and every component is at most `tol`
    /// in the units of [`LmSettings::step_tol`]. Where the model is this close
    /// to linear over the step, its end is the optimum to a negligible fraction of
    /// the standard errors, and the pass that would only confirm it is saved; the
    /// normal equations are then those at the step's start
    /// ([`LevenbergMarquardt::normal_equations_at`]).
    ///
    /// ```
    /// use dockcal::calibrate::lm::LevenbergMarquardt;
    /// let lm = LevenbergMarquardt::default().with_final_step(1e-4);
    /// assert!(lm.normal_equations_at().is_none());
    /// ```
    pub fn with_final_step(mut self, tol: f64) -> Self {
        self.final_step_tol = tol.max(0.0);
        self
    }

    /// The point at which [`LevenbergMarquardt::normal_equations`] were formed:
    /// the solution, or the start of a final step.
    pub fn normal_equations_at(&self) -> Option<&DVector<f64>> {
        self.current_at.as_ref()
    }

    /// The normal equations at the current (best) point.
    pub fn normal_equations(&self) -> Option<&NormalEquations> {
        self.current.as_ref()
    }

    /// Why the solver itself stopped, when it did (not argmin's iteration limit).
    ///
    /// ```
    /// use dockcal::calibrate::lm::LevenbergMarquardt;
    /// assert_eq!(LevenbergMarquardt::default().exit(), None);
    /// ```
    pub fn exit(&self) -> Option<Termination> {
        self.exit
    }

    /// How many trial steps were rejected.
    pub fn rejected_steps(&self) -> u64 {
        self.rejected
    }
}

/// The damped step at `cur` (λ relative to each diagonal entry), and its largest
/// component in the units of [`LmSettings::step_tol`].
fn damped_step(cur: &NormalEquations, lambda: f64) -> Option<(DVector<f64>, f64)> {
    let n = cur.jtwr.len();
    let diag: Vec<f64> = (0..n).map(|i| cur.jtwj[(i, i)].max(1e-300)).collect();
    let mut a = cur.jtwj.clone();
    for (i, d) in diag.iter().enumerate() {
        a[(i, i)] += lambda * d;
    }
    let step = solve_damped(&a, &cur.jtwr)?;
    let scale = cur.cost.max(1e-300).sqrt();
    let step_se = (0..n)
        .map(|i| step[i].abs() * diag[i].sqrt() / scale)
        .fold(0.0f64, f64::max);
    Some((step, step_se))
}

type LmState = IterState<DVector<f64>, DVector<f64>, (), DMatrix<f64>, (), f64>;

impl<O: LeastSquares> Solver<O, LmState> for LevenbergMarquardt {
    fn name(&self) -> &str {
        "Levenberg-Marquardt"
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        mut state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let p = state
            .take_param()
            .ok_or_else(|| Error::msg("Levenberg-Marquardt needs an initial parameter vector"))?;
        let ne = problem.problem("normal_equations_count", |o| o.normal_equations(&p))?;
        if !all_finite(&ne) {
            return Err(LmError::NotFinite { iteration: 0 }.into());
        }
        self.started = Some(std::time::Instant::now());
        let dmax = ne.jtwj.diagonal().iter().fold(0.0f64, |a, &v| a.max(v));
        self.lambda = self.settings.initial_lambda * if dmax > 0.0 { 1.0 } else { 0.0 };
        self.nu = 2.0;
        self.exit = None;
        let cost = ne.cost;
        let grad = ne.jtwr.clone();
        self.current = Some(ne);
        self.current_at = Some(p.clone());
        Ok((state.param(p).cost(cost).gradient(grad), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let p = state
            .get_param()
            .ok_or_else(|| Error::msg("Levenberg-Marquardt: no parameter"))?
            .clone();
        let cur = self
            .current
            .clone()
            .ok_or_else(|| Error::msg("Levenberg-Marquardt: not initialised"))?;
        let iteration = state.get_iter() + 1;
        if let Some(t0) = self.started
            && t0.elapsed().as_secs_f64() > self.settings.max_seconds
        {
            let limit_s = self.settings.max_seconds;
            return Err(LmError::WallClock {
                limit_s,
                iteration: iteration - 1,
            }
            .into());
        }
        let (step, step_se) =
            damped_step(&cur, self.lambda).ok_or(LmError::Singular { iteration })?;
        // A step too small to matter (a negligible fraction of the residual norm along
        // every parameter) means the current point is the optimum: stop without a pass.
        if step_se <= self.settings.step_tol || step.amax() < 1e-15 {
            self.exit = Some(Termination::StepBelowTolerance);
            let cost = cur.cost;
            return Ok((state.param(p).cost(cost), None));
        }
        let trial = &p + &step;
        // Predicted decrease of the quadratic model: δᵀg − ½ δᵀAδ.
        let predicted = step.dot(&cur.jtwr) - 0.5 * step.dot(&(&cur.jtwj * &step));
        if step_se <= self.final_step_tol && self.lambda <= 1e-3 {
            self.exit = Some(Termination::FinalStep);
            let cost = cur.cost - predicted.max(0.0);
            return Ok((state.param(trial).cost(cost), None));
        }
        let ne = problem.problem("normal_equations_count", |o| o.normal_equations(&trial))?;
        let actual = cur.cost - ne.cost;
        let kv = argmin::kv!("lambda" => self.lambda; "cost_decrease" => actual;);
        // A trial point where anything overflows is rejected like one that raises the cost.
        if all_finite(&ne) && actual >= 0.0 {
            let rho = if predicted > 0.0 {
                actual / predicted
            } else {
                1.0
            };
            self.lambda *= (1.0 / 3.0f64).max(1.0 - (2.0 * rho - 1.0).powi(3));
            self.nu = 2.0;
            if actual <= self.settings.cost_rtol * cur.cost {
                self.exit = Some(Termination::CostChangeBelowTolerance);
            }
            let cost = ne.cost;
            let grad = ne.jtwr.clone();
            self.current = Some(ne);
            self.current_at = Some(trial.clone());
            Ok((state.param(trial).cost(cost).gradient(grad), Some(kv)))
        } else {
            self.rejected += 1;
            self.lambda = if self.lambda == 0.0 {
                self.settings.initial_lambda
            } else {
                self.lambda * self.nu
            };
            self.nu *= 2.0;
            let cost = cur.cost;
            Ok((state.param(p).cost(cost), Some(kv)))
        }
    }

    fn terminate(&mut self, _state: &LmState) -> TerminationStatus {
        if self.exit.is_none() && self.lambda > self.settings.max_lambda {
            self.exit = Some(Termination::DampingAtLimit);
        }
        if let Some(why) = self.exit {
            return TerminationStatus::Terminated(TerminationReason::SolverExit(why.name().into()));
        }
        TerminationStatus::NotTerminated
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use argmin::core::{Executor, State};

    /// Rosenbrock as least squares: r = (1 − x, 10(y − x²)).
    struct Rosen;
    impl LeastSquares for Rosen {
        fn normal_equations(&self, p: &DVector<f64>) -> Result<NormalEquations, Error> {
            let (x, y) = (p[0], p[1]);
            let r = DVector::from_vec(vec![1.0 - x, 10.0 * (y - x * x)]);
            // f = −r up to a constant: J_f = −∂r/∂p.
            let j = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 20.0 * x, -10.0]);
            Ok(NormalEquations {
                jtwj: j.transpose() * &j,
                jtwr: j.transpose() * &r,
                cost: 0.5 * r.norm_squared(),
            })
        }
    }

    #[test]
    fn solves_rosenbrock_from_far() {
        let res = Executor::new(Rosen, LevenbergMarquardt::default())
            .configure(|s| s.param(DVector::from_vec(vec![-1.2, 1.0])).max_iters(200))
            .run()
            .unwrap();
        let p = res.state().get_best_param().unwrap();
        assert!(
            (p[0] - 1.0).abs() < 1e-8 && (p[1] - 1.0).abs() < 1e-8,
            "{p}"
        );
    }

    /// A nearly linear least squares with noise, counting its evaluations:
    /// r = y − (a + b·t + ε·b²·t) (ε small: a weak nonlinearity like the rig's).
    struct NearlyLinear {
        evals: std::cell::Cell<usize>,
    }
    impl NearlyLinear {
        const EPS: f64 = 1e-2;
        fn data() -> Vec<(f64, f64)> {
            (0..50)
                .map(|i| {
                    let t = i as f64 / 10.0;
                    (t, 2.0 + 0.5 * t + 0.01 * ((i * 7919) % 13) as f64 - 0.06)
                })
                .collect()
        }
    }
    impl LeastSquares for NearlyLinear {
        fn normal_equations(&self, p: &DVector<f64>) -> Result<NormalEquations, Error> {
            self.evals.set(self.evals.get() + 1);
            let (a, b) = (p[0], p[1]);
            let mut ne = NormalEquations {
                jtwj: DMatrix::zeros(2, 2),
                jtwr: DVector::zeros(2),
                cost: 0.0,
            };
            for (t, y) in Self::data() {
                let r = y - (a + b * t + Self::EPS * b * b * t);
                let j = DVector::from_vec(vec![1.0, t * (1.0 + 2.0 * Self::EPS * b)]);
                ne.jtwj += &j * j.transpose();
                ne.jtwr += &j * r;
                ne.cost += 0.5 * r * r;
            }
            Ok(ne)
        }
    }

    #[test]
    fn a_final_step_saves_the_confirming_evaluation_and_lands_on_the_optimum() {
        let fit = |lm: LevenbergMarquardt| {
            let problem = NearlyLinear {
                evals: std::cell::Cell::new(0),
            };
            let mut res = Executor::new(problem, lm)
                .configure(|s| s.param(DVector::from_vec(vec![0.0, 0.0])).max_iters(50))
                .run()
                .unwrap();
            let p = res.state().get_param().unwrap().clone();
            let at = res.solver().normal_equations_at().unwrap().clone();
            let evals = res.problem.take_problem().unwrap().evals.get();
            (p, at, evals, res.solver().exit())
        };
        let (p0, at0, n0, e0) = fit(LevenbergMarquardt::default());
        let (p1, at1, n1, e1) = fit(LevenbergMarquardt::default().with_final_step(2e-3));
        assert_eq!(e0, Some(Termination::StepBelowTolerance));
        assert_eq!(
            at0, p0,
            "without a final step the equations are the solution's"
        );
        assert_eq!(e1, Some(Termination::FinalStep));
        assert_eq!(n1 + 1, n0, "one evaluation fewer");
        assert_ne!(at1, p1, "the final step's end was not evaluated");
        // The optimum by the stationarity of the gradient, solved in closed form
        // for a = ȳ − b·t̄·(1 + εb) and b by bisection on the other normal equation.
        let d = NearlyLinear::data();
        let n = d.len() as f64;
        let g = |b: f64| {
            let k = b * (1.0 + NearlyLinear::EPS * b);
            let (tm, ym) = (
                d.iter().map(|x| x.0).sum::<f64>() / n,
                d.iter().map(|x| x.1).sum::<f64>() / n,
            );
            let a = ym - k * tm;
            d.iter().map(|&(t, y)| (y - a - k * t) * t).sum::<f64>()
        };
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if g(lo) * g(mid) <= 0.0 {
                hi = mid
            } else {
                lo = mid
            }
        }
        let b = 0.5 * (lo + hi);
        assert!(
            (p1[1] - b).abs() < 1e-9 && (p0[1] - b).abs() < 1e-9,
            "{} {} {b}",
            p1[1],
            p0[1]
        );
        assert!((p1 - p0).amax() < 1e-9);
    }

    #[test]
    fn settings_validate() {
        assert!(LmSettings::default().validate().is_ok());
        let s = LmSettings {
            step_tol: -1.0,
            ..Default::default()
        };
        let e = s.validate().unwrap_err();
        assert_eq!(
            (e.section, e.key.as_str(), e.allowed),
            ("calibration", "lm.step_tol", Allowed::Positive)
        );
        assert_eq!(e.value, (-1.0).into());
    }

    #[test]
    fn exits_are_typed_and_named_as_argmin_reports_them() {
        // Rosenbrock converges by one of the solver's own exits, not the iteration limit.
        let res = Executor::new(Rosen, LevenbergMarquardt::default())
            .configure(|s| s.param(DVector::from_vec(vec![-1.2, 1.0])).max_iters(200))
            .run()
            .unwrap();
        let exit = res.solver().exit().expect("a solver exit");
        let reason = res.state().get_termination_reason().unwrap();
        assert_eq!(reason.text(), exit.name());
        assert_eq!(Termination::from_argmin(Some(reason), Some(exit)), exit);
        // Two iterations cannot converge from far: argmin's limit, whatever its text.
        let res = Executor::new(Rosen, LevenbergMarquardt::default())
            .configure(|s| s.param(DVector::from_vec(vec![-1.2, 1.0])).max_iters(2))
            .run()
            .unwrap();
        let reason = res.state().get_termination_reason().unwrap();
        assert_eq!(reason, &TerminationReason::MaxItersReached);
        assert_eq!(
            Termination::from_argmin(Some(reason), res.solver().exit()),
            Termination::MaxIterations
        );
    }

    /// A far-off quadratic whose curvature overflows beyond `|x| > limit` while its cost
    /// still falls there: only the finiteness guard keeps the fit from stepping in.
    struct Overflowing {
        limit: f64,
        delay: std::time::Duration,
    }
    impl LeastSquares for Overflowing {
        fn normal_equations(&self, p: &DVector<f64>) -> Result<NormalEquations, Error> {
            std::thread::sleep(self.delay);
            let x = p[0];
            let r = 1e6 - x;
            let curvature = if x.abs() > self.limit {
                f64::INFINITY
            } else {
                1.0
            };
            Ok(NormalEquations {
                jtwj: DMatrix::from_element(1, 1, curvature),
                jtwr: DVector::from_element(1, r),
                cost: 0.5 * r * r,
            })
        }
    }

    fn run_overflowing(
        start: f64,
        limit: f64,
        settings: LmSettings,
        delay_ms: u64,
    ) -> Result<f64, Error> {
        let problem = Overflowing {
            limit,
            delay: std::time::Duration::from_millis(delay_ms),
        };
        let res = Executor::new(problem, LevenbergMarquardt::new(settings))
            .configure(|s| s.param(DVector::from_vec(vec![start])).max_iters(1000))
            .run()?;
        Ok(res.state().get_best_param().unwrap()[0])
    }

    #[test]
    fn a_non_finite_start_is_an_error_not_a_hang() {
        let e = run_overflowing(10.0, 1.0, LmSettings::default(), 0).unwrap_err();
        assert_eq!(
            e.downcast_ref::<LmError>(),
            Some(&LmError::NotFinite { iteration: 0 })
        );
    }

    #[test]
    fn overflowing_trial_steps_are_rejected_and_the_fit_stays_finite() {
        // The optimum 1e6 lies beyond the overflow at 1e3, where the cost is lower but the
        // curvature infinite: every step past it is rejected, and the fit stays inside.
        let x = run_overflowing(0.0, 1e3, LmSettings::default(), 0).unwrap();
        assert!(x.is_finite() && x.abs() <= 1e3, "{x}");
    }

    #[test]
    fn the_wall_clock_guard_stops_a_slow_run() {
        // Each evaluation takes 20 ms and the damping starts high: far more than 50 ms of work.
        let settings = LmSettings {
            max_seconds: 0.05,
            initial_lambda: 1e6,
            ..Default::default()
        };
        let t0 = std::time::Instant::now();
        let e = run_overflowing(0.0, f64::INFINITY, settings, 20).unwrap_err();
        assert!(
            matches!(e.downcast_ref::<LmError>(), Some(LmError::WallClock { .. })),
            "{e}"
        );
        assert!(t0.elapsed().as_secs_f64() < 5.0);
    }
}
