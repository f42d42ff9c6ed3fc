//! A ROS 2 recording read as blocks of joint samples for streaming learning: chunks
//! decompressed and decoded in parallel, samples validated and glitch-filtered as
//! [`crate::import_ros2`] does, handed to a fold block by block. Memory holds a few batches of
//! chunks and one stretch of samples, whatever the recording's length.

use std::path::Path;

use mcap::records::Record;
use rayon::prelude::*;

use crate::demo::Demonstration;
use crate::error::{DatasetError, Result};
use crate::glitch::{GlitchRange, GlitchReport, GlitchScales, OutlierPolicy, find_glitches_scaled};
use crate::import::{
    Channels, JointAccumulator, Kind, Ros2Import, STUCK_CLOCK_MESSAGES, VelocityChoice, same_type,
    stamp_of,
};
use crate::ros2::{JOINT_STATE, JointStateBuffers};
use crate::stream::{
    CHUNK_LIMIT, ChunkError, ChunkReader, Item, SkippedChunk, Streamed, Truncation, for_each_item,
};

/// Samples per block handed to the fold. Fixed, so the blocks (and the sums folded from them)
/// do not depend on the thread count.
pub const BLOCK_SAMPLES: usize = 8192;

/// Samples gathered before glitch detection runs on them: the stretch whose median step and
/// interval are the detection's scales. A recording up to this length (33 s at 1 kHz, 11 min
/// at 50 Hz) is filtered exactly as an import filters it; a longer one by these scales,
/// stretch by stretch.
pub const STRETCH_SAMPLES: usize = 1 << 15;

/// Samples of glitch detection per parallel piece of a stretch; each piece also sees the
/// detection's reach (`window + max_stretch + 1` samples) on either side.
const PIECE_SAMPLES: usize = 1 << 13;

/// Chunks read before they are decoded together, in parallel.
const BATCH_CHUNKS: usize = 8;

/// Batches decoding ahead of the one being sequenced.
const BATCHES_AHEAD: usize = 2;

/// Consecutive joint samples of one recording, in chain order, after glitch filtering.
#[derive(Debug, Clone, Copy)]
pub struct JointBlock<'a> {
    /// Index of the first sample among the recording's kept samples.
    pub first: usize,
    /// Index (in file order, from 0) of the MCAP chunk the first sample came from (`None`
    /// for messages outside chunks).
    pub chunk: Option<usize>,
    /// Joints `n`.
    pub n: usize,
    /// Stamps (ns).
    pub stamps: &'a [u64],
    /// Positions, `n x len` column-major (one sample per column).
    pub q: &'a [f64],
    /// Velocities from the messages, `n x len` column-major.
    pub u: &'a [f64],
}

impl JointBlock<'_> {
    /// Samples in the block.
    pub fn len(&self) -> usize {
        self.stamps.len()
    }

    /// `true` when the block has no samples.
    pub fn is_empty(&self) -> bool {
        self.stamps.is_empty()
    }
}

/// What a streaming read saw.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StreamReport {
    /// JointState messages read.
    pub joint_messages: usize,
    /// Messages on other topics (skipped).
    pub other_messages: usize,
    /// Samples whose zero header stamp was replaced by the log time.
    pub stamp_fallbacks: usize,
    /// Samples handed to the fold (after glitch filtering).
    pub samples: usize,
    /// MCAP chunks read.
    pub chunks: usize,
    /// MCAP chunks passed over undecompressed: the file's index says they hold no message
    /// on the joint topic (their messages, counted from the index, are in
    /// `other_messages`).
    pub chunks_passed: usize,
    /// Stamps of the first and last kept sample (ns).
    pub span_ns: Option<(u64, u64)>,
    /// Set when the file is damaged (e.g. cut off by a crash): everything before `offset` was
    /// read.
    pub truncation: Option<Truncation>,
    /// Glitches found, and what was dropped (ranges index the recording's joint messages).
    pub glitches: GlitchReport,
    /// Damaged chunks left out (with [`Ros2Import::skip_damaged_chunks`]).
    pub skipped_chunks: Vec<SkippedChunk>,
}

