//! A known nonlinear null-space policy (a limit cycle) learned from data projected under three
//! random constraints, with exact polynomial features and with locally weighted linear models
//! (global and local fits); metrics and bad input.

use capl_constraint::{KMeansOptions, ReceptiveFields, Samples};
use capl_linalg::faer::Mat;
use capl_policy::{
    FitOptions, LinearFeatures, LinearPolicy, LocallyWeightedFeatures, PolicyError, PolicyFeatures,
    ProjectedSamples, ncpe, nppe, nupe,
};

/// π(x) = [-x₂ + x₁(1 - r²), x₁ + x₂(1 - r²)]: a limit cycle on the unit circle.
fn pi_true(x: &[f64]) -> [f64; 2] {
    let g = 1.0 - x[0] * x[0] - x[1] * x[1];
    [-x[1] + x[0] * g, x[0] + x[1] * g]
}

/// Cubic monomials of a 2-D state, per action component: exact for the limit cycle.
#[derive(Debug, Clone, Copy)]
struct Cubic;

impl PolicyFeatures for Cubic {
    type Workspace = ();
    fn state_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        2
    }
    fn num_params(&self) -> usize {
        20
    }
    fn workspace(&self) {}
    fn psi(&self, _: &mut (), x: &[f64], out: &mut [f64]) {
        let (a, b) = (x[0], x[1]);
        let m = [
            1.0,
            a,
            b,
            a * a,
            a * b,
            b * b,
            a * a * a,
            a * a * b,
            a * b * b,
            b * b * b,
        ];
        out.fill(0.0);
        out[..10].copy_from_slice(&m);
        out[30..].copy_from_slice(&m);
    }
}

/// Three demonstrations, each under its own constraint `aᵀ u = 0` (a at 20°, 75°, 140°): 40
/// short runs of `u = N π(x)` (10 samples of 10 ms each) from starts spread over
/// `[-1.5, 1.5]²` (under a rank-1 constraint in 2-D one run stays on a line, so the states of a
/// demonstration need several starts to cover the plane).
fn demos() -> Vec<(Mat<f64>, Mat<f64>, Vec<f64>)> {
    [20f64, 75.0, 140.0]
        .iter()
        .enumerate()
        .map(|(c, &deg)| {
            let a = [deg.to_radians().cos(), deg.to_radians().sin()];
            let np = [
                1.0 - a[0] * a[0],
                -a[0] * a[1],
                -a[0] * a[1],
                1.0 - a[1] * a[1],
            ];
            let (mut xs, mut us, mut ps) = (Vec::new(), Vec::new(), Vec::new());
            for run in 0..40 {
                let h = (run * 7 + c * 13) as f64;
                let mut x = [1.5 * (0.37 * h).sin(), 1.5 * (0.71 * h + 1.0).cos()];
                for _ in 0..10 {
                    let p = pi_true(&x);
                    let u = [np[0] * p[0] + np[1] * p[1], np[2] * p[0] + np[3] * p[1]];
                    xs.extend_from_slice(&x);
                    us.extend_from_slice(&u);
                    ps.extend_from_slice(&np);
                    x = [x[0] + 0.01 * u[0], x[1] + 0.01 * u[1]];
                }
            }
            (
                Mat::from_fn(2, 400, |i, t| xs[2 * t + i]),
                Mat::from_fn(2, 400, |i, t| us[2 * t + i]),
                ps,
            )
        })
        .collect()
}

fn projected() -> Vec<ProjectedSamples> {
    demos()
        .iter()
        .map(|(x, u, np)| {
            ProjectedSamples::with_projectors(
                &Samples::new(x.as_ref(), u.as_ref()).unwrap(),
                np.clone(),
            )
            .unwrap()
        })
        .collect()
}

/// NUPE of `policy` on the training states.
fn nupe_on_data<F: PolicyFeatures>(policy: &LinearPolicy<F>, data: &[ProjectedSamples]) -> f64 {
    let mut ws = policy.workspace();
    let (mut t, mut h) = (Vec::new(), Vec::new());
    for d in data {
        for k in 0..d.len() {
            t.extend_from_slice(&pi_true(d.x(k)));
            let mut out = [0.0; 2];
            policy.evaluate(&mut ws, d.x(k), &mut out).unwrap();
            h.extend_from_slice(&out);
        }
    }
    nupe(&t, &h, 2).unwrap()
}

#[test]
fn exact_features_recover_the_unconstrained_policy() {
    let data = projected();
    let policy = LinearPolicy::fit(Cubic, &data, FitOptions::default()).unwrap();
    assert_eq!(policy.ranks(), &[20]);
    let e = nupe_on_data(&policy, &data);
    println!("cubic features: NUPE {e:.2e}");
    assert!(e < 1e-3, "{e}");
    // Off the data too: on a grid.
    let mut ws = policy.workspace();
    for i in -4..=4 {
        for j in -4..=4 {
            let x = [0.4 * i as f64, 0.4 * j as f64];
            let mut out = [0.0; 2];
            policy.evaluate(&mut ws, &x, &mut out).unwrap();
            let p = pi_true(&x);
            assert!(
                (out[0] - p[0]).abs() < 1e-6 && (out[1] - p[1]).abs() < 1e-6,
                "{x:?}"
            );
        }
    }
    // NPPE and NCPE are zero too (b = 0 data: u = N π).
    let (mut t, mut h) = (Vec::new(), Vec::new());
    for k in 0..data[0].len() {
        t.extend_from_slice(&pi_true(data[0].x(k)));
        let mut out = [0.0; 2];
        policy.evaluate(&mut ws, data[0].x(k), &mut out).unwrap();
        h.extend_from_slice(&out);
    }
    assert!(nppe(&data[0], &t, &h).unwrap() < 1e-12);
    assert!(ncpe(&data[0], &h).unwrap() < 1e-12);
}

