//! Proves `Controller::step` allocates nothing, for a 25-model locally weighted planar-task
//! policy and a locally weighted linear policy, in every mode.
use capl_test_support::counting::{self, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

use capl_constraint::ReceptiveFields;
use capl_control::{Controller, ControllerConfig, Mode, PrimaryTask};
use capl_kinematics::nalgebra::Vector3;
use capl_kinematics::{SerialChain, Wrench};
use capl_policy::{
    KappaBasis, LinearFeatures, LinearPolicy, LoadedPolicy, LocallyWeightedFeatures,
    PlanarTaskFeatures, PlanarTaskPolicy, PlaneFrame,
};

fn lwr() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/kuka_lwr4plus.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "lwr_link_0", "wiping_tool_tip").unwrap()
}

/// 25 receptive fields around the start pose.
fn fields() -> ReceptiveFields {
    let q0 = [0.0, 0.3, 0.0, 1.6, 0.0, -1.0, 0.0];
    let centres: Vec<Vec<f64>> = (0..25)
        .map(|m| {
            q0.iter()
                .enumerate()
                .map(|(j, v)| v + 0.05 * (((m * 7 + j * 3) % 9) as f64 - 4.0))
                .collect()
        })
        .collect();
    let variances = vec![vec![0.04; 7]; 25];
    ReceptiveFields::new(&centres, &variances).unwrap()
}

fn policies(chain: &SerialChain) -> Vec<LoadedPolicy> {
    let f = PlanarTaskFeatures::new(
        chain.clone(),
        PlaneFrame::default(),
        KappaBasis::Cubic,
        &[0, 6],
    )
    .unwrap()
    .with_fields(fields())
    .unwrap();
    let w: Vec<f64> = (0..f.num_params())
        .map(|i| ((i % 13) as f64 - 6.0) * 1e-3)
        .collect();
    let planar = LoadedPolicy::PlanarTask(PlanarTaskPolicy::from_parameters(f, w).unwrap());
    let lw = LocallyWeightedFeatures::new(LinearFeatures::new(7, 7, true), fields()).unwrap();
    let w: Vec<f64> = (0..25 * 56)
        .map(|i| ((i % 7) as f64 - 3.0) * 1e-3)
        .collect();
    let linear = LoadedPolicy::LocallyWeighted(LinearPolicy::from_parameters(lw, w).unwrap());
    vec![planar, linear]
}

fn reading(f: f64) -> Wrench {
    Wrench::new(Vector3::new(0.0, 0.0, -f), Vector3::new(0.01, -0.01, 0.0))
        .shifted(&Vector3::new(0.0, 0.0, -0.06))
}

#[test]
fn controller_step_does_not_allocate() {
    counting::assert_counting();
    let chain = lwr();
    let q = [0.0, 0.3, 0.0, 1.6, 0.0, -1.0, 0.0];
    for policy in policies(&chain) {
        let mut ctl = Controller::new(
            chain.clone(),
            policy,
            PrimaryTask::Force,
            ControllerConfig::default(),
        )
        .unwrap();
        // Warm up one step per mode, then count.
        ctl.step(&q, &reading(0.0), 1e-3).unwrap();
        let mut count = |f: f64, steps: usize, want: Mode| {
            let before = counting::here();
            let mut mode = Mode::Fault;
            for _ in 0..steps {
                mode = ctl.step(&q, &reading(f), 1e-3).unwrap().mode;
            }
            let n = counting::here() - before;
            assert_eq!(mode, want);
            n
        };
        assert_eq!(count(0.0, 100, Mode::Approach), 0, "approach");
        assert_eq!(count(6.0, 200, Mode::Wipe), 0, "wipe");
        assert_eq!(count(40.0, 100, Mode::Retreat), 0, "retreat");
        assert_eq!(count(0.0, 400, Mode::Stopped), 0, "stopped");
        let before = counting::here();
        let mut bad = q;
        bad[0] = f64::NAN;
        ctl.reset();
        assert_eq!(
            ctl.step(&bad, &reading(6.0), 1e-3).unwrap().mode,
            Mode::Fault
        );
        assert_eq!(counting::here() - before, 0, "fault");
    }
}
