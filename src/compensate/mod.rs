//! Compensation: the setpoint offsets that minimise the worst-case attitude
//! error over the operating envelope, within what the joints can do.
//!
//! For a desired setpoint s the controller commands c = s + u(s), with u
//! interpolated bilinearly from a table of node offsets (see [`table`]). The
//! error at s is attitude(c; calibrated rig) − attitude(s; ideal rig).
//!
//! The offsets come from sequential convex programming with Clarabel: the
//! error is linearised around the current offsets with the model's joint
//! Jacobian at evaluation points denser than the nodes, and
//!
//! 1. the worst case is minimised (`axis`: the weighted worst per-axis error,
//!    an LP; `angle`: the worst rotation angle between actual and desired
//!    attitude, an SOCP) within the joint range, the offset limit, the
//!    smoothness limit and a trust region; the step is accepted when the exact
//!    model agrees it helps, and the model is linearised again until the worst
//!    case changes by less than the tolerance;
//! 2. holding that worst case, the mean of the per-point bounds is minimised,
//!    so that the interior is as good as it can be.
//!
//! Every Clarabel solve's status is checked; a failure is a
//! [`CompensateError::Solver`] naming the stage and the constraints at fault.
//!
//! ```
//! use dockcal::compensate::{compensate, CompensationSettings};
//! use dockcal::io::Problem;
//! use dockcal::model::RigParams;
//! let problem = Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
//! let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
//! let s = CompensationSettings { grid_spacing_deg: 2.5, ..Default::default() };
//! let r = compensate(&rig, dockcal::ModelKind::Exact, &problem.rig, &s).unwrap();
//! assert!(r.worst_after_arcsec < r.worst_before_arcsec / 10.0);
//! ```

mod lp;
mod settings;
pub mod sidecar;
pub mod table;
pub mod verify;

pub use settings::{check_verification_size, limits, CompensationSettings, Objective};

pub use lp::{SolveStage, SolveStatus};
pub use sidecar::{
    CalibrationSummary, SidecarPhiTable, SidecarTerms, TableKind, TableSidecar, VerifiedBounds,
    VerifyReport,
};
pub use table::{CompensationTable, PhiTable, TableLimits};
pub use verify::{verify, AxisStats, Verification, VerifySettings};

use crate::grid::Grid2;
use crate::model::{
    arcsec_to_rad, rad_to_arcsec, Attitude, Joint, JointAngles, ModelKind, RigParams,
};
use crate::rig::Rig;
use crate::rig::{Interval, JointBox};
use crate::settings::Validate;
use crate::terms::{PreparedTerms, Term, TermValues};
use lp::{LpInput, LpOutput, PointLin, Program};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use table::Weights;

/// Points `density` times denser than the nodes along each axis, nodes and edges included.
///
/// ```
/// use dockcal::grid::Grid2;
/// let g = dockcal::compensate::refine(&Grid2::new(vec![0.0, 1.0], vec![0.0, 2.0]).unwrap(), 2);
/// assert_eq!((g.xs(), g.ys()), (&[0.0, 0.5, 1.0][..], &[0.0, 1.0, 2.0][..]));
/// ```
pub fn refine(grid: &Grid2, density: usize) -> Grid2 {
    let r = |a: &[f64]| {
        let mut v = Vec::with_capacity((a.len() - 1) * density + 1);
        for w in a.windows(2) {
            for s in 0..density {
                v.push(w[0] + (w[1] - w[0]) * s as f64 / density as f64);
            }
        }
        v.push(a[a.len() - 1]);
        v
    };
    Grid2::new(r(grid.xs()), r(grid.ys())).expect("a refinement of a valid grid is valid")
}

/// What can stop a compensation, or make a table or its sidecar unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CompensateError {
    /// A setting outside its allowed range (section `compensation`).
    #[error(transparent)]
    Setting(#[from] crate::settings::SettingError),
    /// A program or verification beyond [`limits`], refused before any work.
    #[error("{what}: {count} is above the limit of {limit}; {hint}")]
    TooLarge {
        /// What was counted.
        what: String,
        /// How many it would be.
        count: f64,
        /// The most allowed.
        limit: usize,
        /// What to change.
        hint: String,
    },
    /// Calibrated parameters that are not a rig (not finite, or δ₁, δ₂ too large).
    #[error(
        "compensation settings: the calibrated parameters {arcsec:?} (arcsec) are not a usable rig"
    )]
    UnusableParams {
        /// δ₁, δ₂, Δψ, Δθ, Δφ (arcsec).
        arcsec: [f64; 5],
    },
    /// The joints' scale errors are not finite or beyond [`MAX_JOINT_SCALE`].
    #[error("compensation settings: the joints' scale errors {ppm:?} (ppm) are not finite or beyond 10000 ppm")]
    UnusableScale {
        /// k_ψ, k_θ, k_φ (ppm).
        ppm: [f64; 3],
    },
    /// The instrument's mounting terms are not finite or beyond [`MAX_MOUNT`].
    #[error("compensation settings: the instrument's mounting {arcsec:?} (arcsec) is not finite or beyond 0.01 rad")]
    UnusableMount {
        /// mount_x, mount_y (arcsec).
        arcsec: [f64; 2],
    },
    /// The joint range and the offset limit leave no room at a node, found before any solve.
    #[error("infeasible constraints (joint range and offset limit): at node {} deg the {joint} offset must lie in [{lo_deg:.6}, {hi_deg:.6}] deg", table::node_text(node_deg, phi_deg))]
    Infeasible {
        /// The node (ψ, θ) (deg).
        node_deg: [f64; 2],
        /// The node's φ (deg), for a 3-D table.
        phi_deg: Option<f64>,
        /// The joint.
        joint: Joint,
        /// The offset's lower bound there (deg).
        lo_deg: f64,
        /// Its upper bound, below the lower one (deg).
        hi_deg: f64,
    },
    /// Clarabel did not solve a program.
    #[error("Clarabel failed in the {}: status {status}; {family}", stage.describe())]
    Solver {
        /// Which stage.
        stage: SolveStage,
        /// Clarabel's status.
        status: SolveStatus,
        /// The constraints at fault, where known.
        family: String,
    },
    /// Clarabel refused to set a program up.
    #[error("Clarabel failed in the {}: {message}", stage.describe())]
    SolverSetup {
        /// Which stage.
        stage: SolveStage,
        /// Clarabel's complaint.
        message: String,
    },
    /// A table whose offsets do not match its nodes.
    #[error("{offsets} offsets for {nodes} nodes")]
    TableSize {
        /// Offsets given.
        offsets: usize,
        /// Nodes of the grid.
        nodes: usize,
    },
    /// A table with an offset that is not finite.
    #[error("offset at node {node} is not finite")]
    OffsetNotFinite {
        /// The node's index.
        node: usize,
    },
    /// An offset beyond the offset limit.
    #[error("the {joint} offset {offset_deg:.6} deg at node {} deg exceeds the offset limit {limit_deg:.6} deg", table::node_text(node_deg, phi_deg))]
    OffsetLimit {
        /// The |offset| (deg).
        offset_deg: f64,
        /// The limit (deg).
        limit_deg: f64,
        /// The node's index (x-major).
        node: usize,
        /// The node (ψ, θ) (deg).
        node_deg: [f64; 2],
        /// The node's φ (deg), for a 3-D table.
        phi_deg: Option<f64>,
        /// The joint.
        joint: Joint,
    },
    /// Neighbouring offsets further apart than the smoothness limit.
    #[error(
        "the {joint} offsets at nodes {} and {} deg differ by {step_deg:.6} deg, beyond the smoothness limit {limit_deg:.6} deg", table::node_text(node_deg, phi_deg), table::node_text(neighbour_deg, neighbour_phi_deg)
    )]
    Smoothness {
        /// The neighbour difference (deg).
        step_deg: f64,
        /// The limit (deg).
        limit_deg: f64,
        /// The node's index (x-major).
        node: usize,
        /// The node (ψ, θ) (deg).
        node_deg: [f64; 2],
        /// Its neighbour (ψ, θ) (deg).
        neighbour_deg: [f64; 2],
        /// The node's φ (deg), for a 3-D table.
        phi_deg: Option<f64>,
        /// The neighbour's φ (deg), for a 3-D table.
        neighbour_phi_deg: Option<f64>,
        /// The joint.
        joint: Joint,
    },
    /// A sidecar whose grid is not the table's.
    #[error("the sidecar's grid does not match the table")]
    SidecarGrid,
    /// A φ table that is not one: fewer than 2 nodes, nodes not increasing, or a value
    /// that is not finite.
    #[error("the phi table {message}")]
    PhiTable {
        /// What is wrong.
        message: String,
    },
    /// A node's command outside the joint range.
    #[error("the command {command_deg:.6} deg at node {} deg leaves the {joint} joint range [{}, {}] deg", table::node_text(node_deg, phi_deg), range_deg[0], range_deg[1])]
    JointRange {
        /// The joint.
        joint: Joint,
        /// The command (deg).
        command_deg: f64,
        /// The node's index (x-major).
        node: usize,
        /// The node (ψ, θ) (deg).
        node_deg: [f64; 2],
        /// The node's φ (deg), for a 3-D table.
        phi_deg: Option<f64>,
        /// The joint range (deg).
        range_deg: [f64; 2],
    },
}

