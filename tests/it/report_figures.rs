//! The HTML report shows the figures of the files it reads, never a placeholder
//! for one of them: the log's row count (counted here from the log itself), and
//! no "–" (a missing value) in the calibration section of a complete run.

use crate::common::{dockcal, root, stderr};

/// The text of `<section id="ID">` up to its `</section>`.
fn section<'a>(html: &'a str, id: &str) -> &'a str {
    let start = html
        .find(&format!("<section id=\"{id}\">"))
        .unwrap_or_else(|| panic!("no section {id}"));
    let len = html[start..].find("</section>").expect("a closed section");
    &html[start..start + len]
}

/// The sample log's first `n` data rows (its comments and header kept), and `n`.
fn shortened_sample(n: usize) -> (String, usize) {
    let text = std::fs::read_to_string(root().join("data/sample-rig-log.csv")).unwrap();
    let mut out = String::new();
    let mut rows = 0;
    for line in text.lines() {
        let is_row = line.starts_with(|c: char| c.is_ascii_digit() || c == '-');
        if is_row {
            if rows == n {
                break;
            }
            rows += 1;
        }
        out.push_str(line);
        out.push('\n');
    }
    (out, rows)
}

#[test]
fn the_report_shows_the_logs_row_count_and_no_missing_calibration_figure() {
    let tmp = tempfile::tempdir().unwrap();
    // 523 rows: not the sample's 600, so that the figure can only come from this log.
    let (log, n) = shortened_sample(523);
    assert_eq!(n, 523, "the sample has fewer rows than the test takes");
    std::fs::write(tmp.path().join("short.csv"), log).unwrap();
    let o = dockcal(tmp.path(), &["run", "short.csv"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let html = std::fs::read_to_string(tmp.path().join("out/report.html")).unwrap();
    let cal = section(&html, "calibration");
    assert!(
        cal.contains(&format!("<p>{n} rows, model")),
        "the calibration section does not give the log's {n} rows: {}",
        &cal[..cal.len().min(600)]
    );
    assert!(
        !cal.contains('–'),
        "a calibration figure is missing (–): {cal}"
    );
    // `report` over the same folder reads the files back: the same figures.
    let o = dockcal(tmp.path(), &["report", "out", "--out", "again.html"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let again = std::fs::read_to_string(tmp.path().join("again.html")).unwrap();
    let cal = section(&again, "calibration");
    assert!(cal.contains(&format!("<p>{n} rows, model")), "{cal}");
    assert!(!cal.contains('–'), "{cal}");
}
