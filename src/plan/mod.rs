//! Optimal experimental design: the poses that calibrate the rig best, in the
//! fewest rig hours (`dockcal plan`, docs/MODEL.md §12).
//!
//! Each candidate pose `i` of a grid over the joint range carries the
//! information `Mᵢ = Jᵢᵀ Σ⁻¹ Jᵢ` of one measurement, where `Jᵢ` is the 3 × k
//! Jacobian of the attitude (yaw, roll, pitch) with respect to the terms
//! designed for (at the prior) and `Σ` the instrument's noise. A design puts
//! weights `w` on the candidates; its information is `M(w) = Σ wᵢ Mᵢ` and the
//! covariance of `N` poses so chosen is `M(w)⁻¹ / N`. The planner
//!
//! 1. solves the relaxed (weights) problem for a criterion: D (maximise
//!    `log det M`), A (minimise `tr M⁻¹`) or E (maximise `λ_min(M)`) — by the
//!    multiplicative algorithm with vertex-direction steps and the general
//!    equivalence theorem's certificate ([`relaxed`]), or, with the `sdp`
//!    feature, by Clarabel's PSD and exponential cones ([`sdp`]);
//! 2. rounds the weights to `N` poses (efficient rounding, then Fedorov
//!    exchange steps, [`exact`]) and reports the efficiency of the rounded
//!    design against the relaxed optimum;
//! 3. adds `K` space-filling check poses and orders all poses by nearest
//!    neighbour and 2-opt on the joint travel time ([`tour`]).
//!
//! ```
//! use dockcal::plan::{plan, Criterion, PaperTerms, PlanRequest, PlanSettings};
//! use dockcal::rig::{Interval, JointBox};
//! let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
//! let range = JointBox { psi: iv, theta: iv, phi: iv };
//! let terms = PaperTerms::at_zero();
//! let req = PlanRequest { poses: 8, ..PlanRequest::default() };
//! let s = PlanSettings { candidate_spacing_deg: 5.0, ..PlanSettings::default() };
//! let p = plan(&terms, &range, &req, &s).unwrap();
//! assert_eq!(p.rows().len(), 8);
//! assert!(p.efficiency > 0.9 && p.relaxed.efficiency_bound.unwrap() > 0.99);
//! ```

pub mod bounds;
pub mod exact;
pub mod library;
pub mod relaxed;
#[cfg(feature = "sdp")]
pub mod sdp;
pub mod separate;
pub mod tour;

pub use bounds::{candidate_count, finest_spacing_deg, MAX_CANDIDATES, MAX_POSES, MAX_REPEATS};
use bounds::{candidate_grid, check_counts, check_poses};
pub use library::LibraryTerms;
pub use separate::Inseparable;

use crate::model::{JointAngles, ModelKind, RigParams, PARAM_NAMES};
use crate::rig::JointBox;
use crate::settings::{check, Allowed, SettingError, Validate};
use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

crate::named_enum! {
    /// The design criterion.
    ///
    /// ```
    /// use dockcal::plan::Criterion;
    /// assert_eq!("a".parse::<Criterion>().unwrap(), Criterion::A);
    /// assert_eq!(Criterion::D.to_string(), "d");
    /// ```
    #[derive(Default)]
    pub enum Criterion ("criterion") {
        /// D-optimal: maximise log det M (the volume of the confidence ellipsoid).
        #[default]
        D = "d" | "D",
        /// A-optimal: minimise tr M⁻¹ (the sum of the variances).
        A = "a" | "A",
        /// E-optimal: maximise λ_min(M) (the worst direction); needs feature `sdp`.
        E = "e" | "E",
    }
}

crate::named_enum! {
    /// How the relaxed design is solved.
    #[derive(Default)]
    pub enum Method ("method") {
        /// The multiplicative algorithm for D and A (certified, in every build);
        /// Clarabel for E (feature `sdp`). With every term family the information
        /// matrix spans many orders of magnitude, where Clarabel's PSD solves end
        /// in `NumericalError`; `--method clarabel` asks for it anyway.
        #[default]
        Auto = "auto",
        /// The multiplicative algorithm with vertex-direction steps, certified by
        /// the general equivalence theorem (D and A only).
        Multiplicative = "multiplicative",
        /// Clarabel's PSD (and exponential) cones (feature `sdp`).
        Clarabel = "clarabel",
    }
}

/// The section of a problem file the planner's settings are read from.
const SECTION: &str = "plan";

