//! End-to-end tests of `dockcal simulate` and `dockcal calibrate` on the real binary.

use crate::common;
use common::*;
use std::path::{Path, PathBuf};

const HEADER: &str = "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg";

/// A small valid log (grid over 0-10 deg) written by the real `simulate`.
fn small_log(dir: &Path) -> PathBuf {
    let p = dir.join("log.csv");
    let o = dockcal(
        &root(),
        &[
            "simulate",
            "--grid-points",
            "6",
            "--out",
            p.to_str().unwrap(),
            "--truth-out",
            dir.join("truth.json").to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    p
}

/// Replaces line `n` (1-based) of a file.
fn set_line(p: &Path, n: usize, text: &str) {
    let mut lines: Vec<String> = std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    lines[n - 1] = text.to_string();
    std::fs::write(p, lines.join("\n") + "\n").unwrap();
}

fn calibrate_fails(log: &Path, extra: &[&str], code: i32, needles: &[&str]) {
    let dir = log.parent().unwrap();
    let out = dir.join("cal-out");
    let cal = out.join("cal.json");
    let mut args = vec![
        "calibrate",
        log.to_str().unwrap(),
        "--out",
        cal.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = dockcal(dir, &args);
    assert_fails(&o, code, needles, &out);
}

#[test]
fn sample_log_calibrates_near_its_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let cal = tmp.path().join("cal.json");
    let o = dockcal(
        &root(),
        &[
            "calibrate",
            "data/sample-rig-log.csv",
            "--loss",
            "huber",
            "--out",
            cal.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    for needle in [
        "delta1",
        "correlations",
        "residual RMS (arcsec)",
        "iterations",
        "condition number",
        "outliers:",
    ] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("data/sample-rig-truth.json")).unwrap(),
    )
    .unwrap();
    for name in ["delta1", "delta2", "bias_psi", "bias_theta", "bias_phi"] {
        let v = rep["parameters"][name]["value_arcsec"].as_f64().unwrap();
        let s = rep["parameters"][name]["std_arcsec"].as_f64().unwrap();
        let t = truth["parameters"][name]["value_arcsec"].as_f64().unwrap();
        assert!((v - t).abs() < 4.0 * s, "{name}: {v} ± {s} vs truth {t}");
    }
    for key in [
        "correlation",
        "residual_rms_arcsec",
        "model",
        "n_rows",
        "status",
    ] {
        assert!(!rep[key].is_null(), "{key}");
    }
    assert_eq!(rep["model"], "exact");
    assert_eq!(rep["status"], "converged");
    assert!(rep["residual_rms_arcsec"]["pitch"].as_f64().is_some());
    // The sample's four outlier rows are reported at their file lines (row + 3: two comments and the header).
    let lines: std::collections::BTreeSet<u64> = rep["outliers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["line"].as_u64().unwrap())
        .collect();
    let want: std::collections::BTreeSet<u64> = truth["outlier_rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_u64().unwrap() + 3)
        .collect();
    assert_eq!(lines, want);
}

#[test]
fn bad_fields_name_file_line_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let log = small_log(tmp.path());
    let text = std::fs::read_to_string(&log).unwrap();
    let cases: [(&str, &str, &[&str]); 6] = [
        (
            "1,2,3,,0.1,0.2",
            "missing",
            &["log.csv:6: `yaw_deg`: missing value (expected a number)"],
        ),
        (
            "1,2,3,0.1,0.2",
            "ragged",
            &["log.csv:6:1: ragged row: 5 fields where the header has 6"],
        ),
        (
            "1,2,3,abc,0.1,0.2",
            "nan-text",
            &["log.csv:6: `yaw_deg`: `abc` is not a number"],
        ),
        (
            "1,2,3,NaN,0.1,0.2",
            "nan",
            &["log.csv:6: `yaw_deg`: `NaN` is not a finite number"],
        ),
        (
            "1,2,3,0.1,inf,0.2",
            "inf",
            &["log.csv:6: `roll_deg`: `inf` is not a finite number"],
        ),
        (
            "1,95,3,0.1,0.2,0.3",
            "domain",
            &["log.csv:6: `theta_cmd_deg`: |theta| = 95° is outside the model's domain (|theta| < 90°)"],
        ),
    ];
    for (row, _name, needles) in cases {
        std::fs::write(&log, &text).unwrap();
        set_line(&log, 6, row);
        calibrate_fails(&log, &[], 2, needles);
    }
}

#[test]
fn skip_bad_rows_skips_and_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let log = small_log(tmp.path());
    set_line(&log, 6, "1,2,3,abc,0.1,0.2");
    set_line(&log, 9, "1,2,3");
    let cal = tmp.path().join("cal.json");
    let o = dockcal(
        tmp.path(),
        &[
            "calibrate",
            log.to_str().unwrap(),
            "--skip-bad-rows",
            "--out",
            cal.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("skipped 2 bad rows"), "{}", stderr(&o));
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    assert_eq!(rep["n_rows"], 34);
}

#[test]
fn bad_files_are_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("log.csv");
    let empty = "the file is empty (expected a header row and measurements)";
    std::fs::write(&log, "").unwrap();
    calibrate_fails(&log, &[], 2, &[&format!("log.csv:1:1: {empty}")]);
    std::fs::write(&log, "# only a comment\n").unwrap();
    calibrate_fails(&log, &[], 2, &[&format!("log.csv:1:1: {empty}")]);
    std::fs::write(&log, format!("# c\n{HEADER}\n")).unwrap();
    calibrate_fails(
        &log,
        &[],
        2,
        &["log.csv:2:1: the log has a header but no rows"],
    );
    std::fs::write(
        &log,
        "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg\n1,2,3,4,5\n",
    )
    .unwrap();
    calibrate_fails(
        &log,
        &[],
        2,
        &["log.csv:1: `pitch_deg`: missing column (expected `pitch_deg` or `pitch_rad`; a log needs psi_cmd, theta_cmd, phi_cmd, yaw, roll, pitch; found psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg)"],
    );
    std::fs::write(&log, format!("{HEADER},yaw_rad\n1,2,3,4,5,6,7\n")).unwrap();
    calibrate_fails(
        &log,
        &[],
        2,
        &["log.csv:1: `yaw_deg`: both `yaw_deg` and `yaw_rad` are present; give one"],
    );
    std::fs::write(&log, format!("{HEADER},yaw_sigma_arcsec\n1,2,3,4,5,6,7\n")).unwrap();
    calibrate_fails(
        &log,
        &[],
        2,
        &["log.csv:1: `roll_sigma_arcsec`: missing column: give all three sigma columns or none"],
    );
    calibrate_fails(
        &tmp.path().join("absent.csv"),
        &[],
        2,
        &["absent.csv: cannot read: "],
    );
}

#[test]
fn bad_options_are_usage_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let log = small_log(tmp.path());
    let names = "(expected delta1, delta2, bias_psi, bias_theta, bias_phi, mount_x, mount_y, target_y, target_z, scale_psi, scale_theta, scale_phi)";
    let cases: [(&[&str], &[&str]); 9] = [
        (
            &["--fix", "delta3=1"],
            &["error: --fix `delta3=1`: unknown parameter `delta3`", names],
        ),
        (
            &["--fix", "delta1=abc"],
            &["error: --fix delta1: `abc` is not a number"],
        ),
        (
            &["--fix", "bias_phi=inf"],
            &["error: --fix bias_phi: `inf` is not finite"],
        ),
        (
            &["--fix", "delta1"],
            &["error: --fix `delta1`: expected NAME=VALUE"],
        ),
        (
            &["--loss", "tukey"],
            &[
                "error: invalid value 'tukey' for '--loss <LOSS>'",
                "[possible values: squared, huber, cauchy]",
            ],
        ),
        (
            &["--max-iterations", "0"],
            &["error: calibration.max_iterations = 0 must be at least 1"],
        ),
        (
            &["--outlier-threshold=-1"],
            &["error: calibration.outlier_threshold = -1 must be positive and finite"],
        ),
        (
            &["--outlier-threshold", "NaN"],
            &["error: calibration.outlier_threshold = NaN must be positive and finite"],
        ),
        (
            &["--model", "linear"],
            &[
                "error: invalid value 'linear' for '--model <MODEL>'",
                "exact, closed",
            ],
        ),
    ];
    for (extra, needles) in cases {
        calibrate_fails(&log, extra, 2, needles);
    }
}

#[test]
fn loss_alias_l2_is_the_squared_loss() {
    let tmp = tempfile::tempdir().unwrap();
    let log = small_log(tmp.path());
    let cal = tmp.path().join("cal.json");
    let o = dockcal(
        tmp.path(),
        &[
            "calibrate",
            log.to_str().unwrap(),
            "--loss",
            "l2",
            "--out",
            cal.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    assert_eq!(rep["loss"], "squared");
    assert_eq!(
        rep["weighting"],
        "per-axis residual variance (covariance scaled by it)"
    );
}

#[test]
fn radians_in_degree_columns_are_refused_unless_forced() {
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("log.csv");
    let mut s = format!("{HEADER}\n");
    for i in 0..6 {
        for j in 0..6 {
            let (p, t) = (
                (i as f64 * 2.0f64).to_radians(),
                (j as f64 * 2.0f64).to_radians(),
            );
            s.push_str(&format!("{p},{t},0,{p},{t},0\n"));
        }
    }
    std::fs::write(&log, s).unwrap();
    let out = tmp.path().join("out");
    let cal = out.join("c.json");
    let args = [
        "calibrate",
        log.to_str().unwrap(),
        "--out",
        cal.to_str().unwrap(),
    ];
    let o = dockcal(tmp.path(), &args);
    // 10 deg = 0.1745 rad: what the values look like, at the header's line.
    assert_fails(
        &o,
        2,
        &[
            "log.csv:1: `",
            "look like radians",
            "at most 0.1745",
            "--force-units",
        ],
        &out,
    );
    let mut forced = args.to_vec();
    forced.push("--force-units");
    let o = dockcal(tmp.path(), &forced);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("warning:") && stderr(&o).contains("--force-units"));
    assert!(cal.exists());
}

/// A copy of the sample log with line `line`'s field `col` (0-based) replaced.
fn sample_with(dir: &std::path::Path, line: usize, col: usize, value: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join("data/sample-rig-log.csv")).unwrap();
    let out: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(k, l)| {
            if k + 1 != line {
                return l.to_string();
            }
            let mut f: Vec<&str> = l.split(',').collect();
            f[col] = value;
            f.join(",")
        })
        .collect();
    let p = dir.join(format!("s{line}_{col}.csv"));
    std::fs::write(&p, out.join("\n") + "\n").unwrap();
    p
}

