//! Fuzzing the parsers with mutated real files: the shipped ROS 2 recording and capl dataset,
//! and real JointState / WrenchStamped messages, damaged by [`capl_test_support::mutate`]
//! (bit flips, forged length fields, deleted, duplicated and inserted ranges, cuts). Nothing
//! panics, and nothing damaged imports as different data: every read is refused, or gives the
//! clean samples, or (a cut file) reports the truncation and gives a prefix of them.
//! `CAPL_FUZZ_CASES` sets the number of cases (CI runs the default).

use std::path::PathBuf;

use capl_dataset::ros2::{self, JointState, JointStateBuffers, WrenchStamped};
use capl_dataset::{GlitchOptions, OutlierPolicy, Ros2Import, import_ros2, inspect, read_dataset};
use capl_test_support::{fuzz_cases, mutate, scratch_dir, workspace_root};
use proptest::prelude::*;

fn shipped(rel: &str) -> PathBuf {
    workspace_root().join("datasets").join(rel)
}

/// Samples as (stamp, q, u) rows.
type Rows = Vec<(u64, Vec<f64>, Vec<f64>)>;

fn rows(d: &capl_dataset::Demonstration) -> Rows {
    let n = d.dof();
    d.stamps_ns()
        .iter()
        .enumerate()
        .map(|(k, &t)| {
            (
                t,
                d.q()[k * n..k * n + n].to_vec(),
                d.u()[k * n..k * n + n].to_vec(),
            )
        })
        .collect()
}

fn import_opts() -> Ros2Import {
    Ros2Import {
        glitches: GlitchOptions {
            policy: OutlierPolicy::Keep,
            ..GlitchOptions::default()
        },
        ..Ros2Import::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(fuzz_cases(200)))]

    #[test]
    fn mutated_recordings_are_refused_or_read_right(seed in any::<u64>()) {
        let clean_path = shipped("recordings/tracker_wiping.mcap");
        let clean = std::fs::read(&clean_path).unwrap();
        let (d0, _) = import_ros2(&clean_path, &import_opts()).unwrap();
        let clean_rows = rows(&d0);
        let path = scratch_dir("fuzz-rec").join(format!("{seed}.mcap"));
        std::fs::write(&path, mutate(&clean, seed)).unwrap();
        let _ = inspect(&path);
        match import_ros2(&path, &import_opts()) {
            Err(_) => {}
            Ok((d, report)) => {
                let got = rows(&d);
                if report.truncation.is_some() {
                    prop_assert!(got.len() <= clean_rows.len());
                    prop_assert_eq!(&got[..], &clean_rows[..got.len()], "a prefix of the clean samples");
                } else {
                    prop_assert!(got == clean_rows, "an intact read gives the clean samples");
                }
            }
        }
        // Rescue mode never panics and never invents a sample.
        if let Ok((d, _)) = import_ros2(&path, &Ros2Import { skip_damaged_chunks: true, ..import_opts() }) {
            for (t, q, _) in rows(&d) {
                let i = clean_rows.binary_search_by_key(&t, |r| r.0);
                prop_assert!(i.is_ok_and(|i| clean_rows[i].1 == q), "sample at {} ns is a clean one", t);
            }
        }
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn mutated_datasets_are_refused_or_read_right(seed in any::<u64>()) {
        let clean_path = shipped("demos/particle.mcap");
        let clean = std::fs::read(&clean_path).unwrap();
        let ds0 = read_dataset(&clean_path).unwrap();
        let path = scratch_dir("fuzz-ds").join(format!("{seed}.mcap"));
        std::fs::write(&path, mutate(&clean, seed)).unwrap();
        if let Ok(ds) = read_dataset(&path) {
            prop_assert!(ds == ds0, "a dataset that reads is the clean one");
        }
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn mutated_messages_never_panic_the_decoders_and_they_agree(seed in any::<u64>()) {
        let js = JointState {
            header: ros2::Header { stamp: ros2::Time::from_ns(1_700_000_000_123_456_789), frame_id: "base".into() },
            name: (1..=7).map(|j| format!("iiwa_joint_{j}")).collect(),
            position: (0..7).map(|j| 0.1 * j as f64).collect(),
            velocity: (0..7).map(|j| -0.2 * j as f64).collect(),
            effort: (0..7).map(|j| 1.5 * j as f64).collect(),
        };
        let mut big_endian = vec![0u8, 0, 0, 0];
        big_endian.extend(cdr_encoding::to_vec::<_, byteorder::BigEndian>(&js).unwrap());
        for clean in [ros2::encode(&js).unwrap(), big_endian] {
        let bytes = mutate(&clean, seed);
        let plain: Result<JointState, _> = ros2::decode(&bytes);
        // Fresh buffers, and buffers that have just read the clean message (whose names a
        // mutated message may repeat byte for byte, or not).
        for primed in [false, true] {
        let mut buffers = JointStateBuffers::default();
        if primed {
            buffers.decode(&clean).unwrap();
        }
        let buffered = buffers.decode(&bytes);
        // The hand-written reader accepts exactly what the generic decoder accepts.
        prop_assert_eq!(plain.is_ok(), buffered.is_ok(), "{:?} vs {:?}", plain.as_ref().err(), buffered);
        if let (Ok(p), Ok(())) = (&plain, &buffered) {
            prop_assert_eq!(&p.name, &buffers.names);
            prop_assert_eq!(p.header.stamp, buffers.stamp);
            prop_assert_eq!(p.effort.len(), buffers.effort_len);
            for (a, b) in [(&p.position, &buffers.position), (&p.velocity, &buffers.velocity)] {
                prop_assert_eq!(
                    a.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
                );
            }
        }
        }
        }
        let ws = WrenchStamped::default();
        let _: Result<WrenchStamped, _> = ros2::decode(&mutate(&ros2::encode(&ws).unwrap(), seed));
    }
}
