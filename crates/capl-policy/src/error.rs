//! The one error type of `capl-policy`.

use capl_constraint::ConstraintError;
use capl_kinematics::KinematicsError;
use capl_linalg::LinalgError;
use thiserror::Error;

/// Everything that can go wrong fitting or evaluating a policy.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PolicyError {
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

    /// Too few samples for the parameters.
    #[error(
        "{what}: {rows} equations for {params} parameters; add data, use fewer receptive fields \
         or a ridge"
    )]
    TooFewSamples {
        /// What was fitted.
        what: String,
        /// Scalar equations available (samples x action dimension).
        rows: usize,
        /// Parameters.
        params: usize,
    },

    /// A value is NaN or infinite.
    #[error("{what}[{index}] is {value}: repair the data")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// Flat index.
        index: usize,
        /// The value.
        value: f64,
    },

    /// No data.
    #[error("{what}: no data given")]
    Empty {
        /// What was empty.
        what: &'static str,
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

    /// The tool axis is the plane frame's singular direction (§4.2, eqs 32-33).
    #[error(
        "the plane frame is undefined for the tool axis {normal:?}: it is opposite the frame's \
         reference axis {reference:?}; build the PlaneFrame with a reference along the tool's \
         nominal pressing direction"
    )]
    FrameSingular {
        /// The normal (tool axis `z_T`).
        normal: [f64; 3],
        /// The frame's reference axis.
        reference: [f64; 3],
    },

    /// An error at one sample of a dataset.
    #[error("sample {index}: {source}")]
    AtSample {
        /// 0-based sample index within its demonstration.
        index: usize,
        /// What went wrong there.
        source: Box<PolicyError>,
    },

    /// A model file cannot be read, written or understood.
    #[error("model file {}: {message}", path.display())]
    ModelFile {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong and what to do.
        message: String,
    },

    /// A model file belongs to another robot than the chain given.
    #[error(
        "the model was learnt on another robot: {field} is {model:?} in the model but {given:?} \
         in the chain given; load the URDF (base, tip) the model was learnt with, or re-learn"
    )]
    RobotMismatch {
        /// Which field differs.
        field: &'static str,
        /// The model's value.
        model: String,
        /// The given chain's value.
        given: String,
    },

    /// A kinematic evaluation failed.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),

    /// A constraint evaluation failed.
    #[error(transparent)]
    Constraint(#[from] ConstraintError),

    /// A numerical kernel failed.
    #[error(transparent)]
    Linalg(#[from] LinalgError),
}

impl PolicyError {
    /// This error, located at sample `index`.
    pub fn at_sample(self, index: usize) -> Self {
        Self::AtSample {
            index,
            source: Box::new(self),
        }
    }
}

/// `Result` with [`PolicyError`].
pub type Result<T, E = PolicyError> = std::result::Result<T, E>;
