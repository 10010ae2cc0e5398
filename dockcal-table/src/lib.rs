//! The compensation-table lookup of dockcal, for a rig controller: `#![no_std]`, no
//! dependencies, no allocation.
//!
//! A [`Table`] is a (ψ, θ) table with an optional φ table ([`PlanarTable`]) or a 3-D
//! table ([`VolumeTable`]); [`Table::command`] evaluates dockcal's command rule,
//! `command = desired + offset`, with the same arithmetic in the same order as
//! `dockcal::compensate::CompensationTable::command`, so that the two agree to the last
//! bit on the same nodes and offsets:
//!
//! - (ψ, θ): the offsets bilinear between the nodes, the point clamped to the grid's
//!   edges; the commanded φ is φ + dφ(ψ, θ) + dφ(φ), dφ(φ) linear between the φ
//!   table's nodes and its end value beyond them;
//! - 3-D: the offsets trilinear in (ψ, θ, φ), the point clamped to the grid's edges.
//!
//! Angles are radians ([`Table::command`]; [`Table::command_deg`] takes degrees). With
//! the `std` feature, [`TableSet`] reads the CSV set dockcal writes.
//!
//! ```
//! use dockcal_table::{Table, VolumeTable};
//! let (psi, theta, phi) = ([0.0, 0.1], [0.0, 0.1], [0.0, 0.1]);
//! // dψ = 1e-4 at φ = 0.1, 0 at φ = 0, at every (ψ, θ): trilinear gives it exactly.
//! let mut offsets = [[0.0; 3]; 8];
//! for k in (1..8).step_by(2) {
//!     offsets[k][0] = 1e-4;
//! }
//! let t = Table::Volume(VolumeTable::new(&psi, &theta, &phi, &offsets).unwrap());
//! let c = t.command([0.05, 0.02, 0.025]);
//! assert!((c[0] - (0.05 + 0.25e-4)).abs() < 1e-15);
//! ```

#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

#[cfg(feature = "std")]
mod read;
#[cfg(feature = "std")]
pub use read::{ReadError, TableSet};

use core::fmt;

/// Why nodes and offsets do not make a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableError {
    /// An axis has fewer than two nodes.
    TooFewNodes {
        /// `psi`, `theta`, `phi` or `phi table`.
        axis: &'static str,
        /// How many it has.
        nodes: usize,
    },
    /// An axis' nodes are not finite and strictly increasing.
    NotIncreasing {
        /// `psi`, `theta`, `phi` or `phi table`.
        axis: &'static str,
    },
    /// The offsets (or the φ table's values) are not one per node.
    Size {
        /// Values given.
        values: usize,
        /// Nodes of the grid.
        nodes: usize,
    },
    /// An offset is not finite.
    NotFinite {
        /// Its index (the order of the offsets).
        index: usize,
    },
}

impl fmt::Display for TableError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooFewNodes { axis, nodes } => {
                write!(f, "the {axis} axis needs at least 2 nodes, has {nodes}")
            }
            Self::NotIncreasing { axis } => write!(
                f,
                "the {axis} axis' nodes must be finite and strictly increasing"
            ),
            Self::Size { values, nodes } => {
                write!(f, "{values} values for {nodes} nodes (one per node)")
            }
            Self::NotFinite { index } => write!(f, "value {index} is not finite"),
        }
    }
}

impl core::error::Error for TableError {}

/// Two or more finite, strictly increasing nodes.
fn check_axis(axis: &'static str, a: &[f64]) -> Result<(), TableError> {
    if a.len() < 2 {
        return Err(TableError::TooFewNodes {
            axis,
            nodes: a.len(),
        });
    }
    if a.iter().any(|v| !v.is_finite()) || a.windows(2).any(|w| w[1] <= w[0]) {
        return Err(TableError::NotIncreasing { axis });
    }
    Ok(())
}

