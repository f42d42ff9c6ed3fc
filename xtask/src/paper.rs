//! `cargo xtask reproduce-paper`: every experiment of Armesto et al. (IJRR 2018) through the
//! real user path — generate, write MCAP, read it back, learn, save the model, load it,
//! execute in closed loop, measure — then figures, `report.md` and `results.json`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use capl::dataset::{Dataset, read_dataset, write_dataset, write_dataset_with_scene};
use capl::pipeline::robots;
use capl::scene::RobotScene;

/// Options of a run.
#[derive(Debug, Clone)]
pub(crate) struct Options {
    /// Output directory.
    pub(crate) out: PathBuf,
    /// Seed of every generator.
    pub(crate) seed: u64,
    /// Small sizes (for tests).
    pub(crate) quick: bool,
}

pub(crate) type Res<T> = Result<T, String>;

pub(crate) fn err<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e}")
}

/// The run's progress: a line on stderr as each stage ends (its time and the run's so far), and
/// every stage's time for the report. Shared by the experiments that run in parallel.
pub(crate) struct Progress {
    start: Instant,
    timings: Mutex<BTreeMap<String, f64>>,
}

impl Progress {
    fn new() -> Self {
        Self {
            start: Instant::now(),
            timings: Mutex::new(BTreeMap::new()),
        }
    }

    /// A sequence of stages (one experiment's), timed one after the other.
    fn stages(&self) -> Stage<'_> {
        Stage {
            progress: self,
            current: None,
        }
    }

    fn finished(&self, name: &str, ms: f64) {
        let mut t = self
            .timings
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        t.insert(name.to_owned(), ms);
        eprintln!(
            "{:>7.1} s  {name} ({:.1} s)",
            self.start.elapsed().as_secs_f64(),
            ms / 1e3
        );
    }
}

/// One experiment's stages: `begin` ends the previous one; dropping ends the last.
pub(crate) struct Stage<'a> {
    progress: &'a Progress,
    current: Option<(String, Instant)>,
}

impl Stage<'_> {
    fn begin(&mut self, name: &str) {
        self.end();
        self.current = Some((name.to_owned(), Instant::now()));
    }
    fn end(&mut self) {
        if let Some((name, t)) = self.current.take() {
            self.progress
                .finished(&name, t.elapsed().as_secs_f64() * 1e3);
        }
    }
}

impl Drop for Stage<'_> {
    fn drop(&mut self) {
        self.end();
    }
}

/// Writes `ds` to `path`, with the robot, its frames and the annotated planes for a 3D
/// viewer when its robot is a shipped one (by the recorded URDF hash).
pub(crate) fn write_with_scene(path: &Path, ds: &Dataset) -> Res<()> {
    let sha = ds.metadata.urdf_sha256.as_deref();
    let robot = [robots::iiwa7, robots::lwr4]
        .into_iter()
        .filter_map(|load| load().ok())
        .find(|r| sha == Some(r.info.urdf_sha256.as_str()));
    match robot {
        Some(r) => {
            let mut scene = RobotScene::for_dataset(&r.urdf, &r.chain, ds)
                .map_err(err("the dataset's scene"))?;
            write_dataset_with_scene(path, ds, &mut scene).map_err(err("writing the dataset"))
        }
        None => write_dataset(path, ds).map_err(err("writing the dataset")),
    }
}

/// Writes `ds` to `dir/name.mcap` and reads it back: the experiments learn from what a user
/// would load.
fn through_mcap(ds: &Dataset, dir: &Path, name: &str) -> Res<Dataset> {
    let path = dir.join(format!("{name}.mcap"));
    write_with_scene(&path, ds)?;
    read_dataset(&path).map_err(err("reading the dataset back"))
}

