//! Position-dependent constraints (`LearnConfig::constraint_local_models`, the CLI's
//! `--constraint-local-models`) on curved surfaces whose normal changes along the path: the
//! learnt normal field, read back from the written model file, against the surface's true
//! normals at every demonstrated sample. Traced by a fingertip tracker (a prismatic chain: the
//! normal is seen only through the velocities) on capl-sim's curved panel and two spheres, and
//! by both KUKAs (capl-sim's §7.1 demonstrator following the surface: the tool's orientation
//! follows the normal too). On several seeds; compared with one constraint per demonstration,
//! the paper's flat-table model.

use capl::constraint::ConstraintModel;
use capl::kinematics::SerialChain;
use capl::kinematics::nalgebra::Vector3;
use capl::pipeline::{self, DemoMats, LearnConfig, TaskKind};
use capl::policy::{AnyRegressor, LearnedPolicy, RobotInfo};
use capl::sim::{CurvedPanel, FingertipTracker, Sphere, Surface};

fn angle_deg(a: [f64; 3], b: Vector3<f64>) -> f64 {
    let a = Vector3::from(a);
    (a.dot(&b).abs() / (a.norm() * b.norm()))
        .min(1.0)
        .acos()
        .to_degrees()
}

/// Mean angle between the model file's normal field and `surface`'s normals at the tool
/// positions of `demo`.
fn mean_error(
    model: &ConstraintModel<AnyRegressor>,
    chain: &SerialChain,
    demo: &DemoMats<'_>,
    surface: &dyn Surface,
) -> f64 {
    let (n, t) = (demo.q().nrows(), demo.q().ncols());
    let mut data = chain.data();
    let mut sum = 0.0;
    for k in 0..t {
        let q: Vec<f64> = (0..n).map(|i| demo.q()[(i, k)]).collect();
        chain.forward_kinematics(&q, &mut data).unwrap();
        let truth = surface.closest(data.tool_position()).normal;
        let learnt = pipeline::surface_normal(model, &q).expect("a surface constraint");
        sum += angle_deg(learnt, truth);
    }
    sum / t as f64
}

/// Learns with `k` constraint fields (0: one constraint), writes and reloads the model file,
/// and returns its constraint.
fn learnt(
    info: &RobotInfo,
    chain: &SerialChain,
    demo: &DemoMats<'_>,
    k: usize,
    tag: &str,
) -> ConstraintModel<AnyRegressor> {
    let cfg = LearnConfig {
        task: TaskKind::PlanarSurface,
        constraint_local_models: k,
        ..LearnConfig::default()
    };
    let learned = pipeline::learn(info, chain, std::slice::from_ref(demo), &cfg).unwrap();
    let dir = std::env::temp_dir().join(format!("capl-curved-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{tag}-{k}.json"));
    learned.model.save(&path).unwrap();
    let back = LearnedPolicy::load(&path).unwrap();
    assert_eq!(back.constraint.fields.is_some(), k > 0);
    back.constraint_model(chain).unwrap()
}

fn tracker() -> (SerialChain, RobotInfo) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../datasets/robots/tracker_xyz.urdf"
    );
    let chain = SerialChain::from_urdf_file(path, "world", "fingertip").unwrap();
    let info = RobotInfo::from_chain(&chain, path).unwrap();
    (chain, info)
}

#[test]
fn a_tracker_on_curved_surfaces() {
    let (chain, info) = tracker();
    let c = [0.1, 0.0, 0.2];
    let surfaces: Vec<(&str, Box<dyn Surface>, f64)> = vec![
        ("panel", Box::new(CurvedPanel::train_front(c).unwrap()), 4.5),
        (
            "sphere r=0.65",
            Box::new(Sphere::new([c[0], c[1], c[2] - 0.65], 0.65).unwrap()),
            4.5,
        ),
        (
            "sphere r=0.3",
            Box::new(Sphere::new([c[0], c[1], c[2] - 0.3], 0.3).unwrap()),
            6.0,
        ),
    ];
    for (name, surface, bound) in &surfaces {
        let bound = *bound;
        for seed in [1u64, 2, 3] {
            // The tracker's glitches are what the import removes; here the clean recording.
            let ds = FingertipTracker {
                seed,
                mirror_stretches: 0,
                spikes: 0,
                dropouts: 0,
                ..FingertipTracker::new(SurfaceRef(surface.as_ref()), c, [0.0, 0.0, 1.0])
            }
            .generate()
            .unwrap();
            let demo = DemoMats::of(&ds.demonstrations[0]).unwrap();
            let [one, local] = [0, 9].map(|k| {
                let m = learnt(&info, &chain, &demo, k, "tracker");
                mean_error(&m, &chain, &demo, surface.as_ref())
            });
            println!(
                "tracker, {name}, seed {seed}: one constraint {one:.2}°, 9 fields {local:.2}°"
            );
            // The tracker sees the normal only through velocities that a loose hand (2 mm off
            // the surface) perturbs: 9 fields are what its data support (16 are noisier).
            assert!(local < one, "{name} seed {seed}: {local:.2}° vs {one:.2}°");
            assert!(
                local < bound,
                "{name} seed {seed}: {local:.2}° (bound {bound}°)"
            );
        }
    }
}

/// A borrowed surface for the generator.
#[derive(Debug, Clone, Copy)]
struct SurfaceRef<'a>(&'a dyn Surface);

impl Surface for SurfaceRef<'_> {
    fn closest(&self, p: &Vector3<f64>) -> capl::sim::SurfacePoint {
        self.0.closest(p)
    }
    fn describe(&self) -> String {
        self.0.describe()
    }
}

#[test]
fn an_arm_following_curved_surfaces() {
    use std::f64::consts::FRAC_PI_2;
    for (robot, start_pose, height) in [
        (
            pipeline::robots::iiwa7().unwrap(),
            [0.0, 0.0, 0.0, -FRAC_PI_2, 0.0, FRAC_PI_2, 0.0],
            0.43,
        ),
        (pipeline::robots::lwr4().unwrap(), capl::sim::LWR_Q0, 0.45),
    ] {
        let c = [0.45, 0.0, height];
        for (name, which) in [("panel", 0), ("sphere r=0.65", 1), ("sphere r=0.3", 2)] {
            let surface: Box<dyn Surface> = match which {
                0 => Box::new(CurvedPanel::train_front(c).unwrap()),
                1 => Box::new(Sphere::new([c[0], c[1], c[2] - 0.65], 0.65).unwrap()),
                _ => Box::new(Sphere::new([c[0], c[1], c[2] - 0.3], 0.3).unwrap()),
            };
            for seed in [1u64, 2] {
                let ds = capl::sim::HumanDemos71 {
                    seed,
                    count: 1,
                    start_pose,
                    centre_height: height,
                    ..capl::sim::HumanDemos71::default()
                }
                .generate_on(&robot.chain, surface.as_ref())
                .unwrap();
                let demo = DemoMats::of(&ds.demonstrations[0]).unwrap();
                let [one, local] = [0, 16].map(|k| {
                    let m = learnt(&robot.info, &robot.chain, &demo, k, "arm");
                    mean_error(&m, &robot.chain, &demo, surface.as_ref())
                });
                println!(
                    "{}, {name}, seed {seed}: one constraint {one:.2}°, 16 fields {local:.2}°",
                    robot.info.name
                );
                assert!(local < one, "{name} seed {seed}: {local:.2}° vs {one:.2}°");
                assert!(local < 3.0, "{name} seed {seed}: {local:.2}°");
            }
        }
    }
}
