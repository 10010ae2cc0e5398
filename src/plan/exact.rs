//! From weights to N poses: efficient rounding (Pukelsheim & Rieder 1992),
//! then Fedorov exchange steps (one pose out, the best candidate in) while
//! the criterion improves.

use super::{loss, Criterion, Infos, PlanError, PlanSettings};
use nalgebra::DMatrix;

/// The efficient rounding of weights `w` to `n` counts: `⌈(n − l/2) wᵢ⌉` on
/// the support of size `l`, then counts added where `cᵢ / wᵢ` is smallest
/// or taken where `(cᵢ − 1) / wᵢ` is largest until they sum to `n`.
///
/// ```
/// let c = dockcal::plan::exact::efficient_rounding(&[0.5, 0.25, 0.25, 0.0], 8);
/// assert_eq!(c, vec![(0, 4), (1, 2), (2, 2)]);
/// ```
pub fn efficient_rounding(w: &[f64], n: usize) -> Vec<(usize, u32)> {
    let wmax = w.iter().copied().fold(0.0, f64::max);
    let support: Vec<usize> = (0..w.len()).filter(|&i| w[i] > 1e-6 * wmax).collect();
    let l = support.len() as f64;
    let total: f64 = support.iter().map(|&i| w[i]).sum();
    let wi = |i: usize| w[i] / total;
    let mut c: Vec<u32> = support
        .iter()
        .map(|&i| ((n as f64 - l / 2.0) * wi(i)).ceil().max(0.0) as u32)
        .collect();
    let mut sum: usize = c.iter().map(|&x| x as usize).sum();
    while sum < n {
        let j = (0..c.len())
            .min_by(|&a, &b| {
                (c[a] as f64 / wi(support[a])).total_cmp(&(c[b] as f64 / wi(support[b])))
            })
            .unwrap();
        c[j] += 1;
        sum += 1;
    }
    while sum > n {
        let j = (0..c.len())
            .filter(|&a| c[a] > 0)
            .max_by(|&a, &b| {
                ((c[a] - 1) as f64 / wi(support[a]))
                    .total_cmp(&((c[b] - 1) as f64 / wi(support[b])))
            })
            .unwrap();
        c[j] -= 1;
        sum -= 1;
    }
    support.into_iter().zip(c).filter(|&(_, x)| x > 0).collect()
}

/// The loss of an unnormalised information, singular as +∞.
fn loss_or_inf(c: Criterion, m: &DMatrix<f64>) -> f64 {
    loss(c, m).unwrap_or(f64::INFINITY)
}

/// The D or A loss of a row-major k × k matrix in `m`, overwritten by its
/// Cholesky factor (−log det, or tr M⁻¹ = ‖L⁻¹‖²_F); +∞ when not positive definite.
fn flat_loss(c: Criterion, m: &mut [f64], k: usize) -> f64 {
    for j in 0..k {
        let mut d = m[j * k + j];
        for p in 0..j {
            d -= m[j * k + p] * m[j * k + p];
        }
        if d.is_nan() || d <= 0.0 {
            return f64::INFINITY;
        }
        let d = d.sqrt();
        m[j * k + j] = d;
        for i in j + 1..k {
            let mut v = m[i * k + j];
            for p in 0..j {
                v -= m[i * k + p] * m[j * k + p];
            }
            m[i * k + j] = v / d;
        }
    }
    if c == Criterion::D {
        // One logarithm of the product (the diagonal's sum of logs where it would leave f64's range).
        let prod: f64 = (0..k).map(|j| m[j * k + j]).product();
        if prod.is_normal() {
            return -2.0 * prod.ln();
        }
        return -2.0 * (0..k).map(|j| m[j * k + j].ln()).sum::<f64>();
    }
    // Column e of L⁻¹ by forward substitution (only rows ≥ e are nonzero).
    let mut total = 0.0;
    let mut x = [0.0f64; 64];
    for e in 0..k {
        for i in e..k {
            let mut v = if i == e { 1.0 } else { 0.0 };
            for p in e..i {
                v -= m[i * k + p] * x[p];
            }
            x[i] = v / m[i * k + i];
            total += x[i] * x[i];
        }
    }
    total
}

/// The loss of `m` (row-major k × k), by the flat Cholesky for D and A.
fn any_loss(c: Criterion, m: &[f64], k: usize, buf: &mut [f64]) -> f64 {
    if c == Criterion::E || k > 64 {
        return loss_or_inf(c, &DMatrix::from_row_slice(k, k, m));
    }
    buf.copy_from_slice(m);
    flat_loss(c, buf, k)
}

