//! The settings of a calibration and their validation.

use super::{CalibrationError, LmSettings};
use crate::model::{ModelKind, Param, RigParams};
use crate::terms::{Term, TermChoice, TermSet};
use std::fmt;

crate::named_enum! {
    /// The loss on the normalised residuals.
    ///
    /// ```
    /// use dockcal::calibrate::Loss;
    /// assert_eq!("l2".parse::<Loss>().unwrap(), Loss::Squared);
    /// assert_eq!(Loss::Huber.to_string(), "huber");
    /// ```
    #[derive(Default)]
    pub enum Loss ("loss") {
        /// Plain least squares.
        #[default]
        Squared = "squared" | "l2",
        /// Huber, c = 1.345 robust scales.
        Huber = "huber",
        /// Cauchy, c = 2.385 robust scales.
        Cauchy = "cauchy",
    }
}

impl Loss {
    pub(crate) fn tuning(&self) -> f64 {
        match self {
            Loss::Squared => f64::INFINITY,
            Loss::Huber => 1.345,
            Loss::Cauchy => 2.385,
        }
    }
    /// (ρ(u), IRLS weight ω(u)) with ρ(u) = u² for small u.
    pub(crate) fn rho_weight(&self, u: f64, c: f64) -> (f64, f64) {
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
    /// Whether the solver steps by the objective's Gauss–Newton Hessian Σψ′·J̃J̃ᵀ
    /// rather than the IRLS matrix Σω·J̃J̃ᵀ: for Huber's loss, whose ψ′ (0 or 1)
    /// is never negative, it converges in a step or two where IRLS takes five
    /// or more (linearly). The minimiser, and the matrix the report uses (the
    /// IRLS one, at the solution), are the same either way.
    pub(crate) fn newton(&self) -> bool {
        *self == Loss::Huber
    }
    /// ψ′(u), the derivative of the influence function ψ(u) = ω(u)·u (½ρ′):
    /// what the sandwich covariance's "bread" weights each residual by.
    pub(crate) fn psi_slope(&self, u: f64, c: f64) -> f64 {
        match self {
            Loss::Squared => 1.0,
            Loss::Huber => {
                if u.abs() <= c {
                    1.0
                } else {
                    0.0
                }
            }
            Loss::Cauchy => {
                let z2 = (u / c).powi(2);
                (1.0 - z2) / ((1.0 + z2) * (1.0 + z2))
            }
        }
    }
}

crate::named_enum! {
    /// A numeric calibration setting, by the name it has in the settings.
    pub enum Setting ("setting") {
        /// [`CalibrationSettings::max_iterations`].
        MaxIterations = "max_iterations",
        /// [`CalibrationSettings::outlier_threshold`].
        OutlierThreshold = "outlier_threshold",
        /// [`CalibrationSettings::rank_tolerance`].
        RankTolerance = "rank_tolerance",
        /// [`CalibrationSettings::condition_warning`].
        ConditionWarning = "condition_warning",
        /// [`LmSettings::initial_lambda`].
        LmInitialLambda = "lm.initial_lambda",
        /// [`LmSettings::cost_rtol`].
        LmCostRtol = "lm.cost_rtol",
        /// [`LmSettings::step_tol`].
        LmStepTol = "lm.step_tol",
        /// [`LmSettings::max_lambda`].
        LmMaxLambda = "lm.max_lambda",
        /// [`CalibrationSettings::instrument_noise`].
        InstrumentNoise = "instrument.noise_arcsec",
        /// [`LmSettings::max_seconds`].
        LmMaxSeconds = "lm.max_seconds",
    }
}

/// The range a setting must lie in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Range {
    /// An integer ≥ 1.
    AtLeastOne,
    /// A finite number > 0.
    PositiveFinite,
    /// The open interval (0, 1).
    OpenUnitInterval,
    /// A number > 1.
    AboveOne,
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Range::AtLeastOne => "at least 1",
            Range::PositiveFinite => "positive and finite",
            Range::OpenUnitInterval => "in (0, 1)",
            Range::AboveOne => "above 1",
        })
    }
}

crate::named_enum! {
    /// Which value of a parameter a setting gives.
    pub enum ValueRole ("value role") {
        /// The value it is held at ([`CalibrationSettings::fixed`]).
        Fixed = "fixed",
        /// The starting point ([`CalibrationSettings::initial`]).
        Initial = "initial",
    }
}

crate::named_enum! {
    /// The stages of a fit, each a Levenberg–Marquardt run.
    pub enum FitStage ("fit stage") {
        /// Least squares with equal weights, or the log's sigmas.
        Plain = "plain least-squares",
        /// Each axis weighted by its residual variance (logs without sigmas).
        AxisWeights = "per-axis reweighted",
        /// The robust loss on MAD-scaled residuals.
        Robust = "robust",
    }
}

