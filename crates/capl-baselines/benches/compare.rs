//! The comparison protocol's methods on one dataset (divan). Run with
//! `cargo bench -p capl-baselines --bench compare`.
//!
//! One dataset of the 2-D protocol (`capl_baselines::Protocol2d`): 40 training trajectories of 100
//! samples (4000 samples), 30 dB. Targets (issue "baselines"): capl's constraint estimate
//! ≤ 20 µs without b and ≤ 40 µs with b, the global policy fit ≤ 0.5 ms; the authors' MATLAB
//! takes 2.7 ms, 12 ms and 45 ms. The constraint here is one estimate per trajectory (the
//! protocol's constraints differ per trajectory); `capl-constraint`'s `reference_2d_4000`
//! bench times one estimate over all 4000 samples.

use std::sync::OnceLock;

use capl_baselines::{
    CompareConfig, Protocol2d, add_noise, fit_howard2009, lin2015_constant,
    lin2015_state_dependent, towell2010,
};
use capl_constraint::{Constant, ConstraintModel, EstimationOptions, Samples};
use capl_linalg::faer::Mat;
use capl_policy::{FitOptions, LinearPolicy, ProjectedSamples, RbfFeatures};
use divan::{Bencher, black_box};

fn main() {
    divan::main();
}

struct Data {
    x: Vec<Mat<f64>>,
    u: Vec<Mat<f64>>,
}

fn data(with_task: bool) -> &'static Data {
    static D: [OnceLock<Data>; 2] = [OnceLock::new(), OnceLock::new()];
    D[usize::from(with_task)].get_or_init(|| {
        let clean = Protocol2d {
            with_task,
            ..Protocol2d::default()
        }
        .generate(11)
        .unwrap();
        let (noisy, _) = add_noise(&clean[..40], 30.0, 12).unwrap();
        Data {
            x: noisy
                .iter()
                .map(|t| Mat::from_fn(2, 100, |i, k| t.x[k][i]))
                .collect(),
            u: noisy
                .iter()
                .map(|t| Mat::from_fn(2, 100, |i, k| t.u[k][i]))
                .collect(),
        }
    })
}

fn samples(d: &Data) -> Vec<Samples<'_>> {
    d.x.iter()
        .zip(&d.u)
        .map(|(x, u)| Samples::new(x.as_ref(), u.as_ref()).unwrap())
        .collect()
}

fn capl_constraints(s: &[Samples<'_>], task: bool) -> Vec<ConstraintModel<Constant>> {
    s.iter()
        .map(|s| {
            let reg = if task {
                Constant::with_constant_task(2)
            } else {
                Constant::new(2)
            };
            ConstraintModel::fit(reg, &[*s], EstimationOptions::with_constraints(1)).unwrap()
        })
        .collect()
}

/// capl: 40 closed-form constraint estimates (one per trajectory).
#[divan::bench(args = [false, true])]
fn capl_constraint_40_trajectories(bencher: Bencher<'_, '_>, task: bool) {
    let s = samples(data(task));
    bencher.bench_local(|| black_box(capl_constraints(&s, task)));
}

/// capl: the global policy fit (eq 24) on the 4000 projected samples, 16 RBF features.
#[divan::bench]
fn capl_policy_fit(bencher: Bencher<'_, '_>) {
    let s = samples(data(false));
    let models = capl_constraints(&s, false);
    let projected: Vec<ProjectedSamples> = models
        .iter()
        .zip(&s)
        .map(|(m, s)| ProjectedSamples::from_constraint(m, s).unwrap())
        .collect();
    let cfg = CompareConfig::protocol().unwrap();
    let f = RbfFeatures::new(cfg.fields, 2);
    bencher.bench_local(|| {
        black_box(LinearPolicy::fit(f.clone(), &projected, FitOptions::default()).unwrap())
    });
}

/// Lin 2015, constant: 40 hyperspherical searches.
#[divan::bench]
fn lin2015_constant_40_trajectories(bencher: Bencher<'_, '_>) {
    let s = samples(data(false));
    let cfg = CompareConfig::protocol().unwrap();
    bencher.bench_local(|| {
        black_box(
            s.iter()
                .map(|s| lin2015_constant(s, cfg.lin).unwrap())
                .collect::<Vec<_>>(),
        )
    });
}

/// Lin 2015, state-dependent: one trajectory (×40 for the dataset).
#[divan::bench(sample_count = 10)]
fn lin2015_state_one_trajectory(bencher: Bencher<'_, '_>) {
    let s = samples(data(false));
    let cfg = CompareConfig::protocol().unwrap();
    bencher
        .bench_local(|| black_box(lin2015_state_dependent(&s[0], &cfg.fields, cfg.lin).unwrap()));
}

/// Howard 2009 on the 4000 samples.
#[divan::bench]
fn howard2009_fit(bencher: Bencher<'_, '_>) {
    let s = samples(data(false));
    let cfg = CompareConfig::protocol().unwrap();
    let f = RbfFeatures::new(cfg.fields, 2);
    bencher
        .bench_local(|| black_box(fit_howard2009(f.clone(), &s, FitOptions::default()).unwrap()));
}

/// Towell 2010: one trajectory (×40 for the dataset).
#[divan::bench(sample_count = 10)]
fn towell2010_one_trajectory(bencher: Bencher<'_, '_>) {
    let s = samples(data(true));
    let cfg = CompareConfig::protocol().unwrap();
    let f = RbfFeatures::new(cfg.fields.clone(), 2);
    bencher.bench_local(|| {
        black_box(towell2010(f.clone(), &s[..1], FitOptions::default(), cfg.towell_lm).unwrap())
    });
}
