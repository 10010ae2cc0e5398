//! Honest uncertainty (issue 10), by Monte Carlo against the known truth:
//! robust losses' sandwich covariance (coverage of ±1.96σ per parameter and of
//! the joint 95 % ellipsoid), outlier flags at their stated 1 % family-wise
//! rate, the power to flag a 10″ outlier, and the χ² per axis against the
//! instrument's stated noise.
//!
//! The full runs are `#[ignore]`d (README, "Calibration Monte Carlo"):
//! `cargo test --release --test it -- --ignored --nocapture calibrate_honesty::`.
//! The quick versions run with every `cargo test` on fewer logs and wider bands.

use dockcal::calibrate::{
    calibrate, CalibrationReport, CalibrationSettings, CovarianceMethod, Loss, NoiseSource,
};
use dockcal::io::Problem;
use dockcal::model::{arcsec_to_rad, Axis, Param, RigParams};
use dockcal::rig::Measurement;
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor};

fn envelope() -> dockcal::rig::JointBox {
    Problem::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"))
        .unwrap()
        .rig
        .envelope
}

fn truth() -> RigParams {
    RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0)
}

fn groups() -> PoseSet {
    PoseSet::Groups {
        points: [2.0f64, 4.0, 6.0, 10.0]
            .iter()
            .flat_map(|&p| (0..6).map(move |t| (p.to_radians(), (2.0 * t as f64).to_radians())))
            .collect(),
    }
}

/// Whether the truth lies in the report's joint 95 % ellipsoid, computed here
/// from the covariance matrix the report writes: dᵀ C⁻¹ d against χ²₅ (known
/// noise) or 5·F(5, std_dof).
fn in_ellipsoid(rep: &CalibrationReport, t: &RigParams) -> bool {
    let d = DVector::from_fn(5, |i, _| rep.params.to_arcsec()[i] - t.to_arcsec()[i]);
    let c = DMatrix::from_fn(5, 5, |i, j| rep.covariance_arcsec2[i][j].unwrap());
    let q = d.dot(&(c.cholesky().unwrap().solve(&d)));
    let bound = match rep.std_dof {
        None => ChiSquared::new(5.0).unwrap().inverse_cdf(0.95),
        Some(dof) => 5.0 * FisherSnedecor::new(5.0, dof).unwrap().inverse_cdf(0.95),
    };
    q <= bound
}

/// Coverage per parameter and of the joint ellipsoid over `trials` logs.
fn coverage(loss: Loss, outliers: f64, trials: usize, seed0: u64) -> ([f64; 5], f64) {
    let env = envelope();
    let t = truth();
    let settings = CalibrationSettings {
        loss,
        ..Default::default()
    };
    let hits: Vec<([bool; 5], bool)> = (0..trials)
        .into_par_iter()
        .map(|i| {
            let spec = SimulationSpec {
                poses: PoseSet::Grid { n: 11 },
                outlier_fraction: outliers,
                outlier_sigma: arcsec_to_rad(120.0),
                seed: seed0 + i as u64,
                truth: t,
                ..Default::default()
            };
            let log = simulate(&spec, &env).unwrap();
            let rep = calibrate(&log.rows, &settings).unwrap();
            assert_eq!(rep.covariance_method, Some(CovarianceMethod::Sandwich));
            let per: [bool; 5] = std::array::from_fn(|k| {
                let p = Param::ALL[k];
                (rep.parameters[p].value_arcsec - t.to_arcsec()[k]).abs()
                    <= rep.half_width95_arcsec(p).unwrap()
            });
            (per, in_ellipsoid(&rep, &t))
        })
        .collect();
    let n = trials as f64;
    let per = std::array::from_fn(|k| hits.iter().filter(|h| h.0[k]).count() as f64 / n);
    let joint = hits.iter().filter(|h| h.1).count() as f64 / n;
    eprintln!(
        "{loss}, {:.0} % outliers of 120\", {trials} logs: coverage per parameter {per:.3?}, joint ellipsoid {joint:.3}",
        outliers * 100.0
    );
    (per, joint)
}

fn check_coverage(loss: Loss, outliers: f64, trials: usize, seed0: u64, band: (f64, f64)) {
    let (per, joint) = coverage(loss, outliers, trials, seed0);
    let ok = |c: f64| c >= band.0 && c <= band.1;
    assert!(per.iter().all(|&c| ok(c)), "{loss}: per parameter {per:?}");
    assert!(ok(joint), "{loss}: joint {joint}");
}

