//! The rig as a physical thing: its joint ranges, constants and
//! measurements, the types every stage shares. This is the bottom layer with
//! [`crate::model`] and [`crate::grid`]: it depends on nothing above it.
//!
//! ```
//! use dockcal::rig::{Interval, JointBox};
//! let deg = |a: f64, b: f64| Interval { lo: a.to_radians(), hi: b.to_radians() };
//! let b = JointBox { psi: deg(0.0, 10.0), theta: deg(0.0, 10.0), phi: deg(0.0, 10.0) };
//! assert!(b.theta.contains(5f64.to_radians()));
//! ```

use crate::model::{arcsec_to_rad, Attitude, JointAngles, Param, RigParams};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A closed interval `[lo, hi]` (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// Lower end (rad).
    pub lo: f64,
    /// Upper end (rad).
    pub hi: f64,
}

impl Interval {
    /// Whether `x` lies in the interval.
    pub fn contains(&self, x: f64) -> bool {
        x >= self.lo && x <= self.hi
    }
    /// `n ≥ 2` evenly spaced points from `lo` to `hi`, both included.
    ///
    /// ```
    /// use dockcal::rig::Interval;
    /// assert_eq!(Interval { lo: 0.0, hi: 1.0 }.linspace(3), vec![0.0, 0.5, 1.0]);
    /// ```
    pub fn linspace(&self, n: usize) -> Vec<f64> {
        let n = n.max(2);
        (0..n)
            .map(|i| self.lo + (self.hi - self.lo) * i as f64 / (n - 1) as f64)
            .collect()
    }
}

/// A box over the three joints (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointBox {
    /// Yaw joint ψ.
    pub psi: Interval,
    /// Tilt joint θ.
    pub theta: Interval,
    /// Third joint φ.
    pub phi: Interval,
}

impl JointBox {
    /// The three intervals in the order ψ, θ, φ.
    pub fn axes(&self) -> [Interval; 3] {
        [self.psi, self.theta, self.phi]
    }
}

/// Friction constants of the spherical joint (Eq. 5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// Friction coefficient μ.
    pub mu: f64,
    /// Axial load Q (N).
    pub load_n: f64,
    /// Ball radius R (m).
    pub ball_radius_m: f64,
    /// Mandrel radius r (m).
    pub mandrel_radius_m: f64,
    /// Contact half-angle α₁ (rad).
    pub alpha1: f64,
}

/// Contact constants of the jaws (Eqs. 6–10).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Equivalent stiffness k (N/mⁿ).
    pub stiffness: f64,
    /// Damping D (N·s/m).
    pub damping: f64,
    /// Stiffness exponent n.
    pub exponent: f64,
    /// Radial jaw speed v₀ (m/s).
    pub jaw_speed_m_per_s: f64,
    /// Opening angle of the V-groove (rad).
    pub groove_angle: f64,
    /// Jaw arm a (m).
    pub jaw_arm_m: f64,
}

/// Rotational inertias (kg·m²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertia {
    /// Hanger frame about z, J_z.
    pub jz: f64,
    /// Mandrel principal inertias A, B, C about ξ, η, ζ.
    pub mandrel: [f64; 3],
}

/// One row of a rig log (radians inside).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// 1-based line in the log (0 for rows not read from a file).
    pub line: usize,
    /// The commanded joint angles.
    pub cmd: JointAngles,
    /// The measured attitude.
    pub att: Attitude,
    /// Standard deviations of the measured (γ, α, β) (rad), when the log gives them.
    pub sigma: Option<[f64; 3]>,
}

/// One group of the paper's Table 2: commanded angles and the simulated kinematic errors (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicError {
    /// Commanded ψ₁ (rad).
    pub psi: f64,
    /// Commanded θ₁ (rad).
    pub theta: f64,
    /// Δψ = ψ − ψ₁ (rad).
    pub dpsi: f64,
    /// Δθ = θ − θ₁ (rad).
    pub dtheta: f64,
}

/// One row of the paper's printed Table 3 (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrintedError {
    /// ψ₁ (rad).
    pub psi: f64,
    /// θ₁ (rad).
    pub theta: f64,
    /// Printed Δγ (rad).
    pub dyaw: f64,
    /// Printed Δα (rad).
    pub droll: f64,
}

