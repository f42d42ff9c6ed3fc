//! Rank-revealing weighted and ridge-regularised linear least squares (the policy fits of
//! eqs 24, 26 and 36 reduce to this).

use faer::{Mat, MatRef};

use crate::check::{RankTolerance, ensure_finite, ensure_finite_result, ensure_shape};
use crate::error::{LinalgError, Result};

/// Options of [`least_squares`].
#[derive(Debug, Clone, Copy, Default)]
pub struct LeastSquaresOptions<'a> {
    /// Optional non-negative weight per row: minimises `Σ_i w_i ‖a_iᵀ x - b_i‖²`.
    pub row_weights: Option<&'a [f64]>,
    /// Ridge (Tikhonov) parameter `λ ≥ 0`: adds `λ ‖x‖²` to the cost.
    pub ridge: f64,
    /// Singular values of the (weighted) `A` at or below this threshold are treated as zero.
    pub tolerance: RankTolerance,
}

/// The result of [`least_squares`].
#[derive(Debug, Clone, PartialEq)]
pub struct LeastSquaresSolution {
    /// `cols(A) x cols(B)` minimiser; for rank-deficient `A` the minimum-norm one.
    pub x: Mat<f64>,
    /// Numerical rank of the (weighted) `A`.
    pub rank: usize,
    /// Per right-hand side, the weighted residual norm `‖W^{1/2} (A x - b)‖` (the ridge penalty
    /// is not included).
    pub residual_norms: Vec<f64>,
    /// Singular values of the (weighted) `A`, descending.
    pub singular_values: Vec<f64>,
}

/// Solves `min_X ‖W^{1/2}(A X - B)‖_F² + λ ‖X‖_F²` by a thin SVD of `W^{1/2} A`:
/// `X = V diag(f(σ)) Uᵀ W^{1/2} B` with filter `f(σ) = σ / (σ² + λ)` for singular values above
/// the tolerance and 0 below, so rank-deficient systems give the minimum-norm solution instead
/// of dividing by round-off.
///
/// # Errors
/// [`LinalgError::DimensionMismatch`] (rows of `A`, `B` and weights differ),
/// [`LinalgError::NonFinite`], [`LinalgError::InvalidWeight`],
/// [`LinalgError::InvalidOption`] (negative ridge), [`LinalgError::TooFewSamples`] (fewer rows
/// than unknowns without a ridge term) or [`LinalgError::NoConvergence`].
pub fn least_squares(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    options: LeastSquaresOptions<'_>,
) -> Result<LeastSquaresSolution> {
    let _simd = crate::simd::ClearOnDrop;
    options.tolerance.validate()?;
    let (m, n) = (a.nrows(), a.ncols());
    ensure_shape("B", b, m, b.ncols())?;
    ensure_finite("A", a)?;
    ensure_finite("B", b)?;
    let ridge = options.ridge;
    if !(ridge.is_finite() && ridge >= 0.0) {
        return Err(LinalgError::InvalidOption {
            name: "ridge",
            value: ridge,
            hint: "the ridge parameter must be finite and non-negative",
        });
    }
    if m < n && ridge == 0.0 {
        return Err(LinalgError::TooFewSamples {
            what: "least squares",
            samples: m,
            unknowns: n,
        });
    }
    let mut aw = a.to_owned();
    let mut bw = b.to_owned();
    if let Some(w) = options.row_weights {
        if w.len() != m {
            return Err(LinalgError::DimensionMismatch {
                what: "row weights",
                expected_rows: m,
                expected_cols: 1,
                found_rows: w.len(),
                found_cols: 1,
            });
        }
        for (i, &wi) in w.iter().enumerate() {
            if !(wi.is_finite() && wi >= 0.0) {
                return Err(LinalgError::InvalidWeight {
                    index: i,
                    value: wi,
                });
            }
            let s = wi.sqrt();
            for j in 0..n {
                aw[(i, j)] *= s;
            }
            for j in 0..b.ncols() {
                bw[(i, j)] *= s;
            }
        }
    }
    if m == 0 || n == 0 {
        return Ok(LeastSquaresSolution {
            x: Mat::zeros(n, b.ncols()),
            rank: 0,
            residual_norms: (0..b.ncols()).map(|j| bw.col(j).norm_l2()).collect(),
            singular_values: Vec::new(),
        });
    }
    let svd = aw.thin_svd().map_err(|_| LinalgError::NoConvergence {
        what: "SVD of the least-squares matrix",
    })?;
    let k = svd.S().dim();
    let sv: Vec<f64> = (0..k).map(|i| svd.S()[i]).collect();
    let thr = options.tolerance.threshold(sv[0], m, n);
    let rank = sv.iter().filter(|&&s| s > thr).count();
    let mut utb = svd.U().get(.., ..rank).transpose() * &bw;
    for i in 0..rank {
        let f = sv[i] / (sv[i] * sv[i] + ridge);
        for j in 0..utb.ncols() {
            utb[(i, j)] *= f;
        }
    }
    let x = svd.V().get(.., ..rank) * &utb;
    ensure_finite_result("least-squares solution", x.as_ref())?;
    let resid = &aw * &x - &bw;
    let residual_norms = (0..resid.ncols()).map(|j| resid.col(j).norm_l2()).collect();
    Ok(LeastSquaresSolution {
        x,
        rank,
        residual_norms,
        singular_values: sv,
    })
}
