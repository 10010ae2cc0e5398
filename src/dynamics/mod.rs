//! The capture dynamics of the paper's Sections 2–3: the jaws close on the
//! passive docking mechanism and drag it into line against the friction of
//! the spherical joint. The residual misalignment when it comes to rest is
//! the rig's kinematic error (the role of the paper's Table 2).
//!
//! # The model, and every assumption where the paper is silent (docs/MODEL.md §9)
//!
//! - **Equations of motion** ([`rigid`]): derived from the kinetic energy of
//!   Eq. 13 for a general inertia (A, B, C need not be equal), in the Z-Y-X
//!   angles q = (ψ, θ, φ) of Eq. 1, which are regular everywhere in the
//!   envelope (θ = 0 included). The hanger frame (J_z) turns with ψ. At the zero
//!   pose ψ carries C + J_z, θ carries B (the body η axis) and φ carries A.
//! - **Friction** (Eq. 5): M_ξ = 3μQR·cos θ·(cos 2β − cos 2α₁)/(4(1 − cos³α₁)),
//!   β = asin(r/R); 1.2636·cos θ N·m with the paper's numbers. *Assumption:* it
//!   opposes the motion of each of the three joints. While moving it is
//!   −M_ξ·tanh(q̇/ω_ε); at rest it follows [`FrictionModel`]: a Karnopp-type stick
//!   band (`stick`, default) or none (`no_stiction`).
//! - **Contact** (Eq. 10; docs/MODEL.md §9.2 and erratum 9): F = k·δⁿ + D·δ̇ while
//!   δ > 0, never pulling (F ≥ 0). The problem file names k's unit, or computes
//!   it from Eqs. 7–9 ([`HertzContact`]).
//! - **Jaws** (Eq. 6): three jaws close radially at v₀ on V-grooves.
//!   *Assumption:* β′ is half the 120° groove angle, 60°. The jaws are aligned
//!   with the commanded pose, so the groove geometry seen from the jaws is the
//!   same at every setpoint: Eq. 6 at q₁ = 0, flank angle β′ and arm
//!   ρ = a·cos β′ (a = 260 mm), for ψ and θ alike; φ gets no contact torque. ψ is
//!   then a cyclic coordinate and Δψ cannot depend on ψ₁.
//!   Each jaw presses both flanks of each groove: the penetrations are
//!   δ± = (s(t) − g)·sin β′ ± L·Δq, L = ρ·cos β′, Δq the misalignment, and the three
//!   jaws' torque is −3L·(F₊ − F₋) (the exact gradient of the contact
//!   energy, so the model conserves energy without friction and damping).
//! - **End condition**: the jaws close until the radial force on each jaw,
//!   sin β′·ΣF over the flanks it presses, reaches `jaw_force_limit_n`, then stop;
//!   if they reach `max_closing_travel_m` first, the capture is incomplete.
//! - **Set-up** *(assumptions)*: the passive mechanism starts at rest, misaligned
//!   from the jaws by `initial_misalignment_deg`; time starts at first contact (g
//!   makes the leading flank touch at t = 0).
//!
//! The integrator ([`ode`]) is Dormand–Prince 5(4) with error control; the
//! starts and ends of contact on each flank and the jaws' stop are located as
//! events. Every capture reports [`Diagnostics`]: whether it is complete, and the
//! friction dead band M_ξ/K each joint can stop anywhere within.

pub mod ode;
mod readings;
pub mod rigid;
mod settings;

pub use readings::{
    assumption_variants, reading_variants, readings, sensitivity, Reading, ReadingSummary,
    Sensitivity,
};
pub use settings::{CaptureSettings, FrictionModel, MAX_MISALIGNMENT_DEG};

use crate::rig::{Contact, Friction, Rig};
use crate::settings::Validate;
use ode::{integrate, OdeError, OdeSettings, OdeStats};
use rigid::Inertias;
use serde::{Deserialize, Serialize};

/// What can go wrong in the capture simulation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CaptureError {
    /// A `[capture]` setting is out of its range (bad input).
    #[error(transparent)]
    Setting(#[from] crate::settings::SettingError),
    /// The envelope does not make an interpolation grid (bad input).
    #[error("interpolation grid of the captures")]
    Grid(#[from] crate::grid::GridError),
    /// The integrator failed (a numerical failure).
    #[error("capture at psi1 = {psi_deg:.3} deg, theta1 = {theta_deg:.3} deg")]
    Integration {
        /// ψ₁ (deg).
        psi_deg: f64,
        /// θ₁ (deg).
        theta_deg: f64,
        /// The integrator's failure.
        source: OdeError,
    },
    /// A capture did not complete, so it has no kinematic error to give (for
    /// [`joint_errors`]; `dockcal dynamics` reports it as a warning and exit 4).
    #[error(
        "the capture at psi1 = {psi_deg:.3} deg, theta1 = {theta_deg:.3} deg is incomplete: {why}"
    )]
    Incomplete {
        /// ψ₁ (deg).
        psi_deg: f64,
        /// θ₁ (deg).
        theta_deg: f64,
        /// What is missing, from [`Diagnostics::why_incomplete`].
        why: String,
    },
}

