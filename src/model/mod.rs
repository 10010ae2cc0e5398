//! The rig's attitude model: the exact rotation chain of `docs/MODEL.md` §2, the
//! paper's first-order closed form (Eqs. 23–26), their read-off into yaw,
//! roll and pitch, and analytic Jacobians of both.
//!
//! Conventions (`docs/MODEL.md` §1–§3):
//!
//! ```text
//! E(ψ, θ, φ) = Rz(φ + Δφ) · Rot(n, ψ + Δψ) · Rx(θ + Δθ)
//! n          = (−sin δ₂, √(1 − sin²δ₁ − sin²δ₂), −sin δ₁)
//! E          = Rz(β) · Rx(α) · Ry(γ)
//! α = asin(E₃₂),  γ = atan2(−E₃₁, E₃₃),  β = atan2(−E₁₂, E₂₂)
//! ```
//!
//! Every bias enters with `+`: the actual joint angle is the commanded
//! angle plus the bias. All angles are radians inside this module.

mod prepared;
pub use prepared::PreparedModel;

use nalgebra::{Matrix3, SMatrix, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

/// Arc-seconds per radian.
pub const ARCSEC_PER_RAD: f64 = 180.0 * 3600.0 / std::f64::consts::PI;

/// Converts arc-seconds to radians.
///
/// ```
/// use approx::assert_relative_eq;
/// assert_relative_eq!(dockcal::model::arcsec_to_rad(3600.0), 1f64.to_radians());
/// ```
pub fn arcsec_to_rad(arcsec: f64) -> f64 {
    arcsec / ARCSEC_PER_RAD
}

/// Converts radians to arc-seconds.
///
/// ```
/// use approx::assert_relative_eq;
/// assert_relative_eq!(dockcal::model::rad_to_arcsec(1f64.to_radians()), 3600.0, epsilon = 1e-9);
/// ```
pub fn rad_to_arcsec(rad: f64) -> f64 {
    rad * ARCSEC_PER_RAD
}

/// Names of the five rig parameters, in the order of [`RigParams::to_array`].
pub const PARAM_NAMES: [&str; 5] = ["delta1", "delta2", "bias_psi", "bias_theta", "bias_phi"];

/// The five error parameters of the rig, in radians.
///
/// `delta1`, `delta2` tilt the yaw joint's axis (δ₂ in its x component,
/// δ₁ in its z component); the biases are joint zero errors, with
/// actual joint angle = commanded + bias.
///
/// ```
/// use approx::assert_relative_eq;
/// use dockcal::model::RigParams;
/// let p = RigParams::from_arcsec(30.0, -30.0, 0.0, 3.6, 0.0);
/// assert_relative_eq!(p.delta1_arcsec(), 30.0, epsilon = 1e-12);
/// assert_relative_eq!(p.bias_theta_deg(), 0.001, epsilon = 1e-15);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RigParams {
    /// Tilt of the yaw axis, z component (rad).
    pub delta1: f64,
    /// Tilt of the yaw axis, x component (rad).
    pub delta2: f64,
    /// Zero error of the yaw joint ψ (rad).
    pub bias_psi: f64,
    /// Zero error of the tilt joint θ (rad).
    pub bias_theta: f64,
    /// Zero error of the third joint φ (rad).
    pub bias_phi: f64,
}

impl RigParams {
    /// The ideal rig: every parameter zero.
    pub fn ideal() -> Self {
        Self::default()
    }

    /// Builds the parameters from arc-seconds.
    pub fn from_arcsec(d1: f64, d2: f64, bpsi: f64, btheta: f64, bphi: f64) -> Self {
        Self::from_array([d1, d2, bpsi, btheta, bphi].map(arcsec_to_rad))
    }

    /// Builds the parameters from degrees.
    pub fn from_deg(d1: f64, d2: f64, bpsi: f64, btheta: f64, bphi: f64) -> Self {
        Self::from_array([d1, d2, bpsi, btheta, bphi].map(f64::to_radians))
    }

    /// The parameters as an array in the order of [`PARAM_NAMES`] (rad).
    pub fn to_array(&self) -> [f64; 5] {
        [
            self.delta1,
            self.delta2,
            self.bias_psi,
            self.bias_theta,
            self.bias_phi,
        ]
    }

