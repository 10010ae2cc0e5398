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
pub mod table;
pub mod verify;

pub use table::{check_table, CompensationTable, TableLimits, TableSidecar};
pub use verify::{verify, AxisStats, Verification, VerifySettings};

use crate::grid::Grid2;
use crate::model::{arcsec_to_rad, rad_to_arcsec, Attitude, JointAngles, ModelKind, RigParams};
use crate::rig::Rig;
use crate::rig::{Interval, JointBox};
use lp::{LpInput, PointLin, Stage};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// What the compensation minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// The weighted worst per-axis error (an LP).
    #[default]
    Axis,
    /// The worst rotation angle between actual and desired attitude (an SOCP).
    Angle,
}

impl fmt::Display for Objective {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Objective::Axis => "axis",
            Objective::Angle => "angle",
        })
    }
}

impl FromStr for Objective {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "axis" => Ok(Objective::Axis),
            "angle" => Ok(Objective::Angle),
            _ => Err(format!("unknown objective `{s}` (expected axis or angle)")),
        }
    }
}

/// Settings of a compensation, with sane defaults. Problem files set them in `[compensation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompensationSettings {
    /// Node spacing over the envelope (deg); rounded so the nodes span it exactly.
    pub grid_spacing_deg: f64,
    /// Evaluation points per node interval (≥ 2), edges included.
    pub evaluation_density: usize,
    /// Verification points per node interval (≥ 4).
    pub verification_density: usize,
    /// Largest |offset| on any joint (deg).
    pub offset_limit_deg: f64,
    /// Largest difference of an offset between neighbouring nodes (deg).
    pub smoothness_limit_deg: f64,
    /// Weights of the yaw, roll and pitch errors (axis objective).
    pub axis_weights: [f64; 3],
    /// What to minimise.
    pub objective: Objective,
    /// Initial trust region on the offsets' change per step (deg).
    pub trust_region_deg: f64,
    /// Sequential convex programming iterations at most.
    pub max_iterations: usize,
    /// Stop when the worst case changes by less than this (arcsec).
    pub tolerance_arcsec: f64,
    /// Clarabel's iteration limit per solve.
    pub clarabel_max_iter: u32,
    /// Parameter samples for the 95 % confidence bound in verification.
    pub confidence_samples: usize,
}

impl Default for CompensationSettings {
    fn default() -> Self {
        Self {
            grid_spacing_deg: 0.5,
            evaluation_density: 2,
            verification_density: 4,
            offset_limit_deg: 0.5,
            smoothness_limit_deg: 0.05,
            axis_weights: [1.0; 3],
            objective: Objective::Axis,
            trust_region_deg: 0.05,
            max_iterations: 20,
            tolerance_arcsec: 1e-3,
            clarabel_max_iter: 200,
            confidence_samples: 200,
        }
    }
}

impl CompensationSettings {
    /// Checks every setting; the message names the setting and its allowed range.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |n: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("compensation.{n} = {v} must be positive"))
            }
        };
        pos("grid_spacing_deg", self.grid_spacing_deg)?;
        pos("offset_limit_deg", self.offset_limit_deg)?;
        pos("smoothness_limit_deg", self.smoothness_limit_deg)?;
        pos("trust_region_deg", self.trust_region_deg)?;
        pos("tolerance_arcsec", self.tolerance_arcsec)?;
        if self.evaluation_density < 2 {
            return Err(format!(
                "compensation.evaluation_density = {} must be at least 2",
                self.evaluation_density
            ));
        }
        if self.verification_density < 4 {
            return Err(format!(
                "compensation.verification_density = {} must be at least 4",
                self.verification_density
            ));
        }
        if self
            .axis_weights
            .iter()
            .any(|w| !(w.is_finite() && *w > 0.0))
        {
            return Err("compensation.axis_weights must be three positive numbers".into());
        }
        if self.max_iterations == 0 || self.clarabel_max_iter == 0 {
            return Err(
                "compensation.max_iterations and clarabel_max_iter must be at least 1".into(),
            );
        }
        if self.confidence_samples < 20 {
            return Err("compensation.confidence_samples must be at least 20".into());
        }
        Ok(())
    }

    /// The node grid over an envelope.
    pub fn node_grid(&self, envelope: &JointBox) -> Grid2 {
        let n = |iv: &Interval| {
            (((iv.hi - iv.lo).to_degrees() / self.grid_spacing_deg).ceil() as usize).max(1) + 1
        };
        Grid2::new(
            envelope.psi.linspace(n(&envelope.psi)),
            envelope.theta.linspace(n(&envelope.theta)),
        )
        .expect("a validated envelope spans a non-empty interval")
    }
}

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
    Grid2::new(r(&grid.xs()), r(&grid.ys())).expect("a refinement of a valid grid is valid")
}

