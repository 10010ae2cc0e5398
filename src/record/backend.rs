//! [`Store`]: one record database, an SQLite file (`store.rs`) or, with the `postgres`
//! feature, a PostgreSQL server (`pg.rs`), chosen by the location it is opened at. What
//! is the same for both (a deployment needs a table, a full record is its summary's
//! run read in full) is here.

use super::store::Sqlite;
use super::{Record, RecordError, Summary};
use std::path::Path;

/// A deployment: the record whose table is on the controller since `deployed_utc`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Deployment {
    /// The record.
    pub run_id: String,
    /// When it was marked deployed (UTC, ISO 8601).
    pub deployed_utc: String,
    /// Who marked it.
    pub operator: Option<String>,
}

/// Whether a database location is a PostgreSQL server's URL (`postgres://…` or
/// `postgresql://…`) rather than a file path.
///
/// ```
/// use std::path::Path;
/// assert!(dockcal::record::is_server_url(Path::new("postgres://lab@db1/dockcal")));
/// assert!(!dockcal::record::is_server_url(Path::new("out/dockcal.db")));
/// ```
pub fn is_server_url(location: &Path) -> bool {
    location
        .to_str()
        .is_some_and(|s| s.starts_with("postgres://") || s.starts_with("postgresql://"))
}

enum Backend {
    Sqlite(Sqlite),
    #[cfg(feature = "postgres")]
    Postgres(super::pg::Postgres),
}

/// A record database, open: an SQLite file, or (feature `postgres`) a PostgreSQL
/// server. Both keep the same schema, versioned and migrated, one transaction a record.
pub struct Store {
    backend: Backend,
}

/// Calls the same method on whichever backend is open.
macro_rules! each {
    ($self:expr, $s:ident => $e:expr) => {
        match &$self.backend {
            Backend::Sqlite($s) => $e,
            #[cfg(feature = "postgres")]
            Backend::Postgres($s) => $e,
        }
    };
    (mut $self:expr, $s:ident => $e:expr) => {
        match &mut $self.backend {
            Backend::Sqlite($s) => $e,
            #[cfg(feature = "postgres")]
            Backend::Postgres($s) => $e,
        }
    };
}

impl Store {
    /// Opens the database at `location`, making it (and its schema) when there is none,
    /// and migrating an earlier schema. A file path is an SQLite database: a file that
    /// is not SQLite, another program's SQLite database, or a corrupt one is refused and
    /// left as it was. A `postgres://user@host/db` URL is a PostgreSQL server (feature
    /// `postgres`; without it, an error saying so): a server that does not answer within
    /// the connect timeout is an error, and a database holding another program's tables
    /// is refused unchanged.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let s = dockcal::record::Store::open(&dir.path().join("d.db")).unwrap();
    /// assert_eq!(s.version().unwrap(), dockcal::record::CURRENT_VERSION);
    /// std::fs::write(dir.path().join("x.db"), "not a database").unwrap();
    /// assert!(dockcal::record::Store::open(&dir.path().join("x.db")).is_err());
    /// ```
    pub fn open(location: &Path) -> Result<Store, RecordError> {
        let backend = if is_server_url(location) {
            open_server(location)?
        } else {
            Backend::Sqlite(Sqlite::open(location)?)
        };
        Ok(Store { backend })
    }

    /// The database's location: its path, or its URL without a password.
    pub fn path(&self) -> &Path {
        each!(self, s => s.path())
    }

    /// The schema version.
    pub fn version(&self) -> Result<i64, RecordError> {
        each!(self, s => s.version())
    }

    /// Writes a record in one transaction: all of it lands, or none.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let mut s = dockcal::record::Store::open(&dir.path().join("d.db")).unwrap();
    /// let r = dockcal::record::Record {
    ///     run_id: "20261224T000000Z-0000abcd".into(), kind: "run".into(),
    ///     identity: dockcal::record::Identity { rig_id: "rig-1".into(), ..Default::default() },
    ///     measured: None, conditions: None, recorded_utc: "2026-12-24T00:00:00Z".into(),
    ///     command: "dockcal run".into(), dockcal_version: "0.1.0".into(), git_commit: "x".into(),
    ///     log: None, problem: None, model: None, loss: None, terms: None, estimates: None,
    ///     files: vec![], verification: None, as_found: None, drift: None,
    /// };
    /// s.insert(&r).unwrap();
    /// assert_eq!(s.get(&r.run_id).unwrap(), r);
    /// assert!(s.insert(&r).is_err(), "a run is recorded once");
    /// ```
    pub fn insert(&mut self, r: &Record) -> Result<(), RecordError> {
        each!(mut self, s => s.insert(r))
    }

    /// The record of `run_id` (a unique prefix of it is enough).
    pub fn get(&self, run_id: &str) -> Result<Record, RecordError> {
        each!(self, s => s.get(run_id))
    }

    /// Every record's summary, in the order they were recorded (a monotonic insert
    /// sequence; of one rig when `rig` is given).
    pub fn list(&self, rig: Option<&str>) -> Result<Vec<Summary>, RecordError> {
        each!(self, s => s.list(rig))
    }

    /// Every record in full, in the order they were recorded (of one rig when `rig` is
    /// given).
    pub fn all(&self, rig: Option<&str>) -> Result<Vec<Record>, RecordError> {
        self.list(rig)?
            .iter()
            .map(|s| self.get(&s.run_id))
            .collect()
    }

    /// The rig's latest record with estimates (the last recorded), other than `except`.
    pub fn last_of_rig(&self, rig: &str, except: &str) -> Result<Option<Record>, RecordError> {
        let id = each!(self, s => s.last_id_of_rig(rig, except))?;
        id.map(|id| self.get(&id)).transpose()
    }

    /// Marks the table of `run_id` as the one on the controller now.
    pub fn deploy(
        &mut self,
        run_id: &str,
        operator: Option<&str>,
        utc: &str,
    ) -> Result<Deployment, RecordError> {
        let r = self.get(run_id)?;
        if !r.files.iter().any(|f| f.path.ends_with(".csv")) {
            return Err(RecordError::NotFound {
                path: self.path().to_path_buf(),
                what: format!(
                    "run {} recorded no table (it was `{}`); only a record with a table can be deployed",
                    r.run_id, r.kind
                ),
            });
        }
        let d = Deployment {
            run_id: r.run_id,
            deployed_utc: utc.to_string(),
            operator: operator.map(str::to_string),
        };
        each!(mut self, s => s.add_deployment(&d))?;
        Ok(d)
    }

    /// The rig's deployment now (its latest), if any.
    pub fn deployed(&self, rig: &str) -> Result<Option<Deployment>, RecordError> {
        each!(self, s => s.deployed(rig))
    }

    /// The database's soundness, `ok` when sound: SQLite's `PRAGMA integrity_check`;
    /// for PostgreSQL (whose server keeps its own pages sound), that every record is
    /// whole: no estimate, file or deployment without its run, and every run with a
    /// covariance has its estimates.
    pub fn integrity_check(&self) -> Result<String, RecordError> {
        each!(self, s => s.integrity_check())
    }
}

#[cfg(feature = "postgres")]
fn open_server(url: &Path) -> Result<Backend, RecordError> {
    Ok(Backend::Postgres(super::pg::Postgres::open(
        url.to_str().unwrap_or_default(),
    )?))
}

#[cfg(not(feature = "postgres"))]
fn open_server(url: &Path) -> Result<Backend, RecordError> {
    Err(RecordError::NoPostgres {
        path: super::redacted(url.to_str().unwrap_or_default()).into(),
    })
}
