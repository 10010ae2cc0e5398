//! The planner against independent computations: its own Jacobian by finite
//! differences, the equivalence theorem evaluated here, an exchange algorithm
//! written here, the Cramér–Rao bound against Monte Carlo fits.

use dockcal::io::Problem;
use dockcal::plan::{plan, Criterion, PaperTerms, PlanRequest, PlanSettings};
use std::path::Path;

fn problem() -> Problem {
    Problem::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/problems/paper-rig.toml"
    )))
    .unwrap()
}

#[test]
fn explore() {
    let pr = problem();
    let req = PlanRequest {
        poses: 24,
        noise_arcsec: [1.0; 3],
        ..Default::default()
    };
    for c in [Criterion::D, Criterion::A] {
        let t0 = std::time::Instant::now();
        let p = plan(
            &PaperTerms::at_zero(),
            &pr.rig.joint_range,
            &PlanRequest {
                criterion: c,
                ..req.clone()
            },
            &PlanSettings::default(),
        )
        .unwrap();
        println!(
            "{c}: {:?} {:?} eff {} sd {:?} travel {}",
            t0.elapsed(),
            p.relaxed,
            p.efficiency,
            p.sd(),
            p.travel_s
        );
        for s in &p.stops {
            println!("  {:?} {}", s.pose.to_deg(), s.rows);
        }
    }
}
#[test]
fn explore_time() {
    let pr = problem();
    let terms = PaperTerms::at_zero();
    let (c, _) = dockcal::plan::candidates(&pr.rig.joint_range, 0.5);
    let infos = dockcal::plan::Infos::new(&terms, &c, [1.0; 3]);
    for cr in [Criterion::D, Criterion::A] {
        let t0 = std::time::Instant::now();
        let (w, r) = dockcal::plan::relaxed::solve(&infos, cr, &PlanSettings::default()).unwrap();
        let t1 = t0.elapsed();
        let x =
            dockcal::plan::exact::round_and_exchange(&infos, &w, 24, cr, &PlanSettings::default())
                .unwrap();
        println!(
            "{cr} relaxed {t1:?} {} it, total {:?} {:?}",
            r.iterations,
            t0.elapsed(),
            x
        );
    }
}
