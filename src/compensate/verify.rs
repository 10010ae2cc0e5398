//! Verification of a compensation table with the exact nonlinear model, on
//! a grid denser than the nodes, with a confidence bound over the
//! calibration's uncertainty, and against measured logs.

use super::confidence::confidence95;
pub use super::confidence::{bound_rank, Confidence95, MC_ERROR_TARGET};
use super::{attitude_error, refine, refine_1d, CompensationTable, ErrorModel};
use crate::grid::Grid2;
use crate::model::{rad_to_arcsec, Joint, JointAngles, ModelKind, RigParams};
use crate::rig::JointBox;
use crate::rig::Measurement;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of a verification.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifySettings {
    /// Verification points per node interval (≥ 4).
    pub density: usize,
    /// Parameter samples for the confidence bound.
    pub confidence_samples: usize,
    /// Seed of the parameter samples.
    pub seed: u64,
    /// The calibrated joints' scale errors k (plain ratios), as in
    /// [`super::CompensationSettings::joint_scale`]; drawn in the confidence draws
    /// only by [`verify_terms`] with their covariance, else held at their estimate.
    pub joint_scale: [f64; 3],
    /// The instrument's mounting [mount_x, mount_y] (rad) when it is a rig error, as in
    /// [`super::CompensationSettings::mount`]; drawn like the scale terms.
    pub mount: [f64; 2],
}

impl VerifySettings {
    /// The rig a verification checks: the paper's five `params` under the exact model,
    /// with these settings' joint scale errors and mount.
    ///
    /// ```
    /// use dockcal::compensate::VerifySettings;
    /// let s = VerifySettings { mount: [1e-4, 0.0], ..Default::default() };
    /// assert_eq!(s.error_model(&dockcal::RigParams::ideal()).mount, [1e-4, 0.0]);
    /// ```
    pub fn error_model(&self, params: &RigParams) -> ErrorModel {
        ErrorModel::new(*params, ModelKind::Exact)
            .with_joint_scale(self.joint_scale)
            .with_mount(self.mount)
    }
}

impl Default for VerifySettings {
    fn default() -> Self {
        Self {
            density: 4,
            confidence_samples: 11_999,
            seed: 1,
            joint_scale: [0.0; 3],
            mount: [0.0; 2],
        }
    }
}

/// The covariance of a calibration's fitted terms (code units: rad for angles, plain
/// ratios for scale terms), in the order of `terms`: what the confidence draws of
/// [`verify_terms`] sample from. Rows of fixed terms are zero.
#[derive(Debug, Clone, PartialEq)]
pub struct TermCovariance {
    /// The terms, in the order of the rows and columns.
    pub terms: Vec<crate::terms::Term>,
    /// The covariance (code units²).
    pub cov: Vec<Vec<f64>>,
    /// Degrees of freedom of the covariance's scale when it was estimated from the
    /// residuals (the calibration's `std_dof`): the confidence draws are then from the
    /// multivariate t with these degrees of freedom, not the normal. `None`: the
    /// covariance is known (absolute weights), normal draws.
    pub dof: Option<f64>,
}

impl TermCovariance {
    /// The paper's five from a 5 × 5 covariance (rad², order of [`crate::model::Param::ALL`]).
    ///
    /// ```
    /// use dockcal::compensate::verify::TermCovariance;
    /// let mut c = [[0.0; 5]; 5];
    /// c[2][2] = 1e-10;
    /// let t = TermCovariance::paper(&c);
    /// assert_eq!(t.terms[2], dockcal::terms::Term::BiasPsi);
    /// assert_eq!(t.cov[2][2], 1e-10);
    /// ```
    pub fn paper(cov: &[[f64; 5]; 5]) -> Self {
        Self {
            terms: crate::terms::Term::ALL[..5].to_vec(),
            cov: cov.iter().map(|r| r.to_vec()).collect(),
            dof: None,
        }
    }

    /// The same covariance with its scale's degrees of freedom (`None`: known).
    ///
    /// ```
    /// use dockcal::compensate::verify::TermCovariance;
    /// let t = TermCovariance::paper(&[[0.0; 5]; 5]).with_dof(Some(22.0));
    /// assert_eq!(t.dof, Some(22.0));
    /// ```
    pub fn with_dof(mut self, dof: Option<f64>) -> Self {
        self.dof = dof;
        self
    }
}

