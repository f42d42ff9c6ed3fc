//! [`AnyRegressor`]: the regressors a model file can name, as one [`ConstraintRegressor`].

use std::borrow::Cow;

use capl_linalg::faer::MatMut;

use crate::local::{LocallyWeighted, LocallyWeightedWorkspace};
use crate::regressor::{Constant, ConstraintRegressor, PlanarSurface, RegressorForm};

/// The constraint regressors a model file can hold, as one [`ConstraintRegressor`].
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // built once per model; boxing would add an indirection per sample
pub enum AnyRegressor {
    /// See [`Constant`].
    Constant(Constant),
    /// See [`PlanarSurface`].
    PlanarSurface(PlanarSurface),
    /// See [`LocallyWeighted`]: a position-dependent constraint over one of the others.
    LocallyWeighted(Box<LocallyWeighted<AnyRegressor>>),
}

/// Workspace of [`AnyRegressor`].
#[derive(Debug)]
pub enum AnyRegressorWorkspace {
    /// Of [`Constant`].
    Constant,
    /// Of [`PlanarSurface`].
    PlanarSurface(Box<capl_kinematics::ChainData>),
    /// Of [`LocallyWeighted`].
    LocallyWeighted(Box<LocallyWeightedWorkspace<AnyRegressorWorkspace>>),
}

impl ConstraintRegressor for AnyRegressor {
    type Workspace = AnyRegressorWorkspace;
    fn name(&self) -> Cow<'static, str> {
        match self {
            Self::Constant(r) => r.name(),
            Self::PlanarSurface(r) => r.name(),
            Self::LocallyWeighted(r) => r.name(),
        }
    }
    fn state_dim(&self) -> Option<usize> {
        match self {
            Self::Constant(r) => r.state_dim(),
            Self::PlanarSurface(r) => r.state_dim(),
            Self::LocallyWeighted(r) => r.state_dim(),
        }
    }
    fn action_dim(&self) -> usize {
        match self {
            Self::Constant(r) => r.action_dim(),
            Self::PlanarSurface(r) => r.action_dim(),
            Self::LocallyWeighted(r) => r.action_dim(),
        }
    }
    fn w_a(&self) -> usize {
        match self {
            Self::Constant(r) => r.w_a(),
            Self::PlanarSurface(r) => r.w_a(),
            Self::LocallyWeighted(r) => r.w_a(),
        }
    }
    fn w_b(&self) -> usize {
        match self {
            Self::Constant(r) => r.w_b(),
            Self::PlanarSurface(r) => r.w_b(),
            Self::LocallyWeighted(r) => r.w_b(),
        }
    }
    fn workspace(&self) -> AnyRegressorWorkspace {
        match self {
            Self::Constant(_) => AnyRegressorWorkspace::Constant,
            Self::PlanarSurface(r) => AnyRegressorWorkspace::PlanarSurface(Box::new(r.workspace())),
            Self::LocallyWeighted(r) => {
                AnyRegressorWorkspace::LocallyWeighted(Box::new(r.workspace()))
            }
        }
    }
    fn is_planar_surface(&self) -> bool {
        matches!(self, Self::PlanarSurface(_))
    }
    fn form(&self) -> RegressorForm {
        match self {
            Self::Constant(r) => r.form(),
            Self::PlanarSurface(r) => r.form(),
            Self::LocallyWeighted(r) => r.form(),
        }
    }
    fn kinematics<'w>(
        &'w self,
        ws: &'w AnyRegressorWorkspace,
    ) -> Option<(
        &'w capl_kinematics::SerialChain,
        &'w capl_kinematics::ChainData,
    )> {
        match (self, ws) {
            (Self::PlanarSurface(r), AnyRegressorWorkspace::PlanarSurface(d)) => r.kinematics(d),
            _ => None,
        }
    }
    fn evaluate(
        &self,
        ws: &mut AnyRegressorWorkspace,
        x: &[f64],
        phi_a: MatMut<'_, f64>,
        phi_b: &mut [f64],
    ) -> crate::Result<()> {
        match (self, ws) {
            (Self::Constant(r), _) => r.evaluate(&mut (), x, phi_a, phi_b),
            (Self::PlanarSurface(r), AnyRegressorWorkspace::PlanarSurface(d)) => {
                r.evaluate(d, x, phi_a, phi_b)
            }
            (Self::PlanarSurface(r), ws) => {
                let mut d = Box::new(r.workspace());
                let res = r.evaluate(&mut d, x, phi_a, phi_b);
                *ws = AnyRegressorWorkspace::PlanarSurface(d);
                res
            }
            (Self::LocallyWeighted(r), AnyRegressorWorkspace::LocallyWeighted(w)) => {
                r.evaluate(w, x, phi_a, phi_b)
            }
            (Self::LocallyWeighted(r), ws) => {
                let mut w = Box::new(r.workspace());
                let res = r.evaluate(&mut w, x, phi_a, phi_b);
                *ws = AnyRegressorWorkspace::LocallyWeighted(w);
                res
            }
        }
    }
}
