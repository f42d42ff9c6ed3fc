//! Null-space policies (eqs 24-39) from numpy arrays, their costs and metrics, and the
//! versioned model files `capl learn` writes.

use std::path::PathBuf;

use capl::PipelineError;
use capl::constraint::{ConstraintModel as RsModel, KMeansOptions, ReceptiveFields, Samples};
use capl::dataset::{Dataset as RsDataset, DatasetMetadata};
use capl::linalg::faer::{Mat, MatRef};
use capl::pipeline::{self, ConstraintSource, LearnConfig, TaskKind};
use capl::policy::{
    self as rp, AnyRegressor, FitOptions, LearnedPolicy, LinearFeatures, LinearPolicy,
    LoadedPolicy, LocallyWeightedFeatures, Policy as _, ProjectedSamples,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{Arg, one_or_many};
use crate::constraint::{ConstraintModel, Fitted, with_model};
use crate::data::{Dataset, Demonstration};
use crate::error::{OrRaise, PyRes, input};
use crate::kinematics::{Chain, stacked};

/// A fitted null-space policy `π(x)`: linear `[x; 1]` regressors, locally weighted linear
/// models, or the planar-task policy of §4.2 (which is evaluated under a constraint).
#[pyclass(module = "capl", name = "Policy", frozen)]
pub(crate) struct Policy {
    pub(crate) p: LoadedPolicy,
}

/// `π` at every row of `xs` (`d` per row), `n` values each.
fn values<P: rp::Policy>(p: &P, xs: &[f64], d: usize) -> Result<Vec<f64>, PipelineError> {
    let n = p.action_dim();
    let t = xs.len() / d.max(1);
    let mut ws = p.workspace();
    let mut out = vec![0.0; n * t];
    for (k, o) in out.chunks_exact_mut(n).enumerate() {
        p.evaluate(&mut ws, &xs[k * d..(k + 1) * d], o)
            .map_err(|e| e.at_sample(k))?;
    }
    Ok(out)
}

/// Runs `$body` with `$p` bound to a [`capl::policy::Policy`] for `$lp` (a planar-task policy
/// under the constraint `$m`).
macro_rules! with_policy {
    ($lp:expr, $m:expr, $p:ident => $body:expr) => {
        match $lp {
            LoadedPolicy::Linear($p) => $body,
            LoadedPolicy::LocallyWeighted($p) => $body,
            LoadedPolicy::PlanarTask(pt) => match $m {
                Some(m) => {
                    let $p = &pt.under(m)?;
                    $body
                }
                None => {
                    return Err(PipelineError::Invalid(
                        "constraint: a planar-task policy is evaluated under a constraint: give constraint=".into(),
                    ))
                }
            },
        }
    };
}

fn none_model() -> Option<&'static RsModel<AnyRegressor>> {
    None
}

impl Policy {
    fn kind(&self) -> &'static str {
        match &self.p {
            LoadedPolicy::Linear(_) => "linear",
            LoadedPolicy::LocallyWeighted(_) => "locally_weighted",
            LoadedPolicy::PlanarTask(_) => "planar_task",
        }
    }

    fn dims(&self) -> (usize, usize) {
        match &self.p {
            LoadedPolicy::Linear(p) => (p.state_dim(), p.action_dim()),
            LoadedPolicy::LocallyWeighted(p) => (p.state_dim(), p.action_dim()),
            LoadedPolicy::PlanarTask(p) => (p.features().dof(), p.features().dof()),
        }
    }

    /// `π` at `xs` (C-order rows of length `d`), under `c` for a planar-task policy.
    fn run(
        &self,
        py: Python<'_>,
        xs: &[f64],
        d: usize,
        c: Option<&ConstraintModel>,
    ) -> PyRes<Vec<f64>> {
        let lp = &self.p;
        let res = py.detach(|| -> Result<Vec<f64>, PipelineError> {
            match c {
                Some(c) => with_model!(&c.fitted, m => Ok(with_policy!(lp, Some(m), p => values(p, xs, d)?))),
                None => Ok(with_policy!(lp, none_model(), p => values(p, xs, d)?)),
            }
        });
        res.map_err(|e| match c {
            Some(c) => c.fail(e),
            None => crate::error::to_py(e),
        })
    }
}

