//! The evaluation points of a compensation and the exact figures of a table there:
//! the worst case, the mean cost and each axis's worst error, and the linearisation
//! the convex programs are built on.

use super::error_model::{rotation_angle, ErrorModel};
use super::lp::PointLin;
use super::settings::{CompensationSettings, Objective};
use super::table::{CompensationTable, PhiTable, Weights};
use crate::grid::Grid2;
use crate::model::{rad_to_arcsec, Attitude, JointAngles, ModelKind, RigParams};
use crate::rig::Rig;
use crate::terms::PreparedChain;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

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

/// Points `density` times denser than the nodes `a`, nodes and ends included.
pub(crate) fn refine_1d(a: &[f64], density: usize) -> Vec<f64> {
    let mut v = Vec::with_capacity((a.len() - 1) * density + 1);
    for w in a.windows(2) {
        for s in 0..density {
            v.push(w[0] + (w[1] - w[0]) * s as f64 / density as f64);
        }
    }
    v.push(a[a.len() - 1]);
    v
}

/// The exact figures of a set of offsets at the evaluation points (rad).
#[derive(Debug, Clone)]
pub(super) struct Figures {
    /// The objective's worst case (weighted axis error or rotation angle).
    pub(super) worst: f64,
    /// The mean of the third stage's cost.
    pub(super) mean: f64,
    /// Each axis's worst |error|.
    pub(super) axis_worst: [f64; 3],
    /// The errors [γ, α, β] at every point.
    pub(super) errors: Vec<[f64; 3]>,
}

pub(super) struct Context {
    chain: PreparedChain,
    pub(super) points: Vec<(JointAngles, Weights, Attitude)>,
    weights: [f64; 3],
    objective: Objective,
}

impl Context {
    /// The evaluation points (at φ = `phi0`), their stencils over `nodes`, and the ideal attitudes.
    pub(super) fn new(
        rig: &ErrorModel,
        s: &CompensationSettings,
        nodes: &Grid2,
        evaluation: &Grid2,
        phi0: f64,
    ) -> Self {
        let pts: Vec<JointAngles> = evaluation
            .nodes()
            .map(|(p, t)| JointAngles::new(p, t, phi0))
            .collect();
        Self::over(rig, s, &CompensationTable::zero(nodes.clone()), pts)
    }

    /// The evaluation points of a table of `shape` ((ψ, θ) or 3-D), with the
    /// compensation's evaluation density: a (ψ, θ) table's at φ = `phi0` over `evaluation`,
    /// a 3-D table's over `evaluation` × its φ nodes refined.
    pub(super) fn for_shape(
        rig: &ErrorModel,
        s: &CompensationSettings,
        shape: &CompensationTable,
        evaluation: &Grid2,
        phi0: f64,
    ) -> Self {
        let Some(f) = shape.phi_nodes() else {
            return Self::new(rig, s, shape.grid(), evaluation, phi0);
        };
        let fs = refine_1d(f, s.evaluation_density);
        let pts = evaluation
            .nodes()
            .flat_map(|(p, t)| fs.iter().map(move |&f| JointAngles::new(p, t, f)))
            .collect();
        Self::over(rig, s, shape, pts)
    }

    /// The points `pts`, their weights over the nodes of `shape`, and the ideal attitudes.
    fn over(
        rig: &ErrorModel,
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
            chain: rig.chain(),
            points,
            weights: s.axis_weights,
            objective: s.objective,
        }
    }

    /// Adds the desired points `pts` (their weights over the nodes of `shape`, their
    /// ideal attitudes) to the evaluation points.
    pub(super) fn add_points(&mut self, shape: &CompensationTable, pts: &[JointAngles]) {
        let ideal = RigParams::ideal();
        self.points.extend(
            pts.iter()
                .map(|d| (*d, shape.weights(d), ModelKind::Exact.attitude(&ideal, d))),
        );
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
    pub(super) fn figures(&self, u: &[[f64; 3]]) -> Figures {
        self.figures_at(u, None)
    }

    /// The exact figures of the table (offsets `u`, φ table `phi`) over the φ slices
    /// ([`CompensationTable::phi_slices`]): the worst over the slices, the mean over
    /// all, and the errors slice after slice.
    pub(super) fn figures_table(&self, u: &[[f64; 3]], phi: Option<&PhiTable>) -> Figures {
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

    pub(super) fn linearise(&self, u: &[[f64; 3]]) -> Vec<PointLin> {
        self.points
            .par_iter()
            .map(|(s, st, desired)| {
                let o = self.interp(u, st);
                let c = JointAngles::new(s.psi + o[0], s.theta + o[1], s.phi + o[2]);
                let (att, jac_c) = self.chain.joint_jacobian(&c);
                let (sb, cb) = desired.pitch.sin_cos();
                let (sa, ca) = desired.roll.sin_cos();
                // δR·Rᵀ = [ω]× with ω = dβ·z + dα·Rz(β)x + dγ·Rz(β)Rx(α)y.
                let ex = Vector3::new(cb, sb, 0.0);
                let ey = Vector3::new(-sb * ca, cb * ca, sa);
                let rot = Matrix3::from_columns(&[ey, ex, Vector3::z()]);
                let e0 = att.minus(desired);
                let angle_gap = match self.objective {
                    Objective::Angle => {
                        rotation_angle(&att, desired) - (rot * Vector3::from(e0)).norm()
                    }
                    Objective::Axis => 0.0,
                };
                PointLin {
                    weights: *st,
                    e0,
                    jac: jac_c,
                    du0: o,
                    rot,
                    angle_gap,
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
    let corrected = ErrorModel::from_settings(params, model, s);
    let ctx = if table.is_3d() {
        let evaluation = refine(table.grid(), s.evaluation_density);
        Context::for_shape(&corrected, s, table, &evaluation, phi0)
    } else {
        let evaluation = refine(&s.node_grid(&rig.envelope), s.evaluation_density);
        Context::new(&corrected, s, table.grid(), &evaluation, phi0)
    };
    let f = ctx.figures_table(table.offsets(), table.phi_table());
    (rad_to_arcsec(f.worst), rad_to_arcsec(f.mean))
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
        let rig = ErrorModel::from_settings(&params, ModelKind::Exact, &s);
        let ctx = Context::new(&rig, &s, &nodes, &eval, 0.15);
        let u = vec![[1e-3, -2e-3, 3e-3]; 4];
        let lin = ctx.linearise(&u);
        let (d, _, _) = ctx.points[3];
        let err = |o: [f64; 3]| {
            let c = JointAngles::new(d.psi + o[0], d.theta + o[1], d.phi + o[2]);
            super::super::attitude_error(&rig, &c, &d)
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