/// One finite offset per node.
fn check_offsets(offsets: &[[f64; 3]], nodes: usize) -> Result<(), TableError> {
    if offsets.len() != nodes {
        return Err(TableError::Size {
            values: offsets.len(),
            nodes,
        });
    }
    match offsets
        .iter()
        .position(|o| o.iter().any(|v| !v.is_finite()))
    {
        Some(index) => Err(TableError::NotFinite { index }),
        None => Ok(()),
    }
}

/// The cell `i` with `a[i] ≤ x ≤ a[i+1]` and the fraction of the way, clamped into
/// [0, 1], as dockcal's (ψ, θ) grid finds it (`dockcal::grid::Grid2::stencil`).
fn locate(a: &[f64], x: f64) -> (usize, f64) {
    let n = a.len();
    let i = match a.iter().position(|&v| v > x) {
        Some(0) => 0,
        Some(k) => k - 1,
        None => n - 2,
    }
    .min(n - 2);
    (i, ((x - a[i]) / (a[i + 1] - a[i])).clamp(0.0, 1.0))
}

/// The cell along a 3-D table's φ nodes, as dockcal finds it (its `table::cell`).
fn phi_cell(a: &[f64], x: f64) -> (usize, f64) {
    let n = a.len();
    let i = a.partition_point(|&v| v <= x).clamp(1, n - 1) - 1;
    (i, ((x - a[i]) / (a[i + 1] - a[i])).clamp(0.0, 1.0))
}

/// The bilinear stencil at (ψ, θ) over `psi × theta` (x-major indices), clamped.
fn stencil(psi: &[f64], theta: &[f64], x: f64, y: f64) -> [(usize, f64); 4] {
    let (i, tx) = locate(psi, x);
    let (j, ty) = locate(theta, y);
    let ny = theta.len();
    let at = |i: usize, j: usize| i * ny + j;
    [
        (at(i, j), (1.0 - tx) * (1.0 - ty)),
        (at(i + 1, j), tx * (1.0 - ty)),
        (at(i, j + 1), (1.0 - tx) * ty),
        (at(i + 1, j + 1), tx * ty),
    ]
}

/// dφ(φ): values at increasing φ nodes (rad), linear between them and the end value
/// beyond them (dockcal's `TABLE.phi.csv`).
///
/// ```
/// use dockcal_table::PhiTable;
/// let t = PhiTable::new(&[0.0, 0.002, 0.2], &[0.0, -0.002, -0.002]).unwrap();
/// assert_eq!(t.at(0.001), -0.001);
/// assert_eq!(t.at(-1.0), 0.0);
/// assert!(PhiTable::new(&[0.0, 0.0], &[0.0, 0.0]).is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhiTable<'a> {
    phi: &'a [f64],
    dphi: &'a [f64],
}

impl<'a> PhiTable<'a> {
    /// A φ table: two or more strictly increasing finite nodes (rad), one finite value each.
    pub fn new(phi: &'a [f64], dphi: &'a [f64]) -> Result<Self, TableError> {
        check_axis("phi table", phi)?;
        if dphi.len() != phi.len() {
            return Err(TableError::Size {
                values: dphi.len(),
                nodes: phi.len(),
            });
        }
        if let Some(index) = dphi.iter().position(|v| !v.is_finite()) {
            return Err(TableError::NotFinite { index });
        }
        Ok(Self { phi, dphi })
    }

    /// The φ nodes (rad).
    pub fn nodes(&self) -> &'a [f64] {
        self.phi
    }

    /// The values dφ at the nodes (rad).
    pub fn values(&self) -> &'a [f64] {
        self.dphi
    }

    /// dφ(φ) (rad): linear between the nodes, the end value beyond them.
    pub fn at(&self, phi: f64) -> f64 {
        let (f, d) = (self.phi, self.dphi);
        let n = f.len();
        if phi <= f[0] {
            return d[0];
        }
        if phi >= f[n - 1] {
            return d[n - 1];
        }
        let i = f.partition_point(|&x| x <= phi).clamp(1, n - 1) - 1;
        let t = (phi - f[i]) / (f[i + 1] - f[i]);
        d[i] + t * (d[i + 1] - d[i])
    }
}