#[test]
fn absurd_values_are_refused_naming_the_value_and_never_hang() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let cal = out.join("c.json");
    let cal = cal.to_str().unwrap();
    // The repros: yaw 1e6 deg and 1e200 deg (line 4 is the second row).
    for (col, v, want) in [
        (
            3,
            "1e6",
            "`yaw_deg`: `1e6` is out of range (allowed |value| <= 360 deg)",
        ),
        (3, "1e200", "`yaw_deg`: `1e200` is out of range"),
        (
            4,
            "-91",
            "`roll_deg`: `-91` is out of range (allowed |value| <= 90 deg)",
        ),
        (2, "1e300", "`phi_cmd_deg`: `1e300` is out of range"),
    ] {
        let log = sample_with(tmp.path(), 4, col, v);
        let o = dockcal(
            tmp.path(),
            &["calibrate", log.to_str().unwrap(), "--out", cal],
        );
        assert_fails(&o, 2, &[":4: ", want], &out);
    }
    for bad in [
        "delta1=90deg",
        "delta1=1e6",
        "bias_phi=-3601",
        "delta2=0.1rad",
    ] {
        let log = root().join("data/sample-rig-log.csv");
        let o = dockcal(
            tmp.path(),
            &[
                "calibrate",
                log.to_str().unwrap(),
                "--fix",
                bad,
                "--out",
                cal,
            ],
        );
        let value = bad.split('=').nth(1).unwrap();
        assert_fails(
            &o,
            2,
            &[&format!("`{value}`"), "out of range", "3600 arcsec"],
            &out,
        );
    }
    // Sigmas at 1e-160 arcsec would overflow the weights: refused with the value.
    let log = tmp.path().join("sig.csv");
    std::fs::write(
        &log,
        format!("{HEADER},yaw_sigma_arcsec,roll_sigma_arcsec,pitch_sigma_arcsec\n1,1,0,1,1,0,1,1,1\n2,3,0,2,3,0,1e-160,1,1\n"),
    )
    .unwrap();
    let o = dockcal(
        tmp.path(),
        &["calibrate", log.to_str().unwrap(), "--out", cal],
    );
    assert_fails(
        &o,
        2,
        &["sig.csv:3: `yaw_sigma_arcsec`: `1e-160` is not a usable standard deviation"],
        &out,
    );
}

