//! The settings of a calibration and their validation.

use super::LmSettings;
use crate::model::{rad_to_arcsec, ModelKind, Param, RigParams};
use crate::settings::{check, Allowed, Length, SettingError, Validate};
use crate::terms::{Term, TermChoice, TermSet};

/// The section a calibration's settings are named in ([`SettingError::section`]).
pub(crate) const SECTION: &str = "calibration";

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
    /// Keep every row's residuals compactly in [`CalibrationReport::residual_stats`]
    /// (37 bytes a row instead of 112; read with the log's rows): for a long log's
    /// residual file and plot.
    pub keep_residual_stats: bool,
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
            keep_residual_stats: false,
            terms: TermChoice::default(),
            fixed_extra: [None; 7],
            score_tests: true,
        }
    }
}

impl Validate for CalibrationSettings {
    /// Checks the settings: the error names the setting (section `calibration`, or
    /// `instrument` for the stated noise), its value and what it may be.
    ///
    /// ```
    /// use dockcal::calibrate::CalibrationSettings;
    /// use dockcal::settings::{Allowed, Validate};
    /// let s = CalibrationSettings { rank_tolerance: 2.0, ..Default::default() };
    /// let e = s.validate().unwrap_err();
    /// assert_eq!((e.key.as_str(), e.allowed), ("rank_tolerance", Allowed::Open(0.0, 1.0)));
    /// assert_eq!(e.to_string(), "calibration.rank_tolerance = 2 must be within (0, 1)");
    /// ```
    fn validate(&self) -> Result<(), SettingError> {
        check(
            SECTION,
            "max_iterations",
            self.max_iterations,
            Allowed::AtLeast(1),
        )?;
        if let Some(t) = self.outlier_threshold {
            check(SECTION, "outlier_threshold", t, Allowed::Positive)?;
        }
        let rank = Allowed::Open(0.0, 1.0);
        check(SECTION, "rank_tolerance", self.rank_tolerance, rank)?;
        let cw = self.condition_warning;
        check(SECTION, "condition_warning", cw, Allowed::Above(1.0))?;
        if let Some(noise) = self.instrument_noise {
            let each = Allowed::List(Length::Exactly(3), &Allowed::Positive);
            check("instrument", "noise_arcsec", noise.map(rad_to_arcsec), each)?;
        }
        for p in Param::ALL.iter().copied() {
            if let Some(v) = self.fixed[p.index()] {
                check(SECTION, &format!("fixed.{p}"), v, Allowed::Finite)?;
            }
            let v = self.initial.to_array()[p.index()];
            check(SECTION, &format!("initial.{p}"), v, Allowed::Finite)?;
        }
        for t in Term::ALL.iter().filter(|t| t.param().is_none()) {
            if let Some(v) = self.fixed_extra[t.index() - 5] {
                check(SECTION, &format!("fixed.{t}"), v, Allowed::Finite)?;
            }
        }
        self.lm.validate()
    }
}

impl CalibrationSettings {
    /// Holds parameter `param` at `value_rad`, which must be finite.
    ///
    /// ```
    /// use dockcal::model::Param;
    /// let mut s = dockcal::calibrate::CalibrationSettings::default();
    /// s.fix(Param::BiasPhi, 0.0).unwrap();
    /// assert_eq!(s.fixed[Param::BiasPhi.index()], Some(0.0));
    /// let e = s.fix(Param::Delta1, f64::NAN).unwrap_err();
    /// assert_eq!(e.to_string(), "calibration.fixed.delta1 = NaN must be a finite number");
    /// ```
    pub fn fix(&mut self, param: Param, value_rad: f64) -> Result<(), SettingError> {
        check(
            SECTION,
            &format!("fixed.{param}"),
            value_rad,
            Allowed::Finite,
        )?;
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
    pub fn fix_term(&mut self, term: Term, value: f64) -> Result<(), SettingError> {
        if let Some(p) = term.param() {
            return self.fix(p, value);
        }
        check(SECTION, &format!("fixed.{term}"), value, Allowed::Finite)?;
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
