//! A rotary joint chain of any rig, described rather than coded (`docs/MODEL.md` §13):
//! joints from base to tool, each a nominal unit axis and a range, between a nominal
//! base frame and a nominal tool frame with a boresight; the error library generalised
//! per joint (zero bias, scale, two tilts of the axis) and for the base (mount) and the
//! tool (target) frames; the tool's rotation, its attitude (the paper's yaw/roll/pitch)
//! and its pointing direction (two angles), with their Jacobians over the terms
//! ([`PreparedChain`]); and the terms that alias one another, found from the chain
//! ([`aliases`]).
//!
//! ```text
//! R(q) = B · Rx(b_x) Ry(b_y) Rz(b_z) · Π_i Rot(n_i, q_i + Δ_i + k_i·q_i) · T · Rx(t_x) Ry(t_y) Rz(t_z)
//! n_i  = √(1 − sin²τ_i1 − sin²τ_i2) · a_i + sin τ_i1 · u_i1 + sin τ_i2 · u_i2
//! d    = R(q) · s                       (the pointing direction; s the boresight in the tool frame)
//! ```
//!
//! The paper's rig is the instance [`Chain::paper`] (joints φ, ψ, θ about z, y, x; the yaw
//! axis' tilts δ₁, δ₂ toward −z and −x), a German equatorial mount [`Chain::german_equatorial`].
//! Radians inside.
//!
//! ```
//! use dockcal::chain::{Chain, ChainValues};
//! let c = Chain::german_equatorial();
//! let p = c.prepare(&ChainValues::zero(&c)).unwrap();
//! // At HA 0, Dec 30° the ideal mount points at HA 0, Dec 30°.
//! let [h, d] = p.pointing(&[0.0, 30f64.to_radians()]).unwrap();
//! assert!(h.abs() < 1e-15 && (d.to_degrees() - 30.0).abs() < 1e-12);
//! ```

mod alias;
mod eval;
mod pointing;
pub mod tpoint;

pub use alias::{aliases, AliasGroup, AliasReport};
pub use eval::PreparedChain;
pub use pointing::{PointingRow, PointingRows};

use crate::model::{rot_x, rot_y, rot_z};
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::PI;

/// How far from 1 a unit vector's length may be.
pub const UNIT_TOLERANCE: f64 = 1e-9;

/// Adjacent joint axes closer to parallel than this (|a × b|) are refused.
pub const PARALLEL_TOLERANCE: f64 = 1e-6;

/// What is wrong with a chain's description or its term values.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChainError {
    /// No joints at all.
    #[error("the chain has no joints (expected at least one [[rig.joints]])")]
    NoJoints,
    /// Two joints share a name.
    #[error("joint name `{0}` is used twice")]
    DuplicateName(String),
    /// A name that cannot be a term prefix.
    #[error("joint name `{0}` must be letters, digits or `_`, starting with a letter")]
    BadName(String),
    /// A vector that must have length 1 does not (or is not finite).
    #[error("{}{key} = {value:?} is not a unit vector (length {length}, expected 1 within 1e-9)",
        joint.as_ref().map(|j| format!("joint `{j}`: ")).unwrap_or_default())]
    NotUnit {
        /// The joint it belongs to (`None`: the tool's boresight).
        joint: Option<String>,
        /// Which vector: `axis`, `tilt_axes` or `boresight`.
        key: &'static str,
        /// Its components.
        value: [f64; 3],
        /// Its length.
        length: f64,
    },
    /// Two adjacent joints turn about (nearly) the same axis.
    #[error("joints `{0}` and `{1}` have parallel axes (adjacent joints must turn about different axes)")]
    Parallel(String, String),
    /// A tilt direction that is not perpendicular to its joint's axis or to the other.
    #[error("joint `{joint}`: its tilt axes must be perpendicular to its axis and to each other")]
    TiltAxes {
        /// The joint.
        joint: String,
    },
    /// A joint range that is empty, reversed or not finite.
    #[error(
        "joint `{joint}`: range [{lo_deg}, {hi_deg}] deg must be finite with lo < hi, within ±360°"
    )]
    Range {
        /// The joint.
        joint: String,
        /// The lower end (deg).
        lo_deg: f64,
        /// The upper end (deg).
        hi_deg: f64,
    },
    /// A nominal frame rotation that is not finite.
    #[error("{0}: the nominal rotation must be finite")]
    Frame(&'static str),
    /// A term named twice in a list of terms to fit.
    #[error("term `{0}` is named twice (or by two names)")]
    TermTwice(String),
    /// A term name the chain does not have.
    #[error("unknown chain term `{given}` (this chain's terms: {expected})")]
    UnknownTerm {
        /// The name given.
        given: String,
        /// The chain's term names.
        expected: String,
    },
    /// A TPOINT term the rigid chain cannot express.
    #[error("TPOINT term `{term}` cannot be expressed by a rigid joint chain: {why}")]
    NotExpressible {
        /// The term.
        term: String,
        /// Why not.
        why: &'static str,
    },
    /// A TPOINT term on a chain that is not an equatorial mount's.
    #[error(
        "TPOINT term `{0}` needs an equatorial mount chain (two joints, pointing = \"ha_dec\")"
    )]
    NotEquatorial(String),
    /// Term values of the wrong length, or not finite.
    #[error("{given} term values for a chain of {expected} terms (or a value is not finite)")]
    Values {
        /// How many were given.
        given: usize,
        /// How many the chain has.
        expected: usize,
    },
    /// Joint angles of the wrong number, or not finite.
    #[error("{given} joint angles for a chain of {expected} joints (or an angle is not finite)")]
    Joints {
        /// How many were given.
        given: usize,
        /// How many joints the chain has.
        expected: usize,
    },
    /// A pointing direction asked of a chain without a boresight convention.
    #[error("the chain has no pointing convention ([rig.tool] pointing)")]
    NoPointing,
}

