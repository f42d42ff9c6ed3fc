//! The one error type of `capl-linalg`.

use thiserror::Error;

/// Everything that can go wrong in a `capl-linalg` kernel.
///
/// Every variant names the offending matrix (by the paper's symbol where there is one) and says
/// what to do about it. No kernel panics on user data: bad input is reported through this enum.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum LinalgError {
    /// A matrix or vector entry is NaN or infinite.
    #[error(
        "{what} has a non-finite entry ({value}) at row {row}, column {col}: \
         remove or repair the sample that produced it before estimating"
    )]
    NonFinite {
        /// Which matrix, in the paper's notation (e.g. `"R"`, `"Q_a"`, `"h"`).
        what: &'static str,
        /// Row of the entry (for vectors: the component).
        row: usize,
        /// Column of the entry (for vectors: 0; for streamed samples: the sample index).
        col: usize,
        /// The offending value.
        value: f64,
    },

    /// Two operands do not have compatible shapes.
    #[error(
        "{what} has shape {found_rows}x{found_cols} but {expected_rows}x{expected_cols} was expected: \
         check that the regressor sizes (w_A, w_b) and the action dimension n agree"
    )]
    DimensionMismatch {
        /// Which operand.
        what: &'static str,
        /// Expected number of rows.
        expected_rows: usize,
        /// Expected number of columns.
        expected_cols: usize,
        /// Actual number of rows.
        found_rows: usize,
        /// Actual number of columns.
        found_cols: usize,
    },

    /// A matrix that must be symmetric is not.
    #[error(
        "{what} is not symmetric (largest |M_ij - M_ji| = {asymmetry:e} relative to its largest entry): \
         pass the accumulated statistics, not a factor of them"
    )]
    NotSymmetric {
        /// Which matrix.
        what: &'static str,
        /// Largest relative asymmetry found.
        asymmetry: f64,
    },

    /// The normalisation matrix `Q_a = mean(Φ_A Φ_Aᵀ)` (eq 20) has no positive direction, so no
    /// parameter vector can satisfy `θᵀQθ = 1`.
    #[error(
        "Q_a (eq 20) has no positive direction (largest eigenvalue {largest:e}): the regressors \
         Φ_A are zero on every sample, or no sample was accumulated; check the regressor and the data"
    )]
    NoPositiveDirection {
        /// Largest eigenvalue of `Q_a`.
        largest: f64,
    },

    /// A matrix that must be positive semi-definite has a clearly negative eigenvalue.
    #[error(
        "{what} has a negative eigenvalue {eigenvalue:e} (largest {largest:e}): it is not a \
         sum of outer products; pass Σ Φ_A Φ_Aᵀ or H Hᵀ, not an arbitrary matrix"
    )]
    Indefinite {
        /// Which matrix.
        what: &'static str,
        /// The most negative eigenvalue found.
        eigenvalue: f64,
        /// The largest eigenvalue, for scale.
        largest: f64,
    },

    /// Fewer samples (or equations) than unknowns.
    #[error(
        "{what}: {samples} samples/equations for {unknowns} unknowns: record more data, \
         reduce the number of regressors, or add a ridge term"
    )]
    TooFewSamples {
        /// Which estimate.
        what: &'static str,
        /// Number of samples or equations available.
        samples: usize,
        /// Number of unknowns to estimate.
        unknowns: usize,
    },

    /// A row weight is negative or non-finite.
    #[error("row weight {index} is {value}: weights must be finite and non-negative")]
    InvalidWeight {
        /// Index of the weight.
        index: usize,
        /// The offending value.
        value: f64,
    },

    /// A scalar option is out of range (negative ridge, non-positive tolerance, ...).
    #[error("option {name} = {value} is invalid: {hint}")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is allowed.
        hint: &'static str,
    },

    /// A result overflowed `f64` (inputs near `1e154` or beyond square past `f64::MAX`).
    #[error(
        "{what} overflowed f64: the input spans too many orders of magnitude; rescale it \
         (e.g. metres rather than micrometres) and retry"
    )]
    Overflow {
        /// Which result.
        what: &'static str,
    },

    /// An iterative decomposition (SVD, symmetric eigensolver) did not converge.
    #[error(
        "the {what} did not converge: the input is probably badly scaled; \
         normalise the regressors (e.g. metres and radians) and retry"
    )]
    NoConvergence {
        /// Which decomposition.
        what: &'static str,
    },

    /// A secondary task has no independent direction left in the null space of the primary one
    /// (a singular `T = [A; J_s]`, eq 35) and no damping was asked for.
    #[error(
        "{what} is singular: secondary task row {row} has no independent direction in the null \
         space of the primary task (Cholesky pivot {pivot:e}); drop redundant secondary rows \
         (e.g. an η joint that the task already fixes) or pass a damping λ > 0"
    )]
    Singular {
        /// Which matrix.
        what: &'static str,
        /// The secondary row whose pivot vanished.
        row: usize,
        /// The pivot found (at or below the threshold).
        pivot: f64,
    },
}

/// Shorthand for `Result<T, LinalgError>`.
pub type Result<T, E = LinalgError> = std::result::Result<T, E>;
