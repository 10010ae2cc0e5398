//! The one fit engine's report of a term fit (issue 21 item 1): its robust
//! sandwich, written here independently from the residual rows and a
//! finite-difference Jacobian of the measured chain; its degrees of freedom
//! (the fitted terms, not the paper's five); Monte Carlo coverage of its
//! robust σ; and the iterations the schedule adds up over its stages.
//!
//! The full Monte Carlo is `#[ignore]`d:
//! `cargo test --release --test it -- --ignored --nocapture calibrate_engine::`.

use dockcal::calibrate::{
    t95, Calibration, CalibrationReport, CalibrationSettings, CovarianceMethod, Loss,
};
use dockcal::io::Problem;
use dockcal::model::{arcsec_to_rad, Param, RigParams};
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};
use dockcal::terms::{measured_attitude, Term, TermChoice, TermSet, TermValues, N_TERMS};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use statrs::distribution::{ContinuousCDF, FisherSnedecor};

fn envelope() -> dockcal::rig::JointBox {
    Problem::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"))
        .unwrap()
        .rig
        .envelope
}

/// Every term in its unit (arcsec, ppm), as the truth of the pinned `truth_terms_*` cases.
const TRUTH: [f64; N_TERMS] = [
    24.0, -17.5, 22.0, -15.0, 12.0, 20.0, -15.0, 10.0, -12.0, 100.0, -50.0, 80.0,
];

/// A log of `n` random poses, each measured `repeats` times, of the rig with
/// every term at [`TRUTH`].
fn spec(n: usize, repeats: usize, outliers: f64, sigmas: bool, seed: u64) -> SimulationSpec {
    let v = TermValues(std::array::from_fn(|k| Term::ALL[k].from_unit(TRUTH[k])));
    SimulationSpec {
        poses: PoseSet::Random { n },
        repeats,
        noise: [1.0, 1.0, 1.5].map(arcsec_to_rad),
        outlier_fraction: outliers,
        seed,
        with_sigmas: sigmas,
        truth: v.rig_params(),
        extra_terms: std::array::from_fn(|k| v.0[k + 5]),
        ..Default::default()
    }
}

fn all_terms(loss: Loss) -> CalibrationSettings {
    CalibrationSettings {
        loss,
        terms: TermChoice::Set(TermSet::all()),
        ..Default::default()
    }
}

/// Every term's estimate and σ (in its unit) from a report.
fn estimates(rep: &CalibrationReport) -> [(f64, f64); N_TERMS] {
    std::array::from_fn(|k| match Term::ALL[k].param() {
        Some(p) => {
            let e = rep.parameters[p];
            (e.value_arcsec, e.std_arcsec.unwrap())
        }
        None => {
            let e = rep.parameters.extra(Term::ALL[k]).unwrap();
            (e.value, e.std.unwrap())
        }
    })
}