    /// Builds the parameters from an array in the order of [`PARAM_NAMES`] (rad).
    pub fn from_array(a: [f64; 5]) -> Self {
        Self {
            delta1: a[0],
            delta2: a[1],
            bias_psi: a[2],
            bias_theta: a[3],
            bias_phi: a[4],
        }
    }

    /// The parameters in arc-seconds, in the order of [`PARAM_NAMES`].
    pub fn to_arcsec(&self) -> [f64; 5] {
        self.to_array().map(rad_to_arcsec)
    }

    /// δ₁ in arc-seconds.
    pub fn delta1_arcsec(&self) -> f64 {
        rad_to_arcsec(self.delta1)
    }
    /// δ₂ in arc-seconds.
    pub fn delta2_arcsec(&self) -> f64 {
        rad_to_arcsec(self.delta2)
    }
    /// Δψ in degrees.
    pub fn bias_psi_deg(&self) -> f64 {
        self.bias_psi.to_degrees()
    }
    /// Δθ in degrees.
    pub fn bias_theta_deg(&self) -> f64 {
        self.bias_theta.to_degrees()
    }
    /// Δφ in degrees.
    pub fn bias_phi_deg(&self) -> f64 {
        self.bias_phi.to_degrees()
    }

    /// The unit yaw axis `n` tilted by δ₁ and δ₂.
    ///
    /// ```
    /// use dockcal::model::RigParams;
    /// assert_eq!(RigParams::ideal().yaw_axis(), nalgebra::Vector3::y());
    /// ```
    pub fn yaw_axis(&self) -> Vector3<f64> {
        let (s1, s2) = (self.delta1.sin(), self.delta2.sin());
        // For tilts beyond any physical rig (sin²δ₁ + sin²δ₂ > 1) the axis lies flat.
        Vector3::new(-s2, (1.0 - s1 * s1 - s2 * s2).max(0.0).sqrt(), -s1)
    }
}

/// Commanded joint angles of the rig (rad).
///
/// ```
/// use dockcal::model::JointAngles;
/// let j = JointAngles::from_deg(2.0, 8.0, 0.0);
/// assert!(j.check_domain().is_ok());
/// assert!(JointAngles::from_deg(0.0, 95.0, 0.0).check_domain().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct JointAngles {
    /// Yaw joint ψ (rad).
    pub psi: f64,
    /// Tilt joint θ (rad).
    pub theta: f64,
    /// Third joint φ (rad).
    pub phi: f64,
}

/// Why a set of joint angles lies outside the model's domain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DomainError {
    /// An angle is NaN or infinite.
    #[error("{name} is not a finite number")]
    NotFinite {
        /// The joint's name.
        name: &'static str,
    },
    /// |ψ| or |θ| is 90° or more, where the read-off or the closed form is singular.
    #[error("|{name}| = {value_deg}° is outside the model's domain (|{name}| < 90°)")]
    OutOfRange {
        /// The joint's name.
        name: &'static str,
        /// The offending value (deg).
        value_deg: f64,
    },
}

impl JointAngles {
    /// Builds joint angles from radians.
    pub fn new(psi: f64, theta: f64, phi: f64) -> Self {
        Self { psi, theta, phi }
    }

    /// Builds joint angles from degrees.
    pub fn from_deg(psi: f64, theta: f64, phi: f64) -> Self {
        Self::new(psi.to_radians(), theta.to_radians(), phi.to_radians())
    }

    /// The angles as `[ψ, θ, φ]` (rad).
    pub fn to_array(&self) -> [f64; 3] {
        [self.psi, self.theta, self.phi]
    }

    /// The angles in degrees, `[ψ, θ, φ]`.
    pub fn to_deg(&self) -> [f64; 3] {
        self.to_array().map(f64::to_degrees)
    }

    /// Checks that the angles are finite and |ψ|, |θ| < 90°: the model's domain.
    pub fn check_domain(&self) -> Result<(), DomainError> {
        for (name, v) in [("psi", self.psi), ("theta", self.theta), ("phi", self.phi)] {
            if !v.is_finite() {
                return Err(DomainError::NotFinite { name });
            }
        }
        for (name, v) in [("psi", self.psi), ("theta", self.theta)] {
            if v.abs() >= FRAC_PI_2 {
                return Err(DomainError::OutOfRange {
                    name,
                    value_deg: v.to_degrees(),
                });
            }
        }
        Ok(())
    }

