//! `capl.learn_constraint` and `capl.ConstraintModel`: the closed-form constraint estimate
//! (eqs 13-21) from numpy arrays, with the constant, planar-surface and user regressors.

use std::borrow::Cow;
use std::sync::{Arc, Mutex};

use capl::constraint::{
    Constant, ConstraintModel as RsModel, ConstraintRegressor, EstimationOptions, FnRegressor,
    PlanarSurface, Samples,
};
use capl::linalg::faer::{Mat, MatMut};
use capl::policy::AnyRegressor;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::arrays::{Arg, one_or_many, rows_of};
use crate::error::{OrRaise, PyRes, input};
use crate::kinematics::{Chain, matrix, stacked};

/// Precomputed regressors: the state of sample `k` is `[k]`, and `Φ_A`, `Φ_b` are read from
/// the arrays the user gave (`(T, w_A, n)` and `(T, w_b)`).
pub(crate) struct Table {
    t: usize,
    n: usize,
    w_a: usize,
    w_b: usize,
    phi_a: Arc<Vec<f64>>,
    phi_b: Arc<Vec<f64>>,
}

impl ConstraintRegressor for Table {
    type Workspace = ();
    fn name(&self) -> Cow<'static, str> {
        Cow::Borrowed("precomputed")
    }
    fn state_dim(&self) -> Option<usize> {
        Some(1)
    }
    fn action_dim(&self) -> usize {
        self.n
    }
    fn w_a(&self) -> usize {
        self.w_a
    }
    fn w_b(&self) -> usize {
        self.w_b
    }
    fn workspace(&self) {}
    fn evaluate(
        &self,
        _: &mut (),
        x: &[f64],
        mut phi_a: MatMut<'_, f64>,
        phi_b: &mut [f64],
    ) -> capl::constraint::Result<()> {
        let k = x[0] as usize;
        if k >= self.t {
            return Err(capl::constraint::ConstraintError::InvalidOption {
                name: "sample index of precomputed regressors",
                value: x[0],
                hint: "give phi_a and phi_b for every sample",
            });
        }
        let a = &self.phi_a[k * self.w_a * self.n..(k + 1) * self.w_a * self.n];
        for r in 0..self.w_a {
            for c in 0..self.n {
                phi_a[(r, c)] = a[r * self.n + c];
            }
        }
        phi_b.copy_from_slice(&self.phi_b[k * self.w_b..(k + 1) * self.w_b]);
        Ok(())
    }
}

/// The regressors of a learnt constraint.
#[allow(clippy::large_enum_variant)] // one per Python object
pub(crate) enum Fitted {
    /// Constant or planar surface (storable in a model file).
    Any(RsModel<AnyRegressor>),
    /// A Python callable `x -> (Φ_A, Φ_b)`.
    Callable(RsModel<FnRegressor>, Arc<Mutex<Option<PyErr>>>),
    /// Precomputed arrays.
    Table(RsModel<Table>),
}

/// Runs `$body` with `$m` bound to the `RsModel<_>` of any [`Fitted`].
macro_rules! with_model {
    ($f:expr, $m:ident => $body:expr) => {
        match $f {
            Fitted::Any($m) => $body,
            Fitted::Callable($m, _) => $body,
            Fitted::Table($m) => $body,
        }
    };
}
pub(crate) use with_model;

/// A learnt constraint `A(x) u = b(x)` with `A = W_A Φ_A(x)`, `b = W_b Φ_b(x)` (eqs 15-16).
#[pyclass(module = "capl", name = "ConstraintModel", frozen)]
pub(crate) struct ConstraintModel {
    pub(crate) fitted: Fitted,
}

impl ConstraintModel {
    /// The Python error a callable raised during the last evaluation, if any.
    fn callback_error(&self) -> Option<PyErr> {
        match &self.fitted {
            Fitted::Callable(_, e) => e.lock().ok().and_then(|mut g| g.take()),
            _ => None,
        }
    }

