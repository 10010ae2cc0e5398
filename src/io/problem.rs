//! Problem files: a rig's envelope, joint range, constants and settings, in TOML.
//!
//! The file is read into raw structs that remember where each value sits,
//! then validated into a [`Problem`] in radians and SI units. An unknown
//! key, a malformed value, or a value out of range is an [`IoError`]
//! naming the file, the line and the key.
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
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use toml::Spanned;

type Num = Spanned<f64>;
/// An interval `[lo, hi]`, read as a list so that a list of another length is refused, not truncated.
type Pair = Spanned<Vec<f64>>;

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
    compensation: Option<Spanned<CompensationSettings>>,
    capture: Option<Spanned<CaptureSettings>>,
    instrument: Option<RawInstrument>,
    plan: Option<Spanned<PlanSettings>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInstrument {
    noise_arcsec: Spanned<[f64; 3]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    name: String,
    nonorthogonality_tolerance_arcsec: Num,
    reference: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    psi_deg: Pair,
    theta_deg: Pair,
    phi_deg: Pair,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGroups {
    psi_deg: Spanned<Vec<f64>>,
    theta_deg: Spanned<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFriction {
    mu: Num,
    load_n: Num,
    ball_radius_m: Num,
    mandrel_radius_m: Num,
    alpha1_deg: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawContact {
    /// Refused: k's unit is unsaid.
    stiffness: Option<Num>,
    stiffness_n_per_m_n: Option<Num>,
    stiffness_n_per_mm_n: Option<Num>,
    stiffness_from: Option<Spanned<String>>,
    hertz: Option<Spanned<RawHertz>>,
    damping: Num,
    exponent: Num,
    jaw_speed_m_per_s: Num,
    groove_angle_deg: Num,
    jaw_arm_m: Num,
}

/// `[contact.hertz]`: Eqs. 7–9's materials and radii.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHertz {
    youngs_modulus_1_pa: Num,
    poisson_ratio_1: Num,
    radius_1_m: Num,
    youngs_modulus_2_pa: Num,
    poisson_ratio_2: Num,
    radius_2_m: Option<Num>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInertia {
    jz_kg_m2: Num,
    mandrel_kg_m2: Spanned<[f64; 3]>,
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
    pub reference: crate::terms::Reference,
    /// Planner settings (`[plan]`; defaults where absent).
    pub plan: PlanSettings,
}

struct Checker<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Checker<'_> {
    fn err<T>(&self, key: &str, v: &Spanned<T>, message: String) -> IoError {
        IoError::Value {
            path: self.path.to_path_buf(),
            line: line_col(self.text, v.span().start).0,
            key: key.to_string(),
            message,
        }
    }

    /// `v` within `[lo, hi]` (or `(lo, hi]` etc. as `open_lo`/`open_hi` say).
    fn num(
        &self,
        key: &str,
        v: &Num,
        lo: f64,
        hi: f64,
        open_lo: bool,
        open_hi: bool,
    ) -> Result<f64, IoError> {
        let x = *v.get_ref();
        let ok_lo = if open_lo { x > lo } else { x >= lo };
        let ok_hi = if open_hi { x < hi } else { x <= hi };
        if x.is_finite() && ok_lo && ok_hi {
            Ok(x)
        } else {
            let range = format!(
                "{}{lo}, {hi}{}",
                if open_lo { "(" } else { "[" },
                if open_hi { ")" } else { "]" }
            );
            Err(self.err(key, v, format!("{x} is out of range (allowed {range})")))
        }
    }

    /// An optional section: its defaults when absent, else its value once
    /// `validate` accepts it. A refusal names the line of the key the
    /// message names (`section.key` or the bare key), else the section's.
    fn section<T: Clone + Default + serde::Serialize, E: std::fmt::Display>(
        &self,
        key: &str,
        v: &Option<Spanned<T>>,
        validate: impl Fn(&T) -> Result<(), E>,
    ) -> Result<T, IoError> {
        let Some(sp) = v else {
            return Ok(T::default());
        };
        self.array_lengths(key, sp.get_ref())?;
        if let Err(e) = validate(sp.get_ref()) {
            let message = e.to_string();
            let line = self
                .key_line(key, &message)
                .unwrap_or_else(|| line_col(self.text, sp.span().start).0);
            return Err(IoError::Value {
                path: self.path.to_path_buf(),
                line,
                key: key.to_string(),
                message,
            });
        }
        Ok(sp.get_ref().clone())
    }

    /// Refuses a list in table `section` whose length is not the one its setting
    /// holds (serde would drop the extra values of a fixed-size array silently),
    /// naming the key's own line.
    fn array_lengths<T: serde::Serialize>(&self, section: &str, parsed: &T) -> Result<(), IoError> {
        type Keys = BTreeMap<Spanned<String>, toml::Value>;
        let Ok(tables) = toml::from_str::<BTreeMap<String, Keys>>(self.text) else {
            return Ok(());
        };
        let (Some(keys), Ok(toml::Value::Table(back))) =
            (tables.get(section), toml::Value::try_from(parsed))
        else {
            return Ok(());
        };
        for (k, raw) in keys {
            if let (toml::Value::Array(a), Some(toml::Value::Array(b))) =
                (raw, back.get(k.get_ref()))
                && a.len() != b.len()
            {
                return Err(IoError::Value {
                    path: self.path.to_path_buf(),
                    line: line_col(self.text, k.span().start).0,
                    key: format!("{section}.{}", k.get_ref()),
                    message: format!("{} values, expected {}", a.len(), b.len()),
                });
            }
        }
        Ok(())
    }

    /// The line of the key of table `section` that `message` names, if any:
    /// `section.key` first, else the bare key as a whole word.
    fn key_line(&self, section: &str, message: &str) -> Option<usize> {
        type Keys = BTreeMap<Spanned<String>, toml::Value>;
        let tables: BTreeMap<String, Keys> = toml::from_str(self.text).ok()?;
        let keys = tables.get(section)?;
        let qualified = |k: &str| message.contains(&format!("{section}.{k}"));
        let word = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_');
        let bare = |k: &str| {
            message.match_indices(k).any(|(i, _)| {
                !word(message[..i].chars().next_back())
                    && !word(message[i + k.len()..].chars().next())
            })
        };
        keys.keys()
            .find(|k| qualified(k.get_ref()))
            .or_else(|| keys.keys().find(|k| bare(k.get_ref())))
            .map(|k| line_col(self.text, k.span().start).0)
    }

    fn positive(&self, key: &str, v: &Num) -> Result<f64, IoError> {
        self.num(key, v, 0.0, f64::INFINITY, true, true)
    }

    fn interval(&self, key: &str, v: &Pair, limit_deg: f64) -> Result<Interval, IoError> {
        let [lo, hi] = v.get_ref()[..] else {
            let n = v.get_ref().len();
            return Err(self.err(key, v, format!("{n} values, expected 2 ([lo, hi])")));
        };
        if !(lo.is_finite() && hi.is_finite() && lo < hi && lo > -limit_deg && hi < limit_deg) {
            return Err(self.err(
                key,
                v,
                format!("[{lo}, {hi}] must be an interval [lo, hi] with -{limit_deg} < lo < hi < {limit_deg}"),
            ));
        }
        Ok(Interval {
            lo: lo.to_radians(),
            hi: hi.to_radians(),
        })
    }

    fn joint_box(&self, section: &str, b: &RawBox) -> Result<JointBox, IoError> {
        Ok(JointBox {
            psi: self.interval(&format!("{section}.psi_deg"), &b.psi_deg, 90.0)?,
            theta: self.interval(&format!("{section}.theta_deg"), &b.theta_deg, 90.0)?,
            phi: self.interval(&format!("{section}.phi_deg"), &b.phi_deg, 180.0)?,
        })
    }

    /// `[envelope]` and `[joint_range]`; the joint range must contain the envelope.
    fn boxes(&self, env: &RawBox, range: &RawBox) -> Result<(JointBox, JointBox), IoError> {
        let envelope = self.joint_box("envelope", env)?;
        let joint_range = self.joint_box("joint_range", range)?;
        let raw_range = [
            ("joint_range.psi_deg", &range.psi_deg),
            ("joint_range.theta_deg", &range.theta_deg),
            ("joint_range.phi_deg", &range.phi_deg),
        ];
        for ((e, r), (key, raw_v)) in envelope
            .axes()
            .iter()
            .zip(joint_range.axes())
            .zip(raw_range)
        {
            if r.lo > e.lo + 1e-12 || r.hi < e.hi - 1e-12 {
                return Err(self.err(
                    key,
                    raw_v,
                    format!(
                        "the joint range must contain the envelope [{}, {}] deg",
                        e.lo.to_degrees(),
                        e.hi.to_degrees()
                    ),
                ));
            }
        }
        Ok((envelope, joint_range))
    }

    /// `[groups]`: every (ψ, θ) pair of the two lists, in radians.
    fn groups(&self, g: &RawGroups) -> Result<Vec<(f64, f64)>, IoError> {
        for (key, v) in [
            ("groups.psi_deg", &g.psi_deg),
            ("groups.theta_deg", &g.theta_deg),
        ] {
            if v.get_ref().is_empty()
                || v.get_ref()
                    .iter()
                    .any(|x| !x.is_finite() || x.abs() >= 90.0)
            {
                return Err(self.err(
                    key,
                    v,
                    "expected a non-empty list of angles with |angle| < 90 deg".into(),
                ));
            }
        }
        let mut groups = Vec::new();
        for &psi in g.psi_deg.get_ref() {
            for &theta in g.theta_deg.get_ref() {
                groups.push((psi.to_radians(), theta.to_radians()));
            }
        }
        Ok(groups)
    }

    /// `[friction]`.
    fn friction(&self, f: &RawFriction) -> Result<Friction, IoError> {
        let ball = self.positive("friction.ball_radius_m", &f.ball_radius_m)?;
        Ok(Friction {
            mu: self.num("friction.mu", &f.mu, 0.0, 2.0, false, false)?,
            load_n: self.num(
                "friction.load_n",
                &f.load_n,
                0.0,
                f64::INFINITY,
                false,
                true,
            )?,
            ball_radius_m: ball,
            mandrel_radius_m: self.num(
                "friction.mandrel_radius_m",
                &f.mandrel_radius_m,
                0.0,
                ball,
                true,
                true,
            )?,
            alpha1: self
                .num("friction.alpha1_deg", &f.alpha1_deg, 0.0, 90.0, true, false)?
                .to_radians(),
        })
    }

    /// `[contact]`.
    fn contact(&self, k: &RawContact) -> Result<Contact, IoError> {
        let exponent = self.num("contact.exponent", &k.exponent, 1.0, 3.0, false, false)?;
        Ok(Contact {
            stiffness: self.stiffness(k, exponent)?,
            damping: self.num("contact.damping", &k.damping, 0.0, 1e5, false, false)?,
            exponent,
            jaw_speed_m_per_s: self.num(
                "contact.jaw_speed_m_per_s",
                &k.jaw_speed_m_per_s,
                1e-4,
                1.0,
                false,
                false,
            )?,
            groove_angle: self
                .num(
                    "contact.groove_angle_deg",
                    &k.groove_angle_deg,
                    2.0,
                    178.0,
                    false,
                    false,
                )?
                .to_radians(),
            jaw_arm_m: self.num("contact.jaw_arm_m", &k.jaw_arm_m, 1e-3, 10.0, false, false)?,
        })
    }

    /// k in N/m^n, from exactly one of `stiffness_n_per_m_n`, `stiffness_n_per_mm_n`
    /// (× 1000ⁿ) and `stiffness_from = "hertz"` with `[contact.hertz]` (n = 1.5 only).
    /// Between 1 and 1e12 N/m^n: stiffer contact needs steps too small to integrate.
    fn stiffness(&self, k: &RawContact, n: f64) -> Result<f64, IoError> {
        if let Some(v) = &k.stiffness {
            return Err(self.err(
                "contact.stiffness",
                v,
                "k's unit is unsaid: write `stiffness_n_per_m_n` (N/m^n), `stiffness_n_per_mm_n` \
                 (N/mm^n) or `stiffness_from = \"hertz\"` with [contact.hertz]"
                    .into(),
            ));
        }
        let (lo, hi) = (1.0, 1e12);
        let given = [
            k.stiffness_n_per_m_n.is_some(),
            k.stiffness_n_per_mm_n.is_some(),
            k.stiffness_from.is_some(),
        ];
        if given.iter().filter(|g| **g).count() != 1 {
            return Err(IoError::Value {
                path: self.path.to_path_buf(),
                line: self.key_line("contact", "stiffness_n_per_m_n stiffness_n_per_mm_n stiffness_from")
                    .or_else(|| self.key_line("contact", "damping"))
                    .unwrap_or(1),
                key: "contact".into(),
                message: "give exactly one of `stiffness_n_per_m_n`, `stiffness_n_per_mm_n`, `stiffness_from`".into(),
            });
        }
        if let Some(v) = &k.stiffness_n_per_m_n {
            return self.num("contact.stiffness_n_per_m_n", v, lo, hi, false, false);
        }
        if let Some(v) = &k.stiffness_n_per_mm_n {
            let scale = 1000f64.powf(n);
            return Ok(scale
                * self.num(
                    "contact.stiffness_n_per_mm_n",
                    v,
                    lo / scale,
                    hi / scale,
                    false,
                    false,
                )?);
        }
        let from = k.stiffness_from.as_ref().expect("one of the three");
        if from.get_ref() != "hertz" {
            return Err(self.err(
                "contact.stiffness_from",
                from,
                format!(
                    "`{}`: expected \"hertz\"",
                    from.get_ref().chars().take(80).collect::<String>()
                ),
            ));
        }
        let Some(h) = &k.hertz else {
            return Err(self.err(
                "contact.stiffness_from",
                from,
                "\"hertz\" needs a [contact.hertz] section with the materials and radii".into(),
            ));
        };
        if n != 1.5 {
            return Err(self.err(
                "contact.stiffness_from",
                from,
                format!("Hertz contact has exponent 1.5, not {n}"),
            ));
        }
        let hz = self.hertz(h.get_ref())?;
        let kv = hz.stiffness();
        if !(lo..=hi).contains(&kv) {
            return Err(self.err(
                "contact.hertz",
                h,
                format!("gives k = {kv:e} N/m^1.5, outside [{lo}, {hi:e}]"),
            ));
        }
        Ok(kv)
    }

    /// `[contact.hertz]`.
    fn hertz(&self, h: &RawHertz) -> Result<crate::dynamics::HertzContact, IoError> {
        let modulus = |key: &str, v: &Num| self.num(key, v, 1e5, 1e13, false, false);
        let poisson = |key: &str, v: &Num| self.num(key, v, 0.0, 0.5, false, true);
        let radius = |key: &str, v: &Num| self.num(key, v, 1e-6, 100.0, false, false);
        Ok(crate::dynamics::HertzContact {
            youngs_modulus_1_pa: modulus(
                "contact.hertz.youngs_modulus_1_pa",
                &h.youngs_modulus_1_pa,
            )?,
            poisson_ratio_1: poisson("contact.hertz.poisson_ratio_1", &h.poisson_ratio_1)?,
            radius_1_m: radius("contact.hertz.radius_1_m", &h.radius_1_m)?,
            youngs_modulus_2_pa: modulus(
                "contact.hertz.youngs_modulus_2_pa",
                &h.youngs_modulus_2_pa,
            )?,
            poisson_ratio_2: poisson("contact.hertz.poisson_ratio_2", &h.poisson_ratio_2)?,
            radius_2_m: h
                .radius_2_m
                .as_ref()
                .map(|v| radius("contact.hertz.radius_2_m", v))
                .transpose()?,
        })
    }

    /// `[inertia]`.
    fn inertia(&self, i: &RawInertia) -> Result<Inertia, IoError> {
        let m = i.mandrel_kg_m2.get_ref();
        if m.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
            return Err(self.err(
                "inertia.mandrel_kg_m2",
                &i.mandrel_kg_m2,
                "expected three positive inertias [A, B, C]".into(),
            ));
        }
        Ok(Inertia {
            jz: self.positive("inertia.jz_kg_m2", &i.jz_kg_m2)?,
            mandrel: *m,
        })
    }

    /// `[instrument]`: the stated noise per axis, each in (0, 3600] arcsec.
    fn instrument(&self, raw: &Option<RawInstrument>) -> Result<Option<[f64; 3]>, IoError> {
        let Some(i) = raw else { return Ok(None) };
        let v = &i.noise_arcsec;
        let n = *v.get_ref();
        if let Some(bad) = n
            .iter()
            .find(|x| !(x.is_finite() && **x > 0.0 && **x <= 3600.0))
        {
            return Err(self.err(
                "instrument.noise_arcsec",
                v,
                format!("{bad} is out of range (each of [yaw, roll, pitch] must be in (0, 3600] arcsec)"),
            ));
        }
        Ok(Some(n.map(crate::model::arcsec_to_rad)))
    }

    /// `[rig] reference`: `"rig"` (default) or `"instrument"`.
    fn reference(&self, raw: &RawRig) -> Result<crate::terms::Reference, IoError> {
        let Some(v) = &raw.reference else {
            return Ok(Default::default());
        };
        v.get_ref().parse().map_err(|e: crate::names::UnknownName| {
            let (line, column) = line_col(self.text, v.span().start);
            IoError::Syntax {
                path: self.path.to_path_buf(),
                line,
                column,
                message: format!("`rig.reference`: {e}"),
            }
        })
    }

    /// `[rig]` with the sections that describe the rig.
    fn rig(&self, raw: &RawProblem) -> Result<Rig, IoError> {
        let tolerance_arcsec = self.num(
            "rig.nonorthogonality_tolerance_arcsec",
            &raw.rig.nonorthogonality_tolerance_arcsec,
            0.0,
            3600.0,
            false,
            false,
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

/// The text as raw sections, or the TOML error at its line and column.
fn deserialize(path: &Path, text: &str) -> Result<RawProblem, IoError> {
    toml::from_str(text).map_err(|e| {
        let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
        IoError::Syntax {
            path: path.to_path_buf(),
            line,
            column,
            message: e.message().trim().to_string(),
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
    /// assert!(e.starts_with("rig.toml:") && e.contains("`friction.mu`"), "{e}");
    /// ```
    pub fn parse(path: &Path, text: &str) -> Result<Problem, IoError> {
        let raw = deserialize(path, text)?;
        let c = Checker { path, text };
        let rig = c.rig(&raw)?;
        let compensation = c.section("compensation", &raw.compensation, |v| v.validate())?;
        let capture = c.section("capture", &raw.capture, |v| v.validate())?;
        let instrument_noise = c.instrument(&raw.instrument)?;
        let reference = c.reference(&raw.rig)?;
        let plan = c.section("plan", &raw.plan, |v| v.validate())?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut notes = Vec::new();
        let mut table =
            |key: &str, p: Option<String>| p.map(|p| paper_table(path, base, key, &p, &mut notes));
        let table2 = table("table2", raw.paper.table2);
        let table3 = table("table3", raw.paper.table3);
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
        assert!(e.starts_with(&format!("p.toml:{line}:13:")), "{e}");
        assert!(
            e.contains("unknown reference `cube` (expected rig, instrument)"),
            "{e}"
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
        assert!(e.contains(&format!("p.toml:{line}: `friction.mu`")), "{e}");
        assert!(e.contains("allowed [0, 2]"), "{e}");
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
            e.contains("`compensation`")
                && e.contains("offset_limit_deg = -0.5 must be within [0.000001, 5]"),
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
    fn a_refused_setting_names_its_own_line() {
        for (old, new, key) in [
            (
                "offset_limit_deg = 0.5",
                "offset_limit_deg = -0.5",
                "compensation",
            ),
            ("rtol = 1e-8", "rtol = -1.0", "capture"),
        ] {
            let t = paper_text().replace(old, new);
            let line = t.lines().position(|l| l.starts_with(new)).unwrap() + 1;
            let e = parse(&t).unwrap_err();
            let IoError::Value {
                line: got, key: k, ..
            } = &e
            else {
                panic!("{e}");
            };
            assert_eq!((*got, k.as_str()), (line, key), "{e}");
        }
    }

    #[test]
    fn section_takes_any_displayable_error() {
        #[derive(Debug)]
        struct Refused;
        impl std::fmt::Display for Refused {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("not this one")
            }
        }
        let text = "[capture]\nrtol = 1.0\n";
        let c = Checker {
            path: Path::new("s.toml"),
            text,
        };
        #[derive(Deserialize)]
        struct Raw {
            capture: Option<Spanned<CaptureSettings>>,
        }
        let raw: Raw = toml::from_str(text).unwrap();
        let e = c
            .section("capture", &raw.capture, |_| Err(Refused))
            .unwrap_err();
        // No key named: the section's line.
        assert_eq!(e.to_string(), "s.toml:1: `capture`: not this one");
        let e = c
            .section("capture", &raw.capture, |_| {
                Err(String::from("capture.rtol is wrong"))
            })
            .unwrap_err();
        assert_eq!(e.to_string(), "s.toml:2: `capture`: capture.rtol is wrong");
        let none: Option<Spanned<CaptureSettings>> = None;
        assert_eq!(
            c.section("capture", &none, |_| Err(Refused)).unwrap(),
            CaptureSettings::default()
        );
    }
}
