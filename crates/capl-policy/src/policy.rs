//! Linear-in-parameter policies `π(x) = Ψ(x) w` fitted by minimising `J2` (eq 24):
//! `Σ_i ‖N_i u_i - N_i Ψ(x_i) w‖²`.

use capl_linalg::faer::linalg::solvers::Solve;
use capl_linalg::faer::{Mat, Side};
use capl_linalg::{LeastSquaresOptions, RankTolerance, least_squares};
use rayon::prelude::*;

use crate::error::{PolicyError, Result};
use crate::features::{LocallyWeightedFeatures, PolicyFeatures};
use crate::projected::ProjectedSamples;

mod gram;

use gram::gram;

/// Options of the least-squares fits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Ridge `λ ≥ 0` added to the normal equations (`λ ‖w‖²` in the cost). Default 0.
    pub ridge: f64,
    /// Rank tolerance on the normal-equation matrix (default [`RankTolerance::Default`]):
    /// directions below it get the minimum-norm (zero) solution and lower the reported rank.
    pub tolerance: RankTolerance,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            ridge: 0.0,
            tolerance: RankTolerance::Default,
        }
    }
}

/// A fitted policy `π(x) = Ψ(x) w`.
#[derive(Debug, Clone)]
pub struct LinearPolicy<F> {
    features: F,
    w: Vec<f64>,
    rank: Vec<usize>,
}

/// Scratch of [`LinearPolicy::evaluate`].
#[derive(Debug)]
pub struct PolicyWorkspace<W> {
    features: W,
    psi: Vec<f64>,
}

/// A fitted null-space policy `π(x)`, whatever its parametrisation: what the costs, the
/// metrics and the controllers evaluate.
pub trait Policy: Send + Sync {
    /// Per-thread scratch.
    type Workspace: Send;
    /// Length of the state `x`.
    fn state_dim(&self) -> usize;
    /// Length `n` of the action.
    fn action_dim(&self) -> usize;
    /// Fresh scratch.
    fn workspace(&self) -> Self::Workspace;
    /// Writes `π(x)` into `out` (length `n`) without allocating.
    ///
    /// # Errors
    /// Dimension mismatches, non-finite states, or an evaluation error of the underlying
    /// regressors; `out` is then zeroed.
    fn evaluate(&self, ws: &mut Self::Workspace, x: &[f64], out: &mut [f64]) -> Result<()>;
}

/// The normal equations `G = Σ ρ (N Ψ)ᵀ (N Ψ)` (upper triangle) and `r = Σ ρ (N Ψ)ᵀ N u`, with
/// per-sample scratch.
pub(crate) struct Normal {
    n: usize,
    p: usize,
    npsi: Vec<f64>,
    nu: Vec<f64>,
    g: Vec<f64>,
    r: Vec<f64>,
    nz: Vec<usize>,
    sparse: bool,
}

impl Normal {
    pub(crate) fn new(n: usize, p: usize) -> Self {
        Self {
            n,
            p,
            npsi: vec![0.0; n * p],
            nu: vec![0.0; n],
            g: vec![0.0; p * p],
            r: vec![0.0; p],
            nz: Vec::with_capacity(p),
            sparse: false,
        }
    }

    /// Normal equations for designs that are mostly zeros (locally weighted features): rows
    /// touch only their nonzero pairs.
    pub(crate) fn sparse(mut self, sparse: bool) -> Self {
        self.sparse = sparse;
        self
    }

    /// Adds one sample with weight `weight`.
    fn add(&mut self, psi: &[f64], nproj: &[f64], u: &[f64], weight: f64) {
        let (n, p) = (self.n, self.p);
        // N Ψ (n x p) and N u.
        for i in 0..n {
            let row = &mut self.npsi[i * p..(i + 1) * p];
            row.fill(0.0);
            let mut acc = 0.0;
            for k in 0..n {
                let nik = nproj[i * n + k];
                if nik != 0.0 {
                    for (d, s) in row.iter_mut().zip(&psi[k * p..(k + 1) * p]) {
                        *d += nik * s;
                    }
                    acc += nik * u[k];
                }
            }
            self.nu[i] = acc;
        }
        let (npsi, nu) = (std::mem::take(&mut self.npsi), std::mem::take(&mut self.nu));
        self.add_rows(&npsi, &nu, weight);
        (self.npsi, self.nu) = (npsi, nu);
    }

