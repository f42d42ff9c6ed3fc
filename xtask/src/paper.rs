//! `cargo xtask reproduce-paper`: every experiment of Armesto et al. (IJRR 2018) through the
//! real user path — generate, write MCAP, read it back, learn, save the model, load it,
//! execute in closed loop, measure — then figures, `report.md` and `results.json`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use capl::constraint::{
    Constant, ConstraintModel, EstimationOptions, KMeansOptions, PlanarSurface, ReceptiveFields,
    boundary_score, similarity_matrix,
};
use capl::control::PrimaryTask;
use capl::dataset::{Dataset, RecordingTopics, read_dataset, write_dataset, write_ros2_recording};
use capl::kinematics::SerialChain;
use capl::linalg::faer::Mat;
use capl::pipeline::{self, ClosedLoop, DemoMats, KappaChoice, PlanarPolicyConfig, robots};

use crate::wiping;
use capl::plot::{Chart, Heatmap, Series, run_charts, write_chart, write_grid, write_heatmap};
use capl::policy::{
    FitOptions, LinearFeatures, LinearPolicy, LocallyWeightedFeatures, Policy, ProjectedSamples,
};
use capl::sim::{
    CurvedPanel, FingertipTracker, HumanDemos71, Iiwa62, Plane, RadiusDrift, particle,
    tracker_session, unsegmented_stream,
};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::{Value, json};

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

struct Stage {
    bar: ProgressBar,
    timings: BTreeMap<String, f64>,
    start: Instant,
    current: Option<(String, Instant)>,
}

impl Stage {
    fn new(total: u64) -> Self {
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        Self {
            bar,
            timings: BTreeMap::new(),
            start: Instant::now(),
            current: None,
        }
    }
    fn begin(&mut self, name: &str) {
        self.end();
        self.bar.set_message(name.to_owned());
        self.current = Some((name.to_owned(), Instant::now()));
    }
    fn end(&mut self) {
        if let Some((name, t)) = self.current.take() {
            self.timings.insert(name, t.elapsed().as_secs_f64() * 1e3);
            self.bar.inc(1);
        }
    }
}

/// Writes `ds` to `dir/name.mcap` and reads it back: the experiments learn from what a user
/// would load.
fn through_mcap(ds: &Dataset, dir: &Path, name: &str) -> Res<Dataset> {
    let path = dir.join(format!("{name}.mcap"));
    write_dataset(&path, ds).map_err(err("writing the dataset"))?;
    read_dataset(&path).map_err(err("reading the dataset back"))
}

/// Runs every experiment; returns the results document and the report.
///
/// # Errors
/// The first failing step, described.
pub(crate) fn run(opts: &Options) -> Res<Value> {
    let out = &opts.out;
    let figs = out.join("figures");
    let data_dir = out.join("datasets");
    let model_dir = out.join("models");
    for d in [&figs, &data_dir, &model_dir] {
        std::fs::create_dir_all(d).map_err(err("creating the output directories"))?;
    }
    let mut st = Stage::new(12);
    let mut report = String::new();
    let mut results = serde_json::Map::new();
    results.insert("seed".into(), json!(opts.seed));
    results.insert("capl_version".into(), json!(env!("CARGO_PKG_VERSION")));
    results.insert("quick".into(), json!(opts.quick));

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

    particle_experiment(opts, &mut st, &figs, &data_dir, &mut report, &mut results)?;
    wiping_sim_experiment(opts, &mut st, &figs, &data_dir, &mut report, &mut results)?;
    let human = human_experiment(
        opts,
        &mut st,
        &figs,
        &data_dir,
        &model_dir,
        &mut report,
        &mut results,
    )?;
    similarity_experiment(
        opts,
        &mut st,
        &figs,
        &data_dir,
        &human,
        &mut report,
        &mut results,
    )?;
    st.end();
    st.bar.finish_and_clear();
    let total = st.start.elapsed().as_secs_f64() * 1e3;
    let mut timings: serde_json::Map<String, Value> = st
        .timings
        .iter()
        .map(|(k, v)| (k.clone(), json!(v.round())))
        .collect();
    timings.insert("total".into(), json!(total.round()));
    results.insert("timings_ms".into(), Value::Object(timings.clone()));
    let _ = writeln!(report, "## Timings\n\n| stage | ms |\n|---|---:|");
    for (k, v) in &timings {
        let _ = writeln!(report, "| {k} | {} |", v);
    }
    let results = Value::Object(results);
    let text = serde_json::to_string_pretty(&results).map_err(err("results.json"))?;
    atomic_write(&out.join("results.json"), text.as_bytes())?;
    atomic_write(&out.join("report.md"), report.as_bytes())?;
    Ok(results)
}

fn atomic_write(path: &Path, bytes: &[u8]) -> Res<()> {
    capl::io::write_file(path, bytes).map_err(|e| e.to_string())
}

// -------------------------------------------------------------------------------------------
// §6.1

