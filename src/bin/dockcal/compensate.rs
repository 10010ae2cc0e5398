//! `dockcal compensate`, `dockcal verify`, `dockcal check-table`: the controller's table.

use anyhow::{Context, Result};
use dockcal::calibrate::CalibrationReport;
use dockcal::compensate::verify::{check_measured, verify_terms};
use dockcal::compensate::{
    Compensation, CompensationSettings, Objective, SolveRecord, Verification,
};
use dockcal::grid::Grid2;
use dockcal::io::log::{read_log, LogOptions};
use dockcal::io::output::OutputSet;
use dockcal::io::provenance::{Provenance, RunInput};
use dockcal::io::results::{CalibrationFile, VerifyFile};
use dockcal::io::sidecar::{
    CalibrationSummary, SidecarTerms, TableSidecar, VerifiedBounds, VerifyReport,
};
use dockcal::io::table::{check_table, TableFiles};
use dockcal::io::Problem;
use dockcal::model::{rad_to_arcsec, Axis};
use dockcal::pipeline::TableArtifacts;
use dockcal::plot::{floor_heatmaps_svg, FloorRow};
use dockcal::settings::Validate;
use std::path::{Path, PathBuf};

/// Options that override the problem file's `[compensation]` settings.
#[derive(clap::Args, Clone, Default)]
pub struct SettingsArgs {
    /// Objective: axis (weighted worst per-axis error, LP) or angle (worst rotation angle, SOCP).
    #[arg(long)]
    objective: Option<Objective>,
    /// Node spacing of the table (deg).
    #[arg(long)]
    grid_spacing_deg: Option<f64>,
    /// Allow an axis to get worse at a point for a lower worst case (the pure minimax).
    #[arg(long)]
    allow_worse: bool,
    /// Also write the table as a C header (TABLE.h).
    #[arg(long)]
    c_header: bool,
    /// Print every Clarabel solve.
    #[arg(long)]
    pub show_solves: bool,
}

#[derive(clap::Args)]
pub struct Args {
    /// The calibration JSON (from `dockcal calibrate`).
    calibration: PathBuf,
    /// Problem file (envelope, joint range, compensation settings).
    #[arg(long, default_value = "paper-rig")]
    problem: PathBuf,
    /// The table to write (CSV); its sidecar goes beside it as .json.
    #[arg(long, short, default_value = "out/compensation.csv")]
    out: PathBuf,
    #[command(flatten)]
    settings: SettingsArgs,
    /// Record the table and its verification in the rig's record database (see --db;
    /// default: dockcal.db beside the table).
    #[arg(long)]
    record: bool,
    #[command(flatten)]
    rec: crate::history::RecordArgs,
}

/// Reads a calibration JSON with its provenance, naming the file, line and column of a
/// bad one; an undetermined calibration is refused.
pub fn read_calibration_file(path: &Path) -> Result<CalibrationFile> {
    let file = CalibrationFile::read(path)?;
    if !file.report.is_determined() {
        return Err(crate::usage(format!(
            "{}: the calibration is undetermined; it cannot be compensated",
            path.display()
        )));
    }
    Ok(file)
}

/// Reads a calibration JSON ([`read_calibration_file`]), without its provenance.
pub fn read_calibration(path: &Path) -> Result<CalibrationReport> {
    Ok(read_calibration_file(path)?.report)
}

/// The compensation settings: the problem file's, overridden by the options, validated.
pub fn settings(problem: &Problem, a: &SettingsArgs) -> Result<CompensationSettings> {
    let mut s = problem.compensation.clone();
    if let Some(o) = a.objective {
        s.objective = o;
    }
    if let Some(g) = a.grid_spacing_deg {
        s.grid_spacing_deg = g;
    }
    if a.allow_worse {
        s.allow_worse = true;
    }
    s.validate().map_err(crate::usage)?;
    s.check_size(&problem.rig.envelope).map_err(crate::usage)?;
    Ok(s)
}

fn grid_deg(g: &Grid2) -> Grid2 {
    Grid2::new(
        g.xs().iter().map(|v| v.to_degrees()).collect(),
        g.ys().iter().map(|v| v.to_degrees()).collect(),
    )
    .expect("a valid grid in degrees")
}

