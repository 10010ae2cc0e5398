//! `check-table`: a table set read back and checked against itself, its sidecar
//! and its φ table, and the run stamps that tie the files of one set together.

use super::*;

/// Reads a table and checks it against its sidecar when one sits beside it
/// (`T.json` for `T.csv`): same grid, offsets within the recorded limits
/// ([`TableSidecar::check`]), and one set: the table, the sidecar and the C
/// header (`T.h`, when there is one) carry the same run id, and a companion
/// the table names (its `# run_files:` line) is there. A table and sidecar
/// written before run ids (neither has one) still check.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("t.csv");
/// std::fs::write(&p, "psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n1,1,0.001,0,0\n").unwrap();
/// let (t, sidecar) = dockcal::io::table::check_table(&p).unwrap();
/// assert!(sidecar.is_none() && (t.max_abs_offset().to_degrees() - 0.001).abs() < 1e-12);
/// std::fs::write(&p, "# run_id: a1\n# run_files: json\npsi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n1,1,0,0,0\n").unwrap();
/// let e = dockcal::io::table::check_table(&p).unwrap_err().to_string();
/// assert!(e.contains("t.json") && e.contains("missing"), "{e}");
/// ```
pub fn check_table(path: &Path) -> Result<(CompensationTable, Option<TableSidecar>), IoError> {
    let bytes = read_bytes(path)?;
    let (table, lines) = table_lines_from_bytes(path, &bytes)?;
    let stamp = RunStamp::parse(&String::from_utf8_lossy(&bytes));
    let side_path = path.with_extension("json");
    // A table on the standard input has no companions.
    let text = if crate::io::is_stdin(path) || !side_path.exists() {
        None
    } else {
        Some(read_text(&side_path)?)
    };
    let sidecar = text
        .as_deref()
        .map(|t| sidecar_from_text(&side_path, t))
        .transpose()?;
    stamp.check_set(path, sidecar.as_ref())?;
    // A 3-D table has no φ table; a `.phi.csv` left beside it by an earlier run is not its own.
    let table = match (table.is_3d(), || {
        check_phi_file(path, &stamp, sidecar.as_ref())
    }) {
        (true, _) => table,
        (false, check) => match check()? {
            Some(phi) => table.with_phi_table(phi),
            None => table,
        },
    };
    if table.is_3d() {
        stamp.check_no_phi_file(path)?;
    }
    let (Some(sidecar), Some(text)) = (sidecar, text) else {
        return Ok((table, None));
    };
    check_loaded(path, &table, &lines, &side_path, &text, &sidecar)?;
    Ok((table, Some(sidecar)))
}

/// The sidecar's rules are the table's own: its `kind` (required of a 3-D table), its
/// `interpolation` and `sign_convention` dockcal's for that kind, and no φ table for a
/// 3-D one. A table read by other rules would be applied wrongly, so none is accepted.
fn check_rules(
    table: &CompensationTable,
    side_path: &Path,
    text: &str,
    s: &TableSidecar,
) -> Result<(), IoError> {
    use crate::io::sidecar::{TableKind, INTERPOLATION, INTERPOLATION_3D, SIGN_CONVENTION};
    let fail = |key: &str, message: String| IoError::Value {
        path: side_path.to_path_buf(),
        line: key_line(text, key),
        key: key.into(),
        message,
    };
    let (kind, rule) = if table.is_3d() {
        (Some(TableKind::PsiThetaPhi), INTERPOLATION_3D)
    } else {
        (None, INTERPOLATION)
    };
    let kind_ok = match kind {
        Some(k) => s.kind == Some(k),
        None => s.kind.is_none_or(|k| k == TableKind::PsiTheta),
    };
    if !kind_ok {
        let found = s.kind.map_or("missing".to_string(), |k| format!("\"{k}\""));
        let want = kind.map_or("absent or \"psi_theta\"".to_string(), |k| {
            format!("\"{k}\"")
        });
        return Err(fail(
            "kind",
            format!(
                "{found}, but the table is {}: expected {want}",
                table_kind_name(table)
            ),
        ));
    }
    if s.interpolation != rule {
        return Err(fail(
            "interpolation",
            format!(
                "\"{}\": a {} is read only as \"{rule}\"",
                s.interpolation,
                table_kind_name(table)
            ),
        ));
    }
    if s.sign_convention != SIGN_CONVENTION {
        return Err(fail(
            "sign_convention",
            format!(
                "\"{}\": dockcal's tables are applied only as \"{SIGN_CONVENTION}\"",
                s.sign_convention
            ),
        ));
    }
    if table.is_3d() && s.phi_table.is_some() {
        return Err(fail(
            "phi_table",
            "a 3-D table has no phi table (phi is a grid axis)".into(),
        ));
    }
    Ok(())
}

fn table_kind_name(table: &CompensationTable) -> &'static str {
    if table.is_3d() {
        "3-D (psi, theta, phi) table"
    } else {
        "(psi, theta) table"
    }
}

