//! `simulate`, `plan` and `run`: `dockcal simulate`'s synthetic logs, `dockcal plan`'s
//! design and `dockcal run`'s pipeline (calibrate → compensate → verify).

use crate::cal::{load_problem, settings, Calibration, FitArgs};
use crate::errors::{bad, input, pipeline};
use crate::log::Log;
use crate::table::{comp_settings, Table};
use dockcal::io::output::OutputSet;
use dockcal::io::provenance::{Provenance, RunInput};
use dockcal::io::results::CalibrationFile;
use dockcal::model::{arcsec_to_rad, rad_to_arcsec, JointAngles, RigParams};
use dockcal::plan::{
    grid_poses, plan as make_plan, Criterion, LibraryTerms, PlanReport, PlanRequest,
};
use dockcal::rig::LogRows;
use dockcal::simulate::{PoseSet, SimulationSpec};
use dockcal::terms::{Term, TermSet, TermValues};
use numpy::PyArray1;
use pyo3::prelude::*;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The poses of `dockcal simulate --poses`: grid (n × n), random (n), groups (the problem's).
fn pose_set(poses: &str, n: usize, groups: &[(f64, f64)]) -> PyResult<PoseSet> {
    Ok(match poses {
        "grid" => PoseSet::Grid { n },
        "random" => PoseSet::Random { n },
        "groups" => PoseSet::Groups {
            points: groups.to_vec(),
        },
        other => {
            return Err(bad(format!(
                "poses `{other}`: expected grid, random or groups"
            )))
        }
    })
}

/// The truth: the default rig (the sample log's) with the given terms (arcsec; ppm for scale).
fn truth(spec: &mut SimulationSpec, given: &BTreeMap<String, f64>) -> PyResult<()> {
    let t = spec.truth;
    let mut five = [t.delta1, t.delta2, t.bias_psi, t.bias_theta, t.bias_phi].map(rad_to_arcsec);
    for (name, &v) in given {
        let term: Term = name
            .trim()
            .parse()
            .map_err(|e| bad(format!("truth {name}: {e}")))?;
        match term.param() {
            Some(p) => five[p.index()] = v,
            None => spec.extra_terms[term.index() - 5] = term.from_unit(v),
        }
    }
    spec.truth = RigParams::from_arcsec(five[0], five[1], five[2], five[3], five[4]);
    Ok(())
}

/// A synthetic log of known truth, as `dockcal simulate` makes it (noise and outlier σ in
/// arcsec, per axis or one value; `truth_arcsec`: terms over the default rig, ppm for scale).
/// Returns the log and the rows (from 1) that received outliers.
#[pyfunction]
#[pyo3(signature = (problem=PathBuf::from("paper-rig"), poses="grid".to_string(), n=11, repeats=1,
    noise_arcsec=vec![1.0], outlier_fraction=0.0, outlier_arcsec=60.0, truth_arcsec=None,
    seed=1, with_sigmas=false, model="exact".to_string(), phi_levels=1))]
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    py: Python<'_>,
    problem: PathBuf,
    poses: String,
    n: usize,
    repeats: usize,
    noise_arcsec: Vec<f64>,
    outlier_fraction: f64,
    outlier_arcsec: f64,
    truth_arcsec: Option<BTreeMap<String, f64>>,
    seed: u64,
    with_sigmas: bool,
    model: String,
    phi_levels: usize,
) -> PyResult<(Log, Vec<usize>)> {
    let problem = load_problem(py, &problem)?;
    let noise = match noise_arcsec[..] {
        [a] => [a; 3],
        [a, b, c] => [a, b, c],
        _ => {
            return Err(bad(
                "noise_arcsec: expected one value or three (yaw, roll, pitch)",
            ))
        }
    };
    let mut spec = SimulationSpec {
        poses: pose_set(&poses, n, &problem.rig.groups)?,
        repeats,
        noise: noise.map(arcsec_to_rad),
        outlier_fraction,
        outlier_sigma: arcsec_to_rad(outlier_arcsec),
        model: model.parse().map_err(input)?,
        seed,
        with_sigmas,
        phi_levels,
        ..Default::default()
    };
    truth(&mut spec, &truth_arcsec.unwrap_or_default())?;
    let env = &problem.rig.envelope;
    let log = py
        .detach(|| dockcal::simulate::simulate(&spec, env))
        .map_err(input)?;
    let l = Log {
        rows: LogRows::from(&log.rows[..]),
        path: None,
        warnings: Vec::new(),
        skipped: Vec::new(),
        ignored_columns: Vec::new(),
    };
    Ok((l, log.outlier_rows))
}

