//! Constraint-learning benchmarks (divan). Run with `cargo bench -p capl-constraint`.
//!
//! Targets (issue "capl-constraint"): full estimation for 12 demonstrations x 2000 samples of a
//! 7-DoF arm with `PlanarSurface` regressors, kinematics included, ≤ 5 ms; statistics
//! accumulation with `Constant` 3-D regressors ≥ 2 M samples/s on one core; window similarity
//! of 24 000 samples (400 / 50) ≤ 100 ms on 2 cores; the 2-D reference protocol (4000 samples,
//! Φ_A = I_2) ≤ 20 µs without b and ≤ 40 µs with b.

#[path = "../tests/support/mod.rs"]
mod support;

use std::sync::OnceLock;

use capl_constraint::{
    Constant, ConstraintModel, EstimationOptions, PlanarSurface, SampleStatistics, Samples,
    WindowOptions, window_similarity,
};
use capl_linalg::faer::Mat;
use divan::{Bencher, black_box};

fn main() {
    divan::main();
}

/// 12 wiping demonstrations of 2000 samples on 12 tables (different start poses), b = 0.
fn demos() -> &'static Vec<support::PlanarDemo> {
    static D: OnceLock<Vec<support::PlanarDemo>> = OnceLock::new();
    D.get_or_init(|| {
        let chain = support::iiwa();
        (0..12)
            .map(|k| {
                let tilt = -0.3 + 0.05 * k as f64;
                support::planar_demo(
                    &chain,
                    support::start_pose(tilt),
                    2000,
                    0.01,
                    2.0,
                    0.0,
                    0.0,
                    1e-3,
                    k as u64,
                )
            })
            .collect()
    })
}

/// The 12 demonstrations as one stream of 24 000 samples.
fn stream() -> &'static (Mat<f64>, Mat<f64>) {
    static S: OnceLock<(Mat<f64>, Mat<f64>)> = OnceLock::new();
    S.get_or_init(|| {
        let d = demos();
        let t: usize = d.iter().map(|x| x.q.ncols()).sum();
        let mut q = Mat::zeros(7, t);
        let mut u = Mat::zeros(7, t);
        let mut c = 0;
        for demo in d {
            for k in 0..demo.q.ncols() {
                for i in 0..7 {
                    q[(i, c)] = demo.q[(i, k)];
                    u[(i, c)] = demo.u[(i, k)];
                }
                c += 1;
            }
        }
        (q, u)
    })
}

/// One constraint per demonstration (as Table 1), all 12 fitted in parallel with
/// `ConstraintModel::fit_each`: kinematics, statistics and the scaled SVD (b = 0) or GEVP
/// (with the task) for every demonstration.
#[divan::bench(args = [false, true])]
fn fit_planar_12x2000(bencher: Bencher<'_, '_>, task: bool) {
    let chain = support::iiwa();
    let samples: Vec<Samples<'_>> = demos().iter().map(|d| d.samples()).collect();
    let reg = if task {
        PlanarSurface::new(chain)
    } else {
        PlanarSurface::without_task(chain)
    };
    bencher.bench_local(|| {
        black_box(
            ConstraintModel::fit_each(&reg, &samples, EstimationOptions::with_constraints(3))
                .unwrap(),
        )
    });
}

const CONSTANT_SAMPLES: usize = 100_000;

/// Statistics accumulation with `Constant` 3-D regressors, one thread (below the parallel
/// chunk size per call, so this measures the single-core loop).
#[divan::bench(counter = divan::counter::ItemsCount::new(CONSTANT_SAMPLES))]
fn statistics_constant_3d(bencher: Bencher<'_, '_>) {
    let x = Mat::from_fn(3, CONSTANT_SAMPLES, |i, t| {
        ((t * 7 + i * 3) as f64 * 0.001).sin()
    });
    let u = Mat::from_fn(3, CONSTANT_SAMPLES, |i, t| {
        ((t * 5 + i * 11) as f64 * 0.002).cos()
    });
    let reg = Constant::new(3);
    bencher.bench_local(|| {
        let mut total = SampleStatistics::new(&reg).unwrap();
        for start in (0..CONSTANT_SAMPLES).step_by(2000) {
            let part = Samples::new(
                x.as_ref().subcols(start, 2000),
                u.as_ref().subcols(start, 2000),
            )
            .unwrap();
            total
                .merge(&SampleStatistics::from_samples(&reg, &part).unwrap())
                .unwrap();
        }
        black_box(total)
    });
}

/// The full §7.2 window analysis of 24 000 samples with planar regressors (b = 0, s = 3):
/// kinematics, block statistics, 473 window fits and the 473 x 473 matrix.
#[divan::bench]
fn window_similarity_24000(bencher: Bencher<'_, '_>) {
    let (q, u) = stream();
    let samples = Samples::new(q.as_ref(), u.as_ref()).unwrap();
    let reg = PlanarSurface::without_task(support::iiwa());
    bencher.bench_local(|| {
        black_box(window_similarity(&reg, &samples, WindowOptions::paper(3)).unwrap())
    });
}

/// The 2-D reference protocol: 4000 samples, Φ_A = I_2, one constraint, without and with a
/// constant task b.
#[divan::bench(args = [false, true])]
fn reference_2d_4000(bencher: Bencher<'_, '_>, task: bool) {
    let x = Mat::from_fn(2, 4000, |i, t| (t as f64 * 0.01 + i as f64).sin());
    let u = Mat::from_fn(2, 4000, |i, t| {
        let s = (t as f64 * 0.013).sin();
        // u on the line [0.6, 0.8]·u = b (b = 0.5 with the task), plus a little noise.
        let dir = [0.8 * s, -0.6 * s];
        let off = if task { [0.3, 0.4] } else { [0.0, 0.0] };
        dir[i] + off[i] + 1e-3 * ((t * 31 + i * 17) as f64).sin()
    });
    let samples = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    bencher.bench_local(|| {
        let reg = if task {
            Constant::with_constant_task(2)
        } else {
            Constant::new(2)
        };
        black_box(
            ConstraintModel::fit(reg, &[samples], EstimationOptions::with_constraints(1)).unwrap(),
        )
    });
}