impl CompensateError {
    /// The sidecar key a table-against-sidecar error is about (`limits` for the others).
    ///
    /// ```
    /// use dockcal::compensate::CompensateError;
    /// assert_eq!(CompensateError::SidecarGrid.sidecar_key(), "grid");
    /// ```
    pub fn sidecar_key(&self) -> &'static str {
        match self {
            CompensateError::SidecarGrid => "grid",
            CompensateError::PhiTable { .. } => "phi_table",
            CompensateError::OffsetLimit { .. } => "limits.offset_limit_deg",
            CompensateError::Smoothness { .. } => "limits.smoothness_limit_deg",
            CompensateError::JointRange { joint, .. } => match joint {
                Joint::Psi => "limits.joint_range_psi_deg",
                Joint::Theta => "limits.joint_range_theta_deg",
                Joint::Phi => "limits.joint_range_phi_deg",
            },
            _ => "limits",
        }
    }

    /// The node (index, x-major) a table error is about, where it is about one.
    ///
    /// ```
    /// use dockcal::compensate::CompensateError;
    /// assert_eq!(CompensateError::SidecarGrid.node(), None);
    /// ```
    pub fn node(&self) -> Option<usize> {
        match self {
            CompensateError::OffsetLimit { node, .. }
            | CompensateError::Smoothness { node, .. }
            | CompensateError::JointRange { node, .. }
            | CompensateError::OffsetNotFinite { node } => Some(*node),
            _ => None,
        }
    }
}

/// The error of the rig `params` commanded at `cmd` against the ideal rig at `desired`, [γ, α, β] (rad).
///
/// ```
/// use dockcal::compensate::attitude_error;
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// let d = JointAngles::from_deg(3.0, 4.0, 0.0);
/// // A pure ψ bias is undone by commanding ψ − bias.
/// let rig = RigParams::from_arcsec(0.0, 0.0, 10.0, 0.0, 0.0);
/// let c = JointAngles::new(d.psi - rig.bias_psi, d.theta, d.phi);
/// assert!(attitude_error(ModelKind::Exact, &rig, &c, &d).iter().all(|e| e.abs() < 1e-15));
/// ```
pub fn attitude_error(
    model: ModelKind,
    params: &RigParams,
    cmd: &JointAngles,
    desired: &JointAngles,
) -> [f64; 3] {
    scaled_attitude_error(model, params, &[0.0; 3], cmd, desired)
}

/// [`attitude_error`] of a rig whose joints also have the scale errors `k`
/// (plain ratios): the actual joint is c + Δ + k·c, so the rig commanded at
/// `cmd` is the paper's rig commanded at c·(1 + k).
///
/// ```
/// use dockcal::compensate::scaled_attitude_error;
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// use dockcal::terms::{measured_attitude, Term, TermValues};
/// let rig = RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0);
/// let k = [0.0, 200e-6, 0.0];
/// let c = JointAngles::from_deg(3.0, 8.0, 2.0);
/// let d = JointAngles::from_deg(3.0, 8.0, 2.0);
/// let mut v = TermValues::from_rig(&rig);
/// v.set(Term::ScaleTheta, 200e-6);
/// let want = measured_attitude(&v, &c).minus(&measured_attitude(&TermValues::from_rig(&RigParams::ideal()), &d));
/// let got = scaled_attitude_error(ModelKind::Exact, &rig, &k, &c, &d);
/// assert!((0..3).all(|a| (got[a] - want[a]).abs() < 1e-14));
/// ```
pub fn scaled_attitude_error(
    model: ModelKind,
    params: &RigParams,
    k: &[f64; 3],
    cmd: &JointAngles,
    desired: &JointAngles,
) -> [f64; 3] {
    model
        .attitude(params, &scale_joints(cmd, k))
        .minus(&ModelKind::Exact.attitude(&RigParams::ideal(), desired))
}

/// [`scaled_attitude_error`] of a rig whose attitude is also seen through the
/// instrument's mounting M = Rx(mount[0])·Ry(mount[1]) (rad), a rig error under
/// `reference = "instrument"`: the error of `M · (the rig's chain)` commanded at `cmd`
/// against the ideal rig at `desired`. A zero mount is [`scaled_attitude_error`]
/// itself; with a mount the chain is the term library's exact measured chain
/// (`terms::measured_attitude` without the target's mounting), whatever `model`.
///
/// ```
/// use dockcal::compensate::mounted_attitude_error;
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// let d = JointAngles::from_deg(3.0, 4.0, 5.0);
/// let m = [1e-4, 0.0];
/// let e = mounted_attitude_error(ModelKind::Exact, &RigParams::ideal(), &[0.0; 3], &m, &d, &d);
/// // Rx(mount_x) on the left of Rz(φ)·…: at small angles roll gets mount_x·cos φ, yaw −mount_x·sin φ (÷ cos α).
/// assert!((e[1] - 1e-4 * 5f64.to_radians().cos()).abs() < 1e-7, "{e:?}");
/// ```
pub fn mounted_attitude_error(
    model: ModelKind,
    params: &RigParams,
    k: &[f64; 3],
    mount: &[f64; 2],
    cmd: &JointAngles,
    desired: &JointAngles,
) -> [f64; 3] {
    if *mount == [0.0; 2] {
        return scaled_attitude_error(model, params, k, cmd, desired);
    }
    crate::terms::measured_attitude(&chain_values(params, k, mount), cmd)
        .minus(&ModelKind::Exact.attitude(&RigParams::ideal(), desired))
}

/// The term values of a rig with the paper's five, the joints' scale errors and the
/// instrument's mounting (no target mounting).
pub(crate) fn chain_values(params: &RigParams, k: &[f64; 3], mount: &[f64; 2]) -> TermValues {
    let mut v = TermValues::from_rig(params);
    v.set(Term::MountX, mount[0]);
    v.set(Term::MountY, mount[1]);
    for (t, x) in [Term::ScalePsi, Term::ScaleTheta, Term::ScalePhi]
        .into_iter()
        .zip(k)
    {
        v.set(t, *x);
    }
    v
}

/// The rig a compensation corrects, evaluated at commanded joints: the paper's model
/// with the joints' scale errors or, with the instrument's mounting, the measured chain.
struct Chain<'a> {
    params: &'a RigParams,
    model: ModelKind,
    scale: [f64; 3],
    mounted: Option<PreparedTerms>,
}

impl<'a> Chain<'a> {
    fn new(params: &'a RigParams, model: ModelKind, scale: [f64; 3], mount: [f64; 2]) -> Self {
        Self {
            params,
            model,
            scale,
            mounted: (mount != [0.0; 2])
                .then(|| PreparedTerms::new(&chain_values(params, &scale, &mount))),
        }
    }

    /// The attitude at the command `c`.
    fn attitude(&self, c: &JointAngles) -> Attitude {
        match &self.mounted {
            None => self
                .model
                .attitude(self.params, &scale_joints(c, &self.scale)),
            Some(p) => p.attitude(c),
        }
    }

