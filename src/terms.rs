//! The term library: the paper's five error terms and the measurement chain's
//! others (instrument mounting, target mounting, joint scale), the checked set
//! of term families a fit uses, and the measured chain with its analytic
//! Jacobian (`docs/MODEL.md` §11).
//!
//! ```text
//! E_meas = M · Rz(φ + Δφ + k_φ·φ) · Rot(n, ψ + Δψ + k_ψ·ψ) · Rx(θ + Δθ + k_θ·θ) · T
//! M = Rx(mount_x) · Ry(mount_y)      instrument frame vs the rig's base (a z turn is Δφ)
//! T = Ry(target_y) · Rz(target_z)    target (cube) vs the platform (an x turn is Δθ)
//! ```
//!
//! Angles are radians and scale terms plain ratios inside; arc-seconds and
//! ppm only at the edges ([`Term::to_unit`], [`Term::from_unit`]).
//!
//! ```
//! use dockcal::terms::{measured_attitude, Term, TermValues};
//! use dockcal::model::{JointAngles, ModelKind, RigParams};
//! let p = RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0);
//! let j = JointAngles::from_deg(6.0, 4.0, 5.0);
//! // With only the paper's terms the measured chain is the exact model.
//! let a = measured_attitude(&TermValues::from_rig(&p), &j);
//! let b = ModelKind::Exact.attitude(&p, &j);
//! assert!((a.roll - b.roll).abs() < 1e-15);
//! let mut v = TermValues::from_rig(&p);
//! v.set(Term::ScaleTheta, Term::ScaleTheta.from_unit(200.0));
//! assert!((measured_attitude(&v, &j).roll - b.roll).abs() > 1e-6);
//! ```

use crate::model::{
    read_off, rot_axis, rot_x, rot_y, rot_z, skew, Attitude, JointAngles, ModelKind, PreparedModel,
    RigParams,
};
use nalgebra::{Matrix3, RowVector3, SMatrix, Vector3};
use std::fmt;

/// How many terms the library has.
pub const N_TERMS: usize = 12;

/// Parts per million in one.
pub const PPM: f64 = 1e6;

crate::named_enum! {
    /// One error term of the measured chain, in the order of [`TermValues`].
    ///
    /// ```
    /// use dockcal::terms::{Term, TermFamily};
    /// assert_eq!("mount_x".parse::<Term>().unwrap().family(), TermFamily::Mount);
    /// assert_eq!(Term::ScalePhi.index(), 11);
    /// ```
    pub enum Term ("parameter") {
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
        /// The instrument's tilt about the base's x axis.
        MountX = "mount_x",
        /// The instrument's tilt about the base's y axis.
        MountY = "mount_y",
        /// The target's turn about the platform's y axis.
        TargetY = "target_y",
        /// The target's turn about the platform's z axis.
        TargetZ = "target_z",
        /// The yaw joint's scale error k_ψ.
        ScalePsi = "scale_psi",
        /// The tilt joint's scale error k_θ.
        ScaleTheta = "scale_theta",
        /// The third joint's scale error k_φ.
        ScalePhi = "scale_phi",
    }
}

crate::named_enum! {
    /// A family of terms, named on the command line (`--terms paper,mount`) and in JSON.
    ///
    /// ```
    /// use dockcal::terms::{Term, TermFamily};
    /// assert_eq!(TermFamily::Target.terms(), &[Term::TargetY, Term::TargetZ]);
    /// ```
    pub enum TermFamily ("term family") {
        /// δ₁, δ₂, Δψ, Δθ, Δφ: the paper's five, always fitted.
        Paper = "paper",
        /// mount_x, mount_y: the instrument's mounting.
        Mount = "mount",
        /// target_y, target_z: the target's mounting.
        Target = "target",
        /// scale_psi, scale_theta, scale_phi: the joints' scale errors.
        Scale = "scale",
    }
}

crate::named_enum! {
    /// What the desired attitude is referred to (a problem file's `[rig] reference`).
    ///
    /// ```
    /// use dockcal::terms::{Reference, TermFamily};
    /// assert_eq!("instrument".parse::<Reference>().unwrap(), Reference::Instrument);
    /// assert!(Reference::Instrument.is_rig_error(TermFamily::Mount));
    /// assert!(!Reference::Rig.is_rig_error(TermFamily::Mount));
    /// ```
    #[derive(Default)]
    pub enum Reference ("reference") {
        /// The rig's own axes: mount and target are measurement-chain terms,
        /// estimated and removed, not compensated (default).
        #[default]
        Rig = "rig",
        /// The instrument's frame: the mount terms are rig errors, to be compensated.
        Instrument = "instrument",
    }
}

impl Reference {
    /// Whether the family's terms are errors of the rig (to be compensated)
    /// rather than of the measurement chain under this reference.
    pub fn is_rig_error(self, f: TermFamily) -> bool {
        match f {
            TermFamily::Paper | TermFamily::Scale => true,
            TermFamily::Mount => self == Reference::Instrument,
            TermFamily::Target => false,
        }
    }
}