/// The φ table of a table being checked (`T.phi.csv`), as one set with it: present when
/// the table names it (`# run_files:`) or the sidecar records it, with the table's run
/// id, and with the SHA-256 the sidecar records.
fn check_phi_file(
    path: &Path,
    stamp: &RunStamp,
    sidecar: Option<&TableSidecar>,
) -> Result<Option<PhiTable>, IoError> {
    if crate::io::is_stdin(path) {
        return Ok(None);
    }
    let p = phi_path(path);
    let (id, line) = match &stamp.run_id {
        Some((id, line)) => (Some(id.as_str()), *line),
        None => (None, 1),
    };
    let fail = |message: String| IoError::Value {
        path: path.to_path_buf(),
        line,
        key: "run_id".into(),
        message,
    };
    let recorded = sidecar.and_then(|s| s.phi_table.as_ref());
    if !p.exists() {
        if stamp.companions.iter().any(|c| c == "phi") || recorded.is_some() {
            return Err(fail(format!(
                "{} is missing: the table was written with it (run {}); the set is incomplete",
                p.display(),
                id.unwrap_or("?")
            )));
        }
        return Ok(None);
    }
    let bytes = read_bytes(&p)?;
    let theirs = RunStamp::parse(&String::from_utf8_lossy(&bytes)).run_id;
    if theirs.as_ref().map(|t| t.0.as_str()) != id {
        return Err(fail(mismatch(
            &p,
            theirs.as_ref().map(|t| t.0.as_str()),
            id,
        )));
    }
    if let Some(r) = recorded {
        let h = sha256_hex(&bytes);
        if h != r.sha256 {
            return Err(IoError::Value {
                path: p.clone(),
                line: 1,
                key: "sha256".into(),
                message: format!(
                    "its SHA-256 is {h}, but the sidecar records {} for it: the files are not one set; rerun `dockcal compensate`",
                    r.sha256
                ),
            });
        }
    }
    Ok(Some(phi_from_bytes(&p, &bytes)?))
}

/// Reads a sidecar from `text` and checks `table` (read from `path`) against it:
/// [`check_table`] of inputs already read. An error names the sidecar key's own line.
///
/// ```
/// use std::path::Path;
/// let t = dockcal::io::table::table_from_bytes(Path::new("t.csv"), b"psi_deg,theta_deg,dpsi_deg,dtheta_deg,dphi_deg\n0,0,0,0,0\n0,1,0,0,0\n1,0,0,0,0\n1,1,0,0,0\n").unwrap();
/// let e = dockcal::io::table::check_against_sidecar(Path::new("t.csv"), &t, Path::new("t.json"), "{}").unwrap_err();
/// assert!(e.to_string().starts_with("t.json:1:"), "{e}");
/// ```
pub fn check_against_sidecar(
    path: &Path,
    table: &CompensationTable,
    side_path: &Path,
    text: &str,
) -> Result<TableSidecar, IoError> {
    let sidecar = sidecar_from_text(side_path, text)?;
    let lines = vec![0; table.grid().len()];
    check_loaded(path, table, &lines, side_path, text, &sidecar)?;
    Ok(sidecar)
}

/// Checks a table against its sidecar: a node beyond a limit is named by the table's line
/// of that node (when known) and the sidecar key it breaks; other faults by the key's line.
fn check_loaded(
    path: &Path,
    table: &CompensationTable,
    lines: &[usize],
    side_path: &Path,
    text: &str,
    sidecar: &TableSidecar,
) -> Result<(), IoError> {
    check_rules(table, side_path, text, sidecar)?;
    sidecar.check(table).map_err(|e| match (e.node(), &e) {
        (Some(k), _) if lines.get(k).is_some_and(|&l| l > 0) => IoError::Value {
            path: path.to_path_buf(),
            line: lines[k],
            key: e.sidecar_key().into(),
            message: format!(
                "{e} (the limit is {}'s `{}`)",
                side_path.display(),
                e.sidecar_key()
            ),
        },
        (_, crate::compensate::CompensateError::SidecarGrid) => IoError::Value {
            path: side_path.to_path_buf(),
            line: key_line(text, e.sidecar_key()),
            key: e.sidecar_key().into(),
            message: format!("the sidecar's grid does not match {}", path.display()),
        },
        (_, e) => IoError::Value {
            path: side_path.to_path_buf(),
            line: key_line(text, e.sidecar_key()),
            key: e.sidecar_key().into(),
            message: e.to_string(),
        },
    })
}

/// The 1-based line of a dotted sidecar key (`limits.offset_limit_deg`) in its JSON
/// text: the line of its value, or of the deepest part of the path that exists.
fn key_line(text: &str, key: &str) -> usize {
    let path = crate::text::parse_path(key);
    line_col(text, crate::text::locate(text.as_bytes(), 0, &path)).0
}

