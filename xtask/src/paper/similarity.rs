//! §7.2: constraint similarity between demonstrations and the segmentation of an
//! unsegmented stream (Figs 12-13).
use std::fmt::Write as _;
use std::path::Path;

use capl::constraint::{EstimationOptions, PlanarSurface, boundary_score, similarity_matrix};
use capl::pipeline::{self, DemoMats};

use capl::sim::{HumanDemos71, unsegmented_stream};
use capl_plot::{Chart, Heatmap, Series, write_chart, write_heatmap};
use rayon::prelude::*;

use super::results::*;
use super::tables::Human;
use super::{Options, Res, Stage, err, through_mcap};

#[allow(clippy::too_many_arguments)]
pub(super) fn similarity_experiment(
    opts: &Options,
    st: &mut Stage<'_>,
    figs: &Path,
    data_dir: &Path,
    human: &Human,
    report: &mut String,
    results: &mut Results,
) -> Res<()> {
    st.begin("§7.2 similarity");
    let chain = &human.chain;
    let mats = pipeline::demo_mats(&human.dataset, chain).map_err(err("§7.2"))?;
    let samples: Vec<_> = mats.iter().map(DemoMats::samples).collect();
    let reg = PlanarSurface::without_task(chain.clone());
    let sim = similarity_matrix(&reg, &samples, EstimationOptions::with_constraints(3))
        .map_err(err("§7.2 matrix"))?;
    let k = sim.normalised.nrows();
    let values: Vec<Vec<f64>> = (0..k)
        .map(|i| (0..k).map(|j| sim.normalised[(i, j)]).collect())
        .collect();
    write_heatmap(
        &figs.join("fig_similarity_12x12"),
        &Heatmap {
            title: "J1 between the 12 demonstrations (row: constraint of, column: data of)".into(),
            x_label: "demonstration".into(),
            y_label: "constraint learnt on demonstration".into(),
            values: values.clone(),
            log10: true,
        },
    )
    .map_err(err("similarity figure"))?;
    let diag_max = (0..k).map(|i| values[i][i]).fold(0.0, f64::max);
    let mut off: Vec<f64> = (0..k)
        .flat_map(|i| (0..k).filter(move |&j| j != i).map(move |j| (i, j)))
        .map(|(i, j)| values[i][j])
        .collect();
    off.sort_by(f64::total_cmp);
    let off_median = off.get(off.len() / 2).copied().unwrap_or(f64::NAN);
    let off_min = (0..k)
        .flat_map(|i| (0..k).filter(move |&j| j != i).map(move |j| (i, j)))
        .map(|(i, j)| values[i][j])
        .fold(f64::INFINITY, f64::min);

    st.begin("§7.2 stream and windows");
    let stream =
        unsegmented_stream(&human.dataset, 1.0, 2.0, opts.seed).map_err(err("§7.2 stream"))?;
    let stream = through_mcap(&stream, data_dir, "lwr4_unsegmented_stream")?;
    let s = &stream.demonstrations[0];
    let sm = DemoMats::of(s).map_err(err("§7.2"))?;
    let dt = 0.01;
    let mut fig12 = Chart::new(
        "Fig 12: the unsegmented stream (joint positions)",
        "t (s)",
        "q (rad)",
    );
    for j in 0..7 {
        fig12 = fig12.with(Series::line(
            format!("joint {}", j + 1),
            (0..s.len())
                .step_by(5)
                .map(|t| (t as f64 * dt, s.q()[7 * t + j]))
                .collect(),
        ));
    }
    write_chart(&figs.join("fig12_stream"), &fig12).map_err(err("Fig 12"))?;
    // Every threshold from the stream itself.
    let segmented =
        pipeline::segment_stream(chain, &sm, pipeline::StreamSegmentOptions::new(400, 50, 3))
            .map_err(err("§7.2 windows and segments"))?;
    let (ws, seg) = (&segmented.windows, &segmented.segmentation);
    let nw = ws.starts.len();
    let wvals: Vec<Vec<f64>> = (0..nw)
        .map(|i| (0..nw).map(|j| ws.matrix.normalised[(i, j)]).collect())
        .collect();
    write_heatmap(
        &figs.join("fig13_window_similarity"),
        &Heatmap {
            title: "Fig 13: J1 between 400-sample windows (step 50)".into(),
            x_label: "window".into(),
            y_label: "window".into(),
            values: wvals,
            log10: true,
        },
    )
    .map_err(err("Fig 13"))?;
    let truth: Vec<(usize, usize)> = s
        .annotations()
        .iter()
        .filter(|a| a.label.starts_with("table"))
        .map(|a| {
            (
                (a.start_s / dt).round() as usize,
                (a.end_s / dt).round() as usize + 1,
            )
        })
        .collect();
    let score = boundary_score(&seg.segments, &truth, 2 * 50);
    // The same on streams of other seeds (nothing was tuned on any of them).
    st.begin("§7.2 other seeds");
    let seeds: Vec<u64> = if opts.quick {
        vec![opts.seed + 1]
    } else {
        (1..=5).map(|k| opts.seed + k).collect()
    };
    let other: Vec<(u64, usize, f64, f64)> = seeds
        .par_iter()
        .map(|&seed| -> Res<(u64, usize, f64, f64)> {
            let g = HumanDemos71 {
                seed: seed ^ 0x71,
                count: 12,
                samples: if opts.quick { 1200 } else { 2000 },
                ..HumanDemos71::default()
            };
            let ds = g.generate(chain).map_err(err("§7.2 other seed"))?;
            let st = unsegmented_stream(&ds, 1.0, 2.0, seed).map_err(err("§7.2 other seed"))?;
            let d = &st.demonstrations[0];
            let r = pipeline::segment_stream(
                chain,
                &DemoMats::of(d).map_err(err("§7.2 other seed"))?,
                pipeline::StreamSegmentOptions::new(400, 50, 3),
            )
            .map_err(err("§7.2 other seed"))?;
            let t: Vec<(usize, usize)> = d
                .annotations()
                .iter()
                .filter(|a| a.label.starts_with("table"))
                .map(|a| {
                    (
                        (a.start_s / dt).round() as usize,
                        (a.end_s / dt).round() as usize + 1,
                    )
                })
                .collect();
            let sc = boundary_score(&r.segmentation.segments, &t, 2 * 50);
            Ok((seed, r.segmentation.segments.len(), sc.precision, sc.recall))
        })
        .collect::<Res<_>>()?;
    let est = segmented.estimated;
    results.similarity_other_seeds = other
        .iter()
        .map(|&(seed, n, p, r)| SimilaritySeed {
            seed,
            segments_found: n,
            boundary_precision: p,
            boundary_recall: r,
        })
        .collect();
    results.similarity = Similarity {
        diagonal_max: diag_max,
        off_diagonal_min: off_min,
        off_diagonal_median: off_median,
        windows: nw,
        segments_found: seg.segments.len(),
        segments_true: truth.len(),
        boundary_precision: score.precision,
        boundary_recall: score.recall,
        boundary_tolerance_samples: score.tolerance,
        threshold: segmented.options.threshold,
        max_own_residual: segmented.options.max_own_residual,
        min_windows: segmented.options.min_windows,
        class_ratio: est.map(|e| e.class_ratio),
    };
    let _ = writeln!(
        report,
        "## §7.2 Constraint similarity and segmentation (Figs 12, 13)\n\n\
         J1 (eq 46) between the 12 demonstrations, each constraint fitted on one and evaluated on another \
         (normalised by the mean ‖u‖² of the data; `figures/fig_similarity_12x12.png`): largest diagonal \
         entry {diag_max:.2e}, median off-diagonal {off_median:.2e}, smallest off-diagonal {off_min:.2e} (two tables \
         of similar tilt).\n\n\
         The 12 demonstrations joined into one stream with 1 s at rest and 2 s of free motion between tables \
         (`datasets/lwr4_unsegmented_stream.mcap`, Fig 12: `figures/fig12_stream.png`); window similarity with \
         400-sample windows every 50 samples ({nw} windows, Fig 13: `figures/fig13_window_similarity.png`); \
         automatic segmentation (`capl::pipeline::segment_stream`: capl-constraint's `segment` on the windows, \
         every threshold estimated from the stream — the similarity τ = {:.2e} splitting nearby window pairs \
         into one constraint and two (Otsu on their logarithms; the two classes {:.0}x apart), own residuals \
         up to {:.2e} (the far-out fence of the windows'), segments of at least {} windows (two windows' length) — \
         then `merge_segments` on whole segments: fragments of one table joined, short segments dropped, edges \
         trimmed to the samples the segment's constraint explains): {} segments found for {} tables; boundaries \
         within 100 samples: precision {:.2}, recall {:.2}. The paper shows the matrices (Figs 12-13) and \
         separates demonstrations by hand; it gives no precision or recall.\n\n\
         The same on the streams of other seeds:\n\n| seed | segments (of 12) | precision | recall |\n|---|---|---|---|",
        segmented.options.threshold,
        est.map_or(f64::NAN, |e| e.class_ratio),
        segmented.options.max_own_residual,
        segmented.options.min_windows,
        seg.segments.len(),
        truth.len(),
        score.precision,
        score.recall
    );
    for (seed, n, p, r) in &other {
        let _ = writeln!(report, "| {seed} | {n} | {p:.2} | {r:.2} |");
    }
    Ok(())
}
