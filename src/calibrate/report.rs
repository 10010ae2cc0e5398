//! The calibration report: estimates, covariance, identifiability,
//! residuals, outliers; printed for people and written as JSON for the
//! later stages.
//!
//! The report's figures are formed by its passes at the estimate
//! ([`super::passes`]); reading one back is [`crate::io::calibration`]'s.

use super::{Loss, Termination};
use crate::model::{arcsec_to_rad, Axis, AxisValues, ModelKind, Param, RigParams};
use crate::rig::{CalibrationStatus as Status, Parameters};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use statrs::distribution::{ContinuousCDF, StudentsT};
use std::fmt;
use std::str::FromStr;

/// `Some(x)` when `x` is finite: JSON has no inf or NaN, so those become `null`.
pub(super) fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// A residual flagged by its studentized value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outlier {
    /// Line in the log.
    pub line: usize,
    /// The attitude axis.
    pub axis: Axis,
    /// Residual measured − model (arcsec).
    pub residual_arcsec: f64,
    /// Studentized residual.
    pub studentized: f64,
}

crate::named_enum! {
    /// Where the measurement noise the uncertainties rest on came from.
    ///
    /// ```
    /// use dockcal::calibrate::NoiseSource;
    /// assert_eq!(NoiseSource::of(false, true), NoiseSource::Instrument);
    /// assert!(NoiseSource::Instrument.is_absolute() && !NoiseSource::ResidualVariance.is_absolute());
    /// ```
    pub enum NoiseSource ("noise source") {
        /// The log's per-row sigma columns, absolute.
        SigmaColumns = "sigma columns",
        /// The instrument's stated noise (`[instrument]` or `--noise-arcsec`), absolute.
        Instrument = "instrument",
        /// Unknown: each axis' residual variance, which scales the covariance (the fallback).
        ResidualVariance = "residual variance",
    }
}

impl NoiseSource {
    /// The source for a log with or without sigma columns and an instrument noise.
    /// Sigma columns win over the instrument's noise.
    pub fn of(sigma_columns: bool, instrument: bool) -> Self {
        match (sigma_columns, instrument) {
            (true, _) => NoiseSource::SigmaColumns,
            (false, true) => NoiseSource::Instrument,
            (false, false) => NoiseSource::ResidualVariance,
        }
    }
    /// Whether the noise is known (absolute weights, no scaling by the residuals).
    pub fn is_absolute(&self) -> bool {
        *self != NoiseSource::ResidualVariance
    }
}

crate::named_enum! {
    /// How the parameters' covariance was formed.
    pub enum CovarianceMethod ("covariance method") {
        /// (JᵀWJ)⁻¹ with absolute weights (squared loss, known noise).
        InverseNormal = "inverse normal matrix",
        /// (JᵀWJ)⁻¹ scaled by the residual variance (squared loss, noise unknown).
        ScaledInverseNormal = "inverse normal matrix scaled by the residual variance",
        /// The robust sandwich K²·m/(m−k)·A⁻¹BA⁻¹, A = Σψ′·J̃J̃ᵀ, B = Σψ²·J̃J̃ᵀ.
        Sandwich = "robust sandwich",
    }
}

/// A χ² test of one axis' residuals against the stated noise (sigma columns
/// or the instrument's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisChi2 {
    /// The attitude axis.
    pub axis: Axis,
    /// Σ (r/σ)² over the axis' residuals used; `null` if it overflowed.
    pub chi2: Option<f64>,
    /// Degrees of freedom: residuals used less their leverages.
    pub dof: f64,
    /// P(χ²_dof ≥ chi2); `null` when it cannot be computed.
    pub p_value: Option<f64>,
    /// Observed over stated noise, √(χ²/dof).
    pub noise_ratio: Option<f64>,
    /// Whether 0.001 ≤ p ≤ 0.999.
    pub consistent: bool,
}

/// One log row's residuals, for `calibrate --residuals` and the residual plot.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualRow {
    /// Line in the log.
    pub line: usize,
    /// The commanded joint angles.
    pub cmd: crate::model::JointAngles,
    /// Residual measured − model per axis (arcsec).
    pub residual_arcsec: [f64; 3],
    /// Studentized residual per axis (the statistic the outlier test uses).
    pub studentized: [f64; 3],
    /// The robust loss' IRLS weight ω(u) = ψ(u)/u per axis (1 under the squared loss).
    pub weight: [f64; 3],
    /// Whether each axis' residual is flagged as an outlier.
    pub outlier: [bool; 3],
}

