//! The capture dynamics of the paper's Sections 2–3: the jaws close on the
//! passive docking mechanism and drag it into line against the friction of
//! the spherical joint. The residual misalignment when it comes to rest is
//! the rig's kinematic error (the role of the paper's Table 2).
//!
//! # The model, and every assumption where the paper is silent
//!
//! - **Equations of motion** ([`rigid`]): derived from the kinetic energy of
//!   Eq. 13 for a general inertia (A, B, C need not be equal), in the Z-Y-X
//!   angles q = (ψ, θ, φ) of Eq. 1, which are regular everywhere in the
//!   envelope (θ = 0 included). The hanger frame (J_z) turns with ψ.
//! - **Friction** (Eq. 5): M_ξ = 3μQR·cos θ·(cos 2β − cos 2α₁)/(4(1 − cos³α₁)),
//!   β = asin(r/R); 1.2636·cos θ N·m with the paper's numbers. *Assumption:* it
//!   opposes the motion of each of the three joints (the paper subtracts it from
//!   M_θ and M_ψ and is silent on φ). Coulomb friction is regularised as
//!   −M_ξ·tanh(q̇/ω_ε), ω_ε = `friction_regularization_rad_per_s`; once the jaws
//!   have closed, a joint slower than 3·ω_ε whose other torques are below M_ξ
//!   sticks, and the simulation ends when all three stick.
//! - **Contact** (Eq. 10 with k given; docs/MODEL.md §9.2 and erratum 9): F = k·δⁿ + D·δ̇ while
//!   δ > 0, never pulling (F ≥ 0); k = 1e5, D = 100, n = 1.5.
//! - **Jaws** (Eq. 6): three jaws close radially at v₀ = 1 mm/s on V-grooves.
//!   *Assumption:* β′ is half the 120° groove angle, 60°. For a joint with
//!   setpoint q₁ the flank is seen at β_e = β′ − q₁ and the jaw acts at the arm
//!   of Eq. 6 at first contact, ρ = l·cos β_e with l = a·sin q₁/tan β_e + a·cos q₁
//!   (a = 260 mm). *Assumption:* the oblique impact (θ) follows the same law
//!   as the front impact (ψ), with θ₁ for ψ₁; φ gets no contact torque.
//!   Each jaw presses both flanks of its groove: the penetrations are
//!   δ± = (s(t) − g)·sin β_e ± ρ·cos β_e·Δq, Δq the misalignment, and the three
//!   jaws' torque is −3ρ·cos β_e·(F₊ − F₋) (the exact gradient of the contact
//!   energy, so the model conserves energy without friction and damping).
//! - **Set-up** *(assumptions)*: the active mechanism's jaws are aligned with the
//!   commanded pose; the passive one starts at rest, misaligned from it by
//!   `initial_misalignment_deg`; time starts at first contact (g makes the
//!   leading flank touch at t = 0); the jaws travel `closing_travel_m` past first
//!   contact, then stop.
//!
//! The integrator ([`ode`]) is Dormand–Prince 5(4) with error control; the
//! starts and ends of contact on each flank and the jaws' stop are located as
//! events.

pub mod ode;
pub mod rigid;

use crate::rig::{Contact, Friction, Rig};
use ode::{integrate, OdeError, OdeSettings, OdeStats};
use rigid::Inertias;
use serde::{Deserialize, Serialize};

/// Settings of the capture simulation. Problem files set them in `[capture]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureSettings {
    /// Misalignment of the passive mechanism from the jaws at first contact, (ψ, θ, φ) (deg).
    pub initial_misalignment_deg: [f64; 3],
    /// Jaw travel past first contact before the jaws stop (m).
    pub closing_travel_m: f64,
    /// Flank angle β′ (deg); by default half the groove angle.
    pub flank_angle_deg: Option<f64>,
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
    /// Points per axis of the grid over the envelope on which [`joint_errors`]
    /// simulates captures for pose sets larger than [`DIRECT_CAPTURE_LIMIT`]
    /// (at least 2; 21 by default).
    pub interpolation_grid_points: usize,
}

impl Default for CaptureSettings {
    fn default() -> Self {
        Self {
            initial_misalignment_deg: [0.5, 0.5, 0.0],
            closing_travel_m: 0.005,
            flank_angle_deg: None,
            friction_regularization_rad_per_s: 1e-5,
            settle_time_s: 20.0,
            rtol: 1e-8,
            atol: 1e-12,
            sample_interval_s: 0.02,
            interpolation_grid_points: 21,
        }
    }
}