/// Worst |error|, RMS and mean |error| per axis (arcsec).
///
/// The fields are in alphabetical order, the order of the keys in the files written so far.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisStats {
    /// Mean |error| per axis (arcsec).
    #[serde(with = "crate::names::axes")]
    pub mean_abs_arcsec: [f64; 3],
    /// RMS of Δγ, Δα, Δβ (arcsec).
    #[serde(with = "crate::names::axes")]
    pub rms_arcsec: [f64; 3],
    /// Worst |Δγ|, |Δα|, |Δβ| (arcsec).
    #[serde(with = "crate::names::axes")]
    pub worst_arcsec: [f64; 3],
}

impl AxisStats {
    fn of(e: &[[f64; 3]]) -> Self {
        let n = e.len().max(1) as f64;
        Self {
            worst_arcsec: std::array::from_fn(|a| {
                e.iter()
                    .fold(0.0f64, |m, x| m.max(rad_to_arcsec(x[a].abs())))
            }),
            rms_arcsec: std::array::from_fn(|a| {
                rad_to_arcsec((e.iter().map(|x| x[a] * x[a]).sum::<f64>() / n).sqrt())
            }),
            mean_abs_arcsec: std::array::from_fn(|a| {
                rad_to_arcsec(e.iter().map(|x| x[a].abs()).sum::<f64>() / n)
            }),
        }
    }
    /// The largest of the three worst cases (arcsec).
    pub fn max_worst(&self) -> f64 {
        self.worst_arcsec.iter().fold(0.0f64, |a, &b| a.max(b))
    }
}

/// Where the table makes an axis worse than no table (beyond [`super::NO_WORSE_ARCSEC`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Worse {
    /// Verification points where it is worse.
    pub points: usize,
    /// By how much at most over the whole envelope (arcsec): the largest worsening at the
    /// points or found between them ([`super::worst`]); 0 where it is within the promise
    /// everywhere found.
    pub max_arcsec: f64,
    /// Where that largest worsening is, desired (ψ, θ, φ) in degrees; absent where the
    /// axis is within the promise everywhere found.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_deg: Option<[f64; 3]>,
}

impl Worse {
    /// Whether the axis is worse than no table beyond the promise anywhere found.
    ///
    /// ```
    /// use dockcal::compensate::verify::Worse;
    /// assert!(!Worse::default().any());
    /// assert!(Worse { points: 0, max_arcsec: 0.0144, at_deg: Some([1.7, 0.0, 0.0]) }.any());
    /// ```
    pub fn any(&self) -> bool {
        self.points > 0 || self.max_arcsec > super::NO_WORSE_ARCSEC
    }
}

/// Per axis, the verification points worse than no table beyond the promise, and the
/// true worst worsening `worst` found over the envelope.
fn worse_of(
    before: &[[f64; 3]],
    after: &[[f64; 3]],
    worst: &[super::worst::WorstWorsening; 3],
) -> [Worse; 3] {
    let lim = crate::model::arcsec_to_rad(super::NO_WORSE_ARCSEC);
    std::array::from_fn(|a| {
        let mut w = Worse::default();
        for (b, e) in before.iter().zip(after) {
            let d = e[a].abs() - b[a].abs();
            if d > lim {
                w.points += 1;
                w.max_arcsec = w.max_arcsec.max(rad_to_arcsec(d));
            }
        }
        if worst[a].by > lim && rad_to_arcsec(worst[a].by) >= w.max_arcsec {
            let at = worst[a].at;
            w.max_arcsec = rad_to_arcsec(worst[a].by);
            w.at_deg = Some([at.psi, at.theta, at.phi].map(super::table::decimal_deg));
        }
        w
    })
}

/// A point where the joint range binds the command (fields in alphabetical order, as written so far).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Binding {
    /// The joint whose range binds.
    pub joint: Joint,
    /// Desired ψ (deg).
    pub psi_deg: f64,
    /// Desired θ (deg).
    pub theta_deg: f64,
    /// Desired φ (deg), for a table with a φ table (whose points are at its φ nodes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi_deg: Option<f64>,
}