/// What can stop a compensation.
#[derive(Debug, thiserror::Error)]
pub enum CompensateError {
    /// Bad settings.
    #[error("compensation settings: {0}")]
    Settings(String),
    /// Constraints that cannot all hold, found before any solve.
    #[error("infeasible constraints ({family}): {detail}")]
    Infeasible {
        /// The family of constraints.
        family: String,
        /// Where and why.
        detail: String,
    },
    /// Clarabel did not solve a program.
    #[error("Clarabel failed in the {stage}: status {status}; {family}")]
    Solver {
        /// Which stage.
        stage: &'static str,
        /// Clarabel's status.
        status: String,
        /// The constraints at fault, where known.
        family: String,
    },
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
    model
        .attitude(params, cmd)
        .minus(&ModelKind::Exact.attitude(&RigParams::ideal(), desired))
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
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SolveRecord {
    /// Stage.
    pub stage: String,
    /// SCP iteration.
    pub iteration: usize,
    /// Clarabel's status.
    pub status: String,
    /// Clarabel's iterations.
    pub clarabel_iterations: u32,
    /// Clarabel's solve time (s).
    pub solve_time_s: f64,
    /// The exact (nonlinear) worst case at the program's solution (arcsec).
    pub exact_worst_arcsec: f64,
    /// Whether the step was accepted.
    pub accepted: bool,
}

/// The result of a compensation.
#[derive(Debug, Clone)]
pub struct Compensation {
    /// The table.
    pub table: CompensationTable,
    /// The evaluation points.
    pub evaluation: Grid2,
    /// Worst case at the evaluation points without compensation (arcsec; weighted axis or angle).
    pub worst_before_arcsec: f64,
    /// Worst case after the first stage (arcsec).
    pub worst_first_stage_arcsec: f64,
    /// Worst case with the final table (arcsec).
    pub worst_after_arcsec: f64,
    /// Mean over points of the second stage's cost with the final table (arcsec): the mean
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
    params: &'a RigParams,
    model: ModelKind,
    points: Vec<(JointAngles, crate::grid::Stencil, Attitude)>,
    weights: [f64; 3],
    objective: Objective,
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
        let ideal = RigParams::ideal();
        let points = evaluation
            .nodes()
            .map(|(p, t)| {
                let d = JointAngles::new(p, t, phi0);
                (
                    d,
                    nodes.stencil(p, t),
                    ModelKind::Exact.attitude(&ideal, &d),
                )
            })
            .collect();
        Self {
            params,
            model,
            points,
            weights: s.axis_weights,
            objective: s.objective,
        }
    }

    fn interp(&self, u: &[[f64; 3]], s: &crate::grid::Stencil) -> [f64; 3] {
        let mut o = [0.0; 3];
        for &(k, w) in s {
            for c in 0..3 {
                o[c] += w * u[k][c];
            }
        }
        o
    }

