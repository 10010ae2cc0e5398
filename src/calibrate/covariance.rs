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

/// The robust sandwich covariance of `k` free parameters,
/// K²·m/(m−k)·A⁻¹BA⁻¹, from the sums over the `m` normalised residuals u
/// and their rows J̃ = √w·J: `a` = A = Σψ′(u)·J̃J̃ᵀ, `b` = B = Σψ(u)²·J̃J̃ᵀ
/// (k × k), `[s1, s2]` = [Σψ′, Σψ′²], and Huber's small-sample factor
/// K = 1 + (k/m)·var(ψ′)/mean(ψ′)². `None` when A is not positive definite,
/// mean ψ′ is not positive, or the result is not finite.
pub(super) fn sandwich(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    [s1, s2]: [f64; 2],
    m: usize,
) -> Option<DMatrix<f64>> {
    let k = a.nrows();
    let ainv = a.clone().cholesky()?.inverse();
    let m = m as f64;
    let mean = s1 / m;
    if mean.is_nan() || mean <= 0.0 {
        return None;
    }
    let var = (s2 / m - mean * mean).max(0.0);
    let kf = 1.0 + (k as f64 / m) * var / (mean * mean);
    let cov = &ainv * b * &ainv * (kf * kf * m / (m - k as f64).max(1.0));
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

    /// Under the squared loss (ψ(u) = u, ψ′ = 1, so K = 1) the sandwich is the
    /// HC1 estimator m/(m−k)·Σᵢ uᵢ²·ℓᵢℓᵢᵀ written through each row's influence
    /// vector ℓᵢ = (XᵀX)⁻¹xᵢ; with ψ′ varying, Huber's K scales it by K².
    #[test]
    fn the_sandwich_is_hc1_and_huber_k_scales_it() {
        let m = 40usize;
        let x = DMatrix::from_fn(m, 2, |i, j| if j == 0 { 1.0 } else { i as f64 / 7.0 });
        let u: Vec<f64> = (0..m)
            .map(|i| ((i * 37 % 11) as f64 - 5.0) * (1.0 + i as f64 / 20.0))
            .collect();
        let xtx = x.transpose() * &x;
        let mut b = DMatrix::zeros(2, 2);
        for i in 0..m {
            let r = x.row(i).transpose();
            b += &r * r.transpose() * (u[i] * u[i]);
        }
        let inv = xtx.clone().try_inverse().unwrap();
        let mut hc1 = DMatrix::zeros(2, 2);
        for i in 0..m {
            let l = &inv * x.row(i).transpose();
            hc1 += &l * l.transpose() * (u[i] * u[i]);
        }
        hc1 *= m as f64 / (m - 2) as f64;
        let got = sandwich(&xtx, &b, [m as f64, m as f64], m).unwrap();
        assert!((&got - &hc1).abs().max() < 1e-12 * hc1.abs().max());
        // Half the rows with ψ′ = 1, half with ψ′ = 0.5: mean 0.75, var 0.0625.
        let (s1, s2) = (0.75 * m as f64, (0.5 + 0.125) * m as f64);
        let kf: f64 = 1.0 + (2.0 / m as f64) * 0.0625 / 0.5625;
        let scaled = sandwich(&xtx, &b, [s1, s2], m).unwrap();
        assert!((&scaled - &hc1 * (kf * kf)).abs().max() < 1e-12 * hc1.abs().max());
        // Not positive definite, or no positive ψ′: no sandwich.
        assert!(sandwich(&(-&xtx), &b, [m as f64; 2], m).is_none());
        assert!(sandwich(&xtx, &b, [0.0, 0.0], m).is_none());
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
