//! `dockcal run`: calibrate, compensate and verify in one go, into one folder.

use crate::calibrate::{
    read_rows, residual_panels, residual_plot, residual_plot_titled, FitArgs, FitContext,
    ResidualSource, EXIT_UNDETERMINED, PLOT_ROWS,
};
use crate::compensate::{
    command_line, headline, print_compensation, print_solve, print_verification, settings,
    stage_table, table_files, write_heatmaps, SettingsArgs,
};
use anyhow::{Context, Result};
use dockcal::calibrate::CalibrationReport;
use dockcal::compensate::SolveRecord;
use dockcal::io::log::RigLog;
use dockcal::io::output::OutputSet;
use dockcal::io::provenance::{Provenance, RunInput, GIT_COMMIT};
use dockcal::io::results::{CalibrationFile, VerifyFile};
use dockcal::io::sidecar::{VerifiedBounds, VerifyReport};
use dockcal::io::{builtin, Problem};
use dockcal::model::Axis;
use dockcal::pipeline::{Inputs, Observer, PipelineError, RunArtifacts};
use dockcal::report::{AsFound, RunRecord};
use std::path::{Path, PathBuf};

/// The binary's observer of the pipeline: the solver's stages under `--verbose`, the
/// spinners, each Clarabel solve under `--show-solves`, and under `run` the
/// calibration's report as soon as it is done.
pub struct Cli {
    verbose: bool,
    show_solves: bool,
    /// `run`: print the calibration when it is done (with the loss note when `Some(true)`).
    run_loss_note: Option<bool>,
    stage: u32,
    spinner: Option<indicatif::ProgressBar>,
}

impl Cli {
    /// An observer of a fit (a spinner unless `verbose`, which lists the solver's stages).
    pub fn fitting(verbose: bool) -> Self {
        Self {
            verbose,
            show_solves: false,
            run_loss_note: None,
            stage: 0,
            spinner: Some(if verbose {
                indicatif::ProgressBar::hidden()
            } else {
                crate::spinner("calibrating")
            }),
        }
    }

    /// An observer of a compensation (`show_solves`: print every Clarabel solve).
    pub fn compensating(show_solves: bool) -> Self {
        Self {
            verbose: false,
            show_solves,
            run_loss_note: None,
            stage: 0,
            spinner: None,
        }
    }

    /// Clears the spinner, if one is drawn.
    pub fn finish(&mut self) {
        if let Some(pb) = self.spinner.take() {
            pb.finish_and_clear();
        }
    }
}

impl Observer for Cli {
    fn solver_stage(&mut self, iterations: u64, cost: f64) {
        self.stage += 1;
        if self.verbose {
            eprintln!(
                "  solver stage {}: {iterations} iterations, cost {cost:.6e}",
                self.stage
            );
        }
    }

    fn calibrated(&mut self, report: &CalibrationReport) {
        self.finish();
        let Some(loss_note) = self.run_loss_note else {
            return;
        };
        if loss_note {
            crate::outln!("loss: huber, the default of `run` (robust to outliers; --loss squared for plain least squares)");
        }
        crate::console::calibration(report);
        if report.is_determined() {
            crate::outln!("\n== compensate");
        }
    }

    fn compensating(&mut self) {
        self.spinner = Some(crate::spinner("compensating (Clarabel) and verifying"));
    }

    fn solve(&mut self, record: &SolveRecord) {
        if !self.show_solves {
            return;
        }
        match &self.spinner {
            Some(pb) => pb.suspend(|| print_solve(record)),
            None => print_solve(record),
        }
    }

    fn verified(&mut self) {
        self.finish();
    }
}

impl Drop for Cli {
    fn drop(&mut self) {
        self.finish();
    }
}