#[pymethods]
impl Policy {
    /// `"linear"`, `"locally_weighted"` or `"planar_task"`.
    #[getter(kind)]
    fn kind_py(&self) -> &'static str {
        self.kind()
    }

    /// Length of the state `x`.
    #[getter]
    fn state_dim(&self) -> usize {
        self.dims().0
    }

    /// Length `n` of the action.
    #[getter]
    fn n(&self) -> usize {
        self.dims().1
    }

    /// The parameters `w` of `π(x) = Ψ(x) w`.
    #[getter]
    fn parameters(&self) -> Vec<f64> {
        match &self.p {
            LoadedPolicy::Linear(p) => p.parameters().to_vec(),
            LoadedPolicy::LocallyWeighted(p) => p.parameters().to_vec(),
            LoadedPolicy::PlanarTask(p) => p.parameters().to_vec(),
        }
    }

    /// `π(x)`: `(n,)` for a state `(d,)`, `(T, n)` for states `(T, d)`. A planar-task policy
    /// needs the `constraint` it runs under.
    #[pyo3(signature = (x, constraint=None))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        constraint: Option<&ConstraintModel>,
    ) -> PyRes<Bound<'py, PyAny>> {
        let (d, n) = self.dims();
        let arg = Arg::new("x", x)?;
        arg.expect_ndim(&[1, 2], &format!("a state ({d},) or states (T, {d})"))?;
        let shape = arg.shape().to_vec();
        let (t, cols, single) = match shape[..] {
            [c] => (1, c, true),
            [t, c] => (t, c, false),
            _ => return Err(input("x: expected (d,) or (T, d)")),
        };
        if cols != d {
            return Err(input(format!(
                "x: the policy takes states of length {d}, got shape {shape:?}"
            )));
        }
        arg.check_finite()?;
        let out = self.run(py, &arg.c_order(), d, constraint)?;
        stacked(py, out, t, &[n], single)
    }

    /// `J`, `J1`, `J2` (eqs 11-14) of this policy with `constraint` on `(x, u)`, as a dict;
    /// Lemma 1 gives `J = J1 + J2`.
    fn costs<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
        constraint: &ConstraintModel,
    ) -> PyRes<Bound<'py, PyDict>> {
        let (xa, ua) = (Arg::new("x", x)?, Arg::new("u", u)?);
        let (xv, uv) = (
            xa.samples(Some(self.dims().0))?,
            ua.samples(Some(self.dims().1))?,
        );
        same_len(&xv, &uv)?;
        let samples = Samples::new(xv.mat(), uv.mat()).or_raise()?;
        let lp = &self.p;
        let c = py
            .detach(|| -> Result<rp::Costs, PipelineError> {
                with_model!(&constraint.fitted, m => Ok(with_policy!(lp, Some(m), p => rp::costs(m, p, &samples)?)))
            })
            .map_err(|e| constraint.fail(e))?;
        let d = PyDict::new(py);
        d.set_item("J", c.j)?;
        d.set_item("J1", c.j1)?;
        d.set_item("J2", c.j2)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let (d, n) = self.dims();
        format!("Policy(kind='{}', state_dim={d}, n={n})", self.kind())
    }
}

fn same_len(x: &crate::arrays::Samples<'_>, u: &crate::arrays::Samples<'_>) -> PyRes<()> {
    if x.len() != u.len() {
        return Err(input(format!(
            "x and u: {} rows of states but {} of actions",
            x.len(),
            u.len()
        )));
    }
    Ok(())
}

/// The constraint of demonstration `k`: one for all, or one per demonstration.
fn constraint_of<'a>(cs: &'a [PyRef<'a, ConstraintModel>], k: usize) -> &'a ConstraintModel {
    if cs.len() == 1 { &cs[0] } else { &cs[k] }
}

fn constraints<'py>(
    obj: &Bound<'py, PyAny>,
    demos: usize,
) -> PyRes<Vec<PyRef<'py, ConstraintModel>>> {
    let cs: Vec<PyRef<'py, ConstraintModel>> =
        if let Ok(c) = obj.extract::<PyRef<'py, ConstraintModel>>() {
            vec![c]
        } else {
            obj.extract().map_err(|_| {
                input("constraint: a ConstraintModel, or a list of them (one per demonstration)")
            })?
        };
    if cs.len() != 1 && cs.len() != demos {
        return Err(input(format!(
            "constraint: {} constraints for {demos} demonstrations (give one, or one each)",
            cs.len()
        )));
    }
    Ok(cs)
}

