//! `dockcal calibrate`: fit the rig's parameters to a log.

use anyhow::{Context, Result};
use dockcal::calibrate::{CalibrationReport, CalibrationSettings, Loss, ResidualRow, Residuals};
use dockcal::io::log::{read_log_rows_traced, LogOptions, RigLog};
use dockcal::io::output::OutputSet;
use dockcal::io::provenance::{Provenance, RunInput};
use dockcal::io::results::CalibrationFile;
use dockcal::io::Problem;
use dockcal::model::ModelKind;
use dockcal::plot::{residuals_svg, ResidualPanel};
use dockcal::rig::LogRows;
use dockcal::settings::Validate;
use dockcal::terms::{Term, TermChoice, TermUnit};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Clone)]
pub struct Args {
    /// The rig log (CSV).
    log: PathBuf,
    /// Where to write the calibration JSON.
    #[arg(long, short, default_value = "out/calibration.json")]
    out: PathBuf,
    /// Problem file whose `[instrument]` section gives the stated noise (see --noise-arcsec).
    #[arg(long)]
    problem: Option<PathBuf>,
    /// Write one row per log row: line, pose, residuals (arcsec), studentized residuals, weights, outlier flags.
    #[arg(long, value_name = "FILE.csv")]
    residuals: Option<PathBuf>,
    /// Draw the residuals per axis against psi, theta and phi (SVG).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    pub fit: FitArgs,
    /// Record the calibration in the rig's record database (see --db; needs --problem,
    /// whose `[rig] id` names the rig).
    #[arg(long)]
    record: bool,
    #[command(flatten)]
    rec: crate::history::RecordArgs,
}

/// The fit's options, shared with `dockcal run`.
#[derive(clap::Args, Clone)]
pub struct FitArgs {
    /// Model to fit: exact (the rotation chain) or closed (the paper's Eqs. 23-26).
    #[arg(long, default_value = "exact")]
    pub model: ModelKind,
    /// Loss: squared, huber or cauchy (robust losses scale residuals by the MAD).
    /// Default: squared for `calibrate`, huber for `run`.
    #[arg(long)]
    pub loss: Option<Loss>,
    /// The instrument's stated noise (arcsec, 1 sigma): one value or yaw,roll,pitch.
    /// Weights the fit as absolute and tests each axis by chi-square; overrides the
    /// problem file's `[instrument]`.
    #[arg(long, value_name = "ARCSEC[,ARCSEC,ARCSEC]")]
    pub noise_arcsec: Option<String>,
    /// Hold a parameter at a value: NAME=VALUE, VALUE in arcsec (or with a `deg` or `rad` suffix),
    /// in ppm for the scale terms (scale_psi, scale_theta, scale_phi). Any term of the library. Repeatable.
    #[arg(long = "fix", value_name = "NAME=VALUE")]
    pub fix: Vec<String>,
    /// The terms fitted: families paper (always in), mount, target, scale, as a list
    /// (`paper,mount,scale`), or `auto` (the candidates the data support, by BIC).
    /// Default: paper for `calibrate` (with a score test of the others), auto for `run`.
    #[arg(long, value_name = "LIST|auto")]
    pub terms: Option<String>,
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
    let max = dockcal::io::calibration::MAX_PARAM_ARCSEC;
    let arcsec = dockcal::model::rad_to_arcsec(x * scale);
    anyhow::ensure!(
        arcsec.abs() <= max,
        "`{v}` ({arcsec:.6e} arcsec) is out of range (allowed |value| <= {max} arcsec, 1 deg)"
    );
    Ok(x * scale)
}

/// The instrument noise σ a fit accepts (arcsec), as the log's sigma columns: below
/// 1e-6″ the weights 1/σ² leave f64's useful range; above 1° no instrument calibrates
/// arc-second errors.
pub const NOISE_MIN_ARCSEC: f64 = 1e-6;
/// See [`NOISE_MIN_ARCSEC`].
pub const NOISE_MAX_ARCSEC: f64 = 3600.0;
/// Why the noise is bounded so.
pub const NOISE_WHY: &str =
    "below 1e-6 arcsec the weights 1/sigma^2 overflow the fit; above 1 deg no instrument calibrates arc-second errors";

