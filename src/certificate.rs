//! The certificate's statistics (docs/MODEL.md §15): uncertainty budgets, the
//! Welch–Satterthwaite effective degrees of freedom, the coverage factor for 95 %
//! at ν_eff, and the decision rule against a tolerance.
//!
//! Pure functions over plain numbers: the report (`crate::report`) builds the
//! budgets of each result from the calibration and verification it reads, and
//! renders them. Nothing here knows a file.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

/// The certificate's errors.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CertificateError {
    /// A standard uncertainty or degrees of freedom that is not a finite, non-negative
    /// number (degrees of freedom may be infinite, not zero or negative).
    #[error("{what}: {value} is not a valid {expected}")]
    Invalid {
        /// Which component.
        what: String,
        /// The value.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
}

crate::named_enum! {
    /// How a component was evaluated (GUM §4.2, §4.3).
    pub enum Evaluation ("evaluation") {
        /// Type A: by statistics of the measurements themselves.
        TypeA = "A",
        /// Type B: by other means (a stated uncertainty, a bound).
        TypeB = "B",
    }
}

crate::named_enum! {
    /// The distribution assumed for a component (what turns its stated size into a
    /// standard uncertainty).
    pub enum Distribution ("distribution") {
        /// Normal: the stated size is one standard uncertainty.
        Normal = "normal",
        /// Student's t on the component's degrees of freedom (a fit's σ).
        StudentT = "Student t",
        /// Rectangular over ±a: u = a/√3.
        Rectangular = "rectangular",
    }
}

/// One component of an uncertainty budget: a standard uncertainty in the result's unit
/// (sensitivity already applied) with its degrees of freedom (`f64::INFINITY` when known
/// exactly, as for most Type B components).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Component {
    /// What it is, in plain words.
    pub source: String,
    /// Type A or B.
    pub evaluation: Evaluation,
    /// The distribution assumed.
    pub distribution: Distribution,
    /// The standard uncertainty (the result's unit).
    pub u: f64,
    /// Its degrees of freedom (`INFINITY`: exact).
    #[serde(with = "dof_serde")]
    pub dof: f64,
    /// What it assumes, or why it is zero.
    pub note: String,
}

/// A budget combined: u_c, ν_eff and the expanded uncertainties.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Budget {
    /// The components.
    pub components: Vec<Component>,
    /// The combined standard uncertainty √Σu_i² (uncorrelated components).
    pub combined: f64,
    /// ν_eff by Welch–Satterthwaite (`INFINITY` when every component is exact).
    #[serde(with = "dof_serde")]
    pub dof_eff: f64,
    /// U at k = 2.
    pub expanded_k2: f64,
    /// The k that gives 95 % at ν_eff (Student's t, two-sided).
    pub k95: f64,
    /// U at that k.
    pub expanded_95: f64,
}

/// Degrees of freedom in JSON: a number, or the string `"inf"`.
mod dof_serde {
    use serde::{Deserialize, Deserializer, Serializer};
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_str("inf")
        }
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Dof {
            N(f64),
            S(String),
        }
        match Dof::deserialize(d)? {
            Dof::N(x) => Ok(x),
            Dof::S(s) if s == "inf" => Ok(f64::INFINITY),
            Dof::S(s) => Err(serde::de::Error::custom(format!(
                "degrees of freedom: expected a number or \"inf\", found {s:?}"
            ))),
        }
    }
}

/// The combined standard uncertainty of uncorrelated components, √Σu_i².
///
/// ```
/// assert_eq!(dockcal::certificate::combined(&[3.0, 4.0]), 5.0);
/// ```
pub fn combined(u: &[f64]) -> f64 {
    u.iter().map(|u| u * u).sum::<f64>().sqrt()
}

