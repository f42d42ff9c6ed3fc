//! Writing a [`Scene`] beside a dataset's samples: the viewer channels, stamps, frame
//! prefixes and messages of [`crate::scene`]'s topics (what [`crate::write_dataset_with_scene`]
//! adds to [`crate::file`]'s layout).

use std::collections::BTreeMap;
use std::path::Path;

use mcap::records::MessageHeader;

use crate::demo::{Dataset, Demonstration};
use crate::error::{DatasetError, Result};
use crate::file::{McapOut, write_error};
use crate::ros2::{
    self, Header, MARKER_ARRAY, Marker, MarkerArray, STRING, StringMsg, TF_MESSAGE, TfMessage,
    Time, TransformStamped,
};
use crate::scene::{
    MARKERS_TOPIC, ROBOT_DESCRIPTION_TOPIC, STATUS_TOPIC, Scene, TF_STATIC_TOPIC, TF_TOPIC,
    TOOL_MARKERS_TOPIC, TRANSIENT_LOCAL_QOS, WORLD_FRAME, frame_prefix,
};

/// A [`Scene`] being written: its channels, sequence numbers and reused buffers.
pub(crate) struct SceneOut<'s> {
    scene: &'s mut dyn Scene,
    prefixes: Vec<String>,
    tf_channel: u16,
    markers_schema: u16,
    tool_channel: Option<u16>,
    status_channel: Option<u16>,
    status_sequence: u32,
    tf: TfMessage,
    tool: MarkerArray,
    sequence: u32,
    tool_sequence: u32,
}

fn encode_for(target: &Path) -> impl Fn(String) -> DatasetError + '_ {
    move |message| DatasetError::Write {
        path: target.to_owned(),
        message,
    }
}

fn prefix_transforms(tf: &mut [TransformStamped], prefix: &str) {
    if !prefix.is_empty() {
        for x in tf {
            x.header.frame_id.insert_str(0, prefix);
            x.child_frame_id.insert_str(0, prefix);
        }
    }
}

fn prefix_markers(markers: &mut [Marker], prefix: &str, stamp: ros2::Time) {
    for m in markers {
        m.header.stamp = stamp;
        if !prefix.is_empty() {
            m.header.frame_id.insert_str(0, prefix);
            m.ns.insert_str(0, prefix);
        }
    }
}

impl<'s> SceneOut<'s> {
    /// Writes what comes once (the description, the fixed transforms, what does not move) at
    /// the dataset's first stamp and opens the per-sample channels.
    pub(crate) fn start(
        out: &mut McapOut<'_>,
        target: &Path,
        dataset: &Dataset,
        scene: &'s mut dyn Scene,
    ) -> Result<Self> {
        let wr = write_error(target);
        let enc = encode_for(target);
        let count = dataset.demonstrations.len();
        let prefixes: Vec<String> = (0..count).map(|i| frame_prefix(i, count)).collect();
        let t0 = dataset
            .demonstrations
            .iter()
            .filter_map(|d| d.stamps_ns().first().copied())
            .min()
            .unwrap_or(0);
        let stamp = Time::from_ns(t0);
        let mut latched = BTreeMap::new();
        latched.insert(
            "offered_qos_profiles".to_owned(),
            TRANSIENT_LOCAL_QOS.to_owned(),
        );
        let mut volatile = BTreeMap::new();
        volatile.insert("offered_qos_profiles".to_owned(), String::new());
        let header = |channel_id| MessageHeader {
            channel_id,
            sequence: 0,
            log_time: t0,
            publish_time: t0,
        };
        if let Some(urdf) = scene.robot_description() {
            let s = out
                .add_schema(STRING, "ros2msg", ros2::string_schema().as_bytes())
                .map_err(&wr)?;
            let c = out
                .add_channel(s, ROBOT_DESCRIPTION_TOPIC, "cdr", &latched)
                .map_err(&wr)?;
            let payload = ros2::encode(&StringMsg {
                data: urdf.to_owned(),
            })
            .map_err(&enc)?;
            out.write_to_known_channel(&header(c), &payload)
                .map_err(&wr)?;
        }
        let tf_schema = out
            .add_schema(TF_MESSAGE, "ros2msg", ros2::tf_message_schema().as_bytes())
            .map_err(&wr)?;
        let markers_schema = out
            .add_schema(
                MARKER_ARRAY,
                "ros2msg",
                ros2::marker_array_schema().as_bytes(),
            )
            .map_err(&wr)?;
        let mut tf_static = TfMessage::default();
        let mut markers = MarkerArray::default();
        for (i, d) in dataset.demonstrations.iter().enumerate() {
            let (from_tf, from_markers) = (tf_static.transforms.len(), markers.markers.len());
            scene
                .start(i, d, &mut tf_static.transforms, &mut markers.markers)
                .map_err(|message| DatasetError::Scene {
                    path: target.to_owned(),
                    demonstration: i,
                    sample: None,
                    message,
                })?;
            let prefix = &prefixes[i];
            let own = &mut tf_static.transforms[from_tf..];
            prefix_transforms(own, prefix);
            for x in own {
                x.header.stamp = stamp;
            }
            if !prefix.is_empty() {
                // The prefixed root hangs from the one world frame all demonstrations share.
                tf_static.transforms.push(TransformStamped {
                    header: Header {
                        stamp,
                        frame_id: WORLD_FRAME.into(),
                    },
                    child_frame_id: format!("{prefix}{}", scene.root_frame()),
                    ..TransformStamped::default()
                });
            }
            prefix_markers(&mut markers.markers[from_markers..], prefix, stamp);
        }
        let c = out
            .add_channel(tf_schema, TF_STATIC_TOPIC, "cdr", &latched)
            .map_err(&wr)?;
        out.write_to_known_channel(&header(c), &ros2::encode(&tf_static).map_err(&enc)?)
            .map_err(&wr)?;
        if !markers.markers.is_empty() {
            let c = out
                .add_channel(markers_schema, MARKERS_TOPIC, "cdr", &latched)
                .map_err(&wr)?;
            out.write_to_known_channel(&header(c), &ros2::encode(&markers).map_err(&enc)?)
                .map_err(&wr)?;
        }
        let tf_channel = out
            .add_channel(tf_schema, TF_TOPIC, "cdr", &volatile)
            .map_err(&wr)?;
        Ok(Self {
            scene,
            prefixes,
            tf_channel,
            markers_schema,
            tool_channel: None,
            status_channel: None,
            status_sequence: 0,
            tf: TfMessage::default(),
            tool: MarkerArray::default(),
            sequence: 0,
            tool_sequence: 0,
        })
    }

