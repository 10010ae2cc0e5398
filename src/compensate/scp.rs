//! The sequential convex programming: linearise, solve with Clarabel within a trust
//! region, accept a step when the exact model agrees, and add constraint rows only
//! where a solution broke them.

use super::bounds::{node_bounds, CAP_MARGIN_ARCSEC, NO_WORSE_ARCSEC};
use super::context::{Context, Figures};
use super::lp::{self, LpInput, LpOutput, Program, SolveStage, SolveStatus};
use super::settings::CompensationSettings;
use super::CompensateError;
use crate::model::{arcsec_to_rad, rad_to_arcsec};
use crate::rig::Rig;
use serde::{Deserialize, Serialize};

/// Where the sequential convex programming stands: the offsets, their figures and the trust region.
pub(super) struct Iterate {
    pub(super) u: Vec<[f64; 3]>,
    pub(super) fig: Figures,
    pub(super) trust: f64,
    pub(super) lin_worst: f64,
    pub(super) converged: bool,
}

/// One solve's figures.
///
/// The fields are in alphabetical order, the order of the keys in the sidecars
/// written so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveRecord {
    /// Whether the step was accepted.
    pub accepted: bool,
    /// Clarabel's iterations.
    pub clarabel_iterations: u32,
    /// The exact (nonlinear) worst case at the program's solution (arcsec).
    pub exact_worst_arcsec: f64,
    /// SCP iteration.
    pub iteration: usize,
    /// Clarabel's solve time (s).
    pub solve_time_s: f64,
    /// Stage.
    pub stage: SolveStage,
    /// Clarabel's status.
    pub status: SolveStatus,
}

/// The sequential convex programming: the problem's fixed parts, and the solves so far.
pub(super) struct Scp<'a> {
    pub(super) ctx: Context,
    /// The table's nodes (ψ, θ, φ of a 3-D table).
    pub(super) nodes: Vec<(f64, f64, Option<f64>)>,
    pub(super) edges: Vec<(usize, usize)>,
    /// The edges whose smoothness rows are in the programs (constraint generation).
    pub(super) smooth_on: Vec<bool>,
    pub(super) rig: &'a Rig,
    pub(super) s: &'a CompensationSettings,
    pub(super) progress: &'a mut dyn FnMut(&SolveRecord),
    pub(super) solves: Vec<SolveRecord>,
    /// The uncompensated |error| per point and axis (rad); `None` with `allow_worse`.
    pub(super) before: Option<Vec<[f64; 3]>>,
    /// The points whose no-axis-worse rows are in the programs. A program without a
    /// point's rows whose solution keeps the promise there is also the optimum with them,
    /// so rows are added only where a solution broke it (constraint generation).
    pub(super) active: Vec<bool>,
}