/// The verification of a table.
#[derive(Debug, Clone, Serialize)]
pub struct Verification {
    /// Verification points (rad).
    #[serde(skip)]
    pub grid: Grid2,
    /// Points per axis.
    pub points: [usize; 2],
    /// The desired φ of each slice of points (deg): the φ table's nodes, a 3-D table's
    /// φ nodes refined as (ψ, θ) are, or the envelope's lowest φ for a table without one. The error vectors hold the
    /// slices one after the other, each over `grid` ([`Verification::slice`]).
    pub phi_deg: Vec<f64>,
    /// Without the table.
    pub before: AxisStats,
    /// With the table.
    pub after: AxisStats,
    /// Errors per point without the table (rad), x-major.
    #[serde(skip)]
    pub before_errors: Vec<[f64; 3]>,
    /// Errors per point with the table (rad), x-major.
    #[serde(skip)]
    pub after_errors: Vec<[f64; 3]>,
    /// Points where a command sits on the joint range's edge.
    pub binding: Vec<Binding>,
    /// Per axis, the worst |error| with the table that holds with 95 % confidence over
    /// the calibration's uncertainty (arcsec): the error expected on the real rig;
    /// `None` without a covariance.
    #[serde(default, with = "crate::names::axes::option")]
    pub confidence95_worst_arcsec: Option<[f64; 3]>,
    /// The same bound without the table (arcsec).
    #[serde(default, with = "crate::names::axes::option")]
    pub confidence95_before_arcsec: Option<[f64; 3]>,
    /// Both bounds with their Monte Carlo standard errors, the worst cases' standard
    /// deviations, the draws and their seed; `None` without a covariance.
    #[serde(skip)]
    pub confidence95: Option<Confidence95>,
    /// Per axis, where the table makes the error larger than without it beyond
    /// [`super::NO_WORSE_ARCSEC`]: at the points, and the worst found between them.
    #[serde(with = "crate::names::axes")]
    pub worse: [Worse; 3],
    /// Per axis, the worst |error| with the table at the points where the joint range
    /// binds (arcsec): the floor the range leaves; 0 where it binds nowhere.
    #[serde(with = "crate::names::axes")]
    pub binding_floor_arcsec: [f64; 3],
    /// Largest |offset| in the table (deg).
    pub max_offset_deg: f64,
    /// Largest neighbour difference in the table (deg).
    pub max_step_deg: f64,
}

impl Verification {
    /// The errors (before, after) of slice `k` (φ = `phi_deg[k]`), over `grid`.
    ///
    /// ```
    /// use dockcal::compensate::*;
    /// let pr = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
    /// let t = CompensationTable::zero(CompensationSettings { grid_spacing_deg: 5.0, ..Default::default() }.node_grid(&pr.rig.envelope));
    /// let rig = dockcal::RigParams::from_arcsec(0.0, 0.0, 10.0, 0.0, 0.0);
    /// let v = verify(&t, &rig, None, &pr.rig.envelope, &pr.rig.joint_range, &VerifySettings::default()).unwrap();
    /// assert_eq!(v.phi_deg, vec![0.0]);
    /// assert_eq!(v.slice(0).1.len(), v.grid.len());
    /// ```
    pub fn slice(&self, k: usize) -> (&[[f64; 3]], &[[f64; 3]]) {
        let n = self.grid.len();
        (
            &self.before_errors[k * n..(k + 1) * n],
            &self.after_errors[k * n..(k + 1) * n],
        )
    }
}

/// The errors of `rig` at the desired points `pts`, commanded through `table` (or at them).
fn errors_over(
    table: Option<&CompensationTable>,
    rig: &ErrorModel,
    pts: &[JointAngles],
) -> Vec<[f64; 3]> {
    pts.par_iter()
        .map(|d| {
            let c = table.map_or(*d, |t| t.command(d));
            attitude_error(rig, &c, d)
        })
        .collect()
}

