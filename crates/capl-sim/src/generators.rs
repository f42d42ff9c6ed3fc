//! The paper's demonstration generators (§6.1, §6.2, §7.1, §7.2), each writing a capl-dataset
//! [`Dataset`] with the ground truth in annotations and metadata.

use std::collections::BTreeMap;

use capl_dataset::{
    Annotation, Dataset, DatasetMetadata, Demonstration, VelocitySource, WrenchSeries,
};
use capl_kinematics::nalgebra::{DMatrix, DVector, Rotation3, Vector3};
use capl_kinematics::{ChainData, SerialChain};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

use crate::contact::{FtSensor, SensorParams, Sponge, SpongeParams};
use crate::error::{Result, SimError};
use crate::surface::{Plane, Surface};

const GENERATOR: &str = concat!("capl-sim ", env!("CARGO_PKG_VERSION"));

fn stamps(t: usize, dt: f64) -> Vec<u64> {
    (0..t)
        .map(|k| (k as f64 * dt * 1e9).round() as u64)
        .collect()
}

fn truth_map(entries: &[(&str, Vec<f64>)]) -> BTreeMap<String, Vec<f64>> {
    entries
        .iter()
        .map(|(k, v)| ((*k).to_owned(), v.clone()))
        .collect()
}

// ---------------------------------------------------------------------------------------------
// §6.1

/// §6.1, the particle: two demonstrations of a point moving at constant speed on the unit
/// circle about the origin, in the planes through the origin at ±60° to the `y` axis (normals
/// `[0, ∓sin 60°, cos 60°]`), 500 samples over one 5 s revolution from `[1, 0, 0]`. State `x`
/// is the position, action `u` the velocity; noiseless, so `A u = 0` holds to rounding.
///
/// Ground truth per demonstration (annotation `"plane"`): `plane_normal`.
///
/// # Errors
/// Only on an internal inconsistency (never for these fixed parameters).
pub fn particle() -> Result<Dataset> {
    let (s, c) = (60f64.to_radians().sin(), 60f64.to_radians().cos());
    let omega = std::f64::consts::TAU / 5.0;
    let mut demos = Vec::new();
    for (k, n) in [[0.0, -s, c], [0.0, s, c]].into_iter().enumerate() {
        let n = Vector3::from(n);
        let e1 = Vector3::x();
        let e2 = n.cross(&e1);
        let (mut q, mut u) = (Vec::with_capacity(1500), Vec::with_capacity(1500));
        for t in 0..500 {
            let th = omega * t as f64 * 0.01;
            let x = e1 * th.cos() + e2 * th.sin();
            let v = (e2 * th.cos() - e1 * th.sin()) * omega;
            q.extend_from_slice(x.as_slice());
            u.extend_from_slice(v.as_slice());
        }
        let names = ["x", "y", "z"].map(String::from).to_vec();
        let demo = Demonstration::new(
            format!("plane {}", k + 1),
            names,
            stamps(500, 0.01),
            q,
            u,
            VelocitySource::Commanded,
        )?
        .with_annotation(Annotation {
            label: "plane".into(),
            start_s: 0.0,
            end_s: 4.99,
            truth: truth_map(&[("plane_normal", n.as_slice().to_vec())]),
        })?;
        demos.push(demo);
    }
    let mut metadata = DatasetMetadata::new("particle");
    metadata.generator = Some(format!("{GENERATOR}: §6.1 particle on two planes"));
    Ok(Dataset {
        metadata,
        demonstrations: demos,
    })
}

// ---------------------------------------------------------------------------------------------
// Shared wiping kinematics

/// The true planar constraint of a table with unit normal `n` through `c` (eqs 27, 31):
/// `A = blockdiag(nᵀ, nᵀ, nᵀ) J_T` and `e = [nᵀ(p_T - c); nᵀx_T; nᵀy_T]`, at the state in `d`.
fn table_constraint(
    d: &ChainData,
    n: &Vector3<f64>,
    c: &Vector3<f64>,
) -> (DMatrix<f64>, DVector<f64>) {
    let jt = d.tool_jacobian();
    let dof = jt.ncols();
    let a = DMatrix::from_fn(3, dof, |i, j| {
        (0..3).map(|k| n[k] * jt[(3 * i + k, j)]).sum::<f64>()
    });
    let e = DVector::from_vec(vec![
        n.dot(&(d.tool_position() - c)),
        n.dot(&d.x_t()),
        n.dot(&d.y_t()),
    ]);
    (a, e)
}

/// `u = A⁺ b + (I - A⁺A) π` (eq 2), the projector applied as `π - A⁺(A π)`.
fn constrained_action(a: &DMatrix<f64>, b: &DVector<f64>, pi: &DVector<f64>) -> DVector<f64> {
    let a_pinv = pinv(a, 1e-12);
    &a_pinv * b + pi - &a_pinv * (a * pi)
}

/// `M⁺` with the singular values at or below `tol` taken as zero (nalgebra's SVD
/// pseudo-inverse). A wide `M` of full row rank and condition number below 100, the
/// demonstrators' usual case, takes the shortcut `M⁺ = Mᵀ (M Mᵀ)⁻¹` through the Cholesky
/// factor of the small Gram matrix: the same matrix to about `κ² ε` (1e-12), without the SVD's
/// iterations. Every other `M` goes through the SVD.
fn pinv(m: &DMatrix<f64>, tol: f64) -> DMatrix<f64> {
    let (r, c) = m.shape();
    if r <= c {
        let g = m * m.transpose();
        if let Some(chol) = g.clone().cholesky() {
            let g_inv = chol.inverse();
            // κ(G) ≤ ‖G‖_F ‖G⁻¹‖_F and σ_min(M)² = 1 / ‖G⁻¹‖_2 ≥ 1 / ‖G⁻¹‖_F.
            let inv_norm = g_inv.norm();
            if g.norm() * inv_norm < 1e4 && inv_norm * tol * tol < 1e-2 {
                return m.transpose() * g_inv;
            }
        }
    }
    m.clone()
        .pseudo_inverse(tol)
        .unwrap_or_else(|_| DMatrix::zeros(c, r))
}

