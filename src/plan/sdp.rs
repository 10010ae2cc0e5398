//! The relaxed design by Clarabel's PSD cone (feature `sdp`).
//!
//! Variables: the weights `w ≥ 0`, `Σ w = 1`, and per criterion (docs/MODEL.md §12.3)
//!
//! - D: a lower-triangular `Δ` and `u ∈ ℝᵏ`: `[[M(w), Δ], [Δᵀ, diag Δ]] ⪰ 0` and
//!   `(u_j, 1, Δ_jj)` in the exponential cone (`u_j ≤ log Δ_jj`), maximise `Σ u_j`
//!   (then `log det M ≥ Σ log Δ_jj`, with equality at the optimum);
//! - A: a symmetric `T`: `[[M(w), I], [I, T]] ⪰ 0` (`T ⪰ M⁻¹`), minimise `tr T`;
//! - E: `λ`: `M(w) − λ I ⪰ 0`, maximise `λ`.

use super::{Criterion, Infos, Method, PlanError, RelaxedSummary};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

extern crate openblas_src;

/// Index of (r, c) in Clarabel's svec of an order-`_n` matrix: upper triangle, column by column.
fn svec(r: usize, c: usize) -> usize {
    let (r, c) = if r <= c { (r, c) } else { (c, r) };
    c * (c + 1) / 2 + r
}

/// A conic program in Clarabel's form `s = b − A x ∈ K`, minimise `qᵀ x`, built row by row.
struct Program {
    q: Vec<f64>,
    rows: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

impl Program {
    /// A PSD cone of order `dim` whose entry (r, c) (r ≤ c) is `Σ coef·x + constant`.
    fn psd(&mut self, dim: usize, entry: impl Fn(usize, usize) -> (Vec<(usize, f64)>, f64)) {
        let base = self.b.len();
        self.b.resize(base + dim * (dim + 1) / 2, 0.0);
        for c in 0..dim {
            for r in 0..=c {
                let row = base + svec(r, c);
                let scale = if r == c {
                    1.0
                } else {
                    std::f64::consts::SQRT_2
                };
                let (terms, constant) = entry(r, c);
                for (v, coef) in terms {
                    self.rows.push(row);
                    self.cols.push(v);
                    self.vals.push(-scale * coef);
                }
                self.b[row] = scale * constant;
            }
        }
        self.cones.push(SupportedConeT::PSDTriangleConeT(dim));
    }

