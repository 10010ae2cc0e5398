//! The 3-D compensation table (issues 9 and 11): where the instrument's mounting is a
//! rig error (`reference = "instrument"`), `compensate` writes offsets over a full
//! (ψ, θ, φ) grid, trilinear, instead of the (ψ, θ) table and its φ table.
//!
//! Checked independently of the library's own evaluation: the trilinear rule is
//! written here from the sidecar's words, the true rig is the term library's measured
//! chain with the truth's terms (the instrument's mounting M in, no target mounting),
//! and the closed loop goes through the real binary (`simulate --table`).

use crate::common;
use common::{bracket, dockcal, instrument_problem, run_ok, stderr, write_problem};
use dockcal::compensate::CompensationTable;
use dockcal::io::sidecar::{TableKind, TableSidecar};
use dockcal::model::JointAngles;
use dockcal::terms::{measured_attitude, Term, TermValues};
use proptest::prelude::*;
use std::path::{Path, PathBuf};

const TRUTH: &str =
    "delta1=24,delta2=-17.5,bias_psi=22,bias_theta=-15,bias_phi=12,mount_x=20,mount_y=-15";

/// Numeric rows of a CSV after its `#` comments and header.
fn rows(path: &Path) -> (Vec<String>, Vec<(usize, Vec<f64>)>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.starts_with('#') && !l.is_empty());
    let header = lines
        .next()
        .unwrap()
        .1
        .split(',')
        .map(String::from)
        .collect();
    let data = lines
        .map(|(k, l)| {
            (
                k + 1,
                l.split(',').map(|x| x.trim().parse().unwrap()).collect(),
            )
        })
        .collect();
    (header, data)
}

/// The 3-D table's command rule, written here from the sidecar's words: offsets
/// trilinear in (ψ, θ, φ) between the nodes, clamped to the grid; command = desired + offset.
struct Trilinear {
    axes: [Vec<f64>; 3],
    /// offsets[i][j][l] = [dψ, dθ, dφ] (deg).
    offsets: Vec<Vec<Vec<[f64; 3]>>>,
}

impl Trilinear {
    fn read(table: &Path) -> Trilinear {
        let (h, data) = rows(table);
        assert_eq!(
            &h[..6],
            [
                "psi_deg",
                "theta_deg",
                "phi_deg",
                "dpsi_deg",
                "dtheta_deg",
                "dphi_deg"
            ]
        );
        let axis = |c: usize| {
            let mut v: Vec<f64> = data.iter().map(|r| r.1[c]).collect();
            v.sort_by(|a, b| a.total_cmp(b));
            v.dedup();
            v
        };
        let axes = [axis(0), axis(1), axis(2)];
        let mut offsets =
            vec![vec![vec![[f64::NAN; 3]; axes[2].len()]; axes[1].len()]; axes[0].len()];
        for (_, r) in &data {
            let at = |c: usize| axes[c].iter().position(|&v| v == r[c]).unwrap();
            offsets[at(0)][at(1)][at(2)] = [r[3], r[4], r[5]];
        }
        assert!(offsets
            .iter()
            .flatten()
            .flatten()
            .flatten()
            .all(|x| x.is_finite()));
        Trilinear { axes, offsets }
    }

    /// The command (deg) for a desired setpoint (deg).
    fn command(&self, d: [f64; 3]) -> [f64; 3] {
        let (i, a) = bracket(&self.axes[0], d[0]);
        let (j, b) = bracket(&self.axes[1], d[1]);
        let (l, c) = bracket(&self.axes[2], d[2]);
        let mut out = d;
        for (k, o) in out.iter_mut().enumerate() {
            for (di, wi) in [(0, 1.0 - a), (1, a)] {
                for (dj, wj) in [(0, 1.0 - b), (1, b)] {
                    for (dl, wl) in [(0, 1.0 - c), (1, c)] {
                        *o += wi * wj * wl * self.offsets[i + di][j + dj][l + dl][k];
                    }
                }
            }
        }
        out
    }
}

/// The truth as term values (code units).
fn truth_values() -> TermValues {
    let mut v = TermValues::default();
    for kv in TRUTH.split(',') {
        let (k, x) = kv.split_once('=').unwrap();
        let t: Term = k.parse().unwrap();
        v.set(t, t.from_unit(x.parse().unwrap()));
    }
    v
}