/// The unit a term is written in outside the code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TermUnit {
    /// Arc-seconds (angles).
    Arcsec,
    /// Parts per million (scale errors).
    Ppm,
}

impl TermUnit {
    /// The suffix of JSON keys and CSV headers: `arcsec` or `ppm`.
    pub fn suffix(self) -> &'static str {
        match self {
            TermUnit::Arcsec => "arcsec",
            TermUnit::Ppm => "ppm",
        }
    }
}

impl Term {
    /// The position of the term in [`TermValues`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The family the term belongs to.
    pub const fn family(self) -> TermFamily {
        match self {
            Term::Delta1 | Term::Delta2 | Term::BiasPsi | Term::BiasTheta | Term::BiasPhi => {
                TermFamily::Paper
            }
            Term::MountX | Term::MountY => TermFamily::Mount,
            Term::TargetY | Term::TargetZ => TermFamily::Target,
            Term::ScalePsi | Term::ScaleTheta | Term::ScalePhi => TermFamily::Scale,
        }
    }

    /// The unit the term is written in.
    pub const fn unit(self) -> TermUnit {
        match self.family() {
            TermFamily::Scale => TermUnit::Ppm,
            _ => TermUnit::Arcsec,
        }
    }

    /// The paper's parameter this term is, if it is one.
    pub fn param(self) -> Option<crate::model::Param> {
        crate::model::Param::ALL.get(self.index()).copied()
    }

    /// A value in the code's unit (rad, or a plain ratio) in the term's unit (arcsec, ppm).
    pub fn to_unit(self, v: f64) -> f64 {
        match self.unit() {
            TermUnit::Arcsec => crate::model::rad_to_arcsec(v),
            TermUnit::Ppm => v * PPM,
        }
    }

    /// A value in the term's unit (arcsec, ppm) in the code's unit (rad, or a plain ratio).
    ///
    /// ```
    /// use dockcal::terms::Term;
    /// assert_eq!(Term::ScalePsi.from_unit(200.0), 2e-4);
    /// assert!((Term::MountY.to_unit(Term::MountY.from_unit(20.0)) - 20.0).abs() < 1e-12);
    /// ```
    pub fn from_unit(self, v: f64) -> f64 {
        match self.unit() {
            TermUnit::Arcsec => crate::model::arcsec_to_rad(v),
            TermUnit::Ppm => v / PPM,
        }
    }

    /// The largest |value| dockcal accepts for the term, in its unit, and why: a
    /// calibration file, `simulate --truth` and a fit's start are bounded by it.
    ///
    /// ```
    /// use dockcal::terms::Term;
    /// assert_eq!(Term::Delta1.max_abs().0, 3600.0);
    /// assert_eq!(Term::ScaleTheta.max_abs().0, 1e4);
    /// ```
    pub fn max_abs(self) -> (f64, &'static str) {
        match self.unit() {
            TermUnit::Arcsec => (
                3600.0,
                "1 deg: the rig's errors are arc-seconds, and the closed form and the table's checks assume small errors",
            ),
            TermUnit::Ppm => (
                1e4,
                "1 %: an encoder's scale error is ppm; beyond this a joint is not calibrated but broken",
            ),
        }
    }

    /// The terms beyond the paper's five, in order.
    pub fn extra() -> &'static [Term] {
        &Term::ALL[5..]
    }
}

impl TermFamily {
    /// The family's terms, in the order of [`Term::ALL`].
    pub fn terms(self) -> &'static [Term] {
        match self {
            TermFamily::Paper => &Term::ALL[0..5],
            TermFamily::Mount => &Term::ALL[5..7],
            TermFamily::Target => &Term::ALL[7..9],
            TermFamily::Scale => &Term::ALL[9..12],
        }
    }

    /// The families a fit may add to the paper's: mount, target, scale.
    pub fn candidates() -> &'static [TermFamily] {
        &TermFamily::ALL[1..]
    }

    const fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

/// A set of term families, the paper's always in.
///
/// ```
/// use dockcal::terms::{Term, TermFamily, TermSet};
/// let s: TermSet = "paper,mount,scale".parse().unwrap();
/// assert!(s.contains(TermFamily::Scale) && !s.contains(TermFamily::Target));
/// assert_eq!(s.terms().len(), 10);
/// assert_eq!(s.to_string(), "paper,mount,scale");
/// assert_eq!("mount".parse::<TermSet>().unwrap().to_string(), "paper,mount");
/// assert!("paper,tilt".parse::<TermSet>().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TermSet(u8);

impl Default for TermSet {
    fn default() -> Self {
        Self::paper()
    }
}

impl TermSet {
    /// The paper's five terms only.
    pub const fn paper() -> Self {
        Self(TermFamily::Paper.bit())
    }

    /// Every family.
    pub fn all() -> Self {
        TermFamily::ALL
            .iter()
            .fold(Self::paper(), |s, f| s.with(*f))
    }

    /// The set with `f` added.
    pub const fn with(self, f: TermFamily) -> Self {
        Self(self.0 | f.bit())
    }

    /// Whether family `f` is in the set.
    pub const fn contains(self, f: TermFamily) -> bool {
        self.0 & f.bit() != 0
    }

