//! The planner against independent computations: the Jacobian by finite
//! differences of the attitude, the equivalence theorem evaluated here, an
//! exchange algorithm and a brute-force tour written here, the Cramér–Rao
//! bound of the calibrate stage, and Monte Carlo fits of simulated logs.

use dockcal::calibrate::{calibrate, cramer_rao_std, CalibrationSettings};
use dockcal::io::Problem;
use dockcal::model::{arcsec_to_rad, rad_to_arcsec, JointAngles, ModelKind, RigParams};
use dockcal::plan::{
    candidates, plan, tour, Criterion, Infos, Method, PaperTerms, PlanError, PlanRequest,
    PlanSettings,
};
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};
use nalgebra::{DMatrix, Matrix5};
use rand::{Rng, SeedableRng};
use std::path::Path;

fn problem() -> Problem {
    Problem::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/problems/paper-rig.toml"
    )))
    .unwrap()
}

fn noise(pr: &Problem) -> [f64; 3] {
    pr.instrument_noise.unwrap().map(rad_to_arcsec)
}

/// ∂(attitude, arcsec)/∂(term, arcsec) at the ideal rig by central differences of the attitude.
fn fd_jacobian(pose: &JointAngles) -> [[f64; 5]; 3] {
    let h = 1e-6;
    let mut j = [[0.0; 5]; 3];
    for c in 0..5 {
        let (mut up, mut dn) = ([0.0; 5], [0.0; 5]);
        up[c] = h;
        dn[c] = -h;
        let a = ModelKind::Exact
            .attitude(&RigParams::from_array(up), pose)
            .to_array();
        let b = ModelKind::Exact
            .attitude(&RigParams::from_array(dn), pose)
            .to_array();
        for r in 0..3 {
            j[r][c] = (a[r] - b[r]) / (2.0 * h);
        }
    }
    j
}

/// Σ over `poses` of Jᵀ Σ⁻¹ J, from the finite-difference Jacobian.
fn fd_information(poses: &[(JointAngles, f64)], noise: [f64; 3]) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(5, 5);
    for (p, w) in poses {
        let j = fd_jacobian(p);
        for a in 0..5 {
            for b in 0..5 {
                m[(a, b)] += w
                    * (0..3)
                        .map(|r| j[r][a] * j[r][b] / (noise[r] * noise[r]))
                        .sum::<f64>();
            }
        }
    }
    m
}

#[cfg(feature = "sdp")]
fn logdet(m: &DMatrix<f64>) -> f64 {
    m.clone().determinant().ln()
}

#[cfg(feature = "sdp")]
fn trace_inv(m: &DMatrix<f64>) -> f64 {
    m.clone().try_inverse().unwrap().trace()
}

fn fixed5(m: &DMatrix<f64>) -> Matrix5<f64> {
    m.fixed_view::<5, 5>(0, 0).into_owned()
}

#[test]
fn n24_paper_terms_beat_the_paper_groups_by_0_65() {
    let pr = problem();
    let noise = noise(&pr);
    let req = PlanRequest {
        poses: 24,
        noise_arcsec: noise,
        method: Method::Multiplicative,
        ..Default::default()
    };
    let p = plan(&PaperTerms::at_zero(), &pr.rig.joint_range, &req, &pr.plan).unwrap();
    let rows = p.rows();
    assert_eq!(rows.len(), 24);
    // The paper's 24 groups by the calibrate stage's own Cramér–Rao bound.
    let groups: Vec<JointAngles> = pr
        .rig
        .groups
        .iter()
        .map(|&(a, b)| JointAngles::new(a, b, 0.0))
        .collect();
    let paper = cramer_rao_std(
        &groups,
        &RigParams::ideal(),
        noise.map(arcsec_to_rad),
        ModelKind::Exact,
        &[None; 5],
    );
    let paper_worst = rad_to_arcsec(paper[0].unwrap().max(paper[1].unwrap()));
    // The plan's covariance against the finite-difference information of its rows.
    let fd = fd_information(&rows.iter().map(|&r| (r, 1.0)).collect::<Vec<_>>(), noise)
        .try_inverse()
        .unwrap();
    let sd = p.sd();
    for k in 0..5 {
        let want = fd[(k, k)].sqrt();
        assert!(
            (sd[k] - want).abs() < 1e-4 * want,
            "term {k}: {} vs {want}",
            sd[k]
        );
    }
    let worst = sd[0].max(sd[1]);
    assert!(
        worst <= 0.65 * paper_worst,
        "plan {worst:.3}″ vs paper {paper_worst:.3}″"
    );
    eprintln!(
        "worst delta sd: plan {worst:.3}″, paper's groups {paper_worst:.3}″, ratio {:.3}",
        worst / paper_worst
    );
}

