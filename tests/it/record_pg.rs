//! The record behind either backend (issue 23, items 5–7): the same history on an
//! SQLite file and on a PostgreSQL server (feature `postgres`, the server named by
//! `DOCKCAL_TEST_POSTGRES`, e.g. `postgres://postgres@127.0.0.1:5432/postgres`, a
//! role that may create databases; each test makes its own), records kept in the
//! order they were made, the export's unit-named keys, `compare` of one measurement,
//! and the errors of a server URL: no feature, no server, a silent one.
//!
//! Run against a server: `DOCKCAL_TEST_POSTGRES=postgres://… cargo test --release
//! --features postgres --test it -- record_pg::` (`.ci/run` starts one). With the
//! feature and without the variable the server's tests say they skip, unless
//! `DOCKCAL_REQUIRE_POSTGRES` is set (CI), where they fail.

use crate::common::*;
use dockcal::drift::{Estimates, TermValue};
use dockcal::io::provenance::RunInput;
use dockcal::record::{export, Identity, Record, Store, CURRENT_VERSION};
use std::path::Path;

/// A record with two estimates (arcsec and ppm, correlated) and, when `table`, a table.
fn record(run_id: &str, rig: &str, utc: &str, delta1: f64, table: bool) -> Record {
    let files = if table {
        vec![RunInput {
            path: format!("{run_id}/compensation.csv"),
            sha256: Some("ab".repeat(32)),
            bytes: Some(1234),
        }]
    } else {
        vec![]
    };
    Record {
        run_id: run_id.into(),
        kind: "run".into(),
        identity: Identity {
            rig_id: rig.into(),
            instrument_id: Some("theodolite-2".into()),
            instrument_serial: None,
            instrument_certificate: Some("CAL-77".into()),
            operator: Some("ann".into()),
        },
        measured: Some("2026-12-01".into()),
        conditions: None,
        recorded_utc: utc.into(),
        command: "dockcal run".into(),
        dockcal_version: "0.1.0".into(),
        git_commit: "abc".into(),
        log: Some(RunInput {
            path: "l.csv".into(),
            sha256: Some(format!("{:064}", delta1.to_bits())),
            bytes: Some(99),
        }),
        problem: None,
        model: Some("exact".into()),
        loss: Some("huber".into()),
        terms: Some("paper,scale".into()),
        estimates: Some(Estimates {
            terms: vec![
                TermValue {
                    term: "delta1".into(),
                    unit: "arcsec".into(),
                    value: delta1,
                    sigma: Some(0.1 + delta1 / 1e3),
                },
                TermValue {
                    term: "scale_psi".into(),
                    unit: "ppm".into(),
                    value: -std::f64::consts::PI,
                    sigma: None,
                },
            ],
            covariance: vec![vec![0.0123, 1.0 / 3.0], vec![1.0 / 3.0, 7.25e-9]],
        }),
        files,
        verification: Some(serde_json::json!({"rms_arcsec": {"roll": 0.5}})),
        as_found: None,
        drift: Some(serde_json::json!({"against": "x", "test": {"p_value": 0.25}})),
    }
}

