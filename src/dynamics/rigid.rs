//! Equations of motion of the hanger frame and mandrel, derived from the
//! kinetic energy of Eq. 13 for a general inertia, in the Z-Y-X angles of
//! Eq. 1 (singular only at θ = ±90°, far outside the envelope), and an
//! independent quaternion / Euler's-equations formulation to check them.
//!
//! With q = (ψ, θ, φ) and R = Rz(ψ)·Ry(θ)·Rx(φ), the mandrel's body rates are
//! ω = W(θ, φ)·q̇ with columns
//! W_ψ = (−sin θ, cos θ sin φ, cos θ cos φ), W_θ = (0, cos φ, −sin φ), W_φ = (1, 0, 0).
//! The kinetic energy is T = ½ J_z ψ̇² + ½ ωᵀ·diag(A, B, C)·ω = ½ q̇ᵀ M(q) q̇ with
//! M = Wᵀ diag(A, B, C) W + J_z e_ψ e_ψᵀ, and Lagrange's equations give
//! M q̈ = τ − Ṁ q̇ + ½ (q̇ᵀ ∂M/∂q_k q̇)_k, with ∂M/∂q_k from ∂W/∂q_k in closed form.
//! (Eqs. 16–17 of the paper are not used: docs/MODEL.md, errata 7–8, and §9.1.)

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// The inertias of the moving parts (kg·m²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertias {
    /// Hanger frame about its yaw axis.
    pub jz: f64,
    /// Mandrel principal inertias A, B, C about its body axes ξ, η, ζ.
    pub abc: [f64; 3],
}

/// W(θ, φ) and its partial derivatives by θ and φ.
fn w_and_partials(theta: f64, phi: f64) -> (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    #[rustfmt::skip]
    let w = Matrix3::new(
        -st,      0.0, 1.0,
        ct * sp,  cp,  0.0,
        ct * cp, -sp,  0.0,
    );
    #[rustfmt::skip]
    let dw_dtheta = Matrix3::new(
        -ct,      0.0, 0.0,
        -st * sp, 0.0, 0.0,
        -st * cp, 0.0, 0.0,
    );
    #[rustfmt::skip]
    let dw_dphi = Matrix3::new(
        0.0,      0.0, 0.0,
        ct * cp, -sp,  0.0,
        -ct * sp, -cp, 0.0,
    );
    (w, dw_dtheta, dw_dphi)
}

/// The mandrel's body angular velocity for joint rates `qd` at angles `q` (ψ, θ, φ).
///
/// ```
/// // At ψ = θ = φ = 0 the body rates are (φ̇, θ̇, ψ̇).
/// let w = dockcal::dynamics::rigid::body_rates(&[0.0; 3], &[1.0, 2.0, 3.0]);
/// assert_eq!((w.x, w.y, w.z), (3.0, 2.0, 1.0));
/// ```
pub fn body_rates(q: &[f64; 3], qd: &[f64; 3]) -> Vector3<f64> {
    w_and_partials(q[1], q[2]).0 * Vector3::new(qd[0], qd[1], qd[2])
}

impl Inertias {
    /// The mass matrix M(q).
    ///
    /// ```
    /// use dockcal::dynamics::rigid::Inertias;
    /// let i = Inertias { jz: 3.95, abc: [37.78, 3.75, 37.78] };
    /// let m = i.mass_matrix(&[0.1, 0.0, 0.05]);
    /// assert!((m - m.transpose()).abs().max() < 1e-14);
    /// assert!(m.cholesky().is_some());
    /// ```
    pub fn mass_matrix(&self, q: &[f64; 3]) -> Matrix3<f64> {
        let (w, _, _) = w_and_partials(q[1], q[2]);
        self.mass_from_w(&w)
    }

    fn mass_from_w(&self, w: &Matrix3<f64>) -> Matrix3<f64> {
        let i = Matrix3::from_diagonal(&Vector3::from(self.abc));
        let mut m = w.transpose() * i * w;
        m[(0, 0)] += self.jz;
        m
    }

    /// Kinetic energy T(q, q̇) (J).
    pub fn kinetic_energy(&self, q: &[f64; 3], qd: &[f64; 3]) -> f64 {
        let v = Vector3::from(*qd);
        0.5 * v.dot(&(self.mass_matrix(q) * v))
    }

    /// Joint accelerations q̈ under generalised forces `tau` (N·m).
    pub fn accelerations(&self, q: &[f64; 3], qd: &[f64; 3], tau: &[f64; 3]) -> [f64; 3] {
        let (w, dwt, dwp) = w_and_partials(q[1], q[2]);
        let i = Matrix3::from_diagonal(&Vector3::from(self.abc));
        let m = self.mass_from_w(&w);
        let dm = |dw: &Matrix3<f64>| dw.transpose() * i * w + w.transpose() * i * dw;
        // ∂M/∂ψ = 0; ∂M/∂θ, ∂M/∂φ.
        let (dm_t, dm_p) = (dm(&dwt), dm(&dwp));
        let v = Vector3::from(*qd);
        let mdot_v = (dm_t * qd[1] + dm_p * qd[2]) * v;
        let grad = Vector3::new(0.0, 0.5 * v.dot(&(dm_t * v)), 0.5 * v.dot(&(dm_p * v)));
        let rhs = Vector3::from(*tau) - mdot_v + grad;
        let a = m
            .cholesky()
            .map(|c| c.solve(&rhs))
            .unwrap_or_else(|| m.lu().solve(&rhs).unwrap_or_else(Vector3::zeros));
        [a[0], a[1], a[2]]
    }
}

