//! Segmentation with every threshold estimated from the stream itself
//! (`pipeline::segment_stream` with [`StreamSegmentOptions::new`]): a person's fingertip
//! tracker on several tables (windows' own residuals 0.02-0.06 of their mean squared action,
//! 50 Hz irregular stamps), a one-table session, and the §7.2 wiping streams of the LWR4+
//! (own residuals near 1e-5), with nothing tuned on any of them.

use capl::constraint::{WindowLabel, WindowReason, boundary_score};
use capl::dataset::Demonstration;
use capl::kinematics::SerialChain;
use capl::pipeline::{self, DemoMats, StreamSegmentOptions, StreamSegmentation};
use capl::sim::{HumanDemos71, tracker_session, unsegmented_stream};

fn tracker() -> SerialChain {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../datasets/robots/tracker_xyz.urdf"
    );
    SerialChain::from_urdf_file(path, "world", "fingertip").unwrap()
}

/// The true table ranges (samples) of a stream's `table` annotations.
fn truth(d: &Demonstration) -> Vec<(usize, usize)> {
    let times = d.times_s();
    d.annotations()
        .iter()
        .filter(|a| a.label.starts_with("table"))
        .map(|a| {
            (
                times.partition_point(|&t| t < a.start_s - 1e-9),
                times.partition_point(|&t| t <= a.end_s + 1e-9),
            )
        })
        .collect()
}

/// Every window has a reason, and a window is in a segment exactly when its reason says so.
fn check_reasons(r: &StreamSegmentation) {
    assert_eq!(r.reasons.len(), r.windows.starts.len());
    for (label, reason) in r.segmentation.labels.iter().zip(&r.reasons) {
        assert_eq!(
            matches!(label, WindowLabel::Segment(_)),
            *reason == WindowReason::InSegment,
            "{label:?} / {reason:?}"
        );
        if *label == WindowLabel::Transition {
            assert!(!matches!(reason, WindowReason::Static { .. }), "{reason:?}");
        }
    }
}

#[test]
fn a_tracker_session_on_four_tables_is_cut_at_its_tables() {
    let chain = tracker();
    let normals = [
        [0.0, 0.0, 1.0],
        [0.4, 0.1, 1.0],
        [-0.2, 0.45, 1.0],
        [0.3, -0.3, 1.0],
    ];
    for seed in [1u64, 2, 3] {
        let ds = tracker_session(&normals, 30.0, seed).unwrap();
        let d = &ds.demonstrations[0];
        let r = pipeline::segment_stream(
            &chain,
            &DemoMats::of(d).unwrap(),
            StreamSegmentOptions::new(400, 50, 1),
        )
        .unwrap();
        check_reasons(&r);
        let own: Vec<f64> = (0..r.windows.starts.len())
            .map(|w| r.windows.matrix.normalised[(w, w)])
            .collect();
        let median = {
            let mut o = own.clone();
            o.sort_by(f64::total_cmp);
            o[o.len() / 2]
        };
        assert!(
            (0.01..0.06).contains(&median),
            "human-like own residuals: {median}"
        );
        let e = r.estimated.unwrap();
        assert!(e.two_populations, "{e:?}");
        let t = truth(d);
        let sc = boundary_score(&r.segmentation.segments, &t, 2 * 50);
        assert!(
            sc.precision >= 0.8 && sc.recall >= 0.8,
            "seed {seed}: {sc:?}, found {:?}, truth {t:?}",
            r.segmentation
                .segments
                .iter()
                .map(|g| (g.start, g.end))
                .collect::<Vec<_>>()
        );
        // The fixed thresholds tuned on the simulated LWR4+ (own residuals near 1e-5) reject
        // every window of this stream.
        let fixed = pipeline::segment_stream(
            &chain,
            &DemoMats::of(d).unwrap(),
            StreamSegmentOptions {
                threshold: Some(3e-2),
                max_own_residual: Some(3e-4),
                min_windows: Some(10),
                ..StreamSegmentOptions::new(400, 50, 1)
            },
        )
        .unwrap();
        assert!(fixed.segmentation.segments.is_empty());
        assert!(fixed.reasons.iter().all(|r| matches!(
            r,
            WindowReason::OwnResidual { .. } | WindowReason::Static { .. }
        )));
    }
}

#[test]
fn one_table_is_one_segment() {
    let chain = tracker();
    for seed in [4u64, 5] {
        let ds = tracker_session(&[[0.1, 0.0, 1.0]], 60.0, seed).unwrap();
        let d = &ds.demonstrations[0];
        let r = pipeline::segment_stream(
            &chain,
            &DemoMats::of(d).unwrap(),
            StreamSegmentOptions::new(400, 50, 1),
        )
        .unwrap();
        check_reasons(&r);
        assert!(!r.estimated.unwrap().two_populations, "{:?}", r.estimated);
        assert_eq!(r.segmentation.segments.len(), 1, "seed {seed}");
        let g = r.segmentation.segments[0];
        assert!(g.end - g.start >= d.len() * 3 / 4, "{g:?} of {}", d.len());
    }
}

#[test]
fn the_wiping_streams_of_other_seeds_are_cut_at_their_tables() {
    let chain = pipeline::robots::lwr4().unwrap().chain;
    for seed in [3u64, 42] {
        let ds = HumanDemos71 {
            seed: seed ^ 0x71,
            ..HumanDemos71::default()
        }
        .generate(&chain)
        .unwrap();
        let st = unsegmented_stream(&ds, 1.0, 2.0, seed).unwrap();
        let d = &st.demonstrations[0];
        let r = pipeline::segment_stream(
            &chain,
            &DemoMats::of(d).unwrap(),
            StreamSegmentOptions::new(400, 50, 3),
        )
        .unwrap();
        check_reasons(&r);
        let sc = boundary_score(&r.segmentation.segments, &truth(d), 2 * 50);
        assert!(
            sc.precision >= 0.9 && sc.recall >= 0.9,
            "seed {seed}: {sc:?}"
        );
    }
}