    /// The attitude and ∂(γ, α, β)/∂(commanded ψ, θ, φ) at the command `c`.
    fn attitude_jacobian(&self, c: &JointAngles) -> (Attitude, Matrix3<f64>) {
        let k = self.scale;
        let d = Matrix3::from_diagonal(&Vector3::new(1.0 + k[0], 1.0 + k[1], 1.0 + k[2]));
        match &self.mounted {
            None => {
                let (att, jac) = self
                    .model
                    .attitude_jacobian(self.params, &scale_joints(c, &self.scale));
                // The chain rule through c·(1 + k).
                (att, jac.joints * d)
            }
            Some(p) => {
                let (att, j) = p.attitude_jacobian(c);
                // Columns of the joint zero errors are ∂/∂(actual joint); actual = c + Δ + k·c.
                (att, j.fixed_columns::<3>(2).into_owned() * d)
            }
        }
    }
}

/// The joints' scale errors [k_ψ, k_θ, k_φ] (plain ratios) of a calibration's
/// parameters, zero for a term it lacks: what
/// [`CompensationSettings::joint_scale`] and [`VerifySettings::joint_scale`] take.
///
/// ```
/// use dockcal::rig::{ParamEstimate, Parameters, TermEstimate};
/// use dockcal::terms::Term;
/// let mut p = Parameters::from_fn(|_| ParamEstimate { value_arcsec: 0.0, std_arcsec: None, fixed: false });
/// p.set_extra(Term::ScaleTheta, Some(TermEstimate { value: 200.0, std: None, fixed: false }));
/// assert_eq!(dockcal::compensate::joint_scale(&p), [0.0, 2e-4, 0.0]);
/// ```
pub fn joint_scale(p: &crate::rig::Parameters) -> [f64; 3] {
    use crate::terms::Term;
    let v = p.term_values();
    [Term::ScalePsi, Term::ScaleTheta, Term::ScalePhi].map(|t| v.get(t))
}

/// The command c·(1 + k): what the paper's model must be evaluated at for a rig
/// whose joints have the scale errors `k`.
fn scale_joints(c: &JointAngles, k: &[f64; 3]) -> JointAngles {
    JointAngles::new(
        c.psi * (1.0 + k[0]),
        c.theta * (1.0 + k[1]),
        c.phi * (1.0 + k[2]),
    )
}

/// The rotation angle (rad) between two attitudes, accurate for small angles.
///
/// ```
/// use dockcal::model::Attitude;
/// let a = dockcal::compensate::rotation_angle(&Attitude::new(0.0, 0.0, 1e-9), &Attitude::default());
/// assert!((a - 1e-9).abs() < 1e-15);
/// ```
pub fn rotation_angle(a: &Attitude, b: &Attitude) -> f64 {
    crate::model::rotation_distance(&a.rotation(), &b.rotation())
}

/// One solve's figures.
///
/// The fields are in alphabetical order, the order of the keys in the sidecars
/// written so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveRecord {
    /// Whether the step was accepted.
    pub accepted: bool,
    /// Clarabel's iterations.
    pub clarabel_iterations: u32,
    /// The exact (nonlinear) worst case at the program's solution (arcsec).
    pub exact_worst_arcsec: f64,
    /// SCP iteration.
    pub iteration: usize,
    /// Clarabel's solve time (s).
    pub solve_time_s: f64,
    /// Stage.
    pub stage: SolveStage,
    /// Clarabel's status.
    pub status: SolveStatus,
}

/// The result of a compensation.
#[derive(Debug, Clone)]
pub struct Compensation {
    /// The table.
    pub table: CompensationTable,
    /// The evaluation points (ψ, θ).
    pub evaluation: Grid2,
    /// The evaluation points' φ of a 3-D table (each with every (ψ, θ) of `evaluation`).
    pub evaluation_phi: Option<Vec<f64>>,
    /// Worst case at the evaluation points without compensation (arcsec; weighted axis or angle).
    pub worst_before_arcsec: f64,
    /// Worst case after the first stage (arcsec).
    pub worst_first_stage_arcsec: f64,
    /// Worst case with the final table (arcsec).
    pub worst_after_arcsec: f64,
    /// Each axis's worst |error| at the evaluation points without compensation (arcsec).
    pub axis_worst_before_arcsec: [f64; 3],
    /// Each axis's worst |error| after the first stage (arcsec).
    pub axis_worst_first_stage_arcsec: [f64; 3],
    /// Each axis's worst |error| with the final table (arcsec).
    pub axis_worst_after_arcsec: [f64; 3],
    /// Mean over points of the third stage's cost with the final table (arcsec): the mean
    /// weighted |axis error| (axis objective) or the mean rotation angle (angle objective).
    pub mean_after_arcsec: f64,
    /// The same mean without compensation (arcsec).
    pub mean_before_arcsec: f64,
    /// The worst case predicted by the last linearisation (arcsec).
    pub linearised_worst_arcsec: f64,
    /// Every solve.
    pub solves: Vec<SolveRecord>,
    /// Whether the worst case converged within the tolerance.
    pub converged: bool,
    /// Settings used.
    pub settings: CompensationSettings,
}

struct Context<'a> {
    chain: Chain<'a>,
    points: Vec<(JointAngles, Weights, Attitude)>,
    weights: [f64; 3],
    objective: Objective,
}

/// Points `density` times denser than the nodes `a`, nodes and ends included.
fn refine_1d(a: &[f64], density: usize) -> Vec<f64> {
    let mut v = Vec::with_capacity((a.len() - 1) * density + 1);
    for w in a.windows(2) {
        for s in 0..density {
            v.push(w[0] + (w[1] - w[0]) * s as f64 / density as f64);
        }
    }
    v.push(a[a.len() - 1]);
    v
}

impl<'a> Context<'a> {
    /// The evaluation points (at φ = `phi0`), their stencils over `nodes`, and the ideal attitudes.
    fn new(
        params: &'a RigParams,
        model: ModelKind,
        s: &CompensationSettings,
        nodes: &Grid2,
        evaluation: &Grid2,
        phi0: f64,
    ) -> Self {
        let pts: Vec<JointAngles> = evaluation
            .nodes()
            .map(|(p, t)| JointAngles::new(p, t, phi0))
            .collect();
        Self::over(
            params,
            model,
            s,
            &CompensationTable::zero(nodes.clone()),
            pts,
        )
    }

    /// The evaluation points of a table of `shape` ((ψ, θ) or 3-D), with the
    /// compensation's evaluation density: a (ψ, θ) table's at φ = `phi0` over `evaluation`,
    /// a 3-D table's over `evaluation` × its φ nodes refined.
    fn for_shape(
        params: &'a RigParams,
        model: ModelKind,
        s: &CompensationSettings,
        shape: &CompensationTable,
        evaluation: &Grid2,
        phi0: f64,
    ) -> Self {
        let Some(f) = shape.phi_nodes() else {
            return Self::new(params, model, s, shape.grid(), evaluation, phi0);
        };
        let fs = refine_1d(f, s.evaluation_density);
        let pts = evaluation
            .nodes()
            .flat_map(|(p, t)| fs.iter().map(move |&f| JointAngles::new(p, t, f)))
            .collect();
        Self::over(params, model, s, shape, pts)
    }

    /// The points `pts`, their weights over the nodes of `shape`, and the ideal attitudes.
    fn over(
        params: &'a RigParams,
        model: ModelKind,
        s: &CompensationSettings,
        shape: &CompensationTable,
        pts: Vec<JointAngles>,
    ) -> Self {
        let ideal = RigParams::ideal();
        let points = pts
            .into_iter()
            .map(|d| (d, shape.weights(&d), ModelKind::Exact.attitude(&ideal, &d)))
            .collect();
        Self {
            chain: Chain::new(params, model, s.joint_scale, s.mount),
            points,
            weights: s.axis_weights,
            objective: s.objective,
        }
    }

    fn interp(&self, u: &[[f64; 3]], s: &Weights) -> [f64; 3] {
        let mut o = [0.0; 3];
        for &(k, w) in s.as_slice() {
            for c in 0..3 {
                o[c] += w * u[k][c];
            }
        }
        o
    }

