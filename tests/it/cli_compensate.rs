//! End-to-end tests of `dockcal compensate`, `verify`, `check-table` and `run` on the real binary.

use crate::common;
use common::*;
use std::path::Path;

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn run_is_the_main_job_and_cuts_the_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = dockcal(&root(), &["run", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    // The summary leads with the error expected on the real rig; the model-only residual is labelled.
    let tail = &text[text
        .rfind("\nexpected on the real rig")
        .expect("a headline")
        + 1..];
    assert!(
        tail.starts_with(
            "expected on the real rig, worst |error| over the envelope with 95 % confidence"
        ),
        "{tail}"
    );
    assert!(tail.contains("model-only worst-case attitude error over the envelope (how well the table matches the fitted model"), "{tail}");
    let yaw: Vec<f64> = tail
        .lines()
        .nth(1)
        .unwrap()
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    assert!(
        yaw.len() == 2 && yaw[1] > 0.05 && yaw[1] < yaw[0] / 10.0,
        "{yaw:?}"
    );
    for f in [
        "calibration.json",
        "compensation.csv",
        "compensation.json",
        "verify_heatmaps.svg",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let side = json(&out.join("compensation.json"));
    let before = &side["verified"]["before"]["worst_arcsec"];
    let after = &side["verified"]["after"]["worst_arcsec"];
    for k in ["yaw", "roll", "pitch"] {
        let (b, a) = (before[k].as_f64().unwrap(), after[k].as_f64().unwrap());
        assert!(a * 10.0 < b, "axis {k}: {b} -> {a}");
    }
    assert_eq!(
        side["sign_convention"],
        "command = desired + offset, per joint"
    );
    assert!(side["interpolation"].as_str().unwrap().contains("bilinear"));
    assert!(side["verified"]["confidence95_worst_arcsec"]["pitch"].is_f64());
    let csv = std::fs::read_to_string(out.join("compensation.csv")).unwrap();
    let header = csv.lines().find(|l| !l.starts_with('#')).unwrap();
    assert!(
        header.starts_with("psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg"),
        "{header}"
    );
    // The table passes its own check.
    let o = dockcal(
        &root(),
        &[
            "check-table",
            out.join("compensation.csv").to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("sidecar agrees"));
    // The sidecar reads back into its type, losing nothing.
    let typed = dockcal::io::table::read_sidecar(&out.join("compensation.json")).unwrap();
    let again: serde_json::Value =
        serde_json::from_str(&dockcal::io::table::sidecar_json(&typed)).unwrap();
    assert_eq!(again, side);
}

#[test]
fn check_table_reads_a_sidecar_written_before_the_typed_one() {
    let t = root().join("tests/data/sidecar-v0/compensation.csv");
    let o = dockcal(&root(), &["check-table", t.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("3 x 3 nodes") && stdout(&o).contains("sidecar agrees"));
}

/// 50 desired poses along the envelope's diagonal, "measured" on the rig `truth`
/// when the controller commands `command(desired)`.
fn measured_rows(
    truth: &dockcal::RigParams,
    command: impl Fn(&dockcal::JointAngles) -> dockcal::JointAngles,
) -> Vec<dockcal::rig::Measurement> {
    (0..50)
        .map(|i| {
            let d = dockcal::JointAngles::from_deg(0.2 * i as f64, 10.0 - 0.2 * i as f64, 1.0);
            dockcal::rig::Measurement {
                line: 0,
                cmd: d,
                att: dockcal::ModelKind::Exact.attitude(truth, &command(&d)),
                sigma: None,
            }
        })
        .collect()
}

/// `dockcal verify` of a table against a calibration and a measured log.
fn verify_with_log(table: &Path, cal: &Path, log: &Path, out: &Path) -> std::process::Output {
    dockcal(
        &root(),
        &[
            "verify",
            "--table",
            table.to_str().unwrap(),
            "--calibration",
            cal.to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    )
}

#[test]
fn compensate_writes_table_sidecar_and_c_header_and_verify_reads_them() {
    let tmp = tempfile::tempdir().unwrap();
    let table = tmp.path().join("t/table.csv");
    let cal = root().join("tests/data/calibration.json");
    let o = dockcal(
        &root(),
        &[
            "compensate",
            cal.to_str().unwrap(),
            "--out",
            table.to_str().unwrap(),
            "--c-header",
            "--grid-spacing-deg",
            "1.0",
            "--objective",
            "angle",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("angle objective, 11 x 11 nodes"),
        "{}",
        stdout(&o)
    );
    assert!(table.with_extension("h").exists());
    assert!(std::fs::read_to_string(table.with_extension("h"))
        .unwrap()
        .contains("dockcal_offset_deg"));
    // A log "measured" with the table applied: the truth rig of the sample, commanded through the table.
    let log = tmp.path().join("measured.csv");
    let truth = dockcal::RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let t = dockcal::io::table::read_csv(&table).unwrap();
    let rows = measured_rows(&truth, |d| t.command(d));
    dockcal::io::log::write_log(&log, &["# measured with the table"], &rows).unwrap();
    let vout = tmp.path().join("v");
    let o = verify_with_log(&table, &cal, &log, &vout);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("measured, with table"), "{text}");
    let v = json(&vout.join("verify.json"));
    let m = &v["measured"];
    let before = m["predicted_before"]["worst_arcsec"]["yaw"]
        .as_f64()
        .unwrap();
    let measured = m["measured_after"]["worst_arcsec"]["yaw"].as_f64().unwrap();
    assert!(
        measured * 3.0 < before,
        "measured yaw {measured} vs uncompensated {before}"
    );
    assert!(vout.join("verify_heatmaps.svg").exists());
    // The file reads back as the library's type, with the measured check in it.
    let report: dockcal::io::sidecar::VerifyReport =
        serde_json::from_str(&std::fs::read_to_string(vout.join("verify.json")).unwrap()).unwrap();
    let m = report.measured.unwrap();
    assert_eq!(m.measured_after.worst_arcsec[0], measured);
    assert!(!m.table_seems_not_applied && !stderr(&o).contains("was the table applied"));
    // The headline leads: the error expected on the real rig, then the model-only figures.
    let first = text.lines().next().unwrap();
    assert!(first.starts_with("expected on the real rig"), "{text}");
    assert!(
        text.contains("model-only (how well the table matches the fitted model)"),
        "{text}"
    );
    // The heatmaps: before and after per axis on one log scale with a floor, under 1 MB.
    let svg = std::fs::read_to_string(vout.join("verify_heatmaps.svg")).unwrap();
    assert!(svg.len() < 1_000_000, "{} bytes", svg.len());
    assert!(
        svg.contains("yaw before (no table): ")
            && svg.contains("yaw after: ")
            && svg.contains("before and after on one log scale"),
    );
    // The same rows measured without the table: verify says so.
    let rows = measured_rows(&truth, |d| *d);
    dockcal::io::log::write_log(&log, &["# measured without the table"], &rows).unwrap();
    let o = verify_with_log(&table, &cal, &log, &vout);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("match the uncompensated prediction better than the compensated one: was the table applied"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bad_tables_are_rejected_by_check_table() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("t.csv");
    let h = "psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n";
    for (body, needles) in [
        (
            format!("{h}0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n"),
            &["t.csv:2:", "not a full grid"][..],
        ),
        (
            format!("{h}0,0,0,0,0\n0,1,0,inf,0\n1,0,0,0,0\n1,1,0,0,0\n"),
            &["t.csv:3:", "`dtheta_deg`", "not a finite number"],
        ),
        (
            format!("{h}0,0,0,0,0\n0,1,0,0\n1,0,0,0,0\n1,1,0,0,0\n"),
            &["t.csv:3:", "ragged row"],
        ),
        (
            "psi_deg,theta_deg,dpsi_deg\n0,0,0\n".to_string(),
            &["`dtheta_deg`", "missing column"],
        ),
    ] {
        std::fs::write(&p, body).unwrap();
        let o = dockcal(tmp.path(), &["check-table", p.to_str().unwrap()]);
        assert_fails(&o, 2, needles, &tmp.path().join("nothing"));
    }
    // A sidecar whose limits the table breaks.
    let tmp2 = tempfile::tempdir().unwrap();
    let out = tmp2.path().join("out");
    let o = dockcal(
        &root(),
        &[
            "run",
            "--out",
            out.to_str().unwrap(),
            "--grid-spacing-deg",
            "2.5",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let t = out.join("compensation.csv");
    let text = std::fs::read_to_string(&t).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let k = lines.iter().position(|l| l.starts_with("5,5,")).unwrap();
    let mut f: Vec<String> = lines[k].split(',').map(String::from).collect();
    f[2] = "0.9".into();
    lines[k] = f.join(",");
    std::fs::write(&t, lines.join("\n") + "\n").unwrap();
    let o = dockcal(tmp2.path(), &["check-table", t.to_str().unwrap()]);
    assert_fails(
        &o,
        2,
        &[
            format!("compensation.csv:{}:", k + 1).as_str(),
            "`limits.offset_limit_deg`",
            "the psi offset 0.900000 deg at node (5.0000, 5.0000) deg exceeds the offset limit 0.500000 deg",
            "compensation.json's `limits.offset_limit_deg`",
        ],
        &tmp2.path().join("nothing"),
    );
}

#[test]
fn bad_calibration_files_are_rejected() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let cal = tmp.path().join("cal.json");
    std::fs::write(&cal, "{\n  \"parameters\": 3\n}\n").unwrap();
    let o = dockcal(
        &root(),
        &[
            "compensate",
            cal.to_str().unwrap(),
            "--out",
            out.join("t.csv").to_str().unwrap(),
        ],
    );
    assert_fails(&o, 2, &["cal.json:2:", "not a dockcal calibration"], &out);
    let o = dockcal(
        &root(),
        &[
            "compensate",
            tmp.path().join("none.json").to_str().unwrap(),
            "--out",
            out.join("t.csv").to_str().unwrap(),
        ],
    );
    assert_fails(&o, 2, &["none.json", "cannot read"], &out);
    let o = dockcal(
        &root(),
        &[
            "compensate",
            root().join("tests/data/calibration.json").to_str().unwrap(),
            "--grid-spacing-deg=-1",
            "--out",
            out.join("t.csv").to_str().unwrap(),
        ],
    );
    assert_fails(
        &o,
        2,
        &["grid_spacing_deg = -1 must be within [0.01, 90]"],
        &out,
    );
}

/// An edit of a calibration JSON's value.
type Edit = fn(&mut serde_json::Value);

/// Edits of a calibration with scale terms, each with a part of the refusal it must get.
fn calibration_edits() -> [(Edit, &'static str); 8] {
    [
        (|v| v["parameters"]["scale_theta"]["value_ppm"] = 1e6.into(), "`parameters.scale_theta.value_ppm`: 1e6 is out of range (allowed [-10000, 10000] ppm"),
        (|v| v["parameters"]["scale_theta"]["std_ppm"] = (-1.0).into(), "`parameters.scale_theta.std_ppm`: -1 is not a standard deviation usable here (allowed [0, 10000] ppm"),
        (|v| v["parameters"]["scale_phi"]["std_ppm"] = 1e300.into(), "`parameters.scale_phi.std_ppm`: 1e300 is not a standard deviation"),
        (|v| { v["parameters"].as_object_mut().unwrap().remove("scale_psi"); }, "missing `scale_psi`: terms.families is paper,scale"),
        (|v| { v["terms"]["term_order"].as_array_mut().unwrap().truncate(6); }, "`terms.term_order`: [delta1, delta2, bias_psi, bias_theta, bias_phi, scale_psi], expected"),
        (|v| v["terms"]["correlation"] = serde_json::json!([[1.0]]), "`terms.correlation`: 1 x 1, expected 8 x 8"),
        (|v| v["terms"]["correlation"][6][6] = 0.5.into(), "`terms.correlation[6][6]`: 0.5: a term's correlation with itself is 1"),
        (|v| v["covariance_arcsec2"][0][0] = 1e300.into(), "`covariance_arcsec2[0][0]`: 1e300: out of range (allowed [0, 12960000] arcsec²"),
    ]
}

/// A calibration with terms beyond the paper's five, edited one value at a time: every
/// command that reads it (`compensate`, `verify`, `plan --prior`) refuses it with exit 2,
/// naming the key, its line and the allowed range, and writes nothing.
#[test]
fn every_value_of_a_calibration_with_extra_terms_is_checked() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let pr = root().join("problems/paper-rig.toml");
    let pr = pr.to_str().unwrap();
    run_ok(
        d,
        &[
            "simulate",
            "--problem",
            pr,
            "--phi-levels",
            "3",
            "--out",
            "log.csv",
        ],
    );
    run_ok(
        d,
        &[
            "calibrate",
            "log.csv",
            "--problem",
            pr,
            "--terms",
            "paper,scale",
            "--out",
            "cal.json",
        ],
    );
    run_ok(
        d,
        &[
            "compensate",
            "cal.json",
            "--problem",
            pr,
            "--grid-spacing-deg",
            "2",
            "--out",
            "t/t.csv",
        ],
    );
    let good = json(&d.join("cal.json"));
    for (edit, needle) in calibration_edits() {
        let mut v = good.clone();
        edit(&mut v);
        let bad = d.join("bad.json");
        std::fs::write(&bad, serde_json::to_string_pretty(&v).unwrap()).unwrap();
        let out = d.join("out");
        let t = out.join("t.csv").display().to_string();
        let runs: [Vec<&str>; 3] = [
            vec!["compensate", "bad.json", "--problem", pr, "--out", &t],
            vec![
                "verify",
                "--table",
                "t/t.csv",
                "--calibration",
                "bad.json",
                "--problem",
                pr,
                "--out",
                "out",
            ],
            vec![
                "plan",
                "--problem",
                pr,
                "--terms",
                "paper,scale",
                "--prior",
                "bad.json",
                "--out",
                &t,
            ],
        ];
        for args in runs {
            let o = dockcal(d, &args);
            assert_fails(
                &o,
                2,
                &["bad.json:", "not a dockcal calibration", needle],
                &out,
            );
        }
    }
}

/// Settings that could only fail after work, or allocate without bound, are bad input:
/// exit 2 at once, nothing written.
#[test]
fn hopeless_or_huge_settings_are_refused_up_front() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let cal = root().join("tests/data/calibration.json");
    let cases: [(&str, &str, &[&str]); 5] = [
        (
            "clarabel_max_iter = 200",
            "clarabel_max_iter = 1",
            &[
                "p.toml:",
                "clarabel_max_iter = 1 must be within [25, 10000]",
                "fewer cannot finish",
            ],
        ),
        (
            "axis_weights = [1.0, 1.0, 1.0]",
            "axis_weights = [1e-300, 1.0, 1.0]",
            &["p.toml:", "axis_weights = [1e-300, 1, 1] must be a list of 3 values, each within [0.001, 1000]"],
        ),
        (
            "confidence_samples = 11999",
            "confidence_samples = 9223372036854775807",
            &["p.toml:", "confidence_samples"],
        ),
        (
            "evaluation_density = 2 ",
            "evaluation_density = 1000 ",
            &[
                "p.toml:",
                "evaluation_density = 1000 must be within [2, 16]",
            ],
        ),
        (
            "grid_spacing_deg = 0.5 ",
            "grid_spacing_deg = 0.05 ",
            &[
                "table nodes per axis: 201 is above the limit of 101",
                "raise grid_spacing_deg",
            ],
        ),
    ];
    for (from, to, want) in cases {
        let p = write_problem(tmp.path(), "p.toml", |t| {
            assert!(t.contains(from), "{from}");
            t.replace(from, to)
        });
        let t = std::time::Instant::now();
        let o = dockcal(
            &root(),
            &[
                "compensate",
                cal.to_str().unwrap(),
                "--problem",
                p.to_str().unwrap(),
                "--out",
                out.join("t.csv").to_str().unwrap(),
            ],
        );
        assert_fails(&o, 2, want, &out);
        assert!(
            t.elapsed().as_secs_f64() < 5.0,
            "{to}: refused only after work"
        );
    }
    for spacing in ["1e-300", "0.001", "0.05"] {
        let o = dockcal(
            &root(),
            &[
                "compensate",
                cal.to_str().unwrap(),
                "--grid-spacing-deg",
                spacing,
                "--out",
                out.join("t.csv").to_str().unwrap(),
            ],
        );
        assert_fails(&o, 2, &["grid_spacing_deg"], &out);
    }
}

#[test]
fn grid_coordinates_are_written_as_the_decimals_they_stand_for() {
    let tmp = tempfile::tempdir().unwrap();
    let table = tmp.path().join("t.csv");
    let cal = root().join("tests/data/calibration.json");
    let o = dockcal(
        &root(),
        &[
            "compensate",
            cal.to_str().unwrap(),
            "--out",
            table.to_str().unwrap(),
            "--c-header",
            "--grid-spacing-deg",
            "0.5",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // The nodes are k * 0.5 deg, k = 0..=20: written as "0", "0.5", ..., "3.5", ..., "10".
    let want: Vec<String> = (0..=20).map(|k| format!("{}", k as f64 * 0.5)).collect();
    let csv = std::fs::read_to_string(&table).unwrap();
    let mut rows = csv.lines().filter(|l| !l.starts_with('#')).skip(1);
    let seen: Vec<(String, String)> = rows
        .by_ref()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].to_string(), f[1].to_string())
        })
        .collect();
    assert_eq!(seen.len(), 21 * 21);
    for (p, t) in &seen {
        assert!(want.contains(p) && want.contains(t), "{p}, {t}");
    }
    assert!(!csv.contains("3.4999999"), "float noise in the CSV");
    let side = json(&table.with_extension("json"));
    for key in ["psi_deg", "theta_deg"] {
        let v: Vec<f64> = side["grid"][key]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let exact: Vec<f64> = (0..=20).map(|k| k as f64 * 0.5).collect();
        assert_eq!(v, exact, "{key}");
    }
    let h = std::fs::read_to_string(table.with_extension("h")).unwrap();
    let psi = h
        .lines()
        .find(|l| l.contains("dockcal_psi_deg[DOCKCAL_N_PSI] ="))
        .unwrap();
    assert!(psi.contains(", 3.5, ") && !psi.contains("3.4999"), "{psi}");
    // The decimal coordinates read back as the same table.
    let o = dockcal(&root(), &["check-table", table.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn the_phi_table_is_one_set_with_its_table() {
    let tmp = tempfile::tempdir().unwrap();
    let cal = root().join("tests/data/calibration.json");
    // No margin: the joint range is the envelope, so the phi table does the phi work.
    let problem = write_problem(tmp.path(), "p.toml", |t| {
        t.replace("[-0.5, 10.5]", "[0.0, 10.0]")
    });
    let run = |dir: &str| {
        let table = tmp.path().join(dir).join("t.csv");
        let o = dockcal(
            &root(),
            &[
                "compensate",
                cal.to_str().unwrap(),
                "--problem",
                problem.to_str().unwrap(),
                "--out",
                table.to_str().unwrap(),
                "--c-header",
                "--grid-spacing-deg",
                "2.0",
            ],
        );
        assert!(o.status.success(), "{}", stderr(&o));
        table
    };
    let (a, b) = (run("a"), run("b"));
    let phi = a.with_extension("phi.csv");
    let text = std::fs::read_to_string(&phi).unwrap();
    assert!(text.lines().any(|l| l == "phi_deg,dphi_deg"), "{text}");
    let side = json(&a.with_extension("json"));
    assert_eq!(side["phi_table"]["file"], "t.phi.csv");
    assert_eq!(side["phi_table"]["sha256"].as_str().unwrap().len(), 64);
    assert!(side["phi_table"]["interpolation"]
        .as_str()
        .unwrap()
        .contains("linear in phi"));
    let h = std::fs::read_to_string(a.with_extension("h")).unwrap();
    assert!(h.contains("dockcal_phi_offset_deg") && h.contains("DOCKCAL_N_PHI"));
    let o = dockcal(&root(), &["check-table", a.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("phi table"), "{}", stdout(&o));
    // A phi table from another run: refused, naming both.
    std::fs::copy(b.with_extension("phi.csv"), &phi).unwrap();
    let o = dockcal(&root(), &["check-table", a.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("t.phi.csv carries run id") && stderr(&o).contains("not one set"),
        "{}",
        stderr(&o)
    );
    // The same run's phi table, edited: the sidecar's hash refuses it.
    let edited = text.replacen("\n10,", "\n10,1", 1);
    assert_ne!(edited, text);
    std::fs::write(&phi, edited).unwrap();
    let o = dockcal(&root(), &["check-table", a.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("SHA-256"), "{}", stderr(&o));
    // Missing: the set is incomplete, for check-table and verify alike.
    std::fs::remove_file(&phi).unwrap();
    let o = dockcal(&root(), &["check-table", a.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("t.phi.csv is missing"),
        "{}",
        stderr(&o)
    );
    let o = dockcal(
        &root(),
        &[
            "verify",
            "--table",
            a.to_str().unwrap(),
            "--calibration",
            cal.to_str().unwrap(),
            "--problem",
            problem.to_str().unwrap(),
            "--out",
            tmp.path().join("v").to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("t.phi.csv is missing"),
        "{}",
        stderr(&o)
    );
}
