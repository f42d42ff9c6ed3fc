//! Hostile inputs to `capl import` and `capl kinematics`: each is refused with exit 2 (or, a
//! damaged recording, imported as far as it is intact) and the process's peak memory stays
//! under 64 MB whatever the file claims. Peak memory is the child's maximum resident set size
//! as `wait4` reports it.
#![allow(unsafe_code)] // wait4 and its rusage

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;
use std::process::{Command, Stdio};

use capl_dataset::ros2::{self, Header, JointState, Time, joint_state_schema};
use capl_test_support::{Rng, scratch_dir, workspace_root};

const PEAK_LIMIT_MB: f64 = 64.0;

/// Runs `capl args`, returns (exit code, stderr, peak resident memory in MB).
fn run_measured(args: &[&str]) -> (i32, String, f64) {
    let dir = scratch_dir("hostile-out");
    let err_path = dir.join(format!(
        "stderr-{}",
        std::thread::current()
            .name()
            .unwrap_or("t")
            .replace("::", "-")
    ));
    let err_file = std::fs::File::create(&err_path).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_capl"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(err_file)
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    let mut status = 0;
    // SAFETY: zeroed rusage is a valid value; wait4 fills it for our own child.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `pid` is our child, not yet reaped (we never call `child.wait`).
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    assert_eq!(r, pid, "wait4 failed");
    std::mem::forget(child);
    let code = if libc::WIFEXITED(status) {
        libc::WEXITSTATUS(status)
    } else {
        128 + libc::WTERMSIG(status)
    };
    let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
    // ru_maxrss is in KiB on Linux.
    (code, stderr, usage.ru_maxrss as f64 / 1024.0)
}

fn tracker_args<'a>(file: &'a str, out: &'a str, urdf: &'a str) -> Vec<&'a str> {
    vec![
        "import",
        file,
        "--urdf",
        urdf,
        "--base",
        "world",
        "--tip",
        "fingertip",
        "-o",
        out,
    ]
}

fn js(stamp_ns: u64, k: usize) -> Vec<u8> {
    ros2::encode(&JointState {
        header: Header {
            stamp: Time::from_ns(stamp_ns),
            frame_id: String::new(),
        },
        name: vec!["tracker_x".into(), "tracker_y".into(), "tracker_z".into()],
        position: vec![0.01 * (k % 7) as f64, 0.0, 0.1],
        velocity: vec![0.0; 3],
        effort: vec![],
    })
    .unwrap()
}

/// A recording of `messages` JointState messages, all with one stamp (zstd compresses them
/// to almost nothing), on `channels` channels.
fn forged_recording(path: &Path, messages: usize, channels: usize) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .create(BufWriter::new(file))
        .unwrap();
    let schema = w
        .add_schema(
            "sensor_msgs/msg/JointState",
            "ros2msg",
            joint_state_schema().as_bytes(),
        )
        .unwrap();
    let meta = BTreeMap::new();
    let mut ids = Vec::new();
    for c in 0..channels {
        let topic = if c == 0 {
            "/joint_states".to_owned()
        } else {
            format!("/extra_{c}")
        };
        ids.push(w.add_channel(schema, &topic, "cdr", &meta).unwrap());
    }
    let data = js(1_000_000_000, 0);
    for k in 0..messages {
        let header = mcap::records::MessageHeader {
            channel_id: ids[k % ids.len()],
            sequence: k as u32,
            log_time: 1_000_000_000,
            publish_time: 1_000_000_000,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
}

fn nested_urdf(levels: usize) -> String {
    format!(
        "<robot name=\"r\">{}{}</robot>",
        "<a>".repeat(levels),
        "</a>".repeat(levels)
    )
}

/// Writes the hostile inputs into `dir`. Run in a child process (the test binary itself), so
/// this test process stays small: a child's peak memory as the kernel reports it includes the
/// memory of the process it was spawned from.
fn write_inputs(dir: &Path) {
    // 1.8 M messages with one stamp (a stuck clock), about 50 KB compressed.
    forged_recording(&dir.join("stuck.mcap"), 1_800_000, 1);
    // 65,534 channels (the most an MCAP writer can give ids to).
    forged_recording(&dir.join("channels.mcap"), 70_000, 65_534);
    // A URDF nested 1,000,000 levels, and one of 50 MB.
    std::fs::write(dir.join("deep.urdf"), nested_urdf(1_000_000)).unwrap();
    std::fs::File::create(dir.join("big.urdf"))
        .unwrap()
        .set_len(50 << 20)
        .unwrap();
    // A recording followed by 512 MiB of zeros (sparse: what a power loss leaves).
    let rec = workspace_root().join("datasets/recordings/tracker_wiping.mcap");
    let clean = std::fs::read(&rec).unwrap();
    let zeros = dir.join("zeros.mcap");
    let cut = clean.len() * 3 / 4;
    std::fs::write(&zeros, &clean[..cut]).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&zeros)
        .unwrap()
        .set_len(cut as u64 + (512 << 20))
        .unwrap();
    // Bit flips across the shipped recording, including its chunks' size fields.
    let mut rng = Rng::seeded(11);
    for k in 0..12 {
        let mut bytes = clean.clone();
        let at = rng.below(bytes.len());
        bytes[at] ^= 1 << rng.below(8);
        std::fs::write(dir.join(format!("flip{k}.mcap")), &bytes).unwrap();
    }
}

