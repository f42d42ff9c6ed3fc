//! Policy regressors `Ψ(x)` of linear-in-parameter policies `π(x) = Ψ(x) w` (eq 26), plain and
//! locally weighted (eq 25).

use capl_constraint::ReceptiveFields;

use crate::error::{PolicyError, Result};

/// Writes `Ψ(x)` (`n x p`, row-major) for one state: the policy is `π(x) = Ψ(x) w`.
///
/// Scratch lives in [`Workspace`](Self::Workspace), created once, so [`psi`](Self::psi) never
/// allocates: it runs per sample when fitting and per control step when executing.
pub trait PolicyFeatures: Send + Sync {
    /// Per-thread scratch.
    type Workspace: Send;
    /// Length of the state `x`.
    fn state_dim(&self) -> usize;
    /// Length `n` of the action `π(x)`.
    fn action_dim(&self) -> usize;
    /// Number of parameters `p` (columns of `Ψ`).
    fn num_params(&self) -> usize;
    /// Fresh scratch.
    fn workspace(&self) -> Self::Workspace;
    /// Writes `Ψ(x)` into `out` (`n x p`, row-major, fully overwritten). Callers guarantee the
    /// lengths.
    fn psi(&self, ws: &mut Self::Workspace, x: &[f64], out: &mut [f64]);

    /// When `Ψ(x) = I_n ⊗ φ(x)ᵀ` (every action component its own linear function of one
    /// feature vector `φ`), the length of `φ`; the fits then accumulate `NᵀN ⊗ φφᵀ` directly
    /// instead of forming `N Ψ`. Default `None`.
    fn kronecker_len(&self) -> Option<usize> {
        None
    }

    /// Writes `φ(x)` when [`kronecker_len`](Self::kronecker_len) is `Some`. Default: nothing.
    fn kronecker_phi(&self, _x: &[f64], _phi: &mut [f64]) {}

    /// [`kronecker_phi`](Self::kronecker_phi) of several states, `φ` after `φ` in `phi`
    /// (`kronecker_len · xs.len()`). The default calls it state by state; features with a
    /// faster batched form override it.
    fn kronecker_phi_many(&self, xs: &[&[f64]], phi: &mut [f64]) {
        if let Some(m) = self.kronecker_len() {
            for (x, p) in xs.iter().zip(phi.chunks_exact_mut(m.max(1))) {
                self.kronecker_phi(x, p);
            }
        }
    }

    /// Whether `Ψ(x)` is mostly zeros at any one state (locally weighted features): the fits
    /// then accumulate only nonzero pairs. Default `false`.
    fn is_sparse(&self) -> bool {
        false
    }

    /// Writes `π(x) = Ψ(x) w` into `out` (length `n`), using `psi` (`n x p`) as scratch.
    /// The default forms `Ψ`; structured features override it to skip the zeros of `Ψ` (the
    /// per-step path of a controller). Callers guarantee the lengths.
    fn apply(
        &self,
        ws: &mut Self::Workspace,
        x: &[f64],
        w: &[f64],
        psi: &mut [f64],
        out: &mut [f64],
    ) {
        let p = self.num_params();
        self.psi(ws, x, psi);
        for (i, o) in out.iter_mut().enumerate() {
            *o = psi[i * p..(i + 1) * p]
                .iter()
                .zip(w)
                .map(|(a, b)| a * b)
                .sum();
        }
    }
}

/// `π(x) = W φ(x)` with `φ(x) = [x; 1]` (or `x` alone): each action component is its own linear
/// function of the state, `Ψ(x) = I_n ⊗ φ(x)ᵀ`. Without the bias this is the §6.1 policy
/// (eq 45); with it, the local model `Ψ = [xᵀ 1]` of eq 26.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinearFeatures {
    state_dim: usize,
    n: usize,
    bias: bool,
}

impl LinearFeatures {
    /// Linear features of a `state_dim` state for an `n`-dimensional action, with a constant
    /// term when `bias`.
    pub fn new(state_dim: usize, n: usize, bias: bool) -> Self {
        Self { state_dim, n, bias }
    }

    /// Length of `φ(x)`.
    pub fn phi_len(&self) -> usize {
        self.state_dim + usize::from(self.bias)
    }
}

