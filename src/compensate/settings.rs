//! The settings of a compensation and their validation.

use super::joint_scale;
use super::table::CompensationTable;
use super::{CompensateError, VerifySettings};
use crate::grid::Grid2;
use crate::rig::{Interval, JointBox};
use crate::settings::{check_because, Allowed, SettingError, Validate};
use crate::terms::Reference;
use serde::{Deserialize, Serialize};

/// The section of a problem file the settings are read from ([`SettingError::section`]).
const SECTION: &str = "compensation";

crate::named_enum! {
    /// What the compensation minimises.
    #[derive(Default)]
    pub enum Objective ("objective") {
        /// The weighted worst per-axis error (an LP).
        #[default]
        Axis = "axis",
        /// The worst rotation angle between actual and desired attitude (an SOCP).
        Angle = "angle",
    }
}

/// The largest programs and verifications dockcal sets up, with the reasons.
///
/// A compensation's linear program has three rows per evaluation point and axis and
/// Clarabel's factorisation grows faster than linearly with it: 161 × 161 points
/// take about 10 s and 1 GB. A verification evaluates the exact model at every
/// point for each parameter sample.
pub mod limits {
    /// Nodes of a table per axis at most (101: a 0.1° spacing over a 10° envelope).
    pub const MAX_NODES_PER_AXIS: usize = 101;
    /// Evaluation points of a program at most (161 × 161).
    pub const MAX_EVALUATION_POINTS: usize = 161 * 161;
    /// Verification points at most (401 × 401).
    pub const MAX_VERIFICATION_POINTS: usize = 401 * 401;
    /// Verification points × parameter samples at most: draws of the linearised errors,
    /// of which the tile bounds evaluate a few points each (401 × 401 points × 11,999
    /// draws is 1.9e9).
    pub const MAX_VERIFICATION_WORK: usize = 4_000_000_000;
}

/// Settings of a compensation, with sane defaults. Problem files set them in `[compensation]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompensationSettings {
    /// Node spacing over the envelope (deg); rounded so the nodes span it exactly.
    pub grid_spacing_deg: f64,
    /// Evaluation points per node interval (≥ 2), edges included.
    pub evaluation_density: usize,
    /// Verification points per node interval (≥ 4).
    pub verification_density: usize,
    /// Largest |offset| on any joint (deg).
    pub offset_limit_deg: f64,
    /// Largest difference of an offset between neighbouring nodes (deg).
    pub smoothness_limit_deg: f64,
    /// Weights of the yaw, roll and pitch errors (axis objective).
    #[serde(deserialize_with = "crate::settings::exact_list")]
    pub axis_weights: [f64; 3],
    /// What to minimise.
    pub objective: Objective,
    /// Initial trust region on the offsets' change per step (deg).
    pub trust_region_deg: f64,
    /// Sequential convex programming iterations at most.
    pub max_iterations: usize,
    /// Stop when the worst case changes by less than this (arcsec).
    pub tolerance_arcsec: f64,
    /// Clarabel's iteration limit per solve.
    pub clarabel_max_iter: u32,
    /// Parameter samples for the 95 % confidence bound in verification.
    pub confidence_samples: usize,
    /// Allow an axis to get worse at a point for a lower worst case (the pure minimax).
    /// By default, per point and axis, the compensated |error| stays within
    /// [`NO_WORSE_ARCSEC`](super::NO_WORSE_ARCSEC) of the uncompensated one.
    pub allow_worse: bool,
    /// Unless worse is allowed: the rounds that add the points between the evaluation
    /// points where the table makes an axis worse (found by search) and solve again; a
    /// table still worse after them is refused. 0: search and report only (the table is
    /// kept to the promise at its evaluation points alone, and never refused).
    pub repair_rounds: usize,
    /// The calibrated joints' scale errors k = [k_ψ, k_θ, k_φ] (plain ratios) the
    /// rig model applies: the actual joint is c + Δ + k·c for a command c
    /// (`docs/MODEL.md` §11.5). Not read from problem files (a calibration's
    /// value, not a setting): the caller sets it from the calibration; zero
    /// is the paper's rig.
    #[serde(skip)]
    pub joint_scale: [f64; 3],
    /// φ node spacing of a 3-D table (deg), rounded so the nodes span the envelope's φ
    /// exactly: 5° gives 3 φ nodes over the paper's 0–10°. Used only where the table is 3-D.
    pub phi_spacing_deg: f64,
    /// The instrument's mounting [mount_x, mount_y] (rad) when it is a rig error
    /// (`reference = "instrument"`): the rig model is then `M · (the rig's chain)`
    /// with M = Rx(mount_x)·Ry(mount_y), yaw and roll depend on φ, and the table is
    /// 3-D. Zero (the default) gives the (ψ, θ) table and its φ table. Not read from
    /// problem files: [`CompensationSettings::for_calibration`] sets it.
    #[serde(skip)]
    pub mount: [f64; 2],
}

