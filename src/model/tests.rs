use super::*;
use approx::assert_relative_eq;
use proptest::prelude::*;

fn central_diff_params(m: ModelKind, p: &RigParams, j: &JointAngles) -> SMatrix<f64, 3, 5> {
    let h = 1e-6;
    let mut out = SMatrix::<f64, 3, 5>::zeros();
    for c in 0..5 {
        let mut a = p.to_array();
        a[c] += h;
        let up = m.attitude(&RigParams::from_array(a), j).to_array();
        a[c] -= 2.0 * h;
        let dn = m.attitude(&RigParams::from_array(a), j).to_array();
        for r in 0..3 {
            out[(r, c)] = (up[r] - dn[r]) / (2.0 * h);
        }
    }
    out
}

fn central_diff_joints(m: ModelKind, p: &RigParams, j: &JointAngles) -> Matrix3<f64> {
    let h = 1e-6;
    let mut out = Matrix3::zeros();
    for c in 0..3 {
        let mut a = j.to_array();
        a[c] += h;
        let up = m
            .attitude(p, &JointAngles::new(a[0], a[1], a[2]))
            .to_array();
        a[c] -= 2.0 * h;
        let dn = m
            .attitude(p, &JointAngles::new(a[0], a[1], a[2]))
            .to_array();
        for r in 0..3 {
            out[(r, c)] = (up[r] - dn[r]) / (2.0 * h);
        }
    }
    out
}

fn deg() -> impl Strategy<Value = f64> {
    -30.0f64..30.0
}
fn tilt() -> impl Strategy<Value = f64> {
    -3600.0f64..3600.0
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn jacobians_match_central_differences(
        psi in deg(), theta in deg(), phi in deg(),
        d1 in tilt(), d2 in tilt(), bp in tilt(), bt in tilt(), bf in tilt(),
    ) {
        let p = RigParams::from_arcsec(d1, d2, bp, bt, bf);
        let j = JointAngles::from_deg(psi, theta, phi);
        for m in [ModelKind::Exact, ModelKind::Closed] {
            let (_, jac) = m.attitude_jacobian(&p, &j);
            let fd = central_diff_params(m, &p, &j);
            let fdj = central_diff_joints(m, &p, &j);
            for r in 0..3 {
                for c in 0..5 {
                    prop_assert!((jac.params[(r, c)] - fd[(r, c)]).abs() < 1e-7,
                        "{m} params ({r},{c}): {} vs {}", jac.params[(r, c)], fd[(r, c)]);
                }
                for c in 0..3 {
                    prop_assert!((jac.joints[(r, c)] - fdj[(r, c)]).abs() < 1e-7);
                }
            }
        }
    }

    /// The prepared model's trimmed products give the full-product formulation's
    /// Jacobian (to rounding: they differ at most in the sign of an exact zero) and
    /// the unprepared attitude exactly.
    #[test]
    fn prepared_model_matches_the_full_products(
        psi in -170.0f64..170.0, theta in -80.0f64..80.0, phi in -170.0f64..170.0,
        d1 in tilt(), d2 in tilt(), bp in tilt(), bt in tilt(), bf in tilt(),
    ) {
        let p = RigParams::from_arcsec(d1, d2, bp, bt, bf);
        let j = JointAngles::from_deg(psi, theta, phi);
        let pm = ModelKind::Exact.prepare(&p);
        let (att, jac) = pm.attitude_jacobian(&j);
        let (att_full, jac_full) = exact_with_jacobian(&p, &j);
        prop_assert_eq!(att, att_full);
        prop_assert_eq!(pm.attitude(&j), exact_attitude(&p, &j));
        for r in 0..3 {
            for c in 0..5 {
                prop_assert!((jac.params[(r, c)] - jac_full[(r, c)]).abs() <= 1e-15 * jac_full[(r, c)].abs().max(1.0),
                    "({r},{c}): {} vs {}", jac.params[(r, c)], jac_full[(r, c)]);
            }
        }
    }

    #[test]
    fn chain_is_orthonormal(
        psi in deg(), theta in deg(), phi in deg(), d1 in tilt(), d2 in tilt(),
    ) {
        let p = RigParams::from_arcsec(d1, d2, 0.0, 0.0, 0.0);
        let e = exact_chain(&p, &JointAngles::from_deg(psi, theta, phi));
        let err = (e.transpose() * e - Matrix3::identity()).abs().max();
        prop_assert!(err < 1e-14);
        prop_assert!((e.determinant() - 1.0).abs() < 1e-14);
    }

    #[test]
    fn read_off_inverts_composition(
        yaw in -3.1f64..3.1, roll in -1.55f64..1.55, pitch in -3.1f64..3.1,
    ) {
        let a = Attitude::new(yaw, roll, pitch);
        let b = read_off(&a.rotation());
        prop_assert!((a.yaw - b.yaw).abs() < 1e-12);
        prop_assert!((a.roll - b.roll).abs() < 1e-12);
        prop_assert!((a.pitch - b.pitch).abs() < 1e-12);
    }

    #[test]
    fn eq19_holds_on_the_ideal_rig(psi in -60.0f64..60.0, theta in -60.0f64..60.0, phi in -60.0f64..60.0) {
        let j = JointAngles::from_deg(psi, theta, phi);
        let (ps, th, ph) = (j.psi, j.theta, j.phi);
        let bbar = (-th.tan() * ps.sin()).atan();
        let want = [(ps.tan() / th.cos()).atan(), (th.sin() * ps.cos()).asin(), ph + bbar];
        for m in [ModelKind::Exact, ModelKind::Closed] {
            let got = m.attitude(&RigParams::ideal(), &j).to_array();
            for k in 0..3 {
                prop_assert!((got[k] - want[k]).abs() < 1e-13, "{m} axis {k}");
            }
        }
    }
}