impl PolicyFeatures for LinearFeatures {
    type Workspace = ();
    fn state_dim(&self) -> usize {
        self.state_dim
    }
    fn action_dim(&self) -> usize {
        self.n
    }
    fn num_params(&self) -> usize {
        self.n * self.phi_len()
    }
    fn workspace(&self) {}
    fn kronecker_len(&self) -> Option<usize> {
        Some(self.phi_len())
    }
    fn kronecker_phi(&self, x: &[f64], phi: &mut [f64]) {
        phi[..self.state_dim].copy_from_slice(x);
        if self.bias {
            phi[self.state_dim] = 1.0;
        }
    }
    fn apply(&self, _ws: &mut (), x: &[f64], w: &[f64], _psi: &mut [f64], out: &mut [f64]) {
        let m = self.phi_len();
        for (i, o) in out.iter_mut().enumerate() {
            let wi = &w[i * m..(i + 1) * m];
            let mut acc: f64 = wi[..self.state_dim].iter().zip(x).map(|(a, b)| a * b).sum();
            if self.bias {
                acc += wi[self.state_dim];
            }
            *o = acc;
        }
    }
    fn psi(&self, _ws: &mut (), x: &[f64], out: &mut [f64]) {
        let m = self.phi_len();
        let p = self.n * m;
        out.fill(0.0);
        for i in 0..self.n {
            let row = &mut out[i * p + i * m..i * p + (i + 1) * m];
            row[..self.state_dim].copy_from_slice(x);
            if self.bias {
                row[self.state_dim] = 1.0;
            }
        }
    }
}

/// Locally weighted features (eq 25): `Ψ(x) = [ρ̄_1(x) Ψ_0(x), …, ρ̄_M(x) Ψ_0(x)]` with the
/// normalised receptive-field weights `ρ̄_m`, so `π(x) = Σ_m ρ̄_m(x) Ψ_0(x) w_m`: the blend of
/// `M` local models, still linear in `w = [w_1; …; w_M]`.
#[derive(Debug, Clone)]
pub struct LocallyWeightedFeatures<F> {
    base: F,
    fields: ReceptiveFields,
}

/// Scratch of [`LocallyWeightedFeatures`].
#[derive(Debug)]
pub struct LocallyWeightedScratch<W> {
    base: W,
    psi0: Vec<f64>,
    weights: Vec<f64>,
    blended: Vec<f64>,
}

impl<F: PolicyFeatures> LocallyWeightedFeatures<F> {
    /// `base` blended over `fields`.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] when the fields' dimension differs from the state's.
    pub fn new(base: F, fields: ReceptiveFields) -> Result<Self> {
        if fields.dim() != base.state_dim() {
            return Err(PolicyError::DimensionMismatch {
                what: "receptive field dimension against the policy state",
                expected: base.state_dim(),
                found: fields.dim(),
            });
        }
        Ok(Self { base, fields })
    }

    /// The local regressors `Ψ_0`.
    pub fn base(&self) -> &F {
        &self.base
    }

    /// The receptive fields.
    pub fn fields(&self) -> &ReceptiveFields {
        &self.fields
    }

    /// Parameters per local model.
    pub fn params_per_model(&self) -> usize {
        self.base.num_params()
    }
}

