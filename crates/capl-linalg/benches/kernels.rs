//! Kernel benchmarks (divan). Run with `cargo bench -p capl-linalg`.
//!
//! Targets (issue "capl-linalg"): constraint GEVP at d = 19 ≤ 30 µs; N = I - A⁺A for a 3x7 A
//! allocation-free ≤ 0.5 µs; statistics accumulation ≥ 20 M samples/s at d = 3.

use capl_linalg::faer::Mat;
use capl_linalg::nalgebra::SMatrix;
use capl_linalg::{ConstraintStatistics, NullSpaceProjector, RankTolerance, constraint_gevp};
use divan::{Bencher, black_box};

fn main() {
    divan::main();
}

/// Deterministic pseudo-random numbers in [-1, 1).
fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// A realistic pencil: statistics of `samples` random samples with w_A rows of Φ_A (n = 7) and
/// w_b entries of Φ_b.
fn pencil(w_a: usize, w_b: usize) -> (Mat<f64>, Mat<f64>) {
    let mut seed = 7;
    let mut stats = ConstraintStatistics::new(w_a, w_b).unwrap();
    let n = 7;
    for _ in 0..2000 {
        let phi_a = Mat::from_fn(w_a, n, |_, _| lcg(&mut seed));
        let u: Vec<f64> = (0..n).map(|_| lcg(&mut seed)).collect();
        let phi_b: Vec<f64> = (0..w_b).map(|_| lcg(&mut seed)).collect();
        stats.push_sample(phi_a.as_ref(), &u, &phi_b).unwrap();
    }
    (stats.r_mean().unwrap(), stats.q_a_mean().unwrap())
}

/// d = w_A + w_b: 19 is the 7-DoF planar task with b (eqs 29-30: 9 + 10), 60 a large
/// locally weighted constraint.
#[divan::bench(args = [(9, 10), (30, 30)])]
fn constraint_gevp_d(bencher: Bencher<'_, '_>, (w_a, w_b): (usize, usize)) {
    let (r, q_a) = pencil(w_a, w_b);
    bencher.bench_local(|| {
        constraint_gevp(
            black_box(r.as_ref()),
            black_box(q_a.as_ref()),
            RankTolerance::Default,
        )
        .unwrap()
    });
}

/// N = I - A⁺A for a 3x7 A, allocation-free workspace.
#[divan::bench(sample_size = 1000)]
fn null_space_projector_3x7(bencher: Bencher<'_, '_>) {
    let mut seed = 3;
    let a = SMatrix::<f64, 3, 7>::from_fn(|_, _| lcg(&mut seed));
    let mut p = NullSpaceProjector::<3, 7>::default();
    bencher.bench_local(|| {
        p.update(black_box(&a)).unwrap();
        black_box(p.projector()[(0, 0)])
    });
}

const SAMPLES: usize = 100_000;

/// Accumulating 10⁵ samples with d = 3 (Φ_A 3x3, w_b = 0: the §6.1 particle): divide the
/// median by 10⁵ for the per-sample cost (divan prints the throughput in items/s).
#[divan::bench(counter = divan::counter::ItemsCount::new(SAMPLES))]
fn statistics_accumulation_d3(bencher: Bencher<'_, '_>) {
    let mut seed = 11;
    let data: Vec<[f64; 3]> = (0..SAMPLES)
        .map(|_| [lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)])
        .collect();
    let phi_a = Mat::<f64>::identity(3, 3);
    bencher.bench_local(|| {
        let mut stats = ConstraintStatistics::new(3, 0).unwrap();
        for u in &data {
            stats.push_sample(phi_a.as_ref(), u, &[]).unwrap();
        }
        black_box(stats.samples())
    });
}

/// Accumulating precomputed columns h of H (d = 3) with a fixed Φ_A: the inner loop alone.
#[divan::bench(counter = divan::counter::ItemsCount::new(SAMPLES))]
fn statistics_push_h_d3(bencher: Bencher<'_, '_>) {
    let mut seed = 13;
    let data: Vec<[f64; 3]> = (0..SAMPLES)
        .map(|_| [lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)])
        .collect();
    let phi_a = Mat::<f64>::identity(3, 3);
    bencher.bench_local(|| {
        let mut stats = ConstraintStatistics::new(3, 0).unwrap();
        for h in &data {
            stats.push(h, phi_a.as_ref()).unwrap();
        }
        black_box(stats.samples())
    });
}

/// One sample of the 7-DoF planar task with a task term (Φ_A = J_T 9x7, Φ_b 10 entries,
/// d = 19): the per-sample statistics cost inside `capl-constraint`'s planar estimation.
#[divan::bench(counter = divan::counter::ItemsCount::new(10_000usize))]
fn statistics_planar_9x7_task(bencher: Bencher<'_, '_>) {
    let mut seed = 17;
    let phis: Vec<Mat<f64>> = (0..16)
        .map(|_| Mat::from_fn(9, 7, |_, _| lcg(&mut seed)))
        .collect();
    let us: Vec<[f64; 7]> = (0..16)
        .map(|_| std::array::from_fn(|_| lcg(&mut seed)))
        .collect();
    let phi_b: Vec<f64> = (0..10).map(|_| lcg(&mut seed)).collect();
    bencher.bench_local(|| {
        let mut stats = ConstraintStatistics::new(9, 10).unwrap();
        for k in 0..10_000 {
            stats
                .push_sample(phis[k % 16].as_ref(), &us[k % 16], &phi_b)
                .unwrap();
        }
        black_box(stats.samples())
    });
}

/// 1000 `exp` calls after a faer product (16 x 512 x 50, the policy Gram's block) that leaves
/// the upper SIMD state dirty, without and with [`clear_upper_simd_state`] in between: the
/// penalty that `capl_linalg::clear_upper_simd_state` exists for.
#[divan::bench(args = [false, true])]
fn exp_after_faer_product(bencher: Bencher<'_, '_>, clear: bool) {
    use capl_linalg::clear_upper_simd_state;
    use capl_linalg::faer::linalg::matmul::matmul;
    use capl_linalg::faer::{Accum, Par};
    let mut seed = 3;
    let a = Mat::from_fn(16, 512, |_, _| lcg(&mut seed));
    let b = Mat::from_fn(512, 50, |_, _| lcg(&mut seed));
    let mut c = Mat::<f64>::zeros(16, 50);
    let x: Vec<f64> = (0..1000).map(|_| lcg(&mut seed)).collect();
    bencher.bench_local(|| {
        matmul(
            c.as_mut(),
            Accum::Replace,
            a.as_ref(),
            b.as_ref(),
            1.0,
            Par::Seq,
        );
        if clear {
            clear_upper_simd_state();
        }
        black_box(x.iter().map(|v| v.exp()).sum::<f64>())
    });
}
