//! The uncertainty figures of a fit apart from the fit: the Cramér–Rao bound
//! of a design, the identifiability of the free parameters (the singular
//! values of the column-scaled Jacobian), and how far a point is from the
//! optimum of its normal equations in standard errors; and the report's
//! covariances from the sums its passes form ([`super::passes`]): the inverse
//! normal matrix, scaled by the residual variance when the noise is unknown,
//! and the robust sandwich.

use crate::model::{ModelKind, RigParams};
use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// The largest component, in standard errors, of the Gauss–Newton step
/// `ainv · g` (`ainv` the inverse of JᵀWJ, `g` the gradient JᵀWr, `s2` the
/// variance scale of the covariance `ainv · s2`): how far a point is from the
/// optimum of its normal equations. Not a number when any component is (a
/// final step whose confirmation must then fail; `f64::max` would drop it).
pub(super) fn step_in_sigmas(ainv: &DMatrix<f64>, g: &DVector<f64>, s2: f64) -> f64 {
    let step = ainv * g;
    (0..step.len())
        .map(|i| step[i].abs() / (ainv[(i, i)] * s2).sqrt().max(1e-300))
        .fold(0.0, |a: f64, b| {
            if a.is_nan() || b.is_nan() {
                f64::NAN
            } else {
                a.max(b)
            }
        })
}

/// The singular values (largest first) of the column-scaled Jacobian, from JᵀWJ.
pub(super) fn scaled_singular_values(info: &DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>, Vec<usize>) {
    let n = info.nrows();
    let d: Vec<f64> = (0..n).map(|i| info[(i, i)].max(1e-300).sqrt()).collect();
    let scaled = DMatrix::from_fn(n, n, |i, j| info[(i, j)] / (d[i] * d[j]));
    let eig = SymmetricEigen::new(scaled);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let sv = order
        .iter()
        .map(|&i| eig.eigenvalues[i].max(0.0).sqrt())
        .collect();
    (sv, eig.eigenvectors, order)
}

/// (JᵀWJ)⁻¹: by Cholesky, else by LU for a matrix not numerically positive
/// definite; `None` when singular.
pub(super) fn inverse_normal(a: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    a.clone()
        .cholesky()
        .map(|c| c.inverse())
        .or_else(|| a.clone().try_inverse())
}

/// The inverse normal matrix `ainv` scaled by the residual variance
/// `wss/(m − k)` (`wss` the weighted sum of squares of `m` residuals, `k`
/// free parameters): the covariance when the noise is unknown.
pub(super) fn scaled_by_residual_variance(
    ainv: &DMatrix<f64>,
    wss: f64,
    m: f64,
    k: f64,
) -> DMatrix<f64> {
    ainv * (wss / (m - k).max(1.0))
}

/// One axis' share of the robust sandwich: its normalised residuals' count
/// `n`, Σψ′(u), Σψ′(u)² and Σψ(u)².
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct AxisPsi {
    pub n: f64,
    pub s1: f64,
    pub s2: f64,
    pub p2: f64,
}

