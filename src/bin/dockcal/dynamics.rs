//! `dockcal dynamics`: the capture simulation of the 24 groups, beside the paper's Table 2.

use anyhow::{Context, Result};
use dockcal::dynamics::{run_groups, Capture, CaptureResult, CaptureSettings};
use dockcal::io::{format_csv, paper, write_atomic, Problem};
use dockcal::plot::{lines_svg, Line};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Problem file (constants and `[capture]` settings).
    #[arg(long, default_value = "problems/paper-rig.toml")]
    problem: PathBuf,
    /// Output folder; results go to DIR/dynamics/.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// The group whose capture is plotted, as psi,theta (deg).
    #[arg(long, default_value = "2,8", value_delimiter = ',', num_args = 2)]
    plot_group: Vec<f64>,
    /// Also measure how much the result depends on each assumption.
    #[arg(long)]
    sensitivity: bool,
}

fn bar(n: usize) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(n as u64);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} groups ({elapsed})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb
}

fn largest(r: &[CaptureResult]) -> [f64; 3] {
    std::array::from_fn(|j| {
        r.iter()
            .map(|g| g.error[j].abs().to_degrees())
            .fold(0.0, f64::max)
    })
}

pub fn run(a: Args) -> Result<()> {
    let problem = Problem::load(&a.problem)?;
    let s = problem.capture.clone();
    let pb = bar(problem.rig.groups.len());
    pb.set_message("capture");
    let t0 = std::time::Instant::now();
    let results = run_groups(&problem.rig, &s, &|| pb.inc(1)).map_err(anyhow::Error::msg)?;
    let secs = t0.elapsed().as_secs_f64();
    pb.finish_and_clear();

    let dir = a.out.join("dynamics");
    let paper2 = problem
        .table2
        .as_deref()
        .map(paper::read_table2)
        .transpose()?;
    println!(
        "kinematic errors after capture (deg): dockcal's capture model beside the paper's Table 2"
    );
    println!(
        "{:>6} {:>6} | {:>10} {:>10} {:>11} | {:>9} {:>9} | {:>7} {:>6}",
        "psi", "theta", "dpsi", "dtheta", "dphi", "paper dpsi", "dtheta", "rest s", "steps"
    );
    let mut rows = Vec::new();
    for g in &results {
        let e = g.error.map(f64::to_degrees);
        let p = paper2
            .as_ref()
            .and_then(|t| {
                t.iter().find(|k| {
                    (k.psi - g.setpoint[0]).abs() < 1e-9 && (k.theta - g.setpoint[1]).abs() < 1e-9
                })
            })
            .map(|k| [k.dpsi.to_degrees(), k.dtheta.to_degrees()])
            .unwrap_or([f64::NAN; 2]);
        println!(
            "{:>6.1} {:>6.1} | {:>10.5} {:>10.5} {:>11.2e} | {:>10.4} {:>9.4} | {:>7.2} {:>6}",
            g.setpoint[0].to_degrees(),
            g.setpoint[1].to_degrees(),
            e[0],
            e[1],
            e[2],
            p[0],
            p[1],
            g.rest_time.unwrap_or(f64::NAN),
            g.stats.accepted
        );
        rows.push(vec![
            g.setpoint[0].to_degrees(),
            g.setpoint[1].to_degrees(),
            e[0],
            e[1],
            e[2],
        ]);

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
        let name = format!(
            "group_psi{}_theta{}.csv",
            g.setpoint[0].to_degrees().round(),
            g.setpoint[1].to_degrees().round()
        );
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
        write_atomic(&dir.join("groups").join(name), csv.as_bytes())?;
    }
    let l = largest(&results);
    println!(
        "largest |dpsi| {:.5}, |dtheta| {:.5}, |dphi| {:.2e} deg; 24 groups in {secs:.3} s",
        l[0], l[1], l[2]
    );
    println!("note: the paper's Table 2 comes from a simulation whose contact geometry and set-up it does not give; dockcal's numbers follow the assumptions stated in the README and src/dynamics/mod.rs");

    let table = format_csv(
        &["# dockcal dynamics: kinematic errors per group (final - commanded), like the paper's Table 2"],
        &["psi_deg", "theta_deg", "dpsi_deg", "dtheta_deg", "dphi_deg"],
        &rows,
    );
    let tpath = dir.join("table2.csv");
    write_atomic(&tpath, table.as_bytes())?;

    // The plot of one capture.
    let (pp, pt) = (a.plot_group[0].to_radians(), a.plot_group[1].to_radians());
    let g = results
        .iter()
        .find(|g| (g.setpoint[0] - pp).abs() < 1e-9 && (g.setpoint[1] - pt).abs() < 1e-9)
        .cloned()
        .map(Ok)
        .unwrap_or_else(|| Capture::new(&problem.rig, pp, pt, &s).and_then(|c| c.run()))
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("--plot-group {},{}", a.plot_group[0], a.plot_group[1]))?;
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
    )
    .map_err(anyhow::Error::msg)?;
    let spath = dir.join("capture.svg");
    write_atomic(&spath, svg.as_bytes())?;

    if a.sensitivity {
        println!("\nsensitivity: largest change of any group's kinematic error when one assumption changes (deg)");
        let base = results;
        let variants: Vec<(&str, CaptureSettings)> = vec![
            (
                "friction regularisation / 3",
                CaptureSettings {
                    friction_regularization_rad_per_s: s.friction_regularization_rad_per_s / 3.0,
                    ..s.clone()
                },
            ),
            (
                "closing travel x 2",
                CaptureSettings {
                    closing_travel_m: 2.0 * s.closing_travel_m,
                    ..s.clone()
                },
            ),
            (
                "initial misalignment x 2",
                CaptureSettings {
                    initial_misalignment_deg: s.initial_misalignment_deg.map(|v| 2.0 * v),
                    ..s.clone()
                },
            ),
            (
                "flank angle beta' 45 deg",
                CaptureSettings {
                    flank_angle_deg: Some(45.0),
                    ..s.clone()
                },
            ),
            (
                "integrator tolerance / 100",
                CaptureSettings {
                    rtol: s.rtol / 100.0,
                    ..s.clone()
                },
            ),
        ];
        for (name, v) in variants {
            let r = run_groups(&problem.rig, &v, &|| {}).map_err(anyhow::Error::msg)?;
            let d: [f64; 3] = std::array::from_fn(|j| {
                r.iter()
                    .zip(&base)
                    .map(|(x, y)| (x.error[j] - y.error[j]).abs().to_degrees())
                    .fold(0.0, f64::max)
            });
            println!(
                "  {name:<30} dpsi {:.2e}  dtheta {:.2e}  dphi {:.2e}",
                d[0], d[1], d[2]
            );
        }
    }
    println!(
        "wrote {}, {}, and {} group histories in {}",
        tpath.display(),
        spath.display(),
        problem.rig.groups.len(),
        dir.join("groups").display()
    );
    Ok(())
}
