//! `dockcal dynamics`: the capture simulation of the 24 groups, beside the paper's Table 2.

use anyhow::{Context, Result};
use dockcal::dynamics::{largest_errors, run_groups, sensitivity, Capture, CaptureResult};
use dockcal::io::output::OutputSet;
use dockcal::io::{format_csv, paper, Problem};
use dockcal::plot::{lines_svg, Line};
use dockcal::rig::KinematicError;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Problem file (constants and `[capture]` settings).
    #[arg(long, default_value = "paper-rig")]
    problem: PathBuf,
    /// Output folder; results go to DIR/dynamics/.
    #[arg(long, short, default_value = "out")]
    out: PathBuf,
    /// The group whose capture is plotted, as PSI,THETA (deg; `4,6` or `4 6`).
    #[arg(long, default_value = "2,8", value_delimiter = ',', num_args = 1..=2, value_name = "PSI,THETA")]
    plot_group: Vec<f64>,
    /// Also measure how much the result depends on each assumption.
    #[arg(long)]
    sensitivity: bool,
    /// Also run each reading of the paper's constants (k's unit, n, mu, stiction,
    /// inertia, jaw force) and print what each gives beside Table 2.
    #[arg(long)]
    readings: bool,
    /// Exit 0 even when a capture is incomplete (the warning stays).
    #[arg(long)]
    allow_incomplete: bool,
}

/// Exit code when a capture did not complete (README, exit codes).
const EXIT_INCOMPLETE: u8 = 4;

/// A group's time-history file name.
fn history_name(setpoint: [f64; 2]) -> String {
    format!(
        "group_psi{}_theta{}.csv",
        setpoint[0].to_degrees().round(),
        setpoint[1].to_degrees().round()
    )
}

/// Declares every file the run writes and checks `--plot-group`, before any capture runs.
fn declare(a: &Args, problem: &Problem, set: &mut OutputSet) -> Result<()> {
    let dir = a.out.join("dynamics");
    for g in &problem.rig.groups {
        set.declare(&dir.join("groups").join(history_name([g.0, g.1])))?;
    }
    set.declare(&dir.join("table2.csv"))?;
    set.declare(&dir.join("capture.svg"))?;
    crate::print_notes(set);
    let [pp, pt] = a.plot_group[..] else {
        return Err(crate::usage(format!(
            "--plot-group {}: expected PSI,THETA, two angles (deg), such as 4,6",
            a.plot_group
                .iter()
                .map(f64::to_string)
                .collect::<Vec<_>>()
                .join(",")
        )));
    };
    if !(pp.is_finite() && pt.is_finite()) {
        return Err(crate::usage(format!(
            "--plot-group {pp},{pt}: expected two finite angles (deg)"
        )));
    }
    Capture::new(
        &problem.rig,
        pp.to_radians(),
        pt.to_radians(),
        &problem.capture,
    )
    .map(drop)
    .with_context(|| format!("--plot-group {pp},{pt}"))
}

