//! The planner's bounds, checked before anything is allocated: the request's counts
//! and noise, the candidate grid counted before it is made, and the check poses the
//! candidates leave.

use super::{candidates, tour, PlanError, PlanRequest};
use crate::model::JointAngles;
use crate::rig::JointBox;
use crate::settings::Allowed;

/// Design poses N at most: the exchange steps and the tour's 2-opt grow as N², and
/// 2,000 stops are already over 6 h of rig time at the default settling.
pub const MAX_POSES: usize = 2000;
/// Measurements per pose at most: 1,000 rows a stop are over 16 min of measuring at
/// the default 1 s each.
pub const MAX_REPEATS: usize = 1000;
/// Candidates at most: each holds a k × k information matrix that the relaxed
/// algorithm sweeps every iteration (about 175,000, a 0.2° spacing, plan in 23 s).
pub const MAX_CANDIDATES: f64 = 2e5;

/// The request's counts and noise within their bounds (before anything is allocated).
pub(super) fn check_counts(req: &PlanRequest, k: usize) -> Result<(), PlanError> {
    use crate::settings::{check_because, Length};
    let n = |x: usize| x as f64;
    let counts = [
        (
            "--poses",
            req.poses,
            n(k),
            n(MAX_POSES),
            "the exchange steps and the tour grow as N^2; 2,000 stops are over 6 h of rig time",
        ),
        (
            "--check-poses",
            req.check_poses,
            0.0,
            n(MAX_POSES),
            "space-filling poses beside the design, bounded as the design's",
        ),
        (
            "--repeats",
            req.repeats,
            1.0,
            n(MAX_REPEATS),
            "rows at each stop; 1,000 are over 16 min of measuring at 1 s each",
        ),
    ];
    for (key, value, lo, hi, why) in counts {
        check_because("", key, value, Allowed::Closed(lo, hi), why)?;
    }
    let noise_why = "yaw, roll, pitch; below 1e-6 the information 1/sigma^2 overflows, above 1 deg no instrument calibrates arc-second errors";
    let each = &Allowed::Closed(1e-6, 3600.0);
    let noise = Allowed::List(Length::Exactly(3), each);
    check_because(
        "instrument",
        "noise_arcsec",
        req.noise_arcsec,
        noise,
        noise_why,
    )?;
    Ok(())
}

/// The finest `candidate_spacing_deg` whose grid over `range` holds at most
/// [`MAX_CANDIDATES`] candidates (deg, rounded up to 0.001 deg).
///
/// ```
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: 0.0, hi: 10f64.to_radians() };
/// let range = JointBox { psi: iv, theta: iv, phi: iv };
/// let s = dockcal::plan::finest_spacing_deg(&range);
/// assert!(dockcal::plan::candidate_count(&range, s) <= dockcal::plan::MAX_CANDIDATES);
/// assert!(dockcal::plan::candidate_count(&range, s - 0.01) > dockcal::plan::MAX_CANDIDATES);
/// ```
pub fn finest_spacing_deg(range: &JointBox) -> f64 {
    let fits = |s: f64| candidate_count(range, s) <= MAX_CANDIDATES;
    let (mut lo, mut hi) = (1e-3, 90.0);
    if fits(lo) {
        return lo;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if fits(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let mut s = (hi * 1000.0).ceil() / 1000.0;
    while !fits(s) {
        s += 1e-3;
    }
    s
}

/// How many candidates [`candidates`] makes over `range` at `spacing_deg`, counted
/// before any is made (a float: a spacing far too fine is not an overflow).
///
/// ```
/// use dockcal::rig::{Interval, JointBox};
/// let iv = Interval { lo: (-0.5f64).to_radians(), hi: 10.5f64.to_radians() };
/// let range = JointBox { psi: iv, theta: iv, phi: iv };
/// assert_eq!(dockcal::plan::candidate_count(&range, 0.5), 23.0 * 23.0 * 23.0);
/// assert_eq!(dockcal::plan::candidates(&range, 0.5).0.len(), 23 * 23 * 23);
/// ```
pub fn candidate_count(range: &JointBox, spacing_deg: f64) -> f64 {
    range
        .axes()
        .iter()
        .map(|iv| {
            let width = (iv.hi - iv.lo).to_degrees();
            if width <= 0.0 {
                1.0
            } else {
                (width / spacing_deg).round().max(1.0) + 1.0
            }
        })
        .product()
}

/// [`candidates`], refused before any is made when they would be more than [`MAX_CANDIDATES`].
pub(super) fn candidate_grid(
    range: &JointBox,
    spacing_deg: f64,
) -> Result<(Vec<JointAngles>, [f64; 3]), PlanError> {
    let count = candidate_count(range, spacing_deg);
    if count > MAX_CANDIDATES {
        return Err(PlanError::TooManyCandidates(count));
    }
    Ok(candidates(range, spacing_deg))
}

/// `k` space-filling check poses among the candidates not in the design: refused,
/// not cut short, when fewer are left.
pub(super) fn check_poses(
    cands: &[JointAngles],
    range: &JointBox,
    design: &[usize],
    k: usize,
) -> Result<Vec<usize>, PlanError> {
    let available = cands.len() - design.len();
    if k > available {
        return Err(PlanError::TooManyCheckPoses {
            asked: k,
            available,
        });
    }
    Ok(tour::space_filling(cands, range, design, k))
}
