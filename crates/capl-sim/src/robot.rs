//! A kinematic (velocity-controlled) arm: integrates joint-velocity commands and enforces the
//! joint limits, reporting every clamp.

use capl_kinematics::{ChainData, SerialChain};

use crate::error::{Result, SimError};

/// What the last [`KinematicRobot::step`] had to change in the command.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClampReport {
    /// Joints whose commanded velocity exceeded the velocity limit (clamped to it).
    pub velocity: Vec<usize>,
    /// Joints that would have passed a position limit (held at it, velocity zeroed).
    pub position: Vec<usize>,
}

impl ClampReport {
    /// No clamp happened.
    pub fn is_empty(&self) -> bool {
        self.velocity.is_empty() && self.position.is_empty()
    }

    fn clear(&mut self) {
        self.velocity.clear();
        self.position.clear();
    }
}

/// Counts of clamps over a whole run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClampCounts {
    /// Joint-steps with a velocity clamp.
    pub velocity: usize,
    /// Joint-steps with a position clamp.
    pub position: usize,
}

/// A velocity-controlled arm integrated at a fixed step: `q ← q + dt · clamp(u)` (explicit
/// Euler on the commanded joint velocities, the model of a position-controlled industrial arm
/// streaming velocity set-points at 1 kHz). Velocity limits clamp each joint separately (a
/// controller that must keep the direction of its command scales it itself, see capl-control);
/// position limits hold the joint at the limit. The kinematics are evaluated after every step.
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
}

impl KinematicRobot {
    /// The arm of `chain` at joint positions `q0`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for a wrong length or non-finite `q0`, or a `q0` outside
    /// the position limits (naming the joint); kinematic errors.
    pub fn new(chain: SerialChain, q0: &[f64]) -> Result<Self> {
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
            },
            counts: ClampCounts::default(),
            time: 0.0,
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
        for i in 0..n {
            let mut v = u[i];
            if v.abs() > self.vmax[i] {
                v = v.signum() * self.vmax[i];
                self.report.velocity.push(i);
            }
            let mut q = self.q[i] + dt * v;
            if q > self.upper[i] || q < self.lower[i] {
                q = q.clamp(self.lower[i], self.upper[i]);
                v = (q - self.q[i]) / dt;
                self.report.position.push(i);
            }
            self.q[i] = q;
            self.u[i] = v;
        }
        self.counts.velocity += self.report.velocity.len();
        self.counts.position += self.report.position.len();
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

    /// Moves the arm to `q` (e.g. between demonstrations) without integrating.
    ///
    /// # Errors
    /// As [`new`](Self::new).
    pub fn reset(&mut self, q: &[f64]) -> Result<()> {
        let fresh = Self::new(self.chain.clone(), q)?;
        self.q.copy_from_slice(&fresh.q);
        self.data = fresh.data;
        self.u.fill(0.0);
        Ok(())
    }
}
