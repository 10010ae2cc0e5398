//! The HTML report (`run`'s `out/report.html`, `dockcal report DIR`) on the real binary:
//! self-contained (a static check that it references nothing outside itself), with every
//! section, and, where Chromium is installed, rendered headless with the sections in the
//! rendered DOM. CI installs Chromium and sets `DOCKCAL_REQUIRE_CHROMIUM=1`, so that there
//! the render cannot be skipped. Tests of refusals, provenance and replaced files run at
//! `--grid-spacing-deg 2.5` (for speed); those of the sample report's content and size keep
//! the default grid.

use crate::common;
use common::*;
use std::path::Path;

const SECTIONS: [&str; 6] = [
    "calibration",
    "compensation",
    "verification",
    "certificate",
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
            "--grid-spacing-deg",
            "2.5",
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
            "--grid-spacing-deg",
            "2.5",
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
    let o = dockcal(d, &["run", "--out", "r", "--grid-spacing-deg", "2.5"]);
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
    let o = common::chromium(profile.path())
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
    assert_no_blanks(&dom);
    // Titled by the rig (the problem file's name), not the folder.
    assert!(dom.contains("<title>paper-rig · dockcal report</title>"));
}

/// The text of every element `tag` (`<tag …>text</tag>`), inner tags removed, trimmed.
fn texts_of(dom: &str, tag: &str) -> Vec<String> {
    let (open, close) = (format!("<{tag}"), format!("</{tag}>"));
    let mut out = Vec::new();
    let mut rest = dom;
    while let Some(k) = rest.find(&open) {
        let after = &rest[k + open.len()..];
        // `<th` is not `<thead`: the name must end there.
        if !after.starts_with(['>', ' ']) {
            rest = after;
            continue;
        }
        let start = after.find('>').unwrap() + 1;
        let end = after
            .find(&close)
            .unwrap_or_else(|| panic!("an unclosed <{tag}>"));
        let mut text = String::new();
        let mut in_tag = false;
        for c in after[start..end].chars() {
            match c {
                '<' => in_tag = true,
                '>' => in_tag = false,
                c if !in_tag => text.push(c),
                _ => {}
            }
        }
        out.push(text.trim().to_string());
        rest = &after[end..];
    }
    out
}

/// Every table cell and figure caption (the figures' own text included) holds a value:
/// none is empty, "–", "?" or "NaN".
fn assert_no_blanks(dom: &str) {
    let mut seen = 0;
    for tag in ["td", "th", "figcaption", "text"] {
        for t in texts_of(dom, tag) {
            seen += 1;
            assert!(!t.is_empty(), "an empty <{tag}>");
            for bad in ["–", "?", "NaN"] {
                assert!(!t.contains(bad), "<{tag}> holds {bad:?}: {t}");
            }
        }
    }
    // The page has tables and captioned figures: the check saw them.
    assert!(seen > 100, "{seen} cells and captions");
    assert_eq!(texts_of(dom, "figcaption").len(), 2);
}

/// The page's fonts are 11 px or larger where they are drawn: each SVG is at most as wide
/// as the page's column (1,100 px less its padding), so none is scaled down, and every
/// font size in it and in the style sheet is at least 11 px.
fn assert_fonts_at_least_11px(html: &str) {
    for (k, _) in html.match_indices("<svg") {
        let tag = &html[k..k + html[k..].find('>').unwrap()];
        let w: f64 = tag
            .split("width=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(w <= 1068.0, "an SVG {w} px wide is scaled down: {tag}");
    }
    for part in html.split("font-size").skip(1) {
        let v: String = part
            .trim_start_matches(['=', ':', '"'])
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '.')
            .collect();
        let unit = &part.trim_start_matches(['=', ':', '"'])[v.len()..];
        let px = v.parse::<f64>().unwrap_or(0.0);
        let px = if unit.starts_with("pt") {
            px * 4.0 / 3.0
        } else if unit.starts_with("em") {
            px * 16.0
        } else {
            px
        };
        assert!(px >= 11.0, "font-size {v}{}", &unit[..unit.len().min(4)]);
    }
}

