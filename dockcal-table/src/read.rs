//! The CSV set dockcal writes, read by hand (feature `std`): `TABLE.csv` (a (ψ, θ) table,
//! `psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg`, or a 3-D table with a `phi_deg`
//! column too) and, beside a (ψ, θ) table, its φ table `TABLE.phi.csv`
//! (`phi_deg,dphi_deg`). `#` lines and blank lines are skipped; columns are found by
//! name; extra columns (the predicted residuals) are ignored.

use crate::{PhiTable, PlanarTable, Table, TableError, VolumeTable};
use std::fmt;
use std::path::Path;
use std::string::{String, ToString};
use std::vec::Vec;
use std::{format, vec};

/// The columns of a (ψ, θ) table.
const PLANAR: [&str; 5] = ["psi_deg", "theta_deg", "dpsi_deg", "dtheta_deg", "dphi_deg"];
/// The columns of a 3-D table.
const VOLUME: [&str; 6] = [
    "psi_deg",
    "theta_deg",
    "phi_deg",
    "dpsi_deg",
    "dtheta_deg",
    "dphi_deg",
];
/// The columns of a φ table.
const PHI: [&str; 2] = ["phi_deg", "dphi_deg"];

/// Why a file of the set cannot be read: the file, and where the syntax is at fault.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ReadError {
    /// The file cannot be read.
    Io {
        /// The file.
        path: String,
        /// The system's reason.
        message: String,
    },
    /// The file's text is not a table: at a line and column (1-based).
    Syntax {
        /// The file.
        path: String,
        /// The line.
        line: usize,
        /// The column (characters).
        column: usize,
        /// What was found and what was expected.
        message: String,
    },
}

impl fmt::Display for ReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { path, message } => write!(f, "{path}: {message}"),
            Self::Syntax {
                path,
                line,
                column,
                message,
            } => write!(f, "{path}:{line}:{column}: {message}"),
        }
    }
}

impl std::error::Error for ReadError {}

/// A CSV file's rows of the wanted columns, each with its line.
struct Rows {
    values: Vec<(usize, Vec<f64>)>,
    header_line: usize,
}

/// The data lines of a text (1-based line, text): `#` and blank lines skipped.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.trim_start_matches('\u{feff}')
        .split('\n')
        .enumerate()
        .map(|(k, l)| (k + 1, l.strip_suffix('\r').unwrap_or(l)))
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
}

/// The 1-based character column of each field of a line, with the field.
fn fields(line: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut col = 1;
    for f in line.split(',') {
        out.push((col, f));
        col += f.chars().count() + 1;
    }
    out
}

/// Reads the `columns` of a CSV text (any order, found by name in its header).
fn read_rows(path: &str, text: &str, columns: &[&str]) -> Result<Rows, ReadError> {
    let err = |line: usize, column: usize, message: String| ReadError::Syntax {
        path: path.to_string(),
        line,
        column,
        message,
    };
    let mut lines = data_lines(text);
    let Some((header_line, header)) = lines.next() else {
        return Err(err(
            1,
            1,
            "the file is empty (expected a header row)".into(),
        ));
    };
    let names: Vec<String> = fields(header)
        .iter()
        .map(|(_, f)| f.trim().trim_matches('"').to_string())
        .collect();
    let mut idx = Vec::with_capacity(columns.len());
    for c in columns {
        match names.iter().position(|n| n == c) {
            Some(k) => idx.push(k),
            None => {
                return Err(err(
                    header_line,
                    1,
                    format!(
                        "no column `{c}` (expected the header {})",
                        columns.join(",")
                    ),
                ))
            }
        }
    }
    let mut values = Vec::new();
    for (line, l) in lines {
        let f = fields(l);
        if f.len() != names.len() {
            return Err(err(
                line,
                1,
                format!("{} fields, the header has {}", f.len(), names.len()),
            ));
        }
        let mut row = Vec::with_capacity(idx.len());
        for (&k, c) in idx.iter().zip(columns) {
            let (col, s) = f[k];
            match s.trim().parse::<f64>() {
                Ok(v) if v.is_finite() => row.push(v),
                _ => {
                    return Err(err(
                        line,
                        col,
                        format!("`{}` in column {c} (expected a finite number)", s.trim()),
                    ))
                }
            }
        }
        values.push((line, row));
    }
    if values.is_empty() {
        return Err(err(
            header_line,
            1,
            "the table has a header but no rows".into(),
        ));
    }
    Ok(Rows {
        values,
        header_line,
    })
}

