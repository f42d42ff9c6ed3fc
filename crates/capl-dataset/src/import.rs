//! Reading ROS 2 recordings (`ros2 bag record -s mcap`): `sensor_msgs/msg/JointState` and,
//! optionally, `geometry_msgs/msg/WrenchStamped`, into a [`Demonstration`].

use std::collections::HashMap;
use std::path::Path;

use mcap::records::Record;

use crate::demo::{Demonstration, VelocitySource, WrenchSeries, check_finite, check_monotonic};
use crate::derive::{Differentiator, differentiate};
use crate::error::{DatasetError, Result};
use crate::glitch::{GlitchOptions, GlitchReport, OutlierPolicy, find_glitches};
use crate::ros2::{self, JOINT_STATE, JointStateBuffers, WRENCH_STAMPED, WrenchStamped};
use crate::stream::{Item, SkippedChunk, Truncation, for_each_record};

/// Which clock stamps a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TimeSource {
    /// The message's `header.stamp`, falling back to the MCAP log time when the stamp is zero
    /// (a publisher that never set it). The default.
    #[default]
    HeaderStamp,
    /// The MCAP log time (when the recorder received the message).
    LogTime,
}

/// Where the actions `u` come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VelocityChoice {
    /// The JointState `velocity` field; every message must carry it.
    FromMessage,
    /// Differentiate the positions.
    Differentiate(Differentiator),
}

/// Options of [`import_ros2`].
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Import {
    /// JointState topic (default `/joint_states`).
    pub joint_topic: String,
    /// WrenchStamped topic, if the force/torque sensor was recorded.
    pub wrench_topic: Option<String>,
    /// The chain's joint names in chain order (e.g. from the URDF chain); `None` keeps the
    /// first message's order. Missing joints are an error, extra joints are ignored.
    pub joint_names: Option<Vec<String>>,
    /// Clock (default header stamp with log-time fallback).
    pub time_source: TimeSource,
    /// Velocity source (default: from the messages).
    pub velocity: VelocityChoice,
    /// Demonstration name (default: the file stem).
    pub name: Option<String>,
    /// Glitch detection: repeated stamps, speeds above the chain's limits, position jumps
    /// (default: found and dropped, see [`GlitchOptions`]).
    pub glitches: GlitchOptions,
    /// Leave out chunks that fail their checksum or cannot be decoded, and list them in
    /// [`ImportReport::skipped_chunks`], instead of refusing the file (default `false`: a
    /// damaged chunk is an error). For rescuing what is intact of a damaged recording; the
    /// samples of a skipped chunk are missing, and velocities are not differentiated across
    /// the gap.
    pub skip_damaged_chunks: bool,
}

impl Default for Ros2Import {
    fn default() -> Self {
        Self {
            joint_topic: "/joint_states".into(),
            wrench_topic: None,
            joint_names: None,
            time_source: TimeSource::HeaderStamp,
            velocity: VelocityChoice::FromMessage,
            name: None,
            glitches: GlitchOptions::default(),
            skip_damaged_chunks: false,
        }
    }
}

/// What the import saw besides the demonstration.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImportReport {
    /// JointState messages read.
    pub joint_messages: usize,
    /// WrenchStamped messages read.
    pub wrench_messages: usize,
    /// Messages on other topics (skipped).
    pub other_messages: usize,
    /// Samples whose zero header stamp was replaced by the log time.
    pub stamp_fallbacks: usize,
    /// Joint samples outside the wrench recording's time span, given the nearest wrench.
    pub wrench_held: usize,
    /// Set when the file is damaged (e.g. cut off by a crash): everything before `offset` was
    /// read.
    pub truncation: Option<Truncation>,
    /// Glitches found, and what was dropped.
    pub glitches: GlitchReport,
    /// Damaged chunks left out (with [`Ros2Import::skip_damaged_chunks`]).
    pub skipped_chunks: Vec<SkippedChunk>,
}

#[derive(Debug, Clone)]
pub(crate) struct ChannelInfo {
    pub(crate) topic: String,
    pub(crate) schema: String,
    pub(crate) encoding: String,
}

/// Schema names as ROS 2 (`pkg/msg/Type`) and ROS 1 style tools (`pkg/Type`) write them.
pub(crate) fn same_type(found: &str, wanted: &str) -> bool {
    found == wanted || found == wanted.replace("/msg/", "/")
}

/// Tracks schemas and channels while streaming.
#[derive(Debug, Default, Clone)]
pub(crate) struct Channels {
    schemas: HashMap<u16, String>,
    pub(crate) channels: HashMap<u16, ChannelInfo>,
}

