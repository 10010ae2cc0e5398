//! A chain at given term values: its rotation, attitude and pointing direction, and
//! their analytic Jacobians over every term and over the joint angles.
//!
//! With prefixes P₀ = B·E_b, P_{i+1} = P_i·J_i and suffixes S_n = T·E_t, S_i = J_i·S_{i+1}
//! (J_i the joint's rotation), R = P_n·S_n and each term's ∂R is one product:
//! bias ∂R = P_{i+1}·[n_i]×·S_{i+1}; scale q_i times that; tilt P_i·∂Rot(n_i, θ_i)/∂n·∂n/∂τ·S_{i+1};
//! base ∂(B·E_b)·S₀; tool P_n·∂(T·E_t).

use super::{Chain, ChainError, ChainValues, Pointing, TermKind};
use crate::model::{read_off, rot_axis, rot_x, rot_y, rot_z, skew, Attitude};
use nalgebra::{DMatrix, Matrix3, Vector3};

/// One joint's prepared values: its actual axis, the axis' derivatives along its two
/// tilts, its bias and scale.
#[derive(Debug, Clone)]
struct PreparedJoint {
    n: Vector3<f64>,
    dn: [Vector3<f64>; 2],
    bias: f64,
    scale: f64,
}

/// A [`Chain`] at given term values, with everything that does not depend on the joint
/// angles worked out once.
///
/// ```
/// use dockcal::chain::{Chain, ChainValues};
/// let c = Chain::paper();
/// let mut v = ChainValues::zero(&c);
/// v.0[c.term_index("psi_tilt1").unwrap()] = 30f64.to_radians() / 3600.0;
/// let p = c.prepare(&v).unwrap();
/// let q = [0.0, 5f64.to_radians(), 8f64.to_radians()];
/// let (att, jac) = p.attitude_jacobian(&q).unwrap();
/// // The paper's exact model with δ₁ = 30″ at (ψ, θ, φ) = (5°, 8°, 0).
/// let rp = dockcal::RigParams::from_arcsec(30.0, 0.0, 0.0, 0.0, 0.0);
/// let want = dockcal::ModelKind::Exact.attitude(&rp, &dockcal::JointAngles::from_deg(5.0, 8.0, 0.0));
/// assert!((att.roll - want.roll).abs() < 1e-15 && jac.ncols() == c.terms().len());
/// ```
#[derive(Debug, Clone)]
pub struct PreparedChain {
    terms: Vec<TermKind>,
    joints: Vec<PreparedJoint>,
    base: Matrix3<f64>,
    base_partials: [Matrix3<f64>; 3],
    tool: Matrix3<f64>,
    tool_partials: [Matrix3<f64>; 3],
    boresight: Vector3<f64>,
    pointing: Option<Pointing>,
}

/// `F · Rx(a) Ry(b) Rz(c)` and its three partials.
fn frame_and_partials(f: &Matrix3<f64>, [a, b, c]: [f64; 3]) -> (Matrix3<f64>, [Matrix3<f64>; 3]) {
    let (rx, ry, rz) = (rot_x(a), rot_y(b), rot_z(c));
    let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
    let m = f * rx * ry * rz;
    let partials = [
        f * skew(&x) * rx * ry * rz,
        f * rx * skew(&y) * ry * rz,
        m * skew(&z),
    ];
    (m, partials)
}

/// The axis n = √(1 − s₁² − s₂²)·a + s₁·u₁ + s₂·u₂ (s_k = sin τ_k) and ∂n/∂τ₁, ∂n/∂τ₂.
fn tilted_axis(
    a: &Vector3<f64>,
    [u1, u2]: [Vector3<f64>; 2],
    [t1, t2]: [f64; 2],
) -> (Vector3<f64>, [Vector3<f64>; 2]) {
    let (s1, c1) = t1.sin_cos();
    let (s2, c2) = t2.sin_cos();
    // For tilts beyond any real rig (s₁² + s₂² > 1) the axis lies flat, as RigParams::yaw_axis.
    let root = (1.0 - s1 * s1 - s2 * s2).max(0.0).sqrt();
    let n = a * root + u1 * s1 + u2 * s2;
    let inv = if root > 0.0 { 1.0 / root } else { 0.0 };
    let dn1 = u1 * c1 - a * (s1 * c1 * inv);
    let dn2 = u2 * c2 - a * (s2 * c2 * inv);
    (n, [dn1, dn2])
}

