//! A person's wiping motion recorded by a fingertip tracker, the data a user without a robot
//! brings: irregular stamps around 50 Hz, circles that drift and wander, a hand that is not
//! exactly on the surface, and the tracker's own glitches.

use capl_dataset::{Annotation, Dataset, DatasetMetadata, Demonstration, VelocitySource};
use capl_kinematics::nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

use crate::error::{Result, SimError};
use crate::surface::Surface;

/// A fingertip tracker's recording of a person wiping circles on `surface`, expressed as the
/// three prismatic joints `x`, `y`, `z` of `datasets/robots/tracker_xyz.urdf` (joint
/// positions are the fingertip's position in m, velocities its velocity in m/s).
///
/// The person draws circles of radius `radius` (m) at about `turns_per_s` turns per second in
/// the plane through `centre` with normal `normal`, carried onto the surface (its closest
/// point, plus the hand's offset along the surface normal):
///
/// * the radius wanders ±`radius_wander` (mean-reverting, 0.5 s) and the centre drifts by
///   `centre_drift` (mean-reverting, 5 s); the speed varies ±10 %;
/// * the hand sits off the surface by a mean-reverting offset of RMS `off_surface` (1 s);
///   every wander is low-passed at 0.3 s, as a hand moves smoothly;
/// * stamps every `1/rate_hz` s ± 20 % (16-24 ms at 50 Hz), positions with `noise` (m) of
///   tracker noise, velocities the tracker's own estimate (the motion's derivative plus
///   `velocity_noise`);
/// * glitches: `mirror_stretches` stretches of 40-60 samples where the tracker reports the
///   mirror image of the point through the tracker's `x = 0` plane (`x -> -x`, position and
///   velocity), `spikes` single samples
///   displaced at 28 m/s, and `dropouts` gaps of 0.2-0.5 s without samples.
///
/// Ground truth (annotation "wiping"): `circle_radius`, `plane_normal` (the circles' plane),
/// `glitch_samples` (indices of the mirrored and spiked samples).
#[derive(Debug, Clone)]
pub struct FingertipTracker<S> {
    /// The surface touched.
    pub surface: S,
    /// Circle centre (m) and the normal of the plane the circles are drawn in.
    pub centre: [f64; 3],
    /// See `centre`.
    pub normal: [f64; 3],
    /// Mean circle radius (m).
    pub radius: f64,
    /// Radius wander amplitude (m).
    pub radius_wander: f64,
    /// Centre drift amplitude (m).
    pub centre_drift: f64,
    /// Turns per second.
    pub turns_per_s: f64,
    /// RMS of the hand's offset from the surface (m).
    pub off_surface: f64,
    /// Recording length (s).
    pub seconds: f64,
    /// Nominal sample rate (Hz).
    pub rate_hz: f64,
    /// Position noise σ (m).
    pub noise: f64,
    /// Noise σ of the tracker's velocity estimate (m/s).
    pub velocity_noise: f64,
    /// Mirror-image stretches.
    pub mirror_stretches: usize,
    /// Single-sample spikes.
    pub spikes: usize,
    /// Gaps without samples.
    pub dropouts: usize,
    /// Seed of everything random.
    pub seed: u64,
}

impl<S: Surface> FingertipTracker<S> {
    /// A minute of 4 cm circles at 0.25 turns per second on `surface` around `centre` (the
    /// circles' plane normal `normal`), 50 Hz, 0.2 mm and 1 cm/s noise, 2 mm off the surface,
    /// two mirror stretches, three spikes and two dropouts.
    pub fn new(surface: S, centre: [f64; 3], normal: [f64; 3]) -> Self {
        Self {
            surface,
            centre,
            normal,
            radius: 0.04,
            radius_wander: 0.004,
            centre_drift: 0.005,
            turns_per_s: 0.25,
            off_surface: 0.002,
            seconds: 60.0,
            rate_hz: 50.0,
            noise: 2e-4,
            velocity_noise: 0.01,
            mirror_stretches: 2,
            spikes: 3,
            dropouts: 2,
            seed: 1,
        }
    }

