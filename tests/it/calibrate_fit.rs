//! The fit against independent truths: Monte Carlo coverage and spread against the
//! Cramér–Rao bound, docs/MODEL.md §5.3's bound table, the two models, identifiability, robustness.

use dockcal::calibrate::{calibrate, cramer_rao_std, CalibrationSettings, Loss, Status};
use dockcal::io::Problem;
use dockcal::model::{
    arcsec_to_rad, rad_to_arcsec, JointAngles, ModelKind, Param, RigParams, PARAM_NAMES,
};
use dockcal::rig::Measurement;
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};
use rayon::prelude::*;

/// The largest |estimate − truth| over the five parameters (arcsec).
fn largest_error_arcsec(estimate: &RigParams, truth: &RigParams) -> f64 {
    estimate
        .to_arcsec()
        .iter()
        .zip(truth.to_arcsec())
        .map(|(g, t)| (g - t).abs())
        .fold(0.0, f64::max)
}

fn envelope() -> dockcal::rig::JointBox {
    Problem::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"))
        .unwrap()
        .rig
        .envelope
}

fn groups() -> Vec<(f64, f64)> {
    [2.0f64, 4.0, 6.0, 10.0]
        .iter()
        .flat_map(|&p| (0..6).map(move |t| (p.to_radians(), (2.0 * t as f64).to_radians())))
        .collect()
}

/// Runs `trials` seeded fits and checks 95 % coverage and spread against the CRB.
fn monte_carlo(with_sigmas: bool, noise: [f64; 3], seed0: u64) {
    let env = envelope();
    let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let trials = 1200;
    let base = SimulationSpec {
        poses: PoseSet::Grid { n: 8 },
        repeats: 1,
        noise: noise.map(arcsec_to_rad),
        truth,
        with_sigmas,
        ..Default::default()
    };
    let settings = CalibrationSettings::default();
    let results: Vec<([f64; 5], [f64; 5], [f64; 5])> = (0..trials)
        .into_par_iter()
        .map(|t| {
            let spec = SimulationSpec {
                seed: seed0 + t as u64,
                ..base.clone()
            };
            let log = simulate(&spec, &env).unwrap();
            let rep = calibrate(&log.rows, &settings).unwrap();
            assert_eq!(rep.status, Status::Converged);
            let p: [_; 5] = std::array::from_fn(|k| rep.parameters[Param::ALL[k]]);
            let hw: [f64; 5] =
                std::array::from_fn(|k| rep.half_width95_arcsec(Param::ALL[k]).unwrap());
            (
                p.map(|e| e.value_arcsec),
                p.map(|e| e.std_arcsec.unwrap()),
                hw,
            )
        })
        .collect();
    let cmds: Vec<JointAngles> = simulate(&base, &env)
        .unwrap()
        .rows
        .iter()
        .map(|m| m.cmd)
        .collect();
    let crb = cramer_rao_std(&cmds, &truth, base.noise, ModelKind::Exact, &[None; 5]);
    let truth_as = truth.to_arcsec();
    for k in 0..5 {
        let covered = results
            .iter()
            .filter(|(v, _, hw)| (v[k] - truth_as[k]).abs() <= hw[k])
            .count();
        let coverage = covered as f64 / trials as f64;
        let mean = results.iter().map(|r| r.0[k]).sum::<f64>() / trials as f64;
        let spread = (results.iter().map(|r| (r.0[k] - mean).powi(2)).sum::<f64>()
            / (trials - 1) as f64)
            .sqrt();
        let bound = rad_to_arcsec(crb[k].unwrap());
        eprintln!(
            "{} sigmas={with_sigmas}: coverage {:.3}, spread {spread:.4}\" vs CRB {bound:.4}\" (ratio {:.3}), bias {:+.4}\"",
            PARAM_NAMES[k],
            coverage,
            spread / bound,
            mean - truth_as[k]
        );
        assert!(
            (0.93..=0.97).contains(&coverage),
            "{}: coverage {coverage}",
            PARAM_NAMES[k]
        );
        assert!(
            (spread / bound - 1.0).abs() < 0.10,
            "{}: spread {spread} vs CRB {bound}",
            PARAM_NAMES[k]
        );
    }
}

#[test]
fn monte_carlo_coverage_and_crb_without_sigmas() {
    monte_carlo(false, [1.0, 1.5, 2.0], 10_000);
}

#[test]
fn monte_carlo_coverage_and_crb_with_sigmas() {
    monte_carlo(true, [1.0, 1.0, 1.0], 50_000);
}

