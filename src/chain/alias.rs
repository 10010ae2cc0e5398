//! Which terms of a chain the measurements cannot tell apart, found from the chain
//! itself: the Jacobian over a grid of the joint ranges, its columns scaled to unit
//! length, its SVD; terms whose column vanishes are invisible, and terms sharing a
//! direction of the null space are one aliased group (`docs/MODEL.md` §13.2).

use super::{Chain, ChainError, ChainValues, Measured};
use nalgebra::{DMatrix, SymmetricEigen};

/// Singular values below this fraction of the largest span the null space.
const NULL_TOLERANCE: f64 = 1e-8;

/// A set of terms whose combinations in `combinations` leave every measurement unchanged.
#[derive(Debug, Clone, PartialEq)]
pub struct AliasGroup {
    /// The terms' names, in the chain's order.
    pub terms: Vec<String>,
    /// Combinations (per term of `terms`, in the terms' own units: rad or ratio)
    /// invisible to first order, a basis in reduced row-echelon form (each row's first
    /// nonzero entry 1, at a term no other row has).
    pub combinations: Vec<Vec<f64>>,
}

/// The identifiability of a chain's terms over a grid of its joint ranges.
#[derive(Debug, Clone, PartialEq)]
pub struct AliasReport {
    /// The rank of the Jacobian over the grid.
    pub rank: usize,
    /// Terms that do not move the measurement at all.
    pub invisible: Vec<String>,
    /// The aliased groups.
    pub groups: Vec<AliasGroup>,
    /// Poses skipped as singular (pointing at a pole of the angles, or |α| = 90°).
    pub skipped: usize,
}

impl AliasReport {
    /// Whether the named term is identifiable (neither invisible nor in a group).
    pub fn identifiable(&self, name: &str) -> bool {
        !self.invisible.iter().any(|t| t == name)
            && !self
                .groups
                .iter()
                .any(|g| g.terms.iter().any(|t| t == name))
    }
    /// The group the named term is in.
    pub fn group_of(&self, name: &str) -> Option<&AliasGroup> {
        self.groups
            .iter()
            .find(|g| g.terms.iter().any(|t| t == name))
    }
}

/// The grid: `points` cell midpoints per joint over each joint's range.
fn grid(c: &Chain, points: usize) -> Vec<Vec<f64>> {
    let mut poses = vec![Vec::new()];
    for j in c.joints() {
        let [lo, hi] = j.range();
        let values: Vec<f64> = (0..points)
            .map(|k| lo + (hi - lo) * (k as f64 + 0.5) / points as f64)
            .collect();
        poses = poses
            .into_iter()
            .flat_map(|p| {
                values.iter().map(move |v| {
                    let mut p = p.clone();
                    p.push(*v);
                    p
                })
            })
            .collect();
    }
    poses
}

/// The stacked Jacobian of the measurements over the grid, and the poses skipped.
fn stacked(
    c: &Chain,
    v: &ChainValues,
    kind: Measured,
    points: usize,
) -> Result<(DMatrix<f64>, usize), ChainError> {
    let p = c.prepare(v)?;
    let mut rows: Vec<f64> = Vec::new();
    let mut skipped = 0;
    let poses = grid(c, points);
    for q in &poses {
        let r = p.rotation(q)?;
        let jac = match kind {
            Measured::Attitude if r[(2, 1)].abs() < 1.0 - 1e-6 => p.attitude_jacobian(q)?.1,
            Measured::Pointing if (r * c.boresight()).z.abs() < 1.0 - 1e-6 => {
                p.pointing_jacobian(q)?.1
            }
            _ => {
                skipped += 1;
                continue;
            }
        };
        for row in jac.row_iter() {
            rows.extend(row.iter());
        }
    }
    let n = c.terms().len();
    Ok((DMatrix::from_row_slice(rows.len() / n, n, &rows), skipped))
}