impl Channels {
    /// Records schema and channel definitions; returns `true` when `rec` was one.
    pub(crate) fn note(&mut self, rec: &Record<'_>) -> bool {
        match rec {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name.clone());
                true
            }
            Record::Channel(c) => {
                let schema = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                self.channels.insert(
                    c.id,
                    ChannelInfo {
                        topic: c.topic.clone(),
                        schema,
                        encoding: c.message_encoding.clone(),
                    },
                );
                true
            }
            _ => false,
        }
    }

    /// "topic (type), ..." for messages.
    pub(crate) fn listing(&self) -> String {
        let mut v: Vec<String> = self
            .channels
            .values()
            .map(|c| format!("{} ({})", c.topic, c.schema))
            .collect();
        v.sort();
        v.dedup();
        if v.is_empty() {
            "none".into()
        } else {
            listed(&v)
        }
    }
}

/// The first [`LISTED`] of `items`, comma-separated, and how many were left out: error
/// messages stay short whatever the file claims.
pub(crate) fn listed(items: &[impl AsRef<str>]) -> String {
    let shown: Vec<&str> = items.iter().take(LISTED).map(AsRef::as_ref).collect();
    let mut s = shown.join(", ");
    if items.len() > LISTED {
        s.push_str(&format!(" and {} more", items.len() - LISTED));
    }
    s
}

/// Items named in one error message.
const LISTED: usize = 20;

