//! The CLI's errors: bad input (exit code 2), an internal failure (exit code 1), a result
//! that failed its checks (exit code 3: e.g. a simulated run that stopped or never wiped), or
//! statistics files that lack a round the task takes (exit code 4: map the recordings again).

use capl::PipelineError;

/// What a command failed with; the message names the file, topic, joint or sample.
#[derive(Debug, thiserror::Error)]
pub(crate) enum CliError {
    /// The input (a file, option or the data in it) is wrong; the user can fix it.
    #[error("{0}")]
    Input(String),
    /// Something capl should have handled.
    #[error("{0} (this is a bug in capl; please report it with the command line)")]
    Internal(String),
    /// The command ran and wrote its report and outputs, but the result failed its checks.
    #[error("{0}")]
    Failed(String),
    /// Statistics files lack a round the task takes; the message names the command for it.
    #[error("{0}")]
    RoundNeeded(String),
}

impl CliError {
    /// 2 for bad input, 1 for internal failures, 3 for a result that failed its checks, 4
    /// for statistics files that need another round.
    pub(crate) fn exit_code(&self) -> u8 {
        match self {
            Self::Input(_) => 2,
            Self::Internal(_) => 1,
            Self::Failed(_) => 3,
            Self::RoundNeeded(_) => 4,
        }
    }

    /// A bad-input error.
    pub(crate) fn input(msg: impl Into<String>) -> Self {
        Self::Input(msg.into())
    }
}

/// `Result` of the commands.
pub(crate) type Result<T, E = CliError> = std::result::Result<T, E>;

/// Wraps a pipeline error with what was being done, classified by its source: numerical
/// kernels and figure rendering are internal, everything else comes from the user's files,
/// options or data.
pub(crate) fn context(what: impl std::fmt::Display) -> impl FnOnce(PipelineError) -> CliError {
    move |e| {
        let internal = is_internal(&e);
        let msg = format!("{what}: {e}");
        if round_needed(&e) {
            CliError::RoundNeeded(msg)
        } else if internal {
            CliError::Internal(msg)
        } else {
            CliError::Input(msg)
        }
    }
}

fn round_needed(e: &PipelineError) -> bool {
    match e {
        PipelineError::Step { source, .. } => round_needed(source),
        PipelineError::RoundNeeded(_) => true,
        _ => false,
    }
}

fn is_internal(e: &PipelineError) -> bool {
    match e {
        PipelineError::Step { source, .. } => is_internal(source),
        PipelineError::Plot { .. } | PipelineError::Linalg(_) => true,
        _ => false,
    }
}

/// Converts any crate error into a pipeline error first (all have `From` impls).
pub(crate) fn ctx<E: Into<PipelineError>>(
    what: impl std::fmt::Display,
) -> impl FnOnce(E) -> CliError {
    let f = context(what);
    move |e| f(e.into())
}
