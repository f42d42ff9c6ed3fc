//! Baselines: the constraint estimators of Lin, Howard and Vijayakumar, "Learning null space
//! projections" (ICRA 2015), the non-convex methods the closed form of §3.2 is compared against
//! (`cargo xtask compare`). Both assume the actions are pure null-space motion (`b = 0`,
//! `u = N π`) and search over unit vectors in hyperspherical angles.
//!
//! * [`lin2015_constant`]: one constant `A`. Each row `a` minimises
//!   `Σ_t vec(u_t u_tᵀ) · vec(aᵀa) = Σ_t (aᵀ u_t)²` over unit vectors orthogonal to the rows
//!   already found; rows are added greedily while the normalised error
//!   `Σ_t ‖Â u_t‖² / Σ_t ‖u_t‖²` stays below a threshold.
//! * [`lin2015_state_dependent`]: `A(x)` with the angles of each row `θ_k(x) = W_k φ(x)` over
//!   normalised Gaussian features `φ`, fitted by Levenberg-Marquardt on the residuals
//!   `a(x_t)ᵀ u_t`, one constraint at a time, with the same greedy rule.
//!
//! The angles: a unit vector of `R^d` is `v(θ) = [cos θ₁, sin θ₁ cos θ₂, …, sin θ₁⋯sin θ_{d-1}]`;
//! the `k`-th row lives in the orthonormal complement `Z` of the rows before it, `a = Z v(θ)`.

use crate::nls::{LmOptions, NonlinearLeastSquares, levenberg_marquardt};
use capl_linalg::faer::Mat;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use capl_constraint::{ConstraintError, ReceptiveFields, Result, Samples};

/// Options of the Lin 2015 estimators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lin2015Options {
    /// A row is kept while the normalised error with it is below this (default 0.1).
    pub threshold: f64,
    /// At most this many rows (default: `n - 1`).
    pub max_constraints: Option<usize>,
    /// Random starts of each row's search, the best kept (default 4).
    pub restarts: usize,
    /// Seed of the starts.
    pub seed: u64,
    /// Levenberg-Marquardt options.
    pub lm: LmOptions,
}

impl Default for Lin2015Options {
    fn default() -> Self {
        Self {
            threshold: 0.1,
            max_constraints: None,
            restarts: 4,
            seed: 2015,
            lm: LmOptions::default(),
        }
    }
}

/// A constant constraint from [`lin2015_constant`].
#[derive(Debug, Clone)]
pub struct Lin2015Constant {
    /// Orthonormal rows `Â` (`k x n`).
    pub a: Mat<f64>,
    /// Normalised error after each accepted row.
    pub errors: Vec<f64>,
    /// Residual evaluations of the searches.
    pub evaluations: usize,
}

impl Lin2015Constant {
    /// `N = I - ÂᵀÂ` (row-major `n x n`).
    pub fn projector(&self) -> Vec<f64> {
        projector_of(&self.a)
    }
}

fn projector_of(a: &Mat<f64>) -> Vec<f64> {
    let n = a.ncols();
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let s: f64 = (0..a.nrows()).map(|k| a[(k, i)] * a[(k, j)]).sum();
            p[i * n + j] = f64::from(u8::from(i == j)) - s;
        }
    }
    p
}

/// `v(θ)` (length `d = θ.len() + 1`) and, when given, `∂v/∂θ` (`d x (d-1)`, row-major).
fn hypersphere(theta: &[f64], v: &mut [f64], dv: Option<&mut [f64]>) {
    let d = theta.len() + 1;
    for i in 0..d {
        let mut x: f64 = theta[..i].iter().map(|t| t.sin()).product();
        if i < d - 1 {
            x *= theta[i].cos();
        }
        v[i] = x;
    }
    if let Some(dv) = dv {
        let m = d - 1;
        for i in 0..d {
            for j in 0..m {
                dv[i * m + j] = if j > i {
                    0.0
                } else {
                    let mut x = 1.0;
                    for (l, t) in theta[..i].iter().enumerate() {
                        x *= if l == j { t.cos() } else { t.sin() };
                    }
                    if i < d - 1 {
                        x *= if j == i {
                            -theta[i].sin()
                        } else {
                            theta[i].cos()
                        };
                    }
                    x
                };
            }
        }
    }
}

