//! The one error type of `capl-control`.

use thiserror::Error;

/// What can go wrong building or calling a controller. Bad *values* at run time (NaN joint
/// states or wrenches) are not errors: they put the controller in its fault state with a zero
/// command, which a real-time loop can act on.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ControlError {
    /// A configuration value is out of range.
    #[error("controller option {name} = {value} is invalid: {hint}")]
    Config {
        /// Option name.
        name: &'static str,
        /// The value.
        value: f64,
        /// What is allowed.
        hint: &'static str,
    },

    /// A setting name that is not a controller parameter.
    #[error("'{name}' is not a controller parameter; the parameters are {known}")]
    UnknownSetting {
        /// The name given.
        name: String,
        /// The parameters' names, comma-separated.
        known: String,
    },

    /// An input has the wrong length.
    #[error("{what}: expected {expected} entries, found {found}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        found: usize,
    },

    /// The policy is not over this chain's joints.
    #[error(
        "the policy acts on {found} joints but the chain has {expected}: load the model with \
         the URDF (base, tip) it was learnt on"
    )]
    PolicyShape {
        /// The chain's dof.
        expected: usize,
        /// The policy's state or action length.
        found: usize,
    },
}

/// `Result` with [`ControlError`].
pub type Result<T, E = ControlError> = std::result::Result<T, E>;
