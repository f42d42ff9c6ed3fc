//! The URDF tree's joint transforms, composed from a chain's base to its tip, are the chain's
//! forward kinematics; a tree binds a recording's joint order by name and draws what it lacks.

use std::collections::HashMap;

use capl_kinematics::nalgebra::Isometry3;
use capl_kinematics::{LinkTree, SerialChain};
use proptest::prelude::*;

fn robot(file: &str) -> String {
    std::fs::read_to_string(
        capl_test_support::workspace_root()
            .join("datasets/robots")
            .join(file),
    )
    .unwrap()
}

/// (URDF file, base, tip) of every shipped chain.
const CHAINS: [(&str, &str, &str); 5] = [
    ("kuka_lwr4plus.urdf", "lwr_link_0", "wiping_tool_tip"),
    ("kuka_iiwa7_r800.urdf", "iiwa_link_0", "wiping_tool_tip"),
    ("kuka_iiwa7_r800.urdf", "iiwa_link_2", "iiwa_link_ee"),
    ("ur5_like.urdf", "base_link", "wiping_tool_tip"),
    ("tracker_xyz.urdf", "world", "fingertip"),
];

/// The pose of `tip` in `base` composed from one transform per link (`child -> (parent, pose)`).
fn compose(
    by_child: &HashMap<String, (String, Isometry3<f64>)>,
    base: &str,
    tip: &str,
) -> Isometry3<f64> {
    let mut pose = Isometry3::identity();
    let mut link = tip.to_owned();
    while link != base {
        let (parent, p) = &by_child[&link];
        pose = p * pose;
        link = parent.clone();
    }
    pose
}

fn tree_pose(
    tree: &LinkTree,
    names: &[String],
    q: &[f64],
    base: &str,
    tip: &str,
) -> Isometry3<f64> {
    let binding = tree.bind(names);
    let mut by_child = HashMap::new();
    tree.for_each_fixed(&binding, |x| {
        by_child.insert(x.child.to_owned(), (x.parent.to_owned(), x.pose));
    });
    tree.for_each_moving(&binding, q, |x| {
        assert!(
            by_child
                .insert(x.child.to_owned(), (x.parent.to_owned(), x.pose))
                .is_none()
        );
    })
    .unwrap();
    compose(&by_child, base, tip)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn composed_transforms_are_the_chains_forward_kinematics(
        which in 0..CHAINS.len(),
        raw in prop::collection::vec(-3.0f64..3.0, 7),
        reversed in any::<bool>(),
    ) {
        let (file, base, tip) = CHAINS[which];
        let urdf = robot(file);
        let chain = SerialChain::from_urdf_str(&urdf, base, tip).unwrap();
        let tree = LinkTree::from_urdf_str(&urdf).unwrap();
        let q: Vec<f64> = chain
            .limits()
            .zip(&raw)
            .map(|(l, v)| if l.lower.is_finite() { v.clamp(l.lower, l.upper) } else { *v })
            .collect();
        // A recording's joint order need not be the chain's.
        let mut names: Vec<String> = chain.joint_names().map(str::to_owned).collect();
        let mut values = q.clone();
        if reversed {
            names.reverse();
            values.reverse();
        }
        let composed = tree_pose(&tree, &names, &values, base, tip);
        let mut data = chain.data();
        chain.forward_kinematics(&q, &mut data).unwrap();
        let fk = data.tool_pose();
        let dp = (composed.translation.vector - fk.translation.vector).norm();
        let dr = composed.rotation.angle_to(&fk.rotation);
        prop_assert!(dp < 1e-9 && dr < 1e-9, "{file} {base}->{tip}: {dp} m, {dr} rad apart");
    }
}

#[test]
fn joints_the_recording_lacks_are_drawn_at_zero_and_named() {
    let urdf = robot("kuka_lwr4plus.urdf");
    let tree = LinkTree::from_urdf_str(&urdf).unwrap();
    assert_eq!(tree.root(), "lwr_link_0");
    let names = ["lwr_joint_1", "lwr_joint_2", "not_a_joint"];
    let binding = tree.bind(&names);
    assert_eq!(binding.missing.len(), 5);
    assert!(binding.missing.iter().any(|m| m == "lwr_joint_7"));
    let mut moving = 0;
    tree.for_each_moving(&binding, &[0.1, 0.2, 9.0], |_| moving += 1)
        .unwrap();
    let mut fixed = 0;
    tree.for_each_fixed(&binding, |_| fixed += 1);
    assert_eq!((moving, fixed), (2, 8));
    // Too short, and non-finite, joint vectors are errors, not panics.
    assert!(tree.for_each_moving(&binding, &[0.1], |_| {}).is_err());
    assert!(
        tree.for_each_moving(&binding, &[0.1, f64::NAN, 0.0], |_| {})
            .is_err()
    );
}

#[test]
fn mimic_joints_follow_and_broken_trees_are_refused() {
    let urdf = r#"<robot name="g">
      <link name="a"/><link name="b"/><link name="c"/>
      <joint name="j" type="prismatic"><parent link="a"/><child link="b"/>
        <axis xyz="1 0 0"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>
      <joint name="m" type="prismatic"><parent link="a"/><child link="c"/>
        <axis xyz="0 1 0"/><limit lower="0" upper="1" effort="1" velocity="1"/>
        <mimic joint="j" multiplier="2" offset="0.5"/></joint>
    </robot>"#;
    let tree = LinkTree::from_urdf_str(urdf).unwrap();
    let binding = tree.bind(&["j"]);
    assert!(binding.missing.is_empty());
    let mut c = None;
    tree.for_each_moving(&binding, &[0.25], |x| {
        if x.child == "c" {
            c = Some(x.pose.translation.vector);
        }
    })
    .unwrap();
    assert!((c.unwrap().y - 1.0).abs() < 1e-15);

    let two_roots = r#"<robot name="g"><link name="a"/><link name="b"/></robot>"#;
    let e = LinkTree::from_urdf_str(two_roots).unwrap_err().to_string();
    assert!(e.contains("2 root links"), "{e}");
    let unknown_link = r#"<robot name="g"><link name="a"/>
      <joint name="j" type="fixed"><parent link="a"/><child link="z"/></joint></robot>"#;
    assert!(LinkTree::from_urdf_str(unknown_link).is_err());
    let unknown_mimic = urdf.replace(r#"joint="j" multiplier"#, r#"joint="q" multiplier"#);
    let e = LinkTree::from_urdf_str(&unknown_mimic)
        .unwrap_err()
        .to_string();
    assert!(e.contains("mimics 'q'"), "{e}");
}