fn projected(py: Python<'_>, c: &ConstraintModel, s: &Samples<'_>) -> PyRes<ProjectedSamples> {
    py.detach(|| with_model!(&c.fitted, m => ProjectedSamples::from_constraint(m, s)))
        .map_err(|e| c.fail(e))
}

/// Fits a null-space policy to states `x` and actions `u` (`(T, d)`, `(T, n)`, or lists of
/// them, one per demonstration) under `constraint` (one `ConstraintModel`, or one per
/// demonstration) by minimising `J2` (eq 24). `local_models=0`: linear `[x; 1]` regressors
/// (`bias`); `M > 0`: `M` locally weighted linear models (eq 25) on k-means receptive fields
/// (`seed`). `ridge`: `λ ‖w‖²` added to the cost.
#[pyfunction]
#[pyo3(signature = (x, u, constraint, local_models=0, bias=true, ridge=0.0, seed=1))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn fit_policy(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
    constraint: &Bound<'_, PyAny>,
    local_models: usize,
    bias: bool,
    ridge: f64,
    seed: u64,
) -> PyRes<Policy> {
    if !(ridge.is_finite() && ridge >= 0.0) {
        return Err(input(format!(
            "ridge: {ridge} must be finite and non-negative"
        )));
    }
    let (xs, us) = (one_or_many("x", x)?, one_or_many("u", u)?);
    if xs.len() != us.len() {
        return Err(input(format!(
            "x and u: {} arrays of states but {} of actions",
            xs.len(),
            us.len()
        )));
    }
    let cs = constraints(constraint, xs.len())?;
    let xv = xs
        .iter()
        .map(|a| a.samples(None))
        .collect::<PyRes<Vec<_>>>()?;
    let uv = us
        .iter()
        .map(|a| a.samples(None))
        .collect::<PyRes<Vec<_>>>()?;
    let (d, n) = (xv[0].dim(), uv[0].dim());
    let mut data = Vec::with_capacity(xv.len());
    for (k, (x, u)) in xv.iter().zip(&uv).enumerate() {
        same_len(x, u)?;
        if x.dim() != d || u.dim() != n {
            return Err(input(format!(
                "x, u: demonstration {k} has {} state and {} action columns, the first {d} and {n}",
                x.dim(),
                u.dim()
            )));
        }
        let s = Samples::new(x.mat(), u.mat()).or_raise()?;
        data.push(projected(py, constraint_of(&cs, k), &s)?);
    }
    let opts = FitOptions {
        ridge,
        ..FitOptions::default()
    };
    let base = LinearFeatures::new(d, n, bias);
    let p = py.detach(|| -> Result<LoadedPolicy, PipelineError> {
        if local_models == 0 {
            return Ok(LoadedPolicy::Linear(LinearPolicy::fit(base, &data, opts)?));
        }
        let total: usize = xv.iter().map(|x| x.len()).sum();
        let mut all = Mat::<f64>::zeros(d, total);
        let mut c = 0;
        for x in &xv {
            let m: MatRef<'_, f64> = x.mat();
            for k in 0..m.ncols() {
                for i in 0..d {
                    all[(i, c)] = m[(i, k)];
                }
                c += 1;
            }
        }
        let fields = ReceptiveFields::from_kmeans(
            all.as_ref(),
            local_models,
            KMeansOptions {
                seed,
                ..KMeansOptions::default()
            },
        )?;
        let features = LocallyWeightedFeatures::new(base, fields)?;
        Ok(LoadedPolicy::LocallyWeighted(LinearPolicy::fit_local(
            features, &data, opts,
        )?))
    });
    Ok(Policy { p: p.or_raise()? })
}

fn flat_rows(
    name: &'static str,
    a: &Bound<'_, PyAny>,
    n: Option<usize>,
) -> PyRes<(Vec<f64>, usize, usize)> {
    let arg = Arg::new(name, a)?;
    let s = arg.samples(n)?;
    Ok((crate::arrays::rows_of(s.mat()), s.len(), s.dim()))
}

