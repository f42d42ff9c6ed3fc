//! ROS 2 messages as serde structs in `.msg` field order, their `ros2msg` schema texts (as
//! rosbag2 writes them), and CDR encoding through the `cdr-encoding` crate; JointState, read
//! by the million, also has a reader of its own ([`JointStateBuffers`]).

use cdr_encoding::CdrDeserializer;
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

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// `geometry_msgs/msg/Quaternion` (`w` last, as in the message).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Header (the parent frame).
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's pose in the parent frame.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `geometry_msgs/msg/Pose` (positions as `Vector3`: `geometry_msgs/Point` has the same fields).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `std_msgs/msg/ColorRGBA`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ColorRgba {
    /// Red, 0..1.
    pub r: f32,
    /// Green, 0..1.
    pub g: f32,
    /// Blue, 0..1.
    pub b: f32,
    /// Opacity, 0..1.
    pub a: f32,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

/// `sensor_msgs/msg/CompressedImage` (a marker's texture; capl leaves it empty).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Header.
    pub header: Header,
    /// Image format.
    pub format: String,
    /// Image bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UvCoordinate {
    /// u.
    pub u: f32,
    /// v.
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MeshFile {
    /// File name.
    pub filename: String,
    /// File bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker` as ROS 2 Humble and later define it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Marker {
    /// Header: the frame the pose and points are in.
    pub header: Header,
    /// Namespace; with `id` it names the marker.
    pub ns: String,
    /// Id within the namespace: a marker with the same `ns` and `id` replaces this one.
    pub id: i32,
    /// Shape: one of the `marker::*` constants.
    #[serde(rename = "type")]
    pub kind: i32,
    /// `marker::ADD` or `marker::DELETE`.
    pub action: i32,
    /// Pose of the shape in the header's frame.
    pub pose: Pose,
    /// Size (per shape: arrow shaft and head diameters, line width, ...).
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRgba,
    /// How long the marker lasts (zero: until replaced or deleted).
    pub lifetime: Duration,
    /// Whether the marker moves with its frame after it was published.
    pub frame_locked: bool,
    /// Points of lines, triangle lists and point arrows.
    pub points: Vec<Vector3>,
    /// Per-point colours (may be empty).
    pub colors: Vec<ColorRgba>,
    /// Texture resource (empty).
    pub texture_resource: String,
    /// Texture (empty).
    pub texture: CompressedImage,
    /// Texture coordinates (empty).
    pub uv_coordinates: Vec<UvCoordinate>,
    /// Text of a text marker.
    pub text: String,
    /// Mesh resource (empty).
    pub mesh_resource: String,
    /// Mesh file (empty).
    pub mesh_file: MeshFile,
    /// Whether a mesh uses its own materials.
    pub mesh_use_embedded_materials: bool,
}

