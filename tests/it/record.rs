//! The rig's record (issue 23): the drift test against Monte Carlo, the schema's
//! migration from its first version, and on the real binary: `run` and
//! `calibrate --record` recording, `history`, four concurrent writers, a SIGKILL
//! mid-record, and a foreign or corrupt file at the database path.

use crate::common;
use common::*;
use dockcal::calibrate::{calibrate, CalibrationSettings};
use dockcal::drift::compare;
use dockcal::model::{arcsec_to_rad, RigParams};
use dockcal::record::content::estimates_of;
use dockcal::record::{Store, CURRENT_VERSION, SCHEMA_V1, TEST_PAUSE_ENV};
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};
use std::path::Path;
use std::process::Command;

fn envelope() -> dockcal::rig::JointBox {
    dockcal::io::Problem::load(&root().join("problems/paper-rig.toml"))
        .unwrap()
        .rig
        .envelope
}

/// The estimates of a calibration of an 80-row log of the rig `truth`, noise 1″, 1″, 1.5″.
fn calibrated(truth: RigParams, seed: u64) -> dockcal::drift::Estimates {
    let spec = SimulationSpec {
        poses: PoseSet::Random { n: 80 },
        noise: [1.0, 1.0, 1.5].map(arcsec_to_rad),
        truth,
        seed,
        ..Default::default()
    };
    let log = simulate(&spec, &envelope()).unwrap();
    estimates_of(&calibrate(&log.rows, &CalibrationSettings::default()).unwrap())
}

/// Two independent logs of one rig: the joint p-values are uniform (Monte Carlo, the
/// independent check of the χ² and its degrees of freedom): the share below 0.05 is
/// about 5 % and the mean about 1/2. A rig whose δ₁ moved 6″ (about 8 combined σ) is
/// flagged, δ₁ named as moved and the others not.
#[test]
fn the_drift_test_holds_its_level_and_flags_a_moved_bias_psi() {
    let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let n = 60u64;
    let p: Vec<f64> = (0..n)
        .map(|k| {
            let a = calibrated(truth, 1000 + 2 * k);
            let b = calibrated(truth, 1001 + 2 * k);
            compare(&a, &b).unwrap().p_value
        })
        .collect();
    let below = p.iter().filter(|&&x| x < 0.05).count();
    // Binomial(60, 0.05): P(X >= 10) = 0.0015.
    assert!(below <= 9, "{below} of {n} below 0.05: {p:?}");
    let mean = p.iter().sum::<f64>() / n as f64;
    // Uniform: mean 1/2, σ of the mean 0.289/√60 = 0.037; 3.5σ.
    assert!((mean - 0.5).abs() < 0.13, "mean p {mean}");
    // Level check of the per-term z: about N(0, 1) (|z| > 3 rare).
    let moved = RigParams::from_arcsec(25.0, -18.0, 13.5, -9.0, 6.0);
    let d = compare(&calibrated(truth, 7), &calibrated(moved, 8)).unwrap();
    assert!(d.drifted && d.p_value < 1e-6, "{d:?}");
    let z = |t: &str| d.terms.iter().find(|x| x.term == t).unwrap().z;
    assert!(z("bias_psi") > 5.0, "{d:?}");
    let w = d.words("2026-11-02");
    assert!(
        w.contains("bias_psi moved") && w.contains("since 2026-11-02"),
        "{w}"
    );
    assert!(w.contains("the rig drifted"), "{w}");
}

/// A database of the first schema, written here by plain SQL as dockcal's first
/// version wrote it, opens migrated: its record reads back, and the deployments
/// (version 2) work on it.
#[test]
fn a_version_1_database_is_migrated() {
    let tmp = tempfile::tempdir().unwrap();
    let db = tmp.path().join("v1.db");
    {
        let c = rusqlite::Connection::open(&db).unwrap();
        c.execute_batch(SCHEMA_V1).unwrap();
        c.execute_batch(
            "INSERT INTO dockcal_schema VALUES (1);
             INSERT INTO runs (run_id, kind, rig_id, operator, recorded_utc, command, dockcal_version,
                 git_commit, model, loss, terms, covariance_json)
                 VALUES ('20261101T000000Z-0000aaaa', 'run', 'rig-7', 'ann', '2026-11-01T00:00:00Z',
                 'dockcal run', '0.1.0', 'abc', 'exact', 'huber', 'paper', '[[4.0]]');
             INSERT INTO estimates VALUES ('20261101T000000Z-0000aaaa', 0, 'delta1', 'arcsec', 25.5, 2.0);
             INSERT INTO files VALUES ('20261101T000000Z-0000aaaa', 'out/compensation.csv', 'ab', 3);",
        )
        .unwrap();
    }
    let mut s = Store::open(&db).unwrap();
    assert_eq!((s.version().unwrap(), CURRENT_VERSION), (3, 3));
    let r = s.get("20261101T000000Z-0000aaaa").unwrap();
    assert_eq!(r.identity.operator.as_deref(), Some("ann"));
    let e = r.estimates.unwrap();
    assert_eq!((e.terms[0].value, e.covariance[0][0]), (25.5, 4.0));
    assert!(r.as_found.is_none() && r.drift.is_none());
    s.deploy(&r.run_id, None, "2026-12-01T00:00:00Z").unwrap();
    assert_eq!(s.deployed("rig-7").unwrap().unwrap().run_id, r.run_id);
    drop(s);
    // A second open finds the current version and changes nothing.
    assert_eq!(Store::open(&db).unwrap().version().unwrap(), 3);
}

