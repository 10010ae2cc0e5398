//! The library's pipeline in a few lines: simulate a rig of known truth, calibrate it,
//! compensate it, and verify the table against the truth.
//!
//! `cargo run --release --example pipeline`
use dockcal::calibrate::{calibrate, CalibrationSettings};
use dockcal::compensate::{compensate, verify, VerifySettings};
use dockcal::io::Problem;
use dockcal::simulate::{simulate, SimulationSpec};

fn main() {
    let problem =
        Problem::load(std::path::Path::new("problems/paper-rig.toml")).expect("problem file");
    let spec = SimulationSpec::default();
    let log = simulate(&spec, &problem.rig.envelope).expect("simulation");
    let cal = calibrate(&log.rows, &CalibrationSettings::default()).expect("calibration");
    print!("{cal}");
    let comp = compensate(&cal.params, cal.model, &problem.rig, &problem.compensation)
        .expect("compensation");
    let v = verify(
        &comp.table,
        &spec.truth,
        None,
        &problem.rig.envelope,
        &problem.rig.joint_range,
        &VerifySettings::default(),
    ).unwrap();
    println!(
        "worst error on the true rig: {:.3}\" before, {:.3}\" after the table made from the calibration",
        v.before.max_worst(),
        v.after.max_worst()
    );
}