    /// The actual joint angles `commanded + bias`.
    ///
    /// ```
    /// use dockcal::model::{JointAngles, RigParams};
    /// let a = JointAngles::new(0.1, 0.2, 0.3).actual(&RigParams::from_array([0.0, 0.0, 0.01, 0.02, 0.03]));
    /// assert_eq!(a.to_array(), [0.11, 0.22, 0.32999999999999996]);
    /// ```
    pub fn actual(&self, p: &RigParams) -> Self {
        Self::new(
            self.psi + p.bias_psi,
            self.theta + p.bias_theta,
            self.phi + p.bias_phi,
        )
    }
}

/// Attitude of the docking mechanism (rad): yaw γ, roll α, pitch β.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Attitude {
    /// Yaw γ (rad).
    pub yaw: f64,
    /// Roll α (rad).
    pub roll: f64,
    /// Pitch β (rad).
    pub pitch: f64,
}

impl Attitude {
    /// Builds an attitude from radians.
    pub fn new(yaw: f64, roll: f64, pitch: f64) -> Self {
        Self { yaw, roll, pitch }
    }
    /// `[γ, α, β]` (rad).
    pub fn to_array(&self) -> [f64; 3] {
        [self.yaw, self.roll, self.pitch]
    }
    /// `[γ, α, β]` in degrees.
    pub fn to_deg(&self) -> [f64; 3] {
        self.to_array().map(f64::to_degrees)
    }
    /// Per-axis difference `self − other`, with the pitch difference wrapped into (−π, π].
    ///
    /// ```
    /// use dockcal::model::Attitude;
    /// let d = Attitude::new(0.2, 0.1, 3.1).minus(&Attitude::new(0.1, 0.1, -3.1));
    /// assert!((d[2] - (6.2 - std::f64::consts::TAU)).abs() < 1e-12);
    /// ```
    pub fn minus(&self, other: &Attitude) -> [f64; 3] {
        [
            self.yaw - other.yaw,
            self.roll - other.roll,
            wrap_pi(self.pitch - other.pitch),
        ]
    }
    /// The rotation `Rz(β) · Rx(α) · Ry(γ)` of this attitude.
    pub fn rotation(&self) -> Matrix3<f64> {
        rot_z(self.pitch) * rot_x(self.roll) * rot_y(self.yaw)
    }
}

/// Wraps an angle into (−π, π].
///
/// ```
/// use approx::assert_relative_eq;
/// assert_relative_eq!(dockcal::model::wrap_pi(3.0 * std::f64::consts::FRAC_PI_2), -std::f64::consts::FRAC_PI_2);
/// ```
pub fn wrap_pi(a: f64) -> f64 {
    let (pi, t) = (std::f64::consts::PI, std::f64::consts::TAU);
    // Within one turn (nearly always) `a % t` is `a`: the remainder's steps
    // without the division, the same bits.
    if (0.0..=pi).contains(&a) {
        return a;
    }
    if a > pi && a < t {
        return a - t;
    }
    if a < 0.0 && a > -t {
        let r = a + t;
        return if r > pi { r - t } else { r };
    }
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r - t
    } else {
        r
    }
}

crate::named_enum! {
    /// Which attitude model to evaluate.
    ///
    /// ```
    /// use dockcal::model::ModelKind;
    /// let m: ModelKind = "closed".parse().unwrap();
    /// assert_eq!(m, ModelKind::Closed);
    /// assert_eq!(ModelKind::default().to_string(), "exact");
    /// ```
    #[derive(Default)]
    pub enum ModelKind ("model") {
        /// The exact rotation chain of `docs/MODEL.md` §2 (default).
        #[default]
        Exact = "exact",
        /// The paper's first-order closed form (Eqs. 23–26).
        Closed = "closed",
    }
}

/// A value per attitude axis; in JSON an object `{yaw, roll, pitch}`.
///
/// ```
/// let v = dockcal::model::AxisValues::new([1.0, 2.0, 3.0]);
/// assert_eq!((v.roll, v.to_array()), (2.0, [1.0, 2.0, 3.0]));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisValues {
    /// Yaw γ.
    pub yaw: f64,
    /// Roll α.
    pub roll: f64,
    /// Pitch β.
    pub pitch: f64,
}

impl AxisValues {
    /// From `[yaw, roll, pitch]`.
    pub fn new(a: [f64; 3]) -> Self {
        Self {
            yaw: a[0],
            roll: a[1],
            pitch: a[2],
        }
    }
    /// `[yaw, roll, pitch]`.
    pub fn to_array(&self) -> [f64; 3] {
        [self.yaw, self.roll, self.pitch]
    }
}