crate::named_enum! {
    /// How a pointing direction d (a unit vector in the base's reference frame) is
    /// written as two angles (`docs/MODEL.md` §13.1).
    ///
    /// ```
    /// use dockcal::chain::Pointing;
    /// assert_eq!("ha_dec".parse::<Pointing>().unwrap().columns(), ["ha_deg", "dec_deg"]);
    /// ```
    pub enum Pointing ("pointing convention") {
        /// Hour angle and declination: x toward (h = 0, δ = 0), y east, z the pole;
        /// h = atan2(−d_y, d_x) (west positive), δ = asin d_z.
        HaDec = "ha_dec",
        /// Azimuth and elevation: x north, y east, z up; az = atan2(d_y, d_x) (north
        /// through east), el = asin d_z.
        AzEl = "az_el",
    }
}

crate::named_enum! {
    /// What a rig's log measures of the tool: its full attitude or a pointing direction.
    ///
    /// ```
    /// assert_eq!(dockcal::chain::Measured::Pointing.dimension(), 2);
    /// ```
    pub enum Measured ("measurement kind") {
        /// The attitude (γ, α, β): three angles.
        Attitude = "attitude",
        /// The boresight's direction: two angles.
        Pointing = "pointing",
    }
}

impl Measured {
    /// How many angles one measurement has.
    pub const fn dimension(self) -> usize {
        match self {
            Measured::Attitude => 3,
            Measured::Pointing => 2,
        }
    }
}

impl Pointing {
    /// The sign of d_y in the longitude: −1 for HA (west positive), +1 for azimuth.
    pub const fn y_sign(self) -> f64 {
        match self {
            Pointing::HaDec => -1.0,
            Pointing::AzEl => 1.0,
        }
    }

    /// The log columns of the two angles, with their unit.
    pub const fn columns(self) -> [&'static str; 2] {
        match self {
            Pointing::HaDec => ["ha_deg", "dec_deg"],
            Pointing::AzEl => ["az_deg", "el_deg"],
        }
    }

    /// The two angles (longitude, latitude) of a unit vector (rad).
    ///
    /// ```
    /// use dockcal::chain::Pointing;
    /// let [az, el] = Pointing::AzEl.angles(&nalgebra::Vector3::new(0.0, 1.0, 0.0));
    /// assert!((az.to_degrees() - 90.0).abs() < 1e-12 && el.abs() < 1e-15);
    /// ```
    pub fn angles(self, d: &Vector3<f64>) -> [f64; 2] {
        [
            (self.y_sign() * d.y).atan2(d.x),
            d.z.clamp(-1.0, 1.0).asin(),
        ]
    }

    /// The unit vector of two angles (longitude, latitude), the inverse of [`Pointing::angles`].
    pub fn direction(self, [lon, lat]: [f64; 2]) -> Vector3<f64> {
        let (sl, cl) = lon.sin_cos();
        let (sb, cb) = lat.sin_cos();
        Vector3::new(cb * cl, self.y_sign() * cb * sl, sb)
    }

