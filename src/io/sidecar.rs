//! The JSON sidecar of a compensation table: what a controller engineer
//! needs to load the table safely (its axes, units, conventions and limits),
//! and where it came from (the calibration, the solver, the verification).
//!
//! Every part is a typed struct. Where the sidecars written so far held
//! objects built as JSON values, the fields are in alphabetical order, so
//! that the keys come out as they did. The files are read and written by
//! [`super::table`]; the types come from the stage ([`crate::compensate`]).

use super::table::{PREDICTED_COLUMNS, TABLE_3D_COLUMNS, TABLE_COLUMNS};
use crate::compensate::table::{decimal_deg, CompensationTable, TableLimits};
use crate::compensate::verify::{AxisStats, Binding, MeasuredCheck, Verification, Worse};
use crate::compensate::{Baseline, CompensateError, Compensation, Objective, SolveRecord};
use crate::model::{Joint, ModelKind};
use crate::rig::{CalibrationStatus, Interval, JointBox, Parameters};
use crate::terms::{Reference, Term, TermFamily};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How offsets between nodes are found (the sidecar's `interpolation`).
pub const INTERPOLATION: &str =
    "bilinear in (psi, theta) between the nodes; clamped to the nearest edge outside the grid";
/// How an offset is applied (the sidecar's `sign_convention`).
pub const SIGN_CONVENTION: &str = "command = desired + offset, per joint";
/// Why φ is not a grid axis (the sidecar's `phi`).
pub const PHI_NOTE: &str = "the commanded phi is phi + dphi(psi, theta) + dphi(phi): dphi(psi, theta) is this table's dphi_deg column, dphi(phi) the phi table (phi_table): under the model yaw and roll do not depend on phi and pitch only shifts with it";

/// How offsets between the nodes of a 3-D table are found (its sidecar's `interpolation`).
pub const INTERPOLATION_3D: &str =
    "trilinear in (psi, theta, phi) between the nodes; clamped to the nearest edge outside the grid";
/// Why φ is a grid axis of a 3-D table (its sidecar's `phi`).
pub const PHI_NOTE_3D: &str = "phi is a grid axis: the instrument's mounting is a rig error under reference = \"instrument\" and makes yaw and roll depend on phi, so the offsets (dpsi, dtheta, dphi) are tabled over (psi, theta, phi); there is no phi table";

crate::named_enum! {
    /// Which table a sidecar describes (its `kind`; absent in the sidecars of (ψ, θ)
    /// tables, written before 3-D tables, and still so).
    pub enum TableKind ("table kind") {
        /// Offsets over (ψ, θ), bilinear, with the φ table `TABLE.phi.csv`.
        PsiTheta = "psi_theta",
        /// Offsets over (ψ, θ, φ), trilinear: the 3-D table.
        PsiThetaPhi = "psi_theta_phi",
    }
}

/// How the φ table is read: its interpolation rule.
pub const PHI_INTERPOLATION: &str = "dphi(phi) linear in phi between the phi table's nodes, the end value beyond them; added to the bilinear dphi(psi, theta)";

/// The φ table that goes with a table: its file (`TABLE.phi.csv`, header
/// `phi_deg,dphi_deg`), the SHA-256 of its bytes, its rule and nodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SidecarPhiTable {
    /// The file name.
    pub file: String,
    /// SHA-256 of the file's bytes (hex).
    pub sha256: String,
    /// The interpolation rule ([`PHI_INTERPOLATION`]).
    pub interpolation: String,
    /// The φ nodes (deg).
    pub phi_deg: Vec<f64>,
}

/// The JSON sidecar of a table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableSidecar {
    /// The run that wrote the table, its sidecar and C header: the three
    /// carry the same id, and a set whose ids differ is refused. `None` in
    /// sidecars written before run ids.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_id: Option<String>,
    /// The CSV file it describes (its file name).
    pub table: String,
    /// The table's kind: [`TableKind::PsiThetaPhi`] for a 3-D table; absent for a
    /// (ψ, θ) table.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<TableKind>,
    /// Node axes.
    pub grid: SidecarGrid,
    /// Units of every column.
    pub units: BTreeMap<String, String>,
    /// How offsets between nodes are found.
    pub interpolation: String,
    /// How an offset is applied.
    pub sign_convention: String,
    /// Why φ is not a grid axis.
    pub phi: String,
    /// The φ table, for a table that has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi_table: Option<SidecarPhiTable>,
    /// Limits the table was built within.
    pub limits: SidecarLimits,
    /// The calibration it came from.
    pub calibration: CalibrationSummary,
    /// The reference and which of the calibration's terms beyond the paper's
    /// five the table compensates; `None` in sidecars written before them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub terms: Option<SidecarTerms>,
    /// Solver status and figures.
    pub solver: SolverSummary,
    /// Verified bounds.
    pub verified: VerifiedBounds,
}

