//! ROS 2 messages as serde structs in `.msg` field order, their `ros2msg` schema texts (as
//! rosbag2 writes them), and CDR encoding through the `cdr` crate.

use cdr_encoding::CdrDeserializer;
use serde::de::{self, DeserializeSeed, Deserializer, SeqAccess, Visitor};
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

/// The CDR encapsulation header ROS 2 puts before every payload: plain CDR, little-endian.
pub const CDR_LE_HEADER: [u8; 4] = [0, 1, 0, 0];

/// CDR-encodes `msg` with the little-endian encapsulation header (`00 01 00 00`), as ROS 2
/// publishes it.
///
/// # Errors
/// The encoder's message (only for values serde cannot express in CDR).
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, String> {
    let body =
        cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg).map_err(|e| e.to_string())?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&CDR_LE_HEADER);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Decodes a CDR payload, little- or big-endian according to its encapsulation header. The
/// decoder works on the payload slice: every length is checked against the bytes present
/// before anything is read or allocated.
///
/// # Errors
/// A message for a short payload, an unsupported encapsulation (parameter lists, XCDR2) or a
/// malformed body.
pub fn decode<T: for<'de> Deserialize<'de>>(payload: &[u8]) -> Result<T, String> {
    decode_seed(payload, std::marker::PhantomData::<T>)
}

fn decode_seed<'de, S: DeserializeSeed<'de>>(
    payload: &'de [u8],
    seed: S,
) -> Result<S::Value, String> {
    let (header, body) = payload.split_first_chunk::<4>().ok_or_else(|| {
        format!(
            "{} bytes: shorter than the CDR encapsulation header",
            payload.len()
        )
    })?;
    let result = match (header[0], header[1]) {
        (0, 1) => seed.deserialize(&mut CdrDeserializer::<byteorder::LittleEndian>::new(body)),
        (0, 0) => seed.deserialize(&mut CdrDeserializer::<byteorder::BigEndian>::new(body)),
        (a, b) => {
            return Err(format!(
                "encapsulation {a:02x} {b:02x} is not plain CDR (00 00 or 00 01)"
            ));
        }
    };
    result.map_err(|e| e.to_string())
}

/// Reusable decoding target for `sensor_msgs/msg/JointState`: the import's fast path. Joint
/// names are compared with the previous message's in place (allocating only when they change)
/// and the arrays are decoded into reused buffers, so a steady stream allocates nothing per
/// message. Decoding goes through serde (`DeserializeSeed`) and the same CDR decoder as
/// [`decode`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointStateBuffers {
    /// Header stamp of the last message.
    pub stamp: Time,
    /// Joint names of the last message.
    pub names: Vec<String>,
    /// Whether the last message's names differ from the message before it.
    pub names_changed: bool,
    /// Positions of the last message.
    pub position: Vec<f64>,
    /// Velocities of the last message (may be empty).
    pub velocity: Vec<f64>,
    /// Number of efforts in the last message (their values are not kept).
    pub effort_len: usize,
}

impl JointStateBuffers {
    /// Decodes one JointState payload into the buffers.
    ///
    /// # Errors
    /// As [`decode`]; the buffers' contents are then unspecified (but valid).
    pub fn decode(&mut self, payload: &[u8]) -> Result<(), String> {
        self.names_changed = false;
        let mut n_names = 0usize;
        decode_seed(
            payload,
            JointStateSeed {
                buf: self,
                n_names: &mut n_names,
            },
        )?;
        if n_names != self.names.len() {
            self.names.truncate(n_names);
            self.names_changed = true;
        }
        Ok(())
    }
}

struct JointStateSeed<'b> {
    buf: &'b mut JointStateBuffers,
    n_names: &'b mut usize,
}

impl<'de> DeserializeSeed<'de> for JointStateSeed<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_struct(
            "JointState",
            &["header", "name", "position", "velocity", "effort"],
            self,
        )
    }
}

impl<'de> Visitor<'de> for JointStateSeed<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a sensor_msgs/msg/JointState")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let missing = |what| de::Error::custom(format!("JointState ends before {what}"));
        let (stamp, ()) = seq
            .next_element_seed(HeaderSeed)?
            .ok_or_else(|| missing("header"))?;
        self.buf.stamp = stamp;
        let names = NamesSeed {
            names: &mut self.buf.names,
            changed: &mut self.buf.names_changed,
            count: self.n_names,
        };
        seq.next_element_seed(names)?
            .ok_or_else(|| missing("name"))?;
        for (what, dst) in [
            ("position", &mut self.buf.position),
            ("velocity", &mut self.buf.velocity),
        ] {
            dst.clear();
            seq.next_element_seed(F64s(dst))?
                .ok_or_else(|| missing(what))?;
        }
        let mut effort = Vec::new();
        seq.next_element_seed(F64s(&mut effort))?
            .ok_or_else(|| missing("effort"))?;
        self.buf.effort_len = effort.len();
        Ok(())
    }
}

/// `std_msgs/Header` keeping the stamp and skipping the frame id without allocating.
struct HeaderSeed;

impl<'de> DeserializeSeed<'de> for HeaderSeed {
    type Value = (Time, ());
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_struct("Header", &["stamp", "frame_id"], self)
    }
}

impl<'de> Visitor<'de> for HeaderSeed {
    type Value = (Time, ());
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a std_msgs/msg/Header")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let stamp: Time = seq
            .next_element()?
            .ok_or_else(|| de::Error::custom("Header ends before stamp"))?;
        seq.next_element_seed(SkipStr)?
            .ok_or_else(|| de::Error::custom("Header ends before frame_id"))?;
        Ok((stamp, ()))
    }
}

/// A string read and dropped without allocating.
struct SkipStr;

impl<'de> DeserializeSeed<'de> for SkipStr {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_str(self)
    }
}

impl Visitor<'_> for SkipStr {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a string")
    }
    fn visit_str<E: de::Error>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
}

/// `string[] name`, compared in place with the previous names.
struct NamesSeed<'b> {
    names: &'b mut Vec<String>,
    changed: &'b mut bool,
    count: &'b mut usize,
}

impl<'de> DeserializeSeed<'de> for NamesSeed<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for NamesSeed<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a sequence of joint names")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let mut k = 0;
        loop {
            let slot = NameSlot {
                names: &mut *self.names,
                index: k,
                changed: &mut *self.changed,
            };
            if seq.next_element_seed(slot)?.is_none() {
                break;
            }
            k += 1;
        }
        *self.count = k;
        Ok(())
    }
}

struct NameSlot<'b> {
    names: &'b mut Vec<String>,
    index: usize,
    changed: &'b mut bool,
}

impl<'de> DeserializeSeed<'de> for NameSlot<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_str(self)
    }
}

impl Visitor<'_> for NameSlot<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a joint name")
    }
    fn visit_str<E: de::Error>(self, s: &str) -> Result<(), E> {
        match self.names.get_mut(self.index) {
            Some(old) if old == s => {}
            Some(old) => {
                s.clone_into(old);
                *self.changed = true;
            }
            None => {
                self.names.push(s.to_owned());
                *self.changed = true;
            }
        }
        Ok(())
    }
}

/// `float64[]` appended to a reused buffer.
struct F64s<'b>(&'b mut Vec<f64>);

impl<'de> DeserializeSeed<'de> for F64s<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for F64s<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a sequence of float64")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while let Some(v) = seq.next_element::<f64>()? {
            self.0.push(v);
        }
        Ok(())
    }
}