/// Task-priority action: the constraint `A u = b` first, then the tool point's velocity in the
/// plane (its components along `e1`, `e2` of `v`), then the posture velocity `z` in what is
/// left: `u = A⁺b + M⁺(v_t - J_t A⁺ b) + N_2 z` with `J_t = [e1ᵀ; e2ᵀ] J_p`, `M = J_t N`, and
/// `N_2` the projector onto the null space of `[A; J_t]`. Unlike `A⁺b + N J_p⁺ v`, the tool then
/// moves in the plane exactly as commanded.
fn prioritised_action(
    d: &ChainData,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: [&Vector3<f64>; 2],
    v: &Vector3<f64>,
    z: &DVector<f64>,
) -> DVector<f64> {
    prioritised_action_turning(d, a, b, e, v, None, z)
}

/// [`prioritised_action`] with an optional third task between the in-plane velocity and the
/// posture: the tool's rotation rate `ω` about the axis `k` (`kᵀ J_rot q̇ = ω`), the
/// demonstrator turning the tool about its own axis.
fn prioritised_action_turning(
    d: &ChainData,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: [&Vector3<f64>; 2],
    v: &Vector3<f64>,
    turn: Option<(&Vector3<f64>, f64)>,
    z: &DVector<f64>,
) -> DVector<f64> {
    let j = d.jacobian();
    let dof = j.ncols();
    let jt = DMatrix::from_fn(2, dof, |i, c| {
        (0..3).map(|k| e[i][k] * j[(k, c)]).sum::<f64>()
    });
    let vt = DVector::from_vec(vec![e[0].dot(v), e[1].dot(v)]);
    // The projectors are applied, never formed: `N_1 w = w - A⁺(A w)`, `N_2 w = N_1 (w -
    // M⁺(M w))`, and a row `r` times them as `r - (r A⁺) A` and `r - (r M⁺) M`.
    let a_pinv = pinv(a, 1e-10);
    let n1 = |w: &DVector<f64>| w - &a_pinv * (a * w);
    let m = &jt - (&jt * &a_pinv) * a;
    let m_pinv = pinv(&m, 1e-10);
    let n2 = |w: &DVector<f64>| n1(&(w - &m_pinv * (&m * w)));
    let u1 = &a_pinv * b;
    let u2 = &m_pinv * (vt - &jt * &u1);
    let Some((k, omega)) = turn else {
        return u1 + u2 + n2(z);
    };
    let jk = DMatrix::from_fn(1, dof, |_, c| {
        (0..3).map(|i| k[i] * j[(i + 3, c)]).sum::<f64>()
    });
    let r1 = &jk - (&jk * &a_pinv) * a;
    let m3 = &r1 - (&r1 * &m_pinv) * &m;
    let m3_pinv = pinv(&m3, 1e-10);
    let u12 = u1 + u2;
    let u3 = n2(&(&m3_pinv * (DVector::from_element(1, omega) - &jk * &u12)));
    let n3z = n2(&(z - &m3_pinv * (&m3 * z)));
    u12 + u3 + n3z
}

/// The tool's positional Jacobian pseudo-inverse applied to a Cartesian velocity.
fn position_ik(d: &ChainData, v: &Vector3<f64>) -> DVector<f64> {
    let j = d.jacobian();
    let dof = j.ncols();
    let jp = DMatrix::from_fn(3, dof, |i, c| j[(i, c)]);
    pinv(&jp, 1e-10) * DVector::from_column_slice(v.as_slice())
}

/// The circle-tracking velocity of the authors' simulated data (see `robot-facts`): with
/// `c_r` the circle centre relative to the tool in the plane, `κ = w_t S c_r + w_r c_r
/// (1 - ρ/‖c_r‖)` (`S` the +90° rotation about the normal): tangential motion at speed
/// `w_t ‖c_r‖` and radial convergence at rate `w_r`. Returned as a world vector in the plane.
fn circle_velocity(
    p: &Vector3<f64>,
    centre: &Vector3<f64>,
    n: &Vector3<f64>,
    radius: f64,
    w_t: f64,
    w_r: f64,
) -> Vector3<f64> {
    let mut c_r = centre - p;
    c_r -= n * n.dot(&c_r);
    let dist = c_r.norm().max(1e-9);
    n.cross(&c_r) * w_t + c_r * (w_r * (1.0 - radius / dist))
}

fn chain_names(chain: &SerialChain) -> Vec<String> {
    chain.joint_names().map(str::to_owned).collect()
}

// ---------------------------------------------------------------------------------------------
// §6.2

