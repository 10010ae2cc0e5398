//! The loop closed on the real binary: simulate → calibrate → compensate → simulate a log
//! measured with the table applied (`simulate --table`) → `verify --log`. The measured worst
//! case is computed here from the logs themselves (attitude − ideal attitude at the desired
//! setpoint), not taken from dockcal's report, and must be cut at least 10×.

#![allow(clippy::needless_range_loop)]

use crate::common;
use common::*;
use dockcal::io::log::{read_log, LogOptions};
use dockcal::model::{rad_to_arcsec, ModelKind, RigParams};
use std::path::Path;

/// Per axis, the worst |measured − ideal| over a log (arcsec).
fn measured_worst(log: &Path) -> [f64; 3] {
    let rows = read_log(log, LogOptions::default()).unwrap().rows;
    assert!(rows.len() >= 100);
    let mut w = [0.0f64; 3];
    for m in &rows {
        let ideal = ModelKind::Exact.attitude(&RigParams::ideal(), &m.cmd);
        let e = m.att.minus(&ideal);
        for k in 0..3 {
            w[k] = w[k].max(rad_to_arcsec(e[k].abs()));
        }
    }
    w
}

fn ok(dir: &Path, args: &[&str]) -> String {
    let o = dockcal(dir, args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    stdout(&o)
}

#[test]
fn a_log_measured_with_the_table_has_its_worst_case_cut_tenfold() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let sim = |seed: &str, out: &str, extra: &[&str]| {
        let mut a = vec![
            "simulate",
            "--poses",
            "random",
            "--random-poses",
            "300",
            "--noise-arcsec",
            "0.1",
            "--seed",
            seed,
            "--out",
            out,
        ];
        a.extend_from_slice(extra);
        ok(d, &a);
    };
    sim("11", "cal.csv", &[]);
    ok(d, &["calibrate", "cal.csv", "--out", "cal.json"]);
    ok(d, &["compensate", "cal.json", "--out", "t.csv"]);
    // The same poses and noise measured without and with the table.
    sim("12", "before.csv", &[]);
    sim("12", "after.csv", &["--table", "t.csv"]);
    let head = std::fs::read_to_string(d.join("after.csv")).unwrap();
    assert!(head.contains("# table applied: t.csv"), "{head}");
    let (b, a) = (
        measured_worst(&d.join("before.csv")),
        measured_worst(&d.join("after.csv")),
    );
    let (wb, wa) = (
        b.iter().cloned().fold(0.0, f64::max),
        a.iter().cloned().fold(0.0, f64::max),
    );
    assert!(
        wb > 5.0,
        "the rig's errors are there without the table: {b:?}"
    );
    assert!(
        wa * 10.0 <= wb,
        "worst case {wb}\" -> {wa}\": cut less than 10x"
    );
    for k in 0..3 {
        assert!(a[k] * 5.0 <= b[k], "axis {k}: {}\" -> {}\"", b[k], a[k]);
    }
    // verify --log reports the measured figures beside the predicted ones, and they are
    // the ones computed here.
    let text = ok(
        d,
        &[
            "verify",
            "--table",
            "t.csv",
            "--calibration",
            "cal.json",
            "--log",
            "after.csv",
            "--out",
            "v",
        ],
    );
    assert!(
        text.contains("measured, with table") && text.contains("predicted vs measured"),
        "{text}"
    );
    let v: dockcal::io::sidecar::VerifyReport =
        serde_json::from_str(&std::fs::read_to_string(d.join("v/verify.json")).unwrap()).unwrap();
    let m = v.measured.expect("the measured check");
    assert!(!m.table_seems_not_applied);
    for k in 0..3 {
        assert!(
            (m.measured_after.worst_arcsec[k] - a[k]).abs() < 1e-6,
            "{k}"
        );
    }
    // A log taken without the table is told apart.
    let o = dockcal(
        d,
        &[
            "verify",
            "--table",
            "t.csv",
            "--calibration",
            "cal.json",
            "--log",
            "before.csv",
            "--out",
            "v2",
        ],
    );
    assert!(
        stderr(&o).contains("was the table applied"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn simulate_refuses_a_table_whose_sidecar_says_another_rule() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    ok(d, &["run", "--out", "o"]);
    let side = d.join("o/compensation.json");
    let text = std::fs::read_to_string(&side).unwrap();
    std::fs::write(
        &side,
        text.replace("bilinear in (psi, theta)", "bicubic in (psi, theta)"),
    )
    .unwrap();
    let o = dockcal(
        d,
        &[
            "simulate",
            "--table",
            "o/compensation.csv",
            "--out",
            "m.csv",
        ],
    );
    assert_fails(&o, 2, &["bicubic", "interpolation"], &d.join("nothing"));
    assert!(!d.join("m.csv").exists());
}
