//! Costs of the paper (eqs 11, 13, 14) and the normalised errors the field reports (Towell et
//! al. 2010, Lin et al. 2015).

use capl_constraint::{ConstraintModel, ConstraintRegressor, ConstraintWorkspace, Samples};

use crate::error::{PolicyError, Result};
use crate::policy::Policy;
use crate::projected::ProjectedSamples;

/// Mean costs over a dataset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Costs {
    /// `J` (eq 11): `mean ‖u - A⁺ b - N π‖²`.
    pub j: f64,
    /// `J1` (eq 13): `mean ‖Â u - b̂‖²` with Note 1's orthonormal rows.
    pub j1: f64,
    /// `J2` (eq 14): `mean ‖N (u - π)‖²`.
    pub j2: f64,
}

/// `J`, `J1`, `J2` of a learnt constraint and policy on `samples`. With orthonormal rows
/// (which the constraint's evaluation uses) Lemma 1 gives `J = J1 + J2` sample by sample.
///
/// # Errors
/// [`PolicyError::Empty`], a dimension mismatch, or an evaluation error.
pub fn costs<R: ConstraintRegressor, P: Policy>(
    constraint: &ConstraintModel<R>,
    policy: &P,
    samples: &Samples<'_>,
) -> Result<Costs> {
    let (d, n, t) = (samples.state_dim(), samples.action_dim(), samples.len());
    if t == 0 {
        return Err(PolicyError::Empty { what: "costs" });
    }
    let mut cws = constraint.workspace();
    let mut pws = policy.workspace();
    let mut acc = CostSums::new(d, n);
    for k in 0..t {
        acc.load(samples, k);
        constraint.evaluate(&mut cws, &acc.x)?;
        policy.evaluate(&mut pws, &acc.x, &mut acc.pi)?;
        acc.add(&cws);
    }
    Ok(acc.costs(t))
}

/// The sums behind [`costs`], sample by sample, with the per-sample buffers: a policy that
/// evaluates the constraint itself on the way (the planar-task policy) adds its samples with
/// the constraint's buffers it already has.
pub(crate) struct CostSums {
    pub(crate) x: Vec<f64>,
    pub(crate) u: Vec<f64>,
    pub(crate) pi: Vec<f64>,
    task: Vec<f64>,
    np: Vec<f64>,
    j: f64,
    j1: f64,
    j2: f64,
}

impl CostSums {
    pub(crate) fn new(d: usize, n: usize) -> Self {
        Self {
            x: vec![0.0; d],
            u: vec![0.0; n],
            pi: vec![0.0; n],
            task: vec![0.0; n],
            np: vec![0.0; n * n],
            j: 0.0,
            j1: 0.0,
            j2: 0.0,
        }
    }

    /// Sample `k`'s state and action into `x` and `u`.
    pub(crate) fn load(&mut self, samples: &Samples<'_>, k: usize) {
        for (i, x) in self.x.iter_mut().enumerate() {
            *x = samples.x()[(i, k)];
        }
        for (i, u) in self.u.iter_mut().enumerate() {
            *u = samples.u()[(i, k)];
        }
    }

    /// Adds the loaded sample, `pi` holding `π(x)` and `cws` the constraint at `x`.
    pub(crate) fn add<W>(&mut self, cws: &ConstraintWorkspace<W>) {
        let n = self.u.len();
        let (u, pi, np, task) = (&self.u, &self.pi, &mut self.np, &mut self.task);
        cws.null_space_projector(np);
        cws.task_action(task);
        self.j1 += cws.residual_sq(u);
        for i in 0..n {
            let (mut npi, mut ndiff) = (0.0, 0.0);
            for c in 0..n {
                npi += np[i * n + c] * pi[c];
                ndiff += np[i * n + c] * (u[c] - pi[c]);
            }
            self.j += (u[i] - task[i] - npi).powi(2);
            self.j2 += ndiff * ndiff;
        }
    }

    /// The means over `t` samples.
    pub(crate) fn costs(&self, t: usize) -> Costs {
        let tf = t as f64;
        Costs {
            j: self.j / tf,
            j1: self.j1 / tf,
            j2: self.j2 / tf,
        }
    }
}

/// Sum over components of the variance of `v` (`n x T`, sample-major).
fn total_variance(v: &[f64], n: usize) -> f64 {
    let t = v.len() / n.max(1);
    (0..n)
        .map(|i| {
            let mean = (0..t).map(|k| v[k * n + i]).sum::<f64>() / t as f64;
            (0..t).map(|k| (v[k * n + i] - mean).powi(2)).sum::<f64>() / t as f64
        })
        .sum()
}

