//! End-to-end tests of how the real binary writes its files: nothing written
//! on bad input, never over an input or another output, never over a
//! non-regular file, multi-file sets all or none with one run id, and no
//! temporaries left by errors, signals or a killed run.

use crate::common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn problem() -> String {
    root().join("problems/paper-rig.toml").display().to_string()
}

/// A scratch folder holding the sample log as `L.csv` and its calibration as `C.json`.
fn scratch() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("L.csv");
    std::fs::copy(root().join("data/sample-rig-log.csv"), &log).unwrap();
    let cal = tmp.path().join("C.json");
    let o = dockcal(tmp.path(), &["calibrate", "L.csv", "--out", "C.json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    (tmp, log, cal)
}

/// `dockcal compensate C.json` on a coarse grid (fast), with `extra` arguments.
fn compensate(dir: &Path, extra: &[&str]) -> Output {
    let p = problem();
    let mut args = vec![
        "compensate",
        "C.json",
        "--problem",
        &p,
        "--grid-spacing-deg",
        "2",
    ];
    args.extend(extra);
    dockcal(dir, &args)
}

/// Every entry of a folder (files, folders, temporaries), sorted.
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn no_temporaries(dir: &Path) {
    let temps: Vec<_> = walk(dir)
        .into_iter()
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            name.starts_with('.') && name.contains(".tmp")
        })
        .collect();
    assert!(temps.is_empty(), "temporaries left: {temps:?}");
}

// ---- item 5: exit 2 means nothing written ---------------------------------

#[test]
fn a_refused_companion_stops_the_run_before_anything_is_written() {
    let (tmp, _, _) = scratch();
    // The sidecar's place is taken by a folder: the table must not be written either.
    std::fs::create_dir_all(tmp.path().join("o/t.json")).unwrap();
    let o = compensate(tmp.path(), &["--out", "o/t.csv"]);
    assert_fails(&o, 2, &["o/t.json", "is a folder"], &tmp.path().join("o"));
    // Checked before any work: nothing of the compensation was printed.
    assert!(!stdout(&o).contains("compensation ("), "{}", stdout(&o));
    // The same for the C header.
    std::fs::create_dir_all(tmp.path().join("p/t.h")).unwrap();
    let o = compensate(tmp.path(), &["--out", "p/t.csv", "--c-header"]);
    assert_fails(&o, 2, &["p/t.h", "is a folder"], &tmp.path().join("p"));
}

#[test]
fn run_checks_every_setting_before_it_calibrates() {
    let (tmp, _, _) = scratch();
    let p = problem();
    let o = dockcal(
        tmp.path(),
        &[
            "run",
            "L.csv",
            "--problem",
            &p,
            "--out",
            "r",
            "--grid-spacing-deg=0",
        ],
    );
    assert_fails(&o, 2, &["grid_spacing_deg"], &tmp.path().join("r"));
    assert!(!stdout(&o).contains("== calibrate"), "{}", stdout(&o));
    // A folder where the heatmaps go: not even calibration.json is written.
    std::fs::create_dir_all(tmp.path().join("r/verify_heatmaps.svg")).unwrap();
    let o = dockcal(tmp.path(), &["run", "L.csv", "--problem", &p, "--out", "r"]);
    assert_fails(
        &o,
        2,
        &["verify_heatmaps.svg", "folder"],
        &tmp.path().join("r"),
    );
    assert!(!stdout(&o).contains("== calibrate"));
}

