//! The certificate in `report.html` (issue 23 items 3 and 4) on the real binary: the
//! identities, each term's U recomputed here from calibration.json by docs/MODEL.md
//! §15.2, the conformity statement, as found and as left (predicted, measured from the
//! folder and from the record of `verify --record`), and the page printed by headless
//! Chromium with the certificate starting on its own page (CI sets
//! `DOCKCAL_REQUIRE_CHROMIUM=1`: there a missing Chromium or pdftotext fails).

use crate::common;
use common::*;
use std::path::Path;

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The paper rig with the record's identities.
fn problem(d: &Path) -> std::path::PathBuf {
    write_problem(d, "rig.toml", |t| {
        let t = t.replace(
            "name = \"paper-rig\"\n",
            "name = \"paper-rig\"\nid = \"dock-7\"\n",
        );
        t.replace(
            "[instrument]\n",
            "[instrument]\nid = \"AC-12\"\nserial = \"SN 4411\"\ncertificate = \"DKD-K-0815 2026-03\"\n",
        )
    })
}

/// A log with the record's comment lines: the shipped sample's rows.
fn dated_log(d: &Path) -> String {
    let sample = std::fs::read_to_string(root().join("data/sample-rig-log.csv")).unwrap();
    let p = d.join("log.csv");
    std::fs::write(
        &p,
        format!("# date: 2026-12-20\n# conditions: 21.3 C, 45 % RH\n{sample}"),
    )
    .unwrap();
    p.display().to_string()
}

/// U (k = 2) of a term by docs/MODEL.md §15.2, written again here: the fit's σ, the lack of
/// fit only under the inverse normal matrix, the instrument's largest stated noise.
fn expected_u(cal: &serde_json::Value, term: &str) -> f64 {
    let sigma = cal["parameters"][term]["std_arcsec"].as_f64().unwrap();
    let method = cal["covariance_method"].as_str().unwrap();
    let lof2 = if method == "inverse normal matrix" {
        let (s, n) =
            cal["chi2_per_axis"]
                .as_array()
                .unwrap()
                .iter()
                .fold((0.0, 0.0), |(s, n), a| {
                    (
                        s + a["chi2"].as_f64().unwrap(),
                        n + a["dof"].as_f64().unwrap(),
                    )
                });
        sigma * sigma * (s / n - 1.0).max(0.0)
    } else {
        0.0
    };
    let inst = ["yaw", "roll", "pitch"]
        .iter()
        .map(|a| cal["instrument_noise_arcsec"][a].as_f64().unwrap())
        .fold(0.0, f64::max);
    2.0 * (sigma * sigma + lof2 + inst * inst).sqrt()
}

/// The text of the results row of `label` (from `<tr><td class="l">label` to `</tr>`).
fn row<'a>(html: &'a str, label: &str) -> &'a str {
    let k = html
        .find(&format!("<tr><td class=\"l\">{label}"))
        .unwrap_or_else(|| panic!("no row {label}"));
    &html[k..k + html[k..].find("</tr>").unwrap()]
}

