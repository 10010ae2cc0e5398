//! Problem files: a rig's envelope, joint range, constants and settings, in TOML.
//!
//! The file is read into raw structs, then validated into a [`Problem`] in
//! radians and SI units. An unknown key or a malformed value is an
//! [`IoError::Syntax`]; a value out of range an [`IoError::Setting`], at the
//! line and column of the key its [`SettingError`] names.
//!
//! ```
//! let p = dockcal::io::Problem::load(std::path::Path::new(concat!(
//!     env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
//! assert_eq!(p.rig.groups.len(), 24);
//! assert!((p.rig.tolerance_arcsec() - 30.0).abs() < 1e-12);
//! ```

use super::{line_col, IoError};
use crate::compensate::CompensationSettings;
use crate::dynamics::CaptureSettings;
use crate::plan::PlanSettings;
use crate::rig::{Contact, Friction, Inertia, Interval, JointBox, Rig};
use crate::settings::{check, Allowed, Length, SettingError, Validate, Value};
use crate::terms::Reference;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml_edit::{ImDocument, TableLike};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProblem {
    rig: RawRig,
    envelope: RawBox,
    joint_range: RawBox,
    groups: RawGroups,
    friction: RawFriction,
    contact: RawContact,
    inertia: RawInertia,
    #[serde(default)]
    paper: RawPaper,
    compensation: Option<CompensationSettings>,
    capture: Option<CaptureSettings>,
    instrument: Option<RawInstrument>,
    plan: Option<PlanSettings>,
}

