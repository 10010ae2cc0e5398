//! Compensation table files: the CSV table a controller loads, its JSON
//! sidecar, and the C header for an embedded controller.
//!
//! The table and sidecar types and their rules are in
//! [`crate::compensate`]; this module turns them into files and back, with
//! errors that name the file, the line and the key.

mod c_header;
mod check;

pub use c_header::{c_header, to_c_header, CHeader};
pub use check::{check_against_sidecar, check_table, RunStamp};
use check::{HEADER_RUN_ID, RUN_FILES_TAG, RUN_ID_TAG};

use super::output::{OutputError, OutputSet};
use super::sidecar::INTERPOLATION_3D;
use super::sidecar::{SidecarPhiTable, TableSidecar, PHI_INTERPOLATION};
use super::{
    format_csv, line_col, numeric_csv_from_bytes, read_bytes, read_text, write_atomic, IoError,
};
use crate::compensate::table::decimal_deg;
use crate::compensate::{CompensationTable, PhiTable};
use crate::grid::Grid2;
use crate::model::rad_to_arcsec;
use std::path::{Path, PathBuf};

/// The CSV header of a table (extra columns may follow).
pub const TABLE_COLUMNS: [&str; 5] = ["psi_deg", "theta_deg", "dpsi_deg", "dtheta_deg", "dphi_deg"];

/// The CSV header of a 3-D table (extra columns may follow).
pub const TABLE_3D_COLUMNS: [&str; 6] = [
    "psi_deg",
    "theta_deg",
    "phi_deg",
    "dpsi_deg",
    "dtheta_deg",
    "dphi_deg",
];

/// The extra CSV columns a compensation writes: the predicted residual per axis at each node.
pub const PREDICTED_COLUMNS: [&str; 3] = [
    "pred_dyaw_arcsec",
    "pred_droll_arcsec",
    "pred_dpitch_arcsec",
];

/// The table as CSV text: `psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg`, then
/// any `extra` columns (one value per node), after `#` comment lines.
///
/// ```
/// use dockcal::compensate::CompensationTable;
/// let g = dockcal::grid::Grid2::new(vec![0.0, 1f64.to_radians()], vec![0.0, 2f64.to_radians()]).unwrap();
/// let t = CompensationTable::new(g, vec![[0.0, 0.0, 0.5f64.to_radians()]; 4]).unwrap();
/// let csv = dockcal::io::table::to_csv(&t, &["# test"], &[("n", vec![1.0, 2.0, 3.0, 4.0])]);
/// assert_eq!(csv.lines().nth(1), Some("psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg,n"));
/// assert_eq!(csv.lines().nth(3), Some("0,2,0,0,0.5,2"));
/// ```
///
/// A 3-D table's header is `psi_deg,theta_deg,phi_deg,dpsi_deg,dtheta_deg,dphi_deg`, one
/// row per (ψ, θ, φ) node, φ fastest.
///
/// ```
/// use dockcal::compensate::CompensationTable;
/// let g = dockcal::grid::Grid2::new(vec![0.0, 1f64.to_radians()], vec![0.0, 2f64.to_radians()]).unwrap();
/// let t = CompensationTable::new_3d(g, vec![0.0, 5f64.to_radians()], vec![[0.0, 0.0, 0.5f64.to_radians()]; 8]).unwrap();
/// let csv = dockcal::io::table::to_csv(&t, &[], &[]);
/// assert_eq!(csv.lines().next(), Some("psi_deg,theta_deg,phi_deg,dpsi_deg,dtheta_deg,dphi_deg"));
/// assert_eq!(csv.lines().nth(2), Some("0,0,5,0,0,0.5"));
/// ```
pub fn to_csv(table: &CompensationTable, comments: &[&str], extra: &[(&str, Vec<f64>)]) -> String {
    let mut header: Vec<&str> = match table.is_3d() {
        true => TABLE_3D_COLUMNS.to_vec(),
        false => TABLE_COLUMNS.to_vec(),
    };
    header.extend(extra.iter().map(|e| e.0));
    let rows: Vec<Vec<f64>> = table
        .nodes()
        .into_iter()
        .zip(table.offsets())
        .enumerate()
        .map(|(k, ((p, t, f), o))| {
            let mut r = vec![decimal_deg(p), decimal_deg(t)];
            r.extend(f.map(decimal_deg));
            r.extend(o.iter().map(|x| x.to_degrees()));
            r.extend(extra.iter().map(|e| e.1[k]));
            r
        })
        .collect();
    format_csv(comments, &header, &rows)
}