    /// The exact figures of the offsets `u` at the points.
    fn figures(&self, u: &[[f64; 3]]) -> Figures {
        self.figures_at(u, None)
    }

    /// The exact figures of the table (offsets `u`, φ table `phi`) over the φ slices
    /// ([`CompensationTable::phi_slices`]): the worst over the slices, the mean over
    /// all, and the errors slice after slice.
    fn figures_table(&self, u: &[[f64; 3]], phi: Option<&PhiTable>) -> Figures {
        let Some(pt) = phi else {
            return self.figures(u);
        };
        let slices: Vec<Figures> = pt
            .nodes()
            .iter()
            .zip(pt.values())
            .map(|(&f, &b)| self.figures_at(u, Some((f, b))))
            .collect();
        let n = slices.len() as f64;
        Figures {
            worst: slices.iter().fold(0.0f64, |m, f| m.max(f.worst)),
            mean: slices.iter().map(|f| f.mean).sum::<f64>() / n,
            axis_worst: std::array::from_fn(|a| {
                slices.iter().fold(0.0f64, |m, f| m.max(f.axis_worst[a]))
            }),
            errors: slices.into_iter().flat_map(|f| f.errors).collect(),
        }
    }

    /// The exact figures of the offsets `u` at the points, at the evaluation φ or at
    /// `slice` = (desired φ, φ-table shift).
    fn figures_at(&self, u: &[[f64; 3]], slice: Option<(f64, f64)>) -> Figures {
        let ideal = RigParams::ideal();
        let per: Vec<([f64; 3], f64, f64)> = self
            .points
            .par_iter()
            .map(|(s, st, desired)| {
                let o = self.interp(u, st);
                let (phi, shift, desired) = match slice {
                    None => (s.phi, 0.0, *desired),
                    Some((f, b)) => (
                        f,
                        b,
                        ModelKind::Exact.attitude(&ideal, &JointAngles::new(s.psi, s.theta, f)),
                    ),
                };
                let desired = &desired;
                let c = JointAngles::new(s.psi + o[0], s.theta + o[1], phi + o[2] + shift);
                let att = self.chain.attitude(&c);
                let e = att.minus(desired);
                let (bound, cost) = match self.objective {
                    Objective::Axis => {
                        let w: [f64; 3] = std::array::from_fn(|a| self.weights[a] * e[a].abs());
                        (
                            w.iter().fold(0.0f64, |a, &b| a.max(b)),
                            w.iter().sum::<f64>() / 3.0,
                        )
                    }
                    Objective::Angle => {
                        let a = rotation_angle(&att, desired);
                        (a, a)
                    }
                };
                (e, bound, cost)
            })
            .collect();
        let n = per.len().max(1) as f64;
        Figures {
            worst: per.iter().fold(0.0f64, |a, p| a.max(p.1)),
            mean: per.iter().map(|p| p.2).sum::<f64>() / n,
            axis_worst: std::array::from_fn(|a| {
                per.iter().fold(0.0f64, |m, p| m.max(p.0[a].abs()))
            }),
            errors: per.into_iter().map(|p| p.0).collect(),
        }
    }

    fn linearise(&self, u: &[[f64; 3]]) -> Vec<PointLin> {
        self.points
            .par_iter()
            .map(|(s, st, desired)| {
                let o = self.interp(u, st);
                let c = JointAngles::new(s.psi + o[0], s.theta + o[1], s.phi + o[2]);
                let (att, jac_c) = self.chain.attitude_jacobian(&c);
                let (sb, cb) = desired.pitch.sin_cos();
                let (sa, ca) = desired.roll.sin_cos();
                // δR·Rᵀ = [ω]× with ω = dβ·z + dα·Rz(β)x + dγ·Rz(β)Rx(α)y.
                let ex = Vector3::new(cb, sb, 0.0);
                let ey = Vector3::new(-sb * ca, cb * ca, sa);
                let rot = Matrix3::from_columns(&[ey, ex, Vector3::z()]);
                PointLin {
                    weights: *st,
                    e0: att.minus(desired),
                    jac: jac_c,
                    du0: o,
                    rot,
                }
            })
            .collect()
    }
}

/// The worst case and mean cost (arcsec) of any table at a compensation's
/// evaluation points, measured as the compensation measures its own: use it to
/// compare the convex table with the baseline.
///
/// ```
/// use dockcal::compensate::{evaluate_table, CompensationSettings, CompensationTable};
/// use dockcal::model::{ModelKind, RigParams};
/// let pr = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let s = CompensationSettings { grid_spacing_deg: 5.0, ..Default::default() };
/// let zero = CompensationTable::zero(s.node_grid(&pr.rig.envelope));
/// let (worst, _) = evaluate_table(&zero, &RigParams::from_arcsec(0.0, 0.0, 10.0, 0.0, 0.0), ModelKind::Exact, &pr.rig, &s);
/// // A 10″ ψ bias moves yaw by 10″/cos θ at ψ = 0: at most 10.15″ over 0–10°.
/// assert!(worst > 10.0 && worst < 10.3, "{worst}");
/// ```
pub fn evaluate_table(
    table: &CompensationTable,
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
    s: &CompensationSettings,
) -> (f64, f64) {
    let phi0 = rig.envelope.phi.lo;
    let ctx = if table.is_3d() {
        let evaluation = refine(table.grid(), s.evaluation_density);
        Context::for_shape(params, model, s, table, &evaluation, phi0)
    } else {
        let evaluation = refine(&s.node_grid(&rig.envelope), s.evaluation_density);
        Context::new(params, model, s, table.grid(), &evaluation, phi0)
    };
    let f = ctx.figures_table(table.offsets(), table.phi_table());
    (rad_to_arcsec(f.worst), rad_to_arcsec(f.mean))
}

/// Bounds of each node offset: joint range ∩ offset limit ∩ trust region. A 3-D
/// table's node (ψ, θ, φ) keeps its own command in range (the trilinear command's
/// extremes over a cell are at its nodes); a (ψ, θ) node's φ offset serves every φ of
/// the envelope.
fn node_bounds(
    nodes: &[(f64, f64, Option<f64>)],
    u: &[[f64; 3]],
    range: &JointBox,
    phi_env: &Interval,
    limit: f64,
    trust: f64,
) -> Result<(Vec<f64>, Vec<f64>), CompensateError> {
    let n = nodes.len();
    let (mut lo, mut hi) = (vec![0.0; 3 * n], vec![0.0; 3 * n]);
    for (k, &(p, t, f)) in nodes.iter().enumerate() {
        // φ: every desired φ in the envelope must stay in range: φ + dφ ∈ range.
        let per = [
            (range.psi.lo - p, range.psi.hi - p),
            (range.theta.lo - t, range.theta.hi - t),
            match f {
                Some(f) => (range.phi.lo - f, range.phi.hi - f),
                None => (range.phi.lo - phi_env.lo, range.phi.hi - phi_env.hi),
            },
        ];
        for (c, joint) in Joint::ALL.iter().enumerate() {
            debug_assert_eq!(joint.index(), c);
            let l = per[c].0.max(-limit).max(u[k][c] - trust);
            let h = per[c].1.min(limit).min(u[k][c] + trust);
            if l > h + 1e-15 {
                return Err(CompensateError::Infeasible {
                    node_deg: [p.to_degrees(), t.to_degrees()],
                    phi_deg: f.map(f64::to_degrees),
                    joint: *joint,
                    lo_deg: l.to_degrees(),
                    hi_deg: h.to_degrees(),
                });
            }
            lo[3 * k + c] = l.min(h);
            hi[3 * k + c] = h;
        }
    }
    Ok((lo, hi))
}