/// NUPE (normalised unconstrained policy error) of `pi_hat` against `pi_true`, both `(T, n)`.
#[pyfunction]
pub(crate) fn nupe(
    py: Python<'_>,
    pi_true: &Bound<'_, PyAny>,
    pi_hat: &Bound<'_, PyAny>,
) -> PyRes<f64> {
    let (a, t, n) = flat_rows("pi_true", pi_true, None)?;
    let (b, t2, _) = flat_rows("pi_hat", pi_hat, Some(n))?;
    if t != t2 {
        return Err(input(format!("pi_hat: {t2} rows but pi_true has {t}")));
    }
    py.detach(|| rp::nupe(&a, &b, n)).or_raise()
}

fn projected_data(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
    constraint: &ConstraintModel,
) -> PyRes<ProjectedSamples> {
    let (xa, ua) = (Arg::new("x", x)?, Arg::new("u", u)?);
    let (xv, uv) = (xa.samples(None)?, ua.samples(None)?);
    same_len(&xv, &uv)?;
    projected(
        py,
        constraint,
        &Samples::new(xv.mat(), uv.mat()).or_raise()?,
    )
}

/// NPPE (normalised projected policy error) on `(x, u)` under `constraint`.
#[pyfunction]
pub(crate) fn nppe(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
    constraint: &ConstraintModel,
    pi_true: &Bound<'_, PyAny>,
    pi_hat: &Bound<'_, PyAny>,
) -> PyRes<f64> {
    let data = projected_data(py, x, u, constraint)?;
    let n = data.action_dim();
    let (a, _, _) = flat_rows("pi_true", pi_true, Some(n))?;
    let (b, _, _) = flat_rows("pi_hat", pi_hat, Some(n))?;
    py.detach(|| rp::nppe(&data, &a, &b)).or_raise()
}

/// NCPE (normalised constrained policy error) of `pi_hat` on `(x, u)` under `constraint`.
#[pyfunction]
pub(crate) fn ncpe(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    u: &Bound<'_, PyAny>,
    constraint: &ConstraintModel,
    pi_hat: &Bound<'_, PyAny>,
) -> PyRes<f64> {
    let data = projected_data(py, x, u, constraint)?;
    let (b, _, _) = flat_rows("pi_hat", pi_hat, Some(data.action_dim()))?;
    py.detach(|| rp::ncpe(&data, &b)).or_raise()
}

/// A model file's content: robot, constraint, policy and training summary. Interoperable
/// with `capl learn`, `capl evaluate` and `capl simulate`.
#[pyclass(module = "capl", name = "Model", frozen)]
pub(crate) struct Model {
    pub(crate) m: LearnedPolicy,
    warnings: Vec<String>,
    diagnoses: Vec<(String, String)>,
}

fn demos_of(obj: &Bound<'_, PyAny>) -> PyRes<Vec<capl::dataset::Demonstration>> {
    if let Ok(ds) = obj.extract::<PyRef<'_, Dataset>>() {
        let py = obj.py();
        return Ok(ds
            .demonstrations(py)
            .iter()
            .map(|d| d.get().inner.clone())
            .collect());
    }
    if let Ok(d) = obj.extract::<PyRef<'_, Demonstration>>() {
        return Ok(vec![d.inner.clone()]);
    }
    let list: Vec<PyRef<'_, Demonstration>> = obj.extract().map_err(|_| {
        input("demonstrations: a Dataset, a Demonstration or a list of Demonstrations")
    })?;
    if list.is_empty() {
        return Err(input("demonstrations: an empty list"));
    }
    Ok(list.iter().map(|d| d.inner.clone()).collect())
}

/// The demonstrations of `obj` as a dataset of `chain`'s robot (the learners then view it
/// through [`pipeline::demo_mats`]).
fn dataset_of(chain: &Chain, obj: &Bound<'_, PyAny>) -> PyRes<RsDataset> {
    Ok(RsDataset {
        metadata: DatasetMetadata::new(chain.chain.robot_name()),
        demonstrations: demos_of(obj)?,
    })
}