/// The error of a pipeline as the binary reports it: the stage's own error (whose kind
/// decides the exit code).
pub fn pipeline_error(e: PipelineError) -> anyhow::Error {
    match e {
        PipelineError::Calibrate(c) => c.into(),
        PipelineError::Compensate(c) => c.into(),
        e @ (PipelineError::Undetermined(_) | PipelineError::TermCovariance { .. }) => e.into(),
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// The rig log (CSV); default: the built-in sample log (the repository's data/sample-rig-log.csv).
    log: Option<PathBuf>,
    /// Problem file; `paper-rig` (the default) is the built-in one (the repository's problems/paper-rig.toml).
    #[arg(long, default_value = builtin::PAPER_RIG)]
    problem: PathBuf,
    /// Output folder.
    #[arg(long, short, default_value = "out")]
    out: PathBuf,
    #[command(flatten)]
    fit: FitArgs,
    #[command(flatten)]
    comp: SettingsArgs,
    /// Do not record the run in the rig's record database (see --db).
    #[arg(long)]
    no_record: bool,
    #[command(flatten)]
    rec: crate::history::RecordArgs,
}

/// The files of a run's folder.
pub struct RunFiles {
    pub cal: PathBuf,
    pub table: PathBuf,
    pub heatmaps: PathBuf,
    pub residuals: PathBuf,
    pub verify: PathBuf,
    pub report: PathBuf,
    pub record: PathBuf,
}

impl RunFiles {
    pub fn new(out: &Path) -> Self {
        Self {
            cal: out.join("calibration.json"),
            table: out.join("compensation.csv"),
            heatmaps: out.join("verify_heatmaps.svg"),
            residuals: out.join("residuals.svg"),
            verify: out.join("verify.json"),
            report: out.join("report.html"),
            record: out.join("run.json"),
        }
    }
}

/// The names of the files a run may write: only these are removed as a previous run's.
const RUN_FILE_NAMES: [&str; 10] = [
    "calibration.json",
    "residuals.svg",
    "compensation.csv",
    "compensation.json",
    "compensation.phi.csv",
    "compensation.h",
    "verify_heatmaps.svg",
    "verify.json",
    "report.html",
    "run.json",
];

/// Declares the previous run's files (those its `run.json` lists, in this folder) so that
/// the commit of this run's complete set removes those it does not write.
fn declare_previous(set: &mut OutputSet, out: &Path, record: &Path) -> Vec<String> {
    let mut notes = Vec::new();
    let Ok(text) = std::fs::read_to_string(record) else {
        return notes;
    };
    let Ok(prev) = serde_json::from_str::<RunRecord>(&text) else {
        notes.push(format!(
            "{}: not a dockcal run record; only this run's own files are replaced",
            record.display()
        ));
        return notes;
    };
    for f in &prev.files {
        let Some(name) = Path::new(f).file_name() else {
            continue;
        };
        let p = out.join(name);
        let ours = name.to_str().is_some_and(|n| RUN_FILE_NAMES.contains(&n));
        if !ours || (!set.is_declared(&p) && set.declare(&p).is_err()) {
            notes.push(format!(
                "{}: left in place (not a file this run may replace)",
                p.display()
            ));
        }
    }
    notes
}

/// The note of the previous run's files the commit removes (those this run does not
/// write; the others it replaces), printed and kept for `run.json`. The report and
/// `run.json`, staged after it, are this run's.
fn replaced_note(set: &OutputSet, f: &RunFiles, out: &Path, notes: &mut Vec<String>) {
    let mut removed = set.unstaged_existing();
    removed.retain(|p| p != &f.report && p != &f.record);
    if removed.is_empty() {
        return;
    }
    let names: Vec<String> = removed
        .iter()
        .map(|p| {
            p.file_name()
                .map_or(String::new(), |n| n.to_string_lossy().into_owned())
        })
        .collect();
    let n = format!(
        "the previous run's files in {} that this run does not write are removed with the commit of this run's set: {}",
        out.display(),
        names.join(", ")
    );
    crate::console::note(&n);
    notes.push(n);
}

/// Checks every input and setting, declares every target, and clears the previous run.
fn prepare(
    a: &Args,
    log: &Path,
    f: &RunFiles,
    command: &str,
) -> Result<(OutputSet, Problem, Vec<String>)> {
    let files = table_files(&f.table, &f.cal, command, &a.comp);
    let mut set = crate::outputs(&[log, &a.problem], &[&f.cal])?;
    files.declare(&mut set)?;
    for p in [&f.heatmaps, &f.residuals, &f.verify, &f.report, &f.record] {
        set.declare(p)?;
    }
    crate::print_notes(&set);
    crate::pointing::refuse_chain_problem(&a.problem, "run")?;
    let problem = Problem::load(&a.problem)?;
    crate::more_inputs(&mut set, crate::problem_inputs(&problem))?;
    let mut notes = problem.notes.clone();
    // Every setting is checked before the fit, so that bad input fails at once.
    settings(&problem, &a.comp)?;
    a.fit
        .settings(&fit_context(&problem))
        .map_err(|e| crate::usage(format!("{e:#}")))?;
    for n in declare_previous(&mut set, &a.out, &f.record) {
        crate::console::note(&n);
        notes.push(n);
    }
    // The previous set is replaced only by the commit of a whole new one.
    set.replace_unstaged();
    Ok((set, problem, notes))
}

fn fit_context(problem: &Problem) -> FitContext {
    FitContext {
        default_loss: dockcal::calibrate::Loss::Huber,
        instrument_noise: problem.instrument_noise,
        keep_residuals: true,
        default_terms: dockcal::terms::TermChoice::Auto,
    }
}

pub fn run(a: Args) -> Result<u8> {
    let log = a.log.clone().unwrap_or_else(builtin::sample_log);
    let f = RunFiles::new(&a.out);
    let command = command_line();
    let (mut set, problem, mut notes) = prepare(&a, &log, &f, &command)?;
    // Beside the output folder (not in it: the folder holds the run's set alone), so
    // that runs into several folders of one place share one record.
    let beside = a.out.parent().filter(|p| !p.as_os_str().is_empty());
    let db = (!a.no_record).then(|| a.rec.db_path(beside.unwrap_or(Path::new("."))));
    if let Some(db) = &db {
        crate::history::check_db(db, &set)?;
    }
    if a.log.is_none() {
        let n = format!(
            "no log given: running on the built-in sample log ({}; the repository's data/sample-rig-log.csv)",
            log.display()
        );
        crate::console::note(&n);
        notes.push(n);
    }
    let (data, mut art) = match fit(&a, &log, &f, &problem, &set, &command)? {
        Ok(fitted) => fitted,
        Err(code) => return Ok(code),
    };
    // The residual rows are read from the fit's compact statistics with the log's rows
    // (taken out, so that no copy of the report copies them).
    let kept = art.calibration.residual_stats.take();
    let src = ResidualSource {
        kept: kept.as_ref().context("the fit kept no residual rows")?,
        rows: &data.rows,
    };
    stage_files(&mut set, &f, &art, &problem, &a, src)?;
    let v = art.verification();
    replaced_note(&set, &f, &a.out, &mut notes);
    let record = run_record(&set, &f, &art, &problem, &a, &log, &command, notes);
    let small = report_residual_plot(&art.calibration, src)?;
    // As found: the table on the controller (on record) against this calibration, before
    // the commit, which may replace that very table; it goes into the certificate too.
    let found = db.as_deref().and_then(|db| as_found(db, &problem, &art));
    let cert = crate::report::certificate_inputs(
        &problem,
        &a.rec,
        &log,
        found.clone(),
        "the problem file and the command line (this run)",
    );
    crate::report::stage_report(&mut set, &a.out, &f.report, &record, small, Some(cert))?;
    crate::console::document(&record);
    set.stage(
        &f.record,
        serde_json::to_string_pretty(&record)?.into_bytes(),
    )?;
    let paths: Vec<PathBuf> = record.files.iter().map(PathBuf::from).collect();
    let hashes = crate::history::staged_hashes(&set, &paths);
    let found = found.and_then(|x| serde_json::to_value(x).ok());
    let written = set.commit()?;
    summary(v, &written);
    if let Some(db) = &db {
        let r = recording(&record, &problem, &a, &log);
        let figures = serde_json::to_value(VerifiedBounds::from(v)).ok();
        crate::history::record(db, r, &art.calibration, figures, found, hashes, &written)?;
    }
    Ok(0)
}

/// The log read and fitted, and the table made and verified: the pipeline's work.
/// `Err(exit code)` when the log cannot determine the parameters (nothing written).
fn fit(
    a: &Args,
    log: &Path,
    f: &RunFiles,
    problem: &Problem,
    set: &OutputSet,
    command: &str,
) -> Result<Result<(RigLog<dockcal::rig::LogRows>, RunArtifacts), u8>> {
    crate::outln!("== calibrate {}", log.display());
    // The log's hash for the provenance is taken as it is read.
    let (data, log_input) = read_rows(log, &a.fit)?;
    let mut provenance = Provenance::new(set.run_id(), &format!("dockcal {command}"));
    provenance.log = Some(log_input);
    provenance.problem = Some(RunInput::of_file(&problem.path));
    let inputs = Inputs {
        problem,
        log: &data.rows,
        skipped_rows: data.skipped.len(),
        provenance,
    };
    let pipeline = dockcal::pipeline::Settings {
        calibration: a
            .fit
            .settings(&fit_context(problem))
            .map_err(|e| crate::usage(format!("{e:#}")))?,
        compensation: Some(settings(problem, &a.comp)?),
    };
    let mut observer = Cli::fitting(a.fit.verbose);
    observer.run_loss_note = Some(a.fit.loss.is_none());
    observer.show_solves = a.comp.show_solves;
    let art = match dockcal::pipeline::run(inputs, &pipeline, &mut observer) {
        Ok(art) => art,
        Err(PipelineError::Undetermined(_)) => {
            eprintln!(
                "error: {}: the log cannot determine the parameters; nothing written",
                log.display()
            );
            return Ok(Err(EXIT_UNDETERMINED));
        }
        Err(e) => {
            let e = pipeline_error(e);
            return Err(
                match e.downcast_ref::<dockcal::calibrate::CalibrationError>() {
                    Some(_) => e.context(format!("calibrating {}", log.display())),
                    None => e.context(format!("compensating {}", f.cal.display())),
                },
            );
        }
    };
    drop(observer);
    Ok(Ok((data, art)))
}

/// What the rig's record keeps of this run, beside its calibration and files.
fn recording<'a>(
    record: &RunRecord,
    problem: &Problem,
    a: &'a Args,
    log: &'a Path,
) -> crate::history::Recording<'a> {
    crate::history::Recording {
        kind: "run",
        run_id: record.run_id.clone(),
        command: record.command.clone(),
        identity: identity(problem),
        args: &a.rec,
        log: Some(record.log.clone()),
        problem: Some(record.problem.clone()),
        log_path: log,
    }
}