/// The spherical joint's friction torque M_ξ (Eq. 5) at tilt θ (N·m).
///
/// ```
/// use dockcal::rig::Friction;
/// let f = Friction { mu: 0.4, load_n: 60.0, ball_radius_m: 0.04, mandrel_radius_m: 0.014, alpha1: std::f64::consts::FRAC_PI_2 };
/// let m = dockcal::dynamics::friction_torque(&f, 0.0);
/// assert!((m - 1.2636).abs() < 5e-5);
/// ```
pub fn friction_torque(f: &Friction, theta: f64) -> f64 {
    let beta = (f.mandrel_radius_m / f.ball_radius_m).asin();
    3.0 * f.mu
        * f.load_n
        * f.ball_radius_m
        * theta.cos()
        * ((2.0 * beta).cos() - (2.0 * f.alpha1).cos())
        / (4.0 * (1.0 - f.alpha1.cos().powi(3)))
}

/// Contact force of Eq. 10, F = k·δⁿ + D·δ̇ for δ > 0, never pulling (N).
///
/// ```
/// assert_eq!(dockcal::dynamics::contact_force(1e5, 100.0, 1.5, -1e-3, 1.0), 0.0);
/// assert_eq!(dockcal::dynamics::contact_force(1e5, 100.0, 1.5, 1e-4, -1.0), 0.0);
/// ```
pub fn contact_force(k: f64, d: f64, n: f64, delta: f64, delta_dot: f64) -> f64 {
    if delta <= 0.0 {
        0.0
    } else {
        (k * delta.powf(n) + d * delta_dot).max(0.0)
    }
}

/// Hertz penetration for a force (docs/MODEL.md, erratum 9): δ = (9F²/(16E*²R))^(1/3).
///
/// ```
/// use dockcal::dynamics::{hertz_force, hertz_penetration};
/// let d = hertz_penetration(250.0, 2.1e11 / 2.0, 0.01);
/// assert!((hertz_force(d, 2.1e11 / 2.0, 0.01) - 250.0).abs() < 1e-9);
/// ```
pub fn hertz_penetration(force: f64, e_star: f64, radius: f64) -> f64 {
    (9.0 * force * force / (16.0 * e_star * e_star * radius)).cbrt()
}

/// Hertz force for a penetration: F = (4/3)·E*·√R·δ^(3/2).
///
/// ```
/// assert_eq!(dockcal::dynamics::hertz_force(-1.0, 1e11, 0.01), 0.0);
/// ```
pub fn hertz_force(delta: f64, e_star: f64, radius: f64) -> f64 {
    4.0 / 3.0 * e_star * radius.sqrt() * delta.max(0.0).powf(1.5)
}

/// Eqs. 7–9's materials and curvature radii of a jaw's contact: the Hertz
/// constant k = (4/3)·E*·√R of F = k·δ^1.5 (docs/MODEL.md, erratum 9).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HertzContact {
    /// Young's modulus E₁ of the jaw's ball (Pa).
    pub youngs_modulus_1_pa: f64,
    /// Poisson ratio μ₁ of the ball.
    pub poisson_ratio_1: f64,
    /// Curvature radius R₁ of the ball (m).
    pub radius_1_m: f64,
    /// Young's modulus E₂ of the groove's flank (Pa).
    pub youngs_modulus_2_pa: f64,
    /// Poisson ratio μ₂ of the flank.
    pub poisson_ratio_2: f64,
    /// Curvature radius R₂ of the flank (m); `None` for a flat flank.
    pub radius_2_m: Option<f64>,
}

impl HertzContact {
    /// E* of Eq. 9: 1/E* = (1 − μ₁²)/E₁ + (1 − μ₂²)/E₂ (Pa).
    pub fn e_star(&self) -> f64 {
        1.0 / ((1.0 - self.poisson_ratio_1.powi(2)) / self.youngs_modulus_1_pa
            + (1.0 - self.poisson_ratio_2.powi(2)) / self.youngs_modulus_2_pa)
    }

    /// R of Eq. 8: 1/R = 1/R₁ + 1/R₂ (m).
    pub fn radius(&self) -> f64 {
        1.0 / (1.0 / self.radius_1_m + self.radius_2_m.map_or(0.0, |r| 1.0 / r))
    }

    /// The stiffness k = (4/3)·E*·√R (N/m^1.5).
    ///
    /// ```
    /// // A steel ball of 5 mm radius on a flat steel flank: 1.1e10 N/m^1.5.
    /// let h = dockcal::dynamics::HertzContact { youngs_modulus_1_pa: 2.1e11, poisson_ratio_1: 0.3, radius_1_m: 0.005,
    ///     youngs_modulus_2_pa: 2.1e11, poisson_ratio_2: 0.3, radius_2_m: None };
    /// assert!((h.stiffness() / 1.088e10 - 1.0).abs() < 1e-3);
    /// ```
    pub fn stiffness(&self) -> f64 {
        4.0 / 3.0 * self.e_star() * self.radius().sqrt()
    }
}