/// The aliases of `c`'s terms at values `v`, for measurements of `kind`, over a grid of
/// `points` values per joint (cell midpoints of each joint's range).
///
/// ```
/// use dockcal::chain::{aliases, Chain, ChainValues, Measured};
/// let c = Chain::german_equatorial();
/// let r = aliases(&c, &ChainValues::zero(&c), Measured::Pointing, 12).unwrap();
/// // The tool's turn about the boresight moves no pointing direction.
/// assert!(r.invisible.contains(&"tool_x".to_string()));
/// // The HA zero and the base's turn about the pole are one.
/// assert!(r.group_of("ha_bias").unwrap().terms.contains(&"base_z".to_string()));
/// assert_eq!(r.group_of("ha_bias").unwrap().combinations[0][..2], [1.0, 0.0]);
/// // A tilt of the polar axis toward the east is MA and NP together.
/// let g = r.group_of("ha_tilt2").unwrap();
/// assert_eq!(g.terms, ["ha_tilt2", "dec_tilt1", "base_x"]);
/// ```
pub fn aliases(
    c: &Chain,
    v: &ChainValues,
    kind: Measured,
    points: usize,
) -> Result<AliasReport, ChainError> {
    if kind == Measured::Pointing && c.pointing().is_none() {
        return Err(ChainError::NoPointing);
    }
    let (j, skipped) = stacked(c, v, kind, points.max(2))?;
    let names = c.term_names();
    let norms: Vec<f64> = j.column_iter().map(|col| col.norm()).collect();
    let largest = norms.iter().cloned().fold(0.0, f64::max);
    let visible: Vec<usize> = (0..names.len())
        .filter(|&k| norms[k] > 1e-9 * largest)
        .collect();
    let invisible = (0..names.len())
        .filter(|k| !visible.contains(k))
        .map(|k| names[k].clone())
        .collect();
    let scaled = DMatrix::from_fn(j.nrows(), visible.len(), |r, k| {
        j[(r, visible[k])] / norms[visible[k]]
    });
    let gram = scaled.transpose() * &scaled;
    let eig = SymmetricEigen::new(gram);
    let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    // Singular values are the square roots of the Gram matrix's eigenvalues.
    let null: Vec<usize> = (0..visible.len())
        .filter(|&k| eig.eigenvalues[k].max(0.0).sqrt() < NULL_TOLERANCE.sqrt() * top.sqrt())
        .collect();
    let basis = DMatrix::from_fn(visible.len(), null.len(), |r, k| {
        eig.eigenvectors[(r, null[k])]
    });
    let groups = groups_of(&basis, &visible, &norms, names);
    Ok(AliasReport {
        rank: visible.len() - null.len(),
        invisible,
        groups,
        skipped,
    })
}

/// The rows in reduced row-echelon form (pivots in term order, each pivot 1, zeros above
/// and below it), so that a group's combinations do not depend on the SVD's basis.
fn reduced_echelon(mut rows: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    let cols = rows.first().map_or(0, Vec::len);
    let mut r = 0;
    for c in 0..cols {
        if r == rows.len() {
            break;
        }
        let Some(p) =
            (r..rows.len()).max_by(|&a, &b| rows[a][c].abs().total_cmp(&rows[b][c].abs()))
        else {
            break;
        };
        let big = rows.iter().flatten().fold(0.0f64, |a, x| a.max(x.abs()));
        if rows[p][c].abs() <= 1e-9 * big {
            continue;
        }
        rows.swap(r, p);
        let pivot = rows[r][c];
        rows[r].iter_mut().for_each(|x| *x /= pivot);
        for k in 0..rows.len() {
            if k != r {
                let f = rows[k][c];
                let pr = rows[r].clone();
                rows[k].iter_mut().zip(&pr).for_each(|(x, y)| *x -= f * y);
            }
        }
        r += 1;
    }
    for row in &mut rows {
        row.iter_mut()
            .filter(|x| x.abs() < 1e-12)
            .for_each(|x| *x = 0.0);
    }
    rows
}

/// The connected components of the null-space projector's support, each with its null
/// combinations rescaled to the terms' own units.
fn groups_of(
    basis: &DMatrix<f64>,
    visible: &[usize],
    norms: &[f64],
    names: &[String],
) -> Vec<AliasGroup> {
    let proj = basis * basis.transpose();
    let m = visible.len();
    let mut label: Vec<Option<usize>> = vec![None; m];
    let mut groups = Vec::new();
    for start in 0..m {
        if label[start].is_some() || proj[(start, start)] < 1e-6 {
            continue;
        }
        let mut members = vec![start];
        label[start] = Some(groups.len());
        let mut k = 0;
        while k < members.len() {
            let a = members[k];
            for b in 0..m {
                if label[b].is_none() && proj[(a, b)].abs() > 1e-6 {
                    label[b] = Some(groups.len());
                    members.push(b);
                }
            }
            k += 1;
        }
        members.sort_unstable();
        groups.push(group(&proj, &members, visible, norms, names));
    }
    groups
}

fn group(
    proj: &DMatrix<f64>,
    members: &[usize],
    visible: &[usize],
    norms: &[f64],
    names: &[String],
) -> AliasGroup {
    let block = DMatrix::from_fn(members.len(), members.len(), |r, k| {
        proj[(members[r], members[k])]
    });
    let eig = SymmetricEigen::new(block);
    let raw: Vec<Vec<f64>> = (0..members.len())
        .filter(|&k| eig.eigenvalues[k] > 0.5)
        .map(|k| {
            members
                .iter()
                .enumerate()
                .map(|(r, &m)| eig.eigenvectors[(r, k)] / norms[visible[m]])
                .collect()
        })
        .collect();
    let combinations = reduced_echelon(raw);
    AliasGroup {
        terms: members.iter().map(|&m| names[visible[m]].clone()).collect(),
        combinations,
    }
}
