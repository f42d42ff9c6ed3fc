//! Similarity (eq 46) and automatic segmentation on a simulated stream with known boundaries:
//! wiping on three tables and back on the first, separated by free motion and standstill.

use crate::support;

use capl_constraint::{
    ConstraintError, EstimationOptions, PlanarSurface, Samples, Segment, SegmentOptions,
    Segmentation, WindowLabel, WindowOptions, boundary_score, merge_segments, segment,
    similarity_matrix, window_similarity,
};
use capl_linalg::faer::Mat;
use support::*;

enum Part {
    Plane(f64, u64),
    Free,
    Static,
}

/// A stream: states, actions, the true plane segments (sample ranges) and the sessions.
type Stream = (Mat<f64>, Mat<f64>, Vec<(usize, usize)>, Vec<PlanarDemo>);

/// The stream of the module docs.
fn stream() -> Stream {
    let chain = iiwa();
    let parts = [
        Part::Plane(-0.3, 1),
        Part::Free,
        Part::Static,
        Part::Plane(0.0, 2),
        Part::Free,
        Part::Plane(0.3, 3),
        Part::Static,
        Part::Plane(-0.3, 4),
    ];
    let mut q_cols: Vec<[f64; 7]> = Vec::new();
    let mut u_cols: Vec<[f64; 7]> = Vec::new();
    let mut truth = Vec::new();
    let mut demos = Vec::new();
    let mut last_q = start_pose(-0.3);
    for part in parts {
        match part {
            Part::Plane(tilt, seed) => {
                let d = planar_demo(
                    &chain,
                    start_pose(tilt),
                    1200,
                    0.01,
                    2.0,
                    0.0,
                    0.0,
                    1e-3,
                    seed,
                );
                let start = q_cols.len();
                for t in 0..1200 {
                    q_cols.push(std::array::from_fn(|i| d.q[(i, t)]));
                    u_cols.push(std::array::from_fn(|i| d.u[(i, t)]));
                }
                last_q = *q_cols.last().unwrap();
                truth.push((start, start + 1200));
                demos.push(d);
            }
            Part::Free => {
                for t in 0..200 {
                    let time = t as f64 * 0.01;
                    let u: [f64; 7] = std::array::from_fn(|i| {
                        0.3 * ((1.0 + 0.37 * i as f64) * time + i as f64).sin()
                    });
                    q_cols.push(last_q);
                    u_cols.push(u);
                    for i in 0..7 {
                        last_q[i] += 0.01 * u[i];
                    }
                }
            }
            Part::Static => {
                for t in 0..200 {
                    q_cols.push(last_q);
                    u_cols.push(std::array::from_fn(|i| 1e-5 * ((t * 7 + i) as f64).sin()));
                }
            }
        }
    }
    let n = q_cols.len();
    let q = Mat::from_fn(7, n, |i, t| q_cols[t][i]);
    let u = Mat::from_fn(7, n, |i, t| u_cols[t][i]);
    (q, u, truth, demos)
}

#[test]
fn sub_dataset_similarity_is_low_on_the_diagonal() {
    let (_, _, _, demos) = stream();
    let samples: Vec<Samples<'_>> = demos.iter().map(|d| d.samples()).collect();
    let reg = PlanarSurface::without_task(iiwa());
    let m = similarity_matrix(&reg, &samples, EstimationOptions::with_constraints(3)).unwrap();
    let k = demos.len();
    for a in 0..k {
        for b in 0..k {
            let v = m.normalised[(a, b)];
            print!("{v:9.2e} ");
            // Measured: 8.5e-6 on the same table (1e-3 rad/s noise), 0.038-0.042 for tables
            // 14° apart, 0.12-0.14 for 26°.
            let same_table = (demos[a].normal - demos[b].normal).norm() < 1e-9;
            if same_table {
                assert!(v < 1e-4, "({a}, {b}) same table: {v}");
            } else {
                assert!(v > 1e-2, "({a}, {b}) different tables: {v}");
            }
        }
        println!(
            "  angle to 0: {:.1} deg",
            demos[a].normal.angle(&demos[0].normal).to_degrees()
        );
    }
    // J1,k,k is the sum of the s smallest eigenvalues of k.
    assert!(m.failures.iter().all(Option::is_none));
}

