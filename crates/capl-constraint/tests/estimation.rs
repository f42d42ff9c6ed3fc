//! Accuracy of the closed-form constraint estimate on data with a known constraint: the §6.1
//! particle, a 7-DoF arm on a tilted table with and without a task, noise, and locally weighted
//! regressors for a curved constraint.

use crate::support;

use capl_constraint::{
    Constant, ConstraintModel, ConstraintRegressor, EstimationOptions, FnRegressor, KMeansOptions,
    LocallyWeighted, PlanarSurface, ReceptiveFields, Samples,
};
use capl_kinematics::nalgebra::{DMatrix, DVector};
use capl_linalg::Parametrisation;
use capl_linalg::faer::Mat;
use support::*;

/// The §6.1 data: a unit circle about the origin in the plane with normal `n`, 500 samples over
/// one 5 s revolution.
fn circle(n: [f64; 3]) -> (Mat<f64>, Mat<f64>) {
    let nn = DVector::from_column_slice(&n).normalize();
    let e1 = DVector::from_column_slice(&[1.0, 0.0, 0.0]);
    let e1 = (&e1 - &nn * nn.dot(&e1)).normalize();
    let e2 = DVector::from_column_slice(&[
        nn[1] * e1[2] - nn[2] * e1[1],
        nn[2] * e1[0] - nn[0] * e1[2],
        nn[0] * e1[1] - nn[1] * e1[0],
    ]);
    let w = std::f64::consts::TAU / 5.0;
    let x = Mat::from_fn(3, 500, |i, t| {
        let th = w * t as f64 * 0.01;
        th.cos() * e1[i] + th.sin() * e2[i]
    });
    let u = Mat::from_fn(3, 500, |i, t| {
        let th = w * t as f64 * 0.01;
        w * (-th.sin() * e1[i] + th.cos() * e2[i])
    });
    (x, u)
}

#[test]
fn particle_planes_of_section_6_1() {
    let s60 = 60f64.to_radians().sin();
    let c60 = 60f64.to_radians().cos();
    for n in [[0.0, -s60, c60], [0.0, s60, c60]] {
        let (x, u) = circle(n);
        let demo = Samples::new(x.as_ref(), u.as_ref()).unwrap();
        let model =
            ConstraintModel::fit(Constant::new(3), &[demo], EstimationOptions::default()).unwrap();
        assert_eq!(model.s(), 1, "{}", model.diagnosis());
        let w = model.w_a();
        // Sign normalisation as the paper prints them: positive z component.
        let sign = w[(0, 2)].signum();
        for i in 0..3 {
            assert!((sign * w[(0, i)] - n[i]).abs() < 1e-9, "{:?} vs {n:?}", w);
        }
        assert!(model.eigenvalues()[0] < 1e-20);
        assert!(model.j1(&demo).unwrap() < 1e-20);
    }
}

/// Largest principal-angle sine between the learnt `w_A` and `blockdiag(nᵀ, nᵀ, nᵀ)`.
fn angle_error<R: ConstraintRegressor>(model: &ConstraintModel<R>, demo: &PlanarDemo) -> f64 {
    max_principal_sin(&to_na(model.w_a()), &block_normal(&demo.normal))
}

#[test]
fn planar_surface_without_task_is_exact() {
    let chain = iiwa();
    let demo = planar_demo(&chain, start_pose(0.0), 1500, 0.01, 1.5, 0.0, 0.0, 0.0, 1);
    let model = ConstraintModel::fit(
        PlanarSurface::without_task(chain.clone()),
        &[demo.samples()],
        EstimationOptions {
            constraints: None,
            ..EstimationOptions::default()
        },
    )
    .unwrap();
    let diag = model.diagnosis();
    assert_eq!(model.s(), 3, "{diag}");
    let err = angle_error(&model, &demo);
    assert!(err < 1e-6, "principal angle sine {err:e}");
    // With the expected count the reading is "consistent".
    let model = ConstraintModel::fit(
        PlanarSurface::without_task(chain),
        &[demo.samples()],
        EstimationOptions::with_constraints(3),
    )
    .unwrap();
    assert_eq!(model.diagnosis().gap.reading, Parametrisation::Consistent);
    assert!(
        model
            .diagnosis()
            .to_string()
            .contains("consistent with the 3 expected")
    );
    assert!(model.j1(&demo.samples()).unwrap() < 1e-20);
}