/// Learns one constraint per demonstration and one policy common to all (the steps of
/// `capl learn`), returning the model. `task`: `"planar_surface"` (the wiping case, §4),
/// `"constant"` (§6.1) or `"generic"`. The other options are `capl learn`'s.
#[pyfunction]
#[pyo3(signature = (chain, demonstrations, task="planar_surface", constraints=None, with_task=false, local_models=0, constraint_local_models=0, kappa=None, eta=None, tool_axis=None, ridge=1e-9, seed=1))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn learn(
    py: Python<'_>,
    chain: &Chain,
    demonstrations: &Bound<'_, PyAny>,
    task: &str,
    constraints: Option<usize>,
    with_task: bool,
    local_models: usize,
    constraint_local_models: usize,
    kappa: Option<&str>,
    eta: Option<Vec<usize>>,
    tool_axis: Option<[f64; 3]>,
    ridge: f64,
    seed: u64,
) -> PyRes<Model> {
    let (task, kappa) = (task_of(task)?, kappa_of(kappa)?);
    let ds = dataset_of(chain, demonstrations)?;
    let demos = pipeline::demo_mats(&ds, &chain.chain).or_raise()?;
    let cfg = LearnConfig {
        task,
        constraints,
        with_task,
        local_models,
        constraint_local_models,
        kappa,
        eta: eta.unwrap_or_default(),
        tool_axis,
        robust: None,
        ridge,
        seed,
    };
    let learned = py
        .detach(|| pipeline::learn(&chain.robot, &chain.chain, &demos, &cfg))
        .or_raise()?;
    Ok(Model::of(learned))
}

/// `task` of [`learn`] and [`learn_recordings`].
fn task_of(task: &str) -> PyRes<TaskKind> {
    match task.replace('-', "_").as_str() {
        "planar_surface" => Ok(TaskKind::PlanarSurface),
        "constant" => Ok(TaskKind::Constant),
        "generic" => Ok(TaskKind::Generic),
        t => Err(input(format!(
            "task: '{t}' is not one of 'planar_surface', 'constant', 'generic'"
        ))),
    }
}

/// `kappa` of [`learn`] and [`learn_recordings`].
fn kappa_of(kappa: Option<&str>) -> PyRes<Option<pipeline::KappaChoice>> {
    Ok(match kappa {
        None => None,
        Some("auto") => Some(pipeline::KappaChoice::Auto),
        Some("circle") => Some(pipeline::KappaChoice::Circle),
        Some("cubic") => Some(pipeline::KappaChoice::Cubic),
        Some("linear") => Some(pipeline::KappaChoice::Linear),
        Some(k) => {
            return Err(input(format!(
                "kappa: '{k}' is not one of 'auto', 'circle', 'cubic', 'linear'"
            )));
        }
    })
}

/// Learns from ROS 2 recordings (MCAP files, one demonstration each, with velocities in the
/// messages) without holding them: `capl learn BAGS...`, the same model as importing them and
/// calling [`learn`], in passes that keep only sums (memory independent of their length). A
/// capl dataset among `paths` is read the same way, one demonstration at a time (`capl learn
/// DATASET --stream`: its own stamps, no glitch detection).
/// Returns the model and, per demonstration, a dict of what was read (`path`, `name`, `samples`,
/// `chunks`, `dropped` glitch samples, `skipped_chunks` offsets, `passes`). `joint_topic`, `time` (`"header"` or
/// `"log"`), `outliers` (`"drop"`, `"keep"`, `"error"`) and `skip_damaged_chunks` are the
/// import's; the other options [`learn`]'s.
#[pyfunction]
#[pyo3(signature = (chain, paths, task="planar_surface", constraints=None, with_task=false, local_models=0, kappa=None, eta=None, tool_axis=None, ridge=1e-9, seed=1, joint_topic="/joint_states", time="header", outliers="drop", skip_damaged_chunks=false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn learn_recordings<'py>(
    py: Python<'py>,
    chain: &Chain,
    paths: Vec<PathBuf>,
    task: &str,
    constraints: Option<usize>,
    with_task: bool,
    local_models: usize,
    kappa: Option<&str>,
    eta: Option<Vec<usize>>,
    tool_axis: Option<[f64; 3]>,
    ridge: f64,
    seed: u64,
    joint_topic: &str,
    time: &str,
    outliers: &str,
    skip_damaged_chunks: bool,
) -> PyRes<(Model, Vec<Bound<'py, PyDict>>)> {
    let (task, kappa) = (task_of(task)?, kappa_of(kappa)?);
    let opts = stream_options_of(joint_topic, time, outliers, skip_damaged_chunks)?;
    let cfg = LearnConfig {
        task,
        constraints,
        with_task,
        local_models,
        constraint_local_models: 0,
        kappa,
        eta: eta.unwrap_or_default(),
        tool_axis,
        robust: None,
        ridge,
        seed,
    };
    let streamed = py
        .detach(|| {
            let recs = pipeline::Recording::of_paths(&paths, &chain.chain, &opts.import)?;
            let learned =
                pipeline::learn_streamed(&chain.robot, &chain.chain, &recs, &cfg, &opts, &|_| {})?;
            Ok::<_, capl::PipelineError>((learned, recs))
        })
        .or_raise()?;
    let (streamed, recs) = streamed;
    let reports = reports_of(py, &streamed.reports, streamed.passes)?;
    for (d, r) in reports.iter().zip(&recs) {
        d.set_item("name", &r.name)?;
    }
    Ok((Model::of(streamed.learned), reports))
}

