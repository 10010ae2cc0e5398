//! `calibrate` and `Calibration`: the fit `dockcal calibrate` runs, and its
//! `calibration.json` (the same text, read and written by the library's `io`).

use crate::errors::{bad, calibration, input, pipeline};
use crate::log::Log;
use dockcal::calibrate::{CalibrationSettings, Loss};
use dockcal::io::output::OutputSet;
use dockcal::io::provenance::{Provenance, RunInput};
use dockcal::io::results::CalibrationFile;
use dockcal::io::Problem;
use dockcal::model::{arcsec_to_rad, ModelKind};
use dockcal::settings::Validate;
use dockcal::terms::{Term, TermChoice, TermUnit};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A calibration: the report and its provenance, as in `calibration.json`.
#[pyclass(module = "dockcal._native", frozen)]
pub struct Calibration {
    pub file: CalibrationFile,
    /// The file it was read from or last written to (for a table's sidecar).
    pub path: Option<PathBuf>,
}

/// What `calibrate` was given beyond the log: the Python wrapper's keyword arguments, as a dict.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct FitArgs {
    pub terms: Option<String>,
    pub loss: Option<String>,
    pub model: String,
    pub fix: BTreeMap<String, f64>,
    pub noise_arcsec: Option<Vec<f64>>,
    pub outlier_threshold: Option<f64>,
    pub max_iterations: u64,
    pub residuals: bool,
}

/// The noise: one value for the three axes or yaw, roll, pitch (arcsec in, rad out).
fn noise(v: &[f64]) -> PyResult<[f64; 3]> {
    let n = match *v {
        [a] => [a; 3],
        [a, b, c] => [a, b, c],
        _ => {
            return Err(bad(
                "noise_arcsec: expected one value or three (yaw, roll, pitch)",
            ))
        }
    };
    Ok(n.map(arcsec_to_rad))
}

/// A held term's value in its unit (arcsec, ppm for scale terms) in code units.
fn fix_value(t: Term, v: f64) -> PyResult<f64> {
    let (max, why) = t.max_abs();
    let unit = if t.unit() == TermUnit::Ppm {
        "ppm"
    } else {
        "arcsec"
    };
    if !(v.is_finite() && v.abs() <= max) {
        return Err(bad(format!(
            "fix {t}: `{v}` is out of range (allowed |value| <= {max} {unit}: {why})"
        )));
    }
    Ok(t.from_unit(v))
}

/// The fit's settings, as `dockcal calibrate`'s options make them.
pub fn settings(a: &FitArgs, instrument_noise: Option<[f64; 3]>) -> PyResult<CalibrationSettings> {
    let model: ModelKind = a.model.parse().map_err(input)?;
    let loss: Loss = a
        .loss
        .as_deref()
        .unwrap_or("squared")
        .parse()
        .map_err(input)?;
    let terms: TermChoice = match &a.terms {
        Some(t) => t.parse().map_err(input)?,
        None => TermChoice::default(),
    };
    let mut s = CalibrationSettings {
        model,
        loss,
        max_iterations: a.max_iterations,
        outlier_threshold: a.outlier_threshold,
        instrument_noise: a
            .noise_arcsec
            .as_deref()
            .map(noise)
            .transpose()?
            .or(instrument_noise),
        keep_residuals: a.residuals,
        terms,
        ..Default::default()
    };
    for (name, &v) in &a.fix {
        let t: Term = name
            .trim()
            .parse()
            .map_err(|e| bad(format!("fix {name}: {e}")))?;
        s.fix_term(t, fix_value(t, v)?).map_err(input)?;
    }
    if model == ModelKind::Closed
        && (s.terms != TermChoice::default() || s.fixed_extra.iter().any(Option::is_some))
    {
        return Err(bad(format!(
            "model closed fits the paper's five terms only; terms {} (or a fixed mount, target or scale term) need model exact",
            s.terms
        )));
    }
    s.validate().map_err(input)?;
    Ok(s)
}

