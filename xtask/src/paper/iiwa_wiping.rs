//! §6.2: the simulated KUKA iiwa7 wiping tilted tables (Figs 5-7).
use std::fmt::Write as _;
use std::path::Path;

use capl::pipeline::{self, KappaChoice, PlanarPolicyConfig, robots};

use capl::sim::Iiwa62;
use capl_plot::{Chart, Series, write_chart};

use super::results::*;
use super::{Options, Res, Stage, err, through_mcap};

pub(super) fn wiping_sim_experiment(
    opts: &Options,
    st: &mut Stage<'_>,
    figs: &Path,
    data_dir: &Path,
    report: &mut String,
    results: &mut Results,
) -> Res<()> {
    st.begin("§6.2 iiwa7 wiping");
    let robot = robots::iiwa7().map_err(err("iiwa7"))?;
    let generator = Iiwa62 {
        seed: opts.seed ^ 0x62,
        ..Iiwa62::default()
    };
    let mut ds = generator.generate(&robot.chain).map_err(err("§6.2 data"))?;
    ds.metadata.urdf_file = Some(robot.info.urdf_file.clone());
    ds.metadata.urdf_sha256 = Some(robot.info.urdf_sha256.clone());
    let ds = through_mcap(&ds, data_dir, "iiwa7_wiping")?;
    let mats = pipeline::demo_mats(&ds, &robot.chain).map_err(err("§6.2"))?;
    let constraints =
        pipeline::learn_constraints(&robot.chain, &mats, 3, false).map_err(err("§6.2"))?;
    // The paper's Lemma 3 (the joint fit of eq 36) with its cubic κ regressors, whose J
    // values §6.2 reports.
    let cfg = PlanarPolicyConfig {
        eta: vec![0, 2, 6],
        kappa: KappaChoice::Cubic,
        prioritised: false,
        ..PlanarPolicyConfig::default()
    };
    let policy = pipeline::learn_planar_policy(&robot.chain, &mats, &constraints, &cfg)
        .map_err(err("§6.2 policy"))?;
    let table = pipeline::cost_table(&mats, &constraints, &policy).map_err(err("§6.2 costs"))?;
    let c = &table[0];
    // Figures 5-7: κ̃ = J^z u (measured) and the learnt κ(x); γ̃ = J^η u and γ(x); N π (truth,
    // noiseless) and the learnt π(x) under the learnt constraint.
    let d = &mats[0];
    let truth = &ds.demonstrations[0].annotations()[0].truth;
    let pi_true = truth.get("pi").cloned().unwrap_or_default();
    let mut fws = policy.features().workspace();
    let mut pws = policy.workspace(&constraints[0]);
    let (mut sec, mut pi) = (vec![0.0; 5], vec![0.0; 7]);
    let mut k_meas = vec![Vec::new(); 2];
    let mut k_est = vec![Vec::new(); 2];
    let mut g_meas = vec![Vec::new(); 3];
    let mut g_est = vec![Vec::new(); 3];
    let mut p_true = vec![Vec::new(); 7];
    let mut p_est = vec![Vec::new(); 7];
    let mut np = vec![0.0; 49];
    for t in 0..d.q().ncols() {
        let time = t as f64 * generator.dt;
        let q: Vec<f64> = (0..7).map(|i| d.q()[(i, t)]).collect();
        let u: Vec<f64> = (0..7).map(|i| d.u()[(i, t)]).collect();
        policy
            .secondary(&mut fws, &q, &mut sec)
            .map_err(err("§6.2 κ"))?;
        let js = fws.j_s();
        for i in 0..5 {
            let meas: f64 = (0..7).map(|j| js[i * 7 + j] * u[j]).sum();
            if i < 2 {
                k_meas[i].push((time, meas));
                k_est[i].push((time, sec[i]));
            } else {
                g_meas[i - 2].push((time, meas));
                g_est[i - 2].push((time, sec[i]));
            }
        }
        policy
            .evaluate(&constraints[0], &mut pws, &q, &mut pi)
            .map_err(err("§6.2 π"))?;
        pws.constraint().null_space_projector(&mut np);
        for i in 0..7 {
            let npt: f64 = (0..7)
                .map(|j| np[i * 7 + j] * pi_true.get(t * 7 + j).copied().unwrap_or(0.0))
                .sum();
            p_true[i].push((time, npt));
            p_est[i].push((time, pi[i]));
        }
    }
    let mut fig5 = Chart::new(
        "Fig 5: planar wiping policy κ",
        "t (s)",
        "tool speed in the plane (m/s)",
    );
    for i in 0..2 {
        let ax = ["x", "y"][i];
        fig5 = fig5.with(Series::dots(
            format!("κ̃_{ax} measured (noisy)"),
            k_meas[i].clone(),
        ));
        fig5 = fig5.with(Series::line(format!("κ_{ax} learnt"), k_est[i].clone()));
    }
    write_chart(&figs.join("fig5_kappa"), &fig5).map_err(err("Fig 5"))?;
    let mut fig6 = Chart::new(
        "Fig 6: joint-limit avoidance γ (joints 1, 3, 7)",
        "t (s)",
        "joint speed (rad/s)",
    );
    for i in 0..3 {
        let j = [1, 3, 7][i];
        fig6 = fig6.with(Series::dots(
            format!("γ̃ joint {j} measured"),
            g_meas[i].clone(),
        ));
        fig6 = fig6.with(Series::line(
            format!("γ joint {j} learnt"),
            g_est[i].clone(),
        ));
    }
    write_chart(&figs.join("fig6_gamma"), &fig6).map_err(err("Fig 6"))?;
    let mut fig7 = Chart::new(
        "Fig 7: null-space policy π (joints 1, 4, 5, 6)",
        "t (s)",
        "joint speed (rad/s)",
    );
    for &j in &[0usize, 3, 4, 5] {
        fig7 = fig7.with(Series::dots(
            format!("N π̃ joint {} (truth)", j + 1),
            p_true[j].clone(),
        ));
        fig7 = fig7.with(Series::line(
            format!("π joint {} learnt", j + 1),
            p_est[j].clone(),
        ));
    }
    write_chart(&figs.join("fig7_pi"), &fig7).map_err(err("Fig 7"))?;
    results.wiping_sim = WipingSim {
        j1: c.j1,
        j2: c.j2,
        j: c.j,
        samples: c.samples,
        eigenvalues: constraints[0].eigenvalues().to_vec(),
    };
    let within = |v: f64, p: f64| {
        if v / p < 10.0 && p / v < 10.0 {
            "yes"
        } else {
            "no"
        }
    };
    let _ = writeln!(
        report,
        "## §6.2 Simulated KUKA LBR iiwa7 wiping (Figs 5-7)\n\n\
         One 1.5 s trajectory at 0.01 s on a randomly oriented table, circular wiping plus joint-limit \
         avoidance on joints 1, 3, 7, Gaussian noise of 5 % of each joint's velocity limit in the null space \
         (`datasets/iiwa7_wiping.mcap`; see capl-sim's `Iiwa62` for why the velocity limit). Constraint: \
         eq 29 regressors, b = 0 (SVD), s = 3. Policy: the planar-task regressors (cubic κ, affine γ on \
         joints 1, 3, 7; T = [A; J^z; J^η] is 8 x 7, inverted in task-priority least squares).\n\n\
         | cost | paper | capl | within 10x |\n|---|---|---|---|\n\
         | J1 | 0.32e-3 | {:.2e} | {} |\n| J2 | 2.83e-2 | {:.2e} | {} |\n| J | 2.85e-2 | {:.2e} | {} |\n\n\
         Figures: `figures/fig5_kappa.png`, `fig6_gamma.png`, `fig7_pi.png` (learnt policy as lines, \
         measured or true values as dots; the truth of Fig 7 is shown projected, N π̃, since only that part \
         of π acts and can be learnt).\n",
        c.j1,
        within(c.j1, 0.32e-3),
        c.j2,
        within(c.j2, 2.83e-2),
        c.j,
        within(c.j, 2.85e-2)
    );
    Ok(())
}

// -------------------------------------------------------------------------------------------
// §7.1
