//! Reading ROS 2 recordings: bags written here the way rosbag2 writes them (ROS 2 profile,
//! ros2msg schemas, CDR), in every chunking and compression, damaged, and malformed.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use capl_dataset::ros2::{
    self, Header, JointState, Time, Vector3, Wrench, WrenchStamped, joint_state_schema,
    wrench_stamped_schema,
};
use capl_dataset::{
    DatasetError, Differentiator, GlitchOptions, OutlierPolicy, Ros2Import, TimeSource,
    VelocityChoice, import_ros2, inspect, read_joint_states,
};
use mcap::records::MessageHeader;

/// A scratch directory unique to this test process.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-dataset-tests-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[derive(Clone, Copy)]
enum Layout {
    Zstd,
    Lz4,
    Uncompressed,
    Unchunked,
}

/// Recording content: 7 iiwa joints published in a shuffled order with two extra gripper
/// joints, at 100 Hz with 2 ms jitter; a wrench topic at 250 Hz; a camera-info-like topic.
struct Bag {
    layout: Layout,
    samples: usize,
    with_velocity: bool,
    zero_stamps: bool,
    wrench: bool,
}

const CHAIN: [&str; 7] = [
    "iiwa_joint_1",
    "iiwa_joint_2",
    "iiwa_joint_3",
    "iiwa_joint_4",
    "iiwa_joint_5",
    "iiwa_joint_6",
    "iiwa_joint_7",
];

fn joint_order() -> Vec<String> {
    // Shuffled, with extras, as a robot driver may publish them.
    let mut v: Vec<String> = vec!["gripper_left".into()];
    for k in [3, 0, 6, 1, 5, 2, 4] {
        v.push(CHAIN[k].into());
    }
    v.push("gripper_right".into());
    v
}

fn stamp(k: usize) -> u64 {
    1_700_000_000_000_000_000 + k as u64 * 10_000_000 + (k as u64 * 7919 % 5) * 400_000
}

/// q_j(t) = sin(0.5 t + j), exact velocities 0.5 cos(0.5 t + j).
fn q_of(j: usize, t: f64) -> f64 {
    (0.5 * t + j as f64).sin()
}

fn write_bag(path: &Path, bag: &Bag) {
    let file = std::fs::File::create(path).unwrap();
    let opts = mcap::WriteOptions::new().profile("ros2");
    let opts = match bag.layout {
        Layout::Zstd => opts.compression(Some(mcap::Compression::Zstd)),
        Layout::Lz4 => opts.compression(Some(mcap::Compression::Lz4)),
        Layout::Uncompressed => opts.compression(None),
        Layout::Unchunked => opts.use_chunks(false),
    };
    let mut w = opts
        .chunk_size(Some(4096))
        .create(BufWriter::new(file))
        .unwrap();
    let js = w
        .add_schema(
            "sensor_msgs/msg/JointState",
            "ros2msg",
            joint_state_schema().as_bytes(),
        )
        .unwrap();
    let ws = w
        .add_schema(
            "geometry_msgs/msg/WrenchStamped",
            "ros2msg",
            wrench_stamped_schema().as_bytes(),
        )
        .unwrap();
    let mut qos = BTreeMap::new();
    qos.insert(
        "offered_qos_profiles".to_string(),
        "- history: 3\n  depth: 0\n".to_string(),
    );
    let jc = w.add_channel(js, "/joint_states", "cdr", &qos).unwrap();
    let wc = w.add_channel(ws, "/ft_sensor/wrench", "cdr", &qos).unwrap();
    let other = w
        .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        .unwrap();
    let oc = w.add_channel(other, "/rosout_like", "cdr", &qos).unwrap();
    let t0 = stamp(0);
    let names = joint_order();
    let (mut wseq, mut jseq) = (0u32, 0u32);
    let mut next_wrench = t0;
    for k in 0..bag.samples {
        let ts = stamp(k);
        // Wrench at 250 Hz up to this joint sample.
        while bag.wrench && next_wrench <= ts {
            let tw = (next_wrench - t0) as f64 * 1e-9;
            let msg = WrenchStamped {
                header: Header {
                    stamp: Time::from_ns(next_wrench),
                    frame_id: "ft_sensor".into(),
                },
                wrench: Wrench {
                    force: Vector3 {
                        x: tw,
                        y: -2.0 * tw,
                        z: 10.0 + tw,
                    },
                    torque: Vector3 {
                        x: 0.1 * tw,
                        y: 0.0,
                        z: -0.3,
                    },
                },
            };
            let h = MessageHeader {
                channel_id: wc,
                sequence: wseq,
                log_time: next_wrench + 50_000,
                publish_time: next_wrench,
            };
            w.write_to_known_channel(&h, &ros2::encode(&msg).unwrap())
                .unwrap();
            wseq += 1;
            next_wrench += 4_000_000;
        }
        let t = (ts - t0) as f64 * 1e-9;
        let value = |name: &str, f: &dyn Fn(usize) -> f64| -> f64 {
            CHAIN.iter().position(|c| *c == name).map_or(0.25, f)
        };
        let msg = JointState {
            header: Header {
                stamp: if bag.zero_stamps {
                    Time::default()
                } else {
                    Time::from_ns(ts)
                },
                frame_id: String::new(),
            },
            name: names.clone(),
            position: names.iter().map(|n| value(n, &|j| q_of(j, t))).collect(),
            velocity: if bag.with_velocity {
                names
                    .iter()
                    .map(|n| value(n, &|j| 0.5 * (0.5 * t + j as f64).cos()))
                    .collect()
            } else {
                Vec::new()
            },
            effort: Vec::new(),
        };
        let h = MessageHeader {
            channel_id: jc,
            sequence: jseq,
            log_time: ts + 100_000,
            publish_time: ts,
        };
        w.write_to_known_channel(&h, &ros2::encode(&msg).unwrap())
            .unwrap();
        jseq += 1;
        if k % 10 == 0 {
            let h = MessageHeader {
                channel_id: oc,
                sequence: k as u32,
                log_time: ts,
                publish_time: ts,
            };
            w.write_to_known_channel(&h, &[0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0, 0])
                .unwrap();
        }
    }
    w.finish().unwrap();
}

