//! Gains of the force and torque rows chosen from the robot: the servo's bandwidth, the
//! latency and the contact's stiffness, with the stability margin each loop then has.
//!
//! Each row of the force task (eqs 40-41) closes a loop through the arm and the contact. The
//! model of one row, from the commanded rate (m/s or rad/s) to the measured force or moment:
//!
//! ```text
//! L(s) = K_P k (1 + s (τ_f + τ_D)) e^{-s τ_d} / (s (1 + s τ_s) (1 + s τ_f)²)
//! ```
//!
//! with `k` the contact stiffness of the row (N/m for the force row; `k r²/4` N m/rad for the
//! torque rows of a disc of radius `r`), `τ_s = 1/(2π f_s)` the servo's first-order lag
//! (`f_s` its bandwidth; an ideal arm has none), `τ_d` the latency from the sensor reading to
//! the arm acting on the command, `τ_f = 1/(2π f_w)` the wrench low-pass, and `τ_D = K_D/K_P`
//! the derivative time (the derivative is filtered at the same cut-off). The integrator is
//! the arm: a commanded rate moves the tool, the contact turns the motion into force.
//!
//! [`tune`] picks the fastest crossover up to a ceiling that keeps a target phase margin;
//! [`margins`] measures the margin any gains have.

use std::f64::consts::{PI, TAU};

/// The derivative time `τ_D = K_D / K_P` of tuned gains (s): a small lead against the
/// contact's vibration that costs little noise.
pub const DERIVATIVE_TIME: f64 = 0.01;

/// Gains whose loop has less phase margin than this (deg) are refused: such a loop rings at
/// every contact and goes unstable with a little more latency or stiffness.
pub const MIN_PHASE_MARGIN_DEG: f64 = 20.0;

/// What the loops are tuned for: the robot and the contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopPlant {
    /// Servo bandwidth `f_s` (Hz; infinite for an arm that follows every command at once).
    pub servo_bandwidth_hz: f64,
    /// Latency `τ_d` (s) from the sensor reading to the arm acting on the command.
    pub latency: f64,
    /// Wrench low-pass cut-off `f_w` (Hz).
    pub wrench_cutoff_hz: f64,
    /// Stiffness of the loop's row (N/m or N m/rad).
    pub stiffness: f64,
}

impl LoopPlant {
    fn lag(&self) -> f64 {
        if self.servo_bandwidth_hz.is_infinite() {
            0.0
        } else {
            1.0 / (TAU * self.servo_bandwidth_hz)
        }
    }

    fn filter(&self) -> f64 {
        1.0 / (TAU * self.wrench_cutoff_hz)
    }

    /// `|L(jω)|` for `K_P = k_p`, `τ_D = t_d`.
    fn magnitude(&self, w: f64, k_p: f64, t_d: f64) -> f64 {
        let (ts, tf) = (self.lag(), self.filter());
        k_p * self.stiffness * (1.0 + (w * (tf + t_d)).powi(2)).sqrt()
            / (w * (1.0 + (w * ts).powi(2)).sqrt() * (1.0 + (w * tf).powi(2)))
    }

    /// `180° + ∠L(jω)` (deg).
    fn phase_margin_at(&self, w: f64, t_d: f64) -> f64 {
        let (ts, tf) = (self.lag(), self.filter());
        let phase = -PI / 2.0 - (w * ts).atan() - 2.0 * (w * tf).atan() + (w * (tf + t_d)).atan()
            - w * self.latency;
        (PI + phase).to_degrees()
    }
}

/// The stability of one loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopMargin {
    /// Gain crossover frequency (Hz): the loop's bandwidth.
    pub crossover_hz: f64,
    /// Phase margin (deg) at the crossover; negative: unstable.
    pub phase_margin_deg: f64,
    /// Extra latency (s) the loop tolerates before it goes unstable.
    pub delay_margin_s: f64,
}

