//! Learning straight from ROS 2 recordings (`learn_recordings`, in passes that keep only sums)
//! gives the model that importing the recordings and learning in memory gives, to rounding: on
//! a 7-joint arm at 1 kHz (constant constraints, one global and locally weighted policies), a
//! 6-joint arm at 100 Hz (table constraints, the generic task), a 3-axis tracker at 50 Hz with
//! jittered stamps, and the shipped recordings; and it does not depend on the thread count.

use std::path::{Path, PathBuf};

use capl::constraint::{ConstraintModel, EstimationOptions, Samples};
use capl::dataset::{
    Demonstration, RecordingTopics, VelocitySource, import_ros2, write_ros2_recording,
};
use capl::kinematics::SerialChain;
use capl::kinematics::nalgebra::{DMatrix, DVector};
use capl::linalg::faer::MatRef;
use capl::pipeline::{
    self, DemoMats, LearnConfig, Progress, Recording, StreamOptions, TaskKind, learn_recordings,
    learn_streamed, recording_import,
};
use capl::policy::{LearnedPolicy, Policy, RobotInfo};
use capl_test_support::Rng;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-stream-learn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn urdf(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../datasets/robots/{name}"))
}

fn chain(file: &str, base: &str, tip: &str) -> (SerialChain, RobotInfo) {
    let c = SerialChain::from_urdf_file(urdf(file), base, tip).unwrap();
    let info = RobotInfo::from_chain(&c, urdf(file)).unwrap();
    (c, info)
}

/// Rows of a constraint for demonstration `d`: a constant random `s x n` matrix, or the
/// table rows at `q` (height along the tool axis at the start, two tilts).
enum Rows {
    Constant(DMatrix<f64>),
    Table,
}

/// The policy common to all demonstrations: a slowly decaying rotation about `q*`,
/// `π(q) = (0.6 S - 0.05 I)(q - q*)` with a seeded skew-symmetric `S`, which keeps exciting
/// the joints the constraint leaves free.
fn policy(n: usize, seed: u64) -> (DMatrix<f64>, DVector<f64>) {
    let mut rng = Rng::seeded(seed);
    let s = DMatrix::from_fn(n, n, |_, _| rng.symmetric());
    let skew = (&s - s.transpose()) * 0.5;
    let k = skew * 0.6 - DMatrix::identity(n, n) * 0.05;
    let star = DVector::from_fn(n, |_, _| 0.2 * rng.symmetric());
    (k, star)
}

/// `t` samples at `rate_hz` (jittered by 20 % below 100 Hz) of `u = N(q) π(q) + noise`
/// ([`policy`]), integrated from `q0`.
fn demo(
    chain: &SerialChain,
    q0: &[f64],
    centre: &[f64],
    rows: &Rows,
    rate_hz: f64,
    t: usize,
    rng: &mut Rng,
) -> Demonstration {
    let n = chain.dof();
    let mut d = chain.data();
    chain.tool_features(q0, &mut d).unwrap();
    let axis = d.z_t();
    let mut q = DVector::from_row_slice(q0);
    let (k, star) = policy(n, 99);
    let star = DVector::from_row_slice(centre) + star;
    let jitter = if rate_hz < 100.0 { 0.2 } else { 0.0 };
    let (mut st, mut qs, mut us) = (Vec::new(), Vec::new(), Vec::new());
    let mut time = 0.0f64;
    for _ in 0..t {
        let a = match rows {
            Rows::Constant(a) => a.clone(),
            Rows::Table => {
                let mut dd = chain.data();
                chain.tool_features(q.as_slice(), &mut dd).unwrap();
                let j = dd.jacobian();
                let e1 = axis
                    .cross(&capl::kinematics::nalgebra::Vector3::x())
                    .normalize();
                let e2 = axis.cross(&e1);
                DMatrix::from_fn(3, n, |r, c| match r {
                    0 => axis.x * j[(0, c)] + axis.y * j[(1, c)] + axis.z * j[(2, c)],
                    1 => e1.x * j[(3, c)] + e1.y * j[(4, c)] + e1.z * j[(5, c)],
                    _ => e2.x * j[(3, c)] + e2.y * j[(4, c)] + e2.z * j[(5, c)],
                })
            }
        };
        let v = &k * (&q - &star);
        let pinv = a.clone().pseudo_inverse(1e-12).unwrap();
        let u = &v - &pinv * (&a * &v);
        for i in 0..n {
            qs.push(q[i]);
            us.push(u[i] + 1e-4 * rng.symmetric());
        }
        st.push(1_000_000_000 + (time * 1e9).round() as u64);
        let dt = (1.0 + jitter * rng.symmetric()) / rate_hz;
        q += dt * &u;
        time += dt;
    }
    let names = chain.joint_names().map(str::to_owned).collect();
    Demonstration::new("demo", names, st, qs, us, VelocitySource::Measured).unwrap()
}

/// Two models agree: every number of their files' JSON (the constraint, the costs, the
/// fields) to 1e-8 of its magnitude (at least 1), except the policy parameters, which are
/// compared by what the data determine of them: the constrained actions `N_d π` at every state
/// of each demonstration `d` (`N_d` its own constraint's null space), to `tol` of the RMS of
/// `N_d u`. Parameters in directions no demonstration excites (and the actions there) move by
/// the rounding of the sums times the normal equations' condition number. Returns the largest
/// relative difference of the constrained actions.
fn same_model(
    chain: &SerialChain,
    a: &LearnedPolicy,
    b: &LearnedPolicy,
    demos: &[Demonstration],
    tol: f64,
) -> f64 {
    // The files' numbers to 1e-8; the constrained actions to `tol`.
    let file_tol = 1e-8;
    // The tests of this file run at once in one process: each comparison its own files.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let (pa, pb) = (
        scratch(&format!("same-model-{call}-a.json")),
        scratch(&format!("same-model-{call}-b.json")),
    );
    a.save(&pa).unwrap();
    b.save(&pb).unwrap();
    let mut va: serde_json::Value = serde_json::from_slice(&std::fs::read(&pa).unwrap()).unwrap();
    let mut vb: serde_json::Value = serde_json::from_slice(&std::fs::read(&pb).unwrap()).unwrap();
    for v in [&mut va, &mut vb] {
        v["policy"]["w"] = serde_json::Value::Null;
    }
    walk(&va, &vb, "", file_tol, &mut 0.0);
    let c = a.constraint_model(chain).unwrap();
    let (pa, pb) = (a.policy(chain).unwrap(), b.policy(chain).unwrap());
    let (pa, pb) = (pa.under(&c).unwrap(), pb.under(&c).unwrap());
    let (mut wa, mut wb) = (pa.workspace(), pb.workspace());
    let n = chain.dof();
    let s = c.s();
    let (mut ua, mut ub, mut np) = (vec![0.0; n], vec![0.0; n], vec![0.0; n * n]);
    let (mut diff, mut norm, mut count) = (0.0f64, 0.0f64, 0usize);
    for d in demos {
        let q = MatRef::from_column_major_slice(d.q(), n, d.len());
        let u = MatRef::from_column_major_slice(d.u(), n, d.len());
        let own = ConstraintModel::fit(
            c.regressor().clone(),
            &[Samples::new(q, u).unwrap()],
            EstimationOptions::with_constraints(s),
        )
        .unwrap();
        let mut ws = own.workspace();
        for (x, uk) in d.q().chunks_exact(n).zip(d.u().chunks_exact(n)) {
            pa.evaluate(&mut wa, x, &mut ua).unwrap();
            pb.evaluate(&mut wb, x, &mut ub).unwrap();
            own.evaluate(&mut ws, x).unwrap();
            ws.null_space_projector(&mut np);
            let (mut e, mut m) = (0.0, 0.0);
            for i in 0..n {
                let row = &np[i * n..(i + 1) * n];
                let de: f64 = (0..n).map(|j| row[j] * (ua[j] - ub[j])).sum();
                let nu: f64 = (0..n).map(|j| row[j] * uk[j]).sum();
                e += de * de;
                m += nu * nu;
            }
            diff = diff.max(e.sqrt());
            norm += m;
            count += 1;
        }
    }
    let rms = (norm / count as f64).sqrt();
    let rel = diff / rms;
    assert!(
        rel <= tol,
        "constrained actions differ by {rel:.1e} of their RMS {rms:.3e}"
    );
    rel
}