    /// Whether term `t` is in the set.
    pub const fn has(self, t: Term) -> bool {
        self.contains(t.family())
    }

    /// Whether only the paper's five terms are in.
    pub const fn is_paper(self) -> bool {
        self.0 == Self::paper().0
    }

    /// The families in the set, in order.
    pub fn families(self) -> Vec<TermFamily> {
        TermFamily::ALL
            .iter()
            .copied()
            .filter(|f| self.contains(*f))
            .collect()
    }

    /// The terms in the set, in the order of [`Term::ALL`].
    pub fn terms(self) -> Vec<Term> {
        Term::ALL.iter().copied().filter(|t| self.has(*t)).collect()
    }
}

impl fmt::Display for TermSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = self.families().iter().map(|x| x.name()).collect();
        f.write_str(&names.join(","))
    }
}

/// Why a list of term families does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TermsError {
    /// A name that is no family.
    #[error("--terms `{given}`: {name}")]
    Unknown {
        /// The whole list given.
        given: String,
        /// The name that failed.
        name: crate::names::UnknownName,
    },
    /// An empty list.
    #[error("--terms: an empty list (expected families such as `paper,mount`, or `auto`)")]
    Empty,
}

impl std::str::FromStr for TermSet {
    type Err = TermsError;
    fn from_str(s: &str) -> Result<Self, TermsError> {
        let mut set = TermSet::paper();
        let mut any = false;
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let f: TermFamily = part.parse().map_err(|name| TermsError::Unknown {
                given: s.to_string(),
                name,
            })?;
            set = set.with(f);
            any = true;
        }
        if !any {
            return Err(TermsError::Empty);
        }
        Ok(set)
    }
}

impl serde::Serialize for TermSet {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.families())
    }
}

impl<'de> serde::Deserialize<'de> for TermSet {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<TermFamily>::deserialize(d)?;
        Ok(v.into_iter().fold(TermSet::paper(), TermSet::with))
    }
}

/// Which terms a calibration fits: a fixed set, or the ones the data choose.
///
/// ```
/// use dockcal::terms::{TermChoice, TermSet};
/// assert_eq!("auto".parse::<TermChoice>().unwrap(), TermChoice::Auto);
/// assert_eq!("paper".parse::<TermChoice>().unwrap(), TermChoice::Set(TermSet::paper()));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TermChoice {
    /// These families.
    Set(TermSet),
    /// Start from the paper's and add the candidate families the data support.
    Auto,
}

impl Default for TermChoice {
    fn default() -> Self {
        TermChoice::Set(TermSet::paper())
    }
}

impl std::str::FromStr for TermChoice {
    type Err = TermsError;
    fn from_str(s: &str) -> Result<Self, TermsError> {
        if s.trim() == "auto" {
            Ok(TermChoice::Auto)
        } else {
            s.parse().map(TermChoice::Set)
        }
    }
}

impl fmt::Display for TermChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TermChoice::Set(s) => s.fmt(f),
            TermChoice::Auto => f.write_str("auto"),
        }
    }
}

/// A value for every term (rad for angles, plain ratios for scales), in the order of [`Term::ALL`].
///
/// ```
/// use dockcal::terms::{Term, TermValues};
/// use dockcal::model::RigParams;
/// let p = RigParams::from_arcsec(1.0, 2.0, 3.0, 4.0, 5.0);
/// let v = TermValues::from_rig(&p);
/// assert_eq!(v.rig_params(), p);
/// assert_eq!(v.get(Term::MountX), 0.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TermValues(pub [f64; N_TERMS]);

impl TermValues {
    /// The paper's five from `p`, every other term zero.
    pub fn from_rig(p: &RigParams) -> Self {
        let mut a = [0.0; N_TERMS];
        a[..5].copy_from_slice(&p.to_array());
        Self(a)
    }
    /// The paper's five.
    pub fn rig_params(&self) -> RigParams {
        RigParams::from_array(std::array::from_fn(|k| self.0[k]))
    }
    /// One term's value.
    pub fn get(&self, t: Term) -> f64 {
        self.0[t.index()]
    }
    /// Sets one term's value.
    pub fn set(&mut self, t: Term, v: f64) {
        self.0[t.index()] = v;
    }
    /// Whether every term beyond the paper's five is zero.
    pub fn is_paper(&self) -> bool {
        self.0[5..].iter().all(|v| *v == 0.0)
    }
    /// The instrument's mounting `M = Rx(mount_x) · Ry(mount_y)`.
    pub fn mount(&self) -> Matrix3<f64> {
        rot_x(self.get(Term::MountX)) * rot_y(self.get(Term::MountY))
    }
    /// The target's mounting `T = Ry(target_y) · Rz(target_z)`.
    pub fn target(&self) -> Matrix3<f64> {
        rot_y(self.get(Term::TargetY)) * rot_z(self.get(Term::TargetZ))
    }
    /// The actual joint angles `j + bias + k·j`, `[ψ, θ, φ]` (rad).
    pub fn actual_joints(&self, j: &JointAngles) -> [f64; 3] {
        let c = j.to_array();
        std::array::from_fn(|k| c[k] + self.0[2 + k] + self.0[9 + k] * c[k])
    }
}

