//! Bad input gets a distinct error naming what is wrong, never a panic.

use capl_constraint::{
    Constant, ConstraintError, ConstraintModel, EstimationOptions, FnRegressor, KMeansOptions,
    LocallyWeighted, ReceptiveFields, Samples, WindowOptions, similarity_matrix, window_similarity,
};
use capl_linalg::faer::Mat;

fn circle(t: usize) -> (Mat<f64>, Mat<f64>) {
    let x = Mat::from_fn(3, t, |i, k| {
        [(k as f64 * 0.1).cos(), (k as f64 * 0.1).sin(), 0.0][i]
    });
    let u = Mat::from_fn(3, t, |i, k| {
        [-(k as f64 * 0.1).sin(), (k as f64 * 0.1).cos(), 0.0][i]
    });
    (x, u)
}

#[test]
fn too_few_samples_names_the_minimum() {
    let (x, u) = circle(3);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let err = ConstraintModel::fit(
        Constant::with_constant_task(3),
        &[s],
        EstimationOptions::default(),
    )
    .unwrap_err();
    let ConstraintError::TooFewSamples {
        samples, minimum, ..
    } = err
    else {
        panic!("{err}")
    };
    assert_eq!((samples, minimum), (3, 4));
    assert!(err_text(Constant::with_constant_task(3), &s).contains("at least 4"));
}

fn err_text(reg: Constant, s: &Samples<'_>) -> String {
    ConstraintModel::fit(reg, &[*s], EstimationOptions::default())
        .unwrap_err()
        .to_string()
}

#[test]
fn zero_and_constant_actions_are_distinct_errors() {
    let x = Mat::<f64>::zeros(3, 50);
    let u = Mat::<f64>::zeros(3, 50);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let err =
        ConstraintModel::fit(Constant::new(3), &[s], EstimationOptions::default()).unwrap_err();
    assert!(
        matches!(err, ConstraintError::ZeroActions { samples: 50 }),
        "{err}"
    );
    let u = Mat::from_fn(3, 50, |i, _| [0.1, -0.2, 0.3][i]);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let err =
        ConstraintModel::fit(Constant::new(3), &[s], EstimationOptions::default()).unwrap_err();
    assert!(
        matches!(err, ConstraintError::ConstantActions { samples: 50 }),
        "{err}"
    );
}

