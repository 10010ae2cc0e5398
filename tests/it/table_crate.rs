//! The controller's table crate `dockcal-table` (no_std, no dependencies): its commands
//! equal the library's (`CompensationTable::command`) on the CSV sets dockcal writes, and
//! it builds with no default features.

use crate::common::{dockcal, root, stderr};
use dockcal::compensate::{CompensationTable, PhiTable};
use dockcal::grid::Grid2;
use dockcal::model::JointAngles;
use dockcal_table::TableSet;
use rand::{Rng, SeedableRng};
use std::path::Path;

/// Random points (deg), 10,000 of them: over the envelope and beyond its edges (where
/// both clamp), and some on the nodes exactly.
fn points(rng: &mut impl Rng, nodes_deg: &[f64]) -> Vec<[f64; 3]> {
    (0..10_000)
        .map(|k| {
            if k % 10 == 0 {
                [0, 1, 2].map(|_| nodes_deg[rng.random_range(0..nodes_deg.len())])
            } else {
                [0, 1, 2].map(|_| rng.random_range(-1.5..11.5))
            }
        })
        .collect()
}

/// The largest difference (deg) between the library's and the crate's commands over the
/// points, both read from the set at `table`.
fn largest_difference_deg(table: &Path, pts: &[[f64; 3]]) -> f64 {
    let lib = dockcal::io::table::read_csv(table).unwrap();
    let set = TableSet::read(table).unwrap();
    let t = set.table();
    assert_eq!(t.is_3d(), lib.is_3d());
    let mut worst = 0.0f64;
    for p in pts {
        let r = p.map(f64::to_radians);
        let a = lib.command(&JointAngles::new(r[0], r[1], r[2]));
        let b = t.command(r);
        for (x, y) in [a.psi, a.theta, a.phi].iter().zip(b) {
            worst = worst.max((x.to_degrees() - y.to_degrees()).abs());
        }
    }
    worst
}

/// Within 1e-15°, and in fact to the bit: the crate does the library's arithmetic in the
/// library's order, on the same parsed values.
fn assert_same(largest_deg: f64) {
    assert!(
        largest_deg <= 1e-15,
        "largest difference {largest_deg:e} deg"
    );
    assert_eq!(largest_deg, 0.0, "not bit for bit");
}

/// Strictly increasing random nodes over 0–10° (rad), uneven, `n` of them.
fn nodes(rng: &mut impl Rng, n: usize) -> Vec<f64> {
    let mut v: Vec<f64> = (0..n - 2).map(|_| rng.random_range(0.1..9.9)).collect();
    v.extend([0.0, 10.0]);
    v.sort_by(f64::total_cmp);
    v.dedup();
    v.iter().map(|d: &f64| d.to_radians()).collect()
}

fn offsets(rng: &mut impl Rng, n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|_| [0, 1, 2].map(|_| rng.random_range(-1e-2f64..1e-2).to_radians()))
        .collect()
}

#[test]
fn the_crate_commands_a_planar_table_with_its_phi_table_as_the_library_does() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(27);
    let (ps, ts, fs) = (nodes(&mut rng, 9), nodes(&mut rng, 7), nodes(&mut rng, 5));
    let grid = Grid2::new(ps.clone(), ts).unwrap();
    let phi_values: Vec<f64> = offsets(&mut rng, fs.len()).iter().map(|o| o[2]).collect();
    let table = CompensationTable::new(grid.clone(), offsets(&mut rng, grid.len()))
        .unwrap()
        .with_phi_table(PhiTable::new(fs, phi_values).unwrap());
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("t.csv");
    dockcal::io::table::write_csv(&table, &path, &["# random"], &[]).unwrap();
    let phi = dockcal::io::table::phi_to_csv(table.phi_table().unwrap(), &[]);
    std::fs::write(dockcal::io::table::phi_path(&path), phi).unwrap();
    // The library reads the φ table back: the set is what it commands with.
    assert!(dockcal::io::table::read_csv(&path)
        .unwrap()
        .phi_table()
        .is_some());
    let deg: Vec<f64> = ps.iter().map(|x| x.to_degrees()).collect();
    let pts = points(&mut rng, &deg);
    let d = largest_difference_deg(&path, &pts);
    assert_same(d);
}

#[test]
fn the_crate_commands_a_3d_table_as_the_library_does() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(28);
    let (ps, ts, fs) = (nodes(&mut rng, 6), nodes(&mut rng, 8), nodes(&mut rng, 4));
    let grid = Grid2::new(ps.clone(), ts).unwrap();
    let n = grid.len() * fs.len();
    let table = CompensationTable::new_3d(grid, fs, offsets(&mut rng, n)).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("t3.csv");
    dockcal::io::table::write_csv(&table, &path, &[], &[]).unwrap();
    // A stray φ table beside a 3-D table is not its own: neither reader takes it.
    std::fs::write(
        tmp.path().join("t3.phi.csv"),
        "phi_deg,dphi_deg\n0,1\n10,1\n",
    )
    .unwrap();
    let deg: Vec<f64> = ps.iter().map(|x| x.to_degrees()).collect();
    let pts = points(&mut rng, &deg);
    let d = largest_difference_deg(&path, &pts);
    assert_same(d);
}

#[test]
fn the_crate_commands_the_table_of_a_run_as_the_library_does() {
    let tmp = tempfile::tempdir().unwrap();
    let o = dockcal(tmp.path(), &["run"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let path = tmp.path().join("out/compensation.csv");
    assert!(!TableSet::read(&path).unwrap().table().is_3d());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(29);
    let pts = points(&mut rng, &[0.0, 5.0, 10.0]);
    let d = largest_difference_deg(&path, &pts);
    assert_same(d);
    // A file the crate cannot read is an error naming its file and line.
    let bad = tmp.path().join("bad.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&bad, text.replacen("\n0,0,", "\n0,0,x", 1)).unwrap();
    let e = TableSet::read(&bad).unwrap_err().to_string();
    assert!(
        e.contains("bad.csv:8:5: `x") && e.contains("expected a finite number"),
        "{e}"
    );
}

/// The crate is `#![no_std]`: it builds with no default features (for this host: no
/// other target can be installed here), in a target folder of its own.
#[test]
fn the_crate_builds_with_no_default_features() {
    let lib = std::fs::read_to_string(root().join("dockcal-table/src/lib.rs")).unwrap();
    assert!(
        lib.contains("\n#![no_std]\n"),
        "dockcal-table is not #![no_std]"
    );
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let o = std::process::Command::new(cargo)
        .args([
            "build",
            "--offline",
            "--quiet",
            "-p",
            "dockcal-table",
            "--no-default-features",
        ])
        .env(
            "CARGO_TARGET_DIR",
            root().join("target/dockcal-table-no-std"),
        )
        .current_dir(root())
        .output()
        .expect("cargo runs");
    assert!(o.status.success(), "{}", stderr(&o));
}
