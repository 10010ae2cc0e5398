//! TPOINT's term names as aliases of a German equatorial mount chain's terms
//! ([`super::Chain::german_equatorial`]), with the signs of `celestial-pointing`
//! 0.1.1-alpha.2 (`docs/MODEL.md` §13.3; checked by `tests/it/chain.rs` against the
//! crate's first-order columns).

use super::{Chain, ChainError, TermKind};

crate::named_enum! {
    /// A TPOINT term a rigid equatorial chain expresses.
    ///
    /// ```
    /// use dockcal::chain::tpoint::TpointTerm;
    /// let (kind, sign) = TpointTerm::Ma.chain_term();
    /// assert_eq!((kind, sign), (dockcal::chain::TermKind::Base(0), -1.0));
    /// ```
    pub enum TpointTerm ("TPOINT term") {
        /// Index error in hour angle.
        Ih = "IH",
        /// Index error in declination.
        Id = "ID",
        /// East–west collimation error.
        Ch = "CH",
        /// Non-perpendicularity of the HA and Dec axes.
        Np = "NP",
        /// Polar axis misalignment east–west.
        Ma = "MA",
        /// Polar axis misalignment in elevation.
        Me = "ME",
    }
}

/// TPOINT terms the rigid chain cannot express, and why.
const NOT_EXPRESSIBLE: &[(&str, &str)] = &[
    (
        "TF",
        "tube flexure is load-dependent (gravity), not a rigid chain term",
    ),
    (
        "TX",
        "tube flexure (tan form) is load-dependent, not a rigid chain term",
    ),
    (
        "DAF",
        "declination-axis flexure is load-dependent, not a rigid chain term",
    ),
    (
        "FO",
        "fork flexure is load-dependent, not a rigid chain term",
    ),
    (
        "HCES",
        "encoder eccentricity is periodic in the joint angle, not in the chain",
    ),
    (
        "HCEC",
        "encoder eccentricity is periodic in the joint angle, not in the chain",
    ),
    (
        "DCES",
        "encoder eccentricity is periodic in the joint angle, not in the chain",
    ),
    (
        "DCEC",
        "encoder eccentricity is periodic in the joint angle, not in the chain",
    ),
];

impl TpointTerm {
    /// The chain term it is and the sign: chain value = sign · TPOINT coefficient (to first order).
    pub const fn chain_term(self) -> (TermKind, f64) {
        match self {
            TpointTerm::Ih => (TermKind::Bias(0), 1.0),
            TpointTerm::Id => (TermKind::Bias(1), 1.0),
            TpointTerm::Ch => (TermKind::Tool(2), -1.0),
            TpointTerm::Np => (TermKind::Tilt(1, 0), -1.0),
            TpointTerm::Ma => (TermKind::Base(0), -1.0),
            TpointTerm::Me => (TermKind::Base(1), -1.0),
        }
    }

    /// celestial-pointing's column: ∂(encoder − true)/∂coefficient in (HA, Dec) at true
    /// hour angle `h`, declination `dec`, pier sign `p` (+1 east, −1 west).
    ///
    /// ```
    /// use dockcal::chain::tpoint::TpointTerm;
    /// assert_eq!(TpointTerm::Id.column(0.3, 0.2, -1.0), [0.0, 1.0]);
    /// ```
    pub fn column(self, h: f64, dec: f64, p: f64) -> [f64; 2] {
        match self {
            TpointTerm::Ih => [-1.0, 0.0],
            TpointTerm::Id => [0.0, -p],
            TpointTerm::Ch => [-p / dec.cos(), 0.0],
            TpointTerm::Np => [-p * dec.tan(), 0.0],
            TpointTerm::Ma => [h.cos() * dec.tan(), -h.sin()],
            TpointTerm::Me => [-h.sin() * dec.tan(), -h.cos()],
        }
    }

    /// The column as written in docs/MODEL.md's alias table.
    pub const fn formula(self) -> &'static str {
        match self {
            TpointTerm::Ih => "(−1, 0)",
            TpointTerm::Id => "(0, −p)",
            TpointTerm::Ch => "(−p·sec δ, 0)",
            TpointTerm::Np => "(−p·tan δ, 0)",
            TpointTerm::Ma => "(+cos h·tan δ, −sin h)",
            TpointTerm::Me => "(−sin h·tan δ, −cos h)",
        }
    }
}

/// Whether `c` has the geometry of [`Chain::german_equatorial`] (joint names aside).
pub fn is_german_equatorial(c: &Chain) -> bool {
    let g = Chain::german_equatorial();
    c.joints().len() == 2
        && c.joints()
            .iter()
            .zip(g.joints())
            .all(|(a, b)| a.axis() == b.axis() && a.tilt_axes() == b.tilt_axes())
        && c.base() == g.base()
        && c.tool() == g.tool()
        && c.boresight() == g.boresight()
        && c.pointing() == g.pointing()
}

/// The chain term (its index in [`Chain::terms`]) and sign a TPOINT term name stands
/// for on chain `c`; an error for a flexure or eccentricity term, or a chain that is
/// not a German equatorial mount's.
///
/// ```
/// use dockcal::chain::{tpoint::tpoint_term, Chain};
/// let c = Chain::german_equatorial();
/// assert_eq!(tpoint_term(&c, "NP").unwrap(), (c.term_index("dec_tilt1").unwrap(), -1.0));
/// assert!(tpoint_term(&c, "TF").unwrap_err().to_string().contains("flexure"));
/// ```
pub fn tpoint_term(c: &Chain, name: &str) -> Result<(usize, f64), ChainError> {
    if let Some((_, why)) = NOT_EXPRESSIBLE.iter().find(|(n, _)| *n == name) {
        return Err(ChainError::NotExpressible {
            term: name.to_string(),
            why,
        });
    }
    let t: TpointTerm = name.parse().map_err(|_| ChainError::UnknownTerm {
        given: name.to_string(),
        expected: format!(
            "{} or TPOINT's {}",
            c.term_names().join(", "),
            TpointTerm::NAMES.join(", ")
        ),
    })?;
    if !is_german_equatorial(c) {
        return Err(ChainError::NotEquatorial(name.to_string()));
    }
    let (kind, sign) = t.chain_term();
    Ok((
        c.index_of(kind)
            .expect("an equatorial chain has every term"),
        sign,
    ))
}

/// A term by a chain name or a TPOINT alias: its index and the sign (1 for a chain name).
pub fn term_or_alias(c: &Chain, name: &str) -> Result<(usize, f64), ChainError> {
    match c.term_index(name) {
        Some(i) => Ok((i, 1.0)),
        None => tpoint_term(c, name),
    }
}
