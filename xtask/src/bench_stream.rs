//! `cargo xtask bench-stream`: learning straight from a long recording, timed end to end
//! (file to written model) with its peak memory. Two recordings of the 7 LWR joints are written
//! at bench time into `target/bench-stream/`, never committed: a joint-space motion under a
//! tilted table (`u = N(q) π(q)` plus noise, capl-dataset's [`RecordingWriter`]) for the read,
//! constant and generic runs, and capl-sim's wiping demonstrator going round a circle on a
//! tilted table for the planar-surface run; the first is also imported into a capl dataset,
//! learnt (constant task) streaming and read whole. Each measurement runs in a fresh process so
//! that its peak resident memory (VmHWM) is the learning's alone.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use capl::dataset::{RecordingTopics, RecordingWriter, Ros2Import, fold_joint_states};
use capl::kinematics::nalgebra::{DMatrix, DVector, Vector3};
use capl::pipeline::{self, LearnConfig, StreamOptions, TaskKind, learn_recordings};
use serde::{Deserialize, Serialize};

/// Options of [`run`].
pub(crate) struct Options {
    pub(crate) minutes: f64,
    pub(crate) rate_hz: f64,
    pub(crate) out: PathBuf,
}

/// One measured run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Measurement {
    /// What was run: `read` (one pass, nothing learnt), `constant`, `generic` or `planar`.
    pub(crate) what: String,
    pub(crate) samples: usize,
    pub(crate) passes: usize,
    pub(crate) seconds: f64,
    pub(crate) threads: usize,
    /// Samples of the recording per second of wall time per thread.
    pub(crate) samples_per_s_per_core: f64,
    /// Peak resident memory of the process (VmHWM).
    pub(crate) peak_bytes: Option<u64>,
    /// Wall time of each pass (what it accumulates, seconds), for the learning runs.
    #[serde(default)]
    pub(crate) pass_seconds: Vec<(String, f64)>,
}

/// The recording's path for these options, written if missing.
fn recording(o: &Options) -> Result<PathBuf, String> {
    std::fs::create_dir_all(&o.out).map_err(|e| format!("{}: {e}", o.out.display()))?;
    let path = o
        .out
        .join(format!("lwr4-{}min-{}hz.mcap", o.minutes, o.rate_hz as u64));
    if path.is_file() {
        return Ok(path);
    }
    let robot = pipeline::robots::lwr4().map_err(|e| e.to_string())?;
    let chain = &robot.chain;
    let n = chain.dof();
    let names: Vec<String> = chain.joint_names().map(str::to_owned).collect();
    let mut w = RecordingWriter::create(&path, &names, &RecordingTopics::default())
        .map_err(|e| e.to_string())?;
    let samples = (o.minutes * 60.0 * o.rate_hz) as usize;
    let dt = 1.0 / o.rate_hz;
    let q0 = DVector::from_row_slice(&[0.0, 0.6, 0.0, -1.3, 0.0, 0.8, 0.0]);
    // A slowly decaying rotation about q0 in joint space, as the policy.
    let s = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 5) as f64 / 5.0 - 0.4);
    let k = (&s - s.transpose()) * 0.8 - DMatrix::identity(n, n) * 0.02;
    let mut q = q0.clone() + DVector::from_fn(n, |i, _| 0.05 * (i as f64).sin());
    let mut data = chain.data();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut noise = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let normal = Vector3::new(0.2, 0.1, 1.0).normalize();
    let e1 = normal.cross(&Vector3::x()).normalize();
    let e2 = normal.cross(&e1);
    let (mut qv, mut uv) = (vec![0.0; n], vec![0.0; n]);
    for t in 0..samples {
        chain
            .tool_features(q.as_slice(), &mut data)
            .map_err(|e| e.to_string())?;
        let j = data.jacobian();
        let a = DMatrix::from_fn(3, n, |r, c| match r {
            0 => normal.x * j[(0, c)] + normal.y * j[(1, c)] + normal.z * j[(2, c)],
            1 => e1.x * j[(3, c)] + e1.y * j[(4, c)] + e1.z * j[(5, c)],
            _ => e2.x * j[(3, c)] + e2.y * j[(4, c)] + e2.z * j[(5, c)],
        });
        let v = &k * (&q - &q0);
        let pinv = a.clone().pseudo_inverse(1e-12).map_err(|e| e.to_string())?;
        let u = &v - &pinv * (&a * &v);
        for i in 0..n {
            qv[i] = q[i];
            uv[i] = u[i] + 1e-4 * noise();
        }
        w.push(1_000_000_000 + (t as f64 * dt * 1e9) as u64, &qv, &uv)
            .map_err(|e| e.to_string())?;
        q += dt * &u;
    }
    w.finish().map_err(|e| e.to_string())?;
    Ok(path)
}

