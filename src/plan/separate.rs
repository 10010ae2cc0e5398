//! Which pairs of terms the joint range cannot separate, and why, in plain words.

use crate::rig::JointBox;
use crate::terms::Term;
use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// |ρ| above which a pair counts as not separated.
pub const INSEPARABLE_RHO: f64 = 0.95;

/// A pair of terms the joint range cannot separate: |ρ| > [`INSEPARABLE_RHO`]
/// in the plan, in the relaxed optimum and with every candidate measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inseparable {
    /// One term.
    pub a: String,
    /// The other.
    pub b: String,
    /// ρ in the plan.
    pub rho: f64,
    /// ρ in the relaxed optimum design.
    pub rho_relaxed: f64,
    /// ρ with every candidate measured once.
    pub rho_all_candidates: f64,
    /// Why, in plain words.
    pub reason: String,
}

/// ρ between terms `i` and `j` of a covariance.
///
/// ```
/// let c = nalgebra::DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 1.0]);
/// assert!((dockcal::plan::separate::rho(&c, 0, 1) - 0.5).abs() < 1e-12);
/// ```
pub fn rho(cov: &DMatrix<f64>, i: usize, j: usize) -> f64 {
    cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt()
}

/// The pairs correlated above [`INSEPARABLE_RHO`] in all three covariances
/// (the plan, the relaxed optimum, every candidate), with a reason each.
///
/// ```
/// use dockcal::plan::separate::inseparable;
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: 0.0, hi: 0.1 };
/// let range = JointBox { psi: iv, theta: iv, phi: iv };
/// let c = nalgebra::DMatrix::from_row_slice(2, 2, &[1.0, -0.99, -0.99, 1.0]);
/// let names = ["bias_theta".to_string(), "mount_x".to_string()];
/// let p = inseparable(&names, &c, &c, &c, &range);
/// assert_eq!(p.len(), 1);
/// assert!(p[0].reason.contains("x axis"));
/// // Separated in one of the three: not reported.
/// assert!(inseparable(&names, &c, &c, &nalgebra::DMatrix::identity(2, 2), &range).is_empty());
/// ```
pub fn inseparable(
    names: &[String],
    plan: &DMatrix<f64>,
    relaxed: &DMatrix<f64>,
    all: &DMatrix<f64>,
    range: &JointBox,
) -> Vec<Inseparable> {
    let mut out = Vec::new();
    let k = names.len();
    for i in 0..k {
        for j in i + 1..k {
            let r = [rho(plan, i, j), rho(relaxed, i, j), rho(all, i, j)];
            if r.iter().all(|x| x.abs() > INSEPARABLE_RHO) {
                out.push(Inseparable {
                    a: names[i].clone(),
                    b: names[j].clone(),
                    rho: r[0],
                    rho_relaxed: r[1],
                    rho_all_candidates: r[2],
                    reason: reason(&names[i], &names[j], range),
                });
            }
        }
    }
    out
}

/// The terms a nearly flat direction of information `m` mixes (components
/// above 0.3 of the unit eigenvector, correlation-scaled), when its smallest
/// scaled eigenvalue is below `1e-10` of the largest.
///
/// ```
/// let m = nalgebra::DMatrix::from_row_slice(3, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0]);
/// let names = ["a".to_string(), "b".to_string(), "c".to_string()];
/// assert_eq!(dockcal::plan::separate::flat_direction(&names, &m).unwrap(), ["b", "c"]);
/// assert!(dockcal::plan::separate::flat_direction(&names, &nalgebra::DMatrix::identity(3, 3)).is_none());
/// ```
pub fn flat_direction(names: &[String], m: &DMatrix<f64>) -> Option<Vec<String>> {
    let k = m.nrows();
    let d: Vec<f64> = (0..k).map(|i| m[(i, i)].max(1e-300).sqrt()).collect();
    let scaled = DMatrix::from_fn(k, k, |a, b| m[(a, b)] / (d[a] * d[b]));
    let e = SymmetricEigen::new(scaled);
    let (imin, lmin) =
        e.eigenvalues.iter().enumerate().fold(
            (0, f64::INFINITY),
            |b, (i, &l)| {
                if l < b.1 {
                    (i, l)
                } else {
                    b
                }
            },
        );
    let lmax = e.eigenvalues.iter().copied().fold(0.0, f64::max);
    if lmin > 1e-10 * lmax {
        return None;
    }
    let v = e.eigenvectors.column(imin);
    Some(
        (0..k)
            .filter(|&i| v[i].abs() > 0.3 || m[(i, i)] == 0.0)
            .map(|i| names[i].clone())
            .collect(),
    )
}

