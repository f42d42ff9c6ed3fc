//! `capl evaluate policy.json demos.mcap [--reference REF.json]`.

use std::fmt::Write;

use capl::pipeline::{self, ConstraintSource};
use capl::policy::LearnedPolicy;
use serde_json::json;

use crate::args::{ConstraintArg, EvaluateArgs};
use crate::error::{Result, ctx};
use crate::output::Output;
use crate::robot;

fn opt(x: Option<f64>) -> String {
    x.map_or_else(|| "-".to_owned(), |v| format!("{v:.3e}"))
}

pub(crate) fn run(a: &EvaluateArgs, out: &Output) -> Result<()> {
    let (model, robot) = robot::for_model(&a.robot, &a.model)?;
    let reference = match &a.reference {
        Some(p) => {
            let r = LearnedPolicy::load(p).map_err(ctx(format!(
                "loading the reference model '{}'",
                p.display()
            )))?;
            r.check_robot(&robot.chain, Some(&model.robot.urdf_sha256))
                .map_err(ctx(format!(
                    "reference model '{}' against '{}'",
                    p.display(),
                    a.model.display()
                )))?;
            Some(r)
        }
        None => None,
    };
    let ds = robot::read(&a.dataset)?;
    let demos = if a.segments {
        pipeline::segment_mats(&ds, &robot.chain)
    } else {
        pipeline::demo_mats(&ds, &robot.chain)
    }
    .map_err(ctx(format!("'{}'", a.dataset.display())))?;
    out.stage(&format!("evaluating on {} demonstration(s)", demos.len()));
    let source = match a.constraint {
        Some(ConstraintArg::Trained) => ConstraintSource::Trained,
        Some(ConstraintArg::Refit) => ConstraintSource::Refit,
        None => ConstraintSource::default_for(&model),
    };
    let how = if a.constraint.is_some() {
        "given"
    } else {
        "default"
    };
    let rows = pipeline::evaluate(&model, reference.as_ref(), &robot.chain, &demos, source)
        .map_err(ctx(format!(
            "evaluating '{}' on '{}'",
            a.model.display(),
            a.dataset.display()
        )))?;
    let mut s = String::new();
    let s_count = model.constraint.w_a.len();
    let under = match source {
        ConstraintSource::Trained => format!("under the model's own constraint, s = {s_count}"),
        ConstraintSource::Refit => format!(
            "each demonstration's constraint learnt from it with the model's regressors, s = {s_count}"
        ),
    };
    let _ = writeln!(
        s,
        "'{}' on '{}' ({under}; --constraint {} ({how})):",
        a.model.display(),
        a.dataset.display(),
        source.name()
    );
    let _ = writeln!(
        s,
        "  {:<32} {:>8} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "demonstration", "samples", "J", "J1", "J2", "NCPE", "NUPE", "NPPE"
    );
    for r in &rows {
        let c = &r.costs;
        let _ = writeln!(
            s,
            "  {:<32} {:>8} {:>10.3e} {:>10.3e} {:>10.3e} {:>10.3e} {:>10} {:>10}",
            c.name,
            c.samples,
            c.j,
            c.j1,
            c.j2,
            r.ncpe,
            opt(r.nupe),
            opt(r.nppe)
        );
    }
    if reference.is_none() {
        let _ = writeln!(
            s,
            "NUPE and NPPE need the true policy: give one with --reference MODEL.json"
        );
    }
    out.text(&s);
    out.document(&json!({
        "model": a.model.display().to_string(),
        "dataset": a.dataset.display().to_string(),
        "reference": a.reference.as_ref().map(|p| p.display().to_string()),
        "constraint": source.name(),
        "constraint_defaulted": a.constraint.is_none(),
        "demonstrations": rows.iter().map(|r| json!({
            "name": r.costs.name,
            "samples": r.costs.samples,
            "j": r.costs.j,
            "j1": r.costs.j1,
            "j2": r.costs.j2,
            "ncpe": r.ncpe,
            "nupe": r.nupe,
            "nppe": r.nppe,
        })).collect::<Vec<_>>(),
    }));
    Ok(())
}