/// `visualization_msgs/msg/Marker`'s shape and action constants.
pub mod marker {
    /// An arrow: from `points[0]` to `points[1]` when two points are given.
    pub const ARROW: i32 = 0;
    /// A box.
    pub const CUBE: i32 = 1;
    /// An ellipsoid.
    pub const SPHERE: i32 = 2;
    /// A cylinder along z.
    pub const CYLINDER: i32 = 3;
    /// A polyline through `points`.
    pub const LINE_STRIP: i32 = 4;
    /// Segments between consecutive pairs of `points`.
    pub const LINE_LIST: i32 = 5;
    /// Triangles from consecutive triples of `points`.
    pub const TRIANGLE_LIST: i32 = 11;
    /// Text facing the viewer.
    pub const TEXT_VIEW_FACING: i32 = 9;
    /// Adds or replaces.
    pub const ADD: i32 = 0;
    /// Deletes the marker of this `ns` and `id`.
    pub const DELETE: i32 = 2;
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MarkerArray {
    /// The markers.
    pub markers: Vec<Marker>,
}

/// Schema name of String.
pub const STRING: &str = "std_msgs/msg/String";
/// Schema name of TFMessage.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// Schema name of MarkerArray.
pub const MARKER_ARRAY: &str = "visualization_msgs/msg/MarkerArray";

/// The `ros2msg` schema text of `std_msgs/msg/String`.
pub fn string_schema() -> String {
    "string data\n".into()
}

const VECTOR3_MSG: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION_MSG: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";

/// The `ros2msg` schema text of `tf2_msgs/msg/TFMessage` with its dependencies.
pub fn tf_message_schema() -> String {
    format!(
        "geometry_msgs/TransformStamped[] transforms\n\n{SEP}\n\
         MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n\
         Transform transform\n\n{SEP}\nMSG: std_msgs/Header\n{HEADER_MSG}\n{SEP}\n\
         MSG: builtin_interfaces/Time\n{TIME_MSG}\n{SEP}\nMSG: geometry_msgs/Transform\n\
         Vector3 translation\nQuaternion rotation\n\n{SEP}\nMSG: geometry_msgs/Vector3\n\
         {VECTOR3_MSG}\n{SEP}\nMSG: geometry_msgs/Quaternion\n{QUATERNION_MSG}"
    )
}

/// The `ros2msg` schema text of `visualization_msgs/msg/MarkerArray` with its dependencies
/// (the Marker of ROS 2 Humble and later).
pub fn marker_array_schema() -> String {
    format!(
        "Marker[] markers\n\n{SEP}\nMSG: visualization_msgs/Marker\n\
         int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n\
         int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n\
         int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n\
         int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
         std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n\
         geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n\
         builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n\
         std_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\n\
         UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nMeshFile mesh_file\n\
         bool mesh_use_embedded_materials\n\n\
         {SEP}\nMSG: std_msgs/Header\n{HEADER_MSG}\n{SEP}\nMSG: builtin_interfaces/Time\n{TIME_MSG}\n\
         {SEP}\nMSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n\n\
         {SEP}\nMSG: geometry_msgs/Point\n{VECTOR3_MSG}\n{SEP}\nMSG: geometry_msgs/Quaternion\n\
         {QUATERNION_MSG}\n{SEP}\nMSG: geometry_msgs/Vector3\n{VECTOR3_MSG}\n\
         {SEP}\nMSG: std_msgs/ColorRGBA\nfloat32 r\nfloat32 g\nfloat32 b\nfloat32 a\n\n\
         {SEP}\nMSG: builtin_interfaces/Duration\nint32 sec\nuint32 nanosec\n\n\
         {SEP}\nMSG: sensor_msgs/CompressedImage\nstd_msgs/Header header\nstring format\n\
         uint8[] data\n\n{SEP}\nMSG: visualization_msgs/UVCoordinate\nfloat32 u\nfloat32 v\n\n\
         {SEP}\nMSG: visualization_msgs/MeshFile\nstring filename\nuint8[] data\n"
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

/// The byte order a payload's encapsulation header names (`true`: big-endian) and the body
/// after it; only plain CDR is accepted.
fn encapsulation(payload: &[u8]) -> Result<(bool, &[u8]), String> {
    let (header, body) = payload.split_first_chunk::<4>().ok_or_else(|| {
        format!(
            "{} bytes: shorter than the CDR encapsulation header",
            payload.len()
        )
    })?;
    match (header[0], header[1]) {
        (0, 1) => Ok((false, body)),
        (0, 0) => Ok((true, body)),
        (a, b) => Err(format!(
            "encapsulation {a:02x} {b:02x} is not plain CDR (00 00 or 00 01)"
        )),
    }
}

/// Decodes a CDR payload, little- or big-endian according to its encapsulation header. The
/// decoder works on the payload slice: every length is checked against the bytes present
/// before anything is read or allocated.
///
/// # Errors
/// A message for a short payload, an unsupported encapsulation (parameter lists, XCDR2) or a
/// malformed body.
pub fn decode<T: for<'de> Deserialize<'de>>(payload: &[u8]) -> Result<T, String> {
    let (big_endian, body) = encapsulation(payload)?;
    let result = if big_endian {
        T::deserialize(&mut CdrDeserializer::<byteorder::BigEndian>::new(body))
    } else {
        T::deserialize(&mut CdrDeserializer::<byteorder::LittleEndian>::new(body))
    };
    result.map_err(|e| e.to_string())
}

/// Reusable decoding target for `sensor_msgs/msg/JointState`: the import's fast path. Joint
/// names are compared byte for byte with the previous message's in place (validated as UTF-8
/// and copied only when they change) and the arrays are decoded into reused buffers, so a
/// steady stream allocates nothing per message. The payload is read by a CDR reader written
/// for this one message type; it accepts and refuses what [`decode`] does (both byte orders,
/// every length checked against the bytes present, trailing bytes ignored).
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
    /// The encoded name sequence of the last message (count, strings, padding): a message
    /// that repeats it byte for byte repeats the names.
    names_cdr: Vec<u8>,
}

impl JointStateBuffers {
    /// Decodes one JointState payload into the buffers.
    ///
    /// # Errors
    /// As [`decode`]; the buffers' contents are then unspecified (but valid).
    pub fn decode(&mut self, payload: &[u8]) -> Result<(), String> {
        self.names_changed = false;
        let (big_endian, body) = encapsulation(payload)?;
        let mut r = CdrReader {
            body,
            at: 0,
            big_endian,
        };
        let sec = r.u32()?;
        let nanosec = r.u32()?;
        self.stamp = Time {
            sec: i32::from_ne_bytes(sec.to_ne_bytes()),
            nanosec,
        };
        // The frame id is checked as the generic decoder checks it, and dropped.
        std::str::from_utf8(r.string()?).map_err(utf8_error)?;
        let start = r.at.next_multiple_of(4);
        let same = (!self.names_cdr.is_empty())
            .then(|| body.get(start..start + self.names_cdr.len()))
            .flatten()
            .is_some_and(|b| b == self.names_cdr.as_slice());
        if same {
            r.at = start + self.names_cdr.len();
        } else {
            self.names_cdr.clear();
            self.read_names(&mut r)?;
            self.names_cdr.extend_from_slice(&body[start..r.at]);
        }
        self.position.clear();
        r.f64s(Some(&mut self.position))?;
        self.velocity.clear();
        r.f64s(Some(&mut self.velocity))?;
        self.effort_len = r.f64s(None)?;
        Ok(())
    }

    /// The name sequence, compared name by name with the previous names.
    fn read_names(&mut self, r: &mut CdrReader<'_>) -> Result<(), String> {
        let count = r.u32()?;
        let mut k = 0usize;
        while k < count as usize {
            let s = r.string()?;
            match self.names.get_mut(k) {
                Some(old) if old.as_bytes() == s => {}
                slot => {
                    let s = std::str::from_utf8(s).map_err(utf8_error)?;
                    match slot {
                        Some(old) => s.clone_into(old),
                        None => self.names.push(s.to_owned()),
                    }
                    self.names_changed = true;
                }
            }
            k += 1;
        }
        if k != self.names.len() {
            self.names.truncate(k);
            self.names_changed = true;
        }
        Ok(())
    }
}

/// The generic decoder's message for a payload that ends too soon.
const END_OF_INPUT: &str = "unexpected end of input";

fn utf8_error(e: std::str::Utf8Error) -> String {
    format!("UTF-8 error: {e}")
}

/// Plain CDR (XCDR1) as ROS 2 writes it: every primitive aligned to its size, counted from the
/// start of the body (after the encapsulation header); strings and sequences prefixed with a
/// `u32` length, strings' including their terminating NUL.
struct CdrReader<'a> {
    body: &'a [u8],
    at: usize,
    big_endian: bool,
}

impl<'a> CdrReader<'a> {
    fn bytes(&mut self, n: usize) -> Result<&'a [u8], String> {
        let b = self
            .body
            .get(self.at..)
            .and_then(|rest| rest.get(..n))
            .ok_or(END_OF_INPUT)?;
        self.at += n;
        Ok(b)
    }

