//! The joint chain (`src/chain/`): the paper's rig as an instance of it (against
//! `src/model/`'s exact chain, the term library `src/terms.rs` and the reference
//! vectors), the signs of the TPOINT aliases against celestial-pointing's own
//! first-order columns on a German equatorial mount, and the aliases the chain finds.

use dockcal::chain::tpoint::TpointTerm;
use dockcal::chain::{aliases, Chain, ChainValues, Measured, TermKind};
use dockcal::model::{exact_chain, read_off, wrap_pi, JointAngles, ModelKind, RigParams};
use dockcal::terms::{measured_attitude, Term, TermValues};
use rand::{Rng, SeedableRng};

/// The paper chain's term named for each of the 12-term library's terms.
fn chain_name(t: Term) -> &'static str {
    match t {
        Term::Delta1 => "psi_tilt1",
        Term::Delta2 => "psi_tilt2",
        Term::BiasPsi => "psi_bias",
        Term::BiasTheta => "theta_bias",
        Term::BiasPhi => "phi_bias",
        Term::MountX => "base_x",
        Term::MountY => "base_y",
        Term::TargetY => "tool_y",
        Term::TargetZ => "tool_z",
        Term::ScalePsi => "psi_scale",
        Term::ScaleTheta => "theta_scale",
        Term::ScalePhi => "phi_scale",
    }
}

fn chain_values(c: &Chain, v: &TermValues) -> ChainValues {
    let mut out = ChainValues::zero(c);
    for t in Term::ALL {
        out.0[c.term_index(chain_name(*t)).unwrap()] = v.get(*t);
    }
    out
}

/// The chain's joints are base → tool: φ, ψ, θ.
fn chain_joints(j: &JointAngles) -> [f64; 3] {
    [j.phi, j.psi, j.theta]
}

fn max_diff_deg(a: &dockcal::Attitude, b: &dockcal::Attitude) -> f64 {
    a.minus(b)
        .iter()
        .map(|d| d.to_degrees().abs())
        .fold(0.0, f64::max)
}

#[test]
fn paper_chain_equals_the_exact_model_and_the_term_library() {
    let c = Chain::paper();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(22);
    let (mut worst_model, mut worst_terms) = (0.0f64, 0.0f64);
    for _ in 0..2000 {
        let mut v = TermValues::default();
        for t in Term::ALL {
            let size = if t.unit() == dockcal::terms::TermUnit::Ppm {
                1e-3
            } else {
                2e-3
            };
            v.set(*t, rng.random_range(-size..size));
        }
        let j = JointAngles::new(
            rng.random_range(-1.2..1.2),
            rng.random_range(-1.2..1.2),
            rng.random_range(-3.0..3.0),
        );
        let p = c.prepare(&chain_values(&c, &v)).unwrap();
        let got = p.attitude(&chain_joints(&j)).unwrap();
        worst_terms = worst_terms.max(max_diff_deg(&got, &measured_attitude(&v, &j)));
        // The paper's five alone: src/model's exact chain.
        let rp = v.rig_params();
        let five = c
            .prepare(&chain_values(&c, &TermValues::from_rig(&rp)))
            .unwrap();
        let got = five.attitude(&chain_joints(&j)).unwrap();
        let want = read_off(&exact_chain(&rp, &j));
        worst_model = worst_model.max(max_diff_deg(&got, &want));
    }
    eprintln!(
        "paper chain: worst vs model::exact_chain {worst_model:e}°, vs terms {worst_terms:e}°"
    );
    assert!(worst_model <= 1e-12, "{worst_model:e}°");
    assert!(worst_terms <= 1e-12, "{worst_terms:e}°");
}

#[test]
fn paper_chain_reproduces_the_reference_vectors() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/attitude_vectors.csv"
    );
    let mut rdr = csv::Reader::from_path(path).unwrap();
    let headers = rdr.headers().unwrap().clone();
    let col = |name: &str| headers.iter().position(|h| h == name).unwrap();
    let c = Chain::paper();
    let (mut n, mut worst_model, mut worst_file) = (0, 0.0f64, 0.0f64);
    for rec in rdr.records() {
        let rec = rec.unwrap();
        let f = |name: &str| rec[col(name)].parse::<f64>().unwrap();
        let mut p = RigParams::from_deg(
            0.0,
            0.0,
            f("bias_psi_deg"),
            f("bias_theta_deg"),
            f("bias_phi_deg"),
        );
        let tilt = RigParams::from_arcsec(f("delta1_arcsec"), f("delta2_arcsec"), 0.0, 0.0, 0.0);
        (p.delta1, p.delta2) = (tilt.delta1, tilt.delta2);
        let j = JointAngles::from_deg(f("psi_deg"), f("theta_deg"), f("phi_deg"));
        let got = c
            .prepare(&chain_values(&c, &TermValues::from_rig(&p)))
            .unwrap()
            .attitude(&chain_joints(&j))
            .unwrap();
        worst_model = worst_model.max(max_diff_deg(&got, &ModelKind::Exact.attitude(&p, &j)));
        let g = got.to_deg();
        for (k, axis) in ["yaw", "roll", "pitch"].iter().enumerate() {
            let want = f(&format!("exact_{axis}_deg"));
            worst_file = worst_file.max(wrap_pi((g[k] - want).to_radians()).to_degrees().abs());
        }
        n += 1;
    }
    assert_eq!(n, 124);
    eprintln!(
        "reference vectors: worst vs the exact model {worst_model:e}°, vs the file {worst_file:e}°"
    );
    assert!(worst_model <= 1e-12, "{worst_model:e}°");
    // The file holds 12 decimals of a degree.
    assert!(worst_file <= 1e-9, "{worst_file:e}°");
}

