//! Reading the HDD's sample stream (`pegctl hdd`): link frames from the board's UART
//! (a serial device), a pty (the virtual HDD) or a recorded file, checked slot by
//! slot.
//!
//! Every slot the board streams carries a sequence number, as a sample or inside a
//! gap message; the reader accounts for each one: sampled, reported missing by the
//! board (with its reason), or lost on the link (a number that never arrived,
//! usually because its frame was corrupted and rejected). Rejected frames are
//! counted by cause; the reader resynchronises at the next frame delimiter.

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use shared::link::{
    Command, FrameReader, GapReason, LinkError, LinkStats, MAX_FRAME, Message, encode,
};

/// The board's UART rate (see firmware/README.md for the capacity arithmetic).
pub const DEFAULT_BAUD: u32 = 1_000_000;

/// What went wrong reading a stream.
#[derive(Debug, thiserror::Error)]
pub enum HddError {
    /// The serial device would not open or configure.
    #[error("cannot open {path}: {source}")]
    Open {
        /// The device.
        path: String,
        /// Why.
        source: serialport::Error,
    },
    /// A recorded stream would not open.
    #[error("cannot open {}: {source}", path.display())]
    OpenFile {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// Reading or writing the stream failed.
    #[error("link I/O: {0}")]
    Io(#[from] io::Error),
    /// A command did not encode (cannot happen for the four commands; kept typed).
    #[error("cannot encode command: {0:?}")]
    Encode(LinkError),
}

/// Everything the reader counted.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamReport {
    /// Bytes read.
    pub bytes: u64,
    /// Samples received.
    pub samples: u64,
    /// Samples whose status word carries an error flag.
    pub status_errors: u64,
    /// Gap messages received.
    pub gap_messages: u64,
    /// Slots the board reported missing: sensor timeout, bus error, overrun.
    pub gap_slots: [u64; 3],
    /// Slots whose sequence number never arrived (frame lost or rejected).
    pub lost_slots: u64,
    /// Times the sequence number went backwards (a board reset or restart).
    pub restarts: u64,
    /// Frames rejected by cause.
    pub rejected: Rejected,
    /// Messages that are not board → PC (a command echoed back?).
    pub unexpected: u64,
    /// Board time of the first and the last sample, µs.
    pub first_time_us: Option<u64>,
    /// See `first_time_us`.
    pub last_time_us: Option<u64>,
    /// The next sequence number expected.
    pub next_seq: Option<u32>,
    /// The link layer's own counts.
    pub link: LinkStats,
    /// Why reading stopped.
    pub end: StreamEnd,
}

/// Why [`read_stream`] stopped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum StreamEnd {
    /// The source ended (end of file).
    #[default]
    EndOfStream,
    /// The slot limit was reached.
    SlotLimit,
    /// Nothing arrived for the port's timeout.
    Idle,
    /// The device failed (unplugged board, closed pty); what came before is counted.
    DeviceError(io::ErrorKind),
}

/// Rejected frames by cause.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Rejected {
    /// CRC mismatch: the bytes were damaged.
    pub crc: u64,
    /// Invalid COBS, too short, too long: damaged framing.
    pub framing: u64,
    /// CRC right, not a message: version skew.
    pub decode: u64,
    /// The stream ended inside a frame.
    pub truncated: u64,
}

impl Rejected {
    /// All rejected frames.
    pub fn total(&self) -> u64 {
        self.crc + self.framing + self.decode + self.truncated
    }
}

impl StreamReport {
    /// Slots accounted for: sampled, reported as gaps, or lost.
    pub fn slots(&self) -> u64 {
        self.samples + self.gap_slots.iter().sum::<u64>() + self.lost_slots
    }

    /// Sample rate from the board's timestamps (samples per second of board time).
    pub fn rate_hz(&self) -> Option<f64> {
        let (a, b) = (self.first_time_us?, self.last_time_us?);
        (b > a && self.samples > 1).then(|| (self.samples - 1) as f64 * 1e6 / (b - a) as f64)
    }

