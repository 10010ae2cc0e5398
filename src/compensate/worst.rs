//! The true worst worsening of a table over the whole envelope, not only at the
//! verification points: per axis, the largest |error with the table| − |error without|,
//! found by a local search started from the sampled maxima.
//!
//! The worsening d(s) = |e_after(s)| − |e_before(s)| is continuous and smooth except
//! where an error crosses zero (|e| has a kink) and on the table's cell borders. Its
//! peaks sit mostly on the kinks of |e_before| (where the rig is nearly right without
//! the table, so any offset makes that axis worse), and they fall between the points of
//! any fixed grid: the sampled count saw 0 points where roll was 0.0144″ worse. The
//! search starts from every sampled local maximum of d above a floor (the grid's own
//! maxima, 8-neighbourhood) and climbs by compass search (the eight directions of ψ, θ,
//! and φ within a 3-D table's φ cells), halving the step down to 1e-8 rad, so it follows
//! a kink to its top. It is a search, not a certificate: what it returns is the
//! worsening at a real point, so it never overstates, and it can miss only a peak that no
//! sampled maximum climbs to; `tests/it/compensate_margin.rs` checks it against a
//! 1,001 × 1,001 evaluation.
//!
//! A (ψ, θ) table's φ table shifts the pitch by an amount linear in φ between its
//! nodes, and yaw and roll do not depend on φ: |pitch + shift| is convex along φ, so the
//! worst over φ is at the φ table's nodes, the slices searched.

use super::{attitude_error, CompensationTable, ErrorModel};
use crate::grid::Grid2;
use crate::model::{arcsec_to_rad, JointAngles};
use rayon::prelude::*;

/// Where an axis is made worse the most, and by how much.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorstWorsening {
    /// |error with the table| − |error without| there (rad); the largest found.
    pub by: f64,
    /// The desired setpoint.
    pub at: JointAngles,
}

/// The worsening [yaw, roll, pitch] (rad) of `table` for `rig` at the desired setpoint `d`.
///
/// ```
/// use dockcal::compensate::{worst::worsening, CompensationTable, ErrorModel};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// let t = CompensationTable::zero(dockcal::grid::Grid2::new(vec![0.0, 0.2], vec![0.0, 0.2]).unwrap());
/// let rig = ErrorModel::new(RigParams::from_arcsec(20.0, 0.0, 10.0, 0.0, 0.0), ModelKind::Exact);
/// // No offsets: nothing is worse.
/// assert_eq!(worsening(&t, &rig, &JointAngles::from_deg(5.0, 5.0, 0.0)), [0.0; 3]);
/// ```
pub fn worsening(table: &CompensationTable, rig: &ErrorModel, d: &JointAngles) -> [f64; 3] {
    let b = attitude_error(rig, d, d);
    let a = attitude_error(rig, &table.command(d), d);
    std::array::from_fn(|k| a[k].abs() - b[k].abs())
}

/// The search box: ψ and θ over `grid`, φ over `phi` (a 3-D table's φ range, or one slice).
#[derive(Debug, Clone, Copy)]
struct Box3 {
    lo: [f64; 3],
    hi: [f64; 3],
    /// The first step per coordinate (0: the coordinate is held).
    step: [f64; 3],
}

/// Climbs `d_axis` from `start` by compass search within `bx`.
fn climb(f: &dyn Fn(&[f64; 3]) -> f64, start: [f64; 3], bx: &Box3) -> ([f64; 3], f64) {
    let (mut x, mut best) = (start, f(&start));
    let mut h = 0.5;
    let dirs: Vec<[f64; 3]> = (0..27)
        .map(|k| {
            [
                (k % 3) as f64 - 1.0,
                ((k / 3) % 3) as f64 - 1.0,
                (k / 9) as f64 - 1.0,
            ]
        })
        .filter(|d| d.iter().any(|v| *v != 0.0))
        .filter(|d| (0..3).all(|c| d[c] == 0.0 || bx.step[c] > 0.0))
        .collect();
    let mut evals = 0;
    while h * bx.step.iter().fold(0.0f64, |m, s| m.max(*s)) > 1e-8 && evals < 2000 {
        let mut moved = false;
        for d in &dirs {
            let y: [f64; 3] =
                std::array::from_fn(|c| (x[c] + d[c] * h * bx.step[c]).clamp(bx.lo[c], bx.hi[c]));
            if y == x {
                continue;
            }
            evals += 1;
            let v = f(&y);
            if v > best {
                (x, best, moved) = (y, v, true);
                break;
            }
        }
        if !moved {
            h *= 0.5;
        }
    }
    (x, best)
}

/// The sampled points of one slice that start a search, per axis: the local maxima of the
/// worsening over the grid's 8-neighbourhood above `floor` (rad), the largest first, at
/// most `cap` of them, and always the slice's largest.
fn starts(grid: &Grid2, d: &[[f64; 3]], axis: usize, floor: f64, cap: usize) -> Vec<usize> {
    let (nx, ny) = (grid.xs().len(), grid.ys().len());
    let mut out: Vec<usize> = Vec::new();
    for i in 0..nx {
        for j in 0..ny {
            let k = grid.index(i, j);
            let v = d[k][axis];
            if v < floor {
                continue;
            }
            let peak = (i.saturating_sub(1)..(i + 2).min(nx))
                .flat_map(|a| (j.saturating_sub(1)..(j + 2).min(ny)).map(move |b| (a, b)))
                .all(|(a, b)| d[grid.index(a, b)][axis] <= v);
            if peak {
                out.push(k);
            }
        }
    }
    out.sort_by(|&a, &b| d[b][axis].total_cmp(&d[a][axis]));
    out.truncate(cap);
    if let Some(m) = (0..d.len()).max_by(|&a, &b| d[a][axis].total_cmp(&d[b][axis]))
        && !out.contains(&m)
    {
        out.push(m);
    }
    out
}

