//! Proves that FK, the geometric Jacobian, `J_T` and `Φ_b` allocate nothing after set-up.
#![allow(unsafe_code)] // a counting global allocator needs `unsafe impl GlobalAlloc`

use std::alloc::{GlobalAlloc, Layout, System};

use capl_kinematics::nalgebra::Vector3;
use capl_kinematics::{Matrix6xN, SerialChain};

struct Counting;

thread_local! {
    /// Allocations made by this thread: what a single-threaded hot path is charged with
    /// (a global count would also see the test harness and idle worker threads).
    static HERE: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

fn count_one() {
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

#[test]
fn evaluations_do_not_allocate() {
    // The counter itself works: an allocation on this thread is seen.
    let before = here();
    drop(std::hint::black_box(vec![0u8; 16]));
    assert!(here() > before, "the allocation counter counts");
    let path = format!(
        "{}/../../datasets/robots/kuka_iiwa7_r800.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    let chain = SerialChain::from_urdf_file(path, "iiwa_link_0", "wiping_tool_tip").unwrap();
    let mut data = chain.data();
    let mut elbow = Matrix6xN::zeros(7);
    let offset = Vector3::new(0.0, 0.0, 0.1);
    let mut q = [0.1, -0.4, 0.3, 1.2, -0.2, 0.8, 0.05];
    let before = here();
    let mut acc = 0.0;
    for k in 0..1000 {
        q[k % 7] += 1e-3;
        chain.forward_kinematics(&q, &mut data).unwrap();
        chain.jacobian(&q, &mut data).unwrap();
        chain.tool_features(&q, &mut data).unwrap();
        chain.frame_jacobian(&data, 3, &offset, &mut elbow).unwrap();
        acc += data.tool_jacobian()[(0, 0)] + data.phi_b()[0] + elbow[(0, 0)];
    }
    let after = here();
    assert!(acc.is_finite());
    assert_eq!(
        after - before,
        0,
        "kinematics allocated {} times",
        after - before
    );
}