/// Folds the joint samples of the ROS 2 recording at `path` block by block: `fold` is called
/// on blocks of at most [`BLOCK_SAMPLES`] consecutive kept samples (in parallel, each block
/// into a fresh `identity()`), and the blocks' results are merged with `merge` in file order,
/// so the result does not depend on the thread count.
///
/// Samples are checked as [`crate::import_ros2`] checks them (topic type, joint names in
/// `opts.joint_names` order, non-decreasing stamps, no stuck clock, finite values), and
/// glitches are found over stretches of [`STRETCH_SAMPLES`] samples and dropped or refused as
/// `opts.glitches` says. Velocities must be in the messages (a streaming read does not
/// differentiate); `opts.wrench_topic` and `opts.name` are not used. A chunk that fails its
/// checksum or cannot be decoded is an error unless `opts.skip_damaged_chunks`.
///
/// The parallel work (chunk decoding, glitch detection, the folds) runs on the current rayon
/// pool (the caller's, inside `ThreadPool::install`, else the global one); the file is read
/// on a thread of its own.
///
/// # Errors
/// The errors of [`crate::import_ros2`], those found inside a chunk wrapped in
/// [`DatasetError::Chunk`] (naming the chunk and its byte offset);
/// [`DatasetError::InvalidOption`] without joint names or with velocity differentiation; the
/// first error of `fold`, as it is.
pub fn fold_joint_states<A, E>(
    path: &Path,
    opts: &Ros2Import,
    identity: impl Fn() -> A + Sync,
    fold: impl Fn(&mut A, &JointBlock<'_>) -> std::result::Result<(), E> + Sync,
    merge: impl Fn(&mut A, A),
) -> std::result::Result<(A, StreamReport), E>
where
    A: Send,
    E: From<DatasetError> + Send,
{
    let Some(names) = opts.joint_names.clone() else {
        return Err(DatasetError::InvalidOption {
            name: "joint names",
            value: "none".into(),
            hint: "a streaming read needs the chain's joint names (in chain order)",
        }
        .into());
    };
    if let VelocityChoice::Differentiate(_) = opts.velocity {
        return Err(DatasetError::InvalidOption {
            name: "velocity source",
            value: "differentiated".into(),
            hint: "a streaming read uses the velocities in the messages; import the recording \
                   with velocity differentiation (`capl import --differentiate`) and learn \
                   from the dataset instead",
        }
        .into());
    }
    let limit = std::fs::metadata(path)
        .map(|m| usize::try_from(m.len()).unwrap_or(usize::MAX))
        .unwrap_or(0)
        .max(CHUNK_LIMIT);
    let reach = match opts.glitches.policy {
        OutlierPolicy::Off => 0,
        _ => opts.glitches.window + opts.glitches.max_stretch + 1,
    };
    let mut st = State {
        path,
        opts,
        n: names.len(),
        names,
        limit,
        reach,
        channels: Channels::default(),
        kinds: Vec::new(),
        report: StreamReport::default(),
        loose: Raw::default(),
        buf: Raw::default(),
        left: 0,
        buf_index: 0,
        first_stamp: None,
        last_stamp: None,
        repeats: 0,
    };
    let mut acc = identity();
    let mut failed = None;
    let mut batch = |blocks: &[JointBlock<'_>]| {
        let parts: Vec<std::result::Result<A, E>> = blocks
            .par_iter()
            .map(|block| {
                let mut a = identity();
                fold(&mut a, block)?;
                Ok(a)
            })
            .collect();
        for p in parts {
            match p {
                Ok(a) => merge(&mut acc, a),
                Err(e) => {
                    failed = Some(e);
                    return false;
                }
            }
        }
        true
    };
    let read = st.read(&mut batch);
    let streamed = match read {
        Ok(streamed) => streamed,
        Err(Failure::Dataset(e)) => return Err(e.into()),
        Err(Failure::Fold) => return Err(failed.unwrap_or_else(|| stopped().into())),
    };
    if let (Some((saved, calculated)), true) = (
        streamed.data_crc_mismatch,
        st.report.skipped_chunks.is_empty(),
    ) {
        return Err(DatasetError::Corrupt {
            path: path.to_owned(),
            what: "data section",
            offset: std::fs::metadata(path).map_or(0, |m| m.len()),
            saved,
            calculated,
        }
        .into());
    }
    st.report.truncation = streamed.truncation;
    st.check_complete()?;
    Ok((acc, st.report))
}

/// A recording read into memory by the streaming reader (every block concatenated): what
/// [`fold_joint_states`] hands a fold, as one demonstration. For tests and small files; the
/// name is the file stem.
///
/// # Errors
/// As [`fold_joint_states`].
pub fn read_joint_states(path: &Path, opts: &Ros2Import) -> Result<(Demonstration, StreamReport)> {
    let (parts, report) = fold_joint_states(
        path,
        opts,
        || (Vec::new(), Vec::new(), Vec::new()),
        |a: &mut (Vec<u64>, Vec<f64>, Vec<f64>), b: &JointBlock<'_>| -> Result<()> {
            a.0.extend_from_slice(b.stamps);
            a.1.extend_from_slice(b.q);
            a.2.extend_from_slice(b.u);
            Ok(())
        },
        |a, b| {
            a.0.extend(b.0);
            a.1.extend(b.1);
            a.2.extend(b.2);
        },
    )?;
    let name = path
        .file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
    let names = opts.joint_names.clone().unwrap_or_default();
    let demo = Demonstration::new(
        name,
        names,
        parts.0,
        parts.1,
        parts.2,
        crate::VelocitySource::Measured,
    )?;
    Ok((demo, report))
}

/// The caller's fold of a run of consecutive blocks (in parallel, each into a fresh
/// accumulator) and their merge, in order, into its running result; `false` when the caller's
/// fold failed (the caller keeps its error). Behind a trait object, the reading engine is
/// compiled once, here, rather than once for every fold of every caller.
type FoldBatch<'f> = dyn FnMut(&[JointBlock<'_>]) -> bool + 'f;

/// Why the read stopped: the data, or the caller's fold (whose error the caller kept).
enum Failure {
    Dataset(DatasetError),
    Fold,
}

impl From<DatasetError> for Failure {
    fn from(e: DatasetError) -> Self {
        Self::Dataset(e)
    }
}

/// A chunk record copied out of the file reader's buffer.
struct OwnedChunk {
    index: usize,
    header: mcap::records::ChunkHeader,
    data: Vec<u8>,
    offset: u64,
    length: u64,
}

/// What the file walk hands on, in file order: chunks whole, and the records outside chunks
/// the read uses (schemas, channels, messages).
enum Walked {
    Chunk(OwnedChunk),
    Record(Record<'static>),
}

/// What [`State::passable`] found.
#[derive(Default)]
struct Passable {
    /// The joint topic's channels.
    joint: Vec<u16>,
    /// Start offsets of the chunks to pass over.
    chunks: std::collections::HashSet<u64>,
}

/// Chunks with their parallel decodes, in file order.
type Batch = Vec<(OwnedChunk, std::result::Result<Decoded, ChunkError>)>;

/// Raw samples (before glitch filtering), sample-major, with the chunk each came from.
#[derive(Debug, Default)]
struct Raw {
    stamps: Vec<u64>,
    q: Vec<f64>,
    v: Vec<f64>,
    chunk: Vec<Option<usize>>,
}

impl Raw {
    fn len(&self) -> usize {
        self.stamps.len()
    }

