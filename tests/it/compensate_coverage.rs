//! The verification's 95 % bound ("expected on the real rig") covers the true rig: a
//! small Monte Carlo through the real binary. Each seed simulates the rig with
//! the instrument's mounting (`reference = "instrument"`), calibrates `--terms
//! paper,mount`, compensates (a 3-D table) and reads the sidecar's
//! `confidence95_worst_arcsec`; the true rig's worst error with that table, at the
//! verification's own points, is evaluated here (the term library's measured chain with
//! M, no T, and the trilinear rule rewritten from the sidecar's words). The bound draws
//! the mount terms jointly with the paper's five from the calibration's full covariance:
//! drawing the paper's five alone (the mount held) overstates it several times over,
//! since bias_psi and mount_y are correlated at −0.99 on this design.
//!
//! The bound's own numerics (the linearisation against the exact model, the branch and
//! bound against every point, the quantile against the half-normal's, the draws' seed and
//! Monte Carlo error) are tested beside it in `src/compensate/confidence.rs`.
//!
//! Slow (about 20 s): `cargo test --release --test it -- --ignored compensate_coverage::`;
//! `DOCKCAL_COVERAGE_SEEDS=1000` for 1,000 rigs.

use crate::common;
use common::{instrument_problem, run_ok};
use dockcal::terms::{Term, TermValues};
use std::path::Path;

const TRUTH: &str =
    "delta1=24,delta2=-17.5,bias_psi=22,bias_theta=-15,bias_phi=12,mount_x=20,mount_y=-15";

fn truth_values() -> TermValues {
    let mut v = TermValues::default();
    for kv in TRUTH.split(',') {
        let (k, x) = kv.split_once('=').unwrap();
        let t: Term = k.parse().unwrap();
        v.set(t, t.from_unit(x.parse().unwrap()));
    }
    v
}

/// The 3-D table's rule from its CSV: axes and offsets (deg), trilinear, clamped.
fn command(table: &Path) -> impl Fn([f64; 3]) -> [f64; 3] {
    let text = std::fs::read_to_string(table).unwrap();
    let mut lines = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty());
    assert!(lines
        .next()
        .unwrap()
        .starts_with("psi_deg,theta_deg,phi_deg,dpsi_deg,"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let axis = |c: usize| {
        let mut v: Vec<f64> = rows.iter().map(|r| r[c]).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        v.dedup();
        v
    };
    let axes = [axis(0), axis(1), axis(2)];
    let at = |c: usize, x: f64| axes[c].iter().position(|&v| v == x).unwrap();
    let (n1, n2) = (axes[1].len(), axes[2].len());
    let mut off = vec![[0.0; 3]; axes[0].len() * n1 * n2];
    for r in &rows {
        off[(at(0, r[0]) * n1 + at(1, r[1])) * n2 + at(2, r[2])] = [r[3], r[4], r[5]];
    }
    move |d: [f64; 3]| {
        let cell = |a: &[f64], x: f64| {
            let x = x.clamp(a[0], a[a.len() - 1]);
            let i = (0..a.len() - 1).rev().find(|&i| x >= a[i]).unwrap_or(0);
            (i, (x - a[i]) / (a[i + 1] - a[i]))
        };
        let c = [
            cell(&axes[0], d[0]),
            cell(&axes[1], d[1]),
            cell(&axes[2], d[2]),
        ];
        let mut out = d;
        for bits in 0..8usize {
            let pick = |k: usize| (bits >> k) & 1;
            let w: f64 = (0..3)
                .map(|k| if pick(k) == 1 { c[k].1 } else { 1.0 - c[k].1 })
                .product();
            let idx = ((c[0].0 + pick(0)) * n1 + c[1].0 + pick(1)) * n2 + c[2].0 + pick(2);
            for k in 0..3 {
                out[k] += w * off[idx][k];
            }
        }
        out
    }
}

/// The true rig's worst |error| (arcsec) per axis against the ideal one over a
/// 2.5° × 2.5° × 5° table (17 × 17 × 9 over 0–10°), with or without the table.
fn true_worst(truth: &TermValues, rule: Option<&dyn Fn([f64; 3]) -> [f64; 3]>) -> [f64; 3] {
    common::worst_on_true_rig(truth, (17, 9), rule)
}

/// (the true rig's worst before and after, the 95 % bounds before and after) of one seed.
fn one_seed(dir: &Path, problem: &Path, seed: u64) -> [[f64; 3]; 4] {
    let seed = seed.to_string();
    let log = dir.join(format!("log{seed}.csv"));
    run_ok(
        dir,
        &[
            "simulate",
            "--problem",
            problem.to_str().unwrap(),
            "--phi-levels",
            "5",
            "--truth",
            TRUTH,
            "--seed",
            &seed,
            "--out",
            log.to_str().unwrap(),
        ],
    );
    let cal = dir.join(format!("cal{seed}.json"));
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
    let table = dir.join(format!("t{seed}.csv"));
    run_ok(
        dir,
        &[
            "compensate",
            cal.to_str().unwrap(),
            "--problem",
            problem.to_str().unwrap(),
            "--grid-spacing-deg",
            "2.5",
            "--out",
            table.to_str().unwrap(),
        ],
    );
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(table.with_extension("json")).unwrap())
            .unwrap();
    let bound = |k: &str| -> [f64; 3] {
        ["yaw", "roll", "pitch"].map(|a| side["verified"][k][a].as_f64().unwrap())
    };
    let truth = truth_values();
    let rule = command(&table);
    [
        true_worst(&truth, None),
        true_worst(&truth, Some(&rule)),
        bound("confidence95_before_arcsec"),
        bound("confidence95_worst_arcsec"),
    ]
}

#[test]
#[ignore = "a Monte Carlo of 40 calibrations (about 20 s); run with --ignored"]
fn the_95_percent_bound_covers_the_true_rig_with_the_mount_drawn() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let problem = instrument_problem(dir, "inst.toml");
    // DOCKCAL_COVERAGE_SEEDS=N runs N seeds instead of 40 (the bound then scales).
    let n: u64 = std::env::var("DOCKCAL_COVERAGE_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(40);
    let mut covered = [[0usize; 3]; 2];
    let mut ratio = [0.0f64; 3];
    for seed in 1..=n {
        let [tb, ta, bb, ba] = one_seed(dir, &problem, seed);
        for a in 0..3 {
            covered[0][a] += usize::from(tb[a] <= bb[a]);
            covered[1][a] += usize::from(ta[a] <= ba[a]);
            ratio[a] += ba[a] / ta[a].max(1e-6) / n as f64;
        }
    }
    println!(
        "covered of {n}: before {:?}, after {:?}; mean bound / true after {ratio:?}",
        covered[0], covered[1]
    );
    // 95 % nominal: at least the count below which a binomial(n, 0.95) falls with
    // probability under 1 % (34 of 40), by the normal approximation with continuity.
    let (nf, p) = (n as f64, 0.95);
    let least = (nf * p - 2.326 * (nf * p * (1.0 - p)).sqrt() - 0.5).floor() as usize;
    for a in 0..3 {
        assert!(
            covered[0][a] >= least,
            "before, axis {a}: {covered:?} (least {least})"
        );
        assert!(
            covered[1][a] >= least,
            "after, axis {a}: {covered:?} (least {least})"
        );
    }
}