/// Per axis, the worst worsening of `table` for `rig` over the slice φ = `phi` of the
/// rectangle `grid` spans, given the worsening `sampled` at `grid`'s points (rad,
/// x-major): the search starts from the sampled local maxima. For a 3-D table the search
/// also moves φ within `phi_cell` (the φ range around the slice it may reach).
///
/// ```
/// use dockcal::compensate::{worst::{worst_in_slice, worsening}, CompensationTable, ErrorModel};
/// use dockcal::grid::Grid2;
/// use dockcal::model::{arcsec_to_rad, JointAngles, ModelKind, RigParams};
/// let g = Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
/// // A 10″ ψ offset at one node only, on a rig with a 10″ ψ bias: worst at that node, 10″.
/// let mut u = vec![[0.0; 3]; 4];
/// u[3][0] = arcsec_to_rad(10.0);
/// let table = CompensationTable::new(g.clone(), u).unwrap();
/// let rig = ErrorModel::new(RigParams::from_arcsec(0.0, 0.0, 10.0, 0.0, 0.0), ModelKind::Exact);
/// let d: Vec<[f64; 3]> =
///     g.nodes().map(|(p, q)| worsening(&table, &rig, &JointAngles::new(p, q, 0.0))).collect();
/// let w = worst_in_slice(&table, &rig, &g, 0.0, None, &d);
/// assert!(w[0].by >= d.iter().map(|x| x[0]).fold(f64::MIN, f64::max));
/// assert!((w[0].by - arcsec_to_rad(10.0)).abs() < arcsec_to_rad(0.5), "{}", w[0].by);
/// ```
pub fn worst_in_slice(
    table: &CompensationTable,
    rig: &ErrorModel,
    grid: &Grid2,
    phi: f64,
    phi_cell: Option<(f64, f64)>,
    sampled: &[[f64; 3]],
) -> [WorstWorsening; 3] {
    let (xs, ys) = (grid.xs(), grid.ys());
    let spacing = |a: &[f64]| (a[a.len() - 1] - a[0]) / (a.len().max(2) - 1) as f64;
    let (flo, fhi) = phi_cell.unwrap_or((phi, phi));
    let bx = Box3 {
        lo: [xs[0], ys[0], flo],
        hi: [xs[xs.len() - 1], ys[ys.len() - 1], fhi],
        step: [spacing(xs), spacing(ys), 0.5 * (fhi - flo)],
    };
    // Sampled peaks half an arc-second below the promise are searched too.
    let floor = arcsec_to_rad(super::NO_WORSE_ARCSEC - 0.5);
    std::array::from_fn(|axis| {
        let f = |x: &[f64; 3]| worsening(table, rig, &JointAngles::new(x[0], x[1], x[2]))[axis];
        starts(grid, sampled, axis, floor, 48)
            .par_iter()
            .map(|&k| {
                let s = [xs[k / ys.len()], ys[k % ys.len()], phi];
                let (x, by) = climb(&f, s, &bx);
                WorstWorsening {
                    by,
                    at: JointAngles::new(x[0], x[1], x[2]),
                }
            })
            .reduce_with(|a, b| if b.by > a.by { b } else { a })
            .unwrap_or(WorstWorsening {
                by: f64::NEG_INFINITY,
                at: JointAngles::new(xs[0], ys[0], phi),
            })
    })
}

/// Per axis, the worst worsening over every slice of a verification: `phi` the slices'
/// φ, `before` and `after` the errors slice after slice over `grid`. A 3-D table's search
/// moves φ between the neighbouring slices.
pub(crate) fn worst_over(
    table: &CompensationTable,
    rig: &ErrorModel,
    grid: &Grid2,
    phi: &[f64],
    before: &[[f64; 3]],
    after: &[[f64; 3]],
) -> [WorstWorsening; 3] {
    let n = grid.len();
    let mut best: Option<[WorstWorsening; 3]> = None;
    for (k, &f) in phi.iter().enumerate() {
        let d: Vec<[f64; 3]> = before[k * n..(k + 1) * n]
            .iter()
            .zip(&after[k * n..(k + 1) * n])
            .map(|(b, a)| std::array::from_fn(|c| a[c].abs() - b[c].abs()))
            .collect();
        let cell = table
            .is_3d()
            .then(|| (phi[k.saturating_sub(1)], phi[(k + 1).min(phi.len() - 1)]));
        let w = worst_in_slice(table, rig, grid, f, cell, &d);
        best = Some(match best {
            None => w,
            Some(b) => std::array::from_fn(|a| if w[a].by > b[a].by { w[a] } else { b[a] }),
        });
    }
    best.expect("a verification has at least one slice")
}
