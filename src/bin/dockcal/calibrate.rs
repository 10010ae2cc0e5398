//! `dockcal calibrate`: fit the rig's parameters to a log.

use anyhow::{Context, Result};
use dockcal::calibrate::{calibrate_observed, CalibrationReport, CalibrationSettings, Loss};
use dockcal::io::log::{read_log, LogOptions};
use dockcal::io::write_atomic;
use dockcal::model::{ModelKind, Param};
use std::path::PathBuf;

#[derive(clap::Args, Clone)]
pub struct Args {
    /// The rig log (CSV).
    log: PathBuf,
    /// Where to write the calibration JSON.
    #[arg(long, default_value = "out/calibration.json")]
    out: PathBuf,
    #[command(flatten)]
    pub fit: FitArgs,
}

/// The fit's options, shared with `dockcal run`.
#[derive(clap::Args, Clone)]
pub struct FitArgs {
    /// Model to fit: exact (the rotation chain) or closed (the paper's Eqs. 23-26).
    #[arg(long, default_value = "exact")]
    pub model: ModelKind,
    /// Loss: squared, huber or cauchy (robust losses scale residuals by the MAD).
    #[arg(long, default_value = "squared")]
    pub loss: Loss,
    /// Hold a parameter at a value: NAME=VALUE, VALUE in arcsec (or with a `deg` or `rad` suffix). Repeatable.
    #[arg(long = "fix", value_name = "NAME=VALUE")]
    pub fix: Vec<String>,
    /// Skip rows that fail to parse, and report how many.
    #[arg(long)]
    pub skip_bad_rows: bool,
    /// Accept `_deg` columns whose values all look like radians (refused otherwise).
    #[arg(long)]
    pub force_units: bool,
    /// |studentized residual| above which a residual is an outlier (default: Bonferroni, 1 % family-wise).
    #[arg(long)]
    pub outlier_threshold: Option<f64>,
    /// Iteration limit of each solver stage.
    #[arg(long, default_value_t = 100)]
    pub max_iterations: u64,
    /// List ignored columns, skipped rows and the solver's progress.
    #[arg(long, short)]
    pub verbose: bool,
}

/// Parses `VALUE[arcsec|deg|rad]` into radians.
fn parse_angle(v: &str) -> Result<f64> {
    let v = v.trim();
    let (num, scale) = if let Some(x) = v.strip_suffix("arcsec") {
        (x, dockcal::model::arcsec_to_rad(1.0))
    } else if let Some(x) = v.strip_suffix("deg") {
        (x, 1f64.to_radians())
    } else if let Some(x) = v.strip_suffix("rad") {
        (x, 1.0)
    } else {
        (v, dockcal::model::arcsec_to_rad(1.0))
    };
    let x: f64 = num
        .trim()
        .parse()
        .with_context(|| format!("`{v}` is not a number"))?;
    anyhow::ensure!(x.is_finite(), "`{v}` is not finite");
    let max = dockcal::calibrate::validate::MAX_PARAM_ARCSEC;
    let arcsec = dockcal::model::rad_to_arcsec(x * scale);
    anyhow::ensure!(
        arcsec.abs() <= max,
        "`{v}` ({arcsec:.6e} arcsec) is out of range (allowed |value| <= {max} arcsec, 1 deg)"
    );
    Ok(x * scale)
}

impl FitArgs {
    pub fn settings(&self) -> Result<CalibrationSettings> {
        let mut s = CalibrationSettings {
            model: self.model,
            loss: self.loss,
            max_iterations: self.max_iterations,
            outlier_threshold: self.outlier_threshold,
            ..Default::default()
        };
        for f in &self.fix {
            let (name, value) = f
                .split_once('=')
                .with_context(|| format!("--fix `{f}`: expected NAME=VALUE"))?;
            let param: Param = name
                .trim()
                .parse()
                .with_context(|| format!("--fix `{f}`"))?;
            let v = parse_angle(value).with_context(|| format!("--fix {param}"))?;
            s.fix(param, v)?;
        }
        s.validate()?;
        Ok(s)
    }
}

/// Exit code when the log cannot determine the parameters.
pub const EXIT_UNDETERMINED: u8 = 3;

/// Reads, fits, prints; returns the report (undetermined reports are returned too).
pub fn fit(log: &std::path::Path, fa: &FitArgs) -> Result<CalibrationReport> {
    let settings = fa.settings().map_err(|e| crate::usage(format!("{e:#}")))?;
    let log_data = read_log(
        log,
        LogOptions {
            skip_bad_rows: fa.skip_bad_rows,
            force_units: fa.force_units,
            memory_limit: None,
        },
    )?;
    for w in &log_data.warnings {
        eprintln!("warning: {w}");
    }
    if fa.verbose && !log_data.ignored_columns.is_empty() {
        eprintln!("ignored columns: {}", log_data.ignored_columns.join(", "));
    }
    if !log_data.skipped.is_empty() {
        eprintln!(
            "skipped {} bad rows (--skip-bad-rows)",
            log_data.skipped.len()
        );
        if fa.verbose {
            for e in &log_data.skipped {
                eprintln!("  skipped: {e}");
            }
        }
    }
    let mut stage = 0;
    let verbose = fa.verbose;
    let mut progress = |iters: u64, cost: f64| {
        stage += 1;
        if verbose {
            eprintln!("  solver stage {stage}: {iters} iterations, cost {cost:.6e}");
        }
    };
    let mut rep = calibrate_observed(&log_data.rows, &settings, &mut progress)
        .with_context(|| format!("calibrating {}", log.display()))?;
    rep.source_log = Some(log.display().to_string());
    if !log_data.skipped.is_empty() {
        rep.warnings
            .push(format!("{} bad rows were skipped", log_data.skipped.len()));
    }
    Ok(rep)
}

pub fn run(a: Args) -> Result<u8> {
    let rep = fit(&a.log, &a.fit)?;
    print!("{rep}");
    if !rep.is_determined() {
        eprintln!(
            "error: {}: the log cannot determine the parameters (see NOT DETERMINED above); no calibration written",
            a.log.display()
        );
        return Ok(EXIT_UNDETERMINED);
    }
    write_atomic(&a.out, rep.to_json().as_bytes())?;
    println!("wrote {}", a.out.display());
    Ok(0)
}