/// The Welch–Satterthwaite effective degrees of freedom (GUM G.4.1) of components
/// `(u_i, ν_i)`: ν_eff = u_c⁴ / Σ u_i⁴/ν_i; components with ν_i = ∞ add nothing to the
/// sum; `INFINITY` when every component is exact or u_c = 0.
///
/// ```
/// use dockcal::certificate::welch_satterthwaite;
/// // Two equal components on 4 degrees of freedom each: (2u²)²/(2u⁴/4) = 8.
/// assert!((welch_satterthwaite(&[(1.0, 4.0), (1.0, 4.0)]) - 8.0).abs() < 1e-12);
/// assert!(welch_satterthwaite(&[(1.0, f64::INFINITY)]).is_infinite());
/// ```
pub fn welch_satterthwaite(parts: &[(f64, f64)]) -> f64 {
    let uc = combined(&parts.iter().map(|p| p.0).collect::<Vec<_>>());
    let denom: f64 = parts
        .iter()
        .filter(|(u, nu)| nu.is_finite() && *u > 0.0)
        .map(|(u, nu)| u.powi(4) / nu)
        .sum();
    if uc == 0.0 || denom == 0.0 {
        f64::INFINITY
    } else {
        uc.powi(4) / denom
    }
}

/// Above this many degrees of freedom the normal's 1.959964 is used (they agree to
/// better than 1e-6).
const NORMAL_DOF: f64 = 1e7;

/// The coverage factor for a two-sided 95 % interval on `dof` degrees of freedom:
/// Student's t's 97.5 % point (the normal's 1.959964 for `INFINITY`). `dof` below 1 is
/// taken as 1 (the widest the table has).
///
/// ```
/// use dockcal::certificate::k95;
/// assert!((k95(10.0) - 2.228).abs() < 1e-3);
/// assert!((k95(f64::INFINITY) - 1.960).abs() < 1e-3);
/// ```
pub fn k95(dof: f64) -> f64 {
    if !dof.is_finite() || dof > NORMAL_DOF {
        return 1.959_963_984_540_054;
    }
    StudentsT::new(0.0, 1.0, dof.max(1.0))
        .map(|t| t.inverse_cdf(0.975))
        .unwrap_or(f64::NAN)
}

/// The standard uncertainty of a rectangular distribution over ±`half_width`: a/√3.
///
/// ```
/// assert!((dockcal::certificate::rectangular(3f64.sqrt()) - 1.0).abs() < 1e-15);
/// ```
pub fn rectangular(half_width: f64) -> f64 {
    half_width / 3f64.sqrt()
}

impl Budget {
    /// Combines `components` (uncorrelated): u_c, ν_eff, U at k = 2 and at k95(ν_eff).
    /// A component whose u is not finite and ≥ 0, or whose ν is not > 0, is refused.
    ///
    /// ```
    /// use dockcal::certificate::{Budget, Component, Distribution, Evaluation};
    /// let c = |u: f64, dof: f64| Component {
    ///     source: "x".into(), evaluation: Evaluation::TypeA, distribution: Distribution::Normal,
    ///     u, dof, note: String::new(),
    /// };
    /// let b = Budget::new(vec![c(3.0, 9.0), c(4.0, f64::INFINITY)]).unwrap();
    /// assert_eq!(b.combined, 5.0);
    /// assert_eq!(b.expanded_k2, 10.0);
    /// assert!((b.dof_eff - 625.0 / 9.0).abs() < 1e-9);
    /// ```
    pub fn new(components: Vec<Component>) -> Result<Budget, CertificateError> {
        for c in &components {
            if !(c.u.is_finite() && c.u >= 0.0) {
                return Err(CertificateError::Invalid {
                    what: c.source.clone(),
                    value: c.u,
                    expected: "standard uncertainty (finite, >= 0)",
                });
            }
            if c.dof.is_nan() || c.dof <= 0.0 {
                return Err(CertificateError::Invalid {
                    what: c.source.clone(),
                    value: c.dof,
                    expected: "number of degrees of freedom (> 0, or infinite)",
                });
            }
        }
        let parts: Vec<(f64, f64)> = components.iter().map(|c| (c.u, c.dof)).collect();
        let uc = combined(&parts.iter().map(|p| p.0).collect::<Vec<_>>());
        let dof_eff = welch_satterthwaite(&parts);
        let k = k95(dof_eff);
        Ok(Budget {
            components,
            combined: uc,
            dof_eff,
            expanded_k2: 2.0 * uc,
            k95: k,
            expanded_95: k * uc,
        })
    }
}

