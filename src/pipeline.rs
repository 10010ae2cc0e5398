//! The main job as one typed sequence: calibrate → compensate → verify.
//!
//! [`run`] takes what `io` read (the problem, the log's rows) and returns
//! [`RunArtifacts`]: the calibration, the table with its baseline and
//! verification, and the run's provenance. It reads and writes no file:
//! `io` turns files into these inputs and the artifacts back into files, and
//! the binary (`dockcal run`, `calibrate`, `compensate`) formats. Each step is
//! also a function of its own ([`calibrate`], [`compensate`]), so that a folder
//! written step by step goes through the same code as one of `run`.
//!
//! Progress goes to an [`Observer`] ([`Quiet`] for none): the binary's prints
//! the report between the steps and draws its spinners.

use crate::calibrate::{
    Calibration, CalibrationError, CalibrationReport, CalibrationSettings, Loss,
};
use crate::compensate::verify::{verify_terms, TermCovariance};
use crate::compensate::{
    baseline, compensate_observed, predicted_node_errors, Baseline, CompensateError, Compensation,
    CompensationSettings, ErrorModel, SolveRecord, Verification,
};
use crate::io::provenance::Provenance;
use crate::io::Problem;
use crate::rig::LogRows;
use crate::terms::{Term, TermChoice};

/// What can stop the pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The calibration failed.
    #[error(transparent)]
    Calibrate(#[from] CalibrationError),
    /// The log cannot determine the parameters: nothing to compensate. The
    /// report says which directions are undetermined.
    #[error("the log cannot determine the parameters")]
    Undetermined(Box<CalibrationReport>),
    /// The compensation, its baseline or its verification failed.
    #[error(transparent)]
    Compensate(#[from] CompensateError),
    /// The calibration's `terms` section cannot give the covariance of its terms.
    #[error("calibration {key}: {message}")]
    TermCovariance {
        /// The JSON key at fault.
        key: &'static str,
        /// What is wrong with it.
        message: String,
    },
}

/// The pipeline's settings: the calibration's, and the compensation's.
///
/// ```
/// let s = dockcal::pipeline::Settings::default();
/// assert_eq!(s.calibration.loss, dockcal::calibrate::Loss::Huber);
/// assert!(s.calibration.keep_residuals && s.compensation.is_none());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The fit. When its `instrument_noise` is `None`, the problem file's
    /// `[instrument]` noise is used.
    pub calibration: CalibrationSettings,
    /// The table; `None`: the problem file's `[compensation]`.
    pub compensation: Option<CompensationSettings>,
}

impl Default for Settings {
    /// `dockcal run`'s defaults: the Huber loss, the terms the data support
    /// (`auto`), per-row residuals kept (for the residual plot), and the
    /// problem file's compensation settings.
    fn default() -> Self {
        Self {
            calibration: CalibrationSettings {
                loss: Loss::Huber,
                terms: TermChoice::Auto,
                keep_residuals: true,
                ..Default::default()
            },
            compensation: None,
        }
    }
}

/// What the pipeline reports while it works; every method does nothing by default.
pub trait Observer {
    /// A solver stage of the fit ended after `iterations`, at `cost`.
    fn solver_stage(&mut self, _iterations: u64, _cost: f64) {}
    /// The calibration is done (also when it leaves parameters undetermined).
    fn calibrated(&mut self, _report: &CalibrationReport) {}
    /// The compensation (and its verification) starts.
    fn compensating(&mut self) {}
    /// A Clarabel solve of the compensation ended.
    fn solve(&mut self, _record: &SolveRecord) {}
    /// The table is verified.
    fn verified(&mut self) {}
}

/// An observer that reports nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Quiet;

impl Observer for Quiet {}

/// What the pipeline works on: what `io` read, and where it comes from.
#[derive(Debug, Clone)]
pub struct Inputs<'a> {
    /// The problem (rig, envelope, joint range, compensation settings).
    pub problem: &'a Problem,
    /// The log's rows.
    pub log: &'a LogRows,
    /// Rows the reader skipped (`--skip-bad-rows`), for the calibration's warnings.
    pub skipped_rows: usize,
    /// The run's provenance (run id, command line, the log's and problem's hashes);
    /// its log's path becomes the calibration's `source_log`.
    pub provenance: Provenance,
}

