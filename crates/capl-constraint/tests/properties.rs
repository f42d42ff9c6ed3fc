//! Property tests: invariances of the estimate (action scale, sample order, splitting and
//! merging), `J1 ≥ 0`, and the paper's identities on a learnt model at random states
//! (`N² = N`, `A N = 0`, `N A⁺ = 0`, `ts_u ⟂ ns_u`, Lemma 1's `J = J1 + J2`).

use crate::support;

use std::sync::OnceLock;

use capl_constraint::{
    Constant, ConstraintModel, EstimationOptions, PlanarSurface, SampleStatistics, Samples,
};
use capl_kinematics::nalgebra::{DMatrix, DVector};
use capl_linalg::faer::Mat;
use proptest::prelude::*;

/// `t` actions on the plane `n·u = b0` (n from `dir`), random in-plane parts plus `noise`.
fn plane_actions(dir: &[f64], b0: f64, e: &[f64], noise: f64) -> (Mat<f64>, Mat<f64>) {
    let n = DVector::from_column_slice(dir).normalize();
    let t = e.len() / 4;
    let mut u = Mat::zeros(3, t);
    for k in 0..t {
        let v = DVector::from_column_slice(&e[4 * k..4 * k + 3]);
        let v = &v - &n * n.dot(&v) + &n * b0;
        for i in 0..3 {
            u[(i, k)] = v[i] + noise * e[4 * k + 3] * (i as f64 - 1.0);
        }
    }
    (Mat::zeros(1, t), u)
}

fn data() -> impl Strategy<Value = (Vec<f64>, f64, Vec<f64>)> {
    (
        prop::collection::vec(-1.0f64..1.0, 3).prop_filter("non-zero normal", |d| {
            d.iter().map(|x| x * x).sum::<f64>() > 0.1
        }),
        -1.0f64..1.0,
        prop::collection::vec(-1.0f64..1.0, 4 * 60),
    )
}

fn unit_row(m: &Mat<f64>) -> Vec<f64> {
    let norm = (0..m.ncols())
        .map(|j| m[(0, j)].powi(2))
        .sum::<f64>()
        .sqrt();
    (0..m.ncols()).map(|j| m[(0, j)] / norm).collect()
}

