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

pub mod lm;
mod report;

pub use report::{
    t95, AxisValues, CalibrationReport, Chi2Check, Identifiability, LackOfFit, Outlier,
    ParamEstimate, Parameters,
};

use crate::model::{ModelKind, RigParams, PARAM_NAMES};
use crate::rig::Measurement;
use argmin::core::{Executor, State};
use lm::{LeastSquares, LevenbergMarquardt, LmSettings, NormalEquations};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use rayon::prelude::*;
use std::fmt;
use std::str::FromStr;

/// The loss on the normalised residuals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loss {
    /// Plain least squares.
    #[default]
    Squared,
    /// Huber, c = 1.345 robust scales.
    Huber,
    /// Cauchy, c = 2.385 robust scales.
    Cauchy,
}

impl Loss {
    fn tuning(&self) -> f64 {
        match self {
            Loss::Squared => f64::INFINITY,
            Loss::Huber => 1.345,
            Loss::Cauchy => 2.385,
        }
    }
    /// (ρ(u), IRLS weight ω(u)) with ρ(u) = u² for small u.
    fn rho_weight(&self, u: f64, c: f64) -> (f64, f64) {
        match self {
            Loss::Squared => (u * u, 1.0),
            Loss::Huber => {
                let a = u.abs();
                if a <= c {
                    (u * u, 1.0)
                } else {
                    (2.0 * c * a - c * c, c / a)
                }
            }
            Loss::Cauchy => {
                let z = u / c;
                (c * c * (1.0 + z * z).ln(), 1.0 / (1.0 + z * z))
            }
        }
    }
}

impl fmt::Display for Loss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Loss::Squared => "squared",
            Loss::Huber => "huber",
            Loss::Cauchy => "cauchy",
        })
    }
}

impl FromStr for Loss {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "squared" | "l2" => Ok(Loss::Squared),
            "huber" => Ok(Loss::Huber),
            "cauchy" => Ok(Loss::Cauchy),
            _ => Err(format!(
                "unknown loss `{s}` (expected squared, huber or cauchy)"
            )),
        }
    }
}

/// Settings of a calibration, with sane defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationSettings {
    /// The model fitted (default: the exact chain).
    pub model: ModelKind,
    /// The loss (default: squared).
    pub loss: Loss,
    /// Parameters held at a value (rad), by index of [`PARAM_NAMES`].
    pub fixed: [Option<f64>; 5],
    /// Starting point (rad); fixed entries are overridden by `fixed`.
    pub initial: RigParams,
    /// Iteration limit of each Levenberg–Marquardt run.
    pub max_iterations: u64,
    /// |studentized residual| above which a residual is an outlier. `None`: a
    /// Bonferroni bound at 1 % family-wise over all residuals.
    pub outlier_threshold: Option<f64>,
    /// Condition number of the column-scaled Jacobian above which to warn.
    pub condition_warning: f64,
    /// Relative singular value below which a direction counts as undetermined.
    pub rank_tolerance: f64,
    /// Levenberg–Marquardt settings.
    pub lm: LmSettings,
}

impl Default for CalibrationSettings {
    fn default() -> Self {
        Self {
            model: ModelKind::Exact,
            loss: Loss::Squared,
            fixed: [None; 5],
            initial: RigParams::ideal(),
            max_iterations: 100,
            outlier_threshold: None,
            condition_warning: 1e3,
            rank_tolerance: 1e-6,
            lm: LmSettings::default(),
        }
    }
}

impl CalibrationSettings {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        let bad = |m: String| Err(CalibrationError::Settings(m));
        if self.max_iterations == 0 {
            return bad("max_iterations must be at least 1".into());
        }
        if let Some(t) = self.outlier_threshold {
            if !(t.is_finite() && t > 0.0) {
                return bad(format!("outlier threshold {t} must be positive"));
            }
        }
        if !(self.rank_tolerance > 0.0 && self.rank_tolerance < 1.0) {
            return bad(format!(
                "rank tolerance {} must lie in (0, 1)",
                self.rank_tolerance
            ));
        }
        if self.condition_warning.is_nan() || self.condition_warning <= 1.0 {
            return bad(format!(
                "condition warning {} must exceed 1",
                self.condition_warning
            ));
        }
        for (k, f) in self.fixed.iter().enumerate() {
            if let Some(v) = f {
                if !v.is_finite() {
                    return bad(format!("fixed value of {} is not finite", PARAM_NAMES[k]));
                }
            }
        }
        if self.initial.to_array().iter().any(|v| !v.is_finite()) {
            return bad("initial parameters must be finite".into());
        }
        self.lm.validate().map_err(CalibrationError::Settings)
    }

    /// Holds parameter `name` at `value_rad`.
    ///
    /// ```
    /// let mut s = dockcal::calibrate::CalibrationSettings::default();
    /// s.fix("bias_phi", 0.0).unwrap();
    /// assert!(s.fix("delta9", 0.0).is_err());
    /// ```
    pub fn fix(&mut self, name: &str, value_rad: f64) -> Result<(), CalibrationError> {
        let k = PARAM_NAMES.iter().position(|n| *n == name).ok_or_else(|| {
            CalibrationError::Settings(format!(
                "unknown parameter `{name}` (expected one of {})",
                PARAM_NAMES.join(", ")
            ))
        })?;
        self.fixed[k] = Some(value_rad);
        Ok(())
    }
}

