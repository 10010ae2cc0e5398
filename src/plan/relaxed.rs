//! The relaxed design without a PSD cone: the multiplicative algorithm with a
//! vertex-direction (Fedorov–Wynn) step each iteration, certified by the
//! general equivalence theorem.
//!
//! With `g_i(w)` the directional derivative of the criterion towards candidate
//! `i` — `d_i = tr(M⁻¹ Mᵢ)` for D, `φ_i = tr(M⁻² Mᵢ)` for A — a design is
//! optimal iff `max g_i = t` with `t = m` (D) or `t = tr M⁻¹` (A), and in general
//! its efficiency against the optimum is at least `m / max d_i` (D) and
//! `tr M⁻¹ / max φ_i` (A) (docs/MODEL.md §12.2). The algorithm stops when
//! `max g_i ≤ t (1 + ε)` over every candidate.

use super::{Criterion, Infos, Method, PlanError, PlanSettings, RelaxedSummary};
use nalgebra::DMatrix;

/// `Σ_ab A_ab B_ab` for a k × k `a` and a row-major `b`.
fn inner(a: &DMatrix<f64>, b: &[f64]) -> f64 {
    let k = a.nrows();
    let mut s = 0.0;
    for r in 0..k {
        for c in 0..k {
            s += a[(r, c)] * b[r * k + c];
        }
    }
    s
}

/// The matrix `G` with `gᵢ = ⟨G, Mᵢ⟩` and the target `t` at information `m`, or `None` if singular.
fn gradient(c: Criterion, m: &DMatrix<f64>) -> Option<(DMatrix<f64>, f64)> {
    let inv = m.clone().cholesky()?.inverse();
    Some(match c {
        Criterion::A => {
            let t = inv.trace();
            (&inv * &inv, t)
        }
        _ => (inv, m.nrows() as f64),
    })
}

/// The best step `α ∈ [0, 1)` from `m` towards `mj` (`(1 − α) m + α mj`).
fn step(c: Criterion, m: &DMatrix<f64>, mj: &[f64], dj: f64) -> f64 {
    let k = m.nrows() as f64;
    if c == Criterion::D {
        // Closed form (Fedorov 1972): α = (d/m − 1) / (d − 1).
        return ((dj / k - 1.0) / (dj - 1.0)).clamp(0.0, 0.999);
    }
    let mj = DMatrix::from_row_slice(m.nrows(), m.nrows(), mj);
    let f = |a: f64| super::loss(c, &(m * (1.0 - a) + &mj * a)).unwrap_or(f64::INFINITY);
    // Golden section: the loss is convex in α.
    let (mut lo, mut hi) = (0.0f64, 0.999f64);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..40 {
        if f1 < f2 {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - g * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + g * (hi - lo);
            f2 = f(x2);
        }
    }
    let a = 0.5 * (lo + hi);
    if f(a) < f(0.0) {
        a
    } else {
        0.0
    }
}

/// The design's state over the active candidates.
struct State {
    active: Vec<usize>,
    w: Vec<f64>,
}

impl State {
    fn information(&self, infos: &Infos) -> DMatrix<f64> {
        infos.sum(self.active.iter().copied().zip(self.w.iter()))
    }
}

/// One iteration: a vertex-direction step towards the largest `gᵢ`, then a
/// multiplicative update; returns `max gᵢ / t` over the active set before it.
fn iterate(st: &mut State, infos: &Infos, c: Criterion) -> Option<f64> {
    let m = st.information(infos);
    let (gm, t) = gradient(c, &m)?;
    let g: Vec<f64> = st
        .active
        .iter()
        .map(|&i| inner(&gm, infos.get(i)))
        .collect();
    let (jmax, gmax) = g
        .iter()
        .copied()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
    let ratio = gmax / t;
    if c == Criterion::D && ratio > 1.0 {
        // Harman & Pronzato (2007): a candidate with d below this supports no D-optimal design.
        let kf = m.nrows() as f64;
        let d = ratio - 1.0;
        let h = kf * (1.0 + d / 2.0 - (d * (4.0 + d - 4.0 / kf)).max(0.0).sqrt() / 2.0);
        let keep: Vec<bool> = g
            .iter()
            .enumerate()
            .map(|(i, &x)| x >= h || i == jmax)
            .collect();
        if keep.iter().filter(|&&x| x).count() < st.active.len() {
            let mut it = keep.iter();
            st.active.retain(|_| *it.next().unwrap());
            let mut it = keep.iter();
            st.w.retain(|_| *it.next().unwrap());
            let s: f64 = st.w.iter().sum();
            st.w.iter_mut().for_each(|x| *x /= s);
            return Some(ratio);
        }
    }
    let a = step(c, &m, infos.get(st.active[jmax]), gmax);
    st.w.iter_mut().for_each(|x| *x *= 1.0 - a);
    st.w[jmax] += a;
    let m2 = st.information(infos);
    let (gm2, t2) = gradient(c, &m2)?;
    let p = if c == Criterion::A { 0.5 } else { 1.0 };
    let mut total = 0.0;
    for (wi, &i) in st.w.iter_mut().zip(&st.active) {
        *wi *= (inner(&gm2, infos.get(i)) / t2).max(0.0).powf(p);
        total += *wi;
    }
    st.w.iter_mut().for_each(|x| *x /= total);
    Some(ratio)
}