/// Lists are read as lists, so that one of another length is refused, not truncated.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInstrument {
    noise_arcsec: Option<Vec<f64>>,
    /// The instrument's identity, for the rig's record (`dockcal history`).
    id: Option<String>,
    serial: Option<String>,
    /// The instrument's own calibration certificate (its reference).
    certificate: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    name: String,
    /// The rig's identity in its record (`dockcal history --rig ID`); default: `name`.
    id: Option<String>,
    nonorthogonality_tolerance_arcsec: f64,
    reference: Option<String>,
    /// The chain (`src/io/chain.rs`): `[[rig.joints]]`, `[rig.base]`, `[rig.tool]`, `terms`.
    joints: Option<Vec<super::chain::RawJoint>>,
    base: Option<super::chain::RawBase>,
    tool: Option<super::chain::RawTool>,
    terms: Option<Vec<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    psi_deg: Vec<f64>,
    theta_deg: Vec<f64>,
    phi_deg: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGroups {
    psi_deg: Vec<f64>,
    theta_deg: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFriction {
    mu: f64,
    load_n: f64,
    ball_radius_m: f64,
    mandrel_radius_m: f64,
    alpha1_deg: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawContact {
    /// Refused: k's unit is unsaid.
    stiffness: Option<f64>,
    stiffness_n_per_m_n: Option<f64>,
    stiffness_n_per_mm_n: Option<f64>,
    stiffness_from: Option<String>,
    hertz: Option<RawHertz>,
    damping: f64,
    exponent: f64,
    jaw_speed_m_per_s: f64,
    groove_angle_deg: f64,
    jaw_arm_m: f64,
}

/// `[contact.hertz]`: Eqs. 7–9's materials and radii.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHertz {
    youngs_modulus_1_pa: f64,
    poisson_ratio_1: f64,
    radius_1_m: f64,
    youngs_modulus_2_pa: f64,
    poisson_ratio_2: f64,
    radius_2_m: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInertia {
    jz_kg_m2: f64,
    mandrel_kg_m2: Vec<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawPaper {
    table2: Option<String>,
    table3: Option<String>,
}

/// A validated problem: the rig, the paper's tables and each stage's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The file it came from.
    pub path: PathBuf,
    /// The rig: envelope, joint range, groups, constants.
    pub rig: Rig,
    /// The paper's Table 2 (kinematic errors), resolved against the file's folder.
    pub table2: Option<PathBuf>,
    /// The paper's Table 3 (printed attitude errors), resolved against the file's folder.
    pub table3: Option<PathBuf>,
    /// Compensation settings (`[compensation]`; defaults where absent).
    pub compensation: CompensationSettings,
    /// Capture-simulation settings (`[capture]`; defaults where absent).
    pub capture: CaptureSettings,
    /// The attitude instrument's stated noise per axis, yaw, roll, pitch (rad)
    /// (`[instrument]`, `noise_arcsec`); `None` where absent.
    pub instrument_noise: Option<[f64; 3]>,
    /// What reading the file found worth telling (a `[paper]` table missing, replaced by
    /// the built-in copy).
    pub notes: Vec<String>,
    /// What the desired attitude is referred to (`[rig] reference`, `"rig"` where absent).
    pub reference: Reference,
    /// Planner settings (`[plan]`; defaults where absent).
    pub plan: PlanSettings,
    /// Who is who, for the rig's record: `[rig] id` and `[instrument] id`, `serial`,
    /// `certificate`.
    pub identity: Identity,
}

/// The identities a problem file gives for the rig's record.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Identity {
    /// `[rig] id`, else `[rig] name`.
    pub rig_id: String,
    /// `[instrument] id`.
    pub instrument_id: Option<String>,
    /// `[instrument] serial`.
    pub instrument_serial: Option<String>,
    /// `[instrument] certificate`: the instrument's own calibration reference.
    pub instrument_certificate: Option<String>,
}

/// The byte offset of the deepest key of `path` that table `t` of a TOML document
/// has, by the document's own spans (`None` when it lacks the first).
fn locate(t: &dyn TableLike, path: &[&str]) -> Option<usize> {
    let (first, rest) = path.split_first()?;
    let (k, item) = t.get_key_value(first)?;
    let inner = item.as_table_like().and_then(|t| locate(t, rest));
    inner.or_else(|| k.span().map(|s| s.start))
}

/// The path of the key of table `t` whose value (not a table) spans byte `off`.
fn key_at(t: &dyn TableLike, off: usize) -> Option<Vec<String>> {
    t.iter().find_map(|(name, item)| {
        let mut path = match item.as_table_like() {
            Some(inner) => key_at(inner, off)?,
            None if item.span()?.contains(&off) => Vec::new(),
            None => return None,
        };
        path.insert(0, name.to_string());
        Some(path)
    })
}

/// The angle a joint's interval must lie within, each end (deg).
const TILT_LIMIT: &Allowed = &Allowed::Open(-90.0, 90.0);
const PHI_LIMIT: &Allowed = &Allowed::Open(-180.0, 180.0);

struct Checker<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Checker<'_> {
    /// Line and column of the key `section.key` (both dotted paths) in the file:
    /// of its deepest part the file has, else 1:1.
    fn position(&self, section: &str, key: &str) -> (usize, usize) {
        let path: Vec<&str> = section
            .split('.')
            .chain(key.split('.'))
            .filter(|s| !s.is_empty())
            .collect();
        let off = ImDocument::parse(self.text)
            .ok()
            .and_then(|d| locate(d.as_table(), &path))
            .unwrap_or(0);
        line_col(self.text, off)
    }

    /// A refused setting as the file's error, at the key the error names.
    fn refused(&self, error: SettingError) -> IoError {
        let (line, column) = self.position(error.section, &error.key);
        IoError::Setting {
            path: self.path.to_path_buf(),
            line,
            column,
            error: Box::new(error),
        }
    }

    /// Another fault of key `section.key`, at its line and column.
    fn fault(&self, section: &str, key: &str, message: &str) -> IoError {
        let (line, column) = self.position(section, key);
        let name = if key.is_empty() {
            section.to_string()
        } else {
            format!("{section}.{key}")
        };
        IoError::Syntax {
            path: self.path.to_path_buf(),
            line,
            column,
            message: format!("`{name}`: {message}"),
        }
    }

    /// `value` if `allowed` admits it, else the refusal at its key.
    fn check<V: Into<Value> + Clone>(
        &self,
        section: &'static str,
        key: &str,
        value: V,
        allowed: Allowed,
    ) -> Result<V, IoError> {
        self.check_because(section, key, value, allowed, None)
    }

    /// [`Checker::check`] with a reason.
    fn check_because<V: Into<Value> + Clone>(
        &self,
        section: &'static str,
        key: &str,
        value: V,
        allowed: Allowed,
        reason: Option<&'static str>,
    ) -> Result<V, IoError> {
        check(section, key, value.clone(), allowed)
            .map(|()| value)
            .map_err(|mut e| {
                e.reason = reason;
                self.refused(e)
            })
    }

    /// An optional settings section: its defaults when absent, else its value once
    /// it validates (a refusal at the key its error names).
    fn settings<T: Validate + Default>(&self, v: Option<T>) -> Result<T, IoError> {
        let v = v.unwrap_or_default();
        v.validate().map_err(|e| self.refused(e))?;
        Ok(v)
    }

    fn interval(
        &self,
        section: &'static str,
        key: &str,
        v: &[f64],
        limit: &'static Allowed,
    ) -> Result<Interval, IoError> {
        self.check(section, key, v, Allowed::Interval(limit))?;
        Ok(Interval {
            lo: v[0].to_radians(),
            hi: v[1].to_radians(),
        })
    }

    fn joint_box(&self, section: &'static str, b: &RawBox) -> Result<JointBox, IoError> {
        Ok(JointBox {
            psi: self.interval(section, "psi_deg", &b.psi_deg, TILT_LIMIT)?,
            theta: self.interval(section, "theta_deg", &b.theta_deg, TILT_LIMIT)?,
            phi: self.interval(section, "phi_deg", &b.phi_deg, PHI_LIMIT)?,
        })
    }

    /// `[envelope]` and `[joint_range]`; the joint range must contain the envelope.
    fn boxes(&self, env: &RawBox, range: &RawBox) -> Result<(JointBox, JointBox), IoError> {
        let envelope = self.joint_box("envelope", env)?;
        let joint_range = self.joint_box("joint_range", range)?;
        for ((key, e), r) in [
            ("psi_deg", &env.psi_deg),
            ("theta_deg", &env.theta_deg),
            ("phi_deg", &env.phi_deg),
        ]
        .into_iter()
        .zip([&range.psi_deg, &range.theta_deg, &range.phi_deg])
        {
            let within = Allowed::Containing(e[0], e[1]);
            let why = Some("the joint range must contain the envelope");
            self.check_because("joint_range", key, &r[..], within, why)?;
        }
        Ok((envelope, joint_range))
    }

    /// `[groups]`: every (ψ, θ) pair of the two lists, in radians.
    fn groups(&self, g: &RawGroups) -> Result<Vec<(f64, f64)>, IoError> {
        let angles = Allowed::List(Length::AtLeast(1), TILT_LIMIT);
        self.check("groups", "psi_deg", &g.psi_deg[..], angles)?;
        self.check("groups", "theta_deg", &g.theta_deg[..], angles)?;
        let mut groups = Vec::new();
        for &psi in &g.psi_deg {
            for &theta in &g.theta_deg {
                groups.push((psi.to_radians(), theta.to_radians()));
            }
        }
        Ok(groups)
    }

    /// `[friction]`.
    fn friction(&self, f: &RawFriction) -> Result<Friction, IoError> {
        use Allowed::{Closed, ClosedOpen, Open, OpenClosed, Positive};
        let s = "friction";
        let ball = self.check(s, "ball_radius_m", f.ball_radius_m, Positive)?;
        let below_ball = Some("below ball_radius_m");
        Ok(Friction {
            mu: self.check(s, "mu", f.mu, Closed(0.0, 2.0))?,
            load_n: self.check(s, "load_n", f.load_n, ClosedOpen(0.0, f64::INFINITY))?,
            ball_radius_m: ball,
            mandrel_radius_m: self.check_because(
                s,
                "mandrel_radius_m",
                f.mandrel_radius_m,
                Open(0.0, ball),
                below_ball,
            )?,
            alpha1: self
                .check(s, "alpha1_deg", f.alpha1_deg, OpenClosed(0.0, 90.0))?
                .to_radians(),
        })
    }

    /// `[contact]`.
    fn contact(&self, k: &RawContact) -> Result<Contact, IoError> {
        use Allowed::Closed;
        let s = "contact";
        let exponent = self.check(s, "exponent", k.exponent, Closed(1.0, 3.0))?;
        Ok(Contact {
            stiffness: self.stiffness(k, exponent)?,
            damping: self.check(s, "damping", k.damping, Closed(0.0, 1e5))?,
            exponent,
            jaw_speed_m_per_s: self.check(
                s,
                "jaw_speed_m_per_s",
                k.jaw_speed_m_per_s,
                Closed(1e-4, 1.0),
            )?,
            groove_angle: self
                .check(
                    s,
                    "groove_angle_deg",
                    k.groove_angle_deg,
                    Closed(2.0, 178.0),
                )?
                .to_radians(),
            jaw_arm_m: self.check(s, "jaw_arm_m", k.jaw_arm_m, Closed(1e-3, 10.0))?,
        })
    }

    /// k in N/m^n, from exactly one of `stiffness_n_per_m_n`, `stiffness_n_per_mm_n`
    /// (× 1000ⁿ) and `stiffness_from = "hertz"` with `[contact.hertz]` (n = 1.5 only).
    /// Between 1 and 1e12 N/m^n: stiffer contact needs steps too small to integrate.
    fn stiffness(&self, k: &RawContact, n: f64) -> Result<f64, IoError> {
        if k.stiffness.is_some() {
            return Err(self.fault(
                "contact",
                "stiffness",
                "k's unit is unsaid: write `stiffness_n_per_m_n` (N/m^n), `stiffness_n_per_mm_n` \
                 (N/mm^n) or `stiffness_from = \"hertz\"` with [contact.hertz]",
            ));
        }
        let (lo, hi) = (1.0, 1e12);
        let why = Some("k between 1 and 1e12 N/m^n");
        let given: Vec<&str> = [
            ("stiffness_n_per_m_n", k.stiffness_n_per_m_n.is_some()),
            ("stiffness_n_per_mm_n", k.stiffness_n_per_mm_n.is_some()),
            ("stiffness_from", k.stiffness_from.is_some()),
        ]
        .into_iter()
        .filter_map(|(key, g)| g.then_some(key))
        .collect();
        if given.len() != 1 {
            // At the second key given, or the section when none is.
            return Err(self.fault(
                "contact",
                given.get(1).copied().unwrap_or(""),
                "give exactly one of `stiffness_n_per_m_n`, `stiffness_n_per_mm_n`, `stiffness_from`",
            ));
        }
        if let Some(v) = k.stiffness_n_per_m_n {
            return self.check_because(
                "contact",
                "stiffness_n_per_m_n",
                v,
                Allowed::Closed(lo, hi),
                why,
            );
        }
        if let Some(v) = k.stiffness_n_per_mm_n {
            let scale = 1000f64.powf(n);
            let allowed = Allowed::Closed(lo / scale, hi / scale);
            return Ok(
                scale * self.check_because("contact", "stiffness_n_per_mm_n", v, allowed, why)?
            );
        }
        self.hertz_stiffness(k, n)
    }

    /// k from `stiffness_from = "hertz"` and `[contact.hertz]`.
    fn hertz_stiffness(&self, k: &RawContact, n: f64) -> Result<f64, IoError> {
        let from = k.stiffness_from.as_deref().unwrap_or_default();
        if from != "hertz" {
            self.check(
                "contact",
                "stiffness_from",
                from,
                Allowed::OneOf(&["hertz"]),
            )?;
        }
        let fault = |m: &str| self.fault("contact", "stiffness_from", m);
        let Some(h) = &k.hertz else {
            return Err(fault(
                "\"hertz\" needs a [contact.hertz] section with the materials and radii",
            ));
        };
        if n != 1.5 {
            return Err(fault(&format!("Hertz contact has exponent 1.5, not {n}")));
        }
        let kv = self.hertz(h)?.stiffness();
        let why = Some("the stiffness k (N/m^1.5) its materials and radii give");
        self.check_because("contact", "hertz", kv, Allowed::Closed(1.0, 1e12), why)
    }

    /// `[contact.hertz]`.
    fn hertz(&self, h: &RawHertz) -> Result<crate::dynamics::HertzContact, IoError> {
        let s = "contact.hertz";
        let modulus = |key: &str, v: f64| self.check(s, key, v, Allowed::Closed(1e5, 1e13));
        let poisson = |key: &str, v: f64| self.check(s, key, v, Allowed::ClosedOpen(0.0, 0.5));
        let radius = |key: &str, v: f64| self.check(s, key, v, Allowed::Closed(1e-6, 100.0));
        Ok(crate::dynamics::HertzContact {
            youngs_modulus_1_pa: modulus("youngs_modulus_1_pa", h.youngs_modulus_1_pa)?,
            poisson_ratio_1: poisson("poisson_ratio_1", h.poisson_ratio_1)?,
            radius_1_m: radius("radius_1_m", h.radius_1_m)?,
            youngs_modulus_2_pa: modulus("youngs_modulus_2_pa", h.youngs_modulus_2_pa)?,
            poisson_ratio_2: poisson("poisson_ratio_2", h.poisson_ratio_2)?,
            radius_2_m: h.radius_2_m.map(|v| radius("radius_2_m", v)).transpose()?,
        })
    }

    /// `[inertia]`.
    fn inertia(&self, i: &RawInertia) -> Result<Inertia, IoError> {
        let abc = Allowed::List(Length::Exactly(3), &Allowed::Positive);
        let why = Some("the mandrel's inertias A, B, C in kg m^2");
        let m = self.check_because("inertia", "mandrel_kg_m2", &i.mandrel_kg_m2[..], abc, why)?;
        Ok(Inertia {
            jz: self.check("inertia", "jz_kg_m2", i.jz_kg_m2, Allowed::Positive)?,
            mandrel: [m[0], m[1], m[2]],
        })
    }

    /// `[instrument]`: the stated noise per axis, each in [1e-6, 3600] arcsec (as a log's
    /// sigma columns: below, the weights 1/σ² overflow the fit; above 1°, no instrument
    /// calibrates arc-second errors).
    fn instrument(&self, raw: &Option<RawInstrument>) -> Result<Option<[f64; 3]>, IoError> {
        let Some(i) = raw else { return Ok(None) };
        let Some(noise) = &i.noise_arcsec else {
            return Ok(None);
        };
        let each = Allowed::List(Length::Exactly(3), &Allowed::Closed(1e-6, 3600.0));
        let why = Some("yaw, roll, pitch in arcsec; below 1e-6 the weights 1/sigma^2 overflow the fit, above 1 deg no instrument calibrates arc-second errors");
        let n = self.check_because("instrument", "noise_arcsec", &noise[..], each, why)?;
        Ok(Some([n[0], n[1], n[2]].map(crate::model::arcsec_to_rad)))
    }

    /// `[rig] reference`: `"rig"` (default) or `"instrument"`.
    fn reference(&self, raw: &RawRig) -> Result<Reference, IoError> {
        let Some(v) = &raw.reference else {
            return Ok(Default::default());
        };
        let names = Allowed::OneOf(Reference::NAMES);
        Ok(self
            .check("rig", "reference", v.as_str(), names)?
            .parse()
            .expect("a name of Reference::NAMES parses"))
    }

    /// `[rig]` with the sections that describe the rig.
    fn rig(&self, raw: &RawProblem) -> Result<Rig, IoError> {
        let tolerance_arcsec = self.check(
            "rig",
            "nonorthogonality_tolerance_arcsec",
            raw.rig.nonorthogonality_tolerance_arcsec,
            Allowed::Closed(0.0, 3600.0),
        )?;
        let (envelope, joint_range) = self.boxes(&raw.envelope, &raw.joint_range)?;
        Ok(Rig {
            name: raw.rig.name.clone(),
            tolerance: crate::model::arcsec_to_rad(tolerance_arcsec),
            envelope,
            joint_range,
            groups: self.groups(&raw.groups)?,
            friction: self.friction(&raw.friction)?,
            contact: self.contact(&raw.contact)?,
            inertia: self.inertia(&raw.inertia)?,
        })
    }
}