#[test]
fn non_finite_samples_name_the_index() {
    let (x, mut u) = circle(100);
    u[(1, 42)] = f64::NAN;
    let err = Samples::new(x.as_ref(), u.as_ref()).unwrap_err();
    assert!(
        matches!(
            err,
            ConstraintError::NonFinite {
                what: "u",
                row: 1,
                sample: 42,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("sample 42"));
    let (mut x, u) = circle(100);
    x[(2, 7)] = f64::INFINITY;
    let err = Samples::new(x.as_ref(), u.as_ref()).unwrap_err();
    assert!(matches!(
        err,
        ConstraintError::NonFinite {
            what: "x",
            row: 2,
            sample: 7,
            ..
        }
    ));
}

#[test]
fn regressor_producing_nan_names_the_sample() {
    let reg = FnRegressor::new("log", Some(3), 3, 3, 0, |x, mut phi_a, _| {
        phi_a.fill(0.0);
        for i in 0..3 {
            phi_a[(i, i)] = x[0].ln(); // NaN for x[0] < 0
        }
    })
    .unwrap();
    let (x, u) = circle(100);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let err = ConstraintModel::fit(reg, &[s], EstimationOptions::default()).unwrap_err();
    // cos(0.1 k) < 0 first at k = 16; the error is wrapped with the demonstration index.
    let ConstraintError::Demonstration { index: 0, source } = err else {
        panic!("{err}")
    };
    assert!(
        matches!(
            *source,
            ConstraintError::RegressorNonFinite { sample: 16, .. }
        ),
        "{source}"
    );
}

#[test]
fn inconsistent_sizes_are_rejected() {
    let (x, u) = circle(100);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    // Action length 3 against a regressor for 4.
    let err =
        ConstraintModel::fit(Constant::new(4), &[s], EstimationOptions::default()).unwrap_err();
    let ConstraintError::Demonstration { source, .. } = err else {
        panic!("{err}")
    };
    assert!(matches!(
        *source,
        ConstraintError::DimensionMismatch {
            expected: 4,
            found: 3,
            ..
        }
    ));
    // x and u with different sample counts.
    let u2 = Mat::<f64>::zeros(3, 99);
    assert!(matches!(
        Samples::new(x.as_ref(), u2.as_ref()).unwrap_err(),
        ConstraintError::DimensionMismatch {
            expected: 100,
            found: 99,
            ..
        }
    ));
    // Fields of the wrong dimension for a fixed-state regressor.
    let fields = ReceptiveFields::new(&[vec![0.0, 0.0]], &[vec![1.0, 1.0]]).unwrap();
    let reg = FnRegressor::new("f", Some(3), 3, 3, 0, |_, _, _| {}).unwrap();
    assert!(matches!(
        LocallyWeighted::new(reg, fields).unwrap_err(),
        ConstraintError::DimensionMismatch {
            expected: 3,
            found: 2,
            ..
        }
    ));
    // A state of the wrong length at evaluation time.
    let model = ConstraintModel::fit(Constant::new(3), &[s], EstimationOptions::default()).unwrap();
    let reg = FnRegressor::new("g", Some(3), 3, 3, 0, |_, mut p, _| {
        p.fill(0.0);
        for i in 0..3 {
            p[(i, i)] = 1.0;
        }
    })
    .unwrap();
    let m2 = ConstraintModel::from_parameters(
        reg,
        model.w_a().clone(),
        Mat::zeros(1, 0),
        capl_linalg::RankTolerance::Default,
    )
    .unwrap();
    let mut ws = m2.workspace();
    assert!(matches!(
        m2.evaluate(&mut ws, &[1.0, 2.0]).unwrap_err(),
        ConstraintError::DimensionMismatch {
            expected: 3,
            found: 2,
            ..
        }
    ));
    assert!(matches!(
        m2.evaluate(&mut ws, &[1.0, f64::NAN, 0.0]).unwrap_err(),
        ConstraintError::NonFinite {
            what: "x",
            row: 1,
            ..
        }
    ));
}

#[test]
fn bad_options_and_counts() {
    let (x, u) = circle(100);
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let opts = EstimationOptions {
        min_gap_ratio: 0.5,
        ..EstimationOptions::default()
    };
    assert!(matches!(
        ConstraintModel::fit(Constant::new(3), &[s], opts).unwrap_err(),
        ConstraintError::InvalidOption {
            name: "min_gap_ratio",
            ..
        }
    ));
    assert!(matches!(
        ConstraintModel::fit(
            Constant::new(3),
            &[s],
            EstimationOptions::with_constraints(4)
        )
        .unwrap_err(),
        ConstraintError::InvalidConstraintCount { s: 4, .. }
    ));
    assert!(matches!(
        ConstraintModel::fit(Constant::new(3), &[], EstimationOptions::default()).unwrap_err(),
        ConstraintError::Empty { .. }
    ));
    // Isotropic random-ish actions: no constraint, no clear gap.
    let mut st = 0x9e3779b97f4a7c15u64;
    let mut rnd = move || {
        st ^= st << 13;
        st ^= st >> 7;
        st ^= st << 17;
        (st >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let u = Mat::from_fn(3, 300, |_, _| rnd());
    let s = Samples::new(x.as_ref().subcols(0, 100), u.as_ref().subcols(0, 100)).unwrap();
    let err =
        ConstraintModel::fit(Constant::new(3), &[s], EstimationOptions::default()).unwrap_err();
    assert!(matches!(err, ConstraintError::NoClearGap { .. }), "{err}");
    assert!(err.to_string().contains("give the constraint count"));
    // Similarity needs s; windows need a stream at least one window long.
    let s = Samples::new(x.as_ref(), u.as_ref().subcols(0, 100)).unwrap();
    assert!(matches!(
        similarity_matrix(&Constant::new(3), &[s], EstimationOptions::default()).unwrap_err(),
        ConstraintError::InvalidOption {
            name: "constraints",
            ..
        }
    ));
    assert!(matches!(
        window_similarity(&Constant::new(3), &s, WindowOptions::paper(1)).unwrap_err(),
        ConstraintError::TooFewSamples { minimum: 400, .. }
    ));
    let zero_step = WindowOptions {
        step: 0,
        ..WindowOptions::paper(1)
    };
    assert!(matches!(
        window_similarity(&Constant::new(3), &s, zero_step).unwrap_err(),
        ConstraintError::InvalidOption { .. }
    ));
}

#[test]
fn receptive_field_errors() {
    let pts = Mat::from_fn(2, 5, |i, j| (i + j) as f64);
    assert!(matches!(
        ReceptiveFields::from_kmeans(pts.as_ref(), 6, KMeansOptions::default()).unwrap_err(),
        ConstraintError::TooFewSamples {
            samples: 5,
            minimum: 6,
            ..
        }
    ));
    assert!(matches!(
        ReceptiveFields::from_kmeans(pts.as_ref(), 0, KMeansOptions::default()).unwrap_err(),
        ConstraintError::InvalidOption { .. }
    ));
    let mut bad = pts.clone();
    bad[(1, 3)] = f64::NAN;
    assert!(matches!(
        ReceptiveFields::from_kmeans(bad.as_ref(), 2, KMeansOptions::default()).unwrap_err(),
        ConstraintError::NonFinite {
            row: 1,
            sample: 3,
            ..
        }
    ));
    assert!(matches!(
        ReceptiveFields::new(&[vec![0.0]], &[vec![0.0]]).unwrap_err(),
        ConstraintError::InvalidOption { .. }
    ));
    assert!(matches!(
        ReceptiveFields::new(&[], &[]).unwrap_err(),
        ConstraintError::Empty { .. }
    ));
}

#[test]
fn kmeans_is_deterministic_and_weights_normalised() {
    let pts = Mat::from_fn(2, 300, |i, j| {
        let c = [[0.0, 0.0], [5.0, 5.0], [0.0, 5.0]][j % 3];
        c[i] + 0.1 * ((j * 17 + i * 5) as f64).sin()
    });
    let a = ReceptiveFields::from_kmeans(pts.as_ref(), 3, KMeansOptions::default()).unwrap();
    let b = ReceptiveFields::from_kmeans(pts.as_ref(), 3, KMeansOptions::default()).unwrap();
    assert_eq!(a, b);
    for e in [[0.0, 0.0], [0.0, 5.0], [5.0, 5.0]] {
        let found = (0..3).any(|m| {
            let c = a.centre(m);
            (c[0] - e[0]).abs() < 0.05 && (c[1] - e[1]).abs() < 0.05
        });
        assert!(found, "no centre near {e:?}");
    }
    let mut w = vec![0.0; 3];
    for x in [[0.0, 0.0], [2.5, 2.5], [1e6, -1e6]] {
        a.normalised_weights(&x, &mut w);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12 && w.iter().all(|v| v.is_finite()));
    }
}
