//! capl datasets on disk: exact round trips (proptest), field-for-field decoding with an
//! independent reader, atomic writes, damaged files, and velocity differentiation accuracy.

use std::collections::BTreeMap;
use std::path::PathBuf;

use capl_dataset::ros2::{self, JointState, WrenchStamped};
use capl_dataset::{
    Annotation, Dataset, DatasetError, DatasetMetadata, Demonstration, Differentiator,
    VelocitySource, WrenchSeries, differentiate, read_dataset, sha256_hex, write_dataset,
};
use proptest::prelude::*;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-dataset-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn demo_strategy() -> impl Strategy<Value = Demonstration> {
    (
        1usize..=7,
        1usize..40,
        any::<bool>(),
        any::<u64>(),
        "[a-z ]{1,12}",
    )
        .prop_flat_map(|(n, t, wrench, seed, name)| {
            (
                prop::collection::vec(-1e3f64..1e3, n * t),
                prop::collection::vec(-1e3f64..1e3, n * t),
                prop::collection::vec(1u64..50_000_000, t),
                prop::collection::vec(-100.0f64..100.0, if wrench { 6 * t } else { 0 }),
            )
                .prop_map(move |(q, u, steps, w)| {
                    let mut stamps = Vec::with_capacity(t);
                    let mut acc = seed % 1_000_000_000_000;
                    for s in steps {
                        acc += s;
                        stamps.push(acc);
                    }
                    let names = (0..n).map(|j| format!("joint_{j}")).collect();
                    let mut d = Demonstration::new(
                        name.clone(),
                        names,
                        stamps,
                        q,
                        u,
                        VelocitySource::Differentiated("central".into()),
                    )
                    .unwrap()
                    .with_metadata("operator", "sim")
                    .with_annotation(Annotation {
                        label: "table".into(),
                        start_s: 0.0,
                        end_s: 0.5,
                        truth: BTreeMap::from([("plane_normal".into(), vec![0.0, 0.6, 0.8])]),
                    })
                    .unwrap();
                    if !w.is_empty() {
                        d = d
                            .with_wrench(WrenchSeries {
                                frame: "ft_sensor".into(),
                                data: w,
                            })
                            .unwrap();
                    }
                    d
                })
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// write -> read gives back exactly the same dataset (stamps, q, u, wrench, annotations,
    /// metadata).
    #[test]
    fn round_trip_is_exact(demos in prop::collection::vec(demo_strategy(), 1..4), seed in any::<u32>()) {
        let mut metadata = DatasetMetadata::new("kuka_iiwa7_r800");
        metadata.urdf_file = Some("kuka_iiwa7_r800.urdf".into());
        metadata.urdf_sha256 = Some(sha256_hex(b"<robot/>"));
        metadata.generator = Some("proptest".into());
        metadata.seed = Some(u64::from(seed));
        metadata.extra.insert("note".into(), "round trip".into());
        let ds = Dataset { metadata, demonstrations: demos };
        let path = scratch(&format!("rt-{seed}.mcap"));
        write_dataset(&path, &ds).unwrap();
        let back = read_dataset(&path).unwrap();
        prop_assert_eq!(back, ds);
        std::fs::remove_file(&path).unwrap();
    }
}

fn sample_dataset(t: usize) -> Dataset {
    let n = 7;
    let stamps: Vec<u64> = (0..t as u64)
        .map(|k| 5_000_000_000 + k * 10_000_000)
        .collect();
    let q: Vec<f64> = (0..n * t).map(|k| (k as f64 * 0.001).sin()).collect();
    let u: Vec<f64> = (0..n * t).map(|k| (k as f64 * 0.001).cos()).collect();
    let w: Vec<f64> = (0..6 * t).map(|k| k as f64 * 0.5).collect();
    let names = (1..=n).map(|j| format!("iiwa_joint_{j}")).collect();
    let d = Demonstration::new("wipe", names, stamps, q, u, VelocitySource::Commanded)
        .unwrap()
        .with_wrench(WrenchSeries {
            frame: "wiping_tool_ft_sensor".into(),
            data: w,
        })
        .unwrap();
    Dataset {
        metadata: DatasetMetadata::new("kuka_iiwa7_r800"),
        demonstrations: vec![d],
    }
}

/// An independent path (mcap's own MessageStream and the CDR decoder) sees the ROS 2 profile,
/// the rosbag2-style schemas, little-endian CDR and every field.
#[test]
fn written_file_decodes_field_for_field() {
    let ds = sample_dataset(50);
    let path = scratch("fields.mcap");
    write_dataset(&path, &ds).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    assert_eq!(summary.stats.as_ref().unwrap().message_count, 100);
    assert_eq!(summary.chunk_indexes[0].compression, "zstd");
    let d = &ds.demonstrations[0];
    let (mut j, mut w) = (0, 0);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(m.channel.message_encoding, "cdr");
        assert_eq!(
            &m.data[..4],
            &[0, 1, 0, 0],
            "CDR little-endian encapsulation"
        );
        let text = std::str::from_utf8(&schema.data).unwrap();
        match m.channel.topic.as_str() {
            "/capl/demo_000/joint_states" => {
                assert_eq!(schema.name, "sensor_msgs/msg/JointState");
                assert!(text.contains(&"=".repeat(80)) && text.contains("MSG: std_msgs/Header"));
                let msg: JointState = ros2::decode(&m.data).unwrap();
                assert_eq!(msg.name, d.joint_names());
                assert_eq!(msg.position, d.q()[7 * j..7 * j + 7]);
                assert_eq!(msg.velocity, d.u()[7 * j..7 * j + 7]);
                assert!(msg.effort.is_empty());
                assert_eq!(msg.header.stamp.to_ns(), Some(d.stamps_ns()[j]));
                assert_eq!(m.log_time, d.stamps_ns()[j]);
                j += 1;
            }
            "/capl/demo_000/wrench" => {
                assert_eq!(schema.name, "geometry_msgs/msg/WrenchStamped");
                assert!(text.contains("MSG: geometry_msgs/Vector3"));
                let msg: WrenchStamped = ros2::decode(&m.data).unwrap();
                let c = &d.wrench().unwrap().data[6 * w..6 * w + 6];
                assert_eq!(msg.header.frame_id, "wiping_tool_ft_sensor");
                assert_eq!(
                    [msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z],
                    c[..3]
                );
                assert_eq!(
                    [
                        msg.wrench.torque.x,
                        msg.wrench.torque.y,
                        msg.wrench.torque.z
                    ],
                    c[3..]
                );
                w += 1;
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!((j, w), (50, 50));
    let names: Vec<&str> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.as_str())
        .collect();
    assert_eq!(names, ["capl.dataset", "capl.demonstration.000"]);
}

#[test]
fn writes_are_atomic() {
    // Its own directory: other tests of this binary write datasets (and their temporary
    // files) concurrently into the shared scratch directory.
    let dir = scratch("atomic");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("atomic.mcap");
    let first = sample_dataset(20);
    write_dataset(&path, &first).unwrap();
    // A write that fails (the target's directory does not exist) leaves nothing behind, and a
    // failing write to an existing target keeps the old content: simulate by writing into a
    // path whose parent is a file.
    let bad = path.join("inside-a-file.mcap");
    let e = write_dataset(&bad, &first).unwrap_err();
    assert!(matches!(e, DatasetError::Output(_)), "{e:?}");
    assert!(e.to_string().contains("inside-a-file.mcap"), "{e}");
    assert_eq!(read_dataset(&path).unwrap(), first);
    // Overwrite succeeds and no temporary file remains.
    let second = sample_dataset(30);
    write_dataset(&path, &second).unwrap();
    assert_eq!(read_dataset(&path).unwrap(), second);
    let leftovers: Vec<_> = std::fs::read_dir(path.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// A capl dataset cut at any byte never panics: the reader returns an error naming the
    /// damage (or, for cuts inside the trailing summary... also an error: datasets are strict).
    #[test]
    fn truncated_dataset_never_panics(frac in 0.0f64..1.0) {
        let path = scratch("trunc-src.mcap");
        if !path.exists() {
            write_dataset(&path, &sample_dataset(400)).unwrap();
        }
        let bytes = std::fs::read(&path).unwrap();
        let cut = ((bytes.len() - 1) as f64 * frac) as usize;
        let dst = scratch(&format!("trunc-{cut}.mcap"));
        std::fs::write(&dst, &bytes[..cut]).unwrap();
        let r = read_dataset(&dst);
        prop_assert!(r.is_err());
        // The ROS 2 importer on the same damaged file returns the intact prefix or an error.
        let o = capl_dataset::Ros2Import {
            joint_topic: "/capl/demo_000/joint_states".into(),
            ..Default::default()
        };
        match capl_dataset::import_ros2(&dst, &o) {
            Ok((demo, report)) => {
                prop_assert!(report.truncation.is_some());
                prop_assert!(demo.len() <= 400);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
        std::fs::remove_file(&dst).unwrap();
    }
}

#[test]
fn central_differences_are_second_order_on_irregular_times() {
    // x(t) = sin(3t) over the same 20 s, sampled with ±30 % jitter; the error must fall ~4x
    // when h halves.
    let err = |h_ns: u64| {
        let mut stamps = Vec::new();
        let mut t = 0u64;
        for k in 0..20_000_000_000 / h_ns {
            stamps.push(t);
            t += h_ns + (k * 7919 % 7) * h_ns / 10 - 3 * h_ns / 10;
        }
        let x: Vec<f64> = stamps
            .iter()
            .map(|&s| (3.0 * s as f64 * 1e-9).sin())
            .collect();
        let v = differentiate(&stamps, &x, 1, Differentiator::Central).unwrap();
        let e: Vec<f64> = stamps
            .iter()
            .zip(&v)
            .map(|(&s, d)| (d - 3.0 * (3.0 * s as f64 * 1e-9).cos()).abs())
            .collect();
        // Interior (three-point central) and the two one-sided ends, separately: the ends'
        // error constant is larger and depends on where the series stops.
        let interior = e[1..e.len() - 1].iter().copied().fold(0.0f64, f64::max);
        let h = h_ns as f64 * 1e-9;
        let ends = e[0].max(e[e.len() - 1]);
        assert!(
            ends < 27.0 * (1.3 * h) * (2.6 * h) / 6.0,
            "ends {ends} at h = {h}"
        );
        interior
    };
    let (e1, e2) = (err(10_000_000), err(5_000_000));
    println!("central differences, interior: max error {e1:.3e} at 10 ms, {e2:.3e} at 5 ms");
    assert!(e1 < 1e-3 && (3.0..5.5).contains(&(e1 / e2)), "{e1} {e2}");
}

#[test]
fn savitzky_golay_smooths_noise() {
    let stamps: Vec<u64> = (0..1000u64)
        .map(|k| k * 10_000_000 + (k * 31 % 5) * 1_000_000)
        .collect();
    let noise = |k: usize| 1e-4 * (((k * 7919) % 1000) as f64 / 500.0 - 1.0);
    let x: Vec<f64> = stamps
        .iter()
        .enumerate()
        .map(|(k, &s)| (2.0 * s as f64 * 1e-9).sin() + noise(k))
        .collect();
    let truth: Vec<f64> = stamps
        .iter()
        .map(|&s| 2.0 * (2.0 * s as f64 * 1e-9).cos())
        .collect();
    let rms = |v: &[f64]| {
        (v.iter()
            .zip(&truth)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            / v.len() as f64)
            .sqrt()
    };
    let c = differentiate(&stamps, &x, 1, Differentiator::Central).unwrap();
    let sg = differentiate(
        &stamps,
        &x,
        1,
        Differentiator::SavitzkyGolay {
            window: 21,
            order: 3,
        },
    )
    .unwrap();
    println!(
        "velocity RMS error with 1e-4 position noise: central {:.3e}, Savitzky-Golay 21/3 {:.3e}",
        rms(&c),
        rms(&sg)
    );
    assert!(rms(&sg) < 0.2 * rms(&c));
    // Exact for cubics (order 3).
    let cubic: Vec<f64> = stamps
        .iter()
        .map(|&s| {
            let t = s as f64 * 1e-9;
            t * t * t - t
        })
        .collect();
    let v = differentiate(
        &stamps,
        &cubic,
        1,
        Differentiator::SavitzkyGolay {
            window: 11,
            order: 3,
        },
    )
    .unwrap();
    for (&s, d) in stamps.iter().zip(&v) {
        let t = s as f64 * 1e-9;
        assert!(
            (d - (3.0 * t * t - 1.0)).abs() < 1e-7 * (1.0 + 3.0 * t * t),
            "{d} at {t}"
        );
    }
    assert!(matches!(
        differentiate(
            &stamps,
            &x,
            1,
            Differentiator::SavitzkyGolay {
                window: 10,
                order: 3
            }
        )
        .unwrap_err(),
        DatasetError::InvalidOption { .. }
    ));
}

#[test]
fn demonstration_validation() {
    let names = vec!["a".to_string()];
    let err = Demonstration::new(
        "d",
        names.clone(),
        vec![0, 5, 5],
        vec![0.0; 3],
        vec![0.0; 3],
        VelocitySource::Measured,
    )
    .unwrap_err();
    assert!(
        matches!(err, DatasetError::NonMonotonicTime { index: 2, .. }),
        "{err}"
    );
    let err = Demonstration::new(
        "d",
        names.clone(),
        vec![0, 5],
        vec![0.0; 3],
        vec![0.0; 2],
        VelocitySource::Measured,
    )
    .unwrap_err();
    assert!(matches!(
        err,
        DatasetError::DimensionMismatch {
            expected: 2,
            found: 3,
            ..
        }
    ));
    let err = Demonstration::new(
        "d",
        names,
        vec![0, 1_000_000_000],
        vec![0.0, 1.0],
        vec![f64::INFINITY, 0.0],
        VelocitySource::Measured,
    )
    .unwrap_err();
    assert!(matches!(
        err,
        DatasetError::NonFinite {
            field: "velocity",
            index: 0,
            ..
        }
    ));
}

fn joint_state_strategy() -> impl Strategy<Value = JointState> {
    (0usize..9, any::<i32>(), 0u32..1_000_000_000, "[a-z_]{0,8}").prop_flat_map(
        |(n, sec, ns, frame)| {
            (
                prop::collection::vec("[a-z0-9_]{0,12}", n),
                prop::collection::vec(any::<f64>(), n),
                prop::collection::vec(any::<f64>(), if n % 2 == 0 { n } else { 0 }),
                prop::collection::vec(-5.0f64..5.0, n / 2),
            )
                .prop_map(move |(name, position, velocity, effort)| JointState {
                    header: ros2::Header {
                        stamp: ros2::Time { sec, nanosec: ns },
                        frame_id: frame.clone(),
                    },
                    name,
                    position,
                    velocity,
                    effort,
                })
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// The allocation-free JointState decoder used by the import agrees field for field with
    /// the plain serde decoder, across changing name lists, in both byte orders.
    #[test]
    fn buffered_decoder_matches_serde(msgs in prop::collection::vec(joint_state_strategy(), 1..6)) {
        let mut buf = ros2::JointStateBuffers::default();
        let mut previous: Vec<String> = Vec::new(); // the buffers start with no names
        for m in &msgs {
            for big_endian in [false, true] {
                let bytes = if big_endian {
                    let mut b = vec![0u8, 0, 0, 0];
                    b.extend(cdr_encoding::to_vec::<_, byteorder::BigEndian>(m).unwrap());
                    b
                } else {
                    ros2::encode(m).unwrap()
                };
                let plain: JointState = ros2::decode(&bytes).unwrap();
                prop_assert_eq!(&plain.position.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    &m.position.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
                prop_assert_eq!(&plain.name, &m.name);
                buf.decode(&bytes).unwrap();
                prop_assert_eq!(&buf.names, &m.name);
                prop_assert_eq!(buf.stamp, m.header.stamp);
                prop_assert_eq!(buf.effort_len, m.effort.len());
                prop_assert_eq!(buf.position.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    m.position.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
                prop_assert_eq!(buf.velocity.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    m.velocity.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
                prop_assert_eq!(buf.names_changed, previous != m.name);
                previous.clone_from(&m.name);
            }
        }
    }

    /// Arbitrary bytes never panic the decoders.
    #[test]
    fn decoders_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        let _ = ros2::decode::<JointState>(&bytes);
        let _ = ros2::decode::<WrenchStamped>(&bytes);
        let _ = ros2::JointStateBuffers::default().decode(&bytes);
    }
}

/// A dataset whose JointState names disagree with its metadata (e.g. edited by another tool)
/// is refused rather than read with joints silently swapped.
#[test]
fn mismatched_joint_names_are_refused() {
    let ds = sample_dataset(5);
    let good = scratch("names-good.mcap");
    write_dataset(&good, &ds).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    // Same file, but the metadata record lists the joints in another order.
    let mut meta = None;
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    for idx in &summary.metadata_indexes {
        if idx.name == "capl.demonstration.000" {
            meta = Some(mcap::read::metadata(&bytes, idx).unwrap());
        }
    }
    let mut meta = meta.unwrap();
    let mut names: Vec<String> = serde_json::from_str(&meta.metadata["joint_names"]).unwrap();
    names.swap(0, 1);
    meta.metadata
        .insert("joint_names".into(), serde_json::to_string(&names).unwrap());
    let bad = scratch("names-bad.mcap");
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(
            std::fs::File::create(&bad).unwrap(),
        ))
        .unwrap();
    for idx in &summary.metadata_indexes {
        let m = if idx.name == meta.name {
            meta.clone()
        } else {
            mcap::read::metadata(&bytes, idx).unwrap()
        };
        w.write_metadata(&m).unwrap();
    }
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        w.write(&m.unwrap()).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let err = read_dataset(&bad).unwrap_err();
    assert!(matches!(err, DatasetError::InvalidDataset { .. }), "{err}");
    assert!(err.to_string().contains("do not match"), "{err}");
}
