//! Regressors `Φ_A(x)` and `Φ_b(x)` of the linear-in-parameter constraint model
//! `A(x) = w_A Φ_A(x)`, `b(x) = w_b Φ_b(x)` (eqs 15-16).

use std::borrow::Cow;

use capl_kinematics::{ChainData, SerialChain};
use capl_linalg::faer::MatMut;

use crate::error::{ConstraintError, Result};

/// Evaluates `Φ_A(x)` (`w_A x n`) and `Φ_b(x)` (`w_b`) for one state into caller-owned buffers.
///
/// Implementations keep whatever scratch they need in [`Workspace`](Self::Workspace), created
/// once by [`workspace`](Self::workspace), so [`evaluate`](Self::evaluate) never allocates: it
/// runs for every sample of every demonstration and every window of a similarity analysis.
///
/// `w_b = 0` means the task is `b = 0` (the scaled SVD of §3.2 is then used).
pub trait ConstraintRegressor: Send + Sync {
    /// Per-thread scratch for [`evaluate`](Self::evaluate).
    type Workspace: Send;

    /// A short name for messages and reports (e.g. `"planar-surface"`), which every fit's
    /// [`ConstraintDiagnosis`](crate::ConstraintDiagnosis) keeps: a fixed name is
    /// [`Cow::Borrowed`], so that costs no allocation per estimate.
    fn name(&self) -> Cow<'static, str>;

    /// Required length of the state `x`, or `None` when any length is accepted.
    fn state_dim(&self) -> Option<usize>;

    /// Length `n` of the action `u` (columns of `Φ_A`).
    fn action_dim(&self) -> usize;

    /// Rows of `Φ_A` (`w_A`).
    fn w_a(&self) -> usize;

    /// Length of `Φ_b` (`w_b`; 0 for `b = 0`).
    fn w_b(&self) -> usize;

    /// Fresh scratch for [`evaluate`](Self::evaluate).
    fn workspace(&self) -> Self::Workspace;

    /// What this regressor states about the form of `Φ_A` and `Φ_b` ([`RegressorForm`]); the
    /// estimators choose their solver from it. Default [`RegressorForm::StateDependent`].
    fn form(&self) -> RegressorForm {
        RegressorForm::StateDependent
    }

    /// Whether `Φ_A` is eq 29's `J_T = [J_p; J_x; J_y]` of a tool on a flat surface (9 rows),
    /// so that the learnt rows imply surface normals ([`PlanarNormals`](crate::PlanarNormals),
    /// reported in the diagnosis). Default `false`.
    fn is_planar_surface(&self) -> bool {
        false
    }

    /// Writes `Φ_A(x)` into `phi_a` (`w_A x n`) and `Φ_b(x)` into `phi_b` (`w_b`).
    ///
    /// Callers guarantee the buffer sizes and, when [`state_dim`](Self::state_dim) is `Some`,
    /// the length of `x`.
    ///
    /// # Errors
    /// Whatever the regressor cannot evaluate (e.g. a kinematics error).
    fn evaluate(
        &self,
        ws: &mut Self::Workspace,
        x: &[f64],
        phi_a: MatMut<'_, f64>,
        phi_b: &mut [f64],
    ) -> Result<()>;

    /// The chain and its tool features at the state of the last successful
    /// [`evaluate`](Self::evaluate) into `ws`, for a regressor built on a chain's tool features
    /// ([`PlanarSurface`]): a caller that needs the same chain's features at the same state
    /// reads them here instead of computing them again. Default `None`.
    fn kinematics<'w>(
        &'w self,
        ws: &'w Self::Workspace,
    ) -> Option<(&'w SerialChain, &'w ChainData)> {
        let _ = ws;
        None
    }
}

/// The form of `Φ_A(x)` and `Φ_b(x)` a [`ConstraintRegressor`] states, from which the estimators
/// choose their solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum RegressorForm {
    /// `Φ_A` and `Φ_b` depend on the state: the general closed form (eqs 17-21).
    #[default]
    StateDependent,
    /// The same `Φ_A` and `Φ_b` at every state: the statistics take one evaluation per block of
    /// samples.
    StateIndependent,
    /// `Φ_A = I_n` and `Φ_b` empty (`task: false`) or `[1]` (`task: true`) at every state (§6.1,
    /// [`Constant`]): `w_A = n`, `w_b = task as usize`, and the estimate reduces to the action
    /// moments (solved with fixed-size storage when `n ≤ 3`).
    Identity {
        /// Whether the constant task `Φ_b = [1]` is included.
        task: bool,
    },
}