fn walk(a: &serde_json::Value, b: &serde_json::Value, at: &str, tol: f64, worst: &mut f64) {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            let d = (x - y).abs() / x.abs().max(y.abs()).max(1.0);
            *worst = worst.max(d);
            assert!(d <= tol, "{at}: {x} vs {y} ({d:.1e} > {tol:.0e})");
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}: lengths");
            for (k, (p, q)) in x.iter().zip(y).enumerate() {
                walk(p, q, &format!("{at}[{k}]"), tol, worst);
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            let keys: Vec<_> = x.keys().collect();
            assert_eq!(keys, y.keys().collect::<Vec<_>>(), "{at}: keys");
            for k in keys {
                walk(&x[k], &y[k], &format!("{at}.{k}"), tol, worst);
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// The recordings written, imported and learnt in memory, and learnt streaming.
fn both(
    chain: &SerialChain,
    info: &RobotInfo,
    demos: &[Demonstration],
    cfg: &LearnConfig,
    label: &str,
) -> (pipeline::Learned, pipeline::StreamLearned) {
    let (a, b) = both_results(chain, info, demos, cfg, label);
    (a.unwrap(), b.unwrap())
}

/// [`both`], each result as it is.
fn both_results(
    chain: &SerialChain,
    info: &RobotInfo,
    demos: &[Demonstration],
    cfg: &LearnConfig,
    label: &str,
) -> (
    capl::Result<pipeline::Learned>,
    capl::Result<pipeline::StreamLearned>,
) {
    let opts = StreamOptions::default();
    let import = recording_import(chain, &opts.import);
    let mut paths = Vec::new();
    let mut imported = Vec::new();
    for (k, d) in demos.iter().enumerate() {
        let p = scratch(&format!("{label}-{k}.mcap"));
        write_ros2_recording(&p, d, &RecordingTopics::default()).unwrap();
        imported.push(import_ros2(&p, &import).unwrap().0);
        paths.push(p);
    }
    let mats: Vec<DemoMats<'_>> = imported.iter().map(|d| DemoMats::of(d).unwrap()).collect();
    let memory = pipeline::learn(info, chain, &mats, cfg);
    let streamed = learn_recordings(info, chain, &paths, cfg, &opts, &|_| {});
    (memory, streamed)
}

#[test]
fn a_seven_joint_arm_with_constant_constraints_at_1_khz() {
    let (c, info) = chain("kuka_lwr4plus.urdf", "lwr_link_0", "wiping_tool_tip");
    for seed in [4u64, 17] {
        let mut rng = Rng::seeded(seed);
        let q0 = [0.1, 0.5, 0.0, -1.2, 0.1, 0.6, 0.0];
        let demos: Vec<Demonstration> = (0..3)
            .map(|_| {
                let a = DMatrix::from_fn(2, 7, |_, _| rng.symmetric());
                demo(&c, &q0, &q0, &Rows::Constant(a), 1000.0, 12_000, &mut rng)
            })
            .collect();
        for local_models in [0, 4] {
            let cfg = LearnConfig {
                task: TaskKind::Constant,
                constraints: Some(2),
                local_models,
                ..LearnConfig::default()
            };
            let (memory, streamed) = both(&c, &info, &demos, &cfg, &format!("lwr-{seed}"));
            let worst = same_model(&c, &memory.model, &streamed.learned.model, &demos, 1e-6);
            eprintln!("seed {seed}, {local_models} local models: actions agree to {worst:.1e}");
            assert_eq!(memory.warnings, streamed.learned.warnings);
            // One pass when the policy's sums follow from the first pass's moments.
            assert_eq!(streamed.passes, if local_models == 0 { 1 } else { 3 });
            for (p, r) in &streamed.reports {
                assert_eq!(r.samples, 12_000, "{}", p.display());
                assert!(r.chunks > 1);
            }
        }
        // The eigenvalue gap chooses s when it is not given: the same s both ways.
        let cfg = LearnConfig {
            task: TaskKind::Constant,
            ..LearnConfig::default()
        };
        let (memory, streamed) = both(&c, &info, &demos, &cfg, &format!("lwr-gap-{seed}"));
        for ((_, a), (_, b)) in memory.diagnoses.iter().zip(&streamed.learned.diagnoses) {
            assert!(a.s >= 2, "{}", a.s);
            assert_eq!(a.s, b.s);
            assert_eq!(a.s_defaulted, b.s_defaulted);
        }
        same_model(&c, &memory.model, &streamed.learned.model, &demos, 1e-6);
    }
}

#[test]
fn a_six_joint_arm_under_tables_and_a_tracker_at_50_hz() {
    let (c, info) = chain("ur5_like.urdf", "base_link", "wiping_tool_tip");
    let mut rng = Rng::seeded(23);
    let q0s = [
        [0.3, -1.2, 1.4, -1.7, -1.5, 0.2],
        [-0.4, -1.0, 1.2, -1.9, -1.4, -0.3],
        [0.1, -1.4, 1.5, -1.4, -1.6, 0.5],
    ];
    let demos: Vec<Demonstration> = q0s
        .iter()
        .map(|q0| demo(&c, q0, &q0s[0], &Rows::Table, 100.0, 1500, &mut rng))
        .collect();
    let cfg = LearnConfig {
        task: TaskKind::Generic,
        ..LearnConfig::default()
    };
    let (memory, streamed) = both(&c, &info, &demos, &cfg, "ur5");
    let worst = same_model(&c, &memory.model, &streamed.learned.model, &demos, 1e-6);
    eprintln!("ur5: actions agree to {worst:.1e}");
    assert_eq!(memory.similarity.len(), 3);
    for (a, b) in memory.similarity.iter().zip(&streamed.learned.similarity) {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= 1e-8 * x.abs().max(1.0), "{x} vs {y}");
        }
    }

    // A 3-axis tracker (n ≤ 3: the in-memory fit takes the fixed-size closed form) at 50 Hz.
    let (c, info) = chain("tracker_xyz.urdf", "world", "fingertip");
    let demos: Vec<Demonstration> = (0..3)
        .map(|_| {
            let a = DMatrix::from_fn(1, 3, |_, _| rng.symmetric());
            demo(
                &c,
                &[0.3, 0.1, 0.2],
                &[0.3, 0.1, 0.2],
                &Rows::Constant(a),
                50.0,
                900,
                &mut rng,
            )
        })
        .collect();
    let cfg = LearnConfig {
        task: TaskKind::Constant,
        constraints: Some(1),
        ..LearnConfig::default()
    };
    let (memory, streamed) = both(&c, &info, &demos, &cfg, "tracker");
    let worst = same_model(&c, &memory.model, &streamed.learned.model, &demos, 1e-6);
    eprintln!("tracker: actions agree to {worst:.1e}");
}

