//! `compensate`, `Table` and `verify`: the controller's table `dockcal compensate`
//! makes and writes, and `dockcal verify`'s report.

use crate::cal::{load_problem, Calibration};
use crate::errors::{bad, input, pipeline};
use dockcal::compensate::verify::{check_measured, verify_terms};
use dockcal::compensate::{CompensationSettings, CompensationTable, Objective};
use dockcal::io::log::{read_log, LogOptions};
use dockcal::io::output::OutputSet;
use dockcal::io::provenance::{Provenance, RunInput};
use dockcal::io::results::VerifyFile;
use dockcal::io::sidecar::{
    CalibrationSummary, SidecarTerms, TableSidecar, VerifiedBounds, VerifyReport,
};
use dockcal::io::table::{check_table, TableFiles};
use dockcal::io::Problem;
use dockcal::model::JointAngles;
use dockcal::pipeline::TableArtifacts;
use dockcal::settings::Validate;
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};

/// A compensation table with its baseline and verification (`dockcal compensate`'s result).
#[pyclass(module = "dockcal._native", frozen)]
pub struct Table {
    pub t: TableArtifacts,
    pub cal: Calibration,
    pub problem: Problem,
}

/// The compensation settings: the problem file's, overridden as `compensate`'s options do.
pub fn comp_settings(
    p: &Problem,
    objective: Option<&str>,
    grid_spacing_deg: Option<f64>,
    allow_worse: bool,
) -> PyResult<CompensationSettings> {
    let mut s = p.compensation.clone();
    if let Some(o) = objective {
        s.objective = o.parse::<Objective>().map_err(input)?;
    }
    if let Some(g) = grid_spacing_deg {
        s.grid_spacing_deg = g;
    }
    s.allow_worse |= allow_worse;
    s.validate().map_err(input)?;
    s.check_size(&p.rig.envelope).map_err(input)?;
    Ok(s)
}

/// The table of a determined calibration.
pub fn make_table(
    py: Python<'_>,
    cal: &Calibration,
    problem: Problem,
    s: &CompensationSettings,
) -> PyResult<Table> {
    let rep = &cal.file.report;
    let t = py
        .detach(|| dockcal::pipeline::compensate(rep, &problem, s, &mut dockcal::pipeline::Quiet));
    let t = t.map_err(|e| pipeline(e, "compensating: "))?;
    let cal = Calibration {
        file: cal.file.clone(),
        path: cal.path.clone(),
    };
    Ok(Table { t, cal, problem })
}

/// Makes the table of a calibration as `dockcal compensate` does: Clarabel's minimax
/// offsets over the problem's envelope, the Newton baseline, the verification with its
/// 95 % bounds over the calibration's uncertainty. The options override the problem file's
/// `[compensation]` (`objective`: "axis" or "angle"; the node spacing in degrees).
#[pyfunction]
#[pyo3(signature = (cal, problem=PathBuf::from("paper-rig"), objective=None, grid_spacing_deg=None, allow_worse=false))]
pub fn compensate(
    py: Python<'_>,
    cal: &Calibration,
    problem: PathBuf,
    objective: Option<String>,
    grid_spacing_deg: Option<f64>,
    allow_worse: bool,
) -> PyResult<Table> {
    if !cal.file.report.is_determined() {
        return Err(bad(
            "the calibration is undetermined; it cannot be compensated",
        ));
    }
    let problem = load_problem(py, &problem)?;
    let s = comp_settings(
        &problem,
        objective.as_deref(),
        grid_spacing_deg,
        allow_worse,
    )?;
    make_table(py, cal, problem, &s)
}

