//! Policy benchmarks (divan). Run with `cargo bench -p capl-policy`.
//!
//! Targets (issue "capl-policy"): fit 25 locally weighted models on 12 x 2000 samples of a
//! 7-DoF arm ≤ 50 ms on 2 cores; the 2-D reference protocol (4000 samples, 16 fields, global
//! fit) ≤ 0.5 ms — timed with the protocol's RBF regressors and, larger, with 16 locally
//! weighted linear models; evaluate a 25-model policy ≤ 1 µs without allocation.

use capl_constraint::{KMeansOptions, ReceptiveFields, Samples};
use capl_linalg::faer::Mat;
use capl_policy::{
    FitOptions, LinearFeatures, LinearPolicy, LocallyWeightedFeatures, ProjectedSamples,
    RbfFeatures,
};
use divan::{Bencher, black_box};

fn main() {
    divan::main();
}

/// A deterministic pseudo-random number in [-1, 1).
fn hash(i: usize) -> f64 {
    let mut x = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    x ^= x >> 29;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 32;
    (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// `demos` demonstrations of `t` samples in `n` dimensions: smooth joint trajectories, each
/// under its own random `s`-row constraint, actions `u = N π(x)` for a linear `π`.
fn data(demos: usize, t: usize, n: usize, s: usize) -> (Vec<ProjectedSamples>, Mat<f64>) {
    let mut out = Vec::new();
    let mut all = Mat::zeros(n, demos * t);
    for d in 0..demos {
        // Orthonormal constraint rows by Gram-Schmidt of random vectors.
        let mut rows: Vec<Vec<f64>> = Vec::new();
        for r in 0..s {
            let mut v: Vec<f64> = (0..n).map(|j| hash(1000 * d + 10 * r + j)).collect();
            for q in &rows {
                let c: f64 = v.iter().zip(q).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(q).for_each(|(a, b)| *a -= c * b);
            }
            let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
            v.iter_mut().for_each(|a| *a /= norm);
            rows.push(v);
        }
        let np: Vec<f64> = (0..n * n)
            .map(|k| {
                let (i, j) = (k / n, k % n);
                f64::from(u8::from(i == j)) - rows.iter().map(|q| q[i] * q[j]).sum::<f64>()
            })
            .collect();
        let x = Mat::from_fn(n, t, |i, k| {
            let tt = k as f64 * 0.01;
            0.5 * (tt * (0.3 + 0.1 * i as f64) + d as f64 + i as f64).sin()
        });
        let u = Mat::from_fn(n, t, |i, k| {
            let pi: Vec<f64> = (0..n)
                .map(|j| -0.5 * x[(j, k)] + 0.1 * (j as f64))
                .collect();
            (0..n).map(|j| np[i * n + j] * pi[j]).sum()
        });
        for k in 0..t {
            for i in 0..n {
                all[(i, d * t + k)] = x[(i, k)];
            }
        }
        let samples = Samples::new(x.as_ref(), u.as_ref()).unwrap();
        let nproj: Vec<f64> = (0..t).flat_map(|_| np.iter().copied()).collect();
        out.push(ProjectedSamples::with_projectors(&samples, nproj).unwrap());
    }
    (out, all)
}

/// 25 locally weighted linear models (`[qᵀ 1]` per joint, 56 parameters each), local fit, on
/// 12 x 2000 samples of a 7-DoF arm under 3-row constraints.
#[divan::bench(sample_count = 10)]
fn fit_local_25_models_7dof_12x2000(bencher: Bencher<'_, '_>) {
    let (data, all) = data(12, 2000, 7, 3);
    let fields = ReceptiveFields::from_kmeans(all.as_ref(), 25, KMeansOptions::default()).unwrap();
    let features = LocallyWeightedFeatures::new(LinearFeatures::new(7, 7, true), fields).unwrap();
    bencher.bench_local(|| {
        LinearPolicy::fit_local(features.clone(), black_box(&data), FitOptions::default()).unwrap()
    });
}

/// The 2-D reference protocol's size with locally weighted linear models: 4000 samples, 16
/// k-means fields, `[xᵀ 1]` per action component (96 parameters), global fit.
#[divan::bench(sample_count = 20)]
fn fit_global_2d_reference_16_fields(bencher: Bencher<'_, '_>) {
    let (data, all) = data(4, 1000, 2, 1);
    let fields = ReceptiveFields::from_kmeans(all.as_ref(), 16, KMeansOptions::default()).unwrap();
    let features = LocallyWeightedFeatures::new(LinearFeatures::new(2, 2, true), fields).unwrap();
    bencher.bench_local(|| {
        LinearPolicy::fit(features.clone(), black_box(&data), FitOptions::default()).unwrap()
    });
}

/// The 2-D reference protocol with the comparison's own regressors (`cargo xtask compare`):
/// `kron(φᵀ, I₂)`, `φ` the normalised weights of 16 fields on the grid `{±0.25, ±0.75}²` with
/// unit variance (32 parameters), 4000 samples, global fit. The states here stay within
/// `[-0.5, 0.5]²` under only four constraints, where the 16 wide fields are nearly collinear:
/// the normal equations fail the Cholesky conditioning test and take the SVD (its
/// `bidiag_in_place` and `qr_algorithm` show in a profile), so this is the slow path. The
/// protocol's own data takes Cholesky: `cargo bench -p capl-baselines --bench compare -- capl_policy`
/// times that case, the target.
#[divan::bench(sample_count = 50)]
fn fit_global_2d_protocol_rbf_16_fields(bencher: Bencher<'_, '_>) {
    let (data, _) = data(4, 1000, 2, 1);
    let grid = [-0.75, -0.25, 0.25, 0.75];
    let centres: Vec<Vec<f64>> = (0..16).map(|k| vec![grid[k % 4], grid[k / 4]]).collect();
    let fields = ReceptiveFields::new(&centres, &vec![vec![1.0, 1.0]; 16]).unwrap();
    let features = RbfFeatures::new(fields, 2);
    bencher.bench_local(|| {
        LinearPolicy::fit(features.clone(), black_box(&data), FitOptions::default()).unwrap()
    });
}

/// Evaluate a 25-model policy on the 7-DoF arm (allocation-free path).
#[divan::bench(sample_size = 1000)]
fn evaluate_25_models_7dof(bencher: Bencher<'_, '_>) {
    let (data, all) = data(2, 500, 7, 3);
    let fields = ReceptiveFields::from_kmeans(all.as_ref(), 25, KMeansOptions::default()).unwrap();
    let features = LocallyWeightedFeatures::new(LinearFeatures::new(7, 7, true), fields).unwrap();
    let policy = LinearPolicy::fit_local(features, &data, FitOptions::default()).unwrap();
    let mut ws = policy.workspace();
    let x = [0.1, -0.2, 0.3, 0.0, 0.2, -0.1, 0.05];
    let mut out = [0.0; 7];
    bencher.bench_local(|| {
        policy.evaluate(&mut ws, black_box(&x), &mut out).unwrap();
        black_box(out[0])
    });
}
