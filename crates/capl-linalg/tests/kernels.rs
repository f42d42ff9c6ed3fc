//! Least squares, eigen-gap diagnostics and bad-input handling.

use capl_linalg::faer::{Mat, MatRef};
use capl_linalg::nalgebra::SMatrix;
use capl_linalg::{
    BlockWorkspace, ConstraintStatistics, LeastSquaresOptions, LinalgError, NullSpaceProjector,
    Parametrisation, RankTolerance, constraint_gevp, eigen_gap, gap_ratios, least_squares,
    null_space_projector, pinv, scaled_svd,
};
use proptest::prelude::*;

fn max_abs(m: MatRef<'_, f64>) -> f64 {
    m.col_iter()
        .flat_map(|c| c.iter().copied().collect::<Vec<_>>())
        .fold(0.0, |a, b| a.max(b.abs()))
}

#[test]
fn least_squares_full_rank_matches_normal_equations() {
    let a = Mat::from_fn(20, 4, |i, j| {
        ((i * 7 + j * 3) % 11) as f64 - 5.0 + 0.1 * j as f64
    });
    let b = Mat::from_fn(20, 2, |i, j| (i as f64 * 0.3 + j as f64).sin());
    let sol = least_squares(a.as_ref(), b.as_ref(), LeastSquaresOptions::default()).unwrap();
    assert_eq!(sol.rank, 4);
    // Normal equations: Aᵀ(Ax - b) = 0.
    let g = a.transpose() * (&a * &sol.x - &b);
    assert!(max_abs(g.as_ref()) < 1e-10);
    let r = &a * &sol.x - &b;
    assert!((r.col(0).norm_l2() - sol.residual_norms[0]).abs() < 1e-12);
}

#[test]
fn least_squares_rank_deficient_gives_minimum_norm() {
    // Column 2 duplicates column 0: infinitely many minimisers; the min-norm one splits evenly.
    let a = Mat::from_fn(10, 3, |i, j| match j {
        0 | 2 => i as f64,
        _ => 1.0,
    });
    let b = Mat::from_fn(10, 1, |i, _| 2.0 * i as f64 + 1.0);
    let opts = LeastSquaresOptions {
        tolerance: RankTolerance::Relative(1e-10),
        ..Default::default()
    };
    let sol = least_squares(a.as_ref(), b.as_ref(), opts).unwrap();
    assert_eq!(sol.rank, 2);
    assert!((sol.x[(0, 0)] - 1.0).abs() < 1e-10);
    assert!((sol.x[(2, 0)] - 1.0).abs() < 1e-10);
    assert!((sol.x[(1, 0)] - 1.0).abs() < 1e-10);
    assert!(sol.residual_norms[0] < 1e-10);
}

#[test]
fn least_squares_weights_and_ridge() {
    // Two inconsistent equations x = 0 and x = 1; weights pick the answer.
    let a = Mat::from_fn(2, 1, |_, _| 1.0);
    let b = Mat::from_fn(2, 1, |i, _| i as f64);
    let w = [1.0, 3.0];
    let sol = least_squares(
        a.as_ref(),
        b.as_ref(),
        LeastSquaresOptions {
            row_weights: Some(&w),
            ..Default::default()
        },
    )
    .unwrap();
    assert!((sol.x[(0, 0)] - 0.75).abs() < 1e-14);
    // Ridge λ: x = Σ w b / (Σ w + λ) = 3 / (4 + 2).
    let sol = least_squares(
        a.as_ref(),
        b.as_ref(),
        LeastSquaresOptions {
            row_weights: Some(&w),
            ridge: 2.0,
            ..Default::default()
        },
    )
    .unwrap();
    assert!((sol.x[(0, 0)] - 0.5).abs() < 1e-14);
}