pub fn run(a: Args) -> Result<u8> {
    let mut set = crate::outputs(&[&a.problem], &[])?;
    let problem = Problem::load(&a.problem)?;
    crate::more_inputs(&mut set, crate::problem_inputs(&problem))?;
    declare(&a, &problem, &mut set)?;
    let pb = crate::progress_bar(problem.rig.groups.len() as u64, "capture", "groups");
    let t0 = std::time::Instant::now();
    let results = run_groups(&problem.rig, &problem.capture, &|| pb.inc(1))?;
    let secs = t0.elapsed().as_secs_f64();
    pb.finish_and_clear();

    let dir = a.out.join("dynamics");
    let paper2 = problem
        .table2
        .as_deref()
        .map(paper::read_table2)
        .transpose()?;
    print_table(&results, paper2.as_deref(), secs);
    for g in &results {
        write_history(&mut set, &dir, g)?;
    }
    let tpath = write_table2(&mut set, &dir, &results)?;
    let spath = write_plot(&mut set, &dir, &a, &problem, &results)?;
    set.commit()?;
    if a.sensitivity {
        print_sensitivity(&problem, &results)?;
    }
    if a.readings {
        print_readings(&problem, paper2.as_deref())?;
    }
    for p in [&tpath, &spath] {
        crate::console::wrote(p.display());
    }
    crate::console::wrote(dir.join("groups").display());
    crate::outln!(
        "wrote {}, {}, and {} group histories in {}",
        tpath.display(),
        spath.display(),
        problem.rig.groups.len(),
        dir.join("groups").display()
    );
    let incomplete: Vec<&CaptureResult> = results
        .iter()
        .filter(|g| !g.diagnostics.complete())
        .collect();
    for g in &incomplete {
        crate::console::warn(format_args!(
            "group psi1 = {:.1} deg, theta1 = {:.1} deg: incomplete capture ({}); its kinematic error is not a result",
            g.setpoint[0].to_degrees(),
            g.setpoint[1].to_degrees(),
            g.diagnostics.why_incomplete().unwrap_or_default()
        ));
    }
    if incomplete.is_empty() || a.allow_incomplete {
        Ok(0)
    } else {
        eprintln!(
            "error: {} of {} captures incomplete (exit {EXIT_INCOMPLETE}; --allow-incomplete to accept)",
            incomplete.len(),
            results.len()
        );
        Ok(EXIT_INCOMPLETE)
    }
}

/// `--readings`: what each reading of the paper's constants gives, beside Table 2.
fn print_readings(problem: &Problem, paper2: Option<&[KinematicError]>) -> Result<()> {
    let pb =
        crate::spinner("readings: running the captures with each reading of the paper's constants");
    let readings = dockcal::dynamics::readings(&problem.rig, &problem.capture);
    pb.finish_and_clear();
    crate::outln!("\nreadings: the largest kinematic errors (deg) each reading of the paper's constants gives");
    crate::outln!(
        "  {:<62} {:>9} {:>9} {:>12} {:>10}",
        "reading",
        "|dpsi|",
        "|dtheta|",
        "dead band",
        "incomplete"
    );
    if let Some(t) = paper2 {
        let big = |f: fn(&KinematicError) -> f64| {
            t.iter()
                .map(|k| f(k).abs())
                .fold(0.0, f64::max)
                .to_degrees()
        };
        crate::outln!(
            "  {:<62} {:>9.5} {:>9.5}",
            "the paper's Table 2",
            big(|k| k.dpsi),
            big(|k| k.dtheta)
        );
    }
    for r in readings? {
        let s = r.summary;
        let band = s.largest_dead_band[0]
            .max(s.largest_dead_band[1])
            .to_degrees();
        crate::outln!(
            "  {:<62} {:>9.5} {:>9.5} {:>12.2e} {:>7}/{}",
            r.label,
            s.largest[0].to_degrees(),
            s.largest[1].to_degrees(),
            band,
            s.incomplete,
            s.groups
        );
    }
    crate::outln!("  (dead band: the largest M_xi/K, the distance from the centre within which friction can hold the mechanism)");
    Ok(())
}

/// The paper's (dpsi, dtheta) (deg) at a group's setpoint, NaN where Table 2 lacks it.
fn paper_at(paper2: Option<&[KinematicError]>, setpoint: [f64; 3]) -> [f64; 2] {
    paper2
        .and_then(|t| {
            t.iter().find(|k| {
                (k.psi - setpoint[0]).abs() < 1e-9 && (k.theta - setpoint[1]).abs() < 1e-9
            })
        })
        .map(|k| [k.dpsi.to_degrees(), k.dtheta.to_degrees()])
        .unwrap_or([f64::NAN; 2])
}

