//! The radian check: `_deg` columns whose every value is so small that they look like
//! radians.

use super::columns::Column;
use crate::rig::LogRows;
use rayon::prelude::*;

/// When every value in the degree columns is so small that they look like
/// radians: the columns' names and what the values look like.
pub(super) fn radian_check(cols: &[Column], rows: &LogRows) -> Option<(String, String)> {
    let deg_cols: Vec<usize> = (0..6).filter(|&k| !cols[k].radians).collect();
    if deg_cols.is_empty() {
        return None;
    }
    let row_max = |i: usize| {
        let m = rows.get(i);
        let v = [
            m.cmd.psi,
            m.cmd.theta,
            m.cmd.phi,
            m.att.yaw,
            m.att.roll,
            m.att.pitch,
        ];
        deg_cols
            .iter()
            .fold(0.0f64, |a, &k| a.max(v[k].to_degrees().abs()))
    };
    // A real log has a value above the radian-like bound within its first rows: stop there.
    if (0..rows.len()).into_par_iter().any(|i| row_max(i) > 0.2) {
        return None;
    }
    let max_deg = (0..rows.len())
        .into_par_iter()
        .map(row_max)
        .reduce(|| 0.0, f64::max);
    if !(max_deg > 0.0 && max_deg <= 0.2) {
        return None;
    }
    let names: Vec<&str> = deg_cols.iter().map(|&k| cols[k].name.as_str()).collect();
    Some((
        names.join(","),
        format!(
            "every value in the degree columns ({}) is at most {max_deg:.4} in magnitude: they look like radians (as degrees, the largest would be {:.2} deg); name the columns `_rad`, or pass --force-units if they really are degrees",
            names.join(", "),
            max_deg.to_degrees()
        ),
    ))
}
