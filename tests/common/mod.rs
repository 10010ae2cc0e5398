//! Helpers shared by the end-to-end tests: run the real binary, in a scratch folder.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The project's root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `dockcal` with `args` in folder `cwd`.
pub fn dockcal(cwd: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dockcal"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("the dockcal binary runs")
}

/// stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// stdout as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Asserts a run failed with `code`, its stderr holding every one of `needles`, and `dir` holds no files.
pub fn assert_fails(o: &Output, code: i32, needles: &[&str], dir: &Path) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(code), "stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    let left: Vec<_> = walk(dir);
    assert!(left.is_empty(), "files were written: {left:?}");
}

/// Every file below `dir` (none if it does not exist).
pub fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(walk(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}

/// The paper-rig problem file's text.
pub fn paper_problem() -> String {
    std::fs::read_to_string(root().join("problems/paper-rig.toml")).unwrap()
}

/// Writes a copy of the paper-rig problem, edited by `edit`, into `dir`, with the
/// paper table paths made absolute. Returns its path.
pub fn write_problem(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let r = root();
    let text = paper_problem().replace("../data/paper/", &format!("{}/data/paper/", r.display()));
    let p = dir.join(name);
    std::fs::write(&p, edit(text)).unwrap();
    p
}

/// Runs `dockcal` with `args` in `cwd`, asserts it succeeded, and returns its stdout.
pub fn run_ok(cwd: &Path, args: &[&str]) -> String {
    let o = dockcal(cwd, args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    stdout(&o)
}

/// [`write_problem`] of the paper rig under `reference = "instrument"` (the mount
/// terms then compensated, by the 3-D table).
pub fn instrument_problem(dir: &Path, name: &str) -> PathBuf {
    write_problem(dir, name, |t| {
        let edited = t.replace(
            "name = \"paper-rig\"\n",
            "name = \"paper-rig\"\nreference = \"instrument\"\n",
        );
        assert_ne!(edited, t, "the paper-rig problem names itself");
        edited
    })
}
