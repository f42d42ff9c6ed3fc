//! The wrench the controller acts on: validated, held over short dropouts, the tool's weight
//! taken out, moved from the sensor to the contact point (the pad's face less its
//! compression) and low-pass filtered.

use capl_kinematics::Wrench;
use capl_kinematics::nalgebra::Vector3;

use super::kinematics;

use super::Controller;
use crate::policy::ControlPolicy;

impl<P: ControlPolicy> Controller<P> {
    /// Updates the filtered contact wrench from the sensor reading `wrench` (kinematics of this
    /// step evaluated); `false` when the wrench has been invalid for longer than the hold time
    /// (the controller then faults).
    pub(super) fn filter_wrench(&mut self, wrench: &Wrench, dt: f64) -> bool {
        let w = if wrench.is_finite() {
            self.bad_wrench_time = 0.0;
            self.last_good = *wrench;
            *wrench
        } else {
            self.bad_wrench_time += dt;
            if self.bad_wrench_time > self.cfg.max_wrench_hold {
                return false;
            }
            self.cmd.wrench_held = true;
            self.last_good
        };
        let w = if self.cfg.tool_mass > 0.0 {
            // The tool's weight m g (base z up) in sensor axes, at its centre of mass.
            let r = kinematics(&self.run, &self.data).tool_rotation();
            let weight =
                r.transpose() * Vector3::new(0.0, 0.0, -STANDARD_GRAVITY * self.cfg.tool_mass);
            let moment = Vector3::new(0.0, 0.0, self.cfg.tool_com).cross(&weight);
            Wrench::new(w.force - weight, w.torque - moment)
        } else {
            w
        };
        // The pad meets the surface its compression f_z / k closer to the sensor than the
        // uncompressed face (at most half of d_S).
        let compression = (-w.force.z / self.cfg.contact_stiffness).clamp(0.0, 0.5 * self.cfg.d_s);
        let at_contact = w.sensor_to_contact(self.cfg.d_s - compression);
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
        true
    }
}

/// Standard gravity (m/s²), along the base's `-z`.
pub(crate) const STANDARD_GRAVITY: f64 = 9.80665;
