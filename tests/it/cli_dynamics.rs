//! End-to-end tests of `dockcal dynamics` and `dockcal simulate --dynamics`.

use crate::common;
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
        &[
            "psi_deg",
            "theta_deg",
            "dpsi_deg",
            "dtheta_deg",
            "dphi_deg",
            "complete",
            "dead_band_theta_deg",
        ],
    )
    .unwrap();
    assert_eq!(rows.len(), 24);
    assert!(
        rows.iter().all(|r| r.values[5] == 1.0),
        "every group complete"
    );
    // Against the library run on the same problem: the CLI adds nothing of its own.
    let p = dockcal::io::Problem::load(&root().join("problems/paper-rig.toml")).unwrap();
    let lib = dockcal::dynamics::run_groups(&p.rig, &p.capture, &|| {}).unwrap();
    for (r, g) in rows.iter().zip(&lib) {
        assert!((r.values[3] - g.error[1].to_degrees()).abs() < 1e-12);
        let band = g.diagnostics.dead_band[1].unwrap().to_degrees();
        assert!((r.values[6] - band).abs() < 1e-15);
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
        t.replace(
            "max_closing_travel_m = 0.01",
            "max_closing_travel_m = 1e308",
        )
    });
    let line = std::fs::read_to_string(&p)
        .unwrap()
        .lines()
        .position(|l| l.starts_with("max_closing_travel_m"))
        .unwrap()
        + 1;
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
            &format!("p.toml:{line}:1: "),
            "capture.max_closing_travel_m = 1e308 must be within [1e-5, 0.05] (at most 50 mm",
        ],
        &out,
    );
}

/// An incomplete capture: a warning naming the group, table2.csv marks it, exit 4;
/// with --allow-incomplete, exit 0 and the warning stays.
#[test]
fn an_incomplete_capture_warns_and_exits_4() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let p = write_problem(tmp.path(), "p.toml", |t| {
        t.replace("max_closing_travel_m = 0.01", "max_closing_travel_m = 1e-4")
            .replace("[0.5, 0.5, 0.0]", "[2.0, 2.0, 0.0]")
    });
    let args = [
        "dynamics",
        "--problem",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = dockcal(&root(), &args);
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("warning: group psi1 = 10.0 deg, theta1 = 0.0 deg: incomplete capture"),
        "{err}"
    );
    let rows =
        dockcal::io::read_numeric_csv(&out.join("dynamics/table2.csv"), &["complete"]).unwrap();
    assert!(rows.iter().any(|r| r.values[0] == 0.0));
    let mut allow = args.to_vec();
    allow.push("--allow-incomplete");
    let o = dockcal(&root(), &allow);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("incomplete capture"));
    // simulate --dynamics refuses the incomplete captures' errors: exit 4.
    let log = tmp.path().join("s.csv");
    let o = dockcal(
        &root(),
        &[
            "simulate",
            "--dynamics",
            "--grid-points",
            "3",
            "--problem",
            p.to_str().unwrap(),
            "--out",
            log.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("is incomplete"), "{}", stderr(&o));
    assert!(!log.exists());
}

/// A stiffness whose unit is unsaid is refused; the unit keys and Hertz are read.
#[test]
fn stiffness_needs_its_unit() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let p = write_problem(tmp.path(), "p.toml", |t| {
        t.replace("stiffness_n_per_mm_n = 1.0e5", "stiffness = 1.0e5")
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
        &["p.toml:", "`contact.stiffness`", "unit is unsaid"],
        &out,
    );
    let text = std::fs::read_to_string(root().join("problems/paper-rig.toml")).unwrap();
    let mm = dockcal::io::Problem::parse(std::path::Path::new("a.toml"), &text).unwrap();
    assert!((mm.rig.contact.stiffness / (1e5 * 1000f64.powf(1.5)) - 1.0).abs() < 1e-12);
    let si = text.replace(
        "stiffness_n_per_mm_n = 1.0e5",
        "stiffness_n_per_m_n = 1.0e5",
    );
    let si = dockcal::io::Problem::parse(std::path::Path::new("b.toml"), &si).unwrap();
    assert_eq!(si.rig.contact.stiffness, 1e5);
    let hz = text
        .replace("stiffness_n_per_mm_n = 1.0e5", "stiffness_from = \"hertz\"")
        .replace("# [contact.hertz]", "[contact.hertz]")
        .replace("# youngs_modulus_1_pa", "youngs_modulus_1_pa")
        .replace("# poisson_ratio_1", "poisson_ratio_1")
        .replace("# radius_1_m", "radius_1_m")
        .replace("# youngs_modulus_2_pa", "youngs_modulus_2_pa")
        .replace("# poisson_ratio_2", "poisson_ratio_2");
    let hz = dockcal::io::Problem::parse(std::path::Path::new("c.toml"), &hz).unwrap();
    assert!(
        (hz.rig.contact.stiffness / dockcal::dynamics::STEEL_BALL_5MM.stiffness() - 1.0).abs()
            < 1e-12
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
    // The capture leaves roll errors of order 1e-4 deg with the stiff default contact,
    // varying with the setpoint.
    eprintln!("roll differences {:?}", diffs);
    let (lo, hi) = diffs
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), &d| (l.min(d), h.max(d)));
    assert!(hi > 2e-5 && hi - lo > 1e-5, "{lo} .. {hi}");
}