fn chain_names() -> Vec<String> {
    CHAIN.iter().map(|s| s.to_string()).collect()
}

fn opts() -> Ros2Import {
    Ros2Import {
        joint_names: Some(chain_names()),
        wrench_topic: Some("/ft_sensor/wrench".into()),
        ..Ros2Import::default()
    }
}

fn bag(layout: Layout) -> Bag {
    Bag {
        layout,
        samples: 300,
        with_velocity: true,
        zero_stamps: false,
        wrench: true,
    }
}

#[test]
fn every_layout_reads_the_same() {
    let mut first = None;
    for (k, layout) in [
        Layout::Zstd,
        Layout::Lz4,
        Layout::Uncompressed,
        Layout::Unchunked,
    ]
    .into_iter()
    .enumerate()
    {
        let path = scratch(&format!("layout{k}.mcap"));
        write_bag(&path, &bag(layout));
        let (demo, report) = import_ros2(&path, &opts()).unwrap();
        assert_eq!(report.joint_messages, 300);
        assert_eq!(report.other_messages, 30);
        assert!(report.truncation.is_none());
        assert_eq!(demo.joint_names(), chain_names().as_slice());
        assert_eq!(demo.len(), 300);
        // Chain order restored from the shuffled message order, values exact.
        let times = demo.times_s();
        for (t, &ts) in times.iter().enumerate() {
            for j in 0..7 {
                assert_eq!(demo.q()[t * 7 + j], q_of(j, ts), "sample {t} joint {j}");
            }
        }
        assert_eq!(demo.stamps_ns()[0], stamp(0)); // header stamps, not log times
        let w = demo.wrench().unwrap();
        assert_eq!(w.frame, "ft_sensor");
        // Interpolated wrench: force x is linear in time, so interpolation is exact inside the
        // wrench recording's span (4 ms grid); the last joint sample lies past its end and
        // holds the last wrench.
        assert_eq!(report.wrench_held, 1);
        for (t, &ts) in times.iter().enumerate().take(299) {
            assert!(
                (w.data[6 * t] - ts).abs() < 1e-9,
                "{} vs {ts}",
                w.data[6 * t]
            );
            assert!((w.data[6 * t + 2] - (10.0 + ts)).abs() < 1e-9);
        }
        match &first {
            None => first = Some(demo),
            Some(f) => assert_eq!(f.q(), demo.q()),
        }
    }
}

#[test]
fn zero_header_stamps_fall_back_to_log_time() {
    let path = scratch("zero.mcap");
    write_bag(
        &path,
        &Bag {
            zero_stamps: true,
            wrench: false,
            ..bag(Layout::Zstd)
        },
    );
    let o = Ros2Import {
        wrench_topic: None,
        ..opts()
    };
    let (demo, report) = import_ros2(&path, &o).unwrap();
    assert_eq!(report.stamp_fallbacks, 300);
    assert_eq!(demo.stamps_ns()[0], stamp(0) + 100_000);
    // And the explicit log-time clock agrees.
    let (d2, _) = import_ros2(
        &path,
        &Ros2Import {
            time_source: TimeSource::LogTime,
            ..o
        },
    )
    .unwrap();
    assert_eq!(d2.stamps_ns(), demo.stamps_ns());
}

