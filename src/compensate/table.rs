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
use crate::model::JointAngles;
use serde::{Deserialize, Serialize};

/// The CSV header of a table (extra columns may follow).
pub const TABLE_COLUMNS: [&str; 5] = ["psi_deg", "theta_deg", "dpsi_deg", "dtheta_deg", "dphi_deg"];

/// The extra CSV columns a compensation writes: the predicted residual per axis at each node.
pub const PREDICTED_COLUMNS: [&str; 3] = [
    "pred_dyaw_arcsec",
    "pred_droll_arcsec",
    "pred_dpitch_arcsec",
];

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
        let (nx, ny) = (self.grid.xs().len(), self.grid.ys().len());
        let mut m = 0.0f64;
        for i in 0..nx {
            for j in 0..ny {
                let k = self.grid.index(i, j);
                for (di, dj) in [(1, 0), (0, 1)] {
                    if i + di < nx && j + dj < ny {
                        let k2 = self.grid.index(i + di, j + dj);
                        for c in 0..3 {
                            m = m.max((self.offsets[k][c] - self.offsets[k2][c]).abs());
                        }
                    }
                }
            }
        }
        m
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
        let m = self.max_abs_offset();
        if m > limits.offset_limit * (1.0 + 1e-9) + 1e-15 {
            return Err(CompensateError::OffsetLimit {
                offset_deg: m.to_degrees(),
                limit_deg: limits.offset_limit.to_degrees(),
            });
        }
        Ok(())
    }
}
