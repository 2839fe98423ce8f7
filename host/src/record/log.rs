//! Writing and reading the framed log file.

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use crc::{CRC_32_ISCSI, Crc};
use serde::Serialize;

use super::{Entry, FORMAT, Header, Record, VERSION};

/// The HDD link's checksum (CRC-32C), reused for log frames.
const CRC32C: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);
/// How often a live writer asks the disk to make its records durable.
const LIVE_SYNC_PERIOD: Duration = Duration::from_secs(1);

/// What can go wrong writing or opening a log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be created, written or read.
    #[error("log I/O: {0}")]
    Io(#[from] io::Error),
    /// A record would not serialise (cannot happen for these types; kept typed).
    #[error("cannot encode a record: {0}")]
    Encode(postcard::Error),
    /// The file holds no complete first frame.
    #[error("no header: {0}")]
    NoHeader(FrameFault),
    /// The first frame is not this format's header.
    #[error("not a demonstration log (first frame: {0})")]
    NotALog(String),
    /// A log of a version this reader does not know.
    #[error("log format version {found}, this reader reads {VERSION}")]
    Version {
        /// The file's version.
        found: u16,
    },
}

/// Why a frame was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameFault {
    /// The bytes between two delimiters are not valid COBS.
    #[error("bad framing (COBS)")]
    Cobs,
    /// Too short to hold a CRC.
    #[error("frame too short")]
    TooShort,
    /// The CRC does not match: damaged bytes.
    #[error("CRC mismatch")]
    Crc,
    /// The CRC matched but the body is not a record of this version.
    #[error("undecodable body")]
    Decode,
    /// The file ends inside a frame (the writer stopped mid-record).
    #[error("file ends inside a frame")]
    Truncated,
}

/// How hard the writer tries to keep records across a crash.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Durability {
    /// Recording live: every record goes to the operating system as it is appended (a
    /// killed process loses nothing written), and `fsync` at most once a second and at
    /// close (a power cut loses at most about a second).
    Live,
    /// Writing a finished recording (simulation): buffered, `fsync` at close.
    Batch,
}

/// Appends records to a new log file.
pub struct LogWriter {
    file: BufWriter<File>,
    durability: Durability,
    next_index: u64,
    last_sync: Instant,
    /// A record's bytes and its COBS frame, reused: appending allocates nothing once
    /// they have grown to the largest record (a control cycle logs through here).
    payload: Vec<u8>,
    frame: Vec<u8>,
}

impl LogWriter {
    /// Creates `path` (never overwrites: an existing log is a recording) and writes the
    /// header.
    pub fn create(path: &Path, header: &Header, durability: Durability) -> Result<Self, LogError> {
        let file = OpenOptions::new().write(true).create_new(true).open(path)?;
        let mut writer = Self {
            file: BufWriter::new(file),
            durability,
            next_index: 0,
            last_sync: Instant::now(),
            payload: Vec::with_capacity(256),
            frame: Vec::with_capacity(256),
        };
        writer.write_frame(header)?;
        Ok(writer)
    }

    /// Records appended so far (the header not counted).
    pub fn records(&self) -> u64 {
        self.next_index
    }

    /// Appends one record.
    pub fn append(&mut self, record: Record) -> Result<(), LogError> {
        let entry = Entry {
            index: self.next_index,
            record,
        };
        self.write_frame(&entry)?;
        self.next_index += 1;
        Ok(())
    }

    /// Appends the end-of-trial record and makes the file durable.
    pub fn finish(mut self, summary: impl Into<String>) -> Result<(), LogError> {
        let records = self.next_index;
        self.append(Record::End {
            records,
            summary: summary.into(),
        })?;
        self.file.flush()?;
        self.file.get_ref().sync_all()?;
        Ok(())
    }

    fn write_frame(&mut self, body: &impl Serialize) -> Result<(), LogError> {
        let mut payload = std::mem::take(&mut self.payload);
        payload.clear();
        let mut payload = postcard::to_extend(body, payload).map_err(LogError::Encode)?;
        let crc = CRC32C.checksum(&payload);
        payload.extend_from_slice(&crc.to_le_bytes());
        self.frame
            .resize(cobs::max_encoding_length(payload.len()), 0);
        let n = cobs::encode(&payload, &mut self.frame);
        self.frame.truncate(n);
        self.frame.push(0);
        self.payload = payload;
        self.file.write_all(&self.frame)?;
        if self.durability == Durability::Live {
            self.file.flush()?;
            if self.last_sync.elapsed() >= LIVE_SYNC_PERIOD {
                self.file.get_ref().sync_data()?;
                self.last_sync = Instant::now();
            }
        }
        Ok(())
    }
}

/// A damaged stretch of a log the reader skipped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Damage {
    /// Byte offset where the damaged frame starts.
    pub offset: u64,
    /// Its length, delimiter included.
    pub bytes: u64,
    /// Why it was rejected.
    pub fault: FrameFault,
}

/// What reading a log found besides its records.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// Bytes in the file.
    pub bytes: u64,
    /// Records read (the header not counted).
    pub records: u64,
    /// Byte offset just past the last good frame: where the good data stops.
    pub good_until: u64,
    /// Frames rejected, in file order (a partial last frame is one, `Truncated`).
    pub damage: Vec<Damage>,
    /// Records known lost: gaps in the record numbering, damaged frames after the
    /// last good record, and the partial last frame.
    pub lost_records: u64,
    /// The writer closed the trial (an `End` record was read).
    pub closed: bool,
}

