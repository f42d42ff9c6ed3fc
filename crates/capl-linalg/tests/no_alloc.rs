//! Proves that the per-sample paths allocate nothing after set-up: the fixed-size projector
//! update and split, and pushing samples into the statistics.
use capl_test_support::counting::{self, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

use capl_linalg::faer::Mat;
use capl_linalg::nalgebra::{SMatrix, SVector};
use capl_linalg::{ConstraintStatistics, NullSpaceProjector};

#[test]
fn per_sample_paths_do_not_allocate() {
    counting::assert_counting();
    let mut projector = NullSpaceProjector::<3, 7>::default();
    let mut stats = ConstraintStatistics::new(9, 10).unwrap();
    let mut phi_a = Mat::<f64>::zeros(9, 7);
    let mut u = [0.0; 7];
    let mut phi_b = [0.0; 10];
    // First sample sizes the scratch.
    stats.push_sample(phi_a.as_ref(), &u, &phi_b).unwrap();
    let (mut ts, mut ns) = (SVector::<f64, 7>::zeros(), SVector::<f64, 7>::zeros());
    let before = counting::here();
    let mut acc = 0.0;
    for k in 0..1000 {
        let t = k as f64 * 0.01;
        let a = SMatrix::<f64, 3, 7>::from_fn(|i, j| (t + (i * 7 + j) as f64).sin());
        projector.update(&a).unwrap();
        let uv = SVector::<f64, 7>::from_fn(|i, _| (t * i as f64).cos());
        projector.split(&uv, &mut ts, &mut ns);
        for j in 0..7 {
            u[j] = uv[j];
            for i in 0..9 {
                phi_a[(i, j)] = (t * (i + j) as f64).sin();
            }
        }
        for (i, p) in phi_b.iter_mut().enumerate() {
            *p = (t + i as f64).cos();
        }
        stats.push_sample(phi_a.as_ref(), &u, &phi_b).unwrap();
        acc += ts[0] + ns[0];
    }
    let after = counting::here();
    assert!(acc.is_finite());
    assert_eq!(
        after - before,
        0,
        "per-sample paths allocated {} times",
        after - before
    );
}
