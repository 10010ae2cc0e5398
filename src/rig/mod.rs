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

use crate::model::{arcsec_to_rad, Param, RigParams};
use crate::terms::{Reference, Term, TermUnit, TermValues};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

mod log_rows;
pub use log_rows::{LogRows, Measurement};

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

/// One estimate of a term beyond the paper's five, in the term's unit
/// (arc-seconds, or ppm for scale terms; [`crate::terms::Term::unit`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TermEstimate {
    /// The estimate (arcsec or ppm).
    pub value: f64,
    /// Its standard deviation (same unit); `None` when fixed or undetermined.
    pub std: Option<f64>,
    /// Whether it was held fixed.
    pub fixed: bool,
}

/// The estimates keyed by [`Param`]; every parameter has one. In JSON an
/// object keyed by the parameters' names (`parameters.delta1.value_arcsec`).
/// A calibration with terms beyond the paper's five carries them too
/// (`parameters.mount_x.value_arcsec`, `parameters.scale_theta.value_ppm`).
///
/// ```
/// use dockcal::rig::{ParamEstimate, Parameters, TermEstimate};
/// use dockcal::model::Param;
/// use dockcal::terms::Term;
/// let mut p = Parameters::from_fn(|q| ParamEstimate { value_arcsec: q.index() as f64, std_arcsec: None, fixed: false });
/// assert_eq!(p[Param::BiasTheta].value_arcsec, 3.0);
/// let json = serde_json::to_value(p).unwrap();
/// assert_eq!(json["bias_theta"]["value_arcsec"], 3.0);
/// assert_eq!(serde_json::from_value::<Parameters>(json).unwrap(), p);
/// p.set_extra(Term::ScaleTheta, Some(TermEstimate { value: 200.0, std: Some(3.0), fixed: false }));
/// let json = serde_json::to_value(p).unwrap();
/// assert_eq!(json["scale_theta"]["std_ppm"], 3.0);
/// assert_eq!(serde_json::from_value::<Parameters>(json).unwrap(), p);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Parameters {
    paper: [ParamEstimate; N_PARAMS],
    extra: [Option<TermEstimate>; N_EXTRA],
}

/// How many terms beyond the paper's five the library has.
const N_EXTRA: usize = crate::terms::N_TERMS - N_PARAMS;

impl Parameters {
    /// The estimates `f(p)` for every parameter `p`.
    pub fn from_fn(mut f: impl FnMut(Param) -> ParamEstimate) -> Self {
        Self {
            paper: std::array::from_fn(|k| f(Param::ALL[k])),
            extra: [None; N_EXTRA],
        }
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
        Param::ALL.iter().copied().zip(self.paper.iter())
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
            arcsec_to_rad(self.paper[k].value_arcsec)
        }))
    }

    /// The estimate of a term beyond the paper's five, if the calibration has it.
    pub fn extra(&self, t: Term) -> Option<TermEstimate> {
        t.index().checked_sub(N_PARAMS).and_then(|k| self.extra[k])
    }

    /// Sets (or, with `None`, removes) the estimate of a term beyond the paper's five;
    /// a paper term is left alone.
    pub fn set_extra(&mut self, t: Term, e: Option<TermEstimate>) {
        if let Some(k) = t.index().checked_sub(N_PARAMS) {
            self.extra[k] = e;
        }
    }

    /// The terms beyond the paper's five this calibration has, with their estimates.
    pub fn extras(&self) -> impl Iterator<Item = (Term, TermEstimate)> + '_ {
        Term::extra()
            .iter()
            .zip(self.extra.iter())
            .filter_map(|(t, e)| e.map(|e| (*t, e)))
    }

    /// Every term's value in the code's units (rad, plain ratios), terms it lacks zero.
    ///
    /// ```
    /// use dockcal::rig::{ParamEstimate, Parameters, TermEstimate};
    /// use dockcal::terms::Term;
    /// let mut p = Parameters::from_fn(|_| ParamEstimate { value_arcsec: 0.0, std_arcsec: None, fixed: false });
    /// p.set_extra(Term::ScalePhi, Some(TermEstimate { value: 100.0, std: None, fixed: true }));
    /// assert_eq!(p.term_values().get(Term::ScalePhi), 1e-4);
    /// ```
    pub fn term_values(&self) -> TermValues {
        let mut v = TermValues::from_rig(&self.rig_params());
        for (t, e) in self.extras() {
            v.set(t, t.from_unit(e.value));
        }
        v
    }

    /// Sets the estimate of a paper parameter.
    pub fn set(&mut self, p: Param, e: ParamEstimate) {
        self.paper[p.index()] = e;
    }
}