/// The φ table of the (ψ, θ) offsets `u`, given the exact pitch error `pitch` (rad) at
/// each evaluation point with no φ shift and, unless worse is allowed, the uncompensated
/// errors `before`.
///
/// The pitch error at a desired φ is `pitch + dφ(φ)`, the same shift at every (ψ, θ).
/// The target shift c is the one that centres the pitch errors (the lowest worst pitch),
/// moved into what keeps every axis no worse and the offset limit. At each φ the shift is
/// c clamped into what the joint range allows there, φ + dφ(ψ, θ) + dφ(φ) ∈ range at every
/// node: [lo − φ − min dφ(ψ, θ), hi − φ − max dφ(ψ, θ)], which holds 0 because the
/// (ψ, θ) offsets keep the whole envelope in range on their own. That clamp is piecewise
/// linear in φ with kinks where the range stops binding; the table's nodes are the
/// envelope's ends and those kinks, so linear interpolation gives it exactly: every
/// desired φ at which the shift c is reachable at every node gets it.
///
/// With a φ scale error k_φ the pitch error at a desired φ is
/// `pitch + k_φ·(φ − φ₀) + (1 + k_φ)·dφ(φ)` (φ₀ the envelope's low end, where
/// `pitch` was evaluated), so the target shift is c − k_φ·(φ − φ₀)/(1 + k_φ),
/// linear in φ; its kinks against the range move accordingly.
fn phi_table(
    u: &[[f64; 3]],
    pitch: &[f64],
    before: Option<&[[f64; 3]]>,
    rig: &Rig,
    limit: f64,
    kphi: f64,
) -> Result<PhiTable, CompensateError> {
    let span = |v: &mut dyn Iterator<Item = f64>| {
        v.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
            (l.min(x), h.max(x))
        })
    };
    let (amin, amax) = span(&mut u.iter().map(|o| o[2]));
    let (pmin, pmax) = span(&mut pitch.iter().copied());
    let mut c = -0.5 * (pmin + pmax);
    if let Some(b) = before {
        // |pitch_j + c| ≤ |before_j| + ε at every point, ε inside the promise.
        let eps = arcsec_to_rad(CAP_MARGIN_ARCSEC);
        let (lo, hi) = b
            .iter()
            .zip(pitch)
            .fold((f64::NEG_INFINITY, f64::INFINITY), |(lo, hi), (b, &p)| {
                (lo.max(-b[2].abs() - eps - p), hi.min(b[2].abs() + eps - p))
            });
        c = if lo <= hi { c.clamp(lo, hi) } else { 0.0 };
    }
    c = c.clamp(-limit - amin, limit - amax);
    let (range, env) = (rig.joint_range.phi, rig.envelope.phi);
    let slope = -kphi / (1.0 + kphi);
    let target = |f: f64| (c + slope * (f - env.lo)).clamp(-limit - amin, limit - amax);
    let at = |f: f64| {
        target(f).clamp(
            range.lo - f - amin,
            (range.hi - f - amax).max(range.lo - f - amin),
        )
    };
    let gap = 1e-9;
    let mut nodes = vec![env.lo];
    // Where c + slope·(f − φ₀) + f meets lo − amin or hi − amax; and where the
    // target meets the offset limit.
    let meet = |edge: f64| (edge - c + slope * env.lo) / (1.0 + slope);
    let mut kinks = vec![meet(range.lo - amin), meet(range.hi - amax)];
    if slope != 0.0 {
        kinks.push((-limit - amin - c) / slope + env.lo);
        kinks.push((limit - amax - c) / slope + env.lo);
    }
    for kink in kinks {
        if kink > env.lo + gap && kink < env.hi - gap && !nodes.contains(&kink) {
            nodes.push(kink);
        }
    }
    nodes.push(env.hi.max(env.lo + gap));
    nodes.sort_by(|a, b| a.total_cmp(b));
    let values = nodes.iter().map(|&f| at(f)).collect();
    PhiTable::new(nodes, values)
}

/// Finds the compensation table for a calibrated rig over a problem's envelope.
pub fn compensate(
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
    s: &CompensationSettings,
) -> Result<Compensation, CompensateError> {
    compensate_observed(params, model, rig, s, &mut |_| {})
}

/// Refuses parameters that are not a rig: not finite, or sin²δ₁ + sin²δ₂ ≥ 1.
fn check_params(params: &RigParams) -> Result<(), CompensateError> {
    let p = params.to_array();
    if p.iter().any(|v| !v.is_finite()) || p[0].sin().powi(2) + p[1].sin().powi(2) >= 1.0 {
        return Err(CompensateError::UnusableParams {
            arcsec: params.to_arcsec(),
        });
    }
    Ok(())
}

/// The largest |scale error| a compensation accepts (1 %: 10⁴ ppm).
pub const MAX_JOINT_SCALE: f64 = 0.01;

/// The largest |mount term| a compensation accepts (0.01 rad, about 34′).
pub const MAX_MOUNT: f64 = 0.01;

/// Refuses mount terms that are not finite or beyond [`MAX_MOUNT`].
fn check_mount(m: &[f64; 2]) -> Result<(), CompensateError> {
    if m.iter().any(|v| !v.is_finite() || v.abs() > MAX_MOUNT) {
        return Err(CompensateError::UnusableMount {
            arcsec: m.map(rad_to_arcsec),
        });
    }
    Ok(())
}

/// Refuses scale errors that are not finite or beyond [`MAX_JOINT_SCALE`].
fn check_scale(k: &[f64; 3]) -> Result<(), CompensateError> {
    if k.iter()
        .any(|v| !v.is_finite() || v.abs() > MAX_JOINT_SCALE)
    {
        return Err(CompensateError::UnusableScale {
            ppm: k.map(|v| v * 1e6),
        });
    }
    Ok(())
}

/// The exact figures of a set of offsets at the evaluation points (rad).
#[derive(Debug, Clone)]
struct Figures {
    /// The objective's worst case (weighted axis error or rotation angle).
    worst: f64,
    /// The mean of the third stage's cost.
    mean: f64,
    /// Each axis's worst |error|.
    axis_worst: [f64; 3],
    /// The errors [γ, α, β] at every point.
    errors: Vec<[f64; 3]>,
}

/// Where the sequential convex programming stands: the offsets, their figures and the trust region.
struct Iterate {
    u: Vec<[f64; 3]>,
    fig: Figures,
    trust: f64,
    lin_worst: f64,
    converged: bool,
}

/// How far beyond the uncompensated error an axis may go at a point (arcsec): the
/// promise (`NO_WORSE_ARCSEC`) less a margin for the linearisation.
const CAP_MARGIN_ARCSEC: f64 = 0.5 * NO_WORSE_ARCSEC;

/// The promise of [`CompensationSettings::allow_worse`] = false: per point and axis, the
/// compensated |error| exceeds the uncompensated one by at most this (arcsec).
pub const NO_WORSE_ARCSEC: f64 = 0.01;

/// The sequential convex programming: the problem's fixed parts, and the solves so far.
struct Scp<'a> {
    ctx: Context<'a>,
    /// The table's nodes (ψ, θ, φ of a 3-D table).
    nodes: Vec<(f64, f64, Option<f64>)>,
    edges: Vec<(usize, usize)>,
    /// The edges whose smoothness rows are in the programs (constraint generation).
    smooth_on: Vec<bool>,
    rig: &'a Rig,
    s: &'a CompensationSettings,
    progress: &'a mut dyn FnMut(&SolveRecord),
    solves: Vec<SolveRecord>,
    /// The uncompensated |error| per point and axis (rad); `None` with `allow_worse`.
    before: Option<Vec<[f64; 3]>>,
    /// The points whose no-axis-worse rows are in the programs. A program without a
    /// point's rows whose solution keeps the promise there is also the optimum with them,
    /// so rows are added only where a solution broke it (constraint generation).
    active: Vec<bool>,
}