    /// Adds the `n` rows `design` (`n x p`, row-major) with targets `target`, weight `weight`.
    ///
    /// Sparse rows (locally weighted designs, where most fields have zero weight at a sample)
    /// only touch their nonzero pairs.
    pub(crate) fn add_rows(&mut self, design: &[f64], target: &[f64], weight: f64) {
        let (n, p) = (self.n, self.p);
        for i in 0..n {
            let row = &design[i * p..(i + 1) * p];
            let wu = weight * target[i];
            if self.sparse {
                self.nz.clear();
                self.nz.extend((0..p).filter(|&a| row[a] != 0.0));
                if self.nz.len() * 2 >= p {
                    self.dense_row(row, wu, weight);
                    continue;
                }
                for (ia, &a) in self.nz.iter().enumerate() {
                    let ra = weight * row[a];
                    self.r[a] += row[a] * wu;
                    let ga = &mut self.g[a * p..(a + 1) * p];
                    for &b in &self.nz[ia..] {
                        ga[b] += ra * row[b];
                    }
                }
                continue;
            }
            self.dense_row(row, wu, weight);
        }
    }

    fn dense_row(&mut self, row: &[f64], wu: f64, weight: f64) {
        let p = self.p;
        for a in 0..p {
            let ra = weight * row[a];
            if ra == 0.0 {
                continue;
            }
            self.r[a] += row[a] * wu;
            let ga = &mut self.g[a * p..(a + 1) * p];
            for (gb, &rb) in ga[a..].iter_mut().zip(&row[a..]) {
                *gb += ra * rb;
            }
        }
    }

    /// The accumulated `(G, r)`.
    pub(crate) fn into_parts(self) -> (Vec<f64>, Vec<f64>) {
        (self.g, self.r)
    }
}

/// Solves `(G + λ I) w = r` (upper triangle of `G` given) for the minimum-norm `w`.
///
/// A clearly well-conditioned system (see [`cholesky_if_well_conditioned`]) is solved by
/// Cholesky, the rest by the rank-revealing SVD of [`least_squares`], which the tolerance
/// then decides: both give the same `w` where both apply, and the SVD costs ~30 times more.
pub(crate) fn solve(p: usize, g: &[f64], r: &[f64], opts: FitOptions) -> Result<(Vec<f64>, usize)> {
    let a = Mat::from_fn(p, p, |i, j| {
        let v = if i <= j { g[i * p + j] } else { g[j * p + i] };
        if i == j { v + opts.ridge } else { v }
    });
    let b = Mat::from_fn(p, 1, |i, _| r[i]);
    let cholesky = cholesky_if_well_conditioned(&a, &b, opts.tolerance);
    capl_linalg::clear_upper_simd_state();
    if let Some(w) = cholesky {
        return Ok((w, p));
    }
    let sol = least_squares(
        a.as_ref(),
        b.as_ref(),
        LeastSquaresOptions {
            row_weights: None,
            ridge: 0.0,
            tolerance: opts.tolerance,
        },
    )?;
    Ok(((0..p).map(|i| sol.x[(i, 0)]).collect(), sol.rank))
}

/// Inverse-iteration steps of the smallest-eigenvalue estimate in
/// [`cholesky_if_well_conditioned`].
const INVERSE_ITERATIONS: usize = 12;

/// Margin between the smallest eigenvalue and the rank threshold below which Cholesky is not
/// trusted.
const CHOLESKY_MARGIN: f64 = 10.0;

