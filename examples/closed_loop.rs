//! The loop closed, in library terms: simulate a rig of known truth, calibrate it,
//! compensate it, then measure again with the table applied (the commanded columns hold
//! the desired setpoints, the controller adds the table's offsets) and compare the measured
//! errors with the predicted ones, as `dockcal verify --log` does.
//!
//! `cargo run --release --example closed_loop`
//!
//! The command-line version (README, "The loop closed"):
//! `dockcal simulate` → `calibrate` → `compensate` → `simulate --table` → `verify --log`.
use dockcal::calibrate::{calibrate, CalibrationSettings};
use dockcal::compensate::{compensate, verify::check_measured, ErrorModel};
use dockcal::io::Problem;
use dockcal::model::{arcsec_to_rad, ModelKind};
use dockcal::simulate::{simulate, simulate_with, PoseSet, SimulationSpec};

fn main() {
    let problem = Problem::load(std::path::Path::new("paper-rig")).expect("the built-in problem");
    let env = &problem.rig.envelope;
    let spec = SimulationSpec {
        poses: PoseSet::Random { n: 300 },
        noise: [arcsec_to_rad(0.1); 3],
        seed: 11,
        ..Default::default()
    };
    // 1. A calibration log, and the fit.
    let log = simulate(&spec, env).expect("simulation");
    let cal = calibrate(&log.rows, &CalibrationSettings::default()).expect("calibration");
    // 2. The table.
    let comp = compensate(&cal.params, cal.model, &problem.rig, &problem.compensation)
        .expect("compensation");
    // 3. Measure with the table applied: the controller adds the offset at each desired setpoint.
    let measure = SimulationSpec { seed: 12, ..spec };
    let without = simulate(&measure, env).expect("simulation");
    let with = simulate_with(&measure, env, |poses| {
        Ok::<_, std::convert::Infallible>(
            poses
                .iter()
                .map(|p| comp.table.offset_at(p.psi, p.theta))
                .collect(),
        )
    })
    .expect("simulation");
    // 4. Verify against the measurement.
    let rig = ErrorModel::new(cal.params, ModelKind::Exact);
    let before = check_measured(&comp.table, &rig, &without.rows);
    let after = check_measured(&comp.table, &rig, &with.rows);
    for (k, axis) in ["yaw", "roll", "pitch"].iter().enumerate() {
        println!(
            "{axis:<5}: measured worst without the table {:>8.4}\", with it {:>7.4}\" ({:.0}x cut; predicted with it {:.5}\")",
            before.measured_after.worst_arcsec[k],
            after.measured_after.worst_arcsec[k],
            before.measured_after.worst_arcsec[k] / after.measured_after.worst_arcsec[k],
            after.predicted_after.worst_arcsec[k]
        );
    }
    assert!(!after.table_seems_not_applied && before.table_seems_not_applied);
}
