//! `capl import BAG.mcap... --urdf R.urdf --base LINK --tip LINK -o demos.mcap`.

use std::fmt::Write;

use capl::dataset::{
    Dataset, DatasetMetadata, Differentiator, GlitchOptions, OutlierPolicy, Ros2Import, TimeSource,
    VelocityChoice, import_ros2, write_dataset_with_scene,
};
use capl::kinematics::JointKind;
use serde_json::{Value, json};

use crate::args::{ImportArgs, OutliersArg, TimeArg, VelocityArg};
use crate::error::{CliError, Result, ctx};
use crate::output::Output;
use crate::robot;
use capl::scene::RobotScene;

fn velocity(a: &ImportArgs) -> Result<VelocityChoice> {
    let smooth = match &a.smooth {
        None => None,
        Some(s) => {
            let v = robot::numbers("--smooth", s)?;
            let ok = v.len() == 2 && v.iter().all(|x| x.fract() == 0.0 && *x >= 0.0);
            if !ok {
                return Err(CliError::input(format!(
                    "--smooth {s}: give WINDOW,ORDER as two whole numbers, e.g. --smooth 21,3"
                )));
            }
            Some((v[0] as usize, v[1] as usize))
        }
    };
    Ok(match (a.velocity, smooth) {
        (VelocityArg::FromMsg, None) => VelocityChoice::FromMessage,
        (VelocityArg::FromMsg, Some(_)) => {
            return Err(CliError::input(
                "--smooth smooths differentiated positions: add --velocity differentiate",
            ));
        }
        (VelocityArg::Differentiate, None) => {
            VelocityChoice::Differentiate(Differentiator::Central)
        }
        (VelocityArg::Differentiate, Some((window, order))) => {
            VelocityChoice::Differentiate(Differentiator::SavitzkyGolay { window, order })
        }
    })
}