    fn append(&mut self, other: &Raw) {
        self.stamps.extend_from_slice(&other.stamps);
        self.q.extend_from_slice(&other.q);
        self.v.extend_from_slice(&other.v);
        self.chunk.extend_from_slice(&other.chunk);
    }

    fn clear(&mut self) {
        self.stamps.clear();
        self.q.clear();
        self.v.clear();
        self.chunk.clear();
    }

    /// Removes the first `k` samples.
    fn drain_front(&mut self, k: usize, n: usize) {
        self.stamps.drain(..k);
        self.q.drain(..k * n);
        self.v.drain(..k * n);
        self.chunk.drain(..k);
    }
}

/// Buffers handed back once used (chunk bodies copied out by the walk, decoded samples), so
/// that the next chunk is written into memory already mapped: fresh buffers of a few
/// megabytes each cost page faults and zeroing by the kernel on every chunk.
#[derive(Default)]
struct Recycled {
    bodies: Shelf<Vec<u8>>,
    raws: Shelf<Raw>,
}

/// Buffers of each kind [`Recycled`] keeps: about as many as are in use at once.
const RECYCLED: usize = BATCH_CHUNKS * (BATCHES_AHEAD + 2);

/// Up to [`RECYCLED`] buffers of one kind, shared by the walk and the decoding tasks.
struct Shelf<T>(std::sync::Mutex<Vec<T>>);

impl<T> Default for Shelf<T> {
    fn default() -> Self {
        Self(std::sync::Mutex::new(Vec::new()))
    }
}

impl<T: Default> Shelf<T> {
    /// A buffer put back earlier, or a new one.
    fn take(&self) -> T {
        self.0
            .lock()
            .ok()
            .and_then(|mut b| b.pop())
            .unwrap_or_default()
    }

    fn put(&self, v: T) {
        if let Ok(mut b) = self.0.lock()
            && b.len() < RECYCLED
        {
            b.push(v);
        }
    }
}

impl Recycled {
    /// An empty buffer for a chunk body.
    fn body(&self) -> Vec<u8> {
        let mut v = self.bodies.take();
        v.clear();
        v
    }

    fn put_body(&self, v: Vec<u8>) {
        if v.capacity() > 0 {
            self.bodies.put(v);
        }
    }

    /// Empty sample buffers.
    fn raw(&self) -> Raw {
        let mut r = self.raws.take();
        r.clear();
        r
    }

    fn put_raw(&self, r: Raw) {
        if r.stamps.capacity() > 0 {
            self.raws.put(r);
        }
    }
}

/// One chunk's decode.
struct Decoded {
    raw: Raw,
    other: usize,
    fallbacks: usize,
    /// Schema and channel records of the chunk, in order.
    defs: Vec<Record<'static>>,
    /// Messages on channels the decode did not know (defined in an earlier chunk of the same
    /// batch): the chunk is decoded again, in order.
    unresolved: bool,
}

/// Decodes JointState messages into chain order.
struct Decoder {
    /// Joints in chain order.
    n: usize,
    joints: JointAccumulator,
    buffers: JointStateBuffers,
    fallbacks: usize,
    /// The chunk index per sample, filled by [`finish`](Self::finish) (kept for its room).
    chunk: Vec<Option<usize>>,
}

impl Decoder {
    /// A decoder writing into the (empty) buffers of `into`.
    fn new(names: &[String], into: Raw) -> Self {
        let mut joints = JointAccumulator::new(Some(names.to_vec()));
        (joints.stamps, joints.q, joints.v) = (into.stamps, into.q, Some(into.v));
        Self {
            n: names.len(),
            joints,
            buffers: JointStateBuffers::default(),
            fallbacks: 0,
            chunk: into.chunk,
        }
    }

    /// Room for `samples` more samples.
    fn reserve(&mut self, samples: usize) {
        let n = self.n;
        self.joints.stamps.reserve(samples);
        self.joints.q.reserve(samples * n);
        if let Some(v) = self.joints.v.as_mut() {
            v.reserve(samples * n);
        }
    }

    fn message(
        &mut self,
        path: &Path,
        opts: &Ros2Import,
        index: usize,
        log_time: u64,
        data: &[u8],
    ) -> Result<()> {
        self.buffers
            .decode(data)
            .map_err(|message| DatasetError::Decode {
                path: path.to_owned(),
                topic: opts.joint_topic.clone(),
                schema: JOINT_STATE.to_owned(),
                index,
                log_time_ns: log_time,
                message,
            })?;
        let stamp = stamp_of(
            self.buffers.stamp,
            log_time,
            opts.time_source,
            &mut self.fallbacks,
        );
        self.joints
            .push(path, &opts.joint_topic, index, stamp, &self.buffers)
    }

