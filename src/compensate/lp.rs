//! The convex programs of one sequential-convex-programming step, built for
//! and solved by Clarabel.
//!
//! Unknowns are the node offsets U (3 per node). At each evaluation point j
//! the error is linearised around the current offsets U⁰:
//! `e_j(U) = e⁰_j + J_j (Σ_k w_jk U_k − Σ_k w_jk U⁰_k)`, with `J_j` the
//! calibrated model's joint Jacobian at the current command and `w_jk` the
//! bilinear weights. Inside the programs angles are arc-seconds, so that
//! Clarabel's tolerances mean something at the scale of the errors.

use super::{CompensateError, Objective};
use crate::grid::Stencil;
use crate::model::ARCSEC_PER_RAD;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::Matrix3;

/// The linearisation at one evaluation point.
#[derive(Debug, Clone)]
pub(crate) struct PointLin {
    /// Bilinear stencil of the point over the nodes.
    pub stencil: Stencil,
    /// Error at the current offsets (rad), [γ, α, β].
    pub e0: [f64; 3],
    /// ∂(γ, α, β)/∂(ψ, θ, φ) of the calibrated rig at the current command.
    pub jac: Matrix3<f64>,
    /// Interpolated current offset at the point (rad).
    pub du0: [f64; 3],
    /// Maps an attitude error [dγ, dα, dβ] to the small rotation vector between actual and desired.
    pub rot: Matrix3<f64>,
}

/// Which program to solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Stage {
    /// Minimise the worst case.
    Worst,
    /// Hold the worst case at `hold` (arcsec) and minimise the sum of per-point bounds.
    Interior {
        /// The worst case to hold (arcsec).
        hold: f64,
    },
}

/// One program's data.
pub(crate) struct LpInput<'a> {
    pub n_nodes: usize,
    pub points: &'a [PointLin],
    /// Lower and upper bounds of each offset (rad), index 3k + c.
    pub lower: &'a [f64],
    pub upper: &'a [f64],
    /// Neighbouring node pairs.
    pub edges: &'a [(usize, usize)],
    /// Largest neighbour difference (rad).
    pub smooth: f64,
    pub weights: [f64; 3],
    pub objective: Objective,
    pub stage: Stage,
    pub max_iter: u32,
}

/// One program's solution.
#[derive(Debug, Clone)]
pub(crate) struct LpOutput {
    /// Offsets (rad), per node.
    pub u: Vec<[f64; 3]>,
    /// Objective value (arcsec for the worst case; sum of bounds for the interior stage).
    pub objective: f64,
    /// Clarabel's iterations.
    pub iterations: u32,
    /// Clarabel's solve time (s).
    pub solve_time: f64,
    /// Clarabel's status.
    pub status: SolverStatus,
}

/// Accumulates triplets of A and the right-hand side b, one row at a time.
struct Rows {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
    families: Vec<(usize, &'static str)>,
}

impl Rows {
    fn new() -> Self {
        Self {
            i: Vec::new(),
            j: Vec::new(),
            v: Vec::new(),
            b: Vec::new(),
            families: Vec::new(),
        }
    }
    fn family(&mut self, name: &'static str) {
        self.families.push((self.b.len(), name));
    }
    /// Adds the row Σ v·x[j] ≤ rhs (or, inside a cone block, s = rhs − Σ v·x).
    fn push(&mut self, terms: impl IntoIterator<Item = (usize, f64)>, rhs: f64) {
        let r = self.b.len();
        for (j, v) in terms {
            if v != 0.0 {
                self.i.push(r);
                self.j.push(j);
                self.v.push(v);
            }
        }
        self.b.push(rhs);
    }
    fn family_of(&self, row: usize) -> &'static str {
        self.families
            .iter()
            .rev()
            .find(|(start, _)| *start <= row)
            .map_or("unknown", |f| f.1)
    }
}

/// The linearised error of point `p` on axis `a` in arcsec: (constant, [(var, coeff)]).
fn error_terms(p: &PointLin, a: usize) -> (f64, Vec<(usize, f64)>) {
    let mut konst = p.e0[a];
    for c in 0..3 {
        konst -= p.jac[(a, c)] * p.du0[c];
    }
    let mut terms = Vec::with_capacity(12);
    for &(k, w) in &p.stencil {
        for c in 0..3 {
            terms.push((3 * k + c, p.jac[(a, c)] * w));
        }
    }
    (konst * ARCSEC_PER_RAD, terms)
}