    /// Converts a Rust error, preferring the exception a user callable raised.
    pub(crate) fn fail(&self, e: impl Into<capl::PipelineError>) -> PyErr {
        self.callback_error()
            .unwrap_or_else(|| crate::error::to_py(e))
    }

    fn action_dim(&self) -> usize {
        with_model!(&self.fitted, m => m.regressor().action_dim())
    }

    fn rows(&self) -> usize {
        with_model!(&self.fitted, m => m.s())
    }

    /// The states at which to evaluate: `x` rows, or for precomputed regressors the indices of
    /// the `phi_a`/`phi_b` given (and the model over those arrays).
    fn states(
        &self,
        x: Option<&Bound<'_, PyAny>>,
        phi_a: Option<&Bound<'_, PyAny>>,
        phi_b: Option<&Bound<'_, PyAny>>,
    ) -> PyRes<States> {
        match (&self.fitted, x) {
            (Fitted::Table(m), None) => {
                let phi_a = phi_a.ok_or_else(|| {
                    input("phi_a: this constraint was learnt from precomputed regressors: give phi_a (and phi_b) at the states to evaluate")
                })?;
                let table = table(phi_a, phi_b, self.action_dim(), m.regressor().w_b(), false)?;
                let t = table.t;
                let model = RsModel::from_parameters(
                    table,
                    m.w_a().clone(),
                    m.w_b().clone(),
                    EstimationOptions::default().projection_tolerance,
                )
                .or_raise()?;
                Ok(((0..t).map(|k| k as f64).collect(), t, 1, false, Some(model)))
            }
            (Fitted::Table(_), Some(_)) => Err(input(
                "x: this constraint was learnt from precomputed regressors; give phi_a= (and phi_b=) instead of x",
            )),
            (_, None) => Err(input("x: give the states to evaluate at")),
            (f, Some(x)) => {
                let arg = Arg::new("x", x)?;
                arg.expect_ndim(&[1, 2], "a state (d,) or states (T, d)")?;
                arg.check_finite()?;
                let shape = arg.shape().to_vec();
                let (t, d, single) = match shape[..] {
                    [d] => (1, d, true),
                    [t, d] => (t, d, false),
                    _ => return Err(input("x: expected (d,) or (T, d)")),
                };
                let want = with_model!(f, m => m.regressor().state_dim());
                if let Some(w) = want
                    && w != d
                {
                    return Err(input(format!(
                        "x: the regressors take states of length {w}, got shape {shape:?}"
                    )));
                }
                Ok((arg.c_order().into_owned(), t, d, single, None))
            }
        }
    }

    /// `f(workspace, k, out)` at every state, `per` outputs each, with the GIL released.
    fn at_states(
        &self,
        py: Python<'_>,
        x: Option<&Bound<'_, PyAny>>,
        phi_a: Option<&Bound<'_, PyAny>>,
        phi_b: Option<&Bound<'_, PyAny>>,
        per: usize,
        f: impl Fn(&dyn Evaluated, &mut [f64]) + Send + Sync,
    ) -> PyRes<(Vec<f64>, usize, bool)> {
        let (xs, t, d, single, table_model) = self.states(x, phi_a, phi_b)?;
        let run = |out: &mut Vec<f64>| -> Result<(), capl::PipelineError> {
            if let Some(m) = &table_model {
                return eval_all(m, &xs, d, per, out, &f);
            }
            with_model!(&self.fitted, m => eval_all(m, &xs, d, per, out, &f))
        };
        let mut out = vec![0.0; per * t];
        py.detach(|| run(&mut out)).map_err(|e| self.fail(e))?;
        Ok((out, t, single))
    }
}

/// States to evaluate at: `(rows C-order, T, d, one state given, the model over precomputed
/// regressors)`.
type States = (Vec<f64>, usize, usize, bool, Option<RsModel<Table>>);