/// Planner settings; problem files set them in `[plan]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanSettings {
    /// Candidate grid spacing over the joint range, every joint (deg); rounded so the grid spans the range exactly.
    pub candidate_spacing_deg: f64,
    /// Joint speed (deg/s); the joints move at once, so a move takes its largest joint travel over this.
    pub joint_speed_deg_per_s: f64,
    /// Settling time at each pose before measuring (s).
    pub settle_s: f64,
    /// Time of one measurement (one log row) (s).
    pub measure_s: f64,
    /// The relaxed design's tolerance ε: stop when max dᵢ ≤ m (1 + ε) (D; A alike).
    pub tolerance: f64,
    /// Iterations of the relaxed algorithm at most.
    pub max_iterations: usize,
    /// Exchange steps of the rounded design at most.
    pub exchange_steps: usize,
}

impl Default for PlanSettings {
    fn default() -> Self {
        Self {
            candidate_spacing_deg: 0.5,
            joint_speed_deg_per_s: 1.0,
            settle_s: 10.0,
            measure_s: 1.0,
            tolerance: 1e-4,
            max_iterations: 20_000,
            exchange_steps: 100,
        }
    }
}

impl Validate for PlanSettings {
    /// Checks the settings (section `plan`).
    ///
    /// ```
    /// use dockcal::settings::Validate;
    /// let s = dockcal::plan::PlanSettings { candidate_spacing_deg: 0.0, ..Default::default() };
    /// let e = s.validate().unwrap_err();
    /// assert_eq!(e.to_string(), "plan.candidate_spacing_deg = 0 must be within [0.01, 90]");
    /// ```
    fn validate(&self) -> Result<(), SettingError> {
        use crate::settings::check_because;
        use Allowed::{Closed, OpenClosed};
        let c = |key, value: f64, allowed| check(SECTION, key, value, allowed);
        c(
            "candidate_spacing_deg",
            self.candidate_spacing_deg,
            Closed(0.01, 90.0),
        )?;
        let v = self.joint_speed_deg_per_s;
        let why =
            "a rig's joints move at 0.001 deg/s at slowest; below, a plan's travel time is years";
        check_because(SECTION, "joint_speed_deg_per_s", v, Closed(1e-3, 1e4), why)?;
        c("settle_s", self.settle_s, Closed(0.0, 1e6))?;
        c("measure_s", self.measure_s, Closed(0.0, 1e6))?;
        c("tolerance", self.tolerance, OpenClosed(0.0, 1.0))?;
        let n = self.max_iterations;
        check(SECTION, "max_iterations", n, Closed(1.0, 1e7))?;
        check(
            SECTION,
            "exchange_steps",
            self.exchange_steps,
            Closed(0.0, 1e5),
        )
    }
}

