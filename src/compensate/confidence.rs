//! The 95 % bound of the verification (docs/MODEL.md §8.2, "The 95 % bound"): per axis, the
//! 95th percentile, over rigs drawn from N(estimate, covariance) of the calibration, of the
//! worst |error| at the verification's points, without and with the table. When the
//! covariance's scale was estimated from the residuals ([`TermCovariance::dof`], the
//! calibration's `std_dof`), the draws are from the multivariate t with those degrees of
//! freedom instead: the normal's draws take an estimated σ as exact and undercover.
//!
//! The error at a point is linear in the drawn terms to within the squared uncertainty
//! (relative size about σ in radians, 1e-5 for σ = 2″): it is linearised once, with the
//! exact model stepped one standard deviation along each principal axis of the covariance,
//! and each draw's worst case over the points is then exact for that linear model, found by
//! branch and bound over tiles of points (a tile is skipped when its centre's value plus its
//! radius cannot beat the worst found). So the draws are cheap, and there are many of them:
//! 11,999 by default, doubled (twice at most) while a bound's Monte Carlo standard error is
//! above 0.02 of the worst case's standard deviation. The draws are seeded from the
//! calibration's content (estimate and covariance): the same calibration gives the same
//! bound, two calibrations independent draws. The bound is the k-th smallest worst case,
//! k = ⌈0.95·(n + 1)⌉: with n + 1 a multiple of 20 its nominal level is exactly 95 %.

use super::error_model::rig_attitude;
use super::verify::{TermCovariance, VerifySettings};
use super::{CompensationTable, ErrorModel};
use crate::model::{rad_to_arcsec, JointAngles, ModelKind, RigParams};
use crate::terms::{Term, TermFamily, TermValues};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{ChiSquared, Distribution, StandardNormal};
use rayon::prelude::*;

/// The largest Monte Carlo standard error of a bound the draws are grown to reach, as a
/// fraction of the worst case's standard deviation over the draws.
pub const MC_ERROR_TARGET: f64 = 0.02;

/// The 95 % bound and its Monte Carlo figures (arcsec), per axis [yaw, roll, pitch].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Confidence95 {
    /// The bound without the table.
    pub before_arcsec: [f64; 3],
    /// The bound with the table.
    pub after_arcsec: [f64; 3],
    /// Monte Carlo standard error of `before_arcsec`: half the spread of the order
    /// statistics √(n·0.95·0.05) ranks either side of the bound's.
    pub mc_error_before_arcsec: [f64; 3],
    /// The same for `after_arcsec`.
    pub mc_error_after_arcsec: [f64; 3],
    /// Standard deviation of the worst case over the draws, without the table.
    pub sd_before_arcsec: [f64; 3],
    /// The same with the table.
    pub sd_after_arcsec: [f64; 3],
    /// Draws made.
    pub samples: usize,
    /// The seed they were drawn with (from the calibration's content and the settings' seed).
    pub seed: u64,
}

/// The rank (1-based) of the 95 % bound among `n` sorted worst cases: ⌈0.95·(n + 1)⌉,
/// at most `n`. The k-th smallest of n exchangeable draws exceeds a further one with
/// probability k/(n + 1): exactly 0.95 when n + 1 is a multiple of 20.
///
/// ```
/// use dockcal::compensate::verify::bound_rank;
/// assert_eq!(bound_rank(11_999), 11_400);
/// assert_eq!(bound_rank(19), 19);
/// assert_eq!(bound_rank(200), 191);
/// ```
pub fn bound_rank(n: usize) -> usize {
    // 19/20 exactly in integers: ⌈19·(n + 1)/20⌉.
    ((19 * (n + 1)).div_ceil(20)).clamp(1, n.max(1))
}

/// FNV-1a over the words that make the calibration: the draws' seed.
fn content_seed(params: &RigParams, cov: &TermCovariance, s: &VerifySettings) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |w: u64| {
        for b in w.to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    };
    eat(s.seed);
    eat(cov.dof.unwrap_or(f64::INFINITY).to_bits());
    params.to_array().iter().for_each(|x| eat(x.to_bits()));
    s.joint_scale.iter().for_each(|x| eat(x.to_bits()));
    s.mount.iter().for_each(|x| eat(x.to_bits()));
    for (t, row) in cov.terms.iter().zip(&cov.cov) {
        eat(t.index() as u64);
        row.iter().for_each(|x| eat(x.to_bits()));
    }
    h
}

