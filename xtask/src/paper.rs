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