/// The same history on any backend: round trip, prefixes, the order records were
/// made in (not their ids' order), the rig's last, a run recorded once, deployments,
/// soundness.
fn exercise(loc: &Path) {
    let mut s = Store::open(loc).unwrap();
    assert_eq!(s.version().unwrap(), CURRENT_VERSION);
    // One second, ids in the reverse of the order they are made in.
    let utc = "2026-12-24T01:02:03Z";
    let made = [
        record("20261224T010203Z-ffff0003", "rig-a", utc, 25.0, true),
        record("20261224T010203Z-bbbb0002", "rig-b", utc, 11.0, true),
        record("20261224T010203Z-0000ab01", "rig-a", utc, 25.5, false),
    ];
    for r in &made {
        s.insert(r).unwrap();
    }
    for r in &made {
        assert_eq!(&s.get(&r.run_id).unwrap(), r, "round trip");
    }
    assert_eq!(s.get("20261224T010203Z-b").unwrap(), made[1]);
    let ambiguous = s.get("20261224T010203Z").unwrap_err().to_string();
    assert!(ambiguous.contains("more than one run"), "{ambiguous}");
    assert!(s.get("nope").is_err());
    let ids = |rig| -> Vec<String> { s.list(rig).unwrap().into_iter().map(|x| x.run_id).collect() };
    let order: Vec<String> = made.iter().map(|r| r.run_id.clone()).collect();
    assert_eq!(ids(None), order, "in the order made");
    assert_eq!(ids(Some("rig-a")), [order[0].clone(), order[2].clone()]);
    let last = s.last_of_rig("rig-a", "").unwrap().unwrap();
    assert_eq!(last.run_id, order[2], "the last made, not the largest id");
    assert_eq!(s.last_of_rig("rig-a", &order[2]).unwrap().unwrap(), made[0]);
    assert!(s.last_of_rig("rig-z", "").unwrap().is_none());
    assert!(s.insert(&made[0]).is_err(), "a run is recorded once");
    assert_eq!(s.all(None).unwrap(), made.to_vec());
    // Deployments: a record with a table only; the latest per rig.
    assert!(s.deploy(&order[2], None, "2026-12-24T02:00:00Z").is_err());
    assert!(s.deployed("rig-a").unwrap().is_none());
    let d = s
        .deploy(&order[0], Some("bo"), "2026-12-24T02:00:00Z")
        .unwrap();
    assert_eq!(s.deployed("rig-a").unwrap().unwrap(), d);
    s.deploy(&order[1], None, "2026-12-24T02:01:00Z").unwrap();
    let marked: Vec<bool> = s.list(None).unwrap().iter().map(|x| x.deployed).collect();
    assert_eq!(marked, [true, true, false]);
    assert_eq!(s.integrity_check().unwrap(), "ok");
    drop(s);
    // Reopened: the same version, the same records.
    let s = Store::open(loc).unwrap();
    assert_eq!(s.version().unwrap(), CURRENT_VERSION);
    assert_eq!(s.all(None).unwrap(), made.to_vec());
}

#[test]
fn the_history_holds_in_sqlite() {
    let tmp = tempfile::tempdir().unwrap();
    exercise(&tmp.path().join("d.db"));
}

/// `history export --format json`: every figure's key names its unit, and the export
/// reads back to the records; `compare` of a run with itself, or of two runs of one
/// log, says no drift test is possible (and prints no p-value).
#[test]
fn export_names_units_and_compare_refuses_one_measurement() {
    let tmp = tempfile::tempdir().unwrap();
    let db = tmp.path().join("d.db");
    let mut s = Store::open(&db).unwrap();
    let a = record(
        "20261224T000001Z-0000000a",
        "rig-a",
        "2026-12-24T00:00:01Z",
        25.0,
        true,
    );
    let mut b = record(
        "20261224T000002Z-0000000b",
        "rig-a",
        "2026-12-24T00:00:02Z",
        26.0,
        true,
    );
    b.log = a.log.clone();
    let c = record(
        "20261224T000003Z-0000000c",
        "rig-a",
        "2026-12-24T00:00:03Z",
        29.0,
        true,
    );
    for r in [&a, &b, &c] {
        s.insert(r).unwrap();
    }
    let dbs = db.to_str().unwrap();
    let text = run_ok(
        tmp.path(),
        &["history", "--db", dbs, "export", "--format", "json"],
    );
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let t = &v[0]["estimates"]["terms"];
    assert_eq!(t[0]["value_arcsec"], 25.0);
    assert_eq!(t[1]["value_ppm"], -std::f64::consts::PI);
    assert!(t[1]["sigma_ppm"].is_null() && t[1].get("sigma_ppm").is_some());
    assert_eq!(
        v[0]["estimates"]["covariance_unit_i_unit_j"][0][1],
        1.0 / 3.0
    );
    for bare in ["\"value\"", "\"sigma\"", "\"covariance\""] {
        assert!(!text.contains(bare), "{bare} in the export");
    }
    assert_eq!(
        export::from_json(v).unwrap(),
        vec![a.clone(), b.clone(), c.clone()]
    );
    for (x, y) in [(&a.run_id, &a.run_id), (&a.run_id, &b.run_id)] {
        let out = run_ok(tmp.path(), &["history", "--db", dbs, "compare", x, y]);
        assert!(
            out.contains("same log: ") || out.contains("fitted the same log"),
            "{out}"
        );
        assert!(
            out.contains("no drift test possible") && !out.contains("p ="),
            "{out}"
        );
    }
    let out = run_ok(
        tmp.path(),
        &["history", "--db", dbs, "compare", &a.run_id, &c.run_id],
    );
    assert!(out.contains("p = "), "{out}");
}

