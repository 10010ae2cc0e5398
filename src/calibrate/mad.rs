//! Order statistics of the residuals without copying them: the MAD scale
//! (1.4826 × the median absolute deviation) of the robust loss and the report,
//! by sampled brackets and, where a bracket misses, histograms of the values'
//! bits. The same values as selecting on a sorted copy, whatever the threads do.

use super::problem::CHUNK;
use rayon::prelude::*;

/// 1.4826 × the median absolute deviation from the median.
pub(super) fn mad_scale(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let med = *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    for x in v.iter_mut() {
        *x = (*x - med).abs();
    }
    1.4826 * *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1
}

/// [`mad_scale`] of the values `f(0)`, …, `f(n − 1)`, without a copy of them
/// (the same value: the same order statistics, by [`kth_smallest`]).
#[cfg(test)]
pub(super) fn mad_scale_of(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    mad_scales_of(n, |i| [f(i)])[0]
}

/// [`mad_scale_of`] of each of `A` series at once, `f(i)[a]` the `i`-th value of
/// series `a`: two passes over the values in all, whatever `A`.
pub(super) fn mad_scales_of<const A: usize>(
    n: usize,
    f: impl Fn(usize) -> [f64; A] + Sync,
) -> [f64; A] {
    if n == 0 {
        return [0.0; A];
    }
    let mid = n / 2;
    let med = kth_smallest_each(n, mid, &f);
    let dev = |i| {
        let x = f(i);
        std::array::from_fn(|a| (x[a] - med[a]).abs())
    };
    kth_smallest_each(n, mid, dev).map(|m| 1.4826 * m)
}

/// The key whose unsigned order is [`f64::total_cmp`]'s.
fn total_key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 {
        !b
    } else {
        b | (1 << 63)
    }
}

/// The `k`-th smallest (from 0, by [`f64::total_cmp`]) of `f(0)`, …, `f(n − 1)`, the
/// value `select_nth_unstable_by(k, total_cmp)` gives on a copy (see [`kth_smallest_each`]).
#[cfg(test)]
pub(super) fn kth_smallest(n: usize, k: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    kth_smallest_each(n, k, |i| [f(i)])[0]
}

/// The `k`-th smallest (from 0, by [`f64::total_cmp`]) of each of `A` series,
/// `f(i)[a]` the `i`-th value of series `a`: for each, the value
/// `select_nth_unstable_by(k, total_cmp)` gives on a copy, without a copy of
/// them all. A sorted sample of every (n / 16384)-th value brackets it (six
/// standard deviations of its binomial sample rank either side), one parallel pass counts
/// the values below each series' bracket and copies those inside, and the copies
/// are selected; where a bracket misses (a log in an adverse order), by
/// [`kth_smallest_hist`]. The same value either way, whatever the threads do.
pub(super) fn kth_smallest_each<const A: usize>(
    n: usize,
    k: usize,
    f: impl Fn(usize) -> [f64; A] + Sync,
) -> [f64; A] {
    const SAMPLE: usize = 1 << 14;
    if n <= 4 * SAMPLE {
        let all: Vec<[f64; A]> = (0..n).map(&f).collect();
        return std::array::from_fn(|a| {
            let mut v: Vec<f64> = all.iter().map(|x| x[a]).collect();
            *v.select_nth_unstable_by(k, f64::total_cmp).1
        });
    }
    let bracket = sample_brackets(n, k, SAMPLE, &f);
    let (below, mut inside) = count_in_brackets(n, &bracket, &f);
    std::array::from_fn(|a| {
        if below[a] <= k && k - below[a] < inside[a].len() {
            *inside[a]
                .select_nth_unstable_by(k - below[a], f64::total_cmp)
                .1
        } else {
            kth_smallest_hist(n, k, |i| f(i)[a])
        }
    })
}

