//! The paper's worst-case attitude error analysis (Section 4, Table 3, Fig. 7).
//!
//! At each setpoint (ψ₁, θ₁, φ₁ = 0), the rig carries the kinematic errors
//! of Table 2 as joint biases (Δψ, Δθ; Δφ = 0) and a non-orthogonality
//! (δ₁, δ₂) at one of the four corners (±d, ±d). The error is the attitude
//! of that rig minus the attitude of the ideal rig at the same commands.
//! Per axis, the worst case is the signed value of largest magnitude over the
//! four corners. (The error is affine in δ to first order, so the corners
//! bound the square.)

use crate::grid::Grid2;
use crate::model::{JointAngles, ModelKind, RigParams};
use crate::rig::JointBox;
use crate::rig::{KinematicError, PrintedError};
use rayon::prelude::*;

/// What can go wrong in the analysis.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// The kinematic-error table does not form a full rectangular grid.
    #[error("the kinematic-error table is not a full rectangular grid of (psi, theta): {0}")]
    NotAGrid(#[from] crate::grid::GridError),
    /// The table's rows do not fill the grid of its distinct (ψ, θ).
    #[error("the kinematic-error table is not a full rectangular grid of (psi, theta): {rows} rows for {nx} x {ny} nodes")]
    Incomplete {
        /// Rows in the table.
        rows: usize,
        /// Distinct ψ.
        nx: usize,
        /// Distinct θ.
        ny: usize,
    },
    /// A group lies off the grid's nodes.
    #[error("the kinematic-error table is not a full rectangular grid of (psi, theta): a group is not on a node")]
    OffNode,
    /// An angle lies outside the model's domain.
    #[error("setpoint psi = {psi_deg} deg, theta = {theta_deg} deg: {source}")]
    Domain {
        /// ψ (deg).
        psi_deg: f64,
        /// θ (deg).
        theta_deg: f64,
        /// Why.
        source: crate::model::DomainError,
    },
}

/// Signed worst-case error per axis `[Δγ, Δα, Δβ]` (rad) at one setpoint.
///
/// ```
/// use dockcal::analysis::worst_case;
/// use dockcal::model::{arcsec_to_rad, rad_to_arcsec, ModelKind};
/// // At psi = 0 a tilt of the yaw axis has no effect: only the biases act.
/// let w = worst_case(ModelKind::Exact, 0.0, 0.1, 0.0, 0.0, arcsec_to_rad(30.0)).unwrap();
/// assert!(w.iter().all(|e| rad_to_arcsec(e.abs()) < 1e-9));
/// ```
pub fn worst_case(
    model: ModelKind,
    psi: f64,
    theta: f64,
    dpsi: f64,
    dtheta: f64,
    d: f64,
) -> Result<[f64; 3], AnalysisError> {
    let cmd = JointAngles::new(psi, theta, 0.0);
    for j in [cmd, JointAngles::new(psi + dpsi, theta + dtheta, 0.0)] {
        j.check_domain().map_err(|source| AnalysisError::Domain {
            psi_deg: psi.to_degrees(),
            theta_deg: theta.to_degrees(),
            source,
        })?;
    }
    let ideal = model.attitude(&RigParams::ideal(), &cmd);
    let mut worst = [0.0f64; 3];
    for (s1, s2) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
        let p = RigParams {
            delta1: s1 * d,
            delta2: s2 * d,
            bias_psi: dpsi,
            bias_theta: dtheta,
            bias_phi: 0.0,
        };
        let e = model.attitude(&p, &cmd).minus(&ideal);
        for k in 0..3 {
            if e[k].abs() > worst[k].abs() {
                worst[k] = e[k];
            }
        }
    }
    Ok(worst)
}

/// The worst case at one of the paper's groups, both models, beside the printed Table 3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupWorstCase {
    /// ψ₁ (rad).
    pub psi: f64,
    /// θ₁ (rad).
    pub theta: f64,
    /// Exact chain `[Δγ, Δα, Δβ]` (rad).
    pub exact: [f64; 3],
    /// Closed form `[Δγ, Δα, Δβ]` (rad).
    pub closed: [f64; 3],
    /// The paper's printed `[Δγ, Δα]` (rad), where Table 3 has the group.
    pub paper: Option<[f64; 2]>,
}