    /// A few lines for a person.
    pub fn summary(&self) -> String {
        let rate = self
            .rate_hz()
            .map_or("-".to_string(), |r| format!("{r:.1} Hz"));
        let [timeout, bus, overrun] = self.gap_slots;
        format!(
            "{} bytes, {} slots: {} samples ({} with status errors) at {rate} board time\n\
             gaps reported by the board: {} slots in {} messages ({timeout} sensor timeout, {bus} bus error, {overrun} overrun)\n\
             lost on the link: {} slots; rejected frames: {} ({} CRC, {} framing, {} undecodable, {} truncated); {} restarts, {} unexpected\n\
             ended: {:?}\n",
            self.bytes,
            self.slots(),
            self.samples,
            self.status_errors,
            self.gap_slots.iter().sum::<u64>(),
            self.gap_messages,
            self.lost_slots,
            self.rejected.total(),
            self.rejected.crc,
            self.rejected.framing,
            self.rejected.decode,
            self.rejected.truncated,
            self.restarts,
            self.unexpected,
            self.end,
        )
    }
}

/// Turns bytes into checked messages and a [`StreamReport`].
#[derive(Clone, Debug, Default)]
pub struct StreamReader {
    frames: FrameReader,
    report: StreamReport,
}

impl StreamReader {
    /// A reader that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// What it has counted.
    pub fn report(&self) -> &StreamReport {
        &self.report
    }

    /// Feeds bytes; calls `on_message` for every good board → PC message.
    pub fn push(&mut self, bytes: &[u8], mut on_message: impl FnMut(&Message)) {
        self.report.bytes += bytes.len() as u64;
        for &b in bytes {
            match self.frames.push(b) {
                None => {}
                Some(Ok(msg)) => {
                    self.account(&msg);
                    on_message(&msg);
                }
                Some(Err(e)) => self.reject(e),
            }
        }
        self.report.link = self.frames.stats();
    }

    /// The stream ended: a partial frame counts as truncated.
    pub fn finish(&mut self) {
        if let Some(e) = self.frames.finish() {
            self.reject(e);
        }
        self.report.link = self.frames.stats();
    }

    fn reject(&mut self, e: LinkError) {
        let r = &mut self.report.rejected;
        match e {
            LinkError::Crc => r.crc += 1,
            LinkError::Decode => r.decode += 1,
            LinkError::Truncated => r.truncated += 1,
            LinkError::Overflow
            | LinkError::Cobs
            | LinkError::TooShort
            | LinkError::BufferTooSmall => r.framing += 1,
        }
    }

    fn account(&mut self, msg: &Message) {
        let (seq, count) = match msg {
            Message::Sample(s) => {
                self.report.samples += 1;
                if s.status.is_error() {
                    self.report.status_errors += 1;
                }
                self.report.first_time_us.get_or_insert(s.time_us);
                self.report.last_time_us = Some(s.time_us);
                (s.seq, 1)
            }
            Message::Gap(g) => {
                self.report.gap_messages += 1;
                let i = match g.reason {
                    GapReason::SensorTimeout => 0,
                    GapReason::BusError => 1,
                    GapReason::Overrun => 2,
                };
                self.report.gap_slots[i] += u64::from(g.count);
                (g.first_seq, g.count)
            }
            Message::Command(_) => {
                self.report.unexpected += 1;
                return;
            }
        };
        if let Some(expected) = self.report.next_seq {
            let ahead = seq.wrapping_sub(expected);
            if ahead < 1 << 31 {
                self.report.lost_slots += u64::from(ahead);
            } else {
                self.report.restarts += 1;
            }
        }
        self.report.next_seq = Some(seq.wrapping_add(count));
    }
}

/// When [`read_stream`] stops (besides the end of the stream).
#[derive(Clone, Copy, Debug, Default)]
pub struct ReadLimits {
    /// Once this many slots are accounted for.
    pub slots: Option<u64>,
}

/// Reads `source` until it ends, a limit is reached, nothing arrives for the
/// port's timeout, or the device fails; [`StreamReport::end`] says which, and
/// everything read before counts.
pub fn read_stream(
    source: &mut impl Read,
    limits: ReadLimits,
    mut on_message: impl FnMut(&Message),
) -> StreamReport {
    let mut reader = StreamReader::new();
    let mut buf = [0u8; 4096];
    let end = loop {
        if limits.slots.is_some_and(|n| reader.report().slots() >= n) {
            break StreamEnd::SlotLimit;
        }
        let n = match source.read(&mut buf) {
            Ok(0) => break StreamEnd::EndOfStream,
            Ok(n) => n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) if e.kind() == io::ErrorKind::TimedOut => break StreamEnd::Idle,
            Err(e) => break StreamEnd::DeviceError(e.kind()),
        };
        reader.push(&buf[..n], &mut on_message);
    };
    // At the slot limit the reader stopped reading, mid-frame as often as not (a board
    // streams until it is told to stop): the rest of that frame was not read, not cut.
    if !matches!(end, StreamEnd::SlotLimit) {
        reader.finish();
    }
    let mut report = reader.report().clone();
    report.end = end;
    report
}

