//! Dense numerical kernels for constraint-aware policy learning (Armesto et al., "Constraint-aware
//! learning of policies by demonstration", IJRR 2018).
//!
//! No robotics lives here, only the linear algebra that the paper's closed forms reduce to:
//!
//! | kernel | paper | item |
//! |---|---|---|
//! | constraint GEVP with singular `Q = blockdiag(Q_a, 0)` | Lemma 2, eqs 18-20 | [`constraint_gevp`] |
//! | scaled SVD for `b = 0` | end of §3.2 | [`scaled_svd`] |
//! | streaming, mergeable sufficient statistics (per sample, or in blocks through matrix products) | eqs 18, 20, 21 | [`ConstraintStatistics`], [`BlockWorkspace`] |
//! | `A u = b` rewritten with orthonormal rows, in place, any size | Note 1 | [`orthonormalise_constraint`] |
//! | the one projection kernel on those rows: `N = I - ÂᵀÂ`, action split, `A⁺b`, `A⁺b + N π`, residual | eqs 2-5, 13, 22-23 | [`OrthonormalRows`] |
//! | the same for fixed small sizes in nalgebra types | per-sample / per-step | [`NullSpaceProjector`] |
//! | pseudo-inverse, QR row basis, `N` and the split for dense matrices (allocating conveniences) | eqs 2-5, 22-23, Note 1 | [`pinv`], [`orthonormal_rows`], [`null_space_projector`], [`split_action`] |
//! | `T⁻¹ = [E_b E_s]` of `T = [A; J^z; J^η]`, square, tall or damped, allocation-free | Lemma 3, eqs 35-37, 43 | [`PriorityInverse`] |
//! | rank-revealing weighted ridge least squares | eqs 24, 26, 36 | [`least_squares`] |
//! | eigen-gap reading of the constraint count | §3.2, §4.1 | [`eigen_gap`], [`gap_ratios`] |
//! | clearing the SIMD state faer's kernels leave (libm calls 30x slower otherwise) | — | [`clear_upper_simd_state`] |
//!
//! Dense work uses [`faer`] (re-exported so downstream crates share its version); the small
//! fixed-size projector uses [`nalgebra`] (re-exported too).
//!
//! Every rank decision takes an explicit [`RankTolerance`]. Bad input (NaN, wrong shapes, a
//! normalisation with no positive direction, too few samples) returns a [`LinalgError`]; no kernel
//! panics on user data.
//!
//! ```
//! use capl_linalg::{ConstraintStatistics, RankTolerance, faer::Mat};
//!
//! // Samples u on the plane n·u = 0 with n = (0, 0, 1) and Φ_A = I (a constant constraint).
//! let mut stats = ConstraintStatistics::new(3, 0).unwrap();
//! let phi_a = Mat::<f64>::identity(3, 3);
//! for k in 0..100 {
//!     let t = k as f64 * 0.1;
//!     stats.push_sample(phi_a.as_ref(), &[t.cos(), t.sin(), 0.0], &[]).unwrap();
//! }
//! let est = stats.solve(RankTolerance::Default).unwrap();
//! let w_a = est.w_a_matrix(1); // 1 x 3: the learnt normal, up to sign
//! assert!(est.eigenvalues[0] < 1e-20);
//! assert!((w_a[(0, 2)].abs() - 1.0).abs() < 1e-9);
//! ```
pub use faer;
pub use nalgebra;

mod check;
pub mod error;
mod gap;
mod gevp;
mod lstsq;
mod pfaffian;
mod priority;
mod projection;
mod simd;
mod small;
mod stats;

pub use check::RankTolerance;
pub use error::{LinalgError, Result};
pub use gap::{EigenGap, Parametrisation, eigen_gap, gap_ratios};
pub use gevp::{
    ConstraintEigen, constraint_gevp, constraint_gevp_excluding, constraint_gevp_with_excitation,
    scaled_svd,
};
pub use lstsq::{LeastSquaresOptions, LeastSquaresSolution, least_squares};
pub use pfaffian::{OrthonormalRows, orthonormalise_constraint};
pub use priority::{DampingSchedule, PriorityInverse};
pub use projection::{Pseudoinverse, null_space_projector, orthonormal_rows, pinv, split_action};
pub use simd::clear_upper_simd_state;
pub use small::NullSpaceProjector;
pub use stats::{BlockPush, BlockWorkspace, ConstraintStatistics, StatisticsParts};
