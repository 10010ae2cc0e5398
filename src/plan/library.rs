//! Designing for any set of the term library's families (docs/MODEL.md §11, §12).

use super::DesignTerms;
use crate::model::{rad_to_arcsec, JointAngles};
use crate::terms::{measured_attitude_jacobian, Term, TermSet, TermUnit, TermValues};
use nalgebra::DMatrix;

/// The active terms of a [`TermSet`], linearised at a prior (a calibration's
/// [`crate::rig::Parameters::term_values`], else zero errors).
///
/// The Jacobian is [`measured_attitude_jacobian`]'s columns of the active
/// terms, in arcsec per arcsec for angles and arcsec per ppm for scale errors.
///
/// ```
/// use dockcal::plan::{DesignTerms, LibraryTerms, PaperTerms};
/// use dockcal::terms::TermSet;
/// let t = LibraryTerms::at_zero("paper,mount,scale".parse().unwrap());
/// assert_eq!(t.names().len(), 10);
/// assert_eq!(t.units()[9], "ppm");
/// let pose = dockcal::model::JointAngles::from_deg(4.0, 6.0, 8.0);
/// // The paper's columns are the paper model's.
/// let (a, b) = (t.jacobian(&pose), PaperTerms::at_zero().jacobian(&pose));
/// assert!((a.columns(0, 5) - b).amax() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LibraryTerms {
    /// The families designed for.
    pub set: TermSet,
    /// Where to linearise.
    pub prior: TermValues,
}

impl LibraryTerms {
    /// The set's terms linearised at zero errors.
    pub fn at_zero(set: TermSet) -> Self {
        Self {
            set,
            prior: TermValues::default(),
        }
    }

    /// The active terms, in column order.
    ///
    /// ```
    /// use dockcal::terms::Term;
    /// let t = dockcal::plan::LibraryTerms::at_zero("scale".parse().unwrap());
    /// assert_eq!(t.terms()[5], Term::ScalePsi);
    /// ```
    pub fn terms(&self) -> Vec<Term> {
        self.set.terms()
    }
}

/// arcsec of attitude per unit (arcsec or ppm) of a term, per rad of attitude per code unit.
fn unit_factor(t: Term) -> f64 {
    match t.unit() {
        TermUnit::Arcsec => 1.0,
        TermUnit::Ppm => rad_to_arcsec(1.0) / crate::terms::PPM,
    }
}

impl DesignTerms for LibraryTerms {
    fn names(&self) -> Vec<String> {
        self.terms().iter().map(|t| t.name().to_string()).collect()
    }
    fn units(&self) -> Vec<String> {
        self.terms()
            .iter()
            .map(|t| t.unit().suffix().to_string())
            .collect()
    }
    fn jacobian(&self, pose: &JointAngles) -> DMatrix<f64> {
        let (_, j) = measured_attitude_jacobian(&self.prior, pose);
        let terms = self.terms();
        DMatrix::from_fn(3, terms.len(), |r, c| {
            let t = terms[c];
            j[(r, t.index())] * unit_factor(t)
        })
    }
}