/// Verifies `table` for the rig `params` over the envelope with the exact model.
///
/// `covariance` (rad², order of [`crate::model::PARAM_NAMES`]) gives the
/// confidence bound: the rig's parameters are drawn from N(params, covariance)
/// and the 95th percentile of the worst case over the draws is reported (see
/// [`verify_terms`]).
///
/// ```
/// use dockcal::compensate::{newton_baseline, verify, VerifySettings};
/// use dockcal::io::Problem;
/// use dockcal::model::{ModelKind, RigParams};
/// let pr = Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let nodes = dockcal::compensate::CompensationSettings::default().node_grid(&pr.rig.envelope);
/// let (t, _) = newton_baseline(&rig, ModelKind::Exact, &nodes, &pr.rig.joint_range, &pr.rig.envelope.phi).unwrap();
/// let v = verify(&t, &rig, None, &pr.rig.envelope, &pr.rig.joint_range, &VerifySettings::default()).unwrap();
/// assert!(v.after.max_worst() < v.before.max_worst() / 10.0);
/// ```
pub fn verify(
    table: &CompensationTable,
    params: &RigParams,
    covariance: Option<[[f64; 5]; 5]>,
    envelope: &JointBox,
    range: &JointBox,
    s: &VerifySettings,
) -> Result<Verification, super::CompensateError> {
    let cov = covariance.map(|c| TermCovariance::paper(&c));
    verify_terms(table, params, cov.as_ref(), envelope, range, s)
}

/// [`verify`] with the covariance of every fitted term: the confidence draws sample the
/// paper's five and the rig-error terms beyond them that the verified rig has (the
/// joints' scale errors; the instrument's mounting when [`VerifySettings::mount`] is
/// nonzero, a rig error) from it, jointly. Other terms' rows (target, and mount under
/// `reference = "rig"`) are measurement-chain terms and are not drawn. The draws and the
/// bound: [`Confidence95`] (the errors linearised in the drawn terms, at least
/// `confidence_samples` draws seeded from the calibration's content, grown until the
/// bound's Monte Carlo error is within [`MC_ERROR_TARGET`] of the worst case's σ).
///
/// ```
/// use dockcal::compensate::verify::{verify_terms, TermCovariance};
/// use dockcal::compensate::{CompensationSettings, CompensationTable, VerifySettings};
/// use dockcal::terms::Term;
/// let pr = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let t = CompensationTable::zero(CompensationSettings { grid_spacing_deg: 5.0, ..Default::default() }.node_grid(&pr.rig.envelope));
/// let rig = dockcal::RigParams::ideal();
/// let s = VerifySettings { confidence_samples: 50, ..Default::default() };
/// // An ideal rig whose only uncertainty is a 100 ppm σ on the θ scale: θ·k_θ of roll at 10°.
/// let mut cov = TermCovariance { terms: vec![Term::ScaleTheta], cov: vec![vec![1e-8]], dof: None };
/// let v = verify_terms(&t, &rig, Some(&cov), &pr.rig.envelope, &pr.rig.joint_range, &s).unwrap();
/// let roll = v.confidence95_before_arcsec.unwrap()[1];
/// assert!(roll > 1.0 && roll < 3.0 * 7.2, "{roll}");
/// cov.cov[0][0] = 0.0;
/// let v = verify_terms(&t, &rig, Some(&cov), &pr.rig.envelope, &pr.rig.joint_range, &s).unwrap();
/// assert_eq!(v.confidence95_before_arcsec.unwrap()[1], 0.0);
/// ```
pub fn verify_terms(
    table: &CompensationTable,
    params: &RigParams,
    covariance: Option<&TermCovariance>,
    envelope: &JointBox,
    range: &JointBox,
    s: &VerifySettings,
) -> Result<Verification, super::CompensateError> {
    let g = table.grid();
    let density = s.density.max(4);
    // A 3-D table's φ slices count as nodes of the (ψ, θ) grid for the size check.
    let nf = table.phi_nodes().map_or(1, |f| (f.len() - 1) * density + 1);
    super::check_verification_size(
        [g.xs().len(), (g.ys().len() - 1) * nf + 1],
        density,
        s.confidence_samples,
    )?;
    let grid = refine(table.grid(), density);
    let phi = match table.phi_nodes() {
        Some(f) => refine_1d(f, density),
        None => table.phi_slices(envelope.phi.lo),
    };
    let pts: Vec<JointAngles> = phi
        .iter()
        .flat_map(|&f| grid.nodes().map(move |(p, t)| JointAngles::new(p, t, f)))
        .collect();
    let rig = s.error_model(params);
    let before_errors = errors_over(None, &rig, &pts);
    let after_errors = errors_over(Some(table), &rig, &pts);
    let (at, binding): (Vec<usize>, Vec<Binding>) =
        bindings(table, &pts, envelope, range).into_iter().unzip();
    let binding_floor_arcsec = std::array::from_fn(|a| {
        at.iter().fold(0.0f64, |m, &k| {
            m.max(rad_to_arcsec(after_errors[k][a].abs()))
        })
    });
    let shape = [phi.len(), grid.xs().len(), grid.ys().len()];
    let conf = covariance.map(|cov| confidence95(table, params, cov, &pts, shape, s));
    let worst = super::worst::worst_over(table, &rig, &grid, &phi, &before_errors, &after_errors);
    Ok(Verification {
        points: [grid.xs().len(), grid.ys().len()],
        phi_deg: phi.iter().map(|&f| super::table::decimal_deg(f)).collect(),
        before: AxisStats::of(&before_errors),
        after: AxisStats::of(&after_errors),
        worse: worse_of(&before_errors, &after_errors, &worst),
        grid,
        before_errors,
        after_errors,
        binding,
        binding_floor_arcsec,
        confidence95_worst_arcsec: conf.map(|c| c.after_arcsec),
        confidence95_before_arcsec: conf.map(|c| c.before_arcsec),
        confidence95: conf,
        max_offset_deg: table.max_abs_offset().to_degrees(),
        max_step_deg: table.max_step().to_degrees(),
    })
}