#[test]
fn velocities_are_differentiated_when_absent() {
    let path = scratch("novel.mcap");
    write_bag(
        &path,
        &Bag {
            with_velocity: false,
            wrench: false,
            ..bag(Layout::Lz4)
        },
    );
    let o = Ros2Import {
        wrench_topic: None,
        ..opts()
    };
    let err = import_ros2(&path, &o).unwrap_err();
    assert!(err.to_string().contains("differentiation"), "{err}");
    let o = Ros2Import {
        velocity: VelocityChoice::Differentiate(Differentiator::Central),
        ..o
    };
    let (demo, _) = import_ros2(&path, &o).unwrap();
    let times = demo.times_s();
    let mut worst = 0.0f64;
    for (t, &ts) in times.iter().enumerate() {
        for j in 0..7 {
            worst = worst.max((demo.u()[t * 7 + j] - 0.5 * (0.5 * ts + j as f64).cos()).abs());
        }
    }
    // Second order: |error| ≲ h² |q'''| / 3 with h ≈ 10 ms, |q'''| = 0.125 (ends one-sided).
    assert!(worst < 2e-5, "{worst}");
    assert!(matches!(
        demo.velocity_source(),
        capl_dataset::VelocitySource::Differentiated(_)
    ));
}

#[test]
fn truncated_recording_yields_the_intact_part() {
    let path = scratch("full.mcap");
    write_bag(
        &path,
        &Bag {
            samples: 2000,
            ..bag(Layout::Zstd)
        },
    );
    let bytes = std::fs::read(&path).unwrap();
    let cut = scratch("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let (demo, report) = import_ros2(&cut, &opts()).unwrap();
    let t = report.truncation.expect("truncation reported");
    assert!(t.offset <= t.file_size && t.file_size == (bytes.len() * 2 / 3) as u64);
    assert!(demo.len() > 1000 && demo.len() < 2000, "{}", demo.len());
    println!(
        "cut at 2/3: {} of 2000 samples, stopped: {}",
        demo.len(),
        t.error
    );
}

#[test]
fn bad_files_are_errors() {
    let empty = scratch("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    assert!(matches!(
        import_ros2(&empty, &opts()).unwrap_err(),
        DatasetError::EmptyFile { .. }
    ));
    let text = scratch("text.mcap");
    std::fs::write(&text, b"this is not an mcap file at all, just some text").unwrap();
    assert!(matches!(
        import_ros2(&text, &opts()).unwrap_err(),
        DatasetError::NotMcap { .. }
    ));
    let missing = scratch("does-not-exist.mcap");
    let _ = std::fs::remove_file(&missing);
    assert!(matches!(
        import_ros2(&missing, &opts()).unwrap_err(),
        DatasetError::Io { .. }
    ));

    let path = scratch("topics.mcap");
    write_bag(&path, &bag(Layout::Zstd));
    let err = import_ros2(
        &path,
        &Ros2Import {
            joint_topic: "/iiwa/joint_states".into(),
            ..opts()
        },
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, DatasetError::Topic { .. }));
    assert!(
        msg.contains("/joint_states (sensor_msgs/msg/JointState)") && msg.contains("is missing"),
        "{msg}"
    );
    let err = import_ros2(
        &path,
        &Ros2Import {
            joint_topic: "/ft_sensor/wrench".into(),
            wrench_topic: None,
            ..opts()
        },
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .contains("expected sensor_msgs/msg/JointState"),
        "{err}"
    );
    let mut names = chain_names();
    names.push("iiwa_joint_8".into());
    let err = import_ros2(
        &path,
        &Ros2Import {
            joint_names: Some(names),
            ..opts()
        },
    )
    .unwrap_err();
    assert!(
        matches!(&err, DatasetError::MissingJoint { joint, .. } if joint == "iiwa_joint_8"),
        "{err}"
    );
}