fn particle_experiment(
    opts: &Options,
    st: &mut Stage,
    figs: &Path,
    data_dir: &Path,
    report: &mut String,
    results: &mut serde_json::Map<String, Value>,
) -> Res<()> {
    st.begin("§6.1 particle");
    let ds = through_mcap(&particle().map_err(err("§6.1 data"))?, data_dir, "particle")?;
    let mats: Vec<DemoMats> = ds.demonstrations.iter().map(DemoMats::of).collect();
    let samples: Vec<_> = mats
        .iter()
        .map(DemoMats::samples)
        .collect::<Result<_, _>>()
        .map_err(err("§6.1"))?;
    let models: Vec<ConstraintModel<Constant>> = samples
        .iter()
        .map(|s| {
            ConstraintModel::fit(
                Constant::new(3),
                &[*s],
                EstimationOptions::with_constraints(1),
            )
        })
        .collect::<Result<_, _>>()
        .map_err(err("§6.1 constraints"))?;
    let normals: Vec<[f64; 3]> = models
        .iter()
        .map(|m| {
            let w = m.w_a();
            let v = [w[(0, 0)], w[(0, 1)], w[(0, 2)]];
            let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let sign = if v[2] < 0.0 { -1.0 } else { 1.0 };
            [sign * v[0] / norm, sign * v[1] / norm, sign * v[2] / norm]
        })
        .collect();
    let (s60, c60) = (60f64.to_radians().sin(), 60f64.to_radians().cos());
    let truth = [[0.0, -s60, c60], [0.0, s60, c60]];
    let normal_err = normals
        .iter()
        .zip(&truth)
        .map(|(a, b)| (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    let projected: Vec<ProjectedSamples> = models
        .iter()
        .zip(&samples)
        .map(|(m, s)| ProjectedSamples::from_constraint(m, s))
        .collect::<Result<_, _>>()
        .map_err(err("§6.1 projection"))?;
    let eq45 = LinearFeatures::new(3, 3, false);
    let capl =
        LinearPolicy::fit(eq45, &projected, FitOptions::default()).map_err(err("§6.1 CAPL"))?;
    let raw: Vec<ProjectedSamples> = samples
        .iter()
        .map(ProjectedSamples::unconstrained)
        .collect();
    let dpl = LinearPolicy::fit(eq45, &raw, FitOptions::default()).map_err(err("§6.1 DPL"))?;
    let all = Mat::from_fn(3, 1000, |i, t| mats[t / 500].q[(i, t % 500)]);
    let fields = ReceptiveFields::from_kmeans(
        all.as_ref(),
        20,
        KMeansOptions {
            seed: opts.seed,
            ..KMeansOptions::default()
        },
    )
    .map_err(err("§6.1 fields"))?;
    let lw = LocallyWeightedFeatures::new(LinearFeatures::new(3, 3, true), fields)
        .map_err(err("§6.1"))?;
    let dpl20 = LinearPolicy::fit(
        lw,
        &raw,
        FitOptions {
            ridge: 1e-9,
            ..FitOptions::default()
        },
    )
    .map_err(err("§6.1 DPL-20"))?;
    let unseen = [0.0, 0.0, 1.0];
    let planes = [truth[0], truth[1], unseen];
    let mut rows = Vec::new();
    let mut chart = Chart::new("Fig 4: particle policies (x-y view)", "x (m)", "y (m)").equal();
    for (k, m) in mats.iter().enumerate() {
        let pts = (0..500)
            .step_by(5)
            .map(|t| (m.q[(0, t)], m.q[(1, t)]))
            .collect();
        chart = chart.with(Series::dots(format!("training plane {}", k + 1), pts));
    }
    let mut rmse = BTreeMap::new();
    for (pi, n) in planes.iter().enumerate() {
        let mut row = Vec::new();
        for (name, p) in [
            ("CAPL", &capl as &dyn PolicyDyn),
            ("DPL", &dpl),
            ("DPL, 20 local models", &dpl20),
        ] {
            let path = p.rollout(*n)?;
            let e = pipeline::radius_rmse(&path);
            row.push(e);
            rmse.entry(name).or_insert_with(Vec::new).push(e);
            if pi != 1 {
                let label = if pi == 2 {
                    format!("{name}, unseen plane")
                } else {
                    format!("{name}, plane 1")
                };
                chart = chart.with(Series::line(
                    label,
                    path.iter().map(|x| (x[0], x[1])).collect(),
                ));
            }
        }
        rows.push(row);
    }
    write_chart(&figs.join("fig4_particle"), &chart).map_err(err("Fig 4"))?;
    let worst = |k: &str| rmse[k].iter().copied().fold(0.0, f64::max);
    results.insert(
        "particle".into(),
        json!({
            "normals": normals,
            "normal_max_abs_error": normal_err,
            "capl_radius_rmse": worst("CAPL"),
            "dpl_radius_rmse": worst("DPL"),
            "dpl_lwm_radius_rmse": worst("DPL, 20 local models"),
            "radius_rmse_per_plane": {"planes": planes, "capl": rmse["CAPL"], "dpl": rmse["DPL"], "dpl_lwm": rmse["DPL, 20 local models"]},
        }),
    );
    let _ = writeln!(
        report,
        "## §6.1 Particle on two planes (Fig 4)\n\n\
         Two circles of radius 1 about the origin in the planes at ±60° to the y axis, 500 samples each \
         (`datasets/particle.mcap`). Constraint: Φ_A = I₃, b = 0 (SVD). Policy: eq 45 (linear in x).\n\n\
         | quantity | paper | capl |\n|---|---|---|\n\
         | normal 1 | [0.0, -0.866, 0.5] | [{:.4}, {:.4}, {:.4}] |\n\
         | normal 2 | [0.0, 0.866, 0.5] | [{:.4}, {:.4}, {:.4}] |\n\
         | largest normal error | exact | {:.1e} |\n\n\
         Radius RMS error of the closed loop ẋ = N π(x) from x₀ = [1, 0, 0] (RK4, 5 s):\n\n\
         | plane | CAPL | DPL | DPL, 20 local models |\n|---|---|---|---|",
        normals[0][0],
        normals[0][1],
        normals[0][2],
        normals[1][0],
        normals[1][1],
        normals[1][2],
        normal_err
    );
    for (name, r) in ["training plane 1", "training plane 2", "unseen plane z = 0"]
        .iter()
        .zip(&rows)
    {
        let _ = writeln!(
            report,
            "| {name} | {:.2e} | {:.2e} | {:.2e} |",
            r[0], r[1], r[2]
        );
    }
    let _ = writeln!(
        report,
        "\nThe paper shows these as trajectories (Fig 4): CAPL reproduces the circle under every plane; \
         DPL is biased by the inconsistent actions at the planes' intersections, with one model and with \
         20 local models alike. Figure: `figures/fig4_particle.png`.\n"
    );
    Ok(())
}

/// Object-safe rollout for the three §6.1 policies.
trait PolicyDyn {
    fn rollout(&self, n: [f64; 3]) -> Res<Vec<[f64; 3]>>;
}

impl<P: Policy> PolicyDyn for P {
    fn rollout(&self, n: [f64; 3]) -> Res<Vec<[f64; 3]>> {
        pipeline::particle_rollout(self, n, [1.0, 0.0, 0.0], 0.005, 1000)
            .map_err(err("§6.1 rollout"))
    }
}

// -------------------------------------------------------------------------------------------
// §6.2

fn wiping_sim_experiment(
    opts: &Options,
    st: &mut Stage,
    figs: &Path,
    data_dir: &Path,
    report: &mut String,
    results: &mut serde_json::Map<String, Value>,
) -> Res<()> {
    st.begin("§6.2 iiwa7 wiping");
    let robot = robots::iiwa7().map_err(err("iiwa7"))?;
    let generator = Iiwa62 {
        seed: opts.seed ^ 0x62,
        ..Iiwa62::default()
    };
    let mut ds = generator.generate(&robot.chain).map_err(err("§6.2 data"))?;
    ds.metadata.urdf_file = Some(robot.info.urdf_file.clone());
    ds.metadata.urdf_sha256 = Some(robot.info.urdf_sha256.clone());
    let ds = through_mcap(&ds, data_dir, "iiwa7_wiping")?;
    let mats = pipeline::demo_mats(&ds, &robot.chain).map_err(err("§6.2"))?;
    let constraints =
        pipeline::learn_constraints(&robot.chain, &mats, 3, false).map_err(err("§6.2"))?;
    // The paper's Lemma 3 (the joint fit of eq 36) with its cubic κ regressors, whose J
    // values §6.2 reports.
    let cfg = PlanarPolicyConfig {
        eta: vec![0, 2, 6],
        kappa: KappaChoice::Cubic,
        prioritised: false,
        ..PlanarPolicyConfig::default()
    };
    let policy = pipeline::learn_planar_policy(&robot.chain, &mats, &constraints, &cfg)
        .map_err(err("§6.2 policy"))?;
    let table = pipeline::cost_table(&mats, &constraints, &policy).map_err(err("§6.2 costs"))?;
    let c = &table[0];
    // Figures 5-7: κ̃ = J^z u (measured) and the learnt κ(x); γ̃ = J^η u and γ(x); N π (truth,
    // noiseless) and the learnt π(x) under the learnt constraint.
    let d = &mats[0];
    let truth = &ds.demonstrations[0].annotations()[0].truth;
    let pi_true = truth.get("pi").cloned().unwrap_or_default();
    let mut fws = policy.features().workspace();
    let mut pws = policy.workspace(&constraints[0]);
    let (mut sec, mut pi) = (vec![0.0; 5], vec![0.0; 7]);
    let mut k_meas = vec![Vec::new(); 2];
    let mut k_est = vec![Vec::new(); 2];
    let mut g_meas = vec![Vec::new(); 3];
    let mut g_est = vec![Vec::new(); 3];
    let mut p_true = vec![Vec::new(); 7];
    let mut p_est = vec![Vec::new(); 7];
    let mut np = vec![0.0; 49];
    for t in 0..d.q.ncols() {
        let time = t as f64 * generator.dt;
        let q: Vec<f64> = (0..7).map(|i| d.q[(i, t)]).collect();
        let u: Vec<f64> = (0..7).map(|i| d.u[(i, t)]).collect();
        policy
            .secondary(&mut fws, &q, &mut sec)
            .map_err(err("§6.2 κ"))?;
        let js = fws.j_s();
        for i in 0..5 {
            let meas: f64 = (0..7).map(|j| js[i * 7 + j] * u[j]).sum();
            if i < 2 {
                k_meas[i].push((time, meas));
                k_est[i].push((time, sec[i]));
            } else {
                g_meas[i - 2].push((time, meas));
                g_est[i - 2].push((time, sec[i]));
            }
        }
        policy
            .evaluate(&constraints[0], &mut pws, &q, &mut pi)
            .map_err(err("§6.2 π"))?;
        pws.constraint().null_space_projector(&mut np);
        for i in 0..7 {
            let npt: f64 = (0..7)
                .map(|j| np[i * 7 + j] * pi_true.get(t * 7 + j).copied().unwrap_or(0.0))
                .sum();
            p_true[i].push((time, npt));
            p_est[i].push((time, pi[i]));
        }
    }
    let mut fig5 = Chart::new(
        "Fig 5: planar wiping policy κ",
        "t (s)",
        "tool speed in the plane (m/s)",
    );
    for i in 0..2 {
        let ax = ["x", "y"][i];
        fig5 = fig5.with(Series::dots(
            format!("κ̃_{ax} measured (noisy)"),
            k_meas[i].clone(),
        ));
        fig5 = fig5.with(Series::line(format!("κ_{ax} learnt"), k_est[i].clone()));
    }
    write_chart(&figs.join("fig5_kappa"), &fig5).map_err(err("Fig 5"))?;
    let mut fig6 = Chart::new(
        "Fig 6: joint-limit avoidance γ (joints 1, 3, 7)",
        "t (s)",
        "joint speed (rad/s)",
    );
    for i in 0..3 {
        let j = [1, 3, 7][i];
        fig6 = fig6.with(Series::dots(
            format!("γ̃ joint {j} measured"),
            g_meas[i].clone(),
        ));
        fig6 = fig6.with(Series::line(
            format!("γ joint {j} learnt"),
            g_est[i].clone(),
        ));
    }
    write_chart(&figs.join("fig6_gamma"), &fig6).map_err(err("Fig 6"))?;
    let mut fig7 = Chart::new(
        "Fig 7: null-space policy π (joints 1, 4, 5, 6)",
        "t (s)",
        "joint speed (rad/s)",
    );
    for &j in &[0usize, 3, 4, 5] {
        fig7 = fig7.with(Series::dots(
            format!("N π̃ joint {} (truth)", j + 1),
            p_true[j].clone(),
        ));
        fig7 = fig7.with(Series::line(
            format!("π joint {} learnt", j + 1),
            p_est[j].clone(),
        ));
    }
    write_chart(&figs.join("fig7_pi"), &fig7).map_err(err("Fig 7"))?;
    results.insert(
        "wiping_sim".into(),
        json!({"j1": c.j1, "j2": c.j2, "j": c.j, "samples": c.samples, "eigenvalues": constraints[0].eigenvalues()}),
    );
    let within = |v: f64, p: f64| {
        if v / p < 10.0 && p / v < 10.0 {
            "yes"
        } else {
            "no"
        }
    };
    let _ = writeln!(
        report,
        "## §6.2 Simulated KUKA LBR iiwa7 wiping (Figs 5-7)\n\n\
         One 1.5 s trajectory at 0.01 s on a randomly oriented table, circular wiping plus joint-limit \
         avoidance on joints 1, 3, 7, Gaussian noise of 5 % of each joint's velocity limit in the null space \
         (`datasets/iiwa7_wiping.mcap`; see capl-sim's `Iiwa62` for why the velocity limit). Constraint: \
         eq 29 regressors, b = 0 (SVD), s = 3. Policy: the planar-task regressors (cubic κ, affine γ on \
         joints 1, 3, 7; T = [A; J^z; J^η] is 8 x 7, inverted in task-priority least squares).\n\n\
         | cost | paper | capl | within 10x |\n|---|---|---|---|\n\
         | J1 | 0.32e-3 | {:.2e} | {} |\n| J2 | 2.83e-2 | {:.2e} | {} |\n| J | 2.85e-2 | {:.2e} | {} |\n\n\
         Figures: `figures/fig5_kappa.png`, `fig6_gamma.png`, `fig7_pi.png` (learnt policy as lines, \
         measured or true values as dots; the truth of Fig 7 is shown projected, N π̃, since only that part \
         of π acts and can be learnt).\n",
        c.j1,
        within(c.j1, 0.32e-3),
        c.j2,
        within(c.j2, 2.83e-2),
        c.j,
        within(c.j, 2.85e-2)
    );
    Ok(())
}

// -------------------------------------------------------------------------------------------
// §7.1

struct Human {
    dataset: Dataset,
    chain: SerialChain,
}

#[allow(clippy::too_many_arguments)]
fn human_experiment(
    opts: &Options,
    st: &mut Stage,
    figs: &Path,
    data_dir: &Path,
    model_dir: &Path,
    report: &mut String,
    results: &mut serde_json::Map<String, Value>,
) -> Res<Human> {
    st.begin("§7.1 demonstrations");
    let robot = robots::lwr4().map_err(err("LWR4+"))?;
    let chain = robot.chain.clone();
    let generator = HumanDemos71 {
        seed: opts.seed ^ 0x71,
        count: 12,
        samples: if opts.quick { 1200 } else { 2000 },
        ..HumanDemos71::default()
    };
    let mut ds = generator.generate(&chain).map_err(err("§7.1 data"))?;
    ds.metadata.urdf_file = Some(robot.info.urdf_file.clone());
    ds.metadata.urdf_sha256 = Some(robot.info.urdf_sha256.clone());
    let ds = through_mcap(&ds, data_dir, "lwr4_human_wiping")?;
    st.begin("§7.1 learning");
    let cfg = wiping::policy_config(opts.seed);
    let (mats, constraints, policy) = wiping::learn(&chain, &ds, &cfg)?;
    let table = pipeline::cost_table(&mats, &constraints, &policy).map_err(err("§7.1 costs"))?;
    let model = pipeline::planar_model_file(
        &robot.info,
        &constraints[0],
        &policy,
        table.clone(),
        vec!["one planar-task model, κ of eq 39 for the demonstrated circle, no η rows".to_owned()],
    );
    let loaded =
        pipeline::save_and_reload(&model, &model_dir.join("lwr4_wiping_policy.json"), &chain)
            .map_err(err("§7.1 model file"))?;
    let j1_below_j2 = table.iter().all(|r| r.j1 < 0.1 * r.j2);
    let j1_over_j2_max = table.iter().map(|r| r.j1 / r.j2).fold(0.0, f64::max);
    results.insert(
        "human".into(),
        json!({
            "table": table.iter().map(|r| json!({"demo": r.name, "j": r.j, "j1": r.j1, "j2": r.j2, "samples": r.samples})).collect::<Vec<_>>(),
            "j1_below_j2_everywhere": j1_below_j2,
            "j1_over_j2_max": j1_over_j2_max,
            "kappa": "circle (eq 39)",
            "model_file": "models/lwr4_wiping_policy.json",
        }),
    );
    let _ = writeln!(
        report,
        "## §7.1 Emulated human demonstrations, KUKA LWR4+ (Table 1, Figs 8, 10, 11)\n\n\
         12 tables (roll, pitch within ±30°), {} samples at 100 Hz each, several circles with speed and radius \
         drift, 1° alignment errors, posture drift and measurement noise (`datasets/lwr4_human_wiping.mcap`). \
         Each table's circle centre lies within 1 cm of one spot and its radius in 3.8-4.2 cm (a person's habitual circle), \
         with a radius wander of about ±5 mm the demonstrator corrects. One constraint per table (eq 29, b = 0, s = 3); one policy for all: \
         one planar-task model with κ of eq 39 for the circle the demonstrated path traces (tangential speed and radial \
         feedback; the feedback rate from how fast the demonstrated distance to the circle decorrelates, so the circle \
         attracts by construction) and no η rows (affine γ in two joints explains almost none of the demonstrator's \
         redundant motion, which through Lemma 3's joint-space weighting then biases κ). The model was saved to \
         `models/lwr4_wiping_policy.json` and loaded back for every closed-loop run below.\n\n\
         | demonstration | J | J1 | J2 | paper (its four shown) |\n|---|---|---|---|---|",
        generator.samples
    );
    let paper = [
        (1, "0.0206 / 0.81e-6 / 0.0199"),
        (2, "0.0445 / 2.36e-6 / 0.0431"),
        (4, "0.0319 / 2.39e-6 / 0.0302"),
        (7, "0.0199 / 4.43e-6 / 0.0175"),
    ];
    for (i, r) in table.iter().enumerate() {
        let p = paper
            .iter()
            .find(|(k, _)| *k == i + 1)
            .map_or("", |(_, v)| v);
        let _ = writeln!(
            report,
            "| {} | {:.4} | {:.2e} | {:.4} | {p} |",
            r.name, r.j, r.j1, r.j2
        );
    }
    let _ = writeln!(
        report,
        "\nJ1 below a tenth of J2 on every demonstration: **{}**; the largest J1 / J2 is {j1_over_j2_max:.3} (the \
         paper's Table 1 has J1 four orders below J2; ours is set by the emulated alignment errors and noise, \
         which the b = 0 constraint counts in J1).\n",
        if j1_below_j2 { "yes" } else { "no" }
    );

    // Fig 10: the geometric task on every training table.
    st.begin("§7.1 Fig 10 closed loop");
    let seconds = if opts.quick { 6.0 } else { 12.0 };
    let runs = wiping::run_tables(
        &chain,
        &ds,
        &loaded,
        generator.press_depth,
        seconds,
        opts.seed,
    )?;
    write_grid(
        &figs.join("fig10_training_planes"),
        &wiping::charts(&runs),
        4,
    )
    .map_err(err("Fig 10"))?;
    let (pass, max_r, max_c) = wiping::summary(&runs);
    let _ = writeln!(
        report,
        "Fig 10 (`figures/fig10_training_planes.png`, one panel per table in its plane): the policy with the geometric \
         task (eq 27) on every training table from its demonstration's first pose (on the demonstrated path), {seconds} s; \
         the loop is the least-squares circle of the path from {settle} s after contact, the demonstrated one that of the \
         whole demonstration. Target: radius within {rt:.0} % and centre within {ct:.1} cm of the demonstrated ones.\n\n\
         | table | demonstrated radius (m) | wiped loop radius (m) | radius error | centre error (m) | roundness (σ_r / r) | target met |\n\
         |---|---|---|---|---|---|---|",
        settle = wiping::SETTLE_S,
        rt = 100.0 * wiping::RADIUS_TOLERANCE,
        ct = 100.0 * wiping::CENTRE_TOLERANCE,
    );
    for r in &runs {
        let _ = writeln!(
            report,
            "| {} | {:.4} | {:.4} | {:+.1} % | {:.4} | {:.3} | {} |",
            r.name,
            r.demo.radius,
            r.run.map_or(f64::NAN, |f| f.radius),
            100.0 * r.radius_error,
            r.centre_error,
            r.run.map_or(f64::NAN, |f| f.roundness),
            if r.pass() { "yes" } else { "no" }
        );
    }
    let _ = writeln!(
        report,
        "\n**{pass} of {} tables** meet the target (largest radius error {:.1} %, largest centre error {:.4} m).\n",
        runs.len(),
        100.0 * max_r,
        max_c
    );
    results.insert(
        "training_planes".into(),
        json!({
            "tables": runs.iter().map(wiping::TableRun::to_json).collect::<Vec<_>>(),
            "pass": pass,
            "max_radius_error": max_r,
            "max_centre_error_m": max_c,
        }),
    );

    // Generalisation to tables the policy was not trained on.
    st.begin("§7.1 leave-tables-out");
    let held_out = wiping::leave_tables_out(&chain, &mats, &constraints, &cfg, 4)?;
    let worst = held_out.iter().fold(0.0f64, |a, (_, v)| a.max(*v));
    let mean = held_out.iter().map(|(_, v)| v).sum::<f64>() / held_out.len().max(1) as f64;
    let _ = writeln!(
        report,
        "Leave tables out: four rotations, each learning the policy on 9 tables and scoring NCPE (1 = no better \
         than the mean action) on the other 3 under their own learnt constraints: mean **{mean:.3}**, worst {worst:.3} \
         (target ≤ 0.5).\n\n| held-out table | NCPE |\n|---|---|"
    );
    for (name, v) in &held_out {
        let _ = writeln!(report, "| {name} | {v:.3} |");
    }
    results.insert(
        "leave_tables_out".into(),
        json!({
            "ncpe": held_out.iter().map(|(n, v)| json!({"demo": n, "ncpe": v})).collect::<Vec<_>>(),
            "mean": mean,
            "worst": worst,
        }),
    );

    // The same experiment on other seeds (other tables, circles and noise).
    st.begin("§7.1 other seeds");
    let seeds: Vec<u64> = if opts.quick {
        vec![opts.seed + 1]
    } else {
        vec![opts.seed + 1, opts.seed + 2]
    };
    let _ = writeln!(
        report,
        "\nThe same on other seeds (`--seed N` changes all of them):\n\n\
         | seed | tables met | largest radius error | largest centre error (m) |\n|---|---|---|---|\n\
         | {} | {pass} / {} | {:.1} % | {max_c:.4} |",
        opts.seed,
        runs.len(),
        100.0 * max_r
    );
    let mut other = Vec::new();
    for &seed in &seeds {
        let g = HumanDemos71 {
            seed: seed ^ 0x71,
            ..generator
        };
        let runs = wiping::stress_case(&chain, &g, &cfg, seconds, seed)?;
        let (p, r, c) = wiping::summary(&runs);
        let _ = writeln!(
            report,
            "| {seed} | {p} / {} | {:.1} % | {c:.4} |",
            runs.len(),
            100.0 * r
        );
        other.push(json!({"seed": seed, "pass": p, "tables": runs.len(), "max_radius_error": r, "max_centre_error_m": c}));
    }
    results.insert("training_planes_other_seeds".into(), Value::Array(other));

    // Stress cases: demonstrations no single state-dependent policy reproduces.
    st.begin("§7.1 stress cases");
    let wide = HumanDemos71 {
        centre_spread: [0.03, 0.05, 0.03],
        ..generator
    };
    let periodic = HumanDemos71 {
        radius_drift: RadiusDrift::Periodic,
        ..generator
    };
    let radii = HumanDemos71 {
        radius_range: [0.03, 0.05],
        ..generator
    };
    let _ = writeln!(
        report,
        "\nStress cases, learnt and run the same way (tables meeting the target):\n\n\
         | demonstrations | tables met | largest radius error | largest centre error (m) |\n|---|---|---|---|"
    );
    let mut stress = serde_json::Map::new();
    for (key, label, g) in [
        (
            "wide_centres",
            "centres spread over an ellipsoid of semi-axes 3 / 5 / 3 cm (circles of different tables cross with different centres)",
            wide,
        ),
        (
            "uncorrected_radius",
            "radius drifting as a cosine over five circles, never corrected (no data on how the circle attracts)",
            periodic,
        ),
        (
            "wide_radii",
            "radius drawn per table in 3-5 cm (one common circle is within 20 % of every table's only when the largest radius is at most 1.5 times the smallest)",
            radii,
        ),
    ] {
        let runs = wiping::stress_case(&chain, &g, &cfg, seconds, opts.seed)?;
        let (p, r, c) = wiping::summary(&runs);
        let _ = writeln!(
            report,
            "| {label} | {p} / {} | {:.0} % | {c:.3} |",
            runs.len(),
            100.0 * r
        );
        stress.insert(
            key.into(),
            json!({"pass": p, "tables": runs.len(), "max_radius_error": r, "max_centre_error_m": c}),
        );
    }
    results.insert("stress_cases".into(), Value::Object(stress));

    // Figs 8, 11: the force-based task on a curved panel.
    st.begin("§7.1 curved panel closed loop");
    let q0: Vec<f64> = ds.demonstrations[0].q()[..7].to_vec();
    let panel = pipeline::panel_below(&chain, &q0).map_err(err("curved panel"))?;
    let panel_desc = capl::sim::Surface::describe(&panel);
    let seconds = if opts.quick { 6.0 } else { 15.0 };
    let mut cl = ClosedLoop::new(Box::new(panel), &q0, seconds, PrimaryTask::Force);
    cl.seed = opts.seed;
    let log = pipeline::execute(&chain, loaded, cl).map_err(err("curved panel run"))?;
    let run_demo = log
        .to_demonstration("curved panel run", &chain)
        .map_err(err("run"))?;
    let mut run_ds = Dataset {
        metadata: ds.metadata.clone(),
        demonstrations: vec![run_demo],
    };
    run_ds.metadata.generator = Some(format!(
        "capl {}: closed loop on {panel_desc}",
        env!("CARGO_PKG_VERSION")
    ));
    write_dataset(data_dir.join("lwr4_curved_panel_run.mcap"), &run_ds).map_err(err("run MCAP"))?;
    let f_c = capl::control::ControllerConfig::default().f_c;
    let [mut fig8, mut fig11f, mut fig11a] = run_charts(&log, f_c, seconds, "on the curved panel");
    fig8.title = format!("Figs 8/11: {}", fig8.title);
    fig11f.title = format!("Fig 11: {}", fig11f.title);
    fig11a.title = format!("Fig 11: {}", fig11a.title);
    write_chart(&figs.join("fig11_curved_path"), &fig8).map_err(err("Fig 11 path"))?;
    write_chart(&figs.join("fig11_force"), &fig11f).map_err(err("Fig 11 force"))?;
    write_chart(&figs.join("fig11_misalignment"), &fig11a).map_err(err("Fig 11 misalignment"))?;
    let panel_loop = pipeline::fit_loop(&log.path_after(wiping::SETTLE_S), None);
    let (radius, variation) =
        panel_loop.map_or((f64::NAN, f64::NAN), |f| (f.radius, f.radius_variation));
    results.insert(
        "curved".into(),
        json!({
            "force_rmse_n": log.force_rmse,
            "misalignment_rms_deg": log.misalignment_rms_deg,
            "contact_fraction": log.contact_fraction,
            "approach_s": log.approach_s,
            "loop_radius_m": radius,
            "loop_radius_variation": variation,
            "robot_clamps": log.robot_clamps,
            "surface": panel_desc,
        }),
    );
    let _ = writeln!(
        report,
        "\nCurved panel with the force-based task (eqs 40-44), {panel_desc}, {seconds} s from the first \
         demonstration's first pose; the run is in `datasets/lwr4_curved_panel_run.mcap` (joint states, \
         commands, sensor wrench). Measured from 1 s after the first contact:\n\n\
         | quantity | target | capl |\n|---|---|---|\n\
         | normal-force RMS error | < 10 % of f_c = {:.1} N | {:.3} N |\n\
         | misalignment RMS | < 2° | {:.3}° |\n\
         | time in contact | > 99 % | {:.2} % |\n\
         | wiped loop radius (least-squares circle from {settle} s after contact) | 3-5 cm | {:.3} m |\n\
         | loop radius variation around the loop ((max - min) / r) | < 25 % | {:.1} % |\n\n\
         Figures: `figures/fig11_curved_path.png`, `fig11_force.png`, `fig11_misalignment.png`. The paper \
         shows the same qualitatively (a video of the real panel); it reports no force numbers.\n",
        0.1 * f_c,
        log.force_rmse,
        log.misalignment_rms_deg,
        100.0 * log.contact_fraction,
        radius,
        100.0 * variation,
        settle = wiping::SETTLE_S,
    );
    Ok(Human { dataset: ds, chain })
}

// -------------------------------------------------------------------------------------------
// §7.2

#[allow(clippy::too_many_arguments)]
fn similarity_experiment(
    opts: &Options,
    st: &mut Stage,
    figs: &Path,
    data_dir: &Path,
    human: &Human,
    report: &mut String,
    results: &mut serde_json::Map<String, Value>,
) -> Res<()> {
    st.begin("§7.2 similarity");
    let chain = &human.chain;
    let mats = pipeline::demo_mats(&human.dataset, chain).map_err(err("§7.2"))?;
    let samples: Vec<_> = mats
        .iter()
        .map(DemoMats::samples)
        .collect::<Result<_, _>>()
        .map_err(err("§7.2"))?;
    let reg = PlanarSurface::without_task(chain.clone());
    let sim = similarity_matrix(&reg, &samples, EstimationOptions::with_constraints(3))
        .map_err(err("§7.2 matrix"))?;
    let k = sim.normalised.nrows();
    let values: Vec<Vec<f64>> = (0..k)
        .map(|i| (0..k).map(|j| sim.normalised[(i, j)]).collect())
        .collect();
    write_heatmap(
        &figs.join("fig_similarity_12x12"),
        &Heatmap {
            title: "J1 between the 12 demonstrations (row: constraint of, column: data of)".into(),
            x_label: "demonstration".into(),
            y_label: "constraint learnt on demonstration".into(),
            values: values.clone(),
            log10: true,
        },
    )
    .map_err(err("similarity figure"))?;
    let diag_max = (0..k).map(|i| values[i][i]).fold(0.0, f64::max);
    let mut off: Vec<f64> = (0..k)
        .flat_map(|i| (0..k).filter(move |&j| j != i).map(move |j| (i, j)))
        .map(|(i, j)| values[i][j])
        .collect();
    off.sort_by(f64::total_cmp);
    let off_median = off.get(off.len() / 2).copied().unwrap_or(f64::NAN);
    let off_min = (0..k)
        .flat_map(|i| (0..k).filter(move |&j| j != i).map(move |j| (i, j)))
        .map(|(i, j)| values[i][j])
        .fold(f64::INFINITY, f64::min);

    st.begin("§7.2 stream and windows");
    let stream =
        unsegmented_stream(&human.dataset, 1.0, 2.0, opts.seed).map_err(err("§7.2 stream"))?;
    let stream = through_mcap(&stream, data_dir, "lwr4_unsegmented_stream")?;
    let s = &stream.demonstrations[0];
    let sm = DemoMats::of(s);
    let dt = 0.01;
    let mut fig12 = Chart::new(
        "Fig 12: the unsegmented stream (joint positions)",
        "t (s)",
        "q (rad)",
    );
    for j in 0..7 {
        fig12 = fig12.with(Series::line(
            format!("joint {}", j + 1),
            (0..s.len())
                .step_by(5)
                .map(|t| (t as f64 * dt, s.q()[7 * t + j]))
                .collect(),
        ));
    }
    write_chart(&figs.join("fig12_stream"), &fig12).map_err(err("Fig 12"))?;
    // Every threshold from the stream itself.
    let segmented =
        pipeline::segment_stream(chain, &sm, pipeline::StreamSegmentOptions::new(400, 50, 3))
            .map_err(err("§7.2 windows and segments"))?;
    let (ws, seg) = (&segmented.windows, &segmented.segmentation);
    let nw = ws.starts.len();
    let wvals: Vec<Vec<f64>> = (0..nw)
        .map(|i| (0..nw).map(|j| ws.matrix.normalised[(i, j)]).collect())
        .collect();
    write_heatmap(
        &figs.join("fig13_window_similarity"),
        &Heatmap {
            title: "Fig 13: J1 between 400-sample windows (step 50)".into(),
            x_label: "window".into(),
            y_label: "window".into(),
            values: wvals,
            log10: true,
        },
    )
    .map_err(err("Fig 13"))?;
    let truth: Vec<(usize, usize)> = s
        .annotations()
        .iter()
        .filter(|a| a.label.starts_with("table"))
        .map(|a| {
            (
                (a.start_s / dt).round() as usize,
                (a.end_s / dt).round() as usize + 1,
            )
        })
        .collect();
    let score = boundary_score(&seg.segments, &truth, 2 * 50);
    // The same on streams of other seeds (nothing was tuned on any of them).
    st.begin("§7.2 other seeds");
    let seeds: Vec<u64> = if opts.quick {
        vec![opts.seed + 1]
    } else {
        (1..=5).map(|k| opts.seed + k).collect()
    };
    let other: Vec<(u64, usize, f64, f64)> = seeds
        .par_iter()
        .map(|&seed| -> Res<(u64, usize, f64, f64)> {
            let g = HumanDemos71 {
                seed: seed ^ 0x71,
                count: 12,
                samples: if opts.quick { 1200 } else { 2000 },
                ..HumanDemos71::default()
            };
            let ds = g.generate(chain).map_err(err("§7.2 other seed"))?;
            let st = unsegmented_stream(&ds, 1.0, 2.0, seed).map_err(err("§7.2 other seed"))?;
            let d = &st.demonstrations[0];
            let r = pipeline::segment_stream(
                chain,
                &DemoMats::of(d),
                pipeline::StreamSegmentOptions::new(400, 50, 3),
            )
            .map_err(err("§7.2 other seed"))?;
            let t: Vec<(usize, usize)> = d
                .annotations()
                .iter()
                .filter(|a| a.label.starts_with("table"))
                .map(|a| {
                    (
                        (a.start_s / dt).round() as usize,
                        (a.end_s / dt).round() as usize + 1,
                    )
                })
                .collect();
            let sc = boundary_score(&r.segmentation.segments, &t, 2 * 50);
            Ok((seed, r.segmentation.segments.len(), sc.precision, sc.recall))
        })
        .collect::<Res<_>>()?;
    let est = segmented.estimated;
    results.insert(
        "similarity_other_seeds".into(),
        Value::Array(
            other
                .iter()
                .map(|&(seed, n, p, r)| json!({"seed": seed, "segments_found": n, "boundary_precision": p, "boundary_recall": r}))
                .collect(),
        ),
    );
    results.insert(
        "similarity".into(),
        json!({
            "diagonal_max": diag_max,
            "off_diagonal_min": off_min,
            "off_diagonal_median": off_median,
            "windows": nw,
            "segments_found": seg.segments.len(),
            "segments_true": truth.len(),
            "boundary_precision": score.precision,
            "boundary_recall": score.recall,
            "boundary_tolerance_samples": score.tolerance,
            "threshold": segmented.options.threshold,
            "max_own_residual": segmented.options.max_own_residual,
            "min_windows": segmented.options.min_windows,
            "class_ratio": est.map(|e| e.class_ratio),
        }),
    );
    let _ = writeln!(
        report,
        "## §7.2 Constraint similarity and segmentation (Figs 12, 13)\n\n\
         J1 (eq 46) between the 12 demonstrations, each constraint fitted on one and evaluated on another \
         (normalised by the mean ‖u‖² of the data; `figures/fig_similarity_12x12.png`): largest diagonal \
         entry {diag_max:.2e}, median off-diagonal {off_median:.2e}, smallest off-diagonal {off_min:.2e} (two tables \
         of similar tilt).\n\n\
         The 12 demonstrations joined into one stream with 1 s at rest and 2 s of free motion between tables \
         (`datasets/lwr4_unsegmented_stream.mcap`, Fig 12: `figures/fig12_stream.png`); window similarity with \
         400-sample windows every 50 samples ({nw} windows, Fig 13: `figures/fig13_window_similarity.png`); \
         automatic segmentation (`capl::pipeline::segment_stream`: capl-constraint's `segment` on the windows, \
         every threshold estimated from the stream — the similarity τ = {:.2e} splitting nearby window pairs \
         into one constraint and two (Otsu on their logarithms; the two classes {:.0}x apart), own residuals \
         up to {:.2e} (the far-out fence of the windows'), segments of at least {} windows (two windows' length) — \
         then `merge_segments` on whole segments: fragments of one table joined, short segments dropped, edges \
         trimmed to the samples the segment's constraint explains): {} segments found for {} tables; boundaries \
         within 100 samples: precision {:.2}, recall {:.2}. The paper shows the matrices (Figs 12-13) and \
         separates demonstrations by hand; it gives no precision or recall.\n\n\
         The same on the streams of other seeds:\n\n| seed | segments (of 12) | precision | recall |\n|---|---|---|---|",
        segmented.options.threshold,
        est.map_or(f64::NAN, |e| e.class_ratio),
        segmented.options.max_own_residual,
        segmented.options.min_windows,
        seg.segments.len(),
        truth.len(),
        score.precision,
        score.recall
    );
    for (seed, n, p, r) in &other {
        let _ = writeln!(report, "| {seed} | {n} | {p:.2} | {r:.2} |");
    }
    Ok(())
}

/// The summary table printed at the end.
pub(crate) fn summary(r: &Value) -> String {
    let g = |p: &str| r.pointer(p).and_then(Value::as_f64).unwrap_or(f64::NAN);
    let mut s = String::new();
    let _ = writeln!(s, "{:<44} {:>14} {:>14}", "result", "paper", "capl");
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.1e}",
        "§6.1 normal error",
        "exact",
        g("/particle/normal_max_abs_error")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.1 CAPL radius RMSE",
        "≈ 0",
        g("/particle/capl_radius_rmse")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.1 DPL radius RMSE",
        "biased",
        g("/particle/dpl_radius_rmse")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.1 DPL 20 local models radius RMSE",
        "biased",
        g("/particle/dpl_lwm_radius_rmse")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.2 J1",
        "0.32e-3",
        g("/wiping_sim/j1")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.2 J2",
        "2.83e-2",
        g("/wiping_sim/j2")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2e}",
        "§6.2 J",
        "2.85e-2",
        g("/wiping_sim/j")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 largest J1 / J2 of the 12 demonstrations",
        "≈ 1e-4",
        g("/human/j1_over_j2_max")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14}",
        "§7.1 tables whose circle the policy redraws",
        "4 of 4 shown",
        format!("{} of 12", g("/training_planes/pass"))
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 leave-tables-out NCPE (worst)",
        "-",
        g("/leave_tables_out/worst")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 curved panel loop radius (m)",
        "3-5 cm",
        g("/curved/loop_radius_m")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 curved panel loop radius variation",
        "-",
        g("/curved/loop_radius_variation")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 curved panel force RMSE (N)",
        "-",
        g("/curved/force_rmse_n")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.3}",
        "§7.1 curved panel misalignment RMS (deg)",
        "-",
        g("/curved/misalignment_rms_deg")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.4}",
        "§7.1 curved panel contact fraction",
        "-",
        g("/curved/contact_fraction")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2}",
        "§7.2 boundary precision",
        "-",
        g("/similarity/boundary_precision")
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.2}",
        "§7.2 boundary recall",
        "-",
        g("/similarity/boundary_recall")
    );
    let others = r
        .pointer("/similarity_other_seeds")
        .and_then(Value::as_array)
        .cloned()
        .unwrap_or_default();
    let worst = |key: &str| {
        others
            .iter()
            .filter_map(|o| o.get(key).and_then(Value::as_f64))
            .fold(f64::INFINITY, f64::min)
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
            worst("boundary_precision"),
            worst("boundary_recall")
        )
    );
    let _ = writeln!(
        s,
        "{:<44} {:>14} {:>14.0}",
        "total time (ms)",
        "-",
        g("/timings_ms/total")
    );
    s
}

