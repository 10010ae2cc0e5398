//! Synthetic rig logs of known truth, for tests, benchmarks and the sample data.

use crate::model::{JointAngles, ModelKind, RigParams};
use crate::rig::JointBox;
use crate::rig::Measurement;
use crate::settings::{check, check_because, Allowed, Length, SettingError, Value};
use crate::terms::{Term, TermUnit, TermValues};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Which commanded poses a synthetic log visits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PoseSet {
    /// An `n × n` grid over the envelope's ψ and θ, at the envelope's lowest φ.
    Grid {
        /// Points per axis.
        n: usize,
    },
    /// The given (ψ, θ) groups (rad) at φ = 0, such as the paper's 24 of Table 1.
    Groups {
        /// (ψ, θ) pairs (rad).
        points: Vec<(f64, f64)>,
    },
    /// `n` poses drawn uniformly over the envelope, φ included.
    Random {
        /// Number of poses.
        n: usize,
    },
    /// The given commanded poses (ψ, θ, φ) (rad), in order, such as a plan's (`dockcal plan`).
    Listed {
        /// (ψ, θ, φ) per row (rad).
        poses: Vec<[f64; 3]>,
    },
}

/// A synthetic log's recipe.
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationSpec {
    /// The poses.
    pub poses: PoseSet,
    /// Measurements per pose.
    pub repeats: usize,
    /// Noise σ per axis (γ, α, β) (rad).
    pub noise: [f64; 3],
    /// Fraction of rows that are outliers.
    pub outlier_fraction: f64,
    /// σ of an outlier's extra error, per axis (rad).
    pub outlier_sigma: f64,
    /// The rig's true parameters.
    pub truth: RigParams,
    /// The model that makes the attitudes.
    pub model: ModelKind,
    /// Random seed.
    pub seed: u64,
    /// Whether rows carry the noise σ as sigma columns.
    pub with_sigmas: bool,
    /// The true values of the terms beyond the paper's five (rad, or plain
    /// ratios for scale terms), in the order of [`Term::extra`]; zero: the
    /// paper's chain.
    pub extra_terms: [f64; 7],
    /// A grid's poses are repeated at this many φ evenly spaced over the
    /// envelope's φ range (1: at its lowest φ only).
    pub phi_levels: usize,
}

impl SimulationSpec {
    /// Every term's true value: the paper's five and [`SimulationSpec::extra_terms`].
    ///
    /// ```
    /// use dockcal::simulate::SimulationSpec;
    /// use dockcal::terms::Term;
    /// let mut spec = SimulationSpec::default();
    /// spec.extra_terms[Term::ScaleTheta.index() - 5] = 2e-4;
    /// assert_eq!(spec.term_values().get(Term::ScaleTheta), 2e-4);
    /// assert_eq!(spec.term_values().rig_params(), spec.truth);
    /// ```
    pub fn term_values(&self) -> TermValues {
        let mut v = TermValues::from_rig(&self.truth);
        for (t, x) in Term::extra().iter().zip(self.extra_terms) {
            v.set(*t, x);
        }
        v
    }
}

impl Default for SimulationSpec {
    fn default() -> Self {
        Self {
            poses: PoseSet::Grid { n: 11 },
            repeats: 1,
            noise: [crate::model::arcsec_to_rad(1.0); 3],
            outlier_fraction: 0.0,
            outlier_sigma: crate::model::arcsec_to_rad(60.0),
            truth: RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0),
            model: ModelKind::Exact,
            seed: 1,
            with_sigmas: false,
            extra_terms: [0.0; 7],
            phi_levels: 1,
        }
    }
}

/// What can go wrong making a synthetic log.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// A count, the noise or a truth value out of its range.
    #[error(transparent)]
    Setting(#[from] SettingError),
    /// `repeats` is 0.
    #[error("repeats must be at least 1")]
    NoRepeats,
    /// A grid of fewer than 2 points per axis.
    #[error("a grid needs at least 2 points per axis")]
    GridTooSmall,
    /// No random poses asked for.
    #[error("random poses: n must be at least 1")]
    NoRandomPoses,
    /// An empty list of groups or poses.
    #[error("no groups or poses given")]
    NoGroups,
    /// Terms beyond the paper's five asked of the closed form.
    #[error("the closed form (--model closed) has the paper's five terms only; simulate mount, target and scale terms with --model exact")]
    ClosedFormTerms,
    /// No φ levels.
    #[error("phi levels must be at least 1")]
    NoPhiLevels,
    /// The joint-error model returned the wrong number of errors.
    #[error("{errors} joint errors for {poses} poses")]
    JointErrorCount {
        /// Errors returned.
        errors: usize,
        /// Poses given.
        poses: usize,
    },
    /// The joint-error model failed (for instance the capture dynamics).
    #[error(transparent)]
    JointErrors(Box<dyn std::error::Error + Send + Sync>),
}

