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

/// Runs `dockcal` with `args` in folder `cwd`, `input` on its standard input.
pub fn dockcal_with_stdin(cwd: &Path, args: &[&str], input: &[u8]) -> Output {
    use std::io::Write;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockcal"))
        .args(args)
        .current_dir(cwd)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the dockcal binary runs");
    // A refusal before the input is read closes the pipe: not this helper's error.
    let _ = child.stdin.take().map(|mut s| s.write_all(input));
    child.wait_with_output().expect("the dockcal binary runs")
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

/// Where `x` falls among the increasing nodes `xs` (clamped to them): the cell's
/// first node and the fraction across it, for the tests' own interpolation rules.
pub fn bracket(xs: &[f64], x: f64) -> (usize, f64) {
    let x = x.clamp(xs[0], xs[xs.len() - 1]);
    let mut i = 0;
    while i + 2 < xs.len() && x > xs[i + 1] {
        i += 1;
    }
    (i, (x - xs[i]) / (xs[i + 1] - xs[i]))
}

/// Worst |Δγ|, |Δα|, |Δβ| (arcsec) of the true rig `truth` against the ideal one
/// over an `n` × `n` × `nf` grid of 0–10° in each joint (desired ψ, θ, φ in
/// degrees), commanded through `rule` or, with `None`, at the desired setpoint.
pub fn worst_on_true_rig(
    truth: &dockcal::terms::TermValues,
    (n, nf): (usize, usize),
    rule: Option<&dyn Fn([f64; 3]) -> [f64; 3]>,
) -> [f64; 3] {
    use dockcal::model::JointAngles;
    use dockcal::terms::{measured_attitude, TermValues};
    let ideal = TermValues::default();
    let mut worst = [0.0f64; 3];
    for a in 0..n {
        for b in 0..n {
            for c in 0..nf {
                let d = [
                    10.0 * a as f64 / (n - 1) as f64,
                    10.0 * b as f64 / (n - 1) as f64,
                    10.0 * c as f64 / (nf - 1) as f64,
                ];
                let cmd = rule.map_or(d, |r| r(d));
                let e =
                    measured_attitude(truth, &JointAngles::from_deg(cmd[0], cmd[1], cmd[2])).minus(
                        &measured_attitude(&ideal, &JointAngles::from_deg(d[0], d[1], d[2])),
                    );
                for k in 0..3 {
                    worst[k] = worst[k].max(e[k].abs().to_degrees() * 3600.0);
                }
            }
        }
    }
    worst
}

/// The sample log's rows with the columns `radians` (0..6, the header's order) written in
/// radians while still named `_deg`.
pub fn sample_in_units(radians: &[usize]) -> String {
    let text = std::fs::read_to_string(root().join("data/sample-rig-log.csv")).unwrap();
    let mut out = String::new();
    for l in text.lines() {
        if l.starts_with('#') || l.starts_with("psi") {
            out.push_str(l);
        } else {
            let f: Vec<String> = l
                .split(',')
                .enumerate()
                .map(|(k, v)| {
                    let x: f64 = v.parse().unwrap();
                    if radians.contains(&k) {
                        format!("{:.12}", x.to_radians())
                    } else {
                        v.to_string()
                    }
                })
                .collect();
            out.push_str(&f.join(","));
        }
        out.push('\n');
    }
    out
}

/// Headless Chromium (`/usr/bin/chromium`) with a fresh profile in `profile` and nothing
/// fetched from the network: add the page and what to do (`--dump-dom`, `--print-to-pdf=…`).
pub fn chromium(profile: &Path) -> Command {
    let mut c = Command::new("/usr/bin/chromium");
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    c
}
