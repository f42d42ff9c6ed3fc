//! The arm: integrates joint-velocity commands through a servo model (ideal, a velocity
//! interface with lag, or a position interface's PD loop), a command latency and the drives'
//! acceleration and torque-rate limits, and enforces the joint limits, reporting every clamp.

use capl_kinematics::{ChainData, SerialChain};

use crate::error::{Result, SimError};

/// What the last [`KinematicRobot::step`] had to change in the command.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClampReport {
    /// Joints whose commanded velocity exceeded the velocity limit (clamped to it).
    pub velocity: Vec<usize>,
    /// Joints that would have passed a position limit (held at it, velocity zeroed).
    pub position: Vec<usize>,
    /// Joints whose drive hit its acceleration or torque-rate limit.
    pub acceleration: Vec<usize>,
}

impl ClampReport {
    /// No clamp happened.
    pub fn is_empty(&self) -> bool {
        self.velocity.is_empty() && self.position.is_empty() && self.acceleration.is_empty()
    }

    fn clear(&mut self) {
        self.velocity.clear();
        self.position.clear();
        self.acceleration.clear();
    }
}

/// Counts of clamps over a whole run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClampCounts {
    /// Joint-steps with a velocity clamp.
    pub velocity: usize,
    /// Joint-steps with a position clamp.
    pub position: usize,
    /// Joint-steps at an acceleration or torque-rate limit.
    pub acceleration: usize,
}

/// How the joints follow the controller's joint-velocity command `u`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Servo {
    /// At once: the joint velocity is the command.
    Ideal,
    /// A velocity interface: the joint velocity follows the command with a first-order lag,
    /// `q̇ ← q̇ + (u - q̇)(1 - e^{-dt/τ})`.
    Velocity {
        /// Time constant `τ` (s).
        time_constant: f64,
    },
    /// A position interface: the command is integrated into a position target `q_d ← q_d + u
    /// dt` that a PD loop tracks, `q̈ = kp (q_d - q) - kv q̇` (gains per unit inertia, gravity
    /// compensated; integrated implicitly). It follows a ramp `kv / kp` seconds late.
    Position {
        /// Stiffness per unit inertia (1/s²).
        kp: f64,
        /// Damping per unit inertia (1/s).
        kv: f64,
    },
}

impl Servo {
    /// The default position servo: critically damped at 8 Hz (`kp` = 2500 /s², `kv` = 100 /s),
    /// a bandwidth of `kp/(2π kv)` = 4 Hz.
    pub const POSITION: Servo = Servo::Position {
        kp: 2500.0,
        kv: 100.0,
    };

    /// The default velocity servo: the same 4 Hz bandwidth (`τ` = 0.04 s).
    pub const VELOCITY: Servo = Servo::Velocity {
        time_constant: 0.04,
    };
}

/// The robot's side of the loop: servo, latency and drive limits.
///
/// [`Default`] is a typical position-interface industrial arm streamed at 1 kHz: a critically
/// damped PD position loop at 8 Hz (`kp` = 2500 /s², `kv` = 100 /s, so 40 ms of tracking lag
/// and a bandwidth of `kp/(2π kv)` = 4 Hz), 3 ms of command latency (plus the control period:
/// 4 ms from reading to acting), drives limited to 40 rad/s² and 4000 rad/s³.
/// [`ideal`](Self::ideal) is the arm that follows every command at once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotParams {
    /// The servo model.
    pub servo: Servo,
    /// Pure delay from a command's arrival to the drives acting on it (s); 0 to 0.1.
    pub latency: f64,
    /// The drives' acceleration limit (rad/s² or m/s²; infinite for none).
    pub max_acceleration: f64,
    /// The drives' torque-rate limit, as the rate of change of acceleration (rad/s³; infinite
    /// for none).
    pub max_torque_rate: f64,
}

impl Default for RobotParams {
    fn default() -> Self {
        Self {
            servo: Servo::POSITION,
            latency: 0.003,
            max_acceleration: 40.0,
            max_torque_rate: 4000.0,
        }
    }
}

impl RobotParams {
    /// The arm that follows every command at once: no lag, latency or drive limits.
    pub fn ideal() -> Self {
        Self {
            servo: Servo::Ideal,
            latency: 0.0,
            max_acceleration: f64::INFINITY,
            max_torque_rate: f64::INFINITY,
        }
    }