impl SimulationSpec {
    /// Checks the recipe.
    ///
    /// ```
    /// use dockcal::simulate::{SimulateError, SimulationSpec};
    /// let spec = SimulationSpec { outlier_fraction: 1.5, ..Default::default() };
    /// let e = spec.validate().unwrap_err();
    /// assert_eq!(e.to_string(), "simulate.outlier_fraction = 1.5 must be within [0, 1]");
    /// let spec = SimulationSpec { repeats: usize::MAX, ..Default::default() };
    /// assert!(matches!(spec.validate(), Err(SimulateError::Setting(e)) if e.key == "repeats"));
    /// ```
    pub fn validate(&self) -> Result<(), SimulateError> {
        if self.repeats == 0 {
            return Err(SimulateError::NoRepeats);
        }
        if self.phi_levels == 0 {
            return Err(SimulateError::NoPhiLevels);
        }
        let poses = match &self.poses {
            PoseSet::Grid { n } if *n < 2 => return Err(SimulateError::GridTooSmall),
            PoseSet::Random { n } if *n == 0 => return Err(SimulateError::NoRandomPoses),
            PoseSet::Groups { points } if points.is_empty() => return Err(SimulateError::NoGroups),
            PoseSet::Listed { poses } if poses.is_empty() => return Err(SimulateError::NoGroups),
            PoseSet::Grid { n } => {
                check_because(
                    SECTION,
                    "grid_points",
                    *n,
                    Allowed::Closed(2.0, MAX_GRID_POINTS),
                    "the grid is N x N poses",
                )?;
                check_because(
                    SECTION,
                    "phi_levels",
                    self.phi_levels,
                    Allowed::Closed(1.0, MAX_GRID_POINTS),
                    "the grid is repeated at each",
                )?;
                (*n as u128).pow(2) * self.phi_levels as u128
            }
            PoseSet::Random { n } => {
                check_because(
                    SECTION,
                    "random_poses",
                    *n,
                    Allowed::Closed(1.0, MAX_ROWS),
                    ROWS_WHY,
                )?;
                *n as u128
            }
            PoseSet::Groups { points } => points.len() as u128,
            PoseSet::Listed { poses } => poses.len() as u128,
        };
        check_because(
            SECTION,
            "repeats",
            self.repeats,
            Allowed::Closed(1.0, MAX_REPEATS),
            "rows measured at each pose",
        )?;
        let rows = poses.saturating_mul(self.repeats as u128);
        let rows = Value::Integer(i128::try_from(rows).unwrap_or(i128::MAX));
        check_because(
            SECTION,
            "rows (poses x phi levels x repeats)",
            rows,
            Allowed::Closed(1.0, MAX_ROWS),
            ROWS_WHY,
        )?;
        self.validate_noise()?;
        self.validate_truth()?;
        if self.model == ModelKind::Closed && self.extra_terms.iter().any(|v| *v != 0.0) {
            return Err(SimulateError::ClosedFormTerms);
        }
        Ok(())
    }