/// Worst |Δγ|, |Δα|, |Δβ| (arcsec) of the true rig (M in, no T) over the envelope
/// (0–10° on each joint, points between the nodes), through `rule` or at the setpoint.
fn worst_on_true_rig(truth: &TermValues, rule: Option<&Trilinear>) -> [f64; 3] {
    let command = rule.map(|r| move |d| r.command(d));
    common::worst_on_true_rig(truth, (23, 9), command.as_ref().map(|c| c as _))
}

fn max3(v: [f64; 3]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(*x))
}

/// Simulates the truth on 11 × 11 × 5-φ poses with `noise` (arcsec), `table` applied if given.
fn simulate(dir: &Path, problem: &Path, out: &Path, noise: &str, table: Option<&Path>) {
    let mut args = vec![
        "simulate",
        "--problem",
        problem.to_str().unwrap(),
        "--phi-levels",
        "5",
        "--truth",
        TRUTH,
        "--noise-arcsec",
        noise,
        "--seed",
        "7",
        "--out",
        out.to_str().unwrap(),
    ];
    if let Some(t) = table {
        args.extend(["--table", t.to_str().unwrap()]);
    }
    run_ok(dir, &args);
}

/// The instrument-referenced problem, a calibration with the mount terms of a log
/// `log` simulated with `noise` (arcsec), and its table at `spacing` (deg) with
/// `extra` arguments to `compensate`; returns (problem, calibration, table,
/// compensate's stdout).
fn calibrated_table(
    dir: &Path,
    log: &str,
    noise: &str,
    spacing: &str,
    extra: &[&str],
) -> (PathBuf, PathBuf, PathBuf, String) {
    let problem = instrument_problem(dir, "inst.toml");
    let log = dir.join(log);
    simulate(dir, &problem, &log, noise, None);
    let cal = dir.join("cal.json");
    run_ok(
        dir,
        &[
            "calibrate",
            log.to_str().unwrap(),
            "--terms",
            "paper,mount",
            "--problem",
            problem.to_str().unwrap(),
            "--out",
            cal.to_str().unwrap(),
        ],
    );
    let table = dir.join("t.csv");
    let mut args = vec![
        "compensate",
        cal.to_str().unwrap(),
        "--problem",
        problem.to_str().unwrap(),
        "--grid-spacing-deg",
        spacing,
        "--out",
        table.to_str().unwrap(),
    ];
    args.extend(extra);
    let out = run_ok(dir, &args);
    (problem, cal, table, out)
}

/// [`calibrated_table`] at 2.5° nodes with the C header, from a 0.1″-noise log: a 3-D
/// table (coarse, for speed: the checks are of the form and the closed loop's tenfold cut).
fn make_3d(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let (problem, cal, table, out) =
        calibrated_table(dir, "cal-log.csv", "0.1", "2.5", &["--c-header"]);
    assert!(out.contains("3-D table"), "{out}");
    (problem, cal, table)
}

/// Worst |measured − ideal| (arcsec) per axis of a simulated log (commanded = desired).
fn log_worst(log: &Path) -> [f64; 3] {
    let (h, data) = rows(log);
    assert_eq!(h[..3], ["psi_cmd_deg", "theta_cmd_deg", "phi_cmd_deg"]);
    let ideal = TermValues::default();
    let mut w = [0.0f64; 3];
    for (_, r) in data {
        let want = measured_attitude(&ideal, &JointAngles::from_deg(r[0], r[1], r[2]));
        let got = [r[3], r[4], r[5]];
        let want = [want.yaw, want.roll, want.pitch].map(f64::to_degrees);
        for k in 0..3 {
            w[k] = w[k].max((got[k] - want[k]).abs() * 3600.0);
        }
    }
    w
}