/// The encoder angles of a German equatorial mount pointing at (h, δ) on pier side
/// `p`: (h, δ) as they are on the east side; (h + 180°, ±180° − δ) through the pole
/// (celestial-pointing's reading of a Dec beyond ±90°).
fn mechanical(h: f64, dec: f64, p: f64) -> [f64; 2] {
    use std::f64::consts::PI;
    if p > 0.0 {
        [h, dec]
    } else {
        [wrap_pi(h + PI), dec.signum() * PI - dec]
    }
}

#[test]
fn tpoint_signs_match_celestial_pointing_columns_to_first_order() {
    let c = Chain::german_equatorial();
    let ideal = c.prepare(&ChainValues::zero(&c)).unwrap();
    let eps = 1e-6;
    let mut checked = 0;
    for t in TpointTerm::ALL {
        let (kind, sign) = t.chain_term();
        let mut v = ChainValues::zero(&c);
        v.0[c.index_of(kind).unwrap()] = sign * eps;
        let real = c.prepare(&v).unwrap();
        for h_deg in (-165..=165).step_by(15) {
            for dec_deg in (-60..=80).step_by(10) {
                for p in [1.0, -1.0] {
                    let (h, dec) = ((h_deg as f64).to_radians(), (dec_deg as f64).to_radians());
                    let q = mechanical(h, dec, p);
                    // What the encoders say, and where the mount really points.
                    let enc = ideal.pointing(&q).unwrap();
                    assert!(wrap_pi(enc[0] - h).abs() < 1e-12 && (enc[1] - dec).abs() < 1e-12);
                    let truth = real.pointing(&q).unwrap();
                    let got = [wrap_pi(enc[0] - truth[0]), enc[1] - truth[1]];
                    let col = t.column(truth[0], truth[1], p);
                    let size = col[0].hypot(col[1]).max(1.0);
                    for k in 0..2 {
                        let err = (got[k] - eps * col[k]).abs();
                        assert!(
                            err <= 1e-4 * eps * size,
                            "{t} at h {h_deg}°, δ {dec_deg}°, pier {p}: encoder − true {got:?}, crate {:?}",
                            col.map(|x| x * eps)
                        );
                    }
                    checked += 1;
                }
            }
        }
    }
    assert_eq!(checked, 6 * 23 * 15 * 2);
}

#[test]
fn a_wrong_sign_would_be_caught() {
    // The check above is not vacuous: with the opposite sign of MA it fails.
    let c = Chain::german_equatorial();
    let ideal = c.prepare(&ChainValues::zero(&c)).unwrap();
    let mut v = ChainValues::zero(&c);
    v.0[c.index_of(TermKind::Base(0)).unwrap()] = 1e-6;
    let real = c.prepare(&v).unwrap();
    let q = mechanical(0.5, 0.4, 1.0);
    let (enc, truth) = (ideal.pointing(&q).unwrap(), real.pointing(&q).unwrap());
    let col = TpointTerm::Ma.column(truth[0], truth[1], 1.0);
    assert!(((enc[1] - truth[1]) - 1e-6 * col[1]).abs() > 1e-7);
}

/// Whether the combination (term, value) lies in the span of the group's combinations.
fn in_span(g: &dockcal::chain::AliasGroup, combo: &[(&str, f64)]) -> bool {
    let mut x = nalgebra::DVector::zeros(g.terms.len());
    for (name, v) in combo {
        x[g.terms.iter().position(|t| t == name).unwrap()] = *v;
    }
    let basis = nalgebra::DMatrix::from_fn(g.terms.len(), g.combinations.len(), |r, k| {
        g.combinations[k][r]
    });
    let coef = basis.clone().svd(true, true).solve(&x, 1e-12).unwrap();
    (basis * coef - &x).norm() < 1e-6 * x.norm()
}