/// Writes the table as CSV ([`to_csv`]), atomically.
pub fn write_csv(
    table: &CompensationTable,
    path: &Path,
    comments: &[&str],
    extra: &[(&str, Vec<f64>)],
) -> Result<(), IoError> {
    write_atomic(path, to_csv(table, comments, extra).as_bytes())
}

/// Reads a table from CSV and validates it: a full rectangular grid, each
/// node once, finite values. Errors name the file and line.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("t.csv");
/// std::fs::write(&p, "psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n").unwrap();
/// let e = dockcal::io::table::read_csv(&p).unwrap_err().to_string();
/// assert!(e.contains("not a full grid"), "{e}");
/// ```
pub fn read_csv(path: &Path) -> Result<CompensationTable, IoError> {
    let table = table_from_bytes(path, &read_bytes(path)?)?;
    let phi = phi_path(path);
    // A 3-D table has no φ table: a `.phi.csv` beside it is not its own.
    if super::is_stdin(path) || !phi.exists() || table.is_3d() {
        return Ok(table);
    }
    Ok(table.with_phi_table(phi_from_bytes(&phi, &read_bytes(&phi)?)?))
}

/// The φ table that goes with a table: `T.phi.csv` beside `T.csv`.
///
/// ```
/// use std::path::Path;
/// assert_eq!(dockcal::io::table::phi_path(Path::new("o/t.csv")), Path::new("o/t.phi.csv"));
/// ```
pub fn phi_path(path: &Path) -> PathBuf {
    path.with_extension("phi.csv")
}

/// The CSV header of a φ table.
pub const PHI_COLUMNS: [&str; 2] = ["phi_deg", "dphi_deg"];

/// A φ table as CSV text: `phi_deg,dphi_deg`, after `#` comment lines.
///
/// ```
/// let t = dockcal::compensate::PhiTable::new(vec![0.0, 3.5f64.to_radians()], vec![0.0, -1e-3f64.to_radians()]).unwrap();
/// let csv = dockcal::io::table::phi_to_csv(&t, &[]);
/// assert_eq!(csv, "phi_deg,dphi_deg\n0,0\n3.5,-0.001\n");
/// ```
pub fn phi_to_csv(phi: &PhiTable, comments: &[&str]) -> String {
    let rows: Vec<Vec<f64>> = phi
        .nodes()
        .iter()
        .zip(phi.values())
        .map(|(&f, &b)| vec![decimal_deg(f), b.to_degrees()])
        .collect();
    format_csv(comments, &PHI_COLUMNS, &rows)
}

/// Reads a φ table from CSV text (`path` names it in errors): increasing φ nodes,
/// finite values.
///
/// ```
/// use std::path::Path;
/// let t = dockcal::io::table::phi_from_bytes(Path::new("t.phi.csv"), b"phi_deg,dphi_deg\n0,0\n10,-0.003\n").unwrap();
/// assert_eq!(t.nodes().len(), 2);
/// let e = dockcal::io::table::phi_from_bytes(Path::new("t.phi.csv"), b"phi_deg,dphi_deg\n1,0\n0,0\n").unwrap_err();
/// assert!(e.to_string().starts_with("t.phi.csv:3:"), "{e}");
/// ```
pub fn phi_from_bytes(path: &Path, bytes: &[u8]) -> Result<PhiTable, IoError> {
    let rows = numeric_csv_from_bytes(path, bytes, &PHI_COLUMNS)?;
    let err = |line: usize, message: String| IoError::Value {
        path: path.to_path_buf(),
        line,
        key: "phi_deg".into(),
        message,
    };
    if let Some(w) = rows.windows(2).find(|w| w[1].values[0] <= w[0].values[0]) {
        return Err(err(
            w[1].line,
            format!(
                "phi {} deg after {} deg: the phi nodes must increase",
                w[1].values[0], w[0].values[0]
            ),
        ));
    }
    PhiTable::new(
        rows.iter().map(|r| r.values[0].to_radians()).collect(),
        rows.iter().map(|r| r.values[1].to_radians()).collect(),
    )
    .map_err(|e| err(rows[0].line, e.to_string()))
}

