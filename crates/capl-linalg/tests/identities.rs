//! Property tests of the identities the paper relies on (eqs 2-5, 22-23, Note 1, Lemmas 1-2),
//! on random, rank-deficient and ill-conditioned inputs.

use capl_linalg::faer::{Mat, MatRef};
use capl_linalg::nalgebra::{SMatrix, SVector};
use capl_linalg::{
    BlockWorkspace, ConstraintStatistics, NullSpaceProjector, OrthonormalRows, PriorityInverse,
    RankTolerance, constraint_gevp, null_space_projector, orthonormal_rows,
    orthonormalise_constraint, pinv, scaled_svd, split_action,
};
use proptest::prelude::*;

const TOL: RankTolerance = RankTolerance::Relative(1e-10);

fn max_abs(m: MatRef<'_, f64>) -> f64 {
    let mut v = 0.0f64;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            v = v.max(m[(i, j)].abs());
        }
    }
    v
}

/// `false` when a singular value lies within 100x of the 1e-10 rank tolerance, where two
/// correct rank decisions (SVD and pivoted QR, or before and after a well-conditioned row
/// mixing) may legitimately differ.
fn rank_is_clear(a: &Mat<f64>) -> bool {
    let sv = pinv(a.as_ref(), TOL).unwrap().singular_values;
    sv.iter()
        .all(|&x| !(1e-12 * sv[0]..1e-8 * sv[0]).contains(&x))
}

/// How a random constraint matrix is conditioned.
#[derive(Debug, Clone, Copy)]
enum Kind {
    Random,
    RankDeficient,
    IllConditioned,
}

/// An `s x n` matrix of the given kind from uniform entries.
fn build(kind: Kind, s: usize, n: usize, e: &[f64]) -> Mat<f64> {
    let base = Mat::from_fn(s, n, |i, j| e[i * n + j]);
    match kind {
        Kind::Random => base,
        Kind::RankDeficient => {
            // Last row a combination of the others (or zero when s = 1).
            let mut m = base;
            for j in 0..n {
                let mut v = 0.0;
                for i in 0..s - 1 {
                    v += (i as f64 + 0.5) * m[(i, j)];
                }
                m[(s - 1, j)] = v;
            }
            m
        }
        Kind::IllConditioned => Mat::from_fn(s, n, |i, j| base[(i, j)] * 10f64.powi(-3 * i as i32)),
    }
}

fn kind() -> impl Strategy<Value = Kind> {
    prop_oneof![
        Just(Kind::Random),
        Just(Kind::RankDeficient),
        Just(Kind::IllConditioned)
    ]
}

/// (kind, s, n, entries) with 1 <= s < n <= 9.
fn constraint() -> impl Strategy<Value = (Kind, usize, usize, Vec<f64>)> {
    (kind(), 1usize..=4, 2usize..=9).prop_flat_map(|(k, s, n)| {
        let n = n.max(s + 1);
        (
            Just(k),
            Just(s),
            Just(n),
            prop::collection::vec(-1.0f64..1.0, s * n),
        )
    })
}