/// Builds and solves one program. Offsets enter in arcsec and leave in rad.
pub(crate) fn solve(inp: &LpInput<'_>) -> Result<LpOutput, CompensateError> {
    let nu = 3 * inp.n_nodes;
    let m = inp.points.len();
    let (n_extra, extra_per_point) = match (inp.stage, inp.objective) {
        (Stage::Worst, _) => (1, 0),
        (Stage::Interior { .. }, Objective::Axis) => (3 * m, 3),
        (Stage::Interior { .. }, Objective::Angle) => (m, 1),
    };
    let n = nu + n_extra;
    let mut q = vec![0.0; n];
    match inp.stage {
        Stage::Worst => q[nu] = 1.0,
        Stage::Interior { .. } => q[nu..].iter_mut().for_each(|v| *v = 1.0 / m as f64),
    }
    // The bound variable of point j, axis a.
    let bound_var = |j: usize, a: usize| match inp.stage {
        Stage::Worst => nu,
        Stage::Interior { .. } => {
            nu + j * extra_per_point + if extra_per_point == 3 { a } else { 0 }
        }
    };

    let mut rows = Rows::new();
    let mut cones: Vec<SupportedConeT<f64>> = Vec::new();
    // Non-negative block: bounds, smoothness, (axis) error bounds, (interior) hold.
    rows.family("offset limit, joint range and trust region (node bounds)");
    for k in 0..nu {
        rows.push([(k, 1.0)], inp.upper[k] * ARCSEC_PER_RAD);
        rows.push([(k, -1.0)], -inp.lower[k] * ARCSEC_PER_RAD);
    }
    rows.family("smoothness limit");
    let l = inp.smooth * ARCSEC_PER_RAD;
    for &(k1, k2) in inp.edges {
        for c in 0..3 {
            rows.push([(3 * k1 + c, 1.0), (3 * k2 + c, -1.0)], l);
            rows.push([(3 * k1 + c, -1.0), (3 * k2 + c, 1.0)], l);
        }
    }
    if inp.objective == Objective::Axis {
        rows.family("per-axis error bounds");
        for (j, p) in inp.points.iter().enumerate() {
            for a in 0..3 {
                let (konst, terms) = error_terms(p, a);
                let w = inp.weights[a];
                let t = bound_var(j, a);
                // ±w·(konst + terms·U) ≤ t
                rows.push(
                    terms.iter().map(|&(v, c)| (v, w * c)).chain([(t, -1.0)]),
                    -w * konst,
                );
                rows.push(
                    terms.iter().map(|&(v, c)| (v, -w * c)).chain([(t, -1.0)]),
                    w * konst,
                );
            }
        }
    }
    if let Stage::Interior { hold } = inp.stage {
        rows.family("worst-case hold (second stage)");
        for v in nu..n {
            rows.push([(v, 1.0)], hold);
        }
    }
    let n_nonneg = rows.b.len();
    cones.push(SupportedConeT::NonnegativeConeT(n_nonneg));
    if inp.objective == Objective::Angle {
        rows.family("rotation-angle bounds (second-order cones)");
        for (j, p) in inp.points.iter().enumerate() {
            // s = (t, ω) with ω = R·(konst + terms·U): rows give b − A x = s.
            let t = bound_var(j, 0);
            rows.push([(t, -1.0)], 0.0);
            let lin: Vec<(f64, Vec<(usize, f64)>)> = (0..3).map(|a| error_terms(p, a)).collect();
            for r in 0..3 {
                let konst: f64 = (0..3).map(|a| p.rot[(r, a)] * lin[a].0).sum();
                let mut terms: Vec<(usize, f64)> = Vec::with_capacity(12);
                for (k, _) in lin[0].1.iter().enumerate() {
                    let var = lin[0].1[k].0;
                    let c: f64 = (0..3).map(|a| p.rot[(r, a)] * lin[a].1[k].1).sum();
                    terms.push((var, -c));
                }
                rows.push(terms, konst);
            }
            cones.push(SupportedConeT::SecondOrderConeT(4));
        }
    }

    let mrows = rows.b.len();
    let a_mat =
        CscMatrix::new_from_triplets(mrows, n, rows.i.clone(), rows.j.clone(), rows.v.clone());
    let p_mat = CscMatrix::<f64>::zeros((n, n));
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(inp.max_iter)
        .presolve_enable(true)
        .build()
        .map_err(|e| CompensateError::Settings(format!("Clarabel settings: {e:?}")))?;
    let mut solver =
        DefaultSolver::new(&p_mat, &q, &a_mat, &rows.b, &cones, settings).map_err(|e| {
            CompensateError::Solver {
                stage: stage_name(inp.stage),
                status: format!("setup failed: {e:?}"),
                family: String::new(),
            }
        })?;
    solver.solve();
    let sol = &solver.solution;
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        status => {
            // Name the constraint families that carry the dual certificate.
            let mut mass: Vec<(&'static str, f64)> = Vec::new();
            for (r, z) in sol.z.iter().enumerate() {
                let f = rows.family_of(r);
                match mass.iter_mut().find(|x| x.0 == f) {
                    Some(x) => x.1 += z.abs(),
                    None => mass.push((f, z.abs())),
                }
            }
            mass.sort_by(|a, b| b.1.total_cmp(&a.1));
            let family = match status {
                SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                    format!(
                        "infeasible; the certificate points at: {}",
                        mass.iter()
                            .filter(|m| m.1 > 0.0)
                            .take(2)
                            .map(|m| m.0)
                            .collect::<Vec<_>>()
                            .join(" and ")
                    )
                }
                _ => "no constraint family is at fault: the solver did not finish".into(),
            };
            return Err(CompensateError::Solver {
                stage: stage_name(inp.stage),
                status: format!("{status:?}"),
                family,
            });
        }
    }
    let u = (0..inp.n_nodes)
        .map(|k| std::array::from_fn(|c| sol.x[3 * k + c] / ARCSEC_PER_RAD))
        .collect();
    Ok(LpOutput {
        u,
        objective: match inp.stage {
            Stage::Worst => sol.x[nu],
            Stage::Interior { .. } => sol.obj_val,
        },
        iterations: sol.iterations,
        solve_time: sol.solve_time,
        status: sol.status,
    })
}

fn stage_name(s: Stage) -> &'static str {
    match s {
        Stage::Worst => "worst case (first stage)",
        Stage::Interior { .. } => "interior (second stage)",
    }
}
