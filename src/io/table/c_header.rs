//! The C header of a table: the same nodes and offsets as the CSV, and the
//! interpolation rule, for the controller.

use super::*;

/// The table as a C header for an embedded controller: the node axes, the
/// offsets, and an inline bilinear interpolation `dockcal_offset_deg`.
///
/// ```
/// use dockcal::compensate::CompensationTable;
/// let t = CompensationTable::zero(dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap());
/// let h = dockcal::io::table::to_c_header(&t, "example");
/// assert!(h.contains("#define DOCKCAL_N_PSI 2") && h.contains("dockcal_offset_deg"));
/// ```
pub fn to_c_header(table: &CompensationTable, comment: &str) -> String {
    c_header(
        table,
        &CHeader {
            comment,
            run_id: None,
        },
    )
}

/// What a C header states of where it comes from, beside the table itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CHeader<'a> {
    /// The header's opening comment (who made it).
    pub comment: &'a str,
    /// The run that wrote the header, its table and sidecar: written as
    /// `#define DOCKCAL_RUN_ID "..."` right after the include guard.
    pub run_id: Option<&'a str>,
}

/// The C header of `table` ([`to_c_header`]), with the run id of `info` when it has one.
///
/// ```
/// use dockcal::compensate::CompensationTable;
/// use dockcal::io::table::{c_header, CHeader};
/// let t = CompensationTable::zero(dockcal::grid::Grid2::new(vec![0.0, 0.1], vec![0.0, 0.1]).unwrap());
/// let h = c_header(&t, &CHeader { comment: "example", run_id: Some("20261213T203128Z-1a2b3c4d") });
/// assert!(h.contains("#define DOCKCAL_TABLE_H\n\n/* the run that wrote this header, its table and sidecar */\n#define DOCKCAL_RUN_ID \"20261213T203128Z-1a2b3c4d\"\n\n#define DOCKCAL_N_PSI 2"));
/// ```
pub fn c_header(table: &CompensationTable, info: &CHeader<'_>) -> String {
    use std::fmt::Write;
    if table.is_3d() {
        return to_c_header_3d(table, info);
    }
    let comment = info.comment;
    let (nx, ny) = (table.grid().xs().len(), table.grid().ys().len());
    let mut s = String::new();
    let _ = writeln!(s, "/* dockcal compensation table. {comment}");
    let _ = writeln!(
        s,
        " * command = desired + offset; offsets interpolated bilinearly in (psi, theta),\n * plus dphi(phi) for phi when the table has a phi table (dockcal_command_deg),"
    );
    let _ = writeln!(
        s,
        " * clamped at the grid's edges. All angles in degrees. */"
    );
    c_guard(&mut s, info.run_id);
    let _ = writeln!(
        s,
        "#define DOCKCAL_N_PSI {nx}\n#define DOCKCAL_N_THETA {ny}\n"
    );
    let _ = writeln!(
        s,
        "static const double dockcal_psi_deg[DOCKCAL_N_PSI] = {{{}}};",
        c_nodes_deg(table.grid().xs())
    );
    let _ = writeln!(
        s,
        "static const double dockcal_theta_deg[DOCKCAL_N_THETA] = {{{}}};",
        c_nodes_deg(table.grid().ys())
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
                c_values_deg(&table.offsets()[table.grid().index(i, j)]),
                if j + 1 < ny { ", " } else { "" }
            );
        }
        let _ = writeln!(s, "}}{}", if i + 1 < nx { "," } else { "" });
    }
    let _ = writeln!(s, "}};\n");
    s.push_str(C_CELL);
    s.push_str(C_INTERP);
    if let Some(p) = table.phi_table() {
        c_phi_table(
            &mut s,
            p,
            &c_nodes_deg(p.nodes()),
            &c_values_deg(p.values()),
        );
    }
    let _ = writeln!(s, "\n#endif /* DOCKCAL_TABLE_H */");
    s
}

/// [`to_c_header`] of a 3-D table: the three node axes, the offsets
/// `[psi][theta][phi][3]` and an inline trilinear interpolation.
fn to_c_header_3d(table: &CompensationTable, info: &CHeader<'_>) -> String {
    use std::fmt::Write;
    let comment = info.comment;
    let g = table.grid();
    let f = table.phi_nodes().unwrap_or(&[]);
    let (nx, ny, nf) = (g.xs().len(), g.ys().len(), f.len());
    let mut s = String::new();
    let _ = writeln!(s, "/* dockcal compensation table (3-D). {comment}");
    let _ = writeln!(
        s,
        " * command = desired + offset; offsets {INTERPOLATION_3D}\n * (dockcal_offset_deg, dockcal_command_deg). There is no phi table. All angles in degrees. */"
    );
    c_guard(&mut s, info.run_id);
    let _ = writeln!(
        s,
        "#define DOCKCAL_N_PSI {nx}\n#define DOCKCAL_N_THETA {ny}\n#define DOCKCAL_N_PHI {nf}\n"
    );
    for (name, n, v) in [
        ("psi", "PSI", g.xs()),
        ("theta", "THETA", g.ys()),
        ("phi", "PHI", f),
    ] {
        let _ = writeln!(
            s,
            "static const double dockcal_{name}_deg[DOCKCAL_N_{n}] = {{{}}};",
            c_nodes_deg(v)
        );
    }
    let _ = writeln!(s, "/* [psi][theta][phi][dpsi, dtheta, dphi] */");
    let _ = writeln!(
        s,
        "static const double dockcal_offset_table_deg[DOCKCAL_N_PSI][DOCKCAL_N_THETA][DOCKCAL_N_PHI][3] = {{"
    );
    for i in 0..nx {
        let _ = writeln!(s, "  {{");
        for j in 0..ny {
            let cells: Vec<String> = (0..nf)
                .map(|l| {
                    let o = table.offsets()[g.index(i, j) * nf + l];
                    format!("{{{}}}", c_values_deg(&o))
                })
                .collect();
            let _ = writeln!(
                s,
                "    {{{}}}{}",
                cells.join(", "),
                if j + 1 < ny { "," } else { "" }
            );
        }
        let _ = writeln!(s, "  }}{}", if i + 1 < nx { "," } else { "" });
    }
    let _ = writeln!(s, "}};\n");
    s.push_str(C_CELL);
    s.push_str(C_INTERP_3D);
    let _ = writeln!(s, "\n#endif /* DOCKCAL_TABLE_H */");
    s
}

