//! Kinematics benchmarks (divan). Run with `cargo bench -p capl-kinematics`.
//!
//! Target: FK + J_T + Φ_b for the iiwa7 in one call ≤ 200 ns median.
//!
//! The single-call benches fix 1000 calls per timed sample, so the timer's own overhead does
//! not dominate a sub-microsecond call (`docs/benchmarks.md`).

use capl_kinematics::SerialChain;
use divan::{Bencher, black_box};

fn main() {
    divan::main();
}

fn iiwa() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/kuka_iiwa7_r800.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "iiwa_link_0", "wiping_tool_tip").unwrap()
}

const Q: [f64; 7] = [0.1, -0.4, 0.3, 1.2, -0.2, 0.8, 0.05];

/// Forward kinematics alone (all link frames and the tool pose).
#[divan::bench(sample_size = 1000)]
fn iiwa7_forward_kinematics(bencher: Bencher<'_, '_>) {
    let chain = iiwa();
    let mut data = chain.data();
    bencher.bench_local(|| {
        chain.forward_kinematics(black_box(&Q), &mut data).unwrap();
        black_box(data.tool_position().x)
    });
}

/// FK + the 6x7 world-aligned geometric Jacobian.
#[divan::bench(sample_size = 1000)]
fn iiwa7_fk_geometric_jacobian(bencher: Bencher<'_, '_>) {
    let chain = iiwa();
    let mut data = chain.data();
    bencher.bench_local(|| {
        chain.jacobian(black_box(&Q), &mut data).unwrap();
        black_box(data.jacobian()[(0, 0)])
    });
}

/// FK + geometric Jacobian + J_T (eq 29) + Φ_b (eq 30) in one call.
#[divan::bench(sample_size = 1000)]
fn iiwa7_tool_features(bencher: Bencher<'_, '_>) {
    let chain = iiwa();
    let mut data = chain.data();
    bencher.bench_local(|| {
        chain.tool_features(black_box(&Q), &mut data).unwrap();
        black_box(data.tool_jacobian()[(0, 0)] + data.phi_b()[0])
    });
}

/// FK + J + J_T + Φ_b along a 1024-sample joint trajectory (a different `q` every call, as in
/// the constraint statistics' per-sample loop); divan reports the time per sample.
#[divan::bench(counter = divan::counter::ItemsCount::new(TRAJECTORY))]
fn iiwa7_tool_features_trajectory(bencher: Bencher<'_, '_>) {
    let chain = iiwa();
    let mut data = chain.data();
    let qs: Vec<[f64; 7]> = (0..TRAJECTORY)
        .map(|k| {
            let t = k as f64 * 0.01;
            std::array::from_fn(|i| Q[i] + 0.3 * (t * (1.0 + 0.2 * i as f64)).sin())
        })
        .collect();
    bencher.bench_local(|| {
        let mut acc = 0.0;
        for q in &qs {
            chain.tool_features(black_box(q), &mut data).unwrap();
            acc += data.tool_jacobian()[(0, 0)] + data.phi_b()[0];
        }
        black_box(acc)
    });
}

const TRAJECTORY: usize = 1024;