#[test]
fn locally_weighted_models_approximate_it() {
    let data = projected();
    let all = Mat::from_fn(2, 1200, |i, t| data[t / 400].x(t % 400)[i]);
    let fields = ReceptiveFields::from_kmeans(all.as_ref(), 25, KMeansOptions::default()).unwrap();
    let lw = LocallyWeightedFeatures::new(LinearFeatures::new(2, 2, true), fields).unwrap();
    // Measured global-fit NUPE by ridge: 20 (1e-8), 19 (1e-5), 0.10 (1e-3), 0.029 (1e-2): each
    // sample shows π only along its 1-D null space, and the jointly fitted local models are
    // poorly determined across the constraints without regularisation. The local fit needs none.
    let global = LinearPolicy::fit(
        lw.clone(),
        &data,
        FitOptions {
            ridge: 1e-2,
            ..FitOptions::default()
        },
    )
    .unwrap();
    let local = LinearPolicy::fit_local(lw, &data, FitOptions::default()).unwrap();
    let (eg, el) = (nupe_on_data(&global, &data), nupe_on_data(&local, &data));
    println!("25 local linear models: NUPE global fit {eg:.2e}, local fit {el:.2e}");
    assert_eq!(local.ranks().len(), 25);
    assert!(eg < 0.1 && el < 0.05, "{eg} {el}");
    // The DPL fit of the same model on the projected actions is far worse: it learns N π, not π.
    let raw: Vec<ProjectedSamples> = demos()
        .iter()
        .map(|(x, u, _)| {
            ProjectedSamples::unconstrained(&Samples::new(x.as_ref(), u.as_ref()).unwrap())
        })
        .collect();
    let dpl = LinearPolicy::fit(Cubic, &raw, FitOptions::default()).unwrap();
    let ed = nupe_on_data(&dpl, &data);
    println!("DPL with the exact cubic features: NUPE {ed:.2e}");
    assert!(ed > 0.1, "{ed}");
}

#[test]
fn bad_input_is_reported() {
    let data = projected();
    // Fewer equations than parameters: 2 samples x 2 = 4 rows for 20 parameters.
    let (x, u, np) = &demos()[0];
    let s = Samples::new(x.as_ref().subcols(0, 2), u.as_ref().subcols(0, 2)).unwrap();
    let few = ProjectedSamples::with_projectors(&s, np[..8].to_vec()).unwrap();
    assert!(matches!(
        LinearPolicy::fit(Cubic, std::slice::from_ref(&few), FitOptions::default()).unwrap_err(),
        PolicyError::TooFewSamples {
            rows: 4,
            params: 20,
            ..
        }
    ));
    // With a ridge it is allowed, and the rank says how much the data determined.
    let p = LinearPolicy::fit(
        Cubic,
        &[few],
        FitOptions {
            ridge: 1e-6,
            ..FitOptions::default()
        },
    )
    .unwrap();
    assert!(p.parameters().iter().all(|v| v.is_finite()));
    assert!(matches!(
        LinearPolicy::fit(
            LinearFeatures::new(3, 2, true),
            &data,
            FitOptions::default()
        )
        .unwrap_err(),
        PolicyError::DimensionMismatch { .. }
    ));
    assert!(matches!(
        LinearPolicy::fit(
            Cubic,
            &data,
            FitOptions {
                ridge: -1.0,
                ..FitOptions::default()
            }
        )
        .unwrap_err(),
        PolicyError::InvalidOption { .. }
    ));
    assert!(matches!(
        LinearPolicy::fit(Cubic, &[], FitOptions::default()).unwrap_err(),
        PolicyError::Empty { .. }
    ));
    let policy = LinearPolicy::fit(Cubic, &data, FitOptions::default()).unwrap();
    let mut ws = policy.workspace();
    let mut out = [1.0; 2];
    assert!(matches!(
        policy
            .evaluate(&mut ws, &[f64::NAN, 0.0], &mut out)
            .unwrap_err(),
        PolicyError::NonFinite { .. }
    ));
    assert_eq!(out, [0.0, 0.0]);
    assert!(matches!(
        ProjectedSamples::with_projectors(
            &Samples::new(x.as_ref(), u.as_ref()).unwrap(),
            vec![0.0; 3]
        )
        .unwrap_err(),
        PolicyError::DimensionMismatch { .. }
    ));
    // A constant reference cannot normalise an error: refused, not NaN.
    assert!(matches!(
        capl_policy::nupe(&[1.0, 2.0, 1.0, 2.0], &[0.0; 4], 2).unwrap_err(),
        PolicyError::InvalidOption { .. }
    ));
    // A field far from all data: the local fit gives it rank 0 and zero parameters, not NaN.
    let fields = ReceptiveFields::new(
        &[vec![0.0, 0.0], vec![100.0, 100.0]],
        &[vec![1.0, 1.0], vec![1.0, 1.0]],
    )
    .unwrap();
    let lw = LocallyWeightedFeatures::new(LinearFeatures::new(2, 2, true), fields).unwrap();
    let p = LinearPolicy::fit_local(lw, &data, FitOptions::default()).unwrap();
    assert_eq!(p.ranks()[1], 0);
    assert!(p.parameters().iter().all(|v| v.is_finite()));
}
