//! Howard 2009 and Towell 2010 recover a known policy / null-space component from noiseless
//! data; the RBF features are the Kronecker form.

use capl_baselines::{LmOptions, fit_howard2009, towell2010};
use capl_constraint::{ReceptiveFields, Samples};
use capl_linalg::faer::Mat;
use capl_policy::{FitOptions, LinearFeatures, PolicyFeatures, RbfFeatures};

/// A linear policy π(x) = W [x; 1].
const W: [[f64; 3]; 2] = [[-0.5, -1.0, 0.2], [1.0, -0.5, -0.1]];

fn pi(x: &[f64]) -> [f64; 2] {
    [
        W[0][0] * x[0] + W[0][1] * x[1] + W[0][2],
        W[1][0] * x[0] + W[1][1] * x[1] + W[1][2],
    ]
}

/// A trajectory under the constant row `[cos t0, sin t0]` with task `b`.
fn trajectory(t0: f64, b: f64, x0: [f64; 2], t: usize) -> (Mat<f64>, Mat<f64>) {
    let a = [t0.cos(), t0.sin()];
    let mut x = x0;
    let (mut xs, mut us) = (Vec::new(), Vec::new());
    for _ in 0..t {
        let p = pi(&x);
        let c = a[0] * p[0] + a[1] * p[1];
        let u = [a[0] * (b - c) + p[0], a[1] * (b - c) + p[1]];
        xs.push(x);
        us.push(u);
        x = [x[0] + 0.02 * u[0], x[1] + 0.02 * u[1]];
    }
    (
        Mat::from_fn(2, t, |i, k| xs[k][i]),
        Mat::from_fn(2, t, |i, k| us[k][i]),
    )
}

#[test]
fn howard2009_recovers_a_policy_from_varying_constraints() {
    let trajs: Vec<_> = (0..8)
        .map(|k| {
            trajectory(
                0.4 + 0.7 * k as f64,
                0.0,
                [0.5 * (k as f64).cos(), 0.5 * (k as f64).sin()],
                60,
            )
        })
        .collect();
    let samples: Vec<Samples<'_>> = trajs
        .iter()
        .map(|(x, u)| Samples::new(x.as_ref(), u.as_ref()).unwrap())
        .collect();
    let p = fit_howard2009(
        LinearFeatures::new(2, 2, true),
        &samples,
        FitOptions::default(),
    )
    .unwrap();
    let w = p.parameters();
    for i in 0..2 {
        for j in 0..3 {
            assert!((w[i * 3 + j] - W[i][j]).abs() < 1e-8, "{w:?}");
        }
    }
}

#[test]
fn towell2010_recovers_the_null_space_component() {
    // One constraint, several tasks over the same states (the setting of Towell et al.):
    // u_ns = N π(x) is a function of x within the model class, u itself is not. The objective
    // is not convex: with tasks of ±0.3 over fewer, clustered trajectories the least-squares
    // start leads Levenberg-Marquardt to a local minimum (measured while writing this test);
    // with tasks within ±0.1 over spread states it finds the exact component.
    let t0 = 1.1f64;
    let trajs: Vec<_> = (0..12)
        .map(|k| {
            let b = 0.05 * ((k % 5) as f64 - 2.0);
            let th = k as f64 * 0.9;
            trajectory(t0, b, [0.8 * th.cos(), 0.8 * th.sin()], 80)
        })
        .collect();
    let samples: Vec<Samples<'_>> = trajs
        .iter()
        .map(|(x, u)| Samples::new(x.as_ref(), u.as_ref()).unwrap())
        .collect();
    let est = towell2010(
        LinearFeatures::new(2, 2, true),
        &samples,
        FitOptions::default(),
        LmOptions::default(),
    )
    .unwrap();
    let a = [t0.cos(), t0.sin()];
    let mut ws = est.model.workspace();
    let mut out = [0.0; 2];
    let mut worst = 0.0f64;
    for (x, _) in &trajs {
        for k in 0..x.ncols() {
            let xk = [x[(0, k)], x[(1, k)]];
            est.model.evaluate(&mut ws, &xk, &mut out).unwrap();
            let p = pi(&xk);
            let c = a[0] * p[0] + a[1] * p[1];
            let ns = [p[0] - c * a[0], p[1] - c * a[1]];
            worst = worst.max((out[0] - ns[0]).abs().max((out[1] - ns[1]).abs()));
        }
    }
    assert!(worst < 1e-6, "largest null-space component error {worst}");
    assert!(est.converged);
}

#[test]
fn rbf_features_are_the_kronecker_form_of_normalised_weights() {
    let centres: Vec<Vec<f64>> = [-0.75, -0.25, 0.25, 0.75]
        .iter()
        .flat_map(|&a| [-0.75, -0.25, 0.25, 0.75].map(|b| vec![a, b]))
        .collect();
    let fields = ReceptiveFields::new(&centres, &vec![vec![0.1, 0.1]; 16]).unwrap();
    let f = RbfFeatures::new(fields.clone(), 2);
    assert_eq!(f.num_params(), 32);
    assert_eq!(f.kronecker_len(), Some(16));
    let mut ws = f.workspace();
    let mut psi = vec![0.0; 2 * 32];
    let x = [0.1, -0.6];
    f.psi(&mut ws, &x, &mut psi);
    let mut phi = vec![0.0; 16];
    fields.normalised_weights(&x, &mut phi);
    assert!((phi.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    for m in 0..16 {
        assert_eq!(psi[m], phi[m]);
        assert_eq!(psi[32 + 16 + m], phi[m]);
        assert_eq!(psi[16 + m], 0.0);
    }
    let w: Vec<f64> = (0..32).map(|k| k as f64 * 0.1).collect();
    let mut out = [0.0; 2];
    f.apply(&mut ws, &x, &w, &mut psi, &mut out);
    let want: f64 = (0..16).map(|m| phi[m] * w[m]).sum();
    assert!((out[0] - want).abs() < 1e-12);
}