/// As found and as left: the rig's deployed table (the latest `history deploy` of this
/// rig in `db`) verified against this run's calibration (the error the rig had with the
/// table it was using), beside this run's own table (as left, predicted). Skipped, with
/// a note, when there is no database or deployment, or the table is no longer at its
/// recorded path with its recorded SHA-256.
fn as_found(db: &Path, problem: &Problem, art: &RunArtifacts) -> Option<AsFound> {
    use dockcal::record::Store;
    std::fs::symlink_metadata(db).ok()?;
    let store = Store::open(db).ok()?;
    let dep = store.deployed(&problem.identity.rig_id).ok()??;
    let rec = store.get(&dep.run_id).ok()?;
    let t = rec
        .files
        .iter()
        .find(|f| f.path.ends_with(".csv") && !f.path.ends_with(".phi.csv"))?;
    let path = Path::new(&t.path);
    if RunInput::of_file(path).sha256 != t.sha256 {
        crate::console::note(format_args!(
            "no as-found figures: the deployed table of run {} is no longer at {} as recorded (missing, or its SHA-256 differs)",
            dep.run_id, t.path
        ));
        return None;
    }
    let (table, _) = dockcal::io::table::check_table(path).ok()?;
    let cal = &art.calibration;
    let vs = problem
        .compensation
        .clone()
        .for_calibration(&cal.parameters, problem.reference)
        .verify_settings();
    let cov = dockcal::pipeline::term_covariance(cal).ok();
    let found = dockcal::compensate::verify::verify_terms(
        &table,
        &cal.params,
        cov.as_ref(),
        &problem.rig.envelope,
        &problem.rig.joint_range,
        &vs,
    );
    let found = match found {
        Ok(v) => VerifiedBounds::from(&v),
        Err(e) => {
            crate::console::note(format_args!("no as-found figures: {}: {e}", t.path));
            return None;
        }
    };
    let left = VerifiedBounds::from(art.verification());
    crate::outln!(
        "\n== as found (the deployed table of run {}, {}) -> as left (this run's table, predicted)",
        dep.run_id,
        t.path
    );
    for ax in Axis::ALL {
        let k = ax.index();
        crate::outln!(
            "  {:<5} worst |error| {:>10.4} -> {:>10.4} arcsec",
            ax.name(),
            found.after.worst_arcsec[k],
            left.after.worst_arcsec[k]
        );
    }
    Some(AsFound {
        deployed_run: dep.run_id,
        deployed_utc: dep.deployed_utc,
        table: t.path.clone(),
        table_sha256: t.sha256.clone(),
        as_found: found,
        as_left_predicted: left,
    })
}