#[test]
fn every_stop_lies_in_the_joint_range_and_counts_add_up() {
    let pr = problem();
    let req = PlanRequest {
        poses: 12,
        check_poses: 5,
        repeats: 3,
        criterion: Criterion::A,
        method: Method::Multiplicative,
        ..Default::default()
    };
    let s = PlanSettings {
        candidate_spacing_deg: 1.0,
        ..PlanSettings::default()
    };
    let p = plan(&PaperTerms::at_zero(), &pr.rig.joint_range, &req, &s).unwrap();
    assert_eq!(p.rows().len(), (12 + 5) * 3);
    assert_eq!(p.stops.iter().filter(|s| s.check).count(), 5);
    let r = pr.rig.joint_range;
    for s in &p.stops {
        assert!(
            r.psi.contains(s.pose.psi)
                && r.theta.contains(s.pose.theta)
                && r.phi.contains(s.pose.phi),
            "{:?}",
            s.pose.to_deg()
        );
        assert_eq!(s.rows % 3, 0);
    }
    // Check poses keep their distance from the design and each other.
    let design: Vec<_> = p
        .stops
        .iter()
        .filter(|s| !s.check)
        .map(|s| s.pose)
        .collect();
    for c in p.stops.iter().filter(|s| s.check) {
        assert!(design.iter().all(|d| d != &c.pose));
    }
}