/// How recordings are read streaming: the import options of [`learn_recordings`].
fn stream_options_of(
    joint_topic: &str,
    time: &str,
    outliers: &str,
    skip_damaged_chunks: bool,
) -> PyRes<pipeline::StreamOptions> {
    use capl::dataset::{GlitchOptions, Ros2Import};
    Ok(pipeline::StreamOptions {
        import: Ros2Import {
            joint_topic: joint_topic.to_owned(),
            time_source: crate::data::time_source_of(time)?,
            glitches: GlitchOptions {
                policy: crate::data::outlier_policy_of(outliers)?,
                ..GlitchOptions::default()
            },
            skip_damaged_chunks,
            ..Ros2Import::default()
        },
        ..pipeline::StreamOptions::default()
    })
}

/// Each recording's read as a dict (`path`, `samples`, `chunks`, `dropped`, `skipped_chunks`,
/// `passes`).
fn reports_of<'py>(
    py: Python<'py>,
    reports: &[(PathBuf, capl::dataset::StreamReport)],
    passes: usize,
) -> PyRes<Vec<Bound<'py, PyDict>>> {
    reports
        .iter()
        .map(|(p, r)| {
            let d = PyDict::new(py);
            d.set_item("path", p.display().to_string())?;
            d.set_item("samples", r.samples)?;
            d.set_item("chunks", r.chunks)?;
            d.set_item("dropped", r.glitches.dropped)?;
            d.set_item(
                "skipped_chunks",
                r.skipped_chunks
                    .iter()
                    .map(|c| c.offset)
                    .collect::<Vec<_>>(),
            )?;
            d.set_item("passes", passes)?;
            Ok(d)
        })
        .collect()
}

/// One round's sums of ROS 2 recordings (and capl datasets' demonstrations, read as
/// [`learn_recordings`] reads them) written to the statistics file `output` (atomic):
/// with no `after` files the first round (constraint statistics), after the earlier rounds'
/// files the next (the policy's sums under each recording's constraint, then the costs; the
/// planar-surface task's passes one by one), as `capl stats` writes them; one call per recording is one job of a map over a fleet's files.
/// Returns the round, the recordings written (`name`, `samples`) and the first round's reads.
#[pyfunction]
#[pyo3(signature = (chain, paths, output, task="constant", constraints=None, with_task=false, local_models=0, kappa=None, eta=None, tool_axis=None, seed=1, after=None, joint_topic="/joint_states", time="header", outliers="drop", skip_damaged_chunks=false))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn recording_stats<'py>(
    py: Python<'py>,
    chain: &Chain,
    paths: Vec<PathBuf>,
    output: PathBuf,
    task: &str,
    constraints: Option<usize>,
    with_task: bool,
    local_models: usize,
    kappa: Option<&str>,
    eta: Option<Vec<usize>>,
    tool_axis: Option<[f64; 3]>,
    seed: u64,
    after: Option<Vec<PathBuf>>,
    joint_topic: &str,
    time: &str,
    outliers: &str,
    skip_damaged_chunks: bool,
) -> PyRes<Bound<'py, PyDict>> {
    let opts = stream_options_of(joint_topic, time, outliers, skip_damaged_chunks)?;
    let cfg = LearnConfig {
        task: task_of(task)?,
        constraints,
        with_task,
        local_models,
        kappa: kappa_of(kappa)?,
        eta: eta.unwrap_or_default(),
        tool_axis,
        seed,
        ..LearnConfig::default()
    };
    let after = after.unwrap_or_default();
    let (file, reports) = py
        .detach(|| {
            let after = pipeline::StatsFile::load_all(&after)?;
            let recs = pipeline::Recording::of_paths(&paths, &chain.chain, &opts.import)?;
            let (file, reports) = pipeline::streamed_stats(
                &chain.robot,
                &chain.chain,
                &recs,
                &cfg,
                &opts,
                &after,
                &|_| {},
            )?;
            file.save(&output)?;
            Ok::<_, capl::PipelineError>((file, reports))
        })
        .or_raise()?;
    let d = PyDict::new(py);
    d.set_item("round", file.round_number())?;
    d.set_item("path", output.display().to_string())?;
    d.set_item(
        "recordings",
        file.summaries()
            .into_iter()
            .map(|(name, samples)| (name.to_owned(), samples))
            .collect::<Vec<_>>(),
    )?;
    d.set_item("reports", reports_of(py, &reports, file.round_number())?)?;
    Ok(d)
}