/// The record's identities from the problem file.
pub fn identity(problem: &Problem) -> dockcal::record::Identity {
    let i = &problem.identity;
    dockcal::record::Identity {
        rig_id: i.rig_id.clone(),
        instrument_id: i.instrument_id.clone(),
        instrument_serial: i.instrument_serial.clone(),
        instrument_certificate: i.instrument_certificate.clone(),
        operator: None,
    }
}

/// `run.json`: the run's id, version, command, inputs (with their SHA-256) and every file
/// the run writes.
#[allow(clippy::too_many_arguments)]
fn run_record(
    set: &OutputSet,
    f: &RunFiles,
    art: &RunArtifacts,
    problem: &Problem,
    a: &Args,
    log: &Path,
    command: &str,
    notes: Vec<String>,
) -> RunRecord {
    RunRecord {
        run_id: set.run_id().to_string(),
        dockcal_version: dockcal::io::provenance::VERSION.to_string(),
        git_commit: Some(GIT_COMMIT.to_string()),
        command: format!("dockcal {command}"),
        finished_utc: dockcal::io::output::utc_iso(std::time::SystemTime::now()),
        log: art
            .provenance
            .log
            .clone()
            .unwrap_or_else(|| RunInput::of_file(log)),
        problem: art
            .provenance
            .problem
            .clone()
            .unwrap_or_else(|| RunInput::of_file(&problem.path)),
        files: written_files(f, &staged_table_files(set, f, command, a)),
        notes,
    }
}