/// The table of kinematic errors per group beside the paper's Table 2, and the largest.
fn print_table(results: &[CaptureResult], paper2: Option<&[KinematicError]>, secs: f64) {
    crate::outln!(
        "kinematic errors after capture (deg): dockcal's capture model beside the paper's Table 2"
    );
    crate::outln!(
        "{:>6} {:>6} | {:>10} {:>10} {:>11} | {:>9} {:>9} | {:>9} {:>9} {:>8} | {:>7} {:>6}",
        "psi",
        "theta",
        "dpsi",
        "dtheta",
        "dphi",
        "paper dpsi",
        "dtheta",
        "band psi",
        "band th",
        "complete",
        "rest s",
        "steps"
    );
    for g in results {
        let e = g.error.map(f64::to_degrees);
        let p = paper_at(paper2, g.setpoint);
        let band = g
            .diagnostics
            .dead_band
            .map(|b| b.map_or(f64::INFINITY, f64::to_degrees));
        crate::outln!(
            "{:>6.1} {:>6.1} | {:>10.5} {:>10.5} {:>11.2e} | {:>10.4} {:>9.4} | {:>9.2e} {:>9.2e} {:>8} | {:>7.2} {:>6}",
            g.setpoint[0].to_degrees(),
            g.setpoint[1].to_degrees(),
            e[0],
            e[1],
            e[2],
            p[0],
            p[1],
            band[0],
            band[1],
            if g.diagnostics.complete() { "yes" } else { "NO" },
            g.rest_time.unwrap_or(f64::NAN),
            g.stats.accepted
        );
    }
    let l = largest_errors(results).map(f64::to_degrees);
    crate::outln!(
        "largest |dpsi| {:.5}, |dtheta| {:.5}, |dphi| {:.2e} deg; 24 groups in {secs:.3} s",
        l[0],
        l[1],
        l[2]
    );
    crate::console::note("the paper's Table 2 comes from a simulation whose contact geometry and set-up it does not give; dockcal's numbers follow the assumptions stated in the README and src/dynamics/mod.rs");
}

/// DIR/groups/group_psiP_thetaT.csv: one capture's time history.
fn write_history(set: &mut OutputSet, dir: &Path, g: &CaptureResult) -> Result<()> {
    let hist: Vec<Vec<f64>> = g
        .history
        .iter()
        .map(|h| {
            let mut r = vec![h.t];
            r.extend(
                h.q.iter()
                    .zip(&g.setpoint)
                    .map(|(q, s)| (q - s).to_degrees()),
            );
            r.extend(h.qd.iter().map(|v| v.to_degrees()));
            r.extend(h.forces);
            r
        })
        .collect();
    let name = history_name([g.setpoint[0], g.setpoint[1]]);
    let csv = format_csv(
        &[&format!(
            "# dockcal dynamics: capture of group psi1 = {:.1} deg, theta1 = {:.1} deg; angles are the misalignment from the setpoint; forces per jaw",
            g.setpoint[0].to_degrees(),
            g.setpoint[1].to_degrees()
        )],
        &[
            "t_s", "dpsi_deg", "dtheta_deg", "dphi_deg", "psi_rate_deg_per_s", "theta_rate_deg_per_s", "phi_rate_deg_per_s",
            "force_psi_plus_n", "force_psi_minus_n", "force_theta_plus_n", "force_theta_minus_n",
        ],
        &hist,
    );
    set.stage(&dir.join("groups").join(name), csv.into_bytes())?;
    Ok(())
}

/// The columns of DIR/table2.csv.
pub const TABLE2_COLUMNS: [&str; 15] = [
    "psi_deg",
    "theta_deg",
    "dpsi_deg",
    "dtheta_deg",
    "dphi_deg",
    "complete",
    "at_rest",
    "end_time_s",
    "jaw_force_n",
    "dead_band_psi_deg",
    "dead_band_theta_deg",
    "residual_over_dead_band_psi",
    "residual_over_dead_band_theta",
    "at_dead_band_psi",
    "at_dead_band_theta",
];

