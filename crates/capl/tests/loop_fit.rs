//! `fit_loop`: the wiped-loop measure of closed-loop runs.

use capl::pipeline::fit_loop;

/// Points on a circle of radius `r` about `c` in the plane spanned by `e1`, `e2`, with a
/// radial ripple of relative amplitude `ripple` and `k` samples.
fn circle(c: [f64; 3], e1: [f64; 3], e2: [f64; 3], r: f64, ripple: f64, k: usize) -> Vec<[f64; 3]> {
    (0..k)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / k as f64;
            let rr = r * (1.0 + ripple * (3.0 * a).cos());
            [0, 1, 2].map(|j| c[j] + rr * (a.cos() * e1[j] + a.sin() * e2[j]))
        })
        .collect()
}

#[test]
fn exact_circles_in_any_plane_are_recovered() {
    let s = 1.0 / 2f64.sqrt();
    for (c, e1, e2, r) in [
        ([0.4, -0.1, 0.45], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.04),
        ([0.0, 0.0, 0.0], [s, 0.0, s], [0.0, 1.0, 0.0], 0.03),
        ([1.0, 2.0, -3.0], [0.0, s, -s], [1.0, 0.0, 0.0], 0.5),
    ] {
        let pts = circle(c, e1, e2, r, 0.0, 200);
        let n = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for normal in [None, Some(n)] {
            let f = fit_loop(&pts, normal).unwrap();
            assert!((f.radius - r).abs() < 1e-9 * r.max(1.0), "{f:?}");
            for j in 0..3 {
                assert!((f.centre[j] - c[j]).abs() < 1e-9, "{f:?}");
            }
            assert!(f.roundness < 1e-9 && f.radius_variation < 1e-9);
        }
    }
}

#[test]
fn a_rippled_loop_reports_its_variation() {
    let pts = circle([0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.04, 0.1, 400);
    let f = fit_loop(&pts, None).unwrap();
    assert!((f.radius - 0.04).abs() < 1e-3, "{f:?}");
    // max - min of r(1 + 0.1 cos 3a) is 0.2 r; the standard deviation 0.1 / √2 r.
    assert!((f.radius_variation - 0.2).abs() < 0.01, "{f:?}");
    assert!((f.roundness - 0.1 / 2f64.sqrt()).abs() < 0.01, "{f:?}");
}

#[test]
fn degenerate_input_gives_none() {
    assert!(fit_loop(&[], None).is_none());
    assert!(fit_loop(&[[0.0; 3], [1.0, 0.0, 0.0]], None).is_none());
    let line: Vec<[f64; 3]> = (0..10).map(|i| [i as f64, 0.0, 0.0]).collect();
    assert!(fit_loop(&line, Some([0.0, 0.0, 1.0])).is_none());
    let mut pts = circle([0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.04, 0.0, 50);
    pts[3][1] = f64::NAN;
    assert!(fit_loop(&pts, None).is_none());
    assert!(fit_loop(&pts[4..], Some([0.0, 0.0, 0.0])).is_none());
}
