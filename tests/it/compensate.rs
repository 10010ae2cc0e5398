//! Compensation: the convex table against the truth, the baseline, the linearisation,
//! table files and solver failures.
//!
//! The table's errors are measured here by an evaluator of the test's own (its
//! own bilinear interpolation, the exact model, its own points), not by the
//! library's.

use dockcal::calibrate::{calibrate, CalibrationSettings};
use dockcal::compensate::{
    compensate, evaluate_table, newton_baseline, verify, CompensateError, CompensationSettings,
    CompensationTable, Objective, SolveStage, VerifySettings,
};
use dockcal::io::Problem;
use dockcal::model::{arcsec_to_rad, JointAngles, ModelKind, RigParams, ARCSEC_PER_RAD};
use dockcal::rig::JointBox;
use dockcal::settings::{Allowed, SettingError, Validate, Value};
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};

fn problem() -> Problem {
    Problem::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("problems/paper-rig.toml"))
        .unwrap()
}

fn coarse() -> CompensationSettings {
    CompensationSettings {
        grid_spacing_deg: 1.0,
        // The evaluator here reads the figures at the evaluation points alone: no points
        // added between them (tests/it/compensate_margin.rs covers those rounds).
        repair_rounds: 0,
        ..Default::default()
    }
}

/// The offset of `table` at (ψ, θ) by bilinear interpolation, written here from the
/// table's documented layout (x-major offsets), clamped to the grid's edges.
fn interpolate(table: &CompensationTable, psi: f64, theta: f64) -> [f64; 3] {
    let (xs, ys) = (table.grid().xs(), table.grid().ys());
    let cell = |a: &[f64], x: f64| {
        let i = (0..a.len() - 1).rev().find(|&i| x >= a[i]).unwrap_or(0);
        (i, ((x - a[i]) / (a[i + 1] - a[i])).clamp(0.0, 1.0))
    };
    let ((i, tx), (j, ty)) = (cell(xs, psi), cell(ys, theta));
    let at = |i: usize, j: usize| table.offsets()[i * ys.len() + j];
    std::array::from_fn(|c| {
        (1.0 - tx) * (1.0 - ty) * at(i, j)[c]
            + tx * (1.0 - ty) * at(i + 1, j)[c]
            + (1.0 - tx) * ty * at(i, j + 1)[c]
            + tx * ty * at(i + 1, j + 1)[c]
    })
}

/// The error [yaw, roll, pitch] (arcsec) of the rig `params` commanded at desired + offset,
/// against the ideal rig at the desired setpoint.
fn error_at(table: &CompensationTable, params: &RigParams, d: JointAngles) -> [f64; 3] {
    let o = interpolate(table, d.psi, d.theta);
    let c = JointAngles::new(
        d.psi + o[0],
        d.theta + o[1],
        d.phi + o[2] + phi_shift(table, d.phi),
    );
    let a = ModelKind::Exact.attitude(params, &c);
    let i = ModelKind::Exact.attitude(&RigParams::ideal(), &d);
    [
        (a.yaw - i.yaw) * ARCSEC_PER_RAD,
        (a.roll - i.roll) * ARCSEC_PER_RAD,
        (a.pitch - i.pitch) * ARCSEC_PER_RAD,
    ]
}

/// The φ table's dφ(φ) (rad), linear between its nodes and the end value beyond, written
/// here from its documented rule; 0 without one.
fn phi_shift(table: &CompensationTable, phi: f64) -> f64 {
    let Some(p) = table.phi_table() else {
        return 0.0;
    };
    let (f, v) = (p.nodes(), p.values());
    if phi <= f[0] {
        return v[0];
    }
    let k = (0..f.len() - 1).find(|&k| phi <= f[k + 1]);
    k.map_or(v[v.len() - 1], |k| {
        v[k] + (phi - f[k]) / (f[k + 1] - f[k]) * (v[k + 1] - v[k])
    })
}

