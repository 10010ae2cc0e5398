//! End-to-end tests of `dockcal run` on the real binary: defaults that work in any folder,
//! the output folder as one set, the files it lists.

use crate::common;
use common::*;
use dockcal::report::RunRecord;
use std::path::Path;

fn record(dir: &Path) -> RunRecord {
    let text = std::fs::read_to_string(dir.join("run.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The SHA-256 of a file by the system's `sha256sum` (coreutils), independent of dockcal's.
fn sha256sum(p: &Path) -> String {
    let o = std::process::Command::new("sha256sum")
        .arg(p)
        .output()
        .expect("sha256sum (coreutils) runs");
    assert!(o.status.success());
    String::from_utf8_lossy(&o.stdout)
        .split_whitespace()
        .next()
        .unwrap()
        .to_string()
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = walk(dir)
        .iter()
        .map(|p| p.strip_prefix(dir).unwrap().display().to_string())
        .collect();
    v.sort();
    v
}

#[test]
fn run_works_in_an_empty_folder_on_the_built_in_problem_and_sample() {
    let tmp = tempfile::tempdir().unwrap();
    let o = dockcal(tmp.path(), &["run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = tmp.path().join("out");
    let r = record(&out);
    // Every file in the folder is listed, and every listed file is there.
    let mut listed: Vec<String> = r
        .files
        .iter()
        .map(|f| f.strip_prefix("out/").unwrap().to_string())
        .collect();
    listed.sort();
    assert_eq!(names(&out), listed);
    for f in [
        "calibration.json",
        "compensation.csv",
        "compensation.json",
        "verify.json",
        "verify_heatmaps.svg",
        "residuals.svg",
        "report.html",
        "run.json",
    ] {
        assert!(listed.iter().any(|l| l == f), "{f} not in {listed:?}");
        assert!(stdout(&o).contains(&format!("out/{f}")), "{f} not listed");
    }
    assert_eq!(r.files.last().map(String::as_str), Some("out/run.json"));
    // The inputs are the built-in copies of the repository's files, hashed.
    assert_eq!(r.log.path, "builtin:data/sample-rig-log.csv");
    assert_eq!(
        r.log.sha256.as_deref(),
        Some(sha256sum(&root().join("data/sample-rig-log.csv")).as_str())
    );
    assert_eq!(
        r.problem.sha256.as_deref(),
        Some(sha256sum(&root().join("problems/paper-rig.toml")).as_str())
    );
    // run.json reads back as it was written.
    let again = serde_json::to_string_pretty(&r).unwrap();
    assert_eq!(serde_json::from_str::<RunRecord>(&again).unwrap(), r);
    // One run id: time to the second and an 8-digit hash, in run.json, the table, its
    // sidecar and the report.
    let id = &r.run_id;
    assert!(
        id.len() == 25 && id.as_bytes()[8] == b'T' && id.as_bytes()[15] == b'Z',
        "{id}"
    );
    assert!(id[17..].chars().all(|c| c.is_ascii_hexdigit()), "{id}");
    let table = std::fs::read_to_string(out.join("compensation.csv")).unwrap();
    assert!(table.contains(&format!("# run_id: {id}")));
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("compensation.json")).unwrap())
            .unwrap();
    assert_eq!(side["run_id"], id.as_str());
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains(id.as_str()));
    // verify.json is a verify report, with the bounds the sidecar carries.
    let v: dockcal::io::sidecar::VerifyReport =
        serde_json::from_str(&std::fs::read_to_string(out.join("verify.json")).unwrap()).unwrap();
    assert_eq!(
        serde_json::to_value(&v.model).unwrap(),
        side["verified"],
        "verify.json and the sidecar disagree"
    );
}

#[test]
fn paper_rig_names_the_built_in_problem_and_a_copied_file_falls_back_to_its_tables() {
    let tmp = tempfile::tempdir().unwrap();
    let o = dockcal(
        tmp.path(),
        &["simulate", "--problem", "paper-rig", "--out", "s.csv"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dockcal(tmp.path(), &["errors", "--out", "e"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // No note about the problem's tables (the erratum's note is the only one).
    assert!(!stderr(&o).contains("[paper]"), "{}", stderr(&o));
    // A copied problem file whose [paper] paths lead nowhere falls back, with a note.
    let deep = tmp.path().join("a/b");
    std::fs::create_dir_all(&deep).unwrap();
    std::fs::write(deep.join("p.toml"), paper_problem()).unwrap();
    let o = dockcal(&deep, &["errors", "--problem", "p.toml", "--out", "e"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("note: p.toml: [paper] table2 = \"../data/paper/table2.csv\"")
            && err.contains("using the built-in copy of the paper's table2.csv")
            && err.contains("table3"),
        "{err}"
    );
    // The same figures as from the repository's own tables.
    let here = std::fs::read_to_string(deep.join("e/worst_case.csv")).unwrap();
    let there = std::fs::read_to_string(tmp.path().join("e/worst_case.csv")).unwrap();
    let strip = |s: &str| -> String {
        s.lines()
            .filter(|l| !l.starts_with('#'))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&here), strip(&there));
}

/// Every file below `dir` with its bytes, by name.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = walk(dir)
        .iter()
        .map(|p| {
            let name = p.strip_prefix(dir).unwrap().display().to_string();
            (name, std::fs::read(p).unwrap())
        })
        .collect();
    v.sort();
    v
}

/// Logs `run` refuses, each with the exit code and a part of its message: the
/// previous set must stay exactly as it was after every one.
fn bad_logs() -> Vec<(&'static str, String, i32, &'static str)> {
    let head = "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n";
    let sample = std::fs::read_to_string(root().join("data/sample-rig-log.csv")).unwrap();
    let rows: Vec<&str> = sample
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .collect();
    let with = |row: &str| format!("{head}{}\n{row}\n", rows[..20].join("\n"));
    let mut radians =
        String::from("psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n");
    for i in 1..=30 {
        let x = f64::from(i) * 0.005;
        radians.push_str(&format!("{x},{x},{x},{x},{x},{x}\n"));
    }
    let mut psi0 = String::from(head);
    for i in 1..=10 {
        psi0.push_str(&format!("0,{i},0,0.001,{i}.001,0.002\n"));
    }
    vec![
        ("header-only.csv", head.to_string(), 2, "header-only.csv"),
        (
            "binary.csv",
            "\u{1}\u{2}PK\u{3}\u{0}\u{0}\u{ff}".into(),
            2,
            "binary.csv",
        ),
        (
            "one-row.csv",
            format!("{head}{}\n", rows[0]),
            2,
            "one-row.csv",
        ),
        ("nan.csv", with("1,2,3,NaN,2,3"), 2, "nan.csv:"),
        ("inf.csv", with("1,2,3,inf,2,3"), 2, "inf.csv:"),
        ("huge.csv", with("1,2,3,1e308,2,3"), 2, "1e308"),
        (
            "missing.csv",
            "psi_cmd_deg,theta_cmd_deg,yaw_deg\n1,2,3\n".into(),
            2,
            "missing column",
        ),
        ("radians.csv", radians, 2, "radians"),
        ("psi0only.csv", psi0, 3, "cannot determine"),
    ]
}

#[test]
fn a_failed_run_leaves_the_previous_set_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let o = dockcal(
        tmp.path(),
        &["run", "--c-header", "-q", "--grid-spacing-deg", "2.5"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = tmp.path().join("out");
    // Something of the user's in the folder stays, even when a run.json names it.
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let rec = std::fs::read_to_string(out.join("run.json")).unwrap();
    let rec = rec.replace("\"out/run.json\"", "\"out/run.json\", \"out/notes.txt\"");
    std::fs::write(out.join("run.json"), rec).unwrap();
    let before = snapshot(&out);
    assert!(before.iter().any(|(n, _)| n == "compensation.h"));
    for (name, text, code, needle) in bad_logs() {
        std::fs::write(tmp.path().join(name), text).unwrap();
        let o = dockcal(tmp.path(), &["run", name, "-q"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(code), "{name}: {err}");
        assert!(err.contains(needle), "{name}: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("removed"),
            "{name}: {err}"
        );
        assert_eq!(snapshot(&out), before, "{name} changed the previous set");
    }
    // Late targets are checked first too: a residual file or plot named as a folder.
    for bad in [["--residuals", "new/"], ["--plot", "new/"]] {
        let o = dockcal(
            tmp.path(),
            &[
                "calibrate",
                "psi0only.csv",
                bad[0],
                bad[1],
                "--out",
                "out/calibration.json",
            ],
        );
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(
            stderr(&o).contains("new/: expected a file name, not a folder"),
            "{}",
            stderr(&o)
        );
        assert_eq!(snapshot(&out), before);
    }
    // A run that succeeds replaces the set whole: the header it no longer writes goes
    // with the commit, and says so; the user's file stays.
    let o = dockcal(tmp.path(), &["run", "-q", "--grid-spacing-deg", "2.5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("that this run does not write are removed with the commit of this run's set: compensation.h")
            && err.contains("out/notes.txt: left in place"),
        "{err}"
    );
    let now: Vec<String> = snapshot(&out).into_iter().map(|(n, _)| n).collect();
    assert!(!now.contains(&"compensation.h".to_string()) && now.contains(&"notes.txt".to_string()));
    // Every file run.json lists is there, and every file there but the user's is listed.
    let mut listed: Vec<String> = record(&out)
        .files
        .iter()
        .map(|f| f.strip_prefix("out/").unwrap().to_string())
        .collect();
    listed.push("notes.txt".into());
    listed.sort();
    assert_eq!(now, listed);
    // A run refused before it starts (a bad setting) changes nothing either.
    let before = snapshot(&out);
    let o = dockcal(tmp.path(), &["run", "--grid-spacing-deg=0"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(snapshot(&out), before);
}

#[test]
fn targets_named_as_folders_are_refused_before_the_fit() {
    let tmp = tempfile::tempdir().unwrap();
    let log = root().join("data/sample-rig-log.csv");
    let log = log.to_str().unwrap();
    for args in [
        vec!["calibrate", log, "--out", "new/"],
        vec!["calibrate", log, "--out", "c.json", "--residuals", "new/"],
        vec!["calibrate", log, "--out", "c.json", "--plot", "new/."],
        vec!["simulate", "--out", "new/"],
        vec!["plan", "--out", "new/"],
    ] {
        let o = dockcal(tmp.path(), &args);
        assert_fails(&o, 2, &["expected a file name, not a folder"], tmp.path());
    }
}

/// Runs the binary under a pseudo-terminal (util-linux `script`), returning what it showed.
fn on_a_terminal(dir: &Path, args: &str) -> String {
    let cmd = format!("{} {args}", env!("CARGO_BIN_EXE_dockcal"));
    let o = std::process::Command::new("script")
        .args(["-qec", &cmd, "/dev/null"])
        .current_dir(dir)
        .output()
        .expect("script (util-linux) runs");
    assert!(o.status.success(), "{}", stderr(&o));
    stdout(&o)
}

#[test]
fn progress_shows_on_a_terminal_unless_quiet_and_never_in_a_pipe() {
    let tmp = tempfile::tempdir().unwrap();
    // Four of the 24 groups (with the default plot group 2,8 and 4,6): the bars are
    // the same, the captures six times fewer.
    write_problem(tmp.path(), "g4.toml", |t| {
        let edited = t.replace(
            "psi_deg = [2.0, 4.0, 6.0, 10.0]\ntheta_deg = [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]\n",
            "psi_deg = [2.0, 4.0]\ntheta_deg = [6.0, 8.0]\n",
        );
        assert_ne!(edited, t, "the paper-rig problem lists Table 1's groups");
        edited
    });
    let shown = on_a_terminal(
        tmp.path(),
        "dynamics --problem g4.toml --sensitivity --out a",
    );
    assert!(shown.contains("/4 groups"), "{shown}");
    assert!(
        shown.contains("sensitivity: rerunning the captures"),
        "{shown}"
    );
    let quiet = on_a_terminal(tmp.path(), "--quiet dynamics --problem g4.toml --out b");
    assert!(
        !quiet.contains("/4 groups") && quiet.contains("wrote"),
        "{quiet}"
    );
    // Not a terminal: no bar in stderr.
    let g4 = [
        "dynamics",
        "--problem",
        "g4.toml",
        "--out",
        "c",
        "--plot-group",
    ];
    let o = dockcal(tmp.path(), &[&g4[..], &["4,6"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("groups"), "{}", stderr(&o));
    let o = dockcal(tmp.path(), &[&g4[..], &["4", "6", "-q"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dockcal(tmp.path(), &["dynamics", "--out", "d", "--plot-group", "4"]);
    assert_fails(
        &o,
        2,
        &["--plot-group 4: expected PSI,THETA"],
        &tmp.path().join("d"),
    );
}
