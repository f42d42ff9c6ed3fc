//! Pseudo-inverses, orthonormal row bases (Note 1) and null-space projectors `N = I - A⁺A`
//! (eqs 2-5, 22-23), for matrices of any size.
//!
//! For the small fixed sizes evaluated at every sample and control step (a `3 x 7` constraint),
//! use the allocation-free [`crate::NullSpaceProjector`] instead.

use faer::{Mat, MatRef};

use crate::check::{RankTolerance, ensure_finite, ensure_finite_result, ensure_shape};
use crate::error::{LinalgError, Result};
use crate::pfaffian::OrthonormalRows;

/// Moore-Penrose pseudo-inverse with its numerical rank.
#[derive(Debug, Clone, PartialEq)]
pub struct Pseudoinverse {
    /// `A⁺` (`cols x rows` of `A`).
    pub matrix: Mat<f64>,
    /// Number of singular values above the tolerance threshold.
    pub rank: usize,
    /// All singular values of `A`, descending.
    pub singular_values: Vec<f64>,
}

/// `A⁺` by a thin SVD: singular values at or below `tol.threshold(σ_max, rows, cols)` are
/// treated as zero (their reciprocal is replaced by 0), so the result is bounded for
/// rank-deficient `A`.
///
/// # Errors
/// [`LinalgError::NonFinite`], [`LinalgError::InvalidOption`] or
/// [`LinalgError::NoConvergence`].
pub fn pinv(a: MatRef<'_, f64>, tol: RankTolerance) -> Result<Pseudoinverse> {
    let _simd = crate::simd::ClearOnDrop;
    tol.validate()?;
    ensure_finite("A", a)?;
    let (m, n) = (a.nrows(), a.ncols());
    if m == 0 || n == 0 {
        return Ok(Pseudoinverse {
            matrix: Mat::zeros(n, m),
            rank: 0,
            singular_values: Vec::new(),
        });
    }
    let svd = a.thin_svd().map_err(|_| LinalgError::NoConvergence {
        what: "SVD of A for the pseudo-inverse",
    })?;
    let k = svd.S().dim();
    let sv: Vec<f64> = (0..k).map(|i| svd.S()[i]).collect();
    let thr = tol.threshold(sv[0], m, n);
    let rank = sv.iter().filter(|&&s| s > thr).count();
    // A⁺ = V_r Σ_r⁻¹ U_rᵀ
    let mut v_scaled = svd.V().get(.., ..rank).to_owned();
    for j in 0..rank {
        for i in 0..n {
            v_scaled[(i, j)] /= sv[j];
        }
    }
    let matrix = &v_scaled * svd.U().get(.., ..rank).transpose();
    ensure_finite_result("pseudo-inverse", matrix.as_ref())?;
    Ok(Pseudoinverse {
        matrix,
        rank,
        singular_values: sv,
    })
}

/// Orthonormal basis of the row space of `A` (the paper's Note 1): from the column-pivoted QR
/// `Aᵀ P = Q R`, the first `rank` columns of `Q`, transposed. The returned `rank x cols` matrix
/// `Â` has orthonormal rows and the same null space as `A`, so `A u = b` is equivalent to
/// `Â u = R̂⁻ᵀ b` and `N = I - ÂᵀÂ`.
///
/// The rank counts the `|R_ii|` above `tol.threshold(|R_00|, rows, cols)`.
///
/// # Errors
/// [`LinalgError::NonFinite`] or [`LinalgError::InvalidOption`].
pub fn orthonormal_rows(a: MatRef<'_, f64>, tol: RankTolerance) -> Result<Mat<f64>> {
    let _simd = crate::simd::ClearOnDrop;
    tol.validate()?;
    ensure_finite("A", a)?;
    let (m, n) = (a.nrows(), a.ncols());
    if m == 0 || n == 0 {
        return Ok(Mat::zeros(0, n));
    }
    let at = a.transpose().to_owned();
    let qr = at.col_piv_qr();
    let r = qr.thin_R();
    let k = m.min(n);
    let r00 = r[(0, 0)].abs();
    let thr = tol.threshold(r00, m, n);
    let rank = if r00 == 0.0 {
        0
    } else {
        (0..k).take_while(|&i| r[(i, i)].abs() > thr).count()
    };
    let q = qr.compute_thin_Q();
    let basis = q.get(.., ..rank).transpose().to_owned();
    ensure_finite_result("orthonormal row basis", basis.as_ref())?;
    Ok(basis)
}

/// `N = I - A⁺A` (eq 2), the orthogonal projector onto the right null space of `A`, computed
/// as `I - ÂᵀÂ` ([`OrthonormalRows::null_space_projector`]) from [`orthonormal_rows`] so that it is symmetric and idempotent to round-off
/// whatever the conditioning of `A`.
///
/// # Errors
/// As [`orthonormal_rows`].
pub fn null_space_projector(a: MatRef<'_, f64>, tol: RankTolerance) -> Result<Mat<f64>> {
    let _simd = crate::simd::ClearOnDrop;
    let q = orthonormal_rows(a, tol)?;
    let (r, n) = (q.nrows(), q.ncols());
    let rows: Vec<f64> = (0..r)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| q[(i, j)])
        .collect();
    let zeros = vec![0.0; r];
    let mut out = vec![0.0; n * n];
    OrthonormalRows::new(&rows, &zeros, n).null_space_projector(&mut out);
    Ok(Mat::from_fn(n, n, |i, j| out[i * n + j]))
}

/// Splits an action `u` into its task part `ts_u = u - N u` and null-space part `ns_u = N u`
/// (eqs 22-23). `ts_u ⟂ ns_u` and `ts_u + ns_u = u` hold to round-off.
///
/// # Errors
/// [`LinalgError::DimensionMismatch`] when `u` does not have `cols(N)` entries,
/// [`LinalgError::NonFinite`] for a non-finite `u`.
pub fn split_action(n: MatRef<'_, f64>, u: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
    ensure_shape("N", n, u.len(), u.len())?;
    let u_mat = MatRef::from_column_major_slice(u, u.len(), 1);
    ensure_finite("u", u_mat)?;
    let ns = n * u_mat;
    let ns: Vec<f64> = (0..u.len()).map(|i| ns[(i, 0)]).collect();
    let ts = u.iter().zip(&ns).map(|(a, b)| a - b).collect();
    Ok((ts, ns))
}
