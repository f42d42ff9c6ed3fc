//! `capl segment demos.mcap [--window 400 --step 50] [-o segmented.mcap] [--plot sim.png]`.

use std::fmt::Write;

use capl::constraint::WindowLabel;
use capl::dataset::{Dataset, write_dataset};
use capl::pipeline;
use capl_plot::{Heatmap, write_heatmap};
use serde_json::{Value, json};

use crate::args::SegmentArgs;
use crate::error::{CliError, Result, ctx};
use crate::output::Output;
use crate::robot;

pub(crate) fn run(a: &SegmentArgs, out: &Output) -> Result<()> {
    if a.window == 0 || a.step == 0 {
        return Err(CliError::input(
            "--window and --step must be at least 1 sample (the paper: 400 and 50)",
        ));
    }
    for (flag, v) in [
        ("--threshold", a.threshold),
        ("--max-own-residual", a.max_own_residual),
    ] {
        if let Some(v) = v
            && !(v.is_finite() && v > 0.0)
        {
            return Err(CliError::input(format!(
                "{flag} {v}: a normalised residual is a finite positive number (leave it out to estimate it from the stream)"
            )));
        }
    }
    if a.min_windows == Some(0) {
        return Err(CliError::input("--min-windows must be at least 1"));
    }
    let target = crate::paths::outputs(
        a.output.as_deref(),
        a.plot.as_deref(),
        &[a.dataset.as_path()],
        a.robot.urdf.as_deref(),
    )?;
    let ds = robot::read(&a.dataset)?;
    let robot = robot::for_dataset(&a.robot, &ds, &a.dataset)?;
    let mats = pipeline::demo_mats(&ds, &robot.chain)
        .map_err(ctx(format!("'{}'", a.dataset.display())))?;
    let mut annotated = Vec::with_capacity(mats.len());
    let mut rows: Vec<Value> = Vec::new();
    let mut text = String::new();
    let mut first_matrix = None;
    for (demo, m) in ds.demonstrations.iter().zip(&mats) {
        if m.len() < a.window {
            return Err(CliError::input(format!(
                "demonstration '{}' has {} samples, fewer than one --window of {}: use a smaller window",
                m.name,
                m.len(),
                a.window
            )));
        }
        out.stage(&format!("window similarity of '{}'", m.name));
        let result = pipeline::segment_stream(
            &robot.chain,
            m,
            pipeline::StreamSegmentOptions {
                threshold: a.threshold,
                max_own_residual: a.max_own_residual,
                min_windows: a.min_windows,
                ..pipeline::StreamSegmentOptions::new(a.window, a.step, a.constraints)
            },
        )
        .map_err(ctx(format!("segmenting '{}'", a.dataset.display())))?;
        let (ws, seg, used) = (&result.windows, &result.segmentation, result.options);
        let times = demo.times_s();
        let count = |l: WindowLabel| seg.labels.iter().filter(|x| **x == l).count();
        let (stat, trans) = (count(WindowLabel::Static), count(WindowLabel::Transition));
        let nw = ws.starts.len();
        let _ = writeln!(
            text,
            "'{}': {} windows of {} samples every {}: {} segment(s), {stat} static and {trans} transition window(s)",
            m.name,
            nw,
            a.window,
            a.step,
            seg.segments.len()
        );
        let source = |given: bool| if given { "given" } else { "from the stream" };
        let _ = writeln!(
            text,
            "  thresholds: similarity τ = {:.3e} ({}), own residual ≤ {:.3e} ({}), segments of ≥ {} windows ({})",
            used.threshold,
            source(a.threshold.is_some()),
            used.max_own_residual,
            source(a.max_own_residual.is_some()),
            used.min_windows,
            if a.min_windows.is_some() {
                "given"
            } else {
                "two windows' length"
            }
        );
        if let Some(e) = &result.estimated
            && !e.two_populations
            && a.threshold.is_none()
        {
            let _ = writeln!(
                text,
                "  the nearby windows' similarities form one population (classes within {:.1}x): one constraint throughout",
                e.class_ratio
            );
        }
        let mut reasons: Vec<(&str, usize)> = Vec::new();
        for r in &result.reasons {
            match reasons.iter_mut().find(|(n, _)| *n == r.name()) {
                Some((_, c)) => *c += 1,
                None => reasons.push((r.name(), 1)),
            }
        }
        let _ = writeln!(
            text,
            "  windows by reason: {}",
            reasons
                .iter()
                .map(|(n, c)| format!("{n} {c}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let _ = writeln!(
            text,
            "  {:>8} {:>9} {:>9} {:>9} {:>6}",
            "segment", "start s", "end s", "samples", "group"
        );
        let mut segs = Vec::new();
        for (k, s) in seg.segments.iter().enumerate() {
            let t0 = times.get(s.start).copied().unwrap_or(0.0);
            let t1 = times.get(s.end.saturating_sub(1)).copied().unwrap_or(0.0);
            let _ = writeln!(
                text,
                "  {:>8} {t0:>9.2} {t1:>9.2} {:>9} {:>6}",
                k + 1,
                s.end - s.start,
                s.group + 1
            );
            segs.push(json!({
                "segment": k + 1,
                "start_s": t0,
                "end_s": t1,
                "start_sample": s.start,
                "end_sample": s.end,
                "group": s.group + 1,
                "windows": [s.first_window, s.last_window],
            }));
        }
        let matrix: Vec<Vec<f64>> = (0..nw)
            .map(|i| (0..nw).map(|j| ws.matrix.normalised[(i, j)]).collect())
            .collect();
        let window_rows: Vec<Value> = (0..nw)
            .map(|w| {
                let r = result.reasons.get(w);
                json!({
                    "window": w,
                    "start_s": times.get(ws.starts[w]).copied().unwrap_or(0.0),
                    "label": match seg.labels[w] {
                        WindowLabel::Segment(i) => json!({"segment": i + 1}),
                        WindowLabel::Static => json!("static"),
                        WindowLabel::Transition => json!("transition"),
                    },
                    "reason": r.map(|r| r.name()),
                    "why": r.map(|r| r.to_string()),
                    "own_residual": ws.matrix.normalised[(w, w)],
                })
            })
            .collect();
        rows.push(json!({
            "demonstration": m.name,
            "thresholds": {
                "threshold": {"value": used.threshold, "defaulted": a.threshold.is_none()},
                "max_own_residual": {"value": used.max_own_residual, "defaulted": a.max_own_residual.is_none()},
                "min_windows": {"value": used.min_windows, "defaulted": a.min_windows.is_none()},
                "estimated": result.estimated.map(|e| json!({
                    "threshold": e.threshold,
                    "max_own_residual": e.max_own_residual,
                    "separation": e.separation,
                    "class_ratio": e.class_ratio,
                    "two_populations": e.two_populations,
                    "pairs": e.pairs,
                })),
            },
            "window_rows": window_rows,
            "windows": nw,
            "window_starts": ws.starts,
            "static_windows": stat,
            "transition_windows": trans,
            "segments": segs,
            "similarity": matrix,
        }));
        if first_matrix.is_none() {
            first_matrix = Some((m.name.clone(), matrix));
        }
        annotated.push(
            pipeline::annotate_segments(demo, seg)
                .map_err(ctx(format!("annotating '{}'", m.name)))?,
        );
    }
    if let Some(path) = &a.output {
        out.stage(&format!("writing {}", path.display()));
        let seg_ds = Dataset {
            metadata: ds.metadata.clone(),
            demonstrations: annotated,
        };
        write_dataset(target.as_deref().unwrap_or(path), &seg_ds)
            .map_err(ctx("cannot write the dataset"))?;
        let _ = writeln!(
            text,
            "wrote {} (segments as annotations; `capl learn --segments` learns from them)",
            path.display()
        );
    }
    if let (Some(path), Some((name, values))) = (&a.plot, first_matrix) {
        out.stage("plotting");
        let stem = path.with_extension("");
        write_heatmap(
            &stem,
            &Heatmap {
                title: format!(
                    "J1 between {}-sample windows every {} of '{name}'",
                    a.window, a.step
                ),
                x_label: "window (data of)".into(),
                y_label: "window (constraint of)".into(),
                values,
                log10: true,
            },
        )
        .map_err(ctx("plotting the similarity"))?;
        let _ = writeln!(
            text,
            "wrote {} and {}",
            stem.with_extension("png").display(),
            stem.with_extension("svg").display()
        );
    }
    out.text(&text);
    out.document(&json!({
        "dataset": a.dataset.display().to_string(),
        "window": a.window,
        "step": a.step,
        "constraints": a.constraints,
        "demonstrations": rows,
        "output": a.output.as_ref().map(|p| p.display().to_string()),
    }));
    Ok(())
}
