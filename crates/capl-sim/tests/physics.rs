//! Contact physics, the sensor, the surfaces and the arm's limits.

use capl_kinematics::nalgebra::{Matrix3, Rotation3, Vector3};
use capl_kinematics::{SerialChain, Wrench};
use capl_sim::{
    CurvedPanel, Cylinder, FtSensor, KinematicRobot, Plane, SensorParams, Sphere, Sponge,
    SpongeParams, Surface, World,
};

/// The tool pointing straight down (z_T = -e_z) at height `h` above the table z = 0.
fn down() -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI).matrix()
}

fn table() -> Plane {
    Plane::new([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]).unwrap()
}

#[test]
fn force_equals_stiffness_times_penetration_at_rest() {
    let sponge = Sponge::new(SpongeParams::default()).unwrap();
    let k = sponge.params().stiffness;
    for depth in [0.001, 0.002, 0.004] {
        let p = Vector3::new(0.3, 0.1, -depth);
        let c = sponge.contact(&table(), &p, &down(), &Vector3::zeros(), &Vector3::zeros());
        assert!(c.in_contact);
        let f = c.wrench_world.force;
        assert!(
            (f.z - k * depth).abs() < 1e-9 * k,
            "f_z {} vs {}",
            f.z,
            k * depth
        );
        assert!(f.x.abs() < 1e-12 && f.y.abs() < 1e-12);
        // Flat and aligned: no misalignment torque.
        assert!(c.wrench_tool.torque.norm() < 1e-12);
        // In tool axes the surface pushes back along -z_T.
        assert!((c.wrench_tool.force.z + k * depth).abs() < 1e-9 * k);
    }
    // Lifted: zero wrench.
    let c = sponge.contact(
        &table(),
        &Vector3::new(0.0, 0.0, 0.01),
        &down(),
        &Vector3::zeros(),
        &Vector3::zeros(),
    );
    assert!(
        !c.in_contact && c.wrench_world.force.norm() == 0.0 && c.wrench_world.torque.norm() == 0.0
    );
}

#[test]
fn a_tilted_tool_gets_a_restoring_torque() {
    let sponge = Sponge::new(SpongeParams::default()).unwrap();
    for (axis, angle) in [
        (Vector3::x_axis(), 0.05),
        (Vector3::x_axis(), -0.05),
        (Vector3::y_axis(), 0.05),
        (Vector3::y_axis(), -0.05),
    ] {
        // Tilt the tool about its own axis by `angle`.
        let r = down() * Rotation3::from_axis_angle(&axis, angle).matrix();
        let c = sponge.contact(
            &table(),
            &Vector3::new(0.0, 0.0, -0.003),
            &r,
            &Vector3::zeros(),
            &Vector3::zeros(),
        );
        let m = c.wrench_tool.torque;
        // The torque about the tilt axis opposes the tilt (it turns the face back onto the
        // table): negative work for a positive tilt.
        let about = m.dot(&axis);
        assert!(
            about * angle < 0.0,
            "tilt {angle} about {axis:?}: torque {m:?}"
        );
        // And rotating the tool by that torque reduces the misalignment: a small rotation
        // along the torque brings z_T back towards -e_z.
        let back = r * Rotation3::from_axis_angle(&axis, about.signum() * 0.01).matrix();
        let z_err = |r: &Matrix3<f64>| (r.column(2) + Vector3::z()).norm();
        assert!(z_err(&back) < z_err(&r));
    }
}

#[test]
fn friction_opposes_sliding() {
    let prm = SpongeParams::default();
    let sponge = Sponge::new(prm).unwrap();
    let p = Vector3::new(0.0, 0.0, -0.002);
    for v in [Vector3::new(0.1, 0.0, 0.0), Vector3::new(-0.05, 0.08, 0.0)] {
        let c = sponge.contact(&table(), &p, &down(), &v, &Vector3::zeros());
        let f = c.wrench_world.force;
        let ft = Vector3::new(f.x, f.y, 0.0);
        assert!(ft.dot(&v) < 0.0, "friction {ft:?} vs velocity {v:?}");
        // Coulomb: |f_t| ≈ μ f_n when sliding well above the regularisation speed.
        let ratio = ft.norm() / f.z;
        assert!(
            (ratio - prm.friction).abs() < 0.01 * prm.friction,
            "μ = {ratio}"
        );
    }
    // Pressing faster adds damping force; pulling away never pulls the tool.
    let c = sponge.contact(
        &table(),
        &p,
        &down(),
        &Vector3::new(0.0, 0.0, 1.0),
        &Vector3::zeros(),
    );
    assert_eq!(c.wrench_world.force.norm(), 0.0);
}

