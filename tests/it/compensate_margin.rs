//! No-margin compensation (joint range = envelope) never fails and never hides a worse
//! axis (issue 26, item 4).
//!
//! - A seeded property loop over random calibrations (the paper's five terms uniform in
//!   ±30″) × both objectives × with and without margin: every compensation solves (no
//!   Clarabel failure), and the verification of every table accepted finds no axis worse
//!   than no table beyond 0.01″ anywhere; a table the repair rounds could not keep from
//!   making an axis worse is refused (counted and printed, not a failure). The quick part runs 3 calibrations on 2.5° nodes; the
//!   full 200 on the default 0.5° nodes is ignored (about 5 s per compensation on the
//!   2-core machine; hours in all):
//!   `cargo test --release --test it -- compensate_margin::two_hundred --ignored --nocapture`.
//! - The worst worsening the verification reports (found between its points) against an
//!   independent brute-force evaluation on 1,001 × 1,001 points of one slice.

use dockcal::compensate::verify::Worse;
use dockcal::compensate::worst::{worsening, worst_in_slice};
use dockcal::compensate::{
    compensate, verify, CompensateError, CompensationSettings, ErrorModel, Objective,
    VerifySettings, NO_WORSE_ARCSEC,
};
use dockcal::io::Problem;
use dockcal::model::{JointAngles, ModelKind, RigParams, ARCSEC_PER_RAD};
use dockcal::rig::Rig;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

fn problem() -> Problem {
    Problem::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"))
        .unwrap()
}

/// The paper's five, each uniform in ±30″, seeded.
fn random_calibrations(n: usize, seed: u64) -> Vec<RigParams> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let p: [f64; 5] = std::array::from_fn(|_| rng.random_range(-30.0..30.0));
            RigParams::from_arcsec(p[0], p[1], p[2], p[3], p[4])
        })
        .collect()
}

fn rig(margin: bool) -> Rig {
    let mut rig = problem().rig;
    if !margin {
        rig.joint_range = rig.envelope;
    }
    rig
}

/// Compensates and verifies every calibration × objective × margin; returns the failures
/// (solver errors, and tables accepted that make an axis worse beyond the promise) and the
/// refusals (a table still worse after the repair rounds, refused with the place).
fn failures(params: &[RigParams], spacing: f64) -> (Vec<String>, Vec<String>) {
    let (mut out, mut refused) = (Vec::new(), Vec::new());
    for margin in [false, true] {
        let rig = rig(margin);
        for objective in [Objective::Axis, Objective::Angle] {
            for (i, p) in params.iter().enumerate() {
                let s = CompensationSettings {
                    grid_spacing_deg: spacing,
                    objective,
                    ..Default::default()
                };
                let what = format!("calibration {i} {objective} margin {margin}");
                let r = match compensate(p, ModelKind::Exact, &rig, &s) {
                    Ok(r) => r,
                    Err(e @ CompensateError::MadeWorse { .. }) => {
                        refused.push(format!("{what}: {e}"));
                        continue;
                    }
                    Err(e) => {
                        out.push(format!("{what}: {e}"));
                        continue;
                    }
                };
                let vs = VerifySettings {
                    density: s.verification_density,
                    ..Default::default()
                };
                let v = verify(&r.table, p, None, &rig.envelope, &rig.joint_range, &vs).unwrap();
                if let Some(w) = v.worse.iter().find(|w| w.any()) {
                    out.push(format!("{what}: worse {w:?}"));
                }
            }
        }
    }
    (out, refused)
}

/// Every compensation solves, and every table accepted keeps every axis no worse; the
/// refusals are printed with their count.
#[test]
fn random_calibrations_solve_and_keep_every_axis_no_worse() {
    let (f, refused) = failures(&random_calibrations(3, 26), 2.5);
    eprintln!("{} refused of 12:\n{}", refused.len(), refused.join("\n"));
    assert!(f.is_empty(), "{} failures:\n{}", f.len(), f.join("\n"));
}

/// The full property: 200 calibrations × both objectives × with and without margin on
/// the default nodes.
#[test]
#[ignore = "hours on the 2-core machine; run by hand"]
fn two_hundred_random_calibrations_at_the_default_nodes() {
    let (f, refused) = failures(&random_calibrations(200, 2026), 0.5);
    eprintln!("{} failures, {} refused of 800", f.len(), refused.len());
    eprintln!("{}", refused.join("\n"));
    assert!(f.is_empty(), "{}", f.join("\n"));
}