/// The small datasets kept in `datasets/` (for the README and the CLI tutorial), written
/// deterministically from fixed seeds under `root`: capl datasets in `demos/`, and in
/// `recordings/` a plain ROS 2 recording as `ros2 bag record -s mcap` would write it.
///
/// # Errors
/// Generation or write errors.
pub(crate) fn gen_datasets(root: &Path) -> Res<Vec<PathBuf>> {
    let demos = root.join("demos");
    let recordings = root.join("recordings");
    for d in [&demos, &recordings] {
        std::fs::create_dir_all(d).map_err(err("creating the datasets directories"))?;
    }
    let mut written = Vec::new();
    let mut put = |name: &str, ds: &Dataset| -> Res<()> {
        let path = demos.join(name);
        write_dataset(&path, ds).map_err(err("writing a dataset"))?;
        written.push(path);
        Ok(())
    };
    put("particle.mcap", &particle().map_err(err("§6.1 data"))?)?;
    let iiwa = robots::iiwa7().map_err(err("iiwa7"))?;
    let mut ds = Iiwa62::default()
        .generate(&iiwa.chain)
        .map_err(err("§6.2 data"))?;
    ds.metadata.urdf_file = Some(iiwa.info.urdf_file.clone());
    ds.metadata.urdf_sha256 = Some(iiwa.info.urdf_sha256.clone());
    put("iiwa7_wiping.mcap", &ds)?;
    let lwr = robots::lwr4().map_err(err("LWR4+"))?;
    let mut ds = HumanDemos71 {
        count: 3,
        samples: 600,
        ..HumanDemos71::default()
    }
    .generate(&lwr.chain)
    .map_err(err("§7.1 data"))?;
    ds.metadata.urdf_file = Some(lwr.info.urdf_file.clone());
    ds.metadata.urdf_sha256 = Some(lwr.info.urdf_sha256.clone());
    put("lwr4_wiping_3_tables.mcap", &ds)?;

    // A wiping session on three other tables, recorded in one go: what `capl import` and
    // `capl segment` start from in the tutorial.
    let session = HumanDemos71 {
        seed: 0x5e55,
        count: 3,
        samples: 1000,
        ..HumanDemos71::default()
    }
    .generate(&lwr.chain)
    .map_err(err("session data"))?;
    let stream = unsegmented_stream(&session, 1.0, 2.0, 0x5e55).map_err(err("session stream"))?;
    written.push(record(
        &recordings,
        "lwr4_wiping_session",
        &stream.demonstrations[0],
    )?);

    // A person's fingertip wiping a table tilted by about 15°, tracked at 50 Hz with the
    // tracker's glitches: the tutorial's "your own robot or tracker".
    let normal = [0.2, -0.17, 0.965];
    let table = Plane::new([0.1, 0.0, 0.2], normal).map_err(err("tracker table"))?;
    let tracked = FingertipTracker {
        seed: 0x7ac4,
        ..FingertipTracker::new(table, [0.1, 0.0, 0.2], normal)
    }
    .generate()
    .map_err(err("tracker data"))?;
    written.push(record(
        &recordings,
        "tracker_wiping",
        &tracked.demonstrations[0],
    )?);

    // The same person on four tables in one recording (rests and lifts between them): what
    // the tutorial segments with thresholds from the data.
    let session = tracker_session(
        &[
            [0.0, 0.0, 1.0],
            [0.4, 0.1, 1.0],
            [-0.2, 0.45, 1.0],
            [0.3, -0.3, 1.0],
        ],
        30.0,
        0x5e57,
    )
    .map_err(err("tracker session"))?;
    written.push(record(
        &recordings,
        "tracker_session",
        &session.demonstrations[0],
    )?);

    // The same person wiping a curved panel (radii 0.35 m and 0.6 m, the normal turning by
    // about 7° along each 4 cm circle): what the tutorial learns a position-dependent
    // constraint from.
    let centre = [0.1, 0.0, 0.2];
    let panel = CurvedPanel::train_front(centre).map_err(err("tracker panel"))?;
    let tracked = FingertipTracker {
        seed: 0x7ac5,
        ..FingertipTracker::new(panel, centre, [0.0, 0.0, 1.0])
    }
    .generate()
    .map_err(err("tracker panel data"))?;
    written.push(record(
        &recordings,
        "tracker_curved",
        &tracked.demonstrations[0],
    )?);
    Ok(written)
}