#[test]
fn planar_surface_degrades_smoothly_with_noise() {
    let chain = iiwa();
    // (noise std in rad/s, bound on the principal-angle sine). The clean actions have an RMS of
    // about 0.2 rad/s per joint; bounds are ~3x the values measured with this seed (2.1e-4,
    // 2.1e-3, 2.1e-2: linear in the noise, as a total-least-squares estimate should be).
    let levels = [(1e-4, 6e-4), (1e-3, 6e-3), (1e-2, 6e-2)];
    let mut errors = Vec::new();
    for (noise, bound) in levels {
        let demo = planar_demo(&chain, start_pose(0.0), 1500, 0.01, 1.5, 0.0, 0.0, noise, 7);
        let model = ConstraintModel::fit(
            PlanarSurface::without_task(chain.clone()),
            &[demo.samples()],
            EstimationOptions::with_constraints(3),
        )
        .unwrap();
        let err = angle_error(&model, &demo);
        println!("noise {noise:e} rad/s: principal angle sine {err:.3e}");
        assert!(err < bound, "noise {noise}: {err} >= {bound}");
        errors.push(err);
    }
    assert!(errors.windows(2).all(|w| w[0] < w[1]), "{errors:?}");
}

#[test]
fn planar_surface_with_task_recovers_b() {
    let chain = iiwa();
    let demos: Vec<PlanarDemo> = [(0.0, 0.15, 11), (0.3, -0.2, 12)]
        .iter()
        .map(|&(tilt, mis, seed)| {
            planar_demo(
                &chain,
                start_pose(tilt),
                800,
                0.01,
                1.5,
                mis,
                2.0,
                0.0,
                seed,
            )
        })
        .collect();
    // Each demonstration has its own plane: fit them separately.
    for demo in &demos {
        let model = ConstraintModel::fit(
            PlanarSurface::new(chain.clone()),
            &[demo.samples()],
            EstimationOptions::with_constraints(3),
        )
        .unwrap();
        assert!(!model.diagnosis().task_free);
        // With a task the data identify the row space less sharply: the alignment error
        // e = W Φ_b decays to zero, so late samples nearly satisfy extra relations (the 4th
        // eigenvalue is ~1e-8 against ~1e-14 for the true three). The fit itself is exact (J1
        // below), the row space is right to 4.7e-5 and 9.0e-4 on these two demonstrations.
        // Q_a's two least excited directions (the tool spins about its axis) are not
        // identities here: the noise-free data resolve them far above their violation floor,
        // and leaving them out would cost the rows their small components along them.
        assert_eq!(model.diagnosis().identities, 0, "{}", model.diagnosis());
        let err = angle_error(&model, demo);
        println!("task case: principal angle sine {err:.3e}");
        assert!(err < 5e-3, "principal angle sine {err:e}");
        let mut ws = model.workspace();
        let mut worst_a = 0.0f64;
        for t in (0..800).step_by(53) {
            let q: Vec<f64> = (0..7).map(|i| demo.q[(i, t)]).collect();
            model.evaluate(&mut ws, &q).unwrap();
            let r = ws.rank();
            let learnt = DMatrix::from_row_slice(r, 7, &ws.a_orthonormal()[..r * 7]);
            let (a, _) = truth(&chain, &q, &demo.normal, &demo.point);
            worst_a = worst_a.max(max_principal_sin(&learnt, &a));
        }
        println!("task case: A(x) principal angle sine {worst_a:.3e}");
        assert!(worst_a < 1e-4, "A(x) principal angle sine {worst_a:e}");
        // The task-space action A⁺b does not depend on how the rows are mixed: compare it with
        // the ground truth at training states and at unseen states.
        let mut ws = model.workspace();
        let mut ts = vec![0.0; 7];
        let mut worst = 0.0f64;
        for t in (0..800).step_by(37) {
            let q: Vec<f64> = (0..7).map(|i| demo.q[(i, t)]).collect();
            for dq in [0.0, 0.05] {
                let q: Vec<f64> = q
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v + dq * (i as f64 - 3.0))
                    .collect();
                model.evaluate(&mut ws, &q).unwrap();
                ws.task_action(&mut ts);
                let (a, e) = truth(&chain, &q, &demo.normal, &demo.point);
                let b = -demo.k_p * e;
                let expected = a.clone().pseudo_inverse(1e-12).unwrap() * b;
                let diff = (DVector::from_column_slice(&ts) - &expected).amax();
                worst = worst.max(diff / expected.amax().max(1e-3));
            }
        }
        println!("task case: relative task-action error {worst:.3e}");
        assert!(worst < 1e-2, "relative task-action error {worst:e}");
        let energy = (0..800)
            .map(|t| (0..7).map(|i| demo.u[(i, t)].powi(2)).sum::<f64>())
            .sum::<f64>()
            / 800.0;
        let j1 = model.j1(&demo.samples()).unwrap() / energy;
        println!("task case: J1 / mean ‖u‖² = {j1:.3e}");
        assert!(j1 < 1e-6, "{j1:e}");
    }
}