/// §6.2, the simulated KUKA LBR iiwa7 R800 wiping demonstration.
///
/// One trajectory of `duration` s logged every `dt` s (1.5 s at 0.01 s), integrated at 1 ms.
/// The start pose is `q0` perturbed by a uniform ±0.25 rad per joint (from the seed); the
/// table passes through the tool point with its normal along the tool axis there (so the tool
/// starts aligned and in contact, and the scaled SVD applies). The demonstrator's action is
/// `u = A⁺ b + N (π + ε)` (eq 2) with the true `A = blockdiag(nᵀ) J_T`, the alignment task
/// `b = -K_p e` (eq 27, `K_p` = 5), and
///
/// * `π = J_p⁺ κ + S_ηᵀ K_η (η_ref - η)`: circular wiping (radius 5 cm, tangential gain
///   `w_t` = 4 rad/s, radial gain `w_r` = 10 1/s, the tool starting on the circle) mapped to
///   joints by the positional Jacobian's pseudo-inverse, plus a joint-limit-avoidance pull
///   of joints 1, 3 and 7 (`η`) towards the middle of their range (`K_η` = 1 1/s);
/// * `ε`: Gaussian noise of standard deviation `noise_fraction` (5 %) of each joint's
///   velocity limit, drawn once per logged sample. The paper says "5 % of the joint's physical
///   range"; read as the position range (340° on joint 1: 0.3 rad/s) it gives J2 ≈ 0.4, ten
///   times the paper's 2.83e-2; the velocity limit reproduces the paper's magnitude, so that
///   is the reading used. The noise enters the null space only: the tool stays on the table,
///   as a human's jitter would; the task term corrects the drift it causes;
/// * measurement noise of σ = `measurement_noise` (0.01 rad/s) on every recorded velocity
///   (in all directions, so it is what J1 sees: about 3σ² = 3e-4, the paper's J1 magnitude;
///   the paper does not describe its measurement noise).
///
/// Ground truth (annotation `"truth"` over the whole run): `plane_normal`, `plane_point`,
/// `circle_centre`, `circle_radius`, and per sample (sample-major): `pi` (7, the noiseless
/// π), `kappa_world` (3, the commanded tool velocity in the plane, world axes), `eta_ref`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iiwa62 {
    /// Seed of the start pose and the noise.
    pub seed: u64,
    /// Nominal start pose.
    pub q0: [f64; 7],
    /// Duration (s).
    pub duration: f64,
    /// Logging period (s).
    pub dt: f64,
    /// Noise standard deviation as a fraction of each joint's velocity limit.
    pub noise_fraction: f64,
    /// Standard deviation of the velocity measurement noise on every recorded action (rad/s).
    pub measurement_noise: f64,
    /// Alignment gain `K_p`.
    pub k_p: f64,
    /// Tangential and radial gains `(w_t, w_r)`.
    pub gains: (f64, f64),
    /// Circle radius (m).
    pub radius: f64,
}

impl Default for Iiwa62 {
    fn default() -> Self {
        Self {
            seed: 62,
            q0: [0.1, 0.6, -0.2, -1.3, 0.3, 1.1, 0.2],
            duration: 1.5,
            dt: 0.01,
            noise_fraction: 0.05,
            measurement_noise: 0.01,
            k_p: 5.0,
            gains: (4.0, 10.0),
            radius: 0.05,
        }
    }
}

impl Iiwa62 {
    /// Generates the dataset on `chain` (the iiwa7 with its wiping tool tip).
    ///
    /// # Errors
    /// [`SimError::InvalidParameter`] for a chain that is not 7-DoF or bad parameters;
    /// kinematic or dataset errors.
    pub fn generate(&self, chain: &SerialChain) -> Result<Dataset> {
        if chain.dof() != 7 {
            return Err(SimError::DimensionMismatch {
                what: "§6.2 generator: chain dof",
                expected: 7,
                found: chain.dof(),
            });
        }
        if !(self.dt > 0.0 && self.duration >= self.dt && self.noise_fraction >= 0.0) {
            return Err(SimError::InvalidParameter {
                name: "§6.2 duration / dt / noise",
                value: self.dt,
                hint: "dt > 0, duration ≥ dt, noise ≥ 0",
            });
        }
        let mut rng = Pcg64Mcg::seed_from_u64(self.seed);
        let mut q = DVector::from_row_slice(&self.q0);
        for v in q.iter_mut() {
            *v += rng.random_range(-0.25..0.25);
        }
        let limits: Vec<_> = chain.limits().copied().collect();
        let mut d = chain.data();
        chain.tool_features(q.as_slice(), &mut d)?;
        let n = d.z_t();
        let point = *d.tool_position();
        let x0 = d.x_t();
        let centre = point + x0 * self.radius;
        let eta = [0usize, 2, 6];
        let eta_ref: Vec<f64> = eta
            .iter()
            .map(|&j| 0.5 * (limits[j].lower + limits[j].upper))
            .collect();
        let samples = (self.duration / self.dt).round() as usize;
        let substeps = ((self.dt / 1e-3).round() as usize).max(1);
        let h = self.dt / substeps as f64;
        let (mut qs, mut us) = (Vec::new(), Vec::new());
        let (mut pis, mut kappas) = (Vec::new(), Vec::new());
        let (w_t, w_r) = self.gains;
        let policy =
            |q: &DVector<f64>, d: &mut ChainData| -> Result<(DVector<f64>, Vector3<f64>)> {
                chain.tool_features(q.as_slice(), d)?;
                let v = circle_velocity(d.tool_position(), &centre, &n, self.radius, w_t, w_r);
                let mut pi = position_ik(d, &v);
                for (k, &j) in eta.iter().enumerate() {
                    pi[j] += eta_ref[k] - q[j];
                }
                Ok((pi, v))
            };
        for _ in 0..samples {
            let eps = DVector::from_fn(7, |j, _| {
                let z: f64 = StandardNormal.sample(&mut rng);
                z * self.noise_fraction * limits[j].velocity.min(10.0)
            });
            for sub in 0..substeps {
                let (pi, v) = policy(&q, &mut d)?;
                let (a, e) = table_constraint(&d, &n, &point);
                let u = constrained_action(&a, &(-self.k_p * e), &(&pi + &eps));
                if sub == 0 {
                    qs.extend_from_slice(q.as_slice());
                    for &uj in u.iter() {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        us.push(uj + self.measurement_noise * z);
                    }
                    pis.extend_from_slice(pi.as_slice());
                    kappas.extend_from_slice(v.as_slice());
                }
                q += h * u;
            }
        }
        let demo = Demonstration::new(
            "iiwa7 wiping (§6.2)",
            chain_names(chain),
            stamps(samples, self.dt),
            qs,
            us,
            VelocitySource::Measured,
        )?
        .with_annotation(Annotation {
            label: "truth".into(),
            start_s: 0.0,
            end_s: (samples - 1) as f64 * self.dt,
            truth: truth_map(&[
                ("plane_normal", n.as_slice().to_vec()),
                ("plane_point", point.as_slice().to_vec()),
                ("circle_centre", centre.as_slice().to_vec()),
                ("circle_radius", vec![self.radius]),
                ("eta_joints", eta.iter().map(|&j| j as f64).collect()),
                ("eta_ref", eta_ref.clone()),
                ("pi", pis),
                ("kappa_world", kappas),
            ]),
        })?;
        let mut metadata = DatasetMetadata::new(chain.robot_name());
        metadata.generator = Some(format!("{GENERATOR}: §6.2 iiwa7 wiping"));
        metadata.seed = Some(self.seed);
        Ok(Dataset {
            metadata,
            demonstrations: vec![demo],
        })
    }
}

