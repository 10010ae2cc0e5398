//! Compensation of the extended terms through the real binary (issues 9 and 11):
//! a calibration with joint scale errors gives a table that, applied on the true
//! rig, cuts the worst-case attitude error over the envelope at least 10×.
//!
//! The true rig is evaluated independently of the compensation's own model: the
//! term library's measured chain (`terms::measured_attitude`) with the truth's
//! terms and M = T = I (the rig's own chain: under `reference = "rig"` the
//! mounting terms are measurement-chain terms, not rig errors), and the table's
//! command rule is rewritten here from the sidecar's stated rule (bilinear in
//! (ψ, θ), φ table linear in φ).

use crate::common;
use common::{bracket, dockcal, stderr, write_problem};
use dockcal::io::sidecar::TableSidecar;
use dockcal::terms::{Reference, Term, TermValues};
use std::path::Path;

const TRUTH: &str = "delta1=24,delta2=-17.5,bias_psi=22,bias_theta=-15,bias_phi=12";

/// An 11 × 11 × 3-φ log with 1″ noise of the truth plus `extra`.
fn simulate(dir: &Path, name: &str, extra: &str) -> String {
    let out = dir.join(format!("{name}.csv"));
    let truth = format!("{TRUTH},{extra}");
    let problem = common::root().join("problems/paper-rig.toml");
    let o = dockcal(
        dir,
        &[
            "simulate",
            "--problem",
            problem.to_str().unwrap(),
            "--phi-levels",
            "3",
            "--truth",
            &truth,
            "--seed",
            "5",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    out.display().to_string()
}

/// The truth as term values (code units), from `name=value` pairs in arcsec / ppm.
fn truth_values(extra: &str) -> TermValues {
    let mut v = TermValues::default();
    for kv in format!("{TRUTH},{extra}").split(',') {
        let (k, x) = kv.split_once('=').unwrap();
        let t: Term = k.parse().unwrap();
        v.set(t, t.from_unit(x.parse().unwrap()));
    }
    v
}

/// Numeric rows of a CSV after its `#` comments and header.
fn rows(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty());
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let data = lines
        .map(|l| l.split(',').map(|x| x.trim().parse().unwrap()).collect())
        .collect();
    (header, data)
}

/// The table's command rule, written here from the sidecar's words: node offsets
/// bilinear in (ψ, θ), clamped to the grid; φ shift linear between the φ table's
/// nodes, the end value beyond them.
struct Rule {
    psi: Vec<f64>,
    theta: Vec<f64>,
    /// offsets[i][j] = [dψ, dθ, dφ] (deg) at (psi[i], theta[j]).
    offsets: Vec<Vec<[f64; 3]>>,
    phi: Vec<(f64, f64)>,
}

impl Rule {
    fn read(table: &Path) -> Rule {
        let (h, data) = rows(table);
        assert_eq!(
            &h[..5],
            ["psi_deg", "theta_deg", "dpsi_deg", "dtheta_deg", "dphi_deg"]
        );
        let mut psi: Vec<f64> = data.iter().map(|r| r[0]).collect();
        let mut theta: Vec<f64> = data.iter().map(|r| r[1]).collect();
        for v in [&mut psi, &mut theta] {
            v.sort_by(|a, b| a.total_cmp(b));
            v.dedup();
        }
        let mut offsets = vec![vec![[f64::NAN; 3]; theta.len()]; psi.len()];
        for r in &data {
            let i = psi.iter().position(|&p| p == r[0]).unwrap();
            let j = theta.iter().position(|&t| t == r[1]).unwrap();
            offsets[i][j] = [r[2], r[3], r[4]];
        }
        assert!(offsets.iter().flatten().flatten().all(|x| x.is_finite()));
        let (h, data) = rows(&table.with_extension("phi.csv"));
        assert_eq!(h, ["phi_deg", "dphi_deg"]);
        let phi = data.iter().map(|r| (r[0], r[1])).collect();
        Rule {
            psi,
            theta,
            offsets,
            phi,
        }
    }

    /// The command (deg) for a desired setpoint (deg).
    fn command(&self, d: [f64; 3]) -> [f64; 3] {
        let (i, a) = bracket(&self.psi, d[0]);
        let (j, b) = bracket(&self.theta, d[1]);
        let o = |k: usize| {
            let q = |ii: usize, jj: usize| self.offsets[ii][jj][k];
            (1.0 - a) * (1.0 - b) * q(i, j)
                + a * (1.0 - b) * q(i + 1, j)
                + (1.0 - a) * b * q(i, j + 1)
                + a * b * q(i + 1, j + 1)
        };
        let f = &self.phi;
        let shift = if d[2] <= f[0].0 {
            f[0].1
        } else if d[2] >= f[f.len() - 1].0 {
            f[f.len() - 1].1
        } else {
            let k = f.windows(2).position(|w| d[2] <= w[1].0).unwrap();
            let t = (d[2] - f[k].0) / (f[k + 1].0 - f[k].0);
            f[k].1 + t * (f[k + 1].1 - f[k].1)
        };
        [d[0] + o(0), d[1] + o(1), d[2] + o(2) + shift]
    }
}

/// Worst |Δγ|, |Δα|, |Δβ| (arcsec) of the true rig `truth` over the envelope
/// (0–10° on each joint, points between the nodes), commanded through `rule`
/// or, with `None`, at the desired setpoint.
fn worst_on_true_rig(truth: &TermValues, rule: Option<&Rule>) -> [f64; 3] {
    let command = rule.map(|r| move |d| r.command(d));
    common::worst_on_true_rig(truth, (23, 7), command.as_ref().map(|c| c as _))
}

/// Simulates, calibrates with `terms`, compensates; returns the true rig's worst
/// errors before and after and the sidecar.
fn case(name: &str, extra: &str, terms: &str) -> ([f64; 3], [f64; 3], TableSidecar) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let problem = write_problem(dir, "p.toml", |t| t);
    let log = simulate(dir, name, extra);
    let cal = dir.join(format!("{name}.json"));
    let o = dockcal(
        dir,
        &[
            "calibrate",
            &log,
            "--out",
            cal.to_str().unwrap(),
            "--terms",
            terms,
            "--problem",
            problem.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let table = dir.join("t.csv");
    let o = dockcal(
        dir,
        &[
            "compensate",
            cal.to_str().unwrap(),
            "--problem",
            problem.to_str().unwrap(),
            "--grid-spacing-deg",
            "1.0",
            "--out",
            table.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dockcal(dir, &["check-table", table.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let side: TableSidecar =
        serde_json::from_str(&std::fs::read_to_string(table.with_extension("json")).unwrap())
            .unwrap();
    // The sidecar reads back and writes the same JSON.
    let again: TableSidecar = serde_json::from_str(&serde_json::to_string(&side).unwrap()).unwrap();
    assert_eq!(again, side);
    let mut truth = truth_values(extra);
    // The rig's own chain: no instrument or target mounting.
    for t in [Term::MountX, Term::MountY, Term::TargetY, Term::TargetZ] {
        truth.set(t, 0.0);
    }
    let rule = Rule::read(&table);
    println!(
        "{name}: the true rig's worst before / after (arcsec): {:?} / {:?}",
        worst_on_true_rig(&truth, None),
        worst_on_true_rig(&truth, Some(&rule))
    );
    (
        worst_on_true_rig(&truth, None),
        worst_on_true_rig(&truth, Some(&rule)),
        side,
    )
}

fn max3(v: [f64; 3]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(*x))
}

#[test]
fn a_scale_error_is_compensated_on_the_true_rig() {
    let (before, after, side) = case("k", "scale_theta=200", "paper,scale");
    // Without the scale term the table would leave 200 ppm × 10° = 7.2″ of roll.
    assert!(
        max3(after) * 10.0 <= max3(before),
        "before {before:?}, after {after:?}"
    );
    assert!(after[1] < 2.0, "roll after {after:?}");
    let terms = side.terms.expect("the sidecar records the terms");
    assert_eq!(terms.reference, Reference::Rig);
    assert!(terms.compensated.contains(&Term::ScaleTheta), "{terms:?}");
    assert!(terms.measurement_chain.is_empty() && terms.not_compensated.is_empty());
}

#[test]
fn mount_and_target_are_not_compensated_under_the_rig_reference() {
    let (before, after, side) = case(
        "mt",
        "scale_theta=200,mount_x=20,mount_y=-15,target_y=20,target_z=-15",
        "paper,mount,target,scale",
    );
    assert!(
        max3(after) * 10.0 <= max3(before),
        "before {before:?}, after {after:?}"
    );
    let terms = side.terms.expect("the sidecar records the terms");
    assert_eq!(terms.reference, Reference::Rig);
    assert!(terms.compensated.contains(&Term::ScaleTheta), "{terms:?}");
    assert_eq!(
        terms.measurement_chain,
        vec![Term::MountX, Term::MountY, Term::TargetY, Term::TargetZ]
    );
}

#[test]
fn an_old_sidecar_without_terms_still_reads() {
    // A sidecar from before the terms were recorded: the key is absent.
    let (_, _, side) = case("p", "scale_phi=0", "paper");
    assert!(side
        .terms
        .as_ref()
        .is_some_and(|t| t.compensated.is_empty()));
    let mut v = serde_json::to_value(&side).unwrap();
    v.as_object_mut().unwrap().remove("terms");
    let old: TableSidecar = serde_json::from_value(v).unwrap();
    assert!(old.terms.is_none());
}

#[test]
fn every_joint_scale_is_compensated_phi_included() {
    // A φ scale error makes the pitch error grow along φ: the φ table follows it.
    let (before, after, side) = case(
        "kall",
        "scale_psi=150,scale_theta=200,scale_phi=-300",
        "paper,scale",
    );
    assert!(
        max3(after) * 10.0 <= max3(before),
        "before {before:?}, after {after:?}"
    );
    let terms = side.terms.expect("the sidecar records the terms");
    assert_eq!(
        terms.compensated,
        vec![Term::ScalePsi, Term::ScaleTheta, Term::ScalePhi]
    );
    let phi = side.phi_table.expect("a phi table");
    assert!(phi.phi_deg.len() >= 2);
}
