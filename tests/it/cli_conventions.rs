//! The conventions a user relies on, on the real binary: units checked per column and
//! one plausibility rule, results on stdout and the rest on stderr, `--json`,
//! `--out -`, `-o`, `--version`, completions and the man page, header hints.

use crate::common::*;
use std::path::{Path, PathBuf};

fn sample() -> String {
    root().join("data/sample-rig-log.csv").display().to_string()
}

/// The sample log with its measured columns (yaw, roll, pitch) in radians, still named
/// `_deg`, the commands in degrees: the issue's log.
fn measured_in_radians(dir: &Path) -> PathBuf {
    let p = dir.join("mixed.csv");
    std::fs::write(&p, sample_in_units(&[3, 4, 5])).unwrap();
    p
}

#[test]
fn measured_radians_named_deg_are_refused_and_forced_they_write_no_calibration() {
    let tmp = tempfile::tempdir().unwrap();
    let log = measured_in_radians(tmp.path());
    let out = tmp.path().join("out");
    let cal = out.join("c.json");
    let args = [
        "calibrate",
        log.to_str().unwrap(),
        "-o",
        cal.to_str().unwrap(),
    ];
    let o = dockcal(tmp.path(), &args);
    assert_fails(
        &o,
        2,
        &[
            "mixed.csv:3: `yaw_deg,roll_deg,pitch_deg`",
            "look like radians while psi_cmd_deg, theta_cmd_deg, phi_cmd_deg do not",
            "name them yaw_rad, roll_rad, pitch_rad",
            "--force-units",
        ],
        &out,
    );
    // Forced, the fit runs, but to a rig `compensate` would refuse (δ₁ far beyond a
    // degree): exit 2 with the reason, nothing written, never exit 0.
    let mut forced = args.to_vec();
    forced.push("--force-units");
    let o = dockcal(tmp.path(), &forced);
    assert_fails(
        &o,
        2,
        &[
            "the fitted rig is implausible",
            "`compensate` would refuse it",
            "no calibration written",
            "check the units",
        ],
        &out,
    );
    // `run` on it: refused the same way, at the log.
    let o = dockcal(
        tmp.path(),
        &["run", log.to_str().unwrap(), "-o", out.to_str().unwrap()],
    );
    assert_fails(&o, 2, &["look like radians"], &out);
}

#[test]
fn the_plausibility_rule_is_the_one_compensate_applies() {
    use dockcal::compensate::{CompensateError, ErrorModel};
    use dockcal::model::{ModelKind, RigParams};
    use dockcal::rig::check_plausible;
    // The edges of the rule, each side, in both users of it.
    let cases: [(RigParams, [f64; 3], [f64; 2], bool); 6] = [
        (
            RigParams::from_arcsec(3600.0, -3600.0, 0.0, 0.0, 0.0),
            [0.0; 3],
            [0.0; 2],
            true,
        ),
        (
            RigParams::from_arcsec(3600.1, 0.0, 0.0, 0.0, 0.0),
            [0.0; 3],
            [0.0; 2],
            false,
        ),
        (RigParams::ideal(), [0.01, -0.01, 0.0], [0.0; 2], true),
        (RigParams::ideal(), [0.0, -0.982461, 0.0], [0.0; 2], false),
        (RigParams::ideal(), [0.0; 3], [0.01, -0.01], true),
        (RigParams::ideal(), [0.0; 3], [f64::NAN, 0.0], false),
    ];
    for (p, k, m, ok) in cases {
        let rule = check_plausible(&p, &k, &m);
        let comp = ErrorModel::new(p, ModelKind::Exact)
            .with_joint_scale(k)
            .with_mount(m)
            .check();
        assert_eq!(rule.is_ok(), ok, "{p:?} {k:?} {m:?}");
        assert_eq!(comp.is_ok(), ok, "{p:?} {k:?} {m:?}");
        match (rule, comp) {
            // NaN is not equal to itself: compare what they say.
            (Err(r), Err(CompensateError::Unusable(c))) => {
                assert_eq!(format!("{r:?}"), format!("{c:?}"))
            }
            (Ok(()), Ok(())) => {}
            (r, c) => panic!("{r:?} vs {c:?}"),
        }
    }
}