/// What can stop a calibration.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The settings are inconsistent.
    #[error("calibration settings: {0}")]
    Settings(String),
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
    /// The solver failed.
    #[error("the least-squares solver failed: {0}")]
    Solver(String),
}

/// The weighted least-squares problem of one log.
struct LogProblem<'a> {
    rows: &'a [Measurement],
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
}

/// Sums over rows, per attitude axis: the full 5×5 normal equations and the objective.
#[derive(Clone, Copy)]
struct Sums {
    a: [SMatrix<f64, 5, 5>; 3],
    g: [SVector<f64, 5>; 3],
    cost: [f64; 3],
}

impl Sums {
    fn zero() -> Self {
        Self {
            a: [SMatrix::zeros(); 3],
            g: [SVector::zeros(); 3],
            cost: [0.0; 3],
        }
    }
    fn add(mut self, o: Sums) -> Sums {
        for k in 0..3 {
            self.a[k] += o.a[k];
            self.g[k] += o.g[k];
            self.cost[k] += o.cost[k];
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

    /// Residuals y − f (rad) of a row at `p`, with the Jacobian if asked.
    fn residual(&self, p: &RigParams, m: &Measurement) -> ([f64; 3], SMatrix<f64, 3, 5>) {
        let (att, jac) = self.model.attitude_jacobian(p, &m.cmd);
        (m.att.minus(&att), jac.params)
    }

    fn sums(&self, p: &RigParams) -> Sums {
        let tuning = self.loss.tuning();
        self.rows
            .par_chunks(CHUNK)
            .map(|chunk| {
                let mut s = Sums::zero();
                for m in chunk {
                    let (r, j) = self.residual(p, m);
                    let sw = self.sqrt_w(m);
                    for k in 0..3 {
                        let u = r[k] * sw[k];
                        let c = tuning * self.scale[k];
                        let (rho, omega) = self.loss.rho_weight(u, c);
                        s.cost[k] += 0.5 * rho;
                        let jr = j.row(k).transpose() * sw[k];
                        s.a[k] += (omega * jr) * jr.transpose();
                        s.g[k] += jr * (omega * u);
                    }
                }
                s
            })
            .reduce(Sums::zero, Sums::add)
    }

    /// Whether axis re-weighting can reuse earlier sums.
    fn reweightable(&self) -> bool {
        self.loss == Loss::Squared && self.rows.first().is_some_and(|m| m.sigma.is_none())
    }

    /// The sums at free parameters `p`, from the cache when only the axis weights changed.
    fn sums_at(&self, p: &DVector<f64>) -> Sums {
        if self.reweightable() {
            if let Some(c) = self.cache.lock().ok().and_then(|g| g.clone()) {
                if c.p == *p {
                    return c.sums.reweighted(std::array::from_fn(|k| {
                        self.axis_weight[k] / c.axis_weight[k]
                    }));
                }
            }
        }
        let s = self.sums(&self.params(p));
        if self.reweightable() {
            if let Ok(mut g) = self.cache.lock() {
                *g = Some(SumsCache {
                    p: p.clone(),
                    axis_weight: self.axis_weight,
                    sums: s,
                });
            }
        }
        s
    }

    /// Normalised residuals u = r·√w per axis, at `p`.
    fn normalised_residuals(&self, p: &RigParams) -> [Vec<f64>; 3] {
        let per_row: Vec<[f64; 3]> = self
            .rows
            .par_iter()
            .map(|m| {
                let att = self.model.attitude(p, &m.cmd);
                let r = m.att.minus(&att);
                let sw = self.sqrt_w(m);
                [r[0] * sw[0], r[1] * sw[1], r[2] * sw[2]]
            })
            .collect();
        std::array::from_fn(|k| per_row.iter().map(|u| u[k]).collect())
    }
}

impl LeastSquares for LogProblem<'_> {
    fn normal_equations(&self, p: &DVector<f64>) -> Result<NormalEquations, argmin::core::Error> {
        let s = self.sums_at(p);
        let n = self.free.len();
        let a = s.a[0] + s.a[1] + s.a[2];
        let g = s.g[0] + s.g[1] + s.g[2];
        let jtwj = DMatrix::from_fn(n, n, |i, j| a[(self.free[i], self.free[j])]);
        let jtwr = DVector::from_fn(n, |i, _| g[self.free[i]]);
        Ok(NormalEquations {
            jtwj,
            jtwr,
            cost: s.cost.iter().sum(),
        })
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

/// One Levenberg–Marquardt run: (free parameters, iterations, termination, solver).
type LmRun<'a> = (DVector<f64>, u64, String, NormalEquations, LogProblem<'a>);

fn run_lm<'a>(
    problem: LogProblem<'a>,
    start: DVector<f64>,
    s: &CalibrationSettings,
    observer: Option<&mut dyn FnMut(u64, f64)>,
) -> Result<LmRun<'a>, CalibrationError> {
    let mut res = Executor::new(problem, LevenbergMarquardt::new(s.lm))
        .configure(|st| st.param(start).max_iters(s.max_iterations))
        .run()
        .map_err(|e| CalibrationError::Solver(e.to_string()))?;
    let state = res.state();
    let iters = state.get_iter();
    let reason = state
        .get_termination_reason()
        .map(|r| r.text().to_string())
        .unwrap_or_else(|| "unknown".into());
    let p = state
        .get_param()
        .cloned()
        .ok_or_else(|| CalibrationError::Solver("no solution".into()))?;
    if let Some(obs) = observer {
        obs(iters, state.get_cost());
    }
    let ne =
        res.solver().normal_equations().cloned().ok_or_else(|| {
            CalibrationError::Solver("no normal equations at the solution".into())
        })?;
    let problem = res
        .problem
        .take_problem()
        .ok_or_else(|| CalibrationError::Solver("the problem was lost".into()))?;
    Ok((p, iters, reason, ne, problem))
}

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
    calibrate_observed(rows, s, &mut |_, _| {})
}