/// `gᵢ / t` of every candidate at information `m`, or `None` if singular.
pub(crate) fn directional(infos: &Infos, c: Criterion, m: &DMatrix<f64>) -> Option<Vec<f64>> {
    let (gm, t) = gradient(c, m)?;
    Some(
        (0..infos.len())
            .map(|i| inner(&gm, infos.get(i)) / t)
            .collect(),
    )
}

/// Drops the active candidates whose weight has fallen below 1e-7 of the
/// largest (the final certificate over every candidate brings back any that
/// the optimum needs).
fn prune(st: &mut State) {
    let wmax = st.w.iter().copied().fold(0.0, f64::max);
    let keep: Vec<bool> = st.w.iter().map(|&x| x >= 1e-7 * wmax).collect();
    let mut it = keep.iter();
    st.active.retain(|_| *it.next().unwrap());
    st.w.retain(|&x| x >= 1e-7 * wmax);
    let s: f64 = st.w.iter().sum();
    st.w.iter_mut().for_each(|x| *x /= s);
}

/// `max gᵢ / t` over every candidate, and the candidates above `limit`.
pub(crate) fn certify(
    infos: &Infos,
    c: Criterion,
    m: &DMatrix<f64>,
    limit: f64,
) -> Option<(f64, Vec<usize>)> {
    let (gm, t) = gradient(c, m)?;
    let mut worst = f64::NEG_INFINITY;
    let mut above = Vec::new();
    for i in 0..infos.len() {
        let r = inner(&gm, infos.get(i)) / t;
        worst = worst.max(r);
        if r > limit {
            above.push(i);
        }
    }
    Some((worst, above))
}

/// Solves the relaxed D or A design to `max gᵢ ≤ t (1 + ε)`; returns the weights over
/// every candidate (summing to 1) and the summary.
///
/// ```
/// use dockcal::plan::{candidates, relaxed, Criterion, Infos, PaperTerms, PlanSettings};
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
/// let (c, _) = candidates(&JointBox { psi: iv, theta: iv, phi: iv }, 5.0);
/// let infos = Infos::new(&PaperTerms::at_zero(), &c, [1.0; 3]);
/// let (w, s) = relaxed::solve(&infos, Criterion::D, &PlanSettings::default()).unwrap();
/// assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
/// assert!(s.efficiency_bound.unwrap() >= 1.0 / (1.0 + 1e-4));
/// ```
pub fn solve(
    infos: &Infos,
    c: Criterion,
    s: &PlanSettings,
) -> Result<(Vec<f64>, RelaxedSummary), PlanError> {
    let n = infos.len();
    let mut st = State {
        active: (0..n).collect(),
        w: vec![1.0 / n as f64; n],
    };
    let singular = || PlanError::Unidentifiable("terms the relaxed design left singular".into());
    let limit = 1.0 + s.tolerance;
    let mut ratio = f64::INFINITY;
    for it in 1..=s.max_iterations {
        ratio = iterate(&mut st, infos, c).ok_or_else(singular)?;
        if it % 20 == 0 {
            prune(&mut st);
        }
        if ratio > limit {
            continue;
        }
        let m = st.information(infos);
        let (worst, above) = certify(infos, c, &m, limit).ok_or_else(singular)?;
        if above.is_empty() {
            let mut w = vec![0.0; n];
            for (&i, &x) in st.active.iter().zip(&st.w) {
                w[i] = x;
            }
            let value = match c {
                Criterion::A => m.clone().cholesky().ok_or_else(singular)?.inverse().trace(),
                _ => -super::loss(c, &m).ok_or_else(singular)?,
            };
            let summary = RelaxedSummary {
                method: Method::Multiplicative,
                iterations: it,
                solver_status: None,
                support: w.iter().filter(|&&x| x > 1e-4).count(),
                value,
                efficiency_bound: Some(1.0 / worst),
            };
            return Ok((w, summary));
        }
        // A candidate screened out has come back: let the vertex steps reach it.
        for i in above {
            if !st.active.contains(&i) {
                st.active.push(i);
                st.w.push(0.0);
            }
        }
    }
    Err(PlanError::NotConverged {
        iterations: s.max_iterations,
        ratio,
        tolerance: s.tolerance,
    })
}