/// Parses `--noise-arcsec`: one value for all three axes or yaw,roll,pitch (rad out).
fn parse_noise(v: &str) -> Result<[f64; 3]> {
    let parts: Vec<&str> = v.split(',').map(str::trim).collect();
    let nums = parts
        .iter()
        .map(|p| {
            let x: f64 = p
                .parse()
                .with_context(|| format!("--noise-arcsec `{v}`: `{p}` is not a number"))?;
            anyhow::ensure!(
                x.is_finite() && (NOISE_MIN_ARCSEC..=NOISE_MAX_ARCSEC).contains(&x),
                "--noise-arcsec `{v}`: {} is out of range (allowed [{NOISE_MIN_ARCSEC:e}, {NOISE_MAX_ARCSEC}] arcsec: {NOISE_WHY})",
                dockcal::settings::Value::from(x)
            );
            Ok(dockcal::model::arcsec_to_rad(x))
        })
        .collect::<Result<Vec<f64>>>()?;
    match nums[..] {
        [a] => Ok([a; 3]),
        [a, b, c] => Ok([a, b, c]),
        _ => anyhow::bail!("--noise-arcsec `{v}`: expected one value or three (yaw,roll,pitch)"),
    }
}

/// Refuses a comma-separated list with an empty item (`paper,,mount`, `paper,`), naming it.
pub fn check_list(flag: &str, list: &str) -> Result<()> {
    let items: Vec<&str> = list.split(',').collect();
    if let Some(k) = items.iter().position(|x| x.trim().is_empty()) {
        anyhow::bail!(
            "{flag} `{list}`: item {} of {} is empty (expected names separated by single commas)",
            k + 1,
            items.len()
        );
    }
    Ok(())
}

/// What the caller of [`fit`] adds to the options.
pub struct FitContext {
    /// The loss when `--loss` is not given.
    pub default_loss: Loss,
    /// The problem file's `[instrument]` noise (rad), if any.
    pub instrument_noise: Option<[f64; 3]>,
    /// Keep per-row residuals (for `--residuals` and the plot).
    pub keep_residuals: bool,
    /// The terms when `--terms` is not given.
    pub default_terms: TermChoice,
}

/// Parses a `--fix` value of term `t`: an angle, or ppm for the scale terms (code units out).
fn parse_term_value(t: Term, v: &str) -> Result<f64> {
    if t.unit() == TermUnit::Arcsec {
        return parse_angle(v);
    }
    let num = v.trim().strip_suffix("ppm").unwrap_or(v.trim()).trim();
    let x: f64 = num
        .parse()
        .with_context(|| format!("`{v}` is not a number (ppm)"))?;
    let (max, why) = t.max_abs();
    anyhow::ensure!(
        x.is_finite() && x.abs() <= max,
        "`{v}` is out of range (allowed |value| <= {max} ppm: {why})"
    );
    Ok(t.from_unit(x))
}

impl FitArgs {
    pub fn settings(&self, ctx: &FitContext) -> Result<CalibrationSettings> {
        let noise = match &self.noise_arcsec {
            Some(v) => Some(parse_noise(v)?),
            None => ctx.instrument_noise,
        };
        let mut s = CalibrationSettings {
            model: self.model,
            loss: self.loss.unwrap_or(ctx.default_loss),
            max_iterations: self.max_iterations,
            outlier_threshold: self.outlier_threshold,
            instrument_noise: noise,
            keep_residual_stats: ctx.keep_residuals,
            terms: match &self.terms {
                Some(t) => {
                    check_list("--terms", t)?;
                    t.parse()?
                }
                // The closed form has the paper's terms only.
                None if self.model == ModelKind::Closed => TermChoice::default(),
                None => ctx.default_terms,
            },
            ..Default::default()
        };
        let mut fixed: Vec<(Term, &str)> = Vec::new();
        for f in &self.fix {
            let (name, value) = f
                .split_once('=')
                .with_context(|| format!("--fix `{f}`: expected NAME=VALUE"))?;
            let term: Term = name
                .trim()
                .parse()
                .with_context(|| format!("--fix `{f}`"))?;
            let v = parse_term_value(term, value).with_context(|| format!("--fix {term}"))?;
            if let Some(first) = fixed.iter().find(|(t, _)| *t == term) {
                anyhow::bail!(
                    "--fix {f}: {term} is already fixed by --fix {}; give each term once",
                    first.1
                );
            }
            fixed.push((term, f.as_str()));
            s.fix_term(term, v)?;
        }
        if self.model == ModelKind::Closed
            && (s.terms != TermChoice::default() || s.fixed_extra.iter().any(Option::is_some))
        {
            anyhow::bail!(
                "--model closed fits the paper's five terms only; --terms {} (or a fixed mount, target or scale term) needs --model exact",
                s.terms
            );
        }
        s.validate()?;
        Ok(s)
    }
}

/// Exit code when the log cannot determine the parameters.
pub const EXIT_UNDETERMINED: u8 = 3;

