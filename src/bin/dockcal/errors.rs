//! `dockcal errors`: the paper's worst-case attitude error analysis.

use anyhow::{Context, Result};
use dockcal::analysis::{group_worst_cases, sweep_envelope, KinematicErrorField, Sweep};
use dockcal::grid::Grid2;
use dockcal::io::{format_csv, paper, write_atomic, Problem};
use dockcal::plot::{heatmaps_svg, lines_svg, Line, Panel};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Problem file (envelope, tolerance d, the paper's tables).
    #[arg(long, default_value = "problems/paper-rig.toml")]
    problem: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Points per axis of the dense envelope sweep.
    #[arg(long, default_value_t = 201, value_parser = clap::value_parser!(u32).range(2..=2001))]
    sweep_points: u32,
}

const AXES: [&str; 3] = ["dyaw", "droll", "dpitch"];

pub fn run(a: Args) -> Result<()> {
    let problem = Problem::load(&a.problem)?;
    let t2_path = problem.table2.clone().with_context(|| {
        format!(
            "{}: [paper] table2 is not set: the analysis needs the paper's Table 2",
            a.problem.display()
        )
    })?;
    let table2 = paper::read_table2(&t2_path)?;
    let table3 = problem
        .table3
        .as_deref()
        .map(paper::read_table3)
        .transpose()?;
    let d = problem.rig.tolerance;

    let groups = group_worst_cases(&table2, table3.as_deref(), d)?;
    println!(
        "Worst-case attitude errors at the paper's groups: Table 2 kinematic errors as biases, |delta1| = |delta2| = d = {}\" (deg)",
        problem.rig.tolerance_arcsec()
    );
    println!(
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
    let mut rows = Vec::new();
    for g in &groups {
        let e = g.exact.map(f64::to_degrees);
        let c = g.closed.map(f64::to_degrees);
        let p = g
            .paper
            .map(|p| p.map(f64::to_degrees))
            .unwrap_or([f64::NAN; 2]);
        println!(
            "{:>6.1} {:>6.1} | {:>10.6} {:>10.6} {:>10.6} | {:>11.6} {:>10.6} {:>10.6} | {:>10.4} {:>8.4}",
            g.psi.to_degrees(),
            g.theta.to_degrees(),
            e[0], e[1], e[2], c[0], c[1], c[2], p[0], p[1]
        );
        rows.push(vec![
            g.psi.to_degrees(),
            g.theta.to_degrees(),
            e[0],
            e[1],
            e[2],
            c[0],
            c[1],
            c[2],
            p[0],
            p[1],
        ]);
    }
    let max_at_groups = |f: fn(&dockcal::analysis::GroupWorstCase) -> [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|k| groups.iter().map(|g| f(g)[k].abs()).fold(0.0, f64::max))
    };
    let ge = max_at_groups(|g| g.exact);
    println!(
        "largest at the groups (exact): |dyaw| = {:.3}\", |droll| = {:.3}\", |dpitch| = {:.3}\"",
        ge.map(dockcal::model::rad_to_arcsec)[0],
        ge.map(dockcal::model::rad_to_arcsec)[1],
        ge.map(dockcal::model::rad_to_arcsec)[2]
    );
    if table3.is_some() {
        println!(
            "note: the paper's printed Table 3 disagrees with these numbers; its own Eq. 26 with Table 2 and d = 30\" cannot produce it (MODEL.md, erratum 5). dockcal's numbers are the result."
        );
    }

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
    let csv = format_csv(
        &[&format!("# dockcal errors --problem {}: worst case over delta1, delta2 = +-d at the paper's groups; paper columns are its printed Table 3 (NaN where absent)", a.problem.display())],
        &header,
        &rows,
    );
    let out_groups = a.out.join("worst_case.csv");
    write_atomic(&out_groups, csv.as_bytes())?;

    // Fig. 7 as the paper draws it: the worst case per axis against theta1, one line per psi1.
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
                        .map(|g| {
                            (
                                g.theta.to_degrees(),
                                dockcal::model::rad_to_arcsec(g.exact[k]),
                            )
                        })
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
    )
    .map_err(anyhow::Error::msg)?;
    let out_fig7 = a.out.join("worst_case_groups.svg");
    write_atomic(&out_fig7, svg.as_bytes())?;

    let field = KinematicErrorField::from_table2(&table2)
        .with_context(|| format!("{}", t2_path.display()))?;
    let n = a.sweep_points as usize;
    let t0 = Instant::now();
    let sweep = sweep_envelope(&field, &problem.rig.envelope, n, d)?;
    let secs = t0.elapsed().as_secs_f64();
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
    let out_sweep = a.out.join("worst_case_sweep.csv");
    write_atomic(&out_sweep, csv.as_bytes())?;

    let grid_deg = Grid2::new(
        sweep.grid.xs().iter().map(|v| v.to_degrees()).collect(),
        sweep.grid.ys().iter().map(|v| v.to_degrees()).collect(),
    )
    .map_err(anyhow::Error::msg)?;
    let arcsec: Vec<Vec<f64>> = sweep
        .exact
        .iter()
        .map(|v| {
            v.iter()
                .map(|x| dockcal::model::rad_to_arcsec(*x))
                .collect()
        })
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
        &format!(
            "Worst-case attitude error over the envelope (exact chain, d = {}\")",
            problem.rig.tolerance_arcsec()
        ),
        "psi (deg)",
        "theta (deg)",
        &grid_deg,
        &panels,
        3,
    )
    .map_err(anyhow::Error::msg)?;
    let out_svg = a.out.join("worst_case_sweep.svg");
    write_atomic(&out_svg, svg.as_bytes())?;

    for (name, vals) in [("exact", &sweep.exact), ("closed", &sweep.closed)] {
        let w = Sweep::worst(vals, &sweep.grid);
        let s: Vec<String> = AXES
            .iter()
            .zip(w)
            .map(|(ax, (v, p, t))| {
                format!(
                    "{ax} {:+.3}\" at ({:.2}, {:.2}) deg",
                    dockcal::model::rad_to_arcsec(v),
                    p.to_degrees(),
                    t.to_degrees()
                )
            })
            .collect();
        println!(
            "largest over the envelope ({name}, {n}x{n} points): {}",
            s.join("; ")
        );
    }
    println!("sweep of {} points took {:.3} s", n * n, secs);
    println!(
        "wrote {}, {}, {}, {}",
        out_groups.display(),
        out_fig7.display(),
        out_sweep.display(),
        out_svg.display()
    );
    Ok(())
}
