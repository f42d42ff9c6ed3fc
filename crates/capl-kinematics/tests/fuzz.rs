//! Fuzzing the URDF loader with mutated real robot models (the shipped KUKAs, the UR5-like arm
//! and the prismatic tracker) damaged by [`capl_test_support::mutate`]: nothing panics, and a
//! chain that loads is a sane one (unit axes, ordered finite-or-open limits, finite forward
//! kinematics at a pose inside the limits). `CAPL_FUZZ_CASES` sets the number of cases.

use capl_kinematics::SerialChain;
use capl_test_support::{fuzz_cases, mutate, workspace_root};
use proptest::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

static LOADED: AtomicUsize = AtomicUsize::new(0);
static REFUSED: AtomicUsize = AtomicUsize::new(0);

const ROBOTS: [(&str, &str, &str); 4] = [
    ("kuka_iiwa7_r800.urdf", "iiwa_link_0", "wiping_tool_tip"),
    ("kuka_lwr4plus.urdf", "lwr_link_0", "wiping_tool_tip"),
    ("ur5_like.urdf", "base_link", "wiping_tool_tip"),
    ("tracker_xyz.urdf", "world", "fingertip"),
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(fuzz_cases(400)))]

    #[test]
    fn mutated_urdfs_never_panic_and_what_loads_is_sane(which in 0usize..4, seed in any::<u64>()) {
        let (file, base, tip) = ROBOTS[which];
        let clean = std::fs::read(workspace_root().join("datasets/robots").join(file)).unwrap();
        let text = String::from_utf8_lossy(&mutate(&clean, seed)).into_owned();
        let Ok(chain) = SerialChain::from_urdf_str(&text, base, tip) else {
            REFUSED.fetch_add(1, Ordering::Relaxed);
            return Ok(());
        };
        LOADED.fetch_add(1, Ordering::Relaxed);
        let mut q = Vec::new();
        for j in chain.joints() {
            let a = j.axis();
            prop_assert!((a.norm() - 1.0).abs() < 1e-9, "axis {a:?}");
            let l = j.limits();
            prop_assert!(l.lower <= l.upper, "limits {l:?}");
            prop_assert!(!l.lower.is_nan() && !l.upper.is_nan() && !l.velocity.is_nan());
            let mid = if l.lower.is_finite() && l.upper.is_finite() { 0.5 * (l.lower + l.upper) } else { 0.0 };
            q.push(mid);
        }
        let mut data = chain.data();
        if chain.forward_kinematics(&q, &mut data).is_ok() {
            let t = data.tool_position();
            prop_assert!(t.iter().all(|x| x.is_finite()), "tool position {t:?}");
        }
    }
}

#[test]
fn the_fuzzer_reaches_both_outcomes() {
    mutated_urdfs_never_panic_and_what_loads_is_sane();
    let (l, r) = (
        LOADED.load(Ordering::Relaxed),
        REFUSED.load(Ordering::Relaxed),
    );
    println!("mutated URDFs: {l} loaded (and were sane), {r} refused");
    assert!(l > 0 && r > 0, "{l} loaded, {r} refused");
}
