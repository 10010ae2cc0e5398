//! The Newton baseline: each node's command found by inverting the calibrated chain,
//! clipped into the joint range, for comparison with the convex table.

use super::context::evaluate_table;
use super::error_model::ErrorModel;
use super::solve::Compensation;
use super::table::CompensationTable;
use super::CompensateError;
use crate::grid::Grid2;
use crate::model::{JointAngles, ModelKind, RigParams};
use crate::rig::{Interval, JointBox, Rig};
use crate::terms::PreparedChain;
use nalgebra::Vector3;
use rayon::prelude::*;

/// The Newton baseline, measured as a compensation measures its own table.
#[derive(Debug, Clone, PartialEq)]
pub struct Baseline {
    /// The baseline's table.
    pub table: CompensationTable,
    /// Nodes whose command was clipped into the joint range.
    pub clipped: usize,
    /// Its worst case at the evaluation points (arcsec; weighted axis or angle).
    pub worst_arcsec: f64,
    /// Its mean cost at the evaluation points (arcsec).
    pub mean_arcsec: f64,
    /// Where it breaks the joint range, the offset limit or the smoothness limit.
    pub notes: Vec<String>,
}

/// The Newton baseline on a compensation's nodes, for comparison with its table.
///
/// ```
/// use dockcal::compensate::{baseline, compensate, CompensationSettings};
/// use dockcal::model::{ModelKind, RigParams};
/// let pr = dockcal::io::Problem::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/problems/paper-rig.toml"))).unwrap();
/// let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let s = CompensationSettings { grid_spacing_deg: 5.0, ..Default::default() };
/// let c = compensate(&rig, ModelKind::Exact, &pr.rig, &s).unwrap();
/// let b = baseline(&c, &rig, ModelKind::Exact, &pr.rig).unwrap();
/// // With room to spare in the joint range nothing is clipped, and the convex table is no worse.
/// assert!(b.clipped == 0 && b.notes.is_empty());
/// assert!(c.worst_after_arcsec <= b.worst_arcsec + 1e-3);
/// ```
pub fn baseline(
    c: &Compensation,
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
) -> Result<Baseline, CompensateError> {
    let s = &c.settings;
    let chain = ErrorModel::from_settings(params, model, s).chain();
    let (table, clipped) = newton_chain(&chain, &c.table, &rig.joint_range, &rig.envelope.phi)?;
    let (worst_arcsec, mean_arcsec) = evaluate_table(&table, params, model, rig, s);
    let mut notes = Vec::new();
    if clipped > 0 {
        notes.push(format!(
            "the baseline was clipped into the joint range at {clipped} nodes"
        ));
    }
    if table.max_abs_offset() > s.offset_limit_deg.to_radians() {
        notes.push(format!(
            "the baseline breaks the offset limit: {:.6} deg > {} deg",
            table.max_abs_offset().to_degrees(),
            s.offset_limit_deg
        ));
    }
    if table.max_step() > s.smoothness_limit_deg.to_radians() {
        notes.push(format!(
            "the baseline breaks the smoothness limit: {:.6} deg > {} deg",
            table.max_step().to_degrees(),
            s.smoothness_limit_deg
        ));
    }
    Ok(Baseline {
        table,
        clipped,
        worst_arcsec,
        mean_arcsec,
        notes,
    })
}

/// The baseline: at each node, Newton's method inverts the calibrated chain
/// (command c with attitude(c) = ideal attitude(s)), then the command is
/// clipped into the joint range. Returns the table and how many nodes were clipped;
/// an error when the rig gives offsets that are not finite.
///
/// ```
/// use dockcal::compensate::newton_baseline;
/// use dockcal::grid::Grid2;
/// use dockcal::rig::{Interval, JointBox};
/// use dockcal::model::{JointAngles, ModelKind, RigParams};
/// let rig = RigParams::from_arcsec(25.0, -18.0, 12.0, -9.0, 6.0);
/// let g = Grid2::new(vec![0.05, 0.1], vec![0.05, 0.1]).unwrap();
/// let iv = Interval { lo: -0.1, hi: 0.3 };
/// let (t, clipped) = newton_baseline(&rig, ModelKind::Exact, &g, &JointBox { psi: iv, theta: iv, phi: iv }, &Interval { lo: 0.0, hi: 0.1 }).unwrap();
/// assert_eq!(clipped, 0);
/// let d = JointAngles::new(0.1, 0.1, 0.0);
/// let e = dockcal::compensate::attitude_error(&dockcal::compensate::ErrorModel::new(rig, ModelKind::Exact), &t.command(&d), &d);
/// assert!(e.iter().all(|x| x.abs() < 1e-12));
/// ```
pub fn newton_baseline(
    params: &RigParams,
    model: ModelKind,
    nodes: &Grid2,
    range: &JointBox,
    phi_env: &Interval,
) -> Result<(CompensationTable, usize), CompensateError> {
    let chain = ErrorModel::new(*params, model).chain();
    newton_chain(
        &chain,
        &CompensationTable::zero(nodes.clone()),
        range,
        phi_env,
    )
}

/// [`newton_baseline`] of the rig `chain` on the nodes of `shape` ((ψ, θ) or 3-D).
fn newton_chain(
    chain: &PreparedChain,
    shape: &CompensationTable,
    range: &JointBox,
    phi_env: &Interval,
) -> Result<(CompensationTable, usize), CompensateError> {
    let ideal = RigParams::ideal();
    let results: Vec<([f64; 3], bool)> = shape
        .nodes()
        .par_iter()
        .map(|&(p, t, f)| {
            let phi = f.unwrap_or(phi_env.lo);
            let d = JointAngles::new(p, t, phi);
            let target = ModelKind::Exact.attitude(&ideal, &d);
            let mut c = d;
            for _ in 0..20 {
                let (att, jac) = chain.joint_jacobian(&c);
                let r = att.minus(&target);
                let step = jac
                    .lu()
                    .solve(&Vector3::new(r[0], r[1], r[2]))
                    .unwrap_or_else(Vector3::zeros);
                c = JointAngles::new(c.psi - step[0], c.theta - step[1], c.phi - step[2]);
                if step.amax() < 1e-15 {
                    break;
                }
            }
            let clip = |x: f64, iv: &Interval| x.clamp(iv.lo, iv.hi);
            // The φ offset of a (ψ, θ) node serves every desired φ in the envelope: keep both
            // ends in range; a 3-D node's serves its own φ.
            let dphi = match f {
                None => (c.phi - phi).clamp(range.phi.lo - phi_env.lo, range.phi.hi - phi_env.hi),
                Some(_) => clip(c.phi, &range.phi) - phi,
            };
            let cc = JointAngles::new(
                clip(c.psi, &range.psi),
                clip(c.theta, &range.theta),
                phi + dphi,
            );
            let clipped = cc != c;
            ([cc.psi - p, cc.theta - t, dphi], clipped)
        })
        .collect();
    let clipped = results.iter().filter(|r| r.1).count();
    let offsets = results.into_iter().map(|r| r.0).collect();
    let table = match shape.phi_nodes() {
        Some(f) => CompensationTable::new_3d(shape.grid().clone(), f.to_vec(), offsets)?,
        None => CompensationTable::new(shape.grid().clone(), offsets)?,
    };
    Ok((table, clipped))
}
