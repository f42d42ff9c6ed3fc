//! The earlier policy-learning methods capl is compared against (`cargo xtask compare`), on
//! any [`PolicyFeatures`] (the protocol's are [`capl_policy::RbfFeatures`]).
//!
//! * [`fit_howard2009`]: Howard et al. 2009, "A novel method for learning policies from
//!   variable constraint data": `min Σ_n ‖u_n - r̂_n r̂_nᵀ π(x_n)‖²` with `r̂ = u/‖u‖`, closed
//!   form. It needs no constraint estimate: the projection onto the observed action is the
//!   projection the constraint applied (for `b = 0`).
//! * [`towell2010`]: Towell et al. 2010, "Learning nullspace policies": the null-space
//!   component `u_ns(x) = Ψ(x) w` of actions with a task, by minimising
//!   `Σ_n ((u_nᵀ v_n - ‖v_n‖²) / ‖v_n‖)²`, `v_n = Ψ(x_n) w` (for `u = u_ts + u_ns` with
//!   `u_ts ⟂ u_ns`, `uᵀ u_ns = ‖u_ns‖²`), from a least-squares start (the fit of `u` itself)
//!   refined by Levenberg-Marquardt. The policy then follows from the estimated components by
//!   [`fit_howard2009`].

use capl_constraint::Samples;
use capl_policy::{
    FitOptions, LinearPolicy, PolicyError, PolicyFeatures, ProjectedSamples, Result,
};

use crate::nls::{LmOptions, NonlinearLeastSquares, levenberg_marquardt};

/// Actions shorter than this (relative to the largest) carry no direction and are skipped by
/// [`fit_howard2009`].
const MIN_ACTION: f64 = 1e-9;

/// Howard et al. 2009 (see the module docs): the projectors `r̂ r̂ᵀ` of the observed actions,
/// then the least-squares fit of eq 24 with them.
///
/// # Errors
/// [`PolicyError::Empty`], [`PolicyError::DimensionMismatch`] or the fit's errors.
pub fn fit_howard2009<F: PolicyFeatures>(
    features: F,
    data: &[Samples<'_>],
    opts: FitOptions,
) -> Result<LinearPolicy<F>> {
    let projected: Vec<ProjectedSamples> = data
        .iter()
        .map(|s| ProjectedSamples::with_projectors(s, action_projectors(s)))
        .collect::<Result<_>>()?;
    LinearPolicy::fit(features, &projected, opts)
}

/// `r̂ r̂ᵀ` per sample (zero for a vanishing action).
fn action_projectors(s: &Samples<'_>) -> Vec<f64> {
    let (n, t) = (s.action_dim(), s.len());
    let u = s.u();
    let largest = (0..t)
        .map(|k| (0..n).map(|i| u[(i, k)].powi(2)).sum::<f64>())
        .fold(0.0, f64::max)
        .sqrt();
    let mut p = vec![0.0; n * n * t];
    for k in 0..t {
        let norm2: f64 = (0..n).map(|i| u[(i, k)].powi(2)).sum();
        if norm2.sqrt() <= MIN_ACTION * largest {
            continue;
        }
        for i in 0..n {
            for j in 0..n {
                p[k * n * n + i * n + j] = u[(i, k)] * u[(j, k)] / norm2;
            }
        }
    }
    p
}

/// What [`towell2010`] estimated.
#[derive(Debug, Clone)]
pub struct Towell2010<F> {
    /// `u_ns(x) = Ψ(x) w`.
    pub model: LinearPolicy<F>,
    /// Residual evaluations of Levenberg-Marquardt.
    pub evaluations: usize,
    /// Whether Levenberg-Marquardt met a convergence test.
    pub converged: bool,
}

/// The Towell 2010 residuals. `Ψ(x_n)` does not depend on `w`, so it is evaluated once
/// (`psi`: `N` blocks of `n x p`, row-major) instead of at every Levenberg-Marquardt
/// evaluation.
struct TowellProblem {
    n: usize,
    p: usize,
    psi: Vec<f64>,
    u: Vec<f64>,
}

impl NonlinearLeastSquares for TowellProblem {
    fn residual_count(&self) -> usize {
        self.u.len() / self.n
    }

    fn evaluate(&self, w: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) {
        let (n, p) = (self.n, self.p);
        let mut jac = jac;
        let samples = self.psi.chunks_exact(n * p).zip(self.u.chunks_exact(n));
        for (k, (psi, u)) in samples.enumerate() {
            // v = Ψ w, c = ‖v‖², a = uᵀ v.
            let (mut c, mut a) = (0.0, 0.0);
            for (row, ui) in psi.chunks_exact(p).zip(u) {
                let vi: f64 = row.iter().zip(w).map(|(a, b)| a * b).sum();
                c += vi * vi;
                a += ui * vi;
            }
            // A vanishing component gives a residual of 0 by continuity ((a - c)/√c → 0).
            let sc = c.sqrt().max(1e-12);
            r[k] = (a - c) / sc;
            if let Some(jac) = jac.as_deref_mut() {
                // ∂r/∂v = (u - 2v)/√c - (a - c) v / c^{3/2}, and ∂v/∂w = Ψ.
                let out = &mut jac[k * p..(k + 1) * p];
                out.fill(0.0);
                for (row, ui) in psi.chunks_exact(p).zip(u) {
                    let vi: f64 = row.iter().zip(w).map(|(a, b)| a * b).sum();
                    let g = (ui - 2.0 * vi) / sc - (a - c) * vi / (sc * sc * sc);
                    for (o, q) in out.iter_mut().zip(row) {
                        *o += g * q;
                    }
                }
            }
        }
    }
}

/// Towell et al. 2010 (see the module docs). `features` model the null-space component.
///
/// # Errors
/// [`PolicyError::Empty`], the start fit's errors, or a kernel error.
pub fn towell2010<F: PolicyFeatures + Clone>(
    features: F,
    data: &[Samples<'_>],
    opts: FitOptions,
    lm: LmOptions,
) -> Result<Towell2010<F>> {
    if data.iter().all(Samples::is_empty) {
        return Err(PolicyError::Empty {
            what: "Towell 2010 samples",
        });
    }
    let raw: Vec<ProjectedSamples> = data.iter().map(ProjectedSamples::unconstrained).collect();
    let start = LinearPolicy::fit(features.clone(), &raw, opts)?;
    let (n, p) = (features.action_dim(), features.num_params());
    let total: usize = data.iter().map(Samples::len).sum();
    let mut problem = TowellProblem {
        n,
        p,
        psi: vec![0.0; total * n * p],
        u: Vec::with_capacity(total * n),
    };
    let mut ws = features.workspace();
    let mut x = Vec::new();
    let mut blocks = problem.psi.chunks_exact_mut(n * p);
    for s in data {
        for k in 0..s.len() {
            x.clear();
            x.extend((0..s.state_dim()).map(|i| s.x()[(i, k)]));
            problem.u.extend((0..s.action_dim()).map(|i| s.u()[(i, k)]));
            if let Some(block) = blocks.next() {
                features.psi(&mut ws, &x, block);
            }
        }
    }
    let rep = levenberg_marquardt(&problem, start.parameters(), lm)?;
    Ok(Towell2010 {
        model: LinearPolicy::from_parameters(features.clone(), rep.params)?,
        evaluations: rep.evaluations,
        converged: rep.converged,
    })
}
