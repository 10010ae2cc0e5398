//! The chain's Jacobians against central finite differences, on the paper's chain and
//! a German equatorial mount, at random term values and joint angles.

use super::*;
use rand::{Rng, SeedableRng};

fn random_values(c: &Chain, rng: &mut impl Rng, size: f64) -> ChainValues {
    ChainValues(
        c.terms()
            .iter()
            .map(|_| rng.random_range(-size..size))
            .collect(),
    )
}

fn random_joints(c: &Chain, rng: &mut impl Rng) -> Vec<f64> {
    c.joints()
        .iter()
        .map(|j| {
            let [lo, hi] = j.range();
            // Stay clear of the ends, where the paper's read-off is singular.
            let m = 0.1 * (hi - lo);
            rng.random_range(lo + m..hi - m)
        })
        .collect()
}

/// Central differences of `f` over the term values, step `h`.
fn fd_terms(c: &Chain, v: &ChainValues, f: impl Fn(&PreparedChain) -> Vec<f64>) -> DMatrixF {
    let h = 1e-6;
    let n = c.terms().len();
    let rows = f(&c.prepare(v).unwrap()).len();
    let mut out = nalgebra::DMatrix::zeros(rows, n);
    for k in 0..n {
        let (mut up, mut dn) = (v.clone(), v.clone());
        up.0[k] += h;
        dn.0[k] -= h;
        let (a, b) = (f(&c.prepare(&up).unwrap()), f(&c.prepare(&dn).unwrap()));
        for r in 0..rows {
            out[(r, k)] = crate::model::wrap_pi(a[r] - b[r]) / (2.0 * h);
        }
    }
    out
}

type DMatrixF = nalgebra::DMatrix<f64>;

/// Central differences of `f` over the joint angles (angle differences wrapped).
fn fd_joints(q: &[f64], f: impl Fn(&[f64]) -> Vec<f64>) -> DMatrixF {
    let h = 1e-6;
    let rows = f(q).len();
    let mut out = nalgebra::DMatrix::zeros(rows, q.len());
    for i in 0..q.len() {
        let (mut up, mut dn) = (q.to_vec(), q.to_vec());
        up[i] += h;
        dn[i] -= h;
        let (a, b) = (f(&up), f(&dn));
        for r in 0..rows {
            out[(r, i)] = crate::model::wrap_pi(a[r] - b[r]) / (2.0 * h);
        }
    }
    out
}

fn check(analytic: &DMatrixF, numeric: &DMatrixF, what: &str) {
    let err = (analytic - numeric).abs().max();
    let scale = numeric.abs().max().max(1.0);
    assert!(
        err < 1e-7 * scale,
        "{what}: max |analytic − fd| = {err:e}\n{analytic}\n{numeric}"
    );
}

#[test]
fn attitude_jacobian_matches_central_differences() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let c = Chain::paper();
    for _ in 0..40 {
        let v = random_values(&c, &mut rng, 0.01);
        let q = random_joints(&c, &mut rng);
        let (_, jac) = c.prepare(&v).unwrap().attitude_jacobian(&q).unwrap();
        let fd = fd_terms(&c, &v, |p| p.attitude(&q).unwrap().to_array().to_vec());
        check(&jac, &fd, "attitude");
    }
}

#[test]
fn pointing_jacobians_match_central_differences() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let c = Chain::german_equatorial();
    let mut tested = 0;
    while tested < 60 {
        let v = random_values(&c, &mut rng, 0.05);
        let q = random_joints(&c, &mut rng);
        let p = c.prepare(&v).unwrap();
        let [_, lat] = p.pointing(&q).unwrap();
        if lat.abs() > 80f64.to_radians() {
            continue; // near the pole the hour angle is ill-conditioned for differences
        }
        tested += 1;
        let (_, jac) = p.pointing_jacobian(&q).unwrap();
        check(
            &jac,
            &fd_terms(&c, &v, |p| p.pointing(&q).unwrap().to_vec()),
            "pointing",
        );
        // Over the joint angles.
        let (_, jq) = p.pointing_joint_jacobian(&q).unwrap();
        check(
            &jq,
            &fd_joints(&q, |q| p.pointing(q).unwrap().to_vec()),
            "pointing joints",
        );
    }
}

#[test]
fn attitude_joint_jacobian_matches_central_differences() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let c = Chain::paper();
    for _ in 0..20 {
        let v = random_values(&c, &mut rng, 0.01);
        let q = random_joints(&c, &mut rng);
        let p = c.prepare(&v).unwrap();
        let (_, jq) = p.attitude_joint_jacobian(&q).unwrap();
        check(
            &jq,
            &fd_joints(&q, |q| p.attitude(q).unwrap().to_array().to_vec()),
            "attitude joints",
        );
    }
}

#[test]
fn rotation_is_orthonormal_and_pointing_round_trips() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
    let c = Chain::german_equatorial();
    for _ in 0..50 {
        let v = random_values(&c, &mut rng, 0.1);
        let q = random_joints(&c, &mut rng);
        let p = c.prepare(&v).unwrap();
        let r = p.rotation(&q).unwrap();
        assert!(
            (r.transpose() * r - nalgebra::Matrix3::identity())
                .abs()
                .max()
                < 1e-14
        );
        assert!((r.determinant() - 1.0).abs() < 1e-14);
        let d = r * c.boresight();
        let back = Pointing::HaDec.direction(Pointing::HaDec.angles(&d));
        assert!((back - d).norm() < 1e-14);
    }
}

#[test]
fn bad_chains_are_refused_with_their_reason() {
    let r = [-1.0, 1.0];
    let mk = |joints, bore: [f64; 3]| Chain::new(joints, [0.0; 3], [0.0; 3], bore, None);
    let e = mk(vec![Joint::new("a", [0.0, 0.0, 2.0], r)], [1.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(e, ChainError::NotUnit { .. }), "{e}");
    let e = mk(
        vec![Joint::new("a", [0.0, 0.0, 1.0], [1.0, 0.5])],
        [1.0, 0.0, 0.0],
    )
    .unwrap_err();
    assert!(matches!(e, ChainError::Range { .. }), "{e}");
    let e = mk(
        vec![
            Joint::new("a", [0.0, 0.0, 1.0], r),
            Joint::new("a", [1.0, 0.0, 0.0], r),
        ],
        [1.0, 0.0, 0.0],
    )
    .unwrap_err();
    assert_eq!(e, ChainError::DuplicateName("a".into()));
    let e = mk(vec![Joint::new("a", [0.0, 0.0, 1.0], r)], [1.0, 1.0, 0.0]).unwrap_err();
    assert!(e.to_string().contains("boresight"), "{e}");
    let e = mk(
        vec![Joint::new("a", [0.0, 0.0, 1.0], r).with_tilt_axes([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])],
        [1.0, 0.0, 0.0],
    )
    .unwrap_err();
    assert!(matches!(e, ChainError::TiltAxes { .. }), "{e}");
    assert_eq!(
        mk(vec![], [1.0, 0.0, 0.0]).unwrap_err(),
        ChainError::NoJoints
    );
    let c = Chain::paper();
    assert!(c.prepare(&ChainValues(vec![0.0; 3])).is_err());
    assert!(c
        .prepare(&ChainValues::zero(&c))
        .unwrap()
        .attitude(&[0.0, f64::NAN, 0.0])
        .is_err());
    assert_eq!(
        c.prepare(&ChainValues::zero(&c))
            .unwrap()
            .pointing(&[0.0; 3]),
        Err(ChainError::NoPointing)
    );
}
