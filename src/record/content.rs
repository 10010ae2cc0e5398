//! What goes into a record, from the typed results: the estimates with their full
//! covariance, and the measurement's date and conditions from the log's `#` lines.

use crate::calibrate::CalibrationReport;
use crate::drift::{Estimates, TermValue};
use crate::model::Param;
use crate::terms::{Term, TermUnit};
use std::path::Path;

/// The unit's name as the record writes it.
fn unit_name(u: TermUnit) -> &'static str {
    match u {
        TermUnit::Arcsec => "arcsec",
        TermUnit::Ppm => "ppm",
    }
}

/// Every estimate of a calibration with the full covariance, in the terms' units
/// (arcsec, ppm): the fitted terms in the report's term order (their covariance from
/// the terms' correlations and σ), or the paper's five with the report's covariance.
/// A fixed or undetermined term has no σ and zero covariance.
///
/// ```
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// use dockcal::rig::Measurement;
/// let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let rows: Vec<Measurement> = (0..36).map(|i| {
///     let cmd = JointAngles::from_deg(2.0 * (i % 6) as f64, 2.0 * (i / 6) as f64, 3.0);
///     let mut att = ModelKind::Exact.attitude(&truth, &cmd);
///     att.roll += 1e-6 * ((i * 7 % 5) as f64 - 2.0);
///     Measurement { line: i + 2, cmd, att, sigma: None }
/// }).collect();
/// let rep = dockcal::calibrate::calibrate(&rows, &Default::default()).unwrap();
/// let e = dockcal::record::content::estimates_of(&rep);
/// assert_eq!(e.terms[0].term, "delta1");
/// let s = e.terms[0].sigma.unwrap();
/// assert!((e.covariance[0][0] - s * s).abs() <= 1e-6 * s * s);
/// ```
pub fn estimates_of(rep: &CalibrationReport) -> Estimates {
    let order: Vec<Term> = match &rep.terms {
        Some(t) if !t.term_order.is_empty() && t.correlation.len() == t.term_order.len() => {
            t.term_order.clone()
        }
        _ => return paper_estimates(rep),
    };
    let corr = &rep
        .terms
        .as_ref()
        .map(|t| t.correlation.clone())
        .unwrap_or_default();
    let terms: Vec<TermValue> = order.iter().map(|&t| term_value(rep, t)).collect();
    let n = terms.len();
    let covariance = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    let rho = if i == j {
                        Some(1.0)
                    } else {
                        corr.get(i).and_then(|r| r.get(j)).copied().flatten()
                    };
                    match (terms[i].sigma, terms[j].sigma, rho) {
                        (Some(a), Some(b), Some(r)) => r * a * b,
                        _ => 0.0,
                    }
                })
                .collect()
        })
        .collect();
    Estimates { terms, covariance }
}

/// The paper's five with the report's covariance (arcsec²).
fn paper_estimates(rep: &CalibrationReport) -> Estimates {
    let terms: Vec<TermValue> = Param::ALL
        .iter()
        .map(|&p| term_value(rep, Term::ALL[p.index()]))
        .collect();
    let covariance = (0..terms.len())
        .map(|i| {
            (0..terms.len())
                .map(|j| {
                    rep.covariance_arcsec2
                        .get(i)
                        .and_then(|r| r.get(j))
                        .copied()
                        .flatten()
                        .unwrap_or(0.0)
                })
                .collect()
        })
        .collect();
    Estimates { terms, covariance }
}

/// One term's estimate in its unit.
fn term_value(rep: &CalibrationReport, t: Term) -> TermValue {
    let (value, sigma) = match t.param() {
        Some(p) => (rep.parameters[p].value_arcsec, rep.parameters[p].std_arcsec),
        None => rep
            .parameters
            .extra(t)
            .map_or((0.0, None), |e| (e.value, e.std)),
    };
    TermValue {
        term: t.name().to_string(),
        unit: unit_name(t.unit()).to_string(),
        value,
        sigma,
    }
}

