//! The report's certificate section, in the shape of ISO/IEC 17025 §7.8.4: who and
//! what was calibrated, when and in what conditions, each result with its expanded
//! uncertainty and budget (docs/MODEL.md §15), as found and as left, the decision
//! rule with a conformity statement, and a sign-off block.

use super::{arcsec_text, escape, ReportFiles, AXES, TERMS};
use crate::calibrate::{CalibrationReport, CovarianceMethod};
use crate::certificate::{
    compensated_budget, decide, simple_acceptance, term_budget, Budget, CompensatedInputs,
    TermInputs,
};
use crate::compensate::AxisStats;
use crate::io::sidecar::VerifiedBounds;
use crate::model::Param;
use serde::{Deserialize, Serialize};

/// What the certificate needs beyond the folder's result files: identities, the
/// measurement's date and conditions, the tolerance and the instrument's stated
/// uncertainty (from the problem file and the record), and as found.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CertificateInputs {
    /// The rig (`[rig] id`, else its name).
    pub rig_id: Option<String>,
    /// The instrument (`[instrument] id`).
    pub instrument_id: Option<String>,
    /// Its serial number.
    pub instrument_serial: Option<String>,
    /// Its own calibration certificate's reference.
    pub instrument_certificate: Option<String>,
    /// The operator (`--operator`).
    pub operator: Option<String>,
    /// When the log was measured (its `# date:` line or `--measured`).
    pub measured: Option<String>,
    /// The conditions (its `# conditions:` lines or `--conditions`).
    pub conditions: Option<String>,
    /// The tolerance on |δ₁| and |δ₂| (arcsec; the problem file's
    /// `nonorthogonality_tolerance_arcsec`).
    pub tolerance_arcsec: Option<f64>,
    /// The instrument's stated noise per axis (arcsec, 1σ; `[instrument] noise_arcsec`).
    pub instrument_noise_arcsec: Option<[f64; 3]>,
    /// As found, when a table was deployed on record.
    pub as_found: Option<AsFound>,
    /// As left, measured, from the record (`verify --log … --record` of this run's
    /// table), used when the folder's `verify.json` has no measured log.
    pub as_left_measured: Option<AsLeftMeasured>,
    /// Where these came from, in plain words (the record, the problem file).
    pub source: String,
}

/// As found: the table on the controller (the rig's latest deployment on record),
/// verified against the new calibration; beside it this run's table (as left,
/// predicted). The record keeps it as written here (`as_found` of a record).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AsFound {
    /// The record whose table was deployed.
    pub deployed_run: String,
    /// When it was marked deployed.
    pub deployed_utc: String,
    /// The table's path, as recorded.
    pub table: String,
    /// Its SHA-256, as recorded.
    pub table_sha256: Option<String>,
    /// The deployed table verified against the new calibration.
    pub as_found: VerifiedBounds,
    /// The new table's own verification (predicted).
    pub as_left_predicted: VerifiedBounds,
}

/// As left, measured, as `verify --record` keeps it: the measured errors with the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AsLeftMeasured {
    /// The verification's record.
    pub verify_run: String,
    /// The measured errors with the table (worst, RMS, mean per axis).
    pub stats: AxisStats,
    /// The measured log's rows.
    pub rows: usize,
}

/// `Some(text)` escaped, or what stands for a value not stated.
fn stated(v: Option<&str>, none: &str) -> String {
    v.filter(|s| !s.trim().is_empty())
        .map_or_else(|| format!("<i>{none}</i>"), escape)
}

/// Degrees of freedom as printed: one decimal below 100, whole above, "> 10⁶" beyond
/// (where k₉₅ is the normal's to 1e-6), "∞" when exact.
fn dof_text(nu: f64) -> String {
    if !nu.is_finite() {
        "∞".into()
    } else if nu > 1e6 {
        "> 10⁶".into()
    } else if nu >= 100.0 {
        format!("{nu:.0}")
    } else {
        format!("{nu:.1}")
    }
}

