//! Test and benchmark data: a 7-DoF KUKA iiwa7 wiping a tilted flat table, generated from the
//! kinematics with a known constraint (the official generators live in capl-sim).
#![allow(dead_code, unreachable_pub)]

use capl_constraint::Samples;
use capl_kinematics::SerialChain;
use capl_kinematics::nalgebra::{DMatrix, DVector, Vector3};
use capl_linalg::faer::Mat;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

/// The iiwa7 with the wiping tool tip as the tool point.
pub fn iiwa() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/kuka_iiwa7_r800.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "iiwa_link_0", "wiping_tool_tip").unwrap()
}

/// A comfortable start pose, tool pointing down-ish, perturbed by `tilt` on joints 2, 4, 6.
pub fn start_pose(tilt: f64) -> [f64; 7] {
    [
        0.1 + tilt,
        0.6 + 0.5 * tilt,
        -0.2,
        -1.3 + tilt,
        0.3 - tilt,
        1.1 + 0.7 * tilt,
        0.2,
    ]
}

/// One demonstration with its ground truth.
pub struct PlanarDemo {
    pub q: Mat<f64>,
    pub u: Mat<f64>,
    /// Surface normal `n`.
    pub normal: Vector3<f64>,
    /// A point on the surface.
    pub point: Vector3<f64>,
    /// Alignment gain of the task (0 for b = 0).
    pub k_p: f64,
}

impl PlanarDemo {
    pub fn samples(&self) -> Samples<'_> {
        Samples::new(self.q.as_ref(), self.u.as_ref()).unwrap()
    }
}

/// `A = blockdiag(nᵀ, nᵀ, nᵀ) J_T` (eq 31) and `e` (eq 27) at `q`.
pub fn truth(
    chain: &SerialChain,
    q: &[f64],
    n: &Vector3<f64>,
    p: &Vector3<f64>,
) -> (DMatrix<f64>, DVector<f64>) {
    let mut d = chain.data();
    chain.tool_features(q, &mut d).unwrap();
    let jt = d.tool_jacobian();
    let dof = q.len();
    let a = DMatrix::from_fn(3, dof, |i, j| {
        (0..3).map(|k| n[k] * jt[(3 * i + k, j)]).sum::<f64>()
    });
    let e = DVector::from_vec(vec![
        n.dot(&(d.tool_position() - p)),
        n.dot(&d.x_t()),
        n.dot(&d.y_t()),
    ]);
    (a, e)
}

/// Wiping circles (radius 5 cm, period `period` s) in the plane, plus a pull towards the start
/// pose in the null space, for `samples` steps of `dt`. The surface passes through the start
/// tool point with normal `z_T(q0)` rotated by `misalign` rad about `x_T` (then the task
/// `b = -k_p e` is non-zero). Actions get Gaussian noise of standard deviation `noise` (rad/s)
/// per joint; states are integrated from the clean actions.
#[allow(clippy::too_many_arguments)]
pub fn planar_demo(
    chain: &SerialChain,
    q0: [f64; 7],
    samples: usize,
    dt: f64,
    period: f64,
    misalign: f64,
    k_p: f64,
    noise: f64,
    seed: u64,
) -> PlanarDemo {
    let mut d = chain.data();
    chain.tool_features(&q0, &mut d).unwrap();
    let z = d.z_t();
    let x = d.x_t();
    let normal = (z * misalign.cos() + z.cross(&x) * misalign.sin()).normalize();
    let point = *d.tool_position() + 0.01 * misalign.signum() * normal;
    // In-plane basis for the circle.
    let e1 = (x - normal * normal.dot(&x)).normalize();
    let e2 = normal.cross(&e1);
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut q = DVector::from_row_slice(&q0);
    let q_rest = q.clone();
    let mut qs = Mat::zeros(7, samples);
    let mut us = Mat::zeros(7, samples);
    // The action at state q and time `time`: u = A⁺ b + N π (eq 2) with the true A and b.
    let action = |q: &DVector<f64>, time: f64, d: &mut capl_kinematics::ChainData| {
        chain.tool_features(q.as_slice(), d).unwrap();
        let (a, e) = truth(chain, q.as_slice(), &normal, &point);
        let b = -k_p * e;
        let w = std::f64::consts::TAU / period;
        let v = 0.05 * w * (-(w * time).sin() * e1 + (w * time).cos() * e2);
        let jp = d.jacobian().rows(0, 3).into_owned();
        let jp = DMatrix::from_fn(3, 7, |i, j| jp[(i, j)]);
        let jp_pinv = jp.pseudo_inverse(1e-12).unwrap();
        // Null-space variety as in the paper's joint-limit-avoidance term on joints 1, 3 and 7:
        // joint 7 spins the tool about the normal, joints 1 and 3 swing the elbow.
        let swing = DVector::from_column_slice(&[
            0.3 * (0.9 * time).sin(),
            0.0,
            0.4 * (1.1 * time).sin(),
            0.0,
            0.0,
            0.0,
            0.8 * (1.3 * time).sin(),
        ]);
        let pi = &jp_pinv * DVector::from_column_slice(v.as_slice()) + 0.5 * (&q_rest - q) + swing;
        let a_pinv = a.clone().pseudo_inverse(1e-12).unwrap();
        let nproj = DMatrix::identity(7, 7) - &a_pinv * &a;
        &a_pinv * b + nproj * pi
    };
    const SUBSTEPS: usize = 10;
    for t in 0..samples {
        let time = t as f64 * dt;
        let u = action(&q, time, &mut d);
        for i in 0..7 {
            qs[(i, t)] = q[i];
            let eps: f64 = StandardNormal.sample(&mut rng);
            us[(i, t)] = u[i] + noise * eps;
        }
        // Integrate the clean actions with substeps; without a task the tool stays on the
        // plane exactly (a Newton projection removes the integration drift, as contact would).
        for k in 0..SUBSTEPS {
            let h = dt / SUBSTEPS as f64;
            let u = if k == 0 {
                u.clone()
            } else {
                action(&q, time + k as f64 * h, &mut d)
            };
            q += h * u;
            if k_p == 0.0 {
                for _ in 0..2 {
                    let (a, e) = truth(chain, q.as_slice(), &normal, &point);
                    q -= a.pseudo_inverse(1e-12).unwrap() * e;
                }
            }
        }
    }
    PlanarDemo {
        q: qs,
        u: us,
        normal,
        point,
        k_p,
    }
}

/// `sin` of the largest principal angle between the row spaces of `a` and `b` (both `s x m`,
/// full row rank).
pub fn max_principal_sin(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    let qa = a.transpose().qr().q(); // m x s, orthonormal columns
    let qb = b.transpose().qr().q();
    let resid = &qa - &qb * (qb.transpose() * &qa);
    resid.singular_values().max()
}

/// `blockdiag(nᵀ, nᵀ, nᵀ)` (3 x 9).
pub fn block_normal(n: &Vector3<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(3, 9, |i, j| if j / 3 == i { n[j % 3] } else { 0.0 })
}

/// A faer matrix as nalgebra.
pub fn to_na(m: &Mat<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}