#[test]
fn split_satisfies_eqs_22_23_on_data() {
    let chain = iiwa();
    let demo = planar_demo(&chain, start_pose(0.1), 600, 0.01, 1.5, 0.0, 0.0, 1e-3, 3);
    let model = ConstraintModel::fit(
        PlanarSurface::without_task(chain),
        &[demo.samples()],
        EstimationOptions::with_constraints(3),
    )
    .unwrap();
    let (ts, ns) = model.split(&demo.samples()).unwrap();
    let mut ws = model.workspace();
    let mut proj = vec![0.0; 49];
    for t in (0..600).step_by(50) {
        let q: Vec<f64> = (0..7).map(|i| demo.q[(i, t)]).collect();
        model.evaluate(&mut ws, &q).unwrap();
        ws.null_space_projector(&mut proj);
        let a = DMatrix::from_row_slice(3, 7, ws.a());
        let nsv = DVector::from_fn(7, |i, _| ns[(i, t)]);
        let tsv = DVector::from_fn(7, |i, _| ts[(i, t)]);
        let nmat = DMatrix::from_row_slice(7, 7, &proj);
        assert!((&a * &nsv).amax() < 1e-12, "A ns_u = 0");
        assert!(tsv.dot(&nsv).abs() < 1e-12, "ts_u ⟂ ns_u");
        assert!((&nmat * &nmat - &nmat).amax() < 1e-12, "N² = N");
        let u = DVector::from_fn(7, |i, _| demo.u[(i, t)]);
        assert!((&tsv + &nsv - &u).amax() < 1e-15);
        assert!((&nmat * &u - &nsv).amax() < 1e-12);
        // A ts_u = b̃ = A u.
        let mut bt = vec![0.0; 3];
        ws.b_tilde(u.as_slice(), &mut bt);
        assert!((&a * &tsv - DVector::from_vec(bt)).amax() < 1e-12);
    }
}

#[test]
fn several_demonstrations_share_one_constraint() {
    // Two wiping sessions on the same table from different start poses: one model for both.
    let chain = iiwa();
    let d1 = planar_demo(&chain, start_pose(0.0), 500, 0.01, 1.5, 0.0, 0.0, 0.0, 1);
    let mut d2 = planar_demo(&chain, start_pose(0.0), 500, 0.01, 1.1, 0.0, 0.0, 0.0, 2);
    d2.normal = d1.normal;
    let model = ConstraintModel::fit(
        PlanarSurface::without_task(chain),
        &[d1.samples(), d2.samples()],
        EstimationOptions::with_constraints(3),
    )
    .unwrap();
    assert_eq!(model.diagnosis().samples, 1000);
    assert!(angle_error(&model, &d1) < 1e-6);
}

#[test]
fn user_closure_regressor_is_exact_for_a_sphere() {
    // A particle on the unit sphere: xᵀ u = 0, i.e. A(x) = w_A diag(x) with w_A ∝ (1, 1, 1).
    let reg = FnRegressor::new("diag(x)", Some(3), 3, 3, 0, |x, mut phi_a, _| {
        phi_a.fill(0.0);
        for i in 0..3 {
            phi_a[(i, i)] = x[i];
        }
    })
    .unwrap();
    let (x, u) = sphere_motion(2000);
    let demo = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let model = ConstraintModel::fit(reg, &[demo], EstimationOptions::with_constraints(1)).unwrap();
    let w = model.w_a();
    let norm = (0..3).map(|i| w[(0, i)].powi(2)).sum::<f64>().sqrt();
    for i in 0..3 {
        assert!((w[(0, i)] / norm - 1.0 / 3f64.sqrt()).abs() < 1e-9, "{w:?}");
    }
}

/// A path on the unit sphere in polar angle `θ(s)` and azimuth `φ(s)` (each with its
/// derivative), sampled at `s = 0, 1, …` times `step`: positions and velocities (`u = ẋ`, tangent).
fn on_sphere(t_len: usize, step: f64, path: impl Fn(f64) -> [f64; 4]) -> (Mat<f64>, Mat<f64>) {
    let mut x = Mat::zeros(3, t_len);
    let mut u = Mat::zeros(3, t_len);
    for t in 0..t_len {
        let [th, ph, dth, dph] = path(t as f64 * step);
        let p = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
        let v = [
            th.cos() * ph.cos() * dth - th.sin() * ph.sin() * dph,
            th.cos() * ph.sin() * dth + th.sin() * ph.cos() * dph,
            -th.sin() * dth,
        ];
        for i in 0..3 {
            x[(i, t)] = p[i];
            u[(i, t)] = v[i];
        }
    }
    (x, u)
}

