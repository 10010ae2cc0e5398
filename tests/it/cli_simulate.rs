//! `dockcal simulate` end to end: the shipped sample is what its recipe makes, and the truth
//! JSON reads back as the library's `TruthRecord`.

use crate::common;
use common::{dockcal, root, stderr};
use dockcal::simulate::TruthRecord;

/// The command in the shipped log's first comment line, as arguments.
fn recipe() -> Vec<String> {
    let log = std::fs::read_to_string(root().join("data/sample-rig-log.csv")).unwrap();
    let first = log.lines().next().unwrap();
    let cmd = first
        .strip_prefix("# made by: dockcal ")
        .expect("the log's first line names the command that made it");
    cmd.split_whitespace().map(str::to_string).collect()
}

/// Rerunning the recipe reproduces the shipped log byte for byte and the shipped truth
/// record field for field (the recorded command differs only by the problem file given here).
#[test]
fn the_shipped_sample_matches_its_recipe() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("data")).unwrap();
    let problem = root().join("problems/paper-rig.toml");
    let mut args = recipe();
    args.push("--problem".into());
    args.push(problem.display().to_string());
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = dockcal(dir.path(), &refs);
    assert!(o.status.success(), "{}", stderr(&o));
    let made = std::fs::read_to_string(dir.path().join("data/sample-rig-log.csv")).unwrap();
    let shipped = std::fs::read_to_string(root().join("data/sample-rig-log.csv")).unwrap();
    // The first line is the command, which here carries the extra --problem.
    assert_eq!(
        made.lines().skip(1).collect::<Vec<_>>(),
        shipped.lines().skip(1).collect::<Vec<_>>()
    );
    let read = |p: &std::path::Path| -> TruthRecord {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let mut made_truth = read(&dir.path().join("data/sample-rig-truth.json"));
    let shipped_truth = read(&root().join("data/sample-rig-truth.json"));
    assert!(made_truth
        .command
        .ends_with(&format!("--problem {}", problem.display())));
    made_truth.command = shipped_truth.command.clone();
    assert_eq!(made_truth, shipped_truth);
    assert_eq!(shipped_truth.n_rows, 600);
    assert_eq!(shipped_truth.outlier_rows.len(), 4);
}

/// Every count, the noise and every truth value are bounded before anything is made:
/// exit 2, the value and its range named, nothing written.
#[test]
fn counts_noise_and_truths_are_bounded_before_anything_is_made() {
    let max = "18446744073709551615";
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--repeats", max], "--repeats = 18446744073709551615 must be within [1, 1e6]"),
        (vec!["--poses", "random", "--random-poses", max], "--random-poses = 18446744073709551615 must be within [1, 2e7]"),
        (vec!["--grid-points", max], "--grid-points = 18446744073709551615 must be within [2, 10000]"),
        (vec!["--phi-levels", max], "--phi-levels = 18446744073709551615 must be within [1, 10000]"),
        (vec!["--poses", "random", "--random-poses", "100000000"], "--random-poses = 100000000 must be within [1, 2e7]"),
        (vec!["--grid-points", "5000"], "rows (poses x phi levels x repeats) = 25000000 must be within [1, 2e7]"),
        (vec!["--grid-points", "1000", "--repeats", "1000000"], "= 1000000000000 must be within [1, 2e7]"),
        (vec!["--noise-arcsec", "1e308"], "--noise-arcsec = [1e308, 1e308, 1e308] must be a list of 3 values, each within [0, 3600]"),
        (vec!["--noise-arcsec", "1e-300"], "--noise-arcsec = 1e-300 must be within [1e-6, 3600]"),
        (vec!["--noise-arcsec", "0", "--sigmas"], "--noise-arcsec = 0 must be within [1e-6, 3600]"),
        (vec!["--noise-arcsec", "1,1,1,1"], "takes one value or three"),
        (vec!["--outlier-arcsec", "1e9"], "--outlier-arcsec = 1e9 must be within [0, 36000]"),
        (vec!["--truth", "delta1=1e308"], "--truth delta1 = 1e308 must be within [-3600, 3600]"),
        (vec!["--truth", "mount_x=1e9"], "--truth mount_x = 1e9 must be within [-3600, 3600]"),
        (vec!["--truth", "scale_theta=1e12"], "--truth scale_theta = 1e12 must be within [-10000, 10000]"),
    ];
    for (extra, needle) in cases {
        let dir = tempfile::tempdir().unwrap();
        let mut args = vec!["simulate", "--out", "out/s.csv"];
        args.extend(extra);
        let o = dockcal(dir.path(), &args);
        common::assert_fails(&o, 2, &[needle], dir.path());
    }
}

/// At the bounds' edges the log is one `calibrate` reads: the truths and the noise
/// `simulate` accepts never make a log the fit refuses. (δ₁, δ₂ sit 0.01″ inside the
/// ±3600″ edge, the scale 0.01 ppm inside ±10,000 ppm: a fit scatters by the noise
/// around them, and a fitted rig beyond those edges is refused by the plausibility
/// rule `compensate` shares.)
#[test]
fn a_log_at_the_edges_of_the_bounds_calibrates() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let args = [
        "simulate",
        "--grid-points",
        "5",
        "--phi-levels",
        "2",
        "--noise-arcsec",
        "1e-6",
        "--sigmas",
        "--truth",
        "delta1=3599.99,delta2=-3599.99,mount_x=3600,scale_psi=9999.99",
        "--out",
        "s.csv",
    ];
    let o = dockcal(d, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dockcal(
        d,
        &[
            "calibrate",
            "s.csv",
            "--terms",
            "paper,mount,scale",
            "--out",
            "c.json",
        ],
    );
    // Read and fitted with the terms the log carries.
    assert!(
        matches!(o.status.code(), Some(0) | Some(3)),
        "{}",
        stderr(&o)
    );
}