/// A steel ball of 5 mm radius on a flat steel flank (E = 210 GPa, μ = 0.3): the
/// Hertz contact [`readings`] compares with.
pub const STEEL_BALL_5MM: HertzContact = HertzContact {
    youngs_modulus_1_pa: 2.1e11,
    poisson_ratio_1: 0.3,
    radius_1_m: 0.005,
    youngs_modulus_2_pa: 2.1e11,
    poisson_ratio_2: 0.3,
    radius_2_m: None,
};

/// Which parts of the physics act in a [`Capture`], and overrides of the rig's
/// inertia and contact damping. The default is the full model, as
/// [`Capture::new`] builds it; the rest isolate one part of the model for tests
/// of the equations of motion (energy conservation, free motion).
///
/// ```
/// use dockcal::dynamics::{Capture, CaptureSettings, Physics};
/// let p = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// // Free motion: no friction, no contact; a body at rest stays at rest.
/// let free = Physics { friction: false, contact: false, ..Physics::default() };
/// let c = Capture::with_physics(&p.rig, 0.1, 0.1, &CaptureSettings::default(), free).unwrap();
/// let y = [0.1, 0.1, 0.0, 0.0, 0.0, 0.0];
/// assert_eq!(c.rhs(0.0, &y), [0.0; 6]);
/// assert_eq!(c.physics(), free);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Physics {
    /// Whether the joint friction (Eq. 5) acts.
    pub friction: bool,
    /// Whether the jaws close; if not, they hold the travel at which the jaw force
    /// would reach its limit with the mechanism centred ([`Capture::held_travel`]).
    pub jaws_move: bool,
    /// Whether the jaws touch the grooves at all.
    pub contact: bool,
    /// Replaces the contact damping D of the rig (N·s/m), e.g. 0 for energy conservation.
    pub contact_damping: Option<f64>,
    /// Replaces the rig's inertias.
    pub inertias: Option<Inertias>,
}

impl Default for Physics {
    fn default() -> Self {
        Self {
            friction: true,
            jaws_move: true,
            contact: true,
            contact_damping: None,
            inertias: None,
        }
    }
}

crate::named_enum! {
    /// How the jaws' closing ended.
    pub enum JawEnd ("jaw end") {
        /// The jaw force reached `jaw_force_limit_n`: the rig's end condition.
        ForceLimit = "force_limit",
        /// The jaws reached `max_closing_travel_m` first.
        MaxTravel = "max_travel",
        /// The jaws did not move ([`Physics::jaws_move`] off).
        Held = "held",
        /// The jaws were still closing when the run ended.
        Closing = "closing",
    }
}

/// One group's capture: its setup and physics.
#[derive(Debug, Clone)]
pub struct Capture {
    setpoint: [f64; 3],
    inertia: Inertias,
    friction: Friction,
    contact: Contact,
    /// Flank angle and arm per contact joint (ψ, θ): (β′, ρ).
    flank: [(f64, f64); 2],
    gap: f64,
    /// When the jaws stop (s): at the latest the end of the maximum travel.
    t_close: f64,
    eps: f64,
    physics: Physics,
    settings: CaptureSettings,
}

/// A sample of a capture's time history.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    /// Time since first contact (s).
    pub t: f64,
    /// Joint angles (rad).
    pub q: [f64; 3],
    /// Joint rates (rad/s).
    pub qd: [f64; 3],
    /// Contact forces per jaw on the ψ flanks (+, −) and θ flanks (+, −) (N).
    pub forces: [f64; 4],
}

/// What a finished capture says about itself: whether it ended as a rig's capture
/// ends, and the friction dead band of each contact joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diagnostics {
    /// How the jaws' closing ended.
    pub jaw_end: JawEnd,
    /// When the jaws stopped (s).
    pub jaw_stop_time: f64,
    /// The radial force on each jaw at the end (N).
    pub jaw_force: f64,
    /// Whether each flank (ψ+, ψ−, θ+, θ−) carries force at the end.
    pub flanks_engaged: [bool; 4],
    /// Whether the mechanism came to rest within the settle time.
    pub at_rest: bool,
    /// The grooves' torsional stiffness about the centre per contact joint (ψ, θ),
    /// K = 6·n·k·L²·δ₀ⁿ⁻¹ with δ₀ the flanks' mean penetration at the end (N·m/rad).
    pub groove_stiffness: [f64; 2],
    /// The dead band M_ξ/K per contact joint (rad): with stiction the mechanism can
    /// stop anywhere within it of the centre; `None` where K = 0.
    pub dead_band: [Option<f64>; 2],
}

impl Diagnostics {
    /// Every flank engaged at rest and the jaws at their force limit.
    pub fn complete(&self) -> bool {
        self.why_incomplete().is_none()
    }