/// Progress counts every sample of every pass; the model is the same on 1 and 3 threads, bit
/// for bit.
#[test]
fn progress_and_thread_counts() {
    let (c, info) = chain("kuka_lwr4plus.urdf", "lwr_link_0", "wiping_tool_tip");
    let mut rng = Rng::seeded(31);
    let q0 = [0.1, 0.5, 0.0, -1.2, 0.1, 0.6, 0.0];
    let mut paths = Vec::new();
    for k in 0..2 {
        let a = DMatrix::from_fn(2, 7, |_, _| rng.symmetric());
        let d = demo(&c, &q0, &q0, &Rows::Constant(a), 1000.0, 20_000, &mut rng);
        let p = scratch(&format!("threads-{k}.mcap"));
        write_ros2_recording(&p, &d, &RecordingTopics::default()).unwrap();
        paths.push(p);
    }
    let cfg = LearnConfig {
        task: TaskKind::Constant,
        constraints: Some(2),
        local_models: 3,
        ..LearnConfig::default()
    };
    let run =
        |threads: usize| {
            let seen = std::sync::atomic::AtomicUsize::new(0);
            let passes = std::sync::Mutex::new(Vec::new());
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let out =
                pool.install(|| {
                    learn_recordings(&info, &c, &paths, &cfg, &StreamOptions::default(), &|p| {
                        match p {
                            Progress::Samples(k) => {
                                seen.fetch_add(k, std::sync::atomic::Ordering::Relaxed);
                            }
                            Progress::Pass { pass, .. } => passes.lock().unwrap().push(pass),
                        }
                    })
                    .unwrap()
                });
            (out, seen.into_inner(), passes.into_inner().unwrap())
        };
    let (one, seen, passes) = run(1);
    assert_eq!(seen, 3 * 40_000);
    assert_eq!(passes, vec![1, 2, 3]);
    let (three, _, _) = run(3);
    let (a, b) = (scratch("t1.json"), scratch("t3.json"));
    one.learned.model.save(&a).unwrap();
    three.learned.model.save(&b).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

/// What only the in-memory path does is refused, saying what to do.
#[test]
fn what_streaming_does_not_do_is_refused() {
    let (c, info) = chain("kuka_lwr4plus.urdf", "lwr_link_0", "wiping_tool_tip");
    let p = scratch("refused.mcap");
    let mut rng = Rng::seeded(2);
    let a = DMatrix::from_fn(2, 7, |_, _| rng.symmetric());
    let q0 = [0.1, 0.5, 0.0, -1.2, 0.1, 0.6, 0.0];
    let d = demo(&c, &q0, &q0, &Rows::Constant(a), 100.0, 300, &mut rng);
    write_ros2_recording(&p, &d, &RecordingTopics::default()).unwrap();
    for cfg in [
        LearnConfig {
            constraint_local_models: 4,
            ..LearnConfig::default()
        },
        LearnConfig {
            task: TaskKind::Constant,
            robust: Some(capl::constraint::RobustLoss::Huber),
            ..LearnConfig::default()
        },
    ] {
        let err = learn_recordings(
            &info,
            &c,
            std::slice::from_ref(&p),
            &cfg,
            &StreamOptions::default(),
            &|_| {},
        )
        .unwrap_err();
        assert!(err.to_string().contains("capl import"), "{err}");
    }
}

/// One statistics file per recording (as separate jobs write them, each after `after`),
/// written next to it with extension `ext` and read back.
fn stats_jobs(
    info: &RobotInfo,
    c: &SerialChain,
    paths: &[PathBuf],
    cfg: &LearnConfig,
    after: &[(PathBuf, pipeline::StatsFile)],
    ext: &str,
) -> Vec<(PathBuf, pipeline::StatsFile)> {
    stats_jobs_with(info, c, paths, cfg, &StreamOptions::default(), after, ext)
}

/// [`stats_jobs`] reading with `opts`.
fn stats_jobs_with(
    info: &RobotInfo,
    c: &SerialChain,
    paths: &[PathBuf],
    cfg: &LearnConfig,
    opts: &StreamOptions,
    after: &[(PathBuf, pipeline::StatsFile)],
    ext: &str,
) -> Vec<(PathBuf, pipeline::StatsFile)> {
    paths
        .iter()
        .map(|p| {
            let one = std::slice::from_ref(p);
            let (s, _) =
                pipeline::recording_stats(info, c, one, cfg, opts, after, &|_| {}).unwrap();
            let f = p.with_extension(ext);
            s.save(&f).unwrap();
            (f.clone(), pipeline::StatsFile::load(&f).unwrap())
        })
        .collect()
}

/// Statistics files, one per recording (one job each), merged: the model learnt from the
/// recordings directly, to the bit; other settings, another robot, another version and a task
/// that needs more passes are refused by name.
#[test]
fn statistics_files_merge_to_the_streaming_model() {
    use capl::pipeline::{StatsFile, learn_from_stats, recording_stats};
    let (c, info) = chain("kuka_lwr4plus.urdf", "lwr_link_0", "wiping_tool_tip");
    let mut rng = Rng::seeded(41);
    let q0 = [0.1, 0.5, 0.0, -1.2, 0.1, 0.6, 0.0];
    let mut paths = Vec::new();
    for k in 0..3 {
        let a = DMatrix::from_fn(2, 7, |_, _| rng.symmetric());
        let d = demo(
            &c,
            &q0,
            &q0,
            &Rows::Constant(a),
            500.0,
            9000 + 1000 * k,
            &mut rng,
        );
        let p = scratch(&format!("stats-{k}.mcap"));
        write_ros2_recording(&p, &d, &RecordingTopics::default()).unwrap();
        paths.push(p);
    }
    let cfg = LearnConfig {
        task: TaskKind::Constant,
        constraints: Some(2),
        ..LearnConfig::default()
    };
    let opts = StreamOptions::default();
    let direct = learn_recordings(&info, &c, &paths, &cfg, &opts, &|_| {}).unwrap();
    // One file per recording, as separate jobs would write them, read back.
    let parts = stats_jobs(&info, &c, &paths, &cfg, &[], "capl-stats");
    let merged = learn_from_stats(&info, &c, &parts, &cfg).unwrap();
    let (a, b) = (scratch("direct.json"), scratch("merged.json"));
    direct.learned.model.save(&a).unwrap();
    merged.model.save(&b).unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

    let refused = |cfg: &LearnConfig, parts: &[(PathBuf, StatsFile)], needle: &str| {
        let err = learn_from_stats(&info, &c, parts, cfg)
            .unwrap_err()
            .to_string();
        assert!(err.contains(needle), "{err}");
    };
    refused(
        &LearnConfig {
            with_task: true,
            ..cfg.clone()
        },
        &parts,
        "do not merge",
    );
    let mut other = parts.clone();
    other[1].1.robot.urdf_sha256 = "0".repeat(64);
    refused(&cfg, &other, "was made on robot");
    let generic = LearnConfig {
        task: TaskKind::Generic,
        ..cfg.clone()
    };
    let g = recording_stats(&info, &c, &paths[..1], &generic, &opts, &[], &|_| {})
        .unwrap()
        .0;
    refused(&generic, &[(paths[0].clone(), g)], "takes 2 rounds");
    // Another version is refused naming it; a damaged file too.
    let f = scratch("v1.capl-stats");
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&parts[0].0).unwrap()).unwrap();
    v["version"] = 1.into();
    std::fs::write(&f, serde_json::to_vec(&v).unwrap()).unwrap();
    let err = StatsFile::load(&f).unwrap_err().to_string();
    assert!(err.contains("version 1"), "{err}");
    let bytes = std::fs::read(&parts[0].0).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() / 2]).unwrap();
    assert!(StatsFile::load(&f).is_err());
}