#[test]
fn aliases_of_the_mount_are_found_from_the_chain() {
    let c = Chain::german_equatorial();
    let r = aliases(&c, &ChainValues::zero(&c), Measured::Pointing, 16).unwrap();
    eprintln!("{r:#?}");
    assert_eq!(r.invisible, vec!["tool_x".to_string()]);
    // Exact identities, each in the span of its group's combinations: the base's turn
    // about the pole undoes an HA zero of the same size; a tool turn about the Dec axis
    // undoes a Dec zero; a polar-axis tilt toward the east is a base turn (MA) and a
    // Dec-axis tilt (NP), the rest being a roll about the boresight.
    for identity in [
        &[("ha_bias", 1.0), ("base_z", 1.0)][..],
        &[("dec_bias", 1.0), ("tool_y", 1.0)],
        &[("ha_tilt2", 1.0), ("dec_tilt1", -1.0), ("base_x", -1.0)],
    ] {
        let g = r.group_of(identity[0].0).expect("aliased");
        assert!(in_span(g, identity), "{identity:?} not in {g:?}");
        // Through the chain: the two-term ones exactly, the tilt one to second order (0.01²).
        let mut v = ChainValues::zero(&c);
        for (name, x) in identity {
            v.0[c.term_index(name).unwrap()] = 0.01 * x;
        }
        let (p0, p1) = (
            c.prepare(&ChainValues::zero(&c)).unwrap(),
            c.prepare(&v).unwrap(),
        );
        let q = [0.7, 0.3];
        let (a, b) = (p0.pointing(&q).unwrap(), p1.pointing(&q).unwrap());
        let tol = if identity.len() == 2 { 1e-15 } else { 3e-4 };
        assert!(
            (a[0] - b[0]).abs() < tol && (a[1] - b[1]).abs() < tol,
            "{identity:?}: {a:?} {b:?}"
        );
    }
    // Not vacuous: IH alone is not in the span.
    assert!(!in_span(
        r.group_of("ha_bias").unwrap(),
        &[("ha_bias", 1.0)]
    ));
    // The six TPOINT terms are identifiable together.
    let idx: Vec<usize> = TpointTerm::ALL
        .iter()
        .map(|t| c.index_of(t.chain_term().0).unwrap())
        .collect();
    let sub = Chain::german_equatorial();
    let p = sub.prepare(&ChainValues::zero(&sub)).unwrap();
    let mut rows = Vec::new();
    for h in (-150..=150).step_by(30) {
        for d in (-40..=80).step_by(20) {
            for pier in [1.0, -1.0] {
                let q = mechanical((h as f64).to_radians(), (d as f64).to_radians(), pier);
                let j = p.pointing_jacobian(&q).unwrap().1.select_columns(&idx);
                rows.extend(j.row_iter().map(|r| r.clone_owned()));
            }
        }
    }
    let m = nalgebra::DMatrix::from_rows(&rows);
    let sv = m.svd(false, false).singular_values;
    assert!(sv.min() > 1e-3 * sv.max(), "{sv}");
}

#[test]
fn aliases_of_the_paper_rig_are_the_ones_the_term_library_leaves_out() {
    let c = Chain::paper();
    let r = aliases(&c, &ChainValues::zero(&c), Measured::Attitude, 7).unwrap();
    eprintln!("{r:#?}");
    // The library has no base z turn (it is Δφ) and no tool x turn (it is Δθ).
    for (a, b) in [("phi_bias", "base_z"), ("theta_bias", "tool_x")] {
        let g = r
            .group_of(a)
            .unwrap_or_else(|| panic!("{a} not aliased: {r:?}"));
        assert!(g.terms.contains(&b.to_string()), "{g:?}");
    }
    // Every term of the 12-term library is identifiable once those two are left out.
    let keep: Vec<usize> = Term::ALL
        .iter()
        .map(|t| c.term_index(chain_name(*t)).unwrap())
        .collect();
    let mut sub = ChainValues::zero(&c);
    sub.0[0] = 0.0;
    let p = c.prepare(&sub).unwrap();
    let mut rows = Vec::new();
    for a in [-0.9, -0.3, 0.2, 0.8] {
        for b in [-0.8, -0.1, 0.4, 0.9] {
            for f in [-2.0, 0.5, 2.5] {
                let jac = p
                    .attitude_jacobian(&[f, a, b])
                    .unwrap()
                    .1
                    .select_columns(&keep);
                rows.extend(jac.row_iter().map(|r| r.clone_owned()));
            }
        }
    }
    let sv = nalgebra::DMatrix::from_rows(&rows)
        .svd(false, false)
        .singular_values;
    assert!(sv.min() > 1e-4 * sv.max(), "{sv}");
}
