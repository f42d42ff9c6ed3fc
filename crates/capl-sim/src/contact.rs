//! Compliant sponge contact between the tool face and a surface, and the force/torque sensor
//! that measures it.

use capl_kinematics::Wrench;
use capl_kinematics::nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

use crate::error::{Result, SimError};
use crate::surface::Surface;

/// Parameters of the sponge: a compliant disc on the tool face.
///
/// The face is the disc of radius [`radius`](Self::radius) about the tool point, orthogonal to
/// the tool axis `z_T` (which points from the flange into the surface). It is sampled by a
/// centre point and [`rings`](Self::rings) rings of 8 points, each point carrying an equal
/// share of the disc's area. At a point `p_i` with penetration `δ_i = max(0, -d(p_i))` into
/// the surface (outward normal `n_i` at the closest point) and penetration rate `δ̇_i`:
///
/// ```text
/// f_n,i = w_i · max(0, k δ_i + c δ̇_i)                      (normal, never pulling)
/// f_t,i = -μ f_n,i · v_t,i / sqrt(‖v_t,i‖² + ε²)           (regularised Coulomb friction)
/// ```
///
/// The wrench on the tool is the sum of `f_n,i n_i + f_t,i` with its moment about the tool
/// point, each acting at its point's closest surface point (a pressed sponge meets the
/// surface `δ_i` closer to the flange than its uncompressed face, so friction has a moment
/// about the tool point). A tool tilted relative to the surface presses one side of the disc harder, which
/// gives the misalignment torques `m_x`, `m_y` of §5 with the sign that turns the face back
/// onto the surface; sliding gives friction against the motion; a lifted tool gives zero.
///
/// Defaults: a kitchen-sponge-like `k` = 3000 N/m (6 N at 2 mm), `c` = 30 N s/m, radius
/// 25 mm, `μ` = 0.4, `ε` = 2 mm/s, 2 rings (17 points).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpongeParams {
    /// Total normal stiffness `k` (N/m).
    pub stiffness: f64,
    /// Total normal damping `c` (N s/m).
    pub damping: f64,
    /// Face radius (m).
    pub radius: f64,
    /// Coulomb friction coefficient `μ`.
    pub friction: f64,
    /// Friction regularisation speed `ε` (m/s).
    pub slip_speed: f64,
    /// Rings of 8 sample points (0 = centre only).
    pub rings: usize,
}

impl Default for SpongeParams {
    fn default() -> Self {
        Self {
            stiffness: 3000.0,
            damping: 30.0,
            radius: 0.025,
            friction: 0.4,
            slip_speed: 0.002,
            rings: 2,
        }
    }
}

/// The contact state of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Contact {
    /// Wrench the surface exerts on the tool: world axes, moments about the tool point.
    pub wrench_world: Wrench,
    /// The same in tool axes (`x_T`, `y_T`, `z_T`), moments about the tool point (the
    /// contact point of §5).
    pub wrench_tool: Wrench,
    /// Deepest penetration over the face (m, 0 without contact).
    pub max_penetration: f64,
    /// Signed distance of the tool point itself (m).
    pub tool_distance: f64,
    /// Whether any face point touches.
    pub in_contact: bool,
}

/// The sponge model with its sample points (built once).
#[derive(Debug, Clone)]
pub struct Sponge {
    params: SpongeParams,
    /// Sample points in tool coordinates (z = 0) and their area weights.
    points: Vec<(Vector3<f64>, f64)>,
}

