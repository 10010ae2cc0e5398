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

mod breakdown;
mod covariance;
pub mod extended;
mod fit_checks;
pub mod lm;
mod mad;
mod outliers;
mod passes;
mod pointing;
mod problem;
mod report;
mod residuals;
mod schedule;
mod settings;
mod table;
mod term_fit;
mod terms_report;

pub use residuals::Residuals;
pub use settings::{CalibrationSettings, FitStage, Loss};

pub use crate::model::AxisValues;
pub use crate::rig::{CalibrationStatus as Status, ParamEstimate, Parameters};
pub use covariance::cramer_rao_std;
pub use lm::Termination;
pub use pointing::{
    calibrate_pointing, select_pointing_terms, PointingCalibration, PointingEstimate, ScoreTest,
};
pub use report::CovarianceMethod;
pub use report::{
    t95, AxisChi2, CalibrationReport, Chi2Check, Identifiability, LackOfFit, NoiseSource, Outlier,
    ReportError, ResidualRow, Weighting,
};

use crate::model::{ModelKind, Param, RigParams};
use crate::rig::{LogRows, Measurement};
use crate::settings::Validate;
use crate::terms::{TermChoice, TermSet};
use lm::{LmSettings, NormalEquations};
use nalgebra::DVector;
use problem::{PaperRows, Problem};
use schedule::{FitOptions, LmRun, FINAL_STEP_CHECK};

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
    /// A pointing log's fit refused (its chain, loss or terms), with the reason.
    #[error("pointing calibration: {0}")]
    Pointing(String),
    /// A pointing log that cannot determine the terms asked of it (too few distinct
    /// poses, or terms this log's poses alias), with the terms named.
    #[error("pointing calibration: {0}")]
    Undetermined(String),
    /// The fitted values are beyond what `compensate` accepts (the shared rule,
    /// [`crate::rig::check_plausible`]): no calibration is written.
    #[error("{log}: the fitted rig is implausible: {why}; `compensate` would refuse it; no calibration written. \
             A log whose measured and commanded columns are in different units (radians in `_deg` columns) \
             fits like this: check the units; if they are right, the rig is beyond what dockcal compensates")]
    Implausible {
        /// The log fitted (its path, or what stands for it).
        log: String,
        /// Which values are beyond the rule.
        why: crate::rig::Implausible,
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

/// A log's rows as [`calibrate`] takes them: measurements, or rows stored
/// compactly ([`LogRows`], as [`crate::io::log::read_log_rows`] reads them, in
/// about half the memory). The same report either way.
#[derive(Debug, Clone, Copy)]
pub enum Rows<'a> {
    /// A slice of measurements.
    Measurements(&'a [Measurement]),
    /// Compact rows.
    Compact(&'a LogRows),
}

impl<'a> From<&'a [Measurement]> for Rows<'a> {
    fn from(r: &'a [Measurement]) -> Self {
        Rows::Measurements(r)
    }
}

impl<'a> From<&'a Vec<Measurement>> for Rows<'a> {
    fn from(r: &'a Vec<Measurement>) -> Self {
        Rows::Measurements(r)
    }
}

impl<'a> From<&'a LogRows> for Rows<'a> {
    fn from(r: &'a LogRows) -> Self {
        Rows::Compact(r)
    }
}

/// Fits the rig parameters to `rows` and reports estimates, uncertainties,
/// identifiability, residuals and outliers: [`Calibration`] with no observer.
///
/// When the log cannot determine a direction of the parameters, the report's
/// [`CalibrationReport::is_determined`] is false and its
/// `identifiability.undetermined` says why in plain words: such a report must
/// not be used as a calibration.
///
/// ```
/// use dockcal::calibrate::{calibrate, CalibrationSettings};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// use dockcal::rig::{LogRows, Measurement};
/// let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let rows: Vec<Measurement> = (0..36).map(|i| {
///     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
///     Measurement { line: i + 2, cmd, att: ModelKind::Exact.attitude(&truth, &cmd), sigma: None }
/// }).collect();
/// let s = CalibrationSettings::default();
/// let rep = calibrate(&LogRows::from(&rows[..]), &s).unwrap();
/// assert_eq!(rep.to_json(), calibrate(&rows, &s).unwrap().to_json());
/// ```
pub fn calibrate<'a>(
    rows: impl Into<Rows<'a>>,
    s: &CalibrationSettings,
) -> Result<CalibrationReport, CalibrationError> {
    Calibration::new(s).fit(rows)
}

