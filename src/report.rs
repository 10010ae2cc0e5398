//! The run report: one self-contained HTML file for the test record.
//!
//! [`render`] turns the files of an output folder, read back into their
//! types by `io` (`run.json` as [`RunRecord`], `calibration.json` as
//! [`CalibrationFile`], the table's sidecar as [`TableSidecar`], `verify.json`
//! as [`VerifyFile`]) and the SVG figures, into one HTML page: inline CSS and
//! SVG, no script, no external reference at all, so it opens offline and can
//! be attached to a test record. Each part is optional: a folder written by
//! `compensate` and `verify` alone gets the sections it has, and says which
//! are missing; its inputs are traced by the provenance `calibration.json`
//! and `verify.json` carry. [`RunRecord`] is `run.json`, the run's own record.

use crate::compensate::AxisStats;
use crate::io::provenance::Provenance;
pub use crate::io::provenance::RunInput;
pub use crate::io::results::RunRecord;
use crate::io::results::{CalibrationFile, VerifyFile};
use crate::io::sidecar::{TableSidecar, VerifiedBounds};
use crate::model::{Joint, Param};

/// The files of an output folder the report is made from, read back into their
/// types (each `None` when absent).
#[derive(Debug, Clone, Default)]
pub struct ReportFiles {
    /// The folder, as the user named it.
    pub folder: String,
    /// `run.json`.
    pub run: Option<RunRecord>,
    /// `calibration.json`.
    pub calibration: Option<CalibrationFile>,
    /// The table's sidecar, `compensation.json`.
    pub sidecar: Option<TableSidecar>,
    /// `verify.json`.
    pub verify: Option<VerifyFile>,
    /// `residuals.svg`.
    pub residuals_svg: Option<String>,
    /// `verify_heatmaps.svg`.
    pub heatmaps_svg: Option<String>,
    /// The table file's name, for the next steps.
    pub table: String,
}

/// `s` with `&`, `<`, `>`, `"` and `'` escaped for HTML text and attributes.
///
/// ```
/// assert_eq!(dockcal::report::escape("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
/// ```
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// An SVG document made fit to sit inside HTML: the XML prolog, comments and the
/// namespace attributes (which name URLs, though nothing is loaded from them) dropped.
///
/// ```
/// let s = dockcal::report::inline_svg("<?xml version=\"1.0\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"2\"><rect/></svg>");
/// assert_eq!(s, "<svg width=\"2\"><rect/></svg>");
/// ```
pub fn inline_svg(svg: &str) -> String {
    let start = svg.find("<svg").unwrap_or(0);
    let mut s = svg[start..].to_string();
    for attr in ["xmlns", "xmlns:xlink", "xmlns:svg"] {
        while let Some(k) = s.find(&format!(" {attr}=\"")) {
            let v = k + attr.len() + 3;
            let Some(end) = s[v..].find('"') else { break };
            s.replace_range(k..v + end + 1, "");
        }
    }
    while let (Some(a), Some(b)) = (s.find("<!--"), s.find("-->")) {
        if b < a {
            break;
        }
        s.replace_range(a..b + 3, "");
    }
    s
}

/// `x` to `digits` decimals, `–` when there is none.
fn num(x: Option<f64>, digits: usize) -> String {
    x.map_or_else(|| "–".to_string(), |x| format!("{x:.digits$}"))
}

/// The three axes of an optional per-axis array.
fn axis3(v: Option<[f64; 3]>) -> [Option<f64>; 3] {
    v.map_or([None; 3], |a| a.map(Some))
}