impl Scp<'_> {
    /// The caps of the no-axis-worse rows around the current errors (arcsec): the
    /// uncompensated |error| plus the margin, or the current |error| if larger, so that
    /// the current offsets are always feasible.
    fn caps(&self, current: &[[f64; 3]]) -> Option<Vec<[f64; 3]>> {
        self.before.as_ref().map(|b| {
            b.iter()
                .zip(current)
                .zip(&self.active)
                .map(|((b, c), &on)| {
                    std::array::from_fn(|a| {
                        if on {
                            (rad_to_arcsec(b[a].abs()) + CAP_MARGIN_ARCSEC)
                                .max(rad_to_arcsec(c[a].abs()) + 1e-6)
                        } else {
                            f64::INFINITY
                        }
                    })
                })
                .collect()
        })
    }

    /// Adds the rows of the points where `errors` go beyond the caps; whether any were added.
    fn activate(&mut self, errors: &[[f64; 3]]) -> bool {
        let Some(b) = &self.before else {
            return false;
        };
        let lim = arcsec_to_rad(CAP_MARGIN_ARCSEC);
        let mut added = false;
        for ((b, e), on) in b.iter().zip(errors).zip(self.active.iter_mut()) {
            if !*on && (0..3).any(|a| e[a].abs() > b[a].abs() + lim) {
                *on = true;
                added = true;
            }
        }
        added
    }

    /// Solves a program, adding the no-axis-worse rows where its solution breaks them and
    /// solving again, until it keeps them (at most 8 rounds); returns the solution and its
    /// exact figures.
    fn solve_kept(
        &mut self,
        program: Program,
        it: &Iterate,
        trust: f64,
        iteration: usize,
    ) -> Result<(LpOutput, Figures), CompensateError> {
        let mut round = 0;
        loop {
            let out = self.solve(program, it, trust)?;
            let fig = self.ctx.figures(&out.u);
            round += 1;
            if round >= 8 || !self.activate(&fig.errors) {
                return Ok((out, fig));
            }
            self.record(iteration, &out, program.stage(), fig.worst, false);
        }
    }

    /// Whether the exact errors keep the no-axis-worse promise.
    fn keeps_promise(&self, errors: &[[f64; 3]]) -> bool {
        let lim = arcsec_to_rad(NO_WORSE_ARCSEC);
        self.before.as_ref().is_none_or(|b| {
            b.iter()
                .zip(errors)
                .all(|(b, e)| (0..3).all(|a| e[a].abs() <= b[a].abs() + lim))
        })
    }

    /// Solves one program around the iterate, within its trust region. The smoothness rows
    /// of an edge enter only once a solution broke its limit (constraint generation, like the
    /// no-axis-worse rows: a solution that keeps every edge's limit without the rows of some
    /// is the optimum with them all); the extra solves' iterations and time are added up.
    fn solve(
        &mut self,
        program: Program,
        it: &Iterate,
        trust: f64,
    ) -> Result<LpOutput, CompensateError> {
        let r = self.rig;
        let limit = self.s.offset_limit_deg.to_radians();
        let lin = self.ctx.linearise(&it.u);
        let caps = self.caps(&it.fig.errors);
        let (lo, hi) = node_bounds(
            &self.nodes,
            &it.u,
            &r.joint_range,
            &r.envelope.phi,
            limit,
            trust,
        )?;
        let smooth = self.s.smoothness_limit_deg.to_radians();
        let mut spent = (0u32, 0.0f64);
        loop {
            let edges: Vec<(usize, usize)> = self
                .edges
                .iter()
                .zip(&self.smooth_on)
                .filter(|e| *e.1)
                .map(|e| *e.0)
                .collect();
            let mut out = lp::solve(&LpInput {
                n_nodes: self.nodes.len(),
                points: &lin,
                lower: &lo,
                upper: &hi,
                edges: &edges,
                smooth,
                weights: self.s.axis_weights,
                objective: self.s.objective,
                program,
                max_iter: self.s.clarabel_max_iter,
                gap_tol: 1e-3 * self.s.tolerance_arcsec,
                caps: caps.as_deref(),
            })?;
            out.iterations += spent.0;
            out.solve_time += spent.1;
            let mut added = false;
            for (&(k1, k2), on) in self.edges.iter().zip(self.smooth_on.iter_mut()) {
                let broken =
                    (0..3).any(|c| (out.u[k1][c] - out.u[k2][c]).abs() > smooth * (1.0 + 1e-9));
                if !*on && broken {
                    *on = true;
                    added = true;
                }
            }
            if !added {
                return Ok(out);
            }
            spent = (out.iterations, out.solve_time);
        }
    }

    fn record(&mut self, iteration: usize, out: &LpOutput, stage: SolveStage, w: f64, ok: bool) {
        let rec = SolveRecord {
            accepted: ok,
            clarabel_iterations: out.iterations,
            exact_worst_arcsec: rad_to_arcsec(w),
            iteration,
            solve_time_s: out.solve_time,
            stage,
            status: out.status,
        };
        (self.progress)(&rec);
        self.solves.push(rec);
    }

    /// Stage 1: minimise the worst case, re-linearising with a trust region. A step is
    /// accepted when the exact model agrees it helps and keeps the promise; the stage ends
    /// when the worst case changes by less than the tolerance or the linearisation's
    /// prediction matches the exact worst case within it (then the next step could not
    /// gain more than the tolerance).
    fn first_stage(&mut self, it: &mut Iterate) -> Result<(), CompensateError> {
        let tol = arcsec_to_rad(self.s.tolerance_arcsec);
        for i in 1..=self.s.max_iterations {
            let (out, fig) = self.solve_kept(Program::Worst, it, it.trust, i)?;
            let accepted =
                fig.worst <= it.fig.worst + 1e-3 * tol && self.keeps_promise(&fig.errors);
            self.record(i, &out, SolveStage::Worst, fig.worst, accepted);
            if accepted {
                let change = it.fig.worst - fig.worst;
                let lin = arcsec_to_rad(out.objective);
                it.lin_worst = lin;
                // The next step could gain about the linearisation's miss: below the
                // tolerance, it would change the worst case by less than the tolerance.
                let agrees = (fig.worst - lin).abs() < tol;
                it.u = out.u;
                it.fig = fig;
                if change < tol || agrees {
                    it.converged = true;
                    break;
                }
            } else {
                it.trust /= 4.0;
                if it.trust < arcsec_to_rad(1e-4) {
                    it.converged = true;
                    break;
                }
            }
        }
        Ok(())
    }

    /// The worst case (arcsec) the later stages hold: the first stage's exact worst case
    /// (or the linearisation's value at the current offsets, if larger) plus a tenth of the
    /// tolerance, so that the current offsets are strictly feasible.
    fn hold(&self, it: &Iterate, first: f64) -> f64 {
        rad_to_arcsec(first.max(it.fig.worst)) + 0.1 * self.s.tolerance_arcsec
    }

    /// Stages 2 and 3: holding what the earlier stages reached (within a tenth of the
    /// tolerance), lower each axis's worst case, then the mean. A step is kept only if the
    /// exact figures hold within the tolerance and it improves its stage's goal.
    fn later_stages(&mut self, it: &mut Iterate, first: f64) -> Result<(), CompensateError> {
        let tol = arcsec_to_rad(self.s.tolerance_arcsec);
        let trust = it.trust.max(self.s.trust_region_deg.to_radians() / 4.0);
        let w = self.s.axis_weights;
        let axis_sum = |f: &Figures| (0..3).map(|a| w[a] * f.axis_worst[a]).sum::<f64>();
        // A stage whose goal is already within the tolerance of its lower bound (0) cannot
        // gain more than the tolerance: it is not solved (with the shipped joint range the
        // first stage usually leaves every axis below the tolerance).
        if it.fig.axis_worst.iter().any(|&e| e > tol) {
            let hold = self.hold(it, first);
            let (out, fig) = self.solve_kept(Program::AxisWorst { hold }, it, trust, 1)?;
            let ok = fig.worst <= first + tol
                && axis_sum(&fig) <= axis_sum(&it.fig)
                && self.keeps_promise(&fig.errors);
            self.record(1, &out, SolveStage::AxisWorst, fig.worst, ok);
            if ok {
                it.u = out.u;
                it.fig = fig;
            }
        }
        let held: [f64; 3] = it.fig.axis_worst;
        let axis_hold = held.map(|v| rad_to_arcsec(v) + 0.1 * self.s.tolerance_arcsec);
        for i in 1..=3 {
            if it.fig.mean <= tol {
                break;
            }
            let hold = self.hold(it, first);
            let (out, fig) =
                self.solve_kept(Program::Interior { hold, axis_hold }, it, trust, i)?;
            let ok = fig.worst <= first + tol
                && (0..3).all(|a| fig.axis_worst[a] <= held[a] + tol)
                && fig.mean <= it.fig.mean
                && self.keeps_promise(&fig.errors);
            self.record(i, &out, SolveStage::Interior, fig.worst, ok);
            if !ok {
                break;
            }
            let done = it.fig.mean - fig.mean < tol;
            it.u = out.u;
            it.fig = fig;
            if done {
                break;
            }
        }
        Ok(())
    }
}