/// The certificate section (`id="certificate"`).
pub(super) fn section(f: &ReportFiles) -> String {
    let mut h = String::from(
        "<section id=\"certificate\"><h2>Certificate of calibration</h2>\n\
         <p class=\"sub\">In the shape of ISO/IEC 17025 §7.8.4. Definitions: docs/MODEL.md §15.</p>\n",
    );
    let empty = CertificateInputs::default();
    let ci = f.certificate.as_ref().unwrap_or(&empty);
    h.push_str(&identification(f, ci));
    let Some(c) = f.calibration.as_ref().map(|c| &c.report) else {
        h.push_str("<p class=\"warn\">No results: <code>calibration.json</code> is not in this folder.</p>\n");
        h.push_str(&sign_off());
        h.push_str("</section>\n");
        return h;
    };
    h.push_str(&results(c, ci));
    h.push_str(&found_left(f, c, ci));
    h.push_str(&sign_off());
    h.push_str("</section>\n");
    h
}

fn identification(f: &ReportFiles, ci: &CertificateInputs) -> String {
    let run = f.run.as_ref();
    let rows = [
        ("rig", stated(ci.rig_id.as_deref().or(f.rig.as_deref()), "not identified")),
        (
            "instrument",
            format!(
                "{}, serial {}",
                stated(ci.instrument_id.as_deref(), "not identified ([instrument] id)"),
                stated(ci.instrument_serial.as_deref(), "not stated")
            ),
        ),
        (
            "instrument's own calibration",
            stated(
                ci.instrument_certificate.as_deref(),
                "no certificate reference stated ([instrument] certificate): traceability not shown",
            ),
        ),
        ("operator", stated(ci.operator.as_deref(), "not stated (--operator)")),
        (
            "date of measurement",
            stated(ci.measured.as_deref(), "not stated (the log's # date: line or --measured)"),
        ),
        (
            "conditions",
            stated(ci.conditions.as_deref(), "not stated (the log's # conditions: lines or --conditions)"),
        ),
        (
            "date of issue",
            stated(run.map(|r| r.finished_utc.as_str()), "not recorded (no run.json)"),
        ),
        (
            "run",
            stated(run.map(|r| r.run_id.as_str()), "no run.json"),
        ),
        (
            "log (SHA-256)",
            stated(
                run.and_then(|r| r.log.sha256.as_deref()),
                "not recorded",
            ),
        ),
        (
            "method",
            format!(
                "dockcal {} (git {}), the exact chain of docs/MODEL.md §2 fitted by weighted least squares (§8.1)",
                escape(run.map_or(crate::io::provenance::VERSION, |r| r.dockcal_version.as_str())),
                escape(run.and_then(|r| r.git_commit.as_deref()).unwrap_or("not recorded"))
            ),
        ),
        ("identities from", stated(Some(ci.source.as_str()), "not recorded: no record and no problem file read")),
    ];
    let mut h = String::from("<h3>Identification</h3>\n<table class=\"ident\">\n");
    for (k, v) in rows {
        h.push_str(&format!(
            "<tr><th class=\"l\">{k}</th><td class=\"l\">{v}</td></tr>\n"
        ));
    }
    h.push_str("</table>\n");
    h
}

/// The reduced χ² of the fit against the stated noise, when the covariance was formed
/// from that noise alone (`InverseNormal`); `None` when it is scaled by the residuals.
fn chi2_reduced(c: &CalibrationReport) -> Option<(f64, f64)> {
    if c.covariance_method != Some(CovarianceMethod::InverseNormal) {
        return None;
    }
    if let Some(x) = c
        .chi2
        .as_ref()
        .and_then(|x| x.chi2.map(|v| (v / x.dof, x.dof)))
    {
        return Some(x);
    }
    let (s, n) = c
        .chi2_per_axis
        .iter()
        .filter_map(|a| a.chi2.map(|v| (v, a.dof)))
        .fold((0.0, 0.0), |(s, n), (v, d)| (s + v, n + d));
    (n > 0.0).then(|| (s / n, n))
}

/// The instrument's stated standard uncertainty of a reading: the largest axis' noise,
/// as the fit used it (a `--noise-arcsec` given to the fit overrides the problem file),
/// else the problem file's.
fn instrument_u(c: &CalibrationReport, ci: &CertificateInputs) -> Option<f64> {
    reading_noise(c, ci).map(|n| n.iter().cloned().fold(0.0, f64::max))
}