/// What a per-state evaluation can read.
pub(crate) trait Evaluated {
    fn a(&self) -> &[f64];
    fn b(&self) -> &[f64];
    fn projector(&self, out: &mut [f64]);
}

impl<W> Evaluated for capl::constraint::ConstraintWorkspace<W> {
    fn a(&self) -> &[f64] {
        capl::constraint::ConstraintWorkspace::a(self)
    }
    fn b(&self) -> &[f64] {
        capl::constraint::ConstraintWorkspace::b(self)
    }
    fn projector(&self, out: &mut [f64]) {
        self.null_space_projector(out);
    }
}

fn eval_all<R: ConstraintRegressor>(
    m: &RsModel<R>,
    xs: &[f64],
    d: usize,
    per: usize,
    out: &mut [f64],
    f: &(impl Fn(&dyn Evaluated, &mut [f64]) + Send + Sync),
) -> Result<(), capl::PipelineError> {
    let mut ws = m.workspace();
    for (k, o) in out.chunks_exact_mut(per.max(1)).enumerate() {
        m.evaluate(&mut ws, &xs[k * d..(k + 1) * d])
            .map_err(|e| capl::PipelineError::Step {
                step: format!("evaluating the constraint at row {k}"),
                source: Box::new(e.into()),
            })?;
        f(&ws, o);
    }
    Ok(())
}

/// Reads precomputed `phi_a` (`(T, w_A, n)`) and `phi_b` (`(T, w_b)`).
fn table(
    phi_a: &Bound<'_, PyAny>,
    phi_b: Option<&Bound<'_, PyAny>>,
    n: usize,
    w_b: usize,
    with_task: bool,
) -> PyRes<Table> {
    let a = Arg::new("phi_a", phi_a)?;
    a.expect_ndim(&[3], "a (T, w_A, n) array: Φ_A of every sample")?;
    a.check_finite()?;
    let (t, w_a, cols) = (a.shape()[0], a.shape()[1], a.shape()[2]);
    if cols != n {
        return Err(input(format!(
            "phi_a: {cols} columns but the actions have {n} (shape (T, w_A, n))"
        )));
    }
    let (phi_b, w_b) = match phi_b {
        Some(b) if with_task || w_b > 0 => {
            let b = Arg::new("phi_b", b)?;
            b.expect_ndim(&[2], "a (T, w_b) array: Φ_b of every sample")?;
            b.check_finite()?;
            if b.shape()[0] != t {
                return Err(input(format!(
                    "phi_b: {} rows but phi_a has {t}",
                    b.shape()[0]
                )));
            }
            let w = b.shape()[1];
            (b.c_order().into_owned(), w)
        }
        None if with_task || w_b > 0 => {
            return Err(input("phi_b: a task b(x) ≠ 0 needs Φ_b of every sample"));
        }
        _ => (Vec::new(), 0),
    };
    Ok(Table {
        t,
        n,
        w_a,
        w_b,
        phi_a: Arc::new(a.c_order().into_owned()),
        phi_b: Arc::new(phi_b),
    })
}