impl CaptureSettings {
    /// Checks the settings.
    ///
    /// ```
    /// use dockcal::dynamics::{CaptureError, CaptureSettings};
    /// let s = CaptureSettings { closing_travel_m: -0.005, ..Default::default() };
    /// let e = s.validate().unwrap_err();
    /// assert!(matches!(e, CaptureError::Setting { setting: "closing_travel_m", .. }));
    /// assert_eq!(e.to_string(), "capture.closing_travel_m = -0.005 must be positive");
    /// ```
    pub fn validate(&self) -> Result<(), CaptureError> {
        if let Some(&v) = self
            .initial_misalignment_deg
            .iter()
            .find(|v| !v.is_finite() || v.abs() > MAX_MISALIGNMENT_DEG)
        {
            return Err(CaptureError::Setting {
                setting: "initial_misalignment_deg",
                value: v,
                allowed: Allowed::Misalignment,
            });
        }
        for (setting, value) in [
            ("closing_travel_m", self.closing_travel_m),
            (
                "friction_regularization_rad_per_s",
                self.friction_regularization_rad_per_s,
            ),
            ("settle_time_s", self.settle_time_s),
            ("rtol", self.rtol),
            ("atol", self.atol),
            ("sample_interval_s", self.sample_interval_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CaptureError::Setting {
                    setting,
                    value,
                    allowed: Allowed::Positive,
                });
            }
        }
        if let Some(b) = self.flank_angle_deg {
            if !(b > 0.0 && b < 90.0) {
                return Err(CaptureError::Setting {
                    setting: "flank_angle_deg",
                    value: b,
                    allowed: Allowed::OpenInterval(0.0, 90.0),
                });
            }
        }
        if self.interpolation_grid_points < 2 {
            return Err(CaptureError::Setting {
                setting: "interpolation_grid_points",
                value: self.interpolation_grid_points as f64,
                allowed: Allowed::AtLeast(2.0),
            });
        }
        Ok(())
    }
}

/// The largest initial misalignment a problem file may set, per joint (deg).
pub const MAX_MISALIGNMENT_DEG: f64 = 5.0;

/// The range a capture setting must lie in (see [`CaptureError::Setting`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Allowed {
    /// Finite and > 0.
    Positive,
    /// Finite, within ±[`MAX_MISALIGNMENT_DEG`].
    Misalignment,
    /// Strictly between the two bounds.
    OpenInterval(f64, f64),
    /// At least the bound.
    AtLeast(f64),
}

/// What can go wrong in the capture simulation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CaptureError {
    /// A `[capture]` setting is out of its range (bad input).
    #[error("{}", setting_message(setting, *value, *allowed))]
    Setting {
        /// The setting's key in `[capture]`.
        setting: &'static str,
        /// The offending value (for the misalignment, the offending component).
        value: f64,
        /// The range it must lie in.
        allowed: Allowed,
    },
    /// The setpoint tilts the groove flank past the jaw (bad input).
    #[error("setpoint {setpoint_deg:.3} deg leaves no flank angle (beta' = {flank_deg:.1} deg)")]
    NoFlank {
        /// The joint's setpoint (deg).
        setpoint_deg: f64,
        /// The flank angle β′ (deg).
        flank_deg: f64,
    },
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
}