/// Without the feature, a server URL is exit 2 saying how to get it, before any work.
#[cfg(not(feature = "postgres"))]
#[test]
fn a_server_url_without_the_feature_is_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let url = "postgres://lab:secret@127.0.0.1:1/rec";
    for args in [
        vec!["history", "--db", url, "list"],
        vec!["run", "--db", url, "--out", "o", "-q"],
    ] {
        let o = dockcal(tmp.path(), &args);
        assert_fails(
            &o,
            2,
            &["without PostgreSQL support", "--features postgres"],
            tmp.path(),
        );
        assert!(!stderr(&o).contains("secret"), "the password is not shown");
        assert!(!tmp.path().join("o").exists(), "nothing written");
    }
}

#[cfg(feature = "postgres")]
mod server {
    use super::*;
    use dockcal::record::{pg_schema_v1, TEST_PAUSE_ENV};
    use std::process::{Command, Stdio};
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::{Duration, Instant};

    /// The test server's URL, or None (said) when none is named outside CI.
    fn server() -> Option<String> {
        match std::env::var("DOCKCAL_TEST_POSTGRES") {
            Ok(u) if !u.is_empty() => Some(u),
            _ => {
                assert!(
                    std::env::var_os("DOCKCAL_REQUIRE_POSTGRES").is_none(),
                    "DOCKCAL_REQUIRE_POSTGRES is set and DOCKCAL_TEST_POSTGRES names no server"
                );
                eprintln!("record_pg: skipped: DOCKCAL_TEST_POSTGRES names no PostgreSQL server");
                None
            }
        }
    }

    fn psql(url: &str, sql: &str) -> String {
        let o = Command::new("psql")
            .args([
                url,
                "-X",
                "-q",
                "-t",
                "-A",
                "-v",
                "ON_ERROR_STOP=1",
                "-c",
                sql,
            ])
            .output()
            .expect("psql (Debian: postgresql-client) runs");
        assert!(o.status.success(), "psql {sql}: {}", stderr(&o));
        stdout(&o).trim().to_string()
    }

    /// A new, empty database on the server (its URL): one per test, so that the tests
    /// run at once.
    fn fresh(base: &str, tag: &str) -> String {
        static N: AtomicUsize = AtomicUsize::new(0);
        let name = format!(
            "dockcal_t_{}_{}_{tag}",
            std::process::id(),
            N.fetch_add(1, Ordering::SeqCst)
        );
        psql(base, &format!("DROP DATABASE IF EXISTS {name}"));
        psql(base, &format!("CREATE DATABASE {name}"));
        let (head, query) = base.split_once('?').map_or((base, ""), |(h, q)| (h, q));
        let host_end = head.find("://").map_or(0, |k| k + 3);
        let cut = head[host_end..]
            .find('/')
            .map_or(head.len(), |k| host_end + k);
        let q = if query.is_empty() {
            String::new()
        } else {
            format!("?{query}")
        };
        format!("{}/{name}{q}", &head[..cut])
    }

