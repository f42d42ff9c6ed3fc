//! Controller benchmarks (divan). Run with `cargo bench -p capl-control`.
//!
//! Target (issue "capl-control"): `step` for the 7-DoF arm with a 25-model policy ≤ 2 µs
//! median (the 1 kHz cycle gives 1000 µs).

use capl_constraint::ReceptiveFields;
use capl_control::{Controller, ControllerConfig, Mode, PrimaryTask};
use capl_kinematics::nalgebra::Vector3;
use capl_kinematics::{SerialChain, Wrench};
use capl_policy::{
    KappaBasis, LinearFeatures, LinearPolicy, LoadedPolicy, LocallyWeightedFeatures,
    PlanarTaskFeatures, PlanarTaskPolicy, PlaneFrame,
};
use divan::{Bencher, black_box};

fn main() {
    divan::main();
}

const Q: [f64; 7] = [0.0, 0.3, 0.0, 1.6, 0.0, -1.0, 0.0];

fn lwr() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/kuka_lwr4plus.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "lwr_link_0", "wiping_tool_tip").unwrap()
}

fn fields() -> ReceptiveFields {
    let centres: Vec<Vec<f64>> = (0..25)
        .map(|m| {
            Q.iter()
                .enumerate()
                .map(|(j, v)| v + 0.05 * (((m * 7 + j * 3) % 9) as f64 - 4.0))
                .collect()
        })
        .collect();
    ReceptiveFields::new(&centres, &vec![vec![0.04; 7]; 25]).unwrap()
}

fn wiping(policy: LoadedPolicy) -> Controller {
    let mut ctl = Controller::new(
        lwr(),
        policy,
        PrimaryTask::Force,
        ControllerConfig::default(),
    )
    .unwrap();
    for _ in 0..20 {
        ctl.step(&Q, &reading(), 1e-3).unwrap();
    }
    assert_eq!(ctl.mode(), Mode::Wipe);
    ctl
}

fn reading() -> Wrench {
    Wrench::new(
        Vector3::new(0.1, -0.2, -6.0),
        Vector3::new(0.01, -0.01, 0.0),
    )
    .shifted(&Vector3::new(0.0, 0.0, -0.06))
}

/// One wipe step: force task, 25-model locally weighted planar-task policy, T_o⁻¹ (eq 43).
#[divan::bench(sample_size = 1000)]
fn step_planar_task_25_models(bencher: Bencher<'_, '_>) {
    let chain = lwr();
    let f = PlanarTaskFeatures::new(chain, PlaneFrame::default(), KappaBasis::Cubic, &[0, 6])
        .unwrap()
        .with_fields(fields())
        .unwrap();
    let w: Vec<f64> = (0..f.num_params())
        .map(|i| ((i % 13) as f64 - 6.0) * 1e-3)
        .collect();
    let mut ctl = wiping(LoadedPolicy::PlanarTask(
        PlanarTaskPolicy::from_parameters(f, w).unwrap(),
    ));
    let w = reading();
    bencher.bench_local(|| black_box(ctl.step(black_box(&Q), &w, 1e-3).unwrap().u[0]));
}

/// One wipe step: force task, 25 locally weighted linear models, u = A_o⁺ b_o + N_o π.
#[divan::bench(sample_size = 1000)]
fn step_locally_weighted_25_models(bencher: Bencher<'_, '_>) {
    let lw = LocallyWeightedFeatures::new(LinearFeatures::new(7, 7, true), fields()).unwrap();
    let w: Vec<f64> = (0..25 * 56)
        .map(|i| ((i % 7) as f64 - 3.0) * 1e-3)
        .collect();
    let mut ctl = wiping(LoadedPolicy::LocallyWeighted(
        LinearPolicy::from_parameters(lw, w).unwrap(),
    ));
    let w = reading();
    bencher.bench_local(|| black_box(ctl.step(black_box(&Q), &w, 1e-3).unwrap().u[0]));
}

/// Parts of a step: the 25 normalised receptive-field weights alone.
#[divan::bench(sample_size = 1000)]
fn part_field_weights_25(bencher: Bencher<'_, '_>) {
    let f = fields();
    let mut out = vec![0.0; 25];
    bencher.bench_local(|| {
        f.normalised_weights(black_box(&Q), &mut out);
        black_box(out[0])
    });
}

/// Parts of a step: FK, geometric Jacobian, J_T and Φ_b of the LWR4+.
#[divan::bench(sample_size = 1000)]
fn part_tool_features(bencher: Bencher<'_, '_>) {
    let chain = lwr();
    let mut d = chain.data();
    bencher.bench_local(|| {
        chain.tool_features(black_box(&Q), &mut d).unwrap();
        black_box(d.tool_position().x)
    });
}
