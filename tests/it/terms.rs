//! The term library in the fit: `--terms auto` finds the families a rig has,
//! the estimates are honest (within 3.5σ; Monte Carlo against the Cramér–Rao
//! bound), the score test warns of a family a paper-terms fit left out, and
//! the aliased terms (tilts of the θ and φ axes) are combinations of these.

use dockcal::calibrate::{calibrate, CalibrationReport, CalibrationSettings};
use dockcal::model::{arcsec_to_rad, rot_axis, rot_x, rot_y, rot_z, JointAngles, RigParams};
use dockcal::rig::Measurement;
use dockcal::terms::{
    measured_attitude, measured_attitude_jacobian, Term, TermChoice, TermFamily, TermSet,
    TermValues,
};
use nalgebra::{DMatrix, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The truth: δ₁ = 24, δ₂ = −17.5, Δψ = 22, Δθ = −15, Δφ = 12″.
fn paper_truth() -> TermValues {
    TermValues::from_rig(&RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0))
}

/// The 11 × 11 × 3-φ grid over the paper's 0–10° envelope.
fn grid() -> Vec<JointAngles> {
    let mut out = Vec::new();
    for k in 0..3 {
        for i in 0..11 {
            for j in 0..11 {
                out.push(JointAngles::from_deg(i as f64, j as f64, 5.0 * k as f64));
            }
        }
    }
    out
}

/// A log of the measured chain at `truth`, with `noise` arcsec of Gaussian noise.
fn log(truth: &TermValues, noise: f64, seed: u64) -> Vec<Measurement> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = Normal::new(0.0, arcsec_to_rad(noise)).unwrap();
    grid()
        .into_iter()
        .enumerate()
        .map(|(i, cmd)| {
            let mut att = measured_attitude(truth, &cmd);
            att.yaw += n.sample(&mut rng);
            att.roll += n.sample(&mut rng);
            att.pitch += n.sample(&mut rng);
            Measurement {
                line: i + 2,
                cmd,
                att,
                sigma: None,
            }
        })
        .collect()
}

fn with(mut v: TermValues, terms: &[(Term, f64)]) -> TermValues {
    for (t, x) in terms {
        v.set(*t, t.from_unit(*x));
    }
    v
}

/// The cases: instrument tilt Rx(20″)·Ry(−15″), target Ry(20″)·Rz(−15″),
/// θ scale 200 ppm, and all three at once.
fn cases() -> Vec<(&'static str, TermValues, TermSet)> {
    use Term::*;
    let p = TermSet::paper();
    vec![
        (
            "instrument tilt",
            with(paper_truth(), &[(MountX, 20.0), (MountY, -15.0)]),
            p.with(TermFamily::Mount),
        ),
        (
            "target turn",
            with(paper_truth(), &[(TargetY, 20.0), (TargetZ, -15.0)]),
            p.with(TermFamily::Target),
        ),
        (
            "theta scale",
            with(paper_truth(), &[(ScaleTheta, 200.0)]),
            p.with(TermFamily::Scale),
        ),
        (
            "all three",
            with(
                paper_truth(),
                &[
                    (MountX, 20.0),
                    (MountY, -15.0),
                    (TargetY, 20.0),
                    (TargetZ, -15.0),
                    (ScaleTheta, 200.0),
                ],
            ),
            TermSet::all(),
        ),
    ]
}

fn settings(terms: TermChoice) -> CalibrationSettings {
    CalibrationSettings {
        terms,
        ..Default::default()
    }
}

/// (value, σ) of every term of the report, in the terms' units.
fn estimate(rep: &CalibrationReport, t: Term) -> (f64, Option<f64>) {
    match t.param() {
        Some(p) => (rep.parameters[p].value_arcsec, rep.parameters[p].std_arcsec),
        None => rep
            .parameters
            .extra(t)
            .map_or((0.0, None), |e| (e.value, e.std)),
    }
}

#[test]
fn auto_selects_the_true_families_and_every_term_is_within_3_5_sigma() {
    for (name, truth, want) in cases() {
        let rows = log(&truth, 1.0, 7);
        let rep = calibrate(&rows, &settings(TermChoice::Auto)).unwrap();
        let tr = rep.terms.as_ref().unwrap();
        println!("{name}:\n{rep}");
        assert_eq!(tr.families, want, "{name}: {tr:?}");
        assert!(rep.is_determined(), "{name}");
        for t in want.terms() {
            let (v, sd) = estimate(&rep, t);
            let sd = sd.unwrap_or_else(|| panic!("{name}: {t} has no sigma"));
            let z = (v - t.to_unit(truth.get(t))) / sd;
            assert!(
                z.abs() < 3.5,
                "{name}: {t} = {v} ± {sd}, truth {}",
                t.to_unit(truth.get(t))
            );
        }
    }
}