/// Each series' bracket `[lo, hi]` of [`total_key`]s around its `k`-th smallest
/// of `n`, from a sorted sample of `sample` values every `n / sample` rows.
fn sample_brackets<const A: usize>(
    n: usize,
    k: usize,
    sample: usize,
    f: impl Fn(usize) -> [f64; A],
) -> [(u64, u64); A] {
    let stride = n / sample;
    let mut keys: [Vec<u64>; A] = std::array::from_fn(|_| Vec::with_capacity(sample));
    for i in 0..sample {
        let x = f(i * stride);
        for (ks, v) in keys.iter_mut().zip(x) {
            ks.push(total_key(v));
        }
    }
    let q = k as f64 / n as f64;
    let at = (q * sample as f64) as usize;
    // Six standard deviations of the sample rank of the wanted value (binomial).
    let half = (6.0 * (sample as f64 * q * (1.0 - q)).sqrt()).ceil() as usize + 1;
    keys.map(|mut ks| {
        ks.sort_unstable();
        let lo = if at < half { 0 } else { ks[at - half] };
        (lo, ks.get(at + half).copied().unwrap_or(u64::MAX))
    })
}

/// Per series, how many values fall below its bracket, and a copy of those inside.
fn count_in_brackets<const A: usize>(
    n: usize,
    bracket: &[(u64, u64); A],
    f: impl Fn(usize) -> [f64; A] + Sync,
) -> ([usize; A], [Vec<f64>; A]) {
    let empty = || ([0usize; A], std::array::from_fn(|_| Vec::new()));
    (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .fold(empty, |(mut below, mut inside), c| {
            for i in c * CHUNK..n.min((c + 1) * CHUNK) {
                let x = f(i);
                for a in 0..A {
                    let key = total_key(x[a]);
                    if key < bracket[a].0 {
                        below[a] += 1;
                    } else if key <= bracket[a].1 {
                        inside[a].push(x[a]);
                    }
                }
            }
            (below, inside)
        })
        .reduce(empty, |(mut b, mut u), (c, v)| {
            for a in 0..A {
                b[a] += c[a];
                u[a].extend_from_slice(&v[a]);
            }
            (b, u)
        })
}

/// [`kth_smallest`] by histograms: a histogram of the next 16 bits of the values'
/// [`total_key`]s finds the bucket that holds the `k`-th, and once a bucket holds
/// at most a 32nd of the values they are copied and selected.
pub(super) fn kth_smallest_hist(n: usize, k: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let limit = (n / 32).max(4096);
    let (mut prefix, mut bits, mut k) = (0u64, 0u32, k);
    loop {
        let in_prefix = |key: u64| bits == 0 || key >> (64 - bits) == prefix;
        // Counts, in parallel (integers: the same whatever the split).
        let hist = (0..n)
            .into_par_iter()
            .with_min_len(1 << 16)
            .fold(
                || vec![0usize; 1 << 16],
                |mut h, i| {
                    let key = total_key(f(i));
                    if in_prefix(key) {
                        h[((key >> (48 - bits)) & 0xffff) as usize] += 1;
                    }
                    h
                },
            )
            .reduce(
                || vec![0usize; 1 << 16],
                |mut a, b| {
                    a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                    a
                },
            );
        let (mut b, mut before) = (0usize, 0usize);
        while before + hist[b] <= k {
            before += hist[b];
            b += 1;
        }
        k -= before;
        prefix = (prefix << 16) | b as u64;
        bits += 16;
        if hist[b] <= limit || bits == 64 {
            let mut v: Vec<f64> = (0..n)
                .into_par_iter()
                .map(&f)
                .filter(|&x| total_key(x) >> (64 - bits) == prefix)
                .collect();
            return *v.select_nth_unstable_by(k, f64::total_cmp).1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use proptest::prelude::*;

    proptest! {
        /// The histogram selection gives what sorting a copy gives: any values, ties,
        /// signed zeros, and buckets too large for one level.
        #[test]
        fn mad_without_a_copy_is_the_mad_of_a_copy(
            v in prop::collection::vec(prop_oneof![
                -1e3f64..1e3,
                prop::sample::select(vec![0.0, -0.0, 1.0, -2.5, 1e-300, 3.0]),
                (0u64..50).prop_map(|k| 1.0 + k as f64 * f64::EPSILON),
            ], 1..9000),
        ) {
            let mut c = v.clone();
            let want = mad_scale(&mut c);
            prop_assert_eq!(mad_scale_of(v.len(), |i| v[i]).to_bits(), want.to_bits());
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            for k in [0, v.len() / 3, v.len() / 2, v.len() - 1] {
                prop_assert_eq!(kth_smallest(v.len(), k, |i| v[i]).to_bits(), sorted[k].to_bits());
                prop_assert_eq!(kth_smallest_hist(v.len(), k, |i| v[i]).to_bits(), sorted[k].to_bits());
            }
        }
    }

    /// Past the copied sizes, the sampled bracket (and, where the order of the values
    /// defeats the sample, the histograms) gives the order statistic of a sorted copy.
    #[test]
    fn the_sampled_bracket_finds_the_order_statistic_in_any_order() {
        let n = 300_007usize;
        let shuffled: Vec<f64> = (0..n as u64)
            .map(|i| ((i * 2_654_435_761) % 1_000_003) as f64 * 1e-3 - 400.0)
            .collect();
        // Sorted values every sample hits at the same place, and many ties.
        let sorted_in: Vec<f64> = (0..n).map(|i| (i / 3) as f64).collect();
        let adverse: Vec<f64> = (0..n)
            .map(|i| if i % 18 == 0 { 0.0 } else { i as f64 })
            .collect();
        for v in [shuffled, sorted_in, adverse] {
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            for k in [0, 1, n / 4, n / 2, n / 2 + 1, n - 2, n - 1] {
                assert_eq!(
                    kth_smallest(n, k, |i| v[i]).to_bits(),
                    sorted[k].to_bits(),
                    "k {k}"
                );
            }
            let mut c = v.clone();
            assert_eq!(
                mad_scale_of(n, |i| v[i]).to_bits(),
                mad_scale(&mut c).to_bits()
            );
        }
    }

    /// Three series at once, one of them in an order that defeats the sample: each
    /// series' order statistics and MAD are those of its own sorted copy.
    #[test]
    fn three_series_at_once_match_each_alone() {
        let n = 200_003usize;
        let series = |i: usize| {
            let i64_ = i as u64;
            [
                ((i64_ * 2_654_435_761) % 1_000_003) as f64 * 1e-3 - 400.0,
                if i.is_multiple_of(12) { 0.0 } else { i as f64 },
                ((i64_ * 40_503) % 65_537) as f64 * -0.5,
            ]
        };
        let mut want: [Vec<f64>; 3] =
            std::array::from_fn(|a| (0..n).map(|i| series(i)[a]).collect());
        for k in [0, n / 2, n - 1] {
            let got = kth_smallest_each(n, k, series);
            for a in 0..3 {
                let mut c = want[a].clone();
                let w = *c.select_nth_unstable_by(k, f64::total_cmp).1;
                assert_eq!(got[a].to_bits(), w.to_bits(), "series {a}, k {k}");
            }
        }
        let got = mad_scales_of(n, series);
        for a in 0..3 {
            assert_eq!(
                got[a].to_bits(),
                mad_scale(&mut want[a]).to_bits(),
                "series {a}"
            );
        }
    }

    /// Values packed closer than one bucket (every level of the histogram is used).
    #[test]
    fn kth_smallest_resolves_values_a_few_ulps_apart() {
        let v: Vec<f64> = (0..20_000u64)
            .map(|i| f64::from_bits(1.0f64.to_bits() + (i * 7919) % 13))
            .collect();
        let mut sorted = v.clone();
        sorted.sort_by(f64::total_cmp);
        for k in [0, 1, 9_999, 10_000, 19_999] {
            assert_eq!(kth_smallest(v.len(), k, |i| v[i]), sorted[k]);
        }
        let mut c = v.clone();
        assert_eq!(mad_scale_of(v.len(), |i| v[i]), mad_scale(&mut c));
    }
}
