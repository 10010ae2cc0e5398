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

mod certificate;
pub use certificate::{AsFound, AsLeftMeasured, CertificateInputs};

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
    /// The rig's name, for the title: the problem file's stem (`paper-rig`), as `run.json`
    /// or a result file's provenance records it; `None` where none does.
    pub rig: Option<String>,
    /// What the certificate needs beyond the result files (identities, date and
    /// conditions, the tolerance, as found); `None`: the certificate says what is not stated.
    pub certificate: Option<CertificateInputs>,
    /// What reading the folder found worth telling (a figure not read, and why): shown
    /// where the figure would be.
    pub notes: Vec<String>,
}

/// The rig's name a problem file's recorded path gives: its stem (`builtin:` dropped).
///
/// ```
/// assert_eq!(dockcal::report::rig_name("builtin:problems/paper-rig.toml").as_deref(), Some("paper-rig"));
/// assert_eq!(dockcal::report::rig_name("").as_deref(), None);
/// ```
pub fn rig_name(problem_path: &str) -> Option<String> {
    let p = problem_path
        .strip_prefix("builtin:")
        .unwrap_or(problem_path);
    std::path::Path::new(p)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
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

/// The SVG elements dockcal's plots are made of: the only ones [`sanitize_svg`] keeps.
const SVG_ELEMENTS: [&str; 11] = [
    "svg", "g", "rect", "line", "polyline", "polygon", "path", "circle", "ellipse", "text", "tspan",
];

/// The presentation and geometry attributes [`sanitize_svg`] keeps (no `href`, no `on*`,
/// no `style`: nothing that can run or load).
const SVG_ATTRIBUTES: [&str; 35] = [
    "width",
    "height",
    "viewBox",
    "x",
    "y",
    "x1",
    "y1",
    "x2",
    "y2",
    "cx",
    "cy",
    "r",
    "rx",
    "ry",
    "points",
    "d",
    "dx",
    "dy",
    "fill",
    "stroke",
    "stroke-width",
    "opacity",
    "fill-opacity",
    "stroke-opacity",
    "stroke-linecap",
    "stroke-linejoin",
    "stroke-dasharray",
    "font-family",
    "font-size",
    "font-weight",
    "font-style",
    "text-anchor",
    "dominant-baseline",
    "transform",
    "class",
];

/// Whether an attribute value is plain geometry, a colour or a font name: letters,
/// digits, spaces and `.,-+#%()`, and never `url(…)`.
fn plain_value(v: &str) -> bool {
    v.chars()
        .all(|c| c.is_ascii_alphanumeric() || " .,-+#%()".contains(c))
        && !v.to_ascii_lowercase().contains("url")
}

/// Whether text content's `&`s all start a character reference.
fn plain_text(t: &str) -> bool {
    t.match_indices('&').all(|(k, _)| {
        let r = &t[k + 1..];
        let end = r.find(';').unwrap_or(usize::MAX);
        end < 12 && {
            let e = &r[..end];
            ["amp", "lt", "gt", "quot", "apos"].contains(&e)
                || e.strip_prefix("#x")
                    .is_some_and(|h| !h.is_empty() && h.chars().all(|c| c.is_ascii_hexdigit()))
                || e.strip_prefix('#')
                    .is_some_and(|d| !d.is_empty() && d.chars().all(|c| c.is_ascii_digit()))
        }
    })
}

/// A name from a refused figure as the note shows it: letters, digits and `-` only, else
/// `(a foreign name)` (nothing the figure holds reaches the page unchecked).
fn shown(name: &str) -> String {
    if !name.is_empty()
        && name.len() <= 24
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
    {
        format!("`{name}`")
    } else {
        "(a foreign name)".into()
    }
}

/// One start tag (`<name a="v" …>` or `…/>`, `rest` after its `<`): its name, the
/// attributes kept, whether it closes itself, and the text after it.
type StartTag<'a> = (&'a str, Vec<(&'a str, &'a str)>, bool, &'a str);

fn start_tag(rest: &str) -> Result<StartTag<'_>, String> {
    let name_end = rest
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == ':' || c == '-'))
        .unwrap_or(rest.len());
    let name = &rest[..name_end];
    if !SVG_ELEMENTS.contains(&name) {
        return Err(format!(
            "it holds an element {}, which dockcal's plots do not use",
            shown(name)
        ));
    }
    let mut r = &rest[name_end..];
    let mut attrs = Vec::new();
    loop {
        r = r.trim_start();
        if let Some(t) = r.strip_prefix("/>") {
            return Ok((name, attrs, true, t));
        }
        if let Some(t) = r.strip_prefix('>') {
            return Ok((name, attrs, false, t));
        }
        let eq = r.find('=').ok_or("a tag that does not close")?;
        let key = r[..eq].trim();
        let q = r[eq + 1..].trim_start();
        let quote = q
            .chars()
            .next()
            .filter(|c| *c == '"' || *c == '\'')
            .ok_or("an unquoted attribute")?;
        let end = q[1..]
            .find(quote)
            .ok_or("an attribute that does not close")?;
        let value = &q[1..1 + end];
        r = &q[end + 2..];
        if key == "xmlns" || key.starts_with("xmlns:") {
            continue; // namespace names are URLs, though nothing loads from them: dropped.
        }
        if !SVG_ATTRIBUTES.contains(&key) {
            return Err(format!(
                "it holds an attribute {} (event handlers, links and styles are not inlined)",
                shown(key)
            ));
        }
        if !plain_value(value) {
            return Err(format!(
                "its attribute {} holds a value that is not plain geometry or colour (a url, or a character other than letters, digits, spaces and .,-+#%())",
                shown(key)
            ));
        }
        attrs.push((key, value));
    }
}