/// Prints the table's and the verification's figures, and stages every result file of
/// the run but the report and `run.json`: calibration.json (with the run's provenance),
/// the residual plot, the table set, the heatmaps and verify.json (whose provenance
/// adds the hashes of the calibration and the table as staged).
fn stage_files(
    set: &mut OutputSet,
    f: &RunFiles,
    art: &RunArtifacts,
    problem: &Problem,
    a: &Args,
    src: ResidualSource<'_>,
) -> Result<()> {
    let cal = CalibrationFile {
        report: art.calibration.clone(),
        provenance: Some(art.provenance.clone()),
    };
    set.stage(&f.cal, cal.to_json().into_bytes())?;
    set.stage(
        &f.residuals,
        residual_plot(&art.calibration, src)?.into_bytes(),
    )?;
    for l in headline(art.verification()) {
        crate::outln!("{l}");
    }
    print_compensation(&art.table.compensation, &art.table.baseline);
    stage_table(
        set,
        &f.cal,
        &art.calibration,
        &art.table,
        problem,
        &a.comp,
        &f.table,
    )?;
    crate::outln!("\n== verify");
    print_verification(art.verification(), false);
    write_heatmaps(set, art.verification(), &f.heatmaps)?;
    let mut provenance = art.provenance.clone();
    let staged = |p: &Path| set.staged(p).map(|b| RunInput::of_bytes(p, b));
    provenance.calibration = staged(&f.cal);
    provenance.table = staged(&f.table);
    let verify = VerifyFile {
        report: VerifyReport {
            table: f.table.display().to_string(),
            calibration: f.cal.display().to_string(),
            model: VerifiedBounds::from(art.verification()),
            measured: None,
        },
        provenance: Some(provenance),
    };
    set.stage(&f.verify, verify.to_json().into_bytes())?;
    Ok(())
}

