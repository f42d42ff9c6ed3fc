//! The Lin 2015 baselines recover known constraints from noiseless null-space data.

use capl_baselines::{Lin2015Options, lin2015_constant, lin2015_state_dependent};
use capl_constraint::{ReceptiveFields, Samples};
use capl_linalg::faer::Mat;

/// A spiral-ish field as the null-space policy.
fn pi(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    (0..n)
        .map(|i| -0.5 * x[i] + x[(i + 1) % n] - 0.3 * x[(i + 2) % n] + 0.2)
        .collect()
}

/// `T` samples of `u = N π(x)` under the orthonormal rows `a` (`k x n`), states on a walk.
fn data(a: &[Vec<f64>], n: usize, t: usize) -> (Mat<f64>, Mat<f64>) {
    let mut x = vec![0.3; n];
    x[0] = -0.4;
    let (mut xs, mut us) = (Vec::new(), Vec::new());
    for k in 0..t {
        let p = pi(&x);
        let mut u = p.clone();
        for row in a {
            let c: f64 = row.iter().zip(&p).map(|(r, q)| r * q).sum();
            for i in 0..n {
                u[i] -= c * row[i];
            }
        }
        xs.push(x.clone());
        us.push(u.clone());
        for i in 0..n {
            x[i] += 0.02 * u[i] + 0.01 * ((k * (i + 1)) as f64 * 0.37).sin();
        }
    }
    (
        Mat::from_fn(n, t, |i, k| xs[k][i]),
        Mat::from_fn(n, t, |i, k| us[k][i]),
    )
}

/// Largest principal-angle sine between two row spaces (0 when equal).
fn row_space_gap(a: &Mat<f64>, b: &[Vec<f64>]) -> f64 {
    // ‖(I - AᵀA) bᵀ‖ for each true row, max.
    let n = a.ncols();
    b.iter()
        .map(|row| {
            let mut r = row.clone();
            for k in 0..a.nrows() {
                let c: f64 = (0..n).map(|i| a[(k, i)] * row[i]).sum();
                for i in 0..n {
                    r[i] -= c * a[(k, i)];
                }
            }
            r.iter().map(|v| v * v).sum::<f64>().sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn constant_estimate_recovers_the_protocol_constraint() {
    for t0 in [0.3f64, 1.7, 2.9, 4.4, 6.0] {
        let a = vec![vec![t0.cos(), t0.sin()]];
        let (x, u) = data(&a, 2, 100);
        let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
        let est = lin2015_constant(&s, Lin2015Options::default()).unwrap();
        assert_eq!(est.a.nrows(), 1, "t0 = {t0}");
        assert!(row_space_gap(&est.a, &a) < 1e-7, "t0 = {t0}: {:?}", est.a);
        assert!(est.errors[0] < 1e-12);
    }
}

#[test]
fn constant_estimate_adds_rows_greedily_in_higher_dimensions() {
    // Two constraints in R^4: both found, then a third would explain real motion and is refused.
    let r1 = vec![0.5, 0.5, 0.5, 0.5];
    let r2 = vec![0.5, -0.5, 0.5, -0.5];
    let (x, u) = data(&[r1.clone(), r2.clone()], 4, 400);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let est = lin2015_constant(&s, Lin2015Options::default()).unwrap();
    assert_eq!(est.a.nrows(), 2, "errors {:?}", est.errors);
    assert!(row_space_gap(&est.a, &[r1, r2]) < 1e-6);
    // Projector identities of the estimate.
    let p = est.projector();
    for i in 0..4 {
        for j in 0..4 {
            let pp: f64 = (0..4).map(|k| p[i * 4 + k] * p[k * 4 + j]).sum();
            assert!((pp - p[i * 4 + j]).abs() < 1e-12);
        }
    }
}

#[test]
fn state_dependent_estimate_follows_a_varying_constraint() {
    // A(x) = [cos θ(x), sin θ(x)], θ(x) = 1 + 0.4 x₀: representable by 16 normalised RBFs.
    let fields = ReceptiveFields::new(
        &[-0.75, -0.25, 0.25, 0.75]
            .iter()
            .flat_map(|&a| [-0.75, -0.25, 0.25, 0.75].map(|b| vec![a, b]))
            .collect::<Vec<_>>(),
        &vec![vec![0.1, 0.1]; 16],
    )
    .unwrap();
    let theta = |x: &[f64]| 1.0 + 0.4 * x[0];
    let t = 300;
    let mut xs = Vec::new();
    let mut us = Vec::new();
    for k in 0..t {
        let x = [
            0.8 * (k as f64 * 0.05).cos(),
            0.7 * (k as f64 * 0.031).sin(),
        ];
        let th = theta(&x);
        let a = [th.cos(), th.sin()];
        let p = pi(&x);
        let c = a[0] * p[0] + a[1] * p[1];
        xs.push(x);
        us.push([p[0] - c * a[0], p[1] - c * a[1]]);
    }
    let x = Mat::from_fn(2, t, |i, k| xs[k][i]);
    let u = Mat::from_fn(2, t, |i, k| us[k][i]);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let est = lin2015_state_dependent(&s, &fields, Lin2015Options::default()).unwrap();
    assert_eq!(est.s(), 1);
    // The estimated row at the training states is close to the truth (sign-free).
    let mut worst = 0.0f64;
    let mut row = [0.0; 2];
    for x in &xs {
        est.constraint(x, &mut row);
        let th = theta(x);
        let dot = (row[0] * th.cos() + row[1] * th.sin()).abs();
        worst = worst.max((1.0 - dot * dot).max(0.0).sqrt());
    }
    assert!(worst < 0.05, "largest angle sine {worst}");
    assert!(est.errors[0] < 1e-3, "{:?}", est.errors);
}

#[test]
fn bad_input_is_refused() {
    let x = Mat::<f64>::zeros(2, 10);
    let u = Mat::<f64>::zeros(2, 10);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    assert!(lin2015_constant(&s, Lin2015Options::default()).is_err());
    let (x, u) = data(&[vec![1.0, 0.0]], 2, 50);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let bad = Lin2015Options {
        threshold: -1.0,
        ..Lin2015Options::default()
    };
    assert!(lin2015_constant(&s, bad).is_err());
    let fields3 = ReceptiveFields::new(&[vec![0.0, 0.0, 0.0]], &[vec![1.0, 1.0, 1.0]]).unwrap();
    assert!(lin2015_state_dependent(&s, &fields3, Lin2015Options::default()).is_err());
}