const C_INTERP_3D: &str = r#"
/* The offsets (deg) for a desired setpoint (deg), trilinear: out = {dpsi, dtheta, dphi}. */
static inline void dockcal_offset_deg(double psi_deg, double theta_deg, double phi_deg, double out[3]) {
  double tx, ty, tz;
  int i = dockcal_cell_(dockcal_psi_deg, DOCKCAL_N_PSI, psi_deg, &tx);
  int j = dockcal_cell_(dockcal_theta_deg, DOCKCAL_N_THETA, theta_deg, &ty);
  int l = dockcal_cell_(dockcal_phi_deg, DOCKCAL_N_PHI, phi_deg, &tz);
  for (int c = 0; c < 3; c++) {
    out[c] = 0.0;
    for (int a = 0; a < 2; a++)
      for (int b = 0; b < 2; b++)
        for (int d = 0; d < 2; d++)
          out[c] += (a ? tx : 1.0 - tx) * (b ? ty : 1.0 - ty) * (d ? tz : 1.0 - tz)
                  * dockcal_offset_table_deg[i + a][j + b][l + d][c];
  }
}

/* The command (deg) for a desired setpoint (deg): out = {psi, theta, phi} commanded. */
static inline void dockcal_command_deg(double psi_deg, double theta_deg, double phi_deg, double out[3]) {
  double o[3];
  dockcal_offset_deg(psi_deg, theta_deg, phi_deg, o);
  out[0] = psi_deg + o[0];
  out[1] = theta_deg + o[1];
  out[2] = phi_deg + o[2];
}
"#;

/// Angles (rad) as a C list of degrees in full precision: the offsets and values.
/// The include guard's opening, then the run id when there is one, then a blank line.
fn c_guard(s: &mut String, run_id: Option<&str>) {
    s.push_str("#ifndef DOCKCAL_TABLE_H\n#define DOCKCAL_TABLE_H\n");
    if let Some(id) = run_id {
        s.push_str("\n/* the run that wrote this header, its table and sidecar */\n");
        s.push_str(&format!("{HEADER_RUN_ID}\"{id}\"\n"));
    }
    s.push('\n');
}

fn c_values_deg(v: &[f64]) -> String {
    let parts: Vec<String> = v
        .iter()
        .map(|x| format!("{:.17e}", x.to_degrees()))
        .collect();
    parts.join(", ")
}

/// Node coordinates (rad) as a C list of the degree decimals they stand for (`3.5`).
fn c_nodes_deg(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| c_double(decimal_deg(*x))).collect();
    parts.join(", ")
}

/// The C header's φ table: the rule, the arrays (`nodes` and `values` already formatted)
/// and the interpolation.
fn c_phi_table(s: &mut String, p: &PhiTable, nodes: &str, values: &str) {
    use std::fmt::Write;
    let _ = writeln!(
        s,
        "\n/* The phi table: dphi(phi), linear in phi between its nodes, the end value beyond them.\n * commanded phi = phi + dphi(psi, theta) (out[2] of dockcal_offset_deg) + dockcal_phi_offset_deg(phi). */"
    );
    let _ = writeln!(s, "#define DOCKCAL_N_PHI {}", p.nodes().len());
    let _ = writeln!(
        s,
        "static const double dockcal_phi_deg[DOCKCAL_N_PHI] = {{{nodes}}};"
    );
    let _ = writeln!(
        s,
        "static const double dockcal_dphi_deg[DOCKCAL_N_PHI] = {{{values}}};"
    );
    s.push_str(C_PHI_INTERP);
}

/// A C double literal with the shortest round-trip digits: `3.5`, `10.0`, `1e-5`.
fn c_double(x: f64) -> String {
    let s = format!("{x:?}");
    if s.contains(['.', 'e', 'E']) || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

const C_PHI_INTERP: &str = r#"
/* dphi(phi) (deg) for a desired phi (deg). */
static inline double dockcal_phi_offset_deg(double phi_deg) {
  double t;
  int i = dockcal_cell_(dockcal_phi_deg, DOCKCAL_N_PHI, phi_deg, &t);
  return (1.0 - t) * dockcal_dphi_deg[i] + t * dockcal_dphi_deg[i + 1];
}

/* The command (deg) for a desired setpoint (deg): out = {psi, theta, phi} commanded. */
static inline void dockcal_command_deg(double psi_deg, double theta_deg, double phi_deg, double out[3]) {
  double o[3];
  dockcal_offset_deg(psi_deg, theta_deg, o);
  out[0] = psi_deg + o[0];
  out[1] = theta_deg + o[1];
  out[2] = phi_deg + o[2] + dockcal_phi_offset_deg(phi_deg);
}
"#;

const C_CELL: &str = r#"static inline int dockcal_cell_(const double *a, int n, double x, double *t) {
  int i = 0;
  while (i < n - 2 && x >= a[i + 1]) i++;
  *t = (x - a[i]) / (a[i + 1] - a[i]);
  if (*t < 0.0) *t = 0.0;
  if (*t > 1.0) *t = 1.0;
  return i;
}
"#;

const C_INTERP: &str = r#"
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
