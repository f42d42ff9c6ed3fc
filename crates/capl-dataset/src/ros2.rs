//! ROS 2 messages as serde structs in `.msg` field order, their `ros2msg` schema texts (as
//! rosbag2 writes them), and CDR encoding through the `cdr` crate.

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, `0..1e9`.
    pub nanosec: u32,
}

impl Time {
    /// Nanoseconds since the epoch; `None` for negative times.
    pub fn to_ns(self) -> Option<u64> {
        u64::try_from(self.sec)
            .ok()
            .map(|s| s * 1_000_000_000 + u64::from(self.nanosec))
    }

    /// From nanoseconds since the epoch (saturating at `i32::MAX` seconds, year 2038).
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// `true` for the zero stamp (a publisher that never set it).
    pub fn is_zero(self) -> bool {
        self.sec == 0 && self.nanosec == 0
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Stamp.
    pub stamp: Time,
    /// Frame id.
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Velocities (rad/s or m/s); may be empty.
    pub velocity: Vec<f64>,
    /// Efforts; may be empty.
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Wrench`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wrench {
    /// Force (N).
    pub force: Vector3,
    /// Torque (N m).
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct WrenchStamped {
    /// Header.
    pub header: Header,
    /// Wrench.
    pub wrench: Wrench,
}

/// Schema name of JointState.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
/// Schema name of WrenchStamped.
pub const WRENCH_STAMPED: &str = "geometry_msgs/msg/WrenchStamped";

const SEP: &str =
    "================================================================================";

const HEADER_MSG: &str = "# Standard metadata for higher-level stamped data types.\n\
builtin_interfaces/Time stamp\n\
string frame_id\n";

const TIME_MSG: &str = "int32 sec\nuint32 nanosec\n";

/// The `ros2msg` schema text of `sensor_msgs/msg/JointState` with its dependencies, as rosbag2
/// writes it (dependencies after lines of 80 `=`, named without `/msg/`).
pub fn joint_state_schema() -> String {
    format!(
        "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\n\
         float64[] effort\n\n{SEP}\nMSG: std_msgs/Header\n{HEADER_MSG}\n{SEP}\n\
         MSG: builtin_interfaces/Time\n{TIME_MSG}"
    )
}

/// The `ros2msg` schema text of `geometry_msgs/msg/WrenchStamped` with its dependencies.
pub fn wrench_stamped_schema() -> String {
    format!(
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n\n{SEP}\nMSG: std_msgs/Header\n\
         {HEADER_MSG}\n{SEP}\nMSG: builtin_interfaces/Time\n{TIME_MSG}\n{SEP}\n\
         MSG: geometry_msgs/Wrench\nVector3  force\nVector3  torque\n\n{SEP}\n\
         MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
    )
}

/// CDR-encodes `msg` with the little-endian encapsulation header (`00 01 00 00`), as ROS 2
/// publishes it.
///
/// # Errors
/// The encoder's message (only for values serde cannot express in CDR).
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, String> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).map_err(|e| e.to_string())
}

/// Decodes a CDR payload (either endianness, from its encapsulation header). The size limit is
/// the payload length, so a corrupt sequence length cannot make the decoder allocate more than
/// the message holds.
///
/// # Errors
/// The decoder's message for a malformed payload.
pub fn decode<T: for<'de> Deserialize<'de>>(payload: &[u8]) -> Result<T, String> {
    cdr::deserialize_from::<_, T, _>(payload, cdr::Bounded(payload.len() as u64))
        .map_err(|e| e.to_string())
}