#[test]
fn least_squares_errors() {
    let a = Mat::<f64>::zeros(2, 3);
    let b = Mat::<f64>::zeros(2, 1);
    assert!(matches!(
        least_squares(a.as_ref(), b.as_ref(), LeastSquaresOptions::default()),
        Err(LinalgError::TooFewSamples {
            samples: 2,
            unknowns: 3,
            ..
        })
    ));
    let a = Mat::<f64>::zeros(3, 2);
    let w = [1.0, -1.0, 1.0];
    let e = least_squares(
        a.as_ref(),
        Mat::<f64>::zeros(3, 1).as_ref(),
        LeastSquaresOptions {
            row_weights: Some(&w),
            ..Default::default()
        },
    );
    assert!(matches!(
        e,
        Err(LinalgError::InvalidWeight { index: 1, .. })
    ));
    let e = least_squares(a.as_ref(), b.as_ref(), LeastSquaresOptions::default());
    assert!(matches!(
        e,
        Err(LinalgError::DimensionMismatch { what: "B", .. })
    ));
    let e = least_squares(
        a.as_ref(),
        Mat::<f64>::zeros(3, 1).as_ref(),
        LeastSquaresOptions {
            ridge: -1.0,
            ..Default::default()
        },
    );
    assert!(matches!(
        e,
        Err(LinalgError::InvalidOption { name: "ridge", .. })
    ));
}

#[test]
fn eigen_gap_readings() {
    let ev = [1e-9, 2e-9, 3e-9, 0.5, 0.7, 1.0];
    let g = eigen_gap(&ev, Some(3), 10.0).unwrap();
    assert_eq!(g.suggested, Some(3));
    assert_eq!(g.reading, Parametrisation::Consistent);
    assert!(g.to_string().contains("consistent"));
    let g = eigen_gap(&ev, Some(4), 10.0).unwrap();
    assert!(matches!(g.reading, Parametrisation::UnderParametrised));
    let g = eigen_gap(&ev, Some(2), 10.0).unwrap();
    assert_eq!(g.reading, Parametrisation::OverParametrised);
    assert!(g.to_string().contains("over-parametrised"));
    let flat = [1.0, 1.5, 2.0, 2.5];
    let g = eigen_gap(&flat, Some(1), 10.0).unwrap();
    assert_eq!(g.suggested, None);
    assert_eq!(g.reading, Parametrisation::NoClearGap);
    // Exact zeros stay finite.
    let g = eigen_gap(&[0.0, 0.0, 1.0], None, 10.0).unwrap();
    assert_eq!(g.suggested, Some(2));
    let ratios = gap_ratios(&[0.0, 0.0, 1.0]);
    assert_eq!(ratios.len(), 2);
    assert!(ratios.iter().all(|r| r.is_finite()));
    assert_eq!(g.largest_ratio, ratios[1]);
    assert_eq!(
        eigen_gap(&[0.0, 0.0, 1.0], Some(1), 10.0)
            .unwrap()
            .ratio_at_expected,
        Some(ratios[0])
    );
    assert!(eigen_gap(&[1.0, 0.5], None, 10.0).is_err());
    assert!(eigen_gap(&[f64::NAN], None, 10.0).is_err());
}

