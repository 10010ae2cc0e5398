//! Honest uncertainty (issue 10), by Monte Carlo against the known truth:
//! robust losses' sandwich covariance (coverage of ±1.96σ per parameter and of
//! the joint 95 % ellipsoid), outlier flags at their stated 1 % family-wise
//! rate, the power to flag a 10″ outlier, and the χ² per axis against the
//! instrument's stated noise.
//!
//! The full runs are `#[ignore]`d (README, "Calibration Monte Carlo"):
//! `cargo test --release --test it -- --ignored --nocapture calibrate_honesty::`.
//! The quick versions run with every `cargo test` on fewer logs and wider bands.

use dockcal::calibrate::cramer_rao_std;
use dockcal::calibrate::{
    calibrate, CalibrationReport, CalibrationSettings, CovarianceMethod, Loss, NoiseSource,
};
use dockcal::io::Problem;
use dockcal::model::{arcsec_to_rad, rad_to_arcsec, Axis, ModelKind, Param, RigParams};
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

/// The per-axis sandwich of docs/MODEL.md §8.1 written here from each
/// residual's (axis, ψ, ψ′, J̃): A = Σₐ mean(ψ′)ₐ·Σ J̃J̃ᵀ, B = Σₐ Σψ²ₐ/(nₐ − k/3)·Σ J̃J̃ᵀ
/// over the axis' residuals, K = 1 + (k/m)·var ψ′/mean² ψ′ over all m,
/// cov = K²·A⁻¹BA⁻¹.
pub(crate) fn per_axis_sandwich(terms: &[(usize, f64, f64, DVector<f64>)]) -> DMatrix<f64> {
    let k = terms[0].3.len();
    let mut mm = vec![DMatrix::<f64>::zeros(k, k); 3];
    let (mut n, mut s1, mut p2) = ([0.0f64; 3], [0.0f64; 3], [0.0f64; 3]);
    let mut s2 = 0.0;
    for (ax, psi, dpsi, j) in terms {
        mm[*ax] += j * j.transpose();
        n[*ax] += 1.0;
        s1[*ax] += dpsi;
        p2[*ax] += psi * psi;
        s2 += dpsi * dpsi;
    }
    let (mut a, mut b) = (DMatrix::<f64>::zeros(k, k), DMatrix::<f64>::zeros(k, k));
    for ax in 0..3 {
        a += &mm[ax] * (s1[ax] / n[ax]);
        b += &mm[ax] * (p2[ax] / (n[ax] - k as f64 / 3.0));
    }
    let m: f64 = n.iter().sum();
    let mean = s1.iter().sum::<f64>() / m;
    let kf = 1.0 + k as f64 / m * (s2 / m - mean * mean) / (mean * mean);
    let ai = a.try_inverse().unwrap();
    &ai * b * &ai * (kf * kf)
}

#[test]
fn sandwich_matches_a_covariance_formed_in_the_test() {
    // The Huber sandwich recomputed here from the residual rows and central-difference
    // Jacobians of the model ([`per_axis_sandwich`]).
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
    let mut terms = Vec::new();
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
            terms.push((ax, psi, dpsi, j));
        }
    }
    let cov = per_axis_sandwich(&terms);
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

/// One cell of the robust-σ Monte Carlo (issue 26 items 1 and 2).
#[derive(Clone, Copy, Debug)]
struct Cell {
    loss: Loss,
    /// The paper's 24 groups (24 rows) or the 11 × 11 grid (121 rows).
    groups: bool,
    /// Fraction of rows with an outlier of 120″ (each axis).
    outliers: f64,
    /// The instrument's noise (1″) stated to the fit.
    stated: bool,
}

/// What a cell's logs give: coverage of ±t·σ per parameter and of the joint
/// 95 % ellipsoid; the logs (seeds) with an estimate beyond 5 Cramér–Rao
/// bounds of the truth (a breakdown: the audit's δ₂ was 57 off) without a
/// warning, and how many were warned; and how many logs had an estimate
/// beyond 5 of its own σ (t on 22 dof puts about 1e-4 of estimates there).
struct CellResult {
    per: [f64; 5],
    joint: f64,
    beyond5_unwarned: Vec<u64>,
    beyond5_warned: usize,
    beyond5_own: usize,
}

/// The truth of the audit's 24-group logs (the pinned `truth_*` cases' paper terms).
fn audit_truth() -> RigParams {
    RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0)
}