    /// Per point: (bound, cost) in rad. The bound is the weighted worst axis error (axis
    /// objective) or the rotation angle (angle objective); the cost is what the second
    /// stage minimises: the mean of the weighted |axis errors|, or the angle.
    fn point_errors(&self, u: &[[f64; 3]]) -> Vec<(f64, f64)> {
        self.points
            .par_iter()
            .map(|(s, st, desired)| {
                let o = self.interp(u, st);
                let c = JointAngles::new(s.psi + o[0], s.theta + o[1], s.phi + o[2]);
                let att = self.model.attitude(self.params, &c);
                match self.objective {
                    Objective::Axis => {
                        let e = att.minus(desired);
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
                }
            })
            .collect()
    }

    /// (worst bound, mean cost) over the points, rad.
    fn worst(&self, u: &[[f64; 3]]) -> (f64, f64) {
        let e = self.point_errors(u);
        let w = e.iter().fold(0.0f64, |a, b| a.max(b.0));
        (w, e.iter().map(|x| x.1).sum::<f64>() / e.len() as f64)
    }

    fn linearise(&self, u: &[[f64; 3]]) -> Vec<PointLin> {
        self.points
            .par_iter()
            .map(|(s, st, desired)| {
                let o = self.interp(u, st);
                let c = JointAngles::new(s.psi + o[0], s.theta + o[1], s.phi + o[2]);
                let (att, jac) = self.model.attitude_jacobian(self.params, &c);
                let (sb, cb) = desired.pitch.sin_cos();
                let (sa, ca) = desired.roll.sin_cos();
                // δR·Rᵀ = [ω]× with ω = dβ·z + dα·Rz(β)x + dγ·Rz(β)Rx(α)y.
                let ex = Vector3::new(cb, sb, 0.0);
                let ey = Vector3::new(-sb * ca, cb * ca, sa);
                let rot = Matrix3::from_columns(&[ey, ex, Vector3::z()]);
                PointLin {
                    stencil: *st,
                    e0: att.minus(desired),
                    jac: jac.joints,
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
    let evaluation = refine(&s.node_grid(&rig.envelope), s.evaluation_density);
    let phi0 = rig.envelope.phi.lo;
    let ctx = Context::new(params, model, s, &table.grid, &evaluation, phi0);
    let (w, m) = ctx.worst(&table.offsets);
    (rad_to_arcsec(w), rad_to_arcsec(m))
}

/// Bounds of each node offset: joint range ∩ offset limit ∩ trust region.
fn node_bounds(
    nodes: &Grid2,
    u: &[[f64; 3]],
    range: &JointBox,
    phi_env: &Interval,
    limit: f64,
    trust: f64,
) -> Result<(Vec<f64>, Vec<f64>), CompensateError> {
    let n = nodes.len();
    let (mut lo, mut hi) = (vec![0.0; 3 * n], vec![0.0; 3 * n]);
    for (k, (p, t)) in nodes.nodes().enumerate() {
        // φ: every desired φ in the envelope must stay in range: φ + dφ ∈ range.
        let per = [
            (range.psi.lo - p, range.psi.hi - p),
            (range.theta.lo - t, range.theta.hi - t),
            (range.phi.lo - phi_env.lo, range.phi.hi - phi_env.hi),
        ];
        for c in 0..3 {
            let l = per[c].0.max(-limit).max(u[k][c] - trust);
            let h = per[c].1.min(limit).min(u[k][c] + trust);
            if l > h + 1e-15 {
                return Err(CompensateError::Infeasible {
                    family: "joint range and offset limit".into(),
                    detail: format!(
                        "at node ({:.4}, {:.4}) deg the {} offset must lie in [{:.6}, {:.6}] deg",
                        p.to_degrees(),
                        t.to_degrees(),
                        ["psi", "theta", "phi"][c],
                        l.to_degrees(),
                        h.to_degrees()
                    ),
                });
            }
            lo[3 * k + c] = l.min(h);
            hi[3 * k + c] = h;
        }
    }
    Ok((lo, hi))
}

fn edges(g: &Grid2) -> Vec<(usize, usize)> {
    let (nx, ny) = (g.xs().len(), g.ys().len());
    let mut e = Vec::new();
    for i in 0..nx {
        for j in 0..ny {
            if i + 1 < nx {
                e.push((g.index(i, j), g.index(i + 1, j)));
            }
            if j + 1 < ny {
                e.push((g.index(i, j), g.index(i, j + 1)));
            }
        }
    }
    e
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

/// [`compensate`], calling `progress` after every solve.
pub fn compensate_observed(
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
    s: &CompensationSettings,
    progress: &mut dyn FnMut(&SolveRecord),
) -> Result<Compensation, CompensateError> {
    s.validate().map_err(CompensateError::Settings)?;
    let p = params.to_array();
    if p.iter().any(|v| !v.is_finite()) || p[0].sin().powi(2) + p[1].sin().powi(2) >= 1.0 {
        return Err(CompensateError::Settings(format!(
            "the calibrated parameters {:?} (arcsec) are not a usable rig",
            params.to_arcsec()
        )));
    }
    let nodes = s.node_grid(&rig.envelope);
    let evaluation = refine(&nodes, s.evaluation_density);
    let phi0 = rig.envelope.phi.lo;
    let ctx = Context::new(params, model, s, &nodes, &evaluation, phi0);
    let edges = edges(&nodes);
    let limit = s.offset_limit_deg.to_radians();
    let smooth = s.smoothness_limit_deg.to_radians();
    let tol = arcsec_to_rad(s.tolerance_arcsec);

    let mut u = vec![[0.0; 3]; nodes.len()];
    let (before, mean_before) = ctx.worst(&u);
    let mut worst = before;
    let mut trust = s.trust_region_deg.to_radians();
    let mut solves = Vec::new();
    let mut converged = false;
    let mut lin_worst = before;
    let run = |stage: Stage,
               u: &[[f64; 3]],
               trust: f64,
               lin: &[PointLin]|
     -> Result<lp::LpOutput, CompensateError> {
        let (lo, hi) = node_bounds(&nodes, u, &rig.joint_range, &rig.envelope.phi, limit, trust)?;
        lp::solve(&LpInput {
            n_nodes: nodes.len(),
            points: lin,
            lower: &lo,
            upper: &hi,
            edges: &edges,
            smooth,
            weights: s.axis_weights,
            objective: s.objective,
            stage,
            max_iter: s.clarabel_max_iter,
        })
    };

    let mut record = |solves: &mut Vec<SolveRecord>,
                      stage: &str,
                      iteration: usize,
                      out: &lp::LpOutput,
                      w: f64,
                      accepted: bool| {
        let rec = SolveRecord {
            stage: stage.into(),
            iteration,
            status: format!("{:?}", out.status),
            clarabel_iterations: out.iterations,
            solve_time_s: out.solve_time,
            exact_worst_arcsec: rad_to_arcsec(w),
            accepted,
        };
        progress(&rec);
        solves.push(rec);
    };

    // Stage 1: minimise the worst case, re-linearising with a trust region.
    for it in 1..=s.max_iterations {
        let lin = ctx.linearise(&u);
        let out = run(Stage::Worst, &u, trust, &lin)?;
        let (w_new, _) = ctx.worst(&out.u);
        let accepted = w_new <= worst + 1e-3 * tol;
        record(&mut solves, "worst case", it, &out, w_new, accepted);
        if accepted {
            let change = worst - w_new;
            u = out.u;
            worst = w_new;
            lin_worst = arcsec_to_rad(out.objective);
            if change < tol {
                converged = true;
                break;
            }
        } else {
            trust /= 4.0;
            if trust < arcsec_to_rad(1e-4) {
                converged = true;
                break;
            }
        }
    }
    let first_stage = worst;

    // Stage 2: hold the worst case, minimise the per-point bounds; accept only if the
    // exact worst case holds within the tolerance.
    let (_, mut mean) = ctx.worst(&u);
    for it in 1..=3 {
        let lin = ctx.linearise(&u);
        // Hold the worst case within a tenth of the tolerance: the interior gets that much room.
        let hold = rad_to_arcsec(first_stage) + 0.1 * s.tolerance_arcsec;
        let out = run(
            Stage::Interior { hold },
            &u,
            trust.max(s.trust_region_deg.to_radians() / 4.0),
            &lin,
        )?;
        let (w_new, m_new) = ctx.worst(&out.u);
        let accepted = w_new <= first_stage + tol && m_new <= mean;
        record(&mut solves, "interior", it, &out, w_new, accepted);
        if !accepted {
            break;
        }
        let done = mean - m_new < tol;
        u = out.u;
        worst = w_new;
        mean = m_new;
        if done {
            break;
        }
    }
    let table = CompensationTable::new(nodes.clone(), u).map_err(CompensateError::Settings)?;
    Ok(Compensation {
        table,
        evaluation,
        worst_before_arcsec: rad_to_arcsec(before),
        worst_first_stage_arcsec: rad_to_arcsec(first_stage),
        worst_after_arcsec: rad_to_arcsec(worst),
        mean_after_arcsec: rad_to_arcsec(mean),
        mean_before_arcsec: rad_to_arcsec(mean_before),
        linearised_worst_arcsec: rad_to_arcsec(lin_worst),
        solves,
        converged,
        settings: s.clone(),
    })
}

/// The baseline: at each node, Newton's method inverts the calibrated chain
/// (command c with attitude(c) = ideal attitude(s)), then the command is
/// clipped into the joint range. Returns the table and how many nodes were clipped.
///
/// ```
/// use dockcal::compensate::newton_baseline;
/// use dockcal::grid::Grid2;
/// use dockcal::rig::{Interval, JointBox};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let g = Grid2::new(vec![0.05, 0.1], vec![0.05, 0.1]).unwrap();
/// let iv = Interval { lo: -0.1, hi: 0.3 };
/// let (t, clipped) = newton_baseline(&rig, ModelKind::Exact, &g, &JointBox { psi: iv, theta: iv, phi: iv }, &Interval { lo: 0.0, hi: 0.1 });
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
) -> (CompensationTable, usize) {
    let phi = phi_env.lo;
    let ideal = RigParams::ideal();
    let results: Vec<([f64; 3], bool)> = nodes
        .nodes()
        .collect::<Vec<_>>()
        .par_iter()
        .map(|&(p, t)| {
            let d = JointAngles::new(p, t, phi);
            let target = ModelKind::Exact.attitude(&ideal, &d);
            let mut c = d;
            for _ in 0..20 {
                let (att, jac) = model.attitude_jacobian(params, &c);
                let r = att.minus(&target);
                let step = jac
                    .joints
                    .lu()
                    .solve(&Vector3::new(r[0], r[1], r[2]))
                    .unwrap_or_else(Vector3::zeros);
                c = JointAngles::new(c.psi - step[0], c.theta - step[1], c.phi - step[2]);
                if step.amax() < 1e-15 {
                    break;
                }
            }
            let clip = |x: f64, iv: &Interval| x.clamp(iv.lo, iv.hi);
            // The φ offset serves every desired φ in the envelope: keep both ends in range.
            let dphi = (c.phi - phi).clamp(range.phi.lo - phi_env.lo, range.phi.hi - phi_env.hi);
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
    let table = CompensationTable {
        grid: nodes.clone(),
        offsets: results.into_iter().map(|r| r.0).collect(),
    };
    (table, clipped)
}