/// A task whose policy needs each recording's constraint first, in rounds of statistics files
/// (each round one job per recording, each job after the earlier rounds' files): the model
/// learnt from the recordings directly, to the byte. On a 6-joint arm under tables at 100 Hz
/// with jittered stamps: the generic task with one global model (two rounds), with local models
/// and with a task `b ≠ 0` (three); files made after other files or options, missing or doubled
/// recordings, a recording the first round did not see and a round too many are refused by
/// name.
#[test]
fn later_rounds_in_files_give_the_streaming_model() {
    use capl::pipeline::{Round, StatsFile, learn_from_stats, recording_stats};
    let (c, info) = chain("ur5_like.urdf", "base_link", "wiping_tool_tip");
    let q0s = [
        [0.3, -1.2, 1.4, -1.7, -1.5, 0.2],
        [-0.4, -1.0, 1.2, -1.9, -1.4, -0.3],
        [0.1, -1.4, 1.5, -1.4, -1.6, 0.5],
    ];
    let opts = StreamOptions::default();
    for (seed, cfg, rounds) in [
        (
            5,
            LearnConfig {
                task: TaskKind::Generic,
                ..LearnConfig::default()
            },
            2,
        ),
        (
            6,
            LearnConfig {
                task: TaskKind::Generic,
                local_models: 3,
                seed: 4,
                ..LearnConfig::default()
            },
            3,
        ),
        (
            7,
            LearnConfig {
                task: TaskKind::Generic,
                with_task: true,
                constraints: Some(3),
                ..LearnConfig::default()
            },
            3,
        ),
    ] {
        let mut rng = Rng::seeded(seed);
        let paths: Vec<PathBuf> = q0s
            .iter()
            .enumerate()
            .map(|(k, q0)| {
                let d = demo(&c, q0, &q0s[0], &Rows::Table, 80.0, 700 + 100 * k, &mut rng);
                let p = scratch(&format!("rounds-{seed}-{k}.mcap"));
                write_ros2_recording(&p, &d, &RecordingTopics::default()).unwrap();
                p
            })
            .collect();
        let direct = learn_recordings(&info, &c, &paths, &cfg, &opts, &|_| {}).unwrap();
        assert_eq!(direct.passes, rounds);
        // A round: one job per recording, each file written and read back.
        let round = |r: usize, after: &[(PathBuf, StatsFile)]| -> Vec<(PathBuf, StatsFile)> {
            let files = stats_jobs(&info, &c, &paths, &cfg, after, &format!("r{r}.capl-stats"));
            assert!(files.iter().all(|(_, f)| f.round_number() == r));
            files
        };
        let err = |files: &[(PathBuf, StatsFile)], cfg: &LearnConfig| {
            learn_from_stats(&info, &c, files, cfg)
                .unwrap_err()
                .to_string()
        };
        let mut files = round(1, &[]);
        let first = files.clone();
        let e = err(&files, &cfg);
        assert!(e.contains(&format!("takes {rounds} rounds")), "{e}");
        files.extend(round(2, &first));
        if rounds == 3 {
            let e = err(&files, &cfg);
            assert!(e.contains("takes 3 rounds"), "{e}");
            let earlier = files.clone();
            files.extend(round(3, &earlier));
        } else {
            // No third round: asked for, it is refused.
            let e = recording_stats(&info, &c, &paths[..1], &cfg, &opts, &files, &|_| {})
                .unwrap_err()
                .to_string();
            assert!(e.contains("takes 2 round(s)"), "{e}");
        }
        let merged = learn_from_stats(&info, &c, &files, &cfg).unwrap();
        let (a, b) = (scratch("rounds-direct.json"), scratch("rounds-merged.json"));
        direct.learned.model.save(&a).unwrap();
        merged.model.save(&b).unwrap();
        assert_eq!(
            std::fs::read(&a).unwrap(),
            std::fs::read(&b).unwrap(),
            "{} rounds, seed {seed}",
            rounds
        );
        // The later rounds' files in another order merge the same (matched by name).
        let mut shuffled = first.clone();
        shuffled.extend(files[3..].iter().rev().cloned());
        let again = learn_from_stats(&info, &c, &shuffled, &cfg).unwrap();
        again.model.save(&b).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

        // Round-2 sums made after the first round's files in another order (other recording
        // indices for the k-means sample, another similarity) are refused, as are other
        // options, a missing and a doubled recording.
        let mut other_order = first.clone();
        other_order.swap(0, 1);
        let late = recording_stats(&info, &c, &paths[..1], &cfg, &opts, &other_order, &|_| {})
            .unwrap()
            .0;
        let mut mixed = files.clone();
        mixed[3].1 = late;
        assert!(
            err(&mixed, &cfg).contains("made after other"),
            "{}",
            err(&mixed, &cfg)
        );
        let e = err(
            &files,
            &LearnConfig {
                constraints: Some(2),
                ..cfg.clone()
            },
        );
        assert!(e.contains("made after other"), "{e}");
        let mut missing = files.clone();
        missing.remove(4);
        let e = err(&missing, &cfg);
        assert!(e.contains("missing") && e.contains("rounds-"), "{e}");
        let mut doubled = files.clone();
        doubled.push(files[3].clone());
        let e = err(&doubled, &cfg);
        assert!(e.contains("give each once"), "{e}");
        // A recording the first round did not see.
        let e = recording_stats(&info, &c, &paths[..1], &cfg, &opts, &first[1..], &|_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("is not among the first round"), "{e}");
        // A first round that holds one recording twice: later rounds could not tell them apart.
        let mut twice = first.clone();
        twice.push(first[0].clone());
        let e = recording_stats(&info, &c, &paths[..1], &cfg, &opts, &twice, &|_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("two recordings named"), "{e}");
        assert!(files.iter().any(|(_, f)| f.round == Round::Policy));
    }
}

