//! `dockcal simulate`: a synthetic log of known truth, and its truth JSON.

use anyhow::{bail, Context, Result};
use dockcal::compensate::CompensationTable;
use dockcal::io::output::OutputSet;
use dockcal::io::table::check_table;
use dockcal::io::Problem;
use dockcal::model::JointAngles;
use dockcal::model::{arcsec_to_rad, ModelKind, PARAM_NAMES};
use dockcal::simulate::{PoseSet, SimulationSpec};
use dockcal::terms::Term;
use std::path::PathBuf;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Poses {
    /// An N x N grid over the envelope's psi and theta (at its lowest phi).
    Grid,
    /// The problem file's groups (the paper's 24 of Table 1), at phi = 0.
    Groups,
    /// Poses drawn uniformly over the envelope.
    Random,
}

#[derive(clap::Args)]
pub struct Args {
    /// Problem file (envelope and groups); `paper-rig` (the default) is the built-in one.
    #[arg(long, default_value = "paper-rig")]
    problem: PathBuf,
    /// Which poses the log visits.
    #[arg(long, value_enum, default_value = "grid")]
    poses: Poses,
    /// Visit the poses of a poses file instead (`dockcal plan`'s POSES.csv:
    /// psi_cmd_deg,theta_cmd_deg,phi_cmd_deg, each inside the joint range).
    #[arg(long, conflicts_with_all = ["poses", "grid_points", "random_poses"])]
    poses_file: Option<PathBuf>,
    /// Points per axis of the grid.
    #[arg(long, default_value_t = 11)]
    grid_points: usize,
    /// The grid is repeated at this many phi, evenly spaced over the envelope's phi range.
    #[arg(long, default_value_t = 1)]
    phi_levels: usize,
    /// Number of random poses.
    #[arg(long, default_value_t = 200)]
    random_poses: usize,
    /// Measurements per pose.
    #[arg(long, default_value_t = 1)]
    repeats: usize,
    /// Noise sigma in arcsec: one value for every axis, or yaw,roll,pitch.
    #[arg(long, default_value = "1.0", value_delimiter = ',')]
    noise_arcsec: Vec<f64>,
    /// Fraction of rows that get an outlier error.
    #[arg(long, default_value_t = 0.0)]
    outlier_fraction: f64,
    /// Sigma of an outlier's extra error (arcsec).
    #[arg(long, default_value_t = 60.0)]
    outlier_arcsec: f64,
    /// Truth parameters in arcsec, as NAME=VALUE,... (names: delta1, delta2, bias_psi, bias_theta, bias_phi);
    /// unnamed ones keep their defaults (25, -18, 12, -9, 6). Any term of the library too:
    /// mount_x, mount_y, target_y, target_z (arcsec), scale_psi, scale_theta, scale_phi (ppm); default 0.
    #[arg(long, value_delimiter = ',')]
    truth: Vec<String>,
    /// Model that makes the attitudes.
    #[arg(long, default_value = "exact")]
    model: ModelKind,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the noise sigmas as the log's sigma columns.
    #[arg(long)]
    sigmas: bool,
    /// Add the joint errors the capture dynamics leave at each pose (`dockcal dynamics`'s model).
    #[arg(long)]
    dynamics: bool,
    /// Measure with this compensation table applied: the commanded columns hold the desired
    /// setpoints and the controller adds the table's offsets (interpolated as its sidecar says).
    #[arg(long, value_name = "TABLE.csv")]
    table: Option<PathBuf>,
    /// The log to write.
    #[arg(long, short, default_value = "out/simulated-log.csv")]
    out: PathBuf,
    /// The truth JSON to write (default: beside the log, `.truth.json`).
    #[arg(long)]
    truth_out: Option<PathBuf>,
}

/// The truth JSON's path: `--truth-out`, or beside the log as `.truth.json`.
fn truth_path(a: &Args) -> PathBuf {
    a.truth_out
        .clone()
        .unwrap_or_else(|| a.out.with_extension("truth.json"))
}