/// The measurement's date and conditions a log states in its leading `#` lines
/// (`# date: 2026-11-02`, `# conditions: 21.4 C, 38 % RH`; the keys `date`,
/// `measured` and `conditions`, case-insensitive; several `conditions` lines are
/// joined by `; `).
///
/// ```
/// let text = "# date: 2026-11-02\n# conditions: 21.4 C\n# Conditions: rig level\npsi_cmd_deg\n# date: late\n";
/// let (date, cond) = dockcal::record::content::log_notes(text);
/// assert_eq!(date.as_deref(), Some("2026-11-02"));
/// assert_eq!(cond.as_deref(), Some("21.4 C; rig level"));
/// ```
pub fn log_notes(text: &str) -> (Option<String>, Option<String>) {
    let mut date = None;
    let mut cond: Vec<String> = Vec::new();
    for line in text.lines() {
        let Some(rest) = line.trim_start().strip_prefix('#') else {
            break;
        };
        let Some((k, v)) = rest.split_once(':') else {
            continue;
        };
        let v = v.trim().to_string();
        match k.trim().to_ascii_lowercase().as_str() {
            "date" | "measured" if date.is_none() && !v.is_empty() => date = Some(v),
            "conditions" if !v.is_empty() => cond.push(v),
            _ => {}
        }
    }
    (date, (!cond.is_empty()).then(|| cond.join("; ")))
}

/// [`log_notes`] of a log file's first 64 kB (a built-in log by its compiled-in text);
/// nothing for the standard input or a file that cannot be read.
///
/// ```
/// let (d, c) = dockcal::record::content::log_file_notes(&dockcal::io::builtin::sample_log());
/// assert!(d.is_none() && c.is_none());
/// ```
pub fn log_file_notes(path: &Path) -> (Option<String>, Option<String>) {
    use std::io::Read;
    if let Some(text) = crate::io::builtin::lookup(path) {
        return log_notes(text);
    }
    if crate::io::is_stdin(path) || !std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
        return (None, None);
    }
    let mut head = Vec::new();
    let read = std::fs::File::open(path).and_then(|f| f.take(1 << 16).read_to_end(&mut head));
    match read {
        Ok(_) => log_notes(&String::from_utf8_lossy(&head)),
        Err(_) => (None, None),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::{Identity, Record};
    use super::*;

    /// A record with made-up estimates (delta1 = `d1`), for the module's tests.
    pub(crate) fn sample_record(run_id: &str, rig: &str, d1: f64) -> Record {
        let t = |term: &str, value: f64| TermValue {
            term: term.into(),
            unit: "arcsec".into(),
            value,
            sigma: Some(0.5),
        };
        Record {
            run_id: run_id.into(),
            kind: "run".into(),
            identity: Identity {
                rig_id: rig.into(),
                operator: Some("op".into()),
                ..Default::default()
            },
            measured: Some("2026-11-02".into()),
            conditions: None,
            recorded_utc: format!("2026-12-24T00:00:{}Z", &run_id[run_id.len() - 2..]),
            command: "dockcal run".into(),
            dockcal_version: "0.1.0".into(),
            git_commit: "abc".into(),
            log: None,
            problem: None,
            model: Some("exact".into()),
            loss: Some("huber".into()),
            terms: Some("paper".into()),
            estimates: Some(Estimates {
                terms: vec![t("delta1", d1), t("delta2", -18.0)],
                covariance: vec![vec![0.25, 0.05], vec![0.05, 0.25]],
            }),
            files: vec![
                crate::io::provenance::RunInput::of_bytes(Path::new("out/calibration.json"), b"{}"),
                crate::io::provenance::RunInput::of_bytes(Path::new("out/compensation.csv"), b"#"),
            ],
            verification: Some(serde_json::json!({"worst_arcsec": [1.0, 2.0, 3.0]})),
            as_found: None,
            drift: None,
        }
    }

    #[test]
    fn notes_stop_at_the_header() {
        let (d, c) = log_notes("psi_cmd_deg\n# date: x\n");
        assert!(d.is_none() && c.is_none());
    }
}