/// Writes `d` as the ROS 2 recording `recordings/{name}.mcap`, named `name` and stamped as a
/// recorder stamps with the wall clock (from 2026-01-01T00:00:00Z).
fn record(recordings: &Path, name: &str, d: &capl::dataset::Demonstration) -> Res<PathBuf> {
    let epoch = 1_767_225_600_000_000_000u64;
    let recorded = capl::dataset::Demonstration::new(
        name,
        d.joint_names().to_vec(),
        d.stamps_ns().iter().map(|t| t + epoch).collect(),
        d.q().to_vec(),
        d.u().to_vec(),
        capl::dataset::VelocitySource::Measured,
    )
    .map_err(err("recording"))?;
    let path = recordings.join(format!("{name}.mcap"));
    write_ros2_recording(&path, &recorded, &RecordingTopics::default())
        .map_err(err("writing the recording"))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::workspace_root;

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
        let g = |p: &str| {
            r.pointer(p)
                .and_then(Value::as_f64)
                .unwrap_or_else(|| panic!("{p} missing"))
        };
        // §6.1: normals within 1e-3; DPL clearly worse than CAPL.
        assert!(g("/particle/normal_max_abs_error") < 1e-3);
        assert!(g("/particle/capl_radius_rmse") < 1e-3);
        assert!(g("/particle/dpl_radius_rmse") > 10.0 * g("/particle/capl_radius_rmse"));
        assert!(g("/particle/dpl_lwm_radius_rmse") > 10.0 * g("/particle/capl_radius_rmse"));
        // §6.2: within an order of magnitude of the paper.
        for (p, paper) in [
            ("/wiping_sim/j1", 0.32e-3),
            ("/wiping_sim/j2", 2.83e-2),
            ("/wiping_sim/j", 2.85e-2),
        ] {
            let v = g(p);
            assert!(v < 10.0 * paper && v > paper / 10.0, "{p} = {v} vs {paper}");
        }
        // §7.1: J1 ≪ J2 on all 12; the curved panel's force, alignment and contact targets.
        assert_eq!(
            r.pointer("/human/table")
                .and_then(Value::as_array)
                .map(Vec::len),
            Some(12)
        );
        assert!(g("/human/j1_over_j2_max") < 0.2);
        assert!(
            g("/curved/force_rmse_n") < 0.6,
            "force {}",
            g("/curved/force_rmse_n")
        );
        assert!(g("/curved/misalignment_rms_deg") < 2.0);
        assert!(g("/curved/contact_fraction") > 0.99);
        // §7.1 outcome: the policy redraws every table's circle (radius within 20 %, centre
        // within 1.5 cm), on this seed and the next, wipes 3-5 cm loops of steady radius on
        // the panel, and predicts held-out tables far better than the mean action.
        assert_eq!(
            g("/training_planes/pass"),
            12.0,
            "tables meeting the loop target"
        );
        assert_eq!(
            g("/training_planes_other_seeds/0/pass"),
            g("/training_planes_other_seeds/0/tables"),
            "tables meeting the loop target on the next seed"
        );
        let panel_r = g("/curved/loop_radius_m");
        assert!(
            (0.03..=0.05).contains(&panel_r),
            "panel loop radius {panel_r}"
        );
        assert!(g("/curved/loop_radius_variation") < 0.25);
        assert!(
            g("/leave_tables_out/worst") <= 0.5,
            "held-out NCPE {}",
            g("/leave_tables_out/worst")
        );
        // §7.2: the true boundaries are found.
        for k in ["boundary_precision", "boundary_recall"] {
            let v = g(&format!("/similarity/{k}"));
            assert!(v >= 0.8, "{k} {v}");
            let w = g(&format!("/similarity_other_seeds/0/{k}"));
            assert!(w >= 0.8, "next seed's {k} {w}");
        }
        assert!(g("/similarity/off_diagonal_median") > 100.0 * g("/similarity/diagonal_max"));
        assert!(g("/similarity/off_diagonal_min") > g("/similarity/diagonal_max"));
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
        assert_eq!(files.len(), 7);
        let committed = workspace_root().join("datasets");
        for f in files {
            let name = f.strip_prefix(&dir).unwrap();
            let want = std::fs::read(committed.join(name)).unwrap_or_else(|e| {
                panic!(
                    "datasets/{}: {e}; run cargo xtask gen-datasets",
                    name.display()
                )
            });
            let got = std::fs::read(&f).unwrap();
            assert!(
                want == got,
                "datasets/{} differs from a fresh generation",
                name.display()
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
