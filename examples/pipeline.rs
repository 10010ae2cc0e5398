//! The library's pipeline in a few lines: simulate a rig of known truth, run the
//! pipeline on it (calibrate → compensate → verify), and check the table against
//! the truth.
//!
//! `cargo run --release --example pipeline`
use dockcal::compensate::{verify, VerifySettings};
use dockcal::io::provenance::Provenance;
use dockcal::io::Problem;
use dockcal::pipeline::{run, Inputs, Quiet, Settings};
use dockcal::rig::LogRows;
use dockcal::simulate::{simulate, SimulationSpec};

fn main() {
    let problem =
        Problem::load(std::path::Path::new("problems/paper-rig.toml")).expect("problem file");
    let spec = SimulationSpec::default();
    let log = simulate(&spec, &problem.rig.envelope).expect("simulation");
    let rows = LogRows::from(&log.rows[..]);
    let inputs = Inputs {
        problem: &problem,
        log: &rows,
        skipped_rows: 0,
        provenance: Provenance::new("example", "cargo run --example pipeline"),
    };
    let art = run(inputs, &Settings::default(), &mut Quiet).expect("pipeline");
    print!("{}", art.calibration);
    // What to expect on the real rig: the 95 % bound over the calibration's uncertainty.
    let b = art
        .verification()
        .confidence95_worst_arcsec
        .expect("a covariance");
    println!(
        "expected on the real rig (95 % bound over the calibration's uncertainty): yaw {:.3}\", roll {:.3}\", pitch {:.3}\"",
        b[0], b[1], b[2]
    );
    // What the true rig does with the table (known here, never on a real rig).
    let v = verify(
        &art.table.compensation.table,
        &spec.truth,
        None,
        &problem.rig.envelope,
        &problem.rig.joint_range,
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