#[test]
fn the_certificate_names_who_when_and_each_result_with_its_u() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let p = problem(d);
    let log = dated_log(d);
    run_ok(
        d,
        &[
            "run",
            &log,
            "--problem",
            p.to_str().unwrap(),
            "--operator",
            "A. Lovelace",
            "--grid-spacing-deg",
            "2.5",
        ],
    );
    let html = std::fs::read_to_string(d.join("out/report.html")).unwrap();
    let k = html.find("<section id=\"certificate\">").unwrap();
    let cert = &html[k..k + html[k..].find("</section>").unwrap()];
    for s in [
        "dock-7",
        "AC-12",
        "SN 4411",
        "DKD-K-0815 2026-03",
        "A. Lovelace",
        "2026-12-20",
        "21.3 C, 45 % RH",
        "Decision rule",
        "ILAC-G8",
        "performed by",
        "reviewed by",
    ] {
        assert!(cert.contains(s), "the certificate lacks {s:?}");
    }
    let cal = json(&d.join("out/calibration.json"));
    for (term, label) in [
        ("delta1", "δ₁ (yaw axis tilt)"),
        ("delta2", "δ₂ (yaw axis tilt)"),
        ("bias_psi", "Δψ (yaw joint zero)"),
    ] {
        let r = row(cert, label);
        let u = expected_u(&cal, term);
        // U is the row's first bold number (printed to 3 decimals).
        let shown: f64 = r
            .split("<b>")
            .nth(1)
            .unwrap()
            .split("</b>")
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(
            (shown - u).abs() <= 6e-4,
            "{term}: U {u:.4} but {shown} in {r}"
        );
        let v = cal["parameters"][term]["value_arcsec"].as_f64().unwrap();
        // The tilts are |δ| ≤ 30″; by the guard band rule (MODEL §15.4) with this U.
        if term.starts_with("delta") {
            let want = if v.abs() + u <= 30.0 {
                "pass"
            } else if v.abs() <= 30.0 {
                "conditional pass"
            } else if v.abs() - u <= 30.0 {
                "conditional fail"
            } else {
                "fail"
            };
            assert!(
                r.contains(&format!("<b>{want}</b>")),
                "{term}: {want} not in {r}"
            );
        } else {
            assert!(r.contains("no tolerance stated"), "{r}");
        }
    }
    // No deployed table yet, no measured log: said so, not left blank.
    assert!(cert.contains("no table of this rig was deployed on record"));
    assert!(cert.contains("As left, measured: <i>not yet</i>"));
    // `dockcal report` gets the same identities from the record and the problem file.
    std::fs::remove_file(d.join("out/report.html")).unwrap();
    run_ok(d, &["report", "out"]);
    let again = std::fs::read_to_string(d.join("out/report.html")).unwrap();
    for s in [
        "dock-7",
        "DKD-K-0815 2026-03",
        "A. Lovelace",
        "21.3 C, 45 % RH",
    ] {
        assert!(again.contains(s), "report lacks {s:?}");
    }
    print_checks(d, &d.join("out/report.html"));
}

