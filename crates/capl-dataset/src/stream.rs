//! Streaming MCAP record reader over a file: constant memory (one decompressed chunk at a
//! time), tolerant of recordings cut off by a crash.

use std::fs::File;
use std::io::Read;
use std::path::Path;

use mcap::McapError;
use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{DatasetError, Result};

/// Largest decompressed chunk read from a file smaller than this (64 MiB; rosbag2 writes
/// chunks of about 768 KiB).
pub(crate) const CHUNK_LIMIT: usize = 64 << 20;

/// Where and why a damaged file stopped being readable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Truncation {
    /// Bytes of the file read when the reader stopped.
    pub offset: u64,
    /// File size.
    pub file_size: u64,
    /// What the MCAP reader reported (e.g. an unexpected end of file inside a chunk).
    pub error: String,
}

/// A chunk left out by an import with [`crate::Ros2Import::skip_damaged_chunks`]: its
/// checksum did not match, or it could not be decompressed or parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SkippedChunk {
    /// Where the chunk record starts in the file.
    pub offset: u64,
    /// Its length in bytes (opcode and length prefix included).
    pub length: u64,
    /// Why it was skipped.
    pub error: String,
}

/// What [`for_each_record`] read besides the records.
#[derive(Debug, Default)]
pub(crate) struct Streamed {
    /// Set when the file is damaged after at least one record (the records before it were
    /// delivered).
    pub(crate) truncation: Option<Truncation>,
    /// Chunks skipped (only when asked to skip damaged chunks), in file order.
    pub(crate) skipped: Vec<SkippedChunk>,
    /// With chunks handed over unread ([`for_each_item`]): the data section's CRC did not
    /// match (`saved`, `calculated`), which the caller judges once it has read the chunks.
    pub(crate) data_crc_mismatch: Option<(u32, u32)>,
}

/// What [`for_each_record`] hands its function, in file order.
pub(crate) enum Item<'a> {
    /// A record (chunks flattened).
    Record(Record<'a>),
    /// A chunk was left out here.
    Skipped,
    /// A whole chunk record, not yet decompressed or checked ([`for_each_item`] only).
    Chunk(RawChunk<'a>),
    /// A Message Index record (they follow the chunk they index): its channel and how many
    /// messages of it the chunk holds ([`for_each_item`] only).
    MessageIndex {
        /// The channel.
        channel_id: u16,
        /// Its messages in the chunk.
        messages: usize,
    },
}

/// A chunk record as stored: header, compressed records, and where it is in the file.
pub(crate) struct RawChunk<'a> {
    pub(crate) header: mcap::records::ChunkHeader,
    pub(crate) data: &'a [u8],
    /// Where the chunk record starts in the file.
    pub(crate) offset: u64,
    /// Its length in bytes (opcode and length prefix included).
    pub(crate) length: u64,
}

