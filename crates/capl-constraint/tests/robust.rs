//! Robust estimation: with 2 % of the samples replaced by 20x spikes on single joints, the
//! plain closed form tilts the learnt normal by tens of degrees and the reweighted one stays
//! within 1° of the clean estimate. Several seeds and dimensions.

use capl_constraint::{
    Constant, ConstraintModel, EstimationOptions, RobustLoss, RobustOptions, Samples, fit_robust,
};
use capl_linalg::faer::Mat;
use capl_test_support::Rng;

fn unit(v: &[f64]) -> Vec<f64> {
    let l = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    v.iter().map(|x| x / l).collect()
}

fn angle_deg(a: &[f64], b: &[f64]) -> f64 {
    let (a, b) = (unit(a), unit(b));
    let c: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    c.abs().min(1.0).acos().to_degrees()
}

/// Actions in the plane orthogonal to `n` with 2 % noise; `spikes` of them replaced by 20x
/// the typical speed on one joint.
fn data(n: &[f64], t: usize, spikes: usize, rng: &mut Rng) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let d = n.len();
    let mut u = Mat::zeros(d, t);
    for k in 0..t {
        let mut v: Vec<f64> = (0..d).map(|_| rng.symmetric()).collect();
        let c: f64 = v.iter().zip(n).map(|(a, b)| a * b).sum();
        for i in 0..d {
            v[i] -= c * n[i];
            u[(i, k)] = v[i] + 0.02 * rng.symmetric();
        }
    }
    let clean = u.clone();
    let typical = (0..t)
        .map(|k| (0..d).map(|i| u[(i, k)] * u[(i, k)]).sum::<f64>())
        .sum::<f64>()
        / t as f64;
    let speed = typical.sqrt();
    // The spikes share one joint (a faulty encoder), the one the constraint involves most,
    // signs at random.
    let joint = (0..d)
        .max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs()))
        .unwrap();
    for s in 0..spikes {
        let k = (s * t) / spikes + 3;
        for i in 0..d {
            u[(i, k)] = if i == joint {
                20.0 * speed * rng.symmetric().signum()
            } else {
                0.0
            };
        }
    }
    (Mat::zeros(d, t), clean, u)
}

#[test]
fn reweighting_keeps_the_normal_where_spikes_tilt_the_closed_form() {
    for (seed, d) in [(1u64, 3usize), (2, 3), (3, 4), (4, 5)] {
        let mut rng = Rng::seeded(seed);
        let n = unit(&(0..d).map(|_| rng.symmetric()).collect::<Vec<_>>());
        let t = 2000;
        let (x, clean, spiked) = data(&n, t, t / 50, &mut rng);
        let opts = EstimationOptions::with_constraints(1);
        let normal = |m: &ConstraintModel<Constant>| -> Vec<f64> {
            (0..d).map(|j| m.w_a()[(0, j)]).collect()
        };
        let clean_fit = ConstraintModel::fit(
            Constant::new(d),
            &[Samples::new(x.as_ref(), clean.as_ref()).unwrap()],
            opts,
        )
        .unwrap();
        let spiked_samples = [Samples::new(x.as_ref(), spiked.as_ref()).unwrap()];
        let plain = ConstraintModel::fit(Constant::new(d), &spiked_samples, opts).unwrap();
        let plain_err = angle_deg(&normal(&plain), &normal(&clean_fit));
        for loss in [RobustLoss::Tukey, RobustLoss::Huber] {
            let (robust, report) = fit_robust(
                Constant::new(d),
                &spiked_samples,
                opts,
                RobustOptions {
                    loss,
                    ..RobustOptions::default()
                },
            )
            .unwrap();
            let err = angle_deg(&normal(&robust), &normal(&clean_fit));
            println!(
                "seed {seed} d {d} {loss:?}: plain {plain_err:.1}°, robust {err:.3}° ({} fits, {} down-weighted)",
                report.fits, report.down_weighted[0]
            );
            assert!(
                plain_err > 10.0,
                "seed {seed}: the spikes tilt the plain fit by only {plain_err}°"
            );
            if loss == RobustLoss::Tukey {
                assert!(
                    err < 1.0,
                    "seed {seed}: robust normal {err}° from the clean one"
                );
                assert!(
                    report.down_weighted[0] >= t / 50,
                    "{:?}",
                    report.down_weighted
                );
            } else {
                assert!(
                    err < plain_err / 3.0,
                    "seed {seed}: Huber {err}° vs plain {plain_err}°"
                );
            }
        }
        // On clean data the reweighted estimate is the plain one to within the noise.
        let clean_samples = [Samples::new(x.as_ref(), clean.as_ref()).unwrap()];
        let (robust, _) = fit_robust(
            Constant::new(d),
            &clean_samples,
            opts,
            RobustOptions::default(),
        )
        .unwrap();
        assert!(angle_deg(&normal(&robust), &normal(&clean_fit)) < 0.5);
    }
}

#[test]
fn a_task_term_and_bad_options_are_refused() {
    let mut rng = Rng(7);
    let n = unit(&[1.0, 2.0, 2.0]);
    let (x, clean, _) = data(&n, 200, 0, &mut rng);
    let s = [Samples::new(x.as_ref(), clean.as_ref()).unwrap()];
    let opts = EstimationOptions::with_constraints(1);
    assert!(
        fit_robust(
            Constant::with_constant_task(3),
            &s,
            opts,
            RobustOptions::default()
        )
        .is_err()
    );
    let bad = RobustOptions {
        iterations: 0,
        ..RobustOptions::default()
    };
    assert!(fit_robust(Constant::new(3), &s, opts, bad).is_err());
}
