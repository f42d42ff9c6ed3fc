//! §7.1: human demonstrations on twelve tables, the common policy, the closed loop on the
//! training tables and on an unseen curved panel (Table 1, Figs 8-11).
use std::fmt::Write as _;
use std::path::Path;

use capl::control::PrimaryTask;
use capl::dataset::Dataset;
use capl::kinematics::SerialChain;
use capl::pipeline::{self, ClosedLoop, robots};
use capl::scene::write_run;

use crate::wiping;
use capl::sim::{HumanDemos71, RadiusDrift};
use capl_plot::{run_charts, write_chart, write_grid};

use std::collections::BTreeMap;

use super::results::*;
use super::{Options, Progress, Res, err, through_mcap};
use capl::policy::{LearnedPolicy, LoadedPolicy};
use rayon::prelude::*;

/// Tables meeting the target, tables, the largest radius error and centre error (m).
type Summary = (usize, usize, f64, f64);

pub(super) struct Human {
    pub(super) dataset: Dataset,
    pub(super) chain: SerialChain,
}

#[allow(clippy::too_many_arguments)]
pub(super) fn human_experiment(
    opts: &Options,
    progress: &Progress,
    figs: &Path,
    data_dir: &Path,
    model_dir: &Path,
    report: &mut String,
    results: &mut Results,
) -> Res<Human> {
    let mut st = progress.stages();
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
    let loaded = save_and_reload(&model, &model_dir.join("lwr4_wiping_policy.json"), &chain)
        .map_err(err("§7.1 model file"))?;
    let j1_below_j2 = table.iter().all(|r| r.j1 < 0.1 * r.j2);
    let j1_over_j2_max = table.iter().map(|r| r.j1 / r.j2).fold(0.0, f64::max);
    results.human = Table1 {
        table: table
            .iter()
            .map(|r| CostRow {
                demo: r.name.clone(),
                j: r.j,
                j1: r.j1,
                j2: r.j2,
                samples: r.samples,
            })
            .collect(),
        j1_below_j2_everywhere: j1_below_j2,
        j1_over_j2_max,
        kappa: "circle (eq 39)".into(),
        model_file: "models/lwr4_wiping_policy.json".into(),
    };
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

    drop(st);
    let seconds = if opts.quick { 6.0 } else { 12.0 };
    // The other seeds and the stress cases (each learnt and run from its own demonstrations)
    // run in parallel with the rest of §7.1.
    let seeds: Vec<u64> = if opts.quick {
        vec![opts.seed + 1]
    } else {
        vec![opts.seed + 1, opts.seed + 2]
    };
    let stress_cases = [
        (
            "wide_centres",
            "centres spread over an ellipsoid of semi-axes 3 / 5 / 3 cm (circles of different tables cross with different centres)",
            HumanDemos71 {
                centre_spread: [0.03, 0.05, 0.03],
                ..generator
            },
        ),
        (
            "uncorrected_radius",
            "radius drifting as a cosine over five circles, never corrected (no data on how the circle attracts)",
            HumanDemos71 {
                radius_drift: RadiusDrift::Periodic,
                ..generator
            },
        ),
        (
            "wide_radii",
            "radius drawn per table in 3-5 cm (one common circle is within 20 % of every table's only when the largest radius is at most 1.5 times the smallest)",
            HumanDemos71 {
                radius_range: [0.03, 0.05],
                ..generator
            },
        ),
    ];
    let mut case_list: Vec<(String, HumanDemos71, u64)> = seeds
        .iter()
        .map(|&seed| {
            let g = HumanDemos71 {
                seed: seed ^ 0x71,
                ..generator
            };
            (format!("§7.1 other seeds: {seed}"), g, seed)
        })
        .collect();
    case_list.extend(
        stress_cases
            .iter()
            .map(|(key, _, g)| (format!("§7.1 stress cases: {key}"), *g, opts.seed)),
    );
    let (main, case_runs) = rayon::join(
        || -> Res<(String, String, Results, Summary)> {
            let (mut rep, mut rep_curved, mut res) =
                (String::new(), String::new(), Results::default());
            let mut st = progress.stages();
            // What the learnt rows constrain: each table's true rows against the learnt span, on these
            // demonstrations and on the same tables with the tool turning about its axis.
            st.begin("§7.1 constraint rows");
            let turn_deg = 30.0;
            let turning = HumanDemos71 {
                tool_turn: f64::to_radians(turn_deg),
                ..generator
            }
            .generate(&chain)
            .map_err(err("§7.1 turning data"))?;
            let turning_mats =
                pipeline::demo_mats(&turning, &chain).map_err(err("§7.1 turning"))?;
            let turning_constraints = pipeline::learn_constraints(&chain, &turning_mats, 3, false)
                .map_err(err("§7.1 turning constraints"))?;
            res.constraint_rows = ConstraintRows {
                fixed_yaw: row_distances(&ds, &mats, &constraints)?,
                tool_turning_deg: turn_deg,
                turning: row_distances(&turning, &turning_mats, &turning_constraints)?,
            };
            let _ = writeln!(
                rep,
                "What the learnt rows constrain (eq 29): each table's true rows [n 0 0], [0 n 0], [0 0 n] against the \
             learnt row space (distance of the unit row; 0 = held exactly), with the regressors' identities at these \
             states left out. As demonstrated, the tool's yaw only follows the posture drift, so nothing in the data \
             separates the tilt rows from the yaw the demonstrator also kept; with the tool turning about its axis by \
             ±{turn_deg}° (period {:.0} s) they are identified.\n\n\
             | table | height row | tilt rows (fixed yaw) | tilt identified | tilt rows (turning) | tilt identified |\n|---|---|---|---|---|---|",
                generator.tool_turn_period
            );
            for (a, b) in res
                .constraint_rows
                .fixed_yaw
                .iter()
                .zip(&res.constraint_rows.turning)
            {
                let _ = writeln!(
                    rep,
                    "| {} | {:.3} ({:.2}°) | {:.3}, {:.3} | {} | {:.3}, {:.3} | {} |",
                    a.demo,
                    a.height,
                    a.height_normal_deg,
                    a.tilt[0],
                    a.tilt[1],
                    if a.tilt_identified { "yes" } else { "no" },
                    b.tilt[0],
                    b.tilt[1],
                    if b.tilt_identified { "yes" } else { "no" },
                );
            }
            let worst = |v: &[RowDistances]| {
                v.iter()
                    .flat_map(|r| [r.height, r.tilt[0], r.tilt[1]])
                    .fold(0.0f64, f64::max)
            };
            let _ = writeln!(
                rep,
                "\nLargest true-row distance: {:.3} as demonstrated, {:.3} with the tool turning.\n",
                worst(&res.constraint_rows.fixed_yaw),
                worst(&res.constraint_rows.turning)
            );

            // Fig 10: the geometric task on every training table.
            st.begin("§7.1 Fig 10 closed loop");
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
                rep,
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
                    rep,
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
                rep,
                "\n**{pass} of {} tables** meet the target (largest radius error {:.1} %, largest centre error {:.4} m).\n",
                runs.len(),
                100.0 * max_r,
                max_c
            );
            res.training_planes = TrainingPlanes {
                tables: runs.iter().map(wiping::TableRun::result).collect(),
                pass,
                max_radius_error: max_r,
                max_centre_error_m: max_c,
            };

            // Generalisation to tables the policy was not trained on.
            st.begin("§7.1 leave-tables-out");
            let held_out = wiping::leave_tables_out(&chain, &mats, &constraints, &cfg, 4)?;
            let worst = held_out.iter().fold(0.0f64, |a, (_, v)| a.max(*v));
            let mean = held_out.iter().map(|(_, v)| v).sum::<f64>() / held_out.len().max(1) as f64;
            let _ = writeln!(
                rep,
                "Leave tables out: four rotations, each learning the policy on 9 tables and scoring NCPE (1 = no better \
             than the mean action) on the other 3 under their own learnt constraints: mean **{mean:.3}**, worst {worst:.3} \
             (target ≤ 0.5).\n\n| held-out table | NCPE |\n|---|---|"
            );
            for (name, v) in &held_out {
                let _ = writeln!(rep, "| {name} | {v:.3} |");
            }
            res.leave_tables_out = LeaveTablesOut {
                ncpe: held_out
                    .iter()
                    .map(|(n, v)| HeldOut {
                        demo: n.clone(),
                        ncpe: *v,
                    })
                    .collect(),
                mean,
                worst,
            };

            let fig10_summary = (pass, runs.len(), max_r, max_c);
            {
                let seconds = if opts.quick { 6.0 } else { 15.0 };
                // Figs 8, 11: the force-based task on a curved panel.
                st.begin("§7.1 curved panel closed loop");
                let q0: Vec<f64> = ds.demonstrations[0].q()[..7].to_vec();
                let panel = pipeline::panel_below(&chain, &q0).map_err(err("curved panel"))?;
                let panel_desc = capl::sim::Surface::describe(&panel);
                let mut cl = ClosedLoop::new(Box::new(panel), &q0, seconds, PrimaryTask::Force);
                cl.seed = opts.seed;
                let log = pipeline::execute(&chain, loaded.clone(), cl)
                    .map_err(err("curved panel run"))?;
                let drawn = pipeline::panel_below(&chain, &q0).map_err(err("curved panel"))?;
                write_run(
                    &data_dir.join("lwr4_curved_panel_run.mcap"),
                    &robot,
                    &model,
                    &log,
                    &drawn,
                    &format!(
                        "capl {}: closed loop on {panel_desc}",
                        env!("CARGO_PKG_VERSION")
                    ),
                    opts.seed,
                )
                .map_err(err("run MCAP"))?;
                let f_c = capl::control::ControllerConfig::default().f_c;
                let [mut fig8, mut fig11f, mut fig11a] =
                    run_charts(&log, f_c, seconds, "on the curved panel");
                fig8.title = format!("Figs 8/11: {}", fig8.title);
                fig11f.title = format!("Fig 11: {}", fig11f.title);
                fig11a.title = format!("Fig 11: {}", fig11a.title);
                write_chart(&figs.join("fig11_curved_path"), &fig8).map_err(err("Fig 11 path"))?;
                write_chart(&figs.join("fig11_force"), &fig11f).map_err(err("Fig 11 force"))?;
                write_chart(&figs.join("fig11_misalignment"), &fig11a)
                    .map_err(err("Fig 11 misalignment"))?;
                let panel_loop = pipeline::fit_loop(&log.path_after(wiping::SETTLE_S), None);
                let (radius, variation) =
                    panel_loop.map_or((f64::NAN, f64::NAN), |f| (f.radius, f.radius_variation));
                res.curved = Curved {
                    force_rmse_n: log.force_rmse,
                    misalignment_rms_deg: log.misalignment_rms_deg,
                    contact_fraction: log.contact_fraction,
                    approach_s: log.approach_s,
                    loop_radius_m: radius,
                    loop_radius_variation: variation,
                    robot_clamps: log.robot_clamps,
                    surface: panel_desc.to_string(),
                };
                let _ = writeln!(
                    rep_curved,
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
            }
            Ok((rep, rep_curved, res, fig10_summary))
        },
        || -> Res<Vec<Summary>> {
            case_list
                .par_iter()
                .map(|(name, g, seed)| {
                    let t = std::time::Instant::now();
                    let runs = wiping::stress_case(&chain, g, &cfg, seconds, *seed)?;
                    progress.finished(name, t.elapsed().as_secs_f64() * 1e3);
                    let (p, r, c) = wiping::summary(&runs);
                    Ok((p, runs.len(), r, c))
                })
                .collect()
        },
    );
    let (rep, rep_curved, res, (pass, tables, max_r, max_c)) = main?;
    let case_runs = case_runs?;
    report.push_str(&rep);
    results.constraint_rows = res.constraint_rows;
    results.training_planes = res.training_planes;
    results.leave_tables_out = res.leave_tables_out;
    results.curved = res.curved;

    let _ = writeln!(
        report,
        "\nThe same on other seeds (`--seed N` changes all of them):\n\n\
         | seed | tables met | largest radius error | largest centre error (m) |\n|---|---|---|---|\n\
         | {} | {pass} / {tables} | {:.1} % | {max_c:.4} |",
        opts.seed,
        100.0 * max_r
    );
    let runs_of =
        |&(pass, tables, max_radius_error, max_centre_error_m): &(usize, usize, f64, f64)| Runs {
            pass,
            tables,
            max_radius_error,
            max_centre_error_m,
        };
    let (seed_runs, stress_runs) = case_runs.split_at(seeds.len());
    for (&seed, (p, n, r, c)) in seeds.iter().zip(seed_runs) {
        let _ = writeln!(
            report,
            "| {seed} | {p} / {n} | {:.1} % | {c:.4} |",
            100.0 * r
        );
    }
    results.training_planes_other_seeds = seeds
        .iter()
        .zip(seed_runs)
        .map(|(&seed, r)| SeedRuns {
            seed,
            runs: runs_of(r),
        })
        .collect();
    let _ = writeln!(
        report,
        "\nStress cases, learnt and run the same way (tables meeting the target):\n\n\
         | demonstrations | tables met | largest radius error | largest centre error (m) |\n|---|---|---|---|"
    );
    let mut stress = BTreeMap::new();
    for ((key, label, _), r @ (p, n, e, c)) in stress_cases.iter().zip(stress_runs) {
        let _ = writeln!(
            report,
            "| {label} | {p} / {n} | {:.0} % | {c:.3} |",
            100.0 * e
        );
        stress.insert((*key).to_owned(), runs_of(r));
    }
    results.stress_cases = stress;
    report.push_str(&rep_curved);
    Ok(Human { dataset: ds, chain })
}