/// The stated noise of a reading per axis (arcsec): the fit's, else the problem file's.
fn reading_noise(c: &CalibrationReport, ci: &CertificateInputs) -> Option<[f64; 3]> {
    c.instrument_noise_arcsec
        .as_ref()
        .map(|n| [n.yaw, n.roll, n.pitch])
        .or(ci.instrument_noise_arcsec)
}

fn results(c: &CalibrationReport, ci: &CertificateInputs) -> String {
    let dof = c.std_dof.unwrap_or(f64::INFINITY);
    let chi = chi2_reduced(c);
    let inst = instrument_u(c, ci);
    let mut table = String::from(
        "<h3>Results</h3>\n<table class=\"results\"><tr><th class=\"l\">term</th><th>estimate (″)</th><th>u_c (″)</th><th>ν_eff</th><th>U, k = 2 (″)</th><th>k for 95 % at ν_eff</th><th>U95 (″)</th><th>tolerance (″)</th><th class=\"l\">conformity</th></tr>\n",
    );
    let mut budgets = String::new();
    let mut decided = Vec::new();
    for (param, label) in TERMS {
        let p = &c.parameters[param];
        let Some(sigma) = p.std_arcsec.filter(|_| !p.fixed) else {
            table.push_str(&format!(
                "<tr><td class=\"l\">{label}</td><td>{:.3}</td><td colspan=\"7\" class=\"l\">{}</td></tr>\n",
                p.value_arcsec,
                if p.fixed { "fixed: not a result" } else { "no σ: not determined" }
            ));
            continue;
        };
        let b = match term_budget(&TermInputs {
            sigma_fit: sigma,
            dof_fit: dof,
            chi2_reduced: chi.map(|c| c.0),
            chi2_dof: chi.map_or(f64::INFINITY, |c| c.1),
            instrument_u: inst,
        }) {
            Ok(b) => b,
            Err(e) => {
                table.push_str(&format!(
                    "<tr><td class=\"l\">{label}</td><td>{:.3}</td><td colspan=\"7\" class=\"l\">no budget: {}</td></tr>\n",
                    p.value_arcsec,
                    escape(&e.to_string())
                ));
                continue;
            }
        };
        let tol = ci
            .tolerance_arcsec
            .filter(|_| matches!(param, Param::Delta1 | Param::Delta2));
        let conformity = match tol {
            Some(t) => {
                // The guard band is the 95 % interval: U95 = k95·u_c, never below k = 2.
                let d = decide(p.value_arcsec, b.expanded_k2.max(b.expanded_95), t);
                decided.push((label, d, simple_acceptance(p.value_arcsec, t)));
                format!("<b>{d}</b>")
            }
            None => "no tolerance stated for this term".into(),
        };
        table.push_str(&format!(
            "<tr><td class=\"l\">{label}</td><td>{:.3}</td><td>{:.3}</td><td>{}</td><td><b>{:.3}</b></td><td>{:.3}</td><td>{:.3}</td><td>{}</td><td class=\"l\">{conformity}</td></tr>\n",
            p.value_arcsec,
            b.combined,
            dof_text(b.dof_eff),
            b.expanded_k2,
            b.k95,
            b.expanded_95,
            tol.map_or("none".into(), |t| format!("±{t:.1}")),
        ));
        budgets.push_str(&budget_table(label, &b));
    }
    table.push_str("</table>\n");
    let mut h = table;
    h.push_str(&decision_rule(ci, &decided));
    h.push_str("<h3>Uncertainty budgets of the terms</h3>\n");
    h.push_str(&budgets);
    h
}

fn budget_table(label: &str, b: &Budget) -> String {
    let mut h = format!(
        "<table class=\"budget\"><tr><th class=\"l\" colspan=\"6\">{label}: budget</th></tr>\n<tr><th class=\"l\">component</th><th>type</th><th class=\"l\">distribution</th><th>u_i (″)</th><th>ν_i</th><th class=\"l\">assumes</th></tr>\n"
    );
    for c in &b.components {
        h.push_str(&format!(
            "<tr><td class=\"l\">{}</td><td>{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td></tr>\n",
            escape(&c.source),
            c.evaluation,
            c.distribution,
            arcsec_text(c.u),
            dof_text(c.dof),
            escape(&c.note)
        ));
    }
    h.push_str(&format!(
        "<tr><th class=\"l\">combined</th><td>u_c</td><td class=\"l\">root sum of squares</td><td><b>{}</b></td><td>{}</td><td class=\"l\">U = 2·u_c = {} ″; at 95 %, k = {:.3}: {} ″</td></tr>\n</table>\n",
        arcsec_text(b.combined),
        dof_text(b.dof_eff),
        arcsec_text(b.expanded_k2),
        b.k95,
        arcsec_text(b.expanded_95)
    ));
    h
}