/// The robust sandwich covariance of `k` free parameters, per axis
/// (docs/MODEL.md §8.1): K²·A⁻¹BA⁻¹ with A = Σₐ mean(ψ′)ₐ·Mₐ,
/// B = Σₐ Σψ²ₐ/(nₐ − k/3)·Mₐ, Mₐ = ΣJ̃J̃ᵀ over axis a's residuals (`m`,
/// k × k), and Huber's small-sample factor K = 1 + (k/m)·var(ψ′)/mean(ψ′)²
/// over all m residuals. It takes each axis' normalised residuals as one
/// distribution (the noise model right up to a factor per axis, the factor
/// estimated from the residuals): Huber's (1981, §7.6) form of the sandwich,
/// whose per-axis scalar means carry about n − k/3 degrees of freedom each,
/// where the row-by-row ΣψᵢJ̃ᵢJ̃ᵢᵀ of 24 rows ranged 0.4–2× the Cramér–Rao
/// bound. Under the squared loss (ψ = u) it is the per-axis
/// residual-variance covariance. `None` when A is not positive definite, a
/// mean ψ′ is not positive, or the result is not finite.
pub(super) fn sandwich(m: &[DMatrix<f64>; 3], axes: &[AxisPsi; 3]) -> Option<DMatrix<f64>> {
    let k = m[0].nrows();
    let kf = k as f64;
    let (mut a, mut b) = (DMatrix::zeros(k, k), DMatrix::zeros(k, k));
    for (ma, ax) in m.iter().zip(axes) {
        if ax.n <= 0.0 {
            continue;
        }
        let mean = ax.s1 / ax.n;
        if mean.is_nan() || mean <= 0.0 {
            return None;
        }
        a += ma * mean;
        b += ma * (ax.p2 / (ax.n - kf / 3.0).max(1.0));
    }
    let (n, s1, s2) = axes.iter().fold((0.0, 0.0, 0.0), |(n, s1, s2), x| {
        (n + x.n, s1 + x.s1, s2 + x.s2)
    });
    let mean = s1 / n;
    if mean.is_nan() || mean <= 0.0 {
        return None;
    }
    let var = (s2 / n - mean * mean).max(0.0);
    let kh = 1.0 + (kf / n) * var / (mean * mean);
    let ainv = a.cholesky()?.inverse();
    let cov = &ainv * b * &ainv * (kh * kh);
    cov.iter().all(|v| v.is_finite()).then_some(cov)
}