// -------------------------------------------------------------------------------------------
// §7.2

/// Saves `model` to `path` and loads it back: the round trip every experiment goes through.
///
/// # Errors
/// Model-file errors.
pub(crate) fn save_and_reload(
    model: &LearnedPolicy,
    path: &Path,
    chain: &SerialChain,
) -> capl::Result<LoadedPolicy> {
    model.save(path)?;
    let loaded = LearnedPolicy::load(path)?;
    loaded.check_robot(chain, Some(&model.robot.urdf_sha256))?;
    Ok(loaded.policy(chain)?)
}

/// Each demonstration's learnt rows against its true table (annotation `plane_normal`).
fn row_distances(
    ds: &Dataset,
    mats: &[pipeline::DemoMats<'_>],
    constraints: &[capl::constraint::ConstraintModel<capl::constraint::PlanarSurface>],
) -> Res<Vec<RowDistances>> {
    use capl::constraint::PlanarNormals;
    mats.iter()
        .zip(constraints)
        .zip(&ds.demonstrations)
        .map(|((m, c), d)| {
            let n = d
                .annotations()
                .iter()
                .find_map(|a| a.truth.get("plane_normal"))
                .filter(|n| n.len() == 3)
                .ok_or_else(|| format!("'{}': no plane_normal annotation", m.name))?;
            let n = [n[0], n[1], n[2]];
            let [height, t1, t2] =
                PlanarNormals::distance_to(c.w_a(), n).map_err(err("row distances"))?;
            let diag = c.diagnosis();
            let p = diag.planar.as_ref();
            let angle = p.map_or(f64::NAN, |p| {
                let dot: f64 = (0..3).map(|i| p.position[i] * n[i]).sum();
                let nn = n.iter().map(|v| v * v).sum::<f64>().sqrt();
                (dot.abs() / nn).min(1.0).acos().to_degrees()
            });
            Ok(RowDistances {
                demo: m.name.clone(),
                height,
                tilt: [t1, t2],
                height_normal_deg: angle,
                identities: diag.identities,
                tilt_identified: p.is_some_and(PlanarNormals::tilt_identified),
            })
        })
        .collect()
}