/// The one entry point of the fit: the settings, an observer of the solver's
/// runs, and [`Calibration::fit`].
///
/// ```
/// use dockcal::calibrate::{Calibration, CalibrationSettings};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// use dockcal::rig::Measurement;
/// let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let rows: Vec<Measurement> = (0..36).map(|i| {
///     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
///     Measurement { line: i + 2, cmd, att: ModelKind::Exact.attitude(&truth, &cmd), sigma: None }
/// }).collect();
/// let mut runs = 0;
/// let s = CalibrationSettings::default();
/// let rep = Calibration::new(&s).observer(&mut |_, _| runs += 1).fit(&rows).unwrap();
/// // Without sigmas: a plain fit, then one weighted by the per-axis residual variances.
/// assert_eq!(runs, 2);
/// assert!((rep.params.delta2_arcsec() + 18.0).abs() < 1e-6);
/// ```
pub struct Calibration<'s, 'o> {
    settings: &'s CalibrationSettings,
    observer: Option<&'o mut dyn FnMut(u64, f64)>,
    options: FitOptions,
}

impl<'s, 'o> Calibration<'s, 'o> {
    /// A calibration under settings `s`.
    pub fn new(s: &'s CalibrationSettings) -> Self {
        Self {
            settings: s,
            observer: None,
            options: FitOptions::default(),
        }
    }

    /// Calls `f(iterations, cost)` after each solver run.
    pub fn observer(self, f: &'o mut dyn FnMut(u64, f64)) -> Self {
        Self {
            observer: Some(f),
            ..self
        }
    }

    /// The fit with the engine's test switches `o` (tests of its shortcuts).
    #[cfg(test)]
    fn options(self, o: FitOptions) -> Self {
        Self { options: o, ..self }
    }

    /// Fits the rig parameters to `rows` (see [`calibrate`]).
    pub fn fit<'a>(self, rows: impl Into<Rows<'a>>) -> Result<CalibrationReport, CalibrationError> {
        let mut quiet = |_: u64, _: f64| {};
        let progress: &mut dyn FnMut(u64, f64) = match self.observer {
            Some(f) => f,
            None => &mut quiet,
        };
        let (s, o) = (self.settings, &self.options);
        match rows.into() {
            Rows::Compact(r) => fit_log(r, s, o, progress),
            Rows::Measurements(m) => fit_log(&LogRows::from(m), s, o, progress),
        }
    }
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
    let has_sigma = check_rows(rows, free.len())?;
    Ok(Setup {
        base,
        free,
        has_sigma,
    })
}

/// Checks that `rows` can determine `free` parameters and give sigmas on all
/// rows or none; whether they give them.
fn check_rows(rows: &LogRows, free: usize) -> Result<bool, CalibrationError> {
    if 3 * rows.len() <= free {
        return Err(CalibrationError::TooFewRows {
            rows: rows.len(),
            free,
        });
    }
    let with = rows.with_sigmas();
    if with != 0 && with != rows.len() {
        return Err(CalibrationError::MixedSigmas {
            with,
            without: rows.len() - with,
        });
    }
    Ok(with == rows.len())
}

