//! Contact physics, the sensor, the surfaces and the arm's limits.

use capl_kinematics::nalgebra::{Matrix3, Rotation3, Vector3};
use capl_kinematics::{SerialChain, Wrench};
use capl_sim::{
    CurvedPanel, Cylinder, FtSensor, KinematicRobot, Plane, RobotParams, STANDARD_GRAVITY,
    SensorParams, Servo, Sphere, Sponge, SpongeParams, Surface, World,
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

/// Joint 4's velocity over `steps` periods of 1 ms under a constant command `v` on joint 4.
fn response(params: RobotParams, v: f64, steps: usize) -> Vec<f64> {
    let mut robot = KinematicRobot::with_params(lwr(), &capl_sim::LWR_Q0, params).unwrap();
    let mut u = [0.0; 7];
    u[3] = v;
    (0..steps)
        .map(|_| {
            robot.step(&u, 1e-3).unwrap();
            robot.applied_velocity()[3]
        })
        .collect()
}

#[test]
fn servos_lag_delay_and_limit_the_command_as_configured() {
    let free = RobotParams {
        latency: 0.0,
        max_acceleration: f64::INFINITY,
        max_torque_rate: f64::INFINITY,
        ..RobotParams::default()
    };
    // A velocity servo: 63 % of a step after one time constant.
    for tau in [0.02, 0.1] {
        let r = response(
            RobotParams {
                servo: Servo::Velocity { time_constant: tau },
                ..free
            },
            0.1,
            400,
        );
        let k = (tau / 1e-3).round() as usize - 1;
        assert!(
            (r[k] / 0.1 - (1.0 - (-1.0f64).exp())).abs() < 0.02,
            "{tau}: {}",
            r[k]
        );
    }
    // A position servo follows a ramp `kv / kp` late: after settling, the velocity is the
    // command and the position trails the integrated command by v kv/kp.
    for (kp, kv) in [(2500.0, 100.0), (13333.0, 1333.0)] {
        let params = RobotParams {
            servo: Servo::Position { kp, kv },
            ..free
        };
        let mut robot = KinematicRobot::with_params(lwr(), &capl_sim::LWR_Q0, params).unwrap();
        let mut u = [0.0; 7];
        u[3] = 0.1;
        for _ in 0..1500 {
            robot.step(&u, 1e-3).unwrap();
        }
        let lag = capl_sim::LWR_Q0[3] + 0.1 * 1.5 - robot.q()[3];
        assert!(
            (lag - 0.1 * kv / kp).abs() < 0.05 * 0.1 * kv / kp,
            "{kp} {kv}: lag {lag}"
        );
        assert!((robot.applied_velocity()[3] - 0.1).abs() < 1e-3);
        assert!((params.bandwidth_hz() - kp / (std::f64::consts::TAU * kv)).abs() < 1e-12);
    }
    // Latency: nothing moves before the command arrives, then it acts.
    let late = RobotParams {
        servo: Servo::Ideal,
        latency: 0.005,
        ..free
    };
    let r = response(late, 0.1, 10);
    assert!(r[..5].iter().all(|v| *v == 0.0), "{r:?}");
    assert!(r[5..].iter().all(|v| *v == 0.1), "{r:?}");
    // Drive limits: a large step is taken at the acceleration limit, reported.
    let limited = RobotParams {
        servo: Servo::Velocity {
            time_constant: 1e-3,
        },
        max_acceleration: 5.0,
        ..free
    };
    let mut robot = KinematicRobot::with_params(lwr(), &capl_sim::LWR_Q0, limited).unwrap();
    let mut u = [0.0; 7];
    u[3] = 1.0;
    let mut last = 0.0;
    for k in 0..100 {
        let rep = robot.step(&u, 1e-3).unwrap().clone();
        let v = robot.applied_velocity()[3];
        assert!(
            (v - last).abs() <= 5.0 * 1e-3 + 1e-12,
            "step {k}: {v} after {last}"
        );
        if k < 50 {
            assert!(rep.acceleration.contains(&3), "step {k}: {rep:?}");
        }
        last = v;
    }
    assert!(robot.clamp_counts().acceleration >= 100);
    // Bad settings are refused, naming them.
    for bad in [
        RobotParams {
            servo: Servo::Position { kp: -1.0, kv: 1.0 },
            ..free
        },
        RobotParams {
            latency: 0.5,
            ..free
        },
        RobotParams {
            max_acceleration: f64::NAN,
            ..free
        },
    ] {
        assert!(KinematicRobot::with_params(lwr(), &capl_sim::LWR_Q0, bad).is_err());
    }
}

#[test]
fn the_sensor_reads_the_tools_weight_and_filters_when_asked() {
    let params = SensorParams {
        force_noise: 0.0,
        torque_noise: 0.0,
        tool_mass: 0.4,
        tool_com: 0.03,
        ..SensorParams::default()
    };
    let mut s = FtSensor::new(params, 1).unwrap();
    // Tool pointing down, no contact: the weight along +z_T, no moment (on the axis).
    let r = s.read_oriented(0.0, &Wrench::default(), &down());
    assert!((r.force.z - 0.4 * STANDARD_GRAVITY).abs() < 1e-12 && r.torque.norm() < 1e-12);
    // Tool horizontal (z_T along +x): the weight across the axis, a moment m g c.
    let side =
        *Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2).matrix();
    let r = s.read_oriented(1e-3, &Wrench::default(), &side);
    assert!((r.force.norm() - 0.4 * STANDARD_GRAVITY).abs() < 1e-12);
    assert!((r.torque.norm() - 0.4 * STANDARD_GRAVITY * 0.03).abs() < 1e-12);
    // `read` leaves the weight out.
    assert_eq!(s.read(2e-3, &Wrench::default()).force.norm(), 0.0);
    // A low-pass: a step of contact force rises over the filter's time constant.
    let mut f = FtSensor::new(
        SensorParams {
            lowpass_hz: 10.0,
            ..params
        },
        1,
    )
    .unwrap();
    let step = Wrench::new(Vector3::new(0.0, 0.0, -10.0), Vector3::zeros());
    f.read(0.0, &Wrench::default());
    let tau_steps = (1.0 / (std::f64::consts::TAU * 10.0) / 1e-3).round() as usize;
    let mut last = Wrench::default();
    for k in 1..=tau_steps {
        last = f.read(k as f64 * 1e-3, &step);
    }
    let share = last.force.z / -10.0;
    assert!((share - (1.0 - (-1.0f64).exp())).abs() < 0.03, "{share}");
    assert!(
        FtSensor::new(
            SensorParams {
                lowpass_hz: 0.0,
                ..params
            },
            1
        )
        .is_err()
    );
}

#[test]
fn a_pressed_sponges_friction_acts_at_the_surface() {
    let sponge = Sponge::new(SpongeParams::default()).unwrap();
    // 2 mm into the table, sliding along x: friction along -x at the surface, 2 mm towards
    // the flange from the tool point, so a moment about the tool point.
    let p = Vector3::new(0.3, 0.1, -0.002);
    let v = Vector3::new(0.05, 0.0, 0.0);
    let c = sponge.contact(&table(), &p, &down(), &v, &Vector3::zeros());
    let f = c.wrench_world.force;
    assert!(f.x < 0.0);
    let expected = Vector3::new(0.0, 0.0, 0.002).cross(&Vector3::new(f.x, 0.0, 0.0));
    assert!(
        (c.wrench_world.torque - expected).norm() < 1e-9,
        "{:?}",
        c.wrench_world.torque
    );
}
