//! The residual model of a pointing-direction log over a chosen set of a chain's terms:
//! what a fit engine's row model provides (prepare at a parameter vector; per row the
//! prediction and its Jacobian), with the residual on the sky (the longitude
//! difference times the cosine of the latitude, as TPOINT fits ΔX = Δh·cos δ).

use super::{Chain, ChainError, ChainValues, Pointing, PreparedChain};
use nalgebra::DMatrix;

/// One row of a pointing log: the commanded joint angles (rad, base to tool) and the
/// measured direction's two angles (rad), with the row's line in its file.
///
/// ```
/// let r = dockcal::chain::PointingRow { line: 2, commanded: vec![0.1, 0.2], measured: [0.1, 0.2] };
/// assert_eq!(r.commanded.len(), 2);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct PointingRow {
    /// 1-based line in the file the row came from.
    pub line: usize,
    /// Commanded joint angles (rad), in the chain's order.
    pub commanded: Vec<f64>,
    /// The measured direction (longitude, latitude), rad.
    pub measured: [f64; 2],
}

/// A pointing log's row model: the free terms (indices into [`Chain::terms`]) and the
/// values of the others.
///
/// ```
/// use dockcal::chain::{Chain, ChainValues, PointingRows};
/// let c = Chain::german_equatorial();
/// let free = vec![c.term_index("ha_bias").unwrap()];
/// let rows = PointingRows::new(c.clone(), free, ChainValues::zero(&c)).unwrap();
/// let p = rows.prepare(&[1e-3]).unwrap();
/// let q = [0.2, 0.5];
/// let (pred, jac) = rows.prediction_jacobian(&p, &q).unwrap();
/// assert!((pred[0] - 0.201).abs() < 1e-12 && (jac[(0, 0)] - 1.0).abs() < 1e-12);
/// ```
#[derive(Debug, Clone)]
pub struct PointingRows {
    chain: Chain,
    pointing: Pointing,
    free: Vec<usize>,
    fixed: ChainValues,
}

impl PointingRows {
    /// The model of `chain` (which must have a pointing convention) with the terms
    /// `free` fitted and the others held at `fixed`.
    pub fn new(chain: Chain, free: Vec<usize>, fixed: ChainValues) -> Result<Self, ChainError> {
        let pointing = chain.pointing().ok_or(ChainError::NoPointing)?;
        let n = chain.terms().len();
        if fixed.0.len() != n || free.iter().any(|&k| k >= n) {
            return Err(ChainError::Values {
                given: fixed.0.len(),
                expected: n,
            });
        }
        Ok(Self {
            chain,
            pointing,
            free,
            fixed,
        })
    }

    /// How many parameters the model has (the free terms).
    pub fn dimension(&self) -> usize {
        self.free.len()
    }

    /// The chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Every term's value with the free ones at `x`.
    pub fn values(&self, x: &[f64]) -> ChainValues {
        let mut v = self.fixed.clone();
        for (k, &i) in self.free.iter().enumerate() {
            v.0[i] = x[k];
        }
        v
    }

    /// The chain prepared at the free terms' values `x`.
    pub fn prepare(&self, x: &[f64]) -> Result<PreparedChain, ChainError> {
        if x.len() != self.free.len() {
            return Err(ChainError::Values {
                given: x.len(),
                expected: self.free.len(),
            });
        }
        self.chain.prepare(&self.values(x))
    }

    /// The predicted direction at commanded joints `q` and its Jacobian over the free terms.
    pub fn prediction_jacobian(
        &self,
        p: &PreparedChain,
        q: &[f64],
    ) -> Result<([f64; 2], DMatrix<f64>), ChainError> {
        let (pred, jac) = p.pointing_jacobian(q)?;
        Ok((pred, jac.select_columns(&self.free)))
    }

    /// The residual `measured − predicted` on the sky: (Δlongitude wrapped · cos latitude
    /// of `measured`, Δlatitude), rad; and the Jacobian of the prediction in the same
    /// units (the longitude row times the same cosine).
    pub fn sky_residual_jacobian(
        &self,
        p: &PreparedChain,
        q: &[f64],
        measured: [f64; 2],
    ) -> Result<([f64; 2], DMatrix<f64>), ChainError> {
        let (pred, mut jac) = self.prediction_jacobian(p, q)?;
        let d = self.pointing.minus(measured, pred);
        let c = measured[1].cos();
        for k in 0..jac.ncols() {
            jac[(0, k)] *= c;
        }
        Ok(([d[0] * c, d[1]], jac))
    }
}