/// Angles (deg) from three arrays of one length.
fn poses(a: &[PyReadonlyArray1<'_, f64>; 3]) -> PyResult<Vec<JointAngles>> {
    let names = ["psi_deg", "theta_deg", "phi_deg"];
    let mut s: [&[f64]; 3] = [&[]; 3];
    for k in 0..3 {
        s[k] = a[k]
            .as_slice()
            .map_err(|_| bad(format!("{}: expected a contiguous float64 array", names[k])))?;
        if s[k].len() != s[0].len() {
            return Err(bad(format!(
                "{}: {} values, expected {} (as psi_deg)",
                names[k],
                s[k].len(),
                s[0].len()
            )));
        }
    }
    (0..s[0].len())
        .map(|i| {
            let j = JointAngles::from_deg(s[0][i], s[1][i], s[2][i]);
            j.check_domain()
                .map_err(|e| bad(format!("pose [{i}]: {e}")))?;
            Ok(j)
        })
        .collect()
}

/// The sidecar `dockcal compensate` writes beside the table `out`.
fn sidecar(t: &Table, out: &Path, cal_path: &Path) -> TableSidecar {
    let file = out.file_name().map(|n| n.to_string_lossy().into_owned());
    let rep = &t.cal.file.report;
    let summary = CalibrationSummary::of(cal_path, rep);
    let a = &t.t;
    let mut s = TableSidecar::new(
        &file.unwrap_or_default(),
        &a.compensation,
        &a.baseline,
        summary,
        &a.verification,
        &t.problem.rig.joint_range,
    );
    s.terms = Some(SidecarTerms::of(&rep.parameters, t.problem.reference));
    s
}

#[pymethods]
impl Table {
    /// The offsets per node (deg) with the nodes: `psi_nodes_deg`, `theta_nodes_deg` (and
    /// `phi_nodes_deg` of a 3-D table) the grid's vectors; `psi_deg`, `theta_deg`
    /// (`phi_deg`), `dpsi_deg`, `dtheta_deg`, `dphi_deg` one value per node, in the CSV's order;
    /// and the φ table's `phi_table_phi_deg`, `phi_table_dphi_deg` when it has one.
    fn offsets<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let table = &self.t.compensation.table;
        let deg = |v: &[f64]| PyArray1::from_vec(py, v.iter().map(|x| x.to_degrees()).collect());
        let d = PyDict::new(py);
        d.set_item("psi_nodes_deg", deg(table.grid().xs()))?;
        d.set_item("theta_nodes_deg", deg(table.grid().ys()))?;
        if let Some(f) = table.phi_nodes() {
            d.set_item("phi_nodes_deg", deg(f))?;
        }
        let nodes = table.nodes();
        d.set_item(
            "psi_deg",
            deg(&nodes.iter().map(|n| n.0).collect::<Vec<_>>()),
        )?;
        d.set_item(
            "theta_deg",
            deg(&nodes.iter().map(|n| n.1).collect::<Vec<_>>()),
        )?;
        if table.is_3d() {
            d.set_item(
                "phi_deg",
                deg(&nodes.iter().map(|n| n.2.unwrap_or(0.0)).collect::<Vec<_>>()),
            )?;
        }
        for (k, name) in ["dpsi_deg", "dtheta_deg", "dphi_deg"].iter().enumerate() {
            d.set_item(
                name,
                deg(&table.offsets().iter().map(|o| o[k]).collect::<Vec<_>>()),
            )?;
        }
        if let Some(p) = table.phi_table() {
            d.set_item("phi_table_phi_deg", deg(p.nodes()))?;
            d.set_item("phi_table_dphi_deg", deg(p.values()))?;
        }
        Ok(d)
    }

    /// The commands (deg) for desired setpoints (deg), vectorised: desired + the table's
    /// interpolated offset, as the controller computes it.
    fn command<'py>(
        &self,
        py: Python<'py>,
        psi_deg: PyReadonlyArray1<'py, f64>,
        theta_deg: PyReadonlyArray1<'py, f64>,
        phi_deg: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<crate::Arrays3<'py>> {
        let p = poses(&[psi_deg, theta_deg, phi_deg])?;
        let table: &CompensationTable = &self.t.compensation.table;
        let c: Vec<[f64; 3]> = py.detach(|| p.iter().map(|d| table.command(d).to_deg()).collect());
        let col = |k: usize| PyArray1::from_vec(py, c.iter().map(|x| x[k]).collect());
        Ok((col(0), col(1), col(2)))
    }

    /// The verification as in the sidecar's `verification` (model-only figures and the
    /// 95 % bounds over the calibration's uncertainty), as JSON text.
    fn verification_json(&self) -> String {
        serde_json::to_string(&VerifiedBounds::from(&self.t.verification))
            .expect("verification serialises")
    }

    /// Whether the table is 3-D (ψ, θ, φ).
    #[getter]
    fn is_3d(&self) -> bool {
        self.t.compensation.table.is_3d()
    }

    /// The calibration the table was made from.
    #[getter]
    fn calibration(&self) -> Calibration {
        Calibration {
            file: self.cal.file.clone(),
            path: self.cal.path.clone(),
        }
    }

    /// Writes the file set `dockcal compensate` writes: the table (CSV), its sidecar
    /// (.json), its φ table (.phi.csv, for a (ψ, θ) table) and with `c_header` the C
    /// header (.h), all or none. `calibration_path` is the calibration file the sidecar
    /// names (default: the one the calibration was read from or written to). Returns the paths.
    #[pyo3(signature = (path, calibration_path=None, c_header=false))]
    fn write(
        &self,
        path: PathBuf,
        calibration_path: Option<PathBuf>,
        c_header: bool,
    ) -> PyResult<Vec<String>> {
        let cal_path = calibration_path
            .or_else(|| self.cal.path.clone())
            .unwrap_or_else(|| PathBuf::from("(in memory: dockcal Python)"));
        let files = TableFiles {
            path: &path,
            made_by: "dockcal-python compensate",
            calibration: &cal_path,
            c_header,
        };
        let mut set = OutputSet::new();
        set.input(&cal_path).map_err(input)?;
        files.declare(&mut set).map_err(input)?;
        let side = sidecar(self, &path, &cal_path);
        files
            .stage(
                &mut set,
                &self.t.compensation.table,
                &self.t.predicted,
                &side,
            )
            .map_err(input)?;
        let wrote = set.commit().map_err(input)?;
        Ok(wrote.iter().map(|p| p.display().to_string()).collect())
    }

    fn __repr__(&self) -> String {
        let g = self.t.compensation.table.grid();
        format!(
            "Table({} x {} nodes{})",
            g.xs().len(),
            g.ys().len(),
            if self.is_3d() { ", 3-D" } else { "" }
        )
    }
}