/// [`compensate`], calling `progress` after every solve.
pub fn compensate_observed(
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
    s: &CompensationSettings,
    progress: &mut dyn FnMut(&SolveRecord),
) -> Result<Compensation, CompensateError> {
    s.validate()?;
    s.check_size(&rig.envelope)?;
    compensate_unchecked(params, model, rig, s, progress)
}

/// The compensation itself, for settings already checked.
fn compensate_unchecked(
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
    s: &CompensationSettings,
    progress: &mut dyn FnMut(&SolveRecord),
) -> Result<Compensation, CompensateError> {
    check_params(params)?;
    check_scale(&s.joint_scale)?;
    check_mount(&s.mount)?;
    let shape = s.table_shape(&rig.envelope);
    let nodes = shape.grid().clone();
    let evaluation = refine(&nodes, s.evaluation_density);
    let ctx = Context::for_shape(params, model, s, &shape, &evaluation, rig.envelope.phi.lo);
    let u = vec![[0.0; 3]; shape.offsets().len()];
    let fig0 = ctx.figures(&u);
    let before = (!s.allow_worse).then(|| fig0.errors.clone());
    let mut it = Iterate {
        u,
        fig: fig0.clone(),
        trust: s.trust_region_deg.to_radians(),
        lin_worst: fig0.worst,
        converged: false,
    };
    let edges = shape.neighbours();
    let mut scp = Scp {
        active: vec![false; ctx.points.len()],
        ctx,
        nodes: shape.nodes(),
        smooth_on: vec![false; edges.len()],
        edges,
        rig,
        s,
        progress,
        solves: Vec::new(),
        before,
    };
    scp.first_stage(&mut it)?;
    let first = it.fig.worst;
    let first_axis = it.fig.axis_worst;
    scp.later_stages(&mut it, first)?;
    let (table, fin) = finish_table(&scp, &shape, it.u.clone(), &it.fig)?;
    let solves = scp.solves;
    Ok(Compensation {
        evaluation_phi: table
            .phi_nodes()
            .map(|f| refine_1d(f, s.evaluation_density)),
        table,
        evaluation,
        worst_before_arcsec: rad_to_arcsec(fig0.worst),
        worst_first_stage_arcsec: rad_to_arcsec(first),
        worst_after_arcsec: rad_to_arcsec(fin.worst),
        axis_worst_before_arcsec: fig0.axis_worst.map(rad_to_arcsec),
        axis_worst_first_stage_arcsec: first_axis.map(rad_to_arcsec),
        axis_worst_after_arcsec: fin.axis_worst.map(rad_to_arcsec),
        mean_after_arcsec: rad_to_arcsec(fin.mean),
        mean_before_arcsec: rad_to_arcsec(fig0.mean),
        linearised_worst_arcsec: rad_to_arcsec(it.lin_worst),
        solves,
        converged: it.converged,
        settings: s.clone(),
    })
}

/// The table of the stages' offsets `u` on the nodes of `shape`, and its exact figures: a
/// 3-D table as it is (its φ offsets follow φ at its own nodes), a (ψ, θ) table with its φ
/// table made from the exact pitch errors `fig`.
fn finish_table(
    scp: &Scp<'_>,
    shape: &CompensationTable,
    u: Vec<[f64; 3]>,
    fig: &Figures,
) -> Result<(CompensationTable, Figures), CompensateError> {
    let nodes = shape.grid().clone();
    if let Some(f) = shape.phi_nodes() {
        let fin = scp.ctx.figures(&u);
        return Ok((CompensationTable::new_3d(nodes, f.to_vec(), u)?, fin));
    }
    let s = scp.s;
    let pitch: Vec<f64> = fig.errors.iter().map(|e| e[2]).collect();
    let phi = phi_table(
        &u,
        &pitch,
        scp.before.as_deref(),
        scp.rig,
        s.offset_limit_deg.to_radians(),
        s.joint_scale[2],
    )?;
    let fin = scp.ctx.figures_table(&u, Some(&phi));
    Ok((CompensationTable::new(nodes, u)?.with_phi_table(phi), fin))
}

/// The predicted error [γ, α, β] (rad) of the rig `params` at each node of `table`
/// (at φ = `phi`), commanded through the table.
///
/// ```
/// use dockcal::compensate::{predicted_node_errors, CompensationTable};
/// use dockcal::model::{ModelKind, RigParams};
/// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
/// // A 10″ ψ bias undone by a −10″ ψ offset everywhere.
/// let rig = RigParams::from_arcsec(0.0, 0.0, 10.0, 0.0, 0.0);
/// let t = CompensationTable::new(g, vec![[-rig.bias_psi, 0.0, 0.0]; 4]).unwrap();
/// let e = predicted_node_errors(&t, &rig, ModelKind::Exact, 0.0);
/// assert!(e.iter().flatten().all(|x| x.abs() < 1e-15));
/// ```
pub fn predicted_node_errors(
    table: &CompensationTable,
    params: &RigParams,
    model: ModelKind,
    phi: f64,
) -> Vec<[f64; 3]> {
    scaled_predicted_node_errors(table, params, &[0.0; 3], model, phi)
}

/// [`predicted_node_errors`] of a rig whose joints also have the scale errors `k`.
///
/// ```
/// use dockcal::compensate::{scaled_predicted_node_errors, CompensationTable};
/// use dockcal::model::{ModelKind, RigParams};
/// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
/// // A 100 ppm ψ scale error at ψ = 0.1 rad is about 10 µrad of yaw there (÷ cos θ).
/// let t = CompensationTable::zero(g);
/// let e = scaled_predicted_node_errors(&t, &RigParams::ideal(), &[1e-4, 0.0, 0.0], ModelKind::Exact, 0.0);
/// assert!(e[0].iter().all(|x| x.abs() < 1e-15));
/// assert!((e[3][0] - 1e-5 / 0.1f64.cos()).abs() < 1e-7, "{:?}", e[3]);
/// ```
pub fn scaled_predicted_node_errors(
    table: &CompensationTable,
    params: &RigParams,
    k: &[f64; 3],
    model: ModelKind,
    phi: f64,
) -> Vec<[f64; 3]> {
    mounted_predicted_node_errors(table, params, k, &[0.0; 2], model, phi)
}

/// [`scaled_predicted_node_errors`] of a rig also seen through the instrument's mounting
/// `mount` ([`mounted_attitude_error`]); a 3-D table's nodes are at their own φ.
///
/// ```
/// use dockcal::compensate::{mounted_predicted_node_errors, CompensationTable};
/// use dockcal::model::{ModelKind, RigParams};
/// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
/// let t = CompensationTable::new_3d(g, vec![0.0, 0.1], vec![[0.0; 3]; 8]).unwrap();
/// let e = mounted_predicted_node_errors(&t, &RigParams::ideal(), &[0.0; 3], &[1e-4, 0.0], ModelKind::Exact, 0.0);
/// // Roll mount_x·cos φ: at the φ = 0 node 1e-4, at the φ = 0.1 node 1e-4·cos 0.1 (to first order).
/// assert_eq!(e.len(), 8);
/// assert!((e[0][1] - 1e-4).abs() < 1e-8 && (e[1][1] - 1e-4 * 0.1f64.cos()).abs() < 1e-7, "{e:?}");
/// ```
pub fn mounted_predicted_node_errors(
    table: &CompensationTable,
    params: &RigParams,
    k: &[f64; 3],
    mount: &[f64; 2],
    model: ModelKind,
    phi: f64,
) -> Vec<[f64; 3]> {
    table
        .nodes()
        .into_iter()
        .map(|(p, t, f)| {
            let d = JointAngles::new(p, t, f.unwrap_or(phi));
            mounted_attitude_error(model, params, k, mount, &table.command(&d), &d)
        })
        .collect()
}