/// What the desired attitude is referred to, and how the table treats each
/// term of the calibration beyond the paper's five (`docs/MODEL.md` §11.5).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SidecarTerms {
    /// The problem's `[rig] reference`.
    pub reference: Reference,
    /// Rig-error terms the table compensates (the joints' scale errors, and the
    /// instrument's mounting under `reference = "instrument"`, with a 3-D table), with
    /// the paper's five.
    #[serde(default)]
    pub compensated: Vec<Term>,
    /// Measurement-chain terms under the reference: estimated and removed by
    /// the calibration, not compensated.
    #[serde(default)]
    pub measurement_chain: Vec<Term>,
    /// Rig-error terms the table leaves in (none since the 3-D table: kept so that
    /// sidecars that list some still read).
    #[serde(default)]
    pub not_compensated: Vec<Term>,
}

impl SidecarTerms {
    /// How the table made from `parameters` treats their nonzero terms beyond
    /// the paper's five under `reference`.
    ///
    /// ```
    /// use dockcal::io::sidecar::SidecarTerms;
    /// use dockcal::rig::{ParamEstimate, Parameters, TermEstimate};
    /// use dockcal::terms::{Reference, Term};
    /// let mut p = Parameters::from_fn(|_| ParamEstimate { value_arcsec: 1.0, std_arcsec: None, fixed: false });
    /// let e = Some(TermEstimate { value: 20.0, std: None, fixed: false });
    /// p.set_extra(Term::ScaleTheta, e);
    /// p.set_extra(Term::MountX, e);
    /// p.set_extra(Term::TargetY, e);
    /// let t = SidecarTerms::of(&p, Reference::Rig);
    /// assert_eq!(t.compensated, vec![Term::ScaleTheta]);
    /// assert_eq!(t.measurement_chain, vec![Term::MountX, Term::TargetY]);
    /// let t = SidecarTerms::of(&p, Reference::Instrument);
    /// assert_eq!((t.compensated.clone(), t.measurement_chain.clone()), (vec![Term::MountX, Term::ScaleTheta], vec![Term::TargetY]));
    /// assert!(t.not_compensated.is_empty());
    /// assert_eq!(serde_json::from_str::<SidecarTerms>(&serde_json::to_string(&t).unwrap()).unwrap(), t);
    /// ```
    pub fn of(parameters: &Parameters, reference: Reference) -> Self {
        let mut t = SidecarTerms {
            reference,
            compensated: Vec::new(),
            measurement_chain: Vec::new(),
            not_compensated: Vec::new(),
        };
        for (term, e) in parameters.extras() {
            if e.value == 0.0 {
                continue;
            }
            let f = term.family();
            if !reference.is_rig_error(f) {
                t.measurement_chain.push(term);
            } else if matches!(f, TermFamily::Scale | TermFamily::Mount) {
                t.compensated.push(term);
            } else {
                t.not_compensated.push(term);
            }
        }
        t
    }
}

/// Node axes of a table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SidecarGrid {
    /// Axis names in order, outermost first.
    pub axes: Vec<Joint>,
    /// ψ nodes (deg).
    pub psi_deg: Vec<f64>,
    /// θ nodes (deg).
    pub theta_deg: Vec<f64>,
    /// φ nodes of a 3-D table (deg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi_deg: Option<Vec<f64>>,
}

/// Limits recorded in the sidecar.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SidecarLimits {
    /// Largest |offset| (deg).
    pub offset_limit_deg: f64,
    /// Largest neighbour difference (deg).
    pub smoothness_limit_deg: f64,
    /// Joint range ψ (deg).
    pub joint_range_psi_deg: [f64; 2],
    /// Joint range θ (deg).
    pub joint_range_theta_deg: [f64; 2],
    /// Joint range φ (deg).
    pub joint_range_phi_deg: [f64; 2],
}