/// Columns of an orthonormal basis of the complement of unit `v` in `R^d` (Householder
/// reflection mapping `e₁` to `v`), `d x (d-1)` column-major in `out`.
fn complement(v: &[f64], out: &mut [f64]) {
    let d = v.len();
    let mut w: Vec<f64> = v.to_vec();
    w[0] -= 1.0;
    let nw: f64 = w.iter().map(|x| x * x).sum();
    for c in 1..d {
        for r in 0..d {
            let h = f64::from(u8::from(r == c))
                - if nw > 1e-24 {
                    2.0 * w[r] * w[c] / nw
                } else {
                    0.0
                };
            out[(c - 1) * d + r] = h;
        }
    }
}

/// The basis of the directions left after the row `Z v`: `Z · complement(v)` (`Z` is `n x d`,
/// column-major with stride `n`; the result `n x (d-1)` in a buffer of `n x n`).
fn next_basis(z: &[f64], v: &[f64], n: usize) -> Vec<f64> {
    let d = v.len();
    let mut comp = vec![0.0; d * (d - 1)];
    complement(v, &mut comp);
    let mut znew = vec![0.0; n * n];
    for c in 0..d - 1 {
        for i in 0..n {
            znew[c * n + i] = (0..d).map(|q| z[q * n + i] * comp[c * d + q]).sum();
        }
    }
    znew
}

/// The search for one constant row: residuals `r_t = v(θ)ᵀ y_t` with `y_t = Zᵀ u_t`.
struct ConstantRow<'a> {
    y: &'a [f64],
    d: usize,
}

impl NonlinearLeastSquares for ConstantRow<'_> {
    fn residual_count(&self) -> usize {
        self.y.len() / self.d
    }

    fn evaluate(&self, theta: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) {
        let d = self.d;
        let mut v = vec![0.0; d];
        let mut dv = vec![0.0; d * (d - 1)];
        hypersphere(theta, &mut v, Some(&mut dv));
        for (t, y) in self.y.chunks_exact(d).enumerate() {
            r[t] = v.iter().zip(y).map(|(a, b)| a * b).sum();
        }
        if let Some(jac) = jac {
            let m = d - 1;
            for (t, y) in self.y.chunks_exact(d).enumerate() {
                for j in 0..m {
                    jac[t * m + j] = (0..d).map(|i| dv[i * m + j] * y[i]).sum();
                }
            }
        }
    }
}

fn check(samples: &Samples<'_>, opts: &Lin2015Options) -> Result<usize> {
    let n = samples.action_dim();
    if samples.is_empty() {
        return Err(ConstraintError::Empty {
            what: "Lin 2015 samples",
        });
    }
    if opts.threshold.is_nan() || opts.threshold <= 0.0 || opts.restarts == 0 {
        return Err(ConstraintError::InvalidOption {
            name: "Lin 2015 threshold (restarts ≥ 1)",
            value: opts.threshold,
            hint: "a positive normalised-error threshold and at least one start",
        });
    }
    let energy: f64 = (0..samples.len())
        .map(|t| (0..n).map(|i| samples.u()[(i, t)].powi(2)).sum::<f64>())
        .sum();
    if energy.is_nan() || energy <= 0.0 {
        return Err(ConstraintError::ZeroActions {
            samples: samples.len(),
        });
    }
    Ok(opts.max_constraints.unwrap_or(n - 1).min(n - 1))
}

/// Lin et al. 2015, constant constraint (see the module docs).
///
/// # Errors
/// [`ConstraintError::Empty`], [`ConstraintError::ZeroActions`],
/// [`ConstraintError::InvalidOption`].
pub fn lin2015_constant(samples: &Samples<'_>, opts: Lin2015Options) -> Result<Lin2015Constant> {
    let max_rows = check(samples, &opts)?;
    let (n, t_len) = (samples.action_dim(), samples.len());
    let u = samples.u();
    let energy: f64 = (0..t_len)
        .map(|t| (0..n).map(|i| u[(i, t)].powi(2)).sum::<f64>())
        .sum();
    let mut rng = Pcg64Mcg::seed_from_u64(opts.seed);
    // Z: orthonormal basis of the directions left (n x d, column-major).
    let mut z: Vec<f64> = (0..n * n)
        .map(|k| f64::from(u8::from(k % (n + 1) == 0)))
        .collect();
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut errors = Vec::new();
    let mut evaluations = 0;
    let mut captured = 0.0;
    while rows.len() < max_rows {
        let d = n - rows.len();
        let mut y = vec![0.0; t_len * d];
        for t in 0..t_len {
            for c in 0..d {
                y[t * d + c] = (0..n).map(|i| z[c * n + i] * u[(i, t)]).sum();
            }
        }
        let problem = ConstantRow { y: &y, d };
        let mut best: Option<(f64, Vec<f64>)> = None;
        for _ in 0..opts.restarts {
            let start: Vec<f64> = (0..d - 1)
                .map(|_| rng.random_range(0.0..std::f64::consts::PI))
                .collect();
            let rep = levenberg_marquardt(&problem, &start, opts.lm)?;
            evaluations += rep.evaluations;
            if best.as_ref().is_none_or(|(c, _)| rep.cost < *c) {
                best = Some((rep.cost, rep.params));
            }
        }
        let Some((cost, theta)) = best else { break };
        let err = (captured + 2.0 * cost) / energy;
        if err >= opts.threshold {
            break;
        }
        captured += 2.0 * cost;
        let mut v = vec![0.0; d];
        hypersphere(&theta, &mut v, None);
        let row: Vec<f64> = (0..n)
            .map(|i| (0..d).map(|c| z[c * n + i] * v[c]).sum())
            .collect();
        z = next_basis(&z, &v, n);
        rows.push(row);
        errors.push(err);
    }
    let a = Mat::from_fn(rows.len(), n, |k, i| rows[k][i]);
    Ok(Lin2015Constant {
        a,
        errors,
        evaluations,
    })
}

