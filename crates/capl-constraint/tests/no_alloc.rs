//! Proves the per-sample paths allocate nothing: accumulating statistics (any number of samples
//! costs the same allocations as one chunk's set-up) and evaluating a learnt model (A, b, Note
//! 1, N, the split and the residual) at new states.
use capl_test_support::counting::{self, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

mod support;

use capl_constraint::{
    Constant, ConstraintModel, EstimationOptions, KMeansOptions, LocallyWeighted, PlanarSurface,
    ReceptiveFields, SampleStatistics,
};

/// Allocations of `f` on every thread (the statistics run in parallel).
fn allocations<T>(f: impl FnOnce() -> T) -> (usize, T) {
    let before = counting::everywhere();
    let out = f();
    (counting::everywhere() - before, out)
}

/// Allocations of `f` on the calling thread (for single-threaded paths).
fn allocations_here<T>(f: impl FnOnce() -> T) -> (usize, T) {
    let before = counting::here();
    let out = f();
    (counting::here() - before, out)
}

#[test]
fn per_sample_paths_do_not_allocate() {
    counting::assert_counting();
    let chain = support::iiwa();
    let demo = support::planar_demo(
        &chain,
        support::start_pose(0.0),
        4000,
        0.01,
        1.5,
        0.0,
        0.0,
        1e-3,
        1,
    );
    let all = demo.samples();
    // Statistics: 100 and 4000 samples (one chunk each) cost the same set-up allocations.
    for reg in [
        PlanarSurface::without_task(chain.clone()),
        PlanarSurface::new(chain.clone()),
    ] {
        // Warm-up: the matrix-product kernel sizes its per-thread packing buffer once.
        SampleStatistics::from_samples(&reg, &all.slice(0, 100)).unwrap();
        let (short, _) =
            allocations(|| SampleStatistics::from_samples(&reg, &all.slice(0, 100)).unwrap());
        let (long, _) = allocations(|| SampleStatistics::from_samples(&reg, &all).unwrap());
        assert_eq!(
            short,
            long,
            "{}: allocations grow with the sample count",
            reg.chain().robot_name()
        );
    }
    let x3 = capl_linalg::faer::Mat::from_fn(3, 4000, |i, t| ((t + 3 * i) as f64 * 0.01).sin());
    let u3 = capl_linalg::faer::Mat::from_fn(3, 4000, |i, t| ((t + 5 * i) as f64 * 0.02).cos());
    let s3 = capl_constraint::Samples::new(x3.as_ref(), u3.as_ref()).unwrap();
    let reg = Constant::with_constant_task(3);
    let (short, _) =
        allocations(|| SampleStatistics::from_samples(&reg, &s3.slice(0, 10)).unwrap());
    let (long, _) = allocations(|| SampleStatistics::from_samples(&reg, &s3).unwrap());
    assert_eq!(short, long, "constant regressor");
    let fields = ReceptiveFields::from_kmeans(x3.as_ref(), 8, KMeansOptions::default()).unwrap();
    let reg = LocallyWeighted::new(Constant::new(3), fields).unwrap();
    let (short, _) =
        allocations(|| SampleStatistics::from_samples(&reg, &s3.slice(0, 10)).unwrap());
    let (long, _) = allocations(|| SampleStatistics::from_samples(&reg, &s3).unwrap());
    assert_eq!(short, long, "locally weighted regressor");

    // Model evaluation at new states: nothing at all after the workspace exists.
    let model = ConstraintModel::fit(
        PlanarSurface::new(chain),
        &[all.slice(0, 1000)],
        EstimationOptions::with_constraints(3),
    )
    .unwrap();
    let mut ws = model.workspace();
    let (mut ts, mut ns, mut np, mut bt, mut task) = (
        vec![0.0; 7],
        vec![0.0; 7],
        vec![0.0; 49],
        vec![0.0; 3],
        vec![0.0; 7],
    );
    let mut q = [0.1, 0.6, -0.2, -1.3, 0.3, 1.1, 0.2];
    let u = [0.1, -0.2, 0.05, 0.3, -0.1, 0.2, 0.4];
    let (count, acc) = allocations_here(|| {
        let mut acc = 0.0;
        for k in 0..1000 {
            q[k % 7] += 1e-3;
            model.evaluate(&mut ws, &q).unwrap();
            ws.split(&u, &mut ts, &mut ns);
            ws.null_space_projector(&mut np);
            ws.b_tilde(&u, &mut bt);
            ws.task_action(&mut task);
            acc += ws.residual_sq(&u) + ts[0] + ns[1] + np[3] + bt[0] + task[2];
        }
        acc
    });
    assert!(acc.is_finite());
    assert_eq!(
        count, 0,
        "model evaluation allocated {count} times in 1000 steps"
    );
}
