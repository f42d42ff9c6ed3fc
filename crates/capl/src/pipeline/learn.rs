//! Demonstrations to a model file in one call, and a model file against held-out data: the
//! steps behind `capl learn` and `capl evaluate`.

use capl_constraint::{
    ConstraintDiagnosis, ConstraintModel, ConstraintRegressor, EstimationOptions, LocalFit,
    PlanarSurface, RobustLoss, RobustOptions, fit_local, fit_robust, similarity_matrix,
};
use capl_kinematics::SerialChain;
use capl_policy::{
    Costs, DemoCosts, FitOptions, LearnedPolicy, LinearFeatures, LinearPolicy,
    LocallyWeightedFeatures, Policy, PolicySpec, ProjectedSamples, RegressorSpec, RobotInfo,
    TrainingSummary, constraint_spec, costs, local_constraint_spec,
};
use rayon::prelude::*;

use capl_constraint::{KMeansOptions, ReceptiveFields, Samples};
use capl_policy::{KappaBasis, PlanarTaskFeatures, PlanarTaskPolicy, PlaneFrame, PolicyError};

use super::samples::{DemoMats, concat_states, mean_tool_axis, mean_tool_position};
use crate::error::{PipelineError, Result};

/// Which constraint regressors and policy model `learn` uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskKind {
    /// A flat surface under the tool (§4): `Φ_A = J_T` (eq 29) per demonstration, and the
    /// planar-task policy of §4.2 (Lemma 3; `κ` the circle of eq 39 for one model, linear for local models).
    /// The wiping case of the paper.
    PlanarSurface,
    /// A constant constraint in joint space (`Φ_A = I_n`, §6.1) and a joint-space policy
    /// (linear `[q; 1]` regressors, locally weighted with local models).
    Constant,
    /// Planar-surface constraints (eq 29) with a joint-space policy that knows nothing of the
    /// task structure (eqs 24-26): `u = A⁺ b + N π(q)` at run time.
    Generic,
}

impl TaskKind {
    /// The name used on the command line and in model-file notes.
    pub fn name(self) -> &'static str {
        match self {
            Self::PlanarSurface => "planar-surface",
            Self::Constant => "constant",
            Self::Generic => "generic",
        }
    }
}

/// Options of [`learn`].
#[derive(Debug, Clone, PartialEq)]
pub struct LearnConfig {
    /// Regressors and policy model.
    pub task: TaskKind,
    /// Constraint count `s`. `None`: for the surface tasks what a flat table fixes of this
    /// chain's tool ([`surface_constraints`]: height and two tilts for an arm with a wrist,
    /// §4.1; height alone for a point tracker), the eigenvalue gap for [`TaskKind::Constant`].
    pub constraints: Option<usize>,
    /// Learn a task `b(x) ≠ 0` (the GEVP, eqs 18-20) instead of `b = 0` (the scaled SVD).
    pub with_task: bool,
    /// Local models `M` of the policy (0: one global model).
    pub local_models: usize,
    /// Receptive fields of a position-dependent constraint per demonstration
    /// ([`capl_constraint::fit_local`], for a curved surface whose normal changes along the
    /// path; planar-surface task, `b = 0`). 0: one constraint per demonstration, the paper's.
    pub constraint_local_models: usize,
    /// `κ` regressors of the planar-task policy (default: [`KappaChoice::Auto`] for one
    /// model, [`KappaChoice::Linear`] for local models).
    pub kappa: Option<KappaChoice>,
    /// η joints of the planar-task policy (0-based; default none: the redundancy beyond the
    /// tool's motion on the surface stays at rest).
    pub eta: Vec<usize>,
    /// The tool's pressing axis for the plane frame (default: the mean demonstrated tool axis).
    pub tool_axis: Option<[f64; 3]>,
    /// Robust constraint estimation ([`capl_constraint::fit_robust`]; default `None`, the
    /// paper's closed form).
    pub robust: Option<RobustLoss>,
    /// Ridge of the policy fits.
    pub ridge: f64,
    /// k-means seed.
    pub seed: u64,
}

impl Default for LearnConfig {
    fn default() -> Self {
        Self {
            task: TaskKind::PlanarSurface,
            constraints: None,
            with_task: false,
            local_models: 0,
            constraint_local_models: 0,
            kappa: None,
            eta: Vec::new(),
            tool_axis: None,
            robust: None,
            ridge: 1e-9,
            seed: 1,
        }
    }
}

impl LearnConfig {
    /// The `κ` regressors used: the given ones or the default for the model count.
    pub fn kappa_choice(&self) -> KappaChoice {
        self.kappa.unwrap_or(if self.local_models == 0 {
            KappaChoice::Auto
        } else {
            KappaChoice::Linear
        })
    }
}