#[test]
fn a_log_reads_from_stdin_and_from_a_fifo_once() {
    let tmp = tempfile::tempdir().unwrap();
    let log = root().join("data/sample-rig-log.csv");
    let text = std::fs::read(&log).unwrap();
    let want = dockcal(
        tmp.path(),
        &["calibrate", log.to_str().unwrap(), "--out", "f.json"],
    );
    assert!(want.status.success(), "{}", stderr(&want));
    let want_json = std::fs::read_to_string(tmp.path().join("f.json")).unwrap();
    // `-`: the standard input, with a comment line before the log.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dockcal"))
        .args(["calibrate", "-", "--out", "s.json"])
        .current_dir(tmp.path())
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    {
        use std::io::Write;
        let mut stdin = child.stdin.take().unwrap();
        stdin.write_all(b"#\n").unwrap();
        stdin.write_all(&text).unwrap();
    }
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("600 rows"), "{}", stdout(&o));
    let got = std::fs::read_to_string(tmp.path().join("s.json")).unwrap();
    // The same rows give the same fit (the lines are one later: outliers' lines move).
    let a: serde_json::Value = serde_json::from_str(&got).unwrap();
    let b: serde_json::Value = serde_json::from_str(&want_json).unwrap();
    assert_eq!(a["parameters"], b["parameters"]);
    // A named FIFO: written by a thread, read once.
    #[cfg(unix)]
    {
        let fifo = tmp.path().join("log.fifo");
        let ok = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(ok.success());
        let f2 = fifo.clone();
        let writer = std::thread::spawn(move || std::fs::write(&f2, text).unwrap());
        let o = dockcal(
            tmp.path(),
            &["calibrate", fifo.to_str().unwrap(), "--out", "p.json"],
        );
        writer.join().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let got = std::fs::read_to_string(tmp.path().join("p.json")).unwrap();
        let c: serde_json::Value = serde_json::from_str(&got).unwrap();
        assert_eq!(c["parameters"], b["parameters"]);
        assert_eq!(c["n_rows"], 600);
    }
}