/// The χ² of a multivariate t's scale, for a covariance whose scale was estimated with
/// `dof` degrees of freedom (`None`, not finite or not positive: a known covariance, the
/// normal).
fn student(dof: Option<f64>) -> Option<(ChiSquared<f64>, f64)> {
    let nu = dof.filter(|v| v.is_finite() && *v > 0.0)?;
    ChiSquared::new(nu).ok().map(|c| (c, nu))
}

/// One draw's whitened deviation onto `z`: `r` standard normals, all divided by
/// √(χ²_ν/ν) for a multivariate t with ν degrees of freedom. A covariance σ̂²·C whose
/// scale has ν·σ̂²/σ² ~ χ²_ν: the t draw about the estimate is the pivot's own law, so a
/// bound that is homogeneous in the deviation (the worst case after an unbiased table)
/// covers exactly 95 %, where normal draws cover P(|t_ν| ≤ 1.96) (93.7 % at ν = 22).
fn draw(rng: &mut ChaCha8Rng, r: usize, t: Option<&(ChiSquared<f64>, f64)>, z: &mut Vec<f64>) {
    let start = z.len();
    z.extend((0..r).map(|_| -> f64 { StandardNormal.sample(rng) }));
    if let Some((chi, nu)) = t {
        let k = (nu / chi.sample(rng).max(f64::MIN_POSITIVE)).sqrt();
        z[start..].iter_mut().for_each(|x| *x *= k);
    }
}

/// Whether the verified rig has the term `t` as a rig error, drawn by the bound.
fn drawn(t: Term, mounted: bool) -> bool {
    match t.family() {
        TermFamily::Paper | TermFamily::Scale => true,
        TermFamily::Mount => mounted,
        TermFamily::Target => false,
    }
}

/// The covariance's principal axes over the drawn terms, each scaled to one standard
/// deviation (in the order of `cov.terms`; undrawn terms 0): cov = Σ_k L_k L_kᵀ.
fn directions(cov: &TermCovariance, mounted: bool) -> Vec<Vec<f64>> {
    let n = cov.terms.len();
    let keep = |i: usize| drawn(cov.terms[i], mounted);
    let c = nalgebra::DMatrix::from_fn(n, n, |i, j| {
        if keep(i) && keep(j) {
            cov.cov[i][j]
        } else {
            0.0
        }
    });
    let eig = c.symmetric_eigen();
    let top = eig.eigenvalues.iter().fold(0.0f64, |m, &v| m.max(v));
    (0..n)
        .filter(|&k| eig.eigenvalues[k] > top * 1e-24 && eig.eigenvalues[k] > 0.0)
        .map(|k| {
            let sd = eig.eigenvalues[k].sqrt();
            (0..n).map(|i| sd * eig.eigenvectors[(i, k)]).collect()
        })
        .collect()
}

/// The rig at the estimate moved by `d` (in the order of `cov.terms`, drawn terms only).
fn moved(base: &TermValues, terms: &[Term], d: &[f64], mounted: bool) -> ErrorModel {
    let mut v = *base;
    for (t, x) in terms.iter().zip(d) {
        if drawn(*t, mounted) {
            v.set(*t, v.get(*t) + x);
        }
    }
    let k = [Term::ScalePsi, Term::ScaleTheta, Term::ScalePhi].map(|t| v.get(t));
    let m = [v.get(Term::MountX), v.get(Term::MountY)];
    ErrorModel::new(v.rig_params(), ModelKind::Exact)
        .with_joint_scale(k)
        .with_mount(if mounted { m } else { [0.0; 2] })
}

/// The linear model of the six worst cases' channels (before yaw, roll, pitch; after yaw,
/// roll, pitch): per channel and point, the value at the estimate and its change per unit
/// of each whitened direction, `r + 1` numbers a point, points in tile order.
struct Linear {
    r: usize,
    rows: [Vec<f64>; 6],
}

