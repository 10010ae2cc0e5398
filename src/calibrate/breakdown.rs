//! The breakdown diagnostic of a robust fit (issue 26 item 2, docs/MODEL.md
//! §8.1): a robust fit that lands far from the squared-loss fit it started
//! from, measured in that fit's standard errors, is restarted from the
//! squared-loss fit under the final robust objective (the better-cost
//! solution is kept, [`super::schedule`]); where it stays far and no
//! residual it down-weights is a clear outlier, the report warns and names
//! the down-weighted rows. Independently, a down-weighted residual whose row
//! would carry a large share of a term at full weight (its leverage) is named
//! in a warning: the estimate rests on that row being an outlier.

use super::problem::{Problem, RowModel};
use nalgebra::{DMatrix, DVector};

/// A robust estimate further than this from the squared-loss fit (in the
/// squared-loss fit's standard errors, in any free parameter) is "far". On
/// clean logs the two differ by about 0.2–0.3 σ (the robust loss' 95 %
/// efficiency), so 4 is reached only by a different solution or by outliers.
pub(super) const FAR_SIGMAS: f64 = 4.0;

/// A down-weighted residual beyond this many robust scales is a clear
/// outlier: it explains a robust fit's move away from the squared-loss fit.
pub(super) const CLEAR_OUTLIER: f64 = 4.0;

/// A residual with an IRLS weight below this is down-weighted.
pub(super) const DOWN_WEIGHT: f64 = 0.5;

/// A down-weighted residual whose row's leverage at full weight,
/// q = J̃ᵀ(JᵀWJ)⁻¹J̃ with JᵀWJ the robust fit's, is at least this carries a
/// term: half or more of some combination of the terms would rest on it.
pub(super) const CARRY_LEVERAGE: f64 = 0.5;

/// The most rows a warning names.
const NAMED: usize = 10;

/// A robust fit that stayed far from the squared-loss fit with no clear
/// outlier to explain it.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Breakdown {
    /// The largest distance of the robust estimate from the squared-loss
    /// fit, in the squared-loss fit's standard errors.
    pub moved_sigmas: f64,
    /// The log lines of the down-weighted rows (ascending).
    pub lines: Vec<usize>,
}

/// The largest |p − q|ᵢ / σᵢ over the free parameters, σ from (JᵀWJ)⁻¹ of
/// the squared-loss fit (`jtwj`); infinite where it cannot be inverted.
pub(super) fn moved_in_sigmas(p: &DVector<f64>, q: &DVector<f64>, jtwj: &DMatrix<f64>) -> f64 {
    let Some(ai) = super::covariance::inverse_normal(jtwj) else {
        return f64::INFINITY;
    };
    (0..p.len())
        .map(|i| (p[i] - q[i]).abs() / ai[(i, i)].max(1e-300).sqrt())
        .fold(0.0, f64::max)
}

/// The diagnostic at the robust estimate `p` of `problem`, the squared-loss
/// fit at `squared` (its free parameters and JᵀWJ): `None` unless the robust
/// fit is far from it and none of the residuals it down-weights is a clear
/// outlier.
pub(super) fn diagnose<M: RowModel<N>, const N: usize>(
    problem: &Problem<'_, M, N>,
    p: &DVector<f64>,
    squared: &(DVector<f64>, DMatrix<f64>),
) -> Option<Breakdown> {
    let moved = moved_in_sigmas(p, &squared.0, &squared.1);
    if moved.is_nan() || moved <= FAR_SIGMAS {
        return None;
    }
    let u = problem.normalised_residuals(&problem.values(p));
    let tuning = problem.loss.tuning();
    let mut lines = Vec::new();
    for (ax, ua) in u.iter().enumerate() {
        let scale = problem.scale[ax];
        for (i, &x) in ua.iter().enumerate() {
            if problem.loss.rho_weight(x, tuning * scale).1 >= DOWN_WEIGHT {
                continue;
            }
            if x.abs() >= CLEAR_OUTLIER * scale {
                return None;
            }
            lines.push(problem.rows.get(i).line);
        }
    }
    lines.sort_unstable();
    lines.dedup();
    Some(Breakdown {
        moved_sigmas: moved,
        lines,
    })
}

/// The lines named in a warning: the first [`NAMED`] and how many more.
fn named(lines: &[usize]) -> String {
    let mut s: Vec<String> = lines.iter().take(NAMED).map(|l| l.to_string()).collect();
    if lines.len() > NAMED {
        s.push(format!("and {} more", lines.len() - NAMED));
    }
    if s.is_empty() {
        "none".into()
    } else {
        s.join(", ")
    }
}

/// The warning of a [`Breakdown`].
pub(super) fn warning(b: &Breakdown) -> String {
    format!(
        "possible breakdown of the robust fit: it lies {:.1} sigma (the squared-loss fit's) from the squared-loss fit, also after a restart from it, and no residual it down-weights is beyond {CLEAR_OUTLIER} robust scales; it rests on down-weighting log lines {}: if those rows are not outliers, use --loss squared",
        b.moved_sigmas,
        named(&b.lines)
    )
}

/// The warning naming down-weighted residuals that carry a term: `carriers`
/// holds (log line, axis name, leverage at full weight); none, no warning.
pub(super) fn carrier_warning(carriers: &[(usize, &str, f64)]) -> Option<String> {
    if carriers.is_empty() {
        return None;
    }
    let worst = carriers.iter().map(|c| c.2).fold(0.0, f64::max);
    let list: Vec<String> = carriers
        .iter()
        .take(NAMED)
        .map(|(l, a, _)| format!("line {l} {a}"))
        .collect();
    let more = match carriers.len() > NAMED {
        true => format!(" and {} more", carriers.len() - NAMED),
        false => String::new(),
    };
    Some(format!(
        "possible breakdown of the robust fit: down-weighted residuals carry a term (leverage at full weight up to {worst:.2}, warning at {CARRY_LEVERAGE}): {}{more}; the estimate rests on these rows being outliers: check them, or measure more poses near them",
        list.join(", ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_distance_is_in_the_squared_fits_sigmas() {
        // (JᵀWJ)⁻¹ = diag(4, 0.25): σ = 2 and 0.5.
        let jtwj = DMatrix::from_diagonal(&DVector::from_vec(vec![0.25, 4.0]));
        let p = DVector::from_vec(vec![1.0, 3.0]);
        let q = DVector::from_vec(vec![0.0, 2.0]);
        assert!((moved_in_sigmas(&p, &q, &jtwj) - 2.0).abs() < 1e-12);
        assert!(moved_in_sigmas(&p, &q, &DMatrix::zeros(2, 2)).is_infinite());
    }

    #[test]
    fn the_warnings_name_the_rows() {
        let b = Breakdown {
            moved_sigmas: 6.25,
            lines: (2..15).collect(),
        };
        let w = warning(&b);
        assert!(
            w.contains("6.2 sigma") && w.contains("2, 3, 4") && w.contains("and 3 more"),
            "{w}"
        );
        assert_eq!(carrier_warning(&[]), None);
        let c = carrier_warning(&[(7, "roll", 0.8)]).unwrap();
        assert!(c.contains("line 7 roll") && c.contains("up to 0.80"), "{c}");
    }
}
