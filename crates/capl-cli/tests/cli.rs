//! The `capl` binary end to end on the files in `datasets/`: outputs checked, not only exit
//! codes, and every bad-input path's message and exit code.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use capl::dataset::read_dataset;
use capl::kinematics::SerialChain;
use capl::policy::LearnedPolicy;
use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn data(rel: &str) -> String {
    root().join("datasets").join(rel).display().to_string()
}

/// A scratch directory unique to this test.
fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-cli-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn capl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_capl"))
        .args(args)
        .output()
        .expect("the capl binary runs")
}

fn ok(args: &[&str]) -> String {
    let out = capl(args);
    assert!(
        out.status.success(),
        "capl {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn json(args: &[&str]) -> Value {
    let mut a = args.to_vec();
    a.push("--json");
    let text = ok(&a);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("capl {args:?} --json: {e}\n{text}"))
}

/// Exit code and stderr of a failing command.
fn fails(args: &[&str]) -> (i32, String) {
    let out = capl(args);
    assert!(!out.status.success(), "capl {args:?} should fail");
    assert!(
        out.stdout.is_empty(),
        "a failing command prints nothing on stdout"
    );
    (
        out.status.code().unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

const LWR: [&str; 6] = [
    "--urdf",
    "",
    "--base",
    "lwr_link_0",
    "--tip",
    "wiping_tool_tip",
];

fn lwr_args(urdf: &str) -> Vec<&str> {
    let mut v = LWR.to_vec();
    v[1] = urdf;
    v
}

#[test]
fn inspect_lists_topics_counts_and_joints() {
    let rec = data("recordings/lwr4_wiping_session.mcap");
    let v = json(&["inspect", &rec]);
    let topics = v["topics"].as_array().unwrap();
    assert_eq!(topics.len(), 1);
    assert_eq!(topics[0]["topic"], "/joint_states");
    assert_eq!(topics[0]["type"], "sensor_msgs/msg/JointState");
    assert_eq!(topics[0]["messages"], 3600);
    assert!((topics[0]["rate_hz"].as_f64().unwrap() - 100.0).abs() < 0.1);
    assert_eq!(topics[0]["joint_names"].as_array().unwrap().len(), 7);
    assert!(v["dataset"].is_null());
    let text = ok(&["inspect", &rec]);
    assert!(text.contains("lwr_joint_1, lwr_joint_2"), "{text}");
    // A capl dataset also lists its demonstrations.
    let v = json(&["inspect", &data("demos/lwr4_wiping_3_tables.mcap")]);
    let demos = v["dataset"]["demonstrations"].as_array().unwrap();
    assert_eq!(demos.len(), 3);
    assert_eq!(demos[0]["samples"], 600);
    assert_eq!(demos[0]["wrench"], "wiping_tool_ft_sensor");
}

#[test]
fn kinematics_matches_the_library() {
    let urdf = data("robots/kuka_lwr4plus.urdf");
    let q = [0.1, 0.5, -0.2, -1.2, 0.3, 0.9, -0.4];
    let qs = q.map(|v| v.to_string()).join(",");
    let mut args = vec!["kinematics", urdf.as_str(), "--q", qs.as_str()];
    args.extend(&LWR[2..]);
    let v = json(&args);
    let chain = SerialChain::from_urdf_file(&urdf, "lwr_link_0", "wiping_tool_tip").unwrap();
    let mut d = chain.data();
    chain.jacobian(&q, &mut d).unwrap();
    for i in 0..3 {
        assert_eq!(v["position"][i].as_f64().unwrap(), d.tool_position()[i]);
        for j in 0..3 {
            assert_eq!(
                v["rotation"][i][j].as_f64().unwrap(),
                d.tool_rotation()[(i, j)]
            );
        }
    }
    let jac = v["jacobian"].as_array().unwrap();
    assert_eq!(jac.len(), 6);
    for (i, row) in jac.iter().enumerate() {
        let row = row.as_array().unwrap();
        assert_eq!(row.len(), 7);
        for (j, x) in row.iter().enumerate() {
            assert_eq!(x.as_f64().unwrap(), d.jacobian()[(i, j)]);
        }
    }
    // Degrees give the same pose.
    let deg = q.map(|v: f64| v.to_degrees().to_string()).join(",");
    let mut args = vec![
        "kinematics",
        urdf.as_str(),
        "--degrees",
        "--q",
        deg.as_str(),
    ];
    args.extend(&LWR[2..]);
    let w = json(&args);
    for i in 0..3 {
        let (a, b) = (
            v["position"][i].as_f64().unwrap(),
            w["position"][i].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-12);
    }
    // Outside the limits: a warning, not an error.
    let mut args = vec!["kinematics", urdf.as_str(), "--q", "3,0,0,0,0,0,0"];
    args.extend(&LWR[2..]);
    let out = capl(&args);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("outside the joint limits: lwr_joint_1"));
}

#[test]
fn import_segment_learn_evaluate_simulate() {
    let dir = scratch("flow");
    let p = |name: &str| dir.join(name).display().to_string();
    let urdf = data("robots/kuka_lwr4plus.urdf");
    let rec = data("recordings/lwr4_wiping_session.mcap");

    // import: the recording as one demonstration in chain order.
    let mut args = vec!["import", rec.as_str(), "-o"];
    let session = p("session.mcap");
    args.push(&session);
    args.extend(lwr_args(&urdf));
    let v = json(&args);
    assert_eq!(v["demonstrations"][0]["samples"], 3600);
    assert_eq!(v["demonstrations"][0]["velocity"], "measured");
    let ds = read_dataset(&session).unwrap();
    assert_eq!(ds.demonstrations.len(), 1);
    assert_eq!(ds.demonstrations[0].len(), 3600);
    assert_eq!(ds.metadata.urdf_file.as_deref(), Some("kuka_lwr4plus.urdf"));

    // Differentiated and smoothed velocities track the recorded ones.
    let mut args = vec![
        "import",
        rec.as_str(),
        "--velocity",
        "differentiate",
        "--smooth",
        "9,2",
        "-o",
    ];
    let diffd = p("diff.mcap");
    args.push(&diffd);
    args.extend(lwr_args(&urdf));
    ok(&args);
    let dd = read_dataset(&diffd).unwrap();
    let (u0, u1) = (ds.demonstrations[0].u(), dd.demonstrations[0].u());
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let diff: Vec<f64> = u0.iter().zip(u1).map(|(a, b)| a - b).collect();
    assert!(
        rms(&diff) < 0.5 * rms(u0),
        "derived velocities: error {} vs signal {}",
        rms(&diff),
        rms(u0)
    );

    // segment: three tables in one stream, segments as annotations, a figure.
    let seg = p("segmented.mcap");
    let fig = p("similarity.png");
    let v = json(&["segment", &session, "-o", &seg, "--plot", &fig]);
    let d = &v["demonstrations"][0];
    assert_eq!(d["windows"], (3600 - 400) / 50 + 1);
    let segs = d["segments"].as_array().unwrap();
    assert!(segs.len() >= 3, "{segs:?}");
    // Each of the three tables (10 s each, 3 s between) has a segment inside it.
    for (t0, t1) in [(0.0, 10.0), (13.0, 23.0), (26.0, 36.0)] {
        assert!(
            segs.iter().any(|s| {
                let (a, b) = (s["start_s"].as_f64().unwrap(), s["end_s"].as_f64().unwrap());
                a >= t0 - 0.5 && b <= t1 + 0.5 && b - a > 5.0
            }),
            "no segment within the table at {t0}-{t1} s: {segs:?}"
        );
    }
    assert_eq!(d["similarity"].as_array().unwrap().len(), 65);
    // Thresholds from the stream, said so; every window with its label and the reason.
    let th = &d["thresholds"];
    assert_eq!(th["threshold"]["defaulted"], true);
    assert_eq!(th["max_own_residual"]["defaulted"], true);
    assert_eq!(th["estimated"]["two_populations"], true);
    let rows = d["window_rows"].as_array().unwrap();
    assert_eq!(rows.len(), 65);
    for r in rows {
        let in_segment = r["label"].get("segment").is_some();
        assert_eq!(in_segment, r["reason"] == "segment", "{r}");
        assert!(r["why"].as_str().is_some_and(|w| !w.is_empty()), "{r}");
    }
    // A given threshold is used and said so; a nonsensical one is refused.
    let given = json(&["segment", &session, "--threshold", "1e-9"]);
    let g = &given["demonstrations"][0];
    assert_eq!(g["thresholds"]["threshold"]["value"], 1e-9);
    assert_eq!(g["thresholds"]["threshold"]["defaulted"], false);
    // No two windows are that similar: nothing is one constraint.
    assert!(g["segments"].as_array().unwrap().is_empty(), "{g}");
    for bad in ["-1", "nan", "0"] {
        let out = capl(&["segment", &session, "--threshold", bad]);
        assert_eq!(out.status.code(), Some(2), "--threshold {bad}");
    }
    assert!(dir.join("similarity.png").is_file() && dir.join("similarity.svg").is_file());
    let sds = read_dataset(&seg).unwrap();
    let labels: Vec<&str> = sds.demonstrations[0]
        .annotations()
        .iter()
        .map(|a| a.label.as_str())
        .collect();
    assert_eq!(labels.len(), segs.len());
    assert_eq!(labels[0], "segment 1");

    // learn: from the segments; Lemma 1 per row; a loadable model file.
    let model = p("policy.json");
    let v = json(&["learn", &seg, "--segments", "-o", &model]);
    let rows = v["demonstrations"].as_array().unwrap();
    assert_eq!(rows.len(), segs.len());
    for r in rows {
        let (j, j1, j2) = (
            r["j"].as_f64().unwrap(),
            r["j1"].as_f64().unwrap(),
            r["j2"].as_f64().unwrap(),
        );
        assert!((j - j1 - j2).abs() <= 1e-9 * j, "J = J1 + J2: {r}");
        assert!(
            j1 < j2,
            "the constraint explains the data better than the policy: {r}"
        );
        assert_eq!(r["s"], 3);
    }
    let lp = LearnedPolicy::load(&model).unwrap();
    assert_eq!(lp.robot.urdf_file, "kuka_lwr4plus.urdf");
    assert_eq!(lp.training.demonstrations.len(), segs.len());
    assert_eq!(lp.training.start_pose.as_ref().map(Vec::len), Some(7));

    // evaluate on the training segments gives the training costs back.
    let e = json(&["evaluate", &model, &seg, "--segments"]);
    for (a, b) in e["demonstrations"].as_array().unwrap().iter().zip(rows) {
        for k in ["j", "j1", "j2"] {
            let (x, y) = (a[k].as_f64().unwrap(), b[k].as_f64().unwrap());
            assert!((x - y).abs() <= 1e-9 * y.abs(), "{k}: {x} vs {y}");
        }
        assert!(a["ncpe"].as_f64().unwrap().is_finite());
        assert!(a["nupe"].is_null());
    }
    // ... and on held-out tables, with a reference for NUPE/NPPE (itself: 0).
    let e = json(&[
        "evaluate",
        &model,
        &data("demos/lwr4_wiping_3_tables.mcap"),
        "--reference",
        &model,
    ]);
    for r in e["demonstrations"].as_array().unwrap() {
        assert_eq!(r["nupe"].as_f64().unwrap(), 0.0);
        assert_eq!(r["nppe"].as_f64().unwrap(), 0.0);
    }

    // simulate on the curved panel: the controller's targets (force error, alignment, contact).
    let run = p("run.mcap");
    let plot = p("run.png");
    let v = json(&[
        "simulate",
        &model,
        "--surface",
        "panel",
        "--duration",
        "6",
        "-o",
        &run,
        "--plot",
        &plot,
    ]);
    assert!(v["contact_fraction"].as_f64().unwrap() > 0.99, "{v}");
    assert!(v["force_rmse_n"].as_f64().unwrap() < 0.6, "{v}");
    assert!(v["misalignment_rms_deg"].as_f64().unwrap() < 2.0, "{v}");
    assert_eq!(v["final_mode"], "Wipe");
    let rds = read_dataset(&run).unwrap();
    assert_eq!(rds.demonstrations[0].len(), 600);
    assert!(rds.demonstrations[0].wrench().is_some());
    assert!(dir.join("run.png").is_file());

    // A plane far from the tool: never touched, reported, and a failed run (exit code 3).
    let out = capl(&[
        "simulate",
        &model,
        "--surface",
        "plane:0,0,1,-5",
        "--duration",
        "1",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(3));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["approach_s"].is_null());
    assert!(v["warnings"][0].as_str().unwrap().contains("never touched"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_task_learns_a_model_the_simulator_runs() {
    let dir = scratch("tasks");
    let demos = data("demos/lwr4_wiping_3_tables.mcap");
    for (task, extra) in [
        ("planar-surface", vec!["--local-models", "4"]),
        ("generic", vec![]),
        ("constant", vec!["--constraints", "2"]),
    ] {
        let model = dir.join(format!("{task}.json")).display().to_string();
        let mut args = vec![
            "learn",
            demos.as_str(),
            "--task",
            task,
            "-o",
            model.as_str(),
        ];
        args.extend(extra);
        let v = json(&args);
        assert_eq!(v["task"], task);
        assert_eq!(v["demonstrations"].as_array().unwrap().len(), 3);
        let v = json(&["simulate", &model, "--surface", "panel", "--duration", "2"]);
        assert!(
            v["force_rmse_n"].as_f64().unwrap().is_finite(),
            "{task}: {v}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn position_dependent_constraints_reach_the_model_file_evaluate_and_simulate() {
    let dir = scratch("local-constraints");
    let demos = data("demos/lwr4_wiping_3_tables.mcap");
    let model = dir.join("local.json").display().to_string();
    let v = json(&[
        "learn",
        &demos,
        "--constraint-local-models",
        "6",
        "-o",
        &model,
    ]);
    assert_eq!(v["settings"]["constraint_local_models"]["value"], 6);
    assert_eq!(v["settings"]["constraint_local_models"]["defaulted"], false);
    let file: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let fields = &file["constraint"]["fields"];
    assert_eq!(fields["centres"].as_array().unwrap().len(), 6);
    // Each w_A row holds the 6 fields' rows of J_T's 9 entries.
    for row in file["constraint"]["w_a"].as_array().unwrap() {
        assert_eq!(row.as_array().unwrap().len(), 6 * 9);
    }
    for source in ["trained", "refit"] {
        let e = json(&["evaluate", &model, &demos, "--constraint", source]);
        for r in e["demonstrations"].as_array().unwrap() {
            let (j, j2) = (r["j"].as_f64().unwrap(), r["j2"].as_f64().unwrap());
            assert!(j.is_finite() && j2 <= j * (1.0 + 1e-9), "{source}: {r}");
        }
    }
    let v = json(&["simulate", &model, "--surface", "panel", "--duration", "2"]);
    assert!(v["force_rmse_n"].as_f64().unwrap().is_finite(), "{v}");
    // Refused where they do not apply, with the reason.
    for (extra, says) in [
        (vec!["--task", "constant"], "planar-surface task"),
        (vec!["--with-task"], "b = 0"),
        (vec!["--robust", "tukey"], "do not combine"),
    ] {
        let mut args = vec![
            "learn",
            demos.as_str(),
            "--constraint-local-models",
            "4",
            "-o",
            model.as_str(),
        ];
        args.extend(extra);
        let (code, msg) = fails(&args);
        assert_eq!(code, 2, "{msg}");
        assert!(msg.contains(says), "{msg}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn simulate_takes_controller_settings_by_name() {
    let dir = scratch("settings");
    let demos = data("demos/lwr4_wiping_3_tables.mcap");
    let model = dir.join("m.json").display().to_string();
    json(&["learn", &demos, "-o", &model]);
    let run = |extra: &[&str]| {
        let mut args = vec![
            "simulate",
            model.as_str(),
            "--surface",
            "panel",
            "--duration",
            "5",
        ];
        args.extend(extra);
        json(&args)
    };
    let default = run(&[]);
    // Gains chosen for the simulated robot: an ideal arm gets loops at least as fast as the
    // default position interface's, a robot with more latency lower gains and slower loops.
    let k_torque = |r: &Value| r["controller"]["k_torque"].as_f64().unwrap();
    let crossover = |r: &Value| r["stability"]["torque"]["crossover_hz"].as_f64().unwrap();
    let ideal = run(&["--servo", "ideal"]);
    let late = run(&["--robot-set", "latency=0.03"]);
    assert!(k_torque(&late) < k_torque(&default), "{late}");
    assert!(crossover(&late) < crossover(&default), "{late}");
    assert!(crossover(&ideal) >= crossover(&default) - 1e-9, "{ideal}");
    assert_eq!(ideal["robot"]["servo"]["kind"], "ideal");
    assert!(
        default["stability"]["torque"]["phase_margin_deg"]
            .as_f64()
            .unwrap()
            >= 50.0 - 1e-6
    );
    assert!(default["max_command_step"].as_f64().unwrap() > 0.0);
    // A stiff contact: the approach slows down so that touching does not overshoot the
    // force limit, and the run wipes.
    let stiff = run(&["--robot-set", "contact_stiffness=30000"]);
    assert_eq!(stiff["final_mode"], "Wipe", "{stiff}");
    assert!(stiff["peak_force_n"].as_f64().unwrap() < 20.0, "{stiff}");
    // Gains too high for the robot are refused, naming the gain to lower.
    let (code, msg) = fails(&[
        "simulate",
        &model,
        "--surface",
        "panel",
        "--robot-set",
        "latency=0.05",
        "--set",
        "k_torque=200",
    ]);
    assert_eq!(code, 2, "{msg}");
    assert!(
        msg.contains("k_torque") && msg.contains("phase margin"),
        "{msg}"
    );
    let set = run(&[
        "--set",
        "k_torque=2",
        "--set",
        "kd_torque=0.02",
        "--set",
        "f_c=8",
    ]);
    assert_eq!(set["controller"]["k_torque"], 2.0);
    assert_eq!(set["controller"]["kd_torque"], 0.02);
    assert_eq!(set["f_c"], 8.0);
    // The gains act: another run, not the default's.
    assert_ne!(set["force_rmse_n"], default["force_rmse_n"]);
    assert!(set["peak_force_n"].as_f64().unwrap() > 0.0, "{set}");
    assert_eq!(
        set["loop_centre"].as_array().map(Vec::len),
        Some(3),
        "{set}"
    );
    for (bad, says) in [
        ("k_tourque=2", "not a controller parameter"),
        ("k_torque", "NAME=VALUE"),
        ("k_torque=fast", "not a number"),
        ("f_c=-1", "f_c"),
    ] {
        let (code, msg) = fails(&[
            "simulate",
            &model,
            "--surface",
            "panel",
            "--duration",
            "1",
            "--set",
            bad,
        ]);
        assert_eq!(code, 2, "{bad}: {msg}");
        assert!(msg.contains(says), "{bad}: {msg}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failed_simulated_run_exits_3_with_its_report() {
    let dir = scratch("failed-run");
    let model = dir.join("m.json").display().to_string();
    json(&[
        "learn",
        &data("demos/lwr4_wiping_3_tables.mcap"),
        "-o",
        &model,
    ]);
    // A sphere that starts inside the tool's reach: the force limit stops the controller.
    // A sphere far below: the tool never touches it.
    for (sphere, says) in [
        ("sphere:0.45,0.0,-0.20,0.65", "ended in Stopped"),
        ("sphere:0.45,0.0,-0.50,0.65", "never touched"),
    ] {
        let out = capl(&[
            "simulate",
            &model,
            "--surface",
            sphere,
            "--duration",
            "5",
            "--json",
        ]);
        assert_eq!(out.status.code(), Some(3), "{sphere}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(says) && stderr.contains("exit code 3"),
            "{stderr}"
        );
        // The report is still printed, with the failures named.
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert!(!v["failed"].as_array().unwrap().is_empty(), "{v}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn one_constraint_everywhere_is_warned_about() {
    // The three §6.2 iiwa demonstrations share one table: no variety (§7.2).
    let dir = scratch("variety");
    let model = dir.join("m.json").display().to_string();
    let v = json(&["learn", &data("demos/iiwa7_wiping.mcap"), "-o", &model]);
    let w = v["warnings"].as_array().unwrap();
    assert!(
        w.iter()
            .any(|x| x.as_str().unwrap().contains("too little variety")),
        "{w:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_is_exit_code_2_with_a_message_naming_it() {
    let dir = scratch("bad");
    let out = dir.join("x.mcap").display().to_string();
    let rec = data("recordings/lwr4_wiping_session.mcap");
    let lwr = data("robots/kuka_lwr4plus.urdf");
    let iiwa = data("robots/kuka_iiwa7_r800.urdf");

    // One flipped byte inside a chunk: refused, naming the checksum, no output.
    let mut bytes = std::fs::read(&rec).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x01;
    let flipped = dir.join("flipped.mcap").display().to_string();
    std::fs::write(&flipped, &bytes).unwrap();
    let mut a = vec!["import", flipped.as_str(), "-o", out.as_str()];
    a.extend(lwr_args(&lwr));
    let (code, msg) = fails(&a);
    assert_eq!(code, 2);
    assert!(
        msg.contains("flipped.mcap") && msg.contains("checksum mismatch"),
        "{msg}"
    );
    assert!(!std::path::Path::new(&out).exists());

    // Missing topic: names it and lists what is there.
    let mut a = vec![
        "import",
        rec.as_str(),
        "--joint-topic",
        "/arm/joints",
        "-o",
        out.as_str(),
    ];
    a.extend(lwr_args(&lwr));
    let (code, msg) = fails(&a);
    assert_eq!(code, 2);
    assert!(
        msg.contains("'/arm/joints' is missing") && msg.contains("/joint_states"),
        "{msg}"
    );

    // Wrong URDF: the chain's joints are not in the recording.
    let a = vec![
        "import",
        rec.as_str(),
        "-o",
        out.as_str(),
        "--urdf",
        iiwa.as_str(),
        "--base",
        "iiwa_link_0",
        "--tip",
        "wiping_tool_tip",
    ];
    let (code, msg) = fails(&a);
    assert_eq!(code, 2);
    assert!(
        msg.contains("joint 'iiwa_joint_1' is not in the JointState messages"),
        "{msg}"
    );

    // A link that is not in the URDF.
    let (code, msg) = fails(&[
        "kinematics",
        &lwr,
        "--base",
        "lwr_link_0",
        "--tip",
        "flange",
        "--q",
        "0,0,0,0,0,0,0",
    ]);
    assert_eq!(code, 2);
    assert!(
        msg.contains("link 'flange' is not in robot 'kuka_lwr4plus'"),
        "{msg}"
    );

    // Wrong joint count.
    let (code, msg) = fails(&[
        "kinematics",
        &lwr,
        "--base",
        "lwr_link_0",
        "--tip",
        "wiping_tool_tip",
        "--q",
        "0,0",
    ]);
    assert_eq!(code, 2);
    assert!(
        msg.contains("--q has 2 value(s)") && msg.contains("lwr_joint_7"),
        "{msg}"
    );

    // A corrupt file.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"this is not an MCAP file").unwrap();
    let (code, msg) = fails(&["inspect", &junk.display().to_string()]);
    assert_eq!(code, 2);
    assert!(msg.contains("not a readable MCAP file"), "{msg}");

    // A recording cut off inside its first chunk.
    let bytes = std::fs::read(&rec).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 20]).unwrap();
    let cut = cut.display().to_string();
    let mut a = vec!["import", cut.as_str(), "-o", out.as_str()];
    a.extend(lwr_args(&lwr));
    let (code, msg) = fails(&a);
    assert_eq!(code, 2);
    assert!(msg.contains("damaged"), "{msg}");

    // A dataset of another robot than the URDF given.
    let model = dir.join("m.json").display().to_string();
    let (code, msg) = fails(&[
        "learn",
        &data("demos/lwr4_wiping_3_tables.mcap"),
        "-o",
        &model,
        "--urdf",
        &iiwa,
        "--base",
        "iiwa_link_0",
        "--tip",
        "wiping_tool_tip",
    ]);
    assert_eq!(code, 2);
    assert!(msg.contains("demonstration 'table 1' has joints"), "{msg}");

    // A dataset without a URDF and no --urdf.
    let (code, msg) = fails(&["learn", &data("demos/particle.mcap"), "-o", &model]);
    assert_eq!(code, 2);
    assert!(
        msg.contains("pass --urdf FILE --base LINK --tip LINK"),
        "{msg}"
    );

    // Not a model file; a bad surface.
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"format\": \"something else\"}").unwrap();
    let (code, msg) = fails(&["simulate", &bad.display().to_string(), "--surface", "panel"]);
    assert_eq!(code, 2);
    assert!(msg.contains("not a capl model file"), "{msg}");
    ok(&[
        "learn",
        &data("demos/lwr4_wiping_3_tables.mcap"),
        "-o",
        &model,
    ]);
    let (code, msg) = fails(&["simulate", &model, "--surface", "torus:1"]);
    assert_eq!(code, 2);
    assert!(msg.contains("unknown surface"), "{msg}");
    // The model on another robot's URDF.
    let (code, msg) = fails(&[
        "simulate",
        &model,
        "--surface",
        "panel",
        "--urdf",
        &iiwa,
        "--base",
        "iiwa_link_0",
        "--tip",
        "wiping_tool_tip",
    ]);
    assert_eq!(code, 2);
    assert!(msg.contains("learnt on another robot"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_command_has_help_with_examples() {
    for c in [
        "inspect",
        "import",
        "segment",
        "learn",
        "evaluate",
        "simulate",
        "kinematics",
    ] {
        let text = ok(&[c, "--help"]);
        assert!(text.contains("Examples:"), "capl {c} --help:\n{text}");
        assert!(
            text.contains(&format!("capl {c} ")),
            "capl {c} --help:\n{text}"
        );
    }
}

#[test]
fn outputs_never_overwrite_inputs_and_symlinks_are_written_through() {
    let dir = scratch("outputs");
    let ds = dir.join("ds.mcap");
    std::fs::copy(data("demos/lwr4_wiping_3_tables.mcap"), &ds).unwrap();
    let before = std::fs::read(&ds).unwrap();
    let ds_s = ds.display().to_string();
    let link = dir.join("link.mcap");
    std::os::unix::fs::symlink(&ds, &link).unwrap();
    let hard = dir.join("hard.mcap");
    std::fs::hard_link(&ds, &hard).unwrap();
    let (link_s, hard_s) = (link.display().to_string(), hard.display().to_string());
    let rec = data("recordings/lwr4_wiping_session.mcap");
    let urdf = data("robots/kuka_lwr4plus.urdf");
    let rec_copy = dir.join("rec.mcap").display().to_string();
    std::fs::copy(&rec, &rec_copy).unwrap();
    let mut import = vec!["import", rec_copy.as_str(), "-o", rec_copy.as_str()];
    import.extend(lwr_args(&urdf));
    for args in [
        vec!["learn", ds_s.as_str(), "-o", ds_s.as_str()],
        vec!["learn", ds_s.as_str(), "-o", link_s.as_str()],
        vec!["learn", ds_s.as_str(), "-o", hard_s.as_str()],
        vec!["segment", ds_s.as_str(), "-o", ds_s.as_str()],
        vec!["segment", link_s.as_str(), "-o", ds_s.as_str()],
        import,
    ] {
        let (code, msg) = fails(&args);
        assert_eq!(code, 2, "{args:?}");
        assert!(msg.contains("is the input"), "{args:?}: {msg}");
    }
    assert_eq!(std::fs::read(&ds).unwrap(), before, "the input is intact");
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    // A symlinked output is written through: the link stays, its target gets the model.
    let target = dir.join("model-target.json");
    std::fs::write(&target, "old").unwrap();
    let out_link = dir.join("model.json");
    std::os::unix::fs::symlink(&target, &out_link).unwrap();
    ok(&[
        "learn",
        ds_s.as_str(),
        "-o",
        &out_link.display().to_string(),
    ]);
    assert!(
        std::fs::symlink_metadata(&out_link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    assert!(LearnedPolicy::load(&target).is_ok());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn interrupted_writes_leave_no_temporary_files() {
    let dir = scratch("interrupted");
    let rec = data("recordings/lwr4_wiping_session.mcap");
    let urdf = data("robots/kuka_lwr4plus.urdf");
    let out = dir.join("out.mcap");
    let out_s = out.display().to_string();
    // A stale temporary file of a process that is gone (killed with -9 earlier).
    let stale = dir.join(".out.mcap.tmp-4194303");
    std::fs::write(&stale, b"half a dataset").unwrap();
    let strays = || {
        std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-") && e.path() != stale)
            .count()
    };
    // Signals sent at times spread over an import of 12 recordings (decoding, then writing the
    // dataset; its duration measured first, so that the spread fits this build and machine),
    // until 100 imports were interrupted.
    let import = |out: &str| -> Vec<String> {
        let mut args: Vec<String> = vec!["import".into()];
        args.extend(std::iter::repeat_n(rec.clone(), 12));
        args.extend(["-o".into(), out.to_owned()]);
        args.extend(lwr_args(&urdf).iter().map(|s| s.to_string()));
        args
    };
    let started = std::time::Instant::now();
    let whole_out = dir.join("whole.mcap").display().to_string();
    ok(&import(&whole_out)
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>());
    let whole = started.elapsed();
    let args = import(&out_s);
    let (mut interrupted, mut runs) = (0, 0);
    let signals = ["-INT", "-TERM", "-HUP"];
    while interrupted < 100 && runs < 300 {
        let signal = signals[runs % 3];
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_capl"))
            .args(&args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        // From a few milliseconds in to the end of an import, in 29 steps.
        std::thread::sleep(std::time::Duration::from_millis(5) + whole * (runs % 29) as u32 / 29);
        let _ = std::process::Command::new("kill")
            .args([signal.to_string(), child.id().to_string()])
            .status();
        let status = child.wait().unwrap();
        if !status.success() {
            interrupted += 1;
        }
        assert_eq!(strays(), 0, "run {runs} ({signal}) left a temporary file");
        runs += 1;
    }
    println!("{interrupted} of {runs} imports interrupted, 0 temporary files left");
    assert_eq!(interrupted, 100, "too few runs were interrupted");
    // The next write into the directory removes the dead process's temporary file.
    let mut args = vec!["import", rec.as_str(), "-o", out_s.as_str()];
    args.extend(lwr_args(&urdf));
    ok(&args);
    assert!(!stale.exists());
    assert_eq!(strays(), 0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `capl learn` on ROS 2 recordings (a directory of them) learns streaming, and gives the
/// model that learning from the same demonstrations as a capl dataset gives; what it cannot
/// do yet, and inputs it cannot use, are refused with what to do instead.
#[test]
fn learn_streams_recordings_to_the_model_of_their_dataset() {
    let dir = scratch("learn-recordings");
    let bags = dir.join("bags");
    std::fs::create_dir_all(&bags).unwrap();
    let ds_path = data("demos/lwr4_wiping_3_tables.mcap");
    let ds = read_dataset(&ds_path).unwrap();
    for (k, d) in ds.demonstrations.iter().enumerate() {
        capl::dataset::write_ros2_recording(
            bags.join(format!("table_{k}.mcap")),
            d,
            &capl::dataset::RecordingTopics::default(),
        )
        .unwrap();
    }
    std::fs::write(bags.join("notes.txt"), "not a recording").unwrap();
    let urdf = data("robots/kuka_lwr4plus.urdf");
    let (m1, m2) = (dir.join("m1.json"), dir.join("m2.json"));
    let (m1s, m2s, bags_s) = (
        m1.display().to_string(),
        m2.display().to_string(),
        bags.display().to_string(),
    );
    let mut args = vec!["learn", bags_s.as_str(), "--task", "generic", "-o", &m1s];
    args.extend(lwr_args(&urdf));
    let streamed = json(&args);
    let memory = json(&["learn", &ds_path, "--task", "generic", "-o", &m2s]);
    let r = &streamed["recordings"];
    assert_eq!(r["passes"], 2);
    assert_eq!(r["files"].as_array().unwrap().len(), 3);
    let total: usize = ds.demonstrations.iter().map(|d| d.len()).sum();
    assert_eq!(r["samples"].as_u64().unwrap() as usize, total);
    assert!(memory["recordings"].is_null());
    let (a, b) = (
        streamed["demonstrations"].as_array().unwrap(),
        memory["demonstrations"].as_array().unwrap(),
    );
    assert_eq!(a.len(), 3);
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x["samples"], y["samples"]);
        assert_eq!(x["s"], y["s"]);
        for key in ["j", "j1", "j2"] {
            let (p, q) = (x[key].as_f64().unwrap(), y[key].as_f64().unwrap());
            assert!(
                (p - q).abs() <= 1e-8 * p.abs().max(1e-12),
                "{key}: {p} vs {q}"
            );
        }
    }
    LearnedPolicy::load(&m1).unwrap();
    // The default task (planar surface, the circle of eq 39): the dataset's model too.
    let mut args = vec!["learn", bags_s.as_str(), "-o", &m1s];
    args.extend(lwr_args(&urdf));
    let streamed = json(&args);
    let memory = json(&["learn", &ds_path, "-o", &m2s]);
    assert_eq!(streamed["recordings"]["passes"], 4);
    let (a, b) = (
        streamed["demonstrations"].as_array().unwrap(),
        memory["demonstrations"].as_array().unwrap(),
    );
    for (x, y) in a.iter().zip(b) {
        for key in ["j", "j1", "j2"] {
            let (p, q) = (x[key].as_f64().unwrap(), y[key].as_f64().unwrap());
            assert!(
                (p - q).abs() <= 1e-8 * p.abs().max(1e-12),
                "planar {key}: {p} vs {q}"
            );
        }
    }
    let (pa, pb) = (
        LearnedPolicy::load(&m1).unwrap(),
        LearnedPolicy::load(&m2).unwrap(),
    );
    let (va, vb) = (
        serde_json::to_value(&pa.policy).unwrap(),
        serde_json::to_value(&pb.policy).unwrap(),
    );
    assert_eq!(va["kappa"], "circle");
    for (x, y) in va["kappa_circle"]
        .as_array()
        .unwrap()
        .iter()
        .zip(vb["kappa_circle"].as_array().unwrap())
    {
        let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
        assert!((x - y).abs() <= 1e-10, "circle {x} vs {y}");
    }
    // Text output says how much was read, in how many passes.
    let mut args = vec![
        "learn",
        bags_s.as_str(),
        "--task",
        "constant",
        "--constraints",
        "3",
        "-o",
        &m1s,
    ];
    args.extend(lwr_args(&urdf));
    let text = ok(&args);
    assert!(
        text.contains(&format!(
            "read {total} samples from 3 recording(s) in 1 pass"
        )),
        "{text}"
    );

    // One statistics file per recording (as `xargs -P` jobs would write them), merged: the
    // same model file, to the byte.
    let mut parts = Vec::new();
    for k in 0..3 {
        let bag = bags.join(format!("table_{k}.mcap")).display().to_string();
        let part = dir
            .join(format!("table_{k}.capl-stats"))
            .display()
            .to_string();
        let mut args = vec!["stats", bag.as_str(), "--task", "constant", "-o", &part];
        args.extend(lwr_args(&urdf));
        let v = json(&args);
        assert_eq!(v["recordings"][0]["name"], format!("table_{k}"));
        parts.push(part);
    }
    let m3 = dir.join("m3.json").display().to_string();
    let mut args = vec![
        "learn",
        "--task",
        "constant",
        "--constraints",
        "3",
        "-o",
        &m3,
        "--from-stats",
    ];
    args.extend(parts.iter().map(String::as_str));
    args.extend(lwr_args(&urdf));
    ok(&args);
    assert_eq!(std::fs::read(&m1).unwrap(), std::fs::read(&m3).unwrap());
    // The generic task in two rounds of files: round 1 as above, round 2 one job per
    // recording after round 1's files; merged, the model learnt from the recordings directly,
    // to the byte. Round 1 alone is refused, naming the command for round 2.
    let mg1 = dir.join("mg1.json").display().to_string();
    let mut args = vec!["learn", bags_s.as_str(), "--task", "generic", "-o", &mg1];
    args.extend(lwr_args(&urdf));
    ok(&args);
    let stats_of = |k: usize, round: usize, after: &[String]| {
        let bag = bags.join(format!("table_{k}.mcap")).display().to_string();
        let part = dir
            .join(format!("g{round}_{k}.capl-stats"))
            .display()
            .to_string();
        let mut args = vec!["stats", bag.as_str(), "--task", "generic", "-o", &part];
        if !after.is_empty() {
            args.push("--after");
            args.extend(after.iter().map(String::as_str));
        }
        args.extend(lwr_args(&urdf));
        let v = json(&args);
        assert_eq!(v["round"], round);
        part
    };
    let round1: Vec<String> = (0..3).map(|k| stats_of(k, 1, &[])).collect();
    let mg2 = dir.join("mg2.json").display().to_string();
    let learn_from = |files: &[String]| {
        let mut args = vec!["learn", "--task", "generic", "-o", &mg2, "--from-stats"];
        args.extend(files.iter().map(String::as_str));
        args.extend(lwr_args(&urdf));
        args.into_iter().map(str::to_owned).collect::<Vec<_>>()
    };
    let args = learn_from(&round1);
    let (code, msg) = fails(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 4, "{msg}");
    assert!(
        msg.contains("takes 2 rounds") && msg.contains("capl stats FILE --after"),
        "{msg}"
    );
    let mut all = round1.clone();
    all.extend((0..3).map(|k| stats_of(k, 2, &round1)));
    let args = learn_from(&all);
    ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(std::fs::read(&mg1).unwrap(), std::fs::read(&mg2).unwrap());
    // The first round merged into one file (`capl stats --merge`), round 2 after it: the same
    // model.
    let one = dir.join("g1_all.capl-stats").display().to_string();
    let mut args = vec!["stats", "--merge"];
    args.extend(round1.iter().map(String::as_str));
    args.extend(["-o", &one]);
    let v = json(&args);
    assert_eq!(v["merged"], 3);
    assert_eq!(v["recordings"].as_array().unwrap().len(), 3);
    let mut compact = vec![one.clone()];
    for k in 0..3 {
        let bag = bags.join(format!("table_{k}.mcap")).display().to_string();
        let part = dir
            .join(format!("g2m_{k}.capl-stats"))
            .display()
            .to_string();
        let mut args = vec!["stats", bag.as_str(), "--task", "generic", "--after", &one];
        args.extend(["-o", &part]);
        args.extend(lwr_args(&urdf));
        ok(&args);
        compact.push(part);
    }
    let args = learn_from(&compact);
    ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(std::fs::read(&mg1).unwrap(), std::fs::read(&mg2).unwrap());

    // Recordings name no robot; position-dependent constraints are the in-memory path's; a
    // capl dataset does not mix with recordings.
    let (code, msg) = fails(&["learn", &bags_s, "--task", "generic", "-o", &m1s]);
    assert_eq!(code, 2, "{msg}");
    assert!(msg.contains("--urdf FILE --base LINK --tip LINK"), "{msg}");
    let mut args = vec![
        "learn",
        bags_s.as_str(),
        "--constraint-local-models",
        "4",
        "-o",
        &m1s,
    ];
    args.extend(lwr_args(&urdf));
    let (code, msg) = fails(&args);
    assert_eq!(code, 2, "{msg}");
    assert!(
        msg.contains("--constraint-local-models") && msg.contains("capl import"),
        "{msg}"
    );
    let mut args = vec![
        "learn",
        bags_s.as_str(),
        ds_path.as_str(),
        "--task",
        "generic",
        "-o",
        &m1s,
    ];
    args.extend(lwr_args(&urdf));
    let (code, msg) = fails(&args);
    assert_eq!(code, 2, "{msg}");
    assert!(msg.contains("1 of the 4 files are capl datasets"), "{msg}");
}

/// The planar-surface task from statistics files, pass after pass as a batch script runs it:
/// each pass one `capl stats --after` job per recording, until `capl learn --from-stats` stops
/// exiting with 4 (another pass needed, named in its message); the model is the one `capl
/// learn` writes from the recordings, to the byte. On the shipped tracker recordings, with the
/// circle (4 passes) and with local models (linear κ, 3 passes).
#[test]
fn planar_statistics_passes_until_the_merge_stops_asking() {
    let dir = scratch("planar-passes");
    let recordings = [
        data("recordings/tracker_wiping.mcap"),
        data("recordings/tracker_curved.mcap"),
    ];
    let urdf = data("robots/tracker_xyz.urdf");
    let robot = ["--urdf", &urdf, "--base", "world", "--tip", "fingertip"];
    for (label, extra, passes) in [
        ("one", vec![], 4),
        ("local", vec!["--local-models", "3"], 3),
    ] {
        let with = |mut args: Vec<String>| {
            args.extend(robot.iter().map(|s| s.to_string()));
            args.extend(extra.iter().map(|s| s.to_string()));
            args
        };
        let direct = dir
            .join(format!("{label}-direct.json"))
            .display()
            .to_string();
        let mut args: Vec<String> = vec!["learn".into()];
        args.extend(recordings.iter().cloned());
        args.extend(["-o".into(), direct.clone()]);
        ok(&with(args).iter().map(String::as_str).collect::<Vec<_>>());

        let merged = dir
            .join(format!("{label}-merged.json"))
            .display()
            .to_string();
        let mut files: Vec<String> = Vec::new();
        let mut pass = 0;
        loop {
            pass += 1;
            assert!(pass <= passes, "{label}: pass {pass}");
            let mut made = Vec::new();
            for r in &recordings {
                let stem = Path::new(r).file_stem().unwrap().to_string_lossy();
                let out = dir.join(format!("{label}-{pass}-{stem}.capl-stats"));
                let mut args: Vec<String> = vec![
                    "stats".into(),
                    r.clone(),
                    "--task".into(),
                    "planar-surface".into(),
                ];
                if !files.is_empty() {
                    args.push("--after".into());
                    args.extend(files.iter().cloned());
                }
                args.extend(["-o".into(), out.display().to_string()]);
                let v = json(&with(args).iter().map(String::as_str).collect::<Vec<_>>());
                assert_eq!(v["round"], pass, "{label}");
                made.push(out.display().to_string());
            }
            files.extend(made);
            let mut args: Vec<String> = vec!["learn".into(), "-o".into(), merged.clone()];
            args.push("--from-stats".into());
            args.extend(files.iter().cloned());
            let args = with(args);
            let out = capl(&args.iter().map(String::as_str).collect::<Vec<_>>());
            match out.status.code() {
                Some(0) => break,
                Some(4) => {
                    let msg = String::from_utf8_lossy(&out.stderr);
                    assert!(msg.contains(&format!("pass {} (", pass + 1)), "{msg}");
                }
                code => panic!(
                    "{label}: exit {code:?}: {}",
                    String::from_utf8_lossy(&out.stderr)
                ),
            }
        }
        assert_eq!(pass, passes, "{label}");
        assert_eq!(
            std::fs::read(&direct).unwrap(),
            std::fs::read(&merged).unwrap(),
            "{label}"
        );
        // Every pass held, a further job is refused, saying so.
        let mut args: Vec<String> = vec!["stats".into(), recordings[0].clone()];
        args.extend(["--task".into(), "planar-surface".into(), "--after".into()]);
        args.extend(files.iter().cloned());
        args.extend([
            "-o".into(),
            dir.join("extra.capl-stats").display().to_string(),
        ]);
        let (code, msg) = fails(&with(args).iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(code, 2, "{msg}");
        assert!(msg.contains("hold every pass"), "{msg}");
    }
}

#[test]
fn learn_stream_reads_a_dataset_as_recordings_to_the_same_model() {
    let dir = scratch("learn-dataset-stream");
    let ds_path = data("demos/lwr4_wiping_3_tables.mcap");
    let ds = read_dataset(&ds_path).unwrap();
    let (m1, m2) = (dir.join("m1.json"), dir.join("m2.json"));
    let (m1s, m2s) = (m1.display().to_string(), m2.display().to_string());
    for task in ["generic", "planar-surface"] {
        let streamed = json(&["learn", &ds_path, "--stream", "--task", task, "-o", &m1s]);
        let memory = json(&["learn", &ds_path, "--task", task, "-o", &m2s]);
        let files = streamed["recordings"]["files"].as_array().unwrap();
        assert_eq!(files.len(), ds.demonstrations.len(), "{task}");
        for (f, d) in files.iter().zip(&ds.demonstrations) {
            assert_eq!(f["demonstration"], d.name(), "{task}");
            assert_eq!(f["samples"].as_u64().unwrap() as usize, d.len(), "{task}");
            assert_eq!(f["glitches_dropped"], 0, "{task}");
        }
        let (a, b) = (
            streamed["demonstrations"].as_array().unwrap(),
            memory["demonstrations"].as_array().unwrap(),
        );
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert_eq!(x["name"], y["name"], "{task}");
            assert_eq!(x["samples"], y["samples"], "{task}");
            assert_eq!(x["s"], y["s"], "{task}");
            for key in ["j", "j1", "j2"] {
                let (p, q) = (x[key].as_f64().unwrap(), y[key].as_f64().unwrap());
                assert!(
                    (p - q).abs() <= 1e-8 * p.abs().max(1e-12),
                    "{task} {key}: {p} vs {q}"
                );
            }
        }
        let (pa, pb) = (
            LearnedPolicy::load(&m1).unwrap(),
            LearnedPolicy::load(&m2).unwrap(),
        );
        assert_eq!(pa.robot, pb.robot, "{task}");
    }
    // Datasets and recordings in one streaming learn: the first two demonstrations as a
    // dataset, the third as a ROS 2 recording, give the whole dataset's model.
    let part = dir.join("part.mcap");
    capl::dataset::write_dataset(
        &part,
        &capl::dataset::Dataset {
            metadata: ds.metadata.clone(),
            demonstrations: ds.demonstrations[..2].to_vec(),
        },
    )
    .unwrap();
    let third = dir.join("third.mcap");
    capl::dataset::write_ros2_recording(
        &third,
        &ds.demonstrations[2],
        &capl::dataset::RecordingTopics::default(),
    )
    .unwrap();
    let (part_s, third_s) = (part.display().to_string(), third.display().to_string());
    let mixed = json(&[
        "learn", &part_s, &third_s, "--stream", "--task", "generic", "-o", &m1s,
    ]);
    let memory = json(&["learn", &ds_path, "--task", "generic", "-o", &m2s]);
    let names: Vec<&str> = mixed["recordings"]["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["demonstration"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            ds.demonstrations[0].name(),
            ds.demonstrations[1].name(),
            "third"
        ]
    );
    let (a, b) = (
        mixed["demonstrations"].as_array().unwrap(),
        memory["demonstrations"].as_array().unwrap(),
    );
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x["samples"], y["samples"]);
        for key in ["j", "j1", "j2"] {
            let (p, q) = (x[key].as_f64().unwrap(), y[key].as_f64().unwrap());
            assert!(
                (p - q).abs() <= 1e-8 * p.abs().max(1e-12),
                "mixed {key}: {p} vs {q}"
            );
        }
    }
    // Statistics of a dataset, round by round, merge to the model its streaming learn writes
    // (on the shipped robot the files name: no --urdf needed).
    let (d1, d2) = (
        dir.join("d1.capl-stats").display().to_string(),
        dir.join("d2.capl-stats").display().to_string(),
    );
    let v = json(&["stats", &ds_path, "--task", "generic", "-o", &d1]);
    assert_eq!(v["round"], 1);
    let names: Vec<&str> = v["recordings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["name"].as_str().unwrap())
        .collect();
    let expected: Vec<&str> = ds.demonstrations.iter().map(|d| d.name()).collect();
    assert_eq!(names, expected);
    let v = json(&[
        "stats", &ds_path, "--task", "generic", "--after", &d1, "-o", &d2,
    ]);
    assert_eq!(v["round"], 2);
    let args = vec![
        "learn",
        "--from-stats",
        &d1,
        &d2,
        "--task",
        "generic",
        "-o",
        &m2s,
    ];
    ok(&args);
    ok(&[
        "learn", &ds_path, "--stream", "--task", "generic", "-o", &m1s,
    ]);
    assert_eq!(std::fs::read(&m1).unwrap(), std::fs::read(&m2).unwrap());

    // Datasets of two robots are refused, naming both files.
    let other = data("demos/iiwa7_wiping.mcap");
    let (code, err) = fails(&["learn", &ds_path, &other, "--stream", "-o", &m1s]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("iiwa7_wiping.mcap") && err.contains("another URDF"),
        "{err}"
    );
    // Without --stream, several datasets are refused with the hint.
    let (code, err) = fails(&["learn", &ds_path, &part_s, "-o", &m1s]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--stream"), "{err}");

    // What streaming does not do is refused, naming the option.
    for extra in [&["--segments"][..], &["--robust", "tukey"]] {
        let mut args = vec!["learn", ds_path.as_str(), "--stream", "-o", &m1s];
        args.extend_from_slice(extra);
        let (code, err) = fails(&args);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains(extra[0]), "{err}");
    }
}