impl Default for CompensationSettings {
    fn default() -> Self {
        Self {
            grid_spacing_deg: 0.5,
            evaluation_density: 2,
            verification_density: 4,
            offset_limit_deg: 0.5,
            smoothness_limit_deg: 0.05,
            axis_weights: [1.0; 3],
            objective: Objective::Axis,
            trust_region_deg: 0.05,
            max_iterations: 20,
            tolerance_arcsec: 1e-3,
            clarabel_max_iter: 200,
            confidence_samples: 11_999,
            allow_worse: false,
            repair_rounds: 3,
            joint_scale: [0.0; 3],
            phi_spacing_deg: 5.0,
            mount: [0.0; 2],
        }
    }
}

impl Validate for CompensationSettings {
    /// Checks every setting; the error names the setting, its value and the allowed range.
    ///
    /// ```
    /// use dockcal::compensate::CompensationSettings;
    /// use dockcal::settings::{Allowed, Validate};
    /// let s = CompensationSettings { evaluation_density: 1, ..Default::default() };
    /// let e = s.validate().unwrap_err();
    /// assert_eq!((e.key.as_str(), e.allowed), ("evaluation_density", Allowed::Closed(2.0, 16.0)));
    /// assert_eq!(
    ///     e.to_string(),
    ///     "compensation.evaluation_density = 1 must be within [2, 16] (denser points add rows, not accuracy)"
    /// );
    /// ```
    fn validate(&self) -> Result<(), SettingError> {
        use Allowed::Closed;
        let c = |key, value: f64, allowed, why| check_because(SECTION, key, value, allowed, why);
        let angle = "an angle on the rig's scale";
        c(
            "grid_spacing_deg",
            self.grid_spacing_deg,
            Closed(0.01, 90.0),
            "finer than 0.01 deg is below any controller's resolution",
        )?;
        c(
            "offset_limit_deg",
            self.offset_limit_deg,
            Closed(1e-6, 5.0),
            angle,
        )?;
        c(
            "smoothness_limit_deg",
            self.smoothness_limit_deg,
            Closed(1e-6, 5.0),
            angle,
        )?;
        c(
            "trust_region_deg",
            self.trust_region_deg,
            Closed(1e-6, 5.0),
            angle,
        )?;
        c(
            "phi_spacing_deg",
            self.phi_spacing_deg,
            Closed(0.1, 360.0),
            "finer than 0.1 deg multiplies the program without changing the table",
        )?;
        c(
            "tolerance_arcsec",
            self.tolerance_arcsec,
            Closed(1e-6, 1.0),
            "below 1e-6 arcsec is under the solver's accuracy",
        )?;
        self.validate_counts()
    }
}

impl CompensationSettings {
    /// The checks of the counts and weights.
    fn validate_counts(&self) -> Result<(), SettingError> {
        use crate::settings::Length::Exactly;
        use Allowed::{Closed, List};
        let c = |key, value: usize, lo, hi, why| {
            check_because(SECTION, key, value, Closed(lo, hi), why)
        };
        c(
            "evaluation_density",
            self.evaluation_density,
            2.0,
            16.0,
            "denser points add rows, not accuracy",
        )?;
        c(
            "verification_density",
            self.verification_density,
            4.0,
            64.0,
            "the verification grid must stay bounded",
        )?;
        check_because(
            SECTION,
            "axis_weights",
            self.axis_weights,
            List(Exactly(3), &Closed(1e-3, 1e3)),
            "weights beyond 1e-3..1e3 make the solver's tolerances meaningless",
        )?;
        c(
            "max_iterations",
            self.max_iterations,
            1.0,
            1000.0,
            "each iteration is a solve",
        )?;
        c(
            "repair_rounds",
            self.repair_rounds,
            0.0,
            10.0,
            "each round solves the stages again",
        )?;
        c(
            "clarabel_max_iter",
            self.clarabel_max_iter as usize,
            25.0,
            10_000.0,
            "Clarabel takes 10-40 iterations on these programs; fewer cannot finish",
        )?;
        c(
            "confidence_samples",
            self.confidence_samples,
            20.0,
            100_000.0,
            "the verification's work must stay bounded",
        )
    }