    /// The noise and the outliers: what `calibrate` reads back.
    fn validate_noise(&self) -> Result<(), SimulateError> {
        let noise = self.noise.map(crate::model::rad_to_arcsec);
        let each = &Allowed::Closed(0.0, MAX_NOISE_ARCSEC);
        check_because(
            SECTION,
            "noise_arcsec",
            noise,
            Allowed::List(Length::Exactly(3), each),
            NOISE_WHY,
        )?;
        for x in noise {
            if x != 0.0 || self.with_sigmas {
                let lowest = Allowed::Closed(MIN_NOISE_ARCSEC, MAX_NOISE_ARCSEC);
                check_because(SECTION, "noise_arcsec", x, lowest, "0 for a noise-free log (not with sigma columns), else at least 1e-6: below, the weights 1/sigma^2 overflow the fit")?;
            }
        }
        check(
            SECTION,
            "outlier_fraction",
            self.outlier_fraction,
            Allowed::Closed(0.0, 1.0),
        )?;
        let o = crate::model::rad_to_arcsec(self.outlier_sigma);
        check_because(
            SECTION,
            "outlier_arcsec",
            o,
            Allowed::Closed(0.0, MAX_OUTLIER_ARCSEC),
            "10 deg: a larger outlier leaves the roll's +-90 deg, which calibrate refuses",
        )?;
        Ok(())
    }

    /// Every true term within the bound a calibration file holds it to ([`Term::max_abs`]).
    fn validate_truth(&self) -> Result<(), SimulateError> {
        let values = self.term_values();
        for &t in Term::ALL {
            let (max, why) = t.max_abs();
            check_because(
                "truth",
                t.name(),
                t.to_unit(values.get(t)),
                Allowed::Closed(-max, max),
                why,
            )?;
        }
        Ok(())
    }
}

/// The section of a refused setting of a simulation.
const SECTION: &str = "simulate";
/// Rows a simulated log may hold at most.
const MAX_ROWS: f64 = 2e7;
/// Why: what a log of so many rows costs downstream.
const ROWS_WHY: &str =
    "20 million rows are about 2 GB of log text and 2.2 GB for calibrate to hold (111 bytes a row)";
/// Points per axis of a grid, and φ levels, at most.
const MAX_GRID_POINTS: f64 = 1e4;
/// Measurements per pose at most.
const MAX_REPEATS: f64 = 1e6;
/// The noise σ (arcsec): 0, or within [`MIN_NOISE_ARCSEC`, `MAX_NOISE_ARCSEC`].
const MAX_NOISE_ARCSEC: f64 = 3600.0;
/// See [`MAX_NOISE_ARCSEC`].
const MIN_NOISE_ARCSEC: f64 = 1e-6;
/// Why the noise is bounded so.
const NOISE_WHY: &str = "yaw, roll, pitch; above 1 deg no instrument calibrates arc-second errors";
/// An outlier's σ at most (arcsec, 10°).
const MAX_OUTLIER_ARCSEC: f64 = 36000.0;

/// A synthetic log: its rows and the lines (1-based, counting only data rows) that are outliers.
#[derive(Debug, Clone)]
pub struct SyntheticLog {
    /// The measurements (their `line` is the row number, from 1).
    pub rows: Vec<Measurement>,
    /// Row numbers that received outlier errors.
    pub outlier_rows: Vec<usize>,
}

/// A true parameter value, as the truth record writes it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrueValue {
    /// The value (arcsec).
    pub value_arcsec: f64,
}

/// The true value of a term beyond the paper's five, in its unit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrueTerm {
    /// The value (arcsec), for angles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_arcsec: Option<f64>,
    /// The value (ppm), for scale terms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_ppm: Option<f64>,
}

/// The truth JSON written beside a synthetic log: its recipe and what it put in.
///
/// ```
/// use dockcal::simulate::{simulate, SimulationSpec, TruthRecord};
/// let env = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap().rig.envelope;
/// let spec = SimulationSpec::default();
/// let log = simulate(&spec, &env).unwrap();
/// let t = TruthRecord::new(&spec, &log, "dockcal simulate".into(), "log.csv".into(), false);
/// assert_eq!(t.parameters[&dockcal::model::Param::Delta1].value_arcsec, 25.0);
/// let back: TruthRecord = serde_json::from_str(&serde_json::to_string(&t).unwrap()).unwrap();
/// assert_eq!(back, t);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthRecord {
    /// The command that made the log.
    pub command: String,
    /// The log written.
    pub log: String,
    /// The model that made the attitudes.
    pub model: ModelKind,
    /// Rows written.
    pub n_rows: usize,
    /// Noise σ per axis (arcsec).
    pub noise_arcsec: crate::model::AxisValues,
    /// Fraction of rows that are outliers.
    pub outlier_fraction: f64,
    /// Row numbers (data rows, from 1) that received outlier errors.
    pub outlier_rows: Vec<usize>,
    /// σ of an outlier's extra error (arcsec).
    pub outlier_sigma_arcsec: f64,
    /// The true parameters, by name.
    pub parameters: std::collections::BTreeMap<crate::model::Param, TrueValue>,
    /// Measurements per pose.
    pub repeats: usize,
    /// Random seed.
    pub seed: u64,
    /// Whether the capture dynamics' joint errors were added.
    #[serde(default)]
    pub capture_dynamics: bool,
    /// The true terms beyond the paper's five, by name (absent when all are zero).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub extra_parameters: std::collections::BTreeMap<Term, TrueTerm>,
}

