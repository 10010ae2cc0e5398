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
