//! Rig time: space-filling check poses and the order of the stops.
//!
//! The joints move at once at one speed, so a move takes its largest joint
//! travel over the speed (a Chebyshev distance). The stops are ordered as an
//! open path by nearest neighbour from the stop closest to the zero pose,
//! then improved by 2-opt (reversing a stretch while that shortens the path).

use crate::model::JointAngles;
use crate::rig::JointBox;

/// The time (s) of a move between two poses at `speed` (rad/s).
///
/// ```
/// use dockcal::model::JointAngles;
/// let t = dockcal::plan::tour::move_time(&JointAngles::from_deg(0.0, 0.0, 0.0), &JointAngles::from_deg(3.0, -5.0, 1.0), 1f64.to_radians());
/// assert!((t - 5.0).abs() < 1e-9);
/// ```
pub fn move_time(a: &JointAngles, b: &JointAngles, speed: f64) -> f64 {
    let (x, y) = (a.to_array(), b.to_array());
    (0..3).map(|i| (x[i] - y[i]).abs()).fold(0.0, f64::max) / speed
}

/// The travel time (s) of visiting `poses` in order.
///
/// ```
/// use dockcal::model::JointAngles;
/// let p = [JointAngles::from_deg(0.0, 0.0, 0.0), JointAngles::from_deg(2.0, 0.0, 0.0), JointAngles::from_deg(2.0, 3.0, 0.0)];
/// assert!((dockcal::plan::tour::path_time(&p, 1f64.to_radians()) - 5.0).abs() < 1e-9);
/// ```
pub fn path_time(poses: &[JointAngles], speed: f64) -> f64 {
    poses
        .windows(2)
        .map(|w| move_time(&w[0], &w[1], speed))
        .sum()
}

/// An order of `poses` (indices) by nearest neighbour then 2-opt, and the
/// nearest-neighbour order's travel time (s) before 2-opt.
///
/// ```
/// use dockcal::model::JointAngles;
/// let p: Vec<_> = [5.0, 1.0, 3.0, 0.0].iter().map(|&x| JointAngles::from_deg(x, 0.0, 0.0)).collect();
/// let (order, _) = dockcal::plan::tour::order(&p, 1f64.to_radians());
/// assert_eq!(order, vec![3, 1, 2, 0]);
/// ```
pub fn order(poses: &[JointAngles], speed: f64) -> (Vec<usize>, f64) {
    let n = poses.len();
    if n == 0 {
        return (Vec::new(), 0.0);
    }
    let zero = JointAngles::default();
    let d = |a: usize, b: usize| move_time(&poses[a], &poses[b], speed);
    let start = (0..n)
        .min_by(|&a, &b| {
            move_time(&poses[a], &zero, speed).total_cmp(&move_time(&poses[b], &zero, speed))
        })
        .unwrap();
    let mut path = vec![start];
    let mut left: Vec<usize> = (0..n).filter(|&i| i != start).collect();
    while !left.is_empty() {
        let last = *path.last().unwrap();
        let (k, _) = left
            .iter()
            .enumerate()
            .min_by(|a, b| d(last, *a.1).total_cmp(&d(last, *b.1)))
            .unwrap();
        path.push(left.swap_remove(k));
    }
    let before: f64 = path.windows(2).map(|w| d(w[0], w[1])).sum();
    // 2-opt on an open path: reverse path[i..=j]; the edges (i−1, i) and (j, j+1) change.
    let mut improved = true;
    while improved {
        improved = false;
        for i in 1..n {
            for j in i + 1..n {
                let old = d(path[i - 1], path[i])
                    + if j + 1 < n {
                        d(path[j], path[j + 1])
                    } else {
                        0.0
                    };
                let new = d(path[i - 1], path[j])
                    + if j + 1 < n {
                        d(path[i], path[j + 1])
                    } else {
                        0.0
                    };
                if new < old - 1e-9 {
                    path[i..=j].reverse();
                    improved = true;
                }
            }
        }
    }
    (path, before)
}

/// `k` space-filling candidates (indices into `candidates`): each in turn the
/// one farthest, in joint coordinates scaled by the range's widths, from the
/// design's poses and the check poses chosen before it (greedy maximin).
///
/// ```
/// use dockcal::model::JointAngles;
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: 0.0, hi: 1.0 };
/// let c = vec![JointAngles::new(0.0, 0.0, 0.0), JointAngles::new(0.5, 0.5, 0.5), JointAngles::new(1.0, 1.0, 1.0)];
/// let k = dockcal::plan::tour::space_filling(&c, &JointBox { psi: iv, theta: iv, phi: iv }, &[0], 1);
/// assert_eq!(k, vec![2]);
/// ```
pub fn space_filling(
    candidates: &[JointAngles],
    range: &JointBox,
    taken: &[usize],
    k: usize,
) -> Vec<usize> {
    let widths = range.axes().map(|iv| (iv.hi - iv.lo).max(1e-12));
    let dist = |a: &JointAngles, b: &JointAngles| {
        let (x, y) = (a.to_array(), b.to_array());
        (0..3)
            .map(|i| ((x[i] - y[i]) / widths[i]).powi(2))
            .sum::<f64>()
    };
    let mut near: Vec<f64> = candidates
        .iter()
        .map(|c| {
            taken
                .iter()
                .map(|&t| dist(c, &candidates[t]))
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let mut out = Vec::with_capacity(k);
    for _ in 0..k.min(candidates.len()) {
        let (best, &far) = near
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap();
        if far <= 0.0 {
            break;
        }
        out.push(best);
        for (i, c) in candidates.iter().enumerate() {
            near[i] = near[i].min(dist(c, &candidates[best]));
        }
    }
    out
}