/// The distinct values of column `k`, ascending: a node axis (deg).
fn axis(rows: &Rows, k: usize) -> Vec<f64> {
    let mut v: Vec<f64> = rows.values.iter().map(|r| r.1[k]).collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

/// Whether a table's header (its first data line) has a `phi_deg` column.
fn is_3d(text: &str) -> bool {
    data_lines(text).next().is_some_and(|(_, h)| {
        h.split(',')
            .any(|c| c.trim().trim_matches('"') == "phi_deg")
    })
}

/// A compensation table read from dockcal's CSV set, owning its nodes and offsets
/// (rad); [`TableSet::table`] is the table to evaluate.
///
/// ```
/// let csv = "# a table\npsi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n0,0,0.001,0,0\n0,10,0.001,0,0\n10,0,0.001,0,0\n10,10,0.001,0,0\n";
/// let phi = "phi_deg,dphi_deg\n0,0\n10,0.002\n";
/// let s = dockcal_table::TableSet::from_text("t.csv", csv, Some(("t.phi.csv", phi))).unwrap();
/// let c = s.table().command_deg([5.0, 5.0, 5.0]);
/// assert!((c[0] - 5.001).abs() < 1e-12 && (c[2] - 5.001).abs() < 1e-12);
/// let e = dockcal_table::TableSet::from_text("t.csv", "psi_deg,theta_deg\n1,2\n", None).unwrap_err();
/// assert_eq!(e.to_string(), "t.csv:1:1: no column `dpsi_deg` (expected the header psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg)");
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct TableSet {
    psi: Vec<f64>,
    theta: Vec<f64>,
    /// The φ nodes of a 3-D table.
    phi: Option<Vec<f64>>,
    offsets: Vec<[f64; 3]>,
    /// The φ table of a (ψ, θ) table: nodes and values.
    phi_table: Option<(Vec<f64>, Vec<f64>)>,
}

impl TableSet {
    /// Reads `TABLE.csv` and, for a (ψ, θ) table, its φ table `TABLE.phi.csv` when that
    /// file is there (as dockcal reads the set).
    pub fn read(path: impl AsRef<Path>) -> Result<Self, ReadError> {
        let path = path.as_ref();
        let table = read_text(path)?;
        let phi_path = path.with_extension("phi.csv");
        let phi = if !is_3d(&table) && phi_path.exists() {
            Some(read_text(&phi_path)?)
        } else {
            None
        };
        let phi_name = phi_path.display().to_string();
        Self::from_text(
            &path.display().to_string(),
            &table,
            phi.as_deref().map(|t| (phi_name.as_str(), t)),
        )
    }

    /// The set from the table's CSV text and, optionally, its φ table's (`(name, text)`);
    /// the names name the files in errors. A 3-D table takes no φ table.
    pub fn from_text(
        table_name: &str,
        table: &str,
        phi: Option<(&str, &str)>,
    ) -> Result<Self, ReadError> {
        let mut set = if is_3d(table) {
            volume(table_name, table)?
        } else {
            planar(table_name, table)?
        };
        if let (Some((name, text)), None) = (phi, &set.phi) {
            set.phi_table = Some(phi_table(name, text)?);
        }
        Ok(set)
    }

    /// The table to evaluate.
    pub fn table(&self) -> Table<'_> {
        let fail = "TableSet holds a checked table";
        match &self.phi {
            Some(f) => Table::Volume(
                VolumeTable::new(&self.psi, &self.theta, f, &self.offsets).expect(fail),
            ),
            None => {
                let p = self
                    .phi_table
                    .as_ref()
                    .map(|(f, d)| PhiTable::new(f, d).expect(fail));
                Table::Planar(
                    PlanarTable::new(&self.psi, &self.theta, &self.offsets, p).expect(fail),
                )
            }
        }
    }
}

fn read_text(path: &Path) -> Result<String, ReadError> {
    let io = |message: String| ReadError::Io {
        path: path.display().to_string(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| io(e.to_string()))?;
    String::from_utf8(bytes).map_err(|e| {
        io(format!(
            "not UTF-8 text (byte {} is not), expected a CSV table",
            e.utf8_error().valid_up_to()
        ))
    })
}

/// A syntax error at the header of `rows`.
fn at_header(path: &str, rows: &Rows, e: impl fmt::Display) -> ReadError {
    ReadError::Syntax {
        path: path.to_string(),
        line: rows.header_line,
        column: 1,
        message: e.to_string(),
    }
}

/// Places each row's offsets at its node of the full grid `axes` (deg), checking that
/// every node is there once.
fn place(
    path: &str,
    rows: &Rows,
    axes: &[Vec<f64>],
    first_offset: usize,
) -> Result<Vec<[f64; 3]>, ReadError> {
    let nodes: usize = axes.iter().map(Vec::len).product();
    let names = ["psi", "theta", "phi"];
    if nodes != rows.values.len() || axes.iter().any(|a| a.len() < 2) {
        let counts: Vec<String> = axes
            .iter()
            .zip(names)
            .map(|(a, n)| format!("{} {n} values", a.len()))
            .collect();
        return Err(at_header(
            path,
            rows,
            format!(
                "not a full grid: {} rows for {} (every node once, at least 2 per axis)",
                rows.values.len(),
                counts.join(" x ")
            ),
        ));
    }
    let mut offsets: Vec<Option<[f64; 3]>> = vec![None; nodes];
    for (line, r) in &rows.values {
        let k = axes.iter().enumerate().fold(0, |k, (a, nodes)| {
            k * nodes.len() + nodes.iter().position(|&v| v == r[a]).unwrap_or(0)
        });
        if offsets[k].is_some() {
            return Err(ReadError::Syntax {
                path: path.to_string(),
                line: *line,
                column: 1,
                message: format!("node ({}) deg appears twice", node_text(&r[..axes.len()])),
            });
        }
        let o = &r[first_offset..];
        offsets[k] = Some([o[0], o[1], o[2]].map(f64::to_radians));
    }
    Ok(offsets.into_iter().map(|o| o.unwrap_or([0.0; 3])).collect())
}

/// A node's coordinates (deg) as `0, 2.5`.
fn node_text(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
    parts.join(", ")
}

fn rad(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| x.to_radians()).collect()
}