    /// The recording as a one-demonstration dataset (robot `tracker_xyz`).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for a non-positive rate, length or radius, or a zero
    /// normal; dataset errors.
    pub fn generate(&self) -> Result<Dataset> {
        let n = Vector3::from(self.normal);
        if !(self.rate_hz > 0.0 && self.seconds > 0.0 && self.radius > 0.0 && n.norm() > 0.0) {
            return Err(SimError::InvalidParameter {
                name: "tracker rate / seconds / radius / normal",
                value: self
                    .rate_hz
                    .min(self.seconds)
                    .min(self.radius)
                    .min(n.norm()),
                hint: "a positive rate, length and radius and a non-zero normal",
            });
        }
        let n = n.normalize();
        let seed_axis = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = (seed_axis - n * n.dot(&seed_axis)).normalize();
        let e2 = n.cross(&e1);
        let mut rng = Pcg64Mcg::seed_from_u64(self.seed);
        let gauss = |r: &mut Pcg64Mcg| -> f64 { StandardNormal.sample(r) };
        // The person's motion on a 1 ms grid: mean-reverting wanders, then the surface.
        let h = 1e-3;
        let steps = (self.seconds / h).ceil() as usize + 2;
        let ou = |x: &mut f64, tau: f64, sigma: f64, z: f64| {
            *x += -*x * h / tau + sigma * (2.0 * h / tau).sqrt() * z;
        };
        let (mut dr, mut dc, mut ds, mut off) = (0.0, [0.0; 2], 0.0, 0.0);
        // A hand moves smoothly: each wander is low-passed (0.3 s) before it moves the point.
        let mut smooth = [0.0f64; 5];
        let lp = |y: &mut f64, x: f64| *y += (x - *y) * h / 0.3;
        let mut phase: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let omega = std::f64::consts::TAU * self.turns_per_s;
        let c0 = Vector3::from(self.centre);
        let mut path = Vec::with_capacity(steps);
        for _ in 0..steps {
            let z: [f64; 5] = std::array::from_fn(|_| gauss(&mut rng));
            ou(&mut dr, 0.5, self.radius_wander, z[0]);
            ou(&mut dc[0], 5.0, self.centre_drift, z[1]);
            ou(&mut dc[1], 5.0, self.centre_drift, z[2]);
            ou(&mut ds, 2.0, 0.1, z[3]);
            ou(&mut off, 1.0, self.off_surface, z[4]);
            for (y, x) in smooth.iter_mut().zip([dr, dc[0], dc[1], ds, off]) {
                lp(y, x);
            }
            let [sr, sc0, sc1, ss, so] = smooth;
            phase += omega * (1.0 + ss) * h;
            let r = self.radius + sr;
            let planar = c0 + e1 * (sc0 + r * phase.cos()) + e2 * (sc1 + r * phase.sin());
            let sp = self.surface.closest(&planar);
            path.push(sp.point + sp.normal * so);
        }
        // Stamps with jitter and dropouts.
        let dt = 1.0 / self.rate_hz;
        let mut times = Vec::new();
        let mut t = 0.0;
        let gaps: Vec<(f64, f64)> = (0..self.dropouts)
            .map(|_| {
                let start = rng.random_range(0.1..0.9) * self.seconds;
                (start, start + rng.random_range(0.2..0.5))
            })
            .collect();
        while t < self.seconds {
            if !gaps.iter().any(|&(a, b)| t >= a && t < b) {
                times.push(t);
            }
            t += dt * (1.0 + 0.2 * rng.random_range(-1.0..1.0));
        }
        let count = times.len();
        let mut q = Vec::with_capacity(3 * count);
        let mut u = Vec::with_capacity(3 * count);
        for &t in &times {
            let k = ((t / h).round() as usize).clamp(1, steps - 2);
            let v = (path[k + 1] - path[k - 1]) / (2.0 * h);
            for j in 0..3 {
                q.push(path[k][j] + self.noise * gauss(&mut rng));
                u.push(v[j] + self.velocity_noise * gauss(&mut rng));
            }
        }
        // The tracker's glitches.
        let mut glitched = Vec::new();
        for _ in 0..self.mirror_stretches {
            let len = rng.random_range(40..=60).min(count / 4);
            let start = rng.random_range(0..count.saturating_sub(len).max(1));
            for k in start..start + len {
                q[3 * k] = -q[3 * k];
                u[3 * k] = -u[3 * k];
                glitched.push(k);
            }
        }
        for _ in 0..self.spikes {
            let k = rng.random_range(1..count.max(2) - 1);
            let d = Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)).normalize();
            for j in 0..3 {
                q[3 * k + j] += d[j] * 28.0 * dt;
                u[3 * k + j] = d[j] * 28.0;
            }
            glitched.push(k);
        }
        glitched.sort_unstable();
        glitched.dedup();
        let stamps: Vec<u64> = times.iter().map(|t| (t * 1e9).round() as u64).collect();
        let end_s = times.last().copied().unwrap_or(0.0);
        let demo = Demonstration::new(
            "fingertip wiping",
            vec!["x".into(), "y".into(), "z".into()],
            stamps,
            q,
            u,
            VelocitySource::Measured,
        )?
        .with_annotation(Annotation {
            label: "wiping".into(),
            start_s: 0.0,
            end_s,
            truth: [
                ("circle_radius".to_owned(), vec![self.radius]),
                ("plane_normal".to_owned(), n.as_slice().to_vec()),
                (
                    "glitch_samples".to_owned(),
                    glitched.iter().map(|&k| k as f64).collect(),
                ),
            ]
            .into_iter()
            .collect(),
        })?
        .with_metadata("surface", self.surface.describe());
        let mut metadata = DatasetMetadata::new("tracker_xyz");
        metadata.generator = Some(format!(
            "capl-sim {}: fingertip tracker, {}",
            env!("CARGO_PKG_VERSION"),
            self.surface.describe()
        ));
        metadata.seed = Some(self.seed);
        Ok(Dataset {
            metadata,
            demonstrations: vec![demo],
        })
    }
}

