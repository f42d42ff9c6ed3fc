//! Streaming reads of long recordings: the samples an import keeps, across many chunks,
//! glitch stretches and thread counts, for a 7-joint arm at 1 kHz and a 3-axis tracker at
//! 50 Hz with jittered stamps, clean and with spikes placed at the reader's block, piece and
//! stretch boundaries.

use std::path::PathBuf;

use capl_dataset::{
    BLOCK_SAMPLES, Demonstration, GlitchOptions, JointBlock, RecordingTopics, Ros2Import,
    STRETCH_SAMPLES, VelocitySource, fold_joint_states, import_ros2, read_joint_states,
    write_ros2_recording,
};
use capl_test_support::Rng;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-streaming-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// `t` samples of `n` smooth joints at `rate_hz` (stamps jittered by up to 20 % below 100 Hz),
/// positions with 1e-5 noise and their measured velocities.
fn recording(n: usize, rate_hz: f64, t: usize, rng: &mut Rng) -> Demonstration {
    let jitter = if rate_hz < 100.0 { 0.2 } else { 0.0 };
    let (mut st, mut q, mut v) = (Vec::new(), Vec::new(), Vec::new());
    let mut time = 0.0;
    let phase: Vec<f64> = (0..n).map(|_| 3.0 * rng.symmetric()).collect();
    for _ in 0..t {
        for j in 0..n {
            let w = 0.3 + 0.1 * j as f64;
            q.push(0.5 * (w * time + phase[j]).sin() + 1e-5 * rng.symmetric());
            v.push(0.5 * w * (w * time + phase[j]).cos() + 1e-3 * rng.symmetric());
        }
        st.push(1_000_000_000 + (time * 1e9).round() as u64);
        time += (1.0 + jitter * rng.symmetric()) / rate_hz;
    }
    let names = (1..=n).map(|j| format!("joint_{j}")).collect();
    Demonstration::new("long", names, st, q, v, VelocitySource::Measured).unwrap()
}

fn opts(n: usize) -> Ros2Import {
    Ros2Import {
        joint_names: Some((1..=n).map(|j| format!("joint_{j}")).collect()),
        glitches: GlitchOptions {
            speed_limits: Some(vec![3.0; n]),
            ..GlitchOptions::default()
        },
        ..Ros2Import::default()
    }
}

/// Adds spikes (a 20-sample-step jump and back) at the given samples.
fn with_spikes(d: &Demonstration, at: &[usize]) -> Demonstration {
    let n = d.dof();
    let mut q = d.q().to_vec();
    for &k in at {
        q[k * n] += 0.4;
    }
    Demonstration::new(
        d.name(),
        d.joint_names().to_vec(),
        d.stamps_ns().to_vec(),
        q,
        d.u().to_vec(),
        VelocitySource::Measured,
    )
    .unwrap()
}