/// The wiping recording's path for these options, written if missing.
fn wiping_recording(o: &Options) -> Result<PathBuf, String> {
    std::fs::create_dir_all(&o.out).map_err(|e| format!("{}: {e}", o.out.display()))?;
    let path = o.out.join(format!(
        "lwr4-wiping-{}min-{}hz.mcap",
        o.minutes, o.rate_hz as u64
    ));
    if path.is_file() {
        return Ok(path);
    }
    let robot = pipeline::robots::lwr4().map_err(|e| e.to_string())?;
    let ds = capl::sim::HumanDemos71 {
        seed: 5,
        count: 1,
        samples: (o.minutes * 60.0 * o.rate_hz) as usize,
        rate_hz: o.rate_hz,
        ..capl::sim::HumanDemos71::default()
    }
    .generate(&robot.chain)
    .map_err(|e| e.to_string())?;
    capl::dataset::write_ros2_recording(&path, &ds.demonstrations[0], &RecordingTopics::default())
        .map_err(|e| e.to_string())?;
    Ok(path)
}

/// The table recording as a capl dataset (imported, then written), written if missing: for
/// learning a dataset streaming against reading it whole.
fn dataset(o: &Options, recording: &Path) -> Result<PathBuf, String> {
    let path = o.out.join(format!(
        "lwr4-{}min-{}hz.capl.mcap",
        o.minutes, o.rate_hz as u64
    ));
    if path.is_file() {
        return Ok(path);
    }
    let robot = pipeline::robots::lwr4().map_err(|e| e.to_string())?;
    let import = pipeline::recording_import(&robot.chain, &Ros2Import::default());
    let (demo, _) = capl::dataset::import_ros2(recording, &import).map_err(|e| e.to_string())?;
    let ds = capl::dataset::Dataset {
        metadata: capl::dataset::DatasetMetadata::new(&robot.info.name),
        demonstrations: vec![demo],
    };
    capl::dataset::write_dataset(&path, &ds).map_err(|e| e.to_string())?;
    Ok(path)
}

