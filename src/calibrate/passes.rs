//! The calibration report's passes at the estimate, in order
//! ([`build`]): identifiability, covariance, the residual pass (residuals,
//! leverages, the robust sandwich's sums), outliers, the covariance's scale,
//! lack of fit, χ², warnings, assembly. Each is a function of its own below.

use super::problem::{PaperRows, Problem, RowModel};
use super::report::*;
use super::{CalibrationError, CalibrationSettings, Loss, Termination};
use crate::model::{rad_to_arcsec, Axis, AxisValues, ModelKind, Param, RigParams};
use crate::rig::{CalibrationStatus as Status, LogRows, ParamEstimate, Parameters};
use nalgebra::{DMatrix, DVector, SMatrix, SVector, SymmetricEigen};
use rayon::prelude::*;
use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor, Normal, StudentsT};

pub(super) struct Inputs<'a, 'b> {
    pub rows: &'a LogRows,
    pub settings: &'a CalibrationSettings,
    pub problem: &'a Problem<'b, PaperRows, 5>,
    pub estimate: RigParams,
    pub normal: &'a super::NormalEquations,
    pub free: &'a [usize],
    pub has_sigma: bool,
    pub noise: NoiseSource,
    pub iterations: u64,
    pub termination: Termination,
    pub n_residuals: usize,
}

/// Joins coefficients and names into "0.71·delta1 − 0.70·bias_phi".
pub(super) fn combination(v: &[f64], names: &[&str]) -> String {
    let mut terms: Vec<(f64, &str)> = v
        .iter()
        .copied()
        .zip(names.iter().copied())
        .filter(|(c, _)| c.abs() >= 0.2)
        .collect();
    terms.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
    let sign = if terms.first().is_some_and(|t| t.0 < 0.0) {
        -1.0
    } else {
        1.0
    };
    let mut s = String::new();
    for (i, (c, n)) in terms.iter().enumerate() {
        let c = c * sign;
        if i == 0 {
            s.push_str(&format!("{c:.2}·{n}"));
        } else {
            s.push_str(&format!(
                " {} {:.2}·{n}",
                if c < 0.0 { "−" } else { "+" },
                c.abs()
            ));
        }
    }
    s
}

/// The spectrum of the column-scaled JᵀWJ over the `live` parameters: its
/// singular values (largest first), their eigenvector columns, and the eigenvectors.
fn scaled_spectrum(
    a: &DMatrix<f64>,
    d: &[f64],
    live: &[usize],
) -> (Vec<f64>, Vec<usize>, DMatrix<f64>) {
    if live.is_empty() {
        // Nothing the log determines (SymmetricEigen panics on an empty matrix).
        return (Vec::new(), Vec::new(), DMatrix::zeros(0, 0));
    }
    let scaled = DMatrix::from_fn(live.len(), live.len(), |i, j| {
        a[(live[i], live[j])] / (d[live[i]] * d[live[j]])
    });
    let eig = SymmetricEigen::new(scaled);
    let mut order: Vec<usize> = (0..live.len()).collect();
    order.sort_by(|&x, &y| eig.eigenvalues[y].total_cmp(&eig.eigenvalues[x]));
    let sv: Vec<f64> = order
        .iter()
        .map(|&i| eig.eigenvalues[i].max(0.0).sqrt())
        .collect();
    (sv, order, eig.eigenvectors)
}

