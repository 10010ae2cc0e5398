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
    // The erratum is a note: on stderr.
    let text = stderr(&o);
    assert!(
        text.contains("note: ") && text.contains("erratum 5"),
        "{text}"
    );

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
        &[
            "range.toml:",
            "contact.exponent = 7.5 must be within [1, 3]",
        ],
        &out,
    );
}

/// A value out of range in each section of a problem file: exit 2, nothing written,
/// and the error names the file, the line and column of the key, the value and what
/// is allowed.
#[test]
fn a_bad_value_in_each_section_names_its_key_line_column_value_and_range() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let hertz = |t: String| {
        t.replace("stiffness_n_per_mm_n = 1.0e5", "stiffness_from = \"hertz\"")
            .replace("# [contact.hertz]", "[contact.hertz]")
            .replace("# youngs_modulus_1_pa", "youngs_modulus_1_pa")
            .replace("# poisson_ratio_1", "poisson_ratio_1")
            .replace("# radius_1_m", "radius_1_m")
            .replace("# youngs_modulus_2_pa", "youngs_modulus_2_pa")
            .replace("# poisson_ratio_2 = 0.3", "poisson_ratio_2 = 0.7")
    };
    type Edit = Box<dyn Fn(String) -> String>;
    let cases: Vec<(Edit, &str, &str)> = vec![
        (
            Box::new(|t| t.replace("_arcsec = 30.0", "_arcsec = 4000.0")),
            "nonorthogonality_tolerance_arcsec",
            "rig.nonorthogonality_tolerance_arcsec = 4000 must be within [0, 3600]",
        ),
        (
            Box::new(|t| t.replace("name = \"paper-rig\"", "name = \"paper-rig\"\nreference = \"cube\"")),
            "reference",
            "rig.reference = \"cube\" must be one of rig, instrument",
        ),
        (
            Box::new(|t| t.replace("psi_deg = [0.0, 10.0]", "psi_deg = [10.0, 0.0]")),
            "psi_deg = [10.0",
            "envelope.psi_deg = [10, 0] must be an interval [lo, hi] with lo < hi, each within (-90, 90)",
        ),
        (
            Box::new(|t| t.replace("phi_deg = [-0.5, 10.5]", "phi_deg = [0.5, 10.5]")),
            "phi_deg = [0.5",
            "joint_range.phi_deg = [0.5, 10.5] must be an interval [lo, hi] containing [0, 10] \
             (the joint range must contain the envelope)",
        ),
        (
            Box::new(|t| t.replace("theta_deg = [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]", "theta_deg = [0.0, 95.0]")),
            "theta_deg = [0.0, 95",
            "groups.theta_deg = [0, 95] must be a list of at least 1 value, each within (-90, 90)",
        ),
        (
            Box::new(|t| t.replace("mandrel_radius_m = 0.014", "mandrel_radius_m = 0.05")),
            "mandrel_radius_m",
            "friction.mandrel_radius_m = 0.05 must be within (0, 0.04) (below ball_radius_m)",
        ),
        (
            Box::new(|t| t.replace("jaw_arm_m = 0.260", "jaw_arm_m = 20.0")),
            "jaw_arm_m",
            "contact.jaw_arm_m = 20 must be within [0.001, 10]",
        ),
        (
            Box::new(hertz),
            "poisson_ratio_2",
            "contact.hertz.poisson_ratio_2 = 0.7 must be within [0, 0.5)",
        ),
        (
            Box::new(|t| t.replace("jz_kg_m2 = 3.95", "  jz_kg_m2 = -1.0")),
            "  jz_kg_m2",
            "inertia.jz_kg_m2 = -1 must be positive and finite",
        ),
        (
            Box::new(|t| t.replace("smoothness_limit_deg = 0.05", "smoothness_limit_deg = 9.0")),
            "smoothness_limit_deg",
            "compensation.smoothness_limit_deg = 9 must be within [1e-6, 5] (an angle on the rig's scale)",
        ),
        (
            Box::new(|t| t.replace("settle_time_s = 20.0", "settle_time_s = 1e4")),
            "settle_time_s",
            "capture.settle_time_s = 10000 must be within [0.1, 600] (bounds the simulated time)",
        ),
        (
            Box::new(|t| t.replace("noise_arcsec = [1.0, 1.0, 1.5]", "noise_arcsec = [1.0, 0.0, 1.5]")),
            "noise_arcsec",
            "instrument.noise_arcsec = [1, 0, 1.5] must be a list of 3 values, each within [1e-6, 3600] \
             (yaw, roll, pitch in arcsec; below 1e-6 the weights 1/sigma^2 overflow the fit, \
             above 1 deg no instrument calibrates arc-second errors)",
        ),
        (
            Box::new(|t| t.replace("measure_s = 1.0", "measure_s = -1.0")),
            "measure_s",
            "plan.measure_s = -1 must be within [0, 1e6]",
        ),
    ];
    for (edit, key_line, want) in cases {
        let p = write_problem(tmp.path(), "p.toml", &edit);
        let text = std::fs::read_to_string(&p).unwrap();
        let line = text.lines().position(|l| l.starts_with(key_line)).unwrap() + 1;
        let column = key_line.len() - key_line.trim_start().len() + 1;
        assert_fails(
            &errors_with(tmp.path(), &p, &out),
            2,
            &[&format!("p.toml:{line}:{column}: {want}\n")],
            &out,
        );
    }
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
        &[
            "q.toml:",
            "envelope.theta_deg = [0, 95]",
            "within (-90, 90)",
        ],
        &out,
    );
}