/// χ² consistency of the residuals with the log's sigmas.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Chi2Check {
    /// Σ (r/σ)² over the residuals used; `null` if it overflowed.
    pub chi2: Option<f64>,
    /// Degrees of freedom.
    pub dof: f64,
    /// P(χ²_dof ≥ chi2); `null` when it cannot be computed.
    pub p_value: Option<f64>,
    /// Whether 0.001 ≤ p ≤ 0.999.
    pub consistent: bool,
}

/// A lack-of-fit test on one axis: do the residuals vary with the setpoint more
/// than the scatter of repeated measurements at one setpoint allows?
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LackOfFit {
    /// The attitude axis.
    pub axis: Axis,
    /// F statistic: lack-of-fit mean square over pure-error mean square; `null` if infinite.
    pub f: Option<f64>,
    /// Degrees of freedom of the lack of fit (setpoints less the axis' share of parameters).
    pub dof_lack_of_fit: f64,
    /// Degrees of freedom of the pure error (rows less setpoints).
    pub dof_pure_error: f64,
    /// P(F ≥ f) if the model fitted; `null` when it cannot be computed.
    pub p_value: Option<f64>,
}

/// Identifiability of the parameters from the column-scaled Jacobian.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Identifiability {
    /// Condition number of the column-scaled Jacobian (free parameters);
    /// `null` when infinite (the log leaves a direction undetermined).
    pub condition_number: Option<f64>,
    /// Singular values of the column-scaled Jacobian, largest first.
    pub singular_values: Vec<f64>,
    /// Plain statements of what the log cannot determine; empty when all is determined.
    pub undetermined: Vec<String>,
}

impl Status {
    /// The status of a fit: undetermined first, then how the solver stopped.
    ///
    /// ```
    /// use dockcal::calibrate::{Status, Termination};
    /// assert_eq!(Status::of(true, Termination::MaxIterations), Status::MaxIterations);
    /// assert_eq!(Status::of(false, Termination::StepBelowTolerance), Status::Undetermined);
    /// assert_eq!(Status::Converged.to_string(), "converged");
    /// ```
    pub fn of(determined: bool, termination: Termination) -> Self {
        if !determined {
            Status::Undetermined
        } else if termination == Termination::MaxIterations {
            Status::MaxIterations
        } else {
            Status::Converged
        }
    }
}

/// How the residuals were weighted. In JSON the sentence [`fmt::Display`] writes.
///
/// ```
/// use dockcal::calibrate::{Loss, Weighting};
/// let w = Weighting::new(false, Loss::Huber);
/// assert_eq!(w.to_string(), "per-axis residual variance; huber loss on MAD-scaled residuals");
/// assert_eq!(w.to_string().parse::<Weighting>().unwrap(), w);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Weighting {
    /// The log's per-row sigmas, taken as absolute; squared loss.
    Sigmas,
    /// The log's per-row sigmas with a robust loss on MAD-scaled residuals.
    SigmasRobust(Loss),
    /// Each axis by its residual variance, which scales the covariance; squared loss.
    AxisVariance,
    /// Each axis by its residual variance with a robust loss on MAD-scaled residuals.
    AxisVarianceRobust(Loss),
    /// The instrument's stated noise per axis, absolute; squared loss.
    Instrument,
    /// The instrument's stated noise with a robust loss on MAD-scaled residuals.
    InstrumentRobust(Loss),
}

const SIGMAS: &str = "per-row sigmas from the log, absolute";
const AXIS_VARIANCE: &str = "per-axis residual variance";
const SCALED: &str = " (covariance scaled by it)";
const ROBUST: &str = " loss on MAD-scaled residuals";
const INSTRUMENT: &str = "instrument noise per axis, absolute";