#[test]
fn results_go_to_stdout_and_notes_and_warnings_to_stderr() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let args = ["run", &sample(), "-o", out.to_str().unwrap(), "-q"];
    let o = dockcal(tmp.path(), &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let so = stdout(&o);
    assert!(so.contains("== calibrate") && so.contains("wrote "), "{so}");
    no_notes_or_warnings(&so);
    // `errors` has notes to tell (the paper's errata): on stderr, none on stdout.
    let o = dockcal(tmp.path(), &["errors", "--sweep-points", "11", "-o", "e"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("note: "), "{}", stderr(&o));
    assert!(stdout(&o).contains("wrote "), "{}", stdout(&o));
    no_notes_or_warnings(&stdout(&o));
    // A calibration with warnings (the sample under an instrument noise it does not
    // have): the warnings on stderr, none on stdout.
    let o = dockcal(
        tmp.path(),
        &[
            "calibrate",
            &sample(),
            "--noise-arcsec",
            "0.2",
            "-o",
            "c.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning: "), "{}", stderr(&o));
    assert!(!stdout(&o).contains("warning"), "{}", stdout(&o));
    assert!(stdout(&o).contains("parameters (arcsec"), "{}", stdout(&o));
}

/// Asserts that no line of `stdout` is a note or a warning.
fn no_notes_or_warnings(stdout: &str) {
    for l in stdout.lines() {
        let t = l.trim_start();
        assert!(
            !t.starts_with("note:") && !t.starts_with("warning:"),
            "on stdout: {l}"
        );
    }
}

/// Runs `args` under `--json` and returns the one JSON document its stdout holds.
fn json_of(cwd: &Path, args: &[&str]) -> serde_json::Value {
    let mut all = vec!["--json"];
    all.extend_from_slice(args);
    let o = dockcal(cwd, &all);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    let text = stdout(&o);
    // One document: serde_json's reader refuses trailing text.
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{args:?}: {e}: {text}"))
}

#[test]
fn json_gives_one_document_for_the_table_subcommands() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let cal = json_of(d, &["calibrate", &sample(), "-o", "c/cal.json"]);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("c/cal.json")).unwrap()).unwrap();
    assert_eq!(cal, file, "the document is the calibration written");
    let side = json_of(d, &["compensate", "c/cal.json", "-o", "t/comp.csv"]);
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("t/comp.json")).unwrap()).unwrap();
    assert_eq!(side["verified"], written["verified"]);
    assert!(side["verified"]["after"]["worst_arcsec"]["yaw"].is_f64());
    let v = json_of(
        d,
        &[
            "verify",
            "--table",
            "t/comp.csv",
            "--calibration",
            "c/cal.json",
            "-o",
            "v",
        ],
    );
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("v/verify.json")).unwrap()).unwrap();
    assert_eq!(v, written);
    let k = json_of(d, &["check-table", "t/comp.csv"]);
    assert_eq!(
        (k["valid"].as_bool(), k["sidecar_agrees"].as_bool()),
        (Some(true), Some(true))
    );
    let (a, b) = (
        k["largest_offset_deg"].as_f64().unwrap(),
        side["verified"]["max_offset_deg"].as_f64().unwrap(),
    );
    assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-12), "{a} vs {b}");
}