fn setting_message(setting: &str, value: f64, allowed: Allowed) -> String {
    match allowed {
        Allowed::Positive => format!("capture.{setting} = {value} must be positive"),
        Allowed::Misalignment => format!(
            "capture.{setting} must be three finite angles within ±{MAX_MISALIGNMENT_DEG} deg (got {value})"
        ),
        Allowed::OpenInterval(lo, hi) => {
            format!("capture.{setting} = {value} must lie in ({lo}, {hi})")
        }
        Allowed::AtLeast(lo) => format!("capture.{setting} = {value} must be at least {lo}"),
    }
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
    /// Whether the jaws close; if not, they hold the position they reach at the end of closing.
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

/// One group's capture: its setup and physics.
#[derive(Debug, Clone)]
pub struct Capture {
    setpoint: [f64; 3],
    inertia: Inertias,
    friction: Friction,
    contact: Contact,
    /// Flank angle and arm per contact joint (ψ, θ): (β_e, ρ).
    flank: [(f64, f64); 2],
    gap: f64,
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

/// A finished capture.
#[derive(Debug, Clone)]
pub struct CaptureResult {
    /// Commanded (ψ₁, θ₁, φ₁) (rad).
    pub setpoint: [f64; 3],
    /// Final kinematic errors (Δψ, Δθ, Δφ) = final − commanded (rad).
    pub error: [f64; 3],
    /// When the mechanism came to rest (s), if it did within the settle time.
    pub rest_time: Option<f64>,
    /// The time history.
    pub history: Vec<Sample>,
    /// Integrator figures.
    pub stats: OdeStats,
}

/// The flank angle β_e = β′ − q₁ and the jaw's arm ρ = l·cos β_e of Eq. 6 for a joint with setpoint q₁.
fn flank_geometry(c: &Contact, beta_p: f64, q1: f64) -> Result<(f64, f64), CaptureError> {
    let be = beta_p - q1;
    if be <= 0.0 {
        return Err(CaptureError::NoFlank {
            setpoint_deg: q1.to_degrees(),
            flank_deg: beta_p.to_degrees(),
        });
    }
    let l = c.jaw_arm_m * q1.sin() / be.tan() + c.jaw_arm_m * q1.cos();
    Ok((be, l * be.cos()))
}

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
        let flank = [
            flank_geometry(&c, beta_p, psi1)?,
            flank_geometry(&c, beta_p, theta1)?,
        ];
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
            t_close: s.closing_travel_m / c.jaw_speed_m_per_s,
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

    /// When the jaws stop (s).
    pub fn closing_time(&self) -> f64 {
        self.t_close
    }

    /// Jaw travel past first contact and its rate at time t.
    fn travel(&self, t: f64) -> (f64, f64) {
        let v = self.contact.jaw_speed_m_per_s;
        if !self.physics.jaws_move {
            return (v * self.t_close, 0.0);
        }
        if t < self.t_close {
            (v * t, v)
        } else {
            (v * self.t_close, 0.0)
        }
    }

    /// Penetrations and their rates of the four flanks (ψ+, ψ−, θ+, θ−).
    fn flanks(&self, t: f64, y: &[f64; 6]) -> [(f64, f64); 4] {
        let (s, sd) = self.travel(t);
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
        if !self.physics.contact {
            return [0.0; 4];
        }
        let c = &self.contact;
        self.flanks(t, y)
            .map(|(d, dd)| contact_force(c.stiffness, c.damping, c.exponent, d, dd))
    }

    /// Generalised torques of the contact (N·m).
    fn contact_torque(&self, t: f64, y: &[f64; 6]) -> [f64; 3] {
        let f = self.forces(t, y);
        let mut tau = [0.0; 3];
        for j in 0..2 {
            let (be, rho) = self.flank[j];
            tau[j] = -3.0 * rho * be.cos() * (f[2 * j] - f[2 * j + 1]);
        }
        tau
    }

    /// The right-hand side of the state equation.
    pub fn rhs(&self, t: f64, y: &[f64; 6]) -> [f64; 6] {
        let q = [y[0], y[1], y[2]];
        let qd = [y[3], y[4], y[5]];
        let mut tau = self.contact_torque(t, y);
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

    /// Whether every joint sticks: its other torques are below M_ξ and it moves no faster
    /// than the regularised friction's creep, 3·ω_ε (tanh(3) = 0.995).
    fn sticks(&self, t: f64, y: &[f64; 6]) -> bool {
        let m = friction_torque(&self.friction, y[1]);
        let tau = self.contact_torque(t, y);
        (0..3).all(|j| y[3 + j].abs() < 3.0 * self.eps && tau[j].abs() < m)
    }

    /// Runs the capture from first contact until the jaws have stopped and the mechanism is at rest.
    ///
    /// ```
    /// use dockcal::dynamics::Capture;
    /// let p = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
    /// let r = Capture::new(&p.rig, 0.1, 0.1, &p.capture).unwrap().run().unwrap();
    /// assert!(r.rest_time.is_some());
    /// ```
    pub fn run(&self) -> Result<CaptureResult, CaptureError> {
        self.run_from(
            self.initial_state(),
            self.t_close + self.settings.settle_time_s,
            true,
        )
    }

    /// Integrates from `y0` at t = 0 to `t_end`; with `stop_at_rest`, ends when the mechanism sticks after the jaws stop.
    pub fn run_from(
        &self,
        y0: [f64; 6],
        t_end: f64,
        stop_at_rest: bool,
    ) -> Result<CaptureResult, CaptureError> {
        let o = OdeSettings {
            rtol: self.settings.rtol,
            atol: self.settings.atol,
            h0: 1e-4,
            h_max: 0.02,
            ..Default::default()
        };
        let mut history = vec![Sample {
            t: 0.0,
            q: [y0[0], y0[1], y0[2]],
            qd: [y0[3], y0[4], y0[5]],
            forces: self.forces(0.0, &y0),
        }];
        let mut next_sample = self.settings.sample_interval_s;
        let mut rest_time = None;
        let t_close = self.t_close;
        let (t, y, _, stats) = integrate(
            |t, y| self.rhs(t, y),
            y0,
            0.0,
            t_end,
            &o,
            |t, y| {
                let mut g: Vec<f64> = self.flanks(t, y).iter().map(|f| f.0).collect();
                g.push(t - t_close);
                g
            },
            |t, y, _| {
                if t >= next_sample {
                    history.push(Sample {
                        t,
                        q: [y[0], y[1], y[2]],
                        qd: [y[3], y[4], y[5]],
                        forces: self.forces(t, y),
                    });
                    next_sample = t + self.settings.sample_interval_s;
                }
                if stop_at_rest && t > t_close && self.sticks(t, y) {
                    rest_time = Some(t);
                    return false;
                }
                true
            },
        )
        .map_err(|source| CaptureError::Integration {
            psi_deg: self.setpoint[0].to_degrees(),
            theta_deg: self.setpoint[1].to_degrees(),
            source,
        })?;
        if history.last().is_some_and(|s| s.t < t) {
            history.push(Sample {
                t,
                q: [y[0], y[1], y[2]],
                qd: [y[3], y[4], y[5]],
                forces: self.forces(t, &y),
            });
        }
        Ok(CaptureResult {
            setpoint: self.setpoint,
            error: std::array::from_fn(|j| y[j] - self.setpoint[j]),
            rest_time,
            history,
            stats,
        })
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
///
/// ```
/// let p = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let e = dockcal::dynamics::joint_errors(&p.rig, &p.capture, &[dockcal::JointAngles::from_deg(4.0, 6.0, 0.0)]).unwrap();
/// assert!(e[0][1] > 0.0);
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

/// The capture's kinematic errors at each (ψ₁, θ₁), each simulated, in parallel.
fn direct_errors(
    rig: &Rig,
    s: &CaptureSettings,
    pts: &[(f64, f64)],
) -> Result<Vec<[f64; 3]>, CaptureError> {
    use rayon::prelude::*;
    pts.par_iter()
        .map(|&(p, t)| Capture::new(rig, p, t, s)?.run().map(|r| r.error))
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

/// One variation of an assumption for [`sensitivity`], and its effect.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensitivity {
    /// What changed, e.g. "closing travel x 2".
    pub assumption: &'static str,
    /// The varied settings.
    pub settings: CaptureSettings,
    /// The largest change of any group's kinematic error per joint (rad).
    pub largest_change: [f64; 3],
}

/// The variations of the model's assumptions that [`sensitivity`] measures:
/// the friction regularisation / 3, the closing travel × 2, the initial
/// misalignment × 2, a flank angle β′ of 45°, the integrator tolerance / 100.
pub fn assumption_variants(s: &CaptureSettings) -> Vec<(&'static str, CaptureSettings)> {
    vec![
        (
            "friction regularisation / 3",
            CaptureSettings {
                friction_regularization_rad_per_s: s.friction_regularization_rad_per_s / 3.0,
                ..s.clone()
            },
        ),
        (
            "closing travel x 2",
            CaptureSettings {
                closing_travel_m: 2.0 * s.closing_travel_m,
                ..s.clone()
            },
        ),
        (
            "initial misalignment x 2",
            CaptureSettings {
                initial_misalignment_deg: s.initial_misalignment_deg.map(|v| 2.0 * v),
                ..s.clone()
            },
        ),
        (
            "flank angle beta' 45 deg",
            CaptureSettings {
                flank_angle_deg: Some(45.0),
                ..s.clone()
            },
        ),
        (
            "integrator tolerance / 100",
            CaptureSettings {
                rtol: s.rtol / 100.0,
                ..s.clone()
            },
        ),
    ]
}

/// How much the groups' kinematic errors depend on each assumption: reruns the
/// groups with each of [`assumption_variants`] and compares with `base`, the
/// captures of the groups with the settings `s`.
pub fn sensitivity(
    rig: &Rig,
    s: &CaptureSettings,
    base: &[CaptureResult],
) -> Result<Vec<Sensitivity>, CaptureError> {
    assumption_variants(s)
        .into_iter()
        .map(|(assumption, settings)| {
            let r = run_groups(rig, &settings, &|| {})?;
            let largest_change = std::array::from_fn(|j| {
                r.iter()
                    .zip(base)
                    .map(|(x, y)| (x.error[j] - y.error[j]).abs())
                    .fold(0.0, f64::max)
            });
            Ok(Sensitivity {
                assumption,
                settings,
                largest_change,
            })
        })
        .collect()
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