/// Statistics files of one round merged into one written to `output` (as `capl stats
/// --merge`), for later rounds' jobs to read few files; returns the first round's recordings
/// (`name`, `samples`) it holds (none for a later round).
#[pyfunction]
pub(crate) fn merge_stats(
    py: Python<'_>,
    files: Vec<PathBuf>,
    output: PathBuf,
) -> PyRes<Vec<(String, usize)>> {
    py.detach(|| {
        let loaded = pipeline::StatsFile::load_all(&files)?;
        let merged = pipeline::merge_stats(&loaded)?;
        merged.save(&output)?;
        Ok::<_, capl::PipelineError>(
            merged
                .recordings
                .iter()
                .map(|r| (r.name.clone(), r.samples))
                .collect(),
        )
    })
    .or_raise()
}

/// Merges statistics files (every round the task takes, from [`recording_stats`]) and learns
/// the model `learn_recordings` learns from the recordings they summarise, to the byte; raises
/// `capl.RoundNeeded` naming the next round when the files lack one.
#[pyfunction]
#[pyo3(signature = (chain, files, task="constant", constraints=None, with_task=false, local_models=0, kappa=None, eta=None, tool_axis=None, ridge=1e-9, seed=1))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn learn_from_stats(
    py: Python<'_>,
    chain: &Chain,
    files: Vec<PathBuf>,
    task: &str,
    constraints: Option<usize>,
    with_task: bool,
    local_models: usize,
    kappa: Option<&str>,
    eta: Option<Vec<usize>>,
    tool_axis: Option<[f64; 3]>,
    ridge: f64,
    seed: u64,
) -> PyRes<Model> {
    let cfg = LearnConfig {
        task: task_of(task)?,
        constraints,
        with_task,
        local_models,
        kappa: kappa_of(kappa)?,
        eta: eta.unwrap_or_default(),
        tool_axis,
        ridge,
        seed,
        ..LearnConfig::default()
    };
    let learned = py
        .detach(|| {
            let loaded = pipeline::StatsFile::load_all(&files)?;
            pipeline::learn_from_stats(&chain.robot, &chain.chain, &loaded, &cfg)
        })
        .or_raise()?;
    Ok(Model::of(learned))
}

/// Loads a model file (as written by `capl learn` or `Model.save`).
#[pyfunction]
pub(crate) fn load_model(py: Python<'_>, path: PathBuf) -> PyRes<Model> {
    let m = py.detach(|| LearnedPolicy::load(&path)).or_raise()?;
    Ok(Model {
        m,
        warnings: Vec::new(),
        diagnoses: Vec::new(),
    })
}

impl Model {
    /// A learnt model with its warnings and diagnoses.
    fn of(learned: pipeline::Learned) -> Self {
        Model {
            diagnoses: learned
                .diagnoses
                .iter()
                .map(|(n, d)| (n.clone(), d.to_string()))
                .collect(),
            m: learned.model,
            warnings: learned.warnings,
        }
    }

    fn checked(&self, chain: &Chain) -> PyRes<()> {
        self.m
            .check_robot(&chain.chain, Some(&chain.robot.urdf_sha256))
            .or_raise()
    }
}

#[pymethods]
impl Model {
    /// Writes the model file (JSON, atomically).
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyRes<()> {
        py.detach(|| self.m.save(&path)).or_raise()
    }

    /// The model-file format version.
    #[getter]
    fn version(&self) -> u32 {
        self.m.version
    }