impl RawRig {
    fn chain_keys(&self) -> super::chain::RawChain<'_> {
        super::chain::RawChain {
            joints: self.joints.as_deref(),
            base: self.base.as_ref(),
            tool: self.tool.as_ref(),
            terms: self.terms.as_deref(),
        }
    }
}

/// The text as raw sections, or the TOML error at its line and column, naming the
/// key whose value it is in (if it is in one).
fn deserialize(path: &Path, text: &str) -> Result<RawProblem, IoError> {
    toml::from_str(text).map_err(|e| {
        let span = e.span();
        let (line, column) = span.clone().map_or((1, 1), |s| line_col(text, s.start));
        let message = e.message().trim();
        let doc = ImDocument::parse(text).ok();
        let key = span
            .zip(doc.as_ref())
            .and_then(|(s, d)| key_at(d.as_table(), s.start));
        let message = match key {
            Some(key) => format!("`{}`: {message}", key.join(".")),
            None => message.to_string(),
        };
        IoError::Syntax {
            path: path.to_path_buf(),
            line,
            column,
            message,
        }
    })
}

/// A `[paper]` table's path, resolved against the problem file's folder; a file that is
/// not there is replaced by the built-in copy of the same name, with a note (none for the
/// built-in problem itself).
fn paper_table(
    problem: &Path,
    base: &Path,
    key: &str,
    given: &str,
    notes: &mut Vec<String>,
) -> PathBuf {
    let resolved = base.join(given);
    let builtin = super::builtin::is_builtin(&resolved);
    if !builtin && resolved.exists() {
        return resolved;
    }
    let file = Path::new(given)
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    match super::builtin::paper_table(&file) {
        Some(b) => {
            if !builtin {
                notes.push(format!(
                    "{}: [paper] {key} = \"{given}\": {} does not exist; using the built-in copy of the paper's {file}",
                    problem.display(),
                    resolved.display()
                ));
            }
            b
        }
        None => resolved,
    }
}

