//! The radian checks: `_deg` columns that hold radians. Two ways to tell:
//!
//! - every value of every degree column is so small that they all look like radians
//!   (the whole log in radians, named `_deg`);
//! - each degree column on its own: the rig's measured attitude is the ideal rig's at
//!   the commands to well within a degree, so a column that misses it by degrees as
//!   read, and fits it when read as radians, holds radians (a mix of units).

use super::columns::Column;
use crate::model::{Attitude, JointAngles, ModelKind, RigParams};
use crate::rig::LogRows;
use rayon::prelude::*;

/// At most this many rows (evenly spread) are compared with the ideal rig.
const SAMPLE_ROWS: usize = 2000;
/// The median miss (deg) of the ideal rig beyond which a log's units are questioned:
/// a rig's errors are arc-seconds to arc-minutes (the model's parameters are held
/// within 1°, `MAX_PARAM_ARCSEC`).
const MISS_DEG: f64 = 1.0;

/// A `_deg` column found to hold radians: its name, and what shows it.
pub(super) struct RadianColumns {
    /// The columns' names, comma-separated (the error's key).
    pub(super) key: String,
    /// What the values look like, and what to do.
    pub(super) message: String,
}

/// When every value in the degree columns is so small that they look like
/// radians: the columns' names and what the values look like.
pub(super) fn radian_check(cols: &[Column], rows: &LogRows) -> Option<RadianColumns> {
    let deg_cols: Vec<usize> = (0..6).filter(|&k| !cols[k].radians).collect();
    if deg_cols.is_empty() {
        return None;
    }
    let row_max = |i: usize| {
        let v = values(rows, i);
        deg_cols
            .iter()
            .fold(0.0f64, |a, &k| a.max(v[k].to_degrees().abs()))
    };
    // A real log has a value above the radian-like bound within its first rows: stop there.
    if (0..rows.len()).into_par_iter().any(|i| row_max(i) > 0.2) {
        return mixed_check(cols, rows);
    }
    let max_deg = (0..rows.len())
        .into_par_iter()
        .map(row_max)
        .reduce(|| 0.0, f64::max);
    if !(max_deg > 0.0 && max_deg <= 0.2) {
        return None;
    }
    let names: Vec<&str> = deg_cols.iter().map(|&k| cols[k].name.as_str()).collect();
    Some(RadianColumns {
        key: names.join(","),
        message: format!(
            "every value in the degree columns ({}) is at most {max_deg:.4} in magnitude: they look like radians (as degrees, the largest would be {:.2} deg); name the columns `_rad`, or pass --force-units if they really are degrees",
            names.join(", "),
            max_deg.to_degrees()
        ),
    })
}

/// A row's six angles as read (rad), in the order of the log's quantities.
fn values(rows: &LogRows, i: usize) -> [f64; 6] {
    let m = rows.get(i);
    [
        m.cmd.psi,
        m.cmd.theta,
        m.cmd.phi,
        m.att.yaw,
        m.att.roll,
        m.att.pitch,
    ]
}

/// The median over `sample` of the largest per-axis miss (deg) of the measured attitude
/// against the ideal rig at the commands, with the columns `flipped` read as radians.
fn median_miss_deg(sample: &[[f64; 6]], flipped: &[bool; 6]) -> f64 {
    let mut miss: Vec<f64> = sample
        .iter()
        .map(|v| {
            let v: [f64; 6] =
                std::array::from_fn(|k| if flipped[k] { v[k].to_degrees() } else { v[k] });
            let ideal =
                ModelKind::Exact.attitude(&RigParams::ideal(), &JointAngles::new(v[0], v[1], v[2]));
            let d = Attitude::new(v[3], v[4], v[5]).minus(&ideal);
            d.iter().fold(0.0f64, |a, x| a.max(x.abs())).to_degrees()
        })
        .collect();
    miss.sort_by(f64::total_cmp);
    miss.get(miss.len() / 2).copied().unwrap_or(0.0)
}

/// Each `_deg` column on its own: the columns that, read as radians, bring a log that
/// misses the ideal rig by more than [`MISS_DEG`] (median) to within a tenth of that
/// miss and within [`MISS_DEG`]. Greedy: the best single column first, then the next.
fn mixed_check(cols: &[Column], rows: &LogRows) -> Option<RadianColumns> {
    let stride = rows.len().div_ceil(SAMPLE_ROWS).max(1);
    let sample: Vec<[f64; 6]> = (0..rows.len())
        .step_by(stride)
        .map(|i| values(rows, i))
        .collect();
    let declared = median_miss_deg(&sample, &[false; 6]);
    if declared.is_nan() || declared <= MISS_DEG {
        return None;
    }
    let mut flipped = [false; 6];
    let mut miss = declared;
    loop {
        let best = (0..6)
            .filter(|&k| !cols[k].radians && !flipped[k])
            .map(|k| {
                let mut f = flipped;
                f[k] = true;
                (k, median_miss_deg(&sample, &f))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((k, m)) if m < miss => {
                flipped[k] = true;
                miss = m;
            }
            _ => break,
        }
    }
    if !(miss <= MISS_DEG && miss < declared / 10.0) {
        return None;
    }
    Some(mixed_message(cols, &flipped, declared, miss))
}

/// The error of a log whose `flipped` columns hold radians.
fn mixed_message(cols: &[Column], flipped: &[bool; 6], declared: f64, miss: f64) -> RadianColumns {
    let names = |want: bool| -> Vec<&str> {
        (0..6)
            .filter(|&k| flipped[k] == want)
            .map(|k| cols[k].name.as_str())
            .collect()
    };
    let (rad, rest) = (names(true), names(false));
    let renamed: Vec<String> = rad
        .iter()
        .map(|n| format!("{}_rad", n.trim_end_matches("_deg")))
        .collect();
    RadianColumns {
        key: rad.join(","),
        message: format!(
            "the columns {} look like radians while {} do not: as read, the measured attitude misses the commanded one by {declared:.2} deg (median), and by {miss:.4} deg with {} read as radians; a log's columns may mix units only when their names say so: name them {}, or pass --force-units if they really are degrees",
            rad.join(", "),
            rest.join(", "),
            if rad.len() == 1 { "that column" } else { "those columns" },
            renamed.join(", "),
        ),
    }
}