    /// The servo's bandwidth as a first-order lag (Hz): `1/(2π τ)` for a velocity interface,
    /// `kp/(2π kv)` for a position interface, infinite for the ideal arm. What a controller's
    /// gains are chosen from.
    pub fn bandwidth_hz(&self) -> f64 {
        match self.servo {
            Servo::Ideal => f64::INFINITY,
            Servo::Velocity { time_constant } => 1.0 / (std::f64::consts::TAU * time_constant),
            Servo::Position { kp, kv } => kp / (std::f64::consts::TAU * kv),
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value, hint| Err(SimError::InvalidParameter { name, value, hint });
        match self.servo {
            Servo::Ideal => {}
            Servo::Velocity { time_constant } => {
                if !(time_constant.is_finite() && time_constant > 0.0) {
                    return bad(
                        "servo time constant",
                        time_constant,
                        "must be finite and positive (s)",
                    );
                }
            }
            Servo::Position { kp, kv } => {
                if !(kp.is_finite() && kp > 0.0) {
                    return bad("servo kp", kp, "must be finite and positive (1/s²)");
                }
                if !(kv.is_finite() && kv > 0.0) {
                    return bad("servo kv", kv, "must be finite and positive (1/s)");
                }
            }
        }
        if !(self.latency.is_finite() && (0.0..=0.1).contains(&self.latency)) {
            return bad("robot latency", self.latency, "from 0 to 0.1 s");
        }
        for (name, v) in [
            ("robot max acceleration", self.max_acceleration),
            ("robot max torque rate", self.max_torque_rate),
        ] {
            if v.is_nan() || v <= 0.0 {
                return bad(name, v, "must be positive (inf for none)");
            }
        }
        Ok(())
    }
}

/// An arm commanded in joint velocities at a fixed step. The command reaches the drives after
/// the [latency](RobotParams::latency), the [servo](Servo) turns it into joint motion within the
/// drives' acceleration and torque-rate limits, and the joint velocity is clamped to the
/// velocity limits and the position to the position limits, each joint separately (a
/// controller that must keep the direction of its command limits it itself, see
/// capl-control). With [`RobotParams::ideal`] (what [`new`](Self::new) builds):
/// `q ← q + dt · clamp(u)`. The kinematics are evaluated after every step.
#[derive(Debug, Clone)]
pub struct KinematicRobot {
    chain: SerialChain,
    data: ChainData,
    q: Vec<f64>,
    u: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    vmax: Vec<f64>,
    report: ClampReport,
    counts: ClampCounts,
    time: f64,
    params: RobotParams,
    /// Position target of a position servo.
    target: Vec<f64>,
    /// Joint accelerations of the last step.
    acc: Vec<f64>,
    /// Commands in flight: arrival times and the commands (`n` each), oldest first.
    pending_t: std::collections::VecDeque<f64>,
    pending_u: std::collections::VecDeque<f64>,
    /// The command the drives act on.
    active: Vec<f64>,
}

impl KinematicRobot {
    /// The ideal arm ([`RobotParams::ideal`]) of `chain` at joint positions `q0`.
    ///
    /// # Errors
    /// As [`with_params`](Self::with_params).
    pub fn new(chain: SerialChain, q0: &[f64]) -> Result<Self> {
        Self::with_params(chain, q0, RobotParams::ideal())
    }

    /// The arm of `chain` with the servo, latency and drive limits of `params`, at rest at
    /// joint positions `q0`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for a wrong length or non-finite `q0`, or a `q0` outside
    /// the position limits (naming the joint), or bad `params`; kinematic errors.
    pub fn with_params(chain: SerialChain, q0: &[f64], params: RobotParams) -> Result<Self> {
        params.validate()?;
        let n = chain.dof();
        if q0.len() != n {
            return Err(SimError::DimensionMismatch {
                what: "initial joint positions",
                expected: n,
                found: q0.len(),
            });
        }
        let (mut lower, mut upper, mut vmax) = (Vec::new(), Vec::new(), Vec::new());
        for l in chain.limits() {
            lower.push(l.lower);
            upper.push(l.upper);
            vmax.push(l.velocity);
        }
        for (i, &q) in q0.iter().enumerate() {
            if !(q.is_finite() && q >= lower[i] && q <= upper[i]) {
                return Err(SimError::OutsideLimits {
                    joint: chain.joints()[i].name().to_owned(),
                    value: q,
                    lower: lower[i],
                    upper: upper[i],
                });
            }
        }
        let mut data = chain.data();
        chain.tool_features(q0, &mut data)?;
        Ok(Self {
            chain,
            data,
            q: q0.to_vec(),
            u: vec![0.0; n],
            lower,
            upper,
            vmax,
            report: ClampReport {
                velocity: Vec::with_capacity(n),
                position: Vec::with_capacity(n),
                acceleration: Vec::with_capacity(n),
            },
            counts: ClampCounts::default(),
            time: 0.0,
            params,
            target: q0.to_vec(),
            acc: vec![0.0; n],
            // Room for the latency at a 0.1 ms step (grown, once, for a finer one).
            pending_t: std::collections::VecDeque::with_capacity(
                (params.latency / 1e-4).ceil() as usize + 2,
            ),
            pending_u: std::collections::VecDeque::with_capacity(
                ((params.latency / 1e-4).ceil() as usize + 2) * n,
            ),
            active: vec![0.0; n],
        })
    }