impl Sponge {
    /// A sponge with `params`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for a negative or non-finite parameter or zero radius.
    pub fn new(params: SpongeParams) -> Result<Self> {
        for (name, v) in [
            ("sponge stiffness", params.stiffness),
            ("sponge damping", params.damping),
            ("sponge friction", params.friction),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::InvalidParameter {
                    name,
                    value: v,
                    hint: "must be finite and non-negative",
                });
            }
        }
        for (name, v) in [
            ("sponge radius", params.radius),
            ("sponge slip speed", params.slip_speed),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::InvalidParameter {
                    name,
                    value: v,
                    hint: "must be finite and positive",
                });
            }
        }
        // Equal-area rings: ring j (1-based) at radius R sqrt((j - 1/2) / rings) ... with the
        // centre point as one more cell: 1 + 8 rings cells, each area A / (1 + 8 rings).
        let cells = 1 + 8 * params.rings;
        let w = 1.0 / cells as f64;
        let mut points = vec![(Vector3::zeros(), w)];
        for j in 1..=params.rings {
            let r = params.radius * ((j as f64) / params.rings as f64).sqrt() * 0.9;
            for k in 0..8 {
                let a = std::f64::consts::TAU * (k as f64 + 0.5 * (j % 2) as f64) / 8.0;
                points.push((Vector3::new(r * a.cos(), r * a.sin(), 0.0), w));
            }
        }
        Ok(Self { params, points })
    }

    /// The parameters.
    pub fn params(&self) -> &SpongeParams {
        &self.params
    }

    /// The contact of the tool face with `surface`, for the tool point `p` with rotation `r`
    /// (columns `x_T`, `y_T`, `z_T`) moving with linear velocity `v` and angular velocity `w`
    /// (world). No allocation.
    pub fn contact(
        &self,
        surface: &dyn Surface,
        p: &Vector3<f64>,
        r: &Matrix3<f64>,
        v: &Vector3<f64>,
        w: &Vector3<f64>,
    ) -> Contact {
        let prm = &self.params;
        let mut force = Vector3::zeros();
        let mut torque = Vector3::zeros();
        let mut max_pen = 0.0f64;
        let mut touching = false;
        for (local, weight) in &self.points {
            let offset = r * local;
            let pi = p + offset;
            let sp = surface.closest(&pi);
            let pen = -sp.distance;
            if pen <= 0.0 {
                continue;
            }
            touching = true;
            max_pen = max_pen.max(pen);
            let vi = v + w.cross(&offset);
            let pen_rate = -sp.normal.dot(&vi);
            let fn_mag = weight * (prm.stiffness * pen + prm.damping * pen_rate).max(0.0);
            let vt = vi - sp.normal * sp.normal.dot(&vi);
            let ft =
                -vt * (prm.friction * fn_mag / (vt.norm_squared() + prm.slip_speed.powi(2)).sqrt());
            let fi = sp.normal * fn_mag + ft;
            force += fi;
            // Acting where the sponge meets the surface: for a pressed sponge that is the
            // penetration closer to the flange than the uncompressed face.
            torque += (sp.point - p).cross(&fi);
        }
        let world = Wrench::new(force, torque);
        let tool = Wrench::new(r.transpose() * force, r.transpose() * torque);
        Contact {
            wrench_world: world,
            wrench_tool: tool,
            max_penetration: max_pen,
            tool_distance: surface.closest(p).distance,
            in_contact: touching,
        }
    }
}

/// Parameters of the force/torque sensor.
///
/// The sensor sits on the tool axis a distance `d_S` behind the contact point (towards the
/// flange, §7.1), with the tool's axes, and reports the wrench the environment exerts on the
/// tool, moments about its own origin — so a user recovers the contact wrench with
/// [`Wrench::sensor_to_contact`]`(d_S)`. Readings are refreshed at `rate_hz` (held between
/// refreshes), with a constant bias, white Gaussian noise per component and an optional
/// first-order low-pass (the sensor's own filter). Read with the tool's rotation
/// ([`FtSensor::read_oriented`]) it also carries the tool's weight: a mass `tool_mass` whose
/// centre sits `tool_com` along the tool axis from the sensor origin, under gravity along the
/// base's `-z`. Defaults: an ATI Gamma-like sensor, d_S = 0.06 m (the datasets/robots wiping
/// tool), 0.05 N / 0.002 N m noise, no bias, no filter, no tool mass, 1 kHz.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorParams {
    /// Distance `d_S` from the sensor origin to the contact point along the tool axis (m).
    pub d_s: f64,
    /// Force noise standard deviation (N).
    pub force_noise: f64,
    /// Torque noise standard deviation (N m).
    pub torque_noise: f64,
    /// Constant bias `[f; m]` in sensor axes.
    pub bias: [f64; 6],
    /// Refresh rate (Hz).
    pub rate_hz: f64,
    /// Cut-off of the sensor's first-order low-pass (Hz; infinite for none).
    pub lowpass_hz: f64,
    /// Mass of the tool beyond the sensor (kg).
    pub tool_mass: f64,
    /// Distance of the tool's centre of mass from the sensor origin along the tool axis (m).
    pub tool_com: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            d_s: 0.06,
            force_noise: 0.05,
            torque_noise: 0.002,
            bias: [0.0; 6],
            rate_hz: 1000.0,
            lowpass_hz: f64::INFINITY,
            tool_mass: 0.0,
            tool_com: 0.0,
        }
    }
}

