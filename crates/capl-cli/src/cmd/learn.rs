//! `capl learn demos.mcap --task planar-surface|constant|generic [--constraints S]
//! [--local-models M] -o policy.json`.

use std::fmt::Write;

use capl::constraint::RobustLoss;
use capl::pipeline::{self, KappaChoice, LearnConfig, TaskKind};
use capl::policy::PolicySpec;
use serde_json::json;

use crate::args::{KappaArg, LearnArgs, RobustArg, TaskArg};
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

pub(crate) fn run(a: &LearnArgs, out: &Output) -> Result<()> {
    let inputs: Vec<&std::path::Path> = [Some(a.dataset.as_path()), a.robot.urdf.as_deref()]
        .into_iter()
        .flatten()
        .collect();
    let target = crate::paths::output("-o", &a.output, &inputs)?;
    let ds = robot::read(&a.dataset)?;
    let robot = robot::for_dataset(&a.robot, &ds, &a.dataset)?;
    let chain = &robot.chain;
    let demos = if a.segments {
        pipeline::segment_mats(&ds, chain)
    } else {
        pipeline::demo_mats(&ds, chain)
    }
    .map_err(ctx(format!("'{}'", a.dataset.display())))?;
    if a.segments && demos.len() == ds.demonstrations.len() {
        out.warn(&format!(
            "--segments: '{}' has no segment annotations; learning from whole demonstrations (run `capl segment -o` first)",
            a.dataset.display()
        ));
    }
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
        kappa: a.kappa.map(|k| match k {
            KappaArg::Auto => KappaChoice::Auto,
            KappaArg::Circle => KappaChoice::Circle,
            KappaArg::Cubic => KappaChoice::Cubic,
            KappaArg::Linear => KappaChoice::Linear,
        }),
        robust: a.robust.map(|r| match r {
            RobustArg::Tukey => RobustLoss::Tukey,
            RobustArg::Huber => RobustLoss::Huber,
        }),
        tool_axis: match &a.tool_axis {
            Some(t) => Some(tool_axis(t)?),
            None => None,
        },
        eta: match &a.eta {
            Some(e) => eta_joints(e, chain.dof())?,
            None => Vec::new(),
        },
        seed: a.seed,
        ..LearnConfig::default()
    };
    if a.constraints == Some(0) || a.constraints.is_some_and(|s| s >= chain.dof()) {
        return Err(CliError::input(format!(
            "--constraints must be between 1 and {} (fewer than the {} joints)",
            chain.dof() - 1,
            chain.dof()
        )));
    }
    out.stage(&format!(
        "learning {} constraint(s) and the policy from {} demonstration(s)",
        demos.len(),
        demos.len()
    ));
    let learned = pipeline::learn(&robot.info, chain, &demos, &cfg)
        .map_err(ctx(format!("learning from '{}'", a.dataset.display())))?;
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
        demos.len(),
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
    let _ = writeln!(s, "wrote {}", a.output.display());
    out.text(&s);
    // A given s above what a surface fixes of this tool constrains motions the surface allows.
    if let (Some(given), true) = (cfg.constraints, cfg.task != TaskKind::Constant) {
        if let Ok(fixed) = pipeline::surface_constraints(chain, &demos) {
            if given > fixed {
                out.warn(&format!(
                    "--constraints {given}: a surface fixes {fixed} of this chain's tool motions \
                     (height{}); the other {} constraint(s) absorb motion the demonstrations \
                     made on the surface",
                    if fixed > 1 { " and tilts" } else { "" },
                    given - fixed
                ));
            }
        }
    }
    for w in &learned.warnings {
        out.warn(w);
    }
    out.document(&json!({
        "dataset": a.dataset.display().to_string(),
        "task": cfg.task.name(),
        "local_models": cfg.local_models,
        "with_task": cfg.with_task,
        "settings": {
            "constraints": {"value": cfg.constraints, "defaulted": a.constraints.is_none()},
            "eta": {"value": cfg.eta.iter().map(|j| j + 1).collect::<Vec<_>>(), "defaulted": a.eta.is_none()},
            "tool_axis": {"value": cfg.tool_axis, "defaulted": a.tool_axis.is_none()},
            "local_models": {"value": cfg.local_models, "defaulted": a.local_models.is_none()},
            "constraint_local_models": {"value": cfg.constraint_local_models, "defaulted": a.constraint_local_models.is_none()},
            "kappa": {"value": kappa_used, "defaulted": a.kappa.is_none()},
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
            "diagnosis": d.to_string(),
        })).collect::<Vec<_>>(),
        "similarity": learned.similarity,
        "warnings": learned.warnings,
        "model": a.output.display().to_string(),
    }));
    Ok(())
}