/// The rotation R = Rz(ψ)·Ry(θ)·Rx(φ) of Eq. 1.
///
/// ```
/// use dockcal::dynamics::rigid::rotation_zyx;
/// let r = rotation_zyx(&[0.0, 0.0, 0.3]);
/// assert!((r - dockcal::model::rot_x(0.3)).abs().max() < 1e-15);
/// ```
pub fn rotation_zyx(q: &[f64; 3]) -> Matrix3<f64> {
    let (ps, pc) = q[0].sin_cos();
    let (ts, tc) = q[1].sin_cos();
    let (fs, fc) = q[2].sin_cos();
    let rz = Matrix3::new(pc, -ps, 0.0, ps, pc, 0.0, 0.0, 0.0, 1.0);
    let ry = Matrix3::new(tc, 0.0, ts, 0.0, 1.0, 0.0, -ts, 0.0, tc);
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, fc, -fs, 0.0, fs, fc);
    rz * ry * rx
}

/// The independent check: a torque-free rigid body with principal inertias
/// `abc` (no hanger frame, J_z = 0), as a unit quaternion and body rates under
/// Euler's equations I ω̇ = −ω × I ω. State: (w, x, y, z, ωx, ωy, ωz).
///
/// ```
/// // Spinning about a principal axis is steady.
/// let d = dockcal::dynamics::rigid::euler_rhs(&[1.0, 2.0, 3.0], &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5]);
/// assert_eq!(&d[4..], &[0.0, 0.0, 0.0]);
/// ```
pub fn euler_rhs(abc: &[f64; 3], y: &[f64; 7]) -> [f64; 7] {
    let q = Quaternion::new(y[0], y[1], y[2], y[3]);
    let w = Vector3::new(y[4], y[5], y[6]);
    let qd = q * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5;
    let iw = Vector3::new(abc[0] * w.x, abc[1] * w.y, abc[2] * w.z);
    let wd = -w.cross(&iw);
    [
        qd.w,
        qd.i,
        qd.j,
        qd.k,
        wd.x / abc[0],
        wd.y / abc[1],
        wd.z / abc[2],
    ]
}

/// The rotation of a quaternion state.
pub fn quaternion_rotation(y: &[f64; 7]) -> Matrix3<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(y[0], y[1], y[2], y[3]))
        .to_rotation_matrix()
        .into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Lagrangian accelerations equal those from a finite-difference Lagrangian.
    #[test]
    fn accelerations_match_finite_difference_lagrangian() {
        let inert = Inertias {
            jz: 3.95,
            abc: [37.78, 3.75, 20.0],
        };
        let q = [0.3, -0.2, 0.7];
        let qd = [0.1, -0.05, 0.2];
        let tau = [0.5, -0.3, 0.1];
        let a = inert.accelerations(&q, &qd, &tau);
        // d/dt(∂T/∂q̇) − ∂T/∂q = τ, with ∂T/∂q̇ = M q̇: check M q̈ + Ṁ q̇ − ∂T/∂q = τ by differences.
        let h = 1e-6;
        let t_of = |q: &[f64; 3]| inert.kinetic_energy(q, &qd);
        let m = inert.mass_matrix(&q);
        let qn: [f64; 3] = std::array::from_fn(|i| q[i] + h * qd[i]);
        let qp: [f64; 3] = std::array::from_fn(|i| q[i] - h * qd[i]);
        let mdot = (inert.mass_matrix(&qn) - inert.mass_matrix(&qp)) / (2.0 * h);
        let v = Vector3::from(qd);
        let lhs = m * Vector3::from(a) + mdot * v;
        for k in 0..3 {
            let mut a1 = q;
            let mut a2 = q;
            a1[k] += h;
            a2[k] -= h;
            let dtdq = (t_of(&a1) - t_of(&a2)) / (2.0 * h);
            assert!(
                (lhs[k] - dtdq - tau[k]).abs() < 1e-7,
                "k = {k}: {} vs {}",
                lhs[k] - dtdq,
                tau[k]
            );
        }
    }

    #[test]
    fn body_rates_match_rotation_derivative() {
        let q = [0.2, 0.1, -0.3];
        let qd = [0.4, -0.2, 0.3];
        let h = 1e-6;
        let rp = rotation_zyx(&std::array::from_fn(|i| q[i] + h * qd[i]));
        let rm = rotation_zyx(&std::array::from_fn(|i| q[i] - h * qd[i]));
        let r = rotation_zyx(&q);
        let omega_hat = r.transpose() * (rp - rm) / (2.0 * h);
        let w = body_rates(&q, &qd);
        assert!((omega_hat[(2, 1)] - w.x).abs() < 1e-8);
        assert!((omega_hat[(0, 2)] - w.y).abs() < 1e-8);
        assert!((omega_hat[(1, 0)] - w.z).abs() < 1e-8);
    }
}