/// Reads the recording at `path` into one demonstration (see [`Ros2Import`]).
///
/// The file is streamed (one decompressed chunk in memory at a time); zstd, lz4 and
/// uncompressed chunks and unchunked files are read. A file cut off by a crash yields the intact
/// messages and [`ImportReport::truncation`]. Wrench samples are interpolated linearly onto
/// the joint-state times.
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::EmptyFile`], [`DatasetError::NotMcap`];
/// [`DatasetError::Topic`] when a topic is missing or of another type (listing the topics
/// present); [`DatasetError::Decode`]; [`DatasetError::JointState`] for arrays of unequal
/// length or missing velocities; [`DatasetError::MissingJoint`];
/// [`DatasetError::NonMonotonicTime`] for duplicate or out-of-order stamps (rejected with the
/// index, never reordered); [`DatasetError::NonFinite`] with sample index and time.
pub fn import_ros2(
    path: impl AsRef<Path>,
    opts: &Ros2Import,
) -> Result<(Demonstration, ImportReport)> {
    let path = path.as_ref();
    let mut channels = Channels::default();
    let mut report = ImportReport::default();
    let mut joints = JointAccumulator::new(opts.joint_names.clone());
    let mut buffers = JointStateBuffers::default();
    let mut kinds: Vec<Kind> = Vec::new();
    let mut wrench_stamps: Vec<u64> = Vec::new();
    let mut wrench_data: Vec<f64> = Vec::new();
    let mut wrench_frame = String::new();
    let topic_err = |channels: &Channels, topic: &str, problem: String| DatasetError::Topic {
        path: path.to_owned(),
        topic: topic.to_owned(),
        problem,
        available: channels.listing(),
    };
    // Joint sample indices where a skipped chunk left a gap (no velocity is differentiated
    // across one).
    let mut gaps: Vec<usize> = Vec::new();
    let streamed = for_each_record(path, opts.skip_damaged_chunks, |item| {
        let rec = match item {
            Item::Record(rec) => rec,
            Item::Skipped => {
                gaps.push(joints.stamps.len());
                return Ok(());
            }
            // Not handed over by `for_each_record`.
            Item::Chunk(_) | Item::MessageIndex { .. } => return Ok(()),
        };
        if channels.note(&rec) {
            return Ok(());
        }
        let Record::Message { header, data } = rec else {
            return Ok(());
        };
        let Some(ch) = channels.channels.get(&header.channel_id) else {
            return Ok(());
        };
        // Classify each channel once (topic match and type check), not per message.
        let id = usize::from(header.channel_id);
        if kinds.len() <= id {
            kinds.resize(id + 1, Kind::Unknown);
        }
        if kinds[id] == Kind::Unknown {
            let is_joint = ch.topic == opts.joint_topic;
            let is_wrench = opts.wrench_topic.as_deref() == Some(ch.topic.as_str());
            kinds[id] = if is_joint {
                Kind::Joint
            } else if is_wrench {
                Kind::Wrench
            } else {
                Kind::Other
            };
            if is_joint || is_wrench {
                let wanted = if is_joint {
                    JOINT_STATE
                } else {
                    WRENCH_STAMPED
                };
                if !same_type(&ch.schema, wanted) || ch.encoding != "cdr" {
                    return Err(topic_err(
                        &channels,
                        &ch.topic,
                        format!(
                            "has type {} ({} encoding), expected {wanted} (cdr)",
                            ch.schema, ch.encoding
                        ),
                    ));
                }
            }
        }
        let is_joint = match kinds[id] {
            Kind::Other | Kind::Unknown => {
                report.other_messages += 1;
                return Ok(());
            }
            k => k == Kind::Joint,
        };
        let wanted = if is_joint {
            JOINT_STATE
        } else {
            WRENCH_STAMPED
        };
        let decode_err = |index: usize, message: String| DatasetError::Decode {
            path: path.to_owned(),
            topic: ch.topic.clone(),
            schema: wanted.to_owned(),
            index,
            log_time_ns: header.log_time,
            message,
        };
        if is_joint {
            let index = report.joint_messages;
            buffers.decode(&data).map_err(|m| decode_err(index, m))?;
            let stamp = stamp_of(
                buffers.stamp,
                header.log_time,
                opts.time_source,
                &mut report.stamp_fallbacks,
            );
            joints.push(path, &ch.topic, index, stamp, &buffers)?;
            report.joint_messages += 1;
        } else {
            let index = report.wrench_messages;
            let msg: WrenchStamped = ros2::decode(&data).map_err(|m| decode_err(index, m))?;
            let stamp = stamp_of(
                msg.header.stamp,
                header.log_time,
                opts.time_source,
                &mut report.stamp_fallbacks,
            );
            if let Some(&last) = wrench_stamps.last() {
                if stamp <= last {
                    return Err(DatasetError::NonMonotonicTime {
                        what: format!("{}: {}", path.display(), ch.topic),
                        index,
                        time_ns: stamp,
                        previous_ns: last,
                    });
                }
            }
            if wrench_frame.is_empty() {
                wrench_frame.clone_from(&msg.header.frame_id);
            }
            wrench_stamps.push(stamp);
            let w = msg.wrench;
            wrench_data.extend_from_slice(&[
                w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z,
            ]);
            report.wrench_messages += 1;
        }
        Ok(())
    })?;
    let truncation = streamed.truncation;
    report.skipped_chunks = streamed.skipped;
    // A damaged file may have lost the topic's definition with its first chunk.
    let missing = match &truncation {
        None => "is missing".to_owned(),
        Some(t) => format!(
            "is missing from the intact part (the file is damaged after byte {} of {}: {})",
            t.offset, t.file_size, t.error
        ),
    };
    report.truncation = truncation;
    if !channels
        .channels
        .values()
        .any(|c| c.topic == opts.joint_topic)
    {
        return Err(topic_err(&channels, &opts.joint_topic, missing));
    }
    if let Some(w) = &opts.wrench_topic {
        if !channels.channels.values().any(|c| &c.topic == w) {
            return Err(topic_err(&channels, w, missing));
        }
    }
    let what = format!("{}: {}", path.display(), opts.joint_topic);
    if report.joint_messages < 2 {
        return Err(DatasetError::TooFewSamples {
            what,
            samples: report.joint_messages,
            minimum: 2,
        });
    }
    let JointAccumulator {
        names,
        stamps,
        q,
        v,
        ..
    } = joints;
    let n = names.len();
    // Out-of-order stamps are an error; repeated ones are glitches (below).
    if let Some(i) = stamps.windows(2).position(|w| w[1] < w[0]) {
        return Err(DatasetError::NonMonotonicTime {
            what,
            index: i + 1,
            time_ns: stamps[i + 1],
            previous_ns: stamps[i],
        });
    }
    check_finite(&what, "position", &q, n, &stamps)?;
    if opts.velocity == VelocityChoice::FromMessage {
        if let Some(v) = &v {
            check_finite(&what, "velocity", v, n, &stamps)?;
        }
    }
    let (flags, mut glitches) = find_glitches(&stamps, &q, v.as_deref(), n, &opts.glitches)?;
    if let (OutlierPolicy::Error, Some(g)) = (opts.glitches.policy, glitches.ranges.first()) {
        return Err(DatasetError::Glitch {
            what,
            kind: g.kind.name(),
            first: g.first,
            start_s: g.start_s,
            end_s: g.end_s,
            count: glitches.ranges.len(),
        });
    }
    // Contiguous runs of kept samples (one run with `keep`).
    let keep = |k: usize| !flags[k] || opts.glitches.policy == OutlierPolicy::Keep;
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut k = 0;
    while k < stamps.len() {
        if keep(k) {
            let start = k;
            k += 1;
            while k < stamps.len() && keep(k) && !gaps.contains(&k) {
                k += 1;
            }
            runs.push((start, k));
        } else {
            k += 1;
        }
    }
    if matches!(
        opts.glitches.policy,
        OutlierPolicy::Keep | OutlierPolicy::Off
    ) {
        check_monotonic(&what, &stamps)?;
    }
    let pick = |x: &[f64], runs: &[(usize, usize)]| -> Vec<f64> {
        runs.iter()
            .flat_map(|&(a, b)| x[a * n..b * n].iter().copied())
            .collect()
    };
    let (stamps, q, u, source) = match opts.velocity {
        VelocityChoice::FromMessage => {
            let v = v.ok_or_else(|| DatasetError::JointState {
                path: path.to_owned(),
                topic: opts.joint_topic.clone(),
                index: 0,
                problem: "has no velocities: import with velocity differentiation instead".into(),
            })?;
            let st: Vec<u64> = runs
                .iter()
                .flat_map(|&(a, b)| stamps[a..b].iter().copied())
                .collect();
            (
                st,
                pick(&q, &runs),
                pick(&v, &runs),
                VelocitySource::Measured,
            )
        }
        VelocityChoice::Differentiate(d) => {
            // Each run on its own, so no velocity spans a dropped stretch; runs too short for
            // the differentiator are dropped too.
            let (mut st, mut qs, mut us) = (Vec::new(), Vec::new(), Vec::new());
            for &(a, b) in &runs {
                match differentiate(&stamps[a..b], &q[a * n..b * n], n, d) {
                    Ok(vr) => {
                        st.extend_from_slice(&stamps[a..b]);
                        qs.extend_from_slice(&q[a * n..b * n]);
                        us.extend(vr);
                    }
                    Err(e) if runs.len() == 1 => return Err(e),
                    Err(_) => {}
                }
            }
            check_finite(&what, "velocity", &us, n, &st)?;
            (st, qs, us, VelocitySource::Differentiated(d.describe()))
        }
    };
    glitches.dropped = report.joint_messages.saturating_sub(stamps.len());
    if stamps.len() < 2 {
        return Err(DatasetError::TooFewSamples {
            what,
            samples: stamps.len(),
            minimum: 2,
        });
    }
    check_monotonic(&what, &stamps)?;
    report.glitches = glitches;
    let name = opts.name.clone().unwrap_or_else(|| {
        path.file_stem()
            .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned())
    });
    // Stamps and values were validated above, with the file and topic in the messages.
    let mut demo = Demonstration::new_prevalidated(name, names, stamps, q, u, source)?
        .with_metadata("source_file", path.display().to_string())
        .with_metadata("joint_topic", opts.joint_topic.clone());
    if let Some(topic) = &opts.wrench_topic {
        let wwhat = format!("{}: {topic}", path.display());
        if wrench_stamps.is_empty() {
            return Err(DatasetError::TooFewSamples {
                what: wwhat,
                samples: 0,
                minimum: 1,
            });
        }
        check_monotonic(&wwhat, &wrench_stamps)?;
        check_finite(&wwhat, "wrench", &wrench_data, 6, &wrench_stamps)?;
        let (data, held) = interpolate(&wrench_stamps, &wrench_data, demo.stamps_ns());
        report.wrench_held = held;
        demo = demo
            .with_wrench(WrenchSeries {
                frame: wrench_frame,
                data,
            })?
            .with_metadata("wrench_topic", topic.clone());
    }
    Ok((demo, report))
}

/// What a channel carries for the import.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    Unknown,
    Joint,
    Wrench,
    Other,
}

/// The sample's time by `source`; counts a zero header stamp replaced by the log time in
/// `fallbacks`.
pub(crate) fn stamp_of(
    stamp: ros2::Time,
    log_time: u64,
    source: TimeSource,
    fallbacks: &mut usize,
) -> u64 {
    match source {
        TimeSource::LogTime => log_time,
        TimeSource::HeaderStamp => match stamp.to_ns() {
            Some(ns) if !stamp.is_zero() => ns,
            _ => {
                *fallbacks += 1;
                log_time
            }
        },
    }
}

/// Collects joint samples in chain order.
pub(crate) struct JointAccumulator {
    wanted: Option<Vec<String>>,
    pub(crate) names: Vec<String>,
    /// For the current message name order: chain joint k is message entry `map[k]`.
    map: Vec<usize>,
    pub(crate) stamps: Vec<u64>,
    pub(crate) q: Vec<f64>,
    pub(crate) v: Option<Vec<f64>>,
    /// Messages since the stamp last advanced.
    repeats: usize,
}

/// Consecutive joint messages with one stamp that make a stuck clock rather than repeated-stamp
/// glitches: 100 (a publisher that resends a sample does so a few times, not for 100 periods).
pub const STUCK_CLOCK_MESSAGES: usize = 100;

impl JointAccumulator {
    pub(crate) fn new(wanted: Option<Vec<String>>) -> Self {
        Self {
            wanted,
            names: Vec::new(),
            map: Vec::new(),
            stamps: Vec::new(),
            q: Vec::new(),
            v: Some(Vec::new()),
            repeats: 0,
        }
    }

    pub(crate) fn push(
        &mut self,
        path: &Path,
        topic: &str,
        index: usize,
        stamp: u64,
        msg: &JointStateBuffers,
    ) -> Result<()> {
        let bad = |problem: String| DatasetError::JointState {
            path: path.to_owned(),
            topic: topic.to_owned(),
            index,
            problem,
        };
        let m = msg.names.len();
        if msg.position.len() != m {
            return Err(bad(format!(
                "{} names but {} positions",
                m,
                msg.position.len()
            )));
        }
        if !(msg.velocity.is_empty() || msg.velocity.len() == m) {
            return Err(bad(format!(
                "{} names but {} velocities",
                m,
                msg.velocity.len()
            )));
        }
        if self.map.is_empty() || msg.names_changed {
            if self.names.is_empty() {
                self.names = self.wanted.clone().unwrap_or_else(|| msg.names.clone());
                if self.names.is_empty() {
                    return Err(bad("has no joints".into()));
                }
            }
            self.map.clear();
            for joint in &self.names {
                match msg.names.iter().position(|x| x == joint) {
                    Some(k) => self.map.push(k),
                    None => {
                        return Err(DatasetError::MissingJoint {
                            path: path.to_owned(),
                            topic: topic.to_owned(),
                            joint: joint.clone(),
                            available: listed(&msg.names),
                        });
                    }
                }
            }
        }
        // Order checked while streaming, so a file's claims cannot grow memory: going back in
        // time is an error at once, and a clock stuck for longer than a glitch is too.
        if let Some(&last) = self.stamps.last() {
            if stamp < last {
                return Err(DatasetError::NonMonotonicTime {
                    what: format!("{}: {topic}", path.display()),
                    index,
                    time_ns: stamp,
                    previous_ns: last,
                });
            }
            self.repeats = if stamp == last { self.repeats + 1 } else { 0 };
            if self.repeats + 1 >= STUCK_CLOCK_MESSAGES {
                return Err(DatasetError::StuckClock {
                    what: format!("{}: {topic}", path.display()),
                    index,
                    time_ns: stamp,
                    messages: self.repeats + 1,
                });
            }
        }
        self.stamps.push(stamp);
        self.q.extend(self.map.iter().map(|&k| msg.position[k]));
        match (&mut self.v, msg.velocity.is_empty()) {
            (Some(v), false) => v.extend(self.map.iter().map(|&k| msg.velocity[k])),
            (v, true) => *v = None,
            (None, false) => {}
        }
        Ok(())
    }
}

/// Linear interpolation of `data` (`6 x S` at `src`) onto `dst`; outside `src`'s span the
/// nearest sample is held. Returns the data and how many samples were held.
fn interpolate(src: &[u64], data: &[f64], dst: &[u64]) -> (Vec<f64>, usize) {
    let mut out = Vec::with_capacity(6 * dst.len());
    let mut held = 0;
    let mut k = 0;
    for &t in dst {
        while k + 1 < src.len() && src[k + 1] <= t {
            k += 1;
        }
        if t <= src[0] || k + 1 >= src.len() {
            let idx = if t <= src[0] { 0 } else { src.len() - 1 };
            if t != src[idx] {
                held += 1;
            }
            out.extend_from_slice(&data[6 * idx..6 * idx + 6]);
        } else {
            let (t0, t1) = (src[k], src[k + 1]);
            let a = (t - t0) as f64 / (t1 - t0) as f64;
            for c in 0..6 {
                out.push((1.0 - a) * data[6 * k + c] + a * data[6 * (k + 1) + c]);
            }
        }
    }
    (out, held)
}

#[cfg(test)]
mod listing_tests {
    use super::listed;

    #[test]
    fn long_listings_are_cut_with_a_count() {
        let many: Vec<String> = (0..65_535).map(|k| format!("/topic_{k}")).collect();
        let s = listed(&many);
        assert!(s.len() < 400, "{} bytes", s.len());
        assert!(s.ends_with(" and 65515 more"), "{s}");
        assert_eq!(listed(&["a", "b"]), "a, b");
    }
}