#[test]
fn the_mount_under_the_instrument_reference_is_compensated_by_a_3d_table_in_the_closed_loop() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (problem, _, table) = make_3d(dir);
    assert!(
        !table.with_extension("phi.csv").exists(),
        "a 3-D table has no phi table"
    );
    let side: TableSidecar =
        serde_json::from_str(&std::fs::read_to_string(table.with_extension("json")).unwrap())
            .unwrap();
    let again: TableSidecar = serde_json::from_str(&serde_json::to_string(&side).unwrap()).unwrap();
    assert_eq!(again, side);
    assert_eq!(side.kind, Some(TableKind::PsiThetaPhi));
    assert!(side
        .interpolation
        .starts_with("trilinear in (psi, theta, phi)"));
    assert!(side.phi_table.is_none());
    let terms = side.terms.clone().unwrap();
    assert_eq!(terms.compensated, vec![Term::MountX, Term::MountY]);
    assert!(terms.not_compensated.is_empty() && terms.measurement_chain.is_empty());
    let rule = Trilinear::read(&table);
    assert_eq!(side.grid.phi_deg.as_deref(), Some(&rule.axes[2][..]));
    // The C header carries the 3-D arrays and the rule.
    let h = std::fs::read_to_string(table.with_extension("h")).unwrap();
    assert!(
        h.contains("dockcal_offset_table_deg[DOCKCAL_N_PSI][DOCKCAL_N_THETA][DOCKCAL_N_PHI][3]")
    );
    assert!(h.contains("trilinear in (psi, theta, phi)"));
    assert!(h.contains(&format!("#define DOCKCAL_N_PHI {}", rule.axes[2].len())));

    // The true rig, evaluated here: cut at least 10× over the envelope.
    let truth = truth_values();
    let (before, after) = (
        worst_on_true_rig(&truth, None),
        worst_on_true_rig(&truth, Some(&rule)),
    );
    println!("true rig worst before {before:?}, after {after:?} (arcsec)");
    assert!(
        max3(after) * 10.0 <= max3(before),
        "before {before:?}, after {after:?}"
    );

    // The closed loop through the binary: simulate --table on the true rig, no noise.
    let (lb, la) = (dir.join("before.csv"), dir.join("after.csv"));
    simulate(dir, &problem, &lb, "0", None);
    simulate(dir, &problem, &la, "0", Some(&table));
    let (wb, wa) = (log_worst(&lb), log_worst(&la));
    println!("simulate --table: worst before {wb:?}, after {wa:?} (arcsec)");
    assert!(max3(wa) * 10.0 <= max3(wb), "before {wb:?}, after {wa:?}");
    // And the log's errors are the ones the rule written here predicts on the true rig.
    let (_, data) = rows(&la);
    for (_, r) in data.iter().step_by(37) {
        let c = rule.command([r[0], r[1], r[2]]);
        let a = measured_attitude(&truth, &JointAngles::from_deg(c[0], c[1], c[2]));
        let got = [r[3], r[4], r[5]];
        for (k, want) in [a.yaw, a.roll, a.pitch].into_iter().enumerate() {
            assert!(
                (got[k] - want.to_degrees()).abs() * 3600.0 < 1e-6,
                "row {r:?}: axis {k}"
            );
        }
    }
}

#[test]
fn the_rig_reference_still_writes_the_2d_pair_and_ignores_the_mount() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // make_3d's calibration (the same log); its 3-D table, unused here, at 5° nodes.
    let (_, cal, _, _) = calibrated_table(dir, "cal-log.csv", "0.1", "5", &[]);
    let rig = write_problem(dir, "rig.toml", |t| t);
    // The same calibration without its mount terms: under reference = "rig" the mount is a
    // measurement-chain term, so the tables must be the same.
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    for t in ["mount_x", "mount_y"] {
        v["parameters"][t]["value_arcsec"] = serde_json::json!(0.0);
    }
    let cal0 = dir.join("cal0.json");
    std::fs::write(&cal0, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let mut data = Vec::new();
    for (c, name) in [(&cal, "a"), (&cal0, "b")] {
        let out = dir.join(name).join("t.csv");
        let said = run_ok(
            dir,
            &[
                "compensate",
                c.to_str().unwrap(),
                "--problem",
                rig.to_str().unwrap(),
                "--grid-spacing-deg",
                "2.5",
                "--out",
                out.to_str().unwrap(),
            ],
        );
        assert!(!said.contains("3-D"), "{said}");
        let (h, rows_t) = rows(&out);
        assert_eq!(
            h[..5],
            ["psi_deg", "theta_deg", "dpsi_deg", "dtheta_deg", "dphi_deg"]
        );
        let (hp, rows_p) = rows(&out.with_extension("phi.csv"));
        assert_eq!(hp, ["phi_deg", "dphi_deg"]);
        let side = std::fs::read_to_string(out.with_extension("json")).unwrap();
        assert!(
            !side.contains("\"kind\""),
            "a (psi, theta) sidecar has no kind"
        );
        data.push((rows_t, rows_p));
    }
    assert_eq!(
        data[0], data[1],
        "the mount leaked into a reference = \"rig\" table"
    );
}