/// docs/MODEL.md §5.3: 24 groups with σ = 1″ give std(δ) ≈ 3.96″, Δψ 0.20″, Δθ 0.43″, Δφ 0.43″;
/// an 11 × 11 grid 1.65″, 0.09″, 0.17″, 0.17″. The fit's reported std (absolute sigmas) must match.
#[test]
fn reported_std_matches_model_md_table() {
    let env = envelope();
    for (poses, want) in [
        (
            PoseSet::Groups { points: groups() },
            [3.96, 3.96, 0.20, 0.43, 0.43],
        ),
        (PoseSet::Grid { n: 11 }, [1.65, 1.65, 0.09, 0.17, 0.17]),
    ] {
        let spec = SimulationSpec {
            poses,
            truth: RigParams::from_arcsec(30.0, 30.0, 0.0, 0.0, 0.0),
            with_sigmas: true,
            seed: 7,
            ..Default::default()
        };
        let log = simulate(&spec, &env).unwrap();
        let rep = calibrate(&log.rows, &CalibrationSettings::default()).unwrap();
        for (k, w) in want.iter().enumerate() {
            let got = rep.parameters[Param::ALL[k]].std_arcsec.unwrap();
            assert!(
                (got - w).abs() <= 0.02 * w + 0.005,
                "{}: {got} vs {w}",
                PARAM_NAMES[k]
            );
        }
        // docs/MODEL.md §5.3 (why: §5.2): δ₁ correlates with Δφ and δ₂ with Δθ, ρ ≈ 0.88 (24 groups).
        if rep.n_rows == 24 {
            assert!((rep.correlation[0][4].unwrap().abs() - 0.88).abs() < 0.02);
            assert!((rep.correlation[1][3].unwrap().abs() - 0.88).abs() < 0.02);
        }
    }
}

fn noiseless(truth: RigParams, model: ModelKind, n: usize) -> Vec<Measurement> {
    let spec = SimulationSpec {
        poses: PoseSet::Random { n },
        truth,
        model,
        noise: [0.0; 3],
        seed: 3,
        ..Default::default()
    };
    simulate(&spec, &envelope()).unwrap().rows
}

#[test]
fn closed_and_exact_fits_agree_for_small_tilts() {
    let spec = SimulationSpec {
        poses: PoseSet::Random { n: 300 },
        truth: RigParams::from_arcsec(60.0, -55.0, 20.0, -15.0, 10.0),
        seed: 11,
        ..Default::default()
    };
    let rows = simulate(&spec, &envelope()).unwrap().rows;
    let fit = |m| {
        calibrate(
            &rows,
            &CalibrationSettings {
                model: m,
                ..Default::default()
            },
        )
        .unwrap()
        .params
        .to_arcsec()
    };
    let (e, c) = (fit(ModelKind::Exact), fit(ModelKind::Closed));
    for k in 0..5 {
        assert!(
            (e[k] - c[k]).abs() < 0.01,
            "{}: exact {} closed {}",
            PARAM_NAMES[k],
            e[k],
            c[k]
        );
    }
}

#[test]
fn large_tilt_exact_recovers_closed_is_biased_and_says_so() {
    let truth = RigParams::from_deg(1.0, -1.0, 0.01, -0.02, 0.015);
    let rows = noiseless(truth, ModelKind::Exact, 200);
    let exact = calibrate(&rows, &CalibrationSettings::default()).unwrap();
    for (g, t) in exact.params.to_arcsec().iter().zip(truth.to_arcsec()) {
        assert!((g - t).abs() < 1e-6, "exact {g} vs {t}");
    }
    let closed = calibrate(
        &rows,
        &CalibrationSettings {
            model: ModelKind::Closed,
            ..Default::default()
        },
    )
    .unwrap();
    let bias = largest_error_arcsec(&closed.params, &truth);
    assert!(bias > 1.0, "closed-form bias {bias}\"");
    assert!(
        closed
            .residual_rms_arcsec
            .to_array()
            .iter()
            .any(|r| *r > 0.5),
        "{:?}",
        closed.residual_rms_arcsec
    );
    assert!(
        closed
            .warnings
            .iter()
            .any(|w| w.contains("first order in delta")),
        "{:?}",
        closed.warnings
    );
}

