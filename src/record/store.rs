//! The record's SQLite database: schema versions and their migrations, WAL and a
//! busy timeout, one transaction a record.

use super::rows::{record_from, run_values, N_RUN_COLUMNS, RUN_COLUMNS};
use super::{Deployment, Record, RecordError, Summary};
use crate::io::provenance::RunInput;
use rusqlite::{params, Connection, OpenFlags, OptionalExtension, TransactionBehavior};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The first schema (dockcal's first record databases): kept as written then, so that
/// the migrations are tested from it.
pub const SCHEMA_V1: &str = "
CREATE TABLE dockcal_schema (version INTEGER NOT NULL);
CREATE TABLE runs (
    run_id TEXT PRIMARY KEY, kind TEXT NOT NULL, rig_id TEXT NOT NULL,
    instrument_id TEXT, instrument_serial TEXT, instrument_certificate TEXT, operator TEXT,
    measured TEXT, conditions TEXT, recorded_utc TEXT NOT NULL, command TEXT NOT NULL,
    dockcal_version TEXT NOT NULL, git_commit TEXT NOT NULL,
    log_json TEXT, problem_json TEXT, model TEXT, loss TEXT, terms TEXT,
    covariance_json TEXT, verification_json TEXT);
CREATE TABLE estimates (
    run_id TEXT NOT NULL REFERENCES runs(run_id), idx INTEGER NOT NULL, term TEXT NOT NULL,
    unit TEXT NOT NULL, value REAL NOT NULL, sigma REAL, PRIMARY KEY (run_id, idx));
CREATE TABLE files (
    run_id TEXT NOT NULL REFERENCES runs(run_id), path TEXT NOT NULL, sha256 TEXT,
    bytes INTEGER, PRIMARY KEY (run_id, path));
CREATE INDEX runs_by_rig ON runs (rig_id, recorded_utc);
";

/// Version 1 → 2: the deployments (`history deploy`), as found and the drift test.
const MIGRATE_V2: &str = "
CREATE TABLE deployments (
    id INTEGER PRIMARY KEY, run_id TEXT NOT NULL REFERENCES runs(run_id),
    deployed_utc TEXT NOT NULL, operator TEXT);
ALTER TABLE runs ADD COLUMN as_found_json TEXT;
ALTER TABLE runs ADD COLUMN drift_json TEXT;
";

/// Version 2 → 3: a monotonic insert sequence for the runs (records made in the same
/// second keep the order they were made in) and for each run's files (the order they
/// were recorded in; SQLite's implicit rowid may change under VACUUM). Existing rows
/// keep their insertion order, their rowid. `runs_listing` covers `list`, so that it
/// reads the index and not the records (10,000 records: about 64 MB).
const MIGRATE_V3: &str = "
ALTER TABLE runs ADD COLUMN seq INTEGER;
UPDATE runs SET seq = rowid;
CREATE UNIQUE INDEX runs_by_seq ON runs (seq);
CREATE INDEX runs_listing ON runs (seq, run_id, kind, rig_id, recorded_utc, measured, operator);
ALTER TABLE files ADD COLUMN idx INTEGER;
UPDATE files SET idx = rowid;
";

/// The migrations: entry k takes a database from version k to k + 1 (entry 0 makes one).
const MIGRATIONS: [&str; 3] = [SCHEMA_V1, MIGRATE_V2, MIGRATE_V3];

/// The schema version this build writes.
pub const CURRENT_VERSION: i64 = MIGRATIONS.len() as i64;

/// How long a writer waits for another's lock before it gives up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(30);

/// A record database in an SQLite file, open.
pub(super) struct Sqlite {
    conn: Connection,
    path: PathBuf,
}

impl Sqlite {
    /// Opens the database at `path`, making it (and its schema) when there is none, and
    /// migrating an earlier schema. A file that is not SQLite, another program's SQLite
    /// database, or a corrupt one is refused and left as it was.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let s = dockcal::record::Store::open(&dir.path().join("d.db")).unwrap();
    /// assert_eq!(s.version().unwrap(), dockcal::record::CURRENT_VERSION);
    /// std::fs::write(dir.path().join("x.db"), "not a database").unwrap();
    /// assert!(dockcal::record::Store::open(&dir.path().join("x.db")).is_err());
    /// ```
    pub fn open(path: &Path) -> Result<Sqlite, RecordError> {
        let existing = check_file(path)?;
        let flags = OpenFlags::SQLITE_OPEN_READ_WRITE
            | OpenFlags::SQLITE_OPEN_CREATE
            | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let conn = Connection::open_with_flags(path, flags).map_err(|e| corrupt(path, e))?;
        let mut s = Sqlite {
            conn,
            path: path.to_path_buf(),
        };
        s.conn
            .busy_timeout(BUSY_TIMEOUT)
            .map_err(|e| s.sql("setting the busy timeout", e))?;
        if existing {
            s.check_ours()?;
        }
        s.migrate()?;
        // WAL: readers never block the writer, and a kill leaves the last commit whole.
        s.conn
            .query_row("PRAGMA journal_mode=WAL", [], |r| r.get::<_, String>(0))
            .map_err(|e| s.sql("switching to WAL", e))?;
        Ok(s)
    }

    /// The database's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn sql(&self, what: &str, source: rusqlite::Error) -> RecordError {
        RecordError::Sqlite {
            path: self.path.clone(),
            what: what.to_string(),
            source,
        }
    }

    /// The tables of an existing database: another program's (tables, none ours) is
    /// refused; an unreadable one is corrupt. Nothing is written.
    fn check_ours(&self) -> Result<(), RecordError> {
        let names: Vec<String> = self
            .conn
            .prepare("SELECT name FROM sqlite_master WHERE type = 'table'")
            .and_then(|mut st| {
                st.query_map([], |r| r.get::<_, String>(0))?
                    .collect::<Result<_, _>>()
            })
            .map_err(|e| corrupt(&self.path, e))?;
        if !names.is_empty() && !names.iter().any(|n| n == "dockcal_schema") {
            return Err(RecordError::Foreign {
                path: self.path.clone(),
                why: format!(
                    "an SQLite database of another program, with tables {}",
                    names.join(", ")
                ),
            });
        }
        Ok(())
    }

    /// The schema version (0 for a database without one).
    pub fn version(&self) -> Result<i64, RecordError> {
        version_of(&self.conn).map_err(|e| corrupt(&self.path, e))
    }

    /// Brings the schema to [`CURRENT_VERSION`], each migration and its version in one
    /// transaction (a concurrent opener waits, then finds it done).
    fn migrate(&mut self) -> Result<(), RecordError> {
        let v = self.version()?;
        if v == CURRENT_VERSION {
            return Ok(());
        }
        let path = self.path.clone();
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(|e| corrupt(&path, e))?;
        let v = version_of(&tx).map_err(|e| corrupt(&path, e))?;
        if v > CURRENT_VERSION {
            return Err(RecordError::Newer {
                path,
                found: v,
                known: CURRENT_VERSION,
            });
        }
        for m in &MIGRATIONS[v as usize..] {
            tx.execute_batch(m).map_err(|e| corrupt(&path, e))?;
        }
        let set = if v == 0 {
            "INSERT INTO dockcal_schema (version) VALUES (?1)"
        } else {
            "UPDATE dockcal_schema SET version = ?1"
        };
        tx.execute(set, params![CURRENT_VERSION])
            .and_then(|_| tx.commit())
            .map_err(|e| RecordError::Sqlite {
                path,
                what: "migrating the schema".into(),
                source: e,
            })
    }

    /// Writes a record in one transaction: all of it lands, or none.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let mut s = dockcal::record::Store::open(&dir.path().join("d.db")).unwrap();
    /// let r = dockcal::record::Record {
    ///     run_id: "20261224T000000Z-00000001".into(), kind: "run".into(),
    ///     identity: dockcal::record::Identity { rig_id: "r1".into(), ..Default::default() },
    ///     measured: None, conditions: None, recorded_utc: "2026-12-24T00:00:00Z".into(),
    ///     command: "dockcal run".into(), dockcal_version: "0.1.0".into(), git_commit: "x".into(),
    ///     log: None, problem: None, model: None, loss: None, terms: None, estimates: None,
    ///     files: vec![], verification: None, as_found: None, drift: None,
    /// };
    /// s.insert(&r).unwrap();
    /// assert_eq!(s.get(&r.run_id).unwrap(), r);
    /// ```
    pub fn insert(&mut self, r: &Record) -> Result<(), RecordError> {
        let path = self.path.clone();
        let err = |e| RecordError::Sqlite {
            path: path.clone(),
            what: format!("recording run {}", r.run_id),
            source: e,
        };
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(err)?;
        insert_run(&tx, r).map_err(err)?;
        super::test_pause();
        for (k, f) in r.files.iter().enumerate() {
            tx.execute(
                "INSERT INTO files (run_id, idx, path, sha256, bytes) VALUES (?1, ?2, ?3, ?4, ?5)",
                params![
                    r.run_id,
                    k as i64,
                    f.path,
                    f.sha256,
                    f.bytes.map(|b| b as i64)
                ],
            )
            .map_err(err)?;
        }
        tx.commit().map_err(err)
    }

    /// The record of `run_id` (a unique prefix of it is enough).
    pub fn get(&self, run_id: &str) -> Result<Record, RecordError> {
        let id = self.resolve(run_id)?;
        let sql = format!("SELECT {RUN_COLUMNS} FROM runs WHERE run_id = ?1");
        let cols = self
            .conn
            .query_row(&sql, params![id], |row| {
                (0..N_RUN_COLUMNS).map(|k| row.get(k)).collect()
            })
            .map_err(|e| self.sql("reading a record", e))?;
        record_from(&self.path, cols, self.estimates(&id)?, self.files(&id)?)
    }

    /// The run id a prefix names (exactly one record).
    fn resolve(&self, prefix: &str) -> Result<String, RecordError> {
        let sql = "SELECT run_id FROM runs WHERE substr(run_id, 1, length(?1)) = ?1 LIMIT 2";
        let ids: Vec<String> = self.rows(sql, params![prefix], "finding a run", |r| r.get(0))?;
        match ids.len() {
            1 => Ok(ids[0].clone()),
            0 => Err(self.missing(format!("no record of run `{prefix}`"))),
            _ => Err(self.missing(format!(
                "`{prefix}` names more than one run; give more of the run id"
            ))),
        }
    }

    fn missing(&self, what: String) -> RecordError {
        RecordError::NotFound {
            path: self.path.clone(),
            what,
        }
    }

    /// Every row of a query, each mapped by `map` (`what` names it in an error).
    fn rows<T>(
        &self,
        sql: &str,
        params: impl rusqlite::Params,
        what: &str,
        map: impl FnMut(&rusqlite::Row) -> rusqlite::Result<T>,
    ) -> Result<Vec<T>, RecordError> {
        self.conn
            .prepare_cached(sql)
            .and_then(|mut st| st.query_map(params, map)?.collect())
            .map_err(|e| self.sql(what, e))
    }

    fn estimates(&self, id: &str) -> Result<Vec<crate::drift::TermValue>, RecordError> {
        let sql = "SELECT term, unit, value, sigma FROM estimates WHERE run_id = ?1 ORDER BY idx";
        self.rows(sql, params![id], "reading estimates", |r| {
            Ok(crate::drift::TermValue {
                term: r.get(0)?,
                unit: r.get(1)?,
                value: r.get(2)?,
                sigma: r.get(3)?,
            })
        })
    }

    fn files(&self, id: &str) -> Result<Vec<RunInput>, RecordError> {
        let sql = "SELECT path, sha256, bytes FROM files WHERE run_id = ?1 ORDER BY idx";
        self.rows(sql, params![id], "reading files", |r| {
            Ok(RunInput {
                path: r.get(0)?,
                sha256: r.get(1)?,
                bytes: r.get::<_, Option<i64>>(2)?.map(|b| b as u64),
            })
        })
    }

    /// Every record's summary, oldest first (of one rig when `rig` is given).
    pub fn list(&self, rig: Option<&str>) -> Result<Vec<Summary>, RecordError> {
        let deployed: Vec<String> = self.deployed_ids()?;
        let sql = "SELECT run_id, kind, rig_id, recorded_utc, measured, operator FROM runs \
                   WHERE ?1 IS NULL OR rig_id = ?1 ORDER BY seq";
        self.rows(sql, params![rig], "listing", |r| {
            let run_id: String = r.get(0)?;
            Ok(Summary {
                deployed: deployed.contains(&run_id),
                run_id,
                kind: r.get(1)?,
                rig_id: r.get(2)?,
                recorded_utc: r.get(3)?,
                measured: r.get(4)?,
                operator: r.get(5)?,
            })
        })
    }

    /// The run id of the rig's latest record with estimates, other than `except`.
    pub fn last_id_of_rig(&self, rig: &str, except: &str) -> Result<Option<String>, RecordError> {
        self.conn
            .query_row(
                "SELECT run_id FROM runs WHERE rig_id = ?1 AND run_id != ?2 \
                 AND covariance_json IS NOT NULL ORDER BY seq DESC LIMIT 1",
                params![rig, except],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| self.sql("finding the last record", e))
    }

    /// Records a deployment (of a run on record).
    pub fn add_deployment(&mut self, d: &Deployment) -> Result<(), RecordError> {
        self.conn
            .execute(
                "INSERT INTO deployments (run_id, deployed_utc, operator) VALUES (?1, ?2, ?3)",
                params![d.run_id, d.deployed_utc, d.operator],
            )
            .map(|_| ())
            .map_err(|e| self.sql("recording the deployment", e))
    }

    /// The rig's deployment now (its latest), if any.
    pub fn deployed(&self, rig: &str) -> Result<Option<Deployment>, RecordError> {
        self.conn
            .query_row(
                "SELECT d.run_id, d.deployed_utc, d.operator FROM deployments d \
                 JOIN runs r ON r.run_id = d.run_id WHERE r.rig_id = ?1 ORDER BY d.id DESC LIMIT 1",
                params![rig],
                |r| {
                    Ok(Deployment {
                        run_id: r.get(0)?,
                        deployed_utc: r.get(1)?,
                        operator: r.get(2)?,
                    })
                },
            )
            .optional()
            .map_err(|e| self.sql("reading the deployment", e))
    }

    /// The run ids deployed now, one per rig.
    fn deployed_ids(&self) -> Result<Vec<String>, RecordError> {
        let sql = "SELECT d.run_id FROM deployments d WHERE d.id IN (SELECT max(d2.id) \
                   FROM deployments d2 JOIN runs r ON r.run_id = d2.run_id GROUP BY r.rig_id)";
        self.rows(sql, [], "reading deployments", |r| r.get(0))
    }

    /// `PRAGMA integrity_check`'s answer (`ok` for a sound database).
    pub fn integrity_check(&self) -> Result<String, RecordError> {
        self.conn
            .query_row("PRAGMA integrity_check", [], |r| r.get(0))
            .map_err(|e| self.sql("checking integrity", e))
    }
}