    /// Applies the joint velocities `u` for `dt` seconds and updates the kinematics. Returns
    /// the clamps applied (also kept in [`last_clamps`](Self::last_clamps)). No allocation
    /// (the report's vectors keep their capacity).
    ///
    /// # Errors
    /// [`SimError::DimensionMismatch`], [`SimError::NonFinite`] for a NaN command (the robot
    /// does not move), [`SimError::InvalidParameter`] for a non-positive `dt`.
    pub fn step(&mut self, u: &[f64], dt: f64) -> Result<&ClampReport> {
        let n = self.q.len();
        if u.len() != n {
            return Err(SimError::DimensionMismatch {
                what: "joint velocity command",
                expected: n,
                found: u.len(),
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(SimError::InvalidParameter {
                name: "time step",
                value: dt,
                hint: "must be finite and positive",
            });
        }
        if let Some(i) = u.iter().position(|v| !v.is_finite()) {
            return Err(SimError::NonFinite {
                what: "joint velocity command",
                index: i,
            });
        }
        self.report.clear();
        // The command reaches the drives `latency` after it is sent.
        self.pending_t.push_back(self.time + self.params.latency);
        self.pending_u.extend(u.iter().copied());
        let now = self.time + 1e-12;
        while self.pending_t.front().is_some_and(|&t| t <= now) {
            self.pending_t.pop_front();
            for v in &mut self.active {
                *v = self.pending_u.pop_front().unwrap_or(0.0);
            }
        }
        let p = self.params;
        for i in 0..n {
            let (v0, q0) = (self.u[i], self.q[i]);
            let mut v = match p.servo {
                Servo::Ideal => self.active[i],
                Servo::Velocity { time_constant } => {
                    v0 + (self.active[i] - v0) * (1.0 - (-dt / time_constant).exp())
                }
                Servo::Position { kp, kv } => {
                    self.target[i] =
                        (self.target[i] + dt * self.active[i]).clamp(self.lower[i], self.upper[i]);
                    // Implicit Euler on q̈ = kp (q_d - q) - kv q̇.
                    (v0 + dt * kp * (self.target[i] - q0)) / (1.0 + dt * kv + dt * dt * kp)
                }
            };
            if !matches!(p.servo, Servo::Ideal) {
                let wanted = (v - v0) / dt;
                let rate = p.max_torque_rate * dt;
                let a = wanted
                    .clamp(self.acc[i] - rate, self.acc[i] + rate)
                    .clamp(-p.max_acceleration, p.max_acceleration);
                if a != wanted {
                    self.report.acceleration.push(i);
                }
                v = v0 + a * dt;
            }
            if v.abs() > self.vmax[i] {
                v = v.signum() * self.vmax[i];
                self.report.velocity.push(i);
            }
            let mut q = q0 + dt * v;
            if q > self.upper[i] || q < self.lower[i] {
                q = q.clamp(self.lower[i], self.upper[i]);
                v = (q - q0) / dt;
                self.report.position.push(i);
            }
            self.acc[i] = (v - v0) / dt;
            self.q[i] = q;
            self.u[i] = v;
        }
        self.counts.velocity += self.report.velocity.len();
        self.counts.position += self.report.position.len();
        self.counts.acceleration += self.report.acceleration.len();
        self.time += dt;
        self.chain.tool_features(&self.q, &mut self.data)?;
        Ok(&self.report)
    }

    /// The chain.
    pub fn chain(&self) -> &SerialChain {
        &self.chain
    }

    /// Kinematic buffers at the current state (tool pose, `J_T`, the geometric Jacobian).
    pub fn data(&self) -> &ChainData {
        &self.data
    }

    /// Joint positions.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// The servo, latency and drive limits.
    pub fn params(&self) -> &RobotParams {
        &self.params
    }

    /// The joint velocities actually applied in the last step (after clamping).
    pub fn applied_velocity(&self) -> &[f64] {
        &self.u
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Clamps of the last step.
    pub fn last_clamps(&self) -> &ClampReport {
        &self.report
    }

    /// Clamps since construction.
    pub fn clamp_counts(&self) -> ClampCounts {
        self.counts
    }

    /// Moves the arm to `q` (e.g. between demonstrations) without integrating, at rest, with
    /// no command in flight.
    ///
    /// # Errors
    /// As [`new`](Self::new).
    pub fn reset(&mut self, q: &[f64]) -> Result<()> {
        let fresh = Self::new(self.chain.clone(), q)?;
        self.q.copy_from_slice(&fresh.q);
        self.target.copy_from_slice(&fresh.q);
        self.data = fresh.data;
        self.u.fill(0.0);
        self.acc.fill(0.0);
        self.active.fill(0.0);
        self.pending_t.clear();
        self.pending_u.clear();
        Ok(())
    }
}