/// Settings of a calibration, with sane defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationSettings {
    /// The model fitted (default: the exact chain).
    pub model: ModelKind,
    /// The loss (default: squared).
    pub loss: Loss,
    /// Parameters held at a value (rad), by [`Param::index`].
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
    /// The instrument's stated noise per axis (yaw, roll, pitch; rad), from a
    /// problem file's `[instrument]` or `--noise-arcsec`. When given (and the
    /// log has no sigma columns) it weights the rows as absolute, a χ² test
    /// per axis checks it, and the covariance is not scaled by the residuals.
    pub instrument_noise: Option<[f64; 3]>,
    /// Keep one [`ResidualRow`] per log row in [`CalibrationReport::residuals`].
    pub keep_residuals: bool,
    /// The terms fitted (default: the paper's five; [`crate::terms`]).
    pub terms: TermChoice,
    /// Terms beyond the paper's five held at a value (rad, or a plain ratio
    /// for scale terms), by [`Term::index`] − 5.
    pub fixed_extra: [Option<f64>; 7],
    /// After a paper-terms fit with the exact model, run the score test of
    /// every candidate family and warn of the significant ones (default: on).
    pub score_tests: bool,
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
            instrument_noise: None,
            keep_residuals: false,
            terms: TermChoice::default(),
            fixed_extra: [None; 7],
            score_tests: true,
        }
    }
}

impl CalibrationSettings {
    /// Checks the settings.
    ///
    /// ```
    /// use dockcal::calibrate::{CalibrationError, CalibrationSettings, Range, Setting};
    /// let s = CalibrationSettings { rank_tolerance: 2.0, ..Default::default() };
    /// match s.validate() {
    ///     Err(CalibrationError::OutOfRange { setting, value, expected }) => {
    ///         assert_eq!((setting, value, expected), (Setting::RankTolerance, 2.0, Range::OpenUnitInterval));
    ///     }
    ///     other => panic!("{other:?}"),
    /// }
    /// ```
    pub fn validate(&self) -> Result<(), CalibrationError> {
        let out = |setting, value, expected| {
            Err(CalibrationError::OutOfRange {
                setting,
                value,
                expected,
            })
        };
        if self.max_iterations == 0 {
            return out(Setting::MaxIterations, 0.0, Range::AtLeastOne);
        }
        if let Some(t) = self.outlier_threshold
            && !(t.is_finite() && t > 0.0)
        {
            return out(Setting::OutlierThreshold, t, Range::PositiveFinite);
        }
        if !(self.rank_tolerance > 0.0 && self.rank_tolerance < 1.0) {
            let t = self.rank_tolerance;
            return out(Setting::RankTolerance, t, Range::OpenUnitInterval);
        }
        if self.condition_warning.is_nan() || self.condition_warning <= 1.0 {
            return out(
                Setting::ConditionWarning,
                self.condition_warning,
                Range::AboveOne,
            );
        }
        if let Some(noise) = self.instrument_noise
            && let Some(&v) = noise.iter().find(|v| !(v.is_finite() && **v > 0.0))
        {
            return out(Setting::InstrumentNoise, v, Range::PositiveFinite);
        }
        for p in Param::ALL.iter().copied() {
            for (role, v) in [
                (ValueRole::Fixed, self.fixed[p.index()]),
                (ValueRole::Initial, Some(self.initial.to_array()[p.index()])),
            ] {
                if let Some(value) = v.filter(|v| !v.is_finite()) {
                    return Err(CalibrationError::NotFinite {
                        param: p,
                        role,
                        value,
                    });
                }
            }
        }
        self.lm.validate()
    }

    /// Holds parameter `param` at `value_rad`, which must be finite.
    ///
    /// ```
    /// use dockcal::model::Param;
    /// let mut s = dockcal::calibrate::CalibrationSettings::default();
    /// s.fix(Param::BiasPhi, 0.0).unwrap();
    /// assert_eq!(s.fixed[Param::BiasPhi.index()], Some(0.0));
    /// assert!(s.fix(Param::Delta1, f64::NAN).is_err());
    /// ```
    pub fn fix(&mut self, param: Param, value_rad: f64) -> Result<(), CalibrationError> {
        if !value_rad.is_finite() {
            return Err(CalibrationError::NotFinite {
                param,
                role: ValueRole::Fixed,
                value: value_rad,
            });
        }
        self.fixed[param.index()] = Some(value_rad);
        Ok(())
    }

    /// Holds any term at `value` (rad, or a plain ratio for scale terms), which must be finite.
    ///
    /// ```
    /// use dockcal::terms::Term;
    /// let mut s = dockcal::calibrate::CalibrationSettings::default();
    /// s.fix_term(Term::ScaleTheta, 2e-4).unwrap();
    /// s.fix_term(Term::Delta1, 1e-5).unwrap();
    /// assert_eq!(s.fixed_term(Term::ScaleTheta), Some(2e-4));
    /// assert_eq!(s.fixed[0], Some(1e-5));
    /// ```
    pub fn fix_term(&mut self, term: Term, value: f64) -> Result<(), CalibrationError> {
        if let Some(p) = term.param() {
            return self.fix(p, value);
        }
        if !value.is_finite() {
            return Err(CalibrationError::TermNotFinite { term, value });
        }
        self.fixed_extra[term.index() - 5] = Some(value);
        Ok(())
    }

    /// The value a term is held at, if it is fixed.
    pub fn fixed_term(&self, term: Term) -> Option<f64> {
        match term.param() {
            Some(p) => self.fixed[p.index()],
            None => self.fixed_extra[term.index() - 5],
        }
    }

    /// Whether the fit involves any term beyond the paper's five.
    pub(crate) fn extended(&self) -> bool {
        self.terms != TermChoice::Set(TermSet::paper())
            || self.fixed_extra.iter().any(Option::is_some)
    }
}
