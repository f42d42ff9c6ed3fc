//! The controller: primary task (force-based, eqs 40-41, or geometric, eq 27), policy execution
//! (eqs 42-44), safety and the explicit state machine.

mod limits;
mod tasks;
mod wrench;

use capl_kinematics::nalgebra::Vector3;
use capl_kinematics::{ChainData, SerialChain, Wrench};
use capl_linalg::PriorityInverse;
use capl_policy::LoadedPolicy;

use crate::config::{ControllerConfig, PrimaryTask, check_config};
use crate::error::{ControlError, Result};
use crate::policy::{ControlPolicy, from_model};

/// The controller's state (observable through [`Command::mode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Moving along the tool axis towards the surface at a bounded speed, until contact.
    Approach,
    /// In contact: primary task plus the learnt policy.
    Wipe,
    /// The force limit was exceeded: moving away along the tool axis until out of contact,
    /// then [`Mode::Stopped`].
    Retreat,
    /// Stopped after a retreat: zero command until [`Controller::reset`].
    Stopped,
    /// Invalid input (NaN/infinite joint state, or wrench invalid for too long): zero command
    /// until [`Controller::reset`].
    Fault,
}

/// Why the controller faulted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// A joint position was NaN or infinite.
    JointState,
    /// The wrench was invalid for longer than the hold time.
    Wrench,
    /// The policy or task could not be evaluated.
    Evaluation,
}

/// The output of one [`Controller::step`].
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// Joint velocities to send (finite, within the velocity limits).
    pub u: Vec<f64>,
    /// State after this step.
    pub mode: Mode,
    /// The fault, in [`Mode::Fault`].
    pub fault: Option<FaultKind>,
    /// Force-task error `e_F = [f_c - f_z; -m_x; -m_y]` (eq 40) of this step (zero outside
    /// [`Mode::Wipe`] with the force task).
    pub e_f: [f64; 3],
    /// Filtered contact wrench (tool axes, moments about the contact point).
    pub contact: Wrench,
    /// Factor applied to keep the velocity limits (1 = none).
    pub velocity_scale: f64,
    /// Damping `λ` used in `T_o⁻¹` (0 = none).
    pub damping: f64,
    /// Factor the policy ran at (ramp-in after contact times the slow-down above
    /// [`ControllerConfig::slow_force`]; 1 = full speed, 0 outside [`Mode::Wipe`]).
    pub policy_scale: f64,
    /// Factor applied to this step's change of command to keep the joints' acceleration and
    /// jerk limits (1 = none).
    pub rate_scale: f64,
    /// Joints stopped at a position limit this step (bit `j` for joint `j`).
    pub position_held: u32,
    /// Whether the wrench of this step was invalid and the last good one was used.
    pub wrench_held: bool,
}