#[test]
fn long_recordings_stream_to_the_samples_an_import_keeps() {
    let reach = GlitchOptions::default().window + GlitchOptions::default().max_stretch + 1;
    for (seed, n, rate, t) in [
        (3u64, 7, 1000.0, 3 * STRETCH_SAMPLES + 5000),
        (8, 3, 50.0, 2 * STRETCH_SAMPLES + 777),
        (21, 2, 500.0, STRETCH_SAMPLES / 2),
    ] {
        let mut rng = Rng::seeded(seed);
        let clean = recording(n, rate, t, &mut rng);
        // Spikes inside, at block and piece boundaries, and where the first stretch ends
        // (its right-hand context), plus one seed-drawn place.
        let mut at: Vec<usize> = vec![
            100,
            BLOCK_SAMPLES - 1,
            BLOCK_SAMPLES,
            STRETCH_SAMPLES - 2,
            STRETCH_SAMPLES + reach / 2,
            t / 2 + (rng.symmetric().abs() * (t / 4) as f64) as usize,
        ];
        at.retain(|&k| k + 1 < t);
        at.sort_unstable();
        at.dedup();
        for (label, demo) in [
            ("clean", clean.clone()),
            ("spiky", with_spikes(&clean, &at)),
        ] {
            let path = scratch(&format!("long-{seed}-{label}.mcap"));
            write_ros2_recording(&path, &demo, &RecordingTopics::default()).unwrap();
            let (imported, ir) = import_ros2(&path, &opts(n)).unwrap();
            let (streamed, sr) = read_joint_states(&path, &opts(n)).unwrap();
            assert_eq!(
                streamed.stamps_ns(),
                imported.stamps_ns(),
                "{label} seed {seed}"
            );
            assert_eq!(streamed.q(), imported.q(), "{label} seed {seed}");
            assert_eq!(streamed.u(), imported.u(), "{label} seed {seed}");
            assert_eq!(
                sr.glitches.dropped, ir.glitches.dropped,
                "{label} seed {seed}"
            );
            assert_eq!(
                sr.glitches.ranges, ir.glitches.ranges,
                "{label} seed {seed}"
            );
            if label == "spiky" {
                assert_eq!(sr.glitches.jumps, at.len(), "{:?}", sr.glitches);
            } else {
                assert!(sr.glitches.is_empty(), "{:?}", sr.glitches);
            }
        }
    }
}

/// A sum folded from the blocks (floating-point addition, so its bits show the grouping) is
/// the same on 1, 2 and 4 threads, and every sample is seen once, in order.
#[test]
fn folds_do_not_depend_on_the_thread_count() {
    let mut rng = Rng::seeded(5);
    let demo = recording(7, 1000.0, 2 * STRETCH_SAMPLES + 1234, &mut rng);
    let path = scratch("threads.mcap");
    write_ros2_recording(&path, &demo, &RecordingTopics::default()).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            fold_joint_states(
                &path,
                &opts(7),
                || (0.0f64, Vec::<usize>::new()),
                |a: &mut (f64, Vec<usize>), b: &JointBlock<'_>| -> capl_dataset::Result<()> {
                    assert!(b.len() <= BLOCK_SAMPLES && !b.is_empty());
                    a.0 +=
                        b.q.iter()
                            .zip(b.u)
                            .map(|(q, u)| q * u + q.sin())
                            .sum::<f64>();
                    a.1.push(b.first);
                    a.1.push(b.len());
                    Ok(())
                },
                |a, b| {
                    a.0 += b.0;
                    a.1.extend(b.1);
                },
            )
            .unwrap()
        })
    };
    let (one, report) = run(1);
    for threads in [2, 4] {
        let (other, _) = run(threads);
        assert_eq!(one.0.to_bits(), other.0.to_bits(), "{threads} threads");
        assert_eq!(one.1, other.1);
    }
    // Blocks tile the kept samples in order.
    let mut next = 0;
    for pair in one.1.chunks(2) {
        assert_eq!(pair[0], next);
        next += pair[1];
    }
    assert_eq!(next, report.samples);
    assert_eq!(report.samples, demo.len());
}

/// A fold's own error comes back as it is, and stops the read.
#[test]
fn a_fold_error_is_returned_as_it_is() {
    let mut rng = Rng::seeded(9);
    let demo = recording(2, 200.0, 3 * BLOCK_SAMPLES, &mut rng);
    let path = scratch("fold-error.mcap");
    write_ros2_recording(&path, &demo, &RecordingTopics::default()).unwrap();
    #[derive(Debug)]
    #[allow(dead_code)] // the payload is for the failure message
    enum Mine {
        Data(capl_dataset::DatasetError),
        Refused(usize),
    }
    impl From<capl_dataset::DatasetError> for Mine {
        fn from(e: capl_dataset::DatasetError) -> Self {
            Self::Data(e)
        }
    }
    // Also on a pool of one thread, where the read waits for decodes queued on that thread.
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let r = pool.install(|| {
            fold_joint_states(
                &path,
                &opts(2),
                || (),
                |_, b: &JointBlock<'_>| {
                    if b.first > 0 {
                        Err(Mine::Refused(b.first))
                    } else {
                        Ok(())
                    }
                },
                |_, ()| {},
            )
        });
        match r {
            Err(Mine::Refused(first)) => assert_eq!(first % BLOCK_SAMPLES, 0),
            other => panic!("{other:?}"),
        }
    }
    // Without joint names a streaming read cannot put joints in chain order.
    let no_names = Ros2Import {
        joint_names: None,
        ..opts(2)
    };
    let r = fold_joint_states(
        &path,
        &no_names,
        || (),
        |_, _| Ok::<_, Mine>(()),
        |_, ()| {},
    );
    assert!(matches!(r, Err(Mine::Data(_))), "{r:?}");
}