/// A user regressor: `f(x)` returns `Φ_A` (`(w_A, n)`) or `(Φ_A, Φ_b)`.
fn callable(
    py: Python<'_>,
    f: &Bound<'_, PyAny>,
    x0: &[f64],
    n: usize,
    with_task: bool,
) -> PyRes<(FnRegressor, Arc<Mutex<Option<PyErr>>>)> {
    let split = move |r: &Bound<'_, PyAny>| -> PyRes<(Vec<f64>, usize, Option<Vec<f64>>)> {
        let (a, b) = match r.cast::<pyo3::types::PyTuple>() {
            Ok(t) if t.len() == 2 => (t.get_item(0)?, Some(t.get_item(1)?)),
            _ => (r.clone(), None),
        };
        let a = Arg::new("regressor(x)[0] (Φ_A)", &a)?;
        a.expect_ndim(&[2], "Φ_A of shape (w_A, n)")?;
        if a.shape()[1] != n {
            return Err(input(format!(
                "regressor: Φ_A has {} columns but the actions have {n}",
                a.shape()[1]
            )));
        }
        let w_a = a.shape()[0];
        let b = match b {
            Some(b) => {
                let b = Arg::new("regressor(x)[1] (Φ_b)", &b)?;
                b.expect_ndim(&[1], "Φ_b of shape (w_b,)")?;
                Some(b.c_order().into_owned())
            }
            None => None,
        };
        Ok((a.c_order().into_owned(), w_a, b))
    };
    let x0 = numpy::PyArray1::from_slice(py, x0);
    let (_, w_a, b0) = split(&f.call1((x0,))?)?;
    let w_b = match (with_task, &b0) {
        (true, Some(b)) => b.len(),
        (true, None) => {
            return Err(input(
                "regressor: with_task=True needs the callable to return (Φ_A, Φ_b)",
            ));
        }
        (false, _) => 0,
    };
    let err: Arc<Mutex<Option<PyErr>>> = Arc::new(Mutex::new(None));
    let stash = Arc::clone(&err);
    let f = f.clone().unbind();
    let reg = FnRegressor::new(
        "python",
        None,
        n,
        w_a,
        w_b,
        move |x: &[f64], mut phi_a: MatMut<'_, f64>, phi_b: &mut [f64]| {
            let res = Python::attach(|py| -> PyRes<()> {
                let r = f.bind(py).call1((numpy::PyArray1::from_slice(py, x),))?;
                let (a, wa, b) = split(&r)?;
                if wa != w_a {
                    return Err(input(format!(
                        "regressor: Φ_A has {wa} rows at one state and {w_a} at another"
                    )));
                }
                for r in 0..w_a {
                    for c in 0..n {
                        phi_a[(r, c)] = a[r * n + c];
                    }
                }
                if w_b > 0 {
                    match b {
                        Some(b) if b.len() == w_b => phi_b.copy_from_slice(&b),
                        _ => {
                            return Err(input(format!(
                                "regressor: Φ_b must have {w_b} entries at every state"
                            )));
                        }
                    }
                }
                Ok(())
            });
            if let Err(e) = res {
                // NaN makes capl refuse the sample; the Python exception is raised instead.
                phi_a.fill(f64::NAN);
                if let Ok(mut g) = stash.lock() {
                    g.get_or_insert(e);
                }
            }
        },
    )
    .or_raise()?;
    Ok((reg, err))
}

