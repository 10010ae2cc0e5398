//! The convex programs of one sequential-convex-programming step, built for
//! and solved by Clarabel.
//!
//! Unknowns are the node offsets U (3 per node). At each evaluation point j
//! the error is linearised around the current offsets U⁰:
//! `e_j(U) = e⁰_j + J_j (Σ_k w_jk U_k − Σ_k w_jk U⁰_k)`, with `J_j` the
//! calibrated model's joint Jacobian at the current command and `w_jk` the
//! bilinear (or, for a 3-D table, trilinear) weights. Inside the programs angles are arc-seconds, so that
//! Clarabel's tolerances mean something at the scale of the errors.

use super::table::Weights;
use super::{CompensateError, Objective};
use crate::model::ARCSEC_PER_RAD;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolution, DefaultSolver, IPSolver,
    SolverStatus, SupportedConeT,
};
use nalgebra::Matrix3;

crate::named_enum! {
    /// The stage of the compensation a solve belongs to.
    pub enum SolveStage ("solve stage") {
        /// The first stage: minimise the worst case (sequential convex programming).
        Worst = "worst case",
        /// The second stage: hold the worst case, lower each axis's worst case.
        AxisWorst = "axis worst",
        /// The third stage: hold both, lower the interior (the mean).
        Interior = "interior",
    }
}

impl SolveStage {
    /// The stage's longer name, as error messages give it.
    ///
    /// ```
    /// use dockcal::compensate::SolveStage;
    /// assert_eq!(SolveStage::Worst.describe(), "worst case (first stage)");
    /// ```
    pub const fn describe(&self) -> &'static str {
        match self {
            SolveStage::Worst => "worst case (first stage)",
            SolveStage::AxisWorst => "per-axis worst case (second stage)",
            SolveStage::Interior => "interior (third stage)",
        }
    }
}

crate::named_enum! {
    /// Clarabel's status at the end of a solve, named as Clarabel names it.
    pub enum SolveStatus ("solver status") {
        /// Not solved (the solver has not run).
        Unsolved = "Unsolved",
        /// Solved.
        Solved = "Solved",
        /// Primal infeasible (a certificate).
        PrimalInfeasible = "PrimalInfeasible",
        /// Dual infeasible (a certificate).
        DualInfeasible = "DualInfeasible",
        /// Solved to reduced accuracy.
        AlmostSolved = "AlmostSolved",
        /// Primal infeasible, to reduced accuracy.
        AlmostPrimalInfeasible = "AlmostPrimalInfeasible",
        /// Dual infeasible, to reduced accuracy.
        AlmostDualInfeasible = "AlmostDualInfeasible",
        /// The iteration limit was reached.
        MaxIterations = "MaxIterations",
        /// The time limit was reached.
        MaxTime = "MaxTime",
        /// A numerical error.
        NumericalError = "NumericalError",
        /// No progress.
        InsufficientProgress = "InsufficientProgress",
        /// Stopped by a callback.
        CallbackTerminated = "CallbackTerminated",
    }
}

impl SolveStatus {
    /// Whether the solve gave a usable solution.
    ///
    /// ```
    /// use dockcal::compensate::SolveStatus;
    /// assert!(SolveStatus::AlmostSolved.is_solved() && !SolveStatus::MaxIterations.is_solved());
    /// ```
    pub const fn is_solved(&self) -> bool {
        matches!(self, SolveStatus::Solved | SolveStatus::AlmostSolved)
    }
}

impl From<SolverStatus> for SolveStatus {
    fn from(s: SolverStatus) -> Self {
        match s {
            SolverStatus::Unsolved => SolveStatus::Unsolved,
            SolverStatus::Solved => SolveStatus::Solved,
            SolverStatus::PrimalInfeasible => SolveStatus::PrimalInfeasible,
            SolverStatus::DualInfeasible => SolveStatus::DualInfeasible,
            SolverStatus::AlmostSolved => SolveStatus::AlmostSolved,
            SolverStatus::AlmostPrimalInfeasible => SolveStatus::AlmostPrimalInfeasible,
            SolverStatus::AlmostDualInfeasible => SolveStatus::AlmostDualInfeasible,
            SolverStatus::MaxIterations => SolveStatus::MaxIterations,
            SolverStatus::MaxTime => SolveStatus::MaxTime,
            SolverStatus::NumericalError => SolveStatus::NumericalError,
            SolverStatus::InsufficientProgress => SolveStatus::InsufficientProgress,
            SolverStatus::CallbackTerminated => SolveStatus::CallbackTerminated,
        }
    }
}