    /// The nodes per axis over an envelope, or an error naming the limit it breaks.
    ///
    /// ```
    /// use dockcal::compensate::{CompensateError, CompensationSettings};
    /// use dockcal::rig::{Interval, JointBox};
    /// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
    /// let env = JointBox { psi: iv, theta: iv, phi: iv };
    /// let s = CompensationSettings::default();
    /// assert_eq!(s.node_counts(&env).unwrap(), [21, 21]);
    /// let fine = CompensationSettings { grid_spacing_deg: 0.05, ..Default::default() };
    /// assert!(matches!(fine.node_counts(&env), Err(CompensateError::TooLarge { .. })));
    /// ```
    pub fn node_counts(&self, envelope: &JointBox) -> Result<[usize; 2], CompensateError> {
        let n = |iv: &Interval| {
            let cells = ((iv.hi - iv.lo).to_degrees() / self.grid_spacing_deg).ceil();
            // Counted in f64 first: no cast wraps, whatever the spacing.
            if cells.is_finite() && cells < limits::MAX_NODES_PER_AXIS as f64 {
                Ok((cells as usize).max(1) + 1)
            } else {
                Err(CompensateError::TooLarge {
                    what: "table nodes per axis".into(),
                    count: if cells.is_finite() {
                        cells + 1.0
                    } else {
                        f64::INFINITY
                    },
                    limit: limits::MAX_NODES_PER_AXIS,
                    hint: "raise grid_spacing_deg (--grid-spacing-deg)".into(),
                })
            }
        };
        Ok([n(&envelope.psi)?, n(&envelope.theta)?])
    }

    /// Checks that a compensation over `envelope` stays within [`limits`], before any work.
    pub fn check_size(&self, envelope: &JointBox) -> Result<(), CompensateError> {
        let [nx, ny] = self.node_counts(envelope)?;
        let pts = |n: usize, d: usize| ((n - 1) * d + 1) as f64;
        let nf = if self.is_3d() {
            pts(self.phi_nodes(envelope).len(), self.evaluation_density)
        } else {
            1.0
        };
        let m = pts(nx, self.evaluation_density) * pts(ny, self.evaluation_density) * nf;
        if m > limits::MAX_EVALUATION_POINTS as f64 {
            return Err(CompensateError::TooLarge {
                what: format!(
                    "evaluation points ({nx} x {ny} nodes, density {})",
                    self.evaluation_density
                ),
                count: m,
                limit: limits::MAX_EVALUATION_POINTS,
                hint: "raise grid_spacing_deg or lower evaluation_density".into(),
            });
        }
        check_verification_size([nx, ny], self.verification_density, self.confidence_samples)
    }

    /// The node grid over an envelope ([`CompensationSettings::node_counts`]; at most
    /// [`limits::MAX_NODES_PER_AXIS`] per axis, whatever the spacing).
    pub fn node_grid(&self, envelope: &JointBox) -> Grid2 {
        let [nx, ny] = self
            .node_counts(envelope)
            .unwrap_or([limits::MAX_NODES_PER_AXIS; 2]);
        Grid2::new(envelope.psi.linspace(nx), envelope.theta.linspace(ny))
            .expect("a validated envelope spans a non-empty interval")
    }

    /// Whether these settings make a 3-D table: the instrument's mounting is a rig error
    /// with a nonzero value ([`CompensationSettings::mount`]).
    pub fn is_3d(&self) -> bool {
        self.mount != [0.0; 2]
    }

    /// The φ nodes of a 3-D table over an envelope (rad): `phi_spacing_deg` rounded so
    /// they span it exactly, at least 2 and at most [`limits::MAX_NODES_PER_AXIS`].
    ///
    /// ```
    /// use dockcal::compensate::CompensationSettings;
    /// use dockcal::rig::{Interval, JointBox};
    /// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
    /// let env = JointBox { psi: iv, theta: iv, phi: iv };
    /// assert_eq!(CompensationSettings::default().phi_nodes(&env).len(), 3);
    /// ```
    pub fn phi_nodes(&self, envelope: &JointBox) -> Vec<f64> {
        let iv = envelope.phi;
        let cells = ((iv.hi - iv.lo).to_degrees() / self.phi_spacing_deg).ceil();
        let n = if cells.is_finite() {
            (cells as usize).clamp(1, limits::MAX_NODES_PER_AXIS - 1) + 1
        } else {
            2
        };
        let f = iv.linspace(n);
        if f.windows(2).all(|w| w[1] > w[0]) {
            f
        } else {
            vec![iv.lo, iv.lo + 1e-9]
        }
    }