impl Problem {
    /// Reads and validates a problem file; `paper-rig` names the built-in one
    /// ([`super::builtin`]).
    pub fn load(path: &Path) -> Result<Problem, IoError> {
        let path = super::builtin::problem_path(path);
        Self::parse(&path, &super::read_text(&path)?)
    }

    /// Validates problem-file text; `path` names it in errors and anchors relative paths.
    ///
    /// ```
    /// let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml")).unwrap();
    /// let bad = text.replace("mu = 0.4", "mu = 3.0");
    /// let e = dockcal::io::Problem::parse(std::path::Path::new("rig.toml"), &bad).unwrap_err().to_string();
    /// assert!(e.starts_with("rig.toml:") && e.ends_with(": friction.mu = 3 must be within [0, 2]"), "{e}");
    /// ```
    pub fn parse(path: &Path, text: &str) -> Result<Problem, IoError> {
        let raw = deserialize(path, text)?;
        let c = Checker { path, text };
        let rig = c.rig(&raw)?;
        super::chain::paper_chain(path, text, &raw.rig.chain_keys(), &rig.joint_range)?;
        let compensation = c.settings(raw.compensation)?;
        let capture = c.settings(raw.capture)?;
        let instrument_noise = c.instrument(&raw.instrument)?;
        let reference = c.reference(&raw.rig)?;
        let plan: PlanSettings = c.settings(raw.plan)?;
        let finest = crate::plan::finest_spacing_deg(&rig.joint_range);
        let why = Some("at most 200000 candidates over the joint range: each holds an information matrix the planner sweeps every iteration");
        let spacing = Allowed::Closed(finest, 90.0);
        c.check_because(
            "plan",
            "candidate_spacing_deg",
            plan.candidate_spacing_deg,
            spacing,
            why,
        )?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut notes = Vec::new();
        let mut table =
            |key: &str, p: Option<String>| p.map(|p| paper_table(path, base, key, &p, &mut notes));
        let table2 = table("table2", raw.paper.table2);
        let table3 = table("table3", raw.paper.table3);
        let ins = raw.instrument.as_ref();
        let identity = Identity {
            rig_id: raw.rig.id.clone().unwrap_or_else(|| raw.rig.name.clone()),
            instrument_id: ins.and_then(|i| i.id.clone()),
            instrument_serial: ins.and_then(|i| i.serial.clone()),
            instrument_certificate: ins.and_then(|i| i.certificate.clone()),
        };
        Ok(Problem {
            path: path.to_path_buf(),
            rig,
            table2,
            table3,
            compensation,
            capture,
            instrument_noise,
            notes,
            reference,
            plan,
            identity,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_text() -> String {
        std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/problems/paper-rig.toml"
        ))
        .unwrap()
    }

    fn parse(text: &str) -> Result<Problem, IoError> {
        Problem::parse(Path::new("p.toml"), text)
    }

    #[test]
    fn missing_paper_tables_fall_back_to_the_built_in_copies_with_a_note() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        // In the repository the paths resolve to the shipped files: no note.
        let here = Problem::parse(&root.join("problems/paper-rig.toml"), &paper_text()).unwrap();
        assert_eq!(
            here.table2,
            Some(root.join("problems/../data/paper/table2.csv"))
        );
        assert!(here.notes.is_empty(), "{:?}", here.notes);
        // Copied where `../data/paper/` leads nowhere: the built-in tables, one note each.
        let dir = tempfile::tempdir().unwrap();
        let copy = dir.path().join("a/b/p.toml");
        let p = Problem::parse(&copy, &paper_text()).unwrap();
        assert_eq!(
            p.table2.as_deref(),
            Some(Path::new("builtin:data/paper/table2.csv"))
        );
        assert_eq!(
            p.table3.as_deref(),
            Some(Path::new("builtin:data/paper/table3.csv"))
        );
        assert_eq!(p.notes.len(), 2, "{:?}", p.notes);
        assert!(p.notes[0].contains("[paper] table2 = \"../data/paper/table2.csv\""));
        let t2 = crate::io::paper::read_table2(p.table2.as_deref().unwrap()).unwrap();
        let shipped = crate::io::paper::read_table2(here.table2.as_deref().unwrap()).unwrap();
        assert_eq!(t2, shipped);
        // A table name with no built-in copy stays as given (and fails when read).
        let other = paper_text().replace("table3.csv\"", "mine.csv\"");
        let p = Problem::parse(&copy, &other).unwrap();
        assert!(p.table3.unwrap().ends_with("data/paper/mine.csv"));
        // The built-in problem itself: built-in tables, no note.
        let b = Problem::load(Path::new("paper-rig")).unwrap();
        assert!(
            b.notes.is_empty()
                && b.table2.as_deref() == Some(Path::new("builtin:data/paper/table2.csv"))
        );
    }

