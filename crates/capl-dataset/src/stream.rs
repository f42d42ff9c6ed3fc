//! Streaming MCAP record reader over a file: constant memory (one decompressed chunk at a
//! time), tolerant of recordings cut off by a crash.

use std::fs::File;
use std::io::Read;
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{DatasetError, Result};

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
/// file order. Returns `Some(truncation)` when the file is damaged after at least one record
/// (the records before it were delivered), `None` when it was read to its end magic.
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::EmptyFile`], [`DatasetError::NotMcap`] when nothing
/// could be read, or the first error `f` returns.
pub(crate) fn for_each_record(
    path: &Path,
    mut f: impl FnMut(Record<'_>) -> Result<()>,
) -> Result<Option<Truncation>> {
    let io = |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    };
    let mut file = File::open(path).map_err(io)?;
    let file_size = file.metadata().map_err(io)?.len();
    if file_size == 0 {
        return Err(DatasetError::EmptyFile {
            path: path.to_owned(),
        });
    }
    let limit = usize::try_from(file_size).unwrap_or(usize::MAX);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default().with_record_length_limit(limit),
    );
    let mut offset = 0u64;
    let mut records = 0usize;
    loop {
        let event = match reader.next_event() {
            None => return Ok(None),
            Some(Ok(ev)) => ev,
            Some(Err(e)) => {
                return broken(path, records, offset, file_size, e.to_string());
            }
        };
        match event {
            LinearReadEvent::ReadRequest(n) => {
                let buf = reader.insert(n);
                let read = read_full(&mut file, buf).map_err(io)?;
                offset += read as u64;
                reader.notify_read(read);
            }
            LinearReadEvent::Record { data, opcode } => match mcap::parse_record(opcode, data) {
                Ok(rec) => {
                    records += 1;
                    f(rec)?;
                }
                Err(e) => return broken(path, records, offset, file_size, e.to_string()),
            },
        }
    }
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

/// Reads until `buf` is full or the file ends; returns the bytes read.
fn read_full(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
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
