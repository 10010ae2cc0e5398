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
    use std::fmt::Write;
    let with_sigma = !rows.is_empty() && rows.iter().all(|r| r.sigma.is_some());
    let mut s = String::with_capacity(rows.len() * 100 + 200);
    for c in comments {
        s.push_str(c);
        s.push('\n');
    }
    s.push_str("psi_cmd_deg,theta_cmd_deg,phi_cmd_deg,yaw_deg,roll_deg,pitch_deg");
    if with_sigma {
        s.push_str(",yaw_sigma_arcsec,roll_sigma_arcsec,pitch_sigma_arcsec");
    }
    s.push('\n');
    for r in rows {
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
    s
}