/// DIR/table2.csv: the kinematic errors per group and the diagnostics.
fn write_table2(set: &mut OutputSet, dir: &Path, results: &[CaptureResult]) -> Result<PathBuf> {
    let flag = |b: bool| if b { 1.0 } else { 0.0 };
    let rows: Vec<Vec<f64>> = results
        .iter()
        .map(|g| {
            let d = &g.diagnostics;
            let e = g.error.map(f64::to_degrees);
            // No contact stiffness: no dead band to speak of (written as 0, ratio 0).
            let band = d.dead_band.map(|b| b.map_or(0.0, f64::to_degrees));
            let ratio = d
                .residual_over_dead_band(&g.error)
                .map(|r| r.unwrap_or(0.0));
            let at = d.at_dead_band(&g.error);
            vec![
                g.setpoint[0].to_degrees(),
                g.setpoint[1].to_degrees(),
                e[0],
                e[1],
                e[2],
                flag(d.complete()),
                flag(d.at_rest),
                g.end_time,
                d.jaw_force,
                band[0],
                band[1],
                ratio[0],
                ratio[1],
                flag(at[0]),
                flag(at[1]),
            ]
        })
        .collect();
    let table = format_csv(
        &["# dockcal dynamics: kinematic errors per group (final - commanded), like the paper's Table 2; complete, at_rest, at_dead_band_* are 1 or 0; dead band = M_xi/K"],
        &TABLE2_COLUMNS,
        &rows,
    );
    let tpath = dir.join("table2.csv");
    set.stage(&tpath, table.into_bytes())?;
    Ok(tpath)
}

/// DIR/capture.svg: the misalignment and contact forces of the `--plot-group` capture
/// (one of the groups, or simulated for it).
fn write_plot(
    set: &mut OutputSet,
    dir: &Path,
    a: &Args,
    problem: &Problem,
    results: &[CaptureResult],
) -> Result<PathBuf> {
    let (pp, pt) = (a.plot_group[0].to_radians(), a.plot_group[1].to_radians());
    let found = results
        .iter()
        .find(|g| (g.setpoint[0] - pp).abs() < 1e-9 && (g.setpoint[1] - pt).abs() < 1e-9)
        .cloned();
    let g = match found {
        Some(g) => g,
        None => Capture::new(&problem.rig, pp, pt, &problem.capture)
            .and_then(|c| c.run())
            .with_context(|| format!("--plot-group {},{}", a.plot_group[0], a.plot_group[1]))?,
    };
    let ang = |j: usize, name: &str| Line {
        label: name.into(),
        points: g
            .history
            .iter()
            .map(|h| (h.t, (h.q[j] - g.setpoint[j]).to_degrees()))
            .collect(),
    };
    let force = |k: usize, name: &str| Line {
        label: name.into(),
        points: g.history.iter().map(|h| (h.t, h.forces[k])).collect(),
    };
    let svg = lines_svg(
        &format!(
            "Capture of group psi1 = {:.1} deg, theta1 = {:.1} deg",
            a.plot_group[0], a.plot_group[1]
        ),
        "time since first contact (s)",
        &[
            (
                "misalignment (deg)".into(),
                vec![ang(0, "dpsi"), ang(1, "dtheta"), ang(2, "dphi")],
            ),
            (
                "contact force per jaw (N)".into(),
                vec![
                    force(0, "psi flank +"),
                    force(1, "psi flank -"),
                    force(2, "theta flank +"),
                    force(3, "theta flank -"),
                ],
            ),
        ],
    )?;
    let spath = dir.join("capture.svg");
    set.stage(&spath, svg.into_bytes())?;
    Ok(spath)
}

/// `--sensitivity`: the largest change of any group's error per varied assumption.
fn print_sensitivity(problem: &Problem, base: &[CaptureResult]) -> Result<()> {
    let pb = crate::spinner("sensitivity: rerunning the captures with each assumption changed");
    let varied = sensitivity(&problem.rig, &problem.capture, base);
    pb.finish_and_clear();
    crate::outln!("\nsensitivity: largest change of any group's kinematic error when one assumption changes (deg)");
    for v in varied? {
        let d = v.largest_change.map(f64::to_degrees);
        crate::outln!(
            "  {:<30} dpsi {:.2e}  dtheta {:.2e}  dphi {:.2e}",
            v.assumption,
            d[0],
            d[1],
            d[2]
        );
    }
    Ok(())
}