/// Linearises the errors at `pts` (already in tile order) about `models[0]` with the
/// steps `models[1..]`.
fn linearise(table: &CompensationTable, models: &[ErrorModel], pts: &[JointAngles]) -> Linear {
    let r = models.len() - 1;
    let per: Vec<Vec<f64>> = pts
        .par_iter()
        .map(|d| {
            let c = table.command(d);
            let ideal = ModelKind::Exact.attitude(&RigParams::ideal(), d);
            let (b0, a0) = (rig_attitude(&models[0], d), rig_attitude(&models[0], &c));
            let mut row = vec![0.0; 6 * (r + 1)];
            let (mb, ma) = (b0.minus(&ideal), a0.minus(&ideal));
            for a in 0..3 {
                row[a * (r + 1)] = mb[a];
                row[(a + 3) * (r + 1)] = ma[a];
            }
            for (k, q) in models[1..].iter().enumerate() {
                let (db, da) = (
                    rig_attitude(q, d).minus(&b0),
                    rig_attitude(q, &c).minus(&a0),
                );
                for a in 0..3 {
                    row[a * (r + 1) + 1 + k] = db[a];
                    row[(a + 3) * (r + 1) + 1 + k] = da[a];
                }
            }
            row
        })
        .collect();
    let rows = std::array::from_fn(|ch| {
        per.iter()
            .flat_map(|p| p[ch * (r + 1)..(ch + 1) * (r + 1)].iter().copied())
            .collect()
    });
    Linear { r, rows }
}

/// Points in tiles of 8 × 8 within each slice, tiles in groups of 4 × 4: the order of
/// the points (indices into slice-major, x-major points), the tiles' ranges in it, and
/// the groups' ranges of tiles.
struct Tiling {
    slices: usize,
    order: Vec<usize>,
    tiles: Vec<std::ops::Range<usize>>,
    groups: Vec<std::ops::Range<usize>>,
}

fn tiling(slices: usize, nx: usize, ny: usize) -> Tiling {
    const T: usize = 8;
    const G: usize = 4 * T;
    let mut t = Tiling {
        slices,
        order: Vec::with_capacity(slices * nx * ny),
        tiles: Vec::new(),
        groups: Vec::new(),
    };
    for s in 0..slices {
        for gx in (0..nx).step_by(G) {
            for gy in (0..ny).step_by(G) {
                let first = t.tiles.len();
                for tx in (gx..(gx + G).min(nx)).step_by(T) {
                    for ty in (gy..(gy + G).min(ny)).step_by(T) {
                        let start = t.order.len();
                        for ix in tx..(tx + T).min(nx) {
                            for iy in ty..(ty + T).min(ny) {
                                t.order.push((s * nx + ix) * ny + iy);
                            }
                        }
                        t.tiles.push(start..t.order.len());
                    }
                }
                t.groups.push(first..t.tiles.len());
            }
        }
    }
    t
}

/// A ball over a set of points of one channel: the centre's `r + 1` numbers, then the
/// radius of the values and of the direction vectors.
fn ball(rows: &[f64], r: usize, pts: std::ops::Range<usize>) -> Vec<f64> {
    let n = pts.len().max(1) as f64;
    let mut c = vec![0.0; r + 3];
    for s in pts.clone() {
        for j in 0..=r {
            c[j] += rows[s * (r + 1) + j] / n;
        }
    }
    for s in pts {
        let p = &rows[s * (r + 1)..(s + 1) * (r + 1)];
        c[r + 1] = c[r + 1].max((p[0] - c[0]).abs());
        let d2: f64 = (1..=r).map(|j| (p[j] - c[j]).powi(2)).sum();
        c[r + 2] = c[r + 2].max(d2.sqrt());
    }
    c
}

/// One channel's tiles and groups as balls, `r + 3` numbers each, and which groups
/// repeat the first slice's group at their place exactly (rows equal bit for bit).
struct Balls {
    tiles: Vec<f64>,
    groups: Vec<f64>,
    repeat: Vec<bool>,
}