/// What [`learn`] produced.
#[derive(Debug, Clone)]
pub struct Learned {
    /// The model file content (costs per demonstration in `training`).
    pub model: LearnedPolicy,
    /// Each demonstration's eigenvalue diagnosis.
    pub diagnoses: Vec<(String, ConstraintDiagnosis)>,
    /// `J1` (eq 46) of each demonstration's constraint on each demonstration's data,
    /// normalised by the data's mean `‖u‖²` (rows: constraint of, columns: data of).
    pub similarity: Vec<Vec<f64>>,
    /// Warnings worth a user's attention (also in the model file's notes).
    pub warnings: Vec<String>,
}

/// A demonstration whose constraint, learnt on its own, explains another's data this well
/// (normalised `J1`) is taken as the same constraint when judging variety.
const SAME_CONSTRAINT: f64 = 1e-2;

/// Learns one constraint per demonstration and one policy common to all (the paper's two
/// stages), with the model file of the result.
///
/// # Errors
/// [`PipelineError::Step`] naming the demonstration or stage that failed: too few samples for
/// the regressors, rank-deficient data, an η joint outside the chain.
pub fn learn(
    robot: &RobotInfo,
    chain: &SerialChain,
    demos: &[DemoMats<'_>],
    cfg: &LearnConfig,
) -> Result<Learned> {
    if demos.is_empty() {
        return Err(PipelineError::Step {
            step: "learning".into(),
            source: Box::new(
                capl_constraint::ConstraintError::Empty {
                    what: "demonstrations",
                }
                .into(),
            ),
        });
    }
    let n = chain.dof();
    let (s, max) = match (cfg.constraints, cfg.task) {
        (Some(s), _) => (Some(s), None),
        (None, TaskKind::Constant) => (None, None),
        (None, _) => (None, Some(surface_constraints(chain, demos)?)),
    };
    if let Some(s) = s.or(max) {
        refuse_unexcited(demos, s)?;
    }
    // By default each demonstration's s is what its data support, up to what the surface
    // fixes of this tool (§4.1).
    let opts = EstimationOptions {
        constraints: s,
        max_constraints: max,
        ..EstimationOptions::default()
    };
    // Position-dependent constraints keep one count across their fields.
    let local_opts = EstimationOptions {
        constraints: s.or(max),
        ..opts
    };
    let mut warnings = Vec::new();
    if cfg.constraint_local_models > 0 && cfg.task != TaskKind::PlanarSurface {
        return Err(PipelineError::Invalid(format!(
            "--constraint-local-models is for the planar-surface task (a curved surface); the \
             {} task learns one constraint per demonstration",
            cfg.task.name()
        )));
    }
    if cfg.constraint_local_models > 0 && cfg.with_task {
        return Err(PipelineError::Invalid(
            "--constraint-local-models learns b = 0 (demonstrations that start on the surface, \
             §4.1): leave out --with-task"
                .into(),
        ));
    }
    let notes = [training_note(cfg)];
    let summary = |table, warnings: &[String]| TrainingSummary {
        demonstrations: table,
        notes: notes.iter().chain(warnings).cloned().collect(),
        start_pose: Some((0..n).map(|i| demos[0].q()[(i, 0)]).collect()),
    };
    let (model, diagnoses, similarity) = match cfg.task {
        TaskKind::PlanarSurface => {
            let reg = surface_regressor(chain, cfg.with_task);
            let pcfg = PlanarPolicyConfig {
                eta: cfg.eta.clone(),
                kappa: cfg.kappa_choice(),
                fields: cfg.local_models,
                origin: None,
                tool_axis: cfg.tool_axis,
                prioritised: true,
                ridge: cfg.ridge,
                seed: cfg.seed,
            };
            if cfg.constraint_local_models == 0 {
                let constraints = fit_each(&reg, demos, opts, cfg.robust, &mut warnings)?;
                let (policy, table) =
                    planar_policy(chain, demos, &constraints, &pcfg, &mut warnings)?;
                let sim = similarity(&reg, demos, &constraints, opts)?;
                warn_variety(&sim, &mut warnings);
                let mut model = super::planar_model_file(
                    robot,
                    &constraints[0],
                    &policy,
                    Vec::new(),
                    Vec::new(),
                );
                model.training = summary(table, &warnings);
                (model, diagnoses_of(demos, &constraints), sim)
            } else {
                if cfg.robust.is_some() {
                    return Err(PipelineError::Invalid(
                        "--robust and --constraint-local-models do not combine yet: choose one"
                            .into(),
                    ));
                }
                let fits = fit_local_each(
                    &reg,
                    demos,
                    local_opts,
                    cfg.constraint_local_models,
                    cfg.seed,
                )?;
                for (d, f) in demos.iter().zip(&fits) {
                    if !f.fallback_fields.is_empty() {
                        warnings.push(format!(
                            "'{}': {} of {} constraint field(s) saw too little data and hold the \
                             demonstration's single constraint",
                            d.name,
                            f.fallback_fields.len(),
                            cfg.constraint_local_models
                        ));
                    }
                }
                let constraints: Vec<_> = fits.iter().map(|f| f.model.clone()).collect();
                let globals: Vec<_> = fits.into_iter().map(|f| f.global).collect();
                let (policy, table) =
                    planar_policy(chain, demos, &constraints, &pcfg, &mut warnings)?;
                let sim = similarity(&reg, demos, &globals, local_opts)?;
                warn_variety(&sim, &mut warnings);
                let mut model =
                    super::planar_model_file(robot, &globals[0], &policy, Vec::new(), Vec::new());
                model.constraint = local_constraint_spec(
                    &constraints[0],
                    RegressorSpec::PlanarSurface { task: false },
                );
                model.training = summary(table, &warnings);
                (model, diagnoses_of(demos, &constraints), sim)
            }
        }
        task => with_task_regressor!(task, cfg.with_task, chain, |reg, spec| {
            joint_space(reg, spec, robot, demos, cfg, opts, &mut warnings, &summary)?
        }),
    };
    finish(model, diagnoses, similarity, warnings, cfg)
}

/// The model file's note of how it was learnt.
pub(super) fn training_note(cfg: &LearnConfig) -> String {
    format!(
        "task {}, {}, {} local model(s){}",
        cfg.task.name(),
        if cfg.with_task { "b ≠ 0" } else { "b = 0" },
        cfg.local_models,
        if cfg.constraint_local_models > 0 {
            format!(
                ", constraints over {} field(s)",
                cfg.constraint_local_models
            )
        } else {
            String::new()
        }
    )
}

/// The checks and warnings every learnt model goes through: defaulted counts marked, never
/// excited directions noted, a constraint that blocks all motion refused.
pub(super) fn finish(
    model: LearnedPolicy,
    diagnoses: Vec<(String, ConstraintDiagnosis)>,
    similarity: Vec<Vec<f64>>,
    mut warnings: Vec<String>,
    cfg: &LearnConfig,
) -> Result<Learned> {
    let mut model = model;
    let mut diagnoses = diagnoses;
    if cfg.constraints.is_none() && cfg.task != TaskKind::Constant {
        for (_, d) in &mut diagnoses {
            d.s_defaulted = true;
        }
    }
    for (row, (name, d)) in model.training.demonstrations.iter_mut().zip(&diagnoses) {
        if row.name == *name {
            row.row_strengths = d.strengths.iter().take(d.s).map(|r| r.ratio).collect();
            row.supported_constraints = (!d.strengths.is_empty()).then_some(d.supported);
        }
    }
    for (name, d) in &diagnoses {
        for w in support_warnings(name, d) {
            model.training.notes.push(w.clone());
            warnings.push(w);
        }
        if d.dropped_rank > 0 {
            let w = format!(
                "'{name}': {} regressor direction(s) never excited; the constraint there is a guess",
                d.dropped_rank
            );
            model.training.notes.push(w.clone());
            warnings.push(w);
        }
    }
    refuse_degenerate(&model.training.demonstrations)?;
    Ok(Learned {
        model,
        diagnoses,
        similarity,
        warnings,
    })
}

/// What a diagnosis says the data do not support: rows of a given `s` held no better than
/// the rest, and orientation constraints of a planar surface that the learnt rows do not hold.
pub(super) fn support_warnings(name: &str, d: &ConstraintDiagnosis) -> Vec<String> {
    let mut out = Vec::new();
    let pct = |r: &capl_constraint::RowStrength| format!("{:.1} %", 100.0 * r.ratio);
    let rows: Vec<String> = d.strengths.iter().take(d.s).map(pct).collect();
    let next = d
        .strengths
        .get(d.s)
        .map(|r| format!(", the next candidate {}", pct(r)))
        .unwrap_or_default();
    if !d.strengths.is_empty() && d.supported < d.s {
        let held = if d.supported == 0 {
            "no row clearly (by an eigenvalue gap) better than the rest".to_owned()
        } else {
            format!("only {} row(s) clearly better than the rest", d.supported)
        };
        out.push(format!(
            "'{name}': s = {}{}, but the data hold {held} (row strengths {}{next}: the \
             data's violation as a share of arbitrary motion's); the other rows are not \
             identifiable from this demonstration",
            d.s,
            if d.s_given {
                " given"
            } else {
                " (the task's maximum)"
            },
            rows.join(", "),
        ));
    }
    if d.identities_unknown {
        out.push(format!(
            "'{name}': its statistics carry no count of the regressors' identities (written by \
             an earlier capl), so none were left out and a learnt row may be one: compute the \
             statistics again (`capl stats`)"
        ));
    }
    if let Some(p) = &d.planar {
        if d.s >= 2 && !p.tilt_identified() {
            let [d1, d2] = p.structured_tilt_distance;
            out.push(format!(
                "'{name}': the orientation constraints are not identifiable: the tilt rows of the \
                 height row's normal lie {d1:.2} and {d2:.2} outside the learnt rows (within \
                 {} counts as held), so rows 2-{} hold other rotations the demonstration also \
                 kept; demonstrate with the tool turning about its axis (by some ±30°) while \
                 wiping",
                capl_constraint::PLANAR_ROW_TOLERANCE,
                d.s
            ));
        }
    }
    out
}

/// A learnt constraint that leaves less than this fraction of a demonstration's motion to
/// the policy (`J2 / J`) explains all of it: it blocks every motion the policy could make,
/// and [`learn`] refuses it.
pub const DEGENERATE_J2_FRACTION: f64 = 1e-6;

/// Relative eigenvalue tolerance of the action covariance `Σ u uᵀ` below which a direction
/// counts as not excited (the rank `s` must stay below).
pub const ACTION_RANK_TOLERANCE: f64 = 1e-9;

/// Refuses `s` constraints on demonstrations whose actions span `s` directions or fewer: such
/// a constraint can absorb every demonstrated motion and leaves no null space to learn from.
fn refuse_unexcited(demos: &[DemoMats<'_>], s: usize) -> Result<()> {
    for d in demos {
        let (n, t) = (d.u().nrows(), d.u().ncols());
        let mut cov = vec![0.0; n * n];
        for k in 0..t {
            for i in 0..n {
                for j in 0..n {
                    cov[i * n + j] += d.u()[(i, k)] * d.u()[(j, k)];
                }
            }
        }
        refuse_unexcited_by(&d.name, n, &cov, s)?;
    }
    Ok(())
}

/// [`refuse_unexcited`] of one demonstration given its action moments `Σ u uᵀ` (`n x n`).
pub(super) fn refuse_unexcited_by(name: &str, n: usize, cov: &[f64], s: usize) -> Result<()> {
    use capl_kinematics::nalgebra::DMatrix;
    let cov = DMatrix::<f64>::from_fn(n, n, |i, j| cov[i * n + j]);
    let eig = cov.symmetric_eigen().eigenvalues;
    let top = eig.iter().fold(0.0f64, |a, v| a.max(*v));
    let rank = eig
        .iter()
        .filter(|v| **v > ACTION_RANK_TOLERANCE * top)
        .count();
    if s >= rank {
        return Err(PipelineError::Invalid(format!(
            "'{name}': its actions span {rank} direction(s) of the {n} joints, so {s} constraint(s) \
             would explain every motion and leave nothing to the policy: give --constraints \
             below {rank}, or demonstrations that move in more directions"
        )));
    }
    Ok(())
}

/// The constraints a flat surface puts on this chain's tool (§4.1): its height along the tool
/// axis, if the chain can move the tool point along it, and the tilts about the two in-plane
/// axes the chain can rotate the tool through (0-2) — 3 for an arm with a wrist, 1 for a
/// point tracker (no orientation), evaluated at the first sample of each demonstration and the
/// smallest taken. Relative tolerance `1e-6` of the Jacobian's largest entry.
///
/// # Errors
/// Kinematic errors; [`PipelineError::Invalid`] when the chain can move its tool neither
/// along the axis nor in tilt (no surface constraint to learn: use the constant task).
pub fn surface_constraints(chain: &SerialChain, demos: &[DemoMats<'_>]) -> Result<usize> {
    let n = chain.dof();
    let first: Vec<Vec<f64>> = demos
        .iter()
        .filter(|d| d.q().ncols() > 0)
        .map(|d| (0..n).map(|i| d.q()[(i, 0)]).collect())
        .collect();
    surface_constraints_at(chain, &first)
}

/// [`surface_constraints`] at given first poses (one per demonstration).
pub(super) fn surface_constraints_at(chain: &SerialChain, first: &[Vec<f64>]) -> Result<usize> {
    use capl_kinematics::nalgebra::{DMatrix, Vector3};
    let n = chain.dof();
    let mut data = chain.data();
    let mut best: Option<usize> = None;
    for q in first {
        chain.tool_features(q, &mut data)?;
        let jac = data.jacobian();
        let z = data.z_t();
        let (x, y) = (data.x_t(), data.y_t());
        let scale = (0..6)
            .flat_map(|r| (0..n).map(move |c| (r, c)))
            .map(|(r, c)| jac[(r, c)].abs())
            .fold(0.0f64, f64::max);
        let tol = 1e-6 * scale.max(f64::MIN_POSITIVE);
        let row = |axis: &Vector3<f64>, angular: bool| -> Vec<f64> {
            let o = if angular { 3 } else { 0 };
            (0..n)
                .map(|c| axis.x * jac[(o, c)] + axis.y * jac[(o + 1, c)] + axis.z * jac[(o + 2, c)])
                .collect()
        };
        let height = usize::from(row(&z, false).iter().any(|v| v.abs() > tol));
        let (tx, ty) = (row(&x, true), row(&y, true));
        let tilts = DMatrix::from_fn(2, n, |r, c| if r == 0 { tx[c] } else { ty[c] })
            .singular_values()
            .iter()
            .filter(|v| **v > tol)
            .count();
        let s = height + tilts;
        best = Some(best.map_or(s, |b| b.min(s)));
    }
    match best {
        Some(0) => Err(PipelineError::Invalid(
            "the chain can neither move its tool along the tool axis nor tilt it: a surface \
             constrains nothing here (use --task constant)"
                .into(),
        )),
        Some(s) => Ok(s),
        None => Err(PipelineError::Invalid("no samples to learn from".into())),
    }
}

/// Refuses a model whose constraint explains (almost) all demonstrated motion.
fn refuse_degenerate(rows: &[DemoCosts]) -> Result<()> {
    if let Some(r) = rows
        .iter()
        .find(|r| r.j > 0.0 && r.j2 < DEGENERATE_J2_FRACTION * r.j)
    {
        return Err(PipelineError::Invalid(format!(
            "'{}': the learnt constraint explains all of its motion (J2 / J = {:.1e} < {:.0e}): \
             the model would block every motion the policy makes. Give fewer constraints \
             (--constraints), or check that the demonstration moves within the constraint",
            r.name,
            r.j2 / r.j,
            DEGENERATE_J2_FRACTION
        )));
    }
    Ok(())
}

pub(super) fn step<T>(what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    f().map_err(|e| PipelineError::Step {
        step: what.to_owned(),
        source: Box::new(e),
    })
}

/// Eq 29's regressors on `chain`, with or without the task term.
pub(super) fn surface_regressor(chain: &SerialChain, with_task: bool) -> PlanarSurface {
    if with_task {
        PlanarSurface::new(chain.clone())
    } else {
        PlanarSurface::without_task(chain.clone())
    }
}

/// Noted when [`KappaChoice::Auto`] found no loop to fit the circle of eq 39 to.
pub(super) const CUBIC_KAPPA_WARNING: &str = "κ: the demonstrated tool path does not go round a \
    circle (strokes or arcs), so the policy uses eq 39's cubic monomials, whose limit cycles \
    are not guaranteed to attract; demonstrate whole loops for the circle";

/// The planar-task policy under the demonstrations' constraints and its cost table.
fn planar_policy<R: ConstraintRegressor>(
    chain: &SerialChain,
    demos: &[DemoMats<'_>],
    constraints: &[ConstraintModel<R>],
    pcfg: &PlanarPolicyConfig,
    warnings: &mut Vec<String>,
) -> Result<(capl_policy::PlanarTaskPolicy, Vec<DemoCosts>)> {
    let policy = step("learning the planar-task policy", || {
        learn_planar_policy(chain, demos, constraints, pcfg)
    })?;
    if pcfg.kappa == KappaChoice::Auto
        && policy.features().kappa_basis() == capl_policy::KappaBasis::Cubic
    {
        warnings.push(CUBIC_KAPPA_WARNING.to_owned());
    }
    let table = cost_table(demos, constraints, &policy)?;
    Ok((policy, table))
}

/// One position-dependent constraint per demonstration ([`fit_local`]), each over `m`
/// receptive fields placed by k-means on that demonstration's states, in parallel.
fn fit_local_each<R: ConstraintRegressor + Clone>(
    reg: &R,
    demos: &[DemoMats<'_>],
    opts: EstimationOptions,
    m: usize,
    seed: u64,
) -> Result<Vec<LocalFit<R>>> {
    demos
        .par_iter()
        .map(|d| {
            step(
                &format!("learning the local constraints of '{}'", d.name),
                || {
                    let fields = kmeans_fields(std::slice::from_ref(d), m, seed)?;
                    Ok(fit_local(reg.clone(), fields, &[d.samples()], opts)?)
                },
            )
        })
        .collect()
}

/// One constraint per demonstration, in parallel.
fn fit_each<R: ConstraintRegressor + Clone>(
    reg: &R,
    demos: &[DemoMats<'_>],
    opts: EstimationOptions,
    robust: Option<RobustLoss>,
    warnings: &mut Vec<String>,
) -> Result<Vec<ConstraintModel<R>>> {
    let fitted: Vec<(ConstraintModel<R>, Option<usize>)> = demos
        .par_iter()
        .map(|d| {
            step(&format!("learning the constraint of '{}'", d.name), || {
                let samples = [d.samples()];
                Ok(match robust {
                    None => (ConstraintModel::fit(reg.clone(), &samples, opts)?, None),
                    Some(loss) => {
                        let (m, report) = fit_robust(
                            reg.clone(),
                            &samples,
                            opts,
                            RobustOptions {
                                loss,
                                ..RobustOptions::default()
                            },
                        )?;
                        (m, Some(report.down_weighted[0]))
                    }
                })
            })
        })
        .collect::<Result<_>>()?;
    for (d, (_, down)) in demos.iter().zip(&fitted) {
        if let Some(k) = down {
            warnings.push(format!(
                "'{}': robust estimation gave {k} of {} samples a weight below 0.5",
                d.name,
                d.q().ncols()
            ));
        }
    }
    Ok(fitted.into_iter().map(|(m, _)| m).collect())
}

fn diagnoses_of<R: ConstraintRegressor>(
    demos: &[DemoMats<'_>],
    constraints: &[ConstraintModel<R>],
) -> Vec<(String, ConstraintDiagnosis)> {
    demos
        .iter()
        .zip(constraints)
        .map(|(d, c)| (d.name.clone(), c.diagnosis().clone()))
        .collect()
}

fn similarity<R: ConstraintRegressor>(
    reg: &R,
    demos: &[DemoMats<'_>],
    constraints: &[ConstraintModel<R>],
    opts: EstimationOptions,
) -> Result<Vec<Vec<f64>>> {
    let s = constraints.first().map_or(0, ConstraintModel::s);
    let samples: Vec<_> = demos.iter().map(DemoMats::samples).collect();
    let m = similarity_matrix(
        reg,
        &samples,
        EstimationOptions {
            constraints: Some(opts.constraints.unwrap_or(s)),
            ..opts
        },
    )?;
    let k = m.normalised.nrows();
    Ok((0..k)
        .map(|i| (0..k).map(|j| m.normalised[(i, j)]).collect())
        .collect())
}

/// §7.2: a policy common to demonstrations is only learnt where some demonstration let it act;
/// demonstrations that all share one constraint leave it unknown in the constrained directions.
pub(super) fn warn_variety(sim: &[Vec<f64>], warnings: &mut Vec<String>) {
    let k = sim.len();
    if k == 0 {
        return;
    }
    let distinct = (0..k)
        .filter(|&i| (0..i).all(|j| !(sim[j][i] < SAME_CONSTRAINT && sim[i][j] < SAME_CONSTRAINT)))
        .count();
    if distinct < 2 {
        let which = if k == 1 {
            "one demonstration gives one constraint".to_owned()
        } else {
            format!(
                "all {k} demonstrations share one constraint (normalised J1 between them < {SAME_CONSTRAINT:.0e})"
            )
        };
        warnings.push(format!(
            "too little variety of constraints to generalise (§7.2): {which}, so the policy is \
             unknown in the directions that constraint blocks; demonstrate under differently \
             oriented surfaces"
        ));
    }
}

/// A learnt model with each demonstration's diagnosis and the demonstration similarity.
type Stage = (
    LearnedPolicy,
    Vec<(String, ConstraintDiagnosis)>,
    Vec<Vec<f64>>,
);

/// Constraints with `reg` per demonstration, their similarity (and the §7.2 variety warning),
/// the joint-space policy, and the model file.
#[allow(clippy::too_many_arguments)] // the learn call's pieces, passed through once
fn joint_space<R: ConstraintRegressor + Clone>(
    reg: R,
    spec: RegressorSpec,
    robot: &RobotInfo,
    demos: &[DemoMats<'_>],
    cfg: &LearnConfig,
    opts: EstimationOptions,
    warnings: &mut Vec<String>,
    summary: &dyn Fn(Vec<DemoCosts>, &[String]) -> TrainingSummary,
) -> Result<Stage> {
    let constraints = fit_each(&reg, demos, opts, cfg.robust, warnings)?;
    let sim = match similarity(&reg, demos, &constraints, opts) {
        Ok(sim) => sim,
        // Gap-chosen counts may differ between demonstrations; then there is no common s to
        // compare at.
        Err(_) if opts.constraints.is_none() => Vec::new(),
        Err(e) => return Err(e),
    };
    warn_variety(&sim, warnings);
    let (policy, table) = joint_space_policy(demos, &constraints, cfg)?;
    let model = LearnedPolicy::new(
        robot.clone(),
        constraint_spec(&constraints[0], spec),
        policy,
        summary(table, warnings),
    );
    Ok((model, diagnoses_of(demos, &constraints), sim))
}

/// The joint-space policy of [`TaskKind::Constant`] and [`TaskKind::Generic`]: linear `[q; 1]`
/// regressors, blended over k-means receptive fields when `local_models > 0` (local fit).
fn joint_space_policy<R: ConstraintRegressor>(
    demos: &[DemoMats<'_>],
    constraints: &[ConstraintModel<R>],
    cfg: &LearnConfig,
) -> Result<(PolicySpec, Vec<DemoCosts>)> {
    let n = demos[0].q().nrows();
    let samples: Vec<_> = demos.iter().map(DemoMats::samples).collect();
    let projected: Vec<ProjectedSamples> = constraints
        .iter()
        .zip(&samples)
        .map(|(c, s)| ProjectedSamples::from_constraint(c, s))
        .collect::<std::result::Result<_, _>>()?;
    let opts = FitOptions {
        ridge: cfg.ridge,
        ..FitOptions::default()
    };
    let base = LinearFeatures::new(n, n, true);
    let table = |p: &dyn Fn(usize) -> Result<DemoCosts>| -> Result<Vec<DemoCosts>> {
        (0..demos.len()).map(p).collect()
    };
    if cfg.local_models == 0 {
        let policy = step("fitting the joint-space policy", || {
            Ok(LinearPolicy::fit(base, &projected, opts)?)
        })?;
        let rows = table(&|k| demo_costs(&demos[k], &constraints[k], &policy))?;
        return Ok((PolicySpec::linear(&policy), rows));
    }
    let fields = kmeans_fields(demos, cfg.local_models, cfg.seed)?;
    let features = LocallyWeightedFeatures::new(base, fields)?;
    let policy = step("fitting the locally weighted joint-space policy", || {
        Ok(LinearPolicy::fit_local(features, &projected, opts)?)
    })?;
    let rows = table(&|k| demo_costs(&demos[k], &constraints[k], &policy))?;
    Ok((PolicySpec::locally_weighted(&policy), rows))
}

pub(super) fn demo_costs<R: ConstraintRegressor, P: Policy>(
    d: &DemoMats<'_>,
    c: &ConstraintModel<R>,
    policy: &P,
) -> Result<DemoCosts> {
    Ok(costs_row(d, costs(c, policy, &d.samples())?))
}

/// The model file's costs row of demonstration `d`.
fn costs_row(d: &DemoMats<'_>, cst: Costs) -> DemoCosts {
    DemoCosts {
        name: d.name.clone(),
        samples: d.q().ncols(),
        j: cst.j,
        j1: cst.j1,
        j2: cst.j2,
        row_strengths: Vec::new(),
        supported_constraints: None,
    }
}

/// One planar-surface constraint per demonstration (§4.1, eq 29 regressors, `s` constraints,
/// `b = 0` by the scaled SVD unless `with_task`), in parallel: what [`learn`] fits for
/// [`TaskKind::PlanarSurface`].
///
/// # Errors
/// The estimation's errors, naming the demonstration.
pub fn learn_constraints(
    chain: &SerialChain,
    demos: &[DemoMats<'_>],
    s: usize,
    with_task: bool,
) -> Result<Vec<ConstraintModel<PlanarSurface>>> {
    fit_each(
        &surface_regressor(chain, with_task),
        demos,
        EstimationOptions::with_constraints(s),
        None,
        &mut Vec::new(),
    )
}

/// The `κ` regressors of a planar-task policy (§4.2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KappaChoice {
    /// [`Circle`](Self::Circle) when the demonstrated tool path goes round a circle,
    /// [`Cubic`](Self::Cubic) when it does not (strokes, arcs).
    Auto,
    /// Eq 39 for the circle the demonstrated tool path traces
    /// ([`PlanarTaskFeatures::fit_circle`], [`KappaBasis::Circle`]): tangential speed and radial
    /// feedback, a limit cycle that attracts by construction.
    Circle,
    /// Eq 39's cubic monomials ([`KappaBasis::Cubic`]).
    Cubic,
    /// Linear fields ([`KappaBasis::Linear`]), for local models.
    Linear,
}

impl KappaChoice {
    /// `"circle"`, `"cubic"` or `"linear"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Circle => "circle",
            Self::Cubic => "cubic",
            Self::Linear => "linear",
        }
    }
}

/// How to learn a planar-task policy (§4.2).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarPolicyConfig {
    /// η joints (0-based), the redundancy quantities `γ` of §4.2.2.
    pub eta: Vec<usize>,
    /// `κ` regressors.
    pub kappa: KappaChoice,
    /// Receptive fields (0: one global model; otherwise k-means over the training states and
    /// the local fit).
    pub fields: usize,
    /// Plane-coordinate origin (default: the mean tool position of the training data).
    pub origin: Option<[f64; 3]>,
    /// The tool's nominal pressing axis, the plane frame's reference (see [`PlaneFrame`];
    /// default: the mean tool axis `z_T` of the training data, so the frame is well defined
    /// whichever way the URDF's tool `z` points).
    pub tool_axis: Option<[f64; 3]>,
    /// Fit `κ` from the tool motion first and `γ` on what is left
    /// ([`PlanarTaskPolicy::fit_prioritised`], the default), instead of Lemma 3's joint fit
    /// (eq 36), whose joint-space weighting lets redundancy that `γ` cannot represent bias `κ`.
    /// The same without `η` joints.
    pub prioritised: bool,
    /// Ridge of the least-squares fits.
    pub ridge: f64,
    /// k-means seed.
    pub seed: u64,
}

impl Default for PlanarPolicyConfig {
    fn default() -> Self {
        Self {
            eta: vec![0, 6],
            kappa: KappaChoice::Circle,
            fields: 0,
            origin: None,
            tool_axis: None,
            prioritised: true,
            ridge: 1e-9,
            seed: 1,
        }
    }
}

/// Learns one planar-task policy common to all demonstrations, each under its own constraint
/// (Lemma 3, eq 36; with fields, the local fit of the locally weighted models).
///
/// # Errors
/// Fit errors.
pub fn learn_planar_policy<R: ConstraintRegressor>(
    chain: &SerialChain,
    demos: &[DemoMats<'_>],
    constraints: &[ConstraintModel<R>],
    cfg: &PlanarPolicyConfig,
) -> Result<PlanarTaskPolicy> {
    let origin = match cfg.origin {
        Some(o) => o,
        None => mean_tool_position(chain, demos)?,
    };
    let axis = match cfg.tool_axis {
        Some(a) => a,
        None => mean_tool_axis(chain, demos)?,
    };
    let samples: Vec<Samples<'_>> = demos.iter().map(DemoMats::samples).collect();
    let frame = PlaneFrame::new(axis)?;
    let kappa = match cfg.kappa {
        KappaChoice::Cubic => KappaBasis::Cubic,
        KappaChoice::Linear => KappaBasis::Linear,
        KappaChoice::Circle | KappaChoice::Auto => {
            let fitted = PlanarTaskFeatures::new(chain.clone(), frame, KappaBasis::Linear, &[])?
                .with_origin(origin)
                .fit_circle(&samples);
            match fitted {
                Err(PolicyError::InvalidOption { .. }) if cfg.kappa == KappaChoice::Auto => {
                    KappaBasis::Cubic
                }
                other => other?,
            }
        }
    };
    let mut features =
        PlanarTaskFeatures::new(chain.clone(), frame, kappa, &cfg.eta)?.with_origin(origin);
    let refs: Vec<&ConstraintModel<R>> = constraints.iter().collect();
    let opts = FitOptions {
        ridge: cfg.ridge,
        ..FitOptions::default()
    };
    let local = cfg.fields > 0;
    if local {
        features = features.with_fields(kmeans_fields(demos, cfg.fields, cfg.seed)?)?;
    }
    Ok(match (cfg.prioritised, local) {
        (true, _) => PlanarTaskPolicy::fit_prioritised(features, &samples, &refs, opts, local)?,
        (false, false) => PlanarTaskPolicy::fit(features, &samples, &refs, opts)?,
        (false, true) => PlanarTaskPolicy::fit_local(features, &samples, &refs, opts)?,
    })
}

/// `m` receptive fields placed by seeded k-means over every training state.
pub(super) fn kmeans_fields(
    demos: &[DemoMats<'_>],
    m: usize,
    seed: u64,
) -> Result<ReceptiveFields> {
    kmeans_on(concat_states(demos).as_ref(), m, seed)
}

/// `m` receptive fields placed by seeded k-means over `states` (one per column).
pub(super) fn kmeans_on(
    states: capl_linalg::faer::MatRef<'_, f64>,
    m: usize,
    seed: u64,
) -> Result<ReceptiveFields> {
    Ok(ReceptiveFields::from_kmeans(
        states,
        m,
        KMeansOptions {
            seed,
            ..KMeansOptions::default()
        },
    )?)
}

/// `J`, `J1`, `J2` (eqs 11, 13, 14) of `policy` on each demonstration under its own learnt
/// constraint (Table 1).
///
/// # Errors
/// Evaluation errors.
pub fn cost_table<R: ConstraintRegressor>(
    demos: &[DemoMats<'_>],
    constraints: &[ConstraintModel<R>],
    policy: &PlanarTaskPolicy,
) -> Result<Vec<DemoCosts>> {
    demos
        .par_iter()
        .zip(constraints)
        .map(|(d, c)| Ok(costs_row(d, policy.under(c)?.costs(&d.samples())?)))
        .collect()
}

/// The model file of a planar-task policy learnt on `robot`, with the constraint of the first
/// demonstration as its representative and the per-demonstration costs.
pub fn planar_model_file(
    robot: &RobotInfo,
    constraint: &ConstraintModel<PlanarSurface>,
    policy: &PlanarTaskPolicy,
    table: Vec<DemoCosts>,
    notes: Vec<String>,
) -> LearnedPolicy {
    LearnedPolicy::new(
        robot.clone(),
        constraint_spec(
            constraint,
            RegressorSpec::PlanarSurface {
                task: constraint.regressor().has_task(),
            },
        ),
        PolicySpec::planar_task(policy),
        TrainingSummary {
            demonstrations: table,
            notes,
            ..TrainingSummary::default()
        },
    )
}