fn stats_line(name: &str, worst: [f64; 3], rms: [f64; 3]) -> String {
    format!(
        "  {name:<22} worst yaw {:>10.4}\"  roll {:>10.4}\"  pitch {:>10.4}\"   RMS {:>9.4}\" {:>9.4}\" {:>9.4}\"",
        worst[0], worst[1], worst[2], rms[0], rms[1], rms[2]
    )
}

/// What the headline's 95 % covers and leaves out (README "What the bound is").
const BOUND_SCOPE: &str = "  (95 % over the uncertainty of the fitted rig-error terms, Student-t draws when the fit estimated its noise scale; it leaves out measurement noise, so a log measured with the table reads worse by about the noise's own worst case, and terms not fitted)";

/// The headline of a verification: the error expected on the real rig (the 95 % bound over
/// the calibration's uncertainty), before and after, per axis.
pub fn headline(v: &Verification) -> Vec<String> {
    let mut out = Vec::new();
    match (v.confidence95_before_arcsec, v.confidence95_worst_arcsec) {
        (Some(b), Some(a)) => {
            out.push("expected on the real rig, worst |error| over the envelope with 95 % confidence over the calibration's uncertainty (arcsec), before -> after:".into());
            for ax in Axis::ALL {
                let k = ax.index();
                out.push(format!("  {:<5} {:>10.4} -> {:>8.4}", ax.name(), b[k], a[k]));
            }
            out.push(BOUND_SCOPE.into());
        }
        _ => out.push("no covariance: the error expected on the real rig is unknown; model-only figures follow".into()),
    }
    out
}

