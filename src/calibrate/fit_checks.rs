//! The report's tests of the model against the data ([`super::passes`]):
//! lack of fit from repeated setpoints (an F test per axis) and χ² against the
//! stated noise (over every residual, and per axis). Nothing here depends on
//! the row model: they see the fit through [`Context`].

use super::outliers::RowStats;
use super::passes::Context;
use super::report::{finite, AxisChi2, Chi2Check, LackOfFit, NoiseSource};
use crate::model::Axis;
use rayon::prelude::*;
use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor};

/// The sums of one group of repeats: its count, Σu and Σu² per axis.
#[derive(Clone, Copy, Default)]
struct Group {
    n: f64,
    s1: [f64; 3],
    s2: [f64; 3],
}

impl Group {
    fn add(&mut self, u: &[f64; 3]) {
        self.n += 1.0;
        for ax in 0..3 {
            self.s1[ax] += u[ax];
            self.s2[ax] += u[ax] * u[ax];
        }
    }
    fn merge(&mut self, o: &Group) {
        self.n += o.n;
        for ax in 0..3 {
            self.s1[ax] += o.s1[ax];
            self.s2[ax] += o.s2[ax];
        }
    }
    /// Adds the closed group's pure-error and lack-of-fit sums of squares.
    fn close(&self, pe: &mut [f64; 3], lof: &mut [f64; 3]) {
        if self.n > 0.0 {
            for ax in 0..3 {
                pe[ax] += self.s2[ax] - self.s1[ax] * self.s1[ax] / self.n;
                lof[ax] += self.s1[ax] * self.s1[ax] / self.n;
            }
        }
    }
}

/// One chunk of rows seen for [`repeat_sums`]: the rows before its first group
/// start (the end of a group begun earlier), the groups begun and closed in it,
/// and the group still open at its end.
#[derive(Clone, Copy, Default)]
struct GroupChunk {
    head: Group,
    starts: f64,
    pe: [f64; 3],
    lof: [f64; 3],
    tail: Group,
}

/// Sums over groups of repeats (consecutive rows at one commanded setpoint):
/// pure-error and lack-of-fit sums of squares per axis, and the number of
/// groups. A row starts a group when its setpoint is not the row before's, so
/// fixed chunks of rows are summed in parallel and joined in order.
pub(super) fn repeat_sums(ctx: &Context<'_>, stats: &RowStats) -> ([f64; 3], [f64; 3], f64) {
    let rows = ctx.rows;
    let chunks: Vec<GroupChunk> = (0..stats.len().div_ceil(super::problem::CHUNK))
        .into_par_iter()
        .map(|c| {
            let range =
                c * super::problem::CHUNK..((c + 1) * super::problem::CHUNK).min(stats.len());
            let mut g = GroupChunk::default();
            let mut prev = range.start.checked_sub(1).map(|i| rows.cmd(i).to_array());
            for i in range {
                let cmd = rows.cmd(i).to_array();
                if prev != Some(cmd) {
                    if g.starts > 0.0 {
                        g.tail.close(&mut g.pe, &mut g.lof);
                    }
                    g.tail = Group::default();
                    g.starts += 1.0;
                    prev = Some(cmd);
                }
                if g.starts > 0.0 {
                    g.tail.add(&stats.u[i]);
                } else {
                    g.head.add(&stats.u[i]);
                }
            }
            g
        })
        .collect();
    let (mut pe, mut lof, mut n_groups) = ([0.0f64; 3], [0.0f64; 3], 0.0);
    let mut open = Group::default();
    for g in &chunks {
        open.merge(&g.head);
        if g.starts > 0.0 {
            open.close(&mut pe, &mut lof);
            for ax in 0..3 {
                pe[ax] += g.pe[ax];
                lof[ax] += g.lof[ax];
            }
            open = g.tail;
            n_groups += g.starts;
        }
    }
    open.close(&mut pe, &mut lof);
    (pe, lof, n_groups)
}