/// `dockcal plan`: the poses to measure (deg, in the order of the tour) and the text of
/// its JSON report (predicted σ, efficiencies, rig time). `terms`: "auto" (every family) or
/// a list such as "paper,mount"; `prior`: a calibration to linearise at.
#[pyfunction]
#[pyo3(signature = (problem=PathBuf::from("paper-rig"), poses=24, terms="auto".to_string(),
    criterion="d".to_string(), check_poses=0, repeats=1, prior=None))]
#[allow(clippy::too_many_arguments)]
pub fn plan<'py>(
    py: Python<'py>,
    problem: PathBuf,
    poses: usize,
    terms: String,
    criterion: String,
    check_poses: usize,
    repeats: usize,
    prior: Option<&Calibration>,
) -> PyResult<(crate::Arrays3<'py>, String)> {
    let problem = load_problem(py, &problem)?;
    let set = match terms.trim() {
        "auto" => TermSet::all(),
        t => t.parse::<TermSet>().map_err(input)?,
    };
    let prior = prior.map_or_else(TermValues::default, |c| {
        c.file.report.parameters.term_values()
    });
    let terms = LibraryTerms { set, prior };
    let req = PlanRequest {
        poses,
        criterion: criterion.parse::<Criterion>().map_err(input)?,
        check_poses,
        repeats,
        noise_arcsec: problem
            .instrument_noise
            .map(|n| n.map(rad_to_arcsec))
            .unwrap_or([1.0; 3]),
        ..Default::default()
    };
    let p = py
        .detach(|| make_plan(&terms, &problem.rig.joint_range, &req, &problem.plan))
        .map_err(input)?;
    let groups: Vec<JointAngles> = problem
        .rig
        .groups
        .iter()
        .map(|&(a, b)| JointAngles::new(a, b, 0.0))
        .collect();
    let comparisons = vec![
        (
            "a grid over the envelope".to_string(),
            grid_poses(&problem.rig.envelope, poses),
        ),
        (format!("the paper's {} groups", groups.len()), groups),
    ];
    let report = PlanReport::new(&p, &req, &terms, &comparisons);
    let rows = p.rows();
    let col = |k: usize| PyArray1::from_vec(py, rows.iter().map(|r| r.to_deg()[k]).collect());
    Ok((
        (col(0), col(1), col(2)),
        dockcal::io::poses::plan_json(&report),
    ))
}

/// `dockcal run`'s pipeline on a log: calibrate with the options `fit` (as `calibrate`'s;
/// the wrapper gives `run`'s defaults: the Huber loss, the terms the data support), make
/// the table and verify it. Returns the calibration and the table.
#[pyfunction]
#[pyo3(signature = (log, problem, fit, grid_spacing_deg=None, objective=None))]
pub fn run(
    py: Python<'_>,
    log: &Log,
    problem: PathBuf,
    fit: FitArgs,
    grid_spacing_deg: Option<f64>,
    objective: Option<String>,
) -> PyResult<(Calibration, Table)> {
    let problem = load_problem(py, &problem)?;
    let comp = comp_settings(&problem, objective.as_deref(), grid_spacing_deg, false)?;
    let s = dockcal::pipeline::Settings {
        calibration: settings(&fit, problem.instrument_noise)?,
        compensation: Some(comp),
    };
    let mut prov = Provenance::new(OutputSet::new().run_id(), "dockcal-python run");
    prov.log = log.path.as_deref().map(RunInput::of_file);
    prov.problem = Some(RunInput::of_file(&problem.path));
    let inputs = dockcal::pipeline::Inputs {
        problem: &problem,
        log: &log.rows,
        skipped_rows: log.skipped.len(),
        provenance: prov,
    };
    let name = log
        .path
        .as_ref()
        .map_or("the arrays".to_string(), |p| p.display().to_string());
    let r = py.detach(|| dockcal::pipeline::run(inputs, &s, &mut dockcal::pipeline::Quiet));
    let r = r.map_err(|e| pipeline(e, &format!("calibrating {name}: ")))?;
    let cal = Calibration {
        file: CalibrationFile {
            report: r.calibration,
            provenance: Some(r.provenance),
        },
        path: None,
    };
    let table = Table {
        t: r.table,
        cal: Calibration {
            file: cal.file.clone(),
            path: None,
        },
        problem,
    };

    Ok((cal, table))
}