#[test]
fn single_psi_cannot_determine_the_tilts() {
    for psi in [0.0, 5.0] {
        let mut rows = Vec::new();
        let truth = RigParams::from_arcsec(20.0, 10.0, 5.0, 3.0, 2.0);
        for t in 0..6 {
            for f in 0..3 {
                let cmd = JointAngles::from_deg(psi, 2.0 * t as f64, 5.0 * f as f64);
                rows.push(Measurement {
                    line: rows.len() + 2,
                    cmd,
                    att: ModelKind::Exact.attitude(&truth, &cmd),
                    sigma: None,
                });
            }
        }
        let rep = calibrate(&rows, &CalibrationSettings::default()).unwrap();
        assert!(!rep.is_determined(), "psi = {psi}");
        let text = rep.identifiability.undetermined.join(" ");
        assert!(text.contains("delta1") && text.contains("delta2"), "{text}");
        assert!(text.contains("every pose has psi"), "{text}");
        // Holding the tilts makes the rest determined.
        let mut s = CalibrationSettings::default();
        s.fix(Param::Delta1, 0.0).unwrap();
        s.fix(Param::Delta2, 0.0).unwrap();
        let rep = calibrate(&rows, &s).unwrap();
        assert!(rep.is_determined(), "{:?}", rep.identifiability);
        let d1 = rep.parameters[Param::Delta1];
        assert!(d1.fixed && d1.std_arcsec.is_none());
    }
}

#[test]
fn fixed_parameter_is_held() {
    let rows = noiseless(
        RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0),
        ModelKind::Exact,
        100,
    );
    let mut s = CalibrationSettings::default();
    s.fix(Param::BiasPhi, arcsec_to_rad(6.0)).unwrap();
    let rep = calibrate(&rows, &s).unwrap();
    assert_eq!(
        rep.parameters[Param::BiasPhi].value_arcsec,
        rad_to_arcsec(arcsec_to_rad(6.0))
    );
    assert!((rep.parameters[Param::Delta1].value_arcsec - 25.0).abs() < 1e-6);
    assert!(s.fix(Param::Delta1, f64::INFINITY).is_err());
}

#[test]
fn robust_losses_flag_outliers_and_resist_them() {
    let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let spec = SimulationSpec {
        poses: PoseSet::Random { n: 400 },
        truth,
        outlier_fraction: 0.05,
        outlier_sigma: arcsec_to_rad(120.0),
        seed: 5,
        ..Default::default()
    };
    let log = simulate(&spec, &envelope()).unwrap();
    let plain = calibrate(&log.rows, &CalibrationSettings::default()).unwrap();
    for loss in [Loss::Huber, Loss::Cauchy] {
        let rep = calibrate(
            &log.rows,
            &CalibrationSettings {
                loss,
                ..Default::default()
            },
        )
        .unwrap();
        let err = largest_error_arcsec(&rep.params, &truth);
        let err_plain = largest_error_arcsec(&plain.params, &truth);
        assert!(err < 0.5 * err_plain, "{loss}: {err} vs plain {err_plain}");
        // Most flagged lines are true outliers, and most true outliers are flagged.
        let flagged: std::collections::BTreeSet<usize> =
            rep.outliers.iter().map(|o| o.line).collect();
        let truth_set: std::collections::BTreeSet<usize> =
            log.outlier_rows.iter().copied().collect();
        let hits = flagged.intersection(&truth_set).count();
        assert!(
            hits as f64 >= 0.8 * truth_set.len() as f64,
            "{loss}: {hits} of {}",
            truth_set.len()
        );
        assert!(
            flagged.len() - hits <= 2,
            "{loss}: {} false flags",
            flagged.len() - hits
        );
    }
}

#[test]
fn chi_square_catches_understated_sigmas() {
    let spec = SimulationSpec {
        noise: [arcsec_to_rad(3.0); 3],
        with_sigmas: true,
        seed: 9,
        ..Default::default()
    };
    let mut rows = simulate(&spec, &envelope()).unwrap().rows;
    let ok = calibrate(&rows, &CalibrationSettings::default()).unwrap();
    assert!(ok.chi2.unwrap().consistent, "{:?}", ok.chi2);
    for r in rows.iter_mut() {
        r.sigma = Some([arcsec_to_rad(1.0); 3]);
    }
    let rep = calibrate(&rows, &CalibrationSettings::default()).unwrap();
    let c = rep.chi2.unwrap();
    assert!(!c.consistent && c.chi2.unwrap() > 5.0 * c.dof, "{c:?}");
    assert!(rep.warnings.iter().any(|w| w.contains("chi-square")));
}