impl TruthRecord {
    /// The record of a log made from `spec`.
    pub fn new(
        spec: &SimulationSpec,
        log: &SyntheticLog,
        command: String,
        log_path: String,
        capture_dynamics: bool,
    ) -> Self {
        let (n, outliers) = (log.rows.len(), log.outlier_rows.clone());
        Self::of_rows(spec, n, outliers, command, log_path, capture_dynamics)
    }

    /// The record of `n_rows` rows made from `spec`, of which `outlier_rows` (from 1) are outliers.
    ///
    /// ```
    /// use dockcal::simulate::{SimulationSpec, TruthRecord};
    /// let t = TruthRecord::of_rows(&SimulationSpec::default(), 121, vec![], "dockcal simulate".into(), "log.csv".into(), false);
    /// assert_eq!(t.n_rows, 121);
    /// ```
    pub fn of_rows(
        spec: &SimulationSpec,
        n_rows: usize,
        outlier_rows: Vec<usize>,
        command: String,
        log_path: String,
        capture_dynamics: bool,
    ) -> Self {
        use crate::model::{rad_to_arcsec, AxisValues, Param};
        let truth = spec.truth.to_array();
        Self {
            command,
            log: log_path,
            model: spec.model,
            n_rows,
            noise_arcsec: AxisValues::new(spec.noise.map(rad_to_arcsec)),
            outlier_fraction: spec.outlier_fraction,
            outlier_rows,
            outlier_sigma_arcsec: rad_to_arcsec(spec.outlier_sigma),
            parameters: Param::ALL
                .iter()
                .map(|&p| {
                    let value_arcsec = rad_to_arcsec(truth[p.index()]);
                    (p, TrueValue { value_arcsec })
                })
                .collect(),
            repeats: spec.repeats,
            seed: spec.seed,
            capture_dynamics,
            extra_parameters: if spec.extra_terms.iter().all(|v| *v == 0.0) {
                Default::default()
            } else {
                Term::extra()
                    .iter()
                    .zip(spec.extra_terms)
                    .map(|(t, x)| {
                        let v = Some(t.to_unit(x));
                        let tt = match t.unit() {
                            TermUnit::Arcsec => TrueTerm {
                                value_arcsec: v,
                                value_ppm: None,
                            },
                            TermUnit::Ppm => TrueTerm {
                                value_arcsec: None,
                                value_ppm: v,
                            },
                        };
                        (*t, tt)
                    })
                    .collect()
            },
        }
    }
}

/// The commanded poses of a pose set over an envelope.
///
/// ```
/// use dockcal::simulate::{poses, PoseSet};
/// let env = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap().rig.envelope;
/// let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
/// assert_eq!(poses(&PoseSet::Grid { n: 3 }, &env, &mut rng).len(), 9);
/// ```
pub fn poses(set: &PoseSet, envelope: &JointBox, rng: &mut impl Rng) -> Vec<JointAngles> {
    match set {
        PoseSet::Grid { n } => {
            let (ps, ts) = (envelope.psi.linspace(*n), envelope.theta.linspace(*n));
            ps.iter()
                .flat_map(|&p| {
                    ts.iter()
                        .map(move |&t| JointAngles::new(p, t, envelope.phi.lo))
                })
                .collect()
        }
        PoseSet::Groups { points } => points
            .iter()
            .map(|&(p, t)| JointAngles::new(p, t, 0.0))
            .collect(),
        PoseSet::Listed { poses } => poses
            .iter()
            .map(|&[p, t, f]| JointAngles::new(p, t, f))
            .collect(),
        PoseSet::Random { n } => (0..*n)
            .map(|_| {
                // Drawn uniformly, then rounded to 1e-6 deg, an encoder's resolution, so the log stays short.
                let u = |iv: crate::rig::Interval, r: &mut dyn rand::RngCore| {
                    let deg = (iv.lo + (iv.hi - iv.lo) * r.random::<f64>()).to_degrees();
                    ((deg * 1e6).round() / 1e6).to_radians()
                };
                JointAngles::new(
                    u(envelope.psi, rng),
                    u(envelope.theta, rng),
                    u(envelope.phi, rng),
                )
            })
            .collect(),
    }
}

