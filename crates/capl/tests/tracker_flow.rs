//! A fingertip tracker's recording (capl-sim's `FingertipTracker`: irregular stamps, drifting
//! circles, a hand off the surface, mirror-image stretches, spikes and dropouts) through the
//! user's path: ROS 2 recording, import with glitch detection, one constraint learnt on the
//! three-prismatic-joint chain of `datasets/robots/tracker_xyz.urdf`. On several seeds and at
//! 50 Hz and 1 kHz.

use capl::constraint::RobustLoss;
use capl::dataset::{GlitchOptions, OutlierPolicy};
use capl::dataset::{RecordingTopics, Ros2Import, import_ros2, write_ros2_recording};
use capl::kinematics::SerialChain;
use capl::pipeline::{self, DemoMats, LearnConfig};
use capl::policy::RobotInfo;
use capl::sim::{FingertipTracker, Plane};

fn chain() -> (SerialChain, RobotInfo) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../datasets/robots/tracker_xyz.urdf"
    );
    let chain = SerialChain::from_urdf_file(path, "world", "fingertip").unwrap();
    let info = RobotInfo::from_chain(&chain, path).unwrap();
    (chain, info)
}

/// Angle (deg) between the first three entries of a learnt `w_A` row (the constraint's normal
/// for the tracker chain) and the unit normal `n`, either sign.
fn normal_error(w: &[f64], n: [f64; 3]) -> f64 {
    let l = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    ((w[0] * n[0] + w[1] * n[1] + w[2] * n[2]) / l)
        .abs()
        .min(1.0)
        .acos()
        .to_degrees()
}

#[test]
fn glitches_are_found_and_the_table_normal_is_learnt() {
    let (chain, info) = chain();
    let dir = std::env::temp_dir().join(format!("capl-tracker-flow-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (seed, rate, seconds) in [(1u64, 50.0, 60.0), (2, 50.0, 60.0), (3, 1000.0, 20.0)] {
        let tilt = [
            0.3 * ((seed as f64) * 1.7).sin(),
            0.3 * ((seed as f64) * 2.3).cos(),
        ];
        let normal = [tilt[0], tilt[1], 1.0];
        let norm = (1.0 + tilt[0] * tilt[0] + tilt[1] * tilt[1]).sqrt();
        let n = normal.map(|v| v / norm);
        let table = Plane::new([0.1, 0.0, 0.2], normal).unwrap();
        let ds = FingertipTracker {
            seed,
            rate_hz: rate,
            seconds,
            ..FingertipTracker::new(table, [0.1, 0.0, 0.2], normal)
        }
        .generate()
        .unwrap();
        let truth: Vec<usize> = ds.demonstrations[0].annotations()[0].truth["glitch_samples"]
            .iter()
            .map(|&k| k as usize)
            .collect();
        let path = dir.join(format!("tracker-{seed}.mcap"));
        write_ros2_recording(&path, &ds.demonstrations[0], &RecordingTopics::default()).unwrap();
        let opts = Ros2Import {
            joint_names: Some(vec!["x".into(), "y".into(), "z".into()]),
            glitches: GlitchOptions {
                policy: OutlierPolicy::Drop,
                speed_limits: Some(chain.limits().map(|l| l.velocity).collect()),
                ..GlitchOptions::default()
            },
            ..Ros2Import::default()
        };
        let (demo, report) = import_ros2(&path, &opts).unwrap();
        let total = ds.demonstrations[0].len();
        let flagged: Vec<usize> = report
            .glitches
            .ranges
            .iter()
            .flat_map(|r| r.first..=r.last)
            .collect();
        let found = truth.iter().filter(|k| flagged.contains(k)).count();
        eprintln!(
            "truth {:?}\nranges {:?}",
            &truth,
            report
                .glitches
                .ranges
                .iter()
                .map(|r| (r.first, r.last))
                .collect::<Vec<_>>()
        );
        let false_flags = flagged.iter().filter(|k| !truth.contains(k)).count();
        assert!(
            found as f64 >= 0.95 * truth.len() as f64,
            "seed {seed}: {found} of {} glitched samples found",
            truth.len()
        );
        assert!(
            (false_flags as f64) <= 0.01 * total as f64,
            "seed {seed}: {false_flags} clean samples of {total} flagged"
        );
        assert_eq!(demo.len(), total - flagged.len());
        // The table's normal from one constraint, within 2°.
        let cfg = LearnConfig {
            constraints: Some(1),
            ..LearnConfig::default()
        };
        let learned =
            pipeline::learn(&info, &chain, &[DemoMats::of(&demo).unwrap()], &cfg).unwrap();
        let angle = normal_error(&learned.model.constraint.w_a[0], n);
        assert!(angle < 2.0, "seed {seed}: normal off by {angle}°");
        // Without dropping, the same recording's glitches tilt it further.
        let kept = Ros2Import {
            glitches: GlitchOptions {
                policy: OutlierPolicy::Keep,
                ..opts.glitches.clone()
            },
            ..opts.clone()
        };
        let (raw, _) = import_ros2(&path, &kept).unwrap();
        let learned = pipeline::learn(&info, &chain, &[DemoMats::of(&raw).unwrap()], &cfg).unwrap();
        let raw_angle = normal_error(&learned.model.constraint.w_a[0], n);
        assert!(
            raw_angle > 10.0 && raw_angle > angle,
            "seed {seed}: kept glitches {raw_angle}° vs dropped {angle}°"
        );
        // Robust estimation on the glitched samples recovers the normal too.
        let robust = LearnConfig {
            robust: Some(RobustLoss::Tukey),
            ..cfg.clone()
        };
        let learned =
            pipeline::learn(&info, &chain, &[DemoMats::of(&raw).unwrap()], &robust).unwrap();
        let robust_angle = normal_error(&learned.model.constraint.w_a[0], n);
        println!(
            "seed {seed}: dropped {angle:.2}°, kept {raw_angle:.2}°, kept + robust {robust_angle:.2}°"
        );
        assert!(
            robust_angle < 2.0,
            "seed {seed}: robust {robust_angle}° (kept {raw_angle}°)"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