/// Offsets (dψ, dθ, dφ) (rad) over a (ψ, θ) grid, x-major (`offsets[i * theta.len() + j]`
/// at `(psi[i], theta[j])`), with an optional φ table added to the φ offset.
///
/// ```
/// use dockcal_table::PlanarTable;
/// let t = PlanarTable::new(&[0.0, 0.1], &[0.0, 0.1], &[[1e-4, 0.0, 0.0]; 4], None).unwrap();
/// assert_eq!(t.offset([0.05, 0.05, 0.0]), [1e-4, 0.0, 0.0]);
/// assert!(PlanarTable::new(&[0.0, 0.1], &[0.0, 0.1], &[[0.0; 3]; 3], None).is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarTable<'a> {
    psi: &'a [f64],
    theta: &'a [f64],
    offsets: &'a [[f64; 3]],
    phi_table: Option<PhiTable<'a>>,
}

impl<'a> PlanarTable<'a> {
    /// A (ψ, θ) table: each axis two or more strictly increasing finite nodes (rad), one
    /// finite offset per node (x-major), and optionally its φ table.
    pub fn new(
        psi: &'a [f64],
        theta: &'a [f64],
        offsets: &'a [[f64; 3]],
        phi_table: Option<PhiTable<'a>>,
    ) -> Result<Self, TableError> {
        check_axis("psi", psi)?;
        check_axis("theta", theta)?;
        check_offsets(offsets, psi.len() * theta.len())?;
        Ok(Self {
            psi,
            theta,
            offsets,
            phi_table,
        })
    }

    /// The ψ nodes (rad).
    pub fn psi(&self) -> &'a [f64] {
        self.psi
    }

    /// The θ nodes (rad).
    pub fn theta(&self) -> &'a [f64] {
        self.theta
    }

    /// The offsets at the nodes (rad), x-major.
    pub fn offsets(&self) -> &'a [[f64; 3]] {
        self.offsets
    }

    /// The φ table, if the table has one.
    pub fn phi_table(&self) -> Option<PhiTable<'a>> {
        self.phi_table
    }

    /// The bilinear node offset at `desired` (ψ, θ, φ) (rad) and dφ(φ) (0 without a φ
    /// table), apart.
    fn parts(&self, desired: [f64; 3]) -> ([f64; 3], f64) {
        let mut o = [0.0; 3];
        for (k, w) in stencil(self.psi, self.theta, desired[0], desired[1]) {
            for (c, oc) in o.iter_mut().enumerate() {
                *oc += w * self.offsets[k][c];
            }
        }
        (o, self.phi_table.map_or(0.0, |p| p.at(desired[2])))
    }

    /// The whole offset (dψ, dθ, dφ) at `desired` (rad), dφ(φ) included.
    pub fn offset(&self, desired: [f64; 3]) -> [f64; 3] {
        let (mut o, b) = self.parts(desired);
        o[2] += b;
        o
    }

    /// The command for `desired` (ψ, θ, φ) (rad): desired + offset, the commanded φ being
    /// φ + dφ(ψ, θ) + dφ(φ).
    pub fn command(&self, desired: [f64; 3]) -> [f64; 3] {
        let (o, b) = self.parts(desired);
        [desired[0] + o[0], desired[1] + o[1], desired[2] + o[2] + b]
    }
}

/// Offsets (dψ, dθ, dφ) (rad) over a (ψ, θ, φ) grid, φ fastest
/// (`offsets[(i * theta.len() + j) * phi.len() + l]`), trilinear between the nodes.
///
/// ```
/// use dockcal_table::VolumeTable;
/// let t = VolumeTable::new(&[0.0, 0.1], &[0.0, 0.1], &[0.0, 0.1], &[[0.0, 2e-4, 0.0]; 8]).unwrap();
/// assert_eq!(t.command([1.0, 0.05, 0.05]), [1.0, 0.05 + 2e-4, 0.05]);
/// assert!(VolumeTable::new(&[0.0, 0.1], &[0.0, 0.1], &[0.0], &[[0.0; 3]; 4]).is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumeTable<'a> {
    psi: &'a [f64],
    theta: &'a [f64],
    phi: &'a [f64],
    offsets: &'a [[f64; 3]],
}

