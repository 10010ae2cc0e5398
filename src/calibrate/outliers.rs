//! The report's outlier passes ([`super::passes`]): the rows' normalised
//! residuals and leverages ([`RowStats`]), studentized residuals against a
//! Bonferroni bound, the flags iterated to a fixed point, the rows for
//! `--residuals`, and the weighted sum of squares the covariance is scaled by.
//! Nothing here depends on the row model: they see the fit through
//! [`Context`].

use super::passes::{Context, PassSums};
use super::report::{Outlier, ResidualRow};
use super::{CalibrationSettings, Loss};
use crate::model::{rad_to_arcsec, Axis};
use rayon::prelude::*;
use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

/// A row's normalised residuals u and leverages h, per axis.
#[derive(Clone, Copy)]
pub(super) struct RowStat {
    pub u: [f64; 3],
    pub h: [f32; 3],
}

/// Every row's [`RowStat`], in two vectors (36 bytes a row, no padding).
pub(super) struct RowStats {
    pub u: Vec<[f64; 3]>,
    pub h: Vec<[f32; 3]>,
}

impl RowStats {
    pub fn par_iter(&self) -> impl IndexedParallelIterator<Item = RowStat> + '_ {
        self.u
            .par_iter()
            .zip(&self.h)
            .map(|(&u, &h)| RowStat { u, h })
    }
    pub fn len(&self) -> usize {
        self.u.len()
    }

    /// Per axis, over the residuals that `keep(flag, axis)` keeps: Σu², their
    /// count and Σh; summed in parallel, in fixed chunks.
    pub fn kept_sums(
        &self,
        flags: &[u8],
        keep: impl Fn(u8, usize) -> bool + Sync,
    ) -> [[f64; 3]; 3] {
        let add = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
            std::array::from_fn(|q| std::array::from_fn(|ax| a[q][ax] + b[q][ax]))
        };
        super::problem::fold_chunks(
            self.len(),
            |range| {
                let mut acc = [[0.0f64; 3]; 3];
                for i in range {
                    let (u, h, f) = (self.u[i], self.h[i], flags[i]);
                    for ax in 0..3 {
                        if keep(f, ax) {
                            acc[0][ax] += u[ax] * u[ax];
                            acc[1][ax] += 1.0;
                            acc[2][ax] += h[ax] as f64;
                        }
                    }
                }
                acc
            },
            [[0.0; 3]; 3],
            add,
        )
    }
}

/// The family-wise rate of the default outlier bound.
const OUTLIER_FAMILY_RATE: f64 = 0.01;

/// The two-sided Bonferroni bound at 1 % family-wise over `m` residuals: the
/// normal's (known noise) or, with `dof` degrees of freedom, Student's t.
pub(super) fn bonferroni_bound(m: f64, dof: Option<f64>) -> f64 {
    let q = 1.0 - OUTLIER_FAMILY_RATE / (2.0 * m.max(1.0));
    match dof {
        None => Normal::new(0.0, 1.0)
            .map(|n| n.inverse_cdf(q))
            .unwrap_or(3.0),
        Some(d) => StudentsT::new(0.0, 1.0, d.max(1.0))
            .map(|t| t.inverse_cdf(q))
            .unwrap_or(3.0),
    }
}

/// How residuals are studentized. With known noise (sigma columns, the
/// instrument's) t = u/√(1−h), u in σ units. Without, u is divided by the
/// axis' residual standard deviation with the residual itself left out
/// (externally studentized), which follows Student's t on ν − 1 dof.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Studentizer {
    absolute: bool,
    /// Per axis: Σ u² over the residuals not flagged.
    ss: [f64; 3],
    /// Per axis: residual degrees of freedom ν (residuals not flagged less their leverages).
    nu: [f64; 3],
    /// Per axis: the bound |t| must exceed to be flagged.
    pub bound: [f64; 3],
}