impl RegressorForm {
    /// `true` unless `Φ` depends on the state.
    pub fn is_state_independent(self) -> bool {
        !matches!(self, Self::StateDependent)
    }
}

/// A state-independent constraint: `Φ_A = I_n` (§6.1), so `A = w_A` is a constant `s x n`
/// matrix; optionally a constant task `Φ_b = [1]`, so `b = w_b` is constant too.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Constant {
    n: usize,
    task: bool,
}

impl Constant {
    /// `Φ_A = I_n`, no task (`b = 0`): the §6.1 particle on planes through the origin.
    pub fn new(n: usize) -> Self {
        Self { n, task: false }
    }

    /// `Φ_A = I_n` and `Φ_b = [1]`: a constant constraint with a constant task `A u = b`.
    pub fn with_constant_task(n: usize) -> Self {
        Self { n, task: true }
    }

    /// Whether the constant task `Φ_b = [1]` is included.
    pub fn has_task(&self) -> bool {
        self.task
    }
}

impl ConstraintRegressor for Constant {
    type Workspace = ();

    fn name(&self) -> Cow<'static, str> {
        Cow::Borrowed(if self.task {
            "constant+task"
        } else {
            "constant"
        })
    }

    fn state_dim(&self) -> Option<usize> {
        None
    }

    fn action_dim(&self) -> usize {
        self.n
    }

    fn w_a(&self) -> usize {
        self.n
    }

    fn w_b(&self) -> usize {
        usize::from(self.task)
    }

    fn workspace(&self) {}

    fn form(&self) -> RegressorForm {
        RegressorForm::Identity { task: self.task }
    }

    fn evaluate(
        &self,
        _ws: &mut (),
        _x: &[f64],
        mut phi_a: MatMut<'_, f64>,
        phi_b: &mut [f64],
    ) -> Result<()> {
        phi_a.fill(0.0);
        for i in 0..self.n {
            phi_a[(i, i)] = 1.0;
        }
        if self.task {
            phi_b[0] = 1.0;
        }
        Ok(())
    }
}

/// The planar-surface regressors of §4.1 for a serial arm: `Φ_A = J_T(q)` (eq 29, `9 x n`: the
/// derivatives of the tool position and of the tool axes `x_T`, `y_T`) and, with the task term,
/// `Φ_b = [p_T; x_T; y_T; 1]` (eq 30, 10 entries). The state `x` is the joint position `q`.
///
/// On a flat surface with normal `n` the true constraint is `A = blockdiag(nᵀ, nᵀ, nᵀ) J_T`
/// (eq 31) and a linear alignment controller gives `b = w_b Φ_b`: the model is exact, with
/// `s = 3` constraints.
#[derive(Debug, Clone)]
pub struct PlanarSurface {
    chain: SerialChain,
    task: bool,
}

impl PlanarSurface {
    /// `Φ_A = J_T` and `Φ_b = [p_T; x_T; y_T; 1]` (`b ≠ 0`: the demonstrator's alignment
    /// controller is learnt too; the constraint GEVP is used).
    pub fn new(chain: SerialChain) -> Self {
        Self { chain, task: true }
    }

    /// `Φ_A = J_T` only (`b = 0`: demonstrations start on the surface, the paper's recommended
    /// practice in §4.1; the scaled SVD is used).
    pub fn without_task(chain: SerialChain) -> Self {
        Self { chain, task: false }
    }

    /// The kinematic chain (with its tool transform: the tool point is the wiping contact).
    pub fn chain(&self) -> &SerialChain {
        &self.chain
    }

    /// Whether `Φ_b` is included.
    pub fn has_task(&self) -> bool {
        self.task
    }
}

impl ConstraintRegressor for PlanarSurface {
    type Workspace = ChainData;

    fn is_planar_surface(&self) -> bool {
        true
    }