/// The planar-surface task (§4, the paper's wiping case) streams to the in-memory model: the
/// plane frame and origin, the common circle of eq 39 and each recording's own, the κ-only fit,
/// the attraction from each recording's wander, γ with κ held, and the costs. On simulated
/// wiping at 500 Hz (one model with and without η joints, b ≠ 0, local models) and a
/// joint-space wander under tables on a 6-joint arm (no loop: the cubic κ of eq 39).
#[test]
fn the_planar_surface_task_streams_to_the_imported_model() {
    use capl::pipeline::KappaChoice;
    let robot = pipeline::robots::lwr4().unwrap();
    let (c, info) = (&robot.chain, &robot.info);
    for seed in [3u64, 8] {
        let ds = capl::sim::HumanDemos71 {
            seed,
            count: 3,
            samples: 2500,
            rate_hz: 500.0,
            ..capl::sim::HumanDemos71::default()
        }
        .generate(c)
        .unwrap();
        let demos = &ds.demonstrations;
        for (label, cfg, passes) in [
            ("circle", LearnConfig::default(), 4),
            (
                "eta",
                LearnConfig {
                    eta: vec![0, 2, 6],
                    ..LearnConfig::default()
                },
                5,
            ),
            (
                "task",
                LearnConfig {
                    with_task: true,
                    ..LearnConfig::default()
                },
                4,
            ),
            (
                "local",
                LearnConfig {
                    local_models: 3,
                    eta: vec![0, 6],
                    ..LearnConfig::default()
                },
                4,
            ),
        ] {
            let (memory, streamed) = both(c, info, demos, &cfg, &format!("wipe-{seed}-{label}"));
            let worst = same_model(c, &memory.model, &streamed.learned.model, demos, 1e-6);
            eprintln!("wiping seed {seed}, {label}: actions agree to {worst:.1e}");
            assert_eq!(memory.warnings, streamed.learned.warnings, "{label}");
            assert_eq!(streamed.passes, passes, "{label}");
            let spec = serde_json::to_value(&streamed.learned.model.policy).unwrap();
            let kappa = if cfg.local_models > 0 {
                "linear"
            } else {
                "circle"
            };
            assert_eq!(spec["kappa"], kappa, "{label}");
        }
    }

    let (c, info) = chain("ur5_like.urdf", "base_link", "wiping_tool_tip");
    let mut rng = Rng::seeded(5);
    let q0s = [
        [0.3, -1.2, 1.4, -1.7, -1.5, 0.2],
        [-0.4, -1.0, 1.2, -1.9, -1.4, -0.3],
    ];
    let demos: Vec<Demonstration> = q0s
        .iter()
        .map(|q0| demo(&c, q0, &q0s[0], &Rows::Table, 100.0, 1200, &mut rng))
        .collect();
    for kappa in [KappaChoice::Auto, KappaChoice::Circle, KappaChoice::Cubic] {
        let cfg = LearnConfig {
            kappa: Some(kappa),
            ..LearnConfig::default()
        };
        let label = format!("ur5-{}", kappa.name());
        let (memory, streamed) = match both_results(&c, &info, &demos, &cfg, &label) {
            (Ok(m), Ok(s)) => (m, s),
            // A path that is not a loop about a circle: the same refusal both ways.
            (Err(a), Err(b)) => {
                assert_eq!(a.to_string(), b.to_string());
                eprintln!("ur5 {}: both refuse: {a}", kappa.name());
                continue;
            }
            (a, b) => panic!("{label}: {:?} vs {:?}", a.err(), b.err()),
        };
        let worst = same_model(&c, &memory.model, &streamed.learned.model, &demos, 1e-6);
        eprintln!("ur5 {}: actions agree to {worst:.1e}", kappa.name());
        assert_eq!(memory.warnings, streamed.learned.warnings);
        let spec = serde_json::to_value(&streamed.learned.model.policy).unwrap();
        assert_eq!(
            spec["kappa"],
            serde_json::to_value(&memory.model.policy).unwrap()["kappa"]
        );
    }
}

/// A path that is not a loop, with κ chosen automatically: the common circle fails its
/// coverage in the κ pass, and both paths fall back to the cubic κ with the same warning.
#[test]
fn a_stroke_falls_back_to_the_cubic_kappa_both_ways() {
    let (c, info) = chain("ur5_like.urdf", "base_link", "wiping_tool_tip");
    for seed in [5u64, 6] {
        let mut rng = Rng::seeded(seed);
        let q0 = [0.3, -1.2, 1.4, -1.7, -1.5, 0.2];
        let demos = vec![demo(&c, &q0, &q0, &Rows::Table, 100.0, 1200, &mut rng)];
        let cfg = LearnConfig::default();
        let (memory, streamed) = both(&c, &info, &demos, &cfg, &format!("stroke-{seed}"));
        same_model(&c, &memory.model, &streamed.learned.model, &demos, 1e-6);
        assert_eq!(memory.warnings, streamed.learned.warnings);
        assert!(
            streamed
                .learned
                .warnings
                .iter()
                .any(|w| w.contains("cubic")),
            "{:?}",
            streamed.learned.warnings
        );
        let spec = serde_json::to_value(&streamed.learned.model.policy).unwrap();
        assert_eq!(spec["kappa"], "cubic");
        // Constraints, moments, the circle's κ pass, the cubic κ pass, costs.
        assert_eq!(streamed.passes, 5);
    }
}