/// A table and what was found of it.
#[derive(Debug, Clone)]
pub struct TableArtifacts {
    /// The settings the table was made with (the calibration's rig-error terms in).
    pub settings: CompensationSettings,
    /// The compensation: the table, its solves and figures.
    pub compensation: Compensation,
    /// The Newton baseline it is compared with.
    pub baseline: Baseline,
    /// The verification: the model-only figures and the 95 % bounds on the real rig.
    pub verification: Verification,
    /// The residual [γ, α, β] (rad) the fitted model predicts at each node with the table.
    pub predicted: Vec<[f64; 3]>,
}

/// Everything a run made.
#[derive(Debug, Clone)]
pub struct RunArtifacts {
    /// The calibration (determined).
    pub calibration: CalibrationReport,
    /// The table, its baseline and verification.
    pub table: TableArtifacts,
    /// Where it all comes from.
    pub provenance: Provenance,
}

impl RunArtifacts {
    /// The table's verification.
    pub fn verification(&self) -> &Verification {
        &self.table.verification
    }
}

/// Fits `log` under `settings`, reporting each solver stage to `observer`.
///
/// ```
/// use dockcal::simulate::{simulate, SimulationSpec};
/// let problem = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let log = simulate(&SimulationSpec::default(), &problem.rig.envelope).unwrap();
/// let rows = dockcal::rig::LogRows::from(&log.rows[..]);
/// let s = dockcal::calibrate::CalibrationSettings::default();
/// let rep = dockcal::pipeline::calibrate(&rows, &s, &mut dockcal::pipeline::Quiet).unwrap();
/// assert!(rep.is_determined());
/// ```
pub fn calibrate(
    log: &LogRows,
    settings: &CalibrationSettings,
    observer: &mut dyn Observer,
) -> Result<CalibrationReport, PipelineError> {
    let mut stage = |iterations: u64, cost: f64| observer.solver_stage(iterations, cost);
    Ok(Calibration::new(settings).observer(&mut stage).fit(log)?)
}

/// The covariance of every term the calibration fitted (code units), from its terms'
/// correlations and the estimates' σ: the confidence draws of the verification sample
/// the rig-error terms beyond the paper's five from it too. A calibration without a
/// terms section (or with only the paper's five) gives its 5 × 5 covariance; one with
/// terms beyond them but no usable `term_order` and `correlation` is an error (never
/// the paper's covariance, which would drop the extra terms' uncertainty).
///
/// ```
/// let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/calibration.json")).unwrap();
/// let cal = dockcal::calibrate::CalibrationReport::from_json(&text).unwrap();
/// let c = dockcal::pipeline::term_covariance(&cal).unwrap();
/// assert_eq!(c.cov.len(), c.terms.len());
/// assert!(c.cov[0][0] > 0.0);
/// ```
pub fn term_covariance(cal: &CalibrationReport) -> Result<TermCovariance, PipelineError> {
    let paper = TermCovariance::paper(&cal.covariance_rad2()).with_dof(cal.std_dof);
    let Some(t) = &cal.terms else {
        return Ok(paper);
    };
    if t.families.terms().len() <= 5 {
        return Ok(paper);
    }
    let n = t.term_order.len();
    let bad = |key, message: String| Err(PipelineError::TermCovariance { key, message });
    if t.term_order != t.families.terms() {
        return bad(
            "terms.term_order",
            format!("expected the terms of terms.families ({})", t.families),
        );
    }
    if t.correlation.len() != n || t.correlation.iter().any(|r| r.len() != n) {
        return bad(
            "terms.correlation",
            format!("expected {n} x {n} (one row and column per term of term_order)"),
        );
    }
    let sd: Vec<Option<f64>> = t
        .term_order
        .iter()
        .map(|&term| term_std(cal, term))
        .collect();
    let mut cov = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..n {
            let (Some(si), Some(sj)) = (sd[i], sd[j]) else {
                continue;
            };
            let Some(rho) = t.correlation[i][j] else {
                return bad(
                    "terms.correlation",
                    format!("[{i}][{j}] is null between two free terms"),
                );
            };
            cov[i][j] = rho * si * sj;
        }
    }
    Ok(TermCovariance {
        terms: t.term_order.clone(),
        cov,
        dof: cal.std_dof,
    })
}