/// `a⁻¹ b` by Cholesky when `a` (symmetric) is positive definite with its smallest eigenvalue
/// at least [`CHOLESKY_MARGIN`] times above the rank threshold `tol` sets for its largest —
/// then no direction is rank-deficient and the SVD's minimum-norm solution is this one. The
/// smallest eigenvalue is estimated by [`INVERSE_ITERATIONS`] steps of inverse iteration on
/// the factor: an over-estimate only while the start vector's component along the smallest
/// eigenvector is below `margin^-steps` = 1e-12 relative, since that component grows by at
/// least the margin per step when the eigenvalue is below the threshold. The largest is
/// bounded by the largest absolute row sum. `None` sends the system to the SVD. (The
/// comparison protocol's 16 wide receptive fields give a condition number of about 2e12,
/// 70 times above the default threshold: Cholesky, 30 times faster than the SVD.)
fn cholesky_if_well_conditioned(
    a: &Mat<f64>,
    b: &Mat<f64>,
    tol: RankTolerance,
) -> Option<Vec<f64>> {
    let p = a.nrows();
    let llt = a.llt(Side::Lower).ok()?;
    let lambda_max = (0..p)
        .map(|i| (0..p).map(|j| a[(i, j)].abs()).sum::<f64>())
        .fold(0.0f64, f64::max);
    let mut v = Mat::from_fn(p, 1, |i, _| 1.0 + 0.5 * ((i as f64) * 0.7).sin());
    let mut growth = 0.0;
    for _ in 0..INVERSE_ITERATIONS {
        let norm = v.norm_l2();
        v = llt.solve(&v);
        let next = v.norm_l2();
        if !(next.is_finite() && norm > 0.0) {
            return None;
        }
        growth = next / norm;
    }
    let lambda_min = 1.0 / growth;
    if lambda_min.is_nan() || lambda_min <= CHOLESKY_MARGIN * tol.threshold(lambda_max, p, p) {
        return None;
    }
    let x = llt.solve(b);
    let w: Vec<f64> = (0..p).map(|i| x[(i, 0)]).collect();
    w.iter().all(|v| v.is_finite()).then_some(w)
}

fn check(
    features: &impl PolicyFeatures,
    data: &[ProjectedSamples],
    opts: FitOptions,
) -> Result<()> {
    check_ridge(opts)?;
    if data.iter().all(ProjectedSamples::is_empty) {
        return Err(PolicyError::Empty { what: "policy fit" });
    }
    check_dims(features, data)
}

fn check_ridge(opts: FitOptions) -> Result<()> {
    if !(opts.ridge.is_finite() && opts.ridge >= 0.0) {
        return Err(PolicyError::InvalidOption {
            name: "ridge",
            value: opts.ridge,
            hint: "the ridge must be finite and non-negative",
        });
    }
    Ok(())
}

fn check_dims(features: &impl PolicyFeatures, data: &[ProjectedSamples]) -> Result<()> {
    for d in data {
        if d.action_dim() != features.action_dim() {
            return Err(PolicyError::DimensionMismatch {
                what: "action length against the policy",
                expected: features.action_dim(),
                found: d.action_dim(),
            });
        }
        if d.state_dim() != features.state_dim() {
            return Err(PolicyError::DimensionMismatch {
                what: "state length against the policy",
                expected: features.state_dim(),
                found: d.state_dim(),
            });
        }
    }
    Ok(())
}

/// The normal equations of a `J2` fit (eq 24) over some samples: `G = Σ (N Ψ)ᵀ (N Ψ)` (upper
/// triangle, `p x p` row-major), `r = Σ (N Ψ)ᵀ N u`, and the scalar equations behind them.
/// Sums, so those of chunks, files or machines merge by addition and the fit is solved once
/// ([`LinearPolicy::fit_normal_equations`]): the policy stage of streaming learning.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "StoredEquations")]
pub struct NormalEquations {
    p: usize,
    g: Vec<f64>,
    r: Vec<f64>,
    rows: usize,
}

/// [`NormalEquations`] as read, checked by [`NormalEquations::from_parts`].
#[derive(serde::Deserialize)]
struct StoredEquations {
    p: usize,
    g: Vec<f64>,
    r: Vec<f64>,
    rows: usize,
}