#[test]
fn json_gives_one_document_for_the_other_subcommands() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let s = json_of(d, &["simulate", "-o", "s/log.csv"]);
    assert!(s["n_rows"].as_u64().unwrap() > 0, "{s}");
    let e = json_of(d, &["errors", "-o", "e"]);
    assert_eq!(
        (e["command"].as_str(), e["wrote"].as_array().map(Vec::len)),
        (Some("errors"), Some(4))
    );
    let r = json_of(d, &["run", &sample(), "-o", "r"]);
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("r/run.json")).unwrap()).unwrap();
    assert_eq!(r, record);
    let rep = json_of(d, &["report", "r", "-o", "r/again.html"]);
    assert_eq!(rep["wrote"][0], "r/again.html");
    let p = json_of(d, &["plan", "-o", "p/poses.csv"]);
    assert!(p["noise_arcsec"]["pitch"].is_f64(), "{p}");
    // A failure under --json: nothing on stdout, the error on stderr, its exit code.
    let o = dockcal(d, &["--json", "calibrate", "no-such.csv"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stdout(&o).is_empty() && stderr(&o).contains("no-such.csv"));
}

#[test]
fn out_dash_writes_the_one_file_to_stdout_and_is_refused_otherwise() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let o = dockcal(d, &["calibrate", &sample(), "-o", "-"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let on_stdout: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    // The same calibration as written to a file, and the text results went to stderr.
    assert!(stderr(&o).contains("parameters (arcsec"), "{}", stderr(&o));
    run_ok(d, &["calibrate", &sample(), "--out", "c.json"]);
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("c.json")).unwrap()).unwrap();
    assert_eq!(on_stdout["parameters"], file["parameters"]);
    assert!(!d.join("-").exists());
    // Refused, before any work, where more than one file is written.
    let s = sample();
    let s = s.as_str();
    for args in [
        vec!["calibrate", s, "-o", "-", "--plot", "p.svg"],
        vec!["compensate", "c.json", "-o", "-"],
        vec!["run", s, "-o", "-"],
        vec!["errors", "-o", "-"],
        vec!["simulate", "-o", "-"],
        vec!["--json", "calibrate", s, "-o", "-"],
    ] {
        let o = dockcal(d, &args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("`-`") && stdout(&o).is_empty(),
            "{args:?}: {}",
            stderr(&o)
        );
        assert!(
            !d.join("-").exists() && !d.join("p.svg").exists(),
            "{args:?}"
        );
    }
}

#[test]
fn version_names_the_commit_and_completions_and_man_page_are_generated() {
    let tmp = tempfile::tempdir().unwrap();
    let v = run_ok(tmp.path(), &["--version"]);
    let commit = dockcal::io::provenance::GIT_COMMIT;
    assert_eq!(
        v.trim(),
        format!("dockcal {} (git {commit})", env!("CARGO_PKG_VERSION"))
    );
    let bash = run_ok(tmp.path(), &["completions", "bash"]);
    assert!(
        bash.contains("_dockcal()")
            && bash.contains("check-table")
            && bash.contains("--force-units"),
        "{bash}"
    );
    let zsh = run_ok(tmp.path(), &["completions", "zsh"]);
    assert!(zsh.starts_with("#compdef dockcal"), "{zsh}");
    let man = run_ok(tmp.path(), &["man"]);
    assert!(
        man.contains(".TH dockcal 1") && man.contains("calibrate"),
        "{man}"
    );
    let o = dockcal(tmp.path(), &["completions", "tcsh"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn semicolon_and_upper_case_logs_are_refused_with_a_hint() {
    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(sample()).unwrap();
    std::fs::write(tmp.path().join("semi.csv"), text.replace(',', ";")).unwrap();
    std::fs::write(
        tmp.path().join("upper.csv"),
        text.replace("yaw_deg,roll_deg,pitch_deg", "YAW_DEG,ROLL_DEG,PITCH_DEG"),
    )
    .unwrap();
    let out = tmp.path().join("out");
    let o = dockcal(tmp.path(), &["calibrate", "semi.csv", "-o", "out/c.json"]);
    assert_fails(
        &o,
        2,
        &["semi.csv:3:12: the header is separated by `;`"],
        &out,
    );
    let o = dockcal(tmp.path(), &["calibrate", "upper.csv", "-o", "out/c.json"]);
    assert_fails(
        &o,
        2,
        &["upper.csv:3:39: column `YAW_DEG`", "lower-case (`yaw_deg`)"],
        &out,
    );
}
