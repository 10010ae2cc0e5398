//! Compensation: the convex table against the truth, the baseline, the linearisation,
//! table files and solver failures.

use dockcal::calibrate::{calibrate, CalibrationSettings};
use dockcal::compensate::{
    compensate, evaluate_table, newton_baseline, verify, CompensateError, CompensationSettings,
    CompensationTable, Objective, VerifySettings,
};
use dockcal::io::Problem;
use dockcal::model::{arcsec_to_rad, ModelKind, RigParams};
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};

fn problem() -> Problem {
    Problem::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"))
        .unwrap()
}

fn coarse() -> CompensationSettings {
    CompensationSettings {
        grid_spacing_deg: 1.0,
        ..Default::default()
    }
}

/// A rig of known truth is calibrated from a noisy log; the table made from the
/// estimate, applied to the truth, cuts the worst case by at least 10x.
#[test]
fn table_from_a_calibration_cuts_the_truths_worst_case_tenfold() {
    let pr = problem();
    let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let spec = SimulationSpec {
        poses: PoseSet::Grid { n: 11 },
        repeats: 4,
        truth,
        noise: [arcsec_to_rad(0.5); 3],
        ..Default::default()
    };
    let log = simulate(&spec, &pr.rig.envelope).unwrap();
    let cal = calibrate(&log.rows, &CalibrationSettings::default()).unwrap();
    for objective in [Objective::Axis, Objective::Angle] {
        let s = CompensationSettings {
            objective,
            ..coarse()
        };
        let r = compensate(&cal.params, ModelKind::Exact, &pr.rig, &s).unwrap();
        let v = verify(
            &r.table,
            &truth,
            None,
            &pr.rig.envelope,
            &pr.rig.joint_range,
            &VerifySettings::default(),
        );
        let (b, a) = (v.before.max_worst(), v.after.max_worst());
        eprintln!("{objective}: truth worst {b:.4}\" -> {a:.4}\"");
        assert!(a * 10.0 <= b, "{objective}: {b} -> {a}");
        assert!(r.converged);
    }
}

/// Where the joint range equals the envelope some edge error cannot be removed; the
/// convex table is then no worse than the clipped Newton baseline, in the worst case
/// and in the mean absolute error over the evaluation points.
#[test]
fn constrained_case_keeps_the_guarantees_against_the_baseline() {
    for objective in [Objective::Axis, Objective::Angle] {
        constrained_case(objective);
    }
}

fn constrained_case(objective: Objective) {
    let mut pr = problem();
    pr.rig.joint_range = pr.rig.envelope;
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let s = CompensationSettings {
        objective,
        ..coarse()
    };
    let r = compensate(&rig, ModelKind::Exact, &pr.rig, &s).unwrap();
    let nodes = s.node_grid(&pr.rig.envelope);
    let (base, clipped) = newton_baseline(
        &rig,
        ModelKind::Exact,
        &nodes,
        &pr.rig.joint_range,
        &pr.rig.envelope.phi,
    );
    assert!(clipped > 0, "the baseline must be clipped somewhere");
    let (bw, bm) = evaluate_table(&base, &rig, ModelKind::Exact, &pr.rig, &s);
    let (cw, cm) = evaluate_table(&r.table, &rig, ModelKind::Exact, &pr.rig, &s);
    eprintln!("before {:.4}\"; baseline worst {bw:.5}\" mean {bm:.5}\"; convex worst {cw:.5}\" mean {cm:.5}\"", r.worst_before_arcsec);
    assert!((cw - r.worst_after_arcsec).abs() < 1e-9);
    assert!(cw <= bw + 1e-3, "worst: convex {cw} vs baseline {bw}");
    assert!(cm <= bm, "mean: convex {cm} vs baseline {bm}");
    assert!(cw > 0.1, "some edge error must remain: {cw}");
    // The commands stay in the joint range everywhere.
    let v = verify(
        &r.table,
        &rig,
        None,
        &pr.rig.envelope,
        &pr.rig.joint_range,
        &VerifySettings::default(),
    );
    assert!(!v.binding.is_empty());
    for (p, t) in v.grid.nodes() {
        let c = r.table.command(&dockcal::JointAngles::new(p, t, 0.0));
        assert!(
            pr.rig.joint_range.psi.contains(c.psi + 1e-12)
                || pr.rig.joint_range.psi.contains(c.psi - 1e-12),
            "{c:?}"
        );
        assert!(
            c.theta >= pr.rig.joint_range.theta.lo - 1e-12
                && c.theta <= pr.rig.joint_range.theta.hi + 1e-12
        );
    }
}

/// The second stage lowers the interior without raising the worst case.
#[test]
fn second_stage_improves_the_interior() {
    let mut pr = problem();
    pr.rig.joint_range = pr.rig.envelope;
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let r = compensate(&rig, ModelKind::Exact, &pr.rig, &coarse()).unwrap();
    assert!(r.worst_after_arcsec <= r.worst_first_stage_arcsec + 1e-3);
    assert!(r.solves.iter().any(|s| s.stage == "interior"));
    assert!(
        r.mean_after_arcsec < 0.5 * r.worst_after_arcsec,
        "{} vs {}",
        r.mean_after_arcsec,
        r.worst_after_arcsec
    );
}

