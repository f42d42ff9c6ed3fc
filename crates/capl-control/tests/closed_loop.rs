//! Closed-loop validation in capl-sim: a policy learnt from emulated human demonstrations on
//! flat tables (§7.1) runs with the force-based task on a curved panel, a sphere and planes.

use capl_constraint::{ConstraintModel, EstimationOptions, PlanarSurface, Samples};
use capl_control::{Controller, ControllerConfig, Mode, PrimaryTask};
use capl_kinematics::SerialChain;
use capl_kinematics::nalgebra::Vector3;
use capl_linalg::faer::Mat;
use capl_policy::{
    FitOptions, KappaBasis, LoadedPolicy, PlanarTaskFeatures, PlanarTaskPolicy, PlaneFrame,
};
use capl_sim::{
    CurvedPanel, FtSensor, HumanDemos71, KinematicRobot, Plane, SensorParams, Sphere, Sponge,
    SpongeParams, Surface, World,
};

fn lwr() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/kuka_lwr4plus.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "lwr_link_0", "wiping_tool_tip").unwrap()
}

/// A planar-task policy learnt from `count` emulated demonstrations (each table its own
/// learnt constraint).
fn learnt_policy(chain: &SerialChain, count: usize) -> (PlanarTaskPolicy, [f64; 7]) {
    let ds = HumanDemos71 {
        count,
        samples: 1200,
        ..HumanDemos71::default()
    }
    .generate(chain)
    .unwrap();
    let mats: Vec<(Mat<f64>, Mat<f64>)> = ds
        .demonstrations
        .iter()
        .map(|d| {
            let t = d.len();
            (
                Mat::from_fn(7, t, |i, k| d.q()[7 * k + i]),
                Mat::from_fn(7, t, |i, k| d.u()[7 * k + i]),
            )
        })
        .collect();
    let samples: Vec<Samples<'_>> = mats
        .iter()
        .map(|(q, u)| Samples::new(q.as_ref(), u.as_ref()).unwrap())
        .collect();
    let models: Vec<_> = samples
        .iter()
        .map(|s| {
            ConstraintModel::fit(
                PlanarSurface::without_task(chain.clone()),
                std::slice::from_ref(s),
                EstimationOptions::with_constraints(3),
            )
            .unwrap()
        })
        .collect();
    let refs: Vec<&_> = models.iter().collect();
    let features = PlanarTaskFeatures::new(
        chain.clone(),
        PlaneFrame::default(),
        KappaBasis::Cubic,
        &[0, 6],
    )
    .unwrap()
    .with_origin([0.45, 0.0, 0.35]);
    let start: [f64; 7] = std::array::from_fn(|i| ds.demonstrations[0].q()[i]);
    let policy = PlanarTaskPolicy::fit(
        features,
        &samples,
        &refs,
        FitOptions {
            ridge: 1e-9,
            ..FitOptions::default()
        },
    )
    .unwrap();
    (policy, start)
}

struct Run {
    force_rmse: f64,
    misalignment_rms_deg: f64,
    contact_fraction: f64,
    approach_s: f64,
    path: Vec<Vector3<f64>>,
    max_speed_ratio: f64,
    final_mode: Mode,
}

fn run(
    chain: &SerialChain,
    policy: &PlanarTaskPolicy,
    q0: &[f64; 7],
    surface: Box<dyn Surface>,
    seconds: f64,
) -> Run {
    let robot = KinematicRobot::new(chain.clone(), q0).unwrap();
    let mut world = World::new(
        robot,
        surface,
        Sponge::new(SpongeParams::default()).unwrap(),
        FtSensor::new(SensorParams::default(), 11).unwrap(),
    );
    let cfg = ControllerConfig::default();
    let mut ctl = Controller::new(
        chain.clone(),
        LoadedPolicy::PlanarTask(policy.clone()),
        PrimaryTask::Force,
        cfg,
    )
    .unwrap();
    let vmax: Vec<f64> = chain.limits().map(|l| l.velocity).collect();
    let steps = (seconds * 1000.0) as usize;
    let (mut sq_f, mut sq_a, mut n_wipe, mut n_contact) = (0.0, 0.0, 0usize, 0usize);
    let mut approach_s = f64::NAN;
    let mut path = Vec::new();
    let mut max_ratio = 0.0f64;
    for k in 0..steps {
        let q = world.robot().q().to_vec();
        let reading = *world.reading();
        let cmd = ctl.step(&q, &reading, 1e-3).unwrap();
        assert!(cmd.u.iter().all(|v| v.is_finite()));
        for j in 0..7 {
            max_ratio = max_ratio.max(cmd.u[j].abs() / vmax[j]);
        }
        let mode = cmd.mode;
        let u = cmd.u.clone();
        world.step(&u, 1e-3).unwrap();
        if mode == Mode::Wipe && approach_s.is_nan() {
            approach_s = k as f64 * 1e-3;
        }
        if !approach_s.is_nan() && k as f64 * 1e-3 > approach_s + 1.0 {
            // After the approach and a 1 s settling of the force loop.
            n_wipe += 1;
            let c = world.contact();
            if c.in_contact {
                n_contact += 1;
            }
            let f = -c.wrench_tool.force.z;
            sq_f += (f - cfg.f_c).powi(2);
            let d = world.robot().data();
            let sp = world.surface().closest(d.tool_position());
            let cosang = (-sp.normal).dot(&d.z_t()).clamp(-1.0, 1.0);
            sq_a += cosang.acos().to_degrees().powi(2);
            if k % 20 == 0 {
                path.push(*d.tool_position());
            }
        }
    }
    let nw = n_wipe.max(1) as f64;
    Run {
        force_rmse: (sq_f / nw).sqrt(),
        misalignment_rms_deg: (sq_a / nw).sqrt(),
        contact_fraction: n_contact as f64 / nw,
        approach_s,
        path,
        max_speed_ratio: max_ratio,
        final_mode: ctl.mode(),
    }
}

