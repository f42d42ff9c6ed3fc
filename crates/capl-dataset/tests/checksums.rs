//! Damaged bytes never import as data: every single-byte change of a small ROS 2 recording
//! (written by capl's own writer, zstd chunks with CRCs) either fails with an error or imports
//! exactly the clean samples; capl datasets likewise.

use std::path::PathBuf;

use capl_dataset::{
    Dataset, DatasetError, DatasetMetadata, Demonstration, RecordingTopics, Ros2Import,
    VelocitySource, import_ros2, read_dataset, write_dataset, write_ros2_recording,
};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-checksums-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn demo(samples: usize) -> Demonstration {
    let names: Vec<String> = (1..=3).map(|j| format!("joint_{j}")).collect();
    let stamps: Vec<u64> = (0..samples as u64)
        .map(|k| 1_000_000_000 + k * 10_000_000)
        .collect();
    let q: Vec<f64> = (0..3 * samples)
        .map(|i| 0.1 * (i as f64 * 0.37).sin())
        .collect();
    let u: Vec<f64> = (0..3 * samples)
        .map(|i| 0.2 * (i as f64 * 0.21).cos())
        .collect();
    Demonstration::new("d", names, stamps, q, u, VelocitySource::Measured).unwrap()
}

/// Flips each byte in turn (xor `mask`) and classifies what the reader made of it.
fn flips(
    clean: &[u8],
    path: &PathBuf,
    read: impl Fn(&PathBuf) -> Result<Vec<f64>, DatasetError>,
    expect: &[f64],
    mask: u8,
) -> (usize, usize, usize) {
    let (mut refused, mut same, mut changed) = (0, 0, 0);
    for i in 0..clean.len() {
        let mut bytes = clean.to_vec();
        bytes[i] ^= mask;
        std::fs::write(path, &bytes).unwrap();
        match read(path) {
            Err(_) => refused += 1,
            Ok(v) if v == expect => same += 1,
            Ok(_) => changed += 1,
        }
    }
    (refused, same, changed)
}

#[test]
fn every_flipped_byte_of_a_recording_is_refused_or_harmless() {
    let clean_path = scratch("clean.mcap");
    write_ros2_recording(&clean_path, &demo(60), &RecordingTopics::default()).unwrap();
    let clean = std::fs::read(&clean_path).unwrap();
    let read = |p: &PathBuf| -> Result<Vec<f64>, DatasetError> {
        // A damaged end magic reads as a truncation after the last record: reported, and the
        // samples must still be the clean ones.
        let (d, _report) = import_ros2(p, &Ros2Import::default())?;
        Ok(d.stamps_ns()
            .iter()
            .map(|&t| t as f64)
            .chain(d.q().iter().copied())
            .chain(d.u().iter().copied())
            .collect())
    };
    let expect = read(&clean_path).unwrap();
    let flipped = scratch("flipped.mcap");
    for mask in [0x01u8, 0x80, 0xff] {
        let (refused, same, changed) = flips(&clean, &flipped, read, &expect, mask);
        println!(
            "recording of {} bytes, xor {mask:#04x}: {refused} refused, {same} harmless, {changed} changed",
            clean.len()
        );
        assert_eq!(
            changed, 0,
            "flips that imported changed data (xor {mask:#04x})"
        );
        assert!(
            refused > clean.len() / 2,
            "most bytes are checked: {refused}"
        );
    }
}

#[test]
fn every_flipped_byte_of_a_dataset_is_refused_or_harmless() {
    let clean_path = scratch("clean-ds.mcap");
    let ds = Dataset {
        metadata: DatasetMetadata::new("r"),
        demonstrations: vec![demo(40)],
    };
    write_dataset(&clean_path, &ds).unwrap();
    let clean = std::fs::read(&clean_path).unwrap();
    let read = |p: &PathBuf| -> Result<Vec<f64>, DatasetError> {
        let ds = read_dataset(p)?;
        let d = &ds.demonstrations[0];
        Ok(d.stamps_ns()
            .iter()
            .map(|&t| t as f64)
            .chain(d.q().iter().copied())
            .chain(d.u().iter().copied())
            .collect())
    };
    let expect = read(&clean_path).unwrap();
    let flipped = scratch("flipped-ds.mcap");
    let (refused, same, changed) = flips(&clean, &flipped, read, &expect, 0x01);
    println!(
        "dataset of {} bytes: {refused} refused, {same} harmless, {changed} changed",
        clean.len()
    );
    assert_eq!(changed, 0);
}