/// Learns a constraint from states `x` and actions `u` (`(T, d)` and `(T, n)`, or lists of
/// them pooled into one constraint), with `regressor` `"constant"` (`Φ_A = I`, §6.1),
/// `"planar_surface"` (`Φ_A = J_T`, eq 29; needs `chain`, `x` the joint positions), a
/// callable `f(x) -> Φ_A` or `(Φ_A, Φ_b)`, or precomputed `phi_a` (`(T, w_A, n)`) and
/// `phi_b` (`(T, w_b)`) with `x=None`. `s`: the constraint count (`None`: the eigenvalue gap).
/// `with_task`: learn `b(x) ≠ 0` (the GEVP) instead of `b = 0` (the scaled SVD).
#[pyfunction]
#[pyo3(signature = (x, u, regressor=None, chain=None, s=None, with_task=false, phi_a=None, phi_b=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn learn_constraint(
    py: Python<'_>,
    x: Option<&Bound<'_, PyAny>>,
    u: &Bound<'_, PyAny>,
    regressor: Option<&Bound<'_, PyAny>>,
    chain: Option<&Chain>,
    s: Option<usize>,
    with_task: bool,
    phi_a: Option<&Bound<'_, PyAny>>,
    phi_b: Option<&Bound<'_, PyAny>>,
) -> PyRes<ConstraintModel> {
    let opts = match s {
        Some(s) => EstimationOptions::with_constraints(s),
        None => EstimationOptions::default(),
    };
    let us = one_or_many("u", u)?;
    let u_views = us
        .iter()
        .map(|a| a.samples(None))
        .collect::<PyRes<Vec<_>>>()?;
    let n = u_views[0].dim();
    if let Some(v) = u_views.iter().find(|v| v.dim() != n) {
        return Err(input(format!(
            "u: every demonstration needs {n} action columns, one has {}",
            v.dim()
        )));
    }
    if let Some(s) = s {
        // s = n constraints leave no null space (N = 0): nothing would be left to a policy.
        if s == 0 || s >= n {
            return Err(input(format!(
                "s = {s}: give 1 ≤ s < n = {n} (the action's length); s = n constraints would \
                 fix every motion and leave no null space to learn a policy in"
            )));
        }
    }
    if let Some(phi_a) = phi_a {
        if x.is_some() || us.len() != 1 {
            return Err(input(
                "phi_a: precomputed regressors take one (T, n) array u and x=None",
            ));
        }
        let table = table(phi_a, phi_b, n, 0, with_task)?;
        if table.t != u_views[0].len() {
            return Err(input(format!(
                "phi_a: {} samples but u has {}",
                table.t,
                u_views[0].len()
            )));
        }
        let idx = Mat::from_fn(1, table.t, |_, k| k as f64);
        let samples = Samples::new(idx.as_ref(), u_views[0].mat()).or_raise()?;
        let m = py
            .detach(|| RsModel::fit(table, &[samples], opts))
            .or_raise()?;
        return Ok(ConstraintModel {
            fitted: Fitted::Table(m),
        });
    }
    let x = x.ok_or_else(|| input("x: give the states (or phi_a= for precomputed regressors)"))?;
    let xs = one_or_many("x", x)?;
    if xs.len() != us.len() {
        return Err(input(format!(
            "x and u: {} arrays of states but {} of actions",
            xs.len(),
            us.len()
        )));
    }
    let x_views = xs
        .iter()
        .map(|a| a.samples(None))
        .collect::<PyRes<Vec<_>>>()?;
    let samples = x_views
        .iter()
        .zip(&u_views)
        .map(|(x, u)| {
            if x.len() != u.len() {
                return Err(input(format!(
                    "x and u: {} rows of states but {} of actions",
                    x.len(),
                    u.len()
                )));
            }
            Samples::new(x.mat(), u.mat()).or_raise()
        })
        .collect::<PyRes<Vec<_>>>()?;
    let name = match regressor {
        None => Some("constant".to_owned()),
        Some(r) => r.extract::<String>().ok(),
    };
    if let Some(name) = name {
        let reg = match name.replace('-', "_").as_str() {
            "constant" if with_task => AnyRegressor::Constant(Constant::with_constant_task(n)),
            "constant" => AnyRegressor::Constant(Constant::new(n)),
            "planar_surface" => {
                let chain = chain
                    .ok_or_else(|| input("chain: the planar-surface regressors need the chain"))?;
                if chain.chain.dof() != n {
                    return Err(input(format!(
                        "u: {n} columns but the chain has {} joints",
                        chain.chain.dof()
                    )));
                }
                let c = chain.chain.clone();
                AnyRegressor::PlanarSurface(if with_task {
                    PlanarSurface::new(c)
                } else {
                    PlanarSurface::without_task(c)
                })
            }
            other => {
                return Err(input(format!(
                    "regressor: '{other}' is not 'constant' or 'planar_surface' (or give a callable, or phi_a=)"
                )));
            }
        };
        let m = py.detach(|| RsModel::fit(reg, &samples, opts)).or_raise()?;
        return Ok(ConstraintModel {
            fitted: Fitted::Any(m),
        });
    }
    let regressor = regressor.ok_or_else(|| input("regressor: missing"))?;
    if !regressor.is_callable() {
        return Err(input(
            "regressor: a name ('constant', 'planar_surface') or a callable x -> Φ_A or (Φ_A, Φ_b)",
        ));
    }
    if x_views[0].len() == 0 {
        return Err(input("x: no samples"));
    }
    let x0: Vec<f64> = (0..x_views[0].dim())
        .map(|i| x_views[0].mat()[(i, 0)])
        .collect();
    let (reg, err) = callable(py, regressor, &x0, n, with_task)?;
    let res = py.detach(|| RsModel::fit(reg, &samples, opts));
    let stashed = err.lock().ok().and_then(|mut g| g.take());
    match (res, stashed) {
        (_, Some(e)) => Err(e),
        (Err(e), None) => Err(crate::error::to_py(e)),
        (Ok(m), None) => Ok(ConstraintModel {
            fitted: Fitted::Callable(m, err),
        }),
    }
}