/// The calibration a table was made from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationSummary {
    /// The calibration file.
    pub file: String,
    /// The model fitted.
    pub model: ModelKind,
    /// The estimates ± 1σ.
    pub parameters: Parameters,
    /// The calibration's status.
    pub status: CalibrationStatus,
}

impl CalibrationSummary {
    /// What a table's sidecar records of the calibration `cal`, read from `file`.
    ///
    /// ```
    /// use dockcal::calibrate::{calibrate, CalibrationSettings};
    /// use dockcal::model::{JointAngles, ModelKind, RigParams};
    /// use dockcal::rig::Measurement;
    /// let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    /// let rows: Vec<Measurement> = (0..36).map(|i| {
    ///     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 10.0 * (i % 2) as f64);
    ///     Measurement { line: i + 1, cmd, att: ModelKind::Exact.attitude(&truth, &cmd), sigma: None }
    /// }).collect();
    /// let rep = calibrate(&rows, &CalibrationSettings::default()).unwrap();
    /// let s = dockcal::io::sidecar::CalibrationSummary::of("c.json".as_ref(), &rep);
    /// assert_eq!((s.file.as_str(), s.model, s.status), ("c.json", rep.model, rep.status));
    /// ```
    pub fn of(file: &std::path::Path, cal: &crate::calibrate::CalibrationReport) -> Self {
        CalibrationSummary {
            file: file.display().to_string(),
            model: cal.model,
            parameters: cal.parameters,
            status: cal.status,
        }
    }
}

/// The solver's figures, and the baseline's for comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolverSummary {
    /// The Newton baseline's mean cost (arcsec).
    pub baseline_mean_arcsec: f64,
    /// Where the baseline breaks the limits.
    pub baseline_notes: Vec<String>,
    /// The Newton baseline's worst case (arcsec).
    pub baseline_worst_arcsec: f64,
    /// Whether the worst case converged.
    pub converged: bool,
    /// Mean cost with the table (arcsec).
    pub mean_after_arcsec: f64,
    /// What was minimised.
    pub objective: Objective,
    /// Every solve.
    pub solves: Vec<SolveRecord>,
    /// Worst case with the table (arcsec).
    pub worst_after_arcsec: f64,
    /// Worst case without compensation (arcsec).
    pub worst_before_arcsec: f64,
    /// Worst case after the first stage (arcsec).
    pub worst_first_stage_arcsec: f64,
}

/// The verified bounds of a table: a [`Verification`]'s figures without its per-point errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerifiedBounds {
    /// With the table.
    pub after: AxisStats,
    /// Without the table.
    pub before: AxisStats,
    /// Points where a command sits on the joint range's edge.
    pub binding: Vec<Binding>,
    /// Per axis, the 95 % confidence worst |error| with the table (arcsec): what to
    /// expect on the real rig.
    #[serde(default, with = "crate::names::axes::option")]
    pub confidence95_worst_arcsec: Option<[f64; 3]>,
    /// The same bound without the table (arcsec).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        with = "crate::names::axes::option"
    )]
    pub confidence95_before_arcsec: Option<[f64; 3]>,
    /// Per axis, where the table makes the error worse than none (beyond 0.01″).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        with = "crate::names::axes::option"
    )]
    pub worse: Option<[Worse; 3]>,
    /// Per axis, the worst |error| with the table where the joint range binds (arcsec).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        with = "crate::names::axes::option"
    )]
    pub binding_floor_arcsec: Option<[f64; 3]>,
    /// Largest |offset| in the table (deg).
    pub max_offset_deg: f64,
    /// Largest neighbour difference in the table (deg).
    pub max_step_deg: f64,
    /// Verification points per axis.
    pub points: [usize; 2],
}

