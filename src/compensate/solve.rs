//! The compensation driver: check the inputs, run the stages of the sequential convex
//! programming, and finish the table (with its φ table) and its figures.

use super::bounds::phi_table;
use super::context::{refine, refine_1d, Context, Figures};
use super::error_model::ErrorModel;
use super::scp::{Iterate, Scp, SolveRecord};
use super::settings::CompensationSettings;
use super::table::CompensationTable;
use super::CompensateError;
use crate::grid::Grid2;
use crate::model::{rad_to_arcsec, ModelKind, RigParams};
use crate::rig::Rig;
use crate::settings::Validate;

/// The result of a compensation.
#[derive(Debug, Clone)]
pub struct Compensation {
    /// The table.
    pub table: CompensationTable,
    /// The evaluation points (ψ, θ).
    pub evaluation: Grid2,
    /// The evaluation points' φ of a 3-D table (each with every (ψ, θ) of `evaluation`).
    pub evaluation_phi: Option<Vec<f64>>,
    /// Worst case at the evaluation points without compensation (arcsec; weighted axis or angle).
    pub worst_before_arcsec: f64,
    /// Worst case after the first stage (arcsec).
    pub worst_first_stage_arcsec: f64,
    /// Worst case with the final table (arcsec).
    pub worst_after_arcsec: f64,
    /// Each axis's worst |error| at the evaluation points without compensation (arcsec).
    pub axis_worst_before_arcsec: [f64; 3],
    /// Each axis's worst |error| after the first stage (arcsec).
    pub axis_worst_first_stage_arcsec: [f64; 3],
    /// Each axis's worst |error| with the final table (arcsec).
    pub axis_worst_after_arcsec: [f64; 3],
    /// Mean over points of the third stage's cost with the final table (arcsec): the mean
    /// weighted |axis error| (axis objective) or the mean rotation angle (angle objective).
    pub mean_after_arcsec: f64,
    /// The same mean without compensation (arcsec).
    pub mean_before_arcsec: f64,
    /// The worst case predicted by the last linearisation (arcsec).
    pub linearised_worst_arcsec: f64,
    /// Every solve.
    pub solves: Vec<SolveRecord>,
    /// Whether the worst case converged within the tolerance.
    pub converged: bool,
    /// Settings used.
    pub settings: CompensationSettings,
}

/// Finds the compensation table for a calibrated rig over a problem's envelope.
pub fn compensate(
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
    s: &CompensationSettings,
) -> Result<Compensation, CompensateError> {
    compensate_observed(params, model, rig, s, &mut |_| {})
}

/// [`compensate`], calling `progress` after every solve.
pub fn compensate_observed(
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
    s: &CompensationSettings,
    progress: &mut dyn FnMut(&SolveRecord),
) -> Result<Compensation, CompensateError> {
    s.validate()?;
    s.check_size(&rig.envelope)?;
    compensate_unchecked(params, model, rig, s, progress)
}

/// The compensation itself, for settings already checked.
fn compensate_unchecked(
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
    s: &CompensationSettings,
    progress: &mut dyn FnMut(&SolveRecord),
) -> Result<Compensation, CompensateError> {
    let corrected = ErrorModel::from_settings(params, model, s);
    corrected.check()?;
    let shape = s.table_shape(&rig.envelope);
    let nodes = shape.grid().clone();
    let evaluation = refine(&nodes, s.evaluation_density);
    let ctx = Context::for_shape(&corrected, s, &shape, &evaluation, rig.envelope.phi.lo);
    let u = vec![[0.0; 3]; shape.offsets().len()];
    let fig0 = ctx.figures(&u);
    let before = (!s.allow_worse).then(|| fig0.errors.clone());
    let mut it = Iterate {
        u,
        fig: fig0.clone(),
        trust: s.trust_region_deg.to_radians(),
        lin_worst: fig0.worst,
        converged: false,
    };
    let edges = shape.neighbours();
    let mut scp = Scp {
        active: vec![false; ctx.points.len()],
        ctx,
        nodes: shape.nodes(),
        smooth_on: vec![false; edges.len()],
        edges,
        rig,
        s,
        progress,
        solves: Vec::new(),
        before,
    };
    scp.first_stage(&mut it)?;
    let first = it.fig.worst;
    let first_axis = it.fig.axis_worst;
    scp.later_stages(&mut it, first)?;
    let (table, fin) = finish_table(&scp, &shape, it.u.clone(), &it.fig)?;
    let solves = scp.solves;
    Ok(Compensation {
        evaluation_phi: table
            .phi_nodes()
            .map(|f| refine_1d(f, s.evaluation_density)),
        table,
        evaluation,
        worst_before_arcsec: rad_to_arcsec(fig0.worst),
        worst_first_stage_arcsec: rad_to_arcsec(first),
        worst_after_arcsec: rad_to_arcsec(fin.worst),
        axis_worst_before_arcsec: fig0.axis_worst.map(rad_to_arcsec),
        axis_worst_first_stage_arcsec: first_axis.map(rad_to_arcsec),
        axis_worst_after_arcsec: fin.axis_worst.map(rad_to_arcsec),
        mean_after_arcsec: rad_to_arcsec(fin.mean),
        mean_before_arcsec: rad_to_arcsec(fig0.mean),
        linearised_worst_arcsec: rad_to_arcsec(it.lin_worst),
        solves,
        converged: it.converged,
        settings: s.clone(),
    })
}

/// The table of the stages' offsets `u` on the nodes of `shape`, and its exact figures: a
/// 3-D table as it is (its φ offsets follow φ at its own nodes), a (ψ, θ) table with its φ
/// table made from the exact pitch errors `fig`.
fn finish_table(
    scp: &Scp<'_>,
    shape: &CompensationTable,
    u: Vec<[f64; 3]>,
    fig: &Figures,
) -> Result<(CompensationTable, Figures), CompensateError> {
    let nodes = shape.grid().clone();
    if let Some(f) = shape.phi_nodes() {
        let fin = scp.ctx.figures(&u);
        return Ok((CompensationTable::new_3d(nodes, f.to_vec(), u)?, fin));
    }
    let s = scp.s;
    let pitch: Vec<f64> = fig.errors.iter().map(|e| e[2]).collect();
    let phi = phi_table(
        &u,
        &pitch,
        scp.before.as_deref(),
        scp.rig,
        s.offset_limit_deg.to_radians(),
        s.joint_scale[2],
    )?;
    let fin = scp.ctx.figures_table(&u, Some(&phi));
    Ok((CompensationTable::new(nodes, u)?.with_phi_table(phi), fin))
}
