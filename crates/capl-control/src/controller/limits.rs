//! Joint limits: a command is scaled to the velocity limits (keeping its direction), and
//! motion into a position limit within the margin is stopped joint by joint.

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
}