impl TryFrom<StoredEquations> for NormalEquations {
    type Error = PolicyError;

    fn try_from(s: StoredEquations) -> Result<Self> {
        Self::from_parts(s.p, s.g, s.r, s.rows)
    }
}

impl NormalEquations {
    /// Empty equations of `p` parameters.
    pub fn new(p: usize) -> Self {
        Self {
            p,
            g: vec![0.0; p * p],
            r: vec![0.0; p],
            rows: 0,
        }
    }

    /// Equations from stored sums (`g`: `p x p` row-major, upper triangle used; `r`: `p`).
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] for lengths that do not fit `p`,
    /// [`PolicyError::NonFinite`] for a NaN or infinite entry.
    pub fn from_parts(p: usize, g: Vec<f64>, r: Vec<f64>, rows: usize) -> Result<Self> {
        for (what, len, want) in [
            ("normal-equation matrix G", g.len(), p * p),
            ("normal-equation vector r", r.len(), p),
        ] {
            if len != want {
                return Err(PolicyError::DimensionMismatch {
                    what,
                    expected: want,
                    found: len,
                });
            }
        }
        if let Some((index, &value)) = g.iter().chain(&r).enumerate().find(|(_, v)| !v.is_finite())
        {
            return Err(PolicyError::NonFinite {
                what: "normal equations [G; r]",
                index,
                value,
            });
        }
        Ok(Self { p, g, r, rows })
    }

    /// Parameters `p`.
    pub fn params(&self) -> usize {
        self.p
    }

    /// Scalar equations summed (samples times actions).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// `G` (`p x p` row-major; the upper triangle holds the sums).
    pub fn g(&self) -> &[f64] {
        &self.g
    }

    /// `r`.
    pub fn r(&self) -> &[f64] {
        &self.r
    }

    /// `wᵀ G w - 2 wᵀ r`: with `c = Σ ‖N u‖²` of the same samples, `c + ` this is
    /// `Σ ‖N u - N Ψ w‖²`, the `J2` (eq 24) of the parameters `w`, without another pass.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] for `w` of another length.
    pub fn residual_change(&self, w: &[f64]) -> Result<f64> {
        let p = self.p;
        if w.len() != p {
            return Err(PolicyError::DimensionMismatch {
                what: "parameters against the normal equations",
                expected: p,
                found: w.len(),
            });
        }
        let mut quad = 0.0;
        for a in 0..p {
            let row = &self.g[a * p..(a + 1) * p];
            let off: f64 = (a + 1..p).map(|b| row[b] * w[b]).sum();
            quad += w[a] * (row[a] * w[a] + 2.0 * off);
        }
        let lin: f64 = w.iter().zip(&self.r).map(|(a, b)| a * b).sum();
        Ok(quad - 2.0 * lin)
    }

    /// Adds `other`'s sums.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] for another parameter count.
    pub fn merge(&mut self, other: &Self) -> Result<()> {
        if other.p != self.p {
            return Err(PolicyError::DimensionMismatch {
                what: "parameters of merged normal equations",
                expected: self.p,
                found: other.p,
            });
        }
        self.g.iter_mut().zip(&other.g).for_each(|(a, b)| *a += b);
        self.r.iter_mut().zip(&other.r).for_each(|(a, b)| *a += b);
        self.rows += other.rows;
        Ok(())
    }
}

impl<F: PolicyFeatures> LinearPolicy<F> {
    /// The normal equations of [`fit`](Self::fit) over `data`, for merging with others'.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] for samples of other sizes than the features'.
    pub fn normal_equations(features: &F, data: &[ProjectedSamples]) -> Result<NormalEquations> {
        check_dims(features, data)?;
        let (g, r) = gram(features, data, |_| 1.0);
        let rows = data.iter().map(|d| d.len() * features.action_dim()).sum();
        NormalEquations::from_parts(features.num_params(), g, r, rows)
    }