    #[test]
    fn the_history_holds_in_postgres() {
        let Some(base) = server() else { return };
        let url = fresh(&base, "h");
        exercise(Path::new(&url));
        // The rows are PostgreSQL's own: one schema version, the runs numbered in order.
        assert_eq!(
            psql(&url, "SELECT version FROM dockcal_schema"),
            CURRENT_VERSION.to_string()
        );
        assert_eq!(
            psql(
                &url,
                "SELECT string_agg(seq::text, ',' ORDER BY seq) FROM runs"
            ),
            "1,2,3"
        );
    }

    /// A database of the first schema, written by plain SQL, opens migrated.
    #[test]
    fn a_version_1_postgres_database_is_migrated() {
        let Some(base) = server() else { return };
        let url = fresh(&base, "v1");
        psql(&url, &pg_schema_v1());
        psql(
            &url,
            "INSERT INTO dockcal_schema VALUES (1);
             INSERT INTO runs (run_id, kind, rig_id, operator, recorded_utc, command, dockcal_version,
                 git_commit, model, loss, terms, covariance_json)
                 VALUES ('20261101T000000Z-ffff', 'run', 'rig-7', 'ann', '2026-11-01T00:00:00Z',
                 'dockcal run', '0.1.0', 'abc', 'exact', 'huber', 'paper', '[[4.0]]'),
                 ('20261102T000000Z-0000', 'run', 'rig-7', 'ann', '2026-11-02T00:00:00Z',
                 'dockcal run', '0.1.0', 'abc', 'exact', 'huber', 'paper', NULL);
             INSERT INTO estimates VALUES ('20261101T000000Z-ffff', 0, 'delta1', 'arcsec', 25.5, 2.0);
             INSERT INTO files VALUES ('20261101T000000Z-ffff', 'out/compensation.csv', 'ab', 3);",
        );
        let mut s = Store::open(Path::new(&url)).unwrap();
        assert_eq!(s.version().unwrap(), CURRENT_VERSION);
        let r = s.get("20261101").unwrap();
        let e = r.estimates.as_ref().unwrap();
        assert_eq!((e.terms[0].value, e.covariance[0][0]), (25.5, 4.0));
        assert_eq!(r.files[0].path, "out/compensation.csv");
        s.deploy(&r.run_id, None, "2026-12-01T00:00:00Z").unwrap();
        let new = record(
            "20261224T000000Z-0001",
            "rig-7",
            "2026-12-24T00:00:00Z",
            26.0,
            true,
        );
        s.insert(&new).unwrap();
        let ids: Vec<String> = s
            .list(None)
            .unwrap()
            .into_iter()
            .map(|x| x.run_id)
            .collect();
        assert_eq!(
            ids,
            [
                "20261101T000000Z-ffff",
                "20261102T000000Z-0000",
                "20261224T000000Z-0001"
            ]
        );
        assert_eq!(s.last_of_rig("rig-7", "").unwrap().unwrap(), new);
        assert_eq!(s.integrity_check().unwrap(), "ok");
    }

    fn spawn_run(url: &str, dir: &Path, out: &str, pause: Option<&str>) -> std::process::Child {
        let mut c = Command::new(env!("CARGO_BIN_EXE_dockcal"));
        c.args([
            "run",
            "--out",
            out,
            "--db",
            url,
            "--grid-spacing-deg",
            "2.5",
            "-q",
        ])
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
        if let Some(ms) = pause {
            c.env(TEST_PAUSE_ENV, ms);
        }
        c.spawn().unwrap()
    }

    /// Four `run`s at once into one new server database (each opening it, the first
    /// making the schema) all land, each whole.
    #[test]
    fn four_concurrent_runs_land_in_postgres() {
        let Some(base) = server() else { return };
        let url = fresh(&base, "c4");
        let tmp = tempfile::tempdir().unwrap();
        let children: Vec<_> = (0..4)
            .map(|k| spawn_run(&url, tmp.path(), &format!("p{k}"), None))
            .collect();
        for c in children {
            let o = c.wait_with_output().unwrap();
            assert!(o.status.success(), "{}", stderr(&o));
        }
        let s = Store::open(Path::new(&url)).unwrap();
        assert_eq!(s.integrity_check().unwrap(), "ok");
        let all = s.all(None).unwrap();
        assert_eq!(all.len(), 4);
        for r in &all {
            assert_eq!(r.estimates.as_ref().unwrap().terms.len(), 5, "{r:?}");
            assert!(r.files.iter().any(|f| f.path.ends_with("compensation.csv")));
        }
        let listed = run_ok(tmp.path(), &["history", "--db", &url, "list"]);
        assert!(listed.contains("4 records"), "{listed}");
    }