fn planar(path: &str, text: &str) -> Result<TableSet, ReadError> {
    let rows = read_rows(path, text, &PLANAR)?;
    let axes = [axis(&rows, 0), axis(&rows, 1)];
    let offsets = place(path, &rows, &axes, 2)?;
    let set = TableSet {
        psi: rad(&axes[0]),
        theta: rad(&axes[1]),
        phi: None,
        offsets,
        phi_table: None,
    };
    PlanarTable::new(&set.psi, &set.theta, &set.offsets, None)
        .map_err(|e| at_header(path, &rows, e))?;
    Ok(set)
}

fn volume(path: &str, text: &str) -> Result<TableSet, ReadError> {
    let rows = read_rows(path, text, &VOLUME)?;
    let axes = [axis(&rows, 0), axis(&rows, 1), axis(&rows, 2)];
    let offsets = place(path, &rows, &axes, 3)?;
    let set = TableSet {
        psi: rad(&axes[0]),
        theta: rad(&axes[1]),
        phi: Some(rad(&axes[2])),
        offsets,
        phi_table: None,
    };
    let phi = set.phi.as_deref().unwrap_or_default();
    VolumeTable::new(&set.psi, &set.theta, phi, &set.offsets)
        .map_err(|e| at_header(path, &rows, e))?;
    Ok(set)
}

fn phi_table(path: &str, text: &str) -> Result<(Vec<f64>, Vec<f64>), ReadError> {
    let rows = read_rows(path, text, &PHI)?;
    if let Some(w) = rows.values.windows(2).find(|w| w[1].1[0] <= w[0].1[0]) {
        return Err(ReadError::Syntax {
            path: path.to_string(),
            line: w[1].0,
            column: 1,
            message: format!(
                "phi {} deg after {} deg: the phi nodes must increase",
                w[1].1[0], w[0].1[0]
            ),
        });
    }
    let (f, d): (Vec<f64>, Vec<f64>) = rows
        .values
        .iter()
        .map(|r| (r.1[0].to_radians(), r.1[1].to_radians()))
        .unzip();
    PhiTable::new(&f, &d).map_err(|e: TableError| at_header(path, &rows, e))?;
    Ok((f, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: &str = "psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg,extra\n0,0,1,0,0,9\n0,1,1,0,0,9\n1,0,1,0,0,9\n1,1,1,0,0,9\n";

    #[test]
    fn errors_name_the_line_and_column() {
        let bad = T.replace("1,0,1,0,0,9", "1,0,x,0,0,9");
        let e = TableSet::from_text("t.csv", &bad, None).unwrap_err();
        assert_eq!(
            e.to_string(),
            "t.csv:4:5: `x` in column dpsi_deg (expected a finite number)"
        );
        let short = T.replace("0,1,1,0,0,9", "0,1,1,0,0");
        let e = TableSet::from_text("t.csv", &short, None).unwrap_err();
        assert_eq!(e.to_string(), "t.csv:3:1: 5 fields, the header has 6");
        let twice = T.replace("1,1,1,0,0,9", "0,0,1,0,0,9");
        let e = TableSet::from_text("t.csv", &twice, None).unwrap_err();
        assert_eq!(e.to_string(), "t.csv:5:1: node (0, 0) deg appears twice");
        let e = TableSet::from_text("t.csv", &T.replace("1,1,1,0,0,9", "2,1,1,0,0,9"), None)
            .unwrap_err();
        assert!(
            e.to_string().starts_with(
                "t.csv:1:1: not a full grid: 4 rows for 3 psi values x 2 theta values"
            ),
            "{e}"
        );
        let phi = "phi_deg,dphi_deg\n1,0\n0,0\n";
        let e = TableSet::from_text("t.csv", T, Some(("t.phi.csv", phi))).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("t.phi.csv:3:1: phi 0 deg after 1 deg"),
            "{e}"
        );
        assert!(TableSet::from_text("t.csv", "# only a comment\n", None).is_err());
    }

    #[test]
    fn comments_crlf_and_column_order_are_read() {
        let t = "\u{feff}# c\r\ndphi_deg,psi_deg,theta_deg,dtheta_deg,dpsi_deg\r\n0,0,0,0,1\r\n\r\n0,0,1,0,1\r\n0,1,0,0,1\r\n0,1,1,0,1\r\n";
        let s = TableSet::from_text("t.csv", t, None).unwrap();
        let c = s.table().command_deg([0.5, 0.5, 0.0]);
        assert!((c[0] - 1.5).abs() < 1e-12, "{c:?}");
        assert_eq!(s, TableSet::from_text("t.csv", T, None).unwrap());
    }
}
