//! The calibration report: estimates, covariance, identifiability,
//! residuals, outliers; printed for people and written as JSON for the
//! later stages.
//!
//! [`build`] runs the report's stages in order: identifiability, covariance,
//! the residual pass, outliers, the covariance's scale, lack of fit, χ²,
//! warnings, assembly. Each is a function of its own below.

use super::problem::{PaperRows, Problem, RowModel};
use super::{CalibrationError, CalibrationSettings, Loss, Termination};
use crate::model::{arcsec_to_rad, rad_to_arcsec, Axis, AxisValues, ModelKind, Param, RigParams};
use crate::rig::{CalibrationStatus as Status, LogRows, ParamEstimate, Parameters};
use nalgebra::{DMatrix, DVector, SMatrix, SVector, SymmetricEigen};
use rayon::prelude::*;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor, Normal, StudentsT};
use std::fmt;
use std::str::FromStr;

/// `Some(x)` when `x` is finite: JSON has no inf or NaN, so those become `null`.
fn finite(x: f64) -> Option<f64> {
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
    /// A value that parses but no stage may use ([`super::validate`]).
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
    pub terms: Option<super::extended::TermsReport>,
    /// One row per log row, when [`CalibrationSettings::keep_residuals`] asked for them.
    #[serde(skip)]
    pub residuals: Vec<ResidualRow>,
    /// The estimate (rad), for use in code.
    #[serde(skip)]
    pub params: RigParams,
}

impl CalibrationReport {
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

