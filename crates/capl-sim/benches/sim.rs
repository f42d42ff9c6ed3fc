//! Simulation benchmarks (divan). Run with `cargo bench -p capl-sim`.
//!
//! Target (issue "capl-sim"): one simulated second of the 1 kHz loop (kinematics + sponge
//! contact + sensor) for the LWR4+ ≤ 2 ms.

use capl_kinematics::SerialChain;
use capl_sim::{
    CurvedPanel, FtSensor, KinematicRobot, LWR_Q0, Plane, SensorParams, Sponge, SpongeParams,
    Surface, World,
};
use divan::{Bencher, black_box};

fn main() {
    divan::main();
}

fn world(curved: bool) -> World {
    let path = format!(
        "{}/../../datasets/robots/kuka_lwr4plus.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    let chain = SerialChain::from_urdf_file(path, "lwr_link_0", "wiping_tool_tip").unwrap();
    let robot = KinematicRobot::new(chain, &LWR_Q0).unwrap();
    let p = *robot.data().tool_position();
    let z = robot.data().z_t();
    // The surface 2 mm above the tool point: the sponge is pressed throughout.
    let origin = p - z * 0.002;
    let surface: Box<dyn Surface> = if curved {
        Box::new(CurvedPanel::new(origin.into(), (-z).into(), [0.0, 1.0, 0.0], 0.35, 0.6).unwrap())
    } else {
        Box::new(Plane::new(origin.into(), (-z).into()).unwrap())
    };
    World::new(
        robot,
        surface,
        Sponge::new(SpongeParams::default()).unwrap(),
        FtSensor::new(SensorParams::default(), 1).unwrap(),
    )
}

fn one_second(bencher: Bencher<'_, '_>, curved: bool) {
    let u = [0.02, -0.01, 0.015, 0.0, 0.01, -0.02, 0.03];
    bencher
        .with_inputs(|| world(curved))
        .bench_local_values(|mut w| {
            for _ in 0..1000 {
                w.step(black_box(&u), 1e-3).unwrap();
            }
            black_box(w.reading().force.z)
        });
}

/// 1000 steps at 1 kHz against a plane.
#[divan::bench]
fn lwr4_one_simulated_second_plane(bencher: Bencher<'_, '_>) {
    one_second(bencher, false);
}

/// 1000 steps at 1 kHz against the curved panel (Newton foot points per sponge point).
#[divan::bench]
fn lwr4_one_simulated_second_curved_panel(bencher: Bencher<'_, '_>) {
    one_second(bencher, true);
}
