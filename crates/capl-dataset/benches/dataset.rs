//! Dataset benchmarks (divan). Run with `cargo bench -p capl-dataset`.
//!
//! Target (issue "capl-dataset"): decode ≥ 1 M JointState messages (7 joints) per second on one
//! core, measured here end to end: streaming the zstd-chunked file, CDR decoding, joint-order
//! mapping and validation (`import_ros2`).

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::OnceLock;

use capl_dataset::ros2::{self, Header, JointState, Time, joint_state_schema};
use capl_dataset::{Ros2Import, import_ros2};
use divan::{Bencher, black_box};
use mcap::records::MessageHeader;

fn main() {
    divan::main();
}

const MESSAGES: usize = 200_000;

/// A 200 000-message, 7-joint, zstd-chunked ROS 2 recording (written once per process).
fn recording() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let path = std::env::temp_dir().join(format!("capl-bench-{}.mcap", std::process::id()));
        let file = std::fs::File::create(&path).unwrap();
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(Some(mcap::Compression::Zstd))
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
        let names: Vec<String> = (1..=7).map(|j| format!("iiwa_joint_{j}")).collect();
        for k in 0..MESSAGES {
            let t = 1_000_000_000 + k as u64 * 1_000_000;
            let msg = JointState {
                header: Header {
                    stamp: Time::from_ns(t),
                    frame_id: String::new(),
                },
                name: names.clone(),
                position: (0..7).map(|j| (k as f64 * 1e-3 + j as f64).sin()).collect(),
                velocity: (0..7).map(|j| (k as f64 * 1e-3 + j as f64).cos()).collect(),
                effort: vec![],
            };
            let h = MessageHeader {
                channel_id: c,
                sequence: k as u32,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&h, &ros2::encode(&msg).unwrap())
                .unwrap();
        }
        w.finish().unwrap();
        path
    })
}

/// `import_ros2` of the whole recording: divide by 2·10⁵ for the per-message cost.
#[divan::bench(counter = divan::counter::ItemsCount::new(MESSAGES))]
fn import_joint_states_7dof(bencher: Bencher<'_, '_>) {
    let path = recording();
    bencher.bench_local(|| black_box(import_ros2(path, &Ros2Import::default()).unwrap()));
}

/// CDR decoding of one JointState message alone.
#[divan::bench]
fn decode_one_joint_state(bencher: Bencher<'_, '_>) {
    let msg = JointState {
        header: Header {
            stamp: Time::from_ns(5),
            frame_id: String::new(),
        },
        name: (1..=7).map(|j| format!("iiwa_joint_{j}")).collect(),
        position: vec![0.1; 7],
        velocity: vec![0.2; 7],
        effort: vec![],
    };
    let bytes = ros2::encode(&msg).unwrap();
    bencher.bench_local(|| black_box(ros2::decode::<JointState>(black_box(&bytes)).unwrap()));
}
