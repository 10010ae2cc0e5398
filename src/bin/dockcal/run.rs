//! `dockcal run`: calibrate, compensate and verify in one go, into one folder.

use crate::calibrate::{fit, residual_plot, FitArgs, FitContext, EXIT_UNDETERMINED};
use crate::compensate::{
    command_line, headline, make_table, print_verification, settings, table_files, write_heatmaps,
    SettingsArgs,
};
use anyhow::Result;
use dockcal::calibrate::CalibrationReport;
use dockcal::io::output::OutputSet;
use dockcal::io::sidecar::{VerifiedBounds, VerifyReport};
use dockcal::io::{builtin, Problem};
use dockcal::model::Axis;
use dockcal::report::{RunInput, RunRecord};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// The rig log (CSV); default: the built-in sample log (the repository's data/sample-rig-log.csv).
    log: Option<PathBuf>,
    /// Problem file; `paper-rig` (the default) is the built-in one (the repository's problems/paper-rig.toml).
    #[arg(long, default_value = builtin::PAPER_RIG)]
    problem: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    #[command(flatten)]
    fit: FitArgs,
    #[command(flatten)]
    comp: SettingsArgs,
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

/// An input as `run.json` records it: its path and the SHA-256 of its bytes.
fn run_input(path: &Path) -> RunInput {
    let bytes = if dockcal::io::is_stdin(path) {
        None
    } else {
        dockcal::io::read_bytes(path).ok()
    };
    RunInput {
        path: path.display().to_string(),
        sha256: bytes.as_deref().map(dockcal::io::table::sha256_hex),
        bytes: bytes.map(|b| b.len() as u64),
    }
}

/// The names of the files a run may write: only these are removed as a previous run's.
const RUN_FILE_NAMES: [&str; 9] = [
    "calibration.json",
    "residuals.svg",
    "compensation.csv",
    "compensation.json",
    "compensation.h",
    "verify_heatmaps.svg",
    "verify.json",
    "report.html",
    "run.json",
];

/// Declares the previous run's files (those its `run.json` lists, in this folder) so that
/// they are removed with this run's targets before the work starts.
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

/// Removes the previous run's files (and any of this run's targets already there), saying so.
fn clear_previous(set: &mut OutputSet, out: &Path, notes: &mut Vec<String>) -> Result<()> {
    let removed = set.remove_existing()?;
    if !removed.is_empty() {
        let names: Vec<String> = removed
            .iter()
            .map(|p| {
                p.file_name()
                    .map_or(String::new(), |n| n.to_string_lossy().into_owned())
            })
            .collect();
        let n = format!(
            "removed the previous run's files from {} before starting, so that a failed run leaves none to be taken for current: {}",
            out.display(),
            names.join(", ")
        );
        eprintln!("note: {n}");
        notes.push(n);
    }
    Ok(())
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
    let problem = Problem::load(&a.problem)?;
    crate::more_inputs(&mut set, crate::problem_inputs(&problem))?;
    let mut notes = problem.notes.clone();
    // Every setting is checked before the fit, so that bad input fails at once.
    settings(&problem, &a.comp)?;
    a.fit
        .settings(&fit_context(&problem))
        .map_err(|e| crate::usage(format!("{e:#}")))?;
    for n in declare_previous(&mut set, &a.out, &f.record) {
        eprintln!("note: {n}");
        notes.push(n);
    }
    clear_previous(&mut set, &a.out, &mut notes)?;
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
    if a.log.is_none() {
        let n = format!(
            "no log given: running on the built-in sample log ({}; the repository's data/sample-rig-log.csv)",
            log.display()
        );
        println!("{n}");
        notes.push(n);
    }
    println!("== calibrate {}", log.display());
    let mut rep = fit(&log, &a.fit, &fit_context(&problem))?;
    if let Some(t) = rep.terms.as_mut() {
        t.reference = Some(problem.reference);
    }
    if a.fit.loss.is_none() {
        println!("loss: huber, the default of `run` (robust to outliers; --loss squared for plain least squares)");
    }
    print!("{rep}");
    if !rep.is_determined() {
        eprintln!(
            "error: {}: the log cannot determine the parameters; nothing written",
            log.display()
        );
        return Ok(EXIT_UNDETERMINED);
    }
    set.stage(&f.cal, rep.to_json().into_bytes())?;
    set.stage(&f.residuals, residual_plot(&rep)?.into_bytes())?;
    println!("\n== compensate");
    let v = make_table(&f.cal, &rep, &problem, &a.comp, &f.table, &mut set)?;
    println!("\n== verify");
    print_verification(&v, false);
    write_heatmaps(&mut set, &v, &f.heatmaps)?;
    let verify = VerifyReport {
        table: f.table.display().to_string(),
        calibration: f.cal.display().to_string(),
        model: VerifiedBounds::from(&v),
        measured: None,
    };
    set.stage(
        &f.verify,
        serde_json::to_string_pretty(&verify)?.into_bytes(),
    )?;
    let record = RunRecord {
        run_id: set.run_id().to_string(),
        dockcal_version: env!("CARGO_PKG_VERSION").to_string(),
        command: format!("dockcal {command}"),
        finished_utc: dockcal::io::output::utc_iso(std::time::SystemTime::now()),
        log: run_input(&log),
        problem: run_input(&problem.path),
        files: written_files(
            &f,
            &table_files(&f.table, &f.cal, &command, &a.comp).paths(),
        ),
        notes,
    };
    let small = report_residual_plot(&rep)?;
    crate::report::stage_report(&mut set, &a.out, &f.report, &record, small)?;
    set.stage(
        &f.record,
        serde_json::to_string_pretty(&record)?.into_bytes(),
    )?;
    let written = set.commit()?;
    summary(&v, &written);
    Ok(0)
}

/// Rows of the residual plot the report draws, at most (every k-th row, outliers always), so
/// that the page stays about 1 MB whatever the log's length.
const REPORT_ROWS: usize = 1000;

/// The report's residual plot: `residuals.svg` itself for a short log, else one drawn from
/// every k-th row (and every outlier), saying so in its title.
fn report_residual_plot(rep: &CalibrationReport) -> Result<Option<String>> {
    let n = rep.residuals.len();
    if n <= REPORT_ROWS {
        return Ok(None);
    }
    let k = n.div_ceil(REPORT_ROWS);
    let mut small = rep.clone();
    small.residuals = rep
        .residuals
        .iter()
        .enumerate()
        .filter(|(i, r)| i % k == 0 || r.outlier.iter().any(|o| *o))
        .map(|(_, r)| r.clone())
        .collect();
    let svg = residual_plot(&small)?;
    let head = format!("{} rows, loss {}", rep.n_rows, rep.loss);
    Ok(Some(svg.replacen(
        &head,
        &format!("{head} (every {k}th row drawn, and every outlier)"),
        1,
    )))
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
    println!();
    for l in headline(v) {
        println!("{l}");
    }
    println!("model-only worst-case attitude error over the envelope (how well the table matches the fitted model; arcsec), before -> after:");
    for ax in Axis::ALL {
        let k = ax.index();
        println!(
            "  {:<5} {:>10.4} -> {:>10.6}",
            ax.name(),
            v.before.worst_arcsec[k],
            v.after.worst_arcsec[k]
        );
    }
    let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    println!("wrote {}", names.join(", "));
    if let Some(r) = written.iter().find(|p| p.ends_with("report.html")) {
        println!("open {} for the report", r.display());
    }
}
