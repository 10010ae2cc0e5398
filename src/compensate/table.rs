//! The compensation table a rig controller loads: offsets on a full
//! rectangular grid of (ψ, θ) nodes, applied as `command = desired + offset`
//! with bilinear interpolation.
//!
//! Under the model the yaw γ and roll α of the rig do not depend on φ, and
//! the pitch β only shifts with it (β = φ + Δφ + β̄(ψ, θ)). So the offsets
//! are a (ψ, θ) table (dψ, dθ, dφ(ψ, θ)) plus a 1-D [`PhiTable`] dφ(φ):
//! the commanded φ is φ + dφ(ψ, θ) + dφ(φ), linear in φ between its nodes.
//! The φ table is what lets the φ offset follow φ where the joint range
//! binds (a rig with no margin): it is `TABLE.phi.csv` beside `TABLE.csv`.
//!
//! Where the calibration's rig-error terms make yaw or roll depend on φ (the
//! instrument's mounting under `reference = "instrument"`), the table is 3-D
//! instead ([`CompensationTable::new_3d`]): offsets (dψ, dθ, dφ) on a full
//! (ψ, θ, φ) grid of nodes, trilinear between them, with the same command rule
//! (`command = desired + offset`) and no φ table.

//!
//! The files (CSV, sidecar JSON, C header) are read and written by
//! `crate::io::table` (with the CSV columns); this module holds the types and their rules.

use super::CompensateError;
use crate::grid::Grid2;
use crate::model::{Joint, JointAngles};
use serde::{Deserialize, Serialize};

/// The interpolation weights of a point over a table's nodes: the 4 of a bilinear
/// stencil or the 8 of a trilinear one (index into [`CompensationTable::offsets`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    len: usize,
    w: [(usize, f64); 8],
}

impl Weights {
    /// The nodes and weights.
    ///
    /// ```
    /// use dockcal::compensate::table::Weights;
    /// let g = dockcal::grid::Grid2::new(vec![0.0, 1.0], vec![0.0, 1.0]).unwrap();
    /// let w = Weights::from(g.stencil(0.25, 0.5));
    /// assert_eq!(w.as_slice().len(), 4);
    /// assert!((w.as_slice().iter().map(|x| x.1).sum::<f64>() - 1.0).abs() < 1e-15);
    /// ```
    pub fn as_slice(&self) -> &[(usize, f64)] {
        &self.w[..self.len]
    }
}

impl From<crate::grid::Stencil> for Weights {
    fn from(s: crate::grid::Stencil) -> Self {
        let mut w = [(0, 0.0); 8];
        w[..4].copy_from_slice(&s);
        Self { len: 4, w }
    }
}

/// The cell `i` with `a[i] ≤ x ≤ a[i+1]` and the fraction of the way, clamped into [0, 1].
fn cell(a: &[f64], x: f64) -> (usize, f64) {
    let n = a.len();
    let i = a.partition_point(|&v| v <= x).clamp(1, n - 1) - 1;
    (i, ((x - a[i]) / (a[i + 1] - a[i])).clamp(0.0, 1.0))
}

/// A node's coordinates (deg) as error messages give them: `(ψ, θ)` or `(ψ, θ, φ)`.
///
/// ```
/// use dockcal::compensate::table::node_text;
/// assert_eq!(node_text(&[1.0, 2.5], &None), "(1.0000, 2.5000)");
/// assert_eq!(node_text(&[1.0, 2.5], &Some(10.0)), "(1.0000, 2.5000, 10.0000)");
/// ```
pub fn node_text(node_deg: &[f64; 2], phi_deg: &Option<f64>) -> String {
    match phi_deg {
        Some(f) => format!("({:.4}, {:.4}, {:.4})", node_deg[0], node_deg[1], f),
        None => format!("({:.4}, {:.4})", node_deg[0], node_deg[1]),
    }
}