crate::named_enum! {
    /// An attitude axis: yaw γ, roll α, pitch β, in the order of [`Attitude::to_array`].
    ///
    /// ```
    /// use dockcal::model::Axis;
    /// assert_eq!(Axis::Roll.index(), 1);
    /// assert_eq!("pitch".parse::<Axis>().unwrap(), Axis::Pitch);
    /// ```
    pub enum Axis ("axis") {
        /// Yaw γ.
        Yaw = "yaw",
        /// Roll α.
        Roll = "roll",
        /// Pitch β.
        Pitch = "pitch",
    }
}

impl Axis {
    /// The position of the axis in `[yaw, roll, pitch]` arrays.
    pub const fn index(self) -> usize {
        self as usize
    }
}

crate::named_enum! {
    /// A joint: yaw ψ, tilt θ, third joint φ, in the order of [`JointAngles::to_array`].
    ///
    /// ```
    /// use dockcal::model::Joint;
    /// assert_eq!(Joint::ALL[2], Joint::Phi);
    /// assert_eq!(Joint::Theta.to_string(), "theta");
    /// ```
    pub enum Joint ("joint") {
        /// Yaw joint ψ.
        Psi = "psi",
        /// Tilt joint θ.
        Theta = "theta",
        /// Third joint φ.
        Phi = "phi",
    }
}

impl Joint {
    /// The position of the joint in `[psi, theta, phi]` arrays.
    pub const fn index(self) -> usize {
        self as usize
    }
}

crate::named_enum! {
    /// One of the rig's five error parameters, in the order of [`RigParams::to_array`].
    ///
    /// ```
    /// use dockcal::model::{Param, PARAM_NAMES};
    /// assert_eq!(Param::BiasTheta.index(), 3);
    /// assert_eq!(Param::ALL.iter().map(|p| p.name()).collect::<Vec<_>>(), PARAM_NAMES);
    /// ```
    pub enum Param ("parameter") {
        /// δ₁, the yaw axis' tilt in its z component.
        Delta1 = "delta1",
        /// δ₂, the yaw axis' tilt in its x component.
        Delta2 = "delta2",
        /// Δψ, the yaw joint's zero error.
        BiasPsi = "bias_psi",
        /// Δθ, the tilt joint's zero error.
        BiasTheta = "bias_theta",
        /// Δφ, the third joint's zero error.
        BiasPhi = "bias_phi",
    }
}

impl Param {
    /// The position of the parameter in [`RigParams::to_array`].
    pub const fn index(self) -> usize {
        self as usize
    }
}

/// The Jacobians of the attitude at one pose.
///
/// Rows are (γ, α, β); `params` has columns in the order of [`PARAM_NAMES`],
/// `joints` has columns (ψ, θ, φ). Because a bias adds to its joint angle,
/// the bias columns of `params` equal the columns of `joints`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeJacobian {
    /// ∂(γ, α, β)/∂(δ₁, δ₂, Δψ, Δθ, Δφ).
    pub params: SMatrix<f64, 3, 5>,
    /// ∂(γ, α, β)/∂(ψ, θ, φ).
    pub joints: Matrix3<f64>,
}

impl ModelKind {
    /// The attitude of the rig with parameters `p` at commanded joints `j`.
    ///
    /// ```
    /// use approx::assert_relative_eq;
    /// use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// // Eq. 19 on the ideal rig: sin α = sin θ cos ψ.
    /// let j = JointAngles::from_deg(6.0, 4.0, 0.0);
    /// let a = ModelKind::Exact.attitude(&RigParams::ideal(), &j);
    /// assert_relative_eq!(a.roll.sin(), j.theta.sin() * j.psi.cos(), epsilon = 1e-15);
    /// ```
    pub fn attitude(&self, p: &RigParams, j: &JointAngles) -> Attitude {
        match self {
            ModelKind::Exact => exact_attitude(p, j),
            ModelKind::Closed => closed_form(p, j).0,
        }
    }

