//! What the controller runs: any policy behind [`ControlPolicy`], with the two forms of §5
//! (a joint-space `π(q)`, or secondary tasks on the surface) and the model file's policies.

use capl_kinematics::ChainData;
use capl_policy::{LoadedPolicy, PlanarTaskPolicy, PlanarTaskScratch, Policy, PolicyError};

/// A policy as the controller executes it, at the chain's joint positions `q`.
///
/// Two forms (§5):
/// - a joint-space policy `π(q)` ([`secondary_dim`](Self::secondary_dim) 0), run as
///   `u = A_o⁺ b_o + N_o π(q)` with the primary task `A_o u = b_o`;
/// - secondary tasks `J_s u = σ(q)` (`m` rows: the planar-task policy's `[κ; γ]` with
///   `J_s = [J^z; J^η]`, eq 42), run as `u = T_o⁻¹ [b_o; σ]` with `T_o = [A_o; J_s]` (eq 43).
///
/// Implement it for a policy of your own (or wrap any [`capl_policy::Policy`] in
/// [`JointSpace`]); [`Controller::with_policy`](crate::Controller::with_policy) runs it. The
/// controller calls [`prepare`](Self::prepare) once per step, then [`pi`](Self::pi) or
/// [`secondary`](Self::secondary); none of them may allocate. `Send + Sync`, so a controller
/// can move to (or be shared with) the control thread.
pub trait ControlPolicy: Send + Sync {
    /// Length of the state the policy reads (the controller passes `q`: must be `n`).
    fn state_dim(&self) -> usize;

    /// Length `n` of the action.
    fn action_dim(&self) -> usize;

    /// Rows `m` of the secondary tasks; 0 (the default) for a joint-space policy.
    fn secondary_dim(&self) -> usize {
        0
    }

    /// Evaluates what this step needs at `q`, before the primary task is built. Default:
    /// nothing.
    ///
    /// # Errors
    /// Whatever the policy cannot evaluate: the controller then faults.
    fn prepare(&mut self, q: &[f64]) -> Result<(), PolicyError> {
        let _ = q;
        Ok(())
    }

    /// The tool kinematics at the `q` of the last [`prepare`](Self::prepare) (FK, `J`, `J_T`),
    /// when the policy computed them, so that the controller does not compute them twice.
    /// Default `None`: the controller computes its own.
    fn kinematics(&self) -> Option<&ChainData> {
        None
    }

    /// Writes `π(q)` into `out` (length `n`). Called for joint-space policies only.
    ///
    /// # Errors
    /// Whatever the policy cannot evaluate: the controller then faults.
    fn pi(&mut self, q: &[f64], out: &mut [f64]) -> Result<(), PolicyError>;

    /// `J_s` (`m x n`, row-major) and `σ(q)` (`m`) of the last [`prepare`](Self::prepare).
    /// Called for secondary-task policies only. Default: empty.
    fn secondary(&self) -> (&[f64], &[f64]) {
        (&[], &[])
    }
}

impl<T: ControlPolicy + ?Sized> ControlPolicy for Box<T> {
    fn state_dim(&self) -> usize {
        (**self).state_dim()
    }
    fn action_dim(&self) -> usize {
        (**self).action_dim()
    }
    fn secondary_dim(&self) -> usize {
        (**self).secondary_dim()
    }
    fn prepare(&mut self, q: &[f64]) -> Result<(), PolicyError> {
        (**self).prepare(q)
    }
    fn kinematics(&self) -> Option<&ChainData> {
        (**self).kinematics()
    }
    fn pi(&mut self, q: &[f64], out: &mut [f64]) -> Result<(), PolicyError> {
        (**self).pi(q, out)
    }
    fn secondary(&self) -> (&[f64], &[f64]) {
        (**self).secondary()
    }
}

/// Any [`capl_policy::Policy`] of the joint positions, run as `u = A_o⁺ b_o + N_o π(q)`.
pub struct JointSpace<P: Policy> {
    policy: P,
    ws: P::Workspace,
}

impl<P: Policy> JointSpace<P> {
    /// Wraps `policy` with its workspace.
    pub fn new(policy: P) -> Self {
        let ws = policy.workspace();
        Self { policy, ws }
    }

    /// The policy.
    pub fn policy(&self) -> &P {
        &self.policy
    }
}

impl<P: Policy> ControlPolicy for JointSpace<P>
where
    P::Workspace: Sync,
{
    fn state_dim(&self) -> usize {
        self.policy.state_dim()
    }
    fn action_dim(&self) -> usize {
        self.policy.action_dim()
    }
    fn pi(&mut self, q: &[f64], out: &mut [f64]) -> Result<(), PolicyError> {
        self.policy.evaluate(&mut self.ws, q, out)
    }
}

/// The planar-task policy of §4.2, run as `u = T_o⁻¹ [b_o; κ; γ]` (eqs 42-43); its features
/// evaluate the tool kinematics, which the controller reuses.
pub struct PlanarTask {
    policy: PlanarTaskPolicy,
    scratch: Box<PlanarTaskScratch>,
    sigma: Vec<f64>,
}

impl PlanarTask {
    /// Wraps `policy` with its scratch.
    pub fn new(policy: PlanarTaskPolicy) -> Self {
        let scratch = Box::new(policy.features().workspace());
        let sigma = vec![0.0; policy.features().secondary_dim()];
        Self {
            policy,
            scratch,
            sigma,
        }
    }
}

impl ControlPolicy for PlanarTask {
    fn state_dim(&self) -> usize {
        self.policy.features().dof()
    }
    fn action_dim(&self) -> usize {
        self.policy.features().dof()
    }
    fn secondary_dim(&self) -> usize {
        self.sigma.len()
    }
    fn prepare(&mut self, q: &[f64]) -> Result<(), PolicyError> {
        self.policy.secondary(&mut self.scratch, q, &mut self.sigma)
    }
    fn kinematics(&self) -> Option<&ChainData> {
        Some(self.scratch.chain_data())
    }
    fn pi(&mut self, _: &[f64], _: &mut [f64]) -> Result<(), PolicyError> {
        Err(PolicyError::InvalidOption {
            name: "planar-task policy",
            value: 0.0,
            hint: "runs through its secondary tasks, not a joint-space π(q)",
        })
    }
    fn secondary(&self) -> (&[f64], &[f64]) {
        (self.scratch.j_s(), &self.sigma)
    }
}

/// The policy of a model file, ready to run.
pub fn from_model(policy: LoadedPolicy) -> Box<dyn ControlPolicy> {
    match policy {
        LoadedPolicy::PlanarTask(p) => Box::new(PlanarTask::new(p)),
        LoadedPolicy::Linear(p) => Box::new(JointSpace::new(p)),
        LoadedPolicy::LocallyWeighted(p) => Box::new(JointSpace::new(p)),
    }
}
