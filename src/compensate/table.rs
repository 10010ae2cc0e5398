//! The compensation table a rig controller loads: offsets on a full
//! rectangular grid of (ψ, θ) nodes, applied as `command = desired + offset`
//! with bilinear interpolation.
//!
//! Under the model the yaw γ and roll α of the rig do not depend on φ, and
//! the pitch β only shifts with it (β = φ + Δφ + β̄(ψ, θ)). So the φ offsets
//! are tabulated on the same (ψ, θ) nodes: a φ axis would add nothing. The
//! table records its axes by name so that a third axis can be added without
//! changing the file's shape for existing readers.

use crate::grid::Grid2;
use crate::io::{format_csv, line_col, read_numeric_csv, write_atomic, IoError};
use crate::model::JointAngles;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The CSV header of a table (extra columns may follow).
pub const TABLE_COLUMNS: [&str; 5] = ["psi_deg", "theta_deg", "dpsi_deg", "dtheta_deg", "dphi_deg"];

/// Offsets over a grid of (ψ, θ) nodes (rad).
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
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct CompensationTable {
    /// The nodes (ψ, θ) (rad).
    pub grid: Grid2,
    /// Offsets (dψ, dθ, dφ) at each node, x-major (rad).
    pub offsets: Vec<[f64; 3]>,
}

/// Limits a table must respect.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TableLimits {
    /// Largest |offset| on any joint (rad).
    pub offset_limit: f64,
}