    /// SIGKILL while a record's transaction is open: the server rolls it back (the
    /// record absent, the others whole); a later run records.
    #[test]
    fn a_kill_mid_record_leaves_postgres_whole() {
        let Some(base) = server() else { return };
        let url = fresh(&base, "k");
        let tmp = tempfile::tempdir().unwrap();
        assert!(spawn_run(&url, tmp.path(), "a", None)
            .wait()
            .unwrap()
            .success());
        let mut child = spawn_run(&url, tmp.path(), "b", Some("20000"));
        let t0 = Instant::now();
        // In the pause: the outputs committed, the run row sent, not committed.
        while !tmp.path().join("b/run.json").exists() {
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "the run never committed"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        while psql(
            &url,
            "SELECT count(*) FROM pg_stat_activity WHERE state = 'idle in transaction'",
        ) == "0"
        {
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "the record never started"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        let s = Store::open(Path::new(&url)).unwrap();
        assert_eq!(s.list(None).unwrap().len(), 1);
        assert_eq!(s.integrity_check().unwrap(), "ok");
        assert!(spawn_run(&url, tmp.path(), "c", None)
            .wait()
            .unwrap()
            .success());
        assert_eq!(s.list(None).unwrap().len(), 2);
    }

    /// A database with another program's tables: exit 2, nothing added to it.
    #[test]
    fn a_foreign_postgres_database_is_refused_unchanged() {
        let Some(base) = server() else { return };
        let url = fresh(&base, "f");
        psql(
            &url,
            "CREATE TABLE telescope (x INTEGER); INSERT INTO telescope VALUES (7)",
        );
        let tmp = tempfile::tempdir().unwrap();
        for args in [
            vec!["history", "--db", &url, "list"],
            vec!["run", "--db", &url, "--out", "o", "-q"],
        ] {
            let o = dockcal(tmp.path(), &args);
            assert_fails(
                &o,
                2,
                &["not a dockcal record database", "telescope"],
                tmp.path(),
            );
        }
        assert!(!tmp.path().join("o").exists());
        let tables = "SELECT string_agg(table_name, ',') FROM information_schema.tables WHERE table_schema = 'public'";
        assert_eq!(psql(&url, tables), "telescope");
        assert_eq!(psql(&url, "SELECT x FROM telescope"), "7");
    }

    /// No server at the address, or one that accepts and says nothing: exit 2 within
    /// the connect timeout (the URL's `connect_timeout`, else 5 s), nothing written.
    #[test]
    fn an_unreachable_or_silent_server_is_exit_2_quickly() {
        let tmp = tempfile::tempdir().unwrap();
        let silent = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = silent.local_addr().unwrap().port();
        let closed = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let closed_port = closed.local_addr().unwrap().port();
        drop(closed);
        for url in [
            format!("postgres://lab:secret@127.0.0.1:{closed_port}/rec"),
            format!("postgres://lab:secret@127.0.0.1:{port}/rec?connect_timeout=1"),
        ] {
            let t0 = Instant::now();
            let o = dockcal(tmp.path(), &["run", "--db", &url, "--out", "o", "-q"]);
            assert!(t0.elapsed() < Duration::from_secs(4), "{:?}", t0.elapsed());
            assert_fails(
                &o,
                2,
                &["cannot connect to the PostgreSQL server"],
                tmp.path(),
            );
            assert!(!stderr(&o).contains("secret"), "{}", stderr(&o));
            assert!(!tmp.path().join("o").exists());
        }
        drop(silent);
    }
}