/// Calls `f` on every record of the MCAP file at `path`, chunks decompressed and flattened, in
/// file order, each chunk's CRC checked before its records are delivered (and the data and
/// summary sections' when the file is complete).
///
/// With `skip_damaged_chunks`, a chunk that fails its CRC or cannot be decoded is left out and
/// listed instead of failing the read; the data-section CRC, which then cannot match, ends the
/// read at the end of the data section (the summary, which an import does not use, is not
/// read).
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::EmptyFile`], [`DatasetError::NotMcap`] when nothing
/// could be read, [`DatasetError::Corrupt`] on a checksum mismatch, or the first error `f`
/// returns.
pub(crate) fn for_each_record(
    path: &Path,
    skip_damaged_chunks: bool,
    mut f: impl FnMut(Item<'_>) -> Result<()>,
) -> Result<Streamed> {
    walk(path, skip_damaged_chunks, false, &mut f)
}

/// As [`for_each_record`], but chunks are handed over whole ([`Item::Chunk`]), for the caller
/// to decompress and check (e.g. in parallel, with [`ChunkReader`]); records outside chunks
/// are delivered as records. A data-section CRC mismatch is reported in
/// [`Streamed::data_crc_mismatch`] instead of failing, since only the caller knows whether a
/// damaged chunk explains it.
pub(crate) fn for_each_item(
    path: &Path,
    mut f: impl FnMut(Item<'_>) -> Result<()>,
) -> Result<Streamed> {
    walk(path, false, true, &mut f)
}

/// The walk behind both, compiled once (the callback behind a trait object: one indirect call
/// per record).
fn walk(
    path: &Path,
    skip_damaged_chunks: bool,
    emit_chunks: bool,
    f: &mut dyn FnMut(Item<'_>) -> Result<()>,
) -> Result<Streamed> {
    let io = |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    };
    // Checked before opening: opening a named pipe blocks until something writes to it.
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(DatasetError::NotMcap {
            path: path.to_owned(),
            message: "not a regular file (a directory, pipe or device)".into(),
        });
    }
    let raw = File::open(path).map_err(io)?;
    let file_size = meta.len();
    // Buffered: the reader asks for a record header (9 bytes) at a time between chunks.
    let mut file = std::io::BufReader::with_capacity(1 << 16, raw);
    if file_size == 0 {
        return Err(DatasetError::EmptyFile {
            path: path.to_owned(),
        });
    }
    // No record is longer than the file, and no chunk decompresses to more than
    // `CHUNK_LIMIT` (or the file's size, if larger): a forged length cannot make the reader
    // allocate beyond that.
    let limit = usize::try_from(file_size)
        .unwrap_or(usize::MAX)
        .max(CHUNK_LIMIT);
    // Chunks are handed over whole and read by `chunks`, which checks each CRC (a zero CRC
    // means "not computed") before delivering any of the chunk's records.
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(limit)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true),
    );
    let mut chunks = ChunkReader::new(limit);
    let mut out = Streamed::default();
    let mut offset = 0u64;
    let mut records = 0usize;
    loop {
        let event = match reader.next_event() {
            None => return Ok(out),
            Some(Ok(ev)) => ev,
            Some(Err(e)) => {
                let corrupt = |what, saved, calculated| DatasetError::Corrupt {
                    path: path.to_owned(),
                    what,
                    offset,
                    saved,
                    calculated,
                };
                return match e {
                    // Expected once a chunk was left out; everything before was read.
                    McapError::BadDataCrc { .. } if !out.skipped.is_empty() => Ok(out),
                    McapError::BadDataCrc { saved, calculated } if emit_chunks => {
                        out.data_crc_mismatch = Some((saved, calculated));
                        Ok(out)
                    }
                    McapError::BadDataCrc { saved, calculated } => {
                        Err(corrupt("data section", saved, calculated))
                    }
                    McapError::BadSummaryCrc { saved, calculated } => {
                        Err(corrupt("summary section", saved, calculated))
                    }
                    e => {
                        out.truncation =
                            damaged(&mut file, path, records, offset, file_size, e.to_string())?;
                        Ok(out)
                    }
                };
            }
        };
        match event {
            LinearReadEvent::ReadRequest(n) => {
                let buf = reader.insert(n);
                let read = read_full(&mut file, buf).map_err(io)?;
                offset += read as u64;
                reader.notify_read(read);
            }
            // Opcode 0 is no record: zero bytes where a record should be are what a power loss
            // leaves after the last write; stop there instead of reading them 9 bytes at a time.
            LinearReadEvent::Record { opcode: 0, .. } => {
                out.truncation = damaged(
                    &mut file,
                    path,
                    records,
                    offset,
                    file_size,
                    "zero bytes where a record should start (a zero-filled tail)".into(),
                )?;
                return Ok(out);
            }
            // Message indexes (one per channel after every chunk): handed on with the chunks,
            // else counted, not parsed. Body: channel id (u16), then the byte length (u32) of
            // 16-byte entries (log time, offset).
            LinearReadEvent::Record {
                opcode: MESSAGE_INDEX,
                data,
            } => {
                records += 1;
                if emit_chunks && let Some((id, rest)) = data.split_first_chunk::<2>() {
                    let len = rest
                        .first_chunk::<4>()
                        .map_or(0, |b| u32::from_le_bytes(*b) as usize);
                    f(Item::MessageIndex {
                        channel_id: u16::from_le_bytes(*id),
                        messages: len / 16,
                    })?;
                }
            }
            LinearReadEvent::Record { data, opcode } => match mcap::parse_record(opcode, data) {
                Ok(Record::Chunk { header, data }) => {
                    let length = 9 + chunk_header_len(&header) + data.len() as u64;
                    let start = offset.saturating_sub(length);
                    if emit_chunks {
                        records += 1;
                        f(Item::Chunk(RawChunk {
                            header,
                            data: &data,
                            offset: start,
                            length,
                        }))?;
                        continue;
                    }
                    match chunks.read(&header, &data, &mut records, &mut *f) {
                        Ok(()) => {}
                        Err(ChunkError::Callback(e)) => return Err(e),
                        Err(e) if skip_damaged_chunks => {
                            chunks = ChunkReader::new(limit);
                            let chunk = SkippedChunk {
                                offset: start,
                                length,
                                error: e.to_string(),
                            };
                            f(Item::Skipped)?;
                            out.skipped.push(chunk);
                        }
                        Err(ChunkError::Crc { saved, calculated }) => {
                            return Err(DatasetError::Corrupt {
                                path: path.to_owned(),
                                what: "chunk",
                                offset: start,
                                saved,
                                calculated,
                            });
                        }
                        Err(ChunkError::Mcap(e)) => {
                            let e = format!(
                                "the chunk at byte {start} ({length} bytes) cannot be decoded: {e}"
                            );
                            out.truncation =
                                damaged(&mut file, path, records, start, file_size, e)?;
                            return Ok(out);
                        }
                    }
                }
                Ok(rec) => {
                    records += 1;
                    f(Item::Record(rec))?;
                }
                Err(e) => {
                    out.truncation =
                        damaged(&mut file, path, records, offset, file_size, e.to_string())?;
                    return Ok(out);
                }
            },
        }
    }
}

/// What a file's summary section says of its channels and chunks, read before the file is:
/// which chunks a reader of some topics can pass over undecompressed.
#[derive(Debug, Default)]
pub(crate) struct SummaryIndex {
    /// The summary's Schema and Channel records, in order.
    pub(crate) defs: Vec<Record<'static>>,
    /// Start offset of every indexed chunk, with the channels it has messages of.
    pub(crate) chunks: std::collections::HashMap<u64, Vec<u16>>,
}

/// Longest summary section read (a summary indexes chunks of about a megabyte each in
/// about 60 bytes: this is some terabytes of chunks).
const SUMMARY_LIMIT: u64 = 256 << 20;

/// The summary section of the MCAP file at `path`, when the file ends with a footer that
/// points to one, its CRC (when stored) matches, and every record of it parses; `None`
/// otherwise (a file cut off, written without a summary, or damaged there), which a reader
/// takes as "no index" and reads every chunk.
pub(crate) fn read_summary(path: &Path) -> Option<SummaryIndex> {
    use std::io::{Seek, SeekFrom};
    const FOOTER: u64 = 1 + 8 + 8 + 8 + 4;
    let mut file = File::open(path).ok()?;
    let size = file.metadata().ok()?.len();
    let tail = FOOTER + 8;
    if size < 8 + tail {
        return None;
    }
    file.seek(SeekFrom::Start(size - tail)).ok()?;
    let mut footer = [0u8; FOOTER as usize + 8];
    file.read_exact(&mut footer).ok()?;
    let (head, magic) = footer.split_at(FOOTER as usize);
    if magic != mcap::MAGIC || head[0] != 0x02 || head[1..9] != 20u64.to_le_bytes() {
        return None;
    }
    let u64_at = |at: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&head[at..at + 8]);
        u64::from_le_bytes(b)
    };
    let (start, crc) = (
        u64_at(9),
        u32::from_le_bytes([head[25], head[26], head[27], head[28]]),
    );
    let footer_at = size - tail;
    if start == 0 || start < 8 || start > footer_at || footer_at - start > SUMMARY_LIMIT {
        return None;
    }
    file.seek(SeekFrom::Start(start)).ok()?;
    let mut summary = vec![0u8; usize::try_from(footer_at - start).ok()?];
    file.read_exact(&mut summary).ok()?;
    if crc != 0 {
        let mut h = crc32fast::Hasher::new();
        h.update(&summary);
        h.update(&head[..25]);
        if h.finalize() != crc {
            return None;
        }
    }
    let mut index = SummaryIndex::default();
    let mut at = 0usize;
    while at < summary.len() {
        let prefix = summary.get(at..at + RECORD_PREFIX)?;
        let len = usize::try_from(u64::from_le_bytes(prefix[1..].try_into().ok()?)).ok()?;
        let body = summary.get(at + RECORD_PREFIX..(at + RECORD_PREFIX).checked_add(len)?)?;
        match mcap::parse_record(prefix[0], body).ok()? {
            rec @ (Record::Schema { .. } | Record::Channel(_)) => {
                index.defs.push(rec.into_owned());
            }
            Record::ChunkIndex(c) => {
                let channels = c.message_index_offsets.keys().copied().collect();
                index.chunks.insert(c.chunk_start_offset, channels);
            }
            _ => {}
        }
        at += RECORD_PREFIX + len;
    }
    Some(index)
}

/// Why a chunk could not be read.
pub(crate) enum ChunkError {
    /// Its CRC does not match its content.
    Crc { saved: u32, calculated: u32 },
    /// It cannot be decompressed or parsed.
    Mcap(String),
    /// The caller's function failed on one of its records.
    Callback(DatasetError),
}

impl std::fmt::Display for ChunkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Crc { saved, calculated } => write!(
                f,
                "chunk checksum mismatch (stored {saved:#010x}, computed {calculated:#010x})"
            ),
            Self::Mcap(e) => write!(f, "the chunk cannot be decoded: {e}"),
            Self::Callback(e) => write!(f, "{e}"),
        }
    }
}

pub(crate) fn chunk_header_len(h: &mcap::records::ChunkHeader) -> u64 {
    8 + 8 + 8 + 4 + 4 + h.compression.len() as u64 + 8
}

/// Reads the records of whole chunk records. Uncompressed and zstd chunks are read directly:
/// decompressed in one call into a buffer kept by the thread, the CRC checked, the record
/// framing checked, then the records delivered. Anything else (lz4 chunks, and any chunk the
/// direct read finds wrong before delivering a record) goes through the MCAP crate's sans-io
/// reader, so a damaged chunk is judged, and reported, exactly as that reader judges it.
pub(crate) struct ChunkReader {
    limit: usize,
    /// The sans-io reader, made when first needed and kept (its buffers and decompressors
    /// are reused).
    linear: Option<LinearReader>,
}

/// A thread's zstd context and decompression buffer, reused from chunk to chunk.
#[derive(Default)]
struct Scratch {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
    out: Vec<u8>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
}

/// The opcode of a Message Index record.
const MESSAGE_INDEX: u8 = 0x07;

/// Length of a record's opcode and length prefix.
const RECORD_PREFIX: usize = 9;

impl ChunkReader {
    pub(crate) fn new(limit: usize) -> Self {
        Self {
            limit,
            linear: None,
        }
    }

    /// Delivers the records of the chunk (`header`, compressed `data`) to `f`.
    pub(crate) fn read(
        &mut self,
        header: &mcap::records::ChunkHeader,
        data: &[u8],
        records: &mut usize,
        f: &mut dyn FnMut(Item<'_>) -> Result<()>,
    ) -> std::result::Result<(), ChunkError> {
        let direct = SCRATCH.with(|scratch| {
            let Ok(mut scratch) = scratch.try_borrow_mut() else {
                return None;
            };
            let bytes = match header.compression.as_str() {
                "" => data,
                "zstd" => {
                    let size = usize::try_from(header.uncompressed_size)
                        .ok()
                        .filter(|&n| n <= self.limit)?;
                    let Scratch { zstd, out } = &mut *scratch;
                    if zstd.is_none() {
                        *zstd = zstd::bulk::Decompressor::new().ok();
                    }
                    out.clear();
                    out.reserve(size);
                    let wrote = zstd.as_mut()?.decompress_to_buffer(data, out).ok()?;
                    if wrote != size {
                        return None;
                    }
                    // The whole buffer, taken so that records can borrow it while `f` runs.
                    let out = std::mem::take(out);
                    return Some(deliver(header, &out, records, f).map(|()| out));
                }
                _ => return None,
            };
            Some(deliver(header, bytes, records, f).map(|()| Vec::new()))
        });
        match direct {
            Some(Ok(out)) => {
                // The zstd buffer back to the thread (an uncompressed chunk used none).
                if out.capacity() > 0 {
                    SCRATCH.with(|scratch| {
                        if let Ok(mut scratch) = scratch.try_borrow_mut() {
                            scratch.out = out;
                        }
                    });
                }
                Ok(())
            }
            Some(Err(Delivery::Failed(e))) => Err(e),
            Some(Err(Delivery::NotDirect)) | None => self.read_linear(header, data, records, f),
        }
    }

    /// [`Self::read`] through the sans-io reader.
    fn read_linear(
        &mut self,
        header: &mcap::records::ChunkHeader,
        data: &[u8],
        records: &mut usize,
        f: &mut dyn FnMut(Item<'_>) -> Result<()>,
    ) -> std::result::Result<(), ChunkError> {
        let limit = self.limit;
        let reader = self.linear.get_or_insert_with(|| {
            LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_skip_start_magic(true)
                    .with_skip_end_magic(true)
                    .with_prevalidate_chunk_crcs(true)
                    .with_record_length_limit(limit),
            )
        });
        // The chunk record as it was in the file: opcode, length, header fields, data.
        let body = chunk_header_len(header) + data.len() as u64;
        let total = 9 + body as usize;
        let buf = reader.insert(total);
        let mut at = 0;
        let mut put = |bytes: &[u8]| {
            buf[at..at + bytes.len()].copy_from_slice(bytes);
            at += bytes.len();
        };
        put(&[0x06]);
        put(&body.to_le_bytes());
        put(&header.message_start_time.to_le_bytes());
        put(&header.message_end_time.to_le_bytes());
        put(&header.uncompressed_size.to_le_bytes());
        put(&header.uncompressed_crc.to_le_bytes());
        put(&(header.compression.len() as u32).to_le_bytes());
        put(header.compression.as_bytes());
        put(&header.compressed_size.to_le_bytes());
        put(data);
        reader.notify_read(total);
        let result = loop {
            match reader.next_event() {
                // Everything given was read: the chunk is done.
                None | Some(Ok(LinearReadEvent::ReadRequest(_))) => break Ok(()),
                Some(Ok(LinearReadEvent::Record { data, opcode })) => {
                    let rec = match mcap::parse_record(opcode, data) {
                        Ok(rec) => rec,
                        Err(e) => break Err(ChunkError::Mcap(e.to_string())),
                    };
                    *records += 1;
                    if let Err(e) = f(Item::Record(rec)) {
                        break Err(ChunkError::Callback(e));
                    }
                }
                Some(Err(McapError::BadChunkCrc { saved, calculated })) => {
                    break Err(ChunkError::Crc { saved, calculated });
                }
                Some(Err(e)) => break Err(ChunkError::Mcap(e.to_string())),
            }
        };
        if result.is_err() {
            // A reader left inside a chunk would take the next chunk for the rest of this one.
            self.linear = None;
        }
        result
    }
}

/// How a direct chunk read ended, when it did not.
enum Delivery {
    /// Not read directly (a CRC or framing problem found before any record was delivered):
    /// the sans-io reader reads the chunk instead.
    NotDirect,
    /// Records were delivered, then this went wrong.
    Failed(ChunkError),
}

/// A Message record (opcode 5) read field by field, as [`mcap::parse_record`] reads it
/// (channel id, sequence, log and publish times, little-endian; the rest is the payload);
/// `None` for other records and for one too short, which the parser then judges.
fn message(opcode: u8, body: &[u8]) -> Option<Record<'_>> {
    const MESSAGE: u8 = 0x05;
    if opcode != MESSAGE {
        return None;
    }
    let (head, data) = body.split_first_chunk::<22>()?;
    let u64_at = |at: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&head[at..at + 8]);
        u64::from_le_bytes(b)
    };
    Some(Record::Message {
        header: mcap::records::MessageHeader {
            channel_id: u16::from_le_bytes([head[0], head[1]]),
            sequence: u32::from_le_bytes([head[2], head[3], head[4], head[5]]),
            log_time: u64_at(6),
            publish_time: u64_at(14),
        },
        data: std::borrow::Cow::Borrowed(data),
    })
}

/// Checks the decompressed records `bytes` of a chunk (CRC, when stored; every record's
/// framing) and delivers them.
fn deliver(
    header: &mcap::records::ChunkHeader,
    bytes: &[u8],
    records: &mut usize,
    f: &mut dyn FnMut(Item<'_>) -> Result<()>,
) -> std::result::Result<(), Delivery> {
    if header.uncompressed_crc != 0 && crc32fast::hash(bytes) != header.uncompressed_crc {
        return Err(Delivery::NotDirect);
    }
    let framed = |at: usize| -> Option<(u8, usize, usize)> {
        let prefix = bytes.get(at..at.checked_add(RECORD_PREFIX)?)?;
        let len = usize::try_from(u64::from_le_bytes(prefix[1..].try_into().ok()?)).ok()?;
        let end = (at + RECORD_PREFIX).checked_add(len)?;
        (end <= bytes.len()).then_some((prefix[0], at + RECORD_PREFIX, end))
    };
    let mut at = 0;
    while at < bytes.len() {
        at = framed(at).ok_or(Delivery::NotDirect)?.2;
    }
    let mut at = 0;
    while let Some((opcode, start, end)) = (at < bytes.len()).then(|| framed(at)).flatten() {
        let body = &bytes[start..end];
        let rec = match message(opcode, body) {
            Some(rec) => rec,
            None => mcap::parse_record(opcode, body)
                .map_err(|e| Delivery::Failed(ChunkError::Mcap(e.to_string())))?,
        };
        *records += 1;
        f(Item::Record(rec)).map_err(|e| Delivery::Failed(ChunkError::Callback(e)))?;
        at = end;
    }
    Ok(())
}

/// A structural error: corruption when the file was written to its end (it ends with the
/// MCAP magic), otherwise a truncation ([`broken`]).
fn damaged(
    file: &mut (impl Read + std::io::Seek),
    path: &Path,
    records: usize,
    offset: u64,
    file_size: u64,
    error: String,
) -> Result<Option<Truncation>> {
    if ends_with_magic(file, file_size) {
        return Err(DatasetError::NotMcap {
            path: path.to_owned(),
            message: format!(
                "the file is complete (it ends with the MCAP magic) but its structure is broken \
                 near byte {offset}: {error}; it is corrupted, recopy it from its source"
            ),
        });
    }
    broken(path, records, offset, file_size, error)
}

fn broken(
    path: &Path,
    records: usize,
    offset: u64,
    file_size: u64,
    error: String,
) -> Result<Option<Truncation>> {
    if records == 0 {
        Err(DatasetError::NotMcap {
            path: path.to_owned(),
            message: error,
        })
    } else {
        Ok(Some(Truncation {
            offset,
            file_size,
            error,
        }))
    }
}

/// Whether the last 8 bytes of `file` are the MCAP magic (a file written to its end, unlike
/// one cut off by a crash).
fn ends_with_magic(file: &mut (impl Read + std::io::Seek), file_size: u64) -> bool {
    use std::io::SeekFrom;
    if file_size < 8 || file.seek(SeekFrom::Start(file_size - 8)).is_err() {
        return false;
    }
    let mut tail = [0u8; 8];
    read_full(file, &mut tail).is_ok_and(|n| n == 8) && tail == *mcap::MAGIC
}

/// Reads until `buf` is full or the file ends; returns the bytes read.
fn read_full(file: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut done = 0;
    while done < buf.len() {
        match file.read(&mut buf[done..]) {
            Ok(0) => break,
            Ok(k) => done += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(done)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The Message record read field by field is the MCAP parser's, for any body.
        #[test]
        fn messages_read_as_the_parser_reads_them(
            body in prop::collection::vec(any::<u8>(), 0..64)
        ) {
            if let Some(ours) = message(0x05, &body) {
                let theirs = mcap::parse_record(0x05, &body).unwrap();
                prop_assert_eq!(format!("{ours:?}"), format!("{theirs:?}"));
            } else {
                prop_assert!(body.len() < 22);
            }
            prop_assert!(message(0x03, &body).is_none());
        }
    }
}
