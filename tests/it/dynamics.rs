//! The capture simulation against physics: energy conservation, two independent
//! formulations of the equations of motion, the paper's friction value, Hertz
//! round trips, rest, the energy balance with friction, the interpolation of
//! large pose sets.

use dockcal::dynamics::ode::{integrate, OdeSettings};
use dockcal::dynamics::rigid::{euler_rhs, quaternion_rotation, rotation_zyx, Inertias};
use dockcal::dynamics::{
    friction_torque, hertz_force, hertz_penetration, run_groups, Capture, CaptureSettings,
    FrictionModel, HertzContact, JawEnd, Physics,
};
use dockcal::io::Problem;
use dockcal::model::rotation_distance;

fn problem() -> Problem {
    Problem::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"))
        .unwrap()
}

fn tight() -> CaptureSettings {
    CaptureSettings {
        rtol: 1e-12,
        atol: 1e-16,
        ..Default::default()
    }
}

/// Without friction and damping, with the jaws holding still, kinetic plus contact
/// energy is conserved over a long run in which the mechanism rocks in the grooves.
#[test]
fn energy_is_conserved_without_friction_and_damping() {
    // The soft SI reading of k: a slow rocking that 60 s of integration can follow.
    let mut p = problem();
    p.rig.contact.stiffness = 1e5;
    let physics = Physics {
        friction: false,
        jaws_move: false,
        contact_damping: Some(0.0),
        ..Physics::default()
    };
    let c = Capture::with_physics(
        &p.rig,
        4f64.to_radians(),
        6f64.to_radians(),
        &tight(),
        physics,
    )
    .unwrap();
    let mut y0 = c.initial_state();
    y0[3] = 0.002;
    y0[4] = -0.003;
    y0[5] = 0.004;
    let e0 = c.energy(0.0, &y0);
    let r = c.run_from(y0, 60.0, false).unwrap();
    let mut worst: f64 = 0.0;
    for s in &r.history {
        let y = [s.q[0], s.q[1], s.q[2], s.qd[0], s.qd[1], s.qd[2]];
        worst = worst.max(((c.energy(s.t, &y) - e0) / e0).abs());
    }
    eprintln!(
        "energy drift {worst:e} over 60 s, {} steps, {} events",
        r.stats.accepted, r.stats.events
    );
    assert!(
        r.history.iter().any(|s| s.forces.iter().any(|f| *f > 0.0)),
        "the run must be in contact"
    );
    assert!(worst < 1e-8, "relative energy drift {worst}");
}

/// The Lagrange equations in Z-Y-X angles and Euler's equations with a quaternion
/// give the same rotation on a smooth free trajectory (J_z = 0, general inertia).
#[test]
fn lagrange_and_quaternion_formulations_agree() {
    let p = problem();
    let abc = [37.78, 3.75, 20.0];
    let physics = Physics {
        friction: false,
        contact: false,
        inertias: Some(Inertias { jz: 0.0, abc }),
        ..Physics::default()
    };
    let c = Capture::with_physics(&p.rig, 0.1, 0.05, &tight(), physics).unwrap();
    let q0 = [0.1, 0.05, -0.2];
    let qd0 = [0.05, -0.08, 0.12];
    let y0 = [q0[0], q0[1], q0[2], qd0[0], qd0[1], qd0[2]];
    let t_end = 5.0;
    let lag = c.run_from(y0, t_end, false).unwrap();
    let last = lag.history.last().unwrap();
    assert!((last.t - t_end).abs() < 1e-12);
    // Quaternion and body rates.
    let r0 = rotation_zyx(&q0);
    let uq = nalgebra::UnitQuaternion::from_matrix(&r0);
    let w0 = dockcal::dynamics::rigid::body_rates(&q0, &qd0);
    let o = OdeSettings {
        rtol: 1e-13,
        atol: 1e-16,
        ..Default::default()
    };
    let (_, yq, _, _) = integrate(
        |_, y: &[f64; 7]| euler_rhs(&abc, y),
        [uq.w, uq.i, uq.j, uq.k, w0.x, w0.y, w0.z],
        0.0,
        t_end,
        &o,
        |_, _| vec![],
        |_, _, _| true,
    )
    .unwrap();
    let d = rotation_distance(&rotation_zyx(&last.q), &quaternion_rotation(&yq));
    eprintln!("formulations differ by {d:e} rad after {t_end} s");
    assert!(d < 1e-9, "{d}");
    // And the motion was not trivial.
    assert!(rotation_distance(&r0, &rotation_zyx(&last.q)) > 0.1);
}