#[test]
fn the_sample_report_is_small_legible_printable_and_has_no_blanks() {
    let tmp = tempfile::tempdir().unwrap();
    let o = dockcal(tmp.path(), &["run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let html = std::fs::read_to_string(tmp.path().join("out/report.html")).unwrap();
    assert!(html.len() <= 300_000, "{} bytes", html.len());
    assert_no_blanks(&html);
    assert_fonts_at_least_11px(&html);
    // The verification's point counts are verify.json's own two.
    let ver = json(&tmp.path().join("out/verify.json"));
    let pts = ver["model"]["points"].as_array().unwrap();
    assert_eq!(pts.len(), 2);
    assert!(html.contains(&format!("exact model on {} × {} points", pts[0], pts[1])));
    // The heatmaps: before and after per axis on one scale whose floor is the axis' 95 %
    // bound, which the colour bar names.
    let bound = ver["model"]["confidence95_worst_arcsec"]["yaw"]
        .as_f64()
        .unwrap();
    assert!(
        html.contains(&format!("the floor {bound:.3}″")),
        "the yaw floor {bound:.3}"
    );
    assert_eq!(html.matches("after: ").count(), 3);
    let heat = std::fs::read_to_string(tmp.path().join("out/verify_heatmaps.svg")).unwrap();
    assert_heatmaps_show_something(&heat);
    // The check itself fails on a panel of one colour whose note is gone.
    let bad = heat
        .replace("every point at or below", "-")
        .replace("nearly uniform on this scale:", "-");
    let caught = std::panic::catch_unwind(|| assert_heatmaps_show_something(&bad));
    assert!(
        caught.is_err(),
        "a panel of one colour without a note passed"
    );
    // Printed: a page per section, the command box wrapped, not cut.
    let print = &html[html.find("@media print").expect("a print style sheet")..];
    assert!(print.contains("section{break-before:page}"));
    assert!(print.contains("pre{white-space:pre-wrap"));
}

#[test]
fn a_second_run_into_the_same_folder_notes_each_replaced_file_once() {
    let tmp = tempfile::tempdir().unwrap();
    for _ in 0..2 {
        let o = dockcal(tmp.path(), &["run", "--grid-spacing-deg", "2.5"]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let run = json(&tmp.path().join("out/run.json"));
    let notes: Vec<&str> = run["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert!(
        !notes.iter().any(|n| n.contains("left in place")),
        "{notes:?}"
    );
    // Every file of the first run is written again: replaced, none removed, and no
    // note says otherwise (the φ table was once noted both "left in place" and "removed").
    assert!(
        !notes
            .iter()
            .any(|n| n.contains("removed") || n.contains("compensation.phi.csv")),
        "{notes:?}"
    );
    assert!(tmp.path().join("out/compensation.phi.csv").is_file());
    let html = std::fs::read_to_string(tmp.path().join("out/report.html")).unwrap();
    assert!(!html.contains("left in place"));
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
    // The residual plot of 20,000 rows is binned: small whatever the log's length.
    assert!(svg < 200_000, "residuals.svg is {svg} bytes");
    assert_self_contained(&html);
    assert!(html.len() <= 300_000, "{} bytes", html.len());
    assert!(html.contains("inliers binned along x"));
    // `report` over the folder inlines the same plot.
    let o = dockcal(d, &["report", "out", "--out", "again.html"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let again = std::fs::read_to_string(d.join("again.html")).unwrap();
    assert_self_contained(&again);
    assert!(again.len() <= 300_000 && again.contains("inliers binned along x"));
}

/// The bytes of every file in `dir`, by name.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = walk(dir)
        .into_iter()
        .filter(|p| !p.is_symlink())
        .map(|p| (p.display().to_string(), std::fs::read(&p).unwrap()))
        .collect();
    v.sort();
    v
}

#[test]
fn report_never_writes_over_a_file_of_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let o = dockcal(d, &["run", "--out", "r", "--grid-spacing-deg", "2.5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::write(d.join("notes.txt"), "mine\n").unwrap();
    let before = snapshot(d);
    for target in [
        "r/compensation.csv",
        "r/compensation.phi.csv",
        "r/compensation.json",
        "r/calibration.json",
        "r/verify.json",
        "r/run.json",
        "r/residuals.svg",
        "notes.txt",
    ] {
        let o = dockcal(d, &["report", "r", "--out", target]);
        assert_eq!(o.status.code(), Some(2), "{target}: {}", stderr(&o));
        assert!(stderr(&o).contains(target), "{target}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
        assert_eq!(snapshot(d), before, "--out {target} changed a file");
    }
    // An earlier report is replaced (the default), and a new file written.
    let o = dockcal(d, &["report", "r"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dockcal(d, &["report", "r", "--out", "r/copy.html"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(d.join("r/copy.html")).unwrap(),
        std::fs::read(d.join("r/report.html")).unwrap()
    );
}

#[test]
fn report_inlines_only_svg_it_can_sanitise_and_follows_no_link() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let o = dockcal(d, &["run", "--out", "r", "--grid-spacing-deg", "2.5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = d.join("r");
    let svg = std::fs::read_to_string(r.join("residuals.svg")).unwrap();
    let heat = std::fs::read_to_string(r.join("verify_heatmaps.svg")).unwrap();
    let secret = d.join("secret.txt");
    std::fs::write(&secret, "TOP-SECRET-LINE\n").unwrap();
    let cases: [(&str, &str, String); 4] = [
        (
            "residuals.svg",
            "<script",
            svg.replacen("<rect", "<script>alert(1)</script><rect", 1),
        ),
        (
            "verify_heatmaps.svg",
            "onload=",
            heat.replacen("<svg ", "<svg onload=\"alert(1)\" ", 1),
        ),
        (
            "residuals.svg",
            "file:",
            svg.replacen("<rect", "<image href=\"file:///etc/passwd\"/><rect", 1),
        ),
        (
            "verify_heatmaps.svg",
            "url(",
            heat.replacen("fill=\"#FFFFFF\"", "fill=\"url(http://example.com/x)\"", 1),
        ),
    ];
    for (file, bad, text) in cases {
        std::fs::write(r.join(file), &text).unwrap();
        let o = dockcal(d, &["report", "r", "--out", "x.html"]);
        assert!(o.status.success(), "{file} {bad}: {}", stderr(&o));
        let html = std::fs::read_to_string(d.join("x.html")).unwrap();
        assert_self_contained(&html);
        assert!(
            !html.to_ascii_lowercase().contains(bad),
            "{file}: {bad} inlined"
        );
        assert!(
            html.contains(&format!("<code>{file}</code> is not inlined")),
            "{file}: no note"
        );
        std::fs::remove_file(d.join("x.html")).unwrap();
    }
    // A figure that is a symbolic link is not followed: the linked file's text stays out.
    std::fs::remove_file(r.join("residuals.svg")).unwrap();
    std::os::unix::fs::symlink(&secret, r.join("residuals.svg")).unwrap();
    std::fs::write(r.join("verify_heatmaps.svg"), &heat).unwrap();
    let o = dockcal(d, &["report", "r", "--out", "x.html"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let html = std::fs::read_to_string(d.join("x.html")).unwrap();
    assert!(!html.contains("TOP-SECRET"));
    assert!(html.contains("is a symbolic link: not followed"));
    assert!(stderr(&o).contains("symbolic link"), "{}", stderr(&o));
    // A linked JSON is refused, naming it.
    std::fs::rename(r.join("verify.json"), d.join("verify.json")).unwrap();
    std::os::unix::fs::symlink(d.join("verify.json"), r.join("verify.json")).unwrap();
    let o = dockcal(d, &["report", "r", "--out", "y.html"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("r/verify.json: a symbolic link"),
        "{}",
        stderr(&o)
    );
    assert!(!d.join("y.html").exists());
}

#[test]
fn report_refuses_a_corrupt_or_missing_companion_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let o = dockcal(d, &["run", "--out", "r", "--grid-spacing-deg", "2.5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = d.join("r");
    let random: Vec<u8> = (0..4096u32)
        .map(|k| (k.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    let cases: [(&str, Vec<u8>, Vec<&str>); 4] = [
        ("calibration.json", b"{\"a\":1}".to_vec(), vec![]),
        ("compensation.csv", random.clone(), vec![]),
        (
            "compensation.phi.csv",
            b"phi_deg,dphi_deg\n5,0\n1,0\n".to_vec(),
            vec![],
        ),
        ("compensation.json", b"{\"a\":1}".to_vec(), vec![]),
    ];
    for (file, bytes, extra) in cases {
        let good = std::fs::read(r.join(file)).unwrap();
        std::fs::write(r.join(file), &bytes).unwrap();
        let before = snapshot(d);
        let mut args = vec!["report", "r"];
        args.extend(extra);
        let o = dockcal(d, &args);
        assert_eq!(o.status.code(), Some(2), "{file}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(&format!("r/{file}")),
            "{file}: {}",
            stderr(&o)
        );
        assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
        assert_eq!(snapshot(d), before, "{file}: the folder changed");
        std::fs::write(r.join(file), good).unwrap();
    }
    // A table named that is not there.
    let before = snapshot(d);
    let o = dockcal(d, &["report", "r", "--table", "nope.csv"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("nope.csv"), "{}", stderr(&o));
    assert_eq!(snapshot(d), before);
    // The sidecar without its table.
    std::fs::rename(r.join("compensation.csv"), d.join("t.csv")).unwrap();
    let o = dockcal(d, &["report", "r"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("r/compensation.csv: no such table"),
        "{}",
        stderr(&o)
    );
}

/// Each before/after heatmap panel of `svg` (as `floor_heatmaps_svg` lays them out: a
/// 430-px column each, then the colour bar) has cells of more than one colour, or the
/// note that says why not (uniform on the shared scale; everything at or below the floor).
fn assert_heatmaps_show_something(svg: &str) {
    let attr = |tag: &str, name: &str| -> Option<String> {
        let k = tag.find(&format!(" {name}=\""))? + name.len() + 3;
        Some(tag[k..k + tag[k..].find('"')?].to_string())
    };
    // Panel captions and notes (texts), and cells (rects), in document order.
    let mut panels: Vec<(String, std::collections::BTreeSet<String>, bool)> = Vec::new();
    let mut rest = svg;
    while let Some(k) = rest.find('<') {
        rest = &rest[k..];
        let end = rest.find('>').unwrap_or(rest.len() - 1);
        let tag = &rest[..=end];
        if tag.starts_with("<text") {
            let body = &rest[end + 1..];
            let text = body[..body.find("</text>").unwrap_or(0)].trim();
            if text.contains(" before (no table): ") || text.contains(" after: ") {
                panels.push((text.to_string(), Default::default(), false));
            } else if text.starts_with("nearly uniform")
                || text.starts_with("every point at or below")
            {
                panels.last_mut().expect("a note inside a panel").2 = true;
            }
        } else if tag.starts_with("<rect") {
            let x: f64 = attr(tag, "x").and_then(|v| v.parse().ok()).unwrap_or(0.0);
            let fill = attr(tag, "fill").unwrap_or_default();
            if let Some(p) = panels.last_mut() {
                let col = if p.0.contains(" before ") {
                    0.0..430.0
                } else {
                    430.0..860.0
                };
                if col.contains(&x) && fill != "#FFFFFF" {
                    p.1.insert(fill);
                }
            }
        }
        rest = &rest[end + 1..];
    }
    assert_eq!(panels.len(), 6, "three axes, before and after");
    for (caption, colours, note) in &panels {
        assert!(
            colours.len() > 1 || *note,
            "`{caption}`: {} colour(s) and no note saying why",
            colours.len()
        );
    }
}