/// Makes a synthetic log; the joint errors are the truth's constant biases.
///
/// ```
/// use dockcal::simulate::{simulate, SimulationSpec};
/// let env = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap().rig.envelope;
/// let log = simulate(&SimulationSpec::default(), &env).unwrap();
/// assert_eq!(log.rows.len(), 121);
/// ```
pub fn simulate(spec: &SimulationSpec, envelope: &JointBox) -> Result<SyntheticLog, SimulateError> {
    simulate_with(spec, envelope, |cmds| {
        Ok::<_, std::convert::Infallible>(vec![[0.0; 3]; cmds.len()])
    })
}

/// Makes a synthetic log whose joints carry, on top of the truth's biases, a
/// setpoint-dependent error: `joint_errors(poses)` returns (dψ, dθ, dφ) (rad)
/// for every commanded pose, such as the capture dynamics give.
///
/// ```
/// use dockcal::simulate::{simulate_with, SimulationSpec};
/// let env = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap().rig.envelope;
/// let spec = SimulationSpec { noise: [0.0; 3], ..Default::default() };
/// let log = simulate_with(&spec, &env, |p| Ok::<_, std::convert::Infallible>(vec![[1e-5, 0.0, 0.0]; p.len()])).unwrap();
/// assert_eq!(log.rows.len(), 121);
/// ```
pub fn simulate_with<E>(
    spec: &SimulationSpec,
    envelope: &JointBox,
    joint_errors: impl FnOnce(&[JointAngles]) -> Result<Vec<[f64; 3]>, E>,
) -> Result<SyntheticLog, SimulateError>
where
    E: std::error::Error + Send + Sync + 'static,
{
    Ok(prepare_with(spec, envelope, joint_errors)?.into_log())
}

/// A synthetic log before its rows are drawn: the poses, their joint errors
/// and the generator's state. Its rows are drawn on demand, the same rows
/// every time, so a 10-million-row log is written without being held.
///
/// ```
/// use dockcal::simulate::{prepare_with, simulate, SimulationSpec};
/// let env = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap().rig.envelope;
/// let spec = SimulationSpec { outlier_fraction: 0.1, ..Default::default() };
/// let plan = prepare_with(&spec, &env, |p| Ok::<_, std::convert::Infallible>(vec![[0.0; 3]; p.len()])).unwrap();
/// let log = simulate(&spec, &env).unwrap();
/// assert_eq!(plan.rows().map(|(m, _)| m).collect::<Vec<_>>(), log.rows);
/// assert_eq!(plan.outlier_rows(), log.outlier_rows);
/// ```
#[derive(Debug, Clone)]
pub struct SyntheticPlan {
    spec: SimulationSpec,
    cmds: Vec<JointAngles>,
    errors: Vec<[f64; 3]>,
    rng: ChaCha8Rng,
}

/// Draws the poses of `spec` and their joint errors (see [`simulate_with`]),
/// leaving the rows to [`SyntheticPlan::rows`].
///
/// ```
/// use dockcal::simulate::{prepare_with, SimulationSpec};
/// let env = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap().rig.envelope;
/// let plan = prepare_with(&SimulationSpec::default(), &env, |p| Ok::<_, std::convert::Infallible>(vec![[0.0; 3]; p.len()])).unwrap();
/// assert_eq!(plan.len(), 121);
/// ```
pub fn prepare_with<E>(
    spec: &SimulationSpec,
    envelope: &JointBox,
    joint_errors: impl FnOnce(&[JointAngles]) -> Result<Vec<[f64; 3]>, E>,
) -> Result<SyntheticPlan, SimulateError>
where
    E: std::error::Error + Send + Sync + 'static,
{
    spec.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut cmds = poses(&spec.poses, envelope, &mut rng);
    if matches!(spec.poses, PoseSet::Grid { .. }) && spec.phi_levels > 1 {
        let phis = envelope.phi.linspace(spec.phi_levels);
        cmds = phis
            .iter()
            .flat_map(|&f| {
                cmds.iter()
                    .map(move |c| JointAngles::new(c.psi, c.theta, f))
            })
            .collect();
    }
    let errors = joint_errors(&cmds).map_err(|e| SimulateError::JointErrors(Box::new(e)))?;
    if errors.len() != cmds.len() {
        return Err(SimulateError::JointErrorCount {
            errors: errors.len(),
            poses: cmds.len(),
        });
    }
    Ok(SyntheticPlan {
        spec: spec.clone(),
        cmds,
        errors,
        rng,
    })
}

