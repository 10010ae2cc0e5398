//! The exact chain prepared once per parameter vector: what every row of a fit
//! or a table evaluation shares.

use super::*;

/// A model at one parameter vector, with what depends on the parameters
/// alone computed once ([`ModelKind::prepare`]): the yaw axis `n`, `[n]×`,
/// `n nᵀ`, and for ∂n/∂δ₁, ∂n/∂δ₂ the matrices `[v]×` and
/// `v nᵀ + n vᵀ − 2 (v·n) I` of ∂Rot/∂n. Its results equal
/// [`ModelKind::attitude`] and [`ModelKind::attitude_jacobian`] at the same
/// parameters (the same operations, in the same order, on the same values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreparedModel {
    kind: ModelKind,
    p: RigParams,
    n: Vector3<f64>,
    k: Matrix3<f64>,
    nnt: Matrix3<f64>,
    /// `[v]×` for v = ∂n/∂δ₁, ∂n/∂δ₂.
    dk: [Matrix3<f64>; 2],
    /// `v nᵀ + n vᵀ − 2 (v·n) I` for v = ∂n/∂δ₁, ∂n/∂δ₂.
    ds: [Matrix3<f64>; 2],
}

impl PreparedModel {
    pub(super) fn new(kind: ModelKind, p: &RigParams) -> Self {
        let n = p.yaw_axis();
        let (s1, c1) = p.delta1.sin_cos();
        let (s2, c2) = p.delta2.sin_cos();
        let dn = [
            Vector3::new(0.0, -s1 * c1 / n.y, -c1),
            Vector3::new(-c2, -s2 * c2 / n.y, 0.0),
        ];
        let sym = |v: &Vector3<f64>| {
            v * n.transpose() + n * v.transpose() - Matrix3::identity() * (2.0 * v.dot(&n))
        };
        Self {
            kind,
            p: *p,
            n,
            k: skew(&n),
            nnt: n * n.transpose(),
            dk: [skew(&dn[0]), skew(&dn[1])],
            ds: [sym(&dn[0]), sym(&dn[1])],
        }
    }

    /// The parameters.
    pub fn params(&self) -> &RigParams {
        &self.p
    }

    /// The yaw axis `n`.
    pub fn yaw_axis(&self) -> &Vector3<f64> {
        &self.n
    }

    /// `Rot(n, P)` by Rodrigues' formula from the sine and cosine of P.
    #[inline(always)]
    pub fn yaw_rotation(&self, sp: f64, cp: f64) -> Matrix3<f64> {
        Matrix3::identity() * cp + self.k * sp + self.nnt * (1.0 - cp)
    }

    /// `∂Rot(n, P)/∂δᵢ` (i = 0: δ₁, 1: δ₂) from the sine and cosine of P:
    /// `sin P · [v]× + (1 − cos P) · (v nᵀ + n vᵀ − 2 (v·n) I)`, v = ∂n/∂δᵢ.
    #[inline(always)]
    pub fn yaw_rotation_delta(&self, i: usize, sp: f64, cp: f64) -> Matrix3<f64> {
        self.dk[i] * sp + self.ds[i] * (1.0 - cp)
    }

    /// The attitude at commanded joints `j` (as [`ModelKind::attitude`]).
    pub fn attitude(&self, j: &JointAngles) -> Attitude {
        match self.kind {
            ModelKind::Exact => {
                let a = j.actual(&self.p);
                let (sp, cp) = a.psi.sin_cos();
                let (st, ct) = a.theta.sin_cos();
                let m = self.inner_chain(sp, cp, st, ct);
                Attitude {
                    roll: m[(2, 1)].clamp(-1.0, 1.0).asin(),
                    yaw: (-m[(2, 0)]).atan2(m[(2, 2)]),
                    pitch: wrap_pi(a.phi + (-m[(0, 1)]).atan2(m[(1, 1)])),
                }
            }
            ModelKind::Closed => closed_form(&self.p, j).0,
        }
    }

    /// The attitude with its Jacobians (as [`ModelKind::attitude_jacobian`]).
    pub fn attitude_jacobian(&self, j: &JointAngles) -> (Attitude, AttitudeJacobian) {
        let (att, jac) = match self.kind {
            ModelKind::Exact => self.exact_with_jacobian(j),
            ModelKind::Closed => closed_form(&self.p, j),
        };
        let joints = jac.fixed_columns::<3>(2).into_owned();
        (
            att,
            AttitudeJacobian {
                params: jac,
                joints,
            },
        )
    }