/// A state-dependent constraint from [`lin2015_state_dependent`].
#[derive(Debug, Clone)]
pub struct Lin2015StateDependent {
    fields: ReceptiveFields,
    n: usize,
    /// Per row `k`: `W_k` (`(d_k - 1) x M`, row-major), `d_k = n - k`.
    weights: Vec<Vec<f64>>,
    /// Normalised error after each accepted row.
    pub errors: Vec<f64>,
    /// Residual evaluations of the fits.
    pub evaluations: usize,
    /// Whether every row's Levenberg-Marquardt run met a convergence test.
    pub converged: bool,
}

impl Lin2015StateDependent {
    /// Rows `k`.
    pub fn s(&self) -> usize {
        self.weights.len()
    }

    /// `Â(x)` (`k x n`, row-major) into `out`.
    ///
    /// # Panics
    /// When `out` is not `k·n` long or `x` not of the fields' dimension.
    pub fn constraint(&self, x: &[f64], out: &mut [f64]) {
        let n = self.n;
        assert_eq!(out.len(), self.s() * n, "constraint buffer must be k x n");
        let mut phi = vec![0.0; self.fields.len()];
        self.fields.normalised_weights(x, &mut phi);
        let mut z: Vec<f64> = (0..n * n)
            .map(|k| f64::from(u8::from(k % (n + 1) == 0)))
            .collect();
        for (k, w) in self.weights.iter().enumerate() {
            let d = n - k;
            let theta: Vec<f64> = (0..d - 1)
                .map(|j| dot(&w[j * phi.len()..(j + 1) * phi.len()], &phi))
                .collect();
            let mut v = vec![0.0; d];
            hypersphere(&theta, &mut v, None);
            for i in 0..n {
                out[k * n + i] = (0..d).map(|c| z[c * n + i] * v[c]).sum();
            }
            z = next_basis(&z, &v, n);
        }
    }

    /// `N(x) = I - Â(x)ᵀÂ(x)` (row-major `n x n`).
    pub fn projector(&self, x: &[f64]) -> Vec<f64> {
        let mut a = vec![0.0; self.s() * self.n];
        self.constraint(x, &mut a);
        let m = Mat::from_fn(self.s(), self.n, |k, i| a[k * self.n + i]);
        projector_of(&m)
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The search for one state-dependent row: `r_t = v(W φ(x_t))ᵀ y_t`, `y_t = Z(x_t)ᵀ u_t`.
struct StateRow<'a> {
    y: &'a [f64],
    phi: &'a [f64],
    d: usize,
    m: usize,
}

impl NonlinearLeastSquares for StateRow<'_> {
    fn residual_count(&self) -> usize {
        self.y.len() / self.d
    }

