//! §6.1: a particle on circles in two planes through the origin (±60° to the y axis). CAPL
//! learns one policy that traces the unit circle under the training planes and an unseen one;
//! DPL on the same data is biased by the inconsistent actions at the planes' intersection.

use capl_constraint::{
    Constant, ConstraintModel, EstimationOptions, KMeansOptions, ReceptiveFields, Samples,
};
use capl_linalg::faer::Mat;
use capl_policy::{
    FitOptions, LinearFeatures, LinearPolicy, LocallyWeightedFeatures, PolicyFeatures,
    ProjectedSamples, costs,
};

const OMEGA: f64 = std::f64::consts::TAU / 5.0;

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// 500 samples of one revolution in 5 s on the unit circle of the plane with normal `n`,
/// starting at e1 = (1, 0, 0) (on every plane of the example).
fn circle(n: [f64; 3]) -> (Mat<f64>, Mat<f64>) {
    let e1 = [1.0, 0.0, 0.0];
    let e2 = cross(n, e1);
    let x = Mat::from_fn(3, 500, |i, t| {
        let th = OMEGA * t as f64 * 0.01;
        th.cos() * e1[i] + th.sin() * e2[i]
    });
    let u = Mat::from_fn(3, 500, |i, t| {
        let th = OMEGA * t as f64 * 0.01;
        OMEGA * (-th.sin() * e1[i] + th.cos() * e2[i])
    });
    (x, u)
}

fn planes() -> [[f64; 3]; 2] {
    let (s, c) = (60f64.to_radians().sin(), 60f64.to_radians().cos());
    [[0.0, -s, c], [0.0, s, c]]
}

/// RMS of `‖x‖ - 1` along the closed loop `ẋ = N π(x)` (RK4, 5 ms, 5 s) under the plane with
/// normal `n`, from e1.
fn radius_error<F: PolicyFeatures>(policy: &LinearPolicy<F>, n: [f64; 3]) -> f64 {
    let mut ws = policy.workspace();
    let proj = |v: [f64; 3]| {
        let d = v[0] * n[0] + v[1] * n[1] + v[2] * n[2];
        [v[0] - d * n[0], v[1] - d * n[1], v[2] - d * n[2]]
    };
    let mut f = |x: [f64; 3]| {
        let mut out = [0.0; 3];
        policy.evaluate(&mut ws, &x, &mut out).unwrap();
        proj(out)
    };
    let mut x = [1.0, 0.0, 0.0];
    let h = 0.005;
    let mut sq = 0.0;
    let steps = 1000;
    let add =
        |a: [f64; 3], b: [f64; 3], s: f64| [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]];
    for _ in 0..steps {
        let k1 = f(x);
        let k2 = f(add(x, k1, h / 2.0));
        let k3 = f(add(x, k2, h / 2.0));
        let k4 = f(add(x, k3, h));
        for i in 0..3 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
        sq += (r - 1.0).powi(2);
    }
    (sq / steps as f64).sqrt()
}

#[test]
fn capl_generalises_and_dpl_does_not() {
    let data: Vec<(Mat<f64>, Mat<f64>)> = planes().iter().map(|&n| circle(n)).collect();
    let samples: Vec<Samples<'_>> = data
        .iter()
        .map(|(x, u)| Samples::new(x.as_ref(), u.as_ref()).unwrap())
        .collect();
    // Stage 1: one constraint per demonstration; stage 2: one policy for both.
    let models: Vec<ConstraintModel<Constant>> = samples
        .iter()
        .map(|s| {
            ConstraintModel::fit(
                Constant::new(3),
                &[*s],
                EstimationOptions::with_constraints(1),
            )
            .unwrap()
        })
        .collect();
    let projected: Vec<ProjectedSamples> = models
        .iter()
        .zip(&samples)
        .map(|(m, s)| ProjectedSamples::from_constraint(m, s).unwrap())
        .collect();
    let eq45 = LinearFeatures::new(3, 3, false);
    let capl = LinearPolicy::fit(eq45, &projected, FitOptions::default()).unwrap();
    let raw: Vec<ProjectedSamples> = samples
        .iter()
        .map(ProjectedSamples::unconstrained)
        .collect();
    let dpl = LinearPolicy::fit(eq45, &raw, FitOptions::default()).unwrap();
    let all_x = Mat::from_fn(3, 1000, |i, t| data[t / 500].0[(i, t % 500)]);
    let fields =
        ReceptiveFields::from_kmeans(all_x.as_ref(), 20, KMeansOptions::default()).unwrap();
    let lw = LocallyWeightedFeatures::new(LinearFeatures::new(3, 3, true), fields).unwrap();
    let dpl20 = LinearPolicy::fit(
        lw,
        &raw,
        FitOptions {
            ridge: 1e-9,
            ..FitOptions::default()
        },
    )
    .unwrap();

    let unseen = [0.0, 0.0, 1.0];
    for n in [planes()[0], planes()[1], unseen] {
        let (ec, ed, e20) = (
            radius_error(&capl, n),
            radius_error(&dpl, n),
            radius_error(&dpl20, n),
        );
        println!(
            "plane {n:?}: radius RMS error CAPL {ec:.2e}, DPL {ed:.2e}, DPL 20 local {e20:.2e}"
        );
        assert!(ec < 1e-3, "CAPL {ec}");
        assert!(ed > 10.0 * ec && ed > 1e-2, "DPL {ed} vs CAPL {ec}");
        if n != unseen {
            assert!(e20 > 10.0 * ec, "DPL-20 {e20} vs CAPL {ec}");
        }
    }
    // Costs on the training data: J = J1 + J2, J1 ≈ 0, J2 ≈ 0 for CAPL.
    for (m, s) in models.iter().zip(&samples) {
        let c = costs(m, &capl, s).unwrap();
        assert!((c.j - (c.j1 + c.j2)).abs() < 1e-12 * (1.0 + c.j), "{c:?}");
        assert!(c.j1 < 1e-20 && c.j2 < 1e-20, "{c:?}");
        let d = costs(m, &dpl, s).unwrap();
        assert!(d.j2 > 1e-3, "{d:?}");
    }
}