#[test]
fn the_default_terms_fit_warns_naming_the_missing_family() {
    for (name, truth, want) in cases() {
        let rep = calibrate(&log(&truth, 1.0, 11), &CalibrationSettings::default()).unwrap();
        let tr = rep.terms.as_ref().unwrap();
        for f in TermFamily::candidates() {
            let t = tr.score_tests.iter().find(|t| t.family == *f).unwrap();
            assert_eq!(t.significant, want.contains(*f), "{name}: {t:?}");
            let warned = rep
                .warnings
                .iter()
                .any(|w| w.contains(&format!("--terms paper,{f}")));
            assert_eq!(warned, want.contains(*f), "{name}: {:?}", rep.warnings);
        }
    }
}

#[test]
fn on_clean_five_term_logs_auto_adds_nothing_in_99_percent_of_200_seeds() {
    let mut added = Vec::new();
    for seed in 0..200 {
        let rep = calibrate(
            &log(&paper_truth(), 1.0, 1000 + seed),
            &settings(TermChoice::Auto),
        )
        .unwrap();
        let tr = rep.terms.unwrap();
        if !tr.families.is_paper() {
            added.push((seed, tr.families));
        }
        // Every candidate is reported with its statistic.
        assert_eq!(tr.candidates.len(), 3);
    }
    println!(
        "auto added a family on {} of 200 clean logs: {added:?}",
        added.len()
    );
    assert!(added.len() <= 2, "{added:?}");
}

/// Rot(m, t) for a unit axis m, written as the conjugate R · Rx(t) · Rᵀ (not the library's Rodrigues).
fn conj(r: &nalgebra::Matrix3<f64>, inner: nalgebra::Matrix3<f64>) -> nalgebra::Matrix3<f64> {
    r * inner * r.transpose()
}

fn yaw_axis_terms(n: &Vector3<f64>) -> (f64, f64) {
    ((-n.z).asin(), (-n.x).asin())
}

#[test]
fn a_tilt_of_the_theta_axis_is_delta2_bias_phi_bias_psi_and_the_target() {
    // θ axis m = Rz(εz)·Ry(εy)·x. The chain with it equals the measured chain with
    // Δφ + εz, n → Rz(−εz)·n, Δψ + εy, target Ry(−εy)·Rz(−εz) — exactly when
    // Rz(−εz)·n = y (below); to first order in δ·ε otherwise.
    let (ey, ez) = (arcsec_to_rad(30.0), arcsec_to_rad(-40.0));
    let ra = rot_z(ez) * rot_y(ey);
    let n = rot_z(ez) * Vector3::y();
    let (d1, d2) = yaw_axis_terms(&n);
    let p = RigParams::from_array([
        d1,
        d2,
        arcsec_to_rad(5.0),
        arcsec_to_rad(-7.0),
        arcsec_to_rad(9.0),
    ]);
    let mut v = TermValues::from_rig(&RigParams::from_array([
        0.0,
        0.0,
        p.bias_psi + ey,
        p.bias_theta,
        p.bias_phi + ez,
    ]));
    v.set(Term::TargetY, -ey);
    v.set(Term::TargetZ, -ez);
    for j in grid().into_iter().step_by(7) {
        let tilted = rot_z(j.phi + p.bias_phi)
            * rot_axis(&n, j.psi + p.bias_psi)
            * conj(&ra, rot_x(j.theta + p.bias_theta));
        let ours = dockcal::terms::measured_chain(&v, &j);
        assert!((tilted - ours).abs().max() < 1e-15, "{j:?}");
    }
}

#[test]
fn a_tilt_of_the_phi_axis_is_the_mount_with_bias_psi_and_bias_theta() {
    // φ axis q = Rx(εx)·Ry(εy)·z. The chain with it equals the measured chain with
    // M = Rx(εx)·Ry(εy), n → Mᵀ·n, Δψ − εy, Δθ − εx: exactly when Mᵀ·n = y (below).
    let (ex, ey) = (arcsec_to_rad(25.0), arcsec_to_rad(-35.0));
    let rb = rot_x(ex) * rot_y(ey);
    let n = rb * Vector3::y();
    let (d1, d2) = yaw_axis_terms(&n);
    let p = RigParams::from_array([
        d1,
        d2,
        arcsec_to_rad(5.0),
        arcsec_to_rad(-7.0),
        arcsec_to_rad(9.0),
    ]);
    let mut v = TermValues::from_rig(&RigParams::from_array([
        0.0,
        0.0,
        p.bias_psi - ey,
        p.bias_theta - ex,
        p.bias_phi,
    ]));
    v.set(Term::MountX, ex);
    v.set(Term::MountY, ey);
    for j in grid().into_iter().step_by(7) {
        let tilted = conj(&rb, rot_z(j.phi + p.bias_phi))
            * rot_axis(&n, j.psi + p.bias_psi)
            * rot_x(j.theta + p.bias_theta);
        let ours = dockcal::terms::measured_chain(&v, &j);
        assert!((tilted - ours).abs().max() < 1e-15, "{j:?}");
    }
}