/// The measured chain `M · Rz(Φ) · Rot(n, P) · Rx(Θ) · T` at commanded joints `j`.
///
/// ```
/// use dockcal::terms::{measured_chain, TermValues};
/// let e = measured_chain(&TermValues::default(), &dockcal::JointAngles::from_deg(3.0, 4.0, 5.0));
/// assert!((e.determinant() - 1.0).abs() < 1e-14);
/// ```
pub fn measured_chain(v: &TermValues, j: &JointAngles) -> Matrix3<f64> {
    let [p, t, f] = v.actual_joints(j);
    let n = v.rig_params().yaw_axis();
    v.mount() * rot_z(f) * rot_axis(&n, p) * rot_x(t) * v.target()
}

/// The measured attitude (γ, α, β) read off [`measured_chain`].
pub fn measured_attitude(v: &TermValues, j: &JointAngles) -> Attitude {
    read_off(&measured_chain(v, j))
}

/// The parts of ∂E that the read-off needs, for ∂E = A·[k]×·B: E's third row
/// and second column, as (row 3 of ∂E, column 2 of ∂E).
#[inline(always)]
fn skew_parts(
    a: &Matrix3<f64>,
    k: &Vector3<f64>,
    b: &Matrix3<f64>,
) -> (RowVector3<f64>, Vector3<f64>) {
    // r·[k]× = (r × k)ᵀ for a row r; [k]×·c = k × c.
    let r = a.row(2).transpose().cross(k).transpose() * b;
    let c = a * k.cross(&b.column(1).into_owned());
    (r, c)
}

/// The same for ∂E = A·D·B with a general D.
#[inline(always)]
fn general_parts(
    a: &Matrix3<f64>,
    d: &Matrix3<f64>,
    b: &Matrix3<f64>,
) -> (RowVector3<f64>, Vector3<f64>) {
    (a.row(2) * d * b, a * (d * b.column(1)))
}

/// The derivative of (γ, α, β) read off `e` along ∂E given by its third row and second column.
#[inline(always)]
fn read_off_parts(e: &Matrix3<f64>, (r, c): (RowVector3<f64>, Vector3<f64>)) -> [f64; 3] {
    let (e31, e32, e33, e12, e22) = (e[(2, 0)], e[(2, 1)], e[(2, 2)], e[(0, 1)], e[(1, 1)]);
    [
        (-e33 * r[0] + e31 * r[2]) / (e31 * e31 + e33 * e33),
        r[1] / (1.0 - e32 * e32).sqrt(),
        (-e22 * c[0] + e12 * c[1]) / (e12 * e12 + e22 * e22),
    ]
}

/// The measured attitude and its Jacobian ∂(γ, α, β)/∂(every term), columns in
/// the order of [`Term::ALL`] (per radian, or per unit of scale).
///
/// Each column is ∂E = A·[a]×·B with the skew matrix put in at the term's place
/// (docs/MODEL.md §11.1); only E's third row and second column are formed,
/// which is all the read-off needs.
///
/// ```
/// use dockcal::terms::{measured_attitude_jacobian, Term, TermValues};
/// let j = dockcal::JointAngles::from_deg(0.0, 0.0, 8.0);
/// let (_, jac) = measured_attitude_jacobian(&TermValues::default(), &j);
/// // k_φ moves the pitch by φ per unit of scale.
/// assert!((jac[(2, Term::ScalePhi.index())] - 8f64.to_radians()).abs() < 1e-12);
/// ```
pub fn measured_attitude_jacobian(
    v: &TermValues,
    j: &JointAngles,
) -> (Attitude, SMatrix<f64, 3, N_TERMS>) {
    let [p, t, f] = v.actual_joints(j);
    let rp = v.rig_params();
    let n = rp.yaw_axis();
    let (sp, cp) = p.sin_cos();
    let (mx, my) = (rot_x(v.get(Term::MountX)), rot_y(v.get(Term::MountY)));
    let (ty, tz) = (rot_y(v.get(Term::TargetY)), rot_z(v.get(Term::TargetZ)));
    let m = mx * my;
    let (rz, rn, rx) = (rot_z(f), rot_axis(&n, p), rot_x(t));
    // Prefixes and suffixes of E = M·Rz·Rn·Rx·T.
    let m_rz = m * rz;
    let m_rz_rn_rx = m_rz * rn * rx;
    let rx_t = rx * ty * tz;
    let rn_rx_t = rn * rx_t;
    let c_t = rz * rn_rx_t;
    let e = m * c_t;
    let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
    // ∂n/∂δ₁, ∂n/∂δ₂, and ∂Rot(n, P)/∂n along w (docs/MODEL.md §5.1).
    let (s1, c1) = rp.delta1.sin_cos();
    let (s2, c2) = rp.delta2.sin_cos();
    let drn = |w: &Vector3<f64>| {
        skew(w) * sp
            + (w * n.transpose() + n * w.transpose() - Matrix3::identity() * (2.0 * w.dot(&n)))
                * (1.0 - cp)
    };
    let d1 = drn(&Vector3::new(0.0, -s1 * c1 / n.y, -c1));
    let d2 = drn(&Vector3::new(-c2, -s2 * c2 / n.y, 0.0));
    let parts = [
        general_parts(&m_rz, &d1, &rx_t),
        general_parts(&m_rz, &d2, &rx_t),
        skew_parts(&m_rz, &n, &rn_rx_t),
        skew_parts(&m_rz_rn_rx, &x, &(ty * tz)),
        skew_parts(&m, &z, &c_t),
        skew_parts(&mx, &x, &(my * c_t)),
        skew_parts(&m, &y, &c_t),
        skew_parts(&(m_rz_rn_rx * ty), &y, &tz),
        skew_parts(&e, &z, &Matrix3::identity()),
    ];
    (read_off(&e), jacobian_of_parts(&e, parts, j))
}

