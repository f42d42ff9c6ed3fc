//! `capl learn demos.mcap --task planar-surface|constant|generic [--constraints S]
//! [--local-models M] -o policy.json`, or `capl learn BAG.mcap|DIR... --urdf R --base B --tip T
//! ...`: ROS 2 recordings learnt from streaming.

use std::fmt::Write;
use std::path::PathBuf;

use capl::constraint::RobustLoss;
use capl::dataset::{GlitchOptions, OutlierPolicy, Ros2Import, TimeSource};
use capl::pipeline::{self, KappaChoice, LearnConfig, Progress, StreamOptions, TaskKind};
use capl::policy::PolicySpec;
use serde_json::json;

use crate::args::{
    KappaArg, LearnArgs, OutliersArg, PlanarArgs, RecordingArgs, RobustArg, TaskArg, TimeArg,
};
use crate::error::{CliError, Result, ctx};
use crate::output::Output;
use crate::robot;

/// 1-based joint numbers to 0-based indices of a chain with `n` joints.
/// `--tool-axis X,Y,Z`: three finite numbers, not all zero.
fn tool_axis(s: &str) -> Result<[f64; 3]> {
    let v = robot::numbers("--tool-axis", s)?;
    match v[..] {
        [x, y, z] if (x * x + y * y + z * z) > 0.0 => Ok([x, y, z]),
        _ => Err(CliError::input(format!(
            "--tool-axis {s}: give three numbers X,Y,Z, not all zero (the tool's pressing axis in the base frame)"
        ))),
    }
}

/// The planar-task options (`κ`, `η`, tool axis) of `learn` and `stats` on a default
/// configuration.
pub(crate) fn planar_config(a: &PlanarArgs, n: usize) -> Result<LearnConfig> {
    Ok(LearnConfig {
        kappa: a.kappa.map(|k| match k {
            KappaArg::Auto => KappaChoice::Auto,
            KappaArg::Circle => KappaChoice::Circle,
            KappaArg::Cubic => KappaChoice::Cubic,
            KappaArg::Linear => KappaChoice::Linear,
        }),
        tool_axis: match &a.tool_axis {
            Some(t) => Some(tool_axis(t)?),
            None => None,
        },
        eta: match &a.eta {
            Some(e) => eta_joints(e, n)?,
            None => Vec::new(),
        },
        ..LearnConfig::default()
    })
}

pub(crate) fn eta_joints(s: &str, n: usize) -> Result<Vec<usize>> {
    let v = robot::numbers("--eta", s)?;
    v.iter()
        .map(|&x| {
            if x.fract() == 0.0 && x >= 1.0 && x <= n as f64 {
                Ok(x as usize - 1)
            } else {
                Err(CliError::input(format!(
                    "--eta {s}: joint {x} is not one of the chain's joints 1..{n}"
                )))
            }
        })
        .collect()
}

/// The MCAP files named on the command line, directories expanded to their `.mcap` files
/// (sorted by name).
pub(crate) fn expand(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| CliError::input(format!("'{}': {e}", p.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.is_file() && f.extension().is_some_and(|x| x == "mcap"))
                .collect();
            if found.is_empty() {
                return Err(CliError::input(format!(
                    "'{}' holds no .mcap files",
                    p.display()
                )));
            }
            found.sort();
            files.extend(found);
        } else {
            files.push(p.clone());
        }
    }
    Ok(files)
}

/// How recordings are read for streaming.
pub(crate) fn stream_options(r: &RecordingArgs) -> StreamOptions {
    StreamOptions {
        import: Ros2Import {
            joint_topic: r.joint_topic.clone(),
            time_source: match r.time {
                TimeArg::Header => TimeSource::HeaderStamp,
                TimeArg::Log => TimeSource::LogTime,
            },
            glitches: GlitchOptions {
                policy: match r.outliers {
                    OutliersArg::Drop => OutlierPolicy::Drop,
                    OutliersArg::Keep => OutlierPolicy::Keep,
                    OutliersArg::Error => OutlierPolicy::Error,
                },
                ..GlitchOptions::default()
            },
            skip_damaged_chunks: r.skip_damaged_chunks,
            ..Ros2Import::default()
        },
        ..StreamOptions::default()
    }
}