/// The closed-loop controller (§5): every buffer is allocated in [`new`](Self::new);
/// [`step`](Self::step) does not allocate.
///
/// Conventions. The wiping tool's axis `z_T` points from the flange into the surface. The
/// paper writes eqs 40-41 in a frame whose `z` leaves the surface; capl applies them in the
/// alignment frame `(x_T, -y_T, -z_T)`, i.e. with `f_z` the pressing force (positive when
/// pressing), `m_x = M·x_T` and `m_y = -M·y_T` for the moment `M` the surface exerts on the
/// tool about the contact point, and
/// `J_F = [-z_Tᵀ J_v; x_Tᵀ J_ω; -y_Tᵀ J_ω]` (eq 41). Then `J_F u = -K_P e_F - K_D ė_F` drives
/// `f_z → f_c` and the misalignment torques to zero.
///
/// Policy execution ([`ControlPolicy`]): for secondary tasks (the planar-task policy)
/// `u = T_o⁻¹ [b_o; κ; γ]` with `T_o = [A_o; J^z; J^η]` (eqs 42-43) through
/// [`PriorityInverse`]; for joint-space policies `u = A_o⁺ b_o + N_o π(q)`. Both with Note 1's
/// orthonormalised `A_o`. `P` is any [`ControlPolicy`]; the default runs a model file's policy.
pub struct Controller<P: ControlPolicy = Box<dyn ControlPolicy>> {
    chain: SerialChain,
    data: ChainData,
    task: PrimaryTask,
    cfg: ControllerConfig,
    run: P,
    n: usize,
    lower: Vec<f64>,
    upper: Vec<f64>,
    vmax: Vec<f64>,
    amax: Vec<f64>,
    jmax: Vec<f64>,
    // Buffers.
    a: Vec<f64>,
    b: Vec<f64>,
    a_raw: Vec<f64>,
    b_raw: Vec<f64>,
    js: Vec<f64>,
    inverse: PriorityInverse,
    approach_inverse: PriorityInverse,
    twist_jac: Vec<f64>,
    pi: Vec<f64>,
    cmd: Command,
    // State.
    mode: Mode,
    filtered: Wrench,
    last_good: Wrench,
    have_wrench: bool,
    bad_wrench_time: f64,
    lost_for: f64,
    contact_for: f64,
    retreat_for: f64,
    prev_e: [f64; 3],
    de_f: [f64; 3],
    wipe_for: f64,
    u_prev: Vec<f64>,
    a_prev: Vec<f64>,
    u_pol: Vec<f64>,
    u_pol_prev: Vec<f64>,
}

impl<P: ControlPolicy> std::fmt::Debug for Controller<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("task", &self.task)
            .field("mode", &self.mode)
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

impl Controller {
    /// A controller for `chain` (its tool point the contact point) running a model file's
    /// `policy` under `task`, starting in [`Mode::Approach`].
    ///
    /// # Errors
    /// As [`with_policy`](Controller::with_policy).
    pub fn new(
        chain: SerialChain,
        policy: LoadedPolicy,
        task: PrimaryTask,
        cfg: ControllerConfig,
    ) -> Result<Self> {
        Self::with_policy(chain, from_model(policy), task, cfg)
    }
}

