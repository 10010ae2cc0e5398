//! A pointing log's calibration as files: `calibration.json` of `"kind": "pointing"`
//! ([`PointingCalibrationFile`], written and read back), the residuals CSV, and which
//! problem files describe a rig by its chain alone ([`is_chain_problem`]).

use super::IoError;
use crate::calibrate::PointingCalibration;
use crate::chain::tpoint::{is_german_equatorial, TpointTerm};
use crate::chain::{Chain, PointingRow};
use crate::model::rad_to_arcsec;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `kind` of a pointing calibration file.
pub const POINTING_KIND: &str = "pointing";

/// One fitted term as the file writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimateJson {
    /// The chain term.
    pub name: String,
    /// Its TPOINT name on a German equatorial mount (coefficient = `tpoint_sign` · value).
    pub tpoint: Option<String>,
    /// ±1: the TPOINT coefficient over the chain value.
    pub tpoint_sign: Option<f64>,
    /// The estimate (arcsec; a scale's in ppm is arcsec/206264.8 × 1e6: see `unit`).
    pub value: f64,
    /// Its standard error, same unit.
    pub sigma: f64,
    /// `arcsec`, or `ppm` for a scale term.
    pub unit: String,
}

/// A score test of a term not fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScoreJson {
    /// The chain term.
    pub name: String,
    /// χ²(1) statistic; null where the term is aliased with the fitted ones on this log.
    pub statistic: Option<f64>,
    /// Its p-value.
    pub p_value: Option<f64>,
}

/// `calibration.json` of a pointing log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointingCalibrationFile {
    /// Always [`POINTING_KIND`].
    pub kind: String,
    /// The problem file's `[rig] name`.
    pub rig: String,
    /// The log fitted.
    pub log: String,
    /// Its rows.
    pub rows: usize,
    /// How the terms were chosen: `listed` (the problem file's or `--terms`) or `auto`.
    pub terms_chosen: String,
    /// What the figures assume.
    pub assumptions: String,
    /// The fitted terms.
    pub estimates: Vec<EstimateJson>,
    /// Their correlation matrix, in the order of `estimates`.
    pub correlation: Vec<Vec<f64>>,
    /// RMS of ΔX = Δlongitude·cos latitude.
    pub rms_sky_longitude_arcsec: f64,
    /// RMS of Δlatitude.
    pub rms_latitude_arcsec: f64,
    /// √(Σ(ΔX² + Δlat²)/rows).
    pub sky_rms_arcsec: f64,
    /// The components' noise the fit was weighted by (their residual standard deviations).
    pub noise_sky_longitude_arcsec: f64,
    /// See `noise_sky_longitude_arcsec`.
    pub noise_latitude_arcsec: f64,
    /// |t| above which a studentized residual is flagged.
    pub outlier_bound: f64,
    /// The log lines of the flagged rows (kept in the fit).
    pub outlier_lines: Vec<usize>,
    /// Score tests of the other terms.
    pub score_tests: Vec<ScoreJson>,
    /// Solver iterations.
    pub iterations: u64,
    /// Why the solver stopped.
    pub termination: String,
    /// The command that made the file.
    pub command: String,
}

/// What the pointing file's figures assume.
const ASSUMPTIONS: &str = "sigma: the covariance (J'WJ)^-1 scaled by the residual variance, \
each sky component weighted by its own residual variance (noise not stated; independent rows, \
no systematic error beyond the fitted terms); outliers: studentized residuals beyond the 1 % \
family-wise Bonferroni bound (Student's t), flagged and kept in the fit";