/// What a table file says of the set it belongs to: its `# run_id:` and
/// `# run_files:` comment lines (before the header).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunStamp {
    /// The run id, and the line it is on.
    pub run_id: Option<(String, usize)>,
    /// The companions written with it (`json`, `h`).
    pub companions: Vec<String>,
    /// The line of the `# run_files:` comment (0 when there is none).
    pub files_line: usize,
}

/// The comment line that carries a table's run id.
pub(super) const RUN_ID_TAG: &str = "# run_id:";
/// The comment line that names a table's companions.
pub(super) const RUN_FILES_TAG: &str = "# run_files:";
/// The C header's run id macro.
pub(super) const HEADER_RUN_ID: &str = "#define DOCKCAL_RUN_ID ";

impl RunStamp {
    /// Reads the stamp from the comment lines before a table's header.
    ///
    /// ```
    /// let s = dockcal::io::table::RunStamp::parse("# x\n# run_id: 9f-1\n# run_files: json,h\npsi_deg\n# run_id: no\n");
    /// assert_eq!(s.run_id, Some(("9f-1".to_string(), 2)));
    /// assert_eq!(s.companions, vec!["json", "h"]);
    /// ```
    pub fn parse(text: &str) -> Self {
        let mut stamp = Self::default();
        for (k, line) in text.lines().enumerate() {
            let line = line.trim_start_matches('\u{feff}').trim();
            if line.is_empty() {
                continue;
            }
            if !line.starts_with('#') {
                break;
            }
            if let Some(id) = line.strip_prefix(RUN_ID_TAG) {
                stamp.run_id = Some((id.trim().to_string(), k + 1));
            } else if let Some(f) = line.strip_prefix(RUN_FILES_TAG) {
                stamp.files_line = k + 1;
                stamp.companions = f
                    .split(',')
                    .map(|x| x.trim().to_string())
                    .filter(|x| !x.is_empty())
                    .collect();
            }
        }
        stamp
    }

    /// A 3-D table has no φ table: a `# run_files:` line naming one is not this table's.
    fn check_no_phi_file(&self, path: &Path) -> Result<(), IoError> {
        if !self.companions.iter().any(|c| c == "phi") {
            return Ok(());
        }
        Err(IoError::Value {
            path: path.to_path_buf(),
            line: self.files_line,
            key: "run_files".into(),
            message: format!(
                "names a phi table ({}), but this is a 3-D table: it has none (phi is a grid axis); the set is not dockcal's",
                phi_path(path).display()
            ),
        })
    }

    /// Checks the table's companions against this stamp: present when named,
    /// and carrying the same run id.
    fn check_set(&self, path: &Path, sidecar: Option<&TableSidecar>) -> Result<(), IoError> {
        // A table on the standard input comes without its companions: none is looked for.
        if crate::io::is_stdin(path) {
            return Ok(());
        }
        let (id, line) = match &self.run_id {
            Some((id, line)) => (Some(id.as_str()), *line),
            None => (None, 1),
        };
        let fail = |message: String| IoError::Value {
            path: path.to_path_buf(),
            line,
            key: "run_id".into(),
            message,
        };
        let side_path = path.with_extension("json");
        match (sidecar, id) {
            (None, _) if self.companions.iter().any(|c| c == "json") => {
                return Err(fail(format!(
                    "{} is missing: the table was written with it (run {}); the set is incomplete",
                    side_path.display(),
                    id.unwrap_or("?")
                )))
            }
            (Some(s), _) if s.run_id.as_deref() != id => {
                return Err(fail(mismatch(&side_path, s.run_id.as_deref(), id)))
            }
            _ => {}
        }
        let h_path = path.with_extension("h");
        let header = std::fs::read_to_string(&h_path).ok();
        match header {
            None if self.companions.iter().any(|c| c == "h") => Err(fail(format!(
                "{} is missing: the table was written with it (run {}); the set is incomplete",
                h_path.display(),
                id.unwrap_or("?")
            ))),
            Some(h) if header_run_id(&h).as_deref() != id => {
                Err(fail(mismatch(&h_path, header_run_id(&h).as_deref(), id)))
            }
            _ => Ok(()),
        }
    }
}

fn mismatch(other: &Path, theirs: Option<&str>, ours: Option<&str>) -> String {
    let show = |x: Option<&str>| x.map_or("none".to_string(), |s| format!("`{s}`"));
    format!(
        "{} carries run id {} but the table carries {}: the files are not one set (a run was interrupted between its renames, or files were mixed); rerun `dockcal compensate`",
        other.display(),
        show(theirs),
        show(ours)
    )
}

/// The run id a C header written by [`to_c_header`] carries.
fn header_run_id(text: &str) -> Option<String> {
    text.lines()
        .find_map(|l| l.trim().strip_prefix(HEADER_RUN_ID))
        .map(|v| v.trim().trim_matches('"').to_string())
}