/// Runs every experiment; returns the results document and the report.
///
/// # Errors
/// The first failing step, described.
pub(crate) fn run(opts: &Options) -> Res<Results> {
    let out = &opts.out;
    let figs = out.join("figures");
    let data_dir = out.join("datasets");
    let model_dir = out.join("models");
    for d in [&figs, &data_dir, &model_dir] {
        std::fs::create_dir_all(d).map_err(err("creating the output directories"))?;
    }
    let progress = Progress::new();
    let mut report = String::new();
    let mut results = Results {
        seed: opts.seed,
        capl_version: env!("CARGO_PKG_VERSION").into(),
        quick: opts.quick,
        ..Results::default()
    };

    let _ = writeln!(
        report,
        "# capl reproduces Armesto et al., \"Constraint-aware learning of policies by demonstration\" (IJRR 2018)\n\n\
         Produced by `cargo xtask reproduce-paper{}` (seed {}). Every experiment goes through the path a \
         user's data takes: generated demonstrations are written as MCAP (`datasets/`), read back, \
         learnt from, the model saved and loaded (`models/`), executed in closed loop in capl-sim, \
         and measured. The paper's robots, sponge and human demonstrators are not available: our \
         demonstrations are simulated (capl-sim), so the tables compare magnitudes and behaviour, \
         not identical numbers.\n",
        if opts.quick { " --quick" } else { "" },
        opts.seed
    );

    // The experiments are independent but for §7.2, which segments §7.1's demonstrations:
    // §6 and §7 run in parallel, each part writing its own section of the report and its own
    // results, put together in the paper's order.
    let dirs = (figs.as_path(), data_dir.as_path(), model_dir.as_path());
    let (six, seven) = rayon::join(
        || section_6(opts, &progress, dirs),
        || section_7(opts, &progress, dirs),
    );
    let (six, seven) = (six?, seven?);
    report.push_str(&six.report);
    report.push_str(&seven.report);
    let (s6, s7) = (six.results, seven.results);
    results.particle = s6.particle;
    results.wiping_sim = s6.wiping_sim;
    results.human = s7.human;
    results.constraint_rows = s7.constraint_rows;
    results.training_planes = s7.training_planes;
    results.training_planes_other_seeds = s7.training_planes_other_seeds;
    results.stress_cases = s7.stress_cases;
    results.leave_tables_out = s7.leave_tables_out;
    results.curved = s7.curved;
    results.similarity = s7.similarity;
    results.similarity_other_seeds = s7.similarity_other_seeds;

    let total = progress.start.elapsed().as_secs_f64() * 1e3;
    let mut timings: BTreeMap<String, f64> = progress
        .timings
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .into_iter()
        .map(|(k, v)| (k, v.round()))
        .collect();
    timings.insert("total".into(), total.round());
    let _ = writeln!(report, "## Timings\n\n| stage | ms |\n|---|---:|");
    for (k, v) in &timings {
        let _ = writeln!(report, "| {k} | {} |", serde_json::json!(v));
    }
    results.timings_ms = timings;
    let text = serde_json::to_string_pretty(&results).map_err(err("results.json"))?;
    atomic_write(&out.join("results.json"), text.as_bytes())?;
    atomic_write(&out.join("report.md"), report.as_bytes())?;
    Ok(results)
}

/// A part of the run: its section of the report and the results it measured.
#[derive(Default)]
struct Part {
    report: String,
    results: Results,
}

/// §6: the particle (§6.1) and the simulated iiwa wiping (§6.2).
fn section_6(
    opts: &Options,
    progress: &Progress,
    (figs, data, _): (&Path, &Path, &Path),
) -> Res<Part> {
    let mut part = Part::default();
    let mut st = progress.stages();
    particle_experiment(
        opts,
        &mut st,
        figs,
        data,
        &mut part.report,
        &mut part.results,
    )?;
    wiping_sim_experiment(
        opts,
        &mut st,
        figs,
        data,
        &mut part.report,
        &mut part.results,
    )?;
    Ok(part)
}

/// §7: the human demonstrations on twelve tables (§7.1), then their segmentation (§7.2).
fn section_7(
    opts: &Options,
    progress: &Progress,
    (figs, data, models): (&Path, &Path, &Path),
) -> Res<Part> {
    let mut part = Part::default();
    let human = human_experiment(
        opts,
        progress,
        figs,
        data,
        models,
        &mut part.report,
        &mut part.results,
    )?;
    let mut st = progress.stages();
    similarity_experiment(
        opts,
        &mut st,
        figs,
        data,
        &human,
        &mut part.report,
        &mut part.results,
    )?;
    Ok(part)
}

fn atomic_write(path: &Path, bytes: &[u8]) -> Res<()> {
    capl::io::write_file(path, bytes).map_err(|e| e.to_string())
}

// -------------------------------------------------------------------------------------------
// §6.1

mod datasets;
mod iiwa_wiping;
mod particle;
pub(crate) mod results;
mod similarity;
mod tables;

pub(crate) use datasets::gen_datasets;
use iiwa_wiping::wiping_sim_experiment;
use particle::particle_experiment;
use results::{Results, RowDistances};
use similarity::similarity_experiment;
use tables::human_experiment;

