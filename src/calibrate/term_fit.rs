//! The joint fit of a set of terms of the library ([`crate::terms`]): the
//! parameter mask of the set and the fixed terms over [`TermRows`], the one
//! stage schedule ([`super::schedule`]), and the fit's figures at the
//! solution (information, covariance scale, −2 log L) that the report, the
//! choice of terms and the score tests use.

use super::lm::Termination;
use super::problem::{Probe, Problem, Sums, TermRows};
use super::schedule::{self, FitOptions, LmRun, WarmStart};
use super::{CalibrationError, CalibrationSettings, FitStage, Loss};
use crate::rig::LogRows;
use crate::terms::{Term, TermSet, TermValues, N_TERMS};
use nalgebra::DMatrix;

/// The weights and the loss a fit ended with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct FitState {
    /// Weight per axis (1/σ²) where the rows give no sigmas.
    pub axis_weight: [f64; 3],
    /// The loss.
    pub loss: Loss,
    /// The loss' per-axis scales (normalised units).
    pub scale: [f64; 3],
}

/// A joint fit over a set of terms.
pub(super) struct TermFit {
    /// Every term's value at the solution.
    pub values: TermValues,
    /// JᵀWJ of the free terms at the solution (final weights).
    pub info: DMatrix<f64>,
    /// −2 log L up to a constant (per-axis variances profiled out unless absolute).
    pub m2ll: f64,
    /// 2 × the objective at the solution: χ² under the squared loss, the
    /// robust deviance Σρ(u) under another.
    pub deviance: f64,
    /// Solver iterations over all stages.
    pub iterations: u64,
    /// Why the last solver run stopped.
    pub termination: Termination,
    /// The weights and the loss at the end.
    pub state: FitState,
    /// The full 12-term normal equations at the solution.
    pub sums: Sums<N_TERMS>,
}

/// The term problem of `rows`.
pub(super) type TermProblem<'a> = Problem<'a, TermRows, N_TERMS>;

/// The starting values (terms outside `set` zero, fixed ones at their value) and the free terms.
fn layout(
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
) -> Result<(TermValues, Vec<Term>), CalibrationError> {
    let mut base = *start;
    for t in Term::ALL {
        if !set.has(*t) {
            base.set(*t, 0.0);
        }
        if let Some(v) = s.fixed_term(*t) {
            base.set(*t, v);
        }
    }
    Ok((base, free_terms(s, set)?))
}

/// The terms of `set` the settings do not fix: the parameter mask.
pub(super) fn free_terms(
    s: &CalibrationSettings,
    set: TermSet,
) -> Result<Vec<Term>, CalibrationError> {
    let free: Vec<Term> = set
        .terms()
        .into_iter()
        .filter(|t| s.fixed_term(*t).is_none())
        .collect();
    if free.is_empty() {
        return Err(CalibrationError::NothingToFit);
    }
    Ok(free)
}

/// The problem over `set` from `start` (its mask: the set's terms not fixed)
/// with the weights and loss of `state`.
pub(super) fn problem_at<'a>(
    rows: &'a LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
    state: FitState,
    probe: &'a Probe,
) -> Result<TermProblem<'a>, CalibrationError> {
    let (base, free) = layout(s, set, start)?;
    let free = free.iter().map(|t| t.index()).collect();
    let mut problem = Problem::new(rows, TermRows, free, base.0, state.axis_weight, probe);
    problem.absolute = rows.has_sigmas() || s.instrument_noise.is_some();
    problem.loss = state.loss;
    problem.scale = state.scale;
    Ok(problem)
}

/// The fit from `start` on every row: every stage of the schedule, the
/// robust rounds only with `robust`, every step evaluated.
fn cold_fit<'a>(
    rows: &'a LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
    robust: bool,
    probe: &'a Probe,
) -> Result<LmRun<'a, TermRows, N_TERMS>, CalibrationError> {
    let axis_weight = match (rows.has_sigmas(), s.instrument_noise) {
        (false, Some(n)) => n.map(|v| 1.0 / (v * v)),
        _ => [1.0; 3],
    };
    let state = FitState {
        axis_weight,
        loss: Loss::Squared,
        scale: [1.0; 3],
    };
    let problem = problem_at(rows, s, set, start, state, probe)?;
    let x0 = problem.free_of(&problem.base);
    schedule::fit_stages(problem, x0, s, 0.0, robust, &mut |_, _| {})
}