/// What can go wrong planning.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A setting out of range (section `plan`).
    #[error(transparent)]
    Setting(#[from] SettingError),
    /// Fewer poses than terms: the information matrix would be singular.
    #[error("{poses} poses cannot determine {terms} terms: plan at least {terms} poses")]
    TooFewPoses {
        /// Poses asked for.
        poses: usize,
        /// Terms designed for.
        terms: usize,
    },
    /// Repeats of 0.
    #[error("repeats must be at least 1")]
    NoRepeats,
    /// The noise is not positive and finite.
    #[error("the instrument noise must be positive and finite on every axis")]
    Noise,
    /// The candidate grid would be too large ([`MAX_CANDIDATES`]).
    #[error("plan.candidate_spacing_deg: the joint range at this spacing has {0:.0} candidates, more than 200000 (each holds an information matrix the relaxed design sweeps every iteration; raise [plan] candidate_spacing_deg)")]
    TooManyCandidates(f64),
    /// More check poses asked for than the candidates left beside the design.
    #[error("--check-poses = {asked} must be at most {available}: the candidates the design leaves (lower it, or refine [plan] candidate_spacing_deg)")]
    TooManyCheckPoses {
        /// Check poses asked for.
        asked: usize,
        /// Candidates not in the design.
        available: usize,
    },
    /// The joint range's candidates cannot determine the terms.
    #[error("the joint range cannot determine the terms: a flat direction of the information mixes {0} (no design over this range separates them; widen the range or drop a family with --terms)")]
    Unidentifiable(String),
    /// A formulation needs the `sdp` feature.
    #[error("{0} needs Clarabel's PSD cone: build with `--features sdp` (a system OpenBLAS/LAPACK: Debian libopenblas-dev libgfortran-12-dev)")]
    NeedsSdp(&'static str),
    /// Clarabel did not solve the relaxed problem.
    #[error("Clarabel ended the relaxed {criterion} design with status {status}")]
    Solver {
        /// The criterion.
        criterion: Criterion,
        /// Clarabel's status.
        status: String,
    },
    /// Clarabel refused the problem's data.
    #[error("Clarabel refused the relaxed design: {0}")]
    SolverSetup(String),
    /// The relaxed algorithm did not reach its tolerance.
    #[error("the multiplicative algorithm reached {iterations} iterations with max d = {ratio:.6} m (tolerance 1 + {tolerance}); raise [plan] max_iterations or tolerance")]
    NotConverged {
        /// Iterations run.
        iterations: usize,
        /// max dᵢ / m at the end.
        ratio: f64,
        /// The tolerance ε.
        tolerance: f64,
    },
    /// The rounded design is singular.
    #[error("the {0}-pose design is singular even after exchange steps")]
    SingularDesign(usize),
}

/// The terms a plan is designed for: the 3 × k Jacobian of one pose's
/// attitude (yaw, roll, pitch; arcsec) with respect to the k terms (each in
/// its own unit, [`DesignTerms::units`]).
///
/// The paper's five are [`PaperTerms`]; a term library plugs in by implementing this.
pub trait DesignTerms: Sync {
    /// The terms' names, in column order.
    fn names(&self) -> Vec<String>;
    /// Each term's unit, as the keys name it (`arcsec`, `ppm`, …).
    fn units(&self) -> Vec<String>;
    /// ∂(yaw, roll, pitch) (arcsec) / ∂term (its unit) at `pose`: 3 rows, one column per term.
    fn jacobian(&self, pose: &JointAngles) -> DMatrix<f64>;
}

/// The paper's five terms δ₁, δ₂, Δψ, Δθ, Δφ (arcsec), linearised at a prior.
///
/// ```
/// use dockcal::plan::{DesignTerms, PaperTerms};
/// let j = PaperTerms::at_zero().jacobian(&dockcal::model::JointAngles::default());
/// assert_eq!((j.nrows(), j.ncols()), (3, 5));
/// assert!((j[(2, 4)] - 1.0).abs() < 1e-12); // a φ bias is a pure pitch change at the zero pose
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperTerms {
    /// Where to linearise (a prior calibration, else zero errors).
    pub prior: RigParams,
    /// The model whose Jacobian is used.
    pub model: ModelKind,
}

impl PaperTerms {
    /// The paper's terms linearised at zero errors with the exact model.
    pub fn at_zero() -> Self {
        Self {
            prior: RigParams::ideal(),
            model: ModelKind::Exact,
        }
    }
}

impl DesignTerms for PaperTerms {
    fn names(&self) -> Vec<String> {
        PARAM_NAMES.iter().map(|s| s.to_string()).collect()
    }
    fn units(&self) -> Vec<String> {
        vec!["arcsec".into(); 5]
    }
    fn jacobian(&self, pose: &JointAngles) -> DMatrix<f64> {
        // rad per rad is arcsec per arcsec.
        let (_, j) = self.model.attitude_jacobian(&self.prior, pose);
        DMatrix::from_fn(3, 5, |r, c| j.params[(r, c)])
    }
}

/// What to plan.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRequest {
    /// Design poses N.
    pub poses: usize,
    /// The criterion.
    pub criterion: Criterion,
    /// Space-filling check poses K added to the design.
    pub check_poses: usize,
    /// Measurements per pose R (consecutive rows).
    pub repeats: usize,
    /// The instrument's noise per axis, yaw, roll, pitch (arcsec).
    pub noise_arcsec: [f64; 3],
    /// How to solve the relaxed design.
    pub method: Method,
}

impl Default for PlanRequest {
    fn default() -> Self {
        Self {
            poses: 24,
            criterion: Criterion::D,
            check_poses: 0,
            repeats: 1,
            noise_arcsec: [1.0; 3],
            method: Method::Auto,
        }
    }
}

/// The relaxed (weights) design's summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelaxedSummary {
    /// Which algorithm solved it.
    pub method: Method,
    /// Iterations (of the algorithm, or Clarabel's).
    pub iterations: usize,
    /// Clarabel's status, when Clarabel solved it.
    pub solver_status: Option<String>,
    /// Candidates with weight above 1e-4.
    pub support: usize,
    /// The criterion's value at the relaxed design (per pose: log det M, tr M⁻¹ or λ_min M).
    pub value: f64,
    /// Lower bound on the relaxed design's efficiency against the true optimum
    /// (the equivalence theorem's m / max dᵢ for D, tr M⁻¹ / max tr(M⁻² Mᵢ) for A,
    /// Clarabel's primal over dual objective for E).
    pub efficiency_bound: Option<f64>,
}

/// One stop of the ordered plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stop {
    /// The commanded pose.
    pub pose: JointAngles,
    /// Rows measured here (multiplicity × repeats).
    pub rows: usize,
    /// Whether it is a space-filling check pose (not part of the optimal design).
    pub check: bool,
}

