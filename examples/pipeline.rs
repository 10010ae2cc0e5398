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
    let vs = problem.compensation.verify_settings();
    let (env, range) = (&problem.rig.envelope, &problem.rig.joint_range);
    // What to expect on the real rig: the 95 % bound over the calibration's uncertainty.
    let expected = verify(
        &comp.table,
        &cal.params,
        Some(cal.covariance_rad2()),
        env,
        range,
        &vs,
    )
    .expect("verification");
    let b = expected.confidence95_worst_arcsec.expect("a covariance");
    println!(
        "expected on the real rig (95 % bound over the calibration's uncertainty): yaw {:.3}\", roll {:.3}\", pitch {:.3}\"",
        b[0], b[1], b[2]
    );
    // What the true rig does with the table (known here, never on a real rig).
    let v = verify(
        &comp.table,
        &spec.truth,
        None,
        env,
        range,
        &VerifySettings::default(),
    )
    .expect("verification");
    let a = v.after.worst_arcsec;
    println!(
        "on the true rig: yaw {:.3}\", roll {:.3}\", pitch {:.3}\" (worst {:.3}\" before the table)",
        a[0],
        a[1],
        a[2],
        v.before.max_worst()
    );
}