impl Weighting {
    /// The weighting of a fit with or without the log's sigmas, under `loss`.
    pub fn new(sigmas: bool, loss: Loss) -> Self {
        match (sigmas, loss) {
            (true, Loss::Squared) => Weighting::Sigmas,
            (true, l) => Weighting::SigmasRobust(l),
            (false, Loss::Squared) => Weighting::AxisVariance,
            (false, l) => Weighting::AxisVarianceRobust(l),
        }
    }

    /// The weighting for a noise source under `loss`.
    ///
    /// ```
    /// use dockcal::calibrate::{Loss, NoiseSource, Weighting};
    /// assert_eq!(Weighting::with_noise(NoiseSource::Instrument, Loss::Squared), Weighting::Instrument);
    /// ```
    pub fn with_noise(noise: NoiseSource, loss: Loss) -> Self {
        match (noise, loss) {
            (NoiseSource::Instrument, Loss::Squared) => Weighting::Instrument,
            (NoiseSource::Instrument, l) => Weighting::InstrumentRobust(l),
            (n, l) => Weighting::new(n == NoiseSource::SigmaColumns, l),
        }
    }

    /// The loss.
    ///
    /// ```
    /// use dockcal::calibrate::{Loss, Weighting};
    /// assert_eq!(Weighting::SigmasRobust(Loss::Cauchy).loss(), Loss::Cauchy);
    /// assert!(Weighting::SigmasRobust(Loss::Cauchy).uses_sigmas());
    /// assert_eq!(Weighting::AxisVariance.loss(), Loss::Squared);
    /// ```
    pub fn loss(&self) -> Loss {
        match self {
            Weighting::Sigmas | Weighting::AxisVariance | Weighting::Instrument => Loss::Squared,
            Weighting::SigmasRobust(l)
            | Weighting::AxisVarianceRobust(l)
            | Weighting::InstrumentRobust(l) => *l,
        }
    }

    /// Whether the weights are the log's sigmas (absolute) rather than residual variances.
    pub fn uses_sigmas(&self) -> bool {
        matches!(self, Weighting::Sigmas | Weighting::SigmasRobust(_))
    }
}

impl fmt::Display for Weighting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Weighting::Sigmas => f.write_str(SIGMAS),
            Weighting::SigmasRobust(l) => write!(f, "{SIGMAS}; {l}{ROBUST}"),
            Weighting::AxisVariance => write!(f, "{AXIS_VARIANCE}{SCALED}"),
            Weighting::AxisVarianceRobust(l) => write!(f, "{AXIS_VARIANCE}; {l}{ROBUST}"),
            Weighting::Instrument => f.write_str(INSTRUMENT),
            Weighting::InstrumentRobust(l) => write!(f, "{INSTRUMENT}; {l}{ROBUST}"),
        }
    }
}

impl FromStr for Weighting {
    type Err = ReportError;
    fn from_str(s: &str) -> Result<Self, ReportError> {
        let bad = || ReportError::Weighting {
            given: s.to_string(),
        };
        let robust = |rest: &str| -> Result<Loss, ReportError> {
            let loss = rest
                .strip_prefix("; ")
                .and_then(|r| r.strip_suffix(ROBUST))
                .and_then(|l| l.parse::<Loss>().ok())
                .ok_or_else(bad)?;
            if loss == Loss::Squared {
                return Err(bad());
            }
            Ok(loss)
        };
        if let Some(rest) = s.strip_prefix(SIGMAS) {
            if rest.is_empty() {
                return Ok(Weighting::Sigmas);
            }
            return robust(rest).map(Weighting::SigmasRobust);
        }
        if let Some(rest) = s.strip_prefix(INSTRUMENT) {
            if rest.is_empty() {
                return Ok(Weighting::Instrument);
            }
            return robust(rest).map(Weighting::InstrumentRobust);
        }
        if let Some(rest) = s.strip_prefix(AXIS_VARIANCE) {
            if rest == SCALED {
                return Ok(Weighting::AxisVariance);
            }
            return robust(rest).map(Weighting::AxisVarianceRobust);
        }
        Err(bad())
    }
}

impl Serialize for Weighting {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Weighting {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = std::borrow::Cow::<'de, str>::deserialize(d)?;
        s.parse().map_err(<D::Error as serde::de::Error>::custom)
    }
}