/// A plan: the ordered stops, the design's quality and the rig time.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The criterion.
    pub criterion: Criterion,
    /// The terms' names.
    pub terms: Vec<String>,
    /// The terms' units.
    pub units: Vec<String>,
    /// Candidates in the grid.
    pub candidates: usize,
    /// The grid's actual spacing per joint (deg).
    pub spacing_deg: [f64; 3],
    /// The relaxed design.
    pub relaxed: RelaxedSummary,
    /// The N-pose design's efficiency against the relaxed design (1 = as good).
    pub efficiency: f64,
    /// The ordered stops (design and check poses).
    pub stops: Vec<Stop>,
    /// The predicted covariance of the terms from every row of the plan (units²).
    pub covariance: DMatrix<f64>,
    /// The relaxed optimum's covariance for as many rows (units²).
    pub relaxed_covariance: DMatrix<f64>,
    /// The covariance with every candidate measured once (units²).
    pub candidates_covariance: DMatrix<f64>,
    /// The pairs the joint range cannot separate ([`separate::inseparable`]).
    pub inseparable: Vec<Inseparable>,
    /// Joint travel between the stops (s).
    pub travel_s: f64,
    /// Travel, settling and measuring (s).
    pub rig_time_s: f64,
    /// The travel of the stops in nearest-neighbour order, before 2-opt (s).
    pub travel_before_2opt_s: f64,
}

impl Plan {
    /// Every row's commanded pose, in order (a stop's rows consecutive); see [`plan`].
    pub fn rows(&self) -> Vec<JointAngles> {
        self.stops
            .iter()
            .flat_map(|s| std::iter::repeat_n(s.pose, s.rows))
            .collect()
    }

    /// The predicted standard deviation of every term (its unit); see [`plan`].
    pub fn sd(&self) -> Vec<f64> {
        (0..self.covariance.nrows())
            .map(|i| self.covariance[(i, i)].sqrt())
            .collect()
    }
}

/// The candidate grid over a joint box: every joint's range at about `spacing_deg`,
/// ends included, and the actual spacings (deg).
///
/// ```
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: (-0.5f64).to_radians(), hi: 10.5f64.to_radians() };
/// let (c, s) = dockcal::plan::candidates(&JointBox { psi: iv, theta: iv, phi: iv }, 0.5);
/// assert_eq!(c.len(), 23 * 23 * 23);
/// assert!((s[0] - 0.5).abs() < 1e-12);
/// ```
pub fn candidates(range: &JointBox, spacing_deg: f64) -> (Vec<JointAngles>, [f64; 3]) {
    let axes = range.axes().map(|iv| {
        let width = (iv.hi - iv.lo).to_degrees();
        let n = ((width / spacing_deg).round() as usize).max(1) + 1;
        let pts: Vec<f64> = if width <= 0.0 {
            vec![iv.lo]
        } else {
            (0..n)
                .map(|k| (iv.lo + (iv.hi - iv.lo) * k as f64 / (n - 1) as f64).clamp(iv.lo, iv.hi))
                .collect()
        };
        let step = if pts.len() > 1 {
            width / (pts.len() - 1) as f64
        } else {
            0.0
        };
        (pts, step)
    });
    let mut out = Vec::with_capacity(axes.iter().map(|a| a.0.len()).product());
    for &p in &axes[0].0 {
        for &t in &axes[1].0 {
            for &f in &axes[2].0 {
                out.push(JointAngles::new(p, t, f));
            }
        }
    }
    (out, [axes[0].1, axes[1].1, axes[2].1])
}

/// Per-pose information matrices, row-major k × k each, concatenated.
#[derive(Debug, Clone)]
pub struct Infos {
    /// Terms k.
    pub k: usize,
    /// The matrices, `k * k` numbers per pose.
    pub data: Vec<f64>,
}

impl Infos {
    /// The information `Jᵀ Σ⁻¹ J` of one measurement at each pose.
    ///
    /// ```
    /// use dockcal::plan::{Infos, PaperTerms};
    /// let i = Infos::new(&PaperTerms::at_zero(), &[dockcal::model::JointAngles::default()], [1.0, 1.0, 2.0]);
    /// // At the zero pose a φ bias moves the pitch only, measured with σ = 2″.
    /// assert!((i.get(0)[4 * 5 + 4] - 0.25).abs() < 1e-12);
    /// ```
    pub fn new(terms: &dyn DesignTerms, poses: &[JointAngles], noise_arcsec: [f64; 3]) -> Self {
        use rayon::prelude::*;
        let k = terms.names().len();
        let inv = noise_arcsec.map(|s| 1.0 / (s * s));
        let data: Vec<f64> = poses
            .par_iter()
            .flat_map_iter(|p| {
                let j = terms.jacobian(p);
                let mut m = vec![0.0; k * k];
                for a in 0..k {
                    for b in a..k {
                        let v: f64 = (0..3).map(|r| j[(r, a)] * j[(r, b)] * inv[r]).sum();
                        m[a * k + b] = v;
                        m[b * k + a] = v;
                    }
                }
                m
            })
            .collect();
        Self { k, data }
    }

