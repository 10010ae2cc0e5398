//! `dockcal plan` and `simulate --poses-file`, end to end with the real binary.

use crate::common;

use common::{assert_fails, dockcal, root, stderr, stdout, write_problem};
use dockcal::io::poses::read_plan_json;

fn problem_path() -> String {
    root().join("problems/paper-rig.toml").display().to_string()
}

#[test]
fn plan_writes_poses_and_json_that_read_back_and_simulate() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let pr = problem_path();
    let o = dockcal(
        d,
        &[
            "plan",
            "--problem",
            &pr,
            "--poses",
            "10",
            "--terms",
            "paper",
            "--check-poses",
            "3",
            "--repeats",
            "2",
            "--out",
            "p.csv",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    for needle in [
        "predicted sd",
        "the paper's 24 groups",
        "a grid over the envelope",
        "rig time",
        "efficiency",
    ] {
        assert!(out.contains(needle), "stdout lacks {needle:?}: {out}");
    }
    // D and A are solved by the certified multiplicative algorithm in every build.
    assert!(out.contains("multiplicative algorithm"), "{out}");
    let csv = std::fs::read_to_string(d.join("p.csv")).unwrap();
    let data: Vec<&str> = csv.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(data[0], "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg");
    assert_eq!(data.len() - 1, (10 + 3) * 2);
    // Repeats are consecutive rows.
    for pair in data[1..].chunks(2) {
        assert_eq!(pair[0], pair[1]);
    }
    // The JSON reads back into the report and re-serialises to the same value.
    let rep = read_plan_json(&d.join("p.json")).unwrap();
    assert_eq!(rep.rows, 26);
    assert_eq!((rep.design_poses, rep.check_poses, rep.repeats), (10, 3, 2));
    assert_eq!(rep.predicted.len(), 5);
    assert!(rep.travel_time_s <= rep.travel_time_before_2opt_s + 1e-9);
    let text = std::fs::read_to_string(d.join("p.json")).unwrap();
    let a: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(a, serde_json::to_value(&rep).unwrap());
    assert!(a["predicted"][0]["sd"].as_f64().unwrap() > 0.0);
    assert!(a.get("travel_time_s").is_some() && a.get("correlations_above_0_9").is_some());

    // simulate --poses-file visits exactly those poses.
    let o = dockcal(
        d,
        &[
            "simulate",
            "--problem",
            &pr,
            "--poses-file",
            "p.csv",
            "--out",
            "log.csv",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let log = std::fs::read_to_string(d.join("log.csv")).unwrap();
    let rows: Vec<&str> = log
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .collect();
    assert_eq!(rows.len(), 26);
    for (r, p) in rows.iter().zip(&data[1..]) {
        let cmd: Vec<f64> = r.split(',').take(3).map(|x| x.parse().unwrap()).collect();
        let want: Vec<f64> = p.split(',').map(|x| x.parse().unwrap()).collect();
        for (x, y) in cmd.iter().zip(&want) {
            assert!((x - y).abs() < 1e-9, "{r} vs {p}");
        }
    }
    // And the log calibrates.
    let o = dockcal(
        d,
        &[
            "calibrate",
            "log.csv",
            "--problem",
            &pr,
            "--out",
            "cal.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // A prior calibration linearises the design there.
    let o = dockcal(
        d,
        &[
            "plan",
            "--problem",
            &pr,
            "--prior",
            "cal.json",
            "--out",
            "q.csv",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn bad_requests_exit_2_and_write_nothing() {
    let pr = problem_path();
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (
            vec!["--poses", "4", "--terms", "paper"],
            vec!["4 poses cannot determine 5 terms"],
        ),
        (
            vec!["--poses", "9", "--terms", "paper,mount,scale"],
            vec!["9 poses cannot determine 10 terms"],
        ),
        (
            vec!["--poses", "11"],
            vec!["11 poses cannot determine 12 terms"],
        ),
        (vec!["--terms", "wobble"], vec!["--terms", "wobble"]),
        (vec!["--repeats", "0"], vec!["repeats must be at least 1"]),
        (vec!["--prior", "missing.json"], vec!["missing.json"]),
        // Every count bounded before anything is allocated, naming value and range.
        (
            vec!["--poses", "1000000000"],
            vec!["--poses = 1000000000 must be within [12, 2000]", "rig time"],
        ),
        (
            vec!["--repeats", "100000000"],
            vec!["--repeats = 100000000 must be within [1, 1000]"],
        ),
        (
            vec!["--repeats", "18446744073709551615"],
            vec!["--repeats = 18446744073709551615 must be within [1, 1000]"],
        ),
        (
            vec!["--check-poses", "18446744073709551615"],
            vec!["--check-poses = 18446744073709551615 must be within [0, 2000]"],
        ),
        (
            vec!["--check-poses", "100000000"],
            vec!["--check-poses = 100000000 must be within [0, 2000]"],
        ),
        (
            vec!["--terms", "paper,,mount"],
            vec!["--terms `paper,,mount`: item 2 of 3 is empty"],
        ),
        (
            vec!["--terms", "paper,"],
            vec!["--terms `paper,`: item 2 of 2 is empty"],
        ),
    ];
    for (extra, needles) in cases {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let target = out.join("p.csv");
        let t = target.display().to_string();
        let mut args = vec!["plan", "--problem", pr.as_str(), "--out", t.as_str()];
        args.extend(extra);
        let o = dockcal(dir.path(), &args);
        assert_fails(&o, 2, &needles, &out);
    }
}

#[cfg(not(feature = "sdp"))]
#[test]
fn e_without_the_sdp_feature_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let t = out.join("p.csv").display().to_string();
    let pr = problem_path();
    let o = dockcal(
        dir.path(),
        &["plan", "--problem", &pr, "--criterion", "e", "--out", &t],
    );
    assert_fails(&o, 2, &["E criterion", "--features sdp"], &out);
}

#[cfg(feature = "sdp")]
#[test]
fn e_with_the_sdp_feature_plans() {
    let dir = tempfile::tempdir().unwrap();
    let pr = problem_path();
    let o = dockcal(
        dir.path(),
        &[
            "plan",
            "--problem",
            &pr,
            "--terms",
            "paper",
            "--criterion",
            "e",
            "--out",
            "p.csv",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let rep = read_plan_json(&dir.path().join("p.json")).unwrap();
    assert_eq!(rep.relaxed.solver_status.as_deref(), Some("Solved"));
}

#[test]
fn a_bad_plan_setting_names_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = write_problem(dir.path(), "p.toml", |t| {
        t.replace(
            "joint_speed_deg_per_s = 1.0",
            "joint_speed_deg_per_s = -1.0",
        )
    });
    let text = std::fs::read_to_string(&p).unwrap();
    let line = text
        .lines()
        .position(|l| l.starts_with("joint_speed"))
        .unwrap()
        + 1;
    let out = dir.path().join("out");
    let t = out.join("p.csv").display().to_string();
    let o = dockcal(
        dir.path(),
        &["plan", "--problem", p.to_str().unwrap(), "--out", &t],
    );
    assert_fails(
        &o,
        2,
        &[&format!("p.toml:{line}"), "joint_speed_deg_per_s"],
        &out,
    );
}

/// `[plan]` values that would allocate or run without bound are refused at their line,
/// naming the value and the range; more check poses than candidates are refused, not cut.
#[test]
fn plan_settings_and_counts_are_bounded_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("candidate_spacing_deg = 0.5", "candidate_spacing_deg = 0.01", "plan.candidate_spacing_deg = 0.01 must be within ["),
        ("candidate_spacing_deg = 0.5", "candidate_spacing_deg = 0.1", "plan.candidate_spacing_deg = 0.1 must be within ["),
        ("joint_speed_deg_per_s = 1.0", "joint_speed_deg_per_s = 1e-300", "plan.joint_speed_deg_per_s = 1e-300 must be within [0.001, 10000]"),
        ("noise_arcsec = [1.0, 1.0, 1.5]", "noise_arcsec = [1e-300, 1.0, 1.5]", "instrument.noise_arcsec = [1e-300, 1, 1.5] must be a list of 3 values, each within [1e-6, 3600]"),
    ];
    for (from, to, needle) in cases {
        let p = write_problem(dir.path(), "p.toml", |t| {
            let e = t.replace(from, to);
            assert_ne!(e, t, "{from}");
            e
        });
        let text = std::fs::read_to_string(&p).unwrap();
        let key = to.split(' ').next().unwrap();
        let line = text.lines().position(|l| l.starts_with(key)).unwrap() + 1;
        let out = dir.path().join("out");
        let t = out.join("p.csv").display().to_string();
        let o = dockcal(
            dir.path(),
            &["plan", "--problem", p.to_str().unwrap(), "--out", &t],
        );
        assert_fails(&o, 2, &[&format!("p.toml:{line}"), needle], &out);
    }
    // A coarse grid has fewer candidates than the check poses asked for.
    let p = write_problem(dir.path(), "coarse.toml", |t| {
        t.replace("candidate_spacing_deg = 0.5", "candidate_spacing_deg = 5.0")
    });
    let out = dir.path().join("out");
    let t = out.join("p.csv").display().to_string();
    let args = [
        "plan",
        "--problem",
        p.to_str().unwrap(),
        "--terms",
        "paper",
        "--poses",
        "8",
        "--check-poses",
        "2000",
        "--out",
        &t,
    ];
    let o = dockcal(dir.path(), &args);
    assert_fails(
        &o,
        2,
        &[
            "--check-poses = 2000 must be at most",
            "candidates the design leaves",
        ],
        &out,
    );
}

#[test]
fn a_pose_outside_the_joint_range_is_refused_with_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("p.csv"),
        "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg\n1,2,3\n1,2,11\n",
    )
    .unwrap();
    let out = d.join("out");
    let t = out.join("log.csv").display().to_string();
    let pr = problem_path();
    let o = dockcal(
        d,
        &[
            "simulate",
            "--problem",
            &pr,
            "--poses-file",
            "p.csv",
            "--out",
            &t,
        ],
    );
    assert_fails(
        &o,
        2,
        &["p.csv:3:5", "`phi_cmd_deg`", "outside the joint range"],
        &out,
    );
}

/// The default designs for every family `run --terms auto` may fit, says so,
/// and names the pairs the joint range cannot separate, in the JSON too.
#[test]
fn the_default_designs_for_every_family_and_names_inseparable_pairs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let pr = problem_path();
    let o = dockcal(d, &["plan", "--problem", &pr, "--out", "p.csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("designing for paper,mount,target,scale (--terms auto"),
        "{out}"
    );
    for needle in ["scale_phi_ppm", "target_z_arcsec", "cannot separate"] {
        assert!(out.contains(needle), "stdout lacks {needle:?}: {out}");
    }
    let rep = read_plan_json(&d.join("p.json")).unwrap();
    assert_eq!(rep.predicted.len(), 12);
    let ppm: Vec<&str> = rep
        .predicted
        .iter()
        .filter(|t| t.unit == "ppm")
        .map(|t| t.term.as_str())
        .collect();
    assert_eq!(ppm, ["scale_psi", "scale_theta", "scale_phi"]);
    assert!(!rep.inseparable.is_empty());
    for x in &rep.inseparable {
        assert!(x.rho.abs() > 0.95 && x.rho_all_candidates.abs() > 0.95);
        assert!(x.reason.contains(&x.a) && x.reason.contains(&x.b), "{x:?}");
        let c = rep
            .correlations_above_0_9
            .iter()
            .find(|c| c.a == x.a && c.b == x.b)
            .expect("an inseparable pair is among the correlations above 0.9");
        assert_eq!(c.rho, x.rho);
    }
    // The JSON text round-trips through serde unchanged.
    let text = std::fs::read_to_string(d.join("p.json")).unwrap();
    let again = dockcal::io::poses::plan_json(&rep);
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(&text).unwrap(),
        serde_json::from_str::<serde_json::Value>(&again).unwrap()
    );
}

/// A prior with extra terms is read and linearised at (its term values change the design's Jacobian).
#[test]
fn a_prior_with_extra_terms_is_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let pr = problem_path();
    let o = dockcal(
        d,
        &[
            "simulate",
            "--problem",
            &pr,
            "--phi-levels",
            "3",
            "--out",
            "log.csv",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dockcal(
        d,
        &[
            "calibrate",
            "log.csv",
            "--problem",
            &pr,
            "--terms",
            "paper,scale",
            "--out",
            "cal.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dockcal(
        d,
        &[
            "plan",
            "--problem",
            &pr,
            "--terms",
            "paper,scale",
            "--prior",
            "cal.json",
            "--out",
            "p.csv",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("designing for paper,scale"),
        "{}",
        stdout(&o)
    );
}

/// With no `--problem`, the planner uses the built-in paper rig: it works in an
/// empty folder, and every planned pose lies inside the paper rig's joint range.
#[test]
fn plan_in_an_empty_folder_uses_the_built_in_problem() {
    let dir = tempfile::tempdir().unwrap();
    let o = dockcal(dir.path(), &["plan", "--terms", "paper", "--out", "p.csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(dir.path().join("p.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 24);
    // problems/paper-rig.toml's joint range: -0.5 to 10.5 deg on every joint.
    assert!(rows
        .iter()
        .flatten()
        .all(|v| (-0.5 - 1e-9..=10.5 + 1e-9).contains(v)));
}