/// ∂Rot(n, θ)/∂n along w: sin θ·[w]× + (1 − cos θ)·(w nᵀ + n wᵀ − 2(w·n) I).
fn axis_derivative(n: &Vector3<f64>, w: &Vector3<f64>, theta: f64) -> Matrix3<f64> {
    let (s, c) = theta.sin_cos();
    skew(w) * s
        + (w * n.transpose() + n * w.transpose() - Matrix3::identity() * (2.0 * w.dot(n)))
            * (1.0 - c)
}

/// ∂(γ, α, β) of the read-off of `e` along ∂E = `d` (`docs/MODEL.md` §3).
fn attitude_derivative(e: &Matrix3<f64>, d: &Matrix3<f64>) -> [f64; 3] {
    let (e31, e32, e33, e12, e22) = (e[(2, 0)], e[(2, 1)], e[(2, 2)], e[(0, 1)], e[(1, 1)]);
    [
        (-e33 * d[(2, 0)] + e31 * d[(2, 2)]) / (e31 * e31 + e33 * e33),
        d[(2, 1)] / (1.0 - e32 * e32).sqrt(),
        (-e22 * d[(0, 1)] + e12 * d[(1, 1)]) / (e12 * e12 + e22 * e22),
    ]
}

/// ∂(longitude, latitude) of direction `d` along `dd`.
fn pointing_derivative(p: Pointing, d: &Vector3<f64>, dd: &Vector3<f64>) -> [f64; 2] {
    let s = p.y_sign();
    let rho2 = d.x * d.x + d.y * d.y;
    [s * (d.x * dd.y - d.y * dd.x) / rho2, dd.z / rho2.sqrt()]
}

/// The rotation at joint angles `q` and ∂R per term, per joint angle.
struct Partials {
    r: Matrix3<f64>,
    terms: Vec<Matrix3<f64>>,
    joints: Vec<Matrix3<f64>>,
}

impl PreparedChain {
    /// Prepares `c` at term values `v` (one per term of [`Chain::terms`], finite).
    pub fn new(c: &Chain, v: &ChainValues) -> Result<Self, ChainError> {
        if v.0.len() != c.terms().len() || v.0.iter().any(|x| !x.is_finite()) {
            return Err(ChainError::Values {
                given: v.0.len(),
                expected: c.terms().len(),
            });
        }
        let joints = c
            .joints()
            .iter()
            .enumerate()
            .map(|(i, j)| {
                let tilt = [TermKind::Tilt(i, 0), TermKind::Tilt(i, 1)].map(|k| v.get(c, k));
                let (n, dn) = tilted_axis(&j.axis(), j.tilt_axes(), tilt);
                PreparedJoint {
                    n,
                    dn,
                    bias: v.get(c, TermKind::Bias(i)),
                    scale: v.get(c, TermKind::Scale(i)),
                }
            })
            .collect();
        let frame = |make: fn(usize) -> TermKind| [0, 1, 2].map(|k| v.get(c, make(k)));
        let (base, base_partials) = frame_and_partials(&c.base(), frame(TermKind::Base));
        let (tool, tool_partials) = frame_and_partials(&c.tool(), frame(TermKind::Tool));
        Ok(Self {
            terms: c.terms().to_vec(),
            joints,
            base,
            base_partials,
            tool,
            tool_partials,
            boresight: c.boresight(),
            pointing: c.pointing(),
        })
    }

    fn check(&self, q: &[f64]) -> Result<(), ChainError> {
        if q.len() != self.joints.len() || q.iter().any(|x| !x.is_finite()) {
            return Err(ChainError::Joints {
                given: q.len(),
                expected: self.joints.len(),
            });
        }
        Ok(())
    }

    /// The actual joint angles q + Δ + k·q (rad).
    pub fn actual_joints(&self, q: &[f64]) -> Vec<f64> {
        q.iter()
            .zip(&self.joints)
            .map(|(q, j)| q + j.bias + j.scale * q)
            .collect()
    }

    /// The tool's rotation R(q) (tool frame → reference frame) at commanded joint angles `q`.
    pub fn rotation(&self, q: &[f64]) -> Result<Matrix3<f64>, ChainError> {
        self.check(q)?;
        let r = self
            .actual_joints(q)
            .iter()
            .zip(&self.joints)
            .fold(self.base, |acc, (t, j)| acc * rot_axis(&j.n, *t));
        Ok(r * self.tool)
    }

    /// The tool's attitude (γ, α, β) read off R(q) (`docs/MODEL.md` §3).
    pub fn attitude(&self, q: &[f64]) -> Result<Attitude, ChainError> {
        Ok(read_off(&self.rotation(q)?))
    }