fn vec_strategy(len: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-2.0f64..2.0, len)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// N² = N, Nᵀ = N, A N = 0, N A⁺ = 0 (eqs 2, 5).
    #[test]
    fn projector_identities((kind, s, n, e) in constraint()) {
        let a = build(kind, s, n, &e);
        let nn = null_space_projector(a.as_ref(), TOL).unwrap();
        let a_pinv = pinv(a.as_ref(), TOL).unwrap().matrix;
        let scale = max_abs(a.as_ref()).max(1e-300);
        let pinv_scale = max_abs(a_pinv.as_ref()).max(1e-300);
        prop_assert!(max_abs((&nn * &nn - &nn).as_ref()) < 1e-12);
        prop_assert!(max_abs((&nn - nn.transpose()).as_ref()) < 1e-12);
        prop_assert!(max_abs((&a * &nn).as_ref()) / scale < 1e-9);
        // N (pivoted QR) and A⁺ (SVD) decide the rank independently: compare them only when
        // the rank is unambiguous.
        if rank_is_clear(&a) {
            prop_assert!(max_abs((&nn * &a_pinv).as_ref()) / pinv_scale < 1e-9);
        }
    }

    /// ts-u ⟂ ns-u and ts-u + ns-u = u for any u (eqs 3-5, 22-23).
    #[test]
    fn split_is_orthogonal_and_complete((kind, s, n, e) in constraint(), seed in vec_strategy(9)) {
        let a = build(kind, s, n, &e);
        let u = &seed[..n];
        let nn = null_space_projector(a.as_ref(), TOL).unwrap();
        let (ts, ns) = split_action(nn.as_ref(), u).unwrap();
        let dot: f64 = ts.iter().zip(&ns).map(|(x, y)| x * y).sum();
        prop_assert!(dot.abs() < 1e-12);
        for i in 0..n {
            prop_assert!((ts[i] + ns[i] - u[i]).abs() < 1e-14);
        }
    }

    /// N is unchanged when the rows of A are mixed by any invertible matrix (Note 1).
    #[test]
    fn projector_invariant_to_row_mixing((kind, s, n, e) in constraint(), m in vec_strategy(16)) {
        let a = build(kind, s, n, &e);
        // Strictly diagonally dominant, hence invertible with condition number below 4: the
        // off-diagonal entries are at most 0.2 and at most 3 of them share a row.
        let mix = Mat::from_fn(s, s, |i, j| if i == j { 1.0 } else { 0.1 * m[i * 4 + j] });
        let mixed = &mix * &a;
        // Mixing can move a singular value by that factor 4; skip the few draws whose numerical
        // rank is genuinely ambiguous (a singular value within 100x of the 1e-10 tolerance).
        prop_assume!(rank_is_clear(&a));
        let n1 = null_space_projector(a.as_ref(), TOL).unwrap();
        let n2 = null_space_projector(mixed.as_ref(), TOL).unwrap();
        let tol = match kind { Kind::IllConditioned => 1e-4, _ => 1e-9 };
        prop_assert!(max_abs((&n1 - &n2).as_ref()) < tol, "{}", max_abs((&n1 - &n2).as_ref()));
    }

    /// Lemma 1: for A with orthonormal rows, ‖u - Aᵀb - Nπ‖² = ‖Au - b‖² + ‖N(u - π)‖².
    #[test]
    fn lemma_1_cost_splits((kind, s, n, e) in constraint(), v in vec_strategy(9 + 4 + 9)) {
        let a = orthonormal_rows(build(kind, s, n, &e).as_ref(), TOL).unwrap();
        let r = a.nrows();
        let u = Mat::from_fn(n, 1, |i, _| v[i]);
        let b = Mat::from_fn(r, 1, |i, _| v[9 + i]);
        let pi = Mat::from_fn(n, 1, |i, _| v[13 + i]);
        let nn = Mat::<f64>::identity(n, n) - a.transpose() * &a;
        let j = (&u - a.transpose() * &b - &nn * &pi).squared_norm_l2();
        let j1 = (&a * &u - &b).squared_norm_l2();
        let j2 = (&nn * (&u - &pi)).squared_norm_l2();
        prop_assert!((j - (j1 + j2)).abs() < 1e-12 * (1.0 + j));
    }

    /// The allocation-free 3x7 projector agrees with the general one and satisfies the same
    /// identities.
    #[test]
    fn small_projector_matches((kind, e) in (kind(), prop::collection::vec(-1.0f64..1.0, 21)), u in vec_strategy(7)) {
        let a = build(kind, 3, 7, &e);
        let sa = SMatrix::<f64, 3, 7>::from_fn(|i, j| a[(i, j)]);
        let mut p = NullSpaceProjector::<3, 7>::default();
        let rank = p.update(&sa).unwrap();
        let expected_rank = match kind { Kind::RankDeficient => 2, _ => 3 };
        prop_assert_eq!(rank, expected_rank);
        let nn = p.projector();
        prop_assert!((nn * nn - nn).amax() < 1e-12);
        prop_assert!((nn - nn.transpose()).amax() < 1e-12);
        prop_assert!((sa * nn).amax() / sa.amax() < 1e-9);
        let dynamic = null_space_projector(a.as_ref(), TOL).unwrap();
        let diff = SMatrix::<f64, 7, 7>::from_fn(|i, j| dynamic[(i, j)]) - nn;
        prop_assert!(diff.amax() < 1e-6, "{}", diff.amax());
        let u = SVector::<f64, 7>::from_column_slice(&u);
        let (mut ts, mut ns) = (SVector::zeros(), SVector::zeros());
        p.split(&u, &mut ts, &mut ns);
        prop_assert!(ts.dot(&ns).abs() < 1e-12);
        prop_assert!((ts + ns - u).amax() < 1e-14);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Note 1 in place: `Â Âᵀ = I`, the same projector as `A`, and the same solution set
    /// (`A u = b` exactly when `Â u = b̂`, checked on the consistent `b = A v` and on the
    /// residual of an arbitrary `u`, whose norm Note 1 preserves only up to the mixing).
    #[test]
    fn orthonormalised_constraint_is_equivalent((kind, s, n, e) in constraint(), v in vec_strategy(9), w in vec_strategy(9)) {
        let a = build(kind, s, n, &e);
        prop_assume!(rank_is_clear(&a));
        let mut rows: Vec<f64> = (0..s).flat_map(|i| (0..n).map(move |j| (i, j))).map(|(i, j)| a[(i, j)]).collect();
        // b = A v: consistent by construction.
        let mut b: Vec<f64> = (0..s).map(|i| (0..n).map(|j| a[(i, j)] * v[j]).sum()).collect();
        let rank = orthonormalise_constraint(&mut rows, &mut b, n, TOL).unwrap();
        let expected_rank = pinv(a.as_ref(), TOL).unwrap().rank;
        prop_assert_eq!(rank, expected_rank);
        let hat = Mat::from_fn(rank, n, |i, j| rows[i * n + j]);
        let gram = &hat * hat.transpose();
        prop_assert!(max_abs((gram - Mat::<f64>::identity(rank, rank)).as_ref()) < 1e-12);
        prop_assert!(rows[rank * n..].iter().chain(&b[rank..]).all(|&x| x == 0.0));
        // v satisfies the rewritten constraint too.
        for i in 0..rank {
            let r: f64 = (0..n).map(|j| hat[(i, j)] * v[j]).sum::<f64>() - b[i];
            prop_assert!(r.abs() < 1e-8 * (1.0 + b[i].abs()), "{r}");
        }
        let nn = null_space_projector(a.as_ref(), TOL).unwrap();
        let nn_hat = Mat::<f64>::identity(n, n) - hat.transpose() * &hat;
        let tol = match kind { Kind::IllConditioned => 1e-4, _ => 1e-9 };
        prop_assert!(max_abs((&nn - &nn_hat).as_ref()) < tol);
        // Any u moved along N stays as (in)consistent as before: Â (u + N w) - b̂ = Â u - b̂.
        let u = &w[..n];
        let nw: Vec<f64> = (0..n).map(|i| (0..n).map(|j| nn_hat[(i, j)] * v[j]).sum()).collect();
        for i in 0..rank {
            let r1: f64 = (0..n).map(|j| hat[(i, j)] * u[j]).sum::<f64>();
            let r2: f64 = (0..n).map(|j| hat[(i, j)] * (u[j] + nw[j])).sum::<f64>();
            prop_assert!((r1 - r2).abs() < 1e-9);
        }
        // The projection kernel on these rows: its N is I - ÂᵀÂ, the split is orthogonal and
        // complete, the constrained action meets Â u = b̂ and differs from π only in the rows'
        // span (N (u - π) = 0), and the task action is the constrained action of π = 0.
        let k = OrthonormalRows::new(&rows, &b[..rank], n);
        let mut np = vec![0.0; n * n];
        k.null_space_projector(&mut np);
        prop_assert!(max_abs((Mat::from_fn(n, n, |i, j| np[i * n + j]) - &nn_hat).as_ref()) < 1e-14);
        let (mut ts, mut ns) = (vec![0.0; n], vec![0.0; n]);
        k.split(u, &mut ts, &mut ns);
        let scale = 1.0 + u.iter().map(|x| x.abs()).fold(0.0, f64::max);
        prop_assert!((0..n).all(|i| (ts[i] + ns[i] - u[i]).abs() < 1e-14 * scale));
        prop_assert!(ts.iter().zip(&ns).map(|(x, y)| x * y).sum::<f64>().abs() < 1e-12 * scale * scale);
        // Â ns = 0, so ns misses the task by all of b̂.
        let bb: f64 = b[..rank].iter().map(|x| x * x).sum();
        prop_assert!((k.residual_sq(&ns) - bb).abs() < 1e-12 * (scale * scale + bb));
        let mut cu = vec![0.0; n];
        k.constrained_action(u, &mut cu);
        prop_assert!(k.residual_sq(&cu) < 1e-20 * scale * scale + 1e-24, "{}", k.residual_sq(&cu));
        let d: Vec<f64> = (0..n).map(|i| cu[i] - u[i]).collect();
        let (mut dt, mut dn) = (vec![0.0; n], vec![0.0; n]);
        k.split(&d, &mut dt, &mut dn);
        prop_assert!(dn.iter().all(|x| x.abs() < 1e-12 * scale));
        let (mut task, mut c0) = (vec![0.0; n], vec![0.0; n]);
        k.task_action(&mut task);
        k.constrained_action(&vec![0.0; n], &mut c0);
        prop_assert!(task.iter().zip(&c0).all(|(x, y)| (x - y).abs() < 1e-14 * (1.0 + x.abs())));
    }
}