/// The linearisation at one evaluation point.
#[derive(Debug, Clone)]
pub(crate) struct PointLin {
    /// Interpolation weights of the point over the nodes (bilinear, or trilinear for a 3-D table).
    pub weights: Weights,
    /// Error at the current offsets (rad), [γ, α, β].
    pub e0: [f64; 3],
    /// ∂(γ, α, β)/∂(ψ, θ, φ) of the calibrated rig at the current command.
    pub jac: Matrix3<f64>,
    /// Interpolated current offset at the point (rad).
    pub du0: [f64; 3],
    /// Maps an attitude error [dγ, dα, dβ] to the small rotation vector between actual and desired.
    pub rot: Matrix3<f64>,
    /// The exact rotation angle at the current offsets less the linearised one, ‖rot·e0‖
    /// (rad): second order in the error (up to about 0.01″ at 40″), it is taken off the
    /// later stages' holds on the angle so that the current offsets, which keep the exact
    /// angle within the hold, keep the linearised one within it too.
    pub angle_gap: f64,
}

/// Which program to solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Program {
    /// Minimise the worst case.
    Worst,
    /// Hold the worst case at `hold` (arcsec) and minimise the weighted sum of the
    /// per-axis worst cases.
    AxisWorst {
        /// The worst case to hold (arcsec).
        hold: f64,
    },
    /// Hold the worst case at `hold` and each axis's worst case at `axis_hold` (arcsec),
    /// and minimise the mean of the per-point bounds.
    Interior {
        /// The worst case to hold (arcsec).
        hold: f64,
        /// Each axis's worst case to hold (arcsec).
        axis_hold: [f64; 3],
    },
}

impl Program {
    /// The stage the program belongs to.
    pub(crate) fn stage(self) -> SolveStage {
        match self {
            Program::Worst => SolveStage::Worst,
            Program::AxisWorst { .. } => SolveStage::AxisWorst,
            Program::Interior { .. } => SolveStage::Interior,
        }
    }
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
    pub program: Program,
    pub max_iter: u32,
    /// Clarabel's absolute duality-gap tolerance (arcsec): a thousandth of the
    /// compensation's tolerance, far below anything the stages compare.
    pub gap_tol: f64,
    /// Per point and axis, the largest |error| allowed (arcsec): no axis worse. `None`: no caps.
    pub caps: Option<&'a [[f64; 3]]>,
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
    pub status: SolveStatus,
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

/// Where the program's variables sit: offsets first, then the bound variables.
#[derive(Debug, Clone, Copy)]
struct Layout {
    /// Offset variables (3 per node).
    nu: usize,
    /// All variables.
    n: usize,
    /// Bound variables per point (0: shared bounds).
    extra_per_point: usize,
    program: Program,
}

impl Layout {
    fn of(inp: &LpInput<'_>) -> Self {
        let nu = 3 * inp.n_nodes;
        let m = inp.points.len();
        let (n_extra, extra_per_point) = match (inp.program, inp.objective) {
            (Program::Worst, _) => (1, 0),
            (Program::AxisWorst { .. }, _) => (3, 0),
            (Program::Interior { .. }, Objective::Axis) => (3 * m, 3),
            (Program::Interior { .. }, Objective::Angle) => (m, 1),
        };
        Self {
            nu,
            n: nu + n_extra,
            extra_per_point,
            program: inp.program,
        }
    }

    /// The bound variable of point j, axis a.
    fn bound_var(&self, j: usize, a: usize) -> usize {
        match self.program {
            Program::Worst => self.nu,
            Program::AxisWorst { .. } => self.nu + a,
            Program::Interior { .. } => {
                self.nu + j * self.extra_per_point + if self.extra_per_point == 3 { a } else { 0 }
            }
        }
    }