fn balls(rows: &[f64], r: usize, t: &Tiling) -> Balls {
    let tiles = t
        .tiles
        .iter()
        .flat_map(|p| ball(rows, r, p.clone()))
        .collect();
    let groups = t
        .groups
        .iter()
        .flat_map(|g| ball(rows, r, t.tiles[g.start].start..t.tiles[g.end - 1].end))
        .collect();
    let per = t.groups.len() / t.slices.max(1);
    let span = |g: usize| {
        let r0 = t.tiles[t.groups[g].start].start;
        let r1 = t.tiles[t.groups[g].end - 1].end;
        &rows[r0 * (r + 1)..r1 * (r + 1)]
    };
    let repeat = (0..t.groups.len())
        .map(|g| g >= per && span(g) == span(g % per))
        .collect();
    Balls {
        tiles,
        groups,
        repeat,
    }
}

/// |value + direction·z| of `r + 1` numbers.
fn value(p: &[f64], z: &[f64]) -> f64 {
    (p[0] + p[1..].iter().zip(z).map(|(b, x)| b * x).sum::<f64>()).abs()
}

/// The largest value a ball can take at `z` (|z| = `zn`), rounded up.
fn reach(c: &[f64], z: &[f64], zn: f64) -> f64 {
    let r = z.len();
    (value(&c[..=r], z) + c[r + 1] + c[r + 2] * zn) * (1.0 + 1e-12)
}

/// The worst value over all points at `z` and where: starting from the points `cand`,
/// then every group and tile whose ball can beat it (a tile whose rows repeat an earlier
/// slice's, such as a (ψ, θ) table's yaw and roll at every φ, is not visited twice).
fn worst(rows: &[f64], r: usize, t: &Tiling, b: &Balls, cand: &[usize], z: &[f64]) -> (f64, usize) {
    let zn = z.iter().map(|x| x * x).sum::<f64>().sqrt();
    let w = r + 1;
    let mut best = (-1.0, 0);
    for &s in cand {
        let v = value(&rows[s * w..(s + 1) * w], z);
        if v > best.0 {
            best = (v, s);
        }
    }
    for (g, tiles) in t.groups.iter().enumerate() {
        if b.repeat[g] || reach(&b.groups[g * (r + 3)..(g + 1) * (r + 3)], z, zn) <= best.0 {
            continue;
        }
        for k in tiles.clone() {
            if reach(&b.tiles[k * (r + 3)..(k + 1) * (r + 3)], z, zn) <= best.0 {
                continue;
            }
            for s in t.tiles[k].clone() {
                let v = value(&rows[s * w..(s + 1) * w], z);
                if v > best.0 {
                    best = (v, s);
                }
            }
        }
    }
    best
}

/// Per channel: (the bound, its Monte Carlo standard error, the standard deviation), rad.
fn stats(w: &[[f64; 6]]) -> [(f64, f64, f64); 6] {
    let n = w.len();
    std::array::from_fn(|ch| {
        let mut v: Vec<f64> = w.iter().map(|x| x[ch]).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        let k = bound_rank(n) - 1;
        let h = (n as f64 * 0.95 * 0.05).sqrt().ceil() as usize;
        let se = (v[(k + h).min(n - 1)] - v[k.saturating_sub(h)]) / 2.0;
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n.max(2) - 1) as f64;
        (v[k], se, var.sqrt())
    })
}