/// Writes a 3-D table and its sidecar by the library, for the refusal tests: 3 × 3 × 2 nodes.
fn small_3d(dir: &Path) -> (CompensationTable, PathBuf) {
    let tmp = dir;
    let (_, _, table) = make_small(tmp);
    (dockcal::io::table::read_csv(&table).unwrap(), table)
}

/// A small 3-D table through the binary: 5° nodes.
fn make_small(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let (problem, cal, table, _) = calibrated_table(dir, "log.csv", "0.5", "5", &[]);
    (problem, cal, table)
}

/// Replaces line `line` (1-based) of `path` by `f(line)`.
fn edit_line(path: &Path, line: usize, f: impl Fn(&str) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    let out: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(k, l)| if k + 1 == line { f(l) } else { l.to_string() })
        .collect();
    std::fs::write(path, out.join("\n") + "\n").unwrap();
}

fn check_fails(dir: &Path, table: &Path, needles: &[&str]) {
    let o = dockcal(dir, &["check-table", table.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
}

#[test]
fn check_table_validates_a_3d_table_and_names_file_line_node_and_limit() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (t, table) = small_3d(dir);
    assert!(t.is_3d());
    let said = run_ok(dir, &["check-table", table.to_str().unwrap()]);
    assert!(
        said.contains("3-D table: 3 phi nodes") && said.contains("sidecar agrees"),
        "{said}"
    );
    let keep = std::fs::read_to_string(&table).unwrap();
    let keep_side = std::fs::read_to_string(table.with_extension("json")).unwrap();
    let (_, data) = rows(&table);
    let name = table.display().to_string();

    // An offset beyond the limit at one node: the line, the node (ψ, θ, φ) and the limit.
    let (line, r) = data[7].clone();
    edit_line(&table, line, |l| {
        let mut f: Vec<String> = l.split(',').map(String::from).collect();
        f[3] = "0.9".into();
        f.join(",")
    });
    let node = format!("({:.4}, {:.4}, {:.4})", r[0], r[1], r[2]);
    check_fails(
        dir,
        &table,
        &[
            &format!("{name}:{line}:"),
            &node,
            "offset limit",
            "limits.offset_limit_deg",
        ],
    );
    std::fs::write(&table, &keep).unwrap();

    // A node missing: not a full grid.
    let (line, _) = data[4].clone();
    edit_line(&table, line, |_| String::new());
    check_fails(
        dir,
        &table,
        &["not a full grid", "x 3 phi values", &format!("{name}:")],
    );
    std::fs::write(&table, &keep).unwrap();

    // A node twice (and another missing): named by its line.
    let (l1, _) = data[1].clone();
    let dup = std::fs::read_to_string(&table)
        .unwrap()
        .lines()
        .nth(data[0].0 - 1)
        .unwrap()
        .to_string();
    edit_line(&table, l1, |_| dup.clone());
    check_fails(dir, &table, &["appears twice", &format!("{name}:{l1}:")]);
    std::fs::write(&table, &keep).unwrap();

    // The φ joint range narrowed in the sidecar: the first node whose φ command leaves it.
    let side_path = table.with_extension("json");
    let mut v: serde_json::Value = serde_json::from_str(&keep_side).unwrap();
    v["limits"]["joint_range_phi_deg"] = serde_json::json!([0.0, 9.0]);
    std::fs::write(&side_path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let at = data
        .iter()
        .find(|(_, r)| !(0.0..=9.0).contains(&(r[2] + r[5])))
        .unwrap();
    check_fails(
        dir,
        &table,
        &[
            &format!("{name}:{}:", at.0),
            &format!("({:.4}, {:.4}, {:.4})", at.1[0], at.1[1], at.1[2]),
            "phi joint range [0, 9]",
            "limits.joint_range_phi_deg",
        ],
    );

    // The sidecar's φ nodes disagree with the table's.
    let mut v: serde_json::Value = serde_json::from_str(&keep_side).unwrap();
    v["grid"]["phi_deg"] = serde_json::json!([0.0, 4.0, 10.0]);
    std::fs::write(&side_path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    check_fails(
        dir,
        &table,
        &["grid does not match", &side_path.display().to_string()],
    );
    std::fs::write(&side_path, &keep_side).unwrap();
    run_ok(dir, &["check-table", table.to_str().unwrap()]);

    // A stale phi table of an earlier (ψ, θ) run beside a 3-D table is not its own.
    std::fs::write(
        table.with_extension("phi.csv"),
        "# run_id: other\nphi_deg,dphi_deg\n0,0\n10,0\n",
    )
    .unwrap();
    run_ok(dir, &["check-table", table.to_str().unwrap()]);
    assert!(dockcal::io::table::read_csv(&table)
        .unwrap()
        .phi_table()
        .is_none());
    sidecar_rules_are_the_tables(dir, &table, &keep_side);
    run_files_and_moved_nodes_are_checked(dir, &table, &keep);
}

/// A 3-D sidecar whose rules are not the table's (kind missing, another interpolation,
/// the sign flipped) is refused by `check-table` and `verify`, naming the key's line.
fn sidecar_rules_are_the_tables(dir: &Path, table: &Path, keep_side: &str) {
    let side_path = table.with_extension("json");
    type Edit = fn(&mut serde_json::Value);
    let cases: [(Edit, &str, &str); 4] = [
        (
            |v| {
                v.as_object_mut().unwrap().remove("kind");
            },
            "kind",
            "missing, but the table is 3-D (psi, theta, phi) table: expected \"psi_theta_phi\"",
        ),
        (
            |v| v["kind"] = "psi_theta".into(),
            "kind",
            "\"psi_theta\", but the table is 3-D",
        ),
        (
            |v| v["interpolation"] = "nearest".into(),
            "interpolation",
            "\"nearest\": a 3-D (psi, theta, phi) table is read only as \"trilinear",
        ),
        (
            |v| v["sign_convention"] = "command = desired - offset, per joint".into(),
            "sign_convention",
            "dockcal's tables are applied only as \"command = desired + offset, per joint\"",
        ),
    ];
    let side_name = side_path.display().to_string();
    for (edit, key, needle) in cases {
        let mut v: serde_json::Value = serde_json::from_str(keep_side).unwrap();
        edit(&mut v);
        let text = serde_json::to_string_pretty(&v).unwrap();
        std::fs::write(&side_path, &text).unwrap();
        let line = text
            .lines()
            .position(|l| l.contains(&format!("\"{key}\"")))
            .map_or(2, |k| k + 1);
        let at = format!("{side_name}:{line}:");
        check_fails(
            dir,
            table,
            &[
                if key == "kind" && needle.starts_with("missing") {
                    side_name.as_str()
                } else {
                    at.as_str()
                },
                needle,
            ],
        );
        let o = dockcal(
            dir,
            &[
                "verify",
                "--table",
                table.to_str().unwrap(),
                "--calibration",
                "cal.json",
                "--problem",
                "inst.toml",
                "--out",
                "vout",
            ],
        );
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{}", stderr(&o));
        assert!(!dir.join("vout").exists());
    }
    std::fs::write(&side_path, keep_side).unwrap();
}

/// A `# run_files:` line naming a phi table beside a 3-D table is refused at its line, and
/// a node moved off the grid is named by its own line.
fn run_files_and_moved_nodes_are_checked(dir: &Path, table: &Path, keep: &str) {
    // The table names a phi table it cannot have.
    let (files_line, _) = keep
        .lines()
        .enumerate()
        .find(|(_, l)| l.starts_with("# run_files:"))
        .unwrap();
    edit_line(table, files_line + 1, |l| format!("{l},phi"));
    let name = table.display().to_string();
    check_fails(
        dir,
        table,
        &[
            &format!("{name}:{}:", files_line + 1),
            "names a phi table",
            "3-D table",
        ],
    );
    std::fs::write(table, keep).unwrap();
    // A node moved off the grid: not a full grid, at the moved node's own line.
    let (_, data) = rows(table);
    let (line, _) = data[5].clone();
    edit_line(table, line, |l| {
        let mut f: Vec<String> = l.split(',').map(String::from).collect();
        f[0] = format!("{}", f[0].parse::<f64>().unwrap() + 0.25);
        f.join(",")
    });
    check_fails(dir, table, &[&format!("{name}:{line}:"), "not a full grid"]);
    std::fs::write(table, keep).unwrap();
    run_ok(dir, &["check-table", table.to_str().unwrap()]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// A 3-D table written as CSV reads back to the same nodes and offsets, and its
    /// command is the trilinear rule written in this test.
    #[test]
    fn a_3d_table_round_trips_through_csv(
        nx in 2usize..5, ny in 2usize..4, nf in 2usize..5,
        seed in proptest::collection::vec(-1.0f64..1.0, 3 * 4 * 3 * 4),
        q in (0.0f64..1.0, 0.0f64..1.0, -0.1f64..1.1),
    ) {
        let lin = |n: usize, hi: f64| (0..n).map(|k| (hi * k as f64 / (n - 1) as f64).to_radians()).collect::<Vec<f64>>();
        let g = dockcal::grid::Grid2::new(lin(nx, 10.0), lin(ny, 7.5)).unwrap();
        let n = nx * ny * nf;
        let off: Vec<[f64; 3]> = (0..n).map(|k| [seed[3 * k], seed[3 * k + 1], seed[3 * k + 2]].map(|x| (x * 0.01).to_radians())).collect();
        let t = CompensationTable::new_3d(g, lin(nf, 10.0), off).unwrap();
        let csv = dockcal::io::table::to_csv(&t, &["# test"], &[]);
        let back = dockcal::io::table::table_from_bytes(Path::new("t.csv"), csv.as_bytes()).unwrap();
        prop_assert!(back.is_3d());
        prop_assert_eq!(back.phi_nodes().unwrap().len(), nf);
        prop_assert_eq!(back.offsets().len(), n);
        for (a, b) in back.offsets().iter().zip(t.offsets()) {
            for c in 0..3 {
                prop_assert!((a[c] - b[c]).abs() <= 1e-15 * b[c].abs().max(1e-6));
            }
        }
        prop_assert_eq!(dockcal::io::table::to_csv(&back, &["# test"], &[]), csv.clone());
        // The library's command against the rule written here, from the CSV text.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        std::fs::write(&p, &csv).unwrap();
        let rule = Trilinear::read(&p);
        let d = [q.0 * 10.0, q.1 * 7.5, q.2 * 10.0];
        let want = rule.command(d);
        let got = back.command(&JointAngles::from_deg(d[0], d[1], d[2]));
        for (g, w) in [got.psi, got.theta, got.phi].into_iter().zip(want) {
            prop_assert!((g.to_degrees() - w).abs() < 1e-12, "{} vs {}", g.to_degrees(), w);
        }
    }
}

#[test]
fn run_writes_the_3d_table_and_verify_and_report_read_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let problem = instrument_problem(dir, "inst.toml");
    let log = dir.join("log.csv");
    simulate(dir, &problem, &log, "0.5", None);
    let out = dir.join("out");
    let said = run_ok(
        dir,
        &[
            "run",
            log.to_str().unwrap(),
            "--problem",
            problem.to_str().unwrap(),
            "--terms",
            "paper,mount",
            "--grid-spacing-deg",
            "2.5",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(said.contains("3-D table"), "{said}");
    let table = out.join("compensation.csv");
    assert!(!out.join("compensation.phi.csv").exists());
    // run.json lists exactly the files the run wrote: no phi table for a 3-D run.
    let rec: dockcal::report::RunRecord =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert!(
        !rec.files.iter().any(|f| f.ends_with("phi.csv")),
        "{:?}",
        rec.files
    );
    for f in &rec.files {
        assert!(
            dir.join(f).is_file() || Path::new(f).is_file(),
            "{f} listed, not written"
        );
    }
    let rule = Trilinear::read(&table);
    assert_eq!(rule.axes[2], [0.0, 5.0, 10.0]);
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("3 φ (a 3-D table, trilinear"),
        "the report names the 3-D table"
    );
    // verify --log on a log measured with the table: verify.json reads back.
    let measured = dir.join("measured.csv");
    simulate(dir, &problem, &measured, "0.5", Some(&table));
    let vdir = dir.join("v");
    run_ok(
        dir,
        &[
            "verify",
            "--table",
            table.to_str().unwrap(),
            "--calibration",
            out.join("calibration.json").to_str().unwrap(),
            "--problem",
            problem.to_str().unwrap(),
            "--log",
            measured.to_str().unwrap(),
            "--out",
            vdir.to_str().unwrap(),
        ],
    );
    let text = std::fs::read_to_string(vdir.join("verify.json")).unwrap();
    let file =
        dockcal::io::results::VerifyFile::from_text(&vdir.join("verify.json"), &text).unwrap();
    assert_eq!(file.to_json(), text);
    let provenance = file.provenance.expect("verify.json carries its provenance");
    assert!(
        provenance.measured_log.is_some(),
        "the measured log is named"
    );
    let rep = file.report;
    let m = rep.measured.expect("the measured check");
    assert!(!m.table_seems_not_applied);
    // The prediction with the mount matches the measurement to the noise.
    assert!(
        m.rms_vs_predicted_after_arcsec.iter().all(|x| *x < 0.8),
        "{m:?}"
    );
}