crate::named_enum! {
    /// A conformity statement (ILAC-G8:09 §2.7, with its guard band w = U).
    pub enum Decision ("decision") {
        /// |x| + U ≤ T: within the tolerance even at the interval's far end.
        Pass = "pass",
        /// |x| ≤ T < |x| + U: the value is within, the interval straddles the limit.
        ConditionalPass = "conditional pass",
        /// |x| − U ≤ T < |x|: the value is beyond, the interval straddles the limit.
        ConditionalFail = "conditional fail",
        /// |x| − U > T: beyond the tolerance even at the interval's near end.
        Fail = "fail",
    }
}

/// The decision for a result `value` with expanded uncertainty `expanded` against the
/// symmetric tolerance |x| ≤ `tolerance`, by the guard-band rule with w = U (ILAC-G8:09):
/// pass, fail, or conditional when the interval value ± U straddles the limit.
///
/// ```
/// use dockcal::certificate::{decide, Decision};
/// assert_eq!(decide(24.0, 2.0, 30.0), Decision::Pass);
/// assert_eq!(decide(-29.0, 2.0, 30.0), Decision::ConditionalPass);
/// assert_eq!(decide(31.0, 2.0, 30.0), Decision::ConditionalFail);
/// assert_eq!(decide(33.0, 2.0, 30.0), Decision::Fail);
/// ```
pub fn decide(value: f64, expanded: f64, tolerance: f64) -> Decision {
    let x = value.abs();
    if x + expanded <= tolerance {
        Decision::Pass
    } else if x <= tolerance {
        Decision::ConditionalPass
    } else if x - expanded <= tolerance {
        Decision::ConditionalFail
    } else {
        Decision::Fail
    }
}

/// The simple acceptance rule (ILAC-G8:2019 §4.2.1, guard band w = 0): accept when
/// |x| ≤ T, whatever U.
///
/// ```
/// assert!(dockcal::certificate::simple_acceptance(-29.0, 30.0));
/// assert!(!dockcal::certificate::simple_acceptance(30.5, 30.0));
/// ```
pub fn simple_acceptance(value: f64, tolerance: f64) -> bool {
    value.abs() <= tolerance
}

/// What a fitted term's budget is made of (docs/MODEL.md §15.2).
#[derive(Debug, Clone, PartialEq)]
pub struct TermInputs {
    /// The fit's standard deviation of the term (from its covariance).
    pub sigma_fit: f64,
    /// Its degrees of freedom (`INFINITY` for absolute sigma columns).
    pub dof_fit: f64,
    /// The reduced χ² of the residuals against the stated noise, when the covariance
    /// was formed from the stated noise alone (`None` when it is scaled by the
    /// residuals, which holds any lack of fit already).
    pub chi2_reduced: Option<f64>,
    /// The degrees of freedom of that χ² (the lack of fit is estimated from it, so it
    /// carries them; `INFINITY` when unknown).
    pub chi2_dof: f64,
    /// The instrument's stated standard uncertainty of a reading (arcsec), when stated.
    pub instrument_u: Option<f64>,
}