// ---------------------------------------------------------------------------------------------
// §7.1

/// §7.1, emulated human wiping demonstrations with the KUKA LWR4+ (the paper's own data are
/// not public).
///
/// `count` tables (12), each rotated from horizontal by a roll and a pitch drawn uniformly in
/// ±`max_tilt` (30°); the table passes through a circle centre drawn uniformly within
/// `centre_spread` of `[0.45, 0, centre_height]` m (uniform in the ellipsoid of those
/// semi-axes; by default within 1 cm): a person wiping one spot on each table (in this URDF's base frame a 0.35 m table bends the elbow to
/// within 5° of its limit, so the default height is 0.45 m). The authors' simulated centres
/// spread over `[0.45 ± 0.15, -0.05..0.05, 0.35 ± 0.15]`; with centres that far apart the
/// circles of different tables cross each other in tool position with different centres,
/// and no single state-dependent policy reproduces them all (`centre_spread` of
/// `[0.03, 0.05, 0.03]` is the stress case `cargo xtask reproduce-paper` reports), offset along its normal so the
/// sponge is pressed
/// `press_depth` (2 mm, about 6 N with the default sponge). Each demonstration starts at
/// `start_pose` (default `[0, 0, 0, π/2, 0, -π/2, 0]`, [`LWR_Q0`]), settles onto the table for `settle` s under the
/// alignment task alone (discarded, as the paper crops its data), then wipes `samples` samples
/// at `rate_hz` (2000 at 100 Hz, several circles):
///
/// * task: `b = -K_p [nᵀ(p - c) + δ; nᵀx_T - α_x(t); nᵀy_T - α_y(t)]`, `K_p` = 5 (the
///   authors' alignment controller), where `α_x`, `α_y` are the demonstrator's slowly
///   varying alignment errors (amplitude `alignment_error`, 1°);
/// * null space: circle tracking of radius drawn in `radius_range` (3.8-4.2 cm: a person's
///   habitual circle, about the same size on every table; with the wander below, the
///   demonstrated mean radii span about 3.5-4.5 cm. Radii drawn in 3-5 cm per table are a
///   stress case: one common circle is then within 20 % of every table's radius only when
///   the largest is at most 1.5 times the smallest) with tangential
///   gain `w_t` (about 1.6 rad/s, one circle per 4 s) and radial gain 10 1/s; the speed drifts
///   ±15 % over three circles, and the radius wanders ±5 mm (`drift` x 3.3 cm) as set by
///   `radius_drift`: by default a wander the person corrects (mean-reverting, 0.5 s), so the
///   data show both the circle and how it attracts; mapped through the positional
///   Jacobian's pseudo-inverse, plus a pull towards the start posture (0.5 1/s) in that
///   Jacobian's null space (the elbow, not the tool), whose shoulder and wrist-roll
///   references drift slowly (`posture_drift`, 0.35 rad on the wrist), as a human's posture
///   does;
/// * measurement noise: recorded `q` with σ = `q_noise` (1e-5 rad, encoder level) and `u` with
///   σ = `u_noise` (5e-4 rad/s); the wrench from the sponge contact model and a
///   force/torque sensor with default noise, in the sensor frame `wiping_tool_ft_sensor`.
///
/// Setting every imperfection to zero ([`HumanDemos71::noiseless`]) gives data with
/// `A u = b` exactly (to the integration's rounding) for the true `A`, `b`.
///
/// Ground truth per demonstration (annotation `"table k"` over the whole demonstration):
/// `plane_normal` (outward, towards the tool), `plane_point`, `circle_centre`,
/// `circle_radius`, `roll_pitch`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HumanDemos71 {
    /// Seed of everything random.
    pub seed: u64,
    /// Number of demonstrations (tables).
    pub count: usize,
    /// Samples per demonstration after settling.
    pub samples: usize,
    /// Logging rate (Hz).
    pub rate_hz: f64,
    /// Settling time before logging (s).
    pub settle: f64,
    /// Largest roll / pitch of a table (rad).
    pub max_tilt: f64,
    /// Alignment gain `K_p`.
    pub k_p: f64,
    /// Sponge compression depth kept by the demonstrator (m).
    pub press_depth: f64,
    /// Joint positions the demonstrator starts from and whose posture it keeps (rest pose of
    /// the redundancy; default [`LWR_Q0`], the LWR4+ of §7.1; another arm needs its own, with
    /// the tool pointing down near `[0.45, 0, centre_height]`).
    pub start_pose: [f64; 7],
    /// Nominal height of the circle centres above the base (m).
    pub centre_height: f64,
    /// Semi-axes (m) in x, y and z of the ellipsoid around `[0.45, 0, centre_height]` in
    /// which the circle centres are drawn uniformly.
    pub centre_spread: [f64; 3],
    /// Range (m) of the circle radius drawn per table.
    pub radius_range: [f64; 2],
    /// How the radius wanders around the table's radius between circles.
    pub radius_drift: RadiusDrift,
    /// Speed and radius drift between circles (fraction of speed; radius drift is this times
    /// 3.3 cm).
    pub drift: f64,
    /// Amplitude of the demonstrator's alignment error (rad).
    pub alignment_error: f64,
    /// Amplitude of the drift of the wrist-roll posture reference (rad; the shoulder's is
    /// 0.2/0.35 of it).
    pub posture_drift: f64,
    /// Joint position noise σ (rad).
    pub q_noise: f64,
    /// Joint velocity noise σ (rad/s).
    pub u_noise: f64,
    /// Amplitude (rad) of the demonstrator turning the tool about its own axis while wiping
    /// (a sine of period [`tool_turn_period`](Self::tool_turn_period), as a third task below
    /// the in-plane motion). Default 0: the tool's yaw only follows the posture, and the tilt
    /// constraints are then not identifiable from the data (nothing separates them from the
    /// yaw the data also keep); about 30° at the default period makes them so.
    pub tool_turn: f64,
    /// Period (s) of the tool's turning.
    pub tool_turn_period: f64,
}

