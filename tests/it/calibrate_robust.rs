//! The robust fit is the one docs/MODEL.md describes: plain least squares, the
//! axes weighted by their residual variances (no sigmas), then Huber's or
//! Cauchy's loss on residuals scaled by 1.4826·MAD, "reweighted twice" (the
//! MAD taken again at the first robust optimum). Each estimate is compared with
//! an IRLS written here, on a small log with outliers, for the paper's five
//! terms and for a term fit with the mount family.

use dockcal::calibrate::{calibrate, CalibrationReport, CalibrationSettings, Loss};
use dockcal::model::{arcsec_to_rad, Attitude, JointAngles};
use dockcal::rig::Measurement;
use dockcal::terms::{measured_attitude, Term, TermChoice, TermSet, TermValues};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The truth: the paper's five terms and, for the term fit, a mount tilt.
fn truth(mount: bool) -> TermValues {
    let mut v = TermValues([0.0; dockcal::terms::N_TERMS]);
    for (t, x) in [
        (Term::Delta1, 24.0),
        (Term::Delta2, -17.5),
        (Term::BiasPsi, 22.0),
        (Term::BiasTheta, -15.0),
        (Term::BiasPhi, 12.0),
    ] {
        v.set(t, t.from_unit(x));
    }
    if mount {
        v.set(Term::MountX, Term::MountX.from_unit(20.0));
        v.set(Term::MountY, Term::MountY.from_unit(-15.0));
    }
    v
}

/// An 11 × 11 × 3-φ grid log of the measured chain at `truth`, 1″ noise, and
/// one row in six an outlier of 8–40″ of one sign on yaw and pitch (so that
/// the least-squares fit is pulled and its residuals' MAD is wide).
fn log_with_outliers(truth: &TermValues, seed: u64) -> Vec<Measurement> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, arcsec_to_rad(1.0)).unwrap();
    let mut rows = Vec::new();
    for k in 0..3 {
        for i in 0..11 {
            for j in 0..11 {
                let cmd = JointAngles::from_deg(i as f64, j as f64, 5.0 * k as f64);
                let mut att = measured_attitude(truth, &cmd);
                att.yaw += noise.sample(&mut rng);
                att.roll += noise.sample(&mut rng);
                att.pitch += noise.sample(&mut rng);
                let n = rows.len();
                if n % 6 == 1 {
                    let size = 8.0 + (n % 33) as f64;
                    att.yaw += arcsec_to_rad(size);
                    att.pitch -= arcsec_to_rad(0.5 * size);
                }
                rows.push(Measurement {
                    line: n + 2,
                    cmd,
                    att,
                    sigma: None,
                });
            }
        }
    }
    rows
}

/// The model of the test's fit: `terms` free, the others zero.
struct Model {
    terms: Vec<Term>,
}

impl Model {
    fn values(&self, x: &DVector<f64>) -> TermValues {
        let mut v = TermValues([0.0; dockcal::terms::N_TERMS]);
        for (t, xi) in self.terms.iter().zip(x.iter()) {
            v.set(*t, *xi);
        }
        v
    }

    /// Residuals y − f (rad) of every row, per axis (yaw, roll, pitch).
    fn residuals(&self, rows: &[Measurement], x: &DVector<f64>) -> [Vec<f64>; 3] {
        let v = self.values(x);
        let mut r: [Vec<f64>; 3] = Default::default();
        for m in rows {
            let e = m.att.minus(&measured_attitude(&v, &m.cmd));
            for a in 0..3 {
                r[a].push(e[a]);
            }
        }
        r
    }

    /// Central-difference Jacobian of the attitude, rows (row, axis) in order.
    fn jacobian(&self, rows: &[Measurement], x: &DVector<f64>) -> DMatrix<f64> {
        let h = 1e-7;
        let mut jac = DMatrix::zeros(3 * rows.len(), x.len());
        for c in 0..x.len() {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[c] += h;
            xm[c] -= h;
            let (vp, vm) = (self.values(&xp), self.values(&xm));
            for (i, m) in rows.iter().enumerate() {
                let d: Attitude = measured_attitude(&vp, &m.cmd);
                let e = d.minus(&measured_attitude(&vm, &m.cmd));
                for a in 0..3 {
                    jac[(3 * i + a, c)] = e[a] / (2.0 * h);
                }
            }
        }
        jac
    }

    /// Iteratively reweighted Gauss–Newton: the weight of residual (i, a) is
    /// `weight(a, r)`, recomputed at each iterate, until the step is below
    /// 1e-13 rad, 2e-8″ (the fixed point is where Σ w·r·∂f = 0).
    fn irls(
        &self,
        rows: &[Measurement],
        mut x: DVector<f64>,
        weight: impl Fn(usize, f64) -> f64,
    ) -> DVector<f64> {
        for _ in 0..2000 {
            let r = self.residuals(rows, &x);
            let jac = self.jacobian(rows, &x);
            let k = x.len();
            let (mut a, mut g) = (DMatrix::zeros(k, k), DVector::zeros(k));
            for (ax, r_ax) in r.iter().enumerate() {
                for (i, &ri) in r_ax.iter().enumerate() {
                    let w = weight(ax, ri);
                    let row = jac.row(3 * i + ax);
                    a += w * row.transpose() * row;
                    g += w * ri * row.transpose();
                }
            }
            let step = a.cholesky().expect("a determined fit").solve(&g);
            x += &step;
            if step.amax() < 1e-13 {
                return x;
            }
        }
        panic!("the test's IRLS did not converge");
    }
}