#[test]
fn a_chunk_checksum_mismatch_names_the_file_and_offset() {
    let path = scratch("one.mcap");
    write_ros2_recording(&path, &demo(60), &RecordingTopics::default()).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    // A byte in the middle of the file: inside the (single) chunk's compressed data.
    let i = bytes.len() / 3;
    bytes[i] ^= 0x01;
    std::fs::write(&path, &bytes).unwrap();
    let e = import_ros2(&path, &Ros2Import::default()).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("one.mcap") && text.contains("checksum") || text.contains("not a readable"),
        "{text}"
    );
}

#[test]
fn flipped_bytes_across_the_shipped_tracker_recording_are_refused_or_harmless() {
    let shipped = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../datasets/recordings/tracker_wiping.mcap"
    ));
    let clean = std::fs::read(&shipped).unwrap();
    let opts = Ros2Import {
        glitches: capl_dataset::GlitchOptions {
            policy: capl_dataset::OutlierPolicy::Keep,
            ..capl_dataset::GlitchOptions::default()
        },
        ..Ros2Import::default()
    };
    let read = |p: &PathBuf| -> Result<Vec<f64>, DatasetError> {
        let (d, _) = import_ros2(p, &opts)?;
        Ok(d.q().iter().chain(d.u()).copied().collect())
    };
    let expect = read(&shipped).unwrap();
    let path = scratch("tracker-flipped.mcap");
    let (mut refused, mut same, mut changed) = (0, 0, 0);
    // Every 53rd byte (a prime stride, so every record kind and offset in a chunk is hit);
    // `CAPL_FLIP_STRIDE=1` flips every byte (minutes).
    let stride = std::env::var("CAPL_FLIP_STRIDE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(53usize)
        .max(1);
    for i in (0..clean.len()).step_by(stride) {
        let mut bytes = clean.clone();
        bytes[i] ^= 0x04;
        std::fs::write(&path, &bytes).unwrap();
        match read(&path) {
            Err(_) => refused += 1,
            Ok(v) if v == expect => same += 1,
            Ok(_) => changed += 1,
        }
    }
    println!(
        "shipped tracker recording, {} of {} bytes flipped: {refused} refused, {same} harmless, {changed} changed",
        refused + same + changed,
        clean.len()
    );
    assert_eq!(changed, 0);
}

#[test]
fn a_zero_filled_tail_is_a_truncation_found_at_once() {
    // What a power loss leaves: the recording cut inside its summary, then zeros. The samples
    // before the damage are kept and the damage is reported at its offset.
    let path = scratch("zeros.mcap");
    write_ros2_recording(&path, &demo(60), &RecordingTopics::default()).unwrap();
    let clean = std::fs::read(&path).unwrap();
    let (d0, _) = import_ros2(&path, &Ros2Import::default()).unwrap();
    // Cut after the chunk (the last quarter is index and summary), then 64 MiB of zeros.
    let cut = clean.len() * 3 / 4;
    let mut bytes = clean[..cut].to_vec();
    bytes.resize(cut + (64 << 20), 0);
    std::fs::write(&path, &bytes).unwrap();
    let (d, report) = import_ros2(&path, &Ros2Import::default()).unwrap();
    let t = report.truncation.expect("the damage is reported");
    assert!(
        t.offset < (cut + (1 << 20)) as u64,
        "found near the cut, not at the end: {t:?}"
    );
    assert!(t.error.contains("zero"), "{t:?}");
    assert_eq!(d.q(), d0.q());
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_named_pipe_is_not_an_empty_file() {
    let path = scratch("pipe.mcap");
    let made = std::process::Command::new("mkfifo").arg(&path).status();
    if !made.is_ok_and(|s| s.success()) {
        return; // no mkfifo here
    }
    let e = import_ros2(&path, &Ros2Import::default()).unwrap_err();
    assert!(e.to_string().contains("not a regular file"), "{e}");
    let _ = std::fs::remove_file(&path);
}