/// VmHWM of this process, from `/proc/self/status` (Linux).
pub(crate) fn peak_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// One measurement in this process (`what`: `read`, `constant`, `generic`, `planar`, or of a
/// capl dataset with the constant task `dataset` streaming and `dataset-in-memory` read
/// whole), printed as JSON.
pub(crate) fn measure(what: &str, file: &Path) -> Result<Measurement, String> {
    let robot = pipeline::robots::lwr4().map_err(|e| e.to_string())?;
    let threads = rayon::current_num_threads();
    let start = Instant::now();
    let starts = std::sync::Mutex::new(Vec::<(&'static str, Instant)>::new());
    let (samples, passes) = match what {
        "read" => {
            let import = pipeline::recording_import(&robot.chain, &Ros2Import::default());
            let (count, _) = fold_joint_states(
                file,
                &import,
                || 0usize,
                |a, b| -> Result<(), capl::dataset::DatasetError> {
                    *a += b.len();
                    Ok(())
                },
                |a, b| *a += b,
            )
            .map_err(|e| e.to_string())?;
            (count, 1)
        }
        "constant" | "generic" | "planar" => {
            let cfg = LearnConfig {
                task: match what {
                    "constant" => TaskKind::Constant,
                    "generic" => TaskKind::Generic,
                    _ => TaskKind::PlanarSurface,
                },
                constraints: Some(3),
                ..LearnConfig::default()
            };
            let learned = learn_recordings(
                &robot.info,
                &robot.chain,
                &[file.to_owned()],
                &cfg,
                &StreamOptions::default(),
                &|p| {
                    if let pipeline::Progress::Pass { what, .. } = p
                        && let Ok(mut s) = starts.lock()
                    {
                        s.push((what, Instant::now()));
                    }
                },
            )
            .map_err(|e| e.to_string())?;
            let model = file.with_extension(format!("{what}.json"));
            learned
                .learned
                .model
                .save(&model)
                .map_err(|e| e.to_string())?;
            let samples = learned.reports.iter().map(|(_, r)| r.samples).sum();
            (samples, learned.passes)
        }
        "dataset" | "dataset-in-memory" => {
            let cfg = LearnConfig {
                task: TaskKind::Constant,
                constraints: Some(3),
                ..LearnConfig::default()
            };
            let (learned, passes) = if what == "dataset" {
                let recs = pipeline::Recording::of_dataset(file, &robot.chain)
                    .map_err(|e| e.to_string())?;
                let l = pipeline::learn_streamed(
                    &robot.info,
                    &robot.chain,
                    &recs,
                    &cfg,
                    &StreamOptions::default(),
                    &|_| {},
                )
                .map_err(|e| e.to_string())?;
                (l.learned, l.passes)
            } else {
                let ds = capl::dataset::read_dataset(file).map_err(|e| e.to_string())?;
                let mats = pipeline::demo_mats(&ds, &robot.chain).map_err(|e| e.to_string())?;
                let l = pipeline::learn(&robot.info, &robot.chain, &mats, &cfg)
                    .map_err(|e| e.to_string())?;
                (l, 1)
            };
            let model = file.with_extension(format!("{what}.json"));
            learned.model.save(&model).map_err(|e| e.to_string())?;
            let samples = learned
                .model
                .training
                .demonstrations
                .iter()
                .map(|d| d.samples)
                .sum();
            (samples, passes)
        }
        other => return Err(format!("unknown measurement '{other}'")),
    };
    let seconds = start.elapsed().as_secs_f64();
    let end = Instant::now();
    let starts = starts.into_inner().unwrap_or_default();
    let pass_seconds = starts
        .iter()
        .enumerate()
        .map(|(i, (what, t))| {
            let next = starts.get(i + 1).map_or(end, |n| n.1);
            ((*what).to_owned(), (next - *t).as_secs_f64())
        })
        .collect();
    Ok(Measurement {
        what: what.to_owned(),
        samples,
        passes,
        seconds,
        threads,
        samples_per_s_per_core: samples as f64 / seconds / threads as f64,
        peak_bytes: peak_bytes(),
        pass_seconds,
    })
}

/// The binary the measurements run in: this one when it is optimised, else the release build
/// of xtask (built here), as users run `capl`: the dev profile compiles the workspace's crates at
/// opt-level 1, which leaves the dependencies' generic kernels un-inlined in their loops.
fn measuring_exe() -> Result<PathBuf, String> {
    let me = std::env::current_exe().map_err(|e| e.to_string())?;
    if !cfg!(debug_assertions) {
        return Ok(me);
    }
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(&cargo)
        .args(["build", "--release", "--quiet", "--package", "xtask"])
        .current_dir(crate::workspace_root())
        .status()
        .map_err(|e| format!("cannot run cargo to build the release xtask: {e}"))?;
    if !status.success() {
        return Err(format!("building the release xtask failed ({status})"));
    }
    let release = me
        .parent()
        .and_then(Path::parent)
        .zip(me.file_name())
        .map(|(target, name)| target.join("release").join(name))
        .filter(|p| p.is_file())
        .ok_or_else(|| format!("no release xtask beside {}", me.display()))?;
    println!("measuring with {}", release.display());
    Ok(release)
}

/// Writes the recording if needed, measures each case in its own process, prints a table and
/// writes `bench-stream.json` beside the recording.
pub(crate) fn run(o: &Options) -> Result<Vec<Measurement>, String> {
    let started = Instant::now();
    let file = recording(o)?;
    println!(
        "recording {} ({:.1} MB, written or reused in {:.1} s)",
        file.display(),
        std::fs::metadata(&file).map_or(0.0, |m| m.len() as f64 / 1e6),
        started.elapsed().as_secs_f64()
    );
    let exe = measuring_exe()?;
    let wiping = wiping_recording(o)?;
    println!(
        "recording {} ({:.1} MB, written or reused in {:.1} s)",
        wiping.display(),
        std::fs::metadata(&wiping).map_or(0.0, |m| m.len() as f64 / 1e6),
        started.elapsed().as_secs_f64()
    );
    let dataset = dataset(o, &file)?;
    println!(
        "dataset {} ({:.1} MB, written or reused in {:.1} s)",
        dataset.display(),
        std::fs::metadata(&dataset).map_or(0.0, |m| m.len() as f64 / 1e6),
        started.elapsed().as_secs_f64()
    );
    let mut all = Vec::new();
    for what in [
        "read",
        "constant",
        "generic",
        "planar",
        "dataset",
        "dataset-in-memory",
    ] {
        let input = match what {
            "planar" => &wiping,
            "dataset" | "dataset-in-memory" => &dataset,
            _ => &file,
        };
        let out = Command::new(&exe)
            .args(["bench-stream-run", what])
            .arg(input)
            .output()
            .map_err(|e| format!("cannot run {}: {e}", exe.display()))?;
        if !out.status.success() {
            return Err(format!(
                "{what}: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        let m: Measurement = serde_json::from_slice(&out.stdout)
            .map_err(|e| format!("{what}: unreadable measurement: {e}"))?;
        println!(
            "{:<17} {:>9} samples  {:>2} pass(es)  {:>7.2} s  {:>6.2} M samples/s/core ({} threads)  peak {}",
            m.what,
            m.samples,
            m.passes,
            m.seconds,
            m.samples_per_s_per_core / 1e6,
            m.threads,
            m.peak_bytes
                .map_or_else(|| "n/a".into(), |b| format!("{:.1} MB", b as f64 / 1e6))
        );
        all.push(m);
    }
    let json = serde_json::to_vec_pretty(&all).map_err(|e| e.to_string())?;
    capl::io::write_file(o.out.join("bench-stream.json"), &json).map_err(|e| e.to_string())?;
    Ok(all)
}