/// The best single exchange of a design `counts` (candidate, count): the
/// pose to remove, the candidate to add, and the loss after, if it improves.
/// With `forced = Some(r)` only entry r is removed and the best swap is
/// returned even if it does not improve; a candidate at `cap` is never added.
fn best_exchange(
    infos: &Infos,
    counts: &[(usize, u32)],
    pool: &[usize],
    c: Criterion,
    cap: u32,
    forced: Option<usize>,
) -> Option<(usize, usize, f64)> {
    use rayon::prelude::*;
    let k = infos.k;
    let m = count_sum(infos, counts);
    let flat: Vec<f64> = m.transpose().iter().copied().collect();
    let mut buf = vec![0.0; k * k];
    let now = any_loss(c, &flat, k, &mut buf);
    let best = counts
        .par_iter()
        .enumerate()
        .filter(|(r, _)| forced.is_none_or(|f| f == *r))
        .map(|(r, &(i, _))| {
            let out: Vec<f64> = flat.iter().zip(infos.get(i)).map(|(a, b)| a - b).collect();
            let (mut trial, mut buf) = (vec![0.0; k * k], vec![0.0; k * k]);
            let mut best = (usize::MAX, f64::INFINITY);
            for &a in pool {
                if a == i || counts.iter().any(|&(j, n)| j == a && n >= cap) {
                    continue;
                }
                for ((t, o), x) in trial.iter_mut().zip(&out).zip(infos.get(a)) {
                    *t = o + x;
                }
                let v = any_loss(c, &trial, k, &mut buf);
                if v < best.1 {
                    best = (a, v);
                }
            }
            (r, best.0, best.1)
        })
        .min_by(|a, b| a.2.total_cmp(&b.2))?;
    // From a singular design (loss +∞) any finite loss improves.
    let improves =
        best.2.is_finite() && (now.is_infinite() || best.2 < now - 1e-12 * now.abs().max(1.0));
    ((improves || forced.is_some()) && best.1 != usize::MAX).then_some(best)
}

/// `Σ nᵢ Mᵢ` of a design of counts.
fn count_sum(infos: &Infos, counts: &[(usize, u32)]) -> DMatrix<f64> {
    let w: Vec<(usize, f64)> = counts.iter().map(|&(i, n)| (i, n as f64)).collect();
    infos.sum(w.iter().map(|(i, x)| (*i, x)))
}

/// The candidates an exchange may bring in: for D and A those whose
/// directional derivative at the relaxed design is at least half its
/// largest (an optimal design's points have it at the largest), for E the
/// relaxed support.
fn pool(infos: &Infos, w: &[f64], c: Criterion) -> Vec<usize> {
    let wmax = w.iter().copied().fold(0.0, f64::max);
    let support = || (0..w.len()).filter(|&i| w[i] > 1e-3 * wmax).collect();
    if c == Criterion::E {
        return support();
    }
    let m = infos.sum(w.iter().enumerate());
    match super::relaxed::directional(infos, c, &m) {
        Some(g) => {
            let gmax = g.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (0..g.len()).filter(|&i| g[i] >= 0.5 * gmax).collect()
        }
        None => support(),
    }
}

/// ```
/// use dockcal::plan::{candidates, exact, relaxed, Criterion, Infos, PaperTerms, PlanSettings};
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
/// let (c, _) = candidates(&JointBox { psi: iv, theta: iv, phi: iv }, 5.0);
/// let infos = Infos::new(&PaperTerms::at_zero(), &c, [1.0; 3]);
/// let s = PlanSettings::default();
/// let (w, _) = relaxed::solve(&infos, Criterion::A, &s).unwrap();
/// let counts = exact::round_and_exchange(&infos, &w, 10, Criterion::A, &s).unwrap();
/// assert_eq!(counts.iter().map(|&(_, n)| n).sum::<u32>(), 10);
/// assert!(counts.iter().all(|&(_, n)| n <= 2)); // at most ⌈10 / 5⌉ per pose
/// ```
///
/// Rounds weights `w` to `n` poses and improves them by exchange steps. No
/// pose carries more than ⌈n / k⌉ of the n: the optima here are not unique,
/// and a design on fewer than k distinct poses leans wholly on the model.
pub fn round_and_exchange(
    infos: &Infos,
    w: &[f64],
    n: usize,
    c: Criterion,
    s: &PlanSettings,
) -> Result<Vec<(usize, u32)>, PlanError> {
    let mut counts = efficient_rounding(w, n);
    let pool = pool(infos, w, c);
    let cap = n.div_ceil(infos.k) as u32;
    let mut steps = 0;
    loop {
        // First bring every pose down to the cap, then improve while steps remain.
        let forced = counts.iter().position(|&(_, x)| x > cap);
        if forced.is_none() && steps >= s.exchange_steps {
            break;
        }
        steps += 1;
        let Some((r, add, _)) = best_exchange(infos, &counts, &pool, c, cap, forced) else {
            break;
        };
        counts[r].1 -= 1;
        match counts.iter_mut().find(|(i, _)| *i == add) {
            Some(x) => x.1 += 1,
            None => counts.push((add, 1)),
        }
        counts.retain(|&(_, x)| x > 0);
    }
    if loss(c, &count_sum(infos, &counts)).is_none() {
        return Err(PlanError::SingularDesign(n));
    }
    Ok(counts)
}