/// The margin of the loop `plant` closed with `K_P = k_p`, `K_D = k_d`. A zero gain gives an
/// open loop (infinite margins).
pub fn margins(plant: &LoopPlant, k_p: f64, k_d: f64) -> LoopMargin {
    if !(k_p > 0.0 && plant.stiffness > 0.0) {
        return LoopMargin {
            crossover_hz: 0.0,
            phase_margin_deg: f64::INFINITY,
            delay_margin_s: f64::INFINITY,
        };
    }
    let t_d = k_d / k_p;
    // |L| falls with ω (its zero is below the second filter pole): bisect on log ω.
    let (mut lo, mut hi) = (1e-6f64, 1e7f64);
    for _ in 0..200 {
        let mid = (lo * hi).sqrt();
        if plant.magnitude(mid, k_p, t_d) > 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let w = (lo * hi).sqrt();
    let pm = plant.phase_margin_at(w, t_d);
    LoopMargin {
        crossover_hz: w / TAU,
        phase_margin_deg: pm,
        delay_margin_s: (pm.to_radians() / w).max(0.0),
    }
}

/// Gains `(K_P, K_D)` for `plant`: the highest crossover up to `max_crossover_hz` with at
/// least `phase_margin_deg` of phase margin, and `K_D = τ_D K_P` ([`DERIVATIVE_TIME`]).
/// Returns zero gains for a non-positive stiffness.
pub fn tune(plant: &LoopPlant, phase_margin_deg: f64, max_crossover_hz: f64) -> (f64, f64) {
    if plant.stiffness.is_nan() || plant.stiffness <= 0.0 {
        return (0.0, 0.0);
    }
    let t_d = DERIVATIVE_TIME;
    let w_max = TAU * max_crossover_hz;
    let w = if plant.phase_margin_at(w_max, t_d) >= phase_margin_deg {
        w_max
    } else {
        // The margin falls with ω over the range that matters: bisect.
        let (mut lo, mut hi) = (1e-6f64, w_max);
        for _ in 0..200 {
            let mid = (lo * hi).sqrt();
            if plant.phase_margin_at(mid, t_d) >= phase_margin_deg {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    };
    let k_p = 1.0 / plant.magnitude(w, 1.0, t_d);
    (k_p, t_d * k_p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant(bandwidth: f64, latency: f64) -> LoopPlant {
        LoopPlant {
            servo_bandwidth_hz: bandwidth,
            latency,
            wrench_cutoff_hz: 40.0,
            stiffness: 3000.0,
        }
    }

    #[test]
    fn tuned_gains_have_the_target_margin_or_the_ceiling_crossover() {
        for (bw, lat) in [
            (f64::INFINITY, 0.0),
            (4.0, 0.004),
            (1.6, 0.002),
            (0.5, 0.01),
            (10.0, 0.05),
        ] {
            let p = plant(bw, lat);
            let (kp, kd) = tune(&p, 50.0, 2.0);
            let m = margins(&p, kp, kd);
            assert!(m.phase_margin_deg >= 50.0 - 1e-3, "{bw} {lat}: {m:?}");
            assert!(m.crossover_hz <= 2.0 + 1e-6, "{bw} {lat}: {m:?}");
            // Either at the ceiling or at the margin.
            assert!(
                (m.crossover_hz - 2.0).abs() < 1e-6 || (m.phase_margin_deg - 50.0).abs() < 0.1,
                "{bw} {lat}: {m:?}"
            );
            // Where the margin binds, twice the gain has less.
            if (m.crossover_hz - 2.0).abs() > 1e-6 {
                assert!(margins(&p, 2.0 * kp, 2.0 * kd).phase_margin_deg < m.phase_margin_deg);
            }
        }
    }

    #[test]
    fn slower_servos_and_more_latency_get_lower_gains() {
        let fast = tune(&plant(10.0, 0.002), 50.0, 5.0).0;
        let slow = tune(&plant(1.0, 0.002), 50.0, 5.0).0;
        let late = tune(&plant(10.0, 0.03), 50.0, 5.0).0;
        assert!(slow < fast && late < fast, "{fast} {slow} {late}");
    }

    #[test]
    fn the_delay_margin_is_the_latency_that_makes_the_loop_marginal() {
        let p = plant(2.0, 0.004);
        let (kp, kd) = tune(&p, 45.0, 2.0);
        let m = margins(&p, kp, kd);
        let at_limit = LoopPlant {
            latency: p.latency + m.delay_margin_s,
            ..p
        };
        let pm = margins(&at_limit, kp, kd).phase_margin_deg;
        assert!(pm.abs() < 0.5, "{pm}");
    }
}
