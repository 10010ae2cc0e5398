//! `dockcal calibrate --residuals/--plot/--noise-arcsec/--problem` and `run`'s
//! robust default, through the real binary.

use crate::common;

use common::{assert_fails, dockcal, root, stderr, stdout, write_problem};
use std::path::Path;

fn sample() -> String {
    root().join("data/sample-rig-log.csv").display().to_string()
}

/// The residual file read back: every log row once, and the residuals
/// recomputed here from the log, the calibration's parameters and the model.
#[test]
fn residual_file_has_every_row_and_recomputes_from_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = dockcal(
        d,
        &[
            "calibrate",
            &sample(),
            "--loss",
            "huber",
            "--out",
            "c.json",
            "--residuals",
            "r.csv",
            "--plot",
            "r.svg",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let rep = dockcal::calibrate::CalibrationReport::from_json(
        &std::fs::read_to_string(d.join("c.json")).unwrap(),
    )
    .unwrap();
    let log =
        dockcal::io::log::read_log(&root().join("data/sample-rig-log.csv"), Default::default())
            .unwrap();
    let text = std::fs::read_to_string(d.join("r.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        dockcal::io::residuals::RESIDUALS_HEADER
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), log.rows.len());
    let mut flagged = 0;
    for (r, m) in rows.iter().zip(&log.rows) {
        assert_eq!(r[0] as usize, m.line);
        let att = dockcal::model::ModelKind::Exact.attitude(&rep.params, &m.cmd);
        let res = m.att.minus(&att);
        for ax in 0..3 {
            let want = dockcal::model::rad_to_arcsec(res[ax]);
            assert!(
                (r[4 + ax] - want).abs() < 1e-9,
                "line {}: {} vs {want}",
                m.line,
                r[4 + ax]
            );
            assert!((0.0..=1.0).contains(&r[10 + ax]), "weight {}", r[10 + ax]);
            flagged += r[13 + ax] as usize;
        }
    }
    // The flags are the report's outliers.
    assert_eq!(flagged, rep.outliers.len());
    let svg = std::fs::read_to_string(d.join("r.svg")).unwrap();
    assert!(
        svg.starts_with("<svg")
            && svg.contains("pitch residual (arcsec)")
            && svg.contains("theta_cmd (deg)")
    );
}

#[test]
fn stated_noise_tests_each_axis_and_the_problem_file_gives_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The sample was simulated with 1, 1, 1.5″; stating 0.4″ on roll must fail on roll only.
    let o = dockcal(
        d,
        &[
            "calibrate",
            &sample(),
            "--loss",
            "huber",
            "--noise-arcsec",
            "1,0.4,1.5",
            "--out",
            "c.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains(
            "noise: instrument (yaw 1\", roll 0.4\", pitch 1.5\"); covariance: robust sandwich"
        ),
        "{out}"
    );
    // Under Huber the residuals flagged as outliers are left out of the χ², so the
    // ratio is that of the residuals kept (about 2, not 2.5).
    // Warnings go to stderr, the results to stdout.
    let err = stderr(&o);
    assert!(
        err.contains("warning: the roll residuals are 2.")
            && err.contains("times the instrument's stated noise")
            && !out.contains("warning:"),
        "{err}"
    );
    assert!(
        !out.contains("the yaw residuals are") && !out.contains("the pitch residuals are"),
        "{out}"
    );
    // From the problem file's [instrument].
    let p = write_problem(d, "p.toml", |t| {
        t.replace(
            "noise_arcsec = [1.0, 1.0, 1.5]",
            "noise_arcsec = [1.0, 1.0, 0.5]",
        )
    });
    let o = dockcal(
        d,
        &[
            "calibrate",
            &sample(),
            "--loss",
            "huber",
            "--problem",
            p.to_str().unwrap(),
            "--out",
            "c2.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning: the pitch residuals are"),
        "{}",
        stderr(&o)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("c2.json")).unwrap()).unwrap();
    assert_eq!(json["noise_source"], "instrument");
    assert_eq!(json["chi2_per_axis"].as_array().unwrap().len(), 3);
    // Without either, the fallback says so.
    let o = dockcal(d, &["calibrate", &sample(), "--out", "c3.json"]);
    assert!(stdout(&o).contains("noise: residual variance; covariance: inverse normal matrix scaled by the residual variance"));
}

#[test]
fn bad_noise_is_a_usage_error_naming_what_was_expected() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (v, needle) in [
        ("0", "0 is out of range (allowed [1e-6, 3600] arcsec"),
        (
            "1e-300",
            "1e-300 is out of range (allowed [1e-6, 3600] arcsec",
        ),
        ("1,2", "expected one value or three (yaw,roll,pitch)"),
        ("a", "`a` is not a number"),
        ("nan", "NaN is out of range"),
    ] {
        let o = dockcal(
            d,
            &[
                "calibrate",
                &sample(),
                "--noise-arcsec",
                v,
                "--out",
                "c.json",
            ],
        );
        assert_fails(&o, 2, &["--noise-arcsec", needle], d);
    }
    let pdir = tempfile::tempdir().unwrap();
    let p = write_problem(pdir.path(), "p.toml", |t| {
        t.replace(
            "noise_arcsec = [1.0, 1.0, 1.5]",
            "noise_arcsec = [1.0, -1.0, 1.5]",
        )
    });
    let o = dockcal(
        d,
        &[
            "calibrate",
            &sample(),
            "--problem",
            p.to_str().unwrap(),
            "--out",
            "c.json",
        ],
    );
    let line = std::fs::read_to_string(&p)
        .unwrap()
        .lines()
        .position(|l| l.starts_with("noise_arcsec"))
        .unwrap()
        + 1;
    assert_fails(
        &o,
        2,
        &[
            &format!("p.toml:{line}:1: "),
            "instrument.noise_arcsec = [1, -1, 1.5] must be a list of 3 values, each within [1e-6, 3600]",
        ],
        d,
    );
    assert!(!Path::new(&d.join("c.json")).exists());
}

#[test]
fn squared_outlier_warning_shows_the_huber_figures_and_run_defaults_to_huber() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = dockcal(d, &["calibrate", &sample(), "--out", "c.json"]);
    // A warning: on stderr.
    let out = stderr(&o);
    assert!(
        out.contains("outliers under the squared loss")
            && out.contains("the Huber fit gives (arcsec) delta1"),
        "{out}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("c.json")).unwrap()).unwrap();
    let huber = json["robust_comparison"]["delta2"]["value_arcsec"]
        .as_f64()
        .unwrap();
    assert!((huber + 18.0).abs() < 1.0, "{huber}");
    // `run` fits Huber unless told otherwise, says so, and draws the residuals.
    let o = dockcal(&root(), &["run", "--out", d.join("run").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(
        out.contains("loss: huber, the default of `run`") && out.contains("loss huber, weighting"),
        "{out}"
    );
    assert!(d.join("run/residuals.svg").exists());
    let cal: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("run/calibration.json")).unwrap())
            .unwrap();
    let d2 = cal["parameters"]["delta2"]["value_arcsec"]
        .as_f64()
        .unwrap();
    let s2 = cal["parameters"]["delta2"]["std_arcsec"].as_f64().unwrap();
    assert!((d2 + 18.0).abs() < 2.0 * s2, "{d2} ± {s2}");
}