/// SHA-256 of `bytes`, as lowercase hex (FIPS 180-4, by the `sha2` crate).
///
/// ```
/// assert_eq!(dockcal::io::table::sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
/// ```
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex(&Sha256::digest(bytes))
}

/// Lower-case hex of a digest's bytes.
pub(crate) fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// [`read_csv`] of text already read (`path` names it in errors).
///
/// ```
/// let t = dockcal::io::table::table_from_bytes(std::path::Path::new("t.csv"), b"psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n1,1,0,0,0\n").unwrap();
/// assert_eq!(t.grid().len(), 4);
/// ```
pub fn table_from_bytes(path: &Path, bytes: &[u8]) -> Result<CompensationTable, IoError> {
    table_lines_from_bytes(path, bytes).map(|t| t.0)
}

/// Whether a table's CSV text is a 3-D table's: its header (the first line that is
/// neither blank nor a `#` comment) has a `phi_deg` column.
fn is_3d_csv(bytes: &[u8]) -> bool {
    String::from_utf8_lossy(bytes)
        .lines()
        .map(|l| l.trim_start_matches('\u{feff}').trim())
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .is_some_and(|h| {
            h.split(',')
                .any(|c| c.trim().trim_matches('"') == "phi_deg")
        })
}

/// The distinct values of column `k` of a table's rows, ascending: a node axis.
fn node_values(rows: &[super::CsvRow], k: usize) -> Vec<f64> {
    let mut v: Vec<f64> = rows.iter().map(|r| r.values[k]).collect();
    v.sort_by(|a, b| a.total_cmp(b));
    v.dedup();
    v
}

/// The line of the row that breaks a grid of `axes` node columns: a node moved off
/// its place adds one value to one axis (the rows are then as many as the grid
/// without it), and is the one row with that value; else the first row.
fn odd_row(rows: &[super::CsvRow], axes: usize) -> usize {
    let lens: Vec<usize> = (0..axes).map(|k| node_values(rows, k).len()).collect();
    for k in 0..axes {
        let others: usize = (0..axes).filter(|&j| j != k).map(|j| lens[j]).product();
        if lens[k] < 2 || (lens[k] - 1) * others != rows.len() {
            continue;
        }
        let mut counts = std::collections::HashMap::<u64, usize>::new();
        for r in rows {
            *counts.entry(r.values[k].to_bits()).or_default() += 1;
        }
        if let Some(r) = rows.iter().find(|r| counts[&r.values[k].to_bits()] == 1) {
            return r.line;
        }
    }
    rows[0].line
}