#[test]
fn too_few_poses_zero_repeats_and_bad_settings_are_refused() {
    let pr = problem();
    let t = PaperTerms::at_zero();
    let r = &pr.rig.joint_range;
    let s = PlanSettings::default();
    let e = plan(
        &t,
        r,
        &PlanRequest {
            poses: 4,
            ..Default::default()
        },
        &s,
    )
    .unwrap_err();
    assert_eq!(e, PlanError::TooFewPoses { poses: 4, terms: 5 });
    let e = plan(
        &t,
        r,
        &PlanRequest {
            repeats: 0,
            ..Default::default()
        },
        &s,
    )
    .unwrap_err();
    assert_eq!(e, PlanError::NoRepeats);
    let bad = PlanSettings {
        joint_speed_deg_per_s: 0.0,
        ..PlanSettings::default()
    };
    match plan(&t, r, &PlanRequest::default(), &bad) {
        Err(PlanError::Setting(e)) => {
            assert_eq!(
                (e.section, e.key.as_str()),
                ("plan", "joint_speed_deg_per_s")
            );
            assert_eq!(
                e.to_string(),
                "plan.joint_speed_deg_per_s = 0 must be within [0.001, 10000] (a rig's joints move at 0.001 deg/s at slowest; below, a plan's travel time is years)"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[cfg(not(feature = "sdp"))]
#[test]
fn e_and_clarabel_without_sdp_name_the_feature() {
    let pr = problem();
    let s = PlanSettings {
        candidate_spacing_deg: 2.0,
        ..PlanSettings::default()
    };
    let t = PaperTerms::at_zero();
    for req in [
        PlanRequest {
            criterion: Criterion::E,
            ..Default::default()
        },
        PlanRequest {
            method: Method::Clarabel,
            ..Default::default()
        },
    ] {
        let e = plan(&t, &pr.rig.joint_range, &req, &s).unwrap_err();
        assert!(
            matches!(e, PlanError::NeedsSdp(_)) && e.to_string().contains("--features sdp"),
            "{e}"
        );
    }
}

/// The relaxed D and A designs meet the equivalence theorem's condition,
/// evaluated here with the finite-difference information of every candidate.
#[test]
fn relaxed_designs_satisfy_the_equivalence_theorem() {
    let pr = problem();
    let noise = noise(&pr);
    let s = PlanSettings {
        candidate_spacing_deg: 1.0,
        ..PlanSettings::default()
    };
    let (cands, _) = candidates(&pr.rig.joint_range, s.candidate_spacing_deg);
    let infos = Infos::new(&PaperTerms::at_zero(), &cands, noise);
    let each: Vec<DMatrix<f64>> = cands
        .iter()
        .map(|c| fd_information(&[(*c, 1.0)], noise))
        .collect();
    for c in [Criterion::D, Criterion::A] {
        let (w, summary) = dockcal::plan::relaxed::solve(&infos, c, &s).unwrap();
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12 && w.iter().all(|&x| x >= 0.0));
        let m = each
            .iter()
            .zip(&w)
            .fold(DMatrix::zeros(5, 5), |acc, (mi, wi)| acc + mi * *wi);
        let inv = m.clone().try_inverse().unwrap();
        let (g, t): (Vec<f64>, f64) = match c {
            Criterion::D => (each.iter().map(|mi| (&inv * mi).trace()).collect(), 5.0),
            _ => (
                each.iter().map(|mi| (&inv * &inv * mi).trace()).collect(),
                inv.trace(),
            ),
        };
        let gmax = g.iter().copied().fold(0.0, f64::max);
        assert!(
            gmax <= t * (1.0 + s.tolerance) * (1.0 + 1e-5),
            "{c}: max g {gmax} vs t {t}"
        );
        let bound = summary.efficiency_bound.unwrap();
        assert!(
            (bound - t / gmax).abs() < 1e-5,
            "{c}: bound {bound} vs {}",
            t / gmax
        );
    }
}

/// A Fedorov exchange written here, from random starts: it never beats the
/// relaxed optimum by more than the certificate allows, and the planner's
/// design is at least as good as the best it finds.
#[test]
fn an_independent_exchange_respects_the_certificate() {
    let pr = problem();
    let noise = noise(&pr);
    let s = PlanSettings {
        candidate_spacing_deg: 1.0,
        ..PlanSettings::default()
    };
    let (cands, _) = candidates(&pr.rig.joint_range, s.candidate_spacing_deg);
    // Fixed-size 5 × 5 matrices: the exchange factors ~40,000 of them per sweep.
    let each: Vec<Matrix5<f64>> = cands
        .iter()
        .map(|c| fixed5(&fd_information(&[(*c, 1.0)], noise)))
        .collect();
    let n = 24;
    for c in [Criterion::D, Criterion::A] {
        // Larger is better here: log det or −tr M⁻¹, per pose; None when M is singular.
        let score = |m: &Matrix5<f64>| {
            let ch = (m / n as f64).cholesky()?;
            Some(match c {
                Criterion::D => 2.0 * ch.l_dirty().diagonal().map(f64::ln).sum(),
                // tr M⁻¹ = ‖L⁻¹‖²_F for M = L Lᵀ.
                _ => -ch
                    .l()
                    .solve_lower_triangular(&Matrix5::identity())?
                    .norm_squared(),
            })
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut best = f64::NEG_INFINITY;
        for _ in 0..3 {
            let mut pick: Vec<usize> = (0..n).map(|_| rng.random_range(0..cands.len())).collect();
            loop {
                let m: Matrix5<f64> = pick.iter().map(|&i| each[i]).sum();
                let now = score(&m).unwrap_or(f64::NEG_INFINITY);
                let mut top = (now, usize::MAX, 0);
                for r in 0..n {
                    let out = m - each[pick[r]];
                    for (a, ea) in each.iter().enumerate() {
                        if let Some(v) = score(&(out + ea))
                            && v > top.0 + 1e-12
                        {
                            top = (v, r, a);
                        }
                    }
                }
                if top.1 == usize::MAX {
                    best = best.max(now);
                    break;
                }
                pick[top.1] = top.2;
            }
        }
        let req = PlanRequest {
            poses: n,
            criterion: c,
            noise_arcsec: noise,
            method: Method::Multiplicative,
            ..Default::default()
        };
        let p = plan(&PaperTerms::at_zero(), &pr.rig.joint_range, &req, &s).unwrap();
        let rows = p.rows();
        let mine = score(&fixed5(&fd_information(
            &rows.iter().map(|&r| (r, 1.0)).collect::<Vec<_>>(),
            noise,
        )))
        .expect("the planner's design is nonsingular");
        assert!(
            mine >= best - 1e-4 * best.abs(),
            "{c}: planner {mine} vs exchange {best}"
        );
        // The relaxed optimum bounds every exact design, within the certificate.
        let b = p.relaxed.efficiency_bound.unwrap();
        let relaxed = p.relaxed.value;
        match c {
            Criterion::D => assert!(best <= relaxed - 5.0 * b.ln() + 1e-9, "{best} vs {relaxed}"),
            _ => assert!(-best >= relaxed * b - 1e-9, "{} vs {relaxed}", -best),
        }
        eprintln!("{c}: planner {mine:.6}, independent exchange {best:.6}, relaxed {relaxed:.6}");
    }
}

/// The 2-opt order is a permutation, no longer than nearest neighbour, and
/// no shorter than the best order found by brute force.
#[test]
fn the_order_is_between_the_optimum_and_nearest_neighbour() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let speed = 2f64.to_radians();
    let cheb = |a: &JointAngles, b: &JointAngles| {
        let (x, y) = (a.to_deg(), b.to_deg());
        (0..3).map(|i| (x[i] - y[i]).abs()).fold(0.0, f64::max) / 2.0
    };
    for _ in 0..20 {
        let poses: Vec<JointAngles> = (0..7)
            .map(|_| {
                JointAngles::from_deg(
                    rng.random_range(0.0..10.0),
                    rng.random_range(0.0..10.0),
                    rng.random_range(0.0..10.0),
                )
            })
            .collect();
        let (order, before) = tour::order(&poses, speed);
        let mut sorted = order.clone();
        sorted.sort();
        assert_eq!(sorted, (0..7).collect::<Vec<_>>());
        let len = |o: &[usize]| {
            o.windows(2)
                .map(|w| cheb(&poses[w[0]], &poses[w[1]]))
                .sum::<f64>()
        };
        let mine = len(&order);
        assert!(
            (tour::path_time(&order.iter().map(|&i| poses[i]).collect::<Vec<_>>(), speed) - mine)
                .abs()
                < 1e-9
        );
        assert!(mine <= before + 1e-9);
        // Brute force over every open path.
        let mut best = f64::INFINITY;
        let mut perm: Vec<usize> = (0..7).collect();
        permute(&mut perm, 0, &mut |p| best = best.min(len(p)));
        assert!(mine >= best - 1e-9);
        assert!(mine <= 1.5 * best, "2-opt {mine} vs optimum {best}");
    }
}

fn permute(p: &mut Vec<usize>, k: usize, f: &mut impl FnMut(&[usize])) {
    if k == p.len() {
        f(p);
        return;
    }
    for i in k..p.len() {
        p.swap(k, i);
        permute(p, k + 1, f);
        p.swap(k, i);
    }
}

/// 500 simulated logs at the planned poses, each fitted by the calibrate
/// stage: the empirical sd of every term lies within 10 % of the predicted.
#[test]
fn monte_carlo_sd_matches_the_prediction() {
    let pr = problem();
    let noise = noise(&pr);
    let req = PlanRequest {
        poses: 24,
        noise_arcsec: noise,
        method: Method::Multiplicative,
        ..Default::default()
    };
    let p = plan(&PaperTerms::at_zero(), &pr.rig.joint_range, &req, &pr.plan).unwrap();
    let poses: Vec<[f64; 3]> = p.rows().iter().map(|r| r.to_array()).collect();
    let settings = CalibrationSettings {
        instrument_noise: Some(noise.map(arcsec_to_rad)),
        ..Default::default()
    };
    let runs = 500;
    let mut est: Vec<Vec<f64>> = vec![Vec::new(); 5];
    for seed in 0..runs as u64 {
        let spec = SimulationSpec {
            poses: PoseSet::Listed {
                poses: poses.clone(),
            },
            noise: noise.map(arcsec_to_rad),
            seed: 1000 + seed,
            ..Default::default()
        };
        let log = simulate(&spec, &pr.rig.envelope).unwrap();
        let rep = calibrate(&log.rows, &settings).unwrap();
        for (k, (_, e)) in rep.parameters.iter().enumerate() {
            est[k].push(e.value_arcsec);
        }
    }
    let predicted = p.sd();
    for k in 0..5 {
        let mean = est[k].iter().sum::<f64>() / runs as f64;
        let sd =
            (est[k].iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (runs - 1) as f64).sqrt();
        eprintln!(
            "{}: empirical sd {sd:.4}, predicted {:.4}, ratio {:.3}",
            p.terms[k],
            predicted[k],
            sd / predicted[k]
        );
        assert!(
            (sd / predicted[k] - 1.0).abs() <= 0.10,
            "{}: empirical {sd} vs predicted {}",
            p.terms[k],
            predicted[k]
        );
    }
}

/// Clarabel's PSD formulations reach the multiplicative algorithm's optimum
/// (D, A), and its E design is at least as good in λ_min as any other design here.
#[cfg(feature = "sdp")]
#[test]
fn clarabel_matches_the_multiplicative_algorithm() {
    let pr = problem();
    let noise = noise(&pr);
    let s = PlanSettings {
        candidate_spacing_deg: 1.0,
        ..PlanSettings::default()
    };
    let (cands, _) = candidates(&pr.rig.joint_range, s.candidate_spacing_deg);
    let infos = Infos::new(&PaperTerms::at_zero(), &cands, noise);
    let each: Vec<DMatrix<f64>> = cands
        .iter()
        .map(|c| fd_information(&[(*c, 1.0)], noise))
        .collect();
    let info_of = |w: &[f64]| {
        each.iter()
            .zip(w)
            .fold(DMatrix::zeros(5, 5), |a, (m, x)| a + m * *x)
    };
    let mut designs = Vec::new();
    for c in [Criterion::D, Criterion::A] {
        let (wm, sm) = dockcal::plan::relaxed::solve(&infos, c, &s).unwrap();
        let (wc, sc) = dockcal::plan::sdp::solve(&infos, c).unwrap();
        assert_eq!(sc.solver_status.as_deref(), Some("Solved"));
        let (mm, mc) = (info_of(&wm), info_of(&wc));
        let (vm, vc) = match c {
            Criterion::D => (logdet(&mm), logdet(&mc)),
            _ => (-trace_inv(&mm), -trace_inv(&mc)),
        };
        assert!(
            (vm - vc).abs() <= 1e-3 * vm.abs().max(1.0),
            "{c}: multiplicative {vm} vs Clarabel {vc}"
        );
        assert!(sc.efficiency_bound.unwrap() > 0.999 && sm.efficiency_bound.unwrap() > 0.999);
        designs.push(mm);
    }
    let (we, se) = dockcal::plan::sdp::solve(&infos, Criterion::E).unwrap();
    let lam = |m: &DMatrix<f64>| m.clone().symmetric_eigen().eigenvalues.min();
    let le = lam(&info_of(&we));
    for m in &designs {
        assert!(le >= lam(m) * (1.0 - 1e-6), "E {le} vs {}", lam(m));
    }
    // The uniform design over every candidate too.
    assert!(le >= lam(&info_of(&vec![1.0 / cands.len() as f64; cands.len()])));
    assert!(se.efficiency_bound.unwrap() > 0.999);
}

/// With the PSD cone, the full 0.5° plan meets the same target and every criterion runs.
#[cfg(feature = "sdp")]
#[test]
fn clarabel_plans_meet_the_target() {
    let pr = problem();
    let noise = noise(&pr);
    let groups: Vec<JointAngles> = pr
        .rig
        .groups
        .iter()
        .map(|&(a, b)| JointAngles::new(a, b, 0.0))
        .collect();
    let paper = cramer_rao_std(
        &groups,
        &RigParams::ideal(),
        noise.map(arcsec_to_rad),
        ModelKind::Exact,
        &[None; 5],
    );
    let paper_worst = rad_to_arcsec(paper[0].unwrap().max(paper[1].unwrap()));
    for c in [Criterion::D, Criterion::A, Criterion::E] {
        let req = PlanRequest {
            criterion: c,
            noise_arcsec: noise,
            method: Method::Clarabel,
            ..Default::default()
        };
        let p = plan(&PaperTerms::at_zero(), &pr.rig.joint_range, &req, &pr.plan).unwrap();
        assert_eq!(p.relaxed.method, Method::Clarabel);
        let sd = p.sd();
        assert!(sd[0].max(sd[1]) <= 0.65 * paper_worst, "{c}: {sd:?}");
    }
}

// ---- The term library: paper, mount, scale ----

use dockcal::plan::LibraryTerms;
use dockcal::terms::{measured_attitude, Term, TermChoice, TermSet, TermValues};

fn pms() -> TermSet {
    "paper,mount,scale".parse().unwrap()
}

/// ∂(attitude, arcsec)/∂(term, its unit) at zero errors by central differences of `measured_attitude`.
fn fd_library_jacobian(set: TermSet, pose: &JointAngles) -> Vec<[f64; 3]> {
    let h = 1e-6;
    set.terms()
        .iter()
        .map(|&t| {
            let (mut up, mut dn) = (TermValues::default(), TermValues::default());
            up.set(t, h);
            dn.set(t, -h);
            let a = measured_attitude(&up, pose).to_array();
            let b = measured_attitude(&dn, pose).to_array();
            // h of the term in its unit: arcsec of an angle, ppm of a scale.
            let h_unit = t.to_unit(h);
            [0, 1, 2].map(|r| rad_to_arcsec(a[r] - b[r]) / (2.0 * h_unit))
        })
        .collect()
}

fn fd_library_information(set: TermSet, poses: &[JointAngles], noise: [f64; 3]) -> DMatrix<f64> {
    let k = set.terms().len();
    let mut m = DMatrix::zeros(k, k);
    for p in poses {
        let j = fd_library_jacobian(set, p);
        for a in 0..k {
            for b in 0..k {
                m[(a, b)] += (0..3)
                    .map(|r| j[a][r] * j[b][r] / (noise[r] * noise[r]))
                    .sum::<f64>();
            }
        }
    }
    m
}

fn rho(c: &DMatrix<f64>, i: usize, j: usize) -> f64 {
    c[(i, j)] / (c[(i, i)] * c[(j, j)]).sqrt()
}

fn pms_plan(pr: &Problem) -> dockcal::plan::Plan {
    let req = PlanRequest {
        poses: 24,
        noise_arcsec: noise(pr),
        method: Method::Multiplicative,
        ..Default::default()
    };
    plan(
        &LibraryTerms::at_zero(pms()),
        &pr.rig.joint_range,
        &req,
        &pr.plan,
    )
    .unwrap()
}

/// The planned covariance of paper, mount and scale terms is the inverse of the
/// information from a finite-difference Jacobian of `measured_attitude` at the planned rows.
#[test]
fn extended_covariance_matches_finite_differences() {
    let pr = problem();
    let p = pms_plan(&pr);
    assert_eq!(p.terms.len(), 10);
    assert_eq!(p.units[9], "ppm");
    let fd = fd_library_information(pms(), &p.rows(), noise(&pr))
        .try_inverse()
        .unwrap();
    for a in 0..10 {
        for b in 0..10 {
            let scale = (fd[(a, a)] * fd[(b, b)]).sqrt();
            assert!(
                (p.covariance[(a, b)] - fd[(a, b)]).abs() < 1e-5 * scale,
                "{} / {}: {} vs {}",
                p.terms[a],
                p.terms[b],
                p.covariance[(a, b)],
                fd[(a, b)]
            );
        }
    }
}

/// No pair has |ρ| > 0.95 in the plan unless the joint range cannot separate
/// it: every such pair is reported, with |ρ| > 0.95 also when every candidate
/// is measured (computed here from finite differences), and a reason.
#[test]
fn pairs_above_0_95_are_only_those_the_range_cannot_separate() {
    let pr = problem();
    let p = pms_plan(&pr);
    let (cands, _) = candidates(&pr.rig.joint_range, pr.plan.candidate_spacing_deg);
    let all = fd_library_information(pms(), &cands, noise(&pr))
        .try_inverse()
        .unwrap();
    let mut reported: Vec<(String, String)> = Vec::new();
    for x in &p.inseparable {
        let (i, j) = (
            p.terms.iter().position(|t| *t == x.a).unwrap(),
            p.terms.iter().position(|t| *t == x.b).unwrap(),
        );
        assert!(
            rho(&all, i, j).abs() > 0.95,
            "{} / {} reported inseparable, but rho = {} over every candidate",
            x.a,
            x.b,
            rho(&all, i, j)
        );
        assert!(x.reason.contains(&x.a) && x.reason.contains(&x.b));
        reported.push((x.a.clone(), x.b.clone()));
    }
    for i in 0..10 {
        for j in i + 1..10 {
            let r = rho(&p.covariance, i, j);
            if r.abs() > 0.95 {
                assert!(
                    reported.contains(&(p.terms[i].clone(), p.terms[j].clone())),
                    "{} / {}: rho {r} in the plan, not reported as inseparable",
                    p.terms[i],
                    p.terms[j]
                );
            }
        }
    }
    // The two the chain's structure predicts: a mount tilt and the joint zero
    // error about the same axis, with only φ (and ψ) turns between them.
    for pair in [("bias_psi", "mount_y"), ("bias_theta", "mount_x")] {
        assert!(
            reported.contains(&(pair.0.to_string(), pair.1.to_string())),
            "{pair:?} not reported: {reported:?}"
        );
    }
    eprintln!("inseparable: {reported:?}");
}

/// A joint range with φ fixed at 0 cannot separate the φ joint's scale error
/// from anything (it acts as zero): the plan is refused and names it.
#[test]
fn a_flat_direction_is_refused_naming_the_terms() {
    let pr = problem();
    let mut range = pr.rig.joint_range;
    range.phi.lo = 0.0;
    range.phi.hi = 0.0;
    let req = PlanRequest {
        poses: 24,
        method: Method::Multiplicative,
        ..Default::default()
    };
    let e = plan(&LibraryTerms::at_zero(pms()), &range, &req, &pr.plan).unwrap_err();
    match &e {
        PlanError::Unidentifiable(s) => assert!(s.contains("scale_phi"), "{e}"),
        _ => panic!("{e}"),
    }
}

/// 500 simulated logs at the planned poses of paper, mount and scale terms,
/// each fitted by the calibrate stage over the same terms: the empirical sd of
/// every term lies within 10 % of the predicted.
#[test]
fn monte_carlo_extended_sd_matches_the_prediction() {
    let pr = problem();
    let noise = noise(&pr);
    let p = pms_plan(&pr);
    let poses: Vec<[f64; 3]> = p.rows().iter().map(|r| r.to_array()).collect();
    let settings = CalibrationSettings {
        instrument_noise: Some(noise.map(arcsec_to_rad)),
        terms: TermChoice::Set(pms()),
        ..Default::default()
    };
    let terms: Vec<Term> = pms().terms();
    let runs = 500;
    let mut est: Vec<Vec<f64>> = vec![Vec::new(); terms.len()];
    for seed in 0..runs as u64 {
        let spec = SimulationSpec {
            poses: PoseSet::Listed {
                poses: poses.clone(),
            },
            noise: noise.map(arcsec_to_rad),
            seed: 5000 + seed,
            ..Default::default()
        };
        let log = simulate(&spec, &pr.rig.envelope).unwrap();
        let rep = calibrate(&log.rows, &settings).unwrap();
        let v = rep.parameters.term_values();
        for (k, t) in terms.iter().enumerate() {
            est[k].push(t.to_unit(v.get(*t)));
        }
    }
    let predicted = p.sd();
    for k in 0..terms.len() {
        let mean = est[k].iter().sum::<f64>() / runs as f64;
        let sd =
            (est[k].iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (runs - 1) as f64).sqrt();
        eprintln!(
            "{}: empirical sd {sd:.4}, predicted {:.4}, ratio {:.3}",
            p.terms[k],
            predicted[k],
            sd / predicted[k]
        );
        assert!(
            (sd / predicted[k] - 1.0).abs() <= 0.10,
            "{}: empirical {sd} vs predicted {}",
            p.terms[k],
            predicted[k]
        );
    }
}