impl CompensationTable {
    /// A table over `grid`; `offsets` must have one finite entry per node.
    pub fn new(grid: Grid2, offsets: Vec<[f64; 3]>) -> Result<Self, String> {
        if offsets.len() != grid.len() {
            return Err(format!(
                "{} offsets for {} nodes",
                offsets.len(),
                grid.len()
            ));
        }
        if let Some(k) = offsets
            .iter()
            .position(|o| o.iter().any(|v| !v.is_finite()))
        {
            return Err(format!("offset at node {k} is not finite"));
        }
        Ok(Self { grid, offsets })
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
    pub fn check_limits(&self, limits: &TableLimits) -> Result<(), String> {
        let m = self.max_abs_offset();
        if m > limits.offset_limit * (1.0 + 1e-9) + 1e-15 {
            return Err(format!(
                "an offset of {:.6} deg exceeds the limit {:.6} deg",
                m.to_degrees(),
                limits.offset_limit.to_degrees()
            ));
        }
        Ok(())
    }

    /// The table as CSV text: `psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg`, then
    /// any `extra` columns (one value per node), after `#` comment lines.
    pub fn to_csv(&self, comments: &[&str], extra: &[(&str, Vec<f64>)]) -> String {
        let mut header: Vec<&str> = TABLE_COLUMNS.to_vec();
        header.extend(extra.iter().map(|e| e.0));
        let rows: Vec<Vec<f64>> = self
            .grid
            .nodes()
            .zip(&self.offsets)
            .enumerate()
            .map(|(k, ((p, t), o))| {
                let mut r = vec![
                    p.to_degrees(),
                    t.to_degrees(),
                    o[0].to_degrees(),
                    o[1].to_degrees(),
                    o[2].to_degrees(),
                ];
                r.extend(extra.iter().map(|e| e.1[k]));
                r
            })
            .collect();
        format_csv(comments, &header, &rows)
    }

    /// Writes the table as CSV, atomically.
    pub fn write_csv(
        &self,
        path: &Path,
        comments: &[&str],
        extra: &[(&str, Vec<f64>)],
    ) -> Result<(), IoError> {
        write_atomic(path, self.to_csv(comments, extra).as_bytes())
    }

    /// Reads a table from CSV and validates it: a full rectangular grid, each
    /// node once, finite values. Errors name the file and line.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let p = dir.path().join("t.csv");
    /// std::fs::write(&p, "psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n").unwrap();
    /// let e = dockcal::compensate::CompensationTable::read_csv(&p).unwrap_err().to_string();
    /// assert!(e.contains("not a full grid"), "{e}");
    /// ```
    pub fn read_csv(path: &Path) -> Result<Self, IoError> {
        let rows = read_numeric_csv(path, &TABLE_COLUMNS)?;
        let err = |line: usize, key: &str, message: String| IoError::Value {
            path: path.to_path_buf(),
            line,
            key: key.to_string(),
            message,
        };
        let axis = |k: usize| {
            let mut v: Vec<f64> = rows.iter().map(|r| r.values[k]).collect();
            v.sort_by(|a, b| a.total_cmp(b));
            v.dedup();
            v
        };
        let (ps, ts) = (axis(0), axis(1));
        if ps.len() * ts.len() != rows.len() || ps.len() < 2 || ts.len() < 2 {
            return Err(err(
                rows[0].line,
                "psi_deg",
                format!(
                    "not a full grid: {} rows for {} psi values x {} theta values (every psi with every theta, once each, at least 2 x 2)",
                    rows.len(),
                    ps.len(),
                    ts.len()
                ),
            ));
        }
        let grid = Grid2::new(
            ps.iter().map(|v| v.to_radians()).collect(),
            ts.iter().map(|v| v.to_radians()).collect(),
        )
        .map_err(|m| err(rows[0].line, "psi_deg", m.to_string()))?;
        let mut offsets = vec![None; grid.len()];
        for r in &rows {
            let i = ps.iter().position(|&v| v == r.values[0]).unwrap_or(0);
            let j = ts.iter().position(|&v| v == r.values[1]).unwrap_or(0);
            let k = grid.index(i, j);
            if offsets[k].is_some() {
                return Err(err(
                    r.line,
                    "psi_deg",
                    format!("node ({}, {}) deg appears twice", r.values[0], r.values[1]),
                ));
            }
            offsets[k] = Some([
                r.values[2].to_radians(),
                r.values[3].to_radians(),
                r.values[4].to_radians(),
            ]);
        }
        let offsets: Vec<[f64; 3]> = offsets.into_iter().map(|o| o.unwrap_or([0.0; 3])).collect();
        Ok(Self { grid, offsets })
    }

    /// The table as a C header for an embedded controller: the node axes, the
    /// offsets, and an inline bilinear interpolation `dockcal_offset_deg`.
    ///
    /// ```
    /// use dockcal::compensate::CompensationTable;
    /// let t = CompensationTable::zero(dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap());
    /// let h = t.to_c_header("example");
    /// assert!(h.contains("#define DOCKCAL_N_PSI 2") && h.contains("dockcal_offset_deg"));
    /// ```
    pub fn to_c_header(&self, comment: &str) -> String {
        use std::fmt::Write;
        let (nx, ny) = (self.grid.xs().len(), self.grid.ys().len());
        let mut s = String::new();
        let _ = writeln!(s, "/* dockcal compensation table. {comment}");
        let _ = writeln!(
            s,
            " * command = desired + offset; offsets interpolated bilinearly in (psi, theta),"
        );
        let _ = writeln!(
            s,
            " * clamped at the grid's edges. All angles in degrees. */"
        );
        let _ = writeln!(s, "#ifndef DOCKCAL_TABLE_H\n#define DOCKCAL_TABLE_H\n");
        let _ = writeln!(
            s,
            "#define DOCKCAL_N_PSI {nx}\n#define DOCKCAL_N_THETA {ny}\n"
        );
        let arr = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{:.17e}", x.to_degrees()))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            s,
            "static const double dockcal_psi_deg[DOCKCAL_N_PSI] = {{{}}};",
            arr(&self.grid.xs())
        );
        let _ = writeln!(
            s,
            "static const double dockcal_theta_deg[DOCKCAL_N_THETA] = {{{}}};",
            arr(&self.grid.ys())
        );
        let _ = writeln!(s, "/* [psi][theta][dpsi, dtheta, dphi] */");
        let _ = writeln!(
            s,
            "static const double dockcal_offset_table_deg[DOCKCAL_N_PSI][DOCKCAL_N_THETA][3] = {{"
        );
        for i in 0..nx {
            let _ = write!(s, "  {{");
            for j in 0..ny {
                let _ = write!(
                    s,
                    "{{{}}}{}",
                    arr(&self.offsets[self.grid.index(i, j)]),
                    if j + 1 < ny { ", " } else { "" }
                );
            }
            let _ = writeln!(s, "}}{}", if i + 1 < nx { "," } else { "" });
        }
        let _ = writeln!(s, "}};\n");
        s.push_str(C_INTERP);
        let _ = writeln!(s, "\n#endif /* DOCKCAL_TABLE_H */");
        s
    }
}

const C_INTERP: &str = r#"static inline int dockcal_cell_(const double *a, int n, double x, double *t) {
  int i = 0;
  while (i < n - 2 && x >= a[i + 1]) i++;
  *t = (x - a[i]) / (a[i + 1] - a[i]);
  if (*t < 0.0) *t = 0.0;
  if (*t > 1.0) *t = 1.0;
  return i;
}

/* The offsets (deg) for a desired setpoint (deg): out = {dpsi, dtheta, dphi}. */
static inline void dockcal_offset_deg(double psi_deg, double theta_deg, double out[3]) {
  double tx, ty;
  int i = dockcal_cell_(dockcal_psi_deg, DOCKCAL_N_PSI, psi_deg, &tx);
  int j = dockcal_cell_(dockcal_theta_deg, DOCKCAL_N_THETA, theta_deg, &ty);
  for (int c = 0; c < 3; c++) {
    out[c] = (1.0 - tx) * (1.0 - ty) * dockcal_offset_table_deg[i][j][c]
           + tx * (1.0 - ty) * dockcal_offset_table_deg[i + 1][j][c]
           + (1.0 - tx) * ty * dockcal_offset_table_deg[i][j + 1][c]
           + tx * ty * dockcal_offset_table_deg[i + 1][j + 1][c];
  }
}
"#;