    #[test]
    fn rig_reference_reads_and_refuses_with_line_and_column() {
        assert_eq!(
            parse(&paper_text()).unwrap().reference,
            crate::terms::Reference::Rig
        );
        let with = |v: &str| {
            paper_text().replace(
                "name = \"paper-rig\"\n",
                &format!("name = \"paper-rig\"\nreference = {v}\n"),
            )
        };
        let p = parse(&with("\"instrument\"")).unwrap();
        assert_eq!(p.reference, crate::terms::Reference::Instrument);
        let text = with("\"cube\"");
        let e = parse(&text).unwrap_err().to_string();
        let line = text
            .lines()
            .position(|l| l.starts_with("reference"))
            .unwrap()
            + 1;
        assert_eq!(
            e,
            format!("p.toml:{line}:1: rig.reference = \"cube\" must be one of rig, instrument")
        );
    }

    #[test]
    fn paper_rig_carries_the_paper_constants() {
        let p = parse(&paper_text()).unwrap();
        assert_eq!(p.rig.groups.len(), 24);
        assert!((p.rig.friction.mu - 0.4).abs() < 1e-15);
        assert!((p.rig.friction.alpha1 - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert!((p.rig.contact.groove_angle.to_degrees() - 120.0).abs() < 1e-12);
        assert_eq!(p.rig.inertia.mandrel, [37.78, 3.75, 37.78]);
        assert!((p.rig.joint_range.psi.lo.to_degrees() + 0.5).abs() < 1e-12);
        assert!((p.rig.envelope.theta.hi.to_degrees() - 10.0).abs() < 1e-12);
    }

    #[test]
    fn unknown_key_names_key_and_line() {
        let t = paper_text().replace("mu = 0.4", "mu = 0.4\nmuu = 1.0");
        let line = t.lines().position(|l| l.starts_with("muu")).unwrap() + 1;
        let e = parse(&t).unwrap_err().to_string();
        assert!(e.contains("unknown field `muu`"), "{e}");
        assert!(e.contains(&format!("p.toml:{line}:")), "{e}");
    }

    #[test]
    fn out_of_range_names_field_and_range() {
        let t = paper_text().replace("mu = 0.4", "mu = -0.4");
        let line = t.lines().position(|l| l.starts_with("mu =")).unwrap() + 1;
        let e = parse(&t).unwrap_err().to_string();
        assert_eq!(
            e,
            format!("p.toml:{line}:1: friction.mu = -0.4 must be within [0, 2]")
        );
    }

    #[test]
    fn joint_range_must_contain_envelope() {
        let t = paper_text().replace("psi_deg = [-0.5, 10.5]", "psi_deg = [1.0, 10.5]");
        let e = parse(&t).unwrap_err().to_string();
        assert!(
            e.contains("joint_range.psi_deg") && e.contains("contain the envelope"),
            "{e}"
        );
    }

    #[test]
    fn malformed_value_is_a_syntax_error() {
        let t = paper_text().replace("mu = 0.4", "mu = \"much\"");
        let e = parse(&t).unwrap_err();
        assert!(matches!(e, IoError::Syntax { .. }), "{e}");
        assert!(e.to_string().contains("invalid type"), "{e}");
    }

    #[test]
    fn compensation_settings_are_read_and_checked() {
        let p = parse(&paper_text()).unwrap();
        assert_eq!(p.compensation.grid_spacing_deg, 0.5);
        let t = paper_text().replace("offset_limit_deg = 0.5", "offset_limit_deg = -0.5");
        let e = parse(&t).unwrap_err().to_string();
        assert!(
            e.contains("compensation.offset_limit_deg = -0.5 must be within [1e-6, 5]"),
            "{e}"
        );
        let t = paper_text().replace("offset_limit_deg = 0.5", "offset_limt_deg = 0.5");
        let e = parse(&t).unwrap_err().to_string();
        assert!(e.contains("unknown field `offset_limt_deg`"), "{e}");
    }

    #[test]
    fn missing_section_is_named() {
        let t = paper_text().replace("[inertia]", "[inertiaa]");
        let line = t.lines().position(|l| l == "[inertiaa]").unwrap() + 1;
        let e = parse(&t).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "p.toml:{line}:2: unknown field `inertiaa`, expected one of `rig`, `envelope`, \
                 `joint_range`, `groups`, `friction`, `contact`, `inertia`, `paper`, \
                 `compensation`, `capture`, `instrument`, `plan`"
            )
        );
        let t: String = paper_text()
            .lines()
            .filter(|l| {
                !["[inertia]", "jz_kg_m2", "mandrel_kg_m2"]
                    .iter()
                    .any(|k| l.starts_with(k))
            })
            .map(|l| format!("{l}\n"))
            .collect();
        let e = parse(&t).unwrap_err().to_string();
        // The toml crate gives no span for a missing table: line 1.
        assert_eq!(e, "p.toml:1:1: missing field `inertia`");
    }

