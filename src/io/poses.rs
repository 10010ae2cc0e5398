//! Planned poses: `POSES.csv` (`psi_cmd_deg,theta_cmd_deg,phi_cmd_deg`, the
//! columns a rig log starts with; repeats as consecutive rows) and the
//! plan's JSON ([`crate::plan::PlanReport`]).

use super::{read_numeric_csv, read_text, IoError};
use crate::model::JointAngles;
use crate::plan::PlanReport;
use crate::rig::JointBox;
use std::path::Path;

/// The poses file's columns.
pub const POSE_COLUMNS: [&str; 3] = ["psi_cmd_deg", "theta_cmd_deg", "phi_cmd_deg"];

/// How far past the joint range a read pose may lie (deg): the degrees
/// written round the radians to 1e-9°.
const RANGE_SLACK_DEG: f64 = 1e-8;

/// Poses as CSV text, `#` comment lines first, each angle in degrees rounded to 1e-9°.
///
/// ```
/// use dockcal::model::JointAngles;
/// let t = dockcal::io::poses::poses_csv(&["# plan"], &[JointAngles::from_deg(10.0, 0.5, -0.5)]);
/// assert_eq!(t, "# plan\npsi_cmd_deg,theta_cmd_deg,phi_cmd_deg\n10,0.5,-0.5\n");
/// ```
pub fn poses_csv(comments: &[&str], poses: &[JointAngles]) -> String {
    let rows: Vec<Vec<f64>> = poses
        .iter()
        .map(|p| {
            p.to_deg()
                .iter()
                .map(|d| {
                    let r = (d * 1e9).round() / 1e9;
                    if r == 0.0 {
                        0.0
                    } else {
                        r
                    }
                })
                .collect()
        })
        .collect();
    super::format_csv(comments, &POSE_COLUMNS, &rows)
}

/// The 1-based character column where field `field` of line `line` of `text` starts.
pub(super) fn column_of(text: &str, line: usize, field: usize) -> usize {
    let Some(l) = text.lines().nth(line.saturating_sub(1)) else {
        return 1;
    };
    let mut col = 1;
    for (i, f) in l.split(',').enumerate() {
        if i == field {
            return col + (f.chars().count() - f.trim_start().chars().count());
        }
        col += f.chars().count() + 1;
    }
    1
}

/// Reads a poses file; with `range`, every pose must lie in it. A bad value
/// is `file:line:col` and what was expected.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("poses.csv");
/// std::fs::write(&p, "psi_cmd_deg,theta_cmd_deg,phi_cmd_deg\n1,2,3\n").unwrap();
/// let poses = dockcal::io::poses::read_poses(&p, None).unwrap();
/// assert!((poses[0].phi.to_degrees() - 3.0).abs() < 1e-12);
/// ```
pub fn read_poses(path: &Path, range: Option<&JointBox>) -> Result<Vec<JointAngles>, IoError> {
    let rows = read_numeric_csv(path, &POSE_COLUMNS)?;
    if rows.is_empty() {
        return Err(IoError::Value {
            path: path.to_path_buf(),
            line: 0,
            key: "psi_cmd_deg".into(),
            message: "no poses (expected at least one row)".into(),
        });
    }
    let mut text = None;
    let mut refuse = |line: usize, k: usize, message: String| {
        let t = text.get_or_insert_with(|| read_text(path).unwrap_or_default());
        let header = t
            .lines()
            .find(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
            .unwrap_or("");
        let field = header
            .split(',')
            .position(|h| h.trim() == POSE_COLUMNS[k])
            .unwrap_or(k);
        IoError::Syntax {
            path: path.to_path_buf(),
            line,
            column: column_of(t, line, field),
            message: format!("`{}`: {message}", POSE_COLUMNS[k]),
        }
    };
    let mut out = Vec::with_capacity(rows.len());
    for r in &rows {
        let p = JointAngles::from_deg(r.values[0], r.values[1], r.values[2]);
        if let Err(e) = p.check_domain() {
            let k = if p.psi.abs() >= std::f64::consts::FRAC_PI_2 {
                0
            } else {
                1
            };
            return Err(refuse(r.line, k, e.to_string()));
        }
        if let Some(b) = range {
            for (k, iv) in b.axes().iter().enumerate() {
                let (lo, hi) = (iv.lo.to_degrees(), iv.hi.to_degrees());
                let v = r.values[k];
                if v < lo - RANGE_SLACK_DEG || v > hi + RANGE_SLACK_DEG {
                    return Err(refuse(
                        r.line,
                        k,
                        format!(
                            "{v} is outside the joint range (expected within [{lo}, {hi}] deg)"
                        ),
                    ));
                }
            }
        }
        out.push(p);
    }
    Ok(out)
}

/// A plan report as pretty JSON text; [`read_plan_json`] reads it back.
///
/// ```
/// use dockcal::plan::{plan, PaperTerms, PlanReport, PlanRequest, PlanSettings};
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
/// let range = JointBox { psi: iv, theta: iv, phi: iv };
/// let req = PlanRequest { poses: 6, ..PlanRequest::default() };
/// let t = PaperTerms::at_zero();
/// let p = plan(&t, &range, &req, &PlanSettings { candidate_spacing_deg: 5.0, ..Default::default() }).unwrap();
/// let r = PlanReport::new(&p, &req, &t, &[]);
/// let dir = tempfile::tempdir().unwrap();
/// let f = dir.path().join("p.json");
/// std::fs::write(&f, dockcal::io::poses::plan_json(&r)).unwrap();
/// assert_eq!(dockcal::io::poses::read_plan_json(&f).unwrap(), r);
/// ```
pub fn plan_json(report: &PlanReport) -> String {
    let mut s = serde_json::to_string_pretty(report).expect("a plan report serialises");
    s.push('\n');
    s
}

/// Reads a plan's JSON back (see [`plan_json`]); a malformed one is `file:line:col`.
pub fn read_plan_json(path: &Path) -> Result<PlanReport, IoError> {
    let text = read_text(path)?;
    serde_json::from_str(&text).map_err(|e| IoError::Syntax {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_pose_names_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p.csv");
        std::fs::write(
            &p,
            "# c\nphi_cmd_deg, psi_cmd_deg,theta_cmd_deg\n1,2,3\n1, 20,3\n",
        )
        .unwrap();
        let iv = crate::rig::Interval {
            lo: 0.0,
            hi: 10f64.to_radians(),
        };
        let b = JointBox {
            psi: iv,
            theta: iv,
            phi: iv,
        };
        let e = read_poses(&p, Some(&b)).unwrap_err().to_string();
        assert!(
            e.contains("p.csv:4:4: `psi_cmd_deg`: 20 is outside the joint range"),
            "{e}"
        );
    }

    #[test]
    fn written_poses_read_back_inside_the_range() {
        let iv = crate::rig::Interval {
            lo: (-0.5f64).to_radians(),
            hi: 10.5f64.to_radians(),
        };
        let b = JointBox {
            psi: iv,
            theta: iv,
            phi: iv,
        };
        let poses: Vec<JointAngles> = (0..23)
            .map(|k| {
                let x = iv.lo + (iv.hi - iv.lo) * k as f64 / 22.0;
                JointAngles::new(x, iv.hi, iv.lo)
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p.csv");
        std::fs::write(&p, poses_csv(&[], &poses)).unwrap();
        let back = read_poses(&p, Some(&b)).unwrap();
        for (a, b) in poses.iter().zip(&back) {
            for (x, y) in a.to_array().iter().zip(b.to_array()) {
                assert!((x - y).abs() < 1e-10, "{x} {y}");
            }
        }
    }
}