#[test]
fn yaw_axis_is_unit_and_tilted_as_documented() {
    let p = RigParams::from_arcsec(10.0, 20.0, 0.0, 0.0, 0.0);
    let n = p.yaw_axis();
    assert_relative_eq!(n.norm(), 1.0, epsilon = 1e-15);
    assert!(n.x < 0.0 && n.z < 0.0);
    assert_relative_eq!(n.x, -p.delta2.sin());
    assert_relative_eq!(n.z, -p.delta1.sin());
}

#[test]
fn tilt_has_no_effect_at_zero_yaw() {
    let j = JointAngles::from_deg(0.0, 7.0, 3.0);
    let a0 = ModelKind::Exact.attitude(&RigParams::ideal(), &j);
    let a1 = ModelKind::Exact.attitude(&RigParams::from_arcsec(60.0, -45.0, 0.0, 0.0, 0.0), &j);
    for (x, y) in a0.to_array().iter().zip(a1.to_array()) {
        assert_relative_eq!(*x, y, epsilon = 1e-15);
    }
}

#[test]
fn wrap_pi_agrees_with_the_angle_of_its_sine_and_cosine() {
    use std::f64::consts::{PI, TAU};
    // The remainder's formulation, bit for bit.
    let by_rem = |a: f64| {
        let r = a.rem_euclid(TAU);
        if r > PI {
            r - TAU
        } else {
            r
        }
    };
    let special = [
        0.0,
        -0.0,
        PI,
        -PI,
        TAU,
        -TAU,
        1e-300,
        -1e-300,
        3.0 * PI,
        -7.5,
    ];
    for k in -8000..=8000 {
        for a in [k as f64 * 2.5e-3 + 1e-7, k as f64 * 1.6e-3 * PI] {
            let w = wrap_pi(a);
            assert!(w > -PI && w <= PI, "{a}");
            // The same angle (atan2 may land on the other side of the cut at ±π).
            let d = (w - a.sin().atan2(a.cos())).abs();
            assert!(d < 1e-13 || (d - TAU).abs() < 1e-13, "{a}");
            assert_eq!(w.to_bits(), by_rem(a).to_bits(), "{a}");
        }
    }
    for a in special
        .iter()
        .flat_map(|&a| [a, f64::from_bits(a.to_bits() + 1)])
    {
        assert_eq!(wrap_pi(a).to_bits(), by_rem(a).to_bits(), "{a}");
    }
    assert_eq!(wrap_pi(-PI), PI);
    assert_eq!(wrap_pi(PI), PI);
}

#[test]
fn wrap_pi_wraps() {
    assert_relative_eq!(wrap_pi(3.0 * std::f64::consts::PI), std::f64::consts::PI);
    assert_relative_eq!(wrap_pi(-0.5), -0.5);
}