    /// The attitude together with its analytic Jacobians.
    ///
    /// ```
    /// use approx::assert_relative_eq;
    /// use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// let (_, jac) = ModelKind::Exact.attitude_jacobian(&RigParams::ideal(), &JointAngles::default());
    /// // At the zero pose, a φ change is a pure pitch change.
    /// assert_relative_eq!(jac.joints[(2, 2)], 1.0, epsilon = 1e-15);
    /// ```
    pub fn attitude_jacobian(
        &self,
        p: &RigParams,
        j: &JointAngles,
    ) -> (Attitude, AttitudeJacobian) {
        PreparedModel::new(*self, p).attitude_jacobian(j)
    }

    /// The model at parameters `p` with its parameter-only terms worked out
    /// once, for evaluating many poses at one `p` (a fit's pass over a log).
    ///
    /// ```
    /// use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// let p = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    /// let j = JointAngles::from_deg(6.0, 4.0, 2.0);
    /// let pm = ModelKind::Exact.prepare(&p);
    /// assert_eq!(pm.attitude(&j), ModelKind::Exact.attitude(&p, &j));
    /// assert_eq!(pm.attitude_jacobian(&j), ModelKind::Exact.attitude_jacobian(&p, &j));
    /// ```
    pub fn prepare(&self, p: &RigParams) -> PreparedModel {
        PreparedModel::new(*self, p)
    }
}