/// Where a term sits in the measured chain `M · Rz(Φ) · Rot(n, P) · Rx(Θ) · T`
/// (0 mount … 4 target) and the nominal axis it turns about.
fn place(t: Term) -> Option<(usize, char)> {
    Some(match t {
        Term::MountX => (0, 'x'),
        Term::MountY => (0, 'y'),
        Term::BiasPhi => (1, 'z'),
        Term::BiasPsi => (2, 'y'),
        Term::BiasTheta => (3, 'x'),
        Term::TargetY => (4, 'y'),
        Term::TargetZ => (4, 'z'),
        _ => return None,
    })
}

/// The joint a scale or zero error belongs to (0 ψ, 1 θ, 2 φ).
fn joint_of(t: Term) -> Option<usize> {
    match t {
        Term::BiasPsi | Term::ScalePsi => Some(0),
        Term::BiasTheta | Term::ScaleTheta => Some(1),
        Term::BiasPhi | Term::ScalePhi => Some(2),
        _ => None,
    }
}

const JOINTS: [&str; 3] = ["ψ", "θ", "φ"];

fn span_deg(range: &JointBox, joint: usize) -> (f64, f64) {
    let iv = range.axes()[joint];
    (iv.lo.to_degrees(), iv.hi.to_degrees())
}

/// A plain-word reason why terms `a` and `b` are not separated over `range`.
///
/// ```
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
/// let range = JointBox { psi: iv, theta: iv, phi: iv };
/// let r = dockcal::plan::separate::reason("bias_psi", "mount_y", &range);
/// assert!(r.contains("y axis") && r.contains("φ (0.0 to 10.0 deg)"));
/// assert!(dockcal::plan::separate::reason("bias_psi", "scale_psi", &range).contains("scale error"));
/// ```
pub fn reason(a: &str, b: &str, range: &JointBox) -> String {
    let (ta, tb) = match (a.parse::<Term>(), b.parse::<Term>()) {
        (Ok(x), Ok(y)) => (x, y),
        _ => return generic(a, b),
    };
    if let (Some((pa, xa)), Some((pb, xb))) = (place(ta), place(tb))
        && xa == xb
    {
        let (lo, hi) = (pa.min(pb), pa.max(pb));
        // Joints strictly between: chain places 1 φ, 2 ψ, 3 θ.
        let between: Vec<String> = (lo + 1..hi)
            .map(|p| {
                let joint = [2, 0, 1][p - 1];
                let (l, h) = span_deg(range, joint);
                format!("{} ({l:.1} to {h:.1} deg)", JOINTS[joint])
            })
            .collect();
        return format!(
                "{a} and {b} both turn the chain about its {xa} axis; only the joint turns between them in the chain, {}, tell them apart, and over this joint range they stay small",
                between.join(" and ")
            );
    }
    if let (Some(ja), Some(jb)) = (joint_of(ta), joint_of(tb))
        && ja == jb
    {
        let (l, h) = span_deg(range, ja);
        return format!(
                "{a} and {b} both offset the {} joint: a scale error is a zero error growing with the angle, and the range {l:.1} to {h:.1} deg does not come near enough to 0 to tell them apart",
                JOINTS[ja]
            );
    }
    generic(a, b)
}

fn generic(a: &str, b: &str) -> String {
    format!("{a} and {b} change (yaw, roll, pitch) in nearly proportional ways at every pose of the joint range")
}
