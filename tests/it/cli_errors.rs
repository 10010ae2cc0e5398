//! End-to-end tests of `dockcal errors` on the real binary.

use crate::common;
use common::*;

#[test]
fn errors_runs_on_the_paper_rig_and_matches_model_md() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = dockcal(
        &root(),
        &[
            "errors",
            "--out",
            out.to_str().unwrap(),
            "--sweep-points",
            "51",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("erratum 5"), "{text}");

    let rows = dockcal::io::read_numeric_csv(
        &out.join("worst_case.csv"),
        &[
            "psi_deg",
            "theta_deg",
            "exact_dyaw_deg",
            "exact_droll_deg",
            "exact_dpitch_deg",
            "closed_dyaw_deg",
            "paper_dyaw_deg",
            "paper_droll_deg",
        ],
    )
    .unwrap();
    assert_eq!(rows.len(), 24);
    let max = |k: usize| rows.iter().map(|r| r.values[k].abs()).fold(0.0, f64::max);
    // docs/MODEL.md, erratum 5 and §7: Eq. 26 gives at most about 0.024 deg roll, 0.007 deg yaw, 0.0065 deg pitch.
    assert!((max(3) - 0.024).abs() < 0.001, "roll {}", max(3));
    assert!((max(2) - 0.007).abs() < 0.001, "yaw {}", max(2));
    assert!((max(4) - 0.0065).abs() < 0.0005, "pitch {}", max(4));
    // The paper's own printed values are carried for comparison (Table 3, 2 deg / 8 deg: 0.9712).
    let g = rows
        .iter()
        .find(|r| r.values[0] == 2.0 && r.values[1] == 8.0)
        .unwrap();
    assert_eq!(g.values[6], 0.9712);
    // Exact and closed agree to the closed form's first-order accuracy (well under 0.01").
    for r in &rows {
        assert!((r.values[2] - r.values[5]).abs() * 3600.0 < 0.01);
    }
    for f in [
        "worst_case_sweep.csv",
        "worst_case_sweep.svg",
        "worst_case_groups.svg",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let header = std::fs::read_to_string(out.join("worst_case.csv")).unwrap();
    assert!(header.lines().nth(1).unwrap() == "psi_deg,theta_deg,exact_dyaw_deg,exact_droll_deg,exact_dpitch_deg,closed_dyaw_deg,closed_droll_deg,closed_dpitch_deg,paper_dyaw_deg,paper_droll_deg");
}

/// Runs `dockcal errors --problem P --out OUT` in `dir`.
fn errors_with(
    dir: &std::path::Path,
    problem: &std::path::Path,
    out: &std::path::Path,
) -> std::process::Output {
    dockcal(
        dir,
        &[
            "errors",
            "--problem",
            problem.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    )
}

/// A problem file in `dir` whose Table 2 is the shipped one edited by `edit`.
fn problem_with_table2(dir: &std::path::Path, edit: impl Fn(&str) -> String) -> std::path::PathBuf {
    let t2 = std::fs::read_to_string(root().join("data/paper/table2.csv")).unwrap();
    let edited = edit(&t2);
    assert_ne!(edited, t2, "the edit must change the table");
    std::fs::write(dir.join("t2.csv"), edited).unwrap();
    write_problem(dir, "p.toml", |t| {
        t.replace(
            &format!("{}/data/paper/table2.csv", root().display()),
            "t2.csv",
        )
    })
}

#[test]
fn missing_problem_file_is_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = errors_with(tmp.path(), std::path::Path::new("nope.toml"), &out);
    assert_fails(&o, 2, &["nope.toml", "cannot read"], &out);
}

#[test]
fn malformed_problem_file_names_line() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let p = write_problem(tmp.path(), "bad.toml", |t| {
        t.replace("load_n = 60.0", "load_n = 60.0.0")
    });
    let line = std::fs::read_to_string(&p)
        .unwrap()
        .lines()
        .position(|l| l.starts_with("load_n"))
        .unwrap()
        + 1;
    assert_fails(
        &errors_with(tmp.path(), &p, &out),
        2,
        &[&format!("bad.toml:{line}:")],
        &out,
    );
}

#[test]
fn unknown_key_and_out_of_range_value() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let p = write_problem(tmp.path(), "unk.toml", |t| {
        t.replace("[contact]", "[contact]\nstifness = 3.0")
    });
    assert_fails(
        &errors_with(tmp.path(), &p, &out),
        2,
        &["unk.toml:", "unknown field `stifness`"],
        &out,
    );
    let p = write_problem(tmp.path(), "range.toml", |t| {
        t.replace("exponent = 1.5", "exponent = 7.5")
    });
    assert_fails(
        &errors_with(tmp.path(), &p, &out),
        2,
        &["range.toml:", "`contact.exponent`", "allowed [1, 3]"],
        &out,
    );
}

#[test]
fn table_with_wrong_column_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let p = problem_with_table2(tmp.path(), |t| t.replace("dtheta_deg", "dth_deg"));
    assert_fails(
        &errors_with(tmp.path(), &p, &out),
        2,
        &["t2.csv:2:", "`dtheta_deg`", "missing column"],
        &out,
    );
}

#[test]
fn angles_outside_the_domain_are_rejected() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let p = problem_with_table2(tmp.path(), |t| {
        t.replace("\n2,4,2.0031,4.0065,", "\n2,94,2.0031,94.0065,")
    });
    assert_fails(
        &errors_with(tmp.path(), &p, &out),
        2,
        &["t2.csv:5:", "theta1_deg", "outside the model's domain"],
        &out,
    );
    let p = write_problem(tmp.path(), "q.toml", |t| {
        t.replace("theta_deg = [0.0, 10.0]", "theta_deg = [0.0, 95.0]")
    });
    assert_fails(
        &errors_with(tmp.path(), &p, &out),
        2,
        &["q.toml:", "envelope.theta_deg", "< 90"],
        &out,
    );
}