fn run_cell(c: Cell, trials: usize, seed0: u64) -> CellResult {
    let env = envelope();
    let t = audit_truth();
    let settings = CalibrationSettings {
        loss: c.loss,
        instrument_noise: c.stated.then_some([arcsec_to_rad(1.0); 3]),
        score_tests: false,
        ..Default::default()
    };
    let res: Vec<(u64, [bool; 5], bool, bool, bool, bool)> = (0..trials)
        .into_par_iter()
        .map(|i| {
            let seed = seed0 + i as u64;
            let spec = SimulationSpec {
                poses: if c.groups {
                    groups()
                } else {
                    PoseSet::Grid { n: 11 }
                },
                outlier_fraction: c.outliers,
                outlier_sigma: arcsec_to_rad(120.0),
                seed,
                truth: t,
                ..Default::default()
            };
            let log = simulate(&spec, &env).unwrap();
            let rep = calibrate(&log.rows, &settings).unwrap();
            let cmds: Vec<_> = log.rows.iter().map(|r| r.cmd).collect();
            let one = [arcsec_to_rad(1.0); 3];
            let crlb = cramer_rao_std(&cmds, &t, one, ModelKind::Exact, &[None; 5]);
            let (mut far, mut own) = (false, false);
            let per: [bool; 5] = std::array::from_fn(|k| {
                let p = Param::ALL[k];
                let d = (rep.parameters[p].value_arcsec - t.to_arcsec()[k]).abs();
                far |= d > 5.0 * rad_to_arcsec(crlb[k].unwrap());
                own |= d > 5.0 * rep.parameters[p].std_arcsec.unwrap();
                d <= rep.half_width95_arcsec(p).unwrap()
            });
            let warned = rep.warnings.iter().any(|w| w.contains("breakdown"));
            (seed, per, in_ellipsoid(&rep, &t), far, warned, own)
        })
        .collect();
    let n = trials as f64;
    let per = std::array::from_fn(|k| res.iter().filter(|h| h.1[k]).count() as f64 / n);
    let joint = res.iter().filter(|h| h.2).count() as f64 / n;
    let r = CellResult {
        per,
        joint,
        beyond5_unwarned: res.iter().filter(|h| h.3 && !h.4).map(|h| h.0).collect(),
        beyond5_warned: res.iter().filter(|h| h.3 && h.4).count(),
        beyond5_own: res.iter().filter(|h| h.5).count(),
    };
    eprintln!(
        "| {} | {} | {} | {} | {trials} | {} | {:.1} % | {} unwarned, {} warned | {} |",
        c.loss,
        if c.groups {
            "24 groups"
        } else {
            "11 × 11 grid"
        },
        if c.outliers > 0.0 {
            format!("{:.0} % of 120″", c.outliers * 100.0)
        } else {
            "clean".into()
        },
        if c.stated {
            "stated 1″"
        } else {
            "not stated"
        },
        r.per
            .iter()
            .map(|p| format!("{:.1}", p * 100.0))
            .collect::<Vec<_>>()
            .join(", "),
        r.joint * 100.0,
        r.beyond5_unwarned.len(),
        r.beyond5_warned,
        r.beyond5_own,
    );
    r
}

/// Every cell: loss × design × clean/outliers × noise stated or not.
fn cells() -> Vec<Cell> {
    let mut v = Vec::new();
    for loss in [Loss::Squared, Loss::Huber, Loss::Cauchy] {
        for groups in [true, false] {
            for outliers in [0.0, 0.03] {
                for stated in [false, true] {
                    v.push(Cell {
                        loss,
                        groups,
                        outliers,
                        stated,
                    });
                }
            }
        }
    }
    v
}

/// The fast version of the 24-group cells: 200 logs each of Huber (noise not
/// stated, clean) and Cauchy (stated, 3 % outliers). The base's per-axis-free
/// sandwich gave 87–92 % jointly on these designs; 200 logs have a binomial
/// sd of 1.5 %, so the band is wider than the full run's.
#[test]
fn robust_sigma_cover_on_the_24_groups_quick() {
    for (c, seed) in [
        (
            Cell {
                loss: Loss::Huber,
                groups: true,
                outliers: 0.0,
                stated: false,
            },
            30_000_000,
        ),
        (
            Cell {
                loss: Loss::Cauchy,
                groups: true,
                outliers: 0.03,
                stated: true,
            },
            31_000_000,
        ),
    ] {
        let r = run_cell(c, 200, seed);
        assert!(
            r.per.iter().all(|p| (0.91..=0.99).contains(p)),
            "{c:?}: {:?}",
            r.per
        );
        assert!(
            (0.925..=0.99).contains(&r.joint),
            "{c:?}: joint {}",
            r.joint
        );
        assert!(
            r.beyond5_unwarned.is_empty(),
            "{c:?}: {:?}",
            r.beyond5_unwarned
        );
    }
}

#[test]
#[ignore = "Monte Carlo: 1000 logs in each of 24 cells (README, issue 26)"]
fn robust_sigma_cover_every_cell_full() {
    // The target: 95 ± 1.5 % per term, 95 ± 2 % jointly. The squared
    // loss with outliers is not held to it: its fit is pulled by them (it
    // flags them and warns, suggesting a robust loss), and with the noise
    // stated its σ are those of the stated noise alone.
    let mut bad = Vec::new();
    for (i, c) in cells().into_iter().enumerate() {
        let r = run_cell(c, 1000, 10_000_000 + 100_000 * i as u64);
        if c.loss == Loss::Squared && c.outliers > 0.0 {
            continue;
        }
        if !r.per.iter().all(|p| (0.935..=0.965).contains(p)) || !(0.93..=0.97).contains(&r.joint) {
            bad.push(format!("{c:?}: {:?} {}", r.per, r.joint));
        }
    }
    assert!(bad.is_empty(), "{bad:#?}");
}

#[test]
#[ignore = "Monte Carlo: 2000 clean 24-group logs per robust loss, noise stated or not (README, issue 26)"]
fn robust_fits_never_break_down_silently_full() {
    let mut bad = Vec::new();
    for (i, loss) in [Loss::Huber, Loss::Cauchy].into_iter().enumerate() {
        for stated in [false, true] {
            let c = Cell {
                loss,
                groups: true,
                outliers: 0.0,
                stated,
            };
            let r = run_cell(c, 2000, 20_000_000 + 1_000_000 * i as u64);
            if !r.beyond5_unwarned.is_empty() {
                bad.push(format!("{c:?}: seeds {:?}", r.beyond5_unwarned));
            }
        }
    }
    assert!(bad.is_empty(), "{bad:#?}");
}
