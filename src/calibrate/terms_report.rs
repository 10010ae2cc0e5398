//! What the term library adds to a calibration report: the families fitted
//! and how they were chosen, the candidates' and the score tests' figures,
//! the terms' correlations and identifiability, and what would separate the
//! pairs a log hardly tells apart.

use crate::terms::{Term, TermFamily, TermSet};
use serde::{Deserialize, Serialize};
use std::fmt;

/// One candidate family as `--terms auto` judged it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateTest {
    /// The family.
    pub family: TermFamily,
    /// Whether it was added.
    pub added: bool,
    /// BIC with the family minus BIC without, against the model it was judged
    /// against (negative: the data support it).
    pub delta_bic: f64,
    /// The likelihood-ratio statistic −2·Δlog L of adding the family.
    pub lr_statistic: f64,
    /// Its degrees of freedom (the family's number of free terms).
    pub dof: usize,
    /// Whether the log can determine the family beside the other terms.
    pub identifiable: bool,
}

/// The score (Lagrange-multiplier) test of one family left out of a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreTest {
    /// The family.
    pub family: TermFamily,
    /// The statistic, χ² with `dof` degrees of freedom when the family is absent: the
    /// increase of the score statistic over the families found significant before it.
    pub statistic: f64,
    /// Its degrees of freedom.
    pub dof: usize,
    /// The p-value.
    pub p_value: f64,
    /// Whether p < [`SCORE_TEST_ALPHA`].
    pub significant: bool,
}

/// A pair of terms the log hardly separates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StrongCorrelation {
    /// The first term.
    pub a: Term,
    /// The second term.
    pub b: Term,
    /// Their correlation.
    pub rho: f64,
    /// What measurement would separate them, in plain words.
    pub separate_by: String,
}

/// What the term library added to a calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TermsReport {
    /// The families fitted.
    pub families: TermSet,
    /// How they were chosen: `given` (`--terms LIST`); under `--terms auto`
    /// `bic` (squared loss: least squares on the rows within 5 robust scales) or
    /// `robust_bic` (a robust loss: its deviance, weights and MAD scales held;
    /// docs/MODEL.md §11.4).
    pub selection: String,
    /// Under `--terms auto`: every candidate family and its test.
    #[serde(default)]
    pub candidates: Vec<CandidateTest>,
    /// Score tests of the families left out (paper-terms fits).
    #[serde(default)]
    pub score_tests: Vec<ScoreTest>,
    /// The order of `correlation`'s rows and columns: every fitted term.
    #[serde(default)]
    pub term_order: Vec<Term>,
    /// Correlations of the fitted terms (`null` for fixed ones).
    #[serde(default)]
    pub correlation: Vec<Vec<Option<f64>>>,
    /// Singular values of the column-scaled Jacobian of the free terms, largest first.
    #[serde(default)]
    pub singular_values: Vec<f64>,
    /// Their ratio, largest over smallest.
    #[serde(default)]
    pub condition_number: Option<f64>,
    /// The pairs with |ρ| > 0.95 and what would separate them.
    #[serde(default)]
    pub strong_correlations: Vec<StrongCorrelation>,
    /// What the desired attitude is referred to (`rig` or `instrument`), when a problem file said.
    #[serde(default)]
    pub reference: Option<crate::terms::Reference>,
}

impl TermsReport {
    pub(super) fn new(families: TermSet, selection: &str) -> Self {
        Self {
            families,
            selection: selection.into(),
            candidates: Vec::new(),
            score_tests: Vec::new(),
            term_order: Vec::new(),
            correlation: Vec::new(),
            singular_values: Vec::new(),
            condition_number: None,
            strong_correlations: Vec::new(),
            reference: None,
        }
    }
}

impl fmt::Display for TermsReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "terms: {} ({})", self.families, self.selection)?;
        for c in &self.candidates {
            writeln!(
                f,
                "  candidate {:<7} {}: delta BIC {:+.1}, LR {:.1} on {} dof{}",
                c.family.name(),
                if c.added { "added" } else { "not added" },
                c.delta_bic,
                c.lr_statistic,
                c.dof,
                if c.identifiable {
                    ""
                } else {
                    ", not identifiable beside the others"
                }
            )?;
        }
        for s in &self.score_tests {
            writeln!(
                f,
                "  score test {:<7} chi2 {:.1} on {} dof, p = {:.2e}{}",
                s.family.name(),
                s.statistic,
                s.dof,
                s.p_value,
                if s.significant { "  SIGNIFICANT" } else { "" }
            )?;
        }
        if let Some(c) = self.condition_number {
            writeln!(
                f,
                "  condition number of the {} free terms: {c:.3e}",
                self.singular_values.len()
            )?;
        }
        for s in &self.strong_correlations {
            writeln!(
                f,
                "  rho({}, {}) = {:+.3}: {}",
                s.a, s.b, s.rho, s.separate_by
            )?;
        }
        Ok(())
    }
}

/// What measurement would separate two terms, in plain words.
pub fn separation_advice(a: Term, b: Term) -> String {
    use Term::*;
    let has = |t: Term| a == t || b == t;
    let joint = |t: Term| match t {
        BiasPsi | ScalePsi | Delta1 | Delta2 | TargetZ => Some("psi"),
        BiasTheta | ScaleTheta | MountX | TargetY => Some("theta"),
        BiasPhi | ScalePhi | MountY => Some("phi"),
    };
    if has(MountX) || has(MountY) {
        return "vary phi (the third joint) over a wider range: the instrument's tilt turns with the base, the joints' errors with phi".into();
    }
    for (bias, scale, j) in [
        (BiasPsi, ScalePsi, "psi"),
        (BiasTheta, ScaleTheta, "theta"),
        (BiasPhi, ScalePhi, "phi"),
    ] {
        if has(bias) && has(scale) {
            return format!("vary {j} over a wider range, both signs if the rig can: a scale error grows with {j}, a zero error does not");
        }
    }
    if has(TargetY) || has(TargetZ) {
        return "add poses at larger theta and psi together: the target's turn is carried through both joints".into();
    }
    let j = joint(a).unwrap_or("psi");
    let k = joint(b).unwrap_or("theta");
    format!("vary {j} and {k} independently over a wider range")
}
