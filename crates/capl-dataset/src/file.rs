//! capl datasets on disk: MCAP with the ROS 2 profile, so `ros2 bag`, Foxglove and the MCAP
//! tools open them.
//!
//! # Layout (format version 1)
//!
//! * Demonstration `i` (zero-padded to three digits): `sensor_msgs/msg/JointState` on
//!   `/capl/demo_{i}/joint_states` (names in chain order, `position = q`, `velocity = u`, empty
//!   `effort`, header stamp = sample time), and `geometry_msgs/msg/WrenchStamped` on
//!   `/capl/demo_{i}/wrench` when a wrench was recorded. Both CDR, schemas in `ros2msg` text
//!   with their dependencies as rosbag2 writes them. Log and publish time equal the stamp.
//! * Annotations: JSON messages on `/capl/annotations` (schema encoding `jsonschema`), one per
//!   annotation: `{"demonstration", "index", "label", "start_s", "end_s", "truth"}`.
//! * Metadata records: `capl.dataset` (format, version, robot, URDF file and SHA-256, units,
//!   generator, seed, `extra.*`) and `capl.demonstration.{i}` (name, joint names and metadata as
//!   JSON, velocity source, wrench frame), written before any message so a damaged file keeps
//!   them.
//! * zstd-compressed chunks; summary with statistics and indexes.
//!
//! Writes are atomic ([`capl_io::AtomicFile`]): the file is written under a temporary name in
//! the same directory, synced, then renamed over the target, so a crash leaves the previous
//! file intact.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use mcap::records::{MessageHeader, Metadata, Record};
use serde_json::json;

use crate::demo::{
    Annotation, Dataset, DatasetMetadata, Demonstration, VelocitySource, WrenchSeries,
};
use crate::error::{DatasetError, Result};
use crate::import::{Channels, same_type};
use crate::ros2::{
    self, Header, JOINT_STATE, JointState, Time, Vector3, WRENCH_STAMPED, Wrench, WrenchStamped,
};
use crate::scene::Scene;
use crate::scene_out::SceneOut;
use crate::stream::{Item, for_each_record};

/// Format name in the `capl.dataset` metadata record.
pub const FORMAT: &str = "capl-dataset";
/// Format version written by this crate.
pub const FORMAT_VERSION: &str = "1";
/// Annotation topic.
pub const ANNOTATION_TOPIC: &str = "/capl/annotations";

const ANNOTATION_SCHEMA: &str = r#"{"type":"object","properties":{"demonstration":{"type":"string"},"index":{"type":"integer"},"label":{"type":"string"},"start_s":{"type":"number"},"end_s":{"type":"number"},"truth":{"type":"object"}}}"#;

fn joint_topic(i: usize) -> String {
    format!("/capl/demo_{i:03}/joint_states")
}

fn wrench_topic(i: usize) -> String {
    format!("/capl/demo_{i:03}/wrench")
}

/// Writes `dataset` to `path` atomically (see the module docs for the layout).
///
/// # Errors
/// [`DatasetError::Io`] or [`DatasetError::Write`]; the target is untouched on error.
pub fn write_dataset(path: impl AsRef<Path>, dataset: &Dataset) -> Result<()> {
    write_atomically(path.as_ref(), |out, target| {
        write_dataset_records(out, target, dataset, None)
    })
}