/// A tracker session on several flat tables, one stream: for each unit normal in `normals`, a
/// glitch-free [`FingertipTracker`] recording of `seconds` on a table through a point 30 cm
/// further along x than the last, then (between tables) 1 s with the hand at rest (velocity
/// noise only) and 2 s lifting it 5 cm and moving it to the next table's first point
/// (minimum jerk), sampled every 20 ms. The true tables are annotations `"table k"` (times in
/// the stream, ground truth `plane_normal`).
///
/// # Errors
/// [`SimError::InvalidParameter`] without tables or with a zero normal; the recordings'
/// errors.
pub fn tracker_session(normals: &[[f64; 3]], seconds: f64, seed: u64) -> Result<Dataset> {
    if normals.is_empty() {
        return Err(SimError::InvalidParameter {
            name: "tracker session tables",
            value: 0.0,
            hint: "at least one table normal",
        });
    }
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5e55);
    let (mut stamps, mut q, mut u) = (Vec::<u64>::new(), Vec::<f64>::new(), Vec::<f64>::new());
    let mut tables = Vec::new();
    let step = 0.02;
    let mut t_end = 0.0f64;
    for (i, normal) in normals.iter().enumerate() {
        let c = [0.1 + 0.3 * i as f64, 0.05 * i as f64, 0.2];
        let plane = crate::surface::Plane::new(c, *normal)?;
        let ds = FingertipTracker {
            seed: seed.wrapping_add(i as u64),
            seconds,
            mirror_stretches: 0,
            spikes: 0,
            dropouts: 0,
            ..FingertipTracker::new(plane, c, *normal)
        }
        .generate()?;
        let d = &ds.demonstrations[0];
        if let Some(last) = q.len().checked_sub(3).map(|k| [q[k], q[k + 1], q[k + 2]]) {
            let first = [d.q()[0], d.q()[1], d.q()[2]];
            let mut push = |t: f64, p: [f64; 3], v: [f64; 3], rng: &mut Pcg64Mcg| {
                stamps.push((t * 1e9).round() as u64);
                for j in 0..3 {
                    let z: f64 = StandardNormal.sample(rng);
                    q.push(p[j]);
                    u.push(v[j] + 0.01 * z);
                }
            };
            let rest = (1.0 / step) as usize;
            for k in 1..=rest {
                push(t_end + k as f64 * step, last, [0.0; 3], &mut rng);
            }
            let t0 = t_end + rest as f64 * step;
            let moves = (2.0 / step) as usize;
            for k in 1..=moves {
                let s = k as f64 / moves as f64;
                let m = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
                let dm = (30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4)) / 2.0;
                let (pi, lift) = (std::f64::consts::PI, 0.05);
                let p = std::array::from_fn(|j| {
                    last[j]
                        + (first[j] - last[j]) * m
                        + if j == 2 { lift * (pi * s).sin() } else { 0.0 }
                });
                let v = std::array::from_fn(|j| {
                    (first[j] - last[j]) * dm
                        + if j == 2 {
                            lift * pi * (pi * s).cos() / 2.0
                        } else {
                            0.0
                        }
                });
                push(t0 + k as f64 * step, p, v, &mut rng);
            }
            t_end = t0 + moves as f64 * step;
        }
        let offset = if stamps.is_empty() { 0.0 } else { t_end + step };
        let times = d.times_s();
        for (k, t) in times.iter().enumerate() {
            stamps.push(((offset + t) * 1e9).round() as u64);
            q.extend_from_slice(&d.q()[3 * k..3 * k + 3]);
            u.extend_from_slice(&d.u()[3 * k..3 * k + 3]);
        }
        let last_t = offset + times.last().copied().unwrap_or(0.0);
        tables.push((
            offset,
            last_t,
            d.annotations()[0].truth["plane_normal"].clone(),
        ));
        t_end = last_t;
    }
    let mut demo = Demonstration::new(
        "tracker session",
        vec!["x".into(), "y".into(), "z".into()],
        stamps,
        q,
        u,
        VelocitySource::Measured,
    )?;
    for (k, (start_s, end_s, n)) in tables.into_iter().enumerate() {
        demo = demo.with_annotation(Annotation {
            label: format!("table {}", k + 1),
            start_s,
            end_s,
            truth: [("plane_normal".to_owned(), n)].into_iter().collect(),
        })?;
    }
    let mut metadata = DatasetMetadata::new("tracker_xyz");
    metadata.generator = Some(format!(
        "capl-sim {}: fingertip tracker session on {} tables",
        env!("CARGO_PKG_VERSION"),
        normals.len()
    ));
    metadata.seed = Some(seed);
    Ok(Dataset {
        metadata,
        demonstrations: vec![demo],
    })
}