/// A problem file with the record's identities.
fn rig_problem(dir: &Path, rig: &str) -> std::path::PathBuf {
    write_problem(dir, &format!("{rig}.toml"), |t| {
        t.replacen("[rig]\n", &format!("[rig]\nid = \"{rig}\"\n"), 1).replacen(
            "[instrument]\n",
            "[instrument]\nid = \"autocollimator-3\"\nserial = \"SN 4411\"\ncertificate = \"NIM-2026-0412\"\n",
            1,
        )
    })
}

/// A simulated log of the paper's rig (Δψ = `bias_psi` arcsec), with a date and
/// conditions line.
fn log(dir: &Path, name: &str, bias_psi: f64, seed: u64) -> String {
    let p = dir.join(name);
    let truth = format!("bias_psi={bias_psi}");
    run_ok(
        dir,
        &[
            "simulate",
            "--poses",
            "random",
            "--random-poses",
            "60",
            "--noise-arcsec",
            "1",
            "--seed",
            &seed.to_string(),
            "--truth",
            &truth,
            "--out",
            p.to_str().unwrap(),
            "--truth-out",
            dir.join(format!("{name}.truth.json")).to_str().unwrap(),
        ],
    );
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(
        &p,
        format!("# date: 2026-11-0{seed}\n# conditions: 21.5 C\n{text}"),
    )
    .unwrap();
    p.display().to_string()
}