/// The fit's figures at the solution (from the last accepted trial's sums, or
/// those a confirmed final step kept at its end).
fn finish(run: LmRun<'_, TermRows, N_TERMS>) -> TermFit {
    let problem = &run.problem;
    let absolute = problem.absolute;
    let n = problem.rows.len() as f64;
    let values = run.values();
    let sums = problem.sums(&values);
    let info = problem.restrict(&sums).jtwj;
    let chi2: f64 = 2.0 * sums.cost.iter().sum::<f64>();
    // −2 log L: χ² with absolute noise; with the per-axis variances profiled out
    // Σ N·ln(RSS/N) (plain residuals, the weights undone).
    let m2ll = if absolute {
        chi2
    } else {
        (0..3)
            .map(|a| {
                n * (2.0 * sums.cost[a] / problem.axis_weight[a] / n)
                    .max(1e-300)
                    .ln()
            })
            .sum()
    };
    TermFit {
        values: TermValues(values),
        info,
        m2ll,
        deviance: chi2,
        iterations: run.iterations,
        termination: run.termination,
        state: FitState {
            axis_weight: problem.axis_weight,
            loss: problem.loss,
            scale: problem.scale,
        },
        sums,
    }
}

/// Fits the free terms of `set` (the settings' fixed terms held) from `start`
/// by the schedule's [`WarmStart::LastStage`] plan: a long log's sample gets
/// every stage, then every row the last ([`schedule::fit_last_stage`]).
pub(super) fn fit_terms(
    rows: &LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
    robust: bool,
    opts: &FitOptions,
) -> Result<TermFit, CalibrationError> {
    debug_assert_eq!(schedule::Schedule::TERMS.warm, WarmStart::LastStage);
    let probe = &opts.probe;
    let sample = schedule::warm_sample(rows).filter(|_| opts.warm_start);
    let Some(sample) = sample else {
        return Ok(finish(cold_fit(rows, s, set, start, robust, probe)?));
    };
    let warm = finish(cold_fit(&sample, s, set, start, robust, probe)?);
    let problem = problem_at(rows, s, set, &warm.values, warm.state, probe)?;
    let run = schedule::fit_last_stage(problem, warm.iterations, s, opts)?;
    Ok(finish(run))
}

/// Fits `set` from `start` with the weights, the loss and its scales of
/// `state` held: the fits `--terms auto` compares under a robust loss.
pub(super) fn fit_held(
    rows: &LogRows,
    s: &CalibrationSettings,
    set: TermSet,
    start: &TermValues,
    state: FitState,
    probe: &Probe,
) -> Result<TermFit, CalibrationError> {
    let problem = problem_at(rows, s, set, start, state, probe)?;
    let x0 = problem.free_of(&problem.base);
    let quiet = &mut |_, _| {};
    Ok(finish(schedule::run_stage(
        problem,
        x0,
        s,
        FitStage::Robust,
        0.0,
        quiet,
    )?))
}