/// The JSON sidecar of a table: what a controller engineer needs to load it safely.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableSidecar {
    /// The CSV file it describes.
    pub table: String,
    /// Node axes.
    pub grid: SidecarGrid,
    /// Units of every column.
    pub units: std::collections::BTreeMap<String, String>,
    /// How offsets between nodes are found.
    pub interpolation: String,
    /// How an offset is applied.
    pub sign_convention: String,
    /// Why φ is not a grid axis.
    pub phi: String,
    /// Limits the table was built within.
    pub limits: SidecarLimits,
    /// The calibration it came from.
    pub calibration: serde_json::Value,
    /// Solver status and figures.
    pub solver: serde_json::Value,
    /// Verified bounds.
    pub verified: serde_json::Value,
}

/// Node axes of a table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SidecarGrid {
    /// Axis names in order, outermost first.
    pub axes: Vec<String>,
    /// ψ nodes (deg).
    pub psi_deg: Vec<f64>,
    /// θ nodes (deg).
    pub theta_deg: Vec<f64>,
}

/// Limits recorded in the sidecar.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SidecarLimits {
    /// Largest |offset| (deg).
    pub offset_limit_deg: f64,
    /// Largest neighbour difference (deg).
    pub smoothness_limit_deg: f64,
    /// Joint range ψ (deg).
    pub joint_range_psi_deg: [f64; 2],
    /// Joint range θ (deg).
    pub joint_range_theta_deg: [f64; 2],
    /// Joint range φ (deg).
    pub joint_range_phi_deg: [f64; 2],
}

impl TableSidecar {
    /// Reads a sidecar.
    pub fn read(path: &Path) -> Result<Self, IoError> {
        let text = std::fs::read_to_string(path).map_err(|source| IoError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| {
            let off: usize = text
                .lines()
                .take(e.line().saturating_sub(1))
                .map(|l| l.len() + 1)
                .sum();
            let (line, column) = line_col(&text, off + e.column().saturating_sub(1));
            IoError::Syntax {
                path: path.to_path_buf(),
                line,
                column,
                message: e.to_string(),
            }
        })
    }
}

/// Reads a table and checks it against its sidecar when one sits beside it
/// (`T.json` for `T.csv`): same grid, offsets within the recorded limits.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("t.csv");
/// std::fs::write(&p, "psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n1,1,0.001,0,0\n").unwrap();
/// let (t, sidecar) = dockcal::compensate::check_table(&p).unwrap();
/// assert!(sidecar.is_none() && (t.max_abs_offset().to_degrees() - 0.001).abs() < 1e-12);
/// ```
pub fn check_table(path: &Path) -> Result<(CompensationTable, Option<TableSidecar>), IoError> {
    let table = CompensationTable::read_csv(path)?;
    let side_path = path.with_extension("json");
    let sidecar = if side_path.exists() {
        Some(TableSidecar::read(&side_path)?)
    } else {
        None
    };
    if let Some(sc) = &sidecar {
        let verr = |key: &str, message: String| IoError::Value {
            path: side_path.clone(),
            line: 0,
            key: key.into(),
            message,
        };
        let same = |a: &[f64], b: &[f64]| {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| (x.to_degrees() - y).abs() < 1e-9)
        };
        if !same(&table.grid.xs(), &sc.grid.psi_deg) || !same(&table.grid.ys(), &sc.grid.theta_deg)
        {
            return Err(verr(
                "grid",
                format!("the sidecar's grid does not match {}", path.display()),
            ));
        }
        let lim = TableLimits {
            offset_limit: sc.limits.offset_limit_deg.to_radians(),
        };
        table
            .check_limits(&lim)
            .map_err(|m| verr("limits.offset_limit_deg", m))?;
        let step = table.max_step();
        if step > sc.limits.smoothness_limit_deg.to_radians() * (1.0 + 1e-6) + 1e-12 {
            return Err(verr(
                "limits.smoothness_limit_deg",
                format!(
                    "neighbouring offsets differ by {:.6} deg, beyond the limit {:.6} deg",
                    step.to_degrees(),
                    sc.limits.smoothness_limit_deg
                ),
            ));
        }
        let jr = [
            sc.limits.joint_range_psi_deg,
            sc.limits.joint_range_theta_deg,
        ];
        for ((p, t), o) in table.grid.nodes().zip(&table.offsets) {
            for (k, (x, r)) in [(p + o[0], jr[0]), (t + o[1], jr[1])].iter().enumerate() {
                let d = x.to_degrees();
                if d < r[0] - 1e-9 || d > r[1] + 1e-9 {
                    return Err(verr(
                        "limits",
                        format!(
                            "the command {d:.6} deg at node ({:.4}, {:.4}) deg leaves the {} joint range [{}, {}] deg",
                            p.to_degrees(),
                            t.to_degrees(),
                            ["psi", "theta"][k],
                            r[0],
                            r[1]
                        ),
                    ));
                }
            }
        }
    }
    Ok((table, sidecar))
}
