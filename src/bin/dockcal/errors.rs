//! `dockcal errors`: the paper's worst-case attitude error analysis.

use anyhow::{Context, Result};
use dockcal::analysis::{
    group_worst_cases, largest_at_groups, sweep_envelope, GroupWorstCase, KinematicErrorField,
    Sweep,
};
use dockcal::grid::Grid2;
use dockcal::io::output::OutputSet;
use dockcal::io::{format_csv, paper, Problem};
use dockcal::model::rad_to_arcsec;
use dockcal::plot::{heatmaps_svg, lines_svg, Line, Panel};
use dockcal::rig::{KinematicError, PrintedError};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Problem file (envelope, tolerance d, the paper's tables).
    #[arg(long, default_value = "paper-rig")]
    problem: PathBuf,
    /// Output folder.
    #[arg(long, short, default_value = "out")]
    out: PathBuf,
    /// Points per axis of the dense envelope sweep.
    #[arg(long, default_value_t = 201, value_parser = clap::value_parser!(u32).range(2..=2001))]
    sweep_points: u32,
}

const AXES: [&str; 3] = ["dyaw", "droll", "dpitch"];

/// The paper's tables the analysis reads: Table 2 (required) and Table 3 (optional).
struct Tables {
    table2_path: PathBuf,
    table2: Vec<KinematicError>,
    table3: Option<Vec<PrintedError>>,
}

fn read_tables(a: &Args, problem: &Problem) -> Result<Tables> {
    let table2_path = problem.table2.clone().ok_or_else(|| {
        crate::usage(format!(
            "{}: [paper] table2 is not set: the analysis needs the paper's Table 2",
            a.problem.display()
        ))
    })?;
    let table2 = paper::read_table2(&table2_path)?;
    let table3 = problem
        .table3
        .as_deref()
        .map(paper::read_table3)
        .transpose()?;
    Ok(Tables {
        table2_path,
        table2,
        table3,
    })
}

/// The files the analysis writes, in the order they are renamed into place.
const OUTPUTS: [&str; 4] = [
    "worst_case.csv",
    "worst_case_groups.svg",
    "worst_case_sweep.csv",
    "worst_case_sweep.svg",
];

pub fn run(a: Args) -> Result<()> {
    let targets: Vec<PathBuf> = OUTPUTS.iter().map(|n| a.out.join(n)).collect();
    let t: Vec<&Path> = targets.iter().map(PathBuf::as_path).collect();
    let mut set = crate::outputs(&[&a.problem], &t)?;
    let problem = Problem::load(&a.problem)?;
    crate::more_inputs(&mut set, crate::problem_inputs(&problem))?;
    let tables = read_tables(&a, &problem)?;
    let d = problem.rig.tolerance;
    let groups = group_worst_cases(&tables.table2, tables.table3.as_deref(), d)?;
    print_groups(
        &groups,
        problem.rig.tolerance_arcsec(),
        tables.table3.is_some(),
    );
    let out_groups = write_groups_csv(&mut set, &a, &groups)?;
    let out_fig7 = write_fig7(&mut set, &a.out, &groups)?;

    let field = KinematicErrorField::from_table2(&tables.table2)
        .with_context(|| format!("{}", tables.table2_path.display()))?;
    let n = a.sweep_points as usize;
    let t0 = Instant::now();
    let sweep = sweep_envelope(&field, &problem.rig.envelope, n, d)?;
    let secs = t0.elapsed().as_secs_f64();
    let out_sweep = write_sweep_csv(&mut set, &a.out, &sweep)?;
    let out_svg = write_sweep_svg(&mut set, &a.out, &sweep, problem.rig.tolerance_arcsec())?;
    set.commit()?;
    print_sweep_worst(&sweep, n);
    crate::outln!("sweep of {} points took {:.3} s", n * n, secs);
    for p in [&out_groups, &out_fig7, &out_sweep, &out_svg] {
        crate::console::wrote(p.display());
    }
    crate::outln!(
        "wrote {}, {}, {}, {}",
        out_groups.display(),
        out_fig7.display(),
        out_sweep.display(),
        out_svg.display()
    );
    Ok(())
}