    /// What keeps the capture from being complete, in words; `None` if it is complete.
    pub fn why_incomplete(&self) -> Option<String> {
        let mut why = Vec::new();
        if !self.at_rest {
            why.push("not at rest at the end of the settle time".to_string());
        }
        match self.jaw_end {
            JawEnd::MaxTravel => why.push(format!(
                "the jaws reached the maximum travel at {:.3} N, short of the force limit",
                self.jaw_force
            )),
            JawEnd::Closing => why.push("the jaws were still closing".to_string()),
            JawEnd::ForceLimit | JawEnd::Held => {}
        }
        let names = ["psi+", "psi-", "theta+", "theta-"];
        let idle: Vec<&str> = (0..4)
            .filter(|&k| !self.flanks_engaged[k])
            .map(|k| names[k])
            .collect();
        if !idle.is_empty() {
            why.push(format!("flanks {} carry no force", idle.join(", ")));
        }
        (!why.is_empty()).then(|| why.join("; "))
    }

    /// |residual| / dead band per contact joint, given the capture's kinematic error.
    pub fn residual_over_dead_band(&self, error: &[f64; 3]) -> [Option<f64>; 2] {
        std::array::from_fn(|j| self.dead_band[j].map(|b| error[j].abs() / b))
    }

    /// Whether the residual sits at the dead band's edge (within 10 %), per contact joint.
    pub fn at_dead_band(&self, error: &[f64; 3]) -> [bool; 2] {
        self.residual_over_dead_band(error)
            .map(|r| r.is_some_and(|r| (r - 1.0).abs() <= 0.1))
    }
}

/// A finished capture.
#[derive(Debug, Clone)]
pub struct CaptureResult {
    /// Commanded (ψ₁, θ₁, φ₁) (rad).
    pub setpoint: [f64; 3],
    /// Final kinematic errors (Δψ, Δθ, Δφ) = final − commanded (rad).
    pub error: [f64; 3],
    /// When the mechanism came to rest (s), if it did within the settle time.
    pub rest_time: Option<f64>,
    /// When the run ended (s).
    pub end_time: f64,
    /// The time history.
    pub history: Vec<Sample>,
    /// Integrator figures.
    pub stats: OdeStats,
    /// Completeness and the dead band.
    pub diagnostics: Diagnostics,
}

impl CaptureResult {
    /// The kinematic errors, or [`CaptureError::Incomplete`] when the capture is not complete.
    pub fn complete_error(&self) -> Result<[f64; 3], CaptureError> {
        match self.diagnostics.why_incomplete() {
            None => Ok(self.error),
            Some(why) => Err(CaptureError::Incomplete {
                psi_deg: self.setpoint[0].to_degrees(),
                theta_deg: self.setpoint[1].to_degrees(),
                why,
            }),
        }
    }
}

/// The flank angle β′ and the jaw's arm ρ = l·cos β′ with Eq. 6's l at q₁ = 0, l = a:
/// the groove as the jaws, aligned with the commanded pose, see it at every setpoint.
fn flank_geometry(c: &Contact, beta_p: f64) -> (f64, f64) {
    (beta_p, c.jaw_arm_m * beta_p.cos())
}

/// The capture's state with the jaw travel: (q, q̇, s).
type State = [f64; 7];

/// The joint part (q, q̇) of a [`State`].
fn joints(z: &State) -> [f64; 6] {
    std::array::from_fn(|i| z[i])
}

/// Half-width of the drive's force band: the jaws slow linearly from v₀ to rest
/// as the jaw force rises through the last 10 % below its limit.
const FORCE_BAND: f64 = 0.1;

impl Capture {
    /// Sets up the capture of a group at setpoint (ψ₁, θ₁) (rad), φ₁ = 0, with the full physics.
    pub fn new(
        rig: &Rig,
        psi1: f64,
        theta1: f64,
        s: &CaptureSettings,
    ) -> Result<Self, CaptureError> {
        Self::with_physics(rig, psi1, theta1, s, Physics::default())
    }

    /// Sets up a capture as [`Capture::new`] does, with only part of the physics
    /// (see [`Physics`]).
    pub fn with_physics(
        rig: &Rig,
        psi1: f64,
        theta1: f64,
        s: &CaptureSettings,
        physics: Physics,
    ) -> Result<Self, CaptureError> {
        s.validate()?;
        let mut c = rig.contact;
        if let Some(d) = physics.contact_damping {
            c.damping = d;
        }
        let beta_p = s
            .flank_angle_deg
            .map_or(c.groove_angle / 2.0, f64::to_radians);
        let flank = [flank_geometry(&c, beta_p), flank_geometry(&c, beta_p)];
        let e0 = s.initial_misalignment_deg.map(f64::to_radians);
        let gap = (0..2)
            .map(|j| flank[j].1 * flank[j].0.cos() * e0[j].abs() / flank[j].0.sin())
            .fold(0.0, f64::max);
        Ok(Self {
            setpoint: [psi1, theta1, 0.0],
            inertia: physics.inertias.unwrap_or(Inertias {
                jz: rig.inertia.jz,
                abc: rig.inertia.mandrel,
            }),
            friction: rig.friction,
            contact: c,
            flank,
            gap,
            t_close: s.max_closing_travel_m / c.jaw_speed_m_per_s,
            eps: s.friction_regularization_rad_per_s,
            physics,
            settings: s.clone(),
        })
    }

    /// Commanded (ψ₁, θ₁, φ₁) (rad).
    pub fn setpoint(&self) -> [f64; 3] {
        self.setpoint
    }