/// The Huber sandwich of a term fit with sigma columns, formed here from the
/// report's residual rows (residuals and IRLS weights ω: ψ = ω·u, ψ′ = 1
/// where ω = 1, else 0) and central differences of the measured chain at the
/// estimate, as docs/MODEL.md §8.1's per-axis sandwich
/// (`calibrate_honesty::per_axis_sandwich`), against the report's σ of every term; and
/// the dof the report gives: the twelve terms' (std_dof = n − 12/3,
/// lack of fit on setpoints − 12/3).
#[test]
fn a_term_fit_reports_its_own_robust_sandwich_and_dof() {
    let log = simulate(&spec(200, 2, 0.05, true, 31), &envelope()).unwrap();
    let s = CalibrationSettings {
        keep_residuals: true,
        ..all_terms(Loss::Huber)
    };
    let rep = Calibration::new(&s).fit(&log.rows).unwrap();
    assert_eq!(rep.covariance_method, Some(CovarianceMethod::Sandwich));
    let v = rep.parameters.term_values();
    let mut terms = Vec::new();
    let (mut s1, mut m) = (0.0, 0.0);
    for (row, res) in log.rows.iter().zip(&rep.residuals) {
        let h = 1e-7;
        let jac: Vec<[f64; 3]> = (0..N_TERMS)
            .map(|k| {
                let (mut up, mut dn) = (v, v);
                up.0[k] += h;
                dn.0[k] -= h;
                let d = measured_attitude(&up, &row.cmd).minus(&measured_attitude(&dn, &row.cmd));
                d.map(|x| x / (2.0 * h))
            })
            .collect();
        let sigma = row.sigma.unwrap();
        for ax in 0..3 {
            let u = arcsec_to_rad(res.residual_arcsec[ax]) / sigma[ax];
            let w = res.weight[ax];
            let (psi, dpsi) = (w * u, if w == 1.0 { 1.0 } else { 0.0 });
            let j = DVector::from_fn(N_TERMS, |k, _| jac[k][ax] / sigma[ax]);
            terms.push((ax, psi, dpsi, j));
            s1 += dpsi;
            m += 1.0;
        }
    }
    assert!(s1 < m, "the loss must down-weight some residuals");
    let cov = crate::calibrate_honesty::per_axis_sandwich(&terms);
    let got = estimates(&rep);
    for (i, t) in Term::ALL.iter().enumerate() {
        let mine = t.to_unit(cov[(i, i)].sqrt());
        let theirs = got[i].1;
        assert!(
            (mine - theirs).abs() < 1e-3 * theirs,
            "{t}: {mine} vs {theirs}"
        );
    }
    let n = log.rows.len() as f64;
    assert_eq!(rep.std_dof, Some(n - 12.0 / 3.0));
    let lof = &rep.lack_of_fit;
    assert_eq!(lof.len(), 3, "repeats give a lack-of-fit test per axis");
    for t in lof {
        assert_eq!(t.dof_pure_error, n - 200.0);
        assert_eq!(t.dof_lack_of_fit, 200.0 - 12.0 / 3.0);
    }
}

/// Per-term coverage of ±t₉₅·σ and the joint 95 % ellipsoid (12 terms, its
/// covariance from the report's σ and term correlations, against 12·F(12,
/// std_dof)) of Huber term fits of `trials` logs of `n` random poses with 1 %
/// outliers, noise not stated.
fn term_coverage(trials: usize, n: usize, seed0: u64) -> ([f64; N_TERMS], f64) {
    let env = envelope();
    let s = all_terms(Loss::Huber);
    let hits: Vec<([bool; N_TERMS], bool)> = (0..trials)
        .into_par_iter()
        .map(|i| {
            let log = simulate(&spec(n, 1, 0.01, false, seed0 + i as u64), &env).unwrap();
            let rep = Calibration::new(&s).fit(&log.rows).unwrap();
            assert_eq!(rep.covariance_method, Some(CovarianceMethod::Sandwich));
            let dof = rep.std_dof.unwrap();
            let e = estimates(&rep);
            let per = std::array::from_fn(|k| (e[k].0 - TRUTH[k]).abs() <= t95(dof) * e[k].1);
            let terms = rep.terms.as_ref().unwrap();
            assert_eq!(terms.term_order, Term::ALL.to_vec());
            let c = DMatrix::from_fn(12, 12, |i, j| {
                terms.correlation[i][j].unwrap() * e[i].1 * e[j].1
            });
            let d = DVector::from_fn(12, |k, _| e[k].0 - TRUTH[k]);
            let q = d.dot(&c.cholesky().unwrap().solve(&d));
            let bound = 12.0 * FisherSnedecor::new(12.0, dof).unwrap().inverse_cdf(0.95);
            (per, q <= bound)
        })
        .collect();
    let t = trials as f64;
    let per = std::array::from_fn(|k| hits.iter().filter(|h| h.0[k]).count() as f64 / t);
    let joint = hits.iter().filter(|h| h.1).count() as f64 / t;
    eprintln!(
        "huber term fits, {trials} logs of {n} random poses, 1 % outliers: coverage per term {per:.3?}, joint {joint:.3}"
    );
    (per, joint)
}