    /// `M = Rot(n, P) · Rx(T)` (see [`inner_chain`]), entry by entry without
    /// the terms that are exact zeros (`[n]×`'s diagonal, the identity's and
    /// Rx's zeros): the same values as the matrix products (up to the sign of
    /// an exact zero), in about half the operations.
    #[inline(always)]
    fn inner_chain(&self, sp: f64, cp: f64, st: f64, ct: f64) -> Matrix3<f64> {
        let omc = 1.0 - cp;
        let (k, s) = (&self.k, &self.nnt);
        let rn = |r: usize, c: usize| {
            let rot = if r == c { cp } else { k[(r, c)] * sp };
            rot + s[(r, c)] * omc
        };
        // Rx(T) keeps column 1 and mixes columns 2 and 3.
        let col = |r: usize| {
            let (a, b) = (rn(r, 1), rn(r, 2));
            (rn(r, 0), a * ct + b * st, -(a * st) + b * ct)
        };
        let (m00, m01, m02) = col(0);
        let (m10, m11, m12) = col(1);
        let (m20, m21, m22) = col(2);
        Matrix3::new(m00, m01, m02, m10, m11, m12, m20, m21, m22)
    }

    /// Exact attitude and ∂/∂(δ₁, δ₂, P, T, Φ): [`exact_with_jacobian`] with
    /// the parameter-only terms taken from `self`, and only the five entries
    /// of each ∂M that the read-off uses formed.
    fn exact_with_jacobian(&self, j: &JointAngles) -> (Attitude, SMatrix<f64, 3, 5>) {
        let a = j.actual(&self.p);
        let (sp, cp) = a.psi.sin_cos();
        let (st, ct) = a.theta.sin_cos();
        let m = self.inner_chain(sp, cp, st, ct);
        let omc = 1.0 - cp;
        // ∂M/∂δᵢ = ∂Rot/∂δᵢ · Rx(T), ∂Rot/∂δᵢ = sin P · [v]× + (1 − cos P) · S_v;
        // Rx(T) keeps column 1 and mixes columns 2 and 3.
        let d_delta = |i: usize| {
            let x = |r: usize, c: usize| self.dk[i][(r, c)] * sp + self.ds[i][(r, c)] * omc;
            let (x01, x02, x11, x12) = (x(0, 1), x(0, 2), x(1, 1), x(1, 2));
            let (x20, x21, x22) = (x(2, 0), x(2, 1), x(2, 2));
            DmEntries {
                e20: x20,
                e21: x21 * ct + x22 * st,
                e22: x21 * -st + x22 * ct,
                e01: x01 * ct + x02 * st,
                e11: x11 * ct + x12 * st,
            }
        };
        // ∂M/∂P = [n]× · M, whose [n]× has a zero diagonal.
        let n = &self.n;
        let d_psi = DmEntries {
            e20: -n.y * m[(0, 0)] + n.x * m[(1, 0)],
            e21: -n.y * m[(0, 1)] + n.x * m[(1, 1)],
            e22: -n.y * m[(0, 2)] + n.x * m[(1, 2)],
            e01: -n.z * m[(1, 1)] + n.y * m[(2, 1)],
            e11: n.z * m[(0, 1)] + -n.x * m[(2, 1)],
        };
        // ∂M/∂T = M · [x]×: its column 2 is M's column 3, its column 3 is −M's column 2.
        let d_theta = DmEntries {
            e20: 0.0,
            e21: m[(2, 2)],
            e22: -m[(2, 1)],
            e01: m[(0, 2)],
            e11: m[(1, 2)],
        };
        let dms = [d_delta(0), d_delta(1), d_psi, d_theta];
        let (m31, m32, m33, m12, m22) = (m[(2, 0)], m[(2, 1)], m[(2, 2)], m[(0, 1)], m[(1, 1)]);
        let ky = 1.0 / (m31 * m31 + m33 * m33);
        let kr = 1.0 / (1.0 - m32 * m32).sqrt();
        let kp = 1.0 / (m12 * m12 + m22 * m22);
        let mut jac = SMatrix::<f64, 3, 5>::zeros();
        for (c, dm) in dms.iter().enumerate() {
            jac[(0, c)] = (-m33 * dm.e20 + m31 * dm.e22) * ky;
            jac[(1, c)] = dm.e21 * kr;
            jac[(2, c)] = (-m22 * dm.e01 + m12 * dm.e11) * kp;
        }
        jac[(2, 4)] = 1.0;
        let att = Attitude {
            roll: m32.clamp(-1.0, 1.0).asin(),
            yaw: (-m31).atan2(m33),
            pitch: wrap_pi(a.phi + (-m12).atan2(m22)),
        };
        (att, jac)
    }
}

/// The entries (1-based) E₃₁, E₃₂, E₃₃, E₁₂, E₂₂ of a ∂M: all the read-off uses.
struct DmEntries {
    e20: f64,
    e21: f64,
    e22: f64,
    e01: f64,
    e11: f64,
}