/// The worst case at every group of Table 2, beside Table 3 where given.
///
/// ```
/// use dockcal::analysis::group_worst_cases;
/// use dockcal::rig::KinematicError;
/// let t2 = [KinematicError { psi: 0.1, theta: 0.1, dpsi: 0.0, dtheta: 0.0 }];
/// let g = group_worst_cases(&t2, None, dockcal::model::arcsec_to_rad(30.0)).unwrap();
/// assert!(g[0].paper.is_none());
/// ```
pub fn group_worst_cases(
    table2: &[KinematicError],
    table3: Option<&[PrintedError]>,
    d: f64,
) -> Result<Vec<GroupWorstCase>, AnalysisError> {
    table2
        .iter()
        .map(|g| {
            let paper = table3.and_then(|t| {
                t.iter()
                    .find(|p| (p.psi - g.psi).abs() < 1e-9 && (p.theta - g.theta).abs() < 1e-9)
                    .map(|p| [p.dyaw, p.droll])
            });
            Ok(GroupWorstCase {
                psi: g.psi,
                theta: g.theta,
                exact: worst_case(ModelKind::Exact, g.psi, g.theta, g.dpsi, g.dtheta, d)?,
                closed: worst_case(ModelKind::Closed, g.psi, g.theta, g.dpsi, g.dtheta, d)?,
                paper,
            })
        })
        .collect()
}

/// The largest |worst-case error| per axis `[Δγ, Δα, Δβ]` over the groups, exact chain (rad).
///
/// ```
/// use dockcal::analysis::{group_worst_cases, largest_at_groups};
/// use dockcal::rig::KinematicError;
/// let t2 = [0.05, 0.1].map(|p| KinematicError { psi: p, theta: 0.1, dpsi: 1e-5, dtheta: 0.0 });
/// let g = group_worst_cases(&t2, None, dockcal::model::arcsec_to_rad(30.0)).unwrap();
/// let l = largest_at_groups(&g);
/// assert_eq!(l[0], g[0].exact[0].abs().max(g[1].exact[0].abs()));
/// ```
pub fn largest_at_groups(groups: &[GroupWorstCase]) -> [f64; 3] {
    std::array::from_fn(|k| groups.iter().map(|g| g.exact[k].abs()).fold(0.0, f64::max))
}

/// Kinematic errors over (ψ, θ), bilinear between the groups, constant beyond them.
#[derive(Debug, Clone)]
pub struct KinematicErrorField {
    grid: Grid2,
    dpsi: Vec<f64>,
    dtheta: Vec<f64>,
}

impl KinematicErrorField {
    /// Builds the field from Table 2; its groups must form a full rectangular grid.
    pub fn from_table2(t: &[KinematicError]) -> Result<Self, AnalysisError> {
        let axis = |f: fn(&KinematicError) -> f64| {
            let mut v: Vec<f64> = t.iter().map(f).collect();
            v.sort_by(|a, b| a.total_cmp(b));
            v.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
            v
        };
        let grid =
            Grid2::new(axis(|k| k.psi), axis(|k| k.theta)).map_err(AnalysisError::NotAGrid)?;
        if grid.len() != t.len() {
            return Err(AnalysisError::Incomplete {
                rows: t.len(),
                nx: grid.xs().len(),
                ny: grid.ys().len(),
            });
        }
        let (mut dpsi, mut dtheta) = (vec![0.0; grid.len()], vec![0.0; grid.len()]);
        for k in t {
            let s = grid.stencil(k.psi, k.theta);
            let node = s
                .iter()
                .find(|p| p.1 > 1.0 - 1e-9)
                .map(|p| p.0)
                .ok_or(AnalysisError::OffNode)?;
            dpsi[node] = k.dpsi;
            dtheta[node] = k.dtheta;
        }
        Ok(Self { grid, dpsi, dtheta })
    }

    /// (Δψ, Δθ) at (ψ, θ) (rad).
    pub fn at(&self, psi: f64, theta: f64) -> (f64, f64) {
        (
            self.grid.interpolate(&self.dpsi, psi, theta),
            self.grid.interpolate(&self.dtheta, psi, theta),
        )
    }
}

/// The dense sweep of the envelope (the role of the paper's Fig. 7).
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The sweep's points (ψ, θ) (rad).
    pub grid: Grid2,
    /// Exact chain, per axis, values over `grid` (x-major, rad).
    pub exact: [Vec<f64>; 3],
    /// Closed form, per axis, values over `grid` (x-major, rad).
    pub closed: [Vec<f64>; 3],
}

impl Sweep {
    /// The largest |error| per axis of one model's sweep, with the (ψ, θ) where it occurs.
    pub fn worst(values: &[Vec<f64>; 3], grid: &Grid2) -> [(f64, f64, f64); 3] {
        let nodes: Vec<(f64, f64)> = grid.nodes().collect();
        std::array::from_fn(|k| {
            let (i, v) = values[k]
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .map(|(i, v)| (i, *v))
                .unwrap_or((0, 0.0));
            (v, nodes[i].0, nodes[i].1)
        })
    }
}