#[pymethods]
impl ConstraintModel {
    /// The constraint count `s`.
    #[getter]
    fn s(&self) -> usize {
        self.rows()
    }

    /// The action length `n`.
    #[getter]
    fn n(&self) -> usize {
        self.action_dim()
    }

    /// `W_A`, `(s, w_A)`.
    #[getter]
    fn w_a<'py>(&self, py: Python<'py>) -> PyRes<Bound<'py, numpy::PyArray2<f64>>> {
        let w = with_model!(&self.fitted, m => m.w_a().clone());
        matrix(py, row_major(&w), w.nrows(), w.ncols())
    }

    /// `W_b`, `(s, w_b)`.
    #[getter]
    fn w_b<'py>(&self, py: Python<'py>) -> PyRes<Bound<'py, numpy::PyArray2<f64>>> {
        let w = with_model!(&self.fitted, m => m.w_b().clone());
        matrix(py, row_major(&w), w.nrows(), w.ncols())
    }

    /// The generalised eigenvalues, ascending (Lemma 2): `s` small ones for a well-posed fit.
    #[getter]
    fn eigenvalues(&self) -> Vec<f64> {
        with_model!(&self.fitted, m => m.eigenvalues().to_vec())
    }

    /// The regressors' name.
    #[getter]
    fn regressor(&self) -> String {
        with_model!(&self.fitted, m => m.regressor().name().into_owned())
    }

    /// The eigen-gap diagnosis (§3.2, §4.1) as a dict: `s`, `s_given`, `suggested_s`,
    /// `largest_ratio`, `ratio_at_s`, `reading` (`"consistent"`, `"under-parametrised"`,
    /// `"over-parametrised"`, `"not checked"`, `"no clear gap"`), `dropped_rank`, `samples`,
    /// `task_free`, `text` (the report `capl learn` prints).
    #[getter]
    fn diagnosis<'py>(&self, py: Python<'py>) -> PyRes<Bound<'py, PyDict>> {
        let diag = with_model!(&self.fitted, m => m.diagnosis().clone());
        let d = PyDict::new(py);
        d.set_item("s", diag.s)?;
        d.set_item("s_given", diag.s_given)?;
        d.set_item("suggested_s", diag.gap.suggested)?;
        d.set_item("largest_ratio", diag.gap.largest_ratio)?;
        d.set_item("ratio_at_s", diag.gap.ratio_at_expected)?;
        use capl::linalg::Parametrisation as P;
        d.set_item(
            "reading",
            match diag.gap.reading {
                P::Consistent => "consistent",
                P::UnderParametrised => "under-parametrised",
                P::OverParametrised => "over-parametrised",
                P::NotChecked => "not checked",
                P::NoClearGap => "no clear gap",
            },
        )?;
        d.set_item("dropped_rank", diag.dropped_rank)?;
        d.set_item("identities", diag.identities)?;
        d.set_item("identity_response", diag.identity_response.clone())?;
        d.set_item("identities_unknown", diag.identities_unknown)?;
        d.set_item("supported", diag.supported)?;
        let strengths = PyList::empty(py);
        for r in &diag.strengths {
            let e = PyDict::new(py);
            e.set_item("data", r.data)?;
            e.set_item("random", r.random)?;
            e.set_item("ratio", r.ratio)?;
            strengths.append(e)?;
        }
        d.set_item("strengths", strengths)?;
        match &diag.planar {
            Some(p) => {
                let e = PyDict::new(py);
                e.set_item("position_normal", p.position.to_vec())?;
                e.set_item("position_distance", p.position_distance)?;
                e.set_item("tilt_normal", p.tilt.map(|t| t.to_vec()))?;
                e.set_item("tilt_distance", p.tilt_distance.map(|t| t.to_vec()))?;
                e.set_item("angle", p.angle)?;
                e.set_item(
                    "structured_tilt_distance",
                    p.structured_tilt_distance.to_vec(),
                )?;
                e.set_item("tilt_identified", p.tilt_identified())?;
                d.set_item("planar", e)?;
            }
            None => d.set_item("planar", py.None())?,
        }
        d.set_item("samples", diag.samples)?;
        d.set_item("task_free", diag.task_free)?;
        d.set_item("text", diag.to_string())?;
        Ok(d)
    }

    /// `A(x)`: `(s, n)` for a state `(d,)`, `(T, s, n)` for states `(T, d)`; for precomputed
    /// regressors give `phi_a=` (and `phi_b=`) instead of `x`.
    #[pyo3(name = "A", signature = (x=None, *, phi_a=None, phi_b=None))]
    fn a<'py>(
        &self,
        py: Python<'py>,
        x: Option<&Bound<'py, PyAny>>,
        phi_a: Option<&Bound<'py, PyAny>>,
        phi_b: Option<&Bound<'py, PyAny>>,
    ) -> PyRes<Bound<'py, PyAny>> {
        let (s, n) = (self.rows(), self.action_dim());
        let (out, t, single) = self.at_states(py, x, phi_a, phi_b, s * n, |ws, o| {
            o.copy_from_slice(ws.a())
        })?;
        stacked(py, out, t, &[s, n], single)
    }

    /// `b(x)`: `(s,)` or `(T, s)` (zero for a `b = 0` fit).
    #[pyo3(signature = (x=None, *, phi_a=None, phi_b=None))]
    fn b<'py>(
        &self,
        py: Python<'py>,
        x: Option<&Bound<'py, PyAny>>,
        phi_a: Option<&Bound<'py, PyAny>>,
        phi_b: Option<&Bound<'py, PyAny>>,
    ) -> PyRes<Bound<'py, PyAny>> {
        let s = self.rows();
        let (out, t, single) =
            self.at_states(py, x, phi_a, phi_b, s, |ws, o| o.copy_from_slice(ws.b()))?;
        stacked(py, out, t, &[s], single)
    }

    /// The null-space projector `N(x) = I - A⁺A` (eq 2): `(n, n)` or `(T, n, n)`.
    #[pyo3(name = "N", signature = (x=None, *, phi_a=None, phi_b=None))]
    fn null_space<'py>(
        &self,
        py: Python<'py>,
        x: Option<&Bound<'py, PyAny>>,
        phi_a: Option<&Bound<'py, PyAny>>,
        phi_b: Option<&Bound<'py, PyAny>>,
    ) -> PyRes<Bound<'py, PyAny>> {
        let n = self.action_dim();
        let (out, t, single) =
            self.at_states(py, x, phi_a, phi_b, n * n, |ws, o| ws.projector(o))?;
        stacked(py, out, t, &[n, n], single)
    }

    /// Splits actions into task and null-space parts (eqs 22-23): `(ts_u, ns_u)`, each
    /// `(T, n)`, with `ns_u = N(x) u`.
    #[pyo3(signature = (x, u, *, phi_a=None, phi_b=None))]
    fn split<'py>(
        &self,
        py: Python<'py>,
        x: Option<&Bound<'py, PyAny>>,
        u: &Bound<'py, PyAny>,
        phi_a: Option<&Bound<'py, PyAny>>,
        phi_b: Option<&Bound<'py, PyAny>>,
    ) -> PyRes<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let n = self.action_dim();
        let (ts, ns) = self.on_samples(py, x, u, phi_a, phi_b, |m, s| {
            m.split(s)
                .map(|(a, b)| (rows_of(a.as_ref()), rows_of(b.as_ref())))
        })?;
        let t = ts.len() / n.max(1);
        Ok((
            stacked(py, ts, t, &[n], false)?,
            stacked(py, ns, t, &[n], false)?,
        ))
    }

    /// `J1` (eq 13) on `(x, u)`: the mean `‖Â u - b̂‖²` with Note 1's orthonormal rows.
    #[pyo3(signature = (x, u, *, phi_a=None, phi_b=None))]
    fn j1(
        &self,
        py: Python<'_>,
        x: Option<&Bound<'_, PyAny>>,
        u: &Bound<'_, PyAny>,
        phi_a: Option<&Bound<'_, PyAny>>,
        phi_b: Option<&Bound<'_, PyAny>>,
    ) -> PyRes<f64> {
        self.on_samples(py, x, u, phi_a, phi_b, |m, s| m.j1(s))
    }

    fn __repr__(&self) -> String {
        format!(
            "ConstraintModel(regressor='{}', s={}, n={})",
            self.regressor(),
            self.rows(),
            self.action_dim()
        )
    }
}