/// The worst case the last linearised program predicts agrees with the exact model.
#[test]
fn linearised_bound_agrees_with_exact_verification() {
    let mut pr = problem();
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    for (constrained, objective) in [
        (false, Objective::Axis),
        (false, Objective::Angle),
        (true, Objective::Axis),
        (true, Objective::Angle),
    ] {
        if constrained {
            pr.rig.joint_range = pr.rig.envelope;
        }
        let r = compensate(
            &rig,
            ModelKind::Exact,
            &pr.rig,
            &CompensationSettings {
                objective,
                ..coarse()
            },
        )
        .unwrap();
        let exact = r.worst_first_stage_arcsec;
        let lin = r.linearised_worst_arcsec;
        assert!(
            (exact - lin).abs() <= 1e-3 + 1e-3 * exact,
            "constrained {constrained}: linearised {lin} vs exact {exact}"
        );
    }
}

#[test]
fn tables_round_trip_through_csv_and_c() {
    let pr = problem();
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let r = compensate(&rig, ModelKind::Exact, &pr.rig, &coarse()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.csv");
    r.table
        .write_csv(
            &p,
            &["# test"],
            &[("pred_dyaw_arcsec", vec![0.0; r.table.grid.len()])],
        )
        .unwrap();
    let back = CompensationTable::read_csv(&p).unwrap();
    assert_eq!(back.grid.xs().len(), r.table.grid.xs().len());
    for (a, b) in back.offsets.iter().zip(&r.table.offsets) {
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 1e-18, "{a:?} vs {b:?}");
        }
    }
    // The C header, compiled, interpolates as the library does.
    let h = dir.path().join("table.h");
    std::fs::write(&h, r.table.to_c_header("test")).unwrap();
    let src = dir.path().join("main.c");
    std::fs::write(
        &src,
        "#include <stdio.h>\n#include \"table.h\"\nint main(void){double o[3];\n\
         double q[4][2]={{0.3,0.7},{5.55,2.25},{9.99,10.0},{-1.0,11.0}};\n\
         for(int i=0;i<4;i++){dockcal_offset_deg(q[i][0],q[i][1],o);printf(\"%.17e %.17e %.17e\\n\",o[0],o[1],o[2]);}return 0;}\n",
    )
    .unwrap();
    let exe = dir.path().join("a.out");
    let cc = std::process::Command::new("cc")
        .args(["-std=c99", "-O1", "-o"])
        .arg(&exe)
        .arg(&src)
        .output();
    let Ok(cc) = cc else {
        eprintln!("no C compiler: C header not compiled");
        return;
    };
    assert!(
        cc.status.success(),
        "{}",
        String::from_utf8_lossy(&cc.stderr)
    );
    let out = String::from_utf8(std::process::Command::new(&exe).output().unwrap().stdout).unwrap();
    for (line, (p, t)) in out
        .lines()
        .zip([(0.3, 0.7), (5.55, 2.25), (9.99, 10.0), (-1.0, 11.0)])
    {
        let want = r.table.offset_at(f64::to_radians(p), f64::to_radians(t));
        for (got, w) in line
            .split_whitespace()
            .map(|v| v.parse::<f64>().unwrap())
            .zip(want)
        {
            assert!(
                (got - w.to_degrees()).abs() < 1e-15,
                "({p}, {t}): C {got} vs Rust {}",
                w.to_degrees()
            );
        }
    }
}

#[test]
fn bad_table_files_are_rejected_with_clear_messages() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.csv");
    let h = "psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n";
    for (body, want) in [
        (
            format!("{h}0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n"),
            "not a full grid",
        ),
        (
            format!("{h}0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n1,1,0,0,0\n1,1,0,0,0\n0,0,0,0,0\n"),
            "not a full grid",
        ),
        (
            format!("{h}0,0,0,0,0\n0,1,0,NaN,0\n1,0,0,0,0\n1,1,0,0,0\n"),
            "t.csv:3: `dtheta_deg`",
        ),
        (
            "psi_deg,theta_deg,dpsi_deg,dtheta_deg\n0,0,0,0\n".to_string(),
            "`dphi_deg`: missing column",
        ),
        (
            format!("{h}0,0,0,0,0\n0,0,0,0,0\n1,0,0,0,0\n1,1,0,0,0\n"),
            "t.csv:3: `psi_deg`: node (0, 0) deg appears twice",
        ),
    ] {
        std::fs::write(&p, body).unwrap();
        let e = CompensationTable::read_csv(&p).unwrap_err().to_string();
        assert!(e.contains(want), "{want}: {e}");
    }
}

#[test]
fn clarabel_failure_surfaces_as_an_error() {
    let pr = problem();
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let s = CompensationSettings {
        clarabel_max_iter: 2,
        ..coarse()
    };
    match compensate(&rig, ModelKind::Exact, &pr.rig, &s) {
        Err(CompensateError::Solver { status, stage, .. }) => {
            assert!(status.contains("MaxIterations"), "{status}");
            assert!(stage.contains("first stage"));
        }
        other => panic!("expected a solver error, got {other:?}"),
    }
    let bad = CompensationSettings {
        evaluation_density: 1,
        ..coarse()
    };
    assert!(matches!(
        compensate(&rig, ModelKind::Exact, &pr.rig, &bad),
        Err(CompensateError::Settings(_))
    ));
}
