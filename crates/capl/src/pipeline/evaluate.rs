//! A model file against held-out data (the step behind `capl evaluate`), and what a learnt
//! constraint stands for on the robot.

use capl_constraint::{ConstraintModel, ConstraintRegressor, EstimationOptions, fit_local};
use capl_kinematics::SerialChain;
use capl_linalg::faer::Mat;
use capl_policy::{
    AnyRegressor, DemoCosts, LearnedPolicy, LoadedPolicy, Policy, ProjectedSamples, ncpe, nppe,
    nupe,
};
use rayon::prelude::*;

use super::learn::{demo_costs, kmeans_fields, step};
use super::samples::DemoMats;
use crate::error::Result;

/// A model file's scores on one held-out demonstration (see [`evaluate`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// `J`, `J1`, `J2` under the constraint of the [`ConstraintSource`].
    pub costs: DemoCosts,
    /// NCPE of the policy projected by that constraint.
    pub ncpe: f64,
    /// NUPE against the reference policy, when one was given.
    pub nupe: Option<f64>,
    /// NPPE against the reference policy, when one was given.
    pub nppe: Option<f64>,
}

/// Which constraint [`evaluate`] scores the policy under.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConstraintSource {
    /// The model's own learnt constraint, on every held-out demonstration: scores the
    /// constraint and the policy together (right when the held-out data share the training
    /// constraint, e.g. a constant joint-space constraint).
    Trained,
    /// Each held-out demonstration's constraint learnt from its own data with the model's
    /// regressors and `s`, as the paper does for other surfaces: scores the policy alone.
    Refit,
}

impl ConstraintSource {
    /// The default for a model: [`Trained`](Self::Trained) for a constant constraint,
    /// [`Refit`](Self::Refit) for surface constraints (each held-out table is another surface).
    pub fn default_for(model: &LearnedPolicy) -> Self {
        match model.constraint.regressor {
            capl_policy::RegressorSpec::Constant { .. } => Self::Trained,
            capl_policy::RegressorSpec::PlanarSurface { .. } => Self::Refit,
        }
    }

    /// `"trained"` or `"refit"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Trained => "trained",
            Self::Refit => "refit",
        }
    }
}