#[test]
fn verbose_lists_ignored_columns_and_rad_columns_work() {
    let tmp = tempfile::tempdir().unwrap();
    let log = small_log(tmp.path());
    // Re-express the log in radians with an extra column, in another column order.
    let text = std::fs::read_to_string(&log).unwrap();
    let mut out = String::from("# radians\ntemperature_c,pitch_rad,roll_rad,yaw_rad,phi_cmd_rad,theta_cmd_rad,psi_cmd_rad\n");
    for l in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("psi"))
    {
        let v: Vec<f64> = l
            .split(',')
            .map(|x| x.parse::<f64>().unwrap().to_radians())
            .collect();
        out.push_str(&format!(
            "21.5,{},{},{},{},{},{}\n",
            v[5], v[4], v[3], v[2], v[1], v[0]
        ));
    }
    let rad = tmp.path().join("rad.csv");
    std::fs::write(&rad, out).unwrap();
    let (c1, c2) = (tmp.path().join("c1.json"), tmp.path().join("c2.json"));
    let o = dockcal(
        tmp.path(),
        &[
            "calibrate",
            rad.to_str().unwrap(),
            "-v",
            "--out",
            c1.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("ignored columns: temperature_c"),
        "{}",
        stderr(&o)
    );
    let o = dockcal(
        tmp.path(),
        &[
            "calibrate",
            log.to_str().unwrap(),
            "--out",
            c2.to_str().unwrap(),
        ],
    );
    assert!(o.status.success());
    let j = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let (a, b) = (j(&c1), j(&c2));
    let (x, y) = (
        a["parameters"]["delta1"]["value_arcsec"].as_f64().unwrap(),
        b["parameters"]["delta1"]["value_arcsec"].as_f64().unwrap(),
    );
    assert!((x - y).abs() < 1e-6, "{x} vs {y}");
}