/// The budget of one fitted angle term (arcsec): the fit's Type A σ, the lack of fit
/// (σ·√(χ²/ν − 1) when the reduced χ² exceeds 1 and the covariance did not hold it),
/// the instrument's stated uncertainty as Type B (normal, sensitivity 1: a reading
/// error moves an angle term by about its own size, an assumption, not a bound).
///
/// ```
/// use dockcal::certificate::{term_budget, TermInputs};
/// let b = term_budget(&TermInputs { sigma_fit: 1.0, dof_fit: 20.0, chi2_reduced: Some(2.0), chi2_dof: 20.0, instrument_u: Some(1.0) }).unwrap();
/// // 1 (fit) + 1 (lack of fit: √(2 − 1)) + 1 (instrument): u_c = √3.
/// assert!((b.combined - 3f64.sqrt()).abs() < 1e-12);
/// // ν_eff = 9 / (1/20 + 1/20) = 90.
/// assert!((b.dof_eff - 90.0).abs() < 1e-9);
/// ```
pub fn term_budget(t: &TermInputs) -> Result<Budget, CertificateError> {
    let fit = Component {
        source: "measurement noise, through the fit".into(),
        evaluation: Evaluation::TypeA,
        distribution: Distribution::StudentT,
        u: t.sigma_fit,
        dof: t.dof_fit,
        note: "the term's σ from the fit's covariance".into(),
    };
    let lof = match t.chi2_reduced {
        Some(r) if r > 1.0 => Component {
            source: "lack of fit".into(),
            evaluation: Evaluation::TypeA,
            distribution: Distribution::StudentT,
            u: t.sigma_fit * (r - 1.0).sqrt(),
            dof: t.chi2_dof,
            note: format!("reduced χ² {r:.3} > 1: the excess, σ·√(χ²/ν − 1)"),
        },
        Some(r) => Component {
            source: "lack of fit".into(),
            evaluation: Evaluation::TypeA,
            distribution: Distribution::StudentT,
            u: 0.0,
            dof: t.dof_fit,
            note: format!("reduced χ² {r:.3} ≤ 1: no excess"),
        },
        None => Component {
            source: "lack of fit".into(),
            evaluation: Evaluation::TypeA,
            distribution: Distribution::StudentT,
            u: 0.0,
            dof: t.dof_fit,
            note: "held in the fit's σ (its covariance is scaled by the residuals)".into(),
        },
    };
    let inst = Component {
        source: "instrument's stated uncertainty".into(),
        evaluation: Evaluation::TypeB,
        distribution: Distribution::Normal,
        u: t.instrument_u.unwrap_or(0.0),
        dof: f64::INFINITY,
        note: match t.instrument_u {
            Some(_) => "as a systematic reading error, normal, sensitivity 1 (assumed)".into(),
            None => "not stated in the problem file: not included".into(),
        },
    };
    Budget::new(vec![fit, lof, inst])
}

/// What a compensated-error result's budget is made of (docs/MODEL.md §15.3): the
/// worst |error| of one axis over the envelope with a table (as found, as left
/// predicted or measured).
#[derive(Debug, Clone, PartialEq)]
pub struct CompensatedInputs {
    /// The result (arcsec).
    pub value: f64,
    /// The 95 % bound of the same worst case over the calibration's uncertainty
    /// (arcsec), when the calibration has a covariance.
    pub bound95: Option<f64>,
    /// The calibration's degrees of freedom.
    pub dof_fit: f64,
    /// The table's interpolation floor (arcsec): the model-only worst |error| with the
    /// table over the verification's points, when it applies.
    pub floor: Option<f64>,
    /// The measurement's noise (the instrument's stated σ of a reading, arcsec), for a
    /// measured result.
    pub noise: Option<f64>,
}

/// The one-sided normal 95 % quantile, by which a 95 % bound is read as a σ.
pub const Z95_ONE_SIDED: f64 = 1.644_853_626_951_472_2;