    #[test]
    fn a_refused_setting_names_its_own_line_and_column() {
        for (old, new, section, key, column) in [
            (
                "offset_limit_deg = 0.5",
                "offset_limit_deg = -0.5",
                "compensation",
                "offset_limit_deg",
                1,
            ),
            ("rtol = 1e-8", "  rtol = -1.0", "capture", "rtol", 3),
            ("exponent = 1.5", "exponent = 0.5", "contact", "exponent", 1),
        ] {
            let t = paper_text().replace(old, new);
            let line = t.lines().position(|l| l.starts_with(new)).unwrap() + 1;
            let e = parse(&t).unwrap_err();
            let IoError::Setting {
                line: got,
                column: c,
                error,
                ..
            } = &e
            else {
                panic!("{e}");
            };
            assert_eq!((*got, *c), (line, column), "{e}");
            assert_eq!((error.section, error.key.as_str()), (section, key));
        }
    }

    #[test]
    fn stiffness_faults_name_their_key() {
        let mm = "stiffness_n_per_mm_n = 1.0e5";
        let line_of =
            |t: &str, start: &str| t.lines().position(|l| l.starts_with(start)).unwrap() + 1;
        // Two given: at the second.
        let t = paper_text().replace(mm, &format!("stiffness_n_per_m_n = 1e9\n{mm}"));
        let e = parse(&t).unwrap_err().to_string();
        let want = format!(
            "p.toml:{}:1: `contact.stiffness_n_per_mm_n`: give exactly one of",
            line_of(&t, mm)
        );
        assert!(e.starts_with(&want), "{e}");
        // None given: at the section.
        let t = paper_text().replace(mm, "");
        let e = parse(&t).unwrap_err().to_string();
        let want = format!(
            "p.toml:{}:2: `contact`: give exactly one of",
            line_of(&t, "[contact]")
        );
        assert!(e.starts_with(&want), "{e}");
        // Hertz without its section, and a source that is not Hertz.
        let t = paper_text().replace(mm, "stiffness_from = \"hertz\"");
        let e = parse(&t).unwrap_err().to_string();
        let line = line_of(&t, "stiffness_from");
        assert!(
            e.starts_with(&format!(
                "p.toml:{line}:1: `contact.stiffness_from`: \"hertz\" needs"
            )),
            "{e}"
        );
        let t = paper_text().replace(mm, "stiffness_from = \"cube\"");
        let e = parse(&t).unwrap_err().to_string();
        let want =
            format!("p.toml:{line}:1: contact.stiffness_from = \"cube\" must be one of hertz");
        assert_eq!(e, want);
    }