/// A wander that has not decorrelated within the lags of one pass gets further passes, and the
/// model is the one of a single window (the in-memory model).
#[test]
fn wander_windows_continue_over_further_passes() {
    let robot = pipeline::robots::lwr4().unwrap();
    let (c, info) = (&robot.chain, &robot.info);
    for seed in [11u64, 12] {
        let ds = capl::sim::HumanDemos71 {
            seed,
            count: 2,
            samples: 1500,
            rate_hz: 250.0,
            ..capl::sim::HumanDemos71::default()
        }
        .generate(c)
        .unwrap();
        let demos = &ds.demonstrations;
        let cfg = LearnConfig::default();
        let (memory, one) = both(c, info, demos, &cfg, &format!("windows-{seed}"));
        assert_eq!(one.passes, 4);
        let paths: Vec<PathBuf> = (0..demos.len())
            .map(|k| scratch(&format!("windows-{seed}-{k}.mcap")))
            .collect();
        let opts = StreamOptions {
            wander_lags: 3,
            ..StreamOptions::default()
        };
        let many = learn_recordings(info, c, &paths, &cfg, &opts, &|_| {}).unwrap();
        assert!(many.passes > 5, "{} passes", many.passes);
        same_model(c, &memory.model, &many.learned.model, demos, 1e-6);
        let (a, b) = (one.learned.model.policy, many.learned.model.policy);
        let (a, b) = (
            serde_json::to_value(&a).unwrap(),
            serde_json::to_value(&b).unwrap(),
        );
        for (x, y) in a["w"]
            .as_array()
            .unwrap()
            .iter()
            .zip(b["w"].as_array().unwrap())
        {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() <= 1e-9 * x.abs().max(1e-3), "{x} vs {y}");
        }
    }
}

/// First-round files merged into one (each recording's sample of states cut to what the merged
/// sample keeps), then later rounds after the merged file: the model learnt from the
/// recordings directly, to the byte; the merged file holds no more states than the cap, the
/// parts more; round-2 files made after the merged file do not merge with the parts.
#[test]
fn merged_first_round_files_give_the_same_model() {
    use capl::pipeline::{learn_from_stats, merge_stats};
    let (c, info) = chain("ur5_like.urdf", "base_link", "wiping_tool_tip");
    let q0s = [
        [0.3, -1.2, 1.4, -1.7, -1.5, 0.2],
        [-0.4, -1.0, 1.2, -1.9, -1.4, -0.3],
        [0.1, -1.4, 1.5, -1.4, -1.6, 0.5],
    ];
    for (seed, reservoir) in [(21u64, 300usize), (22, 517)] {
        let mut rng = Rng::seeded(seed);
        let paths: Vec<PathBuf> = q0s
            .iter()
            .enumerate()
            .map(|(k, q0)| {
                let d = demo(&c, q0, &q0s[0], &Rows::Table, 90.0, 600 + 50 * k, &mut rng);
                let p = scratch(&format!("merge-{seed}-{k}.mcap"));
                write_ros2_recording(&p, &d, &RecordingTopics::default()).unwrap();
                p
            })
            .collect();
        let cfg = LearnConfig {
            task: TaskKind::Generic,
            local_models: 4,
            seed,
            ..LearnConfig::default()
        };
        let opts = StreamOptions {
            reservoir,
            ..StreamOptions::default()
        };
        let direct = learn_recordings(&info, &c, &paths, &cfg, &opts, &|_| {}).unwrap();
        let parts = stats_jobs_with(&info, &c, &paths, &cfg, &opts, &[], "m1.capl-stats");
        let kept = |f: &pipeline::StatsFile| -> usize {
            f.recordings.iter().map(|r| r.reservoir.len()).sum()
        };
        assert!(parts.iter().map(|(_, f)| kept(f)).sum::<usize>() > reservoir);
        let merged = merge_stats(&parts).unwrap();
        assert_eq!(kept(&merged), reservoir);
        let m = scratch(&format!("merge-{seed}.capl-stats"));
        merged.save(&m).unwrap();
        let mut files = vec![(m.clone(), pipeline::StatsFile::load(&m).unwrap())];
        files.extend(stats_jobs_with(
            &info,
            &c,
            &paths,
            &cfg,
            &opts,
            &files,
            "m2.capl-stats",
        ));
        let r3 = stats_jobs_with(&info, &c, &paths, &cfg, &opts, &files, "m3.capl-stats");
        files.extend(r3);
        let model = learn_from_stats(&info, &c, &files, &cfg).unwrap();
        let (a, b) = (scratch("merge-direct.json"), scratch("merge-files.json"));
        direct.learned.model.save(&a).unwrap();
        model.model.save(&b).unwrap();
        assert_eq!(
            std::fs::read(&a).unwrap(),
            std::fs::read(&b).unwrap(),
            "seed {seed}"
        );
        // Round-2 files made after the merged file do not merge with the parts.
        let mut mixed = parts.clone();
        mixed.extend(files[1..].iter().cloned());
        let e = learn_from_stats(&info, &c, &mixed, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("made after other"), "{e}");
        // Round-2 and round-3 files merge per round too, and the merged files give the model.
        let (r2, r3) = (
            merge_stats(&files[1..4]).unwrap(),
            merge_stats(&files[4..]).unwrap(),
        );
        assert_eq!((r2.policy.len(), r3.costs.len()), (3, 3));
        let few = [files[0].clone(), (m.clone(), r2), (m.clone(), r3)];
        learn_from_stats(&info, &c, &few, &cfg)
            .unwrap()
            .model
            .save(&b)
            .unwrap();
        assert_eq!(
            std::fs::read(&a).unwrap(),
            std::fs::read(&b).unwrap(),
            "seed {seed}"
        );
        // Files of two rounds do not merge.
        let e = merge_stats(&files[..2]).unwrap_err().to_string();
        assert!(e.contains("merge files of one round"), "{e}");
    }
}