/// The 95 % bound at `pts` (slice-major, x-major, `shape` = [slices, nx, ny]) over rigs
/// drawn from N(estimate, cov) (the terms the rig has; see [`super::verify::verify_terms`]).
pub(super) fn confidence95(
    table: &CompensationTable,
    params: &RigParams,
    cov: &TermCovariance,
    pts: &[JointAngles],
    shape: [usize; 3],
    s: &VerifySettings,
) -> Confidence95 {
    let mounted = s.mount != [0.0; 2];
    let dirs = directions(cov, mounted);
    let r = dirs.len();
    let base = s.error_model(params).term_values();
    let zero = vec![0.0; cov.terms.len()];
    let models: Vec<ErrorModel> = std::iter::once(&zero)
        .chain(&dirs)
        .map(|d| moved(&base, &cov.terms, d, mounted))
        .collect();
    let t = tiling(shape[0], shape[1], shape[2]);
    let tiled: Vec<JointAngles> = t.order.iter().map(|&i| pts[i]).collect();
    let lin = linearise(table, &models, &tiled);
    let balls: Vec<Balls> = lin.rows.iter().map(|rows| balls(rows, r, &t)).collect();
    let seed = content_seed(params, cov, s);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t_scale = student(cov.dof);
    let n0 = s.confidence_samples.max(1);
    let mut z: Vec<f64> = Vec::new();
    let mut w: Vec<[f64; 6]> = Vec::new();
    let mut cand: [Vec<usize>; 6] = Default::default();
    let mut n = n0;
    loop {
        if r == 0 {
            // No uncertainty: every draw is the estimate.
            let one = std::array::from_fn(|ch| worst(&lin.rows[ch], 0, &t, &balls[ch], &[], &[]).0);
            w = vec![one; n];
        } else {
            for _ in w.len()..n {
                draw(&mut rng, r, t_scale.as_ref(), &mut z);
            }
            if w.is_empty() {
                cand = pilot(&lin, &t, &balls, &z[..n.min(64) * r]);
            }
            let new: Vec<[f64; 6]> = z[w.len() * r..]
                .par_chunks(r * 64)
                .flat_map_iter(|zs| {
                    let (lin, t, balls, cand) = (&lin, &t, &balls, &cand);
                    zs.chunks(r).map(move |zz| {
                        std::array::from_fn(|ch| {
                            worst(&lin.rows[ch], r, t, &balls[ch], &cand[ch], zz).0
                        })
                    })
                })
                .collect();
            w.extend(new);
        }
        let st = stats(&w);
        let met = st.iter().all(|x| x.1 <= MC_ERROR_TARGET * x.2);
        if met || 2 * n + 1 > 4 * n0 + 3 {
            let pick = |ch: usize, f: fn(&(f64, f64, f64)) -> f64| -> [f64; 3] {
                std::array::from_fn(|a| rad_to_arcsec(f(&st[ch + a])))
            };
            return Confidence95 {
                before_arcsec: pick(0, |x| x.0),
                after_arcsec: pick(3, |x| x.0),
                mc_error_before_arcsec: pick(0, |x| x.1),
                mc_error_after_arcsec: pick(3, |x| x.1),
                sd_before_arcsec: pick(0, |x| x.2),
                sd_after_arcsec: pick(3, |x| x.2),
                samples: n,
                seed,
            };
        }
        n = 2 * n + 1;
    }
}