/// The panel's top 3 cm below the tool point at `q0`, facing it.
fn panel_below(chain: &SerialChain, q0: &[f64; 7]) -> CurvedPanel {
    let mut d = chain.data();
    chain.tool_features(q0, &mut d).unwrap();
    let p = *d.tool_position() + d.z_t() * 0.03;
    CurvedPanel::new(p.into(), (-d.z_t()).into(), [0.0, 1.0, 0.0], 0.35, 0.6).unwrap()
}

#[test]
fn learnt_policy_wipes_a_curved_panel_with_the_force_task() {
    let chain = lwr();
    let (policy, q0) = learnt_policy(&chain, 4);
    let r = run(
        &chain,
        &policy,
        &q0,
        Box::new(panel_below(&chain, &q0)),
        8.0,
    );
    eprintln!(
        "curved panel: approach {:.2} s, force RMSE {:.3} N, misalignment {:.3}°, contact {:.4}, max |u|/vmax {:.2}",
        r.approach_s, r.force_rmse, r.misalignment_rms_deg, r.contact_fraction, r.max_speed_ratio
    );
    assert!(
        r.approach_s.is_finite() && r.approach_s < 3.0,
        "approach {}",
        r.approach_s
    );
    assert!(r.force_rmse < 0.1 * 6.0, "force RMSE {} N", r.force_rmse);
    assert!(
        r.misalignment_rms_deg < 2.0,
        "misalignment {}°",
        r.misalignment_rms_deg
    );
    assert!(r.contact_fraction > 0.99, "contact {}", r.contact_fraction);
    assert_eq!(r.final_mode, Mode::Wipe);
    // The tool wipes: it moves around a loop of a few centimetres on the panel.
    let centre = r.path.iter().fold(Vector3::zeros(), |a, p| a + p) / r.path.len() as f64;
    let radii: Vec<f64> = r.path.iter().map(|p| (p - centre).norm()).collect();
    let mean_r = radii.iter().sum::<f64>() / radii.len() as f64;
    eprintln!("wiped loop: mean radius {:.4} m", mean_r);
    assert!(mean_r > 0.015 && mean_r < 0.08, "mean radius {mean_r}");
}

#[test]
fn learnt_policy_on_a_sphere_and_an_unseen_tilted_plane() {
    let chain = lwr();
    let (policy, q0) = learnt_policy(&chain, 4);
    let mut d = chain.data();
    chain.tool_features(&q0, &mut d).unwrap();
    let p = *d.tool_position() + d.z_t() * 0.03;
    let sphere = Sphere::new((p + d.z_t() * 0.4).into(), 0.4).unwrap();
    let tilt = (-d.z_t() + d.x_t() * 0.2).normalize();
    let plane = Plane::new(p.into(), tilt.into()).unwrap();
    for (name, s) in [
        ("sphere", Box::new(sphere) as Box<dyn Surface>),
        ("tilted plane", Box::new(plane)),
    ] {
        let r = run(&chain, &policy, &q0, s, 6.0);
        eprintln!(
            "{name}: force RMSE {:.3} N, misalignment {:.3}°, contact {:.4}",
            r.force_rmse, r.misalignment_rms_deg, r.contact_fraction
        );
        assert!(
            r.force_rmse < 0.1 * 6.0 && r.misalignment_rms_deg < 2.0 && r.contact_fraction > 0.99,
            "{name}"
        );
    }
}
