//! Logs of many rows: the compact row storage and the fixed-chunk sums behind
//! the memory bound of `dockcal calibrate` (README, Speed).

use crate::common;

use common::{dockcal, root, stderr};
use dockcal::calibrate::{calibrate, CalibrationSettings, Loss};
use dockcal::model::{arcsec_to_rad, Attitude, JointAngles, ModelKind, RigParams};
use dockcal::rig::{JointBox, LogRows, Measurement};
use dockcal::simulate::{simulate, PoseSet, SimulationSpec};

fn envelope() -> JointBox {
    dockcal::io::Problem::load(&root().join("problems/paper-rig.toml"))
        .unwrap()
        .rig
        .envelope
}

/// A log of `n` random poses with 2 % outliers of 60".
fn log(n: usize, seed: u64, with_sigmas: bool) -> Vec<Measurement> {
    let spec = SimulationSpec {
        poses: PoseSet::Random { n },
        outlier_fraction: 0.02,
        outlier_sigma: arcsec_to_rad(60.0),
        seed,
        with_sigmas,
        ..Default::default()
    };
    simulate(&spec, &envelope()).unwrap().rows
}

/// The sums over the rows are formed in fixed chunks and added in chunk order,
/// so a fit gives the same bits on one thread as on three (a reduction that
/// followed rayon's work stealing would not).
#[test]
fn a_fit_is_the_same_on_any_number_of_threads() {
    let rows = LogRows::from(&log(30_000, 3, false)[..]);
    for loss in [Loss::Squared, Loss::Huber] {
        let s = CalibrationSettings {
            loss,
            keep_residuals: true,
            ..Default::default()
        };
        let fit = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| calibrate(&rows, &s).unwrap())
        };
        let one = fit(1);
        for threads in [2, 3] {
            let other = fit(threads);
            assert_eq!(one.to_json(), other.to_json(), "{loss}, {threads} threads");
            assert_eq!(one.residuals, other.residuals);
        }
    }
}

/// Compact rows with lines that do not run on one by one (some past
/// `u32::MAX`) and with sigmas: each outlier is reported at its own line.
#[test]
fn compact_rows_with_gaps_and_sigmas_report_outliers_at_their_lines() {
    let mut rows = log(5_000, 11, true);
    // Lines with gaps (comments between rows), some past u32::MAX.
    for (k, m) in rows.iter_mut().enumerate() {
        m.line = if k < 2_500 {
            3 * k + 7
        } else {
            u32::MAX as usize + 2 * k
        };
    }
    // One 30-sigma outlier in roll at a known row.
    let bad = 4_321;
    rows[bad].att.roll += 30.0 * rows[bad].sigma.unwrap()[1];
    let s = CalibrationSettings::default();
    let compact = calibrate(&LogRows::from(&rows[..]), &s).unwrap();
    assert!(compact.chi2.is_some(), "the sigmas weight the fit");
    assert!(compact
        .outliers
        .iter()
        .any(|o| o.line == rows[bad].line && o.axis == dockcal::model::Axis::Roll));
    for o in &compact.outliers {
        assert!(rows.iter().any(|m| m.line == o.line), "line {}", o.line);
    }
}

/// The binary reads the log compactly: an outlier in a log with comments
/// between its rows is reported at its file line, and the fit is the
/// library's on the same rows.
#[test]
fn calibrate_reports_lines_of_a_log_with_comments_between_rows() {
    let dir = tempfile::tempdir().unwrap();
    let truth = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
    let mut text =
        String::from("psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n");
    let mut line = 1;
    let mut outlier_line = 0;
    let mut rows = Vec::new();
    for k in 0..600 {
        if k % 7 == 3 {
            text.push_str("# a comment between rows\n");
            line += 1;
        }
        let cmd = JointAngles::from_deg(
            (k % 20) as f64 * 0.5,
            (k / 20) as f64 * 0.3,
            (k % 3) as f64 * 4.0,
        );
        let a = ModelKind::Exact.attitude(&truth, &cmd);
        // Deterministic sub-arc-second noise, and one 40" outlier in yaw.
        let e = arcsec_to_rad(((k * 7919) % 13) as f64 / 13.0 - 0.5);
        let yaw = a.yaw + e + if k == 417 { arcsec_to_rad(40.0) } else { 0.0 };
        let att = Attitude::new(yaw, a.roll - e, a.pitch + 0.5 * e);
        line += 1;
        if k == 417 {
            outlier_line = line;
        }
        let c = cmd.to_deg();
        let d = att.to_deg();
        text.push_str(&format!(
            "{},{},{},{:.12},{:.12},{:.12}\n",
            c[0], c[1], c[2], d[0], d[1], d[2]
        ));
        rows.push(Measurement {
            line,
            cmd: JointAngles::from_deg(c[0], c[1], c[2]),
            att: Attitude::new(
                format!("{:.12}", d[0]).parse::<f64>().unwrap().to_radians(),
                format!("{:.12}", d[1]).parse::<f64>().unwrap().to_radians(),
                format!("{:.12}", d[2]).parse::<f64>().unwrap().to_radians(),
            ),
            sigma: None,
        });
    }
    std::fs::write(dir.path().join("l.csv"), &text).unwrap();
    let o = dockcal(dir.path(), &["calibrate", "l.csv", "--out", "c.json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("c.json")).unwrap()).unwrap();
    let lines: Vec<u64> = rep["outliers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["line"].as_u64().unwrap())
        .collect();
    assert_eq!(lines, vec![outlier_line as u64]);
    let lib = calibrate(&rows, &CalibrationSettings::default()).unwrap();
    for (name, p) in rep["parameters"].as_object().unwrap() {
        let q: dockcal::model::Param = name.parse().unwrap();
        let want = lib.parameters[q].value_arcsec;
        let got = p["value_arcsec"].as_f64().unwrap();
        assert!(
            (got - want).abs() <= 1e-9 * want.abs().max(1.0),
            "{name}: {got} vs {want}"
        );
    }
}