    /// `a − b` of two directions, the longitude difference wrapped into (−π, π] (rad).
    ///
    /// ```
    /// use dockcal::chain::Pointing;
    /// let d = Pointing::HaDec.minus([-3.1, 0.2], [3.1, 0.1]);
    /// assert!((d[0] - (2.0 * std::f64::consts::PI - 6.2)).abs() < 1e-12);
    /// ```
    pub fn minus(self, a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
        [crate::model::wrap_pi(a[0] - b[0]), a[1] - b[1]]
    }
}

/// One joint: its name, nominal unit axis (in the frame of the joint before it, all
/// frames coinciding at zero angles), the two unit directions its axis tilts toward,
/// and its range (rad).
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    name: String,
    axis: Vector3<f64>,
    tilt_axes: [Vector3<f64>; 2],
    range: [f64; 2],
}

impl Joint {
    /// A joint with the default tilt directions ([`default_tilt_axes`]); checked by [`Chain::new`].
    pub fn new(name: &str, axis: [f64; 3], range: [f64; 2]) -> Self {
        let axis = Vector3::from(axis);
        Self {
            name: name.to_string(),
            axis,
            tilt_axes: default_tilt_axes(&axis),
            range,
        }
    }

    /// The same joint tilting toward `u1` and `u2` instead.
    pub fn with_tilt_axes(mut self, u1: [f64; 3], u2: [f64; 3]) -> Self {
        self.tilt_axes = [Vector3::from(u1), Vector3::from(u2)];
        self
    }

    /// The joint's name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Its nominal unit axis.
    pub fn axis(&self) -> Vector3<f64> {
        self.axis
    }
    /// The directions its axis tilts toward (tilt 1, tilt 2).
    pub fn tilt_axes(&self) -> [Vector3<f64>; 2] {
        self.tilt_axes
    }
    /// Its range `[lo, hi]` (rad).
    pub fn range(&self) -> [f64; 2] {
        self.range
    }
}

/// The default tilt directions of an axis a: u₁ = a × e / |a × e| for e the coordinate
/// axis least aligned with a (the first such), u₂ = a × u₁.
///
/// ```
/// let [u1, u2] = dockcal::chain::default_tilt_axes(&nalgebra::Vector3::new(0.0, -1.0, 0.0));
/// assert_eq!((u1, u2), (nalgebra::Vector3::z(), -nalgebra::Vector3::x()));
/// ```
pub fn default_tilt_axes(a: &Vector3<f64>) -> [Vector3<f64>; 2] {
    let k = (0..3)
        .min_by(|&i, &j| a[i].abs().total_cmp(&a[j].abs()))
        .unwrap_or(0);
    let u1 = a.cross(&Vector3::ith(k, 1.0));
    let u1 = u1 / u1.norm().max(f64::MIN_POSITIVE);
    [u1, a.cross(&u1)]
}

/// Which error a chain term is. Angles in rad, scales plain ratios.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TermKind {
    /// Zero bias Δ of joint `i`: actual = commanded + Δ + k·commanded.
    Bias(usize),
    /// Scale error k of joint `i`.
    Scale(usize),
    /// Tilt τ of joint `i`'s axis toward its tilt axis `k` (0 or 1).
    Tilt(usize, usize),
    /// The base (mount) frame's small rotation about its axis `k` (x, y, z).
    Base(usize),
    /// The tool (target) frame's small rotation about its axis `k` (x, y, z).
    Tool(usize),
}

impl TermKind {
    /// Whether the term is a scale (ppm at the edges) rather than an angle (arcsec).
    pub fn is_scale(self) -> bool {
        matches!(self, TermKind::Scale(_))
    }
}

/// A rig's rotary chain: joints base → tool, nominal base and tool frames, the
/// boresight and how its direction is written. Built by [`Chain::new`], which checks it.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    joints: Vec<Joint>,
    base: Matrix3<f64>,
    tool: Matrix3<f64>,
    boresight: Vector3<f64>,
    pointing: Option<Pointing>,
    terms: Vec<TermKind>,
    names: Vec<String>,
}

/// The nominal rotation Rx(x)·Ry(y)·Rz(z) of a frame (rad).
pub fn frame_rotation([x, y, z]: [f64; 3]) -> Matrix3<f64> {
    rot_x(x) * rot_y(y) * rot_z(z)
}

