//! Fuzzing the model-file loader with mutated real model files (a planar-task policy with the
//! circle basis over a constant constraint, as `capl learn` writes for a tracker) damaged by
//! [`capl_test_support::mutate`]: nothing panics, and a model that loads and builds gives
//! finite constraints and actions or a named error. `CAPL_FUZZ_CASES` sets the number of cases.

use std::sync::atomic::{AtomicUsize, Ordering};

use capl_constraint::{Constant, ConstraintModel, EstimationOptions, Samples};
use capl_kinematics::SerialChain;
use capl_linalg::faer::Mat;
use capl_policy::{
    KappaBasis, LearnedPolicy, LoadedPolicy, PlanarTaskFeatures, PlanarTaskPolicy, PlaneFrame,
    PolicySpec, RegressorSpec, RobotInfo, TrainingSummary, constraint_spec,
};
use capl_test_support::{fuzz_cases, mutate, scratch_dir, workspace_root};
use proptest::prelude::*;

static LOADED: AtomicUsize = AtomicUsize::new(0);
static REFUSED: AtomicUsize = AtomicUsize::new(0);

fn tracker() -> SerialChain {
    SerialChain::from_urdf_file(
        workspace_root().join("datasets/robots/tracker_xyz.urdf"),
        "world",
        "fingertip",
    )
    .unwrap()
}

/// The model file's bytes, written by `LearnedPolicy::save`.
fn model_bytes() -> Vec<u8> {
    let chain = tracker();
    let features = PlanarTaskFeatures::new(
        chain.clone(),
        PlaneFrame::new([0.0, 0.0, 1.0]).unwrap(),
        KappaBasis::Circle {
            centre: [0.01, -0.02],
            radius: 0.04,
        },
        &[],
    )
    .unwrap();
    let policy = PlanarTaskPolicy::from_parameters(features, vec![0.07, 1.5]).unwrap();
    let x = Mat::from_fn(3, 6, |i, k| {
        [0.05, 0.02, 0.1][i] + 0.01 * (k * (i + 1)) as f64
    });
    let u = Mat::from_fn(3, 6, |i, k| if i == 2 { 0.0 } else { 0.1 + (i + k) as f64 });
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let constraint = ConstraintModel::fit(
        Constant::new(3),
        &[s],
        EstimationOptions::with_constraints(1),
    )
    .unwrap();
    let file = LearnedPolicy::new(
        RobotInfo::from_chain(
            &chain,
            workspace_root().join("datasets/robots/tracker_xyz.urdf"),
        )
        .unwrap(),
        constraint_spec(&constraint, RegressorSpec::Constant { n: 3, task: false }),
        PolicySpec::planar_task(&policy),
        TrainingSummary::default(),
    );
    let path = scratch_dir("fuzz-model").join("clean.json");
    file.save(&path).unwrap();
    std::fs::read(&path).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(fuzz_cases(300)))]

    #[test]
    fn mutated_model_files_never_panic_and_what_loads_is_finite(seed in any::<u64>()) {
        let clean = model_bytes();
        let chain = tracker();
        let path = scratch_dir("fuzz-model").join(format!("{seed}.json"));
        std::fs::write(&path, mutate(&clean, seed)).unwrap();
        let loaded = LearnedPolicy::load(&path);
        let _ = std::fs::remove_file(&path);
        let Ok(model) = loaded else {
            REFUSED.fetch_add(1, Ordering::Relaxed);
            return Ok(());
        };
        LOADED.fetch_add(1, Ordering::Relaxed);
        let _ = model.check_robot(&chain, None);
        let q = [0.05, 0.02, 0.1];
        if let Ok(c) = model.constraint_model(&chain) {
            let mut ws = c.workspace();
            if c.evaluate(&mut ws, &q).is_ok() {
                let mut n = vec![0.0; 9];
                ws.null_space_projector(&mut n);
                prop_assert!(n.iter().all(|v| v.is_finite()), "N = {n:?}");
            }
        }
        if let Ok(LoadedPolicy::PlanarTask(p)) = model.policy(&chain) {
            let mut ws = p.features().workspace();
            let mut out = [0.0; 2];
            if p.secondary(&mut ws, &q, &mut out).is_ok() {
                prop_assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
            }
        }
    }
}

#[test]
fn the_fuzzer_reaches_both_outcomes() {
    mutated_model_files_never_panic_and_what_loads_is_finite();
    let (l, r) = (
        LOADED.load(Ordering::Relaxed),
        REFUSED.load(Ordering::Relaxed),
    );
    println!("mutated model files: {l} loaded, {r} refused");
    assert!(l > 0 && r > 0, "{l} loaded, {r} refused");
}