    /// Reads a report back from its JSON text, restoring [`CalibrationReport::params`].
    ///
    /// ```
    /// use dockcal::calibrate::CalibrationReport;
    /// let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/calibration.json")).unwrap();
    /// let rep = CalibrationReport::from_json(&text).unwrap();
    /// assert!(rep.params.delta1 != 0.0);
    /// let e = CalibrationReport::from_json("{\n  \"parameters\": 3\n}").unwrap_err();
    /// assert_eq!(e.line(), 2);
    /// ```
    pub fn from_json(text: &str) -> Result<Self, ReportError> {
        let mut r: CalibrationReport = serde_json::from_str(text)?;
        if r.parameter_order != Param::ALL {
            return Err(ReportError::ParameterOrder {
                found: r.parameter_order,
            });
        }
        super::validate::check(&r, text)?;
        r.params = r.parameters.rig_params();
        Ok(r)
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

pub(super) struct Inputs<'a, 'b> {
    pub rows: &'a LogRows,
    pub settings: &'a CalibrationSettings,
    pub problem: &'a Problem<'b, PaperRows, 5>,
    pub estimate: RigParams,
    pub normal: &'a super::NormalEquations,
    pub free: &'a [usize],
    pub has_sigma: bool,
    pub noise: NoiseSource,
    pub iterations: u64,
    pub termination: Termination,
    pub n_residuals: usize,
}

/// Joins coefficients and names into "0.71·delta1 − 0.70·bias_phi".
pub(super) fn combination(v: &[f64], names: &[&str]) -> String {
    let mut terms: Vec<(f64, &str)> = v
        .iter()
        .copied()
        .zip(names.iter().copied())
        .filter(|(c, _)| c.abs() >= 0.2)
        .collect();
    terms.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
    let sign = if terms.first().is_some_and(|t| t.0 < 0.0) {
        -1.0
    } else {
        1.0
    };
    let mut s = String::new();
    for (i, (c, n)) in terms.iter().enumerate() {
        let c = c * sign;
        if i == 0 {
            s.push_str(&format!("{c:.2}·{n}"));
        } else {
            s.push_str(&format!(
                " {} {:.2}·{n}",
                if c < 0.0 { "−" } else { "+" },
                c.abs()
            ));
        }
    }
    s
}

/// The spectrum of the column-scaled JᵀWJ over the `live` parameters: its
/// singular values (largest first), their eigenvector columns, and the eigenvectors.
fn scaled_spectrum(
    a: &DMatrix<f64>,
    d: &[f64],
    live: &[usize],
) -> (Vec<f64>, Vec<usize>, DMatrix<f64>) {
    if live.is_empty() {
        // Nothing the log determines (SymmetricEigen panics on an empty matrix).
        return (Vec::new(), Vec::new(), DMatrix::zeros(0, 0));
    }
    let scaled = DMatrix::from_fn(live.len(), live.len(), |i, j| {
        a[(live[i], live[j])] / (d[live[i]] * d[live[j]])
    });
    let eig = SymmetricEigen::new(scaled);
    let mut order: Vec<usize> = (0..live.len()).collect();
    order.sort_by(|&x, &y| eig.eigenvalues[y].total_cmp(&eig.eigenvalues[x]));
    let sv: Vec<f64> = order
        .iter()
        .map(|&i| eig.eigenvalues[i].max(0.0).sqrt())
        .collect();
    (sv, order, eig.eigenvectors)
}

/// Stage 1, identifiability: the SVD of the column-scaled Jacobian, through
/// JᵀWJ = VΣ²Vᵀ, and plain statements of what the log leaves undetermined.
fn identifiability(inp: &Inputs<'_, '_>) -> Identifiability {
    let k = inp.free.len();
    let names: Vec<&str> = inp.free.iter().map(|&i| Param::ALL[i].name()).collect();
    let a = &inp.normal.jtwj;
    let d: Vec<f64> = (0..k).map(|i| a[(i, i)].max(0.0).sqrt()).collect();
    let dmax = d.iter().fold(0.0f64, |x, &y| x.max(y));
    let live: Vec<usize> = (0..k)
        .filter(|&i| d[i] > 1e-12 * dmax && d[i] > 0.0)
        .collect();
    let mut undetermined: Vec<String> = (0..k)
        .filter(|i| !live.contains(i))
        .map(|i| {
            format!(
                "{} has no effect on any measured attitude in this log",
                names[i]
            )
        })
        .collect();
    let (sv, order, vectors) = scaled_spectrum(a, &d, &live);
    let smax = sv.first().copied().unwrap_or(0.0);
    let smin = sv.last().copied().unwrap_or(0.0);
    let condition_number = if live.len() < k || smin <= 0.0 {
        None
    } else {
        finite(smax / smin)
    };
    let live_names: Vec<&str> = live.iter().map(|&i| names[i]).collect();
    for (pos, &i) in order.iter().enumerate() {
        if sv[pos] < inp.settings.rank_tolerance * smax {
            let v: Vec<f64> = vectors.column(i).iter().copied().collect();
            undetermined.push(format!(
                "the log cannot determine the combination {} (relative singular value {:.1e}): the data fit any value of it equally well",
                combination(&v, &live_names),
                sv[pos] / smax
            ));
        }
    }
    if !undetermined.is_empty() {
        undetermined.extend(single_psi_note(inp));
    }
    Identifiability {
        condition_number,
        singular_values: sv,
        undetermined,
    }
}

/// Why a log at one ψ cannot determine the tilts, when that is the case.
fn single_psi_note(inp: &Inputs<'_, '_>) -> Option<String> {
    let psi0 = inp.rows.get(0).cmd.psi;
    let tilt_free = inp.free.iter().any(|&i| i < 2);
    (tilt_free && inp.rows.iter().all(|m| (m.cmd.psi - psi0).abs() < 1e-9)).then(|| format!(
        "every pose has psi = {:.4} deg: at a single psi the tilts delta1, delta2 act exactly like a combination of the joint biases (at psi = 0 they have no effect at all); add poses at other psi, or hold delta1 and delta2 with --fix",
        psi0.to_degrees()
    ))
}

/// Stage 2, covariance: (JᵀWJ)⁻¹ of the free parameters, when all are determined.
fn inverse_normal(a: &DMatrix<f64>, determined: bool) -> Option<DMatrix<f64>> {
    if !determined {
        return None;
    }
    a.clone()
        .cholesky()
        .map(|c| c.inverse())
        .or_else(|| a.clone().try_inverse())
}

/// (JᵀWJ)⁻¹ spread over all five parameters, zero for the fixed ones.
fn spread5(ai: &DMatrix<f64>, free: &[usize]) -> SMatrix<f64, 5, 5> {
    let mut m = SMatrix::<f64, 5, 5>::zeros();
    for (i, &fi) in free.iter().enumerate() {
        for (j, &fj) in free.iter().enumerate() {
            m[(fi, fj)] = ai[(i, j)];
        }
    }
    m
}

/// A row's normalised residuals u and leverages h, per axis.
#[derive(Clone, Copy)]
struct RowStat {
    u: [f64; 3],
    h: [f32; 3],
}

/// Every row's [`RowStat`], in two vectors (36 bytes a row, no padding).
struct RowStats {
    u: Vec<[f64; 3]>,
    h: Vec<[f32; 3]>,
}

impl RowStats {
    fn par_iter(&self) -> impl IndexedParallelIterator<Item = RowStat> + '_ {
        self.u
            .par_iter()
            .zip(&self.h)
            .map(|(&u, &h)| RowStat { u, h })
    }
    fn len(&self) -> usize {
        self.u.len()
    }

    /// Per axis, over the residuals that `keep(flag, axis)` keeps: Σu², their
    /// count and Σh; summed in parallel, in fixed chunks.
    fn kept_sums(&self, flags: &[u8], keep: impl Fn(u8, usize) -> bool + Sync) -> [[f64; 3]; 3] {
        let add = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
            std::array::from_fn(|q| std::array::from_fn(|ax| a[q][ax] + b[q][ax]))
        };
        super::problem::fold_chunks(
            self.len(),
            |range| {
                let mut acc = [[0.0f64; 3]; 3];
                for i in range {
                    let (u, h, f) = (self.u[i], self.h[i], flags[i]);
                    for ax in 0..3 {
                        if keep(f, ax) {
                            acc[0][ax] += u[ax] * u[ax];
                            acc[1][ax] += 1.0;
                            acc[2][ax] += h[ax] as f64;
                        }
                    }
                }
                acc
            },
            [[0.0; 3]; 3],
            add,
        )
    }
}

/// The sandwich's sums over the rows: A = Σψ′(u)·J̃J̃ᵀ, B = Σψ(u)²·J̃J̃ᵀ
/// (upper triangles until [`PassSums::finish`]), Σψ′ and Σψ′²; and,
/// for every loss, the raw residuals' sum of squares per axis (rad²); and,
/// with a covariance, the objective's gradient Σω·u·J̃, ½Σu² (the normalised
/// residuals' half sum of squares, row by row), and per axis Σu² and Σh (as
/// [`RowStats::kept_sums`] forms them over every row: the same bits).
#[derive(Clone, Copy)]
struct PassSums {
    a: SMatrix<f64, 5, 5>,
    b: SMatrix<f64, 5, 5>,
    s1: f64,
    s2: f64,
    rss: [f64; 3],
    g: [f64; 5],
    half_wss: f64,
    uu: [f64; 3],
    hh: [f64; 3],
}