/// Rows of the residual plot the report draws, at most (every k-th row, outliers always), so
/// that the page stays about 1 MB whatever the log's length.
const REPORT_ROWS: usize = 1000;

/// The report's residual plot: `residuals.svg` itself for a short log, else one drawn from
/// every k-th row (and every outlier), saying so in its title.
fn report_residual_plot(
    rep: &CalibrationReport,
    src: ResidualSource<'_>,
) -> Result<Option<String>> {
    let n = src.kept.len();
    if n <= REPORT_ROWS {
        return Ok(None);
    }
    let k = n.div_ceil(REPORT_ROWS);
    let drawn = |i: usize| i.is_multiple_of(k) || src.kept.outlier(i).iter().any(|o| *o);
    let small = (0..n).filter(|&i| drawn(i)).count();
    let rows = (0..n)
        .filter(|&i| drawn(i))
        .map(|i| src.kept.row(i, src.rows));
    let panels = residual_panels(rows, small.div_ceil(PLOT_ROWS).max(1));
    let thinned = format!(" (every {k}th row drawn, and every outlier)");
    Ok(Some(residual_plot_titled(rep, &panels, &thinned)?))
}

/// The table's files this run stages (a 3-D table has no phi table; a table without
/// one writes none).
fn staged_table_files(set: &OutputSet, f: &RunFiles, command: &str, a: &Args) -> Vec<PathBuf> {
    let mut v = table_files(&f.table, &f.cal, command, &a.comp).paths();
    v.retain(|p| set.staged(p).is_some());
    v
}

/// Every file a run writes, in the order they are renamed into place (`run.json` last, so
/// that its presence says the set is whole).
fn written_files(f: &RunFiles, table: &[PathBuf]) -> Vec<String> {
    let mut v = vec![f.cal.clone()];
    v.extend(table.iter().cloned());
    v.extend([
        f.heatmaps.clone(),
        f.residuals.clone(),
        f.verify.clone(),
        f.report.clone(),
        f.record.clone(),
    ]);
    v.iter().map(|p| p.display().to_string()).collect()
}

fn summary(v: &dockcal::compensate::Verification, written: &[PathBuf]) {
    crate::outln!();
    for l in headline(v) {
        crate::outln!("{l}");
    }
    crate::outln!("model-only worst-case attitude error over the envelope (how well the table matches the fitted model; arcsec), before -> after:");
    for ax in Axis::ALL {
        let k = ax.index();
        crate::outln!(
            "  {:<5} {:>10.4} -> {:>10.6}",
            ax.name(),
            v.before.worst_arcsec[k],
            v.after.worst_arcsec[k]
        );
    }
    let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    crate::outln!("wrote {}", names.join(", "));
    if let Some(r) = written.iter().find(|p| p.ends_with("report.html")) {
        crate::outln!("open {} for the report", r.display());
    }
}
