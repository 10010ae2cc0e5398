//! A record as rows, the same for every backend: the run row's columns (all text) in
//! one order, and the record read back from them with its estimates and files.

use super::{Identity, Record, RecordError};
use crate::drift::{Estimates, TermValue};
use crate::io::provenance::RunInput;
use std::path::Path;

/// The run columns a record is written to and read from, in order (all text).
pub(super) const RUN_COLUMNS: &str = "run_id, kind, rig_id, instrument_id, instrument_serial, \
    instrument_certificate, operator, measured, conditions, recorded_utc, command, \
    dockcal_version, git_commit, log_json, problem_json, model, loss, terms, \
    covariance_json, verification_json, as_found_json, drift_json";

/// How many [`RUN_COLUMNS`] there are.
pub(super) const N_RUN_COLUMNS: usize = 22;

fn to_json<T: serde::Serialize>(v: &Option<T>) -> Option<String> {
    v.as_ref().and_then(|v| serde_json::to_string(v).ok())
}

/// The run row of a record, in [`RUN_COLUMNS`]' order.
pub(super) fn run_values(r: &Record) -> [Option<String>; N_RUN_COLUMNS] {
    let i = &r.identity;
    let s = |v: &str| Some(v.to_string());
    let cov = r.estimates.as_ref().map(|e| &e.covariance);
    [
        s(&r.run_id),
        s(&r.kind),
        s(&i.rig_id),
        i.instrument_id.clone(),
        i.instrument_serial.clone(),
        i.instrument_certificate.clone(),
        i.operator.clone(),
        r.measured.clone(),
        r.conditions.clone(),
        s(&r.recorded_utc),
        s(&r.command),
        s(&r.dockcal_version),
        s(&r.git_commit),
        to_json(&r.log),
        to_json(&r.problem),
        r.model.clone(),
        r.loss.clone(),
        r.terms.clone(),
        to_json(&cov),
        to_json(&r.verification),
        to_json(&r.as_found),
        to_json(&r.drift),
    ]
}

/// A record read back from its run row (in [`RUN_COLUMNS`]' order), its estimates and
/// its files; `path` names the database in an error.
pub(super) fn record_from(
    path: &Path,
    mut c: Vec<Option<String>>,
    terms: Vec<TermValue>,
    files: Vec<RunInput>,
) -> Result<Record, RecordError> {
    c.resize(N_RUN_COLUMNS, None);
    let mut take = |k: usize| c[k].take();
    let run_id = take(0).unwrap_or_default();
    let json =
        |col: &str, text: Option<String>| -> Result<Option<serde_json::Value>, RecordError> {
            text.as_deref()
                .map(serde_json::from_str)
                .transpose()
                .map_err(|e| RecordError::Json {
                    path: path.to_path_buf(),
                    run_id: run_id.clone(),
                    column: col.to_string(),
                    source: e,
                })
        };
    let identity = Identity {
        rig_id: take(2).unwrap_or_default(),
        instrument_id: take(3),
        instrument_serial: take(4),
        instrument_certificate: take(5),
        operator: take(6),
    };
    let estimates = match json("covariance_json", take(18))? {
        None => None,
        Some(cov) => Some(Estimates {
            terms,
            covariance: serde_json::from_value(cov).map_err(|e| RecordError::Json {
                path: path.to_path_buf(),
                run_id: run_id.clone(),
                column: "covariance_json".into(),
                source: e,
            })?,
        }),
    };
    Ok(Record {
        kind: take(1).unwrap_or_default(),
        identity,
        measured: take(7),
        conditions: take(8),
        recorded_utc: take(9).unwrap_or_default(),
        command: take(10).unwrap_or_default(),
        dockcal_version: take(11).unwrap_or_default(),
        git_commit: take(12).unwrap_or_default(),
        log: json("log_json", take(13))?.and_then(|v| serde_json::from_value(v).ok()),
        problem: json("problem_json", take(14))?.and_then(|v| serde_json::from_value(v).ok()),
        model: take(15),
        loss: take(16),
        terms: take(17),
        estimates,
        files,
        verification: json("verification_json", take(19))?,
        as_found: json("as_found_json", take(20))?,
        drift: json("drift_json", take(21))?,
        run_id,
    })
}