/// [`table_from_bytes`], with the file's line of each node (x-major).
fn table_lines_from_bytes(
    path: &Path,
    bytes: &[u8],
) -> Result<(CompensationTable, Vec<usize>), IoError> {
    if is_3d_csv(bytes) {
        return table_3d_from_bytes(path, bytes);
    }
    let rows = numeric_csv_from_bytes(path, bytes, &TABLE_COLUMNS)?;
    let err = |line: usize, key: &str, message: String| IoError::Value {
        path: path.to_path_buf(),
        line,
        key: key.to_string(),
        message,
    };
    let axis = |k: usize| node_values(&rows, k);
    let (ps, ts) = (axis(0), axis(1));
    if ps.len() * ts.len() != rows.len() || ps.len() < 2 || ts.len() < 2 {
        return Err(err(
            odd_row(&rows, 2),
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
    let mut lines = vec![0; grid.len()];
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
        lines[k] = r.line;
        offsets[k] = Some([
            r.values[2].to_radians(),
            r.values[3].to_radians(),
            r.values[4].to_radians(),
        ]);
    }
    let offsets: Vec<[f64; 3]> = offsets.into_iter().map(|o| o.unwrap_or([0.0; 3])).collect();
    let table = CompensationTable::new(grid, offsets)
        .map_err(|e| err(rows[0].line, "dpsi_deg", e.to_string()))?;
    Ok((table, lines))
}

/// A 3-D table from its CSV text, with the file's line of each node (in the order of
/// the offsets): a full (ψ, θ, φ) grid, each node once, finite values.
fn table_3d_from_bytes(
    path: &Path,
    bytes: &[u8],
) -> Result<(CompensationTable, Vec<usize>), IoError> {
    let rows = numeric_csv_from_bytes(path, bytes, &TABLE_3D_COLUMNS)?;
    let err = |line: usize, key: &str, message: String| IoError::Value {
        path: path.to_path_buf(),
        line,
        key: key.to_string(),
        message,
    };
    let axis = |k: usize| node_values(&rows, k);
    let (ps, ts, fs) = (axis(0), axis(1), axis(2));
    if ps.len() * ts.len() * fs.len() != rows.len() || ps.len() < 2 || ts.len() < 2 || fs.len() < 2
    {
        return Err(err(
            odd_row(&rows, 3),
            "psi_deg",
            format!(
                "not a full grid: {} rows for {} psi values x {} theta values x {} phi values (every psi with every theta and every phi, once each, at least 2 x 2 x 2)",
                rows.len(),
                ps.len(),
                ts.len(),
                fs.len()
            ),
        ));
    }
    let rad = |v: &[f64]| v.iter().map(|x| x.to_radians()).collect::<Vec<_>>();
    let grid =
        Grid2::new(rad(&ps), rad(&ts)).map_err(|m| err(rows[0].line, "psi_deg", m.to_string()))?;
    let nf = fs.len();
    let mut offsets = vec![None; grid.len() * nf];
    let mut lines = vec![0; grid.len() * nf];
    for r in &rows {
        let at = |a: &[f64], x: f64| a.iter().position(|&v| v == x).unwrap_or(0);
        let (i, j, l) = (
            at(&ps, r.values[0]),
            at(&ts, r.values[1]),
            at(&fs, r.values[2]),
        );
        let k = grid.index(i, j) * nf + l;
        if offsets[k].is_some() {
            return Err(err(
                r.line,
                "psi_deg",
                format!(
                    "node ({}, {}, {}) deg appears twice",
                    r.values[0], r.values[1], r.values[2]
                ),
            ));
        }
        lines[k] = r.line;
        offsets[k] = Some([3, 4, 5].map(|c| r.values[c].to_radians()));
    }
    let offsets: Vec<[f64; 3]> = offsets.into_iter().map(|o| o.unwrap_or([0.0; 3])).collect();
    let table = CompensationTable::new_3d(grid, rad(&fs), offsets)
        .map_err(|e| err(rows[0].line, "phi_deg", e.to_string()))?;
    Ok((table, lines))
}

/// Reads a sidecar. Sidecars written by earlier versions read too.
pub fn read_sidecar(path: &Path) -> Result<TableSidecar, IoError> {
    sidecar_from_text(path, &read_text(path)?)
}

/// [`read_sidecar`] of text already read (`path` names it in errors).
pub fn sidecar_from_text(path: &Path, text: &str) -> Result<TableSidecar, IoError> {
    serde_json::from_str(text).map_err(|e| {
        let off: usize = text
            .lines()
            .take(e.line().saturating_sub(1))
            .map(|l| l.len() + 1)
            .sum();
        let (line, column) = line_col(text, off + e.column().saturating_sub(1));
        IoError::Syntax {
            path: path.to_path_buf(),
            line,
            column,
            message: e.to_string(),
        }
    })
}

/// The sidecar as JSON text (pretty-printed).
pub fn sidecar_json(sidecar: &TableSidecar) -> String {
    serde_json::to_string_pretty(sidecar).expect("a sidecar serialises")
}

/// Writes a sidecar, atomically.
///
/// ```
/// use dockcal::compensate::*;
/// use dockcal::io::sidecar::{CalibrationSummary, TableSidecar};
/// use dockcal::rig::{CalibrationStatus, ParamEstimate, Parameters};
/// use dockcal::model::{ModelKind, RigParams};
/// let pr = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let s = CompensationSettings { grid_spacing_deg: 5.0, ..Default::default() };
/// let c = compensate(&rig, ModelKind::Exact, &pr.rig, &s).unwrap();
/// let b = baseline(&c, &rig, ModelKind::Exact, &pr.rig).unwrap();
/// let v = verify(&c.table, &rig, None, &pr.rig.envelope, &pr.rig.joint_range, &VerifySettings::default()).unwrap();
/// let p = ParamEstimate { fixed: false, std_arcsec: Some(0.5), value_arcsec: 1.0 };
/// let cal = CalibrationSummary { file: "cal.json".into(), model: ModelKind::Exact, parameters: Parameters::from_fn(|_| p), status: CalibrationStatus::Converged };
/// let sc = TableSidecar::new("t.csv", &c, &b, cal, &v, &pr.rig.joint_range);
/// let dir = tempfile::tempdir().unwrap();
/// dockcal::io::table::write_sidecar(&dir.path().join("t.json"), &sc).unwrap();
/// assert_eq!(dockcal::io::table::read_sidecar(&dir.path().join("t.json")).unwrap(), sc);
/// assert!(sc.check(&c.table).is_ok());
/// ```
pub fn write_sidecar(path: &Path, sidecar: &TableSidecar) -> Result<(), IoError> {
    write_atomic(path, sidecar_json(sidecar).as_bytes())
}

/// What a compensation writes: the table (CSV, with the predicted residuals
/// at the nodes), its sidecar (`.json` beside it) and optionally a C header (`.h`).
#[derive(Debug, Clone, Copy)]
pub struct TableFiles<'a> {
    /// The table to write (CSV).
    pub path: &'a Path,
    /// The command that made it, for the files' comments.
    pub made_by: &'a str,
    /// The calibration file it came from.
    pub calibration: &'a Path,
    /// Whether to write the C header too.
    pub c_header: bool,
}

impl TableFiles<'_> {
    /// The files, in the order they are renamed into place: the sidecar, the
    /// C header (if asked), the φ table (written when the table has one), and
    /// the table last, so that a table is never newer than its companions.
    ///
    /// ```
    /// use std::path::Path;
    /// let f = dockcal::io::table::TableFiles { path: Path::new("o/t.csv"), made_by: "", calibration: Path::new("c.json"), c_header: true };
    /// assert_eq!(f.paths(), [Path::new("o/t.json"), Path::new("o/t.h"), Path::new("o/t.phi.csv"), Path::new("o/t.csv")]);
    /// ```
    pub fn paths(&self) -> Vec<PathBuf> {
        let mut v = vec![self.path.with_extension("json")];
        if self.c_header {
            v.push(self.path.with_extension("h"));
        }
        v.push(phi_path(self.path));
        v.push(self.path.to_path_buf());
        v
    }

    /// Declares every file in `set` ([`OutputSet::declare`]): before any work,
    /// so that a target that cannot be written (`--out t.json`, whose sidecar
    /// would be the table itself; a folder named `t.json`) is refused at once.
    ///
    /// ```
    /// use std::path::Path;
    /// let f = dockcal::io::table::TableFiles { path: Path::new("t.json"), made_by: "", calibration: Path::new("c.json"), c_header: false };
    /// let e = f.declare(&mut dockcal::io::output::OutputSet::new()).unwrap_err();
    /// assert!(e.to_string().contains("twice"), "{e}");
    /// ```
    pub fn declare(&self, set: &mut OutputSet) -> Result<(), OutputError> {
        self.paths().iter().try_for_each(|p| set.declare(p))
    }

    /// Stages the table, its sidecar and (if asked) the C header in `set`,
    /// all three carrying the set's run id. `predicted` holds the residual
    /// [γ, α, β] (rad) at each node.
    pub fn stage(
        &self,
        set: &mut OutputSet,
        table: &CompensationTable,
        predicted: &[[f64; 3]],
        sidecar: &TableSidecar,
    ) -> Result<(), OutputError> {
        let run_id = set.run_id().to_string();
        let extra: Vec<(&str, Vec<f64>)> = PREDICTED_COLUMNS
            .iter()
            .enumerate()
            .map(|(a, n)| (*n, predicted.iter().map(|e| rad_to_arcsec(e[a])).collect()))
            .collect();
        let mut companions = vec!["json"];
        if self.c_header {
            companions.push("h");
        }
        let phi_file = phi_path(self.path);
        let phi_name = phi_file
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned());
        if table.is_3d() {
            return self.stage_3d(set, table, &extra, sidecar, companions);
        }
        let phi_csv = table.phi_table().map(|p| {
            let head = [
                format!("# dockcal phi table of {}", self.path.display()),
                format!("{RUN_ID_TAG} {run_id}"),
                format!("# {PHI_INTERPOLATION}"),
            ];
            phi_to_csv(p, &head.iter().map(String::as_str).collect::<Vec<_>>())
        });
        if phi_csv.is_some() {
            companions.push("phi");
        }
        let comments = [
            format!("# dockcal compensation table, made by: dockcal {}", self.made_by),
            format!("{RUN_ID_TAG} {run_id}"),
            format!("{RUN_FILES_TAG} {}", companions.join(",")),
            "# command = desired + offset; offsets interpolated bilinearly in (psi, theta), clamped at the grid's edges".to_string(),
            format!("# the commanded phi is phi + dphi_deg here + dphi(phi) from {phi_name} (linear in phi): under the model yaw and roll do not depend on phi and pitch only shifts with it"),
            format!("# calibration: {}", self.calibration.display()),
        ];
        let c: Vec<&str> = comments.iter().map(String::as_str).collect();
        let mut sidecar = sidecar.clone();
        sidecar.run_id = Some(run_id.clone());
        sidecar.phi_table = match (&phi_csv, table.phi_table()) {
            (Some(text), Some(p)) => Some(SidecarPhiTable {
                file: phi_name.clone(),
                sha256: sha256_hex(text.as_bytes()),
                interpolation: PHI_INTERPOLATION.into(),
                phi_deg: p.nodes().iter().map(|&f| decimal_deg(f)).collect(),
            }),
            _ => None,
        };
        set.stage(
            &self.path.with_extension("json"),
            sidecar_json(&sidecar).into_bytes(),
        )?;
        if self.c_header {
            set.stage(
                &self.path.with_extension("h"),
                self.header(table, &run_id).into_bytes(),
            )?;
        }
        if let Some(text) = phi_csv {
            set.stage(&phi_file, text.into_bytes())?;
        }
        set.stage(self.path, to_csv(table, &c, &extra).into_bytes())
    }

    /// [`TableFiles::stage`] of a 3-D table: no φ table.
    fn stage_3d(
        &self,
        set: &mut OutputSet,
        table: &CompensationTable,
        extra: &[(&str, Vec<f64>)],
        sidecar: &TableSidecar,
        companions: Vec<&str>,
    ) -> Result<(), OutputError> {
        let run_id = set.run_id().to_string();
        let comments = [
            format!("# dockcal compensation table (3-D), made by: dockcal {}", self.made_by),
            format!("{RUN_ID_TAG} {run_id}"),
            format!("{RUN_FILES_TAG} {}", companions.join(",")),
            format!("# command = desired + offset; offsets {INTERPOLATION_3D}"),
            "# phi is a grid axis: the instrument's mounting (reference = \"instrument\") makes yaw and roll depend on phi; there is no phi table".to_string(),
            format!("# calibration: {}", self.calibration.display()),
        ];
        let c: Vec<&str> = comments.iter().map(String::as_str).collect();
        let mut sidecar = sidecar.clone();
        sidecar.run_id = Some(run_id.clone());
        sidecar.phi_table = None;
        set.stage(
            &self.path.with_extension("json"),
            sidecar_json(&sidecar).into_bytes(),
        )?;
        if self.c_header {
            set.stage(
                &self.path.with_extension("h"),
                self.header(table, &run_id).into_bytes(),
            )?;
        }
        set.stage(self.path, to_csv(table, &c, extra).into_bytes())
    }

    /// The C header, carrying the run id.
    fn header(&self, table: &CompensationTable, run_id: &str) -> String {
        let comment = format!("Made by: dockcal {}", self.made_by);
        c_header(
            table,
            &CHeader {
                comment: &comment,
                run_id: Some(run_id),
            },
        )
    }

    /// Writes the table, its sidecar and (if asked) the C header as one set,
    /// all or none ([`TableFiles::stage`], then [`OutputSet::commit`]).
    pub fn write(
        &self,
        table: &CompensationTable,
        predicted: &[[f64; 3]],
        sidecar: &TableSidecar,
    ) -> Result<(), IoError> {
        let mut set = OutputSet::new();
        self.declare(&mut set)?;
        self.stage(&mut set, table, predicted, sidecar)?;
        set.commit()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_matches_the_fips_examples() {
        // FIPS 180-4 / NIST CSRC example values, independent of this code.
        assert_eq!(
            sha256_hex(b""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
        assert_eq!(
            sha256_hex(b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"
        );
        let million = vec![b'a'; 1_000_000];
        assert_eq!(
            sha256_hex(&million),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"
        );
    }
}