#[test]
fn with_a_tilted_theta_axis_term_added_the_information_matrix_is_singular() {
    // The same aliasing seen as the SVD: a column for the θ axis' z tilt (by
    // central differences of the tilted chain) is a combination of the columns of
    // δ₂, Δφ and target_z, so the smallest singular value of the column-scaled
    // Jacobian is flat.
    let v = with(paper_truth(), &[]);
    let p = v.rig_params();
    let tilted = |ez: f64, j: &JointAngles| {
        let a = j.actual(&p);
        let e = rot_z(a.phi) * rot_axis(&p.yaw_axis(), a.psi) * conj(&rot_z(ez), rot_x(a.theta));
        dockcal::model::read_off(&e)
    };
    let cols = [
        Term::Delta1,
        Term::Delta2,
        Term::BiasPsi,
        Term::BiasTheta,
        Term::BiasPhi,
        Term::TargetZ,
    ];
    let mut rows = Vec::new();
    for j in grid() {
        let (_, jac) = measured_attitude_jacobian(&v, &j);
        let h = 1e-7;
        let d = tilted(h, &j).minus(&tilted(-h, &j));
        for r in 0..3 {
            let mut row: Vec<f64> = cols.iter().map(|t| jac[(r, t.index())]).collect();
            row.push(d[r] / (2.0 * h));
            rows.push(row);
        }
    }
    let a = DMatrix::from_fn(rows.len(), cols.len() + 1, |i, j| rows[i][j]);
    let norms: Vec<f64> = (0..a.ncols()).map(|j| a.column(j).norm()).collect();
    let scaled = DMatrix::from_fn(a.nrows(), a.ncols(), |i, j| a[(i, j)] / norms[j]);
    let sv = scaled.singular_values();
    let (max, min) = (sv.max(), sv.min());
    assert!(min / max < 1e-6, "{sv}");
    // Without the tilt column the six terms are well determined.
    let six = scaled.columns(0, cols.len()).into_owned().singular_values();
    assert!(six.min() / six.max() > 1e-3, "{six}");
}