/// Reads the log's rows (a spinner while it does), printing its warnings, the ignored
/// columns (`--verbose`) and the rows skipped (`--skip-bad-rows`).
pub fn read_rows(log: &Path, fa: &FitArgs) -> Result<(RigLog<LogRows>, RunInput)> {
    let reading = crate::spinner("reading the log");
    let log_data = read_log_rows_traced(
        log,
        LogOptions {
            skip_bad_rows: fa.skip_bad_rows,
            force_units: fa.force_units,
            memory_limit: None,
        },
    );
    reading.finish_and_clear();
    let (log_data, input) = log_data?;
    for w in &log_data.warnings {
        crate::console::warn(w);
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
    Ok((log_data, input))
}

/// Reads, fits, prints; returns the report (undetermined reports are returned too),
/// the log's rows (its residual rows are read with them) and the log's record.
pub fn fit(
    log: &Path,
    fa: &FitArgs,
    ctx: &FitContext,
) -> Result<(CalibrationReport, LogRows, RunInput)> {
    let settings = fa
        .settings(ctx)
        .map_err(|e| crate::usage(format!("{e:#}")))?;
    let (log_data, input) = read_rows(log, fa)?;
    let mut observer = crate::run::Cli::fitting(fa.verbose);
    let rep = dockcal::pipeline::calibrate(&log_data.rows, &settings, &mut observer);
    observer.finish();
    let mut rep = rep
        .map_err(crate::run::pipeline_error)
        .with_context(|| format!("calibrating {}", log.display()))?;
    rep.source_log = Some(log.display().to_string());
    if !log_data.skipped.is_empty() {
        rep.warnings
            .push(format!("{} bad rows were skipped", log_data.skipped.len()));
    }
    Ok((rep, log_data.rows, input))
}

/// At most this many rows are drawn per panel (every k-th row), outliers always.
pub const PLOT_ROWS: usize = 20_000;

/// The residual plot's panels, `[axis][joint]`, in one pass over `rows`: every
/// `stride`-th row (and every outlier) is drawn; no row is held but those.
pub fn residual_panels(
    rows: impl Iterator<Item = ResidualRow>,
    stride: usize,
) -> [[ResidualPanel; 3]; 3] {
    let mut panels: [[ResidualPanel; 3]; 3] = Default::default();
    for (i, r) in rows.enumerate() {
        let pose = r.cmd.to_deg();
        for (ax, row) in panels.iter_mut().enumerate() {
            if !(r.outlier[ax] || i % stride == 0) {
                continue;
            }
            for (panel, &x) in row.iter_mut().zip(&pose) {
                let p = (x, r.residual_arcsec[ax]);
                if r.outlier[ax] {
                    panel.outliers.push(p);
                } else {
                    panel.inliers.push(p);
                }
            }
        }
    }
    panels
}

/// A fit's residual rows as the report keeps them, with the log's rows they are read with.
#[derive(Clone, Copy)]
pub struct ResidualSource<'a> {
    pub kept: &'a Residuals,
    pub rows: &'a LogRows,
}

impl ResidualSource<'_> {
    /// The report's kept residuals and the log's rows, or an error if the fit kept none.
    pub fn of<'a>(rep: &'a CalibrationReport, rows: &'a LogRows) -> Result<ResidualSource<'a>> {
        let kept = rep
            .residual_stats
            .as_ref()
            .context("the fit kept no residual rows")?;
        Ok(ResidualSource { kept, rows })
    }
}

/// The residual plot (SVG text) of a report fitted with residual rows.
pub fn residual_plot(rep: &CalibrationReport, src: ResidualSource<'_>) -> Result<String> {
    let n = src.kept.len();
    let thinned = if n > PLOT_ROWS {
        format!(" (every {}th row drawn)", n.div_ceil(PLOT_ROWS))
    } else {
        String::new()
    };
    let panels = residual_panels(src.kept.iter(src.rows), n.div_ceil(PLOT_ROWS).max(1));
    residual_plot_titled(rep, &panels, &thinned)
}

/// The residual plot of `panels`, its title naming the log's rows and loss, then `thinned`
/// (what of the rows is drawn).
pub fn residual_plot_titled(
    rep: &CalibrationReport,
    panels: &[[ResidualPanel; 3]; 3],
    thinned: &str,
) -> Result<String> {
    let title = format!(
        "calibration residuals, {} rows, loss {}{thinned}",
        rep.n_rows, rep.loss
    );
    Ok(residuals_svg(&title, panels)?)
}