/// `err / (t · variance)`, refusing a zero reference variance (a constant reference has no scale
/// to normalise by) instead of returning NaN or infinity.
fn normalised(what: &'static str, err: f64, t: usize, variance: f64) -> Result<f64> {
    if variance > 0.0 && variance.is_finite() {
        Ok(err / (t as f64 * variance))
    } else {
        Err(PolicyError::InvalidOption {
            name: what,
            value: variance,
            hint: "the reference has no variance to normalise by: report the unnormalised error",
        })
    }
}

fn check_same(what: &'static str, a: &[f64], b: &[f64]) -> Result<()> {
    if a.len() != b.len() || a.is_empty() {
        return Err(PolicyError::DimensionMismatch {
            what,
            expected: a.len(),
            found: b.len(),
        });
    }
    Ok(())
}

/// NUPE, normalised unconstrained policy error: `Σ_i ‖π_i - π̂_i‖² / (T σ²_π)` with `σ²_π` the
/// total variance of the true policy values `pi_true` (`n x T`, sample-major). 0 is perfect,
/// 1 is as bad as predicting the mean.
///
/// # Errors
/// [`PolicyError::DimensionMismatch`] for unequal or empty inputs,
/// [`PolicyError::InvalidOption`] when the reference has zero variance.
pub fn nupe(pi_true: &[f64], pi_hat: &[f64], n: usize) -> Result<f64> {
    check_same("NUPE inputs", pi_true, pi_hat)?;
    let t = pi_true.len() / n.max(1);
    let err: f64 = pi_true
        .iter()
        .zip(pi_hat)
        .map(|(a, b)| (a - b).powi(2))
        .sum();
    normalised(
        "NUPE reference variance",
        err,
        t,
        total_variance(pi_true, n),
    )
}

/// NPPE, normalised projected policy error: `Σ_i ‖N_i π_i - N_i π̂_i‖² / (T σ²_{Nπ})`, the
/// error of the policy where the constraints let it act, normalised by the total variance of
/// the true null-space actions `N_i π_i`.
///
/// # Errors
/// [`PolicyError::DimensionMismatch`] for unequal or empty inputs,
/// [`PolicyError::InvalidOption`] when the reference has zero variance.
pub fn nppe(data: &ProjectedSamples, pi_true: &[f64], pi_hat: &[f64]) -> Result<f64> {
    check_same("NPPE inputs", pi_true, pi_hat)?;
    let n = data.action_dim();
    if pi_true.len() != n * data.len() {
        return Err(PolicyError::DimensionMismatch {
            what: "NPPE policy values against the samples",
            expected: n * data.len(),
            found: pi_true.len(),
        });
    }
    let mut ns_true = vec![0.0; pi_true.len()];
    let mut err = 0.0;
    for k in 0..data.len() {
        let np = data.projector(k);
        for i in 0..n {
            let (mut a, mut b) = (0.0, 0.0);
            for c in 0..n {
                a += np[i * n + c] * pi_true[k * n + c];
                b += np[i * n + c] * pi_hat[k * n + c];
            }
            ns_true[k * n + i] = a;
            err += (a - b).powi(2);
        }
    }
    normalised(
        "NPPE reference variance",
        err,
        data.len(),
        total_variance(&ns_true, n),
    )
}

/// NCPE, normalised constrained policy error: `Σ_i ‖u_i - N_i π̂_i‖² / (T σ²_u)`, how well the
/// projected policy reproduces the observed actions (for `b = 0` data, where `u = N π`).
///
/// # Errors
/// [`PolicyError::DimensionMismatch`] for unequal or empty inputs,
/// [`PolicyError::InvalidOption`] when the reference has zero variance.
pub fn ncpe(data: &ProjectedSamples, pi_hat: &[f64]) -> Result<f64> {
    let n = data.action_dim();
    if pi_hat.len() != n * data.len() || pi_hat.is_empty() {
        return Err(PolicyError::DimensionMismatch {
            what: "NCPE policy values against the samples",
            expected: n * data.len(),
            found: pi_hat.len(),
        });
    }
    let mut u = Vec::with_capacity(n * data.len());
    let mut err = 0.0;
    for k in 0..data.len() {
        let np = data.projector(k);
        let uk = data.u(k);
        u.extend_from_slice(uk);
        for i in 0..n {
            let b: f64 = (0..n).map(|c| np[i * n + c] * pi_hat[k * n + c]).sum();
            err += (uk[i] - b).powi(2);
        }
    }
    normalised(
        "NCPE reference variance",
        err,
        data.len(),
        total_variance(&u, n),
    )
}
