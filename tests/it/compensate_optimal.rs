//! The compensation is the optimum of its constrained problem: no axis worse at any
//! point, then the lexicographic stages (weighted worst case, each axis's worst case,
//! the mean). Checked against a second formulation written here: a dense program over
//! the node offsets, with the errors linearised by finite differences of the exact
//! model through the test's own bilinear interpolation, re-linearised until it
//! settles, and solved with Clarabel directly (no trust region, no sparse assembly).
//!
//! The 3-D table (the instrument's mounting a rig error, `reference = "instrument"`)
//! is checked the same way: offsets on (ψ, θ, φ) nodes, trilinear, written here, and
//! the rig's attitude through the term library's measured chain with the mount.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use dockcal::compensate::{
    compensate, CompensationSettings, CompensationTable, Objective, NO_WORSE_ARCSEC,
};
use dockcal::io::Problem;
use dockcal::model::{JointAngles, ModelKind, RigParams, ARCSEC_PER_RAD};
use dockcal::rig::Rig;
use dockcal::terms::{measured_attitude, Term, TermValues};

/// The margin the library's program gives the uncompensated error (arcsec): its
/// caps are |ē| + this, half the promise.
const CAP: f64 = 0.005;

fn problem() -> Problem {
    Problem::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"))
        .unwrap()
}

/// The small problem of the test: 3 × 3 nodes, 5 × 5 points; or, with a mount,
/// 3 × 3 × 2 nodes and 5 × 5 × 3 points.
struct Small {
    psi: Vec<f64>,
    theta: Vec<f64>,
    /// The φ nodes of a 3-D table; empty for a (ψ, θ) table.
    phi: Vec<f64>,
    points: Vec<(f64, f64, f64)>,
    params: RigParams,
    rig: Rig,
    s: CompensationSettings,
}

impl Small {
    fn new(rig: Rig, objective: Objective) -> Self {
        Self::with_mount(rig, objective, [0.0; 2])
    }