pub fn run(a: Args) -> Result<u8> {
    if let (Some(p), true) = (
        &a.problem,
        crate::pointing::is_chain_problem(a.problem.as_deref()),
    ) {
        if a.record {
            return Err(crate::usage(
                "--record is not supported for a pointing log (a chain problem file) yet; drop it",
            ));
        }
        let (res, plot) = (a.residuals.as_deref(), a.plot.is_some());
        return crate::pointing::calibrate(&a.log, p, &a.out, res, &a.fit, plot);
    }
    let targets: Vec<&Path> = std::iter::once(a.out.as_path())
        .chain(a.residuals.as_deref())
        .chain(a.plot.as_deref())
        .collect();
    let inputs: Vec<&Path> = std::iter::once(a.log.as_path())
        .chain(a.problem.as_deref())
        .collect();
    let mut out = crate::outputs(&inputs, &targets)?;
    let problem = a.problem.as_deref().map(Problem::load).transpose()?;
    let db = record_db(&a, &out)?;
    let instrument_noise = problem.as_ref().and_then(|p| p.instrument_noise);
    let ctx = FitContext {
        default_loss: Loss::Squared,
        instrument_noise,
        keep_residuals: a.residuals.is_some() || a.plot.is_some(),
        default_terms: TermChoice::default(),
    };
    // The log's hash for the provenance is taken as it is read.
    let (mut rep, rows, log_input) = fit(&a.log, &a.fit, &ctx)?;
    let kept = rep.residual_stats.take();
    if let (Some(t), Some(p)) = (rep.terms.as_mut(), &problem) {
        t.reference = Some(p.reference);
    }
    crate::console::calibration(&rep);
    if !rep.is_determined() {
        eprintln!(
            "error: {}: the log cannot determine the parameters (see NOT DETERMINED above); no calibration written",
            a.log.display()
        );
        return Ok(EXIT_UNDETERMINED);
    }
    let reference = problem.as_ref().map(|p| p.reference).unwrap_or_default();
    crate::refuse_implausible(&a.log, &rep, reference)?;
    let mut provenance = Provenance::new(
        out.run_id(),
        &format!("dockcal {}", crate::compensate::command_line()),
    );
    provenance.log = Some(log_input);
    provenance.problem = problem.as_ref().map(|p| RunInput::of_file(&p.path));
    let file = CalibrationFile {
        report: rep,
        provenance: Some(provenance),
    };
    let json = file.to_json();
    crate::console::document_text(json.clone());
    out.stage(&a.out, json.into_bytes())?;
    let mut rep = file.report;
    rep.residual_stats = kept;
    stage_residuals(&a, &mut out, &mut rep, rows)?;
    let paths: Vec<PathBuf> = targets.iter().map(|p| p.to_path_buf()).collect();
    let hashes = crate::history::staged_hashes(&out, &paths);
    let written = out.commit()?;
    for p in targets {
        crate::outln!("wrote {}", p.display());
    }
    if let (Some(db), Some(problem)) = (db, &problem) {
        let prov = file.provenance.as_ref();
        let r =
            crate::history::Recording::of_provenance("calibrate", prov, problem, &a.rec, &a.log);
        crate::history::record(&db, r, &rep, None, None, hashes, &written)?;
    }
    Ok(0)
}

/// The residual file (streamed into its temporary at the commit, row by row) and the
/// residual plot, staged when asked for.
fn stage_residuals(
    a: &Args,
    out: &mut OutputSet,
    rep: &mut CalibrationReport,
    rows: LogRows,
) -> Result<()> {
    let plot = match &a.plot {
        Some(_) => Some(residual_plot(rep, ResidualSource::of(rep, &rows)?)?),
        None => None,
    };
    if let (Some(p), Some(kept)) = (&a.residuals, rep.residual_stats.take()) {
        let write = move |w: &mut dyn std::io::Write| {
            dockcal::io::residuals::write_residuals_csv(w, kept.iter(&rows))
        };
        out.stage_stream(p, Box::new(write))?;
    }
    if let (Some(p), Some(svg)) = (&a.plot, plot) {
        out.stage(p, svg.into_bytes())?;
    }
    Ok(())
}

/// `--record`'s database, checked before the fit (`None` without `--record`).
fn record_db(a: &Args, out: &OutputSet) -> Result<Option<PathBuf>> {
    if !a.record {
        return Ok(None);
    }
    if a.problem.is_none() {
        return Err(crate::usage(
            "--record needs --problem: the problem file's `[rig] id` (else its name) names the rig in the record",
        ));
    }
    let dir = a.out.parent().unwrap_or(Path::new("."));
    let db = a.rec.db_path(if a.out == Path::new("-") {
        Path::new(".")
    } else {
        dir
    });
    crate::history::check_db(&db, out)?;
    Ok(Some(db))
}