/// Elementary rotation about x.
///
/// ```
/// use approx::assert_relative_eq;
/// let r = dockcal::model::rot_x(0.3);
/// assert_relative_eq!((r * nalgebra::Vector3::y()).z, 0.3f64.sin());
/// ```
pub fn rot_x(t: f64) -> Matrix3<f64> {
    let (s, c) = t.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Elementary rotation about y.
///
/// ```
/// use approx::assert_relative_eq;
/// let r = dockcal::model::rot_y(0.3);
/// assert_relative_eq!((r * nalgebra::Vector3::z()).x, 0.3f64.sin());
/// ```
pub fn rot_y(t: f64) -> Matrix3<f64> {
    let (s, c) = t.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Elementary rotation about z.
///
/// ```
/// use approx::assert_relative_eq;
/// let r = dockcal::model::rot_z(0.3);
/// assert_relative_eq!((r * nalgebra::Vector3::x()).y, 0.3f64.sin());
/// ```
pub fn rot_z(t: f64) -> Matrix3<f64> {
    let (s, c) = t.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// The skew matrix `[v]×` (`[v]× · w = v × w`).
///
/// ```
/// use nalgebra::Vector3;
/// let (v, w) = (Vector3::new(1.0, 2.0, 3.0), Vector3::new(-2.0, 0.5, 4.0));
/// assert_eq!(dockcal::model::skew(&v) * w, v.cross(&w));
/// ```
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Rotation by `t` about the unit axis `n` (Rodrigues).
///
/// ```
/// use approx::assert_relative_eq;
/// use dockcal::model::{rot_axis, rot_y};
/// let (a, b) = (rot_axis(&nalgebra::Vector3::y(), 0.4), rot_y(0.4));
/// assert_relative_eq!((a - b).abs().max(), 0.0, epsilon = 1e-15);
/// ```
pub fn rot_axis(n: &Vector3<f64>, t: f64) -> Matrix3<f64> {
    let k = skew(n);
    Matrix3::identity() + k * t.sin() + k * k * (1.0 - t.cos())
}

/// The exact chain `E = Rz(φ + Δφ) · Rot(n, ψ + Δψ) · Rx(θ + Δθ)`.
///
/// ```
/// use approx::assert_relative_eq;
/// use dockcal::model::{exact_chain, JointAngles, RigParams};
/// let e = exact_chain(&RigParams::from_arcsec(30.0, -30.0, 1.0, 2.0, 3.0), &JointAngles::from_deg(4.0, 6.0, 2.0));
/// assert_relative_eq!(e.determinant(), 1.0, epsilon = 1e-14);
/// ```
pub fn exact_chain(p: &RigParams, j: &JointAngles) -> Matrix3<f64> {
    let a = j.actual(p);
    rot_z(a.phi) * rot_axis(&p.yaw_axis(), a.psi) * rot_x(a.theta)
}

/// Reads (γ, α, β) off a rotation `E = Rz(β) · Rx(α) · Ry(γ)`.
///
/// ```
/// use approx::assert_relative_eq;
/// use dockcal::model::{read_off, Attitude};
/// let a = Attitude::new(0.1, -0.2, 0.3);
/// let b = read_off(&a.rotation());
/// assert_relative_eq!(b.yaw, 0.1, epsilon = 1e-15);
/// assert_relative_eq!(b.roll, -0.2, epsilon = 1e-15);
/// assert_relative_eq!(b.pitch, 0.3, epsilon = 1e-15);
/// ```
pub fn read_off(e: &Matrix3<f64>) -> Attitude {
    Attitude {
        roll: e[(2, 1)].clamp(-1.0, 1.0).asin(),
        yaw: (-e[(2, 0)]).atan2(e[(2, 2)]),
        pitch: (-e[(0, 1)]).atan2(e[(1, 1)]),
    }
}

/// `M = Rot(n, P) · Rx(T)`, so that `E = Rz(Φ) · M`. Rz leaves E's third row alone,
/// so γ and α come from M's third row, and β = Φ + atan2(−M₁₂, M₂₂).
fn inner_chain(n: &Vector3<f64>, sp: f64, cp: f64, theta: f64) -> (Matrix3<f64>, Matrix3<f64>) {
    let k = skew(n);
    // Rodrigues: Rot(n, P) = cos P · I + sin P · [n]× + (1 − cos P) · n nᵀ.
    let rn = Matrix3::identity() * cp + k * sp + n * n.transpose() * (1.0 - cp);
    (rn * rot_x(theta), k)
}

/// Exact attitude from the inner chain.
fn exact_attitude(p: &RigParams, j: &JointAngles) -> Attitude {
    let a = j.actual(p);
    let (sp, cp) = a.psi.sin_cos();
    let (m, _) = inner_chain(&p.yaw_axis(), sp, cp, a.theta);
    Attitude {
        roll: m[(2, 1)].clamp(-1.0, 1.0).asin(),
        yaw: (-m[(2, 0)]).atan2(m[(2, 2)]),
        pitch: wrap_pi(a.phi + (-m[(0, 1)]).atan2(m[(1, 1)])),
    }
}

/// Exact attitude and ∂/∂(δ₁, δ₂, P, T, Φ) (the last three are the actual joint angles),
/// with full matrix products: the formulation [`PreparedModel`] trims, kept to test it.
#[cfg(test)]
fn exact_with_jacobian(p: &RigParams, j: &JointAngles) -> (Attitude, SMatrix<f64, 3, 5>) {
    let a = j.actual(p);
    let n = p.yaw_axis();
    let (sp, cp) = a.psi.sin_cos();
    let rx = rot_x(a.theta);
    let (m, k) = inner_chain(&n, sp, cp, a.theta);

    // ∂n/∂δ₁ and ∂n/∂δ₂.
    let (s1, c1) = p.delta1.sin_cos();
    let (s2, c2) = p.delta2.sin_cos();
    let dn_d1 = Vector3::new(0.0, -s1 * c1 / n.y, -c1);
    let dn_d2 = Vector3::new(-c2, -s2 * c2 / n.y, 0.0);
    // ∂Rot/∂n along v: sin P · [v]× + (1 − cos P)([v]×[n]× + [n]×[v]×),
    // and [v]×[n]× + [n]×[v]× = v nᵀ + n vᵀ − 2 (v·n) I.
    let drn = |v: &Vector3<f64>| {
        skew(v) * sp
            + (v * n.transpose() + n * v.transpose() - Matrix3::identity() * (2.0 * v.dot(&n)))
                * (1.0 - cp)
    };
    // ∂M/∂T = M · [x]×: its column 2 is M's column 3, its column 3 is −M's column 2.
    let mut dm_dt = Matrix3::zeros();
    dm_dt.set_column(1, &m.column(2));
    dm_dt.set_column(2, &(-m.column(1)));
    let dms = [drn(&dn_d1) * rx, drn(&dn_d2) * rx, k * m, dm_dt];

    let (m31, m32, m33, m12, m22) = (m[(2, 0)], m[(2, 1)], m[(2, 2)], m[(0, 1)], m[(1, 1)]);
    let ky = 1.0 / (m31 * m31 + m33 * m33);
    let kr = 1.0 / (1.0 - m32 * m32).sqrt();
    let kp = 1.0 / (m12 * m12 + m22 * m22);
    let mut jac = SMatrix::<f64, 3, 5>::zeros();
    for (c, dm) in dms.iter().enumerate() {
        jac[(0, c)] = (-m33 * dm[(2, 0)] + m31 * dm[(2, 2)]) * ky;
        jac[(1, c)] = dm[(2, 1)] * kr;
        jac[(2, c)] = (-m22 * dm[(0, 1)] + m12 * dm[(1, 1)]) * kp;
    }
    jac[(2, 4)] = 1.0;
    let att = Attitude {
        roll: m32.clamp(-1.0, 1.0).asin(),
        yaw: (-m31).atan2(m33),
        pitch: wrap_pi(a.phi + (-m12).atan2(m22)),
    };
    (att, jac)
}

/// The paper's closed form (Eqs. 23–24 with biases inside, every bias `+`)
/// and its analytic Jacobian ∂/∂(δ₁, δ₂, P, T, Φ).
fn closed_form(p: &RigParams, j: &JointAngles) -> (Attitude, SMatrix<f64, 3, 5>) {
    let a = j.actual(p);
    let (d1, d2) = (p.delta1, p.delta2);
    let (s, c) = a.psi.sin_cos();
    let (st, ct) = a.theta.sin_cos();
    let tt = st / ct;
    let tp = s / c;
    let sec2t = 1.0 / (ct * ct);
    let sec2p = 1.0 / (c * c);
    let omc = 1.0 - c;

    // e_i and their gradients over (δ₁, δ₂, P, T); ∂/∂Φ is zero.
    let e1 = tt * (d1 * omc / c + d2 * tp);
    let g1 = [
        tt * omc / c,
        tt * tp,
        tt * (d1 * s + d2) * sec2p,
        sec2t * (d1 * omc / c + d2 * tp),
    ];
    let e2 = ct * (d1 * omc + d2 * s);
    let g2 = [
        ct * omc,
        ct * s,
        ct * (d1 * s + d2 * c),
        -st * (d1 * omc + d2 * s),
    ];
    let e3 = d1 * s - d2 * omc;
    let g3 = [s, -omc, d1 * c - d2 * s, 0.0];
    let e4 = tt * (d1 * omc - d2 * s);
    let g4 = [
        tt * omc,
        -tt * s,
        tt * (d1 * s - d2 * c),
        sec2t * (d1 * omc - d2 * s),
    ];

    // γ = atan(u), u = tan P / (cos T (1 + e₁)).
    let den = ct * (1.0 + e1);
    let u = tp / den;
    let dnum = [0.0, 0.0, sec2p, 0.0];
    let dden = [
        ct * g1[0],
        ct * g1[1],
        ct * g1[2],
        -st * (1.0 + e1) + ct * g1[3],
    ];
    // α = asin(w), w = sin T cos P − e₂.
    let w = st * c - e2;
    let dw = [-g2[0], -g2[1], -st * s - g2[2], ct * c - g2[3]];
    // β = Φ + atan(v), v = −(sin P tan T + e₃)/(1 − e₄).
    let nb = s * tt + e3;
    let db = 1.0 - e4;
    let v = -nb / db;
    let dnb = [g3[0], g3[1], c * tt + g3[2], s * sec2t + g3[3]];
    let ddb = [-g4[0], -g4[1], -g4[2], -g4[3]];

    let att = Attitude {
        yaw: u.atan(),
        roll: w.clamp(-1.0, 1.0).asin(),
        pitch: a.phi + v.atan(),
    };
    let mut jac = SMatrix::<f64, 3, 5>::zeros();
    let ky = 1.0 / (1.0 + u * u);
    let kr = 1.0 / (1.0 - w * w).sqrt();
    let kp = 1.0 / (1.0 + v * v);
    for i in 0..4 {
        let du = (dnum[i] * den - tp * dden[i]) / (den * den);
        let dv = -(dnb[i] * db - nb * ddb[i]) / (db * db);
        jac[(0, i)] = ky * du;
        jac[(1, i)] = kr * dw[i];
        jac[(2, i)] = kp * dv;
    }
    jac[(2, 4)] = 1.0;
    (att, jac)
}

/// The angle (rad) between two rotations, accurate for small angles too:
/// ‖A·Bᵀ − I‖_F = 2√2·sin(angle/2).
///
/// ```
/// use dockcal::model::{rot_x, rotation_distance};
/// let d = rotation_distance(&rot_x(0.1), &rot_x(0.1 + 1e-12));
/// assert!((d - 1e-12).abs() < 1e-15);
/// ```
pub fn rotation_distance(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let d = (a * b.transpose() - Matrix3::identity()).norm();
    2.0 * (d / (2.0 * std::f64::consts::SQRT_2)).min(1.0).asin()
}

#[cfg(test)]
mod tests;