    /// Poses held.
    pub fn len(&self) -> usize {
        self.data.len() / (self.k * self.k).max(1)
    }

    /// Whether no pose is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Pose `i`'s matrix.
    pub fn get(&self, i: usize) -> &[f64] {
        let kk = self.k * self.k;
        &self.data[i * kk..(i + 1) * kk]
    }

    /// `Σ cᵢ Mᵢ` over `(i, cᵢ)`.
    pub fn sum<'a>(&self, weights: impl IntoIterator<Item = (usize, &'a f64)>) -> DMatrix<f64> {
        let k = self.k;
        let mut m = vec![0.0; k * k];
        for (i, &w) in weights {
            if w != 0.0 {
                for (a, b) in m.iter_mut().zip(self.get(i)) {
                    *a += w * b;
                }
            }
        }
        DMatrix::from_row_slice(k, k, &m)
    }
}

/// A criterion's loss at information `m` (smaller is better): −log det, tr M⁻¹
/// or −λ_min; `None` when `m` is singular (for D and A).
///
/// ```
/// use dockcal::plan::{loss, Criterion};
/// let m = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![2.0, 4.0]));
/// assert!((loss(Criterion::D, &m).unwrap() + 8f64.ln()).abs() < 1e-12);
/// assert!((loss(Criterion::A, &m).unwrap() - 0.75).abs() < 1e-12);
/// assert!((loss(Criterion::E, &m).unwrap() + 2.0).abs() < 1e-12);
/// ```
pub fn loss(c: Criterion, m: &DMatrix<f64>) -> Option<f64> {
    match c {
        Criterion::D => {
            let ch = m.clone().cholesky()?;
            Some(-2.0 * ch.l_dirty().diagonal().iter().map(|x| x.ln()).sum::<f64>())
        }
        Criterion::A => {
            let inv = m.clone().cholesky()?.inverse();
            Some(inv.trace())
        }
        Criterion::E => Some(-min_eigenvalue(m)),
    }
}

/// The smallest eigenvalue of a symmetric matrix.
///
/// ```
/// let m = nalgebra::DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 2.0]);
/// assert!((dockcal::plan::min_eigenvalue(&m) - 1.0).abs() < 1e-12);
/// ```
pub fn min_eigenvalue(m: &DMatrix<f64>) -> f64 {
    SymmetricEigen::new(m.clone())
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
}

/// The efficiency of information `m` against `reference` (same scale, per pose):
/// `(det m / det ref)^(1/k)` for D, `tr ref⁻¹ / tr m⁻¹` for A, `λ_min m / λ_min ref` for E.
///
/// ```
/// use dockcal::plan::{efficiency, Criterion};
/// let m = nalgebra::DMatrix::<f64>::identity(2, 2);
/// assert!((efficiency(Criterion::D, &(&m * 0.5), &m) - 0.5).abs() < 1e-12);
/// ```
pub fn efficiency(c: Criterion, m: &DMatrix<f64>, reference: &DMatrix<f64>) -> f64 {
    let k = m.nrows() as f64;
    match (loss(c, m), loss(c, reference)) {
        (Some(a), Some(b)) => match c {
            Criterion::D => ((b - a) / k).exp(),
            Criterion::A => b / a,
            Criterion::E => a / b,
        },
        _ => 0.0,
    }
}

/// The predicted covariance of the terms (their units²) from one row at each
/// of `poses`, or `None` when the poses cannot determine them.
///
/// ```
/// use dockcal::model::JointAngles;
/// use dockcal::plan::{predicted_covariance, PaperTerms};
/// // The paper's 24 groups, 1″: sd(δ₁) ≈ 3.96″ (docs/MODEL.md §5.3).
/// let poses: Vec<_> = [2.0, 4.0, 6.0, 10.0].iter()
///     .flat_map(|&p| (0..6).map(move |t| JointAngles::from_deg(p, 2.0 * t as f64, 0.0))).collect();
/// let c = predicted_covariance(&PaperTerms::at_zero(), &poses, [1.0; 3]).unwrap();
/// assert!((c[(0, 0)].sqrt() - 3.96).abs() < 0.02);
/// ```
pub fn predicted_covariance(
    terms: &dyn DesignTerms,
    poses: &[JointAngles],
    noise_arcsec: [f64; 3],
) -> Option<DMatrix<f64>> {
    let infos = Infos::new(terms, poses, noise_arcsec);
    let ones = vec![1.0; poses.len()];
    let m = infos.sum(ones.iter().enumerate());
    Some(m.cholesky()?.inverse())
}

