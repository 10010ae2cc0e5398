//! The calibration report: estimates, covariance, identifiability,
//! residuals, outliers; printed for people and written as JSON for the
//! later stages.

use super::{CalibrationError, CalibrationSettings, LogProblem, Loss};
use crate::model::{rad_to_arcsec, ModelKind, RigParams, PARAM_NAMES};
use crate::rig::Measurement;
use nalgebra::{DMatrix, SMatrix, SVector, SymmetricEigen};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor, Normal, StudentsT};
use std::fmt;

/// One parameter's estimate, in arc-seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ParamEstimate {
    /// The estimate (arcsec).
    pub value_arcsec: f64,
    /// Its standard deviation (arcsec); `null` when fixed or undetermined.
    pub std_arcsec: Option<f64>,
    /// Whether it was held fixed.
    #[serde(default)]
    pub fixed: bool,
}

/// The five estimates, by name.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Parameters {
    /// δ₁.
    pub delta1: ParamEstimate,
    /// δ₂.
    pub delta2: ParamEstimate,
    /// Δψ.
    pub bias_psi: ParamEstimate,
    /// Δθ.
    pub bias_theta: ParamEstimate,
    /// Δφ.
    pub bias_phi: ParamEstimate,
}

impl Parameters {
    fn from_array(a: [ParamEstimate; 5]) -> Self {
        Self {
            delta1: a[0],
            delta2: a[1],
            bias_psi: a[2],
            bias_theta: a[3],
            bias_phi: a[4],
        }
    }
    /// The estimates in the order of [`PARAM_NAMES`].
    pub fn to_array(&self) -> [ParamEstimate; 5] {
        [
            self.delta1,
            self.delta2,
            self.bias_psi,
            self.bias_theta,
            self.bias_phi,
        ]
    }
}

/// A value per attitude axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisValues {
    /// Yaw γ.
    pub yaw: f64,
    /// Roll α.
    pub roll: f64,
    /// Pitch β.
    pub pitch: f64,
}

impl AxisValues {
    fn new(a: [f64; 3]) -> Self {
        Self {
            yaw: a[0],
            roll: a[1],
            pitch: a[2],
        }
    }
    /// `[yaw, roll, pitch]`.
    pub fn to_array(&self) -> [f64; 3] {
        [self.yaw, self.roll, self.pitch]
    }
}

/// A residual flagged by its studentized value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outlier {
    /// Line in the log.
    pub line: usize,
    /// `yaw`, `roll` or `pitch`.
    pub axis: String,
    /// Residual measured − model (arcsec).
    pub residual_arcsec: f64,
    /// Studentized residual.
    pub studentized: f64,
}

/// χ² consistency of the residuals with the log's sigmas.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Chi2Check {
    /// Σ (r/σ)² over the residuals used.
    pub chi2: f64,
    /// Degrees of freedom.
    pub dof: f64,
    /// P(χ²_dof ≥ chi2).
    pub p_value: f64,
    /// Whether 0.001 ≤ p ≤ 0.999.
    pub consistent: bool,
}

/// A lack-of-fit test on one axis: do the residuals vary with the setpoint more
/// than the scatter of repeated measurements at one setpoint allows?
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LackOfFit {
    /// `yaw`, `roll` or `pitch`.
    pub axis: String,
    /// F statistic: lack-of-fit mean square over pure-error mean square.
    pub f: f64,
    /// Degrees of freedom of the lack of fit (setpoints less the axis' share of parameters).
    pub dof_lack_of_fit: f64,
    /// Degrees of freedom of the pure error (rows less setpoints).
    pub dof_pure_error: f64,
    /// P(F ≥ f) if the model fitted.
    pub p_value: f64,
}

/// Identifiability of the parameters from the column-scaled Jacobian.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Identifiability {
    /// Condition number of the column-scaled Jacobian (free parameters).
    pub condition_number: f64,
    /// Singular values of the column-scaled Jacobian, largest first.
    pub singular_values: Vec<f64>,
    /// Plain statements of what the log cannot determine; empty when all is determined.
    pub undetermined: Vec<String>,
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
    /// The order of the matrices' rows and columns.
    pub parameter_order: Vec<String>,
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
    /// `converged`, `max_iterations` or `undetermined`.
    pub status: String,
    /// How the residuals were weighted.
    pub weighting: String,
    /// Levenberg–Marquardt iterations, over all stages.
    pub iterations: u64,
    /// Why the last stage stopped.
    pub termination: String,
    /// The final objective.
    pub final_cost: f64,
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
    /// The estimate (rad), for use in code.
    #[serde(skip)]
    pub params: RigParams,
}

