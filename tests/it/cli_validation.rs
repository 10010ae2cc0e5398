//! A hand-edited calibration's `terms` section through the real binary: a null on a
//! free term's diagonal or between free terms, a correlation that is not positive
//! semi-definite, an empty `term_order` or `correlation` beyond the paper's terms,
//! or a paper block that disagrees with `covariance_arcsec2` is refused by `verify`
//! and `compensate` with exit 2 naming the key, nothing written; the untouched
//! calibration passes (so each refusal is the edit's).

use crate::common;
use common::{assert_fails, dockcal, run_ok, stderr};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A `--terms paper,mount` calibration of a simulated mounted rig, and its table.
fn calibration(dir: &Path) -> (PathBuf, PathBuf) {
    let problem = common::root().join("problems/paper-rig.toml");
    let problem = problem.to_str().unwrap();
    let truth =
        "delta1=24,delta2=-17.5,bias_psi=22,bias_theta=-15,bias_phi=12,mount_x=20,mount_y=-15";
    run_ok(
        dir,
        &[
            "simulate",
            "--problem",
            problem,
            "--phi-levels",
            "3",
            "--truth",
            truth,
            "--seed",
            "3",
            "--out",
            "s.csv",
        ],
    );
    let o = dockcal(
        dir,
        &[
            "calibrate",
            "s.csv",
            "--out",
            "c.json",
            "--terms",
            "paper,mount",
            "--problem",
            problem,
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    run_ok(
        dir,
        &[
            "compensate",
            "c.json",
            "--problem",
            problem,
            "-q",
            "-o",
            "t/t.csv",
        ],
    );
    (dir.join("c.json"), dir.join("t/t.csv"))
}

/// Sets `terms.correlation[i][j]` and `[j][i]` to `v`.
fn set_pair(j: &mut Value, i: usize, k: usize, v: Value) {
    j["terms"]["correlation"][i][k] = v.clone();
    j["terms"]["correlation"][k][i] = v;
}

#[test]
fn edited_term_correlations_are_refused_with_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (cal, table) = calibration(dir);
    let original: Value = serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    let order: Vec<&str> = original["terms"]["term_order"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(order[5..], ["mount_x", "mount_y"]);
    let at = |name: &str| order.iter().position(|t| *t == name).unwrap();
    let (mx, my, bpsi) = (at("mount_x"), at("mount_y"), at("bias_psi"));
    // bias_psi and mount_y are nearly opposite: no term is 0.9-correlated with both.
    let rho = original["terms"]["correlation"][bpsi][my].as_f64().unwrap();
    assert!(rho < -0.9, "{rho}");
    type Edit = Box<dyn Fn(&mut Value)>;
    let cases: Vec<(&str, Edit, &[&str])> = vec![
        (
            "diag",
            Box::new(move |j| j["terms"]["correlation"][mx][mx] = Value::Null),
            &["`terms.correlation[5][5]`", "null: expected a number"],
        ),
        (
            "off",
            Box::new(move |j| set_pair(j, 0, my, Value::Null)),
            &["`terms.correlation[0][6]`", "null: expected a number"],
        ),
        (
            "psd",
            Box::new(move |j| {
                set_pair(j, mx, bpsi, 0.9.into());
                set_pair(j, mx, my, 0.9.into());
            }),
            &["`terms.correlation`", "not positive semi-definite"],
        ),
        (
            "order",
            Box::new(|j| j["terms"]["term_order"] = Value::Array(vec![])),
            &["`terms.term_order`", "missing or empty"],
        ),
        (
            "corr",
            Box::new(|j| j["terms"]["correlation"] = Value::Array(vec![])),
            &["`terms.correlation`", "missing or empty"],
        ),
        (
            "block",
            Box::new(|j| {
                for (a, b) in [(0, 1), (1, 0)] {
                    let v = j["covariance_arcsec2"][a][b].as_f64().unwrap();
                    j["covariance_arcsec2"][a][b] = (1.5 * v).into();
                }
            }),
            &[
                "`terms.correlation[0][1]`",
                "covariance_arcsec2[0][1]",
                "must agree",
            ],
        ),
    ];
    let problem = common::root().join("problems/paper-rig.toml");
    let problem = problem.to_str().unwrap();
    let table = table.to_str().unwrap();
    for (name, edit, needles) in &cases {
        let mut j = original.clone();
        edit(&mut j);
        let bad = dir.join(format!("{name}.json"));
        let text = serde_json::to_string_pretty(&j).unwrap();
        std::fs::write(&bad, &text).unwrap();
        let bad = bad.to_str().unwrap();
        let out = dir.join(format!("v-{name}"));
        let o = dockcal(
            dir,
            &[
                "verify",
                "--table",
                table,
                "--calibration",
                bad,
                "--problem",
                problem,
                "--out",
                out.to_str().unwrap(),
            ],
        );
        let mut want = needles.to_vec();
        let file = format!("{name}.json:");
        want.push(&file);
        assert_fails(&o, 2, &want, &out);
        let t = dir.join(format!("t-{name}"));
        let o = dockcal(
            dir,
            &[
                "compensate",
                bad,
                "--problem",
                problem,
                "-q",
                "-o",
                t.join("t.csv").to_str().unwrap(),
            ],
        );
        assert_fails(&o, 2, &want, &t);
        assert_eq!(
            std::fs::read_to_string(bad).unwrap(),
            text,
            "{name}: the input changed"
        );
    }
    // The untouched calibration, rewritten the same way, still verifies.
    let same = dir.join("same.json");
    std::fs::write(&same, serde_json::to_string_pretty(&original).unwrap()).unwrap();
    let out = dir.join("v-same");
    run_ok(
        dir,
        &[
            "verify",
            "--table",
            table,
            "--calibration",
            same.to_str().unwrap(),
            "--problem",
            problem,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(out.join("verify.json").is_file());
}