/// An SVG document rebuilt from the elements and attributes dockcal's plots are made of,
/// or why it cannot be: a `<script>`, an `on…` event attribute, an `href` or any other
/// element or attribute, a value that is not plain geometry or colour (`url(…)`), a
/// declaration or CDATA, or tags that do not nest. The XML prolog, comments and
/// namespace attributes are dropped. What is returned holds nothing that runs or loads.
///
/// ```
/// use dockcal::report::sanitize_svg;
/// let s = sanitize_svg("<?xml version=\"1.0\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"2\"><!-- c --><rect x=\"0\"/><text x=\"1\">a &amp; b</text></svg>").unwrap();
/// assert_eq!(s, "<svg width=\"2\"><rect x=\"0\"/><text x=\"1\">a &amp; b</text></svg>");
/// for bad in ["<svg><script>alert(1)</script></svg>", "<svg onload=\"alert(1)\"></svg>",
///             "<svg><image href=\"file:///etc/passwd\"/></svg>", "<svg><rect fill=\"url(http://x/y)\"/></svg>",
///             "<svg><g></svg>", "<svg><![CDATA[x]]></svg>"] {
///     assert!(sanitize_svg(bad).is_err(), "{bad}");
/// }
/// ```
pub fn sanitize_svg(svg: &str) -> Result<String, String> {
    let mut out = String::with_capacity(svg.len());
    let mut open: Vec<&str> = Vec::new();
    let mut done = false;
    let mut rest = svg.trim_start_matches('\u{feff}');
    loop {
        let k = rest.find('<').unwrap_or(rest.len());
        let text = &rest[..k];
        if open.is_empty() {
            if !text.trim().is_empty() {
                return Err("it has text outside its <svg> element".into());
            }
        } else if plain_text(text) {
            out.push_str(text);
        } else {
            return Err("its text holds an `&` that is not a character reference".into());
        }
        rest = &rest[k..];
        if rest.is_empty() {
            break;
        }
        if let Some(r) = rest.strip_prefix("<!--") {
            rest = &r[r.find("-->").ok_or("a comment that does not close")? + 3..];
        } else if let Some(r) = rest.strip_prefix("<?").filter(|_| out.is_empty()) {
            rest = &r[r.find("?>").ok_or("a prolog that does not close")? + 2..];
        } else if rest.starts_with("<!") || rest.starts_with("<?") {
            return Err("it holds a declaration, CDATA or processing instruction".into());
        } else if let Some(r) = rest.strip_prefix("</") {
            let end = r.find('>').ok_or("a tag that does not close")?;
            let name = r[..end].trim();
            if open.pop() != Some(name) {
                return Err(format!("its </{name}> closes no open <{name}>"));
            }
            out.push_str(&format!("</{name}>"));
            done = open.is_empty();
            rest = &r[end + 1..];
        } else {
            if done || (open.is_empty() && !rest.starts_with("<svg")) {
                return Err("it is not one <svg> element".into());
            }
            let (name, attrs, closed, r) = start_tag(&rest[1..])?;
            out.push('<');
            out.push_str(name);
            for (key, value) in attrs {
                out.push_str(&format!(" {key}=\"{value}\""));
            }
            out.push_str(if closed { "/>" } else { ">" });
            if !closed {
                open.push(name);
            }
            done = open.is_empty();
            rest = r;
        }
    }
    if !done || !open.is_empty() {
        return Err("its elements do not close".into());
    }
    Ok(out)
}

