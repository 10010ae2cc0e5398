//! `dockcal plan`: the poses that calibrate the rig best, in the fewest rig hours.

use anyhow::Result;
use dockcal::io::poses::{plan_json, poses_csv};
use dockcal::io::Problem;
use dockcal::model::{rad_to_arcsec, JointAngles};
use dockcal::plan::{
    grid_poses, plan, Criterion, DesignTerms, LibraryTerms, Method, Plan, PlanReport, PlanRequest,
};
use dockcal::terms::{TermSet, TermValues};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Problem file (joint range, instrument noise, `[plan]` settings); `paper-rig` (the
    /// default) is the built-in one.
    #[arg(long, default_value = "paper-rig")]
    problem: PathBuf,
    /// Design poses N (at least the number of terms).
    #[arg(long, default_value_t = 24)]
    poses: usize,
    /// Term families to design for, comma-separated (paper, mount, target, scale), or
    /// `auto`: every family `run --terms auto` may add.
    #[arg(long, default_value = "auto", value_delimiter = ',')]
    terms: Vec<String>,
    /// The criterion: d (log det), a (trace of the inverse), e (smallest eigenvalue; feature `sdp`).
    #[arg(long, default_value = "d")]
    criterion: Criterion,
    /// How to solve the relaxed design: auto (Clarabel with feature `sdp`, else multiplicative),
    /// multiplicative, clarabel.
    #[arg(long, default_value = "auto")]
    method: Method,
    /// A calibration JSON to linearise at (default: zero errors).
    #[arg(long)]
    prior: Option<PathBuf>,
    /// Space-filling check poses K added to the design (lack of fit, unmodelled terms).
    #[arg(long, default_value_t = 0)]
    check_poses: usize,
    /// Measurements per pose R (consecutive rows).
    #[arg(long, default_value_t = 1)]
    repeats: usize,
    /// The poses file to write.
    #[arg(long, short, default_value = "out/poses.csv")]
    out: PathBuf,
    /// The plan's JSON (default: beside the poses file, `.json`).
    #[arg(long)]
    json_out: Option<PathBuf>,
}

/// The families `--terms` names (`auto`: every family `run --terms auto` may add), or why not.
fn term_set(a: &Args) -> Result<(TermSet, bool)> {
    let given = a.terms.join(",");
    crate::calibrate::check_list("--terms", &given).map_err(crate::usage)?;
    if given.trim() == "auto" {
        return Ok((TermSet::all(), true));
    }
    given.parse::<TermSet>().map(|s| (s, false)).map_err(|e| {
        crate::usage(format!(
            "{e} (expected paper, mount, target, scale or auto)"
        ))
    })
}

pub fn run(a: Args) -> Result<u8> {
    let json_path = a
        .json_out
        .clone()
        .unwrap_or_else(|| a.out.with_extension("json"));
    let mut inputs = vec![a.problem.as_path()];
    inputs.extend(a.prior.as_deref());
    let mut set = crate::outputs(&inputs, &[&a.out, &json_path])?;
    crate::pointing::refuse_chain_problem(&a.problem, "plan")?;
    let problem = Problem::load(&a.problem)?;
    crate::more_inputs(&mut set, crate::problem_inputs(&problem))?;
    let (families, auto) = term_set(&a)?;
    let prior = match &a.prior {
        Some(p) => crate::compensate::read_calibration(p)?
            .parameters
            .term_values(),
        None => TermValues::default(),
    };
    let terms = LibraryTerms {
        set: families,
        prior,
    };
    if auto {
        crate::outln!("terms: designing for {families} (--terms auto: every family `run --terms auto` may fit; name fewer with --terms)");
    } else {
        crate::outln!("terms: designing for {families}");
    }
    let noise_arcsec = problem
        .instrument_noise
        .map(|n| n.map(rad_to_arcsec))
        .unwrap_or([1.0; 3]);
    let req = PlanRequest {
        poses: a.poses,
        criterion: a.criterion,
        check_poses: a.check_poses,
        repeats: a.repeats,
        noise_arcsec,
        method: a.method,
    };
    let p = plan(&terms, &problem.rig.joint_range, &req, &problem.plan)?;
    let grid = grid_poses(&problem.rig.envelope, a.poses);
    let groups: Vec<JointAngles> = problem
        .rig
        .groups
        .iter()
        .map(|&(psi, theta)| JointAngles::new(psi, theta, 0.0))
        .collect();
    let comparisons = vec![
        ("a grid over the envelope".to_string(), grid),
        (format!("the paper's {} groups", groups.len()), groups),
    ];
    let report = PlanReport::new(&p, &req, &terms, &comparisons);
    print_plan(&p, &report, &terms);
    let command = std::env::args().skip(1).collect::<Vec<_>>().join(" ");
    let header = format!(
        "# made by: dockcal {command}; {} design poses, {} check poses, {} repeats",
        a.poses, report.check_poses, a.repeats
    );
    set.stage(&a.out, poses_csv(&[&header], &p.rows()).into_bytes())?;
    let json = plan_json(&report);
    crate::console::document_text(json.clone());
    set.stage(&json_path, json.into_bytes())?;
    set.commit()?;
    crate::outln!(
        "wrote {} ({} rows) and {}",
        a.out.display(),
        report.rows,
        json_path.display()
    );
    Ok(0)
}

