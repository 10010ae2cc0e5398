//! End-to-end tests of `dockcal dynamics` and `dockcal simulate --dynamics`.

mod common;
use common::*;

#[test]
fn dynamics_writes_table2_histories_and_plot() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = dockcal(&root(), &["dynamics", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("beside the paper's Table 2"), "{text}");
    let rows = dockcal::io::read_numeric_csv(
        &out.join("dynamics/table2.csv"),
        &["psi_deg", "theta_deg", "dpsi_deg", "dtheta_deg", "dphi_deg"],
    )
    .unwrap();
    assert_eq!(rows.len(), 24);
    // Against the library run on the same problem: the CLI adds nothing of its own.
    let p = dockcal::io::Problem::load(&root().join("problems/paper-rig.toml")).unwrap();
    let lib = dockcal::dynamics::run_groups(&p.rig, &p.capture, &|| {}).unwrap();
    for (r, g) in rows.iter().zip(&lib) {
        assert!((r.values[3] - g.error[1].to_degrees()).abs() < 1e-12);
    }
    assert_eq!(walk(&out.join("dynamics/groups")).len(), 24);
    let svg = std::fs::read_to_string(out.join("dynamics/capture.svg")).unwrap();
    assert!(svg.contains("contact force per jaw (N)"));
    let hist = std::fs::read_to_string(out.join("dynamics/groups/group_psi2_theta8.csv")).unwrap();
    assert!(hist
        .lines()
        .nth(1)
        .unwrap()
        .starts_with("t_s,dpsi_deg,dtheta_deg,dphi_deg"));
}

#[test]
fn dynamics_rejects_bad_capture_settings() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let p = write_problem(tmp.path(), "p.toml", |t| {
        t.replace("closing_travel_m = 0.005", "closing_travel_m = -0.005")
    });
    let o = dockcal(
        &root(),
        &[
            "dynamics",
            "--problem",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert_fails(
        &o,
        2,
        &[
            "p.toml:",
            "`capture`",
            "closing_travel_m = -0.005 must be positive",
        ],
        &out,
    );
}

#[test]
fn simulate_with_dynamics_adds_setpoint_dependent_joint_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a.csv"), tmp.path().join("b.csv"));
    for (p, extra) in [(&a, None), (&b, Some("--dynamics"))] {
        let mut args = vec![
            "simulate",
            "--grid-points",
            "4",
            "--noise-arcsec",
            "0",
            "--out",
            p.to_str().unwrap(),
        ];
        args.extend(extra);
        let o = dockcal(&root(), &args);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let cols = ["psi_cmd_deg", "theta_cmd_deg", "yaw_deg", "roll_deg"];
    let (ra, rb) = (
        dockcal::io::read_numeric_csv(&a, &cols).unwrap(),
        dockcal::io::read_numeric_csv(&b, &cols).unwrap(),
    );
    let diffs: Vec<f64> = ra
        .iter()
        .zip(&rb)
        .map(|(x, y)| (x.values[3] - y.values[3]).abs())
        .collect();
    // The capture leaves tenths of a degree of roll error, varying with the setpoint.
    let (lo, hi) = diffs
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), &d| (l.min(d), h.max(d)));
    assert!(hi > 0.05 && hi - lo > 0.01, "{lo} .. {hi}");
}
