//! Release-mode benchmarks of the rig's record: `cargo bench --bench record [-- DB]`.
//!
//! Fills a database with 10,000 records of realistic size (twelve terms with their
//! full covariance, ten files, the verification's figures) and times one record's
//! insert, `list` over all of them, `get` of one and the drift test of two. The
//! database is left at DB (default `target/record-bench.db`) so that the command
//! line can be timed on it too:
//! `/usr/bin/time -f "%e s" target/release/dockcal history --db target/record-bench.db list > /dev/null`.

use dockcal::drift::{compare, Estimates, TermValue};
use dockcal::io::provenance::RunInput;
use dockcal::record::{Identity, Record, Store};
use std::path::{Path, PathBuf};
mod common;

use common::time;
use std::time::Instant;

/// A record of twelve terms (a 12 × 12 covariance) and ten files.
fn record(k: usize) -> Record {
    let names = [
        "delta1",
        "delta2",
        "bias_psi",
        "bias_theta",
        "bias_phi",
        "mount_x",
        "mount_y",
        "target_y",
        "target_z",
        "scale_psi",
        "scale_theta",
        "scale_phi",
    ];
    let terms = names
        .iter()
        .enumerate()
        .map(|(i, n)| TermValue {
            term: n.to_string(),
            unit: if i >= 9 { "ppm" } else { "arcsec" }.into(),
            value: 10.0 + i as f64 + 1e-3 * k as f64,
            sigma: Some(0.5 + 0.01 * i as f64),
        })
        .collect();
    let covariance = (0..12)
        .map(|i| (0..12).map(|j| if i == j { 0.25 } else { 0.01 }).collect())
        .collect();
    Record {
        run_id: format!("20261224T{:06}Z-{k:08x}", k % 240000),
        kind: "run".into(),
        identity: Identity {
            rig_id: format!("rig-{}", k % 7),
            instrument_id: Some("autocollimator-3".into()),
            operator: Some("bench".into()),
            ..Default::default()
        },
        measured: Some("2026-11-02".into()),
        conditions: Some("21.5 C".into()),
        recorded_utc: format!("2026-12-24T00:00:00.{k:06}Z"),
        command: "dockcal run log.csv --out out".into(),
        dockcal_version: "0.1.0".into(),
        git_commit: "0123456789abcdef0123456789abcdef01234567".into(),
        log: Some(RunInput::of_bytes(Path::new("log.csv"), b"log")),
        problem: Some(RunInput::of_bytes(Path::new("p.toml"), b"toml")),
        model: Some("exact".into()),
        loss: Some("huber".into()),
        terms: Some("paper,mount,target,scale".into()),
        estimates: Some(Estimates { terms, covariance }),
        files: (0..10)
            .map(|f| RunInput::of_bytes(Path::new(&format!("out/file{f}.csv")), b"x"))
            .collect(),
        verification: Some(
            serde_json::json!({"worst_arcsec": [1.0, 2.0, 3.0], "rms_arcsec": [0.1, 0.2, 0.3]}),
        ),
        as_found: None,
        drift: None,
    }
}

fn main() {
    let db: PathBuf = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .map_or_else(|| PathBuf::from("target/record-bench.db"), PathBuf::from);
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", db.display()));
    }
    let n = 10_000;
    let t0 = Instant::now();
    let mut s = Store::open(&db).unwrap();
    for k in 0..n {
        s.insert(&record(k)).unwrap();
    }
    println!(
        "filled {} with {n} records in {:.2} s",
        db.display(),
        t0.elapsed().as_secs_f64()
    );
    let mut k = n;
    time("insert one record (12 terms, 10 files)", 20, || {
        k += 1;
        s.insert(&record(k)).unwrap()
    });
    time("open (schema current)", 20, || Store::open(&db).unwrap());
    time("list, 10,000 records", 10, || s.list(None).unwrap().len());
    time("list --rig, about 1,430 records", 10, || {
        s.list(Some("rig-3")).unwrap().len()
    });
    let ids: Vec<String> = s
        .list(Some("rig-3"))
        .unwrap()
        .into_iter()
        .map(|x| x.run_id)
        .collect();
    time("get one record", 20, || s.get(&ids[5]).unwrap());
    time("compare: two gets and the drift test", 20, || {
        let a = s.get(&ids[5]).unwrap();
        let b = s.get(&ids[6]).unwrap();
        compare(a.estimates.as_ref().unwrap(), b.estimates.as_ref().unwrap()).unwrap()
    });
}