/// `x` to `digits` decimals, `none` (what stands for a missing value) when there is none.
fn num(x: Option<f64>, digits: usize, none: &str) -> String {
    x.map_or_else(|| none.to_string(), |x| format!("{x:.digits$}"))
}

/// `x` (arcsec) to 4 decimals, or to 2 significant digits when that would read 0.0000:
/// a model-only residual of 2e-5″ is not zero.
///
/// ```
/// assert_eq!(dockcal::report::arcsec_text(12.21704), "12.2170");
/// assert_eq!(dockcal::report::arcsec_text(0.00002851), "2.9e-5");
/// assert_eq!(dockcal::report::arcsec_text(0.0), "0");
/// ```
pub fn arcsec_text(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.abs() < 0.001 {
        format!("{x:.1e}")
    } else {
        format!("{x:.4}")
    }
}

const AXES: [&str; 3] = ["yaw γ", "roll α", "pitch β"];

const STYLE: &str = "body{font-family:sans-serif;font-size:16px;max-width:1100px;margin:1em auto;padding:0 1em;color:#222}\
h1{font-size:1.5em}h2{border-bottom:2px solid #369;padding-bottom:.2em;margin-top:1.6em}\
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:.25em .6em;text-align:right}\
th{background:#eef}td.l,th.l{text-align:left}.warn{background:#fff3cd;border-left:4px solid #e0a800;padding:.4em .8em;margin:.3em 0}\
.ok{background:#e8f5e9;border-left:4px solid #43a047;padding:.4em .8em;margin:.3em 0}\
.big{font-size:1.25em}figure{margin:.5em 0;overflow-x:auto}figure svg{max-width:100%;height:auto}\
code{background:#f4f4f4;padding:0 .2em;overflow-wrap:anywhere}pre{background:#f4f4f4;padding:.6em;overflow-x:auto}\
figcaption{font-size:14px;color:#444}.sub{font-size:14px;color:#555}\
.box{border:1px solid #369;padding:.3em .8em;margin:.6em 0}.sign{display:flex;align-items:flex-end;gap:.6em;margin:1.4em 0 .4em}\
.sign .blank{flex:1;border-bottom:1px solid #222;min-height:1.2em}.sign .short{flex:0 0 9em}\
@media print{body{max-width:none;margin:0;font-size:11pt}section{break-before:page}h2,h3{break-after:avoid}\
figure,table,tr,.warn,.ok,.box{break-inside:avoid}figure{overflow:visible}\
pre{white-space:pre-wrap;overflow-wrap:anywhere;overflow:visible}}";

