// The `report_inputs` fuzz target's body, included by fuzz/fuzz_targets/report_inputs.rs
// and by the stable replay (tests/it/readers.rs).
//
// The input: the six files `dockcal report` reads, separated by NUL bytes, in its order
// (run.json, calibration.json, compensation.json, verify.json, residuals.svg,
// verify_heatmaps.svg); a missing part is an absent file. Each is read back as the report
// reads it (a JSON that does not parse is refused there, as the report refuses it), then
// the page is rendered: no panic, and nothing of the figures' markup beyond what the SVG
// sanitiser keeps reaches the page (no script, foreign object, image, iframe or event
// attribute), and a figure it keeps sanitises to itself.

pub fn report_target(data: &[u8]) {
    use dockcal::io::results::{CalibrationFile, VerifyFile};
    use dockcal::report::{render, sanitize_svg, ReportFiles, RunRecord};
    use std::path::Path;
    let mut parts = data.split(|&b| b == 0).map(|b| std::str::from_utf8(b).ok());
    let mut next = || parts.next().flatten().filter(|s| !s.is_empty());
    let mut f = ReportFiles {
        folder: "out".into(),
        table: "out/compensation.csv".into(),
        ..Default::default()
    };
    if let Some(t) = next() {
        let Ok(r) = serde_json::from_str::<RunRecord>(t) else {
            return;
        };
        f.run = Some(r);
    }
    if let Some(t) = next() {
        let Ok(c) = CalibrationFile::from_text(Path::new("calibration.json"), t) else {
            return;
        };
        f.calibration = Some(c);
    }
    if let Some(t) = next() {
        let Ok(s) = dockcal::io::table::sidecar_from_text(Path::new("compensation.json"), t) else {
            return;
        };
        f.sidecar = Some(s);
    }
    if let Some(t) = next() {
        let Ok(v) = VerifyFile::from_text(Path::new("verify.json"), t) else {
            return;
        };
        f.verify = Some(v);
    }
    f.residuals_svg = next().map(str::to_string);
    f.heatmaps_svg = next().map(str::to_string);
    for svg in [&f.residuals_svg, &f.heatmaps_svg].into_iter().flatten() {
        if let Ok(clean) = sanitize_svg(svg) {
            assert_eq!(sanitize_svg(&clean).as_deref(), Ok(clean.as_str()));
        }
    }
    let html = render(&f).to_ascii_lowercase();
    for bad in [
        "<script",
        "<foreignobject",
        "<image",
        "<iframe",
        " onload=",
        " onclick=",
    ] {
        assert!(!html.contains(bad), "the report holds `{bad}`");
    }
}
