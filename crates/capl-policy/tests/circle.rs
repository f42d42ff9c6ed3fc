//! The circle basis of eq 39 ([`KappaBasis::Circle`]) on a fingertip tracker expressed as a
//! chain of three prismatic joints (joint positions are the tracked point): the circle fitted
//! to the demonstrated path, the tangential speed, and a radial feedback that attracts
//! although a smooth wander carries no least-squares information on it.

use capl_constraint::{Constant, ConstraintModel, EstimationOptions, Samples};
use capl_kinematics::SerialChain;
use capl_linalg::faer::Mat;
use capl_policy::{
    FitOptions, KappaBasis, LearnedPolicy, LoadedPolicy, PlanarTaskFeatures, PlanarTaskPolicy,
    PlaneFrame, PolicyError, PolicySpec, RegressorSpec, RobotInfo, TrainingSummary,
    constraint_spec,
};
use proptest::prelude::*;

fn tracker() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/tracker_xyz.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "world", "fingertip").unwrap()
}

/// A person's circles on the table `z = 0.1`: centre `c`, radius `ρ + δ(t)` with a smooth
/// wander `δ` (two slow sines, never corrected towards `ρ` by the data's own statistics),
/// angular speed `ω`, 100 Hz. Returns `(x, u)` (`3 x T`).
fn circles(
    c: [f64; 2],
    rho: f64,
    omega: f64,
    wander: f64,
    phase: f64,
    t_len: usize,
) -> [Mat<f64>; 2] {
    let dt = 0.01;
    let delta = |t: f64| wander * ((0.7 * t + phase).sin() + 0.5 * (1.9 * t).cos());
    let d_delta = |t: f64| wander * (0.7 * (0.7 * t + phase).cos() - 0.95 * (1.9 * t).sin());
    let mut x = Mat::zeros(3, t_len);
    let mut u = Mat::zeros(3, t_len);
    for k in 0..t_len {
        let t = k as f64 * dt;
        let (th, r) = (omega * t + phase, rho + delta(t));
        x[(0, k)] = c[0] + r * th.cos();
        x[(1, k)] = c[1] + r * th.sin();
        x[(2, k)] = 0.1;
        let dr = d_delta(t);
        u[(0, k)] = dr * th.cos() - r * omega * th.sin();
        u[(1, k)] = dr * th.sin() + r * omega * th.cos();
    }
    [x, u]
}

fn features(basis: KappaBasis) -> PlanarTaskFeatures {
    PlanarTaskFeatures::new(
        tracker(),
        PlaneFrame::new([0.0, 0.0, 1.0]).unwrap(),
        basis,
        &[],
    )
    .unwrap()
}

/// Plane coordinates of the tracked point `(x, y)` on the table.
fn plane(p: [f64; 2]) -> [f64; 2] {
    let f = features(KappaBasis::Linear);
    let mut ws = f.workspace();
    f.evaluate(&mut ws, &[p[0], p[1], 0.1]).unwrap();
    ws.plane_coordinates()
}

/// The plane frame's axes in `(x, y)`: `v = M (x, y)` with `M` orthogonal.
fn frame_map() -> [[f64; 2]; 2] {
    let (o, ex, ey) = (plane([0.0, 0.0]), plane([1.0, 0.0]), plane([0.0, 1.0]));
    [[ex[0] - o[0], ey[0] - o[0]], [ex[1] - o[1], ey[1] - o[1]]]
}

