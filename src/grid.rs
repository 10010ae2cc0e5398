//! Rectilinear grids and bilinear interpolation, shared by the paper's
//! tables and the compensation table.

/// A rectilinear 2-D grid of nodes `xs × ys` (both strictly increasing).
///
/// Values over the grid are stored x-major: the value at `(xs[i], ys[j])`
/// sits at index `i * ys.len() + j`.
///
/// ```
/// use approx::assert_relative_eq;
/// use dockcal::grid::Grid2;
/// let g = Grid2::new(vec![0.0, 1.0], vec![0.0, 2.0]).unwrap();
/// // f(x, y) = 1 + x + 3y is reproduced exactly by bilinear interpolation.
/// let v = [1.0, 7.0, 2.0, 8.0];
/// assert_relative_eq!(g.interpolate(&v, 0.25, 0.5), 1.0 + 0.25 + 1.5);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Grid2 {
    /// Node coordinates along the first axis (strictly increasing, ≥ 2).
    xs: Vec<f64>,
    /// Node coordinates along the second axis (strictly increasing, ≥ 2).
    ys: Vec<f64>,
}

/// Why a grid's axes are not a grid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    /// Fewer than two nodes on an axis.
    #[error("the {axis} axis needs at least 2 nodes, has {nodes}")]
    TooFewNodes {
        /// `first` or `second`.
        axis: &'static str,
        /// How many it has.
        nodes: usize,
    },
    /// A node is not finite or the nodes do not increase.
    #[error("the {axis} axis' nodes must be finite and strictly increasing")]
    NotIncreasing {
        /// `first` or `second`.
        axis: &'static str,
    },
}

/// The four nodes of a bilinear interpolation and their weights.
pub type Stencil = [(usize, f64); 4];

impl Grid2 {
    /// A grid over `xs × ys`; each axis needs two or more strictly increasing finite nodes.
    pub fn new(xs: Vec<f64>, ys: Vec<f64>) -> Result<Self, GridError> {
        for (axis, a) in [("first", &xs), ("second", &ys)] {
            if a.len() < 2 {
                return Err(GridError::TooFewNodes {
                    axis,
                    nodes: a.len(),
                });
            }
            if a.iter().any(|v| !v.is_finite()) || a.windows(2).any(|w| w[1] <= w[0]) {
                return Err(GridError::NotIncreasing { axis });
            }
        }
        Ok(Self { xs, ys })
    }

    /// Node coordinates along the first axis.
    pub fn xs(&self) -> &[f64] {
        &self.xs
    }

    /// Node coordinates along the second axis.
    pub fn ys(&self) -> &[f64] {
        &self.ys
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.xs.len() * self.ys.len()
    }

    /// Whether the grid has no nodes (never true for a valid grid).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Index of node `(i, j)`.
    pub fn index(&self, i: usize, j: usize) -> usize {
        i * self.ys.len() + j
    }

    /// The node coordinates in index order.
    pub fn nodes(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.xs
            .iter()
            .flat_map(move |&x| self.ys.iter().map(move |&y| (x, y)))
    }

    /// The bilinear stencil at `(x, y)`; outside the grid the point is clamped to its edge.
    ///
    /// ```
    /// use dockcal::grid::Grid2;
    /// let g = Grid2::new(vec![0.0, 1.0], vec![0.0, 1.0]).unwrap();
    /// let s = g.stencil(0.25, 0.5);
    /// assert_eq!(s[0], (0, 0.375));
    /// ```
    pub fn stencil(&self, x: f64, y: f64) -> Stencil {
        let (i, tx) = locate(&self.xs, x);
        let (j, ty) = locate(&self.ys, y);
        [
            (self.index(i, j), (1.0 - tx) * (1.0 - ty)),
            (self.index(i + 1, j), tx * (1.0 - ty)),
            (self.index(i, j + 1), (1.0 - tx) * ty),
            (self.index(i + 1, j + 1), tx * ty),
        ]
    }

    /// Bilinear interpolation of node values `v` (x-major) at `(x, y)`, clamped at the edges.
    pub fn interpolate(&self, v: &[f64], x: f64, y: f64) -> f64 {
        self.stencil(x, y).iter().map(|&(k, w)| w * v[k]).sum()
    }
}

/// The cell `i` with `a[i] ≤ x ≤ a[i+1]` and the fraction `t` of the way, clamped into `[0, 1]`.
fn locate(a: &[f64], x: f64) -> (usize, f64) {
    let n = a.len();
    let i = match a.iter().position(|&v| v > x) {
        Some(0) => 0,
        Some(k) => k - 1,
        None => n - 2,
    }
    .min(n - 2);
    let t = ((x - a[i]) / (a[i + 1] - a[i])).clamp(0.0, 1.0);
    (i, t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn reproduces_bilinear_functions(x in -1.0f64..11.0, y in -1.0f64..11.0,
                                         a in -5.0f64..5.0, b in -5.0f64..5.0, c in -5.0f64..5.0, d in -5.0f64..5.0) {
            let g = Grid2::new(vec![0.0, 2.0, 4.0, 6.0, 10.0], vec![0.0, 1.0, 5.0, 10.0]).unwrap();
            let f = |x: f64, y: f64| a + b * x + c * y + d * x * y;
            let v: Vec<f64> = g.nodes().map(|(x, y)| f(x, y)).collect();
            let (xc, yc) = (x.clamp(0.0, 10.0), y.clamp(0.0, 10.0));
            prop_assert!((g.interpolate(&v, x, y) - f(xc, yc)).abs() < 1e-9);
            let s = g.stencil(x, y);
            prop_assert!((s.iter().map(|p| p.1).sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn rejects_bad_axes() {
        assert!(Grid2::new(vec![0.0], vec![0.0, 1.0]).is_err());
        assert!(Grid2::new(vec![0.0, 0.0], vec![0.0, 1.0]).is_err());
        assert!(Grid2::new(vec![0.0, f64::NAN], vec![0.0, 1.0]).is_err());
    }

    #[test]
    fn nodes_are_exact() {
        let g = Grid2::new(vec![0.0, 1.0, 3.0], vec![0.0, 2.0]).unwrap();
        let v: Vec<f64> = (0..g.len()).map(|k| k as f64).collect();
        for (k, (x, y)) in g.nodes().enumerate() {
            assert_eq!(g.interpolate(&v, x, y), k as f64);
        }
    }
}
