//! Datasets written with their scene: read back by MCAP alone, the transforms of `/tf` and
//! `/tf_static` compose to capl-kinematics' FK at every joint-state message, every
//! demonstration's frames are its own, the markers are there, and the samples read back as
//! they were written.

use std::collections::HashMap;

use capl::dataset::ros2::{self, JointState, MarkerArray, StringMsg, TfMessage};
use capl::dataset::{
    Dataset, Demonstration, VelocitySource, read_dataset, write_dataset_with_scene,
};
use capl::kinematics::nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use capl::pipeline::robots;
use capl::scene::RobotScene;
use capl::sim::HumanDemos71;

/// Every message of `path`, by topic, in log-time order.
fn messages(path: &std::path::Path) -> HashMap<String, Vec<(u64, Vec<u8>)>> {
    let bytes = std::fs::read(path).unwrap();
    let mut by_topic: HashMap<String, Vec<(u64, Vec<u8>)>> = HashMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        by_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.into_owned()));
    }
    by_topic
}

fn pose(t: &ros2::Transform) -> Isometry3<f64> {
    let r = t.rotation;
    Isometry3::from_parts(
        Translation3::new(t.translation.x, t.translation.y, t.translation.z),
        UnitQuaternion::from_quaternion(Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}

/// Writes `ds` with the LWR 4+'s scene and checks every `/tf` message against FK: returns the
/// number of messages checked.
fn check_transforms(ds: &Dataset, name: &str) -> usize {
    let robot = robots::lwr4().unwrap();
    let dir = capl_test_support::scratch_dir(name);
    let path = dir.join("scene.mcap");
    let mut scene = RobotScene::for_dataset(&robot.urdf, &robot.chain, ds).unwrap();
    write_dataset_with_scene(&path, ds, &mut scene).unwrap();
    assert_eq!(
        &read_dataset(&path).unwrap(),
        ds,
        "the samples read back as written"
    );

    let msgs = messages(&path);
    let description: StringMsg = ros2::decode(&msgs["/robot_description"][0].1).unwrap();
    assert_eq!(description.data, robot.urdf);
    let statics: TfMessage = ros2::decode(&msgs["/tf_static"][0].1).unwrap();
    let mut by_child: HashMap<String, (String, Isometry3<f64>)> = statics
        .transforms
        .iter()
        .map(|x| {
            (
                x.child_frame_id.clone(),
                (x.header.frame_id.clone(), pose(&x.transform)),
            )
        })
        .collect();
    let count = ds.demonstrations.len();
    let prefix = |i: usize| {
        if count > 1 {
            format!("demo_{i:03}/")
        } else {
            String::new()
        }
    };
    if count > 1 {
        for i in 0..count {
            assert_eq!(by_child[&format!("{}lwr_link_0", prefix(i))].0, "world");
        }
    }
    let mut data = robot.chain.data();
    let mut checked = 0;
    for (i, d) in ds.demonstrations.iter().enumerate() {
        let joints = &msgs[&format!("/capl/demo_{i:03}/joint_states")];
        let p = prefix(i);
        let tfs: Vec<TfMessage> = msgs["/tf"]
            .iter()
            .map(|(_, b)| ros2::decode::<TfMessage>(b).unwrap())
            .filter(|m| m.transforms[0].child_frame_id.starts_with(&p))
            .collect();
        assert_eq!(
            tfs.len(),
            d.len(),
            "one /tf message per joint-state message"
        );
        for ((t, tf), (log_time, js)) in tfs.iter().enumerate().zip(joints) {
            let js: JointState = ros2::decode(js).unwrap();
            assert_eq!(tf.transforms.len(), 7, "every moving link");
            for x in &tf.transforms {
                assert_eq!(
                    x.header.stamp, js.header.stamp,
                    "stamped as its joint state"
                );
                assert_eq!(x.header.stamp.to_ns(), Some(*log_time));
                by_child.insert(
                    x.child_frame_id.clone(),
                    (x.header.frame_id.clone(), pose(&x.transform)),
                );
            }
            let mut composed = Isometry3::identity();
            let mut link = format!("{p}wiping_tool_tip");
            while link != format!("{p}lwr_link_0") {
                let (parent, x) = &by_child[&link];
                composed = x * composed;
                link = parent.clone();
            }
            let n = d.dof();
            robot
                .chain
                .forward_kinematics(&d.q()[t * n..(t + 1) * n], &mut data)
                .unwrap();
            let fk = data.tool_pose();
            let dp = (composed.translation.vector - fk.translation.vector).norm();
            let dr = composed.rotation.angle_to(&fk.rotation);
            assert!(
                dp < 1e-9 && dr < 1e-9,
                "demo {i} sample {t}: {dp} m, {dr} rad from FK"
            );
            checked += 1;
        }
    }
    let markers: MarkerArray = ros2::decode(&msgs["/markers"][0].1).unwrap();
    for i in 0..count {
        let path = markers
            .markers
            .iter()
            .find(|m| m.ns == format!("{}tool path", prefix(i)))
            .expect("each demonstration's tool path");
        assert_eq!(path.header.frame_id, format!("{}lwr_link_0", prefix(i)));
        assert_eq!(path.points.len(), ds.demonstrations[i].len());
        assert!(
            markers
                .markers
                .iter()
                .any(|m| m.ns.starts_with(&format!("{}surface: ", prefix(i)))),
            "the annotated table of demonstration {i}"
        );
    }
    if ds.demonstrations.iter().all(|d| d.wrench().is_some()) {
        let tool = &msgs["/markers/tool"];
        assert_eq!(
            tool.len(),
            ds.demonstrations
                .iter()
                .map(Demonstration::len)
                .sum::<usize>()
        );
        let m: MarkerArray = ros2::decode(&tool[0].1).unwrap();
        assert!(
            m.markers[0]
                .header
                .frame_id
                .ends_with("wiping_tool_ft_sensor")
        );
    }
    checked
}

#[test]
fn transforms_compose_to_forward_kinematics_for_one_and_several_demonstrations() {
    let robot = robots::lwr4().unwrap();
    for seed in [3u64, 0x5ce7e] {
        let mut ds = HumanDemos71 {
            seed,
            count: 3,
            samples: 150,
            ..HumanDemos71::default()
        }
        .generate(&robot.chain)
        .unwrap();
        assert_eq!(check_transforms(&ds, &format!("scene-{seed}-3")), 450);
        ds.demonstrations.truncate(1);
        assert_eq!(check_transforms(&ds, &format!("scene-{seed}-1")), 150);
    }
}

#[test]
fn a_demonstration_without_the_chains_joints_is_an_error_naming_it() {
    let robot = robots::lwr4().unwrap();
    let d = Demonstration::new(
        "stage",
        vec!["a".into(), "b".into()],
        vec![0, 1_000_000],
        vec![0.0; 4],
        vec![0.0; 4],
        VelocitySource::Commanded,
    )
    .unwrap();
    let ds = Dataset {
        metadata: capl::dataset::DatasetMetadata::new("stage"),
        demonstrations: vec![d],
    };
    let e = RobotScene::for_dataset(&robot.urdf, &robot.chain, &ds)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no joint 'lwr_joint_1'"), "{e}");
    let mut scene = RobotScene::new(&robot.urdf, &robot.chain).unwrap();
    let path = capl_test_support::scratch_dir("scene-error").join("x.mcap");
    let e = write_dataset_with_scene(&path, &ds, &mut scene)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("demonstration 0") && e.contains("lwr_joint_1"),
        "{e}"
    );
    assert!(!path.exists(), "nothing written");
}