/// The planar-surface task's passes in statistics files, one job per recording and pass, each
/// after the earlier passes' files, until the merge stops asking for another: the model learnt
/// from the recordings directly, to the byte, in as many passes. On simulated wiping at 500 Hz
/// (the circle, η joints) and at 250 Hz with a short wander window (further wander passes for
/// the recordings that need them); a pass file given twice and files made under other options
/// are refused by name.
#[test]
fn planar_passes_in_files_give_the_streaming_model() {
    use capl::PipelineError;
    use capl::pipeline::{KappaChoice, learn_from_stats};
    let robot = pipeline::robots::lwr4().unwrap();
    let (c, info) = (&robot.chain, &robot.info);
    let short = StreamOptions {
        wander_lags: 3,
        ..StreamOptions::default()
    };
    let cases = [
        (
            3u64,
            500.0,
            3,
            LearnConfig::default(),
            StreamOptions::default(),
        ),
        (
            8,
            500.0,
            3,
            LearnConfig {
                eta: vec![0, 2, 6],
                ..LearnConfig::default()
            },
            StreamOptions::default(),
        ),
        (11, 250.0, 2, LearnConfig::default(), short),
    ];
    for (seed, rate_hz, count, cfg, opts) in cases {
        let ds = capl::sim::HumanDemos71 {
            seed,
            count,
            samples: 1500,
            rate_hz,
            ..capl::sim::HumanDemos71::default()
        }
        .generate(c)
        .unwrap();
        let paths: Vec<PathBuf> = ds
            .demonstrations
            .iter()
            .enumerate()
            .map(|(k, d)| {
                let p = scratch(&format!("planar-files-{seed}-{k}.mcap"));
                write_ros2_recording(&p, d, &RecordingTopics::default()).unwrap();
                p
            })
            .collect();
        let direct = learn_recordings(info, c, &paths, &cfg, &opts, &|_| {}).unwrap();
        let mut files = stats_jobs_with(info, c, &paths, &cfg, &opts, &[], "p1.capl-stats");
        let mut passes = 1;
        let merged = loop {
            match learn_from_stats(info, c, &files, &cfg) {
                Ok(l) => break l,
                Err(PipelineError::RoundNeeded(msg)) => {
                    passes += 1;
                    assert!(msg.contains(&format!("pass {passes} (")), "{msg}");
                    let ext = format!("p{passes}.capl-stats");
                    let more = stats_jobs_with(info, c, &paths, &cfg, &opts, &files, &ext);
                    files.extend(more);
                }
                Err(e) => panic!("seed {seed}: {e}"),
            }
            assert!(passes <= direct.passes, "seed {seed}: {passes} passes");
        };
        assert_eq!(passes, direct.passes, "seed {seed}");
        let (a, b) = (scratch("planar-direct.json"), scratch("planar-merged.json"));
        direct.learned.model.save(&a).unwrap();
        merged.model.save(&b).unwrap();
        assert_eq!(
            std::fs::read(&a).unwrap(),
            std::fs::read(&b).unwrap(),
            "seed {seed}, {passes} passes"
        );
        if seed == 11 {
            assert!(passes > 4, "{passes} passes");
        }
        // A pass file given twice, and the files under another κ choice, are refused.
        let mut doubled = files.clone();
        doubled.push(files[count].clone());
        let e = learn_from_stats(info, c, &doubled, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("give each once"), "{e}");
        let other = LearnConfig {
            kappa: Some(KappaChoice::Cubic),
            ..cfg.clone()
        };
        let e = learn_from_stats(info, c, &files, &other)
            .unwrap_err()
            .to_string();
        assert!(e.contains("made after other"), "{e}");
    }
}

/// A recording that changes between passes (still being written, or replaced) would mix the
/// sums of two recordings: refused, naming it, for each task that reads it again.
#[test]
fn a_recording_that_changes_between_passes_is_refused() {
    let (c, info) = chain("ur5_like.urdf", "base_link", "wiping_tool_tip");
    let mut rng = Rng::seeded(9);
    let q0 = [0.3, -1.2, 1.4, -1.7, -1.5, 0.2];
    let short = demo(&c, &q0, &q0, &Rows::Table, 100.0, 600, &mut rng);
    let long = demo(&c, &q0, &q0, &Rows::Table, 100.0, 900, &mut rng);
    for (k, cfg) in [
        LearnConfig {
            task: TaskKind::Generic,
            ..LearnConfig::default()
        },
        LearnConfig {
            kappa: Some(capl::pipeline::KappaChoice::Cubic),
            ..LearnConfig::default()
        },
    ]
    .into_iter()
    .enumerate()
    {
        let (a, b) = (
            scratch(&format!("growing-{k}.mcap")),
            scratch(&format!("grown-{k}.mcap")),
        );
        write_ros2_recording(&a, &short, &RecordingTopics::default()).unwrap();
        write_ros2_recording(&b, &long, &RecordingTopics::default()).unwrap();
        let err = learn_recordings(
            &info,
            &c,
            std::slice::from_ref(&a),
            &cfg,
            &StreamOptions::default(),
            &|p| {
                if let Progress::Pass { pass: 2, .. } = p {
                    std::fs::copy(&b, &a).unwrap();
                }
            },
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("changed between passes") && err.contains("600 samples, then 900"),
            "{err}"
        );
    }
}

/// The planar-surface task's passes (circle moments, coverage, wander, Lemma 3's equations)
/// merge in file order: the model file is the same on 1 and 3 threads, to the byte.
#[test]
fn the_planar_task_does_not_depend_on_the_thread_count() {
    let robot = pipeline::robots::lwr4().unwrap();
    let (c, info) = (&robot.chain, &robot.info);
    let ds = capl::sim::HumanDemos71 {
        seed: 21,
        count: 2,
        samples: 20_000,
        rate_hz: 1000.0,
        ..capl::sim::HumanDemos71::default()
    }
    .generate(c)
    .unwrap();
    let paths: Vec<PathBuf> = ds
        .demonstrations
        .iter()
        .enumerate()
        .map(|(k, d)| {
            let p = scratch(&format!("planar-threads-{k}.mcap"));
            write_ros2_recording(&p, d, &RecordingTopics::default()).unwrap();
            p
        })
        .collect();
    let cfg = LearnConfig {
        eta: vec![0, 6],
        ..LearnConfig::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let out = pool.install(|| {
            learn_recordings(info, c, &paths, &cfg, &StreamOptions::default(), &|_| {}).unwrap()
        });
        let f = scratch(&format!("planar-threads-{threads}.json"));
        out.learned.model.save(&f).unwrap();
        (out.passes, std::fs::read(&f).unwrap())
    };
    let (passes, one) = run(1);
    assert_eq!(passes, 5);
    let (_, three) = run(3);
    assert_eq!(one, three);
}