impl<F: PolicyFeatures> PolicyFeatures for LocallyWeightedFeatures<F> {
    type Workspace = LocallyWeightedScratch<F::Workspace>;
    fn state_dim(&self) -> usize {
        self.base.state_dim()
    }
    fn action_dim(&self) -> usize {
        self.base.action_dim()
    }
    fn num_params(&self) -> usize {
        self.fields.len() * self.base.num_params()
    }
    fn workspace(&self) -> Self::Workspace {
        LocallyWeightedScratch {
            base: self.base.workspace(),
            psi0: vec![0.0; self.action_dim() * self.base.num_params()],
            weights: vec![0.0; self.fields.len()],
            blended: vec![0.0; self.base.num_params()],
        }
    }
    fn is_sparse(&self) -> bool {
        self.fields.len() > 2
    }
    /// `Σ_m ρ̄_m(x) Ψ_0(x) w_m = Ψ_0(x) (Σ_m ρ̄_m w_m)`: the parameters are blended first
    /// (contiguous multiply-adds, skipping models whose normalised weight is below 1e-15),
    /// then the base's own [`apply`](PolicyFeatures::apply) runs once.
    fn apply(
        &self,
        ws: &mut Self::Workspace,
        x: &[f64],
        w: &[f64],
        _psi: &mut [f64],
        out: &mut [f64],
    ) {
        let p0 = self.base.num_params();
        self.fields.normalised_weights(x, &mut ws.weights);
        ws.blended.fill(0.0);
        for (m, &rho) in ws.weights.iter().enumerate() {
            if rho < 1e-15 {
                continue;
            }
            for (b, wm) in ws.blended.iter_mut().zip(&w[m * p0..(m + 1) * p0]) {
                *b += rho * wm;
            }
        }
        self.base
            .apply(&mut ws.base, x, &ws.blended, &mut ws.psi0, out);
    }
    fn psi(&self, ws: &mut Self::Workspace, x: &[f64], out: &mut [f64]) {
        let (n, p0) = (self.action_dim(), self.base.num_params());
        let p = self.num_params();
        self.base.psi(&mut ws.base, x, &mut ws.psi0);
        self.fields.normalised_weights(x, &mut ws.weights);
        // Weights below 1e-15 contribute below rounding: exact zeros keep the design sparse
        // (the fits skip them) and match `apply`.
        for w in ws.weights.iter_mut() {
            if *w < 1e-15 {
                *w = 0.0;
            }
        }
        for i in 0..n {
            let src = &ws.psi0[i * p0..(i + 1) * p0];
            for (m, &rho) in ws.weights.iter().enumerate() {
                let dst = &mut out[i * p + m * p0..i * p + (m + 1) * p0];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d = rho * s;
                }
            }
        }
    }
}

/// `Ψ(x) = I_n ⊗ φ(x)ᵀ` with `φ` the normalised weights of `fields` (eq 25 without local
/// models: each action component a weighted sum of the normalised Gaussians).
#[derive(Debug, Clone)]
pub struct RbfFeatures {
    fields: ReceptiveFields,
    n: usize,
}

impl RbfFeatures {
    /// Features over `fields` for an `n`-dimensional action.
    pub fn new(fields: ReceptiveFields, n: usize) -> Self {
        Self { fields, n }
    }

    /// The receptive fields.
    pub fn fields(&self) -> &ReceptiveFields {
        &self.fields
    }
}

impl PolicyFeatures for RbfFeatures {
    type Workspace = Vec<f64>;
    fn state_dim(&self) -> usize {
        self.fields.dim()
    }
    fn action_dim(&self) -> usize {
        self.n
    }
    fn num_params(&self) -> usize {
        self.n * self.fields.len()
    }
    fn workspace(&self) -> Vec<f64> {
        vec![0.0; self.fields.len()]
    }
    fn kronecker_len(&self) -> Option<usize> {
        Some(self.fields.len())
    }
    fn kronecker_phi(&self, x: &[f64], phi: &mut [f64]) {
        self.fields.normalised_weights(x, phi);
    }
    fn kronecker_phi_many(&self, xs: &[&[f64]], phi: &mut [f64]) {
        self.fields.normalised_weights_many(xs, phi);
    }
    fn psi(&self, ws: &mut Vec<f64>, x: &[f64], out: &mut [f64]) {
        let m = self.fields.len();
        let p = self.n * m;
        self.fields.normalised_weights(x, ws);
        out.fill(0.0);
        for i in 0..self.n {
            out[i * p + i * m..i * p + (i + 1) * m].copy_from_slice(ws);
        }
    }
    fn apply(&self, ws: &mut Vec<f64>, x: &[f64], w: &[f64], _psi: &mut [f64], out: &mut [f64]) {
        let m = self.fields.len();
        self.fields.normalised_weights(x, ws);
        for (i, o) in out.iter_mut().enumerate() {
            *o = w[i * m..(i + 1) * m]
                .iter()
                .zip(ws.iter())
                .map(|(a, b)| a * b)
                .sum();
        }
    }
}