/// Stage 1, identifiability: the SVD of the column-scaled Jacobian, through
/// JᵀWJ = VΣ²Vᵀ, and plain statements of what the log leaves undetermined.
fn identifiability(inp: &Inputs<'_, '_>) -> Identifiability {
    let k = inp.free.len();
    let names: Vec<&str> = inp.free.iter().map(|&i| Param::ALL[i].name()).collect();
    let a = &inp.normal.jtwj;
    let d: Vec<f64> = (0..k).map(|i| a[(i, i)].max(0.0).sqrt()).collect();
    let dmax = d.iter().fold(0.0f64, |x, &y| x.max(y));
    let live: Vec<usize> = (0..k)
        .filter(|&i| d[i] > 1e-12 * dmax && d[i] > 0.0)
        .collect();
    let mut undetermined: Vec<String> = (0..k)
        .filter(|i| !live.contains(i))
        .map(|i| {
            format!(
                "{} has no effect on any measured attitude in this log",
                names[i]
            )
        })
        .collect();
    let (sv, order, vectors) = scaled_spectrum(a, &d, &live);
    let smax = sv.first().copied().unwrap_or(0.0);
    let smin = sv.last().copied().unwrap_or(0.0);
    let condition_number = if live.len() < k || smin <= 0.0 {
        None
    } else {
        finite(smax / smin)
    };
    let live_names: Vec<&str> = live.iter().map(|&i| names[i]).collect();
    for (pos, &i) in order.iter().enumerate() {
        if sv[pos] < inp.settings.rank_tolerance * smax {
            let v: Vec<f64> = vectors.column(i).iter().copied().collect();
            undetermined.push(format!(
                "the log cannot determine the combination {} (relative singular value {:.1e}): the data fit any value of it equally well",
                combination(&v, &live_names),
                sv[pos] / smax
            ));
        }
    }
    if !undetermined.is_empty() {
        undetermined.extend(single_psi_note(inp));
    }
    Identifiability {
        condition_number,
        singular_values: sv,
        undetermined,
    }
}

/// Why a log at one ψ cannot determine the tilts, when that is the case.
fn single_psi_note(inp: &Inputs<'_, '_>) -> Option<String> {
    let psi0 = inp.rows.get(0).cmd.psi;
    let tilt_free = inp.free.iter().any(|&i| i < 2);
    (tilt_free && inp.rows.iter().all(|m| (m.cmd.psi - psi0).abs() < 1e-9)).then(|| format!(
        "every pose has psi = {:.4} deg: at a single psi the tilts delta1, delta2 act exactly like a combination of the joint biases (at psi = 0 they have no effect at all); add poses at other psi, or hold delta1 and delta2 with --fix",
        psi0.to_degrees()
    ))
}

/// (JᵀWJ)⁻¹ spread over all five parameters, zero for the fixed ones.
fn spread5(ai: &DMatrix<f64>, free: &[usize]) -> SMatrix<f64, 5, 5> {
    let mut m = SMatrix::<f64, 5, 5>::zeros();
    for (i, &fi) in free.iter().enumerate() {
        for (j, &fj) in free.iter().enumerate() {
            m[(fi, fj)] = ai[(i, j)];
        }
    }
    m
}

/// A row's normalised residuals u and leverages h, per axis.
#[derive(Clone, Copy)]
struct RowStat {
    u: [f64; 3],
    h: [f32; 3],
}

/// Every row's [`RowStat`], in two vectors (36 bytes a row, no padding).
struct RowStats {
    u: Vec<[f64; 3]>,
    h: Vec<[f32; 3]>,
}

