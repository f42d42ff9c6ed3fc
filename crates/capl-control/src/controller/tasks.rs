//! The tasks of each mode: moving along the tool axis (approach, retreat), the primary task
//! (eqs 40-41 or eq 27) and the policy's execution under it (eqs 42-44), re-solved with joints
//! frozen at their limits.

use capl_kinematics::nalgebra::Vector3;
use capl_linalg::{DampingSchedule, OrthonormalRows, RankTolerance, orthonormalise_constraint};

use super::{Controller, kinematics};
use crate::config::PrimaryTask;
use crate::policy::ControlPolicy;

impl<P: ControlPolicy> Controller<P> {
    /// `u = J⁺ [s z_T; 0]` (damped): translate along the tool axis at speed `s` (negative:
    /// away from the surface), keeping the orientation.
    pub(super) fn along_axis(&mut self, speed: f64) -> bool {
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
    pub(super) fn primary(&mut self, f_z: f64, m_x: f64, m_y: f64, dt: f64) -> bool {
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

    /// Primary task, then the policy; when the result drives joints into their position
    /// limits, those joints are frozen and the task and policy re-solved with the others (their
    /// columns removed from `A_o` and `J_s`), up to twice: the primary task keeps holding while
    /// an arm works along a limit, instead of being broken by a clipped joint.
    pub(super) fn wipe(&mut self, q: &[f64], f_z: f64, m_x: f64, m_y: f64, dt: f64) -> bool {
        if !self.primary(f_z, m_x, m_y, dt) {
            return false;
        }
        // The policy is ramped in over `ramp_time` after contact (a smooth step) and slowed
        // down above the slow force, to a halt at the force limit.
        self.wipe_for += dt;
        let ramp = if self.cfg.ramp_time > 0.0 {
            let x = (self.wipe_for / self.cfg.ramp_time).min(1.0);
            x * x * (3.0 - 2.0 * x)
        } else {
            1.0
        };
        let slow_from = self.cfg.slow_force();
        let slow = if matches!(self.task, PrimaryTask::Force) && f_z > slow_from {
            ((self.cfg.force_limit - f_z) / (self.cfg.force_limit - slow_from)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let scale = ramp * slow;
        self.cmd.policy_scale = scale;
        let mut mask = 0u32;
        for _ in 0..3 {
            if !self.solve_masked(q, mask, scale) {
                return false;
            }
            let more = self.limited(q, dt) & !mask;
            if more == 0 {
                break;
            }
            mask |= more;
        }
        self.cmd.position_held = mask;
        // The servo's lag fed forward on the policy's motion: u += τ_s d(u_policy)/dt, so
        // the arm moves as the policy asks instead of τ_s late (a late circle is a wider one).
        let lead = self.cfg.servo_lead * self.cfg.servo_lag();
        for c in 0..self.n {
            self.cmd.u[c] += lead * (self.u_pol[c] - self.u_pol_prev[c]) / dt;
        }
        self.u_pol_prev.copy_from_slice(&self.u_pol);
        true
    }

    /// `u` from the primary task and the policy (its part scaled by `scale`) with the joints
    /// in `mask` frozen.
    pub(super) fn solve_masked(&mut self, q: &[f64], mask: u32, scale: f64) -> bool {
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
            u_pol,
            ..
        } = self;
        if run.secondary_dim() > 0 {
            // [κ; γ] and J_s were evaluated in `prepare`.
            let (j_s, secondary) = run.secondary();
            if j_s.len() != js.len() || secondary.len() * n != js.len() {
                return false;
            }
            js.copy_from_slice(j_s);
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
            cmd.u.iter_mut().for_each(|v| *v *= scale);
            u_pol.copy_from_slice(&cmd.u);
            let eb = inverse.e_b();
            for c in 0..n {
                for k in 0..rank {
                    cmd.u[c] += eb[c * rank + k] * b[k];
                }
            }
        } else {
            if run.pi(q, pi).is_err() {
                return false;
            }
            pi.iter_mut().for_each(|v| *v *= scale);
            // u = Âᵀ b̂ + (I - ÂᵀÂ) π (eq 2 with `A_o`, `b_o`).
            OrthonormalRows::new(a, &b[..rank], n).constrained_action(pi, &mut cmd.u);
            // The policy's part (I - ÂᵀÂ) π = u - Âᵀ b̂.
            u_pol.copy_from_slice(&cmd.u);
            for k in 0..rank {
                for c in 0..n {
                    u_pol[c] -= a[k * n + c] * b[k];
                }
            }
        }
        for c in 0..n {
            if frozen(c) {
                cmd.u[c] = 0.0;
                u_pol[c] = 0.0;
            }
        }
        true
    }
}