    /// The samples, with velocities required; `base` is the index of the first message
    /// among the recording's joint messages.
    fn finish(
        self,
        path: &Path,
        opts: &Ros2Import,
        base: usize,
        chunk: Option<usize>,
    ) -> Result<Raw> {
        let JointAccumulator { stamps, q, v, .. } = self.joints;
        let Some(v) = v else {
            return Err(DatasetError::JointState {
                path: path.to_owned(),
                topic: opts.joint_topic.clone(),
                index: base,
                problem: "has no velocities: a streaming read uses the recorded velocities; \
                          import the recording with velocity differentiation and learn from \
                          the dataset"
                    .into(),
            });
        };
        let mut chunks = self.chunk;
        chunks.clear();
        chunks.resize(stamps.len(), chunk);
        Ok(Raw {
            stamps,
            q,
            v,
            chunk: chunks,
        })
    }
}

/// The kind of channel `id` (its type checked when it is the joint topic), cached in `kinds`.
fn classify(
    channels: &Channels,
    kinds: &mut Vec<Kind>,
    id: u16,
    path: &Path,
    opts: &Ros2Import,
) -> Result<Kind> {
    let i = usize::from(id);
    if kinds.len() <= i {
        kinds.resize(i + 1, Kind::Unknown);
    }
    if kinds[i] != Kind::Unknown {
        return Ok(kinds[i]);
    }
    let Some(ch) = channels.channels.get(&id) else {
        return Ok(Kind::Unknown);
    };
    kinds[i] = if ch.topic == opts.joint_topic {
        if !same_type(&ch.schema, JOINT_STATE) || ch.encoding != "cdr" {
            return Err(DatasetError::Topic {
                path: path.to_owned(),
                topic: ch.topic.clone(),
                problem: format!(
                    "has type {} ({} encoding), expected {JOINT_STATE} (cdr)",
                    ch.schema, ch.encoding
                ),
                available: channels.listing(),
            });
        }
        Kind::Joint
    } else {
        Kind::Other
    };
    Ok(kinds[i])
}

/// What one chunk decode needs to know.
struct ChunkContext<'a> {
    path: &'a Path,
    opts: &'a Ros2Import,
    names: &'a [String],
    limit: usize,
    /// The most joint messages a chunk has held so far: the room a decode makes at once.
    per_chunk: std::sync::atomic::AtomicUsize,
    recycled: Recycled,
}

/// Decodes one chunk with the channels known before it (`channels`, `kinds`), the chunk's own
/// definitions applied as they come; `base` is the index of its first joint message.
fn decode_chunk(
    cx: &ChunkContext<'_>,
    channels: &Channels,
    kinds: &[Kind],
    chunk: &OwnedChunk,
    base: usize,
) -> std::result::Result<Decoded, ChunkError> {
    let mut reader = ChunkReader::new(cx.limit);
    let mut own: Option<Channels> = None;
    let mut kinds = kinds.to_vec();
    let mut dec = Decoder::new(cx.names, cx.recycled.raw());
    let room = cx.per_chunk.load(std::sync::atomic::Ordering::Relaxed);
    dec.reserve(room + room / 16);
    let (mut other, mut unresolved, mut messages) = (0usize, false, 0usize);
    let mut defs = Vec::new();
    let mut records = 0usize;
    reader.read(&chunk.header, &chunk.data, &mut records, &mut |item| {
        let Item::Record(rec) = item else {
            return Ok(());
        };
        if matches!(rec, Record::Schema { .. } | Record::Channel(_)) {
            own.get_or_insert_with(|| channels.clone()).note(&rec);
            defs.push(rec.into_owned());
            return Ok(());
        }
        let Record::Message { header, data } = rec else {
            return Ok(());
        };
        let known = own.as_ref().unwrap_or(channels);
        match classify(known, &mut kinds, header.channel_id, cx.path, cx.opts)? {
            Kind::Joint => {
                dec.message(cx.path, cx.opts, base + messages, header.log_time, &data)?;
                messages += 1;
            }
            Kind::Unknown => unresolved = true,
            _ => other += 1,
        }
        Ok(())
    })?;
    cx.per_chunk
        .fetch_max(messages, std::sync::atomic::Ordering::Relaxed);
    let fallbacks = dec.fallbacks;
    let raw = dec
        .finish(cx.path, cx.opts, base, Some(chunk.index))
        .map_err(ChunkError::Callback)?;
    Ok(Decoded {
        raw,
        other,
        fallbacks,
        defs,
        unresolved,
    })
}

/// Decodes a batch of chunks in parallel with the channels known before it. The data of a
/// chunk decoded cleanly is dropped.
fn decode_batch(cx: &ChunkContext<'_>, channels: &Channels, chunks: Vec<OwnedChunk>) -> Batch {
    let decoded: Vec<_> = chunks
        .par_iter()
        .map(|c| decode_chunk(cx, channels, &[], c, 0))
        .collect();
    chunks
        .into_iter()
        .zip(decoded)
        .map(|(mut c, d)| {
            if matches!(&d, Ok(d) if !d.unresolved) {
                cx.recycled.put_body(std::mem::take(&mut c.data));
            }
            (c, d)
        })
        .collect()
}

/// The next decode from the tasks: waited for, running the pool's other tasks meanwhile when
/// this is one of the pool's threads (the task awaited may be queued behind this one).
fn next_result<T>(rx: &std::sync::mpsc::Receiver<T>) -> Option<T> {
    use std::sync::mpsc::{RecvTimeoutError, TryRecvError};
    loop {
        match rx.try_recv() {
            Ok(v) => return Some(v),
            Err(TryRecvError::Disconnected) => return None,
            Err(TryRecvError::Empty) => {}
        }
        match rayon::yield_now() {
            Some(rayon::Yield::Executed) => {}
            None => return rx.recv().ok(),
            Some(rayon::Yield::Idle) => {
                match rx.recv_timeout(std::time::Duration::from_micros(50)) {
                    Ok(v) => return Some(v),
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => return None,
                }
            }
        }
    }
}

/// The streaming read's state between chunks.
struct State<'a> {
    path: &'a Path,
    opts: &'a Ros2Import,
    names: Vec<String>,
    n: usize,
    limit: usize,
    /// How far glitch detection looks on either side of a sample.
    reach: usize,
    channels: Channels,
    kinds: Vec<Kind>,
    report: StreamReport,
    /// Decoded samples of messages outside chunks, not yet appended.
    loose: Raw,
    /// Decoded samples: `left` already filtered (context), then those not yet filtered.
    buf: Raw,
    left: usize,
    /// Index (among the recording's joint messages) of `buf`'s first sample.
    buf_index: usize,
    first_stamp: Option<u64>,
    last_stamp: Option<u64>,
    repeats: usize,
}