/// A capl dataset streams demonstration by demonstration (its topic, glitch detection off):
/// every sample as the dataset holds it, the other demonstrations' chunks passed over by the
/// file's index and their messages still counted; without a sound summary every chunk is read.
#[test]
fn a_capl_dataset_streams_one_demonstration_at_a_time() {
    use capl_dataset::{
        Dataset, DatasetMetadata, read_dataset, read_dataset_header, write_dataset,
    };
    for seed in [5u64, 40] {
        let mut rng = Rng::seeded(seed);
        let lengths = [20_000, 9_000 + seed as usize, 30_000];
        let demonstrations: Vec<Demonstration> = lengths
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                let d = recording(7, 1000.0, t, &mut rng);
                // Spikes an import would have dropped: a dataset's samples are kept as they are.
                let d = if i == 1 {
                    with_spikes(&d, &[100, 5000])
                } else {
                    d
                };
                Demonstration::new(
                    format!("wipe {i}"),
                    d.joint_names().to_vec(),
                    d.stamps_ns().to_vec(),
                    d.q().to_vec(),
                    d.u().to_vec(),
                    VelocitySource::Measured,
                )
                .unwrap()
            })
            .collect();
        let ds = Dataset {
            metadata: DatasetMetadata::new("seven"),
            demonstrations,
        };
        let path = scratch(&format!("dataset-{seed}.mcap"));
        write_dataset(&path, &ds).unwrap();
        assert_eq!(read_dataset(&path).unwrap(), ds);
        let header = read_dataset_header(&path).unwrap();
        assert_eq!(header.metadata, ds.metadata);
        assert_eq!(header.demonstrations.len(), 3);
        let total: usize = lengths.iter().sum();
        let mut chunks = None;
        for (h, d) in header.demonstrations.iter().zip(&ds.demonstrations) {
            assert_eq!(h.name, d.name());
            assert_eq!(h.joint_names, d.joint_names());
            let o = dataset_import(h);
            let (read, report) = read_joint_states(&path, &o).unwrap();
            assert_eq!(read.stamps_ns(), d.stamps_ns(), "{}", h.name);
            assert_eq!(read.q(), d.q());
            assert_eq!(read.u(), d.u());
            assert_eq!(report.glitches.dropped, 0);
            assert!(report.glitches.ranges.is_empty());
            assert_eq!(report.joint_messages, d.len());
            assert_eq!(report.other_messages, total - d.len(), "{}", h.name);
            assert!(report.chunks_passed > 0, "{}: {report:?}", h.name);
            let all = report.chunks + report.chunks_passed;
            assert_eq!(*chunks.get_or_insert(all), all);
        }
        let all = chunks.unwrap();

        // Cut off (no footer, no summary): every chunk before the cut is read, none passed.
        let bytes = std::fs::read(&path).unwrap();
        let cut = scratch(&format!("dataset-{seed}-cut.mcap"));
        std::fs::write(&cut, &bytes[..bytes.len() * 9 / 10]).unwrap();
        let h = &header.demonstrations[0];
        let o = dataset_import(h);
        let (read, report) = read_joint_states(&cut, &o).unwrap();
        assert!(report.truncation.is_some());
        assert_eq!(report.chunks_passed, 0);
        assert_eq!(read.q(), ds.demonstrations[0].q());
        assert!(report.chunks < all && report.chunks > 1, "{report:?}");

        // A summary whose CRC fails is not used for passing over, and the file is refused.
        let mut bad = bytes.clone();
        let at = bytes.len() - 200;
        bad[at] ^= 0x20;
        let damaged = scratch(&format!("dataset-{seed}-summary.mcap"));
        std::fs::write(&damaged, &bad).unwrap();
        let err = read_joint_states(&damaged, &o).unwrap_err();
        assert!(err.to_string().contains("summary"), "{err}");

        // A summary whose chunk index contradicts the chunks' own message indexes (a chunk of
        // the first demonstration indexed as the second's, the summary's CRC cleared) is
        // refused when the chunk would be passed over, not read as fewer samples.
        let lied = scratch(&format!("dataset-{seed}-lied.mcap"));
        std::fs::write(
            &lied,
            relabel_one_chunk(
                &bytes,
                &header.demonstrations[0].joint_topic,
                &header.demonstrations[1].joint_topic,
            ),
        )
        .unwrap();
        let err = read_joint_states(&lied, &o).unwrap_err().to_string();
        assert!(err.contains("contradicts itself"), "{err}");
        assert!(err.contains(&h.joint_topic), "{err}");
    }
}