/// Sweeps the envelope's (ψ, θ) on an `n × n` grid for the worst case per axis,
/// with the kinematic errors interpolated from Table 2.
///
/// ```
/// use dockcal::analysis::{sweep_envelope, KinematicErrorField};
/// use dockcal::rig::KinematicError;
/// use dockcal::rig::{Interval, JointBox};
/// let t2: Vec<_> = [0.0, 0.1].iter().flat_map(|&p| [0.0, 0.1].map(move |t|
///     KinematicError { psi: p, theta: t, dpsi: 1e-5, dtheta: 0.0 })).collect();
/// let field = KinematicErrorField::from_table2(&t2).unwrap();
/// let iv = Interval { lo: 0.0, hi: 0.1 };
/// let s = sweep_envelope(&field, &JointBox { psi: iv, theta: iv, phi: iv }, 5, 1e-4).unwrap();
/// assert_eq!(s.exact[0].len(), 25);
/// ```
pub fn sweep_envelope(
    field: &KinematicErrorField,
    envelope: &JointBox,
    n: usize,
    d: f64,
) -> Result<Sweep, AnalysisError> {
    let grid = Grid2::new(envelope.psi.linspace(n), envelope.theta.linspace(n))
        .map_err(AnalysisError::NotAGrid)?;
    let nodes: Vec<(f64, f64)> = grid.nodes().collect();
    let rows: Vec<([f64; 3], [f64; 3])> = nodes
        .par_iter()
        .map(|&(psi, theta)| {
            let (dpsi, dtheta) = field.at(psi, theta);
            Ok((
                worst_case(ModelKind::Exact, psi, theta, dpsi, dtheta, d)?,
                worst_case(ModelKind::Closed, psi, theta, dpsi, dtheta, d)?,
            ))
        })
        .collect::<Result<_, AnalysisError>>()?;
    let per_axis = |m: usize| -> [Vec<f64>; 3] {
        std::array::from_fn(|k| {
            rows.iter()
                .map(|r| if m == 0 { r.0[k] } else { r.1[k] })
                .collect()
        })
    };
    Ok(Sweep {
        exact: per_axis(0),
        closed: per_axis(1),
        grid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{arcsec_to_rad, rad_to_arcsec};

    /// First order in δ, the tilt's effect is linear: the corners' errors
    /// minus the bias-only error must be ± a pair of linear responses.
    #[test]
    fn corners_are_antisymmetric_to_first_order() {
        let d = arcsec_to_rad(30.0);
        let j = JointAngles::from_deg(6.0, 8.0, 0.0);
        let m = ModelKind::Exact;
        let at = |s1: f64, s2: f64| {
            m.attitude(&RigParams::from_array([s1 * d, s2 * d, 0.0, 0.0, 0.0]), &j)
                .to_array()
        };
        let (pp, mm) = (at(1.0, 1.0), at(-1.0, -1.0));
        let c = at(0.0, 0.0);
        for k in 0..3 {
            let asym = (pp[k] - c[k]) + (mm[k] - c[k]);
            assert!(rad_to_arcsec(asym.abs()) < 1e-3, "axis {k}: {asym}");
        }
    }

    /// A tilt of d alone moves the attitude by at most a few arc-seconds (docs/MODEL.md §7 and erratum 5).
    #[test]
    fn tilt_alone_stays_below_six_arcsec() {
        let d = arcsec_to_rad(30.0);
        let mut worst: f64 = 0.0;
        for i in 0..=20 {
            for j in 0..=20 {
                let (p, t) = ((i as f64 * 0.5).to_radians(), (j as f64 * 0.5).to_radians());
                let w = worst_case(ModelKind::Exact, p, t, 0.0, 0.0, d).unwrap();
                worst = worst.max(w.iter().fold(0.0, |a, e| a.max(e.abs())));
            }
        }
        let w = rad_to_arcsec(worst);
        eprintln!("a 30\" tilt alone moves the attitude by at most {w:.3}\" over 0-10 deg");
        assert!(w > 1.0 && w < 6.5, "{w}");
    }

    /// With no tilt the worst case is the bias-only error of Eq. 20, computed independently.
    #[test]
    fn zero_tilt_matches_eq20() {
        let (p, t, dp, dt) = (
            4f64.to_radians(),
            6f64.to_radians(),
            0.004f64.to_radians(),
            0.0035f64.to_radians(),
        );
        let w = worst_case(ModelKind::Exact, p, t, dp, dt, 0.0).unwrap();
        let eq20 = |p: f64, t: f64| {
            [
                (p.tan() / t.cos()).atan(),
                (t.sin() * p.cos()).asin(),
                -(t.tan() * p.sin()).atan(),
            ]
        };
        let (a, b) = (eq20(p + dp, t + dt), eq20(p, t));
        for k in 0..3 {
            assert!((w[k] - (a[k] - b[k])).abs() < 1e-14);
        }
    }
}