impl RowStats {
    fn par_iter(&self) -> impl IndexedParallelIterator<Item = RowStat> + '_ {
        self.u
            .par_iter()
            .zip(&self.h)
            .map(|(&u, &h)| RowStat { u, h })
    }
    fn len(&self) -> usize {
        self.u.len()
    }

    /// Per axis, over the residuals that `keep(flag, axis)` keeps: Σu², their
    /// count and Σh; summed in parallel, in fixed chunks.
    fn kept_sums(&self, flags: &[u8], keep: impl Fn(u8, usize) -> bool + Sync) -> [[f64; 3]; 3] {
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

/// The sandwich's sums over the rows: A = Σψ′(u)·J̃J̃ᵀ, B = Σψ(u)²·J̃J̃ᵀ
/// (upper triangles until [`PassSums::finish`]), Σψ′ and Σψ′²; and,
/// for every loss, the raw residuals' sum of squares per axis (rad²); and,
/// with a covariance, the objective's gradient Σω·u·J̃, ½Σu² (the normalised
/// residuals' half sum of squares, row by row), and per axis Σu² and Σh (as
/// [`RowStats::kept_sums`] forms them over every row: the same bits).
#[derive(Clone, Copy)]
struct PassSums {
    a: SMatrix<f64, 5, 5>,
    b: SMatrix<f64, 5, 5>,
    s1: f64,
    s2: f64,
    rss: [f64; 3],
    g: [f64; 5],
    half_wss: f64,
    uu: [f64; 3],
    hh: [f64; 3],
}

impl PassSums {
    fn zero() -> Self {
        Self {
            a: SMatrix::zeros(),
            b: SMatrix::zeros(),
            s1: 0.0,
            s2: 0.0,
            rss: [0.0; 3],
            g: [0.0; 5],
            half_wss: 0.0,
            uu: [0.0; 3],
            hh: [0.0; 3],
        }
    }
    fn add(self, o: Self) -> Self {
        Self {
            a: self.a + o.a,
            b: self.b + o.b,
            s1: self.s1 + o.s1,
            s2: self.s2 + o.s2,
            rss: std::array::from_fn(|ax| self.rss[ax] + o.rss[ax]),
            g: std::array::from_fn(|i| self.g[i] + o.g[i]),
            half_wss: self.half_wss + o.half_wss,
            uu: std::array::from_fn(|ax| self.uu[ax] + o.uu[ax]),
            hh: std::array::from_fn(|ax| self.hh[ax] + o.hh[ax]),
        }
    }
    fn finish(mut self) -> Self {
        super::problem::mirror_upper(&mut self.a);
        super::problem::mirror_upper(&mut self.b);
        self
    }
}

/// Stage 3, the residual pass: normalised residuals and, with a covariance,
/// leverages (robustly weighted) of every row; under a robust loss, in the
/// same pass over the model, the sandwich's sums (stage 3b); and the raw
/// residuals' sum of squares per axis.
/// The allocation is tried first, so that a log too large for memory is an
/// error ([`CalibrationError::OutOfMemory`]) rather than an abort.
fn residual_pass(
    inp: &Inputs<'_, '_>,
    ainv5: Option<&SMatrix<f64, 5, 5>>,
) -> Result<(RowStats, Option<PassSums>, PassSums), CalibrationError> {
    let pr = inp.problem;
    let tuning = pr.loss.tuning();
    let robust = ainv5.is_some() && pr.loss != Loss::Squared;
    let n = inp.rows.len();
    let (mut u, mut h) = (Vec::new(), Vec::new());
    if u.try_reserve_exact(n).is_err() || h.try_reserve_exact(n).is_err() {
        return Err(CalibrationError::OutOfMemory {
            rows: n,
            bytes: n * (std::mem::size_of::<[f64; 3]>() + std::mem::size_of::<[f32; 3]>()),
        });
    }
    // Zeroed in parallel: the fresh pages are faulted in on both threads.
    u.par_extend(rayon::iter::repeat_n([0.0; 3], n));
    h.par_extend(rayon::iter::repeat_n([0.0; 3], n));
    let pm = &pr.model.prepare(&inp.estimate.to_array());
    let sw_sums = u
        .par_chunks_mut(super::problem::CHUNK)
        .zip(h.par_chunks_mut(super::problem::CHUNK))
        .enumerate()
        .map(|(c, (us, hs))| {
            let mut acc = PassSums::zero();
            for (k, (su, sh)) in us.iter_mut().zip(hs).enumerate() {
                let m = inp.rows.get(c * super::problem::CHUNK + k);
                let (r, j) = pr.residual(pm, &m);
                let sw = pr.sqrt_w(&m);
                for ax in 0..3 {
                    su[ax] = r[ax] * sw[ax];
                    acc.rss[ax] += r[ax] * r[ax];
                    let Some(ai) = ainv5 else { continue };
                    let jr: SVector<f64, 5> = j.row(ax).transpose() * sw[ax];
                    let c = tuning * pr.scale[ax];
                    let (_, omega) = pr.loss.rho_weight(su[ax], c);
                    sh[ax] = (omega * jr.dot(&(ai * jr))) as f32;
                    acc.half_wss += 0.5 * su[ax] * su[ax];
                    acc.uu[ax] += su[ax] * su[ax];
                    acc.hh[ax] += sh[ax] as f64;
                    for (g, x) in acc.g.iter_mut().zip(jr.iter()) {
                        *g += x * (omega * su[ax]);
                    }
                    if robust {
                        let d = pr.loss.psi_slope(su[ax], c);
                        let x: [f64; 5] = jr.into();
                        super::problem::add_outer_upper(&mut acc.a, &x, d);
                        super::problem::add_outer_upper(&mut acc.b, &x, (omega * su[ax]).powi(2));
                        acc.s1 += d;
                        acc.s2 += d * d;
                    }
                }
            }
            acc
        })
        .collect::<Vec<_>>()
        .into_iter()
        .fold(PassSums::zero(), PassSums::add);
    Ok((RowStats { u, h }, robust.then(|| sw_sums.finish()), sw_sums))
}

/// The RMS of the raw residuals (arcsec, from their sum of squares `rss`) and
/// the robust scale of the normalised ones, per axis.
fn residual_scales(inp: &Inputs<'_, '_>, stats: &RowStats, rss: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let n = inp.rows.len() as f64;
    let rms: [f64; 3] = std::array::from_fn(|ax| rad_to_arcsec((rss[ax] / n).sqrt()));
    let robust_scale = super::mad::mad_scales_of(stats.len(), |i| stats.u[i]);
    (rms, robust_scale)
}

/// The family-wise rate of the default outlier bound.
const OUTLIER_FAMILY_RATE: f64 = 0.01;

/// The two-sided Bonferroni bound at 1 % family-wise over `m` residuals: the
/// normal's (known noise) or, with `dof` degrees of freedom, Student's t.
fn bonferroni_bound(m: f64, dof: Option<f64>) -> f64 {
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
struct Studentizer {
    absolute: bool,
    /// Per axis: Σ u² over the residuals not flagged.
    ss: [f64; 3],
    /// Per axis: residual degrees of freedom ν (residuals not flagged less their leverages).
    nu: [f64; 3],
    /// Per axis: the bound |t| must exceed to be flagged.
    bound: [f64; 3],
}

impl Studentizer {
    fn t(&self, ax: usize, u: f64, h: f64, flagged: bool) -> f64 {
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
fn find_outliers(
    inp: &Inputs<'_, '_>,
    stats: &RowStats,
    robust_scale: &[f64; 3],
    every_row: Option<[[f64; 3]; 3]>,
) -> (Vec<Outlier>, Vec<u8>, Studentizer) {
    let m = inp.n_residuals as f64;
    let mut st = Studentizer {
        absolute: inp.noise.is_absolute(),
        ss: [0.0; 3],
        nu: [1.0; 3],
        bound: [0.0; 3],
    };
    let none = vec![0u8; stats.len()];
    // The sums over every row, from the residual pass when it formed them.
    match every_row {
        Some(sums) => st.fit_sums(sums, inp.settings, m),
        None => st.refit(stats, &none, inp.settings, m),
    }
    let mut flags = if st.absolute || inp.problem.loss == Loss::Squared {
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
            st.refit(stats, &flags, inp.settings, m);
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
            inp.rows.get(i),
            flags[i],
        );
        for (ax, axis) in Axis::ALL.iter().enumerate() {
            if flag & (1 << ax) != 0 {
                outliers.push(Outlier {
                    line: row.line,
                    axis: *axis,
                    residual_arcsec: rad_to_arcsec(r.u[ax] / inp.problem.sqrt_w(&row)[ax]),
                    studentized: st.t(ax, r.u[ax], r.h[ax] as f64, true),
                });
            }
        }
    }
    outliers.sort_by(|x, y| y.studentized.abs().total_cmp(&x.studentized.abs()));
    (outliers, flags, st)
}

/// Stage 4b, the rows for `--residuals` and the residual plot.
fn residual_rows(
    inp: &Inputs<'_, '_>,
    stats: &RowStats,
    flags: &[u8],
    st: &Studentizer,
) -> Vec<ResidualRow> {
    let pr = inp.problem;
    let tuning = pr.loss.tuning();
    stats
        .par_iter()
        .enumerate()
        .zip(flags)
        .map(|((i, r), &f)| {
            let row = inp.rows.get(i);
            let sw = pr.sqrt_w(&row);
            let out: [bool; 3] = std::array::from_fn(|ax| f & (1 << ax) != 0);
            ResidualRow {
                line: row.line,
                cmd: row.cmd,
                residual_arcsec: std::array::from_fn(|ax| rad_to_arcsec(r.u[ax] / sw[ax])),
                studentized: std::array::from_fn(|ax| st.t(ax, r.u[ax], r.h[ax] as f64, out[ax])),
                weight: std::array::from_fn(|ax| {
                    pr.loss.rho_weight(r.u[ax], tuning * pr.scale[ax]).1
                }),
                outlier: out,
            }
        })
        .collect()
}

/// Stage 3b (robust losses), the sandwich covariance of the free parameters
/// from the residual pass's sums ([`super::covariance::sandwich`]).
fn sandwich(inp: &Inputs<'_, '_>, sums: &PassSums) -> Option<DMatrix<f64>> {
    let k = inp.free.len();
    let pick =
        |m: &SMatrix<f64, 5, 5>| DMatrix::from_fn(k, k, |i, j| m[(inp.free[i], inp.free[j])]);
    super::covariance::sandwich(
        &pick(&sums.a),
        &pick(&sums.b),
        [sums.s1, sums.s2],
        inp.n_residuals,
    )
}

/// Stage 7b, χ² per axis against known noise, over the residuals used, with
/// a warning naming each axis whose noise is not the stated one.
fn axis_chi2(
    inp: &Inputs<'_, '_>,
    stats: &RowStats,
    flags: &[u8],
    robust: bool,
) -> (Vec<AxisChi2>, Vec<String>) {
    let [ss, n, tr] = stats.kept_sums(flags, |f, ax| !(robust && f & (1 << ax) != 0));
    let source = match inp.noise {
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

/// Stage 5, the covariance's scale: Σ ω u² over the residuals kept (a robust
/// loss drops the flagged ones; `flags` as from [`find_outliers`]).
fn weighted_ss(inp: &Inputs<'_, '_>, stats: &RowStats, flags: &[u8], robust: bool) -> f64 {
    let pr = inp.problem;
    let tuning = pr.loss.tuning();
    super::problem::fold_chunks(
        stats.len(),
        |range| {
            let mut acc = 0.0;
            for i in range {
                let (u, flag) = (stats.u[i], flags[i]);
                for ax in (0..3).filter(|&ax| !(robust && flag & (1 << ax) != 0)) {
                    let (_, omega) = pr.loss.rho_weight(u[ax], tuning * pr.scale[ax]);
                    acc += omega * u[ax] * u[ax];
                }
            }
            acc
        },
        0.0,
        |a, b| a + b,
    )
}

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
fn repeat_sums(inp: &Inputs<'_, '_>, stats: &RowStats) -> ([f64; 3], [f64; 3], f64) {
    let rows = inp.rows;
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
fn lack_of_fit(inp: &Inputs<'_, '_>, stats: &RowStats) -> (Vec<LackOfFit>, Vec<String>) {
    let (ss_pe, ss_lof, n_groups) = repeat_sums(inp, stats);
    let dof_pe = inp.rows.len() as f64 - n_groups;
    let dof_lof = n_groups - inp.free.len() as f64 / 3.0;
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
fn chi2_check(chi2: f64, dof: f64) -> (Chi2Check, Option<String>) {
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

/// A 5×5 matrix in the order of [`Param::ALL`], `None` off the free parameters.
type Matrix5 = Vec<Vec<Option<f64>>>;

/// Stage 8, the parameter table: estimates ± 1σ, covariance (arcsec²) and
/// correlations from (JᵀWJ)⁻¹ scaled by `factor`.
fn parameter_table(
    inp: &Inputs<'_, '_>,
    ainv: Option<&DMatrix<f64>>,
    factor: f64,
) -> (Parameters, Matrix5, Matrix5) {
    let mut cov = vec![vec![None; 5]; 5];
    let mut corr = vec![vec![None; 5]; 5];
    let mut std = [None; 5];
    if let Some(ai) = ainv {
        for (i, &fi) in inp.free.iter().enumerate() {
            for (j, &fj) in inp.free.iter().enumerate() {
                let c = ai[(i, j)] * factor;
                cov[fi][fj] = finite(rad_to_arcsec(1.0).powi(2) * c);
                corr[fi][fj] = finite(c / (ai[(i, i)] * ai[(j, j)]).sqrt() / factor);
            }
            std[fi] = finite(rad_to_arcsec((ai[(i, i)] * factor).sqrt()));
        }
    }
    let est = inp.estimate.to_arcsec();
    let parameters = Parameters::from_fn(|p| ParamEstimate {
        value_arcsec: est[p.index()],
        std_arcsec: std[p.index()],
        fixed: inp.settings.fixed[p.index()].is_some(),
    });
    (parameters, cov, corr)
}

/// Stage 9, the warnings on conditioning, the model, the loss and the solver.
fn fit_warnings(inp: &Inputs<'_, '_>, ident: &Identifiability, n_outliers: usize) -> Vec<String> {
    let s = inp.settings;
    let mut warnings = Vec::new();
    let condition = ident.condition_number.unwrap_or(f64::INFINITY);
    if ident.undetermined.is_empty() && condition > s.condition_warning {
        warnings.push(format!(
            "the parameters are ill-conditioned in this log: condition number {condition:.3e} of the column-scaled Jacobian (warning above {:.0e}); their uncertainties are large and strongly correlated",
            s.condition_warning
        ));
    }
    if s.model == ModelKind::Closed {
        let est = inp.estimate.to_arcsec();
        let dmax = est[0].abs().max(est[1].abs());
        if dmax > 300.0 {
            warnings.push(format!(
                "the closed form is first order in delta: at |delta| = {dmax:.0}\" it departs from the exact chain by far more than 0.08\" (docs/MODEL.md §4); its estimates are biased: fit with --model exact"
            ));
        }
    }
    if inp.problem.loss == Loss::Squared && n_outliers > 0 {
        warnings.push(format!(
            "{n_outliers} residuals are outliers under the squared loss, which they pull on: consider --loss huber or --loss cauchy"
        ));
    }
    if inp.termination == Termination::MaxIterations {
        warnings.push(format!(
            "the solver stopped at its iteration limit ({}) before converging",
            s.max_iterations
        ));
    }
    warnings
}

/// The covariance of the free parameters and how it was formed: the robust
/// sandwich under a robust loss, else (JᵀWJ)⁻¹, scaled by the residual
/// variance `wss/(m − k)` when the noise is unknown.
fn covariance(
    inp: &Inputs<'_, '_>,
    ainv: Option<&DMatrix<f64>>,
    sandwich_sums: Option<&PassSums>,
    wss: f64,
) -> (Option<DMatrix<f64>>, CovarianceMethod) {
    let (m, k) = (inp.n_residuals as f64, inp.free.len() as f64);
    if inp.problem.loss != Loss::Squared
        && let Some(c) = ainv.and(sandwich_sums).and_then(|ss| sandwich(inp, ss))
    {
        return (Some(c), CovarianceMethod::Sandwich);
    }
    if inp.noise.is_absolute() {
        (ainv.cloned(), CovarianceMethod::InverseNormal)
    } else {
        (
            ainv.map(|a| super::covariance::scaled_by_residual_variance(a, wss, m, k)),
            CovarianceMethod::ScaledInverseNormal,
        )
    }
}

/// The robust scale as reported: σ units with known noise, else arcsec (u·σ_axis).
fn reported_robust_scale(inp: &Inputs<'_, '_>, scale: [f64; 3]) -> [f64; 3] {
    if inp.noise.is_absolute() {
        scale
    } else {
        std::array::from_fn(|ax| rad_to_arcsec(scale[ax] / inp.problem.axis_weight[ax].sqrt()))
    }
}

/// Builds the report of a finished fit, stage by stage.
pub(super) fn build(inp: Inputs<'_, '_>) -> Result<CalibrationReport, CalibrationError> {
    Ok(build_checked(inp)?.0)
}

/// [`build`], and how far the estimate is from the optimum of the normal
/// equations formed at it in the report's residual pass: the largest component
/// of the Gauss–Newton step from it, in standard errors (None when the fit is
/// undetermined). A fit that ended with an unevaluated final step is confirmed
/// by it.
pub(super) fn build_checked(
    inp: Inputs<'_, '_>,
) -> Result<(CalibrationReport, Option<f64>), CalibrationError> {
    let k = inp.free.len() as f64;
    let ident = identifiability(&inp);
    let determined = ident.undetermined.is_empty();
    let ainv = determined
        .then(|| super::covariance::inverse_normal(&inp.normal.jtwj))
        .flatten();
    let ainv5 = ainv.as_ref().map(|ai| spread5(ai, inp.free));
    let (stats, sandwich_sums, pass_sums) = residual_pass(&inp, ainv5.as_ref())?;
    let remaining = ainv.as_ref().map(|ai| remaining_step(&inp, ai, &pass_sums));
    let (rms, robust_scale) = residual_scales(&inp, &stats, pass_sums.rss);
    let m = inp.n_residuals as f64;
    let pass = ainv.is_some().then_some(&pass_sums);
    let (outliers, flags, studentizer, wss) = outliers_and_wss(&inp, &stats, &robust_scale, pass);
    let robust = inp.problem.loss != Loss::Squared;
    let used = m - if robust { outliers.len() as f64 } else { 0.0 };
    let (cov, method) = covariance(&inp, ainv.as_ref(), sandwich_sums.as_ref(), wss);
    let (lack_of_fit, mut warnings) = lack_of_fit(&inp, &stats);
    let chi2 = inp.has_sigma.then(|| {
        let (check, warning) = chi2_check(wss, (used - k).max(1.0));
        warnings.extend(warning);
        check
    });
    let chi2_per_axis = if inp.noise.is_absolute() {
        let (tests, w) = axis_chi2(&inp, &stats, &flags, robust);
        warnings.extend(w);
        tests
    } else {
        Vec::new()
    };
    let (parameters, covariance, correlation) = parameter_table(&inp, cov.as_ref(), 1.0);
    warnings.extend(fit_warnings(&inp, &ident, outliers.len()));
    let residuals = if inp.settings.keep_residuals {
        residual_rows(&inp, &stats, &flags, &studentizer)
    } else {
        Vec::new()
    };
    let robust_scale = reported_robust_scale(&inp, robust_scale);
    let absolute_std = inp.noise.is_absolute() && method != CovarianceMethod::Sandwich;
    let report = CalibrationReport {
        parameters,
        correlation,
        covariance_arcsec2: covariance,
        parameter_order: Param::ALL.to_vec(),
        residual_rms_arcsec: AxisValues::new(rms),
        residual_robust_scale: AxisValues::new(robust_scale),
        model: inp.settings.model,
        loss: inp.problem.loss,
        n_rows: inp.rows.len(),
        status: Status::of(determined, inp.termination),
        weighting: Weighting::with_noise(inp.noise, inp.problem.loss),
        iterations: inp.iterations,
        termination: inp.termination,
        final_cost: finite(inp.normal.cost),
        identifiability: ident,
        chi2,
        lack_of_fit,
        std_dof: (!absolute_std).then(|| (inp.rows.len() as f64 - k / 3.0).max(1.0)),
        outlier_threshold: studentizer.bound.iter().fold(0.0, |a: f64, &b| a.max(b)),
        outliers,
        warnings,
        source_log: None,
        noise_source: Some(inp.noise),
        instrument_noise_arcsec: (inp.noise == NoiseSource::Instrument)
            .then(|| {
                inp.settings
                    .instrument_noise
                    .map(|n| AxisValues::new(n.map(rad_to_arcsec)))
            })
            .flatten(),
        covariance_method: Some(method),
        chi2_per_axis,
        robust_comparison: None,
        terms: None,
        residuals,
        params: inp.estimate,
    };
    Ok((report, remaining))
}

/// Stage 4 and the weighted sum of squares the covariance is scaled by: from
/// the residual pass's sums (`pass`, where it formed them: a determined fit)
/// the studentizer's first scales and, under the squared loss, the sum itself.
fn outliers_and_wss(
    inp: &Inputs<'_, '_>,
    stats: &RowStats,
    robust_scale: &[f64; 3],
    pass: Option<&PassSums>,
) -> (Vec<Outlier>, Vec<u8>, Studentizer, f64) {
    let n = inp.rows.len() as f64;
    let every_row = pass.map(|p| [p.uu, [n; 3], p.hh]);
    let (outliers, flags, studentizer) = find_outliers(inp, stats, robust_scale, every_row);
    let robust = inp.problem.loss != Loss::Squared;
    // Under the squared loss every residual counts with weight 1: the pass's own sum.
    let wss = match (robust, pass) {
        (false, Some(p)) => 2.0 * p.half_wss,
        _ => weighted_ss(inp, stats, &flags, robust),
    };
    (outliers, flags, studentizer, wss)
}

/// The largest component, in standard errors (the residual variance's), of the
/// Gauss–Newton step (JᵀWJ)⁻¹·g from the estimate, `ainv` the inverse and `g`
/// the gradient of the residual pass, over the free parameters.
fn remaining_step(inp: &Inputs<'_, '_>, ainv: &DMatrix<f64>, sums: &PassSums) -> f64 {
    let g = DVector::from_iterator(inp.free.len(), inp.free.iter().map(|&i| sums.g[i]));
    let dof = (inp.n_residuals as f64 - inp.free.len() as f64).max(1.0);
    super::covariance::step_in_sigmas(ainv, &g, 2.0 * sums.half_wss / dof)
}
