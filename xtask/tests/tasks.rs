//! The tasks as a user runs them: `cargo xtask reproduce-paper --quick`, `compare --quick` and
//! `gen-datasets`, each the built binary in a process of its own, judged by what it wrote.

use std::path::{Path, PathBuf};
use std::process::Command;

use capl::dataset::{Dataset, Demonstration, import_ros2, read_dataset, write_dataset};
use capl::sim::particle;
use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-xtask-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Runs `cargo xtask <args>` (the test build's binary) and returns its stdout; fails with its
/// stderr.
fn xtask(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "xtask {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The number at `pointer` (a JSON pointer) of `v`.
fn num(v: &Value, pointer: &str) -> f64 {
    v.pointer(pointer)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("{pointer} is not a number in the results"))
}

/// `reproduce-paper --quick` runs every experiment and meets its targets.
#[test]
fn quick_run_meets_the_targets() {
    for seed in [2018, 5] {
        quick_run(seed);
    }
}

fn quick_run(seed: u64) {
    let out = scratch(&format!("quick-{seed}"));
    let seed_arg = seed.to_string();
    let printed = xtask(&[
        "reproduce-paper",
        "--quick",
        "--seed",
        &seed_arg,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(printed.contains("report: "), "{printed}");
    let r = json(&out.join("results.json"));
    let n = |p: &str| num(&r, p);
    assert_eq!(n("/seed"), seed as f64);
    // §6.1: normals within 1e-3; DPL clearly worse than CAPL.
    assert!(n("/particle/normal_max_abs_error") < 1e-3);
    let capl = n("/particle/capl_radius_rmse");
    assert!(capl < 1e-3);
    assert!(n("/particle/dpl_radius_rmse") > 10.0 * capl);
    assert!(n("/particle/dpl_lwm_radius_rmse") > 10.0 * capl);
    // §6.2: within an order of magnitude of the paper.
    for (p, paper) in [("j1", 0.32e-3), ("j2", 2.83e-2), ("j", 2.85e-2)] {
        let v = n(&format!("/wiping_sim/{p}"));
        assert!(v < 10.0 * paper && v > paper / 10.0, "{p} = {v} vs {paper}");
    }
    // §7.1: J1 ≪ J2 on all 12; the curved panel's force, alignment and contact targets.
    assert_eq!(r["human"]["table"].as_array().map(Vec::len), Some(12));
    assert!(n("/human/j1_over_j2_max") < 0.2);
    let force = n("/curved/force_rmse_n");
    assert!(force < 0.6, "force {force}");
    assert!(n("/curved/misalignment_rms_deg") < 2.0);
    assert!(n("/curved/contact_fraction") > 0.99);
    // §7.1 outcome: the policy redraws every table's circle (radius within 20 %, centre
    // within 1.5 cm), on this seed and the next, wipes 3-5 cm loops of steady radius on the
    // panel, and predicts held-out tables far better than the mean action.
    assert_eq!(
        n("/training_planes/pass"),
        12.0,
        "tables meeting the loop target"
    );
    assert_eq!(
        n("/training_planes_other_seeds/0/pass"),
        n("/training_planes_other_seeds/0/tables"),
        "tables meeting the loop target on the next seed"
    );
    let panel_r = n("/curved/loop_radius_m");
    assert!(
        (0.03..=0.05).contains(&panel_r),
        "panel loop radius {panel_r}"
    );
    assert!(n("/curved/loop_radius_variation") < 0.25);
    let held_out = n("/leave_tables_out/worst");
    assert!(held_out <= 0.5, "held-out NCPE {held_out}");
    // §7.2: the true boundaries are found.
    for k in ["precision", "recall"] {
        let v = n(&format!("/similarity/boundary_{k}"));
        let w = n(&format!("/similarity_other_seeds/0/boundary_{k}"));
        assert!(v >= 0.8, "boundary {k} {v}");
        assert!(w >= 0.8, "next seed's boundary {k} {w}");
    }
    let diagonal_max = n("/similarity/diagonal_max");
    assert!(n("/similarity/off_diagonal_median") > 100.0 * diagonal_max);
    assert!(n("/similarity/off_diagonal_min") > diagonal_max);
    // Outputs on disk: report, results, figures (PNG and SVG), datasets, the model.
    for f in [
        "report.md",
        "results.json",
        "figures/fig4_particle.png",
        "figures/fig4_particle.svg",
        "figures/fig13_window_similarity.png",
        "figures/fig11_force.svg",
        "datasets/lwr4_human_wiping.mcap",
        "datasets/lwr4_curved_panel_run.mcap",
        "models/lwr4_wiping_policy.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("| J1 | 0.32e-3 |"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn quick_comparison_writes_its_outputs_and_capl_is_accurate() {
    let out = scratch("compare");
    xtask(&["compare", "--quick", "--out", out.to_str().unwrap()]);
    for f in [
        "compare.json",
        "compare.md",
        "figures/compare_nupe_no_task.png",
        "figures/compare_ncpe_task.png",
        "figures/compare_time.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let doc = json(&out.join("compare.json"));
    let pts = doc["snr_sweep"][0]["points"].as_array().unwrap();
    assert_eq!(pts.len(), 2);
    // Noiseless-ish (50 dB), no task: capl's constrained error is small.
    let capl = num(&pts[0], "/methods/capl/ncpe/median");
    assert!(capl < 0.05, "capl NCPE at 50 dB: {capl}");
    // The measured SNR is the asked one.
    for p in pts {
        assert!((num(p, "/snr_db") - num(p, "/measured_snr_db")).abs() < 0.5);
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// `cargo xtask gen-datasets` is deterministic: regenerating gives the committed content.
#[test]
fn committed_datasets_regenerate_byte_identical() {
    let dir = scratch("datasets");
    let printed = xtask(&["gen-datasets", "--out", dir.to_str().unwrap()]);
    let files: Vec<PathBuf> = printed
        .lines()
        .filter_map(|l| l.strip_prefix("wrote "))
        .map(PathBuf::from)
        .collect();
    assert_eq!(files.len(), 8, "{printed}");
    let committed = root().join("datasets");
    for f in files {
        let name = f.strip_prefix(&dir).unwrap();
        let want = std::fs::read(committed.join(name)).unwrap_or_else(|e| {
            panic!(
                "datasets/{}: {e}; run cargo xtask gen-datasets",
                name.display()
            )
        });
        // Bytes may differ where the platform's libm rounds a sine or an exponential
        // differently; the content must be the same everywhere.
        if let Err(e) = same_content(&committed.join(name), &f) {
            panic!(
                "datasets/{} differs from a fresh generation: {e}",
                name.display()
            );
        }
        let got = std::fs::read(&f).unwrap();
        if want != got {
            eprintln!(
                "datasets/{}: the same content in other bytes (this platform's libm)",
                name.display()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Relative tolerance of [`same_content`]: far above a few rounding differences carried
/// through a generator, far below any change of what is generated.
const CONTENT_TOLERANCE: f64 = 1e-9;

/// `Ok` when the two datasets (or ROS 2 recordings) hold the same demonstrations: names,
/// joints, stamps, annotations and metadata exactly, values within [`CONTENT_TOLERANCE`]
/// of the largest magnitude of their series.
fn same_content(want: &Path, got: &Path) -> Result<(), String> {
    let load = |p: &Path| -> Result<Dataset, String> {
        match read_dataset(p) {
            Ok(ds) => Ok(ds),
            Err(_) => {
                let (demo, _) = import_ros2(p, &Default::default())
                    .map_err(|e| format!("{}: {e}", p.display()))?;
                Ok(Dataset {
                    metadata: Default::default(),
                    demonstrations: vec![demo],
                })
            }
        }
    };
    let (a, b) = (load(want)?, load(got)?);
    if a.metadata != b.metadata || a.demonstrations.len() != b.demonstrations.len() {
        return Err("metadata or demonstration count".into());
    }
    let close = |what: &str, x: &[f64], y: &[f64]| -> Result<(), String> {
        let scale = x.iter().fold(1e-300f64, |m, v| m.max(v.abs()));
        match x.len() == y.len() {
            false => Err(format!("{what}: {} values against {}", x.len(), y.len())),
            true => match x.iter().zip(y).position(|(p, q)| {
                (p - q).abs().is_nan() || (p - q).abs() > CONTENT_TOLERANCE * scale
            }) {
                Some(k) => Err(format!("{what}[{k}]: {} against {}", x[k], y[k])),
                None => Ok(()),
            },
        }
    };
    // An import names the file it read; the rest of the metadata must agree.
    let meta = |d: &Demonstration| {
        let mut m = d.metadata().clone();
        m.remove("source_file");
        m
    };
    for (x, y) in a.demonstrations.iter().zip(&b.demonstrations) {
        let exact = x.name() == y.name()
            && x.joint_names() == y.joint_names()
            && x.stamps_ns() == y.stamps_ns()
            && x.annotations() == y.annotations()
            && meta(x) == meta(y)
            && x.velocity_source() == y.velocity_source();
        if !exact {
            return Err(format!(
                "'{}': names, stamps, annotations or metadata",
                x.name()
            ));
        }
        close("q", x.q(), y.q())?;
        close("u", x.u(), y.u())?;
        match (x.wrench(), y.wrench()) {
            (None, None) => {}
            (Some(w), Some(v)) if w.frame == v.frame => close("wrench", &w.data, &v.data)?,
            _ => return Err(format!("'{}': wrench", x.name())),
        }
    }
    Ok(())
}

/// The content comparison accepts rounding and nothing more: a value changed in its last
/// bits passes, one changed by 1e-8 of its series' magnitude or a stamp changed by 1 ns does
/// not.
#[test]
fn content_comparison_tells_rounding_from_change() {
    let dir = scratch("content");
    std::fs::create_dir_all(&dir).unwrap();
    let ds = particle().unwrap();
    let write = |name: &str, ds: &Dataset| {
        let p = dir.join(name);
        write_dataset(&p, ds).unwrap();
        p
    };
    let nudge = |f: &dyn Fn(&mut Vec<f64>, &mut Vec<u64>)| {
        let mut out = ds.clone();
        let d = &out.demonstrations[0];
        let (mut q, mut stamps) = (d.q().to_vec(), d.stamps_ns().to_vec());
        f(&mut q, &mut stamps);
        out.demonstrations[0] = Demonstration::new(
            d.name(),
            d.joint_names().to_vec(),
            stamps,
            q,
            d.u().to_vec(),
            d.velocity_source().clone(),
        )
        .unwrap();
        out
    };
    // The demonstration rebuilt from its arrays, then changed.
    let base = write("base.mcap", &nudge(&|_, _| {}));
    let ulp = write(
        "ulp.mcap",
        &nudge(&|q, _| q[5] = f64::from_bits(q[5].to_bits() + 3)),
    );
    assert_eq!(same_content(&base, &ulp), Ok(()));
    let digit = write(
        "digit.mcap",
        &nudge(&|q, _| q[5] += 1e-8 * q.iter().fold(0.0f64, |m, v| m.max(v.abs()))),
    );
    assert!(same_content(&base, &digit).is_err());
    let stamp = write("stamp.mcap", &nudge(&|_, t| t[3] += 1));
    assert!(same_content(&base, &stamp).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