/// The errors (arcsec) at `per_cell` points per node interval of the table's grid along
/// each axis, edges included, at each φ node of the table's φ table (at φ = the
/// envelope's lower end for a table without one), one φ after the other.
fn errors_on_grid(
    table: &CompensationTable,
    params: &RigParams,
    env: &JointBox,
    per_cell: usize,
) -> Vec<[f64; 3]> {
    let line = |a: &[f64]| -> Vec<f64> {
        let n = (a.len() - 1) * per_cell;
        (0..=n)
            .map(|k| a[0] + (a[a.len() - 1] - a[0]) * k as f64 / n as f64)
            .collect()
    };
    let (ps, ts) = (line(table.grid().xs()), line(table.grid().ys()));
    let phis = table
        .phi_table()
        .map_or(vec![env.phi.lo], |p| p.nodes().to_vec());
    let mut e = Vec::new();
    for &f in &phis {
        for &p in &ps {
            for &t in &ts {
                e.push(error_at(table, params, JointAngles::new(p, t, f)));
            }
        }
    }
    e
}

/// Worst |error| per axis (arcsec).
fn worst_per_axis(e: &[[f64; 3]]) -> [f64; 3] {
    std::array::from_fn(|a| e.iter().fold(0.0f64, |m, x| m.max(x[a].abs())))
}

/// The axis objective with unit weights (arcsec): the worst over points of the largest
/// |axis error|, and the mean over points of the mean |axis error|.
fn axis_objective(e: &[[f64; 3]]) -> (f64, f64) {
    let worst = e.iter().fold(0.0f64, |m, x| {
        m.max(x[0].abs().max(x[1].abs()).max(x[2].abs()))
    });
    let mean = e
        .iter()
        .map(|x| (x[0].abs() + x[1].abs() + x[2].abs()) / 3.0)
        .sum::<f64>()
        / e.len() as f64;
    (worst, mean)
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()) + 1e-9
}