fn decision_rule(
    ci: &CertificateInputs,
    decided: &[(&str, crate::certificate::Decision, bool)],
) -> String {
    let Some(t) = ci.tolerance_arcsec else {
        return "<div class=\"box\"><p><b>Decision rule:</b> none applied: no tolerance was read (the problem file's <code>nonorthogonality_tolerance_arcsec</code>), so no conformity is stated.</p></div>\n".into();
    };
    let mut h = format!(
        "<div class=\"box\"><p><b>Decision rule</b> (ILAC-G8:09, guard band w = U: the 95 % interval, U = max(k95, 2)·u_c, so that a low ν_eff widens it): against the tolerance |δ| ≤ {t:.1}″ of the problem file, a result is a <b>pass</b> when |x| + U ≤ {t:.1}″, a <b>fail</b> when |x| − U > {t:.1}″, and <b>conditional</b> (conditional pass or conditional fail, by which side of the limit the value lies) when the interval x ± U straddles the limit. For comparison, ILAC-G8:2019's simple acceptance (w = 0) accepts when |x| ≤ {t:.1}″.</p>\n<p><b>Conformity statement:</b> "
    );
    let parts: Vec<String> = decided
        .iter()
        .map(|(l, d, simple)| {
            format!(
                "{} <b>{d}</b> (simple acceptance: {})",
                escape(l),
                if *simple { "accept" } else { "reject" }
            )
        })
        .collect();
    if parts.is_empty() {
        h.push_str("no result with a tolerance was determined.");
    } else {
        h.push_str(&parts.join("; "));
        h.push('.');
    }
    h.push_str(
        " Other terms have no tolerance in the problem file and carry no statement.</p></div>\n",
    );
    h
}

/// One compensated-error row: a result per axis with its budget's U.
struct Row {
    what: String,
    values: [f64; 3],
    budgets: Vec<Option<Budget>>,
}

/// As left, measured: the folder's `verify.json` after `verify --log`, else the record's
/// `verify --record` attached to this run: the errors, the rows and where from.
type Measured<'a> = (&'a AxisStats, usize, String);

fn measured_of<'a>(f: &'a ReportFiles, ci: &'a CertificateInputs) -> Option<Measured<'a>> {
    f.verify
        .as_ref()
        .and_then(|v| v.report.measured.as_ref())
        .map(|m| {
            (
                &m.measured_after,
                m.n_rows,
                String::from("verify --log, this folder"),
            )
        })
        .or_else(|| {
            ci.as_left_measured.as_ref().map(|m| {
                (
                    &m.stats,
                    m.rows,
                    format!("verify --log, record {}", escape(&m.verify_run)),
                )
            })
        })
}

/// The compensated-error results with their budgets (docs/MODEL.md §15.3).
fn result_rows(
    f: &ReportFiles,
    c: &CalibrationReport,
    ci: &CertificateInputs,
    measured: Option<&Measured>,
) -> Vec<Row> {
    let dof = c.std_dof.unwrap_or(f64::INFINITY);
    let left = super::bounds(f);
    let modelled = |what: &str, b: &VerifiedBounds, floor: bool| Row {
        what: what.into(),
        values: b.after.worst_arcsec,
        budgets: (0..3)
            .map(|k| {
                let w = b.after.worst_arcsec[k];
                compensated_budget(&CompensatedInputs {
                    value: w,
                    bound95: b.confidence95_worst_arcsec.map(|x| x[k]),
                    dof_fit: dof,
                    floor: floor.then_some(w),
                    noise: None,
                })
                .ok()
            })
            .collect(),
    };
    let mut rows = Vec::new();
    if let Some(a) = &ci.as_found {
        rows.push(modelled(
            "as found (the deployed table, against this calibration)",
            &a.as_found,
            false,
        ));
    }
    if let Some(b) = left {
        rows.push(modelled("as left, predicted (this table)", b, true));
    }
    if let Some((m, n, from)) = measured {
        // A statistic of the readings (the worst of n, each with its reading noise), not
        // an estimate of the rig's error: it gets no uncertainty budget (see below).
        rows.push(Row {
            what: format!("as left, measured ({from}): worst |reading error| of {n} readings, reading noise included"),
            values: m.worst_arcsec,
            budgets: vec![None, None, None],
        })
    }
    rows
}

