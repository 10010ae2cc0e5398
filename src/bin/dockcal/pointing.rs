//! `dockcal calibrate LOG --problem P.toml` where P describes a rig by its chain alone and
//! the log holds pointing directions: the fit through the engine's pointing rows, the
//! calibration JSON and the residuals CSV. Options the pointing fit does not take are
//! refused by name, never ignored.

use crate::calibrate::FitArgs;
use anyhow::{Context, Result};
use dockcal::calibrate::{
    calibrate_pointing, select_pointing_terms, CalibrationSettings, Loss, PointingCalibration,
};
use dockcal::chain::tpoint::term_or_alias;
use dockcal::chain::PointingRow;
use dockcal::io::chain::{read_pointing_log, ChainProblem};
use dockcal::io::pointing::{pointing_residuals_csv, PointingCalibrationFile};
use dockcal::model::{rad_to_arcsec, ModelKind};
use std::path::Path;

/// Whether `problem` (a path) is a chain problem file; unreadable files are left to the
/// paper's reader, which names them.
pub fn is_chain_problem(problem: Option<&Path>) -> bool {
    problem
        .and_then(|p| std::fs::read_to_string(p).ok())
        .is_some_and(|t| dockcal::io::pointing::is_chain_problem(&t))
}

/// The options of `fa` the pointing fit does not take, refused by name.
fn refuse_unsupported(fa: &FitArgs, plot: bool) -> Result<()> {
    let given = [
        (fa.model != ModelKind::Exact, "--model closed"),
        (fa.noise_arcsec.is_some(), "--noise-arcsec"),
        (!fa.fix.is_empty(), "--fix"),
        (fa.outlier_threshold.is_some(), "--outlier-threshold"),
        (fa.skip_bad_rows, "--skip-bad-rows"),
        (fa.force_units, "--force-units"),
        (
            fa.loss.is_some_and(|l| l != Loss::Squared),
            "--loss (robust)",
        ),
        (
            plot,
            "--plot (the residual plot is drawn for attitude logs)",
        ),
    ];
    if let Some((_, name)) = given.iter().find(|g| g.0) {
        return Err(crate::usage(format!(
            "{name} is not supported for a pointing log (a chain problem file); drop it"
        )));
    }
    Ok(())
}

/// The fitted terms `--terms` (or the problem file) names: chain names or TPOINT's.
fn listed_terms(p: &ChainProblem, terms: Option<&str>) -> Result<Vec<usize>> {
    let Some(list) = terms else {
        if p.terms.is_empty() {
            return Err(crate::usage(format!(
                "{}: no [rig] terms and no --terms: nothing to fit",
                p.path.display()
            )));
        }
        return Ok(p.terms.iter().map(|t| t.index).collect());
    };
    let mut out = Vec::new();
    for name in list.split(',').map(str::trim) {
        let (i, _) = term_or_alias(&p.chain, name)
            .map_err(|e| crate::usage(format!("--terms `{name}`: {e}")))?;
        if out.contains(&i) {
            return Err(crate::usage(format!("--terms `{name}`: named twice")));
        }
        out.push(i);
    }
    Ok(out)
}

/// A pointing log's fit of the problem file's chain (`--terms auto`: by score tests).
pub fn fit(
    log: &Path,
    problem: &Path,
    fa: &FitArgs,
) -> Result<(ChainProblem, Vec<PointingRow>, PointingCalibration, bool)> {
    let p = ChainProblem::load(problem).map_err(crate::usage)?;
    let rows = read_pointing_log(log, &p.chain).map_err(crate::usage)?;
    let s = CalibrationSettings {
        max_iterations: fa.max_iterations,
        ..Default::default()
    };
    let auto = fa.terms.as_deref() == Some("auto");
    let fit = if auto {
        select_pointing_terms(&p.chain, &rows, &s).map(|f| f.0)
    } else {
        let free = listed_terms(&p, fa.terms.as_deref())?;
        calibrate_pointing(&p.chain, &rows, &free, &s)
    };
    // Typed, so that the exit code follows the error (3: the log cannot determine the terms).
    let fit = fit
        .map_err(anyhow::Error::from)
        .with_context(|| format!("calibrating {}", log.display()))?;
    Ok((p, rows, fit, auto))
}

/// Prints the fit's terms and RMS.
fn print(fit: &PointingCalibration) {
    for e in &fit.estimates {
        let (v, s, unit) = match e.name.ends_with("_scale") {
            true => (e.value * 1e6, e.sigma * 1e6, "ppm"),
            false => (rad_to_arcsec(e.value), rad_to_arcsec(e.sigma), "arcsec"),
        };
        crate::outln!("  {:<10} {v:>12.3} ± {s:.3} {unit}", e.name);
    }
    crate::outln!(
        "  sky RMS {:.3} arcsec over {} rows; {} flagged (|t| > {:.2})",
        rad_to_arcsec(fit.sky_rms),
        fit.residuals.len(),
        fit.outliers.len(),
        fit.outlier_bound
    );
}

/// `dockcal calibrate` on a pointing log: writes `out` and optionally `residuals`.
pub fn calibrate(
    log: &Path,
    problem: &Path,
    out: &Path,
    residuals: Option<&Path>,
    fa: &FitArgs,
    plot: bool,
) -> Result<u8> {
    refuse_unsupported(fa, plot)?;
    let targets: Vec<&Path> = std::iter::once(out).chain(residuals).collect();
    let mut set = crate::outputs(&[log, problem], &targets)?;
    let (p, rows, fit, auto) = self::fit(log, problem, fa)?;
    print(&fit);
    let command = format!("dockcal {}", crate::compensate::command_line());
    let file = PointingCalibrationFile::new(
        &p.chain,
        &fit,
        &rows,
        (&p.name, &log.display().to_string(), &command, auto),
    );
    set.stage(out, file.to_json().into_bytes())?;
    if let Some(r) = residuals {
        set.stage(
            r,
            pointing_residuals_csv(&p.chain, &rows, &fit).into_bytes(),
        )?;
    }
    set.commit()?;
    for t in targets {
        crate::outln!("wrote {}", t.display());
    }
    Ok(0)
}

/// Refuses a chain problem file (a mount's) in a command that does not take one yet.
pub fn refuse_chain_problem(problem: &Path, command: &str) -> Result<()> {
    if is_chain_problem(Some(problem)) {
        return Err(crate::usage(format!(
            "{}: a chain problem file (a pointing rig): `dockcal {command}` does not take one yet; \
             `dockcal calibrate LOG --problem {}` fits it",
            problem.display(),
            problem.display()
        )));
    }
    Ok(())
}