    fn name(&self) -> Cow<'static, str> {
        Cow::Borrowed(if self.task {
            "planar-surface"
        } else {
            "planar-surface (b = 0)"
        })
    }

    fn state_dim(&self) -> Option<usize> {
        Some(self.chain.dof())
    }

    fn action_dim(&self) -> usize {
        self.chain.dof()
    }

    fn w_a(&self) -> usize {
        9
    }

    fn w_b(&self) -> usize {
        if self.task { 10 } else { 0 }
    }

    fn workspace(&self) -> ChainData {
        self.chain.data()
    }

    fn evaluate(
        &self,
        ws: &mut ChainData,
        x: &[f64],
        mut phi_a: MatMut<'_, f64>,
        phi_b: &mut [f64],
    ) -> Result<()> {
        self.chain.tool_features(x, ws)?;
        let jt = ws.tool_jacobian();
        for (j, src) in jt.as_slice().chunks_exact(9).enumerate() {
            let mut dst = phi_a.as_mut().col_mut(j);
            // A fixed-size copy of contiguous columns (inlined moves, not a `memcpy` call whose
            // wide stores the statistics' loads right after could not forward from).
            let fixed = dst
                .as_mut()
                .try_as_col_major_mut()
                .and_then(|d| <&mut [f64; 9]>::try_from(d.as_slice_mut()).ok());
            if let (Some(d), Ok(src)) = (fixed, <&[f64; 9]>::try_from(src)) {
                *d = *src;
                continue;
            }
            for (i, &v) in src.iter().enumerate() {
                dst[i] = v;
            }
        }
        if self.task {
            phi_b.copy_from_slice(ws.phi_b().as_slice());
        }
        Ok(())
    }

    fn kinematics<'w>(&'w self, ws: &'w ChainData) -> Option<(&'w SerialChain, &'w ChainData)> {
        Some((&self.chain, ws))
    }
}

/// Signature of the closure behind [`FnRegressor`]: `(x, Φ_A, Φ_b)`.
pub type RegressorFn = dyn Fn(&[f64], MatMut<'_, f64>, &mut [f64]) + Send + Sync;

/// User regressors from a closure `f(x, Φ_A, Φ_b)` that fills `Φ_A` (`w_A x n`) and `Φ_b`
/// (`w_b`). The closure must not allocate if the caller cares about a zero-allocation loop.
pub struct FnRegressor {
    name: Cow<'static, str>,
    state_dim: Option<usize>,
    n: usize,
    w_a: usize,
    w_b: usize,
    f: Box<RegressorFn>,
}

impl std::fmt::Debug for FnRegressor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FnRegressor")
            .field("name", &self.name)
            .field("state_dim", &self.state_dim)
            .field("n", &self.n)
            .field("w_a", &self.w_a)
            .field("w_b", &self.w_b)
            .finish_non_exhaustive()
    }
}

impl FnRegressor {
    /// A regressor named `name` (a `&'static str` or a `String`) for actions of length `n`, with `w_a` rows of `Φ_A` and `w_b`
    /// entries of `Φ_b`, accepting states of length `state_dim` (`None`: any).
    ///
    /// # Errors
    /// [`ConstraintError::InvalidOption`] when `n` or `w_a` is zero.
    pub fn new(
        name: impl Into<Cow<'static, str>>,
        state_dim: Option<usize>,
        n: usize,
        w_a: usize,
        w_b: usize,
        f: impl Fn(&[f64], MatMut<'_, f64>, &mut [f64]) + Send + Sync + 'static,
    ) -> Result<Self> {
        for (name, v) in [("n", n), ("w_a", w_a)] {
            if v == 0 {
                return Err(ConstraintError::InvalidOption {
                    name,
                    value: 0.0,
                    hint: "the action and Φ_A need at least one entry",
                });
            }
        }
        Ok(Self {
            name: name.into(),
            state_dim,
            n,
            w_a,
            w_b,
            f: Box::new(f),
        })
    }
}

impl ConstraintRegressor for FnRegressor {
    type Workspace = ();

    fn name(&self) -> Cow<'static, str> {
        self.name.clone()
    }

    fn state_dim(&self) -> Option<usize> {
        self.state_dim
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
        _ws: &mut (),
        x: &[f64],
        phi_a: MatMut<'_, f64>,
        phi_b: &mut [f64],
    ) -> Result<()> {
        (self.f)(x, phi_a, phi_b);
        Ok(())
    }
}