/// Scores `model` on held-out demonstrations under the constraint `source` says (the model's
/// own, or each demonstration's refit with the model's regressors and constraint count: the
/// constraint is a property of the new data, the policy is what generalises), then `J`,
/// `J1`, `J2` (eqs 11-14) and NCPE follow. NUPE and NPPE need the true policy, which
/// recorded data do not carry: they are given against `reference` (e.g. the model a
/// simulation was generated with, or a previous model), and `None` without one.
///
/// # Errors
/// [`PipelineError::Step`](crate::PipelineError::Step) naming the demonstration: a robot mismatch, too few samples, or
/// a reference of another robot.
pub fn evaluate(
    model: &LearnedPolicy,
    reference: Option<&LearnedPolicy>,
    chain: &SerialChain,
    demos: &[DemoMats<'_>],
    source: ConstraintSource,
) -> Result<Vec<Evaluation>> {
    let constraint = model.constraint_model(chain)?;
    let s = model.constraint.w_a.len();
    let policy = model.policy(chain)?;
    let reference = reference.map(|r| r.policy(chain)).transpose()?;
    demos
        .par_iter()
        .map(|d| {
            step(&format!("evaluating on '{}'", d.name), || match source {
                ConstraintSource::Trained => score(d, &constraint, &policy, reference.as_ref()),
                ConstraintSource::Refit => {
                    let samples = d.samples();
                    let opts = EstimationOptions::with_constraints(s);
                    match constraint.regressor() {
                        // A position-dependent constraint: refit over as many fields, placed
                        // on the held-out data.
                        capl_policy::AnyRegressor::LocallyWeighted(lw) => {
                            let fields =
                                kmeans_fields(std::slice::from_ref(d), lw.fields().len(), 1)?;
                            let c = fit_local(lw.base().clone(), fields, &[samples], opts)?;
                            score(d, &c.model, &policy, reference.as_ref())
                        }
                        r => {
                            let c = ConstraintModel::fit(r.clone(), &[samples], opts)?;
                            score(d, &c, &policy, reference.as_ref())
                        }
                    }
                }
            })
        })
        .collect()
}

/// NCPE (see [`capl_policy::ncpe`]) of `policy` on the demonstration `d` under the
/// constraint `c` (for a planar-task policy, `π` is evaluated under `c`).
///
/// # Errors
/// Evaluation errors.
pub fn ncpe_under<R: ConstraintRegressor>(
    d: &DemoMats<'_>,
    c: &ConstraintModel<R>,
    policy: &LoadedPolicy,
) -> Result<f64> {
    let projected = ProjectedSamples::from_constraint(c, &d.samples())?;
    Ok(ncpe(&projected, &values(d, &policy.under(c)?)?)?)
}

/// Values `π(q)` of `p` at every sample of `d`.
fn values<P: Policy>(d: &DemoMats<'_>, p: &P) -> Result<Vec<f64>> {
    let (n, t) = (d.q().nrows(), d.q().ncols());
    let mut ws = p.workspace();
    let (mut x, mut out) = (vec![0.0; n], vec![0.0; n]);
    let mut all = Vec::with_capacity(n * t);
    for k in 0..t {
        for (i, v) in x.iter_mut().enumerate() {
            *v = d.q()[(i, k)];
        }
        p.evaluate(&mut ws, &x, &mut out)?;
        all.extend_from_slice(&out);
    }
    Ok(all)
}

fn score<R: ConstraintRegressor>(
    d: &DemoMats<'_>,
    c: &ConstraintModel<R>,
    policy: &LoadedPolicy,
    reference: Option<&LoadedPolicy>,
) -> Result<Evaluation> {
    let pi = policy.under(c)?;
    let costs = demo_costs(d, c, &pi)?;
    let projected = ProjectedSamples::from_constraint(c, &d.samples())?;
    let pi_hat = values(d, &pi)?;
    let ncpe = ncpe(&projected, &pi_hat)?;
    let (nupe, nppe) = match reference {
        Some(r) => {
            let pi_true = values(d, &r.under(c)?)?;
            (
                Some(nupe(&pi_true, &pi_hat, d.q().nrows())?),
                Some(nppe(&projected, &pi_true, &pi_hat)?),
            )
        }
        None => (None, None),
    };
    Ok(Evaluation {
        costs,
        ncpe,
        nupe,
        nppe,
    })
}

/// The surface normal a learnt planar-surface constraint stands for at state `x` (joint
/// positions): the direction in which the constraint lets the tool point move least, i.e.
/// the eigenvector of the smallest eigenvalue of `J_p N(x) J_pᵀ` (`J_p` the tool point's
/// Jacobian, the first three rows of `J_T`, eq 29; `N` eq 2). Unit length, sign arbitrary.
/// Invariant to how the constraint's rows are combined, and right on curved surfaces, where
/// following the surface makes the rows mix the tool's position and axis rates. `None` for a
/// constraint of other regressors, or a state it cannot be evaluated at.
pub fn surface_normal(model: &ConstraintModel<AnyRegressor>, x: &[f64]) -> Option<[f64; 3]> {
    let base = match model.regressor() {
        AnyRegressor::PlanarSurface(_) => model.regressor(),
        AnyRegressor::LocallyWeighted(lw)
            if matches!(lw.base(), AnyRegressor::PlanarSurface(_)) =>
        {
            lw.base()
        }
        _ => return None,
    };
    let n = base.action_dim();
    let mut ws = model.workspace();
    model.evaluate(&mut ws, x).ok()?;
    let mut proj = vec![0.0; n * n];
    ws.null_space_projector(&mut proj);
    let mut phi_a = Mat::<f64>::zeros(base.w_a(), n);
    let mut phi_b = vec![0.0; base.w_b()];
    base.evaluate(&mut base.workspace(), x, phi_a.as_mut(), &mut phi_b)
        .ok()?;
    let mut m = capl_kinematics::nalgebra::Matrix3::zeros();
    for i in 0..3 {
        for k in 0..3 {
            let mut v = 0.0;
            for a in 0..n {
                for b in 0..n {
                    v += phi_a[(i, a)] * proj[a * n + b] * phi_a[(k, b)];
                }
            }
            m[(i, k)] = v;
        }
    }
    let e = m.symmetric_eigen();
    let (k, low) = e
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    if !low.is_finite() || e.eigenvalues.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let v = e.eigenvectors.column(k);
    Some([v[0], v[1], v[2]])
}