/// Integrates the point's motion `v̇ = κ(v)` from the plane point `v0` for `seconds` (the
/// tracker moves its point by `u`, so `κ` is the velocity in plane coordinates) and returns
/// the path in plane coordinates.
fn run(policy: &PlanarTaskPolicy, v0: [f64; 2], seconds: f64) -> Vec<[f64; 2]> {
    let m = frame_map();
    let mut ws = policy.features().workspace();
    let mut out = [0.0; 2];
    // (x, y) = Mᵀ (v - v(0)).
    let o = plane([0.0, 0.0]);
    let d = [v0[0] - o[0], v0[1] - o[1]];
    let mut q = [
        m[0][0] * d[0] + m[1][0] * d[1],
        m[0][1] * d[0] + m[1][1] * d[1],
        0.1,
    ];
    let mut path = Vec::new();
    let dt = 0.005;
    for _ in 0..(seconds / dt) as usize {
        policy.secondary(&mut ws, &q, &mut out).unwrap();
        q[0] += dt * (m[0][0] * out[0] + m[1][0] * out[1]);
        q[1] += dt * (m[0][1] * out[0] + m[1][1] * out[1]);
        path.push(ws.plane_coordinates());
    }
    path
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    /// The pooled algebraic circle recovers the demonstrated circle; the learnt `w_t` is the
    /// demonstrated speed; `w_r > 0` although least squares alone (the joint fit) finds no
    /// attraction; a run started 2 cm off the circle (inside or outside) settles on it.
    #[test]
    fn the_fitted_circle_attracts(
        cx in -0.2f64..0.2, cy in -0.2f64..0.2, rho in 0.02f64..0.08,
        omega in prop_oneof![-2.0f64..-1.0, 1.0f64..2.0], phase in 0.0f64..6.0,
    ) {
        let demos: Vec<[Mat<f64>; 2]> = (0..3)
            .map(|i| circles([cx, cy], rho, omega, 0.1 * rho, phase + i as f64, 1500))
            .collect();
        let samples: Vec<Samples<'_>> = demos
            .iter()
            .map(|[x, u]| Samples::new(x.as_ref(), u.as_ref()).unwrap())
            .collect();
        let constraint =
            ConstraintModel::fit(Constant::new(3), &samples, EstimationOptions::with_constraints(1))
                .unwrap();
        let basis = features(KappaBasis::Linear).fit_circle(&samples).unwrap();
        let KappaBasis::Circle { centre, radius } = basis else { panic!("{basis:?}") };
        let c = plane([cx, cy]);
        prop_assert!((centre[0] - c[0]).hypot(centre[1] - c[1]) < 0.05 * rho, "{centre:?} vs {c:?}");
        prop_assert!((radius / rho - 1.0).abs() < 0.05, "radius {radius} vs {rho}");

        let opts = FitOptions::default();
        let policy = PlanarTaskPolicy::fit_prioritised(features(basis), &samples, &[&constraint], opts, false).unwrap();
        let (w_t, w_r) = (policy.parameters()[0], policy.parameters()[1]);
        // Speed ρω; the direction of travel as seen in the plane frame (whose handedness
        // relative to (x, y) is the sign of det M).
        prop_assert!((w_t.abs() / (rho * omega.abs()) - 1.0).abs() < 0.05, "w_t {w_t}");
        let m = frame_map();
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        prop_assert!(w_t * omega * det > 0.0, "w_t {w_t}, ω {omega}, det {det}");
        prop_assert!(w_r > 0.0, "w_r {w_r}");
        let joint = PlanarTaskPolicy::fit(features(basis), &samples, &[&constraint], opts).unwrap();
        prop_assert!(joint.parameters()[1] < 0.2 * w_r, "least-squares w_r {} vs {w_r}", joint.parameters()[1]);

        for start in [radius - 0.02, radius + 0.02] {
            let v0 = [centre[0] + start.max(0.005), centre[1]];
            let path = run(&policy, v0, 30.0);
            let tail = &path[path.len() * 2 / 3..];
            for p in tail {
                let r = ((p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2)).sqrt();
                prop_assert!((r / radius - 1.0).abs() < 0.02, "start {start}: settled at {r} vs {radius}");
            }
        }
    }
}

#[test]
fn a_path_that_is_not_a_loop_is_refused() {
    // A straight stroke back and forth along x.
    let t = 500;
    let x = Mat::from_fn(3, t, |i, k| {
        if i == 0 {
            0.1 * (k as f64 * 0.02).sin()
        } else {
            0.1
        }
    });
    let u = Mat::from_fn(3, t, |i, k| {
        if i == 0 {
            0.1 * 2.0 * (k as f64 * 0.02).cos()
        } else {
            0.0
        }
    });
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let e = features(KappaBasis::Linear).fit_circle(&[s]).unwrap_err();
    assert!(e.to_string().contains("not a loop"), "{e}");
}

