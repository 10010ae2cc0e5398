//! The compensation table a rig controller loads: offsets on a full
//! rectangular grid of (ψ, θ) nodes, applied as `command = desired + offset`
//! with bilinear interpolation.
//!
//! Under the model the yaw γ and roll α of the rig do not depend on φ, and
//! the pitch β only shifts with it (β = φ + Δφ + β̄(ψ, θ)). So the φ offsets
//! are tabulated on the same (ψ, θ) nodes: a φ axis would add nothing. The
//! table records its axes by name so that a third axis can be added without
//! changing the file's shape for existing readers.

//!
//! The files (CSV, sidecar JSON, C header) are read and written by
//! `crate::io::table`; this module holds the types and their rules.

use super::CompensateError;
use crate::grid::Grid2;
use crate::model::{Joint, JointAngles};
use serde::{Deserialize, Serialize};

/// The CSV header of a table (extra columns may follow).
pub const TABLE_COLUMNS: [&str; 5] = ["psi_deg", "theta_deg", "dpsi_deg", "dtheta_deg", "dphi_deg"];

/// The extra CSV columns a compensation writes: the predicted residual per axis at each node.
pub const PREDICTED_COLUMNS: [&str; 3] = [
    "pred_dyaw_arcsec",
    "pred_droll_arcsec",
    "pred_dpitch_arcsec",
];

/// A node coordinate (rad) in degrees as the decimal it stands for: `3.5`, not the
/// `3.4999999999999996` that `to_degrees` gives for `3.5f64.to_radians()`.
///
/// The value is rounded to 1e-10 deg when that moves it by float noise only (a few
/// ulps); a coordinate that is no such decimal (a third of a degree) is kept as it is.
/// Either way the result reads back to the same node within 1e-12 deg.
///
/// ```
/// use dockcal::compensate::table::decimal_deg;
/// assert_eq!(3.5f64.to_radians().to_degrees(), 3.4999999999999996);
/// assert_eq!(decimal_deg(3.5f64.to_radians()), 3.5);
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

/// Offsets over a grid of (ψ, θ) nodes (rad): one finite offset per node, always.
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
}

/// Limits a table must respect.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TableLimits {
    /// Largest |offset| on any joint (rad).
    pub offset_limit: f64,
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
        if offsets.len() != grid.len() {
            return Err(CompensateError::TableSize {
                offsets: offsets.len(),
                nodes: grid.len(),
            });
        }
        if let Some(node) = offsets
            .iter()
            .position(|o| o.iter().any(|v| !v.is_finite()))
        {
            return Err(CompensateError::OffsetNotFinite { node });
        }
        Ok(Self { grid, offsets })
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
        }
    }

    /// The interpolated offset (dψ, dθ, dφ) at a desired setpoint (rad).
    pub fn offset_at(&self, psi: f64, theta: f64) -> [f64; 3] {
        let mut o = [0.0; 3];
        for (k, w) in self.grid.stencil(psi, theta) {
            for c in 0..3 {
                o[c] += w * self.offsets[k][c];
            }
        }
        o
    }

    /// The command for a desired setpoint: desired + offset.
    pub fn command(&self, desired: &JointAngles) -> JointAngles {
        let o = self.offset_at(desired.psi, desired.theta);
        JointAngles::new(desired.psi + o[0], desired.theta + o[1], desired.phi + o[2])
    }

    /// The largest |offset| on any joint (rad).
    pub fn max_abs_offset(&self) -> f64 {
        self.offsets
            .iter()
            .flatten()
            .fold(0.0f64, |a, v| a.max(v.abs()))
    }

    /// The largest difference of an offset between neighbouring nodes (rad).
    pub fn max_step(&self) -> f64 {
        self.largest_step().map_or(0.0, |s| s.0)
    }

    /// The largest neighbour difference (rad), its node, neighbour and joint index.
    fn largest_step(&self) -> Option<(f64, usize, usize, usize)> {
        let (nx, ny) = (self.grid.xs().len(), self.grid.ys().len());
        let mut best: Option<(f64, usize, usize, usize)> = None;
        for i in 0..nx {
            for j in 0..ny {
                let k = self.grid.index(i, j);
                for (di, dj) in [(1, 0), (0, 1)] {
                    if i + di < nx && j + dj < ny {
                        let k2 = self.grid.index(i + di, j + dj);
                        for c in 0..3 {
                            let d = (self.offsets[k][c] - self.offsets[k2][c]).abs();
                            if best.is_none_or(|b| d > b.0) {
                                best = Some((d, k, k2, c));
                            }
                        }
                    }
                }
            }
        }
        best
    }

    /// The node (ψ, θ) of index `k` (deg).
    fn node_deg(&self, k: usize) -> [f64; 2] {
        let ny = self.grid.ys().len();
        [
            self.grid.xs()[k / ny].to_degrees(),
            self.grid.ys()[k % ny].to_degrees(),
        ]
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
            .flat_map(|(k, o)| (0..3).map(move |c| (o[c].abs(), k, c)))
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
                    joint: Joint::ALL[c],
                })
            }
            _ => Ok(()),
        }
    }
}