    /// The parts of the physics that act.
    pub fn physics(&self) -> Physics {
        self.physics
    }

    /// The regularised friction torques on the three joints at state `y` (N·m):
    /// −M_ξ(θ)·tanh(q̇/ω_ε) per joint, or zero without friction.
    pub fn friction_torques(&self, y: &[f64; 6]) -> [f64; 3] {
        if !self.physics.friction {
            return [0.0; 3];
        }
        let m = friction_torque(&self.friction, y[1]);
        std::array::from_fn(|j| -m * (y[3 + j] / self.eps).tanh())
    }

    /// The initial state: at rest, misaligned by the set-up misalignment.
    pub fn initial_state(&self) -> [f64; 6] {
        let e0 = self.settings.initial_misalignment_deg.map(f64::to_radians);
        [
            self.setpoint[0] + e0[0],
            self.setpoint[1] + e0[1],
            self.setpoint[2] + e0[2],
            0.0,
            0.0,
            0.0,
        ]
    }

    /// When the jaws stop at the latest, at the maximum travel (s).
    pub fn closing_time(&self) -> f64 {
        self.t_close
    }

    /// The lever L = ρ·cos β′ of each contact joint (ψ, θ) (m): δ± = base ± L·Δq.
    pub fn levers(&self) -> [f64; 2] {
        self.flank.map(|(be, rho)| rho * be.cos())
    }

    /// The jaw travel past first contact at which, with the mechanism centred and at
    /// rest, the jaw force is at its limit (m): where [`Physics::jaws_move`] off holds them.
    pub fn held_travel(&self) -> f64 {
        let c = &self.contact;
        let sb = self.flank[0].0.sin();
        let d0 =
            (self.settings.jaw_force_limit_n / (4.0 * c.stiffness * sb)).powf(1.0 / c.exponent);
        self.gap + d0 / sb
    }

    /// Jaw travel past first contact and its rate at time t.
    fn travel(&self, t: f64) -> (f64, f64) {
        let v = self.contact.jaw_speed_m_per_s;
        if !self.physics.jaws_move {
            (self.held_travel(), 0.0)
        } else if t < self.t_close {
            (v * t, v)
        } else {
            (v * self.t_close, 0.0)
        }
    }

    /// Penetrations and their rates of the four flanks (ψ+, ψ−, θ+, θ−) with the jaws
    /// at the prescribed travel of time t.
    fn flanks(&self, t: f64, y: &[f64; 6]) -> [(f64, f64); 4] {
        self.flanks_at(self.travel(t), y)
    }

    /// Penetrations and their rates of the four flanks at jaw travel and rate `(s, ṡ)`.
    fn flanks_at(&self, (s, sd): (f64, f64), y: &[f64; 6]) -> [(f64, f64); 4] {
        let mut out = [(0.0, 0.0); 4];
        for j in 0..2 {
            let (be, rho) = self.flank[j];
            let dq = y[j] - self.setpoint[j];
            let base = (s - self.gap) * be.sin();
            let based = sd * be.sin();
            let lever = rho * be.cos();
            out[2 * j] = (base + lever * dq, based + lever * y[3 + j]);
            out[2 * j + 1] = (base - lever * dq, based - lever * y[3 + j]);
        }
        out
    }

    /// Contact forces per jaw on the four flanks (N).
    pub fn forces(&self, t: f64, y: &[f64; 6]) -> [f64; 4] {
        self.forces_at(self.travel(t), y)
    }

    /// Contact forces per jaw on the four flanks at jaw travel and rate `(s, ṡ)` (N).
    fn forces_at(&self, travel: (f64, f64), y: &[f64; 6]) -> [f64; 4] {
        if !self.physics.contact {
            return [0.0; 4];
        }
        let c = &self.contact;
        self.flanks_at(travel, y)
            .map(|(d, dd)| contact_force(c.stiffness, c.damping, c.exponent, d, dd))
    }

    /// The radial force on each jaw, sin β′·ΣF over the flanks it presses (N): the
    /// force conjugate to the jaw travel.
    pub fn jaw_force(&self, t: f64, y: &[f64; 6]) -> f64 {
        self.jaw_force_at(self.travel(t), y)
    }

    /// The radial force on each jaw at jaw travel and rate `(s, ṡ)` (N).
    fn jaw_force_at(&self, travel: (f64, f64), y: &[f64; 6]) -> f64 {
        let f = self.forces_at(travel, y);
        (0..2)
            .map(|j| self.flank[j].0.sin() * (f[2 * j] + f[2 * j + 1]))
            .sum()
    }

    /// Generalised torques of the contact (N·m).
    #[cfg(test)]
    fn contact_torque(&self, t: f64, y: &[f64; 6]) -> [f64; 3] {
        self.contact_torque_at(self.travel(t), y)
    }

    /// Generalised torques of the contact at jaw travel and rate `(s, ṡ)` (N·m).
    fn contact_torque_at(&self, travel: (f64, f64), y: &[f64; 6]) -> [f64; 3] {
        let f = self.forces_at(travel, y);
        let mut tau = [0.0; 3];
        for j in 0..2 {
            let (be, rho) = self.flank[j];
            tau[j] = -3.0 * rho * be.cos() * (f[2 * j] - f[2 * j + 1]);
        }
        tau
    }

