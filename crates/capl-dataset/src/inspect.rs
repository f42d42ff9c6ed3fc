//! What is in an MCAP file: topics, types, counts, times, rates and joint names.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::records::Record;

use crate::error::Result;
use crate::import::{Channels, same_type};
use crate::ros2::{self, JOINT_STATE, JointState};
use crate::stream::{Item, Truncation, for_each_record};

/// One topic of an MCAP file.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// Schema name (e.g. `sensor_msgs/msg/JointState`), empty without a schema.
    pub schema: String,
    /// Message encoding (e.g. `cdr`).
    pub encoding: String,
    /// Messages on the topic.
    pub messages: u64,
    /// First log time, ns (0 without messages).
    pub first_ns: u64,
    /// Last log time, ns.
    pub last_ns: u64,
    /// Joint names of the first message, for JointState topics.
    pub joint_names: Option<Vec<String>>,
}

impl TopicInfo {
    /// Mean rate in Hz over the topic's span (`(messages - 1) / span`; 0 for fewer than two
    /// messages or a zero span).
    pub fn rate_hz(&self) -> f64 {
        let span = self.last_ns.saturating_sub(self.first_ns) as f64 * 1e-9;
        if self.messages < 2 || span <= 0.0 {
            0.0
        } else {
            (self.messages - 1) as f64 / span
        }
    }

    /// Duration in seconds from the first to the last message.
    pub fn duration_s(&self) -> f64 {
        self.last_ns.saturating_sub(self.first_ns) as f64 * 1e-9
    }
}

/// The result of [`inspect`].
#[derive(Debug, Clone, PartialEq)]
pub struct Inspection {
    /// Topics, sorted by name.
    pub topics: Vec<TopicInfo>,
    /// Names of the metadata records.
    pub metadata: Vec<String>,
    /// Set when the file is damaged after some records.
    pub truncation: Option<Truncation>,
}

impl Inspection {
    /// Span of all messages, seconds.
    pub fn duration_s(&self) -> f64 {
        let first = self
            .topics
            .iter()
            .filter(|t| t.messages > 0)
            .map(|t| t.first_ns)
            .min();
        let last = self.topics.iter().map(|t| t.last_ns).max();
        match (first, last) {
            (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-9,
            _ => 0.0,
        }
    }
}

/// Reads the whole file once (streaming) and summarises it.
///
/// # Errors
/// [`crate::DatasetError::Io`], [`crate::DatasetError::EmptyFile`],
/// [`crate::DatasetError::NotMcap`].
pub fn inspect(path: impl AsRef<Path>) -> Result<Inspection> {
    let mut channels = Channels::default();
    let mut topics: BTreeMap<u16, TopicInfo> = BTreeMap::new();
    let mut metadata = Vec::new();
    let truncation = for_each_record(path.as_ref(), false, |item| {
        let Item::Record(rec) = item else {
            return Ok(());
        };
        if channels.note(&rec) {
            if let Record::Channel(c) = &rec {
                let ch = &channels.channels[&c.id];
                topics.entry(c.id).or_insert_with(|| TopicInfo {
                    topic: ch.topic.clone(),
                    schema: ch.schema.clone(),
                    encoding: ch.encoding.clone(),
                    messages: 0,
                    first_ns: 0,
                    last_ns: 0,
                    joint_names: None,
                });
            }
            return Ok(());
        }
        match rec {
            Record::Metadata(m) => metadata.push(m.name),
            Record::Message { header, data } => {
                if let Some(t) = topics.get_mut(&header.channel_id) {
                    if t.messages == 0 {
                        t.first_ns = header.log_time;
                        if same_type(&t.schema, JOINT_STATE) && t.encoding == "cdr" {
                            t.joint_names = ros2::decode::<JointState>(&data).ok().map(|m| m.name);
                        }
                    }
                    t.first_ns = t.first_ns.min(header.log_time);
                    t.last_ns = t.last_ns.max(header.log_time);
                    t.messages += 1;
                }
            }
            _ => {}
        }
        Ok(())
    })?
    .truncation;
    let mut topics: Vec<TopicInfo> = topics.into_values().collect();
    topics.sort_by(|a, b| a.topic.cmp(&b.topic));
    topics.dedup_by(|a, b| {
        // Several channels on one topic (repeated definitions): merge counts.
        if a.topic == b.topic && a.schema == b.schema {
            b.messages += a.messages;
            b.first_ns = b.first_ns.min(a.first_ns);
            b.last_ns = b.last_ns.max(a.last_ns);
            true
        } else {
            false
        }
    });
    Ok(Inspection {
        topics,
        metadata,
        truncation,
    })
}