/// Renders the report: one self-contained HTML page with the sections
/// `calibration`, `compensation`, `verification`, `certificate`, `inputs` and `next`
/// (their element ids). `run_id` names the run (from `run.json` when there is one).
///
/// ```
/// let f = dockcal::report::ReportFiles { folder: "out".into(), ..Default::default() };
/// let html = dockcal::report::render(&f);
/// assert!(html.starts_with("<!DOCTYPE html>") && html.contains("id=\"calibration\""));
/// assert!(!html.contains("http"));
/// ```
pub fn render(f: &ReportFiles) -> String {
    let mut f = f.clone();
    if f.rig.is_none() {
        f.rig = recorded_rig(&f);
    }
    let f = &f;
    let run_id = f
        .run
        .as_ref()
        .map_or("(no run.json: not made by `dockcal run`)", |r| {
            r.run_id.as_str()
        });
    let name = f.rig.as_deref().unwrap_or("rig not recorded");
    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">");
    h.push_str(&format!(
        "<meta name=\"generator\" content=\"{GENERATOR}\"><title>{} · dockcal report</title><style>{STYLE}</style></head><body>\n",
        escape(name)
    ));
    h.push_str(&format!(
        "<h1>{} · dockcal report</h1><p class=\"sub\">folder <code>{}</code> · run <code>{}</code>{}</p>\n",
        escape(name),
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
    h.push_str(&certificate::section(f));
    h.push_str(&inputs_section(f));
    h.push_str(&next_section(f));
    h.push_str("</body></html>\n");
    h
}

/// What every report says it was made by (its `<meta name="generator">`): `dockcal report`
/// replaces only a file that carries it.
pub const GENERATOR: &str = "dockcal report";

/// The rig's name as the folder's records give it (`run.json`, then the provenance).
fn recorded_rig(f: &ReportFiles) -> Option<String> {
    let from_prov =
        |p: Option<&Provenance>| p.and_then(|p| p.problem.as_ref()).map(|i| i.path.clone());
    f.run
        .as_ref()
        .map(|r| r.problem.path.clone())
        .or_else(|| from_prov(f.calibration.as_ref().and_then(|c| c.provenance.as_ref())))
        .or_else(|| from_prov(f.verify.as_ref().and_then(|v| v.provenance.as_ref())))
        .and_then(|p| rig_name(&p))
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
    let (Some(before), Some(after)) = (b.confidence95_before_arcsec, b.confidence95_worst_arcsec)
    else {
        let parts: Vec<String> = (0..3)
            .map(|k| {
                format!(
                    "{} {}″ → <b>{}″</b>",
                    AXES[k],
                    arcsec_text(b.before.worst_arcsec[k]),
                    arcsec_text(b.after.worst_arcsec[k])
                )
            })
            .collect();
        return format!("<p class=\"big\">Model-only worst |error| over the envelope (the calibration has no covariance, so there is no 95 % bound on the real rig): {}</p>\n", parts.join("; "));
    };
    let mut h = String::from("<p class=\"big\">Expected on the real rig (worst |error| over the envelope, 95 % confidence over the calibration's uncertainty): ");
    let parts: Vec<String> = (0..3)
        .map(|k| format!("{} {:.2}″ → <b>{:.2}″</b>", AXES[k], before[k], after[k]))
        .collect();
    h.push_str(&parts.join("; "));
    h.push_str("</p>\n");
    h
}

/// The largest figure the report inlines (bytes); a larger one is named, not inlined.
pub const MAX_FIGURE_BYTES: usize = 2 << 20;

/// A figure inlined with its caption, or a note where it is missing, too large or not
/// an SVG dockcal draws ([`sanitize_svg`]).
fn figure(svg: Option<&str>, what: &str, file: &str, caption: &str) -> String {
    match svg {
        Some(s) if s.len() <= MAX_FIGURE_BYTES => match sanitize_svg(s) {
            Ok(svg) => format!(
                "<figure>{svg}<figcaption>{} (<code>{file}</code>).</figcaption></figure>\n",
                escape(caption)
            ),
            Err(why) => format!(
                "<p class=\"warn\">The {what} <code>{file}</code> is not inlined: {}.</p>\n",
                escape(&why)
            ),
        },
        Some(s) => format!(
            "<p class=\"warn\">The {what} <code>{file}</code> ({:.1} MB) is too large to inline here; open it beside this report.</p>\n",
            s.len() as f64 / 1e6
        ),
        None => missing(what, file),
    }
}

/// [`figure`], or the note that says why a figure that is there was not read.
fn figure_of(f: &ReportFiles, svg: Option<&str>, what: &str, file: &str, caption: &str) -> String {
    match f.notes.iter().find(|n| svg.is_none() && n.contains(file)) {
        Some(n) => format!(
            "<p class=\"warn\">The {what} is not inlined: {}.</p>\n",
            escape(n)
        ),
        None => figure(svg, what, file, caption),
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
        num(c.identifiability.condition_number, 1, "not computed")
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
    h.push_str(&figure_of(
        f,
        f.residuals_svg.as_deref(),
        "residual plot",
        "residuals.svg",
        "Calibration residuals per attitude axis against each commanded joint angle, on one shared scale; outliers in red",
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
    let mut h = String::from(
        "<table><tr><th class=\"l\">term</th><th>estimate (″)</th><th>± 1σ (″)</th></tr>\n",
    );
    for (param, label) in TERMS {
        let p = &c.parameters[param];
        let (label, none) = if p.fixed {
            (format!("{label}, fixed"), "fixed: not estimated")
        } else {
            (label.to_string(), "not computed")
        };
        h.push_str(&format!(
            "<tr><td class=\"l\">{label}</td><td>{:.3}</td><td>{}</td></tr>\n",
            p.value_arcsec,
            num(p.std_arcsec, 3, none),
        ));
    }
    h.push_str("</table>\n");
    h
}

fn correlation_table(c: &crate::calibrate::CalibrationReport) -> String {
    let mut h = String::from(
        "<p>Correlations of the estimates:</p><table><tr><th class=\"l\">correlation</th>",
    );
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
                num(*v, 3, "none (fixed)")
            ));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    h
}

fn stats_rows(rows: &[(&str, &AxisStats)]) -> String {
    let mut h = String::from("<table><tr><th class=\"l\">errors</th><th>worst yaw (″)</th><th>worst roll (″)</th><th>worst pitch (″)</th><th>RMS yaw (″)</th><th>RMS roll (″)</th><th>RMS pitch (″)</th></tr>\n");
    for (label, s) in rows {
        h.push_str(&format!("<tr><td class=\"l\">{label}</td>"));
        for x in s.worst_arcsec.iter().chain(&s.rms_arcsec) {
            h.push_str(&format!("<td>{}</td>", arcsec_text(*x)));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    h
}

/// The 95 % bounds per axis, before and after, and how much the table cuts them.
fn bounds_table(b: &VerifiedBounds) -> String {
    let (Some(before), Some(after)) = (b.confidence95_before_arcsec, b.confidence95_worst_arcsec)
    else {
        return "<p class=\"warn\">No 95 % bound on the real rig: the calibration has no covariance (the figures below are model-only).</p>\n".into();
    };
    let mut h = String::from("<p>Expected on the real rig: the worst |error| over the envelope with 95 % confidence over the calibration's uncertainty (the fitted rig-error terms, Student-t draws when the fit estimated its noise scale; it leaves out measurement noise, so a log measured with the table reads worse by about the noise's own worst case, and terms not fitted).</p>\n<table><tr><th class=\"l\">axis</th><th>no table (″)</th><th>with the table (″)</th><th>cut</th></tr>\n");
    for k in 0..3 {
        let cut = if after[k] > 0.0 {
            format!("{:.1}×", before[k] / after[k])
        } else {
            "to zero".into()
        };
        h.push_str(&format!(
            "<tr><td class=\"l\">{}</td><td>{:.3}</td><td><b>{:.3}</b></td><td>{cut}</td></tr>\n",
            AXES[k], before[k], after[k]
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
    h.push_str(&figure_of(
        f,
        f.heatmaps_svg.as_deref(),
        "heatmaps",
        "verify_heatmaps.svg",
        "|Attitude error| over the envelope per axis, before and after the table on one log colour scale; pale green where it is at or below the floor (the axis' 95 % bound on the real rig where the calibration has a covariance)",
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
    if let Some(fl) = b.binding_floor_arcsec {
        h.push_str(&format!(
            "<p>Floor the joint range leaves there (model-only worst with the table): yaw {}″, roll {}″, pitch {}″.</p>\n",
            arcsec_text(fl[0]), arcsec_text(fl[1]), arcsec_text(fl[2])
        ));
    }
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
        if w.any() {
            any = true;
            let at = w.at_deg.map_or(String::new(), |[p, t, f]| {
                format!(" (the worst found over the envelope, at ψ = {p:.4}°, θ = {t:.4}°, φ = {f:.4}°)")
            });
            h.push_str(&format!(
                "<p class=\"warn\">The table makes {} worse than no table (by more than 0.01″) at {} verification points, by up to {:.4}″{at}.</p>\n",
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
        i.bytes.map_or("not read".into(), |b| b.to_string())
    )
}

const INPUTS_HEAD: &str = "<table><tr><th class=\"l\">input</th><th class=\"l\">file</th><th class=\"l\">SHA-256</th><th>bytes</th></tr>\n";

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
