//! The log's columns: the six angle quantities (`_deg` or `_rad`), the optional sigma
//! columns, and where each sits in the header.

use crate::io::records::Header;
use crate::io::IoError;
use std::path::Path;

/// The six angle quantities of a log, in the order cmd ψ, θ, φ, then γ, α, β.
pub const LOG_QUANTITIES: [&str; 6] = ["psi_cmd", "theta_cmd", "phi_cmd", "yaw", "roll", "pitch"];
/// The optional sigma columns.
pub const SIGMA_COLUMNS: [&str; 3] = [
    "yaw_sigma_arcsec",
    "roll_sigma_arcsec",
    "pitch_sigma_arcsec",
];

/// One angle column of the log.
#[derive(Debug)]
pub(super) struct Column {
    pub(super) index: usize,
    pub(super) name: String,
    pub(super) radians: bool,
}

/// Where the log's quantities sit in its rows.
#[derive(Debug)]
pub(super) struct Layout {
    /// The six angle columns, in the order of [`LOG_QUANTITIES`].
    pub(super) cols: Vec<Column>,
    /// The three sigma columns, if given.
    pub(super) sigma: Option<Vec<usize>>,
    /// The names of the columns not used.
    pub(super) ignored: Vec<String>,
    /// The header's field count: every row must have as many.
    pub(super) n_fields: usize,
}

/// An error about the header's column `key`.
pub(super) fn header_error(path: &Path, header: &Header, key: &str, message: String) -> IoError {
    IoError::Value {
        path: path.to_path_buf(),
        line: header.line,
        key: key.to_string(),
        message,
    }
}

/// The column of quantity `q`, as `q_deg` or `q_rad` (exactly one of them).
pub(super) fn angle_column(path: &Path, header: &Header, q: &str) -> Result<Column, IoError> {
    let find = |name: &str| header.names.iter().position(|h| h == name);
    let (deg, rad) = (format!("{q}_deg"), format!("{q}_rad"));
    match (find(&deg), find(&rad)) {
        (Some(i), None) => Ok(Column { index: i, name: deg, radians: false }),
        (None, Some(i)) => Ok(Column { index: i, name: rad, radians: true }),
        (Some(_), Some(_)) => Err(header_error(
            path,
            header,
            &deg,
            format!("both `{deg}` and `{rad}` are present; give one"),
        )),
        (None, None) => Err(header_error(
            path,
            header,
            &deg,
            format!(
                "missing column (expected `{deg}` or `{rad}`; a log needs psi_cmd, theta_cmd, phi_cmd, yaw, roll, pitch; found {})",
                crate::io::echo(&header.names.join(","))
            ),
        )),
    }
}

/// The three sigma columns, or none; one or two of them is an error.
pub(super) fn sigma_columns(path: &Path, header: &Header) -> Result<Option<Vec<usize>>, IoError> {
    let sig: Vec<Option<usize>> = SIGMA_COLUMNS
        .iter()
        .map(|c| header.names.iter().position(|h| h == c))
        .collect();
    if sig.iter().all(Option::is_none) {
        return Ok(None);
    }
    if let Some(k) = sig.iter().position(Option::is_none) {
        return Err(header_error(
            path,
            header,
            SIGMA_COLUMNS[k],
            "missing column: give all three sigma columns or none".into(),
        ));
    }
    Ok(Some(sig.into_iter().flatten().collect()))
}

/// The 1-based character column where field `i` of the header starts (fields as
/// trimmed, one comma between them).
fn field_column(header: &Header, i: usize) -> usize {
    1 + header.names[..i]
        .iter()
        .map(|n| n.chars().count() + 1)
        .sum::<usize>()
}

/// A hint for a header whose angle columns are not found: one separated by `;`, or
/// names that are the log's in another case. `None`: no hint, the plain error stands.
fn header_hint(path: &Path, header: &Header) -> Option<IoError> {
    let at = |i: usize, message: String| IoError::Syntax {
        path: path.to_path_buf(),
        line: header.line,
        column: field_column(header, i),
        message,
    };
    if let Some((i, n)) = header
        .names
        .iter()
        .enumerate()
        .find(|(_, n)| n.contains(';'))
    {
        let k = n.find(';').map_or(0, |b| n[..b].chars().count());
        let fields = n.split(';').count();
        return Some(IoError::Syntax {
            path: path.to_path_buf(),
            line: header.line,
            column: field_column(header, i) + k,
            message: format!(
                "the header is separated by `;` ({fields} fields): a log is comma-separated CSV (`psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg`); replace each `;` by `,` (and a decimal comma by a point)"
            ),
        });
    }
    let known = LOG_QUANTITIES
        .iter()
        .flat_map(|q| [format!("{q}_deg"), format!("{q}_rad")])
        .chain(SIGMA_COLUMNS.iter().map(|c| c.to_string()));
    for want in known {
        if let Some(i) = header
            .names
            .iter()
            .position(|h| h != &want && h.eq_ignore_ascii_case(&want))
        {
            return Some(at(
                i,
                format!(
                    "column `{}` is not a name dockcal knows: column names are lower-case (`{want}`)",
                    crate::io::echo(&header.names[i])
                ),
            ));
        }
    }
    None
}

/// Finds the log's columns in its header.
pub(super) fn locate(path: &Path, header: &Header) -> Result<Layout, IoError> {
    let cols = LOG_QUANTITIES
        .iter()
        .map(|q| angle_column(path, header, q))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| header_hint(path, header).unwrap_or(e))?;
    let sigma = sigma_columns(path, header)?;
    let mut used = vec![false; header.names.len()];
    for i in cols
        .iter()
        .map(|c| c.index)
        .chain(sigma.iter().flatten().copied())
    {
        used[i] = true;
    }
    let ignored = header
        .names
        .iter()
        .zip(&used)
        .filter(|(_, u)| !**u)
        .map(|(h, _)| h.clone())
        .collect();
    Ok(Layout {
        cols,
        sigma,
        ignored,
        n_fields: header.names.len(),
    })
}
