//! How much the capture's result depends on each assumption ([`sensitivity`]) and
//! on each reading of the paper's constants ([`readings`]): the tool's own
//! account of the gap between its captures and the paper's Table 2.

use super::{run_groups, CaptureError, CaptureResult, CaptureSettings, FrictionModel};
use crate::rig::Rig;

/// One variation of an assumption for [`sensitivity`], and its effect.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensitivity {
    /// What changed, e.g. "jaw force limit x 2".
    pub assumption: &'static str,
    /// The varied settings.
    pub settings: CaptureSettings,
    /// The largest change of any group's kinematic error per joint (rad).
    pub largest_change: [f64; 3],
}

/// The variations of the model's assumptions that [`sensitivity`] measures:
/// the friction regularisation / 3, the jaw force limit × 2, the initial
/// misalignment × 2, a flank angle β′ of 45°, the integrator tolerance / 100.
///
/// ```
/// let v = dockcal::dynamics::assumption_variants(&Default::default());
/// assert_eq!(v[1].1.jaw_force_limit_n, 100.0);
/// ```
pub fn assumption_variants(s: &CaptureSettings) -> Vec<(&'static str, CaptureSettings)> {
    let with = |f: &dyn Fn(&mut CaptureSettings)| {
        let mut v = s.clone();
        f(&mut v);
        v
    };
    vec![
        (
            "friction regularisation / 3",
            with(&|v| v.friction_regularization_rad_per_s /= 3.0),
        ),
        ("jaw force limit x 2", with(&|v| v.jaw_force_limit_n *= 2.0)),
        (
            "initial misalignment x 2",
            with(&|v| v.initial_misalignment_deg = s.initial_misalignment_deg.map(|x| 2.0 * x)),
        ),
        (
            "flank angle beta' 45 deg",
            with(&|v| v.flank_angle_deg = Some(45.0)),
        ),
        ("integrator tolerance / 100", with(&|v| v.rtol /= 100.0)),
    ]
}

/// How much the groups' kinematic errors depend on each assumption: reruns the
/// groups with each of [`assumption_variants`] and compares with `base`, the
/// captures of the groups with the settings `s`.
///
/// ```no_run
/// let p = dockcal::io::Problem::load(std::path::Path::new("problems/paper-rig.toml")).unwrap();
/// let base = dockcal::dynamics::run_groups(&p.rig, &p.capture, &|| {}).unwrap();
/// let v = dockcal::dynamics::sensitivity(&p.rig, &p.capture, &base).unwrap();
/// assert_eq!(v.len(), 5);
/// ```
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

/// What a set of captures gives, in the terms of the paper's Table 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReadingSummary {
    /// The largest |kinematic error| per joint over the groups (rad).
    pub largest: [f64; 3],
    /// The largest dead band M_ξ/K per contact joint (ψ, θ) over the groups (rad).
    pub largest_dead_band: [f64; 2],
    /// How many groups did not complete.
    pub incomplete: usize,
    /// How many groups.
    pub groups: usize,
}

impl ReadingSummary {
    /// The summary of a set of captures.
    ///
    /// ```
    /// let s = dockcal::dynamics::ReadingSummary::of(&[]);
    /// assert_eq!((s.groups, s.incomplete, s.largest), (0, 0, [0.0; 3]));
    /// ```
    pub fn of(results: &[CaptureResult]) -> Self {
        Self {
            largest: super::largest_errors(results),
            largest_dead_band: std::array::from_fn(|j| {
                results
                    .iter()
                    .filter_map(|g| g.diagnostics.dead_band[j])
                    .fold(0.0, f64::max)
            }),
            incomplete: results.iter().filter(|g| !g.diagnostics.complete()).count(),
            groups: results.len(),
        }
    }
}

/// One reading of the paper's constants for [`readings`], and what it gives.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    /// What is read how, e.g. "k = 1e5 N/m^1.5 (the paper's k in SI)".
    pub label: String,
    /// The rig as read.
    pub rig: Rig,
    /// The settings as read.
    pub settings: CaptureSettings,
    /// What its captures give.
    pub summary: ReadingSummary,
}

