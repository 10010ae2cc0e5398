//! The stages' result files as typed values, read back as they were written:
//! `calibration.json` ([`CalibrationFile`]) and `verify.json` ([`VerifyFile`]),
//! each the stage's report with its [`Provenance`] beside it (the key
//! `provenance`, after the report's own keys). A file written before
//! provenance existed reads with `provenance: None`.

use super::provenance::{Provenance, RunInput};
use super::IoError;
use crate::calibrate::CalibrationReport;
use crate::io::sidecar::VerifyReport;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A report with its provenance after its own keys, as written.
#[derive(Serialize)]
struct WithProvenance<'a, T> {
    #[serde(flatten)]
    body: &'a T,
    #[serde(skip_serializing_if = "Option::is_none")]
    provenance: Option<&'a Provenance>,
}

/// The `provenance` key of a result file alone.
#[derive(Deserialize)]
struct ProvenanceKey {
    #[serde(default)]
    provenance: Option<Provenance>,
}

fn to_json<T: Serialize>(body: &T, provenance: Option<&Provenance>) -> String {
    serde_json::to_string_pretty(&WithProvenance { body, provenance }).expect("a report serialises")
}

fn syntax(path: &Path, line: usize, column: usize, message: String) -> IoError {
    IoError::Syntax {
        path: path.to_path_buf(),
        line,
        column,
        message,
    }
}

/// The provenance of the result file `text` (`what`: its kind, for the error).
fn provenance_of(path: &Path, text: &str, what: &str) -> Result<Option<Provenance>, IoError> {
    serde_json::from_str::<ProvenanceKey>(text)
        .map(|k| k.provenance)
        .map_err(|e| {
            syntax(
                path,
                e.line(),
                e.column(),
                format!("not a dockcal {what}: provenance: {e}"),
            )
        })
}

fn read_text(path: &Path) -> Result<String, IoError> {
    super::utf8_text(path, super::read_bytes(path)?)
}

/// `calibration.json`: the calibration and where it comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationFile {
    /// The calibration.
    pub report: CalibrationReport,
    /// Its provenance (`None` in files of earlier versions).
    pub provenance: Option<Provenance>,
}

impl CalibrationFile {
    /// The JSON text: the report's keys, then `provenance`.
    pub fn to_json(&self) -> String {
        to_json(&self.report, self.provenance.as_ref())
    }

    /// Reads the text of `path` back ([`CalibrationReport::from_json`], which
    /// checks it), naming the file, line and column of what is wrong.
    ///
    /// ```
    /// use dockcal::io::results::CalibrationFile;
    /// let p = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/calibration.json"));
    /// let mut f = CalibrationFile::read(p).unwrap();
    /// f.provenance = Some(dockcal::io::provenance::Provenance::new("id-1", "dockcal calibrate"));
    /// let back = CalibrationFile::from_text(p, &f.to_json()).unwrap();
    /// assert_eq!(back, f);
    /// let e = CalibrationFile::from_text(p, "{\n  \"parameters\": 3\n}").unwrap_err();
    /// assert!(e.to_string().contains("calibration.json:2:"), "{e}");
    /// ```
    pub fn from_text(path: &Path, text: &str) -> Result<Self, IoError> {
        let report = CalibrationReport::from_json(text).map_err(|e| {
            syntax(
                path,
                e.line(),
                e.column(),
                format!("not a dockcal calibration: {e}"),
            )
        })?;
        let provenance = provenance_of(path, text, "calibration")?;
        Ok(Self { report, provenance })
    }

    /// Reads `path` ([`CalibrationFile::from_text`]).
    pub fn read(path: &Path) -> Result<Self, IoError> {
        Self::from_text(path, &read_text(path)?)
    }
}

/// `verify.json`: the verification and where it comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct VerifyFile {
    /// The verification.
    pub report: VerifyReport,
    /// Its provenance (`None` in files of earlier versions).
    pub provenance: Option<Provenance>,
}

impl VerifyFile {
    /// The JSON text: the report's keys, then `provenance`.
    pub fn to_json(&self) -> String {
        to_json(&self.report, self.provenance.as_ref())
    }

    /// Reads the text of `path` back, naming the file, line and column of what is wrong.
    ///
    /// ```
    /// use dockcal::io::results::VerifyFile;
    /// let p = std::path::Path::new("verify.json");
    /// let e = VerifyFile::from_text(p, "{\n  \"table\": 1\n}").unwrap_err();
    /// assert!(e.to_string().starts_with("verify.json:2:"), "{e}");
    /// ```
    pub fn from_text(path: &Path, text: &str) -> Result<Self, IoError> {
        let report: VerifyReport = serde_json::from_str(text).map_err(|e| {
            syntax(
                path,
                e.line(),
                e.column(),
                format!("not a dockcal verification: {e}"),
            )
        })?;
        let provenance = provenance_of(path, text, "verification")?;
        Ok(Self { report, provenance })
    }

    /// Reads `path` ([`VerifyFile::from_text`]).
    pub fn read(path: &Path) -> Result<Self, IoError> {
        Self::from_text(path, &read_text(path)?)
    }
}

/// `run.json`: what a `dockcal run` did, and the files it wrote.
///
/// ```
/// use dockcal::io::results::RunRecord;
/// use dockcal::io::provenance::RunInput;
/// let r = RunRecord {
///     run_id: "20261213T203128Z-1a2b3c4d".into(),
///     dockcal_version: "0.1.0".into(),
///     git_commit: Some("unknown".into()),
///     command: "dockcal run".into(),
///     finished_utc: "2026-12-13T20:31:30Z".into(),
///     log: RunInput { path: "builtin:data/sample-rig-log.csv".into(), sha256: Some("ab".into()), bytes: Some(2) },
///     problem: RunInput { path: "builtin:problems/paper-rig.toml".into(), sha256: None, bytes: None },
///     files: vec!["out/calibration.json".into()],
///     notes: vec![],
/// };
/// let back: RunRecord = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
/// assert_eq!(back, r);
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The run id, `YYYYMMDDTHHMMSSZ-HASH8` (UTC time, short hash), the same as the table's
    /// `# run_id:` line and its sidecar's `run_id`.
    pub run_id: String,
    /// The dockcal version that ran.
    pub dockcal_version: String,
    /// The git commit it was built from (`unknown` outside a git checkout; `null` in
    /// records of earlier versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub git_commit: Option<String>,
    /// The command line.
    pub command: String,
    /// When the run finished computing (UTC, ISO 8601).
    pub finished_utc: String,
    /// The rig log.
    pub log: RunInput,
    /// The problem file.
    pub problem: RunInput,
    /// Every file the run wrote (this one last).
    pub files: Vec<String>,
    /// What the run found worth telling (previous files removed, built-in tables used).
    #[serde(default)]
    pub notes: Vec<String>,
}