pub fn run(a: Args) -> Result<()> {
    let mut inputs = vec![a.problem.clone()];
    if let Some(t) = &a.table {
        inputs.extend([t.clone(), t.with_extension("json"), t.with_extension("h")]);
    }
    inputs.extend(a.poses_file.clone());
    let refs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
    let mut set = crate::outputs(&refs, &[&truth_path(&a), &a.out])?;
    let problem = Problem::load(&a.problem)?;
    crate::more_inputs(&mut set, crate::problem_inputs(&problem))?;
    let listed = match &a.poses_file {
        Some(p) => Some(dockcal::io::poses::read_poses(
            p,
            Some(&problem.rig.joint_range),
        )?),
        None => None,
    };
    let (mut spec, noise) = spec(&a, &problem).map_err(|e| crate::usage(format!("{e:#}")))?;
    if let Some(l) = listed {
        spec.poses = PoseSet::Listed {
            poses: l.iter().map(|p| p.to_array()).collect(),
        };
    }
    let table = a.table.as_deref().map(applied_table).transpose()?;
    let t = spec.truth.to_arcsec();
    write(&a, &spec, noise, t, &problem, table.as_ref(), set)
}

/// A table to apply, read and checked with its sidecar; the offsets are interpolated as the
/// sidecar says (dockcal's own rule; any other is refused).
pub struct Applied {
    table: CompensationTable,
    note: String,
}

fn applied_table(path: &std::path::Path) -> Result<Applied> {
    let (table, sidecar) = check_table(path)?;
    let rule = if table.is_3d() {
        dockcal::io::sidecar::INTERPOLATION_3D
    } else {
        dockcal::io::sidecar::INTERPOLATION
    };
    let note = match &sidecar {
        Some(s) if s.interpolation != rule || s.sign_convention != dockcal::io::sidecar::SIGN_CONVENTION => {
            return Err(crate::usage(format!(
                "{}: its sidecar says `interpolation`: \"{}\", `sign_convention`: \"{}\"; dockcal applies only \"{rule}\" and \"{}\"",
                path.display(),
                s.interpolation,
                s.sign_convention,
                dockcal::io::sidecar::SIGN_CONVENTION
            )))
        }
        Some(s) => format!(
            "# table applied: {} (run {}): {}; {}; the commanded columns hold the desired setpoints",
            path.display(),
            s.run_id.as_deref().unwrap_or("unknown"),
            s.sign_convention,
            rule
        ),
        None => {
            crate::console::note(format_args!(
                "{}: no sidecar beside it; applying it as dockcal writes tables: {rule}",
                path.display()
            ));
            format!(
                "# table applied: {} (no sidecar): command = desired + offset; {rule}; the commanded columns hold the desired setpoints",
                path.display()
            )
        }
    };
    Ok(Applied { table, note })
}

/// The joint errors of a log measured with `table` applied: the controller adds the
/// table's offset at each desired setpoint (and the φ table's), on top of `other` (the capture dynamics').
fn with_table(
    table: Option<&Applied>,
    poses: &[JointAngles],
    mut other: Vec<[f64; 3]>,
) -> Vec<[f64; 3]> {
    if let Some(t) = table {
        for (e, p) in other.iter_mut().zip(poses) {
            // The whole command rule, the φ table's dφ(φ) included.
            let c = t.table.command(p).to_array();
            let d = p.to_array();
            for k in 0..3 {
                e[k] += c[k] - d[k];
            }
        }
    }
    other
}

fn spec(a: &Args, problem: &Problem) -> Result<(SimulationSpec, [f64; 3])> {
    let noise = match a.noise_arcsec.as_slice() {
        [s] => [*s; 3],
        [y, r, p] => [*y, *r, *p],
        _ => bail!("--noise-arcsec takes one value or three (yaw,roll,pitch)"),
    };
    let mut spec = SimulationSpec {
        poses: match a.poses {
            Poses::Grid => PoseSet::Grid { n: a.grid_points },
            Poses::Groups => PoseSet::Groups {
                points: problem.rig.groups.clone(),
            },
            Poses::Random => PoseSet::Random { n: a.random_poses },
        },
        repeats: a.repeats,
        noise: noise.map(arcsec_to_rad),
        outlier_fraction: a.outlier_fraction,
        outlier_sigma: arcsec_to_rad(a.outlier_arcsec),
        model: a.model,
        seed: a.seed,
        with_sigmas: a.sigmas,
        phi_levels: a.phi_levels,
        ..Default::default()
    };
    let mut t = spec.truth.to_arcsec();
    for item in &a.truth {
        let (name, value) = item
            .split_once('=')
            .with_context(|| format!("--truth `{item}`: expected NAME=VALUE (arcsec)"))?;
        let term = name
            .trim()
            .parse::<Term>()
            .with_context(|| format!("--truth `{item}`"))?;
        let v: f64 = value
            .trim()
            .parse()
            .with_context(|| format!("--truth {name}: `{value}` is not a number"))?;
        match term.param() {
            Some(p) => t[p.index()] = v,
            None => spec.extra_terms[term.index() - 5] = term.from_unit(v),
        }
    }
    spec.truth = dockcal::RigParams::from_array(t.map(arcsec_to_rad));
    spec.validate().map_err(as_flag)?;
    Ok((spec, noise))
}