    /// Writes sample `t` of demonstration `i`: its transforms and the tool's markers.
    pub(crate) fn sample(
        &mut self,
        out: &mut McapOut<'_>,
        target: &Path,
        i: usize,
        d: &Demonstration,
        t: usize,
    ) -> Result<()> {
        let wr = write_error(target);
        let enc = encode_for(target);
        self.tf.transforms.clear();
        self.tool.markers.clear();
        self.scene
            .sample(i, d, t, &mut self.tf.transforms, &mut self.tool.markers)
            .map_err(|message| DatasetError::Scene {
                path: target.to_owned(),
                demonstration: i,
                sample: Some(t),
                message,
            })?;
        let ns = d.stamps_ns()[t];
        let stamp = Time::from_ns(ns);
        let prefix = &self.prefixes[i];
        prefix_transforms(&mut self.tf.transforms, prefix);
        for x in &mut self.tf.transforms {
            x.header.stamp = stamp;
        }
        let header = |channel_id, sequence| MessageHeader {
            channel_id,
            sequence,
            log_time: ns,
            publish_time: ns,
        };
        if !self.tf.transforms.is_empty() {
            out.write_to_known_channel(
                &header(self.tf_channel, self.sequence),
                &ros2::encode(&self.tf).map_err(&enc)?,
            )
            .map_err(&wr)?;
            self.sequence = self.sequence.wrapping_add(1);
        }
        if !self.tool.markers.is_empty() {
            prefix_markers(&mut self.tool.markers, prefix, stamp);
            let channel = match self.tool_channel {
                Some(c) => c,
                None => {
                    let mut volatile = BTreeMap::new();
                    volatile.insert("offered_qos_profiles".to_owned(), String::new());
                    let c = out
                        .add_channel(self.markers_schema, TOOL_MARKERS_TOPIC, "cdr", &volatile)
                        .map_err(&wr)?;
                    self.tool_channel = Some(c);
                    c
                }
            };
            out.write_to_known_channel(
                &header(channel, self.tool_sequence),
                &ros2::encode(&self.tool).map_err(&enc)?,
            )
            .map_err(&wr)?;
            self.tool_sequence = self.tool_sequence.wrapping_add(1);
        }
        if let Some(status) = self.scene.status(i, t) {
            let channel = match self.status_channel {
                Some(c) => c,
                None => {
                    let schema = out
                        .add_schema("capl.Status", "jsonschema", br#"{"type":"object"}"#)
                        .map_err(&wr)?;
                    let c = out
                        .add_channel(schema, STATUS_TOPIC, "json", &BTreeMap::new())
                        .map_err(&wr)?;
                    self.status_channel = Some(c);
                    c
                }
            };
            out.write_to_known_channel(
                &header(channel, self.status_sequence),
                status.to_string().as_bytes(),
            )
            .map_err(&wr)?;
            self.status_sequence = self.status_sequence.wrapping_add(1);
        }
        Ok(())
    }
}