/// What `dockcal verify` writes (`verify.json`): the files it read, the bounds the
/// calibrated model predicts, and, with a measured log, the measured check.
///
/// ```
/// use dockcal::compensate::{newton_baseline, verify, VerifySettings};
/// use dockcal::io::sidecar::{VerifiedBounds, VerifyReport};
/// use dockcal::model::{ModelKind, RigParams};
/// let pr = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let nodes = dockcal::compensate::CompensationSettings::default().node_grid(&pr.rig.envelope);
/// let (t, _) = newton_baseline(&rig, ModelKind::Exact, &nodes, &pr.rig.joint_range, &pr.rig.envelope.phi).unwrap();
/// let v = verify(&t, &rig, None, &pr.rig.envelope, &pr.rig.joint_range, &VerifySettings::default()).unwrap();
/// let r = VerifyReport { table: "t.csv".into(), calibration: "c.json".into(), model: VerifiedBounds::from(&v), measured: None };
/// let back: VerifyReport = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
/// assert_eq!(back, r);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerifyReport {
    /// The table verified.
    pub table: String,
    /// The calibration it was verified against.
    pub calibration: String,
    /// What the calibrated model predicts, before and after.
    pub model: VerifiedBounds,
    /// The measured check, with `--log`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured: Option<MeasuredCheck>,
}

impl From<&Verification> for VerifiedBounds {
    fn from(v: &Verification) -> Self {
        Self {
            after: v.after,
            before: v.before,
            binding: v.binding.clone(),
            confidence95_worst_arcsec: v.confidence95_worst_arcsec,
            confidence95_before_arcsec: v.confidence95_before_arcsec,
            worse: Some(v.worse),
            binding_floor_arcsec: Some(v.binding_floor_arcsec),
            max_offset_deg: v.max_offset_deg,
            max_step_deg: v.max_step_deg,
            points: v.points,
        }
    }
}

fn deg2(iv: &Interval) -> [f64; 2] {
    [decimal_deg(iv.lo), decimal_deg(iv.hi)]
}

impl TableSidecar {
    /// The sidecar of a compensation's table, written beside the file `table_file`.
    pub fn new(
        table_file: &str,
        c: &Compensation,
        baseline: &Baseline,
        calibration: CalibrationSummary,
        verification: &Verification,
        joint_range: &JointBox,
    ) -> Self {
        let s = &c.settings;
        let nodes = c.table.grid();
        let d3 = c.table.phi_nodes();
        let columns: &[&str] = if d3.is_some() {
            &TABLE_3D_COLUMNS
        } else {
            &TABLE_COLUMNS
        };
        let units = columns
            .iter()
            .map(|k| (k, "deg"))
            .chain(PREDICTED_COLUMNS.iter().map(|k| (k, "arcsec")))
            .map(|(k, u)| (k.to_string(), u.to_string()))
            .collect();
        Self {
            run_id: None,
            table: table_file.to_string(),
            kind: d3.map(|_| TableKind::PsiThetaPhi),
            grid: SidecarGrid {
                axes: match d3 {
                    Some(_) => Joint::ALL.to_vec(),
                    None => vec![Joint::Psi, Joint::Theta],
                },
                psi_deg: nodes.xs().iter().map(|&v| decimal_deg(v)).collect(),
                theta_deg: nodes.ys().iter().map(|&v| decimal_deg(v)).collect(),
                phi_deg: d3.map(|f| f.iter().map(|&v| decimal_deg(v)).collect()),
            },
            units,
            interpolation: if d3.is_some() {
                INTERPOLATION_3D
            } else {
                INTERPOLATION
            }
            .into(),
            sign_convention: SIGN_CONVENTION.into(),
            phi: if d3.is_some() { PHI_NOTE_3D } else { PHI_NOTE }.into(),
            phi_table: None,
            limits: SidecarLimits {
                offset_limit_deg: s.offset_limit_deg,
                smoothness_limit_deg: s.smoothness_limit_deg,
                joint_range_psi_deg: deg2(&joint_range.psi),
                joint_range_theta_deg: deg2(&joint_range.theta),
                joint_range_phi_deg: deg2(&joint_range.phi),
            },
            calibration,
            terms: None,
            solver: SolverSummary {
                baseline_mean_arcsec: baseline.mean_arcsec,
                baseline_notes: baseline.notes.clone(),
                baseline_worst_arcsec: baseline.worst_arcsec,
                converged: c.converged,
                mean_after_arcsec: c.mean_after_arcsec,
                objective: s.objective,
                solves: c.solves.clone(),
                worst_after_arcsec: c.worst_after_arcsec,
                worst_before_arcsec: c.worst_before_arcsec,
                worst_first_stage_arcsec: c.worst_first_stage_arcsec,
            },
            verified: verification.into(),
        }
    }

