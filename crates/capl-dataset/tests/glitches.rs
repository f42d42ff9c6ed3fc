//! Glitches of a tracker recording found at import: a stretch where the tracked point jumps
//! to its mirror image and back, and single-sample spikes far above the chain's speed limit.
//! Dropped by default (and every kept sample is the clean recording's), kept or refused on
//! request; at 50 Hz with irregular stamps and at 1 kHz, on several seeds.

use std::path::PathBuf;

use capl_dataset::{
    DatasetError, Demonstration, Differentiator, GlitchKind, GlitchOptions, OutlierPolicy,
    RecordingTopics, Ros2Import, VelocityChoice, VelocitySource, import_ros2, write_ros2_recording,
};
use capl_test_support::Rng;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-glitch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A fingertip drawing 4 cm circles around (0.3, 0.1, 0.2) m: stamps, positions (10 µm
/// noise), measured velocities (2 mm/s noise) and the true velocities.
fn clean(rate_hz: f64, seconds: f64, rng: &mut Rng) -> (Vec<u64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut t, mut st, mut q, mut v, mut vt) =
        (0.0, Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let jitter = if rate_hz < 100.0 { 0.2 } else { 0.0 };
    while t < seconds {
        let (s, c) = (1.6 * t).sin_cos();
        let p = [
            0.3 + 0.04 * c,
            0.1 + 0.04 * s,
            0.2 + 0.002 * (0.5 * t).sin(),
        ];
        let d = [-0.064 * s, 0.064 * c, 0.001 * (0.5 * t).cos()];
        for j in 0..3 {
            q.push(p[j] + 1e-5 * rng.symmetric());
            v.push(d[j] + 2e-3 * rng.symmetric());
            vt.push(d[j]);
        }
        st.push((t * 1e9).round() as u64);
        t += (1.0 + jitter * rng.symmetric()) / rate_hz;
    }
    (st, q, v, vt)
}

fn demo(st: &[u64], q: &[f64], v: &[f64]) -> Demonstration {
    Demonstration::new(
        "tracker",
        vec!["x".into(), "y".into(), "z".into()],
        st.to_vec(),
        q.to_vec(),
        v.to_vec(),
        VelocitySource::Measured,
    )
    .unwrap()
}

fn opts(policy: OutlierPolicy, velocity: VelocityChoice) -> Ros2Import {
    Ros2Import {
        joint_names: Some(vec!["x".into(), "y".into(), "z".into()]),
        velocity,
        glitches: GlitchOptions {
            policy,
            speed_limits: Some(vec![5.0; 3]),
            ..GlitchOptions::default()
        },
        ..Ros2Import::default()
    }
}

#[test]
fn mirror_stretches_and_spikes_are_found_dropped_kept_or_refused() {
    for (seed, rate) in [(1u64, 50.0), (99, 50.0), (7, 1000.0)] {
        let mut rng = Rng::seeded(seed);
        let (st, q0, v0, v_true) = clean(rate, 20.0, &mut rng);
        let t = st.len();
        let (mut q, mut v) = (q0.clone(), v0.clone());
        // A 50-sample stretch mirrored through the y = 0 plane (y -> -y), from a seed-drawn
        // start, and two spikes of 28 m/s on x.
        let m0 = t / 4 + (rng.symmetric().abs() * (t / 8) as f64) as usize;
        let stretch = m0..m0 + 50;
        for k in stretch.clone() {
            q[3 * k + 1] = -q[3 * k + 1];
            v[3 * k + 1] = -v[3 * k + 1];
        }
        let spikes = [t / 2 + 3, 3 * t / 4 + 11];
        for &k in &spikes {
            q[3 * k] += 28.0 / rate;
            v[3 * k] = 28.0;
        }
        // A velocity reading above the limit with a plausible position: over speed.
        let fast = t / 8 + 5;
        v[3 * fast + 2] = -9.0;
        let path = scratch(&format!("tracker-{seed}.mcap"));
        write_ros2_recording(&path, &demo(&st, &q, &v), &RecordingTopics::default()).unwrap();

        // Default: dropped, reported with times and kinds.
        let (d, r) = import_ros2(
            &path,
            &opts(OutlierPolicy::Drop, VelocityChoice::FromMessage),
        )
        .unwrap();
        let g = &r.glitches;
        assert_eq!(g.jumps, 50 + spikes.len(), "{g:?}");
        assert_eq!(g.over_speed, 1, "{g:?}");
        assert!(
            g.ranges
                .iter()
                .any(|x| x.kind == GlitchKind::OverSpeed && x.first == fast && x.joint == Some(2))
        );
        assert_eq!(g.dropped, 50 + spikes.len() + 1);
        let stretch_range = g
            .ranges
            .iter()
            .find(|x| x.first == stretch.start)
            .unwrap_or_else(|| panic!("no range at {}: {g:?}", stretch.start));
        assert_eq!(stretch_range.kind, GlitchKind::Jump);
        assert_eq!(stretch_range.last, stretch.end - 1);
        assert_eq!(stretch_range.joint, Some(1));
        for &k in &spikes {
            assert!(
                g.ranges.iter().any(|x| x.first == k && x.last == k),
                "{g:?}"
            );
        }
        // Every kept sample is the clean recording's, bit for bit.
        let kept: Vec<usize> = (0..t)
            .filter(|k| !stretch.contains(k) && !spikes.contains(k) && *k != fast)
            .collect();
        assert_eq!(d.len(), kept.len());
        for (i, &k) in kept.iter().enumerate() {
            assert_eq!(d.stamps_ns()[i], st[k]);
            assert_eq!(&d.q()[3 * i..3 * i + 3], &q0[3 * k..3 * k + 3]);
            assert_eq!(&d.u()[3 * i..3 * i + 3], &v0[3 * k..3 * k + 3]);
        }

        // Differentiated velocities are never taken across a dropped stretch: at every kept
        // sample they match the true velocity to the differentiator's noise (a Savitzky-Golay
        // window reaching across the 1 s gap at 50 Hz is biased beyond it).
        let (d, _) = import_ros2(
            &path,
            &opts(
                OutlierPolicy::Drop,
                VelocityChoice::Differentiate(Differentiator::SavitzkyGolay {
                    window: 9,
                    order: 2,
                }),
            ),
        )
        .unwrap();
        assert_eq!(d.len(), kept.len());
        let dt = 1.0 / rate;
        let tolerance = 8.0 * 1e-5 / (0.8 * dt) + 0.5 * 0.1 * dt * 1.6;
        for (i, &k) in kept.iter().enumerate() {
            for j in 0..3 {
                let e = (d.u()[3 * i + j] - v_true[3 * k + j]).abs();
                assert!(
                    e < tolerance,
                    "sample {k} joint {j}: {e} m/s off (tolerance {tolerance})"
                );
            }
        }

        // Keep: every sample, still reported.
        let (d, r) = import_ros2(
            &path,
            &opts(OutlierPolicy::Keep, VelocityChoice::FromMessage),
        )
        .unwrap();
        assert_eq!(d.len(), t);
        assert_eq!(r.glitches.jumps, 50 + spikes.len());
        assert_eq!(r.glitches.dropped, 0);

        // Error: refused, naming the first glitch.
        let err = import_ros2(
            &path,
            &opts(OutlierPolicy::Error, VelocityChoice::FromMessage),
        )
        .unwrap_err();
        assert!(
            matches!(err, DatasetError::Glitch { first, count: 4, .. } if first == fast),
            "{err}"
        );

        // The clean recording has none.
        write_ros2_recording(&path, &demo(&st, &q0, &v0), &RecordingTopics::default()).unwrap();
        let (d, r) = import_ros2(
            &path,
            &opts(OutlierPolicy::Drop, VelocityChoice::FromMessage),
        )
        .unwrap();
        assert!(r.glitches.is_empty(), "{:?}", r.glitches);
        assert_eq!(d.len(), t);
    }
}
