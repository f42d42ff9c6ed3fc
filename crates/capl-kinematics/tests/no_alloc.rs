//! Proves that FK, the geometric Jacobian, `J_T` and `Φ_b` allocate nothing after set-up.
use capl_test_support::counting::{self, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

use capl_kinematics::nalgebra::Vector3;
use capl_kinematics::{Matrix6xN, SerialChain};

#[test]
fn evaluations_do_not_allocate() {
    counting::assert_counting();
    let path = format!(
        "{}/../../datasets/robots/kuka_iiwa7_r800.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    let chain = SerialChain::from_urdf_file(path, "iiwa_link_0", "wiping_tool_tip").unwrap();
    let mut data = chain.data();
    let mut elbow = Matrix6xN::zeros(7);
    let offset = Vector3::new(0.0, 0.0, 0.1);
    let mut q = [0.1, -0.4, 0.3, 1.2, -0.2, 0.8, 0.05];
    let before = counting::here();
    let mut acc = 0.0;
    for k in 0..1000 {
        q[k % 7] += 1e-3;
        chain.forward_kinematics(&q, &mut data).unwrap();
        chain.jacobian(&q, &mut data).unwrap();
        chain.tool_features(&q, &mut data).unwrap();
        chain.frame_jacobian(&data, 3, &offset, &mut elbow).unwrap();
        acc += data.tool_jacobian()[(0, 0)] + data.phi_b()[0] + elbow[(0, 0)];
    }
    let after = counting::here();
    assert!(acc.is_finite());
    assert_eq!(
        after - before,
        0,
        "kinematics allocated {} times",
        after - before
    );
}