    /// The policy solving merged normal equations (of [`normal_equations`](Self::normal_equations)):
    /// what [`fit`](Self::fit) gives on all their samples at once, to rounding.
    ///
    /// # Errors
    /// [`PolicyError::Empty`] without equations, [`PolicyError::DimensionMismatch`] for
    /// equations of another parameter count, [`PolicyError::InvalidOption`],
    /// [`PolicyError::TooFewSamples`], or a kernel error.
    pub fn fit_normal_equations(
        features: F,
        equations: &NormalEquations,
        opts: FitOptions,
    ) -> Result<Self> {
        check_ridge(opts)?;
        let p = features.num_params();
        if equations.p != p {
            return Err(PolicyError::DimensionMismatch {
                what: "parameters of the normal equations against the features",
                expected: p,
                found: equations.p,
            });
        }
        if equations.rows == 0 {
            return Err(PolicyError::Empty { what: "policy fit" });
        }
        if equations.rows < p && opts.ridge == 0.0 {
            return Err(PolicyError::TooFewSamples {
                what: "policy fit".into(),
                rows: equations.rows,
                params: p,
            });
        }
        let (w, rank) = solve(p, &equations.g, &equations.r, opts)?;
        Ok(Self {
            features,
            w,
            rank: vec![rank],
        })
    }

    /// Fits `w` minimising `J2 = Σ_i ‖N_i u_i - N_i Ψ(x_i) w‖²` (eq 24) over all datasets
    /// (each with its own projectors), plus `λ ‖w‖²`, through the normal equations
    /// `Σ (N Ψ)ᵀ (N Ψ) w = Σ (N Ψ)ᵀ N u` (datasets accumulated in parallel) solved by a
    /// rank-revealing SVD. With `N_i = I` ([`ProjectedSamples::unconstrained`]) this is DPL
    /// (eq 6). For locally weighted features this is the *global* fit: all local models
    /// jointly, the exact `J2` of the blended policy.
    ///
    /// # Errors
    /// [`PolicyError::Empty`], [`PolicyError::DimensionMismatch`],
    /// [`PolicyError::InvalidOption`], [`PolicyError::TooFewSamples`] (fewer scalar equations
    /// than parameters without a ridge), or a kernel error.
    pub fn fit(features: F, data: &[ProjectedSamples], opts: FitOptions) -> Result<Self> {
        check(&features, data, opts)?;
        let (n, p) = (features.action_dim(), features.num_params());
        let rows: usize = data.iter().map(|d| d.len() * n).sum();
        if rows < p && opts.ridge == 0.0 {
            return Err(PolicyError::TooFewSamples {
                what: "policy fit".into(),
                rows,
                params: p,
            });
        }
        let (g, r) = gram(&features, data, |_| 1.0);
        let (w, rank) = solve(p, &g, &r, opts)?;
        Ok(Self {
            features,
            w,
            rank: vec![rank],
        })
    }

    /// A policy with given parameters.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] or [`PolicyError::NonFinite`].
    pub fn from_parameters(features: F, w: Vec<f64>) -> Result<Self> {
        if w.len() != features.num_params() {
            return Err(PolicyError::DimensionMismatch {
                what: "policy parameters",
                expected: features.num_params(),
                found: w.len(),
            });
        }
        if let Some(i) = w.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::NonFinite {
                what: "policy parameters",
                index: i,
                value: w[i],
            });
        }
        Ok(Self {
            features,
            w,
            rank: Vec::new(),
        })
    }

    /// The features.
    pub fn features(&self) -> &F {
        &self.features
    }

    /// Parameters `w`.
    pub fn parameters(&self) -> &[f64] {
        &self.w
    }

    /// Rank of the normal equations of each solve (one entry for a global fit, one per local
    /// model for [`LinearPolicy::fit_local`]); below the parameter count means part of `w`
    /// was not determined by the data and was set to the minimum-norm value.
    pub fn ranks(&self) -> &[usize] {
        &self.rank
    }

    /// Scratch for [`evaluate`](Self::evaluate).
    pub fn workspace(&self) -> PolicyWorkspace<F::Workspace> {
        PolicyWorkspace {
            features: self.features.workspace(),
            psi: vec![0.0; self.features.action_dim() * self.features.num_params()],
        }
    }

    /// Writes `π(x) = Ψ(x) w` into `out` (length `n`). No allocation.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] for a state or output of the wrong length,
    /// [`PolicyError::NonFinite`] for a NaN state (then `out` is zeroed).
    pub fn evaluate(
        &self,
        ws: &mut PolicyWorkspace<F::Workspace>,
        x: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        let n = self.features.action_dim();
        for (what, expected, found) in [
            (
                "state length against the policy",
                self.features.state_dim(),
                x.len(),
            ),
            ("policy output length", n, out.len()),
        ] {
            if expected != found {
                return Err(PolicyError::DimensionMismatch {
                    what,
                    expected,
                    found,
                });
            }
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            out.fill(0.0);
            return Err(PolicyError::NonFinite {
                what: "x",
                index: i,
                value: x[i],
            });
        }
        self.features
            .apply(&mut ws.features, x, &self.w, &mut ws.psi, out);
        Ok(())
    }
}