/// Monte Carlo with every term: coverage of ±1.96σ and the spread against the Cramér–Rao bound.
fn monte_carlo(logs: u64, coverage: (f64, f64), sd_tol: f64) {
    let truth = cases().pop().unwrap().1;
    let s = settings(TermChoice::Set(TermSet::all()));
    let n = Term::ALL.len();
    // The bound from the Jacobian at the truth (σ = 1″ on every axis).
    let mut fisher = DMatrix::<f64>::zeros(n, n);
    let w = 1.0 / arcsec_to_rad(1.0).powi(2);
    for j in grid() {
        let (_, jac) = measured_attitude_jacobian(&truth, &j);
        for r in 0..3 {
            let row = jac.row(r);
            fisher += row.transpose() * row * w;
        }
    }
    let crlb = fisher.cholesky().unwrap().inverse();
    let mut hits = vec![0usize; n];
    let mut err: Vec<Vec<f64>> = vec![Vec::new(); n];
    for seed in 0..logs {
        let rep = calibrate(&log(&truth, 1.0, 50_000 + seed), &s).unwrap();
        for (k, t) in Term::ALL.iter().enumerate() {
            let (v, sd) = estimate(&rep, *t);
            let e = v - t.to_unit(truth.get(*t));
            if e.abs() <= 1.96 * sd.unwrap() {
                hits[k] += 1;
            }
            err[k].push(e);
        }
    }
    let mut lines = Vec::new();
    let mut bad = Vec::new();
    for (k, t) in Term::ALL.iter().enumerate() {
        let cov = hits[k] as f64 / logs as f64;
        let m = err[k].iter().sum::<f64>() / logs as f64;
        let sd = (err[k].iter().map(|e| (e - m).powi(2)).sum::<f64>() / (logs - 1) as f64).sqrt();
        let bound = t.to_unit(crlb[(k, k)].sqrt());
        let line = format!(
            "{:<11} coverage {:.3}  sd {sd:.4}  CRLB {bound:.4}  ratio {:.3}",
            t.name(),
            cov,
            sd / bound
        );
        if !(coverage.0..=coverage.1).contains(&cov) || (sd / bound - 1.0).abs() > sd_tol {
            bad.push(line.clone());
        }
        lines.push(line);
    }
    println!("{logs} logs, every term:\n{}", lines.join("\n"));
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn monte_carlo_with_every_term_fast() {
    monte_carlo(60, (0.83, 1.0), 0.3);
}

/// The full Monte Carlo (README, "Tests"):
/// `cargo test --release --test it -- --ignored --nocapture terms::monte_carlo_with_every_term_500`.
#[test]
#[ignore]
fn monte_carlo_with_every_term_500() {
    monte_carlo(500, (0.93, 0.97), 0.10);
}

#[test]
fn outliers_are_not_a_family_of_terms() {
    // 2 % of the rows with 60″ errors (as the shipped sample log has): the choice of
    // terms and the score tests leave them out, so `auto` adds nothing and nothing warns.
    use dockcal::calibrate::Loss;
    let mut added = Vec::new();
    for seed in 0..40 {
        let mut rows = log(&paper_truth(), 1.0, 9000 + seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let big = Normal::new(0.0, arcsec_to_rad(60.0)).unwrap();
        for m in rows.iter_mut().step_by(50) {
            m.att.yaw += big.sample(&mut rng);
            m.att.roll += big.sample(&mut rng);
            m.att.pitch += big.sample(&mut rng);
        }
        for loss in [Loss::Squared, Loss::Huber] {
            let s = CalibrationSettings {
                loss,
                ..settings(TermChoice::Auto)
            };
            let tr = calibrate(&rows, &s).unwrap().terms.unwrap();
            if !tr.families.is_paper() || tr.score_tests.iter().any(|t| t.significant) {
                added.push((seed, loss, tr.families));
            }
        }
    }
    assert!(added.len() <= 1, "{added:?}");
}

/// `rows` with 2 % of them (every 50th) given 60″ errors on every axis.
fn with_outliers(mut rows: Vec<Measurement>, seed: u64) -> Vec<Measurement> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let big = Normal::new(0.0, arcsec_to_rad(60.0)).unwrap();
    for m in rows.iter_mut().step_by(50) {
        m.att.yaw += big.sample(&mut rng);
        m.att.roll += big.sample(&mut rng);
        m.att.pitch += big.sample(&mut rng);
    }
    rows
}

#[test]
fn auto_under_huber_judges_by_the_robust_deviance_and_outliers_add_nothing() {
    // A clean five-term log with 2 % outliers of 60″, `--terms auto --loss huber`:
    // every row stays in, the families are judged by the robust fit's deviance.
    use dockcal::calibrate::Loss;
    let s = CalibrationSettings {
        loss: Loss::Huber,
        score_tests: false,
        ..settings(TermChoice::Auto)
    };
    let (mut added, mut lr, mut dof) = (Vec::new(), 0.0, 0usize);
    for seed in 0..40 {
        let rows = with_outliers(log(&paper_truth(), 1.0, 19_000 + seed), seed);
        let tr = calibrate(&rows, &s).unwrap().terms.unwrap();
        assert_eq!(tr.selection, "robust_bic");
        if !tr.families.is_paper() {
            added.push((seed, tr.families));
        }
        for c in &tr.candidates {
            lr += c.lr_statistic;
            dof += c.dof;
        }
    }
    assert!(
        added.len() <= 2,
        "added in more than 5 % of 40 seeds: {added:?}"
    );
    // With no family present the statistic is χ² on the family's dof: its mean
    // over every candidate of every seed is near the dof (here 120 draws).
    let ratio = lr / dof as f64;
    println!(
        "robust_bic: added in {} of 40 seeds, mean LR / dof = {ratio:.3}",
        added.len()
    );
    assert!((0.6..1.5).contains(&ratio), "mean LR / dof = {ratio}");
}

#[test]
fn auto_under_huber_still_finds_the_mount_among_outliers() {
    use dockcal::calibrate::Loss;
    let truth = with(
        paper_truth(),
        &[(Term::MountX, 20.0), (Term::MountY, -15.0)],
    );
    let s = CalibrationSettings {
        loss: Loss::Huber,
        ..settings(TermChoice::Auto)
    };
    for seed in 0..10 {
        let rows = with_outliers(log(&truth, 1.0, 29_000 + seed), 100 + seed);
        let rep = calibrate(&rows, &s).unwrap();
        let tr = rep.terms.as_ref().unwrap();
        assert_eq!(
            tr.families,
            TermSet::paper().with(TermFamily::Mount),
            "seed {seed}: {tr}"
        );
        for t in [Term::MountX, Term::MountY] {
            let (v, sd) = estimate(&rep, t);
            let z = (v - t.to_unit(truth.get(t))) / sd.unwrap();
            assert!(z.abs() < 3.5, "seed {seed}: {t} z = {z}");
        }
    }
}
