//! Forward kinematics and Jacobians: known poses, finite differences, random chains against a
//! naive homogeneous-matrix reference, and every bad-URDF case.

use std::f64::consts::PI;

use capl_kinematics::nalgebra::{
    Isometry3, Matrix3, Matrix4, Translation3, Unit, UnitQuaternion, Vector3,
};
use capl_kinematics::{
    Joint, JointKind, JointLimits, KinematicsError, Matrix6xN, SerialChain, Wrench,
};
use proptest::prelude::*;

fn robot_path(file: &str) -> String {
    format!(
        "{}/../../datasets/robots/{file}",
        env!("CARGO_MANIFEST_DIR")
    )
}

fn iiwa(tip: &str) -> SerialChain {
    SerialChain::from_urdf_file(robot_path("kuka_iiwa7_r800.urdf"), "iiwa_link_0", tip).unwrap()
}

fn lwr(tip: &str) -> SerialChain {
    SerialChain::from_urdf_file(robot_path("kuka_lwr4plus.urdf"), "lwr_link_0", tip).unwrap()
}

#[test]
fn known_poses_at_zero() {
    for (chain, height) in [
        (iiwa("iiwa_link_ee"), 1.266),
        (lwr("lwr_link_ee"), 1.1785),
        (iiwa("wiping_tool_tip"), 1.266 + 0.095),
        (lwr("wiping_tool_tip"), 1.1785 + 0.095),
    ] {
        let mut d = chain.data();
        chain.forward_kinematics(&[0.0; 7], &mut d).unwrap();
        let p = d.tool_position();
        assert!((p.z - height).abs() < 1e-12, "{}: {p}", chain.robot_name());
        assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12);
        // Tool z axis points straight up at q = 0.
        assert!((d.z_t() - Vector3::z()).norm() < 1e-12);
    }
}

#[test]
fn limits_are_exposed() {
    let c = iiwa("iiwa_link_ee");
    let l: Vec<_> = c.limits().copied().collect();
    assert_eq!(l.len(), 7);
    assert!((l[0].upper - 170f64.to_radians()).abs() < 1e-9);
    assert!((l[1].lower + 120f64.to_radians()).abs() < 1e-9);
    assert!((l[6].upper - 175f64.to_radians()).abs() < 1e-9);
    assert!((l[3].velocity - 130f64.to_radians()).abs() < 1e-9);
    assert!((l[5].effort - 40.0).abs() < 1e-12);
    let c = lwr("lwr_link_ee");
    let l: Vec<_> = c.limits().copied().collect();
    assert!((l[4].velocity - 204f64.to_radians()).abs() < 1e-9);
    assert_eq!(c.joint_names().collect::<Vec<_>>()[1], "lwr_joint_2");
    // The folded origin of joint 2 of the LWR is 0.2005 m above joint 1.
    assert!((c.joints()[1].origin().translation.vector.z - 0.2005).abs() < 1e-12);
    assert_eq!(*c.joints()[1].axis(), -Vector3::y_axis());
}

/// The iiwa URDF reproduces KUKA's standard DH table (d, α, a = 0) at random configurations:
/// same tool position, and the same flange axis.
#[test]
fn iiwa_urdf_matches_published_dh() {
    let d = [0.34, 0.0, 0.40, 0.0, 0.40, 0.0, 0.126];
    let alpha = [
        -PI / 2.0,
        PI / 2.0,
        PI / 2.0,
        -PI / 2.0,
        -PI / 2.0,
        PI / 2.0,
        0.0,
    ];
    let chain = iiwa("iiwa_link_ee");
    let mut data = chain.data();
    let mut seed = 1u64;
    for _ in 0..50 {
        let q: Vec<f64> = (0..7).map(|_| 2.0 * lcg(&mut seed)).collect();
        let mut t = Matrix4::identity();
        for i in 0..7 {
            let (s, c) = q[i].sin_cos();
            let (sa, ca) = alpha[i].sin_cos();
            #[rustfmt::skip]
            let a = Matrix4::new(
                c, -s * ca, s * sa, 0.0,
                s, c * ca, -c * sa, 0.0,
                0.0, sa, ca, d[i],
                0.0, 0.0, 0.0, 1.0,
            );
            t *= a;
        }
        chain.forward_kinematics(&q, &mut data).unwrap();
        let p = Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)]);
        assert!(
            (p - data.tool_position()).norm() < 1e-12,
            "{p} vs {}",
            data.tool_position()
        );
        let z = Vector3::new(t[(0, 2)], t[(1, 2)], t[(2, 2)]);
        assert!((z - data.z_t()).norm() < 1e-12);
    }
}

fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// Rotation vector of `R` (the log map), accurate for the tiny rotations of finite
/// differences: `θ a = θ / sin θ · vee((R - Rᵀ) / 2)` (an `acos` of the trace would lose half
/// the digits near the identity).
fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5;
    let s = v.norm();
    if s < 1e-300 {
        return v;
    }
    let theta = s.atan2(0.5 * (r.trace() - 1.0));
    v * (theta / s)
}

/// Central finite differences of FK: `6 x n` geometric and `9 x n` tool Jacobians.
fn finite_difference(chain: &SerialChain, q: &[f64]) -> (Matrix6xN, capl_kinematics::Matrix9xN) {
    let n = chain.dof();
    let h = 1e-6;
    let mut j6 = Matrix6xN::zeros(n);
    let mut j9 = capl_kinematics::Matrix9xN::zeros(n);
    let mut dp = chain.data();
    let mut dm = chain.data();
    for i in 0..n {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[i] += h;
        qm[i] -= h;
        chain.forward_kinematics(&qp, &mut dp).unwrap();
        chain.forward_kinematics(&qm, &mut dm).unwrap();
        let v = (dp.tool_position() - dm.tool_position()) / (2.0 * h);
        let w = log_so3(&(dp.tool_rotation() * dm.tool_rotation().transpose())) / (2.0 * h);
        let dx = (dp.x_t() - dm.x_t()) / (2.0 * h);
        let dy = (dp.y_t() - dm.y_t()) / (2.0 * h);
        for k in 0..3 {
            j6[(k, i)] = v[k];
            j6[(3 + k, i)] = w[k];
            j9[(k, i)] = v[k];
            j9[(3 + k, i)] = dx[k];
            j9[(6 + k, i)] = dy[k];
        }
    }
    (j6, j9)
}

fn check_against_fd(chain: &SerialChain, q: &[f64]) -> Result<(), TestCaseError> {
    let mut d = chain.data();
    chain.tool_features(q, &mut d).unwrap();
    let (j6, j9) = finite_difference(chain, q);
    let e6 = (d.jacobian() - &j6).amax();
    let e9 = (d.tool_jacobian() - &j9).amax();
    prop_assert!(e6 < 1e-7, "geometric Jacobian vs FD: {e6}");
    prop_assert!(e9 < 1e-7, "J_T vs FD: {e9}");
    // J_T's rotational rows are -[x_T]ₓ J_ω and -[y_T]ₓ J_ω.
    let jw = d.jacobian().fixed_rows::<3>(3).into_owned();
    let xs = -d.x_t().cross_matrix() * &jw;
    let ys = -d.y_t().cross_matrix() * &jw;
    prop_assert!((d.tool_jacobian().fixed_rows::<3>(3) - xs).amax() < 1e-12);
    prop_assert!((d.tool_jacobian().fixed_rows::<3>(6) - ys).amax() < 1e-12);
    // Φ_b = [p_T; x_T; y_T; 1].
    let phi = d.phi_b();
    prop_assert!((phi.fixed_rows::<3>(0) - d.tool_position()).amax() == 0.0);
    prop_assert!((phi.fixed_rows::<3>(3) - d.x_t()).amax() == 0.0);
    prop_assert!((phi.fixed_rows::<3>(6) - d.y_t()).amax() == 0.0);
    prop_assert!(phi[9] == 1.0);
    // jacobian() alone gives the same geometric Jacobian.
    let mut d2 = chain.data();
    chain.jacobian(q, &mut d2).unwrap();
    prop_assert!((d2.jacobian() - d.jacobian()).amax() == 0.0);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn robot_jacobians_match_finite_differences(q in prop::collection::vec(-2.5f64..2.5, 7), which in 0usize..4) {
        let chain = match which {
            0 => iiwa("iiwa_link_ee"),
            1 => iiwa("wiping_tool_tip"),
            2 => lwr("lwr_link_ee"),
            _ => lwr("wiping_tool_tip"),
        };
        check_against_fd(&chain, &q)?;
    }
}

/// One random joint: (kind 0..3, origin xyz, rpy, axis).
type RandomJoint = (u8, [f64; 3], [f64; 3], [f64; 3]);