/// Prints the report with headless Chromium and checks the PDF: more than one page, and the
/// certificate's heading first on its page (its section breaks before it).
fn print_checks(d: &Path, page: &Path) {
    let require = std::env::var("DOCKCAL_REQUIRE_CHROMIUM").as_deref() == Ok("1");
    let chromium = Path::new("/usr/bin/chromium");
    let pdftotext = Path::new("/usr/bin/pdftotext");
    if !chromium.exists() || !pdftotext.exists() {
        assert!(
            !require,
            "DOCKCAL_REQUIRE_CHROMIUM=1 but /usr/bin/chromium or /usr/bin/pdftotext is missing (apt-get install chromium poppler-utils)"
        );
        eprintln!("skipped the print check: chromium or pdftotext is not installed");
        return;
    }
    let profile = tempfile::tempdir().unwrap();
    let pdf = d.join("report.pdf");
    let o = common::chromium(profile.path())
        .args(["--no-pdf-header-footer", "--print-to-pdf-no-header"])
        .arg(format!("--print-to-pdf={}", pdf.display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("chromium runs");
    assert!(o.status.success() && pdf.exists(), "{}", stderr(&o));
    let o = std::process::Command::new(pdftotext)
        .args(["-layout"])
        .arg(&pdf)
        .arg("-")
        .output()
        .expect("pdftotext runs");
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    // pdftotext ends each page with a form feed.
    let pages: Vec<&str> = text
        .split('\u{c}')
        .filter(|p| !p.trim().is_empty())
        .collect();
    assert!(pages.len() > 1, "{} pages", pages.len());
    let at: Vec<usize> = (0..pages.len())
        .filter(|&k| pages[k].contains("Certificate of calibration"))
        .collect();
    assert_eq!(at.len(), 1, "the certificate's heading on pages {at:?}");
    let first = pages[at[0]].lines().map(str::trim).find(|l| !l.is_empty());
    assert_eq!(
        first,
        Some("Certificate of calibration"),
        "the certificate does not start its page"
    );
    // The page before it ends with another section's text, not the certificate's.
    assert!(at[0] > 0 && !pages[at[0] - 1].contains("Identification"));
    // The sign-off block is printed whole on one page.
    let sign = (0..pages.len()).filter(|&k| pages[k].contains("Sign-off"));
    for k in sign {
        assert!(pages[k].contains("performed by") && pages[k].contains("reviewed by"));
    }
}

#[test]
fn as_found_and_as_left_measured_reach_the_report_and_the_record() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let db = d.join("rec.db");
    let db_s = db.to_str().unwrap();
    let fast = ["--grid-spacing-deg", "2.5", "--db", db_s];
    let mut a = vec!["run", "--out", "a"];
    a.extend(fast);
    run_ok(d, &a);
    let first = json(&d.join("a/run.json"))["run_id"]
        .as_str()
        .unwrap()
        .to_string();
    run_ok(d, &["history", "--db", db_s, "deploy", &first]);
    let mut b = vec!["run", "--out", "b"];
    b.extend(fast);
    run_ok(d, &b);
    let second = json(&d.join("b/run.json"))["run_id"]
        .as_str()
        .unwrap()
        .to_string();
    let store = dockcal::record::Store::open(&db).unwrap();
    let found = store.get(&second).unwrap().as_found.unwrap();
    // The report's as-found row holds the record's figures.
    let html = std::fs::read_to_string(d.join("b/report.html")).unwrap();
    assert!(html.contains(&format!("the table of run <code>{first}</code>")));
    let r = row(&html, "as found (the deployed table");
    for ax in ["yaw", "roll", "pitch"] {
        let w = found["as_found"]["after"]["worst_arcsec"][ax]
            .as_f64()
            .unwrap();
        let t = dockcal::report::arcsec_text(w);
        assert!(r.contains(&format!("<b>{t}</b>")), "{ax}: {t} not in {r}");
    }
    // Measure with b's table; verify --log --record into b.
    run_ok(
        d,
        &[
            "simulate",
            "--poses",
            "random",
            "--random-poses",
            "40",
            "--noise-arcsec",
            "0.5",
            "--seed",
            "5",
            "--table",
            "b/compensation.csv",
            "--out",
            "m.csv",
        ],
    );
    let verify = |log: bool| {
        let mut v = vec![
            "verify",
            "--table",
            "b/compensation.csv",
            "--calibration",
            "b/calibration.json",
            "--out",
            "b",
            "--record",
            "--db",
            db_s,
        ];
        if log {
            v.extend(["--log", "m.csv"]);
        }
        run_ok(d, &v);
    };
    verify(true);
    let vj = json(&d.join("b/verify.json"));
    let measured = &vj["measured"]["measured_after"];
    let store = dockcal::record::Store::open(&db).unwrap();
    let rec = store
        .all(None)
        .unwrap()
        .into_iter()
        .find(|r| r.kind == "verify")
        .expect("verify --record recorded");
    let left = rec.as_found.unwrap();
    assert_eq!(left["verifies_run"], second.as_str());
    for ax in ["yaw", "roll", "pitch"] {
        for s in ["worst_arcsec", "rms_arcsec"] {
            assert_eq!(left["as_left_measured"][s][ax], measured[s][ax], "{ax} {s}");
        }
    }
    run_ok(d, &["report", "b", "--db", db_s]);
    let html = std::fs::read_to_string(d.join("b/report.html")).unwrap();
    let r = row(&html, "as left, measured (verify --log, this folder)");
    let w = measured["worst_arcsec"]["roll"].as_f64().unwrap();
    assert!(r.contains(&dockcal::report::arcsec_text(w)), "{r}");
    // A later verify without a log replaces verify.json: the report takes the measured
    // as-left from the record it is attached to.
    verify(false);
    run_ok(d, &["report", "b", "--db", db_s]);
    let html = std::fs::read_to_string(d.join("b/report.html")).unwrap();
    let r = row(
        &html,
        &format!("as left, measured (verify --log, record {}", rec.run_id),
    );
    assert!(r.contains(&dockcal::report::arcsec_text(w)), "{r}");
    assert!(html.contains(&format!("the table of run <code>{first}</code>")));
    // `compensate --record` records its stage: the table it committed, with its hash.
    run_ok(
        d,
        &[
            "compensate",
            "b/calibration.json",
            "--out",
            "c/t.csv",
            "--grid-spacing-deg",
            "2.5",
            "--record",
            "--db",
            db_s,
        ],
    );
    let store = dockcal::record::Store::open(&db).unwrap();
    let rec = store
        .all(None)
        .unwrap()
        .into_iter()
        .find(|r| r.kind == "compensate")
        .expect("compensate --record recorded");
    let t = rec.files.iter().find(|f| f.path == "c/t.csv").unwrap();
    let bytes = std::fs::read(d.join("c/t.csv")).unwrap();
    assert_eq!(
        t.sha256,
        dockcal::io::provenance::RunInput::of_bytes(Path::new("c/t.csv"), &bytes).sha256
    );
    assert!(rec.verification.is_some());
}