/// A refused setting of the simulation named by the flag that gave it (`--repeats`,
/// `--truth mount_x`), not by the library's key.
fn as_flag(e: dockcal::simulate::SimulateError) -> dockcal::simulate::SimulateError {
    use dockcal::simulate::SimulateError;
    let SimulateError::Setting(mut s) = e else {
        return e;
    };
    match s.section {
        "simulate" if !s.key.contains(' ') => s.key = format!("--{}", s.key.replace('_', "-")),
        "truth" => s.key = format!("--truth {}", s.key),
        _ => return SimulateError::Setting(s),
    }
    s.section = "";
    SimulateError::Setting(s)
}

fn write(
    a: &Args,
    spec: &SimulationSpec,
    noise: [f64; 3],
    t: [f64; 5],
    problem: &Problem,
    table: Option<&Applied>,
    mut set: OutputSet,
) -> Result<()> {
    let log = if a.dynamics {
        let pb = crate::spinner("simulating the captures at the poses");
        let log = dockcal::simulate::prepare_with(spec, &problem.rig.envelope, |poses| {
            dockcal::dynamics::joint_errors(&problem.rig, &problem.capture, poses)
                .map(|e| with_table(table, poses, e))
        });
        pb.finish_and_clear();
        log
    } else {
        dockcal::simulate::prepare_with(spec, &problem.rig.envelope, |poses| {
            Ok::<_, std::convert::Infallible>(with_table(table, poses, vec![[0.0; 3]; poses.len()]))
        })
    }?;

    let command = std::env::args().skip(1).collect::<Vec<_>>().join(" ");
    let header = format!("# made by: dockcal {command}");
    let truth_line = format!(
        "# truth (arcsec{}): {}; noise (arcsec): {} {} {}",
        if spec.extra_terms.iter().any(|v| *v != 0.0) {
            ", scale terms ppm"
        } else {
            ""
        },
        PARAM_NAMES
            .iter()
            .zip(t)
            .map(|(n, v)| format!("{n}={v}"))
            .chain(
                Term::extra()
                    .iter()
                    .zip(spec.extra_terms)
                    .filter(|(_, x)| *x != 0.0)
                    .map(|(n, x)| format!("{n}={}", n.to_unit(x))),
            )
            .collect::<Vec<_>>()
            .join(" "),
        noise[0],
        noise[1],
        noise[2]
    );
    let mut comments = vec![header, truth_line];
    comments.extend(table.map(|t| t.note.clone()));
    let truth_path = truth_path(a);
    // The rows are drawn twice, the same both times: once for the outliers the truth
    // names, once into the log as it is written (10 million rows are never held).
    let truth = dockcal::simulate::TruthRecord::of_rows(
        spec,
        log.len(),
        log.outlier_rows(),
        format!("dockcal {command}"),
        a.out.display().to_string(),
        a.dynamics,
    );
    crate::console::document(&truth);
    set.stage(
        &truth_path,
        serde_json::to_string_pretty(&truth)?.into_bytes(),
    )?;
    let n = log.len();
    // Written straight into the temporary at the commit (a 10-million-row log is 750 MB).
    let write = move |w: &mut dyn std::io::Write| {
        let c: Vec<&str> = comments.iter().map(String::as_str).collect();
        let rows = log.rows().map(|(m, _)| m);
        dockcal::io::log::write_log_rows(w, &c, log.with_sigmas(), rows)
    };
    set.stage_stream(&a.out, Box::new(write))?;
    set.commit()?;
    crate::outln!(
        "wrote {} ({n} rows) and {}",
        a.out.display(),
        truth_path.display()
    );
    Ok(())
}