pub(crate) fn run(a: &ImportArgs, out: &Output) -> Result<()> {
    let inputs: Vec<&std::path::Path> = a
        .bags
        .iter()
        .map(|p| p.as_path())
        .chain([a.urdf.as_path()])
        .collect();
    let target = crate::paths::output("-o", &a.output, &inputs)?;
    let robot = robot::from_urdf(&a.urdf, &a.base, &a.tip)?;
    let vel = velocity(a)?;
    let mut metadata = DatasetMetadata::new(robot.chain.robot_name());
    metadata.urdf_file = Some(robot.info.urdf_file.clone());
    metadata.urdf_sha256 = Some(robot.info.urdf_sha256.clone());
    metadata.generator = Some(format!("capl import {}", env!("CARGO_PKG_VERSION")));
    let mut dataset = Dataset {
        metadata,
        demonstrations: Vec::new(),
    };
    let mut rows: Vec<Value> = Vec::new();
    let mut text = String::new();
    let mut warnings = Vec::new();
    for bag in &a.bags {
        out.stage(&format!("importing {}", bag.display()));
        let opts = Ros2Import {
            joint_topic: a.joint_topic.clone(),
            wrench_topic: a.wrench_topic.clone(),
            joint_names: Some(robot.chain.joint_names().map(str::to_owned).collect()),
            time_source: match a.time {
                TimeArg::Header => TimeSource::HeaderStamp,
                TimeArg::Log => TimeSource::LogTime,
            },
            velocity: vel,
            name: None,
            glitches: GlitchOptions {
                policy: match a.outliers {
                    OutliersArg::Drop => OutlierPolicy::Drop,
                    OutliersArg::Keep => OutlierPolicy::Keep,
                    OutliersArg::Error => OutlierPolicy::Error,
                },
                speed_limits: Some(robot.chain.limits().map(|l| l.velocity).collect()),
                ..GlitchOptions::default()
            },
            skip_damaged_chunks: a.skip_damaged_chunks,
        };
        let (demo, report) = import_ros2(bag, &opts).map_err(ctx("cannot import the recording"))?;
        let duration = demo.times_s().last().copied().unwrap_or(0.0);
        let rate = if duration > 0.0 {
            (demo.len() - 1) as f64 / duration
        } else {
            0.0
        };
        if let Some(t) = &report.truncation {
            warnings.push(format!(
                "'{}' is damaged after byte {} of {} ({}): imported the {} intact samples",
                bag.display(),
                t.offset,
                t.file_size,
                t.error,
                demo.len()
            ));
        }
        if !report.skipped_chunks.is_empty() {
            let mut w = format!(
                "'{}': {} damaged chunk(s) left out (--skip-damaged-chunks); their samples are missing:",
                bag.display(),
                report.skipped_chunks.len()
            );
            for c in report.skipped_chunks.iter().take(10) {
                let _ = write!(
                    w,
                    "\n    {} bytes at byte {}: {}",
                    c.length, c.offset, c.error
                );
            }
            if report.skipped_chunks.len() > 10 {
                let _ = write!(w, "\n    … and {} more", report.skipped_chunks.len() - 10);
            }
            warnings.push(w);
        }
        if report.stamp_fallbacks > 0 {
            warnings.push(format!(
                "'{}': {} message(s) had a zero header stamp; used the log time (--time log to use it throughout)",
                bag.display(),
                report.stamp_fallbacks
            ));
        }
        if report.wrench_held > 0 {
            warnings.push(format!(
                "'{}': {} joint sample(s) lie outside the wrench recording and got the nearest wrench",
                bag.display(),
                report.wrench_held
            ));
        }
        let g = &report.glitches;
        let joint_name = |j: Option<usize>| {
            j.and_then(|j| robot.chain.joint_names().nth(j))
                .map_or_else(String::new, |n| format!(", joint {n}"))
        };
        if !g.is_empty() {
            let mut w = format!(
                "'{}': {} glitch(es) ({} repeated stamp(s), {} sample(s) above a joint's speed limit, {} displaced by position jumps), {}:",
                bag.display(),
                g.ranges.len(),
                g.repeated_stamps,
                g.over_speed,
                g.jumps,
                match a.outliers {
                    OutliersArg::Drop => format!("{} sample(s) dropped", g.dropped),
                    _ => "kept (--outliers keep)".to_owned(),
                }
            );
            for r in g.ranges.iter().take(10) {
                let unit = match r.joint.map(|j| robot.chain.joints()[j].kind()) {
                    Some(JointKind::Prismatic) => " m/s",
                    Some(_) => " rad/s",
                    None => "",
                };
                let _ = write!(
                    w,
                    "\n    {} {:.3}-{:.3} s ({} sample(s){}, up to {:.3}{unit})",
                    r.kind.name(),
                    r.start_s,
                    r.end_s,
                    r.last - r.first + 1,
                    joint_name(r.joint),
                    r.worst
                );
            }
            if g.ranges.len() > 10 {
                let _ = write!(w, "\n    … and {} more", g.ranges.len() - 10);
            }
            warnings.push(w);
        }
        let _ = writeln!(
            text,
            "{}: '{}', {} samples, {duration:.2} s at {rate:.1} Hz, velocities {}{}",
            bag.display(),
            demo.name(),
            demo.len(),
            demo.velocity_source().as_text(),
            if report.wrench_messages > 0 {
                format!(", {} wrench messages", report.wrench_messages)
            } else {
                String::new()
            }
        );
        rows.push(json!({
            "bag": bag.display().to_string(),
            "name": demo.name(),
            "samples": demo.len(),
            "duration_s": duration,
            "rate_hz": rate,
            "velocity": demo.velocity_source().as_text(),
            "joint_messages": report.joint_messages,
            "wrench_messages": report.wrench_messages,
            "other_messages": report.other_messages,
            "stamp_fallbacks": report.stamp_fallbacks,
            "truncated": report.truncation.is_some(),
            "skipped_chunks": report.skipped_chunks.iter().map(|c| json!({
                "offset": c.offset,
                "length": c.length,
                "error": c.error,
            })).collect::<Vec<_>>(),
            "outliers": match a.outliers {
                OutliersArg::Drop => "drop",
                OutliersArg::Keep => "keep",
                OutliersArg::Error => "error",
            },
            "glitches": {
                "repeated_stamps": g.repeated_stamps,
                "over_speed": g.over_speed,
                "jumps": g.jumps,
                "dropped": g.dropped,
                "ranges": g.ranges.iter().map(|r| json!({
                    "kind": r.kind.name(),
                    "first_sample": r.first,
                    "last_sample": r.last,
                    "start_s": r.start_s,
                    "end_s": r.end_s,
                    "joint": r.joint.and_then(|j| robot.chain.joint_names().nth(j)),
                    "worst": r.worst,
                })).collect::<Vec<_>>(),
            },
        }));
        dataset.demonstrations.push(demo);
    }
    out.stage(&format!("writing {}", a.output.display()));
    let mut scene = RobotScene::new(&robot.urdf, &robot.chain).map_err(ctx("the scene"))?;
    write_dataset_with_scene(&target, &dataset, &mut scene)
        .map_err(ctx("cannot write the dataset"))?;
    let _ = writeln!(
        text,
        "wrote {} ({} demonstration(s), joints {})",
        a.output.display(),
        dataset.demonstrations.len(),
        robot.chain.joint_names().collect::<Vec<_>>().join(", ")
    );
    out.text(&text);
    for w in &warnings {
        out.warn(w);
    }
    out.document(&json!({
        "output": a.output.display().to_string(),
        "robot": robot.chain.robot_name(),
        "joint_names": robot.chain.joint_names().collect::<Vec<_>>(),
        "demonstrations": rows,
        "warnings": warnings,
    }));
    Ok(())
}