/// Whether a database file is there to open (after checking it is SQLite's). A missing
/// or empty file is a new database; a file that is not SQLite is refused unread.
fn check_file(path: &Path) -> Result<bool, RecordError> {
    use std::io::Read;
    let io = |source| RecordError::Io {
        path: path.to_path_buf(),
        source,
    };
    let meta = match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(io(e)),
        Ok(m) => m,
    };
    if !meta.is_file() {
        return Err(RecordError::Foreign {
            path: path.to_path_buf(),
            why: "not a regular file".into(),
        });
    }
    if meta.len() == 0 {
        return Ok(false);
    }
    let mut head = [0u8; 16];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut head))
        .map_err(io)?;
    if n < 16 || &head != b"SQLite format 3\0" {
        return Err(RecordError::Foreign {
            path: path.to_path_buf(),
            why: "not an SQLite file".into(),
        });
    }
    Ok(true)
}

fn corrupt(path: &Path, source: rusqlite::Error) -> RecordError {
    RecordError::Corrupt {
        path: path.to_path_buf(),
        source,
    }
}

/// The schema version of a connection's database (0 when it has none).
fn version_of(conn: &Connection) -> rusqlite::Result<i64> {
    let has: i64 = conn.query_row(
        "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = 'dockcal_schema'",
        [],
        |r| r.get(0),
    )?;
    if has == 0 {
        return Ok(0);
    }
    conn.query_row("SELECT max(version) FROM dockcal_schema", [], |r| {
        r.get::<_, Option<i64>>(0)
    })
    .map(|v| v.unwrap_or(0))
}