/// ξ = Σψ′(u) / Σψ(u)² over every residual at `v`: the factor that makes
/// the drop in the robust deviance 2·Σ½ρ(u) a χ² statistic (the ρ-test of
/// an M-estimator, with the scale held), 1/σ² under the squared loss.
pub(super) fn xi(problem: &TermProblem<'_>, v: &TermValues) -> f64 {
    let tuning = problem.loss.tuning();
    let pt = crate::terms::PreparedTerms::new(v);
    let [d, p2] = super::problem::fold_chunks(
        problem.rows.len(),
        |chunk| {
            let mut acc = [0.0; 2];
            for m in chunk.map(|i| problem.rows.get(i)) {
                let r = m.att.minus(&pt.attitude(&m.cmd));
                let sw = problem.sqrt_w(&m);
                for k in 0..3 {
                    let (u, c) = (r[k] * sw[k], tuning * problem.scale[k]);
                    acc[0] += problem.loss.psi_slope(u, c);
                    acc[1] += (problem.loss.rho_weight(u, c).1 * u).powi(2);
                }
            }
            acc
        },
        [0.0; 2],
        |a, b| [a[0] + b[0], a[1] + b[1]],
    );
    if p2 > 0.0 && d > 0.0 {
        d / p2
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::JointAngles;
    use crate::rig::Measurement;
    use crate::terms::{measured_attitude, measured_attitude_jacobian};
    use nalgebra::DVector;
    use rand::{Rng, SeedableRng};
    use schedule::{FINAL_STEP_CHECK, WARM_ROWS};
    use std::sync::atomic::Ordering;

    /// The squared-loss problem over every term from `v` with axis weights `w`.
    fn all_terms<'a>(
        rows: &'a LogRows,
        v: TermValues,
        w: [f64; 3],
        probe: &'a Probe,
    ) -> TermProblem<'a> {
        Problem::new(rows, TermRows, (0..N_TERMS).collect(), v.0, w, probe)
    }

    fn truth() -> TermValues {
        let a = [
            24.0, -17.5, 22.0, -15.0, 12.0, 20.0, -10.0, 8.0, -12.0, -100.0, 200.0, 50.0,
        ];
        TermValues(std::array::from_fn(|k| Term::ALL[k].from_unit(a[k])))
    }

    /// Random poses over ±10°, the truth's measured attitude plus 1″ noise.
    fn rows(n: usize, seed: u64) -> LogRows {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let v = truth();
        let noise = crate::model::arcsec_to_rad(1.0);
        (0..n)
            .map(|i| {
                let cmd = JointAngles::from_deg(
                    rng.random_range(-10.0..10.0),
                    rng.random_range(0.0..10.0),
                    rng.random_range(-10.0..10.0),
                );
                let mut att = measured_attitude(&v, &cmd);
                att.yaw += noise * rng.random_range(-1.7..1.7);
                att.roll += noise * rng.random_range(-1.7..1.7);
                att.pitch += noise * rng.random_range(-1.7..1.7);
                Measurement {
                    line: i + 1,
                    cmd,
                    att,
                    sigma: None,
                }
            })
            .collect()
    }

    /// The sums against JᵀWJ, JᵀWr and ½ rᵀWr of the stacked 3n × 12 Jacobian,
    /// built from the unprepared chain, with a robust loss' weights.
    #[test]
    fn sums_are_the_stacked_normal_equations() {
        let rows = rows(300, 1);
        let mut v = truth();
        v.0[5] *= 1.5;
        v.0[10] *= 0.5;
        let probe = Probe::default();
        let mut p = all_terms(&rows, v, [2.0, 0.5, 1.0], &probe);
        p.loss = Loss::Huber;
        p.scale = [3e-6, 4e-6, 5e-6];
        let got = p.sums(&v.0);
        let (got_a, got_g) = (got.total_a(), got.total_g());
        let (n, tuning) = (rows.len(), Loss::Huber.tuning());
        let mut j = DMatrix::zeros(3 * n, N_TERMS);
        let (mut u, mut w, mut cost) = (DVector::zeros(3 * n), DVector::zeros(3 * n), 0.0);
        for (i, m) in rows.iter().enumerate() {
            let (att, jac) = measured_attitude_jacobian(&v, &m.cmd);
            let r = m.att.minus(&att);
            for k in 0..3 {
                let sw = p.axis_weight[k].sqrt();
                u[3 * i + k] = r[k] * sw;
                let (rho, omega) = Loss::Huber.rho_weight(u[3 * i + k], tuning * p.scale[k]);
                cost += 0.5 * rho;
                w[3 * i + k] = omega;
                for c in 0..N_TERMS {
                    j[(3 * i + k, c)] = jac[(k, c)] * sw;
                }
            }
        }
        let wj = DMatrix::from_fn(3 * n, N_TERMS, |r, c| w[r] * j[(r, c)]);
        let a = j.transpose() * &wj;
        let g = wj.transpose() * &u;
        let rel = |x: f64, y: f64, s: f64| (x - y).abs() / s;
        let amax = a.amax();
        for r in 0..N_TERMS {
            for c in 0..N_TERMS {
                assert!(rel(got_a[(r, c)], a[(r, c)], amax) < 1e-12, "a({r},{c})");
            }
            assert!(rel(got_g[r], g[r], g.amax()) < 1e-10, "g({r})");
        }
        let total: f64 = got.cost.iter().sum();
        assert!(rel(total, cost, cost) < 1e-12, "{total} vs {cost}");
        assert!(
            w.iter().any(|x| *x < 1.0),
            "the loss must down-weight some residuals"
        );
        // The cost-only pass gives the sums' cost bit for bit.
        assert_eq!(p.costs(&v.0), got.cost);
    }

    /// Cost-first trials and reused sums change no bit of a fit (every stage:
    /// plain, axis weights, robust).
    #[test]
    fn cost_first_trials_and_reused_sums_change_nothing() {
        let rows = rows(2000, 2);
        let s = CalibrationSettings {
            loss: Loss::Huber,
            ..CalibrationSettings::default()
        };
        let start = TermValues::default();
        let opts = FitOptions::default();
        let fast = fit_terms(&rows, &s, TermSet::all(), &start, true, &opts).unwrap();
        assert!(
            opts.probe.cost_passes.load(Ordering::Relaxed) > 0,
            "no trial was formed cost first"
        );
        let mut plain_opts = FitOptions::default();
        plain_opts.probe.plain_passes = true;
        let plain = fit_terms(&rows, &s, TermSet::all(), &start, true, &plain_opts).unwrap();
        assert_eq!(fast.values, plain.values);
        assert_eq!(fast.info, plain.info);
        assert_eq!(fast.m2ll.to_bits(), plain.m2ll.to_bits());
        assert_eq!(fast.deviance.to_bits(), plain.deviance.to_bits());
        assert_eq!(fast.iterations, plain.iterations);
        // And the fit finds the truth (within 4σ, σ from the fit's own covariance).
        let sd = sds(&fast, rows.len(), false);
        for (i, t) in Term::ALL.iter().enumerate() {
            let z = (fast.values.get(*t) - truth().get(*t)) / sd[i];
            assert!(z.abs() < 4.0, "{t}: z = {z}");
        }
    }

    /// Sums kept at one set of axis weights and re-weighted to another are the
    /// sums formed directly at the other (to rounding).
    #[test]
    fn reweighted_sums_are_the_sums_at_the_new_weights() {
        let rows = rows(500, 3);
        let v = truth();
        let probe = Probe::default();
        let mut p = all_terms(&rows, v, [1.0; 3], &probe);
        let kept = p.sums(&v.0);
        p.axis_weight = [4.0, 0.25, 9.0];
        let got = p.cached(&v.0).expect("re-weighted from the kept sums");
        let direct = p.full_sums(&v.0);
        for k in 0..3 {
            let amax = direct.a[k].amax();
            assert!((got.a[k] - direct.a[k]).amax() < 1e-12 * amax, "axis {k}");
            assert!((got.g[k] - direct.g[k]).amax() < 1e-12 * direct.g[k].amax());
            assert!((got.cost[k] - direct.cost[k]).abs() < 1e-12 * direct.cost[k]);
            assert!(
                (kept.cost[k] * p.axis_weight[k] - direct.cost[k]).abs() < 1e-12 * direct.cost[k]
            );
        }
        // Not under a robust loss: its weights are not a scale of the sums.
        p.loss = Loss::Huber;
        assert!(p.cached(&v.0).is_none());
    }

    /// A long log's fit (a sample's fit, then the last stage on every row)
    /// against the fit of every stage on every row: the same estimate to a
    /// small fraction of σ, the same σ.
    #[test]
    fn the_warm_start_of_a_long_log_gives_the_fit_of_every_row() {
        let rows = rows(4 * WARM_ROWS, 4);
        for loss in [Loss::Squared, Loss::Huber] {
            let s = CalibrationSettings {
                loss,
                ..CalibrationSettings::default()
            };
            let start = TermValues::default();
            let opts = FitOptions::default();
            let warm = fit_terms(&rows, &s, TermSet::all(), &start, true, &opts).unwrap();
            let cold = cold_fit(&rows, &s, TermSet::all(), &start, true, &opts.probe);
            let cold = finish(cold.unwrap());
            let sd = |f: &TermFit| sds(f, rows.len(), false);
            let (sw, sc) = (sd(&warm), sd(&cold));
            for (i, t) in Term::ALL.iter().enumerate() {
                let dz = (warm.values.get(*t) - cold.values.get(*t)) / sc[i];
                assert!(dz.abs() < 0.02, "{loss}: {t} moved {dz} sigma");
                assert!(
                    (sw[i] / sc[i] - 1.0).abs() < 2e-3,
                    "{loss}: {t} sd {} vs {}",
                    sw[i],
                    sc[i]
                );
            }
            assert!(warm.iterations < cold.iterations + 20);
        }
    }

    /// The σ of every term of a fit of them all to `n` rows from its
    /// (JᵀWJ)⁻¹, scaled by χ²/(3n − k) unless the noise is `absolute`.
    fn sds(f: &TermFit, n: usize, absolute: bool) -> Vec<f64> {
        let k = N_TERMS as f64;
        let scale = match absolute {
            true => 1.0,
            false => f.deviance / (3.0 * n as f64 - k),
        };
        let c = f.info.clone().cholesky().unwrap().inverse() * scale;
        (0..N_TERMS).map(|i| c[(i, i)].sqrt()).collect()
    }

    /// The long log's fit with the final step's tolerance and check `o`, the gradient
    /// passes it made and the step its confirmation found left.
    fn long_fit(
        rows: &LogRows,
        s: &CalibrationSettings,
        o: Option<(f64, f64)>,
    ) -> (TermFit, usize, Option<f64>) {
        let opts = FitOptions {
            final_step_tol: o.map(|o| o.0),
            final_step_check: o.map(|o| o.1),
            ..FitOptions::default()
        };
        let fit = fit_terms(rows, s, TermSet::all(), &TermValues::default(), true, &opts);
        let passes = opts.probe.gradient_passes.load(Ordering::Relaxed);
        let left = *opts.probe.step_left.lock().unwrap();
        (fit.unwrap(), passes, left)
    }

    /// The long log's last plain stage ends with an unevaluated final step,
    /// confirmed by one gradient pass, and gives the fit with every step
    /// evaluated: estimates within 2e-3σ, σ within 1e-3, and the objective
    /// reported (−2 log L, χ²) the one at the final point, as a separate cost
    /// pass there finds it. Noise not stated (the axes re-weighted after the
    /// stage) and stated (absolute).
    #[test]
    fn the_final_step_of_a_long_log_is_confirmed_and_gives_the_fit_of_every_step() {
        let rows = rows(4 * WARM_ROWS, 5);
        for noise in [None, Some([crate::model::arcsec_to_rad(1.0); 3])] {
            let s = CalibrationSettings {
                instrument_noise: noise,
                ..CalibrationSettings::default()
            };
            let (fast, passes, left) = long_fit(&rows, &s, None);
            assert_eq!(fast.termination, Termination::FinalStep, "{noise:?}");
            assert_eq!(passes, 1, "one confirming pass");
            let left = left.expect("the step was confirmed");
            assert!(left <= FINAL_STEP_CHECK, "{left}");
            let (every, passes, _) = long_fit(&rows, &s, Some((0.0, 0.0)));
            assert_ne!(every.termination, Termination::FinalStep);
            assert_eq!(passes, 0);
            let sd = |f: &TermFit| sds(f, rows.len(), noise.is_some());
            let (sf, se) = (sd(&fast), sd(&every));
            for (i, t) in Term::ALL.iter().enumerate() {
                let dz = (fast.values.get(*t) - every.values.get(*t)) / se[i];
                assert!(dz.abs() < 2e-3, "{noise:?}: {t} moved {dz} sigma");
                let rel = sf[i] / se[i] - 1.0;
                assert!(rel.abs() < 1e-3, "{noise:?}: {t} sd {rel:e} relative");
            }
            assert!((fast.m2ll - every.m2ll).abs() < 1e-3, "{noise:?}");
            // The objective reported is the final point's, not the quadratic model's.
            let probe = Probe::default();
            let v = &fast.values;
            let p = problem_at(&rows, &s, TermSet::all(), v, fast.state, &probe).unwrap();
            let chi2 = 2.0 * p.costs(&v.0).iter().sum::<f64>();
            assert!((fast.deviance - chi2).abs() < 1e-12 * chi2, "{noise:?}");
        }
    }

    /// A confirmation that finds the step left above its tolerance (forced:
    /// half the step a first run found left) makes the stage go on with every
    /// step evaluated, to the fit with every step evaluated.
    #[test]
    fn a_final_step_that_fails_its_confirmation_goes_on() {
        let rows = rows(4 * WARM_ROWS, 6);
        let s = CalibrationSettings::default();
        let (_, _, left) = long_fit(&rows, &s, None);
        let left = left.expect("a final step was taken");
        assert!(left > 0.0);
        let tol = schedule::Schedule::TERMS.final_step_tol;
        let (caught, passes, found) = long_fit(&rows, &s, Some((tol, 0.5 * left)));
        assert_eq!(passes, 1);
        assert_eq!(found, Some(left), "the same step, the same pass");
        assert_ne!(caught.termination, Termination::FinalStep);
        let (every, _, _) = long_fit(&rows, &s, Some((0.0, 0.0)));
        let se = sds(&every, rows.len(), false);
        for (i, t) in Term::ALL.iter().enumerate() {
            let dz = (caught.values.get(*t) - every.values.get(*t)) / se[i];
            assert!(dz.abs() < 2e-3, "{t} moved {dz} sigma");
        }
    }

    /// The gradient pass gives the full sums' gradient and objective bit for bit.
    #[test]
    fn the_gradient_pass_is_the_full_sums_gradient() {
        let rows = rows(700, 7);
        let mut v = truth();
        v.0[3] *= 1.2;
        let probe = Probe::default();
        let mut p = all_terms(&rows, v, [2.0, 0.5, 1.0], &probe);
        p.loss = Loss::Huber;
        p.scale = [3e-6, 4e-6, 5e-6];
        let full = p.full_sums(&v.0);
        let (g, cost) = p.gradient(&v.0);
        assert_eq!(cost, full.cost);
        assert_eq!(g, full.g);
    }
}