impl<F: PolicyFeatures> Policy for LinearPolicy<F> {
    type Workspace = PolicyWorkspace<F::Workspace>;
    fn state_dim(&self) -> usize {
        self.features.state_dim()
    }
    fn action_dim(&self) -> usize {
        self.features.action_dim()
    }
    fn workspace(&self) -> Self::Workspace {
        LinearPolicy::workspace(self)
    }
    fn evaluate(&self, ws: &mut Self::Workspace, x: &[f64], out: &mut [f64]) -> Result<()> {
        LinearPolicy::evaluate(self, ws, x, out)
    }
}

impl<F: PolicyFeatures> LinearPolicy<LocallyWeightedFeatures<F>> {
    /// The *local* fit of locally weighted models, as the earlier MATLAB implementations do:
    /// each local model `m` solves its own weighted problem
    /// `min Σ_i ρ_m(x_i) ‖N_i u_i - N_i Ψ_0(x_i) w_m‖²` with the unnormalised receptive-field
    /// weight `ρ_m` (samples with `ρ_m < 1e-12` are skipped), the models in parallel; the
    /// policy then blends them with the normalised weights (eq 25). A model whose field saw too
    /// little data gets a rank below its parameter count (see [`ranks`](Self::ranks)) and the
    /// minimum-norm solution in the undetermined directions, never NaN; a ridge regularises it.
    ///
    /// # Errors
    /// As [`fit`](Self::fit), except that the sample count is not checked per model.
    pub fn fit_local(
        features: LocallyWeightedFeatures<F>,
        data: &[ProjectedSamples],
        opts: FitOptions,
    ) -> Result<Self>
    where
        F: Clone,
    {
        check(&features, data, opts)?;
        let equations = Self::local_normal_equations(&features, data)?;
        Self::fit_local_normal_equations(features, &equations, opts)
    }

    /// The normal equations of [`fit_local`](Self::fit_local) over `data`, one set per local
    /// model, for merging with others'.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] for samples of other sizes than the features'.
    pub fn local_normal_equations(
        features: &LocallyWeightedFeatures<F>,
        data: &[ProjectedSamples],
    ) -> Result<Vec<NormalEquations>>
    where
        F: Clone,
    {
        check_dims(features, data)?;
        let fields = features.fields();
        let base = features.base();
        let p0 = base.num_params();
        (0..fields.len())
            .into_par_iter()
            .map(|m| {
                let rho = move |x: &[f64]| {
                    let w = fields.weight(m, x);
                    if w < 1e-12 { 0.0 } else { w }
                };
                let (g, r) = gram(base, data, rho);
                let rows = data.iter().map(|d| d.len() * base.action_dim()).sum();
                NormalEquations::from_parts(p0, g, r, rows)
            })
            .collect()
    }