/// The Jacobian over every term from the nine angle terms' parts of ∂E (in
/// term order): each part read off, and the scale columns k·c chained from the
/// joints' bias columns (∂/∂k = c · ∂/∂Δ).
fn jacobian_of_parts(
    e: &Matrix3<f64>,
    parts: [(RowVector3<f64>, Vector3<f64>); 9],
    j: &JointAngles,
) -> SMatrix<f64, 3, N_TERMS> {
    let mut jac = SMatrix::<f64, 3, N_TERMS>::zeros();
    for (col, part) in parts.into_iter().enumerate() {
        let d = read_off_parts(e, part);
        for r in 0..3 {
            jac[(r, col)] = d[r];
        }
    }
    let cmd = j.to_array();
    for k in 0..3 {
        for r in 0..3 {
            jac[(r, 9 + k)] = jac[(r, 2 + k)] * cmd[k];
        }
    }
    jac
}

/// The measured chain with everything that does not depend on the row worked
/// out once: the mountings M and T, the yaw axis n and the pieces of
/// ∂Rot(n, P)/∂δ (as [`crate::model::PreparedModel`] does for the paper's five
/// terms). [`PreparedTerms::attitude_jacobian`] gives what
/// [`measured_attitude_jacobian`] gives, to rounding, at a fraction of its cost.
///
/// ```
/// use dockcal::terms::{measured_attitude_jacobian, PreparedTerms, Term, TermValues};
/// let mut v = TermValues::default();
/// v.set(Term::MountX, 1e-4);
/// v.set(Term::ScaleTheta, 2e-4);
/// let j = dockcal::JointAngles::from_deg(3.0, 7.0, -2.0);
/// let (a, jac) = PreparedTerms::new(&v).attitude_jacobian(&j);
/// let (b, jb) = measured_attitude_jacobian(&v, &j);
/// assert!((a.roll - b.roll).abs() < 1e-15);
/// assert!((jac - jb).abs().max() < 1e-12);
/// ```
#[derive(Debug, Clone)]
pub struct PreparedTerms {
    v: TermValues,
    /// The paper's chain at the five paper terms: the yaw axis n, `[n]×`,
    /// `n nᵀ` and the pieces of ∂Rot(n, P)/∂δ, worked out once for both.
    paper: PreparedModel,
    m: Matrix3<f64>,
    t: Matrix3<f64>,
}

impl PreparedTerms {
    /// Prepares the chain at `v`.
    pub fn new(v: &TermValues) -> Self {
        Self {
            v: *v,
            paper: ModelKind::Exact.prepare(&v.rig_params()),
            m: v.mount(),
            t: v.target(),
        }
    }

    /// The paper's chain of the five paper terms (the exact model).
    pub fn paper(&self) -> &PreparedModel {
        &self.paper
    }

    /// The values the chain was prepared at.
    pub fn values(&self) -> &TermValues {
        &self.v
    }

    /// `M · Rz(Φ)`, `M · Rz(Φ) · Rot(n, P)`, `Rx(Θ)` and the sine and cosine of P.
    #[inline(always)]
    fn joints(&self, j: &JointAngles) -> (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>, f64, f64) {
        let [p, t, f] = self.v.actual_joints(j);
        let (sp, cp) = p.sin_cos();
        let rn = self.paper.yaw_rotation(sp, cp);
        let m_rz = self.m * rot_z(f);
        let a = m_rz * rn;
        (m_rz, a, rot_x(t), sp, cp)
    }

    /// A measured attitude with the chain's extra terms taken out (as [`remove_extra`]).
    pub fn remove_extra(&self, j: &JointAngles, att: &Attitude) -> (JointAngles, Attitude) {
        let c = j.to_array();
        let k = |t: Term| 1.0 + self.v.get(t);
        let j2 = JointAngles::new(
            c[0] * k(Term::ScalePsi),
            c[1] * k(Term::ScaleTheta),
            c[2] * k(Term::ScalePhi),
        );
        let e = self.m.transpose() * att.rotation() * self.t.transpose();
        (j2, read_off(&e))
    }

