//! `capl learn` on a chain unlike the shipped arms: a fingertip tracker expressed as three
//! prismatic joints (`datasets/robots/tracker_xyz.urdf`, tool z up), with recordings of a
//! person drawing circles on a tilted table at about 50 Hz with irregular stamps and noise.
//! The defaults must come from the chain and the data: no η joints assumed, the plane frame
//! from the demonstrated tool axis, and a constraint that would block every motion refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use capl::dataset::{Dataset, DatasetMetadata, Demonstration, VelocitySource, write_dataset};
use capl::policy::LearnedPolicy;
use capl_test_support::Rng;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn capl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_capl"))
        .args(args)
        .output()
        .expect("the capl binary runs")
}

/// A person's circles (radius 3-5 cm, a few mm of wander) on the plane through `c` with unit
/// normal `n`, tracked at 16-24 ms stamps with 0.2 mm position noise; velocities from the
/// tracker (the motion's derivative plus 5 mm/s noise).
fn circles(name: &str, n: [f64; 3], c: [f64; 3], seconds: f64, rng: &mut Rng) -> Demonstration {
    let seed = if n[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let d = seed[0] * n[0] + seed[1] * n[1] + seed[2] * n[2];
    let mut e1 = [seed[0] - d * n[0], seed[1] - d * n[1], seed[2] - d * n[2]];
    let l = (e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]).sqrt();
    e1 = e1.map(|v| v / l);
    let e2 = [
        n[1] * e1[2] - n[2] * e1[1],
        n[2] * e1[0] - n[0] * e1[2],
        n[0] * e1[1] - n[1] * e1[0],
    ];
    let r0 = 0.04 + 0.01 * rng.symmetric();
    let w = 1.6 * (1.0 + 0.1 * rng.symmetric());
    let (mut t, mut stamps, mut q, mut u) = (0.0, Vec::new(), Vec::new(), Vec::new());
    while t < seconds {
        let r = r0 + 0.004 * (0.7 * t).sin();
        let dr = 0.004 * 0.7 * (0.7 * t).cos();
        let (s, co) = (w * t).sin_cos();
        for j in 0..3 {
            let p = c[j] + r * (co * e1[j] + s * e2[j]);
            let v = dr * (co * e1[j] + s * e2[j]) + r * w * (-s * e1[j] + co * e2[j]);
            q.push(p + 2e-4 * rng.symmetric());
            u.push(v + 5e-3 * rng.symmetric());
        }
        stamps.push((t * 1e9) as u64);
        t += 0.020 + 0.004 * rng.symmetric();
    }
    Demonstration::new(
        name,
        vec!["x".into(), "y".into(), "z".into()],
        stamps,
        q,
        u,
        VelocitySource::Measured,
    )
    .unwrap()
}

fn normalised(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|x| x / l)
}