impl std::ops::Index<Param> for Parameters {
    type Output = ParamEstimate;
    fn index(&self, p: Param) -> &ParamEstimate {
        &self.paper[p.index()]
    }
}

/// One estimate as JSON has it: arc-second keys, or ppm keys for scale terms.
#[derive(Serialize, Deserialize)]
struct RawEstimate {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    value_arcsec: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    value_ppm: Option<f64>,
    #[serde(default)]
    std_arcsec: Option<f64>,
    #[serde(default)]
    std_ppm: Option<f64>,
    #[serde(default)]
    fixed: bool,
}

/// A term estimate in its JSON form: `{value_<unit>, std_<unit>, fixed}`.
struct ExtraOut(Term, TermEstimate);

impl Serialize for ExtraOut {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let u = self.0.unit().suffix();
        let mut m = s.serialize_map(Some(3))?;
        m.serialize_entry(&format!("value_{u}"), &self.1.value)?;
        m.serialize_entry(&format!("std_{u}"), &self.1.std)?;
        m.serialize_entry("fixed", &self.1.fixed)?;
        m.end()
    }
}

impl Serialize for Parameters {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(None)?;
        for (p, e) in self.iter() {
            m.serialize_entry(&p, e)?;
        }
        for (t, e) in self.extras() {
            m.serialize_entry(&t, &ExtraOut(t, e))?;
        }
        m.end()
    }
}

impl<'de> Deserialize<'de> for Parameters {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut map = std::collections::BTreeMap::<Term, RawEstimate>::deserialize(d)?;
        let mut paper = [None; N_PARAMS];
        for (k, p) in Param::ALL.iter().enumerate() {
            let raw = map
                .remove(&Term::ALL[k])
                .ok_or_else(|| D::Error::custom(format!("missing parameter `{p}`")))?;
            let value_arcsec = raw.value_arcsec.ok_or_else(|| {
                D::Error::custom(format!("parameter `{p}`: missing field `value_arcsec`"))
            })?;
            paper[k] = Some(ParamEstimate {
                value_arcsec,
                std_arcsec: raw.std_arcsec,
                fixed: raw.fixed,
            });
        }
        let mut out = Self {
            paper: paper.map(|e| e.expect("every parameter was read")),
            extra: [None; N_EXTRA],
        };
        for (t, raw) in map {
            let (value, std) = match t.unit() {
                TermUnit::Arcsec => (raw.value_arcsec, raw.std_arcsec),
                TermUnit::Ppm => (raw.value_ppm, raw.std_ppm),
            };
            let u = t.unit().suffix();
            let value = value.ok_or_else(|| {
                D::Error::custom(format!("parameter `{t}`: missing field `value_{u}`"))
            })?;
            out.set_extra(
                t,
                Some(TermEstimate {
                    value,
                    std,
                    fixed: raw.fixed,
                }),
            );
        }
        Ok(out)
    }
}

/// The largest |value| of any of the paper's five a calibration may carry (arc-seconds, 1°):
/// the rig's errors are tens of arc-seconds, the fit starts from zero, and the
/// closed form is first order in them (docs/MODEL.md §4); a degree is far beyond
/// any rig this tool is for and far inside the region where the model still holds.
pub const MAX_PARAM_ARCSEC: f64 = 3600.0;

/// The largest |scale error| of a joint a rig may have (1 %: 10⁴ ppm).
pub const MAX_JOINT_SCALE: f64 = 0.01;

/// The largest |mount term| a rig may have when it is a rig error (0.01 rad, about 34′).
pub const MAX_MOUNT: f64 = 0.01;