/// The Newton baseline, measured as a compensation measures its own table.
#[derive(Debug, Clone, PartialEq)]
pub struct Baseline {
    /// The baseline's table.
    pub table: CompensationTable,
    /// Nodes whose command was clipped into the joint range.
    pub clipped: usize,
    /// Its worst case at the evaluation points (arcsec; weighted axis or angle).
    pub worst_arcsec: f64,
    /// Its mean cost at the evaluation points (arcsec).
    pub mean_arcsec: f64,
    /// Where it breaks the joint range, the offset limit or the smoothness limit.
    pub notes: Vec<String>,
}

/// The Newton baseline on a compensation's nodes, for comparison with its table.
///
/// ```
/// use dockcal::compensate::{baseline, compensate, CompensationSettings};
/// use dockcal::model::{ModelKind, RigParams};
/// let pr = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let s = CompensationSettings { grid_spacing_deg: 5.0, ..Default::default() };
/// let c = compensate(&rig, ModelKind::Exact, &pr.rig, &s).unwrap();
/// let b = baseline(&c, &rig, ModelKind::Exact, &pr.rig).unwrap();
/// // With room to spare in the joint range nothing is clipped, and the convex table is no worse.
/// assert!(b.clipped == 0 && b.notes.is_empty());
/// assert!(c.worst_after_arcsec <= b.worst_arcsec + 1e-3);
/// ```
pub fn baseline(
    c: &Compensation,
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
) -> Result<Baseline, CompensateError> {
    let s = &c.settings;
    let chain = Chain::new(params, model, s.joint_scale, s.mount);
    let (table, clipped) = newton_chain(&chain, &c.table, &rig.joint_range, &rig.envelope.phi)?;
    let (worst_arcsec, mean_arcsec) = evaluate_table(&table, params, model, rig, s);
    let mut notes = Vec::new();
    if clipped > 0 {
        notes.push(format!(
            "the baseline was clipped into the joint range at {clipped} nodes"
        ));
    }
    if table.max_abs_offset() > s.offset_limit_deg.to_radians() {
        notes.push(format!(
            "the baseline breaks the offset limit: {:.6} deg > {} deg",
            table.max_abs_offset().to_degrees(),
            s.offset_limit_deg
        ));
    }
    if table.max_step() > s.smoothness_limit_deg.to_radians() {
        notes.push(format!(
            "the baseline breaks the smoothness limit: {:.6} deg > {} deg",
            table.max_step().to_degrees(),
            s.smoothness_limit_deg
        ));
    }
    Ok(Baseline {
        table,
        clipped,
        worst_arcsec,
        mean_arcsec,
        notes,
    })
}

/// The baseline: at each node, Newton's method inverts the calibrated chain
/// (command c with attitude(c) = ideal attitude(s)), then the command is
/// clipped into the joint range. Returns the table and how many nodes were clipped;
/// an error when the rig gives offsets that are not finite.
///
/// ```
/// use dockcal::compensate::newton_baseline;
/// use dockcal::grid::Grid2;
/// use dockcal::rig::{Interval, JointBox};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let g = Grid2::new(vec![0.05, 0.1], vec![0.05, 0.1]).unwrap();
/// let iv = Interval { lo: -0.1, hi: 0.3 };
/// let (t, clipped) = newton_baseline(&rig, ModelKind::Exact, &g, &JointBox { psi: iv, theta: iv, phi: iv }, &Interval { lo: 0.0, hi: 0.1 }).unwrap();
/// assert_eq!(clipped, 0);
/// let d = JointAngles::new(0.1, 0.1, 0.0);
/// let e = dockcal::compensate::attitude_error(ModelKind::Exact, &rig, &t.command(&d), &d);
/// assert!(e.iter().all(|x| x.abs() < 1e-12));
/// ```
pub fn newton_baseline(
    params: &RigParams,
    model: ModelKind,
    nodes: &Grid2,
    range: &JointBox,
    phi_env: &Interval,
) -> Result<(CompensationTable, usize), CompensateError> {
    let chain = Chain::new(params, model, [0.0; 3], [0.0; 2]);
    newton_chain(
        &chain,
        &CompensationTable::zero(nodes.clone()),
        range,
        phi_env,
    )
}

/// [`newton_baseline`] of the rig `chain` on the nodes of `shape` ((ψ, θ) or 3-D).
fn newton_chain(
    chain: &Chain<'_>,
    shape: &CompensationTable,
    range: &JointBox,
    phi_env: &Interval,
) -> Result<(CompensationTable, usize), CompensateError> {
    let ideal = RigParams::ideal();
    let results: Vec<([f64; 3], bool)> = shape
        .nodes()
        .par_iter()
        .map(|&(p, t, f)| {
            let phi = f.unwrap_or(phi_env.lo);
            let d = JointAngles::new(p, t, phi);
            let target = ModelKind::Exact.attitude(&ideal, &d);
            let mut c = d;
            for _ in 0..20 {
                let (att, jac) = chain.attitude_jacobian(&c);
                let r = att.minus(&target);
                let step = jac
                    .lu()
                    .solve(&Vector3::new(r[0], r[1], r[2]))
                    .unwrap_or_else(Vector3::zeros);
                c = JointAngles::new(c.psi - step[0], c.theta - step[1], c.phi - step[2]);
                if step.amax() < 1e-15 {
                    break;
                }
            }
            let clip = |x: f64, iv: &Interval| x.clamp(iv.lo, iv.hi);
            // The φ offset of a (ψ, θ) node serves every desired φ in the envelope: keep both
            // ends in range; a 3-D node's serves its own φ.
            let dphi = match f {
                None => (c.phi - phi).clamp(range.phi.lo - phi_env.lo, range.phi.hi - phi_env.hi),
                Some(_) => clip(c.phi, &range.phi) - phi,
            };
            let cc = JointAngles::new(
                clip(c.psi, &range.psi),
                clip(c.theta, &range.theta),
                phi + dphi,
            );
            let clipped = cc != c;
            ([cc.psi - p, cc.theta - t, dphi], clipped)
        })
        .collect();
    let clipped = results.iter().filter(|r| r.1).count();
    let offsets = results.into_iter().map(|r| r.0).collect();
    let table = match shape.phi_nodes() {
        Some(f) => CompensationTable::new_3d(shape.grid().clone(), f.to_vec(), offsets)?,
        None => CompensationTable::new(shape.grid().clone(), offsets)?,
    };
    Ok((table, clipped))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The linearisation's Jacobian with scale terms against central finite
    /// differences of the exact error (the chain rule through c·(1 + k)).
    #[test]
    fn scaled_jacobian_matches_finite_differences() {
        let params = RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0);
        let s = CompensationSettings {
            joint_scale: [3e-3, -4e-3, 5e-3],
            ..Default::default()
        };
        let nodes = Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
        let eval = Grid2::new(vec![0.02, 0.07], vec![0.04, 0.13]).unwrap();
        let ctx = Context::new(&params, ModelKind::Exact, &s, &nodes, &eval, 0.15);
        let u = vec![[1e-3, -2e-3, 3e-3]; 4];
        let lin = ctx.linearise(&u);
        let (d, _, _) = ctx.points[3];
        let err = |o: [f64; 3]| {
            let c = JointAngles::new(d.psi + o[0], d.theta + o[1], d.phi + o[2]);
            scaled_attitude_error(ModelKind::Exact, &params, &s.joint_scale, &c, &d)
        };
        assert!(
            (0..3).all(|a| (lin[3].e0[a] - err(u[0])[a]).abs() < 1e-15),
            "the error at the point"
        );
        let h = 1e-6;
        for j in 0..3 {
            let (mut p, mut m) = (u[0], u[0]);
            p[j] += h;
            m[j] -= h;
            let (ep, em) = (err(p), err(m));
            for a in 0..3 {
                let fd = (ep[a] - em[a]) / (2.0 * h);
                assert!(
                    (lin[3].jac[(a, j)] - fd).abs() < 1e-7,
                    "d e{a}/d u{j}: {} vs {fd}",
                    lin[3].jac[(a, j)]
                );
            }
        }
    }
}