#[test]
fn sensor_sits_d_s_behind_the_contact_and_is_seeded() {
    let params = SensorParams {
        force_noise: 0.0,
        torque_noise: 0.0,
        ..SensorParams::default()
    };
    let mut s = FtSensor::new(params, 1).unwrap();
    let contact = Wrench::new(Vector3::new(1.0, 0.5, -6.0), Vector3::new(0.01, -0.02, 0.0));
    let r = s.read(0.0, &contact);
    // Back at the contact point with the kinematics' transform.
    let back = r.sensor_to_contact(params.d_s);
    assert!(
        (back.force - contact.force).norm() < 1e-12
            && (back.torque - contact.torque).norm() < 1e-12
    );
    // A lateral force at the contact point is a torque at the sensor.
    assert!((r.torque - contact.torque).norm() > 0.01);
    // Noise is seeded; the rate holds readings between refreshes.
    let noisy = SensorParams {
        rate_hz: 100.0,
        ..SensorParams::default()
    };
    let (mut a, mut b) = (
        FtSensor::new(noisy, 9).unwrap(),
        FtSensor::new(noisy, 9).unwrap(),
    );
    let ra: Vec<_> = (0..30).map(|k| a.read(k as f64 * 1e-3, &contact)).collect();
    let rb: Vec<_> = (0..30).map(|k| b.read(k as f64 * 1e-3, &contact)).collect();
    assert_eq!(ra, rb);
    assert_eq!(ra[0], ra[9]);
    assert_ne!(ra[9], ra[10]);
    assert!(
        FtSensor::new(
            SensorParams {
                rate_hz: 0.0,
                ..params
            },
            0
        )
        .is_err()
    );
}

/// Closest points are on the surface, normals are unit and along the offset.
fn check_surface(s: &dyn Surface, probes: &[[f64; 3]]) {
    for p in probes {
        let p = Vector3::from(*p);
        let sp = s.closest(&p);
        assert!((sp.normal.norm() - 1.0).abs() < 1e-12, "{}", s.describe());
        let off = p - sp.point;
        assert!(
            (off.norm() - sp.distance.abs()).abs() < 1e-9,
            "{}: {off:?} vs {}",
            s.describe(),
            sp.distance
        );
        assert!(
            (off - sp.normal * sp.distance).norm() < 1e-7,
            "{}: offset not along the normal",
            s.describe()
        );
        // The closest point is itself on the surface.
        assert!(
            s.closest(&sp.point).distance.abs() < 1e-9,
            "{}",
            s.describe()
        );
    }
}

#[test]
fn surfaces_have_consistent_geometry() {
    let probes = [
        [0.5, 0.1, 0.42],
        [0.45, -0.05, 0.33],
        [0.4, 0.05, 0.36],
        [0.52, 0.02, 0.3],
    ];
    check_surface(
        &Plane::new([0.4, 0.0, 0.35], [0.2, -0.1, 1.0]).unwrap(),
        &probes,
    );
    check_surface(&Sphere::new([0.45, 0.0, 0.1], 0.25).unwrap(), &probes);
    check_surface(
        &Sphere::new([0.45, 0.0, 0.35], 0.3).unwrap().from_inside(),
        &probes,
    );
    check_surface(
        &Cylinder::new([0.45, 0.0, 0.1], [0.0, 1.0, 0.0], 0.25).unwrap(),
        &probes,
    );
    let panel = CurvedPanel::train_front([0.45, 0.0, 0.35]).unwrap();
    check_surface(&panel, &probes);
    // The panel's top is at its origin with normal +z; away from it, it bends down.
    let top = panel.closest(&Vector3::new(0.45, 0.0, 0.4));
    assert!(
        (top.point - Vector3::new(0.45, 0.0, 0.35)).norm() < 1e-12
            && (top.normal - Vector3::z()).norm() < 1e-12
    );
    let side = panel.closest(&Vector3::new(0.55, 0.0, 0.4));
    assert!(side.point.z < 0.35 && side.normal.x > 0.0);
    assert!(Plane::new([0.0; 3], [0.0; 3]).is_err());
    assert!(Sphere::new([0.0; 3], -1.0).is_err());
}