    /// The right-hand side of the state equation.
    pub fn rhs(&self, t: f64, y: &[f64; 6]) -> [f64; 6] {
        self.rhs_at(self.travel(t), y)
    }

    /// The right-hand side with the jaws at travel and rate `(s, ṡ)`.
    fn rhs_at(&self, travel: (f64, f64), y: &[f64; 6]) -> [f64; 6] {
        let q = [y[0], y[1], y[2]];
        let qd = [y[3], y[4], y[5]];
        let mut tau = self.contact_torque_at(travel, y);
        for (t, f) in tau.iter_mut().zip(self.friction_torques(y)) {
            *t += f;
        }
        let a = self.inertia.accelerations(&q, &qd, &tau);
        [qd[0], qd[1], qd[2], a[0], a[1], a[2]]
    }

    /// Kinetic plus contact (elastic) energy (J).
    pub fn energy(&self, t: f64, y: &[f64; 6]) -> f64 {
        let c = &self.contact;
        let elastic: f64 = if !self.physics.contact {
            0.0
        } else {
            self.flanks(t, y)
                .iter()
                .filter(|(d, _)| *d > 0.0)
                .map(|(d, _)| 3.0 * c.stiffness * d.powf(c.exponent + 1.0) / (c.exponent + 1.0))
                .sum()
        };
        self.inertia
            .kinetic_energy(&[y[0], y[1], y[2]], &[y[3], y[4], y[5]])
            + elastic
    }

    /// The inertias.
    pub fn inertias(&self) -> Inertias {
        self.inertia
    }

    /// Whether the mechanism is at rest: every joint moves no faster than the
    /// regularised friction's creep, 3·ω_ε (tanh(3) = 0.995), and feels a contact
    /// torque below M_ξ (the stick band, [`FrictionModel::Stick`]) or below
    /// 1e-3·M_ξ (no stiction: it has crept to the centre).
    fn at_rest_at(&self, travel: (f64, f64), y: &[f64; 6]) -> bool {
        let m = friction_torque(&self.friction, y[1]);
        let breakaway = match self.settings.friction_model {
            FrictionModel::Stick => m,
            FrictionModel::NoStiction => 1e-3 * m,
        };
        let tau = self.contact_torque_at(travel, y);
        (0..3).all(|j| y[3 + j].abs() < 3.0 * self.eps && tau[j].abs() < breakaway)
    }

    /// The drive's jaw speed at travel s (m/s): v₀ while the jaw force is more than
    /// 10 % below its limit, slowing linearly to rest at the limit, and zero at the
    /// maximum travel. The force is taken without the jaw's own damping term.
    fn jaw_rate(&self, s: f64, y: &[f64; 6]) -> f64 {
        if !self.physics.jaws_move || s >= self.settings.max_closing_travel_m {
            return 0.0;
        }
        let lim = self.settings.jaw_force_limit_n;
        let f = self.jaw_force_at((s, 0.0), y);
        self.contact.jaw_speed_m_per_s * ((lim - f) / (FORCE_BAND * lim)).clamp(0.0, 1.0)
    }

    /// The jaws' travel and rate: driven by the force-limited drive from the state's
    /// travel, or prescribed in time.
    fn drive(&self, t: f64, z: &State, driven: bool) -> (f64, f64) {
        if driven {
            (z[6], self.jaw_rate(z[6], &joints(z)))
        } else {
            self.travel(t)
        }
    }

    /// A sample of the history at joint state `y`.
    fn sample_at(&self, t: f64, travel: (f64, f64), y: &[f64; 6]) -> Sample {
        Sample {
            t,
            q: [y[0], y[1], y[2]],
            qd: [y[3], y[4], y[5]],
            forces: self.forces_at(travel, y),
        }
    }

