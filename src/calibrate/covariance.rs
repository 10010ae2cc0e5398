//! The uncertainty figures of a fit apart from the fit: the Cramér–Rao bound
//! of a design, the identifiability of the free parameters (the singular
//! values of the column-scaled Jacobian), and how far a point is from the
//! optimum of its normal equations in standard errors. (The report's
//! covariances, the inverse normal matrix and the robust sandwich, are formed
//! in its residual pass: [`super::report`].)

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
