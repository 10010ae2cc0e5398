//! The rig's record: every calibration kept in an SQLite database (README,
//! "The rig's record").
//!
//! A [`Record`] is what one command (`run`, `calibrate --record`) made of one rig:
//! who (rig, instrument, operator), when and in what conditions it was measured,
//! from what (the log's and problem's SHA-256, the version and git commit), what
//! it found (every estimate with the full covariance, the terms and loss), what it
//! wrote (each committed file with its SHA-256) and the verification's figures.
//! [`Store`] keeps records in one database file (`store.rs`: schema versions and
//! migrations, WAL, a busy timeout, one transaction a record) or, with the `postgres`
//! feature, in a PostgreSQL server shared by a lab's rigs and stations (`pg.rs`: the
//! same schema and versions, one transaction a record). The drift test between two
//! records is [`crate::drift`]'s.
//!
//! This module converts between the database and these types, and builds a
//! record from the typed results ([`content`]); it computes nothing of its own.

mod backend;
pub mod content;
pub mod export;
#[cfg(feature = "postgres")]
mod pg;
#[cfg(feature = "postgres")]
pub use pg::pg_schema_v1;
mod rows;
mod store;

pub use backend::{is_server_url, Deployment, Store};
pub use store::{CURRENT_VERSION, SCHEMA_V1};

use crate::drift::{Drift, Estimates};
use crate::io::provenance::RunInput;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The environment variable that names the database when `--db` is not given.
pub const DB_ENV: &str = "DOCKCAL_DB";

/// A test hook, documented as one (README, "The rig's record"): when set to a number of
/// milliseconds, [`Store::insert`] sleeps that long inside the record's open transaction,
/// after its first rows, so that a test can kill the process mid-record. Never set it
/// in production.
pub const TEST_PAUSE_ENV: &str = "DOCKCAL_TEST_PAUSE_IN_RECORD_MS";

/// The [`TEST_PAUSE_ENV`] test hook.
fn test_pause() {
    if let Some(ms) = std::env::var(TEST_PAUSE_ENV)
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
    {
        std::thread::sleep(std::time::Duration::from_millis(ms));
    }
}

/// A database URL as it may be shown: its password (if any) replaced by `***`.
///
/// ```
/// assert_eq!(dockcal::record::redacted("postgres://lab:pw@db1/rec"), "postgres://lab:***@db1/rec");
/// assert_eq!(dockcal::record::redacted("postgres://lab@db1/rec"), "postgres://lab@db1/rec");
/// ```
pub fn redacted(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let auth_end = rest.find(['/', '?']).unwrap_or(rest.len());
    match rest[..auth_end].rfind('@') {
        Some(at) => match rest[..at].split_once(':') {
            Some((user, _)) => format!("{scheme}://{user}:***{}", &rest[at..]),
            None => url.to_string(),
        },
        None => url.to_string(),
    }
}