/// A group's row: psi, theta, exact and closed worst cases, the paper's (NaN where absent) (deg).
fn group_row(g: &GroupWorstCase) -> Vec<f64> {
    let p = g
        .paper
        .map(|p| p.map(f64::to_degrees))
        .unwrap_or([f64::NAN; 2]);
    let mut r = vec![g.psi.to_degrees(), g.theta.to_degrees()];
    r.extend(g.exact.map(f64::to_degrees));
    r.extend(g.closed.map(f64::to_degrees));
    r.extend(p);
    r
}

fn print_groups(groups: &[GroupWorstCase], d_arcsec: f64, with_table3: bool) {
    crate::outln!(
        "Worst-case attitude errors at the paper's groups: Table 2 kinematic errors as biases, |delta1| = |delta2| = d = {d_arcsec}\" (deg)"
    );
    crate::outln!(
        "{:>6} {:>6} | {:>10} {:>10} {:>10} | {:>10} {:>10} {:>10} | {:>8} {:>8}",
        "psi",
        "theta",
        "exact dyaw",
        "droll",
        "dpitch",
        "closed dyaw",
        "droll",
        "dpitch",
        "paper dyaw",
        "droll"
    );
    for g in groups {
        let r = group_row(g);
        crate::outln!(
            "{:>6.1} {:>6.1} | {:>10.6} {:>10.6} {:>10.6} | {:>11.6} {:>10.6} {:>10.6} | {:>10.4} {:>8.4}",
            r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9]
        );
    }
    let ge = largest_at_groups(groups).map(rad_to_arcsec);
    crate::outln!(
        "largest at the groups (exact): |dyaw| = {:.3}\", |droll| = {:.3}\", |dpitch| = {:.3}\"",
        ge[0],
        ge[1],
        ge[2]
    );
    if with_table3 {
        crate::console::note(
            "the paper's printed Table 3 disagrees with these numbers; its own Eq. 26 with Table 2 and d = 30\" cannot produce it (docs/MODEL.md, erratum 5). dockcal's numbers are the result."
        );
    }
}

/// OUT/worst_case.csv: the worst case at the groups.
fn write_groups_csv(set: &mut OutputSet, a: &Args, groups: &[GroupWorstCase]) -> Result<PathBuf> {
    let header = [
        "psi_deg",
        "theta_deg",
        "exact_dyaw_deg",
        "exact_droll_deg",
        "exact_dpitch_deg",
        "closed_dyaw_deg",
        "closed_droll_deg",
        "closed_dpitch_deg",
        "paper_dyaw_deg",
        "paper_droll_deg",
    ];
    let rows: Vec<Vec<f64>> = groups.iter().map(group_row).collect();
    let csv = format_csv(
        &[&format!("# dockcal errors --problem {}: worst case over delta1, delta2 = +-d at the paper's groups; paper columns are its printed Table 3 (NaN where absent)", a.problem.display())],
        &header,
        &rows,
    );
    let path = a.out.join("worst_case.csv");
    set.stage(&path, csv.into_bytes())?;
    Ok(path)
}

/// OUT/worst_case_groups.svg: Fig. 7 as the paper draws it, the worst case per axis
/// against theta1, one line per psi1.
fn write_fig7(set: &mut OutputSet, out: &Path, groups: &[GroupWorstCase]) -> Result<PathBuf> {
    let mut psis: Vec<f64> = groups.iter().map(|g| g.psi).collect();
    psis.sort_by(|x, y| x.total_cmp(y));
    psis.dedup();
    let panels: Vec<(String, Vec<Line>)> = ["yaw", "roll", "pitch"]
        .iter()
        .enumerate()
        .map(|(k, axis)| {
            let lines = psis
                .iter()
                .map(|&p| Line {
                    label: format!("psi1 = {:.0} deg", p.to_degrees()),
                    points: groups
                        .iter()
                        .filter(|g| g.psi == p)
                        .map(|g| (g.theta.to_degrees(), rad_to_arcsec(g.exact[k])))
                        .collect(),
                })
                .collect();
            (format!("worst {axis} error (arcsec)"), lines)
        })
        .collect();
    let svg = lines_svg(
        "Worst-case attitude error at the paper's groups (exact chain)",
        "theta1 (deg)",
        &panels,
    )?;
    let path = out.join("worst_case_groups.svg");
    set.stage(&path, svg.into_bytes())?;
    Ok(path)
}