impl Scp<'_> {
    /// The caps of the no-axis-worse rows around the current errors (arcsec): the
    /// uncompensated |error| plus the margin, or the current |error| if larger, so that
    /// the current offsets are always feasible.
    fn caps(&self, current: &[[f64; 3]]) -> Option<Vec<[f64; 3]>> {
        self.before.as_ref().map(|b| {
            b.iter()
                .zip(current)
                .zip(&self.active)
                .map(|((b, c), &on)| {
                    std::array::from_fn(|a| {
                        if on {
                            (rad_to_arcsec(b[a].abs()) + CAP_MARGIN_ARCSEC)
                                .max(rad_to_arcsec(c[a].abs()) + 1e-6)
                        } else {
                            f64::INFINITY
                        }
                    })
                })
                .collect()
        })
    }

    /// Adds the rows of the points where `errors` go beyond the caps; whether any were added.
    fn activate(&mut self, errors: &[[f64; 3]]) -> bool {
        let Some(b) = &self.before else {
            return false;
        };
        let lim = arcsec_to_rad(CAP_MARGIN_ARCSEC);
        let mut added = false;
        for ((b, e), on) in b.iter().zip(errors).zip(self.active.iter_mut()) {
            if !*on && (0..3).any(|a| e[a].abs() > b[a].abs() + lim) {
                *on = true;
                added = true;
            }
        }
        added
    }

    /// Solves a program, adding the no-axis-worse rows where its solution breaks them and
    /// solving again, until it keeps them (at most 8 rounds); returns the solution and its
    /// exact figures.
    fn solve_kept(
        &mut self,
        program: Program,
        it: &Iterate,
        trust: f64,
        iteration: usize,
    ) -> Result<(LpOutput, Figures), CompensateError> {
        let mut round = 0;
        loop {
            let out = self.solve(program, it, trust)?;
            let fig = self.ctx.figures(&out.u);
            round += 1;
            if round >= 8 || !self.activate(&fig.errors) {
                return Ok((out, fig));
            }
            self.record(iteration, &out, program.stage(), fig.worst, false);
        }
    }

    /// Whether the exact errors keep the no-axis-worse promise.
    fn keeps_promise(&self, errors: &[[f64; 3]]) -> bool {
        let lim = arcsec_to_rad(NO_WORSE_ARCSEC);
        self.before.as_ref().is_none_or(|b| {
            b.iter()
                .zip(errors)
                .all(|(b, e)| (0..3).all(|a| e[a].abs() <= b[a].abs() + lim))
        })
    }

    /// Solves one program around the iterate, within its trust region. The smoothness rows
    /// of an edge enter only once a solution broke its limit (constraint generation, like the
    /// no-axis-worse rows: a solution that keeps every edge's limit without the rows of some
    /// is the optimum with them all); the extra solves' iterations and time are added up.
    fn solve(
        &mut self,
        program: Program,
        it: &Iterate,
        trust: f64,
    ) -> Result<LpOutput, CompensateError> {
        let r = self.rig;
        let limit = self.s.offset_limit_deg.to_radians();
        let lin = self.ctx.linearise(&it.u);
        let caps = self.caps(&it.fig.errors);
        let (lo, hi) = node_bounds(
            &self.nodes,
            &it.u,
            &r.joint_range,
            &r.envelope.phi,
            limit,
            trust,
        )?;
        let smooth = self.s.smoothness_limit_deg.to_radians();
        let mut spent = (0u32, 0.0f64);
        loop {
            let edges: Vec<(usize, usize)> = self
                .edges
                .iter()
                .zip(&self.smooth_on)
                .filter(|e| *e.1)
                .map(|e| *e.0)
                .collect();
            let mut out = lp::solve(&LpInput {
                n_nodes: self.nodes.len(),
                points: &lin,
                lower: &lo,
                upper: &hi,
                edges: &edges,
                smooth,
                weights: self.s.axis_weights,
                objective: self.s.objective,
                program,
                max_iter: self.s.clarabel_max_iter,
                gap_tol: 1e-3 * self.s.tolerance_arcsec,
                caps: caps.as_deref(),
            })?;
            out.iterations += spent.0;
            out.solve_time += spent.1;
            let mut added = false;
            for (&(k1, k2), on) in self.edges.iter().zip(self.smooth_on.iter_mut()) {
                let broken =
                    (0..3).any(|c| (out.u[k1][c] - out.u[k2][c]).abs() > smooth * (1.0 + 1e-9));
                if !*on && broken {
                    *on = true;
                    added = true;
                }
            }
            if !added {
                return Ok(out);
            }
            spent = (out.iterations, out.solve_time);
        }
    }

    fn record(&mut self, iteration: usize, out: &LpOutput, stage: SolveStage, w: f64, ok: bool) {
        let rec = SolveRecord {
            accepted: ok,
            clarabel_iterations: out.iterations,
            exact_worst_arcsec: rad_to_arcsec(w),
            iteration,
            solve_time_s: out.solve_time,
            stage,
            status: out.status,
        };
        (self.progress)(&rec);
        self.solves.push(rec);
    }

    /// Stage 1: minimise the worst case, re-linearising with a trust region. A step is
    /// accepted when the exact model agrees it helps and keeps the promise; the stage ends
    /// when the worst case changes by less than the tolerance or the linearisation's
    /// prediction matches the exact worst case within it (then the next step could not
    /// gain more than the tolerance).
    pub(super) fn first_stage(&mut self, it: &mut Iterate) -> Result<(), CompensateError> {
        let tol = arcsec_to_rad(self.s.tolerance_arcsec);
        for i in 1..=self.s.max_iterations {
            let (out, fig) = self.solve_kept(Program::Worst, it, it.trust, i)?;
            let accepted =
                fig.worst <= it.fig.worst + 1e-3 * tol && self.keeps_promise(&fig.errors);
            self.record(i, &out, SolveStage::Worst, fig.worst, accepted);
            if accepted {
                let change = it.fig.worst - fig.worst;
                let lin = arcsec_to_rad(out.objective);
                it.lin_worst = lin;
                // The next step could gain about the linearisation's miss: below the
                // tolerance, it would change the worst case by less than the tolerance.
                let agrees = (fig.worst - lin).abs() < tol;
                it.u = out.u;
                it.fig = fig;
                if change < tol || agrees {
                    it.converged = true;
                    break;
                }
            } else {
                it.trust /= 4.0;
                if it.trust < arcsec_to_rad(1e-4) {
                    it.converged = true;
                    break;
                }
            }
        }
        Ok(())
    }

    /// The worst case (arcsec) the later stages hold: the first stage's exact worst case
    /// (or the linearisation's value at the current offsets, if larger) plus a tenth of the
    /// tolerance, so that the current offsets are strictly feasible.
    fn hold(&self, it: &Iterate, first: f64) -> f64 {
        rad_to_arcsec(first.max(it.fig.worst)) + 0.1 * self.s.tolerance_arcsec
    }

    /// Stages 2 and 3: holding what the earlier stages reached (within a tenth of the
    /// tolerance), lower each axis's worst case, then the mean. A step is kept only if the
    /// exact figures hold within the tolerance and it improves its stage's goal.
    pub(super) fn later_stages(
        &mut self,
        it: &mut Iterate,
        first: f64,
    ) -> Result<(), CompensateError> {
        let tol = arcsec_to_rad(self.s.tolerance_arcsec);
        let trust = it.trust.max(self.s.trust_region_deg.to_radians() / 4.0);
        let w = self.s.axis_weights;
        let axis_sum = |f: &Figures| (0..3).map(|a| w[a] * f.axis_worst[a]).sum::<f64>();
        // A stage whose goal is already within the tolerance of its lower bound (0) cannot
        // gain more than the tolerance: it is not solved (with the shipped joint range the
        // first stage usually leaves every axis below the tolerance).
        if it.fig.axis_worst.iter().any(|&e| e > tol) {
            let hold = self.hold(it, first);
            let (out, fig) = self.solve_kept(Program::AxisWorst { hold }, it, trust, 1)?;
            let ok = fig.worst <= first + tol
                && axis_sum(&fig) <= axis_sum(&it.fig)
                && self.keeps_promise(&fig.errors);
            self.record(1, &out, SolveStage::AxisWorst, fig.worst, ok);
            if ok {
                it.u = out.u;
                it.fig = fig;
            }
        }
        let held: [f64; 3] = it.fig.axis_worst;
        let axis_hold = held.map(|v| rad_to_arcsec(v) + 0.1 * self.s.tolerance_arcsec);
        for i in 1..=3 {
            if it.fig.mean <= tol {
                break;
            }
            let hold = self.hold(it, first);
            let (out, fig) =
                self.solve_kept(Program::Interior { hold, axis_hold }, it, trust, i)?;
            let ok = fig.worst <= first + tol
                && (0..3).all(|a| fig.axis_worst[a] <= held[a] + tol)
                && fig.mean <= it.fig.mean
                && self.keeps_promise(&fig.errors);
            self.record(i, &out, SolveStage::Interior, fig.worst, ok);
            if !ok {
                break;
            }
            let done = it.fig.mean - fig.mean < tol;
            it.u = out.u;
            it.fig = fig;
            if done {
                break;
            }
        }
        Ok(())
    }
}