const AXES: [&str; 3] = ["yaw γ", "roll α", "pitch β"];

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;color:#222}\
h1{font-size:1.5em}h2{border-bottom:2px solid #369;padding-bottom:.2em;margin-top:1.6em}\
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:.25em .6em;text-align:right}\
th{background:#eef}td.l,th.l{text-align:left}.warn{background:#fff3cd;border-left:4px solid #e0a800;padding:.4em .8em;margin:.3em 0}\
.ok{background:#e8f5e9;border-left:4px solid #43a047;padding:.4em .8em;margin:.3em 0}\
.big{font-size:1.25em}figure{margin:.5em 0;overflow-x:auto}figure svg{max-width:100%;height:auto}\
code{background:#f4f4f4;padding:0 .2em}pre{background:#f4f4f4;padding:.6em;overflow-x:auto}";

/// Renders the report: one self-contained HTML page with the sections
/// `calibration`, `compensation`, `verification`, `inputs` and `next` (their
/// element ids). `run_id` names the run (from `run.json` when there is one).
///
/// ```
/// let f = dockcal::report::ReportFiles { folder: "out".into(), ..Default::default() };
/// let html = dockcal::report::render(&f);
/// assert!(html.starts_with("<!DOCTYPE html>") && html.contains("id=\"calibration\""));
/// assert!(!html.contains("http"));
/// ```
pub fn render(f: &ReportFiles) -> String {
    let run_id = f
        .run
        .as_ref()
        .map_or("(no run.json: not made by `dockcal run`)", |r| {
            r.run_id.as_str()
        });
    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">");
    h.push_str(&format!(
        "<title>dockcal report {}</title><style>{STYLE}</style></head><body>\n",
        escape(run_id)
    ));
    h.push_str(&format!(
        "<h1>dockcal report: {}</h1><p>run <code>{}</code>{}</p>\n",
        escape(&f.folder),
        escape(run_id),
        f.run.as_ref().map_or(String::new(), |r| format!(
            ", finished {} UTC, dockcal {}",
            escape(&r.finished_utc),
            escape(&r.dockcal_version)
        ))
    ));
    h.push_str(&summary_section(f));
    h.push_str(&calibration_section(f));
    h.push_str(&compensation_section(f));
    h.push_str(&verification_section(f));
    h.push_str(&inputs_section(f));
    h.push_str(&next_section(f));
    h.push_str("</body></html>\n");
    h
}

/// The 95 % bounds on the real rig, before and after, from `verify.json` or the sidecar.
fn bounds(f: &ReportFiles) -> Option<&VerifiedBounds> {
    f.verify
        .as_ref()
        .map(|v| &v.report.model)
        .or_else(|| f.sidecar.as_ref().map(|s| &s.verified))
}

fn summary_section(f: &ReportFiles) -> String {
    let Some(b) = bounds(f) else {
        return String::new();
    };
    let (before, after) = (
        axis3(b.confidence95_before_arcsec),
        axis3(b.confidence95_worst_arcsec),
    );
    let mut h = String::from("<p class=\"big\">Expected on the real rig (worst |error| over the envelope, 95 % confidence over the calibration's uncertainty): ");
    let parts: Vec<String> = (0..3)
        .map(|k| {
            format!(
                "{} {}″ → <b>{}″</b>",
                AXES[k],
                num(before[k], 2),
                num(after[k], 2)
            )
        })
        .collect();
    h.push_str(&parts.join("; "));
    h.push_str("</p>\n");
    h
}

/// The largest figure the report inlines (bytes); a larger one is named, not inlined.
pub const MAX_FIGURE_BYTES: usize = 2 << 20;

/// A figure inlined, or a note where it is missing or too large to inline.
fn figure(svg: Option<&str>, what: &str, file: &str) -> String {
    match svg {
        Some(s) if s.len() <= MAX_FIGURE_BYTES => format!("<figure>{}</figure>\n", inline_svg(s)),
        Some(s) => format!(
            "<p class=\"warn\">The {what} <code>{file}</code> ({:.1} MB) is too large to inline here; open it beside this report.</p>\n",
            s.len() as f64 / 1e6
        ),
        None => missing(what, file),
    }
}

fn missing(what: &str, file: &str) -> String {
    format!("<p class=\"warn\">No {what}: <code>{file}</code> is not in this folder.</p>\n")
}

fn calibration_section(f: &ReportFiles) -> String {
    let mut h = String::from("<section id=\"calibration\"><h2>Calibration</h2>\n");
    let Some(c) = f.calibration.as_ref().map(|c| &c.report) else {
        h.push_str(&missing("calibration", "calibration.json"));
        h.push_str("</section>\n");
        return h;
    };
    h.push_str(&format!(
        "<p>{} rows, model <code>{}</code>, loss <code>{}</code>, status <b>{}</b>, condition number {}.</p>\n",
        c.n_rows,
        escape(c.model.name()),
        escape(c.loss.name()),
        escape(c.status.name()),
        num(c.identifiability.condition_number, 1)
    ));
    h.push_str(&terms_table(c));
    h.push_str(&correlation_table(c));
    let rms = &c.residual_rms_arcsec;
    h.push_str(&format!(
        "<p>Residual RMS: yaw {:.3}″, roll {:.3}″, pitch {:.3}″; {} outliers flagged.</p>\n",
        rms.yaw,
        rms.roll,
        rms.pitch,
        c.outliers.len()
    ));
    if c.warnings.is_empty() {
        h.push_str("<p class=\"ok\">No calibration warnings.</p>\n");
    }
    for w in &c.warnings {
        h.push_str(&format!("<p class=\"warn\">warning: {}</p>\n", escape(w)));
    }
    h.push_str(&figure(
        f.residuals_svg.as_deref(),
        "residual plot",
        "residuals.svg",
    ));
    h.push_str("</section>\n");
    h
}

/// The paper's five, with the report's labels.
const TERMS: [(Param, &str); 5] = [
    (Param::Delta1, "δ₁ (yaw axis tilt)"),
    (Param::Delta2, "δ₂ (yaw axis tilt)"),
    (Param::BiasPsi, "Δψ (yaw joint zero)"),
    (Param::BiasTheta, "Δθ (tilt joint zero)"),
    (Param::BiasPhi, "Δφ (third joint zero)"),
];

fn terms_table(c: &crate::calibrate::CalibrationReport) -> String {
    let mut h = String::from("<table><tr><th class=\"l\">term</th><th>estimate (″)</th><th>± 1σ (″)</th><th class=\"l\"></th></tr>\n");
    for (param, label) in TERMS {
        let p = &c.parameters[param];
        h.push_str(&format!(
            "<tr><td class=\"l\">{label}</td><td>{:.3}</td><td>{}</td><td class=\"l\">{}</td></tr>\n",
            p.value_arcsec,
            num(p.std_arcsec, 3),
            if p.fixed { "fixed" } else { "" }
        ));
    }
    h.push_str("</table>\n");
    h
}

fn correlation_table(c: &crate::calibrate::CalibrationReport) -> String {
    let mut h = String::from("<p>Correlations of the estimates:</p><table><tr><th></th>");
    for (p, _) in TERMS {
        h.push_str(&format!("<th>{}</th>", p.name()));
    }
    h.push_str("</tr>\n");
    for ((p, _), row) in TERMS.iter().zip(&c.correlation) {
        h.push_str(&format!("<tr><th class=\"l\">{}</th>", p.name()));
        for v in row {
            let strong = v.is_some_and(|x| x.abs() > 0.9 && x.abs() < 0.999_999);
            h.push_str(&format!(
                "<td{}>{}</td>",
                if strong {
                    " style=\"background:#fdd\""
                } else {
                    ""
                },
                num(*v, 3)
            ));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    h
}

fn stats_rows(rows: &[(&str, &AxisStats)]) -> String {
    let mut h = String::from("<table><tr><th class=\"l\"></th><th>worst yaw (″)</th><th>worst roll (″)</th><th>worst pitch (″)</th><th>RMS yaw</th><th>RMS roll</th><th>RMS pitch</th></tr>\n");
    for (label, s) in rows {
        h.push_str(&format!("<tr><td class=\"l\">{label}</td>"));
        for x in s.worst_arcsec.iter().chain(&s.rms_arcsec) {
            h.push_str(&format!("<td>{x:.4}</td>"));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    h
}

/// The 95 % bounds per axis, before and after, and how much the table cuts them.
fn bounds_table(b: &VerifiedBounds) -> String {
    let (before, after) = (
        axis3(b.confidence95_before_arcsec),
        axis3(b.confidence95_worst_arcsec),
    );
    let mut h = String::from("<p>Expected on the real rig: the worst |error| over the envelope with 95 % confidence over the calibration's uncertainty.</p>\n<table><tr><th class=\"l\">axis</th><th>no table (″)</th><th>with the table (″)</th><th>cut</th></tr>\n");
    for k in 0..3 {
        let cut = match (before[k], after[k]) {
            (Some(b), Some(a)) if a > 0.0 => format!("{:.1}×", b / a),
            _ => "–".into(),
        };
        h.push_str(&format!(
            "<tr><td class=\"l\">{}</td><td>{}</td><td><b>{}</b></td><td>{cut}</td></tr>\n",
            AXES[k],
            num(before[k], 3),
            num(after[k], 3)
        ));
    }
    h.push_str("</table>\n");
    h
}

/// The table's line: its nodes, objective, limits and rules; then the baseline's notes.
fn sidecar_lines(s: &TableSidecar) -> String {
    let mut h = format!(
        "<p>Table <code>{}</code>: {} × {} nodes over ψ × θ{}, objective <code>{}</code>, largest offset {:.5}°, largest neighbour step {:.5}°; {}; {}.</p>\n",
        escape(&s.table),
        s.grid.psi_deg.len(),
        s.grid.theta_deg.len(),
        nodes_3d(s),
        escape(s.solver.objective.name()),
        s.verified.max_offset_deg,
        s.verified.max_step_deg,
        escape(&s.sign_convention),
        escape(&s.interpolation)
    );
    for n in &s.solver.baseline_notes {
        h.push_str(&format!("<p class=\"warn\">baseline: {}</p>\n", escape(n)));
    }
    h
}

fn compensation_section(f: &ReportFiles) -> String {
    let mut h = String::from("<section id=\"compensation\"><h2>Compensation</h2>\n");
    if let Some(b) = bounds(f) {
        h.push_str(&bounds_table(b));
        h.push_str(&binding(b));
    }
    match &f.sidecar {
        Some(s) => h.push_str(&sidecar_lines(s)),
        None => h.push_str(&missing("table sidecar", "compensation.json")),
    }
    h.push_str(&figure(
        f.heatmaps_svg.as_deref(),
        "heatmaps",
        "verify_heatmaps.svg",
    ));
    h.push_str("</section>\n");
    h
}

/// A 3-D table's φ nodes and why it is 3-D, for the table's line (empty for a (ψ, θ) table).
fn nodes_3d(s: &TableSidecar) -> String {
    let Some(f) = &s.grid.phi_deg else {
        return String::new();
    };
    let terms: Vec<&str> = s
        .terms
        .iter()
        .flat_map(|t| &t.compensated)
        .map(|t| t.name())
        .collect();
    format!(
        " × {} φ (a 3-D table, trilinear: under <code>reference = \"{}\"</code> the compensated terms {} make yaw and roll depend on φ)",
        f.len(),
        escape(s.terms.as_ref().map_or("instrument", |t| t.reference.name())),
        escape(&terms.join(", "))
    )
}

/// Where the joint range binds, and the floor it leaves there.
fn binding(b: &VerifiedBounds) -> String {
    if b.binding.is_empty() {
        return "<p class=\"ok\">The joint range binds nowhere: every command stays inside it.</p>\n".into();
    }
    let mut h = String::new();
    for &joint in Joint::ALL {
        let at: Vec<_> = b.binding.iter().filter(|p| p.joint == joint).collect();
        if at.is_empty() {
            continue;
        }
        let span = |f: fn(&crate::compensate::verify::Binding) -> f64| {
            at.iter()
                .map(|p| f(p))
                .fold((f64::MAX, f64::MIN), |(lo, hi), x| (lo.min(x), hi.max(x)))
        };
        let (p, t) = (span(|b| b.psi_deg), span(|b| b.theta_deg));
        h.push_str(&format!(
            "<p class=\"warn\">The {joint} joint range binds at {} points (ψ {:.2}…{:.2}°, θ {:.2}…{:.2}°).</p>\n",
            at.len(), p.0, p.1, t.0, t.1
        ));
    }
    let fl = axis3(b.binding_floor_arcsec);
    h.push_str(&format!(
        "<p>Floor the joint range leaves there (model-only worst with the table): yaw {}″, roll {}″, pitch {}″.</p>\n",
        num(fl[0], 4), num(fl[1], 4), num(fl[2], 4)
    ));
    h
}

fn verification_section(f: &ReportFiles) -> String {
    let mut h = String::from("<section id=\"verification\"><h2>Verification</h2>\n");
    let Some(b) = bounds(f) else {
        h.push_str(&missing("verification", "verify.json"));
        h.push_str("</section>\n");
        return h;
    };
    h.push_str(&format!(
        "<p>Model-only (how well the table matches the fitted model), the exact model on {} × {} points:</p>\n",
        b.points[0], b.points[1]
    ));
    h.push_str(&stats_rows(&[
        ("before (no table)", &b.before),
        ("after (table)", &b.after),
    ]));
    let mut any = false;
    for (k, w) in b.worse.iter().flatten().enumerate() {
        if w.points > 0 {
            any = true;
            h.push_str(&format!(
                "<p class=\"warn\">The table makes {} worse than no table (by more than 0.01″) at {} points, by up to {:.4}″.</p>\n",
                AXES[k], w.points, w.max_arcsec
            ));
        }
    }
    if !any {
        h.push_str(
            "<p class=\"ok\">No axis is made worse than no table anywhere (beyond 0.01″).</p>\n",
        );
    }
    h.push_str(&measured(f));
    h.push_str("</section>\n");
    h
}

fn measured(f: &ReportFiles) -> String {
    let Some(m) = f.verify.as_ref().and_then(|v| v.report.measured.as_ref()) else {
        return "<p>No measured log yet: the figures above are predictions. Measure with the table applied and run <code>dockcal verify --log</code> (below).</p>\n".into();
    };
    let mut h = format!(
        "<h3>Measured with the table applied ({} rows)</h3>\n",
        m.n_rows
    );
    h.push_str(&stats_rows(&[
        ("predicted, no table", &m.predicted_before),
        ("predicted, with table", &m.predicted_after),
        ("measured, with table", &m.measured_after),
    ]));
    if m.table_seems_not_applied {
        h.push_str("<p class=\"warn\">The measured errors match the uncompensated prediction better than the compensated one: was the table applied when this log was taken?</p>\n");
    }
    h
}

/// A table row of an input file: its role, path, SHA-256 and size.
fn input_row(label: &str, i: &RunInput) -> String {
    format!(
        "<tr><td class=\"l\">{label}</td><td class=\"l\"><code>{}</code></td><td class=\"l\"><code>{}</code></td><td>{}</td></tr>\n",
        escape(&i.path),
        escape(i.sha256.as_deref().unwrap_or(if i.path == "-" {
            "(standard input: not hashed)"
        } else {
            "(not read: not hashed)"
        })),
        i.bytes.map_or("–".into(), |b| b.to_string())
    )
}

const INPUTS_HEAD: &str = "<table><tr><th class=\"l\"></th><th class=\"l\">file</th><th class=\"l\">SHA-256</th><th>bytes</th></tr>\n";

/// What a result file's provenance says: its inputs, the command, the program and the run.
fn provenance_block(file: &str, p: &Provenance) -> String {
    let mut h = format!("<h3><code>{}</code></h3>\n{INPUTS_HEAD}", escape(file));
    for (label, i) in [
        ("rig log", &p.log),
        ("problem", &p.problem),
        ("calibration", &p.calibration),
        ("table", &p.table),
        ("measured log", &p.measured_log),
    ] {
        if let Some(i) = i {
            h.push_str(&input_row(label, i));
        }
    }
    h.push_str("</table>\n");
    h.push_str(&format!(
        "<p>Command: <code>{}</code><br>dockcal {} (commit <code>{}</code>) · run <code>{}</code> · written {} UTC</p>\n",
        escape(&p.command),
        escape(&p.dockcal_version),
        escape(&p.git_commit),
        escape(&p.run_id),
        escape(&p.written_utc)
    ));
    h
}

/// The inputs as the result files' own provenance records them (a folder written step by step).
fn result_provenance(f: &ReportFiles) -> String {
    let mut h = String::new();
    if let Some(p) = f.calibration.as_ref().and_then(|c| c.provenance.as_ref()) {
        h.push_str(&provenance_block("calibration.json", p));
    }
    if let Some(p) = f.verify.as_ref().and_then(|v| v.provenance.as_ref()) {
        h.push_str(&provenance_block("verify.json", p));
    }
    h
}

fn inputs_section(f: &ReportFiles) -> String {
    let mut h = String::from("<section id=\"inputs\"><h2>Inputs</h2>\n");
    let Some(r) = &f.run else {
        h.push_str(&missing("run record", "run.json"));
        let traced = result_provenance(f);
        if traced.is_empty() {
            h.push_str("<p class=\"warn\">No provenance: the result files here do not record their inputs (written before dockcal recorded them).</p>\n");
        } else {
            h.push_str("<p>The result files record their own inputs:</p>\n");
            h.push_str(&traced);
        }
        h.push_str("</section>\n");
        return h;
    };
    h.push_str(INPUTS_HEAD);
    h.push_str(&input_row("rig log", &r.log));
    h.push_str(&input_row("problem", &r.problem));
    h.push_str("</table>\n");
    h.push_str(&format!(
        "<p>Command: <code>{}</code><br>dockcal {}{} · run <code>{}</code></p>\n<p>Files written:</p><ul>\n",
        escape(&r.command),
        escape(&r.dockcal_version),
        r.git_commit.as_deref().map_or(String::new(), |c| format!(" (commit <code>{}</code>)", escape(c))),
        escape(&r.run_id)
    ));
    for file in &r.files {
        h.push_str(&format!("<li><code>{}</code></li>\n", escape(file)));
    }
    h.push_str("</ul>\n");
    for n in &r.notes {
        h.push_str(&format!("<p class=\"warn\">note: {}</p>\n", escape(n)));
    }
    h.push_str("</section>\n");
    h
}

fn next_section(f: &ReportFiles) -> String {
    let dir = &f.folder;
    let table = if f.table.is_empty() {
        format!("{dir}/compensation.csv")
    } else {
        f.table.clone()
    };
    let measured = f
        .verify
        .as_ref()
        .is_some_and(|v| v.report.measured.is_some());
    let mut h = String::from("<section id=\"next\"><h2>What to do next</h2>\n<ol>\n");
    h.push_str(&load_step(f, &table));
    h.push_str("<li>Measure a log with the table applied: the commanded columns hold the desired setpoints, not the commands sent.</li>\n");
    h.push_str(&format!(
        "<li>Check it: <pre>dockcal verify --table {} --calibration {}/calibration.json --log MEASURED.csv --out {}\ndockcal report {}</pre>{}</li>\n",
        escape(&table),
        escape(dir),
        escape(dir),
        escape(dir),
        if measured { " (done for this folder: see “Measured with the table applied”)." } else { "" }
    ));
    h.push_str("<li>Attach this file to the test record: it holds everything above and loads nothing from elsewhere.</li>\n</ol>\n</section>\n");
    h
}

/// `file` in the folder of `table`.
fn beside(table: &str, file: &str) -> String {
    match std::path::Path::new(table).parent() {
        Some(d) if !d.as_os_str().is_empty() => d.join(file).display().to_string(),
        _ => file.to_owned(),
    }
}

/// The first next step: the files to load and their command rule, as the sidecar states it.
fn load_step(f: &ReportFiles, table: &str) -> String {
    let side = f.sidecar.as_ref();
    let rule = side.map_or_else(
        || "bilinear in (ψ, θ) between the nodes".to_string(),
        |s| s.interpolation.clone(),
    );
    let phi = side
        .and_then(|s| s.phi_table.as_ref())
        .map(|p| {
            format!(
                " and its φ table <code>{}</code> ({})",
                escape(&beside(table, &p.file)),
                escape(&p.interpolation)
            )
        })
        .unwrap_or_default();
    format!(
        "<li>Load <code>{}</code>{phi} into the rig controller: for a desired setpoint, command desired + offset, the offsets {} (its sidecar <code>{}</code> gives the grid, units and limits; <code>dockcal check-table {}</code> validates the set).</li>\n",
        escape(table),
        escape(&rule),
        escape(&table.replace(".csv", ".json")),
        escape(table)
    )
}