/// A node coordinate (rad) in degrees as the decimal it stands for: `3.5`, not the
/// `3.4999999999999996` that `to_degrees` gives for the 8th of 21 nodes over 0–10°.
///
/// The value is rounded to 1e-10 deg when that moves it by float noise only (a few
/// ulps); a coordinate that is no such decimal (a third of a degree) is kept as it is.
/// Either way the result reads back to the same node within 1e-12 deg.
///
/// ```
/// use dockcal::compensate::table::decimal_deg;
/// let node = 10f64.to_radians() * 7.0 / 20.0;
/// assert_eq!(node.to_degrees(), 3.4999999999999996);
/// assert_eq!(decimal_deg(node), 3.5);
/// assert_eq!(decimal_deg((10.0f64 / 3.0).to_radians()), (10.0f64 / 3.0).to_radians().to_degrees());
/// ```
pub fn decimal_deg(rad: f64) -> f64 {
    let d = rad.to_degrees();
    let r = (d * 1e10).round() / 1e10;
    if (r - d).abs() <= 8.0 * f64::EPSILON * d.abs().max(1.0) {
        r
    } else {
        d
    }
}

/// The φ-dependent part of the φ offset: dφ(φ) at increasing φ nodes (rad), linear
/// between them and constant beyond the ends.
///
/// ```
/// use dockcal::compensate::PhiTable;
/// let t = PhiTable::new(vec![0.0, 0.002, 0.2], vec![0.0, -0.002, -0.002]).unwrap();
/// assert_eq!(t.at(0.001), -0.001);
/// assert_eq!(t.at(0.1), -0.002);
/// assert_eq!(t.at(-1.0), 0.0);
/// assert!(PhiTable::new(vec![0.0, 0.0], vec![0.0, 0.0]).is_err());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct PhiTable {
    phi: Vec<f64>,
    dphi: Vec<f64>,
}

impl PhiTable {
    /// A φ table: two or more strictly increasing finite nodes, one finite value each.
    pub fn new(phi: Vec<f64>, dphi: Vec<f64>) -> Result<Self, CompensateError> {
        let fail = |m: &str| {
            Err(CompensateError::PhiTable {
                message: m.to_string(),
            })
        };
        if phi.len() < 2 {
            return fail(&format!("needs at least 2 phi nodes, has {}", phi.len()));
        }
        if phi.len() != dphi.len() {
            return fail("has a different number of nodes and values");
        }
        if phi.iter().chain(&dphi).any(|v| !v.is_finite()) {
            return fail("has a value that is not finite");
        }
        if phi.windows(2).any(|w| w[1] <= w[0]) {
            return fail("needs strictly increasing phi nodes");
        }
        Ok(Self { phi, dphi })
    }

    /// No φ dependence over [lo, hi] (rad): zero at both ends.
    pub fn zero(lo: f64, hi: f64) -> Self {
        Self {
            phi: vec![lo, hi.max(lo + 1e-9)],
            dphi: vec![0.0; 2],
        }
    }

    /// The φ nodes (rad).
    pub fn nodes(&self) -> &[f64] {
        &self.phi
    }

    /// The values dφ at the nodes (rad).
    pub fn values(&self) -> &[f64] {
        &self.dphi
    }

    /// dφ(φ) (rad): linear between the nodes, the end value beyond them.
    pub fn at(&self, phi: f64) -> f64 {
        let n = self.phi.len();
        if phi <= self.phi[0] {
            return self.dphi[0];
        }
        if phi >= self.phi[n - 1] {
            return self.dphi[n - 1];
        }
        let i = self.phi.partition_point(|&x| x <= phi).clamp(1, n - 1) - 1;
        let t = (phi - self.phi[i]) / (self.phi[i + 1] - self.phi[i]);
        self.dphi[i] + t * (self.dphi[i + 1] - self.dphi[i])
    }
}

/// Offsets over a grid of (ψ, θ) nodes (rad): one finite offset per node, always,
/// and optionally the φ table dφ(φ) added to the φ offset.
///
/// ```
/// use approx::assert_relative_eq;
/// use dockcal::compensate::CompensationTable;
/// use dockcal::grid::Grid2;
/// use dockcal::model::JointAngles;
/// let g = Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
/// let t = CompensationTable::new(g, vec![[1e-4, 0.0, 0.0]; 4]).unwrap();
/// let c = t.command(&JointAngles::new(0.05, 0.05, 0.0));
/// assert_relative_eq!(c.psi, 0.05 + 1e-4);
/// assert_eq!((t.grid().len(), t.offsets().len()), (4, 4));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct CompensationTable {
    /// The nodes (ψ, θ) (rad).
    grid: Grid2,
    /// Offsets (dψ, dθ, dφ) at each node, x-major (rad).
    offsets: Vec<[f64; 3]>,
    /// dφ(φ), added to the φ offset (`None`: a table without one, as written before).
    phi: Option<PhiTable>,
    /// The φ nodes of a 3-D table (rad): the offsets are then per (ψ, θ, φ) node,
    /// index `grid().index(i, j) * n_φ + l`, trilinear between them.
    phi_nodes: Option<Vec<f64>>,
}

