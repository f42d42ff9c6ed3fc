//! capl's closed form against the earlier methods on the 2-D comparison protocol
//! ([`Protocol2d`](crate::Protocol2d)): every method on one train/test split, with its errors and
//! times. `cargo xtask compare` sweeps SNR and training size over many datasets.
//!
//! Methods (constraints per trajectory, one policy over all training trajectories, the same
//! [`RbfFeatures`] for every policy):
//!
//! | name | constraint | policy |
//! |---|---|---|
//! | `capl` | closed form (§3.2: scaled SVD for `b = 0`, GEVP with a task), `s = 1` | `J2` least squares (eq 24) |
//! | `lin2015-constant` | Lin 2015, hyperspherical search, greedy rows | `J2` least squares with its `N̂` |
//! | `lin2015-state` | Lin 2015, `θ(x) = W φ(x)`, Levenberg-Marquardt | `J2` least squares with its `N̂(x)` |
//! | `howard2009` | none | Howard 2009 (`r̂ r̂ᵀ` of the actions) |
//! | `towell2010` | none (Towell 2010 null-space components per trajectory) | Howard 2009 on the components |
//! | `dpl` | none | direct policy learning on `u` (eq 6) |
//!
//! Errors, on the held-out trajectories with their true `N` and `π`: NUPE
//! ([`capl_policy::nupe`]) and NCPE, the constrained policy error `Σ ‖N π - N π̂‖²` normalised by
//! the variance of `N π` ([`capl_policy::nppe`] with the true projectors); with a task, the
//! task-part error `Σ ‖A⁺b - (A⁺b)^‖² / Σ ‖A⁺b‖²` on the training trajectories (capl: the
//! learnt `b(x)`; Lin: `N̂` implies `ÂᵀÂ u`; Towell: `u - û_ns`).

use std::time::Instant;

use capl_constraint::{Constant, ConstraintModel, EstimationOptions, ReceptiveFields, Samples};
use capl_linalg::faer::Mat;
use capl_policy::{FitOptions, LinearPolicy, ProjectedSamples, nppe, nupe};

use crate::error::{BaselineError, Result};
use crate::lin2015::{Lin2015Options, lin2015_constant, lin2015_state_dependent};
use crate::nls::LmOptions;
use crate::policies::{fit_howard2009, towell2010};
use crate::protocol::Trajectory2d;
use capl_policy::RbfFeatures;

/// A method of the comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// capl's closed form (§3.2) and the `J2` policy fit (eq 24).
    Capl,
    /// Lin 2015, constant constraint (hyperspherical search).
    Lin2015Constant,
    /// Lin 2015, state-dependent constraint (Levenberg-Marquardt).
    Lin2015State,
    /// Howard 2009.
    Howard2009,
    /// Towell 2010.
    Towell2010,
    /// Direct policy learning on `u` (eq 6).
    Dpl,
}

impl Method {
    /// Every method, in report order.
    pub const ALL: [Method; 6] = [
        Self::Capl,
        Self::Lin2015Constant,
        Self::Lin2015State,
        Self::Howard2009,
        Self::Towell2010,
        Self::Dpl,
    ];

