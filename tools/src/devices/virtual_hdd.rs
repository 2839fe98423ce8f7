//! The virtual HDD: the virtual Mini45 on an in-process [`LoopbackBus`], sampled by
//! the board's own scheduler ([`shared::hdd::Scheduler`]) through the board's own
//! driver ([`shared::ati::Session`]), writing the board's link frames to a byte
//! stream — normally the master side of a pseudo-terminal, so `pegctl hdd` reads it
//! from the slave exactly as it reads the board's UART.
//!
//! Time is a [`SimClock`]: each slot advances it to the slot's start, the poll's
//! waits advance it further, so a run goes as fast as the pty drains and gives the
//! same stream every time. `realtime` paces slots to the wall clock instead.

use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};
use shared::ati::session::Clock;
use shared::ati::{Session, SessionError};
use shared::hdd::{CommandError, Effect, Mode, Scheduler};
use shared::link::{FrameReader, LinkError, MAX_FRAME, Message, encode};

use crate::devices::virtual_mini45::{LoopbackBus, NoBusError, SimClock, VirtualMini45};

/// Deadline for each sensor answer, µs: well inside a 1 ms slot.
pub const POLL_TIMEOUT_US: u64 = 600;

/// The virtual board: sensor, driver, scheduler and link encoder.
pub struct VirtualHdd {
    scheduler: Scheduler,
    session: Session<LoopbackBus, SimClock>,
    clock: SimClock,
    next_slot_us: u64,
    commands: FrameReader,
    corrupt_every: Option<u64>,
    frames_written: u64,
    frames_corrupted: u64,
    rejected_commands: u64,
}

impl VirtualHdd {
    /// Opens a session with `sensor` on a fresh loopback bus whose clock starts at
    /// `start_us` (start near `u32::MAX` to exercise the counter wrap).
    pub fn new(sensor: VirtualMini45, start_us: u64) -> Result<Self, SessionError<NoBusError>> {
        let sensor_base_id = sensor.config().base_id;
        let clock = SimClock::default();
        clock.advance_to(start_us);
        let bus = LoopbackBus::new(sensor, clock.clone());
        let base_id = sensor_base_id;
        let session = Session::open(bus, clock.clone(), base_id, POLL_TIMEOUT_US)?;
        let next_slot_us = sim_now(&clock);
        Ok(Self {
            scheduler: Scheduler::new(),
            session,
            clock,
            next_slot_us,
            commands: FrameReader::new(),
            corrupt_every: None,
            frames_written: 0,
            frames_corrupted: 0,
            rejected_commands: 0,
        })
    }

    /// Corrupts one byte of every `n`-th frame written (fault injection for the reader).
    pub fn corrupt_every(&mut self, n: u64) {
        self.corrupt_every = Some(n.max(1));
    }

    /// The scheduler, for its mode and counters.
    pub fn scheduler(&self) -> &Scheduler {
        &self.scheduler
    }

    /// The driver session, for its counters and bias.
    pub fn session(&self) -> &Session<LoopbackBus, SimClock> {
        &self.session
    }

    /// Frames written, and how many of them were deliberately corrupted.
    pub fn frames(&self) -> (u64, u64) {
        (self.frames_written, self.frames_corrupted)
    }

    /// Command frames that did not decode, or commands the scheduler refused.
    pub fn rejected_commands(&self) -> u64 {
        self.rejected_commands
    }

    /// Applies a command directly.
    pub fn command(&mut self, command: shared::link::Command) -> Result<Effect, CommandError> {
        // A rate change takes effect from the next slot: the sim has no timer to reprogram.
        self.scheduler.command(command)
    }

    /// Feeds bytes from the PC; applies every command frame in them.
    pub fn feed_commands(&mut self, bytes: &[u8]) {
        for &b in bytes {
            match self.commands.push(b) {
                Some(Ok(Message::Command(c))) if self.command(c).is_err() => {
                    self.rejected_commands += 1
                }
                Some(Ok(Message::Command(_))) => {}
                Some(Ok(_) | Err(_)) => self.rejected_commands += 1,
                None => {}
            }
        }
    }

    /// True when the next slot would poll the sensor (streaming or biasing).
    pub fn active(&self) -> bool {
        self.scheduler.mode() == Mode::Streaming || self.scheduler.biasing()
    }