/// The record's errors.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file at the database path is not a dockcal record (another program's file,
    /// or another program's SQLite database).
    #[error("{path}: not a dockcal record database ({why}); it was not changed")]
    Foreign {
        /// The database path.
        path: PathBuf,
        /// What was found.
        why: String,
    },
    /// The database cannot be read as SQLite (corrupt).
    #[error("{path}: the record database cannot be read ({source}); it was not changed")]
    Corrupt {
        /// The database path.
        path: PathBuf,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// Written by a newer dockcal.
    #[error("{path}: record schema version {found}, newer than this dockcal's {known}; use a newer dockcal")]
    Newer {
        /// The database path.
        path: PathBuf,
        /// The file's version.
        found: i64,
        /// This build's version.
        known: i64,
    },
    /// A failure of SQLite while reading or writing (a full disk, a lock held too long).
    #[error("{path}: {what}: {source}")]
    Sqlite {
        /// The database path.
        path: PathBuf,
        /// What was being done.
        what: String,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// A run id or term the database does not hold, or a request it cannot answer.
    #[error("{path}: {what}")]
    NotFound {
        /// The database path.
        path: PathBuf,
        /// What is missing.
        what: String,
    },
    /// A JSON column that does not read back.
    #[error("{path}: run {run_id}: the stored {column} does not read back: {source}")]
    Json {
        /// The database path.
        path: PathBuf,
        /// The run.
        run_id: String,
        /// The column.
        column: String,
        /// The parse error.
        source: serde_json::Error,
    },
    /// A PostgreSQL URL given to a dockcal built without the `postgres` feature.
    #[error("{path}: this dockcal was built without PostgreSQL support; rebuild it with `--features postgres` (cargo build/install), or give --db a file path for SQLite")]
    NoPostgres {
        /// The URL (without its password).
        path: PathBuf,
    },
    /// A PostgreSQL URL that does not parse, or a server that cannot be reached or
    /// refuses the connection (within the connect timeout).
    #[cfg(feature = "postgres")]
    #[error("{path}: cannot connect to the PostgreSQL server ({what}): {why}")]
    Connect {
        /// The URL (without its password).
        path: PathBuf,
        /// What was tried.
        what: String,
        /// The client's error.
        why: String,
    },
    /// A failure of the PostgreSQL server while reading or writing.
    #[cfg(feature = "postgres")]
    #[error("{path}: {what}: {source}")]
    Postgres {
        /// The URL (without its password).
        path: PathBuf,
        /// What was being done.
        what: String,
        /// The client's error.
        source: postgres::Error,
    },
    /// The database path cannot be inspected.
    #[error("{path}: {source}")]
    Io {
        /// The database path.
        path: PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
}

impl RecordError {
    /// Whether the error is the user's input (exit 2) rather than a system failure.
    ///
    /// ```
    /// let e = dockcal::record::RecordError::NotFound { path: "d.db".into(), what: "no run x".into() };
    /// assert!(e.is_bad_input());
    /// ```
    pub fn is_bad_input(&self) -> bool {
        match self {
            RecordError::Sqlite { .. } | RecordError::Io { .. } => false,
            #[cfg(feature = "postgres")]
            RecordError::Postgres { .. } => false,
            _ => true,
        }
    }
}

/// Who: the rig, the instrument (and its own calibration reference) and the operator.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Identity {
    /// The rig (`[rig] id`, else its name).
    pub rig_id: String,
    /// The instrument (`[instrument] id`).
    pub instrument_id: Option<String>,
    /// Its serial number (`[instrument] serial`).
    pub instrument_serial: Option<String>,
    /// Its calibration certificate (`[instrument] certificate`).
    pub instrument_certificate: Option<String>,
    /// The operator (`--operator`).
    pub operator: Option<String>,
}

/// One record: what one command made of one rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// The run id (the same as the outputs' `run_id`).
    pub run_id: String,
    /// The command that recorded it: `run`, `calibrate`.
    pub kind: String,
    /// Who.
    pub identity: Identity,
    /// When the log was measured (its `# date:` line or `--measured`), as written.
    pub measured: Option<String>,
    /// The conditions (its `# conditions:` lines or `--conditions`).
    pub conditions: Option<String>,
    /// When the record was made (UTC, ISO 8601).
    pub recorded_utc: String,
    /// The command line.
    pub command: String,
    /// The dockcal version.
    pub dockcal_version: String,
    /// The git commit it was built from.
    pub git_commit: String,
    /// The log, with its SHA-256.
    pub log: Option<RunInput>,
    /// The problem file, with its SHA-256.
    pub problem: Option<RunInput>,
    /// The model fitted (`exact`, `closed`).
    pub model: Option<String>,
    /// The loss.
    pub loss: Option<String>,
    /// The term families fitted (`paper,mount`).
    pub terms: Option<String>,
    /// Every estimate with the full covariance.
    pub estimates: Option<Estimates>,
    /// Every file the command committed, with its SHA-256.
    pub files: Vec<RunInput>,
    /// The verification's figures (verify.json's `model` bounds), when there was one.
    pub verification: Option<serde_json::Value>,
    /// As found: the deployed table evaluated against this calibration, when one was
    /// deployed (schema version 2).
    #[serde(default)]
    pub as_found: Option<serde_json::Value>,
    /// The drift test against the rig's previous record, when there was one (schema
    /// version 2).
    #[serde(default)]
    pub drift: Option<serde_json::Value>,
}

