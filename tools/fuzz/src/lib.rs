//! What the fuzz targets and the seed generator share: the byte formats the targets
//! read their input in, and a fake CAN bus.
//!
//! Several targets take a leading mode byte: with its low bit clear the rest is fed
//! to the decoder as it is (raw bytes, as they would come off the wire or the disk);
//! with it set, the rest is a list of bodies that the target first wraps in valid
//! framing (CRC-32C, COBS, magic) so the fuzzer also reaches the decoding behind the
//! checksums, which random bytes almost never pass.

use std::collections::VecDeque;

use crc::{CRC_32_ISCSI, Crc};
use shared::ati::RawFrame;

/// The CRC of the HDD link, the demonstration logs and the compiled models.
pub const CRC32C: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// Mode byte: the rest is raw bytes.
pub const RAW: u8 = 0;
/// Mode byte: the rest is bodies to be framed first.
pub const FRAMED: u8 = 1;

/// Splits a mode-prefixed input.
pub fn mode(data: &[u8]) -> (bool, &[u8]) {
    match data.split_first() {
        Some((m, rest)) => (m & 1 == FRAMED, rest),
        None => (false, data),
    }
}

/// A mode-prefixed input as a framed byte stream: the raw bytes, or the bodies (see
/// [`split_bodies`]) each wrapped by [`frame`].
pub fn stream(data: &[u8]) -> Vec<u8> {
    match mode(data) {
        (true, rest) => split_bodies(rest).into_iter().flat_map(frame).collect(),
        (false, rest) => rest.to_vec(),
    }
}

/// `COBS(body ‖ CRC-32C(body) LE) ‖ 0x00`: the link's and the logs' framing.
pub fn frame(body: &[u8]) -> Vec<u8> {
    let mut payload = body.to_vec();
    payload.extend_from_slice(&CRC32C.checksum(body).to_le_bytes());
    let mut out = cobs::encode_vec(&payload);
    out.push(0);
    out
}

/// The checked bodies of a framed byte stream (for seeds; bad frames are skipped).
pub fn unframe(bytes: &[u8]) -> Vec<Vec<u8>> {
    bytes
        .split(|b| *b == 0)
        .filter(|f| !f.is_empty())
        .filter_map(|f| cobs::decode_vec(f).ok())
        .filter(|d| d.len() >= 4)
        .map(|mut d| {
            d.truncate(d.len() - 4);
            d
        })
        .collect()
}

/// Bodies as `len (u16 LE) ‖ body`, repeated; a short last one is cut.
pub fn split_bodies(mut data: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    while data.len() >= 2 {
        let n = usize::from(u16::from_le_bytes([data[0], data[1]]));
        let rest = &data[2..];
        let n = n.min(rest.len());
        out.push(&rest[..n]);
        data = &rest[n..];
    }
    out
}

/// The inverse of [`split_bodies`].
pub fn join_bodies(bodies: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for b in bodies {
        out.extend_from_slice(&(b.len() as u16).to_le_bytes());
        out.extend_from_slice(b);
    }
    out
}

/// The sensor's base id in the session target.
pub const BASE_ID: u8 = 0x20;
/// Session input: ends the batch of frames the bus delivers after one request.
pub const BATCH_END: u8 = 0xFF;
/// Session input: the bus reports an error here.
pub const BUS_ERROR: u8 = 0xFE;

/// Appends one frame to a session input. Opcodes `0x00..=0x7F` are a frame from our
/// sensor (`id = BASE_ID << 4 | op & 0xF`), then a length byte (at most 8 used) and
/// the data; `0x80..=0xFD` a frame with any identifier (`(op & 7) << 8 | next byte`),
/// then length and data.
pub fn push_session_frame(out: &mut Vec<u8>, frame: &RawFrame) {
    if frame.id >> 4 == u16::from(BASE_ID) {
        out.push((frame.id & 0xF) as u8);
    } else {
        out.push(0x80 | (frame.id >> 8) as u8);
        out.push(frame.id as u8);
    }
    out.push(frame.data.len() as u8);
    out.extend_from_slice(&frame.data);
}

/// What the fake bus hands out.
#[derive(Clone, Debug)]
pub enum BusItem {
    /// A received frame.
    Frame(RawFrame),
    /// A bus error.
    Error,
}

/// Parses a session input into the batches of frames that answer each request.
pub fn session_batches(mut data: &[u8]) -> VecDeque<Vec<BusItem>> {
    let mut batches = VecDeque::new();
    let mut batch = Vec::new();
    while let Some((&op, rest)) = data.split_first() {
        data = rest;
        let id = match op {
            BATCH_END => {
                batches.push_back(std::mem::take(&mut batch));
                continue;
            }
            BUS_ERROR => {
                batch.push(BusItem::Error);
                continue;
            }
            0x00..=0x7F => u16::from(BASE_ID) << 4 | u16::from(op & 0xF),
            _ => {
                let Some((&lo, rest)) = data.split_first() else {
                    break;
                };
                data = rest;
                u16::from(op & 7) << 8 | u16::from(lo)
            }
        };
        let Some((&len, rest)) = data.split_first() else {
            break;
        };
        let n = usize::from(len).min(8).min(rest.len());
        batch.push(BusItem::Frame(RawFrame::standard(id, &rest[..n])));
        data = &rest[n..];
    }
    if !batch.is_empty() {
        batches.push_back(batch);
    }
    batches
}

/// The fake bus's error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FuzzBusError;

impl embedded_can::Error for FuzzBusError {
    fn kind(&self) -> embedded_can::ErrorKind {
        embedded_can::ErrorKind::Other
    }
}

/// A CAN bus whose every transmit releases the next batch of the fuzz input.
pub struct FakeBus {
    batches: VecDeque<Vec<BusItem>>,
    ready: VecDeque<BusItem>,
    /// Frames transmitted.
    pub sent: usize,
}

impl FakeBus {
    /// A bus that answers with `data` (see [`push_session_frame`]).
    pub fn new(data: &[u8]) -> Self {
        Self {
            batches: session_batches(data),
            ready: VecDeque::new(),
            sent: 0,
        }
    }

    /// True when every batch was released and received.
    pub fn exhausted(&self) -> bool {
        self.batches.is_empty() && self.ready.is_empty()
    }
}

impl embedded_can::nb::Can for FakeBus {
    type Frame = RawFrame;
    type Error = FuzzBusError;

    fn transmit(&mut self, _frame: &RawFrame) -> nb::Result<Option<RawFrame>, FuzzBusError> {
        self.sent += 1;
        if let Some(batch) = self.batches.pop_front() {
            self.ready.extend(batch);
        }
        Ok(None)
    }

    fn receive(&mut self) -> nb::Result<RawFrame, FuzzBusError> {
        match self.ready.pop_front() {
            Some(BusItem::Frame(f)) => Ok(f),
            Some(BusItem::Error) => Err(nb::Error::Other(FuzzBusError)),
            None => Err(nb::Error::WouldBlock),
        }
    }
}

/// A clock that advances 100 µs whenever it is read.
#[derive(Default)]
pub struct StepClock(pub u64);

impl shared::ati::Clock for StepClock {
    fn now_us(&mut self) -> u64 {
        self.0 += 100;
        self.0
    }
}

/// A scratch file for targets whose decoder reads a path: one per process.
pub fn scratch(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("pegctl-fuzz-{}-{name}", std::process::id()))
}