/// Limits a table must respect.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TableLimits {
    /// Largest |offset| on any joint (rad).
    pub offset_limit: f64,
}

/// One finite offset per node: `nodes` of them.
fn check_offsets(offsets: &[[f64; 3]], nodes: usize) -> Result<(), CompensateError> {
    if offsets.len() != nodes {
        return Err(CompensateError::TableSize {
            offsets: offsets.len(),
            nodes,
        });
    }
    match offsets
        .iter()
        .position(|o| o.iter().any(|v| !v.is_finite()))
    {
        Some(node) => Err(CompensateError::OffsetNotFinite { node }),
        None => Ok(()),
    }
}

impl CompensationTable {
    /// A table over `grid`; `offsets` must have one finite entry per node (x-major).
    ///
    /// ```
    /// use dockcal::compensate::{CompensateError, CompensationTable};
    /// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
    /// let e = CompensationTable::new(g.clone(), vec![[0.0; 3]; 3]).unwrap_err();
    /// assert_eq!(e, CompensateError::TableSize { offsets: 3, nodes: 4 });
    /// let e = CompensationTable::new(g, vec![[0.0, f64::NAN, 0.0]; 4]).unwrap_err();
    /// assert_eq!(e, CompensateError::OffsetNotFinite { node: 0 });
    /// ```
    pub fn new(grid: Grid2, offsets: Vec<[f64; 3]>) -> Result<Self, CompensateError> {
        check_offsets(&offsets, grid.len())?;
        Ok(Self {
            grid,
            offsets,
            phi: None,
            phi_nodes: None,
        })
    }

    /// A 3-D table over `grid` × `phi_nodes` (two or more strictly increasing φ nodes,
    /// rad); `offsets` one finite entry per node, index `grid.index(i, j) * n_φ + l`.
    ///
    /// ```
    /// use dockcal::compensate::CompensationTable;
    /// use dockcal::model::JointAngles;
    /// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
    /// // dψ = 1e-4·φ/0.1 at every (ψ, θ): trilinear gives it exactly.
    /// let off: Vec<[f64; 3]> = (0..8).map(|k| [if k % 2 == 1 { 1e-4 } else { 0.0 }, 0.0, 0.0]).collect();
    /// let t = CompensationTable::new_3d(g, vec![0.0, 0.1], off).unwrap();
    /// let c = t.command(&JointAngles::new(0.05, 0.02, 0.025));
    /// assert!((c.psi - (0.05 + 0.25e-4)).abs() < 1e-15);
    /// assert!(CompensationTable::new_3d(t.grid().clone(), vec![0.0], vec![[0.0; 3]; 4]).is_err());
    /// ```
    pub fn new_3d(
        grid: Grid2,
        phi_nodes: Vec<f64>,
        offsets: Vec<[f64; 3]>,
    ) -> Result<Self, CompensateError> {
        PhiTable::new(phi_nodes.clone(), vec![0.0; phi_nodes.len()])?;
        check_offsets(&offsets, grid.len() * phi_nodes.len())?;
        Ok(Self {
            grid,
            offsets,
            phi: None,
            phi_nodes: Some(phi_nodes),
        })
    }

    /// The φ nodes of a 3-D table (rad); `None` for a (ψ, θ) table.
    pub fn phi_nodes(&self) -> Option<&[f64]> {
        self.phi_nodes.as_deref()
    }

    /// Whether the table is 3-D (a (ψ, θ, φ) grid of nodes, trilinear).
    pub fn is_3d(&self) -> bool {
        self.phi_nodes.is_some()
    }

    /// The number of φ nodes per (ψ, θ) (1 for a (ψ, θ) table).
    fn n_phi(&self) -> usize {
        self.phi_nodes.as_ref().map_or(1, Vec::len)
    }