    /// The robot's name.
    #[getter]
    fn robot(&self) -> &str {
        &self.m.robot.name
    }

    /// The training costs per demonstration: dicts of `name`, `samples`, `J`, `J1`, `J2`.
    #[getter]
    fn training<'py>(&self, py: Python<'py>) -> PyRes<Vec<Bound<'py, PyDict>>> {
        self.m
            .training
            .demonstrations
            .iter()
            .map(|c| {
                let d = PyDict::new(py);
                d.set_item("name", &c.name)?;
                d.set_item("samples", c.samples)?;
                d.set_item("J", c.j)?;
                d.set_item("J1", c.j1)?;
                d.set_item("J2", c.j2)?;
                d.set_item("row_strengths", c.row_strengths.clone())?;
                d.set_item("supported_constraints", c.supported_constraints)?;
                Ok(d)
            })
            .collect()
    }

    /// The training notes (warnings, the eigenvalue diagnosis).
    #[getter]
    fn notes(&self) -> Vec<String> {
        self.m.training.notes.clone()
    }

    /// The warnings of the learning run (empty for a loaded file: see `notes`).
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.warnings.clone()
    }

    /// Each demonstration's eigenvalue diagnosis, `(name, text)` (empty for a loaded file).
    #[getter]
    fn diagnoses(&self) -> Vec<(String, String)> {
        self.diagnoses.clone()
    }

    /// A joint configuration to start executions from, when recorded.
    #[getter]
    fn start_pose(&self) -> Option<Vec<f64>> {
        self.m.training.start_pose.clone()
    }

    /// The policy, for `chain` (which must be the model's robot: same joints and URDF).
    fn policy(&self, py: Python<'_>, chain: &Chain) -> PyRes<Policy> {
        self.checked(chain)?;
        let p = py.detach(|| self.m.policy(&chain.chain)).or_raise()?;
        Ok(Policy { p })
    }

    /// The learnt constraint, for `chain`.
    fn constraint(&self, py: Python<'_>, chain: &Chain) -> PyRes<ConstraintModel> {
        self.checked(chain)?;
        let m = py
            .detach(|| self.m.constraint_model(&chain.chain))
            .or_raise()?;
        Ok(ConstraintModel {
            fitted: Fitted::Any(m),
        })
    }

    /// Scores the model on held-out demonstrations (`capl evaluate`): one dict per
    /// demonstration with `J`, `J1`, `J2`, `NCPE`, and `NUPE`, `NPPE` against `reference`.
    /// `source`: `"trained"` (the model's constraint) or `"refit"` (each demonstration's own);
    /// default: trained for a constant constraint, refit for surfaces.
    #[pyo3(signature = (chain, demonstrations, reference=None, source=None))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        chain: &Chain,
        demonstrations: &Bound<'py, PyAny>,
        reference: Option<&Model>,
        source: Option<&str>,
    ) -> PyRes<Vec<Bound<'py, PyDict>>> {
        self.checked(chain)?;
        let source = match source {
            None => ConstraintSource::default_for(&self.m),
            Some("trained") => ConstraintSource::Trained,
            Some("refit") => ConstraintSource::Refit,
            Some(s) => {
                return Err(input(format!(
                    "source: '{s}' is not one of 'trained', 'refit'"
                )));
            }
        };
        let ds = dataset_of(chain, demonstrations)?;
        let demos = pipeline::demo_mats(&ds, &chain.chain).or_raise()?;
        let r = reference.map(|r| &r.m);
        let ev = py
            .detach(|| pipeline::evaluate(&self.m, r, &chain.chain, &demos, source))
            .or_raise()?;
        ev.iter()
            .map(|e| {
                let d = PyDict::new(py);
                d.set_item("name", &e.costs.name)?;
                d.set_item("samples", e.costs.samples)?;
                d.set_item("J", e.costs.j)?;
                d.set_item("J1", e.costs.j1)?;
                d.set_item("J2", e.costs.j2)?;
                d.set_item("NCPE", e.ncpe)?;
                d.set_item("NUPE", e.nupe)?;
                d.set_item("NPPE", e.nppe)?;
                Ok(d)
            })
            .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "Model(robot='{}', demonstrations={}, version={})",
            self.m.robot.name,
            self.m.training.demonstrations.len(),
            self.m.version
        )
    }
}
