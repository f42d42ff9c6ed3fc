//! Samples with the null-space projector of each one: the data of the policy fit (eq 24).

use capl_constraint::{ConstraintModel, ConstraintRegressor, Samples};

use crate::error::{PolicyError, Result};

/// `T` samples `(x_i, u_i)` with their projectors `N_i` (`n x n`): from a learnt constraint
/// (CAPL), from known constraints (ground truth), or `N_i = I` (DPL, eq 6).
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectedSamples {
    state_dim: usize,
    n: usize,
    x: Vec<f64>,
    u: Vec<f64>,
    nproj: Vec<f64>,
}

impl ProjectedSamples {
    /// `N_i = N(x_i)` of a learnt constraint at every sample (eqs 2, 22).
    ///
    /// # Errors
    /// The constraint's evaluation errors.
    pub fn from_constraint<R: ConstraintRegressor>(
        model: &ConstraintModel<R>,
        samples: &Samples<'_>,
    ) -> Result<Self> {
        let (d, n, t) = (samples.state_dim(), samples.action_dim(), samples.len());
        let mut out = Self::raw(samples);
        out.nproj = vec![0.0; n * n * t];
        let mut ws = model.workspace();
        let mut x = vec![0.0; d];
        for k in 0..t {
            for (i, v) in x.iter_mut().enumerate() {
                *v = samples.x()[(i, k)];
            }
            model.evaluate(&mut ws, &x)?;
            ws.null_space_projector(&mut out.nproj[k * n * n..(k + 1) * n * n]);
        }
        Ok(out)
    }

    /// `N_i = I`: the unconstrained data of DPL (eq 6).
    pub fn unconstrained(samples: &Samples<'_>) -> Self {
        let n = samples.action_dim();
        let mut out = Self::raw(samples);
        out.nproj = vec![0.0; n * n * samples.len()];
        for k in 0..samples.len() {
            for i in 0..n {
                out.nproj[k * n * n + i * n + i] = 1.0;
            }
        }
        out
    }

    /// Known projectors (`n x n` row-major per sample, concatenated).
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] or [`PolicyError::NonFinite`].
    pub fn with_projectors(samples: &Samples<'_>, nproj: Vec<f64>) -> Result<Self> {
        let n = samples.action_dim();
        if nproj.len() != n * n * samples.len() {
            return Err(PolicyError::DimensionMismatch {
                what: "projector entries (n x n x samples)",
                expected: n * n * samples.len(),
                found: nproj.len(),
            });
        }
        if let Some(i) = nproj.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::NonFinite {
                what: "projectors",
                index: i,
                value: nproj[i],
            });
        }
        let mut out = Self::raw(samples);
        out.nproj = nproj;
        Ok(out)
    }

    fn raw(samples: &Samples<'_>) -> Self {
        let (d, n, t) = (samples.state_dim(), samples.action_dim(), samples.len());
        let mut x = Vec::with_capacity(d * t);
        let mut u = Vec::with_capacity(n * t);
        for k in 0..t {
            x.extend((0..d).map(|i| samples.x()[(i, k)]));
            u.extend((0..n).map(|i| samples.u()[(i, k)]));
        }
        Self {
            state_dim: d,
            n,
            x,
            u,
            nproj: Vec::new(),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.u.len() / self.n.max(1)
    }

    /// `true` without samples.
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }

    /// State length.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Action length `n`.
    pub fn action_dim(&self) -> usize {
        self.n
    }

    /// State of sample `k`.
    #[inline]
    pub fn x(&self, k: usize) -> &[f64] {
        &self.x[k * self.state_dim..(k + 1) * self.state_dim]
    }

    /// Action of sample `k`.
    #[inline]
    pub fn u(&self, k: usize) -> &[f64] {
        &self.u[k * self.n..(k + 1) * self.n]
    }

    /// Projector of sample `k` (`n x n`, row-major).
    #[inline]
    pub fn projector(&self, k: usize) -> &[f64] {
        let nn = self.n * self.n;
        &self.nproj[k * nn..(k + 1) * nn]
    }
}