impl<'a> VolumeTable<'a> {
    /// A 3-D table: each axis two or more strictly increasing finite nodes (rad), one
    /// finite offset per node (φ fastest).
    pub fn new(
        psi: &'a [f64],
        theta: &'a [f64],
        phi: &'a [f64],
        offsets: &'a [[f64; 3]],
    ) -> Result<Self, TableError> {
        check_axis("psi", psi)?;
        check_axis("theta", theta)?;
        check_axis("phi", phi)?;
        check_offsets(offsets, psi.len() * theta.len() * phi.len())?;
        Ok(Self {
            psi,
            theta,
            phi,
            offsets,
        })
    }

    /// The ψ nodes (rad).
    pub fn psi(&self) -> &'a [f64] {
        self.psi
    }

    /// The θ nodes (rad).
    pub fn theta(&self) -> &'a [f64] {
        self.theta
    }

    /// The φ nodes (rad).
    pub fn phi(&self) -> &'a [f64] {
        self.phi
    }

    /// The offsets at the nodes (rad), φ fastest.
    pub fn offsets(&self) -> &'a [[f64; 3]] {
        self.offsets
    }

    /// The trilinear offset (dψ, dθ, dφ) at `desired` (ψ, θ, φ) (rad).
    pub fn offset(&self, desired: [f64; 3]) -> [f64; 3] {
        let st = stencil(self.psi, self.theta, desired[0], desired[1]);
        let (l, t) = phi_cell(self.phi, desired[2]);
        let n = self.phi.len();
        let mut o = [0.0; 3];
        for (k, wk) in st {
            for (node, w) in [(k * n + l, wk * (1.0 - t)), (k * n + l + 1, wk * t)] {
                for (c, oc) in o.iter_mut().enumerate() {
                    *oc += w * self.offsets[node][c];
                }
            }
        }
        o
    }

    /// The command for `desired` (ψ, θ, φ) (rad): desired + offset.
    pub fn command(&self, desired: [f64; 3]) -> [f64; 3] {
        let o = self.offset(desired);
        // `+ 0.0`: dockcal adds a 3-D table's (absent) φ-table term too.
        [
            desired[0] + o[0],
            desired[1] + o[1],
            desired[2] + o[2] + 0.0,
        ]
    }
}

