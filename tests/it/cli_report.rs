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
    for k in 0..3 {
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