#[test]
fn paper_friction_torque_is_1_2636_cos_theta() {
    let p = problem();
    for deg in [0.0f64, 2.0, 5.0, 10.0] {
        let th = deg.to_radians();
        let m = friction_torque(&p.rig.friction, th);
        assert!((m / th.cos() - 1.2636).abs() < 5e-5, "{m}");
    }
}

#[test]
fn hertz_force_and_penetration_round_trip() {
    for &(f, e, r) in &[(1.0, 1e9, 0.01), (250.0, 1.05e11, 0.005), (1e4, 7e10, 0.2)] {
        let d = hertz_penetration(f, e, r);
        assert!((hertz_force(d, e, r) - f).abs() < 1e-9 * f);
        // Erratum 9: δ = (9F²/(16E*²R))^(1/3), not the printed 16ER².
        assert!((d - (9.0 * f * f / (16.0 * e * e * r)).cbrt()).abs() < 1e-18);
    }
}

#[test]
fn a_rig_at_rest_without_contact_stays_at_rest() {
    let p = problem();
    let physics = Physics {
        contact: false,
        ..Physics::default()
    };
    let c = Capture::with_physics(&p.rig, 0.1, 0.1, &CaptureSettings::default(), physics).unwrap();
    let y0 = [0.1, 0.1, 0.02, 0.0, 0.0, 0.0];
    let r = c.run_from(y0, 30.0, false).unwrap();
    for s in &r.history {
        assert_eq!(s.q, [0.1, 0.1, 0.02]);
        assert_eq!(s.qd, [0.0; 3]);
    }
}

/// The friction regularisation is small enough not to matter: a third of it moves no
/// group's kinematic error by more than the friction dead band M_ξ/K within which the
/// mechanism may stop anywhere.
#[test]
fn friction_regularisation_barely_matters() {
    let p = problem();
    let a = run_groups(&p.rig, &p.capture, &|| {}).unwrap();
    let s = CaptureSettings {
        friction_regularization_rad_per_s: p.capture.friction_regularization_rad_per_s / 3.0,
        ..p.capture.clone()
    };
    let b = run_groups(&p.rig, &s, &|| {}).unwrap();
    for (x, y) in a.iter().zip(&b) {
        for j in 0..2 {
            let band = x.diagnostics.dead_band[j].unwrap();
            assert!(
                (x.error[j] - y.error[j]).abs() < band,
                "{:?} vs {:?}, band {band}",
                x.error,
                y.error
            );
        }
    }
}

