//! The compensation driver: check the inputs, run the stages of the sequential convex
//! programming, and finish the table (with its φ table) and its figures.

use super::bounds::{phi_table, CAP_MARGIN_ARCSEC, NO_WORSE_ARCSEC};
use super::context::{refine, refine_1d, Context, Figures};
use super::error_model::{attitude_error, ErrorModel};
use super::scp::{Iterate, Scp, SolveRecord};
use super::settings::CompensationSettings;
use super::table::CompensationTable;
use super::worst::{worst_over, WorstWorsening};
use super::CompensateError;
use crate::grid::Grid2;
use crate::model::{arcsec_to_rad, rad_to_arcsec, Axis, JointAngles, ModelKind, RigParams};
use crate::rig::Rig;
use crate::settings::Validate;
use rayon::prelude::*;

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

/// The compensation itself, for settings already checked. Unless worse is allowed, the
/// table is then searched for points between the evaluation points where it makes an
/// axis worse than no table beyond the promise ([`super::worst`]); such points join the
/// evaluation points and the stages run again (from no offsets, where every cap holds),
/// at most `repair_rounds` times; a table still worse is refused.
fn compensate_unchecked(
    params: &RigParams,
    model: ModelKind,
    rig: &Rig,
    s: &CompensationSettings,
    progress: &mut dyn FnMut(&SolveRecord),
) -> Result<Compensation, CompensateError> {
    let corrected = ErrorModel::from_settings(params, model, s);
    corrected.check()?;
    let mut extra: Vec<JointAngles> = Vec::new();
    let mut solves = Vec::new();
    for round in 0.. {
        let mut r = compensate_with(&corrected, rig, s, &extra, progress)?;
        solves.append(&mut r.solves);
        r.solves = std::mem::take(&mut solves);
        if s.allow_worse || s.repair_rounds == 0 {
            return Ok(r);
        }
        let (worst, more) = made_worse(&r.table, &corrected, rig, s);
        let lim = arcsec_to_rad(NO_WORSE_ARCSEC);
        let Some(a) = (0..3)
            .filter(|&a| worst[a].by > lim)
            .max_by(|&a, &b| worst[a].by.total_cmp(&worst[b].by))
        else {
            return Ok(r);
        };
        if round == s.repair_rounds {
            let at = worst[a].at;
            return Err(CompensateError::MadeWorse {
                axis: Axis::ALL[a],
                by_arcsec: rad_to_arcsec(worst[a].by),
                at_deg: [at.psi, at.theta, at.phi].map(f64::to_degrees),
                rounds: round,
            });
        }
        solves = std::mem::take(&mut r.solves);
        extra.extend(more);
    }
    unreachable!("the repair rounds end in a return")
}

/// The worst worsening per axis of `table` over the verification grid and between its
/// points, and the points to add to the programs: the verification points worse than
/// no table beyond the caps' margin, and the worst found per axis beyond the promise.
fn made_worse(
    table: &CompensationTable,
    rig_model: &ErrorModel,
    rig: &Rig,
    s: &CompensationSettings,
) -> ([WorstWorsening; 3], Vec<JointAngles>) {
    let density = s.verification_density.max(4);
    let grid = refine(table.grid(), density);
    let phi = match table.phi_nodes() {
        Some(f) => refine_1d(f, density),
        None => table.phi_slices(rig.envelope.phi.lo),
    };
    let pts: Vec<JointAngles> = phi
        .iter()
        .flat_map(|&f| grid.nodes().map(move |(p, t)| JointAngles::new(p, t, f)))
        .collect();
    let (before, after): (Vec<[f64; 3]>, Vec<[f64; 3]>) = pts
        .par_iter()
        .map(|d| {
            (
                attitude_error(rig_model, d, d),
                attitude_error(rig_model, &table.command(d), d),
            )
        })
        .unzip();
    let worst = worst_over(table, rig_model, &grid, &phi, &before, &after);
    let (cap, lim) = (
        arcsec_to_rad(CAP_MARGIN_ARCSEC),
        arcsec_to_rad(NO_WORSE_ARCSEC),
    );
    let phi0 = rig.envelope.phi.lo;
    // A (ψ, θ) table's points sit at the lowest φ with no φ shift; a 3-D table's where found.
    let at = |d: JointAngles| match table.is_3d() {
        true => d,
        false => JointAngles::new(d.psi, d.theta, phi0),
    };
    let mut more: Vec<JointAngles> = pts
        .iter()
        .zip(before.iter().zip(&after))
        .filter(|(_, (b, e))| (0..3).any(|a| e[a].abs() > b[a].abs() + cap))
        .map(|(d, _)| at(*d))
        .collect();
    more.extend(worst.iter().filter(|w| w.by > lim).map(|w| at(w.at)));
    (worst, more)
}

/// The stages over the evaluation points of the settings and the points `extra`.
fn compensate_with(
    corrected: &ErrorModel,
    rig: &Rig,
    s: &CompensationSettings,
    extra: &[JointAngles],
    progress: &mut dyn FnMut(&SolveRecord),
) -> Result<Compensation, CompensateError> {
    let shape = s.table_shape(&rig.envelope);
    let nodes = shape.grid().clone();
    let evaluation = refine(&nodes, s.evaluation_density);
    let mut ctx = Context::for_shape(corrected, s, &shape, &evaluation, rig.envelope.phi.lo);
    ctx.add_points(&shape, extra);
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