    /// The measured attitude at commanded joints `j` (as [`measured_attitude`]).
    pub fn attitude(&self, j: &JointAngles) -> Attitude {
        let (_, a, rx, _, _) = self.joints(j);
        read_off(&(a * rx * self.t))
    }

    /// The measured attitude and its Jacobian (as [`measured_attitude_jacobian`]).
    ///
    /// A term whose ∂E is A·[k]×·B (A, B rotations, A·B = E) has
    /// ∂E = [A·k]×·E: only the axis A·k, in the instrument's frame, is formed
    /// per term, and for the mount terms and Δφ it does not depend on the row.
    pub fn attitude_jacobian(&self, j: &JointAngles) -> (Attitude, SMatrix<f64, 3, N_TERMS>) {
        let (m_rz, a, rx, sp, cp) = self.joints(j);
        let a_rx = a * rx;
        let e = a_rx * self.t;
        let rx_t = rx * self.t;
        let (e0, e1, ec) = (e.row(0), e.row(1), e.column(1).into_owned());
        // Row 3 and column 2 of [w]×·E.
        let spatial = |w: Vector3<f64>| -> (RowVector3<f64>, Vector3<f64>) {
            (e1 * w.x - e0 * w.y, w.cross(&ec))
        };
        let d = |i: usize| self.paper.yaw_rotation_delta(i, sp, cp);
        let parts = [
            general_parts(&m_rz, &d(0), &rx_t),
            general_parts(&m_rz, &d(1), &rx_t),
            spatial(m_rz * self.paper.yaw_axis()),
            spatial(a.column(0).into_owned()),
            spatial(self.m.column(2).into_owned()),
            spatial(Vector3::x()),
            spatial(self.m.column(1).into_owned()),
            spatial(a_rx.column(1).into_owned()),
            spatial(e.column(2).into_owned()),
        ];
        (read_off(&e), jacobian_of_parts(&e, parts, j))
    }
}

/// The rig's chain at term values, evaluated at commanded joints: what a
/// compensation corrects and verifies against. Without the instrument's or
/// the target's mounting it is the paper's model (`kind`: the exact chain or
/// the closed form, prepared once) at the commands scaled by the joints'
/// scale errors, c·(1 + k); with them, the measured chain ([`PreparedTerms`]).
///
/// ```
/// use dockcal::model::{JointAngles, ModelKind};
/// use dockcal::terms::{measured_attitude, PreparedChain, PreparedTerms, Term, TermValues};
/// let mut v = TermValues::default();
/// v.set(Term::Delta1, 1e-4);
/// v.set(Term::ScalePsi, 2e-4);
/// let j = JointAngles::from_deg(3.0, 7.0, -2.0);
/// let paper = PreparedChain::new(ModelKind::Exact, &v);
/// assert!(!paper.is_mounted());
/// assert!((paper.attitude(&j).yaw - measured_attitude(&v, &j).yaw).abs() < 1e-15);
/// v.set(Term::MountX, 1e-4);
/// let mounted = PreparedChain::new(ModelKind::Exact, &v);
/// assert!(mounted.is_mounted());
/// let (a, jac) = mounted.joint_jacobian(&j);
/// assert!((a.roll - measured_attitude(&v, &j).roll).abs() < 1e-15);
/// // The scale error chains through the command: ∂/∂ψ_cmd = (1 + k_ψ)·∂/∂ψ.
/// let (_, full) = PreparedTerms::new(&v).attitude_jacobian(&j);
/// assert!((jac[(0, 0)] - full[(0, 2)] * (1.0 + 2e-4)).abs() < 1e-15);
/// ```
#[derive(Debug, Clone)]
pub struct PreparedChain {
    scale: [f64; 3],
    paper: PreparedModel,
    mounted: Option<PreparedTerms>,
}

impl PreparedChain {
    /// The chain at `v` under the paper's model `kind` (the mounted chain is the exact one).
    pub fn new(kind: ModelKind, v: &TermValues) -> Self {
        let mounting = [Term::MountX, Term::MountY, Term::TargetY, Term::TargetZ];
        Self {
            scale: [Term::ScalePsi, Term::ScaleTheta, Term::ScalePhi].map(|t| v.get(t)),
            paper: kind.prepare(&v.rig_params()),
            mounted: mounting
                .iter()
                .any(|t| v.get(*t) != 0.0)
                .then(|| PreparedTerms::new(v)),
        }
    }

    /// Whether the instrument's or the target's mounting is in the chain.
    pub fn is_mounted(&self) -> bool {
        self.mounted.is_some()
    }

    /// The command c·(1 + k) the paper's model is evaluated at.
    fn scaled(&self, c: &JointAngles) -> JointAngles {
        let k = &self.scale;
        JointAngles::new(
            c.psi * (1.0 + k[0]),
            c.theta * (1.0 + k[1]),
            c.phi * (1.0 + k[2]),
        )
    }

    /// The attitude at the command `c`.
    pub fn attitude(&self, c: &JointAngles) -> Attitude {
        match &self.mounted {
            None => self.paper.attitude(&self.scaled(c)),
            Some(p) => p.attitude(c),
        }
    }