    /// The linear cost: the shared bound, the weighted per-axis bounds, or the mean of the
    /// per-point bounds.
    fn cost(&self, m: usize, weights: [f64; 3]) -> Vec<f64> {
        let mut q = vec![0.0; self.n];
        match self.program {
            Program::Worst => q[self.nu] = 1.0,
            Program::AxisWorst { .. } => q[self.nu..].copy_from_slice(&weights),
            Program::Interior { .. } => q[self.nu..].iter_mut().for_each(|v| *v = 1.0 / m as f64),
        }
        q
    }
}

/// The linearised error of point `p` on axis `a` in arcsec: (constant, [(var, coeff)]).
fn error_terms(p: &PointLin, a: usize) -> (f64, Vec<(usize, f64)>) {
    let mut konst = p.e0[a];
    for c in 0..3 {
        konst -= p.jac[(a, c)] * p.du0[c];
    }
    let mut terms = Vec::with_capacity(3 * p.weights.as_slice().len());
    for &(k, w) in p.weights.as_slice() {
        for c in 0..3 {
            terms.push((3 * k + c, p.jac[(a, c)] * w));
        }
    }
    (konst * ARCSEC_PER_RAD, terms)
}

/// Node bounds and the smoothness limit, as rows of the non-negative block.
fn push_node_rows(rows: &mut Rows, inp: &LpInput<'_>, nu: usize) {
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
}

/// The two rows ±scale·(konst + terms·U) − var ≤ rhs (no `var`: a constant bound).
fn push_abs(
    rows: &mut Rows,
    (konst, terms): &(f64, Vec<(usize, f64)>),
    scale: f64,
    var: Option<usize>,
    rhs: f64,
) {
    for sign in [1.0, -1.0] {
        let f = sign * scale;
        rows.push(
            terms
                .iter()
                .map(|&(v, c)| (v, f * c))
                .chain(var.map(|t| (t, -1.0))),
            rhs - f * konst,
        );
    }
}

/// The per-axis rows: the objective's bounds (axis objective), the holds of the later
/// stages and the caps that keep every axis from getting worse.
fn push_axis_rows(rows: &mut Rows, inp: &LpInput<'_>, lay: &Layout) {
    rows.family("per-axis error bounds, holds and no-axis-worse caps");
    for (j, p) in inp.points.iter().enumerate() {
        for a in 0..3 {
            let lin = error_terms(p, a);
            let w = inp.weights[a];
            let cap = inp.caps.map_or(f64::INFINITY, |c| c[j][a]);
            let t = lay.bound_var(j, a);
            let _ = w;
            match (inp.program, inp.objective) {
                (Program::Worst, Objective::Axis) | (Program::Interior { .. }, Objective::Axis) => {
                    push_abs(rows, &lin, w, Some(t), 0.0);
                    if cap.is_finite() && inp.program == Program::Worst {
                        push_abs(rows, &lin, 1.0, None, cap);
                    }
                }
                (Program::Worst, Objective::Angle) => {
                    if cap.is_finite() {
                        push_abs(rows, &lin, 1.0, None, cap);
                    }
                }
                (Program::AxisWorst { .. }, _) => {
                    // The hold of the axis objective is on t_a itself (w_a·t_a ≤ hold: see
                    // `constraints`): three rows instead of two per point and axis.
                    push_abs(rows, &lin, 1.0, Some(t), 0.0);
                    if cap.is_finite() {
                        push_abs(rows, &lin, 1.0, None, cap);
                    }
                }
                (Program::Interior { axis_hold, .. }, Objective::Angle) => {
                    push_abs(rows, &lin, 1.0, None, cap.min(axis_hold[a]));
                }
            }
        }
    }
}

/// The hold (arcsec) on the linearised rotation angle ‖R·e‖ at point `p` that stands for
/// the hold `hold` on its exact angle: less the exact angle's excess over the linearised
/// one at the current offsets. Holding the linearised angle at `hold` itself made the
/// current offsets infeasible wherever that excess was above the tenth of the tolerance
/// the hold leaves (PrimalInfeasible in the second stage with no margin).
fn angle_hold(hold: f64, p: &PointLin) -> f64 {
    hold - p.angle_gap * ARCSEC_PER_RAD
}

/// The second-order cones ‖R·e‖ ≤ t of the angle objective, one per point.
fn push_angle_cones(
    rows: &mut Rows,
    cones: &mut Vec<SupportedConeT<f64>>,
    inp: &LpInput<'_>,
    lay: &Layout,
) {
    rows.family("rotation-angle bounds (second-order cones)");
    for (j, p) in inp.points.iter().enumerate() {
        // s = (t, ω) with ω = R·(konst + terms·U): rows give b − A x = s.
        match inp.program {
            Program::AxisWorst { hold } => rows.push([], angle_hold(hold, p)),
            _ => rows.push([(lay.bound_var(j, 0), -1.0)], 0.0),
        }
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

/// Every constraint of the program: the non-negative block, then any cones.
fn constraints(inp: &LpInput<'_>, lay: &Layout) -> (Rows, Vec<SupportedConeT<f64>>) {
    let mut rows = Rows::new();
    let mut cones: Vec<SupportedConeT<f64>> = Vec::new();
    push_node_rows(&mut rows, inp, lay.nu);
    push_axis_rows(&mut rows, inp, lay);
    if let (Program::AxisWorst { hold }, Objective::Axis) = (inp.program, inp.objective) {
        rows.family("worst-case hold (second stage)");
        for a in 0..3 {
            rows.push([(lay.nu + a, inp.weights[a])], hold);
        }
    }
    if let Program::Interior { hold, axis_hold } = inp.program {
        rows.family("worst-case holds (third stage)");
        for v in lay.nu..lay.n {
            let (j, a) = ((v - lay.nu) / 3, (v - lay.nu) % 3);
            let bound = if inp.objective == Objective::Axis {
                let w = inp.weights[a];
                let cap = inp.caps.map_or(f64::INFINITY, |c| c[j][a]);
                hold.min(w * axis_hold[a]).min(w * cap)
            } else {
                angle_hold(hold, &inp.points[v - lay.nu])
            };
            rows.push([(v, 1.0)], bound);
        }
    }
    cones.push(SupportedConeT::NonnegativeConeT(rows.b.len()));
    if inp.objective == Objective::Angle {
        push_angle_cones(&mut rows, &mut cones, inp, lay);
    }
    (rows, cones)
}

fn solver_settings(inp: &LpInput<'_>) -> Result<DefaultSettings<f64>, CompensateError> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(inp.max_iter)
        .tol_gap_abs(inp.gap_tol)
        .tol_gap_rel(1e-6)
        // The KKT solves need not be refined to 1e-13: the programs are in arcsec and
        // compared at 1e-3 of the tolerance. Fewer refinement steps, same statuses.
        .iterative_refinement_reltol(1e-10)
        .iterative_refinement_abstol(1e-10)
        .presolve_enable(true)
        .build()
        .map_err(|e| CompensateError::SolverSetup {
            stage: inp.program.stage(),
            message: format!("Clarabel settings: {e:?}"),
        })
}

/// The error of a failed solve, naming the constraint families that carry the dual certificate.
fn failure(rows: &Rows, sol: &DefaultSolution<f64>, stage: SolveStage) -> CompensateError {
    let status = SolveStatus::from(sol.status);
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
        SolveStatus::PrimalInfeasible | SolveStatus::AlmostPrimalInfeasible => format!(
            "infeasible; the certificate points at: {}",
            mass.iter()
                .filter(|m| m.1 > 0.0)
                .take(2)
                .map(|m| m.0)
                .collect::<Vec<_>>()
                .join(" and ")
        ),
        _ => "no constraint family is at fault: the solver did not finish".into(),
    };
    CompensateError::Solver {
        stage,
        status,
        family,
    }
}

/// Builds and solves one program. Offsets enter in arcsec and leave in rad.
pub(crate) fn solve(inp: &LpInput<'_>) -> Result<LpOutput, CompensateError> {
    let lay = Layout::of(inp);
    let q = lay.cost(inp.points.len(), inp.weights);
    let (rows, cones) = constraints(inp, &lay);
    let a_mat = CscMatrix::new_from_triplets(
        rows.b.len(),
        lay.n,
        rows.i.clone(),
        rows.j.clone(),
        rows.v.clone(),
    );
    let p_mat = CscMatrix::<f64>::zeros((lay.n, lay.n));
    let stage = inp.program.stage();
    let mut solver = DefaultSolver::new(&p_mat, &q, &a_mat, &rows.b, &cones, solver_settings(inp)?)
        .map_err(|e| CompensateError::SolverSetup {
            stage,
            message: format!("setup failed: {e:?}"),
        })?;
    solver.solve();
    let sol = &solver.solution;
    let status = SolveStatus::from(sol.status);
    if !status.is_solved() {
        return Err(failure(&rows, sol, stage));
    }
    let u = (0..inp.n_nodes)
        .map(|k| std::array::from_fn(|c| sol.x[3 * k + c] / ARCSEC_PER_RAD))
        .collect();
    Ok(LpOutput {
        u,
        objective: match inp.program {
            Program::Worst => sol.x[lay.nu],
            _ => sol.obj_val,
        },
        iterations: sol.iterations,
        solve_time: sol.solve_time,
        status,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A solve Clarabel cannot finish is an error naming the stage and the status (reachable
    /// only below the settings' floor of 25 iterations, so tested here).
    #[test]
    fn clarabel_failure_surfaces_as_an_error() {
        let point = |x: f64| PointLin {
            weights: [(0, 1.0 - x), (1, x), (2, 0.0), (3, 0.0)].into(),
            e0: [1e-4, -5e-5, 2e-5],
            jac: Matrix3::identity(),
            du0: [0.0; 3],
            rot: Matrix3::identity(),
            angle_gap: 0.0,
        };
        let points: Vec<PointLin> = (0..5).map(|k| point(k as f64 / 4.0)).collect();
        let (lo, hi) = (vec![-1e-3; 12], vec![1e-3; 12]);
        for (program, max_iter) in [
            (Program::Worst, 2),
            (Program::AxisWorst { hold: 30.0 }, 2),
            (Program::Worst, 100),
        ] {
            let inp = LpInput {
                n_nodes: 4,
                points: &points,
                lower: &lo,
                upper: &hi,
                edges: &[(0, 1), (2, 3), (0, 2), (1, 3)],
                smooth: 1e-3,
                weights: [1.0; 3],
                objective: Objective::Axis,
                program,
                max_iter,
                gap_tol: 1e-6,
                caps: None,
            };
            match solve(&inp) {
                Err(e @ CompensateError::Solver { status, stage, .. }) => {
                    assert_eq!(
                        (status, stage, max_iter),
                        (SolveStatus::MaxIterations, program.stage(), 2)
                    );
                    assert!(
                        e.to_string()
                            .contains(&format!("{}: status MaxIterations", stage.describe())),
                        "{e}"
                    );
                }
                Ok(out) => {
                    assert_eq!(max_iter, 100);
                    // Offset 1 undoes the yaw error at the point it carries alone: the worst is 0.
                    assert!(
                        out.objective.abs() < 1e-6 && out.status.is_solved(),
                        "{}",
                        out.objective
                    );
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn every_clarabel_status_keeps_its_debug_name() {
        use SolverStatus as S;
        for s in [
            S::Unsolved,
            S::Solved,
            S::PrimalInfeasible,
            S::DualInfeasible,
            S::AlmostSolved,
            S::AlmostPrimalInfeasible,
            S::AlmostDualInfeasible,
            S::MaxIterations,
            S::MaxTime,
            S::NumericalError,
            S::InsufficientProgress,
            S::CallbackTerminated,
        ] {
            assert_eq!(SolveStatus::from(s).name(), format!("{s:?}"));
        }
    }
}