fn random_joint() -> impl Strategy<Value = RandomJoint> {
    (
        0u8..4,
        prop::array::uniform3(-0.5f64..0.5),
        prop::array::uniform3(-PI..PI),
        prop_oneof![
            // Coordinate axes (exact axis frames: signed permutations), scaled.
            (0usize..3, prop::sample::select(vec![-2.0, -1.0, 1.0, 0.5])).prop_map(|(k, v)| {
                let mut a = [0.0; 3];
                a[k] = v;
                a
            }),
            prop::array::uniform3(-1.0f64..1.0).prop_filter("non-zero axis", |a| {
                (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt() > 0.1
            }),
        ],
    )
}

/// A URDF with the given joints (kind 3 = fixed) and a fixed tip.
fn urdf_for(joints: &[RandomJoint]) -> String {
    let mut s = String::from("<robot name=\"random\">\n<link name=\"l0\"/>\n");
    for (i, (kind, xyz, rpy, axis)) in joints.iter().enumerate() {
        let t = ["revolute", "continuous", "prismatic", "fixed"][*kind as usize];
        s += &format!(
            "<link name=\"l{c}\"/>\n<joint name=\"j{c}\" type=\"{t}\"><parent link=\"l{i}\"/><child link=\"l{c}\"/>\
             <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/><axis xyz=\"{} {} {}\"/>\
             <limit lower=\"-3\" upper=\"3\" velocity=\"2\" effort=\"10\"/></joint>\n",
            xyz[0],
            xyz[1],
            xyz[2],
            rpy[0],
            rpy[1],
            rpy[2],
            axis[0],
            axis[1],
            axis[2],
            c = i + 1
        );
    }
    s + "</robot>\n"
}

/// Naive reference: product of 4x4 homogeneous matrices, joint by joint, URDF semantics.
/// Returns the tip pose and the pose of every movable joint's child link.
fn naive_fk(joints: &[RandomJoint], q: &[f64]) -> (Matrix4<f64>, Vec<Matrix4<f64>>) {
    let mut t = Matrix4::identity();
    let mut links = Vec::new();
    let mut k = 0;
    for (kind, xyz, rpy, axis) in joints {
        let origin = Isometry3::from_parts(
            Translation3::new(xyz[0], xyz[1], xyz[2]),
            UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        );
        t *= origin.to_homogeneous();
        let a = Unit::new_normalize(Vector3::new(axis[0], axis[1], axis[2]));
        let motion = match kind {
            0 | 1 => UnitQuaternion::from_axis_angle(&a, q[k]).to_homogeneous(),
            2 => Translation3::from(a.into_inner() * q[k]).to_homogeneous(),
            _ => Matrix4::identity(),
        };
        t *= motion;
        if *kind != 3 {
            k += 1;
            links.push(t);
        }
    }
    (t, links)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Random chains (revolute, continuous, prismatic and fixed joints with random origins, rpy
    /// and non-unit axes, up to 16 movable joints) against the naive reference and against
    /// finite differences.
    #[test]
    fn random_chains(
        joints in prop::collection::vec(random_joint(), 1..20),
        qs in prop::collection::vec(-3.0f64..3.0, 20),
        tool in (prop::array::uniform3(-0.2f64..0.2), prop::array::uniform3(-PI..PI)),
    ) {
        let n = joints.iter().filter(|j| j.0 != 3).count();
        prop_assume!((1..=16).contains(&n));
        let urdf = urdf_for(&joints);
        let tip = format!("l{}", joints.len());
        let tool = Isometry3::from_parts(
            Translation3::new(tool.0[0], tool.0[1], tool.0[2]),
            UnitQuaternion::from_euler_angles(tool.1[0], tool.1[1], tool.1[2]),
        );
        let chain = SerialChain::from_urdf_str(&urdf, "l0", &tip).unwrap().with_tool(tool).unwrap();
        prop_assert_eq!(chain.dof(), n);
        let q = &qs[..n];
        let mut d = chain.data();
        chain.forward_kinematics(q, &mut d).unwrap();
        let (tip_pose, links) = naive_fk(&joints, q);
        let reference = tip_pose * tool.to_homogeneous();
        let got = d.tool_pose().to_homogeneous();
        prop_assert!((got - reference).amax() < 1e-9, "{}", (got - reference).amax());
        for (i, link) in links.iter().enumerate() {
            let got = d.link_pose(i).unwrap().to_homogeneous();
            prop_assert!((got - link).amax() < 1e-9, "link {}: {}", i, (got - link).amax());
        }
        check_against_fd(&chain, q)?;
    }
}

#[test]
fn frame_jacobian_of_elbow_matches_finite_differences() {
    let chain = iiwa("iiwa_link_ee");
    let q = [0.3, -0.7, 0.2, 1.4, -0.5, 0.9, 0.1];
    let mut d = chain.data();
    chain.forward_kinematics(&q, &mut d).unwrap();
    let offset = Vector3::new(0.01, -0.02, 0.05);
    let mut j = Matrix6xN::zeros(7);
    chain.frame_jacobian(&d, 3, &offset, &mut j).unwrap();
    let point = |q: &[f64]| {
        let mut d = chain.data();
        chain.forward_kinematics(q, &mut d).unwrap();
        d.link_pose(3).unwrap() * nalgebra_point(offset)
    };
    let h = 1e-6;
    for i in 0..7 {
        let (mut qp, mut qm) = (q, q);
        qp[i] += h;
        qm[i] -= h;
        let v = (point(&qp) - point(&qm)) / (2.0 * h);
        for k in 0..3 {
            assert!((j[(k, i)] - v[k]).abs() < 1e-7, "col {i}");
        }
        if i > 3 {
            assert!(j.column(i).amax() == 0.0);
        }
    }
    assert!(matches!(
        chain.frame_jacobian(&d, 7, &offset, &mut j),
        Err(KinematicsError::LinkIndex { index: 7, dof: 7 })
    ));
}

fn nalgebra_point(v: Vector3<f64>) -> capl_kinematics::nalgebra::Point3<f64> {
    v.into()
}

#[test]
fn chain_in_code_and_tool() {
    // A planar 2R arm built without URDF.
    let j = |name: &str, x: f64| {
        Joint::new(
            name,
            JointKind::Revolute,
            Isometry3::translation(x, 0.0, 0.0),
            Vector3::z_axis(),
            JointLimits::UNBOUNDED,
        )
    };
    let chain = SerialChain::from_joints(
        "2r",
        "base",
        "tip",
        vec![j("a", 0.0), j("b", 1.0)],
        Isometry3::translation(1.0, 0.0, 0.0),
    )
    .unwrap();
    let mut d = chain.data();
    chain.jacobian(&[PI / 2.0, 0.0], &mut d).unwrap();
    assert!((d.tool_position() - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-12);
    assert!((d.jacobian()[(0, 0)] + 2.0).abs() < 1e-12);
    assert!(matches!(
        SerialChain::from_joints("x", "a", "b", vec![], Isometry3::identity()),
        Err(KinematicsError::NoMovableJoints { .. })
    ));
}

const GOOD: &str = r#"<robot name="r">
  <link name="base"/><link name="a"/><link name="b"/><link name="side"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 2"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
  <joint name="j2" type="JTYPE"><parent link="a"/><child link="b"/><axis xyz="AXIS"/>
    <origin xyz="0 0 ORIGIN"/>MIMIC<limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
  <joint name="j3" type="fixed"><parent link="base"/><child link="side"/></joint>
</robot>"#;

fn variant(jtype: &str, axis: &str, origin: &str, mimic: &str) -> String {
    GOOD.replace("JTYPE", jtype)
        .replace("AXIS", axis)
        .replace("ORIGIN", origin)
        .replace("MIMIC", mimic)
}

#[test]
fn bad_urdfs_return_their_errors() {
    let ok = variant("continuous", "0 1 0", "0.5", "");
    let chain = SerialChain::from_urdf_str(&ok, "base", "b").unwrap();
    // Non-unit axes are normalised, continuous joints are unbounded.
    assert_eq!(*chain.joints()[0].axis(), Vector3::z_axis());
    assert_eq!(chain.joints()[1].limits().upper, f64::INFINITY);
    let err =
        |s: &str, base: &str, tip: &str| SerialChain::from_urdf_str(s, base, tip).unwrap_err();

    let e = err(&ok, "base", "nope");
    assert!(matches!(&e, KinematicsError::LinkNotFound { link, .. } if link == "nope"));
    assert!(e.to_string().contains("nope") && e.to_string().contains("base"));
    let e = err(&ok, "b", "base");
    assert!(matches!(&e, KinematicsError::TipNotBelowBase { .. }), "{e}");
    let e = err(&ok, "side", "b");
    assert!(matches!(&e, KinematicsError::TipNotBelowBase { root, .. } if root == "base"));
    for (t, kind) in [("floating", "floating"), ("planar", "planar")] {
        let e = err(&variant(t, "0 1 0", "0.5", ""), "base", "b");
        assert!(
            matches!(&e, KinematicsError::UnsupportedJoint { joint, kind: k } if joint == "j2" && *k == kind),
            "{e}"
        );
    }
    let e = err(
        &variant("revolute", "0 1 0", "0.5", r#"<mimic joint="j1"/>"#),
        "base",
        "b",
    );
    assert!(
        matches!(&e, KinematicsError::MimicJoint { joint, mimicked } if joint == "j2" && mimicked == "j1")
    );
    let e = err(&variant("revolute", "0 0 0", "0.5", ""), "base", "b");
    assert!(matches!(&e, KinematicsError::ZeroAxis { joint, .. } if joint == "j2"));
    let e = err(&variant("revolute", "0 1 0", "nan", ""), "base", "b");
    assert!(
        matches!(&e, KinematicsError::NonFiniteUrdf { joint, .. } if joint == "j2"),
        "{e}"
    );
    let e = err(&ok, "a", "a");
    assert!(matches!(&e, KinematicsError::NoMovableJoints { .. }));
    let e = err("<robot name=\"x\"><link", "a", "b");
    assert!(matches!(&e, KinematicsError::UrdfParse { .. }));
    let e = SerialChain::from_urdf_file("/nonexistent/robot.urdf", "a", "b").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/robot.urdf"));
}

#[test]
fn bad_joint_vectors() {
    let chain = iiwa("iiwa_link_ee");
    let mut d = chain.data();
    let e = chain.forward_kinematics(&[0.0; 6], &mut d).unwrap_err();
    assert!(matches!(
        e,
        KinematicsError::DofMismatch {
            expected: 7,
            found: 6,
            ..
        }
    ));
    let mut q = [0.0; 7];
    q[4] = f64::NAN;
    let e = chain.tool_features(&q, &mut d).unwrap_err();
    assert!(
        matches!(&e, KinematicsError::NonFiniteJoint { index: 4, joint, .. } if joint == "iiwa_joint_5")
    );
    let other = lwr("lwr_link_ee");
    let mut wrong =
        SerialChain::from_urdf_str(&variant("revolute", "0 1 0", "0.5", ""), "base", "b")
            .unwrap()
            .data();
    assert!(other.jacobian(&[0.0; 7], &mut wrong).is_err());
    let mut c = iiwa("iiwa_link_ee");
    assert!(matches!(
        c.set_tool(Isometry3::translation(f64::NAN, 0.0, 0.0)),
        Err(KinematicsError::NonFiniteTool)
    ));
}

#[test]
fn wrench_transforms() {
    // A lateral force at the contact point, d_S below the sensor along z: the sensor reads a
    // moment r × f, which the transform to the contact point removes.
    let d_s = 0.06;
    let f = Vector3::new(2.0, -1.0, -10.0);
    let r = Vector3::new(0.0, 0.0, d_s);
    let at_sensor = Wrench::new(f, r.cross(&f));
    let at_contact = at_sensor.sensor_to_contact(d_s);
    assert!(at_contact.torque.norm() < 1e-15);
    assert_eq!(at_contact.force, f);
    // Frame change preserves power with the correspondingly transformed twist.
    let pose = Isometry3::from_parts(
        Translation3::new(0.1, -0.3, 0.2),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
    );
    let w = Wrench::from_array([1.0, 2.0, 3.0, -0.5, 0.4, 0.1]);
    let wb = w.in_frame(&pose);
    // A twist (v at A's origin, ω) in A; at B's origin: v_B = v_A + ω × p, then rotate.
    let (v, om) = (Vector3::new(0.2, 0.1, -0.4), Vector3::new(0.5, -0.3, 0.2));
    let p = pose.translation.vector;
    let rinv = pose.rotation.inverse();
    let (vb, omb) = (rinv * (v + om.cross(&p)), rinv * om);
    let power_a = w.force.dot(&v) + w.torque.dot(&om);
    let power_b = wb.force.dot(&vb) + wb.torque.dot(&omb);
    assert!((power_a - power_b).abs() < 1e-12);
    assert_eq!(Wrench::from_array(w.to_array()), w);
    assert!(!Wrench::from_array([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]).is_finite());
}