impl Default for HumanDemos71 {
    fn default() -> Self {
        Self {
            seed: 71,
            count: 12,
            samples: 2000,
            rate_hz: 100.0,
            settle: 3.0,
            max_tilt: 30f64.to_radians(),
            k_p: 5.0,
            press_depth: 0.002,
            start_pose: LWR_Q0,
            centre_height: 0.45,
            centre_spread: [0.01, 0.01, 0.01],
            radius_range: [0.038, 0.042],
            radius_drift: RadiusDrift::Corrected { time_constant: 0.5 },
            drift: 0.15,
            alignment_error: 1f64.to_radians(),
            posture_drift: 0.35,
            q_noise: 1e-5,
            u_noise: 5e-4,
            tool_turn: 0.0,
            tool_turn_period: 3.0,
        }
    }
}

/// How the demonstrator's circle radius wanders in [`HumanDemos71`] (amplitude: `drift`
/// times 3.3 cm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RadiusDrift {
    /// A person's wander: the radius deviation is a mean-reverting (Ornstein-Uhlenbeck)
    /// process with this time constant (s), so a circle drawn too wide or too tight is brought
    /// back to the table's radius, as a person wiping one spot does.
    Corrected {
        /// Time constant of the return to the table's radius (s).
        time_constant: f64,
    },
    /// A deterministic cosine of the radius over five circles, never corrected towards a
    /// fixed radius (a stress case: such data carry no information on how the path attracts).
    Periodic,
}

/// The LWR4+ start pose of §7.1.
pub const LWR_Q0: [f64; 7] = [
    0.0,
    0.0,
    0.0,
    std::f64::consts::FRAC_PI_2,
    0.0,
    -std::f64::consts::FRAC_PI_2,
    0.0,
];

impl HumanDemos71 {
    /// The same set-up with every imperfection off: no drift, no alignment error, no noise.
    pub fn noiseless(mut self) -> Self {
        self.drift = 0.0;
        self.alignment_error = 0.0;
        self.q_noise = 0.0;
        self.u_noise = 0.0;
        self
    }

    /// Generates the dataset on `chain` (the LWR4+ with its wiping tool tip; the sensor frame
    /// `wiping_tool_ft_sensor` is assumed `d_S` = 0.06 m behind the tip, as in
    /// `datasets/robots/kuka_lwr4plus.urdf`).
    ///
    /// # Errors
    /// [`SimError::DimensionMismatch`] for a chain that is not 7-DoF; bad parameters; the
    /// settling failing to reach the table (a centre outside the workspace); kinematic or
    /// dataset errors.
    pub fn generate(&self, chain: &SerialChain) -> Result<Dataset> {
        self.generate_with(chain, None)
    }

    /// The same demonstrations on one curved `surface` instead of tilted tables: each loop is
    /// centred on the surface point nearest the table's centre, drawn in the tangent plane
    /// there, and the alignment task follows the surface's normal at the tool (height and
    /// tilts against the tangent plane at the nearest point, every control step), so the
    /// demonstrated constraint changes along the path. Ground truth `plane_normal` is the
    /// normal at the loop's centre; the surface's description is in the metadata.
    ///
    /// # Errors
    /// As [`generate`](Self::generate).
    pub fn generate_on(&self, chain: &SerialChain, surface: &dyn Surface) -> Result<Dataset> {
        self.generate_with(chain, Some(surface))
    }