impl Studentizer {
    pub(super) fn t(&self, ax: usize, u: f64, h: f64, flagged: bool) -> f64 {
        let q = (1.0 - h).max(1e-6);
        if self.absolute {
            return u / q.sqrt();
        }
        let s2 = if flagged {
            self.ss[ax] / self.nu[ax].max(1.0)
        } else {
            (self.ss[ax] - u * u / q).max(0.0) / (self.nu[ax] - 1.0).max(1.0)
        };
        u / (s2 * q).sqrt().max(1e-300)
    }

    /// Re-estimates the scales and bounds from the residuals not in `flags`.
    fn refit(&mut self, stats: &RowStats, flags: &[u8], s: &CalibrationSettings, m: f64) {
        let sums = stats.kept_sums(flags, |f, ax| f & (1 << ax) == 0);
        self.fit_sums(sums, s, m);
    }

    /// Sets the scales and bounds from the kept residuals' sums `[Σu², count, Σh]`.
    fn fit_sums(&mut self, [ss, n, tr]: [[f64; 3]; 3], s: &CalibrationSettings, m: f64) {
        self.ss = ss;
        self.nu = std::array::from_fn(|ax| (n[ax] - tr[ax]).max(1.0));
        let absolute = self.absolute;
        let nu = self.nu;
        self.bound = std::array::from_fn(|ax| {
            s.outlier_threshold
                .unwrap_or_else(|| bonferroni_bound(m, (!absolute).then(|| nu[ax] - 1.0)))
        });
    }

    /// The flags of every row (bit `ax` per axis) under the current scales.
    fn flags(&self, stats: &RowStats, old: &[u8]) -> Vec<u8> {
        stats
            .par_iter()
            .zip(old)
            .map(|(st, &f)| {
                (0..3).fold(0u8, |acc, ax| {
                    let t = self.t(ax, st.u[ax], st.h[ax] as f64, f & (1 << ax) != 0);
                    acc | (((t.abs() > self.bound[ax]) as u8) << ax)
                })
            })
            .collect()
    }
}

/// Stage 4, outliers: the residuals whose |studentized value| exceeds the
/// bound (1 % family-wise unless the settings give one), largest first; a
/// per-row bit mask of the flagged axes (bit `ax`), so that later passes look
/// a residual up in constant time; and the studentizer. Without known noise
/// the flags and the scale they leave are iterated to a fixed point, from
/// MAD-based flags for a robust loss.
pub(super) fn find_outliers(
    ctx: &Context<'_>,
    stats: &RowStats,
    robust_scale: &[f64; 3],
    every_row: Option<[[f64; 3]; 3]>,
) -> (Vec<Outlier>, Vec<u8>, Studentizer) {
    let m = ctx.n_residuals as f64;
    let mut st = Studentizer {
        absolute: ctx.noise.is_absolute(),
        ss: [0.0; 3],
        nu: [1.0; 3],
        bound: [0.0; 3],
    };
    let none = vec![0u8; stats.len()];
    // The sums over every row, from the residual pass when it formed them.
    match every_row {
        Some(sums) => st.fit_sums(sums, ctx.settings, m),
        None => st.refit(stats, &none, ctx.settings, m),
    }
    let mut flags = if st.absolute || ctx.loss == Loss::Squared {
        none
    } else {
        let z = bonferroni_bound(m, None);
        stats
            .par_iter()
            .map(|r| {
                (0..3).fold(0u8, |acc, ax| {
                    let lim = z * robust_scale[ax] * (1.0 - r.h[ax] as f64).max(1e-6).sqrt();
                    acc | (((r.u[ax].abs() > lim) as u8) << ax)
                })
            })
            .collect()
    };
    for round in 0..20 {
        // The first round's flags are the refit's above when none were set.
        if !st.absolute && (round > 0 || flags.iter().any(|&f| f != 0)) {
            st.refit(stats, &flags, ctx.settings, m);
        }
        let next = st.flags(stats, &flags);
        if next == flags {
            break;
        }
        flags = next;
    }
    let flagged: Vec<usize> = flags
        .par_iter()
        .enumerate()
        .filter(|&(_, &f)| f != 0)
        .map(|(i, _)| i)
        .collect();
    let mut outliers = Vec::new();
    for i in flagged {
        let (r, row, flag) = (
            RowStat {
                u: stats.u[i],
                h: stats.h[i],
            },
            ctx.rows.get(i),
            flags[i],
        );
        for (ax, axis) in Axis::ALL.iter().enumerate() {
            if flag & (1 << ax) != 0 {
                outliers.push(Outlier {
                    line: row.line,
                    axis: *axis,
                    residual_arcsec: rad_to_arcsec(r.u[ax] / ctx.sqrt_w(&row)[ax]),
                    studentized: st.t(ax, r.u[ax], r.h[ax] as f64, true),
                });
            }
        }
    }
    outliers.sort_by(|x, y| y.studentized.abs().total_cmp(&x.studentized.abs()));
    (outliers, flags, st)
}