    /// Integrates from `y0` at t = 0 to `t_end`, the jaws driven or prescribed; with
    /// `stop_at_rest`, ends when the jaws are still and the mechanism is at rest.
    fn integrate_capture(
        &self,
        y0: [f64; 6],
        t_end: f64,
        stop_at_rest: bool,
        driven: bool,
    ) -> Result<CaptureResult, CaptureError> {
        let o = OdeSettings {
            rtol: self.settings.rtol,
            atol: self.settings.atol,
            h0: 1e-4,
            h_max: 0.02,
            ..Default::default()
        };
        let z0 = [y0[0], y0[1], y0[2], y0[3], y0[4], y0[5], 0.0];
        let dt = self.settings.sample_interval_s;
        let mut history = vec![self.sample_at(0.0, self.drive(0.0, &z0, driven), &y0)];
        let (mut next_sample, mut rest_time, mut jaw_stop) = (dt, None, 0.0);
        let v = self.contact.jaw_speed_m_per_s;
        let (t, z, _, stats) = integrate(
            |t, z: &State| {
                let tr = self.drive(t, z, driven);
                let d = self.rhs_at(tr, &joints(z));
                [
                    d[0],
                    d[1],
                    d[2],
                    d[3],
                    d[4],
                    d[5],
                    if driven { tr.1 } else { 0.0 },
                ]
            },
            z0,
            0.0,
            t_end,
            &o,
            |t, z| {
                let f = self.flanks_at(self.drive(t, z, driven), &joints(z));
                f.iter().map(|f| f.0).collect()
            },
            |t, z, _| {
                let (tr, y) = (self.drive(t, z, driven), joints(z));
                if t >= next_sample {
                    history.push(self.sample_at(t, tr, &y));
                    next_sample = t + dt;
                }
                let still = if driven {
                    tr.1 < 1e-3 * v
                } else {
                    !self.physics.jaws_move || t >= self.t_close
                };
                if !still {
                    jaw_stop = t;
                }
                let rest = stop_at_rest && still && self.at_rest_at(tr, &y);
                if rest {
                    rest_time = Some(t);
                }
                !rest
            },
        )
        .map_err(|source| CaptureError::Integration {
            psi_deg: self.setpoint[0].to_degrees(),
            theta_deg: self.setpoint[1].to_degrees(),
            source,
        })?;
        let tr = self.drive(t, &z, driven);
        if history.last().is_some_and(|s| s.t < t) {
            history.push(self.sample_at(t, tr, &joints(&z)));
        }
        let jaw_end = self.jaw_end(tr, &joints(&z), driven);
        let r = (t, joints(&z), rest_time, stats, history);
        Ok(self.finish(r, tr, (jaw_end, jaw_stop)))
    }

    /// How the jaws' closing ended, at the end of a run.
    fn jaw_end(&self, (s, sd): (f64, f64), y: &[f64; 6], driven: bool) -> JawEnd {
        if !self.physics.jaws_move {
            JawEnd::Held
        } else if !driven || s >= self.settings.max_closing_travel_m {
            JawEnd::MaxTravel
        } else if sd < 1e-3 * self.contact.jaw_speed_m_per_s && self.jaw_force_at((s, 0.0), y) > 0.0
        {
            JawEnd::ForceLimit
        } else {
            JawEnd::Closing
        }
    }

    /// Runs the capture from first contact: the jaws close until the jaw force reaches
    /// its limit (the drive slows through the last 10 % below it), or the maximum
    /// travel, and the mechanism comes to rest; at most the closing time plus the
    /// settle time.
    ///
    /// ```
    /// use dockcal::dynamics::Capture;
    /// let p = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
    /// let r = Capture::new(&p.rig, 0.1, 0.1, &p.capture).unwrap().run().unwrap();
    /// assert!(r.rest_time.is_some() && r.diagnostics.complete());
    /// ```
    pub fn run(&self) -> Result<CaptureResult, CaptureError> {
        let t_end = self.t_close + self.settings.settle_time_s;
        self.integrate_capture(self.initial_state(), t_end, true, self.physics.jaws_move)
    }

    /// Integrates from `y0` at t = 0 to `t_end` with the jaws prescribed: held
    /// ([`Physics::jaws_move`] off) or closing at v₀ to the maximum travel; with
    /// `stop_at_rest`, ends when the mechanism is at rest and the jaws are still.
    pub fn run_from(
        &self,
        y0: [f64; 6],
        t_end: f64,
        stop_at_rest: bool,
    ) -> Result<CaptureResult, CaptureError> {
        self.integrate_capture(y0, t_end, stop_at_rest, false)
    }

    /// The result and its diagnostics at the end of a run.
    fn finish(
        &self,
        (t, y, rest_time, stats, history): (f64, [f64; 6], Option<f64>, OdeStats, Vec<Sample>),
        travel: (f64, f64),
        (jaw_end, jaw_stop_time): (JawEnd, f64),
    ) -> CaptureResult {
        let c = &self.contact;
        let m = friction_torque(&self.friction, y[1]);
        let pen = self.flanks_at(travel, &y);
        let groove_stiffness: [f64; 2] = std::array::from_fn(|j| {
            let d0 = 0.5 * (pen[2 * j].0 + pen[2 * j + 1].0);
            let l = self.levers()[j];
            if d0 > 0.0 && self.physics.contact {
                6.0 * c.exponent * c.stiffness * l * l * d0.powf(c.exponent - 1.0)
            } else {
                0.0
            }
        });
        let diagnostics = Diagnostics {
            jaw_end,
            jaw_stop_time,
            jaw_force: self.jaw_force_at(travel, &y),
            flanks_engaged: self.forces_at(travel, &y).map(|f| f > 0.0),
            at_rest: rest_time.is_some(),
            groove_stiffness,
            dead_band: groove_stiffness.map(|k| (k > 0.0).then(|| m / k)),
        };
        CaptureResult {
            setpoint: self.setpoint,
            error: std::array::from_fn(|j| y[j] - self.setpoint[j]),
            rest_time,
            end_time: t,
            history,
            stats,
            diagnostics,
        }
    }
}