/// The robot of recordings or statistics files: --urdf, --base and --tip.
pub(crate) fn robot_of_recordings(args: &crate::args::RobotArgs) -> Result<robot::Robot> {
    let (Some(urdf), Some(base), Some(tip)) = (&args.urdf, &args.base, &args.tip) else {
        return Err(CliError::input(
            "ROS 2 recordings name no robot: give --urdf FILE --base LINK --tip LINK \
             (the chain whose joints the JointState messages carry)",
        ));
    };
    robot::from_urdf(urdf, base, tip)
}

/// What the inputs are: one capl dataset, ROS 2 recordings, statistics files, or (--stream)
/// capl datasets and recordings in any mix.
enum Inputs {
    Dataset(PathBuf),
    Recordings(Vec<PathBuf>),
    Stats(Vec<PathBuf>),
    Streamed(Vec<PathBuf>),
}

/// The robot of streamed inputs: the datasets' (one robot for all, `--urdf` overriding as for
/// one dataset), or --urdf, --base and --tip for recordings alone.
pub(crate) fn robot_of_streamed(
    args: &crate::args::RobotArgs,
    files: &[PathBuf],
) -> Result<robot::Robot> {
    let mut found: Option<(robot::Robot, &PathBuf)> = None;
    for p in files {
        if !capl::dataset::is_capl_dataset(p).map_err(ctx(format!("'{}'", p.display())))? {
            continue;
        }
        let header = capl::dataset::read_dataset_header(p)
            .map_err(ctx(format!("cannot read the dataset '{}'", p.display())))?;
        let r = robot::for_metadata(args, &header.metadata, p)?;
        match &found {
            None => found = Some((r, p)),
            Some((first, at)) if first.info.urdf_sha256 != r.info.urdf_sha256 => {
                return Err(CliError::input(format!(
                    "'{}' was recorded on robot '{}' and '{}' on '{}' (another URDF): learn \
                     from one robot's demonstrations",
                    at.display(),
                    first.info.name,
                    p.display(),
                    r.info.name
                )));
            }
            Some(_) => {}
        }
    }
    match found {
        Some((r, _)) => Ok(r),
        None => robot_of_recordings(args),
    }
}

fn classify(files: Vec<PathBuf>) -> Result<Inputs> {
    let mut datasets = Vec::new();
    for f in &files {
        if capl::dataset::is_capl_dataset(f).map_err(ctx(format!("'{}'", f.display())))? {
            datasets.push(f.clone());
        }
    }
    match (datasets.len(), files.len()) {
        (0, _) => Ok(Inputs::Recordings(files)),
        (1, 1) => Ok(Inputs::Dataset(
            files.into_iter().next().unwrap_or_default(),
        )),
        _ => Err(CliError::input(format!(
            "give one capl dataset or ROS 2 recordings: {} of the {} files are capl datasets \
             ({}); learn from them all streaming (`--stream`), or from the recordings alone",
            datasets.len(),
            files.len(),
            datasets
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ))),
    }
}