/// The settings of the no-stiction and ten-fold jaw force readings.
fn variant_settings(s: &CaptureSettings) -> (CaptureSettings, CaptureSettings) {
    let no_stiction = CaptureSettings {
        friction_model: FrictionModel::NoStiction,
        ..s.clone()
    };
    let force_x10 = CaptureSettings {
        jaw_force_limit_n: (10.0 * s.jaw_force_limit_n).min(1e4),
        ..s.clone()
    };
    (no_stiction, force_x10)
}

/// The readings of the paper's constants [`readings`] runs: label, rig, settings.
///
/// ```
/// let p = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let v = dockcal::dynamics::reading_variants(&p.rig, &p.capture);
/// assert!(v.iter().any(|(l, r, _)| l.contains("SI") && r.contact.stiffness == 1e5));
/// ```
pub fn reading_variants(rig: &Rig, s: &CaptureSettings) -> Vec<(String, Rig, CaptureSettings)> {
    let si = {
        let mut r = rig.clone();
        r.contact.stiffness = 1e5;
        r.contact.exponent = 1.5;
        r
    };
    let rig_with = |base: &Rig, f: &dyn Fn(&mut Rig)| {
        let mut r = base.clone();
        f(&mut r);
        r
    };
    let [a, b, c] = rig.inertia.mandrel;
    let mm = 1e5 * 1000f64.powf(1.5);
    let hertz = super::STEEL_BALL_5MM.stiffness();
    let (no_stiction, force_x10) = variant_settings(s);
    vec![
        ("this problem file".into(), rig.clone(), s.clone()),
        (
            "k = 1e5 N/m^1.5 (the paper's k in SI)".into(),
            si.clone(),
            s.clone(),
        ),
        (
            "  ... and k = 1e6 N/m^1.5".into(),
            rig_with(&si, &|r| r.contact.stiffness = 1e6),
            s.clone(),
        ),
        (
            "  ... and n = 1 (k = 1e5 N/m)".into(),
            rig_with(&si, &|r| r.contact.exponent = 1.0),
            s.clone(),
        ),
        (
            "  ... and mu / 10".into(),
            rig_with(&si, &|r| r.friction.mu /= 10.0),
            s.clone(),
        ),
        (
            "  ... and no stiction (friction only while moving)".into(),
            si.clone(),
            no_stiction.clone(),
        ),
        (
            "  ... and theta carries A (Eq. 16), A <-> B".into(),
            rig_with(&si, &|r| r.inertia.mandrel = [b, a, c]),
            s.clone(),
        ),
        (
            "  ... and jaw force limit x 10".into(),
            si.clone(),
            force_x10,
        ),
        (
            format!("k = 1e5 N/mm^1.5 = {mm:.3e} N/m^1.5"),
            rig_with(rig, &|r| {
                r.contact.stiffness = mm;
                r.contact.exponent = 1.5
            }),
            s.clone(),
        ),
        (
            format!("k = Hertz, steel ball R = 5 mm on flat steel = {hertz:.3e} N/m^1.5"),
            rig_with(rig, &|r| {
                r.contact.stiffness = hertz;
                r.contact.exponent = 1.5
            }),
            s.clone(),
        ),
        (
            "  ... and no stiction".into(),
            rig_with(rig, &|r| {
                r.contact.stiffness = hertz;
                r.contact.exponent = 1.5
            }),
            no_stiction,
        ),
    ]
}

/// Runs the groups under each of [`reading_variants`]: what each reading of the
/// paper's constants gives, for printing beside its Table 2.
///
/// ```no_run
/// let p = dockcal::io::Problem::load(std::path::Path::new("problems/paper-rig.toml")).unwrap();
/// let r = dockcal::dynamics::readings(&p.rig, &p.capture).unwrap();
/// assert!(r[0].summary.groups == 24);
/// ```
pub fn readings(rig: &Rig, s: &CaptureSettings) -> Result<Vec<Reading>, CaptureError> {
    reading_variants(rig, s)
        .into_iter()
        .map(|(label, rig, settings)| {
            let r = run_groups(&rig, &settings, &|| {})?;
            Ok(Reading {
                label,
                summary: ReadingSummary::of(&r),
                rig,
                settings,
            })
        })
        .collect()
}