/// `calibrate --record` twice on logs of one rig (Δψ moved 2″, about 12 combined σ, between them): both land
/// with their identities, date, conditions, hashes and estimates; the second says the
/// rig drifted; `history list`, `show`, `compare`, `trend --plot`, `export` answer;
/// `deploy` refuses a record without a table.
#[test]
fn calibrate_records_and_history_answers() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let prob = rig_problem(d, "rig-a");
    let prob = prob.to_str().unwrap();
    let db = d.join("rec.db");
    let dbs = db.to_str().unwrap();
    let l1 = log(d, "l1.csv", 12.0, 1);
    let l2 = log(d, "l2.csv", 14.0, 2);
    let cal = |l: &str, out: &str| {
        dockcal(
            d,
            &[
                "calibrate",
                l,
                "--problem",
                prob,
                "--out",
                out,
                "--record",
                "--db",
                dbs,
                "--operator",
                "bo",
            ],
        )
    };
    let o = cal(&l1, "c1.json");
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cal(&l2, "c2.json");
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("bias_psi moved") && out.contains("the rig drifted"),
        "{out}"
    );
    assert!(stderr(&o).contains("warning: rig rig-a"), "{}", stderr(&o));
    let s = Store::open(&db).unwrap();
    let list = s.list(Some("rig-a")).unwrap();
    assert_eq!(list.len(), 2);
    // Records made in one second tie on recorded_utc (then run id order, random): order
    // them by their logs' dates.
    let mut list = list;
    list.sort_by_key(|x| x.measured.clone());
    let r = s.get(&list[0].run_id).unwrap();
    assert_eq!(r.identity.instrument_serial.as_deref(), Some("SN 4411"));
    assert_eq!(
        r.identity.instrument_certificate.as_deref(),
        Some("NIM-2026-0412")
    );
    assert_eq!(r.identity.operator.as_deref(), Some("bo"));
    assert_eq!(
        (r.measured.as_deref(), r.conditions.as_deref()),
        (Some("2026-11-01"), Some("21.5 C"))
    );
    assert_eq!(
        r.log.as_ref().unwrap().sha256.as_deref(),
        Some(sha256(&d.join("l1.csv")).as_str())
    );
    assert_eq!(r.files.len(), 1);
    assert_eq!(
        r.files[0].sha256.as_deref(),
        Some(sha256(&d.join("c1.json")).as_str())
    );
    // The run id is the calibration's own.
    let c1: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("c1.json")).unwrap()).unwrap();
    assert_eq!(c1["provenance"]["run_id"], r.run_id.as_str());
    let e = r.estimates.as_ref().unwrap();
    assert!(
        (e.terms[0].value - c1["parameters"]["delta1"]["value_arcsec"].as_f64().unwrap()).abs()
            < 1e-12
    );
    let later = s.get(&list[1].run_id).unwrap();
    assert_eq!(later.drift.as_ref().unwrap()["against"], r.run_id.as_str());

    let h = |args: &[&str]| {
        let mut v = vec!["history", "--db", dbs];
        v.extend_from_slice(args);
        dockcal(d, &v)
    };
    let o = h(&["list"]);
    assert!(
        stdout(&o).contains(&r.run_id) && stdout(&o).contains("2 records"),
        "{}",
        stderr(&o)
    );
    let o = h(&["show", &r.run_id[..20]]);
    assert!(stdout(&o).contains("NIM-2026-0412"), "{}", stdout(&o));
    let o = h(&["compare", &list[0].run_id, &list[1].run_id]);
    assert!(stdout(&o).contains("bias_psi moved"), "{}", stdout(&o));
    let o = dockcal(
        d,
        &[
            "--json",
            "history",
            "--db",
            dbs,
            "compare",
            &list[0].run_id,
            &list[1].run_id,
        ],
    );
    let j: dockcal::drift::Drift = serde_json::from_slice(&o.stdout).unwrap();
    assert!(j.drifted);
    let o = h(&["trend", "--term", "delta1", "--plot", "t.svg"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read_to_string(d.join("t.svg"))
        .unwrap()
        .contains("<svg"));
    let o = h(&["export", "--format", "json"]);
    // Every figure's key names its unit; the export reads back to the records.
    let back = dockcal::record::export::from_json(serde_json::from_slice(&o.stdout).unwrap());
    let back = back.unwrap();
    assert_eq!(back, s.all(None).unwrap());
    let o = h(&["export", "--format", "csv"]);
    let csv = stdout(&o);
    assert!(
        csv.starts_with("# made by") && csv.contains("run_id,kind,rig_id"),
        "{csv}"
    );
    assert_eq!(csv.lines().filter(|l| l.contains(",delta1,")).count(), 2);
    let o = h(&["deploy", &r.run_id]);
    assert_fails(&o, 2, &["recorded no table"], &tmp.path().join("none"));
    let o = h(&["show", "nosuchrun"]);
    assert_fails(&o, 2, &["no record of run"], &tmp.path().join("none"));
    // --record without a problem is refused before the fit.
    let o = dockcal(
        d,
        &[
            "calibrate",
            &l1,
            "--out",
            "c3.json",
            "--record",
            "--db",
            dbs,
        ],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(!d.join("c3.json").exists());
}

/// The SHA-256 of a file by the system's `sha256sum` (coreutils), independent of dockcal's.
fn sha256(p: &Path) -> String {
    let o = Command::new("sha256sum").arg(p).output().unwrap();
    String::from_utf8_lossy(&o.stdout)
        .split_whitespace()
        .next()
        .unwrap()
        .to_string()
}

/// Four `run`s at once into one database all land; the database is sound; `--no-record`
/// writes none; `deploy` marks a run's table.
#[test]
fn four_concurrent_runs_all_land() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let l = log(d, "l.csv", 12.0, 3);
    let db = d.join("shared.db");
    let children: Vec<_> = (0..4)
        .map(|k| {
            Command::new(env!("CARGO_BIN_EXE_dockcal"))
                .args([
                    "run",
                    &l,
                    "--out",
                    &format!("p{k}"),
                    "--db",
                    db.to_str().unwrap(),
                ])
                .args(["--grid-spacing-deg", "2.5", "-q"])
                .current_dir(d)
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for c in children {
        let o = c.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let s = Store::open(&db).unwrap();
    assert_eq!(s.integrity_check().unwrap(), "ok");
    let list = s.list(None).unwrap();
    assert_eq!(list.len(), 4, "{list:?}");
    // Each record's files are its own folder's, with their hashes as on disk.
    for k in 0..4 {
        let rec: dockcal::report::RunRecord = serde_json::from_str(
            &std::fs::read_to_string(d.join(format!("p{k}/run.json"))).unwrap(),
        )
        .unwrap();
        let r = s.get(&rec.run_id).unwrap();
        assert_eq!(r.files.len(), rec.files.len());
        for f in &r.files {
            assert_eq!(
                f.sha256.as_deref(),
                Some(sha256(&d.join(&f.path)).as_str()),
                "{}",
                f.path
            );
        }
        assert!(r.verification.is_some());
    }
    run_ok(
        d,
        &[
            "history",
            "--db",
            db.to_str().unwrap(),
            "deploy",
            &list[0].run_id,
        ],
    );
    assert_eq!(
        s.deployed("paper-rig").unwrap().unwrap().run_id,
        list[0].run_id
    );
    // As found: the next run verifies the deployed table against its calibration, as
    // `dockcal verify` does on the committed files.
    let table = s
        .get(&list[0].run_id)
        .unwrap()
        .files
        .into_iter()
        .find(|f| f.path.ends_with("compensation.csv"))
        .unwrap()
        .path;
    let l2 = log(d, "l2.csv", 12.5, 6);
    let out = run_ok(
        d,
        &[
            "run",
            &l2,
            "--out",
            "n",
            "--db",
            db.to_str().unwrap(),
            "--grid-spacing-deg",
            "2.5",
        ],
    );
    assert!(out.contains("== as found"), "{out}");
    let rec: dockcal::report::RunRecord =
        serde_json::from_str(&std::fs::read_to_string(d.join("n/run.json")).unwrap()).unwrap();
    let found = s.get(&rec.run_id).unwrap().as_found.unwrap();
    assert_eq!(found["deployed_run"], list[0].run_id.as_str());
    run_ok(
        d,
        &[
            "verify",
            "--table",
            &table,
            "--calibration",
            "n/calibration.json",
            "--out",
            "vf",
        ],
    );
    let vf: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("vf/verify.json")).unwrap()).unwrap();
    for ax in ["yaw", "roll", "pitch"] {
        let a = found["as_found"]["after"]["worst_arcsec"][ax]
            .as_f64()
            .unwrap();
        let b = vf["model"]["after"]["worst_arcsec"][ax].as_f64().unwrap();
        assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{ax}: {a} vs {b}");
    }
    let o = dockcal(
        d,
        &[
            "run",
            &l,
            "--out",
            "q",
            "--no-record",
            "--grid-spacing-deg",
            "2.5",
        ],
    );
    assert!(o.status.success());
    assert!(!d.join("dockcal.db").exists());
}

/// SIGKILL while a record's transaction is open (the documented test hook holds it
/// open) leaves a sound database without the record; a later record lands. Kills at
/// random times of a whole `calibrate --record` leave every record whole or absent.
#[test]
fn a_kill_mid_record_leaves_it_whole_or_absent() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let prob = rig_problem(d, "rig-k");
    let l = log(d, "l.csv", 12.0, 4);
    let db = d.join("k.db");
    let args = |out: &str| {
        vec![
            "calibrate".to_string(),
            l.clone(),
            "--problem".into(),
            prob.display().to_string(),
            "--out".into(),
            out.into(),
            "--record".into(),
            "--db".into(),
            db.display().to_string(),
        ]
    };
    let run = |out: &str, pause: Option<&str>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_dockcal"));
        c.args(args(out))
            .current_dir(d)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null());
        if let Some(ms) = pause {
            c.env(TEST_PAUSE_ENV, ms);
        }
        c.spawn().unwrap()
    };
    // A first record, so that the kill below is not on a new database's first write.
    assert!(run("c0.json", None).wait().unwrap().success());
    let mut child = run("c1.json", Some("20000"));
    let t0 = std::time::Instant::now();
    while !d.join("c1.json").exists() {
        assert!(
            t0.elapsed().as_secs() < 60,
            "the calibration never committed"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    child.kill().unwrap();
    child.wait().unwrap();
    let check = |n: usize| {
        let s = Store::open(&db).unwrap();
        assert_eq!(s.integrity_check().unwrap(), "ok");
        let all = s.all(None).unwrap();
        assert_eq!(all.len(), n, "{all:?}");
        for r in &all {
            assert_eq!(r.files.len(), 1, "a record whole: {r:?}");
            assert_eq!(r.estimates.as_ref().unwrap().terms.len(), 5);
        }
    };
    check(1);
    // Kills at random times (a seeded spread over a run's length): whole or absent.
    let mut landed = 1;
    for (k, ms) in [40u64, 90, 150, 230, 330].iter().enumerate() {
        let mut c = run(&format!("r{k}.json"), None);
        std::thread::sleep(std::time::Duration::from_millis(*ms));
        let _ = c.kill();
        let st = c.wait().unwrap();
        if st.success() {
            landed += 1;
        }
        let s = Store::open(&db).unwrap();
        landed = landed.max(s.list(None).unwrap().len());
        check(landed);
    }
    assert!(run("c2.json", None).wait().unwrap().success());
    check(landed + 1);
}

/// A file at the database path that is not a dockcal record (text, another program's
/// SQLite database, a corrupt one): exit 2 before any work, nothing written, the file
/// byte for byte as it was.
#[test]
fn a_foreign_or_corrupt_database_is_refused_untouched() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let prob = rig_problem(d, "rig-f");
    let l = log(d, "l.csv", 12.0, 5);
    std::fs::write(d.join("text.db"), "name,value\nx,1\n").unwrap();
    {
        let c = rusqlite::Connection::open(d.join("other.db")).unwrap();
        c.execute_batch("CREATE TABLE users (name TEXT); INSERT INTO users VALUES ('ann');")
            .unwrap();
    }
    // A dockcal database whose first page (the schema) is overwritten.
    drop(Store::open(&d.join("bad.db")).unwrap());
    {
        let c = rusqlite::Connection::open(d.join("bad.db")).unwrap();
        c.query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |_| Ok(()))
            .unwrap();
        c.query_row("PRAGMA journal_mode=DELETE", [], |_| Ok(()))
            .unwrap();
    }
    let mut bytes = std::fs::read(d.join("bad.db")).unwrap();
    for b in &mut bytes[100..4096] {
        *b = 0x5a;
    }
    std::fs::write(d.join("bad.db"), &bytes).unwrap();
    for name in ["text.db", "other.db", "bad.db"] {
        let p = d.join(name);
        let before = std::fs::read(&p).unwrap();
        let out = d.join(format!("out-{name}"));
        let o = dockcal(
            d,
            &[
                "calibrate",
                &l,
                "--problem",
                prob.to_str().unwrap(),
                "--out",
                out.join("c.json").to_str().unwrap(),
                "--record",
                "--db",
                p.to_str().unwrap(),
            ],
        );
        assert_fails(&o, 2, &[name], &out);
        let o = dockcal(
            d,
            &[
                "run",
                &l,
                "--out",
                out.to_str().unwrap(),
                "--db",
                p.to_str().unwrap(),
            ],
        );
        assert_fails(&o, 2, &[name], &out);
        let o = dockcal(d, &["history", "--db", p.to_str().unwrap(), "list"]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert_eq!(std::fs::read(&p).unwrap(), before, "{name} changed");
        assert!(!d.join(format!("{name}-wal")).exists(), "{name}");
    }
}