/// Prints a verification: the expected error on the real rig first, then the model-only
/// figures, labelled as such, then where the joint range binds and what floor it leaves.
pub fn print_verification(v: &Verification, lead: bool) {
    if lead {
        for l in headline(v) {
            crate::outln!("{l}");
        }
    }
    crate::outln!(
        "model-only (how well the table matches the fitted model), exact model on {} x {} points{}:",
        v.points[0],
        v.points[1],
        if v.phi_deg.len() > 1 {
            format!(
                " at each of {} phi ({} deg)",
                v.phi_deg.len(),
                v.phi_deg
                    .iter()
                    .map(|f| format!("{f:.6}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        } else {
            String::new()
        }
    );
    crate::outln!(
        "{}",
        stats_line(
            "before (no table)",
            v.before.worst_arcsec,
            v.before.rms_arcsec
        )
    );
    crate::outln!(
        "{}",
        stats_line("after (table)", v.after.worst_arcsec, v.after.rms_arcsec)
    );
    print_binding(v);
    for ax in Axis::ALL {
        let w = v.worse[ax.index()];
        if w.any() {
            crate::console::warn(format_args!(
                "the table makes {ax} worse than no table (by more than 0.01\") at {} of {} points, by up to {:.4}\"{}",
                w.points,
                v.before_errors.len(),
                w.max_arcsec,
                worst_at(&w)
            ));
        }
    }
}

/// Where an axis's worst worsening is, found between the verification points.
fn worst_at(w: &dockcal::compensate::verify::Worse) -> String {
    w.at_deg.map_or(String::new(), |[p, t, f]| {
        format!(" (the worst found over the envelope, at psi {p:.4}, theta {t:.4}, phi {f:.4} deg)")
    })
}

fn print_binding(v: &Verification) {
    if v.binding.is_empty() {
        crate::outln!("  the joint range binds nowhere");
        return;
    }
    for &joint in dockcal::model::Joint::ALL.iter() {
        let at: Vec<_> = v.binding.iter().filter(|b| b.joint == joint).collect();
        if at.is_empty() {
            continue;
        }
        let span = |f: fn(&&dockcal::compensate::verify::Binding) -> f64| {
            at.iter()
                .map(f)
                .fold((f64::MAX, f64::MIN), |(lo, hi), x| (lo.min(x), hi.max(x)))
        };
        let (p, t) = (span(|b| b.psi_deg), span(|b| b.theta_deg));
        crate::outln!(
            "  the {joint} joint range binds at {} points (psi {:.2}..{:.2} deg, theta {:.2}..{:.2} deg)",
            at.len(),
            p.0,
            p.1,
            t.0,
            t.1
        );
    }
    let f = v.binding_floor_arcsec;
    crate::outln!(
        "  floor the joint range leaves there (model-only worst with the table): yaw {:.4}\", roll {:.4}\", pitch {:.4}\"",
        f[0], f[1], f[2]
    );
}

/// Stages the before/after heatmaps of a verification in `set`: per axis, |error| before and
/// after on one log scale whose floor is the axis' 95 % bound on the real rig (the no-worse
/// tolerance without a covariance), at the φ slice with the largest error after.
pub fn write_heatmaps(set: &mut OutputSet, v: &Verification, path: &Path) -> Result<()> {
    let g = grid_deg(&v.grid);
    let worst_of = |e: &[[f64; 3]]| e.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    let k = (0..v.phi_deg.len())
        .max_by(|&i, &j| worst_of(v.slice(i).1).total_cmp(&worst_of(v.slice(j).1)))
        .unwrap_or(0);
    let (before, after) = v.slice(k);
    let phi = v.phi_deg.get(k).copied().unwrap_or(0.0);
    let abs_as = |e: &[[f64; 3]], a: usize| -> Vec<f64> {
        e.iter().map(|x| rad_to_arcsec(x[a]).abs()).collect()
    };
    let data: Vec<(Vec<f64>, Vec<f64>)> = Axis::ALL
        .iter()
        .map(|a| (abs_as(before, a.index()), abs_as(after, a.index())))
        .collect();
    let (floors, what) = match v.confidence95_worst_arcsec {
        Some(b) => (b, "the axis' 95 % bound on the real rig"),
        None => (
            [dockcal::compensate::NO_WORSE_ARCSEC; 3],
            "the 0.01″ no-worse tolerance (no covariance: no 95 % bound)",
        ),
    };
    let rows: Vec<FloorRow> = Axis::ALL
        .iter()
        .zip(&data)
        .zip(floors)
        .map(|((a, (b, af)), floor)| FloorRow {
            axis: a.to_string(),
            before: b,
            after: af,
            floor,
        })
        .collect();
    let svg = floor_heatmaps_svg(
        &format!("|attitude error| at phi = {phi} deg, before and after on one log scale; pale green: at or below the floor, {what}"),
        "psi (deg)",
        "theta (deg)",
        &g,
        &rows,
    )
    .map_err(anyhow::Error::msg)?;
    set.stage(path, svg.into_bytes())?;
    Ok(())
}

pub fn print_solve(r: &SolveRecord) {
    eprintln!(
        "  Clarabel {:<10} step {}: {:<12} {:>3} iterations {:>7.3} s, exact worst {:.6}\" ({})",
        r.stage.name(),
        r.iteration,
        r.status.name(),
        r.clarabel_iterations,
        r.solve_time_s,
        r.exact_worst_arcsec,
        if r.accepted { "accepted" } else { "rejected" }
    );
}

pub fn print_compensation(c: &Compensation, b: &dockcal::compensate::Baseline) {
    let s = &c.settings;
    let unit = if s.objective == Objective::Axis {
        "weighted axis error"
    } else {
        "rotation angle"
    };
    let nodes = c.table.grid();
    let phi = |n: Option<usize>| n.map_or(String::new(), |n| format!(" x {n}"));
    crate::outln!(
        "compensation ({} objective, {}{} x {}{} nodes, {} x {}{} evaluation points):",
        s.objective,
        if c.table.is_3d() {
            "3-D table (psi, theta, phi), "
        } else {
            ""
        },
        nodes.xs().len(),
        nodes.ys().len(),
        phi(c.table.phi_nodes().map(<[f64]>::len)),
        c.evaluation.xs().len(),
        c.evaluation.ys().len(),
        phi(c.evaluation_phi.as_ref().map(Vec::len)),
    );
    crate::outln!(
        "  model-only worst {unit}: before {:.4}\", convex table {:.6}\" (mean {:.6}\"), Newton baseline {:.6}\" (mean {:.6}\")",
        c.worst_before_arcsec, c.worst_after_arcsec, c.mean_after_arcsec, b.worst_arcsec, b.mean_arcsec
    );
    let total: f64 = c.solves.iter().map(|r| r.solve_time_s).sum();
    let iters: u32 = c.solves.iter().map(|r| r.clarabel_iterations).sum();
    crate::outln!(
        "  {} Clarabel solves, {iters} iterations, {total:.3} s; converged: {}",
        c.solves.len(),
        c.converged
    );
    for n in &b.notes {
        crate::console::note(n);
    }
}

/// The files a compensation writes to `out` (the table, its sidecar, the C header if asked).
pub fn table_files<'a>(
    out: &'a Path,
    cal_path: &'a Path,
    command: &'a str,
    sa: &SettingsArgs,
) -> TableFiles<'a> {
    TableFiles {
        path: out,
        made_by: command,
        calibration: cal_path,
        c_header: sa.c_header,
    }
}

/// The command line, for the files' comments.
pub fn command_line() -> String {
    std::env::args().skip(1).collect::<Vec<_>>().join(" ")
}

/// Stages the table of `t`, its sidecar and optionally a C header in `set` (declared
/// there by the caller).
pub fn stage_table(
    set: &mut OutputSet,
    cal_path: &Path,
    cal: &CalibrationReport,
    t: &TableArtifacts,
    problem: &Problem,
    sa: &SettingsArgs,
    out: &Path,
) -> Result<()> {
    let file = out.file_name().map(|n| n.to_string_lossy().into_owned());
    let mut sidecar = TableSidecar::new(
        &file.unwrap_or_default(),
        &t.compensation,
        &t.baseline,
        CalibrationSummary::of(cal_path, cal),
        &t.verification,
        &problem.rig.joint_range,
    );
    sidecar.terms = Some(SidecarTerms::of(&cal.parameters, problem.reference));
    crate::console::document(&sidecar);
    let command = command_line();
    table_files(out, cal_path, &command, sa).stage(
        set,
        &t.compensation.table,
        &t.predicted,
        &sidecar,
    )?;
    Ok(())
}

/// Compensates, compares with the baseline, verifies (the pipeline's table step), prints
/// the figures, and stages the table, its sidecar and optionally a C header in `set`
/// (declared there by the caller). Returns the verification.
pub fn make_table(
    cal_path: &Path,
    cal: &CalibrationReport,
    problem: &Problem,
    sa: &SettingsArgs,
    out: &Path,
    set: &mut OutputSet,
) -> Result<Verification> {
    let s = settings(problem, sa)?;
    let mut observer = crate::run::Cli::compensating(sa.show_solves);
    let t = dockcal::pipeline::compensate(cal, problem, &s, &mut observer).map_err(|e| {
        crate::run::pipeline_error(e).context(format!("compensating {}", cal_path.display()))
    })?;
    drop(observer);
    for l in headline(&t.verification) {
        crate::outln!("{l}");
    }
    print_compensation(&t.compensation, &t.baseline);
    stage_table(set, cal_path, cal, &t, problem, sa, out)?;
    Ok(t.verification)
}

pub fn run(a: Args) -> Result<()> {
    let mut set = crate::outputs(&[&a.calibration, &a.problem], &[])?;
    let command = command_line();
    table_files(&a.out, &a.calibration, &command, &a.settings).declare(&mut set)?;
    crate::print_notes(&set);
    let problem = Problem::load(&a.problem)?;
    crate::more_inputs(&mut set, crate::problem_inputs(&problem))?;
    let db = a.record.then(|| {
        let beside = a.out.parent().filter(|p| !p.as_os_str().is_empty());
        a.rec.db_path(beside.unwrap_or(Path::new(".")))
    });
    if let Some(db) = &db {
        crate::history::check_db(db, &set)?;
    }
    let cal_file = read_calibration_file(&a.calibration)?;
    let cal = cal_file.report.clone();
    settings(&problem, &a.settings)?;
    let verification = make_table(
        &a.calibration,
        &cal,
        &problem,
        &a.settings,
        &a.out,
        &mut set,
    )?;
    let staged: Vec<PathBuf> = [
        a.out.clone(),
        dockcal::io::table::phi_path(&a.out),
        a.out.with_extension("json"),
        a.out.with_extension("h"),
    ]
    .into();
    let hashes = crate::history::staged_hashes(&set, &staged);
    let run_id = set.run_id().to_string();
    let written = set.commit()?;
    print_verification(&verification, false);
    if let Some(db) = &db {
        let prov = cal_file.provenance.as_ref();
        let log_path = prov
            .and_then(|p| p.log.as_ref())
            .map(|l| PathBuf::from(&l.path));
        let r = crate::history::Recording {
            kind: "compensate",
            run_id,
            command: format!("dockcal {command}"),
            identity: crate::run::identity(&problem),
            args: &a.rec,
            // The calibration's own log: a table is no new calibration, and the drift test
            // against the calibration's record is skipped as the same log.
            log: prov.and_then(|p| p.log.clone()),
            problem: Some(RunInput::of_file(&problem.path)),
            log_path: log_path.as_deref().unwrap_or(&a.calibration),
        };
        let figures = serde_json::to_value(VerifiedBounds::from(&verification)).ok();
        crate::history::record(db, r, &cal, figures, None, hashes, &written)?;
    }
    let table_3d = settings(&problem, &a.settings)?
        .for_calibration(&cal.parameters, problem.reference)
        .is_3d();
    let mut wrote = vec![a.out.display().to_string()];
    if !table_3d {
        wrote.push(dockcal::io::table::phi_path(&a.out).display().to_string());
    }
    wrote.push(a.out.with_extension("json").display().to_string());
    if a.settings.c_header {
        wrote.push(a.out.with_extension("h").display().to_string());
    }
    let last = wrote.pop().unwrap_or_default();
    crate::outln!(
        "wrote {}{} and {last}",
        if table_3d {
            "the 3-D table (no phi table) "
        } else {
            ""
        },
        wrote.join(", ")
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct VerifyArgs {
    /// The table (CSV).
    #[arg(long)]
    table: PathBuf,
    /// The calibration JSON the table is verified against.
    #[arg(long)]
    calibration: PathBuf,
    /// A log measured with the table applied (commanded columns = desired setpoints).
    #[arg(long)]
    log: Option<PathBuf>,
    /// Problem file (envelope, joint range, verification density).
    #[arg(long, default_value = "paper-rig")]
    problem: PathBuf,
    /// Output folder for verify.json and verify_heatmaps.svg.
    #[arg(long, short, default_value = "out")]
    out: PathBuf,
    /// Record the verification in the rig's record database (see --db; default: dockcal.db
    /// beside the output folder): with --log, the measured as-left, attached to the run
    /// whose table it verifies.
    #[arg(long)]
    record: bool,
    #[command(flatten)]
    rec: crate::history::RecordArgs,
}

/// `verify --log`: the measured errors beside the predicted ones, with a warning when the
/// log looks as if it was taken without the table.
fn measured_check(
    log: &Path,
    table: &dockcal::compensate::CompensationTable,
    cal: &CalibrationReport,
    vs: &dockcal::compensate::VerifySettings,
) -> Result<dockcal::compensate::verify::MeasuredCheck> {
    let rows = read_log(log, LogOptions::default())?;
    let m = check_measured(table, &vs.error_model(&cal.params), &rows.rows);
    crate::outln!("measured log {} ({} rows):", log.display(), m.n_rows);
    crate::outln!(
        "{}",
        stats_line(
            "predicted, no table",
            m.predicted_before.worst_arcsec,
            m.predicted_before.rms_arcsec
        )
    );
    crate::outln!(
        "{}",
        stats_line(
            "predicted, with table",
            m.predicted_after.worst_arcsec,
            m.predicted_after.rms_arcsec
        )
    );
    crate::outln!(
        "{}",
        stats_line(
            "measured, with table",
            m.measured_after.worst_arcsec,
            m.measured_after.rms_arcsec
        )
    );
    crate::outln!(
        "  RMS of measured - predicted: with the table {:.4}\" {:.4}\" {:.4}\", without it {:.4}\" {:.4}\" {:.4}\"",
        m.rms_vs_predicted_after_arcsec[0],
        m.rms_vs_predicted_after_arcsec[1],
        m.rms_vs_predicted_after_arcsec[2],
        m.rms_vs_predicted_before_arcsec[0],
        m.rms_vs_predicted_before_arcsec[1],
        m.rms_vs_predicted_before_arcsec[2]
    );
    let cut = |before: f64, after: f64| {
        if after > 0.0 && before / after >= 100.0 {
            format!("{:.0}x", before / after)
        } else if after > 0.0 {
            format!("{:.1}x", before / after)
        } else {
            "-".into()
        }
    };
    let (pb, pa, ma) = (
        m.predicted_before.worst_arcsec,
        m.predicted_after.worst_arcsec,
        m.measured_after.worst_arcsec,
    );
    crate::outln!(
        "  worst case cut by the table (predicted without it / with it), predicted vs measured: yaw {} vs {}, roll {} vs {}, pitch {} vs {}",
        cut(pb[0], pa[0]), cut(pb[0], ma[0]), cut(pb[1], pa[1]), cut(pb[1], ma[1]), cut(pb[2], pa[2]), cut(pb[2], ma[2])
    );
    if m.table_seems_not_applied {
        crate::console::warn(format_args!(
            "{}: the measured errors match the uncompensated prediction better than the compensated one: was the table applied when this log was taken?",
            log.display()
        ));
    }
    Ok(m)
}

/// `verify`'s output set (its inputs declared and checked), problem and, with
/// `--record`, its record database (checked before the work).
fn verify_outputs(
    a: &VerifyArgs,
    jp: &Path,
    sp: &Path,
) -> Result<(OutputSet, Problem, Option<PathBuf>)> {
    let side = (
        a.table.with_extension("json"),
        a.table.with_extension("h"),
        dockcal::io::table::phi_path(&a.table),
    );
    let mut inputs = vec![
        a.table.as_path(),
        &side.0,
        &side.1,
        &side.2,
        &a.calibration,
        &a.problem,
    ];
    inputs.extend(a.log.as_deref());
    let mut set = crate::outputs(&inputs, &[jp, sp])?;
    let problem = Problem::load(&a.problem)?;
    crate::more_inputs(&mut set, crate::problem_inputs(&problem))?;
    let db = a.record.then(|| {
        let beside = a.out.parent().filter(|p| !p.as_os_str().is_empty());
        a.rec.db_path(beside.unwrap_or(Path::new(".")))
    });
    if let Some(db) = &db {
        crate::history::check_db(db, &set)?;
    }
    Ok((set, problem, db))
}

pub fn run_verify(a: VerifyArgs) -> Result<()> {
    let (jp, sp) = (a.out.join("verify.json"), a.out.join("verify_heatmaps.svg"));
    let (mut set, problem, db) = verify_outputs(&a, &jp, &sp)?;
    let (table, table_side) = check_table(&a.table)?;
    let cal_file = read_calibration_file(&a.calibration)?;
    let cal = &cal_file.report;
    problem.compensation.validate().map_err(crate::usage)?;
    let vs = problem
        .compensation
        .clone()
        .for_calibration(&cal.parameters, problem.reference)
        .verify_settings();
    if vs.mount != [0.0; 2] && !table.is_3d() {
        crate::console::warn(format_args!(
            "{}: the calibration's instrument mounting is a rig error under reference = \"instrument\", but this is a (psi, theta) table: it cannot follow the mounting's phi dependence; rerun `dockcal compensate` for a 3-D table",
            a.table.display()
        ));
    }
    let v = verify_terms(
        &table,
        &cal.params,
        Some(&dockcal::pipeline::term_covariance(cal).map_err(crate::run::pipeline_error)?),
        &problem.rig.envelope,
        &problem.rig.joint_range,
        &vs,
    )
    .with_context(|| format!("{}: cannot verify this table", a.table.display()))?;
    print_verification(&v, true);
    let mut report = VerifyReport {
        table: a.table.display().to_string(),
        calibration: a.calibration.display().to_string(),
        model: VerifiedBounds::from(&v),
        measured: None,
    };
    if let Some(log) = &a.log {
        report.measured = Some(measured_check(log, &table, cal, &vs)?);
    }
    let mut provenance = Provenance::new(set.run_id(), &format!("dockcal {}", command_line()));
    // The calibration's own log: what the table traces back to.
    provenance.log = cal_file.provenance.as_ref().and_then(|p| p.log.clone());
    provenance.problem = Some(RunInput::of_file(&problem.path));
    provenance.calibration = Some(RunInput::of_file(&a.calibration));
    provenance.table = Some(RunInput::of_file(&a.table));
    provenance.measured_log = a.log.as_deref().map(RunInput::of_file);
    let file = VerifyFile {
        report,
        provenance: Some(provenance),
    };
    let json = file.to_json();
    crate::console::document_text(json.clone());
    set.stage(&jp, json.into_bytes())?;
    write_heatmaps(&mut set, &v, &sp)?;
    let hashes = crate::history::staged_hashes(&set, &[jp.clone(), sp.clone()]);
    let written = set.commit()?;
    crate::outln!("wrote {} and {}", jp.display(), sp.display());
    if let Some(db) = &db {
        let verified_run = table_side
            .and_then(|s| s.run_id)
            .or_else(|| cal_file.provenance.as_ref().map(|p| p.run_id.clone()));
        let figures = verify_record(&file, verified_run);
        // The calibration's own log (in the provenance): a verification is no new
        // calibration, and the drift test against the run it verifies is skipped as the
        // same log.
        let log_path = a.log.as_deref().unwrap_or(&a.calibration);
        let prov = file.provenance.as_ref();
        let r =
            crate::history::Recording::of_provenance("verify", prov, &problem, &a.rec, log_path);
        crate::history::record(db, r, cal, figures.0, figures.1, hashes, &written)?;
    }
    Ok(())
}

/// What `verify --record` keeps: the verification's figures (the model bounds and,
/// with `--log`, the measured check) and, in the record's `as_found` column, the run
/// whose table it verifies with the measured as-left (worst and RMS per axis).
fn verify_record(
    file: &VerifyFile,
    verified_run: Option<String>,
) -> (Option<serde_json::Value>, Option<serde_json::Value>) {
    let r = &file.report;
    let figures = serde_json::to_value(serde_json::json!({
        "model": r.model,
        "measured": r.measured,
    }))
    .ok();
    let left = serde_json::to_value(serde_json::json!({
        "verifies_run": verified_run,
        "table": r.table,
        "as_left_measured": r.measured.as_ref().map(|m| &m.measured_after),
        "measured_rows": r.measured.as_ref().map(|m| m.n_rows),
        "measured_log": file.provenance.as_ref().and_then(|p| p.measured_log.clone()),
    }))
    .ok();
    (figures, left)
}

#[derive(clap::Args)]
pub struct CheckArgs {
    /// The table (CSV); a sidecar beside it (.json) is checked too.
    table: PathBuf,
}

pub fn run_check(a: CheckArgs) -> Result<()> {
    let (t, sidecar) = check_table(&a.table)?;
    if dockcal::io::is_stdin(&a.table) {
        crate::console::note(
            "the table was read from the standard input: its companions (sidecar, C header, phi table) are not checked",
        );
    }
    crate::console::document(&serde_json::json!({
        "table": a.table.display().to_string(),
        "valid": true,
        "nodes": [t.grid().xs().len(), t.grid().ys().len()],
        "phi_nodes": t.phi_nodes().map(<[f64]>::len),
        "largest_offset_deg": t.max_abs_offset().to_degrees(),
        "largest_step_deg": t.max_step().to_degrees(),
        "sidecar_agrees": sidecar.is_some().then_some(true),
    }));
    crate::outln!(
        "{}: valid table, {} x {} nodes, psi {:.4}..{:.4} deg, theta {:.4}..{:.4} deg, largest offset {:.6} deg, largest neighbour step {:.6} deg{}",
        a.table.display(),
        t.grid().xs().len(),
        t.grid().ys().len(),
        t.grid().xs()[0].to_degrees(),
        t.grid().xs()[t.grid().xs().len() - 1].to_degrees(),
        t.grid().ys()[0].to_degrees(),
        t.grid().ys()[t.grid().ys().len() - 1].to_degrees(),
        t.max_abs_offset().to_degrees(),
        t.max_step().to_degrees(),
        if sidecar.is_some() { "; sidecar agrees (grid, offset, smoothness and joint-range limits)" } else { "; no sidecar found" }
    );
    if let Some(f) = t.phi_nodes() {
        crate::outln!(
            "  3-D table: {} phi nodes, {:.4}..{:.4} deg, offsets trilinear in (psi, theta, phi); no phi table",
            f.len(),
            f[0].to_degrees(),
            f[f.len() - 1].to_degrees()
        );
    }
    if let Some(p) = t.phi_table() {
        crate::outln!(
            "  phi table {}: {} phi nodes, {:.6}..{:.6} deg, dphi {:.6}..{:.6} deg (linear in phi)",
            dockcal::io::table::phi_path(&a.table).display(),
            p.nodes().len(),
            p.nodes()[0].to_degrees(),
            p.nodes()[p.nodes().len() - 1].to_degrees(),
            p.values()
                .iter()
                .fold(f64::INFINITY, |m, x| m.min(*x))
                .to_degrees(),
            p.values()
                .iter()
                .fold(f64::NEG_INFINITY, |m, x| m.max(*x))
                .to_degrees(),
        );
    }
    Ok(())
}