/// A particle wandering over the unit sphere along a Lissajous path.
fn sphere_motion(t_len: usize) -> (Mat<f64>, Mat<f64>) {
    on_sphere(t_len, 0.01, |s| {
        [
            1.2 + 0.9 * (0.7 * s).sin(),
            2.0 * (0.31 * s).sin() + 0.4 * s,
            0.63 * (0.7 * s).cos(),
            0.62 * (0.31 * s).cos() + 0.4,
        ]
    })
}

#[test]
fn locally_weighted_constants_approximate_a_curved_constraint() {
    let (x, u) = sphere_motion(4000);
    let demo = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let energy = (0..4000)
        .map(|t| (0..3).map(|i| u[(i, t)].powi(2)).sum::<f64>())
        .sum::<f64>()
        / 4000.0;
    // One constant constraint cannot follow the sphere's normal...
    let single = ConstraintModel::fit(
        Constant::new(3),
        &[demo],
        EstimationOptions::with_constraints(1),
    )
    .unwrap();
    let j1_single = single.j1(&demo).unwrap() / energy;
    // ... a blend of 30 local constant constraints can.
    let fields = ReceptiveFields::from_kmeans(x.as_ref(), 30, KMeansOptions::default()).unwrap();
    let local = LocallyWeighted::new(Constant::new(3), fields).unwrap();
    assert_eq!(local.w_a(), 90);
    let model =
        ConstraintModel::fit(local, &[demo], EstimationOptions::with_constraints(1)).unwrap();
    let j1_local = model.j1(&demo).unwrap() / energy;
    println!("relative J1: single constant {j1_single:.3e}, 30 local {j1_local:.3e}");
    assert!(j1_single > 0.05, "{j1_single}");
    assert!(j1_local < 0.05 * j1_single, "{j1_local} vs {j1_single}");
}

#[test]
fn fit_each_learns_one_constraint_per_demonstration() {
    let chain = iiwa();
    let demos: Vec<PlanarDemo> = [(-0.3, 1), (0.3, 2)]
        .iter()
        .map(|&(tilt, seed)| {
            planar_demo(
                &chain,
                start_pose(tilt),
                500,
                0.01,
                1.5,
                0.0,
                0.0,
                0.0,
                seed,
            )
        })
        .collect();
    let samples: Vec<Samples<'_>> = demos.iter().map(|d| d.samples()).collect();
    let models = ConstraintModel::fit_each(
        &PlanarSurface::without_task(chain),
        &samples,
        EstimationOptions::with_constraints(3),
    )
    .unwrap();
    assert_eq!(models.len(), 2);
    for (m, d) in models.iter().zip(&demos) {
        assert!(angle_error(m, d) < 1e-6);
    }
    // And each explains the other's data badly (the tables differ by ~26°).
    let cross = models[0].j1(&samples[1]).unwrap();
    let own = models[1].j1(&samples[1]).unwrap();
    assert!(cross > 1e6 * own.max(1e-30), "{cross} vs {own}");
}

/// Mean angle (deg) between the blended rows `Σ ρ̄_m w_m` of a locally weighted constant
/// constraint (`s = 1`) and the unit sphere's normal `x` at every sample.
fn normal_field_error(model: &ConstraintModel<LocallyWeighted<Constant>>, x: &Mat<f64>) -> f64 {
    let fields = model.regressor().fields();
    let w = model.w_a();
    let mut rho = vec![0.0; fields.len()];
    let t_len = x.ncols();
    let mut sum = 0.0;
    for t in 0..t_len {
        let p = [x[(0, t)], x[(1, t)], x[(2, t)]];
        fields.normalised_weights(&p, &mut rho);
        let mut n = [0.0; 3];
        for (m, r) in rho.iter().enumerate() {
            for j in 0..3 {
                n[j] += r * w[(0, 3 * m + j)];
            }
        }
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let cos = (n[0] * p[0] + n[1] * p[1] + n[2] * p[2]).abs() / len;
        sum += cos.min(1.0).acos().to_degrees();
    }
    sum / t_len as f64
}