fn fit(with_task: bool, x: &Mat<f64>, u: &Mat<f64>) -> ConstraintModel<Constant> {
    let reg = if with_task {
        Constant::with_constant_task(3)
    } else {
        Constant::new(3)
    };
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    ConstraintModel::fit(reg, &[s], EstimationOptions::with_constraints(1)).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Scaling every action by c scales the eigenvalues by c² and leaves the constraint (and,
    /// with a task, b/‖w_A‖ up to the same factor c) unchanged.
    #[test]
    fn invariant_to_action_scale((dir, b0, e) in data(), c in 0.01f64..100.0, task in any::<bool>()) {
        let (x, u) = plane_actions(&dir, if task { b0 } else { 0.0 }, &e, 1e-3);
        let mut us = u.clone();
        for j in 0..us.ncols() { for i in 0..3 { us[(i, j)] *= c; } }
        let m1 = fit(task, &x, &u);
        let m2 = fit(task, &x, &us);
        let (r1, r2) = (unit_row(m1.w_a()), unit_row(m2.w_a()));
        for i in 0..3 { prop_assert!((r1[i] - r2[i]).abs() < 1e-9, "{r1:?} {r2:?}"); }
        // Eigenvalues scale by c², to round-off of the largest one.
        let floor = 1e-13 * m1.eigenvalues().last().unwrap();
        for (l1, l2) in m1.eigenvalues().iter().zip(m2.eigenvalues()) {
            prop_assert!((l2 / (c * c) - l1).abs() <= 1e-9 * l1 + floor, "{l1} {l2}");
        }
    }

    /// The estimate does not depend on the order of the samples.
    #[test]
    fn invariant_to_sample_order((dir, b0, e) in data(), seed in any::<u64>()) {
        let (x, u) = plane_actions(&dir, b0, &e, 1e-2);
        let t = u.ncols();
        let mut perm: Vec<usize> = (0..t).collect();
        let mut st = seed | 1;
        for i in (1..t).rev() {
            st ^= st << 13; st ^= st >> 7; st ^= st << 17;
            perm.swap(i, (st % (i as u64 + 1)) as usize);
        }
        let up = Mat::from_fn(3, t, |i, j| u[(i, perm[j])]);
        let m1 = fit(true, &x, &u);
        let m2 = fit(true, &x, &up);
        let (r1, r2) = (unit_row(m1.w_a()), unit_row(m2.w_a()));
        for i in 0..3 { prop_assert!((r1[i] - r2[i]).abs() < 1e-9); }
        let floor = 1e-13 * m1.eigenvalues().last().unwrap();
        for (a, b) in m1.eigenvalues().iter().zip(m2.eigenvalues()) {
            prop_assert!((a - b).abs() <= 1e-10 * b.abs() + floor, "{a} {b}");
        }
    }

    /// Statistics of two halves, merged, give the model of one pass.
    #[test]
    fn merged_statistics_match_one_pass((dir, b0, e) in data(), cut in 1usize..59) {
        let (x, u) = plane_actions(&dir, b0, &e, 1e-2);
        let reg = Constant::with_constant_task(3);
        let all = Samples::new(x.as_ref(), u.as_ref()).unwrap();
        let one = SampleStatistics::from_samples(&reg, &all).unwrap();
        let mut merged = SampleStatistics::from_samples(&reg, &all.slice(0, cut)).unwrap();
        merged.merge(&SampleStatistics::from_samples(&reg, &all.slice(cut, all.len())).unwrap()).unwrap();
        prop_assert_eq!(merged.samples(), one.samples());
        let opts = EstimationOptions::with_constraints(1);
        let m1 = ConstraintModel::from_statistics(reg.clone(), &one, opts).unwrap();
        let m2 = ConstraintModel::from_statistics(reg, &merged, opts).unwrap();
        let (r1, r2) = (unit_row(m1.w_a()), unit_row(m2.w_a()));
        for i in 0..3 { prop_assert!((r1[i] - r2[i]).abs() < 1e-10); }
        prop_assert!((m1.w_b()[(0, 0)] - m2.w_b()[(0, 0)]).abs() < 1e-10);
    }

    /// J1 ≥ 0 for any model on any data, and J1 = 0 on data satisfying the constraint.
    #[test]
    fn j1_is_non_negative((dir, b0, e) in data(), other in prop::collection::vec(-1.0f64..1.0, 4 * 60)) {
        let (x, u) = plane_actions(&dir, b0, &e, 0.0);
        let model = fit(true, &x, &u);
        let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
        let j_own = model.j1(&s).unwrap();
        let energy = (0..u.ncols()).map(|t| (0..3).map(|i| u[(i, t)].powi(2)).sum::<f64>()).sum::<f64>() / u.ncols() as f64;
        prop_assert!((0.0..1e-14 * energy).contains(&j_own), "{j_own}");
        let (x2, u2) = plane_actions(&[0.3, -0.2, 0.9], 0.4, &other, 0.5);
        let s2 = Samples::new(x2.as_ref(), u2.as_ref()).unwrap();
        prop_assert!(model.j1(&s2).unwrap() >= 0.0);
    }
}

/// A planar-surface model learnt once from simulated wiping.
fn planar_model() -> &'static ConstraintModel<PlanarSurface> {
    static M: OnceLock<ConstraintModel<PlanarSurface>> = OnceLock::new();
    M.get_or_init(|| {
        let chain = support::iiwa();
        let demo = support::planar_demo(
            &chain,
            support::start_pose(0.0),
            600,
            0.01,
            1.5,
            0.1,
            2.0,
            1e-3,
            5,
        );
        ConstraintModel::fit(
            PlanarSurface::new(chain),
            &[demo.samples()],
            EstimationOptions::with_constraints(3),
        )
        .unwrap()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// The identities of eqs 2-5 and 22-23 and Lemma 1 hold for the learnt A(x), b(x) at any
    /// state, for any action and any null-space policy value π.
    #[test]
    fn identities_at_random_states(
        q in prop::collection::vec(-2.0f64..2.0, 7),
        u in prop::collection::vec(-1.0f64..1.0, 7),
        pi in prop::collection::vec(-1.0f64..1.0, 7),
    ) {
        let model = planar_model();
        let mut ws = model.workspace();
        model.evaluate(&mut ws, &q).unwrap();
        let r = ws.rank();
        prop_assume!(r == 3); // away from singular configurations
        let mut np = vec![0.0; 49];
        ws.null_space_projector(&mut np);
        let nn = DMatrix::from_row_slice(7, 7, &np);
        let a = DMatrix::from_row_slice(3, 7, ws.a());
        let scale = a.amax();
        prop_assert!((&nn * &nn - &nn).amax() < 1e-12, "N² = N");
        prop_assert!((&a * &nn).amax() < 1e-10 * scale, "A N = 0");
        let a_pinv = a.clone().pseudo_inverse(1e-12).unwrap();
        prop_assert!((&nn * &a_pinv).amax() < 1e-9 * a_pinv.amax(), "N A⁺ = 0");
        let (mut ts, mut ns) = (vec![0.0; 7], vec![0.0; 7]);
        ws.split(&u, &mut ts, &mut ns);
        let (tsv, nsv) = (DVector::from_vec(ts), DVector::from_vec(ns));
        prop_assert!(tsv.dot(&nsv).abs() < 1e-12, "ts_u ⟂ ns_u");
        // Lemma 1: ‖u - A⁺b - Nπ‖² = ‖Âu - b̂‖² + ‖N(u - π)‖².
        let mut task = vec![0.0; 7];
        ws.task_action(&mut task);
        let (uv, piv, task) = (DVector::from_vec(u.clone()), DVector::from_vec(pi), DVector::from_vec(task));
        let j = (&uv - &task - &nn * &piv).norm_squared();
        let j1 = ws.residual_sq(&u);
        let j2 = (&nn * (&uv - &piv)).norm_squared();
        prop_assert!((j - (j1 + j2)).abs() < 1e-10 * (1.0 + j), "{j} vs {j1} + {j2}");
        // A⁺b from the learnt b equals pinv(A) b.
        let b = DVector::from_column_slice(ws.b());
        prop_assert!((&a_pinv * b - &task).amax() < 1e-8 * (1.0 + task.amax()));
    }
}