/// The short form `history list` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The run id.
    pub run_id: String,
    /// `run`, `calibrate`.
    pub kind: String,
    /// The rig.
    pub rig_id: String,
    /// When recorded.
    pub recorded_utc: String,
    /// When measured.
    pub measured: Option<String>,
    /// The operator.
    pub operator: Option<String>,
    /// Whether a table of this record is deployed now (the rig's latest deployment).
    pub deployed: bool,
}

/// The record database at `path`, which must exist: reading the record never makes one.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let db = dir.path().join("d.db");
/// let e = dockcal::record::open_existing(&db).err().unwrap();
/// assert!(e.to_string().contains("no record database there"));
/// dockcal::record::Store::open(&db).unwrap();
/// assert!(dockcal::record::open_existing(&db).is_ok());
/// ```
pub fn open_existing(path: &Path) -> Result<Store, RecordError> {
    if !is_server_url(path) && std::fs::symlink_metadata(path).is_err() {
        return Err(RecordError::NotFound {
            path: path.to_path_buf(),
            what: format!(
                "no record database there (give --db PATH or set {DB_ENV}; `dockcal run --out DIR` records into dockcal.db beside DIR)"
            ),
        });
    }
    Store::open(path)
}

/// The drift test ([`crate::drift::compare`]) of run `b` against run `a` (run ids or
/// unique prefixes of them), with the two records: what `dockcal history compare`
/// prints. A record without estimates, or two with no free term in common, is an error.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let store = dockcal::record::Store::open(&dir.path().join("d.db")).unwrap();
/// let e = dockcal::record::compare_runs(&store, "a", "b").err().unwrap();
/// assert!(e.is_bad_input());
/// ```
pub fn compare_runs(
    store: &Store,
    a: &str,
    b: &str,
) -> Result<(Record, Record, Drift), RecordError> {
    let ra = store.get(a)?;
    let rb = store.get(b)?;
    let missing = |what: String| RecordError::NotFound {
        path: store.path().to_path_buf(),
        what,
    };
    let estimates = |r: &Record| {
        r.estimates
            .clone()
            .ok_or_else(|| missing(format!("run {} recorded no estimates", r.run_id)))
    };
    let d = crate::drift::compare(&estimates(&ra)?, &estimates(&rb)?)
        .map_err(|e| missing(format!("runs {} and {}: {e}", ra.run_id, rb.run_id)))?;
    Ok((ra, rb, d))
}

/// What is said of two records that are one measurement, after [`same_measurement`]'s why.
pub const NO_DRIFT_TEST: &str = "no drift test possible (it needs two independent measurements)";

/// Why two records are one measurement (one run, or one log by its SHA-256), if they
/// are: then no drift test between them is possible.
///
/// ```
/// use dockcal::record::{Identity, Record};
/// let r: Record = serde_json::from_value(serde_json::json!({
///     "run_id": "r1", "kind": "run", "identity": serde_json::to_value(Identity::default()).unwrap(),
///     "recorded_utc": "2026-12-24T00:00:00Z", "command": "dockcal run",
///     "dockcal_version": "0", "git_commit": "-", "files": [],
/// })).unwrap();
/// assert!(dockcal::record::same_measurement(&r, &r).unwrap().contains("against itself"));
/// ```
pub fn same_measurement(a: &Record, b: &Record) -> Option<String> {
    if a.run_id == b.run_id {
        return Some(format!("run {} against itself: same log", a.run_id));
    }
    let hash = |r: &Record| r.log.as_ref().and_then(|l| l.sha256.clone());
    match (hash(a), hash(b)) {
        (Some(x), Some(y)) if x == y => Some(format!(
            "runs {} and {} fitted the same log (SHA-256 {x})",
            a.run_id, b.run_id
        )),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_reads_back_from_json() {
        let r = content::tests::sample_record("20261224T000000Z-00000001", "rig-a", 1.0);
        let back: Record = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back, r);
    }
}