impl CalibrationReport {
    /// Whether every free parameter is determined by the log.
    pub fn is_determined(&self) -> bool {
        self.identifiability.undetermined.is_empty()
    }

    /// Half-width (arcsec) of the two-sided 95 % interval of parameter `k`
    /// (order of [`PARAM_NAMES`]); `None` for fixed or undetermined parameters.
    pub fn half_width95_arcsec(&self, k: usize) -> Option<f64> {
        let t = self.std_dof.map_or(1.959964, t95);
        self.parameters.to_array()[k].std_arcsec.map(|s| t * s)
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
    /// ```
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        let mut r: CalibrationReport = serde_json::from_str(text)?;
        let v = r
            .parameters
            .to_array()
            .map(|p| crate::model::arcsec_to_rad(p.value_arcsec));
        r.params = RigParams::from_array(v);
        Ok(r)
    }

    /// The covariance (rad²) in the order of [`PARAM_NAMES`], zero for fixed parameters.
    pub fn covariance_rad2(&self) -> [[f64; 5]; 5] {
        let k = crate::model::arcsec_to_rad(1.0).powi(2);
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
    pub rows: &'a [Measurement],
    pub settings: &'a CalibrationSettings,
    pub problem: &'a LogProblem<'b>,
    pub estimate: RigParams,
    pub normal: &'a super::NormalEquations,
    pub free: &'a [usize],
    pub has_sigma: bool,
    pub iterations: u64,
    pub termination: String,
    pub n_residuals: usize,
}

const AXES: [&str; 3] = ["yaw", "roll", "pitch"];

/// Joins coefficients and names into "0.71·delta1 − 0.70·bias_phi".
fn combination(v: &[f64], names: &[&str]) -> String {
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

pub(super) fn build(inp: Inputs<'_, '_>) -> Result<CalibrationReport, CalibrationError> {
    let k = inp.free.len();
    let names: Vec<&str> = inp.free.iter().map(|&i| PARAM_NAMES[i]).collect();
    let a = &inp.normal.jtwj;

    // Identifiability: SVD of the column-scaled Jacobian, through JᵀWJ = VΣ²Vᵀ.
    let d: Vec<f64> = (0..k).map(|i| a[(i, i)].max(0.0).sqrt()).collect();
    let dmax = d.iter().fold(0.0f64, |x, &y| x.max(y));
    let mut undetermined = Vec::new();
    let live: Vec<usize> = (0..k)
        .filter(|&i| d[i] > 1e-12 * dmax && d[i] > 0.0)
        .collect();
    for i in 0..k {
        if !live.contains(&i) {
            undetermined.push(format!(
                "{} has no effect on any measured attitude in this log",
                names[i]
            ));
        }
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
    let smax = sv.first().copied().unwrap_or(0.0);
    let smin = sv.last().copied().unwrap_or(0.0);
    let condition_number = if live.len() < k || smin <= 0.0 {
        f64::INFINITY
    } else {
        smax / smin
    };
    let live_names: Vec<&str> = live.iter().map(|&i| names[i]).collect();
    for (pos, &i) in order.iter().enumerate() {
        if sv[pos] < inp.settings.rank_tolerance * smax {
            let v: Vec<f64> = eig.eigenvectors.column(i).iter().copied().collect();
            undetermined.push(format!(
                "the log cannot determine the combination {} (relative singular value {:.1e}): the data fit any value of it equally well",
                combination(&v, &live_names),
                sv[pos] / smax
            ));
        }
    }
    if !undetermined.is_empty() {
        let psi0 = inp.rows[0].cmd.psi;
        let tilt_free = inp.free.iter().any(|&i| i < 2);
        if tilt_free && inp.rows.iter().all(|m| (m.cmd.psi - psi0).abs() < 1e-9) {
            undetermined.push(format!(
                "every pose has psi = {:.4} deg: at a single psi the tilts delta1, delta2 act exactly like a combination of the joint biases (at psi = 0 they have no effect at all); add poses at other psi, or hold delta1 and delta2 with --fix",
                psi0.to_degrees()
            ));
        }
    }
    let determined = undetermined.is_empty();

    // Covariance of the free parameters.
    let ainv = if determined {
        a.clone()
            .cholesky()
            .map(|c| c.inverse())
            .or_else(|| a.clone().try_inverse())
    } else {
        None
    };

    // (JᵀWJ)⁻¹ spread over all five parameters, zero for the fixed ones.
    let ainv5: Option<SMatrix<f64, 5, 5>> = ainv.as_ref().map(|ai| {
        let mut m = SMatrix::<f64, 5, 5>::zeros();
        for i in 0..k {
            for j in 0..k {
                m[(inp.free[i], inp.free[j])] = ai[(i, j)];
            }
        }
        m
    });
    // Final pass: normalised residuals, leverage, robust weights.
    let tuning = inp.problem.loss.tuning();
    struct RowStat {
        u: [f64; 3],
        h: [f32; 3],
    }
    let stats: Vec<RowStat> = inp
        .rows
        .par_iter()
        .map(|m| {
            let (r, j) = inp.problem.residual(&inp.estimate, m);
            let sw = inp.problem.sqrt_w(m);
            let mut st = RowStat {
                u: [0.0; 3],
                h: [0.0; 3],
            };
            for ax in 0..3 {
                st.u[ax] = r[ax] * sw[ax];
                if let Some(ai) = &ainv5 {
                    let jr: SVector<f64, 5> = j.row(ax).transpose() * sw[ax];
                    let (_, omega) = inp
                        .problem
                        .loss
                        .rho_weight(st.u[ax], tuning * inp.problem.scale[ax]);
                    st.h[ax] = (omega * jr.dot(&(ai * jr))) as f32;
                }
            }
            st
        })
        .collect();
    let n = inp.rows.len() as f64;
    let sw_axes = |m: &Measurement| inp.problem.sqrt_w(m);
    // RMS in arcsec of the raw residuals: u / √w.
    let rms: [f64; 3] = std::array::from_fn(|ax| {
        let s: f64 = stats
            .iter()
            .zip(inp.rows)
            .map(|(s, m)| (s.u[ax] / sw_axes(m)[ax]).powi(2))
            .sum();
        rad_to_arcsec((s / n).sqrt())
    });
    let robust_scale: [f64; 3] = std::array::from_fn(|ax| {
        let mut v: Vec<f64> = stats.iter().map(|s| s.u[ax]).collect();
        super::mad_scale(&mut v)
    });
    let m = inp.n_residuals as f64;
    let threshold = inp.settings.outlier_threshold.unwrap_or_else(|| {
        let nrm = Normal::new(0.0, 1.0).expect("standard normal");
        nrm.inverse_cdf(1.0 - 0.01 / (2.0 * m)).max(3.0)
    });
    let mut outliers = Vec::new();
    for (s, row) in stats.iter().zip(inp.rows) {
        for ax in 0..3 {
            let scale = robust_scale[ax].max(1e-300);
            let t = s.u[ax] / (scale * (1.0 - s.h[ax] as f64).max(1e-6).sqrt());
            if t.abs() > threshold {
                outliers.push(Outlier {
                    line: row.line,
                    axis: AXES[ax].into(),
                    residual_arcsec: rad_to_arcsec(s.u[ax] / sw_axes(row)[ax]),
                    studentized: t,
                });
            }
        }
    }
    outliers.sort_by(|x, y| y.studentized.abs().total_cmp(&x.studentized.abs()));
    let robust = inp.problem.loss != Loss::Squared;
    let is_out = |row: &Measurement, ax: usize| {
        robust
            && outliers
                .iter()
                .any(|o| o.line == row.line && o.axis == AXES[ax])
    };

    // Scale factor of the covariance: 1 with sigmas (absolute), else the residual variance.
    let weighted_ss: f64 = stats
        .iter()
        .zip(inp.rows)
        .map(|(s, row)| {
            (0..3)
                .filter(|&ax| !is_out(row, ax))
                .map(|ax| {
                    let (_, omega) = inp
                        .problem
                        .loss
                        .rho_weight(s.u[ax], tuning * inp.problem.scale[ax]);
                    omega * s.u[ax] * s.u[ax]
                })
                .sum::<f64>()
        })
        .sum();
    let used = m - if robust { outliers.len() as f64 } else { 0.0 };
    let factor = if inp.has_sigma {
        1.0
    } else {
        weighted_ss / (used - k as f64).max(1.0)
    };
    let mut warnings = Vec::new();

    // Lack of fit from repeats: consecutive rows at the same commanded setpoint form a group.
    // Each group's sums fold into the pure-error and lack-of-fit sums as it closes.
    let (mut ss_pe, mut ss_lof) = ([0.0f64; 3], [0.0f64; 3]);
    let mut n_groups = 0.0;
    let mut cur: (f64, [f64; 3], [f64; 3]) = (0.0, [0.0; 3], [0.0; 3]);
    let close = |g: &(f64, [f64; 3], [f64; 3]), pe: &mut [f64; 3], lof: &mut [f64; 3]| {
        if g.0 > 0.0 {
            for ax in 0..3 {
                pe[ax] += g.2[ax] - g.1[ax] * g.1[ax] / g.0;
                lof[ax] += g.1[ax] * g.1[ax] / g.0;
            }
        }
    };
    let mut prev: Option<[f64; 3]> = None;
    for (st, row) in stats.iter().zip(inp.rows) {
        let c = row.cmd.to_array();
        if prev != Some(c) {
            close(&cur, &mut ss_pe, &mut ss_lof);
            cur = (0.0, [0.0; 3], [0.0; 3]);
            n_groups += 1.0;
            prev = Some(c);
        }
        cur.0 += 1.0;
        for ax in 0..3 {
            cur.1[ax] += st.u[ax];
            cur.2[ax] += st.u[ax] * st.u[ax];
        }
    }
    close(&cur, &mut ss_pe, &mut ss_lof);
    let dof_pe = n - n_groups;
    let dof_lof = n_groups - k as f64 / 3.0;
    let mut lack_of_fit = Vec::new();
    if dof_pe >= 10.0 && dof_lof >= 3.0 {
        for ax in 0..3 {
            if ss_pe[ax] <= 0.0 {
                continue;
            }
            let f = (ss_lof[ax] / dof_lof) / (ss_pe[ax] / dof_pe);
            let p = FisherSnedecor::new(dof_lof, dof_pe)
                .map(|d| 1.0 - d.cdf(f))
                .unwrap_or(f64::NAN);
            if p < 1e-3 {
                warnings.push(format!(
                    "the model does not fit the {} axis: its residuals vary with the setpoint far more than the repeats scatter (F = {f:.1} on {dof_lof:.0} and {dof_pe:.0} dof, p = {p:.1e}); the joints may have setpoint-dependent errors (such as the capture's) that constant biases cannot describe",
                    AXES[ax]
                ));
            }
            lack_of_fit.push(LackOfFit {
                axis: AXES[ax].into(),
                f,
                dof_lack_of_fit: dof_lof,
                dof_pure_error: dof_pe,
                p_value: p,
            });
        }
    }
    let chi2 = if inp.has_sigma {
        let dof_c = (used - k as f64).max(1.0);
        let p = ChiSquared::new(dof_c)
            .map(|c| 1.0 - c.cdf(weighted_ss))
            .unwrap_or(f64::NAN);
        let consistent = (0.001..=0.999).contains(&p);
        if !consistent {
            warnings.push(format!(
                "chi-square {weighted_ss:.1} on {dof_c} degrees of freedom (p = {p:.2e}): the residuals are {} than the log's sigmas say{}",
                if weighted_ss > dof_c { "larger" } else { "smaller" },
                if weighted_ss > dof_c { "; either the sigmas are too small or the model does not fit" } else { "; the sigmas look too large" }
            ));
        }
        Some(Chi2Check {
            chi2: weighted_ss,
            dof: dof_c,
            p_value: p,
            consistent,
        })
    } else {
        None
    };

    // Standard deviations and correlations in the full order.
    let mut cov = vec![vec![None; 5]; 5];
    let mut corr = vec![vec![None; 5]; 5];
    let mut std = [None; 5];
    if let Some(ai) = &ainv {
        for i in 0..k {
            for j in 0..k {
                let c = ai[(i, j)] * factor;
                cov[inp.free[i]][inp.free[j]] = Some(rad_to_arcsec(1.0).powi(2) * c);
                corr[inp.free[i]][inp.free[j]] =
                    Some(c / (ai[(i, i)] * ai[(j, j)]).sqrt() / factor);
            }
            std[inp.free[i]] = Some(rad_to_arcsec((ai[(i, i)] * factor).sqrt()));
        }
    }
    let est = inp.estimate.to_arcsec();
    let parameters = Parameters::from_array(std::array::from_fn(|i| ParamEstimate {
        value_arcsec: est[i],
        std_arcsec: std[i],
        fixed: inp.settings.fixed[i].is_some(),
    }));

    if determined && condition_number > inp.settings.condition_warning {
        warnings.push(format!(
            "the parameters are ill-conditioned in this log: condition number {condition_number:.3e} of the column-scaled Jacobian (warning above {:.0e}); their uncertainties are large and strongly correlated",
            inp.settings.condition_warning
        ));
    }
    if inp.settings.model == ModelKind::Closed {
        let dmax = est[0].abs().max(est[1].abs());
        if dmax > 300.0 {
            warnings.push(format!(
                "the closed form is first order in delta: at |delta| = {dmax:.0}\" it departs from the exact chain by far more than 0.07\" (MODEL.md); its estimates are biased: fit with --model exact"
            ));
        }
    }
    if !robust && !outliers.is_empty() {
        warnings.push(format!(
            "{} residuals are outliers under the squared loss, which they pull on: consider --loss huber or --loss cauchy",
            outliers.len()
        ));
    }
    if inp.termination.contains("Maximum number") {
        warnings.push(format!(
            "the solver stopped at its iteration limit ({}) before converging",
            inp.settings.max_iterations
        ));
    }
    let status = if !determined {
        "undetermined"
    } else if inp.termination.contains("Maximum number") {
        "max_iterations"
    } else {
        "converged"
    };
    let weighting = match (inp.has_sigma, robust) {
        (true, false) => "per-row sigmas from the log, absolute".to_string(),
        (true, true) => format!(
            "per-row sigmas from the log, absolute; {} loss on MAD-scaled residuals",
            inp.problem.loss
        ),
        (false, false) => "per-axis residual variance (covariance scaled by it)".to_string(),
        (false, true) => format!(
            "per-axis residual variance; {} loss on MAD-scaled residuals",
            inp.problem.loss
        ),
    };
    Ok(CalibrationReport {
        parameters,
        correlation: corr,
        covariance_arcsec2: cov,
        parameter_order: PARAM_NAMES.iter().map(|s| s.to_string()).collect(),
        residual_rms_arcsec: AxisValues::new(rms),
        residual_robust_scale: AxisValues::new(if inp.has_sigma {
            robust_scale
        } else {
            // in arcsec: u·σ_axis
            std::array::from_fn(|ax| {
                rad_to_arcsec(robust_scale[ax] / inp.problem.axis_weight[ax].sqrt())
            })
        }),
        model: inp.settings.model,
        loss: inp.problem.loss,
        n_rows: inp.rows.len(),
        status: status.into(),
        weighting,
        iterations: inp.iterations,
        termination: inp.termination,
        final_cost: inp.normal.cost,
        identifiability: Identifiability {
            condition_number,
            singular_values: sv,
            undetermined,
        },
        chi2,
        lack_of_fit,
        std_dof: (!inp.has_sigma).then(|| (n - k as f64 / 3.0).max(1.0)),
        outlier_threshold: threshold,
        outliers,
        warnings,
        source_log: None,
        params: inp.estimate,
    })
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

impl fmt::Display for CalibrationReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "calibration: {} rows, model {}, loss {}, weighting: {}",
            self.n_rows, self.model, self.loss, self.weighting
        )?;
        writeln!(
            f,
            "status: {} ({} iterations; {}; final cost {:.6e}; condition number {:.3e})",
            self.status,
            self.iterations,
            self.termination,
            self.final_cost,
            self.identifiability.condition_number
        )?;
        writeln!(f, "parameters (arcsec, ±1σ):")?;
        for (name, p) in PARAM_NAMES.iter().zip(self.parameters.to_array()) {
            let std = match (p.fixed, p.std_arcsec) {
                (true, _) => "fixed".to_string(),
                (false, Some(s)) => format!("± {s:.4}"),
                (false, None) => "undetermined".to_string(),
            };
            writeln!(f, "  {name:<11} {:>12.4}  {std}", p.value_arcsec)?;
        }
        writeln!(f, "correlations:")?;
        write!(f, "  {:<11}", "")?;
        for n in PARAM_NAMES {
            write!(f, " {:>10}", n)?;
        }
        writeln!(f)?;
        for (i, n) in PARAM_NAMES.iter().enumerate() {
            write!(f, "  {n:<11}")?;
            for j in 0..5 {
                match self.correlation[i][j] {
                    Some(c) => write!(f, " {c:>10.3}")?,
                    None => write!(f, " {:>10}", "-")?,
                }
            }
            writeln!(f)?;
        }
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
                c.chi2,
                c.dof,
                c.p_value,
                if c.consistent {
                    "consistent with the sigmas"
                } else {
                    "NOT consistent with the sigmas"
                }
            )?;
        }
        for l in &self.lack_of_fit {
            writeln!(
                f,
                "lack of fit, {}: F = {:.2} on {:.0} and {:.0} dof, p = {:.3}",
                l.axis, l.f, l.dof_lack_of_fit, l.dof_pure_error, l.p_value
            )?;
        }
        if self.outliers.is_empty() {
            writeln!(
                f,
                "outliers: none (|studentized residual| > {:.2})",
                self.outlier_threshold
            )?;
        } else {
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
                    o.line, o.axis, o.residual_arcsec, o.studentized
                )?;
            }
            if self.outliers.len() > 20 {
                writeln!(
                    f,
                    "  ... and {} more (all are in the JSON)",
                    self.outliers.len() - 20
                )?;
            }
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