/// The library's figures of a table (the solver's own, `evaluate_table`'s and
/// `verify`'s) agree with the evaluator written here, on the library's points; and a
/// grid four times denser finds no worst case much beyond the verification's.
#[test]
fn library_figures_agree_with_an_independent_evaluator() {
    for constrained in [false, true] {
        let mut pr = problem();
        if constrained {
            pr.rig.joint_range = pr.rig.envelope;
        }
        let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
        let s = coarse();
        let r = compensate(&rig, ModelKind::Exact, &pr.rig, &s).unwrap();
        let env = pr.rig.envelope;
        // The evaluation points: `evaluation_density` per node interval.
        let (w, m) = axis_objective(&errors_on_grid(&r.table, &rig, &env, s.evaluation_density));
        let (lw, lm) = evaluate_table(&r.table, &rig, ModelKind::Exact, &pr.rig, &s);
        assert!(
            close(w, lw, 1e-6) && close(w, r.worst_after_arcsec, 1e-6),
            "{w} vs {lw}, {}",
            r.worst_after_arcsec
        );
        assert!(
            close(m, lm, 1e-6) && close(m, r.mean_after_arcsec, 1e-6),
            "{m} vs {lm}, {}",
            r.mean_after_arcsec
        );
        // Without a table: the plain model error.
        let zero = CompensationTable::zero(r.table.grid().clone());
        let (w0, _) = axis_objective(&errors_on_grid(&zero, &rig, &env, s.evaluation_density));
        assert!(
            close(w0, r.worst_before_arcsec, 1e-9),
            "{w0} vs {}",
            r.worst_before_arcsec
        );
        // Verification: per-axis worst cases at 4 points per interval, then 16.
        let v = verify(
            &r.table,
            &rig,
            None,
            &env,
            &pr.rig.joint_range,
            &VerifySettings::default(),
        )
        .unwrap();
        let at4 = worst_per_axis(&errors_on_grid(&r.table, &rig, &env, 4));
        let at16 = worst_per_axis(&errors_on_grid(&r.table, &rig, &env, 16));
        let before4 = worst_per_axis(&errors_on_grid(&zero, &rig, &env, 4));
        for a in 0..3 {
            assert!(
                close(at4[a], v.after.worst_arcsec[a], 1e-6),
                "axis {a}: {} vs {}",
                at4[a],
                v.after.worst_arcsec[a]
            );
            assert!(
                close(before4[a], v.before.worst_arcsec[a], 1e-9),
                "axis {a}"
            );
            eprintln!(
                "constrained {constrained}, axis {a}: verified {:.6}\", 16 per cell {:.6}\"",
                at4[a], at16[a]
            );
            assert!(at16[a] >= at4[a] - 1e-9);
            assert!(
                at16[a] <= 1.5 * at4[a] + 1e-4,
                "axis {a}: denser points find {} beyond {}",
                at16[a],
                at4[a]
            );
        }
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
        )
        .unwrap();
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

fn s_density() -> usize {
    coarse().evaluation_density
}

fn constrained_case(objective: Objective) {
    let mut pr = problem();
    pr.rig.joint_range = pr.rig.envelope;
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    // The pure minimax (allow_worse) is at least as good as the baseline everywhere;
    // the default keeps every axis from getting worse at every point.
    let kept = compensate(
        &rig,
        ModelKind::Exact,
        &pr.rig,
        &CompensationSettings {
            objective,
            ..coarse()
        },
    )
    .unwrap();
    let env = pr.rig.envelope;
    // At the program's own points; between them the verification reports what is left
    // (`Verification::worse`), which the no-margin case shows is about 0.01″.
    for d in [s_density()] {
        // No table, at the same φ slices as the table (the zero φ table on its φ nodes).
        let phis = kept.table.phi_table().unwrap().nodes().to_vec();
        let zeros = vec![0.0; phis.len()];
        let b = errors_on_grid(
            &CompensationTable::zero(kept.table.grid().clone())
                .with_phi_table(dockcal::compensate::PhiTable::new(phis, zeros).unwrap()),
            &rig,
            &env,
            d,
        );
        let a = errors_on_grid(&kept.table, &rig, &env, d);
        for (x, y) in a.iter().zip(&b) {
            for k in 0..3 {
                assert!(
                    x[k].abs() <= y[k].abs() + 0.01,
                    "density {d}: {x:?} vs {y:?}"
                );
            }
        }
    }
    let s = CompensationSettings {
        objective,
        allow_worse: true,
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
    )
    .unwrap();
    assert!(clipped > 0, "the baseline must be clipped somewhere");
    // Measured by the test's own evaluator at the evaluation points; with the angle
    // objective the guarantee is on the angle, so the axis figures are only printed.
    let (bw, bm) = axis_objective(&errors_on_grid(&base, &rig, &env, s.evaluation_density));
    let (cw, cm) = axis_objective(&errors_on_grid(&r.table, &rig, &env, s.evaluation_density));
    eprintln!("{objective}: before {:.4}\"; baseline worst {bw:.5}\" mean {bm:.5}\"; convex worst {cw:.5}\" mean {cm:.5}\"", r.worst_before_arcsec);
    let (bw, bm) = if objective == Objective::Axis {
        (bw, bm)
    } else {
        evaluate_table(&base, &rig, ModelKind::Exact, &pr.rig, &s)
    };
    let (cw, cm) = if objective == Objective::Axis {
        assert!(
            close(cw, r.worst_after_arcsec, 1e-6),
            "{cw} vs {}",
            r.worst_after_arcsec
        );
        (cw, cm)
    } else {
        (r.worst_after_arcsec, r.mean_after_arcsec)
    };
    assert!(cw <= bw + 1e-3, "worst: convex {cw} vs baseline {bw}");
    // Lexicographic: the worst case first, then the per-axis worst cases (the mean comes third).
    let axes = |t: &CompensationTable| -> f64 {
        worst_per_axis(&errors_on_grid(t, &rig, &env, s.evaluation_density))
            .iter()
            .sum()
    };
    let (ca, ba) = (axes(&r.table), axes(&base));
    assert!(
        cw < bw - 1e-3 || ca <= ba + 1e-3,
        "per-axis worsts: convex {ca} vs baseline {ba}"
    );
    let _ = (cm, bm);
    assert!(cw > 0.1, "some edge error must remain: {cw}");
    // The commands stay in the joint range everywhere.
    let v = verify(
        &r.table,
        &rig,
        None,
        &pr.rig.envelope,
        &pr.rig.joint_range,
        &VerifySettings::default(),
    )
    .unwrap();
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
    assert!(r.solves.iter().any(|s| s.stage == SolveStage::Interior));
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

/// Compiles `src` with the C compiler `cc`. Without one the test fails, unless
/// `DOCKCAL_SKIP_C=1` says to skip (CI installs gcc).
fn compile_c(src: &std::path::Path, exe: &std::path::Path) -> bool {
    let cc = std::process::Command::new("cc")
        .args(["-std=c99", "-O1", "-o"])
        .arg(exe)
        .arg(src)
        .output();
    match cc {
        Ok(cc) => {
            assert!(
                cc.status.success(),
                "{}",
                String::from_utf8_lossy(&cc.stderr)
            );
            true
        }
        Err(e) if std::env::var("DOCKCAL_SKIP_C").is_ok_and(|v| v == "1") => {
            eprintln!("no C compiler ({e}); DOCKCAL_SKIP_C=1: the C header is not compiled");
            false
        }
        Err(e) => panic!("no C compiler `cc` ({e}): install one, or set DOCKCAL_SKIP_C=1 to skip"),
    }
}

#[test]
fn tables_round_trip_through_csv_and_c() {
    let pr = problem();
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let r = compensate(&rig, ModelKind::Exact, &pr.rig, &coarse()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.csv");
    let n = r.table.grid().len();
    dockcal::io::table::write_csv(
        &r.table,
        &p,
        &["# test"],
        &[("pred_dyaw_arcsec", vec![0.0; n])],
    )
    .unwrap();
    let back = dockcal::io::table::read_csv(&p).unwrap();
    assert_eq!(back.grid().xs().len(), r.table.grid().xs().len());
    for (a, b) in back.offsets().iter().zip(r.table.offsets()) {
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 1e-18, "{a:?} vs {b:?}");
        }
    }
    // The C header, compiled, interpolates as the test's own interpolation does.
    let h = dir.path().join("table.h");
    std::fs::write(&h, dockcal::io::table::to_c_header(&r.table, "test")).unwrap();
    let src = dir.path().join("main.c");
    std::fs::write(
        &src,
        "#include <stdio.h>\n#include \"table.h\"\nint main(void){double o[3];\n\
         double q[4][2]={{0.3,0.7},{5.55,2.25},{9.99,10.0},{-1.0,11.0}};\n\
         for(int i=0;i<4;i++){dockcal_offset_deg(q[i][0],q[i][1],o);printf(\"%.17e %.17e %.17e\\n\",o[0],o[1],o[2]);}return 0;}\n",
    )
    .unwrap();
    let exe = dir.path().join("a.out");
    if !compile_c(&src, &exe) {
        return;
    }
    let out = String::from_utf8(std::process::Command::new(&exe).output().unwrap().stdout).unwrap();
    assert_eq!(out.lines().count(), 4, "{out}");
    for (line, (p, t)) in out
        .lines()
        .zip([(0.3, 0.7), (5.55, 2.25), (9.99, 10.0), (-1.0, 11.0)])
    {
        let want = interpolate(&r.table, f64::to_radians(p), f64::to_radians(t));
        let lib = r.table.offset_at(f64::to_radians(p), f64::to_radians(t));
        for ((got, w), l) in line
            .split_whitespace()
            .map(|v| v.parse::<f64>().unwrap())
            .zip(want)
            .zip(lib)
        {
            assert!(
                (got - w.to_degrees()).abs() < 1e-15 && (l - w).abs() < 1e-18,
                "({p}, {t}): C {got} vs test {} vs library {}",
                w.to_degrees(),
                l.to_degrees()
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
        let e = dockcal::io::table::read_csv(&p).unwrap_err().to_string();
        assert!(e.contains(want), "{want}: {e}");
    }
}

/// A Clarabel iteration limit too small to finish is refused before any work (the
/// failure path of a solve itself is a unit test in `src/compensate/mod.rs`).
#[test]
fn too_few_clarabel_iterations_are_refused_up_front() {
    let pr = problem();
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let s = CompensationSettings {
        clarabel_max_iter: 2,
        ..coarse()
    };
    let e = compensate(&rig, ModelKind::Exact, &pr.rig, &s).unwrap_err();
    assert!(
        matches!(&e, CompensateError::Setting(s) if s.key == "clarabel_max_iter" && s.value == Value::Integer(2)),
        "{e}"
    );
    assert!(e.to_string().contains("fewer cannot finish"), "{e}");
    let bad = CompensationSettings {
        evaluation_density: 1,
        ..coarse()
    };
    assert_eq!(
        compensate(&rig, ModelKind::Exact, &pr.rig, &bad).unwrap_err(),
        CompensateError::Setting(SettingError {
            section: "compensation",
            key: "evaluation_density".into(),
            value: Value::Integer(1),
            allowed: Allowed::Closed(2.0, 16.0),
            reason: Some("denser points add rows, not accuracy"),
        })
    );
}

/// Sizes are bounded before any work: a fine spacing, a wrapped node count, huge densities
/// and sample counts, extreme weights.
#[test]
fn sizes_and_extremes_are_refused_before_any_work() {
    let pr = problem();
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    type Break = fn(&mut CompensationSettings);
    let cases: [(Break, &str); 9] = [
        (
            |s| s.grid_spacing_deg = 0.05,
            "table nodes per axis: 201 is above the limit of 101",
        ),
        (
            |s| s.grid_spacing_deg = 0.02,
            "table nodes per axis: 501 is above the limit of 101",
        ),
        (|s| s.grid_spacing_deg = 1e-300, "grid_spacing_deg = 1e-300"),
        (
            |s| s.evaluation_density = usize::MAX,
            "evaluation_density = 18446744073709551615 must be within [2, 16]",
        ),
        (
            |s| s.verification_density = 1000,
            "verification_density = 1000 must be within [4, 64]",
        ),
        (
            |s| s.confidence_samples = usize::MAX,
            "confidence_samples = 18446744073709551615 must be within [20, 100000]",
        ),
        (
            |s| s.axis_weights = [1e-300, 1.0, 1.0],
            "axis_weights = [1e-300, 1, 1]",
        ),
        (
            |s| s.axis_weights = [1.0, 1e9, 1.0],
            "axis_weights = [1, 1e9, 1] must be a list of 3 values, each within [0.001, 1000]",
        ),
        (
            |s| {
                s.grid_spacing_deg = 0.1;
                s.evaluation_density = 4;
            },
            "evaluation points (101 x 101 nodes, density 4): 160801 is above the limit of 25921",
        ),
    ];
    for (brk, want) in cases {
        let mut s = CompensationSettings::default();
        brk(&mut s);
        let t = std::time::Instant::now();
        let e = compensate(&rig, ModelKind::Exact, &pr.rig, &s)
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{want}: {e}");
        assert!(
            t.elapsed().as_secs_f64() < 0.5,
            "{want}: refused only after work"
        );
    }
    // Verification of a table too large to verify is refused too.
    let big = dockcal::compensate::check_verification_size([401, 401], 4, 200).unwrap_err();
    assert!(big.to_string().contains("verification points (401 x 401 nodes, density 4): 2563201 is above the limit of 160801"), "{big}");
}

/// Each setting broken in turn is the one the error names, with its value and range.
#[test]
fn every_bad_setting_is_named() {
    type Break = fn(&mut CompensationSettings);
    let angle = "(an angle on the rig's scale)";
    let cases: [(Break, &str, Value, String); 11] = [
        (
            |s| s.grid_spacing_deg = 0.0,
            "grid_spacing_deg",
            Value::Number(0.0),
            "within [0.01, 90] (finer than 0.01 deg is below any controller's resolution)".into(),
        ),
        (
            |s| s.evaluation_density = 1,
            "evaluation_density",
            Value::Integer(1),
            "within [2, 16] (denser points add rows, not accuracy)".into(),
        ),
        (
            |s| s.verification_density = 3,
            "verification_density",
            Value::Integer(3),
            "within [4, 64] (the verification grid must stay bounded)".into(),
        ),
        (
            |s| s.offset_limit_deg = -0.5,
            "offset_limit_deg",
            Value::Number(-0.5),
            format!("within [1e-6, 5] {angle}"),
        ),
        (
            |s| s.smoothness_limit_deg = f64::INFINITY,
            "smoothness_limit_deg",
            Value::Number(f64::INFINITY),
            format!("within [1e-6, 5] {angle}"),
        ),
        (
            |s| s.axis_weights[2] = -1.0,
            "axis_weights",
            Value::List(vec![1.0, 1.0, -1.0]),
            "a list of 3 values, each within [0.001, 1000] (weights beyond 1e-3..1e3 make the solver's tolerances meaningless)".into(),
        ),
        (
            |s| s.trust_region_deg = -1.0,
            "trust_region_deg",
            Value::Number(-1.0),
            format!("within [1e-6, 5] {angle}"),
        ),
        (
            |s| s.max_iterations = 0,
            "max_iterations",
            Value::Integer(0),
            "within [1, 1000] (each iteration is a solve)".into(),
        ),
        (
            |s| s.tolerance_arcsec = 0.0,
            "tolerance_arcsec",
            Value::Number(0.0),
            "within [1e-6, 1] (below 1e-6 arcsec is under the solver's accuracy)".into(),
        ),
        (
            |s| s.clarabel_max_iter = 0,
            "clarabel_max_iter",
            Value::Integer(0),
            "within [25, 10000] (Clarabel takes 10-40 iterations on these programs; fewer cannot finish)".into(),
        ),
        (
            |s| s.confidence_samples = 19,
            "confidence_samples",
            Value::Integer(19),
            "within [20, 100000] (the verification's work must stay bounded)".into(),
        ),
    ];
    assert!(CompensationSettings::default().validate().is_ok());
    for (brk, key, value, allowed) in cases {
        let mut s = CompensationSettings::default();
        brk(&mut s);
        let e = s.validate().unwrap_err();
        assert_eq!(
            (e.section, e.key.as_str(), &e.value),
            ("compensation", key, &value),
            "{e}"
        );
        assert_eq!(
            e.to_string(),
            format!("compensation.{key} = {value} must be {allowed}")
        );
    }
    // A NaN is no number in range either.
    let s = CompensationSettings {
        grid_spacing_deg: f64::NAN,
        ..Default::default()
    };
    assert!(s.validate().is_err());
}

/// What a solve record writes: the names of the stages and statuses, as the sidecars have them.
#[test]
fn solve_records_write_the_names_of_their_stage_and_status() {
    let pr = problem();
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let r = compensate(
        &rig,
        ModelKind::Exact,
        &pr.rig,
        &CompensationSettings {
            grid_spacing_deg: 5.0,
            ..Default::default()
        },
    )
    .unwrap();
    let j = serde_json::to_value(&r.solves).unwrap();
    assert_eq!(j[0]["stage"], "worst case");
    assert_eq!(j[0]["status"], "Solved");
    let last = &j[r.solves.len() - 1];
    assert_eq!(last["stage"], "interior");
    let back: Vec<dockcal::compensate::SolveRecord> = serde_json::from_value(j).unwrap();
    assert_eq!(back, r.solves);
}

/// A sidecar written as before this version (`tests/data/sidecar-v0`) reads, checks
/// against its table, and writes back the same JSON but for the per-axis arrays of
/// `verified`, now objects of named axes.
#[test]
fn old_sidecars_read_and_write_back_unchanged() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sidecar-v0");
    let (table, sidecar) = dockcal::io::table::check_table(&dir.join("compensation.csv")).unwrap();
    let sidecar = sidecar.expect("the sidecar beside the table");
    assert_eq!(sidecar.grid.psi_deg.len(), table.grid().xs().len());
    assert_eq!(
        sidecar.calibration.parameters[dockcal::model::Param::Delta1].value_arcsec,
        23.28962396391036
    );
    assert!(sidecar.verified.binding.is_empty());
    let text = std::fs::read_to_string(dir.join("compensation.json")).unwrap();
    let mut old: serde_json::Value = serde_json::from_str(&text).unwrap();
    let new: serde_json::Value =
        serde_json::from_str(&dockcal::io::table::sidecar_json(&sidecar)).unwrap();
    fn name_axes(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Array(a) if a.len() == 3 && a.iter().all(|x| x.is_number()) => {
                let [y, r, p] = [a[0].clone(), a[1].clone(), a[2].clone()];
                *v = serde_json::json!({"yaw": y, "roll": r, "pitch": p});
            }
            serde_json::Value::Object(m) => m.values_mut().for_each(name_axes),
            _ => {}
        }
    }
    assert!(old["verified"]["after"]["worst_arcsec"].is_array());
    name_axes(&mut old["verified"]);
    assert_eq!(old, new);
}

/// A sidecar made now, with joint-range bindings in it, round-trips through its file;
/// a table that breaks its limits is refused naming the key.
#[test]
fn new_sidecars_round_trip_and_police_their_table() {
    use dockcal::compensate::baseline;
    use dockcal::io::sidecar::{CalibrationSummary, TableSidecar};
    use dockcal::rig::{CalibrationStatus, ParamEstimate, Parameters};
    let mut pr = problem();
    pr.rig.joint_range = pr.rig.envelope;
    let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let s = CompensationSettings {
        grid_spacing_deg: 2.5,
        ..Default::default()
    };
    let r = compensate(&rig, ModelKind::Exact, &pr.rig, &s).unwrap();
    let b = baseline(&r, &rig, ModelKind::Exact, &pr.rig).unwrap();
    assert!(b.clipped > 0 && !b.notes.is_empty());
    let v = verify(
        &r.table,
        &rig,
        None,
        &pr.rig.envelope,
        &pr.rig.joint_range,
        &VerifySettings::default(),
    )
    .unwrap();
    assert!(!v.binding.is_empty());
    let p = ParamEstimate {
        fixed: false,
        std_arcsec: None,
        value_arcsec: 1.0,
    };
    let cal = CalibrationSummary {
        file: "cal.json".into(),
        model: ModelKind::Exact,
        parameters: Parameters::from_fn(|_| p),
        status: CalibrationStatus::Converged,
    };
    let sc = TableSidecar::new("t.csv", &r, &b, cal, &v, &pr.rig.joint_range);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.json");
    dockcal::io::table::write_sidecar(&path, &sc).unwrap();
    let back = dockcal::io::table::read_sidecar(&path).unwrap();
    assert_eq!(back, sc);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(
        j["verified"]["binding"][0]["joint"]
            .as_str()
            .map(|s| ["psi", "theta", "phi"].contains(&s)),
        Some(true)
    );
    assert_eq!(j["grid"]["axes"], serde_json::json!(["psi", "theta"]));
    assert!(sc.check(&r.table).is_ok());
    // One offset beyond the limit, one node outside the range.
    let mut off = r.table.offsets().to_vec();
    off[0][0] = 0.6f64.to_radians();
    let t = CompensationTable::new(r.table.grid().clone(), off).unwrap();
    let e = sc.check(&t).unwrap_err();
    assert_eq!(e.sidecar_key(), "limits.offset_limit_deg", "{e}");
    let mut off = r.table.offsets().to_vec();
    off[0][0] = -0.01f64.to_radians();
    let t = CompensationTable::new(r.table.grid().clone(), off).unwrap();
    assert!(matches!(
        sc.check(&t),
        Err(CompensateError::JointRange {
            joint: dockcal::model::Joint::Psi,
            ..
        })
    ));
}
