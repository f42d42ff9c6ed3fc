//! Nonlinear least squares by Levenberg-Marquardt (the `levenberg-marquardt` crate, a port of
//! MINPACK's `lmder`), behind a slice-based interface: the earlier, non-convex methods capl is
//! compared against (Lin et al. 2015, Towell et al. 2010) are fitted with it. capl's own method
//! never needs it.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use lm_nalgebra::{DMatrix, DVector, Dyn, Owned};

use capl_linalg::{LinalgError, Result};

/// A problem `min_p ½ Σ_i r_i(p)²`.
pub trait NonlinearLeastSquares {
    /// Number of residuals `m`.
    fn residual_count(&self) -> usize;

    /// Writes the residuals `r(p)` (length `m`) and, when given, the Jacobian `∂r/∂p`
    /// (`m x p`, row-major).
    fn evaluate(&self, params: &[f64], residuals: &mut [f64], jacobian: Option<&mut [f64]>);
}

/// Options of [`levenberg_marquardt()`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmOptions {
    /// Relative tolerance on the cost and the step (MINPACK's `ftol`, `xtol`). Default 1e-10.
    pub tolerance: f64,
    /// Evaluation budget, in multiples of `(p + 1)` (MINPACK's `patience`). Default 100.
    pub patience: usize,
}

impl Default for LmOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-10,
            patience: 100,
        }
    }
}

/// What [`levenberg_marquardt()`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct LmReport {
    /// The parameters at the end.
    pub params: Vec<f64>,
    /// `½ Σ r_i²` there.
    pub cost: f64,
    /// Residual evaluations used.
    pub evaluations: usize,
    /// Whether a convergence test was met (otherwise the budget ran out or no step improved).
    pub converged: bool,
    /// The solver's reason for stopping.
    pub termination: String,
}

struct Adapter<'a, P> {
    problem: &'a P,
    params: DVector<f64>,
    m: usize,
}

impl<P: NonlinearLeastSquares> LeastSquaresProblem<f64, Dyn, Dyn> for Adapter<'_, P> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.params.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.params.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let mut r = vec![0.0; self.m];
        self.problem.evaluate(self.params.as_slice(), &mut r, None);
        r.iter()
            .all(|v| v.is_finite())
            .then(|| DVector::from_vec(r))
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let p = self.params.len();
        let mut r = vec![0.0; self.m];
        let mut j = vec![0.0; self.m * p];
        self.problem
            .evaluate(self.params.as_slice(), &mut r, Some(&mut j));
        j.iter()
            .all(|v| v.is_finite())
            .then(|| DMatrix::from_row_slice(self.m, p, &j))
    }
}

/// Minimises `½ Σ r_i(p)²` from `p0` with Levenberg-Marquardt (analytic Jacobian from
/// [`NonlinearLeastSquares::evaluate`]).
///
/// # Errors
/// [`LinalgError::NonFinite`] for a non-finite start, [`LinalgError::InvalidOption`] for a
/// negative tolerance or no residuals.
pub fn levenberg_marquardt<P: NonlinearLeastSquares>(
    problem: &P,
    p0: &[f64],
    opts: LmOptions,
) -> Result<LmReport> {
    if let Some(i) = p0.iter().position(|v| !v.is_finite()) {
        return Err(LinalgError::NonFinite {
            what: "Levenberg-Marquardt start",
            row: i,
            col: 0,
            value: p0[i],
        });
    }
    if opts.tolerance.is_nan()
        || opts.tolerance < 0.0
        || problem.residual_count() == 0
        || opts.patience == 0
    {
        return Err(LinalgError::InvalidOption {
            name: "Levenberg-Marquardt tolerance (patience, residual count)",
            value: opts.tolerance,
            hint: "tolerance ≥ 0, patience ≥ 1, at least one residual",
        });
    }
    let adapter = Adapter {
        problem,
        params: DVector::from_column_slice(p0),
        m: problem.residual_count(),
    };
    let (adapter, report) = LevenbergMarquardt::new()
        .with_ftol(opts.tolerance)
        .with_xtol(opts.tolerance)
        .with_patience(opts.patience)
        .minimize(adapter);
    let converged = matches!(
        report.termination,
        TerminationReason::Converged { .. }
            | TerminationReason::ResidualsZero
            | TerminationReason::Orthogonal
    );
    Ok(LmReport {
        params: adapter.params.as_slice().to_vec(),
        cost: report.objective_function,
        evaluations: report.number_of_evaluations,
        converged,
        termination: format!("{:?}", report.termination),
    })
}
