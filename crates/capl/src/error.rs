//! The pipeline's error type: every crate's error, plus what the pipeline itself checks.

use thiserror::Error;

/// Anything a pipeline step can fail with.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// A dataset's joints are not the chain's.
    #[error(
        "demonstration '{demonstration}' has joints [{found}] but the chain has [{expected}]: \
         import it with the URDF and links the model uses"
    )]
    JointMismatch {
        /// The demonstration.
        demonstration: String,
        /// The chain's joints.
        expected: String,
        /// The demonstration's joints.
        found: String,
    },
    /// A step failed; `step` says which.
    #[error("{step}: {source}")]
    Step {
        /// What was being done.
        step: String,
        /// Why it failed.
        source: Box<PipelineError>,
    },
    /// The data do not support a step's default; the message says what to give instead.
    #[error("{0}")]
    Invalid(String),
    /// Statistics files lack a round (a pass over the recordings) the task takes; the message
    /// names it and the command that makes it.
    #[error("{0}")]
    RoundNeeded(String),
    /// Writing a figure failed.
    #[error("figure {path}: {message}")]
    Plot {
        /// The figure file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// From capl-linalg.
    #[error(transparent)]
    Linalg(#[from] capl_linalg::LinalgError),
    /// From capl-kinematics.
    #[error(transparent)]
    Kinematics(#[from] capl_kinematics::KinematicsError),
    /// From capl-constraint.
    #[error(transparent)]
    Constraint(#[from] capl_constraint::ConstraintError),
    /// From capl-dataset.
    #[error(transparent)]
    Dataset(#[from] capl_dataset::DatasetError),
    /// From capl-policy.
    #[error(transparent)]
    Policy(#[from] capl_policy::PolicyError),
    /// From capl-sim.
    #[error(transparent)]
    Sim(#[from] capl_sim::SimError),
    /// From capl-control.
    #[error(transparent)]
    Control(#[from] capl_control::ControlError),
}

/// `Result` with [`PipelineError`].
pub type Result<T, E = PipelineError> = std::result::Result<T, E>;