impl PointingCalibrationFile {
    /// The file of `fit` of `chain` on `log`'s `rows` (for the outlier lines).
    pub fn new(
        chain: &Chain,
        fit: &PointingCalibration,
        rows: &[PointingRow],
        (rig, log, command, auto): (&str, &str, &str, bool),
    ) -> Self {
        let gem = is_german_equatorial(chain);
        let estimates = fit
            .estimates
            .iter()
            .map(|e| {
                let alias = TpointTerm::ALL
                    .iter()
                    .find(|t| gem && chain.index_of(t.chain_term().0) == Some(e.index));
                let scale = chain.terms()[e.index].is_scale();
                let f = |x: f64| if scale { x * 1e6 } else { rad_to_arcsec(x) };
                EstimateJson {
                    name: e.name.clone(),
                    tpoint: alias.map(|t| t.to_string()),
                    tpoint_sign: alias.map(|t| t.chain_term().1),
                    value: f(e.value),
                    sigma: f(e.sigma),
                    unit: if scale { "ppm" } else { "arcsec" }.into(),
                }
            })
            .collect();
        let k = fit.correlation.nrows();
        Self {
            kind: POINTING_KIND.into(),
            rig: rig.into(),
            log: log.into(),
            rows: rows.len(),
            terms_chosen: if auto { "auto" } else { "listed" }.into(),
            assumptions: ASSUMPTIONS.into(),
            estimates,
            correlation: (0..k)
                .map(|i| (0..k).map(|j| fit.correlation[(i, j)]).collect())
                .collect(),
            rms_sky_longitude_arcsec: rad_to_arcsec(fit.rms[0]),
            rms_latitude_arcsec: rad_to_arcsec(fit.rms[1]),
            sky_rms_arcsec: rad_to_arcsec(fit.sky_rms),
            noise_sky_longitude_arcsec: rad_to_arcsec(fit.noise[0]),
            noise_latitude_arcsec: rad_to_arcsec(fit.noise[1]),
            outlier_bound: fit.outlier_bound,
            outlier_lines: fit.outliers.iter().map(|&i| rows[i].line).collect(),
            score_tests: fit
                .score_tests
                .iter()
                .map(|t| ScoreJson {
                    name: t.name.clone(),
                    statistic: t.statistic,
                    p_value: t.p_value,
                })
                .collect(),
            iterations: fit.iterations,
            termination: format!("{:?}", fit.termination),
            command: command.into(),
        }
    }

    /// The JSON text (pretty, with a final newline).
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Reads a pointing calibration file back: an error at the line and column where
    /// it is not one.
    ///
    /// ```
    /// use dockcal::io::pointing::PointingCalibrationFile;
    /// let e = PointingCalibrationFile::parse(std::path::Path::new("c.json"), "{\"kind\": 3}").unwrap_err();
    /// assert!(e.to_string().starts_with("c.json:1:"), "{e}");
    /// ```
    pub fn parse(path: &Path, text: &str) -> Result<Self, IoError> {
        let f: Self = serde_json::from_str(text).map_err(|e| IoError::Syntax {
            path: path.to_path_buf(),
            line: e.line(),
            column: e.column(),
            message: format!("not a pointing calibration file: {e}"),
        })?;
        if f.kind != POINTING_KIND {
            return Err(IoError::Syntax {
                path: path.to_path_buf(),
                line: 1,
                column: 1,
                message: format!("kind = {:?}: expected {POINTING_KIND:?}", f.kind),
            });
        }
        Ok(f)
    }
}

/// Whether problem text describes a rig by its chain alone (a [`super::chain::ChainProblem`]):
/// `[[rig.joints]]` without the paper's `[rig] nonorthogonality_tolerance_arcsec`. Text
/// that is not TOML is not (the paper's reader then reports where it fails).
///
/// ```
/// assert!(dockcal::io::pointing::is_chain_problem("[rig]\nname = \"m\"\n[[rig.joints]]\nname = \"a\"\n"));
/// assert!(!dockcal::io::pointing::is_chain_problem("[rig]\nnonorthogonality_tolerance_arcsec = 60\n[[rig.joints]]\n"));
/// ```
pub fn is_chain_problem(text: &str) -> bool {
    let Ok(doc) = text.parse::<toml_edit::DocumentMut>() else {
        return false;
    };
    let rig = doc.get("rig");
    rig.and_then(|r| r.get("joints")).is_some()
        && rig
            .and_then(|r| r.get("nonorthogonality_tolerance_arcsec"))
            .is_none()
}

/// The residuals CSV of a pointing fit: the row's line, commanded joints (deg), the sky
/// residuals (arcsec), their studentized values and whether the row is flagged.
pub fn pointing_residuals_csv(
    chain: &Chain,
    rows: &[PointingRow],
    fit: &PointingCalibration,
) -> String {
    let mut s = String::from("line");
    for j in chain.joints() {
        s.push_str(&format!(",{}_cmd_deg", j.name()));
    }
    s.push_str(",d_sky_longitude_arcsec,d_latitude_arcsec,t_sky_longitude,t_latitude,outlier\n");
    for (i, r) in rows.iter().enumerate() {
        s.push_str(&r.line.to_string());
        for q in &r.commanded {
            s.push_str(&format!(",{:.10}", q.to_degrees()));
        }
        let (d, t) = (fit.residuals[i], fit.studentized[i]);
        s.push_str(&format!(
            ",{:.6},{:.6},{:.4},{:.4},{}\n",
            rad_to_arcsec(d[0]),
            rad_to_arcsec(d[1]),
            t[0],
            t[1],
            u8::from(fit.outliers.contains(&i))
        ));
    }
    s
}