/// With repeats, the lack-of-fit test passes a rig of constant biases and flags
/// the setpoint-dependent joint errors the capture dynamics leave.
#[test]
fn lack_of_fit_flags_setpoint_dependent_errors() {
    let pr = Problem::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"),
    )
    .unwrap();
    let spec = SimulationSpec {
        poses: PoseSet::Grid { n: 6 },
        repeats: 3,
        seed: 21,
        ..Default::default()
    };
    let plain = simulate(&spec, &pr.rig.envelope).unwrap();
    let rep = calibrate(&plain.rows, &CalibrationSettings::default()).unwrap();
    assert_eq!(rep.lack_of_fit.len(), 3);
    assert!(
        rep.lack_of_fit.iter().all(|l| l.p_value.unwrap() > 1e-3),
        "{:?}",
        rep.lack_of_fit
    );
    assert!(!rep.warnings.iter().any(|w| w.contains("does not fit")));
    let dynamic = dockcal::simulate::simulate_with(&spec, &pr.rig.envelope, |p| {
        dockcal::dynamics::joint_errors(&pr.rig, &pr.capture, p)
    })
    .unwrap();
    let rep = calibrate(&dynamic.rows, &CalibrationSettings::default()).unwrap();
    assert!(
        rep.lack_of_fit.iter().any(|l| l.p_value.unwrap() < 1e-6),
        "{:?}",
        rep.lack_of_fit
    );
    assert!(rep.warnings.iter().any(|w| w.contains("does not fit")));
}

