//! What the controller is given: the primary task and the parameters.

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
    /// [`PriorityInverse::compute`](capl_linalg::PriorityInverse::compute)) damping is applied. Default 1e-4.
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

impl ControllerConfig {
    /// The names of the parameters [`set`](Self::set) takes: the fields, in declaration order.
    pub const NAMES: [&'static str; 19] = [
        "f_c",
        "k_force",
        "k_torque",
        "kd_force",
        "kd_torque",
        "wrench_cutoff_hz",
        "d_s",
        "contact_force",
        "lost_force",
        "lost_time",
        "force_limit",
        "approach_speed",
        "retreat_speed",
        "retreat_time",
        "max_wrench_hold",
        "velocity_margin",
        "position_margin",
        "singular_pivot",
        "max_damping",
    ];

    /// Sets the parameter `name` (a field's name, [`NAMES`](Self::NAMES)) to `value`, for front
    /// ends that take settings by name (`capl simulate --set k_torque=2`, Python keywords).
    /// The whole configuration is checked when a controller is built from it.
    ///
    /// # Errors
    /// [`ControlError::UnknownSetting`] for a name that is not a parameter.
    pub fn set(&mut self, name: &str, value: f64) -> Result<()> {
        match self.field_mut(name) {
            Some(field) => {
                *field = value;
                Ok(())
            }
            None => Err(ControlError::UnknownSetting {
                name: name.to_owned(),
                known: Self::NAMES.join(", "),
            }),
        }
    }

    /// Checks every parameter (what building a controller checks).
    ///
    /// # Errors
    /// [`ControlError::Config`] naming the first parameter out of range and what is allowed.
    pub fn validate(&self) -> Result<()> {
        check_config(self)
    }

    /// The parameter `name`'s value, or `None` for a name that is not a parameter.
    pub fn get(&self, name: &str) -> Option<f64> {
        let mut copy = *self;
        copy.field_mut(name).map(|v| *v)
    }

    fn field_mut(&mut self, name: &str) -> Option<&mut f64> {
        Some(match name {
            "f_c" => &mut self.f_c,
            "k_force" => &mut self.k_force,
            "k_torque" => &mut self.k_torque,
            "kd_force" => &mut self.kd_force,
            "kd_torque" => &mut self.kd_torque,
            "wrench_cutoff_hz" => &mut self.wrench_cutoff_hz,
            "d_s" => &mut self.d_s,
            "contact_force" => &mut self.contact_force,
            "lost_force" => &mut self.lost_force,
            "lost_time" => &mut self.lost_time,
            "force_limit" => &mut self.force_limit,
            "approach_speed" => &mut self.approach_speed,
            "retreat_speed" => &mut self.retreat_speed,
            "retreat_time" => &mut self.retreat_time,
            "max_wrench_hold" => &mut self.max_wrench_hold,
            "velocity_margin" => &mut self.velocity_margin,
            "position_margin" => &mut self.position_margin,
            "singular_pivot" => &mut self.singular_pivot,
            "max_damping" => &mut self.max_damping,
            _ => return None,
        })
    }
}

pub(crate) fn check_config(c: &ControllerConfig) -> Result<()> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_named_parameter_sets_its_own_field() {
        for (k, name) in ControllerConfig::NAMES.iter().enumerate() {
            let mut c = ControllerConfig::default();
            let value = 1000.0 + k as f64;
            c.set(name, value).unwrap();
            assert_eq!(c.get(name), Some(value), "{name}");
            // No other parameter changed.
            for other in ControllerConfig::NAMES.iter().filter(|o| *o != name) {
                assert_eq!(
                    c.get(other),
                    ControllerConfig::default().get(other),
                    "{other}"
                );
            }
        }
        let mut c = ControllerConfig::default();
        let e = c.set("k_tourque", 1.0).unwrap_err().to_string();
        assert!(e.contains("k_tourque") && e.contains("k_torque"), "{e}");
        assert_eq!(c, ControllerConfig::default());
        assert_eq!(c.get("nope"), None);
    }
}