    fn push(&mut self, row: usize, col: usize, val: f64) {
        self.rows.push(row);
        self.cols.push(col);
        self.vals.push(val);
    }
}

/// The weights' rows: `Σ w = 1` and `w ≥ 0`.
fn simplex(n: usize, extra: usize) -> Program {
    let mut p = Program {
        q: vec![0.0; n + extra],
        rows: Vec::new(),
        cols: Vec::new(),
        vals: Vec::new(),
        b: vec![1.0],
        cones: vec![SupportedConeT::ZeroConeT(1)],
    };
    for i in 0..n {
        p.push(0, i, 1.0);
        p.push(1 + i, i, -1.0);
    }
    p.b.resize(1 + n, 0.0);
    p.cones.push(SupportedConeT::NonnegativeConeT(n));
    p
}

/// `M(w)`'s entry (r, c) as terms over the weights.
fn m_entry(infos: &Infos, r: usize, c: usize) -> Vec<(usize, f64)> {
    let k = infos.k;
    (0..infos.len())
        .filter_map(|i| {
            let v = infos.get(i)[r * k + c];
            (v != 0.0).then_some((i, v))
        })
        .collect()
}

fn program(infos: &Infos, c: Criterion) -> Program {
    let (n, k) = (infos.len(), infos.k);
    let tri = k * (k + 1) / 2;
    match c {
        Criterion::D => {
            // Δ's (i ≥ j) at n + i(i+1)/2 + j; u_j at n + tri + j.
            let l = |i: usize, j: usize| n + i * (i + 1) / 2 + j;
            let mut p = simplex(n, tri + k);
            (0..k).for_each(|j| p.q[n + tri + j] = -1.0);
            p.psd(2 * k, |r, cc| {
                if cc < k {
                    (m_entry(infos, r, cc), 0.0)
                } else if r < k {
                    let (a, b) = (r, cc - k);
                    (if a >= b { vec![(l(a, b), 1.0)] } else { vec![] }, 0.0)
                } else if r == cc {
                    (vec![(l(r - k, r - k), 1.0)], 0.0)
                } else {
                    (vec![], 0.0)
                }
            });
            for j in 0..k {
                let row = p.b.len();
                p.push(row, n + tri + j, -1.0);
                p.push(row + 2, l(j, j), -1.0);
                p.b.extend([0.0, 1.0, 0.0]);
                p.cones.push(SupportedConeT::ExponentialConeT());
            }
            p
        }
        Criterion::A => {
            // T's (i ≤ j) at n + svec(i, j).
            let mut p = simplex(n, tri);
            (0..k).for_each(|j| p.q[n + svec(j, j)] = 1.0);
            p.psd(2 * k, |r, cc| {
                if cc < k {
                    (m_entry(infos, r, cc), 0.0)
                } else if r < k {
                    (vec![], if r == cc - k { 1.0 } else { 0.0 })
                } else {
                    (vec![(n + svec(r - k, cc - k), 1.0)], 0.0)
                }
            });
            p
        }
        Criterion::E => {
            let mut p = simplex(n, 1);
            p.q[n] = -1.0;
            p.psd(k, |r, cc| {
                let mut t = m_entry(infos, r, cc);
                if r == cc {
                    t.push((n, -1.0));
                }
                (t, 0.0)
            });
            p
        }
    }
}

/// Solves the relaxed design for criterion `c` with Clarabel; the weights are
/// clipped at 0 and renormalised, and the D and A designs certified by the
/// equivalence theorem as the multiplicative algorithm's are.
///
/// ```
/// use dockcal::plan::{candidates, sdp, Criterion, Infos, PaperTerms};
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
/// let (c, _) = candidates(&JointBox { psi: iv, theta: iv, phi: iv }, 5.0);
/// let infos = Infos::new(&PaperTerms::at_zero(), &c, [1.0; 3]);
/// let (_, s) = sdp::solve(&infos, Criterion::E).unwrap();
/// assert_eq!(s.solver_status.as_deref(), Some("Solved"));
/// ```
pub fn solve(infos: &Infos, c: Criterion) -> Result<(Vec<f64>, RelaxedSummary), PlanError> {
    let n = infos.len();
    let p = program(infos, c);
    let nv = p.q.len();
    let a = CscMatrix::new_from_triplets(p.b.len(), nv, p.rows, p.cols, p.vals);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(500)
        .build()
        .map_err(|e| PlanError::SolverSetup(format!("{e:?}")))?;
    let pm = CscMatrix::zeros((nv, nv));
    let mut solver = DefaultSolver::new(&pm, &p.q, &a, &p.b, &p.cones, settings)
        .map_err(|e| PlanError::SolverSetup(format!("{e:?}")))?;
    solver.solve();
    let sol = &solver.solution;
    if !matches!(
        sol.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) {
        return Err(PlanError::Solver {
            criterion: c,
            status: format!("{:?}", sol.status),
        });
    }
    let mut w: Vec<f64> = sol.x[..n].iter().map(|x| x.max(0.0)).collect();
    let total: f64 = w.iter().sum();
    w.iter_mut().for_each(|x| *x /= total);
    let m = infos.sum(w.iter().enumerate());
    let singular = || PlanError::Solver {
        criterion: c,
        status: "a singular information matrix".into(),
    };
    let (value, bound) = match c {
        Criterion::E => {
            let lam = super::min_eigenvalue(&m);
            (lam, Some((lam / -sol.obj_val_dual).min(1.0)))
        }
        _ => {
            let (worst, _) =
                super::relaxed::certify(infos, c, &m, f64::INFINITY).ok_or_else(singular)?;
            let v = super::loss(c, &m).ok_or_else(singular)?;
            (if c == Criterion::D { -v } else { v }, Some(1.0 / worst))
        }
    };
    Ok((
        w.clone(),
        RelaxedSummary {
            method: Method::Clarabel,
            iterations: sol.iterations as usize,
            solver_status: Some(format!("{:?}", sol.status)),
            support: w.iter().filter(|&&x| x > 1e-4).count(),
            value,
            efficiency_bound: bound,
        },
    ))
}