/// Per axis, the largest worsening (arcsec) of the table on an n × n grid of the slice φ0,
/// brute force, and where.
fn dense_worst(
    t: &dockcal::compensate::CompensationTable,
    m: &ErrorModel,
    rig: &Rig,
    n: usize,
) -> [(f64, f64, f64); 3] {
    let e = rig.envelope;
    let at =
        |iv: dockcal::rig::Interval, k: usize| iv.lo + (iv.hi - iv.lo) * k as f64 / (n - 1) as f64;
    (0..n * n)
        .into_par_iter()
        .map(|k| {
            let (p, q) = (at(e.psi, k / n), at(e.theta, k % n));
            let d = worsening(t, m, &JointAngles::new(p, q, e.phi.lo));
            d.map(|v| (v * ARCSEC_PER_RAD, p, q))
        })
        .reduce(
            || [(f64::NEG_INFINITY, 0.0, 0.0); 3],
            |a, b| std::array::from_fn(|c| if b[c].0 > a[c].0 { b[c] } else { a[c] }),
        )
}

/// A no-margin table (calibration 1 of the audit's kind, angle objective) checked on
/// 1,001 × 1,001 points of its lowest φ slice: the promise holds there, and the search
/// from the verification's points finds the slice's worst worsening to 1e-4″; the same
/// for the pure minimax (`allow_worse`), whose worsening is large.
#[test]
fn the_worst_worsening_matches_a_dense_evaluation() {
    let rig = rig(false);
    let p = RigParams::from_arcsec(-8.44, -25.02, 20.96, -8.13, 29.40);
    for allow_worse in [false, true] {
        let s = CompensationSettings {
            grid_spacing_deg: 2.5,
            objective: Objective::Angle,
            allow_worse,
            ..Default::default()
        };
        let r = compensate(&p, ModelKind::Exact, &rig, &s).unwrap();
        let m = ErrorModel::new(p, ModelKind::Exact);
        let dense = dense_worst(&r.table, &m, &rig, 1001);
        let grid = dockcal::compensate::refine(r.table.grid(), 4);
        let phi0 = rig.envelope.phi.lo;
        let sampled: Vec<[f64; 3]> = grid
            .nodes()
            .map(|(a, b)| worsening(&r.table, &m, &JointAngles::new(a, b, phi0)))
            .collect();
        let found = worst_in_slice(&r.table, &m, &grid, phi0, None, &sampled);
        for a in 0..3 {
            let by = found[a].by * ARCSEC_PER_RAD;
            // What the search returns is the worsening at the point it names.
            let again = worsening(&r.table, &m, &found[a].at)[a] * ARCSEC_PER_RAD;
            eprintln!(
                "allow_worse {allow_worse} axis {a}: found {by:.6}\" at ({:.4}, {:.4}) deg, dense {:.6}\" at ({:.4}, {:.4}) deg",
                found[a].at.psi.to_degrees(),
                found[a].at.theta.to_degrees(),
                dense[a].0,
                dense[a].1.to_degrees(),
                dense[a].2.to_degrees()
            );
            assert_eq!(by, again);
            assert!(
                by >= dense[a].0 - 1e-4,
                "axis {a}: {by} vs dense {:?}",
                dense[a]
            );
            if !allow_worse {
                assert!(dense[a].0 <= NO_WORSE_ARCSEC, "axis {a}: {:?}", dense[a]);
            }
        }
        // The verification's figure is the search's (over every slice), at least the dense one.
        let v = verify(
            &r.table,
            &p,
            None,
            &rig.envelope,
            &rig.joint_range,
            &VerifySettings::default(),
        )
        .unwrap();
        for (a, &w) in v.worse.iter().enumerate() {
            let w: Worse = w;
            assert_eq!(
                w.any(),
                allow_worse && w.max_arcsec > NO_WORSE_ARCSEC,
                "{w:?}"
            );
            if dense[a].0 > NO_WORSE_ARCSEC {
                assert!(w.max_arcsec >= dense[a].0 - 1e-4, "{w:?} vs {:?}", dense[a]);
                assert!(w.at_deg.is_some());
            }
        }
    }
}

/// A refusal names the axis, the amount and the place, and says how to accept it.
#[test]
fn a_refusal_names_where_and_how_to_accept() {
    let e = CompensateError::MadeWorse {
        axis: dockcal::model::Axis::ALL[1],
        by_arcsec: 0.0144,
        at_deg: [1.7, 0.0, 0.0],
        rounds: 3,
    };
    let t = e.to_string();
    assert!(
        t.contains("roll") && t.contains("0.0144") && t.contains("--allow-worse"),
        "{t}"
    );
}