/// 1.4826 × the median absolute deviation from the median, the median being the
/// order statistic n/2 (from 0) of the sorted values.
fn mad_scale(v: &[f64]) -> f64 {
    let mid = v.len() / 2;
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let med = s[mid];
    let mut d: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
    d.sort_by(f64::total_cmp);
    1.4826 * d[mid]
}

/// The IRLS weight ω(u) = ψ(u)/u of the loss.
fn omega(loss: Loss, u: f64) -> f64 {
    match loss {
        Loss::Huber => (1.345 / u.abs()).min(1.0),
        Loss::Cauchy => 1.0 / (1.0 + (u / 2.385).powi(2)),
        Loss::Squared => 1.0,
    }
}

/// The documented fit, written out: plain least squares; the axes weighted by
/// 1/σ̂² with σ̂² = Σr²/(n − k/3); then `rounds` robust rounds, each taking the
/// MAD scale of the current residuals and solving the loss to its optimum.
/// Returns the estimate after each robust round (rad).
fn documented_fit(rows: &[Measurement], terms: &[Term], loss: Loss) -> Vec<DVector<f64>> {
    let model = Model {
        terms: terms.to_vec(),
    };
    let x0 = DVector::zeros(terms.len());
    let plain = model.irls(rows, x0, |_, _| 1.0);
    let r = model.residuals(rows, &plain);
    let dof = rows.len() as f64 - terms.len() as f64 / 3.0;
    let var: Vec<f64> = r
        .iter()
        .map(|ra| ra.iter().map(|x| x * x).sum::<f64>() / dof)
        .collect();
    let mut x = model.irls(rows, plain, |a, _| 1.0 / var[a]);
    let mut rounds = Vec::new();
    for _ in 0..3 {
        let r = model.residuals(rows, &x);
        let s: Vec<f64> = r.iter().map(|ra| mad_scale(ra)).collect();
        x = model.irls(rows, x, |a, ra| omega(loss, ra / s[a]) / (s[a] * s[a]));
        rounds.push(x.clone());
    }
    rounds
}

/// The report's estimate of term `t` in its unit (arcsec or ppm).
fn reported(rep: &CalibrationReport, t: Term) -> f64 {
    match t.param() {
        Some(p) => rep.parameters[p].value_arcsec,
        None => rep.parameters.extra(t).expect("a fitted term").value,
    }
}

/// Checks `calibrate` against the documented two rounds, and that the rounds
/// differ enough that one round (or three) would fail the check.
fn check(terms: &[Term], choice: TermChoice, mount: bool, loss: Loss) {
    let rows = log_with_outliers(&truth(mount), 5);
    let settings = CalibrationSettings {
        loss,
        terms: choice,
        score_tests: false,
        ..Default::default()
    };
    let rep = calibrate(&rows, &settings).unwrap();
    let rounds = documented_fit(&rows, terms, loss);
    let mut gap = [0.0f64; 2];
    for (k, t) in terms.iter().enumerate() {
        let unit = |x: f64| t.to_unit(x);
        let (got, want) = (reported(&rep, *t), unit(rounds[1][k]));
        let tol = 1e-6 + 1e-6 * want.abs();
        assert!(
            (got - want).abs() < tol,
            "{loss} {t}: calibrate {got}, two robust rounds written here {want} \
             (one round {}, three {})",
            unit(rounds[0][k]),
            unit(rounds[2][k])
        );
        gap[0] = gap[0].max((unit(rounds[0][k]) - want).abs());
        gap[1] = gap[1].max((unit(rounds[2][k]) - want).abs());
    }
    // The test discriminates: one round and three rounds are both far outside the tolerance.
    assert!(
        gap[0] > 1e-4 && gap[1] > 1e-5,
        "{loss}: rounds too close: {gap:?}"
    );
}

#[test]
fn huber_five_terms_are_two_robust_rounds_of_the_documented_irls() {
    check(&Term::ALL[..5], TermChoice::default(), false, Loss::Huber);
}

#[test]
fn cauchy_five_terms_are_two_robust_rounds_of_the_documented_irls() {
    check(&Term::ALL[..5], TermChoice::default(), false, Loss::Cauchy);
}

#[test]
fn huber_term_fit_is_two_robust_rounds_of_the_documented_irls() {
    let set: TermSet = "paper,mount".parse().unwrap();
    check(&set.terms(), TermChoice::Set(set), true, Loss::Huber);
}