/// A compensation table: (ψ, θ) with its φ table, or 3-D.
///
/// ```
/// use dockcal_table::{PlanarTable, Table};
/// let t = Table::Planar(PlanarTable::new(&[0.0, 1.0], &[0.0, 1.0], &[[0.0, 0.0, 1e-3]; 4], None).unwrap());
/// let c = t.command_deg([0.5, 0.5, 0.5]);
/// assert!((c[2] - (0.5 + 1e-3f64.to_degrees())).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Table<'a> {
    /// A (ψ, θ) table, bilinear, with an optional φ table.
    Planar(PlanarTable<'a>),
    /// A 3-D table, trilinear.
    Volume(VolumeTable<'a>),
}

impl Table<'_> {
    /// The command (ψ, θ, φ) for a desired setpoint (ψ, θ, φ), in radians.
    pub fn command(&self, desired: [f64; 3]) -> [f64; 3] {
        match self {
            Self::Planar(t) => t.command(desired),
            Self::Volume(t) => t.command(desired),
        }
    }

    /// The whole offset (dψ, dθ, dφ) at a desired setpoint, in radians.
    pub fn offset(&self, desired: [f64; 3]) -> [f64; 3] {
        match self {
            Self::Planar(t) => t.offset(desired),
            Self::Volume(t) => t.offset(desired),
        }
    }

    /// [`Table::command`] in degrees: the setpoint converted to radians, the command back.
    pub fn command_deg(&self, desired_deg: [f64; 3]) -> [f64; 3] {
        self.command(desired_deg.map(f64::to_radians))
            .map(f64::to_degrees)
    }

    /// Whether the table is 3-D.
    pub fn is_3d(&self) -> bool {
        matches!(self, Self::Volume(_))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f(ψ, θ) = a + bψ + cθ + dψθ is reproduced exactly (to rounding) by bilinear
    /// interpolation inside the grid, and clamped outside it.
    #[test]
    fn bilinear_functions_are_reproduced_and_clamped() {
        let (psi, theta) = ([0.0, 0.2, 0.5, 1.0], [0.0, 0.3, 1.0]);
        let f = |x: f64, y: f64| 1e-4 * (1.0 + 2.0 * x - 3.0 * y + 0.5 * x * y);
        let mut off = [[0.0; 3]; 12];
        for (i, &x) in psi.iter().enumerate() {
            for (j, &y) in theta.iter().enumerate() {
                off[i * 3 + j] = [f(x, y), -f(x, y), 2.0 * f(x, y)];
            }
        }
        let t = PlanarTable::new(&psi, &theta, &off, None).unwrap();
        for &(x, y) in &[
            (0.1f64, 0.1f64),
            (0.7, 0.9),
            (0.0, 1.0),
            (1.5, -0.2),
            (-1.0, 0.5),
        ] {
            let (xc, yc) = (x.clamp(0.0, 1.0), y.clamp(0.0, 1.0));
            let o = t.offset([x, y, 0.3]);
            assert!((o[0] - f(xc, yc)).abs() < 1e-18, "{x} {y}");
            assert!((o[1] + f(xc, yc)).abs() < 1e-18);
            assert!((o[2] - 2.0 * f(xc, yc)).abs() < 1e-18);
        }
    }

    /// Trilinear in φ: an offset linear in φ between the φ nodes, the end value beyond.
    #[test]
    fn trilinear_is_linear_in_phi_and_clamped() {
        let (psi, theta, phi) = ([0.0, 1.0], [0.0, 1.0], [0.0, 0.1, 0.4]);
        // dθ = 0, 1e-4, -2e-4 at the three φ nodes, the same at every (ψ, θ).
        let mut off = [[0.0; 3]; 12];
        for (k, o) in off.iter_mut().enumerate() {
            o[1] = 1e-4 * [0.0, 1.0, -2.0][k % 3];
        }
        let t = VolumeTable::new(&psi, &theta, &phi, &off).unwrap();
        let at = |f: f64| t.offset([0.3, 0.6, f])[1];
        assert!((at(0.05) - 0.5e-4).abs() < 1e-18);
        assert!((at(0.25) - (-0.5e-4)).abs() < 1e-18);
        assert_eq!(at(-1.0), 0.0);
        assert!((at(9.0) + 2e-4).abs() < 1e-18);
    }

    #[test]
    fn bad_tables_are_refused() {
        let z = [[0.0; 3]; 4];
        assert_eq!(
            PlanarTable::new(&[0.0], &[0.0, 1.0], &z, None),
            Err(TableError::TooFewNodes {
                axis: "psi",
                nodes: 1
            })
        );
        assert_eq!(
            PlanarTable::new(&[0.0, f64::NAN], &[0.0, 1.0], &z, None),
            Err(TableError::NotIncreasing { axis: "psi" })
        );
        let mut bad = z;
        bad[2][1] = f64::INFINITY;
        assert_eq!(
            PlanarTable::new(&[0.0, 1.0], &[0.0, 1.0], &bad, None),
            Err(TableError::NotFinite { index: 2 })
        );
        assert!(PhiTable::new(&[0.0, 1.0], &[0.0]).is_err());
    }
}

/// The README's example, run as a doc test.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeExample;