/// Every number in `a` equals the one at the same place in `b` to a few ulps; all else exactly.
fn assert_json_close(a: &serde_json::Value, b: &serde_json::Value, at: &str) {
    use serde_json::Value as V;
    match (a, b) {
        (V::Number(x), V::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 4.0 * f64::EPSILON * x.abs().max(y.abs()),
                "{at}: {x} vs {y}"
            );
        }
        (V::Array(x), V::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}");
            for (i, (x, y)) in x.iter().zip(y).enumerate() {
                assert_json_close(x, y, &format!("{at}[{i}]"));
            }
        }
        (V::Object(x), V::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}"
            );
            for (k, v) in x {
                assert_json_close(v, &y[k], &format!("{at}.{k}"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// A log whose poses all have psi = 5 deg: the tilts cannot be told from the biases.
fn single_psi_log() -> Vec<Measurement> {
    let truth = RigParams::from_arcsec(20.0, 10.0, 5.0, 3.0, 2.0);
    (0..18)
        .map(|i| {
            let cmd = JointAngles::from_deg(5.0, 2.0 * (i / 3) as f64, 5.0 * (i % 3) as f64);
            Measurement {
                line: i + 2,
                cmd,
                att: ModelKind::Exact.attitude(&truth, &cmd),
                sigma: None,
            }
        })
        .collect()
}

#[test]
fn undetermined_report_round_trips_through_json() {
    let rep = calibrate(&single_psi_log(), &CalibrationSettings::default()).unwrap();
    assert_eq!(rep.status, Status::Undetermined);
    // Undetermined: the condition number is infinite, written as null, and no std is given.
    assert_eq!(rep.identifiability.condition_number, None);
    let text = rep.to_json();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json["status"], "undetermined");
    assert!(json["identifiability"]["condition_number"].is_null());
    assert!(json["parameters"]["delta1"]["std_arcsec"].is_null());
    let back = dockcal::calibrate::CalibrationReport::from_json(&text).unwrap();
    assert_eq!(back.status, rep.status);
    assert_eq!(back.termination, rep.termination);
    assert_eq!(back.weighting, rep.weighting);
    assert_eq!(
        back.identifiability.undetermined,
        rep.identifiability.undetermined
    );
    assert!(!back.is_determined());
    assert_json_close(&serde_json::to_value(&back).unwrap(), &json, "report");
    // The estimate in radians is restored from the arc-seconds.
    for (g, w) in back.params.to_array().iter().zip(rep.params.to_array()) {
        assert!((g - w).abs() <= 1e-15 * w.abs().max(1e-12), "{g} vs {w}");
    }
}

#[test]
fn robust_report_round_trips_through_json() {
    let spec = SimulationSpec {
        poses: PoseSet::Grid { n: 6 },
        repeats: 3,
        with_sigmas: true,
        outlier_fraction: 0.05,
        seed: 4,
        ..Default::default()
    };
    let log = simulate(&spec, &envelope()).unwrap();
    let s = CalibrationSettings {
        loss: Loss::Cauchy,
        ..Default::default()
    };
    let rep = calibrate(&log.rows, &s).unwrap();
    assert!(rep.chi2.is_some() && !rep.lack_of_fit.is_empty() && !rep.outliers.is_empty());
    let text = rep.to_json();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        json["weighting"],
        "per-row sigmas from the log, absolute; cauchy loss on MAD-scaled residuals"
    );
    let back = dockcal::calibrate::CalibrationReport::from_json(&text).unwrap();
    assert_eq!(
        back.outliers
            .iter()
            .map(|o| (o.line, o.axis))
            .collect::<Vec<_>>(),
        rep.outliers
            .iter()
            .map(|o| (o.line, o.axis))
            .collect::<Vec<_>>()
    );
    assert_json_close(&serde_json::to_value(&back).unwrap(), &json, "report");
}

#[test]
fn iteration_limit_is_status_max_iterations() {
    let rows = noiseless(
        RigParams::from_deg(1.0, -1.0, 0.01, -0.02, 0.015),
        ModelKind::Exact,
        200,
    );
    let s = CalibrationSettings {
        max_iterations: 1,
        ..Default::default()
    };
    let rep = calibrate(&rows, &s).unwrap();
    assert_eq!(rep.status, Status::MaxIterations);
    assert_eq!(
        rep.termination,
        dockcal::calibrate::Termination::MaxIterations
    );
    let json: serde_json::Value = serde_json::from_str(&rep.to_json()).unwrap();
    assert_eq!(json["status"], "max_iterations");
    assert_eq!(json["termination"], "Maximum number of iterations reached");
    assert!(
        rep.warnings
            .iter()
            .any(|w| w.contains("iteration limit (1)")),
        "{:?}",
        rep.warnings
    );
}

#[test]
fn bad_settings_say_which_value_and_range() {
    use dockcal::calibrate::{CalibrationError as E, FitStage};
    use dockcal::settings::{Allowed, Value};
    let rows = single_psi_log();
    let err = |s: CalibrationSettings| calibrate(&rows, &s).unwrap_err();
    let d = CalibrationSettings::default;
    let cases = [
        (
            CalibrationSettings {
                max_iterations: 0,
                ..d()
            },
            "max_iterations",
            Value::Integer(0),
            Allowed::AtLeast(1),
        ),
        (
            CalibrationSettings {
                outlier_threshold: Some(-2.0),
                ..d()
            },
            "outlier_threshold",
            Value::Number(-2.0),
            Allowed::Positive,
        ),
        (
            CalibrationSettings {
                rank_tolerance: 1.0,
                ..d()
            },
            "rank_tolerance",
            Value::Number(1.0),
            Allowed::Open(0.0, 1.0),
        ),
        (
            CalibrationSettings {
                condition_warning: 0.5,
                ..d()
            },
            "condition_warning",
            Value::Number(0.5),
            Allowed::Above(1.0),
        ),
        (
            CalibrationSettings {
                instrument_noise: Some([1e-5, 0.0, 1e-5]),
                ..d()
            },
            "noise_arcsec",
            Value::List(vec![
                dockcal::model::rad_to_arcsec(1e-5),
                0.0,
                dockcal::model::rad_to_arcsec(1e-5),
            ]),
            Allowed::List(dockcal::settings::Length::Exactly(3), &Allowed::Positive),
        ),
    ];
    for (s, key, value, allowed) in cases {
        match err(s) {
            E::Setting(e) => {
                assert_eq!((e.key.as_str(), e.value, e.allowed), (key, value, allowed));
            }
            other => panic!("{other:?}"),
        }
    }
    let mut s = d();
    s.lm.max_lambda = f64::INFINITY;
    let e = err(s);
    assert!(
        matches!(&e, E::Setting(s) if s.section == "calibration" && s.key == "lm.max_lambda"),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        "calibration.lm.max_lambda = inf must be positive and finite"
    );
    let mut s = d();
    s.initial.bias_theta = f64::NAN;
    match err(s) {
        E::Setting(e) => {
            assert_eq!(
                (e.key.as_str(), e.allowed),
                ("initial.bias_theta", Allowed::Finite)
            );
            assert_eq!(
                e.to_string(),
                "calibration.initial.bias_theta = NaN must be a finite number"
            );
        }
        other => panic!("{other:?}"),
    }
    let mut s = d();
    s.fixed_extra[0] = Some(f64::INFINITY);
    match err(s) {
        E::Setting(e) => assert_eq!(e.key, format!("fixed.{}", dockcal::terms::Term::ALL[5])),
        other => panic!("{other:?}"),
    }
    let mut mixed = rows.clone();
    mixed[3].sigma = Some([1e-5; 3]);
    match calibrate(&mixed, &d()).unwrap_err() {
        E::MixedSigmas { with, without } => assert_eq!((with, without), (1, 17)),
        other => panic!("{other:?}"),
    }
    // The solver's failures name their stage.
    let e = E::Solver {
        stage: FitStage::Robust,
        message: "boom".into(),
    };
    assert_eq!(
        e.to_string(),
        "the least-squares solver failed in the robust stage: boom"
    );
}