/// The sample-level operations of a model, object-safe.
pub(crate) trait AnyModel: Sync {
    fn split(&self, s: &Samples<'_>) -> capl::constraint::Result<(Mat<f64>, Mat<f64>)>;
    fn j1(&self, s: &Samples<'_>) -> capl::constraint::Result<f64>;
}

impl<R: ConstraintRegressor> AnyModel for RsModel<R> {
    fn split(&self, s: &Samples<'_>) -> capl::constraint::Result<(Mat<f64>, Mat<f64>)> {
        RsModel::split(self, s)
    }
    fn j1(&self, s: &Samples<'_>) -> capl::constraint::Result<f64> {
        RsModel::j1(self, s)
    }
}

impl ConstraintModel {
    /// Runs `f` on the samples `(x, u)` (or the precomputed regressors' indices).
    fn on_samples<T: Send>(
        &self,
        py: Python<'_>,
        x: Option<&Bound<'_, PyAny>>,
        u: &Bound<'_, PyAny>,
        phi_a: Option<&Bound<'_, PyAny>>,
        phi_b: Option<&Bound<'_, PyAny>>,
        f: impl Fn(&dyn AnyModel, &Samples<'_>) -> capl::constraint::Result<T> + Send + Sync,
    ) -> PyRes<T> {
        let (xs, t, d, _, table_model) = self.states(x, phi_a, phi_b)?;
        let u = Arg::new("u", u)?;
        let uv = u.samples(Some(self.action_dim()))?;
        if uv.len() != t {
            return Err(input(format!(
                "u: {} rows but there are {t} states",
                uv.len()
            )));
        }
        let xm = capl::linalg::faer::MatRef::from_column_major_slice(&xs, d, t);
        let samples = Samples::new(xm, uv.mat()).or_raise()?;
        let res = py.detach(|| match &table_model {
            Some(m) => f(m, &samples),
            None => with_model!(&self.fitted, m => f(m, &samples)),
        });
        res.map_err(|e| self.fail(e))
    }
}

/// Entries of a faer matrix in row-major order.
pub(crate) fn row_major(m: &Mat<f64>) -> Vec<f64> {
    let mut v = Vec::with_capacity(m.nrows() * m.ncols());
    for r in 0..m.nrows() {
        for c in 0..m.ncols() {
            v.push(m[(r, c)]);
        }
    }
    v
}