    /// Skips the padding before a primitive of `size` (a power of two) bytes.
    fn align(&mut self, size: usize) -> Result<(), String> {
        let at = self.at.next_multiple_of(size);
        if at > self.body.len() {
            return Err(END_OF_INPUT.into());
        }
        self.at = at;
        Ok(())
    }

    fn u32(&mut self) -> Result<u32, String> {
        let at = self.at.next_multiple_of(4);
        let Some(&b) = self.body.get(at..).and_then(|rest| rest.first_chunk::<4>()) else {
            return Err(END_OF_INPUT.into());
        };
        self.at = at + 4;
        Ok(if self.big_endian {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }

    /// A string's bytes without its terminator (a missing terminator tolerated, as the generic
    /// decoder does).
    fn string(&mut self) -> Result<&'a [u8], String> {
        let len = self.u32()? as usize;
        let b = self.bytes(len)?;
        Ok(b.split_last().map_or(b, |(_, contents)| contents))
    }

    /// A `float64[]`, appended to `dst` when given; returns its length.
    fn f64s(&mut self, dst: Option<&mut Vec<f64>>) -> Result<usize, String> {
        let n = self.u32()? as usize;
        if n == 0 {
            return Ok(0);
        }
        self.align(8)?;
        let b = self.bytes(n.checked_mul(8).ok_or(END_OF_INPUT)?)?;
        if let Some(dst) = dst {
            let big = self.big_endian;
            dst.extend(b.chunks_exact(8).map(|x| {
                let x: [u8; 8] = x.try_into().unwrap_or_default();
                if big {
                    f64::from_be_bytes(x)
                } else {
                    f64::from_le_bytes(x)
                }
            }));
        }
        Ok(n)
    }
}