/// The child process of [`hostile_inputs_are_refused_within_bounded_memory`].
#[test]
#[ignore = "run by hostile_inputs_are_refused_within_bounded_memory in its own process"]
fn write_hostile_inputs() {
    if let Some(dir) = std::env::var_os("CAPL_HOSTILE_DIR") {
        write_inputs(Path::new(&dir));
    }
}

#[test]
fn hostile_inputs_are_refused_within_bounded_memory() {
    let dir = scratch_dir("hostile");
    let written = Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "write_hostile_inputs",
            "--test-threads",
            "1",
        ])
        .env("CAPL_HOSTILE_DIR", &dir)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(written.success(), "writing the inputs failed");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let urdf = workspace_root().join("datasets/robots/tracker_xyz.urdf");
    let urdf = urdf.to_str().unwrap().to_owned();
    let rec = workspace_root().join("datasets/recordings/tracker_wiping.mcap");
    let rec = rec.to_str().unwrap().to_owned();
    let out = path("out.mcap");
    let import = |file: &str, urdf: &str| -> Vec<String> {
        tracker_args(file, &out, urdf)
            .into_iter()
            .map(str::to_owned)
            .collect()
    };
    let mut cases: Vec<(String, Vec<String>)> = vec![
        (
            "1.8 M equal stamps".into(),
            import(&path("stuck.mcap"), &urdf),
        ),
        (
            "65,534 channels".into(),
            import(&path("channels.mcap"), &urdf),
        ),
        (
            "512 MiB zero tail".into(),
            import(&path("zeros.mcap"), &urdf),
        ),
    ];
    for u in ["deep.urdf", "big.urdf"] {
        cases.push((format!("import with {u}"), import(&rec, &path(u))));
        cases.push((
            format!("kinematics on {u}"),
            [
                "kinematics",
                &path(u),
                "--base",
                "world",
                "--tip",
                "fingertip",
                "--q",
                "0,0,0",
            ]
            .map(str::to_owned)
            .to_vec(),
        ));
    }
    for k in 0..12 {
        cases.push((
            format!("bit flip {k}"),
            import(&path(&format!("flip{k}.mcap")), &urdf),
        ));
    }
    let mut worst: f64 = 0.0;
    for (name, args) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, stderr, peak) = run_measured(&args);
        println!("{name}: exit {code}, peak {peak:.1} MB");
        worst = worst.max(peak);
        // The zero tail cuts the recording inside its data: the intact part imports (exit 0)
        // with the damage reported, or too little is left (exit 2).
        let ok = code == 2 || (name.contains("zero tail") && code == 0);
        assert!(ok, "{name}: exit {code}: {stderr}");
        // Refused for what the input is, not for how the command was called.
        assert!(!stderr.contains("Usage:"), "{name}: {stderr}");
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        assert!(
            stderr.len() < 4096,
            "{name}: a {} byte message",
            stderr.len()
        );
        assert!(peak < PEAK_LIMIT_MB, "{name}: peak memory {peak:.1} MB");
    }
    println!(
        "{} hostile inputs, worst peak memory {worst:.1} MB",
        cases.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_measurement_sees_memory() {
    // The measurement itself: a real import of the shipped tracker recording uses a few MB
    // more than nothing, and is below the limit too.
    let dir = scratch_dir("hostile-real");
    let out = dir.join("ok.mcap");
    let urdf = workspace_root().join("datasets/robots/tracker_xyz.urdf");
    let rec = workspace_root().join("datasets/recordings/tracker_wiping.mcap");
    let args = tracker_args(
        rec.to_str().unwrap(),
        out.to_str().unwrap(),
        urdf.to_str().unwrap(),
    );
    let (code, stderr, peak) = run_measured(&args);
    assert_eq!(code, 0, "{stderr}");
    assert!(peak > 1.0 && peak < PEAK_LIMIT_MB, "{peak} MB");
    let _ = std::fs::remove_dir_all(&dir);
}
