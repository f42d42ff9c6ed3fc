//! Rust errors as the `capl.Error` hierarchy (defined in `capl/_errors.py`), the message kept.

use capl::PipelineError;
use capl::constraint::ConstraintError;
use capl::dataset::DatasetError;
use capl::policy::PolicyError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

/// Which Python exception class an error maps to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    /// `capl.InputError` (also a `ValueError`): shapes, dtypes, NaN, options, a robot mismatch.
    Input,
    /// `capl.DataError`: a file that cannot be read, decoded or written.
    Data,
    /// `capl.FitError`: the data do not determine the model.
    Fit,
    /// `capl.RoundNeeded` (an `InputError`): statistics files lack a round the task takes.
    RoundNeeded,
    /// `capl.Error`: anything else.
    Other,
}

impl Kind {
    fn class_name(self) -> &'static str {
        match self {
            Self::Input => "InputError",
            Self::Data => "DataError",
            Self::Fit => "FitError",
            Self::RoundNeeded => "RoundNeeded",
            Self::Other => "Error",
        }
    }
}

/// A Python exception of `kind` carrying `message`.
pub(crate) fn raise(kind: Kind, message: impl Into<String>) -> PyErr {
    let message = message.into();
    Python::attach(|py| match class(py, kind) {
        Ok(ty) => PyErr::from_type(ty, message),
        Err(e) => e,
    })
}

/// Shorthand for a [`Kind::Input`] error.
pub(crate) fn input(message: impl Into<String>) -> PyErr {
    raise(Kind::Input, message)
}

fn class(py: Python<'_>, kind: Kind) -> PyResult<Bound<'_, PyType>> {
    static MODULE: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    let module = MODULE.get_or_try_init(py, || py.import("capl._errors").map(Bound::unbind))?;
    Ok(module
        .bind(py)
        .getattr(kind.class_name())?
        .cast_into::<PyType>()?)
}

fn dataset_kind(e: &DatasetError) -> Kind {
    match e {
        DatasetError::NonMonotonicTime { .. }
        | DatasetError::NonFinite { .. }
        | DatasetError::DimensionMismatch { .. }
        | DatasetError::TooFewSamples { .. }
        | DatasetError::InvalidOption { .. } => Kind::Input,
        _ => Kind::Data,
    }
}

fn constraint_kind(e: &ConstraintError) -> Kind {
    match e {
        ConstraintError::Demonstration { source, .. } | ConstraintError::Window { source, .. } => {
            constraint_kind(source)
        }
        ConstraintError::NonFinite { .. }
        | ConstraintError::RegressorNonFinite { .. }
        | ConstraintError::DimensionMismatch { .. }
        | ConstraintError::InvalidConstraintCount { .. }
        | ConstraintError::InvalidOption { .. }
        | ConstraintError::Kinematics(_) => Kind::Input,
        _ => Kind::Fit,
    }
}

fn policy_kind(e: &PolicyError) -> Kind {
    match e {
        PolicyError::AtSample { source, .. } => policy_kind(source),
        PolicyError::Constraint(c) => constraint_kind(c),
        PolicyError::ModelFile { .. } => Kind::Data,
        PolicyError::DimensionMismatch { .. }
        | PolicyError::NonFinite { .. }
        | PolicyError::InvalidOption { .. }
        | PolicyError::RobotMismatch { .. }
        | PolicyError::Kinematics(_) => Kind::Input,
        _ => Kind::Fit,
    }
}

/// The class of a pipeline error (through every wrapped cause).
pub(crate) fn kind(e: &PipelineError) -> Kind {
    match e {
        PipelineError::Step { source, .. } => kind(source),
        PipelineError::JointMismatch { .. } | PipelineError::Invalid(_) => Kind::Input,
        PipelineError::RoundNeeded(_) => Kind::RoundNeeded,
        PipelineError::Kinematics(k) => match k {
            capl::kinematics::KinematicsError::UrdfFile { .. } => Kind::Data,
            _ => Kind::Input,
        },
        PipelineError::Constraint(c) => constraint_kind(c),
        PipelineError::Dataset(d) => dataset_kind(d),
        PipelineError::Policy(p) => policy_kind(p),
        PipelineError::Linalg(_) => Kind::Fit,
        PipelineError::Sim(_) | PipelineError::Control(_) => Kind::Input,
        _ => Kind::Other,
    }
}

/// Converts any capl error into its Python exception.
pub(crate) fn to_py(e: impl Into<PipelineError>) -> PyErr {
    let e = e.into();
    raise(kind(&e), e.to_string())
}

/// `Result` of the bindings.
pub(crate) type PyRes<T> = PyResult<T>;

/// `.map_err(to_py)` in one word.
pub(crate) trait OrRaise<T> {
    /// The Python exception of the error.
    fn or_raise(self) -> PyRes<T>;
}

impl<T, E: Into<PipelineError>> OrRaise<T> for Result<T, E> {
    fn or_raise(self) -> PyRes<T> {
        self.map_err(to_py)
    }
}