    /// Every node (ψ, θ, φ) (rad) in the order of [`CompensationTable::offsets`]; φ is
    /// `None` for a (ψ, θ) table.
    ///
    /// ```
    /// use dockcal::compensate::CompensationTable;
    /// use dockcal::model::JointAngles;
    /// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.2]).unwrap();
    /// let t = CompensationTable::new_3d(g, vec![0.0, 0.1, 0.3], vec![[0.0; 3]; 12]).unwrap();
    /// assert_eq!(t.nodes()[4], (0.0, 0.2, Some(0.1)));
    /// assert_eq!(t.node_phi_deg(5), Some(0.3f64.to_degrees()));
    /// // Neighbours along ψ, θ and φ: 6 + 6 + 8 pairs.
    /// assert_eq!(t.neighbours().len(), 20);
    /// // The trilinear weights at a point inside the last φ cell sum to 1 over 8 nodes.
    /// let w = t.weights(&JointAngles::new(0.05, 0.1, 0.2));
    /// assert_eq!(w.as_slice().len(), 8);
    /// assert!((w.as_slice().iter().map(|x| x.1).sum::<f64>() - 1.0).abs() < 1e-15);
    /// assert_eq!(t.offset_for(&JointAngles::new(0.05, 0.1, 0.2)), [0.0; 3]);
    /// ```
    pub fn nodes(&self) -> Vec<(f64, f64, Option<f64>)> {
        self.grid
            .nodes()
            .flat_map(|(p, t)| match &self.phi_nodes {
                Some(f) => f.iter().map(|&f| (p, t, Some(f))).collect::<Vec<_>>(),
                None => vec![(p, t, None)],
            })
            .collect()
    }

    /// The interpolation weights at a desired setpoint: bilinear in (ψ, θ), or trilinear
    /// in (ψ, θ, φ) for a 3-D table; clamped at the grid's edges.
    pub fn weights(&self, desired: &JointAngles) -> Weights {
        let st = self.grid.stencil(desired.psi, desired.theta);
        let Some(f) = &self.phi_nodes else {
            return st.into();
        };
        let (l, t) = cell(f, desired.phi);
        let n = f.len();
        let mut w = [(0, 0.0); 8];
        for (m, &(k, wk)) in st.iter().enumerate() {
            w[2 * m] = (k * n + l, wk * (1.0 - t));
            w[2 * m + 1] = (k * n + l + 1, wk * t);
        }
        Weights { len: 8, w }
    }

    /// The table with the φ table `phi` added to its φ offset (a 3-D table, whose φ
    /// offsets follow φ at its own nodes, takes none: it is returned as it is).
    ///
    /// ```
    /// use dockcal::compensate::{CompensationTable, PhiTable};
    /// use dockcal::model::JointAngles;
    /// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
    /// let t = CompensationTable::new(g, vec![[0.0, 0.0, 1e-4]; 4]).unwrap()
    ///     .with_phi_table(PhiTable::new(vec![0.0, 0.1], vec![0.0, 2e-4]).unwrap());
    /// // φ + dφ(ψ, θ) + dφ(φ) = 0.05 + 1e-4 + 1e-4.
    /// let c = t.command(&JointAngles::new(0.05, 0.05, 0.05));
    /// assert!((c.phi - (0.05 + 2e-4)).abs() < 1e-15);
    /// ```
    pub fn with_phi_table(mut self, phi: PhiTable) -> Self {
        if self.phi_nodes.is_none() {
            self.phi = Some(phi);
        }
        self
    }

    /// The φ table, if the table has one.
    pub fn phi_table(&self) -> Option<&PhiTable> {
        self.phi.as_ref()
    }

    /// The φ values at which the table's figures are to be evaluated (rad): the φ table's
    /// nodes (the pitch error is affine in dφ(φ), which is linear between them, so its
    /// worst over φ sits at a node), or `fallback` for a table without one.
    ///
    /// A 3-D table gives its φ nodes (verification refines them).
    pub fn phi_slices(&self, fallback: f64) -> Vec<f64> {
        if let Some(f) = &self.phi_nodes {
            return f.clone();
        }
        self.phi.as_ref().map_or(vec![fallback], |p| p.phi.clone())
    }

    /// The nodes (ψ, θ) (rad).
    pub fn grid(&self) -> &Grid2 {
        &self.grid
    }