/// `ds` written as a capl dataset, learnt in memory from what `read_dataset` gives and
/// streamed demonstration by demonstration from the file.
fn dataset_both(
    chain: &SerialChain,
    info: &RobotInfo,
    ds: &capl::dataset::Dataset,
    cfg: &LearnConfig,
    label: &str,
) -> (pipeline::Learned, pipeline::StreamLearned) {
    let path = scratch(&format!("{label}.capl.mcap"));
    capl::dataset::write_dataset(&path, ds).unwrap();
    let read = capl::dataset::read_dataset(&path).unwrap();
    let mats = pipeline::demo_mats(&read, chain).unwrap();
    let memory = pipeline::learn(info, chain, &mats, cfg).unwrap();
    let recs = Recording::of_dataset(&path, chain).unwrap();
    assert_eq!(recs.len(), ds.demonstrations.len());
    for (r, d) in recs.iter().zip(&ds.demonstrations) {
        assert_eq!(r.name, d.name());
    }
    let streamed =
        learn_streamed(info, chain, &recs, cfg, &StreamOptions::default(), &|_| {}).unwrap();
    for ((_, r), d) in streamed.reports.iter().zip(&ds.demonstrations) {
        assert_eq!(r.samples, d.len(), "{label}: {}", d.name());
    }
    (memory, streamed)
}

/// `d` renamed, with position spikes at `at` (which an import's glitch detection drops).
fn named(d: &Demonstration, name: &str, at: &[usize]) -> Demonstration {
    let n = d.joint_names().len();
    let mut q = d.q().to_vec();
    for &t in at {
        q[t * n] += 0.7;
    }
    Demonstration::new(
        name,
        d.joint_names().to_vec(),
        d.stamps_ns().to_vec(),
        q,
        d.u().to_vec(),
        VelocitySource::Measured,
    )
    .unwrap()
}

#[test]
fn a_capl_dataset_streams_to_the_model_of_its_demonstrations() {
    use capl::dataset::{Dataset, DatasetMetadata};
    // A 7-joint arm at 1 kHz under constant constraints, one demonstration with spikes that
    // a dataset keeps as they are; a 6-joint arm at 50 Hz (jittered) under tables.
    let (lwr, lwr_info) = chain("kuka_lwr4plus.urdf", "lwr_link_0", "wiping_tool_tip");
    let (ur5, ur5_info) = chain("ur5_like.urdf", "base_link", "wiping_tool_tip");
    for seed in [6u64, 21] {
        let mut rng = Rng::seeded(seed);
        let q0 = [0.1, 0.5, 0.0, -1.2, 0.1, 0.6, 0.0];
        let demonstrations = (0..3)
            .map(|i| {
                let a = DMatrix::from_fn(2, 7, |_, _| rng.symmetric());
                let d = demo(&lwr, &q0, &q0, &Rows::Constant(a), 1000.0, 6_000, &mut rng);
                let spikes: &[usize] = if i == 1 { &[700, 4100] } else { &[] };
                named(&d, &format!("arm {i}"), spikes)
            })
            .collect();
        let ds = Dataset {
            metadata: DatasetMetadata::new("lwr"),
            demonstrations,
        };
        for local_models in [0, 3] {
            let cfg = LearnConfig {
                task: TaskKind::Constant,
                constraints: Some(2),
                local_models,
                ..LearnConfig::default()
            };
            let label = format!("ds-lwr-{seed}-{local_models}");
            let (memory, streamed) = dataset_both(&lwr, &lwr_info, &ds, &cfg, &label);
            let worst = same_model(
                &lwr,
                &memory.model,
                &streamed.learned.model,
                &ds.demonstrations,
                1e-6,
            );
            eprintln!("dataset seed {seed}, {local_models} local: actions agree to {worst:.1e}");
            assert_eq!(memory.warnings, streamed.learned.warnings);
        }

        let q0s = [
            [0.3, -1.2, 1.4, -1.7, -1.5, 0.2],
            [-0.4, -1.0, 1.2, -1.9, -1.4, -0.3],
        ];
        let demonstrations = q0s
            .iter()
            .enumerate()
            .map(|(i, q0)| {
                let d = demo(&ur5, q0, &q0s[0], &Rows::Table, 50.0, 900, &mut rng);
                named(&d, &format!("table {i}"), &[])
            })
            .collect();
        let ds = Dataset {
            metadata: DatasetMetadata::new("ur5"),
            demonstrations,
        };
        let cfg = LearnConfig {
            task: TaskKind::Generic,
            constraints: Some(3),
            ..LearnConfig::default()
        };
        let (memory, streamed) =
            dataset_both(&ur5, &ur5_info, &ds, &cfg, &format!("ds-ur5-{seed}"));
        same_model(
            &ur5,
            &memory.model,
            &streamed.learned.model,
            &ds.demonstrations,
            1e-6,
        );
    }

    // The planar-surface task on simulated wiping, with its wrench series in the file.
    let robot = pipeline::robots::lwr4().unwrap();
    for seed in [2u64, 9] {
        let ds = capl::sim::HumanDemos71 {
            seed,
            count: 3,
            samples: 2000,
            rate_hz: 500.0,
            ..capl::sim::HumanDemos71::default()
        }
        .generate(&robot.chain)
        .unwrap();
        let cfg = LearnConfig::default();
        let label = format!("ds-wipe-{seed}");
        let (memory, streamed) = dataset_both(&robot.chain, &robot.info, &ds, &cfg, &label);
        let worst = same_model(
            &robot.chain,
            &memory.model,
            &streamed.learned.model,
            &ds.demonstrations,
            1e-6,
        );
        eprintln!("dataset wiping seed {seed}: actions agree to {worst:.1e}");
        assert_eq!(memory.warnings, streamed.learned.warnings);
    }
}

#[test]
fn a_dataset_of_another_chain_is_refused_by_name() {
    let (lwr, _) = chain("kuka_lwr4plus.urdf", "lwr_link_0", "wiping_tool_tip");
    let (ur5, _) = chain("ur5_like.urdf", "base_link", "wiping_tool_tip");
    let mut rng = Rng::seeded(1);
    let q0 = [0.3, -1.2, 1.4, -1.7, -1.5, 0.2];
    let d = demo(&ur5, &q0, &q0, &Rows::Table, 100.0, 50, &mut rng);
    let ds = capl::dataset::Dataset {
        metadata: capl::dataset::DatasetMetadata::new("ur5"),
        demonstrations: vec![named(&d, "the ur5's", &[])],
    };
    let path = scratch("other-chain.capl.mcap");
    capl::dataset::write_dataset(&path, &ds).unwrap();
    let e = Recording::of_dataset(&path, &lwr).unwrap_err().to_string();
    assert!(e.contains("the ur5's"), "{e}");
}