/// Fits `log` as `dockcal calibrate` does; the provenance names the command `what`.
pub fn fit(
    py: Python<'_>,
    log: &Log,
    problem: Option<&Problem>,
    a: &FitArgs,
    what: &str,
) -> PyResult<Calibration> {
    let s = settings(a, problem.and_then(|p| p.instrument_noise))?;
    let name = log
        .path
        .as_ref()
        .map_or("the arrays".to_string(), |p| p.display().to_string());
    let rep =
        py.detach(|| dockcal::pipeline::calibrate(&log.rows, &s, &mut dockcal::pipeline::Quiet));
    let mut rep = rep.map_err(|e| pipeline(e, &format!("calibrating {name}: ")))?;
    rep.source_log = log.path.as_ref().map(|p| p.display().to_string());
    if !log.skipped.is_empty() {
        rep.warnings
            .push(format!("{} bad rows were skipped", log.skipped.len()));
    }
    if let (Some(t), Some(p)) = (rep.terms.as_mut(), problem) {
        t.reference = Some(p.reference);
    }
    if !rep.is_determined() {
        return Err(pipeline(
            dockcal::pipeline::PipelineError::Undetermined(Box::new(rep)),
            "",
        ));
    }
    let reference = problem.map(|p| p.reference).unwrap_or_default();
    rep.refuse_implausible(&name, reference)
        .map_err(|e| calibration(e, ""))?;
    let mut prov = Provenance::new(OutputSet::new().run_id(), what);
    prov.log = log.path.as_deref().map(RunInput::of_file);
    prov.problem = problem.map(|p| RunInput::of_file(&p.path));
    Ok(Calibration {
        file: CalibrationFile {
            report: rep,
            provenance: Some(prov),
        },
        path: None,
    })
}

/// Loads a problem file (or a built-in name such as `paper-rig`).
pub fn load_problem(py: Python<'_>, p: &Path) -> PyResult<Problem> {
    py.detach(|| Problem::load(p)).map_err(input)
}

/// Fits a log as `dockcal calibrate` does (its defaults: the paper's terms with score
/// tests of the others, the squared loss, the exact model). `fit` holds the options
/// (`terms`, `loss`, `model`, `fix` in the terms' units: arcsec, ppm for scale terms,
/// `noise_arcsec`, `outlier_threshold`, `max_iterations`, `residuals`); `problem` gives
/// the `[instrument]` noise.
#[pyfunction]
#[pyo3(signature = (log, problem, fit))]
pub fn calibrate(
    py: Python<'_>,
    log: &Log,
    problem: Option<PathBuf>,
    fit: FitArgs,
) -> PyResult<Calibration> {
    let problem = problem.map(|p| load_problem(py, &p)).transpose()?;
    self::fit(py, log, problem.as_ref(), &fit, "dockcal-python calibrate")
}

/// Every term's (name, unit, scale from code units to it) in the covariance's order.
fn term_units(terms: &[Term]) -> Vec<(String, &'static str, f64)> {
    terms
        .iter()
        .map(|t| {
            let u = if t.unit() == TermUnit::Ppm {
                "ppm"
            } else {
                "arcsec"
            };
            (t.to_string(), u, t.to_unit(1.0))
        })
        .collect()
}

/// (term names, their units, the covariance matrix in them).
type Covariance<'py> = (Vec<String>, Vec<&'static str>, Bound<'py, PyArray2<f64>>);

#[pymethods]
impl Calibration {
    /// The text of `calibration.json`, as `dockcal calibrate` writes it.
    fn to_json(&self) -> String {
        self.file.to_json()
    }

    /// A calibration from the text of `calibration.json` (checked as the CLI reads it;
    /// `path` names it in errors).
    #[staticmethod]
    #[pyo3(signature = (text, path=None))]
    fn from_json(text: &str, path: Option<PathBuf>) -> PyResult<Calibration> {
        let p = path
            .clone()
            .unwrap_or_else(|| PathBuf::from("calibration.json"));
        let file = CalibrationFile::from_text(&p, text).map_err(input)?;
        Ok(Calibration { file, path })
    }

    /// Reads `calibration.json`.
    #[staticmethod]
    fn read(path: PathBuf) -> PyResult<Calibration> {
        let file = CalibrationFile::read(&path).map_err(input)?;
        Ok(Calibration {
            file,
            path: Some(path),
        })
    }

