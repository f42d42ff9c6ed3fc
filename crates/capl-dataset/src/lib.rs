//! Demonstrations in MCAP for constraint-aware policy learning: read ROS 2 recordings as they
//! are (`ros2 bag record -s mcap`), and store capl datasets in the same open format, which
//! `ros2 bag`, Foxglove and the MCAP tools open.
//!
//! | need | item |
//! |---|---|
//! | the data model: joint states `q`, actions `u`, wrench, annotations | [`Demonstration`], [`Dataset`], [`DatasetMetadata`], [`Annotation`] |
//! | a ROS 2 recording (JointState, optional WrenchStamped) to a demonstration | [`import_ros2`], [`Ros2Import`] |
//! | velocities from positions (paper Note 3), irregular timestamps | [`differentiate`], [`Differentiator`] |
//! | capl datasets on disk (atomic writes) | [`write_dataset`], [`read_dataset`], [`is_capl_dataset`]; what they hold, without their samples: [`read_dataset_header`] |
//! | a demonstration as a plain ROS 2 recording (what a robot would publish) | [`write_ros2_recording`], [`RecordingTopics`]; sample by sample: [`RecordingWriter`] |
//! | a long recording folded block by block, in parallel, in bounded memory | [`fold_joint_states`], [`JointBlock`] |
//! | with the robot, its frames and markers for a 3D viewer (Foxglove) | [`write_dataset_with_scene`], [`Scene`], topics in [`scene`] |
//! | what is in a file | [`inspect`] |
//! | the ROS 2 messages, schemas and CDR | [`ros2`] |
//!
//! Arrays are plain `Vec<f64>`, `n x T` column-major (one sample per column), so a
//! demonstration views as a `faer` matrix without copying
//! (`MatRef::from_column_major_slice(demo.q(), demo.dof(), demo.len())`). The crate knows no
//! kinematics: joint order comes from the caller (e.g. a URDF chain's joint names).
//!
//! Files are streamed, never loaded whole; every malformed input is an error naming the file,
//! topic, message or sample, never a panic.
//!
//! ```
//! use capl_dataset::{Dataset, DatasetMetadata, Demonstration, VelocitySource, read_dataset, write_dataset};
//!
//! let stamps: Vec<u64> = (0..100).map(|k| k * 10_000_000).collect(); // 100 Hz
//! let q: Vec<f64> = (0..200).map(|k| (k as f64 * 0.01).sin()).collect(); // 2 joints
//! let u = vec![0.0; 200];
//! let demo = Demonstration::new("wipe 1", vec!["j1".into(), "j2".into()], stamps, q, u,
//!     VelocitySource::Commanded).unwrap();
//! let ds = Dataset { metadata: DatasetMetadata::new("two-link"), demonstrations: vec![demo] };
//! let path = std::env::temp_dir().join(format!("capl-doc-{}.mcap", std::process::id()));
//! write_dataset(&path, &ds).unwrap();
//! assert_eq!(read_dataset(&path).unwrap(), ds);
//! # std::fs::remove_file(&path).unwrap();
//! ```

mod blocks;
mod demo;
mod derive;
pub mod error;
mod file;
mod glitch;
mod import;
mod inspect;
pub mod ros2;
pub mod scene;
mod scene_out;
mod stream;

pub use blocks::{
    BLOCK_SAMPLES, JointBlock, STRETCH_SAMPLES, StreamReport, fold_joint_states, read_joint_states,
};
pub use demo::{
    Annotation, Dataset, DatasetMetadata, Demonstration, UNITS, VelocitySource, WrenchSeries,
    sha256_hex,
};
pub use derive::{Differentiator, differentiate};
pub use error::{DatasetError, Result};
pub use file::{
    ANNOTATION_TOPIC, DatasetHeader, DemonstrationHeader, FORMAT, FORMAT_VERSION, RecordingTopics,
    RecordingWriter, is_capl_dataset, read_dataset, read_dataset_header, write_dataset,
    write_dataset_with_scene, write_ros2_recording,
};
pub use glitch::{
    GlitchKind, GlitchOptions, GlitchRange, GlitchReport, OutlierPolicy, find_glitches,
};
pub use import::{
    ImportReport, Ros2Import, STUCK_CLOCK_MESSAGES, TimeSource, VelocityChoice, import_ros2,
};
pub use inspect::{Inspection, TopicInfo, inspect};
pub use scene::Scene;
pub use stream::{SkippedChunk, Truncation};
