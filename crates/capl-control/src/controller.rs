//! The controller: primary task (force-based, eqs 40-41, or geometric, eq 27), policy execution
//! (eqs 42-44), safety and the explicit state machine.

use capl_kinematics::nalgebra::Vector3;
use capl_kinematics::{ChainData, SerialChain, Wrench};
use capl_linalg::{DampingSchedule, PriorityInverse, RankTolerance, orthonormalise_constraint};
use capl_policy::{
    LinearFeatures, LinearPolicy, LoadedPolicy, LocallyWeightedFeatures, PlanarTaskPolicy,
    PlanarTaskScratch, PolicyWorkspace,
};

use crate::error::{ControlError, Result};

/// The primary task `A_o u = b_o` the policy runs under.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PrimaryTask {
    /// The force-based alignment task of §5 (eqs 40-41, 44) on an unknown surface, from the
    /// force/torque sensor.
    Force,
    /// The geometric alignment task of eq 27 on a known flat surface (the paper's Fig 10
    /// validation): `e = [nᵀ(p_T - p); nᵀx_T; nᵀy_T]`, `A_o = blockdiag(nᵀ) J_T` (eq 31),
    /// `b_o = -K_p e`. `normal` is the table's normal (either sign), `point` a point on it
    /// (for a pressed sponge: the plane the tool point should stay on).
    Geometric {
        /// Surface normal.
        normal: [f64; 3],
        /// A point of the plane the tool point keeps to.
        point: [f64; 3],
        /// Gain `K_p` (1/s).
        k_p: f64,
    },
}

/// Controller parameters. Units SI; defaults tuned in capl-sim against the default sponge
/// (3000 N/m) and sensor at 1 kHz.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// Desired contact force `f_c` (N). Default 6.
    pub f_c: f64,
    /// `K_P` of the force row (m/s per N). Default 0.004: with the sponge's 3000 N/m a
    /// force time constant of about 80 ms.
    pub k_force: f64,
    /// `K_P` of the two torque rows (rad/s per N m). Default 20.
    pub k_torque: f64,
    /// `K_D` of the force row (m per N), the derivative term against sponge vibration.
    /// Default 0.0001.
    pub kd_force: f64,
    /// `K_D` of the torque rows (rad per N m). Default 0.2.
    pub kd_torque: f64,
    /// Cut-off of the first-order low-pass filter on the wrench (Hz). Default 40.
    pub wrench_cutoff_hz: f64,
    /// Distance `d_S` from the sensor origin to the contact point (m). Default 0.06.
    pub d_s: f64,
    /// Contact is declared above this force (N). Default 1.
    pub contact_force: f64,
    /// Contact is lost below this force for [`lost_time`](Self::lost_time) (N). Default 0.3.
    pub lost_force: f64,
    /// Time below [`lost_force`](Self::lost_force) before re-approaching (s). Default 0.05.
    pub lost_time: f64,
    /// Safety force limit: above it, retreat then stop (N). Default 20.
    pub force_limit: f64,
    /// Approach speed along the tool axis (m/s). Default 0.02.
    pub approach_speed: f64,
    /// Retreat speed away from the surface (m/s). Default 0.05.
    pub retreat_speed: f64,
    /// Retreat duration before stopping (s). Default 0.4.
    pub retreat_time: f64,
    /// Longest run of invalid (NaN) wrench readings bridged by holding the last good one (s);
    /// beyond it the controller faults. Default 0.02.
    pub max_wrench_hold: f64,
    /// Fraction of each joint's velocity limit the command may use (the whole command is
    /// scaled to keep its direction). Default 0.9.
    pub velocity_margin: f64,
    /// Distance from a position limit (rad or m) inside which motion towards the limit is
    /// stopped. Default 0.03.
    pub position_margin: f64,
    /// Damping schedule: below this relative pivot of `T_o` (see
    /// [`PriorityInverse::compute`]) damping is applied. Default 1e-4.
    pub singular_pivot: f64,
    /// Damping schedule: the largest damping `λ_max`, reached at an exactly singular `T_o`:
    /// `λ = λ_max sqrt(1 - pivot / singular_pivot)`. Default 0.02.
    pub max_damping: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            f_c: 6.0,
            k_force: 0.004,
            k_torque: 20.0,
            kd_force: 0.0001,
            kd_torque: 0.2,
            wrench_cutoff_hz: 40.0,
            d_s: 0.06,
            contact_force: 1.0,
            lost_force: 0.3,
            lost_time: 0.05,
            force_limit: 20.0,
            approach_speed: 0.02,
            retreat_speed: 0.05,
            retreat_time: 0.4,
            max_wrench_hold: 0.02,
            velocity_margin: 0.9,
            position_margin: 0.03,
            singular_pivot: 1e-4,
            max_damping: 0.02,
        }
    }
}