    /// The estimates as in the JSON's `parameters` (value and 1σ in arcsec, ppm for scale terms).
    fn parameters_json(&self) -> String {
        serde_json::to_string(&self.file.report.parameters).expect("parameters serialise")
    }

    /// (term names, units, covariance) of every fitted term: the matrix in the terms'
    /// units (arcsec², ppm², arcsec·ppm); zero rows and columns for fixed terms.
    fn covariance<'py>(&self, py: Python<'py>) -> PyResult<Covariance<'py>> {
        let c =
            dockcal::pipeline::term_covariance(&self.file.report).map_err(|e| pipeline(e, ""))?;
        let u = term_units(&c.terms);
        let m: Vec<Vec<f64>> = c
            .cov
            .iter()
            .enumerate()
            .map(|(i, r)| {
                r.iter()
                    .enumerate()
                    .map(|(j, v)| v * u[i].2 * u[j].2)
                    .collect()
            })
            .collect();
        let a = PyArray2::from_vec2(py, &m).map_err(|e| bad(e.to_string()))?;
        Ok((
            u.iter().map(|x| x.0.clone()).collect(),
            u.iter().map(|x| x.1).collect(),
            a,
        ))
    }

    /// The per-row residuals as columns named as in `dockcal calibrate --residuals`.
    fn residual_columns<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = &self.file.report.residuals;
        let d = PyDict::new(py);
        d.set_item(
            "line",
            PyArray1::from_vec(py, r.iter().map(|x| x.line as u64).collect()),
        )?;
        let names = dockcal::io::residuals::RESIDUALS_HEADER.split(',').skip(1);
        let mut names = names.map(str::to_string);
        for k in 0..3 {
            let v: Vec<f64> = r.iter().map(|x| x.cmd.to_deg()[k]).collect();
            d.set_item(names.next(), PyArray1::from_vec(py, v))?;
        }
        type Get = fn(&dockcal::calibrate::ResidualRow) -> [f64; 3];
        let fields: [Get; 3] = [|x| x.residual_arcsec, |x| x.studentized, |x| x.weight];
        for f in fields {
            for k in 0..3 {
                d.set_item(
                    names.next(),
                    PyArray1::from_vec(py, r.iter().map(|x| f(x)[k]).collect()),
                )?;
            }
        }
        for k in 0..3 {
            d.set_item(
                names.next(),
                PyArray1::from_vec(py, r.iter().map(|x| x.outlier[k]).collect()),
            )?;
        }
        Ok(d)
    }

    /// The calibration's warnings, in plain words.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.file.report.warnings.clone()
    }

    /// The file the calibration was read from or written to.
    #[getter]
    fn path(&self) -> Option<String> {
        self.path.as_ref().map(|p| p.display().to_string())
    }

    /// Writes `calibration.json` (all or nothing; never over an input of the set).
    fn write(&self, path: PathBuf) -> PyResult<Calibration> {
        let mut set = OutputSet::new();
        // The log and problem the calibration was made from are inputs of the set:
        // never written over (the CLI's rule).
        let prov = self.file.provenance.as_ref();
        let made_from = prov
            .into_iter()
            .flat_map(|p| [p.log.as_ref(), p.problem.as_ref()])
            .flatten()
            .map(|i| i.path.clone())
            .chain(self.file.report.source_log.clone())
            .filter(|p| !p.starts_with("builtin:") && p != "-");
        for p in made_from {
            set.input(std::path::Path::new(&p)).map_err(input)?;
        }
        set.declare(&path).map_err(input)?;
        set.stage(&path, self.file.to_json().into_bytes())
            .map_err(input)?;
        set.commit().map_err(input)?;
        Ok(Calibration {
            file: self.file.clone(),
            path: Some(path),
        })
    }

    fn __repr__(&self) -> String {
        let r = &self.file.report;
        format!(
            "Calibration({} rows, loss {}, model {}, status {})",
            r.n_rows, r.loss, r.model, r.status
        )
    }
}
