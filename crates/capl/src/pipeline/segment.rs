//! Window similarity and automatic segmentation of one recording (§7.2), and splitting a
//! segmented recording into demonstrations: the steps behind `capl segment` and
//! `capl learn --segments`.

use capl_constraint::{
    EstimationOptions, PlanarSurface, SegmentOptions, Segmentation, WindowOptions,
    WindowSimilarity, segment_and_merge, window_similarity,
};
use capl_dataset::{Annotation, Dataset, Demonstration};
use capl_kinematics::SerialChain;

use super::{DemoMats, demo_mats};
use crate::error::{PipelineError, Result};

/// Label prefix of the annotations [`annotate_segments`] writes and [`segment_mats`] reads.
pub const SEGMENT_LABEL: &str = "segment";

/// The segmentation options measured on emulated wiping streams (`cargo xtask
/// reproduce-paper`, §7.2): a 400-sample window holds about one wiping circle, too little
/// excitation for the eigen-gap reading to show exactly `s` small eigenvalues, so the clear-gap
/// requirement is off; the thresholds sit between the measured within-table (≤ 1e-2) and
/// between-table (≥ 3e-2) window similarities. A segment must span at least 10 windows
/// (850 samples, 8.5 s at 100 Hz): the transfer motions between tables (3 s with the
/// standstill) gave runs of 4 to 9 windows, each 20 s table 33 after joining. Chosen on the
/// seed-2018 stream; boundary precision / recall within 100 samples, measured with
/// `cargo xtask reproduce-paper --seed N`: 1.00 / 1.00 (2018), and on other seeds 1.00 / 0.92
/// (2015), 1.00 / 1.00 (1), 0.96 / 0.96 (3), 0.88 / 0.96 (7), 0.92 / 1.00 (42).
pub fn wiping_segment_options() -> SegmentOptions {
    SegmentOptions {
        threshold: 3e-2,
        max_own_residual: 3e-4,
        require_clear_gap: false,
        min_windows: 10,
        ..SegmentOptions::default()
    }
}

/// Window similarity (eq 46 between windows of `size` samples every `step`, `s` planar-surface
/// constraints, `b = 0`) and the proposed segments of one stream (capl-constraint's
/// `segment_and_merge`: `segment` on the windows, then `merge_segments` on whole segments).
///
/// # Errors
/// [`PipelineError::Step`]: a stream shorter than one window, a zero size or step.
pub fn segment_stream(
    chain: &SerialChain,
    stream: &DemoMats,
    size: usize,
    step: usize,
    s: usize,
    opts: SegmentOptions,
) -> Result<(WindowSimilarity, Segmentation)> {
    let reg = PlanarSurface::without_task(chain.clone());
    let samples = stream.samples()?;
    let estimation = EstimationOptions::with_constraints(s);
    let step_err = |what: &str| {
        let step = format!("{what} of '{}'", stream.name);
        move |e: capl_constraint::ConstraintError| PipelineError::Step {
            step,
            source: Box::new(e.into()),
        }
    };
    let ws = window_similarity(
        &reg,
        &samples,
        WindowOptions {
            size,
            step,
            estimation,
        },
    )
    .map_err(step_err("window similarity"))?;
    let seg =
        segment_and_merge(&reg, &samples, &ws, opts, estimation).map_err(step_err("segments"))?;
    Ok((ws, seg))
}

/// `demo` with one annotation per proposed segment (label `segment {k}`, times from the
/// demonstration's start, `truth` holding the constraint group and window range); earlier
/// `segment` annotations are replaced, others kept.
///
/// # Errors
/// Dataset validation errors (never for a segmentation of this demonstration).
pub fn annotate_segments(demo: &Demonstration, seg: &Segmentation) -> Result<Demonstration> {
    let times = demo.times_s();
    let mut out = Demonstration::new(
        demo.name(),
        demo.joint_names().to_vec(),
        demo.stamps_ns().to_vec(),
        demo.q().to_vec(),
        demo.u().to_vec(),
        demo.velocity_source().clone(),
    )?;
    if let Some(w) = demo.wrench() {
        out = out.with_wrench(w.clone())?;
    }
    for (k, v) in demo.metadata() {
        out = out.with_metadata(k.clone(), v.clone());
    }
    for a in demo.annotations() {
        if !a.label.starts_with(SEGMENT_LABEL) {
            out = out.with_annotation(a.clone())?;
        }
    }
    for (k, sg) in seg.segments.iter().enumerate() {
        let last = sg.end.saturating_sub(1).min(times.len().saturating_sub(1));
        let mut truth = std::collections::BTreeMap::new();
        truth.insert("group".to_owned(), vec![sg.group as f64]);
        truth.insert(
            "windows".to_owned(),
            vec![sg.first_window as f64, sg.last_window as f64],
        );
        truth.insert("samples".to_owned(), vec![sg.start as f64, sg.end as f64]);
        out = out.with_annotation(Annotation {
            label: format!("{SEGMENT_LABEL} {}", k + 1),
            start_s: times.get(sg.start).copied().unwrap_or(0.0),
            end_s: times.get(last).copied().unwrap_or(0.0),
            truth,
        })?;
    }
    Ok(out)
}

/// The demonstrations of `dataset` as learning input, each `segment` annotation (from
/// [`annotate_segments`]) its own demonstration named `"{demo} / segment k"`; demonstrations
/// without segment annotations are taken whole.
///
/// # Errors
/// [`PipelineError::JointMismatch`] for joints other than the chain's.
pub fn segment_mats(dataset: &Dataset, chain: &SerialChain) -> Result<Vec<DemoMats>> {
    let whole = demo_mats(dataset, chain)?;
    let mut out = Vec::new();
    for (d, m) in dataset.demonstrations.iter().zip(whole) {
        let segs: Vec<&Annotation> = d
            .annotations()
            .iter()
            .filter(|a| a.label.starts_with(SEGMENT_LABEL))
            .collect();
        if segs.is_empty() {
            out.push(m);
            continue;
        }
        let times = d.times_s();
        for a in segs {
            let start = times.partition_point(|&t| t < a.start_s - 1e-9);
            let end = times.partition_point(|&t| t <= a.end_s + 1e-9);
            let mut part = m.slice(start, end);
            part.name = format!("{} / {}", d.name(), a.label);
            out.push(part);
        }
    }
    Ok(out)
}
