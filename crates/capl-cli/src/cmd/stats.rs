//! `capl stats BAG.mcap|DIR... --urdf R --base B --tip T [--task constant|generic]
//! [--after EARLIER.capl-stats...] -o part.capl-stats`: a round's sums of recordings (and of
//! capl datasets' demonstrations, read as `capl learn --stream` reads them), to merge with
//! `capl learn --from-stats`.

use capl::pipeline::{self, LearnConfig, Progress, TaskKind};
use serde_json::json;

use crate::args::{StatsArgs, TaskArg};
use crate::cmd::learn::{expand, planar_config, robot_of_streamed, stream_options, warn_reads};
use crate::error::{Result, ctx};
use crate::output::Output;

pub(crate) fn run(a: &StatsArgs, out: &Output) -> Result<()> {
    if !a.merge.is_empty() {
        return merge(a, out);
    }
    let files = expand(&a.inputs)?;
    let inputs: Vec<&std::path::Path> = files
        .iter()
        .map(std::path::PathBuf::as_path)
        .chain(a.robot.urdf.as_deref())
        .collect();
    let target = crate::paths::output("-o", &a.output, &inputs)?;
    let robot = robot_of_streamed(&a.robot, &files)?;
    let cfg = LearnConfig {
        task: match a.task {
            TaskArg::PlanarSurface => TaskKind::PlanarSurface,
            TaskArg::Constant => TaskKind::Constant,
            TaskArg::Generic => TaskKind::Generic,
        },
        with_task: a.with_task,
        local_models: a.local_models,
        seed: a.seed,
        constraints: a.constraints,
        ..planar_config(&a.planar, robot.chain.dof())?
    };
    let after = pipeline::StatsFile::load_all(&a.after)
        .map_err(ctx("cannot read the earlier rounds' statistics"))?;
    let opts = stream_options(&a.recording);
    let recs = pipeline::Recording::of_paths(&files, &robot.chain, &opts.import)
        .map_err(ctx("reading the inputs"))?;
    let started = std::time::Instant::now();
    let counter = out.counter();
    let progress = |p: Progress| counter.report(p);
    let (stats, reports) = pipeline::streamed_stats(
        &robot.info,
        &robot.chain,
        &recs,
        &cfg,
        &opts,
        &after,
        &progress,
    )
    .map_err(ctx("computing the statistics"))?;
    counter.finish();
    warn_reads(out, &reports);
    let seconds = started.elapsed().as_secs_f64();
    stats
        .save(&target)
        .map_err(ctx("cannot write the statistics file"))?;
    let held = stats.summaries();
    let samples: usize = held.iter().map(|(_, t)| t).sum();
    let what = stats
        .pass
        .as_ref()
        .map_or(String::new(), |p| format!(" ({})", p.what));
    out.text(&format!(
        "round {}{what}: {} recording(s), {samples} samples, task {} ({:.2} s); wrote {}\n",
        stats.round_number(),
        held.len(),
        cfg.task.name(),
        seconds,
        a.output.display()
    ));
    out.document(&json!({
        "statistics": a.output.display().to_string(),
        "task": cfg.task.name(),
        "round": stats.round_number(),
        "pass": stats.pass.as_ref().map(|p| &p.key),
        "seconds": seconds,
        "recordings": held.iter().map(|(name, samples)| json!({
            "name": name,
            "samples": samples,
        })).collect::<Vec<_>>(),
    }));
    Ok(())
}

/// `capl stats --merge FILES -o OUT`.
fn merge(a: &StatsArgs, out: &Output) -> Result<()> {
    let inputs: Vec<&std::path::Path> = a.merge.iter().map(std::path::PathBuf::as_path).collect();
    let target = crate::paths::output("-o", &a.output, &inputs)?;
    let loaded =
        pipeline::StatsFile::load_all(&a.merge).map_err(ctx("cannot read the statistics"))?;
    let merged = pipeline::merge_stats(&loaded).map_err(ctx("merging the statistics"))?;
    merged
        .save(&target)
        .map_err(ctx("cannot write the statistics file"))?;
    let states: usize = merged.recordings.iter().map(|r| r.reservoir.len()).sum();
    out.text(&format!(
        "merged {} file(s) of round {}: {} recording(s){}; wrote {}\n",
        loaded.len(),
        merged.round_number(),
        merged.summaries().len(),
        if merged.round_number() == 1 {
            format!(", {states} state(s) kept for local models")
        } else {
            String::new()
        },
        a.output.display()
    ));
    out.document(&json!({
        "statistics": a.output.display().to_string(),
        "merged": loaded.len(),
        "round": merged.round_number(),
        "recordings": merged.summaries().iter().map(|(name, samples)| json!({
            "name": name,
            "samples": samples,
        })).collect::<Vec<_>>(),
        "states": states,
    }));
    Ok(())
}