/// The smaller bad inputs of issue 28: each exit 2 with a message that names it.
#[test]
fn small_bad_inputs_are_exit_2_and_named() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let out = d.join("out");
    // `[paper] table2` removed: the analysis cannot run (bad input, not a crash).
    let p = write_problem(d, "p.toml", |t| {
        t.lines()
            .filter(|l| !l.starts_with("table2"))
            .collect::<Vec<_>>()
            .join("\n")
    });
    let o = dockcal(
        d,
        &["errors", "--problem", p.to_str().unwrap(), "--out", "out"],
    );
    assert_fails(&o, 2, &["[paper] table2 is not set"], &out);
    // `--noise-arcsec 1e-300` would overflow the weights: refused with its range.
    let log = root().join("data/sample-rig-log.csv");
    let log = log.to_str().unwrap();
    let c = out.join("c.json");
    let c = c.to_str().unwrap();
    let o = dockcal(
        d,
        &["calibrate", log, "--noise-arcsec", "1e-300", "--out", c],
    );
    assert_fails(
        &o,
        2,
        &["1e-300 is out of range (allowed [1e-6, 3600] arcsec"],
        &out,
    );
    // A term fixed twice, and lists with an empty item.
    let o = dockcal(
        d,
        &[
            "calibrate",
            log,
            "--fix",
            "delta1=1",
            "--fix",
            "delta1=2",
            "--out",
            c,
        ],
    );
    assert_fails(
        &o,
        2,
        &["--fix delta1=2: delta1 is already fixed by --fix delta1=1"],
        &out,
    );
    for terms in ["paper,,mount", "paper,", ",paper"] {
        let o = dockcal(d, &["calibrate", log, "--terms", terms, "--out", c]);
        assert_fails(&o, 2, &[&format!("--terms `{terms}`"), "is empty"], &out);
    }
    // A NUL byte in a header is shown, not hidden.
    let sample = std::fs::read_to_string(log).unwrap();
    let body: Vec<&str> = sample
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .collect();
    let nul = format!(
        "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw\0_deg,roll_deg,pitch_deg\n{}\n",
        body.join("\n")
    );
    std::fs::write(d.join("nul.csv"), nul).unwrap();
    let o = dockcal(d, &["calibrate", "nul.csv", "--out", c]);
    assert_fails(&o, 2, &["nul.csv:1", "yaw\\0_deg"], &out);
    assert!(!stderr(&o).contains('\0'));
}

/// `check-table -` reads the table from the standard input, without companions.
#[test]
fn check_table_reads_a_table_on_standard_input() {
    let table = "# run_id: a1\n# run_files: json\npsi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n1,1,0.001,0,0\n";
    let tmp = tempfile::tempdir().unwrap();
    let o = dockcal_with_stdin(tmp.path(), &["check-table", "-"], table.as_bytes());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("-: valid table, 2 x 2 nodes"),
        "{}",
        stdout(&o)
    );
    assert!(stderr(&o).contains("companions (sidecar, C header, phi table) are not checked"));
    assert!(walk(tmp.path()).is_empty());
}