    fn with_mount(rig: Rig, objective: Objective, mount: [f64; 2]) -> Self {
        let lin = |lo: f64, hi: f64, n: usize| -> Vec<f64> {
            (0..n)
                .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
                .collect()
        };
        let e = rig.envelope;
        let (psi, theta) = (lin(e.psi.lo, e.psi.hi, 3), lin(e.theta.lo, e.theta.hi, 3));
        let (pp, tp) = (lin(e.psi.lo, e.psi.hi, 5), lin(e.theta.lo, e.theta.hi, 5));
        let d3 = mount != [0.0; 2];
        let (phi, fp) = if d3 {
            (lin(e.phi.lo, e.phi.hi, 2), lin(e.phi.lo, e.phi.hi, 3))
        } else {
            (Vec::new(), vec![e.phi.lo])
        };
        let points = pp
            .iter()
            .flat_map(|&p| tp.iter().map(move |&t| (p, t)))
            .flat_map(|(p, t)| fp.iter().map(move |&f| (p, t, f)))
            .collect();
        Self {
            psi,
            theta,
            phi,
            points,
            params: RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0),
            rig,
            s: CompensationSettings {
                grid_spacing_deg: 5.0,
                phi_spacing_deg: 10.0,
                objective,
                mount,
                // The formulation here imposes the promise at its points only, as the
                // library's program does without the rounds that add points between them.
                repair_rounds: 0,
                ..Default::default()
            },
        }
    }

    fn nf(&self) -> usize {
        self.phi.len().max(1)
    }

    fn n(&self) -> usize {
        3 * self.psi.len() * self.theta.len() * self.nf()
    }

    /// The offset index of node (i, j, l), component c.
    fn at(&self, i: usize, j: usize, l: usize, c: usize) -> usize {
        3 * ((i * self.theta.len() + j) * self.nf() + l) + c
    }

    /// Bilinear (or, with φ nodes, trilinear) interpolation of node offsets `u`
    /// (x-major, φ fastest, 3 per node), written here.
    fn offset(&self, u: &[f64], p: f64, t: f64, f: f64) -> [f64; 3] {
        let cell = |a: &[f64], x: f64| {
            if a.len() < 2 {
                return (0, 0.0);
            }
            let i = (0..a.len() - 1).rev().find(|&i| x >= a[i]).unwrap_or(0);
            (i, ((x - a[i]) / (a[i + 1] - a[i])).clamp(0.0, 1.0))
        };
        let ((i, tx), (j, ty), (l, tz)) =
            (cell(&self.psi, p), cell(&self.theta, t), cell(&self.phi, f));
        let dl: &[(usize, f64)] = if self.phi.is_empty() {
            &[(0, 1.0)]
        } else {
            &[(0, 1.0 - tz), (1, tz)]
        };
        std::array::from_fn(|c| {
            let mut o = 0.0;
            for (di, wi) in [(0, 1.0 - tx), (1, tx)] {
                for (dj, wj) in [(0, 1.0 - ty), (1, ty)] {
                    for &(d, wl) in dl {
                        o += wi * wj * wl * u[self.at(i + di, j + dj, l + d, c)];
                    }
                }
            }
            o
        })
    }

    /// The rig's attitude at a command: the paper's model, or with a mount the term
    /// library's measured chain M·(the rig's chain).
    fn attitude(&self, c: &JointAngles) -> dockcal::model::Attitude {
        if self.phi.is_empty() {
            return ModelKind::Exact.attitude(&self.params, c);
        }
        let mut v = TermValues::from_rig(&self.params);
        v.set(Term::MountX, self.s.mount[0]);
        v.set(Term::MountY, self.s.mount[1]);
        measured_attitude(&v, c)
    }

    /// Per point: the axis errors [yaw, roll, pitch] and the small rotation vector from
    /// desired to actual, all in arcsec.
    fn errors(&self, u: &[f64]) -> Vec<([f64; 3], [f64; 3])> {
        self.points
            .iter()
            .map(|&(p, t, f)| {
                let d = JointAngles::new(p, t, f);
                let o = self.offset(u, p, t, f);
                let c = JointAngles::new(p + o[0], t + o[1], d.phi + o[2]);
                let a = self.attitude(&c);
                let i = ModelKind::Exact.attitude(&RigParams::ideal(), &d);
                let r = i.rotation().transpose() * a.rotation();
                // vee((R − Rᵀ)/2) = sin(angle)·axis: the rotation vector to third order.
                let w = [
                    r[(2, 1)] - r[(1, 2)],
                    r[(0, 2)] - r[(2, 0)],
                    r[(1, 0)] - r[(0, 1)],
                ];
                (
                    [a.yaw - i.yaw, a.roll - i.roll, a.pitch - i.pitch].map(|x| x * ARCSEC_PER_RAD),
                    w.map(|x| 0.5 * x * ARCSEC_PER_RAD),
                )
            })
            .collect()
    }

    /// Box bounds of each offset (rad): joint range, offset limit.
    fn bounds(&self) -> Vec<(f64, f64)> {
        let (r, e) = (&self.rig.joint_range, &self.rig.envelope);
        let lim = self.s.offset_limit_deg.to_radians();
        let mut b = Vec::new();
        for &p in &self.psi {
            for &t in &self.theta {
                for l in 0..self.nf() {
                    // A 3-D node keeps its own φ command in range; a (ψ, θ) node's φ offset
                    // serves the whole envelope.
                    let phi = match self.phi.get(l) {
                        Some(&f) => (r.phi.lo - f, r.phi.hi - f),
                        None => (r.phi.lo - e.phi.lo, r.phi.hi - e.phi.hi),
                    };
                    for (lo, hi) in [
                        (r.psi.lo - p, r.psi.hi - p),
                        (r.theta.lo - t, r.theta.hi - t),
                        phi,
                    ] {
                        b.push((lo.max(-lim), hi.min(lim)));
                    }
                }
            }
        }
        b
    }
}

/// What a stage holds and minimises.
#[derive(Clone, Copy)]
enum Goal {
    Worst,
    AxisSum { hold: f64 },
    Mean { hold: f64, axis_hold: [f64; 3] },
}