/// OUT/worst_case_sweep.csv: the dense sweep, both models.
fn write_sweep_csv(set: &mut OutputSet, out: &Path, sweep: &Sweep) -> Result<PathBuf> {
    let mut header = vec!["psi_deg".to_string(), "theta_deg".to_string()];
    for m in ["exact", "closed"] {
        for ax in AXES {
            header.push(format!("{m}_{ax}_deg"));
        }
    }
    let rows: Vec<Vec<f64>> = sweep
        .grid
        .nodes()
        .enumerate()
        .map(|(i, (p, t))| {
            let mut r = vec![p.to_degrees(), t.to_degrees()];
            r.extend(
                sweep
                    .exact
                    .iter()
                    .chain(&sweep.closed)
                    .map(|v| v[i].to_degrees()),
            );
            r
        })
        .collect();
    let hdr: Vec<&str> = header.iter().map(String::as_str).collect();
    let csv = format_csv(
        &["# dockcal errors: dense sweep of the envelope; Table 2 kinematic errors interpolated bilinearly between the groups, held constant beyond them"],
        &hdr,
        &rows,
    );
    let path = out.join("worst_case_sweep.csv");
    set.stage(&path, csv.into_bytes())?;
    Ok(path)
}

/// OUT/worst_case_sweep.svg: heatmaps of the exact chain's sweep (arcsec).
fn write_sweep_svg(
    set: &mut OutputSet,
    out: &Path,
    sweep: &Sweep,
    d_arcsec: f64,
) -> Result<PathBuf> {
    let grid_deg = Grid2::new(
        sweep.grid.xs().iter().map(|v| v.to_degrees()).collect(),
        sweep.grid.ys().iter().map(|v| v.to_degrees()).collect(),
    )?;
    let arcsec: Vec<Vec<f64>> = sweep
        .exact
        .iter()
        .map(|v| v.iter().map(|x| rad_to_arcsec(*x)).collect())
        .collect();
    let panels: Vec<Panel> = [
        "yaw error (arcsec)",
        "roll error (arcsec)",
        "pitch error (arcsec)",
    ]
    .iter()
    .zip(&arcsec)
    .map(|(t, v)| Panel {
        title: t.to_string(),
        values: v,
    })
    .collect();
    let svg = heatmaps_svg(
        &format!("Worst-case attitude error over the envelope (exact chain, d = {d_arcsec}\")"),
        "psi (deg)",
        "theta (deg)",
        &grid_deg,
        &panels,
        3,
    )?;
    let path = out.join("worst_case_sweep.svg");
    set.stage(&path, svg.into_bytes())?;
    Ok(path)
}

/// The largest error per axis over the sweep, and where, for both models.
fn print_sweep_worst(sweep: &Sweep, n: usize) {
    for (name, vals) in [("exact", &sweep.exact), ("closed", &sweep.closed)] {
        let w = Sweep::worst(vals, &sweep.grid);
        let s: Vec<String> = AXES
            .iter()
            .zip(w)
            .map(|(ax, (v, p, t))| {
                format!(
                    "{ax} {:+.3}\" at ({:.2}, {:.2}) deg",
                    rad_to_arcsec(v),
                    p.to_degrees(),
                    t.to_degrees()
                )
            })
            .collect();
        crate::outln!(
            "largest over the envelope ({name}, {n}x{n} points): {}",
            s.join("; ")
        );
    }
}
