//! Locally weighted constraint regressors for state-dependent, non-planar constraints (§3.4, last
//! paragraph): `A(x) = Σ_m ρ̄_m(x) w_{A,m} Φ_A(x)` and `b(x) = Σ_m ρ̄_m(x) w_{b,m} Φ_b(x)`.

use std::borrow::Cow;

use capl_linalg::faer::{Mat, MatMut};

use crate::error::{ConstraintError, Result};
use crate::fields::ReceptiveFields;
use crate::regressor::ConstraintRegressor;

/// Wraps a base regressor with `M` receptive fields: the stacked regressors
/// `Φ_A = [ρ̄_1 Φ_A⁰; …; ρ̄_M Φ_A⁰]` (`M·w_A⁰ x n`) and `Φ_b = [ρ̄_1 Φ_b⁰; …; ρ̄_M Φ_b⁰]`, with the
/// normalised weights `ρ̄_m` of eq 25. The parameters `w_A = [w_{A,1} … w_{A,M}]` then blend `M`
/// local constraints, still linear in the parameters, so the closed form of §3.2 applies
/// unchanged.
///
/// The fields are evaluated on the state `x` (their dimension must equal the base regressor's
/// state dimension, when it has one).
#[derive(Debug, Clone)]
pub struct LocallyWeighted<R> {
    base: R,
    fields: ReceptiveFields,
    name: String,
}

/// Scratch of [`LocallyWeighted`].
#[derive(Debug)]
pub struct LocallyWeightedWorkspace<W> {
    base: W,
    phi_a: Mat<f64>,
    phi_b: Vec<f64>,
    weights: Vec<f64>,
}

impl<R: ConstraintRegressor> LocallyWeighted<R> {
    /// Blends `base` over `fields`.
    ///
    /// # Errors
    /// [`ConstraintError::DimensionMismatch`] when the fields' dimension differs from the base
    /// regressor's state dimension.
    pub fn new(base: R, fields: ReceptiveFields) -> Result<Self> {
        if let Some(d) = base.state_dim() {
            if d != fields.dim() {
                return Err(ConstraintError::DimensionMismatch {
                    what: "receptive field dimension against the regressor's state",
                    expected: d,
                    found: fields.dim(),
                });
            }
        }
        let name = format!("locally-weighted({}, M = {})", base.name(), fields.len());
        Ok(Self { base, fields, name })
    }

    /// The base regressor.
    pub fn base(&self) -> &R {
        &self.base
    }

    /// The receptive fields.
    pub fn fields(&self) -> &ReceptiveFields {
        &self.fields
    }
}

impl<R: ConstraintRegressor> ConstraintRegressor for LocallyWeighted<R> {
    type Workspace = LocallyWeightedWorkspace<R::Workspace>;

    fn name(&self) -> Cow<'static, str> {
        Cow::Owned(self.name.clone())
    }

    fn state_dim(&self) -> Option<usize> {
        Some(self.fields.dim())
    }

    fn action_dim(&self) -> usize {
        self.base.action_dim()
    }

    fn w_a(&self) -> usize {
        self.fields.len() * self.base.w_a()
    }

    fn w_b(&self) -> usize {
        self.fields.len() * self.base.w_b()
    }

    fn workspace(&self) -> Self::Workspace {
        LocallyWeightedWorkspace {
            base: self.base.workspace(),
            phi_a: Mat::zeros(self.base.w_a(), self.base.action_dim()),
            phi_b: vec![0.0; self.base.w_b()],
            weights: vec![0.0; self.fields.len()],
        }
    }

    fn evaluate(
        &self,
        ws: &mut Self::Workspace,
        x: &[f64],
        mut phi_a: MatMut<'_, f64>,
        phi_b: &mut [f64],
    ) -> Result<()> {
        self.base
            .evaluate(&mut ws.base, x, ws.phi_a.as_mut(), &mut ws.phi_b)?;
        self.fields.normalised_weights(x, &mut ws.weights);
        let (wa, wb, n) = (self.base.w_a(), self.base.w_b(), self.base.action_dim());
        for (m, &rho) in ws.weights.iter().enumerate() {
            for j in 0..n {
                for i in 0..wa {
                    phi_a[(m * wa + i, j)] = rho * ws.phi_a[(i, j)];
                }
            }
            for i in 0..wb {
                phi_b[m * wb + i] = rho * ws.phi_b[i];
            }
        }
        Ok(())
    }
}