/// One dense program around `u0` (rad); returns (offsets, objective).
fn dense_program(
    sm: &Small,
    u0: &[f64],
    goal: Goal,
    before: &[([f64; 3], [f64; 3])],
) -> (Vec<f64>, f64) {
    let n = sm.n();
    let m = sm.points.len();
    let e0 = sm.errors(u0);
    // Finite-difference Jacobian of every error and rotation component (arcsec per rad).
    let h = 1e-7;
    let grads: Vec<Vec<([f64; 3], [f64; 3])>> = (0..n)
        .map(|k| {
            let (mut up, mut dn) = (u0.to_vec(), u0.to_vec());
            up[k] += h;
            dn[k] -= h;
            let (a, b) = (sm.errors(&up), sm.errors(&dn));
            a.iter()
                .zip(&b)
                .map(|(x, y)| {
                    (
                        std::array::from_fn(|i| (x.0[i] - y.0[i]) / (2.0 * h)),
                        std::array::from_fn(|i| (x.1[i] - y.1[i]) / (2.0 * h)),
                    )
                })
                .collect()
        })
        .collect();
    let angle = sm.s.objective == Objective::Angle;
    let w = sm.s.axis_weights;
    // Variables: x = (δu in arcsec, n) then bounds: Worst 1, AxisSum 3, Mean m (angle) or 3m.
    let extra = match goal {
        Goal::Worst => 1,
        Goal::AxisSum { .. } => 3,
        Goal::Mean { .. } => {
            if angle {
                m
            } else {
                3 * m
            }
        }
    };
    let nv = n + extra;
    let mut dense: Vec<Vec<f64>> = Vec::new();
    let mut b: Vec<f64> = Vec::new();
    let row = |coef: Vec<(usize, f64)>, rhs: f64, dense: &mut Vec<Vec<f64>>, b: &mut Vec<f64>| {
        let mut r = vec![0.0; nv];
        for (j, v) in coef {
            r[j] += v;
        }
        dense.push(r);
        b.push(rhs);
    };
    // e(δu) = e0 + Σ_k g_k δu_k / ARCSEC_PER_RAD, with δu in arcsec.
    let lin = |j: usize, axis: usize, rot: bool| -> (f64, Vec<(usize, f64)>) {
        let c = if rot { e0[j].1[axis] } else { e0[j].0[axis] };
        let t = (0..n)
            .map(|k| {
                (
                    k,
                    if rot {
                        grads[k][j].1[axis]
                    } else {
                        grads[k][j].0[axis]
                    } / ARCSEC_PER_RAD,
                )
            })
            .collect();
        (c, t)
    };
    let abs_le = |c: f64, t: &[(usize, f64)], s: f64, var: Option<usize>, rhs: f64| {
        [1.0, -1.0].map(|sg| {
            let mut coef: Vec<(usize, f64)> = t.iter().map(|&(k, v)| (k, sg * s * v)).collect();
            if let Some(v) = var {
                coef.push((v, -1.0));
            }
            (coef, rhs - sg * s * c)
        })
    };
    for (k, (lo, hi)) in sm.bounds().into_iter().enumerate() {
        let u = u0[k] * ARCSEC_PER_RAD;
        row(vec![(k, 1.0)], hi * ARCSEC_PER_RAD - u, &mut dense, &mut b);
        row(vec![(k, -1.0)], u - lo * ARCSEC_PER_RAD, &mut dense, &mut b);
    }
    let (ny, nf) = (sm.theta.len(), sm.nf());
    let smooth = sm.s.smoothness_limit_deg * 3600.0;
    for i in 0..sm.psi.len() {
        for j in 0..ny {
            for l in 0..nf {
                for (i2, j2, l2) in [(i + 1, j, l), (i, j + 1, l), (i, j, l + 1)] {
                    if i2 < sm.psi.len() && j2 < ny && l2 < nf {
                        for c in 0..3 {
                            let (k1, k2) = (sm.at(i, j, l, c), sm.at(i2, j2, l2, c));
                            let d = (u0[k1] - u0[k2]) * ARCSEC_PER_RAD;
                            row(vec![(k1, 1.0), (k2, -1.0)], smooth - d, &mut dense, &mut b);
                            row(vec![(k1, -1.0), (k2, 1.0)], smooth + d, &mut dense, &mut b);
                        }
                    }
                }
            }
        }
    }
    for j in 0..m {
        for a in 0..3 {
            let (c, t) = lin(j, a, false);
            // No axis worse: |e| ≤ |ē| + CAP (or the current |e|, if larger).
            let cap = (before[j].0[a].abs() + CAP).max(e0[j].0[a].abs() + 1e-6);
            let mut rows = abs_le(c, &t, 1.0, None, cap).to_vec();
            match goal {
                Goal::Worst if !angle => rows.extend(abs_le(c, &t, w[a], Some(n), 0.0)),
                Goal::AxisSum { hold } => {
                    rows.extend(abs_le(c, &t, 1.0, Some(n + a), 0.0));
                    if !angle {
                        rows.extend(abs_le(c, &t, w[a], None, hold));
                    }
                }
                Goal::Mean { hold, axis_hold } => {
                    rows.extend(abs_le(c, &t, 1.0, None, axis_hold[a]));
                    if !angle {
                        rows.extend(abs_le(c, &t, w[a], Some(n + 3 * j + a), 0.0));
                        rows.push((vec![(n + 3 * j + a, 1.0)], hold));
                    }
                }
                _ => {}
            }
            for (coef, rhs) in rows {
                row(coef, rhs, &mut dense, &mut b);
            }
        }
    }
    let n_lin = b.len();
    let mut cones = vec![SupportedConeT::NonnegativeConeT(n_lin)];
    if angle {
        for j in 0..m {
            // (t, ω) in the second-order cone: rows b − A x = s.
            match goal {
                Goal::Worst => row(vec![(n, -1.0)], 0.0, &mut dense, &mut b),
                Goal::AxisSum { hold } => row(vec![], hold, &mut dense, &mut b),
                Goal::Mean { hold, .. } => {
                    row(vec![(n + j, -1.0)], 0.0, &mut dense, &mut b);
                    let _ = hold;
                }
            }
            for r in 0..3 {
                let (c, t) = lin(j, r, true);
                row(
                    t.iter().map(|&(k, v)| (k, -v)).collect(),
                    c,
                    &mut dense,
                    &mut b,
                );
            }
            cones.push(SupportedConeT::SecondOrderConeT(4));
        }
        if let Goal::Mean { hold, .. } = goal {
            // t_j ≤ hold, as a non-negative block of its own.
            let start = b.len();
            for j in 0..m {
                row(vec![(n + j, 1.0)], hold, &mut dense, &mut b);
            }
            cones.push(SupportedConeT::NonnegativeConeT(b.len() - start));
        }
    }
    let mut q = vec![0.0; nv];
    match goal {
        Goal::Worst => q[n] = 1.0,
        Goal::AxisSum { .. } => q[n..].copy_from_slice(&w),
        Goal::Mean { .. } => {
            // The mean of the per-point costs: angle, or the mean of the weighted |errors| over the axes.
            let per = if angle { 1.0 } else { 3.0 };
            q[n..].iter_mut().for_each(|v| *v = 1.0 / (m as f64 * per));
        }
    }
    let a = CscMatrix::from(&dense);
    let p = CscMatrix::<f64>::zeros((nv, nv));
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .unwrap();
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).unwrap();
    solver.solve();
    assert!(
        matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ),
        "{:?}",
        solver.solution.status
    );
    let x = &solver.solution.x;
    let u = (0..n).map(|k| u0[k] + x[k] / ARCSEC_PER_RAD).collect();
    (u, solver.solution.obj_val)
}