/// A force/torque sensor with its noise generator (deterministic from the seed).
#[derive(Debug, Clone)]
pub struct FtSensor {
    params: SensorParams,
    rng: Pcg64Mcg,
    held: Wrench,
    filtered: Option<[f64; 6]>,
    next_sample: f64,
}

impl FtSensor {
    /// A sensor with `params` and noise seed `seed`.
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for negative noise, non-positive rate or non-finite
    /// values.
    pub fn new(params: SensorParams, seed: u64) -> Result<Self> {
        for (name, v) in [
            ("sensor force noise", params.force_noise),
            ("sensor torque noise", params.torque_noise),
            ("sensor distance d_S", params.d_s),
            ("sensor tool mass", params.tool_mass),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SimError::InvalidParameter {
                    name,
                    value: v,
                    hint: "must be finite and non-negative",
                });
            }
        }
        if !(params.rate_hz.is_finite() && params.rate_hz > 0.0) {
            return Err(SimError::InvalidParameter {
                name: "sensor rate",
                value: params.rate_hz,
                hint: "must be finite and positive (Hz)",
            });
        }
        if params.lowpass_hz.is_nan() || params.lowpass_hz <= 0.0 {
            return Err(SimError::InvalidParameter {
                name: "sensor low-pass",
                value: params.lowpass_hz,
                hint: "must be positive (Hz; inf for none)",
            });
        }
        if !params.tool_com.is_finite() {
            return Err(SimError::InvalidParameter {
                name: "sensor tool centre of mass",
                value: params.tool_com,
                hint: "must be finite (m)",
            });
        }
        if let Some(b) = params.bias.iter().find(|b| !b.is_finite()) {
            return Err(SimError::InvalidParameter {
                name: "sensor bias",
                value: *b,
                hint: "must be finite",
            });
        }
        Ok(Self {
            params,
            rng: Pcg64Mcg::seed_from_u64(seed),
            held: Wrench::default(),
            filtered: None,
            next_sample: 0.0,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SensorParams {
        &self.params
    }

    /// The reading at time `t` for the contact wrench `contact` (tool axes, moments about the
    /// contact point), without the tool's weight: moved to the sensor origin, plus bias and
    /// noise, low-passed, refreshed at the sensor rate. No allocation.
    pub fn read(&mut self, t: f64, contact: &Wrench) -> Wrench {
        self.sample(t, contact, None)
    }

    /// As [`read`](Self::read), with the tool's weight for the tool rotation `r` (columns
    /// `x_T`, `y_T`, `z_T` in the base frame).
    pub fn read_oriented(&mut self, t: f64, contact: &Wrench, r: &Matrix3<f64>) -> Wrench {
        self.sample(t, contact, Some(r))
    }

    fn sample(&mut self, t: f64, contact: &Wrench, r: Option<&Matrix3<f64>>) -> Wrench {
        if t + 1e-12 >= self.next_sample {
            // Moments about the sensor origin, which is at -d_S z from the contact point.
            let mut at_sensor = contact.shifted(&Vector3::new(0.0, 0.0, -self.params.d_s));
            if let (Some(r), true) = (r, self.params.tool_mass > 0.0) {
                let weight = r.transpose()
                    * Vector3::new(0.0, 0.0, -STANDARD_GRAVITY * self.params.tool_mass);
                at_sensor.force += weight;
                at_sensor.torque += Vector3::new(0.0, 0.0, self.params.tool_com).cross(&weight);
            }
            let b = self.params.bias;
            let mut noisy = [0.0; 6];
            for (i, v) in at_sensor.to_array().iter().enumerate() {
                let sd = if i < 3 {
                    self.params.force_noise
                } else {
                    self.params.torque_noise
                };
                let e: f64 = StandardNormal.sample(&mut self.rng);
                noisy[i] = v + b[i] + sd * e;
            }
            let period = 1.0 / self.params.rate_hz;
            if self.params.lowpass_hz.is_finite() {
                let tau = 1.0 / (std::f64::consts::TAU * self.params.lowpass_hz);
                let alpha = period / (tau + period);
                let f = self.filtered.get_or_insert(noisy);
                for (fi, ni) in f.iter_mut().zip(noisy) {
                    *fi += (ni - *fi) * alpha;
                }
                noisy = *f;
            }
            self.held = Wrench::from_array(noisy);
            self.next_sample = if self.next_sample + period > t {
                self.next_sample + period
            } else {
                t + period
            };
        }
        self.held
    }
}

/// Standard gravity (m/s²), along the base's `-z`.
pub const STANDARD_GRAVITY: f64 = 9.80665;
