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

/// Calls `f` on every record of the MCAP file at `path`, chunks decompressed and flattened, in
/// file order, each chunk's CRC checked before its records are delivered (and the data and
/// summary sections' when the file is complete). Returns `Some(truncation)` when the file is damaged after at least one record
/// (the records before it were delivered), `None` when it was read to its end magic.
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::EmptyFile`], [`DatasetError::NotMcap`] when nothing
/// could be read, [`DatasetError::Corrupt`] on a checksum mismatch, or the first error `f`
/// returns.
pub(crate) fn for_each_record(
    path: &Path,
    mut f: impl FnMut(Record<'_>) -> Result<()>,
) -> Result<Option<Truncation>> {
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
    // Every CRC the file carries is checked (a zero CRC means "not computed"), a chunk's
    // before any of its records is delivered.
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_record_length_limit(limit)
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true),
    );
    let mut offset = 0u64;
    let mut records = 0usize;
    loop {
        let event = match reader.next_event() {
            None => return Ok(None),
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
                    McapError::BadChunkCrc { saved, calculated } => {
                        Err(corrupt("chunk", saved, calculated))
                    }
                    McapError::BadDataCrc { saved, calculated } => {
                        Err(corrupt("data section", saved, calculated))
                    }
                    McapError::BadSummaryCrc { saved, calculated } => {
                        Err(corrupt("summary section", saved, calculated))
                    }
                    e => damaged(&mut file, path, records, offset, file_size, e.to_string()),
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
                return damaged(
                    &mut file,
                    path,
                    records,
                    offset,
                    file_size,
                    "zero bytes where a record should start (a zero-filled tail)".into(),
                );
            }
            LinearReadEvent::Record { data, opcode } => match mcap::parse_record(opcode, data) {
                Ok(rec) => {
                    records += 1;
                    f(rec)?;
                }
                Err(e) => {
                    return damaged(&mut file, path, records, offset, file_size, e.to_string());
                }
            },
        }
    }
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