/// The exact figures of offsets `u`: (objective's worst, each axis's worst, mean cost), arcsec.
fn figures(sm: &Small, u: &[f64]) -> (f64, [f64; 3], f64) {
    let e = sm.errors(u);
    let w = sm.s.axis_weights;
    let angle = sm.s.objective == Objective::Angle;
    let bound = |x: &([f64; 3], [f64; 3])| {
        if angle {
            x.1.iter().map(|v| v * v).sum::<f64>().sqrt()
        } else {
            (0..3).fold(0.0f64, |m, a| m.max(w[a] * x.0[a].abs()))
        }
    };
    let cost = |x: &([f64; 3], [f64; 3])| {
        if angle {
            bound(x)
        } else {
            (0..3).map(|a| w[a] * x.0[a].abs()).sum::<f64>() / 3.0
        }
    };
    (
        e.iter().map(bound).fold(0.0, f64::max),
        std::array::from_fn(|a| e.iter().fold(0.0f64, |m, x| m.max(x.0[a].abs()))),
        e.iter().map(cost).sum::<f64>() / e.len() as f64,
    )
}

/// Solves a stage by re-linearising the dense program until the offsets settle.
fn settle(sm: &Small, u0: Vec<f64>, goal: Goal, before: &[([f64; 3], [f64; 3])]) -> Vec<f64> {
    let mut u = u0;
    for _ in 0..4 {
        u = dense_program(sm, &u, goal, before).0;
    }
    u
}

fn check(rig: Rig, objective: Objective) {
    check_small(Small::new(rig, objective));
}