impl SyntheticPlan {
    /// The number of rows: poses × repeats.
    pub fn len(&self) -> usize {
        self.cmds.len() * self.spec.repeats
    }

    /// Whether the log has no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether every row carries the stated sigma columns.
    pub fn with_sigmas(&self) -> bool {
        self.spec.with_sigmas && !self.is_empty()
    }

    /// The rows in order, each with whether it received an outlier error.
    pub fn rows(&self) -> SyntheticRows<'_> {
        let terms = self.spec.term_values();
        SyntheticRows {
            plan: self,
            extended: !terms.is_paper(),
            terms,
            rng: self.rng.clone(),
            pose: 0,
            repeat: 0,
            clean: None,
            line: 0,
        }
    }

    /// The row numbers (from 1) that receive outlier errors: one pass of the generator.
    pub fn outlier_rows(&self) -> Vec<usize> {
        self.rows()
            .filter(|(_, outlier)| *outlier)
            .map(|(m, _)| m.line)
            .collect()
    }

    /// All rows, held.
    pub fn into_log(self) -> SyntheticLog {
        let mut rows = Vec::with_capacity(self.len());
        let mut outlier_rows = Vec::new();
        for (m, outlier) in self.rows() {
            if outlier {
                outlier_rows.push(m.line);
            }
            rows.push(m);
        }
        SyntheticLog { rows, outlier_rows }
    }
}

/// The rows of a [`SyntheticPlan`]: each pose's attitude with its joint errors,
/// `repeats` times with noise and, by chance, an outlier.
#[derive(Debug)]
pub struct SyntheticRows<'a> {
    plan: &'a SyntheticPlan,
    terms: TermValues,
    extended: bool,
    rng: ChaCha8Rng,
    pose: usize,
    repeat: usize,
    clean: Option<crate::model::Attitude>,
    line: usize,
}

impl Iterator for SyntheticRows<'_> {
    type Item = (Measurement, bool);

    fn next(&mut self) -> Option<(Measurement, bool)> {
        let spec = &self.plan.spec;
        if self.repeat == spec.repeats {
            self.pose += 1;
            self.repeat = 0;
            self.clean = None;
        }
        let cmd = *self.plan.cmds.get(self.pose)?;
        let clean = match self.clean {
            Some(c) => c,
            None => {
                let [dp, dt, df] = self.plan.errors[self.pose];
                let actual = JointAngles::new(cmd.psi + dp, cmd.theta + dt, cmd.phi + df);
                let c = if self.extended {
                    crate::terms::measured_attitude(&self.terms, &actual)
                } else {
                    spec.model.attitude(&spec.truth, &actual)
                };
                *self.clean.insert(c)
            }
        };
        self.repeat += 1;
        self.line += 1;
        let mut a = clean.to_array();
        for (k, v) in a.iter_mut().enumerate() {
            *v += spec.noise[k] * normal(&mut self.rng);
        }
        let outlier =
            spec.outlier_fraction > 0.0 && self.rng.random::<f64>() < spec.outlier_fraction;
        if outlier {
            for v in a.iter_mut() {
                *v += spec.outlier_sigma * normal(&mut self.rng);
            }
        }
        let m = Measurement {
            line: self.line,
            cmd,
            att: crate::model::Attitude::new(a[0], a[1], a[2]),
            sigma: spec.with_sigmas.then_some(spec.noise),
        };
        Some((m, outlier))
    }
}

/// A standard normal draw (the same stream as `Normal::new(0.0, 1.0)`, whose sample is 0 + 1·z).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}
