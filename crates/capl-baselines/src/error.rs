//! [`BaselineError`].

/// What a comparison step failed with.
#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    /// A kernel failed.
    #[error(transparent)]
    Linalg(#[from] capl_linalg::LinalgError),
    /// A constraint estimate failed.
    #[error(transparent)]
    Constraint(#[from] capl_constraint::ConstraintError),
    /// A policy fit failed.
    #[error(transparent)]
    Policy(#[from] capl_policy::PolicyError),
    /// The protocol's data could not be made.
    #[error(transparent)]
    Sim(#[from] capl_sim::SimError),
    /// A step failed; `step` says which.
    #[error("{step}: {source}")]
    Step {
        /// What was being done.
        step: String,
        /// Why it failed.
        source: Box<BaselineError>,
    },
}

/// `Result` with [`BaselineError`].
pub type Result<T, E = BaselineError> = std::result::Result<T, E>;