fn check_small(sm: Small) {
    let objective = sm.s.objective;
    let tol = sm.s.tolerance_arcsec;
    let before = sm.errors(&vec![0.0; sm.n()]);
    let u1 = settle(&sm, vec![0.0; sm.n()], Goal::Worst, &before);
    let (w1, _, _) = figures(&sm, &u1);
    let u2 = settle(
        &sm,
        u1,
        Goal::AxisSum {
            hold: w1 + 0.1 * tol,
        },
        &before,
    );
    let (_, ax2, _) = figures(&sm, &u2);
    let axis_hold = ax2.map(|v| v + 0.1 * tol);
    let u3 = settle(
        &sm,
        u2,
        Goal::Mean {
            hold: w1 + 0.1 * tol,
            axis_hold,
        },
        &before,
    );
    let (w3, ax3, m3) = figures(&sm, &u3);

    let r = compensate(&sm.params, ModelKind::Exact, &sm.rig, &sm.s).unwrap();
    assert_eq!(r.table.grid().len(), 9);
    assert_eq!(3 * r.table.offsets().len(), sm.n());
    assert_eq!(r.table.is_3d(), !sm.phi.is_empty());
    let sum = |a: [f64; 3]| {
        a.iter()
            .zip(sm.s.axis_weights)
            .map(|(x, w)| x * w)
            .sum::<f64>()
    };
    eprintln!(
        "{objective}: worst {w1:.6} vs {:.6}; axis {ax2:?} vs {:?}; mean {m3:.6} vs {:.6} (test's final worst {w3:.6}, axes {ax3:?})",
        r.worst_first_stage_arcsec, r.axis_worst_after_arcsec, r.mean_after_arcsec
    );
    assert!(
        (r.worst_first_stage_arcsec - w1).abs() < 1e-3,
        "stage 1: {} vs {w1}",
        r.worst_first_stage_arcsec
    );
    // The (ψ, θ) table is the optimum of the program at the envelope's lowest φ with no
    // φ shift: measured here, by the test's own evaluator, on the library's offsets.
    let t: &CompensationTable = &r.table;
    let u: Vec<f64> = t.offsets().iter().flatten().copied().collect();
    let (lw, lax, lm) = figures(&sm, &u);
    assert!(lw <= w1 + tol + 1e-6, "stage 1 held: {lw} vs {w1}");
    assert!(
        (sum(lax) - sum(ax2)).abs() < 1e-3,
        "stage 2: {lax:?} vs {ax2:?}"
    );
    assert!((lm - m3).abs() < 1e-3, "stage 3: {lm} vs {m3}");
    // The φ table only ever lowers the figures (over its φ slices) below those at the
    // lowest φ with no shift.
    assert!(
        r.worst_after_arcsec <= lw + 1e-6,
        "{} vs {lw}",
        r.worst_after_arcsec
    );
    assert!(
        r.mean_after_arcsec <= lm + 1e-6,
        "{} vs {lm}",
        r.mean_after_arcsec
    );
    // And the promise itself, measured here at the library's table on the test's points.
    for (x, b) in sm.errors(&u).iter().zip(&before) {
        for a in 0..3 {
            assert!(
                x.0[a].abs() <= b.0[a].abs() + NO_WORSE_ARCSEC,
                "{:?} vs {:?}",
                x.0,
                b.0
            );
        }
    }
}

#[test]
fn the_table_is_the_optimum_of_its_constrained_problem_shipped_range() {
    for objective in [Objective::Axis, Objective::Angle] {
        check(problem().rig, objective);
    }
}

#[test]
fn the_table_is_the_optimum_of_its_constrained_problem_no_margin() {
    for objective in [Objective::Axis, Objective::Angle] {
        let mut rig = problem().rig;
        rig.joint_range = rig.envelope;
        check(rig, objective);
    }
}

/// The 3-D table: the instrument's mounting (20″, −15″) a rig error, offsets on
/// 3 × 3 × 2 nodes, both objectives, on the shipped and the no-margin range.
#[test]
fn the_3d_table_is_the_optimum_of_its_constrained_problem() {
    let mount = [20.0, -15.0].map(dockcal::model::arcsec_to_rad);
    for no_margin in [false, true] {
        for objective in [Objective::Axis, Objective::Angle] {
            let mut rig = problem().rig;
            if no_margin {
                rig.joint_range = rig.envelope;
            }
            check_small(Small::with_mount(rig, objective, mount));
        }
    }
}