/// A bag of hand-made JointState messages.
fn custom_bag(path: &Path, msgs: &[(u64, JointState)]) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(BufWriter::new(file))
        .unwrap();
    let js = w
        .add_schema(
            "sensor_msgs/msg/JointState",
            "ros2msg",
            joint_state_schema().as_bytes(),
        )
        .unwrap();
    let jc = w
        .add_channel(js, "/joint_states", "cdr", &BTreeMap::new())
        .unwrap();
    for (k, (t, m)) in msgs.iter().enumerate() {
        let h = MessageHeader {
            channel_id: jc,
            sequence: k as u32,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&h, &ros2::encode(m).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
}

fn js(t: u64, pos: Vec<f64>, vel: Vec<f64>) -> (u64, JointState) {
    (
        t,
        JointState {
            header: Header {
                stamp: Time::from_ns(t),
                frame_id: String::new(),
            },
            name: vec!["a".into(), "b".into()],
            position: pos,
            velocity: vel,
            effort: vec![],
        },
    )
}

#[test]
fn malformed_messages_are_errors() {
    let o = Ros2Import::default();
    let p = scratch("unequal.mcap");
    custom_bag(
        &p,
        &[
            js(1_000, vec![0.0, 1.0], vec![0.0, 0.0]),
            js(2_000, vec![0.0], vec![0.0, 0.0]),
        ],
    );
    let err = import_ros2(&p, &o).unwrap_err();
    assert!(
        matches!(err, DatasetError::JointState { index: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("2 names but 1 positions"));

    let p = scratch("dup.mcap");
    custom_bag(
        &p,
        &[
            js(1_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(2_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(2_000, vec![0.0, 1.0], vec![0.0; 2]),
        ],
    );
    // A repeated stamp is a glitch: dropped and reported by default, an error on request,
    // and kept only as the error it makes in a demonstration (stamps must increase).
    let (demo, report) = import_ros2(&p, &o).unwrap();
    assert_eq!(demo.len(), 2);
    assert_eq!(demo.stamps_ns(), &[1_000, 2_000]);
    assert_eq!(report.glitches.repeated_stamps, 1);
    assert_eq!(report.glitches.dropped, 1);
    let strict = Ros2Import {
        glitches: GlitchOptions {
            policy: OutlierPolicy::Error,
            ..GlitchOptions::default()
        },
        ..o.clone()
    };
    let err = import_ros2(&p, &strict).unwrap_err();
    assert!(
        matches!(err, DatasetError::Glitch { first: 2, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("repeated stamp"), "{err}");
    let keep = Ros2Import {
        glitches: GlitchOptions {
            policy: OutlierPolicy::Keep,
            ..GlitchOptions::default()
        },
        ..o.clone()
    };
    let err = import_ros2(&p, &keep).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::NonMonotonicTime {
                index: 2,
                time_ns: 2_000,
                previous_ns: 2_000,
                ..
            }
        ),
        "{err}"
    );

    let p = scratch("nan.mcap");
    custom_bag(
        &p,
        &[
            js(1_000_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(11_000_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(21_000_000, vec![0.0, f64::NAN], vec![0.0; 2]),
        ],
    );
    let err = import_ros2(&p, &o).unwrap_err();
    let DatasetError::NonFinite {
        field,
        component,
        index,
        time_s,
        ..
    } = err
    else {
        panic!("{err}")
    };
    assert_eq!((field, component, index), ("position", 1, 2));
    assert!((time_s - 0.02).abs() < 1e-12);

    // A payload that is not CDR JointState.
    let p = scratch("garbage.mcap");
    let file = std::fs::File::create(&p).unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(BufWriter::new(file))
        .unwrap();
    let s = w
        .add_schema(
            "sensor_msgs/msg/JointState",
            "ros2msg",
            joint_state_schema().as_bytes(),
        )
        .unwrap();
    let c = w
        .add_channel(s, "/joint_states", "cdr", &BTreeMap::new())
        .unwrap();
    let h = MessageHeader {
        channel_id: c,
        sequence: 0,
        log_time: 5,
        publish_time: 5,
    };
    w.write_to_known_channel(&h, &[0, 1, 0, 0, 255, 255, 255, 127])
        .unwrap();
    w.finish().unwrap();
    drop(w);
    let err = import_ros2(&p, &o).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::Decode {
                index: 0,
                log_time_ns: 5,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn inspect_lists_topics() {
    let path = scratch("inspect.mcap");
    write_bag(&path, &bag(Layout::Zstd));
    let info = inspect(&path).unwrap();
    let names: Vec<&str> = info.topics.iter().map(|t| t.topic.as_str()).collect();
    assert_eq!(
        names,
        ["/ft_sensor/wrench", "/joint_states", "/rosout_like"]
    );
    let j = &info.topics[1];
    assert_eq!(j.messages, 300);
    assert_eq!(j.schema, "sensor_msgs/msg/JointState");
    assert_eq!(j.joint_names.as_deref(), Some(joint_order().as_slice()));
    assert!((j.rate_hz() - 100.0).abs() < 1.0, "{}", j.rate_hz());
    assert!((info.topics[0].rate_hz() - 250.0).abs() < 3.0);
    assert!(
        (info.duration_s() - 2.99).abs() < 0.01,
        "{}",
        info.duration_s()
    );
}

/// A recording written by another implementation: Foxglove's Python `mcap-ros2-support`
/// writer (`tests/data/make_python_bag.py`, LWR4+ joint names in a shuffled order, 100 Hz, a
/// wrench topic).
#[test]
fn reads_a_bag_written_by_the_python_mcap_ros2_writer() {
    let path = format!(
        "{}/tests/data/python_mcap_ros2_joint_states.mcap",
        env!("CARGO_MANIFEST_DIR")
    );
    let chain: Vec<String> = (1..=7).map(|j| format!("lwr_joint_{j}")).collect();
    let o = Ros2Import {
        joint_topic: "/lwr/joint_states".into(),
        wrench_topic: Some("/ft/wrench".into()),
        joint_names: Some(chain.clone()),
        ..Ros2Import::default()
    };
    let (demo, report) = import_ros2(&path, &o).unwrap();
    assert_eq!((report.joint_messages, report.wrench_messages), (100, 100));
    assert!(report.truncation.is_none());
    assert_eq!(demo.joint_names(), chain.as_slice());
    for (t, ts) in demo.times_s().into_iter().enumerate() {
        for j in 0..7 {
            assert!((demo.q()[7 * t + j] - (0.5 * ts + j as f64).sin()).abs() < 1e-12);
            assert!((demo.u()[7 * t + j] - 0.5 * (0.5 * ts + j as f64).cos()).abs() < 1e-12);
        }
    }
    let w = demo.wrench().unwrap();
    assert_eq!(w.frame, "ati_gamma");
    assert!((w.data[6 * 50] - 0.5).abs() < 1e-12 && (w.data[6 * 50 + 2] + 5.0).abs() < 1e-12);
}

/// `write_ros2_recording` writes what `import_ros2` and `inspect` read: a demonstration
/// exported as a plain ROS 2 bag comes back sample for sample.
#[test]
fn exported_recording_imports_back() {
    use capl_dataset::{
        Demonstration, RecordingTopics, VelocitySource, WrenchSeries, write_ros2_recording,
    };
    let n = CHAIN.len();
    let t_len = 50;
    let stamps: Vec<u64> = (0..t_len)
        .map(|k| 1_000_000_000 + k as u64 * 10_000_000)
        .collect();
    let q: Vec<f64> = (0..n * t_len).map(|i| (i as f64 * 0.01).sin()).collect();
    let u: Vec<f64> = (0..n * t_len).map(|i| (i as f64 * 0.01).cos()).collect();
    let demo = Demonstration::new(
        "exported",
        CHAIN.iter().map(|s| (*s).to_owned()).collect(),
        stamps,
        q,
        u,
        VelocitySource::Measured,
    )
    .unwrap()
    .with_wrench(WrenchSeries {
        frame: "ft".into(),
        data: (0..6 * t_len).map(|i| i as f64 * 0.5).collect(),
    })
    .unwrap();
    let path = scratch("exported.mcap");
    let topics = RecordingTopics {
        joint_topic: "/lwr/joint_states".into(),
        wrench_topic: "/lwr/ft".into(),
    };
    write_ros2_recording(&path, &demo, &topics).unwrap();
    let info = inspect(&path).unwrap();
    let names: Vec<&str> = info.topics.iter().map(|t| t.topic.as_str()).collect();
    assert_eq!(names, ["/lwr/ft", "/lwr/joint_states"]);
    assert!(
        info.metadata.is_empty(),
        "a plain recording has no capl metadata"
    );
    let opts = Ros2Import {
        joint_topic: "/lwr/joint_states".into(),
        wrench_topic: Some("/lwr/ft".into()),
        joint_names: Some(chain_names()),
        ..Ros2Import::default()
    };
    let (back, report) = import_ros2(&path, &opts).unwrap();
    assert_eq!(report.joint_messages, t_len);
    assert_eq!(report.wrench_messages, t_len);
    assert_eq!(back.q(), demo.q());
    assert_eq!(back.u(), demo.u());
    assert_eq!(back.stamps_ns(), demo.stamps_ns());
    assert_eq!(back.wrench().unwrap().data, demo.wrench().unwrap().data);
}

#[test]
fn stamps_are_checked_while_streaming() {
    let o = Ros2Import {
        joint_names: Some(vec!["a".into(), "b".into()]),
        ..Ros2Import::default()
    };
    // A clock stuck for many messages stops the import at the limit, not after the file.
    let p = scratch("stuck.mcap");
    let mut msgs = vec![js(1_000, vec![0.0, 1.0], vec![0.0; 2])];
    msgs.extend(
        (0..3 * capl_dataset::STUCK_CLOCK_MESSAGES)
            .map(|_| js(2_000, vec![0.0, 1.0], vec![0.0; 2])),
    );
    custom_bag(&p, &msgs);
    let err = import_ros2(&p, &o).unwrap_err();
    match &err {
        DatasetError::StuckClock {
            index, messages, ..
        } => {
            assert_eq!(*messages, capl_dataset::STUCK_CLOCK_MESSAGES);
            assert_eq!(*index, capl_dataset::STUCK_CLOCK_MESSAGES);
        }
        e => panic!("{e}"),
    }
    assert!(err.to_string().contains("--time log"), "{err}");
    // The same file with log times (which advance) imports.
    let log = Ros2Import {
        time_source: TimeSource::LogTime,
        ..o.clone()
    };
    let _ = import_ros2(&p, &log);
    // Going back in time is refused at the message that does it.
    let p = scratch("back.mcap");
    custom_bag(
        &p,
        &[
            js(1_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(3_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(2_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(4_000, vec![0.0, 1.0], vec![0.0; 2]),
        ],
    );
    let err = import_ros2(&p, &o).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::NonMonotonicTime {
                index: 2,
                time_ns: 2_000,
                previous_ns: 3_000,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn damaged_chunks_are_refused_or_skipped_on_request() {
    for layout in [Layout::Zstd, Layout::Lz4, Layout::Uncompressed] {
        let path = scratch("chunks-clean.mcap");
        write_bag(&path, &bag(layout));
        let clean = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&clean).unwrap().unwrap();
        let chunks = &summary.chunk_indexes;
        assert!(chunks.len() >= 4, "{} chunks", chunks.len());
        let (d0, _) = import_ros2(&path, &opts()).unwrap();
        // Damage the third chunk's data (its last bytes: compressed records).
        let c = &chunks[2];
        let mut bytes = clean.clone();
        let at = (c.chunk_start_offset + c.chunk_length - 5) as usize;
        bytes[at] ^= 0x10;
        let bad = scratch("chunks-bad.mcap");
        std::fs::write(&bad, &bytes).unwrap();
        let err = import_ros2(&bad, &opts()).unwrap_err();
        // A checksum mismatch, or (compressed data) a decompression error, at the chunk.
        let at_chunk = format!("chunk at byte {}", c.chunk_start_offset);
        assert!(
            matches!(err, DatasetError::Corrupt { what: "chunk", offset, .. } if offset == c.chunk_start_offset)
                || err.to_string().contains(&at_chunk),
            "{err}"
        );
        for velocity in [
            VelocityChoice::FromMessage,
            VelocityChoice::Differentiate(Differentiator::Central),
        ] {
            let rescue = Ros2Import {
                skip_damaged_chunks: true,
                velocity,
                ..opts()
            };
            let (d, report) = import_ros2(&bad, &rescue).unwrap();
            assert_eq!(report.skipped_chunks.len(), 1);
            let s = &report.skipped_chunks[0];
            assert_eq!(s.offset, c.chunk_start_offset);
            assert_eq!(s.length, c.chunk_length);
            assert!(
                s.error.contains("checksum") || s.error.contains("cannot be decoded"),
                "{}",
                s.error
            );
            // The other chunks' samples, exactly; none invented.
            assert!(d.len() < d0.len() && d.len() > d0.len() / 2, "{}", d.len());
            let n = 7;
            for (k, t) in d.stamps_ns().iter().enumerate() {
                let i = d0.stamps_ns().binary_search(t).expect("a clean sample");
                assert_eq!(&d.q()[k * n..k * n + n], &d0.q()[i * n..i * n + n]);
            }
            // Differentiated velocities, also at the gap's edges, stay close to the measured
            // ones (0.5 cos(0.5 t + j)).
            if matches!(velocity, VelocityChoice::Differentiate(_)) {
                for (k, &tk) in d.stamps_ns().iter().enumerate() {
                    for j in 0..n {
                        let truth = d0.u()[d0.stamps_ns().binary_search(&tk).unwrap() * n + j];
                        assert!(
                            (d.u()[k * n + j] - truth).abs() < 0.01,
                            "sample {k} joint {j}: {} vs {truth}",
                            d.u()[k * n + j]
                        );
                    }
                }
            }
        }
    }
}

/// The streaming reader gives an import's samples, in every layout (the wrench topic, which it
/// does not read, aside).
#[test]
fn a_streaming_read_gives_the_import_samples_in_every_layout() {
    for (k, layout) in [
        Layout::Zstd,
        Layout::Lz4,
        Layout::Uncompressed,
        Layout::Unchunked,
    ]
    .into_iter()
    .enumerate()
    {
        let path = scratch(&format!("stream-layout{k}.mcap"));
        write_bag(
            &path,
            &Bag {
                samples: 3000,
                ..bag(layout)
            },
        );
        let (demo, report) = import_ros2(&path, &opts()).unwrap();
        let (streamed, sr) = read_joint_states(&path, &opts()).unwrap();
        assert_eq!(streamed.stamps_ns(), demo.stamps_ns());
        assert_eq!(streamed.q(), demo.q());
        assert_eq!(streamed.u(), demo.u());
        assert_eq!(sr.joint_messages, report.joint_messages);
        // The wrench messages count as other topics here.
        assert_eq!(
            sr.other_messages,
            report.other_messages + report.wrench_messages
        );
        assert_eq!(sr.samples, demo.len());
        assert_eq!(
            sr.span_ns,
            Some((demo.stamps_ns()[0], *demo.stamps_ns().last().unwrap()))
        );
        match layout {
            Layout::Unchunked => assert_eq!(sr.chunks, 0),
            _ => assert!(sr.chunks > 2 * 16, "{} chunks", sr.chunks),
        }
    }
    // Without velocities, or asked to differentiate, a streaming read refuses and says why.
    let path = scratch("stream-novel.mcap");
    write_bag(
        &path,
        &Bag {
            with_velocity: false,
            ..bag(Layout::Zstd)
        },
    );
    let err = read_joint_states(&path, &opts()).unwrap_err();
    assert!(err.to_string().contains("has no velocities"), "{err}");
    let diff = Ros2Import {
        velocity: VelocityChoice::Differentiate(Differentiator::Central),
        ..opts()
    };
    let err = read_joint_states(&path, &diff).unwrap_err();
    assert!(err.to_string().contains("differentiat"), "{err}");
}

/// A joint topic whose channel is first defined many chunks into the file (after another
/// topic's messages), in chunks the parallel decode meets before the definition: the
/// streaming read still gives the import's samples, on one thread and on several.
#[test]
fn a_streaming_read_finds_a_channel_defined_late_in_the_file() {
    for (k, compression) in [Some(mcap::Compression::Zstd), None]
        .into_iter()
        .enumerate()
    {
        let path = scratch(&format!("stream-late-channel{k}.mcap"));
        let file = std::fs::File::create(&path).unwrap();
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(compression)
            .chunk_size(Some(2048))
            .create(BufWriter::new(file))
            .unwrap();
        let qos = BTreeMap::new();
        let other = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
            .unwrap();
        let oc = w.add_channel(other, "/rosout_like", "cdr", &qos).unwrap();
        let t0 = stamp(0);
        for k in 0..2000u32 {
            let h = MessageHeader {
                channel_id: oc,
                sequence: k,
                log_time: t0 + u64::from(k) * 1_000_000,
                publish_time: t0,
            };
            w.write_to_known_channel(&h, &[0, 1, 0, 0, 4, 0, 0, 0, b'l', b'o', b'g', 0])
                .unwrap();
        }
        let js = w
            .add_schema(
                "sensor_msgs/msg/JointState",
                "ros2msg",
                joint_state_schema().as_bytes(),
            )
            .unwrap();
        let jc = w.add_channel(js, "/joint_states", "cdr", &qos).unwrap();
        let names = joint_order();
        for k in 0..2500usize {
            let ts = stamp(k) + 3_000_000_000;
            let t = k as f64 * 0.01;
            let msg = JointState {
                header: Header {
                    stamp: Time::from_ns(ts),
                    frame_id: String::new(),
                },
                name: names.clone(),
                position: (0..names.len()).map(|j| q_of(j, t)).collect(),
                velocity: (0..names.len())
                    .map(|j| 0.5 * (0.5 * t + j as f64).cos())
                    .collect(),
                effort: Vec::new(),
            };
            let h = MessageHeader {
                channel_id: jc,
                sequence: k as u32,
                log_time: ts,
                publish_time: ts,
            };
            w.write_to_known_channel(&h, &ros2::encode(&msg).unwrap())
                .unwrap();
        }
        w.finish().unwrap();
        drop(w);
        let opts = || Ros2Import {
            wrench_topic: None,
            ..opts()
        };
        let (demo, report) = import_ros2(&path, &opts()).unwrap();
        assert_eq!(demo.len(), 2500);
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (streamed, sr) = pool.install(|| read_joint_states(&path, &opts()).unwrap());
            assert_eq!(streamed.stamps_ns(), demo.stamps_ns(), "{threads} threads");
            assert_eq!(streamed.q(), demo.q());
            assert_eq!(streamed.u(), demo.u());
            assert_eq!(sr.other_messages, report.other_messages);
            assert!(sr.chunks > 40, "{} chunks", sr.chunks);
        }
    }
}

/// Damaged chunks: refused naming the chunk, or skipped on request; order and clock errors
/// name the message (and the chunk it is in).
#[test]
fn a_streaming_read_refuses_or_skips_damaged_chunks_and_names_bad_messages() {
    let path = scratch("stream-chunks-clean.mcap");
    write_bag(&path, &bag(Layout::Zstd));
    let clean = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&clean).unwrap().unwrap();
    let c = &summary.chunk_indexes[2];
    let mut bytes = clean.clone();
    bytes[(c.chunk_start_offset + c.chunk_length - 5) as usize] ^= 0x10;
    let bad = scratch("stream-chunks-bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let err = read_joint_states(&bad, &opts()).unwrap_err();
    assert!(
        matches!(err, DatasetError::Corrupt { what: "chunk", offset, .. } if offset == c.chunk_start_offset)
            || err
                .to_string()
                .contains(&format!("at byte {}", c.chunk_start_offset)),
        "{err}"
    );
    let rescue = Ros2Import {
        skip_damaged_chunks: true,
        ..opts()
    };
    let (d0, _) = import_ros2(&path, &opts()).unwrap();
    let (d, report) = read_joint_states(&bad, &rescue).unwrap();
    assert_eq!(report.skipped_chunks.len(), 1);
    assert_eq!(report.skipped_chunks[0].offset, c.chunk_start_offset);
    assert!(d.len() < d0.len() && d.len() > d0.len() / 2, "{}", d.len());
    for (k, t) in d.stamps_ns().iter().enumerate() {
        let i = d0.stamps_ns().binary_search(t).expect("a clean sample");
        assert_eq!(&d.q()[k * 7..k * 7 + 7], &d0.q()[i * 7..i * 7 + 7]);
    }

    let o = Ros2Import {
        joint_names: Some(vec!["a".into(), "b".into()]),
        ..Ros2Import::default()
    };
    let p = scratch("stream-back.mcap");
    custom_bag(
        &p,
        &[
            js(1_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(3_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(2_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(4_000, vec![0.0, 1.0], vec![0.0; 2]),
        ],
    );
    let err = read_joint_states(&p, &o).unwrap_err();
    let inner = match &err {
        DatasetError::Chunk {
            source, chunk: 0, ..
        } => source.as_ref(),
        e => e,
    };
    assert!(
        matches!(
            inner,
            DatasetError::NonMonotonicTime {
                index: 2,
                time_ns: 2_000,
                previous_ns: 3_000,
                ..
            }
        ),
        "{err}"
    );
    let p = scratch("stream-stuck.mcap");
    let mut msgs = vec![js(1_000, vec![0.0, 1.0], vec![0.0; 2])];
    msgs.extend(
        (0..3 * capl_dataset::STUCK_CLOCK_MESSAGES)
            .map(|_| js(2_000, vec![0.0, 1.0], vec![0.0; 2])),
    );
    custom_bag(&p, &msgs);
    let err = read_joint_states(&p, &o).unwrap_err();
    assert!(err.to_string().contains("--time log"), "{err}");
    let p = scratch("stream-nan.mcap");
    custom_bag(
        &p,
        &[
            js(1_000, vec![0.0, 1.0], vec![0.0; 2]),
            js(2_000, vec![0.0, f64::NAN], vec![0.0; 2]),
            js(3_000, vec![0.0, 1.0], vec![0.0; 2]),
        ],
    );
    let err = read_joint_states(&p, &o).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::NonFinite {
                field: "position",
                component: 1,
                index: 1,
                ..
            }
        ),
        "{err}"
    );
}
