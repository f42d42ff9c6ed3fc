//! The 2-D protocol of the field's method comparisons (Towell et al. 2010, Lin et al. 2015, and
//! the authors' comparison of their closed form against them): a known null-space policy under a
//! random constant constraint per trajectory, with or without a task, and measured-SNR noise.

use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

use capl_sim::{Result, SimError};

/// The protocol's parameters (defaults as specified for the comparison).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Protocol2d {
    /// Trajectories per dataset (50).
    pub trajectories: usize,
    /// Samples per trajectory (100: 2 s at 50 Hz).
    pub samples: usize,
    /// Sample period (0.02 s).
    pub dt: f64,
    /// `b ~ U(-b_max, b_max)` per trajectory when `with_task`, else `b = 0` (0.3).
    pub b_max: f64,
    /// Whether the trajectories carry a task `b ≠ 0`.
    pub with_task: bool,
    /// Start states `x₀ ~ U(-start, start)²` (1.0).
    pub start: f64,
}

impl Default for Protocol2d {
    fn default() -> Self {
        Self {
            trajectories: 50,
            samples: 100,
            dt: 0.02,
            b_max: 0.3,
            with_task: false,
            start: 1.0,
        }
    }
}

/// One trajectory with its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory2d {
    /// States, one `[x, y]` per sample.
    pub x: Vec<[f64; 2]>,
    /// Actions `u = A⁺ b + N π(x)` (noisy after [`add_noise`]).
    pub u: Vec<[f64; 2]>,
    /// The true policy `π(x)` at each state.
    pub pi: Vec<[f64; 2]>,
    /// The true constraint row `A = [cos t₀, sin t₀]`.
    pub a: [f64; 2],
    /// The true task `b`.
    pub b: f64,
}

impl Trajectory2d {
    /// `N = I - AᵀA` (row-major 2 x 2).
    pub fn projector(&self) -> [f64; 4] {
        let [c, s] = self.a;
        [1.0 - c * c, -c * s, -c * s, 1.0 - s * s]
    }
}

/// The null-space policy of the protocol: the polar field `ṙ = r(-0.5 - r²)`, `θ̇ = 1` in
/// Cartesian coordinates, `π(x) = [x(-0.5 - r²) - y, y(-0.5 - r²) + x]`.
pub fn policy_2d(x: [f64; 2]) -> [f64; 2] {
    let r2 = x[0] * x[0] + x[1] * x[1];
    let g = -0.5 - r2;
    [x[0] * g - x[1], x[1] * g + x[0]]
}

impl Protocol2d {
    /// One dataset: each trajectory draws `t₀ ~ U(0, 2π)`, `b` and `x₀`, then integrates
    /// `x_{k+1} = x_k + u_k dt` (Euler at the sample rate) with noiseless `u`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for zero sizes or a non-positive `dt`.
    pub fn generate(&self, seed: u64) -> Result<Vec<Trajectory2d>> {
        if self.trajectories == 0 || self.samples == 0 || self.dt.is_nan() || self.dt <= 0.0 {
            return Err(SimError::InvalidParameter {
                name: "protocol sizes and dt",
                value: self.dt,
                hint: "at least one trajectory of one sample, dt > 0",
            });
        }
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        (0..self.trajectories)
            .map(|_| {
                let t0 = rng.random_range(0.0..std::f64::consts::TAU);
                let a = [t0.cos(), t0.sin()];
                let b = if self.with_task {
                    rng.random_range(-self.b_max..=self.b_max)
                } else {
                    0.0
                };
                let mut x = [
                    rng.random_range(-self.start..=self.start),
                    rng.random_range(-self.start..=self.start),
                ];
                let mut t = Trajectory2d {
                    x: Vec::with_capacity(self.samples),
                    u: Vec::with_capacity(self.samples),
                    pi: Vec::with_capacity(self.samples),
                    a,
                    b,
                };
                for _ in 0..self.samples {
                    let p = policy_2d(x);
                    let ap = a[0] * p[0] + a[1] * p[1];
                    // u = A⁺ b + (I - AᵀA) π with a unit row A.
                    let u = [a[0] * (b - ap) + p[0], a[1] * (b - ap) + p[1]];
                    t.x.push(x);
                    t.u.push(u);
                    t.pi.push(p);
                    x = [x[0] + u[0] * self.dt, x[1] + u[1] * self.dt];
                }
                Ok(t)
            })
            .collect()
    }
}

/// Adds white Gaussian noise to every action at `snr_db` (noise power = the measured mean power
/// `mean(u_x² + u_y²) / 2` of the actions divided by `10^(snr/10)`), seeded. Returns the noisy
/// trajectories and the SNR measured back from the added noise.
///
/// # Errors
/// [`SimError::InvalidParameter`] for a non-finite SNR or actions without power.
pub fn add_noise(
    data: &[Trajectory2d],
    snr_db: f64,
    seed: u64,
) -> Result<(Vec<Trajectory2d>, f64)> {
    let (mut power, mut count) = (0.0, 0usize);
    for t in data {
        for u in &t.u {
            power += u[0] * u[0] + u[1] * u[1];
            count += 2;
        }
    }
    let power = power / count.max(1) as f64;
    if !snr_db.is_finite() || power.is_nan() || power <= 0.0 {
        return Err(SimError::InvalidParameter {
            name: "snr_db / action power",
            value: snr_db,
            hint: "a finite SNR and actions that are not all zero",
        });
    }
    let sigma = (power / 10f64.powf(snr_db / 10.0)).sqrt();
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut noise_power = 0.0;
    let noisy = data
        .iter()
        .map(|t| {
            let mut t = t.clone();
            for u in &mut t.u {
                for v in u.iter_mut() {
                    let e: f64 = StandardNormal.sample(&mut rng);
                    let e = e * sigma;
                    noise_power += e * e;
                    *v += e;
                }
            }
            t
        })
        .collect();
    let measured = 10.0 * (power / (noise_power / count.max(1) as f64)).log10();
    Ok((noisy, measured))
}