    /// Runs the next sampling slot and writes its frames to `out`.
    pub fn step(&mut self, out: &mut impl Write) -> io::Result<()> {
        let period = u64::from(self.scheduler.period_us());
        let now = sim_now(&self.clock);
        // A poll that ran past the next slot start means the board missed slots.
        let slots = if now > self.next_slot_us {
            1 + (now - self.next_slot_us) / period
        } else {
            self.clock.advance_to(self.next_slot_us);
            1
        };
        self.next_slot_us += slots * period;
        let raw_us = sim_now(&self.clock) as u32; // the board's 32-bit counter
        let messages = self.scheduler.tick(&mut self.session, raw_us, slots as u32);
        let mut frame = [0u8; MAX_FRAME];
        for msg in &messages {
            let n = encode(msg, &mut frame).map_err(link_to_io)?;
            self.frames_written += 1;
            if self
                .corrupt_every
                .is_some_and(|k| self.frames_written.is_multiple_of(k))
            {
                corrupt(&mut frame[..n]);
                self.frames_corrupted += 1;
            }
            out.write_all(&frame[..n])?;
        }
        Ok(())
    }
}

fn sim_now(clock: &SimClock) -> u64 {
    clock.clone().now_us()
}

/// Flips bits in the middle of a frame without creating a delimiter, so exactly
/// this frame is damaged.
fn corrupt(frame: &mut [u8]) {
    let i = frame.len() / 2;
    frame[i] ^= if frame[i] == 0x55 { 0xAA } else { 0x55 };
}

fn link_to_io(e: LinkError) -> io::Error {
    io::Error::other(e)
}

/// A pseudo-terminal in raw mode: the virtual board writes to `master`, a reader
/// opens `slave_path` as it would `/dev/ttyUSB0`.
pub struct Pty {
    /// The board's side.
    pub master: File,
    /// The device path of the other side.
    pub slave_path: PathBuf,
    /// Kept open so the master never sees a hang-up while readers come and go.
    _slave: OwnedFd,
}

impl Pty {
    /// Opens a pty pair and puts the slave in raw mode (no echo, no line editing,
    /// no CR/LF translation: link frames are binary).
    pub fn open() -> io::Result<Pty> {
        let pair = nix::pty::openpty(None, None)?;
        let mut termios = tcgetattr(pair.slave.as_fd())?;
        cfmakeraw(&mut termios);
        tcsetattr(pair.slave.as_fd(), SetArg::TCSANOW, &termios)?;
        let slave_path = nix::unistd::ttyname(pair.slave.as_fd())?;
        Ok(Pty {
            master: File::from(pair.master),
            slave_path,
            _slave: pair.slave,
        })
    }
}

/// When [`serve`] stops.
#[derive(Clone, Debug)]
pub struct ServeLimits {
    /// After this many slots streamed (`None`: never).
    pub slots: Option<u64>,
    /// Pace slots to the wall clock instead of running as fast as the reader drains.
    pub realtime: bool,
    /// Set from outside to stop.
    pub stop: Arc<AtomicBool>,
}

impl ServeLimits {
    /// `slots` slots on simulated time, as fast as the reader drains, with no outside
    /// stop: what the tests run.
    pub fn simulated(slots: u64) -> Self {
        Self {
            slots: Some(slots),
            realtime: false,
            stop: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// Runs the virtual board on `port` (the pty master): reads commands, streams
/// slots while started, until a limit is reached.
pub fn serve(hdd: &mut VirtualHdd, port: &mut File, limits: &ServeLimits) -> io::Result<()> {
    // Real-time pacing counts from the first active slot (idle time is not simulated).
    let mut pace_from: Option<(Instant, u64)> = None;
    let mut buf = [0u8; 256];
    loop {
        if limits.stop.load(Ordering::SeqCst)
            || limits
                .slots
                .is_some_and(|n| hdd.scheduler.stats().slots >= n)
        {
            return Ok(());
        }
        // Idle: wait for a command; active: only look.
        let wait = if hdd.active() {
            PollTimeout::ZERO
        } else {
            PollTimeout::from(100u16)
        };
        let mut fds = [PollFd::new(port.as_fd(), PollFlags::POLLIN)];
        if poll(&mut fds, wait)? > 0 {
            let n = port.read(&mut buf)?;
            hdd.feed_commands(&buf[..n]);
        }
        if !hdd.active() {
            pace_from = None;
            continue;
        }
        hdd.step(port)?;
        if limits.realtime {
            let (wall, sim) = *pace_from.get_or_insert((Instant::now(), sim_now(&hdd.clock)));
            let due = wall + Duration::from_micros(sim_now(&hdd.clock) - sim);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }
}
