//! The capture simulation's settings (`[capture]` in a problem file) and the
//! range of each, checked before any work so that no setting can make the
//! integration unbounded.

use serde::{Deserialize, Serialize};

crate::named_enum! {
    /// How the spherical joint's friction behaves at rest (docs/MODEL.md §9.2).
    pub enum FrictionModel ("friction model") {
        /// Regularised Coulomb friction while moving, with a Karnopp-type stick band:
        /// a joint slower than 3·ω_ε whose other torques are below M_ξ sticks, and
        /// the capture is at rest when all three stick.
        Stick = "stick",
        /// Coulomb friction that vanishes at rest (−M_ξ·tanh(q̇/ω_ε), no stick band):
        /// the mechanism creeps on until the contact torques fall below 1e-3·M_ξ.
        NoStiction = "no_stiction",
    }
}

/// Settings of the capture simulation. Problem files set them in `[capture]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureSettings {
    /// Misalignment of the passive mechanism from the jaws at first contact, (ψ, θ, φ) (deg).
    pub initial_misalignment_deg: [f64; 3],
    /// The jaws close until the radial force on each jaw reaches this limit, then stop (N).
    pub jaw_force_limit_n: f64,
    /// The most the jaws travel past first contact; a capture whose jaws get there
    /// before the force limit is incomplete (m).
    pub max_closing_travel_m: f64,
    /// Flank angle β′ (deg); by default half the groove angle.
    pub flank_angle_deg: Option<f64>,
    /// The friction law at rest.
    pub friction_model: FrictionModel,
    /// Regularisation speed ω_ε of the Coulomb friction (rad/s).
    pub friction_regularization_rad_per_s: f64,
    /// Time allowed after the jaws stop for the mechanism to come to rest (s).
    pub settle_time_s: f64,
    /// Relative tolerance of the integrator.
    pub rtol: f64,
    /// Absolute tolerance of the integrator.
    pub atol: f64,
    /// Interval of the recorded time history (s).
    pub sample_interval_s: f64,
    /// Points per axis of the grid over the envelope on which
    /// [`joint_errors`](super::joint_errors) simulates captures for pose sets
    /// larger than [`DIRECT_CAPTURE_LIMIT`](super::DIRECT_CAPTURE_LIMIT) (21 by default).
    pub interpolation_grid_points: usize,
}

impl Default for CaptureSettings {
    fn default() -> Self {
        Self {
            initial_misalignment_deg: [0.5, 0.5, 0.0],
            jaw_force_limit_n: 50.0,
            max_closing_travel_m: 0.01,
            flank_angle_deg: None,
            friction_model: FrictionModel::Stick,
            friction_regularization_rad_per_s: 1e-5,
            settle_time_s: 20.0,
            rtol: 1e-8,
            atol: 1e-12,
            sample_interval_s: 0.02,
            interpolation_grid_points: 21,
        }
    }
}

/// The largest initial misalignment a problem file may set, per joint (deg).
pub const MAX_MISALIGNMENT_DEG: f64 = 5.0;

/// Each numeric `[capture]` setting's allowed range `[lo, hi]` and why.
///
/// The bounds keep every capture finite in time and steps: the jaws travel at
/// most 50 mm, the settle time is at most 600 s, the tolerances and the friction
/// regularisation cannot ask for steps the integrator cannot take, and the
/// history holds at most 600 s / 1 ms samples.
pub const SETTING_RANGES: &[(&str, f64, f64, &str)] = &[
    (
        "jaw_force_limit_n",
        0.1,
        1e4,
        "a jaw's radial force, from a light touch to a heavy clamp",
    ),
    (
        "max_closing_travel_m",
        1e-5,
        0.05,
        "at most 50 mm past first contact (the jaw arm is 260 mm)",
    ),
    ("flank_angle_deg", 1.0, 89.0, "a V-groove flank"),
    (
        "friction_regularization_rad_per_s",
        1e-7,
        1e-2,
        "below 1e-7 the friction is too stiff for an explicit integrator, above 1e-2 it is not Coulomb",
    ),
    (
        "settle_time_s",
        0.1,
        600.0,
        "bounds the simulated time",
    ),
    (
        "rtol",
        1e-13,
        1e-3,
        "tighter than 1e-13 is below double precision's reach",
    ),
    ("atol", 1e-16, 1e-6, "in rad and rad/s"),
    (
        "sample_interval_s",
        1e-3,
        10.0,
        "bounds the recorded history",
    ),
    (
        "interpolation_grid_points",
        2.0,
        101.0,
        "at most 101 x 101 captures",
    ),
];