/// With friction, the energy lost is the friction's work. The jaws hold still and the
/// contact is undamped, so friction is the only loss: E(t) + W(t) = E(0), where
/// W(t) = ∫ M_ξ(θ)·Σ_j tanh(q̇_j/ω_ε)·q̇_j dt is integrated here beside the state, with
/// the friction law written out in the test.
#[test]
fn energy_lost_equals_the_friction_work() {
    let p = problem();
    let eps = 1e-3;
    let s = CaptureSettings {
        friction_regularization_rad_per_s: eps,
        ..tight()
    };
    let physics = Physics {
        jaws_move: false,
        contact_damping: Some(0.0),
        ..Physics::default()
    };
    let c =
        Capture::with_physics(&p.rig, 4f64.to_radians(), 6f64.to_radians(), &s, physics).unwrap();
    let mut y0 = c.initial_state();
    (y0[3], y0[4], y0[5]) = (0.02, -0.03, 0.04);
    let e0 = c.energy(0.0, &y0);
    let kinetic0 = c
        .inertias()
        .kinetic_energy(&[y0[0], y0[1], y0[2]], &[y0[3], y0[4], y0[5]]);
    let power = |y: &[f64; 6]| {
        let m = friction_torque(&p.rig.friction, y[1]);
        (0..3)
            .map(|j| m * (y[3 + j] / eps).tanh() * y[3 + j])
            .sum::<f64>()
    };
    let o = OdeSettings {
        rtol: 1e-12,
        atol: 1e-15,
        h_max: 0.01,
        ..Default::default()
    };
    let mut worst: f64 = 0.0;
    let mut lost: f64 = 0.0;
    let (_, _, _, stats) = integrate(
        |t, z: &[f64; 7]| {
            let y: [f64; 6] = std::array::from_fn(|i| z[i]);
            let d = c.rhs(t, &y);
            [d[0], d[1], d[2], d[3], d[4], d[5], power(&y)]
        },
        [y0[0], y0[1], y0[2], y0[3], y0[4], y0[5], 0.0],
        0.0,
        3.0,
        &o,
        |_, _| vec![],
        |t, z, _| {
            let y: [f64; 6] = std::array::from_fn(|i| z[i]);
            worst = worst.max((c.energy(t, &y) + z[6] - e0).abs() / e0);
            lost = z[6];
            true
        },
    )
    .unwrap();
    eprintln!(
        "E0 = {e0:e} J (kinetic {kinetic0:e} J), friction work {lost:e} J, balance off by {worst:e} of E0 ({} steps)",
        stats.accepted
    );
    // The test has teeth only if friction took a good part of the motion's energy.
    assert!(
        lost > 0.2 * kinetic0,
        "friction work {lost} J of {kinetic0} J kinetic"
    );
    assert!(worst < 1e-7, "energy balance off by {worst}");
}

/// Every group of the paper's problem completes: the jaws stop at their force limit,
/// every flank is engaged, the mechanism is at rest, within the settle time.
#[test]
fn every_group_completes_at_the_force_limit() {
    let p = problem();
    let a = run_groups(&p.rig, &p.capture, &|| {}).unwrap();
    assert_eq!(a.len(), p.rig.groups.len());
    for g in &a {
        let d = &g.diagnostics;
        assert!(d.complete(), "{:?}: {:?}", g.setpoint, d.why_incomplete());
        assert_eq!(d.jaw_end, JawEnd::ForceLimit);
        // The drive stops within its 10 % band below the limit.
        assert!(
            (d.jaw_force - p.capture.jaw_force_limit_n).abs() < 0.1 * p.capture.jaw_force_limit_n,
            "{}",
            d.jaw_force
        );
        for j in 0..2 {
            assert!(g.error[j].abs() < 0.5f64.to_radians(), "{:?}", g.error);
        }
    }
}

/// ψ is a cyclic coordinate: neither the mass matrix, nor the friction, nor the
/// setpoint-free groove geometry depends on it, so at a fixed θ₁ every ψ₁ leaves the
/// same Δψ and Δθ, within the integrator's tolerance.
#[test]
fn psi_is_cyclic_so_the_errors_do_not_depend_on_psi1() {
    let p = problem();
    for theta in [0.0f64, 6.0, 10.0] {
        let at = |psi: f64| {
            Capture::new(&p.rig, psi.to_radians(), theta.to_radians(), &p.capture)
                .unwrap()
                .run()
                .unwrap()
                .error
        };
        let e0 = at(0.0);
        for psi in [2.0, 4.0, 6.0, 10.0, 37.0] {
            let e = at(psi);
            // The step control weighs rtol·|ψ| (rtol 1e-8, ψ < 0.7 rad): the
            // integrator's tolerance is a few 1e-7 deg. The setpoint-dependent
            // geometry of the earlier reading moved Δψ by 0.2 deg over 2–10 deg.
            for j in 0..3 {
                let d = (e[j] - e0[j]).abs().to_degrees();
                assert!(d < 1e-6, "theta {theta} psi {psi} joint {j}: {d:e} deg");
            }
        }
    }
}

