//! The one error type of `capl-sim`.

use thiserror::Error;

/// Everything that can go wrong building or stepping a simulation or generating data.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SimError {
    /// A parameter is out of range.
    #[error("{name} = {value} is invalid: {hint}")]
    InvalidParameter {
        /// Which parameter.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is allowed.
        hint: &'static str,
    },

    /// Sizes that must agree do not.
    #[error("{what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// What was compared.
        what: &'static str,
        /// Required size.
        expected: usize,
        /// Size given.
        found: usize,
    },

    /// A joint position lies outside its limits.
    #[error(
        "joint {joint} at {value} is outside its limits [{lower}, {upper}]: start the robot \
         inside its range"
    )]
    OutsideLimits {
        /// Joint name.
        joint: String,
        /// The position.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },

    /// A command or input has a NaN or infinite entry.
    #[error("{what}[{index}] is not finite: the robot was not moved")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Component.
        index: usize,
    },

    /// A generator could not bring the tool where it must be.
    #[error(
        "{what} failed (task error {residual:e} after settling): move the surface or circle \
         centre into the arm's workspace"
    )]
    Unreachable {
        /// What was attempted.
        what: String,
        /// The remaining task error norm.
        residual: f64,
    },

    /// A kinematic evaluation failed.
    #[error(transparent)]
    Kinematics(#[from] capl_kinematics::KinematicsError),

    /// Building a dataset failed.
    #[error(transparent)]
    Dataset(#[from] capl_dataset::DatasetError),
}

/// `Result` with [`SimError`].
pub type Result<T, E = SimError> = std::result::Result<T, E>;
