//! Allocation-free null-space projection for the small fixed sizes used at every sample and
//! every control step (a `3 x 7` constraint of a 7-DoF arm, eqs 2-5, 22-23, 42-44).

use nalgebra::{SMatrix, SVector};

use crate::check::RankTolerance;
use crate::error::{LinalgError, Result};

/// Reusable workspace computing, for an `S x N` constraint matrix `A`, an orthonormal basis `Â`
/// of its row space (Note 1), the projector `N = I - A⁺A = I - ÂᵀÂ` and the split of actions
/// into task and null-space parts.
///
/// The basis comes from modified Gram-Schmidt over the rows of `A` with one
/// re-orthogonalisation pass ("twice is enough"), so `Â Âᵀ = I` to round-off even for
/// ill-conditioned `A`. A row whose remaining norm is at or below
/// `tol.threshold(max row norm, S, N)` is linearly dependent on the previous ones and dropped;
/// [`rank`](Self::rank) says how many rows were kept. The default tolerance is
/// `RankTolerance::Relative(1e-10)`.
///
/// All storage is inline: [`update`](Self::update) and [`split`](Self::split) never allocate.
#[derive(Debug, Clone)]
pub struct NullSpaceProjector<const S: usize, const N: usize> {
    tol: RankTolerance,
    basis: SMatrix<f64, S, N>,
    projector: SMatrix<f64, N, N>,
    rank: usize,
}

impl<const S: usize, const N: usize> Default for NullSpaceProjector<S, N> {
    fn default() -> Self {
        Self::new(RankTolerance::Relative(1e-10))
    }
}

impl<const S: usize, const N: usize> NullSpaceProjector<S, N> {
    /// A workspace with the given rank tolerance; until the first [`update`](Self::update) the
    /// constraint is empty (`N = I`).
    pub fn new(tol: RankTolerance) -> Self {
        Self {
            tol,
            basis: SMatrix::zeros(),
            projector: SMatrix::identity(),
            rank: 0,
        }
    }

    /// Recomputes the basis and projector for a new `A`. Returns the numerical rank.
    ///
    /// # Errors
    /// [`LinalgError::NonFinite`] (row and column of the entry) or [`LinalgError::InvalidOption`]
    /// for a bad tolerance; the workspace is then reset to the empty constraint (`N = I`), never
    /// left holding NaN.
    pub fn update(&mut self, a: &SMatrix<f64, S, N>) -> Result<usize> {
        if let Err(e) = self.tol.validate().and_then(|_| check_finite(a)) {
            self.basis.fill(0.0);
            self.projector.fill_with_identity();
            self.rank = 0;
            return Err(e);
        }
        let max_norm = (0..S).map(|i| a.row(i).norm()).fold(0.0f64, f64::max);
        let thr = self.tol.threshold(max_norm, S, N);
        self.basis.fill(0.0);
        let mut rank = 0;
        for i in 0..S {
            let mut v: SVector<f64, N> = a.row(i).transpose();
            for _pass in 0..2 {
                for k in 0..rank {
                    let q = self.basis.row(k).transpose();
                    let c = q.dot(&v);
                    v.axpy(-c, &q, 1.0);
                }
            }
            let norm = v.norm();
            if max_norm > 0.0 && norm > thr {
                self.basis.set_row(rank, &(v / norm).transpose());
                rank += 1;
            }
        }
        self.rank = rank;
        // N = I - Σ_k q_k q_kᵀ
        self.projector.fill_with_identity();
        for k in 0..rank {
            let q = self.basis.row(k).transpose();
            self.projector.ger(-1.0, &q, &q, 1.0);
        }
        Ok(rank)
    }

    /// Numerical rank of the last `A`.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// `N = I - A⁺A` for the last `A`.
    pub fn projector(&self) -> &SMatrix<f64, N, N> {
        &self.projector
    }

    /// Orthonormal basis of the row space of the last `A`: the first [`rank`](Self::rank) rows
    /// are orthonormal, the rest are zero.
    pub fn orthonormal_rows(&self) -> &SMatrix<f64, S, N> {
        &self.basis
    }

    /// Writes `ts_u = u - N u` and `ns_u = N u` (eqs 22-23).
    pub fn split(
        &self,
        u: &SVector<f64, N>,
        ts_u: &mut SVector<f64, N>,
        ns_u: &mut SVector<f64, N>,
    ) {
        ns_u.gemv(1.0, &self.projector, u, 0.0);
        ts_u.copy_from(u);
        *ts_u -= &*ns_u;
    }
}

fn check_finite<const S: usize, const N: usize>(a: &SMatrix<f64, S, N>) -> Result<()> {
    for j in 0..N {
        for i in 0..S {
            let value = a[(i, j)];
            if !value.is_finite() {
                return Err(LinalgError::NonFinite {
                    what: "A",
                    row: i,
                    col: j,
                    value,
                });
            }
        }
    }
    Ok(())
}