#[test]
fn defaults_come_from_the_chain_and_degenerate_models_are_refused() {
    let urdf = root().join("datasets/robots/tracker_xyz.urdf");
    let urdf = urdf.to_str().unwrap();
    for seed in [11u64, 2027] {
        let dir = std::env::temp_dir().join(format!("capl-tracker-{seed}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut rng = Rng::seeded(seed);
        let n = normalised([0.25 * rng.symmetric(), 0.25 * rng.symmetric(), 1.0]);
        let ds = Dataset {
            metadata: DatasetMetadata::new("tracker_xyz"),
            demonstrations: vec![
                circles("table a", n, [0.1, 0.0, 0.2], 30.0, &mut rng),
                circles("table b", n, [0.12, 0.01, 0.21], 30.0, &mut rng),
            ],
        };
        let data = dir.join("tracker.mcap");
        write_dataset(&data, &ds).unwrap();
        let data = data.to_str().unwrap();
        let model = dir.join("m.json");
        let model = model.to_str().unwrap();
        let base = [
            "learn",
            data,
            "--urdf",
            urdf,
            "--base",
            "world",
            "--tip",
            "fingertip",
            "-o",
            model,
        ];
        // As many constraints as joints: refused, exit 2, no model.
        let mut three = base.to_vec();
        three.extend(["--constraints", "3"]);
        let out = capl(&three);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains("--constraints"), "{err}");
        assert!(!Path::new(model).exists(), "no model is written");
        // Two, more than a surface fixes of a point: learnt as asked, with a warning.
        let mut two = base.to_vec();
        two.extend(["--constraints", "2"]);
        let out = capl(&two);
        let err = String::from_utf8_lossy(&out.stderr);
        if out.status.success() {
            assert!(err.contains("a surface fixes 1"), "{err}");
        }
        // By default one constraint, the chain's (a point has no tilt): the same model as
        // `--constraints 1`, said to be the default.
        let out = capl(&base);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            text.contains("s = 1 (what the data support, up to the task's maximum for this chain)"),
            "{text}"
        );
        let by_default = LearnedPolicy::load(model).unwrap();
        // One constraint: the table's normal, learnt whichever way the tool's z points, and no
        // η joints asked of a 3-joint chain.
        let mut args = base.to_vec();
        args.extend(["--constraints", "1"]);
        let out = capl(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // Text and JSON say what was given and what was defaulted.
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("s = 1 (given)"), "{text}");
        let mut ja = args.clone();
        ja.push("--json");
        let out = capl(&ja);
        assert!(out.status.success());
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(doc["settings"]["constraints"]["value"], 1);
        assert_eq!(doc["settings"]["constraints"]["defaulted"], false);
        assert_eq!(doc["settings"]["eta"]["defaulted"], true);
        assert_eq!(doc["settings"]["eta"]["value"], serde_json::json!([]));
        assert_eq!(doc["demonstrations"][0]["s_defaulted"], false);
        assert_eq!(doc["settings"]["kappa"]["value"], "circle");
        assert_eq!(doc["settings"]["kappa"]["defaulted"], true);
        assert_eq!(doc["settings"]["local_models"]["defaulted"], true);
        let m = LearnedPolicy::load(model).unwrap();
        assert_eq!(m.constraint, by_default.constraint);
        assert_eq!(m.policy, by_default.policy);
        // The policy's circle is the demonstrated one (radius 3-5 cm, ±4 mm wander).
        let policy = serde_json::to_value(&m.policy).unwrap();
        assert_eq!(policy["kappa"], "circle");
        let radius = policy["kappa_circle"][2].as_f64().unwrap();
        assert!((0.025..0.055).contains(&radius), "circle radius {radius}");
        let w = &m.constraint.w_a[0];
        let learnt = normalised([w[0], w[1], w[2]]);
        let cos = (learnt[0] * n[0] + learnt[1] * n[1] + learnt[2] * n[2]).abs();
        assert!(
            cos.acos().to_degrees() < 2.0,
            "normal {learnt:?} against {n:?}"
        );
        // `evaluate` says which constraint it scores: refit by default for a surface model;
        // `--constraint trained` scores the model's own (the first demonstration's, which the
        // model file keeps), which on that demonstration gives its training J1.
        let eval = |extra: &[&str]| -> serde_json::Value {
            let mut a = vec![
                "evaluate",
                model,
                data,
                "--urdf",
                urdf,
                "--base",
                "world",
                "--tip",
                "fingertip",
                "--json",
            ];
            a.extend(extra);
            let out = capl(&a);
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            serde_json::from_slice(&out.stdout).unwrap()
        };
        let refit = eval(&[]);
        assert_eq!(refit["constraint"], "refit");
        assert_eq!(refit["constraint_defaulted"], true);
        let trained = eval(&["--constraint", "trained"]);
        assert_eq!(trained["constraint"], "trained");
        assert_eq!(trained["constraint_defaulted"], false);
        let j1 = trained["demonstrations"][0]["j1"].as_f64().unwrap();
        let t = &m.training.demonstrations[0];
        assert!((j1 - t.j1).abs() <= 1e-9 * t.j1, "{j1} vs {}", t.j1);
        let refit_j1 = refit["demonstrations"][1]["j1"].as_f64().unwrap();
        let trained_j1 = trained["demonstrations"][1]["j1"].as_f64().unwrap();
        assert!(
            refit_j1 <= trained_j1 * (1.0 + 1e-9),
            "a refit fits its own data best"
        );
        // Other κ regressors on request, and said so.
        let mut ka = args.clone();
        ka.extend(["--kappa", "cubic", "--local-models", "0", "--json"]);
        let out = capl(&ka);
        assert!(out.status.success());
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(doc["settings"]["kappa"]["value"], "cubic");
        assert_eq!(doc["settings"]["kappa"]["defaulted"], false);
        assert_eq!(doc["settings"]["local_models"]["defaulted"], false);
        let m = LearnedPolicy::load(model).unwrap();
        assert_eq!(serde_json::to_value(&m.policy).unwrap()["kappa"], "cubic");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn strokes_that_draw_no_loop_get_the_cubic_and_are_refused_the_circle() {
    // A hand stroking back and forth along one line on a flat table: no circle to learn.
    let dir = std::env::temp_dir().join(format!("capl-strokes-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut rng = Rng(77);
    let (mut stamps, mut q, mut u) = (Vec::new(), Vec::new(), Vec::new());
    let mut t = 0.0;
    while t < 30.0 {
        let (s, c) = (1.3f64 * t).sin_cos();
        q.extend([
            0.1 + 0.05 * s + 2e-4 * rng.symmetric(),
            2e-4 * rng.symmetric(),
            0.2,
        ]);
        u.extend([
            0.05 * 1.3 * c + 5e-3 * rng.symmetric(),
            5e-3 * rng.symmetric(),
            0.0,
        ]);
        stamps.push((t * 1e9) as u64);
        t += 0.02;
    }
    let demo = Demonstration::new(
        "strokes",
        vec!["x".into(), "y".into(), "z".into()],
        stamps,
        q,
        u,
        VelocitySource::Measured,
    )
    .unwrap();
    let data = dir.join("strokes.mcap");
    write_dataset(
        &data,
        &Dataset {
            metadata: DatasetMetadata::new("tracker_xyz"),
            demonstrations: vec![demo],
        },
    )
    .unwrap();
    let urdf = root().join("datasets/robots/tracker_xyz.urdf");
    let model = dir.join("m.json");
    let args = [
        "learn",
        data.to_str().unwrap(),
        "--urdf",
        urdf.to_str().unwrap(),
        "--base",
        "world",
        "--tip",
        "fingertip",
        "--constraints",
        "1",
        "-o",
        model.to_str().unwrap(),
    ];
    // By default the cubic, with a warning that says why.
    let out = capl(&args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("does not go round a circle"), "{err}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("κ cubic"));
    let m = LearnedPolicy::load(&model).unwrap();
    assert_eq!(serde_json::to_value(&m.policy).unwrap()["kappa"], "cubic");
    std::fs::remove_file(&model).unwrap();
    // The actions span two directions (no motion along z): two constraints would leave
    // nothing to the policy, refused.
    let mut two = args.to_vec();
    two[9] = "2";
    let out = capl(&two);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("span 2 direction(s)"), "{err}");
    assert!(!model.exists());
    // The circle on request: refused, no model written.
    let mut circle = args.to_vec();
    circle.extend(["--kappa", "circle"]);
    let out = capl(&circle);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("not a loop") && err.contains("cubic"), "{err}");
    assert!(!model.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn prismatic_joints_stay_in_metres() {
    let urdf = root().join("datasets/robots/tracker_xyz.urdf");
    let urdf = urdf.to_str().unwrap();
    for extra in [&[][..], &["--degrees"][..]] {
        let mut a = vec![
            "kinematics",
            urdf,
            "--base",
            "world",
            "--tip",
            "fingertip",
            "--q",
            "0.1,-0.2,0.3",
            "--json",
        ];
        a.extend(extra);
        let out = capl(&a);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let text = doc.to_string();
        let p = doc["position"]
            .as_array()
            .unwrap_or_else(|| panic!("{text}"));
        for (got, want) in p.iter().zip([0.1, -0.2, 0.3]) {
            assert!((got.as_f64().unwrap() - want).abs() < 1e-12, "{text}");
        }
    }
    // Out of limits: reported in metres.
    let out = capl(&[
        "kinematics",
        urdf,
        "--base",
        "world",
        "--tip",
        "fingertip",
        "--q",
        "1.5,0,0",
    ]);
    let all = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(all.contains("x = 1.5000 m"), "{all}");
}

/// A two-joint xy stage moving along a guide rail (the constraint: no motion across it):
/// `--task constant` finds one constraint from the eigen gap, and the planar-surface task (a
/// stage can neither move its tool along the tool axis nor tilt it) is refused, naming the
/// task to use.
#[test]
fn a_two_joint_stage_learns_its_rail() {
    let dir = std::env::temp_dir().join(format!("capl-stage-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let urdf = dir.join("stage.urdf");
    std::fs::write(
        &urdf,
        r#"<?xml version="1.0"?>
<robot name="xy_stage">
  <link name="base"/><link name="carriage"/><link name="head"/>
  <joint name="sx" type="prismatic"><parent link="base"/><child link="carriage"/>
    <axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" velocity="1" effort="0"/></joint>
  <joint name="sy" type="prismatic"><parent link="carriage"/><child link="head"/>
    <axis xyz="0 1 0"/><limit lower="-0.5" upper="0.5" velocity="1" effort="0"/></joint>
</robot>"#,
    )
    .unwrap();
    let urdf = urdf.to_str().unwrap();
    for seed in [5u64, 6] {
        let mut rng = Rng::seeded(seed);
        let a = rng.symmetric() * std::f64::consts::PI;
        let rail = [a.cos(), a.sin()];
        let (mut st, mut q, mut u) = (Vec::new(), Vec::new(), Vec::new());
        let mut t = 0.0f64;
        while t < 20.0 {
            let s = 0.2 * (0.9 * t).sin();
            let v = 0.18 * (0.9 * t).cos();
            for j in 0..2 {
                q.push(rail[j] * s + 1e-5 * rng.symmetric());
                u.push(rail[j] * v + 2e-3 * rng.symmetric());
            }
            st.push((t * 1e9) as u64);
            t += 0.001;
        }
        let ds = Dataset {
            metadata: DatasetMetadata::new("xy_stage"),
            demonstrations: vec![
                Demonstration::new(
                    "rail",
                    vec!["sx".into(), "sy".into()],
                    st,
                    q,
                    u,
                    VelocitySource::Measured,
                )
                .unwrap(),
            ],
        };
        let data = dir.join(format!("stage-{seed}.mcap"));
        write_dataset(&data, &ds).unwrap();
        let data = data.to_str().unwrap();
        let model = dir.join("stage.json");
        let model = model.to_str().unwrap();
        let base = [
            "learn", data, "--urdf", urdf, "--base", "base", "--tip", "head", "-o", model,
        ];
        let out = capl(&base);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(2),
            "planar-surface task on an xy stage: {err}"
        );
        assert!(err.contains("--task constant"), "{err}");
        let mut args = base.to_vec();
        args.extend(["--task", "constant", "--json"]);
        let out = capl(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(doc["demonstrations"][0]["s"], 1, "{doc}");
        assert_eq!(doc["demonstrations"][0]["s_given"], false);
        let m = LearnedPolicy::load(model).unwrap();
        let w = &m.constraint.w_a[0];
        let l = (w[0] * w[0] + w[1] * w[1]).sqrt();
        let along = ((w[0] * rail[0] + w[1] * rail[1]) / l).abs();
        assert!(
            along < (1f64).to_radians().sin(),
            "constraint {w:?} vs rail {rail:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