/// The dead band M_ξ/K: K = 6·n·k·L²·δ₀ⁿ⁻¹ written out here from the flank law, against
/// a finite difference of the contact torque about the centre at the end state,
/// and the soft SI reading of k leaves each residual at the band's edge.
#[test]
fn the_residual_of_the_soft_reading_sits_at_the_friction_dead_band() {
    let mut p = problem();
    p.rig.contact.stiffness = 1e5;
    let g = Capture::new(&p.rig, 4f64.to_radians(), 6f64.to_radians(), &p.capture)
        .unwrap()
        .run()
        .unwrap();
    let d = g.diagnostics;
    assert!(d.complete(), "{:?}", d.why_incomplete());
    // Finite difference of the static torque -3L(F+ - F-) about the centre.
    let c = Capture::new(&p.rig, 0.0, 0.0, &p.capture).unwrap();
    let l = c.levers()[0];
    let (k, n) = (p.rig.contact.stiffness, p.rig.contact.exponent);
    let d0 = (d.jaw_force / (4.0 * k * 60f64.to_radians().sin())).powf(1.0 / n);
    let torque = |x: f64| -3.0 * l * (k * (d0 + l * x).powf(n) - k * (d0 - l * x).powf(n));
    let h = 1e-7;
    let kfd = -(torque(h) - torque(-h)) / (2.0 * h);
    assert!(
        (d.groove_stiffness[0] / kfd - 1.0).abs() < 0.02,
        "{} vs {kfd}",
        d.groove_stiffness[0]
    );
    let ratio = d.residual_over_dead_band(&g.error);
    eprintln!(
        "residual / dead band: {ratio:?}, band {:?} rad",
        d.dead_band
    );
    // Δθ sits at the band's edge; Δψ within the band.
    assert!(d.at_dead_band(&g.error)[1], "{ratio:?}");
    assert!(ratio[0].unwrap() < 1.1, "{ratio:?}");
}

/// A capture that ends with a flank carrying no force is incomplete, says why, and
/// [`joint_errors`](dockcal::dynamics::joint_errors) refuses it.
#[test]
fn an_incomplete_capture_is_flagged_and_refused() {
    let p = problem();
    let s = CaptureSettings {
        initial_misalignment_deg: [2.0, 2.0, 0.0],
        max_closing_travel_m: 1e-4,
        ..p.capture.clone()
    };
    let g = Capture::new(&p.rig, 10f64.to_radians(), 0.0, &s)
        .unwrap()
        .run()
        .unwrap();
    let why = g.diagnostics.why_incomplete().expect("incomplete");
    assert!(
        why.contains("maximum travel") && why.contains("carry no force"),
        "{why}"
    );
    assert_eq!(g.diagnostics.jaw_end, JawEnd::MaxTravel);
    let e = dockcal::dynamics::joint_errors(
        &p.rig,
        &s,
        &[dockcal::JointAngles::from_deg(10.0, 0.0, 0.0)],
    )
    .unwrap_err();
    assert!(
        matches!(e, dockcal::dynamics::CaptureError::Incomplete { .. }),
        "{e}"
    );
}

/// The Hertz constant of Eqs. 7–9 against a hand computation: steel on steel,
/// E = 210 GPa, μ = 0.3: E* = 210e9 / (2·0.91) = 115.38 GPa; a 5 mm ball on a 20 mm
/// concave-free convex flank, R = 1/(1/5 + 1/20) mm = 4 mm; k = 4/3·E*·√R
/// = 4/3 · 115.38e9 · 0.063246 = 9.7297e9 N/m^1.5.
#[test]
fn hertz_constant_matches_a_hand_computation() {
    let h = HertzContact {
        youngs_modulus_1_pa: 2.1e11,
        poisson_ratio_1: 0.3,
        radius_1_m: 0.005,
        youngs_modulus_2_pa: 2.1e11,
        poisson_ratio_2: 0.3,
        radius_2_m: Some(0.02),
    };
    assert!(
        (h.e_star() / 115.3846e9 - 1.0).abs() < 1e-6,
        "{}",
        h.e_star()
    );
    assert!((h.radius() - 0.004).abs() < 1e-15);
    assert!(
        (h.stiffness() / 9.7297e9 - 1.0).abs() < 1e-4,
        "{}",
        h.stiffness()
    );
    // And it is the k of hertz_force: F = k δ^1.5.
    let d = 1e-6;
    assert!((hertz_force(d, h.e_star(), h.radius()) - h.stiffness() * d.powf(1.5)).abs() < 1e-9);
}