/// The points where the first draws' worst cases are, per channel: the starting values
/// of every draw's branch and bound.
fn pilot(lin: &Linear, t: &Tiling, balls: &[Balls], z: &[f64]) -> [Vec<usize>; 6] {
    let r = lin.r;
    std::array::from_fn(|ch| {
        let mut c: Vec<usize> = Vec::new();
        for zz in z.chunks(r) {
            let (_, at) = worst(&lin.rows[ch], r, t, &balls[ch], &c, zz);
            if !c.contains(&at) {
                c.push(at);
            }
        }
        c
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid2;
    use crate::model::arcsec_to_rad;

    /// A 3 × 3-node table undoing the biases of a rig, 17 × 17 points at φ = 0 and 10°,
    /// and a correlated covariance of σ = 1″ on the paper's five.
    fn setup() -> (
        CompensationTable,
        RigParams,
        TermCovariance,
        Vec<JointAngles>,
    ) {
        let ax = vec![0.0, 5f64.to_radians(), 10f64.to_radians()];
        let nodes = Grid2::new(ax.clone(), ax).unwrap();
        let p = RigParams::from_arcsec(24.0, -17.5, 22.0, -15.0, 12.0);
        let off = vec![[-p.bias_psi, -p.bias_theta, -p.bias_phi]; 9];
        let table = CompensationTable::new(nodes.clone(), off).unwrap();
        let grid = super::super::refine(&nodes, 8);
        let pts = [0.0, 10f64.to_radians()]
            .iter()
            .flat_map(|&f| grid.nodes().map(move |(a, b)| JointAngles::new(a, b, f)))
            .collect();
        let s2 = arcsec_to_rad(1.0).powi(2);
        let c =
            std::array::from_fn(|i| std::array::from_fn(|j| if i == j { s2 } else { 0.3 * s2 }));
        (table, p, TermCovariance::paper(&c), pts)
    }

    fn linear(
        table: &CompensationTable,
        p: &RigParams,
        cov: &TermCovariance,
        pts: &[JointAngles],
    ) -> (Linear, Tiling, Vec<Vec<f64>>, Vec<ErrorModel>) {
        let dirs = directions(cov, false);
        let base = VerifySettings::default().error_model(p).term_values();
        let zero = vec![0.0; 5];
        let models: Vec<ErrorModel> = std::iter::once(&zero)
            .chain(&dirs)
            .map(|d| moved(&base, &cov.terms, d, false))
            .collect();
        let t = tiling(2, 17, 17);
        let tiled: Vec<JointAngles> = t.order.iter().map(|&i| pts[i]).collect();
        (linearise(table, &models, &tiled), t, dirs, models)
    }

    #[test]
    fn branch_and_bound_finds_every_draws_worst_point() {
        let (table, p, cov, pts) = setup();
        let (lin, t, _, _) = linear(&table, &p, &cov, &pts);
        assert_eq!(lin.r, 5);
        let b: Vec<Balls> = lin.rows.iter().map(|rows| balls(rows, 5, &t)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let z: Vec<f64> = (0..5 * 300)
            .map(|_| -> f64 { StandardNormal.sample(&mut rng) })
            .collect();
        let cand = pilot(&lin, &t, &b, &z[..5 * 20]);
        for zz in z.chunks(5) {
            for ch in 0..6 {
                let brute = (0..t.order.len())
                    .map(|s| value(&lin.rows[ch][s * 6..(s + 1) * 6], zz))
                    .fold(0.0f64, f64::max);
                assert_eq!(worst(&lin.rows[ch], 5, &t, &b[ch], &cand[ch], zz).0, brute);
                assert_eq!(worst(&lin.rows[ch], 5, &t, &b[ch], &[], zz).0, brute);
            }
        }
    }

    #[test]
    fn the_linearised_worst_case_is_the_exact_models() {
        let (table, p, cov, pts) = setup();
        let (lin, t, dirs, _) = linear(&table, &p, &cov, &pts);
        let b: Vec<Balls> = lin.rows.iter().map(|rows| balls(rows, 5, &t)).collect();
        let base = VerifySettings::default().error_model(&p).term_values();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..20 {
            let z: Vec<f64> = (0..5)
                .map(|_| {
                    let x: f64 = StandardNormal.sample(&mut rng);
                    3.0 * x
                })
                .collect();
            let d: Vec<f64> = (0..5)
                .map(|i| (0..5).map(|k| z[k] * dirs[k][i]).sum())
                .collect();
            let q = moved(&base, &cov.terms, &d, false);
            for a in 0..3 {
                let exact = |tab: Option<&CompensationTable>| {
                    pts.iter()
                        .map(|x| {
                            super::super::attitude_error(&q, &tab.map_or(*x, |t| t.command(x)), x)
                                [a]
                                .abs()
                        })
                        .fold(0.0f64, f64::max)
                };
                for (ch, tab) in [(a, None), (a + 3, Some(&table))] {
                    let lin_w = worst(&lin.rows[ch], 5, &t, &b[ch], &[], &z).0;
                    // Draws of 3σ: the quadratic term is about (15 µrad)² per unit curvature.
                    assert!(
                        (lin_w - exact(tab)).abs() < 1e-9,
                        "channel {ch}: {lin_w} vs {}",
                        exact(tab)
                    );
                }
            }
        }
    }

    /// An ideal rig, no table, only Δψ uncertain (σ = 2″, its scale's degrees of freedom
    /// `dof`): the bound and the largest unit response max|∂γ/∂Δψ|·σ over the points (″).
    fn one_direction(dof: Option<f64>) -> (Confidence95, f64) {
        let (table, _, _, pts) = setup();
        let zero_table = CompensationTable::zero(table.grid().clone());
        let mut c = [[0.0; 5]; 5];
        let sd = arcsec_to_rad(2.0);
        c[2][2] = sd * sd;
        let cov = TermCovariance::paper(&c).with_dof(dof);
        let s = VerifySettings::default();
        let ideal = RigParams::ideal();
        let b = confidence95(&zero_table, &ideal, &cov, &pts, [2, 17, 17], &s);
        let moved = RigParams::from_array([0.0, 0.0, sd, 0.0, 0.0]);
        let unit = pts
            .iter()
            .map(|x| super::super::attitude_error(&s.error_model(&moved), x, x)[0].abs())
            .fold(0.0f64, f64::max);
        (b, rad_to_arcsec(unit))
    }

    #[test]
    fn one_direction_gives_the_half_normals_quantile() {
        // The worst yaw over the points is |z|·max|∂γ/∂Δψ|·σ, whose 95 % point is
        // 1.959964 of the largest unit response.
        let (b, unit) = one_direction(None);
        let want = 1.959964 * unit;
        let got = b.before_arcsec[0];
        assert!(
            (got - want).abs() < 3.0 * b.mc_error_before_arcsec[0],
            "{got} vs {want} ± {}",
            b.mc_error_before_arcsec[0]
        );
        assert!(
            b.mc_error_before_arcsec[0] <= MC_ERROR_TARGET * b.sd_before_arcsec[0],
            "{b:?}"
        );
        // The half-normal's sd, 0.6028 of the unit response.
        assert!(
            (b.sd_before_arcsec[0] / unit - 0.60281).abs() < 0.01,
            "{b:?}"
        );
    }

    #[test]
    fn an_estimated_scale_draws_students_t_and_covers() {
        // As above with σ̂ = 2″ estimated on ν = 22 degrees of freedom (24 rows, two terms
        // on the axis): the worst yaw is |t₂₂|·max|∂γ/∂Δψ|·σ̂, whose 95 % point is
        // t₂₂(0.975) = 2.073873 (a t table) of the unit response. The pivot: with the truth
        // at σ·z and σ̂² ~ σ²·χ²₂₂/22, such a bound covers exactly 95 %; the normal's 1.96
        // covers P(|t₂₂| ≤ 1.96) = 0.9373 (a t table), and is 5.5 % short of it here.
        let (t, unit) = one_direction(Some(22.0));
        let (got, mc) = (
            t.before_arcsec[0] / unit,
            t.mc_error_before_arcsec[0] / unit,
        );
        assert!((got - 2.073873).abs() < 3.0 * mc, "{got} ± {mc}");
        assert!(got > 1.959964 + 6.0 * mc, "{got} ± {mc}");
        assert!(
            mc <= MC_ERROR_TARGET * t.sd_before_arcsec[0] / unit,
            "{t:?}"
        );
        // The limits: a known covariance and ν → ∞ are the normal's.
        for dof in [None, Some(f64::INFINITY), Some(0.0)] {
            let n = one_direction(dof).0.before_arcsec[0] / unit;
            assert!((n - 1.959964).abs() < 0.04, "{dof:?}: {n}");
        }
        assert_ne!(one_direction(Some(23.0)).0.seed, t.seed);
    }

    #[test]
    fn the_draws_are_the_calibrations_own_and_enough() {
        let (table, p, cov, pts) = setup();
        let s = VerifySettings::default();
        let a = confidence95(&table, &p, &cov, &pts, [2, 17, 17], &s);
        assert_eq!(a, confidence95(&table, &p, &cov, &pts, [2, 17, 17], &s));
        for k in 0..3 {
            assert!(
                a.mc_error_before_arcsec[k] <= MC_ERROR_TARGET * a.sd_before_arcsec[k],
                "{a:?}"
            );
            assert!(
                a.mc_error_after_arcsec[k] <= MC_ERROR_TARGET * a.sd_after_arcsec[k],
                "{a:?}"
            );
        }
        assert!(a.samples >= 11_999 && (a.samples + 1).is_multiple_of(20));
        let mut other = cov.clone();
        other.cov[0][0] *= 1.0 + 1e-12;
        let b = confidence95(&table, &p, &other, &pts, [2, 17, 17], &s);
        assert_ne!(a.seed, b.seed);
        assert_ne!(a.after_arcsec, b.after_arcsec);
        // Independent draws: the two bounds differ by about their Monte Carlo errors.
        for k in 0..3 {
            let d = (a.after_arcsec[k] - b.after_arcsec[k]).abs();
            assert!(
                d < 5.0 * a.mc_error_after_arcsec[k] * 2f64.sqrt(),
                "{a:?} {b:?}"
            );
        }
    }
}