impl<P: ControlPolicy> Controller<P> {
    /// A controller for `chain` (its tool point the contact point) running any
    /// [`ControlPolicy`] under `task`, starting in [`Mode::Approach`].
    ///
    /// # Errors
    /// [`ControlError::Config`] for invalid gains or limits, [`ControlError::PolicyShape`] when the
    /// policy does not fit the chain (state or action length).
    pub fn with_policy(
        chain: SerialChain,
        policy: P,
        task: PrimaryTask,
        cfg: ControllerConfig,
    ) -> Result<Self> {
        check_config(&cfg)?;
        if let PrimaryTask::Geometric { normal, k_p, .. } = task {
            let norm = Vector3::from(normal).norm();
            if !(norm.is_finite() && norm > 0.0 && k_p.is_finite() && k_p >= 0.0) {
                return Err(ControlError::Config {
                    name: "geometric task normal / k_p",
                    value: norm,
                    hint: "a finite non-zero normal and a finite non-negative gain",
                });
            }
        }
        let n = chain.dof();
        check_shape(policy.action_dim(), policy.state_dim(), n)?;
        let run = policy;
        let m = run.secondary_dim();
        let (mut lower, mut upper, mut vmax) = (Vec::new(), Vec::new(), Vec::new());
        for l in chain.limits() {
            lower.push(l.lower);
            upper.push(l.upper);
            vmax.push(l.velocity);
        }
        let amax: Vec<f64> = vmax.iter().map(|v| v / cfg.acceleration_time).collect();
        let jmax: Vec<f64> = amax.iter().map(|a| a / cfg.jerk_time).collect();
        let data = chain.data();
        Ok(Self {
            data,
            task,
            cfg,
            run,
            n,
            lower,
            upper,
            vmax,
            amax,
            jmax,
            a: vec![0.0; 3 * n],
            b: vec![0.0; 3],
            a_raw: vec![0.0; 3 * n],
            b_raw: vec![0.0; 3],
            js: vec![0.0; m * n],
            inverse: PriorityInverse::new(3, m, n),
            approach_inverse: PriorityInverse::new(0, 6, n),
            twist_jac: vec![0.0; 6 * n],
            pi: vec![0.0; n],
            cmd: Command {
                u: vec![0.0; n],
                mode: Mode::Approach,
                fault: None,
                e_f: [0.0; 3],
                contact: Wrench::default(),
                velocity_scale: 1.0,
                damping: 0.0,
                policy_scale: 0.0,
                rate_scale: 1.0,
                position_held: 0,
                wrench_held: false,
            },
            mode: Mode::Approach,
            filtered: Wrench::default(),
            last_good: Wrench::default(),
            have_wrench: false,
            bad_wrench_time: 0.0,
            lost_for: 0.0,
            contact_for: 0.0,
            retreat_for: 0.0,
            prev_e: [0.0; 3],
            de_f: [0.0; 3],
            wipe_for: 0.0,
            u_prev: vec![0.0; n],
            a_prev: vec![0.0; n],
            u_pol: vec![0.0; n],
            u_pol_prev: vec![0.0; n],
            chain,
        })
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The primary task.
    pub fn task(&self) -> &PrimaryTask {
        &self.task
    }

    /// Back to [`Mode::Approach`] with cleared filters (after a fault or a stop, once the cause
    /// is dealt with and the arm is at rest: the rate limits start again from zero).
    pub fn reset(&mut self) {
        self.u_prev.fill(0.0);
        self.a_prev.fill(0.0);
        self.wipe_for = 0.0;
        self.mode = Mode::Approach;
        self.cmd.fault = None;
        self.have_wrench = false;
        self.bad_wrench_time = 0.0;
        self.lost_for = 0.0;
        self.contact_for = 0.0;
        self.retreat_for = 0.0;
        self.prev_e = [0.0; 3];
        self.de_f = [0.0; 3];
    }

    /// A fault stops at once (zero command): the robot's own safety decelerates the arm.
    fn fault(&mut self, kind: FaultKind) -> &Command {
        self.u_prev.fill(0.0);
        self.a_prev.fill(0.0);
        self.cmd.policy_scale = 0.0;
        self.cmd.rate_scale = 1.0;
        self.mode = Mode::Fault;
        self.cmd.mode = Mode::Fault;
        self.cmd.fault = Some(kind);
        self.cmd.u.fill(0.0);
        self.cmd.e_f = [0.0; 3];
        self.cmd.velocity_scale = 1.0;
        self.cmd.damping = 0.0;
        &self.cmd
    }

    /// The command of a halted controller: zero in [`Mode::Fault`]; in [`Mode::Stopped`] the
    /// last command brought to zero within the acceleration and jerk limits.
    fn zero(&mut self, dt: f64) -> &Command {
        self.cmd.mode = self.mode;
        self.cmd.u.fill(0.0);
        self.cmd.e_f = [0.0; 3];
        self.cmd.policy_scale = 0.0;
        if self.mode == Mode::Stopped {
            self.rate_limit(dt);
        } else {
            self.u_prev.fill(0.0);
            self.a_prev.fill(0.0);
        }
        &self.cmd
    }

    /// One control period: the joint positions `q`, the sensor reading `wrench` (sensor frame,
    /// moments about the sensor origin, the wrench the environment exerts on the tool) and the
    /// period `dt`. Returns the command. No allocation; never a NaN command.
    ///
    /// # Errors
    /// Never for bad values (they put the controller in [`Mode::Fault`] with a zero command);
    /// [`ControlError::Shape`] only for a `q` of the wrong length or a non-positive `dt`.
    pub fn step(&mut self, q: &[f64], wrench: &Wrench, dt: f64) -> Result<&Command> {
        let n = self.n;
        if q.len() != n {
            return Err(ControlError::Shape {
                what: "joint positions",
                expected: n,
                found: q.len(),
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ControlError::Config {
                name: "dt",
                value: dt,
                hint: "the control period must be finite and positive",
            });
        }
        self.cmd.position_held = 0;
        self.cmd.wrench_held = false;
        self.cmd.damping = 0.0;
        self.cmd.velocity_scale = 1.0;
        self.cmd.rate_scale = 1.0;
        self.cmd.policy_scale = 0.0;
        if matches!(self.mode, Mode::Fault | Mode::Stopped) {
            return Ok(self.zero(dt));
        }
        if q.iter().any(|v| !v.is_finite()) {
            return Ok(self.fault(FaultKind::JointState));
        }
        // Kinematics once per step: inside the policy's features for planar-task policies
        // (which evaluate [κ; γ] with them), in the controller's own buffers otherwise.
        let kin_ok = self.run.prepare(q).is_ok()
            && (self.run.kinematics().is_some()
                || self.chain.tool_features(q, &mut self.data).is_ok());
        if !kin_ok {
            return Ok(self.fault(FaultKind::Evaluation));
        }
        if !self.filter_wrench(wrench, dt) {
            return Ok(self.fault(FaultKind::Wrench));
        }
        // Alignment-frame quantities.
        let f_z = -self.filtered.force.z;
        let m_x = self.filtered.torque.x;
        let m_y = -self.filtered.torque.y;
        // State transitions.
        match self.mode {
            Mode::Approach => {
                self.contact_for = if f_z >= self.cfg.contact_force {
                    self.contact_for + dt
                } else {
                    0.0
                };
                if self.contact_for >= crate::config::CONTACT_CHECK_TIME {
                    self.mode = Mode::Wipe;
                    self.wipe_for = 0.0;
                    self.u_pol_prev.fill(0.0);
                    self.lost_for = 0.0;
                    self.prev_e = [self.cfg.f_c - f_z, -m_x, -m_y];
                    self.de_f = [0.0; 3];
                }
            }
            Mode::Wipe => {
                self.lost_for = if f_z < self.cfg.lost_force {
                    self.lost_for + dt
                } else {
                    0.0
                };
                if self.lost_for >= self.cfg.lost_time {
                    self.mode = Mode::Approach;
                    self.contact_for = 0.0;
                }
            }
            Mode::Retreat => {
                self.retreat_for += dt;
                let clear = f_z < self.cfg.lost_force;
                if (self.retreat_for >= self.cfg.retreat_time && clear)
                    || self.retreat_for >= 10.0 * self.cfg.retreat_time
                {
                    self.mode = Mode::Stopped;
                    return Ok(self.zero(dt));
                }
            }
            Mode::Stopped | Mode::Fault => {}
        }
        if f_z > self.cfg.force_limit && self.mode != Mode::Retreat {
            self.mode = Mode::Retreat;
            self.retreat_for = 0.0;
        }
        self.cmd.mode = self.mode;
        self.cmd.e_f = [0.0; 3];
        let ok = match self.mode {
            Mode::Approach => self.along_axis(self.cfg.safe_approach_speed()),
            Mode::Retreat => self.along_axis(-self.cfg.retreat_speed),
            Mode::Wipe => self.wipe(q, f_z, m_x, m_y, dt),
            Mode::Stopped | Mode::Fault => unreachable!("handled above"),
        };
        if !ok {
            return Ok(self.fault(FaultKind::Evaluation));
        }
        self.limit(q, dt);
        if self.cmd.u.iter().any(|v| !v.is_finite()) {
            return Ok(self.fault(FaultKind::Evaluation));
        }
        self.rate_limit(dt);
        self.hard_limits(q, dt);
        Ok(&self.cmd)
    }
}

/// The kinematics of this step: the policy's when it computed them, the controller's own
/// otherwise.
fn kinematics<'a, P: ControlPolicy>(run: &'a P, own: &'a ChainData) -> &'a ChainData {
    run.kinematics().unwrap_or(own)
}

fn check_shape(action: usize, state: usize, n: usize) -> Result<()> {
    if action != n || state != n {
        return Err(ControlError::PolicyShape {
            expected: n,
            found: if action != n { action } else { state },
        });
    }
    Ok(())
}