/// How a dataset demonstration is read as a recording: its topic and joints, every sample kept.
fn dataset_import(h: &capl_dataset::DemonstrationHeader) -> Ros2Import {
    Ros2Import {
        joint_topic: h.joint_topic.clone(),
        joint_names: Some(h.joint_names.clone()),
        glitches: GlitchOptions {
            policy: capl_dataset::OutlierPolicy::Off,
            ..GlitchOptions::default()
        },
        ..Ros2Import::default()
    }
}

/// `bytes` (an MCAP file with a summary) with the first summary chunk index that lists only
/// topic `from`'s channel relabelled as `to`'s, and the summary CRC set to 0 (not checked).
fn relabel_one_chunk(bytes: &[u8], from: &str, to: &str) -> Vec<u8> {
    let u64_at = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
    let u32_at = |b: &[u8], at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    let mut out = bytes.to_vec();
    // Footer: opcode, length, summary start, summary offset start, summary CRC; then magic.
    let footer = bytes.len() - 8 - 29;
    assert_eq!(bytes[footer], 0x02);
    let start = u64_at(bytes, footer + 9) as usize;
    out[footer + 25..footer + 29].copy_from_slice(&[0; 4]);
    let (mut ids, mut at) = (std::collections::HashMap::new(), start);
    let mut chunk_indexes = Vec::new();
    while at < footer {
        let (op, len) = (bytes[at], u64_at(bytes, at + 1) as usize);
        let body = at + 9;
        match op {
            // Channel: id u16, schema id u16, topic (u32 length, bytes), ...
            0x04 => {
                let id = u16::from_le_bytes([bytes[body], bytes[body + 1]]);
                let n = u32_at(bytes, body + 4) as usize;
                let topic = std::str::from_utf8(&bytes[body + 8..body + 8 + n]).unwrap();
                ids.insert(topic.to_owned(), id);
            }
            // Chunk index: 4 u64s, then the message index offsets (u32 byte length,
            // entries of u16 channel id and u64 offset).
            0x08 => chunk_indexes.push(body),
            _ => {}
        }
        at = body + len;
    }
    let (from, to) = (ids[from], ids[to]);
    for body in chunk_indexes {
        let map_len = u32_at(bytes, body + 32) as usize;
        let key = body + 36;
        if map_len == 10 && u16::from_le_bytes([bytes[key], bytes[key + 1]]) == from {
            out[key..key + 2].copy_from_slice(&to.to_le_bytes());
            return out;
        }
    }
    panic!("no chunk index lists only '{from}'");
}