/// What can be wrong with a calibration report's JSON.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Not JSON, or not a report's shape.
    #[error("{0}")]
    Json(#[from] serde_json::Error),
    /// A `weighting` this version does not write.
    #[error("unknown weighting `{given}`")]
    Weighting {
        /// The text read.
        given: String,
    },
    /// The matrices' order is not the parameters' order.
    #[error(
        "parameter_order is [{}], expected [{}]",
        join(found),
        join(Param::ALL)
    )]
    ParameterOrder {
        /// The order read.
        found: Vec<Param>,
    },
    /// A value that parses but no stage may use ([`crate::io::calibration`]).
    #[error("`{key}`: {message}")]
    Invalid {
        /// The JSON key, as `parameters.delta1.value_arcsec` or `covariance_arcsec2[1][2]`.
        key: String,
        /// What was expected.
        message: String,
        /// 1-based line of the value.
        line: usize,
        /// 1-based column of the value.
        column: usize,
    },
}

fn join(p: &[Param]) -> String {
    p.iter().map(|p| p.name()).collect::<Vec<_>>().join(", ")
}

impl ReportError {
    /// The line (1-based) of a JSON error; 0 for errors of the content as a whole.
    pub fn line(&self) -> usize {
        match self {
            ReportError::Json(e) => e.line(),
            ReportError::Invalid { line, .. } => *line,
            _ => 0,
        }
    }
    /// The column (1-based) of a JSON error; 0 for errors of the content as a whole.
    pub fn column(&self) -> usize {
        match self {
            ReportError::Json(e) => e.column(),
            ReportError::Invalid { column, .. } => *column,
            _ => 0,
        }
    }
}

/// Everything a calibration found. The JSON form ([`CalibrationReport::to_json`])
/// is what later stages read; its angles are arc-seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReport {
    /// The estimates ± 1σ (arcsec).
    pub parameters: Parameters,
    /// Correlation matrix in the order of `parameter_order` (`null` for fixed or undetermined).
    pub correlation: Vec<Vec<Option<f64>>>,
    /// Covariance (arcsec²), same order.
    pub covariance_arcsec2: Vec<Vec<Option<f64>>>,
    /// The order of the matrices' rows and columns: [`Param::ALL`].
    pub parameter_order: Vec<Param>,
    /// Residual RMS per axis over all rows (arcsec).
    pub residual_rms_arcsec: AxisValues,
    /// Robust (1.4826·MAD) residual scale per axis (arcsec for logs without sigmas; in σ units with).
    pub residual_robust_scale: AxisValues,
    /// The model fitted.
    pub model: ModelKind,
    /// The loss.
    pub loss: Loss,
    /// Rows fitted.
    pub n_rows: usize,
    /// How the calibration ended.
    pub status: Status,
    /// How the residuals were weighted.
    pub weighting: Weighting,
    /// Levenberg–Marquardt iterations, over all stages.
    pub iterations: u64,
    /// Why the last stage stopped.
    pub termination: Termination,
    /// The final objective; `null` if not finite.
    pub final_cost: Option<f64>,
    /// Identifiability.
    pub identifiability: Identifiability,
    /// χ² check, for logs with sigmas.
    pub chi2: Option<Chi2Check>,
    /// Lack-of-fit tests per axis, when the log repeats setpoints (consecutive rows at one setpoint).
    #[serde(default)]
    pub lack_of_fit: Vec<LackOfFit>,
    /// Degrees of freedom of the standard deviations: `null` when they are absolute
    /// (sigmas from the log), else that of the per-axis residual variances. Use
    /// Student's t with it for intervals ([`CalibrationReport::half_width95_arcsec`]).
    pub std_dof: Option<f64>,
    /// Studentized threshold used for outliers.
    pub outlier_threshold: f64,
    /// Flagged residuals, largest first.
    pub outliers: Vec<Outlier>,
    /// Warnings, in plain words.
    pub warnings: Vec<String>,
    /// The log fitted, where known.
    #[serde(default)]
    pub source_log: Option<String>,
    /// Where the noise came from (`null` in reports of earlier versions).
    #[serde(default)]
    pub noise_source: Option<NoiseSource>,
    /// The instrument's stated noise used (arcsec), when it weighted the fit.
    #[serde(default)]
    pub instrument_noise_arcsec: Option<AxisValues>,
    /// How the covariance was formed (`null` in reports of earlier versions).
    #[serde(default)]
    pub covariance_method: Option<CovarianceMethod>,
    /// χ² per axis against the stated noise (sigma columns or instrument), when known.
    #[serde(default)]
    pub chi2_per_axis: Vec<AxisChi2>,
    /// Under the squared loss with outliers: the Huber fit's estimates, for comparison.
    #[serde(default)]
    pub robust_comparison: Option<Parameters>,
    /// The term library's part: the families fitted, how they were chosen, the
    /// score tests of the ones left out, the correlations and identifiability of
    /// every term (`null` for the closed form and reports of earlier versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub terms: Option<super::terms_report::TermsReport>,
    /// One row per log row, when [`CalibrationSettings::keep_residuals`] asked for them.
    #[serde(skip)]
    pub residuals: Vec<ResidualRow>,
    /// Every row's residuals kept compactly (37 bytes a row), when
    /// [`CalibrationSettings::keep_residual_stats`] asked for them: read them with the log's rows.
    #[serde(skip)]
    pub residual_stats: Option<super::residuals::Residuals>,
    /// The estimate (rad), for use in code.
    #[serde(skip)]
    pub params: RigParams,
}