#[test]
fn orthonormalise_constraint_rejects_bad_input() {
    let mut a = vec![1.0, 0.0, f64::NAN, 1.0];
    let mut b = vec![0.0, 0.0];
    let err = orthonormalise_constraint(&mut a, &mut b, 2, TOL).unwrap_err();
    assert!(
        matches!(
            err,
            capl_linalg::LinalgError::NonFinite {
                what: "A",
                row: 1,
                col: 0,
                ..
            }
        ),
        "{err}"
    );
    assert!(a.iter().chain(&b).all(|&x| x == 0.0));
    let mut a = vec![1.0, 0.0, 0.0];
    let err = orthonormalise_constraint(&mut a, &mut b, 2, TOL).unwrap_err();
    assert!(
        matches!(err, capl_linalg::LinalgError::DimensionMismatch { .. }),
        "{err}"
    );
    // Dependent rows: rank 1, b̂ of the kept row only.
    let mut a = vec![3.0, 4.0, 6.0, 8.0];
    let mut b = vec![5.0, 10.0];
    assert_eq!(
        orthonormalise_constraint(&mut a, &mut b, 2, TOL).unwrap(),
        1
    );
    assert!((a[0] - 0.6).abs() < 1e-15 && (a[1] - 0.8).abs() < 1e-15 && (b[0] - 1.0).abs() < 1e-15);
    assert_eq!(&a[2..], &[0.0, 0.0]);
    assert_eq!(b[1], 0.0);
}