fn lwr() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/kuka_lwr4plus.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "lwr_link_0", "wiping_tool_tip").unwrap()
}

#[test]
fn the_arm_enforces_and_reports_its_limits() {
    let chain = lwr();
    let vmax: Vec<f64> = chain.limits().map(|l| l.velocity).collect();
    let upper: Vec<f64> = chain.limits().map(|l| l.upper).collect();
    let mut robot = KinematicRobot::new(chain.clone(), &capl_sim::LWR_Q0).unwrap();
    // Joint 1 commanded at twice its limit: clamped to it and reported.
    let mut u = [0.0; 7];
    u[0] = 2.0 * vmax[0];
    let rep = robot.step(&u, 1e-3).unwrap().clone();
    assert_eq!(rep.velocity, vec![0]);
    assert!((robot.q()[0] - vmax[0] * 1e-3).abs() < 1e-15);
    // Driving joint 2 into its upper limit: held there and reported.
    let mut q = capl_sim::LWR_Q0;
    q[1] = upper[1] - 1e-4;
    robot.reset(&q).unwrap();
    let mut u = [0.0; 7];
    u[1] = 1.0;
    let rep = robot.step(&u, 1e-3).unwrap().clone();
    assert_eq!(rep.position, vec![1]);
    assert_eq!(robot.q()[1], upper[1]);
    assert!(robot.clamp_counts().velocity >= 1 && robot.clamp_counts().position >= 1);
    // NaN commands do not move the arm.
    let before = robot.q().to_vec();
    assert!(robot.step(&[f64::NAN; 7], 1e-3).is_err());
    assert_eq!(robot.q(), &before[..]);
    // A start outside the limits is refused, naming the joint.
    q[1] = upper[1] + 0.1;
    let err = KinematicRobot::new(chain, &q).unwrap_err();
    assert!(err.to_string().contains("lwr_joint_2"), "{err}");
}

#[test]
fn the_world_presses_the_sponge_when_the_arm_moves_down() {
    let chain = lwr();
    let robot = KinematicRobot::new(chain, &capl_sim::LWR_Q0).unwrap();
    let p0 = *robot.data().tool_position();
    let z_t = robot.data().z_t();
    // A table 1 mm below the tool point, facing the tool.
    let surface = Plane::new((p0 + z_t * 0.001).into(), (-z_t).into()).unwrap();
    let mut world = World::new(
        robot,
        Box::new(surface),
        Sponge::new(SpongeParams::default()).unwrap(),
        FtSensor::new(SensorParams::default(), 5).unwrap(),
    );
    assert!(!world.contact().in_contact);
    // Move the tool 3 mm along its axis with the positional Jacobian's pseudo-inverse.
    for _ in 0..30 {
        let j = world.robot().data().jacobian().clone();
        let jp = capl_kinematics::nalgebra::DMatrix::from_fn(3, 7, |i, c| j[(i, c)]);
        let z = world.robot().data().z_t();
        let dq = jp.pseudo_inverse(1e-10).unwrap()
            * capl_kinematics::nalgebra::DVector::from_column_slice((z * 0.1).as_slice());
        world.step(dq.as_slice(), 1e-3).unwrap();
    }
    assert!(world.contact().in_contact);
    let pen = world.contact().max_penetration;
    assert!((pen - 0.002).abs() < 2e-4, "penetration {pen}");
    // The reading at the sensor, moved to the contact point, is the contact wrench + noise.
    let back = world
        .reading()
        .sensor_to_contact(world.sensor().params().d_s);
    assert!((back.force - world.contact().wrench_tool.force).norm() < 0.5);
}