/// The budget of one compensated-error result: the calibration's uncertainty through
/// the table ((bound95 − value)/1.645, Type A on the fit's degrees of freedom), the
/// table's interpolation floor (rectangular over ± the floor) and, measured, the
/// instrument's noise (Type B, normal).
///
/// ```
/// use dockcal::certificate::{compensated_budget, CompensatedInputs, Z95_ONE_SIDED};
/// let b = compensated_budget(&CompensatedInputs {
///     value: 1.0, bound95: Some(1.0 + Z95_ONE_SIDED), dof_fit: 30.0,
///     floor: Some(3f64.sqrt()), noise: None,
/// }).unwrap();
/// assert!((b.combined - 2f64.sqrt()).abs() < 1e-12);
/// ```
pub fn compensated_budget(c: &CompensatedInputs) -> Result<Budget, CertificateError> {
    let mut parts = Vec::new();
    parts.push(match c.bound95 {
        Some(b) => Component {
            source: "the calibration's uncertainty, through the table".into(),
            evaluation: Evaluation::TypeA,
            distribution: Distribution::Normal,
            u: (b - c.value).max(0.0) / Z95_ONE_SIDED,
            dof: c.dof_fit,
            note: "(95 % bound − value)/1.645: the bound read as a one-sided normal quantile"
                .into(),
        },
        None => Component {
            source: "the calibration's uncertainty, through the table".into(),
            evaluation: Evaluation::TypeA,
            distribution: Distribution::Normal,
            u: 0.0,
            dof: c.dof_fit,
            note: "not known: the calibration has no covariance (U understates)".into(),
        },
    });
    if let Some(a) = c.floor {
        parts.push(Component {
            source: "the table's interpolation floor".into(),
            evaluation: Evaluation::TypeB,
            distribution: Distribution::Rectangular,
            u: rectangular(a),
            dof: f64::INFINITY,
            note: format!("rectangular over ±{a:.4}″, the model-only worst |error| with the table"),
        });
    }
    if let Some(s) = c.noise {
        parts.push(Component {
            source: "measurement noise".into(),
            evaluation: Evaluation::TypeB,
            distribution: Distribution::Normal,
            u: s,
            dof: f64::INFINITY,
            note: "the instrument's stated noise of one reading, normal".into(),
        });
    }
    Budget::new(parts)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed: u = (1, 2, 2) on ν = (5, 10, ∞): u_c = 3,
    /// ν_eff = 81 / (1/5 + 16/10) = 81 / 1.8 = 45.
    #[test]
    fn welch_satterthwaite_matches_a_hand_computed_budget() {
        let nu = welch_satterthwaite(&[(1.0, 5.0), (2.0, 10.0), (2.0, f64::INFINITY)]);
        assert!((nu - 45.0).abs() < 1e-12, "{nu}");
    }

    /// GUM H.1 (the end gauge), Table H.1's six components c_i·u(x_i) in nm with their
    /// ν_i: 25 (18), 9.7 (25.6), 2.9 (50), 16.6 (2), 2.1 (∞), 1.7 (∞); by hand
    /// u_c = √1010.36 = 31.79 nm and ν_eff = 31.79⁴/(25⁴/18 + 9.7⁴/25.6 + 2.9⁴/50 +
    /// 16.6⁴/2) = 17.01 (GUM, with u_c = 32 nm, takes ν_eff ≈ 16 and t₉₅(16) = 2.12).
    #[test]
    fn welch_satterthwaite_on_the_gum_end_gauge() {
        let parts = [
            (25.0, 18.0),
            (9.7, 25.6),
            (2.9, 50.0),
            (16.6, 2.0),
            (2.1, f64::INFINITY),
            (1.7, f64::INFINITY),
        ];
        let uc = combined(&parts.map(|p| p.0));
        assert!((uc - 31.786).abs() < 0.001, "{uc}");
        let nu = welch_satterthwaite(&parts);
        assert!((nu - 17.009).abs() < 0.001, "{nu}");
        // t_95(16) = 2.12 in GUM's Table G.2.
        assert!((k95(16.0) - 2.12).abs() < 0.005);
    }

    /// Student's t 97.5 % points from the printed tables (GUM Table G.2).
    #[test]
    fn k95_matches_the_t_table() {
        for (nu, t) in [
            (1.0, 12.706),
            (2.0, 4.303),
            (5.0, 2.571),
            (10.0, 2.228),
            (30.0, 2.042),
            (100.0, 1.984),
        ] {
            assert!((k95(nu) - t).abs() < 1e-3, "{nu}: {}", k95(nu));
        }
        assert!((k95(1e9) - k95(f64::INFINITY)).abs() < 1e-6);
        // Below one degree of freedom: the widest, not NaN.
        assert_eq!(k95(0.5), k95(1.0));
    }

    #[test]
    fn a_budget_refuses_bad_components() {
        let c = |u: f64, dof: f64| Component {
            source: "c".into(),
            evaluation: Evaluation::TypeB,
            distribution: Distribution::Rectangular,
            u,
            dof,
            note: String::new(),
        };
        assert!(Budget::new(vec![c(f64::NAN, 1.0)]).is_err());
        assert!(Budget::new(vec![c(-1.0, 1.0)]).is_err());
        assert!(Budget::new(vec![c(1.0, 0.0)]).is_err());
        let b = Budget::new(vec![c(0.0, f64::INFINITY)]).unwrap();
        assert_eq!(b.combined, 0.0);
        assert!(b.dof_eff.is_infinite());
        let back: Budget = serde_json::from_str(&serde_json::to_string(&b).unwrap()).unwrap();
        assert_eq!(back, b);
    }

    #[test]
    fn the_decision_at_the_limits() {
        // Exactly at |x| + U = T: pass; the boundaries belong to the better statement.
        assert_eq!(decide(28.0, 2.0, 30.0), Decision::Pass);
        assert_eq!(decide(30.0, 2.0, 30.0), Decision::ConditionalPass);
        assert_eq!(decide(32.0, 2.0, 30.0), Decision::ConditionalFail);
        assert_eq!(decide(-32.1, 2.0, 30.0), Decision::Fail);
        // With U = 0 the rule is simple acceptance.
        for x in [-31.0, -30.0, 0.0, 29.9, 30.1] {
            assert_eq!(
                decide(x, 0.0, 30.0) == Decision::Pass,
                simple_acceptance(x, 30.0)
            );
        }
    }

    #[test]
    fn a_term_budget_without_excess_or_instrument() {
        let b = term_budget(&TermInputs {
            sigma_fit: 0.8,
            dof_fit: 22.0,
            chi2_reduced: Some(0.9),
            chi2_dof: 30.0,
            instrument_u: None,
        })
        .unwrap();
        assert!((b.combined - 0.8).abs() < 1e-15);
        assert!((b.dof_eff - 22.0).abs() < 1e-9);
        assert!((b.k95 - k95(22.0)).abs() < 1e-15);
        assert!((b.expanded_95 - 0.8 * k95(22.0)).abs() < 1e-12);
    }

    /// With the noise stated the fit's σ has ν = ∞, but the lack of fit is estimated
    /// from the χ² on its 7 dof: ν_eff is finite. By hand: u_lof = 2·√(14 − 1) = 7.2111,
    /// u_c² = 4 + 52 = 56, ν_eff = 56² / (52² / 7) = 8.2840.
    #[test]
    fn a_lack_of_fit_carries_the_chi2_dof() {
        let b = term_budget(&TermInputs {
            sigma_fit: 2.0,
            dof_fit: f64::INFINITY,
            chi2_reduced: Some(14.0),
            chi2_dof: 7.0,
            instrument_u: None,
        })
        .unwrap();
        assert!((b.combined - 56f64.sqrt()).abs() < 1e-12);
        assert!((b.dof_eff - 56.0 * 56.0 / (52.0 * 52.0 / 7.0)).abs() < 1e-9);
        assert!(b.k95 > 2.2, "k95 {} at ν_eff {}", b.k95, b.dof_eff);
    }

    /// A measured result with a 1″ noise, a 0.3″ floor and a bound 0.5″ above: by hand
    /// u = √((0.5/1.645)² + (0.3/√3)² + 1²) = √(0.092403 + 0.03 + 1) = 1.059435.
    #[test]
    fn a_compensated_budget_by_hand() {
        let b = compensated_budget(&CompensatedInputs {
            value: 2.0,
            bound95: Some(2.5),
            dof_fit: 10.0,
            floor: Some(0.3),
            noise: Some(1.0),
        })
        .unwrap();
        assert!((b.combined - 1.059435).abs() < 1e-6, "{}", b.combined);
        // ν_eff = u_c⁴ / ((0.5/1.645)⁴/10) = 1.259788 / 0.000853829 = 1475.5.
        assert!((b.dof_eff - 1475.5).abs() < 0.5, "{}", b.dof_eff);
        // A bound below the value (a draw's worst below the estimate's) adds nothing.
        let b = compensated_budget(&CompensatedInputs {
            value: 2.0,
            bound95: Some(1.9),
            dof_fit: 10.0,
            floor: None,
            noise: None,
        })
        .unwrap();
        assert_eq!(b.combined, 0.0);
    }
}