/// A rig: its name, envelope, joint range, the paper's groups and the
/// constants of its mechanics. What a problem file describes, less the
/// stages' settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// The rig's name.
    pub name: String,
    /// Tolerance d on the non-orthogonality δ₁, δ₂ (rad).
    pub tolerance: f64,
    /// The operating envelope of desired setpoints.
    pub envelope: JointBox,
    /// What the joints can reach (contains the envelope).
    pub joint_range: JointBox,
    /// The paper's groups (ψ, θ) of Table 1 (rad).
    pub groups: Vec<(f64, f64)>,
    /// Friction of the spherical joint.
    pub friction: Friction,
    /// Jaw contact.
    pub contact: Contact,
    /// Inertias.
    pub inertia: Inertia,
}

impl Rig {
    /// The non-orthogonality tolerance d in arc-seconds.
    pub fn tolerance_arcsec(&self) -> f64 {
        crate::model::rad_to_arcsec(self.tolerance)
    }
}

/// One parameter's estimate, in arc-seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ParamEstimate {
    /// The estimate (arcsec).
    pub value_arcsec: f64,
    /// Its standard deviation (arcsec); `null` when fixed or undetermined.
    pub std_arcsec: Option<f64>,
    /// Whether it was held fixed.
    #[serde(default)]
    pub fixed: bool,
}

/// How many parameters a report holds: one per [`Param`].
const N_PARAMS: usize = Param::ALL.len();

/// The estimates keyed by [`Param`]; every parameter has one. In JSON an
/// object keyed by the parameters' names (`parameters.delta1.value_arcsec`).
///
/// ```
/// use dockcal::rig::{ParamEstimate, Parameters};
/// use dockcal::model::Param;
/// let p = Parameters::from_fn(|q| ParamEstimate { value_arcsec: q.index() as f64, std_arcsec: None, fixed: false });
/// assert_eq!(p[Param::BiasTheta].value_arcsec, 3.0);
/// let json = serde_json::to_value(p).unwrap();
/// assert_eq!(json["bias_theta"]["value_arcsec"], 3.0);
/// assert_eq!(serde_json::from_value::<Parameters>(json).unwrap(), p);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Parameters([ParamEstimate; N_PARAMS]);

impl Parameters {
    /// The estimates `f(p)` for every parameter `p`.
    pub fn from_fn(mut f: impl FnMut(Param) -> ParamEstimate) -> Self {
        Self(std::array::from_fn(|k| f(Param::ALL[k])))
    }

    /// The estimates with their parameters, in the order of [`Param::ALL`].
    ///
    /// ```
    /// use dockcal::rig::{ParamEstimate, Parameters};
    /// let p = Parameters::from_fn(|_| ParamEstimate { value_arcsec: 1.0, std_arcsec: None, fixed: false });
    /// let names: Vec<_> = p.iter().map(|(q, _)| q.name()).collect();
    /// assert_eq!(names, dockcal::model::PARAM_NAMES);
    /// ```
    pub fn iter(&self) -> impl Iterator<Item = (Param, &ParamEstimate)> {
        Param::ALL.iter().copied().zip(self.0.iter())
    }

    /// The estimates in arc-seconds, as a [`RigParams`] in radians.
    ///
    /// ```
    /// use dockcal::rig::{ParamEstimate, Parameters};
    /// let p = Parameters::from_fn(|q| ParamEstimate { value_arcsec: 3600.0 * q.index() as f64, std_arcsec: None, fixed: false });
    /// assert!((p.rig_params().bias_phi - 4f64.to_radians()).abs() < 1e-15);
    /// ```
    pub fn rig_params(&self) -> RigParams {
        RigParams::from_array(std::array::from_fn(|k| {
            arcsec_to_rad(self.0[k].value_arcsec)
        }))
    }
}

impl std::ops::Index<Param> for Parameters {
    type Output = ParamEstimate;
    fn index(&self, p: Param) -> &ParamEstimate {
        &self.0[p.index()]
    }
}

impl Serialize for Parameters {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(self.iter())
    }
}

impl<'de> Deserialize<'de> for Parameters {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut map = std::collections::BTreeMap::<Param, ParamEstimate>::deserialize(d)?;
        let mut out = [None; N_PARAMS];
        for (k, p) in Param::ALL.iter().enumerate() {
            out[k] = Some(map.remove(p).ok_or_else(|| {
                <D::Error as serde::de::Error>::custom(format!("missing parameter `{p}`"))
            })?);
        }
        Ok(Self(out.map(|e| e.expect("every parameter was read"))))
    }
}

crate::named_enum! {
    /// How a calibration ended.
    pub enum CalibrationStatus ("status") {
        /// Every parameter is determined and the solver converged.
        Converged = "converged",
        /// The last solver stage stopped at its iteration limit.
        MaxIterations = "max_iterations",
        /// The log cannot determine some direction of the parameters.
        Undetermined = "undetermined",
    }
}