    fn generate_with(&self, chain: &SerialChain, surface: Option<&dyn Surface>) -> Result<Dataset> {
        if chain.dof() != 7 {
            return Err(SimError::DimensionMismatch {
                what: "§7.1 generator: chain dof",
                expected: 7,
                found: chain.dof(),
            });
        }
        if !(self.rate_hz > 0.0 && self.samples > 0 && self.count > 0) {
            return Err(SimError::InvalidParameter {
                name: "§7.1 rate / samples / count",
                value: self.rate_hz,
                hint: "rate > 0, at least one sample and one demonstration",
            });
        }
        let mut rng = Pcg64Mcg::seed_from_u64(self.seed);
        let mut demos = Vec::with_capacity(self.count);
        for k in 0..self.count {
            demos.push(self.one(chain, k, &mut rng, surface)?);
        }
        let mut metadata = DatasetMetadata::new(chain.robot_name());
        metadata.generator = Some(format!(
            "{GENERATOR}: §7.1 emulated human wiping, {} tables",
            self.count
        ));
        metadata.seed = Some(self.seed);
        Ok(Dataset {
            metadata,
            demonstrations: demos,
        })
    }

    fn one(
        &self,
        chain: &SerialChain,
        k: usize,
        rng: &mut Pcg64Mcg,
        surface: Option<&dyn Surface>,
    ) -> Result<Demonstration> {
        let roll = rng.random_range(-self.max_tilt..=self.max_tilt);
        let pitch = rng.random_range(-self.max_tilt..=self.max_tilt);
        let rot = Rotation3::from_euler_angles(roll, pitch, 0.0);
        // Outward normal (towards the tool, which comes from above).
        let mut n_out = rot * Vector3::z();
        let [sx, sy, sz] = self.centre_spread;
        // Uniform in the ellipsoid of semi-axes `centre_spread` (rejection from its box).
        let offset = loop {
            let o: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            if o.iter().map(|x| x * x).sum::<f64>() <= 1.0 {
                break o;
            }
        };
        let mut centre = Vector3::new(
            0.45 + sx * offset[0],
            sy * offset[1],
            self.centre_height + sz * offset[2],
        );
        if let Some(surf) = surface {
            let p = surf.closest(&centre);
            centre = p.point;
            n_out = p.normal;
        }
        // The constraint at the tool: the table's, or the tangent plane of the surface at the
        // point nearest the tool.
        let local = |d: &ChainData, n: &Vector3<f64>, target: &Vector3<f64>| match surface {
            None => table_constraint(d, n, target),
            Some(surf) => {
                let p = surf.closest(d.tool_position());
                let n_here = -p.normal;
                table_constraint(d, &n_here, &(p.point + n_here * self.press_depth))
            }
        };
        let radius0 = self.radius_range[0]
            + (self.radius_range[1] - self.radius_range[0]) * rng.random_range(0.0..1.0);
        let w_t0 = std::f64::consts::TAU / 4.0 * rng.random_range(0.9..1.1);
        // The tool axis points into the table: the constraint's n is -n_out (A's sign is
        // irrelevant); the tool point is kept press_depth below the surface.
        let n = -n_out;
        let target = centre + n * self.press_depth; // the tool point's plane
        let dt = 1.0 / self.rate_hz;
        let substeps = ((dt / 1e-3).round() as usize).max(1);
        let h = dt / substeps as f64;
        let mut q = DVector::from_row_slice(&self.start_pose);
        let q_rest = q.clone();
        let mut d = chain.data();
        let phase = [rng.random_range(0.0..6.0), rng.random_range(0.0..6.0)];
        let wrist_phase = [rng.random_range(0.0..6.0), rng.random_range(0.0..6.0)];
        // The demonstrator's posture drifts: shoulder (joint 1) and wrist roll (joint 7)
        // references wander slowly (±0.2 / ±0.35 rad, periods of about 40 and 25 s), so the
        // redundant joints are excited as a human's would be.
        let posture = |t: f64| {
            let mut r = q_rest.clone();
            r[0] += self.posture_drift * 0.2 / 0.35 * (0.157 * t + wrist_phase[0]).sin();
            r[6] += self.posture_drift * (0.25 * t + wrist_phase[1]).sin();
            r
        };
        let align = |t: f64| {
            [
                self.alignment_error * (0.31 * t + phase[0]).sin(),
                self.alignment_error * (0.23 * t + phase[1]).sin(),
            ]
        };
        // In-plane axes: the tool's x axis at the start, projected onto the table.
        chain.tool_features(q.as_slice(), &mut d)?;
        let mut e1 = d.x_t() - n * n.dot(&d.x_t());
        if e1.norm() < 1e-6 {
            e1 = n.cross(&Vector3::y());
        }
        let e1 = e1.normalize();
        let e2 = n.cross(&e1);
        let start_point = centre + e1 * radius0;
        // The turn starts where the tool is (yaw 0 from e1 at the start of the log): the sine
        // is shifted so that its value at t = 0 is the start.
        let turn_phase = if self.tool_turn > 0.0 {
            rng.random_range(0.0..std::f64::consts::TAU)
        } else {
            0.0
        };
        let turn_offset = self.tool_turn * turn_phase.sin();
        let step =
            |q: &mut DVector<f64>, d: &mut ChainData, t: f64, delta: f64| -> Result<DVector<f64>> {
                chain.tool_features(q.as_slice(), d)?;
                let (a, mut e) = local(d, &n, &target);
                let [ax, ay] = align(t);
                e[1] -= ax;
                e[2] -= ay;
                let b = -self.k_p * e;
                let circle = t * w_t0 / std::f64::consts::TAU;
                let drift = self.drift * (std::f64::consts::TAU * circle / 3.0).sin();
                let radius = radius0 + delta;
                let w_t = w_t0 * (1.0 + drift);
                let v = circle_velocity(d.tool_position(), &centre, &n, radius, w_t, 10.0);
                // The tool's turn about its axis: the angle of x_T in the plane from e1,
                // tracked towards the sine (feed-forward rate plus a 2 1/s correction).
                let turn = (self.tool_turn > 0.0).then(|| {
                    let xt = d.x_t();
                    let yaw = e2.dot(&xt).atan2(e1.dot(&xt));
                    let w = std::f64::consts::TAU / self.tool_turn_period;
                    let target = self.tool_turn * (w * t + turn_phase).sin() - turn_offset;
                    let err = (target - yaw + std::f64::consts::PI)
                        .rem_euclid(std::f64::consts::TAU)
                        - std::f64::consts::PI;
                    self.tool_turn * w * (w * t + turn_phase).cos() + 2.0 * err
                });
                Ok(prioritised_action_turning(
                    d,
                    &a,
                    &b,
                    [&e1, &e2],
                    &v,
                    turn.map(|omega| (&n, omega)),
                    &(0.5 * (posture(t) - &*q)),
                ))
            };
        // Settle onto the table at the circle's start point (alignment task with a faster
        // gain, the tool pulled in the plane towards the point), not logged.
        let settle_steps = (self.settle / 1e-3).round() as usize;
        for _ in 0..settle_steps {
            chain.tool_features(q.as_slice(), &mut d)?;
            let (a, e) = local(&d, &n, &target);
            let pull = (start_point - d.tool_position()) * 2.0;
            let u = prioritised_action(
                &d,
                &a,
                &(-4.0 * self.k_p * e),
                [&e1, &e2],
                &pull,
                &(0.5 * (&q_rest - &q)),
            );
            q += 1e-3 * u;
        }
        chain.tool_features(q.as_slice(), &mut d)?;
        let (_, e) = local(&d, &n, &target);
        if e.norm() > 1e-3 {
            return Err(SimError::Unreachable {
                what: format!("§7.1 table {}: settling onto the surface", k + 1),
                residual: e.norm(),
            });
        }
        let mut qs = Vec::with_capacity(7 * self.samples);
        let mut us = Vec::with_capacity(7 * self.samples);
        let mut wander = 0.0;
        let mut wrench = Vec::with_capacity(6 * self.samples);
        let plane = Plane::new(centre.into(), n_out.into())?;
        let sponge = Sponge::new(SpongeParams::default())?;
        let mut sensor = FtSensor::new(
            SensorParams {
                rate_hz: self.rate_hz,
                force_noise: if self.u_noise > 0.0 { 0.05 } else { 0.0 },
                torque_noise: if self.u_noise > 0.0 { 0.002 } else { 0.0 },
                ..SensorParams::default()
            },
            self.seed ^ (k as u64) << 8,
        )?;
        for s in 0..self.samples {
            let t = s as f64 * dt;
            for sub in 0..substeps {
                let ts = t + sub as f64 * h;
                let delta = match self.radius_drift {
                    RadiusDrift::Periodic => {
                        let circle = ts * w_t0 / std::f64::consts::TAU;
                        self.drift * 0.033 * (std::f64::consts::TAU * circle / 5.0).cos()
                    }
                    RadiusDrift::Corrected { time_constant } => {
                        let z: f64 = StandardNormal.sample(rng);
                        let sigma = self.drift * 0.033;
                        let dl = wander;
                        wander +=
                            -dl * h / time_constant + sigma * (2.0 * h / time_constant).sqrt() * z;
                        dl
                    }
                };
                let u = step(&mut q, &mut d, ts, delta)?;
                if sub == 0 {
                    for j in 0..7 {
                        let zq: f64 = StandardNormal.sample(rng);
                        let zu: f64 = StandardNormal.sample(rng);
                        qs.push(q[j] + self.q_noise * zq);
                        us.push(u[j] + self.u_noise * zu);
                    }
                    let jac = d.jacobian();
                    let (mut v, mut w) = (Vector3::zeros(), Vector3::zeros());
                    for c in 0..7 {
                        for i in 0..3 {
                            v[i] += jac[(i, c)] * u[c];
                            w[i] += jac[(i + 3, c)] * u[c];
                        }
                    }
                    let touched: &dyn Surface = match surface {
                        Some(surf) => surf,
                        None => &plane,
                    };
                    let contact =
                        sponge.contact(touched, d.tool_position(), d.tool_rotation(), &v, &w);
                    let reading = sensor.read(t, &contact.wrench_tool);
                    wrench.extend_from_slice(&reading.to_array());
                }
                q += h * u;
            }
        }
        let roll_pitch = vec![roll, pitch];
        Ok(Demonstration::new(
            format!("table {}", k + 1),
            chain_names(chain),
            stamps(self.samples, dt),
            qs,
            us,
            VelocitySource::Measured,
        )?
        .with_wrench(WrenchSeries {
            frame: "wiping_tool_ft_sensor".into(),
            data: wrench,
        })?
        .with_annotation(Annotation {
            label: format!("table {}", k + 1),
            start_s: 0.0,
            end_s: (self.samples - 1) as f64 * dt,
            truth: truth_map(&[
                ("plane_normal", n_out.as_slice().to_vec()),
                ("plane_point", centre.as_slice().to_vec()),
                ("circle_centre", centre.as_slice().to_vec()),
                ("circle_radius", vec![radius0]),
                ("roll_pitch", roll_pitch),
                ("press_depth", vec![self.press_depth]),
            ]),
        })?
        .with_metadata(
            "surface",
            surface.map_or_else(|| plane.describe(), |s| s.describe()),
        ))
    }
}

