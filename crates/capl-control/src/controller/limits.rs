//! Joint limits: a command is scaled to the velocity limits (keeping its direction), motion
//! into a position limit within the margin is stopped joint by joint, and the change from the
//! last command is limited in acceleration and jerk (keeping its direction), so that no
//! command step is larger than a position interface accepts.

use super::Controller;
use crate::policy::ControlPolicy;

impl<P: ControlPolicy> Controller<P> {
    /// Joints the command `u` drives into their position limit this step (bit mask).
    pub(super) fn limited(&self, q: &[f64], dt: f64) -> u32 {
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

    /// Velocity limits (the whole command scaled, keeping its direction) and position limits
    /// (motion towards a limit within the margin stopped, joint by joint).
    pub(super) fn limit(&mut self, q: &[f64], dt: f64) {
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

    /// Limits the change from the last command `e = u - u_prev` (all joints scaled together,
    /// so the change keeps its direction): the acceleration `e/dt` to within `a_max,j` and
    /// to `sqrt(2 j_max,j |e_j|)`, the most that can still be taken back at the jerk limit
    /// before the target is reached (no overshoot); then its change from the last
    /// acceleration to within `j_max,j dt`. Updates the last command and acceleration.
    pub(super) fn rate_limit(&mut self, dt: f64) {
        let n = self.n;
        let mut acc_scale = 1.0f64;
        for j in 0..n {
            let e = self.cmd.u[j] - self.u_prev[j];
            let cap = self.amax[j].min((2.0 * self.jmax[j] * e.abs()).sqrt());
            if (e / dt).abs() > cap {
                acc_scale = acc_scale.min(cap * dt / e.abs());
            }
        }
        let mut jerk_scale = 1.0f64;
        for j in 0..n {
            let a = acc_scale * (self.cmd.u[j] - self.u_prev[j]) / dt;
            let da = (a - self.a_prev[j]).abs();
            let cap = self.jmax[j] * dt;
            if da > cap {
                jerk_scale = jerk_scale.min(cap / da);
            }
        }
        for j in 0..n {
            let wanted = acc_scale * (self.cmd.u[j] - self.u_prev[j]) / dt;
            let a = self.a_prev[j] + jerk_scale * (wanted - self.a_prev[j]);
            self.cmd.u[j] = self.u_prev[j] + a * dt;
            self.a_prev[j] = a;
            self.u_prev[j] = self.cmd.u[j];
        }
        self.cmd.rate_scale = acc_scale * jerk_scale;
    }

    /// What the rate limits may not override: a joint that would pass its position limit
    /// this step is stopped, and no joint exceeds its velocity limit.
    pub(super) fn hard_limits(&mut self, q: &[f64], dt: f64) {
        for j in 0..self.n {
            let u = self.cmd.u[j].clamp(-self.vmax[j], self.vmax[j]);
            let next = q[j] + dt * u;
            let u = if next > self.upper[j] || next < self.lower[j] {
                self.cmd.position_held |= 1 << j.min(31);
                self.a_prev[j] = 0.0;
                0.0
            } else {
                u
            };
            if u != self.cmd.u[j] {
                self.cmd.u[j] = u;
                self.u_prev[j] = u;
            }
        }
    }
}