/// Stage 4b, the rows for `--residuals` and the residual plot.
pub(super) fn residual_rows(
    ctx: &Context<'_>,
    stats: &RowStats,
    flags: &[u8],
    st: &Studentizer,
) -> Vec<ResidualRow> {
    let tuning = ctx.loss.tuning();
    stats
        .par_iter()
        .enumerate()
        .zip(flags)
        .map(|((i, r), &f)| {
            let row = ctx.rows.get(i);
            let sw = ctx.sqrt_w(&row);
            let out: [bool; 3] = std::array::from_fn(|ax| f & (1 << ax) != 0);
            ResidualRow {
                line: row.line,
                cmd: row.cmd,
                residual_arcsec: std::array::from_fn(|ax| rad_to_arcsec(r.u[ax] / sw[ax])),
                studentized: std::array::from_fn(|ax| st.t(ax, r.u[ax], r.h[ax] as f64, out[ax])),
                weight: std::array::from_fn(|ax| {
                    ctx.loss.rho_weight(r.u[ax], tuning * ctx.scale[ax]).1
                }),
                outlier: out,
            }
        })
        .collect()
}

/// Stage 5, the covariance's scale: Σ ω u² over the residuals kept (a robust
/// loss drops the flagged ones; `flags` as from [`find_outliers`]).
pub(super) fn weighted_ss(ctx: &Context<'_>, stats: &RowStats, flags: &[u8], robust: bool) -> f64 {
    let tuning = ctx.loss.tuning();
    super::problem::fold_chunks(
        stats.len(),
        |range| {
            let mut acc = 0.0;
            for i in range {
                let (u, flag) = (stats.u[i], flags[i]);
                for ax in (0..3).filter(|&ax| !(robust && flag & (1 << ax) != 0)) {
                    let (_, omega) = ctx.loss.rho_weight(u[ax], tuning * ctx.scale[ax]);
                    acc += omega * u[ax] * u[ax];
                }
            }
            acc
        },
        0.0,
        |a, b| a + b,
    )
}

/// Stage 4 and the weighted sum of squares the covariance is scaled by: from
/// the residual pass's sums (`pass`, where it formed them: a determined fit)
/// the studentizer's first scales and, under the squared loss, the sum itself.
pub(super) fn outliers_and_wss<const N: usize>(
    ctx: &Context<'_>,
    stats: &RowStats,
    robust_scale: &[f64; 3],
    pass: Option<&PassSums<N>>,
) -> (Vec<Outlier>, Vec<u8>, Studentizer, f64) {
    let n = ctx.rows.len() as f64;
    let every_row = pass.map(|p| [p.uu, [n; 3], p.hh]);
    let (outliers, flags, studentizer) = find_outliers(ctx, stats, robust_scale, every_row);
    let robust = ctx.loss != Loss::Squared;
    // Under the squared loss every residual counts with weight 1: the pass's own sum.
    let wss = match (robust, pass) {
        (false, Some(p)) => 2.0 * p.half_wss,
        _ => weighted_ss(ctx, stats, &flags, robust),
    };
    (outliers, flags, studentizer, wss)
}