/// Runs the capture of every group of a problem, in parallel; `progress()` is called as each ends.
///
/// ```
/// let p = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let r = dockcal::dynamics::run_groups(&p.rig, &p.capture, &|| {}).unwrap();
/// assert_eq!(r.len(), 24);
/// ```
pub fn run_groups(
    rig: &Rig,
    s: &CaptureSettings,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<CaptureResult>, CaptureError> {
    use rayon::prelude::*;
    rig.groups
        .par_iter()
        .map(|&(p, t)| {
            let r = Capture::new(rig, p, t, s)?.run();
            progress();
            r
        })
        .collect()
}

/// Above this many poses, [`joint_errors`] interpolates from captures on a grid.
pub const DIRECT_CAPTURE_LIMIT: usize = 1000;

/// The capture's kinematic errors (Δψ, Δθ, Δφ) (rad) at each commanded pose, in
/// parallel: the joint errors a real rig's capture leaves, for synthetic logs.
///
/// Up to [`DIRECT_CAPTURE_LIMIT`] poses, each pose's capture is simulated. Beyond,
/// the captures are simulated on an n × n grid over the problem's envelope
/// (n = [`CaptureSettings::interpolation_grid_points`], 21 by default) and
/// interpolated bilinearly, so that a million-row log takes seconds, not hours.
/// A capture that does not complete is [`CaptureError::Incomplete`]: it has no
/// kinematic error to give.
///
/// ```
/// let p = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let e = dockcal::dynamics::joint_errors(&p.rig, &p.capture, &[dockcal::JointAngles::from_deg(4.0, 6.0, 0.0)]).unwrap();
/// assert!(e[0][1] != 0.0 && e[0][1].abs() < 1e-3f64.to_radians());
/// ```
pub fn joint_errors(
    rig: &Rig,
    s: &CaptureSettings,
    poses: &[crate::model::JointAngles],
) -> Result<Vec<[f64; 3]>, CaptureError> {
    if poses.len() <= DIRECT_CAPTURE_LIMIT {
        let pts: Vec<(f64, f64)> = poses.iter().map(|c| (c.psi, c.theta)).collect();
        return direct_errors(rig, s, &pts);
    }
    let env = &rig.envelope;
    let n = s.interpolation_grid_points;
    let grid = crate::grid::Grid2::new(env.psi.linspace(n), env.theta.linspace(n))?;
    let nodes: Vec<(f64, f64)> = grid.nodes().collect();
    let at_nodes = direct_errors(rig, s, &nodes)?;
    Ok(poses
        .iter()
        .map(|c| {
            let st = grid.stencil(c.psi, c.theta);
            std::array::from_fn(|j| st.iter().map(|&(k, w)| w * at_nodes[k][j]).sum())
        })
        .collect())
}

/// The capture's kinematic errors at each (ψ₁, θ₁), each simulated, in parallel;
/// an incomplete capture is an error.
fn direct_errors(
    rig: &Rig,
    s: &CaptureSettings,
    pts: &[(f64, f64)],
) -> Result<Vec<[f64; 3]>, CaptureError> {
    use rayon::prelude::*;
    pts.par_iter()
        .map(|&(p, t)| Capture::new(rig, p, t, s)?.run()?.complete_error())
        .collect()
}

/// The largest |kinematic error| per joint over a set of captures (rad).
///
/// ```
/// let p = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let r = dockcal::dynamics::run_groups(&p.rig, &p.capture, &|| {}).unwrap();
/// let l = dockcal::dynamics::largest_errors(&r);
/// assert!(r.iter().all(|g| g.error[1].abs() <= l[1]));
/// ```
pub fn largest_errors(results: &[CaptureResult]) -> [f64; 3] {
    std::array::from_fn(|j| results.iter().map(|g| g.error[j].abs()).fold(0.0, f64::max))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem() -> Rig {
        crate::io::Problem::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/problems/paper-rig.toml"
        )))
        .unwrap()
        .rig
    }

    #[test]
    fn paper_friction_is_1_2636_cos_theta() {
        let p = problem();
        for th in [0.0f64, 0.1, 0.17, 0.5] {
            assert!((friction_torque(&p.friction, th) - 1.2636 * th.cos()).abs() < 5e-5 * th.cos());
        }
    }

    #[test]
    fn contact_torque_is_the_gradient_of_the_contact_energy() {
        let p = problem();
        let physics = Physics {
            friction: false,
            jaws_move: false,
            ..Physics::default()
        };
        let c = Capture::with_physics(&p, 0.07, 0.1, &CaptureSettings::default(), physics).unwrap();
        let y = [0.07 + 0.003, 0.1 - 0.002, 0.0, 0.0, 0.0, 0.0];
        let tau = c.contact_torque(3.0, &y);
        for j in 0..2 {
            let h = 1e-8;
            let (mut a, mut b) = (y, y);
            a[j] += h;
            b[j] -= h;
            let dv = (c.energy(3.0, &a) - c.energy(3.0, &b)) / (2.0 * h);
            assert!(
                (tau[j] + dv).abs() < 1e-5 * tau[j].abs().max(1.0),
                "{j}: {} vs {}",
                tau[j],
                -dv
            );
        }
    }
}
