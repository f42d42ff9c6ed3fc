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

    /// Gains too high for the robot: the loop they close has too little phase margin with
    /// the configured servo bandwidth and latency.
    #[error(
        "{gain} = {value} is too high for this robot: with servo_bandwidth_hz = {bandwidth_hz} \
         and latency = {latency} s the {row} loop has {margin_deg:.1}° of phase margin (at \
         least {min_deg}° needed); lower {gain} to at most {safe:.4} (the gain chosen for \
         phase_margin_deg = {target_deg}), leave the gains unset to have them chosen, or \
         reduce the latency"
    )]
    Unstable {
        /// The gain to change (`k_force` or `k_torque`).
        gain: &'static str,
        /// Its value.
        value: f64,
        /// Which loop (`force` or `torque`).
        row: &'static str,
        /// The loop's phase margin (deg).
        margin_deg: f64,
        /// The least accepted margin (deg).
        min_deg: f64,
        /// The gain tuned for the target margin.
        safe: f64,
        /// The target margin (deg).
        target_deg: f64,
        /// Configured servo bandwidth (Hz).
        bandwidth_hz: f64,
        /// Configured latency (s).
        latency: f64,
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