#[test]
fn simulate_verify_and_errors_write_nothing_when_one_target_is_refused() {
    let (tmp, _, _) = scratch();
    let p = problem();
    let o = compensate(tmp.path(), &["--out", "t.csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = tmp.path().join("o");
    std::fs::create_dir_all(out.join("truth.json")).unwrap();
    let o = dockcal(
        tmp.path(),
        &[
            "simulate",
            "--problem",
            &p,
            "--out",
            "o/s.csv",
            "--truth-out",
            "o/truth.json",
        ],
    );
    assert_fails(&o, 2, &["o/truth.json", "folder"], &out);
    std::fs::create_dir_all(out.join("verify_heatmaps.svg")).unwrap();
    let o = dockcal(
        tmp.path(),
        &[
            "verify",
            "--table",
            "t.csv",
            "--calibration",
            "C.json",
            "--problem",
            &p,
            "--out",
            "o",
        ],
    );
    assert_fails(&o, 2, &["verify_heatmaps.svg", "folder"], &out);
    assert!(!stdout(&o).contains("verification on"), "{}", stdout(&o));
    std::fs::create_dir_all(out.join("worst_case_sweep.svg")).unwrap();
    let o = dockcal(tmp.path(), &["errors", "--problem", &p, "--out", "o"]);
    assert_fails(&o, 2, &["worst_case_sweep.svg", "folder"], &out);
    // A folder where dynamics' table2.csv goes: refused before the 24 captures run.
    std::fs::create_dir_all(out.join("dynamics/table2.csv")).unwrap();
    let o = dockcal(tmp.path(), &["dynamics", "--problem", &p, "--out", "o"]);
    assert_fails(&o, 2, &["table2.csv", "folder"], &out);
    assert!(!stdout(&o).contains("kinematic errors after capture"));
}

// ---- item 5: one run id over the table, sidecar and header ----------------

fn run_id_of(csv: &Path) -> String {
    let text = std::fs::read_to_string(csv).unwrap();
    let line = text.lines().find(|l| l.starts_with("# run_id:")).unwrap();
    line["# run_id:".len()..].trim().to_string()
}

/// Two whole sets from two runs, `a/t.*` and `b/t.*`.
fn two_sets() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let (tmp, _, _) = scratch();
    for d in ["a", "b"] {
        let o = compensate(tmp.path(), &["--out", &format!("{d}/t.csv"), "--c-header"]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    (tmp, a, b)
}

fn check(dir: &Path, table: &Path) -> Output {
    dockcal(dir, &["check-table", s(table)])
}

#[test]
fn table_sidecar_and_header_carry_one_run_id() {
    let (tmp, a, b) = two_sets();
    let (ia, ib) = (run_id_of(&a.join("t.csv")), run_id_of(&b.join("t.csv")));
    assert_ne!(ia, ib);
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("t.json")).unwrap()).unwrap();
    assert_eq!(side["run_id"], ia.as_str());
    let h = std::fs::read_to_string(a.join("t.h")).unwrap();
    assert!(
        h.contains(&format!("#define DOCKCAL_RUN_ID \"{ia}\"")),
        "{h}"
    );
    let o = check(tmp.path(), &a.join("t.csv"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("sidecar agrees"), "{}", stdout(&o));
}

#[test]
fn check_table_refuses_a_set_mixed_by_a_kill_between_renames() {
    // The renames go sidecar, header, table: a kill between them leaves the
    // old table with a new sidecar (or header), or the new table alone.
    let (tmp, a, b) = two_sets();
    let mixed = tmp.path().join("m");
    type Case<'a> = (&'a str, &'a [(&'a Path, &'a str)], &'a str);
    let cases: [Case; 4] = [
        (
            "new table, old sidecar and header",
            &[(&b, "t.csv"), (&a, "t.json"), (&a, "t.h")],
            "not one set",
        ),
        (
            "old table, new sidecar",
            &[(&a, "t.csv"), (&b, "t.json"), (&a, "t.h")],
            "not one set",
        ),
        (
            "old table and sidecar, new header",
            &[(&a, "t.csv"), (&a, "t.json"), (&b, "t.h")],
            "t.h carries run id",
        ),
        (
            "table without its sidecar",
            &[(&a, "t.csv"), (&a, "t.h")],
            "t.json is missing",
        ),
    ];
    for (what, files, needle) in cases {
        let _ = std::fs::remove_dir_all(&mixed);
        std::fs::create_dir_all(&mixed).unwrap();
        for (dir, f) in files {
            std::fs::copy(dir.join(f), mixed.join(f)).unwrap();
        }
        let o = check(tmp.path(), &mixed.join("t.csv"));
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert!(
            err.contains(needle) && err.contains("run_id"),
            "{what}: {err}"
        );
        assert!(
            err.contains("t.csv:2"),
            "{what}: names the table's run_id line: {err}"
        );
    }
    // Tables and sidecars from before run ids still check.
    std::fs::remove_dir_all(&mixed).unwrap();
    std::fs::create_dir_all(&mixed).unwrap();
    let csv = std::fs::read_to_string(a.join("t.csv")).unwrap();
    let old: String = csv
        .lines()
        .filter(|l| !l.starts_with("# run_"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(mixed.join("t.csv"), old).unwrap();
    let mut side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("t.json")).unwrap()).unwrap();
    side.as_object_mut().unwrap().remove("run_id");
    // Nor a phi table: those came after run ids.
    side.as_object_mut().unwrap().remove("phi_table");
    std::fs::write(mixed.join("t.json"), side.to_string()).unwrap();
    let o = check(tmp.path(), &mixed.join("t.csv"));
    assert!(o.status.success(), "{}", stderr(&o));
}

// ---- item 6: never over an input, another output or a non-regular file ----

#[test]
fn outputs_never_replace_inputs() {
    let (tmp, log, cal) = scratch();
    let (log0, cal0) = (std::fs::read(&log).unwrap(), std::fs::read(&cal).unwrap());
    let p = problem();
    std::fs::hard_link(&log, tmp.path().join("hard.csv")).unwrap();
    std::fs::create_dir(tmp.path().join("sub")).unwrap();
    std::fs::copy(&log, tmp.path().join("calibration.json")).unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["calibrate", "L.csv", "--out", "L.csv"],
            "the input L.csv",
        ),
        (
            vec!["calibrate", "L.csv", "--out", "sub/../L.csv"],
            "the input L.csv",
        ),
        (
            vec!["calibrate", "L.csv", "--out", "hard.csv"],
            "the input L.csv",
        ),
        (
            vec!["compensate", "C.json", "--problem", &p, "--out", "C.json"],
            "the input C.json",
        ),
        (
            vec!["compensate", "C.json", "--problem", &p, "--out", "C.csv"],
            "the input C.json",
        ),
        (
            vec!["run", "calibration.json", "--problem", &p, "--out", "."],
            "the input calibration.json",
        ),
    ];
    for (args, needle) in cases {
        let o = dockcal(tmp.path(), &args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(std::fs::read(&log).unwrap(), log0, "{args:?}");
        assert_eq!(std::fs::read(&cal).unwrap(), cal0, "{args:?}");
    }
    // The log on standard input, the output the same file.
    let o = Command::new(env!("CARGO_BIN_EXE_dockcal"))
        .args(["calibrate", "/dev/stdin", "--out", "L.csv"])
        .current_dir(tmp.path())
        .stdin(std::fs::File::open(&log).unwrap())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(std::fs::read(&log).unwrap(), log0);
    no_temporaries(tmp.path());
}