fn check_unit(joint: Option<&str>, key: &'static str, v: &Vector3<f64>) -> Result<(), ChainError> {
    let length = v.norm();
    if length.is_finite() && (length - 1.0).abs() <= UNIT_TOLERANCE {
        Ok(())
    } else {
        Err(ChainError::NotUnit {
            joint: joint.map(str::to_string),
            key,
            value: [v.x, v.y, v.z],
            length,
        })
    }
}

fn check_joint(j: &Joint) -> Result<(), ChainError> {
    let good_name = j.name.starts_with(|c: char| c.is_ascii_alphabetic())
        && j.name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !good_name {
        return Err(ChainError::BadName(j.name.clone()));
    }
    check_unit(Some(&j.name), "axis", &j.axis)?;
    for u in &j.tilt_axes {
        check_unit(Some(&j.name), "tilt_axes", u)?;
    }
    let [u1, u2] = j.tilt_axes;
    if [u1.dot(&j.axis), u2.dot(&j.axis), u1.dot(&u2)]
        .iter()
        .any(|d| d.abs() > 1e-9)
    {
        return Err(ChainError::TiltAxes {
            joint: j.name.clone(),
        });
    }
    let [lo, hi] = j.range;
    if !(lo.is_finite() && hi.is_finite() && lo < hi && lo >= -2.0 * PI && hi <= 2.0 * PI) {
        return Err(ChainError::Range {
            joint: j.name.clone(),
            lo_deg: lo.to_degrees(),
            hi_deg: hi.to_degrees(),
        });
    }
    Ok(())
}

impl Chain {
    /// Checks and builds a chain: unique names, unit axes, adjacent axes not parallel,
    /// tilt axes perpendicular, ranges finite with lo < hi, a unit boresight and finite
    /// nominal frames (Rx·Ry·Rz of `base` and `tool`, rad).
    ///
    /// ```
    /// use dockcal::chain::{Chain, ChainError, Joint};
    /// let r = [-1.0, 1.0];
    /// let bad = Chain::new(vec![Joint::new("a", [0.0, 0.0, 1.0], r), Joint::new("b", [0.0, 0.0, 1.0], r)],
    ///     [0.0; 3], [0.0; 3], [1.0, 0.0, 0.0], None);
    /// assert!(matches!(bad, Err(ChainError::Parallel(..))));
    /// ```
    pub fn new(
        joints: Vec<Joint>,
        base: [f64; 3],
        tool: [f64; 3],
        boresight: [f64; 3],
        pointing: Option<Pointing>,
    ) -> Result<Chain, ChainError> {
        if joints.is_empty() {
            return Err(ChainError::NoJoints);
        }
        for (i, j) in joints.iter().enumerate() {
            check_joint(j)?;
            if joints[..i].iter().any(|o| o.name == j.name) {
                return Err(ChainError::DuplicateName(j.name.clone()));
            }
            if i > 0 && joints[i - 1].axis.cross(&j.axis).norm() < PARALLEL_TOLERANCE {
                return Err(ChainError::Parallel(
                    joints[i - 1].name.clone(),
                    j.name.clone(),
                ));
            }
        }
        if base.iter().any(|x| !x.is_finite()) {
            return Err(ChainError::Frame("[rig.base]"));
        }
        if tool.iter().any(|x| !x.is_finite()) {
            return Err(ChainError::Frame("[rig.tool]"));
        }
        let boresight = Vector3::from(boresight);
        check_unit(None, "boresight", &boresight)?;
        let (terms, names) = term_list(&joints);
        Ok(Chain {
            joints,
            base: frame_rotation(base),
            tool: frame_rotation(tool),
            boresight,
            pointing,
            terms,
            names,
        })
    }

    /// The paper's rig (`docs/MODEL.md` §2, §11): joints φ (z), ψ (y; tilts δ₁ toward −z,
    /// δ₂ toward −x), θ (x), base and tool nominally the static frame; the boresight is
    /// the body's ζ axis (no pointing convention: the rig measures attitudes).
    ///
    /// ```
    /// let c = dockcal::chain::Chain::paper();
    /// assert_eq!(c.term_index("psi_tilt1"), Some(c.term_index("psi_bias").unwrap() + 2));
    /// ```
    pub fn paper() -> Chain {
        let r = [(-90f64).to_radians(), 90f64.to_radians()];
        let joints = vec![
            Joint::new("phi", [0.0, 0.0, 1.0], [-PI, PI]),
            Joint::new("psi", [0.0, 1.0, 0.0], r)
                .with_tilt_axes([0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]),
            Joint::new("theta", [1.0, 0.0, 0.0], r),
        ];
        Chain::new(joints, [0.0; 3], [0.0; 3], [0.0, 0.0, 1.0], None)
            .expect("the paper's chain is valid")
    }

