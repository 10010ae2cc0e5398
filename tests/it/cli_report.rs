//! The HTML report (`run`'s `out/report.html`, `dockcal report DIR`) on the real binary:
//! self-contained (a static check that it references nothing outside itself), with every
//! section, and, where Chromium is installed, rendered headless with the sections in the
//! rendered DOM. CI installs Chromium and sets `DOCKCAL_REQUIRE_CHROMIUM=1`, so that there
//! the render cannot be skipped.

use crate::common;
use common::*;
use std::path::Path;

const SECTIONS: [&str; 5] = [
    "calibration",
    "compensation",
    "verification",
    "inputs",
    "next",
];

/// Everything in the page that could make a browser load something: none may point outside.
fn assert_self_contained(html: &str) {
    let lower = html.to_ascii_lowercase();
    for bad in [
        "http:", "https:", "//", "src=", "<script", "<link", "<iframe", "<img", "@import", "url(",
        "file:", "ftp:",
    ] {
        assert!(!lower.contains(bad), "the report holds `{bad}`");
    }
    // Links only to places in the page itself.
    for (k, _) in lower.match_indices("href=") {
        let v = &lower[k + 5..];
        assert!(
            v.starts_with("\"#") || v.starts_with("'#"),
            "{}",
            &v[..40.min(v.len())]
        );
    }
    assert!(html.len() < 3 << 20, "{} bytes", html.len());
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn run_writes_a_self_contained_report_with_every_section() {
    let tmp = tempfile::tempdir().unwrap();
    let o = dockcal(tmp.path(), &["run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = tmp.path().join("out");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert_self_contained(&html);
    for s in SECTIONS {
        assert!(html.contains(&format!("<section id=\"{s}\">")), "{s}");
    }
    // The figures are the files' own: each estimate and its sigma, the 95 % bounds.
    let cal = json(&out.join("calibration.json"));
    for p in ["delta1", "delta2", "bias_psi", "bias_theta", "bias_phi"] {
        let v = cal["parameters"][p]["value_arcsec"].as_f64().unwrap();
        let s = cal["parameters"][p]["std_arcsec"].as_f64().unwrap();
        assert!(
            html.contains(&format!("<td>{v:.3}</td><td>{s:.3}</td>")),
            "{p} = {v} ± {s}"
        );
    }
    let ver = json(&out.join("verify.json"));
    for k in ["yaw", "roll", "pitch"] {
        let a = ver["model"]["confidence95_worst_arcsec"][k]
            .as_f64()
            .unwrap();
        assert!(html.contains(&format!("<b>{a:.3}</b>")), "bound {k} = {a}");
    }
    // Two inline figures, the inputs' hashes, what to do next.
    assert_eq!(html.matches("<svg").count(), 2);
    let run = json(&out.join("run.json"));
    assert!(html.contains(run["log"]["sha256"].as_str().unwrap()));
    assert!(html.contains("dockcal verify --table out/compensation.csv"));
    // The load step names the φ table written beside the table, with the sidecar's rules.
    let side = json(&out.join("compensation.json"));
    assert_eq!(side["phi_table"]["file"], "compensation.phi.csv");
    assert!(out.join("compensation.phi.csv").is_file());
    assert!(html.contains("its φ table <code>out/compensation.phi.csv</code>"));
    let rule = side["interpolation"].as_str().unwrap();
    assert!(html.contains(&dockcal::report::escape(rule)), "{rule}");
}

#[test]
fn report_renders_any_output_folder_and_refuses_what_is_not_one() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let log = root().join("data/sample-rig-log.csv");
    let log = log.to_str().unwrap();
    for args in [
        vec![
            "calibrate",
            log,
            "--loss",
            "huber",
            "--out",
            "o/calibration.json",
        ],
        vec![
            "compensate",
            "o/calibration.json",
            "--out",
            "o/compensation.csv",
        ],
        // The sample log was not taken with the table: the report says so.
        vec![
            "verify",
            "--table",
            "o/compensation.csv",
            "--calibration",
            "o/calibration.json",
            "--log",
            log,
            "--out",
            "o",
        ],
        vec!["report", "o"],
    ] {
        let o = dockcal(d, &args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    }
    let html = std::fs::read_to_string(d.join("o/report.html")).unwrap();
    assert_self_contained(&html);
    for s in SECTIONS {
        assert!(html.contains(&format!("<section id=\"{s}\">")), "{s}");
    }
    assert!(html.contains("Measured with the table applied (600 rows)"));
    assert!(html.contains("was the table applied"));
    assert!(html.contains("<code>run.json</code> is not in this folder"));
    assert!(!html.contains("<code>calibration.json</code> is not in this folder"));
    // Again, to another file: the same page.
    let o = dockcal(d, &["report", "o", "--out", "o/again.html"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(d.join("o/again.html")).unwrap(),
        html
    );
    // Not an output folder, not a folder, a broken file: exit 2, naming it, nothing written.
    std::fs::create_dir(d.join("empty")).unwrap();
    let o = dockcal(d, &["report", "empty"]);
    assert_fails(&o, 2, &["empty", "not an output folder"], &d.join("empty"));
    let o = dockcal(d, &["report", "nowhere"]);
    assert_fails(&o, 2, &["nowhere", "not a folder"], &d.join("nowhere"));
    std::fs::create_dir(d.join("bad")).unwrap();
    std::fs::write(d.join("bad/verify.json"), "{\n  \"model\": ,\n}").unwrap();
    let o = dockcal(d, &["report", "bad"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("bad/verify.json:2:"), "{}", stderr(&o));
    assert!(!d.join("bad/report.html").exists());
}

/// SHA-256 of a file's bytes, as lowercase hex.
fn sha256_of(p: &Path) -> String {
    use sha2::Digest;
    let d = sha2::Sha256::digest(std::fs::read(p).unwrap());
    d.iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn a_step_by_step_folder_is_traced_by_its_files_own_provenance() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let log = root().join("data/sample-rig-log.csv");
    let log = log.to_str().unwrap();
    let problem = root().join("problems/paper-rig.toml");
    let problem = problem.to_str().unwrap();
    for args in [
        vec![
            "calibrate",
            log,
            "--problem",
            problem,
            "--out",
            "s/calibration.json",
        ],
        vec![
            "compensate",
            "s/calibration.json",
            "--out",
            "s/compensation.csv",
            "--problem",
            problem,
        ],
        vec![
            "verify",
            "--table",
            "s/compensation.csv",
            "--calibration",
            "s/calibration.json",
            "--problem",
            problem,
            "--out",
            "s",
        ],
        vec!["report", "s"],
    ] {
        let o = dockcal(d, &args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    }
    let s = d.join("s");
    // Every JSON the steps wrote reads back into its type through io.
    let cal = dockcal::io::results::CalibrationFile::read(&s.join("calibration.json")).unwrap();
    let ver = dockcal::io::results::VerifyFile::read(&s.join("verify.json")).unwrap();
    dockcal::io::table::read_sidecar(&s.join("compensation.json")).unwrap();
    let (cp, vp) = (cal.provenance.unwrap(), ver.provenance.unwrap());
    // The hashes are those of the files' bytes, computed here.
    let log_sha = sha256_of(Path::new(log));
    assert_eq!(
        cp.log.as_ref().unwrap().sha256.as_deref(),
        Some(log_sha.as_str())
    );
    assert_eq!(
        cp.problem.unwrap().sha256,
        Some(sha256_of(Path::new(problem)))
    );
    assert!(
        cp.command.starts_with("dockcal calibrate "),
        "{}",
        cp.command
    );
    // verify.json traces the table and the calibration it read, and through the
    // calibration the log.
    assert_eq!(vp.log, cp.log);
    assert_eq!(
        vp.calibration.unwrap().sha256,
        Some(sha256_of(&s.join("calibration.json")))
    );
    assert_eq!(
        vp.table.unwrap().sha256,
        Some(sha256_of(&s.join("compensation.csv")))
    );
    assert!(vp.measured_log.is_none());
    let table_id = dockcal::io::table::RunStamp::parse(
        &std::fs::read_to_string(s.join("compensation.csv")).unwrap(),
    )
    .run_id;
    assert_ne!(
        table_id.map(|t| t.0),
        Some(vp.run_id.clone()),
        "verify is a run of its own"
    );
    let commit = &cp.git_commit;
    assert!(commit == "unknown" || commit.len() == 40, "{commit}");
    // The page shows them: no run.json here, but the inputs are traced.
    let html = std::fs::read_to_string(s.join("report.html")).unwrap();
    assert!(html.contains("The result files record their own inputs"));
    assert!(html.contains(&log_sha), "the log's hash");
    assert!(html.contains(&format!("run <code>{}</code>", cp.run_id)));
    assert!(html.contains(&format!("commit <code>{commit}</code>")));
    // The verification's point counts are the file's (typed: never a "–" for a renamed key).
    let pts = ver.report.model.points;
    assert!(html.contains(&format!("exact model on {} × {} points", pts[0], pts[1])));
}

#[test]
fn report_refuses_a_json_of_the_wrong_shape_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let o = dockcal(d, &["run", "--out", "r"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Valid JSON, not the file it should be: each is refused with exit 2, naming it and
    // its line, and no report is written.
    for (file, from, to, line) in [
        (
            "verify.json",
            "\"model\": {",
            "\"model\": \"x\", \"was\": {",
            4,
        ),
        ("calibration.json", "\"n_rows\": ", "\"n_rows\": -", 0),
        (
            "compensation.json",
            "\"table\": ",
            "\"table\": 7, \"was\": ",
            0,
        ),
        (
            "calibration.json",
            "\"provenance\": {",
            "\"provenance\": 3, \"was\": {",
            0,
        ),
    ] {
        let bad = d.join(format!("bad-{file}"));
        let _ = std::fs::remove_dir_all(&bad);
        std::fs::create_dir(&bad).unwrap();
        for f in ["calibration.json", "compensation.json", "verify.json"] {
            std::fs::copy(d.join("r").join(f), bad.join(f)).unwrap();
        }
        let text = std::fs::read_to_string(bad.join(file)).unwrap();
        assert!(text.contains(from), "{file}: {from}");
        std::fs::write(bad.join(file), text.replacen(from, to, 1)).unwrap();
        let o = dockcal(d, &["report", bad.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{file}: {}", stderr(&o));
        let named = format!("{}:", bad.join(file).display());
        assert!(stderr(&o).contains(&named), "{file}: {}", stderr(&o));
        if line > 0 {
            assert!(
                stderr(&o).contains(&format!("{named}{line}:")),
                "{}",
                stderr(&o)
            );
        }
        assert!(!bad.join("report.html").exists(), "{file}");
    }
}

#[test]
fn the_report_renders_in_headless_chromium() {
    let chromium = Path::new("/usr/bin/chromium");
    if !chromium.exists() {
        assert!(
            std::env::var("DOCKCAL_REQUIRE_CHROMIUM").as_deref() != Ok("1"),
            "DOCKCAL_REQUIRE_CHROMIUM=1 but /usr/bin/chromium is missing (apt-get install chromium)"
        );
        eprintln!("skipped: /usr/bin/chromium is not installed");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let o = dockcal(tmp.path(), &["run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let page = tmp.path().join("out/report.html");
    let profile = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg("--dump-dom")
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("chromium runs");
    assert!(o.status.success(), "{}", stderr(&o));
    let dom = stdout(&o);
    for s in SECTIONS {
        assert!(
            dom.contains(&format!("<section id=\"{s}\">")),
            "{s} not rendered"
        );
    }
    for text in [
        "Expected on the real rig",
        "Correlations of the estimates",
        "What to do next",
    ] {
        assert!(dom.contains(text), "{text} not rendered");
    }
    // Both figures made it into the DOM as SVG elements.
    assert_eq!(dom.matches("<svg").count(), 2);
}

#[test]
fn the_report_of_a_long_log_stays_small() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let o = dockcal(
        d,
        &[
            "simulate",
            "--poses",
            "random",
            "--random-poses",
            "20000",
            "--out",
            "long.csv",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dockcal(d, &["run", "long.csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let svg = std::fs::metadata(d.join("out/residuals.svg"))
        .unwrap()
        .len();
    let html = std::fs::read_to_string(d.join("out/report.html")).unwrap();
    assert!(
        svg > 3 << 20,
        "residuals.svg is {svg} bytes: the case is not tested"
    );
    assert_self_contained(&html);
    assert!(html.contains("every 20th row drawn, and every outlier"));
    // `report` over the folder cannot redraw the plot: it names it instead of inlining it.
    let o = dockcal(d, &["report", "out", "--out", "again.html"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let again = std::fs::read_to_string(d.join("again.html")).unwrap();
    assert_self_contained(&again);
    assert!(again.contains("<code>residuals.svg</code>") && again.contains("too large to inline"));
}