/// Stage 6, lack of fit from repeats: an F test per axis, with a warning for
/// each axis the model does not fit.
pub(super) fn lack_of_fit(ctx: &Context<'_>, stats: &RowStats) -> (Vec<LackOfFit>, Vec<String>) {
    let (ss_pe, ss_lof, n_groups) = repeat_sums(ctx, stats);
    let dof_pe = ctx.rows.len() as f64 - n_groups;
    let dof_lof = n_groups - ctx.n_free as f64 / 3.0;
    let (mut tests, mut warnings) = (Vec::new(), Vec::new());
    if !(dof_pe >= 10.0 && dof_lof >= 3.0) {
        return (tests, warnings);
    }
    for (ax, axis) in Axis::ALL.iter().enumerate() {
        if ss_pe[ax] <= 0.0 {
            continue;
        }
        let f = (ss_lof[ax] / dof_lof) / (ss_pe[ax] / dof_pe);
        let p = FisherSnedecor::new(dof_lof, dof_pe)
            .map(|d| 1.0 - d.cdf(f))
            .unwrap_or(f64::NAN);
        if p < 1e-3 {
            warnings.push(format!(
                "the model does not fit the {axis} axis: its residuals vary with the setpoint far more than the repeats scatter (F = {f:.1} on {dof_lof:.0} and {dof_pe:.0} dof, p = {p:.1e}); the joints may have setpoint-dependent errors (such as the capture's) that constant biases cannot describe"
            ));
        }
        tests.push(LackOfFit {
            axis: *axis,
            f: finite(f),
            dof_lack_of_fit: dof_lof,
            dof_pure_error: dof_pe,
            p_value: finite(p),
        });
    }
    (tests, warnings)
}

/// Stage 7, χ² of the residuals against the log's sigmas on `dof` degrees of
/// freedom, with a warning when inconsistent.
pub(super) fn chi2_check(chi2: f64, dof: f64) -> (Chi2Check, Option<String>) {
    let p = ChiSquared::new(dof)
        .map(|c| 1.0 - c.cdf(chi2))
        .unwrap_or(f64::NAN);
    let consistent = (0.001..=0.999).contains(&p);
    let warning = (!consistent).then(|| format!(
        "chi-square {chi2:.1} on {dof} degrees of freedom (p = {p:.2e}): the residuals are {} than the log's sigmas say{}",
        if chi2 > dof { "larger" } else { "smaller" },
        if chi2 > dof { "; either the sigmas are too small or the model does not fit" } else { "; the sigmas look too large" }
    ));
    let check = Chi2Check {
        chi2: finite(chi2),
        dof,
        p_value: finite(p),
        consistent,
    };
    (check, warning)
}

/// Stage 7b, χ² per axis against known noise, over the residuals used, with
/// a warning naming each axis whose noise is not the stated one.
pub(super) fn axis_chi2(
    ctx: &Context<'_>,
    stats: &RowStats,
    flags: &[u8],
    robust: bool,
) -> (Vec<AxisChi2>, Vec<String>) {
    let [ss, n, tr] = stats.kept_sums(flags, |f, ax| !(robust && f & (1 << ax) != 0));
    let source = match ctx.noise {
        NoiseSource::Instrument => "the instrument's stated noise",
        _ => "the log's sigmas",
    };
    let (mut tests, mut warnings) = (Vec::new(), Vec::new());
    for (ax, axis) in Axis::ALL.iter().enumerate() {
        let dof = (n[ax] - tr[ax]).max(1.0);
        let p = ChiSquared::new(dof)
            .map(|c| 1.0 - c.cdf(ss[ax]))
            .unwrap_or(f64::NAN);
        let ratio = (ss[ax] / dof).sqrt();
        let consistent = (0.001..=0.999).contains(&p);
        if !consistent {
            warnings.push(format!(
                "the {axis} residuals are {ratio:.2} times {source} (chi-square {:.1} on {dof:.0} dof, p = {p:.2e}): {}",
                ss[ax],
                if ratio > 1.0 {
                    "either the noise is larger than stated or the model does not fit this axis (see the residual plot)"
                } else {
                    "the stated noise looks too large"
                }
            ));
        }
        tests.push(AxisChi2 {
            axis: *axis,
            chi2: finite(ss[ax]),
            dof,
            p_value: finite(p),
            noise_ratio: finite(ratio),
            consistent,
        });
    }
    (tests, warnings)
}