impl ReadReport {
    /// Bytes in rejected frames.
    pub fn lost_bytes(&self) -> u64 {
        self.damage.iter().map(|d| d.bytes).sum()
    }

    /// Nothing was lost and the writer closed the file.
    pub fn is_clean(&self) -> bool {
        self.damage.is_empty() && self.lost_records == 0 && self.closed
    }

    /// One line for a person.
    pub fn summary(&self) -> String {
        format!(
            "{} records in {} bytes; {} damaged frames ({} bytes), {} records lost; good data until byte {}; {}",
            self.records,
            self.bytes,
            self.damage.len(),
            self.lost_bytes(),
            self.lost_records,
            self.good_until,
            if self.closed {
                "closed by the writer"
            } else {
                "NOT closed (the writer stopped mid-trial)"
            }
        )
    }
}

/// A log as read: header, the records that survived, and what was lost.
#[derive(Clone, Debug, PartialEq)]
pub struct Log {
    /// The header.
    pub header: Header,
    /// Every good record, in file order (`End` included).
    pub records: Vec<Record>,
    /// What the reader found.
    pub report: ReadReport,
}

/// Reads a log file (see [`parse_log`]).
pub fn read_log(path: &Path) -> Result<Log, LogError> {
    parse_log(&std::fs::read(path)?)
}

/// Parses a log: a damaged frame is skipped and reported, reading resumes at the next
/// delimiter, and a partial last frame is reported as truncated. Only a file without a
/// readable header of this format and version is an error.
pub fn parse_log(bytes: &[u8]) -> Result<Log, LogError> {
    let mut frames = Frames { bytes, at: 0 };
    let header = match frames.next() {
        None => return Err(LogError::NoHeader(FrameFault::Truncated)),
        Some((_, Err(fault))) => return Err(LogError::NoHeader(fault)),
        Some((_, Ok(body))) => decode_header(&body)?,
    };
    let mut report = ReadReport {
        bytes: bytes.len() as u64,
        good_until: frames.at as u64,
        ..ReadReport::default()
    };
    let mut records = Vec::new();
    let mut next_index = 0u64;
    let mut damaged_since_good = 0u64;
    while let Some((offset, frame)) = frames.next() {
        let entry = frame.and_then(|body| match postcard::from_bytes::<Entry>(&body) {
            Ok(entry) => Ok(entry),
            Err(_) => Err(FrameFault::Decode),
        });
        match entry {
            Ok(entry) => {
                // Saturating: indices are outside bytes, and their gaps can add past
                // u64 (a panic found by fuzzing, tools/fuzz `demo_log`).
                report.lost_records = report
                    .lost_records
                    .saturating_add(entry.index.saturating_sub(next_index));
                next_index = entry.index.saturating_add(1);
                damaged_since_good = 0;
                report.records += 1;
                report.good_until = frames.at as u64;
                if let Record::End {
                    records: written, ..
                } = &entry.record
                {
                    report.closed = true;
                    report.lost_records = written.saturating_sub(report.records - 1);
                }
                records.push(entry.record);
            }
            Err(fault) => {
                damaged_since_good += 1;
                report.damage.push(Damage {
                    offset: offset as u64,
                    bytes: (frames.at - offset) as u64,
                    fault,
                });
            }
        }
    }
    // Damaged frames after the last good record are not covered by a numbering gap.
    report.lost_records = report.lost_records.saturating_add(damaged_since_good);
    Ok(Log {
        header,
        records,
        report,
    })
}

/// The header, checking format and version first from the fields that never move.
fn decode_header(body: &[u8]) -> Result<Header, LogError> {
    let (format, version) = match postcard::take_from_bytes::<(String, u16)>(body) {
        Ok(((format, version), _)) => (format, version),
        Err(_) => return Err(LogError::NotALog("not a header".into())),
    };
    if format != FORMAT {
        return Err(LogError::NotALog(format!("{format:?}")));
    }
    if version != VERSION {
        return Err(LogError::Version { found: version });
    }
    postcard::from_bytes(body).map_err(|_| LogError::NoHeader(FrameFault::Decode))
}

/// The frames of a byte buffer: each frame's start offset and its checked body.
struct Frames<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Iterator for Frames<'_> {
    type Item = (usize, Result<Vec<u8>, FrameFault>);

    fn next(&mut self) -> Option<Self::Item> {
        // Idle delimiters between frames carry nothing.
        while self.bytes.get(self.at) == Some(&0) {
            self.at += 1;
        }
        let start = self.at;
        let rest = self.bytes.get(start..).filter(|r| !r.is_empty())?;
        let Some(len) = rest.iter().position(|&b| b == 0) else {
            self.at = self.bytes.len();
            return Some((start, Err(FrameFault::Truncated)));
        };
        self.at = start + len + 1;
        Some((start, check_frame(&rest[..len])))
    }
}

/// COBS-decodes a frame and checks its CRC; returns the body.
fn check_frame(encoded: &[u8]) -> Result<Vec<u8>, FrameFault> {
    let mut decoded = cobs::decode_vec(encoded).map_err(|_| FrameFault::Cobs)?;
    if decoded.len() < 5 {
        return Err(FrameFault::TooShort);
    }
    let crc_at = decoded.len() - 4;
    let crc = u32::from_le_bytes([
        decoded[crc_at],
        decoded[crc_at + 1],
        decoded[crc_at + 2],
        decoded[crc_at + 3],
    ]);
    decoded.truncate(crc_at);
    if CRC32C.checksum(&decoded) != crc {
        return Err(FrameFault::Crc);
    }
    Ok(decoded)
}
