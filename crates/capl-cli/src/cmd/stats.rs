//! `capl stats BAG.mcap|DIR... --urdf R --base B --tip T [--task constant|generic] -o
//! part.capl-stats`: the first pass's sums of recordings, to merge with `capl learn
//! --from-stats`.

use capl::pipeline::{self, LearnConfig, Progress, TaskKind};
use serde_json::json;

use crate::args::{StatsArgs, TaskArg};
use crate::cmd::learn::{expand, robot_of_recordings, stream_options};
use crate::error::{CliError, Result, ctx};
use crate::output::Output;

pub(crate) fn run(a: &StatsArgs, out: &Output) -> Result<()> {
    let files = expand(&a.inputs)?;
    let inputs: Vec<&std::path::Path> = files
        .iter()
        .map(std::path::PathBuf::as_path)
        .chain(a.robot.urdf.as_deref())
        .collect();
    let target = crate::paths::output("-o", &a.output, &inputs)?;
    for f in &files {
        if capl::dataset::is_capl_dataset(f).map_err(ctx(format!("'{}'", f.display())))? {
            return Err(CliError::input(format!(
                "'{}' is a capl dataset: `capl stats` reads ROS 2 recordings (learn from a \
                 dataset with `capl learn`)",
                f.display()
            )));
        }
    }
    let robot = robot_of_recordings(&a.robot)?;
    let cfg = LearnConfig {
        task: match a.task {
            TaskArg::PlanarSurface => TaskKind::PlanarSurface,
            TaskArg::Constant => TaskKind::Constant,
            TaskArg::Generic => TaskKind::Generic,
        },
        with_task: a.with_task,
        local_models: a.local_models,
        seed: a.seed,
        ..LearnConfig::default()
    };
    let opts = stream_options(&a.recording);
    let started = std::time::Instant::now();
    let counter = out.counter();
    let progress = |p: Progress| counter.report(p);
    let stats =
        pipeline::recording_stats(&robot.info, &robot.chain, &files, &cfg, &opts, &progress)
            .map_err(ctx("computing the statistics"))?;
    counter.finish();
    let seconds = started.elapsed().as_secs_f64();
    stats
        .save(&target)
        .map_err(ctx("cannot write the statistics file"))?;
    let samples: usize = stats.recordings.iter().map(|r| r.samples).sum();
    out.text(&format!(
        "{} recording(s), {samples} samples, task {} ({:.2} s); wrote {}\n",
        stats.recordings.len(),
        cfg.task.name(),
        seconds,
        a.output.display()
    ));
    out.document(&json!({
        "statistics": a.output.display().to_string(),
        "task": cfg.task.name(),
        "seconds": seconds,
        "recordings": stats.recordings.iter().map(|r| json!({
            "name": r.name,
            "file": r.file,
            "samples": r.samples,
        })).collect::<Vec<_>>(),
    }));
    Ok(())
}