/// A stage's placeholder error once the stage after it has stopped (that stage's own error
/// is the one returned).
fn stopped() -> DatasetError {
    DatasetError::InvalidOption {
        name: "read",
        value: String::new(),
        hint: "the read stopped",
    }
}

impl State<'_> {
    fn what(&self) -> String {
        format!("{}: {}", self.path.display(), self.opts.joint_topic)
    }

    /// The chunks this read can pass over undecompressed, from the file's summary (when it
    /// has a sound one): those whose index lists messages, none on the joint topic's
    /// channels. The summary's schemas and channels are noted first, so a passed chunk's
    /// definitions are known all the same. A file written one topic after another (a capl
    /// dataset: one demonstration after another) is then read in about the time of its own
    /// topic's chunks.
    fn passable(&mut self) -> Passable {
        let Some(summary) = crate::stream::read_summary(self.path) else {
            return Passable::default();
        };
        for rec in &summary.defs {
            self.channels.note(rec);
        }
        let joint: Vec<u16> = self
            .channels
            .channels
            .iter()
            .filter(|(_, c)| c.topic == self.opts.joint_topic)
            .map(|(&id, _)| id)
            .collect();
        if joint.is_empty() {
            return Passable::default();
        }
        let chunks = summary
            .chunks
            .into_iter()
            .filter(|(_, ids)| !ids.is_empty() && !ids.iter().any(|id| joint.contains(id)))
            .map(|(offset, _)| offset)
            .collect();
        Passable { joint, chunks }
    }

    /// The read as stages running at once: the file walk (a thread of its own, copying chunk
    /// records out of the file, a few chunks ahead through a bounded channel), the parallel
    /// decode of a batch of chunks, and, meanwhile, the sequencing of the batch before it
    /// (in file order: checks, glitch filtering, the fold), both on the current rayon pool.
    /// When this stops, the channel closes and the walk stops too.
    fn read(&mut self, fold: &mut FoldBatch<'_>) -> std::result::Result<Streamed, Failure> {
        let names = self.names.clone();
        let cx = ChunkContext {
            path: self.path,
            opts: self.opts,
            names: &names,
            limit: self.limit,
            per_chunk: std::sync::atomic::AtomicUsize::new(0),
            recycled: Recycled::default(),
        };
        let recycled = &cx.recycled;
        let passable = &self.passable();
        let (walked_tx, walked_rx) = std::sync::mpsc::sync_channel::<Walked>(2);
        let (walked, sequenced) = std::thread::scope(|s| {
            let walker = s.spawn(move || {
                let mut next = 0usize;
                // Chunks passed over, and the messages their indexes list.
                let (mut passed, mut passed_messages) = (0usize, 0usize);
                // The last chunk was passed over: its message indexes follow.
                let mut passing: Option<u64> = None;
                let streamed = for_each_item(cx.path, |item| {
                    let walked = match item {
                        Item::Chunk(c) if passable.chunks.contains(&c.offset) => {
                            next += 1;
                            passed += 1;
                            passing = Some(c.offset);
                            return Ok(());
                        }
                        Item::MessageIndex {
                            channel_id,
                            messages,
                        } => {
                            if let Some(offset) = passing {
                                if messages > 0 && passable.joint.contains(&channel_id) {
                                    return Err(DatasetError::NotMcap {
                                        path: cx.path.to_owned(),
                                        message: format!(
                                            "the summary's index says the chunk at byte \
                                             {offset} holds no message on {}, but the chunk's \
                                             own message index lists {messages}: the file \
                                             contradicts itself; recopy it from its source",
                                            cx.opts.joint_topic
                                        ),
                                    });
                                }
                                passed_messages += messages;
                            }
                            return Ok(());
                        }
                        Item::Chunk(c) => {
                            passing = None;
                            next += 1;
                            let mut data = recycled.body();
                            data.extend_from_slice(c.data);
                            Walked::Chunk(OwnedChunk {
                                index: next - 1,
                                header: c.header,
                                data,
                                offset: c.offset,
                                length: c.length,
                            })
                        }
                        Item::Record(
                            rec @ (Record::Schema { .. }
                            | Record::Channel(_)
                            | Record::Message { .. }),
                        ) => {
                            passing = None;
                            Walked::Record(rec.into_owned())
                        }
                        Item::Record(_) | Item::Skipped => {
                            passing = None;
                            return Ok(());
                        }
                    };
                    walked_tx.send(walked).map_err(|_| stopped())
                })?;
                Ok::<_, DatasetError>((streamed, passed, passed_messages))
            });
            let sequenced = self.pipeline(&cx, &walked_rx, fold);
            // Closed before the walk is joined: a walk still sending then stops.
            drop(walked_rx);
            let walked = walker
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            (walked, sequenced)
        });
        sequenced?;
        let (streamed, passed, passed_messages) = walked?;
        self.report.chunks_passed += passed;
        self.report.other_messages += passed_messages;
        self.flush_loose(fold)?;
        self.filter(true, fold)?;
        Ok(streamed)
    }

    /// Batches of up to [`BATCH_CHUNKS`] chunks (a record outside chunks ends a batch),
    /// each decoded by a task of its own on the current rayon pool, up to
    /// [`BATCHES_AHEAD`] of them ahead of the sequencing (one, until the first batch's
    /// channel definitions are known); batches and records are sequenced in file order.
    fn pipeline(
        &mut self,
        cx: &ChunkContext<'_>,
        walked: &std::sync::mpsc::Receiver<Walked>,
        fold: &mut FoldBatch<'_>,
    ) -> std::result::Result<(), Failure> {
        type Decodes = std::thread::Result<Batch>;
        let (done_tx, done_rx) = std::sync::mpsc::channel::<(usize, Decodes)>();
        rayon::in_place_scope(|s| {
            // The channels as the decode knows them: from the records outside chunks and the
            // batches sequenced so far (the sequencing keeps its own).
            let mut channels = self.channels.clone();
            let mut queue: std::collections::VecDeque<Option<Record<'static>>> =
                std::collections::VecDeque::new();
            let mut done: std::collections::BTreeMap<usize, Decodes> = Default::default();
            let (mut spawned, mut sequenced, mut walk_ended) = (0usize, 0usize, false);
            loop {
                let ahead = if sequenced == 0 { 1 } else { BATCHES_AHEAD };
                // The queue too is bounded: an unchunked file is all records.
                while !walk_ended && spawned - sequenced < ahead && queue.len() <= ahead {
                    let mut chunks = Vec::with_capacity(BATCH_CHUNKS);
                    let mut record = None;
                    while chunks.len() < BATCH_CHUNKS {
                        match walked.recv() {
                            Ok(Walked::Chunk(c)) => chunks.push(c),
                            Ok(Walked::Record(rec)) => {
                                record = Some(rec);
                                break;
                            }
                            Err(_) => {
                                walk_ended = true;
                                break;
                            }
                        }
                    }
                    if !chunks.is_empty() {
                        let (known, tx, id) = (channels.clone(), done_tx.clone(), spawned);
                        s.spawn(move |_| {
                            let decoded =
                                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                                    decode_batch(cx, &known, chunks)
                                }));
                            let _ = tx.send((id, decoded));
                        });
                        spawned += 1;
                        queue.push_back(None);
                    }
                    if let Some(rec) = record {
                        channels.note(&rec);
                        queue.push_back(Some(rec));
                    }
                }
                debug_assert!(queue.len() <= BATCHES_AHEAD + 1, "{} queued", queue.len());
                match queue.pop_front() {
                    None => return Ok(()),
                    Some(Some(rec)) => {
                        self.loose(&rec)?;
                        if self.loose.len() >= BLOCK_SAMPLES {
                            self.flush_loose(fold)?;
                        }
                    }
                    Some(None) => {
                        let batch = loop {
                            if let Some(b) = done.remove(&sequenced) {
                                break b;
                            }
                            // A sender is held here, so the channel cannot close.
                            let Some((id, b)) = next_result(&done_rx) else {
                                return Err(Failure::Dataset(stopped()));
                            };
                            done.insert(id, b);
                        };
                        let batch = batch.unwrap_or_else(|panic| std::panic::resume_unwind(panic));
                        for (_, d) in &batch {
                            if let Ok(d) = d {
                                for rec in &d.defs {
                                    channels.note(rec);
                                }
                            }
                        }
                        sequenced += 1;
                        self.sequence(batch, cx, fold)?;
                    }
                }
            }
        })
    }

    /// A record outside any chunk.
    fn loose(&mut self, rec: &Record<'_>) -> Result<()> {
        if self.channels.note(rec) {
            return Ok(());
        }
        let Record::Message { header, data } = rec else {
            return Ok(());
        };
        match classify(
            &self.channels,
            &mut self.kinds,
            header.channel_id,
            self.path,
            self.opts,
        )? {
            Kind::Joint => {}
            _ => {
                self.report.other_messages += 1;
                return Ok(());
            }
        }
        // Every chunk before this record has been appended (a record ends a batch).
        let base = self.report.joint_messages + self.loose.len();
        let mut dec = Decoder::new(&self.names, Raw::default());
        dec.message(self.path, self.opts, base, header.log_time, data)?;
        self.report.stamp_fallbacks += dec.fallbacks;
        let raw = dec.finish(self.path, self.opts, base, None)?;
        self.loose.append(&raw);
        Ok(())
    }

    /// Appends the loose samples decoded so far.
    fn flush_loose(&mut self, fold: &mut FoldBatch<'_>) -> std::result::Result<(), Failure> {
        if self.loose.len() == 0 {
            return Ok(());
        }
        let raw = std::mem::take(&mut self.loose);
        self.push_raw(&raw, fold)
    }

    /// Takes a batch's decodes in file order: a chunk whose parallel decode lacked a channel
    /// definition or failed is decoded again here, in order (so that an error names the
    /// right message), then its samples are appended.
    fn sequence(
        &mut self,
        mut batch: Batch,
        cx: &ChunkContext<'_>,
        fold: &mut FoldBatch<'_>,
    ) -> std::result::Result<(), Failure> {
        self.flush_loose(fold)?;
        // Chunks that met a channel their decode did not know yet (defined earlier in the
        // file than the decode saw): decoded again in parallel, each with the definitions
        // before it.
        let mut again = Vec::new();
        let mut known = self.channels.clone();
        for (k, (_, d)) in batch.iter().enumerate() {
            if let Ok(d) = d {
                if d.unresolved {
                    again.push((k, known.clone()));
                }
                for rec in &d.defs {
                    known.note(rec);
                }
            }
        }
        let redone: Vec<_> = again
            .par_iter()
            .map(|(k, known)| (*k, decode_chunk(cx, known, &self.kinds, &batch[*k].0, 0)))
            .collect();
        for (k, d) in redone {
            batch[k].1 = d;
        }
        for (c, d) in batch {
            let base = self.report.joint_messages;
            let d = match d {
                Ok(d) if !d.unresolved => Ok(d),
                _ => {
                    let cx = ChunkContext {
                        path: self.path,
                        opts: self.opts,
                        names: &self.names,
                        limit: self.limit,
                        per_chunk: std::sync::atomic::AtomicUsize::new(0),
                        recycled: Recycled::default(),
                    };
                    decode_chunk(&cx, &self.channels, &self.kinds, &c, base)
                }
            };
            let d = match d {
                Ok(d) => d,
                Err(ChunkError::Callback(e)) => {
                    return Err(Failure::Dataset(DatasetError::Chunk {
                        path: self.path.to_owned(),
                        chunk: c.index,
                        offset: c.offset,
                        source: Box::new(e),
                    }));
                }
                Err(e) if self.opts.skip_damaged_chunks => {
                    self.report.skipped_chunks.push(SkippedChunk {
                        offset: c.offset,
                        length: c.length,
                        error: e.to_string(),
                    });
                    continue;
                }
                Err(ChunkError::Crc { saved, calculated }) => {
                    return Err(Failure::Dataset(DatasetError::Corrupt {
                        path: self.path.to_owned(),
                        what: "chunk",
                        offset: c.offset,
                        saved,
                        calculated,
                    }));
                }
                Err(e) => {
                    return Err(Failure::Dataset(DatasetError::NotMcap {
                        path: self.path.to_owned(),
                        message: format!(
                            "chunk {} at byte {} ({} bytes): {e}; recopy the file, or skip \
                             damaged chunks",
                            c.index, c.offset, c.length
                        ),
                    }));
                }
            };
            for rec in &d.defs {
                self.channels.note(rec);
            }
            self.report.chunks += 1;
            self.report.other_messages += d.other;
            self.report.stamp_fallbacks += d.fallbacks;
            self.push_raw(&d.raw, fold)?;
            cx.recycled.put_raw(d.raw);
            cx.recycled.put_body(c.data);
        }
        Ok(())
    }

    /// Appends decoded samples (order and stuck-clock checked across chunks), filtering
    /// every full stretch.
    fn push_raw(
        &mut self,
        raw: &Raw,
        fold: &mut FoldBatch<'_>,
    ) -> std::result::Result<(), Failure> {
        let base = self.report.joint_messages;
        for (k, &t) in raw.stamps.iter().enumerate() {
            if let Some(last) = self.last_stamp {
                let index = base + k;
                if t < last {
                    return Err(Failure::Dataset(DatasetError::NonMonotonicTime {
                        what: self.what(),
                        index,
                        time_ns: t,
                        previous_ns: last,
                    }));
                }
                self.repeats = if t == last { self.repeats + 1 } else { 0 };
                if self.repeats + 1 >= STUCK_CLOCK_MESSAGES {
                    return Err(Failure::Dataset(DatasetError::StuckClock {
                        what: self.what(),
                        index,
                        time_ns: t,
                        messages: self.repeats + 1,
                    }));
                }
            }
            self.last_stamp = Some(t);
        }
        if self.first_stamp.is_none() {
            self.first_stamp = raw.stamps.first().copied();
        }
        let n = self.n;
        for (field, x) in [("position", &raw.q), ("velocity", &raw.v)] {
            if let Some(k) = x.iter().position(|x| !x.is_finite()) {
                let t0 = self.first_stamp.unwrap_or(0);
                return Err(Failure::Dataset(DatasetError::NonFinite {
                    what: self.what(),
                    field,
                    component: k % n,
                    index: base + k / n,
                    time_s: (raw.stamps[k / n] - t0) as f64 * 1e-9,
                    value: x[k],
                }));
            }
        }
        self.report.joint_messages += raw.len();
        self.buf.append(raw);
        if self.buf.len() >= self.left + STRETCH_SAMPLES + self.reach {
            self.filter(false, fold)?;
        }
        Ok(())
    }

    /// Glitch detection on the unfiltered part of `buf` (all of it at the end of the file,
    /// else all but the last `reach` samples, kept as its right-hand context), then the kept
    /// samples to the fold.
    fn filter(&mut self, eof: bool, fold: &mut FoldBatch<'_>) -> std::result::Result<(), Failure> {
        let (n, reach, l) = (self.n, self.reach, self.left);
        let total = self.buf.len();
        let core = if eof {
            total - l
        } else {
            total.saturating_sub(l + reach)
        };
        if core == 0 {
            return Ok(());
        }
        let b = &self.buf;
        let g = &self.opts.glitches;
        if g.policy == OutlierPolicy::Off {
            return self.fold_kept(l, core, None, fold);
        }
        let scales = GlitchScales::of(&b.stamps, &b.q, n);
        let t0 = self.first_stamp.unwrap_or(0);
        let buf_index = self.buf_index;
        // The whole recording in one stretch: one detection, exactly an import's.
        let piece = if eof && buf_index == 0 {
            core
        } else {
            PIECE_SAMPLES
        };
        let pieces: Vec<(usize, usize)> = (0..core)
            .step_by(piece)
            .map(|a| (l + a, l + (a + piece).min(core)))
            .collect();
        let found: Vec<(Vec<bool>, Vec<GlitchRange>)> = pieces
            .par_iter()
            .map(|&(a, e)| {
                let (lo, hi) = (a.saturating_sub(reach), (e + reach).min(total));
                let (flags, report) = find_glitches_scaled(
                    &b.stamps[lo..hi],
                    &b.q[lo * n..hi * n],
                    Some(&b.v[lo * n..hi * n]),
                    n,
                    g,
                    &scales,
                )?;
                let ranges = report
                    .ranges
                    .into_iter()
                    .filter_map(|r| {
                        let (first, last) = ((r.first + lo).max(a), (r.last + lo).min(e - 1));
                        (first <= last).then(|| GlitchRange {
                            first: buf_index + first,
                            last: buf_index + last,
                            start_s: (b.stamps[first] - t0) as f64 * 1e-9,
                            end_s: (b.stamps[last] - t0) as f64 * 1e-9,
                            ..r
                        })
                    })
                    .collect();
                Ok((flags[a - lo..e - lo].to_vec(), ranges))
            })
            .collect::<Result<_>>()?;
        let keep_all = g.policy == OutlierPolicy::Keep;
        let mut keep = Vec::with_capacity(core);
        let mut ranges = Vec::new();
        for (flags, r) in found {
            ranges.extend(r);
            keep.extend(flags.iter().map(|&f| !f || keep_all));
        }
        let kept = keep.iter().filter(|&&k| k).count();
        for r in ranges {
            self.note_glitch(r)?;
        }
        self.report.glitches.dropped += core - kept;
        self.fold_kept(l, core, Some(keep.as_slice()), fold)
    }

    /// The samples `l..l + core` of `buf` that `keep` keeps (all without it) in blocks to the
    /// fold, then all but the last `reach` of the buffer dropped.
    fn fold_kept(
        &mut self,
        l: usize,
        core: usize,
        keep: Option<&[bool]>,
        fold: &mut FoldBatch<'_>,
    ) -> std::result::Result<(), Failure> {
        let (n, reach) = (self.n, self.reach);
        // Compacted when some were dropped, else straight from the buffer.
        let b = &self.buf;
        let compacted;
        let (stamps, q, v, chunk) = if let Some(keep) = keep.filter(|k| k.contains(&false)) {
            let kept = keep.iter().filter(|&&k| k).count();
            let mut c = Raw {
                stamps: Vec::with_capacity(kept),
                q: Vec::with_capacity(kept * n),
                v: Vec::with_capacity(kept * n),
                chunk: Vec::with_capacity(kept),
            };
            for k in (0..core).filter(|&k| keep[k]).map(|k| l + k) {
                c.stamps.push(b.stamps[k]);
                c.q.extend_from_slice(&b.q[k * n..(k + 1) * n]);
                c.v.extend_from_slice(&b.v[k * n..(k + 1) * n]);
                c.chunk.push(b.chunk[k]);
            }
            compacted = c;
            (
                &compacted.stamps[..],
                &compacted.q[..],
                &compacted.v[..],
                &compacted.chunk[..],
            )
        } else {
            (
                &b.stamps[l..l + core],
                &b.q[l * n..(l + core) * n],
                &b.v[l * n..(l + core) * n],
                &b.chunk[l..l + core],
            )
        };
        let first = self.report.samples;
        let blocks: Vec<JointBlock<'_>> = (0..stamps.len())
            .step_by(BLOCK_SAMPLES)
            .map(|a| {
                let e = (a + BLOCK_SAMPLES).min(stamps.len());
                JointBlock {
                    first: first + a,
                    chunk: chunk[a],
                    n,
                    stamps: &stamps[a..e],
                    q: &q[a * n..e * n],
                    u: &v[a * n..e * n],
                }
            })
            .collect();
        if !fold(&blocks) {
            return Err(Failure::Fold);
        }
        if let (Some(&a), Some(&z)) = (stamps.first(), stamps.last()) {
            let span = self.report.span_ns.get_or_insert((a, z));
            span.1 = z;
        }
        self.report.samples += stamps.len();
        // Keep `reach` filtered samples as the next stretch's left context.
        let drop = (l + core).saturating_sub(reach);
        self.buf.drain_front(drop, n);
        self.buf_index += drop;
        self.left = l + core - drop;
        Ok(())
    }

    fn note_glitch(&mut self, r: GlitchRange) -> Result<()> {
        use crate::glitch::GlitchKind;
        let count = r.last - r.first + 1;
        let what = self.what();
        let g = &mut self.report.glitches;
        match r.kind {
            GlitchKind::RepeatedStamp => g.repeated_stamps += count,
            GlitchKind::OverSpeed => g.over_speed += count,
            GlitchKind::Jump => g.jumps += count,
        }
        // A range cut by a piece boundary continues in the next piece.
        match g.ranges.last_mut() {
            Some(prev) if prev.kind == r.kind && prev.last + 1 == r.first => {
                prev.last = r.last;
                prev.end_s = r.end_s;
                if r.worst > prev.worst {
                    prev.worst = r.worst;
                    prev.joint = r.joint;
                }
            }
            _ => g.ranges.push(r),
        }
        if self.opts.glitches.policy == OutlierPolicy::Error {
            let r = &g.ranges[0];
            return Err(DatasetError::Glitch {
                what,
                kind: r.kind.name(),
                first: r.first,
                start_s: r.start_s,
                end_s: r.end_s,
                count: g.ranges.len(),
            });
        }
        Ok(())
    }

    /// The checks an import makes once the file is read.
    fn check_complete(&self) -> Result<()> {
        let topic = &self.opts.joint_topic;
        if !self.channels.channels.values().any(|c| &c.topic == topic) {
            let problem = match &self.report.truncation {
                None => "is missing".to_owned(),
                Some(t) => format!(
                    "is missing from the intact part (the file is damaged after byte {} of {}: {})",
                    t.offset, t.file_size, t.error
                ),
            };
            return Err(DatasetError::Topic {
                path: self.path.to_owned(),
                topic: topic.clone(),
                problem,
                available: self.channels.listing(),
            });
        }
        for samples in [self.report.joint_messages, self.report.samples] {
            if samples < 2 {
                return Err(DatasetError::TooFewSamples {
                    what: self.what(),
                    samples,
                    minimum: 2,
                });
            }
        }
        Ok(())
    }
}