    /// The local models solving merged per-model normal equations (of
    /// [`local_normal_equations`](Self::local_normal_equations)): what
    /// [`fit_local`](Self::fit_local) gives on all their samples at once, to rounding.
    ///
    /// # Errors
    /// [`PolicyError::DimensionMismatch`] for another model or parameter count,
    /// [`PolicyError::InvalidOption`], or a kernel error.
    pub fn fit_local_normal_equations(
        features: LocallyWeightedFeatures<F>,
        equations: &[NormalEquations],
        opts: FitOptions,
    ) -> Result<Self>
    where
        F: Clone,
    {
        check_ridge(opts)?;
        let p0 = features.base().num_params();
        let m_count = features.fields().len();
        if equations.len() != m_count {
            return Err(PolicyError::DimensionMismatch {
                what: "normal equations per local model",
                expected: m_count,
                found: equations.len(),
            });
        }
        if let Some(e) = equations.iter().find(|e| e.p != p0) {
            return Err(PolicyError::DimensionMismatch {
                what: "parameters of a local model's normal equations",
                expected: p0,
                found: e.p,
            });
        }
        let solved: Vec<(Vec<f64>, usize)> = equations
            .par_iter()
            .map(|e| solve(p0, &e.g, &e.r, opts))
            .collect::<Result<_>>()?;
        let mut w = Vec::with_capacity(m_count * p0);
        let mut rank = Vec::with_capacity(m_count);
        for (wm, rm) in solved {
            w.extend(wm);
            rank.push(rm);
        }
        // Parameter layout of the blended features: Ψ = [ρ̄_1 Ψ_0, …]: w = [w_1; …; w_M].
        Ok(Self { features, w, rank })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::LinearFeatures;
    use capl_constraint::Samples;
    use capl_linalg::faer::Mat;

    /// `LinearFeatures` without its Kronecker shortcut: the generic `N Ψ` path.
    struct Generic(LinearFeatures);

    impl PolicyFeatures for Generic {
        type Workspace = ();
        fn state_dim(&self) -> usize {
            self.0.state_dim()
        }
        fn action_dim(&self) -> usize {
            self.0.action_dim()
        }
        fn num_params(&self) -> usize {
            self.0.num_params()
        }
        fn workspace(&self) {}
        fn psi(&self, ws: &mut (), x: &[f64], out: &mut [f64]) {
            self.0.psi(ws, x, out);
        }
    }

    /// `G = DᵀD` (upper triangle, row-major) and `r = Dᵀy` of a `rows x p` design.
    fn normal_equations(d: &Mat<f64>, y: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let p = d.ncols();
        let mut g = vec![0.0; p * p];
        let mut r = vec![0.0; p];
        for i in 0..d.nrows() {
            for a in 0..p {
                r[a] += d[(i, a)] * y[i];
                for b in a..p {
                    g[a * p + b] += d[(i, a)] * d[(i, b)];
                }
            }
        }
        (g, r)
    }

    fn svd_solution(p: usize, g: &[f64], r: &[f64]) -> (Vec<f64>, usize) {
        let a = Mat::from_fn(
            p,
            p,
            |i, j| if i <= j { g[i * p + j] } else { g[j * p + i] },
        );
        let b = Mat::from_fn(p, 1, |i, _| r[i]);
        let sol = least_squares(a.as_ref(), b.as_ref(), LeastSquaresOptions::default()).unwrap();
        ((0..p).map(|i| sol.x[(i, 0)]).collect(), sol.rank)
    }

    #[test]
    fn cholesky_and_svd_solves_agree_and_rank_deficiency_goes_to_the_svd() {
        let (rows, p) = (60, 8);
        let y: Vec<f64> = (0..rows).map(|i| ((i * 7) as f64 * 0.3).sin()).collect();
        // Well conditioned: Cholesky, the same solution as the SVD, full rank.
        // Pseudo-random entries in [-1, 1).
        let entry =
            |i: usize, j: usize| (((i * p + j) as f64 * 12.9898).sin() * 43758.5453).fract();
        let d = Mat::from_fn(rows, p, entry);
        let (g, r) = normal_equations(&d, &y);
        let (w, rank) = solve(p, &g, &r, FitOptions::default()).unwrap();
        let (w_svd, rank_svd) = svd_solution(p, &g, &r);
        assert_eq!((rank, rank_svd), (p, p));
        for (a, b) in w.iter().zip(&w_svd) {
            assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()), "{a} vs {b}");
        }
        // Column 7 repeats column 2: rank p - 1, the minimum-norm solution, never Cholesky's.
        let d = Mat::from_fn(rows, p, |i, j| entry(i, if j == 7 { 2 } else { j }));
        let (g, r) = normal_equations(&d, &y);
        let (w, rank) = solve(p, &g, &r, FitOptions::default()).unwrap();
        let (w_svd, _) = svd_solution(p, &g, &r);
        assert_eq!(rank, p - 1);
        assert!(
            (w[2] - w[7]).abs() < 1e-9,
            "minimum norm splits the duplicate evenly"
        );
        for (a, b) in w.iter().zip(&w_svd) {
            assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }

    #[test]
    fn kronecker_normal_equations_equal_the_generic_ones() {
        // One small dataset, then several whose samples span the Gram blocks; every action
        // dimension with its own code path (1-3 unrolled, then the general one).
        // `run` > 1: the projector is constant over runs of that many samples (the run path).
        for (sets, t, n, run) in [
            (1, 40, 3, 1),
            (3, 700, 1, 1),
            (3, 700, 2, 1),
            (3, 700, 3, 1),
            (2, 600, 4, 1),
            (3, 700, 2, 100),
            (2, 600, 3, 700),
            (3, 300, 1, 50),
            (2, 600, 4, 37),
        ] {
            let xs: Vec<Mat<f64>> = (0..sets)
                .map(|s| Mat::from_fn(n, t, |i, k| ((i * 7 + k * 3 + s) as f64 * 0.37).sin()))
                .collect();
            let us: Vec<Mat<f64>> = (0..sets)
                .map(|s| Mat::from_fn(n, t, |i, k| ((i * 5 + k * 11 + s) as f64 * 0.21).cos()))
                .collect();
            let data: Vec<ProjectedSamples> = xs
                .iter()
                .zip(&us)
                .map(|(x, u)| {
                    let samples = Samples::new(x.as_ref(), u.as_ref()).unwrap();
                    // A non-symmetric "projector" too, so NᵀN (not N) is what the shortcut
                    // must use.
                    let nproj: Vec<f64> = (0..t * n * n)
                        .map(|k| {
                            let (sample, entry) = (k / (n * n), k % (n * n));
                            ((((sample / run) * n * n + entry) * 13) as f64 * 0.11).sin()
                        })
                        .collect();
                    ProjectedSamples::with_projectors(&samples, nproj).unwrap()
                })
                .collect();
            let f = LinearFeatures::new(n, n, true);
            // Zero weights for some samples: they are skipped.
            let w = |x: &[f64]| {
                if x[x.len() - 1] > 0.9 {
                    0.0
                } else {
                    0.5 + x[0].abs()
                }
            };
            let p = f.num_params();
            // Weighted (a local fit) and unit weights (the global fit).
            let (g1, r1) = gram(&f, &data, w);
            let (g2, r2) = gram(&Generic(f), &data, w);
            let (g3, r3) = gram(&f, &data, |_| 1.0);
            let (g4, r4) = gram(&Generic(f), &data, |_| 1.0);
            for ((g1, r1), (g2, r2)) in [((g1, r1), (g2, r2)), ((g3, r3), (g4, r4))] {
                for a in 0..p {
                    assert!((r1[a] - r2[a]).abs() < 1e-11 * (1.0 + r2[a].abs()));
                    for b in a..p {
                        let (x1, x2) = (g1[a * p + b], g2[a * p + b]);
                        assert!(
                            (x1 - x2).abs() < 1e-11 * (1.0 + x2.abs()),
                            "G[{a},{b}] {x1} vs {x2}"
                        );
                    }
                }
            }
        }
    }
}