/// Why calibrated values are not a rig this tool compensates: the one plausibility rule
/// that `calibrate` (before it writes) and `compensate` (before it solves) share.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Implausible {
    /// The paper's five are not finite or beyond ±[`MAX_PARAM_ARCSEC`].
    #[error("the calibrated parameters {arcsec:?} (arcsec) are not a usable rig (not finite or beyond {MAX_PARAM_ARCSEC} arcsec)")]
    Params {
        /// δ₁, δ₂, Δψ, Δθ, Δφ (arcsec).
        arcsec: [f64; 5],
    },
    /// The joints' scale errors are not finite or beyond ±[`MAX_JOINT_SCALE`].
    #[error("the joints' scale errors {ppm:?} (ppm) are not finite or beyond 10000 ppm")]
    Scale {
        /// k_ψ, k_θ, k_φ (ppm).
        ppm: [f64; 3],
    },
    /// The instrument's mounting is not finite or beyond ±[`MAX_MOUNT`].
    #[error("the instrument's mounting {arcsec:?} (arcsec) is not finite or beyond 0.01 rad")]
    Mount {
        /// mount_x, mount_y (arcsec).
        arcsec: [f64; 2],
    },
}

/// Checks a rig: the paper's five `params` (rad), the joints' scale errors `joint_scale`
/// [k_ψ, k_θ, k_φ] (plain ratios) and the instrument's mounting `mount` (rad).
///
/// ```
/// use dockcal::model::RigParams;
/// use dockcal::rig::{check_plausible, Implausible};
/// assert!(check_plausible(&RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0), &[1e-4; 3], &[0.0; 2]).is_ok());
/// let big = RigParams::from_arcsec(-11172.0, 0.0, 0.0, 0.0, 0.0);
/// assert!(matches!(check_plausible(&big, &[0.0; 3], &[0.0; 2]), Err(Implausible::Params { .. })));
/// assert!(matches!(check_plausible(&RigParams::ideal(), &[0.0, -0.98, 0.0], &[0.0; 2]), Err(Implausible::Scale { .. })));
/// ```
pub fn check_plausible(
    params: &RigParams,
    joint_scale: &[f64; 3],
    mount: &[f64; 2],
) -> Result<(), Implausible> {
    let arcsec = params.to_arcsec();
    if arcsec
        .iter()
        .any(|v| !(v.is_finite() && v.abs() <= MAX_PARAM_ARCSEC))
    {
        return Err(Implausible::Params { arcsec });
    }
    if joint_scale
        .iter()
        .any(|v| !(v.is_finite() && v.abs() <= MAX_JOINT_SCALE))
    {
        return Err(Implausible::Scale {
            ppm: joint_scale.map(|v| v * 1e6),
        });
    }
    if mount
        .iter()
        .any(|v| !(v.is_finite() && v.abs() <= MAX_MOUNT))
    {
        return Err(Implausible::Mount {
            arcsec: mount.map(crate::model::rad_to_arcsec),
        });
    }
    Ok(())
}

impl Parameters {
    /// The joints' scale errors [k_ψ, k_θ, k_φ] (plain ratios; zero for terms not fitted).
    pub fn joint_scale(&self) -> [f64; 3] {
        let v = self.term_values();
        [Term::ScalePsi, Term::ScaleTheta, Term::ScalePhi].map(|t| v.get(t))
    }

    /// The instrument's mounting [mount_x, mount_y] (rad) as the rig error a compensation
    /// corrects under `reference`: zero unless the mount terms are rig errors there.
    pub fn rig_mount(&self, reference: Reference) -> [f64; 2] {
        if !reference.is_rig_error(crate::terms::TermFamily::Mount) {
            return [0.0; 2];
        }
        let v = self.term_values();
        [v.get(Term::MountX), v.get(Term::MountY)]
    }

    /// [`check_plausible`] of the rig these values describe under `reference`: what
    /// `compensate` refuses, checked where a calibration is made too.
    ///
    /// ```
    /// use dockcal::rig::{Implausible, ParamEstimate, Parameters, TermEstimate};
    /// use dockcal::terms::{Reference, Term};
    /// let mut p = Parameters::from_fn(|_| ParamEstimate { value_arcsec: 10.0, std_arcsec: Some(1.0), fixed: false });
    /// assert!(p.check_plausible(Reference::Rig).is_ok());
    /// p.set_extra(Term::ScalePsi, Some(TermEstimate { value: -982461.0, std: Some(5.0), fixed: false }));
    /// assert!(matches!(p.check_plausible(Reference::Rig), Err(Implausible::Scale { .. })));
    /// ```
    pub fn check_plausible(&self, reference: Reference) -> Result<(), Implausible> {
        check_plausible(
            &self.rig_params(),
            &self.joint_scale(),
            &self.rig_mount(reference),
        )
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