/// Without stiction the mechanism creeps to the centre: the residual is far inside
/// the dead band that holds it with stiction.
#[test]
fn without_stiction_the_mechanism_centres() {
    let p = problem();
    let s = CaptureSettings {
        friction_model: FrictionModel::NoStiction,
        ..p.capture.clone()
    };
    let g = Capture::new(&p.rig, 4f64.to_radians(), 6f64.to_radians(), &s)
        .unwrap()
        .run()
        .unwrap();
    let d = g.diagnostics;
    assert!(d.complete(), "{:?}", d.why_incomplete());
    for j in 0..2 {
        let band = d.dead_band[j].unwrap();
        assert!(
            g.error[j].abs() < 0.01 * band,
            "{j}: {} vs band {band}",
            g.error[j]
        );
    }
}

/// Every setting that could make the integration unbounded is refused up front,
/// naming the key and its allowed range.
#[test]
fn unbounded_settings_are_refused_up_front() {
    let d = CaptureSettings::default();
    for (s, key) in [
        (
            CaptureSettings {
                atol: 1e-300,
                ..d.clone()
            },
            "atol",
        ),
        (
            CaptureSettings {
                rtol: 0.0,
                ..d.clone()
            },
            "rtol",
        ),
        (
            CaptureSettings {
                max_closing_travel_m: 1e308,
                ..d.clone()
            },
            "max_closing_travel_m",
        ),
        (
            CaptureSettings {
                settle_time_s: 1e9,
                ..d.clone()
            },
            "settle_time_s",
        ),
        (
            CaptureSettings {
                friction_regularization_rad_per_s: 1e-300,
                ..d.clone()
            },
            "friction_regularization_rad_per_s",
        ),
        (
            CaptureSettings {
                sample_interval_s: 1e-12,
                ..d.clone()
            },
            "sample_interval_s",
        ),
        (
            CaptureSettings {
                jaw_force_limit_n: f64::NAN,
                ..d.clone()
            },
            "jaw_force_limit_n",
        ),
        (
            CaptureSettings {
                interpolation_grid_points: 1_000_000,
                ..d.clone()
            },
            "interpolation_grid_points",
        ),
    ] {
        let e = dockcal::settings::Validate::validate(&s).unwrap_err();
        assert_eq!((e.section, e.key.as_str()), ("capture", key));
        let e = e.to_string();
        assert!(
            e.starts_with(&format!("capture.{key} = ")) && e.contains(" must be within ["),
            "{e}"
        );
    }
}

/// Large pose sets interpolate captures simulated on a grid (here 5 x 5 over the
/// envelope, to keep the test short): at a grid node the interpolation is the
/// capture itself; between nodes it is not the direct capture (so the grid is used)
/// but agrees with it within the interpolation's error.
#[test]
fn many_poses_interpolate_grid_captures() {
    let p = problem();
    let s = CaptureSettings {
        interpolation_grid_points: 5,
        ..p.capture.clone()
    };
    let node = dockcal::JointAngles::from_deg(5.0, 5.0, 0.0);
    let between = [
        dockcal::JointAngles::from_deg(3.3, 6.1, 0.0),
        dockcal::JointAngles::from_deg(8.6, 1.4, 0.0),
    ];
    let mut poses = vec![node; dockcal::dynamics::DIRECT_CAPTURE_LIMIT + 1];
    poses[1..3].copy_from_slice(&between);
    let many = dockcal::dynamics::joint_errors(&p.rig, &s, &poses).unwrap();
    let direct = dockcal::dynamics::joint_errors(&p.rig, &s, &poses[..3]).unwrap();
    for j in 0..3 {
        assert!(
            (many[0][j] - direct[0][j]).abs() < 1e-9,
            "{:?} vs {:?}",
            many[0],
            direct[0]
        );
        assert_eq!(many[0][j], many[1000][j]);
    }
    for k in 1..3 {
        assert_ne!(many[k], direct[k], "interpolated, not simulated");
        for j in 0..2 {
            let d = (many[k][j] - direct[k][j]).abs().to_degrees();
            eprintln!("pose {k} joint {j}: interpolated - direct = {d:.2e} deg");
            assert!(d < 0.01, "{:?} vs {:?}", many[k], direct[k]);
        }
    }
}