    /// The attitude and ∂(γ, α, β)/∂(commanded ψ, θ, φ) at the command `c`.
    pub fn joint_jacobian(&self, c: &JointAngles) -> (Attitude, Matrix3<f64>) {
        let k = self.scale;
        let d = Matrix3::from_diagonal(&Vector3::new(1.0 + k[0], 1.0 + k[1], 1.0 + k[2]));
        match &self.mounted {
            None => {
                let (att, jac) = self.paper.attitude_jacobian(&self.scaled(c));
                // The chain rule through c·(1 + k).
                (att, jac.joints * d)
            }
            Some(p) => {
                let (att, j) = p.attitude_jacobian(c);
                // Columns of the joint zero errors are ∂/∂(actual joint); actual = c + Δ + k·c.
                (att, j.fixed_columns::<3>(2).into_owned() * d)
            }
        }
    }
}

/// The chain of a rig whose axes are the reference: the measured chain
/// without the instrument's and the target's mounting (`Rz(Φ) · Rot(n, P) · Rx(Θ)`,
/// the joints' scale errors in), read off as (γ, α, β).
///
/// ```
/// use dockcal::terms::{rig_attitude, Term, TermValues};
/// let mut v = TermValues::default();
/// v.set(Term::MountX, 1e-4);
/// let j = dockcal::JointAngles::from_deg(2.0, 3.0, 4.0);
/// assert_eq!(rig_attitude(&v, &j), rig_attitude(&TermValues::default(), &j));
/// ```
pub fn rig_attitude(v: &TermValues, j: &JointAngles) -> Attitude {
    let mut w = *v;
    for t in [Term::MountX, Term::MountY, Term::TargetY, Term::TargetZ] {
        w.set(t, 0.0);
    }
    measured_attitude(&w, j)
}