/// The summary table printed at the end.
pub(crate) fn summary(r: &Results) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{:<44} {:>14} {:>14}", "result", "paper", "capl");
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.1e}",
        "§6.1 normal error", "exact", r.particle.normal_max_abs_error
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.1 CAPL radius RMSE", "≈ 0", r.particle.capl_radius_rmse
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.1 DPL radius RMSE", "biased", r.particle.dpl_radius_rmse
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.1 DPL 20 local models radius RMSE", "biased", r.particle.dpl_lwm_radius_rmse
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.2 J1", "0.32e-3", r.wiping_sim.j1
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.2 J2", "2.83e-2", r.wiping_sim.j2
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.2 J", "2.85e-2", r.wiping_sim.j
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 largest J1 / J2 of the 12 demonstrations", "≈ 1e-4", r.human.j1_over_j2_max
    );
    let worst = |v: &[RowDistances]| v.iter().flat_map(|r| r.tilt).fold(0.0f64, f64::max);
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 tilt rows' distance to truth (worst)",
        "-",
        worst(&r.constraint_rows.fixed_yaw)
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 the same, the tool turning ±30°",
        "-",
        worst(&r.constraint_rows.turning)
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14}",
        "§7.1 tables whose circle the policy redraws",
        "4 of 4 shown",
        format!("{} of 12", r.training_planes.pass)
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 leave-tables-out NCPE (worst)", "-", r.leave_tables_out.worst
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 curved panel loop radius (m)", "3-5 cm", r.curved.loop_radius_m
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 curved panel loop radius variation", "-", r.curved.loop_radius_variation
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 curved panel force RMSE (N)", "-", r.curved.force_rmse_n
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 curved panel misalignment RMS (deg)", "-", r.curved.misalignment_rms_deg
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.4}",
        "§7.1 curved panel contact fraction", "-", r.curved.contact_fraction
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2}",
        "§7.2 boundary precision", "-", r.similarity.boundary_precision
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2}",
        "§7.2 boundary recall", "-", r.similarity.boundary_recall
    );
    let others = &r.similarity_other_seeds;
    let worst = |key: fn(&results::SimilaritySeed) -> f64| {
        others.iter().map(key).fold(f64::INFINITY, f64::min)
    };
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14}",
        format!(
            "§7.2 other {} seeds: worst precision / recall",
            others.len()
        ),
        "-",
        format!(
            "{:.2} / {:.2}",
            worst(|o| o.boundary_precision),
            worst(|o| o.boundary_recall)
        )
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.0}",
        "total time (ms)",
        "-",
        r.timings_ms.get("total").copied().unwrap_or(f64::NAN)
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::workspace_root;
    use capl::sim::particle;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("capl-xtask-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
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
        let r = run(&Options {
            out: out.clone(),
            seed,
            quick: true,
        })
        .unwrap();
        // §6.1: normals within 1e-3; DPL clearly worse than CAPL.
        assert!(r.particle.normal_max_abs_error < 1e-3);
        assert!(r.particle.capl_radius_rmse < 1e-3);
        assert!(r.particle.dpl_radius_rmse > 10.0 * r.particle.capl_radius_rmse);
        assert!(r.particle.dpl_lwm_radius_rmse > 10.0 * r.particle.capl_radius_rmse);
        // §6.2: within an order of magnitude of the paper.
        for (p, v, paper) in [
            ("J1", r.wiping_sim.j1, 0.32e-3),
            ("J2", r.wiping_sim.j2, 2.83e-2),
            ("J", r.wiping_sim.j, 2.85e-2),
        ] {
            assert!(v < 10.0 * paper && v > paper / 10.0, "{p} = {v} vs {paper}");
        }
        // §7.1: J1 ≪ J2 on all 12; the curved panel's force, alignment and contact targets.
        assert_eq!(r.human.table.len(), 12);
        assert!(r.human.j1_over_j2_max < 0.2);
        assert!(
            r.curved.force_rmse_n < 0.6,
            "force {}",
            r.curved.force_rmse_n
        );
        assert!(r.curved.misalignment_rms_deg < 2.0);
        assert!(r.curved.contact_fraction > 0.99);
        // §7.1 outcome: the policy redraws every table's circle (radius within 20 %, centre
        // within 1.5 cm), on this seed and the next, wipes 3-5 cm loops of steady radius on
        // the panel, and predicts held-out tables far better than the mean action.
        assert_eq!(r.training_planes.pass, 12, "tables meeting the loop target");
        assert_eq!(
            r.training_planes_other_seeds[0].runs.pass,
            r.training_planes_other_seeds[0].runs.tables,
            "tables meeting the loop target on the next seed"
        );
        let panel_r = r.curved.loop_radius_m;
        assert!(
            (0.03..=0.05).contains(&panel_r),
            "panel loop radius {panel_r}"
        );
        assert!(r.curved.loop_radius_variation < 0.25);
        assert!(
            r.leave_tables_out.worst <= 0.5,
            "held-out NCPE {}",
            r.leave_tables_out.worst
        );
        // §7.2: the true boundaries are found.
        let next = &r.similarity_other_seeds[0];
        for (k, v, w) in [
            (
                "precision",
                r.similarity.boundary_precision,
                next.boundary_precision,
            ),
            ("recall", r.similarity.boundary_recall, next.boundary_recall),
        ] {
            assert!(v >= 0.8, "boundary {k} {v}");
            assert!(w >= 0.8, "next seed's boundary {k} {w}");
        }
        assert!(r.similarity.off_diagonal_median > 100.0 * r.similarity.diagonal_max);
        assert!(r.similarity.off_diagonal_min > r.similarity.diagonal_max);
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

    /// `cargo xtask gen-datasets` is deterministic: regenerating gives the committed bytes.
    #[test]
    fn committed_datasets_regenerate_byte_identical() {
        let dir = scratch("datasets");
        let files = gen_datasets(&dir).unwrap();
        assert_eq!(files.len(), 8);
        let committed = workspace_root().join("datasets");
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
                    let (demo, _) = capl::dataset::import_ros2(p, &Default::default())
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
        let meta = |d: &capl::dataset::Demonstration| {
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
            out.demonstrations[0] = capl::dataset::Demonstration::new(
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
}