fn method_line(p: &Plan) -> String {
    let r = &p.relaxed;
    let how = match r.method {
        Method::Clarabel => format!(
            "Clarabel's PSD cone ({} iterations, status {})",
            r.iterations,
            r.solver_status.as_deref().unwrap_or("?")
        ),
        _ => format!(
            "the multiplicative algorithm with vertex-direction steps ({} iterations)",
            r.iterations
        ),
    };
    let bound = r
        .efficiency_bound
        .map(|b| format!(", certified efficiency >= {b:.5}"))
        .unwrap_or_default();
    format!(
        "relaxed design: {how}{bound}, support {} candidates",
        r.support
    )
}

fn print_plan(p: &Plan, r: &PlanReport, terms: &dyn DesignTerms) {
    crate::outln!(
        "plan: {} {}-optimal poses + {} check poses, x{} repeats = {} rows at {} stops, from {} candidates ({:.3}/{:.3}/{:.3} deg grid)",
        r.design_poses,
        r.criterion.name().to_uppercase(),
        r.check_poses,
        r.repeats,
        r.rows,
        r.stops,
        r.candidates,
        r.candidate_spacing_deg[0],
        r.candidate_spacing_deg[1],
        r.candidate_spacing_deg[2]
    );
    crate::outln!("{}", method_line(p));
    crate::outln!(
        "rounded to {} poses: efficiency {:.5} of the relaxed design{}",
        r.design_poses,
        r.efficiency,
        r.efficiency_bound
            .map(|b| format!(" (>= {b:.5} of the optimum)"))
            .unwrap_or_default()
    );
    let names = terms.names();
    let units = terms.units();
    let head: Vec<String> = names
        .iter()
        .zip(&units)
        .map(|(n, u)| format!("{:>18}", format!("{n}_{u}")))
        .collect();
    crate::outln!("predicted sd:{:>34}{}", "", head.join(""));
    let row = |label: &str, rows: usize, sd: &Option<Vec<f64>>| {
        let cells = match sd {
            Some(v) => v.iter().map(|x| format!("{x:>18.3}")).collect::<String>(),
            None => format!("{:>18}", "undetermined"),
        };
        crate::outln!("  {:<44}{cells}", format!("{label} ({rows} rows)"));
    };
    row(
        "this plan",
        r.rows,
        &Some(r.predicted.iter().map(|t| t.sd).collect()),
    );
    for c in &r.comparisons {
        row(&c.design, c.rows, &c.sd);
    }
    if r.correlations_above_0_9.is_empty() {
        crate::outln!("predicted correlations above 0.9: none");
    } else {
        for c in &r.correlations_above_0_9 {
            crate::outln!("predicted correlation {} / {}: {:+.3}", c.a, c.b, c.rho);
        }
    }
    if r.inseparable.is_empty() {
        crate::outln!("pairs the joint range cannot separate (|rho| > 0.95 here, in the relaxed optimum and with every candidate): none");
    }
    for x in &r.inseparable {
        crate::outln!(
            "cannot separate {} / {}: rho {:+.3} here, {:+.3} in the relaxed optimum, {:+.3} with every candidate: {}",
            x.a, x.b, x.rho, x.rho_relaxed, x.rho_all_candidates, x.reason
        );
    }
    crate::outln!(
        "rig time: {:.0} s travel (nearest neighbour {:.0} s before 2-opt), {:.0} s in all with settling and measuring ({:.2} h)",
        r.travel_time_s,
        r.travel_time_before_2opt_s,
        r.rig_time_s,
        r.rig_time_s / 3600.0
    );
}