/// A measured attitude with the chain's extra terms taken out: the attitude
/// the paper's chain would give at the joints the scale errors make, i.e. the
/// commanded joints `j·(1 + k)` and the attitude read off `Mᵀ · E · Tᵀ`.
///
/// ```
/// use dockcal::terms::{measured_attitude, remove_extra, Term, TermValues};
/// use dockcal::model::{ModelKind, RigParams};
/// let p = RigParams::from_arcsec(20.0, 10.0, 5.0, -3.0, 2.0);
/// let mut v = TermValues::from_rig(&p);
/// v.set(Term::MountX, 1e-4);
/// v.set(Term::TargetZ, -5e-5);
/// v.set(Term::ScaleTheta, 2e-4);
/// let j = dockcal::JointAngles::from_deg(2.0, 8.0, 4.0);
/// let (j2, a2) = remove_extra(&v, &j, &measured_attitude(&v, &j));
/// let b = ModelKind::Exact.attitude(&p, &j2);
/// assert!((a2.roll - b.roll).abs() < 1e-15 && (a2.yaw - b.yaw).abs() < 1e-15);
/// ```
pub fn remove_extra(v: &TermValues, j: &JointAngles, att: &Attitude) -> (JointAngles, Attitude) {
    let c = j.to_array();
    let j2 = JointAngles::new(
        c[0] * (1.0 + v.get(Term::ScalePsi)),
        c[1] * (1.0 + v.get(Term::ScaleTheta)),
        c[2] * (1.0 + v.get(Term::ScalePhi)),
    );
    let e = v.mount().transpose() * att.rotation() * v.target().transpose();
    (j2, read_off(&e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelKind;
    use proptest::prelude::*;

    fn values(x: &[f64; N_TERMS]) -> TermValues {
        TermValues(std::array::from_fn(|k| Term::ALL[k].from_unit(x[k])))
    }

    /// The prepared chain's joint Jacobian against central differences of its
    /// own attitude, with and without the mounting, under both paper models.
    #[test]
    fn the_prepared_chain_joint_jacobian_is_its_attitude_s_derivative() {
        let x = [
            24.0, -17.5, 22.0, -15.0, 12.0, 0.0, 0.0, 0.0, 0.0, -100.0, 200.0, 50.0,
        ];
        for (kind, mount) in [
            (ModelKind::Exact, 0.0),
            (ModelKind::Closed, 0.0),
            (ModelKind::Exact, 20.0),
        ] {
            let mut v = values(&x);
            v.set(Term::MountX, Term::MountX.from_unit(mount));
            let chain = PreparedChain::new(kind, &v);
            assert_eq!(chain.is_mounted(), mount != 0.0);
            let c = JointAngles::from_deg(3.0, 5.0, -4.0);
            let (att, jac) = chain.joint_jacobian(&c);
            assert_eq!(att, chain.attitude(&c));
            let h = 1e-6;
            for k in 0..3 {
                let at = |d: f64| {
                    let mut a = c.to_array();
                    a[k] += d;
                    chain.attitude(&JointAngles::new(a[0], a[1], a[2]))
                };
                let fd = at(h).minus(&at(-h));
                for r in 0..3 {
                    let want = fd[r] / (2.0 * h);
                    assert!(
                        (jac[(r, k)] - want).abs() < 1e-7,
                        "{kind:?} {mount}: ({r},{k})"
                    );
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(100))]

        #[test]
        fn jacobian_matches_central_differences(
            psi in -30.0f64..30.0, theta in -30.0f64..30.0, phi in -30.0f64..30.0,
            x in proptest::array::uniform12(-3000.0f64..3000.0),
        ) {
            let v = values(&x);
            let j = JointAngles::from_deg(psi, theta, phi);
            let (_, jac) = measured_attitude_jacobian(&v, &j);
            let h = 1e-6;
            for c in 0..N_TERMS {
                let (mut up, mut dn) = (v, v);
                up.0[c] += h;
                dn.0[c] -= h;
                let (a, b) = (measured_attitude(&up, &j), measured_attitude(&dn, &j));
                let d = a.minus(&b);
                for r in 0..3 {
                    let fd = d[r] / (2.0 * h);
                    prop_assert!((jac[(r, c)] - fd).abs() < 1e-7,
                        "{} axis {r}: {} vs {fd}", Term::ALL[c], jac[(r, c)]);
                }
            }
        }

        #[test]
        fn paper_terms_only_is_the_exact_model(
            psi in -30.0f64..30.0, theta in -30.0f64..30.0, phi in -30.0f64..30.0,
            d in proptest::array::uniform5(-3000.0f64..3000.0),
        ) {
            let p = RigParams::from_arcsec(d[0], d[1], d[2], d[3], d[4]);
            let j = JointAngles::from_deg(psi, theta, phi);
            let (a, jac) = measured_attitude_jacobian(&TermValues::from_rig(&p), &j);
            let (b, jb) = ModelKind::Exact.attitude_jacobian(&p, &j);
            let diff = a.minus(&b);
            for r in 0..3 {
                prop_assert!(diff[r].abs() < 1e-14, "axis {r}: {}", diff[r]);
                for c in 0..5 {
                    prop_assert!((jac[(r, c)] - jb.params[(r, c)]).abs() < 1e-12,
                        "({r},{c}): {} vs {}", jac[(r, c)], jb.params[(r, c)]);
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// The prepared chain against the term-by-term formulation and against
        /// central differences of the plain chain.
        #[test]
        fn prepared_jacobian_matches_the_direct_one_and_differences(
            psi in -30.0f64..30.0, theta in -30.0f64..30.0, phi in -30.0f64..30.0,
            x in proptest::array::uniform12(-3000.0f64..3000.0),
            a in proptest::array::uniform3(-0.01f64..0.01),
        ) {
            let v = values(&x);
            let j = JointAngles::from_deg(psi, theta, phi);
            let pt = PreparedTerms::new(&v);
            let (att, jac) = pt.attitude_jacobian(&j);
            let (b, jb) = measured_attitude_jacobian(&v, &j);
            let plain = measured_attitude(&v, &j);
            for r in 0..3 {
                prop_assert!(att.minus(&b)[r].abs() < 1e-15);
                prop_assert!(pt.attitude(&j).minus(&plain)[r].abs() < 1e-15);
            }
            prop_assert!((jac - jb).abs().max() < 1e-12, "{jac} vs {jb}");
            let h = 1e-6;
            for c in 0..N_TERMS {
                let (mut up, mut dn) = (v, v);
                up.0[c] += h;
                dn.0[c] -= h;
                let d = measured_attitude(&up, &j).minus(&measured_attitude(&dn, &j));
                for r in 0..3 {
                    prop_assert!((jac[(r, c)] - d[r] / (2.0 * h)).abs() < 1e-7);
                }
            }
            // Taking the extra terms out: as the unprepared function does, bit for bit.
            let meas = Attitude { yaw: plain.yaw + a[0], roll: plain.roll + a[1], pitch: plain.pitch + a[2] };
            prop_assert_eq!(pt.remove_extra(&j, &meas), remove_extra(&v, &j, &meas));
        }
    }

    #[test]
    fn every_term_has_one_family_and_the_families_cover_them() {
        let mut seen = Vec::new();
        for f in TermFamily::ALL {
            for t in f.terms() {
                assert_eq!(t.family(), *f, "{t}");
                seen.push(*t);
            }
        }
        assert_eq!(seen, Term::ALL);
        for (k, p) in crate::model::Param::ALL.iter().enumerate() {
            assert_eq!(Term::ALL[k].name(), p.name());
            assert_eq!(Term::ALL[k].param(), Some(*p));
        }
    }

    #[test]
    fn term_lists_parse_and_refuse() {
        assert_eq!(
            "paper,mount,target,scale".parse::<TermSet>().unwrap(),
            TermSet::all()
        );
        let e = "paper,tilt".parse::<TermSet>().unwrap_err().to_string();
        assert!(e.contains("unknown term family `tilt`"), "{e}");
        assert!(e.contains("paper, mount, target, scale"), "{e}");
        assert_eq!(" , ".parse::<TermSet>(), Err(TermsError::Empty));
        let j = serde_json::to_string(&TermSet::all()).unwrap();
        assert_eq!(j, r#"["paper","mount","target","scale"]"#);
        assert_eq!(serde_json::from_str::<TermSet>(&j).unwrap(), TermSet::all());
    }
}
