//! Window similarity and automatic segmentation of one recording (§7.2), and splitting a
//! segmented recording into demonstrations: the steps behind `capl segment` and
//! `capl learn --segments`.

use capl_constraint::{
    EstimationOptions, PlanarSurface, SegmentOptions, Segmentation, StreamThresholds,
    WindowOptions, WindowReason, WindowSimilarity, segment_and_merge, window_reasons,
    window_similarity,
};
use capl_dataset::{Annotation, Dataset, Demonstration};
use capl_kinematics::SerialChain;

use super::{DemoMats, demo_mats};
use crate::error::{PipelineError, Result};

/// Label prefix of the annotations [`annotate_segments`] writes and [`segment_mats`] reads.
pub const SEGMENT_LABEL: &str = "segment";

/// How to segment a stream: windows, constraint count, and the thresholds, each estimated from
/// the stream ([`SegmentOptions::from_stream`]) unless given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamSegmentOptions {
    /// Window size in samples.
    pub window: usize,
    /// Window step in samples.
    pub step: usize,
    /// Constraints `s` per window (planar surface).
    pub constraints: usize,
    /// `τ`, the similarity below which two windows share a constraint (default: from the
    /// stream).
    pub threshold: Option<f64>,
    /// Largest own residual of a usable window (default: from the stream).
    pub max_own_residual: Option<f64>,
    /// Shortest segment in windows (default: `window / step + 1`, a segment at least two
    /// windows long: shorter consistent runs are the free motions between surfaces).
    pub min_windows: Option<usize>,
}

impl StreamSegmentOptions {
    /// `window` samples every `step`, `s` constraints, every threshold from the stream.
    pub fn new(window: usize, step: usize, constraints: usize) -> Self {
        Self {
            window,
            step,
            constraints,
            threshold: None,
            max_own_residual: None,
            min_windows: None,
        }
    }
}

/// A segmented stream: the windows, the segments, the options used (and what was estimated),
/// and why each window got its label.
#[derive(Debug, Clone)]
pub struct StreamSegmentation {
    /// The window similarity (eq 46 between windows).
    pub windows: WindowSimilarity,
    /// The segments and window labels.
    pub segmentation: Segmentation,
    /// The options the segmentation used.
    pub options: SegmentOptions,
    /// The thresholds estimated from the stream (also when some were given and not used).
    pub estimated: Option<StreamThresholds>,
    /// Why each window got its label.
    pub reasons: Vec<WindowReason>,
}

/// Window similarity (eq 46 between windows of `opts.window` samples every `opts.step`,
/// `opts.constraints` planar-surface constraints, `b = 0`) and the proposed segments of one
/// stream (capl-constraint's `segment_and_merge`: `segment` on the windows, then
/// `merge_segments` on whole segments), with the thresholds estimated from the stream unless
/// given.
///
/// # Errors
/// [`PipelineError::Step`]: a stream shorter than one window, a zero size or step, a stream
/// too short or too still to estimate the thresholds from (give them).
pub fn segment_stream(
    chain: &SerialChain,
    stream: &DemoMats<'_>,
    opts: StreamSegmentOptions,
) -> Result<StreamSegmentation> {
    let reg = PlanarSurface::without_task(chain.clone());
    let samples = stream.samples();
    let estimation = EstimationOptions::with_constraints(opts.constraints);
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
            size: opts.window,
            step: opts.step,
            estimation,
        },
    )
    .map_err(step_err("window similarity"))?;
    let base = SegmentOptions {
        min_windows: opts
            .min_windows
            .unwrap_or(opts.window.div_ceil(opts.step.max(1)) + 1),
        ..SegmentOptions::default()
    };
    let (mut options, estimated) = match (opts.threshold, opts.max_own_residual) {
        (Some(threshold), Some(max_own_residual)) => (
            SegmentOptions {
                threshold,
                max_own_residual,
                relative: 1.0,
                require_clear_gap: false,
                ..base
            },
            base.from_stream(&ws).ok().map(|(_, e)| e),
        ),
        _ => {
            let (o, e) = base
                .from_stream(&ws)
                .map_err(step_err("the segmentation thresholds"))?;
            (o, Some(e))
        }
    };
    if let Some(t) = opts.threshold {
        options.threshold = t;
    }
    if let Some(m) = opts.max_own_residual {
        options.max_own_residual = m;
    }
    let seg = segment_and_merge(&reg, &samples, &ws, options, estimation)
        .map_err(step_err("segments"))?;
    let reasons = window_reasons(&ws, &seg, options);
    Ok(StreamSegmentation {
        windows: ws,
        segmentation: seg,
        options,
        estimated,
        reasons,
    })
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
pub fn segment_mats<'a>(dataset: &'a Dataset, chain: &SerialChain) -> Result<Vec<DemoMats<'a>>> {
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