/// A random `d x d` symmetric positive definite matrix `M Mᵀ / k + δ I`.
fn spd(d: usize, e: &[f64], delta: f64) -> Mat<f64> {
    let k = d + 3;
    let m = Mat::from_fn(d, k, |i, j| e[(i * k + j) % e.len()]);
    let mut r = &m * m.transpose();
    for i in 0..d {
        r[(i, i)] += delta;
    }
    r
}

fn pencil() -> impl Strategy<Value = (usize, usize, Vec<f64>, Vec<f64>)> {
    (1usize..=6, 0usize..=5).prop_flat_map(|(w_a, w_b)| {
        let d = w_a + w_b;
        (
            Just(w_a),
            Just(w_b),
            prop::collection::vec(-1.0f64..1.0, d * (d + 3)),
            prop::collection::vec(-1.0f64..1.0, w_a * (w_a + 3)),
        )
    })
}

fn q_full(q_a: &Mat<f64>, d: usize) -> Mat<f64> {
    let w_a = q_a.nrows();
    Mat::from_fn(
        d,
        d,
        |i, j| if i < w_a && j < w_a { q_a[(i, j)] } else { 0.0 },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Lemma 2: eigenvectors are Q-orthonormal, satisfy R θ = λ Q θ, and no feasible θ has a
    /// lower cost than λ_min.
    #[test]
    fn lemma_2((w_a, w_b, er, eq) in pencil(), probes in prop::collection::vec(-1.0f64..1.0, 11 * 8)) {
        let d = w_a + w_b;
        let r = spd(d, &er, 1e-3);
        let q_a = spd(w_a, &eq, 1e-2);
        let est = constraint_gevp(r.as_ref(), q_a.as_ref(), RankTolerance::Default).unwrap();
        prop_assert_eq!(est.eigenvalues.len(), w_a);
        prop_assert_eq!(est.dropped_rank, 0);
        let q = q_full(&q_a, d);
        let th = &est.eigenvectors;
        let gram = th.transpose() * &q * th;
        prop_assert!(max_abs((&gram - Mat::<f64>::identity(w_a, w_a)).as_ref()) < 1e-8);
        let scale = max_abs(r.as_ref());
        for k in 0..w_a {
            let lam = est.eigenvalues[k];
            let res = &r * th.col(k) - (&q * th.col(k)) * capl_linalg::faer::Scale(lam);
            prop_assert!(res.norm_l2() < 1e-8 * scale * (1.0 + th.col(k).norm_l2()));
        }
        for w in est.eigenvalues.windows(2) {
            prop_assert!(w[0] <= w[1]);
        }
        // Random feasible points.
        for p in probes.chunks(11).take(8) {
            let theta = Mat::from_fn(d, 1, |i, _| p[i]);
            let qq = (theta.transpose() * &q * &theta)[(0, 0)];
            if qq < 1e-6 { continue; }
            let cost = (theta.transpose() * &r * &theta)[(0, 0)] / qq;
            prop_assert!(cost >= est.eigenvalues[0] - 1e-9 * scale);
        }
    }

    /// The reduced solver's eigenvalues are exactly the finite eigenvalues of faer's QZ on the
    /// singular pencil.
    #[test]
    fn matches_qz((w_a, w_b, er, eq) in pencil()) {
        let d = w_a + w_b;
        // faer 0.24.4's real QZ panics on 1x1 pencils (scratch sizing), so compare from d = 2.
        prop_assume!(d >= 2);
        let r = spd(d, &er, 1e-2);
        let q_a = spd(w_a, &eq, 1e-1);
        let q = q_full(&q_a, d);
        let est = constraint_gevp(r.as_ref(), q_a.as_ref(), RankTolerance::Default).unwrap();
        let qz = r.generalized_eigen(&q).unwrap();
        let mut finite: Vec<f64> = (0..d)
            .filter_map(|i| {
                let (a, b) = (qz.S_a()[i], qz.S_b()[i]);
                let bn = (b.re * b.re + b.im * b.im).sqrt();
                let an = (a.re * a.re + a.im * a.im).sqrt();
                (bn > 1e-9 * an.max(1.0)).then(|| (a / b).re)
            })
            .collect();
        finite.sort_by(f64::total_cmp);
        prop_assert_eq!(finite.len(), est.eigenvalues.len());
        for (x, y) in finite.iter().zip(&est.eigenvalues) {
            prop_assert!((x - y).abs() < 1e-6 * (1.0 + y.abs()), "qz {} vs {}", x, y);
        }
    }

    /// Merged statistics equal statistics of the concatenated data.
    #[test]
    fn merge_equals_concatenation(
        data in prop::collection::vec(-3.0f64..3.0, 6 * 40),
        split in 0usize..40,
    ) {
        let (w_a, w_b, n) = (2usize, 2usize, 2usize);
        let sample = |k: usize| {
            let e = &data[k * 6..k * 6 + 6];
            let phi_a = Mat::from_fn(w_a, n, |i, j| e[i * n + j]);
            (phi_a, [e[4], e[5]], [e[0] * e[5], 1.0])
        };
        let mut all = ConstraintStatistics::new(w_a, w_b).unwrap();
        let mut left = ConstraintStatistics::new(w_a, w_b).unwrap();
        let mut right = ConstraintStatistics::new(w_a, w_b).unwrap();
        for k in 0..40 {
            let (phi_a, u, phi_b) = sample(k);
            all.push_sample(phi_a.as_ref(), &u, &phi_b).unwrap();
            let part = if k < split { &mut left } else { &mut right };
            part.push_sample(phi_a.as_ref(), &u, &phi_b).unwrap();
        }
        left.merge(&right).unwrap();
        prop_assert_eq!(left.samples(), all.samples());
        // The documented bound: a few ulps of the sum (plus O(N ε²) Σ|x|, negligible here).
        let bound = 4.0 * f64::EPSILON * max_abs(all.r_sum().as_ref()) + 1e-28;
        let d = max_abs((left.r_sum() - all.r_sum()).as_ref());
        prop_assert!(d <= bound, "{} > {}", d, bound);
        let dq = max_abs((left.q_a_mean().unwrap() - all.q_a_mean().unwrap()).as_ref());
        prop_assert!(dq <= bound);
    }

    /// Samples added a block at a time (matrix products) give the statistics of one at a time
    /// (packed outer products), to the rounding of a block sum, across block boundaries and
    /// after single samples.
    #[test]
    fn block_push_equals_push_sample(
        (w_a, w_b, n) in (prop_oneof![1usize..5, Just(9)], 0usize..4, 1usize..5),
        data in prop::collection::vec(-3.0f64..3.0, 45 * 150),
        first in 0usize..10,
        total in 0usize..150,
    ) {
        let first = first.min(total);
        let per = w_a * n + n + w_b;
        let sample = |k: usize| {
            let e = &data[k * per..(k + 1) * per];
            let phi_a = Mat::from_fn(w_a, n, |i, j| e[i * n + j]);
            (phi_a, e[w_a * n..w_a * n + n].to_vec(), e[w_a * n + n..].to_vec())
        };
        let mut one = ConstraintStatistics::new(w_a, w_b).unwrap();
        let mut blocks = ConstraintStatistics::new(w_a, w_b).unwrap();
        let mut ws = BlockWorkspace::new(w_a, w_b, n);
        for k in 0..total {
            let (phi_a, u, phi_b) = sample(k);
            one.push_sample(phi_a.as_ref(), &u, &phi_b).unwrap();
            if k < first {
                blocks.push_sample(phi_a.as_ref(), &u, &phi_b).unwrap();
            }
        }
        {
            let mut push = blocks.block_push(&mut ws).unwrap();
            for k in first..total {
                let (phi_a, u, phi_b) = sample(k);
                push.push_sample(phi_a.as_ref(), &u, &phi_b).unwrap();
            }
        }
        prop_assert_eq!(blocks.samples(), one.samples());
        // Φ_A given as a strided view (rows not contiguous) takes the general loop, not the
        // register path of w_A = 9: the same sums in the same order, bit for bit.
        let mut strided = ConstraintStatistics::new(w_a, w_b).unwrap();
        let mut ws2 = BlockWorkspace::new(w_a, w_b, n);
        {
            let mut push = strided.block_push(&mut ws2).unwrap();
            for k in 0..total {
                let (phi_a, u, phi_b) = sample(k);
                let t = phi_a.transpose().to_owned();
                push.push_sample(t.transpose(), &u, &phi_b).unwrap();
            }
        }
        let mut contiguous = ConstraintStatistics::new(w_a, w_b).unwrap();
        {
            let mut push = contiguous.block_push(&mut ws).unwrap();
            for k in 0..total {
                let (phi_a, u, phi_b) = sample(k);
                push.push_sample(phi_a.as_ref(), &u, &phi_b).unwrap();
            }
        }
        prop_assert!(strided.r_sum() == contiguous.r_sum());
        // Each block sum is within 64 ε Σ|h_i h_j| ≤ 64 ε max_i Σ h_i² of the exact sum.
        let bound = 256.0 * f64::EPSILON * max_abs(one.r_sum().as_ref()) + 1e-300;
        let d = max_abs((blocks.r_sum() - one.r_sum()).as_ref());
        prop_assert!(d <= bound, "R: {} > {}", d, bound);
        if total > 0 {
            let (qo, qb) = (one.q_a_mean().unwrap(), blocks.q_a_mean().unwrap());
            let bound = 256.0 * f64::EPSILON * max_abs(qo.as_ref()) + 1e-300;
            prop_assert!(max_abs((qb - qo).as_ref()) <= bound);
        }
    }

    /// The scaled SVD on H equals the GEVP on accumulated statistics (b = 0).
    #[test]
    fn scaled_svd_matches_statistics(data in prop::collection::vec(-1.0f64..1.0, 3 * 3 * 30 + 3 * 30)) {
        let (w_a, n, samples) = (3usize, 3usize, 30usize);
        let mut stats = ConstraintStatistics::new(w_a, 0).unwrap();
        let mut h = Mat::<f64>::zeros(w_a, samples);
        for k in 0..samples {
            let e = &data[k * 9..k * 9 + 9];
            let phi_a = Mat::from_fn(w_a, n, |i, j| e[i * n + j] + if i == j { 1.5 } else { 0.0 });
            let u = &data[270 + 3 * k..270 + 3 * k + 3];
            stats.push_sample(phi_a.as_ref(), u, &[]).unwrap();
            let hu = &phi_a * MatRef::from_column_major_slice(u, n, 1);
            h.col_mut(k).copy_from(hu.col(0));
        }
        let a = stats.solve(RankTolerance::Default).unwrap();
        let q_a = stats.q_a_mean().unwrap();
        let b = scaled_svd(h.as_ref(), q_a.as_ref(), RankTolerance::Default).unwrap();
        for (x, y) in a.eigenvalues.iter().zip(&b.eigenvalues) {
            prop_assert!((x - y).abs() < 1e-9 * (1.0 + y.abs()));
        }
        // Smallest eigenvector agrees up to sign when the eigenvalue is simple.
        if a.eigenvalues[1] - a.eigenvalues[0] > 1e-3 {
            let va = a.eigenvectors.col(0);
            let vb = b.eigenvectors.col(0);
            let same = (va - vb).norm_l2().min((va + vb).norm_l2());
            prop_assert!(same < 1e-6 * (1.0 + va.norm_l2()));
        }
    }
}

/// A Q_a that never excites one direction: the direction is dropped and reported, the result
/// is finite, and the remaining eigenpairs are still Q-orthonormal solutions.
#[test]
fn semi_definite_q_a_is_restricted_to_its_range() {
    let q_a = Mat::from_fn(
        3,
        3,
        |i, j| if i == j && i < 2 { 1.0 + i as f64 } else { 0.0 },
    );
    let r = spd(4, &[0.3, -0.7, 0.2, 0.9, -0.1, 0.4, 0.8, -0.5, 0.6], 1e-2);
    let est = constraint_gevp(r.as_ref(), q_a.as_ref(), RankTolerance::Default).unwrap();
    assert_eq!(est.dropped_rank, 1);
    assert_eq!(est.eigenvalues.len(), 2);
    let q = q_full(&q_a, 4);
    let th = &est.eigenvectors;
    assert!(th.col_iter().all(|c| c.iter().all(|x| x.is_finite())));
    let gram = th.transpose() * &q * th;
    assert!(max_abs((&gram - Mat::<f64>::identity(2, 2)).as_ref()) < 1e-10);
    for k in 0..2 {
        let res = &r * th.col(k) - (&q * th.col(k)) * capl_linalg::faer::Scale(est.eigenvalues[k]);
        assert!(res.norm_l2() < 1e-10, "{}", res.norm_l2());
    }
}

/// A known constraint is recovered: actions on the plane n·u = 0 under Φ_A = I.
#[test]
fn recovers_planar_constraint_with_task() {
    // b ≠ 0: n·u = 0.5 - n·x, regressor Φ_b = [x; 1].
    let normal = [0.0, 0.6, 0.8];
    let mut stats = ConstraintStatistics::new(3, 4).unwrap();
    let phi_a = Mat::<f64>::identity(3, 3);
    for k in 0..200 {
        let t = k as f64 * 0.05;
        let x = [t.sin(), (1.3 * t).cos(), 0.5 * (0.7 * t).sin()];
        let nx: f64 = normal.iter().zip(&x).map(|(a, b)| a * b).sum();
        let b = 0.5 - nx;
        // u = tangential part + n b
        let tang = [t.cos(), 0.8 * (0.3 * t).sin(), -0.6 * (0.3 * t).sin()];
        let u: Vec<f64> = (0..3).map(|i| tang[i] + normal[i] * b).collect();
        stats
            .push_sample(phi_a.as_ref(), &u, &[x[0], x[1], x[2], 1.0])
            .unwrap();
    }
    let est = stats.solve(RankTolerance::Default).unwrap();
    // Zero to round-off of the summed statistics (entries of order 1, blocks of 64 samples).
    assert!(est.eigenvalues[0] < 1e-14, "{:?}", est.eigenvalues);
    assert!(est.eigenvalues[1] > 1e-3);
    let w_a = est.w_a_matrix(1);
    let w_b = est.w_b_matrix(1);
    let sign = w_a[(0, 2)].signum();
    let norm = (0..3).map(|j| w_a[(0, j)].powi(2)).sum::<f64>().sqrt();
    for j in 0..3 {
        assert!((sign * w_a[(0, j)] / norm - normal[j]).abs() < 1e-9);
    }
    // b = w_b Φ_b = -n·x + 0.5
    let wb: Vec<f64> = (0..4).map(|j| sign * w_b[(0, j)] / norm).collect();
    assert!((wb[0] + normal[0]).abs() < 1e-8 && (wb[1] + normal[1]).abs() < 1e-8);
    assert!((wb[2] + normal[2]).abs() < 1e-8 && (wb[3] - 0.5).abs() < 1e-8);
}

/// `Â` (`r x n`, orthonormal rows) and `J_s` (`m x n`) from uniform entries, or `None` when
/// the draw is too close to singular for a clear statement.
fn task_stack(r: usize, m: usize, n: usize, e: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
    let mut a: Vec<f64> = e[..r * n].to_vec();
    let mut b = vec![0.0; r];
    let rank = orthonormalise_constraint(&mut a, &mut b, n, TOL).ok()?;
    if rank < r {
        return None;
    }
    let js = e[r * n..(r + m) * n].to_vec();
    // Reject draws whose stacked T is nearly singular (smallest singular value < 1e-3).
    let t = Mat::from_fn(r + m, n, |i, j| {
        if i < r {
            a[i * n + j]
        } else {
            js[(i - r) * n + j]
        }
    });
    let sv = pinv(t.as_ref(), TOL).ok()?.singular_values;
    (sv.iter().copied().fold(f64::INFINITY, f64::min) > 1e-3 * sv[0]).then_some((a, js))
}

proptest! {
    /// Lemma 3 (eq 35 and Appendix C): for square invertible `T = [Â; J_s]`, `[E_b E_s] = T⁻¹`,
    /// i.e. `Â E_b = I`, `Â E_s = 0`, `J_s E_b = 0`, `J_s E_s = I`.
    #[test]
    fn priority_inverse_is_t_inverse_when_square(
        r in 1usize..4, n in 3usize..9,
        e in prop::collection::vec(-1.0f64..1.0, 81),
    ) {
        prop_assume!(r < n);
        let m = n - r;
        let Some((a, js)) = task_stack(r, m, n, &e) else { return Ok(()) };
        let mut inv = PriorityInverse::new(r, m, n);
        inv.compute(&a, r, &js, 0.0).unwrap();
        let (eb, es) = (inv.e_b(), inv.e_s());
        for i in 0..r + m {
            let row = |j: usize| if i < r { a[i * n + j] } else { js[(i - r) * n + j] };
            for c in 0..r + m {
                let col = |j: usize| if c < r { eb[j * r + c] } else { es[j * m + c - r] };
                let v: f64 = (0..n).map(|j| row(j) * col(j)).sum();
                let want = if i == c { 1.0 } else { 0.0 };
                prop_assert!((v - want).abs() < 1e-8, "(T E)[{i},{c}] = {v}");
            }
        }
    }

    /// Tall `T` (more secondary rows than free directions): the primary rows still hold
    /// exactly, `Â E_b = I` and `Â E_s = 0`, so `N E_s = E_s` (Lemma 3's `N π = π`).
    #[test]
    fn priority_inverse_keeps_the_primary_task_when_tall(
        r in 1usize..4, n in 3usize..8, extra in 1usize..3,
        e in prop::collection::vec(-1.0f64..1.0, 100),
    ) {
        prop_assume!(r < n);
        let m = n - r + extra;
        let mut a: Vec<f64> = e[..r * n].to_vec();
        let mut b = vec![0.0; r];
        let rank = orthonormalise_constraint(&mut a, &mut b, n, TOL).unwrap();
        prop_assume!(rank == r);
        let js = e[r * n..(r + m) * n].to_vec();
        let mut inv = PriorityInverse::new(r, m, n);
        inv.compute(&a, r, &js, 0.0).unwrap();
        for k in 0..r {
            for c in 0..r {
                let v: f64 = (0..n).map(|j| a[k * n + j] * inv.e_b()[j * r + c]).sum();
                prop_assert!((v - f64::from(u8::from(k == c))).abs() < 1e-9);
            }
            for c in 0..m {
                let v: f64 = (0..n).map(|j| a[k * n + j] * inv.e_s()[j * m + c]).sum();
                prop_assert!(v.abs() < 1e-9, "Â E_s = {v}");
            }
        }
        // Least squares on the secondary rows: Mᵀ (M E_s - I) = 0 with M = J_s N.
        let mut mm = js.clone();
        for i in 0..m {
            for k in 0..r {
                let c: f64 = (0..n).map(|j| js[i * n + j] * a[k * n + j]).sum();
                for j in 0..n {
                    mm[i * n + j] -= c * a[k * n + j];
                }
            }
        }
        let scale: f64 = mm.iter().map(|v| v * v).sum::<f64>().sqrt();
        for c in 0..m {
            // residual column c: M E_s[:, c] - e_c
            let res: Vec<f64> = (0..m)
                .map(|i| (0..n).map(|j| mm[i * n + j] * inv.e_s()[j * m + c]).sum::<f64>()
                    - f64::from(u8::from(i == c)))
                .collect();
            for j in 0..n {
                let g: f64 = (0..m).map(|i| mm[i * n + j] * res[i]).sum();
                prop_assert!(g.abs() < 1e-8 * (1.0 + scale), "normal equations {g}");
            }
        }
    }
}

#[test]
fn priority_inverse_reports_a_secondary_row_inside_the_primary_task() {
    // Â = e_1ᵀ; J_s = [e_2ᵀ; e_1ᵀ]: the second secondary row lies in the primary task.
    let a = [1.0, 0.0, 0.0];
    let js = [0.0, 1.0, 0.0, 1.0, 0.0, 0.0];
    let mut inv = PriorityInverse::new(1, 2, 3);
    let err = inv.compute(&a, 1, &js, 0.0).unwrap_err();
    assert!(
        matches!(err, capl_linalg::LinalgError::Singular { row: 1, .. }),
        "{err}"
    );
    assert!(inv.e_s().iter().all(|&v| v == 0.0));
    // With damping the same stack is solvable and bounded.
    let pivot = inv.compute(&a, 1, &js, 0.1).unwrap();
    assert!(pivot > 0.0 && inv.e_s().iter().all(|v| v.is_finite() && v.abs() <= 10.0));
    // NaN input is refused.
    let bad = [f64::NAN, 0.0, 0.0];
    assert!(matches!(
        inv.compute(&bad, 1, &js, 0.0),
        Err(capl_linalg::LinalgError::NonFinite { .. })
    ));
}

#[test]
fn damping_schedule_bounds_the_inverse_near_and_at_a_singular_stack() {
    use capl_linalg::DampingSchedule;
    let a = [1.0, 0.0, 0.0];
    let schedule = DampingSchedule::default();
    let mut inv = PriorityInverse::new(1, 2, 3);
    // Well conditioned: no damping, the exact inverse.
    let js_good = [0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    assert_eq!(
        inv.compute_scheduled(&a, 1, &js_good, schedule).unwrap(),
        0.0
    );
    let exact = inv.e_s().to_vec();
    inv.compute(&a, 1, &js_good, 0.0).unwrap();
    assert_eq!(exact, inv.e_s());
    // Exactly singular (second secondary row inside the primary task): λ_max, bounded.
    let js_sing = [0.0, 1.0, 0.0, 1.0, 0.0, 0.0];
    let lambda = inv.compute_scheduled(&a, 1, &js_sing, schedule).unwrap();
    assert_eq!(lambda, schedule.max_damping);
    assert!(inv.e_s().iter().all(|v| v.is_finite()));
    // Nearly singular: the exact inverse is huge, the scheduled one is damped and smaller.
    let eps = 1e-4;
    let js_near = [0.0, 1.0, 0.0, 1.0, 0.0, eps];
    inv.compute(&a, 1, &js_near, 0.0).unwrap();
    let exact_max = inv.e_s().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(exact_max > 1e3, "{exact_max}");
    let lambda = inv.compute_scheduled(&a, 1, &js_near, schedule).unwrap();
    assert!(lambda > 0.0 && lambda <= schedule.max_damping);
    let damped_max = inv.e_s().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(
        damped_max < 1.0 / lambda,
        "{damped_max} vs 1/λ = {}",
        1.0 / lambda
    );
    // The primary task still holds exactly with damping: Â E_s = 0.
    for j in 0..2 {
        assert!(inv.e_s()[j].abs() < 1e-15, "{:?}", inv.e_s());
    }
    // Without damping the singular stack is an error.
    assert!(
        inv.compute_scheduled(&a, 1, &js_sing, DampingSchedule::NONE)
            .is_err()
    );
}