impl CalibrationReport {
    /// Refuses a calibration of `log` whose values its own `compensate` would refuse
    /// under `reference` (the one message the CLI and the Python bindings give).
    ///
    /// ```
    /// use dockcal::calibrate::{calibrate, CalibrationError, CalibrationSettings};
    /// use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// use dockcal::rig::Measurement;
    /// use dockcal::terms::Reference;
    /// let rows = |truth: RigParams| -> Vec<Measurement> { (0..36).map(|i| {
    ///     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 10.0 * (i % 2) as f64);
    ///     Measurement { line: i + 1, cmd, att: ModelKind::Exact.attitude(&truth, &cmd), sigma: None }
    /// }).collect() };
    /// let s = CalibrationSettings::default();
    /// let good = calibrate(&rows(RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0)), &s).unwrap();
    /// assert!(good.refuse_implausible("log.csv", Reference::Rig).is_ok());
    /// let mut bad = good.clone();
    /// bad.parameters = dockcal::rig::Parameters::from_fn(|p| {
    ///     dockcal::rig::ParamEstimate { value_arcsec: 1e9, ..good.parameters[p] }
    /// });
    /// let e = bad.refuse_implausible("log.csv", Reference::Rig).unwrap_err();
    /// assert!(matches!(e, CalibrationError::Implausible { .. }));
    /// assert!(e.to_string().starts_with("log.csv: the fitted rig is implausible: "));
    /// ```
    pub fn refuse_implausible(
        &self,
        log: &str,
        reference: crate::terms::Reference,
    ) -> Result<(), super::CalibrationError> {
        self.parameters.check_plausible(reference).map_err(|why| {
            super::CalibrationError::Implausible {
                log: log.to_string(),
                why,
            }
        })
    }

    /// Whether every free parameter is determined by the log.
    pub fn is_determined(&self) -> bool {
        self.identifiability.undetermined.is_empty() && self.status != Status::Undetermined
    }

    /// Half-width (arcsec) of the two-sided 95 % interval of parameter `p`;
    /// `None` for fixed or undetermined parameters.
    pub fn half_width95_arcsec(&self, p: Param) -> Option<f64> {
        let t = self.std_dof.map_or(1.959964, t95);
        self.parameters[p].std_arcsec.map(|s| t * s)
    }

    /// The JSON text of the report.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }

    /// The covariance (rad²) in the order of [`Param::ALL`], zero for fixed parameters.
    pub fn covariance_rad2(&self) -> [[f64; 5]; 5] {
        let k = arcsec_to_rad(1.0).powi(2);
        std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                self.covariance_arcsec2
                    .get(i)
                    .and_then(|r| r.get(j))
                    .copied()
                    .flatten()
                    .unwrap_or(0.0)
                    * k
            })
        })
    }
}

/// The two-sided 95 % interval half-width factor for `dof` degrees of freedom (Student t).
///
/// ```
/// let t = dockcal::calibrate::t95(1e6);
/// assert!((t - 1.96).abs() < 1e-3);
/// ```
pub fn t95(dof: f64) -> f64 {
    StudentsT::new(0.0, 1.0, dof.max(1.0))
        .map(|t| t.inverse_cdf(0.975))
        .unwrap_or(1.959964)
}