/// `--db` in a folder that does not exist is refused before the fit (exit 2, nothing
/// written); a file streamed at the commit (`--residuals`) is recorded with its SHA-256
/// like the staged ones.
#[test]
fn a_missing_db_folder_is_refused_first_and_streamed_files_are_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let prob = rig_problem(d, "rig-s");
    let prob = prob.to_str().unwrap();
    let l = log(d, "l.csv", 3.0, 3);
    let cal = |db: &str| {
        let args = ["calibrate", &l, "--problem", prob, "-o", "c.json"];
        let mut args = args.to_vec();
        args.extend(["--residuals", "r.csv", "--record", "--db", db]);
        dockcal(d, &args)
    };
    let o = cal("no/such/rec.db");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("does not exist"), "{}", stderr(&o));
    assert!(!d.join("c.json").exists() && !d.join("r.csv").exists());
    let o = cal("rec.db");
    assert!(o.status.success(), "{}", stderr(&o));
    let s = Store::open(&d.join("rec.db")).unwrap();
    let list = s.list(Some("rig-s")).unwrap();
    let r = s.get(&list[0].run_id).unwrap();
    let recorded: Vec<(String, Option<String>)> = r
        .files
        .iter()
        .map(|f| (f.path.clone(), f.sha256.clone()))
        .collect();
    for f in ["c.json", "r.csv"] {
        let hash = Some(sha256(&d.join(f)));
        assert!(
            recorded.iter().any(|(p, h)| p.ends_with(f) && *h == hash),
            "{f} not recorded with its hash: {recorded:?}"
        );
    }
}
