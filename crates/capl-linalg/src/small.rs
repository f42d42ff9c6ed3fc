//! Allocation-free null-space projection for the small fixed sizes used at every sample and
//! every control step (a `3 x 7` constraint of a 7-DoF arm, eqs 2-5, 22-23, 42-44), in nalgebra's fixed-size types.

use nalgebra::{SMatrix, SVector};

use crate::check::RankTolerance;
use crate::error::Result;
use crate::pfaffian::{OrthonormalRows, orthonormalise_constraint};

/// Reusable workspace computing, for an `S x N` constraint matrix `A`, an orthonormal basis `Â`
/// of its row space (Note 1), the projector `N = I - A⁺A = I - ÂᵀÂ` and the split of actions
/// into task and null-space parts: [`orthonormalise_constraint`] and [`OrthonormalRows`] in
/// nalgebra's fixed-size types.
///
/// A row whose remaining norm after Gram-Schmidt is at or below
/// `tol.threshold(max row norm, S, N)` is linearly dependent on the previous ones and dropped;
/// [`rank`](Self::rank) says how many rows were kept. The default tolerance is
/// `RankTolerance::Relative(1e-10)`.
///
/// All storage is inline: [`update`](Self::update) and [`split`](Self::split) never allocate.
#[derive(Debug, Clone)]
pub struct NullSpaceProjector<const S: usize, const N: usize> {
    tol: RankTolerance,
    basis: SMatrix<f64, S, N>,
    /// `Â` row-major (the column-major storage of its transpose), the kernel's layout.
    rows: SMatrix<f64, N, S>,
    /// `b̂` of the kernel: always zero here (only `A` is given).
    b: SVector<f64, S>,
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
            rows: SMatrix::zeros(),
            b: SVector::zeros(),
            projector: SMatrix::identity(),
            rank: 0,
        }
    }

    /// Recomputes the basis and projector for a new `A`. Returns the numerical rank.
    ///
    /// # Errors
    /// [`LinalgError::NonFinite`](crate::LinalgError::NonFinite) (row and column of the entry) or
    /// [`LinalgError::InvalidOption`](crate::LinalgError::InvalidOption) for a bad tolerance;
    /// the workspace is then reset to the empty constraint (`N = I`), never left holding NaN.
    pub fn update(&mut self, a: &SMatrix<f64, S, N>) -> Result<usize> {
        a.transpose_to(&mut self.rows);
        self.b.fill(0.0);
        let rank = match orthonormalise_constraint(
            self.rows.as_mut_slice(),
            self.b.as_mut_slice(),
            N,
            self.tol,
        ) {
            Ok(rank) => rank,
            Err(e) => {
                self.basis.fill(0.0);
                self.projector.fill_with_identity();
                self.rank = 0;
                return Err(e);
            }
        };
        self.rank = rank;
        self.rows.transpose_to(&mut self.basis);
        OrthonormalRows::new(self.rows.as_slice(), &self.b.as_slice()[..rank], N)
            .null_space_projector(self.projector.as_mut_slice());
        Ok(rank)
    }

    fn kernel(&self) -> OrthonormalRows<'_> {
        OrthonormalRows::new(self.rows.as_slice(), &self.b.as_slice()[..self.rank], N)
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
        self.kernel()
            .split(u.as_slice(), ts_u.as_mut_slice(), ns_u.as_mut_slice());
    }
}