impl PassSums {
    fn zero() -> Self {
        Self {
            a: SMatrix::zeros(),
            b: SMatrix::zeros(),
            s1: 0.0,
            s2: 0.0,
            rss: [0.0; 3],
            g: [0.0; 5],
            half_wss: 0.0,
            uu: [0.0; 3],
            hh: [0.0; 3],
        }
    }
    fn add(self, o: Self) -> Self {
        Self {
            a: self.a + o.a,
            b: self.b + o.b,
            s1: self.s1 + o.s1,
            s2: self.s2 + o.s2,
            rss: std::array::from_fn(|ax| self.rss[ax] + o.rss[ax]),
            g: std::array::from_fn(|i| self.g[i] + o.g[i]),
            half_wss: self.half_wss + o.half_wss,
            uu: std::array::from_fn(|ax| self.uu[ax] + o.uu[ax]),
            hh: std::array::from_fn(|ax| self.hh[ax] + o.hh[ax]),
        }
    }
    fn finish(mut self) -> Self {
        super::problem::mirror_upper(&mut self.a);
        super::problem::mirror_upper(&mut self.b);
        self
    }
}

/// Stage 3, the residual pass: normalised residuals and, with a covariance,
/// leverages (robustly weighted) of every row; under a robust loss, in the
/// same pass over the model, the sandwich's sums (stage 3b); and the raw
/// residuals' sum of squares per axis.
/// The allocation is tried first, so that a log too large for memory is an
/// error ([`CalibrationError::OutOfMemory`]) rather than an abort.
fn residual_pass(
    inp: &Inputs<'_, '_>,
    ainv5: Option<&SMatrix<f64, 5, 5>>,
) -> Result<(RowStats, Option<PassSums>, PassSums), CalibrationError> {
    let pr = inp.problem;
    let tuning = pr.loss.tuning();
    let robust = ainv5.is_some() && pr.loss != Loss::Squared;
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
    let pm = &pr.model.prepare(&inp.estimate.to_array());
    let sw_sums = u
        .par_chunks_mut(super::problem::CHUNK)
        .zip(h.par_chunks_mut(super::problem::CHUNK))
        .enumerate()
        .map(|(c, (us, hs))| {
            let mut acc = PassSums::zero();
            for (k, (su, sh)) in us.iter_mut().zip(hs).enumerate() {
                let m = inp.rows.get(c * super::problem::CHUNK + k);
                let (r, j) = pr.residual(pm, &m);
                let sw = pr.sqrt_w(&m);
                for ax in 0..3 {
                    su[ax] = r[ax] * sw[ax];
                    acc.rss[ax] += r[ax] * r[ax];
                    let Some(ai) = ainv5 else { continue };
                    let jr: SVector<f64, 5> = j.row(ax).transpose() * sw[ax];
                    let c = tuning * pr.scale[ax];
                    let (_, omega) = pr.loss.rho_weight(su[ax], c);
                    sh[ax] = (omega * jr.dot(&(ai * jr))) as f32;
                    acc.half_wss += 0.5 * su[ax] * su[ax];
                    acc.uu[ax] += su[ax] * su[ax];
                    acc.hh[ax] += sh[ax] as f64;
                    for (g, x) in acc.g.iter_mut().zip(jr.iter()) {
                        *g += x * (omega * su[ax]);
                    }
                    if robust {
                        let d = pr.loss.psi_slope(su[ax], c);
                        let x: [f64; 5] = jr.into();
                        super::problem::add_outer_upper(&mut acc.a, &x, d);
                        super::problem::add_outer_upper(&mut acc.b, &x, (omega * su[ax]).powi(2));
                        acc.s1 += d;
                        acc.s2 += d * d;
                    }
                }
            }
            acc
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold(PassSums::zero(), PassSums::add);
    Ok((RowStats { u, h }, robust.then(|| sw_sums.finish()), sw_sums))
}

/// The RMS of the raw residuals (arcsec, from their sum of squares `rss`) and
/// the robust scale of the normalised ones, per axis.
fn residual_scales(inp: &Inputs<'_, '_>, stats: &RowStats, rss: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let n = inp.rows.len() as f64;
    let rms: [f64; 3] = std::array::from_fn(|ax| rad_to_arcsec((rss[ax] / n).sqrt()));
    let robust_scale = super::mad::mad_scales_of(stats.len(), |i| stats.u[i]);
    (rms, robust_scale)
}

/// The family-wise rate of the default outlier bound.
const OUTLIER_FAMILY_RATE: f64 = 0.01;

/// The two-sided Bonferroni bound at 1 % family-wise over `m` residuals: the
/// normal's (known noise) or, with `dof` degrees of freedom, Student's t.
fn bonferroni_bound(m: f64, dof: Option<f64>) -> f64 {
    let q = 1.0 - OUTLIER_FAMILY_RATE / (2.0 * m.max(1.0));
    match dof {
        None => Normal::new(0.0, 1.0)
            .map(|n| n.inverse_cdf(q))
            .unwrap_or(3.0),
        Some(d) => StudentsT::new(0.0, 1.0, d.max(1.0))
            .map(|t| t.inverse_cdf(q))
            .unwrap_or(3.0),
    }
}

/// How residuals are studentized. With known noise (sigma columns, the
/// instrument's) t = u/√(1−h), u in σ units. Without, u is divided by the
/// axis' residual standard deviation with the residual itself left out
/// (externally studentized), which follows Student's t on ν − 1 dof.
struct Studentizer {
    absolute: bool,
    /// Per axis: Σ u² over the residuals not flagged.
    ss: [f64; 3],
    /// Per axis: residual degrees of freedom ν (residuals not flagged less their leverages).
    nu: [f64; 3],
    /// Per axis: the bound |t| must exceed to be flagged.
    bound: [f64; 3],
}

impl Studentizer {
    fn t(&self, ax: usize, u: f64, h: f64, flagged: bool) -> f64 {
        let q = (1.0 - h).max(1e-6);
        if self.absolute {
            return u / q.sqrt();
        }
        let s2 = if flagged {
            self.ss[ax] / self.nu[ax].max(1.0)
        } else {
            (self.ss[ax] - u * u / q).max(0.0) / (self.nu[ax] - 1.0).max(1.0)
        };
        u / (s2 * q).sqrt().max(1e-300)
    }

    /// Re-estimates the scales and bounds from the residuals not in `flags`.
    fn refit(&mut self, stats: &RowStats, flags: &[u8], s: &CalibrationSettings, m: f64) {
        let sums = stats.kept_sums(flags, |f, ax| f & (1 << ax) == 0);
        self.fit_sums(sums, s, m);
    }

    /// Sets the scales and bounds from the kept residuals' sums `[Σu², count, Σh]`.
    fn fit_sums(&mut self, [ss, n, tr]: [[f64; 3]; 3], s: &CalibrationSettings, m: f64) {
        self.ss = ss;
        self.nu = std::array::from_fn(|ax| (n[ax] - tr[ax]).max(1.0));
        let absolute = self.absolute;
        let nu = self.nu;
        self.bound = std::array::from_fn(|ax| {
            s.outlier_threshold
                .unwrap_or_else(|| bonferroni_bound(m, (!absolute).then(|| nu[ax] - 1.0)))
        });
    }

    /// The flags of every row (bit `ax` per axis) under the current scales.
    fn flags(&self, stats: &RowStats, old: &[u8]) -> Vec<u8> {
        stats
            .par_iter()
            .zip(old)
            .map(|(st, &f)| {
                (0..3).fold(0u8, |acc, ax| {
                    let t = self.t(ax, st.u[ax], st.h[ax] as f64, f & (1 << ax) != 0);
                    acc | (((t.abs() > self.bound[ax]) as u8) << ax)
                })
            })
            .collect()
    }
}

/// Stage 4, outliers: the residuals whose |studentized value| exceeds the
/// bound (1 % family-wise unless the settings give one), largest first; a
/// per-row bit mask of the flagged axes (bit `ax`), so that later passes look
/// a residual up in constant time; and the studentizer. Without known noise
/// the flags and the scale they leave are iterated to a fixed point, from
/// MAD-based flags for a robust loss.
fn find_outliers(
    inp: &Inputs<'_, '_>,
    stats: &RowStats,
    robust_scale: &[f64; 3],
    every_row: Option<[[f64; 3]; 3]>,
) -> (Vec<Outlier>, Vec<u8>, Studentizer) {
    let m = inp.n_residuals as f64;
    let mut st = Studentizer {
        absolute: inp.noise.is_absolute(),
        ss: [0.0; 3],
        nu: [1.0; 3],
        bound: [0.0; 3],
    };
    let none = vec![0u8; stats.len()];
    // The sums over every row, from the residual pass when it formed them.
    match every_row {
        Some(sums) => st.fit_sums(sums, inp.settings, m),
        None => st.refit(stats, &none, inp.settings, m),
    }
    let mut flags = if st.absolute || inp.problem.loss == Loss::Squared {
        none
    } else {
        let z = bonferroni_bound(m, None);
        stats
            .par_iter()
            .map(|r| {
                (0..3).fold(0u8, |acc, ax| {
                    let lim = z * robust_scale[ax] * (1.0 - r.h[ax] as f64).max(1e-6).sqrt();
                    acc | (((r.u[ax].abs() > lim) as u8) << ax)
                })
            })
            .collect()
    };
    for round in 0..20 {
        // The first round's flags are the refit's above when none were set.
        if !st.absolute && (round > 0 || flags.iter().any(|&f| f != 0)) {
            st.refit(stats, &flags, inp.settings, m);
        }
        let next = st.flags(stats, &flags);
        if next == flags {
            break;
        }
        flags = next;
    }
    let flagged: Vec<usize> = flags
        .par_iter()
        .enumerate()
        .filter(|&(_, &f)| f != 0)
        .map(|(i, _)| i)
        .collect();
    let mut outliers = Vec::new();
    for i in flagged {
        let (r, row, flag) = (
            RowStat {
                u: stats.u[i],
                h: stats.h[i],
            },
            inp.rows.get(i),
            flags[i],
        );
        for (ax, axis) in Axis::ALL.iter().enumerate() {
            if flag & (1 << ax) != 0 {
                outliers.push(Outlier {
                    line: row.line,
                    axis: *axis,
                    residual_arcsec: rad_to_arcsec(r.u[ax] / inp.problem.sqrt_w(&row)[ax]),
                    studentized: st.t(ax, r.u[ax], r.h[ax] as f64, true),
                });
            }
        }
    }
    outliers.sort_by(|x, y| y.studentized.abs().total_cmp(&x.studentized.abs()));
    (outliers, flags, st)
}

/// Stage 4b, the rows for `--residuals` and the residual plot.
fn residual_rows(
    inp: &Inputs<'_, '_>,
    stats: &RowStats,
    flags: &[u8],
    st: &Studentizer,
) -> Vec<ResidualRow> {
    let pr = inp.problem;
    let tuning = pr.loss.tuning();
    stats
        .par_iter()
        .enumerate()
        .zip(flags)
        .map(|((i, r), &f)| {
            let row = inp.rows.get(i);
            let sw = pr.sqrt_w(&row);
            let out: [bool; 3] = std::array::from_fn(|ax| f & (1 << ax) != 0);
            ResidualRow {
                line: row.line,
                cmd: row.cmd,
                residual_arcsec: std::array::from_fn(|ax| rad_to_arcsec(r.u[ax] / sw[ax])),
                studentized: std::array::from_fn(|ax| st.t(ax, r.u[ax], r.h[ax] as f64, out[ax])),
                weight: std::array::from_fn(|ax| {
                    pr.loss.rho_weight(r.u[ax], tuning * pr.scale[ax]).1
                }),
                outlier: out,
            }
        })
        .collect()
}

/// Stage 3b (robust losses), the sandwich covariance of the free parameters:
/// K²·m/(m−k)·A⁻¹BA⁻¹ with A = Σψ′(u)·J̃J̃ᵀ, B = Σψ(u)²·J̃J̃ᵀ over the
/// normalised residuals u and rows J̃ = √w·J, and Huber's small-sample factor
/// K = 1 + (k/m)·var(ψ′)/mean(ψ′)². `None` when A is not positive definite.
fn sandwich(inp: &Inputs<'_, '_>, sums: &PassSums) -> Option<DMatrix<f64>> {
    type M5 = SMatrix<f64, 5, 5>;
    let (a, b, s1, s2) = (sums.a, sums.b, sums.s1, sums.s2);
    let k = inp.free.len();
    let pick = |m: &M5| DMatrix::from_fn(k, k, |i, j| m[(inp.free[i], inp.free[j])]);
    let ainv = pick(&a).cholesky()?.inverse();
    let m = inp.n_residuals as f64;
    let mean = s1 / m;
    if mean.is_nan() || mean <= 0.0 {
        return None;
    }
    let var = (s2 / m - mean * mean).max(0.0);
    let kf = 1.0 + (k as f64 / m) * var / (mean * mean);
    let cov = &ainv * pick(&b) * &ainv * (kf * kf * m / (m - k as f64).max(1.0));
    cov.iter().all(|v| v.is_finite()).then_some(cov)
}

/// Stage 7b, χ² per axis against known noise, over the residuals used, with
/// a warning naming each axis whose noise is not the stated one.
fn axis_chi2(
    inp: &Inputs<'_, '_>,
    stats: &RowStats,
    flags: &[u8],
    robust: bool,
) -> (Vec<AxisChi2>, Vec<String>) {
    let [ss, n, tr] = stats.kept_sums(flags, |f, ax| !(robust && f & (1 << ax) != 0));
    let source = match inp.noise {
        NoiseSource::Instrument => "the instrument's stated noise",
        _ => "the log's sigmas",
    };
    let (mut tests, mut warnings) = (Vec::new(), Vec::new());
    for (ax, axis) in Axis::ALL.iter().enumerate() {
        let dof = (n[ax] - tr[ax]).max(1.0);
        let p = ChiSquared::new(dof)
            .map(|c| 1.0 - c.cdf(ss[ax]))
            .unwrap_or(f64::NAN);
        let ratio = (ss[ax] / dof).sqrt();
        let consistent = (0.001..=0.999).contains(&p);
        if !consistent {
            warnings.push(format!(
                "the {axis} residuals are {ratio:.2} times {source} (chi-square {:.1} on {dof:.0} dof, p = {p:.2e}): {}",
                ss[ax],
                if ratio > 1.0 {
                    "either the noise is larger than stated or the model does not fit this axis (see the residual plot)"
                } else {
                    "the stated noise looks too large"
                }
            ));
        }
        tests.push(AxisChi2 {
            axis: *axis,
            chi2: finite(ss[ax]),
            dof,
            p_value: finite(p),
            noise_ratio: finite(ratio),
            consistent,
        });
    }
    (tests, warnings)
}

/// Stage 5, the covariance's scale: Σ ω u² over the residuals kept (a robust
/// loss drops the flagged ones; `flags` as from [`find_outliers`]).
fn weighted_ss(inp: &Inputs<'_, '_>, stats: &RowStats, flags: &[u8], robust: bool) -> f64 {
    let pr = inp.problem;
    let tuning = pr.loss.tuning();
    super::problem::fold_chunks(
        stats.len(),
        |range| {
            let mut acc = 0.0;
            for i in range {
                let (u, flag) = (stats.u[i], flags[i]);
                for ax in (0..3).filter(|&ax| !(robust && flag & (1 << ax) != 0)) {
                    let (_, omega) = pr.loss.rho_weight(u[ax], tuning * pr.scale[ax]);
                    acc += omega * u[ax] * u[ax];
                }
            }
            acc
        },
        0.0,
        |a, b| a + b,
    )
}

/// The sums of one group of repeats: its count, Σu and Σu² per axis.
#[derive(Clone, Copy, Default)]
struct Group {
    n: f64,
    s1: [f64; 3],
    s2: [f64; 3],
}

impl Group {
    fn add(&mut self, u: &[f64; 3]) {
        self.n += 1.0;
        for ax in 0..3 {
            self.s1[ax] += u[ax];
            self.s2[ax] += u[ax] * u[ax];
        }
    }
    fn merge(&mut self, o: &Group) {
        self.n += o.n;
        for ax in 0..3 {
            self.s1[ax] += o.s1[ax];
            self.s2[ax] += o.s2[ax];
        }
    }
    /// Adds the closed group's pure-error and lack-of-fit sums of squares.
    fn close(&self, pe: &mut [f64; 3], lof: &mut [f64; 3]) {
        if self.n > 0.0 {
            for ax in 0..3 {
                pe[ax] += self.s2[ax] - self.s1[ax] * self.s1[ax] / self.n;
                lof[ax] += self.s1[ax] * self.s1[ax] / self.n;
            }
        }
    }
}

/// One chunk of rows seen for [`repeat_sums`]: the rows before its first group
/// start (the end of a group begun earlier), the groups begun and closed in it,
/// and the group still open at its end.
#[derive(Clone, Copy, Default)]
struct GroupChunk {
    head: Group,
    starts: f64,
    pe: [f64; 3],
    lof: [f64; 3],
    tail: Group,
}

/// Sums over groups of repeats (consecutive rows at one commanded setpoint):
/// pure-error and lack-of-fit sums of squares per axis, and the number of
/// groups. A row starts a group when its setpoint is not the row before's, so
/// fixed chunks of rows are summed in parallel and joined in order.
fn repeat_sums(inp: &Inputs<'_, '_>, stats: &RowStats) -> ([f64; 3], [f64; 3], f64) {
    let rows = inp.rows;
    let chunks: Vec<GroupChunk> = (0..stats.len().div_ceil(super::problem::CHUNK))
        .into_par_iter()
        .map(|c| {
            let range =
                c * super::problem::CHUNK..((c + 1) * super::problem::CHUNK).min(stats.len());
            let mut g = GroupChunk::default();
            let mut prev = range.start.checked_sub(1).map(|i| rows.cmd(i).to_array());
            for i in range {
                let cmd = rows.cmd(i).to_array();
                if prev != Some(cmd) {
                    if g.starts > 0.0 {
                        g.tail.close(&mut g.pe, &mut g.lof);
                    }
                    g.tail = Group::default();
                    g.starts += 1.0;
                    prev = Some(cmd);
                }
                if g.starts > 0.0 {
                    g.tail.add(&stats.u[i]);
                } else {
                    g.head.add(&stats.u[i]);
                }
            }
            g
        })
        .collect();
    let (mut pe, mut lof, mut n_groups) = ([0.0f64; 3], [0.0f64; 3], 0.0);
    let mut open = Group::default();
    for g in &chunks {
        open.merge(&g.head);
        if g.starts > 0.0 {
            open.close(&mut pe, &mut lof);
            for ax in 0..3 {
                pe[ax] += g.pe[ax];
                lof[ax] += g.lof[ax];
            }
            open = g.tail;
            n_groups += g.starts;
        }
    }
    open.close(&mut pe, &mut lof);
    (pe, lof, n_groups)
}

/// Stage 6, lack of fit from repeats: an F test per axis, with a warning for
/// each axis the model does not fit.
fn lack_of_fit(inp: &Inputs<'_, '_>, stats: &RowStats) -> (Vec<LackOfFit>, Vec<String>) {
    let (ss_pe, ss_lof, n_groups) = repeat_sums(inp, stats);
    let dof_pe = inp.rows.len() as f64 - n_groups;
    let dof_lof = n_groups - inp.free.len() as f64 / 3.0;
    let (mut tests, mut warnings) = (Vec::new(), Vec::new());
    if !(dof_pe >= 10.0 && dof_lof >= 3.0) {
        return (tests, warnings);
    }
    for (ax, axis) in Axis::ALL.iter().enumerate() {
        if ss_pe[ax] <= 0.0 {
            continue;
        }
        let f = (ss_lof[ax] / dof_lof) / (ss_pe[ax] / dof_pe);
        let p = FisherSnedecor::new(dof_lof, dof_pe)
            .map(|d| 1.0 - d.cdf(f))
            .unwrap_or(f64::NAN);
        if p < 1e-3 {
            warnings.push(format!(
                "the model does not fit the {axis} axis: its residuals vary with the setpoint far more than the repeats scatter (F = {f:.1} on {dof_lof:.0} and {dof_pe:.0} dof, p = {p:.1e}); the joints may have setpoint-dependent errors (such as the capture's) that constant biases cannot describe"
            ));
        }
        tests.push(LackOfFit {
            axis: *axis,
            f: finite(f),
            dof_lack_of_fit: dof_lof,
            dof_pure_error: dof_pe,
            p_value: finite(p),
        });
    }
    (tests, warnings)
}

/// Stage 7, χ² of the residuals against the log's sigmas on `dof` degrees of
/// freedom, with a warning when inconsistent.
fn chi2_check(chi2: f64, dof: f64) -> (Chi2Check, Option<String>) {
    let p = ChiSquared::new(dof)
        .map(|c| 1.0 - c.cdf(chi2))
        .unwrap_or(f64::NAN);
    let consistent = (0.001..=0.999).contains(&p);
    let warning = (!consistent).then(|| format!(
        "chi-square {chi2:.1} on {dof} degrees of freedom (p = {p:.2e}): the residuals are {} than the log's sigmas say{}",
        if chi2 > dof { "larger" } else { "smaller" },
        if chi2 > dof { "; either the sigmas are too small or the model does not fit" } else { "; the sigmas look too large" }
    ));
    let check = Chi2Check {
        chi2: finite(chi2),
        dof,
        p_value: finite(p),
        consistent,
    };
    (check, warning)
}

/// A 5×5 matrix in the order of [`Param::ALL`], `None` off the free parameters.
type Matrix5 = Vec<Vec<Option<f64>>>;

/// Stage 8, the parameter table: estimates ± 1σ, covariance (arcsec²) and
/// correlations from (JᵀWJ)⁻¹ scaled by `factor`.
fn parameter_table(
    inp: &Inputs<'_, '_>,
    ainv: Option<&DMatrix<f64>>,
    factor: f64,
) -> (Parameters, Matrix5, Matrix5) {
    let mut cov = vec![vec![None; 5]; 5];
    let mut corr = vec![vec![None; 5]; 5];
    let mut std = [None; 5];
    if let Some(ai) = ainv {
        for (i, &fi) in inp.free.iter().enumerate() {
            for (j, &fj) in inp.free.iter().enumerate() {
                let c = ai[(i, j)] * factor;
                cov[fi][fj] = finite(rad_to_arcsec(1.0).powi(2) * c);
                corr[fi][fj] = finite(c / (ai[(i, i)] * ai[(j, j)]).sqrt() / factor);
            }
            std[fi] = finite(rad_to_arcsec((ai[(i, i)] * factor).sqrt()));
        }
    }
    let est = inp.estimate.to_arcsec();
    let parameters = Parameters::from_fn(|p| ParamEstimate {
        value_arcsec: est[p.index()],
        std_arcsec: std[p.index()],
        fixed: inp.settings.fixed[p.index()].is_some(),
    });
    (parameters, cov, corr)
}

/// Stage 9, the warnings on conditioning, the model, the loss and the solver.
fn fit_warnings(inp: &Inputs<'_, '_>, ident: &Identifiability, n_outliers: usize) -> Vec<String> {
    let s = inp.settings;
    let mut warnings = Vec::new();
    let condition = ident.condition_number.unwrap_or(f64::INFINITY);
    if ident.undetermined.is_empty() && condition > s.condition_warning {
        warnings.push(format!(
            "the parameters are ill-conditioned in this log: condition number {condition:.3e} of the column-scaled Jacobian (warning above {:.0e}); their uncertainties are large and strongly correlated",
            s.condition_warning
        ));
    }
    if s.model == ModelKind::Closed {
        let est = inp.estimate.to_arcsec();
        let dmax = est[0].abs().max(est[1].abs());
        if dmax > 300.0 {
            warnings.push(format!(
                "the closed form is first order in delta: at |delta| = {dmax:.0}\" it departs from the exact chain by far more than 0.08\" (docs/MODEL.md §4); its estimates are biased: fit with --model exact"
            ));
        }
    }
    if inp.problem.loss == Loss::Squared && n_outliers > 0 {
        warnings.push(format!(
            "{n_outliers} residuals are outliers under the squared loss, which they pull on: consider --loss huber or --loss cauchy"
        ));
    }
    if inp.termination == Termination::MaxIterations {
        warnings.push(format!(
            "the solver stopped at its iteration limit ({}) before converging",
            s.max_iterations
        ));
    }
    warnings
}

/// The covariance of the free parameters and how it was formed: the robust
/// sandwich under a robust loss, else (JᵀWJ)⁻¹, scaled by the residual
/// variance `wss/(m − k)` when the noise is unknown.
fn covariance(
    inp: &Inputs<'_, '_>,
    ainv: Option<&DMatrix<f64>>,
    sandwich_sums: Option<&PassSums>,
    wss: f64,
) -> (Option<DMatrix<f64>>, CovarianceMethod) {
    let (m, k) = (inp.n_residuals as f64, inp.free.len() as f64);
    if inp.problem.loss != Loss::Squared
        && let Some(c) = ainv.and(sandwich_sums).and_then(|ss| sandwich(inp, ss))
    {
        return (Some(c), CovarianceMethod::Sandwich);
    }
    if inp.noise.is_absolute() {
        (ainv.cloned(), CovarianceMethod::InverseNormal)
    } else {
        let factor = wss / (m - k).max(1.0);
        (
            ainv.map(|a| a * factor),
            CovarianceMethod::ScaledInverseNormal,
        )
    }
}

/// The robust scale as reported: σ units with known noise, else arcsec (u·σ_axis).
fn reported_robust_scale(inp: &Inputs<'_, '_>, scale: [f64; 3]) -> [f64; 3] {
    if inp.noise.is_absolute() {
        scale
    } else {
        std::array::from_fn(|ax| rad_to_arcsec(scale[ax] / inp.problem.axis_weight[ax].sqrt()))
    }
}

/// Builds the report of a finished fit, stage by stage.
pub(super) fn build(inp: Inputs<'_, '_>) -> Result<CalibrationReport, CalibrationError> {
    Ok(build_checked(inp)?.0)
}

/// [`build`], and how far the estimate is from the optimum of the normal
/// equations formed at it in the report's residual pass: the largest component
/// of the Gauss–Newton step from it, in standard errors (None when the fit is
/// undetermined). A fit that ended with an unevaluated final step is confirmed
/// by it.
pub(super) fn build_checked(
    inp: Inputs<'_, '_>,
) -> Result<(CalibrationReport, Option<f64>), CalibrationError> {
    let k = inp.free.len() as f64;
    let ident = identifiability(&inp);
    let determined = ident.undetermined.is_empty();
    let ainv = inverse_normal(&inp.normal.jtwj, determined);
    let ainv5 = ainv.as_ref().map(|ai| spread5(ai, inp.free));
    let (stats, sandwich_sums, pass_sums) = residual_pass(&inp, ainv5.as_ref())?;
    let remaining = ainv.as_ref().map(|ai| remaining_step(&inp, ai, &pass_sums));
    let (rms, robust_scale) = residual_scales(&inp, &stats, pass_sums.rss);
    let m = inp.n_residuals as f64;
    let pass = ainv.is_some().then_some(&pass_sums);
    let (outliers, flags, studentizer, wss) = outliers_and_wss(&inp, &stats, &robust_scale, pass);
    let robust = inp.problem.loss != Loss::Squared;
    let used = m - if robust { outliers.len() as f64 } else { 0.0 };
    let (cov, method) = covariance(&inp, ainv.as_ref(), sandwich_sums.as_ref(), wss);
    let (lack_of_fit, mut warnings) = lack_of_fit(&inp, &stats);
    let chi2 = inp.has_sigma.then(|| {
        let (check, warning) = chi2_check(wss, (used - k).max(1.0));
        warnings.extend(warning);
        check
    });
    let chi2_per_axis = if inp.noise.is_absolute() {
        let (tests, w) = axis_chi2(&inp, &stats, &flags, robust);
        warnings.extend(w);
        tests
    } else {
        Vec::new()
    };
    let (parameters, covariance, correlation) = parameter_table(&inp, cov.as_ref(), 1.0);
    warnings.extend(fit_warnings(&inp, &ident, outliers.len()));
    let residuals = if inp.settings.keep_residuals {
        residual_rows(&inp, &stats, &flags, &studentizer)
    } else {
        Vec::new()
    };
    let robust_scale = reported_robust_scale(&inp, robust_scale);
    let absolute_std = inp.noise.is_absolute() && method != CovarianceMethod::Sandwich;
    let report = CalibrationReport {
        parameters,
        correlation,
        covariance_arcsec2: covariance,
        parameter_order: Param::ALL.to_vec(),
        residual_rms_arcsec: AxisValues::new(rms),
        residual_robust_scale: AxisValues::new(robust_scale),
        model: inp.settings.model,
        loss: inp.problem.loss,
        n_rows: inp.rows.len(),
        status: Status::of(determined, inp.termination),
        weighting: Weighting::with_noise(inp.noise, inp.problem.loss),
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
        instrument_noise_arcsec: (inp.noise == NoiseSource::Instrument)
            .then(|| {
                inp.settings
                    .instrument_noise
                    .map(|n| AxisValues::new(n.map(rad_to_arcsec)))
            })
            .flatten(),
        covariance_method: Some(method),
        chi2_per_axis,
        robust_comparison: None,
        terms: None,
        residuals,
        params: inp.estimate,
    };
    Ok((report, remaining))
}

/// Stage 4 and the weighted sum of squares the covariance is scaled by: from
/// the residual pass's sums (`pass`, where it formed them: a determined fit)
/// the studentizer's first scales and, under the squared loss, the sum itself.
fn outliers_and_wss(
    inp: &Inputs<'_, '_>,
    stats: &RowStats,
    robust_scale: &[f64; 3],
    pass: Option<&PassSums>,
) -> (Vec<Outlier>, Vec<u8>, Studentizer, f64) {
    let n = inp.rows.len() as f64;
    let every_row = pass.map(|p| [p.uu, [n; 3], p.hh]);
    let (outliers, flags, studentizer) = find_outliers(inp, stats, robust_scale, every_row);
    let robust = inp.problem.loss != Loss::Squared;
    // Under the squared loss every residual counts with weight 1: the pass's own sum.
    let wss = match (robust, pass) {
        (false, Some(p)) => 2.0 * p.half_wss,
        _ => weighted_ss(inp, stats, &flags, robust),
    };
    (outliers, flags, studentizer, wss)
}

/// The largest component, in standard errors (the residual variance's), of the
/// Gauss–Newton step (JᵀWJ)⁻¹·g from the estimate, `ainv` the inverse and `g`
/// the gradient of the residual pass, over the free parameters.
fn remaining_step(inp: &Inputs<'_, '_>, ainv: &DMatrix<f64>, sums: &PassSums) -> f64 {
    let g = DVector::from_iterator(inp.free.len(), inp.free.iter().map(|&i| sums.g[i]));
    let dof = (inp.n_residuals as f64 - inp.free.len() as f64).max(1.0);
    super::covariance::step_in_sigmas(ainv, &g, 2.0 * sums.half_wss / dof)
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
fn or_nan(x: Option<f64>) -> f64 {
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