#[test]
fn gevp_bad_input_errors() {
    let r = Mat::<f64>::identity(4, 4);
    let q_a = Mat::<f64>::zeros(2, 2);
    assert!(matches!(
        constraint_gevp(r.as_ref(), q_a.as_ref(), RankTolerance::Default),
        Err(LinalgError::NoPositiveDirection { .. })
    ));
    let mut q_a = Mat::<f64>::identity(2, 2);
    q_a[(1, 1)] = -1.0;
    assert!(matches!(
        constraint_gevp(r.as_ref(), q_a.as_ref(), RankTolerance::Default),
        Err(LinalgError::Indefinite { what: "Q_a", .. })
    ));
    let mut r_nan = r.clone();
    r_nan[(2, 1)] = f64::NAN;
    assert!(matches!(
        constraint_gevp(
            r_nan.as_ref(),
            Mat::<f64>::identity(2, 2).as_ref(),
            RankTolerance::Default
        ),
        Err(LinalgError::NonFinite {
            what: "R",
            row: 2,
            col: 1,
            ..
        })
    ));
    let mut r_asym = r.clone();
    r_asym[(0, 1)] = 0.5;
    assert!(matches!(
        constraint_gevp(
            r_asym.as_ref(),
            Mat::<f64>::identity(2, 2).as_ref(),
            RankTolerance::Default
        ),
        Err(LinalgError::NotSymmetric { what: "R", .. })
    ));
    assert!(matches!(
        constraint_gevp(
            Mat::<f64>::identity(1, 1).as_ref(),
            Mat::<f64>::identity(2, 2).as_ref(),
            RankTolerance::Default
        ),
        Err(LinalgError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        constraint_gevp(
            r.as_ref(),
            Mat::<f64>::identity(2, 2).as_ref(),
            RankTolerance::Relative(f64::NAN)
        ),
        Err(LinalgError::InvalidOption { .. })
    ));
    // Scaled SVD with fewer samples than unknowns.
    let h = Mat::<f64>::zeros(3, 2);
    assert!(matches!(
        scaled_svd(
            h.as_ref(),
            Mat::<f64>::identity(3, 3).as_ref(),
            RankTolerance::Default
        ),
        Err(LinalgError::TooFewSamples {
            samples: 2,
            unknowns: 3,
            ..
        })
    ));
}

#[test]
fn statistics_bad_input_errors() {
    assert!(ConstraintStatistics::new(0, 3).is_err());
    let mut s = ConstraintStatistics::new(2, 1).unwrap();
    let phi_a = Mat::<f64>::identity(2, 2);
    s.push_sample(phi_a.as_ref(), &[1.0, 2.0], &[1.0]).unwrap();
    let e = s
        .push_sample(phi_a.as_ref(), &[1.0, f64::INFINITY], &[1.0])
        .unwrap_err();
    assert!(matches!(
        e,
        LinalgError::NonFinite {
            what: "u",
            row: 1,
            col: 1,
            ..
        }
    ));
    assert!(e.to_string().contains("row 1"));
    assert_eq!(s.samples(), 1, "a rejected sample changes nothing");
    assert!(matches!(
        s.push_sample(phi_a.as_ref(), &[1.0, 2.0, 3.0], &[1.0]),
        Err(LinalgError::DimensionMismatch { what: "Φ_A", .. })
    ));
    assert!(matches!(
        s.push_sample(phi_a.as_ref(), &[1.0, 2.0], &[]),
        Err(LinalgError::DimensionMismatch { what: "Φ_b", .. })
    ));
    assert!(matches!(
        s.solve(RankTolerance::Default),
        Err(LinalgError::TooFewSamples { .. })
    ));
    let other = ConstraintStatistics::new(2, 2).unwrap();
    assert!(s.merge(&other).is_err());
    assert!(ConstraintStatistics::new(2, 0).unwrap().r_mean().is_err());
}

/// The w_A = 9 register path (the planar-surface regressors) names bad entries as the general
/// loop does.
#[test]
fn block_push_bad_input_errors_nine_rows() {
    let mut s = ConstraintStatistics::new(9, 1).unwrap();
    let mut ws = BlockWorkspace::new(9, 1, 2);
    let mut push = s.block_push(&mut ws).unwrap();
    let mut phi_a = Mat::from_fn(9, 2, |i, j| (i + j) as f64 * 0.1);
    push.push_sample(phi_a.as_ref(), &[1.0, 2.0], &[0.5])
        .unwrap();
    phi_a[(7, 1)] = f64::NAN;
    let e = push
        .push_sample(phi_a.as_ref(), &[1.0, 2.0], &[0.5])
        .unwrap_err();
    assert!(matches!(
        e,
        LinalgError::NonFinite {
            what: "Φ_A",
            row: 7,
            col: 1,
            ..
        }
    ));
    phi_a[(7, 1)] = 1e200;
    assert!(matches!(
        push.push_sample(phi_a.as_ref(), &[1.0, 2.0], &[0.5]),
        Err(LinalgError::Overflow { .. })
    ));
    phi_a[(7, 1)] = 0.0;
    assert!(matches!(
        push.push_sample(phi_a.as_ref(), &[1.0, f64::INFINITY], &[0.5]),
        Err(LinalgError::NonFinite {
            what: "u",
            row: 1,
            ..
        })
    ));
    assert!(matches!(
        push.push_sample(phi_a.as_ref(), &[1.0, 2.0], &[f64::NAN]),
        Err(LinalgError::NonFinite { what: "Φ_b", .. })
    ));
    push.finish();
    assert_eq!(s.samples(), 1);
}

#[test]
fn block_push_bad_input_errors() {
    let mut s = ConstraintStatistics::new(2, 1).unwrap();
    let phi_a = Mat::<f64>::identity(2, 2);
    s.push_sample(phi_a.as_ref(), &[1.0, 2.0], &[1.0]).unwrap();
    let mut wrong = BlockWorkspace::new(2, 0, 2);
    assert!(matches!(
        s.block_push(&mut wrong),
        Err(LinalgError::DimensionMismatch { .. })
    ));
    let mut ws = BlockWorkspace::new(2, 1, 2);
    {
        let mut push = s.block_push(&mut ws).unwrap();
        push.push_sample(phi_a.as_ref(), &[3.0, 4.0], &[1.0])
            .unwrap();
        // The sample's index in the accumulator: one before the block, one in it.
        let e = push
            .push_sample(phi_a.as_ref(), &[f64::NAN, 4.0], &[1.0])
            .unwrap_err();
        assert!(matches!(
            e,
            LinalgError::NonFinite {
                what: "u",
                row: 0,
                col: 2,
                ..
            }
        ));
        let big = Mat::from_fn(2, 2, |i, j| if i == j { 1e200 } else { 0.0 });
        assert!(matches!(
            push.push_sample(big.as_ref(), &[1.0, 1.0], &[1.0]),
            Err(LinalgError::Overflow { .. })
        ));
        assert!(matches!(
            push.push_sample(phi_a.as_ref(), &[1.0, 2.0, 3.0], &[1.0]),
            Err(LinalgError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            push.push_sample(phi_a.as_ref(), &[1.0, 2.0], &[]),
            Err(LinalgError::DimensionMismatch { what: "Φ_b", .. })
        ));
        // Dropped here: the accepted sample is added, the rejected ones change nothing.
    }
    assert_eq!(s.samples(), 2);
    let mut want = ConstraintStatistics::new(2, 1).unwrap();
    want.push_sample(phi_a.as_ref(), &[1.0, 2.0], &[1.0])
        .unwrap();
    want.push_sample(phi_a.as_ref(), &[3.0, 4.0], &[1.0])
        .unwrap();
    assert_eq!(s.r_sum(), want.r_sum());
    assert_eq!(s.q_a_mean().unwrap(), want.q_a_mean().unwrap());
}

#[test]
fn small_projector_resets_on_nan() {
    let mut p = NullSpaceProjector::<3, 7>::default();
    let mut a = SMatrix::<f64, 3, 7>::from_fn(|i, j| (i + 2 * j) as f64);
    a[(1, 4)] = f64::NAN;
    assert!(matches!(
        p.update(&a),
        Err(LinalgError::NonFinite { row: 1, col: 4, .. })
    ));
    assert_eq!(p.rank(), 0);
    assert_eq!(*p.projector(), SMatrix::<f64, 7, 7>::identity());
    // Zero A: nothing constrained.
    assert_eq!(p.update(&SMatrix::zeros()).unwrap(), 0);
}

fn any_entry() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -1e3f64..1e3,
        1 => Just(0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(1e300),
        1 => Just(1e-300),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// No kernel panics or returns NaN on arbitrary input: it either errors or returns finite
    /// numbers.
    #[test]
    fn no_panic_no_nan(
        rows in 1usize..6, cols in 1usize..6, w_a in 1usize..4,
        e in prop::collection::vec(any_entry(), 36),
    ) {
        let m = Mat::from_fn(rows, cols, |i, j| e[i * 6 + j]);
        let sym = Mat::from_fn(rows, rows, |i, j| e[i.min(j) * 6 + i.max(j)]);
        let q_a = Mat::from_fn(w_a.min(rows), w_a.min(rows), |i, j| e[30 - i.min(j) * 6 - i.max(j)].abs());
        let finite = |m: &Mat<f64>| m.col_iter().all(|c| c.iter().all(|x| x.is_finite()));
        if let Ok(p) = pinv(m.as_ref(), RankTolerance::Default) { prop_assert!(finite(&p.matrix)); }
        if let Ok(n) = null_space_projector(m.as_ref(), RankTolerance::Default) { prop_assert!(finite(&n)); }
        if let Ok(est) = constraint_gevp(sym.as_ref(), q_a.as_ref(), RankTolerance::Default) {
            prop_assert!(finite(&est.eigenvectors));
            prop_assert!(est.eigenvalues.iter().all(|x| x.is_finite()));
        }
        if let Ok(est) = scaled_svd(m.as_ref(), q_a.as_ref(), RankTolerance::Default) {
            prop_assert!(finite(&est.eigenvectors));
        }
        let b = Mat::from_fn(rows, 1, |i, _| e[35 - i]);
        if let Ok(sol) = least_squares(m.as_ref(), b.as_ref(), LeastSquaresOptions::default()) {
            prop_assert!(finite(&sol.x));
        }
    }
}