#[test]
#[ignore = "Monte Carlo: 1000 clean and 500 contaminated logs per loss (README)"]
fn robust_coverage_full() {
    for loss in [Loss::Huber, Loss::Cauchy] {
        check_coverage(loss, 0.0, 1000, 100_000, (0.93, 0.97));
        check_coverage(loss, 0.03, 500, 200_000, (0.93, 0.97));
    }
}

#[test]
fn robust_coverage_quick() {
    // 300 logs: the binomial sd of a 95 % coverage is 1.3 %, so the band is wider.
    check_coverage(Loss::Huber, 0.0, 300, 300_000, (0.91, 0.985));
    check_coverage(Loss::Cauchy, 0.03, 300, 310_000, (0.91, 0.985));
}

/// Fraction of clean logs with any flag, and of logs with one 10″ outlier
/// (yaw of one row) where that residual is flagged.
fn flag_rates(poses: PoseSet, sigmas: bool, trials: usize, seed0: u64) -> (f64, f64) {
    let env = envelope();
    let settings = CalibrationSettings::default();
    let res: Vec<(bool, bool)> = (0..trials)
        .into_par_iter()
        .map(|i| {
            let spec = SimulationSpec {
                poses: poses.clone(),
                with_sigmas: sigmas,
                seed: seed0 + i as u64,
                truth: truth(),
                ..Default::default()
            };
            let mut rows: Vec<Measurement> = simulate(&spec, &env).unwrap().rows;
            for (k, r) in rows.iter_mut().enumerate() {
                r.line = k + 2;
            }
            let clean = calibrate(&rows, &settings).unwrap();
            let at = i % rows.len();
            rows[at].att.yaw += arcsec_to_rad(if i % 2 == 0 { 10.0 } else { -10.0 });
            let dirty = calibrate(&rows, &settings).unwrap();
            let caught = dirty
                .outliers
                .iter()
                .any(|o| o.line == rows[at].line && o.axis == Axis::Yaw);
            (!clean.outliers.is_empty(), caught)
        })
        .collect();
    let n = trials as f64;
    let false_rate = res.iter().filter(|r| r.0).count() as f64 / n;
    let power = res.iter().filter(|r| r.1).count() as f64 / n;
    eprintln!(
        "{} rows, sigmas={sigmas}, {trials} logs: {:.2} % of clean logs flagged, a 10\" outlier flagged in {:.1} %",
        simulate(&SimulationSpec { poses, ..Default::default() }, &env).unwrap().rows.len(),
        false_rate * 100.0,
        power * 100.0
    );
    (false_rate, power)
}

#[test]
#[ignore = "Monte Carlo: 1000 logs of 24, 121 and 600 rows, with and without sigmas (README)"]
fn outlier_flags_full() {
    for (poses, seed) in [
        (groups(), 1_000_000),
        (PoseSet::Grid { n: 11 }, 2_000_000),
        (PoseSet::Random { n: 600 }, 3_000_000),
    ] {
        for sigmas in [false, true] {
            let (rate, power) = flag_rates(poses.clone(), sigmas, 1000, seed);
            assert!(rate <= 0.015, "false-flag rate {rate}");
            assert!(power >= 0.95, "power {power}");
        }
    }
}

#[test]
fn outlier_flags_quick() {
    // 300 logs: at a true rate of 1 % the count is 3 ± 1.7; 4 % would be 12.
    for sigmas in [false, true] {
        let (rate, power) = flag_rates(groups(), sigmas, 300, 4_000_000);
        assert!(rate <= 0.025, "false-flag rate {rate}");
        assert!(power >= 0.93, "power {power}");
    }
}

