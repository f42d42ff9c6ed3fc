//! Robust constraint estimation (beyond the paper): iteratively reweighted closed forms.
//!
//! The closed form minimises squared residuals, so a sample's pull grows with `‖u‖²`: one
//! spike of 20 times the typical speed outweighs 400 ordinary samples, and the estimate tilts
//! until the spikes fit, which hides them from any residual test. With `b = 0` the constraint
//! `A u = 0` holds for `u` whatever its length, so the reweighting works on directions: every
//! action is scaled to unit length, and sample `i` gets the weight `ω_i` of its residual
//! `r_i = ‖Â(x_i) u_i‖ / ‖u_i‖` (the sine of its angle to the estimate's null space) under the
//! previous estimate, scaled by the robust spread `σ = 1.4826 · median(r)`:
//!
//! ```text
//! Huber:  ω = min(1, k σ / r),                 k = 1.345
//! Tukey:  ω = (1 - (r / (c σ))²)²  for r < c σ, else 0,   c = 4.685
//! ```
//!
//! Tukey's weights are started from Huber's converged estimate. Each iteration is the paper's
//! closed form (eqs 18-21) on the reweighted directions (a weight is applied by scaling the
//! action by `√ω`: the residual sums `Σ h hᵀ` are quadratic in `u`, the normalisation `Q_a`
//! does not involve `u`). The result is the last estimate on directions: going back to the
//! original lengths would hand an outlier that happens to fit the constraint (a spike along a
//! direction the constraint allows) its full pull again. On clean data it agrees with the
//! plain estimate to within the noise. Estimates with a task term
//! (`b ≠ 0`, not invariant to the action's length) are refused.

use capl_linalg::faer::Mat;

use crate::error::{ConstraintError, Result};
use crate::model::{ConstraintModel, EstimationOptions};
use crate::regressor::ConstraintRegressor;
use crate::samples::Samples;

/// The robust loss of [`fit_robust`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobustLoss {
    /// Huber's weights: large residuals are down-weighted, never removed.
    Huber,
    /// Tukey's biweight after a Huber start: residuals beyond about 4.7 σ get weight 0.
    Tukey,
}

/// Options of [`fit_robust`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustOptions {
    /// The loss.
    pub loss: RobustLoss,
    /// Most reweighting iterations per stage (default 30).
    pub iterations: usize,
    /// Stop when no weight changes by more than this (default 1e-6).
    pub tolerance: f64,
}

impl Default for RobustOptions {
    fn default() -> Self {
        Self {
            loss: RobustLoss::Tukey,
            iterations: 30,
            tolerance: 1e-6,
        }
    }
}

/// What the reweighting did.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustReport {
    /// Closed-form fits made (the plain one included).
    pub fits: usize,
    /// The robust spread `σ` of the residual directions (sines) at the end.
    pub scale: f64,
    /// Samples with weight below 0.5 at the end (the outliers), per demonstration.
    pub down_weighted: Vec<usize>,
    /// The final weights, per demonstration.
    pub weights: Vec<Vec<f64>>,
}