    /// The name in reports and `compare.json`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Capl => "capl",
            Self::Lin2015Constant => "lin2015-constant",
            Self::Lin2015State => "lin2015-state",
            Self::Howard2009 => "howard2009",
            Self::Towell2010 => "towell2010",
            Self::Dpl => "dpl",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Settings shared by every method.
#[derive(Debug, Clone)]
pub struct CompareConfig {
    /// Policy features (and Lin 2015's state features).
    pub fields: ReceptiveFields,
    /// Options of both Lin 2015 estimators.
    pub lin: Lin2015Options,
    /// Levenberg-Marquardt options of Towell 2010.
    pub towell_lm: LmOptions,
    /// Ridge of every policy fit.
    pub ridge: f64,
}

impl CompareConfig {
    /// The protocol's features: 16 normalised Gaussians centred on `{±0.25, ±0.75}²`, variance
    /// `1` per axis. The protocol fixes the centres, not the width; it was chosen by the error
    /// of the fit with the *true* projectors at 50 dB (the model's floor), measured on one
    /// dataset: NUPE 0.24 at variance 0.1, 1.7e-2 at 0.5, 3.1e-3 at 1, 3.8e-4 at 2 — wide,
    /// overlapping normalised Gaussians approximate the cubic field well, narrow ones do not.
    ///
    /// # Errors
    /// Never for these constants.
    pub fn protocol() -> Result<Self> {
        let grid = [-0.75, -0.25, 0.25, 0.75];
        let centres: Vec<Vec<f64>> = grid
            .iter()
            .flat_map(|&a| grid.map(|b| vec![a, b]))
            .collect();
        Ok(Self {
            fields: ReceptiveFields::new(&centres, &vec![vec![1.0, 1.0]; 16])?,
            // In 2-D one constraint leaves the normalised error at the noise fraction of the
            // trajectory, none leaves 1: 0.5 separates them. Lin's usual 0.1 refuses the true
            // constraint on the slow trajectories near the origin, whose own SNR is far below
            // the dataset's (measured at 20 dB).
            lin: Lin2015Options {
                threshold: 0.5,
                ..Lin2015Options::default()
            },
            // A budget of 20 (p + 1) evaluations: the per-trajectory problems often do not
            // converge, and 100 (p + 1) made one dataset take 20-40 s.
            towell_lm: LmOptions {
                patience: 20,
                ..LmOptions::default()
            },
            ridge: 1e-8,
        })
    }
}

/// One method's result on one split.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodScore {
    /// The method.
    pub method: Method,
    /// NUPE on the test trajectories.
    pub nupe: f64,
    /// NCPE on the test trajectories (true projectors).
    pub ncpe: f64,
    /// Task-part error on the training trajectories (with a task; `None` for methods
    /// without a split).
    pub b_error: Option<f64>,
    /// Seconds estimating constraints (or null-space components).
    pub constraint_s: f64,
    /// Seconds fitting the policy.
    pub policy_s: f64,
}

struct Mats {
    x: Mat<f64>,
    u: Mat<f64>,
}

fn mats(t: &Trajectory2d) -> Mats {
    Mats {
        x: Mat::from_fn(2, t.x.len(), |i, k| t.x[k][i]),
        u: Mat::from_fn(2, t.u.len(), |i, k| t.u[k][i]),
    }
}

fn step(what: &str, e: impl Into<BaselineError>) -> BaselineError {
    BaselineError::Step {
        step: what.to_owned(),
        source: Box::new(e.into()),
    }
}

/// The true task parts `A⁺b` of every training sample.
fn true_task(train: &[Trajectory2d]) -> Vec<[f64; 2]> {
    train
        .iter()
        .flat_map(|t| t.x.iter().map(move |_| [t.a[0] * t.b, t.a[1] * t.b]))
        .collect()
}

fn task_error(truth: &[[f64; 2]], est: &[[f64; 2]]) -> f64 {
    let num: f64 = truth
        .iter()
        .zip(est)
        .map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2))
        .sum();
    let den: f64 = truth.iter().map(|a| a[0] * a[0] + a[1] * a[1]).sum();
    num / den.max(f64::MIN_POSITIVE)
}

/// `ÂᵀÂ u` for a projector `N̂` (row-major 2 x 2): `u - N̂ u`.
fn complement_part(n: &[f64], u: [f64; 2]) -> [f64; 2] {
    [
        u[0] - n[0] * u[0] - n[1] * u[1],
        u[1] - n[2] * u[0] - n[3] * u[1],
    ]
}

