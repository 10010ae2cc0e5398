//! Writing a log: the canonical `_deg` columns, and the sigma columns when every row
//! has them.

use crate::io::IoError;
use crate::model::rad_to_arcsec;
use crate::rig::Measurement;
use std::path::Path;

/// Writes measurements as a log with the canonical `_deg` columns (and sigma
/// columns if every row has them), after `#` comment lines. Atomic.
///
/// ```
/// use dockcal::io::log::{read_log, write_log, LogOptions};
/// use dockcal::rig::Measurement;
/// use dockcal::model::{Attitude, JointAngles};
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("log.csv");
/// let m = Measurement { line: 0, cmd: JointAngles::from_deg(1.0, 2.0, 3.0), att: Attitude::new(0.01, 0.02, 0.03), sigma: None };
/// write_log(&p, &["# test"], &[m]).unwrap();
/// let back = read_log(&p, LogOptions::default()).unwrap();
/// // Attitudes are written to 1e-12 deg, about 2e-14 rad.
/// assert!((back.rows[0].att.roll - 0.02).abs() < 2e-14);
/// ```
pub fn write_log(path: &Path, comments: &[&str], rows: &[Measurement]) -> Result<(), IoError> {
    crate::io::write_atomic(path, log_text(comments, rows).as_bytes())
}

/// A log as CSV text, as [`write_log`] writes it (for an [`crate::io::output::OutputSet`]).
///
/// ```
/// let t = dockcal::io::log::log_text(&["# empty"], &[]);
/// assert_eq!(t, "# empty\npsi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg\n");
/// ```
pub fn log_text(comments: &[&str], rows: &[Measurement]) -> String {
    let mut s = String::with_capacity(rows.len() * 100 + 200);
    let with_sigma = all_with_sigma(rows);
    log_head(&mut s, comments, with_sigma);
    for r in rows {
        push_row(&mut s, r, with_sigma);
    }
    s
}

/// A log as [`log_text`] makes it, written to `w` as it is made (the same bytes,
/// without holding them: a 10-million-row log is 750 MB of text).
///
/// ```
/// use dockcal::rig::Measurement;
/// use dockcal::model::{Attitude, JointAngles};
/// let m = Measurement { line: 0, cmd: JointAngles::from_deg(1.0, 2.0, 3.0), att: Attitude::new(0.01, 0.02, 0.03), sigma: None };
/// let rows = vec![m; 5];
/// let mut out = Vec::new();
/// dockcal::io::log::write_log_text(&mut out, &["# five"], &rows).unwrap();
/// assert_eq!(out, dockcal::io::log::log_text(&["# five"], &rows).into_bytes());
/// ```
pub fn write_log_text(
    w: &mut dyn std::io::Write,
    comments: &[&str],
    rows: &[Measurement],
) -> std::io::Result<()> {
    let with_sigma = all_with_sigma(rows);
    write_log_rows(w, comments, with_sigma, rows.iter().copied())
}

/// Writes a log whose rows come one at a time (a simulated log too large to hold):
/// the sigma columns when `with_sigma`, then each row as [`write_log_text`] does.
///
/// ```
/// use dockcal::model::JointAngles;
/// use dockcal::rig::Measurement;
/// let m = Measurement { line: 1, cmd: JointAngles::new(0.0, 0.0, 0.0), att: dockcal::model::Attitude::new(0.0, 0.0, 0.0), sigma: None };
/// let mut a = Vec::new();
/// dockcal::io::log::write_log_rows(&mut a, &[], false, std::iter::once(m)).unwrap();
/// let mut b = Vec::new();
/// dockcal::io::log::write_log_text(&mut b, &[], &[m]).unwrap();
/// assert_eq!(a, b);
/// ```
pub fn write_log_rows(
    w: &mut dyn std::io::Write,
    comments: &[&str],
    with_sigma: bool,
    rows: impl IntoIterator<Item = Measurement>,
) -> std::io::Result<()> {
    let mut s = String::with_capacity(1 << 16);
    log_head(&mut s, comments, with_sigma);
    for r in rows {
        push_row(&mut s, &r, with_sigma);
        if s.len() > 60_000 {
            w.write_all(s.as_bytes())?;
            s.clear();
        }
    }
    w.write_all(s.as_bytes())
}

/// Whether the rows carry sigma columns: every row has its sigmas.
fn all_with_sigma(rows: &[Measurement]) -> bool {
    !rows.is_empty() && rows.iter().all(|r| r.sigma.is_some())
}

/// The comments and the header, with the sigma columns when `with_sigma`.
fn log_head(s: &mut String, comments: &[&str], with_sigma: bool) {
    for c in comments {
        s.push_str(c);
        s.push('\n');
    }
    s.push_str("psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg");
    if with_sigma {
        s.push_str(",yaw_sigma_arcsec,roll_sigma_arcsec,pitch_sigma_arcsec");
    }
    s.push('\n');
}

/// One row's line.
fn push_row(s: &mut String, r: &Measurement, with_sigma: bool) {
    use std::fmt::Write;
    let c = r.cmd.to_deg();
    let a = r.att.to_deg();
    let _ = write!(
        s,
        "{},{},{},{:.12},{:.12},{:.12}",
        c[0], c[1], c[2], a[0], a[1], a[2]
    );
    if let (true, Some(sg)) = (with_sigma, r.sigma) {
        let _ = write!(
            s,
            ",{},{},{}",
            rad_to_arcsec(sg[0]),
            rad_to_arcsec(sg[1]),
            rad_to_arcsec(sg[2])
        );
    }
    s.push('\n');
}
