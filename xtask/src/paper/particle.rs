//! §6.1: the particle on planes through the origin (Figs 3-4).
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use capl::constraint::{
    Constant, ConstraintModel, EstimationOptions, KMeansOptions, ReceptiveFields,
};
use capl::linalg::faer::Mat;
use capl::pipeline::DemoMats;

use capl::policy::{
    FitOptions, LinearFeatures, LinearPolicy, LocallyWeightedFeatures, Policy, ProjectedSamples,
};
use capl::sim::particle;
use capl_plot::{Chart, Series, write_chart};

use super::results::*;
use super::{Options, Res, Stage, err, through_mcap};
use capl::Result as PipelineResult;

pub(super) fn particle_experiment(
    opts: &Options,
    st: &mut Stage<'_>,
    figs: &Path,
    data_dir: &Path,
    report: &mut String,
    results: &mut Results,
) -> Res<()> {
    st.begin("§6.1 particle");
    let ds = through_mcap(&particle().map_err(err("§6.1 data"))?, data_dir, "particle")?;
    let mats: Vec<DemoMats<'_>> = ds
        .demonstrations
        .iter()
        .map(DemoMats::of)
        .collect::<Result<_, _>>()
        .map_err(err("§6.1"))?;
    let samples: Vec<_> = mats.iter().map(DemoMats::samples).collect();
    let models: Vec<ConstraintModel<Constant>> = samples
        .iter()
        .map(|s| {
            ConstraintModel::fit(
                Constant::new(3),
                &[*s],
                EstimationOptions::with_constraints(1),
            )
        })
        .collect::<Result<_, _>>()
        .map_err(err("§6.1 constraints"))?;
    let normals: Vec<[f64; 3]> = models
        .iter()
        .map(|m| {
            let w = m.w_a();
            let v = [w[(0, 0)], w[(0, 1)], w[(0, 2)]];
            let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let sign = if v[2] < 0.0 { -1.0 } else { 1.0 };
            [sign * v[0] / norm, sign * v[1] / norm, sign * v[2] / norm]
        })
        .collect();
    let (s60, c60) = (60f64.to_radians().sin(), 60f64.to_radians().cos());
    let truth = [[0.0, -s60, c60], [0.0, s60, c60]];
    let normal_err = normals
        .iter()
        .zip(&truth)
        .map(|(a, b)| (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    let projected: Vec<ProjectedSamples> = models
        .iter()
        .zip(&samples)
        .map(|(m, s)| ProjectedSamples::from_constraint(m, s))
        .collect::<Result<_, _>>()
        .map_err(err("§6.1 projection"))?;
    let eq45 = LinearFeatures::new(3, 3, false);
    let capl =
        LinearPolicy::fit(eq45, &projected, FitOptions::default()).map_err(err("§6.1 CAPL"))?;
    let raw: Vec<ProjectedSamples> = samples
        .iter()
        .map(ProjectedSamples::unconstrained)
        .collect();
    let dpl = LinearPolicy::fit(eq45, &raw, FitOptions::default()).map_err(err("§6.1 DPL"))?;
    let all = Mat::from_fn(3, 1000, |i, t| mats[t / 500].q()[(i, t % 500)]);
    let fields = ReceptiveFields::from_kmeans(
        all.as_ref(),
        20,
        KMeansOptions {
            seed: opts.seed,
            ..KMeansOptions::default()
        },
    )
    .map_err(err("§6.1 fields"))?;
    let lw = LocallyWeightedFeatures::new(LinearFeatures::new(3, 3, true), fields)
        .map_err(err("§6.1"))?;
    let dpl20 = LinearPolicy::fit(
        lw,
        &raw,
        FitOptions {
            ridge: 1e-9,
            ..FitOptions::default()
        },
    )
    .map_err(err("§6.1 DPL-20"))?;
    let unseen = [0.0, 0.0, 1.0];
    let planes = [truth[0], truth[1], unseen];
    let mut rows = Vec::new();
    let mut chart = Chart::new("Fig 4: particle policies (x-y view)", "x (m)", "y (m)").equal();
    for (k, m) in mats.iter().enumerate() {
        let pts = (0..500)
            .step_by(5)
            .map(|t| (m.q()[(0, t)], m.q()[(1, t)]))
            .collect();
        chart = chart.with(Series::dots(format!("training plane {}", k + 1), pts));
    }
    let mut rmse = BTreeMap::new();
    for (pi, n) in planes.iter().enumerate() {
        let mut row = Vec::new();
        for (name, p) in [
            ("CAPL", &capl as &dyn PolicyDyn),
            ("DPL", &dpl),
            ("DPL, 20 local models", &dpl20),
        ] {
            let path = p.rollout(*n)?;
            let e = radius_rmse(&path);
            row.push(e);
            rmse.entry(name).or_insert_with(Vec::new).push(e);
            if pi != 1 {
                let label = if pi == 2 {
                    format!("{name}, unseen plane")
                } else {
                    format!("{name}, plane 1")
                };
                chart = chart.with(Series::line(
                    label,
                    path.iter().map(|x| (x[0], x[1])).collect(),
                ));
            }
        }
        rows.push(row);
    }
    write_chart(&figs.join("fig4_particle"), &chart).map_err(err("Fig 4"))?;
    let worst = |k: &str| rmse[k].iter().copied().fold(0.0, f64::max);
    results.particle = Particle {
        normals: normals.clone(),
        normal_max_abs_error: normal_err,
        capl_radius_rmse: worst("CAPL"),
        dpl_radius_rmse: worst("DPL"),
        dpl_lwm_radius_rmse: worst("DPL, 20 local models"),
        radius_rmse_per_plane: RadiusPerPlane {
            planes: planes.to_vec(),
            capl: rmse["CAPL"].clone(),
            dpl: rmse["DPL"].clone(),
            dpl_lwm: rmse["DPL, 20 local models"].clone(),
        },
    };
    let _ = writeln!(
        report,
        "## §6.1 Particle on two planes (Fig 4)\n\n\
         Two circles of radius 1 about the origin in the planes at ±60° to the y axis, 500 samples each \
         (`datasets/particle.mcap`). Constraint: Φ_A = I₃, b = 0 (SVD). Policy: eq 45 (linear in x).\n\n\
         | quantity | paper | capl |\n|---|---|---|\n\
         | normal 1 | [0.0, -0.866, 0.5] | [{:.4}, {:.4}, {:.4}] |\n\
         | normal 2 | [0.0, 0.866, 0.5] | [{:.4}, {:.4}, {:.4}] |\n\
         | largest normal error | exact | {:.1e} |\n\n\
         Radius RMS error of the closed loop ẋ = N π(x) from x₀ = [1, 0, 0] (RK4, 5 s):\n\n\
         | plane | CAPL | DPL | DPL, 20 local models |\n|---|---|---|---|",
        normals[0][0],
        normals[0][1],
        normals[0][2],
        normals[1][0],
        normals[1][1],
        normals[1][2],
        normal_err
    );
    for (name, r) in ["training plane 1", "training plane 2", "unseen plane z = 0"]
        .iter()
        .zip(&rows)
    {
        let _ = writeln!(
            report,
            "| {name} | {:.2e} | {:.2e} | {:.2e} |",
            r[0], r[1], r[2]
        );
    }
    let _ = writeln!(
        report,
        "\nThe paper shows these as trajectories (Fig 4): CAPL reproduces the circle under every plane; \
         DPL is biased by the inconsistent actions at the planes' intersections, with one model and with \
         20 local models alike. Figure: `figures/fig4_particle.png`.\n"
    );
    Ok(())
}

/// Object-safe rollout for the three §6.1 policies.
trait PolicyDyn {
    fn rollout(&self, n: [f64; 3]) -> Res<Vec<[f64; 3]>>;
}

impl<P: Policy> PolicyDyn for P {
    fn rollout(&self, n: [f64; 3]) -> Res<Vec<[f64; 3]>> {
        particle_rollout(self, n, [1.0, 0.0, 0.0], 0.005, 1000).map_err(err("§6.1 rollout"))
    }
}

// -------------------------------------------------------------------------------------------
// §6.2

/// Integrates `ẋ = N π(x)` under the plane through the origin with unit normal `n` (RK4,
/// step `h`, `steps` steps) from `x0`: the §6.1 particle executing a learnt policy (Fig 4).
///
/// # Errors
/// The policy's evaluation errors.
pub(crate) fn particle_rollout<P: Policy>(
    policy: &P,
    n: [f64; 3],
    x0: [f64; 3],
    h: f64,
    steps: usize,
) -> PipelineResult<Vec<[f64; 3]>> {
    let mut ws = policy.workspace();
    let mut out = [0.0; 3];
    let mut f = |x: [f64; 3]| -> PipelineResult<[f64; 3]> {
        policy.evaluate(&mut ws, &x, &mut out)?;
        let d = out[0] * n[0] + out[1] * n[1] + out[2] * n[2];
        Ok([out[0] - d * n[0], out[1] - d * n[1], out[2] - d * n[2]])
    };
    let add =
        |a: [f64; 3], b: [f64; 3], s: f64| [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]];
    let mut x = x0;
    let mut path = Vec::with_capacity(steps + 1);
    path.push(x);
    for _ in 0..steps {
        let k1 = f(x)?;
        let k2 = f(add(x, k1, h / 2.0))?;
        let k3 = f(add(x, k2, h / 2.0))?;
        let k4 = f(add(x, k3, h))?;
        for i in 0..3 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        path.push(x);
    }
    Ok(path)
}

/// RMS of `‖x‖ - 1` along a path (the §6.1 radius error).
pub(crate) fn radius_rmse(path: &[[f64; 3]]) -> f64 {
    let sq: f64 = path
        .iter()
        .skip(1)
        .map(|x| ((x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt() - 1.0).powi(2))
        .sum();
    (sq / (path.len().saturating_sub(1)).max(1) as f64).sqrt()
}