/// The points where the table's command sits on the joint range's edge (within 0.001″).
fn bindings(
    table: &CompensationTable,
    pts: &[JointAngles],
    envelope: &JointBox,
    range: &JointBox,
) -> Vec<(usize, Binding)> {
    let eps = crate::model::arcsec_to_rad(1e-3);
    let on_edge = |x: f64, lo: f64, hi: f64| (x - lo).abs() < eps || (x - hi).abs() < eps;
    let mut binding = Vec::new();
    for (k, d) in pts.iter().enumerate() {
        let c = table.command(d);
        let o = table.offset_at(d.psi, d.theta);
        let sliced = table.phi_table().is_some() || table.is_3d();
        for joint in Joint::ALL.iter().copied() {
            let hit = match joint {
                Joint::Psi => on_edge(c.psi, range.psi.lo, range.psi.hi),
                Joint::Theta => on_edge(c.theta, range.theta.lo, range.theta.hi),
                // With a φ table the points are at its φ nodes, with a 3-D table at φ
                // slices: the command itself.
                Joint::Phi if sliced => on_edge(c.phi, range.phi.lo, range.phi.hi),
                // Without one φ spans the envelope: the offset binds when either end of
                // it meets the range.
                Joint::Phi => {
                    (envelope.phi.lo + o[2] - range.phi.lo).abs() < eps
                        || (envelope.phi.hi + o[2] - range.phi.hi).abs() < eps
                }
            };
            if hit {
                binding.push((
                    k,
                    Binding {
                        joint,
                        psi_deg: super::table::decimal_deg(d.psi),
                        theta_deg: super::table::decimal_deg(d.theta),
                        phi_deg: sliced.then(|| super::table::decimal_deg(d.phi)),
                    },
                ));
            }
        }
    }
    binding
}

/// Errors measured in a log taken with the table applied, beside what the
/// calibrated model predicts there with and without the table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeasuredCheck {
    /// Rows.
    pub n_rows: usize,
    /// Predicted without the table (the calibrated model at the desired setpoints).
    pub predicted_before: AxisStats,
    /// Predicted with the table.
    pub predicted_after: AxisStats,
    /// Measured with the table: measured attitude − ideal attitude at the desired setpoint.
    pub measured_after: AxisStats,
    /// RMS of measured − predicted with the table, per axis (arcsec).
    #[serde(default, with = "crate::names::axes")]
    pub rms_vs_predicted_after_arcsec: [f64; 3],
    /// RMS of measured − predicted without the table, per axis (arcsec).
    #[serde(default, with = "crate::names::axes")]
    pub rms_vs_predicted_before_arcsec: [f64; 3],
    /// Whether the measured errors match the uncompensated prediction better than the
    /// compensated one: the log looks as if no table was applied.
    #[serde(default)]
    pub table_seems_not_applied: bool,
}