    fn evaluate(&self, w: &[f64], r: &mut [f64], jac: Option<&mut [f64]>) {
        let (d, m) = (self.d, self.m);
        let p = (d - 1) * m;
        let mut v = vec![0.0; d];
        let mut dv = vec![0.0; d * (d - 1)];
        let mut theta = vec![0.0; d - 1];
        let mut jac = jac;
        for (t, y) in self.y.chunks_exact(d).enumerate() {
            let phi = &self.phi[t * m..(t + 1) * m];
            for (j, th) in theta.iter_mut().enumerate() {
                *th = dot(&w[j * m..(j + 1) * m], phi);
            }
            hypersphere(&theta, &mut v, Some(&mut dv));
            r[t] = dot(&v, y);
            if let Some(jac) = jac.as_deref_mut() {
                for j in 0..d - 1 {
                    let g: f64 = (0..d).map(|i| dv[i * (d - 1) + j] * y[i]).sum();
                    for (q, f) in phi.iter().enumerate() {
                        jac[t * p + j * m + q] = g * f;
                    }
                }
            }
        }
    }
}

/// Lin et al. 2015, state-dependent constraint over `fields` (see the module docs). Each row
/// starts from `restarts` random constant angles (`W = θ₀ 1ᵀ`, exact for a constant
/// constraint), Levenberg-Marquardt refines, the best is kept.
///
/// # Errors
/// As [`lin2015_constant`]; [`ConstraintError::DimensionMismatch`] when the fields are not over
/// the state.
pub fn lin2015_state_dependent(
    samples: &Samples<'_>,
    fields: &ReceptiveFields,
    opts: Lin2015Options,
) -> Result<Lin2015StateDependent> {
    let max_rows = check(samples, &opts)?;
    if fields.dim() != samples.state_dim() {
        return Err(ConstraintError::DimensionMismatch {
            what: "receptive field dimension against the state",
            expected: samples.state_dim(),
            found: fields.dim(),
        });
    }
    let (n, t_len, m) = (samples.action_dim(), samples.len(), fields.len());
    let (x, u) = (samples.x(), samples.u());
    let mut phi = vec![0.0; t_len * m];
    let mut xt = vec![0.0; samples.state_dim()];
    for t in 0..t_len {
        for (i, v) in xt.iter_mut().enumerate() {
            *v = x[(i, t)];
        }
        fields.normalised_weights(&xt, &mut phi[t * m..(t + 1) * m]);
    }
    let energy: f64 = (0..t_len)
        .map(|t| (0..n).map(|i| u[(i, t)].powi(2)).sum::<f64>())
        .sum();
    let mut rng = Pcg64Mcg::seed_from_u64(opts.seed);
    // Per-sample bases Z(x_t), n x d column-major each.
    let eye: Vec<f64> = (0..n * n)
        .map(|k| f64::from(u8::from(k % (n + 1) == 0)))
        .collect();
    let mut z: Vec<Vec<f64>> = vec![eye; t_len];
    let mut model = Lin2015StateDependent {
        fields: fields.clone(),
        n,
        weights: Vec::new(),
        errors: Vec::new(),
        evaluations: 0,
        converged: true,
    };
    let mut captured = 0.0;
    while model.weights.len() < max_rows {
        let d = n - model.weights.len();
        let mut y = vec![0.0; t_len * d];
        for t in 0..t_len {
            for c in 0..d {
                y[t * d + c] = (0..n).map(|i| z[t][c * n + i] * u[(i, t)]).sum();
            }
        }
        let problem = StateRow {
            y: &y,
            phi: &phi,
            d,
            m,
        };
        let mut best: Option<(f64, Vec<f64>, bool)> = None;
        for _ in 0..opts.restarts {
            let mut start = vec![0.0; (d - 1) * m];
            for j in 0..d - 1 {
                let th = rng.random_range(0.0..std::f64::consts::PI);
                start[j * m..(j + 1) * m].fill(th);
            }
            let rep = levenberg_marquardt(&problem, &start, opts.lm)?;
            model.evaluations += rep.evaluations;
            if best.as_ref().is_none_or(|(c, _, _)| rep.cost < *c) {
                best = Some((rep.cost, rep.params, rep.converged));
            }
        }
        let Some((cost, w, converged)) = best else {
            break;
        };
        let err = (captured + 2.0 * cost) / energy;
        if err >= opts.threshold {
            break;
        }
        captured += 2.0 * cost;
        model.converged &= converged;
        // Update every sample's basis with its new row.
        let mut v = vec![0.0; d];
        let mut theta = vec![0.0; d - 1];
        for (t, zt) in z.iter_mut().enumerate() {
            let ph = &phi[t * m..(t + 1) * m];
            for (j, th) in theta.iter_mut().enumerate() {
                *th = dot(&w[j * m..(j + 1) * m], ph);
            }
            hypersphere(&theta, &mut v, None);
            *zt = next_basis(zt, &v, n);
        }
        model.weights.push(w);
        model.errors.push(err);
    }
    Ok(model)
}