/// Pairs of terms whose predicted |correlation| exceeds `threshold`: (i, j, ρ).
///
/// ```
/// let c = nalgebra::DMatrix::from_row_slice(2, 2, &[4.0, -3.8, -3.8, 4.0]);
/// let p = dockcal::plan::correlated_pairs(&c, 0.9);
/// assert_eq!((p[0].0, p[0].1), (0, 1));
/// assert!((p[0].2 + 0.95).abs() < 1e-12);
/// ```
pub fn correlated_pairs(cov: &DMatrix<f64>, threshold: f64) -> Vec<(usize, usize, f64)> {
    let k = cov.nrows();
    let mut out = Vec::new();
    for i in 0..k {
        for j in i + 1..k {
            let rho = cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt();
            if rho.abs() > threshold {
                out.push((i, j, rho));
            }
        }
    }
    out
}

/// Checks a request for `k` terms and its settings against every bound [`plan`] holds it to,
/// before anything is allocated (what `plan` does first).
///
/// ```
/// use dockcal::plan::{check_request, PlanRequest, PlanSettings};
/// let s = PlanSettings::default();
/// assert!(check_request(&PlanRequest::default(), 5, &s).is_ok());
/// let huge = PlanRequest { repeats: usize::MAX, ..Default::default() };
/// assert!(check_request(&huge, 5, &s).unwrap_err().to_string().contains("--repeats"));
/// ```
pub fn check_request(req: &PlanRequest, k: usize, s: &PlanSettings) -> Result<(), PlanError> {
    s.validate()?;
    if req.repeats == 0 {
        return Err(PlanError::NoRepeats);
    }
    if req.poses < k {
        return Err(PlanError::TooFewPoses {
            poses: req.poses,
            terms: k,
        });
    }
    if req
        .noise_arcsec
        .iter()
        .any(|x| !(x.is_finite() && *x > 0.0))
    {
        return Err(PlanError::Noise);
    }
    check_counts(req, k)
}

/// Solves the relaxed design by the method asked for.
fn solve_relaxed(
    infos: &Infos,
    req: &PlanRequest,
    s: &PlanSettings,
) -> Result<(Vec<f64>, RelaxedSummary), PlanError> {
    let clarabel = match req.method {
        Method::Auto => req.criterion == Criterion::E,
        Method::Multiplicative => false,
        Method::Clarabel => true,
    };
    if clarabel {
        #[cfg(feature = "sdp")]
        return sdp::solve(infos, req.criterion);
        #[cfg(not(feature = "sdp"))]
        return Err(PlanError::NeedsSdp(if req.method == Method::Clarabel {
            "--method clarabel"
        } else {
            "the E criterion"
        }));
    }
    if req.criterion == Criterion::E {
        return Err(PlanError::NeedsSdp("the E criterion"));
    }
    relaxed::solve(infos, req.criterion, s)
}

/// Every candidate's information, and the covariance with every candidate
/// measured once; a flat direction there is refused naming its terms.
fn candidate_infos(
    terms: &dyn DesignTerms,
    cands: &[JointAngles],
    req: &PlanRequest,
    names: &[String],
) -> Result<(Infos, DMatrix<f64>), PlanError> {
    let infos = Infos::new(terms, cands, req.noise_arcsec);
    let uniform = vec![1.0; cands.len()];
    let m_all = infos.sum(uniform.iter().enumerate());
    if let Some(flat) = separate::flat_direction(names, &m_all) {
        return Err(PlanError::Unidentifiable(flat.join(", ")));
    }
    let cov = m_all
        .cholesky()
        .ok_or_else(|| PlanError::Unidentifiable(names.join(", ")))?
        .inverse();
    Ok((infos, cov))
}