    /// A German equatorial mount (`docs/MODEL.md` §13.3): the HA joint `ha` about −z (the
    /// pole; h west positive), the Dec joint `dec` about −y (its mechanical angle
    /// continuous through the pole, −180°…180°), the boresight x; base frame x toward
    /// (h = 0, δ = 0), y east, z the pole. Tilts: `ha` toward x and y, `dec` toward z
    /// (the pole: −NP) and x.
    pub fn german_equatorial() -> Chain {
        let joints = vec![
            Joint::new("ha", [0.0, 0.0, -1.0], [-PI, PI])
                .with_tilt_axes([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
            Joint::new("dec", [0.0, -1.0, 0.0], [-PI, PI])
                .with_tilt_axes([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
        ];
        Chain::new(
            joints,
            [0.0; 3],
            [0.0; 3],
            [1.0, 0.0, 0.0],
            Some(Pointing::HaDec),
        )
        .expect("the German equatorial chain is valid")
    }

    /// The joints, base to tool.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    /// The nominal base frame's rotation.
    pub fn base(&self) -> Matrix3<f64> {
        self.base
    }
    /// The nominal tool frame's rotation.
    pub fn tool(&self) -> Matrix3<f64> {
        self.tool
    }
    /// The boresight, a unit vector in the tool frame.
    pub fn boresight(&self) -> Vector3<f64> {
        self.boresight
    }
    /// How a pointing direction is written, if the rig measures them.
    pub fn pointing(&self) -> Option<Pointing> {
        self.pointing
    }
    /// Every term, in the order of [`ChainValues`]: per joint bias, scale, tilt 1,
    /// tilt 2; then base x, y, z; then tool x, y, z.
    pub fn terms(&self) -> &[TermKind] {
        &self.terms
    }
    /// The terms' names (`{joint}_bias`, `{joint}_scale`, `{joint}_tilt1`, `{joint}_tilt2`,
    /// `base_x` … `tool_z`), in the same order.
    pub fn term_names(&self) -> &[String] {
        &self.names
    }
    /// The position of the term named `name`.
    pub fn term_index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
    /// The position of a term kind.
    pub fn index_of(&self, kind: TermKind) -> Option<usize> {
        self.terms.iter().position(|k| *k == kind)
    }
    /// The term named `name`, or an error listing the chain's terms.
    pub fn parse_term(&self, name: &str) -> Result<usize, ChainError> {
        self.term_index(name)
            .ok_or_else(|| ChainError::UnknownTerm {
                given: name.to_string(),
                expected: self.names.join(", "),
            })
    }
    /// The chain prepared at term values `v`.
    pub fn prepare(&self, v: &ChainValues) -> Result<PreparedChain, ChainError> {
        PreparedChain::new(self, v)
    }
}

fn term_list(joints: &[Joint]) -> (Vec<TermKind>, Vec<String>) {
    let mut terms = Vec::new();
    let mut names = Vec::new();
    for (i, j) in joints.iter().enumerate() {
        for (kind, suffix) in [
            (TermKind::Bias(i), "bias"),
            (TermKind::Scale(i), "scale"),
            (TermKind::Tilt(i, 0), "tilt1"),
            (TermKind::Tilt(i, 1), "tilt2"),
        ] {
            terms.push(kind);
            names.push(format!("{}_{suffix}", j.name));
        }
    }
    for (frame, make) in [
        ("base", TermKind::Base as fn(usize) -> TermKind),
        ("tool", TermKind::Tool),
    ] {
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            terms.push(make(k));
            names.push(format!("{frame}_{axis}"));
        }
    }
    (terms, names)
}

/// A value for every term of a chain, in the order of [`Chain::terms`] (rad, or plain ratios).
#[derive(Debug, Clone, PartialEq)]
pub struct ChainValues(pub Vec<f64>);

impl ChainValues {
    /// Every term zero: the nominal chain.
    pub fn zero(c: &Chain) -> Self {
        Self(vec![0.0; c.terms().len()])
    }
    /// The value of term `kind` (0 if the chain has no such term).
    pub fn get(&self, c: &Chain, kind: TermKind) -> f64 {
        c.index_of(kind).map_or(0.0, |i| self.0[i])
    }
}

#[cfg(test)]
mod tests;
