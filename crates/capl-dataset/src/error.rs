//! The one error type of `capl-dataset`.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong reading, writing or building demonstrations.
///
/// Messages name the file, topic, field or sample involved and say what to do.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// The file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },

    /// The file is empty.
    #[error("{}: the file is empty (an interrupted recording?)", path.display())]
    EmptyFile {
        /// The file.
        path: PathBuf,
    },

    /// The file is not MCAP, or its structure is broken before any message.
    #[error(
        "{}: not a readable MCAP file ({message}); ROS 2 bags must be recorded with \
         `ros2 bag record -s mcap`",
        path.display()
    )]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What the MCAP reader reported.
        message: String,
    },

    /// A checksum of the file does not match its content: the bytes were changed after they
    /// were written (a disk or transfer error, an edit), so none of that part is used.
    #[error(
        "{}: {what} checksum mismatch in the bytes read up to byte {offset} (stored \
         {saved:#010x}, computed {calculated:#010x}): the file is corrupted; recopy it from its \
         source",
        path.display()
    )]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Which checksum: `"chunk"`, `"data section"` or `"summary section"`.
        what: &'static str,
        /// Bytes of the file read when the mismatch was found (the end of the checked part).
        offset: u64,
        /// The CRC-32 stored in the file.
        saved: u32,
        /// The CRC-32 of the bytes read.
        calculated: u32,
    },

    /// The requested topic is not in the file, or has another type.
    #[error(
        "{}: topic '{topic}' {problem}; topics present: {available}",
        path.display()
    )]
    Topic {
        /// The file.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// What is wrong ("is missing", "has type X, expected Y", ...).
        problem: String,
        /// Every topic with its type, for the message.
        available: String,
    },

    /// A message could not be decoded.
    #[error(
        "{}: message {index} on '{topic}' (log time {log_time_ns} ns) cannot be decoded as \
         {schema}: {message}",
        path.display()
    )]
    Decode {
        /// The file.
        path: PathBuf,
        /// Topic.
        topic: String,
        /// The schema it should have had.
        schema: String,
        /// Index of the message on its topic.
        index: usize,
        /// Its log time.
        log_time_ns: u64,
        /// What the decoder reported.
        message: String,
    },

    /// A JointState message is inconsistent.
    #[error("{}: JointState {index} on '{topic}': {problem}", path.display())]
    JointState {
        /// The file.
        path: PathBuf,
        /// Topic.
        topic: String,
        /// Index of the message on its topic.
        index: usize,
        /// What is wrong.
        problem: String,
    },

    /// A joint of the chain is missing from the recording.
    #[error(
        "{}: joint '{joint}' is not in the JointState messages on '{topic}' (names there: \
         {available}); check the URDF chain or the topic",
        path.display()
    )]
    MissingJoint {
        /// The file.
        path: PathBuf,
        /// Topic.
        topic: String,
        /// The missing joint.
        joint: String,
        /// The names found.
        available: String,
    },

    /// Timestamps are not strictly increasing.
    #[error(
        "{what}: timestamp of sample {index} ({time_ns} ns) is not after the previous one \
         ({previous_ns} ns); capl rejects duplicate and out-of-order samples rather than \
         reordering them: check the clock source (header stamp or log time)"
    )]
    NonMonotonicTime {
        /// Where (file and topic, or the demonstration).
        what: String,
        /// Sample index.
        index: usize,
        /// Its time.
        time_ns: u64,
        /// The previous sample's time.
        previous_ns: u64,
    },

    /// The stamps stopped advancing for [`crate::STUCK_CLOCK_MESSAGES`] messages or more.
    #[error(
        "{what}: {messages} consecutive messages up to message {index} carry the same stamp \
         ({time_ns} ns): the publisher's clock is stuck; import with the log time instead \
         (--time log) or crop the recording"
    )]
    StuckClock {
        /// Where (file and topic).
        what: String,
        /// Message index where the limit was reached.
        index: usize,
        /// The stuck stamp.
        time_ns: u64,
        /// Messages with that stamp so far.
        messages: usize,
    },

    /// A value is NaN or infinite.
    #[error(
        "{what}: {field}[{component}] of sample {index} (t = {time_s:.6} s) is {value}; repair \
         or crop the recording"
    )]
    NonFinite {
        /// Where (file and topic, or the demonstration).
        what: String,
        /// Field (`"position"`, `"velocity"`, `"wrench"`...).
        field: &'static str,
        /// Component.
        component: usize,
        /// Sample index.
        index: usize,
        /// Time of the sample, from the first sample.
        time_s: f64,
        /// The value.
        value: f64,
    },

    /// Sizes that must agree do not.
    #[error("{what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// What was compared.
        what: String,
        /// Required size.
        expected: usize,
        /// Size given.
        found: usize,
    },

    /// Too few samples for the requested operation.
    #[error("{what}: {samples} samples, at least {minimum} needed")]
    TooFewSamples {
        /// What needed them.
        what: String,
        /// Samples available.
        samples: usize,
        /// Minimum.
        minimum: usize,
    },

    /// A recording has glitches and the import was asked to refuse them.
    #[error(
        "{what}: {count} glitch(es), the first a {kind} at sample {first} ({start_s:.3}-{end_s:.3} s): \
         import with --outliers drop to remove them or --outliers keep to keep them"
    )]
    Glitch {
        /// File and topic.
        what: String,
        /// The first glitch's kind.
        kind: &'static str,
        /// Its first sample.
        first: usize,
        /// Its time span (s from the first sample).
        start_s: f64,
        /// See `start_s`.
        end_s: f64,
        /// Glitches found in all.
        count: usize,
    },
    /// An error found in one chunk of a recording read chunk by chunk.
    #[error("{source} (chunk {chunk} of {}, at byte {offset})", path.display())]
    Chunk {
        /// The file.
        path: PathBuf,
        /// The chunk's index in file order, from 0.
        chunk: usize,
        /// Where the chunk record starts in the file.
        offset: u64,
        /// What was wrong in it.
        source: Box<DatasetError>,
    },

    /// An option is out of range.
    #[error("option {name} = {value} is invalid: {hint}")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Offending value.
        value: String,
        /// What is allowed.
        hint: &'static str,
    },

    /// A capl dataset file is missing required records or has inconsistent ones.
    #[error("{}: not a valid capl dataset: {problem}", path.display())]
    InvalidDataset {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },

    /// Creating, syncing or renaming the output failed.
    #[error(transparent)]
    Output(#[from] capl_io::WriteError),

    /// Writing MCAP failed.
    #[error("{}: cannot write MCAP: {message}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What the writer reported.
        message: String,
    },

    /// The scene written beside the samples (transforms, markers) could not be computed.
    #[error(
        "{}: demonstration {demonstration}{}: cannot compute the scene: {message}",
        path.display(),
        sample.map(|t| format!(", sample {t}")).unwrap_or_default()
    )]
    Scene {
        /// The file being written.
        path: PathBuf,
        /// The demonstration's index.
        demonstration: usize,
        /// The sample, for a per-sample failure.
        sample: Option<usize>,
        /// What the scene reported.
        message: String,
    },
}

/// `Result` with [`DatasetError`].
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