/// Plans `req.poses` poses (plus check poses, times repeats) over `range` for `terms`.
///
/// The N design poses come from the relaxed optimum, rounded and improved by
/// exchange steps; `req.check_poses` space-filling poses are added; every
/// stop lies in `range`.
pub fn plan(
    terms: &dyn DesignTerms,
    range: &JointBox,
    req: &PlanRequest,
    s: &PlanSettings,
) -> Result<Plan, PlanError> {
    let names = terms.names();
    check_request(req, names.len(), s)?;
    let (cands, spacing_deg) = candidate_grid(range, s.candidate_spacing_deg)?;
    let (infos, candidates_covariance) = candidate_infos(terms, &cands, req, &names)?;
    let (w, relaxed) = solve_relaxed(&infos, req, s)?;
    let counts = exact::round_and_exchange(&infos, &w, req.poses, req.criterion, s)?;
    let m_relaxed = infos.sum(w.iter().enumerate());
    let cw: Vec<(usize, f64)> = counts.iter().map(|&(i, c)| (i, c as f64)).collect();
    let m_exact = infos.sum(cw.iter().map(|(i, c)| (*i, c))) / req.poses as f64;
    let efficiency = efficiency(req.criterion, &m_exact, &m_relaxed);
    let design: Vec<usize> = counts.iter().map(|(i, _)| *i).collect();
    let check = check_poses(&cands, range, &design, req.check_poses)?;
    let mut stops: Vec<Stop> = counts
        .iter()
        .map(|(i, c)| Stop {
            pose: cands[*i],
            rows: (*c as usize) * req.repeats,
            check: false,
        })
        .collect();
    stops.extend(check.iter().map(|&i| Stop {
        pose: cands[i],
        rows: req.repeats,
        check: true,
    }));
    let speed = s.joint_speed_deg_per_s.to_radians();
    let (order, before) = tour::order(&stops.iter().map(|x| x.pose).collect::<Vec<_>>(), speed);
    let stops: Vec<Stop> = order.iter().map(|&i| stops[i]).collect();
    let poses: Vec<JointAngles> = stops.iter().map(|x| x.pose).collect();
    let travel_s = tour::path_time(&poses, speed);
    let rows: usize = stops.iter().map(|x| x.rows).sum();
    let all: Vec<JointAngles> = stops
        .iter()
        .flat_map(|x| std::iter::repeat_n(x.pose, x.rows))
        .collect();
    let covariance = predicted_covariance(terms, &all, req.noise_arcsec)
        .ok_or(PlanError::SingularDesign(req.poses))?;
    let relaxed_covariance = m_relaxed
        .cholesky()
        .ok_or(PlanError::SingularDesign(req.poses))?
        .inverse()
        / all.len() as f64;
    let inseparable = separate::inseparable(
        &names,
        &covariance,
        &relaxed_covariance,
        &candidates_covariance,
        range,
    );
    Ok(Plan {
        relaxed_covariance,
        candidates_covariance,
        inseparable,
        criterion: req.criterion,
        terms: names,
        units: terms.units(),
        candidates: cands.len(),
        spacing_deg,
        relaxed,
        efficiency,
        rig_time_s: travel_s + s.settle_s * stops.len() as f64 + s.measure_s * rows as f64,
        stops,
        covariance,
        travel_s,
        travel_before_2opt_s: before,
    })
}

/// The poses of a near-square grid of at least `n` poses over the box's ψ and θ at its lowest φ
/// (`simulate --poses grid`'s layout): `a × b` with `a = round(√n)`, `b = ⌈n / a⌉`.
///
/// ```
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: 0.0, hi: 0.1 };
/// assert_eq!(dockcal::plan::grid_poses(&JointBox { psi: iv, theta: iv, phi: iv }, 24).len(), 25);
/// ```
pub fn grid_poses(envelope: &JointBox, n: usize) -> Vec<JointAngles> {
    let a = ((n as f64).sqrt().round() as usize).max(2);
    let b = n.div_ceil(a).max(2);
    let (ps, ts) = (envelope.psi.linspace(a), envelope.theta.linspace(b));
    ps.iter()
        .flat_map(|&p| {
            ts.iter()
                .map(move |&t| JointAngles::new(p, t, envelope.phi.lo))
        })
        .collect()
}

/// The plan's JSON (`POSES.json`): what the plan is and how well it determines the terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanReport {
    /// The criterion.
    pub criterion: Criterion,
    /// The relaxed design.
    pub relaxed: RelaxedSummary,
    /// The N-pose design's efficiency against the relaxed design.
    pub efficiency: f64,
    /// Lower bound on its efficiency against the true relaxed optimum
    /// (`efficiency × relaxed.efficiency_bound`), when one is known.
    pub efficiency_bound: Option<f64>,
    /// Design poses N.
    pub design_poses: usize,
    /// Check poses K.
    pub check_poses: usize,
    /// Repeats R.
    pub repeats: usize,
    /// Distinct stops.
    pub stops: usize,
    /// Log rows.
    pub rows: usize,
    /// Candidates in the grid.
    pub candidates: usize,
    /// The grid's spacing per joint ψ, θ, φ (deg).
    pub candidate_spacing_deg: [f64; 3],
    /// The instrument noise designed for, yaw, roll, pitch (arcsec).
    #[serde(with = "crate::names::axes")]
    pub noise_arcsec: [f64; 3],
    /// The predicted sd of every term, from every row of the plan.
    pub predicted: Vec<TermSd>,
    /// Pairs of terms whose predicted |correlation| exceeds 0.9.
    pub correlations_above_0_9: Vec<Correlation>,
    /// The pairs the joint range cannot separate (|ρ| > 0.95 in the plan, the
    /// relaxed optimum and with every candidate), each with a reason.
    #[serde(default)]
    pub inseparable: Vec<Inseparable>,
    /// The same terms' sd from comparison designs (an N-pose grid, the paper's groups).
    pub comparisons: Vec<Comparison>,
    /// Joint travel between stops (s).
    pub travel_time_s: f64,
    /// Joint travel in nearest-neighbour order before 2-opt (s).
    pub travel_time_before_2opt_s: f64,
    /// Travel, settling and measuring (s).
    pub rig_time_s: f64,
}