/// The fit of a log: the paper's five terms, or the term library's set
/// (given, or chosen by `--terms auto`).
fn fit_log(
    rows: &LogRows,
    s: &CalibrationSettings,
    opts: &FitOptions,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<CalibrationReport, CalibrationError> {
    if s.model == ModelKind::Closed {
        if s.extended() {
            return Err(CalibrationError::ClosedFormTerms {
                terms: s.terms.to_string(),
            });
        }
        return calibrate_paper(rows, s, opts, progress);
    }
    s.validate()?;
    let start = crate::terms::TermValues::from_rig(&s.initial);
    let (set, candidates, selection, start) = match s.terms {
        TermChoice::Auto => {
            // The chosen families' fit starts the calibration.
            let c = extended::select(rows, s, opts)?;
            (c.set, c.candidates, c.how, c.values)
        }
        TermChoice::Set(set) => (set, Vec::new(), "given", start),
    };
    let mut tr = extended::TermsReport::new(set, selection);
    tr.candidates = candidates;
    if set.is_paper() && s.fixed_extra.iter().all(Option::is_none) {
        let (mut rep, tests) = calibrate_paper_scored(rows, s, s.score_tests, opts, progress)?;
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
    calibrate_terms(rows, s, set, &start, tr, opts, progress)
}

/// A fit with terms beyond the paper's five from `start`: the joint fit, and
/// the report's passes over its own problem at its estimate (the same passes
/// as the paper's five terms').
fn calibrate_terms(
    rows: &LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &crate::terms::TermValues,
    mut tr: extended::TermsReport,
    opts: &FitOptions,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<CalibrationReport, CalibrationError> {
    let has_sigma = check_rows(rows, term_fit::free_terms(s, set)?.len())?;
    let fit = term_fit::fit_terms(rows, s, set, start, true, opts)?;
    progress(fit.iterations, fit.deviance / 2.0);
    let problem = term_fit::problem_at(rows, s, set, &fit.values, fit.state, &opts.probe)?;
    let normal = problem.restrict(&fit.sums);
    let built = passes::build_checked(passes::Inputs {
        rows,
        settings: s,
        problem: &problem,
        estimate: fit.values.0,
        normal: &normal,
        has_sigma,
        noise: NoiseSource::of(has_sigma, s.instrument_noise.is_some()),
        iterations: fit.iterations,
        termination: fit.termination,
        n_residuals: 3 * rows.len(),
    })?;
    let mut rep = built.report;
    let (ident, cov) = (&rep.identifiability, built.covariance.as_ref());
    table::term_table(&mut tr, ident, &problem.free, cov, &mut rep.warnings);
    if s.loss == Loss::Squared && !rep.outliers.is_empty() && rep.is_determined() {
        let hs = huber_settings(s, &rep);
        let quiet = &mut |_, _| {};
        let tr = extended::TermsReport::new(set, "given");
        let huber = calibrate_terms(
            rows,
            &hs,
            set,
            &fit.values,
            tr,
            &FitOptions::default(),
            quiet,
        )?;
        robust_comparison(&mut rep, &huber);
    }
    rep.terms = Some(tr);
    Ok(rep)
}

/// The paper's five-term fit.
fn calibrate_paper(
    rows: &LogRows,
    s: &CalibrationSettings,
    opts: &FitOptions,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<CalibrationReport, CalibrationError> {
    Ok(calibrate_paper_scored(rows, s, false, opts, progress)?.0)
}

/// The paper's five terms' problem of `rows` under the setup: squared loss,
/// unit axis weights unless the instrument's stated noise weights them.
fn paper_problem<'a>(
    rows: &'a LogRows,
    s: &CalibrationSettings,
    setup: &Setup,
    opts: &'a FitOptions,
) -> Problem<'a, PaperRows, 5> {
    let noise = NoiseSource::of(setup.has_sigma, s.instrument_noise.is_some());
    // The instrument's stated noise weights every row as absolute.
    let axis_weight = match (noise, s.instrument_noise) {
        (NoiseSource::Instrument, Some(n)) => n.map(|v| 1.0 / (v * v)),
        _ => [1.0; 3],
    };
    let free = setup.free.clone();
    let mut p = Problem::new(
        rows,
        PaperRows(s.model),
        free,
        setup.base,
        axis_weight,
        &opts.probe,
    );
    p.absolute = noise.is_absolute();
    p.newton = true;
    p
}

/// [`calibrate_paper`], and with `scores` the score tests of the left-out
/// terms at the estimate (none when the fit is undetermined), run beside the
/// report's passes.
fn calibrate_paper_scored(
    rows: &LogRows,
    s: &CalibrationSettings,
    scores: bool,
    opts: &FitOptions,
    progress: &mut dyn FnMut(u64, f64),
) -> Result<(CalibrationReport, Vec<extended::ScoreTest>), CalibrationError> {
    let setup = setup(rows, s)?;
    let noise = NoiseSource::of(setup.has_sigma, s.instrument_noise.is_some());
    let problem = || paper_problem(rows, s, &setup, opts);
    let cold = DVector::from_fn(setup.free.len(), |i, _| setup.base[setup.free[i]]);
    let mut run = schedule::fit_from_plain_sample(problem(), cold, s, opts, progress)?;
    let score = |p: &RigParams| match scores {
        true => extended::score_tests(rows, s, p),
        false => Vec::new(),
    };
    let estimate = RigParams::from_array(run.values());
    let (built, mut tests) = rayon::join(
        || passes::build_checked(report_inputs(rows, s, &setup, noise, &run)),
        || score(&estimate),
    );
    let passes::Built {
        report: mut rep,
        remaining,
        ..
    } = built?;
    // An unevaluated final step is confirmed by the report's pass at its end; where
    // the model was not linear enough over it, the fit goes on from there.
    if run.termination == Termination::FinalStep
        && remaining.is_some_and(|r| r.is_nan() || r > FINAL_STEP_CHECK)
    {
        // Every stage again from its end (the axes' variances too), every step evaluated.
        let next = schedule::fit_stages(problem(), run.p.clone(), s, 0.0, true, progress)?;
        run = LmRun {
            iterations: run.iterations + next.iterations,
            ..next
        };
        rep = passes::build(report_inputs(rows, s, &setup, noise, &run))?;
        tests = score(&rep.params);
    }
    rep.warnings
        .extend(run.breakdown.as_ref().map(breakdown::warning));
    if !rep.is_determined() {
        tests.clear();
    }
    if s.loss == Loss::Squared && !rep.outliers.is_empty() && rep.is_determined() {
        let hs = huber_settings(s, &rep);
        let huber = calibrate_paper(rows, &hs, &FitOptions::default(), &mut |_, _| {})?;
        robust_comparison(&mut rep, &huber);
    }
    Ok((rep, tests))
}

/// The report's inputs for a run of the paper's five terms.
fn report_inputs<'r>(
    rows: &'r LogRows,
    s: &'r CalibrationSettings,
    setup: &'r Setup,
    noise: NoiseSource,
    run: &'r LmRun<'_, PaperRows, 5>,
) -> passes::Inputs<'r, 'r, PaperRows, 5> {
    passes::Inputs {
        rows,
        settings: s,
        problem: &run.problem,
        estimate: run.values(),
        normal: &run.normal,
        has_sigma: setup.has_sigma,
        noise,
        iterations: run.iterations,
        termination: run.termination,
        n_residuals: 3 * rows.len(),
    }
}

/// The settings of the Huber fit that a squared-loss fit with outliers is
/// compared with: from its optimum, no residual rows.
fn huber_settings(s: &CalibrationSettings, rep: &CalibrationReport) -> CalibrationSettings {
    CalibrationSettings {
        loss: Loss::Huber,
        initial: rep.params,
        keep_residuals: false,
        keep_residual_stats: false,
        ..s.clone()
    }
}

/// A squared-loss fit that flagged outliers: puts the robust figures of the
/// Huber fit from its optimum (`huber`) beside the squared ones in the
/// outlier warning.
fn robust_comparison(rep: &mut CalibrationReport, huber: &CalibrationReport) {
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

    /// The fit of `rows` with the final-step tolerance and the warm start `o`.
    fn fit_with(rows: &LogRows, o: Option<(f64, bool)>) -> CalibrationReport {
        let opts = FitOptions {
            final_step_tol: o.map(|o| o.0),
            warm_start: o.is_none_or(|o| o.1),
            ..FitOptions::default()
        };
        let s = CalibrationSettings::default();
        Calibration::new(&s).options(opts).fit(rows).unwrap()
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
        let rows = noisy_rows(4 * schedule::WARM_ROWS, &truth, 7);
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
                let probe = problem::Probe::default();
                let model = PaperRows(ModelKind::Exact);
                let w = [3.0e10, 1.0e10, 2.0e10];
                let mut pr = Problem::new(&rows, model, vec![0, 1, 2, 3, 4], [0.0; 5], w, &probe);
                pr.loss = *loss;
                pr.scale = [1.1, 0.9, 1.3];
                pr.newton = true;
                for k in 0..5 {
                    let p =
                        RigParams::from_arcsec(24.0 + k as f64, -17.0, 11.5, -9.5, 6.0 * k as f64);
                    let full = pr.full_sums(&p.to_array());
                    let want: f64 = full.cost.iter().sum();
                    assert_eq!(
                        pr.costs(&p.to_array()).iter().sum::<f64>().to_bits(),
                        want.to_bits(),
                        "{loss} sigma {sigma}"
                    );
                }
            }
        }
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
            let with = calibrate(&rows, &s).unwrap();
            let mut plain = FitOptions::default();
            plain.probe.plain_passes = true;
            let without = Calibration::new(&s).options(plain).fit(&rows).unwrap();
            assert_eq!(with.to_json(), without.to_json(), "{loss}");
        }
    }
}