#[test]
fn segmentation_finds_the_demonstrations() {
    let (q, u, truth, _) = stream();
    let stream = Samples::new(q.as_ref(), u.as_ref()).unwrap();
    let reg = PlanarSurface::without_task(iiwa());
    let ws = window_similarity(&reg, &stream, WindowOptions::paper(3)).unwrap();
    assert_eq!(ws.starts.len(), (stream.len() - 400) / 50 + 1);
    let seg = segment(&ws, SegmentOptions::default());
    let score = boundary_score(&seg.segments, &truth, 2 * 50);
    println!("true segments: {truth:?}");
    for s in &seg.segments {
        println!(
            "segment {}..{} (windows {}..={}), group {}",
            s.start, s.end, s.first_window, s.last_window, s.group
        );
    }
    println!(
        "boundaries within 100 samples: precision {:.2}, recall {:.2} ({} of {} proposed, {} true)",
        score.precision, score.recall, score.matched, score.proposed, score.actual
    );
    assert_eq!(seg.segments.len(), truth.len(), "{:?}", seg.segments);
    assert!(score.precision >= 0.99 && score.recall >= 0.99, "{score:?}");
    // The last table is the first one again: same group.
    assert_eq!(seg.segments[0].group, seg.segments[3].group);
    assert_ne!(seg.segments[0].group, seg.segments[1].group);
    assert_ne!(seg.segments[1].group, seg.segments[2].group);
    // Every window inside a wiping session belongs to a segment; no segment window lies
    // entirely outside the sessions (free motion, standstill).
    let inside = |w: usize, a: usize, b: usize| ws.starts[w] >= a && ws.starts[w] + 400 <= b;
    for (w, label) in seg.labels.iter().enumerate() {
        if truth.iter().any(|&(a, b)| inside(w, a, b)) {
            assert!(
                matches!(label, WindowLabel::Segment(_)),
                "window {w}: {label:?}"
            );
        } else {
            assert!(
                !matches!(label, WindowLabel::Segment(_))
                    || truth
                        .iter()
                        .any(|&(a, b)| { ws.starts[w] < b && ws.starts[w] + 400 > a })
            );
        }
    }
}

/// A segment of `seg` cut in two at window `at` (both halves keep their windows' samples).
fn split(
    seg: &Segmentation,
    ws: &capl_constraint::WindowSimilarity,
    i: usize,
    at: usize,
) -> Segmentation {
    let g = seg.segments[i];
    assert!(g.first_window < at && at <= g.last_window);
    let left = Segment {
        end: ws.starts[at - 1] + ws.size,
        last_window: at - 1,
        ..g
    };
    let right = Segment {
        start: ws.starts[at],
        first_window: at,
        group: g.group + 100,
        ..g
    };
    let mut segments = seg.segments.clone();
    segments.splice(i..=i, [left, right]);
    Segmentation {
        labels: seg.labels.clone(),
        segments,
    }
}

#[test]
fn merging_rejoins_a_split_table_and_nothing_else_and_checks_its_input() {
    let (q, u, truth, _) = stream();
    let stream = Samples::new(q.as_ref(), u.as_ref()).unwrap();
    let reg = PlanarSurface::without_task(iiwa());
    let wopts = WindowOptions::paper(3);
    let ws = window_similarity(&reg, &stream, wopts).unwrap();
    let seg = segment(&ws, SegmentOptions::default());
    assert_eq!(seg.segments.len(), truth.len());
    let merge = |s: &Segmentation| {
        merge_segments(
            &reg,
            &stream,
            &ws,
            s,
            SegmentOptions::default(),
            wopts.estimation,
        )
        .unwrap()
    };
    // The correct proposal is left alone (adjacent tables differ, free motion lies between).
    assert_eq!(merge(&seg), seg);
    // A table cut in two (as under-excited windows do) is one segment again; the halves overlap
    // (each keeps its windows' samples) or, cut twice, leave a gap on the table.
    let g = seg.segments[1];
    let mid = (g.first_window + g.last_window) / 2;
    assert_eq!(merge(&split(&seg, &ws, 1, mid)), seg);
    let (a, b) = (g.first_window + 3, g.first_window + 13);
    assert!(b <= g.last_window, "{g:?}");
    let twice = split(&split(&seg, &ws, 1, a), &ws, 2, b);
    let mut gap = twice.clone();
    gap.segments.remove(2);
    assert!(gap.segments[1].end < gap.segments[2].start);
    assert_eq!(merge(&twice), seg);
    assert_eq!(merge(&gap), seg);
    // The first and the last table are the same plane, but free motion, standstill and two
    // other tables lie between them: not joined, but grouped.
    let ends = Segmentation {
        labels: seg.labels.clone(),
        segments: vec![seg.segments[0], seg.segments[3]],
    };
    let merged = merge(&ends);
    assert_eq!(merged.segments.len(), 2);
    assert_eq!(merged.segments[0].group, merged.segments[1].group);
    // A segmentation of another stream is refused.
    let short = stream.slice(0, 2000);
    let e = merge_segments(
        &reg,
        &short,
        &ws,
        &seg,
        SegmentOptions::default(),
        wopts.estimation,
    )
    .unwrap_err();
    assert!(
        matches!(e, ConstraintError::DimensionMismatch { expected: 2000, .. }),
        "{e}"
    );
    let mut fewer = seg.clone();
    fewer.labels.pop();
    let e = merge_segments(
        &reg,
        &stream,
        &ws,
        &fewer,
        SegmentOptions::default(),
        wopts.estimation,
    )
    .unwrap_err();
    assert!(
        matches!(e, ConstraintError::DimensionMismatch { .. }),
        "{e}"
    );
}