/// A term's predicted standard deviation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TermSd {
    /// The term's name.
    pub term: String,
    /// Its unit.
    pub unit: String,
    /// The predicted sd (the unit).
    pub sd: f64,
}

/// A predicted correlation between two terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Correlation {
    /// One term.
    pub a: String,
    /// The other.
    pub b: String,
    /// ρ.
    pub rho: f64,
}

/// A comparison design's predicted sds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    /// What it is (`grid 5x5`, `paper 24 groups`).
    pub design: String,
    /// Its rows (poses × repeats).
    pub rows: usize,
    /// Every term's sd (their units), `None` when the design cannot determine the terms.
    pub sd: Option<Vec<f64>>,
}

impl PlanReport {
    /// The report of a plan, with comparison designs `(name, poses)` measured `repeats` times each.
    ///
    /// ```
    /// use dockcal::plan::{plan, PaperTerms, PlanReport, PlanRequest, PlanSettings};
    /// use dockcal::rig::{Interval, JointBox};
    /// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
    /// let range = JointBox { psi: iv, theta: iv, phi: iv };
    /// let req = PlanRequest { poses: 6, ..PlanRequest::default() };
    /// let t = PaperTerms::at_zero();
    /// let p = plan(&t, &range, &req, &PlanSettings { candidate_spacing_deg: 5.0, ..Default::default() }).unwrap();
    /// let r = PlanReport::new(&p, &req, &t, &[("grid".into(), dockcal::plan::grid_poses(&range, 6))]);
    /// assert_eq!((r.rows, r.predicted.len(), r.comparisons[0].rows), (6, 5, 6));
    /// ```
    pub fn new(
        p: &Plan,
        req: &PlanRequest,
        terms: &dyn DesignTerms,
        comparisons: &[(String, Vec<JointAngles>)],
    ) -> Self {
        let sd = p.sd();
        let comparisons = comparisons
            .iter()
            .map(|(name, poses)| {
                let rows: Vec<JointAngles> = poses
                    .iter()
                    .flat_map(|x| std::iter::repeat_n(*x, req.repeats))
                    .collect();
                let cov = predicted_covariance(terms, &rows, req.noise_arcsec);
                Comparison {
                    design: name.clone(),
                    rows: rows.len(),
                    sd: cov.map(|c| (0..c.nrows()).map(|i| c[(i, i)].sqrt()).collect()),
                }
            })
            .collect();
        PlanReport {
            criterion: p.criterion,
            relaxed: p.relaxed.clone(),
            efficiency: p.efficiency,
            efficiency_bound: p
                .relaxed
                .efficiency_bound
                .map(|b| (b * p.efficiency).min(1.0)),
            design_poses: req.poses,
            check_poses: p.stops.iter().filter(|s| s.check).count(),
            repeats: req.repeats,
            stops: p.stops.len(),
            rows: p.stops.iter().map(|s| s.rows).sum(),
            candidates: p.candidates,
            candidate_spacing_deg: p.spacing_deg,
            noise_arcsec: req.noise_arcsec,
            predicted: (0..sd.len())
                .map(|i| TermSd {
                    term: p.terms[i].clone(),
                    unit: p.units[i].clone(),
                    sd: sd[i],
                })
                .collect(),
            correlations_above_0_9: correlated_pairs(&p.covariance, 0.9)
                .into_iter()
                .map(|(i, j, rho)| Correlation {
                    a: p.terms[i].clone(),
                    b: p.terms[j].clone(),
                    rho,
                })
                .collect(),
            inseparable: p.inseparable.clone(),
            comparisons,
            travel_time_s: p.travel_s,
            travel_time_before_2opt_s: p.travel_before_2opt_s,
            rig_time_s: p.rig_time_s,
        }
    }
}