/// The controller's state (observable through [`Command::mode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Moving along the tool axis towards the surface at a bounded speed, until contact.
    Approach,
    /// In contact: primary task plus the learnt policy.
    Wipe,
    /// The force limit was exceeded: moving away along the tool axis, then [`Mode::Stopped`].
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
    /// Joints stopped at a position limit this step (bit `j` for joint `j`).
    pub position_held: u32,
    /// Whether the wrench of this step was invalid and the last good one was used.
    pub wrench_held: bool,
}

#[allow(clippy::large_enum_variant)] // one per controller, built once
enum PolicyRun {
    Planar {
        policy: PlanarTaskPolicy,
        scratch: Box<PlanarTaskScratch>,
        secondary: Vec<f64>,
    },
    Linear {
        policy: LinearPolicy<LinearFeatures>,
        ws: PolicyWorkspace<()>,
    },
    LocallyWeighted {
        policy: LinearPolicy<LocallyWeightedFeatures<LinearFeatures>>,
        ws: Box<PolicyWorkspace<capl_policy::LocallyWeightedScratch<()>>>,
    },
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
/// Policy execution: for a planar-task policy `u = T_o⁻¹ [b_o; κ; γ]` with
/// `T_o = [A_o; J^z; J^η]` (eqs 42-43) through [`PriorityInverse`]; for the other policies
/// `u = A_o⁺ b_o + N_o π(q)`. Both with Note 1's orthonormalised `A_o`.
pub struct Controller {
    chain: SerialChain,
    data: ChainData,
    task: PrimaryTask,
    cfg: ControllerConfig,
    run: PolicyRun,
    n: usize,
    lower: Vec<f64>,
    upper: Vec<f64>,
    vmax: Vec<f64>,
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
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("task", &self.task)
            .field("mode", &self.mode)
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

impl Controller {
    /// A controller for `chain` (its tool point the contact point) running `policy` under
    /// `task`, starting in [`Mode::Approach`].
    ///
    /// # Errors
    /// [`ControlError::Config`] for invalid gains or limits, [`ControlError::PolicyShape`] when the
    /// policy does not fit the chain (state or action length).
    pub fn new(
        chain: SerialChain,
        policy: LoadedPolicy,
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
        let run = match policy {
            LoadedPolicy::PlanarTask(p) => {
                if p.features().dof() != n {
                    return Err(ControlError::PolicyShape {
                        expected: n,
                        found: p.features().dof(),
                    });
                }
                let scratch = Box::new(p.features().workspace());
                let m = p.features().secondary_dim();
                PolicyRun::Planar {
                    policy: p,
                    scratch,
                    secondary: vec![0.0; m],
                }
            }
            LoadedPolicy::Linear(p) => {
                check_shape(
                    capl_policy::PolicyFeatures::action_dim(p.features()),
                    capl_policy::PolicyFeatures::state_dim(p.features()),
                    n,
                )?;
                let ws = p.workspace();
                PolicyRun::Linear { policy: p, ws }
            }
            LoadedPolicy::LocallyWeighted(p) => {
                check_shape(
                    capl_policy::PolicyFeatures::action_dim(p.features()),
                    capl_policy::PolicyFeatures::state_dim(p.features()),
                    n,
                )?;
                let ws = Box::new(p.workspace());
                PolicyRun::LocallyWeighted { policy: p, ws }
            }
        };
        let m = match &run {
            PolicyRun::Planar { policy, .. } => policy.features().secondary_dim(),
            _ => 0,
        };
        let (mut lower, mut upper, mut vmax) = (Vec::new(), Vec::new(), Vec::new());
        for l in chain.limits() {
            lower.push(l.lower);
            upper.push(l.upper);
            vmax.push(l.velocity);
        }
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
    /// is dealt with).
    pub fn reset(&mut self) {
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

    fn fault(&mut self, kind: FaultKind) -> &Command {
        self.mode = Mode::Fault;
        self.cmd.mode = Mode::Fault;
        self.cmd.fault = Some(kind);
        self.cmd.u.fill(0.0);
        self.cmd.e_f = [0.0; 3];
        self.cmd.velocity_scale = 1.0;
        self.cmd.damping = 0.0;
        &self.cmd
    }

    fn zero(&mut self) -> &Command {
        self.cmd.mode = self.mode;
        self.cmd.u.fill(0.0);
        self.cmd.e_f = [0.0; 3];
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
        if matches!(self.mode, Mode::Fault | Mode::Stopped) {
            return Ok(self.zero());
        }
        if q.iter().any(|v| !v.is_finite()) {
            return Ok(self.fault(FaultKind::JointState));
        }
        // Wrench: validate, hold over short dropouts, move to the contact point, filter.
        let w = if wrench.is_finite() {
            self.bad_wrench_time = 0.0;
            self.last_good = *wrench;
            *wrench
        } else {
            self.bad_wrench_time += dt;
            if self.bad_wrench_time > self.cfg.max_wrench_hold {
                return Ok(self.fault(FaultKind::Wrench));
            }
            self.cmd.wrench_held = true;
            self.last_good
        };
        let at_contact = w.sensor_to_contact(self.cfg.d_s);
        if self.have_wrench {
            let tau = 1.0 / (std::f64::consts::TAU * self.cfg.wrench_cutoff_hz);
            let alpha = dt / (tau + dt);
            self.filtered.force += (at_contact.force - self.filtered.force) * alpha;
            self.filtered.torque += (at_contact.torque - self.filtered.torque) * alpha;
        } else {
            self.filtered = at_contact;
            self.have_wrench = true;
        }
        self.cmd.contact = self.filtered;
        // Alignment-frame quantities.
        let f_z = -self.filtered.force.z;
        let m_x = self.filtered.torque.x;
        let m_y = -self.filtered.torque.y;
        // Kinematics once per step: inside the policy's features for planar-task policies
        // (which evaluate [κ; γ] with them), in the controller's own buffers otherwise.
        let kin_ok = match &mut self.run {
            PolicyRun::Planar {
                policy,
                scratch,
                secondary,
            } => policy.secondary(scratch, q, secondary).is_ok(),
            _ => self.chain.tool_features(q, &mut self.data).is_ok(),
        };
        if !kin_ok {
            return Ok(self.fault(FaultKind::Evaluation));
        }
        // State transitions.
        match self.mode {
            Mode::Approach => {
                self.contact_for = if f_z >= self.cfg.contact_force {
                    self.contact_for + dt
                } else {
                    0.0
                };
                if self.contact_for >= 0.005 {
                    self.mode = Mode::Wipe;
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
                if self.retreat_for >= self.cfg.retreat_time {
                    self.mode = Mode::Stopped;
                    return Ok(self.zero());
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
            Mode::Approach => self.along_axis(self.cfg.approach_speed),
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
        Ok(&self.cmd)
    }

    /// `u = J⁺ [s z_T; 0]` (damped): translate along the tool axis at speed `s` (negative:
    /// away from the surface), keeping the orientation.
    fn along_axis(&mut self, speed: f64) -> bool {
        let n = self.n;
        let d = kinematics(&self.run, &self.data);
        let j = d.jacobian();
        for r in 0..6 {
            for c in 0..n {
                self.twist_jac[r * n + c] = j[(r, c)];
            }
        }
        if self
            .approach_inverse
            .compute(&[], 0, &self.twist_jac, self.cfg.max_damping)
            .is_err()
        {
            return false;
        }
        let z = kinematics(&self.run, &self.data).z_t();
        let twist = [speed * z.x, speed * z.y, speed * z.z, 0.0, 0.0, 0.0];
        self.approach_inverse
            .apply_secondary(&twist, &mut self.cmd.u);
        self.cmd.damping = self.cfg.max_damping;
        true
    }

    /// Builds `A_o`, `b_o` of the primary task (before Note 1, into `a_raw`, `b_raw`).
    fn primary(&mut self, f_z: f64, m_x: f64, m_y: f64, dt: f64) -> bool {
        let n = self.n;
        let d = kinematics(&self.run, &self.data);
        let j = d.jacobian();
        let (x, y, z) = (d.x_t(), d.y_t(), d.z_t());
        match self.task {
            PrimaryTask::Force => {
                // J_F = [-z_Tᵀ J_v; x_Tᵀ J_ω; -y_Tᵀ J_ω] (eq 41 in the alignment frame).
                for c in 0..n {
                    let v = Vector3::new(j[(0, c)], j[(1, c)], j[(2, c)]);
                    let w = Vector3::new(j[(3, c)], j[(4, c)], j[(5, c)]);
                    self.a_raw[c] = -z.dot(&v);
                    self.a_raw[n + c] = x.dot(&w);
                    self.a_raw[2 * n + c] = -y.dot(&w);
                }
                let e = [self.cfg.f_c - f_z, -m_x, -m_y];
                // ė_F by a filtered difference (same cut-off as the wrench).
                let tau = 1.0 / (std::f64::consts::TAU * self.cfg.wrench_cutoff_hz);
                let alpha = dt / (tau + dt);
                for i in 0..3 {
                    let raw = (e[i] - self.prev_e[i]) / dt;
                    self.de_f[i] += (raw - self.de_f[i]) * alpha;
                }
                self.prev_e = e;
                let kp = [self.cfg.k_force, self.cfg.k_torque, self.cfg.k_torque];
                let kd = [self.cfg.kd_force, self.cfg.kd_torque, self.cfg.kd_torque];
                for i in 0..3 {
                    self.b_raw[i] = -kp[i] * e[i] - kd[i] * self.de_f[i];
                }
                self.cmd.e_f = e;
            }
            PrimaryTask::Geometric { normal, point, k_p } => {
                let nrm = Vector3::from(normal).normalize();
                let jt = d.tool_jacobian();
                for r in 0..3 {
                    for c in 0..n {
                        self.a_raw[r * n + c] =
                            (0..3).map(|k| nrm[k] * jt[(3 * r + k, c)]).sum::<f64>();
                    }
                }
                let e = [
                    nrm.dot(&(d.tool_position() - Vector3::from(point))),
                    nrm.dot(&x),
                    nrm.dot(&y),
                ];
                for i in 0..3 {
                    self.b_raw[i] = -k_p * e[i];
                }
            }
        }
        true
    }

    /// Joints the command `u` drives into their position limit this step (bit mask).
    fn limited(&self, q: &[f64], dt: f64) -> u32 {
        let mut mask = 0u32;
        for j in 0..self.n.min(32) {
            let u = self.cmd.u[j];
            let near_upper = q[j] >= self.upper[j] - self.cfg.position_margin && u > 0.0;
            let near_lower = q[j] <= self.lower[j] + self.cfg.position_margin && u < 0.0;
            let would_pass = q[j] + dt * u > self.upper[j] || q[j] + dt * u < self.lower[j];
            if near_upper || near_lower || would_pass {
                mask |= 1 << j;
            }
        }
        mask
    }

    /// Primary task, then the policy; when the result drives joints into their position
    /// limits, those joints are frozen and the task and policy re-solved with the others (their
    /// columns removed from `A_o` and `J_s`), up to twice: the primary task keeps holding while
    /// an arm works along a limit, instead of being broken by a clipped joint.
    fn wipe(&mut self, q: &[f64], f_z: f64, m_x: f64, m_y: f64, dt: f64) -> bool {
        if !self.primary(f_z, m_x, m_y, dt) {
            return false;
        }
        let mut mask = 0u32;
        for _ in 0..3 {
            if !self.solve_masked(q, mask) {
                return false;
            }
            let more = self.limited(q, dt) & !mask;
            if more == 0 {
                break;
            }
            mask |= more;
        }
        self.cmd.position_held = mask;
        true
    }

    /// `u` from the primary task and the policy with the joints in `mask` frozen.
    fn solve_masked(&mut self, q: &[f64], mask: u32) -> bool {
        let n = self.n;
        let frozen = |c: usize| c < 32 && mask & (1 << c) != 0;
        for r in 0..3 {
            for c in 0..n {
                self.a[r * n + c] = if frozen(c) {
                    0.0
                } else {
                    self.a_raw[r * n + c]
                };
            }
        }
        self.b.copy_from_slice(&self.b_raw);
        let rank = match orthonormalise_constraint(
            &mut self.a,
            &mut self.b,
            n,
            RankTolerance::Relative(1e-6),
        ) {
            Ok(r) => r,
            Err(_) => return false,
        };
        let Self {
            run,
            inverse,
            cmd,
            a,
            b,
            pi,
            js,
            cfg,
            ..
        } = self;
        match run {
            PolicyRun::Planar {
                scratch, secondary, ..
            } => {
                // [κ; γ] and J_s were evaluated with the kinematics.
                js.copy_from_slice(scratch.j_s());
                for row in js.chunks_exact_mut(n) {
                    for (c, v) in row.iter_mut().enumerate() {
                        if frozen(c) {
                            *v = 0.0;
                        }
                    }
                }
                // Damping schedule on T_o (the policy's fit and evaluation use the same).
                let schedule = DampingSchedule {
                    singular_pivot: cfg.singular_pivot,
                    max_damping: cfg.max_damping,
                };
                let Ok(lambda) = inverse.compute_scheduled(a, rank, js, schedule) else {
                    return false;
                };
                cmd.damping = lambda;
                // u = E_b b̂ + E_s [κ; γ] (eq 43).
                inverse.apply_secondary(secondary, &mut cmd.u);
                let eb = inverse.e_b();
                for c in 0..n {
                    for k in 0..rank {
                        cmd.u[c] += eb[c * rank + k] * b[k];
                    }
                }
            }
            PolicyRun::Linear { policy, ws } => {
                if policy.evaluate(ws, q, pi).is_err() {
                    return false;
                }
                project(a, b, rank, n, pi, &mut cmd.u);
            }
            PolicyRun::LocallyWeighted { policy, ws } => {
                if policy.evaluate(ws, q, pi).is_err() {
                    return false;
                }
                project(a, b, rank, n, pi, &mut cmd.u);
            }
        }
        for c in 0..n {
            if frozen(c) {
                cmd.u[c] = 0.0;
            }
        }
        true
    }

    /// Velocity limits (the whole command scaled, keeping its direction) and position limits
    /// (motion towards a limit within the margin stopped, joint by joint).
    fn limit(&mut self, q: &[f64], dt: f64) {
        let n = self.n;
        for j in 0..n {
            let u = self.cmd.u[j];
            let near_upper = q[j] >= self.upper[j] - self.cfg.position_margin && u > 0.0;
            let near_lower = q[j] <= self.lower[j] + self.cfg.position_margin && u < 0.0;
            let would_pass = q[j] + dt * u > self.upper[j] || q[j] + dt * u < self.lower[j];
            if near_upper || near_lower || would_pass {
                self.cmd.u[j] = 0.0;
                self.cmd.position_held |= 1 << j.min(31);
            }
        }
        let mut scale = 1.0f64;
        for j in 0..n {
            let cap = self.cfg.velocity_margin * self.vmax[j];
            let u = self.cmd.u[j].abs();
            if u > cap {
                scale = scale.min(cap / u);
            }
        }
        if scale < 1.0 {
            self.cmd.u.iter_mut().for_each(|v| *v *= scale);
        }
        self.cmd.velocity_scale = scale;
    }
}

/// The kinematics of this step: the policy features' for planar-task policies, the
/// controller's own otherwise.
fn kinematics<'a>(run: &'a PolicyRun, own: &'a ChainData) -> &'a ChainData {
    match run {
        PolicyRun::Planar { scratch, .. } => scratch.chain_data(),
        _ => own,
    }
}

/// `u = Âᵀ b̂ + (I - ÂᵀÂ) π` for orthonormal rows `Â` (eq 2 with `A_o`, `b_o`).
fn project(a: &[f64], b: &[f64], rank: usize, n: usize, pi: &[f64], u: &mut [f64]) {
    u.copy_from_slice(pi);
    for k in 0..rank {
        let row = &a[k * n..(k + 1) * n];
        let c: f64 = row.iter().zip(pi).map(|(x, y)| x * y).sum::<f64>() - b[k];
        for (ui, ri) in u.iter_mut().zip(row) {
            *ui -= c * ri;
        }
    }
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

fn check_config(c: &ControllerConfig) -> Result<()> {
    let positive = [
        ("f_c", c.f_c),
        ("wrench_cutoff_hz", c.wrench_cutoff_hz),
        ("contact_force", c.contact_force),
        ("force_limit", c.force_limit),
        ("approach_speed", c.approach_speed),
        ("retreat_speed", c.retreat_speed),
        ("velocity_margin", c.velocity_margin),
        ("singular_pivot", c.singular_pivot),
        ("max_damping", c.max_damping),
    ];
    for (name, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return Err(ControlError::Config {
                name,
                value: v,
                hint: "must be finite and positive",
            });
        }
    }
    let non_negative = [
        ("k_force", c.k_force),
        ("k_torque", c.k_torque),
        ("kd_force", c.kd_force),
        ("kd_torque", c.kd_torque),
        ("d_s", c.d_s),
        ("lost_force", c.lost_force),
        ("lost_time", c.lost_time),
        ("retreat_time", c.retreat_time),
        ("max_wrench_hold", c.max_wrench_hold),
        ("position_margin", c.position_margin),
    ];
    for (name, v) in non_negative {
        if !(v.is_finite() && v >= 0.0) {
            return Err(ControlError::Config {
                name,
                value: v,
                hint: "must be finite and non-negative",
            });
        }
    }
    if c.force_limit <= c.f_c {
        return Err(ControlError::Config {
            name: "force_limit",
            value: c.force_limit,
            hint: "the safety force limit must exceed the desired contact force f_c",
        });
    }
    if c.velocity_margin > 1.0 {
        return Err(ControlError::Config {
            name: "velocity_margin",
            value: c.velocity_margin,
            hint: "a fraction of the velocity limits, at most 1",
        });
    }
    Ok(())
}