    /// The pointing direction R(q)·s as two angles (rad; [`Pointing::angles`]).
    pub fn pointing(&self, q: &[f64]) -> Result<[f64; 2], ChainError> {
        let p = self.pointing.ok_or(ChainError::NoPointing)?;
        Ok(p.angles(&(self.rotation(q)? * self.boresight)))
    }

    fn partials(&self, q: &[f64]) -> Result<Partials, ChainError> {
        self.check(q)?;
        let actual = self.actual_joints(q);
        let rots: Vec<Matrix3<f64>> = actual
            .iter()
            .zip(&self.joints)
            .map(|(t, j)| rot_axis(&j.n, *t))
            .collect();
        let n = rots.len();
        let mut prefix = vec![self.base; n + 1];
        for i in 0..n {
            prefix[i + 1] = prefix[i] * rots[i];
        }
        let mut suffix = vec![self.tool; n + 1];
        for i in (0..n).rev() {
            suffix[i] = rots[i] * suffix[i + 1];
        }
        let bias: Vec<Matrix3<f64>> = (0..n)
            .map(|i| prefix[i + 1] * skew(&self.joints[i].n) * suffix[i + 1])
            .collect();
        let terms = self
            .terms
            .iter()
            .map(|k| match *k {
                TermKind::Bias(i) => bias[i],
                TermKind::Scale(i) => bias[i] * q[i],
                TermKind::Tilt(i, t) => {
                    let j = &self.joints[i];
                    prefix[i] * axis_derivative(&j.n, &j.dn[t], actual[i]) * suffix[i + 1]
                }
                TermKind::Base(k) => self.base_partials[k] * suffix[0],
                TermKind::Tool(k) => prefix[n] * self.tool_partials[k],
            })
            .collect();
        let joints = (0..n)
            .map(|i| bias[i] * (1.0 + self.joints[i].scale))
            .collect();
        Ok(Partials {
            r: prefix[n] * suffix[n],
            terms,
            joints,
        })
    }

    /// The attitude and its Jacobian ∂(γ, α, β)/∂(every term), 3 × terms (per rad, or
    /// per unit of scale), in the order of [`Chain::terms`].
    pub fn attitude_jacobian(&self, q: &[f64]) -> Result<(Attitude, DMatrix<f64>), ChainError> {
        let p = self.partials(q)?;
        Ok((read_off(&p.r), attitude_columns(&p.r, &p.terms)))
    }

    /// The attitude and its Jacobian over the commanded joint angles, 3 × joints.
    pub fn attitude_joint_jacobian(
        &self,
        q: &[f64],
    ) -> Result<(Attitude, DMatrix<f64>), ChainError> {
        let p = self.partials(q)?;
        Ok((read_off(&p.r), attitude_columns(&p.r, &p.joints)))
    }

    /// The pointing direction's two angles and their Jacobian over every term, 2 × terms.
    pub fn pointing_jacobian(&self, q: &[f64]) -> Result<([f64; 2], DMatrix<f64>), ChainError> {
        let conv = self.pointing.ok_or(ChainError::NoPointing)?;
        let p = self.partials(q)?;
        Ok(self.pointing_columns(conv, &p.r, &p.terms))
    }

    /// The pointing direction's two angles and their Jacobian over the joint angles, 2 × joints.
    pub fn pointing_joint_jacobian(
        &self,
        q: &[f64],
    ) -> Result<([f64; 2], DMatrix<f64>), ChainError> {
        let conv = self.pointing.ok_or(ChainError::NoPointing)?;
        let p = self.partials(q)?;
        Ok(self.pointing_columns(conv, &p.r, &p.joints))
    }

    fn pointing_columns(
        &self,
        conv: Pointing,
        r: &Matrix3<f64>,
        partials: &[Matrix3<f64>],
    ) -> ([f64; 2], DMatrix<f64>) {
        let d = r * self.boresight;
        let mut jac = DMatrix::zeros(2, partials.len());
        for (col, dr) in partials.iter().enumerate() {
            let dd = pointing_derivative(conv, &d, &(dr * self.boresight));
            jac[(0, col)] = dd[0];
            jac[(1, col)] = dd[1];
        }
        (conv.angles(&d), jac)
    }
}

fn attitude_columns(r: &Matrix3<f64>, partials: &[Matrix3<f64>]) -> DMatrix<f64> {
    let mut jac = DMatrix::zeros(3, partials.len());
    for (col, dr) in partials.iter().enumerate() {
        let d = attitude_derivative(r, dr);
        for k in 0..3 {
            jac[(k, col)] = d[k];
        }
    }
    jac
}
