//! What the controller is given: the primary task and the parameters.

use crate::error::{ControlError, Result};
use crate::tuning::{LoopMargin, LoopPlant, MIN_PHASE_MARGIN_DEG, margins, tune};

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

/// Declares [`ControllerConfig`]: its fields (each with its doc and its value before tuning),
/// [`ControllerConfig::NAMES`] and the by-name access, from one list.
macro_rules! controller_config {
    ($($(#[doc = $doc:literal])* $name:ident = $default:expr;)*) => {
        /// Controller parameters. Units SI. The gains (`k_force`, `k_torque`, `kd_force`,
        /// `kd_torque`) of [`Default`] and of [`from_settings`](Self::from_settings) are chosen
        /// from the robot (servo bandwidth, latency) and the contact (stiffness, radius) by
        /// [`retune`](Self::retune); the defaults describe a position-interface industrial arm
        /// at 1 kHz (4 Hz servo bandwidth, 4 ms latency) on a kitchen sponge (3000 N/m, 25 mm).
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct ControllerConfig {
            $($(#[doc = $doc])* pub $name: f64,)*
        }

        impl ControllerConfig {
            /// The names of the parameters [`set`](Self::set) takes: the fields, in declaration
            /// order.
            pub const NAMES: &'static [&'static str] = &[$(stringify!($name)),*];

            fn untuned() -> Self {
                Self { $($name: $default,)* }
            }

            fn field_mut(&mut self, name: &str) -> Option<&mut f64> {
                match name {
                    $(stringify!($name) => Some(&mut self.$name),)*
                    _ => None,
                }
            }
        }
    };
}

controller_config! {
    /// Desired contact force `f_c` (N). Default 6.
    f_c = 6.0;
    /// `K_P` of the force row (m/s per N). Chosen by [`retune`](Self::retune).
    k_force = 0.0;
    /// `K_P` of the two torque rows (rad/s per N m). Chosen by [`retune`](Self::retune).
    k_torque = 0.0;
    /// `K_D` of the force row (m per N), the derivative term against sponge vibration.
    /// Chosen by [`retune`](Self::retune).
    kd_force = 0.0;
    /// `K_D` of the torque rows (rad per N m). Chosen by [`retune`](Self::retune).
    kd_torque = 0.0;
    /// Cut-off of the first-order low-pass filter on the wrench (Hz). Default 40.
    wrench_cutoff_hz = 40.0;
    /// Distance `d_S` from the sensor origin to the tool point, the pad's uncompressed face (m);
    /// the contact is taken `f_z / contact_stiffness` closer. Default 0.06.
    d_s = 0.06;
    /// Contact is declared above this force (N). Default 1.
    contact_force = 1.0;
    /// Contact is lost below this force for [`lost_time`](Self::lost_time) (N). Default 0.3.
    lost_force = 0.3;
    /// Time below [`lost_force`](Self::lost_force) before re-approaching (s). Default 0.05.
    lost_time = 0.05;
    /// Safety force limit: above it, retreat then stop (N). Default 20.
    force_limit = 20.0;
    /// Above `slow_ratio · f_c` (at most halfway from `f_c` to
    /// [`force_limit`](Self::force_limit)) the policy slows down, linearly to a halt at the
    /// force limit, before any retreat. Default 1.5.
    slow_ratio = 1.5;
    /// Time over which the policy is ramped in after contact (s), while the force settles.
    /// Default 0.5.
    ramp_time = 0.5;
    /// Highest approach speed along the tool axis (m/s); the approach is slower when the
    /// contact is stiff (see [`safe_approach_speed`](Self::safe_approach_speed)). Default 0.02.
    approach_speed = 0.02;
    /// Retreat speed away from the surface (m/s). Default 0.05.
    retreat_speed = 0.05;
    /// Shortest retreat before stopping (s): the retreat goes on until the force is also below
    /// [`lost_force`](Self::lost_force) (a lagging arm still presses after its command turned),
    /// for at most ten times this long. Default 0.4.
    retreat_time = 0.4;
    /// Longest run of invalid (NaN) wrench readings bridged by holding the last good one (s);
    /// beyond it the controller faults. Default 0.02.
    max_wrench_hold = 0.02;
    /// Fraction of each joint's velocity limit the command may use (the whole command is
    /// scaled to keep its direction). Default 0.9.
    velocity_margin = 0.9;
    /// Time for a joint to reach its velocity limit from rest at the acceleration limit (s):
    /// joint `j`'s acceleration is limited to `v_max,j / acceleration_time`, with `v_max,j`
    /// from the URDF. Default 0.2.
    acceleration_time = 0.2;
    /// Time for a joint's acceleration to go from zero to its limit (s): the jerk limit is
    /// the acceleration limit over `jerk_time`. Default 0.02.
    jerk_time = 0.02;
    /// Distance from a position limit (rad or m) inside which motion towards the limit is
    /// stopped. Default 0.03.
    position_margin = 0.03;
    /// Damping schedule: below this relative pivot of `T_o` (see
    /// [`PriorityInverse::compute`](capl_linalg::PriorityInverse::compute)) damping is applied. Default 1e-4.
    singular_pivot = 1e-4;
    /// Damping schedule: the largest damping `λ_max`, reached at an exactly singular `T_o`:
    /// `λ = λ_max sqrt(1 - pivot / singular_pivot)`. Default 0.02.
    max_damping = 0.02;
    /// The robot's joint servo bandwidth (Hz): how fast the arm follows a command (for a PD
    /// position servo `kp / (2π kv)`; infinite for an arm that follows at once). Default 4.
    servo_bandwidth_hz = 4.0;
    /// Fraction of the servo's lag `1/(2π servo_bandwidth_hz)` fed forward on the policy's
    /// motion (`u += lead · τ_s du_policy/dt`): 1 cancels a first-order lag. Default 1.
    servo_lead = 1.0;
    /// Latency from the sensor reading to the arm acting on the command (s), the control
    /// period included. Default 0.004.
    latency = 0.004;
    /// Normal stiffness of the contact (tool pad on the surface, N/m). Default 3000.
    contact_stiffness = 3000.0;
    /// Radius of the tool's contact face (m); the torque rows' stiffness is
    /// `contact_stiffness · contact_radius² / 4`. Default 0.025.
    contact_radius = 0.025;
    /// Phase margin the tuned force and torque loops keep (deg). Default 50.
    phase_margin_deg = 50.0;
    /// Highest crossover the tuned loops may have (Hz): their bandwidth when the servo and
    /// latency allow. Default 2.
    max_crossover_hz = 2.0;
    /// Mass of the tool beyond the sensor (kg): its weight is taken out of the reading.
    /// Default 0.
    tool_mass = 0.0;
    /// Distance of the tool's centre of mass from the sensor origin along the tool axis (m).
    /// Default 0.
    tool_com = 0.0;
}

/// How long the force must stay above the contact threshold before the controller wipes (s).
pub const CONTACT_CHECK_TIME: f64 = 0.005;

/// What the loop gains are chosen from: setting one of these re-chooses the gains unless the
/// gains are given too (see [`ControllerConfig::from_settings`]).
pub const TUNING_INPUTS: [&str; 7] = [
    "servo_bandwidth_hz",
    "latency",
    "contact_stiffness",
    "contact_radius",
    "phase_margin_deg",
    "max_crossover_hz",
    "wrench_cutoff_hz",
];

/// The stability of the force task's loops with a configuration's gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margins {
    /// The force row's loop.
    pub force: LoopMargin,
    /// The torque rows' loop.
    pub torque: LoopMargin,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        let mut c = Self::untuned();
        c.retune();
        c
    }
}

impl ControllerConfig {
    /// A configuration from named settings (as front ends take them): the defaults, then the
    /// settings that describe the robot and the contact ([`TUNING_INPUTS`]), then gains chosen
    /// for them ([`retune`](Self::retune)), then every other setting, so gains given
    /// explicitly win. Checked as a controller would check it.
    ///
    /// # Errors
    /// [`ControlError::UnknownSetting`] for a name that is not a parameter; as
    /// [`validate`](Self::validate).
    pub fn from_settings<S: AsRef<str>>(settings: &[(S, f64)]) -> Result<Self> {
        let mut c = Self::untuned();
        for (name, value) in settings {
            if TUNING_INPUTS.contains(&name.as_ref()) {
                c.set(name.as_ref(), *value)?;
            }
        }
        c.check_tuning_inputs()?;
        c.retune();
        for (name, value) in settings {
            if !TUNING_INPUTS.contains(&name.as_ref()) {
                c.set(name.as_ref(), *value)?;
            }
        }
        c.validate()?;
        Ok(c)
    }

    /// Chooses the gains of the force and torque rows from the servo bandwidth, the latency,
    /// the wrench filter and the contact: the fastest crossover up to
    /// [`max_crossover_hz`](Self::max_crossover_hz) with [`phase_margin_deg`](Self::phase_margin_deg)
    /// of phase margin (see [`tuning`](crate::tuning)).
    pub fn retune(&mut self) {
        let (force, torque) = self.plants();
        (self.k_force, self.kd_force) = tune(&force, self.phase_margin_deg, self.max_crossover_hz);
        (self.k_torque, self.kd_torque) =
            tune(&torque, self.phase_margin_deg, self.max_crossover_hz);
    }

    /// The phase and delay margins of the force and torque loops with these gains.
    pub fn margins(&self) -> Margins {
        let (force, torque) = self.plants();
        Margins {
            force: margins(&force, self.k_force, self.kd_force),
            torque: margins(&torque, self.k_torque, self.kd_torque),
        }
    }

    fn plants(&self) -> (LoopPlant, LoopPlant) {
        let force = LoopPlant {
            servo_bandwidth_hz: self.servo_bandwidth_hz,
            latency: self.latency,
            wrench_cutoff_hz: self.wrench_cutoff_hz,
            stiffness: self.contact_stiffness,
        };
        let torque = LoopPlant {
            stiffness: self.contact_stiffness * self.contact_radius.powi(2) / 4.0,
            ..force
        };
        (force, torque)
    }

    /// Sets the parameter `name` (a field's name, [`NAMES`](Self::NAMES)) to `value`, for front
    /// ends that take settings by name (`capl simulate --set k_torque=2`, Python keywords).
    /// Does not re-choose the gains (see [`from_settings`](Self::from_settings)). The whole
    /// configuration is checked when a controller is built from it.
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

    /// Checks every parameter (what building a controller checks), the loops' stability
    /// included.
    ///
    /// # Errors
    /// [`ControlError::Config`] naming the first parameter out of range and what is allowed;
    /// [`ControlError::Unstable`] for gains with less than [`MIN_PHASE_MARGIN_DEG`] of phase
    /// margin, naming the gain and the largest safe value.
    pub fn validate(&self) -> Result<()> {
        check_config(self)
    }

    /// The approach speed used: [`approach_speed`](Self::approach_speed), or slower where the
    /// contact is stiff, so that what the arm still travels after touching (the servo's lag,
    /// the latency and the 5 ms contact check, at that speed) presses no more than half the
    /// way from the contact threshold to the force limit:
    /// `v ≤ (force_limit - contact_force) / (2 k (τ_s + latency + 0.005 s))`.
    pub fn safe_approach_speed(&self) -> f64 {
        let travel_time = self.servo_lag() + self.latency + CONTACT_CHECK_TIME;
        let safe =
            0.5 * (self.force_limit - self.contact_force) / (self.contact_stiffness * travel_time);
        self.approach_speed.min(safe)
    }

    /// The servo's lag as a first-order time constant `1/(2π servo_bandwidth_hz)` (s; 0 for
    /// an ideal arm).
    pub fn servo_lag(&self) -> f64 {
        if self.servo_bandwidth_hz.is_finite() {
            1.0 / (std::f64::consts::TAU * self.servo_bandwidth_hz)
        } else {
            0.0
        }
    }

    /// The force above which the policy slows down (N): `slow_ratio · f_c`, at most halfway
    /// from `f_c` to `force_limit`.
    pub fn slow_force(&self) -> f64 {
        (self.slow_ratio * self.f_c).min(0.5 * (self.f_c + self.force_limit))
    }

    /// The parameter `name`'s value, or `None` for a name that is not a parameter.
    pub fn get(&self, name: &str) -> Option<f64> {
        let mut copy = *self;
        copy.field_mut(name).map(|v| *v)
    }

    fn check_tuning_inputs(&self) -> Result<()> {
        let positive = [
            ("wrench_cutoff_hz", self.wrench_cutoff_hz),
            ("contact_stiffness", self.contact_stiffness),
            ("contact_radius", self.contact_radius),
            ("max_crossover_hz", self.max_crossover_hz),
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
        if self.servo_bandwidth_hz.is_nan() || self.servo_bandwidth_hz <= 0.0 {
            return Err(ControlError::Config {
                name: "servo_bandwidth_hz",
                value: self.servo_bandwidth_hz,
                hint: "must be positive (inf for an arm that follows every command at once)",
            });
        }
        if !(self.latency.is_finite() && self.latency >= 0.0) {
            return Err(ControlError::Config {
                name: "latency",
                value: self.latency,
                hint: "must be finite and non-negative (s)",
            });
        }
        if !(self.phase_margin_deg.is_finite()
            && self.phase_margin_deg >= MIN_PHASE_MARGIN_DEG
            && self.phase_margin_deg < 90.0)
        {
            return Err(ControlError::Config {
                name: "phase_margin_deg",
                value: self.phase_margin_deg,
                hint: "a phase margin from 20 to below 90 degrees",
            });
        }
        Ok(())
    }
}

pub(crate) fn check_config(c: &ControllerConfig) -> Result<()> {
    c.check_tuning_inputs()?;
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
        ("slow_ratio", c.slow_ratio),
        ("acceleration_time", c.acceleration_time),
        ("jerk_time", c.jerk_time),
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
        ("ramp_time", c.ramp_time),
        ("tool_mass", c.tool_mass),
        ("servo_lead", c.servo_lead),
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
    if !c.tool_com.is_finite() {
        return Err(ControlError::Config {
            name: "tool_com",
            value: c.tool_com,
            hint: "must be finite (m along the tool axis from the sensor)",
        });
    }
    if c.slow_ratio < 1.0 {
        return Err(ControlError::Config {
            name: "slow_ratio",
            value: c.slow_ratio,
            hint: "at least 1: the policy slows down only above the desired force f_c",
        });
    }
    let m = c.margins();
    let mut tuned = *c;
    tuned.retune();
    for (gain, row, value, margin, safe) in [
        ("k_force", "force", c.k_force, m.force, tuned.k_force),
        ("k_torque", "torque", c.k_torque, m.torque, tuned.k_torque),
    ] {
        if margin.phase_margin_deg < MIN_PHASE_MARGIN_DEG {
            return Err(ControlError::Unstable {
                gain,
                value,
                row,
                margin_deg: margin.phase_margin_deg,
                min_deg: MIN_PHASE_MARGIN_DEG,
                safe,
                target_deg: c.phase_margin_deg,
                bandwidth_hz: c.servo_bandwidth_hz,
                latency: c.latency,
            });
        }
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
    fn the_approach_slows_down_on_stiff_contacts() {
        let soft = ControllerConfig::default();
        assert_eq!(soft.safe_approach_speed(), soft.approach_speed);
        let stiff = ControllerConfig::from_settings(&[("contact_stiffness", 30000.0)]).unwrap();
        let v = stiff.safe_approach_speed();
        assert!(v < soft.approach_speed, "{v}");
        // What the arm travels after touching presses half the margin to the limit.
        let travel = v * (stiff.servo_lag() + stiff.latency + CONTACT_CHECK_TIME);
        let pressed = stiff.contact_stiffness * travel;
        assert!((pressed - 0.5 * (stiff.force_limit - stiff.contact_force)).abs() < 1e-9);
    }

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