/// A value printed as before the `null`s: missing numbers print as NaN or inf.
pub(super) fn or_nan(x: Option<f64>) -> f64 {
    x.unwrap_or(f64::NAN)
}

impl CalibrationReport {
    fn fmt_header(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "calibration: {} rows, model {}, loss {}, weighting: {}",
            self.n_rows, self.model, self.loss, self.weighting
        )?;
        if let (Some(n), Some(c)) = (self.noise_source, self.covariance_method) {
            let short = |x: f64| {
                let t = format!("{x:.6}");
                t.trim_end_matches('0').trim_end_matches('.').to_string()
            };
            let stated = self.instrument_noise_arcsec.map_or(String::new(), |v| {
                format!(
                    " (yaw {}\", roll {}\", pitch {}\")",
                    short(v.yaw),
                    short(v.roll),
                    short(v.pitch)
                )
            });
            writeln!(f, "noise: {n}{stated}; covariance: {c}")?;
        }
        writeln!(
            f,
            "status: {} ({} iterations; {}; final cost {:.6e}; condition number {:.3e})",
            self.status,
            self.iterations,
            self.termination,
            or_nan(self.final_cost),
            self.identifiability
                .condition_number
                .unwrap_or(f64::INFINITY)
        )
    }

    fn fmt_parameters(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "parameters (arcsec, ±1σ):")?;
        for (name, p) in self.parameters.iter() {
            let std = match (p.fixed, p.std_arcsec) {
                (true, _) => "fixed".to_string(),
                (false, Some(s)) => format!("± {s:.4}"),
                (false, None) => "undetermined".to_string(),
            };
            writeln!(f, "  {:<11} {:>12.4}  {std}", name.name(), p.value_arcsec)?;
        }
        writeln!(f, "correlations:")?;
        write!(f, "  {:<11}", "")?;
        for n in Param::ALL {
            write!(f, " {:>10}", n.name())?;
        }
        writeln!(f)?;
        for (i, n) in Param::ALL.iter().enumerate() {
            write!(f, "  {:<11}", n.name())?;
            for j in 0..Param::ALL.len() {
                match self
                    .correlation
                    .get(i)
                    .and_then(|r| r.get(j))
                    .copied()
                    .flatten()
                {
                    Some(c) => write!(f, " {c:>10.3}")?,
                    None => write!(f, " {:>10}", "-")?,
                }
            }
            writeln!(f)?;
        }
        Ok(())
    }

    fn fmt_statistics(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self.residual_rms_arcsec;
        writeln!(
            f,
            "residual RMS (arcsec): yaw {:.4}, roll {:.4}, pitch {:.4}",
            r.yaw, r.roll, r.pitch
        )?;
        if let Some(c) = &self.chi2 {
            writeln!(
                f,
                "chi-square: {:.1} on {} dof, p = {:.3} ({})",
                c.chi2.unwrap_or(f64::INFINITY),
                c.dof,
                or_nan(c.p_value),
                if c.consistent {
                    "consistent with the sigmas"
                } else {
                    "NOT consistent with the sigmas"
                }
            )?;
        }
        for c in &self.chi2_per_axis {
            writeln!(
                f,
                "chi-square, {}: {:.1} on {:.0} dof, p = {:.3}, noise {:.2} x stated ({})",
                c.axis,
                c.chi2.unwrap_or(f64::INFINITY),
                c.dof,
                or_nan(c.p_value),
                or_nan(c.noise_ratio),
                if c.consistent {
                    "consistent"
                } else {
                    "NOT consistent"
                }
            )?;
        }
        for l in &self.lack_of_fit {
            writeln!(
                f,
                "lack of fit, {}: F = {:.2} on {:.0} and {:.0} dof, p = {:.3}",
                l.axis,
                l.f.unwrap_or(f64::INFINITY),
                l.dof_lack_of_fit,
                l.dof_pure_error,
                or_nan(l.p_value)
            )?;
        }
        Ok(())
    }

    fn fmt_outliers(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.outliers.is_empty() {
            return writeln!(
                f,
                "outliers: none (|studentized residual| > {:.2})",
                self.outlier_threshold
            );
        }
        writeln!(
            f,
            "outliers: {} residuals with |studentized| > {:.2}:",
            self.outliers.len(),
            self.outlier_threshold
        )?;
        for o in self.outliers.iter().take(20) {
            writeln!(
                f,
                "  line {:>7} {:<5} residual {:>10.3}\"  studentized {:>8.2}",
                o.line,
                o.axis.name(),
                o.residual_arcsec,
                o.studentized
            )?;
        }
        if self.outliers.len() > 20 {
            writeln!(
                f,
                "  ... and {} more (all are in the JSON)",
                self.outliers.len() - 20
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for CalibrationReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.fmt_header(f)?;
        self.fmt_parameters(f)?;
        self.fmt_statistics(f)?;
        self.fmt_outliers(f)?;
        if let Some(t) = &self.terms {
            write!(f, "{t}")?;
        }
        for u in &self.identifiability.undetermined {
            writeln!(f, "NOT DETERMINED: {u}")?;
        }
        for w in &self.warnings {
            writeln!(f, "warning: {w}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighting_reads_the_sentences_earlier_versions_wrote() {
        // The texts as written before the weighting was typed.
        let old = [
            ("per-row sigmas from the log, absolute", Weighting::Sigmas),
            (
                "per-row sigmas from the log, absolute; cauchy loss on MAD-scaled residuals",
                Weighting::SigmasRobust(Loss::Cauchy),
            ),
            (
                "per-axis residual variance (covariance scaled by it)",
                Weighting::AxisVariance,
            ),
            (
                "per-axis residual variance; huber loss on MAD-scaled residuals",
                Weighting::AxisVarianceRobust(Loss::Huber),
            ),
        ];
        for (text, w) in old {
            assert_eq!(text.parse::<Weighting>().unwrap(), w, "{text}");
            assert_eq!(w.to_string(), text);
            let json = serde_json::to_string(&w).unwrap();
            assert_eq!(serde_json::from_str::<Weighting>(&json).unwrap(), w);
        }
        for bad in [
            "",
            "per-axis residual variance",
            "per-axis residual variance; squared loss on MAD-scaled residuals",
            "per-row sigmas from the log, absolute; tukey loss on MAD-scaled residuals",
        ] {
            assert!(bad.parse::<Weighting>().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn every_weighting_round_trips() {
        for sigmas in [false, true] {
            for &loss in Loss::ALL {
                let w = Weighting::new(sigmas, loss);
                assert_eq!((w.uses_sigmas(), w.loss()), (sigmas, loss));
                assert_eq!(w.to_string().parse::<Weighting>().unwrap(), w);
            }
        }
    }

    #[test]
    fn parameters_need_every_name() {
        let one = r#"{"value_arcsec": 1.5, "std_arcsec": null, "fixed": true}"#;
        let all: Vec<String> = Param::ALL
            .iter()
            .map(|p| format!("\"{p}\": {one}"))
            .collect();
        let p: Parameters = serde_json::from_str(&format!("{{{}}}", all.join(","))).unwrap();
        assert!(p.iter().all(|(_, e)| e.value_arcsec == 1.5 && e.fixed));
        let e = serde_json::from_str::<Parameters>(&format!("{{{}}}", all[..4].join(",")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing parameter `bias_phi`"), "{e}");
        let e = serde_json::from_str::<Parameters>(&format!(
            "{{{}, \"delta9\": {one}}}",
            all.join(",")
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("unknown parameter `delta9`"), "{e}");
    }

    #[test]
    fn status_follows_identifiability_then_the_solver() {
        use Termination as T;
        assert_eq!(
            Status::of(false, T::StepBelowTolerance),
            Status::Undetermined
        );
        assert_eq!(Status::of(false, T::MaxIterations), Status::Undetermined);
        assert_eq!(Status::of(true, T::MaxIterations), Status::MaxIterations);
        for t in [
            T::StepBelowTolerance,
            T::CostChangeBelowTolerance,
            T::FinalStep,
            T::DampingAtLimit,
        ] {
            assert_eq!(Status::of(true, t), Status::Converged);
        }
    }
}