/// The Cramér–Rao bound: standard deviations (rad) of the free parameters'
/// estimates for poses `cmds` measured with noise `sigma` (rad, per axis) on a
/// rig with parameters `truth`. Fixed parameters get `None`; so does every
/// parameter when the Fisher information is singular.
///
/// ```
/// use dockcal::calibrate::cramer_rao_std;
/// use dockcal::model::{arcsec_to_rad, rad_to_arcsec, JointAngles, ModelKind, RigParams};
/// // docs/MODEL.md §5.3: the paper's 24 groups, σ = 1″, δ ≈ 30″: std(δ₁) ≈ 3.96″.
/// let cmds: Vec<_> = [2.0, 4.0, 6.0, 10.0].iter().flat_map(|&p| (0..6).map(move |t| JointAngles::from_deg(p, 2.0 * t as f64, 0.0))).collect();
/// let truth = RigParams::from_arcsec(30.0, 30.0, 0.0, 0.0, 0.0);
/// let s = cramer_rao_std(&cmds, &truth, [arcsec_to_rad(1.0); 3], ModelKind::Exact, &[None; 5]);
/// assert!((rad_to_arcsec(s[0].unwrap()) - 3.96).abs() < 0.02);
/// ```
pub fn cramer_rao_std(
    cmds: &[crate::model::JointAngles],
    truth: &RigParams,
    sigma: [f64; 3],
    model: ModelKind,
    fixed: &[Option<f64>; 5],
) -> [Option<f64>; 5] {
    let free: Vec<usize> = (0..5).filter(|&k| fixed[k].is_none()).collect();
    let mut fisher = DMatrix::<f64>::zeros(free.len(), free.len());
    for c in cmds {
        let (_, jac) = model.attitude_jacobian(truth, c);
        for ax in 0..3 {
            for (i, &fi) in free.iter().enumerate() {
                for (j, &fj) in free.iter().enumerate() {
                    fisher[(i, j)] +=
                        jac.params[(ax, fi)] * jac.params[(ax, fj)] / (sigma[ax] * sigma[ax]);
                }
            }
        }
    }
    let mut out = [None; 5];
    if let Some(inv) = fisher.cholesky().map(|c| c.inverse()) {
        for (i, &fi) in free.iter().enumerate() {
            out[fi] = Some(inv[(i, i)].sqrt());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Under the squared loss (ψ(u) = u, ψ′ = 1, so K = 1) the per-axis
    /// sandwich is (XᵀX)⁻¹XᵀΩX(XᵀX)⁻¹ on the stacked design X with Ω the
    /// axes' residual variances sₐ² = Σu²/(n − k/3), formed here in full;
    /// with ψ′ varying, Huber's K scales it by K² and mean ψ′ divides A.
    #[test]
    fn the_sandwich_is_the_per_axis_variance_form_and_huber_k_scales_it() {
        let n = 40usize;
        let x =
            |ax: usize, i: usize| [1.0, (i as f64 / 7.0) * (1.0 + ax as f64), (ax as f64 - 1.0)];
        let u = |ax: usize, i: usize| ((i * 37 % 11) as f64 - 5.0) * (1.0 + ax as f64 / 2.0);
        let mut m: [DMatrix<f64>; 3] = std::array::from_fn(|_| DMatrix::zeros(3, 3));
        let mut axes = [AxisPsi::default(); 3];
        for ax in 0..3 {
            for i in 0..n {
                let r = DVector::from_row_slice(&x(ax, i));
                m[ax] += &r * r.transpose();
                axes[ax].n += 1.0;
                axes[ax].s1 += 1.0;
                axes[ax].s2 += 1.0;
                axes[ax].p2 += u(ax, i).powi(2);
            }
        }
        // Independently: the textbook (XᵀX)⁻¹ XᵀΩX (XᵀX)⁻¹ with Ω the axes' variances, on the stacked design.
        let rows: Vec<(usize, usize)> = (0..3).flat_map(|a| (0..n).map(move |i| (a, i))).collect();
        let xs = DMatrix::from_fn(rows.len(), 3, |r, j| x(rows[r].0, rows[r].1)[j]);
        let s2: Vec<f64> = (0..3)
            .map(|a| (0..n).map(|i| u(a, i).powi(2)).sum::<f64>() / (n as f64 - 1.0))
            .collect();
        let omega = DMatrix::from_fn(rows.len(), rows.len(), |r, c| {
            if r == c {
                s2[rows[r].0]
            } else {
                0.0
            }
        });
        let xtx = (xs.transpose() * &xs).try_inverse().unwrap();
        let want = &xtx * xs.transpose() * omega * &xs * &xtx;
        let got = sandwich(&m, &axes).unwrap();
        assert!((&got - &want).abs().max() < 1e-12 * want.abs().max());
        // Half the residuals with ψ′ = 1, half with ψ′ = 0.5: mean 0.75, var 0.0625.
        let mut half = axes;
        for a in &mut half {
            a.s1 = 0.75 * n as f64;
            a.s2 = 0.625 * n as f64;
        }
        let kf: f64 = 1.0 + (3.0 / (3.0 * n as f64)) * 0.0625 / 0.5625;
        let scaled = sandwich(&m, &half).unwrap();
        let expect = &want * (kf * kf / (0.75 * 0.75));
        assert!((&scaled - &expect).abs().max() < 1e-12 * want.abs().max());
        // Not positive definite, or no positive ψ′: no sandwich.
        assert!(sandwich(&m.clone().map(|a| -a), &axes).is_none());
        let mut none = axes;
        none[1].s1 = 0.0;
        assert!(sandwich(&m, &none).is_none());
    }

    /// The scaled inverse normal is (XᵀX)⁻¹·RSS/(m − k), the textbook
    /// least-squares covariance; a singular matrix has no inverse.
    #[test]
    fn the_inverse_normal_and_its_scaling() {
        let a = DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 3.0]);
        let inv = inverse_normal(&a).unwrap();
        assert!((&a * &inv - DMatrix::identity(2, 2)).abs().max() < 1e-15);
        let c = scaled_by_residual_variance(&inv, 12.0, 8.0, 2.0);
        assert!((c[(0, 1)] - inv[(0, 1)] * 2.0).abs() < 1e-15);
        assert!(inverse_normal(&DMatrix::from_element(2, 2, 1.0)).is_none());
    }
}