/// NUPE and NCPE of `policy` on the test trajectories.
fn errors(policy: &LinearPolicy<RbfFeatures>, test: &[Trajectory2d]) -> Result<(f64, f64)> {
    let mut ws = policy.workspace();
    let (mut pi_true, mut pi_hat, mut nproj) = (Vec::new(), Vec::new(), Vec::new());
    let (mut xs, mut us) = (Vec::new(), Vec::new());
    let mut out = [0.0; 2];
    for t in test {
        let n = t.projector();
        for (x, p) in t.x.iter().zip(&t.pi) {
            policy
                .evaluate(&mut ws, x, &mut out)
                .map_err(|e| step("evaluating a policy", e))?;
            pi_hat.extend_from_slice(&out);
            pi_true.extend_from_slice(p);
            nproj.extend_from_slice(&n);
            xs.extend_from_slice(x);
            us.extend_from_slice(p);
        }
    }
    let t = xs.len() / 2;
    let x = Mat::from_fn(2, t, |i, k| xs[2 * k + i]);
    let u = Mat::from_fn(2, t, |i, k| us[2 * k + i]);
    let samples = Samples::new(x.as_ref(), u.as_ref())?;
    let data = ProjectedSamples::with_projectors(&samples, nproj)?;
    Ok((nupe(&pi_true, &pi_hat, 2)?, nppe(&data, &pi_true, &pi_hat)?))
}