/// [`calibrate`], calling `progress(iterations, cost)` after each solver run.
pub fn calibrate_observed(
    rows: &[Measurement],
    s: &CalibrationSettings,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<CalibrationReport, CalibrationError> {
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
    let has_sigma = rows.iter().all(|m| m.sigma.is_some());
    let mixed = !has_sigma && rows.iter().any(|m| m.sigma.is_some());
    if mixed {
        return Err(CalibrationError::Settings(
            "some rows give sigmas and some do not".into(),
        ));
    }
    let start = DVector::from_fn(free.len(), |i, _| base[free[i]]);
    let problem = LogProblem {
        rows,
        model: s.model,
        free: free.clone(),
        base,
        axis_weight: [1.0; 3],
        loss: Loss::Squared,
        scale: [1.0; 3],
        cache: std::sync::Mutex::new(None),
    };
    let m = 3 * rows.len();
    let k = free.len();

    // Stage 1: plain least squares (weighted by sigmas where given).
    let (mut p, mut iters, mut reason, mut ne, mut problem) =
        run_lm(problem, start, s, Some(progress))?;

    // Stage 2 (no sigmas): weight each axis by its residual variance.
    if !has_sigma {
        // The per-axis objective at the solution is ½ Σ u² (unit weights): no pass needed.
        let sums = problem.sums_at(&p);
        let var: [f64; 3] = std::array::from_fn(|a| {
            2.0 * sums.cost[a]
                / problem.axis_weight[a]
                / (rows.len() as f64 - k as f64 / 3.0).max(1.0)
        });
        let vmax = var.iter().fold(0.0f64, |a, &b| a.max(b));
        if vmax > 0.0 {
            problem.axis_weight = var.map(|v| 1.0 / v.max(vmax * 1e-6).max(1e-300));
            let (p2, i2, r2, ne2, pr2) = run_lm(problem, p, s, Some(progress))?;
            (p, ne, problem) = (p2, ne2, pr2);
            iters += i2;
            reason = r2;
        }
    }

    // Stage 3 (robust): scale by MAD, reweight iteratively; twice, so the scale follows the robust fit.
    if s.loss != Loss::Squared {
        problem.loss = s.loss;
        for _ in 0..2 {
            let mut u = problem.normalised_residuals(&problem.params(&p));
            let mad: [f64; 3] = std::array::from_fn(|a| mad_scale(&mut u[a]).max(1e-12));
            if has_sigma {
                // The sigmas weight the rows; the MAD only sets where the loss turns robust.
                problem.scale = mad;
            } else {
                // Without sigmas the MAD is the axis' noise: it weights the axis too.
                problem.axis_weight =
                    std::array::from_fn(|a| problem.axis_weight[a] / (mad[a] * mad[a]));
                problem.scale = [1.0; 3];
            }
            let (p2, i2, r2, ne2, pr2) = run_lm(problem, p, s, Some(progress))?;
            (p, ne, problem) = (p2, ne2, pr2);
            iters += i2;
            reason = r2;
        }
    }

    let estimate = problem.params(&p);
    report::build(report::Inputs {
        rows,
        settings: s,
        problem: &problem,
        estimate,
        normal: &ne,
        free: &free,
        has_sigma,
        iterations: iters,
        termination: reason,
        n_residuals: m,
    })
}

/// The Cramér–Rao bound: standard deviations (rad) of the free parameters'
/// estimates for poses `cmds` measured with noise `sigma` (rad, per axis) on a
/// rig with parameters `truth`. Fixed parameters get `None`; so does every
/// parameter when the Fisher information is singular.
///
/// ```
/// use dockcal::calibrate::cramer_rao_std;
/// use dockcal::model::{arcsec_to_rad, rad_to_arcsec, JointAngles, ModelKind, RigParams};
/// // MODEL.md: the paper's 24 groups, σ = 1″, δ ≈ 30″: std(δ₁) ≈ 3.96″.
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