    /// Checks a table against the sidecar: the same grid, offsets within the
    /// offset and smoothness limits, commands at the nodes within the ψ and θ
    /// joint ranges. The error's [`CompensateError::sidecar_key`] names the key at fault.
    pub fn check(&self, table: &CompensationTable) -> Result<(), CompensateError> {
        let same = |a: &[f64], b: &[f64]| {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| (x.to_degrees() - y).abs() < 1e-9)
        };
        let g = table.grid();
        let same_phi = match (table.phi_nodes(), &self.grid.phi_deg) {
            (None, None) => true,
            (Some(a), Some(b)) => same(a, b),
            _ => false,
        };
        if !same(g.xs(), &self.grid.psi_deg) || !same(g.ys(), &self.grid.theta_deg) || !same_phi {
            return Err(CompensateError::SidecarGrid);
        }
        table.check_limits(&TableLimits {
            offset_limit: self.limits.offset_limit_deg.to_radians(),
        })?;
        table.check_smoothness(self.limits.smoothness_limit_deg.to_radians())?;
        self.check_phi(table)?;
        self.check_joint_range(table)
    }

    /// The φ table's part of [`TableSidecar::check`]: present when the sidecar names one,
    /// on the recorded nodes, and every command φ + dφ(ψ, θ) + dφ(φ) at the nodes (where
    /// its extremes are) inside the joint range.
    fn check_phi(&self, table: &CompensationTable) -> Result<(), CompensateError> {
        let fail = |m: String| Err(CompensateError::PhiTable { message: m });
        let (recorded, pt) = match (&self.phi_table, table.phi_table()) {
            (None, _) => return Ok(()),
            (Some(_), None) => return fail("named by the sidecar is not with the table".into()),
            (Some(r), Some(p)) => (r, p),
        };
        let same = recorded.phi_deg.len() == pt.nodes().len()
            && pt
                .nodes()
                .iter()
                .zip(&recorded.phi_deg)
                .all(|(x, y)| (x.to_degrees() - y).abs() < 1e-9);
        if !same {
            return fail("has other nodes than the sidecar records".into());
        }
        let r = self.limits.joint_range_phi_deg;
        for (node, ((p, t), o)) in table.grid().nodes().zip(table.offsets()).enumerate() {
            for (&f, &b) in pt.nodes().iter().zip(pt.values()) {
                let d = (f + o[2] + b).to_degrees();
                if d < r[0] - 1e-9 || d > r[1] + 1e-9 {
                    return Err(CompensateError::JointRange {
                        joint: Joint::Phi,
                        command_deg: d,
                        node,
                        node_deg: [p.to_degrees(), t.to_degrees()],
                        phi_deg: None,
                        range_deg: r,
                    });
                }
            }
        }
        Ok(())
    }

    /// Every node's command within the ψ and θ joint ranges, and for a 3-D table (whose
    /// trilinear command has its extremes at the nodes) within the φ range too.
    fn check_joint_range(&self, table: &CompensationTable) -> Result<(), CompensateError> {
        let jr = [
            self.limits.joint_range_psi_deg,
            self.limits.joint_range_theta_deg,
            self.limits.joint_range_phi_deg,
        ];
        for (node, ((p, t, f), o)) in table.nodes().into_iter().zip(table.offsets()).enumerate() {
            let mut joints = vec![(Joint::Psi, p + o[0]), (Joint::Theta, t + o[1])];
            joints.extend(f.map(|f| (Joint::Phi, f + o[2])));
            for (joint, x) in joints {
                let (d, r) = (x.to_degrees(), jr[joint.index()]);
                if d < r[0] - 1e-9 || d > r[1] + 1e-9 {
                    return Err(CompensateError::JointRange {
                        joint,
                        command_deg: d,
                        node,
                        node_deg: [p.to_degrees(), t.to_degrees()],
                        phi_deg: f.map(f64::to_degrees),
                        range_deg: r,
                    });
                }
            }
        }
        Ok(())
    }
}