/// Every method of [`Method::ALL`] trained on `train` and scored on `test`.
///
/// # Errors
/// [`BaselineError::Step`] naming the method, for a failure that is not the method's normal
/// behaviour (empty data, non-finite values); a method that finds no constraint is scored as
/// it is (with `N̂ = I`).
pub fn compare_methods(
    train: &[Trajectory2d],
    test: &[Trajectory2d],
    with_task: bool,
    cfg: &CompareConfig,
) -> Result<Vec<MethodScore>> {
    let tm: Vec<Mats> = train.iter().map(mats).collect();
    let samples: Vec<Samples<'_>> = tm
        .iter()
        .map(|m| Samples::new(m.x.as_ref(), m.u.as_ref()))
        .collect::<std::result::Result<_, _>>()?;
    let features = RbfFeatures::new(cfg.fields.clone(), 2);
    let fit = FitOptions {
        ridge: cfg.ridge,
        ..FitOptions::default()
    };
    let truth = true_task(train);
    let mut scores = Vec::with_capacity(Method::ALL.len());

    // capl: closed form per trajectory, then J2.
    let clock = Instant::now();
    let models: Vec<ConstraintModel<Constant>> = samples
        .iter()
        .map(|s| {
            let reg = if with_task {
                Constant::with_constant_task(2)
            } else {
                Constant::new(2)
            };
            ConstraintModel::fit(reg, &[*s], EstimationOptions::with_constraints(1))
        })
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| step("capl constraints", e))?;
    let constraint_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let projected: Vec<ProjectedSamples> = models
        .iter()
        .zip(&samples)
        .map(|(m, s)| ProjectedSamples::from_constraint(m, s))
        .collect::<std::result::Result<_, _>>()?;
    let policy =
        LinearPolicy::fit(features.clone(), &projected, fit).map_err(|e| step("capl policy", e))?;
    let policy_s = clock.elapsed().as_secs_f64();
    let b_error = if with_task {
        let mut est = Vec::with_capacity(truth.len());
        let mut task = [0.0; 2];
        for (m, t) in models.iter().zip(train) {
            let mut ws = m.workspace();
            for x in &t.x {
                m.evaluate(&mut ws, x)?;
                ws.task_action(&mut task);
                est.push(task);
            }
        }
        Some(task_error(&truth, &est))
    } else {
        None
    };
    let (e_u, e_c) = errors(&policy, test)?;
    scores.push(MethodScore {
        method: Method::Capl,
        nupe: e_u,
        ncpe: e_c,
        b_error,
        constraint_s,
        policy_s,
    });

    // Lin 2015, constant and state-dependent: N̂ per sample, then J2.
    for (method, state) in [
        (Method::Lin2015Constant, false),
        (Method::Lin2015State, true),
    ] {
        let clock = Instant::now();
        let mut nproj_all: Vec<Vec<f64>> = Vec::with_capacity(samples.len());
        for s in &samples {
            let n = if state {
                let est = lin2015_state_dependent(s, &cfg.fields, cfg.lin)
                    .map_err(|e| step("Lin 2015 state-dependent", e))?;
                let mut all = Vec::with_capacity(4 * s.len());
                let mut x = [0.0; 2];
                for t in 0..s.len() {
                    x[0] = s.x()[(0, t)];
                    x[1] = s.x()[(1, t)];
                    all.extend(est.projector(&x));
                }
                all
            } else {
                let est = lin2015_constant(s, cfg.lin).map_err(|e| step("Lin 2015 constant", e))?;
                est.projector().repeat(s.len())
            };
            nproj_all.push(n);
        }
        let constraint_s = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let projected: Vec<ProjectedSamples> = samples
            .iter()
            .zip(&nproj_all)
            .map(|(s, n)| ProjectedSamples::with_projectors(s, n.clone()))
            .collect::<std::result::Result<_, _>>()?;
        let policy = LinearPolicy::fit(features.clone(), &projected, fit)
            .map_err(|e| step("Lin 2015 policy", e))?;
        let policy_s = clock.elapsed().as_secs_f64();
        let b_error = with_task.then(|| {
            let est: Vec<[f64; 2]> = train
                .iter()
                .zip(&nproj_all)
                .flat_map(|(t, n)| {
                    t.u.iter()
                        .enumerate()
                        .map(move |(k, u)| complement_part(&n[4 * k..4 * k + 4], *u))
                })
                .collect();
            task_error(&truth, &est)
        });
        let (e_u, e_c) = errors(&policy, test)?;
        scores.push(MethodScore {
            method,
            nupe: e_u,
            ncpe: e_c,
            b_error,
            constraint_s,
            policy_s,
        });
    }

    // Howard 2009 on the actions.
    let clock = Instant::now();
    let policy =
        fit_howard2009(features.clone(), &samples, fit).map_err(|e| step("Howard 2009", e))?;
    let policy_s = clock.elapsed().as_secs_f64();
    let (e_u, e_c) = errors(&policy, test)?;
    scores.push(MethodScore {
        method: Method::Howard2009,
        nupe: e_u,
        ncpe: e_c,
        b_error: None,
        constraint_s: 0.0,
        policy_s,
    });

    // Towell 2010 per trajectory, then Howard 2009 on the components.
    let clock = Instant::now();
    let mut ns_mats = Vec::with_capacity(samples.len());
    let mut ns_task = Vec::with_capacity(truth.len());
    for (s, t) in samples.iter().zip(train) {
        let est = towell2010(features.clone(), &[*s], fit, cfg.towell_lm)
            .map_err(|e| step("Towell 2010", e))?;
        let mut ws = est.model.workspace();
        let mut v = [0.0; 2];
        let mut ns = Mat::zeros(2, s.len());
        for (k, (x, u)) in t.x.iter().zip(&t.u).enumerate() {
            est.model
                .evaluate(&mut ws, x, &mut v)
                .map_err(|e| step("Towell 2010", e))?;
            ns[(0, k)] = v[0];
            ns[(1, k)] = v[1];
            ns_task.push([u[0] - v[0], u[1] - v[1]]);
        }
        ns_mats.push(ns);
    }
    let constraint_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let ns_samples: Vec<Samples<'_>> = tm
        .iter()
        .zip(&ns_mats)
        .map(|(m, ns)| Samples::new(m.x.as_ref(), ns.as_ref()))
        .collect::<std::result::Result<_, _>>()?;
    let policy = fit_howard2009(features.clone(), &ns_samples, fit)
        .map_err(|e| step("Towell 2010 policy", e))?;
    let policy_s = clock.elapsed().as_secs_f64();
    let (e_u, e_c) = errors(&policy, test)?;
    scores.push(MethodScore {
        method: Method::Towell2010,
        nupe: e_u,
        ncpe: e_c,
        b_error: with_task.then(|| task_error(&truth, &ns_task)),
        constraint_s,
        policy_s,
    });

    // DPL.
    let clock = Instant::now();
    let raw: Vec<ProjectedSamples> = samples
        .iter()
        .map(ProjectedSamples::unconstrained)
        .collect();
    let policy = LinearPolicy::fit(features, &raw, fit).map_err(|e| step("DPL", e))?;
    let policy_s = clock.elapsed().as_secs_f64();
    let (e_u, e_c) = errors(&policy, test)?;
    scores.push(MethodScore {
        method: Method::Dpl,
        nupe: e_u,
        ncpe: e_c,
        b_error: None,
        constraint_s: 0.0,
        policy_s,
    });
    Ok(scores)
}