/// Writes `dataset` to `path` atomically as [`write_dataset`] does, with what `scene` computes
/// for a 3D viewer beside the samples: the robot description, the transforms of every link
/// at every joint-state message and markers (topics and frame names in [`crate::scene`]).
/// [`read_dataset`] reads the file as it reads one without them.
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::Write`], or [`DatasetError::Scene`] naming the
/// demonstration and sample the scene failed at; the target is untouched on error.
pub fn write_dataset_with_scene(
    path: impl AsRef<Path>,
    dataset: &Dataset,
    scene: &mut dyn Scene,
) -> Result<()> {
    write_atomically(path.as_ref(), |out, target| {
        write_dataset_records(out, target, dataset, Some(scene))
    })
}

/// Options of [`write_ros2_recording`]: the topics a ROS 2 system would have published on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingTopics {
    /// JointState topic (default `/joint_states`).
    pub joint_topic: String,
    /// WrenchStamped topic for the demonstration's wrench (default `/ft_sensor/wrench`).
    pub wrench_topic: String,
}

impl Default for RecordingTopics {
    fn default() -> Self {
        Self {
            joint_topic: "/joint_states".into(),
            wrench_topic: "/ft_sensor/wrench".into(),
        }
    }
}

/// Writes one demonstration as a plain ROS 2 recording, laid out as `ros2 bag record -s mcap`
/// writes one: profile `ros2`, `sensor_msgs/msg/JointState` on `topics.joint_topic` and (when
/// the demonstration has a wrench) `geometry_msgs/msg/WrenchStamped` on `topics.wrench_topic`,
/// CDR with the rosbag2 schema text, zstd chunks; no capl metadata or annotations. It is what
/// [`crate::import_ros2`] reads, and what a robot replaying a demonstration through ROS 2
/// would publish.
///
/// The write is atomic (temporary file, sync, rename).
///
/// # Errors
/// [`DatasetError::Io`] or [`DatasetError::Write`]; the target is untouched on error.
pub fn write_ros2_recording(
    path: impl AsRef<Path>,
    demo: &Demonstration,
    topics: &RecordingTopics,
) -> Result<()> {
    write_atomically(path.as_ref(), |out, target| {
        let (js, ws) = add_ros2_schemas(out, target)?;
        let mut meta = BTreeMap::new();
        meta.insert("offered_qos_profiles".to_owned(), String::new());
        write_demo_messages(
            out,
            target,
            demo,
            &meta,
            (js, &topics.joint_topic),
            (ws, &topics.wrench_topic),
            None,
        )
    })
}

/// A ROS 2 recording written sample by sample, laid out as [`write_ros2_recording`] lays it
/// out (JointState only): for recordings too long to build as a [`Demonstration`] first, such
/// as generated benchmarks or a bridge from another recorder. Memory is one chunk. The write is
/// atomic: nothing appears at the path until [`finish`](Self::finish), and a writer dropped
/// unfinished leaves no file.
pub struct RecordingWriter {
    out: mcap::Writer<BufWriter<File>>,
    file: capl_io::AtomicFile,
    target: std::path::PathBuf,
    channel: u16,
    msg: JointState,
    sequence: u32,
    last: Option<u64>,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("target", &self.target)
            .field("joints", &self.msg.name)
            .field("messages", &self.sequence)
            .finish_non_exhaustive()
    }
}

impl RecordingWriter {
    /// Starts a recording of `joint_names` on `topics.joint_topic` at `path`.
    ///
    /// # Errors
    /// [`DatasetError::Io`] or [`DatasetError::Write`].
    pub fn create(
        path: impl AsRef<Path>,
        joint_names: &[String],
        topics: &RecordingTopics,
    ) -> Result<Self> {
        let target = path.as_ref().to_owned();
        let mut file = capl_io::AtomicFile::create(&target)?;
        let handle = file.file().try_clone().map_err(|source| DatasetError::Io {
            path: target.clone(),
            source,
        })?;
        let wr = write_error(&target);
        let mut out = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("capl-dataset ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(handle))
            .map_err(&wr)?;
        let js = out
            .add_schema(
                JOINT_STATE,
                "ros2msg",
                ros2::joint_state_schema().as_bytes(),
            )
            .map_err(&wr)?;
        let mut meta = BTreeMap::new();
        meta.insert("offered_qos_profiles".to_owned(), String::new());
        let channel = out
            .add_channel(js, &topics.joint_topic, "cdr", &meta)
            .map_err(&wr)?;
        drop(wr);
        let n = joint_names.len();
        Ok(Self {
            out,
            file,
            target,
            channel,
            msg: JointState {
                header: Header::default(),
                name: joint_names.to_vec(),
                position: vec![0.0; n],
                velocity: vec![0.0; n],
                effort: Vec::new(),
            },
            sequence: 0,
            last: None,
        })
    }

    /// Writes one JointState: stamp (ns, also the log time), positions and velocities in the
    /// writer's joint order.
    ///
    /// # Errors
    /// [`DatasetError::DimensionMismatch`] for arrays of another length,
    /// [`DatasetError::NonMonotonicTime`] for a stamp before the previous one,
    /// [`DatasetError::Write`].
    pub fn push(&mut self, stamp_ns: u64, q: &[f64], v: &[f64]) -> Result<()> {
        let n = self.msg.name.len();
        for (what, len) in [("positions", q.len()), ("velocities", v.len())] {
            if len != n {
                return Err(DatasetError::DimensionMismatch {
                    what: format!("{what} of a recorded sample against the joints"),
                    expected: n,
                    found: len,
                });
            }
        }
        if let Some(last) = self.last.filter(|&l| stamp_ns < l) {
            return Err(DatasetError::NonMonotonicTime {
                what: format!("{}: written samples", self.target.display()),
                index: self.sequence as usize,
                time_ns: stamp_ns,
                previous_ns: last,
            });
        }
        self.last = Some(stamp_ns);
        self.msg.header.stamp = Time::from_ns(stamp_ns);
        self.msg.position.copy_from_slice(q);
        self.msg.velocity.copy_from_slice(v);
        let payload = ros2::encode(&self.msg).map_err(|message| DatasetError::Write {
            path: self.target.clone(),
            message,
        })?;
        let header = MessageHeader {
            channel_id: self.channel,
            sequence: self.sequence,
            log_time: stamp_ns,
            publish_time: stamp_ns,
        };
        self.out
            .write_to_known_channel(&header, &payload)
            .map_err(write_error(&self.target))?;
        self.sequence = self.sequence.wrapping_add(1);
        Ok(())
    }

    /// Finishes the file (summary, indexes) and puts it in place.
    ///
    /// # Errors
    /// [`DatasetError::Io`] or [`DatasetError::Write`]; nothing is at the path then.
    pub fn finish(self) -> Result<()> {
        let Self {
            mut out,
            file,
            target,
            ..
        } = self;
        out.finish().map_err(write_error(&target))?;
        out.into_inner().flush().map_err(|e| DatasetError::Write {
            path: target.clone(),
            message: capl_io::describe(&e),
        })?;
        Ok(file.commit()?)
    }
}

/// Whether the MCAP file at `path` is a capl dataset (its `capl.dataset` metadata record, which
/// a capl dataset writes before any message) rather than a plain recording. Reads only up to
/// the first message or chunk.
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::EmptyFile`], [`DatasetError::NotMcap`].
pub fn is_capl_dataset(path: impl AsRef<Path>) -> Result<bool> {
    let path = path.as_ref();
    let mut found: Option<bool> = None;
    let r = crate::stream::for_each_item(path, |item| {
        found = match item {
            Item::Record(Record::Metadata(m)) if m.name == "capl.dataset" => Some(true),
            Item::Record(Record::Message { .. }) | Item::Chunk(_) => Some(false),
            _ => None,
        };
        match found {
            // Stops the walk: the answer is known.
            Some(_) => Err(DatasetError::EmptyFile {
                path: path.to_owned(),
            }),
            None => Ok(()),
        }
    });
    match (found, r) {
        (Some(k), _) => Ok(k),
        (None, Err(e)) => Err(e),
        (None, Ok(_)) => Ok(false),
    }
}

