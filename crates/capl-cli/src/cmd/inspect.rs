//! `capl inspect FILE.mcap`.

use std::fmt::Write;

use capl::dataset::inspect;
use serde_json::{Value, json};

use crate::args::InspectArgs;
use crate::error::{Result, ctx};
use crate::output::Output;
use crate::robot;

pub(crate) fn run(a: &InspectArgs, out: &Output) -> Result<()> {
    out.stage("reading");
    let info = inspect(&a.file).map_err(ctx("cannot inspect the file"))?;
    let is_dataset = info.metadata.iter().any(|m| m == "capl.dataset");
    let dataset = if is_dataset {
        Some(robot::read(&a.file)?)
    } else {
        None
    };
    let topics: Vec<Value> = info
        .topics
        .iter()
        .map(|t| {
            json!({
                "topic": t.topic,
                "type": t.schema,
                "encoding": t.encoding,
                "messages": t.messages,
                "duration_s": t.duration_s(),
                "rate_hz": t.rate_hz(),
                "joint_names": t.joint_names,
            })
        })
        .collect();
    let truncation = info.truncation.as_ref().map(|t| {
        format!(
            "read {} of {} bytes before: {}",
            t.offset, t.file_size, t.error
        )
    });
    let demos: Option<Vec<Value>> = dataset.as_ref().map(|ds| {
        ds.demonstrations
            .iter()
            .map(|d| {
                let times = d.times_s();
                json!({
                    "name": d.name(),
                    "samples": d.len(),
                    "duration_s": times.last().copied().unwrap_or(0.0),
                    "joints": d.dof(),
                    "wrench": d.wrench().map(|w| w.frame.clone()),
                    "annotations": d.annotations().iter().map(|a| a.label.clone()).collect::<Vec<_>>(),
                })
            })
            .collect()
    });
    out.document(&json!({
        "file": a.file.display().to_string(),
        "duration_s": info.duration_s(),
        "topics": topics,
        "metadata": info.metadata,
        "truncated": truncation,
        "dataset": dataset.as_ref().map(|ds| json!({
            "robot": ds.metadata.robot,
            "urdf_file": ds.metadata.urdf_file,
            "generator": ds.metadata.generator,
            "demonstrations": demos,
        })),
    }));
    if out.json() {
        return Ok(());
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} topic(s), {:.2} s",
        a.file.display(),
        info.topics.len(),
        info.duration_s()
    );
    let _ = writeln!(
        s,
        "  {:<36} {:<34} {:>9} {:>9} {:>9}",
        "topic", "type", "messages", "rate Hz", "span s"
    );
    for t in &info.topics {
        let _ = writeln!(
            s,
            "  {:<36} {:<34} {:>9} {:>9.1} {:>9.2}",
            t.topic,
            t.schema,
            t.messages,
            t.rate_hz(),
            t.duration_s()
        );
        if let Some(names) = &t.joint_names {
            let _ = writeln!(s, "      joints: {}", names.join(", "));
        }
    }
    if !info.metadata.is_empty() {
        let _ = writeln!(s, "metadata records: {}", info.metadata.join(", "));
    }
    if let Some(ds) = &dataset {
        let _ = writeln!(
            s,
            "capl dataset: robot '{}'{}, {} demonstration(s)",
            ds.metadata.robot,
            ds.metadata
                .urdf_file
                .as_ref()
                .map_or(String::new(), |f| format!(" ({f})")),
            ds.demonstrations.len()
        );
        for d in &ds.demonstrations {
            let times = d.times_s();
            let _ = writeln!(
                s,
                "  {}: {} samples, {:.2} s{}{}",
                d.name(),
                d.len(),
                times.last().copied().unwrap_or(0.0),
                d.wrench()
                    .map_or(String::new(), |w| format!(", wrench in '{}'", w.frame)),
                if d.annotations().is_empty() {
                    String::new()
                } else {
                    format!(", {} annotation(s)", d.annotations().len())
                }
            );
        }
    }
    out.text(&s);
    if let Some(t) = truncation {
        out.warn(&format!(
            "the file is damaged: {t}; the summary covers the intact part"
        ));
    }
    Ok(())
}