#[test]
fn instrument_noise_catches_a_model_that_does_not_fit() {
    // Noise of 2.5″ on yaw measured by an instrument that states 1″.
    let spec = SimulationSpec {
        noise: [2.5, 1.0, 1.0].map(arcsec_to_rad),
        seed: 77,
        ..Default::default()
    };
    let log = simulate(&spec, &envelope()).unwrap();
    let plain = calibrate(&log.rows, &CalibrationSettings::default()).unwrap();
    // Without a stated noise the residual variance scales the covariance: nothing to test.
    assert_eq!(plain.noise_source, Some(NoiseSource::ResidualVariance));
    assert!(plain.chi2_per_axis.is_empty());
    let s = CalibrationSettings {
        instrument_noise: Some([arcsec_to_rad(1.0); 3]),
        ..Default::default()
    };
    let rep = calibrate(&log.rows, &s).unwrap();
    assert_eq!(rep.noise_source, Some(NoiseSource::Instrument));
    assert_eq!(rep.covariance_method, Some(CovarianceMethod::InverseNormal));
    assert_eq!(rep.std_dof, None);
    let yaw = &rep.chi2_per_axis[0];
    assert!(!yaw.consistent && yaw.p_value.unwrap() < 1e-6, "{yaw:?}");
    // The ratio against an independent computation: the RMS of the residuals over 1″,
    // corrected for the 5 parameters' share of the dof.
    let ratio = yaw.noise_ratio.unwrap();
    let rms = rep.residual_rms_arcsec.yaw;
    assert!((ratio - rms).abs() < 0.05 * rms, "{ratio} vs {rms}");
    assert!((2.2..2.8).contains(&ratio), "{ratio}");
    assert!(rep.chi2_per_axis[1].consistent && rep.chi2_per_axis[2].consistent);
    let w = rep.warnings.join("\n");
    assert!(
        w.contains("the yaw residuals are")
            && w.contains(&format!("{ratio:.2} times the instrument's stated noise")),
        "{w}"
    );
    // The χ² itself, recomputed from the residual rows.
    let s = CalibrationSettings {
        keep_residuals: true,
        ..s
    };
    let rep = calibrate(&log.rows, &s).unwrap();
    let chi2: f64 = rep
        .residuals
        .iter()
        .map(|r| r.residual_arcsec[0].powi(2))
        .sum();
    assert!((chi2 - rep.chi2_per_axis[0].chi2.unwrap()).abs() < 1e-6 * chi2);
}

#[test]
fn sandwich_matches_a_covariance_formed_in_the_test() {
    // The Huber sandwich recomputed here from the residual rows and central-difference
    // Jacobians of the model: A = Σ ψ′ j jᵀ, B = Σ ψ² j jᵀ, cov = K² m/(m−k) A⁻¹BA⁻¹.
    let spec = SimulationSpec {
        outlier_fraction: 0.05,
        outlier_sigma: arcsec_to_rad(30.0),
        seed: 9,
        with_sigmas: true,
        ..Default::default()
    };
    let log = simulate(&spec, &envelope()).unwrap();
    let s = CalibrationSettings {
        loss: Loss::Huber,
        keep_residuals: true,
        ..Default::default()
    };
    let rep = calibrate(&log.rows, &s).unwrap();
    // Huber's weight is 1 inside its corner and c/|u| beyond: ψ = ω·u, ψ′ = 1 or 0.
    let sigma = arcsec_to_rad(1.0);
    let (mut a, mut b) = (DMatrix::<f64>::zeros(5, 5), DMatrix::<f64>::zeros(5, 5));
    let (mut s1, mut s2, mut m) = (0.0, 0.0, 0.0);
    #[allow(clippy::needless_range_loop)]
    for (row, res) in log.rows.iter().zip(&rep.residuals) {
        let h = 1e-7;
        let jac: Vec<[f64; 3]> = (0..5)
            .map(|k| {
                let mut p = rep.params.to_array();
                p[k] += h;
                let up =
                    dockcal::model::ModelKind::Exact.attitude(&RigParams::from_array(p), &row.cmd);
                p[k] -= 2.0 * h;
                let dn =
                    dockcal::model::ModelKind::Exact.attitude(&RigParams::from_array(p), &row.cmd);
                let d = up.minus(&dn);
                [d[0] / (2.0 * h), d[1] / (2.0 * h), d[2] / (2.0 * h)]
            })
            .collect();
        for ax in 0..3 {
            let u = arcsec_to_rad(res.residual_arcsec[ax]) / sigma;
            let w = res.weight[ax];
            let (psi, dpsi) = (w * u, if w == 1.0 { 1.0 } else { 0.0 });
            let j = DVector::from_fn(5, |k, _| jac[k][ax] / sigma);
            a += dpsi * &j * j.transpose();
            b += psi * psi * &j * j.transpose();
            s1 += dpsi;
            s2 += dpsi * dpsi;
            m += 1.0;
        }
    }
    let ai = a.try_inverse().unwrap();
    let (mean, k) = (s1 / m, 5.0);
    let kf = 1.0 + k / m * (s2 / m - mean * mean) / (mean * mean);
    let cov = &ai * b * &ai * (kf * kf * m / (m - k));
    for i in 0..5 {
        let mine = dockcal::model::rad_to_arcsec(cov[(i, i)].sqrt());
        let theirs = rep.parameters[Param::ALL[i]].std_arcsec.unwrap();
        assert!(
            (mine - theirs).abs() < 1e-3 * theirs,
            "{}: {mine} vs {theirs}",
            Param::ALL[i]
        );
    }
}