    /// These settings for a calibration's parameters under `reference`: the terms
    /// beyond the paper's five that are rig errors there and that the table corrects,
    /// the joints' scale errors ([`CompensationSettings::joint_scale`]) and, under
    /// `reference = "instrument"`, the instrument's mounting ([`CompensationSettings::mount`],
    /// which makes the table 3-D). The target's mounting is never a rig error.
    ///
    /// ```
    /// use dockcal::compensate::CompensationSettings;
    /// use dockcal::rig::{ParamEstimate, Parameters, TermEstimate};
    /// use dockcal::terms::{Reference, Term};
    /// let mut p = Parameters::from_fn(|_| ParamEstimate { value_arcsec: 1.0, std_arcsec: None, fixed: false });
    /// p.set_extra(Term::MountX, Some(TermEstimate { value: 20.0, std: None, fixed: false }));
    /// let s = CompensationSettings::default();
    /// assert!(!s.clone().for_calibration(&p, Reference::Rig).is_3d());
    /// let s = s.for_calibration(&p, Reference::Instrument);
    /// assert!(s.is_3d() && (s.mount[0] - 20f64.to_radians() / 3600.0).abs() < 1e-15);
    /// ```
    pub fn for_calibration(mut self, p: &crate::rig::Parameters, reference: Reference) -> Self {
        self.joint_scale = joint_scale(p);
        self.mount = p.rig_mount(reference);
        self
    }

    /// The shape of the table these settings make over an envelope: a zero table on
    /// its nodes ((ψ, θ), or (ψ, θ, φ) when [`CompensationSettings::is_3d`]).
    ///
    /// ```
    /// use dockcal::compensate::CompensationSettings;
    /// use dockcal::rig::{Interval, JointBox};
    /// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
    /// let env = JointBox { psi: iv, theta: iv, phi: iv };
    /// let s = CompensationSettings { grid_spacing_deg: 5.0, mount: [1e-4, 0.0], ..Default::default() };
    /// let t = s.table_shape(&env);
    /// assert!(t.is_3d() && t.offsets().len() == 3 * 3 * 3);
    /// let t = CompensationSettings { mount: [0.0; 2], ..s }.table_shape(&env);
    /// assert!(!t.is_3d() && t.offsets().len() == 9);
    /// ```
    pub fn table_shape(&self, envelope: &JointBox) -> CompensationTable {
        let g = self.node_grid(envelope);
        if !self.is_3d() {
            return CompensationTable::zero(g);
        }
        let f = self.phi_nodes(envelope);
        let n = g.len() * f.len();
        CompensationTable::new_3d(g, f, vec![[0.0; 3]; n])
            .expect("valid nodes and finite zeros make a table")
    }
}

/// Checks that verifying a table of `nodes` per axis at `density` with `samples` parameter
/// samples stays within [`limits`].
///
/// ```
/// use dockcal::compensate::{check_verification_size, CompensateError};
/// assert!(check_verification_size([21, 21], 4, 200).is_ok());
/// // A 401 x 401 table verified 4 times denser: 1601 x 1601 points.
/// assert!(matches!(check_verification_size([401, 401], 4, 200), Err(CompensateError::TooLarge { .. })));
/// ```
pub fn check_verification_size(
    nodes: [usize; 2],
    density: usize,
    samples: usize,
) -> Result<(), CompensateError> {
    let pts = |n: usize| (n.saturating_sub(1) as f64) * density as f64 + 1.0;
    let v = pts(nodes[0]) * pts(nodes[1]);
    let what = format!(
        "verification points ({} x {} nodes, density {density})",
        nodes[0], nodes[1]
    );
    if v > limits::MAX_VERIFICATION_POINTS as f64 {
        return Err(CompensateError::TooLarge {
            what,
            count: v,
            limit: limits::MAX_VERIFICATION_POINTS,
            hint: "use a coarser table or lower verification_density".into(),
        });
    }
    if v * samples as f64 > limits::MAX_VERIFICATION_WORK as f64 {
        return Err(CompensateError::TooLarge {
            what: format!("{what} x {samples} confidence samples"),
            count: v * samples as f64,
            limit: limits::MAX_VERIFICATION_WORK,
            hint: "lower confidence_samples or verification_density".into(),
        });
    }
    Ok(())
}

impl CompensationSettings {
    /// The verification settings these settings imply (seed 1).
    pub fn verify_settings(&self) -> VerifySettings {
        VerifySettings {
            density: self.verification_density,
            confidence_samples: self.confidence_samples,
            seed: 1,
            joint_scale: self.joint_scale,
            mount: self.mount,
        }
    }
}