pub(crate) fn run(a: &LearnArgs, out: &Output) -> Result<()> {
    let files = if a.from_stats.is_empty() {
        expand(&a.inputs)?
    } else {
        a.from_stats.clone()
    };
    let inputs: Vec<&std::path::Path> = files
        .iter()
        .map(PathBuf::as_path)
        .chain(a.robot.urdf.as_deref())
        .collect();
    let target = crate::paths::output("-o", &a.output, &inputs)?;
    let kind = if !a.from_stats.is_empty() {
        Inputs::Stats(files.clone())
    } else if a.stream {
        Inputs::Streamed(files.clone())
    } else {
        classify(files.clone())?
    };
    if a.stream {
        let refused = [
            (a.segments, "--segments"),
            (a.robust.is_some(), "--robust"),
            (
                a.constraint_local_models.is_some_and(|k| k > 0),
                "--constraint-local-models",
            ),
        ];
        if let Some((_, what)) = refused.iter().find(|(on, _)| *on) {
            return Err(CliError::input(format!(
                "--stream learns from capl datasets one demonstration at a time, and does not \
                 take {what}: leave out --stream to learn from one dataset in memory"
            )));
        }
    }
    let (robot, label, dataset) = match &kind {
        Inputs::Streamed(files) => {
            let label = match files.as_slice() {
                [p] => p.display().to_string(),
                _ => format!("{} files", files.len()),
            };
            (robot_of_streamed(&a.robot, files)?, label, None)
        }
        Inputs::Dataset(p) => {
            let ds = robot::read(p)?;
            (
                robot::for_dataset(&a.robot, &ds, p)?,
                p.display().to_string(),
                Some(ds),
            )
        }
        Inputs::Recordings(files) | Inputs::Stats(files) => {
            let stats = matches!(kind, Inputs::Stats(_));
            let what = if stats {
                "statistics files"
            } else {
                "recordings"
            };
            let label = if files.len() == 1 {
                files[0].display().to_string()
            } else {
                format!("{} {what}", files.len())
            };
            let robot = match files.first() {
                // The robot the sums were made on (every file's is checked when they merge).
                Some(first) if stats => {
                    let f = pipeline::StatsFile::load(first)
                        .map_err(ctx("cannot read the statistics"))?;
                    robot::for_stats(&a.robot, &f.robot, first)?
                }
                _ => robot_of_recordings(&a.robot)?,
            };
            (robot, label, None)
        }
    };
    let chain = &robot.chain;
    let cfg = LearnConfig {
        task: match a.task {
            TaskArg::PlanarSurface => TaskKind::PlanarSurface,
            TaskArg::Constant => TaskKind::Constant,
            TaskArg::Generic => TaskKind::Generic,
        },
        constraints: a.constraints,
        with_task: a.with_task,
        local_models: a.local_models.unwrap_or(0),
        constraint_local_models: a.constraint_local_models.unwrap_or(0),
        robust: a.robust.map(|r| match r {
            RobustArg::Tukey => RobustLoss::Tukey,
            RobustArg::Huber => RobustLoss::Huber,
        }),
        seed: a.seed,
        ..planar_config(&a.planar, chain.dof())?
    };
    if a.constraints == Some(0) || a.constraints.is_some_and(|s| s >= chain.dof()) {
        return Err(CliError::input(format!(
            "--constraints must be between 1 and {} (fewer than the {} joints)",
            chain.dof() - 1,
            chain.dof()
        )));
    }
    let (learned, fixed, streamed) = match &kind {
        Inputs::Streamed(files) => {
            let opts = stream_options(&a.recording);
            let recs = pipeline::Recording::of_paths(files, chain, &opts.import)
                .map_err(ctx(format!("reading {label}")))?;
            out.stage(&format!(
                "learning {} constraint(s) and the policy from {} demonstration(s), streaming",
                recs.len(),
                recs.len()
            ));
            let names: Vec<String> = recs.iter().map(|r| r.name.clone()).collect();
            let l = streamed_learn(out, &label, |progress| {
                pipeline::learn_streamed(&robot.info, chain, &recs, &cfg, &opts, progress)
            })?;
            (l.0.learned.clone(), None, Some((l.0, l.1, names)))
        }
        Inputs::Dataset(path) => {
            let Some(ds) = &dataset else {
                return Err(CliError::input("no dataset was read"));
            };
            let demos = if a.segments {
                pipeline::segment_mats(ds, chain)
            } else {
                pipeline::demo_mats(ds, chain)
            }
            .map_err(ctx(format!("'{}'", path.display())))?;
            if a.segments && demos.len() == ds.demonstrations.len() {
                out.warn(&format!(
                    "--segments: '{}' has no segment annotations; learning from whole demonstrations (run `capl segment -o` first)",
                    path.display()
                ));
            }
            out.stage(&format!(
                "learning {} constraint(s) and the policy from {} demonstration(s)",
                demos.len(),
                demos.len()
            ));
            let learned = pipeline::learn(&robot.info, chain, &demos, &cfg)
                .map_err(ctx(format!("learning from '{}'", path.display())))?;
            let fixed = pipeline::surface_constraints(chain, &demos).ok();
            (learned, fixed, None)
        }
        Inputs::Recordings(files) => {
            if a.segments {
                return Err(CliError::input(
                    "--segments learns from a capl dataset's segment annotations: import the \
                     recordings and segment them first (`capl import`, `capl segment -o`)",
                ));
            }
            let opts = stream_options(&a.recording);
            let names: Vec<String> = files
                .iter()
                .map(|p| pipeline::Recording::ros2(p, &opts.import).name)
                .collect();
            let l = streamed_learn(out, &label, |progress| {
                pipeline::learn_recordings(&robot.info, chain, files, &cfg, &opts, progress)
            })?;
            (l.0.learned.clone(), None, Some((l.0, l.1, names)))
        }
        Inputs::Stats(files) => {
            let loaded =
                pipeline::StatsFile::load_all(files).map_err(ctx("cannot read the statistics"))?;
            out.stage(&format!("merging {label}"));
            let learned = pipeline::learn_from_stats(&robot.info, chain, &loaded, &cfg)
                .map_err(ctx(format!("learning from {label}")))?;
            (learned, None, None)
        }
    };
    out.stage(&format!("writing {}", a.output.display()));
    learned
        .model
        .save(&target)
        .map_err(ctx("cannot write the model file"))?;

    let table = &learned.model.training.demonstrations;
    // The κ basis the model uses (`auto` resolved).
    let kappa_used = match &learned.model.policy {
        PolicySpec::PlanarTask { kappa, .. } => Some(kappa.clone()),
        _ => None,
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "task {}, {} demonstration(s), robot '{}', policy: {}",
        cfg.task.name(),
        learned.model.training.demonstrations.len(),
        robot.info.name,
        if cfg.local_models == 0 {
            "one global model".to_owned()
        } else {
            format!("{} locally weighted models", cfg.local_models)
        } + &match &kappa_used {
            Some(k) => format!(", κ {k}"),
            None => String::new(),
        } + &if cfg.constraint_local_models > 0 {
            format!(
                "; constraint over {} fields per demonstration",
                cfg.constraint_local_models
            )
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        s,
        "  {:<32} {:>8} {:>11} {:>11} {:>11}",
        "demonstration", "samples", "J", "J1", "J2"
    );
    for r in table {
        let _ = writeln!(
            s,
            "  {:<32} {:>8} {:>11.3e} {:>11.3e} {:>11.3e}",
            r.name, r.samples, r.j, r.j1, r.j2
        );
    }
    let _ = writeln!(s, "eigenvalue diagnosis:");
    for (name, d) in &learned.diagnoses {
        let _ = writeln!(s, "  {name}:");
        for line in d.to_string().lines() {
            let _ = writeln!(s, "    {line}");
        }
    }
    // How far the learnt surface normal turns across a position-dependent constraint's fields
    // (of the model file's constraint: the first demonstration's).
    let spread = learned.model.constraint.fields.as_ref().and_then(|f| {
        let c = learned.model.constraint_model(chain).ok()?;
        let normals: Vec<[f64; 3]> = f
            .centres
            .iter()
            .filter_map(|q| pipeline::surface_normal(&c, q))
            .collect();
        let angle = |a: &[f64; 3], b: &[f64; 3]| {
            let d: f64 = (0..3).map(|i| a[i] * b[i]).sum();
            d.abs().min(1.0).acos().to_degrees()
        };
        normals
            .iter()
            .flat_map(|a| normals.iter().map(move |b| angle(a, b)))
            .reduce(f64::max)
    });
    if let Some(deg) = spread {
        let _ = writeln!(
            s,
            "constraint of '{}': the surface normal turns by up to {deg:.1}° across its {} fields",
            table.first().map_or("", |r| r.name.as_str()),
            cfg.constraint_local_models
        );
    }
    if let Some((l, seconds, _)) = &streamed {
        let samples: usize = l.reports.iter().map(|(_, r)| r.samples).sum();
        let _ = writeln!(
            s,
            "read {samples} samples from {} recording(s) in {} pass{}, {seconds:.2} s ({:.2} M samples/s)",
            l.reports.len(),
            l.passes,
            if l.passes == 1 { "" } else { "es" },
            (samples * l.passes) as f64 / seconds.max(1e-9) / 1e6
        );
    }
    let _ = writeln!(s, "wrote {}", a.output.display());
    out.text(&s);
    // A given s above what a surface fixes of this tool constrains motions the surface allows.
    if let (Some(given), true) = (cfg.constraints, cfg.task != TaskKind::Constant)
        && let Some(fixed) = fixed
        && given > fixed
    {
        out.warn(&format!(
            "--constraints {given}: a surface fixes {fixed} of this chain's tool motions \
             (height{}); the other {} constraint(s) absorb motion the demonstrations \
             made on the surface",
            if fixed > 1 { " and tilts" } else { "" },
            given - fixed
        ));
    }
    for w in &learned.warnings {
        out.warn(w);
    }
    warn_reads(out, streamed.iter().flat_map(|(l, _, _)| &l.reports));
    let recordings = streamed.as_ref().map(|(l, seconds, names)| {
        json!({
            "passes": l.passes,
            "seconds": seconds,
            "samples": l.reports.iter().map(|(_, r)| r.samples).sum::<usize>(),
            "files": l.reports.iter().zip(names).map(|((p, r), name)| json!({
                "file": p.display().to_string(),
                "demonstration": name,
                "samples": r.samples,
                "joint_messages": r.joint_messages,
                "chunks": r.chunks,
                "glitches_dropped": r.glitches.dropped,
                "skipped_chunks": r.skipped_chunks.len(),
                "truncated_at": r.truncation.as_ref().map(|t| t.offset),
            })).collect::<Vec<_>>(),
        })
    });
    out.document(&json!({
        "dataset": label,
        "recordings": recordings,
        "task": cfg.task.name(),
        "local_models": cfg.local_models,
        "with_task": cfg.with_task,
        "settings": {
            "constraints": {"value": cfg.constraints, "defaulted": a.constraints.is_none()},
            "eta": {"value": cfg.eta.iter().map(|j| j + 1).collect::<Vec<_>>(), "defaulted": a.planar.eta.is_none()},
            "tool_axis": {"value": cfg.tool_axis, "defaulted": a.planar.tool_axis.is_none()},
            "local_models": {"value": cfg.local_models, "defaulted": a.local_models.is_none()},
            "constraint_local_models": {"value": cfg.constraint_local_models, "defaulted": a.constraint_local_models.is_none()},
            "kappa": {"value": kappa_used, "defaulted": a.planar.kappa.is_none()},
            "robust": {"value": cfg.robust.map(|r| format!("{r:?}").to_lowercase()), "defaulted": a.robust.is_none()},
        },
        "constraint_normal_spread_deg": spread,
        "demonstrations": table.iter().zip(&learned.diagnoses).map(|(r, (_, d))| json!({
            "name": r.name,
            "samples": r.samples,
            "j": r.j,
            "j1": r.j1,
            "j2": r.j2,
            "s": d.s,
            "s_given": d.s_given,
            "s_defaulted": d.s_defaulted,
            "eigenvalues": d.eigenvalues.iter().take(d.s + 3).collect::<Vec<_>>(),
            "supported": d.supported,
            "identities": d.identities,
            "identity_response": d.identity_response,
            "identities_unknown": d.identities_unknown,
            "row_strengths": d.strengths.iter().take(d.s + 1).map(|r| json!({
                "data": r.data, "random": r.random, "ratio": r.ratio,
            })).collect::<Vec<_>>(),
            "planar_normals": d.planar.as_ref().map(|p| json!({
                "position": p.position,
                "position_distance": p.position_distance,
                "tilt": p.tilt,
                "tilt_distance": p.tilt_distance,
                "angle_deg": p.angle.map(f64::to_degrees),
                "structured_tilt_distance": p.structured_tilt_distance,
                "tilt_identified": p.tilt_identified(),
            })),
            "diagnosis": d.to_string(),
        })).collect::<Vec<_>>(),
        "similarity": learned.similarity,
        "warnings": learned.warnings,
        "model": a.output.display().to_string(),
    }));
    Ok(())
}

/// Runs a streaming learn with a progress counter: what it learnt and its wall time.
fn streamed_learn(
    out: &Output,
    label: &str,
    learn: impl FnOnce(&(dyn Fn(Progress) + Sync)) -> capl::Result<pipeline::StreamLearned>,
) -> Result<(pipeline::StreamLearned, f64)> {
    let started = std::time::Instant::now();
    let counter = out.counter();
    let progress = |p: Progress| counter.report(p);
    let learned = learn(&progress).map_err(ctx(format!("learning from {label}")))?;
    counter.finish();
    Ok((learned, started.elapsed().as_secs_f64()))
}

/// Warns of what reading each recording left out (glitches, damaged chunks, a damaged tail).
pub(crate) fn warn_reads<'a>(
    out: &Output,
    reports: impl IntoIterator<Item = &'a (std::path::PathBuf, capl::dataset::StreamReport)>,
) {
    for (p, r) in reports {
        if r.glitches.dropped > 0 {
            out.warn(&format!(
                "'{}': {} glitch sample(s) dropped ({} repeated stamps, {} over speed, {} in jumps)",
                p.display(),
                r.glitches.dropped,
                r.glitches.repeated_stamps,
                r.glitches.over_speed,
                r.glitches.jumps
            ));
        }
        for c in &r.skipped_chunks {
            out.warn(&format!(
                "'{}': damaged chunk at byte {} ({} bytes) left out: {}",
                p.display(),
                c.offset,
                c.length,
                c.error
            ));
        }
        if let Some(t) = &r.truncation {
            out.warn(&format!(
                "'{}': the file is damaged after byte {} of {} ({}); learnt from the intact part",
                p.display(),
                t.offset,
                t.file_size,
                t.error
            ));
        }
    }
}