/// Wiping loops on the unit sphere: about the pole at a polar angle of 0.3 rad with a ±0.08
/// rad wander, 12 turns, `t_len` samples (as a surface is wiped: every part of the path is
/// crossed many times, in more than one direction).
fn sphere_loops(t_len: usize) -> (Mat<f64>, Mat<f64>) {
    let turns = 12.0 * std::f64::consts::TAU / t_len as f64;
    on_sphere(t_len, 1.0, |s| {
        [
            0.3 + 0.08 * (0.0131 * s).sin(),
            turns * s,
            0.08 * 0.0131 * (0.0131 * s).cos(),
            turns,
        ]
    })
}

#[test]
fn local_fits_follow_a_curved_constraint_field_by_field() {
    for seed in 1..=3 {
        let (x, mut u) = sphere_loops(6000);
        // Velocity noise of 5 % of the speed, as a tracker's.
        let mut rng = capl_test_support::Rng::seeded(seed);
        for t in 0..u.ncols() {
            for i in 0..3 {
                u[(i, t)] += 0.05 * 0.0038 * rng.symmetric();
            }
        }
        let demo = Samples::new(x.as_ref(), u.as_ref()).unwrap();
        let single = ConstraintModel::fit(
            Constant::new(3),
            &[demo],
            EstimationOptions::with_constraints(1),
        )
        .unwrap();
        let w = single.w_a();
        let len = (w[(0, 0)].powi(2) + w[(0, 1)].powi(2) + w[(0, 2)].powi(2)).sqrt();
        let one = (0..x.ncols())
            .map(|t| {
                let c: f64 = (0..3).map(|j| w[(0, j)] * x[(j, t)]).sum::<f64>() / len;
                c.abs().min(1.0).acos().to_degrees()
            })
            .sum::<f64>()
            / x.ncols() as f64;
        for m in [8, 16, 32] {
            let fields =
                ReceptiveFields::from_kmeans(x.as_ref(), m, KMeansOptions::default()).unwrap();
            let fit = capl_constraint::fit_local(
                Constant::new(3),
                fields.clone(),
                &[demo],
                EstimationOptions::with_constraints(1),
            )
            .unwrap();
            assert!(fit.fallback_fields.is_empty(), "{:?}", fit.fallback_fields);
            assert_eq!(fit.model.s(), 1);
            assert_eq!(fit.model.diagnosis().s, fit.global.diagnosis().s);
            let local = normal_field_error(&fit.model, &x);
            // The same fields fitted in one eigenproblem, normalised jointly: the noise decides
            // which fields carry the constraint.
            let joint = ConstraintModel::fit(
                LocallyWeighted::new(Constant::new(3), fields).unwrap(),
                &[demo],
                EstimationOptions::with_constraints(1),
            )
            .unwrap();
            let joint_error = normal_field_error(&joint, &x);
            println!(
                "seed {seed}, {m} fields: per-field fits {local:.2}°, one eigenproblem \
                 {joint_error:.2}°, one constraint {one:.2}° (the loop's polar angle)"
            );
            // A field's constant normal cannot follow the curvature inside it; more fields,
            // less error.
            assert!(local < 0.7 * one, "{m}: {local} vs {one}");
            if m == 32 {
                assert!(local < joint_error, "{local} vs {joint_error}");
            }
            // Neighbouring rows point the same way, so blending never cancels them.
            let w = fit.model.w_a();
            for k in 0..m {
                let d: f64 = (0..3)
                    .map(|j| w[(0, 3 * k + j)] * fit.global.w_a()[(0, j)])
                    .sum();
                assert!(d > 0.0, "field {k} points against the global row");
            }
        }
    }
}

#[test]
fn local_fits_refuse_a_task_and_fall_back_where_there_is_no_data() {
    let (x, u) = sphere_loops(2000);
    let demo = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let fields = ReceptiveFields::from_kmeans(x.as_ref(), 6, KMeansOptions::default()).unwrap();
    let e = capl_constraint::fit_local(
        Constant::with_constant_task(3),
        fields,
        &[demo],
        EstimationOptions::with_constraints(1),
    )
    .unwrap_err();
    assert!(e.to_string().contains("b = 0"), "{e}");
    // A field far from every sample holds the global constraint.
    let centres = vec![
        vec![0.0, 0.0, 1.0],
        vec![0.0, 0.0, -1.0],
        vec![50.0, 50.0, 50.0],
    ];
    let variances = vec![vec![0.3; 3]; 3];
    let fields = ReceptiveFields::new(&centres, &variances).unwrap();
    let fit = capl_constraint::fit_local(
        Constant::new(3),
        fields,
        &[demo],
        EstimationOptions::with_constraints(1),
    )
    .unwrap();
    assert_eq!(fit.fallback_fields, vec![2]);
    for j in 0..3 {
        assert_eq!(fit.model.w_a()[(0, 6 + j)], fit.global.w_a()[(0, j)]);
    }
}