#[test]
fn outputs_never_replace_each_other() {
    let (tmp, _, _) = scratch();
    let p = problem();
    let o = dockcal(
        tmp.path(),
        &[
            "simulate",
            "--problem",
            &p,
            "--out",
            "s.csv",
            "--truth-out",
            "s.csv",
        ],
    );
    assert_fails(&o, 2, &["s.csv", "twice"], &tmp.path().join("none"));
    assert!(!tmp.path().join("s.csv").exists());
    // `--out t.json`: the sidecar would replace the table.
    let o = compensate(tmp.path(), &["--out", "t.json"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("t.json") && !tmp.path().join("t.json").exists());
    assert_eq!(entries(tmp.path()), ["C.json", "L.csv"]);
}

#[cfg(unix)]
#[test]
fn non_regular_targets_are_never_replaced() {
    let (tmp, _, _) = scratch();
    let d = tmp.path();
    std::fs::write(d.join("kept.json"), "kept").unwrap();
    std::os::unix::fs::symlink(d.join("kept.json"), d.join("link.json")).unwrap();
    let fifo = d.join("fifo.json");
    let made_fifo = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success());
    let mut cases = vec![
        ("link.json", "symbolic link"),
        ("/dev/null", "character device"),
    ];
    if made_fifo {
        cases.push(("fifo.json", "FIFO"));
    }
    for (out, kind) in cases {
        // A FIFO with no reader would block a writer: the refusal must come first.
        let o = dockcal(d, &["calibrate", "L.csv", "--out", out]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{out}: {err}");
        assert!(err.contains(kind) && err.contains(out), "{out}: {err}");
    }
    assert_eq!(
        std::fs::read_to_string(d.join("kept.json")).unwrap(),
        "kept"
    );
    assert!(std::fs::symlink_metadata(d.join("link.json"))
        .unwrap()
        .file_type()
        .is_symlink());
    use std::os::unix::fs::FileTypeExt;
    let null = std::fs::symlink_metadata("/dev/null").unwrap().file_type();
    assert!(null.is_char_device(), "/dev/null is still a device");
    if made_fifo {
        assert!(std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo());
    }
    no_temporaries(d);
}

#[test]
fn a_250_character_out_name_is_written_and_checks() {
    let (tmp, _, _) = scratch();
    let name = format!("{}.csv", "t".repeat(246));
    assert_eq!(name.len(), 250);
    let o = compensate(tmp.path(), &["--out", &name, "--c-header"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = check(tmp.path(), &tmp.path().join(&name));
    assert!(o.status.success(), "{}", stderr(&o));
    no_temporaries(tmp.path());
    // A name the file system cannot hold is bad input, said at once.
    let o = compensate(tmp.path(), &["--out", &format!("{}.csv", "t".repeat(300))]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("bytes"), "{}", stderr(&o));
}

// ---- item 7: temporaries on errors, signals and kills ---------------------

/// Starts a compensation with a fine grid (seconds of work) and sends `signal` after a moment.
#[cfg(unix)]
fn kill_compensation(dir: &Path, signal: &str) -> std::process::ExitStatus {
    let p = problem();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockcal"))
        .args([
            "compensate",
            "C.json",
            "--problem",
            &p,
            "--out",
            "k/t.csv",
            "--c-header",
        ])
        .args(["--grid-spacing-deg", "0.2"])
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(700));
    let ok = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    child.wait().unwrap()
}

#[cfg(unix)]
#[test]
fn sigterm_sigint_and_sigkill_leave_nothing_behind() {
    let (tmp, _, _) = scratch();
    for (sig, code) in [("TERM", Some(143)), ("INT", Some(130)), ("KILL", None)] {
        let status = kill_compensation(tmp.path(), sig);
        assert_eq!(status.code(), code, "SIG{sig}: {status:?}");
        let left = walk(&tmp.path().join("k"));
        assert!(left.is_empty(), "SIG{sig} left {left:?}");
    }
    // A later run writes a whole set that checks.
    let o = compensate(tmp.path(), &["--out", "k/t.csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(check(tmp.path(), &tmp.path().join("k/t.csv"))
        .status
        .success());
    no_temporaries(tmp.path());
}

#[test]
fn a_killed_runs_temporaries_are_removed_by_the_next_run() {
    let (tmp, _, _) = scratch();
    // What SIGKILL during a commit leaves: `.NAME.tmpPID` files of a dead process.
    let mut child = Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    let o_dir = tmp.path().join("o");
    std::fs::create_dir(&o_dir).unwrap();
    let stale = [
        o_dir.join(format!(".t.csv.tmp{dead}")),
        o_dir.join(format!(".t.json.tmp{dead}.1")),
    ];
    for f in &stale {
        std::fs::write(f, "half a file").unwrap();
    }
    std::fs::write(o_dir.join(".unrelated.tmp1"), "not ours").unwrap();
    let o = compensate(tmp.path(), &["--out", "o/t.csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    if Path::new("/proc/self").exists() && !Path::new(&format!("/proc/{dead}")).exists() {
        for f in &stale {
            assert!(!f.exists(), "{f:?} left");
        }
        assert!(err.contains("interrupted run"), "{err}");
    } else {
        assert!(err.contains("temporary"), "reported: {err}");
    }
    assert!(o_dir.join(".unrelated.tmp1").exists());
}