/// One command as a link frame.
pub fn command_frame(command: Command) -> Result<Vec<u8>, HddError> {
    let mut frame = [0u8; MAX_FRAME];
    let n = encode(&Message::Command(command), &mut frame).map_err(HddError::Encode)?;
    Ok(frame[..n].to_vec())
}

/// Sends commands to the board.
pub fn send_commands(port: &mut impl Write, commands: &[Command]) -> Result<(), HddError> {
    for c in commands {
        port.write_all(&command_frame(*c)?)?;
    }
    port.flush()?;
    Ok(())
}

/// Opens the board's serial device (or a pty) in raw 8N1 at `baud`; a read waits at
/// most `timeout` for data.
pub fn open_device(
    path: &Path,
    baud: u32,
    timeout: Duration,
) -> Result<Box<dyn serialport::SerialPort>, HddError> {
    let name = path.to_string_lossy().into_owned();
    serialport::new(name.clone(), baud)
        .timeout(timeout)
        .open()
        .map_err(|source| HddError::Open { path: name, source })
}

/// Where the HDD stream comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum HddSource {
    /// The board's serial device (or the virtual HDD's pty), told `commands` first.
    Device {
        /// The device.
        path: PathBuf,
        /// Serial rate.
        baud: u32,
        /// A read gives up after this long without data (the stream then ends).
        idle_timeout: Duration,
        /// Sent before reading, in order (set rate, bias, start).
        commands: Vec<Command>,
        /// Send stop when the stream ends (because the commands included start).
        stop_after: bool,
    },
    /// A recorded stream.
    File(PathBuf),
    /// Standard input.
    Stdin,
}

impl HddSource {
    /// The commands to send a device first: set the rate, take a bias, start.
    pub fn commands(rate: Option<u16>, bias: bool, start: bool) -> Vec<Command> {
        let mut commands: Vec<Command> =
            rate.map(|hz| Command::SetRate { hz }).into_iter().collect();
        if bias {
            commands.push(Command::Bias);
        }
        if start {
            commands.push(Command::Start);
        }
        commands
    }

    /// Whether this is standard input.
    pub fn is_stdin(&self) -> bool {
        matches!(self, Self::Stdin)
    }
}

/// Reads the stream from `source` ([`read_stream`]): a device is opened and sent its
/// commands first, and stop after if asked (best effort: a board that has gone away
/// needs no stop; `warn` hears of a stop not sent).
pub fn read_source(
    source: &HddSource,
    limits: ReadLimits,
    on_message: impl FnMut(&Message),
    warn: impl FnOnce(HddError),
) -> Result<StreamReport, HddError> {
    Ok(match source {
        HddSource::Device {
            path,
            baud,
            idle_timeout,
            commands,
            stop_after,
        } => {
            let mut port = open_device(path, *baud, *idle_timeout)?;
            send_commands(&mut port, commands)?;
            let report = read_stream(&mut port, limits, on_message);
            if *stop_after && let Err(e) = send_commands(&mut port, &[Command::Stop]) {
                warn(e);
            }
            report
        }
        HddSource::Stdin => read_stream(&mut io::stdin().lock(), limits, on_message),
        HddSource::File(path) => {
            let mut file = std::fs::File::open(path).map_err(|source| HddError::OpenFile {
                path: path.clone(),
                source,
            })?;
            read_stream(&mut file, limits, on_message)
        }
    })
}

impl StreamReport {
    /// Whether the stream lost or rejected anything, or the device failed.
    pub fn has_faults(&self) -> bool {
        matches!(self.end, StreamEnd::DeviceError(_))
            || self.rejected.total() > 0
            || self.lost_slots > 0
    }
}
