//! The one error type of `capl-constraint`.

use capl_kinematics::KinematicsError;
use capl_linalg::LinalgError;
use thiserror::Error;

/// Everything that can go wrong learning, evaluating or comparing constraints.
///
/// Messages name the sample, demonstration, window or option involved and say what to do.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ConstraintError {
    /// A state or action entry is NaN or infinite.
    #[error(
        "{what}[{row}] of sample {sample} is {value}: remove or repair that sample (e.g. a \
         dropped joint-state message) before learning"
    )]
    NonFinite {
        /// `"x"` (state) or `"u"` (action).
        what: &'static str,
        /// Component.
        row: usize,
        /// Sample index (column) within its demonstration.
        sample: usize,
        /// The offending value.
        value: f64,
    },

    /// The regressor produced a NaN or infinite `Φ_A` or `Φ_b` entry.
    #[error(
        "regressor '{regressor}' produced a non-finite {what} at sample {sample}: the state is \
         outside the regressor's domain"
    )]
    RegressorNonFinite {
        /// The regressor's name.
        regressor: String,
        /// `"Φ_A"` or `"Φ_b"`.
        what: &'static str,
        /// Sample index.
        sample: usize,
    },

    /// Two sizes that must agree do not.
    #[error("{what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// What was being compared.
        what: &'static str,
        /// The required size.
        expected: usize,
        /// The size given.
        found: usize,
    },

    /// Too few samples for the number of unknowns.
    #[error(
        "{what}: {samples} samples, but the regressors need at least {minimum} (w_A + w_b); \
         record a longer demonstration or use fewer regressors"
    )]
    TooFewSamples {
        /// What was being estimated.
        what: &'static str,
        /// Samples available.
        samples: usize,
        /// Minimum required.
        minimum: usize,
    },

    /// Every action is zero: the data carry no information about the constraint.
    #[error(
        "all {samples} actions u are zero: the robot never moved (check the velocity source or \
         differentiate the positions)"
    )]
    ZeroActions {
        /// Number of samples.
        samples: usize,
    },

    /// Every action is the same vector: one direction cannot reveal a constraint.
    #[error(
        "all {samples} actions u are identical: a single direction of motion cannot reveal the \
         constraint; demonstrate varied motions"
    )]
    ConstantActions {
        /// Number of samples.
        samples: usize,
    },

    /// No data were given.
    #[error("{what}: no data given")]
    Empty {
        /// What was empty.
        what: &'static str,
    },

    /// The constraint count could not be chosen.
    #[error(
        "no clear eigenvalue gap (largest ratio {largest_ratio:.3} < required {min_ratio}); \
         eigenvalues {eigenvalues:?}: give the constraint count s explicitly"
    )]
    NoClearGap {
        /// The eigenvalues, ascending.
        eigenvalues: Vec<f64>,
        /// Largest consecutive ratio found.
        largest_ratio: f64,
        /// Required ratio.
        min_ratio: f64,
    },

    /// The requested constraint count is impossible.
    #[error(
        "{s} constraints requested, but only {available} eigenpairs exist (w_A minus never-excited \
         directions) and s must be below the action dimension {n}"
    )]
    InvalidConstraintCount {
        /// Requested count.
        s: usize,
        /// Eigenpairs available.
        available: usize,
        /// Action dimension.
        n: usize,
    },

    /// An option is out of range.
    #[error("option {name} = {value} is invalid: {hint}")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// What is allowed.
        hint: &'static str,
    },

    /// An error inside one demonstration of a multi-demonstration call.
    #[error("demonstration {index}: {source}")]
    Demonstration {
        /// Index of the demonstration in the slice given.
        index: usize,
        /// The error.
        source: Box<ConstraintError>,
    },

    /// An error inside one window of a similarity analysis.
    #[error("window {index} (samples {start}..{end}): {source}")]
    Window {
        /// Window index.
        index: usize,
        /// First sample.
        start: usize,
        /// One past the last sample.
        end: usize,
        /// The error.
        source: Box<ConstraintError>,
    },

    /// A numerical kernel failed.
    #[error(transparent)]
    Linalg(#[from] LinalgError),

    /// Kinematics evaluation failed (e.g. a state of the wrong length for the chain).
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
}

impl ConstraintError {
    /// Wraps `self` with the index of the demonstration it happened in.
    pub(crate) fn in_demonstration(self, index: usize) -> Self {
        Self::Demonstration {
            index,
            source: Box::new(self),
        }
    }
}

/// `Result` with [`ConstraintError`].
pub type Result<T, E = ConstraintError> = std::result::Result<T, E>;