    #[test]
    fn keys_are_found_at_every_depth_by_their_own_spans() {
        let text = "a = 1\n[s]\nx = [1, 2]\n  y.z = \"v\"\n[s.t]\nk = 1.5\n";
        let doc = ImDocument::parse(text).unwrap();
        let keys = doc.as_table();
        let at = |path: &[&str]| locate(keys, path).map(|o| line_col(text, o));
        assert_eq!(at(&["a"]), Some((1, 1)));
        assert_eq!(at(&["s", "x"]), Some((3, 1)));
        assert_eq!(at(&["s", "y", "z"]), Some((4, 5)));
        assert_eq!(at(&["s", "t", "k"]), Some((6, 1)));
        // A key the file lacks: its deepest part that it has; none at all: None.
        assert_eq!(at(&["s", "nope"]), Some((2, 2)));
        assert_eq!(at(&["nope"]), None);
        // The key a value belongs to, by the value's span.
        let off = text.find("[1, 2]").unwrap() + 3;
        assert_eq!(key_at(keys, off).unwrap(), ["s", "x"]);
        assert_eq!(
            key_at(keys, text.find("1.5").unwrap()).unwrap(),
            ["s", "t", "k"]
        );
        assert_eq!(key_at(keys, text.find("[s.t]").unwrap()), None);
        // A key named like another's value is not found by it.
        let c = Checker {
            path: Path::new("k.toml"),
            text: "[s]\nu = \"w\"\nw = 2\n",
        };
        assert_eq!(c.position("s", "w"), (3, 1));
        assert_eq!(c.position("s", ""), (1, 2));
    }
}