/// The run row (its insert sequence next) and its estimates.
fn insert_run(tx: &rusqlite::Transaction, r: &Record) -> rusqlite::Result<()> {
    let marks: Vec<String> = (1..=N_RUN_COLUMNS).map(|k| format!("?{k}")).collect();
    tx.execute(
        &format!(
            "INSERT INTO runs ({RUN_COLUMNS}, seq) VALUES ({}, \
             (SELECT coalesce(max(seq), 0) + 1 FROM runs))",
            marks.join(", ")
        ),
        rusqlite::params_from_iter(run_values(r)),
    )?;
    for (k, t) in r.estimates.iter().flat_map(|e| e.terms.iter()).enumerate() {
        tx.execute(
            "INSERT INTO estimates (run_id, idx, term, unit, value, sigma) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![r.run_id, k as i64, t.term, t.unit, t.value, t.sigma],
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::content::tests::sample_record;
    use super::super::Store;

    #[test]
    fn records_round_trip_and_list_by_rig() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(&dir.path().join("d.db")).unwrap();
        let a = sample_record("20261224T000000Z-aaaaaa01", "rig-a", 25.0);
        let b = sample_record("20261224T000000Z-bbbbbb02", "rig-b", 25.0);
        let c = sample_record("20261224T000000Z-aaaaaa03", "rig-a", 27.0);
        for r in [&a, &b, &c] {
            s.insert(r).unwrap();
        }
        assert_eq!(s.get("20261224T000000Z-aaaaaa01").unwrap(), a);
        assert_eq!(s.get("20261224T000000Z-b").unwrap(), b);
        assert!(
            s.get("20261224T000000Z-aaaaaa").is_err(),
            "ambiguous prefix"
        );
        let ids: Vec<String> = s
            .list(Some("rig-a"))
            .unwrap()
            .into_iter()
            .map(|x| x.run_id)
            .collect();
        assert_eq!(ids, vec![a.run_id.clone(), c.run_id.clone()]);
        assert_eq!(s.last_of_rig("rig-a", &c.run_id).unwrap().unwrap(), a);
        assert!(s.insert(&a).is_err(), "a run is recorded once");
        assert!(s.deployed("rig-a").unwrap().is_none());
        s.deploy(&c.run_id, Some("op"), "2026-12-24T01:00:00Z")
            .unwrap();
        assert_eq!(s.deployed("rig-a").unwrap().unwrap().run_id, c.run_id);
        assert!(s
            .list(None)
            .unwrap()
            .iter()
            .any(|x| x.deployed && x.run_id == c.run_id));
        assert_eq!(s.integrity_check().unwrap(), "ok");
    }
}