#[test]
fn undetermined_tilts_exit_3_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("log.csv");
    let mut s = format!("{HEADER}\n");
    for j in 0..6 {
        for f in 0..3 {
            let t = 2.0 * j as f64;
            let ph = 5.0 * f as f64;
            // The ideal rig at psi = 0: yaw 0, roll theta, pitch phi.
            s.push_str(&format!("0,{t},{ph},0.001,{},{}\n", t + 0.002, ph - 0.001));
        }
    }
    std::fs::write(&log, s).unwrap();
    calibrate_fails(
        &log,
        &[],
        3,
        &["log.csv: the log cannot determine the parameters (see NOT DETERMINED above); no calibration written"],
    );
    let o = dockcal(
        tmp.path(),
        &[
            "calibrate",
            log.to_str().unwrap(),
            "--out",
            tmp.path().join("x/c.json").to_str().unwrap(),
        ],
    );
    let text = stdout(&o);
    assert!(
        text.contains("NOT DETERMINED") && text.contains("every pose has psi = 0.0000 deg"),
        "{text}"
    );
    // Holding the tilts lets the biases be fitted.
    let cal = tmp.path().join("ok.json");
    let o = dockcal(
        tmp.path(),
        &[
            "calibrate",
            log.to_str().unwrap(),
            "--fix",
            "delta1=0",
            "--fix",
            "delta2=0",
            "--out",
            cal.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(cal.exists());
}

#[test]
fn line_numbers_survive_block_boundaries() {
    // A log of several MB, read in parallel blocks: an error deep inside names its true line.
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("big.csv");
    let o = dockcal(
        &root(),
        &[
            "simulate",
            "--poses",
            "random",
            "--random-poses",
            "60000",
            "--out",
            log.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::metadata(&log).unwrap().len() > 3 << 20);
    for line in [40_001usize, 59_999] {
        let text = std::fs::read_to_string(&log).unwrap();
        set_line(&log, line, "1,2,3,x,0.1,0.2");
        calibrate_fails(
            &log,
            &[],
            2,
            &[&format!("big.csv:{line}: `yaw_deg`: `x` is not a number")],
        );
        std::fs::write(&log, text).unwrap();
    }
}

#[test]
fn simulate_writes_log_and_truth_and_rejects_bad_options() {
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("s.csv");
    let o = dockcal(
        &root(),
        &[
            "simulate",
            "--poses",
            "groups",
            "--repeats",
            "2",
            "--sigmas",
            "--truth",
            "delta1=40,bias_phi=-3",
            "--out",
            log.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.starts_with("# made by: dockcal simulate"));
    assert!(text.contains("yaw_sigma_arcsec"));
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("s.truth.json")).unwrap())
            .unwrap();
    assert_eq!(truth["parameters"]["delta1"]["value_arcsec"], 40.0);
    assert_eq!(truth["n_rows"], 48);
    let out = tmp.path().join("o");
    let cases: [(&[&str], &str); 4] = [
        (
            &["--truth", "delta3=1"],
            "error: --truth `delta3=1`: unknown parameter `delta3` (expected delta1, delta2, bias_psi, bias_theta, bias_phi, mount_x, mount_y, target_y, target_z, scale_psi, scale_theta, scale_phi)",
        ),
        (
            &["--noise-arcsec", "1,2"],
            "error: --noise-arcsec takes one value or three (yaw,roll,pitch)",
        ),
        (
            &["--outlier-fraction", "2"],
            "error: --outlier-fraction = 2 must be within [0, 1]",
        ),
        (&["--repeats", "0"], "error: repeats must be at least 1"),
    ];
    for (bad, message) in cases {
        let mut args = vec!["simulate", "--out"];
        let p = out.join("x.csv");
        args.push(p.to_str().unwrap());
        args.extend_from_slice(bad);
        let o = dockcal(&root(), &args);
        assert_fails(&o, 2, &[message], &out);
    }
}