#[test]
fn bad_circles_are_refused() {
    for (centre, radius) in [
        ([0.0, 0.0], 0.0),
        ([0.0, 0.0], -0.1),
        ([f64::NAN, 0.0], 0.1),
        ([0.0, 0.0], f64::INFINITY),
    ] {
        let e = PlanarTaskFeatures::new(
            tracker(),
            PlaneFrame::new([0.0, 0.0, 1.0]).unwrap(),
            KappaBasis::Circle { centre, radius },
            &[],
        )
        .unwrap_err();
        assert!(matches!(e, PolicyError::InvalidOption { .. }), "{e}");
    }
}

#[test]
fn the_circle_survives_a_model_file_and_a_forged_one_is_refused() {
    let chain = tracker();
    let basis = KappaBasis::Circle {
        centre: [0.01, -0.02],
        radius: 0.04,
    };
    let policy = PlanarTaskPolicy::from_parameters(features(basis), vec![0.07, 1.5]).unwrap();
    let x = Mat::from_fn(3, 4, |i, k| [0.05, 0.02, 0.1][i] + 0.01 * k as f64);
    let u = Mat::from_fn(3, 4, |i, k| if i == 2 { 0.0 } else { 0.1 + (i + k) as f64 });
    let s = Samples::new(x.as_ref(), u.as_ref()).unwrap();
    let constraint = ConstraintModel::fit(
        Constant::new(3),
        &[s],
        EstimationOptions::with_constraints(1),
    )
    .unwrap();
    let urdf = format!(
        "{}/../../datasets/robots/tracker_xyz.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    let file = LearnedPolicy::new(
        RobotInfo::from_chain(&chain, &urdf).unwrap(),
        constraint_spec(&constraint, RegressorSpec::Constant { n: 3, task: false }),
        PolicySpec::planar_task(&policy),
        TrainingSummary::default(),
    );
    let json = serde_json::to_value(&file).unwrap();
    assert_eq!(json["policy"]["kappa"], "circle");
    assert_eq!(
        json["policy"]["kappa_circle"],
        serde_json::json!([0.01, -0.02, 0.04])
    );
    let back: LearnedPolicy = serde_json::from_value(json.clone()).unwrap();
    let LoadedPolicy::PlanarTask(loaded) = back.policy(&chain).unwrap() else {
        panic!("planar-task policy expected")
    };
    let (mut w1, mut w2) = (policy.features().workspace(), loaded.features().workspace());
    let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
    for q in [[0.05, 0.02, 0.1], [-0.03, 0.04, 0.1]] {
        policy.secondary(&mut w1, &q, &mut a).unwrap();
        loaded.secondary(&mut w2, &q, &mut b).unwrap();
        assert_eq!(a, b);
    }
    // Saved and loaded; forged values (a huge weight, a scaled quaternion, a dof that does not
    // match the names) are refused naming the field.
    let dir = std::env::temp_dir().join(format!("capl-circle-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.json");
    file.save(&path).unwrap();
    assert_eq!(LearnedPolicy::load(&path).unwrap(), file);
    for (edit, field) in [
        (
            ("policy", "w", serde_json::json!([1e300, 1.5])),
            "policy.w[0]",
        ),
        (
            (
                "robot",
                "tool_quaternion_xyzw",
                serde_json::json!([0.0, 0.0, 0.0, 2.0]),
            ),
            "tool_quaternion_xyzw",
        ),
        (("robot", "dof", serde_json::json!(4)), "joint_names"),
    ] {
        let mut j = json.clone();
        j[edit.0][edit.1] = edit.2;
        std::fs::write(&path, serde_json::to_string(&j).unwrap()).unwrap();
        let e = LearnedPolicy::load(&path).unwrap_err().to_string();
        assert!(e.contains(field) && e.contains("m.json"), "{field}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
    // A circle without its centre and radius, a negative radius, a radius for a cubic basis.
    for (kappa, circle) in [
        ("circle", serde_json::json!(null)),
        ("circle", serde_json::json!([0.0, 0.0, -0.04])),
        ("cubic", serde_json::json!([0.0, 0.0, 0.04])),
    ] {
        let mut j = json.clone();
        j["policy"]["kappa"] = kappa.into();
        j["policy"]["kappa_circle"] = circle;
        let forged: LearnedPolicy = serde_json::from_value(j).unwrap();
        assert!(
            forged.policy(&chain).is_err(),
            "{kappa} {:?}",
            forged.policy
        );
    }
}