// ---------------------------------------------------------------------------------------------
// §7.2

/// §7.2, one unsegmented stream: the demonstrations of `dataset` (from [`HumanDemos71`])
/// joined in order with realistic transitions — the arm at rest for `rest` s (1 s) while the
/// table is re-oriented (velocity noise only), then a free motion of `travel` s (2 s) to the
/// next demonstration's first pose along a minimum-jerk joint path — at the demonstrations'
/// rate. The true boundaries are kept as annotations: one per demonstration (its label and
/// ground truth, times in the stream) and one `"transition"` per joining segment.
///
/// # Errors
/// [`SimError::InvalidParameter`] for an empty dataset or demonstrations with different rates
/// or joints; dataset errors.
pub fn unsegmented_stream(dataset: &Dataset, rest: f64, travel: f64, seed: u64) -> Result<Dataset> {
    let demos = &dataset.demonstrations;
    let Some(first) = demos.first() else {
        return Err(SimError::InvalidParameter {
            name: "§7.2 stream: demonstrations",
            value: 0.0,
            hint: "give at least one demonstration",
        });
    };
    let n = first.dof();
    let st = first.stamps_ns();
    let dt_ns = if st.len() > 1 {
        st[1] - st[0]
    } else {
        10_000_000
    };
    let dt = dt_ns as f64 * 1e-9;
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let (mut q, mut u, mut annotations) = (Vec::new(), Vec::new(), Vec::new());
    let mut t_samples = 0usize;
    let time = |k: usize| k as f64 * dt;
    for (i, demo) in demos.iter().enumerate() {
        if demo.dof() != n || demo.joint_names() != first.joint_names() {
            return Err(SimError::InvalidParameter {
                name: "§7.2 stream: joints of a demonstration",
                value: i as f64,
                hint: "all demonstrations must share the joint list",
            });
        }
        if i > 0 {
            // Rest, then a minimum-jerk move from the last pose to this demonstration's first.
            let last: Vec<f64> = q[q.len() - n..].to_vec();
            let next = &demo.q()[..n];
            let start = t_samples;
            let rest_n = (rest / dt).round() as usize;
            for _ in 0..rest_n {
                q.extend_from_slice(&last);
                for _ in 0..n {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    u.push(5e-4 * z);
                }
                t_samples += 1;
            }
            let travel_n = ((travel / dt).round() as usize).max(1);
            for k in 0..travel_n {
                let s = k as f64 / travel_n as f64;
                let pos = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
                let vel = (30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4)) / travel;
                for j in 0..n {
                    q.push(last[j] + pos * (next[j] - last[j]));
                    u.push(vel * (next[j] - last[j]));
                }
                t_samples += 1;
            }
            annotations.push(Annotation {
                label: "transition".into(),
                start_s: time(start),
                end_s: time(t_samples - 1),
                truth: BTreeMap::new(),
            });
        }
        let start = t_samples;
        q.extend_from_slice(demo.q());
        u.extend_from_slice(demo.u());
        t_samples += demo.len();
        let truth = demo
            .annotations()
            .first()
            .map(|a| a.truth.clone())
            .unwrap_or_default();
        annotations.push(Annotation {
            label: demo.name().to_owned(),
            start_s: time(start),
            end_s: time(t_samples - 1),
            truth,
        });
    }
    let mut stream = Demonstration::new(
        "unsegmented stream (§7.2)",
        first.joint_names().to_vec(),
        (0..t_samples).map(|k| k as u64 * dt_ns).collect(),
        q,
        u,
        VelocitySource::Measured,
    )?;
    for a in annotations {
        stream = stream.with_annotation(a)?;
    }
    let mut metadata = dataset.metadata.clone();
    metadata.generator = Some(format!(
        "{GENERATOR}: §7.2 unsegmented stream of {} demonstrations",
        demos.len()
    ));
    Ok(Dataset {
        metadata,
        demonstrations: vec![stream],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The shortcut of [`pinv`] gives the SVD's pseudo-inverse: on well-conditioned
        /// matrices to round-off, and on nearly or exactly rank-deficient ones (a row close to
        /// a combination of the others) by leaving them to the SVD.
        #[test]
        fn pinv_is_the_svd_pseudo_inverse(
            rows in 1usize..=3,
            extra in 0usize..=5,
            entries in proptest::collection::vec(-1.0f64..1.0, 24),
            mix in proptest::collection::vec(-1.0f64..1.0, 3),
            gap in prop_oneof![Just(0.0), Just(1e-12), Just(1e-8), Just(1e-4), Just(1e-2), Just(1.0)],
        ) {
            let cols = rows + extra;
            let mut m = DMatrix::from_fn(rows, cols, |i, j| entries[i * 8 + j]);
            if rows > 1 {
                // The last row: a combination of the others plus `gap` times its own.
                for j in 0..cols {
                    let comb: f64 = (0..rows - 1).map(|i| mix[i] * m[(i, j)]).sum();
                    m[(rows - 1, j)] = comb + gap * m[(rows - 1, j)];
                }
            }
            let want = m.clone().pseudo_inverse(1e-10).unwrap();
            let got = pinv(&m, 1e-10);
            let err = (&got - &want).norm();
            prop_assert!(err <= 1e-9 * want.norm().max(1.0), "error {err:e} for {m}");
        }
    }

    /// A zero or non-finite matrix gets the SVD's answer: zeros, or the fallback zeros.
    #[test]
    fn pinv_of_degenerate_matrices() {
        let zero = DMatrix::<f64>::zeros(1, 7);
        assert_eq!(pinv(&zero, 1e-10), DMatrix::zeros(7, 1));
        let mut nan = DMatrix::<f64>::from_element(2, 7, 0.5);
        nan[(0, 3)] = f64::NAN;
        assert!(
            pinv(&nan, 1e-10)
                .iter()
                .all(|v| !v.is_finite() || *v == 0.0)
        );
    }
}
