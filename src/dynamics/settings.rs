//! The capture simulation's settings (`[capture]` in a problem file) and their
//! validation, before any work, so that no setting can make the integration
//! unbounded.

use crate::settings::{check, check_because, Allowed, Length, SettingError, Validate};
use serde::{Deserialize, Serialize};

/// The section of a problem file the settings are read from ([`SettingError::section`]).
const SECTION: &str = "capture";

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
    #[serde(deserialize_with = "crate::settings::exact_list")]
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

impl Validate for CaptureSettings {
    /// Checks every setting against its range. The bounds keep every capture finite in
    /// time and steps: the jaws travel at most 50 mm, the settle time is at most 600 s,
    /// the tolerances and the friction regularisation cannot ask for steps the
    /// integrator cannot take, and the history holds at most 600 s / 1 ms samples.
    ///
    /// ```
    /// use dockcal::dynamics::CaptureSettings;
    /// use dockcal::settings::{Allowed, Validate};
    /// let s = CaptureSettings { max_closing_travel_m: 1e308, ..Default::default() };
    /// let e = s.validate().unwrap_err();
    /// assert_eq!((e.key.as_str(), e.allowed), ("max_closing_travel_m", Allowed::Closed(1e-5, 0.05)));
    /// assert!(e.to_string().starts_with("capture.max_closing_travel_m = 1e308 must be within [1e-5, 0.05]"), "{e}");
    /// ```
    fn validate(&self) -> Result<(), SettingError> {
        use Allowed::Closed;
        let c =
            |key, value: f64, lo, hi, why| check_because(SECTION, key, value, Closed(lo, hi), why);
        check(
            SECTION,
            "initial_misalignment_deg",
            self.initial_misalignment_deg,
            Allowed::List(
                Length::Exactly(3),
                &Closed(-MAX_MISALIGNMENT_DEG, MAX_MISALIGNMENT_DEG),
            ),
        )?;
        let force = "a jaw's radial force, from a light touch to a heavy clamp";
        c("jaw_force_limit_n", self.jaw_force_limit_n, 0.1, 1e4, force)?;
        c(
            "max_closing_travel_m",
            self.max_closing_travel_m,
            1e-5,
            0.05,
            "at most 50 mm past first contact (the jaw arm is 260 mm)",
        )?;
        if let Some(b) = self.flank_angle_deg {
            c("flank_angle_deg", b, 1.0, 89.0, "a V-groove flank")?;
        }
        c(
            "friction_regularization_rad_per_s",
            self.friction_regularization_rad_per_s,
            1e-7,
            1e-2,
            "below 1e-7 the friction is too stiff for an explicit integrator, above 1e-2 it is not Coulomb",
        )?;
        c(
            "settle_time_s",
            self.settle_time_s,
            0.1,
            600.0,
            "bounds the simulated time",
        )?;
        let rtol = "tighter than 1e-13 is below double precision's reach";
        c("rtol", self.rtol, 1e-13, 1e-3, rtol)?;
        c("atol", self.atol, 1e-16, 1e-6, "in rad and rad/s")?;
        let dt = self.sample_interval_s;
        c(
            "sample_interval_s",
            dt,
            1e-3,
            10.0,
            "bounds the recorded history",
        )?;
        check_because(
            SECTION,
            "interpolation_grid_points",
            self.interpolation_grid_points,
            Closed(2.0, 101.0),
            "at most 101 x 101 captures",
        )
    }
}