fn found_left(f: &ReportFiles, c: &CalibrationReport, ci: &CertificateInputs) -> String {
    let measured = measured_of(f, ci);
    let rows = result_rows(f, c, ci, measured.as_ref());
    let mut h = String::from("<h3>As found and as left</h3>\n");
    if ci.as_found.is_none() {
        h.push_str("<p>As found: <i>no table of this rig was deployed on record</i> (<code>dockcal history deploy RUN</code> marks the table on the controller), so there is no as-found figure.</p>\n");
    } else if let Some(a) = &ci.as_found {
        h.push_str(&format!(
            "<p>As found: the table of run <code>{}</code> (<code>{}</code>, deployed {}) verified against this calibration.</p>\n",
            escape(&a.deployed_run),
            escape(&a.table),
            escape(&a.deployed_utc)
        ));
    }
    if measured.is_none() {
        h.push_str("<p>As left, measured: <i>not yet</i>: measure with this table applied and run <code>dockcal verify --log</code> into this folder, then <code>dockcal report</code>.</p>\n");
    }
    if rows.is_empty() {
        return h;
    }
    h.push_str(
        "<table class=\"found-left\"><tr><th class=\"l\">worst |error| over the envelope</th>",
    );
    for a in AXES {
        h.push_str(&format!(
            "<th>{a} (″)</th><th>U, k = 2 (″)</th><th>ν_eff, k95</th>"
        ));
    }
    h.push_str("</tr>\n");
    for r in &rows {
        h.push_str(&format!("<tr><td class=\"l\">{}</td>", r.what));
        for k in 0..3 {
            match &r.budgets[k] {
                Some(b) => h.push_str(&format!(
                    "<td><b>{}</b></td><td>{}</td><td>{}, {:.2}</td>",
                    arcsec_text(r.values[k]),
                    arcsec_text(b.expanded_k2),
                    dof_text(b.dof_eff),
                    b.k95
                )),
                None => h.push_str(&format!(
                    "<td><b>{}</b></td><td>–</td><td>–</td>",
                    arcsec_text(r.values[k])
                )),
            }
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n<p class=\"sub\">Budgets of these results (docs/MODEL.md §15.3): the calibration's uncertainty through the table, (95 % bound − value)/1.645, Type A on the fit's degrees of freedom; the table's interpolation floor, rectangular over ± the model-only worst |error| with the table (as left); no budget for the measured row: the worst of N readings is biased up by about √(2 ln N) reading σ and is not the rig's error with the table (compare it with the predicted bound widened by that much noise; the RMS below, against the reading noise, says more). No tolerance is stated for these results: no conformity statement.</p>\n");
    if let Some((m, n, _)) = &measured {
        h.push_str(&format!(
            "<p>Measured residual error with the table (as left): worst |error| yaw {}″, roll {}″, pitch {}″; RMS yaw {}″, roll {}″, pitch {}″, over {n} rows.</p>\n",
            arcsec_text(m.worst_arcsec[0]),
            arcsec_text(m.worst_arcsec[1]),
            arcsec_text(m.worst_arcsec[2]),
            arcsec_text(m.rms_arcsec[0]),
            arcsec_text(m.rms_arcsec[1]),
            arcsec_text(m.rms_arcsec[2]),
        ));
    }
    h
}

fn sign_off() -> String {
    let line = |what: &str| {
        format!("<div class=\"sign\"><span class=\"who\">{what}</span><span class=\"blank\">&nbsp;</span><span class=\"who\">date</span><span class=\"blank short\">&nbsp;</span></div>\n")
    };
    format!(
        "<div class=\"box signoff\"><h3>Sign-off</h3>\n{}{}</div>\n",
        line("performed by"),
        line("reviewed by")
    )
}
