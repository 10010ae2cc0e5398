//! The per-row residual file of `dockcal calibrate --residuals`.

use crate::calibrate::ResidualRow;
use std::fmt::Write;

/// The residual file's header: line, pose, residual, studentized residual,
/// robust weight and outlier flag per axis.
pub const RESIDUALS_HEADER: &str = "line,psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,\
yaw_residual_arcsec,roll_residual_arcsec,pitch_residual_arcsec,\
yaw_studentized,roll_studentized,pitch_studentized,\
yaw_weight,roll_weight,pitch_weight,yaw_outlier,roll_outlier,pitch_outlier";

/// The residual rows as CSV text (header first).
///
/// ```
/// use dockcal::calibrate::ResidualRow;
/// use dockcal::model::JointAngles;
/// let r = ResidualRow { line: 7, cmd: JointAngles::from_deg(1.0, 2.0, 3.0), residual_arcsec: [0.5, -0.25, 0.0],
///     studentized: [0.5, -0.25, 0.0], weight: [1.0; 3], outlier: [false, true, false] };
/// let text = dockcal::io::residuals::residuals_csv(&[r]);
/// assert_eq!(text.lines().nth(1).unwrap(), "7,1,2,3,0.5,-0.25,0,0.5,-0.25,0,1,1,1,0,1,0");
/// ```
pub fn residuals_csv(rows: &[ResidualRow]) -> String {
    let mut s = String::with_capacity(rows.len() * 120 + 256);
    s.push_str(RESIDUALS_HEADER);
    s.push('\n');
    for r in rows {
        push_row(&mut s, r);
    }
    s
}

/// The residual rows as CSV text (header first), written to `w` as they come: the
/// same bytes as [`residuals_csv`], without holding them (a 10-million-row file is
/// about 1.5 GB).
///
/// ```
/// use dockcal::calibrate::ResidualRow;
/// use dockcal::model::JointAngles;
/// let r = ResidualRow { line: 7, cmd: JointAngles::from_deg(1.0, 2.0, 3.0), residual_arcsec: [0.5, -0.25, 0.0],
///     studentized: [0.5, -0.25, 0.0], weight: [1.0; 3], outlier: [false, true, false] };
/// let mut out = Vec::new();
/// dockcal::io::residuals::write_residuals_csv(&mut out, std::iter::repeat_n(r.clone(), 3)).unwrap();
/// assert_eq!(out, dockcal::io::residuals::residuals_csv(&[r.clone(), r.clone(), r]).into_bytes());
/// ```
pub fn write_residuals_csv(
    w: &mut dyn std::io::Write,
    rows: impl Iterator<Item = ResidualRow>,
) -> std::io::Result<()> {
    let mut s = String::with_capacity(1 << 16);
    s.push_str(RESIDUALS_HEADER);
    s.push('\n');
    for r in rows {
        push_row(&mut s, &r);
        if s.len() > 60_000 {
            w.write_all(s.as_bytes())?;
            s.clear();
        }
    }
    w.write_all(s.as_bytes())
}

/// One residual row's line of the CSV.
fn push_row(s: &mut String, r: &ResidualRow) {
    // Poses to 1e-10 deg (the radian round trip leaves ...0000000004 otherwise).
    let c = r.cmd.to_deg().map(|d| (d * 1e10).round() / 1e10);
    let _ = write!(s, "{},{},{},{}", r.line, c[0], c[1], c[2]);
    for v in r
        .residual_arcsec
        .iter()
        .chain(&r.studentized)
        .chain(&r.weight)
    {
        // Shortest text that reads back to the same f64 (residuals to ~1e-12″).
        let _ = write!(s, ",{v}");
    }
    for o in r.outlier {
        let _ = write!(s, ",{}", o as u8);
    }
    s.push('\n');
}