    /// The offsets (dψ, dθ, dφ) at each node, x-major (rad): `offsets()[grid().index(i, j)]`.
    pub fn offsets(&self) -> &[[f64; 3]] {
        &self.offsets
    }

    /// A table of zeros (no compensation).
    pub fn zero(grid: Grid2) -> Self {
        let n = grid.len();
        Self {
            grid,
            offsets: vec![[0.0; 3]; n],
            phi: None,
            phi_nodes: None,
        }
    }

    /// The total interpolated offset (dψ, dθ, dφ) at a desired setpoint (rad): the
    /// command less the desired setpoint, the φ table's dφ(φ) included.
    pub fn offset_for(&self, desired: &JointAngles) -> [f64; 3] {
        let (mut o, b) = self.offset_parts(desired);
        o[2] += b;
        o
    }

    /// The interpolated node offset at a desired setpoint and the φ table's dφ(φ) (0
    /// without one), apart.
    fn offset_parts(&self, desired: &JointAngles) -> ([f64; 3], f64) {
        let mut o = [0.0; 3];
        let mut add = |&(k, w): &(usize, f64)| {
            for c in 0..3 {
                o[c] += w * self.offsets[k][c];
            }
        };
        if self.phi_nodes.is_some() {
            self.weights(desired).as_slice().iter().for_each(&mut add);
        } else {
            // A (ψ, θ) table: its bilinear stencil as it is (the verification's hot path).
            self.grid
                .stencil(desired.psi, desired.theta)
                .iter()
                .for_each(&mut add);
        }
        (o, self.phi.as_ref().map_or(0.0, |p| p.at(desired.phi)))
    }

    /// The interpolated (ψ, θ) offset (dψ, dθ, dφ) at a desired setpoint (rad), without
    /// the φ table; a 3-D table's at its lowest φ node ([`CompensationTable::offset_for`]
    /// gives any table's whole offset).
    pub fn offset_at(&self, psi: f64, theta: f64) -> [f64; 3] {
        if let Some(f) = &self.phi_nodes {
            return self.offset_for(&JointAngles::new(psi, theta, f[0]));
        }
        let mut o = [0.0; 3];
        for (k, w) in self.grid.stencil(psi, theta) {
            for c in 0..3 {
                o[c] += w * self.offsets[k][c];
            }
        }
        o
    }

    /// The command for a desired setpoint: desired + offset, the φ offset being
    /// dφ(ψ, θ) + dφ(φ) when the table has a φ table.
    /// For a 3-D table the offset is trilinear in (ψ, θ, φ).
    pub fn command(&self, desired: &JointAngles) -> JointAngles {
        let (o, b) = self.offset_parts(desired);
        JointAngles::new(
            desired.psi + o[0],
            desired.theta + o[1],
            desired.phi + o[2] + b,
        )
    }

    /// The largest |offset| on any joint (rad); for φ the total dφ(ψ, θ) + dφ(φ).
    pub fn max_abs_offset(&self) -> f64 {
        (0..self.offsets.len())
            .flat_map(|k| (0..3).map(move |c| (k, c)))
            .fold(0.0f64, |a, (k, c)| a.max(self.total_abs(k, c)))
    }

    /// The largest |offset| of joint `c` at node `k` over the φ table's values (rad).
    fn total_abs(&self, k: usize, c: usize) -> f64 {
        let o = self.offsets[k][c];
        match (&self.phi, c) {
            (Some(p), 2) => p.dphi.iter().fold(0.0f64, |m, b| m.max((o + b).abs())),
            _ => o.abs(),
        }
    }

    /// The largest difference of an offset between neighbouring nodes (rad).
    pub fn max_step(&self) -> f64 {
        self.largest_step().map_or(0.0, |s| s.0)
    }

    /// The largest neighbour difference (rad), its node, neighbour and joint index.
    fn largest_step(&self) -> Option<(f64, usize, usize, usize)> {
        let mut best: Option<(f64, usize, usize, usize)> = None;
        for (k, k2) in self.neighbours() {
            for c in 0..3 {
                let d = (self.offsets[k][c] - self.offsets[k2][c]).abs();
                if best.is_none_or(|b| d > b.0) {
                    best = Some((d, k, k2, c));
                }
            }
        }
        best
    }