/// A free term's σ (code units); `None` for a fixed one (no uncertainty).
fn term_std(cal: &CalibrationReport, term: Term) -> Option<f64> {
    match term.param() {
        Some(p) => {
            let e = &cal.parameters[p];
            (!e.fixed).then(|| e.std_arcsec.map_or(0.0, crate::model::arcsec_to_rad))
        }
        None => cal
            .parameters
            .extra(term)
            .filter(|e| !e.fixed)
            .map(|e| e.std.map_or(0.0, |s| term.from_unit(s))),
    }
}

/// Makes the table of a calibration, compares it with the Newton baseline and
/// verifies it over the envelope (with the 95 % bounds over the calibration's
/// uncertainty). `settings` are the compensation's before the calibration's
/// rig-error terms (the joints' scale errors, and under `reference =
/// "instrument"` the mounting) are put in.
///
/// ```
/// let dir = env!("CARGO_MANIFEST_DIR");
/// let text = std::fs::read_to_string(format!("{dir}/tests/data/calibration.json")).unwrap();
/// let cal = dockcal::calibrate::CalibrationReport::from_json(&text).unwrap();
/// let problem = dockcal::io::Problem::load(std::path::Path::new(&format!("{dir}/problems/paper-rig.toml"))).unwrap();
/// let s = dockcal::compensate::CompensationSettings { grid_spacing_deg: 5.0, ..problem.compensation.clone() };
/// let t = dockcal::pipeline::compensate(&cal, &problem, &s, &mut dockcal::pipeline::Quiet).unwrap();
/// assert_eq!(t.predicted.len(), t.compensation.table.grid().len());
/// assert!(t.verification.after.max_worst() < t.verification.before.max_worst());
/// ```
pub fn compensate(
    cal: &CalibrationReport,
    problem: &Problem,
    settings: &CompensationSettings,
    observer: &mut dyn Observer,
) -> Result<TableArtifacts, PipelineError> {
    let s = settings
        .clone()
        .for_calibration(&cal.parameters, problem.reference);
    let rig = &problem.rig;
    observer.compensating();
    let mut solve = |r: &SolveRecord| observer.solve(r);
    let compensation = compensate_observed(&cal.params, cal.model, rig, &s, &mut solve)?;
    let baseline = baseline(&compensation, &cal.params, cal.model, rig)?;
    let verification = verify_terms(
        &compensation.table,
        &cal.params,
        Some(&term_covariance(cal)?),
        &rig.envelope,
        &rig.joint_range,
        &s.verify_settings(),
    )?;
    observer.verified();
    let predicted = predicted_node_errors(
        &compensation.table,
        &ErrorModel::from_settings(&cal.params, cal.model, &s),
        rig.envelope.phi.lo,
    );
    Ok(TableArtifacts {
        settings: s,
        compensation,
        baseline,
        verification,
        predicted,
    })
}