/// The allowed range of a `[capture]` setting, `[lo, hi]`, and why.
///
/// ```
/// let (lo, hi, _) = dockcal::dynamics::setting_range("atol").unwrap();
/// assert_eq!((lo, hi), (1e-16, 1e-6));
/// ```
pub fn setting_range(setting: &str) -> Option<(f64, f64, &'static str)> {
    SETTING_RANGES
        .iter()
        .find(|r| r.0 == setting)
        .map(|&(_, lo, hi, why)| (lo, hi, why))
}

/// The range a capture setting must lie in (see [`CaptureError::Setting`](super::CaptureError::Setting)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Allowed {
    /// Finite, within ±[`MAX_MISALIGNMENT_DEG`].
    Misalignment,
    /// Within `[lo, hi]`, for the reason given.
    Range(f64, f64, &'static str),
}

/// A number as a person writes it: plain for ordinary sizes, else in exponent form.
pub(super) fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

pub(super) fn setting_message(setting: &str, value: f64, allowed: Allowed) -> String {
    let (value, allowed) = (num(value), allowed);
    match allowed {
        Allowed::Misalignment => format!(
            "capture.{setting} must be three finite angles within ±{MAX_MISALIGNMENT_DEG} deg (got {value})"
        ),
        Allowed::Range(lo, hi, why) => {
            let (lo, hi) = (num(lo), num(hi));
            format!("capture.{setting} = {value} is out of range (allowed [{lo}, {hi}]: {why})")
        }
    }
}

impl CaptureSettings {
    /// Checks every setting against its range ([`SETTING_RANGES`]).
    ///
    /// ```
    /// use dockcal::dynamics::{CaptureError, CaptureSettings};
    /// let s = CaptureSettings { max_closing_travel_m: 1e308, ..Default::default() };
    /// let e = s.validate().unwrap_err();
    /// assert!(matches!(e, CaptureError::Setting { setting: "max_closing_travel_m", .. }));
    /// assert!(e.to_string().starts_with("capture.max_closing_travel_m = 1e308 is out of range (allowed [1e-5, 0.05]"), "{e}");
    /// ```
    pub fn validate(&self) -> Result<(), super::CaptureError> {
        if let Some(&v) = self
            .initial_misalignment_deg
            .iter()
            .find(|v| !v.is_finite() || v.abs() > MAX_MISALIGNMENT_DEG)
        {
            return Err(super::CaptureError::Setting {
                setting: "initial_misalignment_deg",
                value: v,
                allowed: Allowed::Misalignment,
            });
        }
        let values = [
            self.jaw_force_limit_n,
            self.max_closing_travel_m,
            self.flank_angle_deg.unwrap_or(45.0),
            self.friction_regularization_rad_per_s,
            self.settle_time_s,
            self.rtol,
            self.atol,
            self.sample_interval_s,
            self.interpolation_grid_points as f64,
        ];
        for (&(setting, lo, hi, why), value) in SETTING_RANGES.iter().zip(values) {
            if !(value.is_finite() && value >= lo && value <= hi) {
                return Err(super::CaptureError::Setting {
                    setting,
                    value,
                    allowed: Allowed::Range(lo, hi, why),
                });
            }
        }
        Ok(())
    }
}