#[test]
fn robust_term_fit_sigmas_cover_quick() {
    // 200 logs: a 95 % coverage has a binomial sd of 1.5 %, so the band is 3 sd wide.
    let (per, joint) = term_coverage(200, 300, 500_000);
    let ok = |c: f64| (0.905..=0.99).contains(&c);
    assert!(per.iter().all(|&c| ok(c)), "per term {per:?}");
    assert!(ok(joint), "joint {joint}");
    // The mean over the 12 terms has a far smaller sd (about 0.5 % if they were
    // independent): σ 25 % too large (covering about 98.6 %) fails here.
    let mean = per.iter().sum::<f64>() / per.len() as f64;
    assert!((0.935..=0.965).contains(&mean), "mean {mean} of {per:?}");
}

#[test]
#[ignore = "Monte Carlo: 1000 logs of 300 random poses, Huber term fits"]
fn robust_term_fit_sigmas_cover_full() {
    // 1000 logs: sd 0.7 %, a band of 3 sd.
    let (per, joint) = term_coverage(1000, 300, 600_000);
    let ok = |c: f64| (0.93..=0.97).contains(&c);
    assert!(per.iter().all(|&c| ok(c)), "per term {per:?}");
    assert!(ok(joint), "joint {joint}");
}

/// The iterations a report gives are those of every solver run of the
/// schedule added up: the plain stage and the axis-weight stage (noise not
/// stated), each run's count as the observer saw it.
#[test]
fn the_iterations_are_every_stage_added_up() {
    let spec = SimulationSpec {
        truth: RigParams::from_arcsec(300.0, -200.0, 150.0, -100.0, 80.0),
        seed: 5,
        ..Default::default()
    };
    let log = simulate(&spec, &envelope()).unwrap();
    let s = CalibrationSettings::default();
    let mut runs = Vec::new();
    let rep = Calibration::new(&s)
        .observer(&mut |it, _| runs.push(it))
        .fit(&log.rows)
        .unwrap();
    assert_eq!(runs.len(), 2, "plain, then the axes re-weighted: {runs:?}");
    assert!(runs.iter().all(|&i| i > 0), "{runs:?}");
    // A product or a difference of the two would not be their sum.
    assert_ne!(runs[0] * runs[1], runs[0] + runs[1]);
    assert_eq!(rep.iterations, runs.iter().sum::<u64>(), "{runs:?}");
    assert!((rep.parameters[Param::Delta1].value_arcsec - 300.0).abs() < 1.0);
}

/// A squared-loss term fit that flags outliers is compared with the Huber fit
/// of the same terms (from its optimum): the report's `robust_comparison`
/// carries every fitted term, and its figures are those of a Huber term fit
/// run on its own from the default start (within 1e-3 of their σ).
#[test]
fn a_term_fit_with_outliers_is_compared_with_its_huber_fit() {
    let log = simulate(&spec(400, 1, 0.03, false, 41), &envelope()).unwrap();
    let rep = Calibration::new(&all_terms(Loss::Squared))
        .fit(&log.rows)
        .unwrap();
    assert!(!rep.outliers.is_empty());
    let cmp = rep.robust_comparison.expect("a Huber comparison");
    let huber = Calibration::new(&all_terms(Loss::Huber))
        .fit(&log.rows)
        .unwrap();
    let want = estimates(&huber);
    for (k, t) in Term::ALL.iter().enumerate() {
        let got = match t.param() {
            Some(p) => cmp[p].value_arcsec,
            None => cmp.extra(*t).expect("every term compared").value,
        };
        let dz = (got - want[k].0).abs() / want[k].1;
        assert!(dz < 1e-3, "{t}: {got} vs {} ({dz:.1e} σ)", want[k].0);
    }
    let w = rep.warnings.join("\n");
    assert!(w.contains("the Huber fit gives (arcsec) delta1"), "{w}");
}
