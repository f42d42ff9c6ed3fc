//! Proves the per-sample paths allocate nothing: accumulating statistics (any number of samples
//! costs the same allocations as one chunk's set-up) and evaluating a learnt model (A, b, Note
//! 1, N, the split and the residual) at new states.
#![allow(unsafe_code)] // a counting global allocator needs `unsafe impl GlobalAlloc`

mod support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use capl_constraint::{
    Constant, ConstraintModel, EstimationOptions, KMeansOptions, LocallyWeighted, PlanarSurface,
    ReceptiveFields, SampleStatistics,
};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Allocations made by this thread: what a single-threaded hot path is charged with
    /// (the global count also sees the test harness and idle worker threads).
    static HERE: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

fn count_one() {
    ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
    // (`try_with`: a thread being torn down has no counter left; nothing to charge)
    let _ = HERE.try_with(|c| c.set(c.get() + 1));
}

/// Allocations made by the calling thread so far.
fn here() -> usize {
    HERE.with(std::cell::Cell::get)
}

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations of `f` on every thread (the statistics run in parallel).
fn allocations<T>(f: impl FnOnce() -> T) -> (usize, T) {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let out = f();
    (ALLOCATIONS.load(Ordering::SeqCst) - before, out)
}

/// Allocations of `f` on the calling thread (for single-threaded paths).
fn allocations_here<T>(f: impl FnOnce() -> T) -> (usize, T) {
    let before = here();
    let out = f();
    (here() - before, out)
}

#[test]
fn per_sample_paths_do_not_allocate() {
    // The counter itself works: an allocation on this thread is seen.
    let before = here();
    drop(std::hint::black_box(vec![0u8; 16]));
    assert!(here() > before, "the allocation counter counts");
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