    /// Every pair of neighbouring nodes (index into the offsets): along ψ, θ and, for a
    /// 3-D table, φ.
    pub fn neighbours(&self) -> Vec<(usize, usize)> {
        let (nx, ny, nf) = (self.grid.xs().len(), self.grid.ys().len(), self.n_phi());
        let at = |i: usize, j: usize, l: usize| self.grid.index(i, j) * nf + l;
        let mut e = Vec::new();
        for i in 0..nx {
            for j in 0..ny {
                for l in 0..nf {
                    if i + 1 < nx {
                        e.push((at(i, j, l), at(i + 1, j, l)));
                    }
                    if j + 1 < ny {
                        e.push((at(i, j, l), at(i, j + 1, l)));
                    }
                    if l + 1 < nf {
                        e.push((at(i, j, l), at(i, j, l + 1)));
                    }
                }
            }
        }
        e
    }

    /// The node (ψ, θ) of offset index `k` (deg).
    fn node_deg(&self, k: usize) -> [f64; 2] {
        let ny = self.grid.ys().len();
        let k = k / self.n_phi();
        [
            self.grid.xs()[k / ny].to_degrees(),
            self.grid.ys()[k % ny].to_degrees(),
        ]
    }

    /// The φ (deg) of offset index `k` of a 3-D table; `None` for a (ψ, θ) table.
    pub fn node_phi_deg(&self, k: usize) -> Option<f64> {
        self.phi_nodes.as_ref().map(|f| f[k % f.len()].to_degrees())
    }

    /// Checks the neighbour differences against a smoothness limit (rad), naming the
    /// nodes of the largest one beyond it.
    ///
    /// ```
    /// use dockcal::compensate::CompensationTable;
    /// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
    /// let t = CompensationTable::new(g, vec![[0.0; 3], [0.0; 3], [0.0; 3], [0.0, 0.0, 0.002]]).unwrap();
    /// let e = t.check_smoothness(0.001).unwrap_err().to_string();
    /// assert!(e.starts_with("the phi offsets at nodes (0.0000, 5.7296) and (5.7296, 5.7296) deg"), "{e}");
    /// ```
    pub fn check_smoothness(&self, limit: f64) -> Result<(), CompensateError> {
        match self.largest_step() {
            Some((d, k, k2, c)) if d > limit * (1.0 + 1e-6) + 1e-12 => {
                Err(CompensateError::Smoothness {
                    step_deg: d.to_degrees(),
                    limit_deg: limit.to_degrees(),
                    node: k,
                    node_deg: self.node_deg(k),
                    neighbour_deg: self.node_deg(k2),
                    phi_deg: self.node_phi_deg(k),
                    neighbour_phi_deg: self.node_phi_deg(k2),
                    joint: Joint::ALL[c],
                })
            }
            _ => Ok(()),
        }
    }

    /// Checks the offsets against limits.
    ///
    /// ```
    /// use dockcal::compensate::{CompensateError, CompensationTable, TableLimits};
    /// let g = dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap();
    /// let t = CompensationTable::new(g, vec![[0.002, 0.0, 0.0]; 4]).unwrap();
    /// assert!(t.check_limits(&TableLimits { offset_limit: 0.003 }).is_ok());
    /// let e = t.check_limits(&TableLimits { offset_limit: 0.001 }).unwrap_err();
    /// assert!(matches!(e, CompensateError::OffsetLimit { .. }), "{e}");
    /// ```
    pub fn check_limits(&self, limits: &TableLimits) -> Result<(), CompensateError> {
        let worst = self
            .offsets
            .iter()
            .enumerate()
            .flat_map(|(k, _)| (0..3).map(move |c| (self.total_abs(k, c), k, c)))
            .fold(None, |b: Option<(f64, usize, usize)>, x| match b {
                Some(b) if b.0 >= x.0 => Some(b),
                _ => Some(x),
            });
        match worst {
            Some((m, k, c)) if m > limits.offset_limit * (1.0 + 1e-9) + 1e-15 => {
                Err(CompensateError::OffsetLimit {
                    offset_deg: m.to_degrees(),
                    limit_deg: limits.offset_limit.to_degrees(),
                    node: k,
                    node_deg: self.node_deg(k),
                    phi_deg: self.node_phi_deg(k),
                    joint: Joint::ALL[c],
                })
            }
            _ => Ok(()),
        }
    }
}