pub(crate) type McapOut<'a> = mcap::Writer<BufWriter<&'a mut File>>;

fn write_atomically(
    path: &Path,
    body: impl FnOnce(&mut McapOut<'_>, &Path) -> Result<()>,
) -> Result<()> {
    let mut out = capl_io::AtomicFile::create(path)?;
    write_to(out.file(), path, body)?;
    Ok(out.commit()?)
}

pub(crate) fn write_error(target: &Path) -> impl Fn(mcap::McapError) -> DatasetError + '_ {
    move |e| DatasetError::Write {
        path: target.to_owned(),
        message: match &e {
            mcap::McapError::Io(io) => capl_io::describe(io),
            e => e.to_string(),
        },
    }
}

fn write_to(
    file: &mut File,
    target: &Path,
    body: impl FnOnce(&mut McapOut<'_>, &Path) -> Result<()>,
) -> Result<()> {
    let wr = write_error(target);
    let mut out = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("capl-dataset ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .create(BufWriter::new(file))
        .map_err(&wr)?;
    body(&mut out, target)?;
    out.finish().map_err(&wr)?;
    out.into_inner().flush().map_err(|e| DatasetError::Write {
        path: target.to_owned(),
        message: capl_io::describe(&e),
    })
}

/// The JointState and WrenchStamped schemas (ids).
fn add_ros2_schemas(out: &mut McapOut<'_>, target: &Path) -> Result<(u16, u16)> {
    let wr = write_error(target);
    let js = out
        .add_schema(
            JOINT_STATE,
            "ros2msg",
            ros2::joint_state_schema().as_bytes(),
        )
        .map_err(&wr)?;
    let ws = out
        .add_schema(
            WRENCH_STAMPED,
            "ros2msg",
            ros2::wrench_stamped_schema().as_bytes(),
        )
        .map_err(&wr)?;
    Ok((js, ws))
}

/// One demonstration's JointState (and WrenchStamped) messages on the given channels.
fn write_demo_messages(
    out: &mut McapOut<'_>,
    target: &Path,
    d: &Demonstration,
    meta: &BTreeMap<String, String>,
    (js, joint_topic): (u16, &str),
    (ws, wrench_topic): (u16, &str),
    mut scene: Option<(usize, &mut SceneOut<'_>)>,
) -> Result<()> {
    let wr = write_error(target);
    let jc = out.add_channel(js, joint_topic, "cdr", meta).map_err(&wr)?;
    let wc = match d.wrench() {
        Some(_) => Some(
            out.add_channel(ws, wrench_topic, "cdr", meta)
                .map_err(&wr)?,
        ),
        None => None,
    };
    let n = d.dof();
    let mut msg = JointState {
        header: Header::default(),
        name: d.joint_names().to_vec(),
        position: vec![0.0; n],
        velocity: vec![0.0; n],
        effort: Vec::new(),
    };
    let encode_err = |message| DatasetError::Write {
        path: target.to_owned(),
        message,
    };
    for (t, &stamp) in d.stamps_ns().iter().enumerate() {
        msg.header.stamp = Time::from_ns(stamp);
        msg.position.copy_from_slice(&d.q()[t * n..(t + 1) * n]);
        msg.velocity.copy_from_slice(&d.u()[t * n..(t + 1) * n]);
        let payload = ros2::encode(&msg).map_err(encode_err)?;
        let header = MessageHeader {
            channel_id: jc,
            sequence: t as u32,
            log_time: stamp,
            publish_time: stamp,
        };
        out.write_to_known_channel(&header, &payload).map_err(&wr)?;
        if let Some((i, scene)) = scene.as_mut() {
            scene.sample(out, target, *i, d, t)?;
        }
        if let (Some(wc), Some(w)) = (wc, d.wrench()) {
            let c = &w.data[6 * t..6 * t + 6];
            let wmsg = WrenchStamped {
                header: Header {
                    stamp: Time::from_ns(stamp),
                    frame_id: w.frame.clone(),
                },
                wrench: Wrench {
                    force: Vector3 {
                        x: c[0],
                        y: c[1],
                        z: c[2],
                    },
                    torque: Vector3 {
                        x: c[3],
                        y: c[4],
                        z: c[5],
                    },
                },
            };
            let payload = ros2::encode(&wmsg).map_err(encode_err)?;
            out.write_to_known_channel(
                &MessageHeader {
                    channel_id: wc,
                    ..header
                },
                &payload,
            )
            .map_err(&wr)?;
        }
    }
    Ok(())
}

fn write_dataset_records(
    out: &mut McapOut<'_>,
    target: &Path,
    dataset: &Dataset,
    scene: Option<&mut dyn Scene>,
) -> Result<()> {
    let wr = write_error(target);
    // Metadata first: a damaged file keeps it.
    out.write_metadata(&Metadata {
        name: "capl.dataset".into(),
        metadata: dataset_record(&dataset.metadata),
    })
    .map_err(&wr)?;
    for (i, d) in dataset.demonstrations.iter().enumerate() {
        out.write_metadata(&Metadata {
            name: format!("capl.demonstration.{i:03}"),
            metadata: demo_record(d),
        })
        .map_err(&wr)?;
    }

    let mut scene = match scene {
        Some(s) => Some(SceneOut::start(out, target, dataset, s)?),
        None => None,
    };
    let (js, ws) = add_ros2_schemas(out, target)?;
    let an = out
        .add_schema(
            "capl.Annotation",
            "jsonschema",
            ANNOTATION_SCHEMA.as_bytes(),
        )
        .map_err(&wr)?;
    let ann_channel = out
        .add_channel(an, ANNOTATION_TOPIC, "json", &BTreeMap::new())
        .map_err(&wr)?;
    let mut ann_seq = 0u32;
    for (i, d) in dataset.demonstrations.iter().enumerate() {
        let mut meta = BTreeMap::new();
        meta.insert("capl.demonstration".to_owned(), d.name().to_owned());
        meta.insert("offered_qos_profiles".to_owned(), String::new());
        write_demo_messages(
            out,
            target,
            d,
            &meta,
            (js, &joint_topic(i)),
            (ws, &wrench_topic(i)),
            scene.as_mut().map(|s| (i, s)),
        )?;
        let t0 = d.stamps_ns().first().copied().unwrap_or(0);
        for a in d.annotations() {
            let body = json!({
                "demonstration": d.name(),
                "index": i,
                "label": a.label,
                "start_s": a.start_s,
                "end_s": a.end_s,
                "truth": a.truth,
            });
            let stamp = t0.saturating_add((a.start_s.max(0.0) * 1e9) as u64);
            out.write_to_known_channel(
                &MessageHeader {
                    channel_id: ann_channel,
                    sequence: ann_seq,
                    log_time: stamp,
                    publish_time: stamp,
                },
                body.to_string().as_bytes(),
            )
            .map_err(&wr)?;
            ann_seq += 1;
        }
    }
    Ok(())
}

fn dataset_record(m: &DatasetMetadata) -> BTreeMap<String, String> {
    let mut r = BTreeMap::new();
    r.insert("format".into(), FORMAT.into());
    r.insert("format_version".into(), FORMAT_VERSION.into());
    r.insert("robot".into(), m.robot.clone());
    r.insert("units".into(), m.units.clone());
    if let Some(v) = &m.urdf_file {
        r.insert("urdf_file".into(), v.clone());
    }
    if let Some(v) = &m.urdf_sha256 {
        r.insert("urdf_sha256".into(), v.clone());
    }
    if let Some(v) = &m.generator {
        r.insert("generator".into(), v.clone());
    }
    if let Some(v) = m.seed {
        r.insert("seed".into(), v.to_string());
    }
    for (k, v) in &m.extra {
        r.insert(format!("extra.{k}"), v.clone());
    }
    r
}

fn demo_record(d: &Demonstration) -> BTreeMap<String, String> {
    let mut r = BTreeMap::new();
    r.insert("name".into(), d.name().to_owned());
    r.insert("joint_names".into(), json!(d.joint_names()).to_string());
    r.insert("velocity_source".into(), d.velocity_source().as_text());
    r.insert("metadata".into(), json!(d.metadata()).to_string());
    if let Some(w) = d.wrench() {
        r.insert("wrench_frame".into(), w.frame.clone());
    }
    r
}

#[derive(Default)]
struct DemoParts {
    /// Joint names of the first JointState, and whether a later one differed.
    names: Option<Vec<String>>,
    names_vary: bool,
    stamps: Vec<u64>,
    q: Vec<f64>,
    u: Vec<f64>,
    wrench_stamps: Vec<u64>,
    wrench: Vec<f64>,
    annotations: Vec<Annotation>,
}

/// Reads a capl dataset written by [`write_dataset`].
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::EmptyFile`], [`DatasetError::NotMcap`],
/// [`DatasetError::InvalidDataset`] (missing or inconsistent records, a damaged file),
/// [`DatasetError::Decode`], or a validation error of [`Demonstration::new`].
pub fn read_dataset(path: impl AsRef<Path>) -> Result<Dataset> {
    let path = path.as_ref();
    let invalid = |problem: String| DatasetError::InvalidDataset {
        path: path.to_owned(),
        problem,
    };
    let mut channels = Channels::default();
    let mut meta: HashMap<String, BTreeMap<String, String>> = HashMap::new();
    let mut parts: BTreeMap<usize, DemoParts> = BTreeMap::new();
    let mut seen = 0usize;
    let streamed = for_each_record(path, false, |item| {
        let Item::Record(rec) = item else {
            return Ok(());
        };
        if channels.note(&rec) {
            return Ok(());
        }
        match rec {
            Record::Metadata(m) => {
                meta.insert(m.name, m.metadata);
            }
            Record::Message { header, data } => {
                let Some(ch) = channels.channels.get(&header.channel_id) else {
                    return Ok(());
                };
                seen += 1;
                let decode_err = |schema: &str, message: String| DatasetError::Decode {
                    path: path.to_owned(),
                    topic: ch.topic.clone(),
                    schema: schema.to_owned(),
                    index: header.sequence as usize,
                    log_time_ns: header.log_time,
                    message,
                };
                if ch.topic == ANNOTATION_TOPIC {
                    let v: serde_json::Value = serde_json::from_slice(&data)
                        .map_err(|e| decode_err("capl.Annotation", e.to_string()))?;
                    let index = v["index"].as_u64().ok_or_else(|| {
                        decode_err("capl.Annotation", "no demonstration index".into())
                    })? as usize;
                    let a: Annotation = serde_json::from_value(v)
                        .map_err(|e| decode_err("capl.Annotation", e.to_string()))?;
                    parts.entry(index).or_default().annotations.push(a);
                } else if let Some(i) = demo_index(&ch.topic, "/joint_states") {
                    if !same_type(&ch.schema, JOINT_STATE) {
                        return Err(invalid(format!("{} has type {}", ch.topic, ch.schema)));
                    }
                    let m: JointState =
                        ros2::decode(&data).map_err(|e| decode_err(JOINT_STATE, e))?;
                    let p = parts.entry(i).or_default();
                    match &p.names {
                        None => p.names = Some(m.name),
                        Some(first) => p.names_vary |= *first != m.name,
                    }
                    p.stamps
                        .push(m.header.stamp.to_ns().unwrap_or(header.log_time));
                    p.q.extend_from_slice(&m.position);
                    p.u.extend_from_slice(&m.velocity);
                } else if let Some(i) = demo_index(&ch.topic, "/wrench") {
                    let m: WrenchStamped =
                        ros2::decode(&data).map_err(|e| decode_err(WRENCH_STAMPED, e))?;
                    let p = parts.entry(i).or_default();
                    p.wrench_stamps
                        .push(m.header.stamp.to_ns().unwrap_or(header.log_time));
                    let w = m.wrench;
                    p.wrench.extend_from_slice(&[
                        w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z,
                    ]);
                }
            }
            _ => {}
        }
        Ok(())
    })?;
    if let Some(t) = streamed.truncation {
        return Err(invalid(format!(
            "damaged after byte {} of {} ({}); {seen} messages were intact",
            t.offset, t.file_size, t.error
        )));
    }
    let header = header_of(path, &meta)?;
    let mut demonstrations = Vec::new();
    for (i, h) in header.demonstrations.into_iter().enumerate() {
        let name = h.name;
        let joint_names = h.joint_names;
        let p = parts.remove(&i).unwrap_or_default();
        if p.names_vary || p.names.as_ref().is_some_and(|m| *m != joint_names) {
            return Err(invalid(format!(
                "the JointState names of '{name}' do not match its recorded joint names {joint_names:?}"
            )));
        }
        let mut d = Demonstration::new(
            name.clone(),
            joint_names,
            p.stamps,
            p.q,
            p.u,
            h.velocity_source,
        )?;
        if let Some(frame) = h.wrench_frame {
            if p.wrench_stamps != d.stamps_ns() {
                return Err(invalid(format!(
                    "wrench of '{name}' is not sampled at the joint-state times"
                )));
            }
            d = d.with_wrench(WrenchSeries {
                frame,
                data: p.wrench,
            })?;
        }
        for a in p.annotations {
            d = d.with_annotation(a)?;
        }
        for (k, v) in h.metadata {
            d = d.with_metadata(k, v);
        }
        demonstrations.push(d);
    }
    if let Some((&i, _)) = parts.iter().next() {
        return Err(invalid(format!(
            "messages for demonstration {i} without its capl.demonstration.{i:03} record"
        )));
    }
    Ok(Dataset {
        metadata: header.metadata,
        demonstrations,
    })
}

/// What a capl dataset says of itself in its metadata records, read without its messages:
/// the dataset's metadata and, per demonstration, what it is and where its samples are.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetHeader {
    /// The `capl.dataset` record.
    pub metadata: DatasetMetadata,
    /// The `capl.demonstration.{i}` records, in order.
    pub demonstrations: Vec<DemonstrationHeader>,
}

/// One demonstration of a [`DatasetHeader`].
#[derive(Debug, Clone, PartialEq)]
pub struct DemonstrationHeader {
    /// Its name.
    pub name: String,
    /// Its joints, in the order of its samples.
    pub joint_names: Vec<String>,
    /// Where its velocities came from.
    pub velocity_source: VelocitySource,
    /// Its JointState topic (`/capl/demo_{i}/joint_states`).
    pub joint_topic: String,
    /// Its free-form metadata.
    pub metadata: BTreeMap<String, String>,
    /// The wrench's frame, when a wrench was recorded.
    pub wrench_frame: Option<String>,
}

/// Reads the metadata records of the capl dataset at `path` (written before any message, so
/// this reads only the start of the file): enough to stream each demonstration by its topic
/// (e.g. with [`crate::fold_joint_states`]) without reading the dataset whole.
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::EmptyFile`], [`DatasetError::NotMcap`], or
/// [`DatasetError::InvalidDataset`] when the file is no capl dataset or a record is malformed.
pub fn read_dataset_header(path: impl AsRef<Path>) -> Result<DatasetHeader> {
    let path = path.as_ref();
    let mut meta: HashMap<String, BTreeMap<String, String>> = HashMap::new();
    let mut reached = false;
    let r = crate::stream::for_each_item(path, |item| match item {
        Item::Record(Record::Metadata(m)) => {
            meta.insert(m.name, m.metadata);
            Ok(())
        }
        Item::Record(Record::Message { .. }) | Item::Chunk(_) => {
            reached = true;
            // Stops the walk: the metadata records are all before the first message.
            Err(DatasetError::EmptyFile {
                path: path.to_owned(),
            })
        }
        _ => Ok(()),
    });
    if !reached {
        r?;
    }
    header_of(path, &meta)
}

/// The header of a dataset from its metadata records.
fn header_of(
    path: &Path,
    meta: &HashMap<String, BTreeMap<String, String>>,
) -> Result<DatasetHeader> {
    let invalid = |problem: String| DatasetError::InvalidDataset {
        path: path.to_owned(),
        problem,
    };
    let ds = meta
        .get("capl.dataset")
        .ok_or_else(|| invalid("no capl.dataset metadata record".into()))?;
    if ds.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(invalid(
            "the capl.dataset record names another format".into(),
        ));
    }
    let get = |k: &str| ds.get(k).cloned();
    let metadata = DatasetMetadata {
        robot: get("robot").unwrap_or_default(),
        urdf_file: get("urdf_file"),
        urdf_sha256: get("urdf_sha256"),
        units: get("units").unwrap_or_default(),
        generator: get("generator"),
        seed: match get("seed") {
            Some(s) => Some(
                s.parse()
                    .map_err(|_| invalid(format!("seed '{s}' is not a u64")))?,
            ),
            None => None,
        },
        extra: ds
            .iter()
            .filter_map(|(k, v)| k.strip_prefix("extra.").map(|k| (k.to_owned(), v.clone())))
            .collect(),
    };
    let mut demonstrations = Vec::new();
    for i in 0.. {
        let Some(rec) = meta.get(&format!("capl.demonstration.{i:03}")) else {
            break;
        };
        let field = |k: &str| {
            rec.get(k)
                .ok_or_else(|| invalid(format!("capl.demonstration.{i:03} has no '{k}'")))
        };
        let name = field("name")?.clone();
        let joint_names: Vec<String> = serde_json::from_str(field("joint_names")?)
            .map_err(|e| invalid(format!("joint names of '{name}': {e}")))?;
        let velocity_source = VelocitySource::from_text(field("velocity_source")?)
            .ok_or_else(|| invalid(format!("velocity source of '{name}'")))?;
        let metadata: BTreeMap<String, String> = serde_json::from_str(field("metadata")?)
            .map_err(|e| invalid(format!("metadata of '{name}': {e}")))?;
        demonstrations.push(DemonstrationHeader {
            name,
            joint_names,
            velocity_source,
            joint_topic: joint_topic(i),
            metadata,
            wrench_frame: rec.get("wrench_frame").cloned(),
        });
    }
    Ok(DatasetHeader {
        metadata,
        demonstrations,
    })
}

fn demo_index(topic: &str, suffix: &str) -> Option<usize> {
    topic
        .strip_prefix("/capl/demo_")?
        .strip_suffix(suffix)?
        .parse()
        .ok()
}