/// Compares a measured log (commanded columns = desired setpoints, table applied) with
/// the predictions of the calibrated rig `rig` (its joint scale errors and mount applied).
///
/// ```
/// use dockcal::compensate::{verify::check_measured, CompensationTable, ErrorModel};
/// use dockcal::rig::Measurement;
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// use dockcal::terms::{measured_attitude, Term, TermValues};
/// let t = CompensationTable::zero(dockcal::grid::Grid2::new(vec![0.0, 0.2], vec![0.0, 0.2]).unwrap());
/// let ideal = ErrorModel::new(RigParams::ideal(), ModelKind::Exact);
/// let d = JointAngles::from_deg(5.0, 5.0, 0.0);
/// let m = Measurement { line: 0, cmd: d, att: ModelKind::Exact.attitude(&RigParams::ideal(), &d), sigma: None };
/// assert_eq!(check_measured(&t, &ideal, &[m]).measured_after.max_worst(), 0.0);
/// // Measured on a rig with a 100 ppm ψ scale error: the scaled prediction matches it.
/// let att = ModelKind::Exact.attitude(&RigParams::ideal(), &JointAngles::new(d.psi * (1.0 + 1e-4), d.theta, d.phi));
/// let m = Measurement { line: 0, cmd: d, att, sigma: None };
/// let c = check_measured(&t, &ideal.with_joint_scale([1e-4, 0.0, 0.0]), &[m]);
/// assert!(c.rms_vs_predicted_after_arcsec.iter().all(|x| *x < 1e-9));
/// assert!(c.measured_after.max_worst() > 1.0);
/// // Seen through the instrument's mounting (a rig error under `reference = "instrument"`).
/// let d = JointAngles::from_deg(5.0, 5.0, 3.0);
/// let mut v = TermValues::default();
/// v.set(Term::MountX, 1e-4);
/// let m = Measurement { line: 0, cmd: d, att: measured_attitude(&v, &d), sigma: None };
/// let c = check_measured(&t, &ideal.with_mount([1e-4, 0.0]), &[m]);
/// assert!(c.rms_vs_predicted_after_arcsec.iter().all(|x| *x < 1e-9));
/// ```
pub fn check_measured(
    table: &CompensationTable,
    rig: &ErrorModel,
    rows: &[Measurement],
) -> MeasuredCheck {
    let model = ModelKind::Exact;
    let pts: Vec<JointAngles> = rows.iter().map(|m| m.cmd).collect();
    let measured: Vec<[f64; 3]> = rows
        .iter()
        .map(|m| m.att.minus(&model.attitude(&RigParams::ideal(), &m.cmd)))
        .collect();
    let before = errors_over(None, rig, &pts);
    let after = errors_over(Some(table), rig, &pts);
    let rms = |p: &[[f64; 3]]| -> [f64; 3] {
        let n = p.len().max(1) as f64;
        std::array::from_fn(|a| {
            rad_to_arcsec(
                (p.iter()
                    .zip(&measured)
                    .map(|(x, m)| (m[a] - x[a]).powi(2))
                    .sum::<f64>()
                    / n)
                    .sqrt(),
            )
        })
    };
    let (ra, rb) = (rms(&after), rms(&before));
    let sum = |r: [f64; 3]| r.iter().map(|x| x * x).sum::<f64>();
    MeasuredCheck {
        n_rows: rows.len(),
        predicted_before: AxisStats::of(&before),
        predicted_after: AxisStats::of(&after),
        measured_after: AxisStats::of(&measured),
        rms_vs_predicted_after_arcsec: ra,
        rms_vs_predicted_before_arcsec: rb,
        table_seems_not_applied: !rows.is_empty() && sum(rb) < sum(ra),
    }
}