/// Calibrates the log, makes the table of a determined calibration and verifies it.
/// An undetermined calibration is [`PipelineError::Undetermined`], with its report.
///
/// ```
/// use dockcal::pipeline::{run, Inputs, Quiet, Settings};
/// use dockcal::simulate::{simulate, SimulationSpec};
/// let dir = env!("CARGO_MANIFEST_DIR");
/// let problem = dockcal::io::Problem::load(std::path::Path::new(&format!("{dir}/problems/paper-rig.toml"))).unwrap();
/// let log = simulate(&SimulationSpec::default(), &problem.rig.envelope).unwrap();
/// let rows = dockcal::rig::LogRows::from(&log.rows[..]);
/// let inputs = Inputs {
///     problem: &problem,
///     log: &rows,
///     skipped_rows: 0,
///     provenance: dockcal::io::provenance::Provenance::new("example", "doc test"),
/// };
/// let mut s = Settings::default();
/// s.compensation = Some(dockcal::compensate::CompensationSettings { grid_spacing_deg: 5.0, ..problem.compensation.clone() });
/// let a = run(inputs, &s, &mut Quiet).unwrap();
/// assert!(a.calibration.is_determined());
/// assert!(a.verification().confidence95_worst_arcsec.is_some());
/// ```
pub fn run(
    inputs: Inputs<'_>,
    settings: &Settings,
    observer: &mut dyn Observer,
) -> Result<RunArtifacts, PipelineError> {
    let Inputs {
        problem,
        log,
        skipped_rows,
        provenance,
    } = inputs;
    let mut fit = settings.calibration.clone();
    fit.instrument_noise = fit.instrument_noise.or(problem.instrument_noise);
    let mut calibration = calibrate(log, &fit, observer)?;
    calibration.source_log = provenance.log.as_ref().map(|l| l.path.clone());
    if skipped_rows > 0 {
        calibration
            .warnings
            .push(format!("{skipped_rows} bad rows were skipped"));
    }
    if let Some(t) = calibration.terms.as_mut() {
        t.reference = Some(problem.reference);
    }
    observer.calibrated(&calibration);
    if !calibration.is_determined() {
        return Err(PipelineError::Undetermined(Box::new(calibration)));
    }
    let comp = settings
        .compensation
        .as_ref()
        .unwrap_or(&problem.compensation);
    let table = compensate(&calibration, problem, comp, observer)?;
    Ok(RunArtifacts {
        calibration,
        table,
        provenance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::{simulate, SimulationSpec};

    fn problem() -> Problem {
        let p = concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml");
        Problem::load(std::path::Path::new(p)).unwrap()
    }

    /// The pipeline is the stages called one after the other, by hand here.
    #[test]
    fn run_is_the_stages_in_sequence() {
        let problem = problem();
        let log = simulate(&SimulationSpec::default(), &problem.rig.envelope).unwrap();
        let rows = LogRows::from(&log.rows[..]);
        let comp = CompensationSettings {
            grid_spacing_deg: 5.0,
            ..problem.compensation.clone()
        };
        let settings = Settings {
            compensation: Some(comp.clone()),
            ..Default::default()
        };
        let mut prov = Provenance::new("id", "test");
        prov.log = Some(crate::io::provenance::RunInput::of_bytes(
            std::path::Path::new("sim.csv"),
            b"x",
        ));
        let inputs = Inputs {
            problem: &problem,
            log: &rows,
            skipped_rows: 2,
            provenance: prov.clone(),
        };
        let a = run(inputs, &settings, &mut Quiet).unwrap();
        let mut fit = settings.calibration.clone();
        fit.instrument_noise = problem.instrument_noise;
        let cal = crate::calibrate::calibrate(&rows, &fit).unwrap();
        assert_eq!(a.calibration.parameters, cal.parameters);
        assert_eq!(a.calibration.source_log.as_deref(), Some("sim.csv"));
        assert!(a
            .calibration
            .warnings
            .contains(&"2 bad rows were skipped".to_string()));
        let s = comp.for_calibration(&cal.parameters, problem.reference);
        let c = crate::compensate::compensate(&cal.params, cal.model, &problem.rig, &s).unwrap();
        assert_eq!(a.table.compensation.table.offsets(), c.table.offsets());
        let v = verify_terms(
            &c.table,
            &cal.params,
            Some(&term_covariance(&cal).unwrap()),
            &problem.rig.envelope,
            &problem.rig.joint_range,
            &s.verify_settings(),
        )
        .unwrap();
        assert_eq!(
            a.verification().confidence95_worst_arcsec,
            v.confidence95_worst_arcsec
        );
        assert_eq!(a.provenance, prov);
    }

    /// A log that cannot determine the parameters stops before the table, with its report.
    #[test]
    fn an_undetermined_calibration_makes_no_table() {
        let problem = problem();
        let mut log = simulate(&SimulationSpec::default(), &problem.rig.envelope).unwrap();
        // Every row at one pose: the five parameters are not separable.
        let first = log.rows[0];
        log.rows.fill(first);
        let rows = LogRows::from(&log.rows[..]);
        let inputs = Inputs {
            problem: &problem,
            log: &rows,
            skipped_rows: 0,
            provenance: Provenance::new("id", "test"),
        };
        struct Seen(bool);
        impl Observer for Seen {
            fn calibrated(&mut self, _: &CalibrationReport) {
                self.0 = true;
            }
            fn compensating(&mut self) {
                panic!("no table for an undetermined calibration");
            }
        }
        let mut seen = Seen(false);
        match run(inputs, &Settings::default(), &mut seen) {
            Err(PipelineError::Undetermined(rep)) => assert!(!rep.is_determined()),
            other => panic!("{:?}", other.map(|a| a.calibration.parameters)),
        }
        assert!(seen.0);
    }
}
