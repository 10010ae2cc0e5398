//! The paper's tables as data (`data/paper/`).

use super::{read_numeric_csv, IoError};
use crate::model::JointAngles;
use crate::rig::{KinematicError, PrintedError};
use std::path::Path;

/// Reads Table 2 (`psi1_deg,theta1_deg,psi_deg,theta_deg,dpsi_deg,dtheta_deg`).
///
/// The derived columns are checked against the transcribed ones: a row whose
/// `dpsi_deg` is not `psi_deg − psi1_deg` (to 1e-9°) is an error.
///
/// ```
/// let t = dockcal::io::paper::read_table2(std::path::Path::new(concat!(
///     env!("CARGO_MANIFEST_DIR"), "/data/paper/table2.csv"))).unwrap();
/// assert_eq!(t.len(), 24);
/// ```
pub fn read_table2(path: &Path) -> Result<Vec<KinematicError>, IoError> {
    let cols = [
        "psi1_deg",
        "theta1_deg",
        "psi_deg",
        "theta_deg",
        "dpsi_deg",
        "dtheta_deg",
    ];
    let rows = read_numeric_csv(path, &cols)?;
    rows.iter()
        .map(|r| {
            let v = &r.values;
            for (k, (actual, cmd, d)) in [(4, (v[2], v[0], v[4])), (5, (v[3], v[1], v[5]))] {
                if ((actual - cmd) - d).abs() > 1e-9 {
                    return Err(IoError::Value {
                        path: path.to_path_buf(),
                        line: r.line,
                        key: cols[k].into(),
                        message: format!("{d} is not {actual} - {cmd}"),
                    });
                }
            }
            for (k, psi, theta) in [(1, v[0], v[1]), (3, v[2], v[3])] {
                JointAngles::from_deg(psi, theta, 0.0)
                    .check_domain()
                    .map_err(|e| IoError::Value {
                        path: path.to_path_buf(),
                        line: r.line,
                        key: cols[k].into(),
                        message: e.to_string(),
                    })?;
            }
            Ok(KinematicError {
                psi: v[0].to_radians(),
                theta: v[1].to_radians(),
                dpsi: v[4].to_radians(),
                dtheta: v[5].to_radians(),
            })
        })
        .collect()
}

/// Reads Table 3 (`psi_deg,theta_deg,dyaw_deg,droll_deg`).
///
/// ```
/// let t = dockcal::io::paper::read_table3(std::path::Path::new(concat!(
///     env!("CARGO_MANIFEST_DIR"), "/data/paper/table3.csv"))).unwrap();
/// assert!((t[4].dyaw.to_degrees() - 0.9712).abs() < 1e-12);
/// ```
pub fn read_table3(path: &Path) -> Result<Vec<PrintedError>, IoError> {
    let rows = read_numeric_csv(path, &["psi_deg", "theta_deg", "dyaw_deg", "droll_deg"])?;
    Ok(rows
        .iter()
        .map(|r| {
            let v: Vec<f64> = r.values.iter().map(|x| x.to_radians()).collect();
            PrintedError {
                psi: v[0],
                theta: v[1],
                dyaw: v[2],
                droll: v[3],
            }
        })
        .collect())
}
