//! What the joints allow each node's offset: the bounds of the convex programs, and
//! the φ table that serves every desired φ of a (ψ, θ) table.

use super::table::PhiTable;
use super::CompensateError;
use crate::model::{arcsec_to_rad, Joint};
use crate::rig::{Interval, JointBox, Rig};

/// The promise of [`super::CompensationSettings::allow_worse`] = false: per point and axis, the
/// compensated |error| exceeds the uncompensated one by at most this (arcsec).
pub const NO_WORSE_ARCSEC: f64 = 0.01;

/// How far beyond the uncompensated error an axis may go at a point (arcsec): the
/// promise (`NO_WORSE_ARCSEC`) less a margin for the linearisation.
pub(super) const CAP_MARGIN_ARCSEC: f64 = 0.5 * NO_WORSE_ARCSEC;

/// Bounds of each node offset: joint range ∩ offset limit ∩ trust region. A 3-D
/// table's node (ψ, θ, φ) keeps its own command in range (the trilinear command's
/// extremes over a cell are at its nodes); a (ψ, θ) node's φ offset serves every φ of
/// the envelope.
pub(super) fn node_bounds(
    nodes: &[(f64, f64, Option<f64>)],
    u: &[[f64; 3]],
    range: &JointBox,
    phi_env: &Interval,
    limit: f64,
    trust: f64,
) -> Result<(Vec<f64>, Vec<f64>), CompensateError> {
    let n = nodes.len();
    let (mut lo, mut hi) = (vec![0.0; 3 * n], vec![0.0; 3 * n]);
    for (k, &(p, t, f)) in nodes.iter().enumerate() {
        // φ: every desired φ in the envelope must stay in range: φ + dφ ∈ range.
        let per = [
            (range.psi.lo - p, range.psi.hi - p),
            (range.theta.lo - t, range.theta.hi - t),
            match f {
                Some(f) => (range.phi.lo - f, range.phi.hi - f),
                None => (range.phi.lo - phi_env.lo, range.phi.hi - phi_env.hi),
            },
        ];
        for (c, joint) in Joint::ALL.iter().enumerate() {
            debug_assert_eq!(joint.index(), c);
            let l = per[c].0.max(-limit).max(u[k][c] - trust);
            let h = per[c].1.min(limit).min(u[k][c] + trust);
            if l > h + 1e-15 {
                return Err(CompensateError::Infeasible {
                    node_deg: [p.to_degrees(), t.to_degrees()],
                    phi_deg: f.map(f64::to_degrees),
                    joint: *joint,
                    lo_deg: l.to_degrees(),
                    hi_deg: h.to_degrees(),
                });
            }
            lo[3 * k + c] = l.min(h);
            hi[3 * k + c] = h;
        }
    }
    Ok((lo, hi))
}

/// The φ table of the (ψ, θ) offsets `u`, given the exact pitch error `pitch` (rad) at
/// each evaluation point with no φ shift and, unless worse is allowed, the uncompensated
/// errors `before`.
///
/// The pitch error at a desired φ is `pitch + dφ(φ)`, the same shift at every (ψ, θ).
/// The target shift c is the one that centres the pitch errors (the lowest worst pitch),
/// moved into what keeps every axis no worse and the offset limit. At each φ the shift is
/// c clamped into what the joint range allows there, φ + dφ(ψ, θ) + dφ(φ) ∈ range at every
/// node: [lo − φ − min dφ(ψ, θ), hi − φ − max dφ(ψ, θ)], which holds 0 because the
/// (ψ, θ) offsets keep the whole envelope in range on their own. That clamp is piecewise
/// linear in φ with kinks where the range stops binding; the table's nodes are the
/// envelope's ends and those kinks, so linear interpolation gives it exactly: every
/// desired φ at which the shift c is reachable at every node gets it.
///
/// With a φ scale error k_φ the pitch error at a desired φ is
/// `pitch + k_φ·(φ − φ₀) + (1 + k_φ)·dφ(φ)` (φ₀ the envelope's low end, where
/// `pitch` was evaluated), so the target shift is c − k_φ·(φ − φ₀)/(1 + k_φ),
/// linear in φ; its kinks against the range move accordingly.
pub(super) fn phi_table(
    u: &[[f64; 3]],
    pitch: &[f64],
    before: Option<&[[f64; 3]]>,
    rig: &Rig,
    limit: f64,
    kphi: f64,
) -> Result<PhiTable, CompensateError> {
    let span = |v: &mut dyn Iterator<Item = f64>| {
        v.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
            (l.min(x), h.max(x))
        })
    };
    let (amin, amax) = span(&mut u.iter().map(|o| o[2]));
    let (pmin, pmax) = span(&mut pitch.iter().copied());
    let mut c = -0.5 * (pmin + pmax);
    if let Some(b) = before {
        // |pitch_j + c| ≤ |before_j| + ε at every point, ε inside the promise.
        let eps = arcsec_to_rad(CAP_MARGIN_ARCSEC);
        let (lo, hi) = b
            .iter()
            .zip(pitch)
            .fold((f64::NEG_INFINITY, f64::INFINITY), |(lo, hi), (b, &p)| {
                (lo.max(-b[2].abs() - eps - p), hi.min(b[2].abs() + eps - p))
            });
        c = if lo <= hi { c.clamp(lo, hi) } else { 0.0 };
    }
    c = c.clamp(-limit - amin, limit - amax);
    let (range, env) = (rig.joint_range.phi, rig.envelope.phi);
    let slope = -kphi / (1.0 + kphi);
    let target = |f: f64| (c + slope * (f - env.lo)).clamp(-limit - amin, limit - amax);
    let at = |f: f64| {
        target(f).clamp(
            range.lo - f - amin,
            (range.hi - f - amax).max(range.lo - f - amin),
        )
    };
    let gap = 1e-9;
    let mut nodes = vec![env.lo];
    // Where c + slope·(f − φ₀) + f meets lo − amin or hi − amax; and where the
    // target meets the offset limit.
    let meet = |edge: f64| (edge - c + slope * env.lo) / (1.0 + slope);
    let mut kinks = vec![meet(range.lo - amin), meet(range.hi - amax)];
    if slope != 0.0 {
        kinks.push((-limit - amin - c) / slope + env.lo);
        kinks.push((limit - amax - c) / slope + env.lo);
    }
    for kink in kinks {
        if kink > env.lo + gap && kink < env.hi - gap && !nodes.contains(&kink) {
            nodes.push(kink);
        }
    }
    nodes.push(env.hi.max(env.lo + gap));
    nodes.sort_by(|a, b| a.total_cmp(b));
    let values = nodes.iter().map(|&f| at(f)).collect();
    PhiTable::new(nodes, values)
}
