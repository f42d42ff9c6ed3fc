//! What a 3D viewer (Foxglove's 3D panel, RViz) draws beside a demonstration's samples, in
//! ROS 2 messages: the robot description, the transforms of every link and markers. The
//! crate knows no kinematics: a [`Scene`] supplied by the caller computes them, and the
//! dataset writer ([`crate::write_dataset_with_scene`]) stamps, names and writes them.
//!
//! # Topics
//!
//! * `/robot_description` (`std_msgs/msg/String`): the URDF, once, at the first stamp,
//!   offered as transient-local (what `ros2 bag play` and a late subscriber need).
//! * `/tf_static` (`tf2_msgs/msg/TFMessage`, transient-local): one message with the fixed
//!   transforms of every demonstration, at the first stamp.
//! * `/tf` (`tf2_msgs/msg/TFMessage`): one message per joint-state message, stamped as it,
//!   with the moving transforms at that sample.
//! * `/markers` (`visualization_msgs/msg/MarkerArray`): one message at the first stamp with
//!   what does not move (surfaces, paths, loops) of every demonstration; a viewer seeking in
//!   the file keeps the last message of each topic, so these stay on a topic of their own.
//! * `/markers/tool` (`visualization_msgs/msg/MarkerArray`): one message per sample with what
//!   moves with the tool (arrows of forces and normals), when the scene has any.
//!
//! A dataset of one demonstration uses the scene's frame names as they are, so a URDF viewer
//! draws the robot from `/robot_description` directly. With several demonstrations, which
//! overlap in time, every frame of demonstration `i` is prefixed `demo_{i:03}/` (and every
//! marker namespace too), and `/tf_static` places each prefixed root frame at the identity
//! of `world`: the demonstrations do not fight over one robot's frames.

use crate::demo::Demonstration;
use crate::ros2::{Marker, TransformStamped};

/// The robot description topic.
pub const ROBOT_DESCRIPTION_TOPIC: &str = "/robot_description";
/// The moving transforms' topic.
pub const TF_TOPIC: &str = "/tf";
/// The fixed transforms' topic.
pub const TF_STATIC_TOPIC: &str = "/tf_static";
/// The topic of what does not move.
pub const MARKERS_TOPIC: &str = "/markers";
/// The topic of what moves with the tool.
pub const TOOL_MARKERS_TOPIC: &str = "/markers/tool";
/// The topic of the per-sample status objects.
pub const STATUS_TOPIC: &str = "/capl/status";
/// The frame the roots of several demonstrations hang from.
pub const WORLD_FRAME: &str = "world";

/// The `offered_qos_profiles` of a latched topic as rosbag2 records it (reliable,
/// transient-local, keep last 1), so that `ros2 bag play` offers it to late subscribers.
pub const TRANSIENT_LOCAL_QOS: &str = "- history: 1\n  depth: 1\n  reliability: 1\n  \
durability: 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    \
sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    \
sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false\n";

/// The frame prefix of demonstration `index` among `count`: empty for a single one.
pub fn frame_prefix(index: usize, count: usize) -> String {
    if count > 1 {
        format!("demo_{index:03}/")
    } else {
        String::new()
    }
}

/// What a viewer draws beside the demonstrations of a dataset, computed by the caller. Frame
/// names are the scene's own (a URDF's link names); the writer sets every stamp, adds the
/// prefixes of [`frame_prefix`] and writes the messages. Errors are messages naming what
/// failed; the writer adds the file and the sample.
pub trait Scene {
    /// The URDF text for `/robot_description`, if any.
    fn robot_description(&self) -> Option<&str>;

    /// The root frame of the transforms (what several demonstrations hang from `world` by).
    fn root_frame(&self) -> &str;

    /// Before demonstration `demo`'s samples: its fixed transforms and what does not move.
    ///
    /// # Errors
    /// A message naming what could not be computed.
    fn start(
        &mut self,
        demo: usize,
        d: &Demonstration,
        tf_static: &mut Vec<TransformStamped>,
        markers: &mut Vec<Marker>,
    ) -> Result<(), String>;

    /// At sample `t` of demonstration `demo`: the moving transforms, and the markers that move
    /// with the tool. Both vectors arrive empty.
    ///
    /// # Errors
    /// A message naming what could not be computed.
    fn sample(
        &mut self,
        demo: usize,
        d: &Demonstration,
        t: usize,
        tf: &mut Vec<TransformStamped>,
        tool_markers: &mut Vec<Marker>,
    ) -> Result<(), String>;

    /// At sample `t` of demonstration `demo`: a JSON object for [`STATUS_TOPIC`], or `None`
    /// (the default) for nothing.
    fn status(&mut self, demo: usize, t: usize) -> Option<serde_json::Value> {
        let _ = (demo, t);
        None
    }
}