const HUBER_K: f64 = 1.345;
const TUKEY_C: f64 = 4.685;

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Residual norms of every sample under `model`.
fn residuals<R: ConstraintRegressor>(
    model: &ConstraintModel<R>,
    demos: &[Samples<'_>],
) -> Result<Vec<Vec<f64>>> {
    let mut ws = model.workspace();
    demos
        .iter()
        .map(|d| {
            let (nx, nu) = (d.state_dim(), d.action_dim());
            let (mut x, mut u) = (vec![0.0; nx], vec![0.0; nu]);
            (0..d.len())
                .map(|k| {
                    for i in 0..nx {
                        x[i] = d.x()[(i, k)];
                    }
                    for i in 0..nu {
                        u[i] = d.u()[(i, k)];
                    }
                    let norm = u.iter().map(|v| v * v).sum::<f64>().sqrt();
                    if norm == 0.0 {
                        return Ok(f64::INFINITY);
                    }
                    model.evaluate(&mut ws, &x)?;
                    Ok(ws.residual_sq(&u).sqrt() / norm)
                })
                .collect()
        })
        .collect()
}

fn weights(loss: RobustLoss, r: &[Vec<f64>], scale: f64) -> Vec<Vec<f64>> {
    r.iter()
        .map(|d| {
            d.iter()
                .map(|&ri| match loss {
                    RobustLoss::Huber => {
                        if ri <= HUBER_K * scale {
                            1.0
                        } else {
                            HUBER_K * scale / ri
                        }
                    }
                    RobustLoss::Tukey => {
                        let z = ri / (TUKEY_C * scale);
                        if z < 1.0 { (1.0 - z * z).powi(2) } else { 0.0 }
                    }
                })
                .collect()
        })
        .collect()
}

/// Learns one constraint common to `demos` as [`ConstraintModel::fit`] does, robustly: the
/// closed form is repeated on samples reweighted by their residuals (see the module docs)
/// until the weights settle. The result is a closed form on the final weights.
///
/// # Errors
/// As [`ConstraintModel::fit`]; [`ConstraintError::InvalidOption`] for an estimate with a
/// task term (`b ≠ 0`), zero iterations or a bad tolerance.
pub fn fit_robust<R: ConstraintRegressor + Clone>(
    regressor: R,
    demos: &[Samples<'_>],
    opts: EstimationOptions,
    robust: RobustOptions,
) -> Result<(ConstraintModel<R>, RobustReport)> {
    if robust.iterations == 0 || !(robust.tolerance.is_finite() && robust.tolerance > 0.0) {
        return Err(ConstraintError::InvalidOption {
            name: "robust iterations / tolerance",
            value: robust.iterations as f64,
            hint: "at least one iteration and a positive tolerance",
        });
    }
    let plain = ConstraintModel::fit(regressor.clone(), demos, opts)?;
    if plain.w_b().ncols() > 0 {
        return Err(ConstraintError::InvalidOption {
            name: "robust estimation with a task term",
            value: plain.w_b().ncols() as f64,
            hint: "robust estimation reweights b = 0 estimates only: learn without the task term",
        });
    }
    // The closed form on the weighted directions `√ω_i u_i / ‖u_i‖`.
    let refit = |w: &[Vec<f64>]| -> Result<ConstraintModel<R>> {
        let scaled: Vec<Mat<f64>> = demos
            .iter()
            .zip(w)
            .map(|(d, wd)| {
                let norms: Vec<f64> = (0..d.len())
                    .map(|k| {
                        (0..d.action_dim())
                            .map(|i| d.u()[(i, k)].powi(2))
                            .sum::<f64>()
                            .sqrt()
                    })
                    .collect();
                Mat::from_fn(d.action_dim(), d.len(), |i, k| {
                    let f = if norms[k] > 0.0 { 1.0 / norms[k] } else { 0.0 };
                    wd[k].sqrt() * f * d.u()[(i, k)]
                })
            })
            .collect();
        let views: Vec<Samples<'_>> = demos
            .iter()
            .zip(&scaled)
            .map(|(d, u)| Samples::new(d.x(), u.as_ref()))
            .collect::<Result<_>>()?;
        ConstraintModel::fit(regressor.clone(), &views, opts)
    };
    let mut w: Vec<Vec<f64>> = demos.iter().map(|d| vec![1.0; d.len()]).collect();
    let mut model = refit(&w)?;
    let mut fits = 2;
    let mut scale = 0.0;
    let stages: &[RobustLoss] = match robust.loss {
        RobustLoss::Huber => &[RobustLoss::Huber],
        RobustLoss::Tukey => &[RobustLoss::Huber, RobustLoss::Tukey],
    };
    for &loss in stages {
        for _ in 0..robust.iterations {
            let r = residuals(&model, demos)?;
            let mut all: Vec<f64> = r
                .iter()
                .flatten()
                .copied()
                .filter(|v| v.is_finite())
                .collect();
            scale = 1.4826 * median(&mut all);
            if !(scale.is_finite() && scale > 0.0) {
                // Every residual zero: the estimate is exact.
                break;
            }
            let next = weights(loss, &r, scale);
            let change = next
                .iter()
                .flatten()
                .zip(w.iter().flatten())
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            w = next;
            model = refit(&w)?;
            fits += 1;
            if change <= robust.tolerance {
                break;
            }
        }
    }
    let down_weighted = w
        .iter()
        .map(|d| d.iter().filter(|&&v| v < 0.5).count())
        .collect();
    Ok((
        model,
        RobustReport {
            fits,
            scale,
            down_weighted,
            weights: w,
        },
    ))
}