/// `dockcal verify`: the table file `table` verified against the calibration over the
/// problem's envelope (and with `log`, a log measured with the table, checked); returns
/// the text of `verify.json`.
#[pyfunction]
#[pyo3(signature = (table, cal, problem=PathBuf::from("paper-rig"), log=None))]
pub fn verify(
    py: Python<'_>,
    table: PathBuf,
    cal: &Calibration,
    problem: PathBuf,
    log: Option<PathBuf>,
) -> PyResult<String> {
    let problem = load_problem(py, &problem)?;
    let (t, _) = check_table(&table).map_err(input)?;
    let rep = &cal.file.report;
    if !rep.is_determined() {
        return Err(bad(
            "the calibration is undetermined; it cannot be compensated",
        ));
    }
    problem.compensation.validate().map_err(input)?;
    let vs = problem
        .compensation
        .clone()
        .for_calibration(&rep.parameters, problem.reference)
        .verify_settings();
    let cov = dockcal::pipeline::term_covariance(rep).map_err(|e| pipeline(e, ""))?;
    let v = py
        .detach(|| {
            verify_terms(
                &t,
                &rep.params,
                Some(&cov),
                &problem.rig.envelope,
                &problem.rig.joint_range,
                &vs,
            )
        })
        .map_err(|e| {
            crate::errors::compensation(
                e,
                &format!("{}: cannot verify this table: ", table.display()),
            )
        })?;
    let cal_name = cal
        .path
        .as_ref()
        .map_or("(in memory: dockcal Python)".to_string(), |p| {
            p.display().to_string()
        });
    let mut report = VerifyReport {
        table: table.display().to_string(),
        calibration: cal_name,
        model: VerifiedBounds::from(&v),
        measured: None,
    };
    if let Some(l) = &log {
        let rows = read_log(l, LogOptions::default()).map_err(input)?;
        report.measured = Some(check_measured(&t, &vs.error_model(&rep.params), &rows.rows));
    }
    let mut prov = Provenance::new(OutputSet::new().run_id(), "dockcal-python verify");
    prov.log = cal.file.provenance.as_ref().and_then(|p| p.log.clone());
    prov.problem = Some(RunInput::of_file(&problem.path));
    prov.calibration = cal.path.as_deref().map(RunInput::of_file);
    prov.table = Some(RunInput::of_file(&table));
    prov.measured_log = log.as_deref().map(RunInput::of_file);
    Ok(VerifyFile {
        report,
        provenance: Some(prov),
    }
    .to_json())
}
